//! `levsim-plant`: the plant process. Streams ζ1–ζ6 and truth at 5 kHz over iceoryx2 and
//! integrates the model with the commands it receives.
use clap::Parser;
use levsim_cli::{positive_seconds, seconds, u64_in, MAX_RUN_S, MAX_WAIT_S};
use levsim_engine::{EngineKind, Initial};
use levsim_model::params::Params;
use levsim_rt::clock::RtRequest;
use levsim_runtime::plant::{run_plant, MissingPolicy, OverrunPolicy, PlantOptions};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "levsim-plant",
    version,
    about = "The levsim plant process: the levitated disk and its electronics"
)]
struct Args {
    /// iceoryx2 services are levsim/<instance>/<topic>.
    #[arg(long, default_value = "levsim")]
    instance: String,
    /// Plant parameters (TOML); defaults as in the README.
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "sampled")]
    engine: EngineKind,
    /// Wait for each command instead of the wall clock (deterministic, as fast as possible).
    #[arg(long)]
    lockstep: bool,
    /// Run length in seconds of simulated time (default: until Ctrl-C).
    #[arg(long, value_parser = positive_seconds(MAX_RUN_S))]
    duration: Option<f64>,
    /// Initial offsets from equilibrium, e.g. `z=2e-6,phi=1e-5` (m, rad).
    #[arg(long, default_value = "")]
    initial: Initial,
    /// Command deadline after each tick (µs); later commands count as missed.
    /// At most the sample period.
    #[arg(long, default_value_t = levsim_runtime::plant_types::DEFAULT_DEADLINE_US,
          value_parser = u64_in(1, 1_000_000, "number of µs"))]
    deadline_us: u64,
    #[arg(long, value_enum, default_value = "hold")]
    on_missing: MissingPolicy,
    #[arg(long, value_enum, default_value = "skip")]
    overrun: OverrunPolicy,
    /// Lockstep: fail when no command arrives for this long (s).
    #[arg(long, default_value_t = 10.0, value_parser = positive_seconds(MAX_WAIT_S))]
    liveness_timeout: f64,
    /// Real time: wait this long for a controller before starting anyway (s).
    #[arg(long, default_value_t = 10.0, value_parser = seconds(MAX_WAIT_S))]
    wait_controller: f64,
    /// Do not start before this many ζ subscribers are connected (e.g. 2 with a recorder).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(0..=8))]
    min_subscribers: u64,
    /// Lockstep: stay at most 256 ticks ahead of a recorder (no sample lost to it).
    #[arg(long)]
    wait_recorder: bool,
    /// A fixed spin tail before each tick (µs), instead of the adaptive wake-up.
    #[arg(long, value_parser = u64_in(0, 100_000, "number of µs"))]
    spin_us: Option<u64>,
    /// CPU budget of the tick thread (fraction of one core) for the adaptive wake-up: it
    /// wakes early enough to cover its measured lateness, within this budget.
    #[arg(long, default_value_t = levsim_rt::wake::DEFAULT_CPU_BUDGET, value_parser = levsim_rt::wake::parse_cpu_budget)]
    cpu_budget: f64,
    /// Spin while awaiting the command, before sleeping in 10 µs steps (µs).
    #[arg(long, default_value_t = 30, value_parser = u64_in(0, 1_000_000, "number of µs"))]
    command_spin_us: u64,
    /// SCHED_FIFO priority asked for in real time (best effort; the plant says what it got).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(i32).range(1..=99))]
    fifo: i32,
    /// Do not ask for SCHED_FIFO.
    #[arg(long)]
    no_fifo: bool,
    /// Pin the plant to this CPU.
    #[arg(long, value_parser = levsim_cli::cpu_index)]
    cpu: Option<usize>,
    /// Hold /dev/cpu_dma_latency at 0 µs for the run (as cyclictest does; needs root): idle
    /// CPUs poll instead of halting, which shortens the wake-ups on a VM and burns every
    /// idle cycle (docs/performance.md, "Idle polling").
    #[arg(long)]
    idle_poll: bool,
    /// Print the end-of-run summary as JSON on stdout.
    #[arg(long)]
    json: bool,
    #[arg(long)]
    quiet: bool,
}

/// The whole program for an argument vector (`levsim-plant`, and `levsim __plant` as the launcher starts it).
pub fn main(argv: Vec<String>) {
    let a: Args = super::parse_or_exit("levsim-plant", argv);
    let stop = levsim_runtime::stop_on_signal().unwrap_or_else(|e| {
        eprintln!("levsim-plant: {e}");
        std::process::exit(2);
    });
    let params = match Params::load(a.config.as_deref()) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("levsim-plant: {e}");
            std::process::exit(2);
        }
    };
    let geo = levsim_model::geometry::Geometry::new(&params);
    let monitor = levsim_engine::levitation::LevitationMonitor::new(geo, false, false);
    if let Err(e) = monitor.check_initial(&a.initial) {
        eprintln!("levsim-plant: error: {e}");
        std::process::exit(2);
    }
    if let Err(e) = levsim_cli::within_period(
        params.ts_s(),
        &[
            ("--deadline-us", a.deadline_us),
            ("--spin-us", a.spin_us.unwrap_or(0)),
            ("--command-spin-us", a.command_spin_us),
        ],
    ) {
        eprintln!("levsim-plant: error: {e}");
        std::process::exit(2);
    }
    let opts = PlantOptions {
        instance: a.instance,
        engine: a.engine,
        lockstep: a.lockstep,
        duration_s: a.duration,
        initial: a.initial,
        command_deadline_us: a.deadline_us,
        on_missing: a.on_missing,
        overrun: a.overrun,
        liveness_timeout_s: a.liveness_timeout,
        wait_controller_s: a.wait_controller,
        min_subscribers: a.min_subscribers as usize,
        wake: levsim_rt::wake::WakeMode::from_cli(a.spin_us, a.cpu_budget),
        command_spin_us: a.command_spin_us,
        wait_recorder: a.wait_recorder,
        rt: RtRequest {
            fifo_priority: (!a.no_fifo).then_some(a.fifo),
            cpu: a.cpu,
            mlockall: true,
        },
        quiet: a.quiet,
    };
    let _idle_poll = match a.idle_poll.then(levsim_rt::idle_poll::IdlePoll::hold) {
        Some(Err(e)) => {
            eprintln!("levsim-plant: error: {e}");
            std::process::exit(2);
        }
        held => held.and_then(Result::ok),
    };
    match run_plant(&opts, &params, &stop) {
        Ok(sum) => {
            if a.json {
                println!("{}", serde_json::to_string(&sum).unwrap_or_default());
            }
            if !a.quiet {
                let c = &sum.counters;
                eprintln!(
                    "levsim-plant: {} ticks in {:.2} s ({:.2} s simulated); answered {}, missed {}, late {}, rejected {}, clamped {}, overruns {}, skipped {}; turnaround p50 {:.1} µs p99 {:.1} µs max {:.1} µs",
                    c.ticks, sum.wall_s, sum.simulated_s, c.answered_commands, c.missed_commands, c.late_commands, c.rejected_commands, c.clamped_commands, c.overruns, c.skipped_ticks, sum.rtt_us.p50, sum.rtt_us.p99, sum.rtt_us.max
                );
                if let Some(w) = &sum.wake {
                    eprintln!(
                        "levsim-plant: wake-up margin {:.1} µs (lateness p99 {:.1} µs, CPU {:.0} % of a {:.0} % budget)",
                        w.margin_us, w.lateness_quantile_us, 100.0 * w.cpu_share, 100.0 * w.budget
                    );
                }
                if let (Some(t), Some(c)) = (sum.levitation_lost_at_s, &sum.levitation_lost_cause) {
                    eprintln!("levsim-plant: levitation lost at t = {t:.4} s: {c}");
                }
            }
            if sum.interrupted {
                if !a.quiet {
                    eprintln!(
                        "levsim-plant: interrupted at t = {:.4} s (SIGINT/SIGTERM); end-of-run marker published",
                        sum.simulated_s
                    );
                }
                std::process::exit(levsim_runtime::verdict::EXIT_INTERRUPTED);
            }
            if sum.levitation_lost_at_s.is_some() {
                std::process::exit(levsim_runtime::plant_types::EXIT_LEVITATION_LOST);
            }
        }
        Err(e) => {
            eprintln!("levsim-plant: {e}");
            let interrupted = matches!(e, levsim_runtime::plant_types::PlantError::Interrupted);
            std::process::exit(if interrupted {
                levsim_runtime::verdict::EXIT_INTERRUPTED
            } else {
                1
            });
        }
    }
}
