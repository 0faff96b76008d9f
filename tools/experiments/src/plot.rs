//! Top-down PNG of a scenario run: drivable area, lanes, crosswalks, parked cars, every agent's
//! drive (boxes at the start and the end), the expert's logged path, the ego's driven path and
//! the plans it was given every second.

use std::path::Path;

use plotters::prelude::*;

use vigil_metric::ScenarioMetrics;
use vigil_sim::geom::{V2, left};
use vigil_sim::log::Log;
use vigil_sim::scenario::{Scenario, WARMUP_TICKS};
use vigil_sim::world::RunRecord;

/// A plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {message}")]
pub struct PlotError {
    pub path: String,
    pub message: String,
}

fn poly(c: &[V2]) -> Vec<(f64, f64)> {
    c.iter().map(|p| (p.x, p.y)).collect()
}

type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// The map: drivable area, lanes (route lanes blue), stop lines, crosswalks, parked cars —
/// what lies `inside` the view.
fn draw_map(
    chart: &mut Chart<'_, '_>,
    scn: &Scenario,
    inside: &dyn Fn(V2) -> bool,
) -> Result<(), String> {
    let net = &scn.net;
    let road = RGBColor(225, 225, 225);
    for a in &net.areas {
        chart
            .draw_series(std::iter::once(Polygon::new(
                poly(&a.corners()),
                road.filled(),
            )))
            .map_err(|e| e.to_string())?;
    }
    for l in &net.lanes {
        if !l.samples.iter().any(|p| inside(*p)) {
            continue;
        }
        let pts = l.path.sample(2.0);
        let mut outline: Vec<V2> = vec![];
        for (k, p) in pts.iter().enumerate() {
            let s = l.path.project(*p).s.clamp(0.0, l.path.length());
            let _ = k;
            outline.push(*p + left(l.path.heading_at(s)) * l.half_width);
        }
        for p in pts.iter().rev() {
            let s = l.path.project(*p).s.clamp(0.0, l.path.length());
            outline.push(*p - left(l.path.heading_at(s)) * l.half_width);
        }
        let fill = if l.kind == vigil_interfaces::LaneKind::Shoulder {
            RGBColor(235, 230, 215)
        } else {
            road
        };
        chart
            .draw_series(std::iter::once(Polygon::new(poly(&outline), fill.filled())))
            .map_err(|e| e.to_string())?;
    }
    for l in &net.lanes {
        if !l.samples.iter().any(|p| inside(*p)) || !l.is_road() {
            continue;
        }
        let col = if scn.route.contains(&l.id) {
            RGBColor(120, 170, 230)
        } else {
            RGBColor(175, 175, 175)
        };
        chart
            .draw_series(LineSeries::new(poly(&l.samples), col.stroke_width(1)))
            .map_err(|e| e.to_string())?;
        if l.stop_line {
            let e = l.path.end();
            let h = l.path.heading_at(l.path.length());
            let n = left(h) * l.half_width;
            chart
                .draw_series(LineSeries::new(
                    vec![(e.x + n.x, e.y + n.y), (e.x - n.x, e.y - n.y)],
                    RED.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?;
        }
    }
    for cw in &net.crosswalks {
        let a = cw.path.start();
        let b = cw.path.end();
        let n = left(cw.path.heading_at(0.0)) * cw.half_width;
        let quad = vec![a + n, b + n, b - n, a - n];
        chart
            .draw_series(std::iter::once(Polygon::new(
                poly(&quad),
                RGBColor(250, 240, 170).filled(),
            )))
            .map_err(|e| e.to_string())?;
    }
    for o in &scn.obstacles {
        if inside(o.bbox.c) {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    poly(&o.bbox.corners()),
                    RGBColor(110, 110, 110).filled(),
                )))
                .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

/// One frame of a run at `tick`, centred on the ego: the map, the agents and the ego where they
/// are, the ego's path so far, the plan it was given at `tick` (orange; plans are kept every
/// second), the safety monitor's predictions made at `tick` (magenta) and the planner's
/// candidates (green: passed its gates, red: gated; solid: the network's modes, thin: the
/// rule-based ones; the chosen one thick).
pub fn draw_frame(
    path: &Path,
    scn: &Scenario,
    rec: &RunRecord,
    tick: usize,
    size: u32,
) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let tick = tick.min(rec.ego.len() - 1);
    let c = rec.ego[tick].pos();
    let half = 45.0;
    let (x0, x1, y0, y1) = (c.x - half, c.x + half, c.y - half, c.y + half);
    let inside = |p: V2| p.x > x0 - 50.0 && p.x < x1 + 50.0 && p.y > y0 - 50.0 && p.y < y1 + 50.0;
    let root = BitMapBackend::new(path, (size, size)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(2)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(&e))?;
    draw_map(&mut chart, scn, &inside).map_err(|e| err(&e))?;
    for a in rec.frames.get(tick).map_or(&[][..], |f| f.as_slice()) {
        if inside(a.pos()) {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    poly(&a.bbox().corners()),
                    RGBColor(200, 60, 60).filled(),
                )))
                .map_err(|e| err(&e))?;
        }
    }
    if let Some((_, preds)) = rec.predictions.iter().find(|p| p.0 == tick) {
        for (_, xy) in preds {
            chart
                .draw_series(LineSeries::new(
                    xy.iter().map(|q| (q[0] as f64, q[1] as f64)),
                    RGBColor(200, 40, 200).stroke_width(1),
                ))
                .map_err(|e| err(&e))?;
        }
    }
    if let Some((_, cands)) = rec.candidates.iter().find(|p| p.0 == tick) {
        for c in cands {
            let colour = if c.gates == 0 {
                RGBColor(40, 160, 60)
            } else {
                RGBColor(220, 60, 40)
            };
            let width = if c.chosen { 3 } else { 1 };
            let style = if c.learned || c.chosen {
                colour.stroke_width(width)
            } else {
                colour.mix(0.5).stroke_width(width)
            };
            chart
                .draw_series(LineSeries::new(
                    c.xy.iter().map(|q| (q[0] as f64, q[1] as f64)),
                    style,
                ))
                .map_err(|e| err(&e))?;
        }
    }
    let driven: Vec<(f64, f64)> = rec.ego[..=tick].iter().map(|e| (e.x, e.y)).collect();
    chart
        .draw_series(LineSeries::new(
            driven,
            RGBColor(30, 80, 220).stroke_width(2),
        ))
        .map_err(|e| err(&e))?;
    if let Some((_, p)) = rec.plans.iter().find(|p| p.0 == tick) {
        chart
            .draw_series(LineSeries::new(
                p.iter().map(|q| (q[0] as f64, q[1] as f64)),
                RGBColor(250, 150, 30).stroke_width(2),
            ))
            .map_err(|e| err(&e))?;
    }
    let shape = scn.ego_shape();
    chart
        .draw_series(std::iter::once(Polygon::new(
            poly(&shape.bbox(&rec.ego[tick]).corners()),
            RGBColor(30, 60, 200).filled(),
        )))
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Draw `rec` of `scn` into `path`.
pub fn draw(
    path: &Path,
    scn: &Scenario,
    log: &Log,
    rec: &RunRecord,
    m: &ScenarioMetrics,
) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    // View: the ego's and the expert's paths, padded, square.
    let mut lo = V2::splat(f64::INFINITY);
    let mut hi = V2::splat(f64::NEG_INFINITY);
    for e in rec.ego.iter().chain(&log.ego[WARMUP_TICKS..]) {
        lo = lo.min(e.pos());
        hi = hi.max(e.pos());
    }
    let c = (lo + hi) * 0.5;
    let half = ((hi - lo).max_element() * 0.5 + 30.0).max(40.0);
    let (x0, x1, y0, y1) = (c.x - half, c.x + half, c.y - half, c.y + half);
    let inside = |p: V2| p.x > x0 - 50.0 && p.x < x1 + 50.0 && p.y > y0 - 50.0 && p.y < y1 + 50.0;

    let root = BitMapBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(8)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(&e))?;
    draw_map(&mut chart, scn, &inside).map_err(|e| err(&e))?;
    // Agents: paths, start boxes (light), end boxes (dark).
    let mut ids: Vec<u32> = rec
        .frames
        .iter()
        .flat_map(|f| f.iter().map(|a| a.id))
        .collect();
    ids.sort();
    ids.dedup();
    for id in ids {
        let traj: Vec<(f64, f64)> = rec
            .frames
            .iter()
            .filter_map(|f| vigil_sim::log::find(f, id))
            .map(|a| (a.x, a.y))
            .collect();
        if traj.len() > 1 {
            chart
                .draw_series(LineSeries::new(
                    traj,
                    RGBColor(200, 140, 140).stroke_width(1),
                ))
                .map_err(|e| err(&e))?;
        }
    }
    for (k, col) in [
        (0usize, RGBColor(240, 170, 170)),
        (rec.frames.len() - 1, RGBColor(200, 60, 60)),
    ] {
        for a in &rec.frames[k] {
            if inside(a.pos()) {
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        poly(&a.bbox().corners()),
                        col.filled(),
                    )))
                    .map_err(|e| err(&e))?;
            }
        }
    }
    // Expert log, plans, ego path and ego boxes.
    let expert: Vec<(f64, f64)> = log.ego[WARMUP_TICKS..].iter().map(|e| (e.x, e.y)).collect();
    chart
        .draw_series(LineSeries::new(
            expert,
            RGBColor(40, 160, 60).stroke_width(2),
        ))
        .map_err(|e| err(&e))?;
    for (_, p) in &rec.plans {
        chart
            .draw_series(LineSeries::new(
                p.iter().map(|q| (q[0] as f64, q[1] as f64)),
                RGBColor(250, 150, 30).stroke_width(1),
            ))
            .map_err(|e| err(&e))?;
    }
    let ego_path: Vec<(f64, f64)> = rec.ego.iter().map(|e| (e.x, e.y)).collect();
    chart
        .draw_series(LineSeries::new(
            ego_path,
            RGBColor(30, 80, 220).stroke_width(2),
        ))
        .map_err(|e| err(&e))?;
    let shape = scn.ego_shape();
    for (k, col) in [
        (0usize, RGBColor(140, 170, 250)),
        (rec.ego.len() - 1, RGBColor(30, 60, 200)),
    ] {
        let b = shape.bbox(&rec.ego[k]);
        chart
            .draw_series(std::iter::once(Polygon::new(
                poly(&b.corners()),
                col.filled(),
            )))
            .map_err(|e| err(&e))?;
    }
    // Text needs a system font; without one the plot is still useful, so failures are ignored.
    let title = format!(
        "{}  score {:.1}  prog {:.2}  ttc {}  col {}  off {}",
        scn.name,
        100.0 * m.score,
        m.ego_progress,
        m.time_to_collision_within_bound,
        m.at_fault_collision as u8,
        m.offroad as u8
    );
    let _ = root.draw(&Text::new(
        title,
        (12, 12),
        ("sans-serif", 16).into_font().color(&BLACK),
    ));
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
