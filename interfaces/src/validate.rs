//! Validation of `SceneInput`: the gate between the scene source and the network.
//!
//! A scene that fails is rejected with a [`SceneError`] naming the field; the encoder logs it,
//! counts it and keeps running on the last good scene. Validation allocates nothing on the good
//! path (it runs every tick); the field name is built only when printed.

use core::fmt;

use thiserror::Error;

use crate::caps::*;
use crate::enums::{AgentKind, LaneKind, LightState, ObstacleKind};
use crate::messages::{AgentState, Header, SceneInput};

/// Longest plausible road user, metres (a truck with trailer).
pub const MAX_LENGTH: f32 = 40.0;
/// Widest plausible road user or lane half-width, metres.
pub const MAX_WIDTH: f32 = 6.0;
/// Largest plausible coordinate of the local scene frame, metres.
pub const MAX_COORD: f32 = 1.0e6;
/// Largest plausible speed, m/s.
pub const MAX_SPEED: f32 = 100.0;
/// Tolerated deviation of a history step from `DT`, as a fraction.
pub const STEP_TOLERANCE: f64 = 0.25;

/// Names a field of a `SceneInput`, e.g. `agents[3].history[20].yaw`, without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    pub root: &'static str,
    pub index: Option<u32>,
    pub sub: &'static str,
    pub sub_index: Option<u32>,
    pub leaf: &'static str,
}

impl Field {
    const fn new(root: &'static str) -> Self {
        Self {
            root,
            index: None,
            sub: "",
            sub_index: None,
            leaf: "",
        }
    }
    const fn at(mut self, i: usize) -> Self {
        self.index = Some(i as u32);
        self
    }
    const fn sub(mut self, sub: &'static str) -> Self {
        self.sub = sub;
        self
    }
    const fn sub_at(mut self, sub: &'static str, j: usize) -> Self {
        self.sub = sub;
        self.sub_index = Some(j as u32);
        self
    }
    const fn leaf(mut self, leaf: &'static str) -> Self {
        self.leaf = leaf;
        self
    }
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.root)?;
        if let Some(i) = self.index {
            write!(f, "[{i}]")?;
        }
        if !self.sub.is_empty() {
            write!(f, ".{}", self.sub)?;
        }
        if let Some(j) = self.sub_index {
            write!(f, "[{j}]")?;
        }
        if !self.leaf.is_empty() {
            write!(f, ".{}", self.leaf)?;
        }
        Ok(())
    }
}

/// Why a `SceneInput` was rejected.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum SceneError {
    #[error("{field} is not finite ({value})")]
    NonFinite { field: Field, value: f32 },
    #[error("{field} = {value} is out of range")]
    OutOfRange { field: Field, value: f32 },
    #[error("{field} = {count} exceeds the capacity {capacity}")]
    OverCapacity {
        field: Field,
        count: u32,
        capacity: u32,
    },
    #[error("{field} = {value} must be positive")]
    NonPositiveSize { field: Field, value: f32 },
    #[error("{field} = {value} is larger than any road user ({max} m)")]
    ImpossibleSize { field: Field, value: f32, max: f32 },
    #[error("{field} = {value} rad is outside [-π, π]")]
    HeadingOutOfRange { field: Field, value: f32 },
    #[error("{field}: time {now_ns} ns does not come after {prev_ns} ns")]
    TimeNotIncreasing {
        field: Field,
        prev_ns: i64,
        now_ns: i64,
    },
    #[error("{field}: time {now_ns} ns repeats the previous one")]
    TimeRepeated { field: Field, now_ns: i64 },
    #[error(
        "{field}: time jumps {step_ns} ns ahead of the last accepted scene (at most {max_ns} ns; a new time line is taken after {RESYNC_SCENES} consistent scenes)"
    )]
    TimeJump {
        field: Field,
        step_ns: i64,
        max_ns: i64,
    },
    #[error(
        "{field}: scene time runs {lead_ns} ns ahead of the time the scenes arrived (at most {max_ns} ns; a new time line is taken after {RESYNC_SCENES} consistent scenes)"
    )]
    ClockAhead {
        field: Field,
        lead_ns: i64,
        max_ns: i64,
    },
    #[error(
        "episode {episode} starts {scenes} scenes after the last change (at least {MIN_EPISODE_SCENES})"
    )]
    EpisodeTooSoon { episode: u32, scenes: u32 },
    #[error("{field}: step of {step_ns} ns is not the {DT_NS} ns history step")]
    BadStep { field: Field, step_ns: i64 },
    #[error(
        "history_time_ns ends at {history_end_ns} ns, not at the scene time {scene_time_ns} ns"
    )]
    HistoryNotCurrent {
        history_end_ns: i64,
        scene_time_ns: i64,
    },
    #[error("{field}: the current history step is not marked valid")]
    NotValidNow { field: Field },
    #[error("{field} = {value} is not a known value")]
    BadEnum { field: Field, value: u32 },
    #[error("{field}: moved {distance:.1} m in one step ({speed:.0} m/s): a teleport, not motion")]
    Teleport {
        field: Field,
        distance: f32,
        speed: f32,
    },
    #[error("{field}: lane id {lane_id} is not among the lane points")]
    UnknownLane { field: Field, lane_id: u32 },
}

impl SceneError {
    /// The field the error names.
    pub fn field(&self) -> Option<Field> {
        use SceneError::*;
        match *self {
            NonFinite { field, .. }
            | OutOfRange { field, .. }
            | OverCapacity { field, .. }
            | NonPositiveSize { field, .. }
            | ImpossibleSize { field, .. }
            | HeadingOutOfRange { field, .. }
            | TimeNotIncreasing { field, .. }
            | TimeRepeated { field, .. }
            | BadStep { field, .. }
            | NotValidNow { field }
            | BadEnum { field, .. }
            | Teleport { field, .. }
            | UnknownLane { field, .. } => Some(field),
            TimeJump { field, .. } | ClockAhead { field, .. } => Some(field),
            HistoryNotCurrent { .. } | EpisodeTooSoon { .. } => None,
        }
    }
}

fn finite(field: Field, v: f32) -> Result<(), SceneError> {
    if !v.is_finite() {
        return Err(SceneError::NonFinite { field, value: v });
    }
    Ok(())
}

fn coord(field: Field, v: f32) -> Result<(), SceneError> {
    finite(field, v)?;
    if v.abs() > MAX_COORD {
        return Err(SceneError::OutOfRange { field, value: v });
    }
    Ok(())
}

fn heading(field: Field, v: f32) -> Result<(), SceneError> {
    finite(field, v)?;
    // Allow a rounding hair beyond π: a source that wraps with f64 and stores f32 lands there.
    if v.abs() > core::f32::consts::PI + 1e-5 {
        return Err(SceneError::HeadingOutOfRange { field, value: v });
    }
    Ok(())
}

fn size(field: Field, v: f32, max: f32) -> Result<(), SceneError> {
    finite(field, v)?;
    if v <= 0.0 {
        return Err(SceneError::NonPositiveSize { field, value: v });
    }
    if v > max {
        return Err(SceneError::ImpossibleSize {
            field,
            value: v,
            max,
        });
    }
    Ok(())
}

fn count(field: Field, n: u32, cap: usize) -> Result<(), SceneError> {
    if n as usize > cap {
        return Err(SceneError::OverCapacity {
            field,
            count: n,
            capacity: cap as u32,
        });
    }
    Ok(())
}

fn state(base: Field, t: usize, s: &AgentState) -> Result<(), SceneError> {
    let f = |leaf| base.sub_at("history", t).leaf(leaf);
    coord(f("x"), s.x)?;
    coord(f("y"), s.y)?;
    heading(f("yaw"), s.yaw)?;
    for (leaf, v) in [("vx", s.vx), ("vy", s.vy)] {
        finite(f(leaf), v)?;
        if v.abs() > MAX_SPEED {
            return Err(SceneError::OutOfRange {
                field: f(leaf),
                value: v,
            });
        }
    }
    Ok(())
}

fn history(
    base: Field,
    valid: u32,
    hist: &[AgentState; HISTORY],
    times: &[i64; HISTORY],
) -> Result<(), SceneError> {
    if valid & (1 << (HISTORY - 1)) == 0 {
        return Err(SceneError::NotValidNow {
            field: base.sub("valid"),
        });
    }
    let mut prev: Option<usize> = None;
    for (t, s) in hist.iter().enumerate() {
        if valid & (1 << t) == 0 {
            continue;
        }
        state(base, t, s)?;
        if let Some(p) = prev {
            // Positions of consecutive valid steps must be reachable at a plausible speed.
            let q = &hist[p];
            let d = ((s.x - q.x).powi(2) + (s.y - q.y).powi(2)).sqrt();
            let dt = ((times[t] - times[p]) as f64 * 1e-9) as f32;
            if dt > 0.0 && d / dt > MAX_SPEED {
                return Err(SceneError::Teleport {
                    field: base.sub_at("history", t),
                    distance: d,
                    speed: d / dt,
                });
            }
        }
        prev = Some(t);
    }
    Ok(())
}

/// Checks a scene on its own and against the time of the previous accepted scene
/// (`prev_time_ns`, `None` for the first). `header.scene_time_ns` is the scene's time.
pub fn validate_scene(
    header: &Header,
    scene: &SceneInput,
    prev_time_ns: Option<i64>,
) -> Result<(), SceneError> {
    let now = header.scene_time_ns;
    if let Some(prev) = prev_time_ns {
        let field = Field::new("header").leaf("scene_time_ns");
        if now == prev {
            return Err(SceneError::TimeRepeated { field, now_ns: now });
        }
        if now < prev {
            return Err(SceneError::TimeNotIncreasing {
                field,
                prev_ns: prev,
                now_ns: now,
            });
        }
    }
    let times = &scene.history_time_ns;
    for t in 1..HISTORY {
        let field = Field::new("history_time_ns").at(t);
        // Exact: the difference of two arbitrary i64 times does not fit an i64.
        let step = times[t] as i128 - times[t - 1] as i128;
        if step == 0 {
            return Err(SceneError::TimeRepeated {
                field,
                now_ns: times[t],
            });
        }
        if step < 0 {
            return Err(SceneError::TimeNotIncreasing {
                field,
                prev_ns: times[t - 1],
                now_ns: times[t],
            });
        }
        if ((step - DT_NS as i128) as f64).abs() > STEP_TOLERANCE * DT_NS as f64 {
            return Err(SceneError::BadStep {
                field,
                step_ns: step.min(i64::MAX as i128) as i64,
            });
        }
    }
    if times[HISTORY - 1] != now {
        return Err(SceneError::HistoryNotCurrent {
            history_end_ns: times[HISTORY - 1],
            scene_time_ns: now,
        });
    }

    count(Field::new("num_agents"), scene.num_agents, MAX_AGENTS)?;
    count(
        Field::new("num_lane_points"),
        scene.num_lane_points,
        MAX_LANE_POINTS,
    )?;
    count(
        Field::new("num_obstacles"),
        scene.num_obstacles,
        MAX_OBSTACLES,
    )?;
    count(Field::new("num_route"), scene.num_route, MAX_ROUTE)?;

    let ego = &scene.ego;
    let e = Field::new("ego");
    size(e.leaf("length"), ego.length, MAX_LENGTH)?;
    size(e.leaf("width"), ego.width, MAX_WIDTH)?;
    size(e.leaf("wheelbase"), ego.wheelbase, MAX_LENGTH)?;
    finite(e.leaf("accel"), ego.accel)?;
    finite(e.leaf("steer"), ego.steer)?;
    history(e, ego.valid, &ego.history, times)?;

    for (i, a) in scene.agents().iter().enumerate() {
        let f = Field::new("agents").at(i);
        if AgentKind::try_from(a.kind).is_err() {
            return Err(SceneError::BadEnum {
                field: f.leaf("kind"),
                value: a.kind as u32,
            });
        }
        size(f.leaf("length"), a.length, MAX_LENGTH)?;
        size(f.leaf("width"), a.width, MAX_WIDTH)?;
        history(f, a.valid, &a.history, times)?;
    }
    for (i, p) in scene.lane_points().iter().enumerate() {
        let f = Field::new("lane_points").at(i);
        coord(f.leaf("x"), p.x)?;
        coord(f.leaf("y"), p.y)?;
        size(f.leaf("half_width"), p.half_width, MAX_WIDTH)?;
        finite(f.leaf("speed_limit"), p.speed_limit)?;
        if !(0.0..=MAX_SPEED).contains(&p.speed_limit) {
            return Err(SceneError::OutOfRange {
                field: f.leaf("speed_limit"),
                value: p.speed_limit,
            });
        }
        if LightState::try_from(p.light).is_err() {
            return Err(SceneError::BadEnum {
                field: f.leaf("light"),
                value: p.light as u32,
            });
        }
        if LaneKind::try_from(p.kind).is_err() {
            return Err(SceneError::BadEnum {
                field: f.leaf("kind"),
                value: p.kind as u32,
            });
        }
    }
    for (i, o) in scene.obstacles().iter().enumerate() {
        let f = Field::new("obstacles").at(i);
        coord(f.leaf("x"), o.x)?;
        coord(f.leaf("y"), o.y)?;
        heading(f.leaf("yaw"), o.yaw)?;
        size(f.leaf("length"), o.length, MAX_LENGTH)?;
        size(f.leaf("width"), o.width, MAX_LENGTH)?;
        if ObstacleKind::try_from(o.kind.min(255) as u8).is_err() || o.kind > 255 {
            return Err(SceneError::BadEnum {
                field: f.leaf("kind"),
                value: o.kind,
            });
        }
    }
    for (i, &id) in scene.route().iter().enumerate() {
        if !scene.lane_points().iter().any(|p| p.lane_id == id) {
            return Err(SceneError::UnknownLane {
                field: Field::new("route").at(i),
                lane_id: id,
            });
        }
    }
    if scene.has_goal != 0 {
        coord(Field::new("goal").at(0), scene.goal[0])?;
        coord(Field::new("goal").at(1), scene.goal[1])?;
    }
    Ok(())
}

/// Largest step of scene time between two accepted scenes of an episode, ns (10 ticks: a
/// source may skip a few, but one future-dated scene must not carry the time line away).
pub const MAX_SCENE_STEP_NS: i64 = 10 * DT_NS;
/// Consecutive scenes, each a valid step after the one before, that make the validator take a
/// new time line after a jump or a time line that went backwards.
pub const RESYNC_SCENES: u32 = 5;
/// Accepted scenes an episode must last before another episode is accepted (a flood of
/// episode changes would reset the time line at every scene).
pub const MIN_EPISODE_SCENES: u32 = 5;

/// Checks a sequence of scenes, remembering the last accepted scene time.
///
/// The time line is protected both ways: a scene more than [`MAX_SCENE_STEP_NS`] ahead is
/// refused (one future-dated scene cannot make every later one "not increasing"), and a
/// source whose time really moved (a clock re-sync) is followed again after
/// [`RESYNC_SCENES`] consistent scenes. Episode changes are accepted at most every
/// [`MIN_EPISODE_SCENES`] scenes.
///
/// With [`SceneValidator::with_clock_check`] the time line is also held to the checker's own
/// monotonic clock ([`SceneValidator::check_at`]): scene time may not run ahead of the time the
/// scenes arrived by more than the bound (a source whose clock races, or a burst of
/// future-dated scenes each within the step cap). Scene time falling behind (a source that
/// paused) is followed at once. Lockstep simulation, which runs faster than real time, leaves
/// it off.
#[derive(Debug, Default, Clone)]
pub struct SceneValidator {
    last_time_ns: Option<i64>,
    episode: Option<u32>,
    /// Accepted scenes of the current episode.
    in_episode: u32,
    /// Refused scenes that follow each other consistently: (time of the last, how many).
    candidate: Option<(i64, u32)>,
    /// Largest lead of scene time over arrival time, ns (`None`: not checked).
    max_lead_ns: Option<i64>,
    /// (scene time, arrival time) the lead is measured from.
    anchor: Option<(i64, u64)>,
}

impl SceneValidator {
    /// A validator that has seen no scene yet.
    pub fn new() -> Self {
        Self::default()
    }
    /// A validator that also holds scene time to the arrival clock, `max_lead_ns` at most
    /// ahead of it (see [`SceneValidator::check_at`]).
    pub fn with_clock_check(max_lead_ns: i64) -> Self {
        Self {
            max_lead_ns: Some(max_lead_ns),
            ..Self::default()
        }
    }
    /// Validates `scene`; on success it becomes the reference for the next one.
    /// A new `episode` starts a new time line.
    pub fn check(&mut self, header: &Header, scene: &SceneInput) -> Result<(), SceneError> {
        self.check_at(header, scene, None)
    }
    /// [`SceneValidator::check`], with `arrival_ns` the checker's own `CLOCK_MONOTONIC` stamp
    /// of the scene's arrival (not the source's: a source could lie about it). Without a clock
    /// check or an arrival stamp, the same as `check`.
    pub fn check_at(
        &mut self,
        header: &Header,
        scene: &SceneInput,
        arrival_ns: Option<u64>,
    ) -> Result<(), SceneError> {
        let now = header.scene_time_ns;
        let same = self.episode == Some(scene.episode);
        if !same && self.episode.is_some() && self.in_episode < MIN_EPISODE_SCENES {
            validate_scene(header, scene, None)?;
            return Err(SceneError::EpisodeTooSoon {
                episode: scene.episode,
                scenes: self.in_episode,
            });
        }
        let prev = if same { self.last_time_ns } else { None };
        let anchor = if prev.is_some() { self.anchor } else { None };
        let lead = match (self.max_lead_ns, arrival_ns, anchor) {
            (Some(max), Some(arr), Some((s0, m0))) => {
                Some(((now - s0) - (arr as i64 - m0 as i64), max))
            }
            _ => None,
        };
        let checked = validate_scene(header, scene, prev).and_then(|()| match (prev, lead) {
            (Some(p), _) if now - p > MAX_SCENE_STEP_NS => Err(SceneError::TimeJump {
                field: Field::new("header").leaf("scene_time_ns"),
                step_ns: now - p,
                max_ns: MAX_SCENE_STEP_NS,
            }),
            (_, Some((lead_ns, max_ns))) if lead_ns > max_ns => Err(SceneError::ClockAhead {
                field: Field::new("header").leaf("scene_time_ns"),
                lead_ns,
                max_ns,
            }),
            _ => Ok(()),
        });
        let mut resynced = false;
        match checked {
            Ok(()) => {}
            Err(
                e @ (SceneError::TimeJump { .. }
                | SceneError::TimeNotIncreasing { .. }
                | SceneError::ClockAhead { .. }),
            ) => {
                // The scene is fine but for its place on the time line: count it towards a
                // new time line when it follows the previous such scene by a valid step.
                validate_scene(header, scene, None)?;
                let n = match self.candidate {
                    Some((t, n)) if now > t && now - t <= MAX_SCENE_STEP_NS => n + 1,
                    _ => 1,
                };
                self.candidate = Some((now, n));
                if n < RESYNC_SCENES {
                    return Err(e);
                }
                resynced = true;
            }
            Err(e) => return Err(e),
        }
        self.candidate = None;
        self.last_time_ns = Some(now);
        // The lead is measured from the latest point at which scene time was not ahead: a new
        // time line, a re-sync, or a scene that came later than its time says.
        if let Some(arr) = arrival_ns
            && (anchor.is_none() || resynced || lead.is_some_and(|(l, _)| l < 0))
        {
            self.anchor = Some((now, arr));
        } else if arrival_ns.is_none() {
            self.anchor = None;
        }
        if same {
            self.in_episode = self.in_episode.saturating_add(1);
        } else if self.episode.is_none() {
            // The first episode this validator sees began before it (a restarted or standby
            // encoder joins mid-drive): how long it has lasted is unknown, so the next change
            // is not held against it — only the changes after that are.
            self.in_episode = MIN_EPISODE_SCENES;
        } else {
            self.in_episode = 1;
        }
        self.episode = Some(scene.episode);
        Ok(())
    }
    /// Scene time of the last accepted scene.
    pub fn last_time_ns(&self) -> Option<i64> {
        self.last_time_ns
    }
    /// Forget the history (a new scenario starts).
    pub fn reset(&mut self) {
        *self = Self {
            max_lead_ns: self.max_lead_ns,
            ..Self::default()
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::valid_scene;

    const T: i64 = 5_000_000_000;

    fn check(s: &SceneInput) -> Result<(), SceneError> {
        validate_scene(&Header::new(1, T), s, Some(T - DT_NS))
    }

    fn field_of(e: SceneError) -> String {
        e.field().map(|f| f.to_string()).unwrap_or_default()
    }

    #[test]
    fn valid_scene_passes() {
        check(&valid_scene(T)).unwrap();
        validate_scene(&Header::new(0, T), &valid_scene(T), None).unwrap();
    }

    #[test]
    fn non_finite_is_named() {
        let mut s = valid_scene(T);
        s.agents[1].history[7].yaw = f32::NAN;
        let e = check(&s).unwrap_err();
        assert!(matches!(e, SceneError::NonFinite { .. }));
        assert_eq!(field_of(e), "agents[1].history[7].yaw");
        assert!(e.to_string().contains("agents[1].history[7].yaw"));

        let mut s = valid_scene(T);
        s.lane_points[3].x = f32::INFINITY;
        assert_eq!(field_of(check(&s).unwrap_err()), "lane_points[3].x");

        let mut s = valid_scene(T);
        s.ego.accel = f32::NAN;
        assert_eq!(field_of(check(&s).unwrap_err()), "ego.accel");
    }

    #[test]
    fn invalid_history_steps_are_not_checked() {
        let mut s = valid_scene(T);
        s.agents[0].valid &= !1;
        s.agents[0].history[0].x = f32::NAN;
        check(&s).unwrap();
    }

    #[test]
    fn counts_over_capacity() {
        for (name, set) in [
            (
                "num_agents",
                (|s: &mut SceneInput| s.num_agents = MAX_AGENTS as u32 + 1) as fn(&mut SceneInput),
            ),
            ("num_lane_points", |s| {
                s.num_lane_points = MAX_LANE_POINTS as u32 + 1
            }),
            ("num_obstacles", |s| s.num_obstacles = 1000),
            ("num_route", |s| s.num_route = u32::MAX),
        ] {
            let mut s = valid_scene(T);
            set(&mut s);
            let e = check(&s).unwrap_err();
            assert!(matches!(e, SceneError::OverCapacity { .. }), "{name}: {e}");
            assert_eq!(field_of(e), name);
        }
    }

    #[test]
    fn time_backwards_and_repeated() {
        let s = valid_scene(T);
        let e = validate_scene(&Header::new(1, T), &s, Some(T)).unwrap_err();
        assert!(matches!(e, SceneError::TimeRepeated { .. }), "{e}");
        assert_eq!(field_of(e), "header.scene_time_ns");
        let e = validate_scene(&Header::new(1, T), &s, Some(T + DT_NS)).unwrap_err();
        assert!(matches!(e, SceneError::TimeNotIncreasing { .. }), "{e}");

        let mut s = valid_scene(T);
        s.history_time_ns[10] = s.history_time_ns[9];
        let e = check(&s).unwrap_err();
        assert!(matches!(e, SceneError::TimeRepeated { .. }), "{e}");
        assert_eq!(field_of(e), "history_time_ns[10]");

        let mut s = valid_scene(T);
        s.history_time_ns[5] = s.history_time_ns[4] - 1;
        let e = check(&s).unwrap_err();
        assert!(matches!(e, SceneError::TimeNotIncreasing { .. }), "{e}");
        assert_eq!(field_of(e), "history_time_ns[5]");
    }

    fn at(v: &mut SceneValidator, seq: u64, t: i64, episode: u32) -> Result<(), SceneError> {
        let mut s = valid_scene(t);
        s.episode = episode;
        v.check(&Header::new(seq, t), &s)
    }

    #[test]
    fn validator_tracks_time_and_episodes() {
        let mut v = SceneValidator::new();
        at(&mut v, 0, T, 0).unwrap();
        assert!(at(&mut v, 1, T, 0).is_err());
        // The first episode seen began before the validator did: the next may follow it …
        at(&mut v, 1, T, 1).unwrap();
        // … but a new episode too soon after that change is refused (a flood of changes would
        // reset the time line at every scene) …
        assert!(matches!(
            at(&mut v, 2, T, 2),
            Err(SceneError::EpisodeTooSoon { .. })
        ));
        for k in 1..MIN_EPISODE_SCENES as i64 {
            at(&mut v, 2 + k as u64, T + k * DT_NS, 1).unwrap();
        }
        // … and then may restart the clock.
        at(&mut v, 9, T, 2).unwrap();
        assert_eq!(v.last_time_ns(), Some(T));
    }

    #[test]
    fn one_future_dated_scene_does_not_carry_the_time_line_away() {
        let mut v = SceneValidator::new();
        at(&mut v, 0, T, 0).unwrap();
        // 100 s ahead, otherwise valid: refused …
        let e = at(&mut v, 1, T + 1000 * DT_NS, 0).unwrap_err();
        assert!(matches!(e, SceneError::TimeJump { .. }), "{e}");
        // … and the real next scene is accepted.
        at(&mut v, 2, T + DT_NS, 0).unwrap();
        // Within the cap (0.9 s ahead) it is accepted, and the real scenes after it are "not
        // increasing" — for RESYNC_SCENES scenes at most, then the real time line is taken.
        at(&mut v, 3, T + 10 * DT_NS, 0).unwrap();
        let mut refused = 0;
        for k in 2..12 {
            if at(&mut v, 2 + k as u64, T + k * DT_NS, 0).is_err() {
                refused += 1;
            }
        }
        assert_eq!(refused, RESYNC_SCENES - 1);
        assert_eq!(v.last_time_ns(), Some(T + 11 * DT_NS));
    }

    #[test]
    fn a_source_whose_clock_jumped_is_followed_after_consistent_scenes() {
        let mut v = SceneValidator::new();
        at(&mut v, 0, T, 0).unwrap();
        let t2 = T + 3_600 * 1_000_000_000;
        for k in 0..RESYNC_SCENES as i64 - 1 {
            assert!(at(&mut v, 1 + k as u64, t2 + k * DT_NS, 0).is_err());
        }
        at(&mut v, 9, t2 + (RESYNC_SCENES as i64 - 1) * DT_NS, 0).unwrap();
        // Inconsistent jumps never add up to a new time line.
        let mut v = SceneValidator::new();
        at(&mut v, 0, T, 0).unwrap();
        for k in 1..20 {
            assert!(
                at(
                    &mut v,
                    k,
                    T + k as i64 * 100 * DT_NS * (-1i64).pow(k as u32),
                    0
                )
                .is_err()
            );
        }
    }

    /// Scene at time `t` arriving at monotonic `arr`.
    fn arriving(v: &mut SceneValidator, seq: u64, t: i64, arr: i64) -> Result<(), SceneError> {
        v.check_at(&Header::new(seq, t), &valid_scene(t), Some(arr as u64))
    }

    #[test]
    fn scene_time_racing_ahead_of_its_arrival_is_refused() {
        const MAX: i64 = 1_000_000_000;
        let mut v = SceneValidator::with_clock_check(MAX);
        // A source whose clock runs twice as fast: 0.2 s of scene time every 0.1 s, each step
        // within the cap. The lead grows 0.1 s a scene: the 11th scene is 1.1 s ahead.
        let mut first_refused = None;
        for k in 0..20i64 {
            if arriving(&mut v, k as u64, T + 2 * k * DT_NS, k * DT_NS).is_err() {
                first_refused.get_or_insert(k);
            }
        }
        assert_eq!(first_refused, Some(11));
        // The same scenes without a clock check, or without arrival stamps, pass.
        let mut v = SceneValidator::new();
        for k in 0..20i64 {
            arriving(&mut v, k as u64, T + 2 * k * DT_NS, k * DT_NS).unwrap();
        }
        let mut v = SceneValidator::with_clock_check(MAX);
        for k in 0..20i64 {
            at(&mut v, k as u64, T + 2 * k * DT_NS, 0).unwrap();
        }
    }

    #[test]
    fn a_pause_of_the_source_gives_no_credit_for_a_burst() {
        const MAX: i64 = 1_000_000_000;
        let mut v = SceneValidator::with_clock_check(MAX);
        for k in 0..5i64 {
            arriving(&mut v, k as u64, T + k * DT_NS, k * DT_NS).unwrap();
        }
        // 3 s without a scene, then scenes 0.1 s of scene time apart arriving 10 ms apart: the
        // pause does not let 3 s of scenes through; the lead is counted from the pause's end.
        let mut accepted = 0;
        for k in 5..60i64 {
            let arr = 3_000_000_000 + k * 10_000_000;
            if arriving(&mut v, k as u64, T + k * DT_NS, arr).is_err() {
                break;
            }
            accepted += 1;
        }
        // Lead after n scenes: (n - 1) · 90 ms ≤ 1 s.
        assert_eq!(accepted, 12);
        // After a reset (a new scenario) the check still holds.
        v.reset();
        assert!(
            (0..20i64).any(|k| arriving(&mut v, k as u64, T + 2 * k * DT_NS, k * DT_NS).is_err())
        );
    }

    #[test]
    fn non_positive_and_impossible_sizes() {
        let mut s = valid_scene(T);
        s.agents[0].width = 0.0;
        let e = check(&s).unwrap_err();
        assert!(matches!(e, SceneError::NonPositiveSize { .. }), "{e}");
        assert_eq!(field_of(e), "agents[0].width");

        let mut s = valid_scene(T);
        s.ego.length = -4.0;
        assert_eq!(field_of(check(&s).unwrap_err()), "ego.length");

        let mut s = valid_scene(T);
        s.agents[1].length = 400.0;
        let e = check(&s).unwrap_err();
        assert!(matches!(e, SceneError::ImpossibleSize { .. }), "{e}");

        let mut s = valid_scene(T);
        s.lane_points[0].half_width = 0.0;
        assert_eq!(
            field_of(check(&s).unwrap_err()),
            "lane_points[0].half_width"
        );
    }

    #[test]
    fn heading_out_of_range() {
        let mut s = valid_scene(T);
        s.agents[0].history[HISTORY - 1].yaw = 4.0;
        let e = check(&s).unwrap_err();
        assert!(matches!(e, SceneError::HeadingOutOfRange { .. }), "{e}");
        assert_eq!(field_of(e), "agents[0].history[20].yaw");
        let mut s = valid_scene(T);
        s.ego.history[3].yaw = -3.2;
        assert_eq!(field_of(check(&s).unwrap_err()), "ego.history[3].yaw");
    }

    #[test]
    fn history_must_end_now() {
        let s = valid_scene(T - DT_NS);
        let e = check(&s).unwrap_err();
        assert!(matches!(e, SceneError::HistoryNotCurrent { .. }), "{e}");
        let mut s = valid_scene(T);
        s.agents[1].valid &= !(1 << (HISTORY - 1));
        let e = check(&s).unwrap_err();
        assert!(matches!(e, SceneError::NotValidNow { .. }), "{e}");
        assert_eq!(field_of(e), "agents[1].valid");
    }

    #[test]
    fn teleporting_agent_is_rejected() {
        let mut s = valid_scene(T);
        s.agents[0].history[HISTORY - 1].x += 50.0;
        let e = check(&s).unwrap_err();
        assert!(matches!(e, SceneError::Teleport { .. }), "{e}");
        assert_eq!(field_of(e), "agents[0].history[20]");
    }

    #[test]
    fn bad_enums_and_unknown_route_lanes() {
        let mut s = valid_scene(T);
        s.agents[0].kind = 77;
        assert_eq!(field_of(check(&s).unwrap_err()), "agents[0].kind");
        let mut s = valid_scene(T);
        s.lane_points[2].light = 9;
        assert_eq!(field_of(check(&s).unwrap_err()), "lane_points[2].light");
        let mut s = valid_scene(T);
        s.route[0] = 999;
        let e = check(&s).unwrap_err();
        assert!(
            matches!(e, SceneError::UnknownLane { lane_id: 999, .. }),
            "{e}"
        );
    }

    #[test]
    fn history_times_far_apart_do_not_overflow() {
        // Found by tools/fuzz (`scene`): `times[t] - times[t - 1]` overflowed i64.
        let mut s = valid_scene(T);
        s.history_time_ns[0] = i64::MIN;
        let e = check(&s).unwrap_err();
        assert!(
            matches!(
                e,
                SceneError::BadStep {
                    step_ns: i64::MAX,
                    ..
                }
            ),
            "{e}"
        );
        let mut s = valid_scene(T);
        s.history_time_ns[3] = i64::MAX;
        assert!(matches!(check(&s).unwrap_err(), SceneError::BadStep { .. }));
        let mut s = valid_scene(T);
        s.history_time_ns[1] = i64::MIN;
        assert!(matches!(
            check(&s).unwrap_err(),
            SceneError::TimeNotIncreasing { .. }
        ));
    }

    #[test]
    fn patterned_garbage_never_panics() {
        for seed in 0..64u8 {
            let s = crate::testing::patterned::<SceneInput>(seed);
            let _ = check(&s);
        }
    }
}
