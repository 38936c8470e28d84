//! The controller, one sample at a time (Figs. 6 and 8; README, "The reference controller"):
//! offset removal, feedthrough cancellation, M, the law — the reference loops G_z, G_φ, G_θ
//! with the lateral loops through the tilt references, or a state-space law of any structure
//! (docs/writing-your-own-controller.md) — the disturbance pulses, N, the trim offset ū and
//! DAC saturation.
use super::closed_loop::discretize_loops;
use super::config::{ControllerConfig, Loops, References};
use super::decoupling::{decouple, recouple};
use super::excitation::{ExcitationPlan, ExcitationSample, Point};
use super::feedthrough::{FeedthroughFilter, FirTaps};
use super::lti::DiscreteSs;
use super::state_space::{InputSpace, OutputSpace, StateSpaceError};

/// Everything the controller needs from the plant model.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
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

/// The law between the cleaned measurements and the decoupled (or DAC) inputs.
// one per controller, never moved on the tick: the variants' sizes do not matter
#[allow(clippy::large_enum_variant)]
#[derive(Clone)]
enum Law {
    /// The reference loops of Fig. 8 (eqs. 14–16), each a cascade of its factors' sections,
    /// and the lateral compensator of the x and y loops.
    Loops([DiscreteSs; 3], [DiscreteSs; 2]),
    /// u = K y, y = v − r (or ζ − ζ_trim), with scratch for y and u.
    StateSpace {
        k: DiscreteSs,
        input: InputSpace,
        output: OutputSpace,
        y: [f64; 6],
        u: [f64; 4],
    },
}

#[derive(Clone)]
pub struct Controller {
    cfg: ControllerConfig,
    trim: PlantTrim,
    law: Law,
    ft: FeedthroughFilter,
    excitation: ExcitationPlan,
    /// Lift-off: the decoupled measurements [v_z, v_x, v_y] at rest (V), taken at the
    /// first sample.
    rest: Option<[f64; 3]>,
}

impl Controller {
    /// The controller of `cfg` at the plant's period `trim.ts`; an error if its state-space
    /// law was made for another period (`ControllerConfig::check_sampling` says so first).
    pub fn new(
        cfg: &ControllerConfig,
        trim: PlantTrim,
        taps: &FirTaps,
    ) -> Result<Self, StateSpaceError> {
        let law = match &cfg.state_space {
            None => Law::Loops(
                discretize_loops(&cfg.loops, trim.ts),
                [(); 2].map(|_| cfg.loops.lateral.tustin_cascade(trim.ts)),
            ),
            Some(ss) => Law::StateSpace {
                k: ss.discretize(trim.ts)?,
                input: ss.input,
                output: ss.output,
                y: [0.0; 6],
                u: [0.0; 4],
            },
        };
        let none = FirTaps {
            ts: taps.ts,
            taps: vec![],
            source: "none (feedthrough.enabled = false)".into(),
        };
        let taps = if cfg.feedthrough.enabled { taps } else { &none };
        Ok(Self {
            excitation: ExcitationPlan::new(&cfg.excitation, trim.ts),
            law,
            cfg: cfg.clone(),
            trim,
            ft: FeedthroughFilter::new(taps),
            rest: None,
        })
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
        let Some((r, u_bar)) = self.set_points(t_s, &v) else {
            return self.resting(v, ft_v);
        };
        let ex = self.excitation.at(seq);
        let exc = Excitations::new(self.cfg.excitation.point, &ex);
        let r_ex = exc.at(Point::Reference);
        let input = LawInput {
            v,
            d,
            r5: [r.r_z_v + r_ex[0], r_ex[1], r_ex[2], r.r_x_v, r.r_y_v],
            dist: self.cfg.disturbance.at(t_s),
            dec: exc.at(Point::Decoupled),
        };
        let out = self.law.step(&self.cfg.loops, &input);
        let (cmd, flags) = self.command(u_bar, &out.du, &exc.at(Point::Dac));
        // the canceller is driven by what the DAC actually applies
        self.ft
            .push(std::array::from_fn(|i| cmd[i] - self.trim.u_bar_v));
        let tel = Telemetry {
            v,
            feedthrough_v: ft_v,
            loop_out_v: out.loop_out,
            reference_v: out.reference_v,
            disturbance_v: input.dist,
            u_v: cmd,
            flags,
            ..Default::default()
        };
        (cmd, self.with_excitation(tel, &ex))
    }

    /// The set points and the trim offset at `t_s`, ramped from rest during a lift-off;
    /// `None` while the disk still rests (before the ramp).
    fn set_points(&mut self, t_s: f64, v: &[f64; 5]) -> Option<(References, f64)> {
        let mut r = self.cfg.references.clone();
        let mut u_bar = self.trim.u_bar_v;
        let lo = &self.cfg.liftoff;
        if !lo.enabled {
            return Some((r, u_bar));
        }
        if t_s < lo.delay_s {
            // resting: the resting measurements become the start of the ramp
            self.rest = Some([v[0], v[3], v[4]]);
            return None;
        }
        let rest = *self.rest.get_or_insert([v[0], v[3], v[4]]);
        let p = lo.progress(t_s);
        r.r_z_v = rest[0] + p * (r.r_z_v - rest[0]);
        r.r_x_v = rest[1] + p * (r.r_x_v - rest[1]);
        r.r_y_v = rest[2] + p * (r.r_y_v - rest[2]);
        if let Some(t0) = lo.trim_start_v {
            u_bar = t0 + p * (u_bar - t0);
        }
        Some((r, u_bar))
    }

    /// A resting sample of the lift-off: hold the trim (the filters settle meanwhile).
    fn resting(&mut self, v: [f64; 5], ft_v: [f64; 5]) -> ([f64; 4], Telemetry) {
        let cmd = [self.cfg.liftoff.trim_start_v.unwrap_or(self.trim.u_bar_v); 4];
        self.ft.push(cmd.map(|c| c - self.trim.u_bar_v));
        let tel = Telemetry {
            v,
            feedthrough_v: ft_v,
            reference_v: [v[0], 0.0, 0.0, v[3], v[4]],
            u_v: cmd,
            ..Default::default()
        };
        (cmd, tel)
    }

    /// ū + the law's DAC deviations + a DAC excitation, clamped to the DAC range, and
    /// whether a channel saturated.
    fn command(&self, u_bar: f64, du: &[f64; 4], dac: &[f64; 4]) -> ([f64; 4], u32) {
        let lim = self.cfg.dac_limit_v;
        let mut flags = 0;
        let cmd: [f64; 4] = std::array::from_fn(|i| {
            let c = u_bar + du[i] + dac[i];
            if c.abs() > lim {
                flags |= TELEMETRY_SATURATED;
            }
            c.clamp(-lim, lim)
        });
        (cmd, flags)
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

/// What the law is given each sample.
struct LawInput {
    /// Decoupled outputs v and the cleaned measurements ζ − ζ_trim − feedthrough (V).
    v: [f64; 5],
    d: [f64; 6],
    /// Set points of v: [r_z, r_φ, r_θ, r_x, r_y], a reference excitation included (V).
    r5: [f64; 5],
    /// Pulses and a decoupled excitation, added to [u_z, u_φ, u_θ] (V).
    dist: [f64; 3],
    dec: [f64; 4],
}

/// What the law computed: the DAC deviations from ū, and for the telemetry the decoupled
/// loop outputs and the references.
struct LawOutput {
    du: [f64; 4],
    loop_out: [f64; 3],
    reference_v: [f64; 5],
}

impl Law {
    fn step(&mut self, loops: &Loops, i: &LawInput) -> LawOutput {
        let (v, r5, dist, dec) = (&i.v, &i.r5, &i.dist, &i.dec);
        match self {
            Law::Loops(g, lateral) => {
                // Fig. 8: u_z = G_z(r_z − v_z), u_φ = G_φ(G_x C(r_x − v_x) − v_φ),
                // u_θ = G_θ(G_y C(r_y − v_y) − v_θ), C = 1 in the paper
                let r_phi = loops.g_x * lateral[0].step(r5[3] - v[3]) + r5[1];
                let r_theta = loops.g_y * lateral[1].step(r5[4] - v[4]) + r5[2];
                let loop_out = [
                    g[0].step(r5[0] - v[0]),
                    g[1].step(r_phi - v[1]),
                    g[2].step(r_theta - v[2]),
                ];
                let total: [f64; 3] = std::array::from_fn(|k| loop_out[k] + dist[k] + dec[k]);
                LawOutput {
                    du: recouple(&total),
                    loop_out,
                    reference_v: [r5[0], r_phi, r_theta, r5[3], r5[4]],
                }
            }
            Law::StateSpace {
                k,
                input,
                output,
                y,
                u,
            } => {
                let y = &mut y[..input.channels()];
                match input {
                    InputSpace::Decoupled => {
                        for (j, yj) in y.iter_mut().enumerate() {
                            *yj = v[j] - r5[j];
                        }
                    }
                    InputSpace::Zeta => y.copy_from_slice(&i.d),
                }
                let u = &mut u[..output.channels()];
                k.step_mimo(y, u);
                let (du, loop_out) = match output {
                    OutputSpace::Decoupled => {
                        let out = [u[0], u[1], u[2]];
                        let total: [f64; 3] = std::array::from_fn(|j| out[j] + dist[j] + dec[j]);
                        (recouple(&total), out)
                    }
                    OutputSpace::Dac => {
                        let extra = recouple(&std::array::from_fn(|j| dist[j] + dec[j]));
                        (std::array::from_fn(|j| u[j] + extra[j]), [0.0; 3])
                    }
                };
                LawOutput {
                    du,
                    loop_out,
                    reference_v: *r5,
                }
            }
        }
    }
}

/// The identification signal of one sample at each injection point (zero elsewhere).
struct Excitations {
    point: Point,
    value_v: [f64; 4],
}

impl Excitations {
    fn new(point: Point, ex: &ExcitationSample) -> Self {
        Self {
            point,
            value_v: ex.value_v,
        }
    }

    /// The signal at `p`, per channel of that point (V).
    fn at(&self, p: Point) -> [f64; 4] {
        if self.point == p {
            self.value_v
        } else {
            [0.0; 4]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::excitation::Excitation;

    fn controller(point: Point, enabled: bool) -> Controller {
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
        Controller::new(&cfg, trim, &taps).expect("the reference loops")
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
