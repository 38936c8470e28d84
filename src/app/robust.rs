//! `levsim robust` and `levsim robust merge`: arguments, the progress bar and the result
//! file (the study is `analysis::robust`).
use anyhow::{Context, Result};
use levsim_engine::EngineKind;
use std::path::PathBuf;

use super::emit;

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct RobustArgs {
    #[command(subcommand)]
    merge: Option<RobustCommand>,
    /// Number of samples of the whole study.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    samples: u64,
    /// Seed: sample i depends only on (seed, i).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Plant parameters (TOML) with an optional `[uncertainty]` section.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Controller configuration (TOML).
    #[arg(long)]
    controller_config: Option<PathBuf>,
    /// Evaluate only share K of N (1-based), e.g. `--shard 3/8`; `auto`: the task of a Slurm
    /// job array (SLURM_ARRAY_TASK_*), `auto/N`: of a Kubernetes Indexed Job of N completions
    /// (JOB_COMPLETION_INDEX).
    #[arg(long, value_name = "K/N|auto|auto/N")]
    shard: Option<levsim_analysis::robust::ShardSpec>,
    /// Frequency points of the margin sweep.
    #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u64).range(20..=100_000))]
    points: u64,
    /// Check every N-th sample on the carrier-level linearization too (0: never).
    #[arg(long, default_value_t = 1000)]
    validate_every: u64,
    /// Also the stable fraction over a plane of gains: K_z values (with --ktilt), e.g.
    /// `--kz 2,4,8,16`.
    #[arg(long, value_delimiter = ',', requires = "ktilt", value_parser = levsim_cli::f64_in(0.0, true, 1e6, "gain"))]
    kz: Vec<f64>,
    /// K_tilt values of the gain plane (with --kz), e.g. `--ktilt 1,2,5,10`.
    #[arg(long, value_delimiter = ',', requires = "kz", value_parser = levsim_cli::f64_in(0.0, true, 1e6, "gain"))]
    ktilt: Vec<f64>,
    /// Also run each sample's pulse experiment in the time domain, in process and in
    /// lockstep on a nonlinear engine: peaks, touchdown, loss of levitation and the
    /// agreement with the linear verdict.
    #[arg(long)]
    time_domain: bool,
    /// --time-domain: the engine (averaged or carrier).
    #[arg(long, value_enum, default_value = "carrier", requires = "time_domain", value_parser = nonlinear_engine)]
    engine: EngineKind,
    /// --time-domain: length of the experiment (s).
    #[arg(long, default_value_t = 6.0, requires = "time_domain", value_parser = levsim_cli::f64_in(0.0, false, 3600.0, "number of seconds"))]
    duration: f64,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Result file (JSON).
    #[arg(long, short)]
    output: Option<PathBuf>,
    /// Write the figures (margin histogram, the two most influential parameters) to DIR.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
}

#[derive(clap::Subcommand)]
pub enum RobustCommand {
    /// Join the shards of one study into the result of one run.
    Merge {
        /// The shards' result files.
        #[arg(required = true)]
        parts: Vec<PathBuf>,
        #[arg(long, short)]
        output: PathBuf,
        /// Write the figures to DIR.
        #[arg(long, value_name = "DIR")]
        plots: Option<PathBuf>,
    },
}

fn robust_figures(
    r: &levsim_analysis::robust::StudyResult,
    dir: Option<&std::path::Path>,
) -> Result<()> {
    if let Some(dir) = dir {
        for p in levsim_plot::robust::figures(r, dir)? {
            eprintln!("wrote {} (+ .csv)", p.display());
        }
    }
    Ok(())
}

/// Runs `levsim robust` (or its `merge`).
pub fn run(args: &RobustArgs) -> Result<()> {
    use levsim_analysis::robust::{self, StudyConfig};
    use levsim_model::{params::Params, uncertainty};
    if let Some(RobustCommand::Merge {
        parts,
        output,
        plots,
    }) = &args.merge
    {
        let r = robust::merge(read_parts(parts, "levsim robust")?)?;
        write_json(output, &r)?;
        emit(&levsim_analysis::robust_report::summary(&r));
        return robust_figures(&r, plots.as_deref());
    }
    let output = args
        .output
        .as_ref()
        .context("--output FILE is needed (the result file)")?;
    let params = Params::load(args.config.as_deref())?;
    let ctrl = levsim_control::config::ControllerConfig::load(args.controller_config.as_deref())?;
    let cfg = StudyConfig {
        samples: args.samples,
        seed: args.seed,
        uncertainty: if params.uncertainty.is_empty() {
            uncertainty::default_tolerances()
        } else {
            params.uncertainty.clone()
        },
        k_z: ctrl.state_space.is_none().then_some(ctrl.loops.g_z.gain),
        k_tilt: ctrl.state_space.is_none().then_some(ctrl.loops.g_phi.gain),
        grid_points: args.points as usize,
        validate_every: args.validate_every,
        plant_toml: toml::to_string(&params).context("cannot write the plant configuration")?,
        controller_toml: toml::to_string(&ctrl).context("cannot write the controller file")?,
        gain_grid: (!args.kz.is_empty()).then(|| robust::GainGrid {
            k_z: args.kz.clone(),
            k_tilt: args.ktilt.clone(),
        }),
        time_domain: args
            .time_domain
            .then_some(levsim_analysis::robust_time::TimeDomain {
                engine: args.engine,
                duration_s: args.duration,
            }),
    };
    let shard = start_workers(args.threads, args.shard)?;
    let todo = shard.map_or(args.samples, |s| {
        (0..args.samples).filter(|i| i % s.n == s.k - 1).count() as u64
    });
    let bar = indicatif::ProgressBar::new(todo);
    let r = robust::run(&params, &ctrl, &cfg, shard, &|| bar.inc(1))?;
    bar.finish_and_clear();
    write_json(output, &r)?;
    emit(&levsim_analysis::robust_report::summary(&r));
    if r.summary.is_some() {
        robust_figures(&r, args.plots.as_deref())?;
    }
    Ok(())
}

/// The nonlinear engines (the sampled one is the linear study's model).
fn nonlinear_engine(s: &str) -> Result<EngineKind, String> {
    match EngineKind::from_name(s) {
        Some(k @ (EngineKind::Averaged | EngineKind::Carrier)) => Ok(k),
        _ => Err(format!(
            "`{s}` is not one of averaged, carrier (the nonlinear engines)"
        )),
    }
}

/// The shards' result files of one study or sweep (`what` names the command in errors).
pub(crate) fn read_parts<T: serde::de::DeserializeOwned>(
    parts: &[PathBuf],
    what: &str,
) -> Result<Vec<T>> {
    parts
        .iter()
        .map(|p| {
            let text = std::fs::read(p).with_context(|| format!("cannot read {}", p.display()))?;
            serde_json::from_slice(&text)
                .with_context(|| format!("{} is not a {what} result", p.display()))
        })
        .collect()
}

/// Starts `threads` workers (every core by default) and resolves the shard (`auto` from the
/// scheduler's environment).
pub(crate) fn start_workers(
    threads: Option<usize>,
    shard: Option<levsim_analysis::robust::ShardSpec>,
) -> Result<Option<levsim_analysis::robust::Shard>> {
    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .context("cannot start the worker threads")?;
    }
    shard
        .map(|s| s.resolve(&|name| std::env::var(name).ok()))
        .transpose()
        .map_err(anyhow::Error::msg)
}

/// Writes `v` to `path` through a temporary file: a failed run leaves no half file.
pub(crate) fn write_json<T: serde::Serialize>(path: &std::path::Path, v: &T) -> Result<()> {
    let tmp = path.with_extension("json.partial");
    std::fs::write(&tmp, serde_json::to_vec_pretty(v)?)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
