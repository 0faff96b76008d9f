//! iceoryx2 round trip of every message type between real processes, and isolation of two
//! stacks under different prefixes.
//!
//! The child publisher is this same test binary re-executed with `--exact child_publisher`
//! and the prefix in `VIGIL_RT_PREFIX`; run without it, `child_publisher` does nothing.

use std::process::Command;
use std::time::Duration;

use vigil_interfaces::ipc::{Ipc, Message, Subscriber};
use vigil_interfaces::testing::patterned;
use vigil_interfaces::*;

const ENV_PREFIX: &str = "VIGIL_RT_PREFIX";
const ENV_SEED: &str = "VIGIL_RT_SEED";

fn header(seed: u8, topic: usize) -> Header {
    *patterned::<Header>(seed.wrapping_add(topic as u8 * 13))
}

/// Publishes one patterned sample of every message type on the prefix from the environment.
#[test]
fn child_publisher() {
    let Ok(prefix) = std::env::var(ENV_PREFIX) else {
        return;
    };
    let seed: u8 = std::env::var(ENV_SEED).unwrap().parse().unwrap();
    let ipc = Ipc::new(&prefix).unwrap();
    let node = ipc.node("rt_child").unwrap();
    // Each publisher is returned and kept: a subscriber loses what it has not read when the
    // publisher goes away.
    fn send<M: Message + bytemuck::Pod>(
        ipc: &Ipc,
        node: &iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
        seed: u8,
        topic: usize,
    ) -> Box<dyn std::any::Any> {
        let p = ipc.publisher::<M>(node).unwrap();
        let value = patterned::<M>(seed.wrapping_add(topic as u8));
        let receivers = p.publish(&header(seed, topic), |m| *m = *value).unwrap();
        assert_eq!(
            receivers,
            1,
            "{}: expected the test's subscriber to be connected",
            p.service()
        );
        Box::new(p)
    }
    let _publishers = [
        send::<SceneInput>(&ipc, &node, seed, 0),
        send::<SceneSnapshot>(&ipc, &node, seed, 1),
        send::<PlanRequest>(&ipc, &node, seed, 2),
        send::<Plan>(&ipc, &node, seed, 3),
        send::<SafetyVerdict>(&ipc, &node, seed, 4),
        send::<ActiveTrajectory>(&ipc, &node, seed, 5),
        send::<Heartbeat>(&ipc, &node, seed, 6),
        send::<FaultCommand>(&ipc, &node, seed, 7),
    ];
    // Stay alive until the test closes our stdin.
    let mut sink = String::new();
    let _ = std::io::Read::read_to_string(&mut std::io::stdin(), &mut sink);
}

struct Stack {
    scene: Subscriber<SceneInput>,
    snapshot: Subscriber<SceneSnapshot>,
    request: Subscriber<PlanRequest>,
    plan: Subscriber<Plan>,
    verdict: Subscriber<SafetyVerdict>,
    active: Subscriber<ActiveTrajectory>,
    heartbeat: Subscriber<Heartbeat>,
    fault: Subscriber<FaultCommand>,
}

impl Stack {
    fn new(ipc: &Ipc, node: &iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>) -> Self {
        ipc.create_all(node).unwrap();
        Self {
            scene: ipc.subscriber(node).unwrap(),
            snapshot: ipc.subscriber(node).unwrap(),
            request: ipc.subscriber(node).unwrap(),
            plan: ipc.subscriber(node).unwrap(),
            verdict: ipc.subscriber(node).unwrap(),
            active: ipc.subscriber(node).unwrap(),
            heartbeat: ipc.subscriber(node).unwrap(),
            fault: ipc.subscriber(node).unwrap(),
        }
    }

    /// Receives exactly one sample of every type and checks payload and header field for field.
    fn expect_all(&self, seed: u8) {
        fn one<M: Message + bytemuck::Pod + PartialEq>(s: &Subscriber<M>, seed: u8, topic: usize) {
            let sample = s
                .receive_timeout(Duration::from_secs(10))
                .unwrap()
                .unwrap_or_else(|| panic!("{}: no sample", s.service()));
            let want = patterned::<M>(seed.wrapping_add(topic as u8));
            assert!(
                *sample.payload() == *want,
                "{}: payload differs",
                s.service()
            );
            assert_eq!(
                bytemuck::bytes_of(sample.payload()),
                bytemuck::bytes_of(&*want),
                "{}",
                s.service()
            );
            assert_eq!(
                *sample.user_header(),
                header(seed, topic),
                "{}: header differs",
                s.service()
            );
            drop(sample);
            assert!(
                s.try_receive().unwrap().is_none(),
                "{}: more than one sample",
                s.service()
            );
        }
        one(&self.scene, seed, 0);
        one(&self.snapshot, seed, 1);
        one(&self.request, seed, 2);
        one(&self.plan, seed, 3);
        one(&self.verdict, seed, 4);
        one(&self.active, seed, 5);
        one(&self.heartbeat, seed, 6);
        one(&self.fault, seed, 7);
    }

    fn expect_none(&self) {
        assert!(self.scene.try_receive().unwrap().is_none());
        assert!(self.snapshot.try_receive().unwrap().is_none());
        assert!(self.request.try_receive().unwrap().is_none());
        assert!(self.plan.try_receive().unwrap().is_none());
        assert!(self.verdict.try_receive().unwrap().is_none());
        assert!(self.active.try_receive().unwrap().is_none());
        assert!(self.heartbeat.try_receive().unwrap().is_none());
        assert!(self.fault.try_receive().unwrap().is_none());
    }
}

/// Starts the child publisher; it lives until [`finish`] closes its stdin.
fn start_child(prefix: &str, seed: u8) -> std::process::Child {
    Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_publisher",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(ENV_PREFIX, prefix)
        .env(ENV_SEED, seed.to_string())
        .stdin(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

fn finish(mut child: std::process::Child) {
    drop(child.stdin.take());
    let status = child.wait().unwrap();
    assert!(status.success(), "child publisher failed: {status}");
}

#[test]
fn every_message_round_trips_and_prefixes_isolate() {
    let a = Ipc::new("rt_a").unwrap();
    let b = Ipc::new("rt_b").unwrap();
    let node_a = a.node("rt_test_a").unwrap();
    let node_b = b.node("rt_test_b").unwrap();
    let stack_a = Stack::new(&a, &node_a);
    let stack_b = Stack::new(&b, &node_b);

    let child = start_child("rt_a", 11);
    stack_a.expect_all(11);
    stack_b.expect_none();
    finish(child);

    let child = start_child("rt_b", 42);
    stack_b.expect_all(42);
    stack_a.expect_none();
    finish(child);
}
