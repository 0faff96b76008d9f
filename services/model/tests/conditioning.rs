//! Open-loop conditioning check (CMP) on a constructed cut-in: a surrounding vehicle in the
//! adjacent lane, ahead of the ego, starting to move into the ego's lane. Its prediction with
//! the ego plan fixed *in its path* (the ego keeps its speed in its lane, into the gap the SV is
//! moving into) must differ measurably from the one with the plan fixed *away from it* (the ego
//! brakes and stays back). Uses the shipped checkpoint `config/model/`; skips with a message
//! when it is absent (random weights would say nothing about learnt behaviour). A second,
//! direction-aware test (`cut_in_sv_yields_when_the_ego_enters_its_path`, ignored by default:
//! it needs a checkpoint trained to yield) asserts the SV's most confident prediction moves
//! ≥ 0.5 m at 3 s and yields (less progress along its heading) when the ego enters its path.
//! `cargo test -p vigil-model --release --test conditioning -- --nocapture` prints the numbers;
//! `VIGIL_CONDITIONING_MODEL=dir` runs it on another model.

mod common;

use common::*;
use vigil_interfaces::*;
use vigil_model::{Decoded, Model, Workspace};

/// The cut-in: ego at 15 m/s in lane y = 0; the SV 15 m ahead in the left lane (y = 3.5) at
/// 13 m/s, drifting right at 1 m/s for the last second (yaw turned towards the ego lane).
fn cut_in(rules: vigil_model::features::Rules) -> Box<ModelInput> {
    let mut s = testing::valid_scene(10_000_000_000);
    let n = HISTORY;
    for k in 0..n {
        let back = (n - 1 - k) as f32 * DT;
        s.ego.history[k] = AgentState {
            x: -15.0 * back,
            y: 0.0,
            yaw: 0.0,
            vx: 15.0,
            vy: 0.0,
        };
    }
    s.num_agents = 1;
    let a = &mut s.agents[0];
    a.id = 7;
    a.kind = AgentKind::Vehicle as u8;
    a.length = 4.6;
    a.width = 1.9;
    a.valid = (1u32 << HISTORY) - 1;
    for k in 0..n {
        let back = (n - 1 - k) as f32 * DT;
        // Straight in its lane until 1 s ago, then 1 m/s to the right.
        let y = 3.2 - (1.0 - back).max(0.0) * 1.0;
        let vy: f32 = if back < 1.0 { -1.0 } else { 0.0 };
        a.history[k] = AgentState {
            x: 15.0 - 13.0 * back,
            y,
            yaw: vy.atan2(13.0),
            vx: 13.0,
            vy,
        };
    }
    vigil_model::features::build(&s, rules)
}

/// Mean over steps of the distance between two paths.
fn mean_disp(a: &[[f32; 2]; HORIZON], b: &[[f32; 2]; HORIZON]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(p, q)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
        .sum::<f32>()
        / HORIZON as f32
}

#[test]
fn cut_in_prediction_depends_on_the_ego_plan() {
    let dir =
        std::env::var_os("VIGIL_CONDITIONING_MODEL").map_or_else(config_model_dir, Into::into);
    if !dir.join("model.safetensors").exists() {
        println!(
            "SKIP: no trained checkpoint in {} (train one: see tools/train); conditioning check not run",
            dir.display()
        );
        return;
    }
    let model = Model::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let input = cut_in(model.features());
    let sv = (1..MODEL_AGENTS)
        .find(|&i| input.agent_id[i] == 7)
        .expect("the SV has a slot");
    assert!(input.aa_index[sv].contains(&0), "the SV sees the ego");

    let mut ws = Workspace::new(&model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    model.backbone(&input, &mut ws, &mut feats);
    // In its path: keep 15 m/s in the lane. Away: brake at 4 m/s² to a stop.
    let in_path = straight(15.0);
    let away: [[f32; 2]; HORIZON] = std::array::from_fn(|t| {
        let s = (t + 1) as f32 * DT;
        let stop = 15.0 / 4.0;
        let s = s.min(stop);
        [15.0 * s - 2.0 * s * s, 0.0]
    });
    let mut a = Decoded::boxed();
    let mut b = Decoded::boxed();
    model.decode_cmp(&input, &feats, &in_path, &mut ws, &mut a);
    model.decode_cmp(&input, &feats, &away, &mut ws, &mut b);

    let (ka, kb) = (a.best_mode(sv), b.best_mode(sv));
    let mut pa = [[0.0; 2]; HORIZON];
    let mut pb = [[0.0; 2]; HORIZON];
    a.scene_path(&input, sv, ka, &mut pa);
    b.scene_path(&input, sv, kb, &mut pb);
    let best = mean_disp(&pa, &pb);
    let all: f32 = (0..MODES)
        .map(|k| mean_disp(&a.loc[sv][k], &b.loc[sv][k]))
        .sum::<f32>()
        / MODES as f32;
    println!(
        "cut-in SV (slot {sv}): most confident mode in-path {ka} (p {:.2}) / away {kb} (p {:.2}); \
         mean displacement between the two predictions: best mode {best:.3} m, mode-by-mode {all:.3} m; \
         final lateral position in-path {:.2} m / away {:.2} m",
        a.confidence[sv][ka],
        b.confidence[sv][kb],
        pa[HORIZON - 1][1],
        pb[HORIZON - 1][1],
    );
    assert!(
        all > 0.05,
        "the SV prediction barely depends on the ego plan ({all:.4} m)"
    );
}

/// Progress of `path` along the heading `yaw` from `p0` at step index `t`.
fn progress(path: &[[f32; 2]; HORIZON], p0: [f32; 2], yaw: f32, t: usize) -> f32 {
    let (s, c) = yaw.sin_cos();
    (path[t][0] - p0[0]) * c + (path[t][1] - p0[1]) * s
}

/// Direction-aware: with the ego plan entering the cut-in SV's path (the ego keeps 15 m/s in its
/// lane, into the gap the SV is moving into) the SV's most confident prediction must differ by
/// ≥ 0.5 m at 3 s (the monitor's horizon, the v2 SV horizon) from the one with the plan staying
/// away (the ego brakes to a stop), *and* the SV must yield: less progress along its heading.
///
/// Learnt behaviour, held against the shipped `config/model/`: the v1 checkpoint and v2 up to
/// epoch 3 failed it (the SV's prediction hardly moved); v2 epoch 4 passes (moved 0.645 m, 0.64 m
/// less progress with the ego in its path). `VIGIL_CONDITIONING_MODEL=dir` runs it on another
/// model (`--nocapture` prints the figures).
#[test]
fn cut_in_sv_yields_when_the_ego_enters_its_path() {
    let dir =
        std::env::var_os("VIGIL_CONDITIONING_MODEL").map_or_else(config_model_dir, Into::into);
    let model = Model::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let input = cut_in(model.features());
    let sv = (1..MODEL_AGENTS)
        .find(|&i| input.agent_id[i] == 7)
        .expect("the SV has a slot");
    assert!(input.aa_index[sv].contains(&0), "the SV sees the ego");
    assert!(
        input.aa_index[0].contains(&(sv as i32)),
        "the ego sees the SV"
    );
    let mut ws = Workspace::new(&model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    model.backbone(&input, &mut ws, &mut feats);
    let in_path = straight(15.0);
    let away: [[f32; 2]; HORIZON] = std::array::from_fn(|t| {
        let s = ((t + 1) as f32 * DT).min(15.0 / 4.0);
        [15.0 * s - 2.0 * s * s, 0.0]
    });
    let (mut a, mut b) = (Decoded::boxed(), Decoded::boxed());
    model.decode_cmp(&input, &feats, &in_path, &mut ws, &mut a);
    model.decode_cmp(&input, &feats, &away, &mut ws, &mut b);
    let (ka, kb) = (a.best_mode(sv), b.best_mode(sv));
    let (mut pa, mut pb) = ([[0.0; 2]; HORIZON], [[0.0; 2]; HORIZON]);
    a.scene_path(&input, sv, ka, &mut pa);
    b.scene_path(&input, sv, kb, &mut pb);
    let t = 29; // step 30: 3 s
    let moved = ((pa[t][0] - pb[t][0]).powi(2) + (pa[t][1] - pb[t][1]).powi(2)).sqrt();
    let p0 = input.agent_xy[sv][HISTORY - 1];
    let p0 = [p0[0] + input.origin[0], p0[1] + input.origin[1]];
    let yaw = input.agent_yaw[sv];
    let (prog_in, prog_away) = (progress(&pa, p0, yaw, t), progress(&pb, p0, yaw, t));
    println!(
        "{}: cut-in SV at 3 s, most confident mode: ego in its path {ka} (p {:.2}) progress {prog_in:.2} m, \
         lateral {:.2} m; ego away {kb} (p {:.2}) progress {prog_away:.2} m, lateral {:.2} m; moved {moved:.3} m",
        dir.display(),
        a.confidence[sv][ka],
        pa[t][1],
        b.confidence[sv][kb],
        pb[t][1],
    );
    assert!(
        moved >= 0.5,
        "the SV's most confident prediction moves {moved:.3} m < 0.5 m with the ego plan"
    );
    assert!(
        prog_in < prog_away,
        "the SV does not yield: progress {prog_in:.2} m with the ego in its path vs {prog_away:.2} m away"
    );
}
