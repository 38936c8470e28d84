//! levsim-recorder: subscribes to every topic of an instance and writes an MCAP recording.
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use crate::ipc::services::DEFAULT_INSTANCE;
use crate::record::recorder::{self, RecorderConfig};
use crate::record::writer::AttachmentData;
use crate::record::{ATTACH_CONTROLLER_CONFIG, ATTACH_PLANT_CONFIG};
use clap::Parser;

/// Record the topics of a levsim instance (zeta, u, truth, controller, status, events) to MCAP.
///
/// Stops on Ctrl-C/SIGTERM, or when the plant publishes its end-of-run sample; either way the
/// file is finished and valid. Message times are the run's simulated time.
#[derive(Parser, Debug)]
#[command(name = "levsim-recorder", version)]
struct Args {
    /// Instance to record (services levsim/<instance>/<topic>).
    #[arg(long, default_value = DEFAULT_INSTANCE)]
    instance: String,
    /// MCAP file to write.
    #[arg(long, short)]
    output: PathBuf,
    /// Overwrite the output file if it exists.
    #[arg(long)]
    force: bool,
    /// Also write /viz/zeta and /viz/truth decimated to this rate (Hz of simulated time).
    #[arg(long, value_name = "HZ", value_parser = crate::cli::f64_in(0.0, true, 1e6, "viz rate in Hz"))]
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
    if args.output.exists() && !args.force {
        return Err(format!(
            "{} exists (use --force to overwrite)",
            args.output.display()
        ));
    }
    let mut cfg = RecorderConfig::new(&args.instance, args.output.clone());
    cfg.writer.viz_rate_hz = args.viz_rate_hz;
    cfg.writer.exclude = args.exclude.clone();
    cfg.writer.flush_interval = std::time::Duration::from_millis(args.flush_ms);
    cfg.iceoryx_config = args.iceoryx_config.clone();
    cfg.writer.validate().map_err(|e| e.to_string())?;
    cfg.meta = args.meta.iter().cloned().collect::<BTreeMap<_, _>>();
    if let Some(p) = &args.plant_config {
        cfg.attachments.push(attachment(ATTACH_PLANT_CONFIG, p)?);
        cfg.meta
            .insert("plant_config_path".into(), p.display().to_string());
    }
    if let Some(p) = &args.controller_config {
        cfg.attachments
            .push(attachment(ATTACH_CONTROLLER_CONFIG, p)?);
        cfg.meta
            .insert("controller_config_path".into(), p.display().to_string());
    }
    Ok(cfg)
}

/// The whole program for an argument vector (`levsim-recorder`, and `levsim __recorder` as the launcher starts it).
pub fn main(argv: Vec<String>) -> ExitCode {
    let args: Args = crate::cli::parse_or_exit("levsim-recorder", argv);
    let cfg = match config(&args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("levsim-recorder: error: {e}");
            return ExitCode::from(2);
        }
    };
    let stop = match crate::runtime::stop_on_signal() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("levsim-recorder: error: {e}");
            return ExitCode::FAILURE;
        }
    };
    eprintln!(
        "levsim-recorder: recording instance {} to {}",
        cfg.instance,
        cfg.output.display()
    );
    match recorder::run(&cfg, &stop) {
        Ok(report) => {
            println!(
                "levsim-recorder: stopped ({:?}) after {:.1} s wall; {}",
                report.stop_reason,
                report.wall.as_secs_f64(),
                cfg.output.display()
            );
            for (topic, c) in &report.summary.topics {
                println!(
                    "  {topic:<12} {:>10} messages  {:>6} gaps",
                    c.messages, c.seq.gaps
                );
            }
            println!("  total gaps: {}", report.summary.total_gaps());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("levsim-recorder: error: {e}");
            ExitCode::FAILURE
        }
    }
}
