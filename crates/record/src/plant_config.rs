//! The plant's effective configuration as a payload: what a recording needs to be
//! resimulated (engine, mode, initial condition, the plant TOML with every default filled
//! in). The plant publishes it once on `plant_config`, a service with history, so a
//! recorder or viewer started at any time — by the launcher or by hand — receives it
//! (docs/design.md, "Services").
#[cfg(feature = "zero-copy")]
use iceoryx2::prelude::ZeroCopySend;

/// Room for the plant TOML (bytes). A default configuration takes about 3 KiB; a long
/// fault schedule more.
pub const PLANT_TOML_MAX: usize = 64 * 1024;
/// Room for the engine name and for the initial-condition text (bytes).
pub const SHORT_TEXT_MAX: usize = 256;

/// `plant_config`: the effective configuration of the running plant.
#[derive(Debug, Clone, Copy)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name("PlantConfig"))]
#[repr(C)]
pub struct PlantConfig {
    /// 1 in lockstep, 0 in real time.
    pub lockstep: u32,
    /// 1 if `toml` holds the whole plant TOML, 0 if it did not fit (then it is empty).
    pub toml_complete: u32,
    /// Run length in simulated seconds; NaN until stopped.
    pub duration_s: f64,
    pub engine_len: u32,
    pub initial_len: u32,
    pub toml_len: u32,
    /// `sampled`, `averaged` or `carrier` (UTF-8, `engine_len` bytes).
    pub engine: [u8; SHORT_TEXT_MAX],
    /// The initial condition as `--initial` takes it (UTF-8, `initial_len` bytes).
    pub initial: [u8; SHORT_TEXT_MAX],
    /// The plant TOML (UTF-8, `toml_len` bytes).
    pub toml: [u8; PLANT_TOML_MAX],
}

/// The fields of a [`PlantConfig`] as text.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfigText {
    pub engine: String,
    pub lockstep: bool,
    pub duration_s: Option<f64>,
    pub initial: String,
    /// `None` if the TOML did not fit in the payload.
    pub toml: Option<String>,
}

fn put(dst: &mut [u8], text: &str) -> Option<u32> {
    let b = text.as_bytes();
    (b.len() <= dst.len()).then(|| {
        dst[..b.len()].copy_from_slice(b);
        b.len() as u32
    })
}

fn get(src: &[u8], len: u32) -> Result<String, String> {
    let b = src
        .get(..len as usize)
        .ok_or_else(|| format!("length {len} exceeds the field's {} bytes", src.len()))?;
    String::from_utf8(b.to_vec()).map_err(|e| format!("not UTF-8: {e}"))
}

impl PlantConfig {
    /// The payload for `text` (boxed: it is 64 KiB). A TOML longer than [`PLANT_TOML_MAX`]
    /// is left out (`toml_complete = 0`); an engine or initial text too long is an error.
    pub fn new(text: &PlantConfigText) -> Result<Box<PlantConfig>, String> {
        let mut p = Box::new(PlantConfig {
            lockstep: u32::from(text.lockstep),
            toml_complete: 0,
            duration_s: text.duration_s.unwrap_or(f64::NAN),
            engine_len: 0,
            initial_len: 0,
            toml_len: 0,
            engine: [0; SHORT_TEXT_MAX],
            initial: [0; SHORT_TEXT_MAX],
            toml: [0; PLANT_TOML_MAX],
        });
        p.engine_len = put(&mut p.engine, &text.engine).ok_or("engine name too long")?;
        p.initial_len = put(&mut p.initial, &text.initial)
            .ok_or_else(|| format!("initial condition over {SHORT_TEXT_MAX} bytes"))?;
        if let Some(toml) = &text.toml {
            if let Some(n) = put(&mut p.toml, toml) {
                p.toml_len = n;
                p.toml_complete = 1;
            }
        }
        Ok(p)
    }

    /// The text fields back, or why the payload is malformed (a foreign publisher).
    pub fn text(&self) -> Result<PlantConfigText, String> {
        Ok(PlantConfigText {
            engine: get(&self.engine, self.engine_len).map_err(|e| format!("engine: {e}"))?,
            lockstep: self.lockstep != 0,
            duration_s: self.duration_s.is_finite().then_some(self.duration_s),
            initial: get(&self.initial, self.initial_len).map_err(|e| format!("initial: {e}"))?,
            toml: if self.toml_complete != 0 {
                Some(get(&self.toml, self.toml_len).map_err(|e| format!("toml: {e}"))?)
            } else {
                None
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(toml: Option<String>) -> PlantConfigText {
        PlantConfigText {
            engine: "carrier".into(),
            lockstep: true,
            duration_s: Some(0.5),
            initial: "z=2e-6".into(),
            toml,
        }
    }

    #[test]
    fn round_trips_and_leaves_out_a_toml_that_does_not_fit() {
        let t = text(Some("[geometry]\ngap_m = 1.34e-4\n".into()));
        assert_eq!(PlantConfig::new(&t).unwrap().text().unwrap(), t);
        let big = text(Some("#".repeat(PLANT_TOML_MAX + 1)));
        let p = PlantConfig::new(&big).unwrap();
        assert_eq!(p.toml_complete, 0);
        assert_eq!(p.text().unwrap().toml, None);
        let mut none = text(None);
        none.duration_s = None;
        assert_eq!(PlantConfig::new(&none).unwrap().text().unwrap(), none);
    }

    #[test]
    fn a_malformed_payload_is_an_error_not_a_panic() {
        let mut p = PlantConfig::new(&text(None)).unwrap();
        p.initial_len = u32::MAX;
        assert!(p.text().unwrap_err().starts_with("initial: length"));
        p.initial_len = 2;
        p.initial[0] = 0xff;
        assert!(p.text().unwrap_err().contains("UTF-8"));
    }
}
