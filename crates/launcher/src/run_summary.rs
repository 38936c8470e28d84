//! The summary of `levsim run`: peak and final deviation and settling of z, θ, φ, x, y,
//! the timing counts, and what the summary was computed from. It is computed from every
//! truth sample of the run, or says plainly how many it saw.
use super::verdict::Verdict;
use levsim_control::config::ControllerConfig;
use levsim_control::excitation::ExcitationPlan;
use levsim_record::messages::{PlantStatus, TruthSample, FLAG_TOUCHDOWN};

/// Peak and final deviation and settling time of one coordinate.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Excursion {
    pub peak: f64,
    pub final_abs: f64,
    /// Time after the end of the last disturbance until the coordinate stays within 10 %
    /// of its peak (s); `None` if it never does.
    pub settling_s: Option<f64>,
}

/// Where the motion figures of the summary come from.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SummarySource {
    /// Every truth sample, read back from the recording.
    Recording,
    /// Every truth sample, seen live (lockstep: the plant waited for the launcher).
    #[default]
    Live,
    /// Only part of the truth stream was seen live (real time without a recording).
    LivePartial,
}

/// The machine check made before a real-time run: a bare SCHED_FIFO sleeper on the tick
/// grid for a second.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct MachineCheck {
    pub ticks: u64,
    pub lateness_p50_us: f64,
    pub lateness_p99_us: f64,
    pub lateness_max_us: f64,
    /// Wake-ups later than the command deadline.
    pub later_than_deadline: u64,
    pub deadline_us: f64,
    /// More than 1 % of the wake-ups were later than the deadline.
    pub deadline_out_of_reach: bool,
}

/// What the controller ran, so that the summary reports what fits it.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Experiment {
    /// Disturbance pulses (the paper's experiment): settling after the last one ends, jitter
    /// in a quiet window between them.
    Pulses { count: usize, last_end_s: f64 },
    /// An identification excitation, on from `start_s` to `end_s`: the motion it drives is
    /// the point, so neither settling nor jitter is reported.
    Excitation {
        signal: String,
        start_s: f64,
        end_s: f64,
    },
    /// Neither: settling from the start.
    #[default]
    Quiet,
}

impl Experiment {
    /// From the controller configuration (`ts_s`: the sample period).
    pub fn of(cfg: &ControllerConfig, ts_s: f64) -> Self {
        let e = &cfg.excitation;
        if e.enabled {
            let plan = ExcitationPlan::new(e, ts_s);
            return Experiment::Excitation {
                signal: format!("{:?}", e.signal).to_lowercase(),
                start_s: e.start_s,
                end_s: plan.end_sample() as f64 * ts_s,
            };
        }
        let d = &cfg.disturbance;
        match d.start_s.iter().copied().reduce(f64::max) {
            Some(last) if d.width_s > 0.0 => Experiment::Pulses {
                count: d.start_s.len(),
                last_end_s: last + d.width_s,
            },
            _ => Experiment::Quiet,
        }
    }
}

/// The end-of-run summary of `levsim run`.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RunSummary {
    /// z, θ, φ, x, y in µm / µrad.
    pub z_um: Excursion,
    pub theta_urad: Excursion,
    pub phi_urad: Excursion,
    pub x_um: Excursion,
    pub y_um: Excursion,
    pub source: SummarySource,
    /// Truth samples the figures were computed from, and how many the run had.
    pub truth_samples: u64,
    pub truth_expected: u64,
    pub truth_gaps: u64,
    /// The plant's last status (its percentiles over the whole run), as published.
    pub last_status: Option<PlantStatus>,
    pub touched: bool,
    /// Simulated time at which levitation was lost (s), and why.
    pub levitation_lost_at_s: Option<f64>,
    pub levitation_lost_cause: Option<String>,
    /// Each scheduled controller kill: from the kill to the restarted controller's first
    /// answer (s of simulated time); `None` while no answer came.
    pub controller_outages_s: Vec<Option<f64>>,
    /// RMS about the trend of z, θ, φ, x, y (µm, µrad) over `jitter_window_s`.
    pub jitter: Option<[f64; 5]>,
    pub jitter_window_s: Option<[f64; 2]>,
    pub machine_check: Option<MachineCheck>,
    pub record: Option<String>,
    /// Real time, interrupted, levitation: the run's verdict (printed last).
    pub verdict: Verdict,
    /// What the controller ran (what settling and jitter are reported for).
    pub experiment: Experiment,
}

/// Tracks a truth stream for the summary.
#[derive(Default)]
pub struct Tracker {
    peak: [f64; 5],
    last: [f64; 5],
    /// Last time each coordinate exceeded 10 % of its running peak (s).
    last_exceed: [f64; 5],
    pub samples: u64,
    pub gaps: u64,
    pub prev_seq: Option<u64>,
    pub touched: bool,
    /// The jitter window (s) and the samples inside it.
    pub window: Option<[f64; 2]>,
    quiet: Vec<TruthSample>,
}

const ORDER: [usize; 5] = [2, 3, 4, 0, 1]; // z, θ, φ, x, y
const UNIT: f64 = 1e6; // µm, µrad

impl Tracker {
    pub fn new(window: Option<[f64; 2]>) -> Self {
        Self {
            window,
            ..Self::default()
        }
    }

    pub fn add(&mut self, t: &TruthSample) {
        if let Some([a, b]) = self.window {
            let s = t.t_ns as f64 * 1e-9;
            if s >= a && s < b {
                self.quiet.push(*t);
            }
        }
        if let Some(p) = self.prev_seq {
            if t.seq != p + 1 {
                self.gaps += 1;
            }
        }
        self.prev_seq = Some(t.seq);
        self.samples += 1;
        self.touched |= t.flags & FLAG_TOUCHDOWN != 0;
        let ts = t.t_ns as f64 * 1e-9;
        for (i, &c) in ORDER.iter().enumerate() {
            let v = t.q[c].abs() * UNIT;
            self.last[i] = t.q[c] * UNIT;
            if v > self.peak[i] {
                self.peak[i] = v;
            }
            // settled: within 10 % of the peak, or below 1 nm / 1 nrad
            if v > (0.1 * self.peak[i]).max(1e-3) {
                self.last_exceed[i] = ts;
            }
        }
    }

    /// The latest values of z, θ, φ, x, y (µm, µrad), for the live line.
    pub fn latest(&self) -> [f64; 5] {
        self.last
    }

    fn excursion(&self, i: usize, quiet_from_s: f64, end_s: f64) -> Excursion {
        let settled = self.last_exceed[i] < end_s - 0.05;
        Excursion {
            peak: self.peak[i],
            final_abs: self.last[i].abs(),
            settling_s: settled.then(|| (self.last_exceed[i] - quiet_from_s).max(0.0)),
        }
    }

    /// Fills the motion figures of `s`; `quiet_from_s` is the end of the last pulse.
    pub fn fill(&self, s: &mut RunSummary, quiet_from_s: f64, ts_s: f64) {
        let end_s = self.prev_seq.map_or(0.0, |k| k as f64 * ts_s);
        s.z_um = self.excursion(0, quiet_from_s, end_s);
        s.theta_urad = self.excursion(1, quiet_from_s, end_s);
        s.phi_urad = self.excursion(2, quiet_from_s, end_s);
        s.x_um = self.excursion(3, quiet_from_s, end_s);
        s.y_um = self.excursion(4, quiet_from_s, end_s);
        s.truth_samples = self.samples;
        s.truth_gaps = self.gaps;
        s.touched = self.touched;
        s.jitter = self
            .window
            .and_then(|[a, b]| levsim_record::jitter::jitter(&self.quiet, a, b));
        s.jitter_window_s = self.window;
    }
}

/// The first quiet interval of at least 0.5 s: from 1 s after a pulse (or the start) to
/// the next pulse (or the end).
pub fn quiet_window(d: &levsim_control::config::Disturbance, duration_s: f64) -> Option<[f64; 2]> {
    let mut starts: Vec<f64> = d.start_s.clone();
    starts.sort_by(f64::total_cmp);
    let mut from = 1.0;
    for s in starts.iter().copied().chain([duration_s]) {
        if s - from >= 0.5 {
            return Some([from, s]);
        }
        from = from.max(s + d.width_s + 1.0);
    }
    None
}

impl std::fmt::Display for RunSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(m) = &self.machine_check {
            writeln!(
                f,
                "machine check: a SCHED_FIFO sleeper woke p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs late ({} of {} later than the {:.0} µs deadline)",
                m.lateness_p50_us, m.lateness_p99_us, m.lateness_max_us, m.later_than_deadline, m.ticks, m.deadline_us
            )?;
        }
        let excited = matches!(self.experiment, Experiment::Excitation { .. });
        match &self.experiment {
            Experiment::Pulses { count, last_end_s } => writeln!(
                f,
                "coordinate      peak       final    settling (after the last of {count} pulses, t = {last_end_s:.2} s)"
            )?,
            Experiment::Excitation {
                signal,
                start_s,
                end_s,
            } => writeln!(
                f,
                "coordinate      peak       final    (driven by the {signal} identification excitation, t = {start_s:.2}–{end_s:.2} s)"
            )?,
            Experiment::Quiet => writeln!(
                f,
                "coordinate      peak       final    settling (from the start)"
            )?,
        }
        for (name, unit, e) in [
            ("z", "µm", &self.z_um),
            ("theta", "µrad", &self.theta_urad),
            ("phi", "µrad", &self.phi_urad),
            ("x", "µm", &self.x_um),
            ("y", "µm", &self.y_um),
        ] {
            let st = match e.settling_s {
                _ if excited => String::new(),
                Some(s) => format!("{s:.2} s"),
                None => "not settled".to_string(),
            };
            writeln!(
                f,
                "  {name:<6} {:>9.4} {unit:<4} {:>9.4} {unit:<4} {st}",
                e.peak, e.final_abs
            )?;
        }
        match self.source {
            SummarySource::Recording => writeln!(
                f,
                "(from all {} truth samples of the recording)",
                self.truth_samples
            )?,
            SummarySource::Live => writeln!(
                f,
                "(from all {} truth samples, seen live)",
                self.truth_samples
            )?,
            SummarySource::LivePartial => writeln!(
                f,
                "(INCOMPLETE: from {} of {} truth samples seen live, {} gaps; record the run for exact figures)",
                self.truth_samples, self.truth_expected, self.truth_gaps
            )?,
        }
        if let Some(s) = &self.last_status {
            let us = |ns: u64| ns as f64 / 1e3;
            writeln!(
                f,
                "timing: {} ticks: answered {}, missed {} (late {}); rejected {}, clamped {}, lost to faults {}; overruns {}, skipped {}; turnaround p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
                s.tick, s.answered_commands, s.missed_commands, s.late_commands, s.rejected_commands, s.clamped_commands, s.lost_commands, s.overruns, s.skipped_ticks, us(s.rtt_p50_ns), us(s.rtt_p99_ns), us(s.rtt_max_ns)
            )?;
            if s.wake_margin_ns > 0 {
                writeln!(
                    f,
                    "plant wake-up: margin {:.1} µs before each tick, tick lateness p99 {:.1} µs, max {:.1} µs",
                    us(s.wake_margin_ns), us(s.lateness_p99_ns), us(s.lateness_max_ns)
                )?;
            }
        }
        for (i, o) in self.controller_outages_s.iter().enumerate() {
            match o {
                Some(o) => writeln!(f, "controller kill {}: outage {o:.3} s (kill to the restarted controller's first answer)", i + 1)?,
                None => writeln!(f, "controller kill {}: no answer from a restarted controller", i + 1)?,
            }
        }
        writeln!(
            f,
            "disk touched an electrode or its stops: {}",
            if self.touched { "YES" } else { "no" }
        )?;
        match (&self.levitation_lost_at_s, &self.levitation_lost_cause) {
            (Some(t), Some(c)) => writeln!(f, "LEVITATION LOST at t = {t:.4} s: {c}")?,
            _ if self.verdict.interrupted.is_some() => {
                writeln!(f, "levitation: held until the run was interrupted")?
            }
            _ => writeln!(f, "levitation: held for the whole run")?,
        }
        if let (Some(j), Some(w), false) = (&self.jitter, &self.jitter_window_s, excited) {
            writeln!(
                f,
                "jitter (RMS about the trend, {:.2}–{:.2} s): z {:.4} µm, θ {:.4} µrad, φ {:.4} µrad, x {:.4} µm, y {:.4} µm",
                w[0], w[1], j[0], j[1], j[2], j[3], j[4]
            )?;
        }
        if let Some(r) = &self.record {
            writeln!(f, "recording: {r}")?;
        }
        write!(f, "{}", self.verdict)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_speaks_of_what_the_controller_ran() {
        let ts = 2e-4;
        let mut cfg = ControllerConfig::default();
        let pulses = Experiment::of(&cfg, ts);
        assert_eq!(
            pulses,
            Experiment::Pulses {
                count: 3,
                last_end_s: 4.25
            }
        );
        let s = RunSummary {
            experiment: pulses,
            ..RunSummary::default()
        };
        assert!(
            s.to_string()
                .contains("settling (after the last of 3 pulses, t = 4.25 s)"),
            "{s}"
        );
        cfg.excitation.enabled = true;
        let ex = Experiment::of(&cfg, ts);
        let Experiment::Excitation { start_s, end_s, .. } = ex.clone() else {
            panic!("{ex:?}");
        };
        assert!(end_s > start_s, "{ex:?}");
        let s = RunSummary {
            experiment: ex,
            jitter: Some([1.0; 5]),
            jitter_window_s: Some([1.0, 2.0]),
            ..RunSummary::default()
        };
        let text = s.to_string();
        assert!(text.contains("identification excitation"), "{text}");
        assert!(
            !text.contains("pulse") && !text.contains("jitter"),
            "{text}"
        );
        assert!(!text.contains("not settled"), "{text}");
    }
}
