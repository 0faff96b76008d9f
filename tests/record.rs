//! The black box, with real processes: a lockstep run recorded by `vigil sim --record` replays
//! identically and a changed stack does not; the file opens with the `mcap` crate's own summary
//! reader and lists Foxglove's schemas; `kill -9` of the recorder leaves a file readable up to
//! its last chunk while the stack drives on; a full disk stops the recording, not the stack.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use support::{World, root, vigil};
use vigil_client::{StackClient, StackProcess};
use vigil_interfaces::TrajectorySource;
use vigil_record::read::read;
use vigil_record::topics::Topic;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vigil_record_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A stack recording to `file`, its stderr into `log`.
fn start_recorded(prefix: &str, file: &Path, log: &Path) -> (StackProcess, StackClient) {
    support::builder(prefix, &[])
        .record(file)
        .stderr(std::fs::File::create(log).unwrap())
        .spawn_ready("test_source")
        .expect("stack ready")
}

/// Start `rec` (a `vigil record` command) with its stdout piped and wait for its ready line.
fn spawn_recorder(rec: &mut Command) -> std::process::Child {
    use std::io::BufRead;
    let mut child = rec.stdout(std::process::Stdio::piped()).spawn().unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert_eq!(line.trim(), vigil_record::cli::READY_LINE);
    child
}

/// Drive `n` ticks; every one must be answered. `recorded`: wait for the recorder to take each
/// tick, as a lockstep source that records does (faster than real time, the recorder's queue
/// would overflow on a loaded machine).
fn drive_recorded(client: &StackClient, world: &mut World, n: usize, recorded: bool) -> Vec<u8> {
    let mut sources = vec![];
    for _ in 0..n {
        let (h, scene) = world.scene();
        let a = client
            .step(&h, scene, Duration::from_secs(10))
            .expect("the stack answers");
        if recorded {
            assert!(
                client
                    .wait_recorded(h.seq, Duration::from_secs(10))
                    .unwrap()
            );
        }
        sources.push(a.payload().source);
        let traj = a.payload().trajectory;
        drop(a);
        world.advance(&traj);
    }
    sources
}

/// The recorder: the supervisor's child whose command line says `record`.
fn drive(client: &StackClient, world: &mut World, n: usize) -> Vec<u8> {
    drive_recorded(client, world, n, false)
}

fn recorder_pid(supervisor: u32) -> u32 {
    let children =
        std::fs::read_to_string(format!("/proc/{supervisor}/task/{supervisor}/children")).unwrap();
    children
        .split_whitespace()
        .filter_map(|p| p.parse::<u32>().ok())
        .find(|p| {
            std::fs::read(format!("/proc/{p}/cmdline"))
                .is_ok_and(|c| c.split(|b| *b == 0).any(|a| a == b"record"))
        })
        .expect("the recorder runs as a child of the supervisor")
}

fn gone(pid: u32) -> bool {
    // A zombie still has a /proc entry; its state says Z.
    std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |s| {
        s.rsplit(')')
            .next()
            .is_some_and(|r| r.trim_start().starts_with('Z'))
    })
}

#[test]
fn a_lockstep_recording_replays_identically_and_a_changed_stack_does_not() {
    let file = tmp("sim.mcap");
    let out = vigil()
        .args([
            "sim", "--suite", "val", "--limit", "1", "--jobs", "1", "--record",
        ])
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // The format's own reader (the summary the writer ends the file with), not ours.
    let bytes = std::fs::read(&file).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .expect("a complete MCAP file")
        .expect("with a summary");
    let schemas: Vec<&str> = summary.schemas.values().map(|s| s.name.as_str()).collect();
    for s in [
        "foxglove.SceneUpdate",
        "foxglove.Log",
        "vigil::SceneInput",
        "vigil::Plan",
    ] {
        assert!(schemas.contains(&s), "{s} missing from {schemas:?}");
    }
    let stats = summary.stats.expect("statistics");
    let count = |topic: &str| {
        let id = summary
            .channels
            .values()
            .find(|c| c.topic == topic)
            .unwrap_or_else(|| panic!("no channel {topic}"))
            .id;
        stats.channel_message_counts.get(&id).copied().unwrap_or(0)
    };
    let scenes = count("/vigil/scene_input");
    assert!(scenes >= 100, "{scenes} scenes");
    // The recorder's own counts say where a loss was (its queue, its pool, or before it).
    let rec = read(&file).unwrap();
    let counts = &rec.metadata["vigil.recorder"];
    assert_eq!(count("/vigil/active"), scenes, "{counts:?}");
    assert_eq!(count("/scene"), scenes, "{counts:?}");
    // The lanes are drawn when they change, not every tick.
    assert!((1..scenes).contains(&count("/scene/lanes")));
    assert!(count("/vigil/plan") >= 1);

    // Metadata: the model's hash as `sha256sum` computes it.
    assert!(rec.truncated.is_none());
    let run = &rec.metadata["vigil.run"];
    let model = root().join("config/model/model.safetensors");
    let sum = Command::new("sha256sum").arg(&model).output().unwrap();
    let sum = String::from_utf8_lossy(&sum.stdout);
    assert_eq!(
        run["sha256 model.safetensors"],
        sum.split_whitespace().next().unwrap()
    );
    assert!(run["config"].contains("[scheduling]"), "{}", run["config"]);
    assert!(!rec.metadata["vigil.processes"]["planner"].is_empty());
    // A recording lockstep source waits for each tick to be taken: nothing lost.
    assert_eq!(counts["dropped /vigil/scene_input"], "0", "{counts:?}");
    assert_eq!(counts["written /vigil/scene_input"], scenes.to_string());

    let out = vigil().arg("replay").arg(&file).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.starts_with("identical"),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // Replanning twice as often changes what the vehicle receives: the replay must say where.
    let out = vigil()
        .args([
            "replay",
            "--current-config",
            "--set",
            "scheduling.t_plan=1.0",
        ])
        .arg(&file)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(7), "{stdout}");
    assert!(stdout.starts_with("differs: /vigil/"), "{stdout}");
}

#[test]
fn kill_9_of_the_recorder_leaves_a_file_readable_up_to_its_last_chunk() {
    let file = tmp("kill.mcap");
    let log = tmp("kill.log");
    let prefix = format!("t_rk{}", std::process::id());
    let (mut stack, client) = start_recorded(&prefix, &file, &log);
    let mut world = World::new(10.0, vec![]);
    drive_recorded(&client, &mut world, 30, true);
    // Past one flush interval (1 s): those 30 ticks are in closed chunks.
    std::thread::sleep(Duration::from_millis(1500));
    let pid = recorder_pid(stack.pid().unwrap());
    // SAFETY: a process of this test's stack.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    // The stack drives on without its recorder.
    let after = drive(&client, &mut world, 10);
    assert!(
        after.iter().all(|&s| s == TrajectorySource::Plan as u8),
        "{after:?}"
    );

    let rec = read(&file).expect("readable");
    let seqs: Vec<u64> = rec.of(Topic::Scene).map(|m| m.header.seq).collect();
    assert!(seqs.len() >= 30, "{} scenes", seqs.len());
    assert_eq!(seqs[..30], (0..30).collect::<Vec<u64>>()[..]);
    assert!(rec.of(Topic::Active).count() >= 30);
    // Killed mid-file: no summary, so the format's own summary reader finds none.
    let bytes = std::fs::read(&file).unwrap();
    assert!(!matches!(mcap::Summary::read(&bytes), Ok(Some(_))));
    assert!(stack.stop(Duration::from_secs(10)).unwrap().success());
}

#[test]
fn kill_9_of_the_stack_leaves_a_finished_file() {
    let file = tmp("stack.mcap");
    let log = tmp("stack.log");
    let prefix = format!("t_rs{}", std::process::id());
    let (mut stack, client) = start_recorded(&prefix, &file, &log);
    let mut world = World::new(10.0, vec![]);
    drive_recorded(&client, &mut world, 20, true);
    let sup = stack.pid().unwrap();
    let pid = recorder_pid(sup);
    // SAFETY: this test's own child.
    unsafe { libc::kill(sup as i32, libc::SIGKILL) };
    // The recorder is told (SIGTERM on its parent's death) and finishes the file.
    let until = Instant::now() + Duration::from_secs(10);
    while !gone(pid) && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(gone(pid), "the recorder outlived its stack");
    let rec = read(&file).expect("readable");
    assert!(rec.truncated.is_none(), "{:?}", rec.truncated);
    assert!(rec.of(Topic::Scene).count() >= 20);
    let bytes = std::fs::read(&file).unwrap();
    assert!(matches!(mcap::Summary::read(&bytes), Ok(Some(_))));
    let _ = stack.stop(Duration::from_secs(1));
}

#[test]
fn a_full_disk_stops_the_recording_not_the_stack() {
    let log = tmp("full.log");
    let prefix = format!("t_rf{}", std::process::id());
    let (mut stack, client) = start_recorded(&prefix, Path::new("/dev/full"), &log);
    let mut world = World::new(10.0, vec![]);
    let sources = drive(&client, &mut world, 40);
    assert!(
        sources.iter().all(|&s| s == TrajectorySource::Plan as u8),
        "{sources:?}"
    );
    assert!(stack.stop(Duration::from_secs(10)).unwrap().success());
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.contains("the disk is full"), "{text}");
}

#[test]
fn a_disk_that_fills_up_mid_run_stops_the_recording_and_keeps_what_was_written() {
    use std::os::unix::process::CommandExt;
    let file = tmp("fill.mcap");
    let prefix = format!("t_rm{}", std::process::id());
    let (mut stack, client) = support::start(&prefix, &[]);
    // A standalone recorder whose file may not grow past 256 kB (the kernel refuses the write
    // beyond, as a full disk does; SIGXFSZ ignored so the write fails instead of killing it).
    let mut rec = vigil();
    rec.args([
        "record",
        "--set",
        &format!("ipc.prefix={prefix}"),
        "--flush-ms",
        "100",
    ])
    .arg(&file)
    .stderr(std::process::Stdio::piped());
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        rec.pre_exec(|| {
            let lim = libc::rlimit {
                rlim_cur: 256 << 10,
                rlim_max: 256 << 10,
            };
            libc::setrlimit(libc::RLIMIT_FSIZE, &lim);
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
    let mut rec = spawn_recorder(&mut rec);
    let mut world = World::new(10.0, vec![]);
    let until = Instant::now() + Duration::from_secs(60);
    let mut ticks = 0;
    let status = loop {
        let s = drive(&client, &mut world, 10);
        assert!(
            s.iter().all(|&s| s == TrajectorySource::Plan as u8),
            "{s:?}"
        );
        ticks += 10;
        // Real time, so the recorder's flushes happen between ticks.
        std::thread::sleep(Duration::from_millis(100));
        if let Some(st) = rec.try_wait().unwrap() {
            break st;
        }
        assert!(Instant::now() < until, "the recorder never hit the limit");
    };
    assert!(!status.success());
    let mut err = String::new();
    use std::io::Read;
    rec.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    assert!(err.contains("the disk is full"), "{err}");
    // The stack drives on.
    let after = drive(&client, &mut world, 10);
    assert!(after.iter().all(|&s| s == TrajectorySource::Plan as u8));
    let r = read(&file).expect("what was written is readable");
    let scenes = r.of(Topic::Scene).count();
    assert!(scenes >= 5 && scenes < ticks, "{scenes} of {ticks}");
    assert!(stack.stop(Duration::from_secs(10)).unwrap().success());
}

#[test]
fn the_live_view_serves_the_foxglove_channels_over_websocket() {
    use foxglove::Decode;
    use tungstenite::Message as Ws;
    use tungstenite::client::IntoClientRequest;
    // A port that was free a moment ago.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let prefix = format!("t_rl{}", std::process::id());
    let (mut stack, client) = support::builder(&prefix, &[])
        .foxglove(port)
        .spawn_ready("test_source")
        .expect("stack ready");

    let mut req = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::connect(req).expect("the live view accepts a client");
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    }
    // The server advertises its channels; subscribe to the scene.
    let until = Instant::now() + Duration::from_secs(10);
    let scene_channel = loop {
        assert!(Instant::now() < until, "no advertisement of /scene");
        if let Ws::Text(t) = ws.read().unwrap() {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise"
                && let Some(c) = v["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|c| c["topic"] == "/scene")
            {
                assert_eq!(c["schemaName"], "foxglove.SceneUpdate");
                assert_eq!(c["encoding"], "protobuf");
                break c["id"].as_u64().unwrap();
            }
        }
    };
    let sub = serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": scene_channel}]});
    ws.send(Ws::Text(sub.to_string().into())).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut world = World::new(10.0, vec![]);
    drive(&client, &mut world, 10);
    // A message-data frame: opcode 1, the subscription id, a timestamp, the protobuf payload.
    let update = loop {
        assert!(
            Instant::now() < until + Duration::from_secs(10),
            "no scene message"
        );
        if let Ws::Binary(b) = ws.read().unwrap()
            && b[0] == 1
        {
            assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 7);
            break foxglove::messages::SceneUpdate::decode(&b[13..]).expect("a SceneUpdate");
        }
    };
    let ids: Vec<&str> = update.entities.iter().map(|e| e.id.as_str()).collect();
    assert!(ids.contains(&"ego"), "{ids:?}");
    assert!(stack.stop(Duration::from_secs(10)).unwrap().success());
}

#[test]
fn the_ring_keeps_the_last_seconds_and_the_window_around_a_fallback() {
    let dir = tmp("ring");
    std::fs::create_dir_all(&dir).unwrap();
    let base = dir.join("ring.mcap");
    let prefix = format!("t_rr{}", std::process::id());
    let (mut stack, client) = support::start(&prefix, &[]);
    let mut rec = spawn_recorder(
        vigil()
            .args(["record", "--set", &format!("ipc.prefix={prefix}")])
            .args([
                "--ring-seconds",
                "1",
                "--segment-seconds",
                "0.5",
                "--flush-ms",
                "100",
            ])
            .arg(&base),
    );
    let mut world = World::new(10.0, vec![]);
    let real_time = |client: &StackClient, world: &mut World, n: usize| {
        for _ in 0..n {
            drive(client, world, 1);
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    real_time(&client, &mut world, 20);
    // The source falls silent: the supervisor stops the vehicle on its own clock (a fallback).
    std::thread::sleep(Duration::from_millis(1200));
    real_time(&client, &mut world, 35);
    // SAFETY: our own child.
    unsafe { libc::kill(rec.id() as i32, libc::SIGINT) };
    assert!(rec.wait().unwrap().success());
    assert!(stack.stop(Duration::from_secs(10)).unwrap().success());

    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let frozen: Vec<&String> = names.iter().filter(|n| n.contains(".frozen.")).collect();
    let plain = names.len() - frozen.len();
    // ~11 segments were written; the first ones are gone, the last second is there.
    assert!(!names.contains(&"ring.0.mcap".to_string()), "{names:?}");
    assert!((2..=4).contains(&plain), "{names:?}");
    // The window: the segment before the first fallback tick, those it lasted through (the
    // silence spans two or three), the one after.
    assert!((3..=6).contains(&frozen.len()), "{names:?}");
    let fell_back = frozen.iter().any(|n| {
        read(&dir.join(n.as_str()))
            .unwrap()
            .of(Topic::Active)
            .any(|m| {
                m.get::<vigil_interfaces::ActiveTrajectory>().events
                    & vigil_interfaces::events::FALLBACK
                    != 0
            })
    });
    assert!(fell_back, "no fallback in the frozen segments {frozen:?}");
}
