//! `levsim`: the umbrella command (run, model, margins, identify, plot, info, bench).
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "levsim",
    version,
    about = "Hardware-in-the-loop simulator of an electrostatically levitated MEMS disk"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the paper's pulse experiment: plant, controller and recorder as separate processes.
    Run(RunArgs),
    /// Build, trim and linearize the plant model and print its analysis.
    Model(ModelArgs),
    /// Identify the feedthrough FIR H_fwd (disk frozen, PRBS excitation, least squares).
    Identify(levsim::app::identify::IdentifyArgs),
    /// Summarise a recording.
    Info(InfoArgs),
    /// Measure the real-time budget: turnaround, lateness, engines, lockstep, recorder.
    Bench(BenchArgs),
    /// Plot a recording (Fig. 10 analogue) and its turnaround latency.
    Plot(PlotArgs),
    /// Stability margins of the loop: gain, phase and disk margins at the plant input and
    /// output, loop at a time and all channels at once; σ(S) and σ(T).
    Margins(levsim::app::margins::MarginsArgs),
    /// Robustness to parameter uncertainty: the loop on plants drawn from `[uncertainty]`
    /// (or the default tolerances); `levsim robust merge part-*.json` joins shards.
    Robust(levsim::app::robust::RobustArgs),
}

#[derive(clap::Args)]
struct RunArgs {
    #[arg(long, default_value = "levsim")]
    instance: String,
    #[arg(long, value_enum, default_value = "sampled")]
    engine: levsim::engine::EngineKind,
    /// Deterministic, as fast as possible.
    #[arg(long)]
    lockstep: bool,
    /// Simulated seconds [default: the paper's experiment, 6 s, or with an `[excitation]` in
    /// the controller configuration to its end].
    #[arg(long, value_parser = levsim::cli::positive_seconds(levsim::cli::MAX_RUN_S))]
    duration: Option<f64>,
    /// Recording file (default: recordings/run-<timestamp>.mcap).
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// Do not record.
    #[arg(long, conflicts_with = "record")]
    no_record: bool,
    /// Plant parameters (TOML).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Controller configuration (TOML).
    #[arg(long)]
    controller_config: Option<PathBuf>,
    /// Initial offsets, e.g. `z=2e-6,phi=1e-5`.
    #[arg(long, default_value = "")]
    initial: String,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Carry on when levitation is lost (by default the run stops and fails).
    #[arg(long)]
    allow_loss: bool,
    /// Real time: skip the one-second check of the machine's wake-up lateness.
    #[arg(long)]
    no_machine_check: bool,
    /// An argument passed to levsim-recorder (repeatable), e.g. `--recorder-arg=--viz-rate-hz=250`.
    #[arg(long, allow_hyphen_values = true)]
    recorder_arg: Vec<String>,
    /// Message encoding of the recording (and the live view).
    #[arg(long, value_enum, default_value_t = levsim::record::Encoding::Protobuf)]
    encoding: levsim::record::Encoding,
    /// Serve a Foxglove WebSocket live view on ADDR while the run goes on (default
    /// 127.0.0.1:8765; docs/live-view.md).
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = levsim::view::live::DEFAULT_ADDR)]
    live: Option<std::net::SocketAddr>,
    /// Rate of the 5 kHz topics in the live view (Hz of simulated time).
    #[arg(long, value_name = "HZ", default_value_t = levsim::view::live::DEFAULT_RATE_HZ,
          value_parser = levsim::cli::f64_in(0.0, true, 5000.0, "live rate in Hz"))]
    live_rate_hz: f64,
    /// Extra arguments passed to levsim-plant (after --).
    #[arg(last = true)]
    plant_args: Vec<String>,
}

#[derive(clap::Args)]
struct BenchArgs {
    #[arg(long, default_value = "levsim-bench")]
    instance: String,
    /// Ticks of each real-time run (5000 = 1 s).
    #[arg(long, default_value_t = 50_000, value_parser = levsim::cli::u64_in(1, 1_000_000_000, "number of ticks"))]
    ticks: u64,
    /// Ticks of the lockstep runs.
    #[arg(long, default_value_t = 50_000, value_parser = levsim::cli::u64_in(1, 1_000_000_000, "number of ticks"))]
    lockstep_ticks: u64,
    /// Engine steps timed (the nonlinear engines use a quarter).
    #[arg(long, default_value_t = 20_000, value_parser = levsim::cli::u64_in(1, 1_000_000_000, "number of steps"))]
    engine_steps: u64,
    /// Also run with a CPU-bound process on the other core.
    #[arg(long)]
    with_load: bool,
    /// Also run the alternative wait strategies (events only, a 5 µs tick spin, long spin).
    #[arg(long)]
    strategies: bool,
    /// Also time a bare periodic sleeper (no IPC, no engine) for --ticks: the machine's
    /// own stalls, the floor under the missed commands.
    #[arg(long)]
    baseline: bool,
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct InfoArgs {
    /// An MCAP recording.
    file: PathBuf,
}

#[derive(clap::Args)]
struct PlotArgs {
    /// The MCAP recording.
    file: PathBuf,
    /// Output PNG (also writes OUT.csv, OUT_latency.png and OUT_latency.csv).
    /// Default: FILE with the extension .png.
    #[arg(short, long, value_name = "OUT.png")]
    output: Option<PathBuf>,
}

#[derive(clap::Args)]
struct ModelArgs {
    /// Plant parameters (TOML); every value defaults as in the README.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Reference controller configuration (TOML) for the closed-loop analysis.
    #[arg(long)]
    controller_config: Option<PathBuf>,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    json: bool,
    /// Write Φ, Γ, C, P_ft, labels, ū, ζ_trim, M, N as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    export: Option<PathBuf>,
    /// Skip the stability intervals of the loop gains (faster).
    #[arg(long)]
    no_gain_intervals: bool,
    /// Write the figures (Fig. 5, 7, 9 analogues, s-plane eigenvalues) as PNG + CSV to DIR.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
}

fn model(args: &ModelArgs) -> Result<()> {
    use levsim::analysis::{self, report};
    use levsim::model::{params::Params, system::CoupledSystem};
    let params = Params::load(args.config.as_deref())?;
    let ctrl = levsim::control::config::ControllerConfig::load(args.controller_config.as_deref())?;
    let sys = CoupledSystem::new(&params)?;
    ctrl.check_sampling(sys.ts)?;
    let a = analysis::analyse(&sys, &ctrl.loops, !args.no_gain_intervals);
    if let Some(path) = &args.export {
        let doc = report::export(&a, &sys, &ctrl.loops);
        std::fs::write(path, serde_json::to_vec(&doc)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if args.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&a.report)?));
    } else {
        emit(&report::summary(&a.report));
        if let Some(path) = &args.export {
            emit(&format!(
                "\nexported the sampled model to {}\n",
                path.display()
            ));
        }
    }
    if let Some(dir) = &args.plots {
        for p in levsim::plot::model_figures(&a, &ctrl.loops, dir)? {
            eprintln!("wrote {} (+ .csv)", p.display());
        }
    }
    Ok(())
}

fn plot(args: &PlotArgs) -> Result<()> {
    let out = args
        .output
        .clone()
        .unwrap_or_else(|| args.file.with_extension("png"));
    let s = levsim::plot::timeseries::plot_recording(&args.file, &out)?;
    if let Some(n) = &s.damage {
        eprintln!(
            "levsim: warning: {}: {n}; plotted the rest",
            args.file.display()
        );
    }
    if let Some(n) = &s.truncation {
        eprintln!(
            "levsim: {}: {n}; plotted what was recovered",
            args.file.display()
        );
    }
    eprintln!(
        "wrote {} and {} (+ .csv): {} controller, {} truth, {} status samples, {} pulses",
        s.main.display(),
        s.latency.display(),
        s.controller_samples,
        s.truth_samples,
        s.status_samples,
        s.pulses.len()
    );
    Ok(())
}

/// Print to stdout; a closed pipe (e.g. `| head`) ends the output quietly.
fn emit(text: &str) {
    use std::io::Write;
    let _ = std::io::stdout().write_all(text.as_bytes());
}

/// `20261213-095233` (UTC), for default recording names.
fn timestamp() -> String {
    let t = levsim::record::rfc3339_utc(levsim::record::unix_now_ns());
    // 2026-12-13T09:52:33.123Z → 20261213-095233
    t.split('.')
        .next()
        .unwrap_or_default()
        .replace(['-', ':'], "")
        .replace('T', "-")
}

fn run(a: &RunArgs) -> Result<()> {
    let stop = levsim::runtime::stop_on_signal().map_err(anyhow::Error::msg)?;
    a.initial
        .parse::<levsim::engine::Initial>()
        .map_err(anyhow::Error::msg)?;
    let record = (!a.no_record).then(|| {
        a.record
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("recordings/run-{}.mcap", timestamp())))
    });
    let opts = levsim::runtime::launcher::RunOptions {
        instance: a.instance.clone(),
        engine: a.engine,
        lockstep: a.lockstep,
        duration_s: a.duration,
        record,
        plant_config: a.config.clone(),
        controller_config: a.controller_config.clone(),
        initial: a.initial.clone(),
        plant_args: a.plant_args.clone(),
        // the live line rewrites itself with \r: only on a terminal
        // SAFETY: isatty on a standard descriptor.
        live: !a.json && unsafe { libc::isatty(2) } == 1,
        recorder_args: a.recorder_arg.clone(),
        encoding: a.encoding,
        live_view: a.live,
        live_rate_hz: a.live_rate_hz,
        allow_loss: a.allow_loss,
        skip_machine_check: a.no_machine_check,
    };
    let summary = levsim::runtime::launcher::run(&opts, &stop)?;
    if a.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&summary)?));
    } else {
        emit(&summary.to_string());
    }
    Ok(())
}

fn bench(a: &BenchArgs) -> Result<()> {
    use levsim::runtime::bench::{run, BenchOptions};
    if a.ticks == 0 || a.lockstep_ticks == 0 || a.engine_steps == 0 {
        anyhow::bail!("--ticks, --lockstep-ticks and --engine-steps must be positive");
    }
    let opts = BenchOptions {
        instance: a.instance.clone(),
        ticks: a.ticks,
        lockstep_ticks: a.lockstep_ticks,
        engine_steps: a.engine_steps,
        with_load: a.with_load,
        strategies: a.strategies,
        baseline: a.baseline,
    };
    let quiet = a.json;
    let rep = run(&opts, &|m| {
        if !quiet {
            eprintln!("levsim bench: {m}");
        }
    })?;
    if a.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&rep)?));
    } else {
        emit(&rep.to_string());
    }
    Ok(())
}

fn info(a: &InfoArgs) -> Result<()> {
    let info = levsim::record::info::summarize(&a.file)?;
    emit(&info.to_string());
    Ok(())
}

fn main() {
    let argv: Vec<String> = std::env::args().collect();
    let rest = |name: &str| {
        std::iter::once(name.to_string())
            .chain(argv.iter().skip(2).cloned())
            .collect::<Vec<_>>()
    };
    match argv.get(1).map(String::as_str) {
        Some("__plant") => return levsim::app::plant::main(rest("levsim-plant")),
        Some("__controller") => return levsim::app::controller::main(rest("levsim-controller")),
        Some("__recorder") => std::process::exit(
            if levsim::app::recorder::main(rest("levsim-recorder"))
                == std::process::ExitCode::SUCCESS
            {
                0
            } else {
                1
            },
        ),
        _ => {}
    }
    let cli: Cli = levsim::cli::parse_or_exit("levsim", argv);
    let result = match &cli.command {
        Command::Run(a) => run(a),
        Command::Model(a) => model(a),
        Command::Identify(a) => levsim::app::identify::run(a),
        Command::Info(a) => info(a),
        Command::Bench(a) => bench(a),
        Command::Plot(a) => plot(a),
        Command::Margins(a) => levsim::app::margins::run(a),
        Command::Robust(a) => levsim::app::robust::run(a),
    };
    if let Err(e) = result {
        eprintln!("levsim: {e:#}");
        std::process::exit(1);
    }
}
