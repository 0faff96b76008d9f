//! Telling a worker that is starved of CPU from one that is hung.
//!
//! A worker that misses its deadline and its heartbeats may be hung (deadlocked, looping), or
//! merely runnable and waiting for a core on a busy computer. Killing the second kind only adds
//! load: a restart costs an exec, a model load and page faults, and the replacement waits for the
//! same core. The kernel tells them apart: `/proc/<pid>/schedstat` holds the time the task ran
//! and the time it spent runnable but waiting for a CPU (`run_delay`), and `/proc/<pid>/stat`
//! whether it is runnable now. The kernel adds a wait to `run_delay` only when the wait ends
//! (the task gets a CPU), so a task still waiting shows it otherwise: runnable now, and hardly
//! any CPU time since the last look. Either way it was held off the CPU, not stuck.
//!
//! The files are opened once per process (at spawn) and read with `pread` into fixed buffers,
//! so a reading allocates nothing and costs two syscalls.

use std::fs::File;
use std::os::unix::fs::FileExt;

/// What the scheduler reported for a task at one moment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sample {
    /// Monotonic time of the reading, ns.
    pub at_ns: u64,
    /// Time spent on a CPU, ns.
    pub ran_ns: u64,
    /// Time spent runnable, waiting for a CPU, ns (waits that have ended).
    pub waited_ns: u64,
    /// Runnable now (`R`): on a CPU or waiting for one.
    pub runnable: bool,
}

/// The scheduler statistics of one process's main thread, which runs its loop and its beats.
#[derive(Debug)]
pub struct SchedStat {
    schedstat: File,
    stat: File,
}

impl SchedStat {
    /// Opened once, at spawn (allocates). `None` where the kernel has no schedstat
    /// (`CONFIG_SCHED_INFO` off) or the process is gone: the watchdog then judges by beats alone.
    pub fn open(pid: u32) -> Option<Self> {
        Some(Self {
            schedstat: File::open(format!("/proc/{pid}/schedstat")).ok()?,
            stat: File::open(format!("/proc/{pid}/stat")).ok()?,
        })
    }

    /// Read now: two `pread`s, no allocation. `None` once the process is gone.
    pub fn read(&self, at_ns: u64) -> Option<Sample> {
        let mut buf = [0u8; 96];
        let n = self.schedstat.read_at(&mut buf, 0).ok()?;
        let mut fields = buf[..n]
            .split(|b| b.is_ascii_whitespace())
            .filter(|f| !f.is_empty())
            .map(parse_u64);
        let ran_ns = fields.next()??;
        let waited_ns = fields.next()??;
        // `pid (comm) S …`: the command name (at most 16 bytes) may hold spaces and
        // parentheses, so the state is the byte after the last `)` in the head of the line.
        let mut head = [0u8; 96];
        let n = self.stat.read_at(&mut head, 0).ok()?;
        let end = head[..n].iter().rposition(|&b| b == b')')?;
        let runnable = head.get(end + 2).copied()? == b'R';
        Some(Sample {
            at_ns,
            ran_ns,
            waited_ns,
            runnable,
        })
    }
}

fn parse_u64(s: &[u8]) -> Option<u64> {
    if s.is_empty() || s.len() > 20 {
        return None;
    }
    s.iter().try_fold(0u64, |acc, &b| {
        b.is_ascii_digit()
            .then(|| acc.checked_mul(10)?.checked_add((b - b'0') as u64))
            .flatten()
    })
}

/// Whether the task was starved between two samples: it waited for a CPU for at least half the
/// time between them (waits that ended), or it is runnable now and ran less than a tenth of
/// that time (a wait still going on). A hung worker that sleeps (a deadlock, a blocked call)
/// waits for nothing; one that spins gets the CPU it asks for unless the machine is saturated.
pub fn starved(from: Sample, to: Sample) -> bool {
    let wall = to.at_ns.saturating_sub(from.at_ns);
    let waited = to.waited_ns.saturating_sub(from.waited_ns);
    let ran = to.ran_ns.saturating_sub(from.ran_ns);
    wall > 0 && (waited.saturating_mul(2) >= wall || (to.runnable && ran.saturating_mul(10) < wall))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::{Child, Command};
    use std::time::Duration;
    use vigil_interfaces::time::now_ns;

    fn over(child: &Child, ms: u64) -> (Sample, Sample) {
        let s = SchedStat::open(child.id()).expect("this kernel has /proc/<pid>/schedstat");
        let a = s.read(now_ns()).unwrap();
        std::thread::sleep(Duration::from_millis(ms));
        let b = s.read(now_ns()).unwrap();
        (a, b)
    }

    /// A shell spinning on CPU 0, at `SCHED_IDLE` (the lowest policy, allowed to anyone) if
    /// `idle`.
    fn spinner(idle: bool) -> Child {
        use std::os::unix::process::CommandExt;
        let mut cmd = Command::new("sh");
        cmd.args(["-c", "while :; do :; done"]);
        // SAFETY: only async-signal-safe calls between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                let mut set: libc::cpu_set_t = core::mem::zeroed();
                libc::CPU_SET(0, &mut set);
                if libc::sched_setaffinity(0, core::mem::size_of_val(&set), &set) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if idle {
                    let p = libc::sched_param { sched_priority: 0 };
                    if libc::sched_setscheduler(0, libc::SCHED_IDLE, &p) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                }
                Ok(())
            });
        }
        cmd.spawn().expect("spawning a spinner")
    }

    #[test]
    fn parses_the_kernels_line() {
        assert_eq!(parse_u64(b"848796"), Some(848796));
        assert_eq!(parse_u64(b"84x"), None);
        assert_eq!(parse_u64(b""), None);
        assert_eq!(parse_u64(b"99999999999999999999"), None);
    }

    #[test]
    fn a_sleeping_process_is_not_starved() {
        let mut c = Command::new("sleep").arg("30").spawn().unwrap();
        let (a, b) = over(&c, 200);
        assert!(!starved(a, b), "{a:?} → {b:?}");
        assert!(!b.runnable, "sleep is runnable: {b:?}");
        assert!(b.ran_ns - a.ran_ns < 10_000_000, "sleep ran: {a:?} → {b:?}");
        let _ = c.kill();
        let _ = c.wait();
    }

    #[test]
    fn a_process_held_off_its_core_is_starved() {
        // Two spinners on CPU 0, one at SCHED_IDLE: the normal one gets nearly all of the core
        // the idle one could have, which waits in the run queue nearly all the time.
        let mut busy = spinner(false);
        let mut idle = spinner(true);
        std::thread::sleep(Duration::from_millis(100)); // both exec'd and spinning
        let s_busy = SchedStat::open(busy.id()).unwrap();
        let s_idle = SchedStat::open(idle.id()).unwrap();
        let (b0, i0) = (
            s_busy.read(now_ns()).unwrap(),
            s_idle.read(now_ns()).unwrap(),
        );
        std::thread::sleep(Duration::from_millis(400));
        let (b1, i1) = (
            s_busy.read(now_ns()).unwrap(),
            s_idle.read(now_ns()).unwrap(),
        );
        for c in [&mut busy, &mut idle] {
            let _ = c.kill();
            let _ = c.wait();
        }
        assert!(starved(i0, i1), "SCHED_IDLE spinner: {i0:?} → {i1:?}");
        assert!(i1.runnable && b1.runnable);
        // Whether the normal one counts as starved depends on what else runs on CPU 0 (the
        // other tests, on CI): only that it ran far more is certain.
        assert!(
            b1.ran_ns - b0.ran_ns > 10 * (i1.ran_ns - i0.ran_ns),
            "the normal one ran: {b0:?} → {b1:?} vs {i0:?} → {i1:?}"
        );
    }

    #[test]
    fn a_gone_process_reads_none() {
        let mut c = Command::new("true").spawn().unwrap();
        let s = SchedStat::open(c.id());
        c.wait().unwrap();
        if let Some(s) = s {
            assert_eq!(s.read(now_ns()), None);
        }
    }
}
