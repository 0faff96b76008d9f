//! The messages a person looks at, in Foxglove's well-known schemas: the scene (lanes, agents,
//! obstacles, the ego) and the trajectories as `foxglove.SceneUpdate` in one fixed frame, events
//! and dangerous verdicts as `foxglove.Log`, and one JSON line per tick for plots.
//!
//! Built in the recorder's writer thread, never on the tick path.

use foxglove::Encode;
use foxglove::messages::{
    Color, CubePrimitive, LinePrimitive, Log, Point3, Pose, Quaternion, SceneEntity, SceneUpdate,
    Timestamp, Vector3, line_primitive, log,
};
use vigil_interfaces::*;

/// The fixed frame every entity is drawn in: the scene's own local frame.
pub const FRAME: &str = "scene";

/// A Foxglove channel of the recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// `foxglove.SceneUpdate`: agents, obstacles, ego.
    Scene,
    /// `foxglove.SceneUpdate`: the lane centre lines, written when they changed, at most once a
    /// second (a viewer keeps the last one of a topic, also when seeking).
    Lanes,
    /// `foxglove.SceneUpdate`: the trajectory sent to the controller.
    Active,
    /// `foxglove.SceneUpdate`: a plan's candidates (the chosen one thick).
    Candidates,
    /// `foxglove.SceneUpdate`: the monitor's predictions of the surrounding vehicles.
    Predictions,
    /// `foxglove.Log`: events of a tick and dangerous verdicts.
    Log,
    /// JSON (`jsonschema`): one record per tick, for plots.
    Tick,
}

impl View {
    pub const ALL: [View; 7] = [
        View::Scene,
        View::Lanes,
        View::Active,
        View::Candidates,
        View::Predictions,
        View::Log,
        View::Tick,
    ];

    pub fn channel(self) -> &'static str {
        match self {
            View::Scene => "/scene",
            View::Lanes => "/scene/lanes",
            View::Active => "/active",
            View::Candidates => "/plan/candidates",
            View::Predictions => "/verdict/predictions",
            View::Log => "/log",
            View::Tick => "/tick",
        }
    }

    /// Schema name, schema encoding, schema data and message encoding.
    pub fn schema(self) -> (String, String, Vec<u8>, String) {
        let fox = |s: Option<foxglove::Schema>, enc: String| {
            let s = s.expect("Foxglove's well-known schemas are known");
            (s.name, s.encoding, s.data.into_owned(), enc)
        };
        match self {
            View::Scene | View::Lanes | View::Active | View::Candidates | View::Predictions => fox(
                SceneUpdate::get_schema(),
                SceneUpdate::get_message_encoding(),
            ),
            View::Log => fox(Log::get_schema(), Log::get_message_encoding()),
            View::Tick => (
                "vigil.Tick".into(),
                "jsonschema".into(),
                TICK_SCHEMA.as_bytes().to_vec(),
                "json".into(),
            ),
        }
    }
}

const TICK_SCHEMA: &str = r#"{"type":"object","title":"vigil.Tick","properties":{
"tick":{"type":"integer"},"scene_time_s":{"type":"number"},"plan_id":{"type":"integer"},"source":{"type":"string"},
"replan_reason":{"type":"string"},"events":{"type":"array","items":{"type":"string"}},
"source_to_active_ms":{"type":"number","description":"scene published → trajectory sent"},
"speed":{"type":"number"},"jump_position":{"type":"number"}}}"#;

fn stamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

fn pose(x: f32, y: f32, z: f64, yaw: f32) -> Option<Pose> {
    let h = yaw as f64 / 2.0;
    Some(Pose {
        position: Some(Vector3 {
            x: x as f64,
            y: y as f64,
            z,
        }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: h.sin(),
            w: h.cos(),
        }),
    })
}

fn line(
    points: impl Iterator<Item = (f32, f32)>,
    thickness: f64,
    c: Option<Color>,
) -> LinePrimitive {
    LinePrimitive {
        r#type: line_primitive::Type::LineStrip as i32,
        pose: pose(0.0, 0.0, 0.0, 0.0),
        thickness,
        scale_invariant: false,
        points: points
            .map(|(x, y)| Point3 {
                x: x as f64,
                y: y as f64,
                z: 0.05,
            })
            .collect(),
        color: c,
        colors: vec![],
        indices: vec![],
    }
}

fn boxed(x: f32, y: f32, yaw: f32, length: f32, width: f32, c: Option<Color>) -> CubePrimitive {
    CubePrimitive {
        pose: pose(x, y, 0.75, yaw),
        size: Some(Vector3 {
            x: length.max(0.1) as f64,
            y: width.max(0.1) as f64,
            z: 1.5,
        }),
        color: c,
    }
}

fn entity(id: &str, ns: u64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(stamp(ns)),
        frame_id: FRAME.into(),
        id: id.into(),
        ..Default::default()
    }
}

fn encode(m: &impl Encode, out: &mut Vec<u8>) {
    out.clear();
    // Encoding into a growable Vec cannot run out of space.
    let _ = m.encode(out);
}

/// The lane centre lines (route lanes blue).
pub fn lanes(s: &SceneInput, ns: u64, out: &mut Vec<u8>) {
    let mut lanes = entity("lanes", ns);
    let pts = s.lane_points();
    let mut start = 0;
    for i in 1..=pts.len() {
        if i == pts.len() || pts[i].lane_id != pts[start].lane_id {
            let on_route = pts[start].flags & lane_flags::ROUTE != 0;
            let c = if on_route {
                color(0.3, 0.5, 1.0, 0.9)
            } else {
                color(0.6, 0.6, 0.6, 0.6)
            };
            lanes
                .lines
                .push(line(pts[start..i].iter().map(|p| (p.x, p.y)), 0.15, c));
            start = i;
        }
    }
    encode(
        &SceneUpdate {
            deletions: vec![],
            entities: vec![lanes],
        },
        out,
    );
}

/// The road users as drawn: agents, obstacles, the ego.
pub fn scene(s: &SceneInput, ns: u64, out: &mut Vec<u8>) {
    let mut agents = entity("agents", ns);
    for a in s.agents() {
        let h = &a.history[HISTORY - 1];
        if a.valid & (1 << (HISTORY - 1)) == 0 && a.valid != 0 {
            continue;
        }
        agents.cubes.push(boxed(
            h.x,
            h.y,
            h.yaw,
            a.length,
            a.width,
            color(1.0, 0.6, 0.1, 0.8),
        ));
    }
    let mut obstacles = entity("obstacles", ns);
    for o in s.obstacles() {
        obstacles.cubes.push(boxed(
            o.x,
            o.y,
            o.yaw,
            o.length,
            o.width,
            color(0.5, 0.5, 0.5, 0.9),
        ));
    }
    let mut ego = entity("ego", ns);
    let e = s.ego_now();
    ego.cubes.push(boxed(
        e.x,
        e.y,
        e.yaw,
        s.ego.length,
        s.ego.width,
        color(0.1, 0.8, 0.3, 0.9),
    ));
    encode(
        &SceneUpdate {
            deletions: vec![],
            entities: vec![agents, obstacles, ego],
        },
        out,
    );
}

/// The trajectory sent to the controller: green for a plan, red for a stop.
pub fn active(a: &ActiveTrajectory, ns: u64, out: &mut Vec<u8>) {
    let mut e = entity("active", ns);
    let c = if a.source == TrajectorySource::Plan as u8 {
        color(0.1, 0.9, 0.3, 1.0)
    } else {
        color(1.0, 0.1, 0.1, 1.0)
    };
    e.lines.push(line(
        a.trajectory.points().iter().map(|p| (p.x, p.y)),
        0.4,
        c,
    ));
    encode(
        &SceneUpdate {
            deletions: vec![],
            entities: vec![e],
        },
        out,
    );
}

/// A plan's candidates: the chosen one thick, gated ones faint.
pub fn candidates(p: &Plan, ns: u64, out: &mut Vec<u8>) {
    let mut e = entity("candidates", ns);
    let n = (p.num_candidates as usize).min(CANDIDATES);
    for k in 0..n {
        let chosen = k == p.selected as usize && p.status == PlanStatus::Ok as u8;
        let (w, c) = if chosen {
            (0.3, color(0.2, 1.0, 1.0, 1.0))
        } else if p.gates[k] != 0 {
            (0.08, color(0.8, 0.3, 0.3, 0.4))
        } else {
            (0.12, color(0.6, 0.9, 0.9, 0.6))
        };
        e.lines
            .push(line(p.candidates[k].iter().map(|q| (q[0], q[1])), w, c));
    }
    encode(
        &SceneUpdate {
            deletions: vec![],
            entities: vec![e],
        },
        out,
    );
}

/// The monitor's predicted paths of the surrounding vehicles.
pub fn predictions(v: &SafetyVerdict, ns: u64, out: &mut Vec<u8>) {
    let mut e = entity("predictions", ns);
    let n = (v.predictions.num_agents as usize).min(MAX_SV);
    let c = if v.status == VerdictStatus::Danger as u8 {
        color(1.0, 0.2, 0.2, 0.8)
    } else {
        color(1.0, 0.8, 0.2, 0.6)
    };
    // Every fifth point (0.5 s) of each path: what the eye needs, a fifth of the bytes.
    for j in 0..n {
        e.lines.push(line(
            v.predictions.xy[j].iter().step_by(5).map(|q| (q[0], q[1])),
            0.1,
            c,
        ));
    }
    encode(
        &SceneUpdate {
            deletions: vec![],
            entities: vec![e],
        },
        out,
    );
}

/// A log line.
pub fn log_line(level: log::Level, name: &str, message: String, ns: u64, out: &mut Vec<u8>) {
    encode(
        &Log {
            timestamp: Some(stamp(ns)),
            level: level as i32,
            message,
            name: name.into(),
            file: String::new(),
            line: 0,
        },
        out,
    );
}

/// Names of the event bits set in `bits`.
pub fn event_names(bits: u32) -> Vec<&'static str> {
    (0..events::NAMES.len())
        .filter(|b| bits & (1 << b) != 0)
        .map(|b| events::NAMES[b])
        .collect()
}

/// The tick record for plots.
pub fn tick(a: &ActiveTrajectory, h: &Header, out: &mut Vec<u8>) {
    let ms = h
        .between(Stage::Source, Stage::SupervisorOut)
        .map(|ns| ns as f64 / 1e6);
    let v = serde_json::json!({
        "tick": a.tick,
        "scene_time_s": h.scene_time_ns as f64 / 1e9,
        "plan_id": a.plan_id,
        "source": TrajectorySource::try_from(a.source).map_or("?", |s| s.name()),
        "replan_reason": PlanReason::try_from(a.replan_reason).map_or("none", |r| r.name()),
        "events": event_names(a.events),
        "source_to_active_ms": ms,
        "speed": a.trajectory.points().first().map(|p| p.v),
        "jump_position": a.jump_position,
    });
    out.clear();
    // Writing JSON into a Vec cannot fail.
    let _ = serde_json::to_writer(&mut *out, &v);
}
