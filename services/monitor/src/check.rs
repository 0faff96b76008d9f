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
    probe_xy: Box<[[f32; 2]; TRAJ_POINTS]>,
    probe_yaw: Box<[f32; TRAJ_POINTS]>,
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
            probe_xy: Box::new([[0.0; 2]; TRAJ_POINTS]),
            probe_yaw: Box::new([0.0; TRAJ_POINTS]),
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
            let hit = sv_conflict(
                input,
                d,
                i,
                &ego,
                self.horizon,
                &mut self.sv_xy,
                &mut self.sv_yaw,
            );
            if let Some(step) = hit {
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
        if !scene.lane_points().is_empty()
            && (OFFROAD_FROM..self.horizon)
                .any(|t| self.outside(scene, Vec2::from(self.ego_xy[t]), self.ego_yaw[t]))
        {
            flags |= danger::OFFROAD;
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

    /// The known-answer probe (`SafetyVerdict::probe_agent`): the same conflict check as
    /// [`Checker::check`], of an ego standing on the first SV's present position and facing it,
    /// a conflict at t = 0 whatever anyone predicts. Returns the scene index of the agent found
    /// (`input.agent_index[1]` when the checks work), -1 without an SV or when nothing was found.
    /// A monitor whose checks or output are stuck at "all clear" cannot answer it, and the
    /// supervisor, which knows the answer from the snapshot, then knows the monitor is faulty.
    pub fn probe(&mut self, scene: &SceneInput, input: &ModelInput, d: &Decoded) -> i32 {
        if input.num_agents < 2 {
            // No SV to stand on: the drivable-area check's turn, with an ego far off the lanes
            // (a stuck monitor would otherwise be unseen on an empty road).
            let far = Vec2::new(input.origin[0] + PROBE_OFFROAD_M, input.origin[1]);
            return if !scene.lane_points().is_empty() && self.outside(scene, far, 0.0) {
                PROBE_OFFROAD
            } else {
                -1
            };
        }
        let p = input.agent_xy[1][HISTORY - 1];
        let at = [p[0] + input.origin[0], p[1] + input.origin[1]];
        self.probe_xy.fill(at);
        self.probe_yaw.fill(vigil_safety::kinematics::wrap(
            input.agent_yaw[1] + core::f32::consts::PI,
        ));
        let ego = Track {
            xy: &self.probe_xy[..],
            yaw: &self.probe_yaw[..],
            length: scene.ego.length,
            width: scene.ego.width,
        };
        match sv_conflict(
            input,
            d,
            1,
            &ego,
            self.horizon,
            &mut self.sv_xy,
            &mut self.sv_yaw,
        ) {
            Some(_) => input.agent_index[1],
            None => -1,
        }
    }
}

impl Checker {
    /// Whether the ego's footprint at `xy`, `yaw` leaves the scene's lanes by more than the
    /// margin.
    fn outside(&self, scene: &SceneInput, xy: Vec2, yaw: f32) -> bool {
        let fp = Footprint::new(xy, yaw, scene.ego.length, scene.ego.width);
        footprint_outside(scene.lane_points(), &fp.corners()) > self.offroad_margin
    }
}

/// The first step at which `ego` conflicts with model agent `i` along its most confident
/// predicted path (scene frame, written into `xy` / `yaw`), within `horizon` points.
fn sv_conflict(
    input: &ModelInput,
    d: &Decoded,
    i: usize,
    ego: &Track<'_>,
    horizon: usize,
    xy: &mut [[f32; 2]; TRAJ_POINTS],
    yaw: &mut [f32; TRAJ_POINTS],
) -> Option<usize> {
    let k = most_confident(d, i);
    to_scene(input, d, i, k, xy);
    headings(&xy[..], input.agent_yaw[i], &mut yaw[..]);
    let sv = Track {
        xy: &xy[..],
        yaw: &yaw[..],
        length: input.agent_attr[i][0],
        width: input.agent_attr[i][1],
    };
    first_conflict(ego, &sv, horizon, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A snapshot's model input with one SV at `(20, 3)` of the ego frame (origin `(100, 50)`),
    /// scene index 7, and a scene with the ego's size.
    fn one_sv() -> (Box<SceneInput>, Box<ModelInput>) {
        let mut scene: Box<SceneInput> = boxed_zeroed();
        scene.ego.length = 4.8;
        scene.ego.width = 1.9;
        let mut input: Box<ModelInput> = boxed_zeroed();
        input.origin = [100.0, 50.0];
        input.num_agents = 2;
        input.agent_xy[1][HISTORY - 1] = [20.0, 3.0];
        input.agent_yaw[1] = 0.4;
        input.agent_attr[1][0] = 4.5;
        input.agent_attr[1][1] = 1.8;
        input.agent_index[1] = 7;
        (scene, input)
    }

    #[test]
    fn the_probe_finds_the_first_sv_whatever_it_is_predicted_to_do() {
        let mut c = Checker::new(&Config::default());
        let (scene, input) = one_sv();
        let mut d: Box<Decoded> = boxed_zeroed();
        assert_eq!(c.probe(&scene, &input, &d), 7, "predicted standing");
        // Predicted to leave at 30 m/s in every mode: the conflict at t = 0 stays.
        for k in 0..d.loc[1].len() {
            for t in 0..HORIZON {
                d.loc[1][k][t] = [3.0 * (t + 1) as f32, 0.0];
            }
        }
        assert_eq!(c.probe(&scene, &input, &d), 7, "predicted leaving");
        // An SV of no size (a point, as a pedestrian may be sent) is found too.
        let mut input = input;
        input.agent_attr[1] = [0.0; AGENT_ATTR];
        assert_eq!(c.probe(&scene, &input, &d), 7, "a point");
    }

    #[test]
    fn without_an_sv_there_is_no_probe() {
        let mut c = Checker::new(&Config::default());
        let (scene, mut input) = one_sv();
        input.num_agents = 1;
        assert_eq!(c.probe(&scene, &input, &boxed_zeroed()), -1);
    }

    #[test]
    fn without_an_sv_the_probe_asks_the_drivable_area_check() {
        // An empty road (a lane along the ego, no SV): a monitor stuck at "all clear" must
        // still be told from a working one, so the probe places an ego far off the lane.
        let mut c = Checker::new(&Config::default());
        let (mut scene, mut input) = one_sv();
        input.num_agents = 1;
        for k in 0..20 {
            scene.lane_points[k] = LanePoint {
                x: 80.0 + 5.0 * k as f32,
                y: 50.0,
                lane_id: 1,
                half_width: 1.8,
                speed_limit: 15.0,
                flags: if k == 19 { lane_flags::LANE_END } else { 0 },
                light: 0,
                kind: 0,
                _pad: 0,
            };
        }
        scene.num_lane_points = 20;
        assert_eq!(c.probe(&scene, &input, &boxed_zeroed()), PROBE_OFFROAD);
        // The same ego on the lane is inside it: the check looks, it does not just answer.
        assert!(!c.outside(&scene, Vec2::new(100.0, 50.0), 0.0));
    }
}
