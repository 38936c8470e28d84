//! Parameter uncertainty (`[uncertainty]` of the plant TOML): a distribution per physical
//! parameter, drawn per sample of a robustness study (`levsim robust`, docs/model.md,
//! "Uncertainty").
//!
//! Each entry names a parameter and its distribution:
//! `gap = { dist = "uniform", width = 0.02 }` (±2 %), or
//! `damping_z = { dist = "normal", sigma = 0.1, bound = 0.2 }` (σ = 10 %, truncated at ±20 %).
//! Deviations are relative (value · (1 + δ)) except `demod_phase`, which is absolute (rad).
//! `demod_gain` (6), `demod_phase` (6) and `dac_gain` (4) draw one deviation per channel.
use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::params::Params;
use levsim_base::rng::Rng;

/// The shape of one parameter's distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DistKind {
    /// Uniform on [−width, width].
    Uniform,
    /// Normal with standard deviation `sigma`, truncated to [−bound, bound] (default 3σ).
    Normal,
}

/// Why an `[uncertainty]` entry cannot be used (one line naming the entry).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UncertaintyError {
    #[error("[uncertainty] {name}: {what} = {} must be finite and ≥ 0", levsim_base::config_text::Num(*value))]
    OutOfRange {
        name: String,
        what: &'static str,
        value: f64,
    },
    #[error("[uncertainty] {name}: {what} is missing")]
    Missing { name: String, what: &'static str },
    #[error(
        "[uncertainty] {name}: unknown parameter (one of {})",
        PARAMETERS.map(|p| p.0).join(", ")
    )]
    UnknownParameter { name: String },
    #[error("[uncertainty] {name}: deviations up to {} are too large: {why}", levsim_base::config_text::Num(*limit))]
    TooWide {
        name: String,
        limit: f64,
        why: &'static str,
    },
}

/// One parameter's distribution of deviations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dist {
    pub dist: DistKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bound: Option<f64>,
}

impl Dist {
    pub fn uniform(width: f64) -> Self {
        Dist {
            dist: DistKind::Uniform,
            width: Some(width),
            sigma: None,
            bound: None,
        }
    }

    /// The largest |deviation| it can draw.
    pub fn limit(&self) -> f64 {
        match self.dist {
            DistKind::Uniform => self.width.unwrap_or(0.0),
            DistKind::Normal => self.bound.unwrap_or(3.0 * self.sigma.unwrap_or(0.0)),
        }
    }

    /// Why the entry cannot be used, if it cannot.
    pub fn check(&self, name: &str) -> Result<(), UncertaintyError> {
        let finite_pos = |v: Option<f64>, what: &'static str| match v {
            Some(x) if x.is_finite() && x >= 0.0 => Ok(()),
            Some(value) => Err(UncertaintyError::OutOfRange {
                name: name.into(),
                what,
                value,
            }),
            None => Err(UncertaintyError::Missing {
                name: name.into(),
                what,
            }),
        };
        match self.dist {
            DistKind::Uniform => finite_pos(self.width, "width"),
            DistKind::Normal => {
                finite_pos(self.sigma, "sigma")?;
                if self.bound.is_some() {
                    finite_pos(self.bound, "bound")?;
                }
                Ok(())
            }
        }?;
        if !PARAMETERS.iter().any(|p| p.0 == name) {
            return Err(UncertaintyError::UnknownParameter { name: name.into() });
        }
        // a relative deviation of 100 % or more would zero or flip the parameter's sign
        let (max, why) = if name == "demod_phase" {
            (
                std::f64::consts::PI,
                "a phase deviation must stay within ±π rad",
            )
        } else {
            (
                1.0,
                "a relative deviation must stay below 100 % (value · (1 + δ) keeps its sign)",
            )
        };
        let limit = self.limit();
        if limit >= max && !(name == "demod_phase" && limit == max) {
            return Err(UncertaintyError::TooWide {
                name: name.into(),
                limit,
                why,
            });
        }
        Ok(())
    }

    /// One draw.
    pub fn draw(&self, rng: &mut Rng) -> f64 {
        match self.dist {
            DistKind::Uniform => {
                let w = self.width.unwrap_or(0.0);
                w * (2.0 * rng.uniform() - 1.0)
            }
            DistKind::Normal => {
                let (s, b) = (self.sigma.unwrap_or(0.0), self.limit());
                if s == 0.0 || b == 0.0 {
                    return 0.0;
                }
                // rejection: at most a few tries for bounds ≥ 1σ
                for _ in 0..1000 {
                    let x = s * rng.normal();
                    if x.abs() <= b {
                        return x;
                    }
                }
                0.0
            }
        }
    }
}

/// The parameters that may carry uncertainty: name, channels, what it changes.
pub const PARAMETERS: [(&str, usize, &str); 18] = [
    (
        "gap",
        1,
        "null gap h (the electrode area is kept: C0 scales as 1/h)",
    ),
    ("electrode_area", 1, "electrode area (C0 at the null gap)"),
    ("thickness", 1, "disk thickness (mass and inertia)"),
    ("density", 1, "silicon density (mass and inertia)"),
    ("damping_z", 1, "squeeze-film damping c_z"),
    ("damping_tilt", 1, "squeeze-film damping c_θ = c_φ"),
    ("k_halves", 1, "coupling of the two primary halves"),
    ("k_secondary", 1, "primary-to-secondary coupling"),
    ("k_coupling", 1, "coupling transformer's coupling"),
    ("r_half", 1, "winding resistance of a primary half"),
    ("r_secondary", 1, "secondary winding resistance"),
    ("r_control", 1, "control-winding resistance"),
    ("r_coupling", 1, "coupling-transformer winding resistance"),
    (
        "center_tap_primary",
        1,
        "source current of the primary groups",
    ),
    (
        "center_tap_lateral",
        1,
        "source current of the lateral group",
    ),
    (
        "demod_gain",
        6,
        "demodulator gain errors G_1..6 (calibration)",
    ),
    ("demod_phase", 6, "demodulator phase errors (rad, absolute)"),
    ("dac_gain", 4, "DAC/modulator gain errors u1..u4"),
];

/// The tolerances `levsim robust` uses when the plant TOML has no `[uncertainty]`.
pub fn default_tolerances() -> BTreeMap<String, Dist> {
    [
        ("gap", 0.02),
        ("electrode_area", 0.01),
        ("thickness", 0.01),
        ("density", 0.005),
        ("damping_z", 0.2),
        ("damping_tilt", 0.2),
        // ±0.1 %: the couplings are 0.995–0.998, and ±1 % would put most samples past 1
        ("k_halves", 0.001),
        ("k_secondary", 0.001),
        ("k_coupling", 0.001),
        ("r_half", 0.05),
        ("r_secondary", 0.05),
        ("r_control", 0.05),
        ("r_coupling", 0.05),
        ("center_tap_primary", 0.01),
        ("center_tap_lateral", 0.01),
        ("demod_gain", 0.01),
        ("demod_phase", 0.01),
        ("dac_gain", 0.01),
    ]
    .into_iter()
    .map(|(n, w)| (n.to_string(), Dist::uniform(w)))
    .collect()
}

/// The deviations of one sample, per parameter name (one per channel).
pub type Draws = BTreeMap<String, Vec<f64>>;

/// Draws every entry of `u` (in name order) from `rng`.
pub fn draw(u: &BTreeMap<String, Dist>, rng: &mut Rng) -> Draws {
    u.iter()
        .map(|(name, d)| {
            let n = PARAMETERS.iter().find(|p| p.0 == name).map_or(1, |p| p.1);
            (name.clone(), (0..n).map(|_| d.draw(rng)).collect())
        })
        .collect()
}

/// `base` with the deviations applied (unknown names are ignored; [`Dist::check`] refuses
/// them at load).
pub fn apply(base: &Params, draws: &Draws) -> Params {
    let mut p = base.clone();
    for (name, d) in draws {
        let x = d.first().copied().unwrap_or(0.0);
        let f = 1.0 + x;
        let t = &mut p.transformers;
        match name.as_str() {
            "gap" => {
                p.electrodes.gap_m *= f;
                p.electrodes.c_null_f /= f;
            }
            "electrode_area" => {
                p.electrodes.c_null_f *= f;
                p.electrodes.primary_area_m2 *= f;
            }
            "thickness" => p.disk.thickness_m *= f,
            "density" => p.disk.density_kg_m3 *= f,
            "damping_z" => p.electrodes.damping_z_n_s_m *= f,
            "damping_tilt" => p.electrodes.damping_tilt_n_m_s *= f,
            "k_halves" => t.k_halves *= f,
            "k_secondary" => t.k_secondary *= f,
            "k_coupling" => t.k_coupling *= f,
            "r_half" => t.r_half_ohm *= f,
            "r_secondary" => t.r_secondary_ohm *= f,
            "r_control" => t.r_control_ohm *= f,
            "r_coupling" => t.r_coupling_ohm *= f,
            "center_tap_primary" => t.center_tap_primary_a *= f,
            "center_tap_lateral" => t.center_tap_lateral_a *= f,
            "demod_gain" => {
                for (k, v) in d.iter().enumerate().take(6) {
                    p.realism.mismatch.zeta_gain[k] += v;
                }
            }
            "demod_phase" => {
                for (k, v) in d.iter().enumerate().take(6) {
                    p.realism.mismatch.demod_phase_rad[k] += v;
                }
            }
            "dac_gain" => {
                for (k, v) in d.iter().enumerate().take(4) {
                    p.realism.mismatch.u_gain[k] += v;
                }
            }
            _ => {}
        }
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_stay_within_their_bounds_and_depend_only_on_the_generator() {
        let mut u = default_tolerances();
        u.insert(
            "damping_z".into(),
            Dist {
                dist: DistKind::Normal,
                sigma: Some(0.1),
                bound: Some(0.15),
                width: None,
            },
        );
        let a = draw(&u, &mut Rng::new(7));
        let b = draw(&u, &mut Rng::new(7));
        assert_eq!(a, b);
        for _ in 0..200 {
            let d = draw(&u, &mut Rng::new(rand_seed()));
            for (name, v) in &d {
                assert!(v.iter().all(|x| x.abs() <= u[name].limit()), "{name} {v:?}");
            }
            assert_eq!(d["demod_phase"].len(), 6);
            assert_eq!(d["dac_gain"].len(), 4);
        }
        let p = apply(&Params::default(), &a);
        let f = 1.0 + a["gap"][0];
        let base = Params::default();
        assert!((p.electrodes.gap_m / base.electrodes.gap_m - f).abs() < 1e-15);
        // the gap keeps the area (C0 ∝ 1/h); the area scales C0 itself
        let area = 1.0 + a["electrode_area"][0];
        assert!(
            (p.electrodes.c_null_f * f / (area * base.electrodes.c_null_f) - 1.0).abs() < 1e-12
        );
        assert!(
            (p.electrodes.primary_area_m2 / (area * base.electrodes.primary_area_m2) - 1.0).abs()
                < 1e-12
        );
        assert_eq!(p.realism.mismatch.u_gain[3], a["dac_gain"][3]);
    }

    fn rand_seed() -> u64 {
        use std::sync::atomic::{AtomicU64, Ordering};
        static N: AtomicU64 = AtomicU64::new(1);
        N.fetch_add(1, Ordering::Relaxed)
    }

    #[test]
    fn unknown_names_and_bad_widths_are_refused_by_name() {
        assert!(Dist::uniform(0.1).check("gap").is_ok());
        let e = Dist::uniform(0.1).check("gapp").unwrap_err();
        assert_eq!(
            e,
            UncertaintyError::UnknownParameter {
                name: "gapp".into()
            }
        );
        assert!(e.to_string().contains("unknown parameter"), "{e}");
        let e = Dist::uniform(f64::NAN).check("gap").unwrap_err();
        assert!(
            matches!(e, UncertaintyError::OutOfRange { what: "width", .. }),
            "{e}"
        );
        assert!(e.to_string().contains("width"), "{e}");
        let no_sigma = Dist {
            dist: DistKind::Normal,
            width: None,
            sigma: None,
            bound: None,
        };
        assert_eq!(
            no_sigma.check("gap").unwrap_err().to_string(),
            "[uncertainty] gap: sigma is missing"
        );
        // inside "finite", but a relative deviation of 100 % or more flips the sign
        let e = Dist::uniform(1e308).check("gap").unwrap_err().to_string();
        assert_eq!(
            e,
            "[uncertainty] gap: deviations up to 1e308 are too large: a relative deviation must stay below 100 % (value · (1 + δ) keeps its sign)"
        );
        assert!(Dist::uniform(0.99).check("gap").is_ok());
        let wide_normal = Dist {
            dist: DistKind::Normal,
            width: None,
            sigma: Some(0.4),
            bound: None,
        };
        assert!(wide_normal.check("gap").is_err(), "3σ = 1.2");
        assert!(
            Dist::uniform(3.0).check("demod_phase").is_ok(),
            "absolute, rad"
        );
        assert!(Dist::uniform(4.0).check("demod_phase").is_err());
    }
}
