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
//!    (jitter at standstill collapses into one node), smoothed again — both times the steps
//!    between them, summed from the vehicle, so a path that begins in a curve begins with its
//!    curvature instead of a kink into it — and turned into a heading profile over arc length
//!    whose curvature is capped at `MARGIN · max_curvature`, and lower where even braking hard
//!    from the present speed could not slow down enough for it; where the vehicle's heading
//!    differs from the path's, the turn onto it is eased in over [`STEER_TIME`] of travel.
//! 2. The speed: progress along that path from the points' own timing, then capped by the
//!    lateral-acceleration limit on the path's curvature, a forward pass for acceleration and a
//!    backward pass for braking (`MARGIN` of each limit), smoothed, and followed with the jerk
//!    limited — each step checked against the curvature where the vehicle really is then, with
//!    a braking envelope over the rest of the path.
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

/// Travel time over which the turn onto the path at the start is eased in, seconds: about the
/// time a car's steering takes from straight to a city turn's lock (0.2 1/m at 0.25 1/(m·s)).
pub const STEER_TIME: f32 = 0.8;

/// Shortest arc over which the turn at the start is eased in, metres (at low speed).
pub const MIN_STEER_ARC: f32 = 1.5;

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
    /// Per knot interval: curvature, the weight of the eased-in start, and the curvature cap.
    kap: [f32; N],
    kap_sm: [f32; N],
    kcap: [f32; N],
    /// Per knot interval: the square of the speed its curvature allows.
    cap2: [f32; N],
    /// Suffix minimum over intervals `k..` of `cap2[k] + 2·d·knot_s[k]` (the braking envelope).
    gmin: [f32; N],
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
            kap: [0.0; N],
            kap_sm: [0.0; N],
            kcap: [f32::INFINITY; N],
            cap2: [f32::INFINITY; N],
            gmin: [f32::INFINITY; N],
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

        // 0. The steps between points smoothed over ±2 steps in time (the window shrunk at the
        //    start, one-sided at the end) and summed up from the first point: the decoder emits
        //    chunks of 5 steps whose points can step back and forth within a chunk, an artefact
        //    a 5-step window cancels exactly. Smoothing the steps rather than the points keeps
        //    the start: averaged points on a curve lie inside it (a smaller arc) while the first
        //    point, kept, does not, so the path began with a kink towards the inside — a
        //    curvature spike of the turn's sign at the vehicle (−0.20 against the turn's −0.03
        //    1/m in the fault campaign's right turn) that the tracker over-steered into and
        //    drifted 0.9 m from. Summed steps give the same smaller arc, started at the vehicle
        //    along its tangent.
        self.sm[0] = Vec2::new(xy[0][0], xy[0][1]);
        for i in 1..n {
            let h = 2.min(i - 1);
            let (lo, hi) = (i - h, (i + h).min(n - 1));
            let mut acc = Vec2::ZERO;
            for j in lo..=hi {
                acc += Vec2::new(xy[j][0] - xy[j - 1][0], xy[j][1] - xy[j - 1][1]);
            }
            self.sm[i] = self.sm[i - 1] + acc / (hi - lo + 1) as f32;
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
        // Smooth the nodes, twice — their steps (1/4, 1/2, 1/4; the first and last as they are)
        // summed up from the first node, for the reason given at 0.
        self.node[..m].copy_from_slice(&self.raw[..m]);
        for _ in 0..2 {
            self.tmp[..m].copy_from_slice(&self.node[..m]);
            let step = |t: &[Vec2], j: usize| t[j] - t[j - 1];
            for j in 1..m {
                let d = if j >= 2 && j + 1 < m {
                    0.25 * step(&self.tmp, j - 1)
                        + 0.5 * step(&self.tmp, j)
                        + 0.25 * step(&self.tmp, j + 1)
                } else {
                    step(&self.tmp, j)
                };
                self.node[j] = self.node[j - 1] + d;
            }
        }
        // Headings of the segments, each turned from the last by at most the cap; they become
        // knots at the segment midpoints (the first at the vehicle, at `yaw0`), with heading
        // linear in arc length between knots, so curvature is piecewise constant and within
        // `margin · max_curvature` by construction. Where even braking hard from `v0` cannot
        // bring the speed down to what a curve allows, the curve is widened instead: the cap
        // there is `lat_max / v_floor²`, `v_floor² = v0² − 2·(0.8·d_max)·s` (0.8 leaves the speed
        // stage slack to meet it). Without this a plan that turns sharply at speed is refused
        // whatever its speed profile does.
        let d_floor = 0.8 * d_max;
        let v0 = v0.max(0.0);
        let mut heading = yaw0;
        let mut prev_len = 0.0f32;
        let mut acc = 0.0f32;
        self.knot_s[0] = 0.0;
        self.knot_psi[0] = yaw0;
        for j in 1..m {
            let d = self.node[j] - self.node[j - 1];
            let len = d.length();
            let want = if len > 1e-6 { d.y.atan2(d.x) } else { heading };
            let vf2 = (v0 * v0 - 2.0 * d_floor * self.knot_s[j - 1]).max(0.0);
            let k_cap = if vf2 > 1e-6 {
                kappa_max.min(lat_max / vf2)
            } else {
                kappa_max
            };
            self.kcap[j - 1] = k_cap;
            let cap = k_cap * 0.5 * (prev_len + len);
            heading += wrap(want - heading).clamp(-cap, cap);
            self.knot_s[j] = acc + 0.5 * len;
            self.knot_psi[j] = heading;
            acc += len;
            prev_len = len;
        }
        let path_len = acc;
        self.ease_in(m, v0);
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

        // The curvature caps per knot interval and their braking envelope, for the follow.
        for k in 0..m.saturating_sub(1) {
            let kk = ((self.knot_psi[k + 1] - self.knot_psi[k])
                / (self.knot_s[k + 1] - self.knot_s[k]).max(1e-6))
            .abs();
            self.cap2[k] = if kk > 1e-4 {
                lat_max / kk
            } else {
                f32::INFINITY
            };
        }
        let mut g = f32::INFINITY;
        for k in (0..m.saturating_sub(1)).rev() {
            g = g.min(self.cap2[k] + 2.0 * d_max * self.knot_s[k]);
            self.gmin[k] = g;
        }

        // Jerk: follow the profile with the change of acceleration per step limited (the first
        // step's acceleration is free: the plan's acceleration now is not measured). The curvature
        // caps above were taken where the points' own timing puts each step; after the passes the
        // vehicle is elsewhere along the path, so the follow checks them again where it really
        // is: each step takes the acceleration it wants only if, braking from there as hard as
        // the jerk limit lets it, every later point stays within the lateral limit; otherwise the
        // largest acceleration that does. Once a step is viable the braking it assumed stays
        // available, so the follow never runs into a curve too fast unless the start already is.
        self.w[..n].copy_from_slice(&self.v[..n]);
        let jd = MARGIN * limits.max_jerk as f32 * DT;
        let brake = Brake {
            d_max,
            jd,
            steps: n - 1,
        };
        let mut a_prev = 0.0;
        let mut s_now = 0.0;
        for i in 0..n - 1 {
            let (lo, hi) = if i == 0 {
                (-d_max, a_max)
            } else {
                ((a_prev - jd).max(-d_max), (a_prev + jd).min(a_max))
            };
            let want = ((self.w[i + 1] - self.v[i]) / DT).clamp(-d_max, a_max);
            let mut a = want.clamp(lo, hi.max(lo));
            if !self.viable(m, &brake, i, s_now, self.v[i], a) {
                let (mut l, mut h) = (lo, a);
                for _ in 0..10 {
                    let mid = 0.5 * (l + h);
                    if self.viable(m, &brake, i, s_now, self.v[i], mid) {
                        l = mid;
                    } else {
                        h = mid;
                    }
                }
                a = l;
            }
            let a = a.max(-self.v[i] / DT);
            self.v[i + 1] = self.v[i] + a * DT;
            s_now += 0.5 * (self.v[i] + self.v[i + 1]) * DT;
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

    /// The heading met at the start eased in. The first knot interval turns from the vehicle's
    /// heading onto the network's path within half a metre: where the two differ, a curvature
    /// step no steering follows, of the wrong sign when the vehicle points to the outside of the
    /// turn ahead (a restarted stack's first plan in the fault campaign: +0.11 1/m for 0.3 m
    /// before a −0.13 right turn). What that interval turns beyond the next one's curvature is
    /// spread over the first [`STEER_TIME`] of travel at `v0` (at least [`MIN_STEER_ARC`]) as a
    /// curvature that falls linearly to zero, so the turn is the same and the rate bounded; each
    /// interval's own cap still holds. The rest of the path is left as the network drew it.
    fn ease_in(&mut self, m: usize, v0: f32) {
        if m < 3 {
            return;
        }
        let iv = m - 1;
        let len = |sh: &Self, k: usize| (sh.knot_s[k + 1] - sh.knot_s[k]).max(1e-6);
        for k in 0..iv {
            self.kap[k] = (self.knot_psi[k + 1] - self.knot_psi[k]) / len(self, k);
        }
        let excess = (self.kap[0] - self.kap[1]) * len(self, 0);
        self.kap[0] = self.kap[1];
        let ramp = (STEER_TIME * v0).max(MIN_STEER_ARC);
        // Weights 1 − s/ramp at the intervals' middles, normalised so the turn is kept.
        let mut total = 0.0;
        for k in 0..iv {
            let mid = 0.5 * (self.knot_s[k] + self.knot_s[k + 1]);
            self.kap_sm[k] = (1.0 - mid / ramp).max(0.0);
            total += self.kap_sm[k] * len(self, k);
        }
        if total <= 1e-6 {
            return;
        }
        for k in 0..iv {
            let kk = self.kap[k] + excess * self.kap_sm[k] / total;
            let kk = kk.clamp(-self.kcap[k], self.kcap[k]);
            self.knot_psi[k + 1] = self.knot_psi[k] + kk * len(self, k);
        }
    }

    /// Whether taking acceleration `a` at step `i` (speed `v`, arc length `s`) leaves a way to
    /// stay within every curvature cap ahead: the acceleration then falls by the jerk limit per
    /// step to full braking, each point so reached is checked against its interval's cap, and
    /// from full braking on the braking envelope covers the rest of the path.
    fn viable(&self, m: usize, brake: &Brake, i: usize, s: f32, v: f32, a: f32) -> bool {
        const TOL: f32 = 1.0 + 1e-3;
        let (mut s, mut v, mut a) = (s, v, a);
        for _ in i..brake.steps {
            let a_eff = a.max(-v / DT);
            let v2 = v + a_eff * DT;
            s += 0.5 * (v + v2) * DT;
            v = v2;
            if v * v > self.cap2_at(m, s) * TOL {
                return false;
            }
            if v <= 0.0 {
                return true;
            }
            if a <= -brake.d_max {
                return v * v <= self.envelope2_at(m, brake.d_max, s) * TOL;
            }
            a = (a - brake.jd).max(-brake.d_max);
        }
        true
    }

    /// The square of the speed the curvature at arc length `s` allows.
    fn cap2_at(&self, m: usize, s: f32) -> f32 {
        self.interval(m, s).map_or(f32::INFINITY, |k| self.cap2[k])
    }

    /// The square of the highest speed at arc length `s` from which braking at `d` keeps every
    /// later point of the path within its curvature's cap.
    fn envelope2_at(&self, m: usize, d: f32, s: f32) -> f32 {
        match self.interval(m, s) {
            Some(k) => {
                let ahead = if k + 2 < m {
                    self.gmin[k + 1] - 2.0 * d * s
                } else {
                    f32::INFINITY
                };
                self.cap2[k].min(ahead)
            }
            None => f32::INFINITY,
        }
    }

    /// Whether point `q` lies beyond node `j + 1` along segment `j`.
    fn passed(&self, j: usize, q: Vec2) -> bool {
        let d = self.raw[j + 1] - self.raw[j];
        (q - self.raw[j]).dot(d) >= d.length_squared()
    }

    /// The knot interval holding arc length `s`: `Some(k)` for `knot_s[k] <= s < knot_s[k+1]`,
    /// `None` beyond the last knot.
    fn interval(&self, m: usize, s: f32) -> Option<usize> {
        // Knots are non-decreasing in arc length: the first `k ≥ 1` with `s < knot_s[k]`.
        let k = 1 + self.knot_s[1..m.max(1)].partition_point(|&x| x <= s);
        (k < m).then(|| k - 1)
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

/// The braking the follow may assume: full deceleration, reached at the jerk limit.
struct Brake {
    d_max: f32,
    /// Change of acceleration per step.
    jd: f32,
    /// Steps in the trajectory (points − 1).
    steps: usize,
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
        // What the supervisor does: validate the plan as received ...
        t.points[..n].copy_from_slice(&out[..n]);
        validate_trajectory(&t, Vec2::new(xy[0][0], xy[0][1]), &limits())
            .expect("shaped trajectory is valid as declared");
        // ... and the positions alone, kinematics re-derived from them.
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

    /// Points along a path made of a straight of `straight` metres, then a circle arc of radius
    /// `r` turning left, at arc lengths `s(t)`.
    fn along(straight: f32, r: f32, s: impl Fn(f32) -> f32) -> Vec<[f32; 2]> {
        (0..TRAJ_POINTS)
            .map(|i| {
                let s = s(i as f32 * DT);
                if s <= straight {
                    [s, 0.0]
                } else {
                    let th = (s - straight) / r;
                    [straight + r * th.sin(), r * (1.0 - th.cos())]
                }
            })
            .collect()
    }

    #[test]
    fn accelerating_into_a_late_curve_slows_for_it() {
        // The points ask for 6 m/s² from 5 m/s, more than the limit allows, so the vehicle falls
        // behind their timing: where the caps were taken (the points' progress) it is already past
        // the straight, where it really is it reaches the curve later and faster than the caps
        // said. This is what changing_lane/006 showed: refusals at the last points for lateral
        // acceleration 9–11 against 8.
        let xy = along(40.0, 4.5, |t| 5.0 * t + 3.0 * t * t);
        let out = check(&xy, 5.0);
        let lat = out
            .iter()
            .skip(1)
            .map(|p| p.v * p.v * p.kappa.abs())
            .fold(0.0, f32::max);
        assert!(lat <= MARGIN * 8.0 * 1.01, "lateral acceleration {lat}");
        assert!(
            out.iter().any(|p| p.kappa.abs() > 0.2),
            "the curve is kept, taken slowly"
        );
    }

    #[test]
    fn a_sharp_turn_at_speed_is_widened_not_refused() {
        // 12 m/s and a turn of radius 4 m starting 2 m ahead: no braking gets below the 4.7 m/s
        // that curvature allows in time, so the path itself must give.
        let xy = along(2.0, 4.0, |t| 12.0 * t - 2.0 * t * t.min(3.0));
        let out = check(&xy, 12.0);
        for p in &out[1..] {
            assert!(
                p.v * p.v * p.kappa.abs() <= MARGIN * 8.0 * 1.01,
                "{p:?}: lateral acceleration {}",
                p.v * p.v * p.kappa.abs()
            );
        }
    }

    #[test]
    fn a_plan_that_starts_in_a_curve_starts_with_its_curvature() {
        // The vehicle is in a right turn of radius 10 m at 5 m/s and the plan goes on along it.
        // Averaging the points (not the steps) put them on a smaller arc but kept the first one,
        // so the shaped path began with a kink into the turn: −0.2 1/m against the turn's −0.1
        // at the first point, then less than the turn — what the fault campaign's right turn
        // showed, the vehicle over-steering and drifting 0.9 m towards the road's edge.
        let (r, v) = (10.0f32, 5.0f32);
        let xy: Vec<[f32; 2]> = (0..TRAJ_POINTS)
            .map(|i| {
                let th = v * i as f32 * DT / r;
                [r * th.sin(), -r * (1.0 - th.cos())]
            })
            .collect();
        let out = check(&xy, v);
        for p in &out[..10] {
            assert!(
                (p.kappa + 1.0 / r).abs() < 0.03,
                "{p:?}: curvature {} on a turn of {}",
                p.kappa,
                -1.0 / r
            );
        }
    }

    #[test]
    fn a_heading_met_at_the_start_is_eased_into_not_snapped() {
        // A restarted stack's first plan (nothing to stitch to): the vehicle heads 0.1 rad to
        // the right of the network's path, which turns right at −0.13 1/m (radius 7.7 m) at
        // 3.4 m/s. Snapping onto the path within the first knot interval turned it *left*
        // (+0.11 1/m for 0.3 m) before the turn — a curvature of the wrong sign that the
        // points' own geometry does not show (the fault campaign's `Infeasible` in
        // `starting_right_turn/006`: "declares curvature 0.107, turns -0.011").
        let (r, v) = (1.0 / 0.13f32, 3.4f32);
        let xy: Vec<[f32; 2]> = (0..TRAJ_POINTS)
            .map(|i| {
                let th = (v * i as f32 * DT / r).min(1.5);
                [r * th.sin(), -r * (1.0 - th.cos())]
            })
            .collect();
        let mut out = [TrajPoint::default(); TRAJ_POINTS];
        let n = Shaper::default().shape(&xy, -0.1, v, &limits(), &mut out);
        assert_eq!(n, TRAJ_POINTS);
        for (i, p) in out[..10].iter().enumerate() {
            assert!(p.kappa <= 0.0, "point {i} turns the wrong way: {p:?}");
        }
        // Declared curvature as the points turn (what the campaign's checker samples).
        for i in 1..10 {
            let h = |a: &TrajPoint, b: &TrajPoint| (b.y - a.y).atan2(b.x - a.x);
            let (p, q, w) = (&out[i - 1], &out[i], &out[i + 1]);
            let ds = 0.5 * (p.x - q.x).hypot(p.y - q.y) + 0.5 * (q.x - w.x).hypot(q.y - w.y);
            let k = wrap(h(q, w) - h(p, q)) / ds;
            assert!(
                (q.kappa - k).abs() < 0.06,
                "point {i}: declares {}, turns {k}",
                q.kappa
            );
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
