//! Small planar geometry for lanelets and goal regions, in `f64` (CommonRoad coordinates are
//! metres in a local frame; `f64` keeps centimetre precision over any plausible extent).
//!
//! Everything here is total: degenerate inputs (zero-length polylines, collinear polygons) give
//! a defined answer instead of NaN or a panic, because the inputs come from files.

use std::f64::consts::PI;

/// A point or vector of the scene frame, metres.
pub type P2 = [f64; 2];

pub fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}

pub fn lerp(a: P2, b: P2, t: f64) -> P2 {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
}

pub fn mid(a: P2, b: P2) -> P2 {
    lerp(a, b, 0.5)
}

pub fn dist(a: P2, b: P2) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn cross(a: P2, b: P2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// An angle wrapped into `[-π, π]`. A non-finite angle stays as it is, so that a NaN from a
/// caller reaches validation instead of turning into a plausible 0.
pub fn wrap(a: f64) -> f64 {
    // In range (and non-finite) stays bit-exact: recorded orientations pass through unchanged.
    if !a.is_finite() || (-PI..=PI).contains(&a) {
        return a;
    }
    // rem_euclid can land a hair outside through rounding.
    ((a + PI).rem_euclid(2.0 * PI) - PI).clamp(-PI, PI)
}

/// Interpolates two angles along the shorter arc.
pub fn lerp_angle(a: f64, b: f64, t: f64) -> f64 {
    wrap(a + wrap(b - a) * t)
}

/// Cumulative arc length of a polyline, starting at 0.
pub fn arc_lengths(pts: &[P2]) -> Vec<f64> {
    let mut s = Vec::with_capacity(pts.len());
    let mut acc = 0.0;
    for (i, p) in pts.iter().enumerate() {
        if i > 0 {
            acc += dist(pts[i - 1], *p);
        }
        s.push(acc);
    }
    s
}

/// The segment index `i` and fraction `f` such that arc length `at` lies at
/// `lerp(pts[i], pts[i + 1], f)`; `s` are the cumulative lengths of a polyline of ≥ 2 points.
pub fn locate(s: &[f64], at: f64) -> (usize, f64) {
    if s.len() < 2 {
        return (0, 0.0);
    }
    // Last segment start whose length is ≤ at.
    let i = s
        .partition_point(|&v| v <= at)
        .saturating_sub(1)
        .min(s.len() - 2);
    let len = s[i + 1] - s[i];
    let f = if len > 0.0 {
        ((at - s[i]) / len).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (i, f)
}

/// Distance from `p` to segment `ab`.
pub fn point_segment_distance(p: P2, a: P2, b: P2) -> f64 {
    let ab = sub(b, a);
    let l2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, lerp(a, b, t))
}

/// Distance from `p` to a polyline (to its only point when it has one; infinite when empty).
pub fn point_polyline_distance(p: P2, pts: &[P2]) -> f64 {
    match pts {
        [] => f64::INFINITY,
        [a] => dist(p, *a),
        _ => pts
            .windows(2)
            .map(|w| point_segment_distance(p, w[0], w[1]))
            .fold(f64::INFINITY, f64::min),
    }
}

/// Even-odd point-in-polygon test (boundary points count as inside or outside arbitrarily, which
/// is fine for lanelets: a point exactly on a shared border is in one of the two).
pub fn point_in_polygon(p: P2, poly: &[P2]) -> bool {
    if poly.len() < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

fn segments_intersect(a: P2, b: P2, c: P2, d: P2) -> bool {
    let d1 = cross(sub(b, a), sub(c, a));
    let d2 = cross(sub(b, a), sub(d, a));
    let d3 = cross(sub(d, c), sub(a, c));
    let d4 = cross(sub(d, c), sub(b, c));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |p: P2, q: P2, r: P2| {
        // r collinear with pq and within its box.
        cross(sub(q, p), sub(r, p)) == 0.0
            && r[0] >= p[0].min(q[0])
            && r[0] <= p[0].max(q[0])
            && r[1] >= p[1].min(q[1])
            && r[1] <= p[1].max(q[1])
    };
    on(a, b, c) || on(a, b, d) || on(c, d, a) || on(c, d, b)
}

/// Whether two simple polygons overlap (share any area or touch).
pub fn polygons_intersect(a: &[P2], b: &[P2]) -> bool {
    if a.is_empty() || b.is_empty() {
        return false;
    }
    if point_in_polygon(a[0], b) || point_in_polygon(b[0], a) {
        return true;
    }
    let edges = |p: &[P2]| {
        (0..p.len())
            .map(move |i| (p[i], p[(i + 1) % p.len()]))
            .collect::<Vec<_>>()
    };
    let eb = edges(b);
    edges(a)
        .iter()
        .any(|&(p, q)| eb.iter().any(|&(r, s)| segments_intersect(p, q, r, s)))
}

/// Corners of a box of `length` × `width` centred at `c`, rotated by `yaw`, counter-clockwise.
pub fn box_corners(c: P2, yaw: f64, length: f64, width: f64) -> Vec<P2> {
    let (s, co) = yaw.sin_cos();
    let (hl, hw) = (0.5 * length, 0.5 * width);
    [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)]
        .iter()
        .map(|&(u, v)| [c[0] + u * co - v * s, c[1] + u * s + v * co])
        .collect()
}

/// A circle as a regular polygon (for intersection tests only; containment is tested exactly).
pub fn circle_polygon(c: P2, r: f64) -> Vec<P2> {
    const N: usize = 24;
    (0..N)
        .map(|k| {
            let a = 2.0 * PI * k as f64 / N as f64;
            [c[0] + r * a.cos(), c[1] + r * a.sin()]
        })
        .collect()
}

/// Centroid of a polygon's vertices (their mean: a point inside every convex polygon).
pub fn vertex_mean(poly: &[P2]) -> Option<P2> {
    if poly.is_empty() {
        return None;
    }
    let n = poly.len() as f64;
    let (sx, sy) = poly
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
    Some([sx / n, sy / n])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_stays_in_range() {
        assert!(wrap(f64::NAN).is_nan());
        for a in [-10.0, -PI, -3.0, 0.0, 3.0, PI, 7.0, 1e9] {
            let w = wrap(a);
            assert!((-PI..=PI).contains(&w), "{a} -> {w}");
        }
        assert!((wrap(2.0 * PI + 0.5) - 0.5).abs() < 1e-12);
        assert!(
            (lerp_angle(3.0, -3.0, 0.5).abs() - PI).abs() < 1e-9,
            "shorter arc goes through π"
        );
    }

    #[test]
    fn locate_and_arc_lengths() {
        let pts = [[0.0, 0.0], [3.0, 4.0], [3.0, 4.0], [3.0, 10.0]];
        let s = arc_lengths(&pts);
        assert_eq!(s, vec![0.0, 5.0, 5.0, 11.0]);
        assert_eq!(locate(&s, 2.5), (0, 0.5));
        let (i, f) = locate(&s, 8.0);
        assert_eq!(i, 2);
        assert!((f - 0.5).abs() < 1e-12);
        assert_eq!(locate(&s, 99.0), (2, 1.0));
        assert_eq!(locate(&s, -1.0), (0, 0.0));
        assert_eq!(locate(&[0.0], 1.0), (0, 0.0));
    }

    #[test]
    fn polygons() {
        let sq = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        assert!(point_in_polygon([1.0, 1.0], &sq));
        assert!(!point_in_polygon([3.0, 1.0], &sq));
        assert!(!point_in_polygon([1.0, 1.0], &sq[..2]));
        let far = box_corners([10.0, 10.0], 0.3, 2.0, 1.0);
        assert!(!polygons_intersect(&sq, &far));
        let crossing = box_corners([2.0, 1.0], 0.0, 1.0, 5.0);
        assert!(polygons_intersect(&sq, &crossing));
        let inside = box_corners([1.0, 1.0], 0.7, 0.2, 0.2);
        assert!(polygons_intersect(&sq, &inside) && polygons_intersect(&inside, &sq));
        assert!(polygons_intersect(&sq, &circle_polygon([2.5, 1.0], 1.0)));
        assert_eq!(vertex_mean(&sq), Some([1.0, 1.0]));
        assert!((point_polyline_distance([1.0, 5.0], &sq[..2]) - 5.0).abs() < 1e-12);
    }
}
