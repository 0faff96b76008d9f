//! Minimal-risk manoeuvres: stop along the last valid path, comfortably or in an emergency.

use glam::Vec2;
use vigil_interfaces::config::LimitsConfig;
use vigil_interfaces::{DT, TRAJ_POINTS, TrajPoint, Trajectory};
use vigil_safety::kinematics::{arc_lengths, wrap};

use crate::stitch::BLEND_S;

/// Fill `out` with a stop along `path` (scene frame, from its first point; a straight line
/// along `yaw` when `path` is empty) from the vehicle's pose `start`, `yaw` at speed `v0`,
/// braking at up to `decel` with the deceleration built up at 0.9 of `limits.max_jerk` (so
/// even an emergency stop stays within the limits the supervisor validates plans against).
/// `t0_ns` is the scene time of the first point. `s` is scratch of `TRAJ_POINTS`.
///
/// The stop begins at the pose and hands over to the path (over at least [`BLEND_S`]), the
/// way a replan is stitched: a vehicle that crosses its path at an angle (mid-turn, tracking
/// badly) gets a stop it can follow from where it points, not a heading step its steering
/// needs a second to take (a fault campaign saw such a vehicle run 1.8 m wide of its stop).
#[allow(clippy::too_many_arguments)]
pub fn stop_along(
    path: &[TrajPoint],
    start: Vec2,
    yaw: f32,
    v0: f32,
    decel: f32,
    limits: &LimitsConfig,
    t0_ns: i64,
    s: &mut [f32; TRAJ_POINTS],
    out: &mut Trajectory,
) {
    stop_from(path, start, yaw, v0, 0.0, decel, limits, t0_ns, s, out);
}

/// [`stop_along`] from a vehicle accelerating at `a0` now: the deceleration is built up from
/// `a0` at the same jerk, so a stop joined onto a trajectory has no step in acceleration.
#[allow(clippy::too_many_arguments)]
pub fn stop_from(
    path: &[TrajPoint],
    start: Vec2,
    yaw: f32,
    v0: f32,
    a0: f32,
    decel: f32,
    limits: &LimitsConfig,
    t0_ns: i64,
    s: &mut [f32; TRAJ_POINTS],
    out: &mut Trajectory,
) {
    let jerk = 0.9 * limits.max_jerk as f32;
    let straight = [TrajPoint {
        x: start.x,
        y: start.y,
        yaw,
        ..Default::default()
    }];
    let path = if path.len() >= 2 { path } else { &straight[..] };
    let n_path = path.len().min(TRAJ_POINTS);
    // From the pose into the path: the pose's offset from the path's start, in the path's own
    // frame, decays along it (a cubic that leaves at the vehicle's heading and meets the path
    // with its heading, [`blend_length`] long), so the stop keeps the path's curvature and
    // takes only the turn the vehicle needs to get back onto it. The stop then runs along the
    // blended points, so its speeds are those of its points.
    arc_lengths(&path[..n_path], &mut s[..n_path]);
    let mut bl = [TrajPoint::default(); TRAJ_POINTS];
    bl[..n_path].copy_from_slice(&path[..n_path]);
    let (sn0, cs0) = path[0].yaw.sin_cos();
    let rel = start - Vec2::new(path[0].x, path[0].y);
    let (lon0, lat0) = (rel.x * cs0 + rel.y * sn0, -rel.x * sn0 + rel.y * cs0);
    let theta = wrap(yaw - path[0].yaw).clamp(-MAX_ERROR, MAX_ERROR);
    // The blend's turn adds to the path's own: it is budgeted against the tightest turn each
    // way along the stretch the stop can cover (a stop off a tight turn once steered
    // 0.51 1/m). Beside a turning path an offset curve runs (1 - kappa·lat) as far as the
    // path, so its first step leaves at the vehicle's heading only with the slope scaled so.
    let v = v0.max(0.0);
    let reach = v * v / (2.0 * decel.max(0.1)) + v * decel / jerk.max(0.1) + 1.0;
    let turns = path[..n_path]
        .iter()
        .zip(&s[..n_path])
        .take_while(|&(_, &d)| d <= reach)
        .fold((0.0f32, 0.0f32), |(l, r), (p, _)| {
            (l.max(p.kappa), r.max(-p.kappa))
        });
    let stretch = (1.0 - path[0].kappa * lat0).max(0.2);
    let rate = theta.tan() * stretch;
    let blend_len = blend_length(rate, lat0, v0, turns, reach, limits);
    let slope = rate * blend_len;
    let mut blend = 0usize;
    for (q, &d) in bl[..n_path].iter_mut().zip(&s[..n_path]) {
        if d >= blend_len {
            break;
        }
        let u = d / blend_len;
        let (h00, h10) = (
            (1.0 - u) * (1.0 - u) * (1.0 + 2.0 * u),
            u * (1.0 - u) * (1.0 - u),
        );
        let (lat, lon) = (h00 * lat0 + h10 * slope, h00 * lon0);
        let (sn, cs) = q.yaw.sin_cos();
        q.x += lon * cs - lat * sn;
        q.y += lon * sn + lat * cs;
        blend += 1;
    }
    // Headings of the blended points from their neighbours (the first is the vehicle's; a
    // standing stretch keeps the heading before it).
    let mut heading = yaw;
    for j in 0..blend {
        let (i0, i1) = (j.saturating_sub(1), (j + 1).min(n_path - 1));
        let (a, b) = (bl[i0], bl[i1]);
        if j > 0 && (b.x - a.x).hypot(b.y - a.y) > 0.05 {
            heading = (b.y - a.y).atan2(b.x - a.x);
        }
        bl[j].yaw = heading;
    }
    let path = &bl[..n_path];
    arc_lengths(path, &mut s[..n_path]);
    out.t0_ns = t0_ns;
    out.num_points = TRAJ_POINTS as u32;
    let (mut dist, mut v, mut a) = (0.0f32, v0.max(0.0), if v0 > 0.0 { a0 } else { 0.0 });
    let mut dists = [0.0f32; TRAJ_POINTS];
    for j in 0..TRAJ_POINTS {
        dists[j] = dist;
        // The heading interpolated between the points' own, and the position driven along it
        // from the start (a chord's heading would step at every point of the path, a spike of
        // curvature where the stop moves less than a chord per step; positions on the chords
        // with smooth headings would turn where the points do not).
        let h = match s[..n_path].partition_point(|&x| x <= dist) {
            i if i >= n_path => path[n_path - 1].yaw,
            i => {
                // s[0] = 0 <= dist, so i >= 1.
                let (a, b) = (&path[i - 1], &path[i]);
                let u = (dist - s[i - 1]) / (s[i] - s[i - 1]).max(1e-6);
                a.yaw + wrap(b.yaw - a.yaw) * u
            }
        };
        let p = match j {
            0 => start,
            _ => {
                let q = &out.points[j - 1];
                let step = dist - dists[j - 1];
                let mid = q.yaw + 0.5 * wrap(h - q.yaw);
                Vec2::new(q.x, q.y) + step * Vec2::new(mid.cos(), mid.sin())
            }
        };
        out.points[j] = TrajPoint {
            t: j as f32 * DT,
            x: p.x,
            y: p.y,
            yaw: h,
            v,
            a,
            kappa: 0.0,
        };
        let (v_next, a_next) = brake_step(v, a, decel, jerk);
        dist += 0.5 * (v + v_next) * DT;
        a = a_next;
        v = v_next;
    }
    // Standstill points carry no acceleration.
    for p in out.points.iter_mut() {
        if p.v == 0.0 {
            p.a = 0.0;
        }
    }
    // The curvature the points turn at (a controller steers by it): heading change over
    // distance around each point, kept from the last moving stretch once standing.
    let mut last_kappa = 0.0;
    for j in 0..TRAJ_POINTS {
        let (i0, i1) = (j.saturating_sub(1), (j + 1).min(TRAJ_POINTS - 1));
        let ds = dists[i1] - dists[i0];
        if ds > 0.05 {
            last_kappa = wrap(out.points[i1].yaw - out.points[i0].yaw) / ds;
        }
        out.points[j].kappa = last_kappa;
    }
}

/// One step of a stop's speed profile from speed `v` at acceleration `a`: deceleration builds
/// up at `jerk` to `decel`, and is released at `jerk` in time to reach standstill with no step
/// in acceleration (the speed lost while releasing from `a` is a²/2j plus a step's worth).
/// Returns the speed and acceleration one step later (both 0 once standing; below 0.05 m/s is
/// standing).
fn brake_step(v: f32, a: f32, decel: f32, jerk: f32) -> (f32, f32) {
    let mut a_next = 0.0;
    if v > 0.0 {
        a_next = (a - jerk * DT).max(-decel);
        if a_next < 0.0 && v + a_next * DT < a_next * a_next / (2.0 * jerk) + a_next.abs() * DT {
            a_next = (a + jerk * DT).min(0.0);
        }
        if a_next == 0.0 && a == 0.0 {
            // Creeping: the last bit of speed goes within one step.
            a_next = -(v / DT).min(jerk * DT);
        }
    }
    let mut v_next = (v + a_next * DT).max(0.0);
    if v_next < 0.05 {
        v_next = 0.0;
    }
    (v_next, if v_next > 0.0 { a_next } else { 0.0 })
}

/// Steps a stop from `v`, `a` takes to standstill (see [`brake_step`]); `None` beyond `max`.
fn stop_steps(mut v: f32, mut a: f32, decel: f32, jerk: f32, max: usize) -> Option<usize> {
    for n in 0..=max {
        if v <= 0.0 {
            return Some(n);
        }
        (v, a) = brake_step(v, a, decel, jerk);
    }
    None
}

/// How long a published trajectory is kept as it is before its built-in stop may begin, s:
/// the monitor's horizon, so what the monitor judges is the plan, not its tail.
pub const KEEP_S: f32 = 3.0;

/// Make `traj` (points every `DT` from its first) end at standstill within `TRAJ_POINTS`: a
/// vehicle that receives nothing newer and drives it out comes to rest instead of running off
/// the end of its last plan. From the latest point that leaves room for it, the trajectory is
/// replaced by a stop along its own path (continued straight past its end), braking at
/// `comfort_decel` where a stop at that rate fits in after [`KEEP_S`], else at the least rate up
/// to 0.9 of `limits.max_decel` that does (the horizon is 8 s: a comfortable stop from
/// 30 m/s takes 12). A trajectory that already ends standing is left alone. `s` and `tmp` are
/// scratch.
pub fn end_at_standstill(
    traj: &mut Trajectory,
    comfort_decel: f32,
    limits: &LimitsConfig,
    s: &mut [f32; TRAJ_POINTS],
    tmp: &mut Trajectory,
) {
    let n = (traj.num_points as usize).min(TRAJ_POINTS);
    if n == 0 || traj.points[n - 1].v <= 0.0 {
        return;
    }
    let jerk = 0.9 * limits.max_jerk as f32;
    let hardest = (0.9 * limits.max_decel as f32).max(comfort_decel);
    let keep = ((KEEP_S / DT).round() as usize).min(n - 1);
    // The latest point a stop at `decel` can begin from and still stand by the last point.
    let latest = |decel: f32| {
        (0..n).rev().find(|&k| {
            let p = &traj.points[k];
            stop_steps(p.v.max(0.0), p.a, decel, jerk, TRAJ_POINTS - 1 - k).is_some()
        })
    };
    const RATES: usize = 6;
    let mut from = None;
    for r in 0..RATES {
        let decel = comfort_decel + (hardest - comfort_decel) * r as f32 / (RATES - 1) as f32;
        match latest(decel) {
            Some(k) if k >= keep => {
                from = Some((k, decel));
                break;
            }
            Some(k) if r == RATES - 1 => from = Some((k, decel)),
            _ => {}
        }
    }
    // Even the hardest rate from the first point does not fit (beyond the limits): from there.
    let (k, decel) = from.unwrap_or((0, hardest));
    let p = traj.points[k];
    stop_from(
        &traj.points[k..n],
        Vec2::new(p.x, p.y),
        p.yaw,
        p.v.max(0.0),
        p.a,
        decel,
        limits,
        traj.t0_ns + k as i64 * vigil_interfaces::DT_NS,
        s,
        tmp,
    );
    for (j, q) in tmp.points[..TRAJ_POINTS - k].iter().enumerate() {
        traj.points[k + j] = TrajPoint {
            t: (k + j) as f32 * DT,
            ..*q
        };
    }
    traj.num_points = TRAJ_POINTS as u32;
}

/// Largest heading error between the vehicle and its path a stop blends out, rad (beyond it,
/// the stop leaves at this angle: a vehicle pointing further across its path is not driven
/// back onto it by a stop).
const MAX_ERROR: f32 = 1.2;

/// Distance over which a stop from a pose `offset` m (lateral, left positive) off its path,
/// leaving it at `rate` (lateral metres per metre of path: the tangent of the heading error)
/// at speed `v0`, hands over to the path (see [`stop_along`]). The cubic's turn adds to the
/// path's, linearly along it: (−6·offset − 4·rate·L)/L² at its start, (6·offset + 2·rate·L)/L²
/// at its end. Over the part a stop can cover (`reach` m) it must stay within half the
/// curvature and lateral-acceleration limits and, on top of the path's own tightest turn
/// that way (`turns`: left, right, 1/m), within 0.9 of them — at least a twentieth of the
/// curvature limit and a fifth of the lateral one are given to the blend, as a path at the
/// limit cannot be joined within it. No shorter than [`BLEND_S`] at `v0`, nor than 1 m.
pub fn blend_length(
    rate: f32,
    offset: f32,
    v0: f32,
    turns: (f32, f32),
    reach: f32,
    limits: &LimitsConfig,
) -> f32 {
    let v = v0.max(0.0);
    let (kmax, lcap) = (
        limits.max_curvature as f32,
        limits.max_lat_accel as f32 / (v * v),
    );
    // A path at a limit leaves the blend a floor, larger for lateral acceleration than for
    // curvature: the stop slows down along the turn, and a blend that left a fast curve to
    // stay strictly within the limit would leave the road (a campaign saw one run 1.6 m off).
    let share =
        |cap: f32, own: f32, floor: f32| (0.5 * cap).min((0.9 * cap - own).max(floor * cap));
    let budget = |own: f32| share(kmax, own, 0.05).min(share(lcap, own, 0.2));
    let (left, right) = (budget(turns.0), budget(turns.1));
    let added =
        |l: f32, u: f32| ((-6.0 + 12.0 * u) * offset + (-4.0 + 6.0 * u) * rate * l) / (l * l);
    let fits = |l: f32| {
        [0.0, (reach / l).min(1.0)].into_iter().all(|u| {
            let c = added(l, u);
            c <= left && -c <= right
        })
    };
    let mut l = (v * BLEND_S).max(1.0);
    for _ in 0..80 {
        if fits(l) {
            break;
        }
        l *= 1.1;
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comfortable_stop_on_a_straight_path() {
        let mut path = [TrajPoint::default(); 50];
        for (i, p) in path.iter_mut().enumerate() {
            p.x = i as f32;
        }
        let mut s = [0.0; TRAJ_POINTS];
        let mut out: Trajectory = bytemuck::Zeroable::zeroed();
        let l = vigil_interfaces::config::LimitsConfig::default();
        stop_along(&path, Vec2::ZERO, 0.0, 10.0, 2.5, &l, 0, &mut s, &mut out);
        // 10 m/s at 2.5 m/s² stops after about 4 s and 20 m (a little more for the ramp).
        let last = out.points[TRAJ_POINTS - 1];
        assert!((last.x - 20.0).abs() < 0.5 && last.v == 0.0, "{last:?}");
        assert!(out.points.windows(2).all(|w| w[1].x >= w[0].x - 1e-6));
        assert_eq!(out.points[10].a, -2.5);
        let l = vigil_interfaces::config::LimitsConfig::default();
        vigil_safety::validate::validate_trajectory(&out, Vec2::ZERO, &l).unwrap();
    }

    #[test]
    fn a_stop_from_a_pose_off_the_path_is_within_the_limits_and_ends_on_it() {
        // A path along +x, sampled like the trajectory it comes from (every 0.1 s at the
        // vehicle's speed); the vehicle up to 1 m beside it, pointing up to 0.6 rad across it,
        // at 0–30 m/s, comfort and emergency braking: the stop starts at the pose, stays within
        // the limits plans are validated against, and ends on the path.
        let l = vigil_interfaces::config::LimitsConfig::default();
        let (mut s, mut cases, mut converged) = ([0.0; TRAJ_POINTS], 0, 0);
        for v0 in [0.0f32, 1.0, 3.0, 7.0, 12.0, 20.0, 30.0] {
            let mut path = [TrajPoint::default(); TRAJ_POINTS];
            for (i, p) in path.iter_mut().enumerate() {
                p.x = v0.max(1.0) * DT * i as f32;
            }
            for yaw in [-0.6f32, -0.2, 0.0, 0.1, 0.35, 0.6] {
                for off in [-1.0f32, 0.0, 0.4, 1.0] {
                    for decel in [2.5, 7.0] {
                        let start = Vec2::new(0.0, off);
                        let mut out: Trajectory = bytemuck::Zeroable::zeroed();
                        stop_along(&path, start, yaw, v0, decel, &l, 0, &mut s, &mut out);
                        let case = format!("v0 {v0} yaw {yaw} off {off} decel {decel}");
                        let p = out.points();
                        assert_eq!((p[0].x, p[0].y, p[0].yaw), (0.0, off, yaw), "{case}");
                        vigil_safety::validate::validate_trajectory(&out, start, &l)
                            .unwrap_or_else(|e| panic!("{case}: {e}"));
                        // Never wider of the path than the pose or the line it points along.
                        for q in p {
                            let wide = off.abs().max((off + q.x * yaw.tan()).abs());
                            assert!(q.y.abs() <= wide + 1e-3, "{case}: at {q:?}");
                        }
                        // On the path at the end (within 5 cm: it is driven along the
                        // headings) when the stop is longer than the blend.
                        let last = p[TRAJ_POINTS - 1];
                        if last.x
                            > blend_length(yaw.tan(), off, v0, (0.0, 0.0), f32::INFINITY, &l) + 0.5
                        {
                            assert!(last.y.abs() < 0.05, "{case}: ends at {last:?}");
                            converged += 1;
                        }
                        if v0 >= 3.0 && (yaw.abs() > 0.05 || off != 0.0) {
                            // Its first step goes the way the vehicle points.
                            let dir = (p[1].y - p[0].y).atan2(p[1].x - p[0].x);
                            assert!((dir - yaw).abs() < 0.05, "{case}: first step at {dir}");
                        }
                        cases += 1;
                    }
                }
            }
        }
        assert_eq!(cases, 7 * 6 * 4 * 2);
        assert!(
            converged > 30,
            "only {converged} stops long enough to reach the path"
        );
    }

    #[test]
    fn a_stop_on_a_coarse_curved_path_turns_as_it_declares() {
        // An arc of radius 20 m sampled every 2 m (a plan at 20 m/s), the vehicle on it at
        // 3–20 m/s: the stop steps less than a chord per tick. Its headings and curvatures
        // must be those of its own points (finite differences, as an independent checker
        // sees them), and it stays on the arc.
        let r = 20.0f32;
        let mut path = [TrajPoint::default(); TRAJ_POINTS];
        for (i, p) in path.iter_mut().enumerate() {
            let th = 2.0 * i as f32 / r;
            *p = TrajPoint {
                x: r * th.sin(),
                y: r * (1.0 - th.cos()),
                yaw: th,
                kappa: 1.0 / r,
                ..Default::default()
            };
        }
        let l = vigil_interfaces::config::LimitsConfig::default();
        let mut s = [0.0; TRAJ_POINTS];
        for v0 in [3.0f32, 8.0, 12.0] {
            let mut out: Trajectory = bytemuck::Zeroable::zeroed();
            stop_along(&path, Vec2::ZERO, 0.0, v0, 2.5, &l, 0, &mut s, &mut out);
            let p = out.points();
            for i in 2..p.len() {
                let (a, b, c) = (p[i - 2], p[i - 1], p[i]);
                let (d0, d1) = (
                    Vec2::new(b.x - a.x, b.y - a.y),
                    Vec2::new(c.x - b.x, c.y - b.y),
                );
                if d0.length() < 0.2 || d1.length() < 0.2 {
                    continue;
                }
                let turn =
                    wrap(d1.y.atan2(d1.x) - d0.y.atan2(d0.x)) / (0.5 * (d0.length() + d1.length()));
                assert!(
                    (b.kappa - turn).abs() < 0.02,
                    "v0 {v0} point {}: declares {}, turns {turn}",
                    i - 1,
                    b.kappa
                );
                assert!(
                    (turn - 1.0 / r).abs() < 0.01,
                    "v0 {v0} point {}: turns {turn}",
                    i - 1
                );
                let heading = d1.y.atan2(d1.x);
                let mid = b.yaw + 0.5 * wrap(c.yaw - b.yaw);
                assert!((heading - mid).abs() < 0.01, "v0 {v0} point {i}: heading");
                let off = (Vec2::new(c.x, c.y - r).length() - r).abs();
                assert!(off < 0.05, "v0 {v0} point {i}: {off} m off the arc");
            }
        }
    }

    #[test]
    fn a_stop_from_a_pose_off_a_tight_turn_turns_within_the_limits() {
        // A turn at up to 0.3 1/m (the limit is 0.35), left and right, sampled like the plan
        // it comes from; the vehicle up to 1 m beside it and 0.35 rad across it: the blend's
        // turn adds to the path's own, and the sum is what the vehicle must steer. Curvature
        // and lateral acceleration by finite differences of the points (an independent
        // checker's view), with the checker's slack.
        let l = vigil_interfaces::config::LimitsConfig::default();
        let mut s = [0.0; TRAJ_POINTS];
        let (mut worst, mut cases) = ((0.0f32, String::new()), 0);
        for kappa in [-0.3f32, -0.15, 0.15, 0.3] {
            for v0 in [2.5f32, 4.0, 6.0, 9.0] {
                if kappa.abs() * v0 * v0 > 0.7 * l.max_lat_accel as f32 {
                    // Beyond, the blend's floor (a fifth of the limit) may take the sum over
                    // it: the stop keeps to the road rather than to the limit.
                    continue;
                }
                let mut path = [TrajPoint::default(); TRAJ_POINTS];
                let step = v0 * DT;
                for (i, p) in path.iter_mut().enumerate() {
                    let th = kappa * step * i as f32;
                    *p = TrajPoint {
                        x: th.sin() / kappa,
                        y: (1.0 - th.cos()) / kappa,
                        yaw: th,
                        kappa,
                        v: v0,
                        ..Default::default()
                    };
                }
                for yaw in [-0.35f32, -0.1, 0.0, 0.1, 0.35] {
                    for off in [-1.0f32, -0.4, 0.0, 0.4, 1.0] {
                        // 1 m inside a 3.3 m radius the parallel curve alone turns at 0.43:
                        // no stop that starts along it can be within the limit.
                        if kappa.abs() / (1.0 - kappa.abs() * off.abs())
                            > 0.9 * l.max_curvature as f32
                        {
                            continue;
                        }
                        for decel in [2.5, 7.0] {
                            let start = Vec2::new(0.0, off);
                            let mut out: Trajectory = bytemuck::Zeroable::zeroed();
                            stop_along(&path, start, yaw, v0, decel, &l, 0, &mut s, &mut out);
                            let case =
                                format!("kappa {kappa} v0 {v0} yaw {yaw} off {off} decel {decel}");
                            cases += 1;
                            vigil_safety::validate::validate_trajectory(&out, start, &l)
                                .unwrap_or_else(|e| panic!("{case}: {e}"));
                            let p = out.points();
                            for i in 2..p.len() {
                                let (a, b, c) = (p[i - 2], p[i - 1], p[i]);
                                let d0 = Vec2::new(b.x - a.x, b.y - a.y);
                                let d1 = Vec2::new(c.x - b.x, c.y - b.y);
                                if d0.length() <= 0.2 || d1.length() <= 0.2 {
                                    continue;
                                }
                                let k = wrap(d1.y.atan2(d1.x) - d0.y.atan2(d0.x))
                                    / (0.5 * (d0.length() + d1.length()));
                                let v = d1.length() / DT;
                                assert!(
                                    k.abs() <= l.max_curvature as f32 + 0.05,
                                    "{case}: point {i} turns at {k}"
                                );
                                assert!(
                                    v * v * k.abs() <= l.max_lat_accel as f32 + 0.5,
                                    "{case}: point {i} at {v} m/s turns at {k}"
                                );
                                if k.abs() > worst.0 {
                                    worst = (k.abs(), format!("{case} point {i}"));
                                }
                            }
                        }
                    }
                }
            }
        }
        eprintln!(
            "{cases} stops, tightest turn {:.3} 1/m ({})",
            worst.0, worst.1
        );
        assert!(cases >= 300, "only {cases} stops checked");
    }

    #[test]
    fn a_stop_from_a_fast_curve_keeps_to_it() {
        // 20 m/s on a curve at 0.9 of the lateral-acceleration limit, the vehicle beside it
        // and pointing off it: the blend has almost no budget left, and must still hand over
        // to the curve rather than run straight on (a fault campaign saw a stop 1.6 m off the
        // road after 3 s of such a curve).
        let l = vigil_interfaces::config::LimitsConfig::default();
        let v0 = 20.0f32;
        let kappa = 0.9 * l.max_lat_accel as f32 / (v0 * v0);
        let r = 1.0 / kappa;
        let mut path = [TrajPoint::default(); TRAJ_POINTS];
        for (i, p) in path.iter_mut().enumerate() {
            let th = kappa * v0 * DT * i as f32;
            *p = TrajPoint {
                x: r * th.sin(),
                y: r * (1.0 - th.cos()),
                yaw: th,
                kappa,
                v: v0,
                ..Default::default()
            };
        }
        let mut s = [0.0; TRAJ_POINTS];
        for (off, yaw) in [(0.5f32, 0.05f32), (-0.5, -0.05), (0.5, -0.05), (0.0, 0.08)] {
            let mut out: Trajectory = bytemuck::Zeroable::zeroed();
            let start = Vec2::new(0.0, off);
            stop_along(&path, start, yaw, v0, 2.5, &l, 0, &mut s, &mut out);
            let wide = out
                .points()
                .iter()
                .map(|q| (Vec2::new(q.x, q.y - r).length() - r).abs())
                .fold(0.0f32, f32::max);
            assert!(
                wide <= off.abs() + 0.55,
                "off {off} yaw {yaw}: {wide:.2} m off the curve"
            );
        }
    }

    /// A plan of `n` points from the origin along a circle of curvature `kappa` (0: along x),
    /// starting at `v0` and accelerating at `a0` (not below standstill, not above 30 m/s).
    fn arc_plan(n: usize, kappa: f32, v0: f32, a0: f32) -> Trajectory {
        let mut t: Trajectory = bytemuck::Zeroable::zeroed();
        t.t0_ns = 7 * vigil_interfaces::DT_NS;
        t.num_points = n as u32;
        let (mut d, mut v) = (0.0f32, v0);
        for (i, p) in t.points[..n].iter_mut().enumerate() {
            let th = kappa * d;
            let (x, y) = if kappa.abs() < 1e-6 {
                (d, 0.0)
            } else {
                (th.sin() / kappa, (1.0 - th.cos()) / kappa)
            };
            let a = if (0.0..30.0).contains(&(v + a0 * DT)) {
                a0
            } else {
                0.0
            };
            *p = TrajPoint {
                t: i as f32 * DT,
                x,
                y,
                yaw: th,
                v,
                a,
                kappa,
            };
            d += (v + 0.5 * a * DT) * DT;
            v += a * DT;
        }
        t
    }

    #[test]
    fn every_trajectory_is_made_to_end_standing_within_the_limits() {
        let l = vigil_interfaces::config::LimitsConfig::default();
        let comfort = 2.5f32;
        let keep = (KEEP_S / DT).round() as usize;
        let mut s = [0.0; TRAJ_POINTS];
        let mut tmp: Trajectory = bytemuck::Zeroable::zeroed();
        let mut cases = 0;
        for n in [TRAJ_POINTS, 45, 12, 2] {
            for v0 in [0.5f32, 5.0, 12.0, 20.0, 29.0] {
                for a0 in [-1.5f32, 0.0, 2.0] {
                    for kappa in [0.0f32, 0.02, -0.05] {
                        if kappa.abs() * v0 * v0 > 0.8 * l.max_lat_accel as f32 {
                            continue;
                        }
                        let plan = arc_plan(n, kappa, v0, a0);
                        let mut t = plan;
                        end_at_standstill(&mut t, comfort, &l, &mut s, &mut tmp);
                        let p = t.points();
                        let case = format!("n {n} v0 {v0} a0 {a0} kappa {kappa}");
                        assert_eq!(p.len(), TRAJ_POINTS, "{case}");
                        assert_eq!(p[TRAJ_POINTS - 1].v, 0.0, "{case}: ends moving");
                        vigil_safety::validate::validate_trajectory(&t, Vec2::ZERO, &l)
                            .unwrap_or_else(|e| panic!("{case}: {e}"));
                        // The plan is kept as it was up to where its stop begins, and that is
                        // no earlier than the keep time where the plan is that long.
                        let kept = (0..n).take_while(|&i| p[i] == plan.points[i]).count();
                        assert!(kept >= keep.min(n - 1), "{case}: only {kept} points kept");
                        // It stays on the plan's circle (or its straight continuation).
                        for q in &p[..n] {
                            let off = if kappa == 0.0 {
                                q.y.abs()
                            } else {
                                ((Vec2::new(q.x, q.y) - Vec2::new(0.0, 1.0 / kappa)).length()
                                    - 1.0 / kappa.abs())
                                .abs()
                            };
                            assert!(off < 0.05, "{case}: {off} m off the plan's path");
                        }
                        // Comfortable where a comfortable stop fits after the keep time.
                        let v_keep = plan.points[keep.min(n - 1)].v;
                        let hardest = p.iter().map(|q| -q.a).fold(0.0f32, f32::max);
                        if n == TRAJ_POINTS
                            && v_keep < 0.5 * comfort * (TRAJ_POINTS - keep - 12) as f32 * DT
                        {
                            // (The last creeping step may take 0.9 · jerk · DT.)
                            let creep = 0.9 * l.max_jerk as f32 * DT;
                            assert!(
                                hardest <= comfort.max(creep) + 1e-3,
                                "{case}: brakes at {hardest}"
                            );
                        }
                        assert!(hardest <= 0.9 * l.max_decel as f32 + 1e-3, "{case}");
                        cases += 1;
                    }
                }
            }
        }
        assert!(cases >= 100, "{cases}");
        // A trajectory that already ends standing is left as it is.
        let mut standing = arc_plan(30, 0.0, 0.0, 0.0);
        let before = standing;
        end_at_standstill(&mut standing, comfort, &l, &mut s, &mut tmp);
        assert_eq!(standing, before);
    }

    #[test]
    fn emergency_stop_without_path_goes_straight() {
        let mut s = [0.0; TRAJ_POINTS];
        let mut out: Trajectory = bytemuck::Zeroable::zeroed();
        stop_along(
            &[],
            Vec2::new(1.0, 1.0),
            core::f32::consts::FRAC_PI_2,
            14.0,
            7.0,
            &vigil_interfaces::config::LimitsConfig::default(),
            5,
            &mut s,
            &mut out,
        );
        let last = out.points[TRAJ_POINTS - 1];
        assert!(
            last.y > 15.0 && last.y < 17.0 && (last.x - 1.0).abs() < 1e-4,
            "{last:?}"
        );
        assert_eq!(out.t0_ns, 5);
        // The emergency stop is within the limits plans are validated against.
        let l = vigil_interfaces::config::LimitsConfig::default();
        vigil_safety::validate::validate_trajectory(&out, Vec2::new(1.0, 1.0), &l).unwrap();
    }
}
