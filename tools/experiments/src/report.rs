//! Aggregation and output of a suite run: per-scenario metrics, per-type and overall averages
//! (×100, like nuPlan's leaderboard), the table on stdout, the JSON report and the final line.

use std::fmt;

use serde::Serialize;

use vigil_metric::ScenarioMetrics;
use vigil_sim::scenario::ScenarioType;

/// One scenario's entry in the report.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioReport {
    pub name: String,
    pub scenario_type: ScenarioType,
    pub seed: u32,
    pub index: u32,
    #[serde(flatten)]
    pub metrics: ScenarioMetrics,
    /// Displacement error of the safety monitor's predictions against what the agents did
    /// (mean over predicted steps; final at the horizon), metres; absent without a monitor.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub monitor_ade_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub monitor_fde_m: Option<f64>,
    /// Events and frames for the HTML report (`--html`); not part of the JSON.
    #[serde(skip)]
    pub timeline: Option<crate::html::Timeline>,
}

/// Averages over a group of scenarios, ×100.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Summary {
    pub group: String,
    pub scenarios: usize,
    pub score: f64,
    pub no_ego_at_fault_collisions: f64,
    pub drivable_area_compliance: f64,
    pub driving_direction_compliance: f64,
    pub ego_is_making_progress: f64,
    pub ego_progress: f64,
    pub time_to_collision_within_bound: f64,
    pub speed_limit_compliance: f64,
    pub ego_is_comfortable: f64,
    /// Scenarios with an at-fault collision.
    pub collisions: usize,
    /// Scenarios leaving the drivable area.
    pub offroad: usize,
}

fn summarise(group: &str, xs: &[&ScenarioReport]) -> Summary {
    let n = xs.len().max(1) as f64;
    let mean =
        |f: fn(&ScenarioMetrics) -> f64| 100.0 * xs.iter().map(|r| f(&r.metrics)).sum::<f64>() / n;
    Summary {
        group: group.into(),
        scenarios: xs.len(),
        score: mean(|m| m.score),
        no_ego_at_fault_collisions: mean(|m| m.no_ego_at_fault_collisions),
        drivable_area_compliance: mean(|m| m.drivable_area_compliance),
        driving_direction_compliance: mean(|m| m.driving_direction_compliance),
        ego_is_making_progress: mean(|m| m.ego_is_making_progress),
        ego_progress: mean(|m| m.ego_progress),
        time_to_collision_within_bound: mean(|m| m.time_to_collision_within_bound),
        speed_limit_compliance: mean(|m| m.speed_limit_compliance),
        ego_is_comfortable: mean(|m| m.ego_is_comfortable),
        collisions: xs.iter().filter(|r| r.metrics.at_fault_collision).count(),
        offroad: xs.iter().filter(|r| r.metrics.offroad).count(),
    }
}

/// The whole report of a suite run (what `--report` writes).
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub suite: String,
    pub planner: String,
    /// `nr` or `r`.
    pub mode: String,
    pub overall: Summary,
    pub per_type: Vec<Summary>,
    pub scenarios: Vec<ScenarioReport>,
}

impl Report {
    /// Build the report; scenarios keep their suite order.
    pub fn new(suite: &str, planner: &str, mode: &str, scenarios: Vec<ScenarioReport>) -> Self {
        let all: Vec<&ScenarioReport> = scenarios.iter().collect();
        let overall = summarise("overall", &all);
        let per_type = ScenarioType::ALL
            .iter()
            .filter_map(|t| {
                let xs: Vec<&ScenarioReport> =
                    scenarios.iter().filter(|r| r.scenario_type == *t).collect();
                (!xs.is_empty()).then(|| summarise(t.name(), &xs))
            })
            .collect();
        Self {
            suite: suite.into(),
            planner: planner.into(),
            mode: mode.into(),
            overall,
            per_type,
            scenarios,
        }
    }

    /// The per-type table.
    pub fn table(&self) -> String {
        let mut s = String::new();
        s += &format!(
            "{:<40} {:>4} {:>7} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>4} {:>4}\n",
            "type",
            "n",
            "score",
            "nocol",
            "drive",
            "dir",
            "mkprg",
            "progr",
            "ttc",
            "speed",
            "comf",
            "col",
            "off"
        );
        for r in self.per_type.iter().chain(std::iter::once(&self.overall)) {
            s += &format!(
                "{:<40} {:>4} {:>7.2} {:>6.1} {:>6.1} {:>6.1} {:>6.1} {:>6.1} {:>6.1} {:>6.1} {:>6.1} {:>4} {:>4}\n",
                r.group,
                r.scenarios,
                r.score,
                r.no_ego_at_fault_collisions,
                r.drivable_area_compliance,
                r.driving_direction_compliance,
                r.ego_is_making_progress,
                r.ego_progress,
                r.time_to_collision_within_bound,
                r.speed_limit_compliance,
                r.ego_is_comfortable,
                r.collisions,
                r.offroad
            );
        }
        s
    }

    /// The run summary for the final line.
    pub fn summary(&self) -> RunSummary {
        RunSummary {
            composite: self.overall.score,
            collisions: self.overall.collisions,
            offroad: self.overall.offroad,
            scenarios: self.overall.scenarios,
            extra: vec![],
        }
    }
}

/// The final line of `vigil sim`. `extra` counters (from `Planner::counters`, e.g. replans,
/// fallbacks, deadline misses of the service stack) are appended in order.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    pub composite: f64,
    pub collisions: usize,
    pub offroad: usize,
    pub scenarios: usize,
    pub extra: Vec<(String, u64)>,
}

impl fmt::Display for RunSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "composite: {:.2}  collisions: {}  offroad: {}  scenarios: {}",
            self.composite, self.collisions, self.offroad, self.scenarios
        )?;
        for (k, v) in &self.extra {
            write!(f, "  {k}: {v}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn final_line_format_and_extras() {
        let mut s = RunSummary {
            composite: 87.456,
            collisions: 2,
            offroad: 0,
            scenarios: 140,
            extra: vec![],
        };
        assert_eq!(
            s.to_string(),
            "composite: 87.46  collisions: 2  offroad: 0  scenarios: 140"
        );
        s.extra.push(("replans".into(), 12));
        s.extra.push(("fallbacks".into(), 0));
        assert!(
            s.to_string()
                .ends_with("scenarios: 140  replans: 12  fallbacks: 0")
        );
    }
}
