//! The paper's selection (`planner.selection = "paper"`): TTC-penalised confidence over the
//! ego's K modes, `p̂_k = p_k − α·𝟙(min_i τ_ik < τ0)` against each SV's most confident
//! prediction; only the chosen mode is shaped.

use vigil_interfaces::config::Config;
use vigil_interfaces::config::LimitsConfig;
use vigil_interfaces::*;
use vigil_model::Decoded;
use vigil_model::predict::{most_confident, to_scene};
use vigil_safety::shape::Shaper;
use vigil_safety::ttc::{NEVER, Track, first_conflict, headings};

/// Buffers and settings of the selection, allocated once.
pub struct Selector {
    alpha: f32,
    tau0: f32,
    steps: usize,
    ego_xy: Box<[[[f32; 2]; TRAJ_POINTS]; MODES]>,
    ego_yaw: Box<[[f32; TRAJ_POINTS]; MODES]>,
    sv_xy: Box<[[[f32; 2]; TRAJ_POINTS]; MODEL_AGENTS]>,
    sv_yaw: Box<[[f32; TRAJ_POINTS]; MODEL_AGENTS]>,
    shaper: Box<Shaper>,
    limits: LimitsConfig,
}

impl Selector {
    /// A selector with `planner.alpha`, `planner.tau0` and `planner.ttc_horizon` from `cfg`.
    pub fn new(cfg: &Config) -> Self {
        Self {
            alpha: cfg.planner.alpha as f32,
            tau0: cfg.planner.tau0 as f32,
            steps: ((cfg.planner.ttc_horizon / DT as f64).round() as usize + 1).min(TRAJ_POINTS),
            ego_xy: Box::new([[[0.0; 2]; TRAJ_POINTS]; MODES]),
            ego_yaw: Box::new([[0.0; TRAJ_POINTS]; MODES]),
            sv_xy: Box::new([[[0.0; 2]; TRAJ_POINTS]; MODEL_AGENTS]),
            sv_yaw: Box::new([[0.0; TRAJ_POINTS]; MODEL_AGENTS]),
            shaper: Box::default(),
            limits: cfg.limits.clone(),
        }
    }

    /// Fill `plan` (trajectory, candidates, confidences, scores, TTCs, predictions) from the
    /// decoded joint prediction of `input`. `t0_ns` is the snapshot's scene time.
    pub fn select(
        &mut self,
        scene: &SceneInput,
        input: &ModelInput,
        d: &Decoded,
        t0_ns: i64,
        plan: &mut Plan,
    ) {
        let n = input.num_agents as usize;
        // Ego candidates and SV predictions in the scene frame; step 0 is "now".
        for k in 0..MODES {
            to_scene(input, d, 0, k, &mut self.ego_xy[k]);
            headings(&self.ego_xy[k], input.agent_yaw[0], &mut self.ego_yaw[k]);
            for t in 0..HORIZON {
                plan.candidates[k][t] = self.ego_xy[k][t + 1];
            }
            plan.confidence[k] = d.confidence[0][k];
        }
        let mut np = 0;
        for i in 1..n {
            let k = most_confident(d, i);
            to_scene(input, d, i, k, &mut self.sv_xy[i]);
            headings(&self.sv_xy[i], input.agent_yaw[i], &mut self.sv_yaw[i]);
            if np < MAX_SV {
                plan.predictions.agent_index[np] = input.agent_index[i];
                for t in 0..HORIZON {
                    plan.predictions.xy[np][t] = self.sv_xy[i][t + 1];
                }
                np += 1;
            }
        }
        plan.predictions.num_agents = np as u32;
        let (ego_len, ego_wid) = (scene.ego.length, scene.ego.width);
        let mut best = 0;
        for k in 0..MODES {
            let ego = Track {
                xy: &self.ego_xy[k],
                yaw: &self.ego_yaw[k],
                length: ego_len,
                width: ego_wid,
            };
            let mut min_ttc = NEVER;
            for i in 1..n {
                let sv = Track {
                    xy: &self.sv_xy[i],
                    yaw: &self.sv_yaw[i],
                    length: input.agent_attr[i][0],
                    width: input.agent_attr[i][1],
                };
                if let Some(step) = first_conflict(&ego, &sv, self.steps, 0.0) {
                    min_ttc = min_ttc.min(step as f32 * DT);
                }
            }
            plan.min_ttc[k] = min_ttc;
            let penalty = if min_ttc < self.tau0 { self.alpha } else { 0.0 };
            plan.score[k] = plan.confidence[k] - penalty;
            if plan.score[k] > plan.score[best] {
                best = k;
            }
        }
        plan.selected = best as u8;
        plan.selection = Selection::Paper as u8;
        plan.num_candidates = MODES as u8;
        let ego = scene.ego_now();
        let speed = (ego.vx * ego.vx + ego.vy * ego.vy).sqrt();
        plan.trajectory.t0_ns = t0_ns;
        // The selected mode made drivable (see `vigil_safety::shape`); the candidates stay raw.
        plan.trajectory.num_points = self.shaper.shape(
            &self.ego_xy[best],
            ego.yaw,
            speed,
            &self.limits,
            &mut plan.trajectory.points,
        ) as u32;
    }
}
