//! The service stack as real processes: `vigil run` spawning encoder, planner and monitor under
//! a test's own prefix, driven in lockstep by a scripted scene source.

mod support;

use std::time::Duration;

use support::*;
use vigil_interfaces::*;

const STEP: Duration = Duration::from_secs(20);

/// Drive `ticks` ticks; returns every published trajectory.
fn drive(
    world: &mut World,
    client: &vigil_client::StackClient,
    ticks: usize,
) -> Vec<ActiveTrajectory> {
    let mut out = Vec::with_capacity(ticks);
    for _ in 0..ticks {
        let (h, scene) = world.scene();
        let a = client
            .step(&h, scene, STEP)
            .unwrap_or_else(|e| panic!("tick {}: {e}", h.seq));
        let a = *a.payload();
        assert!(
            a.trajectory.num_points >= 2,
            "tick {}: empty trajectory",
            h.seq
        );
        assert!(
            a.trajectory
                .points()
                .iter()
                .all(|p| p.x.is_finite() && p.y.is_finite() && p.v.is_finite())
        );
        world.advance(&a.trajectory);
        out.push(a);
    }
    out
}

fn replan_ticks(traj: &[ActiveTrajectory]) -> Vec<(u64, PlanReason)> {
    traj.iter()
        .filter_map(|a| {
            PlanReason::try_from(a.replan_reason)
                .ok()
                .map(|r| (a.tick, r))
        })
        .collect()
}

#[test]
fn a_stack_whose_workers_never_come_up_reports_degraded_not_running() {
    // Workers without a model exit at once; with one restart allowed they are given up before
    // they ever spoke. The supervisor must then say `Degraded` (it publishes stops), never
    // `Running`: a client waiting for the stack learns at once that it will not drive.
    let started = std::time::Instant::now();
    let r = builder(
        "stack_never_up",
        &[
            "model.path=/nonexistent/model",
            "watchdog.restart_limit=1",
            "watchdog.restart_backoff_ms=10",
            "log.level=error",
        ],
    )
    .stderr(std::process::Stdio::null())
    .spawn_ready("test_source");
    match r {
        Err(vigil_client::ClientError::StartedDegraded { prefix }) => {
            assert_eq!(prefix, "stack_never_up")
        }
        Err(e) => panic!("expected StartedDegraded, got {e}"),
        Ok(_) => panic!("the stack reported Running with no worker up"),
    }
    assert!(
        started.elapsed() < Duration::from_secs(20),
        "{:?}",
        started.elapsed()
    );
}

#[test]
fn answers_every_tick_and_shuts_down_clean() {
    let prefix = "st_every";
    let (mut p, client) = start(prefix, &[]);
    let mut w = World::new(
        10.0,
        vec![
            straight(7, 30.0, 0.0, 10.0),
            straight(8, -5.0, LANE_W, 11.0),
        ],
    );
    let traj = drive(&mut w, &client, 100);
    assert_eq!(traj.len(), 100);
    for (k, a) in traj.iter().enumerate() {
        assert_eq!(a.tick, k as u64);
    }
    drop(client);
    let status = p.stop(Duration::from_secs(10)).expect("stack exit status");
    assert!(status.success(), "vigil run exited with {status}");
    // Give the kernel a moment to release the children's mappings, then look for leftovers.
    std::thread::sleep(Duration::from_millis(200));
    let stale = stale_shm(prefix);
    assert!(
        stale.is_empty(),
        "stale shared memory after shutdown: {stale:?}"
    );
}

#[test]
fn adaptive_replans_exactly_every_t_plan_without_danger() {
    let (_p, client) = start("st_period", &[]);
    // Free road: nothing to be in danger of.
    let mut w = World::new(10.0, vec![]);
    let traj = drive(&mut w, &client, 100);
    let r = replan_ticks(&traj);
    let ticks: Vec<u64> = r.iter().map(|x| x.0).collect();
    assert_eq!(ticks, vec![0, 20, 40, 60, 80], "replans: {r:?}");
    assert_eq!(r[0].1, PlanReason::Startup);
    assert!(r[1..].iter().all(|x| x.1 == PlanReason::Periodic), "{r:?}");
    assert!(
        traj.iter()
            .all(|a| a.source == TrajectorySource::Plan as u8)
    );
}

#[test]
fn fixed_mode_replans_every_tick() {
    let (_p, client) = start("st_fixed", &["scheduling.mode=fixed"]);
    let mut w = World::new(10.0, vec![straight(7, 30.0, 0.0, 10.0)]);
    let traj = drive(&mut w, &client, 30);
    assert!(
        traj.iter().all(|a| a.replan_reason != 255),
        "{:?}",
        replan_ticks(&traj)
    );
}

#[test]
fn a_cut_in_is_seen_as_danger_and_acted_on_that_tick() {
    let (_p, client) = start("st_cutin", &[]);
    // From t = 3 s a vehicle in the left lane, 12 m ahead and slower, swerves into the ego lane.
    let cut_in = Scripted {
        id: 9,
        at: Box::new(|t: f32| {
            let x = 12.0 + 10.0 * 3.0 + 6.0 * (t - 3.0);
            let x = if t < 3.0 { 12.0 + 10.0 * t } else { x };
            let y = if t < 3.0 {
                LANE_W
            } else {
                (LANE_W - 2.5 * (t - 3.0)).max(0.0)
            };
            let yaw = if t < 3.0 || y <= 0.0 {
                0.0
            } else {
                (-2.5f32).atan2(6.0)
            };
            (x, y, yaw)
        }),
    };
    let mut w = World::new(10.0, vec![cut_in]);
    let traj = drive(&mut w, &client, 60);
    let danger: Vec<&ActiveTrajectory> = traj
        .iter()
        .filter(|a| a.events & events::DANGER != 0)
        .collect();
    assert!(
        !danger.is_empty(),
        "no danger reported; replans {:?}",
        replan_ticks(&traj)
    );
    let first = danger[0];
    assert!(
        first.tick >= 25,
        "danger before the cut-in began (tick {})",
        first.tick
    );
    // That tick the stack acts on it: a plan asked for safety and adopted, or — when the
    // guarded planner finds no candidate clear of every likely mode of the cut-in car — the
    // supervisor's stop. Never the old plan driven on.
    let replanned = PlanReason::try_from(first.replan_reason) == Ok(PlanReason::Safety)
        && first.events & events::REPLANNED != 0;
    let stopped = first.events & (events::NO_SAFE_PLAN | events::FALLBACK)
        == events::NO_SAFE_PLAN | events::FALLBACK
        && first.source != TrajectorySource::Plan as u8;
    assert!(
        replanned || stopped,
        "tick {} neither replanned for safety nor stopped (events {:#x}, source {}); ticks around it: {:?}",
        first.tick,
        first.events,
        first.source,
        traj.iter()
            .filter(|a| a.tick + 3 >= first.tick && a.tick <= first.tick + 3)
            .map(|a| (a.tick, a.events, a.source, a.replan_reason))
            .collect::<Vec<_>>()
    );
    eprintln!(
        "cut-in: danger at tick {} ({}), events {:#x}",
        first.tick,
        if replanned {
            "safety replan"
        } else {
            "no safe candidate: stop"
        },
        first.events
    );
}

#[test]
fn two_lockstep_runs_give_identical_trajectories() {
    let run = |prefix: &str| {
        let (_p, client) = start(prefix, &[]);
        let mut w = World::new(
            12.0,
            vec![straight(7, 35.0, 0.0, 9.0), straight(8, 5.0, LANE_W, 13.0)],
        );
        drive(&mut w, &client, 50)
    };
    let a = run("st_det_a");
    let b = run("st_det_b");
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            bytemuck::bytes_of(&x.trajectory),
            bytemuck::bytes_of(&y.trajectory),
            "tick {} differs",
            x.tick
        );
        assert_eq!(
            (x.source, x.replan_reason, x.events),
            (y.source, y.replan_reason, y.events)
        );
    }
}

#[test]
fn two_stacks_side_by_side_do_not_interfere() {
    let (_pa, ca) = start("st_side_a", &[]);
    let (_pb, cb) = start("st_side_b", &["scheduling.mode=fixed"]);
    let mut wa = World::new(10.0, vec![]);
    let mut wb = World::new(10.0, vec![straight(7, 30.0, 0.0, 10.0)]);
    let mut ra = vec![];
    let mut rb = vec![];
    for _ in 0..40 {
        // Interleave ticks; each stack must only ever answer its own source.
        let (ha, sa) = wa.scene();
        ca.publish(&ha, sa).unwrap();
        let (hb, sb) = wb.scene();
        cb.publish(&hb, sb).unwrap();
        let a = *ca.wait_tick(ha.seq, STEP).unwrap().payload();
        let b = *cb.wait_tick(hb.seq, STEP).unwrap().payload();
        wa.advance(&a.trajectory);
        wb.advance(&b.trajectory);
        ra.push(a);
        rb.push(b);
    }
    // Stack A is adaptive (replans at ticks 0 and 20), stack B fixed (every tick).
    assert_eq!(
        replan_ticks(&ra).iter().map(|x| x.0).collect::<Vec<_>>(),
        vec![0, 20]
    );
    assert_eq!(replan_ticks(&rb).len(), 40);
}

/// Debug aid: `cargo test --test stack dump -- --ignored --nocapture`.
#[test]
#[ignore]
fn dump() {
    let (_p, client) = start("st_dump", &[]);
    let mut w = World::new(
        10.0,
        vec![
            straight(7, 30.0, 0.0, 10.0),
            straight(8, -5.0, LANE_W, 11.0),
        ],
    );
    for a in drive(&mut w, &client, 60) {
        println!(
            "tick {:3} src {} reason {:3} events {:#06x} n {} p0 ({:.2},{:.2}) v {:.2}",
            a.tick,
            a.source,
            a.replan_reason,
            a.events,
            a.trajectory.num_points,
            a.trajectory.points[0].x,
            a.trajectory.points[0].y,
            a.trajectory.points[0].v
        );
    }
}

/// The CPUs `pid` may run on, from `/proc/<pid>/status` (`Cpus_allowed_list: 0-1,4`).
fn cpus_allowed(pid: u32) -> Vec<usize> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let list = s
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .unwrap()
        .trim()
        .to_string();
    let mut out = Vec::new();
    for part in list.split(',') {
        match part.split_once('-') {
            Some((a, b)) => out.extend(a.parse::<usize>().unwrap()..=b.parse::<usize>().unwrap()),
            None => out.push(part.parse().unwrap()),
        }
    }
    out
}

#[test]
fn with_realtime_placement_the_planner_runs_on_a_core_of_its_own() {
    let cores = cpus_allowed(std::process::id());
    if cores.len() < 2 {
        eprintln!("skipped: this test process may use only cores {cores:?}");
        return;
    }
    let (first, last) = (cores[0], *cores.last().unwrap());
    let (mut p, client) = start("st_rt", &["realtime.enabled=true", "realtime.priority=0"]);
    let sup = p.pid().expect("supervisor pid");
    // The standbys place themselves before they load the model, so before they first beat.
    let mut standing_by = std::collections::BTreeSet::new();
    let until = std::time::Instant::now() + Duration::from_secs(30);
    while standing_by.len() < 3 {
        assert!(
            std::time::Instant::now() < until,
            "standbys beating: {standing_by:?}"
        );
        client
            .drain_heartbeats(|hb| {
                if hb.state == WorkerState::Standby as u8 {
                    standing_by.insert(hb.worker);
                }
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut placed = std::collections::BTreeMap::new();
    for task in std::fs::read_dir(format!("/proc/{sup}/task"))
        .unwrap()
        .flatten()
    {
        let kids = std::fs::read_to_string(task.path().join("children")).unwrap_or_default();
        for pid in kids.split_whitespace().map(|c| c.parse::<u32>().unwrap()) {
            let cmd = std::fs::read_to_string(format!("/proc/{pid}/cmdline")).unwrap();
            let mut role = cmd.split('\0').nth(1).unwrap_or("").to_string();
            let env = std::fs::read(format!("/proc/{pid}/environ")).unwrap_or_default();
            if env.split(|&b| b == 0).any(|v| v == b"VIGIL_STANDBY=1") {
                role += " standby";
            }
            placed.insert(role, cpus_allowed(pid));
        }
    }
    placed.insert("supervisor".into(), cpus_allowed(sup));
    let want = [
        ("encoder", first),
        ("monitor", first),
        ("supervisor", first),
        ("planner", last),
        ("encoder standby", first),
        ("monitor standby", first),
        ("planner standby", last),
    ];
    for (role, core) in want {
        assert_eq!(
            placed.get(role),
            Some(&vec![core]),
            "{role} placed on {:?} (all: {placed:?})",
            placed.get(role)
        );
    }
    // And it drives.
    let mut w = World::new(10.0, vec![straight(7, 30.0, 0.0, 10.0)]);
    assert_eq!(drive(&mut w, &client, 20).len(), 20);
    drop(client);
    assert!(
        p.stop(Duration::from_secs(10))
            .expect("exit status")
            .success()
    );
}

/// Under a systemd unit with `Type=notify` and `WatchdogSec`: `vigil run` says `READY=1` once its
/// workers run, pings `WATCHDOG=1` from its loop at half of `WATCHDOG_USEC` (here 400 ms, so
/// every 200 ms), and `STOPPING=1` on SIGTERM. The socket is a real one the test binds, standing
/// in for systemd's.
#[test]
fn under_systemd_it_notifies_readiness_the_watchdog_and_stopping() {
    use std::os::unix::net::UnixDatagram;
    use std::time::Instant;
    let dir = std::env::temp_dir().join(format!("vigil-st-notify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let sock = dir.join("notify.sock");
    let _ = std::fs::remove_file(&sock);
    let rx = UnixDatagram::bind(&sock).unwrap();
    rx.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut cmd = vigil();
    cmd.args(["run", "--config", "config/default.toml"]);
    for o in lockstep_overrides() {
        cmd.arg("--set").arg(o);
    }
    if let Ok(m) = std::env::var("VIGIL_TEST_MODEL") {
        cmd.arg("--set").arg(format!("model.path={m}"));
    }
    let mut child = cmd
        .args(["--set", "ipc.prefix=st_notify", "--set", "log.level=error"])
        .env("NOTIFY_SOCKET", &sock)
        .env("WATCHDOG_USEC", "400000")
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut got: Vec<(Instant, String)> = vec![];
    let mut buf = [0u8; 512];
    let start = Instant::now();
    let until =
        |got: &Vec<(Instant, String)>, what: &str| got.iter().any(|(_, m)| m.contains(what));
    while start.elapsed() < Duration::from_secs(60) {
        if let Ok(k) = rx.recv(&mut buf) {
            got.push((
                Instant::now(),
                String::from_utf8_lossy(&buf[..k]).into_owned(),
            ));
        }
        let ready = got.iter().position(|(_, m)| m.starts_with("READY=1"));
        if let Some(r) = ready
            && got[r..].iter().filter(|(_, m)| m == "WATCHDOG=1").count() >= 5
        {
            break;
        }
    }
    let ready = got
        .iter()
        .position(|(_, m)| m.starts_with("READY=1"))
        .unwrap_or_else(|| panic!("no READY=1 within 60 s: {got:?}"));
    let pings: Vec<Instant> = got[ready..]
        .iter()
        .filter(|(_, m)| m == "WATCHDOG=1")
        .map(|(t, _)| *t)
        .collect();
    assert!(pings.len() >= 5, "watchdog pings after READY: {got:?}");
    for w in pings.windows(2) {
        let gap = w[1] - w[0];
        // Half of 400 ms, give or take the loop's own wake-ups (a heartbeat period, 50 ms).
        assert!(
            gap >= Duration::from_millis(180) && gap <= Duration::from_millis(400),
            "a ping {gap:?} after the one before"
        );
    }
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(10) && !until(&got, "STOPPING=1") {
        if let Ok(k) = rx.recv(&mut buf) {
            got.push((
                Instant::now(),
                String::from_utf8_lossy(&buf[..k]).into_owned(),
            ));
        }
    }
    assert!(
        until(&got, "STOPPING=1"),
        "no STOPPING=1 on SIGTERM: {got:?}"
    );
    let status = child.wait().unwrap();
    assert!(status.success(), "vigil run exited with {status}");
    let _ = std::fs::remove_dir_all(&dir);
}
