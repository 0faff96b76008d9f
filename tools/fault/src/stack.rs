//! The campaign's stacks: a `vigil run` per job, with its log and report files, the
//! campaign's client and injector on its prefix, and how it ended.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use vigil_client::{StackClient, StackProcess};
use vigil_interfaces::config::Config;

use crate::inject::Injector;

/// How to start a campaign stack.
#[derive(Debug, Clone)]
pub(crate) struct Spec {
    pub(crate) exe: PathBuf,
    pub(crate) config: PathBuf,
    pub(crate) overrides: Vec<String>,
    pub(crate) prefix: String,
    pub(crate) logs: PathBuf,
    pub(crate) cfg: Config,
}

/// A `vigil run` of the campaign, with the campaign's connections to it.
pub(crate) struct Stack {
    pub(crate) process: StackProcess,
    pub(crate) client: StackClient,
    pub(crate) inj: Injector,
}

/// `vigil run`'s exit status after it gave a worker up (`tools/cli/src/exit.rs`).
const GIVEN_UP_EXIT: i32 = 6;

/// How a stack ended.
#[derive(Debug, Default)]
pub(crate) struct StackEnd {
    pub(crate) crashed: bool,
    pub(crate) restarts: BTreeMap<String, u64>,
    pub(crate) given_up: Vec<String>,
}

impl Stack {
    /// Start a stack and wait until it runs.
    pub(crate) fn start(spec: &Spec, prefix: String) -> Result<Self> {
        let mut s = Self::spawn(spec, prefix)?;
        let log = s.log(spec);
        s.client
            .wait_ready(vigil_client::process::READY_TIMEOUT, Some(&mut s.process))
            .with_context(|| {
                format!(
                    "starting the stack under prefix {}; see {}",
                    s.process.prefix(),
                    log.display()
                )
            })?;
        Ok(s)
    }

    /// Start a stack without waiting for it ([`Stack::ready`] says when it runs).
    pub(crate) fn spawn(spec: &Spec, prefix: String) -> Result<Self> {
        let inj = Injector::connect(&prefix)?;
        let log = spec.logs.join(format!("{prefix}.log"));
        let err =
            std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
        let (process, client) = StackProcess::builder(&spec.exe)
            .config(&spec.config)
            .overrides(&spec.overrides)
            .prefix(&prefix)
            .report(spec.logs.join(format!("{prefix}.json")))
            .stderr(err)
            .spawn_connected("campaign")
            .with_context(|| {
                format!(
                    "starting the stack under prefix {prefix}; see {}",
                    log.display()
                )
            })?;
        Ok(Self {
            process,
            client,
            inj,
        })
    }

    fn log(&self, spec: &Spec) -> PathBuf {
        spec.logs.join(format!("{}.log", self.process.prefix()))
    }

    /// Whether a stack started by [`Stack::spawn`] runs by now.
    pub(crate) fn ready(&mut self, spec: &Spec) -> Result<bool> {
        let log = self.log(spec);
        self.client
            .poll_ready(Some(&mut self.process))
            .with_context(|| {
                format!(
                    "starting the stack under prefix {}; see {}",
                    self.process.prefix(),
                    log.display()
                )
            })
    }

    pub(crate) fn alive(&mut self) -> bool {
        self.process.exited().is_none()
    }

    /// SIGINT, wait (SIGKILL after 10 s), read the supervisor's report.
    pub(crate) fn stop(mut self) -> StackEnd {
        let mut end = StackEnd::default();
        // A stack that already exited on its own crashed; one that does not exit cleanly too —
        // except with the documented status of a stack that gave a worker up (`vigil run`'s
        // exit code 6), which is the designed end of a worker past its restart limit.
        let crashed_before = self.process.exited().is_some();
        let status = self.process.stop(Duration::from_secs(10));
        if let Some(r) = self.process.read_report() {
            end.restarts = r.restarts;
            end.given_up = r.workers_given_up;
        }
        let clean = status.is_some_and(|s| {
            s.success() || (s.code() == Some(GIVEN_UP_EXIT) && !end.given_up.is_empty())
        });
        end.crashed = crashed_before || !clean;
        end
    }
}
