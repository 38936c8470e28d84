//! Opt-in idle polling: hold `/dev/cpu_dma_latency` at 0 µs while the guard lives, as
//! cyclictest does. The kernel then keeps idle CPUs in the polling idle state instead of
//! halting them; on a VM a halt is an exit to the hypervisor, and a timer wake-up from it
//! comes late. The price is every idle CPU cycle: the CPUs never rest (docs/performance.md).
use std::io::Write;

/// The PM QoS device whose open file descriptor holds the latency request.
pub const DEVICE: &str = "/dev/cpu_dma_latency";

/// While alive, the system's CPU wake-up latency request is 0 µs.
#[derive(Debug)]
pub struct IdlePoll {
    _file: std::fs::File,
}

/// The request could not be made (one line, with the cause).
#[derive(Debug, thiserror::Error)]
#[error("cannot hold {DEVICE} at 0 µs for idle polling: {0} (it needs root or write access to the device)")]
pub struct IdlePollError(std::io::Error);

impl IdlePoll {
    /// Open the device and write the 0 µs request; it holds until the guard is dropped.
    pub fn hold() -> Result<Self, IdlePollError> {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open(DEVICE)
            .map_err(IdlePollError)?;
        f.write_all(&0i32.to_ne_bytes()).map_err(IdlePollError)?;
        Ok(IdlePoll { _file: f })
    }
}

/// Time all CPUs have spent so far in their polling idle state (`POLL`, state 0 of cpuidle)
/// and in all idle states together (µs), from sysfs; `None` without cpuidle.
pub fn idle_residency_us() -> Option<(u64, u64)> {
    let (mut poll, mut all) = (0u64, 0u64);
    let mut found = false;
    for cpu in std::fs::read_dir("/sys/devices/system/cpu").ok()?.flatten() {
        let name = cpu.file_name();
        let Some(rest) = name.to_str().and_then(|n| n.strip_prefix("cpu")) else {
            continue;
        };
        if rest.is_empty() || !rest.chars().all(|c| c.is_ascii_digit()) {
            continue;
        }
        let Ok(states) = std::fs::read_dir(cpu.path().join("cpuidle")) else {
            continue;
        };
        for st in states.flatten() {
            let read = |f: &str| std::fs::read_to_string(st.path().join(f)).ok();
            let Some(t) = read("time").and_then(|t| t.trim().parse::<u64>().ok()) else {
                continue;
            };
            found = true;
            all += t;
            if read("name").is_some_and(|n| n.trim() == "POLL") {
                poll += t;
            }
        }
    }
    found.then_some((poll, all))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_residency_counters_grow_and_polling_is_part_of_them() {
        if let Some((p0, a0)) = idle_residency_us() {
            std::thread::sleep(std::time::Duration::from_millis(50));
            let (p1, a1) = idle_residency_us().unwrap();
            assert!(p1 >= p0 && a1 >= a0 && p1 <= a1);
        }
    }
}
