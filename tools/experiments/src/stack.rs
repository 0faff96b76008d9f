//! The service stack as the simulator's planner: `vigil run` under a fresh prefix, driven in
//! lockstep over iceoryx2 — the simulator publishes each tick's `SceneInput` and tracks the
//! `ActiveTrajectory` the supervisor answers for the same tick. The planner sees only what the
//! vehicle would send (header and scene); the world view is not used.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use vigil_client::{RunReport, StackClient, StackProcess};
use vigil_interfaces::{
    CANDIDATES, Header, MAX_SV, MODES, PlanReason, PlanStatus, SceneInput, events,
};
use vigil_sim::log::Log;
use vigil_sim::planner::{Candidate, PlanOutput, Planner, WorldView};
use vigil_sim::scenario::Scenario;

/// How to start the stack.
#[derive(Debug, Clone)]
pub struct StackSpec {
    /// The `vigil` executable.
    pub exe: PathBuf,
    /// Its config file.
    pub config: PathBuf,
    /// `key=value` overrides passed through to the stack.
    pub overrides: Vec<String>,
    /// IPC prefix of this stack (one per parallel job).
    pub prefix: String,
    /// How long a tick may take before the run fails.
    pub tick_timeout: Duration,
    /// Record the stack's run to this MCAP file (`vigil run --record`).
    pub record: Option<PathBuf>,
}

/// How long a recorded lockstep tick waits for the recorder (it is slower than the stack only
/// on a starved machine).
const RECORD_WAIT: Duration = Duration::from_secs(2);

/// The real stack, in lockstep.
pub struct VigilPlanner {
    client: StackClient,
    stack: StackProcess,
    timeout: Duration,
    /// What the stack did, counted from its answers.
    pub report: RunReport,
    last_candidates: Vec<Candidate>,
    /// Adopted plans whose chosen candidate was one of the network's modes / a rule one.
    plans_learned: u64,
    plans_rule: u64,
    last_predictions: Vec<Vec<[f32; 2]>>,
    /// The stack records (`--record`): each tick waits for the recorder to write it.
    recording: bool,
    /// Ticks the recorder did not confirm in time.
    unrecorded: u64,
}

impl VigilPlanner {
    /// Start the stack and wait until it is ready.
    pub fn start(spec: &StackSpec) -> Result<Self> {
        let mut b = StackProcess::builder(&spec.exe)
            .config(&spec.config)
            .overrides(&spec.overrides)
            .prefix(&spec.prefix);
        if let Some(r) = &spec.record {
            b = b.record(r);
        }
        let (stack, client) = b
            .spawn_ready("sim")
            .with_context(|| format!("starting the stack under prefix {}", spec.prefix))?;
        Ok(Self {
            client,
            stack,
            timeout: spec.tick_timeout,
            report: RunReport::default(),
            last_candidates: vec![],
            plans_learned: 0,
            plans_rule: 0,
            last_predictions: vec![],
            recording: spec.record.is_some(),
            unrecorded: 0,
        })
    }

    /// Stop the stack (SIGINT) and return its exit status.
    pub fn stop(&mut self) -> Option<std::process::ExitStatus> {
        self.stack.stop(Duration::from_secs(10))
    }
}

impl Planner for VigilPlanner {
    fn name(&self) -> &str {
        "vigil"
    }

    fn reset(&mut self, _: &Scenario, _: &Log) -> Result<()> {
        // The scenes carry the scenario index as `episode`; the supervisor starts afresh on it.
        self.report.new_episode();
        Ok(())
    }

    fn plan(
        &mut self,
        header: &Header,
        scene: &SceneInput,
        _: &WorldView<'_>,
    ) -> Result<PlanOutput> {
        let a = self
            .client
            .step(header, scene, self.timeout)
            .with_context(|| format!("tick {}", header.seq))?;
        let active = *a.payload();
        drop(a);
        if self.recording && !self.client.wait_recorded(header.seq, RECORD_WAIT)? {
            if self.unrecorded == 0 {
                tracing::warn!(
                    tick = header.seq,
                    "the recorder did not confirm the tick within {RECORD_WAIT:?}; going on"
                );
            }
            self.unrecorded += 1;
        }
        self.report.observe(&active);
        // Keep the latest plan's candidates and predictions for plots.
        let mut cands = None;
        let adopted = active.plan_id;
        let (mut learned, mut rule) = (0, 0);
        self.client.drain_plans(|p| {
            let n = (p.num_candidates as usize).min(CANDIDATES);
            if p.plan_id == adopted && PlanReason::try_from(active.replan_reason).is_ok() {
                if (p.selected as usize) < MODES {
                    learned += 1;
                } else {
                    rule += 1;
                }
            }
            if p.snapshot_seq == header.seq {
                let c: Vec<Candidate> = (0..n)
                    .map(|k| Candidate {
                        xy: p.candidates[k].to_vec(),
                        gates: p.gates[k],
                        learned: k < MODES,
                        chosen: k == p.selected as usize && p.status == PlanStatus::Ok as u8,
                    })
                    .collect();
                cands = Some(c);
            }
        })?;
        self.plans_learned += learned;
        self.plans_rule += rule;
        if let Some(c) = cands {
            self.last_candidates = c;
        }
        let mut preds = None;
        let mut monitor_predictions = vec![];
        self.client.drain_verdicts(|v| {
            if v.snapshot_seq == header.seq {
                let n = (v.predictions.num_agents as usize).min(MAX_SV);
                preds = Some(
                    v.predictions.xy[..n]
                        .iter()
                        .map(|p| p.to_vec())
                        .collect::<Vec<_>>(),
                );
                // Slot indices of the scene's agents, as ids the world knows.
                for j in 0..n {
                    let slot = v.predictions.agent_index[j] as usize;
                    if slot < scene.num_agents as usize {
                        monitor_predictions
                            .push((scene.agents[slot].id, v.predictions.xy[j].to_vec()));
                    }
                }
            }
        })?;
        if let Some(p) = preds {
            self.last_predictions = p;
        }
        let mut out = PlanOutput::new(active.trajectory);
        out.events = active.events;
        if PlanReason::try_from(active.replan_reason).is_ok() {
            out.events |= events::REPLANNED;
        }
        out.candidates = self.last_candidates.clone();
        out.predictions = self.last_predictions.clone();
        out.monitor_predictions = monitor_predictions;
        Ok(out)
    }

    fn counters(&self) -> Vec<(String, u64)> {
        vec![
            ("replans".into(), self.report.replans_total),
            ("fallbacks".into(), self.report.fallbacks),
            ("deadline_misses".into(), self.report.deadline_misses()),
            ("invalid_plans".into(), self.report.invalid_plans),
            ("no_safe_plans".into(), self.report.no_safe_plans),
            ("plans_learned".into(), self.plans_learned),
            ("plans_rule".into(), self.plans_rule),
        ]
    }
}

impl Drop for VigilPlanner {
    fn drop(&mut self) {
        self.stop();
    }
}
