//! What a recording holds of each topic: the wire bytes of every sample, behind a small prefix,
//! so that a replay can feed them back bit for bit and a reader can check that the file was
//! written with the layout it knows.

use bytemuck::{Pod, Zeroable};
use vigil_interfaces::ipc::Message;
use vigil_interfaces::*;

/// Schema and message encoding of the raw channels: `repr(C)` little-endian bytes, as they
/// travel through shared memory.
pub const RAW_ENCODING: &str = "vigil.repr-c";

/// The topics of the contract, as recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    Scene,
    Snapshot,
    Request,
    Plan,
    Verdict,
    Active,
    Heartbeat,
    Fault,
}

impl Topic {
    pub const ALL: [Topic; 8] = [
        Topic::Scene,
        Topic::Snapshot,
        Topic::Request,
        Topic::Plan,
        Topic::Verdict,
        Topic::Active,
        Topic::Heartbeat,
        Topic::Fault,
    ];

    /// The MCAP topic (`/vigil/` and the contract's topic name).
    pub fn channel(self) -> &'static str {
        match self {
            Topic::Scene => "/vigil/scene_input",
            Topic::Snapshot => "/vigil/snapshot",
            Topic::Request => "/vigil/plan_request",
            Topic::Plan => "/vigil/plan",
            Topic::Verdict => "/vigil/verdict",
            Topic::Active => "/vigil/active",
            Topic::Heartbeat => "/vigil/heartbeat",
            Topic::Fault => "/vigil/fault",
        }
    }

    /// The recorded type: the contract's type name, except for the snapshot (see
    /// [`SnapshotSummary`]).
    pub fn type_name(self) -> &'static str {
        match self {
            Topic::Scene => "vigil::SceneInput",
            Topic::Snapshot => "vigil::SnapshotSummary",
            Topic::Request => "vigil::PlanRequest",
            Topic::Plan => "vigil::Plan",
            Topic::Verdict => "vigil::SafetyVerdict",
            Topic::Active => "vigil::ActiveTrajectory",
            Topic::Heartbeat => "vigil::Heartbeat",
            Topic::Fault => "vigil::FaultCommand",
        }
    }

    /// Bytes of the recorded payload.
    pub fn payload_size(self) -> usize {
        match self {
            Topic::Scene => size_of::<SceneInput>(),
            Topic::Snapshot => size_of::<SnapshotSummary>(),
            Topic::Request => size_of::<PlanRequest>(),
            Topic::Plan => size_of::<Plan>(),
            Topic::Verdict => size_of::<SafetyVerdict>(),
            Topic::Active => size_of::<ActiveTrajectory>(),
            Topic::Heartbeat => size_of::<Heartbeat>(),
            Topic::Fault => size_of::<FaultCommand>(),
        }
    }

    /// Bytes of a whole raw message: prefix, header, payload.
    pub fn record_size(self) -> usize {
        size_of::<RawPrefix>() + size_of::<Header>() + self.payload_size()
    }

    /// The schema text of the raw channel: what a reader must agree with. The sizes change with
    /// any change of the layout, so a file of another build is refused rather than misread.
    pub fn schema(self) -> String {
        format!(
            "{RAW_ENCODING}: little-endian repr(C) bytes as in shared memory, written by vigil {}: \
             RawPrefix ({} bytes: u32 publisher pid, u32 reserved), vigil::Header ({} bytes), \
             {} ({} bytes)",
            env!("CARGO_PKG_VERSION"),
            size_of::<RawPrefix>(),
            size_of::<Header>(),
            self.type_name(),
            self.payload_size()
        )
    }

    /// The topic of a recorded type name.
    pub fn from_type_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.type_name() == name)
    }

    /// The topic of `M`.
    pub fn of<M: Message>() -> Topic {
        Topic::ALL
            .into_iter()
            .find(|t| t.channel().strip_prefix("/vigil/") == Some(M::TOPIC))
            .expect("every message type of the contract has a topic")
    }
}

/// What precedes the header in a raw message.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable)]
pub struct RawPrefix {
    /// The process that published the sample, as iceoryx2 names it (not what the payload
    /// claims): the process ids of a run, and evidence of a foreign publisher.
    pub publisher_pid: u32,
    pub reserved: u32,
}

/// What a recording keeps of a `SceneSnapshot`: the scene it was built from is recorded whole on
/// its own topic and the model input and features follow from it deterministically, so only
/// the encoder's verdict on it and its cost are kept (a snapshot is ~120 kB, ten times a scene's
/// useful content).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable)]
pub struct SnapshotSummary {
    pub scene_rejected: u32,
    pub backbone_us: u32,
    pub num_agents: u32,
    pub num_lanes: u32,
    pub num_route: u32,
    pub num_obstacles: u32,
}

impl SnapshotSummary {
    pub fn of(s: &SceneSnapshot) -> Self {
        Self {
            scene_rejected: s.scene_rejected,
            backbone_us: s.backbone_us,
            num_agents: s.input.num_agents,
            num_lanes: s.input.num_lanes,
            num_route: s.input.num_route,
            num_obstacles: s.input.num_obstacles,
        }
    }
}

/// The largest raw message of any topic.
pub fn max_record_size() -> usize {
    Topic::ALL
        .into_iter()
        .map(Topic::record_size)
        .max()
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_topic_of_the_contract_has_one_recorded_channel() {
        let contract = [
            SceneInput::TOPIC,
            SceneSnapshot::TOPIC,
            PlanRequest::TOPIC,
            Plan::TOPIC,
            SafetyVerdict::TOPIC,
            ActiveTrajectory::TOPIC,
            Heartbeat::TOPIC,
            FaultCommand::TOPIC,
        ];
        let mut channels: Vec<_> = Topic::ALL.iter().map(|t| t.channel()).collect();
        channels.sort();
        channels.dedup();
        assert_eq!(channels.len(), contract.len());
        for c in contract {
            assert!(
                channels.contains(&format!("/vigil/{c}").as_str()),
                "topic {c} is not recorded"
            );
        }
        assert_eq!(Topic::of::<SafetyVerdict>(), Topic::Verdict);
        assert_eq!(Topic::of::<SceneSnapshot>(), Topic::Snapshot);
    }

    #[test]
    fn a_schema_names_its_sizes() {
        let s = Topic::Scene.schema();
        assert!(
            s.contains(&format!("({} bytes)", size_of::<SceneInput>())),
            "{s}"
        );
        assert_eq!(
            Topic::from_type_name("vigil::SnapshotSummary"),
            Some(Topic::Snapshot)
        );
        assert_eq!(Topic::from_type_name("vigil::Nothing"), None);
    }
}
