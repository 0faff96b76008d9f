//! Any planner's drive of a CommonRoad file, judged by this crate's measures: the solution file
//! it wrote ([`crate::solution`]) replayed against the recording, with the same collision,
//! off-road, goal and comfort definitions as `vigil commonroad`'s own closed loop
//! ([`crate::eval`]). This is how vigil and CommonRoad's reactive planner
//! (`tools/commonroad/peer`) are compared: both are scored from their solution files by one
//! piece of code, so a difference in the table is a difference in the driving.

use serde::Serialize;
use thiserror::Error;
use vigil_interfaces::DT_NS;

use crate::closed_loop::Prepared;
use crate::eval::{self, Judged, Tick};
use crate::map::{GoalProbe, RouteError};
use crate::solution::Solution;

/// Why a solution could not be scored against its file.
#[derive(Debug, Error)]
pub enum ScoreError {
    #[error("planning problem {problem}: {source}")]
    Task { problem: u32, source: RouteError },
    #[error("the solution starts at time step {got}; planning problem {problem} starts at {want}")]
    Start { problem: u32, got: u32, want: u32 },
}

/// A drive judged.
#[derive(Debug, Clone, Serialize)]
pub struct Scored {
    pub benchmark_id: String,
    pub planning_problem: u32,
    /// Solution states (the file's time steps).
    pub steps: usize,
    pub duration_s: f64,
    /// Goal (the first solution state that meets one), collisions, off-road, comfort, TTC.
    #[serde(flatten)]
    pub judged: Judged,
    /// The planner's own figure from the file (`computation_time`), seconds.
    pub computation_time_s: Option<f64>,
}

/// Judges `sol` on the prepared file. The drive is cut at the first state that meets a goal,
/// as the closed loop stops there.
pub fn score(p: &Prepared, sol: &Solution) -> Result<Scored, ScoreError> {
    let scn = &p.scenario;
    if sol.scenario_id != scn.name() {
        // commonroad-io rewrites an id outside its grammar (ZAM-Ramp-1_1-T-1 becomes
        // ZAM_ZAMRamp11T1-1) when it writes a solution; the file was found by the scene's own
        // id, and the planning problem and start step below are checked either way.
        tracing::warn!(
            "solution for scenario {}, scored against {} (found by its name)",
            sol.scenario_id,
            scn.name()
        );
    }
    let task = scn
        .task(sol.planning_problem)
        .map_err(|source| ScoreError::Task {
            problem: sol.planning_problem,
            source,
        })?;
    let first = sol.states[0].time_step;
    if first != task.problem.initial.step {
        return Err(ScoreError::Start {
            problem: task.problem.id,
            got: first,
            want: task.problem.initial.step,
        });
    }
    let dt = scn.dt();
    let reached = sol.states.iter().position(|s| {
        scn.map.goal_reached(
            &task.problem,
            &GoalProbe {
                position: [s.x, s.y],
                orientation: s.orientation,
                velocity: s.velocity,
                step: s.time_step,
            },
        )
    });
    let mut cut = sol.clone();
    if let Some(i) = reached {
        cut.states.truncate(i + 1);
    }
    let t0 = scn.time_ns(first as usize);
    let statics = eval::static_obstacles(scn);
    let ticks: Vec<Tick> = cut
        .ticks(dt)
        .into_iter()
        .enumerate()
        .map(|(i, ego)| {
            let t_ns = t0 + i as i64 * DT_NS;
            let mut others = crate::scene::obstacle_states_at_time(scn, t_ns);
            others.extend_from_slice(&statics);
            Tick { t_ns, ego, others }
        })
        .collect();
    Ok(Scored {
        benchmark_id: scn.name().to_string(),
        planning_problem: task.problem.id,
        steps: cut.states.len(),
        duration_s: (cut.states.len() - 1) as f64 * dt,
        judged: eval::judge(&scn.map, &ticks, &task.ego, reached.map(|i| i as f64 * dt)),
        computation_time_s: sol.computation_time_s,
    })
}
