//! What the generated controller computes, independent of the language: the controller file
//! realized for a plant (trim, canceller taps, set points, pulses as sample ranges, DAC
//! limit and the law in one realization). The C emitter writes it out and the executor
//! (super::exec) runs it in Rust in either precision.
use levsim_control::config::{channel_index, ControllerConfig};
use levsim_control::controller::PlantTrim;
use levsim_control::feedthrough::FirTaps;
use levsim_control::state_space::{InputSpace, OutputSpace, StateSpaceError};

use super::realization::{Law, Realization};

/// A pulse of the disturbance (Sec. VI) as the samples it covers: seq in [first, end).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pulse {
    pub first: u64,
    pub end: u64,
    /// 0 = u_z, 1 = u_φ, 2 = u_θ.
    pub channel: usize,
}

/// The controller, realized.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub realization: Realization,
    pub ts_s: f64,
    /// Trim offset ū (V) and the measurement offsets at equilibrium (V).
    pub u_bar_v: f64,
    pub zeta_trim_v: [f64; 6],
    /// H_1…H_n of the canceller (none when it is off).
    pub taps: Vec<[[f64; 4]; 6]>,
    pub taps_source: String,
    /// Set points [r_z, r_x, r_y] (V).
    pub references_v: [f64; 3],
    pub pulse_amplitude_v: f64,
    pub pulses: Vec<Pulse>,
    pub dac_limit_v: f64,
    pub law: Law,
}

/// A controller file the generator cannot write.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("the excitation is not generated (it is an identification tool of levsim-controller); set excitation.enabled = false")]
    Excitation,
    #[error("the lift-off ramp is not generated; set liftoff.enabled = false (the generated controller starts at the trim)")]
    Liftoff,
    #[error("realization `{0}` needs the reference loops' factors; a [state_space] law is generated as `ss` or `delta`")]
    Realization(&'static str),
    #[error(transparent)]
    StateSpace(#[from] StateSpaceError),
}

/// The first sample k whose time k·ts (as the Rust controller computes it) is at or after
/// `t_s`.
fn first_sample_at(t_s: f64, ts: f64) -> u64 {
    let mut k = (t_s / ts).ceil().max(0.0) as u64;
    while k > 0 && (k - 1) as f64 * ts >= t_s {
        k -= 1;
    }
    while (k as f64) * ts < t_s {
        k += 1;
    }
    k
}

impl Plan {
    /// The controller of `cfg` for a plant with `trim`, its canceller's `taps`, in `r`.
    pub fn new(
        cfg: &ControllerConfig,
        trim: &PlantTrim,
        taps: &FirTaps,
        r: Realization,
    ) -> Result<Self, PlanError> {
        if cfg.excitation.enabled {
            return Err(PlanError::Excitation);
        }
        if cfg.liftoff.enabled {
            return Err(PlanError::Liftoff);
        }
        let ts = trim.ts;
        let (k, spaces) = match &cfg.state_space {
            None => (None, (InputSpace::Decoupled, OutputSpace::Decoupled)),
            Some(ss) => {
                if !r.fits_state_space() {
                    return Err(PlanError::Realization(r.name()));
                }
                (Some(ss.discretize(ts)?), (ss.input, ss.output))
            }
        };
        let d = &cfg.disturbance;
        let pulses = d
            .start_s
            .iter()
            .zip(&d.channel)
            .filter_map(|(start, ch)| {
                Some(Pulse {
                    first: first_sample_at(*start, ts),
                    end: first_sample_at(start + d.width_s, ts),
                    channel: channel_index(ch)?,
                })
            })
            .collect();
        let (taps, taps_source) = if cfg.feedthrough.enabled {
            (taps.taps.clone(), taps.source.clone())
        } else {
            (vec![], "none (feedthrough.enabled = false)".into())
        };
        Ok(Self {
            realization: r,
            ts_s: ts,
            u_bar_v: trim.u_bar_v,
            zeta_trim_v: trim.zeta_trim_v,
            taps,
            taps_source,
            references_v: [
                cfg.references.r_z_v,
                cfg.references.r_x_v,
                cfg.references.r_y_v,
            ],
            pulse_amplitude_v: d.amplitude_v,
            pulses,
            dac_limit_v: cfg.dac_limit_v,
            law: Law::new(&cfg.loops, k.as_ref(), spaces, ts, r),
        })
    }

    /// Number of states of the law.
    pub fn law_states(&self) -> usize {
        match &self.law {
            Law::Loops { g, lateral, .. } => {
                g.iter().map(|c| c.states()).sum::<usize>() + 2 * lateral.states()
            }
            Law::StateSpace { form, .. } => form.states(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use levsim_control::config::Disturbance;

    #[test]
    fn pulses_cover_the_samples_the_rust_controller_pulses() {
        let ts = 200e-6;
        let d = Disturbance::default();
        let cfg = ControllerConfig::default();
        let trim = PlantTrim {
            u_bar_v: 1.0,
            zeta_trim_v: [0.0; 6],
            ts,
        };
        let taps = FirTaps {
            ts,
            taps: vec![],
            source: String::new(),
        };
        let p = Plan::new(&cfg, &trim, &taps, Realization::Ss).unwrap();
        assert_eq!(p.pulses.len(), 3);
        for k in 0..30_000u64 {
            let want = d.at(k as f64 * ts);
            let mut got = [0.0; 3];
            for q in p.pulses.iter().filter(|q| k >= q.first && k < q.end) {
                got[q.channel] += p.pulse_amplitude_v;
            }
            assert_eq!(got, want, "k {k}");
        }
    }

    #[test]
    fn what_cannot_be_generated_is_refused_by_name() {
        let trim = PlantTrim {
            u_bar_v: 1.0,
            zeta_trim_v: [0.0; 6],
            ts: 2e-4,
        };
        let taps = FirTaps {
            ts: 2e-4,
            taps: vec![],
            source: String::new(),
        };
        let mut cfg = ControllerConfig::default();
        cfg.liftoff.enabled = true;
        let e = Plan::new(&cfg, &trim, &taps, Realization::Sos).unwrap_err();
        assert!(e.to_string().contains("liftoff.enabled"), "{e}");
        let mut cfg = ControllerConfig::default();
        cfg.excitation.enabled = true;
        let e = Plan::new(&cfg, &trim, &taps, Realization::Sos).unwrap_err();
        assert!(e.to_string().contains("excitation.enabled"), "{e}");
    }
}
