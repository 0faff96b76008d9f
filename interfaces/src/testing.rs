//! Builders for tests of every crate: a small valid scene and byte-patterned messages.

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
