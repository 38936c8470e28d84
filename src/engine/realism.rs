//! Sensor and actuator realism (issue 8), all off by default, seeded: ADC and DAC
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
use super::{Engine, EngineKind, Initial, PlantOutput};
use crate::model::system::CoupledSystem;
use crate::rng::Rng;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// An ADC or DAC: range ±`range_v`, `bits` resolution, saturating.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Converter {
    pub enabled: bool,
    pub bits: u32,
    pub range_v: f64,
}

impl Default for Converter {
    fn default() -> Self {
        Self {
            enabled: false,
            bits: 16,
            range_v: 10.0,
        }
    }
}

impl Converter {
    /// Least significant bit (V).
    pub fn lsb(&self) -> f64 {
        2.0 * self.range_v / 2f64.powi(self.bits as i32)
    }

    /// Saturate and quantize (identity when disabled).
    pub fn convert(&self, v: f64) -> f64 {
        if !self.enabled {
            return v;
        }
        let lsb = self.lsb();
        (v.clamp(-self.range_v, self.range_v) / lsb).round() * lsb
    }
}

/// Per-channel transduction mismatch.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Mismatch {
    /// Relative gain error of each demodulator G_1..6.
    pub zeta_gain: [f64; 6],
    /// Relative gain error of each DAC/modulator channel u1..u4.
    pub u_gain: [f64; 4],
    /// Phase error added to each demodulation phase φ_s,1..6 (rad).
    pub demod_phase_rad: [f64; 6],
}

impl Mismatch {
    pub fn is_zero(&self) -> bool {
        self.zeta_gain
            .iter()
            .chain(&self.u_gain)
            .chain(&self.demod_phase_rad)
            .all(|v| *v == 0.0)
    }
}

/// The `[realism]` section of the plant parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Realism {
    /// Seed of the noise, drift and fault-burst generators.
    pub seed: u64,
    pub adc: Converter,
    pub dac: Converter,
    /// White noise on ζ, one-sided density (V/√Hz); 0 = off.
    pub noise_density_v_per_rt_hz: f64,
    /// Offset random walk on ζ (V/√s); 0 = off.
    pub drift_v_per_rt_s: f64,
    /// Extra actuation delay (samples, may be fractional); 0 = off.
    pub delay_samples: f64,
    pub mismatch: Mismatch,
}

impl Default for Realism {
    fn default() -> Self {
        Self {
            seed: 1,
            adc: Converter::default(),
            dac: Converter::default(),
            noise_density_v_per_rt_hz: 0.0,
            drift_v_per_rt_s: 0.0,
            delay_samples: 0.0,
            mismatch: Mismatch::default(),
        }
    }
}

impl Realism {
    /// Everything off: the plant is the ideal model.
    pub fn is_off(&self) -> bool {
        !self.adc.enabled
            && !self.dac.enabled
            && self.noise_density_v_per_rt_hz == 0.0
            && self.drift_v_per_rt_s == 0.0
            && self.delay_samples == 0.0
            && self.mismatch.is_zero()
    }

    /// A realistic rig: 16-bit ADC and DAC over ±10 V, 20 µV/√Hz noise (σ ≈ 1 mV, ≈ 17 nm
    /// of z), 50 µV/√s drift, half a sample of extra delay, 1 % gain and 10 mrad phase errors.
    pub fn realistic(seed: u64) -> Self {
        let on = Converter {
            enabled: true,
            ..Converter::default()
        };
        Self {
            seed,
            adc: on,
            dac: on,
            noise_density_v_per_rt_hz: 20e-6,
            drift_v_per_rt_s: 50e-6,
            delay_samples: 0.5,
            mismatch: Mismatch {
                zeta_gain: [0.01, -0.01, 0.005, -0.008, 0.01, -0.005],
                u_gain: [0.01, -0.005, -0.01, 0.008],
                demod_phase_rad: [0.01, -0.01, 0.005, -0.008, 0.01, -0.005],
            },
        }
    }

    /// Reject unusable settings, naming the field.
    pub fn validate(&self) -> Result<(), (&'static str, f64, &'static str)> {
        for (f, c) in [("realism.adc", &self.adc), ("realism.dac", &self.dac)] {
            if !(1..=32).contains(&c.bits) {
                return Err((f, c.bits as f64, "bits must be 1..=32"));
            }
            if !(c.range_v.is_finite() && c.range_v > 0.0) {
                return Err((f, c.range_v, "range_v must be positive"));
            }
        }
        for (f, v) in [
            (
                "realism.noise_density_v_per_rt_hz",
                self.noise_density_v_per_rt_hz,
            ),
            ("realism.drift_v_per_rt_s", self.drift_v_per_rt_s),
            ("realism.delay_samples", self.delay_samples),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((f, v, "must be a finite number ≥ 0"));
            }
        }
        if self.delay_samples > 1000.0 {
            return Err((
                "realism.delay_samples",
                self.delay_samples,
                "at most 1000 samples",
            ));
        }
        let m = &self.mismatch;
        for v in m.zeta_gain.iter().chain(&m.u_gain) {
            if !(v.is_finite() && v.abs() < 0.5) {
                return Err((
                    "realism.mismatch",
                    *v,
                    "gain errors must lie in (−0.5, 0.5)",
                ));
            }
        }
        for v in &m.demod_phase_rad {
            if !(v.is_finite() && v.abs() < 0.5) {
                return Err((
                    "realism.mismatch.demod_phase_rad",
                    *v,
                    "must lie in (−0.5, 0.5) rad",
                ));
            }
        }
        Ok(())
    }
}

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

/// Build the plant engine with the realism of `sys.params.realism` (the ideal engine when
/// it is all off).
pub fn build(kind: EngineKind, sys: &CoupledSystem, initial: &Initial) -> Box<dyn Engine> {
    let cfg = sys.params.realism.clone();
    if cfg.is_off() {
        return super::build(kind, sys, None, initial);
    }
    let plant_sys = mismatched_system(sys, &cfg.mismatch);
    let inner = super::build(kind, &plant_sys, None, initial);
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

/// The cross-coupling created by mismatch in the decoupled plant P̃ = M P N − M P_ft N at
/// `freq_hz`: the largest off-pattern |P̃| entry relative to its row maximum, for the
/// nominal plant and for the plant with `m` (DAC gain errors scale Γ's columns, the
/// demodulator gain and phase errors enter the sampled model through the mismatched
/// system). The feedthrough model is the nominal one, as the controller cancels it.
pub fn mismatch_coupling(sys: &CoupledSystem, m: &Mismatch, freq_hz: f64) -> (f64, f64) {
    use crate::model::analysis::{decoupled_plant, off_pattern_ratio};
    use crate::model::linearize::carrier_sampled;
    let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
    let w = 2.0 * std::f64::consts::PI * freq_hz;
    let ft = carrier_sampled(sys, steps, true);
    let nominal = carrier_sampled(sys, steps, false);
    let mut mis = carrier_sampled(&mismatched_system(sys, m), steps, false);
    for j in 0..4 {
        let g = 1.0 + m.u_gain[j];
        mis.gamma.column_mut(j).scale_mut(g);
    }
    (
        off_pattern_ratio(&decoupled_plant(&nominal, &ft, w)),
        off_pattern_ratio(&decoupled_plant(&mis, &ft, w)),
    )
}

#[cfg(test)]
mod coupling_tests {
    use super::*;
    use crate::model::params::Params;

    #[test]
    fn mismatch_mixes_the_decoupled_plant() {
        let mut p = Params::default();
        p.numerics.magnus_steps_per_carrier = 64;
        let sys = CoupledSystem::new(&p).unwrap();
        let m = Realism::realistic(1).mismatch;
        let (nominal, mismatched) = mismatch_coupling(&sys, &m, 1.0);
        println!("off-pattern |P̃| at 1 Hz: nominal {nominal:.2e}, with 1 % / 10 mrad mismatch {mismatched:.2e}");
        assert!(
            mismatched > 10.0 * nominal.max(1e-6),
            "{nominal} {mismatched}"
        );
        assert!(mismatched < 0.5);
        // and the mismatched system's offsets differ from the nominal ones
        let ms = mismatched_system(&sys, &m);
        assert!(ms.setup.zeta_trim_v != sys.setup.zeta_trim_v);
        assert_eq!(
            sys.setup.offsets_for(&sys.setup.phi_s, &sys.setup.gains),
            sys.setup.zeta_trim_v
        );
    }
}
