//! Builders for tests and tools of every crate: a small valid scene, byte-patterned messages
//! and a seeded generator.

use bytemuck::Pod;

use crate::caps::*;
use crate::enums::*;
use crate::messages::*;

/// A message whose every byte is set from `seed` and its offset. Every byte is below 0x7f, so
/// every float in it is finite and `PartialEq` compares the samples field for field.
pub fn patterned<T: Pod>(seed: u8) -> Box<T> {
    let mut v: Box<T> = bytemuck::allocation::zeroed_box();
    for (i, b) in bytemuck::bytes_of_mut(&mut *v).iter_mut().enumerate() {
        *b = ((i as u32).wrapping_mul(31).wrapping_add(seed as u32 * 7) % 0x7f) as u8;
    }
    v
}

/// A valid scene at `t_ns`: the ego at 10 m/s along +x on a straight two-lane road, a lead
/// vehicle 20 m ahead and a vehicle in the left lane.
pub fn valid_scene(t_ns: i64) -> Box<SceneInput> {
    let mut s: Box<SceneInput> = bytemuck::allocation::zeroed_box();
    for k in 0..HISTORY {
        s.history_time_ns[k] = t_ns - (HISTORY - 1 - k) as i64 * DT_NS;
    }
    let at = |k: usize, x0: f32, y: f32, v: f32| AgentState {
        x: x0 - (HISTORY - 1 - k) as f32 * DT * v,
        y,
        yaw: 0.0,
        vx: v,
        vy: 0.0,
    };
    s.ego.length = 4.8;
    s.ego.width = 1.9;
    s.ego.wheelbase = 2.9;
    s.ego.valid = (1u32 << HISTORY) - 1;
    for k in 0..HISTORY {
        s.ego.history[k] = at(k, 0.0, 0.0, 10.0);
    }
    s.num_agents = 2;
    for (i, (x, y, v)) in [(20.0, 0.0, 8.0), (5.0, 3.5, 12.0)].into_iter().enumerate() {
        let a = &mut s.agents[i];
        a.id = 100 + i as u32;
        a.kind = AgentKind::Vehicle as u8;
        a.length = 4.5;
        a.width = 1.8;
        a.valid = (1u32 << HISTORY) - 1;
        for k in 0..HISTORY {
            a.history[k] = at(k, x, y, v);
        }
    }
    let mut n = 0;
    for (lane, y) in [(1u32, 0.0f32), (2, 3.5)] {
        for j in 0..50 {
            let p = &mut s.lane_points[n];
            p.x = -40.0 + 4.0 * j as f32;
            p.y = y;
            p.lane_id = lane;
            p.half_width = 1.75;
            p.speed_limit = 15.0;
            p.flags = if lane == 1 { lane_flags::ROUTE } else { 0 };
            if j == 49 {
                p.flags |= lane_flags::LANE_END;
            }
            p.light = LightState::None as u8;
            p.kind = LaneKind::Lane as u8;
            n += 1;
        }
    }
    s.num_lane_points = n as u32;
    s.num_route = 1;
    s.route[0] = 1;
    s.has_goal = 1;
    s.goal = [150.0, 0.0];
    s
}

/// SplitMix64: a small deterministic generator for random weights, test inputs and fault
/// schedules. Our own, so a seeded stream never changes with a crate's version.
#[derive(Debug, Clone)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }
    /// Uniform in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }
    /// Uniform in `lo..=hi`.
    pub fn range(&mut self, lo: u32, hi: u32) -> u32 {
        lo + self.below((hi - lo + 1) as usize) as u32
    }
    /// Fisher–Yates shuffle.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            v.swap(i, self.below(i + 1));
        }
    }
}

/// A global allocator that counts this thread's allocations while [`counted`] runs (other
/// threads, such as the test harness's, are not counted): how the tests prove that a hot path
/// allocates nothing. A test binary installs it with
/// `#[global_allocator] static A: CountingAlloc = CountingAlloc;`.
pub struct CountingAlloc;

thread_local! {
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    static ALLOCATIONS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

fn count_one() {
    // `try_with`: the thread-locals may be gone while a thread is torn down.
    if COUNTING.try_with(|o| o.get()).unwrap_or(false) {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
    }
}

// SAFETY: every call is passed on to the system allocator unchanged.
unsafe impl std::alloc::GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, l: std::alloc::Layout) -> *mut u8 {
        count_one();
        unsafe { std::alloc::System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: std::alloc::Layout) {
        unsafe { std::alloc::System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: std::alloc::Layout, n: usize) -> *mut u8 {
        count_one();
        unsafe { std::alloc::System.realloc(p, l, n) }
    }
}

/// Allocations (and reallocations) of this thread during `f`, with [`CountingAlloc`]
/// installed (0 without it: check that it counts before trusting a 0).
pub fn counted(f: impl FnOnce()) -> u64 {
    ALLOCATIONS.with(|c| c.set(0));
    COUNTING.with(|o| o.set(true));
    f();
    COUNTING.with(|o| o.set(false));
    ALLOCATIONS.with(|c| c.get())
}

/// A straight plan at 10 m/s along +x from `x0`, starting at `t0` (scene time, ns), for plan
/// `id` on snapshot `seq`.
pub fn straight_plan(id: u64, seq: u64, t0: i64, x0: f32) -> Box<Plan> {
    let mut p: Box<Plan> = bytemuck::allocation::zeroed_box();
    p.plan_id = id;
    p.snapshot_seq = seq;
    p.status = PlanStatus::Ok as u8;
    p.trajectory.t0_ns = t0;
    p.trajectory.num_points = TRAJ_POINTS as u32;
    for (i, q) in p.trajectory.points.iter_mut().enumerate() {
        let t = i as f32 * DT;
        *q = TrajPoint {
            t,
            x: x0 + 10.0 * t,
            v: 10.0,
            ..Default::default()
        };
    }
    p
}
