//! [`Params::validate`]: every plant parameter is finite, in a physical range, and the
//! parameters are consistent (README, "Reliability"). Ranges are generous, orders of
//! magnitude around the default values, so a typo (`1e300`, `nan`, a wrong sign) is named
//! at load instead of surfacing as "disk state became non-finite" later; bounded step counts
//! keep the setup computation (README, "The model") bounded in time and memory.
use std::borrow::Cow;

use nalgebra::{Cholesky, SMatrix};

use super::params::{ParamError, Params};

/// Longest simulated run any configuration or binary accepts (s): one year.
pub const MAX_RUN_S: f64 = 365.0 * 86_400.0;

/// Most integration steps per carrier period or per sample any engine accepts.
pub const MAX_STEPS: u32 = 4096;
/// Most carrier periods per DSP sample.
pub const MAX_PERIODS_PER_SAMPLE: u32 = 1000;
/// Largest ADC/DAC range, noise or fault value (V): far above any DSP's ±10 V.
pub const MAX_VOLTS: f64 = 1e3;

fn invalid(field: &'static str, value: f64, reason: impl Into<Cow<'static, str>>) -> ParamError {
    ParamError::Invalid {
        field,
        value,
        reason: reason.into(),
    }
}

/// How far below its upper bound a positive value may go: 20 decades keeps every value a
/// normal f64 whose products (e.g. L1·Ls) neither underflow nor overflow.
const DECADES: f64 = 1e-20;

/// `value` finite and in [hi·1e-20, hi].
fn positive(field: &'static str, value: f64, hi: f64) -> Result<(), ParamError> {
    let lo = hi * DECADES;
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(invalid(
            field,
            value,
            format!("must be a finite number in [{lo:e}, {hi:e}]"),
        ))
    }
}

/// A coupling coefficient, in (0, 1).
fn coupling(field: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value > 0.0 && value < 1.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            value,
            "a coupling coefficient must lie strictly between 0 and 1",
        ))
    }
}

/// A whole count in [lo, hi].
fn count(field: &'static str, value: u32, lo: u32, hi: u32) -> Result<(), ParamError> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(invalid(
            field,
            value.into(),
            format!("must be a whole number in [{lo}, {hi}]"),
        ))
    }
}

/// |value| ≤ hi and finite.
fn bounded(field: &'static str, value: f64, hi: f64) -> Result<(), ParamError> {
    if value.is_finite() && value.abs() <= hi {
        Ok(())
    } else {
        Err(invalid(
            field,
            value,
            format!("must be a finite number in [-{hi:e}, {hi:e}]"),
        ))
    }
}

impl Params {
    /// Reject unphysical or inconsistent values, naming the field, its value and the range.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (name, dist) in &self.uncertainty {
            dist.check(name)?;
        }
        let d = &self.disk;
        positive("disk.radius_m", d.radius_m, 1.0)?;
        positive("disk.thickness_m", d.thickness_m, 0.1)?;
        positive("disk.density_kg_m3", d.density_kg_m3, 1e5)?;
        positive("disk.gravity_m_s2", d.gravity_m_s2, 1e3)?;
        let e = &self.electrodes;
        positive("electrodes.gap_m", e.gap_m, 0.1)?;
        positive("electrodes.c_null_f", e.c_null_f, 1e-3)?;
        positive("electrodes.r0_m", e.r0_m, 1.0)?;
        positive("electrodes.primary_area_m2", e.primary_area_m2, 1.0)?;
        positive("electrodes.lateral_width_m", e.lateral_width_m, 1.0)?;
        positive("electrodes.lateral_overlap_m", e.lateral_overlap_m, 1.0)?;
        positive("electrodes.damping_z_n_s_m", e.damping_z_n_s_m, 1e9)?;
        positive("electrodes.damping_tilt_n_m_s", e.damping_tilt_n_m_s, 1e9)?;
        if e.r0_m >= d.radius_m {
            return Err(invalid(
                "electrodes.r0_m",
                e.r0_m,
                "the electrode centroids must lie inside the disk radius",
            ));
        }
        self.validate_transformers()?;
        let s = &self.signal_chain;
        positive(
            "signal_chain.smoothing_corner_hz",
            s.smoothing_corner_hz,
            1e9,
        )?;
        positive(
            "signal_chain.anti_alias_corner_hz",
            s.anti_alias_corner_hz,
            1e9,
        )?;
        count(
            "signal_chain.carrier_periods_per_sample",
            s.carrier_periods_per_sample,
            1,
            MAX_PERIODS_PER_SAMPLE,
        )?;
        positive(
            "signal_chain.sense_scale_primary_m_per_v",
            s.sense_scale_primary_m_per_v,
            1.0,
        )?;
        positive(
            "signal_chain.sense_scale_lateral_m_per_v",
            s.sense_scale_lateral_m_per_v,
            1.0,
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

    fn validate_transformers(&self) -> Result<(), ParamError> {
        let t = &self.transformers;
        positive("transformers.l_half_h", t.l_half_h, 1e3)?;
        coupling("transformers.k_halves", t.k_halves)?;
        coupling("transformers.k_secondary", t.k_secondary)?;
        positive("transformers.turns_ratio", t.turns_ratio, 1e4)?;
        positive("transformers.r_half_ohm", t.r_half_ohm, 1e9)?;
        positive("transformers.r_secondary_ohm", t.r_secondary_ohm, 1e9)?;
        positive("transformers.r_control_ohm", t.r_control_ohm, 1e9)?;
        positive("transformers.l_coupling_h", t.l_coupling_h, 1e3)?;
        coupling("transformers.k_coupling", t.k_coupling)?;
        positive("transformers.r_coupling_ohm", t.r_coupling_ohm, 1e12)?;
        positive(
            "transformers.center_tap_primary_a",
            t.center_tap_primary_a,
            1e3,
        )?;
        positive(
            "transformers.center_tap_lateral_a",
            t.center_tap_lateral_a,
            1e3,
        )?;
        positive("transformers.carrier_hz", t.carrier_hz, 1e9)?;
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
