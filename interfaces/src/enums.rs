//! Small enumerations carried on the wire as `u8`.
//!
//! A message in shared memory may be corrupt (that is one of the faults vigil is tested
//! against), and an out-of-range byte in a Rust `enum` field is undefined behaviour. So messages
//! store the raw `u8` and readers convert with `TryFrom`, which names the bad value.

use thiserror::Error;

/// A byte that is not a known value of an enumeration.
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
#[error("{value} is not a valid {kind}")]
pub struct BadEnum {
    pub kind: &'static str,
    pub value: u8,
}

macro_rules! wire_enum {
    ($(#[$m:meta])* $name:ident { $($var:ident = $val:expr => $label:expr),+ $(,)? }) => {
        $(#[$m])*
        #[repr(u8)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum $name { $($var = $val),+ }
        impl $name {
            /// Every value, in wire order.
            pub const ALL: &'static [$name] = &[$($name::$var),+];
            /// The lower-case name used in reports and on the command line.
            pub fn name(self) -> &'static str {
                match self { $($name::$var => $label),+ }
            }
            /// The value whose `name()` is `s`.
            pub fn from_name(s: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|v| v.name() == s)
            }
        }
        impl TryFrom<u8> for $name {
            type Error = BadEnum;
            fn try_from(v: u8) -> Result<Self, BadEnum> {
                match v {
                    $(x if x == $val => Ok($name::$var),)+
                    _ => Err(BadEnum { kind: stringify!($name), value: v }),
                }
            }
        }
        impl From<$name> for u8 {
            fn from(v: $name) -> u8 { v as u8 }
        }
        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result { f.write_str(self.name()) }
        }
    };
}

wire_enum!(
    /// What kind of road user an agent is.
    AgentKind { Vehicle = 0 => "vehicle", Pedestrian = 1 => "pedestrian", Cyclist = 2 => "cyclist", Unknown = 3 => "unknown" }
);
wire_enum!(
    /// Traffic-light state governing a lane point.
    LightState { None = 0 => "none", Green = 1 => "green", Yellow = 2 => "yellow", Red = 3 => "red", Unknown = 4 => "unknown" }
);
wire_enum!(
    /// What a lane point belongs to.
    LaneKind { Lane = 0 => "lane", Connector = 1 => "connector", Crosswalk = 2 => "crosswalk", Shoulder = 3 => "shoulder" }
);
wire_enum!(
    /// Kind of a static obstacle.
    ObstacleKind { Parked = 0 => "parked", Static = 1 => "static" }
);
wire_enum!(
    /// Why the supervisor asked for a plan.
    PlanReason { Startup = 0 => "startup", Periodic = 1 => "periodic", Safety = 2 => "safety", Deviation = 3 => "deviation", InvalidPlan = 4 => "invalid_plan", Watchdog = 5 => "watchdog" }
);
wire_enum!(
    /// Outcome of a planning request.
    PlanStatus { Ok = 0 => "ok", ModelError = 1 => "model_error", StaleSnapshot = 2 => "stale_snapshot", NoSafeCandidate = 3 => "no_safe_candidate" }
);
wire_enum!(
    /// The monitor's judgement of the active trajectory.
    VerdictStatus { Safe = 0 => "safe", Danger = 1 => "danger", NoTrajectory = 2 => "no_trajectory" }
);
wire_enum!(
    /// Which prediction the monitor checked against (`monitor.prediction`).
    PredictionKind { Cmp = 0 => "cmp", Mpp = 1 => "mpp" }
);
wire_enum!(
    /// Where an active trajectory came from.
    TrajectorySource { Plan = 0 => "plan", ComfortStop = 1 => "comfort_stop", EmergencyStop = 2 => "emergency_stop" }
);
wire_enum!(
    /// The processes of a stack.
    WorkerKind { Encoder = 0 => "encoder", Planner = 1 => "planner", Monitor = 2 => "monitor", Supervisor = 3 => "supervisor", Source = 4 => "source" }
);
wire_enum!(
    /// Health of a process as it reports it in its heartbeat (`Standby`: a warm spare, model
    /// loaded and ports open, that publishes nothing until the supervisor promotes it).
    WorkerState { Starting = 0 => "starting", Running = 1 => "running", Degraded = 2 => "degraded", Stopping = 3 => "stopping", Failed = 4 => "failed", Standby = 5 => "standby" }
);
wire_enum!(
    /// What a `FaultCommand` asks a worker to do to its own outputs.
    FaultKind { Delay = 0 => "delay", Drop = 1 => "drop", Corrupt = 2 => "corrupt", Clear = 3 => "clear", Lie = 4 => "lie" }
);

wire_enum!(
    /// How the planner chose among its candidates (`planner.selection`).
    Selection { Paper = 0 => "paper", Guarded = 1 => "guarded" }
);

/// Why a planner candidate was gated out under guarded selection (bits of `Plan::gates`).
pub mod candidate_gates {
    /// Shaping could not make it a full trajectory.
    pub const INFEASIBLE: u8 = 1 << 0;
    /// Its footprint leaves the drivable area (beyond the margin, and worse than now).
    pub const OFFROAD: u8 = 1 << 1;
    /// It overlaps a static obstacle.
    pub const OBSTACLE: u8 = 1 << 2;
    /// It collides with a likely predicted mode of a surrounding vehicle.
    pub const PREDICTED: u8 = 1 << 3;
    /// It collides with an observed agent moved at constant velocity.
    pub const OBSERVED: u8 = 1 << 4;
    /// Names of the bits, in bit order.
    pub const NAMES: [&str; 5] = ["infeasible", "offroad", "obstacle", "predicted", "observed"];
}

/// Bits of `SafetyVerdict::flags`: which checks found danger.
pub mod danger {
    /// Oriented footprints of ego and an agent overlap along the plan.
    pub const COLLISION: u8 = 1 << 0;
    /// Time to collision below the threshold.
    pub const TTC: u8 = 1 << 1;
    /// The plan leaves the drivable area.
    pub const OFFROAD: u8 = 1 << 2;
    /// Too little plan remains ahead of the ego.
    pub const SHORT: u8 = 1 << 3;
    /// A static obstacle lies on the plan.
    pub const OBSTACLE: u8 = 1 << 4;
}

/// Bits of `ActiveTrajectory::events`: what happened in the tick that produced it.
pub mod events {
    /// A new plan was adopted this tick.
    pub const REPLANNED: u32 = 1 << 0;
    /// The requested plan missed its deadline.
    pub const PLAN_DEADLINE_MISS: u32 = 1 << 1;
    /// The monitor verdict missed its deadline.
    pub const VERDICT_DEADLINE_MISS: u32 = 1 << 2;
    /// The snapshot missed its deadline.
    pub const SNAPSHOT_DEADLINE_MISS: u32 = 1 << 3;
    /// A plan arrived but failed validation.
    pub const PLAN_INVALID: u32 = 1 << 4;
    /// The trajectory is a minimal-risk fallback.
    pub const FALLBACK: u32 = 1 << 5;
    /// The scene of this tick was rejected; the last good scene was used.
    pub const SCENE_REJECTED: u32 = 1 << 6;
    /// A worker was restarted during this tick.
    pub const WORKER_RESTARTED: u32 = 1 << 7;
    /// The monitor reported danger this tick.
    pub const DANGER: u32 = 1 << 8;
    /// The watchdog found a worker dead or hung this tick (it is being restarted).
    pub const WORKER_FAILED: u32 = 1 << 9;
    /// A worker reached its restart limit and is no longer restarted.
    pub const WORKER_GIVEN_UP: u32 = 1 << 10;
    /// The planner found no candidate that passed its gates: the vehicle stops.
    pub const NO_SAFE_PLAN: u32 = 1 << 11;
    /// A valid plan failed the supervisor's own network-free check and was refused.
    pub const PLAN_UNSAFE: u32 = 1 << 12;
    /// The supervisor's own watch found the followed plan in conflict with an observed agent
    /// ahead (constant velocity, `fallback.watch_cv`): a danger, whatever the monitor said.
    pub const WATCH_CONFLICT: u32 = 1 << 13;
    /// A verdict, plan, snapshot or heartbeat from a process this supervisor did not spawn was
    /// ignored.
    pub const FOREIGN_SAMPLE: u32 = 1 << 14;
    /// The encoder's snapshot was not of this tick's scene (an old one relabelled): the tick
    /// was served without planning or checking on it.
    pub const STALE_SNAPSHOT: u32 = 1 << 15;
    /// An agent observed close to the ego in the last scene is missing from this one (not gone
    /// out of range nor crowded out by the capacity): the supervisor keeps it at constant
    /// velocity for its own checks (`fallback.lost_keep_ms`).
    pub const AGENT_LOST: u32 = 1 << 16;
    /// Publishing or receiving failed in this tick or since the last answer (an iceoryx2
    /// error: a port that cannot connect, a loan refused); the supervisor went on, and the tick
    /// may have been served on less than it needed.
    pub const IPC_ERROR: u32 = 1 << 17;

    /// The name of each bit, by bit index (logs, recordings).
    pub const NAMES: [&str; 18] = [
        "replanned",
        "plan_deadline_miss",
        "verdict_deadline_miss",
        "snapshot_deadline_miss",
        "plan_invalid",
        "fallback",
        "scene_rejected",
        "worker_restarted",
        "danger",
        "worker_failed",
        "worker_given_up",
        "no_safe_plan",
        "plan_unsafe",
        "watch_conflict",
        "foreign_sample",
        "stale_snapshot",
        "agent_lost",
        "ipc_error",
    ];
}

/// Bits of `LanePoint::flags`.
pub mod lane_flags {
    /// The lane is on the ego's route.
    pub const ROUTE: u8 = 1 << 0;
    /// The lane lies inside an intersection.
    pub const INTERSECTION: u8 = 1 << 1;
    /// Last point of its lane (the next point starts another lane).
    pub const LANE_END: u8 = 1 << 2;
    /// The lane has a stop line at its end.
    pub const STOP_LINE: u8 = 1 << 3;
}

#[cfg(test)]
mod tests {
    use super::events::*;

    #[test]
    fn each_event_bit_has_its_own_name() {
        let named = [
            (REPLANNED, "replanned"),
            (PLAN_DEADLINE_MISS, "plan_deadline_miss"),
            (VERDICT_DEADLINE_MISS, "verdict_deadline_miss"),
            (SNAPSHOT_DEADLINE_MISS, "snapshot_deadline_miss"),
            (PLAN_INVALID, "plan_invalid"),
            (FALLBACK, "fallback"),
            (SCENE_REJECTED, "scene_rejected"),
            (WORKER_RESTARTED, "worker_restarted"),
            (DANGER, "danger"),
            (WORKER_FAILED, "worker_failed"),
            (WORKER_GIVEN_UP, "worker_given_up"),
            (NO_SAFE_PLAN, "no_safe_plan"),
            (PLAN_UNSAFE, "plan_unsafe"),
            (WATCH_CONFLICT, "watch_conflict"),
            (FOREIGN_SAMPLE, "foreign_sample"),
            (STALE_SNAPSHOT, "stale_snapshot"),
            (AGENT_LOST, "agent_lost"),
            (IPC_ERROR, "ipc_error"),
        ];
        for (bit, name) in named {
            assert_eq!(NAMES[bit.trailing_zeros() as usize], name);
        }
    }
}
