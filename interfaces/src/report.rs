//! The run report: what the scheduler and watchdog did over a run, counted from the
//! `ActiveTrajectory` stream (so the supervisor's report and a simulator's agree) plus the
//! watchdog's own events.

use crate::{ActiveTrajectory, PlanReason, TrajectorySource, events};
use serde::{Deserialize, Serialize};

/// Counters of one run.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct RunReport {
    pub ticks: u64,
    /// Replans by reason name.
    pub replans: std::collections::BTreeMap<String, u64>,
    pub replans_total: u64,
    /// Ticks that published a fallback.
    pub fallback_ticks: u64,
    /// Times the stack entered a fallback.
    pub fallbacks: u64,
    pub emergency_ticks: u64,
    pub plan_deadline_misses: u64,
    pub verdict_deadline_misses: u64,
    pub snapshot_deadline_misses: u64,
    pub invalid_plans: u64,
    /// Plans that said no candidate was safe (guarded selection): the vehicle stopped.
    #[serde(default)]
    pub no_safe_plans: u64,
    pub scenes_rejected: u64,
    pub danger_verdicts: u64,
    pub restarts: std::collections::BTreeMap<String, u64>,
    pub workers_given_up: Vec<String>,
    /// Deadline misses of a silent worker that was starved of CPU, so not killed.
    #[serde(default)]
    pub starved_misses: u64,
    /// Workers killed at their heartbeat timeout while starved of CPU (not counted toward the
    /// restart limit).
    #[serde(default)]
    pub starvation_kills: u64,
    /// Scenes the supervisor took from its queue after their tick was over (a tick plus the
    /// plan deadline after their release: it was stopped or starved), not answered.
    #[serde(default)]
    pub scenes_expired: u64,
    /// Supervisor steps that failed on an IPC error and were gone on from.
    #[serde(default)]
    pub ipc_errors: u64,
    /// Verdicts, plans, snapshots and heartbeats from processes the supervisor did not spawn,
    /// ignored.
    #[serde(default)]
    pub foreign_samples: u64,
    /// Ticks that held an agent the scene lost (`events::AGENT_LOST`).
    #[serde(default)]
    pub agent_lost_ticks: u64,
    /// Plan discontinuities at replans (before stitching), mean and max.
    pub jump_position_mean: f64,
    pub jump_position_max: f64,
    pub jump_heading_mean: f64,
    pub jump_heading_max: f64,
    pub jump_curvature_mean: f64,
    pub jump_curvature_max: f64,
    #[serde(skip)]
    jump_count: u64,
    #[serde(skip)]
    in_fallback: bool,
}

impl RunReport {
    /// A new episode starts: a fallback that runs on from the previous one is counted again,
    /// so each episode's `fallbacks` are its own whichever episode ran before it on the stack
    /// (in a parallel run that depends on which stack was free, and the totals differed).
    pub fn new_episode(&mut self) {
        self.in_fallback = false;
    }

    /// Count one published trajectory.
    pub fn observe(&mut self, a: &ActiveTrajectory) {
        self.ticks += 1;
        let ev = a.events;
        if let Ok(r) = PlanReason::try_from(a.replan_reason) {
            *self.replans.entry(r.name().to_string()).or_default() += 1;
            self.replans_total += 1;
            if self.ticks > 1 || r != PlanReason::Startup {
                self.jump_count += 1;
                let n = self.jump_count as f64;
                let upd = |mean: &mut f64, max: &mut f64, v: f32| {
                    *mean += (v as f64 - *mean) / n;
                    *max = max.max(v as f64);
                };
                upd(
                    &mut self.jump_position_mean,
                    &mut self.jump_position_max,
                    a.jump_position,
                );
                upd(
                    &mut self.jump_heading_mean,
                    &mut self.jump_heading_max,
                    a.jump_heading,
                );
                upd(
                    &mut self.jump_curvature_mean,
                    &mut self.jump_curvature_max,
                    a.jump_curvature,
                );
            }
        }
        let fallback = a.source != TrajectorySource::Plan as u8;
        if fallback {
            self.fallback_ticks += 1;
            if !self.in_fallback {
                self.fallbacks += 1;
            }
        }
        self.in_fallback = fallback;
        if a.source == TrajectorySource::EmergencyStop as u8 {
            self.emergency_ticks += 1;
        }
        let count = |bit: u32, c: &mut u64| {
            if ev & bit != 0 {
                *c += 1;
            }
        };
        count(events::PLAN_DEADLINE_MISS, &mut self.plan_deadline_misses);
        count(
            events::VERDICT_DEADLINE_MISS,
            &mut self.verdict_deadline_misses,
        );
        count(
            events::SNAPSHOT_DEADLINE_MISS,
            &mut self.snapshot_deadline_misses,
        );
        count(events::PLAN_INVALID, &mut self.invalid_plans);
        count(events::NO_SAFE_PLAN, &mut self.no_safe_plans);
        count(events::SCENE_REJECTED, &mut self.scenes_rejected);
        count(events::DANGER, &mut self.danger_verdicts);
        count(events::AGENT_LOST, &mut self.agent_lost_ticks);
    }

    /// Deadline misses of every kind.
    pub fn deadline_misses(&self) -> u64 {
        self.plan_deadline_misses + self.verdict_deadline_misses + self.snapshot_deadline_misses
    }

    /// Add another run's counts (a suite of episodes).
    pub fn merge(&mut self, o: &RunReport) {
        let n1 = self.jump_count as f64;
        let n2 = o.jump_count as f64;
        if n1 + n2 > 0.0 {
            let mix = |a: f64, b: f64| (a * n1 + b * n2) / (n1 + n2);
            self.jump_position_mean = mix(self.jump_position_mean, o.jump_position_mean);
            self.jump_heading_mean = mix(self.jump_heading_mean, o.jump_heading_mean);
            self.jump_curvature_mean = mix(self.jump_curvature_mean, o.jump_curvature_mean);
        }
        self.jump_count += o.jump_count;
        self.jump_position_max = self.jump_position_max.max(o.jump_position_max);
        self.jump_heading_max = self.jump_heading_max.max(o.jump_heading_max);
        self.jump_curvature_max = self.jump_curvature_max.max(o.jump_curvature_max);
        self.ticks += o.ticks;
        for (k, v) in &o.replans {
            *self.replans.entry(k.clone()).or_default() += v;
        }
        self.replans_total += o.replans_total;
        self.fallback_ticks += o.fallback_ticks;
        self.fallbacks += o.fallbacks;
        self.emergency_ticks += o.emergency_ticks;
        self.plan_deadline_misses += o.plan_deadline_misses;
        self.verdict_deadline_misses += o.verdict_deadline_misses;
        self.snapshot_deadline_misses += o.snapshot_deadline_misses;
        self.invalid_plans += o.invalid_plans;
        self.no_safe_plans += o.no_safe_plans;
        self.scenes_rejected += o.scenes_rejected;
        self.danger_verdicts += o.danger_verdicts;
        for (k, v) in &o.restarts {
            *self.restarts.entry(k.clone()).or_default() += v;
        }
        self.workers_given_up
            .extend(o.workers_given_up.iter().cloned());
        self.starved_misses += o.starved_misses;
        self.starvation_kills += o.starvation_kills;
        self.ipc_errors += o.ipc_errors;
        self.scenes_expired += o.scenes_expired;
        self.foreign_samples += o.foreign_samples;
        self.agent_lost_ticks += o.agent_lost_ticks;
    }

    /// One line for logs and tool summaries.
    pub fn summary(&self) -> String {
        format!(
            "replans: {}  fallbacks: {}  deadline_misses: {}",
            self.replans_total,
            self.fallbacks,
            self.deadline_misses()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tick(source: TrajectorySource) -> ActiveTrajectory {
        let mut a: ActiveTrajectory = bytemuck::Zeroable::zeroed();
        a.source = source as u8;
        a.replan_reason = 255;
        a
    }

    /// Episodes `x` (ending in a stop) and `y` (starting in one) on one stack, in this order.
    fn fallbacks(first: &[TrajectorySource], second: &[TrajectorySource]) -> u64 {
        let mut r = RunReport::default();
        for ep in [first, second] {
            r.new_episode();
            for &s in ep {
                r.observe(&tick(s));
            }
        }
        r.fallbacks
    }

    #[test]
    fn a_fallback_is_counted_per_episode_whatever_ran_before_it() {
        use TrajectorySource::{ComfortStop as S, Plan as P};
        let ends_stopped = [P, P, S];
        let starts_stopped = [S, P, P];
        let clean = [P, P, P];
        // Each episode alone: one fallback each. Together, in either order, two.
        assert_eq!(fallbacks(&ends_stopped, &clean), 1);
        assert_eq!(fallbacks(&clean, &starts_stopped), 1);
        assert_eq!(fallbacks(&ends_stopped, &starts_stopped), 2);
        assert_eq!(fallbacks(&starts_stopped, &ends_stopped), 2);
    }
}
