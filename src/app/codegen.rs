//! `levsim codegen`: arguments, the controller's setup for the plant, the generated files and
//! the word-length table (the generator and the analysis are `levsim_codegen`).
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

use super::emit;
use levsim_codegen::check::{self, Experiment, LoopPlant};
use levsim_codegen::emit_c::{emit as emit_c, CType};
use levsim_codegen::plan::Plan;
use levsim_codegen::realization::Realization;
use levsim_control::config::ControllerConfig;
use levsim_control::feedthrough::FirTaps;
use levsim_engine::EngineKind;
use levsim_model::{params::Params, system::CoupledSystem};

#[derive(clap::Args)]
pub struct CodegenArgs {
    /// Plant parameters (TOML): the trim, the offsets and the canceller's model taps are
    /// compiled in.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The controller file (TOML or .json); the reference controller without it.
    #[arg(long)]
    controller_config: Option<PathBuf>,
    /// FIR taps file from `levsim identify` (overrides the controller file's taps_file).
    #[arg(long)]
    fir: Option<PathBuf>,
    /// Write the controller (levsim_controller.h, levsim_controller.c) and the hosted and
    /// bare-metal harness beside it to DIR.
    #[arg(long, short, value_name = "DIR")]
    output: Option<PathBuf>,
    /// The arithmetic of the generated code.
    #[arg(long, value_enum, default_value = "f32")]
    precision: PrecisionArg,
    /// The realization of the law; without it, the one the word-length analysis chooses.
    #[arg(long, value_parser = |s: &str| s.parse::<Realization>())]
    realization: Option<Realization>,
    /// Print the word-length analysis: every realization in f64, f32 and Q31 (poles,
    /// margins) and the pulse experiment flown in f64 and f32.
    #[arg(long)]
    check: bool,
    /// With --check: the engine of the flights.
    #[arg(long, value_enum, default_value = "sampled")]
    engine: EngineKind,
    /// With --check: the length of the flights (s; the pulse experiment is 6 s).
    #[arg(long, default_value_t = 6.0, value_parser = levsim_cli::f64_in(0.0, false, 600.0, "duration"))]
    duration: f64,
    /// With --check: one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(clap::ValueEnum, Clone, Copy, PartialEq, Eq)]
enum PrecisionArg {
    F64,
    F32,
}

/// Runs `levsim codegen`.
pub fn run(args: &CodegenArgs) -> Result<()> {
    if args.output.is_none() && !args.check {
        bail!("nothing to do: give -o DIR to write the controller, or --check for the word-length analysis");
    }
    let params = Params::load(args.config.as_deref())?;
    let cfg = ControllerConfig::load(args.controller_config.as_deref())?;
    let sys = CoupledSystem::new(&params)?;
    cfg.check_sampling(sys.ts)?;
    let (trim, model_taps) =
        levsim_sim::in_process::controller_setup(&sys, cfg.feedthrough.model_taps);
    let taps = match args
        .fir
        .clone()
        .or(cfg.feedthrough.taps_file.as_ref().map(PathBuf::from))
    {
        Some(p) => FirTaps::load(&p)?,
        None => model_taps,
    };
    if (taps.ts - trim.ts).abs() > 1e-12 {
        bail!(
            "the FIR taps are for ts = {} s, the plant samples at {} s",
            taps.ts,
            trim.ts
        );
    }
    // the sampled loop plant only for the analysis (the check, or choosing the default)
    let lp = (args.check || args.realization.is_none()).then(|| LoopPlant::new(&sys));
    let plans = check::candidates(cfg.state_space.is_some())
        .into_iter()
        .map(|r| Plan::new(&cfg, &trim, &taps, r))
        .collect::<Result<Vec<_>, _>>()?;
    let reference = Plan::new(&cfg, &trim, &taps, Realization::Ss)?;
    let cancels = cfg.feedthrough.enabled;
    let chosen = if let (true, Some(lp)) = (args.check, &lp) {
        let e = Experiment {
            params: &params,
            engine: args.engine,
            duration_s: args.duration,
        };
        let c = check::check(lp, &e, &reference, &plans, cancels).map_err(anyhow::Error::msg)?;
        if args.json {
            emit(&format!("{}\n", serde_json::to_string_pretty(&c)?));
        } else {
            emit(&levsim_codegen::check_report::table(&c));
        }
        c.default_realization
    } else {
        lp.as_ref()
            .and_then(|lp| check::default_realization(lp, &reference, &plans, cancels))
    };
    let Some(dir) = &args.output else {
        return Ok(());
    };
    let r = match (args.realization, chosen) {
        (Some(r), _) => r,
        (None, Some(r)) => r,
        (None, None) if args.precision == PrecisionArg::F64 => Realization::Ss,
        (None, None) => bail!("no realization keeps this controller's f32 margins within 1 % of f64 (levsim codegen --check shows why); generate with --precision f64 or name one with --realization"),
    };
    let plan = Plan::new(&cfg, &trim, &taps, r)?;
    let t = match args.precision {
        PrecisionArg::F64 => CType::Double,
        PrecisionArg::F32 => CType::Float,
    };
    let about = args
        .controller_config
        .as_ref()
        .map_or("the reference controller".to_string(), |p| {
            p.display().to_string()
        });
    let src = emit_c(&plan, t, &about);
    write_dir(dir, &src.header, &src.source)?;
    eprintln!(
        "wrote {}: levsim_controller.{{h,c}} ({}, {}, {} states, {} taps) and the harness (Makefile: `make host`, `make pil`)",
        dir.display(),
        r.name(),
        if t == CType::Float { "f32" } else { "f64" },
        plan.law_states(),
        plan.taps.len()
    );
    Ok(())
}

/// The controller and the harness files.
fn write_dir(dir: &Path, header: &str, source: &str) -> Result<()> {
    std::fs::create_dir_all(dir.join("pil"))
        .with_context(|| format!("cannot create {}", dir.display()))?;
    let mut files = vec![
        ("levsim_controller.h", header),
        ("levsim_controller.c", source),
    ];
    files.extend(levsim_codegen::harness::FILES.iter().copied());
    for (name, text) in files {
        let p = dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}
