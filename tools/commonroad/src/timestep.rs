//! Checking a file's `timeStepSize` against what its recorded motion implies.
//!
//! Some CommonRoad conversions carry a header time step that does not match their data (a
//! 25 Hz recording labelled 0.1 s, say). Replaying such a file at the header's rate makes every
//! vehicle move at the wrong speed, and a planner evaluated on it learns nothing. The recorded
//! states carry both positions and speeds, so the true step follows from them: for consecutive
//! states, `displacement / (mean speed × steps between them)`. The median over all obstacles'
//! moving steps is robust to the few noisy or stopped samples. When it disagrees with the
//! header, the data win: [`TimeStepCheck::effective`] is what the rest of this crate uses.

use std::fmt;

use crate::geom::dist;
use crate::model::CommonRoad;

/// Relative disagreement above which the header is taken to be wrong.
pub const TOLERANCE: f64 = 0.05;
/// Steps slower than this (m/s, mean of the two states) are not used: at a standstill the
/// position noise dominates the ratio.
pub const MIN_SPEED: f64 = 1.0;
/// Fewer usable steps than this are not evidence enough to overrule the header.
pub const MIN_SAMPLES: usize = 10;
/// Common recording periods, seconds; an estimate within 2 % of one is snapped to it, so that
/// scene times come out exact.
const COMMON_STEPS: &[f64] = &[
    0.01,
    0.02,
    0.025,
    0.04,
    0.05,
    1.0 / 30.0,
    1.0 / 15.0,
    0.1,
    0.2,
    0.25,
    0.5,
    1.0,
];

/// What the comparison found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Finding {
    /// The data agree with the header within [`TOLERANCE`].
    Agrees,
    /// The data imply a different step; the data's is used.
    HeaderWrong,
    /// Too few moving steps with speeds to judge; the header's is used.
    NoEvidence,
    /// The data disagree with the header but imply no common recording period (speeds that
    /// the positions do not follow, as in hand-made scenes); the header's is used.
    Inconsistent,
}

/// The header's time step, the data's, and the one to use. Print it (`Display`).
#[derive(Debug, Clone, PartialEq)]
pub struct TimeStepCheck {
    pub benchmark_id: String,
    /// `timeStepSize` of the header, seconds.
    pub header: f64,
    /// The median implied step, seconds, when any step could be measured.
    pub data: Option<f64>,
    /// 10th and 90th percentile of the implied steps, seconds.
    pub spread: Option<(f64, f64)>,
    /// Consecutive-state pairs measured.
    pub samples: usize,
    /// Obstacles that contributed.
    pub obstacles: usize,
    pub finding: Finding,
    /// The step to replay the file at, seconds: the data's (snapped to a common period when
    /// within 2 % of one) when the header is wrong, else the header's.
    pub effective: f64,
}

impl TimeStepCheck {
    /// Whether the header was overruled.
    pub fn header_wrong(&self) -> bool {
        self.finding == Finding::HeaderWrong
    }
}

impl fmt::Display for TimeStepCheck {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: header timeStepSize {} s; ",
            self.benchmark_id, self.header
        )?;
        match (self.data, self.spread) {
            (Some(d), Some((lo, hi))) => write!(
                f,
                "recorded motion implies {d:.4} s (median of {} steps of {} obstacles, 10–90 % {lo:.4}–{hi:.4} s)",
                self.samples, self.obstacles
            )?,
            _ => write!(f, "no moving obstacle steps with speeds to compare")?,
        }
        let verdict = match self.finding {
            Finding::Agrees => "agrees",
            Finding::HeaderWrong => "HEADER IS WRONG",
            Finding::NoEvidence => "not enough evidence",
            Finding::Inconsistent => "speeds inconsistent with positions, no recording period",
        };
        write!(f, ": {verdict}; using {} s", self.effective)
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// The common recording period within 2 % of `v`, if any.
fn snap(v: f64) -> Option<f64> {
    COMMON_STEPS
        .iter()
        .copied()
        .find(|c| (v / c - 1.0).abs() <= 0.02)
}

/// Compares the header's time step with the one the recorded obstacle states imply.
pub fn check(file: &CommonRoad) -> TimeStepCheck {
    let mut ratios = vec![];
    let mut obstacles = 0;
    for o in &file.dynamic_obstacles {
        let before = ratios.len();
        for w in o.states.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let (Some(va), Some(vb)) = (a.velocity, b.velocity) else {
                continue;
            };
            let v = 0.5 * (va.abs() + vb.abs());
            let steps = b.step.saturating_sub(a.step) as f64;
            if v < MIN_SPEED || steps <= 0.0 {
                continue;
            }
            let r = dist(a.position, b.position) / (v * steps);
            if r.is_finite() {
                ratios.push(r);
            }
        }
        if ratios.len() > before {
            obstacles += 1;
        }
    }
    ratios.sort_by(f64::total_cmp);
    let header = file.header.time_step_size;
    let data = (!ratios.is_empty()).then(|| percentile(&ratios, 0.5));
    let spread = (!ratios.is_empty()).then(|| (percentile(&ratios, 0.1), percentile(&ratios, 0.9)));
    let (finding, effective) = match data {
        Some(d) if ratios.len() >= MIN_SAMPLES && d > 0.0 => {
            if (d / header - 1.0).abs() <= TOLERANCE {
                (Finding::Agrees, header)
            } else if let Some(period) = snap(d) {
                (Finding::HeaderWrong, period)
            } else {
                // Hand-made scenes give speeds that their positions do not follow; a real
                // recording runs on a clock, and its step is one of the common periods.
                (Finding::Inconsistent, header)
            }
        }
        _ => (Finding::NoEvidence, header),
    };
    TimeStepCheck {
        benchmark_id: file.header.benchmark_id.clone(),
        header,
        data,
        spread,
        samples: ratios.len(),
        obstacles,
        finding,
        effective,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::xml::read;

    /// A file whose one obstacle moves 1 m per step at 10 m/s (0.1 s) for `n` steps.
    fn file_with(header: &str, n: usize, speed: f64) -> String {
        let state = |k: usize| {
            format!(
                "<state><position><point><x>{}</x><y>0</y></point></position><orientation><exact>0</exact></orientation><time><exact>{k}</exact></time><velocity><exact>{speed}</exact></velocity></state>",
                k as f64
            )
        };
        let traj: String = (1..=n).map(state).collect();
        format!(
            r#"<commonRoad commonRoadVersion="2020a" benchmarkID="X" timeStepSize="{header}">
  <lanelet id="1"><leftBound><point><x>0</x><y>2</y></point><point><x>99</x><y>2</y></point></leftBound><rightBound><point><x>0</x><y>-2</y></point><point><x>99</x><y>-2</y></point></rightBound><laneletType>urban</laneletType></lanelet>
  <dynamicObstacle id="5"><type>car</type><shape><rectangle><length>4</length><width>2</width></rectangle></shape>
    <initialState><position><point><x>0</x><y>0</y></point></position><orientation><exact>0</exact></orientation><time><exact>0</exact></time><velocity><exact>{speed}</exact></velocity></initialState>
    <trajectory>{traj}</trajectory></dynamicObstacle>
</commonRoad>"#
        )
    }

    #[test]
    fn agreeing_header_is_kept() {
        let c = check(&read(&file_with("0.1", 30, 10.0)).unwrap());
        assert_eq!(c.finding, Finding::Agrees);
        assert_eq!(c.effective, 0.1);
        assert!((c.data.unwrap() - 0.1).abs() < 1e-9);
        assert_eq!((c.samples, c.obstacles), (30, 1));
        assert!(c.to_string().contains("agrees; using 0.1 s"), "{c}");
    }

    #[test]
    fn wrong_header_is_overruled_by_the_data() {
        let c = check(&read(&file_with("0.04", 30, 10.0)).unwrap());
        assert_eq!(c.finding, Finding::HeaderWrong);
        assert!(c.header_wrong());
        assert_eq!(c.header, 0.04);
        assert_eq!(c.effective, 0.1);
        assert!(c.to_string().contains("HEADER IS WRONG"), "{c}");
        // 1 m per step at 25.4 m/s is 0.03937 s: snapped to 0.04.
        let c = check(&read(&file_with("0.1", 30, 25.4)).unwrap());
        assert_eq!(c.finding, Finding::HeaderWrong);
        assert_eq!(c.effective, 0.04);
        // 1 m per step at 7 m/s is 0.142857 s: no recording period, so speeds that the
        // positions do not follow (a hand-made scene); the header stays.
        let c = check(&read(&file_with("0.1", 30, 7.0)).unwrap());
        assert_eq!(c.finding, Finding::Inconsistent);
        assert_eq!(c.effective, 0.1);
        assert!(c.to_string().contains("inconsistent"), "{c}");
    }

    #[test]
    fn too_little_motion_is_no_evidence() {
        let c = check(&read(&file_with("0.04", 5, 10.0)).unwrap());
        assert_eq!(c.finding, Finding::NoEvidence);
        assert_eq!(c.effective, 0.04);
        let c = check(&read(&file_with("0.1", 30, 0.2)).unwrap());
        assert_eq!(
            (c.finding, c.samples, c.data),
            (Finding::NoEvidence, 0, None)
        );
        assert!(c.to_string().contains("no moving obstacle steps"), "{c}");
    }
}
