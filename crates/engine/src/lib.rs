//! Plant engines behind one trait (docs/design.md): `sampled` (Φ, Γ, C),
//! `averaged` (the dynamic-phasor nonlinear twin) and `carrier` (the nonlinear coupled
//! system at sub-carrier resolution). Every engine produces ζ exactly as the DSP samples
//! it, measurement offsets included, plus the truth a DSP cannot see.
//!
//! May use: levsim-base, levsim-model. Feature `clap`: [`EngineKind`] as a command-line value.
pub mod averaged;
pub mod carrier;
pub mod contact;
pub mod etd;
pub mod kernel;
pub mod levitation;
pub mod realism;
pub mod sampled;

use levsim_model::geometry::COORD_NAMES;
use levsim_model::linearize::SampledModel;
use levsim_model::system::CoupledSystem;

/// The engine choice of `--engine`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum EngineKind {
    Sampled,
    Averaged,
    Carrier,
}

impl EngineKind {
    /// Every engine, in `--engine`'s order.
    pub const ALL: [EngineKind; 3] = [
        EngineKind::Sampled,
        EngineKind::Averaged,
        EngineKind::Carrier,
    ];

    /// The engine named `name` (the inverse of [`EngineKind::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    pub fn name(self) -> &'static str {
        match self {
            EngineKind::Sampled => "sampled",
            EngineKind::Averaged => "averaged",
            EngineKind::Carrier => "carrier",
        }
    }
    /// The code published in `PlantStatus::engine`.
    pub fn code(self) -> u32 {
        self as u32
    }
}

/// What an engine reports after each step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlantOutput {
    /// ζ1–ζ6 as sampled by the DSP, offsets included (V).
    pub zeta: [f64; 6],
    /// q = [x, y, z, θ, φ] (m, rad).
    pub q: [f64; 5],
    /// q̇ (m/s, rad/s).
    pub q_dot: [f64; 5],
    /// Carrier amplitude of each primary electrode's voltage [E1, E11, …, E14] (V).
    pub electrode_amplitude_v: [f64; 8],
    /// Mean ΔF_k of each primary pair over the last period (N).
    pub pair_force_n: [f64; 4],
    /// The disk touches a plate.
    pub touchdown: bool,
}

/// One plant engine: advances one DSP period with the command held (zero-order hold).
pub trait Engine: Send {
    fn kind(&self) -> EngineKind;
    /// Advance [t_k, t_{k+1}] with the DAC voltages `u_c` = ū + u held (V).
    fn step(&mut self, u_c: &[f64; 4]);
    /// Advance one DSP period applying `first` for the first `frac`·ts and `second` for
    /// the rest (extra actuation delay). The default blends the two commands, which is
    /// exact to first order in ts·ω; the nonlinear engines switch at a sub-step.
    fn step_split(&mut self, first: &[f64; 4], second: &[f64; 4], frac: f64) {
        let u: [f64; 4] = std::array::from_fn(|i| frac * first[i] + (1.0 - frac) * second[i]);
        self.step(&u);
    }
    /// The output at the current sample time.
    fn output(&self) -> PlantOutput;
    /// Simulated time since the start (s).
    fn time_s(&self) -> f64;
}

/// The initial disk state: offsets of q (and q̇) from the equilibrium.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Initial {
    pub q: [f64; 5],
    pub q_dot: [f64; 5],
    /// Start resting flat on the bottom plate (z at the contact limit; the offsets in `q`
    /// add to it). Carrier and averaged engines only.
    pub rest: bool,
}

impl std::str::FromStr for Initial {
    type Err = String;
    /// `z=2e-6,phi=1e-5` (m, rad); rates as `dz=…`; `rest` starts on the bottom plate.
    fn from_str(text: &str) -> Result<Self, String> {
        let mut init = Initial::default();
        for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            if item == "rest" {
                init.rest = true;
                continue;
            }
            let (key, value) = item
                .split_once('=')
                .ok_or_else(|| format!("--initial: expected name=value, got {item:?}"))?;
            let v: f64 = value
                .trim()
                .parse()
                .map_err(|_| format!("--initial: {key} = {value:?} is not a number"))?;
            // offsets and rates of a disk in a 134 µm gap: 1 m (rad, per s) is far beyond any
            // state the model can hold
            if !(v.is_finite() && v.abs() <= 1.0) {
                return Err(format!(
                    "--initial: {key} = {value} must be a finite number in [-1, 1] (m, rad, m/s, rad/s)"
                ));
            }
            let key = key.trim();
            let (name, rate) = match key.strip_prefix('d') {
                Some(rest) if COORD_NAMES.contains(&rest) => (rest, true),
                _ => (key, false),
            };
            let i = COORD_NAMES.iter().position(|n| *n == name).ok_or_else(|| {
                format!("--initial: unknown coordinate {key:?} (x, y, z, theta, phi, dx, …)")
            })?;
            if rate {
                init.q_dot[i] = v;
            } else {
                init.q[i] = v;
            }
        }
        Ok(init)
    }
}

impl std::fmt::Display for Initial {
    /// The text [`Initial::from_str`] reads back exactly: `rest` and the non-zero offsets
    /// and rates, each float in its shortest round-trip form.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut items = Vec::new();
        if self.rest {
            items.push("rest".to_string());
        }
        for (i, name) in COORD_NAMES.iter().enumerate() {
            if self.q[i].to_bits() != 0 {
                items.push(format!("{name}={:e}", self.q[i]));
            }
            if self.q_dot[i].to_bits() != 0 {
                items.push(format!("d{name}={:e}", self.q_dot[i]));
            }
        }
        f.write_str(&items.join(","))
    }
}

/// Build the plant engine of `kind`, as the plant process runs it: with the sensor and
/// actuator realism of `sys.params.realism` (and, on the nonlinear engines, the landing
/// stops of `[contact]`). Replay's resimulation and identification use the same.
pub fn build(kind: EngineKind, sys: &CoupledSystem, initial: &Initial) -> Box<dyn Engine> {
    realism::with_realism(sys, |s| build_ideal(kind, s, None, initial))
}

/// The ideal engine (no realism); `sampled`: a sampled model to use instead of linearizing.
pub fn build_ideal(
    kind: EngineKind,
    sys: &CoupledSystem,
    sampled: Option<&SampledModel>,
    initial: &Initial,
) -> Box<dyn Engine> {
    match kind {
        EngineKind::Sampled => {
            let model = sampled.cloned().unwrap_or_else(|| {
                levsim_model::linearize::carrier_sampled(
                    sys,
                    sys.params.numerics.magnus_steps_per_carrier as usize,
                    false,
                )
            });
            Box::new(sampled::SampledEngine::new(sys, model, initial))
        }
        EngineKind::Averaged => Box::new(averaged::AveragedEngine::new(sys, initial)),
        EngineKind::Carrier => Box::new(carrier::CarrierEngine::new(sys, initial)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn initial_prints_text_that_reads_back_bit_for_bit() {
        let i = Initial {
            q: [0.1 + 0.2, 0.0, -1.0 / 3.0 * 1e-6, 0.0, -0.0],
            q_dot: [0.0, 7.25e-9, 0.0, 0.0, 1e-300],
            rest: true,
        };
        let back: Initial = i.to_string().parse().unwrap();
        assert_eq!(back.rest, i.rest);
        for k in 0..5 {
            assert_eq!(back.q[k].to_bits(), i.q[k].to_bits(), "q[{k}] from {i}");
            assert_eq!(
                back.q_dot[k].to_bits(),
                i.q_dot[k].to_bits(),
                "dq[{k}] from {i}"
            );
        }
        assert_eq!(Initial::default().to_string(), "");
    }

    #[test]
    fn initial_parses_and_rejects() {
        let i: Initial = "z=2e-6, phi=1e-5,dx=1e-4".parse().unwrap();
        assert_eq!(i.q[2], 2e-6);
        assert_eq!(i.q[4], 1e-5);
        assert_eq!(i.q_dot[0], 1e-4);
        assert!("w=1"
            .parse::<Initial>()
            .unwrap_err()
            .contains("unknown coordinate"));
        assert!("z=abc"
            .parse::<Initial>()
            .unwrap_err()
            .contains("not a number"));
        assert!("z".parse::<Initial>().is_err());
        for bad in ["z=1e300", "phi=nan", "dz=inf"] {
            let e = bad.parse::<Initial>().unwrap_err();
            assert!(e.contains("[-1, 1]"), "{bad}: {e}");
        }
    }
}
