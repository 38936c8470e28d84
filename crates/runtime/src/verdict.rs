//! The verdict of a run: whether it was real time, whether it ran to its end, whether the
//! disk stayed levitated, and whether it kept the limits it was given (`--max-missed`,
//! `--max-overruns`), which turn the verdict into the exit code. `levsim run` prints it last
//! and in `--json`; the recorder writes it, judged from the plant's final status, into the
//! recording's `levsim.end` metadata.
use levsim_record::messages::PlantStatus;

/// Without a limit, real time counts as met when at most this fraction of the ticks overran
/// (the engine's integration ended after the next tick)…
pub const DEFAULT_MAX_OVERRUNS: f64 = 1e-3;
/// …and at most this fraction of the ticks had no command by the deadline.
pub const DEFAULT_MAX_MISSED: f64 = 1e-2;

/// The exit code of a run that kept going but broke a limit it was given.
pub const EXIT_LIMIT_EXCEEDED: i32 = 3;
/// The exit code of a run stopped by SIGINT or SIGTERM (128 + SIGINT, the shell's
/// convention for Ctrl-C).
pub const EXIT_INTERRUPTED: i32 = 130;

/// The limits of `--max-missed` and `--max-overruns` (fractions of the run's ticks).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Limits {
    pub max_missed: Option<f64>,
    pub max_overruns: Option<f64>,
}

/// Real time, judged from the plant's last status.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RealTime {
    /// Real time was asked (false in lockstep, where the plant waits for every answer).
    pub asked: bool,
    pub ticks: u64,
    pub overrun_fraction: f64,
    pub missed_fraction: f64,
    pub skipped_ticks: u64,
    /// The engine's step cost against the sample period (µs).
    pub step_p50_us: f64,
    pub step_max_us: f64,
    pub period_us: f64,
    /// The overruns and misses within the limits (or the defaults), and a status seen.
    pub met: bool,
}

/// Why a run stopped before its end.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Interruption {
    /// Simulated time of the last sample seen (`None`: during start-up, before any).
    pub at_s: Option<f64>,
    pub by: String,
}

/// The verdict of one run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Verdict {
    pub real_time: RealTime,
    /// `None`: the run went to its end.
    pub interrupted: Option<Interruption>,
    pub levitation_held: bool,
    pub limits: Limits,
    /// Each limit the run broke, in one line.
    pub exceeded: Vec<String>,
}

impl RealTime {
    fn judge(status: Option<&PlantStatus>, lockstep: bool, ts_s: f64, limits: &Limits) -> Self {
        let Some(s) = status else {
            return RealTime {
                asked: !lockstep,
                period_us: ts_s * 1e6,
                ..RealTime::default()
            };
        };
        let n = s.tick.max(1) as f64;
        let mut r = RealTime {
            asked: !lockstep,
            ticks: s.tick,
            overrun_fraction: s.overruns as f64 / n,
            missed_fraction: s.missed_commands as f64 / n,
            skipped_ticks: s.skipped_ticks,
            step_p50_us: s.step_p50_ns as f64 / 1e3,
            step_max_us: s.step_max_ns as f64 / 1e3,
            period_us: ts_s * 1e6,
            met: false,
        };
        r.met = !lockstep
            && r.overrun_fraction <= limits.max_overruns.unwrap_or(DEFAULT_MAX_OVERRUNS)
            && r.missed_fraction <= limits.max_missed.unwrap_or(DEFAULT_MAX_MISSED);
        r
    }
}

impl Verdict {
    /// The verdict from the plant's last status, whether (and when) the run was interrupted
    /// and whether levitation was held.
    pub fn judge(
        status: Option<&PlantStatus>,
        lockstep: bool,
        ts_s: f64,
        interrupted: Option<Interruption>,
        levitation_held: bool,
        limits: Limits,
    ) -> Self {
        let real_time = RealTime::judge(status, lockstep, ts_s, &limits);
        let pct = |f: f64| format!("{:.3} %", 100.0 * f);
        let exceeded = [
            (
                "overruns",
                real_time.overrun_fraction,
                limits.max_overruns,
                "--max-overruns",
            ),
            (
                "missed commands",
                real_time.missed_fraction,
                limits.max_missed,
                "--max-missed",
            ),
        ]
        .into_iter()
        .filter_map(|(what, got, limit, flag)| {
            let limit = limit.filter(|&m| got > m)?;
            Some(format!(
                "{what} {} of the ticks > {flag} {}",
                pct(got),
                pct(limit)
            ))
        })
        .collect();
        Verdict {
            real_time,
            interrupted,
            levitation_held,
            limits,
            exceeded,
        }
    }

    /// 0 for a run that went to its end within its limits; [`EXIT_INTERRUPTED`] for an
    /// interrupted one; [`EXIT_LIMIT_EXCEEDED`] when it broke a limit. (A lost disk fails the
    /// run before it comes to a verdict, unless `--allow-loss`.)
    pub fn exit_code(&self) -> i32 {
        if self.interrupted.is_some() {
            EXIT_INTERRUPTED
        } else if !self.exceeded.is_empty() {
            EXIT_LIMIT_EXCEEDED
        } else {
            0
        }
    }
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let r = &self.real_time;
        let pct = |v: f64| format!("{:.3} %", 100.0 * v);
        let timing = format!(
            "overruns {}, missed {} of {} ticks, {} skipped; engine step p50 {:.1} µs, max {:.1} µs of the {:.0} µs period",
            pct(r.overrun_fraction),
            pct(r.missed_fraction),
            r.ticks,
            r.skipped_ticks,
            r.step_p50_us,
            r.step_max_us,
            r.period_us
        );
        let real_time = if !r.asked {
            format!("lockstep (real time not asked; {timing})")
        } else if r.met {
            format!("real time met ({timing})")
        } else {
            format!("REAL TIME NOT MET ({timing})")
        };
        let end = match &self.interrupted {
            None => "ran to its end".to_string(),
            Some(Interruption { at_s: Some(t), by }) => {
                format!("INTERRUPTED at t = {t:.3} s by {by}")
            }
            Some(Interruption { at_s: None, by }) => format!("INTERRUPTED during start-up by {by}"),
        };
        let lev = if self.levitation_held {
            "levitation held"
        } else {
            "LEVITATION LOST"
        };
        write!(f, "verdict: {real_time}; {end}; {lev}")?;
        if !self.exceeded.is_empty() {
            write!(f, "; FAILED: {}", self.exceeded.join(", "))?;
        }
        writeln!(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(ticks: u64, overruns: u64, missed: u64) -> PlantStatus {
        PlantStatus {
            tick: ticks,
            overruns,
            missed_commands: missed,
            ..PlantStatus::default()
        }
    }

    #[test]
    fn overruns_and_misses_decide_real_time_and_the_limits_the_exit_code() {
        let ok = Verdict::judge(
            Some(&status(30_000, 3, 30)),
            false,
            2e-4,
            None,
            true,
            Limits::default(),
        );
        assert!(
            ok.real_time.met && ok.exceeded.is_empty() && ok.exit_code() == 0,
            "{ok}"
        );
        // the loaded machine of the carrier engine: every tick overran
        let late = Verdict::judge(
            Some(&status(30_000, 30_000, 0)),
            false,
            2e-4,
            None,
            true,
            Limits::default(),
        );
        assert!(!late.real_time.met && late.exit_code() == 0, "{late}");
        assert!(late.to_string().contains("REAL TIME NOT MET"), "{late}");
        let limits = Limits {
            max_missed: Some(1e-3),
            max_overruns: Some(0.5),
        };
        let v = Verdict::judge(
            Some(&status(30_000, 3, 300)),
            false,
            2e-4,
            None,
            true,
            limits,
        );
        assert_eq!(v.exceeded.len(), 1, "{v}");
        assert!(v.exceeded[0].contains("--max-missed 0.100 %"), "{v}");
        assert_eq!(v.exit_code(), EXIT_LIMIT_EXCEEDED);
        let lockstep = Verdict::judge(
            Some(&status(30_000, 0, 0)),
            true,
            2e-4,
            None,
            true,
            Limits::default(),
        );
        assert!(!lockstep.real_time.met && lockstep.to_string().contains("lockstep"));
    }

    #[test]
    fn an_interrupted_run_says_when_and_exits_130() {
        let by = "SIGINT or SIGTERM".to_string();
        let mid = Interruption {
            at_s: Some(2.5),
            by: by.clone(),
        };
        let v = Verdict::judge(
            Some(&status(12_500, 0, 0)),
            false,
            2e-4,
            Some(mid),
            true,
            Limits::default(),
        );
        assert_eq!(v.exit_code(), EXIT_INTERRUPTED);
        assert!(v.to_string().contains("INTERRUPTED at t = 2.500 s"), "{v}");
        let early = Interruption { at_s: None, by };
        let v = Verdict::judge(None, false, 2e-4, Some(early), true, Limits::default());
        assert!(v.to_string().contains("during start-up"), "{v}");
        assert_eq!(v.exit_code(), EXIT_INTERRUPTED);
    }
}
