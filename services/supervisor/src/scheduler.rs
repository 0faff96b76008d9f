//! The adaptive scheduler: when to plan, which trajectory the vehicle gets.
//!
//! Pure and deterministic: it sees scene time (from the messages) and what arrived, never the
//! wall clock, so a lockstep run is repeatable bit for bit. Deadlines (wall time) are enforced
//! by the caller, which reports a missed verdict or plan as `None`.
//!
//! Per tick the caller asks [`Scheduler::plan_reason`] (replan now? — no plan, cycle ended,
//! deviation, invalid plan, or every tick in `fixed` mode), then feeds the monitor's verdict to
//! [`Scheduler::on_verdict`] (danger or a missed verdict also ask for a plan), then the plan
//! (or its absence) to [`Scheduler::on_plan`], and finally takes the tick's trajectory from
//! [`Scheduler::output`]: the current plan while it is valid and confirmed safe, else a
//! minimal-risk stop along the last valid path.

use glam::Vec2;
use vigil_interfaces::config::{Config, LimitsConfig, SchedulingMode};
use vigil_interfaces::*;
use vigil_safety::kinematics::{sample_at, wrap};
use vigil_safety::validate::{TrajectoryError, validate_continuity, validate_trajectory};

use crate::fallback::{end_at_standstill, stop_along};
use crate::precheck::{Precheck, PrecheckError};
use crate::stitch::{Jump, rebase, rebase_holding, stitch};

/// The scheduler's settings, in scene-time nanoseconds where they are times.
#[derive(Debug, Clone)]
pub struct SchedulerConfig {
    pub mode: SchedulingMode,
    pub t_safe_ns: i64,
    /// [`Config::validity_ns`].
    pub validity_ns: i64,
    pub plan_ticks: u32,
    pub max_deviation: f32,
    pub max_heading_deviation: f32,
    pub min_remaining_ns: i64,
    pub max_unconfirmed_ns: i64,
    /// Consecutive dangers on fresh plans that end in a stop.
    pub max_danger_replans: u32,
    /// Run the network-free check before adopting a plan (`fallback.precheck`).
    pub precheck: bool,
    pub precheck_horizon: f64,
    pub precheck_cv: f64,
    /// The per-tick watch of the followed plan (`fallback.watch`), over `watch_steps` steps.
    pub watch: bool,
    pub watch_steps: usize,
    pub offroad_margin: f32,
    /// Adaptive scheduling without the monitor: nothing confirms a plan, none is required.
    pub unmonitored: bool,
    pub comfort_decel: f32,
    pub emergency_decel: f32,
    pub emergency_ttc: f32,
    pub limits: LimitsConfig,
}

impl From<&Config> for SchedulerConfig {
    fn from(c: &Config) -> Self {
        Self {
            mode: c.scheduling.mode,
            t_safe_ns: time::secs_to_ns(c.scheduling.t_safe),
            validity_ns: c.validity_ns(),
            plan_ticks: c.plan_ticks(),
            max_deviation: c.scheduling.max_deviation as f32,
            max_heading_deviation: c.scheduling.max_heading_deviation as f32,
            min_remaining_ns: time::secs_to_ns(c.monitor.min_remaining),
            max_unconfirmed_ns: c.fallback.max_unconfirmed_ms as i64 * 1_000_000,
            max_danger_replans: c.fallback.max_danger_replans,
            precheck: c.fallback.precheck,
            precheck_horizon: c.fallback.precheck_horizon,
            precheck_cv: c.fallback.precheck_cv,
            watch: c.fallback.watch,
            watch_steps: (c.fallback.watch_cv / DT as f64).round() as usize + 1,
            offroad_margin: c.monitor.offroad_margin as f32,
            unmonitored: c.scheduling.mode == SchedulingMode::Adaptive && !c.monitor.enabled,
            comfort_decel: c.fallback.comfort_decel as f32,
            emergency_decel: c.fallback.emergency_decel as f32,
            emergency_ttc: c.fallback.emergency_ttc as f32,
            limits: c.limits.clone(),
        }
    }
}

/// The ego's state now, from the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ego {
    pub pos: Vec2,
    pub yaw: f32,
    pub speed: f32,
}

impl Ego {
    /// The ego's current state in `scene`.
    pub fn of(scene: &SceneInput) -> Self {
        let e = scene.ego_now();
        Self {
            pos: Vec2::new(e.x, e.y),
            yaw: e.yaw,
            speed: (e.vx * e.vx + e.vy * e.vy).sqrt(),
        }
    }

    /// The ego's current state in a scene that failed validation, if that state itself is
    /// usable (finite, within the scene frame's range): a stop can start from it.
    pub fn of_rejected(scene: &SceneInput) -> Option<Self> {
        let e = Self::of(scene);
        let ok = |v: f32, max: f32| v.is_finite() && v.abs() <= max;
        (ok(e.pos.x, 1e6) && ok(e.pos.y, 1e6) && ok(e.yaw, 100.0) && ok(e.speed, 100.0))
            .then_some(e)
    }
}

#[derive(Debug, Clone, Copy)]
struct PlanState {
    plan_id: u64,
    adopted_ns: i64,
    /// When the monitor last said `Safe` about this plan; `None` until it has.
    confirmed_ns: Option<i64>,
}

/// What the last plan delivery did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlanOutcome {
    /// Adopted; the jump it would have caused unstitched.
    Adopted(Jump),
    /// Arrived but failed validation.
    Invalid(TrajectoryError),
    /// Valid, but the supervisor's own network-free check found it unsafe.
    Unsafe(PrecheckError),
    /// Arrived with a non-ok status or for another snapshot.
    Refused,
    /// The planner found no candidate safe (`PlanStatus::NoSafeCandidate`): the minimal-risk
    /// stop takes over at once, whatever the current plan.
    NoSafe,
    /// Did not arrive before its deadline.
    Missed,
}

/// The scheduler.
pub struct Scheduler {
    cfg: SchedulerConfig,
    plan: Option<PlanState>,
    /// The stitched current plan (valid while `plan` is `Some`).
    active: Box<Trajectory>,
    precheck: Precheck,
    /// The minimal-risk trajectory, valid while `fallback` is `Some`.
    fallback_traj: Box<Trajectory>,
    fallback: Option<TrajectorySource>,
    /// Why the last failed plan was requested; asked again every tick while it fails.
    retry: Option<PlanReason>,
    /// Collision time the monitor predicted for the current trajectory (s; NEVER if none).
    danger_ttc: f32,
    scratch: Box<Trajectory>,
    xy: Box<[[f32; 2]; TRAJ_POINTS]>,
    s: Box<[f32; TRAJ_POINTS]>,
    last_events: u32,
    /// Workers named by this tick's `WORKER_*` events.
    last_workers: u8,
    last_jump: Jump,
    shaper: Box<vigil_safety::shape::Shaper>,
    /// Stop whatever the plan (see [`Scheduler::stop`]).
    stopping: bool,
    /// Scene time of the last well-formed verdict (any status): the monitor is alive.
    last_verdict_ns: Option<i64>,
    /// Consecutive `Danger` verdicts on fresh plans.
    danger_streak: u32,
    /// The streak reached its limit: stop, and plan again only from standstill.
    danger_stop: bool,
}

impl Scheduler {
    /// A scheduler with no plan. All buffers are allocated here.
    pub fn new(cfg: SchedulerConfig) -> Self {
        Self {
            precheck: Precheck::new(cfg.precheck_horizon, cfg.precheck_cv, cfg.offroad_margin),
            cfg,
            plan: None,
            active: boxed_zeroed(),
            fallback_traj: boxed_zeroed(),
            fallback: None,
            retry: None,
            danger_ttc: vigil_safety::ttc::NEVER,
            scratch: boxed_zeroed(),
            xy: Box::new([[0.0; 2]; TRAJ_POINTS]),
            s: Box::new([0.0; TRAJ_POINTS]),
            last_events: 0,
            last_workers: 0,
            last_jump: Jump::default(),
            shaper: Box::default(),
            stopping: false,
            last_verdict_ns: None,
            danger_streak: 0,
            danger_stop: false,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &SchedulerConfig {
        &self.cfg
    }

    /// Forget everything (a new episode).
    pub fn reset(&mut self) {
        self.plan = None;
        self.fallback = None;
        self.retry = None;
        self.danger_ttc = vigil_safety::ttc::NEVER;
        self.last_verdict_ns = None;
        self.danger_streak = 0;
        self.danger_stop = false;
    }

    /// Whether the monitor has spoken recently enough for a new plan to be adopted: a plan is
    /// only driven where the monitor will judge it.
    fn monitor_alive(&self, now_ns: i64) -> bool {
        self.cfg.unmonitored
            || self.cfg.mode == SchedulingMode::Fixed
            || self
                .last_verdict_ns
                .is_some_and(|t| now_ns - t <= self.cfg.max_unconfirmed_ns)
    }

    /// Id of the current plan, if any.
    pub fn plan_id(&self) -> Option<u64> {
        self.plan.map(|p| p.plan_id)
    }

    /// Whether the vehicle is on a fallback.
    pub fn fallback(&self) -> Option<TrajectorySource> {
        self.fallback
    }

    /// Should a plan be requested at `now_ns`, before hearing from the monitor?
    pub fn plan_reason(&self, now_ns: i64, ego: &Ego) -> Option<PlanReason> {
        let Some(plan) = self.plan else {
            return Some(self.retry.unwrap_or(PlanReason::Startup));
        };
        if self.cfg.mode == SchedulingMode::Fixed {
            return Some(PlanReason::Periodic);
        }
        if self.fallback.is_some() {
            return Some(self.retry.unwrap_or(PlanReason::InvalidPlan));
        }
        if self.active.end_ns() - now_ns < self.cfg.min_remaining_ns {
            return Some(PlanReason::InvalidPlan);
        }
        if let Some(p) = sample_at(&self.active, now_ns) {
            let off = (Vec2::new(p.x, p.y) - ego.pos).length();
            let moving = ego.speed > 1.0;
            if off > self.cfg.max_deviation
                || (moving && wrap(p.yaw - ego.yaw).abs() > self.cfg.max_heading_deviation)
            {
                return Some(PlanReason::Deviation);
            }
        }
        // Replan when the cycle T_plan = n·T_safe has elapsed (half a tick of tolerance).
        let age = now_ns - plan.adopted_ns;
        if age + self.cfg.t_safe_ns / 2 >= self.cfg.plan_ticks as i64 * self.cfg.t_safe_ns {
            return Some(PlanReason::Periodic);
        }
        None
    }

    /// Take the monitor's verdict on the trajectory published last tick (`None`: missed its
    /// deadline). Returns a reason to plan now, if any.
    ///
    /// A missed or corrupt verdict confirms nothing and is no reason to replan (a replan would
    /// only put a fresh, never-checked plan on the vehicle); the plan ages towards
    /// `max_unconfirmed` instead. A `Danger` is never dropped: it stays on the current plan
    /// (which then cannot be kept) until a plan replaces it, and `max_danger_replans` of them in
    /// a row on fresh plans end in a stop.
    pub fn on_verdict(
        &mut self,
        now_ns: i64,
        verdict: Option<&SafetyVerdict>,
    ) -> Option<PlanReason> {
        let v = verdict?;
        let Ok(status) = VerdictStatus::try_from(v.status) else {
            // A corrupt verdict confirms nothing.
            return None;
        };
        self.last_verdict_ns = Some(now_ns);
        let current = self.plan.map_or(0, |p| p.plan_id);
        if v.plan_id != current && self.fallback.is_none() {
            // About a trajectory we no longer publish: no information on the current one.
            return None;
        }
        match status {
            VerdictStatus::Safe => {
                if let Some(p) = self.plan.as_mut()
                    && v.plan_id == p.plan_id
                    && self.fallback.is_none()
                {
                    p.confirmed_ns = Some(now_ns);
                    self.danger_streak = 0;
                }
                self.danger_ttc = vigil_safety::ttc::NEVER;
                None
            }
            VerdictStatus::Danger => {
                self.danger_ttc = if v.collision_time.is_finite() {
                    v.collision_time
                } else {
                    0.0
                };
                self.last_events |= events::DANGER;
                if v.plan_id != 0 && v.plan_id == current {
                    self.danger_streak += 1;
                    if self.danger_streak >= self.cfg.max_danger_replans {
                        self.danger_stop = true;
                    }
                }
                Some(PlanReason::Safety)
            }
            VerdictStatus::NoTrajectory => None,
        }
    }

    /// The supervisor's own watch of the plan being followed, after the tick's verdict: the
    /// observed agents ahead at constant velocity (`fallback.watch_cv`). A conflict is a
    /// `Danger` (it asks for a plan, the plan cannot be kept, N of them end in a stop) that the
    /// monitor's `Safe` this tick does not clear — one wrong network, or a monitor stuck at
    /// `Safe`, does not drive the vehicle into what it can see.
    pub fn on_watch(&mut self, now_ns: i64, scene: &SceneInput) -> Option<PlanReason> {
        if !self.cfg.watch || self.fallback.is_some() {
            return None;
        }
        let p = self.plan?;
        let PrecheckError::Agent { t, .. } =
            self.precheck
                .watch(&self.active, now_ns, scene, self.cfg.watch_steps)?
        else {
            return None;
        };
        self.danger_ttc = self.danger_ttc.min(t);
        self.last_events |= events::WATCH_CONFLICT | events::DANGER;
        if p.plan_id != 0 {
            self.danger_streak += 1;
            if self.danger_streak >= self.cfg.max_danger_replans {
                self.danger_stop = true;
            }
        }
        Some(PlanReason::Safety)
    }

    /// Take the plan answering this tick's request (`None`: missed its deadline), stitch and
    /// validate it, then settle what the vehicle gets this tick.
    /// `scene` is this tick's (what the network-free check judges the plan against).
    pub fn on_plan(
        &mut self,
        now_ns: i64,
        ego: &Ego,
        scene: &SceneInput,
        reason: PlanReason,
        plan: Option<&Plan>,
        snapshot_seq: u64,
    ) -> PlanOutcome {
        let outcome = match plan {
            None => {
                self.last_events |= events::PLAN_DEADLINE_MISS;
                PlanOutcome::Missed
            }
            Some(p)
                if p.status == PlanStatus::NoSafeCandidate as u8
                    && p.snapshot_seq == snapshot_seq =>
            {
                self.last_events |= events::NO_SAFE_PLAN;
                PlanOutcome::NoSafe
            }
            Some(p) if p.status != PlanStatus::Ok as u8 || p.snapshot_seq != snapshot_seq => {
                PlanOutcome::Refused
            }
            // Nothing would judge it (the monitor is silent), or plans kept being dangerous
            // and the vehicle has not come to a stop yet: no new plan is driven.
            Some(_) if !self.monitor_alive(now_ns) || (self.danger_stop && ego.speed > 0.5) => {
                PlanOutcome::Refused
            }
            Some(p) => {
                let old = self.plan.is_some().then_some(&*self.active);
                let old = if self.fallback.is_some() {
                    Some(&*self.fallback_traj)
                } else {
                    old
                };
                // The plan as received must already be valid (the planner shapes it; a corrupt
                // one is refused here, not made drivable by the stitch), and so must the result.
                let jump = stitch(
                    &p.trajectory,
                    old,
                    ego.pos,
                    ego.speed,
                    self.cfg.max_deviation,
                    &self.cfg.limits,
                    &mut self.shaper,
                    &mut self.xy,
                    &mut self.scratch,
                );
                // Continuity with what the vehicle follows now, where it still follows it.
                let followed = old.filter(|o| {
                    sample_at(o, now_ns).is_some_and(|q| {
                        (Vec2::new(q.x, q.y) - ego.pos).length() <= self.cfg.max_deviation
                    })
                });
                let valid = validate_trajectory(&p.trajectory, ego.pos, &self.cfg.limits)
                    .and_then(|()| validate_trajectory(&self.scratch, ego.pos, &self.cfg.limits))
                    .and_then(|()| match followed {
                        Some(o) => validate_continuity(&self.scratch, o, now_ns, &self.cfg.limits),
                        None => Ok(()),
                    });
                let unsafe_ = match valid {
                    Ok(()) if self.cfg.precheck => {
                        self.precheck.check(&self.scratch, now_ns, scene).err()
                    }
                    _ => None,
                };
                match (valid, unsafe_) {
                    (Ok(()), Some(e)) => {
                        self.last_events |= events::PLAN_UNSAFE;
                        PlanOutcome::Unsafe(e)
                    }
                    (Ok(()), None) => {
                        core::mem::swap(&mut self.active, &mut self.scratch);
                        self.plan = Some(PlanState {
                            plan_id: p.plan_id,
                            adopted_ns: now_ns,
                            confirmed_ns: None,
                        });
                        if self.danger_stop {
                            // Planning again from standstill after a danger stop.
                            self.danger_streak = 0;
                        }
                        self.danger_stop = false;
                        self.fallback = None;
                        self.retry = None;
                        self.danger_ttc = vigil_safety::ttc::NEVER;
                        self.last_events |= events::REPLANNED;
                        self.last_jump = jump;
                        PlanOutcome::Adopted(jump)
                    }
                    (Err(e), _) => {
                        self.last_events |= events::PLAN_INVALID;
                        PlanOutcome::Invalid(e)
                    }
                }
            }
        };
        if !matches!(outcome, PlanOutcome::Adopted(_)) {
            self.retry = Some(reason);
            let force = matches!(outcome, PlanOutcome::NoSafe);
            self.keep_or_fall_back_with(now_ns, ego, reason, true, force);
        }
        outcome
    }

    /// No plan was requested this tick; settle what the vehicle gets (a danger or missed
    /// verdict without a request still ends the plan when it cannot be kept).
    pub fn without_plan(&mut self, now_ns: i64, ego: &Ego) {
        // Every tick: a plan the monitor has not confirmed for too long, or last judged
        // dangerous, is not kept just because no plan was asked for.
        self.keep_or_fall_back(now_ns, ego, PlanReason::Startup, true);
    }

    /// A scene was rejected or a snapshot missed: nothing can be checked this tick.
    pub fn unchecked_tick(&mut self, now_ns: i64, ego: &Ego) {
        self.keep_or_fall_back(now_ns, ego, PlanReason::Watchdog, false);
    }

    /// Fall back to the minimal-risk stop along the current path now and stay on it whatever
    /// the plan (a worker was given up: nothing can be planned or checked any more).
    pub fn stop(&mut self, now_ns: i64, ego: &Ego) {
        self.stopping = true;
        self.keep_or_fall_back(now_ns, ego, PlanReason::Watchdog, false);
    }

    /// Plan again after [`Scheduler::stop`] (the worker given up is healthy again): the stop
    /// the vehicle is on is kept until a new plan is adopted, requested from the next tick on.
    pub fn resume(&mut self) {
        self.stopping = false;
    }

    /// `observed`: `ego` is where the vehicle is now (from this tick's scene), not the last
    /// known state of a tick whose scene was rejected or did not come.
    fn keep_or_fall_back(&mut self, now_ns: i64, ego: &Ego, reason: PlanReason, observed: bool) {
        self.keep_or_fall_back_with(now_ns, ego, reason, observed, false);
    }

    /// `force`: fall back even when the current plan could be kept.
    fn keep_or_fall_back_with(
        &mut self,
        now_ns: i64,
        ego: &Ego,
        reason: PlanReason,
        observed: bool,
        force: bool,
    ) {
        if let Some(p) = self.plan
            && !force
        {
            let remaining = self.active.end_ns() - now_ns;
            // Unconfirmed for too long since its adoption or its last `Safe` verdict.
            let since = p.confirmed_ns.unwrap_or(p.adopted_ns);
            let confirmed = self.cfg.unmonitored || now_ns - since <= self.cfg.max_unconfirmed_ns;
            // The monitor's last word on this plan was `Danger`: it is not kept, whatever the
            // request that was out (a danger is never lost behind a pending request).
            let safe = self.danger_ttc >= vigil_safety::ttc::NEVER;
            // A plan the vehicle has drifted away from (it was not replaced: the new ones failed)
            // is not a trajectory to publish any more.
            let near = !observed || self.near(&self.active, now_ns, ego);
            if !self.stopping
                && !self.danger_stop
                && self.fallback.is_none()
                && remaining >= self.cfg.min_remaining_ns
                && confirmed
                && safe
                && near
            {
                return; // keep the current plan
            }
        }
        let kind = if self.danger_ttc < self.cfg.emergency_ttc {
            TrajectorySource::EmergencyStop
        } else {
            TrajectorySource::ComfortStop
        };
        let escalate = self.fallback == Some(TrajectorySource::ComfortStop)
            && kind == TrajectorySource::EmergencyStop;
        // A stop built for a later time than now (the supervisor assumed time went on while the
        // source was silent, and the source came back with an earlier time) would start ahead of
        // the vehicle: build it again from the plan, at now.
        let ahead = self.fallback.is_some() && self.fallback_traj.t0_ns > now_ns;
        // Likewise a stop the vehicle is no longer on: build it again from where it is.
        let astray = observed
            && self.fallback.is_some()
            && !ahead
            && !self.near(&self.fallback_traj, now_ns, ego);
        if self.fallback.is_none() || escalate || ahead || astray {
            let decel = if kind == TrajectorySource::EmergencyStop {
                self.cfg.emergency_decel
            } else {
                self.cfg.comfort_decel
            };
            // Stop along the path the vehicle was following; from where it is, at its speed.
            let source = if self.fallback.is_some() && !ahead {
                Some(&*self.fallback_traj)
            } else {
                self.plan.is_some().then_some(&*self.active)
            };
            let path_len = match source {
                Some(t) => {
                    rebase(t, now_ns, &mut self.scratch);
                    self.scratch.num_points as usize
                }
                None => 0,
            };
            let v0 = match source.and_then(|t| sample_at(t, now_ns)) {
                Some(p) => p.v.min(ego.speed.max(p.v)),
                None => ego.speed,
            };
            // From where the vehicle is: a path it has drifted from is moved onto it (its shape
            // kept), so the stop never starts away from the vehicle.
            if observed && path_len > 0 {
                let off = ego.pos - Vec2::new(self.scratch.points[0].x, self.scratch.points[0].y);
                if off.length() > self.cfg.max_deviation {
                    for q in &mut self.scratch.points[..path_len] {
                        q.x += off.x;
                        q.y += off.y;
                    }
                }
            }
            // The stop begins at the vehicle's pose and blends into the path (`stop_along`);
            // without a fresh observation, at the path's own start.
            let (start, yaw) = match self.scratch.points[..path_len].first() {
                Some(p) if !observed => (Vec2::new(p.x, p.y), p.yaw),
                _ => (ego.pos, ego.yaw),
            };
            let path = &self.scratch.points[..path_len];
            let mut out: Trajectory = bytemuck::Zeroable::zeroed();
            stop_along(
                path,
                start,
                yaw,
                v0,
                decel,
                &self.cfg.limits,
                now_ns,
                &mut self.s,
                &mut out,
            );
            *self.fallback_traj = out;
            self.fallback = Some(kind);
            tracing::warn!(
                kind = kind.name(),
                reason = reason.name(),
                "falling back to a minimal-risk stop"
            );
        }
    }

    /// Whether `traj` at `now_ns` still describes the vehicle: within `max_deviation` of it,
    /// the distance beyond which a replan is asked for and a stitch no longer blends (so a kept
    /// plan or stop never starts farther from the vehicle than that; `limits.start_tolerance`
    /// is the looser bound on a new plan computed from a snapshot the vehicle has since left).
    fn near(&self, traj: &Trajectory, now_ns: i64, ego: &Ego) -> bool {
        sample_at(traj, now_ns)
            .is_some_and(|q| (Vec2::new(q.x, q.y) - ego.pos).length() <= self.cfg.max_deviation)
    }

    /// The tick's trajectory, re-based to start at `now_ns`, with what happened this tick.
    pub fn output(
        &mut self,
        tick: u64,
        now_ns: i64,
        ego: &Ego,
        replan_reason: Option<PlanReason>,
        out: &mut ActiveTrajectory,
    ) {
        if self.plan.is_none() && self.fallback.is_none() {
            self.keep_or_fall_back(now_ns, ego, PlanReason::Startup, false);
        }
        let (traj, source, plan_id) = match self.fallback {
            Some(kind) => (
                &*self.fallback_traj,
                kind,
                self.plan.map_or(0, |p| p.plan_id),
            ),
            None => match self.plan {
                Some(p) => (&*self.active, TrajectorySource::Plan, p.plan_id),
                None => (&*self.fallback_traj, TrajectorySource::ComfortStop, 0),
            },
        };
        if source == TrajectorySource::Plan {
            rebase(traj, now_ns, &mut out.trajectory);
        } else {
            rebase_holding(traj, now_ns, &mut out.trajectory);
        }
        // What the vehicle gets if nothing newer comes: the trajectory comes to rest by its end
        // (`scratch` is free between ticks).
        end_at_standstill(
            &mut out.trajectory,
            self.cfg.comfort_decel,
            &self.cfg.limits,
            &mut self.s,
            &mut self.scratch,
        );
        out.valid_until_ns = now_ns + self.cfg.validity_ns;
        out.tick = tick;
        out.plan_id = if source == TrajectorySource::Plan {
            plan_id
        } else {
            0
        };
        out.source = source as u8;
        let replanned = self.last_events & events::REPLANNED != 0;
        out.replan_reason = match (replanned, replan_reason) {
            (true, Some(r)) => r as u8,
            _ => 255,
        };
        let mut ev = self.last_events;
        if self.fallback.is_some() {
            ev |= events::FALLBACK;
        }
        out.events = ev;
        out.workers = self.last_workers;
        let j = if replanned {
            self.last_jump
        } else {
            Jump::default()
        };
        out.jump_position = j.position;
        out.jump_heading = j.heading;
        out.jump_curvature = j.curvature;
        self.last_events = 0;
        self.last_workers = 0;
    }

    /// Add event bits to this tick (deadline misses seen by the caller, rejected scenes…).
    pub fn flag(&mut self, bits: u32) {
        self.last_events |= bits;
    }

    /// Add a `WORKER_*` event bit about `worker` to this tick.
    pub fn flag_worker(&mut self, bits: u32, worker: WorkerKind) {
        self.flag_workers(bits, 1 << worker as u8);
    }

    /// Add `WORKER_*` event bits about the workers of `mask` (bit `1 << WorkerKind`).
    pub fn flag_workers(&mut self, bits: u32, mask: u8) {
        self.last_events |= bits;
        self.last_workers |= mask;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: i64 = 100_000_000;

    /// A scene with nothing in it: the pre-adoption check has nothing to object to (its own
    /// tests are in `precheck.rs`).
    static EMPTY: std::sync::LazyLock<SceneInput> =
        std::sync::LazyLock::new(bytemuck::Zeroable::zeroed);

    fn cfg(mode: SchedulingMode) -> SchedulerConfig {
        let mut c = Config::default();
        c.scheduling.mode = mode;
        SchedulerConfig::from(&c)
    }

    use vigil_interfaces::testing::straight_plan as plan;

    /// The monitor speaks before the first plan (at startup it has nothing to judge yet): a
    /// plan is only adopted where the monitor is alive.
    fn monitor_up(s: &mut Scheduler, now: i64) {
        s.on_verdict(now, Some(&verdict(0, VerdictStatus::NoTrajectory, 1e9)));
    }

    /// An adaptive scheduler with the monitor up, on plan 1 (straight along +x from 0) since 0.
    fn on_first_plan() -> Scheduler {
        let mut s = Scheduler::new(cfg(SchedulingMode::Adaptive));
        monitor_up(&mut s, 0);
        s.on_plan(
            0,
            &ego_at(0),
            &EMPTY,
            PlanReason::Startup,
            Some(&plan(1, 0, 0, 0.0)),
            0,
        );
        s
    }

    fn ego_at(t_ns: i64) -> Ego {
        Ego {
            pos: Vec2::new(10.0 * t_ns as f32 * 1e-9, 0.0),
            yaw: 0.0,
            speed: 10.0,
        }
    }

    fn verdict(plan_id: u64, status: VerdictStatus, collision_time: f32) -> Box<SafetyVerdict> {
        let mut v: Box<SafetyVerdict> = boxed_zeroed();
        v.plan_id = plan_id;
        v.status = status as u8;
        v.collision_time = collision_time;
        v
    }

    /// Run `ticks` ticks with a perfect planner and monitor; returns the ticks that replanned.
    fn run(sched: &mut Scheduler, ticks: u64, danger_at: &[u64]) -> Vec<(u64, PlanReason)> {
        let mut replans = vec![];
        let mut next_id = 1;
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        for k in 0..ticks {
            let now = k as i64 * S;
            let ego = ego_at(now);
            let mut reason = sched.plan_reason(now, &ego);
            let v = verdict(
                sched.plan_id().unwrap_or(0),
                if danger_at.contains(&k) {
                    VerdictStatus::Danger
                } else {
                    VerdictStatus::Safe
                },
                2.0,
            );
            if let Some(r) = sched.on_verdict(now, Some(&v)) {
                reason = reason.or(Some(r));
            }
            if let Some(r) = reason {
                let p = plan(next_id, k, now, ego.pos.x);
                next_id += 1;
                assert!(matches!(
                    sched.on_plan(now, &ego, &EMPTY, r, Some(&p), k),
                    PlanOutcome::Adopted(_)
                ));
                replans.push((k, r));
            } else {
                sched.without_plan(now, &ego);
            }
            sched.output(k, now, &ego, reason, &mut out);
            assert_eq!(out.trajectory.t0_ns, now);
            assert!((out.trajectory.points[0].x - ego.pos.x).abs() < 1e-3);
            // What the vehicle would drive out with nothing newer: it comes to rest, and it is
            // told to expect something newer within a tick and a half.
            let last = out.trajectory.points().last().copied().unwrap();
            assert_eq!(last.v, 0.0, "tick {k}: ends at {} m/s", last.v);
            assert_eq!(out.valid_until_ns, now + 3 * S / 2, "tick {k}");
        }
        replans
    }

    #[test]
    fn adaptive_replans_exactly_every_t_plan() {
        let mut s = Scheduler::new(cfg(SchedulingMode::Adaptive));
        let r = run(&mut s, 100, &[]);
        let ticks: Vec<u64> = r.iter().map(|x| x.0).collect();
        assert_eq!(ticks, vec![0, 20, 40, 60, 80]);
        assert_eq!(r[0].1, PlanReason::Startup);
        assert!(r[1..].iter().all(|x| x.1 == PlanReason::Periodic));
    }

    #[test]
    fn danger_replans_in_the_same_tick() {
        let mut s = Scheduler::new(cfg(SchedulingMode::Adaptive));
        let r = run(&mut s, 50, &[13]);
        assert!(r.contains(&(13, PlanReason::Safety)), "{r:?}");
        // The cycle restarts at the safety replan.
        assert!(r.contains(&(33, PlanReason::Periodic)), "{r:?}");
    }

    #[test]
    fn fixed_replans_every_tick() {
        let mut s = Scheduler::new(cfg(SchedulingMode::Fixed));
        let r = run(&mut s, 30, &[]);
        assert_eq!(r.len(), 30);
    }

    #[test]
    fn missed_plan_keeps_a_confirmed_plan_then_falls_back() {
        let mut s = Scheduler::new(cfg(SchedulingMode::Adaptive));
        let ego = ego_at(0);
        let p = plan(1, 0, 0, 0.0);
        monitor_up(&mut s, 0);
        s.on_plan(0, &ego, &EMPTY, PlanReason::Startup, Some(&p), 0);
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        // Tick 1: verdict safe, then a requested plan misses its deadline → keep plan 1.
        let now = S;
        s.on_verdict(now, Some(&verdict(1, VerdictStatus::Safe, 1e9)));
        assert_eq!(
            s.on_plan(now, &ego_at(now), &EMPTY, PlanReason::Periodic, None, 1),
            PlanOutcome::Missed
        );
        s.output(1, now, &ego_at(now), None, &mut out);
        assert_eq!(out.source, TrajectorySource::Plan as u8);
        assert_ne!(out.events & events::PLAN_DEADLINE_MISS, 0);
        // Verdicts missing for longer than max_unconfirmed (500 ms): the plan can't be kept.
        let mut k = 2;
        loop {
            let now = k * S;
            // A missed verdict is no reason to replan: the plan only ages.
            let r = s.on_verdict(now, None);
            assert_eq!(r, None);
            s.on_plan(
                now,
                &ego_at(now),
                &EMPTY,
                PlanReason::Watchdog,
                None,
                k as u64,
            );
            s.output(k as u64, now, &ego_at(now), None, &mut out);
            if out.source != TrajectorySource::Plan as u8 {
                break;
            }
            k += 1;
            assert!(k < 20);
        }
        assert_eq!(out.source, TrajectorySource::ComfortStop as u8);
        assert_eq!(out.trajectory.points().last().unwrap().v, 0.0);
        assert!(
            k * S - S > 500_000_000 - S,
            "kept the unconfirmed plan for {} ms",
            (k - 1) * 100
        );
        // The stop decelerates from the plan's speed at the comfort rate.
        assert!(
            (out.trajectory.points[10].v - 7.5).abs() < 0.1,
            "{:?}",
            out.trajectory.points[10]
        );
        // While the monitor stays silent, no plan is adopted (nothing would judge it)…
        let now = k * S;
        let p = plan(9, k as u64, now, ego_at(now).pos.x);
        assert_eq!(
            s.on_plan(
                now,
                &ego_at(now),
                &EMPTY,
                PlanReason::Watchdog,
                Some(&p),
                k as u64
            ),
            PlanOutcome::Refused
        );
        // …once it speaks again (about the stop it sees), a good plan ends the fallback.
        s.on_verdict(now, Some(&verdict(0, VerdictStatus::Safe, 1e9)));
        assert!(matches!(
            s.on_plan(
                now,
                &ego_at(now),
                &EMPTY,
                PlanReason::Watchdog,
                Some(&p),
                k as u64
            ),
            PlanOutcome::Adopted(_)
        ));
        s.output(
            k as u64,
            now,
            &ego_at(now),
            Some(PlanReason::Watchdog),
            &mut out,
        );
        assert_eq!(out.source, TrajectorySource::Plan as u8);
        assert_eq!(out.plan_id, 9);
    }

    #[test]
    fn danger_without_a_new_plan_falls_back_and_escalates() {
        let mut s = on_first_plan();
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        let now = S;
        assert_eq!(
            s.on_verdict(now, Some(&verdict(1, VerdictStatus::Danger, 2.0))),
            Some(PlanReason::Safety)
        );
        s.on_plan(now, &ego_at(now), &EMPTY, PlanReason::Safety, None, 1);
        s.output(1, now, &ego_at(now), None, &mut out);
        assert_eq!(out.source, TrajectorySource::ComfortStop as u8);
        // The fallback itself is now predicted to collide within emergency_ttc → emergency stop.
        let now = 2 * S;
        s.on_verdict(now, Some(&verdict(0, VerdictStatus::Danger, 0.5)));
        s.on_plan(now, &ego_at(now), &EMPTY, PlanReason::Safety, None, 2);
        s.output(2, now, &ego_at(now), None, &mut out);
        assert_eq!(out.source, TrajectorySource::EmergencyStop as u8);
        assert!(
            (out.trajectory.points[5].a + 7.0).abs() < 1e-3,
            "{:?}",
            out.trajectory.points[5]
        );
    }

    #[test]
    fn invalid_plan_is_refused() {
        let mut s = Scheduler::new(cfg(SchedulingMode::Adaptive));
        let mut p = plan(1, 0, 0, 0.0);
        p.trajectory.points[30].x = f32::NAN;
        monitor_up(&mut s, 0);
        let o = s.on_plan(0, &ego_at(0), &EMPTY, PlanReason::Startup, Some(&p), 0);
        assert!(matches!(o, PlanOutcome::Invalid(_)), "{o:?}");
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        s.output(0, 0, &ego_at(0), None, &mut out);
        assert_eq!(out.source, TrajectorySource::ComfortStop as u8);
        assert!(out.trajectory.points().iter().all(|p| p.x.is_finite()));
        // A plan for another snapshot is refused too.
        assert_eq!(
            s.on_plan(
                S,
                &ego_at(S),
                &EMPTY,
                PlanReason::Startup,
                Some(&plan(2, 7, S, 1.0)),
                1
            ),
            PlanOutcome::Refused
        );
    }

    #[test]
    fn stop_ends_a_confirmed_plan_and_stays() {
        let mut s = on_first_plan();
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        for k in 1..4 {
            let now = k * S;
            s.stop(now, &ego_at(now));
            s.output(k as u64, now, &ego_at(now), None, &mut out);
            assert_eq!(out.source, TrajectorySource::ComfortStop as u8, "tick {k}");
            // Along the plan's path, from where the plan said the vehicle was when it began.
            assert!(
                out.trajectory.points().iter().all(|p| p.y.abs() < 1e-4),
                "tick {k}"
            );
            if k == 1 {
                assert!((out.trajectory.points[0].x - ego_at(now).pos.x).abs() < 1e-3);
            }
        }
    }

    /// A stack that was degraded plans again once resumed: a plan adopted then is kept on the
    /// ticks after (still stopping, the next tick would drop it for the stop again).
    #[test]
    fn resume_after_a_stop_keeps_the_next_plan() {
        for resumed in [true, false] {
            let mut s = on_first_plan();
            let mut out: Box<ActiveTrajectory> = boxed_zeroed();
            s.stop(S, &ego_at(S));
            s.output(1, S, &ego_at(S), None, &mut out);
            assert_eq!(out.source, TrajectorySource::ComfortStop as u8);
            if resumed {
                s.resume();
            }
            assert!(
                s.plan_reason(2 * S, &ego_at(2 * S)).is_some(),
                "a plan is wanted"
            );
            monitor_up(&mut s, 2 * S);
            let p = plan(2, 2, 2 * S, ego_at(2 * S).pos.x);
            let o = s.on_plan(
                2 * S,
                &ego_at(2 * S),
                &EMPTY,
                PlanReason::InvalidPlan,
                Some(&p),
                2,
            );
            assert!(matches!(o, PlanOutcome::Adopted(_)), "{o:?}");
            s.without_plan(3 * S, &ego_at(3 * S));
            s.output(3, 3 * S, &ego_at(3 * S), None, &mut out);
            let want = if resumed {
                TrajectorySource::Plan
            } else {
                TrajectorySource::ComfortStop
            };
            assert_eq!(out.source, want as u8, "resumed: {resumed}");
        }
    }

    #[test]
    fn a_stop_built_ahead_of_time_is_built_again_when_time_comes_back() {
        let mut s = on_first_plan();
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        // Silent source: the supervisor goes on to 1 s and falls back there (the plan is
        // unconfirmed by then).
        s.unchecked_tick(10 * S, &ego_at(0));
        s.output(0, 10 * S, &ego_at(0), None, &mut out);
        assert_eq!(out.source, TrajectorySource::ComfortStop as u8);
        assert!((out.trajectory.points[0].x - 10.0).abs() < 1e-3);
        // The source comes back at 0.2 s (where the vehicle is, 2 m on): the stop must start
        // there, not 8 m ahead.
        s.unchecked_tick(2 * S, &ego_at(2 * S));
        s.output(1, 2 * S, &ego_at(2 * S), None, &mut out);
        assert_eq!(out.source, TrajectorySource::ComfortStop as u8);
        assert_eq!(out.trajectory.t0_ns, 2 * S);
        assert!(
            (out.trajectory.points[0].x - 2.0).abs() < 1e-3,
            "{:?}",
            out.trajectory.points[0]
        );
    }

    #[test]
    fn the_vehicle_drifting_off_a_kept_plan_gets_a_stop_from_where_it_is() {
        let mut s = on_first_plan();
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        // 0.8 m off the plan: replans fail, the plan is kept (within `max_deviation`).
        let mut ego = ego_at(S);
        ego.pos.y = 0.8;
        s.on_plan(S, &ego, &EMPTY, PlanReason::Deviation, None, 1);
        s.output(1, S, &ego, None, &mut out);
        assert_eq!(out.source, TrajectorySource::Plan as u8);
        // 2.5 m off (anything beyond `max_deviation`, though within the start tolerance a new
        // plan may have): not publishable any more; the stop starts at the vehicle, along the
        // path.
        let mut ego = ego_at(2 * S);
        ego.pos.y = 2.5;
        s.on_plan(2 * S, &ego, &EMPTY, PlanReason::Deviation, None, 2);
        s.output(2, 2 * S, &ego, None, &mut out);
        assert_eq!(out.source, TrajectorySource::ComfortStop as u8);
        let p0 = out.trajectory.points[0];
        assert!(
            (Vec2::new(p0.x, p0.y) - ego.pos).length() < 1e-3,
            "{p0:?} vs {:?}",
            ego.pos
        );
        assert!(
            out.trajectory
                .points()
                .iter()
                .all(|p| (p.y - 2.5).abs() < 1e-3)
        );
        // The vehicle leaves that stop too: it is built again from where it is.
        let mut ego = ego_at(3 * S);
        ego.pos.y = -0.5;
        s.on_plan(3 * S, &ego, &EMPTY, PlanReason::Deviation, None, 3);
        s.output(3, 3 * S, &ego, None, &mut out);
        let p0 = out.trajectory.points[0];
        assert!(
            (Vec2::new(p0.x, p0.y) - ego.pos).length() < 1e-3,
            "{p0:?} vs {:?}",
            ego.pos
        );
    }

    #[test]
    fn nothing_is_published_farther_from_the_vehicle_than_max_deviation() {
        // Between `max_deviation` (1 m) and the start tolerance (2 m): a kept plan, then a kept
        // stop, are built again from the vehicle (a campaign's checker bounds starts at 1 m).
        let mut s = on_first_plan();
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        for (k, y) in [(1, 1.3f32), (2, 0.0), (3, 1.2)] {
            let mut ego = ego_at(k * S);
            ego.pos.y = y;
            s.on_plan(k * S, &ego, &EMPTY, PlanReason::Deviation, None, k as u64);
            s.output(k as u64, k * S, &ego, None, &mut out);
            assert_eq!(out.source, TrajectorySource::ComfortStop as u8, "tick {k}");
            let p0 = out.trajectory.points[0];
            let d = (Vec2::new(p0.x, p0.y) - ego.pos).length();
            assert!(d <= 1.0, "tick {k}: starts {d} m from the vehicle");
        }
    }

    #[test]
    fn a_stop_starts_with_the_vehicle_heading_and_meets_the_path() {
        // Mid-turn, the vehicle points 0.35 rad left of the straight plan it is on when the
        // planner gives up: the stop starts where it points and is on the path within the blend.
        let mut s = on_first_plan();
        let mut ego = ego_at(S);
        ego.yaw = 0.35;
        let mut np = plan(2, 1, S, 1.0);
        np.status = PlanStatus::NoSafeCandidate as u8;
        s.on_plan(S, &ego, &EMPTY, PlanReason::Periodic, Some(&np), 1);
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        s.output(1, S, &ego, None, &mut out);
        assert_eq!(out.source, TrajectorySource::ComfortStop as u8);
        let pts = out.trajectory.points();
        assert!((pts[0].yaw - 0.35).abs() < 1e-3, "{:?}", pts[0]);
        // Its first step goes the way the vehicle points.
        let dir = (pts[1].y - pts[0].y).atan2(pts[1].x - pts[0].x);
        assert!((dir - 0.35).abs() < 0.05, "first step at {dir} rad");
        // It turns back towards the path (at 10 m/s and 0.35 rad the blend within half the
        // lateral-acceleration limit is longer than the stop), never wider than the line the
        // vehicle points along.
        let last = pts[pts.len() - 1];
        let line = (last.x - 1.0) * 0.35f32.tan();
        assert!(last.y < 0.5 * line && last.v == 0.0, "{last:?}");
        assert!(
            pts.iter()
                .all(|p| p.y >= -1e-3 && p.y <= (p.x - 1.0) * 0.35f32.tan() + 1e-3)
        );
        vigil_safety::validate::validate_trajectory(&out.trajectory, ego.pos, &s.cfg.limits)
            .unwrap();
    }

    #[test]
    fn deviation_triggers_a_replan() {
        let s = on_first_plan();
        let mut ego = ego_at(5 * S);
        assert_eq!(s.plan_reason(5 * S, &ego), None);
        ego.pos.y = 1.5;
        assert_eq!(s.plan_reason(5 * S, &ego), Some(PlanReason::Deviation));
    }

    #[test]
    fn with_the_monitor_absent_nothing_unchecked_is_driven_beyond_max_unconfirmed() {
        // The monitor answers once, then falls silent for good. Before: every missed verdict
        // asked for a plan, and every adopted plan counted as confirmed, so the vehicle drove
        // on fresh unchecked plans forever.
        let mut s = Scheduler::new(cfg(SchedulingMode::Adaptive));
        monitor_up(&mut s, 0);
        let p = plan(1, 0, 0, 0.0);
        s.on_plan(0, &ego_at(0), &EMPTY, PlanReason::Startup, Some(&p), 0);
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        let mut next = 2;
        for k in 1..40i64 {
            let now = k * S;
            let ego = ego_at(now);
            let mut reason = s.plan_reason(now, &ego);
            assert_eq!(
                s.on_verdict(now, None),
                None,
                "a missed verdict asked for a plan"
            );
            reason = reason.or(None);
            match reason {
                Some(r) => {
                    let p = plan(next, k as u64, now, ego.pos.x);
                    next += 1;
                    s.on_plan(now, &ego, &EMPTY, r, Some(&p), k as u64);
                }
                None => s.without_plan(now, &ego),
            }
            s.output(k as u64, now, &ego, reason, &mut out);
            if now > 500_000_000 {
                assert_ne!(
                    out.source,
                    TrajectorySource::Plan as u8,
                    "tick {k}: an unchecked plan reached the vehicle"
                );
            }
        }
    }

    #[test]
    fn a_danger_is_never_lost_behind_a_pending_request() {
        let mut s = on_first_plan();
        s.on_verdict(S, Some(&verdict(1, VerdictStatus::Safe, 1e9)));
        // A periodic request is out when the monitor says Danger on plan 1; the plan then
        // misses its deadline. Before: the plan judged dangerous was kept (the request's reason
        // was not Safety).
        let now = 2 * S;
        assert_eq!(
            s.on_verdict(now, Some(&verdict(1, VerdictStatus::Danger, 2.5))),
            Some(PlanReason::Safety)
        );
        s.on_plan(now, &ego_at(now), &EMPTY, PlanReason::Periodic, None, 2);
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        s.output(2, now, &ego_at(now), Some(PlanReason::Periodic), &mut out);
        assert_eq!(out.source, TrajectorySource::ComfortStop as u8);
        assert_ne!(out.events & events::DANGER, 0);
    }

    #[test]
    fn consecutive_dangers_on_fresh_plans_end_in_a_stop() {
        let mut s = on_first_plan();
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        // Every fresh plan is judged dangerous (collision in 3 s: no emergency).
        for k in 1..=3i64 {
            let now = k * S;
            let ego = ego_at(now);
            let r = s.on_verdict(now, Some(&verdict(k as u64, VerdictStatus::Danger, 3.0)));
            assert_eq!(r, Some(PlanReason::Safety));
            let p = plan(k as u64 + 1, k as u64, now, ego.pos.x);
            let o = s.on_plan(now, &ego, &EMPTY, PlanReason::Safety, Some(&p), k as u64);
            s.output(k as u64, now, &ego, Some(PlanReason::Safety), &mut out);
            if k < 3 {
                assert!(matches!(o, PlanOutcome::Adopted(_)), "tick {k}: {o:?}");
                assert_eq!(out.source, TrajectorySource::Plan as u8);
            } else {
                // The third danger in a row: no fresh plan any more while the vehicle moves.
                assert_eq!(o, PlanOutcome::Refused, "tick {k}");
                assert_eq!(out.source, TrajectorySource::ComfortStop as u8);
            }
        }
        // A dangerous verdict with a short collision time escalates the stop.
        let now = 4 * S;
        s.on_verdict(now, Some(&verdict(0, VerdictStatus::Danger, 0.8)));
        s.without_plan(now, &ego_at(now));
        s.output(4, now, &ego_at(now), None, &mut out);
        assert_eq!(out.source, TrajectorySource::EmergencyStop as u8);
        // From standstill, planning starts again.
        let still = Ego {
            speed: 0.0,
            ..ego_at(now)
        };
        let now = 5 * S;
        s.on_verdict(now, Some(&verdict(0, VerdictStatus::Safe, 1e9)));
        let p = plan(9, 5, now, still.pos.x);
        assert!(matches!(
            s.on_plan(now, &still, &EMPTY, PlanReason::InvalidPlan, Some(&p), 5),
            PlanOutcome::Adopted(_)
        ));
    }

    #[test]
    fn a_valid_plan_into_an_observed_car_is_refused_before_adoption() {
        // The lead of `valid_scene` is 20 m ahead at 8 m/s; a plan at 20 m/s runs into it.
        let scene = vigil_interfaces::testing::valid_scene(0);
        let mut s = Scheduler::new(cfg(SchedulingMode::Adaptive));
        monitor_up(&mut s, 0);
        let mut p = plan(1, 0, 0, 0.0);
        for (i, q) in p.trajectory.points.iter_mut().enumerate() {
            let t = i as f32 * DT;
            q.x = 20.0 * t;
            q.v = 20.0;
        }
        // The ego already at 20 m/s: it closes 12 m/s on a 15 m gap.
        let ego = Ego {
            pos: Vec2::ZERO,
            yaw: 0.0,
            speed: 20.0,
        };
        let o = s.on_plan(0, &ego, &scene, PlanReason::Startup, Some(&p), 0);
        assert!(
            matches!(o, PlanOutcome::Unsafe(PrecheckError::Agent { id: 100, .. })),
            "{o:?}"
        );
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        s.output(0, 0, &ego, Some(PlanReason::Startup), &mut out);
        assert_ne!(out.events & events::PLAN_UNSAFE, 0);
        assert_ne!(out.source, TrajectorySource::Plan as u8);
        // Following it at its speed is adopted.
        let ego = Ego { speed: 8.0, ..ego };
        let mut slow = plan(2, 0, 0, 0.0);
        for (i, q) in slow.trajectory.points.iter_mut().enumerate() {
            q.x = 8.0 * i as f32 * DT;
            q.v = 8.0;
        }
        let o = s.on_plan(0, &ego, &scene, PlanReason::Startup, Some(&slow), 0);
        assert!(matches!(o, PlanOutcome::Adopted(_)), "{o:?}");
    }

    #[test]
    fn the_watch_stops_a_plan_into_a_car_the_monitor_calls_safe() {
        let mut scene = vigil_interfaces::testing::valid_scene(0);
        let mut s = Scheduler::new(cfg(SchedulingMode::Adaptive));
        monitor_up(&mut s, 0);
        let ego = Ego {
            pos: Vec2::ZERO,
            yaw: 0.0,
            speed: 8.0,
        };
        let mut p = plan(1, 0, 0, 0.0);
        for (i, q) in p.trajectory.points.iter_mut().enumerate() {
            q.x = 8.0 * i as f32 * DT;
            q.v = 8.0;
        }
        let o = s.on_plan(0, &ego, &scene, PlanReason::Startup, Some(&p), 0);
        assert!(matches!(o, PlanOutcome::Adopted(_)), "{o:?}");
        // Nothing ahead within the watch: nothing to say.
        assert_eq!(s.on_watch(0, &scene), None);
        // The lead brakes to a stop 8 m ahead; the monitor (stuck) still says Safe.
        let lead = &mut scene.agents[0].history[HISTORY - 1];
        lead.x = 8.0;
        lead.vx = 0.0;
        assert_eq!(
            s.on_verdict(S, Some(&verdict(1, VerdictStatus::Safe, 1e9))),
            None
        );
        assert_eq!(s.on_watch(S, &scene), Some(PlanReason::Safety));
        // No plan comes in time: the plan is not kept; contact within 1 s is an emergency.
        s.on_plan(S, &ego, &scene, PlanReason::Safety, None, 1);
        let mut out: Box<ActiveTrajectory> = boxed_zeroed();
        s.output(1, S, &ego, Some(PlanReason::Safety), &mut out);
        assert_eq!(out.source, TrajectorySource::EmergencyStop as u8);
        assert_ne!(out.events & events::WATCH_CONFLICT, 0);
        // Agents behind the ego are not the watch's: the same car 8 m behind says nothing.
        let mut s = Scheduler::new(cfg(SchedulingMode::Adaptive));
        monitor_up(&mut s, 0);
        s.on_plan(
            0,
            &ego,
            &vigil_interfaces::testing::valid_scene(0),
            PlanReason::Startup,
            Some(&p),
            0,
        );
        scene.agents[0].history[HISTORY - 1].x = -8.0;
        scene.agents[0].history[HISTORY - 1].vx = 12.0;
        assert_eq!(s.on_watch(S, &scene), None);
    }
}
