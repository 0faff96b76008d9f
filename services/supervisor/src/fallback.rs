//! Minimal-risk manoeuvres: stop along the last valid path, comfortably or in an emergency.

use glam::Vec2;
use vigil_interfaces::{DT, TRAJ_POINTS, TrajPoint, Trajectory};
use vigil_safety::kinematics::{along_path, arc_lengths};

/// Fill `out` with a stop along `path` (scene frame, from its first point; a straight line
/// along `yaw` when `path` is empty) from `start` at speed `v0`, decelerating at `decel`.
/// `t0_ns` is the scene time of the first point. `s` is scratch of `TRAJ_POINTS`.
pub fn stop_along(
    path: &[TrajPoint],
    start: Vec2,
    yaw: f32,
    v0: f32,
    decel: f32,
    t0_ns: i64,
    s: &mut [f32; TRAJ_POINTS],
    out: &mut Trajectory,
) {
    let straight = [TrajPoint { x: start.x, y: start.y, yaw, ..Default::default() }];
    let path = if path.len() >= 2 { path } else { &straight[..] };
    let n_path = path.len().min(TRAJ_POINTS);
    arc_lengths(&path[..n_path], &mut s[..n_path]);
    let v0 = v0.max(0.0);
    out.t0_ns = t0_ns;
    out.num_points = TRAJ_POINTS as u32;
    let t_stop = v0 / decel;
    for j in 0..TRAJ_POINTS {
        let t = j as f32 * DT;
        let (dist, v, a) = if t < t_stop {
            (v0 * t - 0.5 * decel * t * t, v0 - decel * t, -decel)
        } else {
            (0.5 * v0 * t_stop, 0.0, 0.0)
        };
        let (p, h) = along_path(&path[..n_path], &s[..n_path], dist);
        out.points[j] = TrajPoint { t, x: p.x, y: p.y, yaw: h, v, a, kappa: 0.0 };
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
        stop_along(&path, Vec2::ZERO, 0.0, 10.0, 2.5, 0, &mut s, &mut out);
        // 10 m/s at 2.5 m/s² stops after 4 s and 20 m.
        let last = out.points[TRAJ_POINTS - 1];
        assert!((last.x - 20.0).abs() < 1e-3 && last.v == 0.0);
        assert!((out.points[40].x - 20.0).abs() < 1e-3);
        assert!(out.points.windows(2).all(|w| w[1].x >= w[0].x - 1e-6));
        assert_eq!(out.points[10].a, -2.5);
    }

    #[test]
    fn emergency_stop_without_path_goes_straight() {
        let mut s = [0.0; TRAJ_POINTS];
        let mut out: Trajectory = bytemuck::Zeroable::zeroed();
        stop_along(&[], Vec2::new(1.0, 1.0), core::f32::consts::FRAC_PI_2, 14.0, 7.0, 5, &mut s, &mut out);
        let last = out.points[TRAJ_POINTS - 1];
        assert!((last.y - 15.0).abs() < 1e-3 && (last.x - 1.0).abs() < 1e-4, "{last:?}");
        assert_eq!(out.t0_ns, 5);
    }
}
