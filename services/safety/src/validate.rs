//! Validation of a plan before it may reach the vehicle: finite, well-formed in time, starting
//! at the ego, within kinematic limits (the checks Autoware's planning validator runs).

use glam::Vec2;
use thiserror::Error;
use vigil_interfaces::config::LimitsConfig;
use vigil_interfaces::{DT, Trajectory};

/// Why a trajectory was rejected; names the check, the point and the value.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum TrajectoryError {
    #[error("trajectory has {0} points, at least 2 are needed")]
    TooShort(u32),
    #[error("point {index}: {field} is not finite")]
    NonFinite { index: usize, field: &'static str },
    #[error("point {index}: time {t} s does not advance by {DT} s")]
    BadTime { index: usize, t: f32 },
    #[error("starts {distance:.2} m from the ego (limit {limit} m)")]
    StartsAway { distance: f32, limit: f32 },
    #[error("point {index}: {what} {value:.3} exceeds the limit {limit}")]
    Limit {
        index: usize,
        what: &'static str,
        value: f32,
        limit: f32,
    },
}

/// Check `traj` against `limits`; `ego` is the ego's current position.
pub fn validate_trajectory(
    traj: &Trajectory,
    ego: Vec2,
    limits: &LimitsConfig,
) -> Result<(), TrajectoryError> {
    let n = traj.num_points;
    if n < 2 || n as usize > traj.points.len() {
        return Err(TrajectoryError::TooShort(n));
    }
    let pts = traj.points();
    for (i, p) in pts.iter().enumerate() {
        for (field, v) in [
            ("t", p.t),
            ("x", p.x),
            ("y", p.y),
            ("yaw", p.yaw),
            ("v", p.v),
            ("a", p.a),
            ("kappa", p.kappa),
        ] {
            if !v.is_finite() {
                return Err(TrajectoryError::NonFinite { index: i, field });
            }
        }
        if (p.t - i as f32 * DT).abs() > 1e-3 {
            return Err(TrajectoryError::BadTime { index: i, t: p.t });
        }
    }
    let d = (Vec2::new(pts[0].x, pts[0].y) - ego).length();
    if d > limits.start_tolerance as f32 {
        return Err(TrajectoryError::StartsAway {
            distance: d,
            limit: limits.start_tolerance as f32,
        });
    }
    let lim = |index, what, value: f32, limit: f64| {
        if value > limit as f32 {
            Err(TrajectoryError::Limit {
                index,
                what,
                value,
                limit: limit as f32,
            })
        } else {
            Ok(())
        }
    };
    for (i, p) in pts.iter().enumerate() {
        lim(i, "speed", p.v.abs(), limits.max_speed)?;
        lim(i, "acceleration", p.a, limits.max_accel)?;
        lim(i, "deceleration", -p.a, limits.max_decel)?;
        lim(i, "curvature", p.kappa.abs(), limits.max_curvature)?;
        // Point 0 is the vehicle's present state, which no plan can change.
        if i > 0 {
            lim(
                i,
                "lateral acceleration",
                p.v * p.v * p.kappa.abs(),
                limits.max_lat_accel,
            )?;
        }
        if i > 0 {
            lim(
                i,
                "jerk",
                ((p.a - pts[i - 1].a) / DT).abs(),
                limits.max_jerk,
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_interfaces::{TRAJ_POINTS, TrajPoint};

    fn straight(v: f32) -> Trajectory {
        let mut t: Trajectory = bytemuck::Zeroable::zeroed();
        t.num_points = TRAJ_POINTS as u32;
        for i in 0..TRAJ_POINTS {
            t.points[i] = TrajPoint {
                t: i as f32 * DT,
                x: i as f32 * DT * v,
                v,
                ..Default::default()
            };
        }
        t
    }

    #[test]
    fn good_and_bad_plans() {
        let l = LimitsConfig::default();
        validate_trajectory(&straight(10.0), Vec2::ZERO, &l).unwrap();
        let mut t = straight(10.0);
        t.points[7].y = f32::NAN;
        assert_eq!(
            validate_trajectory(&t, Vec2::ZERO, &l),
            Err(TrajectoryError::NonFinite {
                index: 7,
                field: "y"
            })
        );
        assert!(matches!(
            validate_trajectory(&straight(10.0), Vec2::new(5.0, 0.0), &l),
            Err(TrajectoryError::StartsAway { .. })
        ));
        assert!(matches!(
            validate_trajectory(&straight(60.0), Vec2::ZERO, &l),
            Err(TrajectoryError::Limit { what: "speed", .. })
        ));
        let mut t = straight(10.0);
        t.points[10].kappa = 1.0;
        assert!(matches!(
            validate_trajectory(&t, Vec2::ZERO, &l),
            Err(TrajectoryError::Limit {
                what: "curvature",
                ..
            })
        ));
        let mut t = straight(10.0);
        t.points[3].a = -12.0;
        assert!(matches!(
            validate_trajectory(&t, Vec2::ZERO, &l),
            Err(TrajectoryError::Limit {
                what: "deceleration",
                ..
            })
        ));
        let mut t = straight(10.0);
        t.num_points = 1;
        assert_eq!(
            validate_trajectory(&t, Vec2::ZERO, &l),
            Err(TrajectoryError::TooShort(1))
        );
        let mut t = straight(10.0);
        t.points[5].t = 0.9;
        assert!(matches!(
            validate_trajectory(&t, Vec2::ZERO, &l),
            Err(TrajectoryError::BadTime { index: 5, .. })
        ));
    }
}
