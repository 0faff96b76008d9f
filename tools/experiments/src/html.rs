//! The HTML report of a suite run (`vigil sim --html DIR`): the summary tables and, per
//! scenario, a strip of top-down frames (the plan, the safety monitor's predictions) with the
//! replan and fallback events on a timeline. One self-contained `index.html` beside its PNGs,
//! openable from the file system; no network, no external script.
//!
//! The page marks itself for automated checks: after the `load` event `body[data-loaded]` is
//! `ok` when every image decoded (`broken` otherwise), `body[data-images]` counts them, and any
//! script error lands in `body[data-error]`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};

use crate::report::Report;
use vigil_interfaces::candidate_gates;
use vigil_sim::planner::Candidate;

/// One drawn frame: its tick, its file name (relative to the report) and the planner's
/// candidates of the plan kept at that tick.
#[derive(Debug, Clone, Default)]
pub struct Frame {
    pub tick: usize,
    pub file: String,
    pub candidates: Vec<Candidate>,
}

/// Ticks of a run worth showing, kept beside each scenario's report (not in its JSON).
#[derive(Debug, Clone, Default)]
pub struct Timeline {
    /// The frames drawn.
    pub frames: Vec<Frame>,
    /// Ticks at which the planner replanned.
    pub replans: Vec<usize>,
    /// Ticks on a minimal-risk fallback.
    pub fallbacks: Vec<usize>,
    /// Ticks at which the monitor reported danger.
    pub dangers: Vec<usize>,
    /// Ticks in the run.
    pub ticks: usize,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// What the planner did with each candidate, one line per candidate: which it was (the
/// network's mode `k` or the rule candidate `r`), whether it was chosen, and the gates that
/// rejected it, by name.
fn candidate_lines(cands: &[Candidate]) -> Vec<String> {
    let mut rule = 0;
    let mut learned = 0;
    cands
        .iter()
        .map(|c| {
            let name = if c.learned {
                learned += 1;
                format!("mode {}", learned - 1)
            } else {
                rule += 1;
                format!("rule {}", rule - 1)
            };
            let verdict = if c.gates == 0 {
                "passed".to_string()
            } else {
                let names: Vec<&str> = candidate_gates::NAMES
                    .iter()
                    .enumerate()
                    .filter(|(b, _)| c.gates & (1 << b) != 0)
                    .map(|(_, n)| *n)
                    .collect();
                format!("gated: {}", names.join(", "))
            };
            let chosen = if c.chosen { " — chosen" } else { "" };
            format!("{name}: {verdict}{chosen}")
        })
        .collect()
}

/// Compress sorted ticks into ranges, `3, 10–14, 20`.
fn ranges(t: &[usize]) -> String {
    let mut out = String::new();
    let mut i = 0;
    while i < t.len() {
        let mut j = i;
        while j + 1 < t.len() && t[j + 1] == t[j] + 1 {
            j += 1;
        }
        if !out.is_empty() {
            out.push_str(", ");
        }
        if j > i {
            let _ = write!(out, "{}–{}", t[i], t[j]);
        } else {
            let _ = write!(out, "{}", t[i]);
        }
        i = j + 1;
    }
    if out.is_empty() { "none".into() } else { out }
}

/// A bar per tick: replan (orange), danger (magenta), fallback (red), else grey.
fn timeline_svg(tl: &Timeline) -> String {
    let n = tl.ticks.max(1);
    let w = 3;
    let mut s = format!(
        "<svg class=\"tl\" width=\"{}\" height=\"14\" role=\"img\" aria-label=\"events per tick\">",
        n * w
    );
    for k in 0..n {
        let col = if tl.fallbacks.binary_search(&k).is_ok() {
            "#d33"
        } else if tl.dangers.binary_search(&k).is_ok() {
            "#c2c"
        } else if tl.replans.binary_search(&k).is_ok() {
            "#f90"
        } else {
            "#ddd"
        };
        let _ = write!(
            s,
            "<rect x=\"{}\" y=\"0\" width=\"{}\" height=\"14\" fill=\"{col}\"/>",
            k * w,
            w - 1
        );
    }
    s.push_str("</svg>");
    s
}

/// Write `dir/index.html` for `report`; `timelines[i]` belongs to `report.scenarios[i]`.
pub fn write(
    dir: &Path,
    report: &Report,
    extra: &[(String, u64)],
    timelines: &[Timeline],
) -> Result<()> {
    let mut h = String::new();
    let title = format!(
        "vigil — suite {} — planner {} ({})",
        report.suite,
        report.planner,
        report.mode.to_uppercase()
    );
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title>\n<style>\n\
         body{{font-family:sans-serif;margin:1.5em;color:#222}} table{{border-collapse:collapse;margin:.5em 0 1.5em}}\n\
         td,th{{border:1px solid #ccc;padding:2px 8px;text-align:right}} th{{background:#f3f3f3}} td:first-child,th:first-child{{text-align:left}}\n\
         .strip{{display:flex;flex-wrap:wrap}} .strip figure{{margin:0 4px 4px 0;width:222px;font-size:75%}} .strip img{{width:220px;height:220px;border:1px solid #ccc}} .cand{{margin:0;padding-left:1.2em}} .bad{{color:#c00;font-weight:bold}}\n\
         section{{margin-bottom:2em}} .tl{{display:block;margin:4px 0}} .key span{{padding:0 6px;margin-right:6px}}\n\
         </style></head>\n<body data-loaded=\"no\">\n\
         <script>window.onerror=function(m){{document.body.setAttribute('data-error',String(m));}};</script>\n",
        esc(&title)
    );
    let _ = writeln!(h, "<h1>{}</h1>", esc(&title));
    let s = report.summary();
    let _ = write!(
        h,
        "<p id=\"summary\">composite: {:.2} &nbsp; collisions: {} &nbsp; offroad: {} &nbsp; scenarios: {}",
        s.composite, s.collisions, s.offroad, s.scenarios
    );
    for (k, v) in extra {
        let _ = write!(h, " &nbsp; {}: {v}", esc(k));
    }
    h.push_str("</p>\n");

    h.push_str("<h2>Per scenario type</h2>\n<table id=\"per-type\"><tr><th>type</th><th>n</th><th>score</th><th>no collision</th><th>drivable</th><th>direction</th><th>making progress</th><th>progress</th><th>TTC</th><th>speed limit</th><th>comfort</th><th>collisions</th><th>off-road</th></tr>\n");
    for r in report
        .per_type
        .iter()
        .chain(std::iter::once(&report.overall))
    {
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{:.2}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{}</td><td>{}</td></tr>",
            esc(&r.group),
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
    h.push_str("</table>\n");

    h.push_str("<h2>Scenarios</h2>\n<table id=\"scenarios\"><tr><th>scenario</th><th>score</th><th>collision</th><th>off-road</th><th>replans</th><th>fallback ticks</th><th>monitor ADE (m)</th></tr>\n");
    for (i, r) in report.scenarios.iter().enumerate() {
        let tl = timelines.get(i).cloned().unwrap_or_default();
        let flag = |b: bool| {
            if b {
                "<span class=\"bad\">yes</span>"
            } else {
                "no"
            }
        };
        let _ = writeln!(
            h,
            "<tr><td><a href=\"#s{i}\">{}</a></td><td>{:.1}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&r.name),
            100.0 * r.metrics.score,
            flag(r.metrics.at_fault_collision),
            flag(r.metrics.offroad),
            tl.replans.len(),
            tl.fallbacks.len(),
            r.monitor_ade_m.map_or("–".into(), |a| format!("{a:.2}"))
        );
    }
    h.push_str("</table>\n");
    h.push_str("<p class=\"key\">Frames: lanes (route blue), agents red, ego blue with its path so far, <span style=\"color:#f90\">the plan given at that tick</span>, <span style=\"color:#c2c\">the monitor's predictions at that tick</span>, the planner's candidates of that plan (<span style=\"color:#284\">green passed its gates</span>, <span style=\"color:#d33\">red gated</span>; thick: chosen; faint: rule-based), listed under each frame with the gates that rejected them. Timeline per tick: <span style=\"background:#f90\">replan</span><span style=\"background:#c2c\">danger</span><span style=\"background:#d33;color:#fff\">fallback</span></p>\n");
    for (i, r) in report.scenarios.iter().enumerate() {
        let tl = timelines.get(i).cloned().unwrap_or_default();
        let _ = writeln!(
            h,
            "<section id=\"s{i}\"><h3>{} — score {:.1}</h3>",
            esc(&r.name),
            100.0 * r.metrics.score
        );
        h.push_str(&timeline_svg(&tl));
        let _ = writeln!(
            h,
            "<p>replans at ticks {}; danger at {}; fallback at {}</p><div class=\"strip\">",
            ranges(&tl.replans),
            ranges(&tl.dangers),
            ranges(&tl.fallbacks)
        );
        for f in &tl.frames {
            let t = f.tick as f64 * 0.1;
            let lines = candidate_lines(&f.candidates);
            let _ = write!(
                h,
                "<figure><img src=\"{}\" alt=\"{} at {t:.1} s\" title=\"t = {t:.1} s\"><figcaption>t = {t:.1} s{}</figcaption></figure>",
                esc(&f.file),
                esc(&r.name),
                if lines.is_empty() {
                    String::new()
                } else {
                    format!(
                        "<ul class=\"cand\">{}</ul>",
                        lines
                            .iter()
                            .map(|l| format!("<li>{}</li>", esc(l)))
                            .collect::<String>()
                    )
                }
            );
        }
        h.push_str("</div></section>\n");
    }
    h.push_str(
        "<script>window.addEventListener('load',function(){var im=document.images,bad=0;\
         for(var i=0;i<im.length;i++){if(!im[i].complete||im[i].naturalWidth===0)bad++;}\
         document.body.setAttribute('data-images',String(im.length));document.body.setAttribute('data-broken',String(bad));\
         document.body.setAttribute('data-loaded',bad===0?'ok':'broken');});</script>\n</body></html>\n",
    );
    let path = dir.join("index.html");
    std::fs::write(&path, h).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_compress_runs() {
        assert_eq!(ranges(&[]), "none");
        assert_eq!(ranges(&[3, 10, 11, 12, 20]), "3, 10–12, 20");
    }

    #[test]
    fn candidates_are_listed_with_the_gates_that_rejected_them() {
        let c = |gates: u8, learned: bool, chosen: bool| Candidate {
            xy: vec![],
            gates,
            learned,
            chosen,
        };
        let lines = candidate_lines(&[
            c(
                candidate_gates::OFFROAD | candidate_gates::OBSERVED,
                true,
                false,
            ),
            c(0, true, true),
            c(candidate_gates::OBSTACLE, false, false),
        ]);
        assert_eq!(
            lines,
            [
                "mode 0: gated: offroad, observed",
                "mode 1: passed — chosen",
                "rule 0: gated: obstacle"
            ]
        );
    }

    #[test]
    fn names_are_escaped() {
        assert_eq!(esc("<a&\"b\">"), "&lt;a&amp;&quot;b&quot;&gt;");
    }
}
