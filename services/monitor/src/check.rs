//! The monitor's checks of the active trajectory against the predictions and the map.
//!
//! Danger (a replan request) when, within `monitor.horizon`:
//! - the ego's footprint along the plan overlaps an SV's footprint along its most confident
//!   predicted path (not counting being run into from behind) — `COLLISION`, and `TTC` when it
//!   happens within `monitor.ttc_threshold`;
//! - it overlaps a static obstacle — `OBSTACLE`;
//! - a footprint corner leaves the drivable area by more than `monitor.offroad_margin` —
//!   `OFFROAD` (from 0.5 s on: the present position is the tracker's business, not the plan's);
//! - less than `monitor.min_remaining` of plan is left — `SHORT`.

use glam::Vec2;
use vigil_interfaces::config::Config;
use vigil_interfaces::*;
use vigil_model::Decoded;
use vigil_model::predict::{most_confident, to_ego_frame, to_scene};
use vigil_safety::Footprint;
use vigil_safety::drivable::footprint_outside;
use vigil_safety::kinematics::sample_at;
use vigil_safety::ttc::{NEVER, Track, first_conflict, first_overlap, headings};

/// First step of the plan judged for drivable area.
const OFFROAD_FROM: usize = 5;

/// Buffers and thresholds of the checks, allocated once.
pub struct Checker {
    horizon: usize,
    ttc_threshold: f32,
    min_remaining_ns: i64,
    offroad_margin: f32,
    ego_xy: Box<[[f32; 2]; TRAJ_POINTS]>,
    ego_yaw: Box<[f32; TRAJ_POINTS]>,
    rollout: Box<[[f32; 2]; HORIZON]>,
    sv_xy: Box<[[f32; 2]; TRAJ_POINTS]>,
    sv_yaw: Box<[f32; TRAJ_POINTS]>,
    obs_xy: Box<[[f32; 2]; TRAJ_POINTS]>,
    obs_yaw: Box<[f32; TRAJ_POINTS]>,
}

impl Checker {
    /// Thresholds from `cfg.monitor`.
    pub fn new(cfg: &Config) -> Self {
        Self {
            horizon: ((cfg.monitor.horizon / DT as f64).round() as usize + 1).min(TRAJ_POINTS),
            ttc_threshold: cfg.monitor.ttc_threshold as f32,
            min_remaining_ns: time::secs_to_ns(cfg.monitor.min_remaining),
            offroad_margin: cfg.monitor.offroad_margin as f32,
            ego_xy: Box::new([[0.0; 2]; TRAJ_POINTS]),
            ego_yaw: Box::new([0.0; TRAJ_POINTS]),
            rollout: Box::new([[0.0; 2]; HORIZON]),
            sv_xy: Box::new([[0.0; 2]; TRAJ_POINTS]),
            sv_yaw: Box::new([0.0; TRAJ_POINTS]),
            obs_xy: Box::new([[0.0; 2]; TRAJ_POINTS]),
            obs_yaw: Box::new([0.0; TRAJ_POINTS]),
        }
    }

    /// Sample the active trajectory at the snapshot's time and every step after (holding its
    /// last point beyond its end), in the scene frame and as the CMP ego rollout.
    pub fn rollout(&mut self, input: &ModelInput, traj: &Trajectory, now_ns: i64) {
        for t in 0..TRAJ_POINTS {
            let p = sample_at(traj, now_ns + t as i64 * DT_NS).unwrap_or_default();
            self.ego_xy[t] = [p.x, p.y];
            self.ego_yaw[t] = p.yaw;
        }
        to_ego_frame(input, &self.ego_xy, &mut self.rollout);
    }

    /// Decoder chunks that cover the checked horizon: CMP decodes no further (its outputs up to
    /// there equal a full decode, CMP being causal), so the monitor computes what it uses.
    pub fn chunks(&self) -> usize {
        // `horizon` counts points from t = 0, the decoder's steps start at t = 1.
        (self.horizon.saturating_sub(1))
            .div_ceil(CHUNK)
            .clamp(1, CHUNKS)
    }

    /// The fixed ego rollout for CMP (ego frame, steps 1..=HORIZON).
    pub fn ego_rollout(&self) -> &[[f32; 2]; HORIZON] {
        &self.rollout
    }

    /// Judge the rolled-out plan against the decoded SV predictions; fill `v`.
    pub fn check(
        &mut self,
        scene: &SceneInput,
        input: &ModelInput,
        d: &Decoded,
        traj: &Trajectory,
        now_ns: i64,
        v: &mut SafetyVerdict,
    ) {
        let ego = Track {
            xy: &self.ego_xy[..],
            yaw: &self.ego_yaw[..],
            length: scene.ego.length,
            width: scene.ego.width,
        };
        let mut flags = 0u8;
        let mut collision = NEVER;
        let mut conflict = -1;
        let n = input.num_agents as usize;
        let mut np = 0;
        for i in 1..n {
            let k = most_confident(d, i);
            to_scene(input, d, i, k, &mut self.sv_xy);
            headings(&self.sv_xy[..], input.agent_yaw[i], &mut self.sv_yaw[..]);
            let sv = Track {
                xy: &self.sv_xy[..],
                yaw: &self.sv_yaw[..],
                length: input.agent_attr[i][0],
                width: input.agent_attr[i][1],
            };
            if let Some(step) = first_conflict(&ego, &sv, self.horizon, 0.0) {
                let t = step as f32 * DT;
                if t < collision {
                    collision = t;
                    conflict = input.agent_index[i];
                }
            }
            if np < MAX_SV {
                v.predictions.agent_index[np] = input.agent_index[i];
                for t in 0..HORIZON {
                    v.predictions.xy[np][t] = self.sv_xy[t + 1];
                }
                np += 1;
            }
        }
        v.predictions.num_agents = np as u32;
        if collision < NEVER {
            flags |= danger::COLLISION;
            if collision < self.ttc_threshold {
                flags |= danger::TTC;
            }
        }
        for o in scene.obstacles() {
            self.obs_xy.fill([o.x, o.y]);
            self.obs_yaw.fill(o.yaw);
            let ob = Track {
                xy: &self.obs_xy[..],
                yaw: &self.obs_yaw[..],
                length: o.length,
                width: o.width,
            };
            if let Some(step) = first_overlap(&ego, &ob, self.horizon, 0.0) {
                flags |= danger::OBSTACLE;
                collision = collision.min(step as f32 * DT);
            }
        }
        let lanes = scene.lane_points();
        if !lanes.is_empty() {
            for t in OFFROAD_FROM..self.horizon {
                let fp = Footprint::new(
                    Vec2::from(self.ego_xy[t]),
                    self.ego_yaw[t],
                    scene.ego.length,
                    scene.ego.width,
                );
                if footprint_outside(lanes, &fp.corners()) > self.offroad_margin {
                    flags |= danger::OFFROAD;
                    break;
                }
            }
        }
        let remaining_ns = traj.end_ns() - now_ns;
        if remaining_ns < self.min_remaining_ns {
            flags |= danger::SHORT;
        }
        v.flags = flags;
        v.status = if flags != 0 {
            VerdictStatus::Danger
        } else {
            VerdictStatus::Safe
        } as u8;
        v.conflict_agent = conflict;
        v.collision_time = collision;
        v.min_ttc = collision;
        v.remaining = (remaining_ns as f64 * 1e-9) as f32;
    }
}
