//! Excitation for closed-loop identification (docs/identification.md): periodic signals
//! added inside the loop, a deterministic function of the configuration and the sample
//! index `seq`, so a foreign controller can reproduce them and a recording carries them.
//!
//! A run is a sequence of blocks. Each block is `settle_periods + periods` periods of N
//! samples; block b excites experiment e of the MIMO pattern (and, for a stepped sine, one
//! line). Channel c of experiment e carries T[e][c]·w(n), with T a Sylvester–Hadamard
//! matrix (orthogonal columns) or the identity (one channel at a time), so the reference
//! spectra R(k) over the experiments have full rank at every excited line.
use super::config::ConfigError;
use levsim_base::rng::Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The waveform of one period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Signal {
    /// Sum of cosines on log-spaced DFT lines of the period.
    Multisine,
    /// Periodic maximum-length binary sequence, ±amplitude.
    Prbs,
    /// One line of the multisine grid at a time, one block each.
    SteppedSine,
}

/// Where the excitation is added.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Point {
    /// To the decoupled inputs u_z, u_φ, u_θ after the loop compensation (before N).
    Decoupled,
    /// To the DAC channels u1…u4 after N and the trim, before saturation.
    Dac,
    /// To the inner references r_z, r_φ, r_θ (before G_z, G_φ, G_θ).
    Reference,
}

impl Point {
    /// The telemetry code (`ControllerTelemetry::excitation_point`): 1, 2, 3 (0 = none).
    pub fn code(self) -> u32 {
        match self {
            Point::Decoupled => 1,
            Point::Dac => 2,
            Point::Reference => 3,
        }
    }

    /// Inverse of [`Point::code`].
    pub fn from_code(code: u32) -> Option<Point> {
        match code {
            1 => Some(Point::Decoupled),
            2 => Some(Point::Dac),
            3 => Some(Point::Reference),
            _ => None,
        }
    }

    /// Channel names at this point, in telemetry order.
    pub fn channel_names(self) -> &'static [&'static str] {
        match self {
            Point::Dac => &["u1", "u2", "u3", "u4"],
            _ => &["z", "phi", "theta"],
        }
    }
}

/// How the channels share the experiments.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pattern {
    /// All channels at once with Hadamard signs, 2^⌈log2 channels⌉ experiments.
    Hadamard,
    /// One channel per experiment.
    OneAtATime,
}

/// Which DFT lines a multisine may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Harmonics {
    All,
    /// Odd bins only: the even bins show even-order distortion.
    Odd,
    /// Bins 4i+1 only: the bins 4i+3 show odd-order distortion, the even bins even-order.
    OddOdd,
}

/// Multisine phases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phases {
    /// Independent uniform phases from `seed`.
    Random,
    /// Schroeder phases φ_i = −π i(i−1)/L (a low crest factor).
    Schroeder,
}

/// The `[excitation]` section of a controller configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Excitation {
    pub enabled: bool,
    pub signal: Signal,
    pub point: Point,
    /// Channels to excite (names of [`Point::channel_names`]); empty = all.
    pub channels: Vec<String>,
    pub pattern: Pattern,
    /// Multisine: RMS of each channel; PRBS: its level ±a; stepped sine: peak (V).
    pub amplitude_v: f64,
    /// Samples per period N (multisine, stepped sine; a PRBS period is (2^order − 1)·clock).
    pub period_samples: usize,
    /// Band of the log-spaced lines (Hz).
    pub f_min_hz: f64,
    pub f_max_hz: f64,
    /// Lines requested, log-spaced over the band; rounded to DFT bins and deduplicated.
    pub lines: usize,
    pub harmonics: Harmonics,
    pub phases: Phases,
    /// PRBS register length (2…20 bits).
    pub prbs_order: u32,
    /// Samples per PRBS chip.
    pub prbs_clock: usize,
    pub seed: u64,
    /// Measured periods per block.
    pub periods: usize,
    /// Periods per block that are not measured (the transient decays).
    pub settle_periods: usize,
    /// Start of the first block (s).
    pub start_s: f64,
}

impl Default for Excitation {
    fn default() -> Self {
        Self {
            enabled: false,
            signal: Signal::Multisine,
            point: Point::Decoupled,
            channels: vec![],
            pattern: Pattern::Hadamard,
            amplitude_v: 0.02,
            period_samples: 25_000,
            f_min_hz: 0.2,
            f_max_hz: 1000.0,
            lines: 80,
            harmonics: Harmonics::All,
            phases: Phases::Random,
            prbs_order: 12,
            prbs_clock: 1,
            seed: 1,
            periods: 4,
            settle_periods: 8,
            start_s: 1.0,
        }
    }
}

/// Longest period accepted (samples): 10 min at 5 kHz.
const MAX_PERIOD_SAMPLES: usize = 3_000_000;
/// Largest lines × period_samples of a multisine: the cosines its period costs at start-up
/// (10⁸, about a second), so a valid file cannot keep a controller computing for minutes.
const MAX_MULTISINE_WORK: u64 = 100_000_000;

fn invalid(field: &str, reason: String) -> ConfigError {
    ConfigError::Invalid {
        field: format!("excitation.{field}"),
        reason,
    }
}

impl Excitation {
    /// Settings that cannot work are named (run from `ControllerConfig::validate`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.amplitude_v.is_finite() && (0.0..=10.0).contains(&self.amplitude_v)) {
            return Err(invalid(
                "amplitude_v",
                format!("{} must be in [0, 10] V", self.amplitude_v),
            ));
        }
        if !(self.start_s.is_finite() && self.start_s >= 0.0) {
            return Err(invalid(
                "start_s",
                format!("{} must be ≥ 0 s", self.start_s),
            ));
        }
        if self.periods == 0 || self.periods > 1000 || self.settle_periods > 1000 {
            return Err(invalid(
                "periods",
                "periods must be in 1…1000 and settle_periods in 0…1000".into(),
            ));
        }
        let names = self.point.channel_names();
        for c in &self.channels {
            if !names.contains(&c.as_str()) {
                return Err(invalid(
                    "channels",
                    format!("unknown channel {c:?} at this point ({})", names.join(", ")),
                ));
            }
        }
        if self.signal == Signal::Prbs {
            if !(2..=20).contains(&self.prbs_order) {
                return Err(invalid(
                    "prbs_order",
                    format!("{} must be in 2…20", self.prbs_order),
                ));
            }
            if self.prbs_clock == 0 || self.period_len() > MAX_PERIOD_SAMPLES {
                return Err(invalid(
                    "prbs_clock",
                    format!("(2^order − 1)·clock must be in 1…{MAX_PERIOD_SAMPLES} samples"),
                ));
            }
        } else {
            if !(4..=MAX_PERIOD_SAMPLES).contains(&self.period_samples) {
                return Err(invalid(
                    "period_samples",
                    format!("{} must be in 4…{MAX_PERIOD_SAMPLES}", self.period_samples),
                ));
            }
            if !(self.f_min_hz.is_finite()
                && self.f_max_hz.is_finite()
                && self.f_min_hz > 0.0
                && self.f_min_hz <= self.f_max_hz)
            {
                return Err(invalid(
                    "f_min_hz",
                    format!(
                        "the band {} … {} Hz must be positive and increasing",
                        self.f_min_hz, self.f_max_hz
                    ),
                ));
            }
            if self.lines == 0 || self.lines > 100_000 {
                return Err(invalid(
                    "lines",
                    format!("{} must be in 1…100000", self.lines),
                ));
            }
            // the multisine's period is built at start-up, one cosine per line and sample
            let work = self.lines as u64 * self.period_samples as u64;
            if self.signal == Signal::Multisine && work > MAX_MULTISINE_WORK {
                return Err(invalid(
                    "lines",
                    format!(
                        "{} lines × {} samples per period = {work} cosines to build the period, more than the {MAX_MULTISINE_WORK} allowed (about a second); use fewer lines or a shorter period",
                        self.lines, self.period_samples
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The band against the sample period: every line between 1/(N ts) and the Nyquist
    /// frequency (run where ts is known).
    pub fn check_sampling(&self, ts: f64) -> Result<(), ConfigError> {
        if !self.enabled || self.signal == Signal::Prbs {
            return Ok(());
        }
        let f0 = 1.0 / (self.period_samples as f64 * ts);
        let nyq = 0.5 / ts;
        if self.f_max_hz >= nyq {
            return Err(invalid(
                "f_max_hz",
                format!(
                    "{} Hz must be below the Nyquist frequency {nyq} Hz",
                    self.f_max_hz
                ),
            ));
        }
        if self.f_max_hz < f0 {
            return Err(invalid(
                "f_max_hz",
                format!(
                    "{} Hz is below the first line 1/(N ts) = {f0} Hz; lengthen period_samples",
                    self.f_max_hz
                ),
            ));
        }
        Ok(())
    }

    /// Samples per period.
    pub fn period_len(&self) -> usize {
        match self.signal {
            Signal::Prbs => ((1usize << self.prbs_order) - 1) * self.prbs_clock,
            _ => self.period_samples,
        }
    }

    /// Indices (at the point) of the excited channels.
    pub fn channel_indices(&self) -> Vec<usize> {
        let names = self.point.channel_names();
        if self.channels.is_empty() {
            return (0..names.len()).collect();
        }
        names
            .iter()
            .enumerate()
            .filter(|(_, n)| self.channels.iter().any(|c| c == *n))
            .map(|(i, _)| i)
            .collect()
    }

    /// The DFT bins of the multisine grid: log-spaced targets rounded to bins of the
    /// period, restricted to the harmonic set, deduplicated, in (0, N/2).
    pub fn bins(&self, ts: f64) -> Vec<usize> {
        let n = self.period_samples.max(4);
        let f0 = 1.0 / (n as f64 * ts);
        let top = (n - 1) / 2;
        let (lo, hi) = (self.f_min_hz.max(f0), self.f_max_hz.max(f0));
        let count = self.lines.max(1);
        let mut bins: Vec<usize> = (0..count)
            .map(|i| {
                let x = if count == 1 {
                    0.0
                } else {
                    i as f64 / (count - 1) as f64
                };
                let f = lo * (hi / lo).powf(x);
                let k = (f / f0).round().max(1.0) as usize;
                match self.harmonics {
                    Harmonics::All => k,
                    Harmonics::Odd => k | 1,
                    Harmonics::OddOdd => 4 * (k / 4) + 1,
                }
            })
            .filter(|&k| k >= 1 && k <= top)
            .collect();
        bins.dedup();
        bins
    }
}

/// Sylvester–Hadamard matrix of size `n` (a power of two).
fn hadamard(n: usize) -> Vec<Vec<f64>> {
    let mut h = vec![vec![1.0]];
    while h.len() < n {
        let m = h.len();
        let mut next = vec![vec![0.0; 2 * m]; 2 * m];
        for i in 0..m {
            for j in 0..m {
                next[i][j] = h[i][j];
                next[i][j + m] = h[i][j];
                next[i + m][j] = h[i][j];
                next[i + m][j + m] = -h[i][j];
            }
        }
        h = next;
    }
    h
}

/// One period of a maximum-length sequence of `order` bits, ±1.
pub fn mls(order: u32) -> Vec<f64> {
    let mut lfsr = levsim_base::rng::Lfsr::new(order.clamp(2, 20), 1);
    (0..lfsr.period())
        .map(|_| if lfsr.shift().0 { 1.0 } else { -1.0 })
        .collect()
}

/// The value of the excitation at one sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExcitationSample {
    /// Per channel of the point, [z, φ, θ, 0] or [u1…u4] (V).
    pub value_v: [f64; 4],
    /// Block index.
    pub block: u32,
    /// Samples per period; 0 when no block is running.
    pub period_samples: u32,
    /// In a settle period (not to be measured).
    pub settling: bool,
}

/// A configured excitation, ready to be evaluated at any sample.
#[derive(Debug, Clone)]
pub struct ExcitationPlan {
    cfg: Excitation,
    /// T[e][c]: sign of channel c (index into `channels`) in experiment e.
    pattern: Vec<Vec<f64>>,
    channels: Vec<usize>,
    /// One period of the waveform (multisine and PRBS).
    wave: Vec<f64>,
    /// Bins of the stepped sine, one block each per experiment.
    step_bins: Vec<usize>,
    start_k: u64,
    period: usize,
}

impl ExcitationPlan {
    /// The plan of a validated configuration at sample period `ts`.
    pub fn new(cfg: &Excitation, ts: f64) -> Self {
        let channels = cfg.channel_indices();
        let pattern = match cfg.pattern {
            Pattern::OneAtATime => (0..channels.len())
                .map(|e| (0..channels.len()).map(|c| f64::from(e == c)).collect())
                .collect(),
            Pattern::Hadamard => hadamard(channels.len().next_power_of_two())
                .into_iter()
                .map(|row| row[..channels.len()].to_vec())
                .collect(),
        };
        let period = cfg.period_len().max(1);
        let a = cfg.amplitude_v;
        let (wave, step_bins) = match cfg.signal {
            Signal::SteppedSine => (vec![], cfg.bins(ts)),
            // a disabled excitation is never sampled (`at`): its waveform, tens of ms of
            // cosines for a multisine, is not built (a restarted controller starts at once)
            _ if !cfg.enabled => (vec![], vec![]),
            Signal::Prbs => {
                let chips = mls(cfg.prbs_order);
                let clock = cfg.prbs_clock.max(1);
                ((0..period).map(|n| a * chips[n / clock]).collect(), vec![])
            }
            Signal::Multisine => {
                let bins = cfg.bins(ts);
                let l = bins.len();
                let mut rng = Rng::new(cfg.seed);
                let phases: Vec<f64> = (1..=l)
                    .map(|i| match cfg.phases {
                        Phases::Random => 2.0 * PI * rng.uniform(),
                        Phases::Schroeder => -PI * (i * (i - 1)) as f64 / l as f64,
                    })
                    .collect();
                // RMS of Σ A cos(·) over L lines is A·sqrt(L/2)
                let amp = a * (2.0 / l.max(1) as f64).sqrt();
                let wave = (0..period)
                    .map(|n| {
                        bins.iter()
                            .zip(&phases)
                            .map(|(&k, &p)| {
                                let arg = 2.0 * PI * ((k * n) % period) as f64 / period as f64;
                                amp * libm::cos(arg + p)
                            })
                            .sum()
                    })
                    .collect();
                (wave, vec![])
            }
        };
        ExcitationPlan {
            cfg: cfg.clone(),
            pattern,
            channels,
            wave,
            step_bins,
            start_k: (cfg.start_s / ts).round() as u64,
            period,
        }
    }

    /// Number of experiments of the MIMO pattern.
    pub fn experiments(&self) -> usize {
        self.pattern.len()
    }

    /// Number of blocks in the run.
    pub fn blocks(&self) -> usize {
        match self.cfg.signal {
            Signal::SteppedSine => self.step_bins.len() * self.experiments(),
            _ => self.experiments(),
        }
    }

    /// Samples from the start of the first block to the end of the last.
    pub fn duration_samples(&self) -> u64 {
        (self.blocks() * (self.cfg.settle_periods + self.cfg.periods) * self.period) as u64
    }

    /// Sample index of the end of the last block.
    pub fn end_sample(&self) -> u64 {
        self.start_k + self.duration_samples()
    }

    /// The excitation at sample `seq` (zero outside the blocks or when disabled).
    pub fn at(&self, seq: u64) -> ExcitationSample {
        if !self.cfg.enabled || seq < self.start_k || self.blocks() == 0 {
            return ExcitationSample::default();
        }
        let j = (seq - self.start_k) as usize;
        let per_block = (self.cfg.settle_periods + self.cfg.periods) * self.period;
        let b = j / per_block;
        if b >= self.blocks() {
            return ExcitationSample::default();
        }
        let within = j % per_block;
        let n = within % self.period;
        let (e, w) = match self.cfg.signal {
            Signal::SteppedSine => {
                let e = b % self.experiments();
                let k = self.step_bins[b / self.experiments()];
                let arg = 2.0 * PI * ((k * n) % self.period) as f64 / self.period as f64;
                (e, self.cfg.amplitude_v * libm::cos(arg))
            }
            _ => (b, self.wave[n]),
        };
        let mut value_v = [0.0; 4];
        for (c, &ch) in self.channels.iter().enumerate() {
            value_v[ch] = self.pattern[e][c] * w;
        }
        ExcitationSample {
            value_v,
            block: b as u32,
            period_samples: self.period as u32,
            settling: within < self.cfg.settle_periods * self.period,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 200e-6;

    fn dft(x: &[f64], k: usize) -> (f64, f64) {
        let n = x.len() as f64;
        x.iter().enumerate().fold((0.0, 0.0), |(re, im), (i, v)| {
            let a = -2.0 * PI * (k * i) as f64 / n;
            (re + v * a.cos(), im + v * a.sin())
        })
    }

    #[test]
    fn every_maximum_length_sequence_has_its_full_period() {
        for order in 2..=16u32 {
            let s = mls(order);
            let len = s.len();
            // maximal: the circular autocorrelation is N at lag 0 and −1 at every other lag
            for lag in [1, 2, len / 3, len - 1] {
                let r: f64 = (0..len).map(|i| s[i] * s[(i + lag) % len]).sum();
                assert_eq!(r, -1.0, "order {order} lag {lag}");
            }
        }
    }

    #[test]
    fn a_multisine_has_its_rms_and_only_its_lines() {
        let cfg = Excitation {
            enabled: true,
            period_samples: 5000,
            f_min_hz: 1.0,
            f_max_hz: 1000.0,
            lines: 30,
            harmonics: Harmonics::OddOdd,
            start_s: 0.0,
            ..Excitation::default()
        };
        let plan = ExcitationPlan::new(&cfg, TS);
        let bins = cfg.bins(TS);
        assert!(bins.iter().all(|k| k % 4 == 1), "{bins:?}");
        assert!(bins.len() > 20, "{bins:?}");
        let x: Vec<f64> = (0..5000).map(|k| plan.at(k).value_v[0]).collect();
        let rms = (x.iter().map(|v| v * v).sum::<f64>() / 5000.0).sqrt();
        assert!((rms - cfg.amplitude_v).abs() < 1e-12, "{rms}");
        for k in 1..200 {
            let (re, im) = dft(&x, k);
            let mag = (re * re + im * im).sqrt();
            if bins.contains(&k) {
                assert!(mag > 1.0, "line {k}: {mag}");
            } else {
                assert!(mag < 1e-9, "bin {k} not excited: {mag}");
            }
        }
        // periodic, and zero after the last block
        assert_eq!(plan.at(7).value_v, plan.at(5007).value_v);
        assert_eq!(plan.at(plan.end_sample()).period_samples, 0);
    }

    #[test]
    fn hadamard_experiments_are_orthogonal_and_flagged() {
        let cfg = Excitation {
            enabled: true,
            period_samples: 100,
            f_min_hz: 50.0,
            f_max_hz: 500.0,
            lines: 5,
            periods: 2,
            settle_periods: 1,
            start_s: 0.01,
            ..Excitation::default()
        };
        let plan = ExcitationPlan::new(&cfg, TS);
        assert_eq!(plan.experiments(), 4);
        assert_eq!(plan.at(49), ExcitationSample::default());
        let first = plan.at(50);
        assert!(first.settling && first.block == 0 && first.period_samples == 100);
        assert!(!plan.at(150).settling);
        // the sign patterns of the four experiments, at the same phase of the period
        let t: Vec<[f64; 4]> = (0..4)
            .map(|e| plan.at(50 + 300 * e + 160).value_v)
            .collect();
        for (c1, c2) in [(0, 1), (0, 2), (1, 2)] {
            let dot: f64 = t.iter().map(|v| v[c1] * v[c2]).sum();
            assert!(dot.abs() < 1e-12, "{c1},{c2}: {dot}");
        }
        assert_eq!(plan.at(50 + 1200).block, 0);
        assert_eq!(plan.at(50 + 1199).block, 3);
    }

    #[test]
    fn bad_excitation_settings_are_named() {
        let bad = Excitation {
            channels: vec!["u9".into()],
            ..Excitation::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("excitation.channels"));
        let high = Excitation {
            enabled: true,
            f_max_hz: 3000.0,
            ..Excitation::default()
        };
        assert!(high
            .check_sampling(TS)
            .unwrap_err()
            .to_string()
            .contains("Nyquist"));
        // within each bound, but minutes of cosines together: refused at load
        let huge = Excitation {
            enabled: true,
            lines: 100_000,
            period_samples: 3_000_000,
            ..Excitation::default()
        };
        let e = huge.validate().unwrap_err().to_string();
        assert!(
            e.contains("excitation.lines") && e.contains("300000000000 cosines"),
            "{e}"
        );
        let fine = Excitation {
            enabled: true,
            lines: 2000,
            period_samples: 50_000,
            ..Excitation::default()
        };
        assert!(fine.validate().is_ok());
    }
}
