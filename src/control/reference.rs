//! The reference controller of MODEL-SPEC §5 (Figs. 6 and 8), one sample at a time:
//! offset removal, M, feedthrough cancellation, G_z, G_φ, G_θ, the lateral loops through
//! the tilt references, the disturbance pulses, N, the trim offset ū and DAC saturation.
use super::closed_loop::discretize_loops;
use super::config::ControllerConfig;
use super::decoupling::{decouple, recouple};
use super::feedthrough::{FeedthroughFilter, FirTaps};
use super::lti::DiscreteSs;
use crate::ipc::messages::ControllerTelemetry;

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

/// Bit 0 of `ControllerTelemetry::flags`: a DAC channel saturated.
pub const TELEMETRY_SATURATED: u32 = 1;

pub struct ReferenceController {
    cfg: ControllerConfig,
    trim: PlantTrim,
    loops: [DiscreteSs; 3],
    ft: FeedthroughFilter,
}

impl ReferenceController {
    pub fn new(cfg: &ControllerConfig, trim: PlantTrim, taps: &FirTaps) -> Self {
        Self {
            loops: discretize_loops(&cfg.loops, trim.ts),
            cfg: cfg.clone(),
            trim,
            ft: FeedthroughFilter::new(taps),
        }
    }

    /// Number of FIR taps in use.
    pub fn taps(&self) -> usize {
        self.ft.len()
    }

    /// One sample: ζ[k] → u[k] (total DAC voltages, trim included) and its telemetry.
    pub fn step(&mut self, seq: u64, zeta: &[f64; 6]) -> ([f64; 4], ControllerTelemetry) {
        let t_s = seq as f64 * self.trim.ts;
        // offset removal, then v = M(ζ − ζ_trim − Σ H_i u[k−i])
        let ft = self.ft.estimate();
        let d: [f64; 6] = std::array::from_fn(|i| zeta[i] - self.trim.zeta_trim_v[i] - ft[i]);
        let v = decouple(&d);
        let ft_v = decouple(&ft);
        let r = &self.cfg.references;
        let l = &self.cfg.loops;
        // Fig. 8: u_z = G_z(r_z − v_z), u_φ = G_φ(G_x(r_x − v_x) − v_φ), u_θ = G_θ(G_y(r_y − v_y) − v_θ)
        let r_phi = l.g_x * (r.r_x_v - v[3]);
        let r_theta = l.g_y * (r.r_y_v - v[4]);
        let loop_out = [
            self.loops[0].step(r.r_z_v - v[0]),
            self.loops[1].step(r_phi - v[1]),
            self.loops[2].step(r_theta - v[2]),
        ];
        let dist = self.cfg.disturbance.at(t_s);
        let total: [f64; 3] = std::array::from_fn(|i| loop_out[i] + dist[i]);
        let u = recouple(&total);
        let lim = self.cfg.dac_limit_v;
        let mut flags = 0;
        let cmd: [f64; 4] = std::array::from_fn(|i| {
            let c = self.trim.u_bar_v + u[i];
            if c.abs() > lim {
                flags |= TELEMETRY_SATURATED;
            }
            c.clamp(-lim, lim)
        });
        // the canceller is driven by what the DAC actually applies
        self.ft
            .push(std::array::from_fn(|i| cmd[i] - self.trim.u_bar_v));
        let tel = ControllerTelemetry {
            seq,
            t_ns: (t_s * 1e9).round() as u64,
            v,
            feedthrough_v: ft_v,
            loop_out_v: loop_out,
            reference_v: [r.r_z_v, r_phi, r_theta, r.r_x_v, r.r_y_v],
            disturbance_v: dist,
            u_v: cmd,
            flags,
        };
        (cmd, tel)
    }
}
