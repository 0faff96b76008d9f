//! The drivable area: the union of lane (and connector) corridors — centre-line segments
//! widened by their half-widths — of a scene.

use glam::Vec2;
use vigil_interfaces::{LaneKind, LanePoint, lane_flags};

/// Distance of `p` outside the drivable area, metres (≤ 0 inside). `INFINITY` without lanes.
/// Only segments whose corridor can contain `p` are measured exactly.
pub fn outside_distance(lanes: &[LanePoint], p: Vec2) -> f32 {
    let mut best = f32::INFINITY;
    for j in 0..lanes.len() {
        let a = &lanes[j];
        if a.kind == LaneKind::Crosswalk as u8 {
            continue;
        }
        let pa = Vec2::new(a.x, a.y);
        let seg_end = a.flags & lane_flags::LANE_END == 0
            && j + 1 < lanes.len()
            && lanes[j + 1].lane_id == a.lane_id;
        let d = if seg_end {
            let b = &lanes[j + 1];
            let pb = Vec2::new(b.x, b.y);
            let ab = pb - pa;
            let len2 = ab.length_squared();
            let u = if len2 > 0.0 {
                ((p - pa).dot(ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let hw = a.half_width + (b.half_width - a.half_width) * u;
            (p - (pa + ab * u)).length() - hw
        } else {
            (p - pa).length() - a.half_width
        };
        if d < best {
            best = d;
            if best <= 0.0 {
                return best;
            }
        }
    }
    best
}

/// Largest distance outside the drivable area over the corners of a footprint.
pub fn footprint_outside(lanes: &[LanePoint], corners: &[Vec2; 4]) -> f32 {
    corners
        .iter()
        .map(|&c| outside_distance(lanes, c))
        .fold(f32::NEG_INFINITY, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_interfaces::testing::valid_scene;

    #[test]
    fn inside_and_outside_of_a_two_lane_road() {
        let s = valid_scene(2_000_000_000);
        let lanes = s.lane_points();
        // Lanes at y = 0 and y = 3.5 with half-width 1.75: road spans y ∈ [-1.75, 5.25].
        assert!(outside_distance(lanes, Vec2::new(10.0, 0.0)) < 0.0);
        assert!(outside_distance(lanes, Vec2::new(10.0, 5.0)) < 0.0);
        assert!((outside_distance(lanes, Vec2::new(10.0, -2.25)) - 0.5).abs() < 1e-4);
        assert!((outside_distance(lanes, Vec2::new(10.0, 6.25)) - 1.0).abs() < 1e-4);
        assert_eq!(outside_distance(&[], Vec2::ZERO), f32::INFINITY);
    }
}
