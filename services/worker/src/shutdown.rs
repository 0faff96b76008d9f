//! Clean shutdown: an `AtomicBool` set from `ctrlc` (SIGINT, SIGTERM, SIGHUP with the
//! `termination` feature). iceoryx2's own signal handling is disabled on every node (see
//! `vigil_interfaces::ipc::Ipc::node`), so this is the only handler.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A process-wide shutdown request flag.
#[derive(Debug, Clone)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    /// Install the signal handler (once per process) and return the flag.
    pub fn install() -> Self {
        static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
        let flag = FLAG
            .get_or_init(|| {
                let f = Arc::new(AtomicBool::new(false));
                let g = f.clone();
                if let Err(e) = ctrlc::set_handler(move || g.store(true, Ordering::SeqCst)) {
                    tracing::warn!("could not install the signal handler: {e}");
                }
                f
            })
            .clone();
        Self(flag)
    }

    /// A flag not tied to signals (tests, in-process tools).
    pub fn manual() -> Self {
        Self(Arc::new(AtomicBool::new(false)))
    }

    /// Whether shutdown was requested.
    #[inline]
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Request shutdown.
    pub fn request(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
}

/// Ask the kernel to send SIGTERM to this process when its parent dies, so a worker never
/// outlives a crashed supervisor. Call first thing in a worker's `main`.
pub fn die_with_parent() {
    // SAFETY: prctl with PR_SET_PDEATHSIG and a valid signal number has no memory effects.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
    }
    // If the parent is already gone (we were re-parented to init), leave now.
    // SAFETY: getppid has no preconditions.
    if unsafe { libc::getppid() } == 1 {
        tracing::warn!("parent already gone; exiting");
        std::process::exit(0);
    }
}
