//! Stitching a new plan onto the trajectory the vehicle is tracking, and measuring the jump a
//! replan would have caused without it.
//!
//! Replanning is where imitation planners lose G² continuity (the paper's motivation for long
//! `T_plan`). The jump between the old trajectory at the stitch time and the new plan's start is
//! reported; the published trajectory blends from the old into the new over `BLEND_S`, then is
//! shaped again (`vigil_safety::shape`): heading, speed, acceleration and curvature come from the
//! blended positions within the limits, so the vehicle sees no step in any of them.

use glam::Vec2;
use vigil_interfaces::config::LimitsConfig;
use vigil_interfaces::{DT, TRAJ_POINTS, Trajectory};
use vigil_safety::kinematics::{sample_at, wrap};
use vigil_safety::shape::Shaper;

/// Seconds over which the old trajectory hands over to the new one.
pub const BLEND_S: f32 = 1.0;

/// Discontinuity between the old trajectory and a new plan at the stitch point.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Jump {
    pub position: f32,
    pub heading: f32,
    pub curvature: f32,
}

/// Stitch `plan` (starting at scene time `plan.t0_ns`) onto `old`, writing `out`.
/// Without `old` (startup) or when the ego is farther than `max_deviation` from `old` (the old
/// trajectory no longer describes the vehicle), the plan is only re-derived, not blended.
/// Returns the jump `old → plan` at the stitch time (zero without `old`).
// Every argument is an input of the one pure computation; the buffers are the caller's so that
// nothing is allocated per tick.
#[allow(clippy::too_many_arguments)]
pub fn stitch(
    plan: &Trajectory,
    old: Option<&Trajectory>,
    ego: Vec2,
    ego_speed: f32,
    max_deviation: f32,
    limits: &LimitsConfig,
    shaper: &mut Shaper,
    xy: &mut [[f32; 2]; TRAJ_POINTS],
    out: &mut Trajectory,
) -> Jump {
    let pts = plan.points();
    let n = pts.len().min(TRAJ_POINTS);
    let t0 = plan.t0_ns;
    let base = old
        .and_then(|o| sample_at(o, t0))
        .filter(|b| (Vec2::new(b.x, b.y) - ego).length() <= max_deviation);
    let mut jump = Jump::default();
    let (yaw0, v0) = match (&base, pts.first()) {
        (Some(b), Some(p)) => {
            jump = Jump {
                position: (Vec2::new(b.x, b.y) - Vec2::new(p.x, p.y)).length(),
                heading: wrap(b.yaw - p.yaw).abs(),
                curvature: (b.kappa - p.kappa).abs(),
            };
            (b.yaw, b.v)
        }
        (None, Some(p)) => (p.yaw, ego_speed),
        _ => (0.0, ego_speed),
    };
    for (j, p) in pts.iter().enumerate().take(n) {
        let mut q = Vec2::new(p.x, p.y);
        if let (Some(o), true) = (old, base.is_some()) {
            let t = j as f32 * DT;
            if t < BLEND_S
                && let Some(op) = sample_at(o, t0 + (t as f64 * 1e9) as i64)
            {
                let w = 0.5 * (1.0 + (core::f32::consts::PI * t / BLEND_S).cos());
                q = Vec2::new(op.x, op.y) * w + q * (1.0 - w);
            }
        }
        xy[j] = [q.x, q.y];
    }
    *out = bytemuck::Zeroable::zeroed();
    out.t0_ns = t0;
    out.num_points = shaper.shape(&xy[..n], yaw0, v0, limits, &mut out.points) as u32;
    jump
}

/// `traj` re-based to start at scene time `now_ns`: points every `DT` from `now_ns` to its end.
/// Consumers then always receive a trajectory whose first point is "now".
pub fn rebase(traj: &Trajectory, now_ns: i64, out: &mut Trajectory) {
    rebase_impl(traj, now_ns, out, false)
}

/// Like [`rebase`] for a stop: beyond its end the trajectory goes on straight, braking as its
/// last point does, to standstill, so it never runs out.
pub fn rebase_holding(traj: &Trajectory, now_ns: i64, out: &mut Trajectory) {
    rebase_impl(traj, now_ns, out, true)
}

fn rebase_impl(traj: &Trajectory, now_ns: i64, out: &mut Trajectory, hold: bool) {
    *out = bytemuck::Zeroable::zeroed();
    out.t0_ns = now_ns;
    let end = traj.end_ns();
    let mut n = 0;
    for j in 0..TRAJ_POINTS {
        let t = now_ns + j as i64 * vigil_interfaces::DT_NS;
        if t > end + 1_000 && !hold {
            break;
        }
        if let Some(mut p) = sample_at(traj, t) {
            p.t = j as f32 * DT;
            if t > end {
                // Past the end: straight on along the last heading with the last point's
                // braking (a stop not finished within the horizon goes on to standstill, one
                // that ended at standstill stays there); the points move as fast as they say.
                let beyond = (t - end) as f32 * 1e-9;
                let a = p.a.min(0.0);
                let tau = if a < 0.0 {
                    beyond.min(p.v / -a)
                } else {
                    beyond
                };
                let d = (p.v * tau + 0.5 * a * tau * tau).max(0.0);
                p.x += p.yaw.cos() * d;
                p.y += p.yaw.sin() * d;
                p.v = (p.v + a * tau).max(0.0);
                if p.v == 0.0 {
                    p.a = 0.0;
                }
                p.kappa = 0.0;
            }
            out.points[j] = p;
            n += 1;
        }
    }
    out.num_points = n as u32;
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_interfaces::TrajPoint;

    fn limits() -> LimitsConfig {
        vigil_interfaces::config::Config::default().limits
    }

    fn line(t0_ns: i64, y: f32, v: f32) -> Trajectory {
        let mut t: Trajectory = bytemuck::Zeroable::zeroed();
        t.t0_ns = t0_ns;
        t.num_points = TRAJ_POINTS as u32;
        for i in 0..TRAJ_POINTS {
            t.points[i] = TrajPoint {
                t: i as f32 * DT,
                x: i as f32 * DT * v,
                y,
                v,
                ..Default::default()
            };
        }
        t
    }

    #[test]
    fn blend_is_continuous_and_jump_is_measured() {
        let old = line(0, 0.0, 10.0);
        // New plan starts 1 s later, offset 0.5 m laterally.
        let mut plan = line(1_000_000_000, 0.5, 10.0);
        for p in plan.points.iter_mut() {
            p.x += 10.0;
        }
        let mut xy = [[0.0; 2]; TRAJ_POINTS];
        let mut out: Trajectory = bytemuck::Zeroable::zeroed();
        let jump = stitch(
            &plan,
            Some(&old),
            Vec2::new(10.0, 0.0),
            10.0,
            1.0,
            &limits(),
            &mut Shaper::default(),
            &mut xy,
            &mut out,
        );
        assert!((jump.position - 0.5).abs() < 1e-4);
        assert_eq!(out.points[0].y, 0.0, "starts on the old trajectory");
        assert!(
            (out.points[20].y - 0.5).abs() < 0.05,
            "ends on the new plan: {}",
            out.points[20].y
        );
        assert!(out.points.windows(2).all(|w| (w[1].y - w[0].y).abs() < 0.1));
        assert!(out.points().iter().all(|p| p.kappa.abs() < 0.1));
    }

    #[test]
    fn no_blend_when_the_ego_left_the_old_trajectory() {
        let old = line(0, 0.0, 10.0);
        let plan = line(0, 3.0, 10.0);
        let mut xy = [[0.0; 2]; TRAJ_POINTS];
        let mut out: Trajectory = bytemuck::Zeroable::zeroed();
        let jump = stitch(
            &plan,
            Some(&old),
            Vec2::new(0.0, 3.0),
            10.0,
            1.0,
            &limits(),
            &mut Shaper::default(),
            &mut xy,
            &mut out,
        );
        assert_eq!(jump, Jump::default());
        assert_eq!(out.points[0].y, 3.0);
    }

    #[test]
    fn rebase_starts_now_and_keeps_the_end() {
        let t = line(0, 0.0, 10.0);
        let mut out: Trajectory = bytemuck::Zeroable::zeroed();
        rebase(&t, 2_000_000_000, &mut out);
        assert_eq!(out.num_points, 61);
        assert!((out.points[0].x - 20.0).abs() < 1e-4 && out.points[0].t == 0.0);
        assert!((out.points[60].x - 80.0).abs() < 1e-3);
    }
}
