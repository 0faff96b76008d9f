//! Building vigil `SceneInput`s from a scenario at a time step, and reading the recorded
//! future and current states of its vehicles (for open-loop prediction error and closed-loop
//! collision checks).
//!
//! The scene frame is the file's frame: CommonRoad scenes are local (the NGSIM ones span a few
//! hundred metres around the origin), well inside what `validate_scene` accepts.
//!
//! History is 21 steps of `DT` = 0.1 s. When the file's effective step is 0.1 s, history step
//! `k` is recorded step `step − 20 + k`; otherwise recorded states are interpolated at those
//! times, so a 25 Hz file still yields a valid 10 Hz scene.

use thiserror::Error;
use vigil_interfaces::scene::{LaneAdded, LaneDesc, Pose, SceneBuilder, nearest, order};
use vigil_interfaces::*;

use crate::geom::{P2, dist, lerp, lerp_angle, wrap};
use crate::map::Lane;
use crate::model::{DynamicObstacle, PlanningProblem, Shape, StaticObstacle};
use crate::scenario::{Scenario, Task};

/// Lane half-widths are kept within what validation accepts: a lanelet pinched to a point (a
/// merge) still gets a sliver of width, a very wide one is capped.
pub const MIN_HALF_WIDTH: f64 = 0.1;
/// Footprints are kept within what validation accepts (positive, at most a road user's size).
const MIN_SIZE: f64 = 0.1;

/// The ego's state at one tick, scene frame (the simulator's and the metric's type). The
/// closed loop supplies a history of these, one per `DT`, the last being now.
pub use vigil_metric::agent::EgoState;

/// The ego history to start a closed loop from: the planning problem's initial state now, and
/// before it the same state moved back along its heading at its speed (a vehicle that had been
/// driving steadily), `HISTORY` states `DT` apart.
pub fn initial_history(problem: &PlanningProblem) -> Vec<EgoState> {
    let i = &problem.initial;
    let (s, c) = i.orientation.sin_cos();
    (0..HISTORY)
        .map(|k| {
            let back = (HISTORY - 1 - k) as f64 * (DT_NS as f64 * 1e-9) * i.velocity;
            EgoState {
                x: i.position[0] - back * c,
                y: i.position[1] - back * s,
                yaw: wrap(i.orientation),
                v: i.velocity,
                a: 0.0,
                steer: 0.0,
            }
        })
        .collect()
}

/// Why a scene could not be built.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum BuildError {
    #[error("the ego history is empty: the scene needs at least the current ego state")]
    EmptyEgoHistory,
    /// The built scene fails the wire contract's validation (e.g. the supplied ego history
    /// holds a NaN or a jump); it is not handed out.
    #[error("the scene built for time {time_ns} ns fails validation: {source}")]
    Invalid { time_ns: i64, source: SceneError },
}

/// A recorded road user's state at some time (the metric's type: orientation in `[-π, π]`,
/// speed along it).
pub type ObstacleState = vigil_metric::agent::AgentState;

/// Where a recorded vehicle goes after a step: `xy[j]` is its position `(j + 1)·DT` later,
/// `None` where it is not recorded (it has left the scene).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedFuture {
    pub id: u32,
    pub xy: Vec<Option<[f32; 2]>>,
}

struct Sample {
    pos: P2,
    yaw: f64,
    v: f64,
}

/// The recorded state of `o` at time `t` seconds, interpolated between recorded steps when `t`
/// falls between them; `None` outside its recording or across a gap.
fn sample(o: &DynamicObstacle, t: f64, dt: f64) -> Option<Sample> {
    let u = t / dt;
    let k = u.round();
    if !k.is_finite() || k < 0.0 || k > u32::MAX as f64 {
        return None;
    }
    let speed_of = |i: usize| -> f64 {
        let st = &o.states[i];
        st.velocity.unwrap_or_else(|| {
            // No recorded speed: the finite difference to a neighbouring state.
            let (a, b) = if i + 1 < o.states.len() {
                (i, i + 1)
            } else {
                (i.saturating_sub(1), i)
            };
            let (sa, sb) = (&o.states[a], &o.states[b]);
            let steps = sb.step.saturating_sub(sa.step) as f64;
            if steps > 0.0 {
                dist(sa.position, sb.position) / (steps * dt)
            } else {
                0.0
            }
        })
    };
    let index = |step: u32| o.states.binary_search_by_key(&step, |s| s.step).ok();
    if (u - k).abs() < 1e-6 {
        let i = index(k as u32)?;
        let st = &o.states[i];
        return Some(Sample {
            pos: st.position,
            yaw: wrap(st.orientation),
            v: speed_of(i),
        });
    }
    let k0 = u.floor();
    if k0 < 0.0 || k0 + 1.0 > u32::MAX as f64 {
        return None;
    }
    let (i0, i1) = (index(k0 as u32)?, index(k0 as u32 + 1)?);
    let f = u - k0;
    let (a, b) = (&o.states[i0], &o.states[i1]);
    Some(Sample {
        pos: lerp(a.position, b.position, f),
        yaw: lerp_angle(a.orientation, b.orientation, f),
        v: speed_of(i0) + (speed_of(i1) - speed_of(i0)) * f,
    })
}

fn size(v: f64, max: f32) -> f32 {
    (v as f32).clamp(MIN_SIZE as f32, max)
}

/// Every recorded vehicle's state at time step `step` (those recorded then), by id.
pub fn obstacle_states_at(scn: &Scenario, step: usize) -> Vec<ObstacleState> {
    obstacle_states_at_time(scn, scn.time_ns(step))
}

/// Every recorded vehicle's state at scene time `t_ns` (interpolated between recorded steps),
/// by id: for a closed loop whose 0.1 s ticks fall between the file's steps.
pub fn obstacle_states_at_time(scn: &Scenario, t_ns: i64) -> Vec<ObstacleState> {
    let t = t_ns as f64 * 1e-9;
    scn.file
        .dynamic_obstacles
        .iter()
        .filter_map(|o| {
            let s = sample(o, t, scn.dt())?;
            let (length, width) = o.length_width();
            Some(ObstacleState {
                id: o.id,
                kind: o.kind.agent_kind(),
                x: s.pos[0],
                y: s.pos[1],
                yaw: s.yaw,
                v: s.v,
                length,
                width,
            })
        })
        .collect()
}

/// The recorded future of every vehicle recorded at `step`: its positions `DT`, `2·DT`, …,
/// `horizon·DT` later (the times vigil's predictions are for), for prediction error.
pub fn recorded_future(scn: &Scenario, step: usize, horizon: usize) -> Vec<RecordedFuture> {
    recorded_future_at_time(scn, scn.time_ns(step), horizon)
}

/// [`recorded_future`] from scene time `now_ns`.
pub fn recorded_future_at_time(scn: &Scenario, now_ns: i64, horizon: usize) -> Vec<RecordedFuture> {
    let dt = scn.dt();
    scn.file
        .dynamic_obstacles
        .iter()
        .filter(|o| sample(o, now_ns as f64 * 1e-9, dt).is_some())
        .map(|o| RecordedFuture {
            id: o.id,
            xy: (1..=horizon)
                .map(|j| {
                    let t = now_ns.saturating_add(j as i64 * DT_NS) as f64 * 1e-9;
                    sample(o, t, dt).map(|s| [s.pos[0] as f32, s.pos[1] as f32])
                })
                .collect(),
        })
        .collect()
}

/// The scene at time step `step` of `task`'s scenario; see [`scene_into_at_time`].
pub fn scene_at(
    scn: &Scenario,
    task: &Task,
    step: usize,
    ego_hist: &[EgoState],
    episode: u32,
) -> Result<Box<SceneInput>, BuildError> {
    scene_at_time(scn, task, scn.time_ns(step), ego_hist, episode)
}

/// The scene at scene time `t_ns`; see [`scene_into_at_time`].
pub fn scene_at_time(
    scn: &Scenario,
    task: &Task,
    t_ns: i64,
    ego_hist: &[EgoState],
    episode: u32,
) -> Result<Box<SceneInput>, BuildError> {
    let mut out = boxed_zeroed::<SceneInput>();
    scene_into_at_time(scn, task, t_ns, ego_hist, episode, &mut out)?;
    Ok(out)
}

/// [`scene_into_at_time`] at time step `step`.
pub fn scene_into(
    scn: &Scenario,
    task: &Task,
    step: usize,
    ego_hist: &[EgoState],
    episode: u32,
    out: &mut SceneInput,
) -> Result<(), BuildError> {
    scene_into_at_time(scn, task, scn.time_ns(step), ego_hist, episode, out)
}

/// Builds the scene at scene time `now_ns` into `out` (overwritten whole), and validates it.
///
/// - time: `now_ns` (`scn.time_ns(step)` for a step; use `Header::new(seq, now_ns)`, e.g.
///   `scn.header(step)`, as the sample's header); traffic lights show the recorded step's phase;
/// - ego: the last `HISTORY` entries of `ego_hist` (fewer: the earlier steps are invalid);
/// - agents: the recorded vehicles present at `step` within `agent_range`, nearest first, with
///   their 21-step history (steps before they appeared are invalid); a vehicle no longer
///   recorded at `step` has left and is not in the scene;
/// - lane points: lanelets within `lane_range`, route lanelets first in route order, then the
///   rest by distance, each the run of its centre-line points within range (`LANE_END` on the
///   last), up to `MAX_LANE_POINTS`;
/// - route: the route's lanelets that made it into the lane points; goal: the route's goal point;
/// - obstacles: static obstacles within `obstacle_range`, nearest first.
pub fn scene_into_at_time(
    scn: &Scenario,
    task: &Task,
    now_ns: i64,
    ego_hist: &[EgoState],
    episode: u32,
    out: &mut SceneInput,
) -> Result<(), BuildError> {
    let Some(now) = ego_hist.last() else {
        return Err(BuildError::EmptyEgoHistory);
    };
    let opts = &task.opts;
    let dt = scn.dt();
    // The recorded step now is in effect (a light changes phase at a step).
    let step = (now_ns as f64 * 1e-9 / dt + 1e-6).floor() as i64;
    let mut b = SceneBuilder::new(out, now_ns, episode);
    let times: Vec<f64> = (0..HISTORY)
        .map(|k| b.history_time_ns(k) as f64 * 1e-9)
        .collect();

    // Ego.
    let hist: Vec<Pose> = ego_hist
        .iter()
        .map(|e| Pose {
            x: e.x,
            y: e.y,
            yaw: wrap(e.yaw),
            v: e.v,
        })
        .collect();
    let ego_size = [
        size(task.ego.length, validate::MAX_LENGTH),
        size(task.ego.width, validate::MAX_WIDTH),
        size(task.ego.wheelbase, validate::MAX_LENGTH),
    ];
    b.ego(ego_size.map(f64::from), now.a, now.steer, &hist);
    let ep = [now.x, now.y];

    // Agents: present now, nearest first.
    let t_now = times[HISTORY - 1];
    let obstacles = &scn.file.dynamic_obstacles;
    let near = nearest(
        ep,
        opts.agent_range,
        MAX_AGENTS,
        obstacles
            .iter()
            .enumerate()
            .filter_map(|(i, o)| Some((i, sample(o, t_now, dt)?.pos))),
    );
    for i in near {
        let o = &obstacles[i];
        let (length, width) = o.length_width();
        let dims = [
            size(length, validate::MAX_LENGTH) as f64,
            size(width, validate::MAX_WIDTH) as f64,
        ];
        b.agent(o.id, o.kind.agent_kind(), dims, |k| {
            sample(o, times[k], dt).map(|s| Pose {
                x: s.pos[0],
                y: s.pos[1],
                yaw: s.yaw,
                v: s.v,
            })
        });
    }

    // Lane points: route lanelets in route order, then the others by distance.
    let route = &task.route.lanes;
    let mut lanes: Vec<(u8, f64, (u32, usize))> = scn
        .map
        .lanes
        .iter()
        .enumerate()
        .filter_map(|(i, l)| {
            let d = l.distance(ep);
            if d > opts.lane_range {
                return None;
            }
            Some(match route.iter().position(|&r| r == l.id) {
                Some(k) => (0, k as f64, (l.id, i)),
                None => (1, d, (l.id, i)),
            })
        })
        .collect();
    order(&mut lanes);
    for &(_, _, (_, i)) in &lanes {
        let lane: &Lane = &scn.map.lanes[i];
        let mut flags = 0u8;
        if route.contains(&lane.id) {
            flags |= lane_flags::ROUTE;
        }
        if lane.intersection {
            flags |= lane_flags::INTERSECTION;
        }
        if lane.stop_line {
            flags |= lane_flags::STOP_LINE;
        }
        let light = lane
            .traffic_light
            .and_then(|id| scn.file.traffic_light(id))
            .and_then(|l| l.color_at(step))
            .map_or(LightState::None, |c| c.to_wire());
        let limit = lane
            .speed_limit
            .unwrap_or(opts.default_speed_limit)
            .clamp(0.0, validate::MAX_SPEED as f64);
        let desc = LaneDesc {
            id: lane.id,
            speed_limit: limit as f32,
            flags,
            light,
            kind: lane.kind,
        };
        let hw = |k: usize| {
            (lane.half_width[k] as f32).clamp(MIN_HALF_WIDTH as f32, validate::MAX_WIDTH)
        };
        // Full: no room for a meaningful piece of this lanelet; the rest are farther away.
        if b.lane(&desc, &lane.centre, hw, opts.lane_range) == LaneAdded::Full {
            break;
        }
    }
    b.route(route);
    b.goal(task.route.goal_point);

    // Static obstacles: the first shape, placed by the obstacle's state.
    let statics = &scn.file.static_obstacles;
    let near = nearest(
        ep,
        opts.obstacle_range,
        MAX_OBSTACLES,
        statics
            .iter()
            .enumerate()
            .map(|(i, o)| (i, o.state.position)),
    );
    for i in near {
        let o = &statics[i];
        let f = static_footprint(o);
        b.obstacle(Obstacle {
            x: f.centre[0] as f32,
            y: f.centre[1] as f32,
            yaw: f.yaw as f32,
            length: size(f.length, validate::MAX_LENGTH),
            width: size(f.width, validate::MAX_LENGTH),
            kind: o.kind.obstacle_kind() as u32,
        });
    }

    validate_scene(&Header::new(0, now_ns), out, None).map_err(|source| BuildError::Invalid {
        time_ns: now_ns,
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{DynamicObstacle, ObstacleType, State};

    fn obstacle(steps: &[u32]) -> DynamicObstacle {
        DynamicObstacle {
            id: 7,
            kind: ObstacleType::Car,
            shapes: vec![Shape::Rectangle {
                length: 4.0,
                width: 2.0,
                orientation: 0.0,
                center: [0.0, 0.0],
            }],
            states: steps
                .iter()
                .map(|&k| State {
                    step: k,
                    position: [k as f64, 0.0],
                    orientation: 0.1 * k as f64,
                    velocity: None,
                    acceleration: None,
                    yaw_rate: None,
                })
                .collect(),
        }
    }

    #[test]
    fn sampling_exact_interpolated_and_outside() {
        let o = obstacle(&[0, 1, 2, 5]);
        let s = sample(&o, 0.1, 0.1).unwrap();
        assert_eq!(s.pos, [1.0, 0.0]);
        assert!(
            (s.v - 10.0).abs() < 1e-9,
            "speed from the finite difference"
        );
        let s = sample(&o, 0.05, 0.04).unwrap();
        assert!((s.pos[0] - 1.25).abs() < 1e-9, "1.25 steps of 0.04 s");
        assert!((s.yaw - 0.125).abs() < 1e-9);
        assert!(sample(&o, 0.3, 0.1).is_none(), "a gap is not recorded");
        assert!(sample(&o, 0.35, 0.1).is_none(), "nor interpolated across");
        assert!(sample(&o, -0.1, 0.1).is_none());
        assert!(sample(&o, 0.6, 0.1).is_none());
        assert!(sample(&o, f64::NAN, 0.1).is_none());
        assert!(sample(&o, 1e300, 0.1).is_none());
    }

    #[test]
    fn initial_history_runs_back_along_the_heading() {
        use crate::model::*;
        let pp = PlanningProblem {
            id: 1,
            initial: InitialState {
                step: 0,
                position: [10.0, 0.0],
                orientation: 0.0,
                velocity: 5.0,
                yaw_rate: 0.0,
                slip_angle: 0.0,
                acceleration: None,
            },
            goals: vec![],
        };
        let h = initial_history(&pp);
        assert_eq!(h.len(), HISTORY);
        assert_eq!(h[HISTORY - 1].x, 10.0);
        assert!((h[0].x - 0.0).abs() < 1e-9, "2 s back at 5 m/s");
        assert!(h.iter().all(|e| e.v == 5.0 && e.y == 0.0));
    }
}

/// Where a static obstacle stands: its first shape (a rectangle's own centre and orientation
/// inside the obstacle's frame; another shape's centre), placed by the obstacle's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticFootprint {
    pub centre: P2,
    /// Radians in `[-π, π]`.
    pub yaw: f64,
    pub length: f64,
    pub width: f64,
}

/// The footprint of a static obstacle (the scene and the evaluation place it the same way).
pub fn static_footprint(o: &StaticObstacle) -> StaticFootprint {
    let shape = o.shapes.first();
    let (length, width) = shape.map_or((MIN_SIZE, MIN_SIZE), Shape::length_width);
    let (off, rot) = match shape {
        Some(Shape::Rectangle {
            orientation,
            center,
            ..
        }) => (*center, *orientation),
        Some(s) => (s.center(), 0.0),
        None => ([0.0, 0.0], 0.0),
    };
    let (sn, cs) = o.state.orientation.sin_cos();
    StaticFootprint {
        centre: [
            o.state.position[0] + off[0] * cs - off[1] * sn,
            o.state.position[1] + off[0] * sn + off[1] * cs,
        ],
        yaw: wrap(o.state.orientation + rot),
        length,
        width,
    }
}
