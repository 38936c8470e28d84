//! `levsim-serial`: `levsim-bridge`'s UDP datagrams to and from a board's serial line (see
//! [`crate::bridge::serial_link`]).
use crate::bridge::serial_frames::Words;
use crate::bridge::serial_link::{run_serial, SerialOptions};
use std::net::SocketAddr;

#[derive(clap::Parser)]
#[command(
    name = "levsim-serial",
    version,
    about = "Connects levsim-bridge's UDP datagrams to a board's serial line (a TCP byte stream: QEMU's UART, or a serial-over-TCP server)"
)]
struct Args {
    /// The UDP address the bridge sends ζ to (the bridge's --peer).
    #[arg(long, default_value = crate::bridge::relay::DEFAULT_PEER)]
    bind: SocketAddr,
    /// The bridge's address (its --bind): ζ only from there, commands to there.
    #[arg(long, default_value = crate::bridge::relay::DEFAULT_BIND)]
    bridge: SocketAddr,
    /// The serial line, HOST:PORT (e.g. QEMU's -serial tcp:HOST:PORT,server=on).
    #[arg(long)]
    line: String,
    /// Word length of ζ on the line: f32 for a single-precision board.
    #[arg(long, value_enum, default_value = "f32")]
    words: WordsArg,
    /// Keep trying to connect for this long (s).
    #[arg(long, default_value_t = 10.0, value_parser = crate::cli::seconds(crate::cli::MAX_WAIT_S))]
    connect_timeout: f64,
    /// QEMU's -icount shift: report the board's step cost in instructions.
    #[arg(long, value_parser = clap::value_parser!(u32).range(0..=10))]
    icount_shift: Option<u32>,
    /// Keep running after a run ends.
    #[arg(long)]
    persist: bool,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(clap::ValueEnum, Clone, Copy)]
enum WordsArg {
    F32,
    F64,
}

/// `levsim-serial ARGS…`; exits 2 on bad arguments, 1 when the link fails.
pub fn main(argv: Vec<String>) {
    let a: Args = super::parse_or_exit("levsim-serial", argv);
    let stop = crate::runtime::stop_on_signal().unwrap_or_else(|e| {
        eprintln!("levsim-serial: {e}");
        std::process::exit(2);
    });
    let opts = SerialOptions {
        bind: a.bind,
        bridge: a.bridge,
        line: a.line,
        words: match a.words {
            WordsArg::F32 => Words::F32,
            WordsArg::F64 => Words::F64,
        },
        connect_timeout_s: a.connect_timeout,
        persist: a.persist,
        icount_shift: a.icount_shift,
    };
    match run_serial(&opts, &stop) {
        Ok(sum) => {
            for r in &sum.reports {
                match r.instructions_per_step {
                    Some(i) => eprintln!(
                        "levsim-serial: the board stepped {} times, {:.0} instructions per step (min {:.0}, max {:.0}); {} bad frames on the board, {} here",
                        r.report.steps, i.mean, i.min, i.max, r.report.bad_frames, sum.bad_frames
                    ),
                    None => eprintln!(
                        "levsim-serial: the board stepped {} times, {:.1} SysTick ticks per step at {} Hz",
                        r.report.steps,
                        r.report.tick_sum as f64 / r.report.steps.max(1) as f64,
                        r.report.tick_hz
                    ),
                }
            }
            if a.json {
                println!("{}", serde_json::to_string(&sum).unwrap_or_default());
            }
        }
        Err(e) => {
            eprintln!("levsim-serial: {e}");
            std::process::exit(1);
        }
    }
}
