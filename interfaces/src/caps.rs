//! Capacities of the wire contract, in one place.
//!
//! Every message is fixed-size, so these numbers decide both what a scene may contain and how
//! much shared memory each service needs. The model's own dimensions (`HIDDEN`, `MODES`,
//! `MODEL_AGENTS`) live here too because the encoder writes the backbone output straight into a
//! `SceneSnapshot`; the model loader refuses a `model.json` that disagrees with them.

/// Surrounding agents (vehicles, pedestrians, cyclists) a `SceneInput` can carry.
pub const MAX_AGENTS: usize = 64;
/// History steps including the current one: 2 s at 0.1 s.
pub const HISTORY: usize = 21;
/// Future steps the network predicts and plans: 8 s at 0.1 s.
pub const HORIZON: usize = 80;
/// The step of history and horizon, seconds.
pub const DT: f32 = 0.1;
/// The step of history and horizon, nanoseconds.
pub const DT_NS: i64 = 100_000_000;
/// Lane centre-line points a scene can carry (about 2 km of lane at 2 m spacing).
pub const MAX_LANE_POINTS: usize = 1024;
/// Static obstacles (parked vehicles, cones, debris).
pub const MAX_OBSTACLES: usize = 32;
/// Lane ids on the ego's route.
pub const MAX_ROUTE: usize = 64;
/// Trajectory modes decoded per agent.
pub const MODES: usize = 6;
/// Rule-based candidates of the guarded selection (route centre line at several speeds).
pub const RULE_CANDIDATES: usize = 6;
/// Candidates a plan carries: the network's modes, then the rule-based ones.
pub const CANDIDATES: usize = MODES + RULE_CANDIDATES;
/// Surrounding vehicles the network decodes (the nearest within `SV_RADIUS`).
pub const MAX_SV: usize = 32;
/// Agents the network sees: the ego plus `MAX_SV`.
pub const MODEL_AGENTS: usize = 1 + MAX_SV;
/// Radius around the ego within which surrounding agents enter the network, metres.
pub const SV_RADIUS: f32 = 60.0;
/// Hidden width of the network.
pub const HIDDEN: usize = 64;
/// Lane points the network sees (the nearest to the ego).
pub const MODEL_LANES: usize = 256;
/// Route points the network sees (along the route, from just behind the ego forward).
pub const MODEL_ROUTE: usize = 64;
/// Static obstacles the network sees (the nearest to the ego).
pub const MODEL_OBSTACLES: usize = 16;
/// Agent–agent neighbours per agent (backbone and decoder interaction).
pub const K_AA: usize = 8;
/// Lane points per agent in the backbone's lane–agent attention.
pub const K_LA: usize = 16;
/// Obstacles per agent in the decoder's local fusion.
pub const K_OBS: usize = 4;
/// Agent attributes: length, width, is_vehicle, is_pedestrian, is_cyclist.
pub const AGENT_ATTR: usize = 5;
/// Lane-point attributes: route, intersection, crosswalk, green, yellow, red,
/// speed_limit/10, half_width/2.
pub const LANE_ATTR: usize = 8;
/// Route-point attributes: green, yellow, red, speed_limit/10, stop_line.
pub const ROUTE_ATTR: usize = 5;
/// Radius of agent–agent neighbourhoods, metres.
pub const AA_RADIUS: f32 = 50.0;
/// Radius of lane–agent neighbourhoods, metres.
pub const LA_RADIUS: f32 = 30.0;
/// Radius of agent–obstacle neighbourhoods, metres.
pub const OBS_RADIUS: f32 = 30.0;
/// Steps the decoder emits per autoregressive iteration (0.5 s).
pub const CHUNK: usize = 5;
/// Autoregressive iterations over the horizon.
pub const CHUNKS: usize = HORIZON / CHUNK;
/// Points of a trajectory: the current state plus `HORIZON` future steps.
pub const TRAJ_POINTS: usize = HORIZON + 1;
/// Floats of backbone context in a snapshot: per agent one node feature and `MODES` mode features.
pub const SNAPSHOT_FEATURES: usize = MODEL_AGENTS * (MODES + 1) * HIDDEN;
/// Number of pipeline stages that stamp a message (see [`crate::Stage`]).
pub const STAGES: usize = 10;

const _: () = assert!(
    HISTORY <= 32,
    "agent validity is a u32 bit mask over the history"
);
const _: () = assert!(
    MAX_SV < MAX_AGENTS,
    "the network must not see more agents than a scene carries"
);
const _: () = assert!(
    HORIZON.is_multiple_of(5),
    "the decoder emits the horizon in chunks of 5 steps"
);
