//! A worker's exit or stop as a wake-up. The supervisor waits in iceoryx2's socket listener
//! (`SO_RCVTIMEO`), which a handled signal interrupts whatever `SA_RESTART` says; with a
//! `SIGCHLD` handler a wait for a dead worker's output ends when the kernel reports the exit,
//! not at the deadline, and the standby is promoted within the same tick. `SA_RESTART` keeps
//! every other call the supervisor makes (files, pipes, spawns) from seeing `EINTR`.
//!
//! A signal that arrives between the check of [`pending`] and the start of a wait does not
//! interrupt it: that wait ends at its slice (≤ 50 ms), as without the handler.

use std::sync::atomic::{AtomicBool, Ordering};

static PENDING: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigchld(_: libc::c_int) {
    PENDING.store(true, Ordering::SeqCst);
}

/// Install the handler (process-wide; children keep their own dispositions: a handler is
/// reset to the default across `exec`).
pub fn install() -> std::io::Result<()> {
    // SAFETY: a zeroed sigaction is valid; the handler only stores to an atomic, which is
    // async-signal-safe.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_sigchld as *const () as usize;
        sa.sa_flags = libc::SA_RESTART;
        libc::sigemptyset(&mut sa.sa_mask);
        if libc::sigaction(libc::SIGCHLD, &sa, std::ptr::null_mut()) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Whether a child exited, stopped or continued since the last [`take`].
#[inline]
pub fn pending() -> bool {
    PENDING.load(Ordering::SeqCst)
}

/// [`pending`], cleared.
#[inline]
pub fn take() -> bool {
    PENDING.swap(false, Ordering::SeqCst)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    #[test]
    fn a_child_exit_sets_the_flag_and_is_still_reaped() {
        install().unwrap();
        take();
        let mut c = std::process::Command::new("sh")
            .args(["-c", "sleep 0.05"])
            .spawn()
            .unwrap();
        let until = Instant::now() + Duration::from_secs(10);
        while !pending() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(take(), "no SIGCHLD seen within 10 s");
        assert!(!pending());
        // The handler does not reap: the exit status is still there for the supervisor.
        assert!(c.wait().unwrap().success());
    }
}
