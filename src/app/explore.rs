//! `levsim explore` and `levsim explore merge`: arguments, the progress bar, the result file
//! and the per-design files (the sweep is `analysis::explore`).
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::emit;
use super::robust::{read_parts, start_workers, write_json};
use levsim_analysis::explore::{self, ExploreConfig, ExploreResult};

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct ExploreArgs {
    #[command(subcommand)]
    merge: Option<ExploreCommand>,
    /// Axes, comma-separated: `KEY=A:B:N` (linear), `KEY=A:B:N:log`, `KEY=v1|v2|…` for plant
    /// TOML keys (`disk.radius_m`, `layout.primary.inner_radius_r`, …), and
    /// `layout=FILE|FILE|…` for TOML files merged over the base plant file.
    #[arg(long, action = clap::ArgAction::Append)]
    sweep: Vec<String>,
    /// Pair the axes' values (a list of designs; equal lengths) instead of their grid.
    #[arg(long)]
    zip: bool,
    /// Base plant parameters (TOML); the defaults without it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Controller file (TOML): the reference loops by default, retuned on every design.
    #[arg(long)]
    controller_config: Option<PathBuf>,
    /// Evaluate only share K of N (1-based); `auto` or `auto/N` as for `levsim robust`.
    #[arg(long, value_name = "K/N|auto|auto/N")]
    shard: Option<levsim_analysis::robust::ShardSpec>,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Result file (JSON).
    #[arg(long, short)]
    output: Option<PathBuf>,
    /// Write each design's plant file and retuned controller file to DIR
    /// (design-INDEX.plant.toml, design-INDEX.controller.toml).
    #[arg(long, value_name = "DIR")]
    write: Option<PathBuf>,
    /// Write the design charts to DIR.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
}

#[derive(clap::Subcommand)]
pub enum ExploreCommand {
    /// Join the shards of one sweep into the result of one run.
    Merge {
        /// The shards' result files.
        #[arg(required = true)]
        parts: Vec<PathBuf>,
        #[arg(long, short)]
        output: PathBuf,
        /// Write the design charts to DIR.
        #[arg(long, value_name = "DIR")]
        plots: Option<PathBuf>,
    },
}

fn read_text(path: &str) -> Result<String, String> {
    levsim_base::files::read_text(Path::new(path), levsim_base::files::MAX_CONFIG_BYTES)
        .map_err(|e| format!("cannot read {path}: {e}"))
}

fn finish(r: &ExploreResult, output: &Path, plots: Option<&Path>) -> Result<()> {
    write_json(output, r)?;
    emit(&levsim_analysis::explore_report::summary(r));
    if let Some(dir) = plots {
        for p in levsim_plot::explore::figures(r, dir)? {
            eprintln!("wrote {} (+ .csv)", p.display());
        }
    }
    Ok(())
}

/// Runs `levsim explore` (or its `merge`).
pub fn run(args: &ExploreArgs) -> Result<()> {
    if let Some(ExploreCommand::Merge {
        parts,
        output,
        plots,
    }) = &args.merge
    {
        let v: Vec<ExploreResult> = read_parts(parts, "levsim explore")?;
        return finish(&explore::merge(v)?, output, plots.as_deref());
    }
    let output = args
        .output
        .as_ref()
        .context("--output FILE is needed (the result file)")?;
    if args.sweep.is_empty() {
        anyhow::bail!("--sweep KEY=A:B:N,… is needed (the axes of the design space)");
    }
    let plant_toml = match &args.config {
        Some(p) => read_text(&p.display().to_string()).map_err(anyhow::Error::msg)?,
        None => String::new(),
    };
    let base = levsim_model::params::Params::from_toml_str(
        &plant_toml,
        &args
            .config
            .as_ref()
            .map_or("the defaults".into(), |p| p.display().to_string()),
    )?;
    let ctrl = levsim_control::config::ControllerConfig::load(args.controller_config.as_deref())?;
    let mut overlays = BTreeMap::new();
    let mut axes = Vec::new();
    for s in &args.sweep {
        axes.extend(explore::parse_axes(s, &mut overlays, &read_text)?);
    }
    let cfg = ExploreConfig {
        axes,
        zip: args.zip,
        plant_toml,
        controller_toml: toml::to_string(&ctrl).context("cannot write the controller file")?,
        overlays,
        rule: explore::base_rule(&base, &ctrl)?,
    };
    let shard = start_workers(args.threads, args.shard)?;
    let n = cfg.count()?;
    let todo = shard.map_or(n, |s| (0..n).filter(|i| i % s.n == s.k - 1).count() as u64);
    let bar = indicatif::ProgressBar::new(todo);
    let r = explore::run(&cfg, &ctrl, shard, &|| bar.inc(1))?;
    bar.finish_and_clear();
    if let Some(dir) = &args.write {
        write_designs(&r, &ctrl, dir)?;
    }
    finish(&r, output, args.plots.as_deref())
}

/// Each evaluated design's plant file and (retuned) controller file.
fn write_designs(
    r: &ExploreResult,
    ctrl: &levsim_control::config::ControllerConfig,
    dir: &Path,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for d in r.designs.iter().filter(|d| d.error.is_none()) {
        let params = r.config.params(&d.values).map_err(anyhow::Error::msg)?;
        let c = d
            .retuned
            .as_ref()
            .map_or(ctrl.clone(), |t| explore::retuned_controller(ctrl, t));
        for (what, text) in [
            ("plant", toml::to_string(&params)?),
            ("controller", toml::to_string(&c)?),
        ] {
            let path = dir.join(format!("design-{}.{what}.toml", d.index));
            std::fs::write(&path, text)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    Ok(())
}
