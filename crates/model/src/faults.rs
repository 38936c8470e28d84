//! The `[[faults]]` schedule of the plant parameters: what each fault does and when
//! (`faults` applies it tick by tick and publishes its events).
use serde::{Deserialize, Serialize};

/// What a scheduled fault does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// ζ channel reads 0 (or, with `hold = true`, its last value before the fault).
    Dropout,
    /// ζ channel stuck at `value` (V).
    Stuck,
    /// `value` (V) added to the ζ channel.
    Bias,
    /// Extra white noise of σ = `value` (V) on the ζ channel.
    NoiseBurst,
    /// The plant ignores every command (applies its missing-command policy).
    CommandLoss,
    /// Commands take effect `value` samples later (integer).
    CommandDelay,
    /// The controller dies: `levsim run` (real time) SIGKILLs the controller at `at_s` and,
    /// with `restart = true`, starts a new one at the end; the plant itself drops all
    /// commands for the window (so a standalone plant and lockstep see command loss).
    ControllerKill,
}

impl FaultKind {
    /// The `EventRecord::kind` of the fault's start; its end is `0x100 | code`.
    pub fn code(self) -> u32 {
        match self {
            FaultKind::Dropout => 1,
            FaultKind::Stuck => 2,
            FaultKind::Bias => 3,
            FaultKind::NoiseBurst => 4,
            FaultKind::CommandLoss => 5,
            FaultKind::CommandDelay => 6,
            FaultKind::ControllerKill => 7,
        }
    }

    /// Acts on a ζ channel.
    pub fn on_zeta(self) -> bool {
        matches!(
            self,
            FaultKind::Dropout | FaultKind::Stuck | FaultKind::Bias | FaultKind::NoiseBurst
        )
    }
}

fn default_restart() -> bool {
    true
}

/// One scheduled fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// Start (s of simulated time).
    pub at_s: f64,
    /// Length (s); absent = until the end of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    pub kind: FaultKind,
    /// ζ channel 1–6 for the ζ faults; absent = all six.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel: Option<u32>,
    /// Stuck value or bias (V), burst σ (V), delay (samples).
    #[serde(default)]
    pub value: f64,
    /// Dropout: hold the last value instead of reading 0.
    #[serde(default)]
    pub hold: bool,
    /// Controller kill: start a new controller when the window ends.
    #[serde(default = "default_restart")]
    pub restart: bool,
}

impl FaultSpec {
    /// Reject an unusable entry; `i` is its index in `faults`.
    pub fn validate(&self) -> Result<(), (&'static str, f64, &'static str)> {
        if !(self.at_s.is_finite() && self.at_s >= 0.0) {
            return Err(("faults.at_s", self.at_s, "must be a time ≥ 0"));
        }
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && d > 0.0) {
                return Err((
                    "faults.duration_s",
                    d,
                    "must be > 0 (omit it for 'until the end')",
                ));
            }
        }
        if !self.value.is_finite() {
            return Err(("faults.value", self.value, "must be finite"));
        }
        if let Some(c) = self.channel {
            if !self.kind.on_zeta() || !(1..=6).contains(&c) {
                return Err((
                    "faults.channel",
                    c as f64,
                    "a ζ channel 1–6, only for dropout, stuck, bias, noise_burst",
                ));
            }
        }
        if self.kind == FaultKind::NoiseBurst && self.value < 0.0 {
            return Err(("faults.value", self.value, "a noise σ must be ≥ 0"));
        }
        if self.kind == FaultKind::CommandDelay
            && !(self.value >= 0.0 && self.value <= 1000.0 && self.value.fract() == 0.0)
        {
            return Err((
                "faults.value",
                self.value,
                "a command delay is 0–1000 whole samples",
            ));
        }
        Ok(())
    }

    /// The window [start, end) in ticks of `ts`.
    pub fn window(&self, ts: f64) -> (u64, u64) {
        let start = (self.at_s / ts).round() as u64;
        let end = self
            .duration_s
            .map_or(u64::MAX, |d| start + ((d / ts).round() as u64).max(1));
        (start, end)
    }
}
