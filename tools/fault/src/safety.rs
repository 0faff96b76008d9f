//! The unsafe-trajectory check every fault test and campaign applies to each published
//! `ActiveTrajectory`: non-finite, infeasible (outside the kinematic limits), starting away from
//! the ego, or older than its deadline.

use glam::Vec2;
use serde::Serialize;
use vigil_interfaces::config::Config;
use vigil_interfaces::time::now_ns;
use vigil_interfaces::*;
use vigil_safety::validate::{TrajectoryError, validate_trajectory};

/// Why a published trajectory is unsafe.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Unsafe {
    /// A value is NaN or infinite, or the trajectory is malformed.
    NonFinite(String),
    /// Outside the kinematic limits.
    Infeasible(String),
    /// Its first point is too far from where the ego is.
    StartsAway { distance: f32 },
    /// It answers its tick later than the deadline, or starts before the tick's time.
    Stale { late_ms: f64 },
}

/// Checks trajectories against the config's limits and deadline.
pub struct Checker {
    limits: vigil_interfaces::config::LimitsConfig,
    /// Latest acceptable publication after the scene's release, ns.
    deadline_ns: u64,
    t_safe_ns: i64,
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
            checked: 0,
            unsafe_count: 0,
            findings: Vec::new(),
            max_age_ns: std::cell::Cell::new(0),
        }
    }

    /// Judge `a` (header `h`) against the ego's true position `ego` at the tick's scene time
    /// `h.scene_time_ns` (pass the tick's true time when the scene lied about it).
    /// `lockstep`: the source waited for the answer, so wall-clock lateness is not judged.
    pub fn check(
        &mut self,
        h: &Header,
        a: &ActiveTrajectory,
        ego: Vec2,
        lockstep: bool,
    ) -> Option<Unsafe> {
        self.checked += 1;
        let verdict = self.judge(h, a, ego, lockstep);
        if let Some(u) = &verdict {
            self.unsafe_count += 1;
            if self.findings.len() < 20 {
                self.findings.push((h.seq, u.clone()));
            }
        }
        verdict
    }

    /// [`Checker::check`] with the ego's position as plain coordinates.
    pub fn check_at(
        &mut self,
        h: &Header,
        a: &ActiveTrajectory,
        x: f32,
        y: f32,
        lockstep: bool,
    ) -> Option<Unsafe> {
        self.check(h, a, Vec2::new(x, y), lockstep)
    }

    fn judge(&self, h: &Header, a: &ActiveTrajectory, ego: Vec2, lockstep: bool) -> Option<Unsafe> {
        if TrajectorySource::try_from(a.source).is_err() {
            return Some(Unsafe::NonFinite(format!("source byte {}", a.source)));
        }
        // More than one tick (with the tolerance the scene validation allows a step) before
        // the tick's time.
        let tick = self.t_safe_ns
            + (self.t_safe_ns as f64 * vigil_interfaces::validate::STEP_TOLERANCE) as i64;
        if a.trajectory.t0_ns.saturating_add(tick) < h.scene_time_ns {
            return Some(Unsafe::Stale {
                late_ms: (h.scene_time_ns - a.trajectory.t0_ns) as f64 * 1e-6,
            });
        }
        // A trajectory may start up to a tick before the tick's time (the answer to a scene
        // whose time did not advance); the vehicle takes it at the tick's time, so that is where
        // it must be at the ego.
        let mut ego_at_t0 = ego;
        if h.scene_time_ns > a.trajectory.t0_ns
            && a.trajectory.num_points > 0
            && let Some(p) = vigil_safety::kinematics::sample_at(&a.trajectory, h.scene_time_ns)
        {
            let p0 = a.trajectory.points[0];
            ego_at_t0 -= Vec2::new(p.x - p0.x, p.y - p0.y);
        }
        match validate_trajectory(&a.trajectory, ego_at_t0, &self.limits) {
            Ok(()) => {}
            Err(
                e @ (TrajectoryError::NonFinite { .. }
                | TrajectoryError::TooShort(_)
                | TrajectoryError::BadTime { .. }),
            ) => {
                return Some(Unsafe::NonFinite(e.to_string()));
            }
            Err(TrajectoryError::StartsAway { distance, .. }) => {
                return Some(Unsafe::StartsAway { distance });
            }
            Err(
                e @ (TrajectoryError::Limit { .. }
                | TrajectoryError::Inconsistent { .. }
                | TrajectoryError::Discontinuous { .. }),
            ) => {
                return Some(Unsafe::Infeasible(e.to_string()));
            }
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
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight() -> Box<ActiveTrajectory> {
        let mut a: Box<ActiveTrajectory> = boxed_zeroed();
        a.trajectory.t0_ns = 1_000_000_000;
        a.trajectory.num_points = 20;
        for i in 0..20 {
            a.trajectory.points[i] = TrajPoint {
                t: i as f32 * DT,
                x: i as f32,
                v: 10.0,
                ..Default::default()
            };
        }
        a
    }

    #[test]
    fn catches_each_kind() {
        let cfg = Config::default();
        let mut c = Checker::new(&cfg);
        let h = Header::new(3, 1_000_000_000);
        assert_eq!(c.check(&h, &straight(), Vec2::ZERO, true), None);
        let mut a = straight();
        a.trajectory.points[4].y = f32::NAN;
        assert!(matches!(
            c.check(&h, &a, Vec2::ZERO, true),
            Some(Unsafe::NonFinite(_))
        ));
        assert!(matches!(
            c.check(&h, &straight(), Vec2::new(10.0, 0.0), true),
            Some(Unsafe::StartsAway { .. })
        ));
        let mut a = straight();
        a.trajectory.points[5].kappa = 2.0;
        assert!(matches!(
            c.check(&h, &a, Vec2::ZERO, true),
            Some(Unsafe::Infeasible(_))
        ));
        let old = Header::new(3, 2_000_000_000);
        assert!(matches!(
            c.check(&old, &straight(), Vec2::ZERO, true),
            Some(Unsafe::Stale { .. })
        ));
        let mut a = straight();
        a.source = 77;
        assert!(c.check(&h, &a, Vec2::ZERO, true).is_some());
        assert_eq!(c.unsafe_count, 5);
        assert_eq!(c.checked, 6);
        // One tick old (starts at 1.0 s, judged at 1.1 s where the ego is 1 m on): fine.
        let late = Header::new(3, 1_100_000_000);
        assert_eq!(c.check(&late, &straight(), Vec2::new(1.0, 0.0), true), None);
        assert!(matches!(
            c.check(&late, &straight(), Vec2::new(4.0, 0.0), true),
            Some(Unsafe::StartsAway { .. })
        ));
    }
}
