//! Malformed input: each kind of damage gives its own error variant with a message naming the
//! problem and where it is, and no input — random mutations of a real file included — panics.

use std::path::PathBuf;

use proptest::prelude::*;
use vigil_commonroad::*;

fn text(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name);
    std::fs::read_to_string(p).unwrap()
}

fn us101() -> String {
    text("USA_US101-4_1_T-1.xml")
}

fn peach() -> String {
    text("USA_Peach-4_8_T-1.xml")
}

/// `s` with the first occurrence of `from` replaced (which must exist).
fn edit(s: &str, from: &str, to: &str) -> String {
    assert!(s.contains(from), "{from:?} not in the file");
    s.replacen(from, to, 1)
}

fn err(s: &str) -> ReadError {
    match read(s) {
        Ok(_) => panic!("read succeeded"),
        Err(e) => e,
    }
}

fn line_of(e: &ReadError) -> u32 {
    e.loc().map_or(0, |l| l.line)
}

#[test]
fn truncated_file() {
    let s = us101();
    let half = &s[..s.len() / 2];
    let e = err(half);
    assert_eq!(line_of(&e), 0, "no element path");
    let last_line = half.lines().count() as u32;
    assert!(
        matches!(e, ReadError::Xml { line, .. } if line == last_line),
        "{e}"
    );
    assert!(
        e.to_string()
            .starts_with(&format!("not well-formed XML at line {last_line}")),
        "{e}"
    );
    assert!(e.to_string().contains("truncated"), "{e}");
    // Cut inside a tag: the XML crate's own message and position.
    let cut = s[..s.len() / 3].rfind("<position").unwrap() + 4;
    let e = err(&s[..cut]);
    assert!(
        matches!(e, ReadError::Xml { line, .. } if line == s[..cut].lines().count() as u32),
        "{e}"
    );
    // Cut just before the closing root tag, and right after the declaration.
    let e = err(s.trim_end().trim_end_matches("</commonRoad>"));
    assert!(matches!(e, ReadError::Xml { .. }), "{e}");
    assert!(matches!(err(&s[..30]), ReadError::Xml { .. }));
}

#[test]
fn non_xml_garbage() {
    for g in [
        "",
        "hello",
        "{\"commonRoad\": 1}",
        "\0\0\0\u{1}\u{2}",
        "<a><b></a>",
        "<<<>>>",
        "<?xml version=\"1.0\"?>",
    ] {
        let e = err(g);
        assert!(matches!(e, ReadError::Xml { .. }), "{g:?}: {e}");
    }
    let bytes: Vec<u8> = (0..4096u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    assert!(matches!(
        err(&String::from_utf8_lossy(&bytes)),
        ReadError::Xml { .. }
    ));
}

#[test]
fn wrong_root_and_version() {
    let s = us101()
        .replace("<commonRoad ", "<OpenDRIVE ")
        .replace("</commonRoad>", "</OpenDRIVE>");
    let e = err(&s);
    assert_eq!(
        e,
        ReadError::WrongRoot {
            found: "OpenDRIVE".into()
        }
    );
    assert!(
        e.to_string().contains("<OpenDRIVE>") && e.to_string().contains("not a CommonRoad file"),
        "{e}"
    );

    let e = err(&edit(
        &us101(),
        "commonRoadVersion=\"2020a\"",
        "commonRoadVersion=\"2018b\"",
    ));
    assert_eq!(
        e,
        ReadError::Version {
            found: "2018b".into()
        }
    );
    assert!(
        e.to_string().contains("2018b") && e.to_string().contains("2020a"),
        "{e}"
    );
}

#[test]
fn missing_attribute() {
    let e = err(&edit(
        &us101(),
        "<dynamicObstacle id=\"373\">",
        "<dynamicObstacle>",
    ));
    assert!(
        matches!(
            e,
            ReadError::MissingAttribute {
                attribute: "id",
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(e.loc().unwrap().path, "commonRoad/dynamicObstacle[1]");
    assert_eq!(line_of(&e), 1756);
    assert!(e.to_string().contains("missing attribute `id`"), "{e}");

    let e = err(&edit(
        &us101(),
        "<adjacentRight drivingDir=\"same\" ref=\"42\"/>",
        "<adjacentRight ref=\"42\"/>",
    ));
    assert!(
        matches!(
            e,
            ReadError::MissingAttribute {
                attribute: "drivingDir",
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(
        e.loc().unwrap().path,
        "commonRoad/lanelet[id=2]/adjacentRight"
    );
    assert_eq!(line_of(&e), 226);

    let e = err(&edit(&us101(), " timeStepSize=\"0.1\"", ""));
    assert!(
        matches!(
            e,
            ReadError::MissingAttribute {
                attribute: "timeStepSize",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn missing_element() {
    let e = err(&edit(&us101(), "<type>car</type>", ""));
    assert!(
        matches!(
            e,
            ReadError::MissingElement {
                element: "type",
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string().contains("dynamicObstacle[id=373]") && e.to_string().contains("<type>"),
        "{e}"
    );
}

#[test]
fn bad_numbers() {
    let e = err(&edit(&us101(), "<x>20.8465</x>", "<x>20,8465</x>"));
    assert!(matches!(e, ReadError::BadNumber { .. }), "{e}");
    assert_eq!(
        e.loc().unwrap().path,
        "commonRoad/dynamicObstacle[id=373]/initialState/position/point/x"
    );
    assert_eq!(line_of(&e), 1767);
    assert!(
        e.to_string().contains("`20,8465` is not a finite number"),
        "{e}"
    );

    let e = err(&edit(
        &us101(),
        "timeStepSize=\"0.1\"",
        "timeStepSize=\"fast\"",
    ));
    assert!(
        matches!(
            e,
            ReadError::BadNumber {
                what: "timeStepSize",
                ..
            }
        ),
        "{e}"
    );
    let e = err(&edit(
        &us101(),
        "timeStepSize=\"0.1\"",
        "timeStepSize=\"-0.1\"",
    ));
    assert!(
        matches!(
            e,
            ReadError::BadNumber {
                what: "timeStepSize",
                ..
            }
        ),
        "{e}"
    );

    let e = err(&edit(
        &us101(),
        "<dynamicObstacle id=\"373\">",
        "<dynamicObstacle id=\"-3\">",
    ));
    assert!(matches!(e, ReadError::BadNumber { what: "id", .. }), "{e}");

    let e = err(&edit(
        &us101(),
        "<time>\n          <exact>1</exact>",
        "<time>\n          <exact>1.5</exact>",
    ));
    assert!(
        matches!(
            e,
            ReadError::BadNumber {
                what: "time step",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn dangling_references() {
    let e = err(&edit(
        &us101(),
        "<successor ref=\"4\"/>",
        "<successor ref=\"999\"/>",
    ));
    assert!(
        matches!(e, ReadError::UnknownLanelet { id: 999, .. }),
        "{e}"
    );
    assert_eq!(e.loc().unwrap().path, "commonRoad/lanelet[id=2]/successor");
    assert_eq!(line_of(&e), 225);
    assert!(e.to_string().contains("lanelet 999"), "{e}");

    let e = err(&edit(
        &peach(),
        "<lanelet ref=\"43616\"/>",
        "<lanelet ref=\"1\"/>",
    ));
    assert!(matches!(e, ReadError::UnknownLanelet { id: 1, .. }), "{e}");
    assert_eq!(
        e.loc().unwrap().path,
        "commonRoad/planningProblem[id=603]/goalState/position/lanelet[1]"
    );
    assert_eq!(line_of(&e), 12057);

    // A sign reference that resolves nowhere is dropped, named in `skipped` (commonroad-io
    // reads such files: CommonRoad's inD conversions have them), and gives no speed limit.
    let f = read(&edit(
        &peach(),
        "<trafficSignRef ref=\"43839\"/>",
        "<trafficSignRef ref=\"5\"/>",
    ))
    .unwrap();
    let note = f
        .skipped
        .iter()
        .find(|k| k.what.contains("traffic sign 5"))
        .expect("the dropped reference is reported");
    assert_eq!(note.at.line, 72);
    assert!(f.lanelets.iter().all(|l| !l.traffic_signs.contains(&5)));
}

/// Lanelet 2's bound `side` with only its first `keep` points.
fn cut_bound(s: &str, side: &str, keep: usize) -> String {
    let open = format!("<{side}>");
    let start = s.find(&open).unwrap() + open.len();
    let end = start + s[start..].find(&format!("</{side}>")).unwrap();
    let body = &s[start..end];
    let mut kept = String::new();
    let mut rest = body;
    for _ in 0..keep {
        let e = rest.find("</point>").unwrap() + "</point>".len();
        kept.push_str(&rest[..e]);
        rest = &rest[e..];
    }
    let marking = rest.find("<lineMarking>").map_or("", |i| &rest[i..]);
    format!("{}{kept}{marking}{}", &s[..start], &s[end..])
}

#[test]
fn empty_and_mismatched_bounds() {
    let e = err(&cut_bound(&us101(), "leftBound", 1));
    assert!(
        matches!(
            e,
            ReadError::EmptyBound {
                side: "leftBound",
                count: 1,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(e.loc().unwrap().path, "commonRoad/lanelet[id=2]/leftBound");

    let e = err(&cut_bound(&us101(), "rightBound", 24));
    assert!(
        matches!(
            e,
            ReadError::BoundMismatch {
                left: 25,
                right: 24,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(e.loc().unwrap().path, "commonRoad/lanelet[id=2]");
    assert_eq!(line_of(&e), 18);
    assert!(
        e.to_string()
            .contains("leftBound has 25 points but rightBound has 24"),
        "{e}"
    );
}

#[test]
fn bad_values_and_unsupported_parts() {
    let e = err(&edit(
        &us101(),
        "<lineMarking>dashed</lineMarking>",
        "<lineMarking>zigzag</lineMarking>",
    ));
    assert!(
        matches!(
            e,
            ReadError::BadValue {
                what: "line marking",
                ..
            }
        ),
        "{e}"
    );
    let e = err(&edit(
        &us101(),
        "drivingDir=\"same\"",
        "drivingDir=\"sideways\"",
    ));
    assert!(
        matches!(
            e,
            ReadError::BadValue {
                what: "drivingDir",
                ..
            }
        ),
        "{e}"
    );
    let e = err(&edit(
        &us101(),
        "<intervalStart>90</intervalStart>",
        "<intervalStart>190</intervalStart>",
    ));
    assert!(matches!(e, ReadError::BadInterval { .. }), "{e}");
    let e = err(&edit(
        &us101(),
        "<dynamicObstacle id=\"375\">",
        "<dynamicObstacle id=\"373\">",
    ));
    assert!(
        matches!(
            e,
            ReadError::DuplicateId {
                kind: "obstacle",
                id: 373,
                first_line: 1756,
                ..
            }
        ),
        "{e}"
    );
    // A recorded state given as a region is valid 2020a but unsupported.
    let e = err(&edit(
        &us101(),
        "<position>\n          <point>\n            <x>22.0989</x>\n            <y>-39.973</y>\n          </point>",
        "<position><circle><radius>1</radius></circle>",
    ));
    assert!(matches!(e, ReadError::Unsupported { .. }), "{e}");
    assert!(e.to_string().contains("region"), "{e}");
}

#[test]
fn io_errors_name_the_path() {
    let e = read_file("/nonexistent/scene.xml".as_ref()).unwrap_err();
    assert!(
        matches!(e, ReadError::Io { .. }) && e.to_string().contains("/nonexistent/scene.xml"),
        "{e}"
    );
    // A protobuf file (commonroad-io's other format) is named as one.
    let dir = std::env::temp_dir().join(format!("vigil-cr-pb-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let pb = dir.join("scene.pb");
    std::fs::write(&pb, [0x0a, 0x8f, 0xff, 0x01, 0xc3]).unwrap();
    let e = read_file(&pb).unwrap_err().to_string();
    assert!(e.contains("protobuf") && e.contains("scene.pb"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Everything downstream of a successful read, which must not panic either.
fn exercise(s: &str) {
    let Ok(file) = read(s) else { return };
    let scn = Scenario::from_file(file);
    let _ = scn.to_string();
    let Ok(task) = scn.first_task() else { return };
    let hist = initial_history(&task.problem);
    for step in [0usize, 25, scn.last_step() as usize] {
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
}

/// A small deterministic generator (the tests need no seed management).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Damages `base` in 1–4 places. Half the time every change is a digit replaced by another
/// (the file stays well-formed and mostly readable, so the map and scene code see odd
/// geometry and times); otherwise a byte overwritten (with a digit, a markup character or any
/// byte), a range deleted, a range duplicated elsewhere, or the tail cut off.
fn mutate(base: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = base.to_vec();
    if rng.below(2) == 0 {
        for _ in 0..1 + rng.below(4) {
            for _ in 0..64 {
                let i = rng.below(b.len());
                if b[i].is_ascii_digit() {
                    b[i] = b"0123456789"[rng.below(10)];
                    break;
                }
            }
        }
        return b;
    }
    for _ in 0..1 + rng.below(4) {
        if b.is_empty() {
            break;
        }
        let i = rng.below(b.len());
        match rng.below(6) {
            0 => b[i] = b"0123456789"[rng.below(10)],
            1 => b[i] = b"<>/=\"-.e \n"[rng.below(10)],
            2 => b[i] = rng.next() as u8,
            3 => {
                let n = 1 + rng.below(200);
                b.drain(i..(i + n).min(b.len()));
            }
            4 => {
                let n = 1 + rng.below(200);
                let piece = b[i..(i + n).min(b.len())].to_vec();
                let at = rng.below(b.len());
                b.splice(at..at, piece);
            }
            _ => b.truncate(i),
        }
    }
    b
}

#[test]
fn random_mutations_of_real_files_never_panic() {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut read_ok = 0;
    for (name, base) in [("peach", peach()), ("us101", us101())] {
        for k in 0..60 {
            let m = mutate(base.as_bytes(), &mut rng);
            let s = String::from_utf8_lossy(&m);
            let r = std::panic::catch_unwind(|| exercise(&s));
            assert!(r.is_ok(), "{name} mutation {k} panicked");
            if read(&s).is_ok() {
                read_ok += 1;
            }
        }
    }
    // Most single-byte damage lands in a number and still reads: the pipeline after the reader
    // is exercised too.
    assert!(read_ok > 30, "{read_ok}");
}

/// The tiny but complete scene the property tests damage (a real file would make them slow);
/// the fuzzers damage the same file.
fn small_scene() -> String {
    include_str!("data/small.xml").to_string()
}

#[test]
fn the_small_scene_is_complete() {
    let scn = Scenario::parse(&small_scene()).unwrap();
    let task = scn.first_task().unwrap();
    assert_eq!(task.route.lanes, vec![3, 1, 2]);
    let s = scene_at(&scn, &task, 0, &initial_history(&task.problem), 0).unwrap();
    assert_eq!((s.num_agents, s.num_obstacles, s.num_route), (1, 1, 3));
    assert_eq!(
        s.obstacles[0].kind,
        vigil_interfaces::ObstacleKind::Parked as u32
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, failure_persistence: None, ..ProptestConfig::default() })]

    /// Any damage to a complete scene gives a value or an error, never a panic.
    #[test]
    fn damaged_small_scene_never_panics(seed in any::<u64>()) {
        let mut rng = Rng(seed | 1);
        let m = mutate(small_scene().as_bytes(), &mut rng);
        exercise(&String::from_utf8_lossy(&m));
    }

    /// Arbitrary text, and arbitrary text inside a CommonRoad root, never panics the reader.
    #[test]
    fn arbitrary_text_never_panics(s in ".{0,400}") {
        let _ = read(&s);
        let _ = read(&format!("<commonRoad commonRoadVersion=\"2020a\" benchmarkID=\"x\" timeStepSize=\"0.1\">{s}</commonRoad>"));
    }
}
