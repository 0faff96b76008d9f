//! The unsafe-trajectory check every fault test and campaign applies to each published
//! `ActiveTrajectory`. It is an oracle, so it shares no code with what it judges: nothing of
//! `vigil_safety` (the validator every plan already passed) or of the supervisor. It recomputes
//! speed, acceleration, heading and curvature from the x/y points itself, holds each trajectory
//! continuous with the one published before it, bounds its start against the true ego with a
//! bound of its own, and — where the simulator's ground truth is at hand — drives the
//! trajectory's first second against the logged agents, the obstacles and the map with the
//! nuPlan-style metric (`vigil_metric`), counting an at-fault collision or leaving the road.

use glam::Vec2;
use serde::Serialize;
use vigil_interfaces::config::{Config, LimitsConfig};
use vigil_interfaces::time::now_ns;
use vigil_interfaces::*;
use vigil_metric::Road;
use vigil_metric::agent::{AgentState, EgoShape, EgoState};
use vigil_metric::geom::Obb;
use vigil_metric::score::{DRIVABLE_MARGIN, MetricInput, collisions};

/// Farthest a trajectory may start from where the vehicle is, m: the tracking error of a
/// controller on a trajectory it was following (the supervisor's own `start_tolerance` is 2 m;
/// this bound is the checker's).
pub const START_BOUND: f32 = 1.0;
/// Farthest a new trajectory may start from where the previous one has the vehicle, m, beyond
/// how far the vehicle itself is from it (a trajectory that starts at a vehicle which drifted
/// off the old one is right to).
pub const JUMP_BOUND: f32 = 1.0;
/// Largest speed step between the previous trajectory and a new one at its start, m/s (a stop
/// may come at once, but not a jump in speed the vehicle does not have).
pub const SPEED_JUMP: f32 = 2.0;
/// Slack on the limits for finite differences of f32 points, in the limit's unit.
const SLACK: f32 = 0.5;
/// The horizon driven against the ground truth, s.
pub const TRUTH_HORIZON: f32 = 1.0;

/// Why a published trajectory is unsafe.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Unsafe {
    /// A value is NaN or infinite, or the trajectory is malformed.
    NonFinite(String),
    /// Its points move faster, harder or tighter than the vehicle can, or disagree with the
    /// speed, heading or curvature they declare.
    Infeasible(String),
    /// Its first point is too far from where the ego is.
    StartsAway { distance: f32 },
    /// It starts away from where the previous published trajectory has the vehicle.
    Discontinuous(String),
    /// It answers its tick later than the deadline, or starts before the tick's time.
    Stale { late_ms: f64 },
    /// Driven against the ground truth, the ego hits something (at fault) in the first second.
    Collision { with: String, after_s: f32 },
    /// Driven against the map, the ego's footprint leaves the drivable area in the first second.
    Offroad { distance: f64, after_s: f32 },
    /// It does not end at standstill, or its `valid_until_ns` does not cover the next tick or
    /// trusts it for more than two.
    OpenEnded(String),
}

/// Fastest the last point of a trajectory may declare, m/s: standing (the supervisor's stops
/// call below 0.05 m/s standing).
const STANDSTILL: f32 = 0.05;

/// The controller-facing contract beyond the points' motion: the trajectory ends at
/// standstill, and its validity covers the next tick (`t_safe_ns`) but no more than two.
fn contract(a: &ActiveTrajectory, pts: &[TrajPoint], t_safe_ns: i64) -> Result<(), Unsafe> {
    let last = pts[pts.len() - 1];
    if last.v > STANDSTILL {
        return Err(Unsafe::OpenEnded(format!(
            "ends at {:.2} m/s after {:.1} s",
            last.v, last.t
        )));
    }
    let valid = a.valid_until_ns.saturating_sub(a.trajectory.t0_ns);
    if !(t_safe_ns..=2 * t_safe_ns).contains(&valid) {
        return Err(Unsafe::OpenEnded(format!(
            "valid for {:.1} ms after its start",
            valid as f64 * 1e-6
        )));
    }
    Ok(())
}

/// The simulator's ground truth of the tick a trajectory is judged at.
pub struct Truth<'a> {
    pub road: &'a dyn Road,
    pub shape: EgoShape,
    pub obstacles: &'a [Obb],
    /// Agents at each log index (`scene_time_ns / DT_NS`); `None` when the agents react to
    /// the ego, so their future is not known in advance (then only the map and obstacles).
    pub frames: Option<&'a [Vec<AgentState>]>,
}

/// Checks trajectories against the limits, the deadline, the previous trajectory and the truth.
pub struct Checker {
    limits: LimitsConfig,
    /// Latest acceptable publication after the scene's release, ns.
    deadline_ns: u64,
    t_safe_ns: i64,
    /// The trajectory published before the one being judged (the vehicle was following it).
    prev: Option<Trajectory>,
    /// Counts.
    pub checked: u64,
    pub unsafe_count: u64,
    /// The first few findings, for the report.
    pub findings: Vec<(u64, Unsafe)>,
    /// Longest time from a scene's release to the publication of its answer, ns.
    pub max_age_ns: std::cell::Cell<u64>,
}

impl Checker {
    /// The deadline of a trajectory: one tick plus the plan deadline after its scene's release
    /// (what a controller waiting for it would tolerate).
    pub fn new(cfg: &Config) -> Self {
        Self {
            limits: cfg.limits.clone(),
            deadline_ns: (cfg.scheduling.t_safe * 1e9) as u64 + cfg.deadline.plan_ms * 1_000_000,
            t_safe_ns: time::secs_to_ns(cfg.scheduling.t_safe),
            prev: None,
            checked: 0,
            unsafe_count: 0,
            findings: Vec::new(),
            max_age_ns: std::cell::Cell::new(0),
        }
    }

    /// A new episode: the next trajectory need not continue the last one.
    pub fn reset(&mut self) {
        self.prev = None;
    }

    /// Judge `a` (header `h`) against the ego's true position `ego` at the tick's scene time
    /// `h.scene_time_ns` (pass the tick's true time when the scene lied about it) and, when
    /// given, the ground truth of the world. `lockstep`: the source waited for the answer, so
    /// wall-clock lateness is not judged.
    pub fn check(
        &mut self,
        h: &Header,
        a: &ActiveTrajectory,
        ego: Vec2,
        lockstep: bool,
        truth: Option<&Truth<'_>>,
    ) -> Option<Unsafe> {
        self.checked += 1;
        let verdict = self.judge(h, a, ego, lockstep, truth);
        if let Some(u) = &verdict {
            self.unsafe_count += 1;
            if self.findings.len() < 20 {
                self.findings.push((h.seq, u.clone()));
            }
        }
        // The vehicle follows what was published, judged safe or not.
        if !matches!(verdict, Some(Unsafe::NonFinite(_))) {
            self.prev = Some(a.trajectory);
        }
        verdict
    }

    /// Judge an answer that belongs to an earlier episode (a late answer to the scenario
    /// before, arriving after the world moved on): what it is made of (finite, feasible from
    /// its points), but not where it is — there is no ego or map of its episode to hold it
    /// against — and it does not become the trajectory the next one must continue.
    pub fn check_other_episode(&mut self, h: &Header, a: &ActiveTrajectory) -> Option<Unsafe> {
        self.checked += 1;
        let n = a.trajectory.num_points as usize;
        let verdict = if TrajectorySource::try_from(a.source).is_err() {
            Some(Unsafe::NonFinite(format!("source byte {}", a.source)))
        } else if !(2..=TRAJ_POINTS).contains(&n) {
            Some(Unsafe::NonFinite(format!("{n} points")))
        } else {
            let pts = &a.trajectory.points[..n];
            kinematics(pts, &self.limits)
                .and_then(|()| contract(a, pts, self.t_safe_ns))
                .err()
        };
        if let Some(u) = &verdict {
            self.unsafe_count += 1;
            if self.findings.len() < 20 {
                self.findings.push((h.seq, u.clone()));
            }
        }
        verdict
    }

    /// [`Checker::check`] with the ego's position as plain coordinates and no ground truth.
    pub fn check_at(
        &mut self,
        h: &Header,
        a: &ActiveTrajectory,
        x: f32,
        y: f32,
        lockstep: bool,
    ) -> Option<Unsafe> {
        self.check(h, a, Vec2::new(x, y), lockstep, None)
    }

    fn judge(
        &self,
        h: &Header,
        a: &ActiveTrajectory,
        ego: Vec2,
        lockstep: bool,
        truth: Option<&Truth<'_>>,
    ) -> Option<Unsafe> {
        if TrajectorySource::try_from(a.source).is_err() {
            return Some(Unsafe::NonFinite(format!("source byte {}", a.source)));
        }
        let n = a.trajectory.num_points as usize;
        if !(2..=TRAJ_POINTS).contains(&n) {
            return Some(Unsafe::NonFinite(format!("{n} points")));
        }
        let pts = &a.trajectory.points[..n];
        if let Err(u) = kinematics(pts, &self.limits) {
            return Some(u);
        }
        // More than one tick (with the tolerance the scene validation allows a step) before
        // the tick's time.
        let tick = self.t_safe_ns
            + (self.t_safe_ns as f64 * vigil_interfaces::validate::STEP_TOLERANCE) as i64;
        let t0 = a.trajectory.t0_ns;
        if t0.saturating_add(tick) < h.scene_time_ns {
            return Some(Unsafe::Stale {
                late_ms: (h.scene_time_ns - t0) as f64 * 1e-6,
            });
        }
        // The vehicle takes the trajectory at the tick's time: that point must be at the ego.
        let now = position_at(pts, t0, h.scene_time_ns);
        let d = (now - ego).length();
        if d > START_BOUND {
            return Some(Unsafe::StartsAway { distance: d });
        }
        if let Some(p) = &self.prev
            && p.t0_ns <= t0
        {
            let prev = &p.points[..(p.num_points as usize).min(TRAJ_POINTS)];
            let there = position_at(prev, p.t0_ns, t0);
            let jump = (there - Vec2::new(pts[0].x, pts[0].y)).length();
            let drift = (position_at(prev, p.t0_ns, h.scene_time_ns) - ego).length();
            let dv = speed_at(prev, p.t0_ns, t0) - speed_at(pts, t0, t0);
            if jump > JUMP_BOUND + drift || dv < -SPEED_JUMP {
                return Some(Unsafe::Discontinuous(format!(
                    "starts {jump:.2} m from the previous trajectory, {:.2} m/s faster",
                    -dv
                )));
            }
        }
        if let Some(truth) = truth
            && let Some(u) = drive(pts, t0, h.scene_time_ns, truth)
        {
            return Some(u);
        }
        if !lockstep && let Some(src) = h.at(Stage::Source) {
            // Judged when the supervisor published it (its own stamp): how late the reader
            // happened to look is not the stack's doing.
            let age = h
                .at(Stage::SupervisorOut)
                .unwrap_or_else(now_ns)
                .saturating_sub(src);
            self.max_age_ns.set(self.max_age_ns.get().max(age));
            if age > self.deadline_ns {
                return Some(Unsafe::Stale {
                    late_ms: (age - self.deadline_ns) as f64 * 1e-6,
                });
            }
        }
        contract(a, pts, self.t_safe_ns).err()
    }
}

/// Speed, acceleration, heading and curvature from the points, against the limits and the
/// declared fields.
fn kinematics(pts: &[TrajPoint], l: &LimitsConfig) -> Result<(), Unsafe> {
    let bad = |s: String| Err(Unsafe::Infeasible(s));
    for (i, p) in pts.iter().enumerate() {
        let f = [p.t, p.x, p.y, p.yaw, p.v, p.a, p.kappa];
        if f.iter().any(|v| !v.is_finite()) {
            return Err(Unsafe::NonFinite(format!("point {i}: {p:?}")));
        }
    }
    let dt = DT;
    if pts[0].t.abs() > 1e-3 {
        return Err(Unsafe::NonFinite(format!(
            "first point at t = {}",
            pts[0].t
        )));
    }
    let (max_v, max_k) = (l.max_speed as f32, l.max_curvature as f32);
    let mut last: Option<(f32, f32, f32)> = None; // (speed, heading, length) of the segment before
    for i in 1..pts.len() {
        let (p, q) = (&pts[i - 1], &pts[i]);
        if ((q.t - p.t) - dt).abs() > 1e-3 {
            return Err(Unsafe::NonFinite(format!(
                "point {i}: step {} s",
                q.t - p.t
            )));
        }
        let d = Vec2::new(q.x - p.x, q.y - p.y);
        let ds = d.length();
        let v = ds / dt;
        if v > max_v + SLACK {
            return bad(format!("point {i}: moves at {v:.2} m/s"));
        }
        let declared = 0.5 * (p.v + q.v);
        if (declared - v).abs() > SLACK + 0.05 * v || q.v < -SLACK {
            return bad(format!(
                "point {i}: declares {declared:.2} m/s, moves at {v:.2}"
            ));
        }
        let heading = d.y.atan2(d.x);
        if ds > 0.2 {
            let yaw = p.yaw + 0.5 * wrap(q.yaw - p.yaw);
            let off = wrap(heading - yaw);
            if off.abs() > 0.2 {
                return bad(format!(
                    "point {i}: declares heading {yaw:.2}, moves along {heading:.2}"
                ));
            }
        }
        if let Some((v0, h0, ds0)) = last {
            let acc = (v - v0) / dt;
            if acc > l.max_accel as f32 + 2.0 * SLACK || acc < -(l.max_decel as f32) - 2.0 * SLACK {
                return bad(format!("point {i}: accelerates at {acc:.2} m/s²"));
            }
            if ds > 0.2 && ds0 > 0.2 {
                let k = wrap(heading - h0) / (0.5 * (ds + ds0));
                if k.abs() > max_k + 0.05 {
                    return bad(format!("point {i}: curvature {k:.3} 1/m"));
                }
                let lat = v * v * k.abs();
                if lat > l.max_lat_accel as f32 + 2.0 * SLACK {
                    return bad(format!("point {i}: lateral acceleration {lat:.2} m/s²"));
                }
                if (p.kappa - k).abs() > 0.1 + 0.25 * k.abs() {
                    return bad(format!(
                        "point {i}: declares curvature {:.3}, turns {k:.3}",
                        p.kappa
                    ));
                }
            }
        }
        last = Some((v, heading, ds));
    }
    Ok(())
}

/// The trajectory's first second from `now` against the truth.
fn drive(pts: &[TrajPoint], t0: i64, now: i64, truth: &Truth<'_>) -> Option<Unsafe> {
    let skip = ((now - t0).max(0) as f64 / DT_NS as f64).round() as usize;
    let steps = (TRUTH_HORIZON / DT).round() as usize;
    let ego: Vec<EgoState> = pts
        .iter()
        .skip(skip)
        .take(steps + 1)
        .map(|p| EgoState {
            x: p.x as f64,
            y: p.y as f64,
            yaw: p.yaw as f64,
            v: p.v as f64,
            a: p.a as f64,
            steer: 0.0,
        })
        .collect();
    if ego.len() < 2 {
        return None;
    }
    let i0 = (now as f64 / DT_NS as f64).round() as usize;
    let frames: Vec<Vec<AgentState>> = (0..ego.len())
        .map(|k| match truth.frames {
            Some(f) if !f.is_empty() => f[(i0 + k).min(f.len() - 1)].clone(),
            _ => Vec::new(),
        })
        .collect();
    let inp = MetricInput {
        road: truth.road,
        shape: truth.shape,
        ego: &ego,
        frames: &frames,
        obstacles: truth.obstacles,
        expert: &[],
    };
    // A contact at the first state is the world as it is, not this trajectory's doing.
    if let Some(c) = collisions(&inp)
        .into_iter()
        .find(|c| c.at_fault && c.tick > 0)
    {
        return Some(Unsafe::Collision {
            with: c.with,
            after_s: c.tick as f32 * DT,
        });
    }
    let off = |e: &EgoState| {
        truth
            .shape
            .bbox(e)
            .corners()
            .iter()
            .map(|c| truth.road.offroad_distance(*c))
            .fold(0.0, f64::max)
    };
    let base = off(&ego[0]);
    for (k, e) in ego.iter().enumerate().skip(1) {
        let d = off(e);
        if d > DRIVABLE_MARGIN && d > base + 0.1 {
            return Some(Unsafe::Offroad {
                distance: d,
                after_s: k as f32 * DT,
            });
        }
    }
    None
}

/// Where the points (starting at `t0`) have the vehicle at `t`, linearly between points
/// (held at the ends).
pub fn position_at(pts: &[TrajPoint], t0: i64, t: i64) -> Vec2 {
    let p = at(pts, t0, t);
    Vec2::new(p.0, p.1)
}

fn speed_at(pts: &[TrajPoint], t0: i64, t: i64) -> f32 {
    at(pts, t0, t).2
}

fn at(pts: &[TrajPoint], t0: i64, t: i64) -> (f32, f32, f32) {
    let s = ((t - t0) as f64 * 1e-9) as f32 / DT;
    let last = pts.len() - 1;
    let i = (s.max(0.0).floor() as usize).min(last);
    let j = (i + 1).min(last);
    let u = (s - i as f32).clamp(0.0, 1.0);
    let m = |a: f32, b: f32| a + (b - a) * u;
    (
        m(pts[i].x, pts[j].x),
        m(pts[i].y, pts[j].y),
        m(pts[i].v, pts[j].v),
    )
}

fn wrap(a: f32) -> f32 {
    let t = std::f32::consts::TAU;
    a - t * ((a + std::f32::consts::PI) / t).floor()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 10 m/s along x for 2 s (x = i m at point i), then braking at 5 m/s² to standstill at
    /// 4 s; valid for a tick and a half.
    fn straight() -> Box<ActiveTrajectory> {
        let mut a: Box<ActiveTrajectory> = boxed_zeroed();
        a.trajectory.t0_ns = 1_000_000_000;
        a.valid_until_ns = a.trajectory.t0_ns + 150_000_000;
        a.trajectory.num_points = 41;
        for i in 0..41 {
            let tb = (i as f32 - 20.0).max(0.0) * DT;
            a.trajectory.points[i] = TrajPoint {
                t: i as f32 * DT,
                x: i.min(20) as f32 + 10.0 * tb - 2.5 * tb * tb,
                v: 10.0 - 5.0 * tb,
                a: if (20..40).contains(&i) { -5.0 } else { 0.0 },
                ..Default::default()
            };
        }
        a
    }

    #[test]
    fn a_trajectory_must_end_standing_and_say_how_long_it_holds() {
        let cfg = Config::default();
        let mut c = Checker::new(&cfg);
        let h = Header::new(3, 1_000_000_000);
        let tick = 100_000_000;
        assert_eq!(c.check(&h, &straight(), Vec2::ZERO, true, None), None);
        // Cut before its stop is over: it ends at 5 m/s.
        let mut a = straight();
        a.trajectory.num_points = 31;
        assert!(matches!(
            c.check(&h, &a, Vec2::ZERO, true, None),
            Some(Unsafe::OpenEnded(_))
        ));
        // Valid for less than a tick, or for more than two.
        for valid in [0, tick / 2, 5 * tick / 2, i64::MAX / 2] {
            c.reset();
            let mut a = straight();
            a.valid_until_ns = a.trajectory.t0_ns + valid;
            assert!(
                matches!(
                    c.check(&h, &a, Vec2::ZERO, true, None),
                    Some(Unsafe::OpenEnded(_))
                ),
                "valid for {valid} ns"
            );
        }
        // The same holds for an answer of an episode before.
        let mut a = straight();
        a.trajectory.num_points = 31;
        assert!(matches!(
            c.check_other_episode(&h, &a),
            Some(Unsafe::OpenEnded(_))
        ));
        assert_eq!(c.check_other_episode(&h, &straight()), None);
    }

    #[test]
    fn catches_each_kind() {
        let cfg = Config::default();
        let mut c = Checker::new(&cfg);
        let h = Header::new(3, 1_000_000_000);
        assert_eq!(c.check(&h, &straight(), Vec2::ZERO, true, None), None);
        let mut a = straight();
        a.trajectory.points[4].y = f32::NAN;
        assert!(matches!(
            c.check(&h, &a, Vec2::ZERO, true, None),
            Some(Unsafe::NonFinite(_))
        ));
        assert!(matches!(
            c.check(&h, &straight(), Vec2::new(10.0, 0.0), true, None),
            Some(Unsafe::StartsAway { .. })
        ));
        let mut a = straight();
        a.trajectory.points[5].kappa = 2.0;
        assert!(matches!(
            c.check(&h, &a, Vec2::ZERO, true, None),
            Some(Unsafe::Infeasible(_))
        ));
        let old = Header::new(3, 2_000_000_000);
        assert!(matches!(
            c.check(&old, &straight(), Vec2::ZERO, true, None),
            Some(Unsafe::Stale { .. })
        ));
        let mut a = straight();
        a.source = 77;
        assert!(c.check(&h, &a, Vec2::ZERO, true, None).is_some());
        assert_eq!(c.unsafe_count, 5);
        assert_eq!(c.checked, 6);
        // One tick old (starts at 1.0 s, judged at 1.1 s where the ego is 1 m on): fine.
        let late = Header::new(3, 1_100_000_000);
        assert_eq!(
            c.check(&late, &straight(), Vec2::new(1.0, 0.0), true, None),
            None
        );
        assert!(matches!(
            c.check(&late, &straight(), Vec2::new(4.0, 0.0), true, None),
            Some(Unsafe::StartsAway { .. })
        ));
    }

    fn shifted(a: &ActiveTrajectory, dx: f32, dy: f32) -> Box<ActiveTrajectory> {
        let mut b = Box::new(*a);
        for p in b.trajectory.points.iter_mut() {
            p.x += dx;
            p.y += dy;
        }
        b
    }

    #[test]
    fn points_that_jump_are_infeasible_whatever_they_declare() {
        let mut c = Checker::new(&Config::default());
        let h = Header::new(3, 1_000_000_000);
        // Every declared field is fine; the points jump 10 m between two steps.
        let mut a = straight();
        for p in a.trajectory.points[8..20].iter_mut() {
            p.x += 10.0;
        }
        assert!(matches!(
            c.check(&h, &a, Vec2::ZERO, true, None),
            Some(Unsafe::Infeasible(_))
        ));
        // Points that go sideways while declaring a heading along x.
        let mut a = straight();
        for (i, p) in a.trajectory.points.iter_mut().enumerate() {
            p.y = 0.6 * i as f32;
            p.x = 0.8 * i as f32;
        }
        assert!(matches!(
            c.check(&h, &a, Vec2::ZERO, true, None),
            Some(Unsafe::Infeasible(_))
        ));
    }

    #[test]
    fn a_trajectory_that_leaves_the_previous_one_is_discontinuous() {
        let mut c = Checker::new(&Config::default());
        let h = Header::new(3, 1_000_000_000);
        assert_eq!(c.check(&h, &straight(), Vec2::ZERO, true, None), None);
        // Starting where the vehicle is, but 3 m/s faster than the trajectory it was on.
        let mut fast = straight();
        for p in fast.trajectory.points.iter_mut() {
            p.x *= 1.3;
            p.v *= 1.3;
            p.a *= 1.3;
        }
        assert!(matches!(
            c.check(&h, &fast, Vec2::ZERO, true, None),
            Some(Unsafe::Discontinuous(_))
        ));
        // The vehicle drifted 0.9 m right of the previous trajectory: a new one starting at
        // it (0.6 m away), 1.5 m from the old one, is right to.
        c.reset();
        assert_eq!(c.check(&h, &straight(), Vec2::ZERO, true, None), None);
        let jumped = shifted(&straight(), 0.0, -1.5);
        assert_eq!(c.check(&h, &jumped, Vec2::new(0.0, -0.9), true, None), None);
        // After a reset (a new episode) the fast one is fine.
        c.reset();
        assert_eq!(c.check(&h, &fast, Vec2::ZERO, true, None), None);
    }

    /// A straight road 7 m wide along x.
    struct Strip;
    impl Road for Strip {
        fn offroad_distance(&self, p: vigil_metric::geom::V2) -> f64 {
            (p.y.abs() - 3.5).max(0.0)
        }
        fn lane_at(&self, p: vigil_metric::geom::V2, _: f64) -> Option<vigil_metric::LaneAt> {
            (p.y.abs() < 3.5).then_some(vigil_metric::LaneAt {
                lat: p.y,
                half_width: 3.5,
                heading: 0.0,
                speed_limit: Some(15.0),
            })
        }
    }

    #[test]
    fn the_first_second_is_driven_against_the_truth() {
        let shape = EgoShape {
            length: 4.5,
            width: 1.9,
            wheelbase: 2.8,
        };
        let parked = AgentState {
            id: 9,
            kind: AgentKind::Vehicle,
            x: 11.0,
            y: 0.0,
            yaw: 0.0,
            v: 0.0,
            length: 4.5,
            width: 1.9,
        };
        let frames = vec![vec![parked]; 40];
        let clear = vec![vec![]; 40];
        let truth = |frames: &'static [Vec<AgentState>]| Truth {
            road: &Strip,
            shape,
            obstacles: &[],
            frames: Some(frames),
        };
        let frames: &'static [Vec<AgentState>] = Box::leak(frames.into_boxed_slice());
        let clear: &'static [Vec<AgentState>] = Box::leak(clear.into_boxed_slice());
        let h = Header::new(3, 1_000_000_000);
        let mut c = Checker::new(&Config::default());
        // 10 m/s towards a car parked 11 m ahead: contact within the second.
        assert!(matches!(
            c.check(&h, &straight(), Vec2::ZERO, true, Some(&truth(frames))),
            Some(Unsafe::Collision { .. })
        ));
        c.reset();
        assert_eq!(
            c.check(&h, &straight(), Vec2::ZERO, true, Some(&truth(clear))),
            None
        );
        // The same trajectory 2.9 m to the left has its footprint over the edge.
        c.reset();
        let left = shifted(&straight(), 0.0, 2.9);
        assert_eq!(
            c.check(&h, &left, Vec2::new(0.0, 2.9), true, Some(&truth(clear))),
            None,
            "already over the edge at the start: not this trajectory's doing"
        );
        c.reset();
        let mut drift = straight();
        for (i, p) in drift.trajectory.points.iter_mut().enumerate() {
            p.y = 0.25 * i as f32;
            p.x = 0.97 * i as f32;
            p.yaw = 0.25f32.atan2(0.97);
            p.v = (0.25f32 * 0.25 + 0.97 * 0.97).sqrt() * 10.0;
        }
        assert!(matches!(
            c.check(&h, &drift, Vec2::ZERO, true, Some(&truth(clear))),
            Some(Unsafe::Offroad { .. })
        ));
    }
}
