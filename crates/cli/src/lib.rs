//! Range-checked command-line values shared by every binary (README, "Reliability").
//!
//! Each parser is a clap `value_parser`: a value outside its range is refused while the
//! arguments are parsed, and [`parse_args`] turns clap's message into one line naming the
//! flag, the value and the allowed range, e.g.
//! `levsim-plant: error: invalid value 'nan' for '--wait-controller <S>': must be a finite number of seconds in [0, 86400]`.
use std::time::Duration;

/// Longest wait or timeout any binary accepts (s): one day.
pub const MAX_WAIT_S: f64 = 86_400.0;
/// Longest simulated run any binary accepts (s): the model's limit.
pub use levsim_model::validate::MAX_RUN_S;

/// How an interval end is written: `[` / `]` inclusive, `(` / `)` exclusive.
fn interval(lo: f64, lo_open: bool, hi: f64) -> String {
    format!("{}{lo}, {hi}]", if lo_open { '(' } else { '[' })
}

/// A finite f64 in `[lo, hi]`, or in `(lo, hi]` with `lo_open`; `what` names the unit, e.g.
/// "number of seconds".
pub fn f64_in(
    lo: f64,
    lo_open: bool,
    hi: f64,
    what: &'static str,
) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    move |s: &str| {
        let v: f64 = s.trim().parse().map_err(|_| {
            format!(
                "not a number; must be a finite {what} in {}",
                interval(lo, lo_open, hi)
            )
        })?;
        let above_lo = if lo_open { v > lo } else { v >= lo };
        if v.is_finite() && above_lo && v <= hi {
            Ok(v)
        } else {
            Err(format!(
                "must be a finite {what} in {}",
                interval(lo, lo_open, hi)
            ))
        }
    }
}

/// Seconds in `(0, max]`.
pub fn positive_seconds(
    max: f64,
) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    f64_in(0.0, true, max, "number of seconds")
}

/// Seconds in `[0, max]`.
pub fn seconds(max: f64) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    f64_in(0.0, false, max, "number of seconds")
}

/// An integer in `[lo, hi]`; `what` names the unit.
pub fn u64_in(
    lo: u64,
    hi: u64,
    what: &'static str,
) -> impl Fn(&str) -> Result<u64, String> + Clone + Send + Sync + 'static {
    move |s: &str| match s.trim().parse::<u64>() {
        Ok(v) if (lo..=hi).contains(&v) => Ok(v),
        _ => Err(format!("must be a whole {what} in [{lo}, {hi}]")),
    }
}

/// A CPU of this machine (`--cpu`): below the number of CPUs it has configured.
pub fn cpu_index(s: &str) -> Result<usize, String> {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    // the configured CPUs, which may exceed those this process may use
    let configured = std::fs::read_to_string("/sys/devices/system/cpu/present")
        .ok()
        .and_then(|r| r.trim().rsplit(['-', ',']).next()?.parse::<usize>().ok())
        .map_or(cpus, |last| last + 1)
        .max(cpus);
    match s.trim().parse::<usize>() {
        Ok(c) if c < configured => Ok(c),
        _ => Err(format!(
            "must be a CPU of this machine: a whole number in [0, {}]",
            configured - 1
        )),
    }
}

/// Checks that each `(flag, µs)` fits in one sample period `ts_s` (a deadline or a spin
/// inside the period the plant ticks at).
pub fn within_period(ts_s: f64, values: &[(&str, u64)]) -> Result<(), String> {
    let period_us = (ts_s * 1e6).floor() as u64;
    match values.iter().find(|(_, v)| *v > period_us) {
        Some((flag, v)) => Err(format!(
            "{flag} {v} is longer than the sample period: at most {period_us} µs"
        )),
        None => Ok(()),
    }
}

/// `s` seconds (already range-checked by one of the parsers above) as a [`Duration`];
/// saturates instead of panicking on a value that was not checked.
pub fn duration(s: f64) -> Duration {
    Duration::try_from_secs_f64(s.max(0.0)).unwrap_or(Duration::MAX)
}

/// Why the arguments did not parse, as the program should report it.
#[derive(Debug)]
pub enum ArgsExit {
    /// `--help` or `--version`: clap prints it and exits 0.
    Info(clap::Error),
    /// One line `name: error: …`, for exit status 2.
    Invalid(String),
}

/// Parses `argv` into `T`. A parse error becomes one line naming the program, the cause and
/// what it concerns (clap's first line, with the argument list clap puts under it).
pub fn parse_args<T: clap::Parser>(
    name: &str,
    argv: impl IntoIterator<Item = String>,
) -> Result<T, ArgsExit> {
    let invalid = |e: clap::Error| {
        if !e.use_stderr() {
            return ArgsExit::Info(e);
        }
        ArgsExit::Invalid(format!("{name}: {}", one_line(&e.render().to_string())))
    };
    let mut matches = numbers_may_be_negative(T::command())
        .try_get_matches_from(argv)
        .map_err(invalid)?;
    T::from_arg_matches_mut(&mut matches).map_err(invalid)
}

/// Every option's value may be a negative number, so `--duration -1` reaches its parser and
/// gets that parser's error ("must be > 0"), not clap's "unexpected argument '-1'".
fn numbers_may_be_negative(cmd: clap::Command) -> clap::Command {
    cmd.mut_args(|a| a.allow_negative_numbers(true))
        .mut_subcommands(numbers_may_be_negative)
}

/// clap's message up to its usage, on one line: `error: the following required arguments
/// were not provided: <--publish|--drive-controller|--resimulate>`.
fn one_line(text: &str) -> String {
    let parts: Vec<&str> = text
        .lines()
        .map(str::trim)
        .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
        .filter(|l| !l.is_empty() && !l.starts_with("tip:"))
        .collect();
    if parts.is_empty() {
        "invalid arguments".into()
    } else {
        parts.join(" ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_are_finite_and_bounded() {
        let p = positive_seconds(MAX_WAIT_S);
        assert_eq!(p("2.5"), Ok(2.5));
        for bad in ["-1", "0", "nan", "inf", "1e30", "abc", ""] {
            let e = p(bad).unwrap_err();
            assert!(e.contains("(0, 86400]"), "{bad}: {e}");
        }
        assert_eq!(seconds(10.0)("0"), Ok(0.0));
        assert!(seconds(10.0)("-0.5").unwrap_err().contains("[0, 10]"));
        let n = u64_in(1, 200, "number of µs");
        assert_eq!(n("150"), Ok(150));
        assert!(n("18446744073709551615").unwrap_err().contains("[1, 200]"));
        assert_eq!(within_period(200e-6, &[("--deadline-us", 150)]), Ok(()));
        let e = within_period(200e-6, &[("--spin-us", 10), ("--deadline-us", 201)]).unwrap_err();
        assert!(
            e.contains("--deadline-us 201") && e.contains("at most 200 µs"),
            "{e}"
        );
        assert_eq!(duration(f64::NAN), Duration::ZERO);
        assert_eq!(duration(1e300), Duration::MAX);
    }

    #[derive(clap::Parser, Debug)]
    struct Demo {
        #[arg(long, value_parser = positive_seconds(MAX_RUN_S))]
        duration: Option<f64>,
        #[arg(long)]
        flag: bool,
    }

    #[test]
    fn a_negative_number_reaches_the_value_parser() {
        let parse = |a: &[&str]| {
            let argv = std::iter::once("demo")
                .chain(a.iter().copied())
                .map(String::from);
            parse_args::<Demo>("demo", argv)
        };
        let Err(ArgsExit::Invalid(line)) = parse(&["--duration", "-1"]) else {
            panic!("--duration -1 accepted");
        };
        assert!(
            line.starts_with("demo: error: invalid value '-1' for '--duration")
                && line.contains("(0, "),
            "{line}"
        );
        assert!(!line.contains("unexpected argument"), "{line}");
        let Ok(d) = parse(&["--duration", "2", "--flag"]) else {
            panic!("valid arguments refused");
        };
        assert_eq!((d.duration, d.flag), (Some(2.0), true));
        assert!(matches!(parse(&["-1"]), Err(ArgsExit::Invalid(_))));
    }
}
