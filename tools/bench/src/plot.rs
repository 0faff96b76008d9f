//! Latency plots: end-to-end CDFs (ticks with and without a plan request) and per-stage CDFs.

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::prelude::*;

use crate::cli::BenchReport;
use crate::hist::Latency;

fn cdf_panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    title: &str,
    series: &[(&str, &Latency, RGBColor)],
) -> Result<()> {
    let max = series
        .iter()
        .filter(|s| !s.1.is_empty())
        .map(|s| s.1.percentiles().max_ms)
        .fold(0.1f64, f64::max)
        * 1.05;
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0.0..max, 0.0..1.0)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("latency (ms)")
        .y_desc("fraction of ticks")
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (name, lat, color) in series {
        if lat.is_empty() {
            continue;
        }
        let p = lat.percentiles();
        let label = format!("{name} (p50 {:.2}, p99 {:.2} ms)", p.p50_ms, p.p99_ms);
        let c = *color;
        chart
            .draw_series(LineSeries::new(lat.cdf(), c.stroke_width(2)))
            .map_err(|e| anyhow!("{e}"))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Draw the benchmark's PNG.
pub(crate) fn draw(
    path: &Path,
    tick: &crate::cli::StagesView<'_>,
    replan: &crate::cli::StagesView<'_>,
    r: &BenchReport,
) -> Result<()> {
    let root = BitMapBackend::new(path, (1400, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let title = format!(
        "vigil bench — {} SVs, cores {:?}{}",
        r.agents_max,
        r.cores,
        if r.load { ", with CPU load" } else { "" }
    );
    let root = root
        .titled(&title, ("sans-serif", 22))
        .map_err(|e| anyhow!("{e}"))?;
    let (a, b) = root.split_horizontally(700);
    cdf_panel(
        &a,
        "end to end: scene published → trajectory received",
        &[
            ("no request", tick.e2e, BLUE),
            ("plan requested", replan.e2e, RED),
        ],
    )?;
    cdf_panel(
        &b,
        "stages (all ticks)",
        &[
            ("encoder", tick.encoder, GREEN),
            ("monitor (CMP)", tick.monitor, MAGENTA),
            ("planner (MPP)", replan.planner, RED),
            ("supervisor", tick.supervisor, BLACK),
        ],
    )?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}
