//! Trajectory tracking on a kinematic bicycle model.
//!
//! Lateral: curvature feed-forward plus feedback on lateral and heading error, with gains that
//! make the error dynamics critically damped over a distance that grows with speed (the
//! kinematic form of an LQR tracker). Longitudinal: feed-forward acceleration plus speed and
//! along-track position feedback (a PD, with the plan's own acceleration as the integral
//! term). Steering angle, steering rate and acceleration are limited as on a real car.

use vigil_interfaces::{TRAJ_POINTS, TrajPoint, Trajectory};

use crate::agent::{EgoShape, EgoState};
use crate::geom::{Polyline, V2, dir, wrap};

/// A trajectory point in `f64` (scene frame, `t` seconds after the plan's start).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlanPoint {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    pub v: f64,
    pub a: f64,
    pub kappa: f64,
}

impl PlanPoint {
    pub fn pos(&self) -> V2 {
        V2::new(self.x, self.y)
    }
}

/// Convert points to a wire trajectory starting at `t0_ns`.
pub fn to_trajectory(points: &[PlanPoint], t0_ns: i64) -> Trajectory {
    let mut tr: Trajectory = bytemuck::Zeroable::zeroed();
    tr.t0_ns = t0_ns;
    let n = points.len().min(TRAJ_POINTS);
    tr.num_points = n as u32;
    for (o, p) in tr.points.iter_mut().zip(points) {
        *o = TrajPoint {
            t: p.t as f32,
            x: p.x as f32,
            y: p.y as f32,
            yaw: wrap(p.yaw) as f32,
            v: p.v as f32,
            a: p.a as f32,
            kappa: p.kappa as f32,
        };
    }
    tr
}

/// Convert a wire trajectory back to points.
pub fn from_trajectory(tr: &Trajectory) -> Vec<PlanPoint> {
    tr.points()
        .iter()
        .map(|p| PlanPoint {
            t: p.t as f64,
            x: p.x as f64,
            y: p.y as f64,
            yaw: p.yaw as f64,
            v: p.v as f64,
            a: p.a as f64,
            kappa: p.kappa as f64,
        })
        .collect()
}

/// Actuation limits.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub max_steer: f64,
    pub max_steer_rate: f64,
    pub max_accel: f64,
    pub max_decel: f64,
    /// Above the speed `power_limit / max_accel` the acceleration is at most
    /// `power_limit / v`, m²/s³ (CommonRoad's vehicle models: `a_max · v_switch`, the engine's
    /// power); infinite for no such limit.
    pub power_limit: f64,
    /// Bound on the total acceleration `√(a_lon² + a_lat²)`, m/s² (CommonRoad's friction
    /// circle): the steering angle is held where the lateral part stays inside it. Infinite
    /// for none.
    pub friction: f64,
}

impl Limits {
    /// The largest acceleration at speed `v`.
    pub fn max_accel_at(&self, v: f64) -> f64 {
        if v > 0.0 {
            self.max_accel.min(self.power_limit / v)
        } else {
            self.max_accel
        }
    }
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_steer: 0.6,
            max_steer_rate: 0.8,
            max_accel: 3.0,
            max_decel: 8.0,
            power_limit: f64::INFINITY,
            friction: f64::INFINITY,
        }
    }
}

/// The tracker and vehicle model.
#[derive(Debug, Clone)]
pub struct Tracker {
    pub shape: EgoShape,
    pub limits: Limits,
    /// Distance from the state's reference point back to the rear axle, metres, along the
    /// heading. The bicycle's rear axle moves along the heading; a state at the vehicle's
    /// centre (CommonRoad's solution states) sweeps sideways in a turn. 0 (the simulator's
    /// choice) makes the state the rear axle itself.
    pub rear_axle_offset: f64,
}

fn lerp(a: f64, b: f64, u: f64) -> f64 {
    a + (b - a) * u
}

/// Interpolate a plan at time `t`.
fn at_time(points: &[PlanPoint], t: f64) -> PlanPoint {
    if points.len() == 1 || t <= points[0].t {
        return points[0];
    }
    for w in points.windows(2) {
        if t <= w[1].t {
            let u = (t - w[0].t) / (w[1].t - w[0].t).max(1e-9);
            return PlanPoint {
                t,
                x: lerp(w[0].x, w[1].x, u),
                y: lerp(w[0].y, w[1].y, u),
                yaw: w[0].yaw + wrap(w[1].yaw - w[0].yaw) * u,
                v: lerp(w[0].v, w[1].v, u),
                a: lerp(w[0].a, w[1].a, u),
                kappa: lerp(w[0].kappa, w[1].kappa, u),
            };
        }
    }
    *points.last().unwrap()
}

impl Tracker {
    pub fn new(shape: EgoShape) -> Self {
        Self {
            shape,
            limits: Limits::default(),
            rear_axle_offset: 0.0,
        }
    }

    /// Commands `(acceleration, steering target)` to follow `plan`, `t_rel` seconds after its
    /// start.
    pub fn control(&self, ego: &EgoState, plan: &[PlanPoint], t_rel: f64) -> (f64, f64) {
        if plan.is_empty() {
            return (-self.limits.max_decel.min(4.0), ego.steer);
        }
        // Longitudinal.
        let r = at_time(plan, t_rel);
        let e_s = ((r.pos() - ego.pos()).dot(dir(r.yaw))).clamp(-3.0, 3.0);
        let mut a = r.a + 1.2 * (r.v - ego.v) + 0.4 * e_s;
        if r.v < 0.05 && ego.v < 0.3 && r.a <= 0.0 {
            a = a.min(-1.0); // hold the stop
        }
        let a = a.clamp(-self.limits.max_decel, self.limits.max_accel_at(ego.v));

        // Lateral: project on the plan's path, extended 10 m past its end.
        let mut pts: Vec<V2> = plan.iter().map(|p| p.pos()).collect();
        let last = plan.last().unwrap();
        pts.push(last.pos() + dir(last.yaw) * 10.0);
        let mut cleaned: Vec<V2> = vec![];
        for p in pts {
            if cleaned.last().is_none_or(|q: &V2| q.distance(p) > 0.05) {
                cleaned.push(p);
            }
        }
        if cleaned.len() < 2 {
            return (a, ego.steer);
        }
        let path = Polyline::new(cleaned.clone());
        let pr = path.project(ego.pos());
        // Reference heading and curvature at the foot point: interpolate the plan by distance.
        let mut acc = 0.0;
        let mut ref_yaw = path.heading_at(pr.s);
        let mut kappa = 0.0;
        let mut k_prev = plan[0];
        for p in plan.iter().skip(1) {
            let d = k_prev.pos().distance(p.pos());
            if acc + d >= pr.s && d > 1e-6 {
                let u = ((pr.s - acc) / d).clamp(0.0, 1.0);
                kappa = lerp(k_prev.kappa, p.kappa, u);
                ref_yaw = k_prev.yaw + wrap(p.yaw - k_prev.yaw) * u;
                break;
            }
            acc += d;
            k_prev = *p;
            kappa = p.kappa;
        }
        let e_y = pr.lat;
        let e_h = wrap(ego.yaw - ref_yaw);
        let lc = (1.0 * ego.v).max(5.0);
        let k_cmd = kappa - e_y / (lc * lc) - 2.0 * e_h / lc;
        let steer = (self.shape.wheelbase * k_cmd)
            .atan()
            .clamp(-self.limits.max_steer, self.limits.max_steer);
        (a, steer)
    }

    /// Integrate the kinematic bicycle over `dt` with commands `(a, steer_target)`.
    pub fn integrate(&self, ego: &EgoState, a: f64, steer_target: f64, dt: f64) -> EgoState {
        let sub = 5;
        let h = dt / sub as f64;
        let b = self.rear_axle_offset;
        let mut s = *ego;
        s.x -= b * ego.yaw.cos();
        s.y -= b * ego.yaw.sin();
        let v_start = ego.v;
        for _ in 0..sub {
            let ds = (steer_target - s.steer).clamp(
                -self.limits.max_steer_rate * h,
                self.limits.max_steer_rate * h,
            );
            let v0 = s.v;
            let a_lon = a.min(self.limits.max_accel_at(v0));
            let mut max_steer = self.limits.max_steer;
            if self.limits.friction.is_finite() && v0 > 0.1 {
                let lat = (self.limits.friction.powi(2) - a_lon * a_lon)
                    .max(0.0)
                    .sqrt();
                max_steer = max_steer.min((lat * self.shape.wheelbase / (v0 * v0)).atan());
            }
            s.steer = (s.steer + ds).clamp(-max_steer, max_steer);
            let v1 = (v0 + a_lon * h).max(0.0);
            let vm = 0.5 * (v0 + v1);
            let yaw_rate = vm * s.steer.tan() / self.shape.wheelbase;
            let yaw_mid = s.yaw + 0.5 * yaw_rate * h;
            s.x += vm * yaw_mid.cos() * h;
            s.y += vm * yaw_mid.sin() * h;
            s.yaw = wrap(s.yaw + yaw_rate * h);
            s.v = v1;
        }
        s.x += b * s.yaw.cos();
        s.y += b * s.yaw.sin();
        s.a = (s.v - v_start) / dt;
        s
    }

    /// One closed-loop step: control towards `plan` and integrate.
    pub fn step(&self, ego: &EgoState, plan: &[PlanPoint], t_rel: f64, dt: f64) -> EgoState {
        let (a, steer) = self.control(ego, plan, t_rel);
        self.integrate(ego, a, steer, dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape() -> EgoShape {
        EgoShape {
            length: 4.8,
            width: 1.9,
            wheelbase: 2.9,
        }
    }

    #[test]
    fn tracks_a_circle_closely() {
        let r = 30.0;
        let v = 8.0;
        let tr = Tracker::new(shape());
        let mut ego = EgoState {
            x: 0.0,
            y: -0.5,
            yaw: 0.0,
            v,
            a: 0.0,
            steer: 0.0,
        };
        let mut worst: f64 = 0.0;
        for k in 0..100 {
            let t0 = k as f64 * 0.1;
            let plan: Vec<PlanPoint> = (0..=80)
                .map(|i| {
                    let th = (t0 + i as f64 * 0.1) * v / r;
                    PlanPoint {
                        t: i as f64 * 0.1,
                        x: r * th.sin(),
                        y: r * (1.0 - th.cos()),
                        yaw: th,
                        v,
                        a: 0.0,
                        kappa: 1.0 / r,
                    }
                })
                .collect();
            ego = tr.step(&ego, &plan, 0.0, 0.1);
            if k > 30 {
                let d = ((ego.x).powi(2) + (ego.y - r).powi(2)).sqrt() - r;
                worst = worst.max(d.abs());
            }
        }
        assert!(worst < 0.15, "lateral error {worst}");
    }

    #[test]
    fn stops_and_holds() {
        let tr = Tracker::new(shape());
        let mut ego = EgoState {
            v: 5.0,
            ..Default::default()
        };
        for _ in 0..60 {
            let plan: Vec<PlanPoint> = (0..=80)
                .map(|i| {
                    let t = i as f64 * 0.1;
                    let v = (ego.v - 2.0 * t).max(0.0);
                    PlanPoint {
                        t,
                        x: ego.x + 1.0 * t,
                        y: 0.0,
                        yaw: 0.0,
                        v,
                        a: if v > 0.0 { -2.0 } else { 0.0 },
                        kappa: 0.0,
                    }
                })
                .collect();
            ego = tr.step(&ego, &plan, 0.0, 0.1);
        }
        assert!(ego.v < 1e-9);
    }
}
