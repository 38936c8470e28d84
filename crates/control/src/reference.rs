//! The reference controller (Figs. 6 and 8; README, "The reference controller"), one sample at a time:
//! offset removal, M, feedthrough cancellation, G_z, G_φ, G_θ, the lateral loops through
//! the tilt references, the disturbance pulses, N, the trim offset ū and DAC saturation.
use super::closed_loop::discretize_loops;
use super::config::ControllerConfig;
use super::decoupling::{decouple, recouple};
use super::excitation::{ExcitationPlan, ExcitationSample, Point};
use super::feedthrough::{FeedthroughFilter, FirTaps};
use super::lti::DiscreteSs;

/// Everything the controller needs from the plant model.
#[derive(Debug, Clone)]
pub struct PlantTrim {
    /// Trim offset ū (V).
    pub u_bar_v: f64,
    /// Measurement offsets ζ at equilibrium (V).
    pub zeta_trim_v: [f64; 6],
    /// DSP period (s).
    pub ts: f64,
}

/// Bit 0 of [`Telemetry::flags`]: a DAC channel saturated.
pub const TELEMETRY_SATURATED: u32 = 1;
/// Bit 1 of [`Telemetry::flags`]: the excitation is in a settle period (not to be measured).
pub const TELEMETRY_EXCITATION_SETTLING: u32 = 1 << 1;

/// What one step of the controller computed (the runtime publishes it as the `controller`
/// topic's payload, with the tick's seq and time).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Telemetry {
    /// Decoupled outputs after offset and feedthrough removal, [v_z, v_φ, v_θ, v_x, v_y] (V).
    pub v: [f64; 5],
    /// Feedthrough estimate removed from M·(ζ − ζ_trim), [z, φ, θ, x, y] (V).
    pub feedthrough_v: [f64; 5],
    /// Loop outputs [u_z, u_φ, u_θ] before the disturbance is added (V).
    pub loop_out_v: [f64; 3],
    /// References [r_z, r_φ, r_θ, r_x, r_y] (V).
    pub reference_v: [f64; 5],
    /// Injected disturbance [d_z, d_φ, d_θ] (V).
    pub disturbance_v: [f64; 3],
    /// The command sent, trim included (V).
    pub u_v: [f64; 4],
    /// The identification signal injected this sample, per channel of its point (V).
    pub excitation_v: [f64; 4],
    /// [`TELEMETRY_SATURATED`], [`TELEMETRY_EXCITATION_SETTLING`].
    pub flags: u32,
    /// Where the excitation is injected ([`Point::code`]; 0 = none).
    pub excitation_point: u32,
    /// Excitation block index.
    pub excitation_block: u32,
    /// Samples per excitation period; 0 when no block is running.
    pub excitation_period: u32,
}

#[derive(Clone)]
pub struct ReferenceController {
    cfg: ControllerConfig,
    trim: PlantTrim,
    loops: [DiscreteSs; 3],
    ft: FeedthroughFilter,
    excitation: ExcitationPlan,
    /// Lift-off: the decoupled measurements [v_z, v_x, v_y] at rest (V), taken at the
    /// first sample.
    rest: Option<[f64; 3]>,
}

impl ReferenceController {
    pub fn new(cfg: &ControllerConfig, trim: PlantTrim, taps: &FirTaps) -> Self {
        Self {
            excitation: ExcitationPlan::new(&cfg.excitation, trim.ts),
            loops: discretize_loops(&cfg.loops, trim.ts),
            cfg: cfg.clone(),
            trim,
            ft: FeedthroughFilter::new(taps),
            rest: None,
        }
    }

    /// Number of FIR taps in use.
    pub fn taps(&self) -> usize {
        self.ft.len()
    }

    /// One sample: ζ[k] → u[k] (total DAC voltages, trim included) and its telemetry.
    pub fn step(&mut self, seq: u64, zeta: &[f64; 6]) -> ([f64; 4], Telemetry) {
        let t_s = seq as f64 * self.trim.ts;
        // offset removal, then v = M(ζ − ζ_trim − Σ H_i u[k−i])
        let ft = self.ft.estimate();
        let d: [f64; 6] = std::array::from_fn(|i| zeta[i] - self.trim.zeta_trim_v[i] - ft[i]);
        let v = decouple(&d);
        let ft_v = decouple(&ft);
        let mut r = self.cfg.references.clone();
        let mut u_bar = self.trim.u_bar_v;
        if self.cfg.liftoff.enabled && t_s < self.cfg.liftoff.delay_s {
            // resting: hold the trim and take the resting measurements as the start of
            // the ramp (the filters settle meanwhile)
            self.rest = Some([v[0], v[3], v[4]]);
            let cmd = [self.cfg.liftoff.trim_start_v.unwrap_or(self.trim.u_bar_v); 4];
            self.ft.push(cmd.map(|c| c - self.trim.u_bar_v));
            let tel = Telemetry {
                v,
                feedthrough_v: ft_v,
                reference_v: [v[0], 0.0, 0.0, v[3], v[4]],
                u_v: cmd,
                ..Default::default()
            };
            return (cmd, tel);
        }
        if self.cfg.liftoff.enabled {
            let rest = *self.rest.get_or_insert([v[0], v[3], v[4]]);
            let p = self.cfg.liftoff.progress(t_s);
            r.r_z_v = rest[0] + p * (r.r_z_v - rest[0]);
            r.r_x_v = rest[1] + p * (r.r_x_v - rest[1]);
            r.r_y_v = rest[2] + p * (r.r_y_v - rest[2]);
            if let Some(t0) = self.cfg.liftoff.trim_start_v {
                u_bar = t0 + p * (u_bar - t0);
            }
        }
        let l = &self.cfg.loops;
        let ex = self.excitation.at(seq);
        let at = |p: Point, i: usize| {
            if self.cfg.excitation.point == p {
                ex.value_v[i]
            } else {
                0.0
            }
        };
        // Fig. 8: u_z = G_z(r_z − v_z), u_φ = G_φ(G_x(r_x − v_x) − v_φ), u_θ = G_θ(G_y(r_y − v_y) − v_θ)
        let r_z = r.r_z_v + at(Point::Reference, 0);
        let r_phi = l.g_x * (r.r_x_v - v[3]) + at(Point::Reference, 1);
        let r_theta = l.g_y * (r.r_y_v - v[4]) + at(Point::Reference, 2);
        let loop_out = [
            self.loops[0].step(r_z - v[0]),
            self.loops[1].step(r_phi - v[1]),
            self.loops[2].step(r_theta - v[2]),
        ];
        let dist = self.cfg.disturbance.at(t_s);
        let total: [f64; 3] =
            std::array::from_fn(|i| loop_out[i] + dist[i] + at(Point::Decoupled, i));
        let u = recouple(&total);
        let lim = self.cfg.dac_limit_v;
        let mut flags = 0;
        let cmd: [f64; 4] = std::array::from_fn(|i| {
            let c = u_bar + u[i] + at(Point::Dac, i);
            if c.abs() > lim {
                flags |= TELEMETRY_SATURATED;
            }
            c.clamp(-lim, lim)
        });
        // the canceller is driven by what the DAC actually applies
        self.ft
            .push(std::array::from_fn(|i| cmd[i] - self.trim.u_bar_v));
        let tel = Telemetry {
            v,
            feedthrough_v: ft_v,
            loop_out_v: loop_out,
            reference_v: [r_z, r_phi, r_theta, r.r_x_v, r.r_y_v],
            disturbance_v: dist,
            u_v: cmd,
            flags,
            ..Default::default()
        };
        (cmd, self.with_excitation(tel, &ex))
    }

    /// The telemetry's excitation fields.
    fn with_excitation(&self, mut tel: Telemetry, ex: &ExcitationSample) -> Telemetry {
        if ex.period_samples > 0 {
            tel.excitation_v = ex.value_v;
            tel.excitation_point = self.cfg.excitation.point.code();
            tel.excitation_block = ex.block;
            tel.excitation_period = ex.period_samples;
            if ex.settling {
                tel.flags |= TELEMETRY_EXCITATION_SETTLING;
            }
        }
        tel
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::excitation::Excitation;

    fn controller(point: Point, enabled: bool) -> ReferenceController {
        let cfg = ControllerConfig {
            disturbance: super::super::config::Disturbance::none(),
            excitation: Excitation {
                enabled,
                point,
                period_samples: 100,
                f_min_hz: 100.0,
                f_max_hz: 1000.0,
                lines: 5,
                start_s: 0.0,
                ..Excitation::default()
            },
            ..ControllerConfig::default()
        };
        let trim = PlantTrim {
            u_bar_v: 1.77,
            zeta_trim_v: [0.0; 6],
            ts: 200e-6,
        };
        let taps = FirTaps {
            ts: 200e-6,
            taps: vec![],
            source: String::new(),
        };
        ReferenceController::new(&cfg, trim, &taps)
    }

    /// The first sample (no feedback yet): with and without the excitation, the command
    /// differs by exactly what the injection point implies.
    #[test]
    fn each_injection_point_adds_the_signal_where_it_says() {
        let zeta = [1e-3, -2e-3, 0.5e-3, 1e-3, 3e-3, -1e-3];
        for point in [Point::Dac, Point::Decoupled, Point::Reference] {
            let (u0, t0) = controller(point, false).step(0, &zeta);
            let (u1, t1) = controller(point, true).step(0, &zeta);
            let e = t1.excitation_v;
            assert!(e.iter().any(|v| v.abs() > 1e-3), "{point:?}: {e:?}");
            assert_eq!(t1.excitation_point, point.code());
            assert_eq!(t1.excitation_period, 100);
            assert_ne!(t1.flags & TELEMETRY_EXCITATION_SETTLING, 0);
            let du: [f64; 4] = std::array::from_fn(|i| u1[i] - u0[i]);
            let want = match point {
                Point::Dac => e,
                Point::Decoupled => recouple(&[e[0], e[1], e[2]]),
                Point::Reference => {
                    // through the loops' direct feedthrough D of the Tustin maps
                    let d: [f64; 3] = std::array::from_fn(|i| t1.loop_out_v[i] - t0.loop_out_v[i]);
                    assert!(d.iter().all(|v| v.abs() > 1e-6), "the loops respond: {d:?}");
                    assert_eq!(t1.reference_v[0] - t0.reference_v[0], e[0]);
                    assert_eq!(t1.reference_v[1] - t0.reference_v[1], e[1]);
                    recouple(&d)
                }
            };
            for i in 0..4 {
                assert!(
                    (du[i] - want[i]).abs() < 1e-12,
                    "{point:?} u{}: {} vs {}",
                    i + 1,
                    du[i],
                    want[i]
                );
            }
        }
    }
}
