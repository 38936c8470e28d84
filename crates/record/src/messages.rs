//! The payloads exchanged over iceoryx2 (docs/design.md, "Services").
//!
//! `SensorSample` and `ActuatorCommand` are the contract a foreign controller implements;
//! their layout and iceoryx2 type names are fixed. `TruthSample`, `ControllerTelemetry` and
//! `PlantStatus` are levsim's own and documented in the README.
//!
//! All payloads derive serde `Serialize`/`Deserialize` so the recorder can write them as JSON
//! (field names = struct field names). JSON has no NaN/∞: serde_json writes non-finite floats
//! as `null`, and the `f64` arrays read `null` back as NaN (see [`nullable_f64_array`]).
#[cfg(feature = "zero-copy")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Deserializer, Serialize};

/// `flags` bit 0: the disk touches an electrode plate.
pub const FLAG_TOUCHDOWN: u32 = 1 << 0;
/// `flags` bit 1: the command for the previous tick was missing; the plant held the last one.
pub const FLAG_COMMAND_HELD: u32 = 1 << 1;
/// `flags` bit 2: the plant fell back to the trim command (`--on-missing trim`).
pub const FLAG_TRIM_FALLBACK: u32 = 1 << 2;
/// `flags` bit 3: the last command contained a non-finite or out-of-range value and was clamped.
pub const FLAG_COMMAND_CLAMPED: u32 = 1 << 3;
/// `flags` bit 4: an overrun happened before this tick (ticks were skipped or caught up).
pub const FLAG_OVERRUN: u32 = 1 << 4;
/// `flags` bit 5: this is the last sample of the run (the plant is stopping).
pub const FLAG_END_OF_RUN: u32 = 1 << 5;
/// `flags` bit 6: the plant runs in lockstep (the next ζ follows the answer at once).
pub const FLAG_LOCKSTEP: u32 = 1 << 6;
/// `flags` bit 7: levitation was lost (the disk left the gap, touched the landing stops
/// after it had levitated, or left the sampled model's linear range); latched to the end.
pub const FLAG_LEVITATION_LOST: u32 = 1 << 7;

/// ζ1–ζ6 as the DSP samples them, offsets included (V). Published every tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name("SensorSample"))]
#[repr(C)]
pub struct SensorSample {
    /// Tick index k.
    pub seq: u64,
    /// Simulated time of the sample since the run started (ns).
    pub t_ns: u64,
    /// Baseband measurements ζ1–ζ6 (V).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub zeta: [f64; 6],
    /// `FLAG_*` bits.
    pub flags: u32,
}

/// u1–u4: total DAC voltages (trim offset included, V), answering `SensorSample::seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("ActuatorCommand")
)]
#[repr(C)]
pub struct ActuatorCommand {
    /// The `SensorSample::seq` this command answers.
    pub seq: u64,
    /// DAC voltages u1–u4 (V), trim included.
    #[serde(deserialize_with = "nullable_f64_array")]
    pub u: [f64; 4],
}

/// What no DSP can see: the disk's state and the electrode drive. Published every tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name("TruthSample"))]
#[repr(C)]
pub struct TruthSample {
    pub seq: u64,
    pub t_ns: u64,
    /// q = [x, y, z, θ, φ] (m, m, m, rad, rad).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub q: [f64; 5],
    /// q̇ (m/s, rad/s).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub q_dot: [f64; 5],
    /// Carrier amplitudes of the electrode voltages, [E1, E11, E2, E12, E3, E13, E4, E14] (V).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub electrode_amplitude_v: [f64; 8],
    /// Mean net vertical force of each primary pair, ΔF_k = F_k − F_1k (N).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub pair_force_n: [f64; 4],
    /// The command actually applied over this tick (V, trim included).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub u_applied_v: [f64; 4],
    /// `FLAG_*` bits (same meaning as in `SensorSample`).
    pub flags: u32,
}

/// The reference controller's internals. Published every tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("ControllerTelemetry")
)]
#[repr(C)]
pub struct ControllerTelemetry {
    pub seq: u64,
    pub t_ns: u64,
    /// Decoupled outputs after offset and feedthrough removal, [v_z, v_φ, v_θ, v_x, v_y] (V).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub v: [f64; 5],
    /// Feedthrough estimate removed from M·(ζ − ζ_trim), [z, φ, θ, x, y] (V).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub feedthrough_v: [f64; 5],
    /// Loop outputs [u_z, u_φ, u_θ] before the disturbance is added (V).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub loop_out_v: [f64; 3],
    /// References [r_z, r_φ, r_θ, r_x, r_y] (V).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub reference_v: [f64; 5],
    /// Injected disturbance [d_z, d_φ, d_θ] (V).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub disturbance_v: [f64; 3],
    /// The command sent, trim included (V).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub u_v: [f64; 4],
    /// The identification signal injected this sample, per channel of its point:
    /// [z, φ, θ, 0] or [u1, u2, u3, u4] (V). Absent in recordings made before it existed.
    #[serde(default, deserialize_with = "nullable_f64_array")]
    pub excitation_v: [f64; 4],
    /// Bit 0: a DAC channel saturated at ±10 V. Bit 1: the excitation is in a settle period.
    pub flags: u32,
    /// Where the excitation is injected: 0 none, 1 decoupled inputs, 2 DAC, 3 references.
    #[serde(default)]
    pub excitation_point: u32,
    /// Excitation block (experiment) index.
    #[serde(default)]
    pub excitation_block: u32,
    /// Samples per excitation period; 0 when no block is running.
    #[serde(default)]
    pub excitation_period: u32,
}

/// Plant timing and health, 10 Hz.
///
/// Every tick is either answered (a command with its seq arrived by the deadline) or missed:
/// `answered_commands + missed_commands = tick`. Among the answered, `rejected_commands`
/// were non-finite (the previous command was held) and `clamped_commands` exceeded ±10 V.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name("PlantStatus"))]
#[repr(C)]
// recordings made before a field existed read it as 0
#[serde(default)]
pub struct PlantStatus {
    /// Tick count so far.
    pub tick: u64,
    pub t_ns: u64,
    /// 0 sampled, 1 averaged, 2 carrier.
    pub engine: u32,
    /// 1 when the plant runs in lockstep.
    pub lockstep: u32,
    /// Ticks whose command (right seq) arrived by the deadline.
    pub answered_commands: u64,
    /// Ticks with no command by the deadline (previous command, or ū, held).
    pub missed_commands: u64,
    /// Commands that arrived after their tick's deadline (and were discarded).
    pub late_commands: u64,
    /// Answered commands with a non-finite value (previous command held).
    pub rejected_commands: u64,
    /// Answered commands with a value beyond ±10 V (clamped and applied).
    pub clamped_commands: u64,
    /// Answered commands dropped by a scheduled fault (command loss, controller kill).
    pub lost_commands: u64,
    /// Commands whose seq answers no tick yet published (discarded).
    pub stray_commands: u64,
    /// Integrations that ended after the next tick boundary.
    pub overruns: u64,
    /// Ticks skipped after overruns (skip policy) or run back to back (catch-up).
    pub skipped_ticks: u64,
    /// Round-trip ζ publish → u received, percentiles over the last status interval (ns);
    /// in the final status (flag `FLAG_END_OF_RUN`) over the whole run.
    pub rtt_p50_ns: u64,
    pub rtt_p99_ns: u64,
    pub rtt_p999_ns: u64,
    pub rtt_max_ns: u64,
    /// Wake-up lateness of the tick versus its absolute deadline (ns).
    pub lateness_p50_ns: u64,
    pub lateness_p99_ns: u64,
    pub lateness_max_ns: u64,
    /// Engine step cost over one tick (ns), p50 and max.
    pub step_p50_ns: u64,
    pub step_max_ns: u64,
    /// How early the plant wakes before each tick to cover its measured lateness (ns).
    pub wake_margin_ns: u64,
    /// Timing samples the statistics thread could not take (its queue was full).
    pub stats_dropped: u64,
    /// `FLAG_*` bits of the latest sample.
    pub flags: u32,
}

/// A fault or event announcement (fault injection, mode change, …). Published when it happens.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name("EventRecord"))]
#[repr(C)]
pub struct EventRecord {
    /// Running count of events from this publisher (0, 1, 2, …).
    pub seq: u64,
    /// Simulated time of the event since the run started (ns).
    pub t_ns: u64,
    /// What happened; the publisher defines and documents the codes.
    pub kind: u32,
    /// Which channel it concerns (electrode, loop, …), publisher-defined.
    pub channel: u32,
    /// Event parameters (units depend on `kind`).
    #[serde(deserialize_with = "nullable_f64_array")]
    pub value: [f64; 2],
}

/// Deserializes a fixed-size `f64` array in which `null` stands for a non-finite value
/// (serde_json writes NaN and ±∞ as `null`); `null` reads back as NaN.
pub fn nullable_f64_array<'de, D: Deserializer<'de>, const N: usize>(
    d: D,
) -> Result<[f64; N], D::Error> {
    let v: Vec<Option<f64>> = Vec::deserialize(d)?;
    if v.len() != N {
        let expected = format!("{N} numbers");
        return Err(serde::de::Error::invalid_length(
            v.len(),
            &expected.as_str(),
        ));
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(v) {
        *o = x.unwrap_or(f64::NAN);
    }
    Ok(out)
}

/// The recorder's progress: the last ζ seq it has written. In lockstep the plant waits for
/// it (`--wait-recorder`) so a recorder is never overrun.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("RecorderProgress")
)]
#[repr(C)]
pub struct RecorderProgress {
    /// Last ζ seq written.
    pub seq: u64,
    /// Messages written so far.
    pub messages: u64,
}
