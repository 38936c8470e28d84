//! Every physical parameter of the plant, with the defaults of README, "The model".
//!
//! One serde tree; a TOML file overrides any subset (`levsim model --config FILE`).
//! Unknown keys are rejected, and [`Params::validate`] (in [`super::validate`]) rejects
//! unphysical values with a message naming the field.
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A parameter file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    #[error("cannot read config {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("config {path}: {message}")]
    Parse { path: String, message: String },
    #[error(transparent)]
    Uncertainty(#[from] super::uncertainty::UncertaintyError),
    #[error("invalid parameter `{field}` = {}: {reason}", levsim_base::config_text::Num(*value))]
    Invalid {
        field: &'static str,
        value: f64,
        reason: std::borrow::Cow<'static, str>,
    },
}

/// Disk geometry and mass properties (README, "The model").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Disk {
    /// Disk radius R (m).
    pub radius_m: f64,
    /// Disk thickness t (m).
    pub thickness_m: f64,
    /// Silicon density ρ (kg/m³).
    pub density_kg_m3: f64,
    /// Gravitational acceleration g (m/s²).
    pub gravity_m_s2: f64,
}

impl Default for Disk {
    fn default() -> Self {
        Self {
            radius_m: 41e-3,
            thickness_m: 400e-6,
            density_kg_m3: 2329.0,
            gravity_m_s2: 9.81,
        }
    }
}

/// Electrode geometry and squeeze-film damping (README, "The model").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Electrodes {
    /// Null gap h between disk and each plate, the paper's z0 (m).
    pub gap_m: f64,
    /// Capacitance of one primary electrode at null, C0 = εA/h (F).
    pub c_null_f: f64,
    /// Radius r0 of the circle through the primary electrode centroids (m).
    pub r0_m: f64,
    /// Primary electrode area Ap (m²), sets ε_l = C0·h/Ap for the lateral electrodes.
    pub primary_area_m2: f64,
    /// Lateral electrode arc length w_l (m).
    pub lateral_width_m: f64,
    /// Lateral electrode radial overlap a_l at null (m).
    pub lateral_overlap_m: f64,
    /// Squeeze-film damping of z, c_z (N·s/m).
    pub damping_z_n_s_m: f64,
    /// Squeeze-film damping of θ and φ, c_θ = c_φ (N·m·s).
    pub damping_tilt_n_m_s: f64,
    /// Largest electrode voltage amplitude a design accepts (V): what `levsim model`'s
    /// design checks hold the trim against (breakdown across the gap); the engines ignore it.
    pub voltage_limit_v: f64,
}

impl Default for Electrodes {
    fn default() -> Self {
        Self {
            gap_m: 134e-6,
            c_null_f: 77e-12,
            r0_m: 16.5e-6 / 1.03e-3,
            primary_area_m2: 10.3e-4,
            lateral_width_m: 15e-3,
            lateral_overlap_m: 1.5e-3,
            damping_z_n_s_m: 353.36,
            damping_tilt_n_m_s: 0.042844,
            voltage_limit_v: 1000.0,
        }
    }
}

/// The transformers of one group and its current source (README, "The model").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Transformers {
    /// Inductance of each primary half-winding L1 (H).
    pub l_half_h: f64,
    /// Coupling between the two primary halves k_ab.
    pub k_halves: f64,
    /// Coupling between each primary half and the secondary k_as.
    pub k_secondary: f64,
    /// Turns ratio N (full primary to secondary); L_s = 4 L1 / N².
    pub turns_ratio: f64,
    /// Resistance of each primary half-winding (Ω).
    pub r_half_ohm: f64,
    /// Resistance of the secondary winding (Ω).
    pub r_secondary_ohm: f64,
    /// Series resistor R_c between the control source and the secondary (Ω).
    pub r_control_ohm: f64,
    /// Inductance of each coupling-transformer winding L_c (H).
    pub l_coupling_h: f64,
    /// Coupling of the coupling transformer k_c.
    pub k_coupling: f64,
    /// Loss resistance on the centre-tap side of the coupling transformer (Ω).
    pub r_coupling_ohm: f64,
    /// Centre-tap current amplitude of the primary groups A, B (A).
    pub center_tap_primary_a: f64,
    /// Centre-tap current amplitude of the lateral group C (A).
    pub center_tap_lateral_a: f64,
    /// Carrier frequency f0 (Hz).
    pub carrier_hz: f64,
}

impl Default for Transformers {
    fn default() -> Self {
        Self {
            l_half_h: 0.5,
            k_halves: 0.998,
            k_secondary: 0.995,
            turns_ratio: 44.584,
            r_half_ohm: 20.0,
            r_secondary_ohm: 2.0,
            r_control_ohm: 118.454,
            l_coupling_h: 5.0,
            k_coupling: 0.998,
            r_coupling_ohm: 5e3,
            center_tap_primary_a: 15.5e-3,
            center_tap_lateral_a: 50e-6,
            carrier_hz: 25e3,
        }
    }
}

/// Smoothing, anti-alias filters and the DSP (README, "The model").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SignalChain {
    /// Corner of the 4-pole Butterworth DAC smoothing filters (Hz).
    pub smoothing_corner_hz: f64,
    /// Corner of the 4-pole Butterworth anti-alias filters (Hz).
    pub anti_alias_corner_hz: f64,
    /// Carrier periods per DSP sample (ts = n / f0; the paper: 5).
    pub carrier_periods_per_sample: u32,
    /// Vertical scale factor that sets the primary demodulator gains (m/V).
    pub sense_scale_primary_m_per_v: f64,
    /// Lateral scale factor that sets the lateral demodulator gains (m/V).
    pub sense_scale_lateral_m_per_v: f64,
}

impl Default for SignalChain {
    fn default() -> Self {
        Self {
            smoothing_corner_hz: 1e3,
            anti_alias_corner_hz: 1e3,
            carrier_periods_per_sample: 5,
            sense_scale_primary_m_per_v: 16.5e-6,
            sense_scale_lateral_m_per_v: 2.87e-3,
        }
    }
}

/// How the carrier-level model is linearized and integrated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Numerics {
    /// Magnus steps per carrier period for the sampled model (README, "The model": ≥ 256).
    pub magnus_steps_per_carrier: u32,
    /// Sub-steps per carrier period of the carrier engine (its operators are exact for the
    /// linear periodic part; this sets the resolution of the q-dependent remainder and of
    /// the disk mechanics).
    pub carrier_engine_steps_per_carrier: u32,
    /// Steps per DSP sample of the averaged engine.
    pub averaged_engine_steps_per_sample: u32,
}

impl Default for Numerics {
    fn default() -> Self {
        Self {
            magnus_steps_per_carrier: 256,
            carrier_engine_steps_per_carrier: 8,
            averaged_engine_steps_per_sample: 8,
        }
    }
}

/// The whole plant.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    pub disk: Disk,
    pub electrodes: Electrodes,
    /// The electrodes as shapes (`[layout]`); when given, the electrode constants follow
    /// from it (docs/design-space.md).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub layout: Option<super::layout::Layout>,
    pub transformers: Transformers,
    pub signal_chain: SignalChain,
    pub numerics: Numerics,
    /// Sensor and actuator realism, all off by default (docs/faults.md).
    pub realism: super::realism::Realism,
    /// Contact with the plates (carrier and averaged engines).
    pub contact: super::contact::Contact,
    /// The fault schedule (`[[faults]]`), empty by default.
    pub faults: Vec<super::faults::FaultSpec>,
    /// Parameter uncertainty for `levsim robust` (`[uncertainty]`), empty by default; the
    /// plant process ignores it.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub uncertainty: std::collections::BTreeMap<String, super::uncertainty::Dist>,
}

impl Params {
    /// Parse a TOML text (every key optional, unknown keys rejected) and validate it.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ParamError> {
        let mut params: Params =
            levsim_base::config_text::from_toml_exact(text).map_err(|message| {
                ParamError::Parse {
                    path: origin.to_string(),
                    message,
                }
            })?;
        params.check_layout_conflicts()?;
        params.apply_layout()?;
        params.validate()?;
        Ok(params)
    }

    /// Read and validate a TOML file.
    pub fn from_file(path: &Path) -> Result<Self, ParamError> {
        let text = levsim_base::files::read_text(path, levsim_base::files::MAX_CONFIG_BYTES)
            .map_err(|source| ParamError::Read {
                path: path.display().to_string(),
                source,
            })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The defaults, or a file's values over them.
    pub fn load(path: Option<&Path>) -> Result<Self, ParamError> {
        match path {
            Some(p) => Self::from_file(p),
            None => Ok(Self::default()),
        }
    }

    /// Disk mass m (kg).
    pub fn mass_kg(&self) -> f64 {
        let d = &self.disk;
        d.density_kg_m3 * std::f64::consts::PI * d.radius_m.powi(2) * d.thickness_m
    }

    /// Transverse moment of inertia J_xy = m(R²/4 + t²/12) (kg·m²).
    pub fn j_xy_kg_m2(&self) -> f64 {
        let d = &self.disk;
        self.mass_kg() * (d.radius_m.powi(2) / 4.0 + d.thickness_m.powi(2) / 12.0)
    }

    /// Polar moment of inertia J_z = mR²/2 (kg·m²).
    pub fn j_z_kg_m2(&self) -> f64 {
        self.mass_kg() * self.disk.radius_m.powi(2) / 2.0
    }

    /// ε0 εr Ap of a primary electrode, εA = C0·h (F·m).
    pub fn eps_a_f_m(&self) -> f64 {
        self.electrodes.c_null_f * self.electrodes.gap_m
    }

    /// Permittivity-per-area of the lateral electrodes, ε_l = C0·h/Ap (F/m).
    pub fn eps_lateral_f_m(&self) -> f64 {
        self.eps_a_f_m() / self.electrodes.primary_area_m2
    }

    /// Carrier angular frequency ω0 = 2π f0 (rad/s).
    pub fn omega0_rad_s(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.transformers.carrier_hz
    }

    /// DSP sample period ts (s).
    pub fn ts_s(&self) -> f64 {
        self.signal_chain.carrier_periods_per_sample as f64 / self.transformers.carrier_hz
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_match_model_spec() {
        let p = Params::default();
        assert!((p.mass_kg() - 4.920e-3).abs() < 1e-6);
        assert!((p.j_xy_kg_m2() - 2.0676e-6).abs() < 1e-9);
        assert!((p.electrodes.r0_m - 16.0194e-3).abs() < 1e-7);
        assert!((p.eps_lateral_f_m() - 1.00175e-11).abs() < 1e-15);
        assert!((p.ts_s() - 200e-6).abs() < 1e-15);
        p.validate().unwrap();
    }

    #[test]
    fn mass_and_inertia_match_integration_over_the_disk() {
        // ρ∫dV and ρ∫(Y² + Z²)dV over the cylinder, by quadrature over the disk face (a
        // full-circle sector) and through the thickness
        let p = Params::default();
        let (r, t, rho) = (p.disk.radius_m, p.disk.thickness_m, p.disk.density_kg_m3);
        let face = crate::sector::Sector {
            inner_m: 0.0,
            outer_m: r,
            half_span_rad: std::f64::consts::PI,
            direction_rad: 0.0,
        };
        let through: f64 = crate::quadrature::gauss_legendre(8)
            .iter()
            .map(|&(u, w)| w * (u * t / 2.0).powi(2) * t / 2.0)
            .sum();
        let area = crate::quadrature::integrate(&face, |_, _| 1.0);
        let mass = rho * t * area;
        let j_xy = rho * (t * crate::quadrature::integrate(&face, |_, y| y * y) + area * through);
        let j_z = rho * t * crate::quadrature::integrate(&face, |x, y| x * x + y * y);
        assert!((p.mass_kg() / mass - 1.0).abs() < 1e-12);
        assert!((p.j_xy_kg_m2() / j_xy - 1.0).abs() < 1e-12);
        assert!((p.j_z_kg_m2() / j_z - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_layout_sets_the_electrode_constants_and_refuses_contradictions() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/plant-paper-layout.toml"
        ))
        .unwrap();
        let p = Params::from_toml_str(&text, "paper-layout").unwrap();
        let d = Electrodes::default();
        assert!((p.electrodes.c_null_f / d.c_null_f - 1.0).abs() < 1e-12);
        assert!((p.electrodes.r0_m / d.r0_m - 1.0).abs() < 1e-12);
        // the effective file levsim writes reads back
        let again = Params::from_toml_str(&toml::to_string(&p).unwrap(), "round").unwrap();
        assert_eq!(again, p);
        // a gap change moves C0 and the dampings with it
        let q =
            Params::from_toml_str(&format!("{text}\n[electrodes]\ngap_m = 67e-6\n"), "x").unwrap();
        assert!((q.electrodes.c_null_f / d.c_null_f - 2.0).abs() < 1e-12);
        assert!((q.electrodes.damping_z_n_s_m / d.damping_z_n_s_m - 8.0).abs() < 1e-9);
        let e = Params::from_toml_str(&format!("{text}\n[electrodes]\nr0_m = 0.02\n"), "x")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("electrodes.r0_m") && e.contains("[layout]"),
            "{e}"
        );
        let e = Params::from_toml_str(
            &text.replace("outer_radius_r = 0.92", "outer_radius_r = 0.1"),
            "x",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("layout.primary.inner_radius_r"), "{e}");
        let k = crate::param_keys::ParamKey::parse("electrodes.damping_z_n_s_m").unwrap();
        let e = k.set_in(&p, 300.0).unwrap_err().to_string();
        assert!(e.contains("follows from [layout]"), "{e}");
        let k = crate::param_keys::ParamKey::parse("layout.damping_z_factor").unwrap();
        let f = p.layout.as_ref().unwrap().damping_z_factor;
        let r = k.set_in(&p, 2.0 * f).unwrap();
        assert!((r.electrodes.damping_z_n_s_m / d.damping_z_n_s_m - 2.0).abs() < 1e-12);
    }

    #[test]
    fn partial_toml_overrides_and_keeps_defaults() {
        let p = Params::from_toml_str("[electrodes]\ngap_m = 120e-6\n", "test").unwrap();
        assert_eq!(p.electrodes.gap_m, 120e-6);
        assert_eq!(p.electrodes.c_null_f, 77e-12);
    }

    #[test]
    fn unknown_key_is_rejected() {
        let e = Params::from_toml_str("[electrodes]\ngap = 1.0\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("gap"), "{e}");
    }

    #[test]
    fn unphysical_values_name_the_field() {
        for (text, field) in [
            ("[electrodes]\ngap_m = -1e-6", "electrodes.gap_m"),
            ("[disk]\ndensity_kg_m3 = 0.0", "disk.density_kg_m3"),
            (
                "[transformers]\nk_coupling = 1.0",
                "transformers.k_coupling",
            ),
            ("[transformers]\nk_halves = 1.2", "transformers.k_halves"),
        ] {
            let e = Params::from_toml_str(text, "x.toml").unwrap_err();
            assert!(e.to_string().contains(field), "{e}");
        }
    }

    #[test]
    fn realism_contact_and_faults_parse_and_are_validated() {
        let p = Params::from_toml_str(
            "[realism]\nnoise_density_v_per_rt_hz = 2e-5\n[realism.adc]\nenabled = true\n\
             [contact]\nclearance_m = 1e-5\n\
             [[faults]]\nat_s = 1.0\nduration_s = 0.1\nkind = \"stuck\"\nchannel = 3\nvalue = 0.5\n",
            "x.toml",
        )
        .unwrap();
        assert!(p.realism.adc.enabled && p.realism.adc.bits == 16);
        assert_eq!(p.contact.clearance_m, 1e-5);
        assert_eq!(p.faults[0].kind, crate::faults::FaultKind::Stuck);
        assert!(p.faults[0].restart);
        // the effective config round-trips through TOML (levsim run writes it)
        let text = toml::to_string(&p).unwrap();
        assert_eq!(Params::from_toml_str(&text, "round").unwrap(), p);
        for (text, field) in [
            ("[realism]\ndelay_samples = -1.0", "realism.delay_samples"),
            ("[realism.dac]\nbits = 0", "realism.dac"),
            ("[contact]\nclearance_m = 1.0", "contact.clearance_m"),
            ("[contact]\nrestitution = 2.0", "contact.restitution"),
            (
                "[[faults]]\nat_s = 1.0\nkind = \"dropout\"\nchannel = 9",
                "faults.channel",
            ),
            (
                "[[faults]]\nat_s = 1.0\nkind = \"command_delay\"\nvalue = 1.5",
                "faults.value",
            ),
            ("[[faults]]\nat_s = -1.0\nkind = \"bias\"", "faults.at_s"),
        ] {
            let e = Params::from_toml_str(text, "x.toml").unwrap_err();
            assert!(e.to_string().contains(field), "{text}: {e}");
        }
        let e =
            Params::from_toml_str("[[faults]]\nat_s = 1.0\nkind = \"meteor\"", "x").unwrap_err();
        assert!(e.to_string().contains("unknown variant"), "{e}");
    }
}
