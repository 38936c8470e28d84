//! `levsim robust`: the reference loop on plants drawn from the `[uncertainty]` of the
//! plant TOML (docs/model.md, "Uncertainty").
//!
//! Sample i depends only on (seed, i): its deviations are drawn from a generator seeded
//! with a mix of both. Each sample is built, trimmed and linearized (the averaged
//! linearization; every `validate_every`-th sample also on the carrier-level one, and the
//! agreement is reported), and the loop is closed with the given controller, whose
//! feedthrough canceller keeps the *nominal* P_ft as the real controller does. Recorded per
//! sample: stability (closed-loop spectral radius < 1), the unstable open-loop poles, and the
//! disk margins at the plant input (loop at a time and all three channels at once, balanced).
//! A shard (`--shard K/N`) evaluates the samples i ≡ K−1 (mod N); [`merge`] of all shards
//! gives exactly the result of one run.
use std::collections::BTreeMap;

use nalgebra::{Complex, DMatrix};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::hessenberg::HessenbergModel;
use super::margins::{mu_upper_bound, Grid};
use crate::control::closed_loop::{closed_loop_radius, MimoController};
use crate::control::config::Loops;
use crate::control::decoupling::{m_matrix, n_matrix};
use crate::engine::realism::mismatched_system;
use crate::model::linearize::{averaged_sampled, carrier_sampled, SampledModel};
use crate::model::params::Params;
use crate::model::system::CoupledSystem;
use crate::model::uncertainty::{self, Dist, Draws};
use crate::numerics::discrete_response;
use crate::rng::Rng;

type C = Complex<f64>;

/// What a study evaluates.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StudyConfig {
    pub samples: u64,
    pub seed: u64,
    /// The parameter distributions (the plant TOML's `[uncertainty]`, or the defaults).
    pub uncertainty: BTreeMap<String, Dist>,
    /// K_z and K_tilt of the loops, for the record.
    pub k_z: f64,
    pub k_tilt: f64,
    /// Frequency grid of the margins.
    pub grid_points: usize,
    /// Every this many samples is also checked on the carrier-level linearization (0: none).
    pub validate_every: u64,
}

/// Which share of the samples one process evaluates: K of N (1-based).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub struct Shard {
    pub k: u64,
    pub n: u64,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard: expected K/N, got {s:?}"))?;
        let (k, n): (u64, u64) = (
            k.trim()
                .parse()
                .map_err(|_| format!("--shard: K = {k:?} is not a number"))?,
            n.trim()
                .parse()
                .map_err(|_| format!("--shard: N = {n:?} is not a number"))?,
        );
        if n == 0 || k == 0 || k > n {
            return Err(format!("--shard: need 1 ≤ K ≤ N, got {k}/{n}"));
        }
        Ok(Shard { k, n })
    }
}

/// One sample's outcome.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SampleResult {
    pub index: u64,
    pub draws: Draws,
    /// Why the sample was not evaluated (validation failed, the trim did not converge, …).
    pub rejected: Option<String>,
    pub stable: bool,
    pub spectral_radius: f64,
    /// Multi-loop input disk margin (0 when unstable), and where it is attained (Hz).
    pub disk_margin: f64,
    pub disk_margin_hz: f64,
    /// Loop-at-a-time input disk margins (u_z, u_φ, u_θ).
    pub channel_disk_margins: [f64; 3],
    /// Real parts of the open-loop plant's unstable poles (rad/s, continuous equivalent).
    pub unstable_poles_rad_s: Vec<f64>,
    /// The carrier-level check of this sample: (spectral radius, disk margin).
    pub carrier_check: Option<[f64; 2]>,
}

/// A parameter's influence on the margin.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Sensitivity {
    /// `name` or `name[channel]`.
    pub parameter: String,
    /// Spearman rank correlation of the deviation with the disk margin.
    pub rank_correlation: f64,
    /// One at a time: the margin with this parameter at −limit and at +limit (all
    /// channels), the others nominal; `None` where that plant fails validation.
    pub one_at_a_time: [Option<f64>; 2],
}

/// What the samples say together.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    pub evaluated: u64,
    pub rejected: u64,
    pub stable: u64,
    pub stable_fraction: f64,
    /// Wilson 95 % interval of the stable fraction.
    pub stable_fraction_wilson95: [f64; 2],
    /// Quantiles of the multi-loop input disk margin over the evaluated samples (unstable
    /// ones count as 0): p1, p5, p25, p50, p75, p95, p99.
    pub disk_margin_quantiles: [f64; 7],
    pub nominal_disk_margin: f64,
    /// The samples with the smallest margins (index order among equals).
    pub worst: Vec<SampleResult>,
    /// Sorted by |rank correlation|, largest first.
    pub sensitivity: Vec<Sensitivity>,
    /// Carrier-level checks: count, largest |Δ spectral radius|, largest |Δ disk margin|.
    pub carrier_checks: u64,
    pub carrier_max_radius_diff: f64,
    pub carrier_max_margin_diff: f64,
}

/// The output file of a run, a shard or a merge.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StudyResult {
    pub config: StudyConfig,
    /// The shard this file holds; `None` for a whole study.
    pub shard: Option<Shard>,
    /// `None` in a shard's file (merge computes it).
    pub summary: Option<Summary>,
    pub samples: Vec<SampleResult>,
}

/// The nominal parts every sample shares: the canceller's P_ft, the controller, the grid.
struct Shared {
    base: Params,
    loops: Loops,
    ft: SampledModel,
    /// M P_ft N and K on the grid.
    omegas: Vec<f64>,
    mft_n: Vec<DMatrix<C>>,
    k: Vec<DMatrix<C>>,
    km: MimoController,
    ft_carrier: Option<SampledModel>,
}

fn mix(seed: u64, i: u64) -> u64 {
    // splitmix64 of seed and index: neighbouring indices get unrelated streams
    let mut x = seed ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

impl Shared {
    fn new(base: &Params, loops: &Loops, cfg: &StudyConfig) -> Result<Self, String> {
        let sys = CoupledSystem::new(base).map_err(|e| e.to_string())?;
        let ft = averaged_sampled(&sys, true);
        let omegas = Grid {
            f_min_hz: 1e-5,
            points: cfg.grid_points,
        }
        .omegas(sys.ts);
        let km = MimoController::new(loops, sys.ts);
        let (m, n) = (
            m_matrix().map(|v| C::new(v, 0.0)),
            n_matrix().map(|v| C::new(v, 0.0)),
        );
        let mft_n = omegas
            .iter()
            .map(|&w| &m * discrete_response(&ft.phi, &ft.gamma, &ft.c, w, ft.ts) * &n)
            .collect();
        let k = omegas
            .iter()
            .map(|&w| {
                discrete_response(&km.a, &km.b, &km.c, w, sys.ts) + km.d.map(|v| C::new(v, 0.0))
            })
            .collect();
        let ft_carrier = (cfg.validate_every > 0).then(|| {
            carrier_sampled(
                &sys,
                sys.params.numerics.magnus_steps_per_carrier as usize,
                true,
            )
        });
        Ok(Shared {
            base: base.clone(),
            loops: loops.clone(),
            ft,
            omegas,
            mft_n,
            k,
            km,
            ft_carrier,
        })
    }

    /// (multi-loop α, its ω, loop-at-a-time α) at the input of `plant` (Γ scaled by `gain`).
    fn input_margins(&self, plant: &SampledModel, gain: &[f64; 4]) -> (f64, f64, [f64; 3]) {
        let h = HessenbergModel::new(plant, gain);
        let (m, n) = (
            m_matrix().map(|v| C::new(v, 0.0)),
            n_matrix().map(|v| C::new(v, 0.0)),
        );
        let mut peaks = [0.0f64; 3];
        let mut cands: Vec<(f64, usize, DMatrix<C>)> = Vec::with_capacity(self.omegas.len());
        for (i, &w) in self.omegas.iter().enumerate() {
            let p = &m * h.response(w) * &n - &self.mft_n[i];
            let x = DMatrix::identity(3, 3) - &self.k[i] * p;
            let Some(s) = x.try_inverse() else {
                return (0.0, w, [0.0; 3]);
            };
            let sh = s - DMatrix::identity(3, 3) * C::new(0.5, 0.0);
            for j in 0..3 {
                peaks[j] = peaks[j].max(sh[(j, j)].norm());
            }
            cands.push((sh.singular_values().max(), i, sh));
        }
        // μ ≤ σ̄: visit the frequencies by σ̄, stop when σ̄ cannot beat the best μ
        cands.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let (mut best, mut at) = (0.0f64, 0usize);
        for (sv, i, sh) in &cands {
            if *sv <= best {
                break;
            }
            let mu = mu_upper_bound(sh);
            if mu > best {
                best = mu;
                at = *i;
            }
        }
        // refine between the grid neighbours of the worst point (golden section on log ω)
        let mu_at = |w: f64| -> f64 {
            let p = &m * h.response(w) * &n - &m * self.ft_response(w) * &n;
            let x = DMatrix::identity(3, 3) - self.k_response(w) * p;
            x.try_inverse().map_or(f64::INFINITY, |s| {
                mu_upper_bound(&(s - DMatrix::identity(3, 3) * C::new(0.5, 0.0)))
            })
        };
        let (mut a, mut b) = (
            self.omegas[at.saturating_sub(1)].ln(),
            self.omegas[(at + 1).min(self.omegas.len() - 1)].ln(),
        );
        let g = 0.618_033_988_75;
        let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
        let (mut f1, mut f2) = (mu_at(x1.exp()), mu_at(x2.exp()));
        for _ in 0..24 {
            if f1 > f2 {
                b = x2;
                x2 = x1;
                f2 = f1;
                x1 = b - g * (b - a);
                f1 = mu_at(x1.exp());
            } else {
                a = x1;
                x1 = x2;
                f1 = f2;
                x2 = a + g * (b - a);
                f2 = mu_at(x2.exp());
            }
        }
        let (mut w_best, mut mu_best) = (self.omegas[at], best);
        for (x, f) in [(x1, f1), (x2, f2)] {
            if f > mu_best {
                mu_best = f;
                w_best = x.exp();
            }
        }
        (1.0 / mu_best, w_best, peaks.map(|p| 1.0 / p))
    }

    fn ft_response(&self, w: f64) -> DMatrix<C> {
        discrete_response(&self.ft.phi, &self.ft.gamma, &self.ft.c, w, self.ft.ts)
    }

    fn k_response(&self, w: f64) -> DMatrix<C> {
        discrete_response(&self.km.a, &self.km.b, &self.km.c, w, self.ft.ts)
            + self.km.d.map(|v| C::new(v, 0.0))
    }

    fn evaluate(&self, index: u64, draws: Draws, with_carrier: bool) -> SampleResult {
        let mut r = SampleResult {
            index,
            draws,
            rejected: None,
            stable: false,
            spectral_radius: f64::NAN,
            disk_margin: 0.0,
            disk_margin_hz: 0.0,
            channel_disk_margins: [0.0; 3],
            unstable_poles_rad_s: Vec::new(),
            carrier_check: None,
        };
        let p = uncertainty::apply(&self.base, &r.draws);
        if let Err(e) = p.validate() {
            r.rejected = Some(e.to_string());
            return r;
        }
        let sys = match CoupledSystem::new(&p) {
            Ok(s) => s,
            Err(e) => {
                r.rejected = Some(e.to_string());
                return r;
            }
        };
        let mm = &p.realism.mismatch;
        let sys = if mm.is_zero() {
            sys
        } else {
            mismatched_system(&sys, mm)
        };
        let gain: [f64; 4] = std::array::from_fn(|i| 1.0 + mm.u_gain[i]);
        let plant = scaled_inputs(averaged_sampled(&sys, false), &gain);
        r.spectral_radius = closed_loop_radius(&plant, &self.ft, &self.loops);
        r.stable = r.spectral_radius < 1.0;
        r.unstable_poles_rad_s = unstable_poles(&plant);
        if r.stable {
            let (a, w, ch) = self.input_margins(&plant, &[1.0; 4]);
            r.disk_margin = a;
            r.disk_margin_hz = w / (2.0 * std::f64::consts::PI);
            r.channel_disk_margins = ch;
        }
        if with_carrier {
            if let Some(ftc) = &self.ft_carrier {
                let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
                let pc = scaled_inputs(carrier_sampled(&sys, steps, false), &gain);
                let rc = closed_loop_radius(&pc, ftc, &self.loops);
                let ac = if rc < 1.0 {
                    self.input_margins(&pc, &[1.0; 4]).0
                } else {
                    0.0
                };
                r.carrier_check = Some([rc, ac]);
            }
        }
        r
    }
}

fn scaled_inputs(mut m: SampledModel, gain: &[f64; 4]) -> SampledModel {
    for (j, g) in gain.iter().enumerate() {
        m.gamma.column_mut(j).scale_mut(*g);
    }
    m
}

fn unstable_poles(m: &SampledModel) -> Vec<f64> {
    let mut v: Vec<f64> = m
        .scaled_phi()
        .complex_eigenvalues()
        .iter()
        .filter(|l| l.norm() > 1.0)
        .map(|l| l.norm().ln() / m.ts)
        .collect();
    v.sort_by(|a, b| b.total_cmp(a));
    v
}

/// Evaluates the samples of `shard` (all when `None`); `progress` is called after each.
pub fn run(
    base: &Params,
    loops: &Loops,
    cfg: &StudyConfig,
    shard: Option<Shard>,
    progress: &(dyn Fn() + Sync),
) -> Result<StudyResult, String> {
    let shared = Shared::new(base, loops, cfg)?;
    let indices: Vec<u64> = (0..cfg.samples)
        .filter(|i| shard.is_none_or(|s| i % s.n == s.k - 1))
        .collect();
    let samples: Vec<SampleResult> = indices
        .par_iter()
        .map(|&i| {
            let draws = uncertainty::draw(&cfg.uncertainty, &mut Rng::new(mix(cfg.seed, i)));
            let check = cfg.validate_every > 0 && i % cfg.validate_every == 0;
            let r = shared.evaluate(i, draws, check);
            progress();
            r
        })
        .collect();
    let summary = match shard {
        Some(_) => None,
        None => Some(summarize(&shared, cfg, &samples)),
    };
    Ok(StudyResult {
        config: cfg.clone(),
        shard,
        summary,
        samples,
    })
}

/// Joins the shards of one study into the result one run would have given.
pub fn merge(base: &Params, loops: &Loops, parts: Vec<StudyResult>) -> Result<StudyResult, String> {
    let first = parts.first().ok_or("nothing to merge")?;
    let cfg = first.config.clone();
    let mut samples = Vec::new();
    for p in parts {
        if p.config != cfg {
            return Err(
                "the parts are of different studies (config, seed or samples differ)".into(),
            );
        }
        samples.extend(p.samples);
    }
    samples.sort_by_key(|s| s.index);
    for (want, s) in samples.iter().enumerate() {
        if s.index != want as u64 {
            return Err(format!(
                "sample {} is {} (a shard is missing or given twice)",
                want,
                if s.index > want as u64 {
                    "missing"
                } else {
                    "duplicated"
                }
            ));
        }
    }
    if samples.len() as u64 != cfg.samples {
        return Err(format!(
            "{} of {} samples (a shard is missing)",
            samples.len(),
            cfg.samples
        ));
    }
    let shared = Shared::new(base, loops, &cfg)?;
    let summary = Some(summarize(&shared, &cfg, &samples));
    Ok(StudyResult {
        config: cfg,
        shard: None,
        summary,
        samples,
    })
}

/// The Wilson score interval of s successes in n trials at z = 1.96.
pub fn wilson95(s: u64, n: u64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (p, n, z) = (s as f64 / n as f64, n as f64, 1.959_963_984_540_054);
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z / d * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    [(c - h).max(0.0), (c + h).min(1.0)]
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let x = q * (sorted.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    if i + 1 < sorted.len() {
        sorted[i] * (1.0 - f) + sorted[i + 1] * f
    } else {
        sorted[i]
    }
}

fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]).then(a.cmp(&b)));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0;
        for &k in &idx[i..=j] {
            r[k] = avg;
        }
        i = j + 1;
    }
    r
}

/// Spearman's ρ of two equally long series (0 if either is constant).
pub fn spearman(x: &[f64], y: &[f64]) -> f64 {
    let (rx, ry) = (ranks(x), ranks(y));
    let n = rx.len() as f64;
    let (mx, my) = (rx.iter().sum::<f64>() / n, ry.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in rx.iter().zip(&ry) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    if sxx == 0.0 || syy == 0.0 {
        0.0
    } else {
        sxy / (sxx * syy).sqrt()
    }
}

fn summarize(shared: &Shared, cfg: &StudyConfig, samples: &[SampleResult]) -> Summary {
    let ev: Vec<&SampleResult> = samples.iter().filter(|s| s.rejected.is_none()).collect();
    let stable = ev.iter().filter(|s| s.stable).count() as u64;
    let n = ev.len() as u64;
    let mut margins: Vec<f64> = ev.iter().map(|s| s.disk_margin).collect();
    margins.sort_by(f64::total_cmp);
    let qs = [0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99].map(|q| quantile(&margins, q));
    let mut worst: Vec<&SampleResult> = ev.clone();
    worst.sort_by(|a, b| {
        a.disk_margin
            .total_cmp(&b.disk_margin)
            .then(a.index.cmp(&b.index))
    });
    let worst = worst.into_iter().take(5).cloned().collect();
    let y: Vec<f64> = ev.iter().map(|s| s.disk_margin).collect();
    let nominal = shared.evaluate(u64::MAX, Draws::new(), false).disk_margin;
    let mut sensitivity = Vec::new();
    for (name, dist) in &cfg.uncertainty {
        let channels = ev
            .first()
            .map_or(1, |s| s.draws.get(name).map_or(1, Vec::len));
        let lim = dist.limit();
        let oat = |sign: f64| {
            let mut d = Draws::new();
            d.insert(name.clone(), vec![sign * lim; channels]);
            let r = shared.evaluate(u64::MAX, d, false);
            r.rejected.is_none().then_some(r.disk_margin)
        };
        let one = [oat(-1.0), oat(1.0)];
        for c in 0..channels {
            let x: Vec<f64> = ev
                .iter()
                .map(|s| {
                    s.draws
                        .get(name)
                        .and_then(|v| v.get(c))
                        .copied()
                        .unwrap_or(0.0)
                })
                .collect();
            sensitivity.push(Sensitivity {
                parameter: if channels > 1 {
                    format!("{name}[{c}]")
                } else {
                    name.clone()
                },
                rank_correlation: spearman(&x, &y),
                one_at_a_time: one,
            });
        }
    }
    sensitivity.sort_by(|a, b| {
        b.rank_correlation
            .abs()
            .total_cmp(&a.rank_correlation.abs())
            .then(a.parameter.cmp(&b.parameter))
    });
    let checks: Vec<(&SampleResult, [f64; 2])> = ev
        .iter()
        .filter_map(|s| s.carrier_check.map(|c| (*s, c)))
        .collect();
    Summary {
        evaluated: n,
        rejected: samples.len() as u64 - n,
        stable,
        stable_fraction: if n > 0 { stable as f64 / n as f64 } else { 0.0 },
        stable_fraction_wilson95: wilson95(stable, n),
        disk_margin_quantiles: qs,
        nominal_disk_margin: nominal,
        worst,
        sensitivity,
        carrier_checks: checks.len() as u64,
        carrier_max_radius_diff: checks
            .iter()
            .map(|(s, c)| (s.spectral_radius - c[0]).abs())
            .fold(0.0, f64::max),
        carrier_max_margin_diff: checks
            .iter()
            .map(|(s, c)| (s.disk_margin - c[1]).abs())
            .fold(0.0, f64::max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_the_textbook_values() {
        // 81 of 263 (Wilson 1927 style check): [0.2553, 0.3662]
        let [lo, hi] = wilson95(81, 263);
        assert!(
            (lo - 0.2553).abs() < 5e-4 && (hi - 0.3662).abs() < 5e-4,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson95(0, 100);
        assert!(lo.abs() < 1e-15, "{lo}");
        assert!((hi - 0.0370).abs() < 5e-4, "{hi}");
    }

    #[test]
    fn spearman_of_monotone_and_reversed_series() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert!((spearman(&x, &[10.0, 20.0, 25.0, 80.0, 81.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&x, &[5.0, 4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert_eq!(spearman(&x, &[1.0; 5]), 0.0);
    }

    #[test]
    fn shards_parse_and_refuse_nonsense() {
        assert_eq!("2/8".parse::<Shard>().unwrap(), Shard { k: 2, n: 8 });
        for bad in ["0/4", "5/4", "3", "a/b", "1/0"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }
}
