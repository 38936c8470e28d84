//! The plant's timing statistics, kept off the tick (docs/design.md, "Timing contract").
//!
//! The tick thread only pushes three integers per tick into a preallocated lock-free ring
//! (rtrb, single producer, single consumer) and, at 10 Hz, a snapshot of its counters. A
//! statistics thread, at normal priority with its own iceoryx2 node, drains the ring into
//! the histograms, computes the percentiles and publishes `status`. If that thread falls
//! behind (a loaded machine), the ring fills and the samples it could not take are counted
//! in `stats_dropped`; the tick never waits for it.
use hdrhistogram::Histogram;
use levsim_ipc::services::{Ipc, IpcError, PlantConfig as PlantConfigTopic, Pub, Status};
use levsim_record::messages::PlantStatus;
use levsim_record::plant_config::PlantConfig;
use levsim_rt::latency::{histogram, Percentiles};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// "No value" for one field of a [`TickTiming`] (the plant core's).
pub use levsim_sim::policy::NONE;

/// What the tick measured (ns; [`NONE`] where it did not apply, e.g. no answer came).
#[derive(Debug, Clone, Copy)]
pub struct TickTiming {
    pub rtt_ns: u64,
    pub lateness_ns: u64,
    pub step_ns: u64,
}

enum Msg {
    Tick(TickTiming),
    /// Publish a status with these counters; percentiles over the interval since the last.
    Status(PlantStatus),
    /// The last status of the run: percentiles over the whole run.
    Final(PlantStatus),
}

/// The whole run's percentiles, returned when the statistics thread ends.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunTimings {
    pub rtt_us: Percentiles,
    pub lateness_us: Percentiles,
    pub step_us: Percentiles,
}

/// The tick thread's end of the statistics channel.
pub struct TickStats {
    tx: rtrb::Producer<Msg>,
    dropped: Arc<AtomicU64>,
    done: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Result<RunTimings, IpcError>>>,
}

/// Ring capacity: 1.6 s of ticks at 5 kHz.
const CAPACITY: usize = 8192;

/// How often the statistics thread drains the ring.
const POLL: Duration = Duration::from_millis(2);

impl TickStats {
    /// Starts the statistics thread, which publishes `status` of `instance`, and `config` on
    /// `plant_config` (once; it keeps delivering it to late subscribers). Call before the
    /// tick thread raises its own priority: the statistics thread keeps the default policy.
    pub fn start(instance: &str, config: Box<PlantConfig>) -> Result<Self, IpcError> {
        let (tx, rx) = rtrb::RingBuffer::new(CAPACITY);
        let dropped = Arc::new(AtomicU64::new(0));
        let done = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let inst = instance.to_string();
        let d = done.clone();
        let thread = std::thread::Builder::new()
            .name("levsim-stats".into())
            .spawn(move || -> Result<RunTimings, IpcError> {
                let ports = Ipc::new(&inst, "levsim-plant-status").and_then(|ipc| {
                    let status = ipc.publisher::<Status>()?;
                    let cfg = ipc.publisher::<PlantConfigTopic>()?;
                    cfg.send(&config)?;
                    Ok((ipc, (status, cfg)))
                });
                let (_ipc, (status, cfg)) = match ports {
                    Ok(p) => {
                        let _ = ready_tx.send(Ok(()));
                        p
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e.to_string()));
                        return Err(e);
                    }
                };
                consume(rx, &status, &cfg, &d)
            })
            .map_err(|e| IpcError::NodeList(format!("cannot start the statistics thread: {e}")))?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(IpcError::NodeList(format!("statistics thread: {e}")));
            }
            Err(_) => {
                let _ = thread.join();
                return Err(IpcError::NodeList("the statistics thread ended".into()));
            }
        }
        Ok(Self {
            tx,
            dropped,
            done,
            thread: Some(thread),
        })
    }

    /// Records one tick's timings (never blocks, never allocates).
    pub fn tick(&mut self, t: TickTiming) {
        if self.tx.push(Msg::Tick(t)).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Timing samples dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Asks for a `status` with these counters (the percentile fields are filled in).
    pub fn status(&mut self, s: PlantStatus) {
        if self.tx.push(Msg::Status(s)).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Publishes the final status and returns the whole run's percentiles.
    pub fn finish(mut self, s: PlantStatus) -> Result<RunTimings, IpcError> {
        // the ring may be full: wait for room (the run is over, blocking is fine now)
        let mut msg = Msg::Final(s);
        loop {
            match self.tx.push(msg) {
                Ok(()) => break,
                Err(rtrb::PushError::Full(m)) => {
                    msg = m;
                    std::thread::sleep(POLL);
                }
            }
        }
        self.join()
    }

    fn join(&mut self) -> Result<RunTimings, IpcError> {
        self.done.store(true, Ordering::Relaxed);
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(IpcError::NodeList("the statistics thread panicked".into())),
            None => Ok(RunTimings::default()),
        }
    }
}

impl Drop for TickStats {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.join();
        }
    }
}

/// Histograms of one kind of timing: the current status interval and the whole run.
struct Pair {
    interval: Histogram<u64>,
    run: Histogram<u64>,
}

impl Pair {
    fn new() -> Self {
        Self {
            interval: histogram(),
            run: histogram(),
        }
    }
    fn record(&mut self, v: u64) {
        if v != NONE {
            let v = v.max(1);
            let _ = self.interval.record(v);
            let _ = self.run.record(v);
        }
    }
    fn quantile(h: &Histogram<u64>, q: f64) -> u64 {
        if h.is_empty() {
            0
        } else {
            h.value_at_quantile(q)
        }
    }
}

fn fill(s: &mut PlantStatus, rtt: &Histogram<u64>, late: &Histogram<u64>, step: &Histogram<u64>) {
    let q = Pair::quantile;
    s.rtt_p50_ns = q(rtt, 0.5);
    s.rtt_p99_ns = q(rtt, 0.99);
    s.rtt_p999_ns = q(rtt, 0.999);
    s.rtt_max_ns = rtt.max();
    s.lateness_p50_ns = q(late, 0.5);
    s.lateness_p99_ns = q(late, 0.99);
    s.lateness_max_ns = late.max();
    s.step_p50_ns = q(step, 0.5);
    s.step_max_ns = step.max();
}

/// Polls between two deliveries of `plant_config` to subscribers that connected since.
const CONFIG_EVERY_POLLS: u32 = 25;

fn consume(
    mut rx: rtrb::Consumer<Msg>,
    status: &Pub<Status>,
    cfg: &Pub<PlantConfigTopic>,
    done: &AtomicBool,
) -> Result<RunTimings, IpcError> {
    let (mut rtt, mut late, mut step) = (Pair::new(), Pair::new(), Pair::new());
    let mut polls = 0u32;
    loop {
        polls += 1;
        if polls.is_multiple_of(CONFIG_EVERY_POLLS) {
            cfg.update_connections()?;
        }
        let mut idle = true;
        while let Ok(m) = rx.pop() {
            idle = false;
            match m {
                Msg::Tick(t) => {
                    rtt.record(t.rtt_ns);
                    late.record(t.lateness_ns);
                    step.record(t.step_ns);
                }
                Msg::Status(mut s) => {
                    fill(&mut s, &rtt.interval, &late.interval, &step.interval);
                    status.send(&s)?;
                    for p in [&mut rtt, &mut late, &mut step] {
                        p.interval.reset();
                    }
                }
                Msg::Final(mut s) => {
                    fill(&mut s, &rtt.run, &late.run, &step.run);
                    cfg.update_connections()?;
                    status.send(&s)?;
                    return Ok(RunTimings {
                        rtt_us: Percentiles::of(&rtt.run),
                        lateness_us: Percentiles::of(&late.run),
                        step_us: Percentiles::of(&step.run),
                    });
                }
            }
        }
        if idle && done.load(Ordering::Relaxed) && rx.is_empty() {
            // dropped without a final status (the run failed)
            return Ok(RunTimings {
                rtt_us: Percentiles::of(&rtt.run),
                lateness_us: Percentiles::of(&late.run),
                step_us: Percentiles::of(&step.run),
            });
        }
        if idle {
            std::thread::sleep(POLL);
        }
    }
}
