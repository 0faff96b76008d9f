//! Validation of a plan before it may reach the vehicle: finite, well-formed in time, starting
//! at the ego, within kinematic limits (the checks Autoware's planning validator runs) — both
//! as declared (`v`, `a`, `kappa`) and as the x/y points themselves move: a trajectory whose
//! points jump while its declared fields look harmless is refused. [`validate_continuity`]
//! holds a new trajectory to the one the vehicle follows now.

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
    #[error(
        "point {index}: the points move {what} {geometric:.3}, the trajectory declares {declared:.3}"
    )]
    Inconsistent {
        index: usize,
        what: &'static str,
        geometric: f32,
        declared: f32,
    },
    #[error(
        "at its start it departs from the trajectory followed now by {what} {value:.3} (limit {limit})"
    )]
    Discontinuous {
        what: &'static str,
        value: f32,
        limit: f32,
    },
}

/// How far the motion of the points may differ from the declared speed, m/s (a shaped
/// trajectory's positions integrate its speeds; rounding and the trapezoid leave centimetres).
const SPEED_TOLERANCE: f32 = 0.5;
/// Relative part of the same tolerance.
const SPEED_TOLERANCE_REL: f32 = 0.1;
/// How far the direction of motion may differ from the declared heading, rad (checked where a
/// step moves at least [`MIN_STEP`]).
const HEADING_TOLERANCE: f32 = 0.35;
/// Steps shorter than this carry no reliable direction, m.
const MIN_STEP: f32 = 0.1;
/// Slack on the limits for quantities recomputed from points (finite differences of rounded
/// f32 positions).
const GEOMETRIC_SLACK: f32 = 1.25;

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
    validate_geometry(pts, limits)
}

/// The points' own motion: speed from the step lengths against the declared speed and the
/// speed limit, direction of motion against the declared heading, and the acceleration of the
/// recomputed speed against the limits.
fn validate_geometry(
    pts: &[vigil_interfaces::TrajPoint],
    limits: &LimitsConfig,
) -> Result<(), TrajectoryError> {
    let mut v_prev: Option<f32> = None;
    for i in 1..pts.len() {
        let (a, b) = (&pts[i - 1], &pts[i]);
        let step = Vec2::new(b.x - a.x, b.y - a.y);
        let ds = step.length();
        let v_geo = ds / DT;
        let v_decl = 0.5 * (a.v.abs() + b.v.abs());
        if (v_geo - v_decl).abs() > SPEED_TOLERANCE + SPEED_TOLERANCE_REL * v_decl {
            return Err(TrajectoryError::Inconsistent {
                index: i,
                what: "at speed",
                geometric: v_geo,
                declared: v_decl,
            });
        }
        if v_geo > GEOMETRIC_SLACK * limits.max_speed as f32 {
            return Err(TrajectoryError::Limit {
                index: i,
                what: "speed of the points",
                value: v_geo,
                limit: limits.max_speed as f32,
            });
        }
        if ds >= MIN_STEP {
            let heading = step.y.atan2(step.x);
            // The mean of the two declared headings, taken across the ±π seam.
            let declared = a.yaw + 0.5 * crate::kinematics::wrap(b.yaw - a.yaw);
            let off = crate::kinematics::wrap(heading - declared);
            // A vehicle moving backwards moves against its heading.
            let off = if a.v < 0.0 && b.v < 0.0 {
                crate::kinematics::wrap(off + core::f32::consts::PI)
            } else {
                off
            };
            if off.abs() > HEADING_TOLERANCE {
                return Err(TrajectoryError::Inconsistent {
                    index: i,
                    what: "in direction",
                    geometric: heading,
                    declared,
                });
            }
        }
        if let Some(vp) = v_prev {
            let acc = (v_geo - vp) / DT;
            let (hi, lo) = (limits.max_accel as f32, limits.max_decel as f32);
            if acc > GEOMETRIC_SLACK * hi + SPEED_TOLERANCE / DT
                || -acc > GEOMETRIC_SLACK * lo + SPEED_TOLERANCE / DT
            {
                return Err(TrajectoryError::Limit {
                    index: i,
                    what: "acceleration of the points",
                    value: acc,
                    limit: if acc > 0.0 { hi } else { lo },
                });
            }
        }
        v_prev = Some(v_geo);
    }
    Ok(())
}

/// Hold `new` to `old` (the trajectory the vehicle follows now) at `now_ns`: position within
/// `limits.start_tolerance`, heading within 0.5 rad, speed within 3 m/s. Without a point of
/// `old` at `now_ns` there is nothing to hold it to.
pub fn validate_continuity(
    new: &Trajectory,
    old: &Trajectory,
    now_ns: i64,
    limits: &LimitsConfig,
) -> Result<(), TrajectoryError> {
    let (Some(n), Some(o)) = (
        crate::kinematics::sample_at(new, now_ns),
        crate::kinematics::sample_at(old, now_ns),
    ) else {
        return Ok(());
    };
    let d = Vec2::new(n.x - o.x, n.y - o.y).length();
    let checks = [
        ("position", d, limits.start_tolerance as f32),
        ("heading", crate::kinematics::wrap(n.yaw - o.yaw).abs(), 0.5),
        ("speed", (n.v - o.v).abs(), 3.0),
    ];
    for (what, value, limit) in checks {
        if value > limit {
            return Err(TrajectoryError::Discontinuous { what, value, limit });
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

    #[test]
    fn points_that_jump_are_refused_whatever_the_fields_declare() {
        let l = LimitsConfig::default();
        // A 10 m sideways jump at point 20; every declared field is that of a straight drive.
        let mut t = straight(10.0);
        for p in &mut t.points[20..] {
            p.y += 10.0;
        }
        assert!(matches!(
            validate_trajectory(&t, Vec2::ZERO, &l),
            Err(TrajectoryError::Inconsistent { index: 20, .. })
        ));
        // Points that move at 30 m/s while declaring 10 m/s.
        let mut t = straight(10.0);
        for (i, p) in t.points.iter_mut().enumerate() {
            p.x = i as f32 * DT * 30.0;
        }
        assert!(matches!(
            validate_trajectory(&t, Vec2::ZERO, &l),
            Err(TrajectoryError::Inconsistent {
                what: "at speed",
                ..
            })
        ));
        // Points that move sideways while the heading says straight on.
        let mut t = straight(10.0);
        for (i, p) in t.points.iter_mut().enumerate() {
            p.x = 0.0;
            p.y = i as f32 * DT * 10.0;
        }
        assert!(matches!(
            validate_trajectory(&t, Vec2::ZERO, &l),
            Err(TrajectoryError::Inconsistent {
                what: "in direction",
                ..
            })
        ));
        // A consistent curve at the heading of its motion passes.
        let mut t = straight(10.0);
        let r = 40.0;
        for (i, p) in t.points.iter_mut().enumerate() {
            let th = i as f32 * DT * 10.0 / r;
            p.x = r * th.sin();
            p.y = r * (1.0 - th.cos());
            p.yaw = th;
            p.kappa = 1.0 / r;
        }
        validate_trajectory(&t, Vec2::ZERO, &l).unwrap();
    }

    #[test]
    fn a_new_trajectory_starts_where_the_old_one_is() {
        let l = LimitsConfig::default();
        let old = straight(10.0);
        validate_continuity(&straight(10.0), &old, 0, &l).unwrap();
        let mut shifted = straight(10.0);
        for p in &mut shifted.points {
            p.y += 3.0;
        }
        assert!(matches!(
            validate_continuity(&shifted, &old, 0, &l),
            Err(TrajectoryError::Discontinuous {
                what: "position",
                ..
            })
        ));
        assert!(matches!(
            validate_continuity(&straight(2.0), &old, 0, &l),
            Err(TrajectoryError::Discontinuous { what: "speed", .. })
        ));
    }
}
