//! The scheduler's tick allocates nothing: every buffer (the active trajectory, the stitch and
//! stop scratch, the pre-adoption check's tracks) is sized when it is built. Driven through
//! periodic and safety replans, a missed plan, a monitor gone silent (its stop), scenes
//! rejected and a final stop, after a warm-up.
//!
//! `vigil_interfaces::testing::CountingAlloc` counts the allocations of this thread.

use glam::Vec2;
use vigil_interfaces::config::Config;
use vigil_interfaces::testing::{CountingAlloc, counted, straight_plan as plan};
use vigil_interfaces::*;
use vigil_supervisor::scheduler::{Ego, Scheduler, SchedulerConfig};

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

const S: i64 = 100_000_000;
const TICKS: u64 = 400;
const WARM: u64 = 40;

fn ego_at(t_ns: i64) -> Ego {
    Ego {
        pos: Vec2::new(10.0 * t_ns as f32 * 1e-9, 0.0),
        yaw: 0.0,
        speed: 10.0,
    }
}

#[derive(Default)]
struct Seen {
    replans: u64,
    safety: u64,
    fallback_ticks: u64,
    missed_plans: u64,
}

/// One tick as the supervisor's loop runs it; `plans[k]` is the plan a request of tick `k`
/// gets back.
fn tick(
    s: &mut Scheduler,
    k: u64,
    scene: &SceneInput,
    plans: &[Box<Plan>],
    verdict: &mut SafetyVerdict,
    out: &mut ActiveTrajectory,
    seen: &mut Seen,
) {
    let now = k as i64 * S;
    let ego = ego_at(now);
    if (300..310).contains(&k) {
        // Scenes rejected: no snapshot, no verdict, no plan.
        s.flag(events::SCENE_REJECTED);
        s.unchecked_tick(now, &ego);
    } else if k >= TICKS - 10 {
        s.stop(now, &ego);
    } else {
        let mut reason = s.plan_reason(now, &ego);
        // The monitor is silent from tick 100 to 129 (long enough for the unconfirmed plan to
        // run out), and sees danger every 37th tick.
        let v = if (100..130).contains(&k) {
            None
        } else {
            let danger = k.is_multiple_of(37);
            verdict.plan_id = s.plan_id().unwrap_or(0);
            verdict.status = if danger {
                VerdictStatus::Danger
            } else {
                VerdictStatus::Safe
            } as u8;
            verdict.collision_time = if danger { 2.0 } else { 1e9 };
            verdict.min_ttc = verdict.collision_time;
            Some(&*verdict)
        };
        if let Some(r) = s.on_verdict(now, v)
            && reason.is_none()
        {
            reason = Some(r);
        }
        if let Some(r) = reason {
            seen.replans += 1;
            seen.safety += (r == PlanReason::Safety) as u64;
            // The first plan requested from tick 200 on misses its deadline.
            let miss = k >= 200 && seen.missed_plans == 0;
            let p = (!miss).then(|| &*plans[k as usize]);
            seen.missed_plans += p.is_none() as u64;
            s.on_plan(now, &ego, scene, r, p, k);
        } else {
            s.without_plan(now, &ego);
        }
        s.on_watch(now, scene);
    }
    s.output(k, now, &ego, None, out);
    seen.fallback_ticks += (out.source != TrajectorySource::Plan as u8) as u64;
}

#[test]
fn the_scheduler_allocates_nothing_per_tick() {
    // The counter counts (else the zero below would prove nothing).
    assert!(counted(|| drop(std::hint::black_box(vec![0u8; 16]))) > 0);
    let mut s = Scheduler::new(SchedulerConfig::from(&Config::default()));
    let scene: Box<SceneInput> = boxed_zeroed();
    let plans: Vec<Box<Plan>> = (0..TICKS)
        .map(|k| plan(k + 1, k, k as i64 * S, ego_at(k as i64 * S).pos.x))
        .collect();
    let mut verdict: Box<SafetyVerdict> = boxed_zeroed();
    let mut out: Box<ActiveTrajectory> = boxed_zeroed();
    let mut warm = Seen::default();
    for k in 0..WARM {
        tick(&mut s, k, &scene, &plans, &mut verdict, &mut out, &mut warm);
    }
    let mut seen = Seen::default();
    let n = counted(|| {
        for k in WARM..TICKS {
            tick(&mut s, k, &scene, &plans, &mut verdict, &mut out, &mut seen);
        }
    });
    // The paths were taken: otherwise "nothing allocated" says nothing.
    assert!(seen.replans >= 10 && seen.safety >= 3, "{}", seen.replans);
    assert!(
        seen.missed_plans == 1 && seen.fallback_ticks >= 20,
        "{} missed, {} fallback ticks",
        seen.missed_plans,
        seen.fallback_ticks
    );
    assert_eq!(n, 0, "{n} allocations in {} ticks", TICKS - WARM);
}

/// The lost-agent tracker allocates nothing per tick: a lead that vanishes and comes back every
/// few ticks (held, moved, released), after a warm-up.
#[test]
fn the_lost_agent_tracker_allocates_nothing_per_tick() {
    use vigil_supervisor::lost::Lost;
    let mut lost = Lost::new(40.0, 300);
    let seen = vigil_interfaces::testing::valid_scene(2_000_000_000);
    let mut gone = seen.clone();
    gone.num_agents = 0;
    let mut held = 0;
    let step = |k: i64, lost: &mut Lost| {
        let s = if k % 7 < 4 { &gone } else { &seen };
        lost.update(s, 2_000_000_000 + k * S)
    };
    for k in 0..WARM as i64 {
        step(k, &mut lost);
    }
    let n = counted(|| {
        for k in WARM as i64..TICKS as i64 {
            held += step(k, &mut lost) as u32;
        }
    });
    assert!(held > 50, "the lead was held on {held} ticks only");
    assert_eq!(n, 0, "{n} allocations in {} ticks", TICKS - WARM);
}
