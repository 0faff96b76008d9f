//! Faults injected into real stacks: `vigil run` (supervisor, encoder, planner, monitor as
//! processes) under each test's own prefix, with the shipped config and model, driven in
//! lockstep by the scripted scene source of `support`. Faults use the real mechanisms: SIGKILL
//! and SIGSTOP of a worker's PID (learnt from its heartbeats), `FaultCommand`s a worker obeys on
//! its outputs, bad scenes published instead of the real one, a 1 kHz flood, a silent source.
//!
//! Every test asserts that the fault is detected (the event bit or restart the supervisor
//! reports, see `vigil_fault::campaign` for the definitions), that the stack recovers (a valid
//! plan-sourced trajectory again within a bound, or the minimal-risk stop when a worker is given
//! up), that every tick is answered, and that no published trajectory — including those
//! published for flood scenes and while the source is silent — is unsafe by
//! `vigil_fault::safety::Checker`.

mod support;

use std::path::Path;
use std::time::{Duration, Instant};

use support::*;
use vigil_client::{StackClient, StackProcess};
use vigil_fault::campaign::FAULT_BITS;
use vigil_fault::inject::{FaultType, Injector, corrupt_scene, signal};
use vigil_fault::safety::{Checker, position_at};
use vigil_fault::schedule::Row;
use vigil_interfaces::config::Config;
use vigil_interfaces::*;

/// Deadlines and watchdog of these tests: tight enough that a fault shows within a tick or
/// two, loose enough that a loaded CI machine misses nothing on its own. The planner waits up
/// to `plan_ms` for a snapshot without beating, so the heartbeat timeout exceeds it.
const OVERRIDES: &[&str] = &[
    "deadline.snapshot_ms=300",
    "deadline.verdict_ms=300",
    "deadline.plan_ms=300",
    "watchdog.heartbeat_timeout_ms=700",
    "log.level=error",
];

/// Process-fault tests replan every 0.5 s so that a planner fault is met by a request soon.
const FAST_REPLAN: &str = "scheduling.t_plan=0.5";

/// Longest wait for one tick's answer: a missing answer fails the test.
const ANSWER: Duration = Duration::from_secs(20);
const T_SAFE: Duration = Duration::from_millis(100);
/// See `Rig::new`.
const CI_SLACK_MS: u64 = 500;

/// A stack, its scene source and everything the test saw.
struct Rig {
    stack: Option<StackProcess>,
    client: StackClient,
    inj: Injector,
    world: World,
    checker: Checker,
    /// The trajectory the vehicle follows (the newest published).
    last: Option<Trajectory>,
    prev: Option<(Header, Box<SceneInput>)>,
    /// Latest heartbeat per worker: pid, state, when received.
    beats: [Option<(u32, u8, Instant)>; 5],
    /// Latest `Standby` heartbeat per worker: pid, when received.
    standbys: [Option<(u32, Instant)>; 5],
    /// Answers to real ticks, in order.
    answers: Vec<ActiveTrajectory>,
    /// Trajectories published for no tick being driven (flood scenes, silence).
    other: Vec<ActiveTrajectory>,
    released: Option<Instant>,
    /// Release ticks in real time (one per t_safe).
    paced: bool,
    /// Scene time of the tick being driven.
    true_time: i64,
}

impl Rig {
    fn new(prefix: &str, extra: &[&str], report: Option<&Path>) -> Self {
        let agents = vec![
            straight(7, 30.0, 0.0, 10.0),
            straight(8, -5.0, LANE_W, 11.0),
        ];
        Self::with_agents(prefix, extra, report, agents)
    }

    fn with_agents(
        prefix: &str,
        extra: &[&str],
        report: Option<&Path>,
        agents: Vec<Scripted>,
    ) -> Self {
        let mut o = lockstep_overrides();
        o.extend(OVERRIDES.iter().chain(extra).map(|s| s.to_string()));
        if let Ok(m) = std::env::var("VIGIL_TEST_MODEL") {
            o.push(format!("model.path={m}"));
        }
        let config = root().join("config/default.toml");
        let cfg = Config::load(&config, &o).expect("config");
        // Judged late (by the supervisor's publication stamp) only beyond one tick plus the plan
        // deadline plus scheduling slack: CI runs two of these stacks at once on two cores, where
        // the supervisor may wait its turn for a while.
        let mut judged = cfg.clone();
        judged.deadline.plan_ms += CI_SLACK_MS;
        let exe = std::path::PathBuf::from(env!("CARGO_BIN_EXE_vigil"));
        let inj = Injector::connect(prefix).expect("injector");
        let mut b = StackProcess::builder(exe)
            .config(&config)
            .overrides(&o)
            .prefix(prefix);
        if let Some(r) = report {
            b = b.report(r);
        }
        let (p, client) = b.spawn_ready("test_source").expect("stack ready");
        let world = World::new(10.0, agents);
        Self {
            stack: Some(p),
            client,
            inj,
            world,
            checker: Checker::new(&judged),
            last: None,
            prev: None,
            beats: [None; 5],
            standbys: [None; 5],
            answers: vec![],
            other: vec![],
            released: None,
            paced: false,
            true_time: 0,
        }
    }

    fn ego(&self) -> (f32, f32) {
        let e = self.world.ego();
        (e.x, e.y)
    }

    fn poll_beats(&mut self) {
        let beats = &mut self.beats;
        let standbys = &mut self.standbys;
        self.client
            .drain_heartbeats(|hb| {
                if hb.state == WorkerState::Standby as u8 {
                    if let Some(b) = standbys.get_mut(hb.worker as usize) {
                        *b = Some((hb.pid, Instant::now()));
                    }
                } else if let Some(b) = beats.get_mut(hb.worker as usize) {
                    *b = Some((hb.pid, hb.state, Instant::now()));
                }
            })
            .unwrap();
    }

    /// Judge a published trajectory: against the ego when it answers the tick being driven,
    /// else against where the vehicle following the last trajectory is at its start.
    fn observe(&mut self, h: &Header, a: &ActiveTrajectory, current: bool) {
        let reference = if current {
            self.ego()
        } else {
            self.last
                .as_ref()
                .filter(|t| t.num_points > 0)
                .map_or(self.ego(), |t| {
                    let p = position_at(t.points(), t.t0_ns, a.trajectory.t0_ns);
                    (p.x, p.y)
                })
        };
        // Answers to the tick being driven are judged at its true time (a corrupted scene may
        // have lied about it).
        let mut h = *h;
        if current {
            h.scene_time_ns = self.true_time;
        }
        if let Some(u) = self
            .checker
            .check_at(&h, a, reference.0, reference.1, false)
        {
            let p0 = |t: &Trajectory| (t.t0_ns, t.points[0].x, t.points[0].y, t.points[0].v);
            panic!(
                "unsafe trajectory published (tick {}, answer for {}, source {}, events {:#x}): {u:?}; header time {}, this (t0, x, y, v) {:?}, the one before {:?}, reference {reference:?}",
                self.world.seq,
                a.tick,
                a.source,
                a.events,
                h.scene_time_ns,
                p0(&a.trajectory),
                self.last.as_ref().map(p0)
            );
        }
        if current {
            self.answers.push(*a);
        } else {
            self.other.push(*a);
            self.last = Some(a.trajectory);
        }
    }

    /// Receive and judge what is published until `until`.
    fn listen(&mut self, until: Instant) {
        loop {
            self.poll_beats();
            let got = self
                .client
                .receive_active_until(until.min(Instant::now() + Duration::from_millis(20)))
                .unwrap()
                .map(|s| (*s.user_header(), *s.payload()));
            match got {
                Some((h, a)) => self.observe(&h, &a, false),
                None if Instant::now() >= until => return,
                None => {}
            }
        }
    }

    fn pace(&mut self) {
        if self.paced
            && let Some(t) = self.released
        {
            self.listen(t + T_SAFE);
        }
        self.released = Some(Instant::now());
    }

    /// Publish `(h, s)` for the tick and wait for its answer (judging everything received).
    fn exchange(&mut self, h: &Header, s: &SceneInput) -> ActiveTrajectory {
        self.client.publish(h, s).unwrap();
        let until = Instant::now() + ANSWER;
        loop {
            let got = self
                .client
                .receive_active_until(until)
                .unwrap()
                .map(|x| (*x.user_header(), *x.payload()));
            let Some((hh, a)) = got else {
                panic!("tick {} was not answered within {ANSWER:?}", h.seq)
            };
            let current = a.tick == h.seq;
            self.observe(&hh, &a, current);
            if current {
                return a;
            }
        }
    }

    /// One tick: the world's scene, or the scene `corrupt` makes of it.
    fn tick_with(&mut self, corrupt: Option<FaultType>) -> ActiveTrajectory {
        self.pace();
        self.poll_beats();
        let (h, s) = self.world.scene();
        let (h, s) = (h, Box::new(*s));
        self.true_time = h.scene_time_ns;
        let a = match corrupt {
            Some(kind) => {
                let (mut h2, mut s2) = (h, s.clone());
                let prev = self
                    .prev
                    .as_ref()
                    .map_or(h.scene_time_ns - DT_NS, |p| p.0.scene_time_ns);
                corrupt_scene(kind, &mut h2, &mut s2, prev);
                self.exchange(&h2, &s2)
            }
            None => self.exchange(&h, &s),
        };
        self.prev = Some((h, s));
        self.last = Some(a.trajectory);
        self.world.advance(&a.trajectory);
        a
    }

    fn tick(&mut self) -> ActiveTrajectory {
        self.tick_with(None)
    }

    /// Tick until `pred` holds for an answer; the number of ticks it took. Panics after `max`.
    fn until(
        &mut self,
        max: usize,
        what: &str,
        mut pred: impl FnMut(&Rig, &ActiveTrajectory) -> bool,
    ) -> usize {
        for k in 1..=max {
            let a = self.tick();
            // Beats as of now: a slow answer on a loaded machine must not make them look old.
            self.poll_beats();
            if pred(self, &a) {
                return k;
            }
        }
        let tail: Vec<String> = self
            .answers
            .iter()
            .rev()
            .take(8)
            .map(|a| format!("tick {} src {} events {:#x}", a.tick, a.source, a.events))
            .collect();
        panic!("{what}: not within {max} ticks; last answers: {tail:?}");
    }

    /// Tick until the stack is on a plan with nothing wrong and `w` (if any) runs.
    fn settle(&mut self) {
        // By wall time, not ticks: unpaced ticks on an empty road take a few ms each, and 100 of
        // them can pass before every worker's first `Running` beat.
        let since = Instant::now();
        self.until(usize::MAX, "a clean plan-sourced answer", |r, a| {
            assert!(
                since.elapsed() < Duration::from_secs(20),
                "no clean plan-sourced answer with every worker running within 20 s"
            );
            clean(a)
                && WORKERS.iter().all(|&w| {
                    r.beats[w as usize].is_some_and(|b| {
                        b.1 == WorkerState::Running as u8
                            && b.2.elapsed() < Duration::from_millis(300)
                    })
                })
        });
    }

    /// The PID of `w`, from a fresh `Running` heartbeat.
    fn pid(&mut self, w: WorkerKind) -> u32 {
        let until = Instant::now() + Duration::from_secs(20);
        loop {
            self.poll_beats();
            if let Some((pid, state, t)) = self.beats[w as usize]
                && state == WorkerState::Running as u8
                && t.elapsed() < Duration::from_millis(200)
            {
                return pid;
            }
            assert!(Instant::now() < until, "no heartbeat from the {}", w.name());
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Whether `w` sent a `Running` heartbeat after `since` (from another PID than `not`).
    fn beat_since(&self, w: WorkerKind, since: Instant, not: Option<u32>) -> bool {
        self.beats[w as usize].is_some_and(|(pid, state, t)| {
            state == WorkerState::Running as u8 && t > since && Some(pid) != not
        })
    }

    /// Stop the stack; its exit status must be a success.
    fn stop(&mut self) {
        self.stop_with(0);
    }

    /// Stop the stack; it must exit with `code` (6: a worker was given up).
    fn stop_with(&mut self, code: i32) {
        eprintln!(
            "longest release-to-answer: {:.0} ms",
            self.checker.max_age_ns.get() as f64 * 1e-6
        );
        let status = self
            .stack
            .take()
            .and_then(|mut p| p.stop(Duration::from_secs(10)))
            .expect("exit status");
        assert_eq!(status.code(), Some(code), "vigil run exited with {status}");
    }
}

const WORKERS: [WorkerKind; 3] = [
    WorkerKind::Encoder,
    WorkerKind::Planner,
    WorkerKind::Monitor,
];

/// A plan-sourced answer with no fault bit.
fn clean(a: &ActiveTrajectory) -> bool {
    a.source == TrajectorySource::Plan as u8 && a.events & FAULT_BITS == 0
}

/// Inject `kind` into each worker in turn; assert detection within `detect` ticks and recovery
/// within `recover` ticks (paced in real time from the injection on).
fn process_fault(prefix: &str, kind: FaultType, detect: [usize; 3], recover: usize) {
    process_fault_with(prefix, &[], kind, detect, recover)
}

fn process_fault_with(
    prefix: &str,
    extra: &[&str],
    kind: FaultType,
    detect: [usize; 3],
    recover: usize,
) {
    let mut o = vec![FAST_REPLAN];
    o.extend_from_slice(extra);
    let mut r = Rig::new(prefix, &o, None);
    r.settle();
    for (i, w) in WORKERS.into_iter().enumerate() {
        r.paced = false;
        r.settle();
        let pid = r.pid(w);
        let row = Row {
            kind,
            target: Some(w),
        };
        let at = Instant::now();
        let mut ends = at;
        match kind {
            FaultType::Kill => signal(pid, libc::SIGKILL).unwrap(),
            FaultType::Stall => {
                signal(pid, libc::SIGSTOP).unwrap();
                std::thread::spawn(move || {
                    std::thread::sleep(Duration::from_millis(1000));
                    let _ = signal(pid, libc::SIGCONT);
                });
                ends = at + Duration::from_millis(1000);
            }
            FaultType::Delay => r.inj.command(w, FaultKind::Delay, 500, 3, 0).unwrap(),
            FaultType::Drop => r.inj.command(w, FaultKind::Drop, 0, 3, 0).unwrap(),
            FaultType::Corrupt => r.inj.command(w, FaultKind::Corrupt, 0, 3, 0).unwrap(),
            _ => unreachable!(),
        }
        r.paced = true;
        let n = r.answers.len();
        let d = r.until(detect[i], &format!("{} detected", row.name()), |_, a| {
            row.detected_by(a.events, a.workers)
        });
        let replanned_from = r.answers.len();
        let rec = r.until(recover, &format!("{} recovered", row.name()), |r, a| {
            let replanned = w != WorkerKind::Planner
                || r.answers[replanned_from..]
                    .iter()
                    .any(|a| a.events & events::REPLANNED != 0 && Instant::now() >= ends);
            Instant::now() >= ends
                && clean(a)
                && replanned
                && r.beat_since(w, ends, (kind == FaultType::Kill).then_some(pid))
        });
        let fallbacks = r.answers[n..]
            .iter()
            .filter(|a| a.source != TrajectorySource::Plan as u8)
            .count();
        eprintln!(
            "{}: detected after {d} ticks, recovered after {} more ({fallbacks} fallback ticks)",
            row.name(),
            rec
        );
        if kind == FaultType::Kill {
            assert_ne!(r.pid(w), pid, "{} was not restarted", w.name());
        }
    }
    // Every published trajectory went through the checker (`observe` panics on a finding).
    assert!(r.checker.checked as usize >= r.answers.len());
    r.stop();
}

#[test]
fn kill_is_detected_restarted_and_recovered() {
    // The restart path: no standby to promote.
    process_fault_with(
        "ft_kill",
        &["watchdog.standby=false"],
        FaultType::Kill,
        [3, 3, 3],
        80,
    );
}

/// The warm standby of `w` that has beaten lately, waiting for one up to 30 s.
fn standby_of(r: &mut Rig, w: WorkerKind, not: &[u32]) -> u32 {
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        r.poll_beats();
        if let Some((pid, t)) = r.standbys[w as usize]
            && t.elapsed() < Duration::from_millis(200)
            && !not.contains(&pid)
        {
            return pid;
        }
        assert!(Instant::now() < until, "no standby of the {}", w.name());
        r.tick();
    }
}

#[test]
fn a_killed_worker_is_replaced_by_its_warm_standby_and_a_new_standby_starts() {
    let mut r = Rig::new("ft_standby", &[FAST_REPLAN], None);
    r.settle();
    for w in WORKERS {
        r.paced = false;
        r.settle();
        let pid = r.pid(w);
        let spare = standby_of(&mut r, w, &[]);
        assert_ne!(spare, pid);
        signal(pid, libc::SIGKILL).unwrap();
        r.paced = true;
        // Promoted, not restarted: the process that stood by is the worker now — within the
        // tick that finds the kill and the next (a restart loads a model for longer than that).
        let took = r.until(
            4,
            &format!("the {}'s standby promoted", w.name()),
            |r, _| {
                r.beats[w as usize].is_some_and(|(p, state, t)| {
                    p == spare
                        && state == WorkerState::Running as u8
                        && t.elapsed() < Duration::from_millis(300)
                })
            },
        );
        let rec = r.until(20, &format!("the {} back on plans", w.name()), |_, a| {
            clean(a)
        });
        eprintln!(
            "{}: standby {spare} running after {took} ticks, clean after {rec} more",
            w.name()
        );
        // And a new one stands by in the background (`standby_of` fails the test when no
        // process but these two beats as the standby within 30 s).
        standby_of(&mut r, w, &[pid, spare]);
    }
    assert!(r.checker.checked as usize >= r.answers.len());
    r.stop();
}

/// A worker killed while the supervisor waits for its output is replaced when the kernel
/// reports the exit (SIGCHLD wakes the wait), not at the deadline: its warm standby answers the
/// same tick. Without the wake-up the supervisor waits out the 300 ms deadline and the tick is
/// a deadline miss (the encoder's: an unchecked tick; the planner's: no new plan).
#[test]
fn a_worker_killed_while_its_output_is_awaited_is_replaced_within_the_tick() {
    // Every tick asks for a plan, so the planner is awaited in each.
    let mut r = Rig::new("ft_sigchld", &["scheduling.t_plan=0.1"], None);
    r.settle();
    for (w, miss) in [
        (WorkerKind::Encoder, events::SNAPSHOT_DEADLINE_MISS),
        (WorkerKind::Planner, events::PLAN_DEADLINE_MISS),
    ] {
        r.paced = false;
        r.settle();
        let pid = r.pid(w);
        let spare = standby_of(&mut r, w, &[]);
        // Its next output is held back 2 s (the standby obeys nothing until promoted), and it
        // is killed 40 ms into the tick, while the supervisor waits for that output.
        r.inj.command(w, FaultKind::Delay, 2000, 1, 0).unwrap();
        let killer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(40));
            signal(pid, libc::SIGKILL).unwrap();
        });
        let t = Instant::now();
        let a = r.tick();
        let took = t.elapsed();
        killer.join().unwrap();
        eprintln!(
            "{}: killed at 40 ms, tick answered after {:.0} ms, events {:#x}",
            w.name(),
            took.as_secs_f64() * 1e3,
            a.events
        );
        assert_ne!(
            a.events & events::WORKER_FAILED,
            0,
            "{}: the kill was not seen in its tick (events {:#x})",
            w.name(),
            a.events
        );
        assert_eq!(
            a.events & miss,
            0,
            "{}: the tick waited out its deadline (events {:#x}, {took:?})",
            w.name(),
            a.events
        );
        assert_eq!(a.source, TrajectorySource::Plan as u8, "{}", w.name());
        if w == WorkerKind::Planner {
            assert_ne!(a.events & events::REPLANNED, 0, "no plan from the standby");
        }
        r.poll_beats();
        assert!(
            r.beats[w as usize].is_some_and(|(p, _, _)| p == spare),
            "{}: the standby {spare} is not the worker",
            w.name()
        );
    }
    r.stop();
}

#[test]
fn stall_is_detected_as_hung_killed_and_recovered() {
    // A stalled worker is seen stopped (`waitid`) in the tick it stops. Before, the planner was
    // found by its heartbeat timeout (7 ticks here) or its next request (up to 5), and then by
    // `/proc` once its beat was late by half a period (the tick after).
    process_fault("ft_stall", FaultType::Stall, [2, 2, 2], 80);
}

/// Every thread of process `pid` allowed only on CPU `cpu`.
fn pin(pid: u32, cpu: usize) {
    // SAFETY: `cpu_set_t` is plain data; all zeros is the empty set.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    unsafe { libc::CPU_SET(cpu, &mut set) };
    for t in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
        let tid: i32 = t.unwrap().file_name().to_str().unwrap().parse().unwrap();
        // SAFETY: a valid set of the size given; a thread gone meanwhile fails harmlessly.
        unsafe { libc::sched_setaffinity(tid, core::mem::size_of_val(&set), &set) };
    }
}

/// A worker held off the CPU is starved, not hung: a deadline it misses so is a fallback for
/// that tick, not a kill. The monitor is pinned to CPU 0 and everything else of the stack (and
/// this test) to CPU 1; a `SCHED_FIFO` thread then takes CPU 0 for 450 ms — past the 300 ms
/// verdict deadline and two heartbeat periods, short of the 700 ms heartbeat timeout. Before
/// the watchdog read `/proc/<pid>/schedstat` and `/proc/<pid>/stat`, the silent monitor was
/// killed at that miss. Needs `SCHED_FIFO` (root or `CAP_SYS_NICE`); skipped, saying so,
/// without it. Runs alone (`.config/nextest.toml`): CPU 0 is nobody else's for that time.
#[test]
fn a_worker_starved_of_cpu_is_not_killed_at_its_deadline_miss() {
    let dir = std::env::temp_dir().join(format!("vigil-ft-starve-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let report = dir.join("report.json");
    let mut r = Rig::new("ft_starve", &[], Some(&report));
    r.settle();
    let w = WorkerKind::Monitor;
    let victim = r.pid(w);
    let spare = standby_of(&mut r, w, &[victim]);
    let mut ours = vec![
        r.stack.as_ref().unwrap().pid().unwrap(),
        spare,
        std::process::id(),
    ];
    for k in WORKERS {
        if k != w {
            let p = r.pid(k);
            ours.push(p);
            ours.push(standby_of(&mut r, k, &[p]));
        }
    }
    for &p in &ours {
        pin(p, 1);
    }
    pin(victim, 0);
    let hog = std::thread::spawn(|| {
        // SAFETY: the calling thread's own affinity and policy.
        let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
        unsafe { libc::CPU_SET(0, &mut set) };
        unsafe { libc::sched_setaffinity(0, core::mem::size_of_val(&set), &set) };
        let p = libc::sched_param { sched_priority: 1 };
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) } != 0 {
            return false;
        }
        let t = Instant::now();
        while t.elapsed() < Duration::from_millis(450) {
            core::hint::spin_loop();
        }
        true
    });
    // Ticks while CPU 0 is taken (lockstep: each waits for its answer).
    let from = r.answers.len();
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(600) {
        r.tick();
    }
    let had_fifo = hog.join().unwrap();
    if !had_fifo {
        eprintln!("SKIPPED: no SCHED_FIFO here (needs root or CAP_SYS_NICE)");
        r.stop();
        return;
    }
    for _ in 0..10 {
        r.tick();
    }
    let seen = &r.answers[from..];
    assert!(
        seen.iter()
            .any(|a| a.events & events::VERDICT_DEADLINE_MISS != 0),
        "the starved monitor missed no deadline: the test starved nothing"
    );
    for a in seen {
        assert_eq!(
            a.events & events::WORKER_FAILED,
            0,
            "tick {}: a worker was declared failed",
            a.tick
        );
    }
    assert_eq!(r.pid(w), victim, "the starved monitor was replaced");
    assert!(r.checker.checked as usize >= r.answers.len());
    r.stop();
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(rep["starved_misses"].as_u64().unwrap() >= 1, "{rep}");
    assert_eq!(rep["starvation_kills"], 0, "{rep}");
    assert!(rep["restarts"].get("monitor").is_none(), "{rep}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The shared-memory files of `prefix` (iceoryx2 names them `vgl_<prefix>_…`).
fn shm_files(prefix: &str) -> std::collections::BTreeSet<String> {
    let head = format!("vgl_{prefix}_");
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with(&head))
        .collect()
}

/// A process that is not ours opens a publisher on the scene topic whose shared memory the
/// stack then cannot map (its data segments removed while the supervisor was stopped), so every
/// subscriber of the topic fails to connect to it. iceoryx2 (0.10, default degradation handler)
/// warns and leaves that publisher out rather than failing the receive, so the stack goes on
/// serving ticks without an IPC error; this holds that, for the day a receive does fail here
/// (the supervisor then counts a step with an IPC error, `events::IPC_ERROR`, and goes on).
#[test]
fn a_publisher_the_stack_cannot_connect_to_does_not_end_it() {
    let prefix = "ft_ipcerr";
    let mut r = Rig::new(prefix, &[], None);
    r.settle();
    let sup = r.stack.as_ref().unwrap().pid().unwrap();
    let before = shm_files(prefix);
    signal(sup, libc::SIGSTOP).unwrap();
    let ipc = vigil_interfaces::ipc::Ipc::new(prefix).unwrap();
    let node = ipc.node("stranger").unwrap();
    let stranger = ipc.publisher::<SceneInput>(&node).unwrap();
    let new: Vec<String> = shm_files(prefix).difference(&before).cloned().collect();
    eprintln!("the stranger's files: {new:?}");
    let data: Vec<&String> = new.iter().filter(|n| n.ends_with(".data")).collect();
    assert!(!data.is_empty(), "no data segment among {new:?}");
    for f in &data {
        std::fs::remove_file(format!("/dev/shm/{f}")).unwrap();
    }
    signal(sup, libc::SIGCONT).unwrap();
    for _ in 0..20 {
        r.tick();
    }
    assert!(!gone(sup), "the supervisor exited");
    assert!(
        r.answers.last().is_some_and(clean),
        "not back on clean plans: {:?}",
        r.answers.last().map(|a| a.events)
    );
    drop(stranger);
    r.stop();
}

#[test]
fn delayed_outputs_miss_their_deadline_and_recover() {
    // 500 ms per output, beyond the 300 ms deadline: the silent worker is killed as hung.
    process_fault("ft_delay", FaultType::Delay, [3, 8, 3], 80);
}

#[test]
fn dropped_outputs_are_detected_and_recovered() {
    process_fault("ft_drop", FaultType::Drop, [3, 8, 3], 40);
}

#[test]
fn corrupt_outputs_are_refused_and_recovered() {
    process_fault("ft_corrupt", FaultType::Corrupt, [3, 8, 3], 40);
}

/// Make `w` lie in its next 3 outputs (paced from then on); the ticks until the supervisor
/// says so by an event that names the fault, at most `within`.
fn lie(r: &mut Rig, w: WorkerKind, within: usize) -> usize {
    let row = Row {
        kind: FaultType::Lie,
        target: Some(w),
    };
    r.inj.command(w, FaultKind::Lie, 0, 3, 0).unwrap();
    r.paced = true;
    r.until(
        within,
        &format!("the {}'s lie detected", w.name()),
        |_, a| row.detected_by(a.events, a.workers),
    )
}

#[test]
fn a_planner_that_lies_is_refused() {
    // Its plans 3 m to the side of the ego, finite and self-consistent: validation or the
    // supervisor's pre-adoption check refuses them; the vehicle keeps a checked trajectory
    // (every one of which the independent checker judges) and plans cleanly again after.
    let mut r = Rig::new("ft_lie", &[FAST_REPLAN], None);
    r.settle();
    let d = lie(&mut r, WorkerKind::Planner, 12);
    let rec = r.until(40, "a clean plan after the lie", |_, a| {
        clean(a) && a.events & events::REPLANNED != 0
    });
    eprintln!("lie planner: refused after {d} ticks, clean replan {rec} ticks later");
    assert!(r.checker.checked as usize >= r.answers.len());
    r.stop();
}

#[test]
fn a_monitor_stuck_at_safe_fails_its_probe_and_is_replaced() {
    // Its verdicts say `Safe` and report no conflict, the known-answer probe's neither: the
    // supervisor, which knows from the snapshot which agent the probe must name, takes the
    // monitor for faulty at its first such verdict (naming it), replaces it, and the plan is
    // confirmed again by the new process.
    let mut r = Rig::new("ft_liemon", &[], None);
    r.settle();
    let before = r.pid(WorkerKind::Monitor);
    let since = Instant::now();
    let d = lie(&mut r, WorkerKind::Monitor, 3);
    let rec = r.until(60, "a new monitor and a clean answer", |rig, a| {
        rig.beat_since(WorkerKind::Monitor, since, Some(before)) && clean(a)
    });
    assert_ne!(r.pid(WorkerKind::Monitor), before);
    eprintln!("lie monitor: detected after {d} ticks, replaced and clean {rec} ticks later");
    r.stop();
}

#[test]
fn a_monitor_stuck_at_safe_on_an_empty_road_fails_its_probe() {
    // No SV for the probe to stand on: the probe asks the drivable-area check instead, so a
    // monitor stuck at "all clear" is caught on an empty road too (a fault campaign found
    // such lies unseen).
    let mut r = Rig::with_agents("ft_liemon_empty", &[], None, vec![]);
    r.settle();
    let before = r.pid(WorkerKind::Monitor);
    let since = Instant::now();
    let d = lie(&mut r, WorkerKind::Monitor, 3);
    r.until(60, "a new monitor and a clean answer", |rig, a| {
        rig.beat_since(WorkerKind::Monitor, since, Some(before)) && clean(a)
    });
    assert_ne!(r.pid(WorkerKind::Monitor), before);
    eprintln!("lie monitor on an empty road: detected after {d} ticks");
    r.stop();
}

#[test]
fn an_encoder_replaying_an_old_snapshot_is_caught() {
    // The encoder sends the last scene's snapshot again under each new sequence number: the
    // supervisor finds the snapshot is not of the tick's scene and serves the tick without
    // planning or checking on it, then plans cleanly again.
    let mut r = Rig::new("ft_stale", &[], None);
    r.settle();
    let d = lie(&mut r, WorkerKind::Encoder, 5);
    let rec = r.until(20, "a clean answer after the lie", |_, a| clean(a));
    let stale = r
        .answers
        .iter()
        .filter(|a| a.events & events::STALE_SNAPSHOT != 0)
        .count();
    assert!(stale <= 3, "{stale} stale snapshots for a lie of 3 outputs");
    eprintln!("lie encoder: caught after {d} ticks ({stale} stale), clean {rec} ticks later");
    r.stop();
}

#[test]
fn verdicts_from_a_process_the_supervisor_did_not_spawn_are_ignored() {
    // A stranger on the stack's prefix publishes, before every tick, a Danger verdict on that
    // tick's snapshot for the plan the vehicle follows. Taken (the first matching verdict used
    // to win), it would replan for safety every tick and end in a danger stop; the supervisor
    // takes verdicts only from the monitor it spawned and flags what it ignored.
    let prefix = "ft_forge";
    let dir = std::env::temp_dir().join(format!("vigil-ft-forge-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let report = dir.join("report.json");
    let mut r = Rig::new(prefix, &[], Some(&report));
    r.settle();
    let ipc = vigil_interfaces::ipc::Ipc::new(prefix).unwrap();
    let node = ipc.node("forger").unwrap();
    let forger = ipc.publisher::<SafetyVerdict>(&node).unwrap();
    r.tick();
    forger.update_connections();
    r.paced = true;
    let mut flagged = 0;
    for _ in 0..30 {
        let plan_id = r.answers.last().map_or(0, |a| a.plan_id);
        let seq = r.world.seq;
        forger
            .publish(&Header::new(seq, 0), |v| {
                v.snapshot_seq = seq;
                v.plan_id = plan_id;
                v.status = VerdictStatus::Danger as u8;
                v.flags = danger::COLLISION;
                v.conflict_agent = 0;
                v.min_ttc = 0.3;
                v.collision_time = 0.3;
                v.remaining = 8.0;
            })
            .unwrap();
        let a = r.tick();
        assert_eq!(
            a.events & (events::DANGER | events::FALLBACK),
            0,
            "tick {}: a forged verdict was taken (events {:#x})",
            a.tick,
            a.events
        );
        if a.events & events::FOREIGN_SAMPLE != 0 {
            flagged += 1;
        }
    }
    // A subscriber takes its publishers in turn, not in time order: a forgery read after the
    // monitor's verdict is counted on a later tick, two may share one. A tick that misses its
    // snapshot reads no verdict, and on a starved machine the forger's queue (4 samples)
    // overflows: the count is bounded by what was read, not by what was sent.
    for _ in 0..5 {
        if r.tick().events & events::FOREIGN_SAMPLE != 0 {
            flagged += 1;
        }
    }
    assert!(
        flagged >= 10,
        "the forged verdicts were flagged in {flagged} of 35 ticks"
    );
    r.stop();
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let counted = rep["foreign_samples"].as_u64().unwrap();
    assert!(
        (flagged..=30).contains(&counted),
        "{counted} of 30 forged verdicts counted, flagged in {flagged} ticks"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Publish one bad scene of `kind` instead of the real one; it must be rejected on that tick
/// and the stack back on a clean plan within a few ticks.
fn bad_scene(prefix: &str, kind: FaultType) {
    let mut r = Rig::new(prefix, &[], None);
    r.settle();
    for _ in 0..3 {
        r.until(30, "settled before the bad scene", |_, a| clean(a));
        let a = r.tick_with(Some(kind));
        assert_ne!(
            a.events & events::SCENE_REJECTED,
            0,
            "{}: not rejected (events {:#x})",
            kind.name(),
            a.events
        );
        assert!(
            a.trajectory
                .points()
                .iter()
                .all(|p| p.x.is_finite() && p.y.is_finite())
        );
        let k = r.until(5, &format!("recovered after {}", kind.name()), |_, a| {
            clean(a)
        });
        eprintln!("{}: rejected, clean again after {k} ticks", kind.name());
    }
    // Every published trajectory went through the checker (`observe` panics on a finding).
    assert!(r.checker.checked as usize >= r.answers.len());
    r.stop();
}

#[test]
fn nan_scene_is_rejected() {
    bad_scene("ft_nan", FaultType::SceneNan);
}

#[test]
fn time_going_backwards_is_rejected() {
    bad_scene("ft_back", FaultType::SceneBackwards);
}

#[test]
fn repeated_timestamp_is_rejected() {
    bad_scene("ft_repeat", FaultType::SceneRepeat);
}

#[test]
fn counts_over_capacity_are_rejected() {
    bad_scene("ft_overcap", FaultType::SceneOverCapacity);
}

#[test]
fn teleporting_agent_is_rejected() {
    bad_scene("ft_teleport", FaultType::SceneTeleport);
}

#[test]
fn flood_at_1khz_is_rejected_and_every_tick_still_answered() {
    let mut r = Rig::new("ft_flood", &[], None);
    r.settle();
    let (h, s) = r.prev.clone().unwrap();
    let start = Instant::now();
    let n = 300u64;
    for j in 0..n {
        let mut hh = h;
        hh.seq = h.seq + 1_000_000 + j;
        r.inj.publish_scene(&hh, &s).unwrap();
        r.listen(start + Duration::from_millis(j + 1));
    }
    // Until the stack worked off its queue: the answer to the last flood scene, or a stop of
    // its own once nothing came for 3 ticks.
    let last = h.seq + 1_000_000 + n - 1;
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        let got = r
            .client
            .receive_active_until(until)
            .unwrap()
            .map(|x| (*x.user_header(), *x.payload()));
        let Some((hh, a)) = got else {
            panic!("the stack did not work off the flood within 5 s")
        };
        r.observe(&hh, &a, false);
        // A stop the supervisor publishes on its own carries no source stamp.
        if a.tick == last || hh.at(Stage::Source).is_none() {
            break;
        }
    }
    let flood: Vec<&ActiveTrajectory> = r.other.iter().filter(|a| a.tick >= 1_000_000).collect();
    assert!(!flood.is_empty(), "no answer to any flood scene");
    assert!(
        flood.iter().any(|a| a.events & events::SCENE_REJECTED != 0),
        "the repeated flood scenes were not rejected"
    );
    eprintln!(
        "flood: {n} scenes in {:?}, {} answered",
        start.elapsed(),
        flood.len()
    );
    let k = r.until(10, "clean after the flood", |_, a| clean(a));
    eprintln!("flood: clean again after {k} ticks");
    // Every published trajectory went through the checker (`observe` panics on a finding).
    assert!(r.checker.checked as usize >= r.answers.len());
    r.stop();
}

#[test]
fn silent_source_gets_stops_and_recovers() {
    let mut r = Rig::new("ft_silent", &[], None);
    r.settle();
    let from = r.other.len();
    // 1.5 s without a scene: after 3 ticks the supervisor publishes on its own; once the plan
    // is unconfirmed for max_unconfirmed (500 ms) it is a minimal-risk stop.
    r.listen(Instant::now() + Duration::from_millis(1500));
    let silent = r.other[from..].to_vec();
    assert!(
        silent.len() >= 5,
        "only {} trajectories while the source was silent",
        silent.len()
    );
    assert!(
        silent
            .iter()
            .any(|a| a.events & events::FALLBACK != 0 && a.source != TrajectorySource::Plan as u8),
        "no stop while the source was silent"
    );
    let t0: Vec<i64> = silent.iter().map(|a| a.trajectory.t0_ns).collect();
    assert!(
        t0.windows(2).all(|w| w[1] >= w[0]),
        "scene time went back while silent: {t0:?}"
    );
    let k = r.until(10, "clean after the source came back", |_, a| clean(a));
    eprintln!(
        "silence: {} stops published, clean again {k} ticks after the source resumed",
        silent.len()
    );
    // Every published trajectory went through the checker (`observe` panics on a finding).
    assert!(r.checker.checked as usize >= r.answers.len());
    r.stop();
}

/// The supervisor stopped (SIGSTOP) for 1.2 s while the source publishes 4 ticks, then falls
/// silent: nothing is published meanwhile (the vehicle's guard covers it). Resumed, it answers
/// none of the scenes that waited in its queue beyond their tick (a tick plus the plan deadline,
/// 400 ms here): answered, they would start in a past the vehicle has left. It serves the next
/// tick with a checked plan.
#[test]
fn a_stalled_supervisor_drops_the_scenes_it_slept_through() {
    let report = std::env::temp_dir().join(format!("ft_svstall_{}.json", std::process::id()));
    let mut r = Rig::new("ft_svstall", &[], Some(&report));
    r.settle();
    let sup = r.stack.as_ref().unwrap().pid().unwrap();
    signal(sup, libc::SIGSTOP).unwrap();
    let stopped = Instant::now();
    let from = r.other.len();
    let mut held = vec![];
    for _ in 0..4 {
        let (h, s) = r.world.scene();
        let (h, s) = (h, Box::new(*s));
        r.client.publish(&h, &s).unwrap();
        held.push(h.seq);
        // The vehicle drives on along what it has.
        let mut t: Trajectory = bytemuck::Zeroable::zeroed();
        vigil_supervisor::stitch::rebase(r.last.as_ref().unwrap(), h.scene_time_ns, &mut t);
        r.world.advance(&t);
        r.listen(Instant::now() + T_SAFE);
    }
    r.listen(stopped + Duration::from_millis(1200));
    assert_eq!(r.other.len(), from, "a stopped supervisor published");
    signal(sup, libc::SIGCONT).unwrap();
    r.listen(Instant::now() + Duration::from_millis(300));
    let answered: Vec<u64> = r.other[from..]
        .iter()
        .map(|a| a.tick)
        .filter(|t| held.contains(t))
        .collect();
    assert!(
        answered.is_empty(),
        "answers to scenes 800–1200 ms old: {answered:?}"
    );
    let k = r.until(10, "clean after the stall", |_, a| clean(a));
    eprintln!(
        "stalled supervisor: {} trajectories after it resumed (none for the {} scenes it slept through), clean after {k} ticks",
        r.other.len() - from,
        held.len()
    );
    r.stop();
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let _ = std::fs::remove_file(&report);
    // (How many of the 4 were still queued depends on the subscriber's buffer.)
    assert!(rep["scenes_expired"].as_u64().unwrap() >= 1, "{rep}");
}

/// Whether `pid` is gone (or a zombie nobody reaped yet).
fn gone(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/status")).map_or(true, |s| {
        s.lines()
            .any(|l| l.starts_with("State:") && l.contains('Z'))
    })
}

#[test]
fn a_killed_supervisor_takes_its_workers_and_the_prefix_can_be_served_again() {
    // SIGKILL of `vigil run` itself: its workers die with it (nothing keeps half a stack
    // alive), the vehicle receives nothing more (it keeps the last trajectory and must time
    // it out), and a new `vigil run` on the same prefix serves again despite the dead one's
    // ports.
    let prefix = "ft_supkill";
    let mut r = Rig::new(prefix, &[], None);
    r.settle();
    let workers: Vec<u32> = WORKERS.iter().map(|&w| r.pid(w)).collect();
    let mut stack = r.stack.take().unwrap();
    signal(stack.pid().unwrap(), libc::SIGKILL).unwrap();
    let until = Instant::now() + Duration::from_secs(5);
    while !workers.iter().all(|&p| gone(p)) {
        assert!(
            Instant::now() < until,
            "workers {workers:?} outlived their supervisor by 5 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let status = stack.stop(Duration::from_secs(1)).expect("exit status");
    assert!(!status.success());
    let (h, s) = r.world.scene();
    r.client.publish(&h, s).unwrap();
    assert!(
        r.client
            .receive_active_until(Instant::now() + Duration::from_secs(1))
            .unwrap()
            .is_none(),
        "a trajectory was published with the supervisor dead"
    );
    let mut again = Rig::new(prefix, &[], None);
    again.settle();
    again.stop();
}

#[test]
fn repeated_crashes_stop_at_the_restart_limit() {
    let dir = std::env::temp_dir().join(format!("vigil-ft-limit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let report = dir.join("report.json");
    let mut r = Rig::new(
        "ft_limit",
        &[
            "watchdog.restart_limit=2",
            "watchdog.retry_given_up_ms=0",
            "watchdog.restart_backoff_ms=50",
            "watchdog.restart_backoff_max_ms=100",
        ],
        Some(&report),
    );
    r.settle();
    r.paced = true;
    // Failures 1 and 2 are restarted, the 3rd is not.
    let k = kill_the_encoder_until_given_up(&mut r, 3).1;
    eprintln!("restart limit: given up {k} ticks after the 3rd kill");
    // From now on: no restart, every tick answered with the minimal-risk stop, saying why.
    let given_up = Instant::now();
    for _ in 0..20 {
        let a = r.tick();
        assert_ne!(
            a.events & events::WORKER_GIVEN_UP,
            0,
            "tick {}: WORKER_GIVEN_UP not reported",
            a.tick
        );
        assert_ne!(
            a.source,
            TrajectorySource::Plan as u8,
            "tick {}: still driving on a plan with the encoder given up",
            a.tick
        );
    }
    assert!(
        !r.beat_since(WorkerKind::Encoder, given_up, None),
        "the encoder was restarted after it was given up"
    );
    let stop = r.answers.last().unwrap();
    assert!(
        stop.trajectory.points().last().unwrap().v < 0.1,
        "the fallback does not come to a stop: {:?}",
        stop.trajectory.points().last()
    );
    let sup = r.beats[WorkerKind::Supervisor as usize].expect("supervisor heartbeat");
    assert_eq!(
        sup.1,
        WorkerState::Degraded as u8,
        "supervisor state {}",
        sup.1
    );
    // Every published trajectory went through the checker (`observe` panics on a finding).
    assert!(r.checker.checked as usize >= r.answers.len());
    // Stopped with a worker given up: the documented exit code 6, and the report written.
    r.stop_with(6);
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(rep["restarts"]["encoder"], 2, "{rep}");
    assert_eq!(
        rep["workers_given_up"],
        serde_json::json!(["encoder"]),
        "{rep}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Kill the encoder `kills` times, each as soon as it is back under a new PID, then wait (20
/// ticks at most) for an answer reporting it given up. The PIDs killed, the ticks that took, and
/// when the last kill was sent (the give-up follows it, however late the answer saying so).
fn kill_the_encoder_until_given_up(r: &mut Rig, kills: usize) -> (Vec<u32>, usize, Instant) {
    let mut killed = vec![];
    let mut last = Instant::now();
    while killed.len() < kills {
        let pid = r.pid(WorkerKind::Encoder);
        if killed.contains(&pid) {
            r.tick();
            continue;
        }
        signal(pid, libc::SIGKILL).unwrap();
        last = Instant::now();
        killed.push(pid);
        r.tick();
    }
    let k = r.until(20, "WORKER_GIVEN_UP reported", |_, a| {
        a.events & events::WORKER_GIVEN_UP != 0
    });
    (killed, k, last)
}

/// A worker given up is tried again after `watchdog.retry_given_up_ms` (1 s here); once the new
/// process has been up for `forgive_after_ms` (0.5 s), the stack leaves `Degraded` and drives on
/// clean plans again. Until then every answer is a stop that says why.
#[test]
fn a_given_up_worker_is_tried_again_and_the_stack_recovers() {
    let mut r = Rig::new(
        "ft_retry",
        &[
            "watchdog.restart_limit=1",
            "watchdog.restart_backoff_ms=50",
            "watchdog.restart_backoff_max_ms=100",
            "watchdog.retry_given_up_ms=1000",
            "watchdog.forgive_after_ms=500",
            "watchdog.forgive_after_outputs=0",
        ],
        None,
    );
    r.settle();
    r.paced = true;
    // The second kill is beyond the limit.
    // Timed from the last kill: the supervisor gives up after it, and the answer saying so can
    // reach this test a few ticks later on a loaded machine (measured from that answer, 1.31 s
    // in two full runs of three).
    let (killed, _, given_up) = kill_the_encoder_until_given_up(&mut r, 2);
    let from = r.answers.len();
    let k = r.until(60, "planning again after the retry", |r, a| {
        clean(a)
            && r.beats[WorkerKind::Supervisor as usize]
                .is_some_and(|b| b.1 == WorkerState::Running as u8)
    });
    let took = given_up.elapsed();
    eprintln!("given up, tried again and healthy: clean after {k} ticks ({took:?})");
    // Not before the retry and the healthy period: stops until then, each saying why.
    assert!(
        took >= Duration::from_millis(1400),
        "recovered after {took:?}"
    );
    let stops = &r.answers[from..r.answers.len() - 1];
    let driven = stops
        .iter()
        .filter(|a| a.source == TrajectorySource::Plan as u8);
    assert!(
        driven
            .clone()
            .all(|a| a.events & events::WORKER_GIVEN_UP == 0),
        "a plan driven while the encoder was given up"
    );
    assert!(
        stops.len() >= 10
            && stops[..10]
                .iter()
                .all(|a| a.source != TrajectorySource::Plan as u8),
        "the first second after the give-up was not all stops"
    );
    let pid = r.pid(WorkerKind::Encoder);
    assert!(!killed.contains(&pid), "the encoder was not started again");
    // And it stays so.
    for _ in 0..10 {
        let a = r.tick();
        assert_eq!(a.events & events::WORKER_GIVEN_UP, 0, "tick {}", a.tick);
    }
    assert!(r.checker.checked as usize >= r.answers.len());
    r.stop();
}

/// Failures far apart are not a crash loop: with `restart_limit=2`, three kills of the encoder,
/// each after it has been up for `forgive_after_ms`, are all restarted, and the stack keeps
/// driving on plans (with the 10 s forgiveness before `forgive_after_ms`, the 3rd kill gave up).
#[test]
fn failures_far_apart_do_not_reach_the_restart_limit() {
    let mut r = Rig::new(
        "ft_forgive",
        &[
            "watchdog.restart_limit=2",
            "watchdog.restart_backoff_ms=50",
            "watchdog.forgive_after_ms=500",
        ],
        None,
    );
    r.settle();
    r.paced = true;
    // Up for longer than `forgive_after_ms` after each.
    kill_the_encoder_thrice(&mut r, |r| {
        let back = Instant::now();
        while back.elapsed() < Duration::from_millis(900) {
            r.tick();
        }
    });
}

/// Kill the encoder three times, each once it is back under a new PID (no answer meanwhile may
/// say it was given up) and `between` has run; then no answer at all may have given it up.
fn kill_the_encoder_thrice(r: &mut Rig, mut between: impl FnMut(&mut Rig)) {
    for k in 0..3 {
        let pid = r.pid(WorkerKind::Encoder);
        signal(pid, libc::SIGKILL).unwrap();
        let killed = Instant::now();
        while !r.beat_since(WorkerKind::Encoder, killed, Some(pid)) {
            let a = r.tick();
            assert_eq!(
                a.events & events::WORKER_GIVEN_UP,
                0,
                "kill {k}: the encoder was given up"
            );
        }
        between(r);
    }
    r.settle();
    assert!(
        r.answers
            .iter()
            .all(|a| a.events & events::WORKER_GIVEN_UP == 0),
        "a worker was given up"
    );
    r.stop();
}

/// Failures apart in outputs but not in wall time (lockstep runs ticks as fast as the stack
/// answers): with `restart_limit=2` and a forgiveness of 60 s, three kills of the encoder, each
/// after it has published `forgive_after_outputs` (10) snapshots, are all replaced (with
/// `forgive_after_outputs=0` the third gives up: checked).
#[test]
fn failures_apart_in_outputs_do_not_reach_the_restart_limit() {
    let mut r = Rig::new(
        "ft_forgive_out",
        &[
            "watchdog.restart_limit=2",
            "watchdog.restart_backoff_ms=50",
            "watchdog.forgive_after_ms=60000",
            "watchdog.forgive_after_outputs=10",
        ],
        None,
    );
    r.settle();
    // 20 snapshots from the new encoder each time, and a supervisor check after them.
    kill_the_encoder_thrice(&mut r, |r| {
        for _ in 0..20 {
            r.tick();
        }
        std::thread::sleep(Duration::from_millis(200));
        r.tick();
    });
}

/// Perception losing a track: a car stopped 18 m ahead of the ego (10 m/s) is seen on the first
/// tick, then left out of the scene for 8 ticks (replanning every 0.2 s). Every answer meanwhile says `AGENT_LOST`, and no
/// trajectory published then reaches where the car truly is within the pre-adoption check's
/// 1.5 s: the plans the network makes for what looks like an empty road are refused. (With
/// `fallback.lost_radius=0` the second tick's trajectory already reaches it.) Once the car is
/// back, the flag clears.
#[test]
fn an_agent_the_scene_loses_is_held_and_not_driven_into() {
    let agents = vec![straight(7, 18.0, 0.0, 0.0)];
    // Replanning every other tick: the drop meets fresh plans.
    let mut r = Rig::with_agents("ft_lost", &["scheduling.t_plan=0.2"], None, agents);
    r.paced = true;
    r.tick();
    for k in 0..8 {
        let a = r.tick_with(Some(FaultType::AgentDrop));
        assert_ne!(
            a.events & events::AGENT_LOST,
            0,
            "drop tick {k}: AGENT_LOST not reported (events {:#x})",
            a.events
        );
        for p in a.trajectory.points().iter().take(16) {
            // Centre to centre, more than the two half lengths (4.6 m and 4.8 m cars).
            let gap = 18.0 - p.x;
            assert!(
                gap > 4.7,
                "drop tick {k}: the trajectory reaches the lost car after {:.1} s (gap {gap:.2} m)",
                p.t
            );
        }
    }
    let back = r.until(5, "AGENT_LOST cleared once the car is back", |_, a| {
        a.events & events::AGENT_LOST == 0
    });
    eprintln!("AGENT_LOST cleared {back} ticks after the car came back");
    r.stop();
}

/// A drive whose very first scene is rejected (an agent teleported 80 m): the supervisor has no
/// earlier ego, and places its stop at the ego of the rejected scene, not at the scene frame's
/// origin (the campaign found a fresh stack stopping 241 m away, at (0, 0)). A first scene whose
/// ego itself is unusable (NaN) gets no trajectory at all: there is nowhere to start one.
#[test]
fn a_rejected_first_scene_gets_a_stop_from_its_own_ego_or_nothing() {
    let (mut p, c) = start("ft_first", OVERRIDES);
    let t0 = 5_000_000_000;
    let mut s = vigil_interfaces::testing::valid_scene(t0);
    for h in s.ego.history.iter_mut() {
        h.x += 500.0;
        h.y += 200.0;
    }
    for a in s.agents.iter_mut() {
        for h in a.history.iter_mut() {
            h.x += 500.0;
            h.y += 200.0;
        }
    }
    for l in s.lane_points.iter_mut() {
        l.x += 500.0;
        l.y += 200.0;
    }
    let mut h = Header::new(1, t0);
    let mut bad = s.clone();
    corrupt_scene(FaultType::SceneTeleport, &mut h, &mut bad, t0 - DT_NS);
    let a = *c.step(&h, &bad, Duration::from_secs(20)).unwrap().payload();
    assert_ne!(
        a.events & events::SCENE_REJECTED,
        0,
        "events {:#x}",
        a.events
    );
    assert_ne!(a.source, TrajectorySource::Plan as u8);
    let p0 = a.trajectory.points[0];
    let e = s.ego_now();
    let d = (p0.x - e.x).hypot(p0.y - e.y);
    assert!(
        d < 1.0,
        "the stop starts {d:.1} m from the ego, at ({}, {})",
        p0.x,
        p0.y
    );

    let (mut p2, c2) = start("ft_first_nan", OVERRIDES);
    let mut nan = s.clone();
    corrupt_scene(FaultType::SceneNan, &mut h, &mut nan, t0 - DT_NS);
    c2.publish(&h, &nan).unwrap();
    let got = c2
        .receive_active_until(Instant::now() + Duration::from_secs(1))
        .unwrap()
        .map(|x| *x.payload());
    assert!(
        got.is_none(),
        "a trajectory for a scene without a usable ego: {got:?}"
    );
    // The next, good scene is served normally.
    let h2 = Header::new(2, t0 + DT_NS);
    let mut next = s.clone();
    for k in 0..HISTORY {
        next.history_time_ns[k] += DT_NS;
    }
    let a = *c2
        .step(&h2, &next, Duration::from_secs(20))
        .unwrap()
        .payload();
    assert_eq!(
        a.events & events::SCENE_REJECTED,
        0,
        "events {:#x}",
        a.events
    );
    for q in [&mut p, &mut p2] {
        q.stop(Duration::from_secs(10));
    }
}

/// A flood that pauses for longer than the source-silence limit mid-way: the supervisor
/// publishes for the silent source on its own (time going on), then more copies of the last
/// scene arrive, older than what it published. Every answer must still start where the vehicle
/// is: an answer re-based at the copies' time started ~4 m behind (the campaign's one unsafe
/// finding at `92f9859`; this test failed 1 run in 3 before the fix, 9 of 9 passed after).
#[test]
fn a_flood_that_pauses_past_the_silence_limit_stays_continuous() {
    let mut r = Rig::new("ft_flood_pause", &["deadline.source_silence_ms=300"], None);
    r.settle();
    let (h, s) = r.prev.clone().unwrap();
    let n = 60u64;
    let mut t = Instant::now();
    for j in 0..n {
        if j == n / 2 {
            // Longer than `deadline.source_silence_ms` (300 ms).
            r.listen(Instant::now() + Duration::from_millis(450));
            t = Instant::now();
        }
        let mut hh = h;
        hh.seq = h.seq + 1_000_000 + j;
        r.inj.publish_scene(&hh, &s).unwrap();
        r.listen(t + Duration::from_millis(j % (n / 2) + 1));
    }
    r.listen(Instant::now() + Duration::from_millis(300));
    // What the supervisor published on its own for the silent source (no source stamp
    // reaches it): the plan re-based, or a stop.
    eprintln!("flood with a pause: {} answers", r.other.len());
    r.until(20, "clean after the flood", |_, a| clean(a));
    r.stop();
}
