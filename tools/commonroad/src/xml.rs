//! Reading a CommonRoad 2020a XML file into the typed model of [`crate::model`].
//!
//! The file comes from outside, so every failure is a [`ReadError`] that names what is wrong
//! and where: the element path (`commonRoad/lanelet[id=2]/leftBound/point[3]/x`, 1-based
//! positions among same-named siblings, `[id=…]` where the element has an id) and the line.
//! Paths and lines are worked out only when an error is built, so the good path costs nothing
//! for them. Nothing here panics on any input.
//!
//! Elements this crate has no use for (location details, signal series, unknown future
//! elements) are ignored, so a file with extra content still reads.

use std::collections::HashSet;
use std::fmt;

use roxmltree::{Document, Node};
use thiserror::Error;

use crate::geom::P2;
use crate::model::*;

/// The only `commonRoadVersion` this reader accepts.
pub const VERSION: &str = "2020a";
/// Largest coordinate accepted, metres: vigil's own limit for the scene frame
/// (`validate::MAX_COORD`), since the file's frame is the scene frame. CommonRoad scenes are
/// local; a larger value is a broken file, and refusing it keeps every later computation finite.
pub const MAX_COORD: f64 = vigil_interfaces::validate::MAX_COORD as f64;

/// Where in the file something is: an element path and its 1-based line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Loc {
    pub path: String,
    pub line: u32,
}

impl fmt::Display for Loc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} (line {})", self.path, self.line)
    }
}

/// Why a file could not be read.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ReadError {
    #[error("cannot read {path}: {message}")]
    Io { path: String, message: String },
    #[error("not well-formed XML at line {line}, column {column}: {message}")]
    Xml {
        line: u32,
        column: u32,
        message: String,
    },
    #[error("the root element is <{found}>, not <commonRoad>: not a CommonRoad file")]
    WrongRoot { found: String },
    #[error("commonRoadVersion is \"{found}\": only {VERSION} is supported")]
    Version { found: String },
    #[error("{at}: missing attribute `{attribute}`")]
    MissingAttribute { at: Loc, attribute: &'static str },
    #[error("{at}: missing element <{element}>")]
    MissingElement { at: Loc, element: &'static str },
    #[error("{at}: {what} `{value}` is not {expected}")]
    BadNumber {
        at: Loc,
        what: &'static str,
        value: String,
        expected: &'static str,
    },
    #[error("{at}: `{value}` is not a valid {what} (expected one of: {expected})")]
    BadValue {
        at: Loc,
        what: &'static str,
        value: String,
        expected: String,
    },
    #[error("{at}: interval start {start} is after its end {end}")]
    BadInterval { at: Loc, start: f64, end: f64 },
    #[error("{at}: {kind} id {id} is used twice (first at line {first_line})")]
    DuplicateId {
        at: Loc,
        kind: &'static str,
        id: u32,
        first_line: u32,
    },
    #[error("{at}: refers to lanelet {id}, which the file does not define")]
    UnknownLanelet { at: Loc, id: u32 },
    #[error("{at}: refers to {kind} {id}, which the file does not define")]
    UnknownRef {
        at: Loc,
        kind: &'static str,
        id: u32,
    },
    #[error("{at}: <{side}> has {count} point(s); a bound needs at least 2")]
    EmptyBound {
        at: Loc,
        side: &'static str,
        count: usize,
    },
    #[error(
        "{at}: leftBound has {left} points but rightBound has {right}; CommonRoad bounds pair up point by point"
    )]
    BoundMismatch { at: Loc, left: usize, right: usize },
    #[error("{at}: state time step {step} does not come after the previous state's {prev}")]
    StatesOutOfOrder { at: Loc, step: u32, prev: u32 },
    #[error("{at}: {what} is not supported")]
    Unsupported { at: Loc, what: String },
}

impl ReadError {
    /// The location the error names, when it names one.
    pub fn loc(&self) -> Option<&Loc> {
        use ReadError::*;
        match self {
            MissingAttribute { at, .. }
            | MissingElement { at, .. }
            | BadNumber { at, .. }
            | BadValue { at, .. }
            | BadInterval { at, .. }
            | DuplicateId { at, .. }
            | UnknownLanelet { at, .. }
            | UnknownRef { at, .. }
            | EmptyBound { at, .. }
            | BoundMismatch { at, .. }
            | StatesOutOfOrder { at, .. }
            | Unsupported { at, .. } => Some(at),
            Io { .. } | Xml { .. } | WrongRoot { .. } | Version { .. } => None,
        }
    }
}

type R<T> = Result<T, ReadError>;

/// Reads a CommonRoad 2020a document from its text.
pub fn read(text: &str) -> R<CommonRoad> {
    let doc = Document::parse(text).map_err(|e| match e {
        // roxmltree places this at the root's start; the damage is at the end of the text.
        roxmltree::Error::UnclosedRootNode => ReadError::Xml {
            line: text.lines().count().max(1) as u32,
            column: text
                .lines()
                .last()
                .map_or(1, |l| l.chars().count() as u32 + 1),
            message: "the text ends before the root element is closed (a truncated file?)".into(),
        },
        e => {
            let p = e.pos();
            ReadError::Xml {
                line: p.row,
                column: p.col,
                message: e.to_string(),
            }
        }
    })?;
    read_document(&doc)
}

/// Reads a CommonRoad 2020a file.
pub fn read_file(path: &std::path::Path) -> R<CommonRoad> {
    let bytes = std::fs::read(path).map_err(|e| ReadError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let text = String::from_utf8(bytes).map_err(|_| ReadError::Io {
        path: path.display().to_string(),
        message: if path.extension().is_some_and(|e| e == "pb") {
            "a CommonRoad protobuf file: only the XML format is read (commonroad-io converts \
             between the two)"
                .into()
        } else {
            "not UTF-8 text: not a CommonRoad XML file".into()
        },
    })?;
    read(&text)
}

// ---------------------------------------------------------------------------------------------
// Locations, built only for errors.

fn line_of(n: Node) -> u32 {
    n.document().text_pos_at(n.range().start).row
}

fn path_of(n: Node) -> String {
    let mut parts = vec![];
    let mut cur = Some(n);
    while let Some(e) = cur {
        if e.is_element() {
            let name = e.tag_name().name();
            let part = if let Some(id) = e.attribute("id") {
                format!("{name}[id={id}]")
            } else if e.parent_element().is_some() {
                let same = |s: &Node| s.is_element() && s.tag_name().name() == name;
                // Both sibling iterators start with the node itself: `k` is 1-based.
                let k = e.prev_siblings().filter(same).count();
                let total = k + e.next_siblings().filter(same).count() - 1;
                if total > 1 {
                    format!("{name}[{k}]")
                } else {
                    name.to_string()
                }
            } else {
                name.to_string()
            };
            parts.push(part);
        }
        cur = e.parent();
    }
    parts.reverse();
    parts.join("/")
}

/// The location of a node, for an error.
pub(crate) fn loc(n: Node) -> Loc {
    Loc {
        path: path_of(n),
        line: line_of(n),
    }
}

// ---------------------------------------------------------------------------------------------
// Small readers.

fn elems<'a, 'i>(n: Node<'a, 'i>, name: &'static str) -> impl Iterator<Item = Node<'a, 'i>> {
    n.children()
        .filter(move |c| c.is_element() && c.tag_name().name() == name)
}

fn child<'a, 'i>(n: Node<'a, 'i>, name: &'static str) -> Option<Node<'a, 'i>> {
    elems(n, name).next()
}

fn req<'a, 'i>(n: Node<'a, 'i>, name: &'static str) -> R<Node<'a, 'i>> {
    child(n, name).ok_or_else(|| ReadError::MissingElement {
        at: loc(n),
        element: name,
    })
}

fn attr<'a>(n: Node<'a, '_>, name: &'static str) -> R<&'a str> {
    n.attribute(name)
        .ok_or_else(|| ReadError::MissingAttribute {
            at: loc(n),
            attribute: name,
        })
}

fn text<'a>(n: Node<'a, '_>) -> &'a str {
    n.text().unwrap_or("").trim()
}

fn bad_number(n: Node, what: &'static str, value: &str, expected: &'static str) -> ReadError {
    ReadError::BadNumber {
        at: loc(n),
        what,
        value: value.chars().take(40).collect(),
        expected,
    }
}

/// A finite decimal number (Rust also parses `inf` and `NaN`; a file must not contain them).
fn parse_f64(n: Node, what: &'static str, s: &str) -> R<f64> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(bad_number(n, what, s.trim(), "a finite number")),
    }
}

fn num(n: Node) -> R<f64> {
    parse_f64(n, "value", text(n))
}

fn num_child(n: Node, name: &'static str) -> R<f64> {
    num(req(n, name)?)
}

fn coord(n: Node) -> R<f64> {
    let v = num(n)?;
    if v.abs() > MAX_COORD {
        return Err(bad_number(
            n,
            "coordinate",
            text(n),
            "a coordinate within ±1000 km",
        ));
    }
    Ok(v)
}

fn uint(n: Node, what: &'static str, s: &str) -> R<u32> {
    s.trim()
        .parse::<u32>()
        .map_err(|_| bad_number(n, what, s.trim(), "a whole number in 0..2^32"))
}

/// An element id: a positive integer that fits vigil's `u32` lane ids.
fn id_of(n: Node) -> R<u32> {
    let s = attr(n, "id")?;
    // The schema says `positiveInteger`, but commonroad-io writes and reads id 0 (its inD
    // and MONA conversions number lanelets from 0), and vigil gives 0 no special meaning.
    match s.trim().parse::<u32>() {
        Ok(v) => Ok(v),
        _ => Err(bad_number(n, "id", s, "a whole number below 2^32")),
    }
}

fn ref_of(n: Node) -> R<u32> {
    let s = attr(n, "ref")?;
    uint(n, "ref", s)
}

fn choice<T: Copy>(n: Node, what: &'static str, names: &[(&'static str, T)]) -> R<T> {
    let s = text(n);
    names
        .iter()
        .find(|(k, _)| *k == s)
        .map(|(_, v)| *v)
        .ok_or_else(|| ReadError::BadValue {
            at: loc(n),
            what,
            value: s.chars().take(40).collect(),
            expected: names.iter().map(|(k, _)| *k).collect::<Vec<_>>().join(", "),
        })
}

fn boolean(n: Node) -> R<bool> {
    match text(n) {
        "true" | "1" => Ok(true),
        "false" | "0" => Ok(false),
        s => Err(ReadError::BadValue {
            at: loc(n),
            what: "boolean",
            value: s.chars().take(40).collect(),
            expected: "true, false".into(),
        }),
    }
}

fn point(n: Node) -> R<P2> {
    Ok([coord(req(n, "x")?)?, coord(req(n, "y")?)?])
}

/// `exact` or `intervalStart`/`intervalEnd`.
fn interval(n: Node) -> R<Interval> {
    if let Some(e) = child(n, "exact") {
        return Ok(Interval::exact(num(e)?));
    }
    let start = num_child(n, "intervalStart")?;
    let end = num_child(n, "intervalEnd")?;
    if start > end {
        return Err(ReadError::BadInterval {
            at: loc(n),
            start,
            end,
        });
    }
    Ok(Interval { start, end })
}

fn step_interval(n: Node) -> R<StepInterval> {
    if let Some(e) = child(n, "exact") {
        let v = uint(e, "time step", text(e))?;
        return Ok(StepInterval { start: v, end: v });
    }
    let s = req(n, "intervalStart")?;
    let e = req(n, "intervalEnd")?;
    let (start, end) = (
        uint(s, "time step", text(s))?,
        uint(e, "time step", text(e))?,
    );
    if start > end {
        return Err(ReadError::BadInterval {
            at: loc(n),
            start: start as f64,
            end: end as f64,
        });
    }
    Ok(StepInterval { start, end })
}

fn exact_step(n: Node) -> R<u32> {
    match child(n, "exact") {
        Some(e) => uint(e, "time step", text(e)),
        None if child(n, "intervalStart").is_some() => Err(ReadError::Unsupported {
            at: loc(n),
            what: "a time interval in a recorded state".into(),
        }),
        None => Err(ReadError::MissingElement {
            at: loc(n),
            element: "exact",
        }),
    }
}

fn positive(n: Node, name: &'static str) -> R<f64> {
    let c = req(n, name)?;
    let v = num(c)?;
    if v <= 0.0 || v > MAX_COORD {
        return Err(bad_number(c, "size", text(c), "a positive size in metres"));
    }
    Ok(v)
}

fn shape(n: Node) -> R<Option<Shape>> {
    Ok(Some(match n.tag_name().name() {
        "rectangle" => Shape::Rectangle {
            length: positive(n, "length")?,
            width: positive(n, "width")?,
            orientation: child(n, "orientation").map(num).transpose()?.unwrap_or(0.0),
            center: child(n, "center")
                .map(point)
                .transpose()?
                .unwrap_or([0.0, 0.0]),
        },
        "circle" => Shape::Circle {
            radius: positive(n, "radius")?,
            center: child(n, "center")
                .map(point)
                .transpose()?
                .unwrap_or([0.0, 0.0]),
        },
        "polygon" => {
            let points = elems(n, "point").map(point).collect::<R<Vec<_>>>()?;
            if points.len() < 3 {
                return Err(ReadError::MissingElement {
                    at: loc(n),
                    element: "point (a polygon needs 3)",
                });
            }
            Shape::Polygon { points }
        }
        _ => return Ok(None),
    }))
}

/// The shapes among `n`'s children (an obstacle's `shape`, a goal's `position`).
fn shapes(n: Node) -> R<Vec<Shape>> {
    let mut v = vec![];
    for c in n.children().filter(|c| c.is_element()) {
        if let Some(s) = shape(c)? {
            v.push(s);
        }
    }
    Ok(v)
}

// ---------------------------------------------------------------------------------------------
// References, checked once every id is known.

#[derive(Clone, Copy, PartialEq, Eq)]
enum RefKind {
    Lanelet,
    TrafficSign,
    TrafficLight,
    Incoming,
}

struct Refs<'a, 'i> {
    pending: Vec<(RefKind, u32, Node<'a, 'i>)>,
}

impl<'a, 'i> Refs<'a, 'i> {
    fn take(&mut self, kind: RefKind, n: Node<'a, 'i>) -> R<u32> {
        let id = ref_of(n)?;
        self.pending.push((kind, id, n));
        Ok(id)
    }
    fn all(&mut self, kind: RefKind, parent: Node<'a, 'i>, name: &'static str) -> R<Vec<u32>> {
        elems(parent, name).map(|c| self.take(kind, c)).collect()
    }
}

/// Ids of one kind, remembering where each was defined (for the duplicate message).
struct Ids<'a, 'i> {
    kind: &'static str,
    seen: std::collections::HashMap<u32, Node<'a, 'i>>,
}

impl<'a, 'i> Ids<'a, 'i> {
    fn new(kind: &'static str) -> Self {
        Self {
            kind,
            seen: Default::default(),
        }
    }
    fn add(&mut self, id: u32, n: Node<'a, 'i>) -> R<()> {
        if let Some(first) = self.seen.get(&id) {
            return Err(ReadError::DuplicateId {
                at: loc(n),
                kind: self.kind,
                id,
                first_line: line_of(*first),
            });
        }
        self.seen.insert(id, n);
        Ok(())
    }
    fn has(&self, id: u32) -> bool {
        self.seen.contains_key(&id)
    }
}

// ---------------------------------------------------------------------------------------------
// Elements.

fn header(root: Node) -> R<FileHeader> {
    let version = attr(root, "commonRoadVersion")?;
    if version != VERSION {
        return Err(ReadError::Version {
            found: version.chars().take(40).collect(),
        });
    }
    let ts = attr(root, "timeStepSize")?;
    let time_step_size = parse_f64(root, "timeStepSize", ts)?;
    if time_step_size <= 0.0 || time_step_size > 3600.0 {
        return Err(bad_number(
            root,
            "timeStepSize",
            ts,
            "a positive number of seconds",
        ));
    }
    let opt = |k: &str| root.attribute(k).unwrap_or("").to_string();
    let tags = child(root, "scenarioTags")
        .map(|t| {
            t.children()
                .filter(|c| c.is_element())
                .map(|c| c.tag_name().name().to_string())
                .collect()
        })
        .unwrap_or_default();
    let gps = child(root, "location").and_then(|l| {
        let lat = child(l, "gpsLatitude").and_then(|c| text(c).parse::<f64>().ok())?;
        let lon = child(l, "gpsLongitude").and_then(|c| text(c).parse::<f64>().ok())?;
        Some((lat, lon))
    });
    Ok(FileHeader {
        benchmark_id: attr(root, "benchmarkID")?.to_string(),
        version: version.to_string(),
        time_step_size,
        date: opt("date"),
        author: opt("author"),
        affiliation: opt("affiliation"),
        source: opt("source"),
        tags,
        gps,
    })
}

fn bound(n: Node, side: &'static str) -> R<Bound> {
    let b = req(n, side)?;
    let points = elems(b, "point").map(point).collect::<R<Vec<_>>>()?;
    if points.len() < 2 {
        return Err(ReadError::EmptyBound {
            at: loc(b),
            side,
            count: points.len(),
        });
    }
    let marking = child(b, "lineMarking")
        .map(|m| choice(m, "line marking", LineMarking::NAMES))
        .transpose()?;
    Ok(Bound { points, marking })
}

fn adjacent<'a, 'i>(n: Node<'a, 'i>, refs: &mut Refs<'a, 'i>) -> R<Adjacent> {
    let id = refs.take(RefKind::Lanelet, n)?;
    let dir = attr(n, "drivingDir")?;
    let same_direction = match dir {
        "same" => true,
        "opposite" => false,
        _ => {
            return Err(ReadError::BadValue {
                at: loc(n),
                what: "drivingDir",
                value: dir.chars().take(40).collect(),
                expected: "same, opposite".into(),
            });
        }
    };
    Ok(Adjacent { id, same_direction })
}

fn lanelet<'a, 'i>(n: Node<'a, 'i>, refs: &mut Refs<'a, 'i>) -> R<Lanelet> {
    let id = id_of(n)?;
    let left = bound(n, "leftBound")?;
    let right = bound(n, "rightBound")?;
    if left.points.len() != right.points.len() {
        return Err(ReadError::BoundMismatch {
            at: loc(n),
            left: left.points.len(),
            right: right.points.len(),
        });
    }
    let stop_line = child(n, "stopLine")
        .map(|s| -> R<StopLine> {
            Ok(StopLine {
                points: elems(s, "point").map(point).collect::<R<_>>()?,
                marking: child(s, "lineMarking")
                    .map(|m| choice(m, "line marking", LineMarking::NAMES))
                    .transpose()?,
                traffic_signs: refs.all(RefKind::TrafficSign, s, "trafficSignRef")?,
                traffic_light: child(s, "trafficLightRef")
                    .map(|r| refs.take(RefKind::TrafficLight, r))
                    .transpose()?,
            })
        })
        .transpose()?;
    let types = elems(n, "laneletType")
        .map(|t| choice(t, "lanelet type", LaneletType::NAMES))
        .collect::<R<_>>()?;
    Ok(Lanelet {
        id,
        left,
        right,
        predecessors: refs.all(RefKind::Lanelet, n, "predecessor")?,
        successors: refs.all(RefKind::Lanelet, n, "successor")?,
        adjacent_left: child(n, "adjacentLeft")
            .map(|a| adjacent(a, refs))
            .transpose()?,
        adjacent_right: child(n, "adjacentRight")
            .map(|a| adjacent(a, refs))
            .transpose()?,
        stop_line,
        types,
        user_one_way: elems(n, "userOneWay")
            .map(|c| text(c).to_string())
            .collect(),
        user_bidirectional: elems(n, "userBidirectional")
            .map(|c| text(c).to_string())
            .collect(),
        traffic_signs: refs.all(RefKind::TrafficSign, n, "trafficSignRef")?,
        traffic_lights: refs.all(RefKind::TrafficLight, n, "trafficLightRef")?,
        speed_limit: None,
    })
}

fn traffic_sign(n: Node) -> R<TrafficSign> {
    let id = id_of(n)?;
    let mut elements = vec![];
    let mut speed_limit: Option<f64> = None;
    for e in elems(n, "trafficSignElement") {
        let sid = req(e, "trafficSignID")?;
        let sign_id = text(sid).to_string();
        let value_nodes: Vec<Node> = elems(e, "additionalValue").collect();
        if SPEED_LIMIT_SIGNS.contains(&sign_id.as_str()) {
            let v = req(e, "additionalValue")?;
            let limit = parse_f64(v, "speed limit", text(v))?;
            if !(0.0..=200.0).contains(&limit) {
                return Err(bad_number(v, "speed limit", text(v), "a speed in m/s"));
            }
            speed_limit = Some(speed_limit.map_or(limit, |l: f64| l.min(limit)));
        }
        elements.push(TrafficSignElement {
            sign_id,
            values: value_nodes.iter().map(|v| text(*v).to_string()).collect(),
        });
    }
    if elements.is_empty() {
        return Err(ReadError::MissingElement {
            at: loc(n),
            element: "trafficSignElement",
        });
    }
    Ok(TrafficSign {
        id,
        elements,
        position: child(n, "position")
            .map(|p| req(p, "point").and_then(point))
            .transpose()?,
        is_virtual: child(n, "virtual")
            .map(boolean)
            .transpose()?
            .unwrap_or(false),
        speed_limit,
    })
}

fn traffic_light(n: Node) -> R<TrafficLight> {
    let id = id_of(n)?;
    let (cycle, time_offset) = match child(n, "cycle") {
        Some(c) => {
            let mut v = vec![];
            for e in elems(c, "cycleElement") {
                let d = req(e, "duration")?;
                let duration = uint(d, "duration", text(d))?;
                if duration == 0 {
                    return Err(bad_number(
                        d,
                        "duration",
                        text(d),
                        "a positive number of time steps",
                    ));
                }
                v.push(CycleElement {
                    duration,
                    color: choice(req(e, "color")?, "traffic-light colour", LightColor::NAMES)?,
                });
            }
            let off = child(c, "timeOffset")
                .map(|o| uint(o, "timeOffset", text(o)))
                .transpose()?
                .unwrap_or(0);
            (v, off)
        }
        None => (vec![], 0),
    };
    Ok(TrafficLight {
        id,
        cycle,
        time_offset,
        position: child(n, "position")
            .map(|p| req(p, "point").and_then(point))
            .transpose()?,
        direction: child(n, "direction").map(|d| text(d).to_string()),
        active: child(n, "active").map(boolean).transpose()?.unwrap_or(true),
    })
}

fn intersection<'a, 'i>(
    n: Node<'a, 'i>,
    refs: &mut Refs<'a, 'i>,
    incoming_ids: &mut Ids<'a, 'i>,
) -> R<Intersection> {
    let id = id_of(n)?;
    let mut incomings = vec![];
    for i in elems(n, "incoming") {
        let iid = id_of(i)?;
        incoming_ids.add(iid, i)?;
        incomings.push(Incoming {
            id: iid,
            incoming_lanelets: refs.all(RefKind::Lanelet, i, "incomingLanelet")?,
            successors_right: refs.all(RefKind::Lanelet, i, "successorsRight")?,
            successors_straight: refs.all(RefKind::Lanelet, i, "successorsStraight")?,
            successors_left: refs.all(RefKind::Lanelet, i, "successorsLeft")?,
            is_left_of: child(i, "isLeftOf")
                .map(|r| refs.take(RefKind::Incoming, r))
                .transpose()?,
        });
    }
    Ok(Intersection { id, incomings })
}

/// A recorded obstacle state: exact position point, orientation, time step; optional
/// velocity, acceleration, yaw rate (intervals taken at their midpoint).
fn state(n: Node) -> R<State> {
    let pos = req(n, "position")?;
    let position = match child(pos, "point") {
        Some(p) => point(p)?,
        None => {
            return Err(ReadError::Unsupported {
                at: loc(pos),
                what: "an obstacle position given as a region".into(),
            });
        }
    };
    let opt = |name: &'static str| {
        child(n, name)
            .map(|c| interval(c).map(|i| i.mid()))
            .transpose()
    };
    Ok(State {
        step: exact_step(req(n, "time")?)?,
        position,
        orientation: interval(req(n, "orientation")?)?.mid(),
        velocity: opt("velocity")?,
        acceleration: opt("acceleration")?,
        yaw_rate: opt("yawRate")?,
    })
}

fn obstacle_shapes(n: Node) -> R<Vec<Shape>> {
    let s = req(n, "shape")?;
    let v = shapes(s)?;
    if v.is_empty() {
        return Err(ReadError::MissingElement {
            at: loc(s),
            element: "rectangle, circle or polygon",
        });
    }
    Ok(v)
}

fn dynamic_obstacle(n: Node, skipped: &mut Vec<Skipped>) -> R<DynamicObstacle> {
    let id = id_of(n)?;
    let kind = choice(
        req(n, "type")?,
        "dynamic obstacle type",
        ObstacleType::DYNAMIC,
    )?;
    let shapes = obstacle_shapes(n)?;
    let mut states = vec![state(req(n, "initialState")?)?];
    if let Some(t) = child(n, "trajectory") {
        for s in elems(t, "state") {
            let st = state(s)?;
            let prev = states.last().map_or(0, |p| p.step);
            if states.len() == 1 && st.step == prev {
                // Some files (CommonRoad's own ZAM scenes among them) start the trajectory at
                // the initial state's time step; commonroad-io then answers with the initial
                // state, and so does this reader.
                skipped.push(Skipped {
                    at: loc(s),
                    what: format!(
                        "trajectory state at time step {prev} of dynamic obstacle {id} repeats the initial state's time step: the initial state is used"
                    ),
                });
                continue;
            }
            if st.step <= prev {
                return Err(ReadError::StatesOutOfOrder {
                    at: loc(s),
                    step: st.step,
                    prev,
                });
            }
            states.push(st);
        }
    } else if let Some(o) = child(n, "occupancySet") {
        skipped.push(Skipped {
            at: loc(o),
            what: format!("occupancy set of dynamic obstacle {id}: only its initial state is used"),
        });
    }
    Ok(DynamicObstacle {
        id,
        kind,
        shapes,
        states,
    })
}

fn static_obstacle(n: Node) -> R<StaticObstacle> {
    let id = id_of(n)?;
    Ok(StaticObstacle {
        id,
        kind: choice(
            req(n, "type")?,
            "static obstacle type",
            ObstacleType::STATIC,
        )?,
        shapes: obstacle_shapes(n)?,
        state: state(req(n, "initialState")?)?,
    })
}

fn goal_state<'a, 'i>(n: Node<'a, 'i>, refs: &mut Refs<'a, 'i>) -> R<GoalState> {
    let position = match child(n, "position") {
        None => None,
        Some(p) => {
            let lanelets = refs.all(RefKind::Lanelet, p, "lanelet")?;
            let sh = shapes(p)?;
            if child(p, "point").is_some() {
                return Err(ReadError::Unsupported {
                    at: loc(p),
                    what: "a goal position given as a single point".into(),
                });
            }
            match (lanelets.is_empty(), sh.is_empty()) {
                (false, true) => Some(GoalPosition::Lanelets(lanelets)),
                (true, false) => Some(GoalPosition::Shapes(sh)),
                (true, true) => {
                    return Err(ReadError::MissingElement {
                        at: loc(p),
                        element: "rectangle, circle, polygon or lanelet",
                    });
                }
                (false, false) => {
                    return Err(ReadError::Unsupported {
                        at: loc(p),
                        what: "a goal position mixing lanelets and shapes".into(),
                    });
                }
            }
        }
    };
    Ok(GoalState {
        time: step_interval(req(n, "time")?)?,
        position,
        orientation: child(n, "orientation").map(interval).transpose()?,
        velocity: child(n, "velocity").map(interval).transpose()?,
    })
}

fn planning_problem<'a, 'i>(n: Node<'a, 'i>, refs: &mut Refs<'a, 'i>) -> R<PlanningProblem> {
    let id = id_of(n)?;
    let i = req(n, "initialState")?;
    let pos = req(i, "position")?;
    let exact = |name: &'static str| -> R<f64> { num(req(req(i, name)?, "exact")?) };
    let initial = InitialState {
        step: exact_step(req(i, "time")?)?,
        position: point(req(pos, "point")?)?,
        orientation: exact("orientation")?,
        velocity: exact("velocity")?,
        // Required by 2020a, but nothing here needs them: tolerate their absence.
        yaw_rate: child(i, "yawRate")
            .map(|c| num_child(c, "exact"))
            .transpose()?
            .unwrap_or(0.0),
        slip_angle: child(i, "slipAngle")
            .map(|c| num_child(c, "exact"))
            .transpose()?
            .unwrap_or(0.0),
        acceleration: child(i, "acceleration")
            .map(|c| num_child(c, "exact"))
            .transpose()?,
    };
    let goals = elems(n, "goalState")
        .map(|g| goal_state(g, refs))
        .collect::<R<Vec<_>>>()?;
    if goals.is_empty() {
        return Err(ReadError::MissingElement {
            at: loc(n),
            element: "goalState",
        });
    }
    Ok(PlanningProblem { id, initial, goals })
}

/// Reads an already parsed document.
pub fn read_document(doc: &Document) -> R<CommonRoad> {
    let root = doc.root_element();
    if root.tag_name().name() != "commonRoad" {
        return Err(ReadError::WrongRoot {
            found: root.tag_name().name().chars().take(40).collect(),
        });
    }
    let header = header(root)?;
    let mut refs = Refs { pending: vec![] };
    let mut skipped = vec![];
    let (mut lanelet_ids, mut sign_ids, mut light_ids, mut incoming_ids) = (
        Ids::new("lanelet"),
        Ids::new("traffic sign"),
        Ids::new("traffic light"),
        Ids::new("incoming"),
    );
    let (mut inter_ids, mut obst_ids, mut pp_ids) = (
        Ids::new("intersection"),
        Ids::new("obstacle"),
        Ids::new("planning problem"),
    );
    let mut file = CommonRoad {
        header,
        lanelets: vec![],
        traffic_signs: vec![],
        traffic_lights: vec![],
        intersections: vec![],
        static_obstacles: vec![],
        dynamic_obstacles: vec![],
        planning_problems: vec![],
        skipped: vec![],
    };
    for n in root.children().filter(|c| c.is_element()) {
        match n.tag_name().name() {
            "lanelet" => {
                let l = lanelet(n, &mut refs)?;
                lanelet_ids.add(l.id, n)?;
                file.lanelets.push(l);
            }
            "trafficSign" => {
                let s = traffic_sign(n)?;
                sign_ids.add(s.id, n)?;
                file.traffic_signs.push(s);
            }
            "trafficLight" => {
                let l = traffic_light(n)?;
                light_ids.add(l.id, n)?;
                file.traffic_lights.push(l);
            }
            "intersection" => {
                let i = intersection(n, &mut refs, &mut incoming_ids)?;
                inter_ids.add(i.id, n)?;
                file.intersections.push(i);
            }
            "staticObstacle" => {
                let o = static_obstacle(n)?;
                obst_ids.add(o.id, n)?;
                file.static_obstacles.push(o);
            }
            "dynamicObstacle" => {
                let o = dynamic_obstacle(n, &mut skipped)?;
                obst_ids.add(o.id, n)?;
                file.dynamic_obstacles.push(o);
            }
            "planningProblem" => {
                let p = planning_problem(n, &mut refs)?;
                pp_ids.add(p.id, n)?;
                file.planning_problems.push(p);
            }
            other @ ("phantomObstacle" | "environmentObstacle") => {
                // Valid 2020a, not used: what cannot be seen (phantoms) or driven into
                // (buildings, vegetation outside the road) is not part of the scene vigil plans in.
                skipped.push(Skipped {
                    at: loc(n),
                    what: format!("{other} {}: not used", attr(n, "id").unwrap_or("?")),
                });
            }
            _ => {}
        }
    }
    if file.lanelets.is_empty() {
        return Err(ReadError::MissingElement {
            at: loc(root),
            element: "lanelet",
        });
    }
    for (kind, id, n) in &refs.pending {
        let (ok, name) = match kind {
            RefKind::Lanelet => (lanelet_ids.has(*id), "lanelet"),
            RefKind::TrafficSign => (sign_ids.has(*id), "traffic sign"),
            RefKind::TrafficLight => (light_ids.has(*id), "traffic light"),
            RefKind::Incoming => (incoming_ids.has(*id), "incoming"),
        };
        if !ok && *kind == RefKind::Incoming {
            // Only `isLeftOf` refers to incomings, and nothing uses it; commonroad-io reads
            // such files (CommonRoad's own T-junction scenes have one), so this one is dropped.
            for inc in file.intersections.iter_mut().flat_map(|i| &mut i.incomings) {
                if inc.is_left_of == Some(*id) {
                    inc.is_left_of = None;
                }
            }
            skipped.push(Skipped {
                at: loc(*n),
                what: format!(
                    "isLeftOf refers to incoming {id}, which the file does not define: dropped (it is not used)"
                ),
            });
            continue;
        }
        if !ok && matches!(kind, RefKind::TrafficSign | RefKind::TrafficLight) {
            // A sign or light the file refers to but never defines (inD conversions refer
            // to stop-line signs they leave out): commonroad-io reads such files; the
            // reference is dropped, so no limit or light comes from it.
            for l in &mut file.lanelets {
                if *kind == RefKind::TrafficSign {
                    l.traffic_signs.retain(|s| s != id);
                    if let Some(sl) = &mut l.stop_line {
                        sl.traffic_signs.retain(|s| s != id);
                    }
                } else {
                    l.traffic_lights.retain(|s| s != id);
                    if let Some(sl) = &mut l.stop_line
                        && sl.traffic_light == Some(*id)
                    {
                        sl.traffic_light = None;
                    }
                }
            }
            skipped.push(Skipped {
                at: loc(*n),
                what: format!("refers to {name} {id}, which the file does not define: dropped"),
            });
            continue;
        }
        if !ok {
            return Err(match kind {
                RefKind::Lanelet => ReadError::UnknownLanelet {
                    at: loc(*n),
                    id: *id,
                },
                _ => ReadError::UnknownRef {
                    at: loc(*n),
                    kind: name,
                    id: *id,
                },
            });
        }
    }
    // Each lanelet's speed limit from its own signs (propagation along successors is the map's).
    let limits: std::collections::HashMap<u32, f64> = file
        .traffic_signs
        .iter()
        .filter_map(|s| s.speed_limit.map(|v| (s.id, v)))
        .collect();
    for l in &mut file.lanelets {
        let signs: HashSet<u32> = l
            .traffic_signs
            .iter()
            .chain(l.stop_line.iter().flat_map(|s| &s.traffic_signs))
            .copied()
            .collect();
        l.speed_limit = signs
            .iter()
            .filter_map(|s| limits.get(s))
            .copied()
            .reduce(f64::min);
    }
    file.skipped = skipped;
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal valid file: two lanelets in a row, one obstacle, one planning problem.
    pub(crate) fn tiny() -> String {
        r#"<?xml version="1.0"?>
<commonRoad commonRoadVersion="2020a" benchmarkID="T-1" timeStepSize="0.1" date="2020-01-01" author="a" affiliation="b" source="c">
  <lanelet id="1">
    <leftBound><point><x>0</x><y>2</y></point><point><x>50</x><y>2</y></point><lineMarking>solid</lineMarking></leftBound>
    <rightBound><point><x>0</x><y>-2</y></point><point><x>50</x><y>-2</y></point></rightBound>
    <successor ref="2"/>
    <laneletType>urban</laneletType>
  </lanelet>
  <lanelet id="2">
    <leftBound><point><x>50</x><y>2</y></point><point><x>100</x><y>2</y></point></leftBound>
    <rightBound><point><x>50</x><y>-2</y></point><point><x>100</x><y>-2</y></point></rightBound>
    <predecessor ref="1"/>
    <laneletType>urban</laneletType>
  </lanelet>
  <dynamicObstacle id="10">
    <type>car</type>
    <shape><rectangle><length>4.5</length><width>1.8</width></rectangle></shape>
    <initialState><position><point><x>20</x><y>0</y></point></position><orientation><exact>0</exact></orientation><time><exact>0</exact></time><velocity><exact>10</exact></velocity></initialState>
    <trajectory>
      <state><position><point><x>21</x><y>0</y></point></position><orientation><exact>0</exact></orientation><time><exact>1</exact></time><velocity><exact>10</exact></velocity></state>
    </trajectory>
  </dynamicObstacle>
  <planningProblem id="100">
    <initialState><position><point><x>5</x><y>0</y></point></position><velocity><exact>5</exact></velocity><orientation><exact>0</exact></orientation><yawRate><exact>0</exact></yawRate><slipAngle><exact>0</exact></slipAngle><time><exact>0</exact></time></initialState>
    <goalState><position><lanelet ref="2"/></position><time><intervalStart>10</intervalStart><intervalEnd>80</intervalEnd></time></goalState>
  </planningProblem>
</commonRoad>
"#
        .to_string()
    }

    #[test]
    fn tiny_reads() {
        let f = read(&tiny()).unwrap();
        assert_eq!(f.header.benchmark_id, "T-1");
        assert_eq!(f.lanelets.len(), 2);
        assert_eq!(f.lanelets[0].successors, vec![2]);
        assert_eq!(f.lanelets[0].left.marking, Some(LineMarking::Solid));
        assert_eq!(f.dynamic_obstacles[0].states.len(), 2);
        assert_eq!(
            f.planning_problems[0].goals[0].position,
            Some(GoalPosition::Lanelets(vec![2]))
        );
    }

    #[test]
    fn paths_name_the_element() {
        let bad = tiny().replacen(
            "<x>50</x><y>2</y></point><lineMarking>",
            "<x>5O</x><y>2</y></point><lineMarking>",
            1,
        );
        let e = read(&bad).unwrap_err();
        assert!(matches!(e, ReadError::BadNumber { .. }), "{e}");
        let at = e.loc().unwrap();
        assert_eq!(at.path, "commonRoad/lanelet[id=1]/leftBound/point[2]/x");
        assert_eq!(at.line, 4);
        assert!(e.to_string().contains("`5O` is not a finite number"), "{e}");
    }

    #[test]
    fn non_finite_and_huge_numbers_are_refused() {
        for v in ["NaN", "inf", "-infinity", "1e300"] {
            let bad = tiny().replacen("<x>20</x>", &format!("<x>{v}</x>"), 1);
            let e = read(&bad).unwrap_err();
            assert!(matches!(e, ReadError::BadNumber { .. }), "{v}: {e}");
        }
    }

    #[test]
    fn duplicates_and_states_out_of_order() {
        let bad = tiny().replacen(r#"<lanelet id="2">"#, r#"<lanelet id="1">"#, 1);
        let e = read(&bad).unwrap_err();
        assert!(
            matches!(
                e,
                ReadError::DuplicateId {
                    id: 1,
                    first_line: 3,
                    ..
                }
            ),
            "{e}"
        );
        // A first trajectory state at the initial state's step repeats it: dropped, noted.
        let again = tiny().replacen(
            "<time><exact>1</exact></time>",
            "<time><exact>0</exact></time>",
            1,
        );
        let f = read(&again).unwrap();
        assert_eq!(f.dynamic_obstacles[0].states.len(), 1);
        assert_eq!(f.dynamic_obstacles[0].states[0].position, [20.0, 0.0]);
        assert!(
            f.skipped[0].what.contains("repeats the initial state"),
            "{:?}",
            f.skipped
        );
        // Any later step that does not move on is refused.
        let back = tiny().replacen(
            "</trajectory>",
            "<state><position><point><x>22</x><y>0</y></point></position><orientation><exact>0</exact></orientation><time><exact>1</exact></time></state></trajectory>",
            1,
        );
        let e = read(&back).unwrap_err();
        assert!(
            matches!(
                e,
                ReadError::StatesOutOfOrder {
                    step: 1,
                    prev: 1,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn bad_enum_values_list_the_valid_ones() {
        let bad = tiny().replacen("<type>car</type>", "<type>spaceship</type>", 1);
        let e = read(&bad).unwrap_err();
        assert!(matches!(e, ReadError::BadValue { .. }), "{e}");
        let s = e.to_string();
        assert!(s.contains("spaceship") && s.contains("car, truck"), "{s}");
        assert!(s.contains("dynamicObstacle[id=10]/type"), "{s}");
    }

    #[test]
    fn unknown_elements_are_ignored() {
        let extra = tiny().replacen(
            "<laneletType>urban</laneletType>",
            "<laneletType>urban</laneletType><futureThing a=\"1\"/>",
            1,
        );
        assert!(read(&extra).is_ok());
    }
}
