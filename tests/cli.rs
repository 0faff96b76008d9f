//! The `vigil` binary's command line: subcommands listed, config errors named, and the
//! documented exit codes (`vigil --help`, README "Exit codes") for each kind of failure.

use std::process::Command;

/// The exit codes of `tools/cli/src/exit.rs`, written out again here: the test holds the
/// binary to the documented numbers.
const USAGE: i32 = 2;
const CONFIG: i32 = 3;
const IPC: i32 = 4;
const MODEL: i32 = 5;
const WORKER_GIVEN_UP: i32 = 6;

fn vigil() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vigil"));
    c.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
    c.env_remove("RUST_LOG").env_remove("VIGIL_IPC_PREFIX");
    c
}

fn tmp_config(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("vigil_cli_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn help_lists_every_subcommand() {
    let out = vigil().arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for sub in [
        "run",
        "encoder",
        "planner",
        "monitor",
        "sim",
        "dataset",
        "train",
        "bench",
        "fault",
        "ablation",
        "commonroad",
    ] {
        assert!(
            text.lines().any(|l| l.trim_start().starts_with(sub)),
            "--help lacks {sub}:\n{text}"
        );
        let out = vigil().args([sub, "--help"]).output().unwrap();
        assert!(out.status.success(), "{sub} --help failed");
    }
}

#[test]
fn unknown_key_exits_nonzero_naming_it() {
    let cfg = tmp_config(
        "unknown.toml",
        "[scheduling]\nmode = \"adaptive\"\nt_plna = 2.0\n",
    );
    let out = vigil()
        .arg("run")
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(CONFIG));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("scheduling.t_plna"), "{err}");
}

#[test]
fn out_of_range_value_exits_nonzero_naming_it() {
    let cfg = tmp_config("range.toml", "[scheduling]\nt_safe = 0.1\nt_plan = 0.35\n");
    let out = vigil()
        .arg("run")
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("scheduling.t_plan"), "{err}");

    let out = vigil()
        .args(["run", "--set", "planner.tau0=-3"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("planner.tau0"));
}

#[test]
fn missing_config_file_is_named() {
    let out = vigil()
        .args(["run", "--config", "/nonexistent/vigil.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(CONFIG));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/vigil.toml"));
}

#[test]
fn usage_errors_exit_with_clap_status() {
    let out = vigil().arg("--no-such-flag").output().unwrap();
    assert_eq!(out.status.code(), Some(USAGE));
    let out = vigil().args(["sim", "--jobs", "many"]).output().unwrap();
    assert_eq!(out.status.code(), Some(USAGE));
}

#[test]
fn a_missing_model_exits_with_the_model_code() {
    for worker in ["encoder", "planner", "monitor"] {
        let out = vigil()
            .args([worker, "--set", "model.path=/nonexistent/model"])
            .args(["--set", "ipc.prefix=cli_model"])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(MODEL), "{worker}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("/nonexistent/model"), "{worker}: {err}");
    }
}

#[test]
fn a_service_of_another_kind_exits_with_the_ipc_code() {
    use iceoryx2::prelude::*;
    use vigil_interfaces::ipc::Ipc;
    // Someone else's service under the snapshot's name, with another payload type: the
    // encoder cannot open its publisher.
    let prefix = "cli_ipc";
    let ipc = Ipc::new(prefix).unwrap();
    let node = NodeBuilder::new()
        .config(ipc.config())
        .create::<ipc::Service>()
        .unwrap();
    let name = ipc.service_name::<vigil_interfaces::SceneSnapshot>();
    let _foreign = node
        .service_builder(&name.as_str().try_into().unwrap())
        .publish_subscribe::<u64>()
        .open_or_create()
        .unwrap();
    let out = vigil()
        .args(["encoder", "--set", &format!("ipc.prefix={prefix}")])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(IPC),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("snapshot"));
}

#[test]
fn a_supervisor_that_gave_up_a_worker_exits_with_its_code() {
    // Workers without a model exit at once; with a limit of one restart the supervisor gives
    // them up, keeps publishing stops, and reports it in its exit status when stopped.
    let mut child = vigil()
        .args(["run", "--set", "model.path=/nonexistent/model"])
        .args(["--set", "ipc.prefix=cli_givenup"])
        .args(["--set", "watchdog.restart_limit=1"])
        .args(["--set", "watchdog.restart_backoff_ms=10"])
        .args(["--set", "log.level=error"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(4));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the supervisor must keep running"
    );
    // SAFETY: signalling our own child, not yet reaped.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(WORKER_GIVEN_UP));
}

#[test]
fn a_second_stack_on_the_same_prefix_is_refused() {
    // The first stack owns the prefix's `active` and `plan_request` (one publisher each); a
    // second `vigil run` on it must not join silently (its workers would answer the first
    // stack's requests): it exits with the IPC code and says what is wrong, before spawning
    // any worker, and the first keeps running.
    let prefix = "cli_twice";
    let mut first = vigil()
        .args(["run", "--set", &format!("ipc.prefix={prefix}")])
        .args(["--set", "log.level=error"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(2));
    assert!(first.try_wait().unwrap().is_none(), "the first stack died");
    let out = vigil()
        .args(["run", "--set", &format!("ipc.prefix={prefix}")])
        .args(["--set", "log.level=error"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(IPC), "{err}");
    assert!(err.contains("another stack is running"), "{err}");
    assert!(first.try_wait().unwrap().is_none(), "the first stack died");
    // SAFETY: signalling our own child, not yet reaped.
    unsafe { libc::kill(first.id() as i32, libc::SIGINT) };
    assert!(first.wait().unwrap().success());
}

#[test]
fn the_stack_gives_byte_identical_reports_whatever_the_number_of_jobs() {
    // Scenarios go to whichever stack is free, so with 3 jobs each stack runs a different
    // sequence of episodes than the single stack of `--jobs 1`: nothing carried from one
    // episode to the next may change a result. The monitor's prediction errors are in the
    // report and are the most sensitive part (its first verdict of an episode once judged the
    // previous episode's trajectory).
    let dir = std::env::temp_dir().join(format!("vigil_cli_det_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |jobs: &str| {
        let path = dir.join(format!("jobs{jobs}.json"));
        let out = vigil()
            .args([
                "sim",
                "--suite",
                "val",
                "--types",
                "changing_lane,starting_left_turn",
            ])
            .args(["--limit", "12", "--jobs", jobs, "--report"])
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::fs::read_to_string(&path).unwrap()
    };
    let one = run("1");
    let three = run("3");
    assert_eq!(one.matches("\"monitor_ade_m\"").count(), 12, "{one}");
    if one != three {
        let line = one.lines().zip(three.lines()).position(|(a, b)| a != b);
        panic!("--jobs 1 and --jobs 3 differ from report line {line:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
