//! `levsim-replay`: play a recording back to an instance, drive a live controller with it,
//! or re-run the plant engine on its commands.
use clap::Parser;
use levsim::record::reader::read_recording;
use levsim::record::replay::{drive_controller, publish, resimulate, Pace, PublishOptions};
use std::path::PathBuf;
use std::time::Duration;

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
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// --publish: as fast as possible.
    #[arg(long)]
    fast: bool,
    /// --publish: also republish the recorded u and controller telemetry (no live controller).
    #[arg(long)]
    with_commands: bool,
    /// --publish: wait for this many ζ subscribers (a controller, a recorder, …) first.
    #[arg(long, default_value_t = 1)]
    min_subscribers: usize,
    /// --publish: how long to wait for them before starting anyway (s).
    #[arg(long, default_value_t = 10.0)]
    wait_subscribers: f64,
    /// Largest difference accepted before exiting non-zero (V).
    #[arg(long, default_value_t = 0.0)]
    tolerance: f64,
    /// --drive-controller: how long to wait for the controller (s).
    #[arg(long, default_value_t = 10.0)]
    timeout: f64,
}

fn main() {
    let a = Args::parse();
    let stop = levsim::runtime::stop_on_signal().unwrap_or_else(|e| {
        eprintln!("levsim-replay: {e}");
        std::process::exit(2);
    });
    if !(a.publish || a.drive_controller || a.resimulate) {
        eprintln!("levsim-replay: choose one of --publish, --drive-controller, --resimulate");
        std::process::exit(2);
    }
    if !(a.speed.is_finite() && a.speed > 0.0) {
        eprintln!("levsim-replay: --speed must be positive");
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
    let code = if a.publish {
        let pace = if a.fast {
            Pace::Fast
        } else {
            Pace::Speed(a.speed)
        };
        if !(a.wait_subscribers.is_finite() && (0.0..=3600.0).contains(&a.wait_subscribers)) {
            eprintln!("levsim-replay: --wait-subscribers must be 0–3600 s");
            std::process::exit(2);
        }
        let opts = PublishOptions {
            pace,
            commands: a.with_commands,
            min_subscribers: a.min_subscribers,
            wait_s: a.wait_subscribers,
            ..PublishOptions::default()
        };
        match publish(&rec, &a.instance, &opts, &stop) {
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
            &rec,
            &a.instance,
            a.tolerance,
            Duration::from_secs_f64(a.timeout),
            &stop,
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
        match resimulate(&rec) {
            Ok(r) => {
                println!("resimulated {} samples on the {} engine; max |ζ_sim − ζ_recorded| = {:.3e} V (tolerance {:.1e} V)", r.samples, r.engine, r.max_abs_diff_v, a.tolerance);
                if r.max_abs_diff_v > a.tolerance {
                    3
                } else {
                    0
                }
            }
            Err(e) => {
                eprintln!("levsim-replay: {e}");
                1
            }
        }
    };
    std::process::exit(code);
}
