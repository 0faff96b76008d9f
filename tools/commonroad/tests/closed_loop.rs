//! `vigil commonroad` end to end: the real binary, starting a real stack (`vigil run` with
//! encoder, planner and monitor processes) per file, on the two shipped NGSIM scenes.
//! (The binary is found as `tests/common` says.)

mod common;

use common::*;
use serde_json::Value;

const US101: &str = "tools/commonroad/tests/data/USA_US101-4_1_T-1.xml";
const PEACH: &str = "tools/commonroad/tests/data/USA_Peach-4_8_T-1.xml";

/// The five counts of the last line, which must be the whole last line of stdout.
fn last_line(stdout: &str) -> [usize; 5] {
    let last = stdout.lines().last().unwrap_or_default();
    assert!(stdout.ends_with('\n'), "stdout ends mid-line: {stdout:?}");
    let words: Vec<&str> = last.split("  ").collect();
    let keys = ["scenes", "errors", "collisions", "offroad", "goal_reached"];
    assert_eq!(words.len(), 5, "last line {last:?}");
    let mut n = [0; 5];
    for (k, (w, key)) in words.iter().zip(keys).enumerate() {
        let (name, value) = w
            .split_once(": ")
            .unwrap_or_else(|| panic!("last line {last:?}: `{w}`"));
        assert_eq!(name, key, "last line {last:?}");
        n[k] = value
            .parse()
            .unwrap_or_else(|_| panic!("last line {last:?}: `{value}` is not a count"));
    }
    assert_eq!(
        last,
        format!(
            "scenes: {}  errors: {}  collisions: {}  offroad: {}  goal_reached: {}",
            n[0], n[1], n[2], n[3], n[4]
        )
    );
    n
}

fn num(v: &Value, path: &str) -> f64 {
    let mut x = v;
    for k in path.split('.') {
        x = &x[k];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path} is not a number: {x}"))
}

/// The measurements of one file are within what the scene allows.
fn check_sane(r: &Value, max_ticks: f64) {
    let ticks = num(r, "ticks");
    assert!((2.0..=max_ticks).contains(&ticks), "ticks {ticks}");
    assert_eq!(
        num(r, "stack.ticks"),
        ticks - 1.0,
        "the stack answered every tick but the last state's"
    );
    let stop = r["stop"].as_str().unwrap();
    assert!(
        ["goal_reached", "goal_time_over", "recording_ended"].contains(&stop),
        "{stop}"
    );
    assert_eq!(r["goal_reached"].as_bool(), Some(stop == "goal_reached"));
    // At most the speed limit of a city street / a jammed freeway over the run.
    let travelled = num(r, "progress.travelled_m");
    assert!(
        (0.0..=30.0 * ticks * 0.1).contains(&travelled),
        "travelled {travelled}"
    );
    let along = num(r, "progress.along_route_m");
    assert!(
        along <= travelled + 1.0 && along > -5.0,
        "along {along} travelled {travelled}"
    );
    assert!(num(r, "progress.route_to_goal_m") > 0.0);
    assert!(num(r, "offroad.max_m") >= 0.0);
    for k in [
        "max_abs_accel",
        "comfort.max_abs_jerk",
        "comfort.max_abs_yaw_rate",
    ] {
        let v = num(r, k);
        assert!(v.is_finite() && (0.0..50.0).contains(&v), "{k} = {v}");
    }
    if let Some(t) = r["min_ttc_s"].as_f64() {
        assert!((0.0..=3.0).contains(&t), "min TTC {t}");
    }
    assert_eq!(
        r["collision"].as_bool(),
        Some(!r["collisions"].as_array().unwrap().is_empty())
    );
    // Open-loop prediction error: every second, every SV with at least 1 s of recorded future.
    assert!(num(r, "prediction.samples") >= 1.0);
    assert!(num(r, "prediction.pairs") >= 1.0);
    let (ade, fde) = (
        num(r, "prediction.min_ade_m"),
        num(r, "prediction.min_fde_m"),
    );
    assert!(
        ade > 0.0 && ade < 30.0 && fde >= ade * 0.5 && fde < 80.0,
        "minADE {ade} minFDE {fde}"
    );
    let h = num(r, "prediction.mean_horizon_s");
    assert!((1.0..=8.0).contains(&h), "horizon {h}");
    // The in-process network agrees with the stack's own plans on the same scenes.
    assert!(num(r, "stack_check.plans") >= 1.0);
    assert_eq!(num(r, "stack_check.missing"), 0.0);
    assert!(
        num(r, "stack_check.max_deviation_m") < 1e-3,
        "{}",
        r["stack_check"]
    );
    let traj = r["trajectory"].as_array().unwrap();
    assert_eq!(traj.len() as f64, ticks);
}

#[test]
fn peach_runs_closed_loop_and_ends_with_the_summary_line() {
    let dir = scratch("peach");
    let json = dir.join("peach.json");
    let out = commonroad(&["--json", json.to_str().unwrap(), PEACH]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "exit {}\nstdout:\n{stdout}\nstderr:\n{stderr}",
        out.status
    );
    let [scenes, errors, collisions, offroad, goal] = last_line(&stdout);
    assert_eq!((scenes, errors), (1, 0), "{stdout}");
    assert!(
        stdout.lines().any(|l| l.starts_with("USA_Peach-4_8_T-1 ")),
        "no table row:\n{stdout}"
    );

    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let f = &v["files"][0];
    assert!(f["error"].is_null(), "{}", f["error"]);
    let r = &f["report"];
    assert_eq!(r["benchmark_id"], "USA_Peach-4_8_T-1");
    assert_eq!(r["planning_problem"], 603);
    // The goal is "at step 52": the run cannot go past it.
    check_sane(r, 53.0);
    assert_eq!(r["collision"].as_bool(), Some(collisions == 1));
    assert_eq!(r["offroad"]["offroad"].as_bool(), Some(offroad == 1));
    assert_eq!(r["goal_reached"].as_bool(), Some(goal == 1));
    assert_eq!(v["summary"]["scenes"], 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_malformed_file_is_named_and_the_other_files_still_run() {
    // The Peach file cut off halfway: well-formed up to a point, then the text ends.
    let text = std::fs::read_to_string(root().join(PEACH)).unwrap();
    let dir = scratch("mixed");
    let bad = dir.join("truncated.xml");
    std::fs::write(&bad, &text[..text.len() / 2]).unwrap();
    let missing = dir.join("does-not-exist.xml");
    let json = dir.join("mixed.json");
    let (bad_s, missing_s) = (bad.to_str().unwrap(), missing.to_str().unwrap());
    let out = commonroad(&["--json", json.to_str().unwrap(), bad_s, US101, missing_s]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "a run with a bad file must fail\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );
    let [scenes, errors, ..] = last_line(&stdout);
    assert_eq!((scenes, errors), (3, 2), "{stdout}");

    // Each bad file is named, with what is wrong with it, on stderr and in its table row.
    let bad_err = stderr
        .lines()
        .find(|l| l.contains(bad_s))
        .unwrap_or_else(|| panic!("{bad_s} not named:\n{stderr}"));
    assert!(
        bad_err.contains("line"),
        "the error says where the text ends: {bad_err}"
    );
    let missing_err = stderr
        .lines()
        .find(|l| l.contains(missing_s))
        .unwrap_or_else(|| panic!("{missing_s} not named:\n{stderr}"));
    assert!(
        missing_err.to_lowercase().contains("no such file"),
        "{missing_err}"
    );
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with(bad_s) && l.contains("error:")),
        "{stdout}"
    );
    assert!(
        stderr.contains("2 of 3 file(s) could not be run"),
        "{stderr}"
    );

    // The good file between them ran in full.
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let files = v["files"].as_array().unwrap();
    assert_eq!(files.len(), 3);
    assert!(files[0]["error"].as_str().unwrap().contains(bad_s));
    assert!(files[0]["report"].is_null());
    assert!(files[1]["error"].is_null(), "{}", files[1]["error"]);
    assert_eq!(files[1]["report"]["benchmark_id"], "USA_US101-4_1_T-1");
    // Goal time ends at step 100, so does the recording.
    check_sane(&files[1]["report"], 101.0);
    assert!(files[2]["error"].as_str().unwrap().contains(missing_s));
    assert_eq!(v["summary"]["errors"], 2);
    let _ = std::fs::remove_dir_all(&dir);
}
