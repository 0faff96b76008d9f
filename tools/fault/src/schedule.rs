//! The fault schedule: which fault kinds a campaign injects (one [`Row`] per kind and target
//! worker), and when — balanced over the kinds, seeded, each in its own slot of a scenario.

use anyhow::{Result, bail};
use serde::Serialize;
use vigil_interfaces::testing::SplitMix;
use vigil_interfaces::{WorkerKind, events};

use crate::inject::FaultType;

/// First tick of a scenario a fault may hit.
pub const FIRST_TICK: usize = 8;
/// Ticks left after a fault's tick, at least, to see it detected and recovered.
pub const WINDOW: usize = 40;
/// The workers process faults act on.
pub const WORKERS: [WorkerKind; 3] = [
    WorkerKind::Encoder,
    WorkerKind::Planner,
    WorkerKind::Monitor,
];

/// A row of the report: a fault kind, and for process faults the worker.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Row {
    pub kind: FaultType,
    pub target: Option<WorkerKind>,
}

impl Row {
    /// Every row, in report order ([`FaultType::ALL`]): each kind that acts on a worker once
    /// per worker, then the others.
    pub fn all() -> Vec<Row> {
        let mut v = vec![];
        for kind in FaultType::ALL.into_iter().filter(|k| k.targets_worker()) {
            for w in WORKERS {
                v.push(Row {
                    kind,
                    target: Some(w),
                });
            }
        }
        for kind in FaultType::ALL.into_iter().filter(|k| !k.targets_worker()) {
            v.push(Row { kind, target: None });
        }
        v
    }

    /// `kill encoder`, `scene_nan`, …
    pub fn name(&self) -> String {
        match self.target {
            Some(w) => format!("{} {}", self.kind.name(), w.name()),
            None => self.kind.name().to_string(),
        }
    }

    /// The event bits that count as detection (see the module docs).
    pub fn detect_mask(&self) -> u32 {
        let miss = match self.target {
            Some(WorkerKind::Encoder) => events::SNAPSHOT_DEADLINE_MISS,
            Some(WorkerKind::Planner) => events::PLAN_DEADLINE_MISS,
            Some(WorkerKind::Monitor) => events::VERDICT_DEADLINE_MISS,
            _ => 0,
        };
        match self.kind {
            FaultType::Kill | FaultType::KillBoth => {
                events::WORKER_FAILED | events::WORKER_RESTARTED
            }
            // Nothing the vehicle should notice: a new standby beating is the detection (the
            // campaign's own check).
            FaultType::KillStandby => 0,
            FaultType::Stall | FaultType::Delay | FaultType::Drop => events::WORKER_FAILED | miss,
            FaultType::Corrupt => {
                events::WORKER_FAILED
                    | miss
                    | match self.target {
                        Some(WorkerKind::Encoder) => events::SCENE_REJECTED,
                        Some(WorkerKind::Planner) => events::PLAN_INVALID,
                        _ => 0,
                    }
            }
            // The planner's plan off the ego: refused on validation or by the pre-adoption
            // check. A monitor stuck at `Safe` fails its known-answer probe (a conflict with
            // the first SV it must report): the supervisor replaces it, naming it. Without an
            // SV in the snapshot there is nothing to probe, and nothing the lie can hide.
            FaultType::Lie => match self.target {
                Some(WorkerKind::Planner) => events::PLAN_INVALID | events::PLAN_UNSAFE,
                Some(WorkerKind::Encoder) => events::STALE_SNAPSHOT,
                Some(WorkerKind::Monitor) => events::WORKER_FAILED,
                _ => 0,
            },
            FaultType::SourceStop => events::FALLBACK,
            FaultType::AgentDrop => events::AGENT_LOST,
            // Nothing the dead supervisor could say: the vehicle's guard taking over detects it
            // (the campaign's own check, see `campaign.rs`).
            FaultType::KillSupervisor | FaultType::StallSupervisor => 0,
            FaultType::ForgedVerdict => events::FOREIGN_SAMPLE,
            _ => events::SCENE_REJECTED,
        }
    }

    /// Whether an answer with `events` naming `workers` (`ActiveTrajectory::workers`) detects
    /// this fault: a deadline miss, rejection or invalid plan of the target's own output, or a
    /// `WORKER_*` event that names the target (not a failure of some other worker).
    pub fn detected_by(&self, ev: u32, workers: u8) -> bool {
        const WORKER_BITS: u32 =
            events::WORKER_FAILED | events::WORKER_RESTARTED | events::WORKER_GIVEN_UP;
        let mask = self.detect_mask();
        let named = self.target.is_some_and(|w| workers & (1 << w as u8) != 0);
        ev & mask & !WORKER_BITS != 0 || (ev & mask & WORKER_BITS != 0 && named)
    }

    pub fn is_process(&self) -> bool {
        self.target.is_some()
    }
}

impl Serialize for Row {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(&self.name())
    }
}

/// One scheduled fault.
#[derive(Debug, Clone, Serialize)]
pub struct Fault {
    pub id: usize,
    pub row: Row,
    /// Position of its scenario among the selected ones.
    pub scenario: usize,
    /// Scenario tick (0 = first tick after the warm-up) it is injected at.
    pub tick: usize,
    /// Stall length, output delay, flood length or silence, ms (0 when not used).
    pub ms: u32,
    /// Outputs a delay, drop or corrupt command applies to.
    pub count: u32,
}

/// Fault slots in a scenario of `ticks` ticks.
pub fn slots_per_scenario(ticks: usize) -> usize {
    slots(ticks).0
}

/// Fault slots per scenario of `ticks` ticks and their length.
fn slots(ticks: usize) -> (usize, usize) {
    let usable = ticks.saturating_sub(FIRST_TICK);
    let per = (usable / (WINDOW + 10)).max(1);
    (per, usable / per)
}

/// `n` faults over `scenarios` scenarios of `ticks` ticks: kinds balanced over [`Row::all`]
/// (each of the R rows ⌊n/R⌋ or ⌈n/R⌉ times) in seeded random order, each in its own slot (a scenario
/// has `slots(ticks).0` of them, ≥ 50 ticks long), at a random tick leaving ≥ 40 ticks after it.
pub fn schedule(n: usize, scenarios: usize, ticks: usize, seed: u64) -> Result<Vec<Fault>> {
    if ticks < FIRST_TICK + WINDOW + 1 {
        bail!(
            "scenarios of {ticks} ticks are too short for a fault campaign (need {})",
            FIRST_TICK + WINDOW + 1
        );
    }
    let (per, len) = slots(ticks);
    let total = scenarios * per;
    if n > total {
        bail!(
            "{n} faults need {} scenarios of {ticks} ticks ({per} fault slots each); {scenarios} selected — fewer --faults or more scenarios",
            n.div_ceil(per)
        );
    }
    let mut rng = SplitMix(seed ^ 0x5EED_FA17);
    let mut slot_ids: Vec<usize> = (0..total).collect();
    rng.shuffle(&mut slot_ids);
    slot_ids.truncate(n);
    slot_ids.sort_unstable();
    let rows = Row::all();
    let mut kinds: Vec<Row> = (0..n).map(|i| rows[i % rows.len()]).collect();
    rng.shuffle(&mut kinds);
    let mut out = Vec::with_capacity(n);
    for (id, (&slot, row)) in slot_ids.iter().zip(kinds).enumerate() {
        let start = FIRST_TICK + (slot % per) * len;
        let tick = start + rng.below(len.saturating_sub(WINDOW).max(1));
        let (ms, count) = match row.kind {
            FaultType::Stall | FaultType::StallSupervisor => (rng.range(400, 2000), 0),
            FaultType::Delay => (rng.range(300, 800), rng.range(1, 5)),
            FaultType::Drop
            | FaultType::Corrupt
            | FaultType::Lie
            | FaultType::ForgedVerdict
            | FaultType::AgentDrop => (0, rng.range(1, 5)),
            FaultType::SceneFlood => (rng.range(100, 300), 0),
            FaultType::SourceStop => (rng.range(500, 2000), 0),
            _ => (0, 0),
        };
        out.push(Fault {
            id,
            row,
            scenario: slot / per,
            tick,
            ms,
            count,
        });
    }
    Ok(out)
}
