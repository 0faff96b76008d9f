//! Shaping a network's decoded positions into a trajectory the vehicle can drive.
//!
//! An imitation planner's points carry centimetre jitter and, now and then, a speed profile
//! that is a little too eager. Re-deriving kinematics from such points turns the jitter into
//! curvature spikes at low speed (2 cm sideways over a 10 cm step is a 0.2 rad heading change)
//! and the eagerness into acceleration over the limits, so the supervisor's validator — rightly
//! strict — refuses plan after plan and the vehicle ends up on its fallback. Real stacks put a
//! feasibility filter between the learned planner and the vehicle; this is ours:
//!
//! 1. The path: the points smoothed in time, thinned to nodes at least [`NODE_SPACING`] apart
//!    (jitter at standstill collapses into one node), smoothed again, and turned into a heading
//!    profile over arc length whose curvature is capped at `MARGIN · max_curvature`.
//! 2. The speed: progress along that path from the points' own timing, then capped by the
//!    lateral-acceleration limit on the path's curvature, a forward pass for acceleration and a
//!    backward pass for braking (`MARGIN` of each limit), and smoothed so jerk stays low.
//! 3. The trajectory: positions, heading, speed and acceleration re-sampled from both.
//!
//! The validator stays the independent check; shaping only makes its refusals rare.

use glam::Vec2;
use vigil_interfaces::config::LimitsConfig;
use vigil_interfaces::{DT, TRAJ_POINTS, TrajPoint};

use crate::kinematics::wrap;

/// Minimum distance between path nodes, metres.
pub const NODE_SPACING: f32 = 0.5;

/// Fraction of each limit a shaped trajectory uses at most.
pub const MARGIN: f32 = 0.7;

const N: usize = TRAJ_POINTS + 1;

/// Fixed buffers of the shaping (no allocation per call).
#[derive(Clone)]
pub struct Shaper {
    raw: [Vec2; N],
    sm: [Vec2; TRAJ_POINTS],
    node: [Vec2; N],
    tmp: [Vec2; N],
    knot_s: [f32; N],
    knot_psi: [f32; N],
    s: [f32; TRAJ_POINTS],
    v: [f32; TRAJ_POINTS],
    w: [f32; TRAJ_POINTS],
}

impl Default for Shaper {
    fn default() -> Self {
        Self {
            raw: [Vec2::ZERO; N],
            sm: [Vec2::ZERO; TRAJ_POINTS],
            node: [Vec2::ZERO; N],
            tmp: [Vec2::ZERO; N],
            knot_s: [0.0; N],
            knot_psi: [0.0; N],
            s: [0.0; TRAJ_POINTS],
            v: [0.0; TRAJ_POINTS],
            w: [0.0; TRAJ_POINTS],
        }
    }
}

impl Shaper {
    /// Shape `xy` (points every `DT` from now; `xy[0]` is where the vehicle is) into `out`,
    /// starting at heading `yaw0` and speed `v0`. Returns the number of points written.
    pub fn shape(
        &mut self,
        xy: &[[f32; 2]],
        yaw0: f32,
        v0: f32,
        limits: &LimitsConfig,
        out: &mut [TrajPoint],
    ) -> usize {
        let n = xy.len().min(out.len()).min(TRAJ_POINTS);
        if n == 0 {
            return 0;
        }
        let kappa_max = MARGIN * limits.max_curvature as f32;
        let a_max = MARGIN * limits.max_accel as f32;
        let d_max = MARGIN * limits.max_decel as f32;
        let lat_max = MARGIN * limits.max_lat_accel as f32;
        let v_max = MARGIN * limits.max_speed as f32;

        // 0. The points smoothed over ±2 steps in time (the window shrunk at the ends, which are
        //    kept): the decoder emits chunks of 5 steps whose points can step back and forth
        //    within a chunk, an artefact a 5-step window cancels exactly.
        for i in 0..n {
            let h = 2.min(i).min(n - 1 - i);
            let mut acc = Vec2::ZERO;
            for p in &xy[i - h..=i + h] {
                acc += Vec2::new(p[0], p[1]);
            }
            self.sm[i] = acc / (2 * h + 1) as f32;
        }
        // 1. Nodes: the points thinned.
        let mut m = 0;
        for i in 0..n {
            let q = self.sm[i];
            if i == 0 || (q - self.raw[m - 1]).length() >= NODE_SPACING {
                self.raw[m] = q;
                m += 1;
            }
        }
        // Progress of each point along the raw node polyline (monotone).
        {
            let mut j = 0; // segment raw[j] → raw[j+1]
            let mut acc = 0.0; // arc length at raw[j]
            let mut last = 0.0f32;
            for i in 0..n {
                let q = self.sm[i];
                while j + 1 < m && self.passed(j, q) {
                    acc += (self.raw[j + 1] - self.raw[j]).length();
                    j += 1;
                }
                let along = if j + 1 < m {
                    let d = self.raw[j + 1] - self.raw[j];
                    let len = d.length();
                    ((q - self.raw[j]).dot(d) / len.max(1e-6)).clamp(0.0, len)
                } else {
                    let d = if m > 1 {
                        (self.raw[m - 1] - self.raw[m - 2]).normalize_or_zero()
                    } else {
                        Vec2::from_angle(yaw0)
                    };
                    (q - self.raw[j]).dot(d).max(0.0)
                };
                last = (acc + along).max(last);
                self.s[i] = last;
            }
        }
        let raw_len = {
            let mut l = 0.0;
            for j in 1..m {
                l += (self.raw[j] - self.raw[j - 1]).length();
            }
            l
        };
        // Smooth the nodes (ends fixed), twice.
        self.node[..m].copy_from_slice(&self.raw[..m]);
        for _ in 0..2 {
            self.tmp[..m].copy_from_slice(&self.node[..m]);
            for j in 1..m.saturating_sub(1) {
                self.node[j] = 0.25 * self.tmp[j - 1] + 0.5 * self.tmp[j] + 0.25 * self.tmp[j + 1];
            }
        }
        // Headings of the segments, each turned from the last by at most the cap; they become
        // knots at the segment midpoints (the first at the vehicle, at `yaw0`), with heading
        // linear in arc length between knots, so curvature is piecewise constant and within
        // `margin · max_curvature` by construction.
        let mut heading = yaw0;
        let mut prev_len = 0.0f32;
        let mut acc = 0.0f32;
        self.knot_s[0] = 0.0;
        self.knot_psi[0] = yaw0;
        for j in 1..m {
            let d = self.node[j] - self.node[j - 1];
            let len = d.length();
            let want = if len > 1e-6 { d.y.atan2(d.x) } else { heading };
            let cap = kappa_max * 0.5 * (prev_len + len);
            heading += wrap(want - heading).clamp(-cap, cap);
            self.knot_s[j] = acc + 0.5 * len;
            self.knot_psi[j] = heading;
            acc += len;
            prev_len = len;
        }
        let path_len = acc;
        let scale = if raw_len > 1e-6 {
            path_len / raw_len
        } else {
            1.0
        };

        // 2. Speed from progress, then the limits.
        for i in 0..n {
            self.s[i] *= scale;
        }
        for i in 0..n {
            let (a, b) = if n == 1 {
                (0, 0)
            } else if i == 0 {
                (0, 1)
            } else if i + 1 == n {
                (i - 1, i)
            } else {
                (i - 1, i + 1)
            };
            self.v[i] = if b > a {
                (self.s[b] - self.s[a]) / ((b - a) as f32 * DT)
            } else {
                0.0
            };
        }
        self.v[0] = v0.max(0.0);
        if n > 2 {
            // The last point is unsmoothed: its one-sided difference is all jitter.
            self.v[n - 1] = self.v[n - 2];
        }
        for i in 1..n {
            let k = self.kappa_at(m, self.s[i]).abs();
            let cap = if k > 1e-4 {
                (lat_max / k).sqrt()
            } else {
                f32::INFINITY
            };
            self.v[i] = self.v[i].clamp(0.0, cap.min(v_max));
        }
        for i in 1..n {
            self.v[i] = self.v[i].min(self.v[i - 1] + a_max * DT);
        }
        for i in (1..n - 1).rev() {
            self.v[i] = self.v[i].min(self.v[i + 1] + d_max * DT);
        }
        // The vehicle cannot brake harder than the limit from where it is.
        for i in 1..n {
            self.v[i] = self.v[i].max(self.v[i - 1] - d_max * DT);
        }
        for _ in 0..2 {
            self.w[..n].copy_from_slice(&self.v[..n]);
            for i in 1..n {
                let h = 2.min(i).min(n - 1 - i);
                let mut acc = 0.0;
                for j in i - h..=i + h {
                    acc += self.w[j];
                }
                self.v[i] = acc / (2 * h + 1) as f32;
            }
        }

        // Jerk: follow the profile with the change of acceleration per step limited (the first
        // step's acceleration is free: the plan's acceleration now is not measured).
        self.w[..n].copy_from_slice(&self.v[..n]);
        let jd = MARGIN * limits.max_jerk as f32 * DT;
        let mut a_prev = 0.0;
        for i in 0..n - 1 {
            let want = ((self.w[i + 1] - self.v[i]) / DT).clamp(-d_max, a_max);
            let a = if i == 0 {
                want
            } else {
                want.clamp(a_prev - jd, a_prev + jd)
            };
            let a = a.max(-self.v[i] / DT);
            self.v[i + 1] = self.v[i] + a * DT;
            a_prev = a;
        }

        // 3. Re-sample: positions integrated along the heading profile.
        let mut s = 0.0;
        let mut pos = self.node[0];
        for i in 0..n {
            if i > 0 {
                let ds = 0.5 * (self.v[i - 1] + self.v[i]) * DT;
                const SUB: usize = 4;
                for k in 0..SUB {
                    let mid = s + (k as f32 + 0.5) * ds / SUB as f32;
                    pos += (ds / SUB as f32) * Vec2::from_angle(self.heading_at(m, mid));
                }
                s += ds;
            }
            let a = if i + 1 < n {
                (self.v[i + 1] - self.v[i]) / DT
            } else if i > 0 {
                out[i - 1].a
            } else {
                0.0
            };
            let yaw = wrap(self.heading_at(m, s));
            out[i] = TrajPoint {
                t: i as f32 * DT,
                x: pos.x,
                y: pos.y,
                yaw,
                v: self.v[i],
                a,
                kappa: self.kappa_at(m, s),
            };
        }
        n
    }

    /// Whether point `q` lies beyond node `j + 1` along segment `j`.
    fn passed(&self, j: usize, q: Vec2) -> bool {
        let d = self.raw[j + 1] - self.raw[j];
        (q - self.raw[j]).dot(d) >= d.length_squared()
    }

    /// The knot interval holding arc length `s`: `Some(k)` for `knot_s[k] <= s < knot_s[k+1]`,
    /// `None` beyond the last knot.
    fn interval(&self, m: usize, s: f32) -> Option<usize> {
        (1..m).find(|&k| s < self.knot_s[k]).map(|k| k - 1)
    }

    /// Heading (unwrapped) at arc length `s`.
    fn heading_at(&self, m: usize, s: f32) -> f32 {
        match self.interval(m, s) {
            Some(k) => {
                let u = (s - self.knot_s[k]) / (self.knot_s[k + 1] - self.knot_s[k]).max(1e-6);
                self.knot_psi[k] + u * (self.knot_psi[k + 1] - self.knot_psi[k])
            }
            None => self.knot_psi[m - 1],
        }
    }

    /// Curvature at arc length `s`.
    fn kappa_at(&self, m: usize, s: f32) -> f32 {
        match self.interval(m, s) {
            Some(k) => {
                (self.knot_psi[k + 1] - self.knot_psi[k])
                    / (self.knot_s[k + 1] - self.knot_s[k]).max(1e-6)
            }
            None => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::from_positions;
    use crate::validate::validate_trajectory;

    /// The shipped limits (`config/default.toml`).
    fn limits() -> LimitsConfig {
        vigil_interfaces::config::Config::default().limits
    }

    /// Deterministic jitter of a few centimetres.
    fn jitter(i: usize) -> Vec2 {
        let h = (i as u32).wrapping_mul(2654435761);
        Vec2::new(
            ((h >> 8) % 100) as f32 / 100.0 - 0.5,
            ((h >> 16) % 100) as f32 / 100.0 - 0.5,
        ) * 0.06
    }

    fn check(xy: &[[f32; 2]], v0: f32) -> Vec<TrajPoint> {
        let mut out = [TrajPoint::default(); TRAJ_POINTS];
        let n = Shaper::default().shape(xy, 0.0, v0, &limits(), &mut out);
        assert_eq!(n, xy.len());
        let mut t: vigil_interfaces::Trajectory = bytemuck::Zeroable::zeroed();
        t.num_points = n as u32;
        // What the supervisor does: re-derive kinematics from the positions, then validate.
        from_positions(
            &out.iter().take(n).map(|p| [p.x, p.y]).collect::<Vec<_>>(),
            0.0,
            v0,
            &mut t.points,
        );
        validate_trajectory(&t, Vec2::new(xy[0][0], xy[0][1]), &limits())
            .expect("shaped trajectory is valid");
        out[..n].to_vec()
    }

    #[test]
    fn jitter_at_a_crawl_is_not_curvature() {
        // 0.5 m/s with 3 cm jitter: raw differences give curvature in the whole numbers.
        let xy: Vec<[f32; 2]> = (0..TRAJ_POINTS)
            .map(|i| (Vec2::new(i as f32 * 0.05, 0.0) + jitter(i)).to_array())
            .collect();
        let mut raw = [TrajPoint::default(); TRAJ_POINTS];
        from_positions(&xy, 0.0, 0.5, &mut raw);
        assert!(
            raw.iter().any(|p| p.kappa.abs() > 0.35),
            "the case must be one the validator refuses unshaped"
        );
        let out = check(&xy, 0.5);
        assert!(
            (out[TRAJ_POINTS - 1].x - 4.0).abs() < 0.5,
            "progress kept: {}",
            out[TRAJ_POINTS - 1].x
        );
    }

    #[test]
    fn eager_start_is_capped_to_the_acceleration_limit() {
        // 0 → 10 m/s in 1 s, then constant: 10 m/s² wanted.
        let mut x = 0.0;
        let xy: Vec<[f32; 2]> = (0..TRAJ_POINTS)
            .map(|i| {
                let v = (i as f32 * DT * 10.0).min(10.0);
                x += v * DT;
                [x, 0.0]
            })
            .collect();
        let out = check(&xy, 0.0);
        assert!(out.iter().all(|p| p.a <= MARGIN * 4.0 + 1e-3));
    }

    #[test]
    fn a_turn_keeps_its_path() {
        // Quarter circle of radius 15 m at 5 m/s.
        let xy: Vec<[f32; 2]> = (0..TRAJ_POINTS)
            .map(|i| {
                let th = (i as f32 * DT * 5.0 / 15.0).min(1.5);
                [15.0 * th.sin(), 15.0 * (1.0 - th.cos())]
            })
            .collect();
        let out = check(&xy, 5.0);
        for p in &out[..40] {
            let r = Vec2::new(p.x, p.y - 15.0).length();
            assert!((r - 15.0).abs() < 0.3, "off the circle: r = {r}");
        }
    }

    #[test]
    fn standing_still_stays() {
        let xy: Vec<[f32; 2]> = (0..TRAJ_POINTS).map(|i| jitter(i).to_array()).collect();
        let out = check(&xy, 0.0);
        for p in &out {
            assert!(Vec2::new(p.x, p.y).length() < 0.2 && p.v < 0.2, "{p:?}");
        }
    }
}
