//! The reader against the CommonRoad 2020a schema (`tests/data/schema`, the XSD that
//! `commonroad-io` validates with): every value of every enumeration the reader reads is
//! accepted and read as itself, and a value the schema does not allow is refused naming it.
//!
//! The values come from the XSD, not from the reader's tables, and each is put into a real
//! file (`small.xml`) and read through the public reader.

use std::path::PathBuf;

use vigil_commonroad::*;

fn data(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The values of the schema's `simpleType` called `name`.
fn enumeration(xsd: &roxmltree::Document, name: &str) -> Vec<String> {
    let t = xsd
        .descendants()
        .find(|n| n.tag_name().name() == "simpleType" && n.attribute("name") == Some(name))
        .unwrap_or_else(|| panic!("no simpleType {name} in the schema"));
    let v: Vec<String> = t
        .descendants()
        .filter(|n| n.tag_name().name() == "enumeration")
        .filter_map(|n| n.attribute("value").map(str::to_string))
        .collect();
    assert!(!v.is_empty(), "{name} has no values");
    v
}

/// `bus_lane`, `busLane` and `BusLane` alike.
fn norm(s: &str) -> String {
    s.chars()
        .filter(|c| *c != '_')
        .flat_map(char::to_lowercase)
        .collect()
}

/// Each enumeration the reader reads, the element of `small.xml` that carries one of its
/// values, and what the reader made of it (as its `Debug` name).
type Read = fn(&CommonRoad) -> String;
const CASES: &[(&str, &str, Read)] = &[
    ("laneletType", "<laneletType>urban</laneletType>", |f| {
        format!("{:?}", f.lanelets[0].types[0])
    }),
    ("lineMarking", "<lineMarking>solid</lineMarking>", |f| {
        format!(
            "{:?}",
            f.lanelets[0].stop_line.as_ref().unwrap().marking.unwrap()
        )
    }),
    ("trafficLightColor", "<color>green</color>", |f| {
        format!("{:?}", f.traffic_lights[0].cycle[0].color)
    }),
    ("obstacleTypeStatic", "<type>parkedVehicle</type>", |f| {
        format!("{:?}", f.static_obstacles[0].kind)
    }),
    ("obstacleTypeDynamic", "<type>car</type>", |f| {
        format!("{:?}", f.dynamic_obstacles[0].kind)
    }),
];

#[test]
fn every_value_of_the_schemas_enumerations_is_read_as_itself() {
    let xsd_text = data("schema/XML_commonRoad_XSD.xsd");
    let xsd = roxmltree::Document::parse(&xsd_text).unwrap();
    let small = data("small.xml");
    let mut n = 0;
    for (ty, element, read_back) in CASES {
        assert!(small.contains(element), "{element} not in small.xml");
        let (open, rest) = element.split_once('>').unwrap();
        let close = &rest[rest.find('<').unwrap()..];
        for value in enumeration(&xsd, ty) {
            let text = small.replacen(element, &format!("{open}>{value}{close}"), 1);
            let f = read(&text).unwrap_or_else(|e| panic!("{ty} `{value}` refused: {e}"));
            let got = read_back(&f);
            assert_eq!(norm(&got), norm(&value), "{ty} `{value}` read as {got}");
            n += 1;
        }
    }
    // 20 lanelet types, 12 markings, 5 colours, 4 static and 10 dynamic obstacle types.
    assert_eq!(n, 51, "the schema's enumerations changed");
}

#[test]
fn a_value_the_schema_does_not_allow_is_refused_naming_it() {
    let small = data("small.xml");
    for (ty, element, _) in CASES {
        let (open, rest) = element.split_once('>').unwrap();
        let close = &rest[rest.find('<').unwrap()..];
        let text = small.replacen(element, &format!("{open}>motorway{close}"), 1);
        match read(&text) {
            Err(e @ ReadError::BadValue { .. }) => {
                let m = e.to_string();
                assert!(m.contains("motorway"), "{ty}: {m}");
            }
            other => panic!("{ty} `motorway`: {other:?}"),
        }
    }
}

#[test]
fn the_other_obstacles_of_the_schema_are_read_and_reported_as_not_used() {
    // `phantomObstacle` and `environmentObstacle` are valid 2020a; the file is read and says
    // what it left out.
    let small = data("small.xml");
    let env = r#"<environmentObstacle id="30"><type>building</type><shape><rectangle><length>4</length><width>2</width></rectangle></shape></environmentObstacle>
  <planningProblem"#;
    let text = small.replacen("<planningProblem", env, 1);
    let f = read(&text).unwrap();
    assert!(
        f.skipped
            .iter()
            .any(|s| s.what.contains("environmentObstacle 30")),
        "{:?}",
        f.skipped
    );
}
