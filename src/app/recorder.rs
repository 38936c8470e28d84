//! levsim-recorder: subscribes to every topic of an instance and writes an MCAP recording,
//! and serves the live view (`--live`).
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use levsim_ipc::services::DEFAULT_INSTANCE;
use levsim_record::writer::AttachmentData;
use levsim_record::{Encoding, ATTACH_CONTROLLER_CONFIG, ATTACH_PLANT_CONFIG};
use levsim_runtime::recorder::{self, RecorderConfig};
use levsim_view::live::{self, LiveOptions, LiveServer};

/// Record the topics of a levsim instance (zeta, u, truth, controller, status, events) to MCAP,
/// and/or serve them live to Foxglove (`--live`).
///
/// Stops on Ctrl-C/SIGTERM, or when the plant publishes its end-of-run sample; either way the
/// file is finished and valid. Message times are the run's simulated time.
#[derive(Parser, Debug)]
#[command(name = "levsim-recorder", version)]
struct Args {
    /// Instance to record (services levsim/<instance>/<topic>).
    #[arg(long, default_value = DEFAULT_INSTANCE)]
    instance: String,
    /// MCAP file to write (optional with --live).
    #[arg(long, short, required_unless_present = "live")]
    output: Option<PathBuf>,
    /// Message encoding of the file and the live view.
    #[arg(long, value_enum, default_value_t = Encoding::Protobuf)]
    encoding: Encoding,
    /// zstd level of the file's chunks (1-19).
    #[arg(long, default_value_t = levsim_record::writer::DEFAULT_ZSTD_LEVEL,
          value_parser = clap::value_parser!(u32).range(1..=19))]
    zstd_level: u32,
    /// Serve a Foxglove WebSocket live view on ADDR (default 127.0.0.1:8765).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = live::DEFAULT_ADDR)]
    live: Option<std::net::SocketAddr>,
    /// Rate of the 5 kHz topics in the live view (Hz of simulated time).
    #[arg(long, value_name = "HZ", default_value_t = live::DEFAULT_RATE_HZ,
          value_parser = levsim_cli::f64_in(0.0, true, 5000.0, "live rate in Hz"))]
    live_rate_hz: f64,
    /// Frames queued per live client before its oldest is dropped.
    #[arg(long, value_name = "FRAMES", default_value_t = live::DEFAULT_CLIENT_BACKLOG)]
    live_backlog: usize,
    /// Wait for this many live clients before subscribing (a plant that waits for its
    /// subscribers then starts once they are connected).
    #[arg(long, value_name = "N", default_value_t = 0)]
    live_wait_clients: usize,
    /// Overwrite the output file if it exists.
    #[arg(long)]
    force: bool,
    /// Also write /viz/zeta and /viz/truth decimated to this rate (Hz of simulated time).
    #[arg(long, value_name = "HZ", value_parser = levsim_cli::f64_in(0.0, true, 1e6, "viz rate in Hz"))]
    viz_rate_hz: Option<f64>,
    /// Keep these topics (truth, controller) only on their /viz channel, e.g. for small
    /// example files: `--exclude truth,controller --viz-rate-hz 250`.
    #[arg(long, value_delimiter = ',')]
    exclude: Vec<String>,
    /// Effective plant configuration (TOML) to attach as plant-config.toml.
    #[arg(long, value_name = "FILE")]
    plant_config: Option<PathBuf>,
    /// Effective controller configuration (TOML) to attach as controller-config.toml.
    #[arg(long, value_name = "FILE")]
    controller_config: Option<PathBuf>,
    /// Extra start-metadata entry, repeatable (e.g. --meta engine=carrier).
    #[arg(long, value_name = "KEY=VALUE", value_parser = parse_meta)]
    meta: Vec<(String, String)>,
    /// SCHED_FIFO priority of the draining thread (best effort; below the plant's and the
    /// controller's 50). It sleeps between batches; the priority keeps CPU-bound processes
    /// from delaying it past its 205 ms buffers.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(i32).range(1..=99))]
    fifo: i32,
    /// Do not ask for SCHED_FIFO.
    #[arg(long)]
    no_fifo: bool,
    /// iceoryx2 config file (default: iceoryx2's global config).
    #[arg(long, value_name = "FILE")]
    iceoryx_config: Option<PathBuf>,
    /// Chunk flush interval in ms of wall time (a killed recorder loses at most about this).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(10..=1000))]
    flush_ms: u64,
}

fn parse_meta(s: &str) -> Result<(String, String), String> {
    match s.split_once('=') {
        Some((k, v)) if !k.trim().is_empty() => Ok((k.trim().into(), v.into())),
        _ => Err(format!("expected KEY=VALUE, got {s:?}")),
    }
}

fn attachment(name: &str, path: &PathBuf) -> Result<AttachmentData, String> {
    let data = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(AttachmentData {
        name: name.into(),
        media_type: "application/toml".into(),
        data,
    })
}

fn config(args: &Args) -> Result<RecorderConfig, String> {
    if let Some(out) = args.output.as_ref().filter(|o| o.exists() && !args.force) {
        return Err(format!(
            "{} exists (use --force to overwrite)",
            out.display()
        ));
    }
    let mut cfg = RecorderConfig::new(&args.instance, args.output.clone());
    cfg.writer.encoding = args.encoding;
    cfg.writer.zstd_level = args.zstd_level;
    cfg.writer.viz_rate_hz = args.viz_rate_hz;
    cfg.writer.exclude = args.exclude.clone();
    cfg.writer.flush_interval = std::time::Duration::from_millis(args.flush_ms);
    cfg.iceoryx_config = args.iceoryx_config.clone();
    cfg.writer.validate().map_err(|e| e.to_string())?;
    cfg.meta = args.meta.iter().cloned().collect::<BTreeMap<_, _>>();
    if let Some(p) = &args.plant_config {
        cfg.attachments.push(attachment(ATTACH_PLANT_CONFIG, p)?);
        // a --meta entry wins (the launcher names the user's file, not its temporary copy)
        cfg.meta
            .entry("plant_config_path".into())
            .or_insert_with(|| p.display().to_string());
    }
    if let Some(p) = &args.controller_config {
        cfg.attachments
            .push(attachment(ATTACH_CONTROLLER_CONFIG, p)?);
        cfg.meta
            .entry("controller_config_path".into())
            .or_insert_with(|| p.display().to_string());
    }
    Ok(cfg)
}

/// The whole program for an argument vector (`levsim-recorder`, and `levsim __recorder` as the launcher starts it).
pub fn main(argv: Vec<String>) -> ExitCode {
    let args: Args = super::parse_or_exit("levsim-recorder", argv);
    let cfg = match config(&args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("levsim-recorder: error: {e}");
            return ExitCode::from(2);
        }
    };
    let stop = match levsim_runtime::stop_on_signal() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("levsim-recorder: error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut view = match args.live {
        Some(addr) => {
            let opts = LiveOptions {
                addr,
                rate_hz: args.live_rate_hz,
                encoding: args.encoding,
                client_backlog: args.live_backlog,
                wait_clients: args.live_wait_clients,
            };
            if opts.wait_clients > 0 {
                eprintln!(
                    "levsim-recorder: waiting for {} live client(s) on ws://{addr}",
                    opts.wait_clients
                );
            }
            match LiveServer::start(&opts, &stop) {
                Ok(v) => {
                    eprintln!(
                        "levsim-recorder: live view on ws://{} (Foxglove: Open connection, Foxglove WebSocket)",
                        v.local_addr()
                    );
                    Some(v)
                }
                Err(e) => {
                    eprintln!("levsim-recorder: error: {e}");
                    return ExitCode::FAILURE;
                }
            }
        }
        None => None,
    };
    let shown = cfg
        .output
        .as_ref()
        .map_or_else(|| "no file".to_string(), |p| p.display().to_string());
    match &cfg.output {
        Some(_) => eprintln!(
            "levsim-recorder: recording instance {} to {shown}",
            cfg.instance
        ),
        None => eprintln!(
            "levsim-recorder: instance {}: live view only, no file",
            cfg.instance
        ),
    }
    // after the live view's threads exist, so only this thread gets the priority
    if !args.no_fifo {
        let rt = levsim_rt::clock::setup_realtime(levsim_rt::clock::RtRequest {
            fifo_priority: Some(args.fifo),
            ..Default::default()
        });
        for note in &rt.notes {
            if note.starts_with("SCHED_FIFO") {
                eprintln!("levsim-recorder: note: {note}; recording at normal priority");
            }
        }
    }
    let result = recorder::run(
        &cfg,
        &stop,
        view.as_mut().map(|v| v as &mut dyn levsim_record::tap::Tap),
    );
    if let Some(v) = view {
        let stats = v.finish(std::time::Duration::from_secs(1));
        // on stderr, which `levsim run` relays (it discards the recorder's stdout)
        eprintln!("levsim-recorder: live view: {stats}");
    }
    match result {
        Ok(report) => {
            println!(
                "levsim-recorder: stopped ({:?}) after {:.1} s wall; {shown}",
                report.stop_reason,
                report.wall.as_secs_f64(),
            );
            for (topic, c) in &report.summary.topics {
                println!(
                    "  {topic:<12} {:>10} messages  {:>6} gaps",
                    c.messages, c.seq.gaps
                );
            }
            println!("  total gaps: {}", report.summary.total_gaps());
            if report.foreign_zeta > 0 {
                println!(
                    "  refused {} ζ from a publisher other than the plant (not recorded)",
                    report.foreign_zeta
                );
            }
            if let Some(v) = &report.verdict {
                print!("levsim-recorder: {v}");
            }
            // the recording holds a whole run, or it was stopped (or its plant was) first
            let interrupted = match &report.verdict {
                Some(v) => v.interrupted.is_some(),
                None => report.stop_reason == recorder::StopReason::Signal,
            };
            if interrupted {
                ExitCode::from(levsim_runtime::verdict::EXIT_INTERRUPTED as u8)
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => {
            eprintln!("levsim-recorder: error: {e}");
            ExitCode::FAILURE
        }
    }
}
