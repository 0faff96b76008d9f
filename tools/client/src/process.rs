//! A `vigil run` child process, started with a builder in the style of iceoryx2's
//! (`StackProcess::builder(exe).config(..).set(..).prefix(..).report(..).stderr(..).spawn()`),
//! stopped with SIGINT (SIGKILL after a grace period) when dropped.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use vigil_interfaces::report::RunReport;

use crate::ClientError;
use crate::client::StackClient;

/// How long [`StackBuilder::spawn_ready`] waits for a stack to report `Running`.
pub const READY_TIMEOUT: Duration = Duration::from_secs(60);

/// Where a tool's configuration came from, so that the stacks it starts get the same one.
#[derive(Debug, Clone)]
pub struct ConfigSource {
    pub path: PathBuf,
    pub overrides: Vec<String>,
}

impl ConfigSource {
    /// `suites/` beside the config file.
    pub fn suites_dir(&self) -> PathBuf {
        self.path
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
            .join("suites")
    }
}

/// Deadlines of stacks driven in lockstep by a simulator: lockstep runs measure driving, not
/// latency, so a descheduled worker must not turn into a fallback (`vigil bench` measures
/// latency with the shipped deadlines).
pub const LOCKSTEP_DEADLINES: &[&str] = &[
    "deadline.snapshot_ms=2000",
    "deadline.verdict_ms=2000",
    "deadline.plan_ms=2000",
    "watchdog.heartbeat_timeout_ms=5000",
    // Lockstep runs faster than real time: scene time races ahead of the wall clock.
    "scheduling.max_clock_lead_ms=0",
    // The simulator, not the wall clock, decides when the next scene comes.
    "deadline.source_silence_ms=0",
];

/// The `n`-th of several files named after `file`: `run.mcap` → `run.N.mcap` (one recording per
/// job of a simulation, per window of a benchmark).
pub fn numbered(file: &Path, n: usize) -> PathBuf {
    let mut name = file.file_stem().unwrap_or_default().to_os_string();
    name.push(format!(".{n}"));
    if let Some(e) = file.extension() {
        name.push(".");
        name.push(e);
    }
    file.with_file_name(name)
}

/// How to start a `vigil run`.
#[derive(Debug)]
pub struct StackBuilder {
    exe: PathBuf,
    config: Option<PathBuf>,
    overrides: Vec<String>,
    prefix: Option<String>,
    report: Option<PathBuf>,
    record: Option<PathBuf>,
    foxglove: Option<u16>,
    stderr: Option<Stdio>,
}

impl StackBuilder {
    /// The config file (`--config`); without it the stack reads `config/default.toml`.
    pub fn config(mut self, path: impl Into<PathBuf>) -> Self {
        self.config = Some(path.into());
        self
    }

    /// One `key=value` override (`--set`).
    pub fn set(mut self, kv: impl Into<String>) -> Self {
        self.overrides.push(kv.into());
        self
    }

    /// Several overrides, in order (later ones win).
    pub fn overrides<S: AsRef<str>>(mut self, kvs: impl IntoIterator<Item = S>) -> Self {
        self.overrides
            .extend(kvs.into_iter().map(|s| s.as_ref().to_string()));
        self
    }

    /// The configuration of a [`ConfigSource`]: its file and overrides.
    pub fn source(self, src: &ConfigSource) -> Self {
        self.config(&src.path).overrides(&src.overrides)
    }

    /// The IPC prefix (set last, after every override, so it cannot be overridden by mistake).
    pub fn prefix(mut self, prefix: impl Into<String>) -> Self {
        self.prefix = Some(prefix.into());
        self
    }

    /// Write the run report to `path` on shutdown (`--report`).
    pub fn report(mut self, path: impl Into<PathBuf>) -> Self {
        self.report = Some(path.into());
        self
    }

    /// Record every message of the run to this MCAP file (`--record`).
    pub fn record(mut self, path: impl Into<PathBuf>) -> Self {
        self.record = Some(path.into());
        self
    }

    /// Serve the live view on this port of localhost (`--foxglove`).
    pub fn foxglove(mut self, port: u16) -> Self {
        self.foxglove = Some(port);
        self
    }

    /// Where the stack's stderr (its log) goes; inherited by default.
    pub fn stderr(mut self, to: impl Into<Stdio>) -> Self {
        self.stderr = Some(to.into());
        self
    }

    /// Start the process.
    pub fn spawn(self) -> Result<StackProcess, ClientError> {
        let prefix = self.prefix.ok_or(ClientError::NoPrefix)?;
        let mut cmd = Command::new(&self.exe);
        cmd.arg("run");
        if let Some(c) = &self.config {
            cmd.arg("--config").arg(c);
        }
        for o in &self.overrides {
            cmd.arg("--set").arg(o);
        }
        cmd.arg("--set").arg(format!("ipc.prefix={prefix}"));
        if let Some(r) = &self.report {
            cmd.arg("--report").arg(r);
        }
        if let Some(r) = &self.record {
            cmd.arg("--record").arg(r);
        }
        if let Some(p) = self.foxglove {
            cmd.arg("--foxglove").arg(p.to_string());
        }
        cmd.env_remove(vigil_interfaces::ipc::PREFIX_ENV)
            .stdin(Stdio::null())
            .stdout(Stdio::null());
        if let Some(e) = self.stderr {
            cmd.stderr(e);
        }
        let child = cmd.spawn().map_err(ClientError::Spawn)?;
        Ok(StackProcess {
            child: Some(child),
            prefix,
            report: self.report,
        })
    }

    /// Connect a client named `client` to the stack's services, start the process and wait
    /// until it reports `Running` (failing fast if it exits).
    pub fn spawn_ready(self, client: &str) -> Result<(StackProcess, StackClient), ClientError> {
        let (mut p, c) = self.spawn_connected(client)?;
        c.wait_ready(READY_TIMEOUT, Some(&mut p))?;
        Ok((p, c))
    }

    /// [`StackBuilder::spawn_ready`] without the wait: the client is connected before the
    /// process starts; readiness is for the caller to poll ([`StackClient::poll_ready`]).
    pub fn spawn_connected(self, client: &str) -> Result<(StackProcess, StackClient), ClientError> {
        let prefix = self.prefix.clone().ok_or(ClientError::NoPrefix)?;
        // Connect first: the services exist (with the contract's settings) before the stack opens
        // them, and no early answer is missed.
        let c = StackClient::connect(&prefix, client)?;
        Ok((self.spawn()?, c))
    }
}

/// A `vigil run` child process.
pub struct StackProcess {
    child: Option<Child>,
    prefix: String,
    report: Option<PathBuf>,
}

impl StackProcess {
    /// How to start one: `exe` is the `vigil` executable (see [`crate::vigil_exe`]).
    pub fn builder(exe: impl Into<PathBuf>) -> StackBuilder {
        StackBuilder {
            exe: exe.into(),
            config: None,
            overrides: vec![],
            prefix: None,
            report: None,
            record: None,
            foxglove: None,
            stderr: None,
        }
    }

    /// The prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// PID of the supervisor.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(|c| c.id())
    }

    /// Whether the supervisor is still running; the exit status if not.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.child
            .as_mut()
            .and_then(|c| c.try_wait().ok().flatten())
    }

    /// SIGINT, then wait up to `grace` for a clean exit (SIGKILL after). Returns the status
    /// (`None` when already stopped).
    pub fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        let mut c = self.child.take()?;
        if let Ok(Some(s)) = c.try_wait() {
            return Some(s);
        }
        // SAFETY: signalling our own child, which has not been reaped yet (its pid is ours).
        unsafe { libc::kill(c.id() as i32, libc::SIGINT) };
        let until = Instant::now() + grace;
        loop {
            match c.try_wait() {
                Ok(Some(s)) => return Some(s),
                Ok(None) if Instant::now() < until => std::thread::sleep(Duration::from_millis(10)),
                _ => {
                    let _ = c.kill();
                    return c.wait().ok();
                }
            }
        }
    }

    /// The run report the stack wrote on shutdown (after [`Self::stop`]), when it was asked for
    /// one and wrote it.
    pub fn read_report(&self) -> Option<RunReport> {
        let text = std::fs::read_to_string(self.report.as_ref()?).ok()?;
        serde_json::from_str(&text).ok()
    }
}

impl Drop for StackProcess {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(3));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbered_files_keep_their_extension() {
        assert_eq!(
            numbered(Path::new("d/run.mcap"), 2),
            PathBuf::from("d/run.2.mcap")
        );
        assert_eq!(numbered(Path::new("run"), 1), PathBuf::from("run.1"));
    }
}
