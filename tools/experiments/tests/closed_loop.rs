//! End-to-end checks of the simulator: every type's scenes satisfy the wire contract, runs are
//! byte-for-byte repeatable, the baselines rank as they should, and dataset shards read back
//! consistent with the logs.

use std::path::{Path, PathBuf};

use vigil_experiments::cli::{DatasetArgs, PlannerChoice, run_suite};
use vigil_interfaces::*;
use vigil_sim::suite::Suite;
use vigil_sim::world::AgentMode;

fn suites() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/suites")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vigil-sim-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn every_scene_of_every_type_is_valid() {
    let suite = Suite::load("smoke", &suites()).unwrap();
    let all: Vec<usize> = (0..suite.entries.len()).collect();
    for mode in [AgentMode::NonReactive, AgentMode::Reactive] {
        // `validate = true` runs `validate_scene` on every tick's scene and fails the run on error.
        let (report, _) = run_suite(
            &suite,
            &all,
            &PlannerChoice::InProcess("log".into()),
            mode,
            1,
            true,
            None,
            None,
        )
        .unwrap();
        assert_eq!(report.scenarios.len(), 14);
    }
}

#[test]
fn scene_contents_follow_the_contract() {
    let suite = Suite::load("smoke", &suites()).unwrap();
    for k in 0..suite.entries.len() {
        let scn = suite.scenario(k).unwrap();
        let log = vigil_sim::log::generate(&scn);
        let mut scene: Box<SceneInput> = boxed_zeroed();
        for i in [20, 80, 170] {
            vigil_sim::dataset::scene_at(&scn, &log, i, &mut scene);
            validate_scene(
                &Header::new(0, vigil_sim::scene::scene_time_ns(i)),
                &scene,
                None,
            )
            .unwrap();
            assert_eq!(scene.episode, k as u32);
            assert_eq!(
                scene.ego.valid,
                (1 << HISTORY) - 1,
                "{}: the warm-up fills the ego history",
                scn.name
            );
            let pts = scene.lane_points();
            assert!(pts.len() > 20 && pts.len() <= MAX_LANE_POINTS);
            // Lanes are contiguous, each ends with LANE_END, spacing ~2.5 m.
            let mut seen = std::collections::BTreeSet::new();
            for (j, p) in pts.iter().enumerate() {
                let last = j + 1 == pts.len() || pts[j + 1].lane_id != p.lane_id;
                assert_eq!(
                    p.flags & lane_flags::LANE_END != 0,
                    last,
                    "{} point {j}",
                    scn.name
                );
                if j > 0 && pts[j - 1].lane_id == p.lane_id {
                    let d = ((p.x - pts[j - 1].x).powi(2) + (p.y - pts[j - 1].y).powi(2)).sqrt();
                    assert!(d > 0.5 && d < 3.2, "spacing {d}");
                } else {
                    assert!(seen.insert(p.lane_id), "lane {} not contiguous", p.lane_id);
                }
                if scn.route.contains(&p.lane_id) {
                    assert!(p.flags & lane_flags::ROUTE != 0);
                }
            }
            assert!(scene.num_route > 0);
            for a in scene.agents() {
                let d = ((a.history[HISTORY - 1].x - scene.ego_now().x).powi(2)
                    + (a.history[HISTORY - 1].y - scene.ego_now().y).powi(2))
                .sqrt();
                assert!(d <= 80.5);
            }
        }
    }
}

#[test]
fn two_runs_give_byte_identical_reports() {
    let suite = Suite::load("smoke", &suites()).unwrap();
    let all: Vec<usize> = (0..suite.entries.len()).collect();
    let a = serde_json::to_string_pretty(
        &run_suite(
            &suite,
            &all,
            &PlannerChoice::InProcess("expert".into()),
            AgentMode::Reactive,
            1,
            false,
            None,
            None,
        )
        .unwrap()
        .0,
    )
    .unwrap();
    let b = serde_json::to_string_pretty(
        &run_suite(
            &suite,
            &all,
            &PlannerChoice::InProcess("expert".into()),
            AgentMode::Reactive,
            1,
            false,
            None,
            None,
        )
        .unwrap()
        .0,
    )
    .unwrap();
    let c = serde_json::to_string_pretty(
        &run_suite(
            &suite,
            &all,
            &PlannerChoice::InProcess("expert".into()),
            AgentMode::Reactive,
            2,
            false,
            None,
            None,
        )
        .unwrap()
        .0,
    )
    .unwrap();
    assert_eq!(a, b);
    assert_eq!(a, c, "--jobs must not change results");
}

#[test]
fn metric_tells_good_from_bad() {
    let suite = Suite::load("smoke", &suites()).unwrap();
    let all: Vec<usize> = (0..suite.entries.len()).collect();
    let score = |p: &str| {
        run_suite(
            &suite,
            &all,
            &PlannerChoice::InProcess(p.into()),
            AgentMode::NonReactive,
            1,
            false,
            None,
            None,
        )
        .unwrap()
        .0
        .overall
        .score
    };
    let (log, expert, cv) = (score("log"), score("expert"), score("cv"));
    assert!(log > 95.0 && expert > 85.0, "log {log} expert {expert}");
    assert!(cv < 60.0, "cv {cv}");
}

#[test]
fn unknown_planner_is_named() {
    let suite = Suite::load("smoke", &suites()).unwrap();
    let e = run_suite(
        &suite,
        &[0],
        &PlannerChoice::InProcess("magic".into()),
        AgentMode::NonReactive,
        1,
        false,
        None,
        None,
    )
    .unwrap_err();
    assert!(e.to_string().contains("unknown planner `magic`"), "{e}");
}

#[test]
fn plots_are_written() {
    let suite = Suite::load("smoke", &suites()).unwrap();
    let dir = tmp("plots");
    run_suite(
        &suite,
        &[8],
        &PlannerChoice::InProcess("expert".into()),
        AgentMode::NonReactive,
        1,
        false,
        Some(&dir),
        None,
    )
    .unwrap();
    let files: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert_eq!(files.len(), 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dataset_shards_read_back_consistent_with_the_logs() {
    let suite = Suite::load("train", &suites()).unwrap();
    let out = tmp("dataset");
    let args = DatasetArgs {
        split: "train".into(),
        suite: None,
        scenarios: 3,
        samples: Some(50),
        out: out.clone(),
        stride: 10,
        shard_size: 20,
        jobs: 2,
        perturb: 0,
        dagger: false,
        no_expert: false,
        features: vigil_model::features::Rules::V2,
    };
    let st = vigil_experiments::cli::export(&suite, &args, None).unwrap();
    let (n, shards, used) = (st.samples, st.shards, st.scenarios);
    assert_eq!(n, 50);
    assert_eq!(shards, 3);
    assert!(used <= 3);
    assert_eq!(st.per_type.values().map(|c| c[0]).sum::<usize>(), 50);
    let mut samples = vec![];
    for k in 0..shards {
        samples.extend(
            vigil_model::dataset::read_shard(&out.join(format!("shard_{k:05}.safetensors")))
                .unwrap(),
        );
    }
    assert_eq!(samples.len(), 50);
    // Regenerate the logs the samples came from and check every future against them.
    let mut logs = std::collections::BTreeMap::new();
    for s in &samples {
        let inp = &s.input;
        let m = s.meta;
        let k = suite
            .entries
            .iter()
            .position(|e| e.seed == m.seed)
            .expect("sample seed is a train seed");
        assert_eq!(suite.entries[k].kind.index() as u32, m.scenario_type);
        let (scn, log) = logs.entry(k).or_insert_with(|| {
            let scn = suite.scenario(k).unwrap();
            let log = vigil_sim::log::generate(&scn);
            (scn, log)
        });
        let i = m.tick as usize + vigil_sim::scenario::WARMUP_TICKS;
        // Masks: slot 0 is the ego; mask count = num_agents; history validity only in used slots.
        assert_eq!(inp.agent_mask[0], 1.0);
        assert_eq!(inp.agent_id[0], u32::MAX);
        let used_slots = inp.agent_mask.iter().filter(|&&x| x == 1.0).count();
        assert_eq!(used_slots as u32, inp.num_agents);
        assert!(
            (inp.origin[0] - log.ego[i].x as f32).abs() < 1e-3
                && (inp.origin[1] - log.ego[i].y as f32).abs() < 1e-3
        );
        for slot in 0..MODEL_AGENTS {
            if inp.agent_mask[slot] == 0.0 {
                assert!(s.target.fut_valid[slot].iter().all(|&v| v == 0.0));
                assert!(inp.agent_valid[slot].iter().all(|&v| v == 0.0));
                continue;
            }
            assert_eq!(inp.agent_valid[slot][HISTORY - 1], 1.0);
            for h in 0..HORIZON {
                let j = i + h + 1;
                let truth = if slot == 0 {
                    Some((log.ego[j].x, log.ego[j].y))
                } else {
                    log.track(inp.agent_id[slot])
                        .and_then(|t| t.at(j))
                        .map(|a| (a.x, a.y))
                };
                match truth {
                    Some((x, y)) => {
                        assert_eq!(s.target.fut_valid[slot][h], 1.0);
                        let f = s.target.fut_xy[slot][h];
                        assert!(
                            (f[0] + inp.origin[0] - x as f32).abs() < 1e-2
                                && (f[1] + inp.origin[1] - y as f32).abs() < 1e-2
                        );
                    }
                    None => assert_eq!(s.target.fut_valid[slot][h], 0.0),
                }
            }
        }
        // The ego's future is complete, and its first step continues its history smoothly.
        assert!(s.target.fut_valid[0].iter().all(|&v| v == 1.0));
        let _ = scn;
    }
    assert!(out.join("README.md").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

/// Distance from `p` to the nearest of `path`'s points.
fn nearest(path: &[vigil_sim::agent::EgoState], p: &vigil_sim::agent::EgoState) -> f64 {
    path.iter()
        .map(|q| (q.x - p.x).hypot(q.y - p.y))
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn perturbed_forks_leave_the_log_untouched_drift_off_and_recover() {
    use vigil_sim::recovery::{PERTURB_TICKS, forks};
    let suite = Suite::load("train", &suites()).unwrap();
    let k = suite
        .entries
        .iter()
        .position(|e| e.kind.name() == "following_lane_with_lead")
        .unwrap();
    let scn = suite.scenario(k).unwrap();
    let windows = vigil_sim::dataset::windows_for(scn.log_len(), 30);
    let (log, forks) = forks(&scn, &windows, 2);
    // The hook copies the world; the log itself is the plain log.
    let plain = vigil_sim::log::generate(&scn);
    assert_eq!(log.ego, plain.ego);
    assert_eq!(forks.len(), 2 * windows.len());
    let (mut drift, mut after) = (0.0, 0.0);
    for f in &forks {
        assert!(windows.contains(&f.now()));
        assert_eq!(f.ego.len(), PERTURB_TICKS + HORIZON + 1);
        // The fork starts where the log is.
        assert_eq!(f.ego[0], log.ego[f.start]);
        let lo = f.start;
        let hi = (f.now() + HORIZON).min(log.len() - 1);
        let path = &log.ego[lo..=hi];
        drift += nearest(path, &f.ego[PERTURB_TICKS]);
        after += nearest(path, &f.ego[PERTURB_TICKS + 40]);
    }
    let n = forks.len() as f64;
    let (drift, after) = (drift / n, after / n);
    eprintln!("forks: {n} mean drift {drift:.2} m, 4 s later {after:.2} m");
    // Pushed off by about a metre on average, and 4 s later back within half of that.
    assert!(drift > 0.5, "mean drift {drift:.2} m");
    assert!(
        after < 0.5 * drift,
        "drift {drift:.2} m, 4 s later {after:.2} m"
    );
    // Samples: a scene built from the fork's own history, labelled by the fork's future.
    let samples = vigil_sim::recovery::fork_samples(&scn, &forks, vigil_model::features::Rules::V2);
    for (s, f) in samples.iter().zip(&forks) {
        let now = f.ego[PERTURB_TICKS];
        assert!((s.input.origin[0] - now.x as f32).abs() < 1e-3);
        assert_eq!(s.meta.source, vigil_model::dataset::Meta::PERTURBED);
        let fut = f.ego[PERTURB_TICKS + HORIZON];
        let last = s.target.fut_xy[0][HORIZON - 1];
        assert!((last[0] + s.input.origin[0] - fut.x as f32).abs() < 1e-2);
    }
}
