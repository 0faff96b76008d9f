//! Filling a [`SceneInput`] from a world, the same way for every scene source (the simulator,
//! the CommonRoad reader, a vehicle integration): the source decides *what* is in its world;
//! [`SceneBuilder`] writes it in the contract's layout — history times and validity bits,
//! velocities from speed and heading, the nearest agents first, each lane's run of points
//! within range with its last point flagged, the route restricted to the lanes present, and the
//! capacities respected.

use crate::caps::*;
use crate::enums::*;
use crate::messages::*;

/// A road user's pose at one step, scene frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    /// Heading, rad, in `[-π, π]` (each world wraps its angles its own way; the builder
    /// writes them as given).
    pub yaw: f64,
    /// Speed along the heading, m/s.
    pub v: f64,
}

impl Pose {
    /// The contract's state: position, heading, velocity from speed and heading.
    pub fn state(&self) -> AgentState {
        AgentState {
            x: self.x as f32,
            y: self.y as f32,
            yaw: self.yaw as f32,
            vx: (self.v * self.yaw.cos()) as f32,
            vy: (self.v * self.yaw.sin()) as f32,
        }
    }
}

/// What a lane's points carry besides their position and width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneDesc {
    pub id: u32,
    pub speed_limit: f32,
    /// `lane_flags` (ROUTE, INTERSECTION, STOP_LINE; LANE_END is set by the builder).
    pub flags: u8,
    pub light: LightState,
    pub kind: LaneKind,
}

/// What [`SceneBuilder::lane`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneAdded {
    /// Its run of points within range was written (possibly cut at the capacity).
    Added,
    /// No point of it lies within range.
    OutOfRange,
    /// The scene has no room for another lane: stop adding lanes.
    Full,
}

/// Euclidean distance, computed as `sqrt(dx² + dy²)` (glam's `distance`, so scenes built
/// before this builder existed are reproduced bit for bit).
pub fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    (dx * dx + dy * dy).sqrt()
}

/// Sort candidates `(group, key, index)` the way scenes order lanes and agents: by group, then
/// key (route position or distance), then index — so equal keys never depend on input order.
pub fn order<T: Copy + Ord>(items: &mut [(u8, f64, T)]) {
    items.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)));
}

/// The indices of the `cap` items nearest to `p` within `range`, nearest first (ties: index).
pub fn nearest(
    p: [f64; 2],
    range: f64,
    cap: usize,
    items: impl IntoIterator<Item = (usize, [f64; 2])>,
) -> Vec<usize> {
    let mut near: Vec<(u8, f64, usize)> = items
        .into_iter()
        .filter_map(|(i, q)| {
            let d = distance(p, q);
            (d <= range).then_some((0, d, i))
        })
        .collect();
    order(&mut near);
    near.truncate(cap);
    near.into_iter().map(|(_, _, i)| i).collect()
}

/// Writes one scene into a `SceneInput` (overwritten entirely by [`SceneBuilder::new`]).
pub struct SceneBuilder<'a> {
    out: &'a mut SceneInput,
    ego: [f64; 2],
    lanes: Vec<u32>,
}

impl<'a> SceneBuilder<'a> {
    /// A scene at time `now_ns` of episode `episode`; history step `k` is at
    /// `now − (HISTORY − 1 − k)·DT`.
    pub fn new(out: &'a mut SceneInput, now_ns: i64, episode: u32) -> Self {
        *out = bytemuck::Zeroable::zeroed();
        for k in 0..HISTORY {
            out.history_time_ns[k] = now_ns.saturating_sub((HISTORY - 1 - k) as i64 * DT_NS);
        }
        out.episode = episode;
        Self {
            out,
            ego: [0.0; 2],
            lanes: Vec::new(),
        }
    }

    /// The time of history step `k`, ns.
    pub fn history_time_ns(&self, k: usize) -> i64 {
        self.out.history_time_ns[k]
    }

    /// The ego: its size, current acceleration and steering, and its poses `hist` (oldest first,
    /// the last being now; at most `HISTORY` are used, and fewer leave the earliest steps
    /// invalid). `hist` must not be empty.
    pub fn ego(&mut self, size: [f64; 3], accel: f64, steer: f64, hist: &[Pose]) {
        let e = &mut self.out.ego;
        e.length = size[0] as f32;
        e.width = size[1] as f32;
        e.wheelbase = size[2] as f32;
        e.accel = accel as f32;
        e.steer = steer as f32;
        let n = hist.len().min(HISTORY);
        let pad = HISTORY - n;
        for (j, p) in hist[hist.len() - n..].iter().enumerate() {
            e.history[pad + j] = p.state();
            e.valid |= 1 << (pad + j);
        }
        if let Some(now) = hist.last() {
            self.ego = [now.x, now.y];
        }
    }

    /// The ego's current position (after [`Self::ego`]).
    pub fn ego_position(&self) -> [f64; 2] {
        self.ego
    }

    /// Add a road user with its pose at each history step (`None`: not recorded then). Returns
    /// `false` (and adds nothing) when the scene holds `MAX_AGENTS` already.
    pub fn agent(
        &mut self,
        id: u32,
        kind: AgentKind,
        size: [f64; 2],
        mut at: impl FnMut(usize) -> Option<Pose>,
    ) -> bool {
        let n = self.out.num_agents as usize;
        if n >= MAX_AGENTS {
            return false;
        }
        let a = &mut self.out.agents[n];
        a.id = id;
        a.kind = kind as u8;
        a.length = size[0] as f32;
        a.width = size[1] as f32;
        for k in 0..HISTORY {
            if let Some(p) = at(k) {
                a.history[k] = p.state();
                a.valid |= 1 << k;
            }
        }
        self.out.num_agents += 1;
        true
    }

    /// Add the contiguous run of `points` that lies within `range` of the ego (from the first
    /// to the last point in range), cut at the lane-point capacity; its last point gets
    /// `LANE_END`. `half_width(k)` is the lane's half width at point `k`.
    pub fn lane(
        &mut self,
        lane: &LaneDesc,
        points: &[[f64; 2]],
        half_width: impl Fn(usize) -> f32,
        range: f64,
    ) -> LaneAdded {
        let np = self.out.num_lane_points as usize;
        if np >= MAX_LANE_POINTS {
            return LaneAdded::Full;
        }
        let inside = |p: &[f64; 2]| distance(*p, self.ego) <= range;
        let (Some(first), Some(last)) = (
            points.iter().position(inside),
            points.iter().rposition(inside),
        ) else {
            return LaneAdded::OutOfRange;
        };
        let take = (last - first + 1).min(MAX_LANE_POINTS - np);
        if take < 2 && last > first {
            return LaneAdded::Full;
        }
        for (j, k) in (first..first + take).enumerate() {
            let p = points[k];
            let end = if j + 1 == take {
                lane_flags::LANE_END
            } else {
                0
            };
            self.out.lane_points[np + j] = LanePoint {
                x: p[0] as f32,
                y: p[1] as f32,
                lane_id: lane.id,
                half_width: half_width(k),
                speed_limit: lane.speed_limit,
                flags: lane.flags | end,
                light: lane.light as u8,
                kind: lane.kind as u8,
                ..bytemuck::Zeroable::zeroed()
            };
        }
        self.out.num_lane_points += take as u32;
        self.lanes.push(lane.id);
        LaneAdded::Added
    }

    /// The route: the lanes of `ids` (in order) that the scene's lane points hold, up to
    /// `MAX_ROUTE`.
    pub fn route(&mut self, ids: &[u32]) {
        let mut n = 0;
        for &r in ids {
            if n < MAX_ROUTE && self.lanes.contains(&r) {
                self.out.route[n] = r;
                n += 1;
            }
        }
        self.out.num_route = n as u32;
    }

    /// The goal position.
    pub fn goal(&mut self, p: [f64; 2]) {
        self.out.has_goal = 1;
        self.out.goal = [p[0] as f32, p[1] as f32];
    }

    /// Add a static obstacle; `false` when the scene holds `MAX_OBSTACLES` already.
    pub fn obstacle(&mut self, o: Obstacle) -> bool {
        let n = self.out.num_obstacles as usize;
        if n >= MAX_OBSTACLES {
            return false;
        }
        self.out.obstacles[n] = o;
        self.out.num_obstacles += 1;
        true
    }

    /// The scene written so far.
    pub fn scene(&self) -> &SceneInput {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lane(id: u32) -> LaneDesc {
        LaneDesc {
            id,
            speed_limit: 15.0,
            flags: lane_flags::ROUTE,
            light: LightState::None,
            kind: LaneKind::Lane,
        }
    }

    #[test]
    fn ego_history_pads_the_front_and_velocity_follows_heading() {
        let mut s: Box<SceneInput> = crate::boxed_zeroed();
        let mut b = SceneBuilder::new(&mut s, 5_000_000_000, 3);
        let hist = [
            Pose {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
                v: 2.0,
            },
            Pose {
                x: 0.2,
                y: 0.0,
                yaw: std::f64::consts::PI,
                v: 2.0,
            },
        ];
        b.ego([4.8, 1.9, 2.9], 0.5, 0.0, &hist);
        assert_eq!(b.ego_position(), [0.2, 0.0]);
        assert_eq!(s.episode, 3);
        assert_eq!(s.history_time_ns[HISTORY - 1], 5_000_000_000);
        assert_eq!(s.history_time_ns[0], 5_000_000_000 - 20 * DT_NS);
        // Only the last two steps are valid.
        assert_eq!(s.ego.valid, 0b11 << (HISTORY - 2));
        let now = s.ego.history[HISTORY - 1];
        // Heading π: velocity points backwards along x.
        assert!((now.yaw.abs() - std::f32::consts::PI).abs() < 1e-6);
        assert!((now.vx + 2.0).abs() < 1e-5 && now.vy.abs() < 1e-5);
    }

    #[test]
    fn lanes_keep_their_run_in_range_and_stop_when_full() {
        let mut s: Box<SceneInput> = crate::boxed_zeroed();
        let mut b = SceneBuilder::new(&mut s, 0, 0);
        b.ego(
            [4.8, 1.9, 2.9],
            0.0,
            0.0,
            &[Pose {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
                v: 0.0,
            }],
        );
        // Points at x = −200, −198, … 200: only |x| ≤ 10 are within range.
        let pts: Vec<[f64; 2]> = (-100..=100).map(|i| [2.0 * i as f64, 0.0]).collect();
        assert_eq!(b.lane(&lane(1), &pts, |_| 1.75, 10.0), LaneAdded::Added);
        assert_eq!(s.num_lane_points, 11);
        assert_eq!(s.lane_points[0].x, -10.0);
        assert_eq!(
            s.lane_points[10].flags,
            lane_flags::ROUTE | lane_flags::LANE_END
        );
        let far: Vec<[f64; 2]> = vec![[100.0, 0.0], [102.0, 0.0]];
        let mut b = SceneBuilder::new(&mut s, 0, 0);
        b.ego(
            [4.8, 1.9, 2.9],
            0.0,
            0.0,
            &[Pose {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
                v: 0.0,
            }],
        );
        assert_eq!(
            b.lane(&lane(2), &far, |_| 1.75, 10.0),
            LaneAdded::OutOfRange
        );
        // Fill to one point short of the capacity: the next lane of 2+ points does not fit.
        let long: Vec<[f64; 2]> = (0..MAX_LANE_POINTS - 1)
            .map(|i| [i as f64 * 0.001, 0.0])
            .collect();
        assert_eq!(b.lane(&lane(3), &long, |_| 1.75, 10.0), LaneAdded::Added);
        assert_eq!(b.lane(&lane(4), &pts, |_| 1.75, 10.0), LaneAdded::Full);
        b.route(&[9, 4, 3]);
        assert_eq!((s.num_route, s.route[0]), (1, 3));
    }

    #[test]
    fn nearest_orders_by_distance_then_index() {
        let items = [
            (0, [5.0, 0.0]),
            (1, [1.0, 0.0]),
            (2, [0.0, 1.0]),
            (3, [50.0, 0.0]),
        ];
        assert_eq!(nearest([0.0, 0.0], 10.0, 8, items), vec![1, 2, 0]);
        assert_eq!(nearest([0.0, 0.0], 10.0, 1, items), vec![1]);
    }
}
