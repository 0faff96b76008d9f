//! Planar geometry: polylines with arc length, oriented boxes, angle helpers.
//!
//! Everything in the simulator is `f64` in the scene frame; conversion to the wire's `f32`
//! happens only when a `SceneInput` is built.

pub use glam::DVec2 as V2;

/// `a` wrapped into `[-π, π]`.
pub fn wrap(a: f64) -> f64 {
    let mut x = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if x < -std::f64::consts::PI {
        x += std::f64::consts::TAU;
    }
    x
}

/// Unit vector of heading `yaw`.
#[inline]
pub fn dir(yaw: f64) -> V2 {
    V2::new(yaw.cos(), yaw.sin())
}

/// Left normal of heading `yaw`.
#[inline]
pub fn left(yaw: f64) -> V2 {
    V2::new(-yaw.sin(), yaw.cos())
}

/// `3t² − 2t³` on `[0, 1]`, clamped: a lateral blend with zero slope at both ends.
pub fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Closest point of a polyline to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proj {
    /// Arc length of the foot point (may be < 0 or > length: extrapolated past the ends).
    pub s: f64,
    /// Signed lateral offset, positive to the left of the direction of travel.
    pub lat: f64,
    /// Euclidean distance to the polyline (with extrapolation at the ends).
    pub dist: f64,
}

/// A polyline with cumulative arc length and per-vertex curvature.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    pts: Vec<V2>,
    s: Vec<f64>,
    kappa: Vec<f64>,
    /// Axis-aligned bounds (min, max), for quick rejection.
    lo: V2,
    hi: V2,
}

impl Polyline {
    /// A polyline through `pts` (points closer than 1 cm to their predecessor are dropped).
    /// Needs at least two distinct points.
    pub fn new(pts: Vec<V2>) -> Self {
        let mut clean: Vec<V2> = Vec::with_capacity(pts.len());
        for p in pts {
            if clean.last().is_none_or(|q: &V2| q.distance(p) > 0.01) {
                clean.push(p);
            }
        }
        assert!(clean.len() >= 2, "a polyline needs two distinct points");
        let mut s = Vec::with_capacity(clean.len());
        let mut acc = 0.0;
        s.push(0.0);
        for w in clean.windows(2) {
            acc += w[0].distance(w[1]);
            s.push(acc);
        }
        let n = clean.len();
        let mut kappa = vec![0.0; n];
        for i in 1..n - 1 {
            let a = clean[i] - clean[i - 1];
            let b = clean[i + 1] - clean[i];
            let turn = a.perp_dot(b).atan2(a.dot(b));
            kappa[i] = turn / (0.5 * (a.length() + b.length()));
        }
        if n > 2 {
            kappa[0] = kappa[1];
            kappa[n - 1] = kappa[n - 2];
        }
        let mut lo = clean[0];
        let mut hi = clean[0];
        for p in &clean {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        Self {
            pts: clean,
            s,
            kappa,
            lo,
            hi,
        }
    }

    /// The vertices.
    pub fn points(&self) -> &[V2] {
        &self.pts
    }
    /// Total arc length.
    pub fn length(&self) -> f64 {
        *self.s.last().unwrap()
    }
    /// First vertex.
    pub fn start(&self) -> V2 {
        self.pts[0]
    }
    /// Last vertex.
    pub fn end(&self) -> V2 {
        *self.pts.last().unwrap()
    }
    /// Axis-aligned bounds.
    pub fn bounds(&self) -> (V2, V2) {
        (self.lo, self.hi)
    }
    /// Distance from `p` to the bounding box (0 inside).
    pub fn bounds_distance(&self, p: V2) -> f64 {
        let d = (self.lo - p).max(p - self.hi).max(V2::ZERO);
        d.length()
    }

    fn seg(&self, s: f64) -> usize {
        let n = self.pts.len();
        match self.s.binary_search_by(|x| x.total_cmp(&s)) {
            Ok(i) => i.min(n - 2),
            Err(i) => i.saturating_sub(1).min(n - 2),
        }
    }

    /// Heading of segment `i`.
    fn seg_heading(&self, i: usize) -> f64 {
        let d = self.pts[i + 1] - self.pts[i];
        d.y.atan2(d.x)
    }

    /// Point at arc length `s`, extrapolated along the end segments beyond the ends.
    pub fn point_at(&self, s: f64) -> V2 {
        let i = self.seg(s);
        let a = self.pts[i];
        let b = self.pts[i + 1];
        let l = self.s[i + 1] - self.s[i];
        a + (b - a) * ((s - self.s[i]) / l)
    }

    /// Heading at arc length `s`, blended between segments near the vertices so it is
    /// continuous (a tracker fed a staircase of headings would oscillate).
    pub fn heading_at(&self, s: f64) -> f64 {
        let i = self.seg(s);
        let h = self.seg_heading(i);
        let l = self.s[i + 1] - self.s[i];
        let u = ((s - self.s[i]) / l).clamp(0.0, 1.0);
        if u < 0.5 && i > 0 {
            let hp = self.seg_heading(i - 1);
            wrap(hp + wrap(h - hp) * (0.5 + u))
        } else if u >= 0.5 && i + 2 < self.pts.len() {
            let hn = self.seg_heading(i + 1);
            wrap(h + wrap(hn - h) * (u - 0.5))
        } else {
            h
        }
    }

    /// Curvature at arc length `s` (1/m, positive turning left), interpolated between vertices.
    pub fn curvature_at(&self, s: f64) -> f64 {
        let i = self.seg(s);
        let l = self.s[i + 1] - self.s[i];
        let u = ((s - self.s[i]) / l).clamp(0.0, 1.0);
        self.kappa[i] * (1.0 - u) + self.kappa[i + 1] * u
    }

    /// Squared distance from `p` to segment `i` and the segment parameter of the foot point
    /// (unclamped past the polyline's ends, where the end segments extrapolate).
    #[inline]
    fn seg_d2(&self, i: usize, p: V2) -> (f64, f64) {
        let a = self.pts[i];
        let d = self.pts[i + 1] - a;
        let l2 = d.length_squared();
        let mut u = (p - a).dot(d) / l2;
        let first = i == 0;
        let last = i + 2 == self.pts.len();
        if !(first && u < 0.0 || last && u > 1.0) {
            u = u.clamp(0.0, 1.0);
        }
        ((a + d * u).distance_squared(p), u)
    }

    /// Closest point over the whole polyline.
    pub fn project(&self, p: V2) -> Proj {
        self.project_range(p, 0, self.pts.len() - 1)
    }

    /// Closest point among the segments overlapping `[s_lo, s_hi]`: cheaper, and keeps a
    /// projection on the right branch of a polyline that comes back near itself.
    pub fn project_near(&self, p: V2, s_lo: f64, s_hi: f64) -> Proj {
        let i0 = self.seg(s_lo);
        let i1 = (self.seg(s_hi) + 1).min(self.pts.len() - 1);
        self.project_range(p, i0, i1.max(i0 + 1))
    }

    fn project_range(&self, p: V2, i0: usize, i1: usize) -> Proj {
        let mut best = (f64::INFINITY, i0, 0.0);
        for i in i0..i1 {
            let (d2, u) = self.seg_d2(i, p);
            if d2 < best.0 - 1e-18 {
                best = (d2, i, u);
            }
        }
        let (d2, i, u) = best;
        let a = self.pts[i];
        let d = self.pts[i + 1] - a;
        let l = d.length();
        Proj {
            s: self.s[i] + u * l,
            lat: d.perp_dot(p - a) / l,
            dist: d2.sqrt(),
        }
    }

    /// Points every `step` metres (both ends included).
    pub fn sample(&self, step: f64) -> Vec<V2> {
        let l = self.length();
        let n = ((l / step).ceil() as usize).max(1);
        (0..=n)
            .map(|k| self.point_at(l * k as f64 / n as f64))
            .collect()
    }

    /// The part between arc lengths `s0 < s1`, resampled every `step` metres.
    pub fn slice(&self, s0: f64, s1: f64, step: f64) -> Polyline {
        // Past the end the polyline extrapolates, so a degenerate range still has a direction.
        let s1 = s1.max(s0 + 0.1);
        let n = (((s1 - s0) / step).ceil() as usize).max(1);
        Polyline::new(
            (0..=n)
                .map(|k| self.point_at(s0 + (s1 - s0) * k as f64 / n as f64))
                .collect(),
        )
    }

    /// The parallel curve at lateral offset `d` (left positive), sampled every `step` metres.
    pub fn offset(&self, d: f64, step: f64) -> Polyline {
        let l = self.length();
        let n = ((l / step).ceil() as usize).max(1);
        Polyline::new(
            (0..=n)
                .map(|k| {
                    let s = l * k as f64 / n as f64;
                    self.point_at(s) + left(self.heading_at(s)) * d
                })
                .collect(),
        )
    }

    /// The same curve travelled the other way.
    pub fn reversed(&self) -> Polyline {
        Polyline::new(self.pts.iter().rev().copied().collect())
    }

    /// Apply a rigid transform (rotate by `rot` about the origin, then translate by `t`).
    pub fn transformed(&self, rot: f64, t: V2) -> Polyline {
        let (s, c) = rot.sin_cos();
        Polyline::new(
            self.pts
                .iter()
                .map(|p| V2::new(c * p.x - s * p.y, s * p.x + c * p.y) + t)
                .collect(),
        )
    }
}

/// A cubic Bézier from `p0` heading `h0` to `p3` heading `h3`, sampled every ~`step` metres.
/// The control arms are 0.55 of the distance to the corner where the two headings meet, which
/// makes a 90° turn close to a circular arc.
pub fn bezier_turn(p0: V2, h0: f64, p3: V2, h3: f64, step: f64) -> Polyline {
    let d0 = dir(h0);
    let d3 = dir(h3);
    let chord = p0.distance(p3);
    let denom = d0.perp_dot(d3);
    let (a0, a3) = if denom.abs() > 1e-3 {
        let w = p3 - p0;
        let t = w.perp_dot(d3) / denom;
        let u = w.perp_dot(d0) / denom;
        if t > 0.0 && u > 0.0 {
            (0.55 * t, 0.55 * u)
        } else {
            (chord / 3.0, chord / 3.0)
        }
    } else {
        (chord / 3.0, chord / 3.0)
    };
    let c1 = p0 + d0 * a0;
    let c2 = p3 - d3 * a3;
    let n = ((chord * 1.6 / step).ceil() as usize).max(4) * 4;
    let dense: Vec<V2> = (0..=n)
        .map(|k| {
            let t = k as f64 / n as f64;
            let m = 1.0 - t;
            p0 * (m * m * m) + c1 * (3.0 * m * m * t) + c2 * (3.0 * m * t * t) + p3 * (t * t * t)
        })
        .collect();
    let l = Polyline::new(dense);
    let len = l.length();
    let k = ((len / step).ceil() as usize).max(2);
    Polyline::new(
        (0..=k)
            .map(|i| l.point_at(len * i as f64 / k as f64))
            .collect(),
    )
}

/// An oriented box: centre, heading, half length and half width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obb {
    pub c: V2,
    pub yaw: f64,
    pub hl: f64,
    pub hw: f64,
}

impl Obb {
    /// A box of `length` × `width` centred at `c` with heading `yaw`.
    pub fn new(c: V2, yaw: f64, length: f64, width: f64) -> Self {
        Self {
            c,
            yaw,
            hl: 0.5 * length,
            hw: 0.5 * width,
        }
    }

    /// Corners: front-left, front-right, rear-right, rear-left.
    pub fn corners(&self) -> [V2; 4] {
        let f = dir(self.yaw) * self.hl;
        let l = left(self.yaw) * self.hw;
        [
            self.c + f + l,
            self.c + f - l,
            self.c - f - l,
            self.c - f + l,
        ]
    }

    /// The front edge (front-left, front-right).
    pub fn front_edge(&self) -> (V2, V2) {
        let c = self.corners();
        (c[0], c[1])
    }

    /// The rear edge (rear-right, rear-left).
    pub fn rear_edge(&self) -> (V2, V2) {
        let c = self.corners();
        (c[2], c[3])
    }

    fn interval(&self, axis: V2) -> (f64, f64) {
        let c = self.c.dot(axis);
        let r = self.hl * dir(self.yaw).dot(axis).abs() + self.hw * left(self.yaw).dot(axis).abs();
        (c - r, c + r)
    }

    /// Whether two boxes overlap (separating-axis test; touching counts as overlap).
    pub fn overlaps(&self, o: &Obb) -> bool {
        let r = self.hl + self.hw + o.hl + o.hw;
        if self.c.distance_squared(o.c) > r * r {
            return false;
        }
        for axis in [dir(self.yaw), left(self.yaw), dir(o.yaw), left(o.yaw)] {
            let (a0, a1) = self.interval(axis);
            let (b0, b1) = o.interval(axis);
            if a1 < b0 || b1 < a0 {
                return false;
            }
        }
        true
    }

    /// Whether the segment `a`–`b` touches the box.
    pub fn intersects_segment(&self, a: V2, b: V2) -> bool {
        let d = b - a;
        let len = d.length();
        if len < 1e-9 {
            return self.contains(a);
        }
        let seg = Obb {
            c: (a + b) * 0.5,
            yaw: d.y.atan2(d.x),
            hl: 0.5 * len,
            hw: 1e-6,
        };
        self.overlaps(&seg)
    }

    /// Whether `p` lies in the box.
    pub fn contains(&self, p: V2) -> bool {
        let q = p - self.c;
        q.dot(dir(self.yaw)).abs() <= self.hl && q.dot(left(self.yaw)).abs() <= self.hw
    }

    /// Distance from `p` to the box (0 inside).
    pub fn distance(&self, p: V2) -> f64 {
        let q = p - self.c;
        let x = (q.dot(dir(self.yaw)).abs() - self.hl).max(0.0);
        let y = (q.dot(left(self.yaw)).abs() - self.hw).max(0.0);
        (x * x + y * y).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line() -> Polyline {
        Polyline::new(vec![
            V2::new(0.0, 0.0),
            V2::new(10.0, 0.0),
            V2::new(20.0, 0.0),
        ])
    }

    #[test]
    fn projection_and_extrapolation() {
        let l = line();
        let p = l.project(V2::new(5.0, 2.0));
        assert!((p.s - 5.0).abs() < 1e-9 && (p.lat - 2.0).abs() < 1e-9);
        let p = l.project(V2::new(25.0, -1.0));
        assert!((p.s - 25.0).abs() < 1e-9 && (p.lat + 1.0).abs() < 1e-9);
        assert!((l.point_at(-3.0).x + 3.0).abs() < 1e-9);
    }

    #[test]
    fn arc_curvature() {
        let r = 20.0;
        let pts: Vec<V2> = (0..=60)
            .map(|k| {
                let a = k as f64 * 0.025;
                V2::new(r * a.sin(), r * (1.0 - a.cos()))
            })
            .collect();
        let l = Polyline::new(pts);
        assert!((l.curvature_at(10.0) - 1.0 / r).abs() < 1e-3);
        let o = l.offset(2.0, 1.0);
        assert!((o.curvature_at(8.0) - 1.0 / (r - 2.0)).abs() < 2e-3);
    }

    #[test]
    fn boxes() {
        let a = Obb::new(V2::ZERO, 0.0, 4.0, 2.0);
        assert!(a.overlaps(&Obb::new(V2::new(3.9, 0.0), 0.0, 4.0, 2.0)));
        assert!(!a.overlaps(&Obb::new(V2::new(4.1, 0.0), 0.0, 4.0, 2.0)));
        assert!(!a.overlaps(&Obb::new(
            V2::new(2.9, 2.9),
            std::f64::consts::FRAC_PI_4,
            2.0,
            1.0
        )));
        assert!(a.intersects_segment(V2::new(1.0, -5.0), V2::new(1.0, 5.0)));
        assert!(!a.intersects_segment(V2::new(3.0, -5.0), V2::new(3.0, 5.0)));
        assert!((a.distance(V2::new(4.0, 0.0)) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn wrap_range() {
        for k in -20..20 {
            let a = wrap(k as f64 * 0.77);
            assert!((-std::f64::consts::PI..=std::f64::consts::PI).contains(&a));
        }
    }
}
