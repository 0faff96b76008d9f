//! Warm standby: a worker started with [`STANDBY_ENV`] loads its model and opens its ports,
//! then heartbeats as `Standby` and publishes nothing until the supervisor promotes it with
//! [`PROMOTE_SIGNAL`]. Promotion is a signal, not a message: it needs no port of its own, it
//! reaches a standby blocked in a wait, and nothing but the parent (or root) can send it.

use std::sync::atomic::{AtomicBool, Ordering};

/// Set to `1` in a worker's environment to start it as a standby.
pub const STANDBY_ENV: &str = "VIGIL_STANDBY";

/// The signal that promotes a standby. Its default action ends the process, so the supervisor
/// sends it only to a standby that has beaten as `Standby` (installed after the handler).
pub const PROMOTE_SIGNAL: libc::c_int = libc::SIGUSR1;

static PROMOTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_promote(_: libc::c_int) {
    PROMOTED.store(true, Ordering::SeqCst);
}

/// Whether this process was started as a standby.
pub fn is_standby() -> bool {
    std::env::var_os(STANDBY_ENV).is_some_and(|v| v == "1")
}

/// Install the promotion handler (without `SA_RESTART`: a wait in progress returns early).
pub fn install() -> std::io::Result<()> {
    // SAFETY: a zeroed sigaction is valid; the handler only stores to an atomic, which is
    // async-signal-safe.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_promote as *const () as usize;
        libc::sigemptyset(&mut sa.sa_mask);
        if libc::sigaction(PROMOTE_SIGNAL, &sa, std::ptr::null_mut()) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Whether the promotion signal arrived.
#[inline]
pub fn promoted() -> bool {
    PROMOTED.load(Ordering::SeqCst)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_signal_sets_the_flag_and_does_not_end_the_process() {
        install().unwrap();
        assert!(!promoted());
        // SAFETY: signalling this process with a handled signal.
        assert_eq!(unsafe { libc::raise(PROMOTE_SIGNAL) }, 0);
        assert!(promoted());
    }
}
