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

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::robust_sample::Shared;
use super::robust_time::{TimeDomain, TimeResult, TimeShared, TimeSummary};
use super::statistics::{quantile, spearman, wilson95};
use levsim_base::rng::mix;
use levsim_base::rng::Rng;
use levsim_control::config::ControllerConfig;
use levsim_model::params::Params;
use levsim_model::system::CoupledSystem;
use levsim_model::uncertainty::{self, Dist, Draws};

/// What a study evaluates.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StudyConfig {
    pub samples: u64,
    pub seed: u64,
    /// The parameter distributions (the plant TOML's `[uncertainty]`, or the defaults).
    pub uncertainty: BTreeMap<String, Dist>,
    /// K_z and K_tilt of the reference loops, for the record (`None`: a state-space law).
    pub k_z: Option<f64>,
    pub k_tilt: Option<f64>,
    /// Frequency grid of the margins.
    pub grid_points: usize,
    /// Every this many samples is also checked on the carrier-level linearization (0: none).
    pub validate_every: u64,
    /// The nominal plant (TOML, every default filled in) and the controller file (TOML) of
    /// the study, so a merge needs nothing but the shards.
    pub plant_toml: String,
    pub controller_toml: String,
    /// Also the stability of every sample over a plane of (K_z, K_tilt).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain_grid: Option<GainGrid>,
    /// Also the pulse experiment of every sample in the time domain.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_domain: Option<TimeDomain>,
}

/// The gains of the (K_z, K_tilt) plane: K_z is G_z's gain, K_tilt those of G_φ and G_θ.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct GainGrid {
    pub k_z: Vec<f64>,
    pub k_tilt: Vec<f64>,
}

/// The stable fraction at one point of the gain plane.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct GridCell {
    pub k_z: f64,
    pub k_tilt: f64,
    pub stable: u64,
    pub evaluated: u64,
    #[serde(deserialize_with = "crate::nan_json::array")]
    pub stable_fraction_wilson95: [f64; 2],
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

/// A `--shard` value: K/N given, or `auto` (`auto/N`): the index (and count) of the job-array
/// task the scheduler started this process as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShardSpec {
    Given(Shard),
    Auto { count: Option<u64> },
}

impl std::str::FromStr for ShardSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().strip_prefix("auto") {
            Some("") => Ok(ShardSpec::Auto { count: None }),
            Some(rest) => {
                let n = rest
                    .strip_prefix('/')
                    .and_then(|n| n.trim().parse::<u64>().ok())
                    .filter(|&n| n > 0)
                    .ok_or_else(|| format!("--shard: expected auto or auto/N, got {s:?}"))?;
                Ok(ShardSpec::Auto { count: Some(n) })
            }
            None => s.parse().map(ShardSpec::Given),
        }
    }
}

impl ShardSpec {
    /// The shard, reading the scheduler's variables through `var` for `auto`: a Slurm job
    /// array's SLURM_ARRAY_TASK_ID, _MIN, _STEP and _COUNT (so `--array=0-63`, `1-64` and
    /// `0-252:4` all give 1…64 of 64), or a Kubernetes Indexed Job's JOB_COMPLETION_INDEX
    /// (0-based) with the count given as `auto/N`. `N` given with Slurm must match its count.
    pub fn resolve(self, var: &dyn Fn(&str) -> Option<String>) -> Result<Shard, String> {
        let count = match self {
            ShardSpec::Given(s) => return Ok(s),
            ShardSpec::Auto { count } => count,
        };
        let num = |name: &str| -> Result<Option<u64>, String> {
            var(name)
                .map(|v| {
                    v.trim()
                        .parse::<u64>()
                        .map_err(|_| format!("--shard auto: {name} = {v:?} is not a number"))
                })
                .transpose()
        };
        let (k, n) = if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let step = num("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1);
            let n = num("SLURM_ARRAY_TASK_COUNT")?.ok_or(
                "--shard auto: SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not",
            )?;
            if id < min || (id - min) % step != 0 {
                return Err(format!("--shard auto: SLURM_ARRAY_TASK_ID {id} is not on the array's grid (min {min}, step {step})"));
            }
            if let Some(c) = count.filter(|&c| c != n) {
                return Err(format!("--shard auto/{c}: the Slurm array has {n} tasks"));
            }
            ((id - min) / step + 1, n)
        } else if let Some(index) = num("JOB_COMPLETION_INDEX")? {
            let n = count.ok_or(
                "--shard auto: JOB_COMPLETION_INDEX needs the job's completions as auto/N",
            )?;
            (index + 1, n)
        } else {
            return Err("--shard auto: neither SLURM_ARRAY_TASK_ID (a Slurm job array) nor JOB_COMPLETION_INDEX (a Kubernetes Indexed Job) is set".into());
        };
        format!("{k}/{n}").parse()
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
    #[serde(deserialize_with = "crate::nan_json::f64")]
    pub spectral_radius: f64,
    /// Multi-loop input disk margin (0 when unstable), and where it is attained (Hz).
    #[serde(deserialize_with = "crate::nan_json::f64")]
    pub disk_margin: f64,
    #[serde(deserialize_with = "crate::nan_json::f64")]
    pub disk_margin_hz: f64,
    /// Loop-at-a-time input disk margins (u_z, u_φ, u_θ).
    #[serde(deserialize_with = "crate::nan_json::vec")]
    pub channel_disk_margins: Vec<f64>,
    /// Real parts of the open-loop plant's unstable poles (rad/s, continuous equivalent).
    #[serde(deserialize_with = "crate::nan_json::vec")]
    pub unstable_poles_rad_s: Vec<f64>,
    /// The carrier-level check of this sample: (spectral radius, disk margin).
    #[serde(deserialize_with = "crate::nan_json::opt_array")]
    pub carrier_check: Option<[f64; 2]>,
    /// Stability at each point of the gain plane, K_z-major (with a gain grid).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub grid_stable: Vec<bool>,
    /// The time-domain outcome (with `--time-domain`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_domain: Option<TimeResult>,
}

/// A parameter's influence on the margin.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Sensitivity {
    /// `name` or `name[channel]`.
    pub parameter: String,
    /// Spearman rank correlation of the deviation with the disk margin.
    #[serde(deserialize_with = "crate::nan_json::f64")]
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
    #[serde(deserialize_with = "crate::nan_json::f64")]
    pub stable_fraction: f64,
    /// Wilson 95 % interval of the stable fraction.
    #[serde(deserialize_with = "crate::nan_json::array")]
    pub stable_fraction_wilson95: [f64; 2],
    /// Quantiles of the multi-loop input disk margin over the evaluated samples (unstable
    /// ones count as 0): p1, p5, p25, p50, p75, p95, p99.
    #[serde(deserialize_with = "crate::nan_json::array")]
    pub disk_margin_quantiles: [f64; 7],
    #[serde(deserialize_with = "crate::nan_json::f64")]
    pub nominal_disk_margin: f64,
    /// The samples with the smallest margins (index order among equals).
    pub worst: Vec<SampleResult>,
    /// Sorted by |rank correlation|, largest first.
    pub sensitivity: Vec<Sensitivity>,
    /// Carrier-level checks: count, largest |Δ spectral radius|, largest |Δ disk margin|.
    pub carrier_checks: u64,
    #[serde(deserialize_with = "crate::nan_json::f64")]
    pub carrier_max_radius_diff: f64,
    #[serde(deserialize_with = "crate::nan_json::f64")]
    pub carrier_max_margin_diff: f64,
    /// The stable fraction over the gain plane (with a gain grid), K_z-major.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub gain_grid: Vec<GridCell>,
    /// The time-domain outcomes together (with `--time-domain`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_domain: Option<TimeSummary>,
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

/// Why a study could not be run or its shards joined.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error(transparent)]
    Params(#[from] levsim_model::params::ParamError),
    #[error(transparent)]
    Controller(#[from] levsim_control::config::ConfigError),
    #[error(transparent)]
    Law(#[from] levsim_control::state_space::StateSpaceError),
    #[error(
        "a gain plane varies the reference loops' gains; this controller is a state-space law"
    )]
    GainGridNeedsLoops,
    #[error("nothing to merge")]
    NothingToMerge,
    #[error("the parts are of different studies (config, seed or samples differ)")]
    DifferentStudies,
    #[error("sample {index} is {what} (a shard is missing or given twice)")]
    Shard { index: usize, what: &'static str },
    #[error("{got} of {want} samples (a shard is missing)")]
    Incomplete { got: usize, want: u64 },
}

/// Evaluates the samples of `shard` (all when `None`); `progress` is called after each.
pub fn run(
    base: &Params,
    ctrl: &ControllerConfig,
    cfg: &StudyConfig,
    shard: Option<Shard>,
    progress: &(dyn Fn() + Sync),
) -> Result<StudyResult, StudyError> {
    let shared = Shared::new(base, ctrl, cfg)?;
    let time = match &cfg.time_domain {
        Some(td) => Some(TimeShared::new(*td, &CoupledSystem::new(base)?, ctrl)),
        None => None,
    };
    let indices: Vec<u64> = (0..cfg.samples)
        .filter(|i| shard.is_none_or(|s| i % s.n == s.k - 1))
        .collect();
    let samples: Vec<SampleResult> = indices
        .par_iter()
        .map(|&i| {
            let draws = uncertainty::draw(&cfg.uncertainty, &mut Rng::new(mix(cfg.seed, i)));
            let check = cfg.validate_every > 0 && i % cfg.validate_every == 0;
            let mut r = shared.evaluate(i, draws, check);
            if let (Some(t), None) = (&time, &r.rejected) {
                match t.run(&uncertainty::apply(base, &r.draws), r.stable) {
                    Ok(td) => r.time_domain = Some(td),
                    Err(e) => r.rejected = Some(format!("time domain: {e}")),
                }
            }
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
pub fn merge(parts: Vec<StudyResult>) -> Result<StudyResult, StudyError> {
    let first = parts.first().ok_or(StudyError::NothingToMerge)?;
    let cfg = first.config.clone();
    let base = Params::from_toml_str(&cfg.plant_toml, "the study's plant configuration")?;
    let ctrl = ControllerConfig::from_toml_str(&cfg.controller_toml, "the study's controller")?;
    let mut samples = Vec::new();
    for p in parts {
        if p.config != cfg {
            return Err(StudyError::DifferentStudies);
        }
        samples.extend(p.samples);
    }
    samples.sort_by_key(|s| s.index);
    for (want, s) in samples.iter().enumerate() {
        if s.index != want as u64 {
            return Err(StudyError::Shard {
                index: want,
                what: if s.index > want as u64 {
                    "missing"
                } else {
                    "duplicated"
                },
            });
        }
    }
    if samples.len() as u64 != cfg.samples {
        return Err(StudyError::Incomplete {
            got: samples.len(),
            want: cfg.samples,
        });
    }
    let shared = Shared::new(&base, &ctrl, &cfg)?;
    let summary = Some(summarize(&shared, &cfg, &samples));
    Ok(StudyResult {
        config: cfg,
        shard: None,
        summary,
        samples,
    })
}

/// Samples by margin, smallest (the unstable ones, at 0) first, index order among equals.
fn worst_first(mut v: Vec<&SampleResult>) -> Vec<&SampleResult> {
    v.sort_by(|a, b| {
        a.disk_margin
            .total_cmp(&b.disk_margin)
            .then(a.index.cmp(&b.index))
    });
    v
}

impl StudyResult {
    /// The `n` evaluated samples with the smallest margins (unstable ones first).
    pub fn worst_samples(&self, n: usize) -> Vec<&SampleResult> {
        let ev = self
            .samples
            .iter()
            .filter(|s| s.rejected.is_none())
            .collect();
        worst_first(ev).into_iter().take(n).collect()
    }
}

fn summarize(shared: &Shared, cfg: &StudyConfig, samples: &[SampleResult]) -> Summary {
    let ev: Vec<&SampleResult> = samples.iter().filter(|s| s.rejected.is_none()).collect();
    let stable = ev.iter().filter(|s| s.stable).count() as u64;
    let n = ev.len() as u64;
    let mut margins: Vec<f64> = ev.iter().map(|s| s.disk_margin).collect();
    margins.sort_by(f64::total_cmp);
    let qs = [0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99].map(|q| quantile(&margins, q));
    let worst = worst_first(ev.clone())
        .into_iter()
        .take(5)
        .cloned()
        .collect();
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
    let mut gain_grid = Vec::new();
    if let Some(g) = &cfg.gain_grid {
        for (a, &k_z) in g.k_z.iter().enumerate() {
            for (b, &k_tilt) in g.k_tilt.iter().enumerate() {
                let at = a * g.k_tilt.len() + b;
                let stable = ev
                    .iter()
                    .filter(|s| s.grid_stable.get(at).copied().unwrap_or(false))
                    .count() as u64;
                gain_grid.push(GridCell {
                    k_z,
                    k_tilt,
                    stable,
                    evaluated: n,
                    stable_fraction_wilson95: wilson95(stable, n),
                });
            }
        }
    }
    let time: Vec<(u64, &TimeResult)> = ev
        .iter()
        .filter_map(|s| s.time_domain.as_ref().map(|t| (s.index, t)))
        .collect();
    Summary {
        gain_grid,
        time_domain: cfg
            .time_domain
            .as_ref()
            .map(|td| super::robust_time::summarize(td, &time)),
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
    fn shard_auto_reads_slurm_and_kubernetes_indices() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |name: &str| {
                pairs
                    .iter()
                    .find(|(k, _)| *k == name)
                    .map(|(_, v)| v.to_string())
            }
        };
        let auto: ShardSpec = "auto".parse().unwrap();
        let shard = |k, n| Ok(Shard { k, n });
        // --array=0-63 and --array=1-64: the same 64 shards
        let zero = env(&[
            ("SLURM_ARRAY_TASK_ID", "0"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_COUNT", "64"),
        ]);
        assert_eq!(auto.resolve(&zero), shard(1, 64));
        let one = env(&[
            ("SLURM_ARRAY_TASK_ID", "64"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "64"),
        ]);
        assert_eq!(auto.resolve(&one), shard(64, 64));
        let stepped = env(&[
            ("SLURM_ARRAY_TASK_ID", "8"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_STEP", "4"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ]);
        assert_eq!(auto.resolve(&stepped), shard(3, 4));
        let k8s = env(&[("JOB_COMPLETION_INDEX", "9")]);
        assert_eq!(
            "auto/10".parse::<ShardSpec>().unwrap().resolve(&k8s),
            shard(10, 10)
        );
        // what cannot be resolved says why
        let err = |spec: &str, e: &dyn Fn(&str) -> Option<String>| {
            spec.parse::<ShardSpec>().unwrap().resolve(e).unwrap_err()
        };
        assert!(err("auto", &k8s).contains("auto/N"));
        assert!(err("auto", &env(&[])).contains("neither"));
        assert!(err("auto/32", &zero).contains("64 tasks"));
        assert!(err("auto/5", &k8s).contains("1 ≤ K ≤ N"), "index 9 of 5");
        assert!("auto/0".parse::<ShardSpec>().is_err());
        assert_eq!(
            "3/8".parse::<ShardSpec>().unwrap().resolve(&zero),
            shard(3, 8)
        );
    }

    #[test]
    fn a_summary_without_numbers_reads_back() {
        // every sample rejected: no quantiles, no fraction (NaN, written as null)
        let s = Summary {
            evaluated: 0,
            rejected: 4,
            stable: 0,
            stable_fraction: f64::NAN,
            stable_fraction_wilson95: [f64::NAN; 2],
            disk_margin_quantiles: [f64::NAN; 7],
            nominal_disk_margin: 0.4,
            worst: vec![],
            sensitivity: vec![],
            carrier_checks: 0,
            carrier_max_radius_diff: f64::NAN,
            carrier_max_margin_diff: 0.0,
            gain_grid: vec![],
            time_domain: None,
        };
        let text = serde_json::to_string(&s).unwrap();
        assert!(
            text.contains("\"disk_margin_quantiles\":[null,null"),
            "{text}"
        );
        let back: Summary = serde_json::from_str(&text).unwrap();
        assert!(back.disk_margin_quantiles.iter().all(|q| q.is_nan()));
        assert!(back.stable_fraction.is_nan() && back.carrier_max_radius_diff.is_nan());
        assert_eq!(back.nominal_disk_margin, 0.4);
    }

    #[test]
    fn shards_parse_and_refuse_nonsense() {
        assert_eq!("2/8".parse::<Shard>().unwrap(), Shard { k: 2, n: 8 });
        for bad in ["0/4", "5/4", "3", "a/b", "1/0"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }
}
