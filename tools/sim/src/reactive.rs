//! Reactive agents (`--reactive`): each vehicle follows the path it drove in the log, tracking
//! its logged progress when the way is clear, and an IDM that reacts to the ego and to the other
//! agents when it is not. Pedestrians and vehicles that never moved replay their log.

use vigil_interfaces::AgentKind;

use crate::agent::{AgentState, EgoShape, EgoState};
use crate::geom::{Polyline, V2, wrap};
use crate::log::Log;
use crate::scenario::{DT, Idm};

#[derive(Debug, Clone)]
struct Agent {
    track: usize,
    /// The logged path and the arc length of each logged state on it (`None`: replay).
    path: Option<(Polyline, Vec<f64>)>,
    s: f64,
    v: f64,
    active: bool,
    done: bool,
}

/// All reactive agents of a run.
#[derive(Debug, Clone)]
pub struct Reactive {
    agents: Vec<Agent>,
    idm: Idm,
}

impl Reactive {
    /// Agents starting from the log at index `i0`.
    pub fn new(log: &Log, i0: usize) -> Self {
        let agents = log
            .tracks
            .iter()
            .enumerate()
            .map(|(k, t)| {
                let mut path = None;
                if t.kind != AgentKind::Pedestrian {
                    let pts: Vec<V2> = t.states.iter().map(|s| s.pos()).collect();
                    let mut moved = 0.0;
                    for w in pts.windows(2) {
                        moved += w[0].distance(w[1]);
                    }
                    if moved > 1.0 {
                        let mut clean = vec![pts[0]];
                        for p in &pts[1..] {
                            if clean.last().unwrap().distance(*p) > 0.05 {
                                clean.push(*p);
                            }
                        }
                        if clean.len() >= 2 {
                            let mut line = Polyline::new(clean);
                            // Extend past the end so a late agent can finish its drive.
                            let e = line.end();
                            let h = line.heading_at(line.length());
                            let mut p2 = line.points().to_vec();
                            p2.push(e + crate::geom::dir(h) * 60.0);
                            line = Polyline::new(p2);
                            let mut ss = Vec::with_capacity(t.states.len());
                            let mut last = 0.0;
                            for st in &t.states {
                                let pr = line.project_near(st.pos(), last - 1.0, last + 20.0);
                                last = pr.s.max(last);
                                ss.push(last);
                            }
                            path = Some((line, ss));
                        }
                    }
                }
                let (s, v) = match (&path, t.at(i0)) {
                    (Some((_, ss)), Some(st)) => (ss[i0 - t.first], st.v),
                    _ => (0.0, 0.0),
                };
                Agent {
                    track: k,
                    path,
                    s,
                    v,
                    active: t.at(i0).is_some(),
                    done: t.last() < i0,
                }
            })
            .collect();
        Self {
            agents,
            idm: Idm {
                a: 2.0,
                b: 2.5,
                t: 1.0,
                s0: 2.0,
            },
        }
    }

    /// States at log index `i` (call `step` to move from `i` to `i + 1`).
    pub fn states(&self, log: &Log, i: usize) -> Vec<AgentState> {
        let mut out = vec![];
        for a in &self.agents {
            let t = &log.tracks[a.track];
            if a.done {
                continue;
            }
            match &a.path {
                None => {
                    if let Some(s) = t.at(i) {
                        out.push(*s);
                    }
                }
                Some((line, _)) => {
                    if !a.active {
                        continue;
                    }
                    let p = line.point_at(a.s);
                    let yaw = if a.v > 0.2 || a.s > 0.5 {
                        line.heading_at(a.s)
                    } else {
                        t.states[0].yaw
                    };
                    out.push(AgentState {
                        id: t.id,
                        kind: t.kind,
                        x: p.x,
                        y: p.y,
                        yaw: wrap(yaw),
                        v: a.v,
                        length: t.length,
                        width: t.width,
                    });
                }
            }
        }
        out.sort_by_key(|a| a.id);
        out
    }

    /// Advance from log index `i` to `i + 1`, reacting to the ego and to each other.
    pub fn step(&mut self, log: &Log, i: usize, ego: &EgoState, shape: &EgoShape) {
        let now = self.states(log, i);
        let ego_box = (ego.pos(), ego.yaw, ego.v, 0.5 * shape.length, shape.width);
        let mut next: Vec<(f64, f64, bool, bool)> = Vec::with_capacity(self.agents.len());
        for a in &self.agents {
            let t = &log.tracks[a.track];
            let Some((line, ss)) = &a.path else {
                next.push((a.s, a.v, t.at(i + 1).is_some(), t.last() < i + 1));
                continue;
            };
            if !a.active {
                // Appears when its log does.
                let act = t.at(i + 1).is_some();
                let (s, v) = if act {
                    (ss[i + 1 - t.first], t.at(i + 1).unwrap().v)
                } else {
                    (a.s, a.v)
                };
                next.push((s, v, act, false));
                continue;
            }
            // Follow the log where it is.
            let k = (i + 1).saturating_sub(t.first).min(t.states.len() - 1);
            let (s_log, v_log) = if i < t.last() {
                (ss[k], t.states[k].v)
            } else {
                (f64::INFINITY, t.states.last().unwrap().v)
            };
            let a_log = if i < t.last() && k >= 1 {
                (t.states[k].v - t.states[k - 1].v) / DT
            } else {
                0.0
            };
            let mut acc = if s_log.is_finite() {
                a_log + 1.0 * (v_log - a.v) + 0.5 * (s_log - DT * a.v - a.s)
            } else {
                self.idm.accel(a.v, v_log.max(3.0), f64::INFINITY, 0.0)
            };
            // React to whatever is on its path ahead.
            let me = line.point_at(a.s);
            let hl = 0.5 * t.length;
            let mut consider = |pos: V2, yaw: f64, v: f64, ohl: f64, ow: f64| {
                if pos.distance(me) > 70.0 {
                    return;
                }
                let pr = line.project_near(pos, a.s, a.s + 70.0);
                if pr.s <= a.s || pr.lat.abs() > 0.5 * (t.width + ow) + 0.3 {
                    return;
                }
                let dh = wrap(yaw - line.heading_at(pr.s));
                let gap = pr.s - a.s - hl - ohl;
                let v_along = (v * dh.cos()).max(0.0);
                acc = acc.min(
                    self.idm
                        .accel(a.v, v_log.max(a.v).max(1.0), gap, a.v - v_along),
                );
            };
            consider(ego_box.0, ego_box.1, ego_box.2, ego_box.3, ego_box.4);
            for o in &now {
                if o.id != t.id {
                    consider(o.pos(), o.yaw, o.v, 0.5 * o.length, o.width);
                }
            }
            let acc = acc.clamp(-7.0, 2.5);
            let v1 = (a.v + acc * DT).max(0.0);
            let s1 = a.s + 0.5 * (a.v + v1) * DT;
            let done = s1 >= line.length() - 1.0 || (i + 1 > t.last() && s1 >= *ss.last().unwrap());
            next.push((s1, v1, true, done));
        }
        for (a, (s, v, act, done)) in self.agents.iter_mut().zip(next) {
            a.s = s;
            a.v = v;
            a.active = act;
            a.done = a.done || done;
        }
    }
}
