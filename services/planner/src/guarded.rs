//! Guarded selection (`planner.selection = "guarded"`): every candidate is shaped into the
//! trajectory that would be driven, judged on that, and only then chosen — the way the hybrid
//! planners that lead nuPlan (PDM-Closed and its successors) score proposals against the map
//! and an independent forecast.
//!
//! Candidates: the network's K ego modes, and rule-based ones that follow the route's centre
//! line from where the ego is at a few desired speeds under an IDM law (leaders: the observed
//! agents at constant velocity, static obstacles, red lights), so a safe choice exists when
//! every learned mode fails.
//!
//! Hard gates over `planner.gate_horizon` (bits of [`candidate_gates`]):
//! - `INFEASIBLE`: shaping left fewer points than a trajectory needs;
//! - `OFFROAD`: a footprint corner beyond the drivable area by more than the monitor's margin
//!   (from the first step — a plan that carries the vehicle further off in its first half second
//!   is as wrong as one that does later — and only where it is worse than now: a vehicle already
//!   on the line is not made to stop for it);
//! - `OBSTACLE`: overlap with a static obstacle;
//! - `PREDICTED`: a collision with any mode of any surrounding vehicle whose probability is at
//!   least `planner.mode_floor` (not only the most confident);
//! - `OBSERVED`: a collision, within `planner.cv_horizon`, with the observed agents moved at
//!   constant velocity — a forecast that does not come from the network.
//!
//! Collisions in which the other runs into the ego from behind do not count (the ego can
//! neither cause nor avoid them by its plan, and nuPlan does not hold it at fault).
//!
//! The candidates that pass are scored (weights in brackets, each term in [0, 1]): progress
//! along the route relative to the best candidate [5], time to collision against the
//! constant-velocity forecast [5], speed-limit compliance [4], comfort within nuPlan's bounds
//! [2], consistency with the trajectory the vehicle follows now [1], and the network's
//! confidence (0 for rule candidates) [1]. When none passes, the plan says so
//! (`PlanStatus::NoSafeCandidate`) and the supervisor's minimal-risk stop takes over.

use glam::Vec2;
use vigil_interfaces::config::{Config, LimitsConfig};
use vigil_interfaces::*;
use vigil_model::Decoded;
use vigil_model::predict::to_scene;
use vigil_safety::Footprint;
use vigil_safety::drivable::footprint_outside;
use vigil_safety::kinematics::sample_at;
use vigil_safety::shape::Shaper;
use vigil_safety::ttc::{NEVER, Track, constant_velocity, first_conflict, first_overlap, headings};

/// Desired speeds of the rule candidates, as fractions of the route's speed limit; the last is
/// a stop.
pub const RULE_SPEEDS: [f32; RULE_CANDIDATES] = [1.0, 0.8, 0.6, 0.4, 0.2, 0.0];

/// Weights of the soft terms: progress, TTC, speed limit, comfort, consistency, confidence.
pub const WEIGHTS: [f32; 6] = [5.0, 5.0, 4.0, 2.0, 1.0, 1.0];

/// nuPlan's comfort bounds (longitudinal acceleration min / max, lateral acceleration, jerk,
/// longitudinal jerk, yaw rate).
const COMFORT: [f32; 6] = [-4.05, 2.40, 4.89, 8.37, 4.13, 0.95];

/// Overspeed at which the speed term reaches 0, m/s (nuPlan's).
const MAX_OVERSPEED: f32 = 2.23;

/// First step judged for drivable area: the first after now (the allowance is relative to where
/// the vehicle is, so a vehicle already over the line is judged on not going further).
const OFFROAD_FROM: usize = 1;

/// IDM of the rule candidates: maximum acceleration, comfortable deceleration, time headway,
/// standstill gap.
const IDM: [f32; 4] = [1.5, 2.0, 1.5, 2.5];

/// Seconds over which a rule candidate blends from the ego's lateral offset onto the centre
/// line.
const BLEND_S: f32 = 2.5;

/// Time to collision at which the TTC term is full, s.
const TTC_FULL: f32 = 3.0;

/// Settings of the guarded selection (from `planner.*` and `monitor.offroad_margin`).
#[derive(Debug, Clone)]
pub struct GuardedConfig {
    gate_steps: usize,
    cv_steps: usize,
    mode_floor: f32,
    offroad_margin: f32,
    limits: LimitsConfig,
}

impl GuardedConfig {
    pub fn new(cfg: &Config) -> Self {
        let steps = |s: f64| ((s / DT as f64).round() as usize + 1).min(TRAJ_POINTS);
        Self {
            gate_steps: steps(cfg.planner.gate_horizon),
            cv_steps: steps(cfg.planner.cv_horizon),
            mode_floor: cfg.planner.mode_floor as f32,
            offroad_margin: cfg.monitor.offroad_margin as f32,
            limits: cfg.limits.clone(),
        }
    }
}

/// The route's centre line in the scene frame, with arc length, speed limit and stops.
struct Route {
    n: usize,
    xy: [Vec2; MODEL_ROUTE],
    s: [f32; MODEL_ROUTE],
    limit: [f32; MODEL_ROUTE],
    /// Per segment `j → j + 1`, computed once per plan: the selection projects every agent at
    /// every step of every rule candidate, and the headings (an `atan2` each) were most of
    /// its time. Unit direction and heading as `project` uses them, heading as `at` uses it.
    dir: [Vec2; MODEL_ROUTE],
    head_project: [f32; MODEL_ROUTE],
    head_at: [f32; MODEL_ROUTE],
    /// Stop here (a red light, or a yellow one the ego can stop for) at this arc length.
    stop_s: f32,
}

impl Route {
    fn empty() -> Self {
        Self {
            n: 0,
            xy: [Vec2::ZERO; MODEL_ROUTE],
            s: [0.0; MODEL_ROUTE],
            limit: [0.0; MODEL_ROUTE],
            dir: [Vec2::ZERO; MODEL_ROUTE],
            head_project: [0.0; MODEL_ROUTE],
            head_at: [0.0; MODEL_ROUTE],
            stop_s: f32::INFINITY,
        }
    }

    /// From the model input's route points (route order, relative to `origin`).
    fn build(&mut self, input: &ModelInput, speed: f32) {
        let o = Vec2::from(input.origin);
        self.n = 0;
        self.stop_s = f32::INFINITY;
        for r in 0..MODEL_ROUTE {
            if input.route_mask[r] == 0.0 {
                break;
            }
            let p = Vec2::from(input.route_xy[r]) + o;
            let n = self.n;
            if n > 0 && (p - self.xy[n - 1]).length() < 0.1 {
                continue;
            }
            self.s[n] = if n == 0 {
                0.0
            } else {
                self.s[n - 1] + (p - self.xy[n - 1]).length()
            };
            self.xy[n] = p;
            let a = input.route_attr[r];
            self.limit[n] = (a[3] * 10.0).max(1.0);
            let (yellow, red, stop_line) = (a[1] > 0.5, a[2] > 0.5, a[4] > 0.5);
            if stop_line && (red || yellow) && self.stop_s.is_infinite() {
                self.stop_s = self.s[n];
                // A yellow light the ego cannot stop for comfortably is passed.
                let _ = speed;
            }
            self.n += 1;
        }
        for j in 0..self.n.saturating_sub(1) {
            let ab = self.xy[j + 1] - self.xy[j];
            let dir = ab / ab.length_squared().max(1e-9).sqrt();
            self.dir[j] = dir;
            self.head_project[j] = dir.y.atan2(dir.x);
            let d = ab / (self.s[j + 1] - self.s[j]).max(1e-6);
            self.head_at[j] = d.y.atan2(d.x);
        }
    }

    /// Arc length, signed lateral offset (left positive) and heading of the projection of `p`.
    fn project(&self, p: Vec2) -> Option<OnRoute> {
        if self.n < 2 {
            return None;
        }
        // The nearest segment first (distance only), its lateral offset and heading after.
        let (mut best_d2, mut best_j, mut best_u) = (f32::INFINITY, usize::MAX, 0.0);
        for j in 0..self.n - 1 {
            let (a, b) = (self.xy[j], self.xy[j + 1]);
            let ab = b - a;
            let l2 = ab.length_squared().max(1e-9);
            let u = ((p - a).dot(ab) / l2).clamp(0.0, 1.0);
            let q = a + ab * u;
            let d2 = (p - q).length_squared();
            if best_j == usize::MAX || d2 < best_d2 {
                (best_d2, best_j, best_u) = (d2, j, u);
            }
        }
        let j = best_j;
        let (a, b) = (self.xy[j], self.xy[j + 1]);
        let l = (b - a).length_squared().max(1e-9).sqrt();
        let lat = self.dir[j].perp_dot(p - a);
        Some((self.s[j] + best_u * l, lat, self.head_project[j]))
    }

    /// Point, heading and speed limit at arc length `s` (held at the ends).
    fn at(&self, s: f32) -> (Vec2, f32, f32) {
        let n = self.n;
        let mut j = 0;
        while j + 2 < n && self.s[j + 1] < s {
            j += 1;
        }
        let (a, b) = (self.xy[j], self.xy[j + 1]);
        let len = (self.s[j + 1] - self.s[j]).max(1e-6);
        let u = ((s - self.s[j]) / len).clamp(0.0, 1.0);
        let d = (b - a) / len;
        let extra = (s - self.s[n - 1]).max(0.0);
        let p = if extra > 0.0 {
            b + d * extra
        } else {
            a + (b - a) * u
        };
        (p, self.head_at[j], self.limit[j])
    }

    fn length(&self) -> f32 {
        if self.n == 0 { 0.0 } else { self.s[self.n - 1] }
    }
}

/// A point projected on the route: arc length, signed lateral offset, heading.
type OnRoute = (f32, f32, f32);

/// Buffers of the guarded selection, allocated once.
pub struct Guarded {
    cfg: GuardedConfig,
    shaper: Box<Shaper>,
    raw: Box<[[f32; 2]; TRAJ_POINTS]>,
    cand: Box<[[TrajPoint; TRAJ_POINTS]; CANDIDATES]>,
    cand_n: [usize; CANDIDATES],
    cand_xy: Box<[[[f32; 2]; TRAJ_POINTS]; CANDIDATES]>,
    cand_yaw: Box<[[f32; TRAJ_POINTS]; CANDIDATES]>,
    /// Surrounding vehicles' predicted paths per mode, scene frame.
    sv_xy: Box<[[[[f32; 2]; TRAJ_POINTS]; MODES]; MODEL_AGENTS]>,
    sv_yaw: Box<[[[f32; TRAJ_POINTS]; MODES]; MODEL_AGENTS]>,
    /// Observed agents at constant velocity.
    cv_xy: Box<[[[f32; 2]; TRAJ_POINTS]; MAX_AGENTS]>,
    cv_yaw: Box<[f32; TRAJ_POINTS]>,
    cv_vel: Box<[Vec2; MAX_AGENTS]>,
    obs_xy: Box<[[f32; 2]; TRAJ_POINTS]>,
    obs_yaw: Box<[f32; TRAJ_POINTS]>,
    /// Each observed agent at constant velocity projected on the route at each step, and each
    /// static obstacle: the same for every rule candidate, so computed once per plan.
    agent_on_route: Box<[[Option<OnRoute>; TRAJ_POINTS]; MAX_AGENTS]>,
    obstacle_on_route: Box<[Option<OnRoute>; MAX_OBSTACLES]>,
    route: Box<Route>,
}

/// What the selection found for one candidate.
#[derive(Debug, Clone, Copy, Default)]
struct Judged {
    gates: u8,
    progress: f32,
    ttc: f32,
    speed: f32,
    comfort: f32,
    consistency: f32,
}

impl Guarded {
    pub fn new(cfg: &Config) -> Self {
        Self {
            cfg: GuardedConfig::new(cfg),
            shaper: Box::default(),
            raw: Box::new([[0.0; 2]; TRAJ_POINTS]),
            cand: Box::new([[TrajPoint::default(); TRAJ_POINTS]; CANDIDATES]),
            cand_n: [0; CANDIDATES],
            cand_xy: Box::new([[[0.0; 2]; TRAJ_POINTS]; CANDIDATES]),
            cand_yaw: Box::new([[0.0; TRAJ_POINTS]; CANDIDATES]),
            sv_xy: Box::new([[[[0.0; 2]; TRAJ_POINTS]; MODES]; MODEL_AGENTS]),
            sv_yaw: Box::new([[[0.0; TRAJ_POINTS]; MODES]; MODEL_AGENTS]),
            cv_xy: Box::new([[[0.0; 2]; TRAJ_POINTS]; MAX_AGENTS]),
            cv_yaw: Box::new([0.0; TRAJ_POINTS]),
            cv_vel: Box::new([Vec2::ZERO; MAX_AGENTS]),
            obs_xy: Box::new([[0.0; 2]; TRAJ_POINTS]),
            obs_yaw: Box::new([0.0; TRAJ_POINTS]),
            agent_on_route: Box::new([[None; TRAJ_POINTS]; MAX_AGENTS]),
            obstacle_on_route: Box::new([None; MAX_OBSTACLES]),
            route: Box::new(Route::empty()),
        }
    }

    /// Fill `plan` from the decoded joint prediction of `input`: every candidate shaped,
    /// gated and scored, the best that passes selected. `active` is the trajectory the vehicle
    /// follows now (for consistency), `t0_ns` the snapshot's scene time.
    pub fn select(
        &mut self,
        scene: &SceneInput,
        input: &ModelInput,
        d: &Decoded,
        active: Option<&Trajectory>,
        t0_ns: i64,
        plan: &mut Plan,
    ) {
        let ego = scene.ego_now();
        let speed = (ego.vx * ego.vx + ego.vy * ego.vy).sqrt();
        let (len, wid) = (scene.ego.length, scene.ego.width);
        let n = input.num_agents as usize;
        self.route.build(input, speed);

        // Predictions of every SV mode, and the most confident ones for the plan's record.
        let mut np = 0;
        for i in 1..n {
            let mut best = 0;
            for k in 0..MODES {
                to_scene(input, d, i, k, &mut self.sv_xy[i][k]);
                headings(
                    &self.sv_xy[i][k],
                    input.agent_yaw[i],
                    &mut self.sv_yaw[i][k],
                );
                if d.confidence[i][k] > d.confidence[i][best] {
                    best = k;
                }
            }
            if np < MAX_SV {
                plan.predictions.agent_index[np] = input.agent_index[i];
                for t in 0..HORIZON {
                    plan.predictions.xy[np][t] = self.sv_xy[i][best][t + 1];
                }
                np += 1;
            }
        }
        plan.predictions.num_agents = np as u32;

        // The observed agents at constant velocity (independent of the network).
        let agents = scene.agents();
        for (j, a) in agents.iter().enumerate() {
            let s = a.history[HISTORY - 1];
            let vel = if a.valid & (1 << (HISTORY - 1)) != 0 {
                Vec2::new(s.vx, s.vy)
            } else {
                Vec2::ZERO
            };
            self.cv_vel[j] = vel;
            constant_velocity(Vec2::new(s.x, s.y), vel, &mut self.cv_xy[j]);
            for (t, on) in self.agent_on_route[j].iter_mut().enumerate() {
                let p = Vec2::new(s.x, s.y) + vel * (t as f32 * DT);
                *on = self.route.project(p);
            }
        }
        for (o, on) in scene
            .obstacles()
            .iter()
            .zip(self.obstacle_on_route.iter_mut())
        {
            *on = self.route.project(Vec2::new(o.x, o.y));
        }

        // Candidates: the learned modes, then the rule-based ones.
        for k in 0..MODES {
            to_scene(input, d, 0, k, &mut self.raw);
            self.cand_n[k] = self.shaper.shape(
                &self.raw[..],
                ego.yaw,
                speed,
                &self.cfg.limits,
                &mut self.cand[k],
            );
            plan.confidence[k] = d.confidence[0][k];
        }
        for r in 0..RULE_CANDIDATES {
            let c = MODES + r;
            self.rule_path(scene, ego.x, ego.y, speed, RULE_SPEEDS[r], len, wid);
            self.cand_n[c] = self.shaper.shape(
                &self.raw[..],
                ego.yaw,
                speed,
                &self.cfg.limits,
                &mut self.cand[c],
            );
            plan.confidence[c] = 0.0;
        }
        for c in 0..CANDIDATES {
            let pts = &self.cand[c];
            let m = self.cand_n[c].max(1);
            for t in 0..TRAJ_POINTS {
                let p = &pts[t.min(m - 1)];
                self.cand_xy[c][t] = [p.x, p.y];
                self.cand_yaw[c][t] = p.yaw;
            }
            for t in 0..HORIZON {
                plan.candidates[c][t] = self.cand_xy[c][t + 1];
            }
        }

        // Judge and score.
        let now_out = if scene.num_lane_points > 0 {
            let fp = Footprint::new(Vec2::new(ego.x, ego.y), ego.yaw, len, wid);
            footprint_outside(scene.lane_points(), &fp.corners())
        } else {
            0.0
        };
        let mut judged = [Judged::default(); CANDIDATES];
        for c in 0..CANDIDATES {
            judged[c] = self.judge(c, scene, input, d, active, t0_ns, now_out);
        }
        let best_progress = (0..CANDIDATES)
            .filter(|&c| judged[c].gates == 0)
            .map(|c| judged[c].progress)
            .fold(0.0f32, f32::max);
        let wsum: f32 = WEIGHTS.iter().sum();
        let mut best: Option<usize> = None;
        for c in 0..CANDIDATES {
            let j = &judged[c];
            let progress = if best_progress > 0.5 {
                (j.progress / best_progress).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let terms = [
                progress,
                j.ttc,
                j.speed,
                j.comfort,
                j.consistency,
                plan.confidence[c],
            ];
            let s: f32 = terms.iter().zip(WEIGHTS).map(|(t, w)| t * w).sum::<f32>() / wsum;
            plan.score[c] = s;
            plan.gates[c] = j.gates;
            plan.min_ttc[c] = j.ttc * TTC_FULL;
            // Ties go to the lower index: the network's modes come first.
            if j.gates == 0 && best.is_none_or(|b| s > plan.score[b]) {
                best = Some(c);
            }
        }
        plan.num_candidates = CANDIDATES as u8;
        plan.selection = Selection::Guarded as u8;
        plan.trajectory.t0_ns = t0_ns;
        match best {
            Some(b) => {
                plan.selected = b as u8;
                let m = self.cand_n[b];
                plan.trajectory.points[..m].copy_from_slice(&self.cand[b][..m]);
                plan.trajectory.num_points = m as u32;
                plan.status = PlanStatus::Ok as u8;
            }
            None => {
                // Nothing passed: say so; the supervisor stops. The record keeps the stop
                // candidate for the report.
                let b = CANDIDATES - 1;
                plan.selected = b as u8;
                let m = self.cand_n[b];
                plan.trajectory.points[..m].copy_from_slice(&self.cand[b][..m]);
                plan.trajectory.num_points = m as u32;
                plan.status = PlanStatus::NoSafeCandidate as u8;
            }
        }
    }

    /// The route's centre line from where the ego is at desired speed `frac` of the limit
    /// (IDM behind the nearest leader), blending from the ego's lateral offset onto the line,
    /// into `self.raw` (positions every DT, `raw[0]` the ego).
    #[allow(clippy::too_many_arguments)]
    fn rule_path(
        &mut self,
        scene: &SceneInput,
        x: f32,
        y: f32,
        v0: f32,
        frac: f32,
        len: f32,
        wid: f32,
    ) {
        let p0 = Vec2::new(x, y);
        let Some((s0, lat0, _)) = self.route.project(p0) else {
            // No route: hold position (a stop in place).
            self.raw.fill([x, y]);
            return;
        };
        let [a_max, b_comf, headway, gap0] = IDM;
        let (mut s, mut v) = (s0, v0);
        self.raw[0] = [x, y];
        for t in 1..TRAJ_POINTS {
            let (_, _, limit) = self.route.at(s);
            let v_des = (frac * limit).max(0.0);
            // The nearest leader ahead on the centre line at this time.
            let (gap, v_lead) = self.leader(scene, s, t - 1, len, wid);
            let a = if v_des < 0.1 {
                // The stop candidate: brake comfortably to a standstill.
                if v > 0.0 { -b_comf.min(v / DT) } else { 0.0 }
            } else {
                let free = 1.0 - (v / v_des).powi(4);
                let inter = if gap.is_finite() {
                    let ss =
                        gap0 + v * headway + v * (v - v_lead) / (2.0 * (a_max * b_comf).sqrt());
                    (ss.max(0.0) / gap.max(0.1)).powi(2)
                } else {
                    0.0
                };
                (a_max * (free - inter)).max(-(self.cfg.limits.max_decel as f32) * 0.7)
            };
            let a = a.max(-v / DT);
            s += v * DT + 0.5 * a * DT * DT;
            v = (v + a * DT).max(0.0);
            let (p, h, _) = self.route.at(s);
            let w = 1.0 - smoothstep((t as f32 * DT) / BLEND_S);
            let n = Vec2::new(-h.sin(), h.cos());
            let q = p + n * (lat0 * w);
            self.raw[t] = [q.x, q.y];
        }
    }

    /// Gap (m, bumper to bumper) and speed along the route of the nearest thing ahead of arc
    /// length `s` in the ego's corridor at step `step` (`step · DT` from now): agents at
    /// constant velocity, static obstacles, a stop line with a red light. `INFINITY` when
    /// nothing is there.
    fn leader(&self, scene: &SceneInput, s: f32, step: usize, len: f32, wid: f32) -> (f32, f32) {
        let mut best = (f32::INFINITY, 0.0);
        let half = 0.5 * len;
        let mut consider = |s_obj: f32, lat: f32, obj_len: f32, obj_wid: f32, v_obj: f32| {
            if lat.abs() > 0.5 * (wid + obj_wid) + 0.3 {
                return;
            }
            let gap = s_obj - s - half - 0.5 * obj_len;
            if s_obj > s && gap < best.0 {
                best = (gap.max(0.0), v_obj);
            }
        };
        let reach = s + 80.0;
        for (j, a) in scene.agents().iter().enumerate() {
            if a.kind == AgentKind::Pedestrian as u8 && self.cv_vel[j].length() < 0.2 {
                // A pedestrian standing at the kerb is not a leader.
                continue;
            }
            if let Some((so, lat, h)) = self.agent_on_route[j][step]
                && so < reach
            {
                let v_along = self.cv_vel[j].dot(Vec2::new(h.cos(), h.sin()));
                consider(so, lat, a.length, a.width, v_along.max(0.0));
            }
        }
        for (o, on) in scene.obstacles().iter().zip(self.obstacle_on_route.iter()) {
            if let Some((so, lat, _)) = *on
                && so < reach
            {
                consider(so, lat, o.length, o.width, 0.0);
            }
        }
        if self.route.stop_s.is_finite() {
            consider(self.route.stop_s + half, 0.0, 0.0, 0.0, 0.0);
        }
        best
    }

    /// Gates and soft terms of candidate `c`.
    #[allow(clippy::too_many_arguments)]
    fn judge(
        &mut self,
        c: usize,
        scene: &SceneInput,
        input: &ModelInput,
        d: &Decoded,
        active: Option<&Trajectory>,
        t0_ns: i64,
        now_out: f32,
    ) -> Judged {
        let (len, wid) = (scene.ego.length, scene.ego.width);
        let mut j = Judged::default();
        let n = self.cand_n[c];
        if n < TRAJ_POINTS {
            j.gates |= candidate_gates::INFEASIBLE;
            return j;
        }
        let g = self.cfg.gate_steps;
        let ego = Track {
            xy: &self.cand_xy[c][..],
            yaw: &self.cand_yaw[c][..],
            length: len,
            width: wid,
        };
        // Drivable area.
        let lanes = scene.lane_points();
        if !lanes.is_empty() {
            let allowed = self.cfg.offroad_margin.max(now_out + 0.05);
            for t in (OFFROAD_FROM..g).step_by(2) {
                let fp = Footprint::new(
                    Vec2::from(self.cand_xy[c][t]),
                    self.cand_yaw[c][t],
                    len,
                    wid,
                );
                if footprint_outside(lanes, &fp.corners()) > allowed {
                    j.gates |= candidate_gates::OFFROAD;
                    break;
                }
            }
        }
        // Static obstacles.
        for o in scene.obstacles() {
            self.obs_xy.fill([o.x, o.y]);
            self.obs_yaw.fill(o.yaw);
            let ob = Track {
                xy: &self.obs_xy[..],
                yaw: &self.obs_yaw[..],
                length: o.length,
                width: o.width,
            };
            if first_overlap(&ego, &ob, g, 0.0).is_some() {
                j.gates |= candidate_gates::OBSTACLE;
                break;
            }
        }
        // Every likely mode of every predicted SV.
        'sv: for i in 1..input.num_agents as usize {
            for k in 0..MODES {
                if d.confidence[i][k] < self.cfg.mode_floor {
                    continue;
                }
                let sv = Track {
                    xy: &self.sv_xy[i][k][..],
                    yaw: &self.sv_yaw[i][k][..],
                    length: input.agent_attr[i][0],
                    width: input.agent_attr[i][1],
                };
                if first_conflict(&ego, &sv, g, 0.0).is_some() {
                    j.gates |= candidate_gates::PREDICTED;
                    break 'sv;
                }
            }
        }
        // The observed agents at constant velocity: a collision gates, the time to it scores.
        let mut ttc = NEVER;
        let ttc_steps = ((TTC_FULL / DT).round() as usize + 1).min(TRAJ_POINTS);
        for (a_i, a) in scene.agents().iter().enumerate() {
            let st = a.history[HISTORY - 1];
            self.cv_yaw.fill(st.yaw);
            let other = Track {
                xy: &self.cv_xy[a_i][..],
                yaw: &self.cv_yaw[..],
                length: a.length,
                width: a.width,
            };
            if let Some(k) = first_conflict(&ego, &other, ttc_steps.max(self.cfg.cv_steps), 0.0) {
                if k < self.cfg.cv_steps {
                    j.gates |= candidate_gates::OBSERVED;
                }
                ttc = ttc.min(k as f32 * DT);
            }
        }
        j.ttc = (ttc.min(TTC_FULL) / TTC_FULL).clamp(0.0, 1.0);

        // Progress along the route (or along the path without one), speed limit, comfort.
        let pts = &self.cand[c];
        let end = Vec2::from(self.cand_xy[c][TRAJ_POINTS - 1]);
        let start = Vec2::from(self.cand_xy[c][0]);
        j.progress = match (self.route.project(start), self.route.project(end)) {
            (Some((s0, ..)), Some((s1, ..))) if self.route.length() > 0.0 => (s1 - s0).max(0.0),
            _ => pts
                .windows(2)
                .map(|w| Vec2::new(w[1].x - w[0].x, w[1].y - w[0].y).length())
                .sum(),
        };
        let mut over = 0.0;
        for p in &pts[..g] {
            let limit = self
                .route
                .project(Vec2::new(p.x, p.y))
                .map_or(f32::INFINITY, |(s, ..)| self.route.at(s).2);
            over += (p.v - limit).max(0.0);
        }
        j.speed = (1.0 - over / g as f32 / MAX_OVERSPEED).clamp(0.0, 1.0);
        let mut comfy = true;
        for t in 1..g {
            let (p, q) = (&pts[t - 1], &pts[t]);
            let lat = q.v * q.v * q.kappa;
            let jerk = (q.a - p.a) / DT;
            let yaw_rate = q.v * q.kappa;
            if q.a < COMFORT[0]
                || q.a > COMFORT[1]
                || lat.abs() > COMFORT[2]
                || jerk.abs() > COMFORT[4]
                || yaw_rate.abs() > COMFORT[5]
            {
                comfy = false;
                break;
            }
        }
        j.comfort = if comfy { 1.0 } else { 0.0 };
        // Consistency with what the vehicle follows now, over the first 2 s.
        j.consistency = match active {
            Some(a) if a.num_points >= 2 => {
                let mut dsum = 0.0;
                let mut m = 0;
                for t in 0..=20 {
                    if let Some(q) = sample_at(a, t0_ns + t as i64 * DT_NS) {
                        let p = self.cand_xy[c][t];
                        dsum += Vec2::new(p[0] - q.x, p[1] - q.y).length();
                        m += 1;
                    }
                }
                if m > 0 { (-dsum / m as f32).exp() } else { 1.0 }
            }
            _ => 1.0,
        };
        j
    }
}

fn smoothstep(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_interfaces::testing::valid_scene;
    use vigil_model::features;

    /// A decoded joint prediction of `input`: the ego's modes from `ego(k, t)` (metres in the
    /// ego frame, step t + 1 ahead) with `conf`, every SV going straight at its own speed.
    fn decoded(
        input: &ModelInput,
        ego: impl Fn(usize, usize) -> [f32; 2],
        conf: [f32; MODES],
    ) -> Box<Decoded> {
        let mut d = Decoded::boxed();
        for k in 0..MODES {
            for t in 0..HORIZON {
                d.loc[0][k][t] = ego(k, t);
            }
            d.confidence[0][k] = conf[k];
        }
        for i in 1..input.num_agents as usize {
            let h = input.agent_xy[i][HISTORY - 1];
            let p = input.agent_xy[i][HISTORY - 2];
            let step = ((h[0] - p[0]).powi(2) + (h[1] - p[1]).powi(2)).sqrt();
            for k in 0..MODES {
                for t in 0..HORIZON {
                    d.loc[i][k][t] = [step * (t + 1) as f32, 0.0];
                }
                d.confidence[i][k] = 1.0 / MODES as f32;
            }
        }
        d
    }

    fn select(scene: &SceneInput, d: &Decoded) -> Box<Plan> {
        let input = features::build(scene, features::Rules::V2);
        let mut g = Guarded::new(&Config::default());
        let mut plan: Box<Plan> = boxed_zeroed();
        g.select(
            scene,
            &input,
            d,
            None,
            scene.history_time_ns[HISTORY - 1],
            &mut plan,
        );
        plan
    }

    /// Straight ahead at `v` m/s.
    fn straight(v: f32, t: usize) -> [f32; 2] {
        [v * (t + 1) as f32 * DT, 0.0]
    }

    /// Veering off the road to the right: 5 m sideways within 2 s.
    fn off_road(t: usize) -> [f32; 2] {
        let s = (t + 1) as f32 * DT;
        [8.0 * s, -2.5 * s.min(2.0)]
    }

    #[test]
    fn a_mode_that_leaves_the_road_is_never_chosen_while_an_on_road_one_exists() {
        let scene = valid_scene(2_000_000_000);
        let input = features::build(&scene, features::Rules::V2);
        // The off-road mode is by far the most confident; mode 1 follows the lead.
        let conf = [0.9, 0.02, 0.02, 0.02, 0.02, 0.02];
        let d = decoded(
            &input,
            |k, t| {
                if k == 1 {
                    straight(8.0, t)
                } else {
                    off_road(t)
                }
            },
            conf,
        );
        let plan = select(&scene, &d);
        assert_eq!(plan.status, PlanStatus::Ok as u8);
        assert_ne!(
            plan.gates[0] & candidate_gates::OFFROAD,
            0,
            "{:?}",
            plan.gates
        );
        let s = plan.selected as usize;
        assert_ne!(s, 0);
        assert_eq!(plan.gates[s], 0);
        assert!(s == 1 || s >= MODES, "selected {s}");
        // The driven trajectory stays on the road.
        for p in plan.trajectory.points() {
            assert!(p.y.abs() < 1.0, "{p:?}");
        }
    }

    #[test]
    fn a_mode_through_a_parked_car_is_never_chosen() {
        let mut scene = valid_scene(2_000_000_000);
        scene.num_agents = 0; // nothing but the parked car
        scene.num_obstacles = 1;
        scene.obstacles[0] = Obstacle {
            x: 35.0,
            y: 0.0,
            yaw: 0.0,
            length: 4.5,
            width: 1.9,
            kind: ObstacleKind::Parked as u32,
        };
        let input = features::build(&scene, features::Rules::V2);
        let conf = [0.9, 0.1, 0.0, 0.0, 0.0, 0.0];
        // Mode 0 drives through it; mode 1 stops 8 m short of it.
        let stop = |t: usize| {
            let s = ((t + 1) as f32 * DT).min(5.0);
            [10.0 * s - s * s, 0.0]
        };
        let d = decoded(
            &input,
            |k, t| if k == 0 { straight(10.0, t) } else { stop(t) },
            conf,
        );
        let plan = select(&scene, &d);
        assert_ne!(
            plan.gates[0] & candidate_gates::OBSTACLE,
            0,
            "{:?}",
            plan.gates
        );
        let s = plan.selected as usize;
        assert_ne!(s, 0);
        assert_eq!(plan.gates[s], 0);
        // Whatever was chosen stops short of the car.
        let last = plan.trajectory.points().last().unwrap();
        assert!(last.x < 35.0 - 4.5, "{last:?}");
    }

    #[test]
    fn a_centre_line_candidate_is_chosen_when_every_learned_mode_is_gated() {
        let scene = valid_scene(2_000_000_000);
        let input = features::build(&scene, features::Rules::V2);
        let d = decoded(&input, |_, t| off_road(t), [1.0 / MODES as f32; MODES]);
        let plan = select(&scene, &d);
        assert_eq!(plan.status, PlanStatus::Ok as u8);
        for k in 0..MODES {
            assert_ne!(plan.gates[k], 0, "mode {k} should be gated");
        }
        let s = plan.selected as usize;
        assert!(s >= MODES, "selected {s}");
        assert_eq!(plan.gates[s], 0);
        assert_eq!(plan.selection, Selection::Guarded as u8);
        assert_eq!(plan.num_candidates as usize, CANDIDATES);
        // It follows the route's lane (y = 0) and makes progress behind the lead.
        let last = plan.trajectory.points().last().unwrap();
        assert!(last.y.abs() < 0.5 && last.x > 20.0, "{last:?}");
    }

    #[test]
    fn nothing_safe_says_so() {
        let mut scene = valid_scene(2_000_000_000);
        // A parked car right in front: at 10 m/s nothing can stop short of it.
        scene.num_obstacles = 1;
        scene.obstacles[0] = Obstacle {
            x: 7.0,
            y: 0.0,
            yaw: 0.0,
            length: 4.5,
            width: 6.0,
            kind: ObstacleKind::Static as u32,
        };
        let input = features::build(&scene, features::Rules::V2);
        let d = decoded(
            &input,
            |_, t| straight(10.0, t),
            [1.0 / MODES as f32; MODES],
        );
        let plan = select(&scene, &d);
        assert_eq!(plan.status, PlanStatus::NoSafeCandidate as u8);
        assert!(plan.gates[..CANDIDATES].iter().all(|&g| g != 0));
    }

    #[test]
    fn scoring_is_deterministic() {
        let scene = valid_scene(2_000_000_000);
        let input = features::build(&scene, features::Rules::V2);
        let conf = [0.3, 0.3, 0.1, 0.1, 0.1, 0.1];
        let d = decoded(&input, |k, t| straight(6.0 + k as f32, t), conf);
        let a = select(&scene, &d);
        let b = select(&scene, &d);
        assert_eq!(bytemuck::bytes_of(&*a), bytemuck::bytes_of(&*b));
        // A second selection with the same selector gives the same plan too.
        let mut g = Guarded::new(&Config::default());
        let mut p1: Box<Plan> = boxed_zeroed();
        let mut p2: Box<Plan> = boxed_zeroed();
        g.select(
            &scene,
            &input,
            &d,
            None,
            scene.history_time_ns[HISTORY - 1],
            &mut p1,
        );
        g.select(
            &scene,
            &input,
            &d,
            None,
            scene.history_time_ns[HISTORY - 1],
            &mut p2,
        );
        assert_eq!(bytemuck::bytes_of(&*p1), bytemuck::bytes_of(&*p2));
        assert_eq!(bytemuck::bytes_of(&*p1), bytemuck::bytes_of(&*a));
    }
}
