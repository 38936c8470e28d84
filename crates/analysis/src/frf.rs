//! The plant's frequency response measured in closed loop (docs/identification.md).
//!
//! With a stabilizing controller in the loop the plant input u is correlated with the
//! output noise, and the ratio of output to input spectra (the "naive" open-loop estimate
//! S_ζu S_uu⁻¹) tends to −1/C where the noise dominates. The excitation r is external to
//! the loop, so at each excited DFT line k the indirect (joint input–output) estimate
//! P̂(k) = Y(k) Rᴴ(k) (U(k) Rᴴ(k))⁻¹ is consistent; Y, U, R stack the spectra of the
//! experiments (columns) that excite line k, averaged over the measured periods. The
//! period-to-period spread gives each element's standard deviation.
use nalgebra::{Complex, DMatrix};
use rustfft::FftPlanner;

type C64 = Complex<f64>;

/// One sample of an identification experiment.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IdTick {
    pub seq: u64,
    /// ζ1–ζ6 (V).
    pub zeta_v: [f64; 6],
    /// Plant input in the estimator's basis: u1…u4 or [u_z, u_φ, u_θ, 0] (V).
    pub input_v: [f64; 4],
    /// The excitation injected, per channel of its point (V).
    pub r_v: [f64; 4],
    pub block: u32,
    /// Samples per period (0: not part of an experiment).
    pub period: u32,
    /// A settle period: not measured.
    pub settling: bool,
    /// False when the sample cannot be trusted (clamped command, disturbance pulse, lost
    /// levitation); its whole period is dropped.
    pub valid: bool,
}

/// How many inputs and excitation channels the estimate has.
#[derive(Debug, Clone, Copy)]
pub struct FrfLayout {
    /// Number of plant inputs in `input_v` (4: u1…u4, 3: u_z, u_φ, u_θ).
    pub inputs: usize,
    /// Which excitation channels of `r_v` are excited (indices).
    pub r_channels: [bool; 4],
}

/// The estimate at one excited line.
#[derive(Debug, Clone)]
pub struct LineEstimate {
    pub bin: usize,
    pub freq_hz: f64,
    /// P̂ (6 × inputs) from the period-averaged spectra.
    pub p: DMatrix<C64>,
    /// The estimate of each measured period.
    pub per_period: Vec<DMatrix<C64>>,
    /// Naive estimate Σ Y Uᴴ (Σ U Uᴴ)⁻¹ over periods and experiments.
    pub naive: Option<DMatrix<C64>>,
    /// Per output: periodic power over total power at the line (1 without noise).
    pub coherence: Vec<f64>,
    /// The same over all outputs together (power-weighted).
    pub coherence_all: f64,
    /// Condition number of U Rᴴ.
    pub cond: f64,
    /// Largest |R| at this line relative to the largest over all lines.
    pub excitation_rel: f64,
    /// Output power at the neighbouring non-excited bins over the line's (noise, leakage
    /// and nonlinear distortion), all outputs together; None without such bins.
    pub detection_rel: Option<f64>,
}

/// The naive estimate at a bin that is not excited: there only the loop's noise moves u.
#[derive(Debug, Clone)]
pub struct NoiseLine {
    pub bin: usize,
    pub freq_hz: f64,
    pub naive: DMatrix<C64>,
}

/// Everything measured.
#[derive(Debug, Clone)]
pub struct FrfEstimate {
    pub ts: f64,
    pub period_samples: usize,
    pub blocks: usize,
    /// Measured periods used per block.
    pub periods: usize,
    /// Periods dropped: a gap in the samples, or an untrusted sample.
    pub dropped_periods: usize,
    pub lines: Vec<LineEstimate>,
    pub noise_lines: Vec<NoiseLine>,
}

/// An identification cannot be made from these samples.
#[derive(Debug, thiserror::Error)]
pub enum FrfError {
    #[error("no excitation in the data: the controller's telemetry shows no excitation block")]
    NoExcitation,
    #[error("the blocks use different period lengths ({0} and {1} samples)")]
    MixedPeriods(usize, usize),
    #[error("block {block} has no complete measured period ({dropped} dropped)")]
    NoPeriod { block: u32, dropped: usize },
    #[error("U·Rᴴ is singular at every line: {blocks} experiment block(s) cannot separate {inputs} inputs (a truncated recording, or not every channel of the injection point excited)")]
    Rank { inputs: usize, blocks: usize },
}

/// The spectra of one measured period: rows = bins 0..=kmax, columns = 6 ζ, inputs, 4 r.
struct PeriodSpectra(DMatrix<C64>);

fn spectra(ticks: &[IdTick], kmax: usize, planner: &mut FftPlanner<f64>) -> PeriodSpectra {
    let n = ticks.len();
    let fft = planner.plan_fft_forward(n);
    let mut out = DMatrix::zeros(kmax + 1, 14);
    let mut buf = vec![C64::new(0.0, 0.0); n];
    for col in 0..14 {
        for (b, t) in buf.iter_mut().zip(ticks) {
            let v = match col {
                0..=5 => t.zeta_v[col],
                6..=9 => t.input_v[col - 6],
                _ => t.r_v[col - 10],
            };
            *b = C64::new(v, 0.0);
        }
        fft.process(&mut buf);
        for k in 0..=kmax {
            out[(k, col)] = buf[k];
        }
    }
    PeriodSpectra(out)
}

/// The highest bin any block's reference excites (from each block's first period).
fn highest_excited_bin(
    blocks: &[Vec<&[IdTick]>],
    r_idx: &[usize],
    n: usize,
    planner: &mut FftPlanner<f64>,
) -> usize {
    let fft = planner.plan_fft_forward(n);
    let top = (n - 1) / 2;
    let mut mags = vec![0.0f64; top + 1];
    for period in blocks.iter().filter_map(|b| b.first()) {
        for &c in r_idx {
            let mut buf: Vec<C64> = period.iter().map(|t| C64::new(t.r_v[c], 0.0)).collect();
            fft.process(&mut buf);
            for (m, v) in mags.iter_mut().zip(&buf) {
                *m = m.max(v.norm());
            }
        }
    }
    let peak = mags[1..].iter().copied().fold(0.0, f64::max);
    (1..=top)
        .rev()
        .find(|&k| mags[k] > 1e-9 * peak)
        .unwrap_or(1)
        .min(top.saturating_sub(2))
}

/// The measured, complete, trusted periods of each block.
/// Period length, each block's measured periods, and the number of periods dropped.
type Periods<'a> = (usize, Vec<Vec<&'a [IdTick]>>, usize);

fn periods_of(ticks: &[IdTick]) -> Result<Periods<'_>, FrfError> {
    let mut blocks: Vec<Vec<&[IdTick]>> = vec![];
    let mut n_period = 0usize;
    let mut dropped = 0;
    let mut i = 0;
    while i < ticks.len() {
        let t = &ticks[i];
        if t.period == 0 || t.settling {
            i += 1;
            continue;
        }
        let n = t.period as usize;
        if n_period != 0 && n != n_period {
            return Err(FrfError::MixedPeriods(n_period, n));
        }
        n_period = n;
        let b = t.block as usize;
        if blocks.len() <= b {
            blocks.resize(b + 1, vec![]);
        }
        // the rest of this block's measured samples
        let start = i;
        while i < ticks.len()
            && ticks[i].block == t.block
            && ticks[i].period as usize == n
            && !ticks[i].settling
        {
            i += 1;
        }
        let run = &ticks[start..i];
        let first = run[0].seq;
        for chunk in run.chunks(n) {
            let complete = chunk.len() == n
                && chunk[n - 1].seq - chunk[0].seq == (n - 1) as u64
                && (chunk[0].seq - first).is_multiple_of(n as u64);
            if complete && chunk.iter().all(|t| t.valid) {
                blocks[b].push(chunk);
            } else {
                dropped += 1;
            }
        }
    }
    if n_period == 0 {
        return Err(FrfError::NoExcitation);
    }
    Ok((n_period, blocks, dropped))
}

/// Columns of `s` for one bin: (ζ, inputs, r) as vectors.
fn at(
    s: &PeriodSpectra,
    k: usize,
    inputs: usize,
    r_idx: &[usize],
) -> (Vec<C64>, Vec<C64>, Vec<C64>) {
    let row = s.0.row(k);
    (
        (0..6).map(|c| row[c]).collect(),
        (0..inputs).map(|c| row[6 + c]).collect(),
        r_idx.iter().map(|&c| row[10 + c]).collect(),
    )
}

fn stack(cols: &[Vec<C64>]) -> DMatrix<C64> {
    DMatrix::from_fn(cols[0].len(), cols.len(), |i, j| cols[j][i])
}

fn cond(m: &DMatrix<C64>) -> f64 {
    let sv = m.clone().singular_values();
    let (mx, mn) = (sv.max(), sv.min());
    if mn > 0.0 {
        mx / mn
    } else {
        f64::INFINITY
    }
}

/// Y Rᴴ (U Rᴴ)⁻¹, None when U Rᴴ is singular.
fn indirect(y: &DMatrix<C64>, u: &DMatrix<C64>, r: &DMatrix<C64>) -> Option<DMatrix<C64>> {
    let rh = r.adjoint();
    let inv = (u * &rh).try_inverse()?;
    Some(y * rh * inv)
}

/// Estimate the plant's frequency response from closed-loop samples sorted by seq.
pub fn estimate(ticks: &[IdTick], layout: &FrfLayout, ts: f64) -> Result<FrfEstimate, FrfError> {
    let (n, blocks, dropped) = periods_of(ticks)?;
    for (b, periods) in blocks.iter().enumerate() {
        if periods.is_empty() {
            return Err(FrfError::NoPeriod {
                block: b as u32,
                dropped,
            });
        }
    }
    let np = blocks.iter().map(Vec::len).min().unwrap_or(0);
    let r_idx: Vec<usize> = (0..4).filter(|&c| layout.r_channels[c]).collect();
    let mut planner = FftPlanner::new();
    let kmax = highest_excited_bin(&blocks, &r_idx, n, &mut planner) + 2;
    let spec: Vec<Vec<PeriodSpectra>> = blocks
        .iter()
        .map(|ps| {
            ps[..np]
                .iter()
                .map(|p| spectra(p, kmax, &mut planner))
                .collect()
        })
        .collect();
    // the excited bins of each block, from its reference spectrum
    let r_mag = |b: usize, k: usize| {
        r_idx
            .iter()
            .map(|&c| spec[b][0].0[(k, 10 + c)].norm())
            .fold(0.0, f64::max)
    };
    let r_peak = (0..blocks.len())
        .flat_map(|b| (1..=kmax).map(move |k| (b, k)))
        .map(|(b, k)| r_mag(b, k))
        .fold(0.0, f64::max);
    let excited = |b: usize, k: usize| r_mag(b, k) > 1e-9 * r_peak;
    let is_line = |k: usize| (0..blocks.len()).any(|b| excited(b, k));
    let f0 = 1.0 / (n as f64 * ts);
    let mut lines = vec![];
    let mut noise_lines = vec![];
    let mut singular = 0;
    for k in 1..=kmax {
        let bl: Vec<usize> = (0..blocks.len()).filter(|&b| excited(b, k)).collect();
        if bl.is_empty() {
            if lines.is_empty() {
                continue;
            }
            if let Some(nl) = noise_line(&spec, k, layout.inputs, f0) {
                noise_lines.push(nl);
            }
            continue;
        }
        let periods = line_periods(&spec, &bl, k, layout.inputs, &r_idx);
        let (y, u, r) = (
            period_mean(&periods, 0),
            period_mean(&periods, 1),
            period_mean(&periods, 2),
        );
        let Some(p) = indirect(&y, &u, &r) else {
            singular += 1;
            continue;
        };
        let sp = spread(&periods, &y, layout.inputs);
        lines.push(LineEstimate {
            bin: k,
            freq_hz: k as f64 * f0,
            naive: sp.naive,
            cond: cond(&(&u * r.adjoint())),
            excitation_rel: bl.iter().map(|&b| r_mag(b, k)).fold(0.0, f64::max) / r_peak,
            p,
            per_period: sp.per_period,
            coherence: sp.coherence,
            coherence_all: sp.coherence_all,
            detection_rel: detection(&spec, k, &y, is_line, kmax),
        });
    }
    if lines.is_empty() && singular > 0 {
        return Err(FrfError::Rank {
            inputs: layout.inputs,
            blocks: blocks.len(),
        });
    }
    Ok(FrfEstimate {
        ts,
        period_samples: n,
        blocks: blocks.len(),
        periods: np,
        dropped_periods: dropped,
        lines,
        noise_lines,
    })
}

/// Y, U, R of each measured period at bin `k`: one column per block exciting it (`bl`).
fn line_periods(
    spec: &[Vec<PeriodSpectra>],
    bl: &[usize],
    k: usize,
    inputs: usize,
    r_idx: &[usize],
) -> Vec<[DMatrix<C64>; 3]> {
    let np = spec.first().map_or(0, Vec::len);
    (0..np)
        .map(|p_i| {
            let cols: Vec<_> = bl
                .iter()
                .map(|&b| at(&spec[b][p_i], k, inputs, r_idx))
                .collect();
            [
                stack(&cols.iter().map(|c| c.0.clone()).collect::<Vec<_>>()),
                stack(&cols.iter().map(|c| c.1.clone()).collect::<Vec<_>>()),
                stack(&cols.iter().map(|c| c.2.clone()).collect::<Vec<_>>()),
            ]
        })
        .collect()
}

/// The mean over the periods of Y (`j` = 0), U (1) or R (2).
fn period_mean(periods: &[[DMatrix<C64>; 3]], j: usize) -> DMatrix<C64> {
    let sum = periods[1..]
        .iter()
        .fold(periods[0][j].clone(), |acc, p| acc + &p[j]);
    sum * C64::new(1.0 / periods.len() as f64, 0.0)
}

/// What the periods of a line say beside its estimate.
struct Spread {
    /// Each period's own indirect estimate.
    per_period: Vec<DMatrix<C64>>,
    /// The naive open-loop estimate S_yu S_uu⁻¹ (biased toward −1/C in closed loop).
    naive: Option<DMatrix<C64>>,
    /// The periodic share of each output's power, and of all outputs'.
    coherence: Vec<f64>,
    coherence_all: f64,
}

fn spread(periods: &[[DMatrix<C64>; 3]], y: &DMatrix<C64>, inputs: usize) -> Spread {
    let np = periods.len() as f64;
    let mut per_period = vec![];
    let (mut syu, mut suu) = (
        DMatrix::<C64>::zeros(6, inputs),
        DMatrix::<C64>::zeros(inputs, inputs),
    );
    let mut total = [0.0; 6];
    for [yp, up, rp] in periods {
        if let Some(e) = indirect(yp, up, rp) {
            per_period.push(e);
        }
        syu += yp * up.adjoint();
        suu += up * up.adjoint();
        for (i, t) in total.iter_mut().enumerate() {
            *t += yp.row(i).iter().map(|v| v.norm_sqr()).sum::<f64>() / np;
        }
    }
    let periodic: Vec<f64> = (0..6)
        .map(|i| y.row(i).iter().map(|v| v.norm_sqr()).sum())
        .collect();
    let coherence = (0..6)
        .map(|i| {
            if total[i] > 0.0 {
                periodic[i] / total[i]
            } else {
                1.0
            }
        })
        .collect();
    let all_total: f64 = total.iter().sum();
    let coherence_all = if all_total > 0.0 {
        periodic.iter().sum::<f64>() / all_total
    } else {
        1.0
    };
    Spread {
        per_period,
        naive: suu.try_inverse().map(|inv| syu * inv),
        coherence,
        coherence_all,
    }
}

/// Output power at the non-excited bins k±1, k±2 relative to the line's, all outputs.
fn detection(
    spec: &[Vec<PeriodSpectra>],
    k: usize,
    y: &DMatrix<C64>,
    is_line: impl Fn(usize) -> bool,
    kmax: usize,
) -> Option<f64> {
    let nb: Vec<usize> = [k.wrapping_sub(2), k.wrapping_sub(1), k + 1, k + 2]
        .into_iter()
        .filter(|&j| j >= 1 && j <= kmax && !is_line(j))
        .collect();
    if nb.is_empty() {
        return None;
    }
    let count = (spec.len() * spec[0].len() * nb.len()) as f64;
    let line: f64 = y.iter().map(|v| v.norm_sqr()).sum::<f64>() / y.ncols() as f64;
    let det: f64 = spec
        .iter()
        .flatten()
        .flat_map(|s| {
            nb.iter()
                .flat_map(move |&j| (0..6).map(move |i| s.0[(j, i)].norm_sqr()))
        })
        .sum::<f64>()
        / count;
    Some(if line > 0.0 {
        det / line
    } else {
        f64::INFINITY
    })
}

/// The naive estimate at a non-excited bin, over every period of every block.
fn noise_line(spec: &[Vec<PeriodSpectra>], k: usize, inputs: usize, f0: f64) -> Option<NoiseLine> {
    let (mut syu, mut suu) = (
        DMatrix::<C64>::zeros(6, inputs),
        DMatrix::<C64>::zeros(inputs, inputs),
    );
    for s in spec.iter().flatten() {
        let (y, u, _) = at(s, k, inputs, &[]);
        let y = DMatrix::from_column_slice(6, 1, &y);
        let u = DMatrix::from_column_slice(inputs, 1, &u);
        syu += &y * u.adjoint();
        suu += &u * u.adjoint();
    }
    if cond(&suu) > 1e8 {
        return None;
    }
    Some(NoiseLine {
        bin: k,
        freq_hz: k as f64 * f0,
        naive: syu * suu.try_inverse()?,
    })
}

/// Per-element standard deviation of the period-averaged estimate, from the spread of the
/// per-period estimates (NaN with fewer than two periods).
pub fn sigma(per_period: &[DMatrix<C64>], rows: usize, cols: usize) -> DMatrix<f64> {
    let p = per_period.len();
    if p < 2 {
        return DMatrix::from_element(rows, cols, f64::NAN);
    }
    DMatrix::from_fn(rows, cols, |i, j| {
        let mean: C64 = per_period.iter().map(|m| m[(i, j)]).sum::<C64>() / p as f64;
        let ss: f64 = per_period
            .iter()
            .map(|m| (m[(i, j)] - mean).norm_sqr())
            .sum();
        (ss / (p * (p - 1)) as f64).sqrt()
    })
}
