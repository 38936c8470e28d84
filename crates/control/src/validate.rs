//! [`ControllerConfig::validate`]: every controller setting finite and bounded, the loop
//! transfer functions realizable (eqs. 14–16), and [`ControllerConfig::check_sampling`]:
//! their Tustin maps exist at the plant's ts (README, "Reliability").
use super::config::{channel_index, ConfigError, ControllerConfig, Loops};
use super::excitation::Point;
use super::state_space::InputSpace;
use levsim_model::validate::MAX_RUN_S;

/// Most FIR taps taken from the model (`feedthrough.model_taps`): the FIR costs 4·taps
/// multiply-adds per sample and its identification memory grows with it.
pub const MAX_MODEL_TAPS: usize = 10_000;
/// Largest voltage setting (DAC limit, references, pulses, trim) (V).
pub const MAX_SETTING_V: f64 = 1e3;
/// Largest lateral loop gain |G_x|, |G_y|.
pub const MAX_GAIN: f64 = 1e6;

fn inv(field: &str, reason: String) -> ConfigError {
    ConfigError::Invalid {
        field: field.into(),
        reason,
    }
}

/// Finite with |v| ≤ hi.
fn bounded(field: &str, v: f64, hi: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v.abs() <= hi {
        Ok(())
    } else {
        Err(inv(
            field,
            format!("{v} must be a finite number in [-{hi}, {hi}]"),
        ))
    }
}

/// Finite, in [0, hi] (or (0, hi] with `open`).
fn non_negative(field: &str, v: f64, open: bool, hi: f64) -> Result<(), ConfigError> {
    let lo_ok = if open { v > 0.0 } else { v >= 0.0 };
    if v.is_finite() && lo_ok && v <= hi {
        Ok(())
    } else {
        let l = if open { '(' } else { '[' };
        Err(inv(
            field,
            format!("{v} must be a finite number in {l}0, {hi}]"),
        ))
    }
}

impl ControllerConfig {
    /// Reject settings that cannot work, naming the field, the value and the range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_law()?;
        for (name, tf) in [
            ("loops.g_z", &self.loops.g_z),
            ("loops.g_phi", &self.loops.g_phi),
            ("loops.g_theta", &self.loops.g_theta),
            ("loops.lateral", &self.loops.lateral),
        ] {
            tf.validate(name).map_err(|e| inv(name, e.to_string()))?;
        }
        bounded("loops.g_x", self.loops.g_x, MAX_GAIN)?;
        bounded("loops.g_y", self.loops.g_y, MAX_GAIN)?;
        non_negative("dac_limit_v", self.dac_limit_v, true, MAX_SETTING_V)?;
        let r = &self.references;
        for (name, v) in [
            ("references.r_z_v", r.r_z_v),
            ("references.r_x_v", r.r_x_v),
            ("references.r_y_v", r.r_y_v),
        ] {
            bounded(name, v, MAX_SETTING_V)?;
        }
        let d = &self.disturbance;
        bounded("disturbance.amplitude_v", d.amplitude_v, MAX_SETTING_V)?;
        non_negative("disturbance.width_s", d.width_s, false, MAX_RUN_S)?;
        for &t in &d.start_s {
            non_negative("disturbance.start_s", t, false, MAX_RUN_S)?;
        }
        if d.start_s.len() != d.channel.len() {
            return Err(inv(
                "disturbance.channel",
                "needs one channel per start time".into(),
            ));
        }
        if let Some(bad) = d.channel.iter().find(|c| channel_index(c).is_none()) {
            return Err(inv(
                "disturbance.channel",
                format!("unknown channel {bad:?} (z, phi, theta)"),
            ));
        }
        let lo = &self.liftoff;
        non_negative("liftoff.ramp_s", lo.ramp_s, true, MAX_RUN_S)?;
        non_negative("liftoff.delay_s", lo.delay_s, false, MAX_RUN_S)?;
        if let Some(v) = lo.trim_start_v {
            bounded("liftoff.trim_start_v", v, self.dac_limit_v)?;
        }
        let taps = self.feedthrough.model_taps;
        if taps > MAX_MODEL_TAPS {
            return Err(inv(
                "feedthrough.model_taps",
                format!("{taps} must be a whole number in [0, {MAX_MODEL_TAPS}]"),
            ));
        }
        self.excitation.validate()
    }

    /// A state-space law is well formed and fits its surroundings: one law per file, and a
    /// ζ-input law has no decoupled set points to ramp or excite.
    fn validate_law(&self) -> Result<(), ConfigError> {
        let Some(ss) = &self.state_space else {
            return Ok(());
        };
        ss.validate()
            .map_err(|e| inv("state_space", e.to_string()))?;
        if self.loops != Loops::default() {
            return Err(inv(
                "loops",
                "a controller file holds one law: [loops] or [state_space], not both".into(),
            ));
        }
        if ss.input == InputSpace::Zeta {
            let r = &self.references;
            if r.r_z_v != 0.0 || r.r_x_v != 0.0 || r.r_y_v != 0.0 {
                return Err(inv(
                    "references",
                    "are set points of the decoupled outputs; a law with input = \"zeta\" has none"
                        .into(),
                ));
            }
            if self.liftoff.enabled {
                return Err(inv("liftoff.enabled", "the lift-off ramps the decoupled set points; a law with input = \"zeta\" has none".into()));
            }
            if self.excitation.enabled && self.excitation.point == Point::Reference {
                return Err(inv("excitation.point", "\"reference\" excites the decoupled set points; a law with input = \"zeta\" has none".into()));
            }
        }
        Ok(())
    }

    /// The law's discrete form exists at the plant's sample period `ts`: no loop pole at
    /// s = 2/ts, a discrete state-space law designed for `ts`. Run where ts is known (the
    /// controller process, `levsim model`).
    pub fn check_sampling(&self, ts: f64) -> Result<(), ConfigError> {
        if let Some(ss) = &self.state_space {
            ss.discretize(ts)
                .map_err(|e| inv("state_space", e.to_string()))?;
            return self.excitation.check_sampling(ts);
        }
        for (name, tf) in [
            ("loops.g_z", &self.loops.g_z),
            ("loops.g_phi", &self.loops.g_phi),
            ("loops.g_theta", &self.loops.g_theta),
            ("loops.lateral", &self.loops.lateral),
        ] {
            tf.state_space()
                .check_tustin(ts, name)
                .map_err(|e| inv(name, e.to_string()))?;
        }
        self.excitation.check_sampling(ts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        ControllerConfig::from_toml_str(text, "c.toml")
            .expect_err(text)
            .to_string()
    }

    #[test]
    fn settings_that_cannot_work_are_named() {
        for (text, field) in [
            (
                "[loops.g_z]\ngain = 1.0\nfactors = [{num = [], den = [1.0]}]",
                "loops.g_z",
            ),
            ("[liftoff]\ntrim_start_v = nan", "liftoff.trim_start_v"),
            ("[liftoff]\ntrim_start_v = 50.0", "liftoff.trim_start_v"),
            (
                "[feedthrough]\nmodel_taps = 100000000",
                "feedthrough.model_taps",
            ),
            ("[references]\nr_z_v = 1e300", "references.r_z_v"),
            (
                "[disturbance]\nstart_s = [nan]\nchannel = [\"z\"]",
                "disturbance.start_s",
            ),
            ("[loops]\ng_x = inf", "loops.g_x"),
            ("[liftoff]\nramp_s = 1e300", "liftoff.ramp_s"),
        ] {
            let e = err(text);
            assert!(e.contains(field), "{text}: {e}");
            assert_eq!(e.lines().count(), 1, "{e}");
        }
        let e = err("[references]\nr_z_v = \"abc\"");
        assert!(e.contains("line 2, key references.r_z_v"), "{e}");
    }

    #[test]
    fn a_loop_pole_at_2_over_ts_is_an_error_at_load() {
        let ts = 200e-6;
        let c = ControllerConfig::from_toml_str(
            "[loops.g_z]\ngain = 1.0\nfactors = [{num = [1.0], den = [1.0, -10000.0]}]",
            "c.toml",
        )
        .expect("a valid transfer function");
        let e = c.check_sampling(ts).expect_err("singular Tustin map");
        assert!(e.to_string().contains("loops.g_z"), "{e}");
        assert!(e.to_string().contains("Tustin"), "{e}");
        ControllerConfig::default()
            .check_sampling(ts)
            .expect("the paper's loops");
    }
}
