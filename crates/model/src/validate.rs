//! [`Params::validate`]: every plant parameter is finite, in a physical range, and the
//! parameters are consistent (README, "Reliability"). Ranges are generous, orders of
//! magnitude around the default values, so a typo (`1e300`, `nan`, a wrong sign) is named
//! at load instead of surfacing as "disk state became non-finite" later; bounded step counts
//! keep the setup computation (README, "The model") bounded in time and memory.
use nalgebra::{Cholesky, SMatrix};

use super::params::{ParamError, Params};
use super::ranges::{bounded, count, invalid, positive, FIELDS};

/// Longest simulated run any configuration or binary accepts (s): one year.
pub const MAX_RUN_S: f64 = 365.0 * 86_400.0;

/// Most integration steps per carrier period or per sample any engine accepts.
pub const MAX_STEPS: u32 = 4096;
/// Most carrier periods per DSP sample.
pub const MAX_PERIODS_PER_SAMPLE: u32 = 1000;
/// Largest ADC/DAC range, noise or fault value (V): far above any DSP's ±10 V.
pub const MAX_VOLTS: f64 = 1e3;

impl Params {
    /// Reject unphysical or inconsistent values, naming the field, its value and the range.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (name, dist) in &self.uncertainty {
            dist.check(name)?;
        }
        for f in FIELDS {
            f.range.check(f.key, (f.get)(self))?;
        }
        if self.electrodes.r0_m >= self.disk.radius_m {
            return Err(invalid(
                "electrodes.r0_m",
                self.electrodes.r0_m,
                "the electrode centroids must lie inside the disk radius",
            ));
        }
        self.validate_transformers()?;
        let s = &self.signal_chain;
        count(
            "signal_chain.carrier_periods_per_sample",
            s.carrier_periods_per_sample,
            1,
            MAX_PERIODS_PER_SAMPLE,
        )?;
        let ts = self.ts_s();
        if !(1e-6..=1.0).contains(&ts) {
            return Err(invalid(
                "signal_chain.carrier_periods_per_sample",
                s.carrier_periods_per_sample.into(),
                format!("with carrier_hz = {} the sample period is {ts:e} s; it must lie in [1 µs, 1 s]", self.transformers.carrier_hz),
            ));
        }
        let n = &self.numerics;
        count(
            "numerics.magnus_steps_per_carrier",
            n.magnus_steps_per_carrier,
            8,
            MAX_STEPS,
        )?;
        count(
            "numerics.carrier_engine_steps_per_carrier",
            n.carrier_engine_steps_per_carrier,
            4,
            MAX_STEPS,
        )?;
        count(
            "numerics.averaged_engine_steps_per_sample",
            n.averaged_engine_steps_per_sample,
            1,
            MAX_STEPS,
        )?;
        self.validate_realism_and_faults()
    }

    /// The transformers' consistency (their ranges are in [`FIELDS`]).
    fn validate_transformers(&self) -> Result<(), ParamError> {
        let t = &self.transformers;
        // The plant's clock ticks in whole ns (docs/design.md, "Services": t_ns).
        let period_ns = 1e9 / t.carrier_hz;
        if period_ns.round() < 1.0 || (period_ns - period_ns.round()).abs() > 1e-6 * period_ns {
            return Err(invalid(
                "transformers.carrier_hz",
                t.carrier_hz,
                format!("the carrier period 1/f0 = {period_ns} ns must be a whole, non-zero number of ns"),
            ));
        }
        // The winding inductance matrix of one group (README, "The model", as built in
        // electrical::GroupCircuit) must be positive definite: its magnetic energy ½ iᵀ L i
        // is positive for every current.
        let l1 = t.l_half_h;
        let ls = 4.0 * l1 / (t.turns_ratio * t.turns_ratio);
        let ms = t.k_secondary * (l1 * ls).sqrt();
        let lt =
            SMatrix::<f64, 3, 3>::new(l1, t.k_halves * l1, ms, t.k_halves * l1, l1, ms, ms, ms, ls);
        if Cholesky::new(lt).is_none() {
            return Err(invalid(
                "transformers.k_halves",
                t.k_halves,
                format!(
                    "with transformers.k_secondary = {} the winding inductance matrix is not positive definite (Cholesky fails; need 2·k_secondary² < 1 + k_halves)",
                    t.k_secondary
                ),
            ));
        }
        Ok(())
    }

    fn validate_realism_and_faults(&self) -> Result<(), ParamError> {
        let named = |(field, value, reason): (&'static str, f64, &'static str)| {
            invalid(field, value, reason)
        };
        let r = &self.realism;
        r.validate().map_err(named)?;
        positive("realism.adc.range_v", r.adc.range_v, MAX_VOLTS)?;
        positive("realism.dac.range_v", r.dac.range_v, MAX_VOLTS)?;
        bounded(
            "realism.noise_density_v_per_rt_hz",
            r.noise_density_v_per_rt_hz,
            1.0,
        )?;
        bounded("realism.drift_v_per_rt_s", r.drift_v_per_rt_s, 1.0)?;
        self.contact
            .validate(self.electrodes.gap_m)
            .map_err(named)?;
        bounded("contact.friction", self.contact.friction, 1e3)?;
        for f in &self.faults {
            f.validate().map_err(named)?;
            bounded("faults.at_s", f.at_s, MAX_RUN_S)?;
            if let Some(d) = f.duration_s {
                bounded("faults.duration_s", d, MAX_RUN_S)?;
            }
            bounded("faults.value", f.value, MAX_VOLTS)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        Params::from_toml_str(text, "x.toml")
            .expect_err(text)
            .to_string()
    }

    #[test]
    fn huge_and_non_finite_values_are_named_at_load() {
        for (text, field) in [
            ("[disk]\nradius_m = 1e300", "disk.radius_m"),
            // a denormal inductance made M_e singular and panicked (found by tests/properties.rs)
            ("[transformers]\nl_half_h = 1e-320", "transformers.l_half_h"),
            ("[realism.adc]\nrange_v = 1e308", "realism.adc.range_v"),
            ("[realism.dac]\nrange_v = 1e308", "realism.dac.range_v"),
            (
                "[realism]\nnoise_density_v_per_rt_hz = 1e307",
                "realism.noise_density_v_per_rt_hz",
            ),
            (
                "[transformers]\ncarrier_hz = 1e12",
                "transformers.carrier_hz",
            ),
            (
                "[transformers]\ncarrier_hz = 30e3",
                "transformers.carrier_hz",
            ),
            (
                "[numerics]\nmagnus_steps_per_carrier = 4000000000",
                "numerics.magnus_steps_per_carrier",
            ),
            (
                "[signal_chain]\ncarrier_periods_per_sample = 4000000000",
                "signal_chain.carrier_periods_per_sample",
            ),
            (
                "[[faults]]\nat_s = 1.0\nkind = \"stuck\"\nvalue = 1e308",
                "faults.value",
            ),
        ] {
            let e = err(text);
            assert!(e.contains(field), "{text}: {e}");
            assert_eq!(e.lines().count(), 1, "{e}");
        }
    }

    #[test]
    fn a_non_positive_definite_inductance_matrix_is_rejected() {
        let e = err("[transformers]\nk_halves = 0.5\nk_secondary = 0.9");
        assert!(
            e.contains("transformers.k_halves") && e.contains("positive definite"),
            "{e}"
        );
        // 2·0.7² = 0.98 < 1.5: fine
        Params::from_toml_str("[transformers]\nk_halves = 0.5\nk_secondary = 0.7", "x")
            .expect("positive definite");
    }
}
