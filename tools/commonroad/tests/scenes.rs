//! The two shipped NGSIM scenes: contents, time step, routes, goals, and scenes that pass the
//! wire contract's validation.

use std::collections::HashSet;
use std::path::PathBuf;

use vigil_commonroad::model::{GoalPosition, LightColor, ObstacleType, Shape};
use vigil_commonroad::*;
use vigil_interfaces::*;

const US101: &str = "USA_US101-4_1_T-1.xml";
const PEACH: &str = "USA_Peach-4_8_T-1.xml";

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn load(name: &str) -> Scenario {
    Scenario::load(&path(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn us101_contents_match_the_data_readme() {
    let scn = load(US101);
    let f = &scn.file;
    assert_eq!(f.header.benchmark_id, "USA_US101-4_1_T-1");
    assert_eq!(f.header.version, "2020a");
    assert_eq!(f.header.time_step_size, 0.1);
    assert!(f.header.tags.iter().any(|t| t == "highway"));
    assert_eq!(f.lanelets.len(), 12);
    assert_eq!(f.dynamic_obstacles.len(), 22);
    assert!(
        f.dynamic_obstacles
            .iter()
            .all(|o| o.kind == ObstacleType::Car && o.kind.agent_kind() == AgentKind::Vehicle)
    );
    assert_eq!(
        (
            f.static_obstacles.len(),
            f.traffic_signs.len(),
            f.traffic_lights.len(),
            f.intersections.len()
        ),
        (0, 0, 0, 0)
    );
    assert!(f.skipped.is_empty());
    // Lanelet 2 → 4, right neighbour 42 in the same direction, broad solid left marking.
    let l2 = f.lanelet(2).unwrap();
    assert_eq!(l2.successors, vec![4]);
    assert_eq!(
        l2.adjacent_right,
        Some(model::Adjacent {
            id: 42,
            same_direction: true
        })
    );
    assert_eq!(l2.left.marking, Some(model::LineMarking::BroadSolid));
    assert_eq!(l2.left.points.len(), 25);
    let o = f.dynamic_obstacle(373).unwrap();
    assert_eq!(o.length_width(), (4.7244, 2.1031));
    assert_eq!((o.first_step(), o.last_step(), o.states.len()), (0, 7, 8));
    assert_eq!(o.states[0].position, [20.8465, -38.8751]);
    assert_eq!(o.states[0].acceleration, Some(1.2527));
    assert_eq!(scn.last_step(), 100);

    assert_eq!(f.planning_problems.len(), 1);
    let pp = &f.planning_problems[0];
    assert_eq!(pp.id, 458);
    assert_eq!(
        (
            pp.initial.position,
            pp.initial.orientation,
            pp.initial.velocity,
            pp.initial.step
        ),
        ([0.0, 0.0], -0.76501, 5.331, 0)
    );
    let g = &pp.goals[0];
    assert_eq!((g.time.start, g.time.end), (90, 100));
    assert_eq!(g.velocity.map(|v| (v.start, v.end)), Some((0.0, 3.0)));
    assert_eq!(
        g.orientation.map(|v| (v.start, v.end)),
        Some((-0.81093, -0.63639))
    );
    match &g.position {
        Some(GoalPosition::Shapes(s)) => {
            assert_eq!(s.len(), 1);
            assert!(matches!(
                s[0],
                Shape::Rectangle {
                    length: 2.2678,
                    width: 1.7444,
                    orientation: -0.73431,
                    center: [17.836, -17.2178]
                }
            ));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn peach_contents_match_the_data_readme() {
    let scn = load(PEACH);
    let f = &scn.file;
    assert_eq!(f.header.benchmark_id, "USA_Peach-4_8_T-1");
    // The data README says 83: that is `grep -c '<lanelet'`, which also counts the four
    // `<lanelet ref=…/>` of the goal region. The file defines 79.
    assert_eq!(f.lanelets.len(), 79);
    assert_eq!(f.dynamic_obstacles.len(), 9);
    assert!(
        f.dynamic_obstacles
            .iter()
            .all(|o| o.kind == ObstacleType::Car)
    );
    assert_eq!(f.planning_problems.len(), 1);
    // Speed limits: 79 virtual US R2-1 signs, 25 and 35 mph in m/s.
    assert_eq!(f.traffic_signs.len(), 79);
    assert!(
        f.traffic_signs
            .iter()
            .all(|s| s.elements[0].sign_id == "R2-1" && s.is_virtual)
    );
    let limits: HashSet<u64> = f
        .traffic_signs
        .iter()
        .map(|s| (s.speed_limit.unwrap() * 1e4).round() as u64)
        .collect();
    assert_eq!(limits, HashSet::from([111760, 156464]));
    assert!(
        f.lanelets.iter().all(|l| l.speed_limit.is_some()),
        "every lanelet has its own sign"
    );
    assert_eq!(f.lanelet(43349).unwrap().speed_limit, Some(15.6464));
    // Four lights, green 400 / yellow 30 / red 570 steps (a 100 s cycle) with offsets.
    assert_eq!(f.traffic_lights.len(), 4);
    let tl = f.traffic_light(43918).unwrap();
    assert_eq!(
        tl.cycle
            .iter()
            .map(|c| (c.duration, c.color))
            .collect::<Vec<_>>(),
        vec![
            (400, LightColor::Green),
            (30, LightColor::Yellow),
            (570, LightColor::Red)
        ]
    );
    assert_eq!(tl.time_offset, 590);
    assert!(tl.active);
    // One intersection of four approaches; lanelet 43349 stops at a line governed by light 43920.
    assert_eq!(f.intersections.len(), 1);
    assert_eq!(f.intersections[0].incomings.len(), 4);
    let l = f.lanelet(43349).unwrap();
    assert_eq!(
        l.stop_line.as_ref().and_then(|s| s.traffic_light),
        Some(43920)
    );
    assert_eq!(
        l.adjacent_left,
        Some(model::Adjacent {
            id: 43341,
            same_direction: false
        })
    );
    assert!(scn.map.lane(43590).unwrap().intersection);
    assert!(!scn.map.lane(43349).unwrap().intersection);

    let pp = &f.planning_problems[0];
    assert_eq!(pp.id, 603);
    assert_eq!(
        (
            pp.initial.position,
            pp.initial.orientation,
            pp.initial.velocity
        ),
        ([0.0, 0.0], 1.5217, 0.012192)
    );
    let g = &pp.goals[0];
    assert_eq!((g.time.start, g.time.end), (52, 52));
    assert_eq!(
        g.position,
        Some(GoalPosition::Lanelets(vec![43616, 43482, 43474, 43478]))
    );
    assert_eq!((g.orientation, g.velocity), (None, None));
    assert_eq!(scn.last_step(), 60);
}

#[test]
fn time_step_headers_agree_with_the_recorded_motion() {
    for (name, samples, obstacles) in [(US101, 1081, 22), (PEACH, 282, 9)] {
        let scn = load(name);
        let c = &scn.time_step;
        println!("{c}");
        assert_eq!(c.finding, Finding::Agrees, "{c}");
        assert!(!c.header_wrong());
        assert_eq!(c.header, 0.1);
        let d = c.data.unwrap();
        assert!((d - 0.1).abs() < 0.001, "{c}");
        assert_eq!((c.samples, c.obstacles), (samples, obstacles), "{c}");
        assert_eq!(scn.dt(), 0.1);
        assert_eq!(scn.steps_per_tick(), 1.0);
        assert_eq!(scn.time_ns(37), 3_700_000_000);
    }
}

#[test]
fn routes_reach_the_goals_and_goal_centres_count_as_reached() {
    let scn = load(US101);
    let task = scn.first_task().unwrap();
    assert_eq!(task.route.lanes, vec![2], "start and goal are on lanelet 2");
    assert_eq!(task.route.goal_point, [17.836, -17.2178]);
    let pp = &task.problem;
    let g = &pp.goals[0];
    let centre = scn.map.goal_centre(g).unwrap();
    let probe = GoalProbe {
        position: centre,
        orientation: g.orientation.unwrap().mid(),
        velocity: 1.5,
        step: 95,
    };
    assert!(scn.map.goal_reached(pp, &probe));
    // Each constraint on its own.
    let miss = |p: GoalProbe| !scn.map.goal_reached(pp, &p);
    assert!(miss(GoalProbe { step: 89, ..probe }));
    assert!(miss(GoalProbe {
        velocity: 3.5,
        ..probe
    }));
    assert!(miss(GoalProbe {
        orientation: 0.0,
        ..probe
    }));
    assert!(miss(GoalProbe {
        position: [centre[0] + 2.0, centre[1]],
        ..probe
    }));
    assert!(!scn.map.goal_reached(
        pp,
        &GoalProbe {
            position: pp.initial.position,
            orientation: pp.initial.orientation,
            velocity: pp.initial.velocity,
            step: 0
        }
    ));

    let scn = load(PEACH);
    let task = scn.first_task().unwrap();
    // The ego waits at the fork of lanelets 43634 (straight on) and 43648 (left turn); the goal
    // is west, so the route turns left into goal lanelet 43616.
    assert_eq!(scn.map.lanes_for([0.0, 0.0], 1.5217), vec![43634, 43648]);
    assert_eq!(task.route.lanes, vec![43648, 43616]);
    let pp = &task.problem;
    let centre = scn.map.goal_centre(&pp.goals[0]).unwrap();
    assert_eq!(scn.map.lanes_at(centre), vec![43616]);
    assert_eq!(task.route.goal_point, centre);
    let probe = GoalProbe {
        position: centre,
        orientation: 0.0,
        velocity: 0.0,
        step: 52,
    };
    assert!(scn.map.goal_reached(pp, &probe));
    assert!(!scn.map.goal_reached(pp, &GoalProbe { step: 51, ..probe }));
}

/// Lane points come in one contiguous run per lanelet, `LANE_END` on each run's last point.
fn check_lane_runs(s: &SceneInput, route: &[u32]) {
    let pts = s.lane_points();
    let mut seen = HashSet::new();
    for (i, p) in pts.iter().enumerate() {
        let first_of_run = i == 0 || pts[i - 1].flags & lane_flags::LANE_END != 0;
        if first_of_run {
            assert!(
                seen.insert(p.lane_id),
                "lanelet {} appears in two runs",
                p.lane_id
            );
        } else {
            assert_eq!(
                p.lane_id,
                pts[i - 1].lane_id,
                "lane {} interrupted at point {i}",
                pts[i - 1].lane_id
            );
            let d = (p.x - pts[i - 1].x).hypot(p.y - pts[i - 1].y);
            assert!(d <= 2.5 + 1e-3, "points {d} m apart");
        }
        assert_eq!(p.flags & lane_flags::ROUTE != 0, route.contains(&p.lane_id));
        assert_eq!(p.kind, LaneKind::Lane as u8);
    }
    assert_eq!(
        pts.last().map(|p| p.flags & lane_flags::LANE_END),
        Some(lane_flags::LANE_END)
    );
    // Route lanelets come first, in route order.
    let on_route: Vec<u32> = s.route().to_vec();
    let leading: Vec<u32> = pts
        .iter()
        .filter(|p| p.flags & lane_flags::LANE_END != 0)
        .map(|p| p.lane_id)
        .take(on_route.len())
        .collect();
    assert_eq!(leading, on_route);
}

#[test]
fn scenes_at_several_steps_pass_validation() {
    for name in [US101, PEACH] {
        let scn = load(name);
        let task = scn.first_task().unwrap();
        let hist = initial_history(&task.problem);
        let last = scn.last_step() as usize;
        let mut prev_time = None;
        for step in [0, 1, 5, 19, 20, 21, 37, 50, last - 1, last] {
            let s = scene_at(&scn, &task, step, &hist, 3)
                .unwrap_or_else(|e| panic!("{name} step {step}: {e}"));
            let header = scn.header(step);
            validate_scene(&header, &s, prev_time)
                .unwrap_or_else(|e| panic!("{name} step {step}: {e}"));
            prev_time = Some(header.scene_time_ns);
            assert_eq!(s.history_time_ns[HISTORY - 1], scn.time_ns(step));
            assert_eq!(s.episode, 3);
            assert_eq!(s.ego.valid, (1 << HISTORY) - 1);
            assert_eq!(s.ego_now().x, task.problem.initial.position[0] as f32);
            assert_eq!((s.ego.length, s.ego.width), (4.508, 1.61));

            // Agents: exactly the vehicles recorded now, each with its own recorded states.
            let now = obstacle_states_at(&scn, step);
            assert_eq!(s.num_agents as usize, now.len(), "{name} step {step}");
            for a in s.agents() {
                let o = scn.file.dynamic_obstacle(a.id).unwrap();
                for k in 0..HISTORY {
                    let rec = (step + k)
                        .checked_sub(HISTORY - 1)
                        .and_then(|st| o.state_at(st as u32));
                    assert_eq!(
                        a.valid & (1 << k) != 0,
                        rec.is_some(),
                        "{name} step {step} agent {} k {k}",
                        a.id
                    );
                    if let Some(r) = rec {
                        assert_eq!(
                            [a.history[k].x, a.history[k].y],
                            [r.position[0] as f32, r.position[1] as f32]
                        );
                    }
                }
            }
            // Nearest first.
            let ep = s.ego_now();
            let d: Vec<f32> = s
                .agents()
                .iter()
                .map(|a| (a.history[HISTORY - 1].x - ep.x).hypot(a.history[HISTORY - 1].y - ep.y))
                .collect();
            assert!(d.windows(2).all(|w| w[0] <= w[1]));

            assert!(s.num_lane_points > 100 && (s.num_lane_points as usize) <= MAX_LANE_POINTS);
            check_lane_runs(&s, &task.route.lanes);
            assert_eq!(s.route(), &task.route.lanes[..]);
            assert_eq!(s.has_goal, 1);
            assert_eq!(s.num_obstacles, 0);
        }
    }
}

#[test]
fn agent_validity_follows_the_recording() {
    let scn = load(US101);
    let task = scn.first_task().unwrap();
    let hist = initial_history(&task.problem);
    // Every vehicle is recorded from step 0: at step 5 only the last 6 history steps exist.
    let s = scene_at(&scn, &task, 5, &hist, 0).unwrap();
    assert!(s.agents().iter().all(|a| a.valid == ((1 << 6) - 1) << 15));
    // Vehicle 373 is recorded for steps 0..=7 and has left by step 8.
    assert!(s.agents().iter().any(|a| a.id == 373));
    let s = scene_at(&scn, &task, 8, &hist, 0).unwrap();
    assert!(s.agents().iter().all(|a| a.id != 373));
    assert_eq!(s.num_agents, 21);
}

#[test]
fn peach_scene_carries_speed_limits_lights_and_intersection_flags() {
    let scn = load(PEACH);
    let task = scn.first_task().unwrap();
    let hist = initial_history(&task.problem);
    let s = scene_at(&scn, &task, 0, &hist, 0).unwrap();
    let pts = s.lane_points();
    assert!(
        pts.iter()
            .filter(|p| p.lane_id == 43616)
            .all(|p| p.speed_limit == 11.176_f32)
    );
    assert!(
        pts.iter()
            .filter(|p| p.lane_id == 43648)
            .all(|p| p.speed_limit == 15.6464_f32)
    );
    assert!(pts.iter().any(|p| p.flags & lane_flags::INTERSECTION != 0));
    assert!(pts.iter().any(|p| p.flags & lane_flags::STOP_LINE != 0));
    // Lanelets 43349/43208/43343 stop at light 43920; its state at step 0 from the cycle.
    let want = scn
        .file
        .traffic_light(43920)
        .unwrap()
        .color_at(0)
        .unwrap()
        .to_wire() as u8;
    let lit: Vec<&LanePoint> = pts.iter().filter(|p| p.lane_id == 43349).collect();
    assert!(!lit.is_empty() && lit.iter().all(|p| p.light == want));
    assert!(
        pts.iter()
            .filter(|p| p.lane_id == 43616)
            .all(|p| p.light == LightState::None as u8)
    );

    // US-101 has no signs: the default limit.
    let scn = load(US101);
    let task = scn.first_task().unwrap();
    let s = scene_at(&scn, &task, 0, &initial_history(&task.problem), 0).unwrap();
    assert!(
        s.lane_points()
            .iter()
            .all(|p| p.speed_limit == 30.0 && p.light == 0)
    );
}

#[test]
fn recorded_futures_and_states_match_the_file() {
    let scn = load(US101);
    let fut = recorded_future(&scn, 3, HORIZON);
    assert_eq!(fut.len(), 22);
    let f373 = fut.iter().find(|f| f.id == 373).unwrap();
    assert_eq!(f373.xy.len(), HORIZON);
    let o = scn.file.dynamic_obstacle(373).unwrap();
    for j in 0..HORIZON {
        let want = o
            .state_at(3 + 1 + j as u32)
            .map(|s| [s.position[0] as f32, s.position[1] as f32]);
        assert_eq!(f373.xy[j], want, "j {j}");
    }
    assert!(
        f373.xy[3].is_some() && f373.xy[4].is_none(),
        "373 is recorded up to step 7"
    );
    let states = obstacle_states_at(&scn, 7);
    let s = states.iter().find(|s| s.id == 373).unwrap();
    let r = o.state_at(7).unwrap();
    assert_eq!(
        (s.x, s.y, s.yaw, Some(s.v)),
        (r.position[0], r.position[1], r.orientation, r.velocity)
    );
    assert_eq!(
        (s.length, s.width, s.kind),
        (4.7244, 2.1031, AgentKind::Vehicle)
    );
    assert!(obstacle_states_at(&scn, 8).iter().all(|s| s.id != 373));
    assert!(obstacle_states_at(&scn, 101).is_empty());
    assert!(recorded_future(&scn, 101, 10).is_empty());
}

#[test]
fn ego_history_from_the_closed_loop() {
    let scn = load(PEACH);
    let task = scn.first_task().unwrap();
    // Empty: an error, not a panic.
    assert_eq!(
        scene_at(&scn, &task, 0, &[], 0).unwrap_err(),
        BuildError::EmptyEgoHistory
    );
    // Three states: the 18 earlier history steps are invalid.
    let hist = initial_history(&task.problem);
    let s = scene_at(&scn, &task, 30, &hist[HISTORY - 3..], 0).unwrap();
    assert_eq!(s.ego.valid, 0b111 << (HISTORY - 3));
    // More than 21: the last 21 are used.
    let mut long = hist.clone();
    long.insert(0, EgoState::default());
    assert_eq!(
        *scene_at(&scn, &task, 30, &long, 0).unwrap(),
        *scene_at(&scn, &task, 30, &hist, 0).unwrap()
    );
    // A broken ego state is caught by validation and named.
    let mut bad = hist.clone();
    bad[HISTORY - 1].yaw = f64::NAN;
    bad[HISTORY - 2].v = 1e6;
    let e = scene_at(&scn, &task, 30, &bad, 0).unwrap_err();
    assert!(
        matches!(
            e,
            BuildError::Invalid {
                time_ns: 3_000_000_000,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("ego.history[19].vx"), "{e}");
}

/// `text` with every exact velocity multiplied by `f`.
fn scale_velocities(text: &str, f: f64) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(i) = rest.find("<velocity>") {
        let (head, tail) = rest.split_at(i);
        out.push_str(head);
        rest = tail;
        let (Some(a), Some(b)) = (tail.find("<exact>"), tail.find("</exact>")) else {
            break;
        };
        if a > 40 {
            // An interval (a goal), not an exact value.
            out.push_str("<velocity>");
            rest = &tail["<velocity>".len()..];
            continue;
        }
        let v: f64 = tail[a + 7..b].trim().parse().unwrap();
        out.push_str(&tail[..a + 7]);
        out.push_str(&(v * f).to_string());
        rest = &tail[b..];
    }
    out.push_str(rest);
    out
}

#[test]
fn a_wrong_header_is_replayed_at_the_data_step() {
    let text = std::fs::read_to_string(path(US101)).unwrap();
    let right = load(US101);
    // The header claims 25 Hz; the motion says 10 Hz: replayed exactly like the right file.
    let wrong = Scenario::parse(&text.replacen("timeStepSize=\"0.1\"", "timeStepSize=\"0.04\"", 1))
        .unwrap();
    let c = &wrong.time_step;
    println!("{c}");
    assert!(
        c.header_wrong() && c.header == 0.04 && c.effective == 0.1,
        "{c}"
    );
    let (tr, tw) = (right.first_task().unwrap(), wrong.first_task().unwrap());
    let hist = initial_history(&tr.problem);
    for step in [0, 30, 77] {
        assert_eq!(
            *scene_at(&right, &tr, step, &hist, 0).unwrap(),
            *scene_at(&wrong, &tw, step, &hist, 0).unwrap()
        );
    }

    // Speeds doubled: the same positions now imply 20 Hz, so a 0.1 s tick spans two steps and
    // history step k of the scene at step 40 is recorded step 40 − 2·(20 − k).
    let fast = Scenario::parse(&scale_velocities(&text, 2.0)).unwrap();
    let c = &fast.time_step;
    assert!(c.header_wrong() && c.effective == 0.05, "{c}");
    assert_eq!(fast.steps_per_tick(), 2.0);
    let task = fast.first_task().unwrap();
    let hist = initial_history(&task.problem);
    let s = scene_at(&fast, &task, 40, &hist, 0).unwrap();
    assert_eq!(s.history_time_ns[HISTORY - 1], 2_000_000_000);
    for a in s.agents() {
        let o = fast.file.dynamic_obstacle(a.id).unwrap();
        for k in 0..HISTORY {
            let r = o.state_at((40 - 2 * (HISTORY - 1 - k)) as u32).unwrap();
            assert_eq!(
                [a.history[k].x, a.history[k].y],
                [r.position[0] as f32, r.position[1] as f32]
            );
            assert!(
                (a.history[k].vx.hypot(a.history[k].vy) as f64 - r.velocity.unwrap()).abs() < 1e-3
            );
        }
    }
    // Between two recorded steps (2.025 s is step 40.5) the states are interpolated.
    let s = scene_at_time(&fast, &task, 2_025_000_000, &hist, 0).unwrap();
    let a = s.agents().iter().find(|a| a.id == 427).unwrap();
    let o = fast.file.dynamic_obstacle(427).unwrap();
    let (p0, p1) = (
        o.state_at(40).unwrap().position,
        o.state_at(41).unwrap().position,
    );
    let now = a.history[HISTORY - 1];
    assert!(
        (now.x as f64 - 0.5 * (p0[0] + p1[0])).abs() < 1e-3
            && (now.y as f64 - 0.5 * (p0[1] + p1[1])).abs() < 1e-3
    );
    let st = obstacle_states_at_time(&fast, 2_025_000_000);
    assert!(
        st.iter()
            .any(|s| s.id == 427 && (s.x - 0.5 * (p0[0] + p1[0])).abs() < 1e-9)
    );
    assert_eq!(
        recorded_future_at_time(&fast, 2_025_000_000, 4)
            .iter()
            .find(|f| f.id == 427)
            .unwrap()
            .xy
            .len(),
        4
    );
}
