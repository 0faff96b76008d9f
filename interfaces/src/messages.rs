//! The messages of the wire contract.
//!
//! Every type is `#[repr(C)]`, `Copy`, plain numbers and fixed arrays with explicit counts, so it
//! can live in iceoryx2 shared memory and be read in place by another process. `Pod` (bytemuck)
//! is derived as a compile-time proof that no type has hidden padding: a sample is the same bytes
//! in every process, and a byte-wise copy (the Unix-socket comparison in `vigil bench`) is exact.
//! Enumerations travel as `u8` (see [`crate::enums`]).
//!
//! Every sample carries a [`Header`] as its iceoryx2 user header: sequence number, scene time
//! and the wall-clock stamp of each stage it passed.

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::ZeroCopySend;

use crate::caps::*;

/// Pipeline stages that stamp a [`Header`]; the index into `Header::stamps`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
pub enum Stage {
    /// The scene source published the `SceneInput`.
    Source = 0,
    /// The encoder received it.
    EncoderIn = 1,
    /// The encoder published the `SceneSnapshot`.
    EncoderOut = 2,
    /// The monitor received the snapshot.
    MonitorIn = 3,
    /// The monitor published its `SafetyVerdict`.
    MonitorOut = 4,
    /// The supervisor started the tick.
    SupervisorIn = 5,
    /// The supervisor published a `PlanRequest`.
    RequestOut = 6,
    /// The planner received the request.
    PlannerIn = 7,
    /// The planner published the `Plan`.
    PlannerOut = 8,
    /// The supervisor published the `ActiveTrajectory`.
    SupervisorOut = 9,
}

impl Stage {
    /// All stages in pipeline order.
    pub const ALL: [Stage; STAGES] = [
        Stage::Source,
        Stage::EncoderIn,
        Stage::EncoderOut,
        Stage::MonitorIn,
        Stage::MonitorOut,
        Stage::SupervisorIn,
        Stage::RequestOut,
        Stage::PlannerIn,
        Stage::PlannerOut,
        Stage::SupervisorOut,
    ];
    /// Name used in reports.
    pub fn name(self) -> &'static str {
        [
            "source",
            "encoder_in",
            "encoder_out",
            "monitor_in",
            "monitor_out",
            "supervisor_in",
            "request_out",
            "planner_in",
            "planner_out",
            "supervisor_out",
        ][self as usize]
    }
}

/// The iceoryx2 user header of every sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::Header")]
pub struct Header {
    /// Sequence number of the scene tick this message belongs to (the source's counter).
    pub seq: u64,
    /// Scene time of that tick, nanoseconds on the source's clock.
    pub scene_time_ns: i64,
    /// `CLOCK_MONOTONIC` nanoseconds at each [`Stage`] passed; 0 where not passed.
    pub stamps: [u64; STAGES],
}

impl Header {
    /// A header for tick `seq` at `scene_time_ns`, with no stage stamped.
    pub fn new(seq: u64, scene_time_ns: i64) -> Self {
        Self {
            seq,
            scene_time_ns,
            stamps: [0; STAGES],
        }
    }
    /// Stamp `stage` with the current monotonic time.
    #[inline]
    pub fn stamp(&mut self, stage: Stage) {
        self.stamps[stage as usize] = crate::time::now_ns();
    }
    /// The stamp of `stage`, if it was passed.
    #[inline]
    pub fn at(&self, stage: Stage) -> Option<u64> {
        let v = self.stamps[stage as usize];
        (v != 0).then_some(v)
    }
    /// Take over the stamps `other` has and `self` lacks (the supervisor collects the stamps of
    /// snapshot, verdict and plan into the tick's `ActiveTrajectory`).
    pub fn merge_stamps(&mut self, other: &Header) {
        for (a, b) in self.stamps.iter_mut().zip(other.stamps.iter()) {
            if *a == 0 {
                *a = *b;
            }
        }
    }

    /// Nanoseconds from stage `a` to stage `b`, if both were passed.
    pub fn between(&self, a: Stage, b: Stage) -> Option<u64> {
        Some(self.at(b)?.saturating_sub(self.at(a)?))
    }
}

/// Planar state of a road user at one history step, in the scene's local frame
/// (metres, radians in `[-π, π]`, metres per second).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::AgentState")]
pub struct AgentState {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
    pub vx: f32,
    pub vy: f32,
}

/// The ego vehicle: its size and its recent history (last entry = now).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::EgoInput")]
pub struct EgoInput {
    pub length: f32,
    pub width: f32,
    pub wheelbase: f32,
    /// Longitudinal acceleration now, m/s².
    pub accel: f32,
    /// Front-wheel steering angle now, rad.
    pub steer: f32,
    /// Bit `t` set when `history[t]` is valid; the last step must be.
    pub valid: u32,
    pub history: [AgentState; HISTORY],
}

/// A surrounding road user.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::Agent")]
pub struct Agent {
    /// Track id, stable over the agent's lifetime.
    pub id: u32,
    /// [`crate::AgentKind`].
    pub kind: u8,
    pub _pad: [u8; 3],
    pub length: f32,
    pub width: f32,
    /// Bit `t` set when `history[t]` is valid; the last step must be.
    pub valid: u32,
    pub history: [AgentState; HISTORY],
}

/// A point of a lane centre line. Points of one lane are contiguous and ordered in the
/// direction of travel; `lane_flags::LANE_END` marks the last one.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::LanePoint")]
pub struct LanePoint {
    pub x: f32,
    pub y: f32,
    pub lane_id: u32,
    /// Half of the lane width at this point, metres.
    pub half_width: f32,
    /// Speed limit, m/s.
    pub speed_limit: f32,
    /// [`crate::lane_flags`] bits.
    pub flags: u8,
    /// [`crate::LightState`].
    pub light: u8,
    /// [`crate::LaneKind`].
    pub kind: u8,
    pub _pad: u8,
}

/// A static obstacle: an oriented box.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::Obstacle")]
pub struct Obstacle {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
    pub length: f32,
    pub width: f32,
    /// [`crate::ObstacleKind`].
    pub kind: u32,
}

/// One tick of the world as the scene source sees it: the input of the service.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::SceneInput")]
pub struct SceneInput {
    /// Scene time of each history step, strictly increasing, the last equal to the header's.
    pub history_time_ns: [i64; HISTORY],
    pub ego: EgoInput,
    pub num_agents: u32,
    pub num_lane_points: u32,
    pub num_obstacles: u32,
    pub num_route: u32,
    /// 1 when `goal` is set.
    pub has_goal: u32,
    /// Goal position of the route, scene frame.
    pub goal: [f32; 2],
    pub agents: [Agent; MAX_AGENTS],
    pub lane_points: [LanePoint; MAX_LANE_POINTS],
    pub obstacles: [Obstacle; MAX_OBSTACLES],
    /// Lane ids of the route, in order.
    pub route: [u32; MAX_ROUTE],
    /// Episode counter of the source: a change means a new drive (a new scenario in the
    /// simulator, a re-localisation on the vehicle). Scene time may restart with it, and the
    /// service drops its plan and history.
    pub episode: u32,
    pub _pad: u32,
}

impl SceneInput {
    /// The valid agents.
    pub fn agents(&self) -> &[Agent] {
        &self.agents[..(self.num_agents as usize).min(MAX_AGENTS)]
    }
    /// The valid lane points.
    pub fn lane_points(&self) -> &[LanePoint] {
        &self.lane_points[..(self.num_lane_points as usize).min(MAX_LANE_POINTS)]
    }
    /// The valid obstacles.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles[..(self.num_obstacles as usize).min(MAX_OBSTACLES)]
    }
    /// The route's lane ids.
    pub fn route(&self) -> &[u32] {
        &self.route[..(self.num_route as usize).min(MAX_ROUTE)]
    }
    /// The ego's current state.
    pub fn ego_now(&self) -> &AgentState {
        &self.ego.history[HISTORY - 1]
    }
}

/// The network's view of a scene: padded arrays with masks, positions relative to the ego's
/// current position (`origin`), scene orientation. Built from a `SceneInput` by
/// `vigil_model::features::build`; the same arrays are the training samples of `vigil dataset`
/// (one safetensors tensor per field), so training and serving see identical inputs.
/// Masks are `1.0` / `0.0`; index arrays use `-1` for "none".
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::ModelInput")]
pub struct ModelInput {
    /// Ego position in the scene frame; every position below is relative to it.
    pub origin: [f32; 2],
    pub num_agents: u32,
    pub num_lanes: u32,
    pub num_route: u32,
    pub num_obstacles: u32,
    /// Index into `SceneInput::agents` of each slot; -1 for the ego (slot 0) and empty slots.
    pub agent_index: [i32; MODEL_AGENTS],
    /// Track id of each slot (ego: `u32::MAX`; empty: 0).
    pub agent_id: [u32; MODEL_AGENTS],
    pub agent_xy: [[[f32; 2]; HISTORY]; MODEL_AGENTS],
    pub agent_valid: [[f32; HISTORY]; MODEL_AGENTS],
    /// Current heading α_i: the rotation R_i of the agent's frame σ_i.
    pub agent_yaw: [f32; MODEL_AGENTS],
    pub agent_attr: [[f32; AGENT_ATTR]; MODEL_AGENTS],
    pub agent_mask: [f32; MODEL_AGENTS],
    /// Nearest agents of each agent (slots), nearest first.
    pub aa_index: [[i32; K_AA]; MODEL_AGENTS],
    /// Nearest lane points of each agent (indices into `lane_*`), nearest first.
    pub la_index: [[i32; K_LA]; MODEL_AGENTS],
    /// Nearest obstacles of each agent (indices into `obs_*`), nearest first.
    pub obs_index: [[i32; K_OBS]; MODEL_AGENTS],
    pub lane_xy: [[f32; 2]; MODEL_LANES],
    /// Vector to the next point of the same lane (from the previous one at a lane's end).
    pub lane_dir: [[f32; 2]; MODEL_LANES],
    pub lane_attr: [[f32; LANE_ATTR]; MODEL_LANES],
    pub lane_mask: [f32; MODEL_LANES],
    pub route_xy: [[f32; 2]; MODEL_ROUTE],
    pub route_dir: [[f32; 2]; MODEL_ROUTE],
    pub route_attr: [[f32; ROUTE_ATTR]; MODEL_ROUTE],
    pub route_mask: [f32; MODEL_ROUTE],
    pub obs_xy: [[f32; 2]; MODEL_OBSTACLES],
    pub obs_yaw: [f32; MODEL_OBSTACLES],
    pub obs_size: [[f32; 2]; MODEL_OBSTACLES],
    pub obs_mask: [f32; MODEL_OBSTACLES],
}

/// The encoder's output for one tick: the validated scene, the network's input built from it,
/// and the backbone context. Planner and monitor read it in place from shared memory.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::SceneSnapshot")]
pub struct SceneSnapshot {
    /// The scene the context was computed from (the last good one when this tick's was rejected).
    pub scene: SceneInput,
    /// The network's input (agent slots, neighbourhoods, lanes, route, obstacles).
    pub input: ModelInput,
    /// 1 when this tick's `SceneInput` was rejected and `scene` is the last good one.
    pub scene_rejected: u32,
    /// Microseconds the backbone took.
    pub backbone_us: u32,
    /// Backbone context, laid out `[agent][1 + MODES][HIDDEN]`: node feature then mode features.
    pub features: [f32; SNAPSHOT_FEATURES],
}

/// A point of a trajectory (scene frame). `t` is seconds after the trajectory's `t0_ns`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::TrajPoint")]
pub struct TrajPoint {
    pub t: f32,
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
    /// Speed, m/s.
    pub v: f32,
    /// Longitudinal acceleration, m/s².
    pub a: f32,
    /// Curvature, 1/m.
    pub kappa: f32,
}

/// A fixed-capacity trajectory starting at scene time `t0_ns`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::Trajectory")]
pub struct Trajectory {
    pub t0_ns: i64,
    pub num_points: u32,
    pub _pad: u32,
    pub points: [TrajPoint; TRAJ_POINTS],
    pub _pad2: u32,
}

impl Trajectory {
    /// The valid points.
    pub fn points(&self) -> &[TrajPoint] {
        &self.points[..(self.num_points as usize).min(TRAJ_POINTS)]
    }
    /// Scene time at which the last point is reached.
    pub fn end_ns(&self) -> i64 {
        self.t0_ns
            + self
                .points()
                .last()
                .map_or(0, |p| crate::time::secs_to_ns(p.t as f64))
    }
}

/// The supervisor asks the planner for a plan on a snapshot.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::PlanRequest")]
pub struct PlanRequest {
    pub request_id: u64,
    /// `Header::seq` of the snapshot to plan on.
    pub snapshot_seq: u64,
    /// [`crate::PlanReason`].
    pub reason: u8,
    pub _pad: [u8; 7],
}

/// Predictions of surrounding agents (most confident mode each), scene frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::Predictions")]
pub struct Predictions {
    pub num_agents: u32,
    pub _pad: u32,
    /// Index into the snapshot's `scene.agents` of each prediction.
    pub agent_index: [i32; MAX_SV],
    pub xy: [[[f32; 2]; HORIZON]; MAX_SV],
}

/// The planner's answer to a `PlanRequest`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::Plan")]
pub struct Plan {
    pub plan_id: u64,
    pub request_id: u64,
    pub snapshot_seq: u64,
    /// [`crate::PlanStatus`].
    pub status: u8,
    /// [`crate::PlanReason`] of the request.
    pub reason: u8,
    /// Index of the selected candidate.
    pub selected: u8,
    /// [`crate::Selection`] that chose it.
    pub selection: u8,
    /// Candidates filled: the `MODES` network modes (paper), plus the rule-based ones
    /// (guarded), in that order.
    pub num_candidates: u8,
    pub _pad: [u8; 3],
    /// The selected ego trajectory.
    pub trajectory: Trajectory,
    /// Every candidate's positions, scene frame (under guarded selection: as shaped, i.e. the
    /// path that would be driven).
    pub candidates: [[[f32; 2]; HORIZON]; CANDIDATES],
    /// The network's softmax confidence of each mode (0 for rule-based candidates).
    pub confidence: [f32; CANDIDATES],
    /// Paper: the confidence after the TTC penalty `p_k − α·𝟙(min_i τ_ik < τ0)`; guarded: the
    /// weighted score of the soft terms.
    pub score: [f32; CANDIDATES],
    /// Minimum time to collision of each candidate (paper: against the SV predictions;
    /// guarded: against the observed agents at constant velocity, capped at 3 s), s (∞ → 1e9).
    pub min_ttc: [f32; CANDIDATES],
    /// [`crate::candidate_gates`] bits of each candidate (guarded; 0 under paper).
    pub gates: [u8; CANDIDATES],
    pub _pad2: [u8; 4],
    pub predictions: Predictions,
}

/// [`SafetyVerdict::probe_agent`] of a snapshot without SVs: the monitor's drivable-area check
/// found the probe's ego, placed far off every lane, outside them.
pub const PROBE_OFFROAD: i32 = -2;

/// How far from the ego the drivable-area probe places its ego, m: beyond any lane a snapshot
/// carries.
pub const PROBE_OFFROAD_M: f32 = 10_000.0;

/// The monitor's judgement of the active trajectory on a snapshot.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::SafetyVerdict")]
pub struct SafetyVerdict {
    /// `Header::seq` of the snapshot checked.
    pub snapshot_seq: u64,
    /// Tick of the `ActiveTrajectory` checked.
    pub active_tick: u64,
    /// Plan id of the checked trajectory (0 for a fallback).
    pub plan_id: u64,
    /// [`crate::VerdictStatus`].
    pub status: u8,
    /// [`crate::danger`] bits.
    pub flags: u8,
    /// [`crate::PredictionKind`] used.
    pub prediction: u8,
    pub _pad: u8,
    /// Index into `scene.agents` of the agent most in conflict (-1 when none).
    pub conflict_agent: i32,
    /// Minimum time to collision along the plan, s (1e9 when none).
    pub min_ttc: f32,
    /// Time along the plan of the first predicted collision, s (1e9 when none).
    pub collision_time: f32,
    /// Seconds of plan left ahead of the snapshot's time.
    pub remaining: f32,
    /// The known-answer probe's result: the scene index of the agent the monitor's checks found
    /// in conflict with an ego standing on the snapshot's first model agent (`input.agent_index[1]`);
    /// without an SV, [`PROBE_OFFROAD`] when its drivable-area check found an ego placed far off
    /// the scene's lanes outside them; -1 when there was nothing to probe (no SV, no lane) or the
    /// checks found nothing (a monitor whose checks or output are stuck at "all clear"). The
    /// supervisor holds it to what the snapshot says it must be.
    pub probe_agent: i32,
    pub predictions: Predictions,
}

/// The trajectory the vehicle's controller tracks, published once per tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::ActiveTrajectory")]
pub struct ActiveTrajectory {
    /// `Header::seq` of the tick.
    pub tick: u64,
    /// Plan the trajectory comes from (0 for a fallback built from no plan).
    pub plan_id: u64,
    /// [`crate::TrajectorySource`].
    pub source: u8,
    /// [`crate::PlanReason`] when this tick replanned, else 255.
    pub replan_reason: u8,
    /// The workers the `WORKER_*` bits of `events` are about: bit `1 << WorkerKind` each (so a
    /// fault on one worker is not credited to a failure of another).
    pub workers: u8,
    pub _pad: u8,
    /// [`crate::events`] bits.
    pub events: u32,
    /// Scene time up to which the trajectory may be followed with nothing newer, ns: one tick
    /// and a half after its start (the next one is due a tick later, late by up to half a
    /// tick). Past it the controller brakes along it (`vigil_guard`); it ends at standstill
    /// in any case, so a controller that only drives it out still comes to rest.
    pub valid_until_ns: i64,
    /// Jumps at a replan between the previous and the new trajectory at the stitch point.
    pub jump_position: f32,
    pub jump_heading: f32,
    pub jump_curvature: f32,
    pub _pad2: [u8; 4],
    pub trajectory: Trajectory,
}

/// Liveness and counters of a process, published periodically.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::Heartbeat")]
pub struct Heartbeat {
    /// [`crate::WorkerKind`].
    pub worker: u8,
    /// [`crate::WorkerState`].
    pub state: u8,
    pub _pad: [u8; 2],
    pub pid: u32,
    /// Ticks (or requests) processed.
    pub processed: u64,
    /// Inputs rejected (bad scenes, unknown snapshots).
    pub rejected: u64,
    /// Errors while processing.
    pub errors: u64,
    /// Faults currently applied to this worker's outputs ([`crate::FaultKind`] bits).
    pub faults_active: u32,
    pub _pad2: u32,
}

/// A fault for a worker to apply to its own outputs (delivered by `vigil fault`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::FaultCommand")]
pub struct FaultCommand {
    pub id: u64,
    /// [`crate::WorkerKind`] the command is for.
    pub target: u8,
    /// [`crate::FaultKind`].
    pub kind: u8,
    pub _pad: [u8; 2],
    /// Delay in milliseconds (`Delay`).
    pub delay_ms: u32,
    /// Outputs affected (`Drop`, `Corrupt`); 0 means for `duration_ms`.
    pub count: u32,
    /// How long the fault lasts, milliseconds (0: until `count` outputs were affected).
    pub duration_ms: u32,
}

/// What a recorder (`vigil record`) has written so far, published after each
/// `ActiveTrajectory` it wrote. A lockstep source that records waits for the tick it just drove
/// to appear here, so a recording of a run faster than real time is complete; nothing in the
/// stack reads it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Zeroable, Pod)]
#[type_name("vigil::RecorderStatus")]
pub struct RecorderStatus {
    /// Scenes written.
    pub scenes: u64,
    /// Tick of the last `ActiveTrajectory` written (`u64::MAX` before the first).
    pub last_active_tick: u64,
    /// Messages lost so far (pool empty, or overwritten in the subscriber's queue).
    pub dropped: u64,
}
