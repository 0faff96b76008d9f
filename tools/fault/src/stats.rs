//! Per-kind statistics of a campaign's outcomes and the table it prints.

use serde::Serialize;

use crate::campaign::Outcome;
use crate::inject::FaultType;
use crate::schedule::Row;

/// Per-row figures of the report.
#[derive(Debug, Clone, Serialize)]
pub struct RowStats {
    pub kind: String,
    pub injected: usize,
    pub detected: usize,
    pub recovered: usize,
    pub detect_ms_median: Option<f64>,
    pub detect_ms_p99: Option<f64>,
    pub detect_ms_max: Option<f64>,
    pub detect_ticks_max: Option<usize>,
    pub recover_ms_median: Option<f64>,
    pub recover_ms_p99: Option<f64>,
    pub recover_ms_max: Option<f64>,
    pub recover_ticks_max: Option<usize>,
    pub fallback_ticks: u32,
    pub unsafe_trajectories: u64,
}

/// Median, nearest-rank 99th percentile and maximum of `v`.
fn spread(mut v: Vec<f64>) -> (Option<f64>, Option<f64>, Option<f64>) {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return (None, None, None);
    }
    let median = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    (Some(median), quantile(&v, 0.99), v.last().copied())
}

/// The nearest-rank `q` quantile (0 < q <= 1) of the sorted `v`: the smallest value with at
/// least `q` of the values at or below it.
fn quantile(v: &[f64], q: f64) -> Option<f64> {
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len().max(1));
    v.get(rank - 1).copied()
}

/// The recovery figure: the nearest-rank 99th percentile of the recovery time, ms, over
/// the injected kills and stalls of the workers; a fault not recovered by its scenario's end
/// counts as infinitely slow (so more than 1 % unrecovered gives infinity). `None` without such
/// faults.
pub fn recovery_p99_ms(outcomes: &[Outcome]) -> Option<f64> {
    let mut v: Vec<f64> = outcomes
        .iter()
        .filter(|o| {
            o.injected
                && o.fault.row.target.is_some()
                && matches!(o.fault.row.kind, FaultType::Kill | FaultType::Stall)
        })
        .map(|o| o.recover_ms.unwrap_or(f64::INFINITY))
        .collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    quantile(&v, 0.99)
}

/// The per-row table from the outcomes.
pub fn row_stats(outcomes: &[Outcome]) -> Vec<RowStats> {
    Row::all()
        .into_iter()
        .map(|row| {
            let os: Vec<&Outcome> = outcomes
                .iter()
                .filter(|o| o.fault.row == row && o.injected)
                .collect();
            let (d50, d99, dmax) = spread(os.iter().filter_map(|o| o.detect_ms).collect());
            let (r50, r99, rmax) = spread(os.iter().filter_map(|o| o.recover_ms).collect());
            RowStats {
                kind: row.name(),
                injected: os.len(),
                detected: os.iter().filter(|o| o.detected).count(),
                recovered: os.iter().filter(|o| o.recovered).count(),
                detect_ms_median: d50,
                detect_ms_p99: d99,
                detect_ms_max: dmax,
                detect_ticks_max: os.iter().filter_map(|o| o.detect_ticks).max(),
                recover_ms_median: r50,
                recover_ms_p99: r99,
                recover_ms_max: rmax,
                recover_ticks_max: os.iter().filter_map(|o| o.recover_ticks).max(),
                fallback_ticks: os.iter().map(|o| o.fallback_ticks).sum(),
                unsafe_trajectories: os.iter().map(|o| o.unsafe_trajectories).sum(),
            }
        })
        .collect()
}

/// The table printed by the campaign.
pub fn table(rows: &[RowStats]) -> String {
    let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.0}"));
    let t = |x: Option<usize>| x.map_or("-".to_string(), |v| v.to_string());
    let mut s = format!(
        "{:<22} {:>4} {:>4} {:>4} {:>20} {:>5} {:>20} {:>5} {:>6} {:>6}\n",
        "fault",
        "inj",
        "det",
        "rec",
        "detect ms p50/p99/max",
        "ticks",
        "recover ms p50/p99/max",
        "ticks",
        "fb_tk",
        "unsafe"
    );
    for r in rows {
        s += &format!(
            "{:<22} {:>4} {:>4} {:>4} {:>20} {:>5} {:>20} {:>5} {:>6} {:>6}\n",
            r.kind,
            r.injected,
            r.detected,
            r.recovered,
            format!(
                "{}/{}/{}",
                f(r.detect_ms_median),
                f(r.detect_ms_p99),
                f(r.detect_ms_max)
            ),
            t(r.detect_ticks_max),
            format!(
                "{}/{}/{}",
                f(r.recover_ms_median),
                f(r.recover_ms_p99),
                f(r.recover_ms_max)
            ),
            t(r.recover_ticks_max),
            r.fallback_ticks,
            r.unsafe_trajectories
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let v: Vec<f64> = (1..=200).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.99), Some(198.0));
        assert_eq!(quantile(&v, 1.0), Some(200.0));
        assert_eq!(
            spread(vec![5.0, 1.0, 3.0]),
            (Some(3.0), Some(5.0), Some(5.0))
        );
        assert_eq!(spread(vec![4.0, 2.0]), (Some(3.0), Some(4.0), Some(4.0)));
        assert_eq!(quantile(&[7.0], 0.5), Some(7.0));
        assert_eq!(spread(vec![]), (None, None, None));
    }
}
