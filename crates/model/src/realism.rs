//! The `[realism]` section of the plant parameters: ADC and DAC, noise, drift, actuation
//! delay and transduction mismatch, all off by default and seeded. The engine wrapper that
//! applies it is `engine::realism` (its conventions are documented there and in
//! docs/faults.md).
use serde::{Deserialize, Serialize};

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
