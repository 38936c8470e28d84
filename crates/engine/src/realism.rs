//! Sensor and actuator realism, all off by default, seeded: ADC and DAC
//! (range, resolution, saturation), white measurement noise and offset drift on ζ,
//! extra actuation delay, and per-pair transduction mismatch (DAC gain errors, demodulator
//! gain and phase errors).
//!
//! Conventions (docs/faults.md):
//! - noise: `noise_density_v_per_rt_hz` is a one-sided density n over the DSP's Nyquist
//!   band, per-sample σ = n·√(fs/2), fs = 1/ts; drawn once per sample and held.
//! - drift: a random walk of each channel's offset, step σ = `drift_v_per_rt_s`·√ts.
//! - delay: `delay_samples` = n + f (n integer, 0 ≤ f < 1): over tick k the plant applies
//!   u[k−n−1] for the first f·ts and u[k−n] for the rest. The carrier and averaged engines
//!   switch at the nearest integration sub-step (ts/40 and ts/8); the sampled engine blends
//!   the two commands, (1−f)·u[k−n] + f·u[k−n−1] (exact to first order in ts·ω).
//! - mismatch: relative gain errors ε (gain · (1 + ε)) on each DAC channel (the whole
//!   voltage, trim included) and on each demodulator G_k, and phase errors (rad) added to
//!   φ_s,k. The plant is built with the mismatched demodulators; the controller keeps the
//!   nominal model. The measurement offsets are taken as calibrated at the real trim (as
//!   the rig's offset removal is): only the dynamic effect of the mismatch remains.
use super::{Engine, EngineKind, PlantOutput};
use levsim_base::rng::Rng;
use levsim_model::system::CoupledSystem;
use std::collections::VecDeque;

pub use levsim_model::realism::{Converter, Mismatch, Realism};

/// The plant's system with the demodulator mismatch applied; its `zeta_trim_v` are the
/// offsets of the mismatched demodulators.
pub fn mismatched_system(sys: &CoupledSystem, m: &Mismatch) -> CoupledSystem {
    let mut s = sys.clone();
    for k in 0..6 {
        s.setup.phi_s[k] += m.demod_phase_rad[k];
        s.setup.gains[k] *= 1.0 + m.zeta_gain[k];
    }
    s.setup.zeta_trim_v = s.setup.offsets_for(&s.setup.phi_s, &s.setup.gains);
    s
}

/// An engine seen through the realistic signal chain.
pub struct Realistic {
    inner: Box<dyn Engine>,
    cfg: Realism,
    rng: Rng,
    sigma: f64,
    drift_step: f64,
    /// Offset change of the mismatched demodulators, removed (calibrated offsets).
    offset_fix: [f64; 6],
    noise: [f64; 6],
    drift: [f64; 6],
    /// DAC outputs, newest last.
    hist: VecDeque<[f64; 4]>,
    trim: [f64; 4],
}

impl Realistic {
    fn draw(&mut self) {
        for k in 0..6 {
            if self.sigma > 0.0 {
                self.noise[k] = self.sigma * self.rng.normal();
            }
            if self.drift_step > 0.0 {
                self.drift[k] += self.drift_step * self.rng.normal();
            }
        }
    }

    /// The DAC: saturate, quantize, gain error (V).
    pub fn dac(&self, u_c: &[f64; 4]) -> [f64; 4] {
        std::array::from_fn(|i| self.cfg.dac.convert(u_c[i]) * (1.0 + self.cfg.mismatch.u_gain[i]))
    }
}

/// Any engine seen through the realistic signal chain of `sys.params.realism`: `inner`
/// builds the ideal engine on the system it is given (the demodulator-mismatched one when
/// mismatch is on). With realism off this is `inner(sys)`.
pub fn with_realism(
    sys: &CoupledSystem,
    inner: impl FnOnce(&CoupledSystem) -> Box<dyn Engine>,
) -> Box<dyn Engine> {
    let cfg = sys.params.realism.clone();
    if cfg.is_off() {
        return inner(sys);
    }
    let plant_sys = mismatched_system(sys, &cfg.mismatch);
    let inner = inner(&plant_sys);
    let offset_fix =
        std::array::from_fn(|k| plant_sys.setup.zeta_trim_v[k] - sys.setup.zeta_trim_v[k]);
    let fs = 1.0 / sys.ts;
    let mut r = Realistic {
        inner,
        rng: Rng::new(cfg.seed),
        sigma: cfg.noise_density_v_per_rt_hz * (fs / 2.0).sqrt(),
        drift_step: cfg.drift_v_per_rt_s * sys.ts.sqrt(),
        offset_fix,
        noise: [0.0; 6],
        drift: [0.0; 6],
        hist: VecDeque::new(),
        trim: sys.trim_command(),
        cfg,
    };
    r.draw();
    Box::new(r)
}

impl Engine for Realistic {
    fn kind(&self) -> EngineKind {
        self.inner.kind()
    }

    fn step(&mut self, u_c: &[f64; 4]) {
        let u = self.dac(u_c);
        let d = self.cfg.delay_samples;
        if d == 0.0 {
            self.inner.step(&u);
        } else {
            let n = d.floor() as usize;
            let f = d - n as f64;
            self.hist.push_back(u);
            while self.hist.len() > n + 2 {
                self.hist.pop_front();
            }
            let len = self.hist.len();
            let at = |back: usize| {
                if back < len {
                    self.hist[len - 1 - back]
                } else {
                    self.trim
                }
            };
            let (new, old) = (at(n), at(n + 1));
            if f == 0.0 {
                self.inner.step(&new);
            } else {
                self.inner.step_split(&old, &new, f);
            }
        }
        self.draw();
    }

    fn step_split(&mut self, first: &[f64; 4], second: &[f64; 4], frac: f64) {
        let (a, b) = (self.dac(first), self.dac(second));
        self.inner.step_split(&a, &b, frac);
        self.draw();
    }

    fn output(&self) -> PlantOutput {
        let mut out = self.inner.output();
        for k in 0..6 {
            let v = out.zeta[k] - self.offset_fix[k] + self.drift[k] + self.noise[k];
            out.zeta[k] = self.cfg.adc.convert(v);
        }
        out
    }

    fn time_s(&self) -> f64 {
        self.inner.time_s()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converters_quantize_and_saturate() {
        let c = Converter {
            enabled: true,
            bits: 16,
            range_v: 10.0,
        };
        assert!((c.lsb() - 20.0 / 65536.0).abs() < 1e-15);
        assert_eq!(c.convert(25.0), 10.0);
        assert_eq!(c.convert(-1e9), -10.0);
        let v = c.convert(1.234567);
        assert!((v - 1.234567).abs() <= c.lsb() / 2.0);
        assert_eq!((v / c.lsb()).fract(), 0.0);
        assert_eq!(Converter::default().convert(1.234567), 1.234567);
    }

    #[test]
    fn realistic_settings_validate_and_off_is_off() {
        assert!(Realism::default().is_off());
        Realism::realistic(3).validate().unwrap();
        let r = Realism {
            delay_samples: -1.0,
            ..Realism::default()
        };
        assert_eq!(r.validate().unwrap_err().0, "realism.delay_samples");
    }
}
