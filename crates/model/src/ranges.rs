//! The valid range of every continuous plant parameter, by its TOML key: what
//! [`Params::validate`] checks field by field, and what a fit of the parameters
//! (`levsim calibrate`, docs/calibration.md) keeps each one inside.
use std::borrow::Cow;

use super::params::{ParamError, Params};
use super::validate::MAX_VOLTS;

pub(crate) fn invalid(
    field: &'static str,
    value: f64,
    reason: impl Into<Cow<'static, str>>,
) -> ParamError {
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
pub(crate) fn positive(field: &'static str, value: f64, hi: f64) -> Result<(), ParamError> {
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
pub(crate) fn coupling(field: &'static str, value: f64) -> Result<(), ParamError> {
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
pub(crate) fn count(field: &'static str, value: u32, lo: u32, hi: u32) -> Result<(), ParamError> {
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
pub(crate) fn bounded(field: &'static str, value: f64, hi: f64) -> Result<(), ParamError> {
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

/// The valid range of a continuous parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Range {
    /// Finite and in [hi·1e-20, hi].
    Positive { hi: f64 },
    /// A coupling coefficient, strictly between 0 and 1.
    Coupling,
    /// Finite, |value| ≤ hi.
    Bounded { hi: f64 },
    /// Finite, |value| < hi (the transduction mismatch).
    Open { hi: f64 },
}

impl Range {
    /// The closed or open interval (lo, hi) of the range.
    pub fn interval(self) -> (f64, f64) {
        match self {
            Range::Positive { hi } => (hi * DECADES, hi),
            Range::Coupling => (0.0, 1.0),
            Range::Bounded { hi } | Range::Open { hi } => (-hi, hi),
        }
    }

    pub(crate) fn check(self, field: &'static str, value: f64) -> Result<(), ParamError> {
        match self {
            Range::Positive { hi } => positive(field, value, hi),
            Range::Coupling => coupling(field, value),
            Range::Bounded { hi } => bounded(field, value, hi),
            Range::Open { hi } => {
                if value.is_finite() && value.abs() < hi {
                    Ok(())
                } else {
                    Err(invalid(
                        field,
                        value,
                        format!("must be a finite number in (-{hi:e}, {hi:e})"),
                    ))
                }
            }
        }
    }
}

/// A continuous plant parameter: its TOML key, its value and its valid range.
pub struct Field {
    pub key: &'static str,
    pub get: fn(&Params) -> f64,
    pub range: Range,
}

const fn field(key: &'static str, get: fn(&Params) -> f64, range: Range) -> Field {
    Field { key, get, range }
}

/// The continuous parameters whose range [`Params::validate`] checks one by one, in the
/// order it checks them (the transduction mismatch, per channel, is
/// [`mismatch_range`]'s).
pub const FIELDS: &[Field] = &[
    field(
        "disk.radius_m",
        |p| p.disk.radius_m,
        Range::Positive { hi: 1.0 },
    ),
    field(
        "disk.thickness_m",
        |p| p.disk.thickness_m,
        Range::Positive { hi: 0.1 },
    ),
    field(
        "disk.density_kg_m3",
        |p| p.disk.density_kg_m3,
        Range::Positive { hi: 1e5 },
    ),
    field(
        "disk.gravity_m_s2",
        |p| p.disk.gravity_m_s2,
        Range::Positive { hi: 1e3 },
    ),
    field(
        "electrodes.gap_m",
        |p| p.electrodes.gap_m,
        Range::Positive { hi: 0.1 },
    ),
    field(
        "electrodes.c_null_f",
        |p| p.electrodes.c_null_f,
        Range::Positive { hi: 1e-3 },
    ),
    field(
        "electrodes.r0_m",
        |p| p.electrodes.r0_m,
        Range::Positive { hi: 1.0 },
    ),
    field(
        "electrodes.primary_area_m2",
        |p| p.electrodes.primary_area_m2,
        Range::Positive { hi: 1.0 },
    ),
    field(
        "electrodes.lateral_width_m",
        |p| p.electrodes.lateral_width_m,
        Range::Positive { hi: 1.0 },
    ),
    field(
        "electrodes.lateral_overlap_m",
        |p| p.electrodes.lateral_overlap_m,
        Range::Positive { hi: 1.0 },
    ),
    field(
        "electrodes.damping_z_n_s_m",
        |p| p.electrodes.damping_z_n_s_m,
        Range::Positive { hi: 1e9 },
    ),
    field(
        "electrodes.damping_tilt_n_m_s",
        |p| p.electrodes.damping_tilt_n_m_s,
        Range::Positive { hi: 1e9 },
    ),
    field(
        "electrodes.voltage_limit_v",
        |p| p.electrodes.voltage_limit_v,
        Range::Positive { hi: 1e6 },
    ),
    field(
        "transformers.l_half_h",
        |p| p.transformers.l_half_h,
        Range::Positive { hi: 1e3 },
    ),
    field(
        "transformers.k_halves",
        |p| p.transformers.k_halves,
        Range::Coupling,
    ),
    field(
        "transformers.k_secondary",
        |p| p.transformers.k_secondary,
        Range::Coupling,
    ),
    field(
        "transformers.turns_ratio",
        |p| p.transformers.turns_ratio,
        Range::Positive { hi: 1e4 },
    ),
    field(
        "transformers.r_half_ohm",
        |p| p.transformers.r_half_ohm,
        Range::Positive { hi: 1e9 },
    ),
    field(
        "transformers.r_secondary_ohm",
        |p| p.transformers.r_secondary_ohm,
        Range::Positive { hi: 1e9 },
    ),
    field(
        "transformers.r_control_ohm",
        |p| p.transformers.r_control_ohm,
        Range::Positive { hi: 1e9 },
    ),
    field(
        "transformers.l_coupling_h",
        |p| p.transformers.l_coupling_h,
        Range::Positive { hi: 1e3 },
    ),
    field(
        "transformers.k_coupling",
        |p| p.transformers.k_coupling,
        Range::Coupling,
    ),
    field(
        "transformers.r_coupling_ohm",
        |p| p.transformers.r_coupling_ohm,
        Range::Positive { hi: 1e12 },
    ),
    field(
        "transformers.center_tap_primary_a",
        |p| p.transformers.center_tap_primary_a,
        Range::Positive { hi: 1e3 },
    ),
    field(
        "transformers.center_tap_lateral_a",
        |p| p.transformers.center_tap_lateral_a,
        Range::Positive { hi: 1e3 },
    ),
    field(
        "transformers.carrier_hz",
        |p| p.transformers.carrier_hz,
        Range::Positive { hi: 1e9 },
    ),
    field(
        "signal_chain.smoothing_corner_hz",
        |p| p.signal_chain.smoothing_corner_hz,
        Range::Positive { hi: 1e9 },
    ),
    field(
        "signal_chain.anti_alias_corner_hz",
        |p| p.signal_chain.anti_alias_corner_hz,
        Range::Positive { hi: 1e9 },
    ),
    field(
        "signal_chain.sense_scale_primary_m_per_v",
        |p| p.signal_chain.sense_scale_primary_m_per_v,
        Range::Positive { hi: 1.0 },
    ),
    field(
        "signal_chain.sense_scale_lateral_m_per_v",
        |p| p.signal_chain.sense_scale_lateral_m_per_v,
        Range::Positive { hi: 1.0 },
    ),
];

/// The range of a per-channel transduction mismatch entry (`realism.mismatch.zeta_gain`,
/// `.u_gain`, `.demod_phase_rad`), as [`super::realism::Realism::validate`] checks it.
pub fn mismatch_range(array: &str) -> Option<Range> {
    matches!(array, "zeta_gain" | "u_gain" | "demod_phase_rad").then_some(Range::Open { hi: 0.5 })
}

/// The range of the continuous parameter `key` (a TOML key such as `electrodes.gap_m`),
/// if it is one [`Params::validate`] bounds.
pub fn range_of(key: &str) -> Option<Range> {
    if let Some(f) = FIELDS.iter().find(|f| f.key == key) {
        return Some(f.range);
    }
    match key {
        "realism.adc.range_v" | "realism.dac.range_v" => Some(Range::Positive { hi: MAX_VOLTS }),
        "realism.noise_density_v_per_rt_hz" | "realism.drift_v_per_rt_s" => {
            Some(Range::Bounded { hi: 1.0 })
        }
        "contact.friction" => Some(Range::Bounded { hi: 1e3 }),
        "layout.primary.outer_radius_r" => Some(Range::Positive { hi: 1.0 }),
        "layout.primary.inner_radius_r" => Some(Range::Bounded { hi: 1.0 }),
        "layout.primary.span_deg" | "layout.lateral.span_deg" => Some(Range::Positive { hi: 90.0 }),
        "layout.lateral.overlap_r" => Some(Range::Positive { hi: 0.5 }),
        "layout.fringe_factor"
        | "layout.lever_arm_factor"
        | "layout.damping_z_factor"
        | "layout.damping_tilt_factor" => Some(Range::Positive { hi: 1e4 }),
        "layout.gas_viscosity_pa_s" => Some(Range::Positive { hi: 1.0 }),
        _ => key
            .strip_prefix("realism.mismatch.")
            .and_then(|a| mismatch_range(a.split('[').next().unwrap_or(a))),
    }
}
