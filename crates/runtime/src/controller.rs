//! The controller process: answer every ζ with exactly one u, publish telemetry, notice a
//! silent plant (watchdog).
use levsim_control::controller::{Controller as Law, Telemetry};
use levsim_ipc::services::{Controller, Ipc, IpcError, Pub, Sub, Zeta, U};
use levsim_record::messages::{
    ActuatorCommand, ControllerTelemetry, SensorSample, FLAG_END_OF_RUN, FLAG_INTERRUPTED,
    FLAG_LOCKSTEP,
};
use levsim_rt::clock::now_ns;
use levsim_rt::wake::{WakeMode, WakeReport};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Options of the controller loop.
#[derive(Debug, Clone)]
pub struct ControllerOptions {
    pub instance: String,
    /// Stop after answering a sample flagged end-of-run.
    pub exit_on_end: bool,
    /// Report a silent plant after this long without ζ (s).
    pub watchdog_s: f64,
    /// How early before the expected sample the controller wakes: tuned to its measured
    /// wake-up lateness within a CPU budget, or a fixed spin.
    pub wake: WakeMode,
    /// SCHED_FIFO priority to ask for (best effort).
    pub fifo_priority: Option<i32>,
    /// Sample period (s), for the wake-up schedule.
    pub ts: f64,
    pub quiet: bool,
}

impl Default for ControllerOptions {
    fn default() -> Self {
        Self {
            instance: "levsim".into(),
            exit_on_end: true,
            watchdog_s: 1.0,
            wake: WakeMode::default(),
            fifo_priority: None,
            ts: 200e-6,
            quiet: false,
        }
    }
}

/// The end-of-run summary of the controller.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ControllerSummary {
    /// Samples answered (each stepped the controller once).
    pub answered: u64,
    /// Re-sent samples (same seq again) answered with the same command, not stepped.
    pub repeated: u64,
    /// Runs started (a seq that does not increase starts a new run; the state is reset).
    pub runs: u64,
    pub seq_gaps: u64,
    pub watchdog_trips: u64,
    pub saturated: u64,
    /// UDP transport: malformed datagrams, and datagrams from a source other than the bridge.
    pub malformed: u64,
    pub foreign: u64,
    /// Samples not used though authentic: with a UDP key, of another session or with a
    /// lower seq (replays); over iceoryx2, from a publisher other than the plant's.
    pub stale: u64,
    /// The adaptive wake-up at the end (iceoryx2 transport, real time).
    pub wake: Option<WakeReport>,
    /// What the real-time setup obtained.
    pub realtime: String,
    /// The plant's last run ended early (its end-of-run marker carried `FLAG_INTERRUPTED`).
    pub plant_interrupted: bool,
}

/// Where commands go: the `u` service (or, for the bridge, somewhere else).
pub trait CommandSink {
    fn send(&mut self, cmd: &ActuatorCommand) -> Result<(), IpcError>;
}

impl CommandSink for Pub<U> {
    fn send(&mut self, cmd: &ActuatorCommand) -> Result<(), IpcError> {
        Pub::send(self, cmd).map(|_| ())
    }
}

/// Where samples come from: the `zeta` service (or, for `--udp`, a socket).
pub trait SampleSource {
    /// The next ζ, waiting at most about `block` (after the schedule hint `expect_ns`, the
    /// monotonic time the next sample is expected, and a spin of `spin_ns`). `None`: nothing
    /// arrived in time.
    fn next(
        &mut self,
        expect_ns: Option<u64>,
        spin_ns: u64,
        block: Duration,
    ) -> Result<Option<Picked>, IpcError>;
    /// Where the samples come from, for messages.
    fn describe(&self) -> String;
    /// Datagrams dropped so far: (malformed, from a foreign source); none for iceoryx2.
    fn dropped(&self) -> (u64, u64) {
        (0, 0)
    }
    /// Samples that were authentic but stale (a replay, another session), not used.
    fn stale(&self) -> u64 {
        0
    }
}

impl SampleSource for Sub<Zeta> {
    fn stale(&self) -> u64 {
        self.refused()
    }
    fn next(
        &mut self,
        expect_ns: Option<u64>,
        spin_ns: u64,
        block: Duration,
    ) -> Result<Option<Picked>, IpcError> {
        next_sample(self, expect_ns, spin_ns, block)
    }
    fn describe(&self) -> String {
        self.service().to_string()
    }
}

/// How a sample was picked up, which tells how well its arrival time is known.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// It was already waiting: it arrived at some unknown earlier time.
    Waiting,
    /// It arrived while spinning: the arrival time is known to within the spin loop.
    Spun,
    /// It arrived after blocking on the event: known to within the wake-up latency.
    Blocked,
}

/// A sample picked up by a [`SampleSource`].
#[derive(Debug, Clone, Copy)]
pub struct Picked {
    pub sample: SensorSample,
    pub how: Arrival,
    /// How late the sleep before it woke (ns), when it slept to a predicted arrival.
    pub sleep_late_ns: Option<u64>,
}

/// Spin this long past the predicted arrival before blocking on the event (ns).
const SPIN_PAST_EXPECTED_NS: u64 = 10_000;

/// Wait for the next ζ: sleep until `margin_ns` before it is expected, spin until a little
/// after, then block on the event.
pub fn next_sample(
    sub: &Sub<Zeta>,
    expect_ns: Option<u64>,
    margin_ns: u64,
    block: Duration,
) -> Result<Option<Picked>, IpcError> {
    let picked = |sample, how, sleep_late_ns| {
        Some(Picked {
            sample,
            how,
            sleep_late_ns,
        })
    };
    if let Some(s) = sub.try_recv()? {
        return Ok(picked(s, Arrival::Waiting, None));
    }
    let mut late = None;
    let mut spin_end = now_ns() + 2 * SPIN_PAST_EXPECTED_NS;
    if let Some(t) = expect_ns {
        let wake_at = t.saturating_sub(margin_ns);
        if wake_at > now_ns() {
            levsim_rt::clock::sleep_until_ns(wake_at);
            late = Some(now_ns().saturating_sub(wake_at));
        }
        if let Some(s) = sub.try_recv()? {
            return Ok(picked(s, Arrival::Waiting, late));
        }
        spin_end = t + SPIN_PAST_EXPECTED_NS;
    }
    while now_ns() < spin_end {
        if let Some(s) = sub.try_recv()? {
            return Ok(picked(s, Arrival::Spun, late));
        }
        std::hint::spin_loop();
    }
    sub.wait(block)?;
    Ok(sub
        .try_recv()?
        .and_then(|s| picked(s, Arrival::Blocked, late)))
}

/// Where on the wall clock the plant publishes sample k: offset + k·ts, with the offset the
/// earliest arrival seen (a late wake-up must not push the next wake-up later), re-anchored
/// when the plant's grid moves (an overrun skips slots).
#[derive(Debug, Clone, Copy, Default)]
pub struct PublishSchedule {
    offset_ns: Option<i128>,
    late_in_a_row: u32,
}

impl PublishSchedule {
    /// Arrivals this much after the prediction count as "late".
    const LATE_NS: i128 = 30_000;

    /// Probe step when samples are found already waiting (the prediction is late).
    const PROBE_NS: i128 = 10_000;

    pub fn observe(&mut self, seq: u64, arrival_ns: u64, ts_ns: u64, how: Arrival) {
        let off = arrival_ns as i128 - seq as i128 * ts_ns as i128;
        match (self.offset_ns, how) {
            (None, _) => self.offset_ns = Some(off),
            // the sample was waiting: it came earlier than predicted, probe earlier
            (Some(o), Arrival::Waiting) => self.offset_ns = Some(o.min(off) - Self::PROBE_NS),
            // caught while spinning: an accurate measurement
            (Some(_), Arrival::Spun) => {
                self.offset_ns = Some(off);
                self.late_in_a_row = 0;
            }
            (Some(o), Arrival::Blocked) => self.blocked(o, off),
        }
    }

    /// Caught after blocking: only trusted when it keeps being late (the plant's grid moved).
    fn blocked(&mut self, o: i128, off: i128) {
        if off < o {
            self.offset_ns = Some(off);
            self.late_in_a_row = 0;
        } else if off - o > Self::LATE_NS {
            self.late_in_a_row += 1;
            if self.late_in_a_row >= 3 {
                self.offset_ns = Some(off);
                self.late_in_a_row = 0;
            }
        } else {
            self.late_in_a_row = 0;
        }
    }

    /// The predicted arrival of sample `seq` (monotonic ns).
    pub fn expected_ns(&self, seq: u64, ts_ns: u64) -> Option<u64> {
        self.offset_ns
            .map(|o| (o + seq as i128 * ts_ns as i128).max(0) as u64)
    }
}

/// Run the reference controller against an instance.
pub fn run_controller(
    opts: &ControllerOptions,
    ctrl: &mut Law,
    stop: &AtomicBool,
) -> Result<ControllerSummary, IpcError> {
    let ipc = Ipc::new(&opts.instance, "levsim-controller")?;
    // the command port first: whoever sees this ζ subscriber can count on its answers
    let mut u = ipc.publisher::<U>()?;
    let telemetry: Pub<Controller> = ipc.publisher::<Controller>()?;
    // only the plant's ζ: a second publisher's samples are refused and counted (`stale`)
    let mut zeta = ipc.subscriber::<Zeta>()?.from_one_publisher(|s| s.seq == 0);
    serve(opts, ctrl, &mut zeta, &mut u, Some(&telemetry), stop)
}

/// The loop itself, generic over where samples come from and where commands go.
///
/// Each new seq steps the controller once and is answered once. A sample with the seq
/// just answered again (a bridge re-sending a datagram it thinks was lost) is answered
/// with the same command, without stepping. A seq that does not increase otherwise (a new
/// run) resets the controller to its initial state.
pub fn serve(
    opts: &ControllerOptions,
    ctrl: &mut Law,
    zeta: &mut dyn SampleSource,
    sink: &mut dyn CommandSink,
    telemetry: Option<&Pub<Controller>>,
    stop: &AtomicBool,
) -> Result<ControllerSummary, IpcError> {
    let say = |m: String| {
        if !opts.quiet {
            eprintln!("levsim-controller: {m}");
        }
    };
    let rt = levsim_rt::clock::setup_realtime(levsim_rt::clock::RtRequest {
        fifo_priority: opts.fifo_priority,
        mlockall: true,
        ..Default::default()
    });
    say(format!("real-time setup: {rt}"));
    say(format!("waiting for the plant on {}", zeta.describe()));
    let fresh = ctrl.clone();
    let mut sum = ControllerSummary {
        realtime: rt.to_string(),
        ..ControllerSummary::default()
    };
    let ts_ns = (opts.ts * 1e9) as u64;
    let mut tuner = opts.wake.tuner(ts_ns);
    let mut last: Option<ActuatorCommand> = None;
    let mut last_arrival = 0u64;
    let mut silent = false;
    let mut lockstep_like = false;
    let mut schedule = PublishSchedule::default();
    while !stop.load(Ordering::Relaxed) {
        let expect = (!lockstep_like && !silent)
            .then(|| last.and_then(|c| schedule.expected_ns(c.seq + 1, ts_ns)))
            .flatten();
        let Some(p) = zeta.next(expect, tuner.margin_ns(), Duration::from_millis(50))? else {
            if last.is_some()
                && !silent
                && now_ns().saturating_sub(last_arrival) > (opts.watchdog_s * 1e9) as u64
            {
                silent = true;
                sum.watchdog_trips += 1;
                say(format!(
                    "watchdog: no ζ from the plant for {:.1} s (plant stopped or dead?)",
                    opts.watchdog_s
                ));
            }
            continue;
        };
        let s = p.sample;
        let now = now_ns();
        if let Some(l) = p.sleep_late_ns {
            tuner.observe(l);
        }
        if silent {
            say(format!("plant is back (ζ seq {})", s.seq));
            silent = false;
        }
        last_arrival = now;
        lockstep_like = s.flags & FLAG_LOCKSTEP != 0;
        if s.flags & FLAG_INTERRUPTED != 0 {
            // the plant's end-of-run marker after an interrupted run: nothing to answer
            sum.plant_interrupted = true;
            say(format!(
                "the plant was interrupted at t = {:.4} s: end of run after {} samples",
                s.t_ns as f64 * 1e-9,
                sum.answered
            ));
            if opts.exit_on_end {
                break;
            }
            continue;
        }
        match last {
            // the same sample again: the same answer, the controller not stepped twice
            Some(prev) if s.seq == prev.seq => {
                sink.send(&prev)?;
                sum.repeated += 1;
                continue;
            }
            Some(prev) if s.seq < prev.seq => {
                *ctrl = fresh.clone();
                schedule = PublishSchedule::default();
                sum.runs += 1;
            }
            Some(prev) if s.seq != prev.seq + 1 => sum.seq_gaps += 1,
            None => sum.runs += 1,
            Some(_) => {}
        }
        schedule.observe(s.seq, now, ts_ns, p.how);
        let (u, tel) = ctrl.step(s.seq, &s.zeta);
        let cmd = ActuatorCommand { seq: s.seq, u };
        sink.send(&cmd)?;
        last = Some(cmd);
        if let Some(t) = telemetry {
            t.send(&telemetry_payload(s.seq, s.t_ns, &tel))?;
        }
        if tel.flags != 0 {
            sum.saturated += 1;
        }
        sum.answered += 1;
        if opts.exit_on_end && s.flags & FLAG_END_OF_RUN != 0 {
            say(format!("end of run after {} samples", sum.answered));
            break;
        }
    }
    sum.wake = (!lockstep_like).then(|| tuner.report());
    (sum.malformed, sum.foreign) = zeta.dropped();
    sum.stale = zeta.stale();
    Ok(sum)
}

/// The `controller` payload of one step: the controller's telemetry with the seq and time of
/// the ζ it answers.
pub fn telemetry_payload(seq: u64, t_ns: u64, t: &Telemetry) -> ControllerTelemetry {
    ControllerTelemetry {
        seq,
        t_ns,
        v: t.v,
        feedthrough_v: t.feedthrough_v,
        loop_out_v: t.loop_out_v,
        reference_v: t.reference_v,
        disturbance_v: t.disturbance_v,
        u_v: t.u_v,
        excitation_v: t.excitation_v,
        flags: t.flags,
        excitation_point: t.excitation_point,
        excitation_block: t.excitation_block,
        excitation_period: t.excitation_period,
    }
}
