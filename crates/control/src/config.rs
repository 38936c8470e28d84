//! A controller file (TOML or JSON): the reference controller's configuration, defaults as in
//! the README, "The reference controller", or a state-space law in its place.
use super::lti::{Factor, TransferFunction};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::Path;

/// A controller file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read the controller file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("invalid controller setting `{field}`: {reason}")]
    Invalid { field: String, reason: String },
}

/// The SISO loops of Fig. 8.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Loops {
    /// G_z (eq. 14).
    pub g_z: TransferFunction,
    /// G_φ (eq. 15).
    pub g_phi: TransferFunction,
    /// G_θ (eq. 15).
    pub g_theta: TransferFunction,
    /// Lateral gains G_x, G_y (eq. 16).
    pub g_x: f64,
    pub g_y: f64,
    /// A lateral compensator C(s) in both lateral loops, r_φ = G_x C(r_x − v_x) and
    /// r_θ = G_y C(r_y − v_y); 1 (eq. 16's static gains) unless given.
    #[serde(skip_serializing_if = "TransferFunction::is_unity")]
    pub lateral: TransferFunction,
}

/// The paper's tilt compensator (eq. 15) with gain k.
pub fn tilt_compensator(k: f64) -> TransferFunction {
    let wn = 0.4 * PI;
    TransferFunction {
        gain: k,
        factors: vec![
            Factor {
                num: vec![14.0 * PI],
                den: vec![1.0, 14.0 * PI],
            },
            Factor {
                num: vec![1.0, 0.2 * wn, wn * wn],
                den: vec![1.0, 2.0 * wn, wn * wn],
            },
            Factor {
                num: vec![1.0, 3.0],
                den: vec![1.0, -3.0],
            },
        ],
    }
}

/// The paper's vertical compensator (eq. 14) with gain k.
pub fn vertical_compensator(k: f64) -> TransferFunction {
    TransferFunction {
        gain: k,
        factors: vec![Factor {
            num: vec![200.0 * PI],
            den: vec![1.0, 200.0 * PI],
        }],
    }
}

impl Default for Loops {
    fn default() -> Self {
        // K_tilt = 5: with the printed K = 1 the tilt loops of this model are unstable
        // (README, "The reference controller"); the paper reports "minor adjustments to the gains".
        Self {
            g_z: vertical_compensator(4.0),
            g_phi: tilt_compensator(5.0),
            g_theta: tilt_compensator(5.0),
            g_x: 1.0,
            g_y: -1.0,
            lateral: TransferFunction::gain(1.0),
        }
    }
}

/// Set points of the decoupled outputs (V).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct References {
    pub r_z_v: f64,
    pub r_x_v: f64,
    pub r_y_v: f64,
}

/// Pulse disturbances summed into u_z, u_φ, u_θ (Sec. VI, Fig. 10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Disturbance {
    /// Pulse height (V).
    pub amplitude_v: f64,
    /// Pulse width (s).
    pub width_s: f64,
    /// Start time of each pulse (s).
    pub start_s: Vec<f64>,
    /// Channel of each pulse: "z", "phi" or "theta".
    pub channel: Vec<String>,
}

impl Default for Disturbance {
    fn default() -> Self {
        Self {
            amplitude_v: 0.2,
            width_s: 0.05,
            start_s: vec![0.2, 2.2, 4.2],
            channel: vec!["z".into(), "phi".into(), "theta".into()],
        }
    }
}

impl Disturbance {
    /// No pulses.
    pub fn none() -> Self {
        Self {
            start_s: vec![],
            channel: vec![],
            ..Self::default()
        }
    }

    /// [d_z, d_φ, d_θ] at time t (V).
    pub fn at(&self, t_s: f64) -> [f64; 3] {
        let mut d = [0.0; 3];
        for (start, ch) in self.start_s.iter().zip(&self.channel) {
            if t_s >= *start && t_s < start + self.width_s {
                if let Some(i) = channel_index(ch) {
                    d[i] += self.amplitude_v;
                }
            }
        }
        d
    }
}

/// The index in [d_z, d_φ, d_θ] of a pulse channel name.
pub fn channel_index(name: &str) -> Option<usize> {
    match name {
        "z" => Some(0),
        "phi" => Some(1),
        "theta" => Some(2),
        _ => None,
    }
}

/// The feedthrough filter H_fwd.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Feedthrough {
    /// Cancel the feedthrough before the law (eq. 12); `false` leaves it in the
    /// measurements, for a law that accounts for it itself.
    pub enabled: bool,
    /// A taps file written by `levsim identify` (JSON); without it the taps are the
    /// Markov parameters of the model's P_ft.
    pub taps_file: Option<String>,
    /// Number of taps H_1..H_n taken from the model when no file is given.
    pub model_taps: usize,
}

impl Default for Feedthrough {
    fn default() -> Self {
        Self {
            enabled: true,
            taps_file: None,
            model_taps: 40,
        }
    }
}

/// The lift-off sequence: start from the resting measurements and ramp the
/// references to the configured set points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Liftoff {
    pub enabled: bool,
    /// Wait this long (s) at the resting references before the ramp.
    pub delay_s: f64,
    /// Ramp time from the resting measurements to the set points (s), smooth (cosine).
    pub ramp_s: f64,
    /// Trim offset at the start of the ramp (V), ramped to ū with the references; absent =
    /// ū throughout. Near a plate the bias charges pull the disk down hard, so lifting it
    /// needs a larger trim than centring it.
    pub trim_start_v: Option<f64>,
}

impl Default for Liftoff {
    fn default() -> Self {
        Self {
            enabled: false,
            delay_s: 0.05,
            ramp_s: 1.0,
            trim_start_v: None,
        }
    }
}

impl Liftoff {
    /// Fraction of the way from rest to the set points at time t (0 → 1).
    pub fn progress(&self, t_s: f64) -> f64 {
        let x = ((t_s - self.delay_s) / self.ramp_s).clamp(0.0, 1.0);
        0.5 - 0.5 * (std::f64::consts::PI * x).cos()
    }
}

/// A controller file: the law — the reference loops of Fig. 8, or a state-space law of any
/// structure — and what surrounds it (canceller, set points, lift-off, pulses, DAC limit).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// The reference loops (used when there is no `state_space`).
    pub loops: Loops,
    /// A MIMO state-space law in place of the loops.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state_space: Option<super::state_space::StateSpaceSpec>,
    pub references: References,
    pub disturbance: Disturbance,
    pub feedthrough: Feedthrough,
    pub liftoff: Liftoff,
    /// Identification signals added inside the loop (off by default).
    pub excitation: super::excitation::Excitation,
    /// DAC range ±dac_limit_v (V).
    pub dac_limit_v: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            loops: Loops::default(),
            state_space: None,
            references: References::default(),
            disturbance: Disturbance::default(),
            feedthrough: Feedthrough::default(),
            liftoff: Liftoff::default(),
            excitation: Default::default(),
            dac_limit_v: 10.0,
        }
    }
}

impl ControllerConfig {
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let c: ControllerConfig =
            levsim_base::config_text::from_toml_exact(text).map_err(|message| {
                ConfigError::Parse {
                    path: origin.into(),
                    message,
                }
            })?;
        c.validate()?;
        Ok(c)
    }

    /// The same file in JSON (a `.json` controller file).
    pub fn from_json_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let c: ControllerConfig = serde_json::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        c.validate()?;
        Ok(c)
    }

    /// A controller file, TOML or (by its `.json` extension) JSON; `None`: the defaults.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            None => Ok(Self::default()),
            Some(p) => {
                let text = levsim_base::files::read_text(p, levsim_base::files::MAX_CONFIG_BYTES)
                    .map_err(|source| ConfigError::Read {
                    path: p.display().to_string(),
                    source,
                })?;
                let origin = p.display().to_string();
                if p.extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("json"))
                {
                    Self::from_json_str(&text, &origin)
                } else {
                    Self::from_toml_str(&text, &origin)
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_through_toml() {
        let c = ControllerConfig::default();
        let text = toml::to_string(&c).unwrap();
        assert_eq!(ControllerConfig::from_toml_str(&text, "t").unwrap(), c);
    }

    #[test]
    fn pulses_follow_the_paper() {
        let d = Disturbance::default();
        assert_eq!(d.at(0.1), [0.0; 3]);
        assert_eq!(d.at(0.21), [0.2, 0.0, 0.0]);
        assert_eq!(d.at(2.249), [0.0, 0.2, 0.0]);
        assert_eq!(d.at(4.25), [0.0; 3]);
    }

    #[test]
    fn bad_settings_are_named() {
        let e = ControllerConfig::from_toml_str("[disturbance]\nchannel=[\"q\",\"z\",\"z\"]", "c")
            .unwrap_err();
        assert!(e.to_string().contains("disturbance.channel"), "{e}");
        let e = ControllerConfig::from_toml_str("dac_limit_v = -1.0", "c").unwrap_err();
        assert!(e.to_string().contains("dac_limit_v"), "{e}");
        let e = ControllerConfig::from_toml_str("[loops]\nk = 1", "c").unwrap_err();
        assert!(e.to_string().contains("unknown field"), "{e}");
    }
}
