//! Kinematics of trajectories: derive heading, speed, acceleration and curvature from
//! positions, sample a trajectory at a time, walk along its path by arc length.

use glam::Vec2;
use vigil_interfaces::{DT, TrajPoint, Trajectory};

/// Below this speed heading is held rather than derived from noisy displacements, m/s.
pub const STANDSTILL: f32 = 0.3;

/// Wrap an angle to [-π, π].
#[inline]
pub fn wrap(a: f32) -> f32 {
    let two_pi = core::f32::consts::TAU;
    let mut x = (a + core::f32::consts::PI).rem_euclid(two_pi) - core::f32::consts::PI;
    if x < -core::f32::consts::PI {
        x += two_pi;
    }
    x
}

/// Half-width of the smoothing windows of [`from_positions`], in steps.
const SMOOTH: usize = 2;

/// Centred moving average of `f(0..n)` over `±SMOOTH` steps, the window shrunk symmetrically
/// near the ends so the end points are kept.
#[inline]
fn smooth_at(n: usize, i: usize, f: impl Fn(usize) -> f32) -> f32 {
    let w = SMOOTH.min(i).min(n - 1 - i);
    let mut acc = 0.0;
    for j in i - w..=i + w {
        acc += f(j);
    }
    acc / (2 * w + 1) as f32
}

/// Fill `out[0..n]` with a kinematically consistent trajectory through `xy[0..n]` sampled every
/// `DT` from `t = 0`: positions smoothed, `v` from central differences (the first point takes the
/// measured `v0`), speed smoothed, `a = dv/dt`, `yaw` from the direction of motion (held at
/// standstill, starting from `yaw0`), `kappa = dyaw/ds` smoothed.
/// A network's decoded points carry centimetre jitter that raw finite differences would turn into
/// acceleration and curvature spikes the validator would (rightly) refuse; the 5-point windows
/// remove that without moving the path measurably. Returns the number of points written.
pub fn from_positions(xy: &[[f32; 2]], yaw0: f32, v0: f32, out: &mut [TrajPoint]) -> usize {
    let n = xy.len().min(out.len());
    if n == 0 {
        return 0;
    }
    for i in 0..n {
        let x = smooth_at(n, i, |j| xy[j][0]);
        let y = smooth_at(n, i, |j| xy[j][1]);
        out[i] = TrajPoint {
            t: i as f32 * DT,
            x,
            y,
            yaw: 0.0,
            v: 0.0,
            a: 0.0,
            kappa: 0.0,
        };
    }
    // Raw speed and heading; speed goes into `a` temporarily, smoothed into `v` below.
    let mut yaw = yaw0;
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
        let dt = (b - a) as f32 * DT;
        let d = if dt > 0.0 {
            Vec2::new(out[b].x - out[a].x, out[b].y - out[a].y) / dt
        } else {
            Vec2::ZERO
        };
        let v = d.length();
        if v > STANDSTILL {
            yaw = d.y.atan2(d.x);
        }
        out[i].yaw = yaw;
        out[i].a = if i == 0 { v0.max(0.0) } else { v };
    }
    for i in 0..n {
        out[i].v = if i == 0 {
            out[0].a
        } else {
            smooth_at(n, i, |j| out[j].a)
        };
    }
    // Acceleration and curvature (raw curvature parked in `a`'s place is avoided: use t).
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
        let dt = (b - a) as f32 * DT;
        if dt > 0.0 {
            out[i].a = (out[b].v - out[a].v) / dt;
            let ds = 0.5 * (out[a].v + out[b].v) * dt;
            out[i].kappa = if ds > 0.05 {
                wrap(out[b].yaw - out[a].yaw) / ds
            } else {
                0.0
            };
        } else {
            out[i].a = 0.0;
            out[i].kappa = 0.0;
        }
    }
    // Smooth acceleration and curvature once more; `t` holds the smoothed values meanwhile.
    for i in 0..n {
        out[i].t = smooth_at(n, i, |j| out[j].a);
    }
    for i in 0..n {
        out[i].a = out[i].t;
        out[i].t = smooth_at(n, i, |j| out[j].kappa);
    }
    for i in 0..n {
        out[i].kappa = out[i].t;
        out[i].t = i as f32 * DT;
    }
    n
}

/// The state on `traj` at scene time `t_ns`, linearly interpolated (clamped to its ends).
pub fn sample_at(traj: &Trajectory, t_ns: i64) -> Option<TrajPoint> {
    let pts = traj.points();
    let first = pts.first()?;
    let t = ((t_ns - traj.t0_ns) as f64 * 1e-9) as f32;
    if t <= first.t {
        return Some(*first);
    }
    for w in pts.windows(2) {
        if t <= w[1].t {
            let span = w[1].t - w[0].t;
            let u = if span > 0.0 { (t - w[0].t) / span } else { 1.0 };
            return Some(lerp(&w[0], &w[1], u));
        }
    }
    pts.last().copied()
}

/// Linear interpolation of two points (heading along the shorter arc).
pub fn lerp(a: &TrajPoint, b: &TrajPoint, u: f32) -> TrajPoint {
    let m = |x: f32, y: f32| x + (y - x) * u;
    TrajPoint {
        t: m(a.t, b.t),
        x: m(a.x, b.x),
        y: m(a.y, b.y),
        yaw: wrap(a.yaw + wrap(b.yaw - a.yaw) * u),
        v: m(a.v, b.v),
        a: m(a.a, b.a),
        kappa: m(a.kappa, b.kappa),
    }
}

/// Cumulative arc length of `pts` into `s` (same length); returns the total.
pub fn arc_lengths(pts: &[TrajPoint], s: &mut [f32]) -> f32 {
    let mut acc = 0.0;
    for i in 0..pts.len().min(s.len()) {
        if i > 0 {
            acc += Vec2::new(pts[i].x - pts[i - 1].x, pts[i].y - pts[i - 1].y).length();
        }
        s[i] = acc;
    }
    acc
}

/// Position and heading at arc length `s_query` along `pts` (cumulative lengths `s`); beyond the
/// end the path is extended straight along the last heading.
pub fn along_path(pts: &[TrajPoint], s: &[f32], s_query: f32) -> (Vec2, f32) {
    let n = pts.len().min(s.len());
    if n == 0 {
        return (Vec2::ZERO, 0.0);
    }
    let last = n - 1;
    if s_query >= s[last] || n == 1 {
        let p = &pts[last];
        let extra = (s_query - s[last]).max(0.0);
        let (sn, cs) = p.yaw.sin_cos();
        return (Vec2::new(p.x + cs * extra, p.y + sn * extra), p.yaw);
    }
    if s_query <= 0.0 {
        return (Vec2::new(pts[0].x, pts[0].y), pts[0].yaw);
    }
    // Binary search for the segment.
    let (mut lo, mut hi) = (0usize, last);
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if s[mid] <= s_query {
            lo = mid
        } else {
            hi = mid
        }
    }
    let span = (s[hi] - s[lo]).max(1e-6);
    let u = (s_query - s[lo]) / span;
    let a = &pts[lo];
    let b = &pts[hi];
    let pos = Vec2::new(a.x + (b.x - a.x) * u, a.y + (b.y - a.y) * u);
    let yaw = if span > 1e-3 {
        (b.y - a.y).atan2(b.x - a.x)
    } else {
        a.yaw
    };
    (pos, yaw)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_constant_speed() {
        let xy: Vec<[f32; 2]> = (0..20).map(|i| [i as f32 * 1.0, 0.0]).collect();
        let mut out = [TrajPoint::default(); 20];
        assert_eq!(from_positions(&xy, 0.0, 10.0, &mut out), 20);
        for p in &out[1..19] {
            assert!((p.v - 10.0).abs() < 1e-3, "{p:?}");
            assert!(p.a.abs() < 1e-2 && p.kappa.abs() < 1e-4 && p.yaw.abs() < 1e-6);
        }
    }

    #[test]
    fn circle_has_its_curvature() {
        let r = 20.0f32;
        let xy: Vec<[f32; 2]> = (0..30)
            .map(|i| {
                let th = i as f32 * 0.05; // 1 m per step at r = 20 → 10 m/s
                [r * th.sin(), r * (1.0 - th.cos())]
            })
            .collect();
        let mut out = [TrajPoint::default(); 30];
        from_positions(&xy, 0.0, 10.0, &mut out);
        for p in &out[5..25] {
            assert!((p.kappa - 1.0 / r).abs() < 2e-3, "{p:?}");
        }
    }

    #[test]
    fn wrap_and_path() {
        assert!((wrap(3.0 * core::f32::consts::PI).abs() - core::f32::consts::PI).abs() < 1e-5);
        assert!((wrap(-0.5) + 0.5).abs() < 1e-6);
        let pts: Vec<TrajPoint> = (0..3)
            .map(|i| TrajPoint {
                x: i as f32 * 2.0,
                ..Default::default()
            })
            .collect();
        let mut s = [0.0; 3];
        assert_eq!(arc_lengths(&pts, &mut s), 4.0);
        assert_eq!(along_path(&pts, &s, 3.0).0, Vec2::new(3.0, 0.0));
        assert_eq!(along_path(&pts, &s, 6.0).0, Vec2::new(6.0, 0.0));
    }
}
