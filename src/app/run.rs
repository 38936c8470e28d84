//! `levsim run`: the launcher's arguments, around `levsim_launcher::launcher::run`.
use anyhow::Result;
use std::path::PathBuf;

use super::emit;

#[derive(clap::Args)]
pub struct RunArgs {
    #[arg(long, default_value = "levsim")]
    pub instance: String,
    #[arg(long, value_enum, default_value = "sampled")]
    pub engine: crate::engine::EngineKind,
    /// Deterministic, as fast as possible.
    #[arg(long)]
    pub lockstep: bool,
    /// Simulated seconds [default: the paper's experiment, 6 s, or with an `[excitation]` in
    /// the controller configuration to its end].
    #[arg(long, value_parser = crate::cli::positive_seconds(crate::cli::MAX_RUN_S))]
    pub duration: Option<f64>,
    /// Recording file (default: recordings/run-<timestamp>.mcap).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Do not record.
    #[arg(long, conflicts_with = "record")]
    pub no_record: bool,
    /// Plant parameters (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Controller configuration (TOML).
    #[arg(long)]
    pub controller_config: Option<PathBuf>,
    /// Initial offsets, e.g. `z=2e-6,phi=1e-5`.
    #[arg(long, default_value = "")]
    pub initial: String,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Carry on when levitation is lost (by default the run stops and fails).
    #[arg(long)]
    pub allow_loss: bool,
    /// Real time: skip the one-second check of the machine's wake-up lateness.
    #[arg(long)]
    pub no_machine_check: bool,
    /// Fail the run (exit code 3) when more than this fraction of the ticks had no command
    /// by the deadline, e.g. `0.001`.
    #[arg(long, value_name = "FRACTION", value_parser = crate::cli::f64_in(0.0, false, 1.0, "fraction of the ticks"))]
    pub max_missed: Option<f64>,
    /// Fail the run (exit code 3) when more than this fraction of the ticks overran (the
    /// engine's step ended after the next tick).
    #[arg(long, value_name = "FRACTION", value_parser = crate::cli::f64_in(0.0, false, 1.0, "fraction of the ticks"))]
    pub max_overruns: Option<f64>,
    /// An argument passed to levsim-recorder (repeatable), e.g. `--recorder-arg=--viz-rate-hz=250`.
    #[arg(long, allow_hyphen_values = true)]
    pub recorder_arg: Vec<String>,
    /// Message encoding of the recording (and the live view).
    #[arg(long, value_enum, default_value_t = crate::record::Encoding::Protobuf)]
    pub encoding: crate::record::Encoding,
    /// Serve a Foxglove WebSocket live view on ADDR while the run goes on (default
    /// 127.0.0.1:8765; docs/live-view.md).
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = crate::view::live::DEFAULT_ADDR)]
    pub live: Option<std::net::SocketAddr>,
    /// Rate of the 5 kHz topics in the live view (Hz of simulated time).
    #[arg(long, value_name = "HZ", default_value_t = crate::view::live::DEFAULT_RATE_HZ,
          value_parser = crate::cli::f64_in(0.0, true, 5000.0, "live rate in Hz"))]
    pub live_rate_hz: f64,
    /// Extra arguments passed to levsim-plant (after --).
    #[arg(last = true)]
    pub plant_args: Vec<String>,
}

/// `20261213-095233` (UTC), for default recording names.
fn timestamp() -> String {
    let t = crate::record::rfc3339_utc(crate::record::unix_now_ns());
    // 2026-12-13T09:52:33.123Z → 20261213-095233
    t.split('.')
        .next()
        .unwrap_or_default()
        .replace(['-', ':'], "")
        .replace('T', "-")
}

pub fn run(a: &RunArgs) -> Result<()> {
    let stop = crate::runtime::stop_on_signal()?;
    a.initial
        .parse::<crate::engine::Initial>()
        .map_err(anyhow::Error::msg)?;
    let record = (!a.no_record).then(|| {
        a.record
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("recordings/run-{}.mcap", timestamp())))
    });
    let opts = crate::launcher::launcher::RunOptions {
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
        limits: crate::launcher::verdict::Limits {
            max_missed: a.max_missed,
            max_overruns: a.max_overruns,
        },
    };
    let summary = crate::launcher::launcher::run(&opts, &stop)?;
    if a.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&summary)?));
    } else {
        emit(&summary.to_string());
    }
    // the verdict is the exit code: interrupted 130, a limit broken 3
    match summary.verdict.exit_code() {
        0 => Ok(()),
        code => std::process::exit(code),
    }
}
