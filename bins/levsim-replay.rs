//! `levsim-replay`: play a recording back to an instance, drive a live controller with it,
//! or re-run the plant engine on its commands.
use clap::Parser;
use levsim::cli::{f64_in, positive_seconds, MAX_WAIT_S};
use levsim::record::reader::read_recording;
use levsim::record::timeline::segments;
use levsim::runtime::replay::{drive_controller, publish, resimulate, Pace, PublishOptions};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "levsim-replay",
    version,
    about = "Replay an MCAP recording: republish it, drive a controller with it, or re-simulate it"
)]
struct Args {
    /// The recording.
    file: PathBuf,
    #[arg(long, default_value = "levsim")]
    instance: String,
    /// Republish ζ, truth, status and events so a controller or viewer sees a plant.
    #[arg(long, group = "mode")]
    publish: bool,
    /// Feed the recorded ζ to a live controller in lockstep and compare its u with the recording.
    #[arg(long, group = "mode")]
    drive_controller: bool,
    /// Run the recorded plant engine on the recorded commands and compare ζ.
    #[arg(long, group = "mode")]
    resimulate: bool,
    /// --publish: playback speed (1 = recorded pace).
    #[arg(long, default_value_t = 1.0, value_parser = f64_in(0.0, true, 1e6, "speed factor"))]
    speed: f64,
    /// --publish: as fast as possible.
    #[arg(long)]
    fast: bool,
    /// --publish: also republish the recorded u and controller telemetry (no live controller).
    #[arg(long)]
    with_commands: bool,
    /// --publish: wait for this many ζ subscribers (a controller, a recorder, …) first.
    #[arg(long, default_value_t = 1, value_parser = levsim::cli::u64_in(0, 8, "number of subscribers"))]
    min_subscribers: u64,
    /// --publish: how long to wait for them before starting anyway (s).
    #[arg(long, default_value_t = 10.0, value_parser = levsim::cli::seconds(MAX_WAIT_S))]
    wait_subscribers: f64,
    /// Largest difference accepted before exiting non-zero (V).
    #[arg(long, default_value_t = 0.0, value_parser = f64_in(0.0, false, 1e3, "number of volts"))]
    tolerance: f64,
    /// --publish: also serve a Foxglove live view on ADDR (default 127.0.0.1:8765), so the
    /// recording can be watched at any --speed; add --min-subscribers 0 if nothing else
    /// subscribes.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = levsim::view::live::DEFAULT_ADDR)]
    live: Option<std::net::SocketAddr>,
    /// --live: rate of the 5 kHz topics (Hz of simulated time).
    #[arg(long, value_name = "HZ", default_value_t = levsim::view::live::DEFAULT_RATE_HZ,
          value_parser = f64_in(0.0, true, 5000.0, "live rate in Hz"))]
    live_rate_hz: f64,
    /// --live: wait for this many live clients before the first sample.
    #[arg(long, value_name = "N", default_value_t = 0)]
    live_wait_clients: usize,
    /// --live: message encoding of the live channels.
    #[arg(long, value_enum, default_value_t = levsim::record::Encoding::Protobuf)]
    encoding: levsim::record::Encoding,
    /// --drive-controller: how long to wait for the controller (s).
    #[arg(long, default_value_t = 10.0, value_parser = positive_seconds(MAX_WAIT_S))]
    timeout: f64,
}

fn main() {
    let a: Args = levsim::cli::parse_or_exit("levsim-replay", std::env::args());
    let stop = levsim::runtime::stop_on_signal().unwrap_or_else(|e| {
        eprintln!("levsim-replay: {e}");
        std::process::exit(2);
    });
    if !(a.publish || a.drive_controller || a.resimulate) {
        eprintln!("levsim-replay: choose one of --publish, --drive-controller, --resimulate");
        std::process::exit(2);
    }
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
    if let Some(n) = rec.damage_notice() {
        eprintln!("levsim-replay: warning: {}: {n}", a.file.display());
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
    let mut code = 0;
    for run in &runs {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            break;
        }
        code = code.max(replay_run(&a, run, &stop));
    }
    std::process::exit(code);
}

/// Replays one run (a part of the recording in which time only moves forward); the exit code.
fn replay_run(
    a: &Args,
    rec: &levsim::record::reader::Recording,
    stop: &std::sync::atomic::AtomicBool,
) -> i32 {
    if a.publish {
        let pace = if a.fast {
            Pace::Fast
        } else {
            Pace::Speed(a.speed)
        };
        let opts = PublishOptions {
            pace,
            commands: a.with_commands,
            min_subscribers: a.min_subscribers as usize,
            wait_s: a.wait_subscribers,
            ..PublishOptions::default()
        };
        let mut view = match a.live {
            Some(addr) => {
                let o = levsim::view::LiveOptions {
                    addr,
                    rate_hz: a.live_rate_hz,
                    encoding: a.encoding,
                    wait_clients: a.live_wait_clients,
                    ..levsim::view::LiveOptions::default()
                };
                match levsim::view::LiveServer::start(&o, stop) {
                    Ok(v) => {
                        eprintln!("levsim-replay: live view on ws://{}", v.local_addr());
                        Some(v)
                    }
                    Err(e) => {
                        eprintln!("levsim-replay: {e}");
                        return 1;
                    }
                }
            }
            None => None,
        };
        let tap = view
            .as_mut()
            .map(|v| v as &mut dyn levsim::record::tap::Tap);
        let result = publish(rec, &a.instance, &opts, stop, tap);
        if let Some(v) = view {
            println!("live view: {}", v.finish(std::time::Duration::from_secs(1)));
        }
        match result {
            Ok(r) => {
                println!(
                    "republished {} ζ, {} truth, {} status, {} events, {} commands in {:.2} s to {} subscriber(s); {} answered by a live controller, {} sent on unpaced",
                    r.zeta, r.truth, r.status, r.events, r.commands, r.wall_s, r.subscribers, r.answered, r.unpaced
                );
                0
            }
            Err(e) => {
                eprintln!("levsim-replay: {e}");
                1
            }
        }
    } else if a.drive_controller {
        match drive_controller(
            rec,
            &a.instance,
            a.tolerance,
            levsim::cli::duration(a.timeout),
            stop,
        ) {
            Ok(r) => {
                println!(
                    "drove {} samples; max |u_live − u_recorded| = {:.3e} V (tolerance {:.1e} V)",
                    r.samples, r.max_abs_diff_v, a.tolerance
                );
                match r.first_mismatch_seq {
                    Some(seq) => {
                        println!("first difference beyond the tolerance at seq {seq}");
                        3
                    }
                    None => 0,
                }
            }
            Err(e) => {
                eprintln!("levsim-replay: {e}");
                1
            }
        }
    } else {
        match resimulate(rec) {
            Ok(r) => {
                println!("resimulated {} samples on the {} engine; max |ζ_sim − ζ_recorded| = {:.3e} V (tolerance {:.1e} V)", r.samples, r.engine, r.max_abs_diff_v, a.tolerance);
                // NaN is never within the tolerance
                if r.max_abs_diff_v <= a.tolerance {
                    0
                } else {
                    3
                }
            }
            Err(e) => {
                eprintln!("levsim-replay: {e}");
                1
            }
        }
    }
}
