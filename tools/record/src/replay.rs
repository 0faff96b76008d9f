//! `vigil replay`: the recorded scenes fed to a fresh stack in lockstep, and every output of the
//! stack compared with the recording — the trajectories sent to the vehicle, the plans and the
//! verdicts, each in the order they were published. Identical, or the first differing message
//! named (topic, index, tick, byte offset and the field it falls in).
//!
//! Only a lockstep recording (`vigil sim --record`, or any source that waits for each tick's
//! answer) can replay identically: a real-time run's outputs depend on which plan was ready in
//! time, and the replay names where that first made a difference.

use std::collections::BTreeMap;
use std::time::Duration;

use thiserror::Error;
use vigil_client::{ClientError, StackClient};
use vigil_interfaces::*;

use crate::read::{RawMessage, Recording};

use crate::topics::Topic;

/// Errors of a replay (a difference is an outcome, not an error).
#[derive(Debug, Error)]
pub enum ReplayError {
    #[error("the recording holds no scene to replay")]
    NoScenes,
    #[error("starting the stack for the replay: {0}")]
    Start(ClientError),
    #[error("replaying tick {tick}: {source}")]
    Step { tick: u64, source: ClientError },
}

/// A message that differs.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    pub topic: Topic,
    /// Index of the message among its topic's (0-based).
    pub index: usize,
    /// The tick (source sequence number) it belongs to.
    pub tick: u64,
    pub what: String,
}

impl std::fmt::Display for Difference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} message {} (tick {}): {}",
            self.topic.channel(),
            self.index,
            self.tick,
            self.what
        )
    }
}

/// What a replay found.
#[derive(Debug, Clone, Default)]
pub struct ReplayOutcome {
    /// Scenes fed.
    pub scenes: usize,
    /// Messages compared, by topic.
    pub compared: BTreeMap<&'static str, usize>,
    /// The first difference, in the order the replay met them.
    pub first_difference: Option<Difference>,
}

impl ReplayOutcome {
    pub fn identical(&self) -> bool {
        self.first_difference.is_none()
    }
}

/// One output of the replayed stack.
struct Output {
    header: Header,
    bytes: Vec<u8>,
}

/// Feed the scenes of `rec` to the stack `client` is connected to (lockstep) and compare. `tick_timeout` bounds each tick.
pub fn replay(
    rec: &Recording,
    client: &StackClient,
    tick_timeout: Duration,
    mut progress: impl FnMut(usize, usize),
) -> Result<ReplayOutcome, ReplayError> {
    let scenes: Vec<&RawMessage> = rec.of(Topic::Scene).collect();
    if scenes.is_empty() {
        return Err(ReplayError::NoScenes);
    }
    let mut got: BTreeMap<Topic, Vec<Output>> = BTreeMap::new();
    let mut keep = |t: Topic, header: &Header, bytes: &[u8]| {
        got.entry(t).or_default().push(Output {
            header: *header,
            bytes: bytes.to_vec(),
        });
    };
    for (i, m) in scenes.iter().enumerate() {
        let scene: Box<SceneInput> = {
            let mut b = boxed_zeroed::<SceneInput>();
            bytemuck::bytes_of_mut(&mut *b).copy_from_slice(&m.payload);
            b
        };
        let h = Header::new(m.header.seq, m.header.scene_time_ns);
        let a = client
            .step(&h, &scene, tick_timeout)
            .map_err(|source| ReplayError::Step {
                tick: m.header.seq,
                source,
            })?;
        keep(
            Topic::Active,
            a.user_header(),
            bytemuck::bytes_of(a.payload()),
        );
        drop(a);
        client
            .drain_plans_with_header(|h, p| keep(Topic::Plan, h, bytemuck::bytes_of(p)))
            .map_err(|source| ReplayError::Step {
                tick: m.header.seq,
                source,
            })?;
        client
            .drain_verdicts_with_header(|h, v| keep(Topic::Verdict, h, bytemuck::bytes_of(v)))
            .map_err(|source| ReplayError::Step {
                tick: m.header.seq,
                source,
            })?;
        progress(i + 1, scenes.len());
    }
    // Outputs still on their way after the last answer (a plan for the last request).
    std::thread::sleep(Duration::from_millis(200));
    let _ = client.drain_plans_with_header(|h, p| keep(Topic::Plan, h, bytemuck::bytes_of(p)));
    let _ =
        client.drain_verdicts_with_header(|h, v| keep(Topic::Verdict, h, bytemuck::bytes_of(v)));

    let mut out = ReplayOutcome {
        scenes: scenes.len(),
        ..Default::default()
    };
    // Plan ids start from the planner's clock (unpredictable on purpose): both sides' ids are
    // replaced by their rank before comparing.
    let mut recorded: BTreeMap<Topic, Vec<Output>> = BTreeMap::new();
    for m in &rec.messages {
        if matches!(m.topic, Topic::Active | Topic::Plan | Topic::Verdict) {
            recorded.entry(m.topic).or_default().push(Output {
                header: m.header,
                bytes: m.payload.clone(),
            });
        }
    }
    rank_plan_ids(&mut recorded);
    rank_plan_ids(&mut got);
    let mut firsts = vec![];
    for t in [Topic::Active, Topic::Plan, Topic::Verdict] {
        let recorded = recorded.remove(&t).unwrap_or_default();
        let replayed = got.remove(&t).unwrap_or_default();
        out.compared
            .insert(t.channel(), recorded.len().min(replayed.len()));
        if let Some(d) = compare(t, &recorded, &replayed) {
            firsts.push(d);
        }
    }
    // The earliest tick first: that is where the runs parted; within a tick what the vehicle
    // received first, then the verdict, then the plan.
    firsts.sort_by_key(|d| (d.tick, d.topic != Topic::Active, d.topic != Topic::Verdict));
    out.first_difference = firsts.into_iter().next();
    Ok(out)
}

/// Offset of the plan id in a payload of `t`.
fn plan_id_offset(t: Topic) -> Option<usize> {
    use core::mem::offset_of;
    match t {
        Topic::Active => Some(offset_of!(ActiveTrajectory, plan_id)),
        Topic::Plan => Some(offset_of!(Plan, plan_id)),
        Topic::Verdict => Some(offset_of!(SafetyVerdict, plan_id)),
        _ => None,
    }
}

/// Replace every plan id (0 stays 0: no plan) by its rank among the ids of the run.
fn rank_plan_ids(outputs: &mut BTreeMap<Topic, Vec<Output>>) {
    let read = |t: Topic, b: &[u8]| -> Option<u64> {
        let o = plan_id_offset(t)?;
        Some(u64::from_le_bytes(b.get(o..o + 8)?.try_into().ok()?))
    };
    let mut ids: Vec<u64> = outputs
        .iter()
        .flat_map(|(t, v)| v.iter().filter_map(|o| read(*t, &o.bytes)))
        .filter(|&id| id != 0)
        .collect();
    ids.sort_unstable();
    ids.dedup();
    for (t, v) in outputs.iter_mut() {
        let Some(off) = plan_id_offset(*t) else {
            continue;
        };
        for o in v.iter_mut() {
            if let Some(id) = read(*t, &o.bytes).filter(|&id| id != 0) {
                let rank = ids.binary_search(&id).map_or(0, |r| r as u64 + 1);
                o.bytes[off..off + 8].copy_from_slice(&rank.to_le_bytes());
            }
        }
    }
}

fn compare(t: Topic, recorded: &[Output], replayed: &[Output]) -> Option<Difference> {
    for (i, (r, p)) in recorded.iter().zip(replayed).enumerate() {
        let diff = |what: String| Difference {
            topic: t,
            index: i,
            tick: r.header.seq,
            what,
        };
        if r.header.seq != p.header.seq || r.header.scene_time_ns != p.header.scene_time_ns {
            return Some(diff(format!(
                "tick/scene time {}/{} recorded, {}/{} replayed",
                r.header.seq, r.header.scene_time_ns, p.header.seq, p.header.scene_time_ns
            )));
        }
        if let Some(at) = r.bytes.iter().zip(&p.bytes).position(|(a, b)| a != b) {
            return Some(diff(format!(
                "payload differs from byte {at} ({}); recorded {}, replayed {}",
                field_at(t, at),
                summary(t, &r.bytes),
                summary(t, &p.bytes)
            )));
        }
    }
    let (a, b) = (recorded.len(), replayed.len());
    if a != b {
        let tick = recorded
            .get(a.min(b))
            .map(|m| m.header.seq)
            .or_else(|| replayed.get(a.min(b)).map(|o| o.header.seq))
            .unwrap_or(0);
        return Some(Difference {
            topic: t,
            index: a.min(b),
            tick,
            what: format!("the recording has {a} messages, the replay {b}"),
        });
    }
    None
}

/// A one-line summary of an output, to show beside a difference.
fn summary(t: Topic, bytes: &[u8]) -> String {
    match t {
        Topic::Active => {
            let a: ActiveTrajectory = bytemuck::pod_read_unaligned(bytes);
            format!(
                "plan {} source {} reason {} events {:#06x}",
                a.plan_id, a.source, a.replan_reason, a.events
            )
        }
        Topic::Plan => {
            let p: Plan = bytemuck::pod_read_unaligned(bytes);
            format!(
                "plan {} for request {} status {} selected {}",
                p.plan_id, p.request_id, p.status, p.selected
            )
        }
        Topic::Verdict => {
            let v: SafetyVerdict = bytemuck::pod_read_unaligned(bytes);
            format!(
                "snapshot {} status {} flags {:#04x} min TTC {}",
                v.snapshot_seq, v.status, v.flags, v.min_ttc
            )
        }
        _ => String::new(),
    }
}

/// The field of `t`'s payload that byte `at` falls in (top-level fields, and the point of a
/// trajectory).
pub fn field_at(t: Topic, at: usize) -> String {
    use core::mem::offset_of;
    let traj = |base: usize| -> Option<String> {
        let o = at.checked_sub(base)?;
        if o >= size_of::<Trajectory>() {
            return None;
        }
        let p = offset_of!(Trajectory, points);
        Some(if o < p {
            "trajectory header".into()
        } else {
            format!("trajectory point {}", (o - p) / size_of::<TrajPoint>())
        })
    };
    let fields: &[(&str, usize)] = match t {
        Topic::Active => {
            if let Some(s) = traj(offset_of!(ActiveTrajectory, trajectory)) {
                return s;
            }
            &[
                ("tick", offset_of!(ActiveTrajectory, tick)),
                ("plan_id", offset_of!(ActiveTrajectory, plan_id)),
                ("source", offset_of!(ActiveTrajectory, source)),
                ("replan_reason", offset_of!(ActiveTrajectory, replan_reason)),
                ("workers", offset_of!(ActiveTrajectory, workers)),
                ("events", offset_of!(ActiveTrajectory, events)),
                ("jump_position", offset_of!(ActiveTrajectory, jump_position)),
                ("jump_heading", offset_of!(ActiveTrajectory, jump_heading)),
                (
                    "jump_curvature",
                    offset_of!(ActiveTrajectory, jump_curvature),
                ),
            ]
        }
        Topic::Plan => {
            if let Some(s) = traj(offset_of!(Plan, trajectory)) {
                return s;
            }
            &[
                ("plan_id", offset_of!(Plan, plan_id)),
                ("request_id", offset_of!(Plan, request_id)),
                ("snapshot_seq", offset_of!(Plan, snapshot_seq)),
                ("status", offset_of!(Plan, status)),
                ("selected", offset_of!(Plan, selected)),
                ("candidates", offset_of!(Plan, candidates)),
                ("confidence", offset_of!(Plan, confidence)),
                ("score", offset_of!(Plan, score)),
                ("min_ttc", offset_of!(Plan, min_ttc)),
                ("gates", offset_of!(Plan, gates)),
                ("predictions", offset_of!(Plan, predictions)),
            ]
        }
        Topic::Verdict => &[
            ("snapshot_seq", offset_of!(SafetyVerdict, snapshot_seq)),
            ("active_tick", offset_of!(SafetyVerdict, active_tick)),
            ("plan_id", offset_of!(SafetyVerdict, plan_id)),
            ("status", offset_of!(SafetyVerdict, status)),
            ("flags", offset_of!(SafetyVerdict, flags)),
            ("conflict_agent", offset_of!(SafetyVerdict, conflict_agent)),
            ("min_ttc", offset_of!(SafetyVerdict, min_ttc)),
            ("collision_time", offset_of!(SafetyVerdict, collision_time)),
            ("remaining", offset_of!(SafetyVerdict, remaining)),
            ("probe_agent", offset_of!(SafetyVerdict, probe_agent)),
            ("predictions", offset_of!(SafetyVerdict, predictions)),
        ],
        _ => &[],
    };
    fields
        .iter()
        .rev()
        .find(|(_, o)| *o <= at)
        .map_or_else(|| "?".into(), |(n, _)| n.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::offset_of;

    #[test]
    fn a_byte_offset_is_named_by_the_field_it_falls_in() {
        let t = offset_of!(ActiveTrajectory, trajectory) + offset_of!(Trajectory, points);
        assert_eq!(
            field_at(Topic::Active, t + 3 * size_of::<TrajPoint>() + 4),
            "trajectory point 3"
        );
        assert_eq!(
            field_at(Topic::Active, offset_of!(ActiveTrajectory, events) + 1),
            "events"
        );
        assert_eq!(
            field_at(Topic::Verdict, offset_of!(SafetyVerdict, min_ttc) + 2),
            "min_ttc"
        );
        assert_eq!(field_at(Topic::Plan, offset_of!(Plan, score) + 9), "score");
    }
}
