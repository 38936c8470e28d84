//! The processes `levsim run` starts: each one's stderr is relayed line by line (its last
//! line kept, so a failure can be named by its cause), a failure anywhere stops the rest,
//! and none is ever left behind (SIGINT, then SIGKILL after a grace period) — not even when
//! the launcher itself is killed: each child asks the kernel for SIGTERM when its parent dies.
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use levsim_runtime::plant_types::EXIT_LEVITATION_LOST;
use levsim_runtime::verdict::EXIT_INTERRUPTED;

/// How long a child may take to finish after SIGINT before it is killed.
pub const GRACE: Duration = Duration::from_secs(3);

/// One child process and the last line it wrote to stderr.
pub struct Kid {
    pub name: &'static str,
    pub child: Child,
    /// The last line, and the last line that began with "error" (clap's cause line).
    last_line: Arc<Mutex<(String, String)>>,
    relay: Option<std::thread::JoinHandle<()>>,
    pub status: Option<ExitStatus>,
}

impl Kid {
    /// Spawns `cmd` with its stderr relayed to ours (unless `quiet`) and its last line kept;
    /// the child gets SIGTERM (its clean stop) if the launcher dies first. The kernel sends
    /// it when the *thread* that forked ends, so kids are spawned from the launcher's main
    /// thread, which lives until the run is over.
    pub fn spawn(name: &'static str, cmd: &mut Command, quiet: bool) -> std::io::Result<Self> {
        use std::os::unix::process::CommandExt;
        let parent = std::process::id() as libc::pid_t;
        // SAFETY: between fork and exec the closure calls only async-signal-safe functions
        // (prctl, getppid) and allocates nothing.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // the launcher may have died before the prctl, and then no signal comes
                if libc::getppid() != parent {
                    return Err(std::io::Error::other("levsim run ended while starting it"));
                }
                Ok(())
            });
        }
        let mut child = cmd.stdin(Stdio::null()).stderr(Stdio::piped()).spawn()?;
        let last_line = Arc::new(Mutex::new((String::new(), String::new())));
        let relay = child.stderr.take().map(|err| {
            let keep = last_line.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(err).lines() {
                    let Ok(line) = line else { break };
                    if !quiet {
                        let _ = writeln!(std::io::stderr(), "{line}");
                    }
                    if !line.trim().is_empty() {
                        let mut k = keep.lock().unwrap_or_else(|e| e.into_inner());
                        if line.starts_with("error") {
                            k.1 = line.clone();
                        }
                        k.0 = line;
                    }
                }
            })
        });
        Ok(Self {
            name,
            child,
            last_line,
            relay,
            status: None,
        })
    }

    /// It exited unsuccessfully. A plant that ends its run with the disk lost (exit code
    /// [`EXIT_LEVITATION_LOST`]) did not fail: the launcher judges the loss itself, from the
    /// `events` topic.
    pub fn has_failed(&self) -> bool {
        let disk_lost =
            |s: ExitStatus| self.name == "plant" && s.code() == Some(EXIT_LEVITATION_LOST);
        self.status.is_some_and(|s| !s.success() && !disk_lost(s))
    }

    /// It exited with [`EXIT_INTERRUPTED`]: it was stopped, or (controller, recorder) its
    /// plant's run was.
    pub fn was_interrupted(&self) -> bool {
        self.status.and_then(|s| s.code()) == Some(EXIT_INTERRUPTED)
    }

    /// The exit status, if it has exited (reaped once).
    pub fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    /// The line of stderr that names its failure: the last one beginning with "error" (a
    /// command-line error), else the last non-empty one.
    pub fn last_line(&mut self) -> String {
        if self.status.is_some() {
            if let Some(t) = self.relay.take() {
                let _ = t.join();
            }
        }
        let k = self.last_line.lock().unwrap_or_else(|e| e.into_inner());
        if k.1.is_empty() {
            k.0.clone()
        } else {
            k.1.clone()
        }
    }

    /// "the plant failed (exit status 1): <its last line>".
    pub fn failure(&mut self) -> String {
        let status = self
            .status
            .map_or("still running".into(), |s| s.to_string());
        let line = self.last_line();
        if line.is_empty() {
            format!("the {} failed ({status})", self.name)
        } else {
            format!("the {} failed ({status}): {line}", self.name)
        }
    }

    pub fn signal(&self, sig: i32) {
        if self.status.is_none() {
            // SAFETY: kill(2) on the pid of a child we spawned and have not reaped.
            unsafe { libc::kill(self.child.id() as i32, sig) };
        }
    }

    /// Waits up to `timeout` for the child to exit, then reaps it with its resource usage:
    /// the exit status and the CPU seconds (user + system) it used. Past the timeout it is
    /// killed first. `None` if it was reaped already (no usage left to read).
    pub fn reap_with_cpu(&mut self, timeout: Duration) -> Option<(ExitStatus, f64)> {
        use std::os::unix::process::ExitStatusExt;
        if self.status.is_some() {
            return None;
        }
        let pid = self.child.id() as i32;
        let mut end = Instant::now() + timeout;
        let mut killed = false;
        loop {
            let mut status = 0;
            // SAFETY: rusage is plain data (all zeros is valid); wait4 on the pid of a child
            // we spawned and have not reaped, with valid pointers to a status word and to
            // that rusage, and WNOHANG so it never blocks.
            let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
            let r = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut ru) };
            if r == pid {
                let st = ExitStatus::from_raw(status);
                self.status = Some(st);
                let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
                return Some((st, t(ru.ru_utime) + t(ru.ru_stime)));
            }
            if r != 0 {
                return None;
            }
            if Instant::now() >= end {
                if killed {
                    return None;
                }
                let _ = self.child.kill();
                killed = true;
                end = Instant::now() + GRACE;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// SIGKILL and reap.
    pub fn kill(&mut self) {
        if self.poll().is_none() {
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
    }
}

/// All children of one run; dropping it stops and reaps every one.
#[derive(Default)]
pub struct Kids(pub Vec<Kid>);

impl Kids {
    pub fn get(&mut self, name: &str) -> Option<&mut Kid> {
        self.0.iter_mut().find(|k| k.name == name)
    }

    /// Removes the child `name` (e.g. a controller killed by a fault).
    pub fn take(&mut self, name: &str) -> Option<Kid> {
        let i = self.0.iter().position(|k| k.name == name)?;
        Some(self.0.remove(i))
    }

    /// The first child that exited unsuccessfully.
    pub fn failed(&mut self) -> Option<&mut Kid> {
        for k in &mut self.0 {
            k.poll();
        }
        self.0.iter_mut().find(|k| k.has_failed())
    }

    pub fn all_exited(&mut self) -> bool {
        self.0.iter_mut().all(|k| k.poll().is_some())
    }

    /// SIGINT to everyone still running.
    pub fn interrupt(&self) {
        for k in &self.0 {
            k.signal(libc::SIGINT);
        }
    }

    /// SIGINT, wait up to `grace` for them to finish, SIGKILL the rest.
    pub fn stop_all(&mut self, grace: Duration) {
        self.interrupt();
        let end = Instant::now() + grace;
        while !self.all_exited() && Instant::now() < end {
            std::thread::sleep(Duration::from_millis(10));
        }
        for k in &mut self.0 {
            k.kill();
        }
    }

    /// Waits up to `grace` for every child to exit by itself; SIGINT, then SIGKILL, after.
    pub fn finish(&mut self, grace: Duration) {
        let end = Instant::now() + grace;
        while !self.all_exited() && Instant::now() < end {
            std::thread::sleep(Duration::from_millis(10));
        }
        self.stop_all(grace);
    }
}

impl Drop for Kids {
    fn drop(&mut self) {
        self.stop_all(GRACE);
    }
}
