//! `levsim-replay`: play a recording back to an instance, drive a live controller with it,
//! or re-run the plant engine on its commands. Exactly one mode is given, and an option of
//! another mode is refused while the arguments are parsed (clap's `requires`), instead of
//! being ignored; the arguments then become one [`Mode`]. (A mode's options require the
//! mode's group, not its flag: a bool flag is always present to clap, false by default.)
use crate::cli::{f64_in, positive_seconds, MAX_WAIT_S};
use crate::record::reader::read_recording;
use crate::record::timeline::segments;
use crate::runtime::replay::{drive_controller, publish, resimulate, Pace, PublishOptions};
use clap::Parser;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    group = clap::ArgGroup::new("mode").required(true).multiple(false),
    name = "levsim-replay",
    version,
    about = "Replay an MCAP recording: republish it, drive a controller with it, or re-simulate it"
)]
pub struct Args {
    /// The recording.
    file: PathBuf,
    #[arg(long, default_value = "levsim")]
    instance: String,
    /// Republish ζ, truth, status and events so a controller or viewer sees a plant.
    #[arg(long, groups = ["mode", "publishing"])]
    publish: bool,
    /// Feed the recorded ζ to a live controller in lockstep and compare its u with the recording.
    #[arg(long, groups = ["mode", "compare", "driving"])]
    drive_controller: bool,
    /// Run the recorded plant engine on the recorded commands and compare ζ.
    #[arg(long, groups = ["mode", "compare"])]
    resimulate: bool,
    /// --publish: playback speed (1 = recorded pace) [default: 1].
    #[arg(long, requires = "publishing", conflicts_with = "fast",
          value_parser = f64_in(0.0, true, 1e6, "speed factor"))]
    speed: Option<f64>,
    /// --publish: as fast as possible.
    #[arg(long, requires = "publishing")]
    fast: bool,
    /// --publish: also republish the recorded u and controller telemetry (no live controller).
    #[arg(long, requires = "publishing")]
    with_commands: bool,
    /// --publish: wait for this many ζ subscribers (a controller, a recorder, …) first
    /// [default: 1].
    #[arg(long, requires = "publishing",
          value_parser = crate::cli::u64_in(0, 8, "number of subscribers"))]
    min_subscribers: Option<u64>,
    /// --publish: how long to wait for them before starting anyway (s) [default: 10].
    #[arg(long, requires = "publishing", value_parser = crate::cli::seconds(MAX_WAIT_S))]
    wait_subscribers: Option<f64>,
    /// --drive-controller, --resimulate: largest difference accepted before exiting
    /// non-zero (V) [default: 0].
    #[arg(long, requires = "compare", value_parser = f64_in(0.0, false, 1e3, "number of volts"))]
    tolerance: Option<f64>,
    /// --drive-controller, --resimulate: use what is intact of a damaged recording (and say
    /// how much) instead of refusing it.
    #[arg(long, requires = "compare")]
    allow_damaged: bool,
    /// --publish: also serve a Foxglove live view on ADDR (default 127.0.0.1:8765), so the
    /// recording can be watched at any --speed; add --min-subscribers 0 if nothing else
    /// subscribes.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, requires = "publishing",
          default_missing_value = crate::view::live::DEFAULT_ADDR)]
    live: Option<std::net::SocketAddr>,
    /// --live: rate of the 5 kHz topics (Hz of simulated time) [default: 250].
    #[arg(long, value_name = "HZ", requires = "live",
          value_parser = f64_in(0.0, true, 5000.0, "live rate in Hz"))]
    live_rate_hz: Option<f64>,
    /// --live: wait for this many live clients before the first sample [default: 0].
    #[arg(long, value_name = "N", requires = "live")]
    live_wait_clients: Option<usize>,
    /// --live: message encoding of the live channels [default: protobuf].
    #[arg(long, value_enum, requires = "live")]
    encoding: Option<crate::record::Encoding>,
    /// --drive-controller: how long to wait for the controller (s) [default: 10].
    #[arg(long, requires = "driving", value_parser = positive_seconds(MAX_WAIT_S))]
    timeout: Option<f64>,
}

/// What one replay does, from the arguments of its mode only.
enum Mode {
    Publish {
        opts: PublishOptions,
        live: Option<crate::view::LiveOptions>,
    },
    Drive {
        tolerance_v: f64,
        timeout: std::time::Duration,
    },
    Resimulate {
        tolerance_v: f64,
    },
}

impl Args {
    /// The mode the arguments name (clap has checked that exactly one is given and that no
    /// option of another mode is).
    fn mode(&self) -> Mode {
        if self.publish {
            let pace = if self.fast {
                Pace::Fast
            } else {
                Pace::Speed(self.speed.unwrap_or(1.0))
            };
            Mode::Publish {
                opts: PublishOptions {
                    pace,
                    commands: self.with_commands,
                    min_subscribers: self.min_subscribers.unwrap_or(1) as usize,
                    wait_s: self.wait_subscribers.unwrap_or(10.0),
                    ..PublishOptions::default()
                },
                live: self.live.map(|addr| crate::view::LiveOptions {
                    addr,
                    rate_hz: self
                        .live_rate_hz
                        .unwrap_or(crate::view::live::DEFAULT_RATE_HZ),
                    encoding: self.encoding.unwrap_or_default(),
                    wait_clients: self.live_wait_clients.unwrap_or(0),
                    ..crate::view::LiveOptions::default()
                }),
            }
        } else if self.drive_controller {
            Mode::Drive {
                tolerance_v: self.tolerance.unwrap_or(0.0),
                timeout: crate::cli::duration(self.timeout.unwrap_or(10.0)),
            }
        } else {
            Mode::Resimulate {
                tolerance_v: self.tolerance.unwrap_or(0.0),
            }
        }
    }
}

/// `levsim-replay ARGS…`; exits 0, 1 (an error), 2 (bad arguments or file) or 3 (a
/// difference beyond the tolerance).
pub fn main(argv: Vec<String>) {
    let a: Args = super::parse_or_exit("levsim-replay", argv);
    let stop = crate::runtime::stop_on_signal().unwrap_or_else(|e| {
        eprintln!("levsim-replay: {e}");
        std::process::exit(2);
    });
    let rec = match read_recording(&a.file) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("levsim-replay: {e}");
            std::process::exit(2);
        }
    };
    if let Some(n) = rec.truncation_notice() {
        eprintln!("levsim-replay: {}: {n}", a.file.display());
    }
    if a.publish {
        if let Some(n) = rec.damage_notice() {
            eprintln!("levsim-replay: warning: {}: {n}", a.file.display());
        }
    } else {
        match rec.check_intact(a.allow_damaged) {
            Ok(None) => {}
            Ok(Some(n)) => eprintln!("levsim-replay: {}: {n}", a.file.display()),
            Err(e) => {
                eprintln!("levsim-replay: {}: {e}", a.file.display());
                std::process::exit(2);
            }
        }
    }
    let runs = segments(&rec);
    if runs.len() > 1 {
        let note = if a.drive_controller {
            " (each ends with the end-of-run flag: use a --persist controller)"
        } else {
            ""
        };
        eprintln!(
            "levsim-replay: {}: time goes backwards {} times (a plant restarted): replaying {} runs one after the other{note}",
            a.file.display(),
            runs.len() - 1,
            runs.len()
        );
    }
    // every run is replayed; non-zero (the largest code: 1 error, 3 beyond the tolerance) if
    // any run failed
    let mode = a.mode();
    let mut code = 0;
    for run in &runs {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            break;
        }
        code = code.max(replay_run(&mode, &a, run, &stop));
    }
    std::process::exit(code);
}

/// Replays one run (a part of the recording in which time only moves forward); the exit code.
fn replay_run(
    mode: &Mode,
    a: &Args,
    rec: &crate::record::reader::Recording,
    stop: &std::sync::atomic::AtomicBool,
) -> i32 {
    let result = match mode {
        Mode::Publish { opts, live } => publish_run(rec, &a.instance, opts, live.as_ref(), stop),
        Mode::Drive {
            tolerance_v,
            timeout,
        } => drive_run(rec, &a.instance, *tolerance_v, *timeout, stop),
        Mode::Resimulate { tolerance_v } => resimulate_run(rec, *tolerance_v, a.allow_damaged),
    };
    result.unwrap_or_else(|e| {
        eprintln!("levsim-replay: {e}");
        1
    })
}

/// `--publish`: republishes the run (and serves it live with `--live`); exit code 0.
fn publish_run(
    rec: &crate::record::reader::Recording,
    instance: &str,
    opts: &PublishOptions,
    live: Option<&crate::view::LiveOptions>,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<i32, String> {
    let mut view = match live {
        Some(o) => {
            let v = crate::view::LiveServer::start(o, stop).map_err(|e| e.to_string())?;
            eprintln!("levsim-replay: live view on ws://{}", v.local_addr());
            Some(v)
        }
        None => None,
    };
    let tap = view.as_mut().map(|v| v as &mut dyn crate::record::tap::Tap);
    let result = publish(rec, instance, opts, stop, tap);
    if let Some(v) = view {
        println!("live view: {}", v.finish(std::time::Duration::from_secs(1)));
    }
    let r = result.map_err(|e| e.to_string())?;
    println!(
        "republished {} ζ, {} truth, {} status, {} events, {} commands in {:.2} s to {} subscriber(s); {} answered by a live controller, {} sent on unpaced; {}",
        r.zeta, r.truth, r.status, r.events, r.commands, r.wall_s, r.subscribers, r.answered, r.unpaced,
        if r.plant_config {
            "the plant configuration republished"
        } else {
            "no plant configuration in the recording to republish"
        }
    );
    Ok(0)
}

/// `--drive-controller`: exit code 0, or 3 at a difference beyond the tolerance.
fn drive_run(
    rec: &crate::record::reader::Recording,
    instance: &str,
    tolerance_v: f64,
    timeout: std::time::Duration,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<i32, String> {
    let r =
        drive_controller(rec, instance, tolerance_v, timeout, stop).map_err(|e| e.to_string())?;
    println!(
        "drove {} samples; max |u_live − u_recorded| = {:.3e} V (tolerance {:.1e} V)",
        r.samples, r.max_abs_diff_v, tolerance_v
    );
    Ok(match r.first_mismatch_seq {
        Some(seq) => {
            println!("first difference beyond the tolerance at seq {seq}");
            3
        }
        None => 0,
    })
}

/// `--resimulate`: exit code 0, or 3 beyond the tolerance (NaN is never within it).
/// Resimulates one run; a comparison that stopped before the run's end (a gap, a missing
/// command) fails unless `allow_damaged`, and says how much it checked either way.
fn resimulate_run(
    rec: &crate::record::reader::Recording,
    tolerance_v: f64,
    allow_damaged: bool,
) -> Result<i32, String> {
    let r = resimulate(rec).map_err(|e| e.to_string())?;
    println!(
        "resimulated {} samples on the {} engine; max |ζ_sim − ζ_recorded| = {:.3e} V (tolerance {:.1e} V)",
        r.samples, r.engine, r.max_abs_diff_v, tolerance_v
    );
    if let Some(why) = &r.stopped {
        let checked = format!("checked {} of {} samples: {why}", r.samples, r.recorded);
        if !allow_damaged {
            return Err(format!(
                "{checked} (--allow-damaged accepts a partial check)"
            ));
        }
        eprintln!("levsim-replay: {checked}");
    }
    Ok(if r.max_abs_diff_v <= tolerance_v {
        0
    } else {
        3
    })
}
