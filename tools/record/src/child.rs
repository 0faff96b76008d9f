//! `vigil run --record` / `--foxglove`: the recorder as a child process of the stack's supervisor. It is
//! started first and waited for (it prints [`READY_LINE`] once subscribed), so the stack's first
//! tick is recorded; it gets SIGINT when the stack stops and SIGTERM if the stack dies, and
//! finishes its file either way. Nothing waits for it in between: if it fails, the stack drives
//! on and its exit is reported at the end.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

use crate::cli::READY_LINE;

/// How long the recorder may take to subscribe.
const READY_TIMEOUT: Duration = Duration::from_secs(20);

/// A running recorder.
pub struct RecorderChild {
    child: Child,
}

impl RecorderChild {
    /// Start `exe record [FILE] [--foxglove PORT]` with the stack's `config_args` and wait until
    /// it is subscribed.
    pub fn start(
        exe: &Path,
        config_args: &[String],
        file: Option<&Path>,
        foxglove: Option<u16>,
    ) -> Result<Self> {
        let mut cmd = Command::new(exe);
        cmd.arg("record").args(config_args);
        if let Some(p) = foxglove {
            cmd.arg("--foxglove").arg(p.to_string());
        }
        if let Some(f) = file {
            cmd.arg(f);
        }
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .spawn()
            .context("starting the recorder (vigil record)")?;
        let out = child.stdout.take().context("the recorder's stdout")?;
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut lines = BufReader::new(out).lines();
            let ready = lines.any(|l| l.is_ok_and(|l| l.trim() == READY_LINE));
            let _ = tx.send(ready);
            // Keep reading so the recorder never blocks on a full pipe.
            for _ in lines {}
        });
        let until = Instant::now() + READY_TIMEOUT;
        loop {
            match rx.recv_timeout(Duration::from_millis(50)) {
                Ok(true) => return Ok(Self { child }),
                Ok(false) | Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                    let status = child.wait().ok();
                    bail!("the recorder exited before it was ready ({status:?}); see its log above")
                }
                Err(_) if Instant::now() > until => {
                    let _ = child.kill();
                    let _ = child.wait();
                    bail!("the recorder was not ready within {READY_TIMEOUT:?}")
                }
                Err(_) => {}
            }
        }
    }

    /// The recorder's pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGINT, then wait up to 10 s for it to finish its file (SIGKILL after).
    pub fn stop(mut self) {
        if let Ok(Some(s)) = self.child.try_wait() {
            if !s.success() {
                tracing::error!("the recorder had stopped during the run ({s}); see its log");
            }
            return;
        }
        // SAFETY: signalling our own child, which has not been reaped (try_wait said so).
        unsafe { libc::kill(self.child.id() as i32, libc::SIGINT) };
        let until = Instant::now() + Duration::from_secs(10);
        loop {
            match self.child.try_wait() {
                Ok(Some(s)) if !s.success() => {
                    tracing::error!("the recorder exited with {s}");
                    return;
                }
                Ok(Some(_)) => return,
                Ok(None) if Instant::now() < until => std::thread::sleep(Duration::from_millis(20)),
                _ => {
                    tracing::error!("the recorder did not finish within 10 s; killed");
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    return;
                }
            }
        }
    }
}
