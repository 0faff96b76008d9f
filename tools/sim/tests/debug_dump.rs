//! `SIM_DUMP=changing_lane:6 cargo test -p vigil-sim --release --test debug_dump -- --ignored --nocapture`
//! prints the expert's log of one val scenario tick by tick (a debugging aid, not a check).

use std::path::Path;

use vigil_sim::suite::Suite;

#[test]
#[ignore]
fn dump() {
    let spec = std::env::var("SIM_DUMP").unwrap_or_else(|_| "changing_lane:0".into());
    let (ty, idx) = spec.split_once(':').unwrap();
    let idx: u32 = idx.parse().unwrap();
    let suite = Suite::load(
        "val",
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/suites"),
    )
    .unwrap();
    let k = suite
        .entries
        .iter()
        .position(|e| e.kind.name() == ty && e.index == idx)
        .unwrap();
    let scn = suite.scenario(k).unwrap();
    let log = vigil_sim::log::generate(&scn);
    println!(
        "route {:?} ego lane {} v {:.1}",
        scn.route, scn.ego.lane, scn.ego.v
    );
    for (i, e) in log.ego.iter().enumerate() {
        let loc = scn.net.locate(e.pos(), e.yaw);
        let near: Vec<String> = log.frames[i]
            .iter()
            .filter(|a| {
                a.pos().distance(e.pos())
                    < if a.kind == vigil_interfaces::AgentKind::Pedestrian {
                        40.0
                    } else {
                        8.0
                    }
            })
            .map(|a| format!("{}:{:.0},{:.0} v{:.1}", a.id, a.x - e.x, a.y - e.y, a.v))
            .collect();
        println!(
            "{:4} t={:5.1} v={:5.2} a={:6.2} steer={:6.3} lane={:?} {}",
            i,
            (i as f64 - 20.0) * 0.1,
            e.v,
            e.a,
            e.steer,
            loc.map(|l| (l.lane, (l.lat * 10.0).round() / 10.0)),
            near.join(" ")
        );
    }
}

/// Overlaps between agents in the val logs (traffic quality), printed per type.
#[test]
#[ignore]
fn agent_overlaps() {
    let suite = Suite::load(
        "val",
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/suites"),
    )
    .unwrap();
    for k in 0..suite.entries.len() {
        let scn = suite.scenario(k).unwrap();
        let log = vigil_sim::log::generate(&scn);
        let mut pairs = std::collections::BTreeSet::new();
        for (i, f) in log.frames.iter().enumerate() {
            for a in 0..f.len() {
                for b in a + 1..f.len() {
                    if f[a].bbox().overlaps(&f[b].bbox())
                        && !pairs.iter().any(|(x, y, _)| *x == f[a].id && *y == f[b].id)
                    {
                        pairs.insert((f[a].id, f[b].id, i));
                    }
                }
            }
        }
        if !pairs.is_empty() {
            println!("{}: {:?}", scn.name, pairs);
            if std::env::var("SIM_DETAIL").is_ok() {
                for &(a, b, i) in &pairs {
                    for j in i.saturating_sub(30)..=i {
                        if j % 3 != 0 && j != i {
                            continue;
                        }
                        let fa = vigil_sim::log::find(&log.frames[j], a);
                        let fb = vigil_sim::log::find(&log.frames[j], b);
                        if let (Some(x), Some(y)) = (fa, fb) {
                            let l1 = scn
                                .net
                                .locate(x.pos(), x.yaw)
                                .map(|l| (l.lane, (l.lat * 10.0).round() / 10.0));
                            let l2 = scn
                                .net
                                .locate(y.pos(), y.yaw)
                                .map(|l| (l.lane, (l.lat * 10.0).round() / 10.0));
                            println!(
                                "  {j}: {a} v{:.1} {:?} yaw{:.2} | {b} v{:.1} {:?} yaw{:.2} d={:.1}",
                                x.v,
                                l1,
                                x.yaw,
                                y.v,
                                l2,
                                y.yaw,
                                x.pos().distance(y.pos())
                            );
                        }
                    }
                }
            }
        }
    }
}

#[test]
#[ignore]
fn plans() {
    let spec = std::env::var("SIM_DUMP").unwrap();
    let (ty, idx) = spec.split_once(':').unwrap();
    let idx: u32 = idx.parse().unwrap();
    let suite = Suite::load(
        "val",
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/suites"),
    )
    .unwrap();
    let k = suite
        .entries
        .iter()
        .position(|e| e.kind.name() == ty && e.index == idx)
        .unwrap();
    let scn = suite.scenario(k).unwrap();
    for v in &scn.vehicles {
        println!(
            "{} s={:.1} v={:.1} plan={:?}",
            v.id,
            v.s,
            v.v,
            &v.plan[..v.plan.len().min(6)]
        );
    }
    for l in &scn.net.lanes {
        println!(
            "lane {} {:?} succ {:?} len {:.1} light {:?} crossings {:?}",
            l.id,
            l.kind,
            l.successors,
            l.path.length(),
            l.light,
            l.crossings
        );
    }
}
