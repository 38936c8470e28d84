//! The controller's model setup — the plant trim and the model FIR taps
//! ([`crate::in_process::controller_setup`], about a second of linearization) — kept in a file
//! for the next start of a controller with the same plant configuration and tap count. A
//! controller restarted after a kill then starts in milliseconds, so its outage is the one
//! the fault schedule asked for.
use std::path::Path;

use levsim_control::controller::PlantTrim;
use levsim_control::feedthrough::FirTaps;
use levsim_model::params::Params;
use serde::{Deserialize, Serialize};

/// The file's content: the setup and what it was computed from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetupCache {
    /// The plant configuration (JSON of every parameter), the key with `n_taps`.
    pub plant: String,
    pub n_taps: usize,
    pub trim: PlantTrim,
    pub taps: FirTaps,
}

/// The key of a setup: the plant configuration it was computed from.
fn key(params: &Params) -> String {
    serde_json::to_string(params).unwrap_or_default()
}

/// The cached setup in `path` when it was computed for `params` and `n_taps`; `None` when the
/// file is missing, unreadable, malformed or for another plant.
pub fn load(path: &Path, params: &Params, n_taps: usize) -> Option<(PlantTrim, FirTaps)> {
    let text = std::fs::read_to_string(path).ok()?;
    let c: SetupCache = serde_json::from_str(&text).ok()?;
    (c.n_taps == n_taps && c.plant == key(params)).then_some((c.trim, c.taps))
}

/// Writes the setup to `path` (through a temporary file renamed into place, so a reader never
/// sees half of it).
pub fn store(
    path: &Path,
    params: &Params,
    n_taps: usize,
    trim: &PlantTrim,
    taps: &FirTaps,
) -> std::io::Result<()> {
    let c = SetupCache {
        plant: key(params),
        n_taps,
        trim: trim.clone(),
        taps: taps.clone(),
    };
    let text = serde_json::to_string(&c).map_err(std::io::Error::other)?;
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_setup_is_reused_only_for_the_plant_and_taps_it_was_computed_for() {
        let dir = std::env::temp_dir().join(format!("levsim-setup-cache-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("setup.json");
        let p = Params::default();
        let trim = PlantTrim {
            u_bar_v: 1.77,
            zeta_trim_v: [0.1; 6],
            ts: 2e-4,
        };
        let taps = FirTaps {
            ts: 2e-4,
            taps: vec![[[0.5; 4]; 6]; 3],
            source: "test".into(),
        };
        assert_eq!(load(&path, &p, 3), None, "no file yet");
        store(&path, &p, 3, &trim, &taps).unwrap();
        assert_eq!(load(&path, &p, 3), Some((trim.clone(), taps.clone())));
        assert_eq!(load(&path, &p, 4), None, "another tap count");
        let mut other = p.clone();
        other.electrodes.gap_m *= 1.01;
        assert_eq!(load(&path, &other, 3), None, "another plant");
        std::fs::write(&path, "{").unwrap();
        assert_eq!(load(&path, &p, 3), None, "malformed");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
