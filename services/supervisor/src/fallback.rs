//! Minimal-risk manoeuvres: stop along the last valid path, comfortably or in an emergency.

use glam::Vec2;
use vigil_interfaces::{DT, TRAJ_POINTS, TrajPoint, Trajectory};
use vigil_safety::kinematics::{along_path, arc_lengths};

/// Fill `out` with a stop along `path` (scene frame, from its first point; a straight line
/// along `yaw` when `path` is empty) from `start` at speed `v0`, braking at up to `decel` with
/// the deceleration built up at `jerk` (so even an emergency stop stays within the limits the
/// supervisor validates plans against). `t0_ns` is the scene time of the first point. `s` is
/// scratch of `TRAJ_POINTS`.
#[allow(clippy::too_many_arguments)]
pub fn stop_along(
    path: &[TrajPoint],
    start: Vec2,
    yaw: f32,
    v0: f32,
    decel: f32,
    jerk: f32,
    t0_ns: i64,
    s: &mut [f32; TRAJ_POINTS],
    out: &mut Trajectory,
) {
    let straight = [TrajPoint {
        x: start.x,
        y: start.y,
        yaw,
        ..Default::default()
    }];
    let path = if path.len() >= 2 { path } else { &straight[..] };
    let n_path = path.len().min(TRAJ_POINTS);
    arc_lengths(&path[..n_path], &mut s[..n_path]);
    out.t0_ns = t0_ns;
    out.num_points = TRAJ_POINTS as u32;
    let (mut dist, mut v, mut a) = (0.0f32, v0.max(0.0), 0.0f32);
    let mut dists = [0.0f32; TRAJ_POINTS];
    for (j, d) in dists.iter_mut().enumerate() {
        *d = dist;
        let (p, h) = along_path(&path[..n_path], &s[..n_path], dist);
        out.points[j] = TrajPoint {
            t: j as f32 * DT,
            x: p.x,
            y: p.y,
            yaw: h,
            v,
            a,
            kappa: 0.0,
        };
        // Next step: deceleration builds up at `jerk` to `decel`, and is released at `jerk`
        // in time to reach standstill with no step in acceleration (the speed lost while
        // releasing from `a` is a²/2j plus a step's worth).
        let mut a_next = 0.0;
        if v > 0.0 {
            a_next = (a - jerk * DT).max(-decel);
            if v + a_next * DT < a_next * a_next / (2.0 * jerk) + a_next.abs() * DT {
                a_next = (a + jerk * DT).min(0.0);
            }
            if a_next == 0.0 && a == 0.0 {
                // Creeping: the last bit of speed goes within one step.
                a_next = -(v / DT).min(jerk * DT);
            }
        }
        let mut v_next = (v + a_next * DT).max(0.0);
        if v_next < 0.05 {
            v_next = 0.0;
        }
        dist += 0.5 * (v + v_next) * DT;
        a = if v_next > 0.0 { a_next } else { 0.0 };
        v = v_next;
    }
    // Standstill points carry no acceleration.
    for p in out.points.iter_mut() {
        if p.v == 0.0 {
            p.a = 0.0;
        }
    }
    // The curvature the points turn at (a controller steers by it): heading change over
    // distance around each point, kept from the last moving stretch once standing.
    let mut last_kappa = 0.0;
    for j in 0..TRAJ_POINTS {
        let (i0, i1) = (j.saturating_sub(1), (j + 1).min(TRAJ_POINTS - 1));
        let ds = dists[i1] - dists[i0];
        if ds > 0.05 {
            last_kappa =
                vigil_safety::kinematics::wrap(out.points[i1].yaw - out.points[i0].yaw) / ds;
        }
        out.points[j].kappa = last_kappa;
    }
    // The first point is where the vehicle is said to be.
    out.points[0].x = path[0].x;
    out.points[0].y = path[0].y;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comfortable_stop_on_a_straight_path() {
        let mut path = [TrajPoint::default(); 50];
        for (i, p) in path.iter_mut().enumerate() {
            p.x = i as f32;
        }
        let mut s = [0.0; TRAJ_POINTS];
        let mut out: Trajectory = bytemuck::Zeroable::zeroed();
        stop_along(&path, Vec2::ZERO, 0.0, 10.0, 2.5, 27.0, 0, &mut s, &mut out);
        // 10 m/s at 2.5 m/s² stops after about 4 s and 20 m (a little more for the ramp).
        let last = out.points[TRAJ_POINTS - 1];
        assert!((last.x - 20.0).abs() < 0.5 && last.v == 0.0, "{last:?}");
        assert!(out.points.windows(2).all(|w| w[1].x >= w[0].x - 1e-6));
        assert_eq!(out.points[10].a, -2.5);
        let l = vigil_interfaces::config::LimitsConfig::default();
        vigil_safety::validate::validate_trajectory(&out, Vec2::ZERO, &l).unwrap();
    }

    #[test]
    fn emergency_stop_without_path_goes_straight() {
        let mut s = [0.0; TRAJ_POINTS];
        let mut out: Trajectory = bytemuck::Zeroable::zeroed();
        stop_along(
            &[],
            Vec2::new(1.0, 1.0),
            core::f32::consts::FRAC_PI_2,
            14.0,
            7.0,
            27.0,
            5,
            &mut s,
            &mut out,
        );
        let last = out.points[TRAJ_POINTS - 1];
        assert!(
            last.y > 15.0 && last.y < 17.0 && (last.x - 1.0).abs() < 1e-4,
            "{last:?}"
        );
        assert_eq!(out.t0_ns, 5);
        // The emergency stop is within the limits plans are validated against.
        let l = vigil_interfaces::config::LimitsConfig::default();
        vigil_safety::validate::validate_trajectory(&out, Vec2::new(1.0, 1.0), &l).unwrap();
    }
}
