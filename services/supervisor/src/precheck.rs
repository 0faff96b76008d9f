//! The supervisor's own check of a new trajectory before it is adopted — the one check that does
//! not use the network. Planner and monitor share one network and one snapshot, so one wrong
//! network can fool both; this check only uses what the vehicle observed: the agents' current
//! positions and velocities moved at constant velocity, the lane geometry and the static
//! obstacles of the scene, over the first seconds of the trajectory.
//!
//! Refused (a [`PrecheckError`] naming what and when) when, within its horizon:
//! - the ego's footprint along the trajectory overlaps an observed agent moved at constant
//!   velocity (not counting being run into from behind), within `fallback.precheck_cv_s`;
//! - it overlaps a static obstacle;
//! - a footprint corner leaves the drivable area by more than `monitor.offroad_margin`, from
//!   the first step on and where it is worse than where the vehicle is now.

use glam::Vec2;
use thiserror::Error;
use vigil_interfaces::*;
use vigil_safety::Footprint;
use vigil_safety::drivable::footprint_outside;
use vigil_safety::kinematics::sample_at;
use vigil_safety::ttc::{Track, constant_velocity, first_conflict, first_overlap};

/// First step judged for drivable area: the first after now (the allowance is relative to where
/// the vehicle is; a plan heading further off in its first half second is refused too).
const OFFROAD_FROM: usize = 1;

/// Why a trajectory was refused before adoption.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum PrecheckError {
    #[error("collides with agent {id} (observed, at constant velocity) after {t:.1} s")]
    Agent { id: u32, t: f32 },
    #[error("overlaps static obstacle {index} after {t:.1} s")]
    Obstacle { index: usize, t: f32 },
    #[error("leaves the drivable area by {by:.2} m after {t:.1} s")]
    Offroad { by: f32, t: f32 },
}

/// Settings and buffers of the check, allocated once.
pub struct Precheck {
    steps: usize,
    cv_steps: usize,
    margin: f32,
    ego_xy: Box<[[f32; 2]; TRAJ_POINTS]>,
    ego_yaw: Box<[f32; TRAJ_POINTS]>,
    other_xy: Box<[[f32; 2]; TRAJ_POINTS]>,
    other_yaw: Box<[f32; TRAJ_POINTS]>,
}

impl Precheck {
    /// `horizon_s` of the trajectory checked against the map and obstacles, `cv_s` of it
    /// against the observed agents, drivable-area `margin` in metres.
    pub fn new(horizon_s: f64, cv_s: f64, margin: f32) -> Self {
        let steps = |s: f64| ((s / DT as f64).round() as usize + 1).min(TRAJ_POINTS);
        Self {
            steps: steps(horizon_s),
            cv_steps: steps(cv_s),
            margin,
            ego_xy: Box::new([[0.0; 2]; TRAJ_POINTS]),
            ego_yaw: Box::new([0.0; TRAJ_POINTS]),
            other_xy: Box::new([[0.0; 2]; TRAJ_POINTS]),
            other_yaw: Box::new([0.0; TRAJ_POINTS]),
        }
    }

    /// Check `traj` from `now_ns` against what `scene` observed.
    pub fn check(
        &mut self,
        traj: &Trajectory,
        now_ns: i64,
        scene: &SceneInput,
    ) -> Result<(), PrecheckError> {
        self.sample(traj, now_ns);
        let (len, wid) = (scene.ego.length, scene.ego.width);
        if let Some(e) = self.agent_conflict(scene, self.cv_steps, false) {
            return Err(e);
        }
        let ego = Track {
            xy: &self.ego_xy[..],
            yaw: &self.ego_yaw[..],
            length: len,
            width: wid,
        };
        for (index, o) in scene.obstacles().iter().enumerate() {
            self.other_xy.fill([o.x, o.y]);
            self.other_yaw.fill(o.yaw);
            let ob = Track {
                xy: &self.other_xy[..],
                yaw: &self.other_yaw[..],
                length: o.length,
                width: o.width,
            };
            if let Some(k) = first_overlap(&ego, &ob, self.steps, 0.0) {
                return Err(PrecheckError::Obstacle {
                    index,
                    t: k as f32 * DT,
                });
            }
        }
        let lanes = scene.lane_points();
        if !lanes.is_empty() {
            let e = scene.ego_now();
            let now = Footprint::new(Vec2::new(e.x, e.y), e.yaw, len, wid);
            let allowed = self
                .margin
                .max(footprint_outside(lanes, &now.corners()) + 0.05);
            for t in OFFROAD_FROM..self.steps {
                let fp = Footprint::new(Vec2::from(self.ego_xy[t]), self.ego_yaw[t], len, wid);
                let by = footprint_outside(lanes, &fp.corners());
                if by > allowed {
                    return Err(PrecheckError::Offroad {
                        by,
                        t: t as f32 * DT,
                    });
                }
            }
        }
        Ok(())
    }

    /// The followed trajectory `traj` from `now_ns` against the agents of `scene` ahead of the
    /// ego at constant velocity over `steps` steps (the supervisor's per-tick watch; an agent
    /// behind is not the plan's to avoid by braking).
    pub fn watch(
        &mut self,
        traj: &Trajectory,
        now_ns: i64,
        scene: &SceneInput,
        steps: usize,
    ) -> Option<PrecheckError> {
        self.sample(traj, now_ns);
        self.agent_conflict(scene, steps.min(TRAJ_POINTS), true)
    }

    fn sample(&mut self, traj: &Trajectory, now_ns: i64) {
        for t in 0..TRAJ_POINTS {
            let p = sample_at(traj, now_ns + t as i64 * DT_NS).unwrap_or_default();
            self.ego_xy[t] = [p.x, p.y];
            self.ego_yaw[t] = p.yaw;
        }
    }

    /// The first observed agent the sampled ego trajectory meets within `steps`.
    fn agent_conflict(
        &mut self,
        scene: &SceneInput,
        steps: usize,
        ahead_only: bool,
    ) -> Option<PrecheckError> {
        let e = scene.ego_now();
        let heading = Vec2::new(e.yaw.cos(), e.yaw.sin());
        let ego_pos = Vec2::new(e.x, e.y);
        let ego = Track {
            xy: &self.ego_xy[..],
            yaw: &self.ego_yaw[..],
            length: scene.ego.length,
            width: scene.ego.width,
        };
        for a in scene.agents() {
            if a.valid & (1 << (HISTORY - 1)) == 0 {
                continue;
            }
            let s = a.history[HISTORY - 1];
            let pos = Vec2::new(s.x, s.y);
            let vel = Vec2::new(s.vx, s.vy);
            if ahead_only {
                // Behind the ego's rear bumper: not the plan's to avoid by braking (beside it,
                // as in a lane change, it is).
                if (pos - ego_pos).dot(heading) < -0.5 * scene.ego.length {
                    continue;
                }
                // A braking agent goes on braking (to a stop): constant velocity would miss a
                // lead that brakes hard.
                let decel = braking(a);
                constant_deceleration(pos, vel, decel, &mut self.other_xy[..]);
            } else {
                constant_velocity(pos, vel, &mut self.other_xy[..]);
            }
            self.other_yaw.fill(s.yaw);
            let other = Track {
                xy: &self.other_xy[..],
                yaw: &self.other_yaw[..],
                length: a.length,
                width: a.width,
            };
            if let Some(k) = first_conflict(&ego, &other, steps, 0.0) {
                return Some(PrecheckError::Agent {
                    id: a.id,
                    t: k as f32 * DT,
                });
            }
        }
        None
    }
}

/// How hard `a` is braking, m/s² (≥ 0), from its speed over the last half second of history.
fn braking(a: &vigil_interfaces::Agent) -> f32 {
    const BACK: usize = 5;
    let all = (1u32 << HISTORY) - 1;
    let need = all & !((1u32 << (HISTORY - 1 - BACK)) - 1);
    if a.valid & need != need {
        return 0.0;
    }
    let (now, then) = (a.history[HISTORY - 1], a.history[HISTORY - 1 - BACK]);
    let speed = |s: vigil_interfaces::AgentState| Vec2::new(s.vx, s.vy).length();
    ((speed(then) - speed(now)) / (BACK as f32 * DT)).clamp(0.0, 10.0)
}

/// Positions every `DT` of an agent at `pos` moving at `vel` and braking at `decel` to a stop.
fn constant_deceleration(pos: Vec2, vel: Vec2, decel: f32, out: &mut [[f32; 2]]) {
    let v = vel.length();
    let dir = if v > 1e-3 { vel / v } else { Vec2::ZERO };
    let t_stop = if decel > 0.0 {
        v / decel
    } else {
        f32::INFINITY
    };
    for (k, o) in out.iter_mut().enumerate() {
        let t = (k as f32 * DT).min(t_stop);
        let p = pos + dir * (v * t - 0.5 * decel * t * t);
        *o = [p.x, p.y];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_interfaces::testing::valid_scene;

    /// A trajectory from (0, 0) at `v` m/s, drifting sideways at `vy` m/s.
    fn traj(v: f32, vy: f32, t0: i64) -> Trajectory {
        let mut tr: Trajectory = bytemuck::Zeroable::zeroed();
        tr.t0_ns = t0;
        tr.num_points = TRAJ_POINTS as u32;
        for i in 0..TRAJ_POINTS {
            let t = i as f32 * DT;
            tr.points[i] = TrajPoint {
                t,
                x: v * t,
                y: vy * t,
                yaw: vy.atan2(v),
                v: (v * v + vy * vy).sqrt(),
                ..Default::default()
            };
        }
        tr
    }

    #[test]
    fn following_the_lead_at_its_speed_passes() {
        let s = valid_scene(2_000_000_000);
        let mut c = Precheck::new(3.0, 2.0, 0.3);
        assert_eq!(
            c.check(&traj(8.0, 0.0, 2_000_000_000), 2_000_000_000, &s),
            Ok(())
        );
    }

    #[test]
    fn the_watch_sees_a_lead_that_brakes_hard() {
        // The lead 7 m ahead (centre to centre) has braked from 12 to 8 m/s over the last
        // half second (8 m/s²); the ego follows at 8 m/s. At constant velocity the gap holds;
        // braking on, the lead stops within 1 s and the ego runs into it.
        let t0 = 2_000_000_000;
        let mut s = valid_scene(t0);
        for k in 0..HISTORY {
            let back = (HISTORY - 1 - k) as f32 * DT;
            let v = 8.0 + 8.0 * back.min(0.5);
            let h = &mut s.agents[0].history[k];
            h.vx = v;
            h.x = 7.0 - 8.0 * back;
        }
        let mut c = Precheck::new(3.0, 2.0, 0.3);
        let steps = 11;
        let e = c.watch(&traj(8.0, 0.0, t0), t0, &s, steps);
        assert!(
            matches!(e, Some(PrecheckError::Agent { id: 100, .. })),
            "{e:?}"
        );
        // Steady at 8 m/s it is no conflict.
        let s = valid_scene(t0);
        assert_eq!(c.watch(&traj(8.0, 0.0, t0), t0, &s, steps), None);
    }

    #[test]
    fn running_into_the_lead_is_refused() {
        // The lead is 20 m ahead at 8 m/s; at 20 m/s the ego reaches it in under 2 s.
        let s = valid_scene(2_000_000_000);
        let mut c = Precheck::new(3.0, 2.0, 0.3);
        let e = c.check(&traj(20.0, 0.0, 2_000_000_000), 2_000_000_000, &s);
        assert!(
            matches!(e, Err(PrecheckError::Agent { id: 100, .. })),
            "{e:?}"
        );
    }

    #[test]
    fn a_plan_heading_further_off_in_its_first_half_second_is_refused() {
        // The vehicle is 0.4 m over the right edge (corners at y = -2.15 against -1.75); the
        // plan swerves 0.4 m further out within 0.3 s and is back where the vehicle is by 0.5 s.
        // The fault campaign's checker finds such a plan off-road; so must this check, from the
        // first step (it looked from 0.5 s on).
        let t0 = 2_000_000_000;
        let mut s = valid_scene(t0);
        s.num_agents = 0;
        let y0 = -1.75 + 0.4 - s.ego.width / 2.0;
        s.ego.history[HISTORY - 1].y = y0;
        let mut tr = traj(8.0, 0.0, t0);
        for i in 0..TRAJ_POINTS {
            let t = i as f32 * DT;
            let bump = |t: f32| {
                if t < 0.5 {
                    0.4 * (core::f32::consts::PI * t / 0.5).sin()
                } else {
                    0.0
                }
            };
            tr.points[i].y = y0 - bump(t);
            tr.points[i].yaw = (bump(t) - bump(t + 0.01)).atan2(0.08);
        }
        let mut c = Precheck::new(3.0, 2.0, 0.3);
        let e = c.check(&tr, t0, &s);
        assert!(
            matches!(e, Err(PrecheckError::Offroad { t, .. }) if t < 0.5),
            "{e:?}"
        );
        // Staying where it is, it is not refused for being over the line already.
        for i in 0..TRAJ_POINTS {
            tr.points[i].y = y0;
            tr.points[i].yaw = 0.0;
        }
        assert_eq!(c.check(&tr, t0, &s), Ok(()));
    }

    #[test]
    fn leaving_the_road_and_hitting_an_obstacle_are_refused() {
        let mut s = valid_scene(2_000_000_000);
        s.num_agents = 0;
        let mut c = Precheck::new(3.0, 2.0, 0.3);
        // 2 m/s to the right: out of the road (y < -1.75 - 0.3 for the corners) within 1 s.
        let e = c.check(&traj(8.0, -2.0, 2_000_000_000), 2_000_000_000, &s);
        assert!(matches!(e, Err(PrecheckError::Offroad { .. })), "{e:?}");
        s.num_obstacles = 1;
        s.obstacles[0] = Obstacle {
            x: 15.0,
            y: 0.0,
            yaw: 0.0,
            length: 4.0,
            width: 2.0,
            kind: ObstacleKind::Parked as u32,
        };
        let e = c.check(&traj(8.0, 0.0, 2_000_000_000), 2_000_000_000, &s);
        assert!(
            matches!(e, Err(PrecheckError::Obstacle { index: 0, .. })),
            "{e:?}"
        );
    }
}
