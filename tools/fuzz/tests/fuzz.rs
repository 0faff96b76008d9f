//! The fuzz targets (see the crate docs for budgets). Each target first replays the minimal
//! inputs of earlier findings (kept under `regressions/<target>/`, or in code for the scene
//! target), then fuzzes.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use vigil_fuzz::{Edit, WordEdit, apply, apply_words, binary_edits, fuzz, text_edits, word_edits};
use vigil_interfaces::config::Config;
use vigil_interfaces::*;

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn regressions(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/regressions")).join(target);
    let mut v: Vec<(PathBuf, Vec<u8>)> = std::fs::read_dir(&dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.is_file())
                .map(|p| (p.clone(), std::fs::read(&p).unwrap()))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

// ---------------------------------------------------------------------------------------------
// SceneInput validation.

/// A scene input: edits of a valid scene's bytes (anywhere, or in the part before the lane
/// points where ego, agents and times live), the header's scene time and the previous accepted
/// time.
#[derive(Debug, Clone)]
struct SceneCase {
    edits: Vec<WordEdit>,
    focus: bool,
    time: i64,
    prev: Option<i64>,
}

const T: i64 = 5_000_000_000;

fn scene_case() -> impl Strategy<Value = SceneCase> {
    let time = prop_oneof![
        4 => Just(T),
        1 => prop::sample::select(vigil_fuzz::SPECIAL_I64),
        1 => any::<i64>(),
    ];
    let prev = prop_oneof![
        2 => Just(None),
        3 => Just(Some(T - DT_NS)),
        1 => prop::sample::select(vigil_fuzz::SPECIAL_I64).prop_map(Some),
        1 => any::<i64>().prop_map(Some),
    ];
    (word_edits(12), any::<bool>(), time, prev).prop_map(|(edits, focus, time, prev)| SceneCase {
        edits,
        focus,
        time,
        prev,
    })
}

/// The network input built from a validated scene must be usable: finite floats, indices in
/// range.
fn check_model_input(m: &ModelInput) {
    let finite = |name: &str, xs: &[f32]| {
        if let Some(i) = xs.iter().position(|x| !x.is_finite()) {
            panic!(
                "a validated scene gave a non-finite ModelInput::{name}[{i}] = {}",
                xs[i]
            );
        }
    };
    finite("origin", &m.origin);
    finite("agent_xy", bytemuck::cast_slice(&m.agent_xy));
    finite("agent_valid", bytemuck::cast_slice(&m.agent_valid));
    finite("agent_yaw", &m.agent_yaw);
    finite("agent_attr", bytemuck::cast_slice(&m.agent_attr));
    finite("agent_mask", &m.agent_mask);
    finite("lane_xy", bytemuck::cast_slice(&m.lane_xy));
    finite("lane_dir", bytemuck::cast_slice(&m.lane_dir));
    finite("lane_attr", bytemuck::cast_slice(&m.lane_attr));
    finite("route_xy", bytemuck::cast_slice(&m.route_xy));
    finite("route_dir", bytemuck::cast_slice(&m.route_dir));
    finite("route_attr", bytemuck::cast_slice(&m.route_attr));
    finite("obs_xy", bytemuck::cast_slice(&m.obs_xy));
    finite("obs_yaw", &m.obs_yaw);
    finite("obs_size", bytemuck::cast_slice(&m.obs_size));
    let range = |name: &str, xs: &[i32], n: usize| {
        if let Some(&x) = xs.iter().find(|&&x| x < -1 || x >= n as i32) {
            panic!("a validated scene gave ModelInput::{name} index {x} outside -1..{n}");
        }
    };
    range("agent_index", &m.agent_index, MAX_AGENTS);
    range("aa_index", bytemuck::cast_slice(&m.aa_index), MODEL_AGENTS);
    range("la_index", bytemuck::cast_slice(&m.la_index), MODEL_LANES);
    range(
        "obs_index",
        bytemuck::cast_slice(&m.obs_index),
        MODEL_OBSTACLES,
    );
    assert!(
        m.num_agents as usize <= MODEL_AGENTS && m.num_lanes as usize <= MODEL_LANES,
        "counts {} {}",
        m.num_agents,
        m.num_lanes
    );
    assert!(
        m.num_route as usize <= MODEL_ROUTE && m.num_obstacles as usize <= MODEL_OBSTACLES,
        "counts {} {}",
        m.num_route,
        m.num_obstacles
    );
}

fn scene_target(c: &SceneCase) -> bool {
    let mut s = testing::valid_scene(T);
    // Ego, agents and history times come first in the struct; lane points after.
    let focus_end = core::mem::offset_of!(SceneInput, lane_points);
    let bytes = bytemuck::bytes_of_mut(&mut *s);
    let hi = if c.focus { focus_end } else { bytes.len() };
    apply_words(bytes, 0, hi, &c.edits);
    let h = Header::new(1, c.time);
    let ok = validate_scene(&h, &s, c.prev).is_ok();
    if ok {
        let mut input: Box<ModelInput> = boxed_zeroed();
        use vigil_model::features::{Rules, Scratch};
        for rules in [Rules::V1, Rules::V2] {
            let mut scratch = Scratch::new(rules);
            vigil_model::features::build_into(&s, &mut input, &mut scratch);
            check_model_input(&input);
        }
    }
    // The sequence checker must not panic on it either, before or after a good scene.
    let mut v = SceneValidator::new();
    let _ = v.check(&h, &s);
    let _ = v.check(&Header::new(2, T), &testing::valid_scene(T));
    let _ = v.check(&h, &s);
    ok
}

/// Minimal inputs of earlier findings, replayed first.
fn scene_regressions() -> Vec<SceneCase> {
    vec![
        // History times that made `times[t] - times[t - 1]` overflow i64 (fixed in
        // interfaces/src/validate.rs, which keeps its own test of it).
        SceneCase {
            edits: vec![WordEdit::Random(3721191128379979256)],
            focus: false,
            time: T,
            prev: None,
        },
    ]
}

#[test]
fn scene_validation() {
    for c in scene_regressions() {
        scene_target(&c);
    }
    fuzz("scene", 256, scene_case(), scene_target);
}

// ---------------------------------------------------------------------------------------------
// Config parsing (TOML text and `--set` overrides).

const TOML_TOKENS: &[&str] = &[
    "=",
    "[",
    "]",
    "[[",
    "]]",
    "\"",
    "'",
    "'''",
    "\"\"\"",
    "{",
    "}",
    ",",
    ".",
    "#",
    "\n",
    " = ",
    "nan",
    "+nan",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "1e400",
    "-1e400",
    "1e-400",
    "9223372036854775807",
    "9223372036854775808",
    "-9223372036854775809",
    "18446744073709551616",
    "0x7fffffff",
    "0o777",
    "0b101",
    "1_000",
    "-0.0",
    "0",
    "-1",
    "true",
    "false",
    "1979-05-27T07:32:00Z",
    "\"\\u0000\"",
    "\"\\uD800\"",
    "[1, 2]",
    "{a = 1}",
    "[scheduling]",
    "[deadline]",
    "[watchdog]",
    "[limits]",
    "mode = \"fixed\"",
    "t_plan = 0.30000000000000004",
    "t_safe = 1e-9",
    "\u{feff}",
];

const SET_VALUES: &[&str] = &[
    "0",
    "-1",
    "1",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "1e-308",
    "18446744073709551615",
    "9223372036854775808",
    "\"\"",
    "fixed",
    "adaptive",
    "cmp",
    "mpp",
    "[1]",
    "{}",
    "true",
    "0.1",
    "0.30000000000000004",
    "2",
    "1000",
    "60000",
    "600001",
    "a/b",
    "..",
    "🙂",
];

const SET_KEYS: &[&str] = &[
    "scheduling.mode",
    "scheduling.t_safe",
    "scheduling.t_plan",
    "scheduling.max_deviation",
    "planner.alpha",
    "planner.tau0",
    "monitor.prediction",
    "monitor.horizon",
    "monitor.enabled",
    "deadline.plan_ms",
    "deadline.snapshot_ms",
    "watchdog.heartbeat_timeout_ms",
    "watchdog.heartbeat_period_ms",
    "watchdog.restart_backoff_ms",
    "watchdog.restart_backoff_max_ms",
    "watchdog.restart_limit",
    "fallback.comfort_decel",
    "fallback.emergency_decel",
    "fallback.max_unconfirmed_ms",
    "limits.max_speed",
    "limits.max_jerk",
    "ipc.prefix",
    "model.path",
    "log.level",
    "",
    ".",
    "a.b.c.d",
    "scheduling",
    "scheduling.",
    ".mode",
    "unknown.key",
    "deadline.plan_ms.x",
];

#[derive(Debug, Clone)]
struct ConfigCase {
    edits: Vec<Edit>,
    sets: Vec<(usize, usize, bool)>,
}

fn config_case() -> impl Strategy<Value = ConfigCase> {
    let set = (
        0..SET_KEYS.len(),
        0..SET_VALUES.len(),
        prop::bool::weighted(0.1),
    );
    (text_edits(TOML_TOKENS, 6), prop::collection::vec(set, 0..4))
        .prop_map(|(edits, sets)| ConfigCase { edits, sets })
}

fn config_target(text: &str, overrides: &[String]) -> bool {
    let origin = Path::new("fuzz.toml");
    let Ok(cfg) = Config::from_toml_str(text, origin, overrides) else {
        return false;
    };
    {
        let _ = cfg.plan_ticks();
        // What a run reports as its config must load again, to the same config.
        let again = Config::from_toml_str(&cfg.to_toml(), origin, &[]);
        match again {
            Ok(c2) => assert_eq!(
                format!("{cfg:?}"),
                format!("{c2:?}"),
                "a loaded config does not survive to_toml"
            ),
            Err(e) => panic!("a loaded config's to_toml does not load again: {e}"),
        }
    }
    true
}

#[test]
fn config_parsing() {
    let base = std::fs::read_to_string(root().join("config/default.toml")).unwrap();
    for (path, bytes) in regressions("config") {
        let text = String::from_utf8_lossy(&bytes);
        // Optional overrides after a line `--- set`.
        let (toml, sets) = text.split_once("\n--- set\n").unwrap_or((&text, ""));
        let sets: Vec<String> = sets.lines().map(String::from).collect();
        eprintln!("regression {}", path.display());
        config_target(toml, &sets);
    }
    fuzz("config", 256, config_case(), |c| {
        let text = String::from_utf8_lossy(&apply(base.as_bytes(), &c.edits)).into_owned();
        let sets: Vec<String> = c
            .sets
            .iter()
            .map(|&(k, v, bare)| {
                if bare {
                    SET_KEYS[k].to_string()
                } else {
                    format!("{}={}", SET_KEYS[k], SET_VALUES[v])
                }
            })
            .collect();
        config_target(&text, &sets)
    });
}

// ---------------------------------------------------------------------------------------------
// The weights loader: model.safetensors + model.json.

#[derive(Debug, Clone)]
struct WeightsCase {
    tensors: Vec<Edit>,
    json: Vec<Edit>,
    /// Leave one of the two files untouched.
    which: u8,
}

const JSON_TOKENS: &[&str] = &[
    "{",
    "}",
    "[",
    "]",
    ",",
    ":",
    "\"",
    "null",
    "true",
    "-1",
    "0",
    "1e400",
    "18446744073709551616",
    "-0",
    "1.5",
    "\"bb.pos_emb\"",
    "[]",
    "[0]",
    "[21, 64, 1]",
    "[4294967296, 4294967296]",
    "\"\\u0000\"",
    "\"version\": 2,",
    "\"hidden\": 65,",
    "\"tensors\": {},",
];

fn fixture() -> PathBuf {
    root().join("services/model/tests/fixtures/random")
}

fn weights_target(dir: &Path, st: &[u8], json: &[u8]) -> bool {
    std::fs::write(dir.join("model.safetensors"), st).unwrap();
    std::fs::write(dir.join("model.json"), json).unwrap();
    let ok = vigil_model::Weights::load(dir).is_ok();
    if ok {
        // Weights that load must make a model.
        vigil_model::Model::load(dir).expect("weights that load must make a model");
    }
    ok
}

#[test]
fn weights_loader() {
    let st = std::fs::read(fixture().join("model.safetensors")).unwrap();
    let json = std::fs::read(fixture().join("model.json")).unwrap();
    let head = 8 + u64::from_le_bytes(st[..8].try_into().unwrap()) as usize;
    let dir = std::env::temp_dir().join(format!("vigil-fuzz-weights-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (path, bytes) in regressions("weights") {
        // `NAME.safetensors` (with the fixture's model.json) or `NAME.json` (with the fixture's
        // tensors).
        eprintln!("regression {}", path.display());
        if path.extension().is_some_and(|e| e == "json") {
            weights_target(&dir, &st, &bytes);
        } else {
            weights_target(&dir, &bytes, &json);
        }
    }
    let case = (
        binary_edits(st.len(), head, 6),
        text_edits(JSON_TOKENS, 4),
        0u8..3,
    )
        .prop_map(|(tensors, json, which)| WeightsCase {
            tensors,
            json,
            which,
        });
    fuzz("weights", 48, case, |c| {
        let s = if c.which == 1 {
            st.clone()
        } else {
            apply(&st, &c.tensors)
        };
        let j = if c.which == 0 {
            json.clone()
        } else {
            apply(&json, &c.json)
        };
        weights_target(&dir, &s, &j)
    });
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// The CommonRoad XML reader (and what consumes a file it read).

const XML_TOKENS: &[&str] = &[
    "<",
    ">",
    "</",
    "/>",
    "\"",
    "=",
    "-",
    ".",
    "e",
    "e308",
    "e-400",
    "NaN",
    "inf",
    "-0",
    "99999999999999999999",
    "1e400",
    "&amp;",
    "&#0;",
    "&#xD800;",
    "&bogus;",
    "<![CDATA[",
    "]]>",
    "<!--",
    "-->",
    "<?xml version=\"1.0\"?>",
    "<!DOCTYPE a [<!ENTITY x \"y\">]>",
    "<lanelet id=\"1\">",
    "</lanelet>",
    "<point><x>0</x><y>0</y></point>",
    "ref=\"1\"",
    "ref=\"-1\"",
    "id=\"0\"",
    "<time><exact>0</exact></time>",
    "<intervalStart>5</intervalStart>",
    "timeStepSize=\"0\"",
    "timeStepSize=\"1e-9\"",
    "timeStepSize=\"-0.1\"",
    "<trajectory>",
    "</trajectory>",
    "<state>",
    "</state>",
];

fn commonroad_target(text: &str) -> bool {
    use vigil_commonroad::*;
    let Ok(file) = read(text) else { return false };
    let scn = Scenario::from_file(file);
    let _ = scn.to_string();
    let Ok(task) = scn.first_task() else {
        return true;
    };
    let hist = initial_history(&task.problem);
    let last = scn.last_step() as usize;
    for step in [0usize, 1, 25, last / 2, last, last + 1] {
        let _ = scene_at(&scn, &task, step, &hist, 0);
        let _ = recorded_future(&scn, step, 10);
        let _ = obstacle_states_at(&scn, step);
    }
    let p = task.problem.initial.position;
    let _ = scn.map.goal_reached(
        &task.problem,
        &GoalProbe {
            position: p,
            orientation: 0.0,
            velocity: 0.0,
            step: 0,
        },
    );
    true
}

/// The small hand-written CommonRoad scene that `vigil-commonroad`'s own tests damage too.
fn small_scene() -> String {
    include_str!("../../commonroad/tests/data/small.xml").to_string()
}

#[test]
fn commonroad_reader() {
    let data = root().join("tools/commonroad/tests/data");
    let bases: Vec<String> = vec![
        small_scene(),
        std::fs::read_to_string(data.join("USA_Peach-4_8_T-1.xml")).unwrap(),
        std::fs::read_to_string(data.join("USA_US101-4_1_T-1.xml")).unwrap(),
    ];
    for (path, bytes) in regressions("commonroad") {
        eprintln!("regression {}", path.display());
        commonroad_target(&String::from_utf8_lossy(&bytes));
    }
    // The small scene most of the time (fast, every element present); the real files too.
    let case = (
        prop_oneof![6 => Just(0usize), 1 => Just(1usize), 1 => Just(2usize)],
        text_edits(XML_TOKENS, 6),
    );
    fuzz("commonroad", 64, case, |(base, edits)| {
        let text = apply(bases[*base].as_bytes(), edits);
        commonroad_target(&String::from_utf8_lossy(&text))
    });
}
