//! The real-scene suite's CI subset (`vigil commonroad --suite real-ci`: one or two scenes of
//! each source) end to end through the real binary and stack:
//!
//! - every scene is read and driven (0 errors);
//! - per source, the network's open-loop minADE lies at most [`STILL_SHARE`] of the way from
//!   constant velocity's to that of leaving every vehicle where it is, over the same (time, SV)
//!   pairs. A network that has learnt nothing, or a frame read wrongly, lands near standing
//!   still; the traffic must move for the comparison to mean anything (still > 2 × cv);
//! - the solution files are valid for CommonRoad's own tools: `peer/check.py` reads them with
//!   commonroad-io's solution reader and runs the drivability checker's KS feasibility test
//!   (Python from `VIGIL_COMMONROAD_PYTHON`; required when `CI` is set, skipped otherwise);
//! - scoring the solution files (`--score`) gives back the closed loop's goal results, and its
//!   collisions where the file's step is the tick.
//!
//! The binary is found as `tests/common` says.

mod common;

use std::path::PathBuf;
use std::process::{Command, Output};

use common::*;
use serde_json::Value;
use vigil_commonroad::suite::Suite;

/// The network may be worse than constant velocity on a source, but must be nearer to it than
/// to a predictor that leaves every vehicle where it is: its pooled minADE at most
/// `cv + STILL_SHARE · (still − cv)`. Random weights, which barely move the vehicles, fail it.
const STILL_SHARE: f64 = 0.5;

fn ok(out: &Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "exit {}\nstdout:\n{stdout}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

fn python() -> Option<PathBuf> {
    match std::env::var_os("VIGIL_COMMONROAD_PYTHON") {
        Some(p) => Some(PathBuf::from(p)),
        None if std::env::var_os("CI").is_some() => panic!(
            "CI is set but VIGIL_COMMONROAD_PYTHON is not: .ci/run installs CommonRoad's Python tools and sets it"
        ),
        None => None,
    }
}

#[test]
fn real_ci_subset_drives_predicts_and_writes_valid_solutions() {
    let dir = scratch("ci");
    let (json, sol) = (dir.join("r.json"), dir.join("sol"));
    let out = commonroad(&[
        "--suite",
        "real-ci",
        "--json",
        json.to_str().unwrap(),
        "--solutions",
        sol.to_str().unwrap(),
    ]);
    let stdout = ok(&out);
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let suite = Suite::load(&root().join("tools/commonroad/suite"), "real-ci").unwrap();
    assert!(suite.scenes.len() >= 4, "{:?}", suite.scenes);
    assert_eq!(v["summary"]["scenes"], suite.scenes.len());
    assert_eq!(v["summary"]["errors"], 0, "{stdout}");

    // Per source: nearer to constant velocity than to standing still.
    for src in v["sources"].as_array().unwrap() {
        let name = src["source"].as_str().unwrap();
        let p = &src["prediction"];
        if p["pairs"].as_u64() == Some(0) {
            continue;
        }
        let (ade, cv) = (
            p["min_ade_m"].as_f64().unwrap(),
            p["cv_ade_m"].as_f64().unwrap(),
        );
        let still = p["still_ade_m"].as_f64().unwrap();
        // The traffic moves: standing still is far worse than constant velocity…
        assert!(
            still > 2.0 * cv,
            "{name}: standing still {still:.2} m, constant velocity {cv:.2} m"
        );
        // …and the network must cover at least half of the way from the one to the other.
        let bound = cv + STILL_SHARE * (still - cv);
        eprintln!(
            "{name}: minADE {ade:.2}  cv {cv:.2}  standing still {still:.2}  bound {bound:.2}"
        );
        assert!(
            ade <= bound,
            "{name}: network minADE {ade:.2} m, constant velocity {cv:.2} m, standing still {still:.2} m: above {bound:.2} m (frame or reading broken?)\n{stdout}"
        );
    }

    // Scoring the written solutions gives back the closed loop's results.
    let scored = ok(&commonroad(&[
        "--suite",
        "real-ci",
        "--score",
        &format!("vigil={}", sol.display()),
    ]));
    let files = v["files"].as_array().unwrap();
    let goals = files
        .iter()
        .filter(|f| f["report"]["goal_reached"].as_bool() == Some(true))
        .count();
    let line = scored.lines().last().unwrap();
    assert!(
        line.contains(&format!("goal_reached: {goals} ")) && line.contains("errors: 0"),
        "{line}\n{scored}"
    );
    for f in files {
        let r = &f["report"];
        let id = r["benchmark_id"].as_str().unwrap();
        let row = scored
            .lines()
            .find(|l| l.starts_with(&format!("{id} ")) || l.contains(id))
            .unwrap_or_else(|| panic!("no score row for {id}:\n{scored}"));
        if (r["time_step_s"].as_f64().unwrap() - 0.1).abs() < 1e-9 {
            let coll = match (r["collision"].as_bool(), r["at_fault_collision"].as_bool()) {
                (Some(false), _) => "no",
                (_, Some(true)) => "FAULT",
                _ => "yes",
            };
            // `| vigil <goal> <coll> <offroad> <comfy> <wall_s>`
            let cols: Vec<&str> = row
                .split_once("| vigil")
                .map(|(_, r)| r.split_whitespace().collect())
                .unwrap_or_default();
            assert_eq!(
                cols.get(1),
                Some(&coll),
                "{id}: closed loop {coll}, scored {row}"
            );
        }
    }

    // CommonRoad's own tools accept them.
    let Some(py) = python() else {
        eprintln!("VIGIL_COMMONROAD_PYTHON not set: the official feasibility check is skipped");
        let _ = std::fs::remove_dir_all(&dir);
        return;
    };
    let check = Command::new(py)
        .arg(root().join("tools/commonroad/peer/check.py"))
        .arg(&sol)
        .args(suite.scenes.iter().map(|s| &s.path))
        .output()
        .expect("running check.py");
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success(),
        "check.py: {}\n{text}\n{}",
        check.status,
        String::from_utf8_lossy(&check.stderr)
    );
    assert!(
        text.contains(&format!("feasible: {}", suite.scenes.len())),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
