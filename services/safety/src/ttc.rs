//! Collision and time to collision along predicted motion.
//!
//! Time is discrete at the trajectory step (0.1 s): the ego follows a plan, an agent follows a
//! prediction (or constant velocity), and the time to collision is the first step at which
//! their footprints overlap.

use glam::Vec2;
use vigil_interfaces::DT;

use crate::footprint::Footprint;
use crate::kinematics::STANDSTILL;

/// "No collision within the horizon".
pub const NEVER: f32 = 1.0e9;

/// Headings along a sequence of positions: direction of motion, held while slower than
/// standstill, starting from `yaw0`. Writes `out[0..xy.len()]`.
pub fn headings(xy: &[[f32; 2]], yaw0: f32, out: &mut [f32]) {
    let mut yaw = yaw0;
    let mut prev = None::<Vec2>;
    for (i, p) in xy.iter().enumerate().take(out.len()) {
        let p = Vec2::from(*p);
        if let Some(q) = prev {
            let d = p - q;
            if d.length() > STANDSTILL * DT {
                yaw = d.y.atan2(d.x);
            }
        }
        out[i] = yaw;
        prev = Some(p);
    }
}

/// A moving box: positions and headings per step plus its size.
#[derive(Debug, Clone, Copy)]
pub struct Track<'a> {
    pub xy: &'a [[f32; 2]],
    pub yaw: &'a [f32],
    pub length: f32,
    pub width: f32,
}

impl Track<'_> {
    #[inline]
    fn at(&self, k: usize, margin: f32) -> Footprint {
        Footprint::new(Vec2::from(self.xy[k]), self.yaw[k], self.length, self.width)
            .inflated(margin)
    }
}

/// The first step `k < steps` at which `a` and `b` overlap (with `margin` added to both boxes).
pub fn first_overlap(a: &Track<'_>, b: &Track<'_>, steps: usize, margin: f32) -> Option<usize> {
    let n = steps
        .min(a.xy.len())
        .min(b.xy.len())
        .min(a.yaw.len())
        .min(b.yaw.len());
    (0..n).find(|&k| a.at(k, margin).overlaps(&b.at(k, margin)))
}

/// Time to collision, seconds, of two tracks whose step 0 is "now" (`NEVER` if none).
pub fn time_to_collision(a: &Track<'_>, b: &Track<'_>, steps: usize, margin: f32) -> f32 {
    first_overlap(a, b, steps, margin).map_or(NEVER, |k| k as f32 * DT)
}

/// Constant-velocity extrapolation of an agent: positions every `DT` for `out.len()` steps.
pub fn constant_velocity(pos: Vec2, vel: Vec2, out: &mut [[f32; 2]]) {
    for (k, o) in out.iter_mut().enumerate() {
        let p = pos + vel * (k as f32 * DT);
        *o = [p.x, p.y];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn head_on_collision_time() {
        // Ego at 0 going +x at 10 m/s, agent at 50 m going -x at 10 m/s: gap closes at 20 m/s,
        // boxes 4.5 m long touch when centres are 4.5 m apart → (50 − 4.5) / 20 = 2.275 s.
        let mut ego = [[0.0f32; 2]; 40];
        let mut agt = [[0.0f32; 2]; 40];
        constant_velocity(Vec2::ZERO, Vec2::new(10.0, 0.0), &mut ego);
        constant_velocity(Vec2::new(50.0, 0.0), Vec2::new(-10.0, 0.0), &mut agt);
        let yaw_e = [0.0f32; 40];
        let yaw_a = [core::f32::consts::PI; 40];
        let a = Track {
            xy: &ego,
            yaw: &yaw_e,
            length: 4.5,
            width: 1.8,
        };
        let b = Track {
            xy: &agt,
            yaw: &yaw_a,
            length: 4.5,
            width: 1.8,
        };
        assert!((time_to_collision(&a, &b, 40, 0.0) - 2.3).abs() < 1e-4);
        assert_eq!(time_to_collision(&a, &b, 20, 0.0), NEVER);
    }

    #[test]
    fn parallel_lanes_never_collide() {
        let mut ego = [[0.0f32; 2]; 30];
        let mut agt = [[0.0f32; 2]; 30];
        constant_velocity(Vec2::ZERO, Vec2::new(10.0, 0.0), &mut ego);
        constant_velocity(Vec2::new(0.0, 3.5), Vec2::new(12.0, 0.0), &mut agt);
        let yaw = [0.0f32; 30];
        let a = Track {
            xy: &ego,
            yaw: &yaw,
            length: 4.8,
            width: 1.9,
        };
        let b = Track {
            xy: &agt,
            yaw: &yaw,
            length: 4.8,
            width: 1.9,
        };
        assert_eq!(first_overlap(&a, &b, 30, 0.2), None);
    }

    #[test]
    fn headings_follow_motion_and_hold_at_standstill() {
        let xy = [[0.0, 0.0], [0.0, 1.0], [0.0, 1.0], [-1.0, 1.0]];
        let mut yaw = [0.0; 4];
        headings(&xy, 0.3, &mut yaw);
        assert_eq!(yaw[0], 0.3);
        assert!((yaw[1] - core::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(yaw[2], yaw[1]);
        assert!((yaw[3] - core::f32::consts::PI).abs() < 1e-6);
    }
}

/// Like [`first_overlap`], but ignores overlaps in which `other` runs into the ego from
/// behind (its centre more than a quarter of the ego's length behind the ego's centre, along
/// the ego's heading, and within half its width across): the ego can neither cause nor avoid
/// those by planning, and counting
/// them would make the planner and monitor react to followers (nuPlan does not hold the ego
/// at fault for them either).
pub fn first_conflict(
    ego: &Track<'_>,
    other: &Track<'_>,
    steps: usize,
    margin: f32,
) -> Option<usize> {
    let k = first_overlap(ego, other, steps, margin)?;
    let e = ego.at(k, margin);
    let o = other.at(k, margin);
    let (fwd, left) = e.axes();
    // Judge by the first contact: a follower that runs through the ego afterwards does not
    // turn its own rear-end collision into the ego's. Only a contact from straight behind
    // (the other's centre within the ego's width) is the follower's: one from behind and to
    // the side is the ego moving across its lane — cutting in — which nuPlan holds the ego at
    // fault for (a lateral collision with the ego in two lanes).
    let d = o.center - e.center;
    let from_behind = d.dot(fwd) < -0.25 * ego.length && d.dot(left).abs() < 0.5 * ego.width;
    (!from_behind).then_some(k)
}

#[cfg(test)]
mod conflict_tests {
    use super::*;

    #[test]
    fn being_rear_ended_is_not_a_conflict() {
        // Ego slow at 5 m/s, a follower 8 m behind at 15 m/s: they overlap, the follower's fault.
        let mut ego = [[0.0f32; 2]; 30];
        let mut fol = [[0.0f32; 2]; 30];
        constant_velocity(Vec2::ZERO, Vec2::new(5.0, 0.0), &mut ego);
        constant_velocity(Vec2::new(-8.0, 0.0), Vec2::new(15.0, 0.0), &mut fol);
        let yaw = [0.0f32; 30];
        let e = Track {
            xy: &ego,
            yaw: &yaw,
            length: 4.8,
            width: 1.9,
        };
        let f = Track {
            xy: &fol,
            yaw: &yaw,
            length: 4.8,
            width: 1.9,
        };
        assert!(first_overlap(&e, &f, 30, 0.0).is_some());
        assert_eq!(first_conflict(&e, &f, 30, 0.0), None);
    }

    #[test]
    fn cutting_in_across_a_vehicle_alongside_is_a_conflict() {
        // changing_lane/006 in the fault campaign (seed 2): the ego at 12.3 m/s heading 0.2 rad
        // across the lane, into the lane of a slower vehicle (10.4 m/s) alongside and a little
        // behind. The first contact is the ego's rear-left corner sweeping into it: the other's
        // centre 1.3 m behind the ego's along its heading, but 2.3 m to the side — a lateral
        // collision, the ego's fault, not being rear-ended.
        let th = 0.2f32;
        let mut ego = [[0.0f32; 2]; 30];
        constant_velocity(Vec2::ZERO, 12.3 * Vec2::from_angle(th), &mut ego);
        let mut oth = [[0.0f32; 2]; 30];
        constant_velocity(Vec2::new(0.05, 4.49), Vec2::new(10.4, 0.0), &mut oth);
        let (ye, yo) = ([th; 30], [0.0f32; 30]);
        let e = Track {
            xy: &ego,
            yaw: &ye,
            length: 4.8,
            width: 1.9,
        };
        let o = Track {
            xy: &oth,
            yaw: &yo,
            length: 4.2,
            width: 1.8,
        };
        let k = first_overlap(&e, &o, 30, 0.0).expect("they meet");
        let d = Vec2::from(oth[k]) - Vec2::from(ego[k]);
        let along = d.dot(Vec2::from_angle(th));
        let across = d.dot(Vec2::from_angle(th).perp());
        assert!(
            along < -0.25 * 4.8 && across > 2.0,
            "the case must be one behind and to the side at first contact: {along:.2} along, \
             {across:.2} across"
        );
        assert_eq!(first_conflict(&e, &o, 30, 0.0), Some(k));
    }
}
