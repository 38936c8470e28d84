//! What `levsim identify --closed-loop` writes (id.json) and prints.
use super::plant_id::{Frf, InputBasis, Parametric, PlantId};
use super::plant_id_compare::{Comparison, ResponseErrors};
use nalgebra::{Complex, DMatrix};
use serde::Serialize;
use std::path::Path;

type C64 = Complex<f64>;

/// A complex matrix with its element standard deviations.
#[derive(Serialize)]
pub struct MatOut {
    pub re: Vec<Vec<f64>>,
    pub im: Vec<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sigma: Option<Vec<Vec<f64>>>,
}

fn rows<T: Copy>(m: &DMatrix<T>, f: impl Fn(T) -> f64) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| f(m[(i, j)])).collect())
        .collect()
}

pub fn mat(g: &DMatrix<C64>, s: Option<&DMatrix<f64>>) -> MatOut {
    MatOut {
        re: rows(g, |c| c.re),
        im: rows(g, |c| c.im),
        sigma: s.map(|s| rows(s, |v| v)),
    }
}

fn at(f: &Frf, i: usize) -> MatOut {
    mat(&f.g[i], Some(&f.sigma[i]))
}

/// One excited line.
#[derive(Serialize)]
pub struct LineOut {
    pub freq_hz: f64,
    pub bin: usize,
    pub reliable: bool,
    pub unreliable_because: Vec<&'static str>,
    /// Periodic over total output power at the line, all outputs; and per output ζ1…ζ6.
    pub coherence: f64,
    pub coherence_per_output: Vec<f64>,
    pub cond: f64,
    pub excitation_rel: f64,
    /// Neighbouring non-excited bins over the line (dB), worst output.
    pub detection_db: Option<f64>,
    /// ζ/u in the input basis.
    pub plant: MatOut,
    /// M P N.
    pub decoupled: MatOut,
    pub plant_mech: Option<MatOut>,
    pub decoupled_mech: Option<MatOut>,
    /// Naive S_ζu S_uu⁻¹, decoupled.
    pub naive_decoupled: Option<MatOut>,
}

/// The naive estimate at a non-excited bin.
#[derive(Serialize)]
pub struct NoiseOut {
    pub freq_hz: f64,
    pub naive_decoupled: MatOut,
}

/// The identification as written to id.json.
#[derive(Serialize)]
pub struct IdReport<'a> {
    pub input_basis: InputBasis,
    pub inputs: &'static [&'static str],
    pub period_samples: usize,
    pub blocks: usize,
    pub periods: usize,
    pub dropped_periods: usize,
    pub lines: Vec<LineOut>,
    /// At most 200 log-spaced non-excited bins.
    pub noise_lines: Vec<NoiseOut>,
    pub parametric: Option<&'a Parametric>,
    pub fit_error: Option<&'a str>,
}

impl<'a> IdReport<'a> {
    pub fn new(id: &'a PlantId) -> Self {
        let e = &id.estimate;
        let lines = e
            .lines
            .iter()
            .enumerate()
            .map(|(i, l)| LineOut {
                freq_hz: l.freq_hz,
                bin: l.bin,
                reliable: id.unreliable[i].is_empty(),
                unreliable_because: id.unreliable[i].clone(),
                coherence: l.coherence_all,
                coherence_per_output: l.coherence.clone(),
                cond: l.cond,
                excitation_rel: l.excitation_rel,
                detection_db: l.detection_rel.map(|d| 10.0 * d.log10()),
                plant: at(&id.plant, i),
                decoupled: at(&id.decoupled, i),
                plant_mech: id.plant_mech.as_ref().map(|f| at(f, i)),
                decoupled_mech: id.decoupled_mech.as_ref().map(|f| at(f, i)),
                naive_decoupled: id.naive_decoupled[i].as_ref().map(|n| mat(n, None)),
            })
            .collect();
        // at most 200 bins, log-spaced: the first bin at or above each of 200 geometric steps
        let fr = &id.noise_freq_hz;
        let (lo, hi) = (
            fr.first().copied().unwrap_or(1.0),
            fr.last().copied().unwrap_or(1.0),
        );
        let ratio = (hi / lo).powf(1.0 / 199.0);
        let mut next = lo;
        let mut keep = vec![];
        for (i, &f) in fr.iter().enumerate() {
            if f >= next {
                keep.push(i);
                while next <= f {
                    next *= ratio;
                }
            }
        }
        let noise_lines = keep
            .into_iter()
            .map(|i| NoiseOut {
                freq_hz: id.noise_freq_hz[i],
                naive_decoupled: mat(&id.noise_naive_decoupled[i], None),
            })
            .collect();
        IdReport {
            input_basis: id.basis,
            inputs: match id.basis {
                InputBasis::Dac => &["u1", "u2", "u3", "u4"],
                InputBasis::Decoupled => &["u_z", "u_phi", "u_theta"],
            },
            period_samples: e.period_samples,
            blocks: e.blocks,
            periods: e.periods,
            dropped_periods: e.dropped_periods,
            lines,
            noise_lines,
            parametric: id.parametric.as_ref(),
            fit_error: id.fit_error.as_deref(),
        }
    }
}

fn pct(v: f64) -> String {
    format!("{:.3} %", 100.0 * v)
}

fn errors_line(name: &str, e: &ResponseErrors) -> String {
    format!(
        "  {name}: largest line error ‖P̂ − P‖/‖P‖ {}, {} of {} values within ±3σ\n",
        pct(e.max_line_rel_error),
        pct(e.within_3sigma),
        e.compared_values
    )
}

/// The printed summary.
pub fn summary(id: &PlantId, cmp: Option<&Comparison>, written: &Path) -> String {
    let e = &id.estimate;
    let reliable = id.unreliable.iter().filter(|r| r.is_empty()).count();
    let coh = e
        .lines
        .iter()
        .zip(&id.unreliable)
        .filter(|(_, r)| r.is_empty())
        .map(|(l, _)| l.coherence_all)
        .fold(1.0, f64::min);
    let coh = if reliable > 0 {
        format!(", coherence ≥ {coh:.4}")
    } else {
        String::new()
    };
    let mut s = format!(
        "closed-loop identification, inputs {}: {} lines ({} reliable{}) from {} blocks × {} periods of {} samples ({} periods dropped)\n",
        match id.basis {
            InputBasis::Dac => "u1…u4",
            InputBasis::Decoupled => "u_z, u_φ, u_θ",
        },
        e.lines.len(),
        reliable,
        coh,
        e.blocks,
        e.periods,
        e.period_samples,
        e.dropped_periods
    );
    match (&id.parametric, &id.fit_error) {
        (Some(p), _) => {
            s += &format!(
                "  fitted {} over {:.3}–{:.1} Hz ({} lines): order {} ({})\n",
                p.fitted, p.band_hz[0], p.band_hz[1], p.lines_used, p.order, p.rule
            );
            for q in p.poles.iter().filter(|q| q.kind != "other") {
                s += &format!(
                    "    {:>9.4} ± {:.4} {:+9.4}j ± {:.4} rad/s  {:.4} Hz  ζ={:.4}  {}\n",
                    q.re, q.sigma_re, q.im, q.sigma_im, q.freq_hz, q.damping, q.kind
                );
            }
        }
        (None, Some(err)) => s += &format!("  no parametric model: {err}\n"),
        _ => {}
    }
    if let Some(c) = cmp {
        s += "compared with the model:\n";
        s += &errors_line("plant ζ/u", &c.plant);
        s += &errors_line("decoupled M P N", &c.decoupled);
        if let Some(m) = &c.plant_mech {
            s += &errors_line("P − P_ft (measured FIR)", m);
        }
        for p in &c.poles {
            match (p.identified, p.rel_error) {
                (Some(q), Some(r)) => {
                    s += &format!(
                        "  {} pole {:.4}{:+.4}j: identified {:.4}{:+.4}j, error {}\n",
                        p.kind,
                        p.model[0],
                        p.model[1],
                        q[0],
                        q[1],
                        pct(r)
                    )
                }
                _ => {
                    s += &format!(
                        "  {} pole {:.4}{:+.4}j: not identified\n",
                        p.kind, p.model[0], p.model[1]
                    )
                }
            }
        }
    }
    s += &format!("wrote {}\n", written.display());
    s
}
