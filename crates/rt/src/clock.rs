//! The periodic clock of the timing contract: absolute-deadline sleeps on CLOCK_MONOTONIC
//! (clock_nanosleep TIMER_ABSTIME) with a short spin tail, and best-effort real-time setup.
use std::time::Duration;

/// The time of a POSIX clock in nanoseconds.
fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the valid timespec we pass.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Monotonic time in nanoseconds.
pub fn now_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// Sleep until the absolute monotonic time `t_ns` (no-op if it has passed).
pub fn sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: a valid timespec, no remainder needed with TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            break;
        }
    }
}

/// CPU time consumed by the calling thread (ns).
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// How one [`wait_until_ns`] went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// How late the sleep woke after its requested time (ns); 0 when it did not sleep.
    pub sleep_late_ns: u64,
    /// How late the wait returned after `t_ns` (ns).
    pub late_ns: u64,
    /// Whether it slept at all (the wake-up time had not passed yet).
    pub slept: bool,
}

/// Sleep until `spin_ns` before `t_ns`, then spin until `t_ns`.
pub fn wait_until_ns(t_ns: u64, spin_ns: u64) -> Wake {
    let wake_at = t_ns.saturating_sub(spin_ns);
    let before = now_ns();
    let slept = before < wake_at;
    let mut sleep_late_ns = 0;
    if slept {
        sleep_until_ns(wake_at);
        sleep_late_ns = now_ns().saturating_sub(wake_at);
    }
    loop {
        let now = now_ns();
        if now >= t_ns {
            return Wake {
                sleep_late_ns,
                late_ns: now - t_ns,
                slept,
            };
        }
        std::hint::spin_loop();
    }
}

/// What the best-effort real-time setup obtained.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RtReport {
    pub sched_fifo: Option<i32>,
    pub mlockall: bool,
    pub cpu: Option<usize>,
    pub timer_slack_ns: Option<u64>,
    pub notes: Vec<String>,
}

impl std::fmt::Display for RtReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let fifo = self.sched_fifo.map_or("no (SCHED_OTHER)".to_string(), |p| {
            format!("yes (priority {p})")
        });
        let cpu = self.cpu.map_or("no".to_string(), |c| format!("CPU {c}"));
        let slack = self
            .timer_slack_ns
            .map_or("default".to_string(), |s| format!("{s} ns"));
        write!(
            f,
            "SCHED_FIFO {fifo}, mlockall {}, affinity {cpu}, timer slack {slack}",
            if self.mlockall { "yes" } else { "no" }
        )?;
        for n in &self.notes {
            write!(f, "; {n}")?;
        }
        Ok(())
    }
}

/// Options of the real-time setup.
#[derive(Debug, Clone, Copy, Default)]
pub struct RtRequest {
    /// SCHED_FIFO priority (1–99), if wanted.
    pub fifo_priority: Option<i32>,
    /// Pin to this CPU.
    pub cpu: Option<usize>,
    pub mlockall: bool,
}

/// CPUs a `cpu_set_t` can name (glibc's CPU_SETSIZE); `--cpu` beyond it is refused.
const CPU_SET_CAPACITY: usize = 8 * std::mem::size_of::<libc::cpu_set_t>();

/// Try each real-time measure; report what was obtained (never fails).
pub fn setup_realtime(req: RtRequest) -> RtReport {
    let mut rep = RtReport::default();
    // SAFETY: prctl(PR_SET_TIMERSLACK) takes an integer argument; no pointers.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0, 0, 0) } == 0 {
        rep.timer_slack_ns = Some(1);
    } else {
        rep.notes.push("timer slack unchanged".into());
    }
    if req.mlockall {
        // SAFETY: mlockall takes flags only.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            rep.mlockall = true;
        } else {
            rep.notes.push(format!(
                "mlockall refused ({})",
                std::io::Error::last_os_error()
            ));
        }
    }
    if let Some(cpu) = req.cpu.filter(|&c| c >= CPU_SET_CAPACITY) {
        rep.notes.push(format!(
            "affinity refused (CPU {cpu} is beyond the {CPU_SET_CAPACITY} CPUs a cpu_set_t holds)"
        ));
    } else if let Some(cpu) = req.cpu {
        // SAFETY: cpu_set_t is plain data (all zeros is the empty set); `cpu` is below its
        // capacity (checked above), so CPU_SET sets a bit inside it; sched_setaffinity reads
        // exactly size_of::<cpu_set_t>() bytes of `set`.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
                rep.cpu = Some(cpu);
            } else {
                rep.notes.push(format!(
                    "affinity refused ({})",
                    std::io::Error::last_os_error()
                ));
            }
        }
    }
    if let Some(prio) = req.fifo_priority {
        let param = libc::sched_param {
            sched_priority: prio,
        };
        // SAFETY: a valid sched_param for the calling thread.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            rep.sched_fifo = Some(prio);
        } else {
            rep.notes.push(format!(
                "SCHED_FIFO refused ({})",
                std::io::Error::last_os_error()
            ));
        }
    }
    rep
}

/// Duration in ns.
pub fn ns(d: Duration) -> u64 {
    d.as_nanos() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cpu_beyond_the_set_is_refused_not_a_panic() {
        let rep = setup_realtime(RtRequest {
            cpu: Some(CPU_SET_CAPACITY + 7),
            ..RtRequest::default()
        });
        assert_eq!(rep.cpu, None);
        assert!(
            rep.notes.iter().any(|n| n.contains("beyond the")),
            "{:?}",
            rep.notes
        );
    }
}
