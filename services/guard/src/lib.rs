//! # vigil-guard
//!
//! The controller's side of the contract. The vehicle tracks the newest `ActiveTrajectory`
//! the supervisor sent; a plan runs 8 s, so a supervisor that dies, hangs or is cut off would
//! leave the vehicle driving out its last plan unchecked. [`Guard`] is what a controller puts in
//! between: while trajectories keep coming it passes the newest on; once the newest is past
//! its `valid_until_ns` (one tick and a half after its start: the next trajectory is due one
//! tick after the last, and may be late by up to half a tick; never trusted beyond
//! [`Guard::silence_ns`] whatever it says), it brakes comfortably along the
//! last one, from where the vehicle is on it, until a fresh trajectory arrives: a supervisor
//! that stops answering has the vehicle braking within one tick of its first missed answer. It is model-free, has no
//! IPC and allocates only when built, so it can live in the controller's own process;
//! `vigil fault campaign` drives its vehicle through it.

use glam::Vec2;
use vigil_interfaces::config::Config;
use vigil_interfaces::{DT, TRAJ_POINTS, Trajectory};
use vigil_safety::kinematics::sample_at;
use vigil_supervisor::fallback::stop_along;

/// The vehicle's guard against a silent stack.
pub struct Guard {
    silence_ns: i64,
    decel: f32,
    limits: vigil_interfaces::config::LimitsConfig,
    last: Box<Trajectory>,
    has_last: bool,
    /// Until when `last` is followed as it is, scene time, ns.
    until_ns: i64,
    stop: Box<Trajectory>,
    engaged: bool,
    s: Box<[f32; TRAJ_POINTS]>,
}

impl Guard {
    /// A guard for a stack run with `cfg`: it stops at `fallback.comfort_decel` within the
    /// stack's `limits` once one tick and a half (`1.5 · scheduling.t_safe`) passed without a
    /// trajectory.
    pub fn new(cfg: &Config) -> Self {
        Self {
            silence_ns: cfg.validity_ns(),
            decel: cfg.fallback.comfort_decel as f32,
            limits: cfg.limits.clone(),
            last: Box::new(bytemuck::Zeroable::zeroed()),
            has_last: false,
            until_ns: 0,
            stop: Box::new(bytemuck::Zeroable::zeroed()),
            engaged: false,
            s: Box::new([0.0; TRAJ_POINTS]),
        }
    }

    /// Longest a trajectory is followed after it started with none newer, ns.
    pub fn silence_ns(&self) -> i64 {
        self.silence_ns
    }

    /// A trajectory arrived from the stack (`ActiveTrajectory::trajectory`, starting at its
    /// `t0_ns`, scene time) with its `valid_until_ns`. The guard trusts it until then, but
    /// never longer than [`Guard::silence_ns`] after its start: a validity that ends before the
    /// trajectory starts, or one from a stack that claims more, changes nothing about how soon
    /// a silent stack is answered with a stop.
    pub fn on_trajectory(&mut self, t: &Trajectory, valid_until_ns: i64) {
        if t.num_points == 0 {
            return;
        }
        *self.last = *t;
        self.until_ns = valid_until_ns.clamp(t.t0_ns, t.t0_ns.saturating_add(self.silence_ns));
        self.has_last = true;
        self.engaged = false;
    }

    /// A new drive: nothing before counts.
    pub fn reset(&mut self) {
        self.has_last = false;
        self.engaged = false;
    }

    /// Whether the vehicle is on the guard's stop.
    pub fn engaged(&self) -> bool {
        self.engaged
    }

    /// What the vehicle tracks at scene time `now_ns`: the newest trajectory, or, when it
    /// started more than [`Guard::silence_ns`] ago, a comfortable stop along it from where it
    /// has the vehicle now. `None` before any trajectory.
    pub fn track(&mut self, now_ns: i64) -> Option<&Trajectory> {
        if !self.has_last {
            return None;
        }
        if now_ns <= self.until_ns {
            return Some(&self.last);
        }
        if !self.engaged {
            self.engaged = true;
            let here = sample_at(&self.last, now_ns).unwrap_or(self.last.points[0]);
            let pts = self.last.points();
            let from = ((((now_ns - self.last.t0_ns) as f64 * 1e-9) / DT as f64).ceil() as usize)
                .min(pts.len());
            stop_along(
                &pts[from..],
                Vec2::new(here.x, here.y),
                here.yaw,
                here.v,
                self.decel,
                &self.limits,
                now_ns,
                &mut self.s,
                &mut self.stop,
            );
        }
        Some(&self.stop)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_interfaces::testing::straight_plan;

    #[test]
    fn the_last_trajectory_is_followed_for_a_tick_and_a_half_then_a_stop_along_it() {
        let cfg = Config::default();
        let mut g = Guard::new(&cfg);
        assert!(g.track(0).is_none(), "nothing to track yet");
        let plan = straight_plan(1, 1, 0, 0.0);
        let tick = (cfg.scheduling.t_safe * 1e9) as i64;
        g.on_trajectory(&plan.trajectory, cfg.validity_ns());
        // The next answer is due at one tick; late by less than half a tick, it is waited for.
        assert_eq!(
            g.track(tick + tick / 2).unwrap().t0_ns,
            0,
            "a tick and a half: still the plan"
        );
        assert!(!g.engaged());
        // The second tick without an answer: braking.
        let stop = *g.track(2 * tick).unwrap();
        assert!(g.engaged());
        assert_eq!(stop.t0_ns, 2 * tick);
        let p = stop.points();
        // It starts where the plan has the vehicle (10 m/s × 0.2 s along x), at its speed, and
        // comes to rest on the plan's line without braking harder than the comfortable stop.
        assert!(
            (p[0].x - 2.0).abs() < 0.05 && p[0].y.abs() < 1e-3,
            "{:?}",
            p[0]
        );
        assert!((p[0].v - 10.0).abs() < 0.1, "{:?}", p[0]);
        let end = p.last().unwrap();
        assert!(end.v < 0.05, "ends at {} m/s", end.v);
        let need = 2.0 + 10.0 * 10.0 / (2.0 * cfg.fallback.comfort_decel as f32);
        assert!(
            end.x >= need - 0.5,
            "stopped at {} m, comfortable needs {need}",
            end.x
        );
        assert!(p.iter().all(|q| q.y.abs() < 1e-3));
        // A fresh trajectory ends it.
        let next = straight_plan(2, 4, 3 * tick, 3.0);
        g.on_trajectory(&next.trajectory, 3 * tick + cfg.validity_ns());
        assert_eq!(g.track(3 * tick).unwrap().t0_ns, 3 * tick);
        assert!(!g.engaged());
    }

    #[test]
    fn the_validity_a_trajectory_carries_is_kept_but_never_stretched() {
        let cfg = Config::default();
        let tick = (cfg.scheduling.t_safe * 1e9) as i64;
        let plan = straight_plan(1, 1, 0, 0.0);
        // (valid until, the last time it is followed as it is)
        for (until, last) in [
            (tick / 2, tick / 2),         // a shorter validity: braking sooner
            (-5 * tick, 0),               // one that ended before it started: at once
            (50 * tick, g_silence(&cfg)), // one that claims more: the guard's own bound
            (i64::MAX, g_silence(&cfg)),
        ] {
            let mut g = Guard::new(&cfg);
            g.on_trajectory(&plan.trajectory, until);
            assert_eq!(g.track(last).unwrap().t0_ns, 0, "until {until}");
            assert!(!g.engaged(), "until {until}");
            g.track(last + 1).unwrap();
            assert!(g.engaged(), "until {until}: not braking after {last} ns");
        }
    }

    fn g_silence(cfg: &Config) -> i64 {
        Guard::new(cfg).silence_ns()
    }
}
