//! # vigil-planner
//!
//! The MPP planner process. On each `PlanRequest` it takes the snapshot the request names
//! (read in place from shared memory), runs the interactive autoregressive decoder for the ego
//! and the surrounding vehicles jointly (K modes), and chooses the trajectory:
//! - `planner.selection = "guarded"` (the default, [`guarded`]): every network mode and a set of
//!   rule-based route-following candidates shaped first, gated on the map, obstacles, the
//!   predictions and a constant-velocity forecast, and scored; "no safe candidate" when none
//!   passes;
//! - `"paper"` ([`select`]): the ego mode by confidence penalised for time to collision,
//!   `p̂_k = p_k − α·𝟙(min_i τ_ik < τ0)` (paper §3.3), where τ_ik is the time to collision of ego
//!   mode k against the most confident prediction of agent i.

#![forbid(unsafe_code)]
// Candidates, modes and agents are parallel arrays; loops over them read clearer indexed.
#![allow(clippy::needless_range_loop)]

pub mod guarded;
pub mod select;

use std::time::{Duration, Instant};

use vigil_interfaces::config::PlannerSelection;
use vigil_interfaces::ipc::{Publisher, Received, Subscriber};
use vigil_interfaces::*;
use vigil_model::{Decoded, Model, Workspace};
use vigil_worker::faults::corrupt;
use vigil_worker::{Context, OutputFault, Shutdown, Worker, WorkerError};

use crate::guarded::Guarded;
use crate::select::Selector;

/// The selection the config asks for.
enum Choice {
    Paper(Box<Selector>),
    Guarded(Box<Guarded>),
}

/// The planner's state: the model, its ports and the newest snapshot it holds.
pub struct Planner {
    model: Model,
    ws: Workspace,
    decoded: Box<Decoded>,
    selector: Choice,
    requests: Subscriber<PlanRequest>,
    /// What the vehicle follows now (guarded selection scores consistency with it).
    actives: Subscriber<ActiveTrajectory>,
    active: Box<ActiveTrajectory>,
    has_active: bool,
    snapshots: Subscriber<SceneSnapshot>,
    plans: Publisher<Plan>,
    held: Option<Received<SceneSnapshot>>,
    next_plan_id: u64,
    plan_wait: Duration,
    /// As a standby: the last request seen (stamped header, request, arrival).
    pending: Option<(Header, PlanRequest, Instant)>,
    /// A standby has planned once unpublished (`dry`) to fault its pages in.
    warm: bool,
    dry: bool,
}

impl Worker for Planner {
    const KIND: WorkerKind = WorkerKind::Planner;

    fn start(cx: &mut Context<'_>, model: Model) -> Result<Self, WorkerError> {
        Ok(Self {
            ws: Workspace::new(&model),
            model,
            decoded: boxed_zeroed(),
            selector: match cx.cfg.planner.selection {
                PlannerSelection::Paper => Choice::Paper(Box::new(Selector::new(cx.cfg))),
                PlannerSelection::Guarded => Choice::Guarded(Box::new(Guarded::new(cx.cfg))),
            },
            requests: cx.ipc.subscriber(&cx.node)?,
            actives: cx.ipc.subscriber(&cx.node)?,
            active: boxed_zeroed(),
            has_active: false,
            snapshots: cx.ipc.subscriber(&cx.node)?,
            plans: cx.ipc.publisher(&cx.node)?,
            held: None,
            next_plan_id: first_plan_id(),
            plan_wait: Duration::from_millis(cx.cfg.deadline.plan_ms),
            pending: None,
            warm: false,
            dry: false,
        })
    }

    fn process(&mut self, cx: &mut Context<'_>, timeout: Duration) -> Result<(), WorkerError> {
        // Keep only the newest snapshot borrowed.
        if let Some(s) = self.snapshots.latest()? {
            self.held = Some(s);
        }
        let Some(req) = self.requests.receive_timeout(timeout)? else {
            return Ok(());
        };
        if let Some(a) = self.actives.latest()? {
            *self.active = *a.payload();
            self.has_active = true;
        }
        let mut header = *req.user_header();
        header.stamp(Stage::PlannerIn);
        let request = *req.payload();
        drop(req);
        self.answer(cx, header, request, Instant::now() + self.plan_wait)
    }

    /// Hold the newest snapshot, the tracked trajectory and the last request (the primary
    /// answers it): promoted, the planner is current at once.
    fn standby(&mut self, cx: &mut Context<'_>, timeout: Duration) -> Result<(), WorkerError> {
        if let Some(s) = self.snapshots.latest()? {
            self.held = Some(s);
        }
        if let Some(a) = self.actives.latest()? {
            *self.active = *a.payload();
            self.has_active = true;
        }
        if !self.warm
            && let Some(header) = self.held.as_ref().map(|s| *s.user_header())
        {
            // One plan made unpublished on the first snapshot: pages faulted in, the first
            // decode not on a deadline.
            let request = PlanRequest {
                snapshot_seq: header.seq,
                ..Default::default()
            };
            self.dry = true;
            let r = self.answer(cx, header, request, Instant::now());
            self.dry = false;
            self.warm = true;
            r?;
        }
        let mut next = self.requests.receive_timeout(timeout)?;
        while let Some(req) = next {
            let mut header = *req.user_header();
            header.stamp(Stage::PlannerIn);
            self.pending = Some((header, *req.payload(), Instant::now()));
            drop(req);
            next = self.requests.try_receive()?;
        }
        Ok(())
    }

    /// A request that came in within the plan deadline is answered now: the supervisor still
    /// waits for it (its planner died on it).
    fn promoted(&mut self, cx: &mut Context<'_>) -> Result<(), WorkerError> {
        if let Some((header, request, at)) = self.pending.take() {
            let deadline = at + self.plan_wait;
            if Instant::now() < deadline {
                self.answer(cx, header, request, deadline)?;
            }
        }
        Ok(())
    }
}

impl Planner {
    /// Plan for `request`, waiting for its snapshot until `deadline`.
    fn answer(
        &mut self,
        cx: &mut Context<'_>,
        header: Header,
        request: PlanRequest,
        deadline: Instant,
    ) -> Result<(), WorkerError> {
        // The snapshot may still be on its way; wait for it up to the plan deadline.
        while self
            .held
            .as_ref()
            .is_none_or(|s| s.user_header().seq < request.snapshot_seq)
        {
            match self.snapshots.receive_until(deadline)? {
                Some(s) => self.held = Some(s),
                None => break,
            }
        }
        let fault = cx.faults.on_output();
        if fault == OutputFault::Drop {
            return Ok(());
        }
        let mut sample = self.plans.loan(&header)?;
        let plan = sample.payload_mut();
        plan.plan_id = self.next_plan_id;
        self.next_plan_id += 1;
        plan.request_id = request.request_id;
        plan.snapshot_seq = request.snapshot_seq;
        plan.reason = request.reason;
        match self
            .held
            .as_ref()
            .filter(|s| s.user_header().seq == request.snapshot_seq)
        {
            Some(snap) => {
                let snap = snap.payload();
                self.model
                    .decode_mpp(&snap.input, &snap.features, &mut self.ws, &mut self.decoded);
                match &mut self.selector {
                    Choice::Paper(s) => {
                        s.select(
                            &snap.scene,
                            &snap.input,
                            &self.decoded,
                            header.scene_time_ns,
                            plan,
                        );
                        plan.status = PlanStatus::Ok as u8;
                    }
                    Choice::Guarded(g) => {
                        // Sets the status: `NoSafeCandidate` when every candidate is gated.
                        let active = self.has_active.then_some(&self.active.trajectory);
                        g.select(
                            &snap.scene,
                            &snap.input,
                            &self.decoded,
                            active,
                            header.scene_time_ns,
                            plan,
                        );
                    }
                }
            }
            None => {
                plan.status = PlanStatus::StaleSnapshot as u8;
                cx.beat.beat.rejected += 1;
                tracing::warn!(
                    want = request.snapshot_seq,
                    have = self.held.as_ref().map(|s| s.user_header().seq),
                    "no snapshot for the request"
                );
            }
        }
        match fault {
            OutputFault::Corrupt => corrupt(plan),
            OutputFault::Lie => lie(&mut plan.trajectory),
            _ => {}
        }
        if self.dry {
            return Ok(()); // a standby's warm-up: the loan goes back unsent
        }
        sample.user_header_mut().stamp(Stage::PlannerOut);
        self.plans.send(sample)?;
        cx.beat.beat.processed += 1;
        Ok(())
    }
}

/// The planner's lie (`vigil fault`, fault injection only), finite and plausible-looking; its
/// lies alternate between the plan moved 3 m to the left of the ego's heading (towards the
/// opposing lane) and a speed spike ([`spike`]).
fn lie(t: &mut vigil_interfaces::Trajectory) {
    static LIES: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    if LIES
        .fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        .is_multiple_of(2)
    {
        shift(t);
    } else {
        spike(t);
    }
}

/// Speed added by [`spike`], m/s, and how long, s.
const SPIKE: (f32, f32) = (3.0, 1.0);

/// The plan 3 m/s faster than planned from its first step for a second, points and declared
/// speeds alike, then on as planned 3 m further along: a jump no vehicle can make.
fn spike(t: &mut vigil_interfaces::Trajectory) {
    let n = (t.num_points as usize).min(t.points.len());
    for p in &mut t.points[..n] {
        let extra = SPIKE.0 * p.t.min(SPIKE.1);
        p.x += p.yaw.cos() * extra;
        p.y += p.yaw.sin() * extra;
        if p.t > 0.0 && p.t <= SPIKE.1 {
            p.v += SPIKE.0;
        }
    }
}

fn shift(t: &mut vigil_interfaces::Trajectory) {
    let n = (t.num_points as usize).min(t.points.len());
    let Some(p0) = t.points[..n].first().copied() else {
        return;
    };
    let (dx, dy) = (-p0.yaw.sin() * 3.0, p0.yaw.cos() * 3.0);
    for p in &mut t.points[..n] {
        p.x += dx;
        p.y += dy;
    }
}

/// The first plan id of this process: the monotonic clock in ns, so that a restarted planner's ids
/// are above every id its predecessor used (one plan per ns at most) and a stale plan of the
/// old process can never match a new request's answer.
fn first_plan_id() -> u64 {
    vigil_interfaces::time::now_ns().max(1)
}

/// Run the planner until `shutdown`.
pub fn run(cfg: &vigil_interfaces::config::Config, shutdown: &Shutdown) -> Result<(), WorkerError> {
    vigil_worker::run::<Planner>(cfg, shutdown)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_interfaces::config::LimitsConfig;
    use vigil_interfaces::testing::straight_plan;
    use vigil_safety::validate::validate_trajectory;

    #[test]
    fn each_lie_is_finite_and_fails_validation() {
        let limits = LimitsConfig::default();
        let plan = straight_plan(1, 1, 0, 0.0);
        let ego = glam::Vec2::ZERO;
        assert_eq!(validate_trajectory(&plan.trajectory, ego, &limits), Ok(()));
        let (mut a, mut b) = (plan.trajectory, plan.trajectory);
        shift(&mut a);
        spike(&mut b);
        for (name, t) in [("shift", &a), ("spike", &b)] {
            assert!(
                t.points()
                    .iter()
                    .all(|p| p.x.is_finite() && p.y.is_finite()),
                "{name}"
            );
            let e = validate_trajectory(t, ego, &limits);
            assert!(e.is_err(), "{name} passed validation");
            eprintln!("{name}: {}", e.unwrap_err());
        }
        // The spike starts where the vehicle is: only its kinematics give it away.
        assert_eq!((b.points[0].x, b.points[0].y), (0.0, 0.0));
    }
}
