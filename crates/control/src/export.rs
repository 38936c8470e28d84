//! `levsim controller export`: any controller file as a discrete state-space law at the
//! plant's period, its A, B, C, D written out, everything around the law kept (canceller,
//! set points, lift-off, pulses, excitation, DAC limit).
use nalgebra::Complex;

use super::closed_loop::MimoController;
use super::config::{ControllerConfig, Loops};
use super::state_space::{discrete_spec, StateSpaceError};

/// The controller of `cfg` with its law as a discrete `[state_space]` at `ts` (s). The
/// reference loops become their cascade realization (`TransferFunction::tustin_cascade`),
/// the tilt references G_x, G_y folded into B and D: y = v − r, u = K y.
pub fn to_state_space(
    cfg: &ControllerConfig,
    ts: f64,
) -> Result<ControllerConfig, StateSpaceError> {
    let k = MimoController::from_config(cfg, ts)?;
    Ok(ControllerConfig {
        loops: Loops::default(),
        state_space: Some(discrete_spec(&k.discrete(), k.input, k.output, ts)),
        ..cfg.clone()
    })
}

/// What a law's poles say about it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PoleSummary {
    pub states: usize,
    /// Largest |z| of the poles (0 without states).
    pub spectral_radius: f64,
    /// Every pole strictly inside the unit circle.
    pub stable: bool,
    /// The poles as continuous-time equivalents s = ln(z)/ts, [re, im] (rad/s).
    pub poles_s: Vec<[f64; 2]>,
}

impl PoleSummary {
    pub fn of(k: &MimoController, ts: f64) -> Self {
        let z = k.poles();
        let radius = z.iter().map(|p| p.norm()).fold(0.0, f64::max);
        let poles_s = z
            .iter()
            .map(|p| {
                let s: Complex<f64> = p.ln() / ts;
                [s.re, s.im]
            })
            .collect();
        PoleSummary {
            states: k.a.nrows(),
            spectral_radius: radius,
            stable: radius < 1.0,
            poles_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{Controller, PlantTrim};
    use crate::feedthrough::FirTaps;

    /// The export steps like the reference loops, through the lift-off ramp, the pulses and
    /// an excitation at the references, on a made-up measurement sequence.
    #[test]
    fn the_exported_reference_commands_what_the_reference_does() {
        let ts = 200e-6;
        let mut cfg = ControllerConfig::default();
        cfg.references.r_z_v = 0.01;
        cfg.references.r_x_v = -0.02;
        cfg.liftoff.enabled = true;
        cfg.excitation.enabled = true;
        cfg.excitation.point = crate::excitation::Point::Reference;
        cfg.excitation.start_s = 0.0;
        // with a lateral lead, whose states the export folds in
        cfg.loops.lateral = crate::lti::TransferFunction {
            gain: 10.0,
            factors: vec![crate::lti::Factor {
                num: vec![1.0, 0.5],
                den: vec![1.0, 5.0],
            }],
        };
        let exported = to_state_space(&cfg, ts).expect("export");
        let text = toml::to_string(&exported).expect("toml");
        let back = ControllerConfig::from_toml_str(&text, "export").expect("reads back");
        assert_eq!(back, exported, "the TOML round trip is exact");
        let trim = PlantTrim {
            u_bar_v: 1.77,
            zeta_trim_v: [0.1; 6],
            ts,
        };
        let taps = FirTaps {
            ts,
            taps: vec![[[1e-3; 4]; 6], [[-5e-4; 4]; 6]],
            source: String::new(),
        };
        let mut a = Controller::new(&cfg, trim.clone(), &taps).expect("reference");
        let mut b = Controller::new(&back, trim, &taps).expect("exported");
        let mut worst: f64 = 0.0;
        for k in 0..20_000u64 {
            let t = k as f64 * ts;
            let zeta: [f64; 6] =
                std::array::from_fn(|i| 0.1 + 1e-3 * (7.0 * t + i as f64).sin() * (-t).exp());
            let (ua, _) = a.step(k, &zeta);
            let (ub, _) = b.step(k, &zeta);
            for i in 0..4 {
                worst = worst.max((ua[i] - ub[i]).abs());
            }
        }
        assert!(worst <= 1e-12, "largest difference {worst:e} V");
        let p = PoleSummary::of(&MimoController::from_config(&back, ts).unwrap(), ts);
        assert!(!p.stable, "eq. (15) has a pole at s = +3");
        assert!(p
            .poles_s
            .iter()
            .any(|s| (s[0] - 3.0).abs() < 1e-6 && s[1].abs() < 1e-9));
    }
}
