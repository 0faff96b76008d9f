//! Scenarios: the 14 Val14 types, each generated from a seed into a map, an ego start with a
//! route, traffic, pedestrians and parked vehicles.
//!
//! A scenario is only the initial world; its *log* (what everyone did, the expert included) is
//! produced by driving it with the traffic model and the expert ([`crate::log`]). Every random
//! choice comes from the scenario's seed, so a scenario is fully described by (type, seed).

use std::f64::consts::{FRAC_PI_2, PI};

use serde::Serialize;
use vigil_interfaces::{AgentKind, LightState, ObstacleKind};

use crate::geom::{Obb, V2, left};
use crate::maps::{self, IntersectionMap, IntersectionSpec, RoadMap, RoadSpec};
use crate::rng::Pcg32;
use crate::road::{RoadNetwork, TrafficLight};

/// Ticks of history before the scenario starts (2 s): the warm-up that fills the first scene's
/// history with real motion.
pub const WARMUP_TICKS: usize = 20;
/// The simulation step, seconds.
pub const DT: f64 = vigil_metric::DT;

macro_rules! scenario_types {
    ($($var:ident => $name:expr),+ $(,)?) => {
        /// The scenario types of nuPlan's Val14 split.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
        #[serde(rename_all = "snake_case")]
        pub enum ScenarioType { $($var),+ }
        impl ScenarioType {
            /// All types, in report order.
            pub const ALL: [ScenarioType; 14] = [$(ScenarioType::$var),+];
            /// nuPlan's name of the type.
            pub fn name(self) -> &'static str {
                match self { $(ScenarioType::$var => $name),+ }
            }
            /// The type called `name`.
            pub fn from_name(name: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|t| t.name() == name)
            }
            /// Position in [`Self::ALL`].
            pub fn index(self) -> usize {
                Self::ALL.iter().position(|t| *t == self).unwrap()
            }
        }
    };
}

scenario_types!(
    FollowingLaneWithLead => "following_lane_with_lead",
    StoppingWithLead => "stopping_with_lead",
    StationaryInTraffic => "stationary_in_traffic",
    HighMagnitudeSpeed => "high_magnitude_speed",
    LowMagnitudeSpeed => "low_magnitude_speed",
    ChangingLane => "changing_lane",
    NearMultipleVehicles => "near_multiple_vehicles",
    BehindLongVehicle => "behind_long_vehicle",
    StartingLeftTurn => "starting_left_turn",
    StartingRightTurn => "starting_right_turn",
    TraversingTrafficLightIntersection => "traversing_traffic_light_intersection",
    HighLateralAcceleration => "high_lateral_acceleration",
    WaitingForPedestrianToCross => "waiting_for_pedestrian_to_cross",
    TraversingPickupDropoff => "traversing_pickup_dropoff",
);

/// Intelligent Driver Model parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Idm {
    /// Maximum acceleration, m/s².
    pub a: f64,
    /// Comfortable deceleration, m/s².
    pub b: f64,
    /// Desired time headway, s.
    pub t: f64,
    /// Jam distance, m.
    pub s0: f64,
}

impl Idm {
    /// IDM acceleration at speed `v` with desired speed `v0`, towards a leader `gap` metres
    /// ahead (bumper to bumper) closing at `dv` (own speed − leader speed); `gap = ∞` for a free
    /// road.
    pub fn accel(&self, v: f64, v0: f64, gap: f64, dv: f64) -> f64 {
        let free = if v0 <= 0.01 {
            if v > 0.0 { -self.b } else { 0.0 }
        } else {
            1.0 - (v / v0).powi(4)
        };
        if !gap.is_finite() {
            return self.a * free;
        }
        let s_star = self.s0 + (v * self.t + v * dv / (2.0 * (self.a * self.b).sqrt())).max(0.0);
        let g = gap.max(0.1);
        self.a * (free - (s_star / g).powi(2))
    }
}

/// The ego's start and size.
#[derive(Debug, Clone)]
pub struct EgoInit {
    pub lane: u32,
    pub s: f64,
    pub v: f64,
    pub length: f64,
    pub width: f64,
    pub wheelbase: f64,
}

/// A surrounding vehicle at the start of the log.
#[derive(Debug, Clone)]
pub struct VehicleInit {
    pub id: u32,
    pub kind: AgentKind,
    pub length: f64,
    pub width: f64,
    /// Lanes it will drive, the first being the one it starts on.
    pub plan: Vec<u32>,
    pub s: f64,
    pub v: f64,
    /// Desired speed, m/s (capped by the speed limit times `speed_factor`).
    pub v_des: f64,
    pub idm: Idm,
    /// Stays where it is until this scenario time (a vehicle picking up a passenger).
    pub hold_until: Option<f64>,
    /// Discretionary lane changes (MOBIL) allowed.
    pub mobil: bool,
}

/// A pedestrian who crosses a crosswalk.
#[derive(Debug, Clone)]
pub struct PedInit {
    pub id: u32,
    pub crosswalk: usize,
    /// Walks the crosswalk line from its start to its end (else the reverse).
    pub forward: bool,
    /// Scenario time at which it steps off the kerb.
    pub start_t: f64,
    pub speed: f64,
    /// Lateral offset within the crosswalk, metres.
    pub offset: f64,
}

/// A static obstacle.
#[derive(Debug, Clone, Copy)]
pub struct ObstacleInit {
    pub bbox: Obb,
    pub kind: ObstacleKind,
}

/// A vehicle source at a map entry (traffic keeps arriving during the log).
#[derive(Debug, Clone)]
pub struct Spawn {
    pub lane: u32,
    /// Vehicles per second.
    pub rate: f64,
    pub v: f64,
}

/// One generated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// `suite/type/NNN`.
    pub name: String,
    /// Position in its suite: the `SceneInput::episode` of its scenes.
    pub index: u32,
    pub kind: ScenarioType,
    pub seed: u32,
    /// Ticks after the warm-up (150 for 15 s).
    pub ticks: usize,
    pub net: RoadNetwork,
    /// The ego's route: lane ids in travel order (a lateral step is a lane change).
    pub route: Vec<u32>,
    pub ego: EgoInit,
    pub vehicles: Vec<VehicleInit>,
    pub pedestrians: Vec<PedInit>,
    pub obstacles: Vec<ObstacleInit>,
    pub spawns: Vec<Spawn>,
}

impl Scenario {
    /// The ego's footprint and wheelbase.
    pub fn ego_shape(&self) -> crate::agent::EgoShape {
        crate::agent::EgoShape {
            length: self.ego.length,
            width: self.ego.width,
            wheelbase: self.ego.wheelbase,
        }
    }

    /// Scenario time of tick `k` (tick 0 is the start; the warm-up has negative times).
    pub fn time(k: i64) -> f64 {
        k as f64 * DT
    }
    /// Total log ticks, warm-up included.
    pub fn log_len(&self) -> usize {
        WARMUP_TICKS + self.ticks + 1
    }
}

/// Generation failed (a type's constraints could not be met for a seed).
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("scenario {name}: {reason}")]
    Generate { name: String, reason: String },
}

struct Gen<'a> {
    rng: &'a mut Pcg32,
    net: &'a RoadNetwork,
    next_id: u32,
    vehicles: Vec<VehicleInit>,
    peds: Vec<PedInit>,
    obstacles: Vec<ObstacleInit>,
    spawns: Vec<Spawn>,
}

/// A place on a chain of consecutive lanes: (index into the chain, arc length in that lane).
fn chain_at(net: &RoadNetwork, chain: &[u32], mut s: f64) -> Option<(usize, f64)> {
    if s < 0.0 {
        return None;
    }
    for (i, &l) in chain.iter().enumerate() {
        let len = net.lane(l).path.length();
        if s <= len {
            return Some((i, s));
        }
        s -= len;
    }
    None
}

fn chain_len(net: &RoadNetwork, chain: &[u32]) -> f64 {
    chain.iter().map(|&l| net.lane(l).path.length()).sum()
}

/// `start` extended by successors (the first one, or a random one where `rng` is given) until
/// the map ends.
pub fn extend(net: &RoadNetwork, mut plan: Vec<u32>, mut rng: Option<&mut Pcg32>) -> Vec<u32> {
    while plan.len() < 64 {
        let succ = &net.lane(*plan.last().unwrap()).successors;
        if succ.is_empty() {
            break;
        }
        let next = match rng.as_deref_mut() {
            Some(r) => *r.pick(succ),
            None => succ[0],
        };
        plan.push(next);
    }
    plan
}

impl Gen<'_> {
    fn id(&mut self) -> u32 {
        self.next_id += 1;
        self.next_id
    }

    fn idm(&mut self) -> Idm {
        Idm {
            a: self.rng.range(1.2, 1.8),
            b: 2.0,
            t: self.rng.range(1.1, 1.6),
            s0: self.rng.range(2.0, 2.5),
        }
    }

    fn car_size(&mut self) -> (f64, f64) {
        (self.rng.range(4.2, 5.1), self.rng.range(1.75, 2.0))
    }

    /// A vehicle on `chain` at arc length `s` from the chain's start.
    #[allow(clippy::too_many_arguments)]
    fn vehicle_on(
        &mut self,
        chain: &[u32],
        s: f64,
        v: f64,
        v_des: f64,
        size: (f64, f64),
        mobil: bool,
        random_turns: bool,
    ) -> Option<usize> {
        let (i, ls) = chain_at(self.net, chain, s)?;
        let plan = if random_turns {
            let mut p = vec![chain[i]];
            p = extend(self.net, p, Some(self.rng));
            p
        } else {
            let mut p = chain[i..].to_vec();
            p = extend(self.net, p, None);
            p
        };
        let id = self.id();
        let idm = self.idm();
        self.vehicles.push(VehicleInit {
            id,
            kind: AgentKind::Vehicle,
            length: size.0,
            width: size.1,
            plan,
            s: ls,
            v,
            v_des,
            idm,
            hold_until: None,
            mobil,
        });
        Some(self.vehicles.len() - 1)
    }

    /// Fill `[s0, s1]` of a chain with vehicles at random gaps, skipping `keep_out` ranges.
    #[allow(clippy::too_many_arguments)]
    fn fill(
        &mut self,
        chain: &[u32],
        s0: f64,
        s1: f64,
        gap: (f64, f64),
        v: f64,
        v_des: (f64, f64),
        keep_out: &[(f64, f64)],
        mobil: bool,
        random_turns: bool,
    ) {
        let mut s = s1;
        while s > s0 {
            let size = self.car_size();
            if !keep_out
                .iter()
                .any(|k| s + size.0 > k.0 && s - size.0 < k.1)
            {
                let vd = self.rng.range(v_des.0, v_des.1);
                self.vehicle_on(chain, s, v.min(vd), vd, size, mobil, random_turns);
            }
            s -= size.0 + self.rng.range(gap.0, gap.1);
        }
    }

    fn parked_along(&mut self, lanes: &[u32], density: f64, keep_out: &[(V2, f64)]) {
        for &l in lanes {
            let lane = self.net.lane(l);
            let len = lane.path.length();
            let mut s = self.rng.range(2.0, 8.0);
            while s < len - 3.0 {
                let c = lane.path.point_at(s);
                let h = lane.path.heading_at(s);
                if self.rng.chance(density) && !keep_out.iter().any(|(p, r)| p.distance(c) < *r) {
                    let (len_c, w) = (self.rng.range(4.2, 5.0), self.rng.range(1.75, 1.95));
                    self.obstacles.push(ObstacleInit {
                        bbox: Obb::new(c, h, len_c, w),
                        kind: ObstacleKind::Parked,
                    });
                }
                s += self.rng.range(6.5, 9.0);
            }
        }
    }

    fn pedestrian(
        &mut self,
        crosswalk: usize,
        forward: bool,
        start_t: f64,
        speed: f64,
        offset: f64,
    ) {
        let id = 1000 + self.peds.len() as u32;
        self.peds.push(PedInit {
            id,
            crosswalk,
            forward,
            start_t,
            speed,
            offset,
        });
    }
}

/// The ego route along forward lane `lane` of a road, changing to `to_lane` at segment
/// `change_seg` (if given), to the end of the map.
fn road_route(map: &RoadMap, lane: usize, change: Option<(usize, usize)>) -> Vec<u32> {
    match change {
        None => map.chain(lane),
        Some((to_lane, seg)) => {
            let mut r: Vec<u32> = map.fwd[lane][..seg].iter().flatten().copied().collect();
            r.extend(map.fwd[to_lane][seg..].iter().flatten().copied());
            r
        }
    }
}

fn random_placement(rng: &mut Pcg32) -> (f64, V2) {
    (
        rng.range(-PI, PI),
        V2::new(rng.range(-500.0, 500.0), rng.range(-500.0, 500.0)),
    )
}

/// A light that is green now, turns yellow at `t_yellow` (scenario time), then red for `red` s.
fn light_turning_red(t_yellow: f64, red: f64) -> TrafficLight {
    let g = 40.0;
    TrafficLight {
        phases: vec![
            (g, LightState::Green),
            (g + 3.0, LightState::Yellow),
            (g + 3.0 + red, LightState::Red),
        ],
        offset: g - t_yellow,
    }
}

/// A light that is red now and turns green at `t_green` (scenario time).
fn light_turning_green(t_green: f64) -> TrafficLight {
    let r = 40.0;
    TrafficLight {
        phases: vec![
            (r, LightState::Red),
            (r + 40.0, LightState::Green),
            (r + 43.0, LightState::Yellow),
        ],
        offset: r - t_green,
    }
}

/// Generate scenario `kind` from `seed`.
pub fn generate(
    kind: ScenarioType,
    seed: u32,
    index: u32,
    name: String,
    ticks: usize,
) -> Result<Scenario, ScenarioError> {
    let mut rng = Pcg32::new(seed as u64, kind.index() as u64 + 1);
    let ego_size = (4.8, 1.9, 2.9);
    let (rot, shift) = random_placement(&mut rng);
    let horizon_len = ticks as f64 * DT;
    // Distance the ego may cover: the map must reach beyond it (plus the planning horizon).
    let need = |v: f64| 60.0 + v * (horizon_len + 2.0) + v * 8.0 + 40.0;

    use ScenarioType::*;
    let built = match kind {
        FollowingLaneWithLead
        | BehindLongVehicle
        | HighMagnitudeSpeed
        | NearMultipleVehicles
        | LowMagnitudeSpeed
        | HighLateralAcceleration
        | ChangingLane => road_scenario(kind, &mut rng, rot, shift, need),
        StoppingWithLead
        | StationaryInTraffic
        | WaitingForPedestrianToCross
        | TraversingPickupDropoff => street_scenario(kind, &mut rng, rot, shift, need),
        StartingLeftTurn | StartingRightTurn | TraversingTrafficLightIntersection => {
            intersection_scenario(kind, &mut rng, rot, shift, need)
        }
    };
    let (net, route, ego, parts) = built.map_err(|reason| ScenarioError::Generate {
        name: name.clone(),
        reason,
    })?;
    let (vehicles, pedestrians, obstacles, spawns) = parts;
    Ok(Scenario {
        name,
        index,
        kind,
        seed,
        ticks,
        net,
        route,
        ego: EgoInit {
            lane: ego.0,
            s: ego.1,
            v: ego.2,
            length: ego_size.0,
            width: ego_size.1,
            wheelbase: ego_size.2,
        },
        vehicles,
        pedestrians,
        obstacles,
        spawns,
    })
}

type Parts = (
    Vec<VehicleInit>,
    Vec<PedInit>,
    Vec<ObstacleInit>,
    Vec<Spawn>,
);
type Built = Result<(RoadNetwork, Vec<u32>, (u32, f64, f64), Parts), String>;

fn finish(g: Gen<'_>) -> Parts {
    (g.vehicles, g.peds, g.obstacles, g.spawns)
}

/// Open-road types: lanes in one or both directions, curves, lane drops, on-ramps.
fn road_scenario(
    kind: ScenarioType,
    rng: &mut Pcg32,
    rot: f64,
    shift: V2,
    need: impl Fn(f64) -> f64,
) -> Built {
    use ScenarioType::*;
    let (limit, n_fwd, n_back) = match kind {
        HighMagnitudeSpeed => (rng.range(22.0, 30.0), rng.int(2, 3) as usize, 0),
        NearMultipleVehicles => (
            rng.range(11.0, 16.0),
            3,
            if rng.chance(0.5) { 2 } else { 0 },
        ),
        LowMagnitudeSpeed => (rng.range(8.0, 13.0), rng.int(1, 2) as usize, 1),
        HighLateralAcceleration => (rng.range(13.0, 17.0), rng.int(1, 2) as usize, 0),
        ChangingLane => (
            rng.range(11.0, 17.0),
            2,
            if rng.chance(0.5) { 1 } else { 0 },
        ),
        _ => (rng.range(10.0, 17.0), rng.int(1, 2) as usize, 1),
    };
    let ego_v = match kind {
        LowMagnitudeSpeed => rng.range(1.5, 3.5),
        HighMagnitudeSpeed => limit * rng.range(0.85, 0.97),
        _ => limit * rng.range(0.7, 0.9),
    };
    let ego_s0 = 40.0;
    let mut spec = RoadSpec::new(ego_s0 + need(limit), n_fwd, n_back, limit);
    let variant = rng.int(0, 2);
    match kind {
        HighLateralAcceleration => {
            let r = rng.range(35.0, 70.0) * if rng.chance(0.5) { 1.0 } else { -1.0 };
            spec.curve = Some((ego_s0 + rng.range(30.0, 70.0), r, rng.range(1.3, 2.2)));
        }
        HighMagnitudeSpeed | FollowingLaneWithLead | NearMultipleVehicles if rng.chance(0.4) => {
            let r = rng.range(250.0, 600.0) * if rng.chance(0.5) { 1.0 } else { -1.0 };
            // A gentle curve, only on one-way roads (oncoming traffic on a curve trips the
            // straight-line TTC projection, in nuPlan as here).
            if n_back == 0 {
                spec.curve = Some((ego_s0 + rng.range(40.0, 120.0), r, rng.range(0.2, 0.5)));
            }
        }
        ChangingLane => {
            if variant == 0 {
                spec.lane_drop = Some(3 + rng.int(0, 1) as usize);
            } else if variant == 1 {
                spec.on_ramp = Some(2);
                spec.lane_drop = Some(4 + rng.int(0, 1) as usize);
            }
        }
        _ => {}
    }
    if kind == ChangingLane {
        spec.seg_len = 40.0;
    }
    let (net, map) = maps::road(&spec, rot, shift);
    let mut g = Gen {
        rng,
        net: &net,
        next_id: 0,
        vehicles: vec![],
        peds: vec![],
        obstacles: vec![],
        spawns: vec![],
    };

    // Ego lane and route.
    let (ego_lane, route, ego_chain, ego_s) = match kind {
        ChangingLane => {
            let seg_s = |k: usize| map.bounds[k];
            if variant == 1 {
                // Start on the on-ramp, merge left from the acceleration lane.
                let ramp = map.ramp.unwrap();
                let mut chain = vec![ramp];
                chain.extend(map.chain(0));
                let k = 2 + 1;
                let mut route = vec![ramp];
                route.extend(road_route(&map, 0, Some((1, k))));
                (0usize, route, chain, 15.0)
            } else {
                // Start in lane 0 (dropping or not) and change left one segment after the ego's
                // position at the scenario start.
                let s = ego_s0;
                let at0 = s + ego_v * 2.0;
                let k = map.segment_at(at0) + 1;
                let k = k.min(map.bounds.len() - 2);
                let _ = seg_s;
                (0usize, road_route(&map, 0, Some((1, k))), map.chain(0), s)
            }
        }
        HighMagnitudeSpeed | NearMultipleVehicles => {
            let l = g.rng.int(0, n_fwd as i64 - 1) as usize;
            (l, map.chain(l), map.chain(l), ego_s0)
        }
        _ => {
            let l = g.rng.int(0, n_fwd as i64 - 1) as usize;
            (l, map.chain(l), map.chain(l), ego_s0)
        }
    };
    let _ = ego_lane;
    let (ei, es) = chain_at(&net, &ego_chain, ego_s).ok_or("ego start off the map")?;
    let ego = (ego_chain[ei], es, ego_v);
    let ego_keep = [(ego_s - 12.0, ego_s + 8.0)];
    let road_len = chain_len(&net, &map.chain(n_fwd - 1));

    // Leads.
    match kind {
        FollowingLaneWithLead | HighLateralAcceleration => {
            let gap = g.rng.range(20.0, 40.0);
            let vd = ego_v * g.rng.range(0.75, 0.95);
            let size = g.car_size();
            g.vehicle_on(&ego_chain, ego_s + gap, vd, vd, size, false, false);
        }
        BehindLongVehicle => {
            let gap = g.rng.range(18.0, 35.0);
            let vd = ego_v * g.rng.range(0.7, 0.9);
            let len = g.rng.range(10.0, 16.0);
            if let Some(i) = g.vehicle_on(
                &ego_chain,
                ego_s + gap + len * 0.5,
                vd,
                vd,
                (len, 2.55),
                false,
                false,
            ) {
                g.vehicles[i].idm.a = 0.9;
            }
        }
        LowMagnitudeSpeed => {
            let gap = g.rng.range(8.0, 15.0);
            let vd = g.rng.range(1.5, 3.5);
            let size = g.car_size();
            g.vehicle_on(&ego_chain, ego_s + gap, vd, vd, size, false, false);
            g.fill(
                &ego_chain,
                ego_s + gap + 10.0,
                ego_s + gap + 80.0,
                (3.0, 8.0),
                vd,
                (vd * 0.9, vd * 1.1),
                &[],
                false,
                false,
            );
        }
        _ => {}
    }
    // Background traffic in every forward lane and the oncoming lanes.
    let (gap, vfac) = match kind {
        NearMultipleVehicles => ((6.0, 16.0), (0.55, 0.8)),
        HighMagnitudeSpeed => ((30.0, 90.0), (0.8, 1.0)),
        LowMagnitudeSpeed => ((6.0, 20.0), (0.2, 0.5)),
        ChangingLane => ((14.0, 40.0), (0.6, 0.9)),
        _ => ((20.0, 70.0), (0.7, 0.95)),
    };
    let mobil = matches!(
        kind,
        HighMagnitudeSpeed | NearMultipleVehicles | FollowingLaneWithLead
    );
    for i in 0..n_fwd {
        let chain = map.chain(i);
        let same = map.chain(i) == ego_chain || (kind == ChangingLane && i == 0);
        let keep: Vec<(f64, f64)> = if same || kind == ChangingLane {
            // Keep the ego's own lane clear behind and around the ego; leads come from above.
            vec![(ego_s - 15.0, ego_s + if same { 200.0 } else { 10.0 })]
        } else {
            ego_keep.to_vec()
        };
        let s_end = chain_len(&net, &chain).min(road_len) - 20.0;
        let (vlo, vhi) = (limit * vfac.0, limit * vfac.1);
        if same && !matches!(kind, NearMultipleVehicles | HighMagnitudeSpeed) {
            continue;
        }
        g.fill(
            &chain,
            5.0,
            s_end,
            gap,
            vlo,
            (vlo, vhi),
            &keep,
            mobil,
            false,
        );
    }
    if kind == NearMultipleVehicles || kind == HighMagnitudeSpeed {
        // Someone ahead in the ego lane at a safe gap.
        let vd = limit * g.rng.range(vfac.0, vfac.1);
        let size = g.car_size();
        let gap = (ego_v * 1.8).max(15.0) + g.rng.range(0.0, 20.0);
        g.vehicle_on(
            &ego_chain,
            ego_s + gap,
            vd.min(ego_v),
            vd,
            size,
            mobil,
            false,
        );
    }
    for j in 0..n_back {
        let chain: Vec<u32> = map.back[j].iter().flatten().copied().collect();
        let len = chain_len(&net, &chain);
        let vd = (limit * vfac.0, limit * vfac.1);
        g.fill(
            &chain,
            5.0,
            len - 10.0,
            (gap.0 + 10.0, gap.1 + 30.0),
            vd.0,
            vd,
            &[],
            false,
            false,
        );
        g.spawns.push(Spawn {
            lane: chain[0],
            rate: 0.08,
            v: vd.0,
        });
    }
    for i in 0..n_fwd {
        if let Some(first) = map.fwd[i].iter().flatten().next()
            && net.lane(*first).predecessors.is_empty()
            && kind != LowMagnitudeSpeed
        {
            g.spawns.push(Spawn {
                lane: *first,
                rate: 0.05,
                v: limit * vfac.0,
            });
        }
    }
    Ok((net.clone(), route, ego, finish(g)))
}

/// Urban street types: a two-way street with a shoulder and a mid-block crosswalk (signalised
/// for the queue types).
fn street_scenario(
    kind: ScenarioType,
    rng: &mut Pcg32,
    rot: f64,
    shift: V2,
    need: impl Fn(f64) -> f64,
) -> Built {
    use ScenarioType::*;
    let limit = rng.range(9.0, 14.0);
    let n_fwd = rng.int(1, 2) as usize;
    let ego_s0 = 40.0;
    let ego_v = match kind {
        StationaryInTraffic => 0.0,
        TraversingPickupDropoff => limit * rng.range(0.5, 0.7),
        _ => limit * rng.range(0.7, 0.9),
    };
    let mut spec = RoadSpec::new(ego_s0 + need(limit).max(250.0), n_fwd, 1, limit);
    spec.shoulder = true;
    let ego_at_t0 = ego_s0 + ego_v * 2.0;
    // Crosswalk placement and its light, per type.
    let (cw_s, light) = match kind {
        StoppingWithLead => {
            // The lead reaches the stop line around t = 5–8 s; yellow well before.
            let s = ego_at_t0 + 25.0 + ego_v * rng.range(5.0, 7.5);
            (s, Some(light_turning_red(rng.range(0.5, 2.5), 60.0)))
        }
        StationaryInTraffic => {
            let s = ego_s0 + rng.range(15.0, 30.0);
            (s, Some(light_turning_green(rng.range(6.0, 11.0))))
        }
        WaitingForPedestrianToCross => (ego_at_t0 + rng.range(35.0, 60.0), None),
        _ => (ego_at_t0 + rng.range(120.0, 160.0), None),
    };
    spec.crosswalk = Some((cw_s, light));
    let (net, map) = maps::road(&spec, rot, shift);
    let mut g = Gen {
        rng,
        net: &net,
        next_id: 0,
        vehicles: vec![],
        peds: vec![],
        obstacles: vec![],
        spawns: vec![],
    };
    let lane = if n_fwd == 2 && kind != TraversingPickupDropoff {
        g.rng.int(0, 1) as usize
    } else {
        0
    };
    let chain = map.chain(lane);
    let route = chain.clone();
    let stop_line = cw_s - 1.5 - 2.0;
    let mut ego_s = ego_s0;
    match kind {
        StoppingWithLead => {
            let gap = g.rng.range(18.0, 30.0);
            let size = g.car_size();
            g.vehicle_on(&chain, ego_s + gap, ego_v, ego_v * 1.05, size, false, false);
        }
        StationaryInTraffic => {
            // A queue at the red light, the ego 2–4 vehicles back.
            let k = g.rng.int(1, 3);
            let mut s = stop_line - 2.5;
            for _ in 0..k {
                let size = g.car_size();
                s -= size.0 * 0.5;
                g.vehicle_on(&chain, s, 0.0, limit * 0.9, size, false, false);
                s -= size.0 * 0.5 + g.rng.range(2.3, 3.0);
            }
            ego_s = s - 2.4;
            let size = g.car_size();
            let back = ego_s - 2.4 - g.rng.range(2.5, 3.0) - size.0 * 0.5;
            g.vehicle_on(&chain, back, 0.0, limit * 0.9, size, false, false);
        }
        WaitingForPedestrianToCross => {
            let cw = map.crosswalk.unwrap();
            let n = g.rng.int(1, 3);
            for i in 0..n {
                let t0 = g.rng.range(-1.0, 1.5) + i as f64 * g.rng.range(0.5, 2.0);
                let speed = g.rng.range(1.0, 1.5);
                let off = g.rng.range(-1.2, 1.2);
                let fwd = g.rng.chance(0.7);
                g.pedestrian(cw, fwd, t0, speed, off);
            }
        }
        TraversingPickupDropoff => {
            // A vehicle stopped at the kerb in the ego lane, picking someone up.
            let gap = g.rng.range(25.0, 45.0) + ego_v * 2.0;
            let size = g.car_size();
            let hold = g.rng.range(3.0, 7.0);
            if let Some(i) = g.vehicle_on(&chain, ego_s + gap, 0.0, limit * 0.8, size, false, false)
            {
                g.vehicles[i].hold_until = Some(hold);
            }
        }
        _ => {}
    }
    let (ei, es) = chain_at(&net, &chain, ego_s).ok_or("ego start off the map")?;
    let ego = (chain[ei], es, ego_v);
    // Other forward lane and oncoming traffic.
    if n_fwd == 2 {
        let other = map.chain(1 - lane);
        let len = chain_len(&net, &other);
        let v = if kind == StationaryInTraffic {
            0.0
        } else {
            limit * 0.8
        };
        g.fill(
            &other,
            5.0,
            len - 20.0,
            (12.0, 45.0),
            v,
            (limit * 0.7, limit * 0.95),
            &[(ego_s - 8.0, ego_s + 8.0)],
            false,
            false,
        );
    }
    let back: Vec<u32> = map.back[0].iter().flatten().copied().collect();
    let blen = chain_len(&net, &back);
    g.fill(
        &back,
        5.0,
        blen - 10.0,
        (25.0, 70.0),
        limit * 0.8,
        (limit * 0.7, limit * 0.95),
        &[],
        false,
        false,
    );
    g.spawns.push(Spawn {
        lane: back[0],
        rate: 0.06,
        v: limit * 0.8,
    });
    // Parked cars on the shoulder, and a pedestrian or two at the crosswalk in other types.
    let cw = map.crosswalk.unwrap();
    let cw_c = net.crosswalks[cw]
        .path
        .point_at(net.crosswalks[cw].path.length() * 0.5);
    let shoulder = map.shoulder.clone();
    let density = if kind == TraversingPickupDropoff {
        0.75
    } else {
        0.35
    };
    g.parked_along(&shoulder, density, &[(cw_c, 14.0)]);
    if kind == TraversingPickupDropoff {
        for _ in 0..g.rng.int(0, 2) {
            let t0 = g.rng.range(0.0, 10.0);
            let sp = g.rng.range(1.0, 1.4);
            let fwd = g.rng.chance(0.5);
            g.pedestrian(cw, fwd, t0, sp, 0.0);
        }
    }
    Ok((net.clone(), route, ego, finish(g)))
}

/// Intersection types: the ego turns left, right or goes straight at a signalised four-way.
fn intersection_scenario(
    kind: ScenarioType,
    rng: &mut Pcg32,
    rot: f64,
    shift: V2,
    need: impl Fn(f64) -> f64,
) -> Built {
    use ScenarioType::*;
    let n = rng.int(2, 3) as usize;
    let limit = rng.range(10.0, 14.0);
    let green = rng.range(9.0, 12.0);
    let (yellow, all_red) = (3.0, 1.5);
    let phase = green + yellow + all_red;
    // Ego on arm 0. Either it arrives on green, or it waits at red and gets green at t_g.
    let arrive_on_green = rng.chance(0.5);
    let t_green = if arrive_on_green {
        rng.range(-6.0, -1.0)
    } else {
        rng.range(1.0, 5.0)
    };
    // Arm 0's green starts at cycle time 0: offset so that t_green maps to 0.
    let offset = (-t_green).rem_euclid(4.0 * phase);
    let movement = match kind {
        StartingLeftTurn => 0,
        StartingRightTurn => 2,
        _ => 1,
    };
    let exit_len = (
        IntersectionMap::exit_arm(0, movement),
        need(limit).max(110.0),
    );
    let spec = IntersectionSpec {
        n_lanes: n,
        width: 3.5,
        limit,
        arm_len: 110.0,
        exit_len: Some(exit_len),
        green,
        yellow,
        all_red,
        offset,
    };
    let (net, map) = maps::intersection(&spec, rot, shift);
    let mut g = Gen {
        rng,
        net: &net,
        next_id: 0,
        vehicles: vec![],
        peds: vec![],
        obstacles: vec![],
        spawns: vec![],
    };
    let (lane, movement) = match kind {
        StartingLeftTurn => (0usize, 0usize),
        StartingRightTurn => (n - 1, 2),
        _ => (if n == 3 { g.rng.int(1, 2) as usize } else { 1 }, 1),
    };
    let conn = map
        .connector(0, lane, movement)
        .ok_or("no connector for the movement")?;
    let exit = IntersectionMap::exit_arm(0, movement);
    let exit_lane = map.exit_lane(lane, movement);
    let mut route = map.inc[0][lane].clone();
    route.push(conn);
    route.extend(map.out[exit][exit_lane].iter().copied());
    let approach = map.inc[0][lane].clone();
    let app_len = chain_len(&net, &approach);
    let (ego_s, ego_v) = if arrive_on_green {
        let v = limit * g.rng.range(0.55, 0.8);
        (app_len - g.rng.range(10.0, 30.0) - v * 2.0, v)
    } else {
        // Waiting in the queue (or rolling up to it).
        (app_len - 3.0 - 2.4 - g.rng.range(0.0, 12.0), 0.0)
    };
    let mut ego_s = ego_s;
    // Vehicles ahead of the ego in its lane when waiting.
    if !arrive_on_green && g.rng.chance(0.6) {
        let size = g.car_size();
        let s = app_len - 3.0 - size.0 * 0.5;
        let plan_start = &approach;
        g.vehicle_on(plan_start, s, 0.0, limit * 0.85, size, false, false);
        if let Some(v) = g.vehicles.last_mut() {
            // It makes the same movement as the ego.
            let mut p: Vec<u32> = vec![v.plan[0], conn];
            p.extend(map.out[exit][exit_lane].iter().copied());
            v.plan = p;
        }
        ego_s = ego_s.min(s - size.0 * 0.5 - 2.5 - 2.4);
    }
    let (ei, es) = chain_at(&net, &approach, ego_s.max(1.0)).ok_or("ego start off the map")?;
    let ego = (approach[ei], es, ego_v);
    // Traffic on every arm: queues on red arms, flow on green, random movements.
    for a in 0..4 {
        for i in 0..n {
            let chain = map.inc[a][i].clone();
            let len = chain_len(&net, &chain);
            let keep: Vec<(f64, f64)> = if a == 0 && i == lane {
                vec![(0.0, len)]
            } else {
                vec![]
            };
            let v = if a == 0 && arrive_on_green {
                limit * 0.6
            } else {
                0.0
            };
            let start = if v == 0.0 {
                len - 3.0 - 2.5
            } else {
                len - 15.0
            };
            g.fill(
                &chain,
                5.0,
                start,
                (3.0, 25.0),
                v,
                (limit * 0.75, limit * 0.95),
                &keep,
                false,
                true,
            );
        }
        for j in 0..n {
            let chain = map.out[a][j].clone();
            let len = chain_len(&net, &chain);
            let keep: Vec<(f64, f64)> = if a == exit && j == exit_lane {
                vec![(0.0, 45.0)]
            } else {
                vec![]
            };
            g.fill(
                &chain,
                10.0,
                len - 15.0,
                (20.0, 60.0),
                limit * 0.8,
                (limit * 0.75, limit * 0.95),
                &keep,
                false,
                false,
            );
        }
        for i in 0..n {
            let first = map.inc[a][i][0];
            g.spawns.push(Spawn {
                lane: first,
                rate: 0.06,
                v: limit * 0.75,
            });
        }
    }
    // Ensure vehicles that start in the ego's lane (none) and make sure spawned plans turn
    // legally: `extend` with random successors already picks a movement the lane allows.
    // Pedestrians on some crosswalks.
    let n_peds = g.rng.int(0, 3);
    for _ in 0..n_peds {
        let cw = map.crosswalks[g.rng.int(0, 3) as usize];
        let t0 = g.rng.range(-2.0, 12.0);
        let sp = g.rng.range(1.0, 1.5);
        let off = g.rng.range(-1.0, 1.0);
        let fwd = g.rng.chance(0.5);
        g.pedestrian(cw, fwd, t0, sp, off);
    }
    let _ = (FRAC_PI_2, left(0.0));
    Ok((net.clone(), route, ego, finish(g)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_type_generates_deterministically() {
        for t in ScenarioType::ALL {
            for seed in 0..5 {
                let a = generate(t, seed, 0, "x".into(), 150).unwrap();
                let b = generate(t, seed, 0, "x".into(), 150).unwrap();
                assert_eq!(a.route, b.route);
                assert_eq!(a.vehicles.len(), b.vehicles.len());
                assert!(!a.route.is_empty());
                assert!(
                    a.route.contains(&a.ego.lane),
                    "{}: ego lane {} not on route {:?}",
                    t.name(),
                    a.ego.lane,
                    a.route
                );
                for v in &a.vehicles {
                    assert!(v.s >= 0.0 && v.s <= a.net.lane(v.plan[0]).path.length() + 1e-6);
                }
            }
        }
    }

    #[test]
    fn names_round_trip() {
        for t in ScenarioType::ALL {
            assert_eq!(ScenarioType::from_name(t.name()), Some(t));
        }
    }
}
