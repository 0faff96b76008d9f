//! CommonRoad solution files: what a run drove, in the format the CommonRoad benchmark and its
//! tools read and write (`commonroad.common.solution`), so a result can be checked by the
//! official feasibility checker and submitted, and so another planner's drive can be scored by
//! this crate's own measures ([`crate::score`]).
//!
//! vigil writes one KS trajectory of CommonRoad vehicle type 2 (the BMW 320i whose footprint
//! the closed loop uses, [`crate::EgoShape`]) per file: `KS2:SM1:<scenario>:<version>`. Its
//! states are at the scenario's own time steps from the planning problem's initial step, and
//! their position is the vehicle's centre (the drivability checker's KS model takes
//! `position − b·(cos ψ, sin ψ)` as the rear axle). The reader takes the trajectory kinds whose
//! states carry position, orientation and speed (KS, ST, MB); input vectors and point-mass
//! trajectories are refused naming what the file holds.

use std::fmt::Write as _;
use std::path::Path;

use thiserror::Error;
use vigil_sim::tracker::Tracker;

use crate::geom::wrap;
use crate::scene::EgoState;

/// The vehicle of vigil's solutions: kinematic single track (KS), vehicle type 2.
pub const VEHICLE: &str = "KS2";
/// The cost function named in vigil's solutions (CommonRoad's `SM1`; the benchmark scores
/// it, vigil does not optimise it).
pub const COST: &str = "SM1";

/// One state of a solution trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolutionState {
    /// The scenario's time step.
    pub time_step: u32,
    /// Vehicle centre, scenario frame, metres.
    pub x: f64,
    pub y: f64,
    /// Front-wheel steering angle, rad (KS only; 0 where a file has none).
    pub steering_angle: f64,
    pub velocity: f64,
    pub orientation: f64,
}

/// A solution of one planning problem.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// Vehicle id of the benchmark id, e.g. `KS2`.
    pub vehicle: String,
    /// Cost id, e.g. `SM1`.
    pub cost: String,
    /// The scenario's benchmark id, e.g. `USA_US101-4_1_T-1`.
    pub scenario_id: String,
    /// The scenario's format version, e.g. `2020a`.
    pub version: String,
    pub planning_problem: u32,
    /// Seconds the planner took, if stated.
    pub computation_time_s: Option<f64>,
    /// In increasing time-step order, consecutive steps.
    pub states: Vec<SolutionState>,
}

/// Why a solution file could not be read.
#[derive(Debug, Error)]
pub enum SolutionError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("not XML: {0}")]
    Xml(#[from] roxmltree::Error),
    #[error("the root element is <{0}>, not <CommonRoadSolution>")]
    Root(String),
    #[error(
        "benchmark_id `{0}`: expected VEHICLE:COST:SCENARIO:VERSION, e.g. KS2:SM1:USA_US101-4_1_T-1:2020a"
    )]
    BenchmarkId(String),
    #[error("{0} planning problem solutions: only files with exactly one are read")]
    Count(usize),
    #[error(
        "<{0}>: only KS, ST and MB trajectories (states with x, y, orientation, velocity) are read; input vectors and point-mass trajectories are not"
    )]
    Kind(String),
    #[error("<{kind} planningProblem=…>: `{text}` is not a planning problem id")]
    Problem { kind: String, text: String },
    #[error("state {index}: <{field}> {problem}")]
    Field {
        index: usize,
        field: &'static str,
        problem: String,
    },
    #[error("the trajectory has no states")]
    Empty,
    #[error("state {index}: time step {got} follows {prev}: the steps must be consecutive")]
    Steps { index: usize, prev: u32, got: u32 },
}

impl Solution {
    /// `VEHICLE:COST:SCENARIO:VERSION`.
    pub fn benchmark_id(&self) -> String {
        format!(
            "{}:{}:{}:{}",
            self.vehicle, self.cost, self.scenario_id, self.version
        )
    }

    /// The solution as CommonRoad solution XML (what `CommonRoadSolutionWriter` writes).
    pub fn to_xml(&self) -> String {
        let mut s = String::from("<?xml version=\"1.0\" encoding=\"utf-8\"?>\n");
        let _ = write!(
            s,
            "<CommonRoadSolution benchmark_id=\"{}\"",
            xml_escape(&self.benchmark_id())
        );
        if let Some(c) = self.computation_time_s {
            let _ = write!(s, " computation_time=\"{c:.6}\"");
        }
        s.push_str(">\n");
        let (traj, state) = kind_tags(&self.vehicle);
        let _ = writeln!(
            s,
            "  <{traj} planningProblem=\"{}\">",
            self.planning_problem
        );
        for st in &self.states {
            let _ = writeln!(
                s,
                "    <{state}><x>{:.6}</x><y>{:.6}</y><steeringAngle>{:.6}</steeringAngle><velocity>{:.6}</velocity><orientation>{:.6}</orientation><time>{}</time></{state}>",
                st.x, st.y, st.steering_angle, st.velocity, st.orientation, st.time_step
            );
        }
        let _ = writeln!(s, "  </{traj}>");
        s.push_str("</CommonRoadSolution>\n");
        s
    }

    /// Reads a solution document.
    pub fn parse(text: &str) -> Result<Self, SolutionError> {
        let doc = roxmltree::Document::parse(text)?;
        let root = doc.root_element();
        if root.tag_name().name() != "CommonRoadSolution" {
            return Err(SolutionError::Root(root.tag_name().name().to_string()));
        }
        let id = root.attribute("benchmark_id").unwrap_or("");
        let parts: Vec<&str> = id.split(':').collect();
        if parts.len() != 4 || parts.iter().any(|p| p.is_empty()) {
            return Err(SolutionError::BenchmarkId(id.to_string()));
        }
        let computation_time_s = root
            .attribute("computation_time")
            .and_then(|c| c.parse::<f64>().ok())
            .filter(|c| c.is_finite());
        let trajs: Vec<_> = root.children().filter(|n| n.is_element()).collect();
        if trajs.len() != 1 {
            return Err(SolutionError::Count(trajs.len()));
        }
        let t = trajs[0];
        let kind = t.tag_name().name().to_string();
        let state_tag = match kind.as_str() {
            "ksTrajectory" => "ksState",
            "stTrajectory" => "stState",
            "mbTrajectory" => "mbState",
            _ => return Err(SolutionError::Kind(kind)),
        };
        let pp = t.attribute("planningProblem").unwrap_or("");
        let planning_problem = pp
            .trim()
            .parse::<u32>()
            .map_err(|_| SolutionError::Problem {
                kind: kind.clone(),
                text: pp.to_string(),
            })?;
        let mut states = vec![];
        for (index, n) in t
            .children()
            .filter(|n| n.is_element() && n.tag_name().name() == state_tag)
            .enumerate()
        {
            let num = |field: &'static str, required: bool| -> Result<f64, SolutionError> {
                let Some(e) = n.children().find(|c| c.tag_name().name() == field) else {
                    return if required {
                        Err(SolutionError::Field {
                            index,
                            field,
                            problem: "is missing".into(),
                        })
                    } else {
                        Ok(0.0)
                    };
                };
                let txt = e.text().unwrap_or("").trim();
                txt.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| SolutionError::Field {
                        index,
                        field,
                        problem: format!("`{txt}` is not a finite number"),
                    })
            };
            let time = num("time", true)?;
            if time < 0.0 || time.fract() != 0.0 || time > u32::MAX as f64 {
                return Err(SolutionError::Field {
                    index,
                    field: "time",
                    problem: format!("{time} is not a time step"),
                });
            }
            states.push(SolutionState {
                time_step: time as u32,
                x: num("x", true)?,
                y: num("y", true)?,
                steering_angle: num("steeringAngle", false)?,
                velocity: num("velocity", true)?,
                orientation: num("orientation", true)?,
            });
        }
        if states.is_empty() {
            return Err(SolutionError::Empty);
        }
        states.sort_by_key(|s| s.time_step);
        for (index, w) in states.windows(2).enumerate() {
            if w[1].time_step != w[0].time_step + 1 {
                return Err(SolutionError::Steps {
                    index: index + 1,
                    prev: w[0].time_step,
                    got: w[1].time_step,
                });
            }
        }
        Ok(Self {
            vehicle: parts[0].to_string(),
            cost: parts[1].to_string(),
            scenario_id: parts[2].to_string(),
            version: parts[3].to_string(),
            planning_problem,
            computation_time_s,
            states,
        })
    }

    /// Reads a solution file.
    pub fn read_file(path: &Path) -> Result<Self, SolutionError> {
        let text = std::fs::read_to_string(path).map_err(|source| SolutionError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text)
    }

    /// The driven states at 0.1 s ticks from the first state (linear between the file's
    /// steps, `dt` seconds apart), for the measures that the closed loop takes at its ticks.
    pub fn ticks(&self, dt: f64) -> Vec<EgoState> {
        let tick = crate::eval::DT_S;
        let span = (self.states.len() - 1) as f64 * dt;
        let n = (span / tick + 1e-6).floor() as usize + 1;
        let mut out: Vec<EgoState> = Vec::with_capacity(n);
        for k in 0..n {
            let u = k as f64 * tick / dt;
            let i = (u.floor() as usize).min(self.states.len() - 1);
            let f = u - i as f64;
            let a = self.states[i];
            let b = self.states[(i + 1).min(self.states.len() - 1)];
            let l = |p: f64, q: f64| p + (q - p) * f;
            let v = l(a.velocity, b.velocity);
            let acc = out.last().map_or(0.0, |p| (v - p.v) / tick);
            out.push(EgoState {
                x: l(a.x, b.x),
                y: l(a.y, b.y),
                yaw: wrap(a.orientation + wrap(b.orientation - a.orientation) * f),
                v,
                a: acc,
                steer: l(a.steering_angle, b.steering_angle),
            });
        }
        out
    }
}

fn kind_tags(vehicle: &str) -> (&'static str, &'static str) {
    match vehicle.get(..2) {
        Some("ST") => ("stTrajectory", "stState"),
        Some("MB") => ("mbTrajectory", "mbState"),
        _ => ("ksTrajectory", "ksState"),
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The closed loop's drive at the scenario's time steps.
///
/// `ticks[i]` is the ego at `i · 0.1 s` after the initial step `first_step`, and
/// `commands[i]` the `(acceleration, steering target)` the tracker applied from it; a step
/// between two ticks is the tracker's own integration of that tick's command up to the step's
/// time, so the states are on the path the vehicle drove (not a straight-line blend of it).
pub fn sample(
    ticks: &[EgoState],
    commands: &[(f64, f64)],
    tracker: &Tracker,
    first_step: u32,
    dt: f64,
) -> Vec<SolutionState> {
    let tick = crate::eval::DT_S;
    let Some(last) = ticks.len().checked_sub(1) else {
        return vec![];
    };
    let span = last as f64 * tick;
    let mut out = vec![];
    for k in 0.. {
        let tau = k as f64 * dt;
        if tau > span + 1e-9 {
            break;
        }
        let q = tau / tick;
        let i = ((q + 1e-9).floor() as usize).min(last);
        let r = tau - i as f64 * tick;
        let e = match commands.get(i) {
            Some(&(a, steer)) if r > 1e-9 => tracker.integrate(&ticks[i], a, steer, r),
            _ => ticks[i],
        };
        out.push(SolutionState {
            time_step: first_step + k,
            x: e.x,
            y: e.y,
            steering_angle: e.steer,
            velocity: e.v,
            orientation: e.yaw,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sol(states: Vec<SolutionState>) -> Solution {
        Solution {
            vehicle: VEHICLE.into(),
            cost: COST.into(),
            scenario_id: "ZAM_Test-1_1_T-1".into(),
            version: "2020a".into(),
            planning_problem: 7,
            computation_time_s: Some(1.5),
            states,
        }
    }

    fn st(k: u32, x: f64) -> SolutionState {
        SolutionState {
            time_step: k,
            x,
            y: -1.0,
            steering_angle: 0.01,
            velocity: 10.0,
            orientation: 0.2,
        }
    }

    #[test]
    fn written_and_read_back() {
        let s = sol((0..5).map(|k| st(k, k as f64)).collect());
        let xml = s.to_xml();
        assert!(xml.contains("benchmark_id=\"KS2:SM1:ZAM_Test-1_1_T-1:2020a\""));
        assert_eq!(Solution::parse(&xml).unwrap(), s);
    }

    #[test]
    fn refusals_name_what_is_wrong() {
        let good = sol((3..6).map(|k| st(k, k as f64)).collect()).to_xml();
        let cases = [
            (good.replace("KS2:SM1:", "KS2:"), "benchmark_id"),
            (
                good.replace("<time>4</time>", "<time>9</time>"),
                "consecutive",
            ),
            (good.replace("<x>4.000000</x>", "<x>nan</x>"), "<x>"),
            (good.replace("<y>-1.000000</y>", ""), "<y> is missing"),
            (good.replace("ksTrajectory", "inputVector"), "input vectors"),
            (
                good.replace("planningProblem=\"7\"", "planningProblem=\"a\""),
                "`a`",
            ),
            ("<a/>".to_string(), "<a>"),
            ("<CommonRoadSolution".to_string(), "not XML"),
        ];
        for (text, needle) in cases {
            let e = Solution::parse(&text).expect_err(needle).to_string();
            assert!(e.contains(needle), "{e:?} does not name {needle:?}");
        }
    }

    #[test]
    fn ticks_interpolate_between_steps() {
        let s = sol((0..3).map(|k| st(k, 4.0 * k as f64)).collect());
        let t = s.ticks(0.2);
        assert_eq!(t.len(), 5);
        for (k, e) in t.iter().enumerate() {
            assert!((e.x - 2.0 * k as f64).abs() < 1e-9, "{k}: {}", e.x);
        }
        assert_eq!(s.ticks(0.1).len(), 3);
    }

    #[test]
    fn samples_fall_on_the_driven_path() {
        let tracker = Tracker::new(vigil_sim::agent::EgoShape {
            length: 4.5,
            width: 1.6,
            wheelbase: 2.578,
        });
        let mut e = EgoState {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
            v: 10.0,
            a: 0.0,
            steer: 0.0,
        };
        let cmd = (1.0, 0.3);
        let mut ticks = vec![e];
        for _ in 0..4 {
            e = tracker.integrate(&e, cmd.0, cmd.1, 0.1);
            ticks.push(e);
        }
        let cmds = vec![cmd; 4];
        // 0.04 s steps: the samples at 0.2 s and 0.4 s are ticks, the others integrated.
        let s = sample(&ticks, &cmds, &tracker, 12, 0.04);
        assert_eq!(s.len(), 11);
        assert_eq!(s[0].time_step, 12);
        assert_eq!((s[5].x, s[5].y), (ticks[2].x, ticks[2].y));
        // A sample between ticks equals integrating the whole way at the finer step.
        let direct = tracker.integrate(&ticks[0], cmd.0, cmd.1, 0.04);
        assert!((s[1].x - direct.x).abs() < 1e-9 && (s[1].y - direct.y).abs() < 1e-9);
        // At 0.2 s steps every other tick.
        let s2 = sample(&ticks, &cmds, &tracker, 0, 0.2);
        assert_eq!(s2.len(), 3);
        assert_eq!(s2[2].x, ticks[4].x);
    }
}
