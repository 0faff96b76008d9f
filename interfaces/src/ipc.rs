//! The iceoryx2 side of the wire contract: one place that knows every topic, its service name
//! (`"{prefix}/{topic}"`), its sizing, and how a stack is isolated from every other stack.
//!
//! Each topic is a publish-subscribe service carrying `M` with a [`Header`] user header, paired
//! with an event service of the same name: the publisher notifies after each send so a reader
//! can sleep in `timed_wait` instead of polling. Services are created by whoever comes first
//! with the final settings below (the supervisor creates them all before spawning workers, see
//! [`Ipc::create_all`]), so no opener ever asks for more than exists.

use core::fmt::Debug;
use core::time::Duration;
use std::time::Instant;

use bytemuck::Zeroable;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use thiserror::Error;

use crate::messages::*;

/// Environment variable that sets the IPC prefix (overrides the config file, not `--set`).
pub const PREFIX_ENV: &str = "VIGIL_IPC_PREFIX";
/// Longest accepted prefix: iceoryx2 puts it into socket paths limited to 108 bytes.
pub const MAX_PREFIX_LEN: usize = 40;

/// Errors of the IPC layer; each names the topic or prefix involved.
#[derive(Debug, Error)]
pub enum IpcError {
    #[error("ipc prefix {prefix:?} is invalid: {reason}")]
    BadPrefix {
        prefix: String,
        reason: &'static str,
    },
    #[error("creating iceoryx2 node {name:?}: {source:?}")]
    Node {
        name: String,
        source: iceoryx2::node::NodeCreationFailure,
    },
    #[error("opening service {service:?}: {detail}")]
    Service { service: String, detail: String },
    #[error("creating a port on {service:?}: {detail}")]
    Port { service: String, detail: String },
    #[error("sending on {service:?}: {detail}")]
    Send { service: String, detail: String },
    #[error("receiving on {service:?}: {detail}")]
    Receive { service: String, detail: String },
}

/// A message type of the contract: which topic it travels on and how that service is sized.
pub trait Message: ZeroCopySend + Zeroable + Copy + Debug + 'static {
    /// Topic name; the service is `"{prefix}/{TOPIC}"`.
    const TOPIC: &'static str;
    /// Samples a subscriber may hold unread before the oldest is dropped.
    const BUFFER: usize = 4;
    /// Publishers at once: a worker, its warm standby, a dead one not yet cleaned and the
    /// standby started in its place, with room for tools.
    const MAX_PUBLISHERS: usize = 6;
    /// Subscribers at once (the workers, their standbys, the dead not yet cleaned, tools).
    const MAX_SUBSCRIBERS: usize = 12;
}

impl Message for SceneInput {
    const TOPIC: &'static str = "scene_input";
}
impl Message for SceneSnapshot {
    const TOPIC: &'static str = "snapshot";
}
impl Message for PlanRequest {
    const TOPIC: &'static str = "plan_request";
    /// The supervisor alone asks for plans: no other process may publish requests.
    const MAX_PUBLISHERS: usize = 1;
}
impl Message for Plan {
    const TOPIC: &'static str = "plan";
}
impl Message for SafetyVerdict {
    const TOPIC: &'static str = "verdict";
}
impl Message for ActiveTrajectory {
    const TOPIC: &'static str = "active";
    /// The supervisor alone speaks to the controller: a second publisher (another stack on
    /// the same prefix, a stray tool) is refused by iceoryx2 itself.
    const MAX_PUBLISHERS: usize = 1;
}
impl Message for Heartbeat {
    const TOPIC: &'static str = "heartbeat";
    /// Seven processes beat every period (three of them standbys) and the supervisor reads
    /// them once a tick.
    const BUFFER: usize = 32;
    const MAX_PUBLISHERS: usize = 16;
}
impl Message for FaultCommand {
    const TOPIC: &'static str = "fault";
    const BUFFER: usize = 16;
}
impl Message for RecorderStatus {
    const TOPIC: &'static str = "recorder";
}

/// Subscriber samples borrowed at once: a worker may hold its current snapshot while `latest`
/// holds one and receives the next.
const BORROWED: usize = 4;

/// The handle on one stack's IPC world: its prefix and its isolated iceoryx2 config.
#[derive(Debug, Clone)]
pub struct Ipc {
    prefix: String,
    config: iceoryx2::config::Config,
}

impl Ipc {
    /// An isolated IPC world for `prefix`: service names `"{prefix}/{topic}"` and iceoryx2's
    /// `global.prefix` set from it, so stacks under different prefixes never see each other's
    /// nodes or services.
    pub fn new(prefix: &str) -> Result<Self, IpcError> {
        validate_prefix(prefix)?;
        let mut config = iceoryx2::config::Config::default();
        config.global.prefix =
            FileName::new(format!("vgl_{prefix}_").as_bytes()).map_err(|_| {
                IpcError::BadPrefix {
                    prefix: prefix.into(),
                    reason: "not usable as a file name",
                }
            })?;
        Ok(Self {
            prefix: prefix.to_string(),
            config,
        })
    }

    /// The prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The iceoryx2 config of this world.
    pub fn config(&self) -> &iceoryx2::config::Config {
        &self.config
    }

    /// Full service name of `M`'s topic.
    pub fn service_name<M: Message>(&self) -> String {
        format!("{}/{}", self.prefix, M::TOPIC)
    }

    /// A node in this world. iceoryx2's signal handling is disabled: vigil installs its own
    /// (`ctrlc`) and a library must not steal SIGINT/SIGTERM from the process.
    pub fn node(&self, name: &str) -> Result<Node<ipc::Service>, IpcError> {
        let node_name = NodeName::new(name).map_err(|_| IpcError::Node {
            name: name.into(),
            source: iceoryx2::node::NodeCreationFailure::InternalError,
        })?;
        NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|source| IpcError::Node {
                name: name.into(),
                source,
            })
    }

    fn names<M: Message>(&self) -> Result<(String, ServiceName), IpcError> {
        let s = self.service_name::<M>();
        let n = ServiceName::new(&s).map_err(|e| IpcError::Service {
            service: s.clone(),
            detail: format!("{e:?}"),
        })?;
        Ok((s, n))
    }

    fn pubsub<M: Message>(
        &self,
        node: &Node<ipc::Service>,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, M, Header>,
        IpcError,
    > {
        let (s, name) = self.names::<M>()?;
        node.service_builder(&name)
            .publish_subscribe::<M>()
            .user_header::<Header>()
            .max_publishers(M::MAX_PUBLISHERS)
            .max_subscribers(M::MAX_SUBSCRIBERS)
            .subscriber_max_buffer_size(M::BUFFER)
            .subscriber_max_borrowed_samples(BORROWED)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| IpcError::Service {
                service: s,
                detail: format!("{e:?}"),
            })
    }

    fn event<M: Message>(
        &self,
        node: &Node<ipc::Service>,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        let (s, name) = self.names::<M>()?;
        node.service_builder(&name)
            .event()
            .max_notifiers(M::MAX_PUBLISHERS + 4)
            .max_listeners(M::MAX_SUBSCRIBERS + 4)
            .open_or_create()
            .map_err(|e| IpcError::Service {
                service: s,
                detail: format!("{e:?}"),
            })
    }

    /// A publisher (with its wake-up notifier) on `M`'s topic.
    pub fn publisher<M: Message>(
        &self,
        node: &Node<ipc::Service>,
    ) -> Result<Publisher<M>, IpcError> {
        let service = self.service_name::<M>();
        let port = |detail: String| IpcError::Port {
            service: service.clone(),
            detail,
        };
        let publisher = self
            .pubsub::<M>(node)?
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| port(format!("{e:?}")))?;
        let notifier = self
            .event::<M>(node)?
            .notifier_builder()
            .create()
            .map_err(|e| port(format!("{e:?}")))?;
        let _ = publisher.update_connections();
        Ok(Publisher {
            publisher,
            notifier,
            service,
        })
    }

    /// A subscriber (with its wake-up listener) on `M`'s topic.
    pub fn subscriber<M: Message>(
        &self,
        node: &Node<ipc::Service>,
    ) -> Result<Subscriber<M>, IpcError> {
        let service = self.service_name::<M>();
        let port = |detail: String| IpcError::Port {
            service: service.clone(),
            detail,
        };
        let subscriber = self
            .pubsub::<M>(node)?
            .subscriber_builder()
            .create()
            .map_err(|e| port(format!("{e:?}")))?;
        let listener = self
            .event::<M>(node)?
            .listener_builder()
            .create()
            .map_err(|e| port(format!("{e:?}")))?;
        let _ = subscriber.update_connections();
        Ok(Subscriber {
            subscriber,
            listener,
            service,
        })
    }

    /// Create every service of the contract with its final settings. The supervisor calls this
    /// before spawning workers, so a worker that opens a service never meets a smaller one.
    pub fn create_all(&self, node: &Node<ipc::Service>) -> Result<(), IpcError> {
        self.pubsub::<SceneInput>(node)?;
        self.pubsub::<SceneSnapshot>(node)?;
        self.pubsub::<PlanRequest>(node)?;
        self.pubsub::<Plan>(node)?;
        self.pubsub::<SafetyVerdict>(node)?;
        self.pubsub::<ActiveTrajectory>(node)?;
        self.pubsub::<Heartbeat>(node)?;
        self.pubsub::<FaultCommand>(node)?;
        self.pubsub::<RecorderStatus>(node)?;
        self.event::<SceneInput>(node)?;
        self.event::<SceneSnapshot>(node)?;
        self.event::<PlanRequest>(node)?;
        self.event::<Plan>(node)?;
        self.event::<SafetyVerdict>(node)?;
        self.event::<ActiveTrajectory>(node)?;
        self.event::<Heartbeat>(node)?;
        self.event::<FaultCommand>(node)?;
        self.event::<RecorderStatus>(node)?;
        Ok(())
    }
}

/// Checks a prefix: non-empty, short, `[A-Za-z0-9_-]` only.
pub fn validate_prefix(prefix: &str) -> Result<(), IpcError> {
    let bad = |reason| {
        Err(IpcError::BadPrefix {
            prefix: prefix.into(),
            reason,
        })
    };
    if prefix.is_empty() {
        return bad("empty");
    }
    if prefix.len() > MAX_PREFIX_LEN {
        return bad("longer than 40 characters (iceoryx2 socket paths are limited to 108 bytes)");
    }
    if !prefix
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        return bad("only letters, digits, '_' and '-' are allowed");
    }
    Ok(())
}

/// Publishes `M` with a [`Header`] and wakes the readers.
pub struct Publisher<M: Message> {
    publisher: IoxPublisher<ipc::Service, M, Header>,
    notifier: Notifier<ipc::Service>,
    service: String,
}

impl<M: Message> Publisher<M> {
    /// Loan a sample in shared memory, zeroed, with `header` as its user header. Fill it in
    /// place and hand it to [`Publisher::send`]: nothing of the payload is built on the stack.
    pub fn loan(&self, header: &Header) -> Result<SampleMut<ipc::Service, M, Header>, IpcError> {
        let mut sample = self.publisher.loan_uninit().map_err(|e| IpcError::Send {
            service: self.service.clone(),
            detail: format!("loan: {e:?}"),
        })?;
        *sample.user_header_mut() = *header;
        // SAFETY: `M: Zeroable`, so the all-zero bit pattern is a valid `M`.
        unsafe {
            sample.payload_mut().as_mut_ptr().write_bytes(0, 1);
            Ok(sample.assume_init())
        }
    }

    /// Send a loaned sample and notify the readers. Returns the number of receivers.
    pub fn send(&self, sample: SampleMut<ipc::Service, M, Header>) -> Result<usize, IpcError> {
        let n = sample.send().map_err(|e| IpcError::Send {
            service: self.service.clone(),
            detail: format!("{e:?}"),
        })?;
        let _ = self.notifier.notify();
        Ok(n)
    }

    /// Loan, fill with `fill`, send.
    pub fn publish(&self, header: &Header, fill: impl FnOnce(&mut M)) -> Result<usize, IpcError> {
        let mut sample = self.loan(header)?;
        fill(sample.payload_mut());
        self.send(sample)
    }

    /// Send a copy of `value` (for small messages and tests).
    pub fn publish_copy(&self, header: &Header, value: &M) -> Result<usize, IpcError> {
        self.publish(header, |m| *m = *value)
    }

    /// Refresh connections to subscribers that appeared since the last send.
    pub fn update_connections(&self) {
        let _ = self.publisher.update_connections();
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }
}

/// One wait of [`Subscriber::receive_until`] with `remaining` left: at most 50 ms, and never
/// under a microsecond — iceoryx2 0.10's socket listener turns the wait into `SO_RCVTIMEO`
/// with whole microseconds, and a timeout of 0 there blocks until a notification comes (a
/// supervisor waited minutes for a dead planner's plan when its deadline was 0.4 µs away).
fn wait_slice(remaining: Duration) -> Duration {
    remaining
        .min(Duration::from_millis(50))
        .max(Duration::from_micros(1))
}

/// Receives `M` in place from shared memory, sleeping on the topic's event service.
pub struct Subscriber<M: Message> {
    subscriber: IoxSubscriber<ipc::Service, M, Header>,
    listener: Listener<ipc::Service>,
    service: String,
}

/// A received sample: payload and header are read in place from shared memory.
pub type Received<M> = Sample<ipc::Service, M, Header>;

/// The pid of the process whose publisher sent `s`, as iceoryx2 records it in the publisher's
/// id (in the pid namespace of `/proc`; see [`proc_pid`]). The supervisor accepts verdicts,
/// plans, snapshots and heartbeats only from the processes it spawned.
///
/// This keeps out a stray tool or a second stack that publishes through iceoryx2; it is not a
/// defence against a hostile process of the same user, which can write the shared memory (or
/// ptrace us) directly — that needs separate users.
pub fn publisher_pid<M: Message>(s: &Received<M>) -> u32 {
    use iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
    UniqueSystemId::from(s.header().publisher_id().value())
        .pid()
        .value() as u32
}

/// The pid of process `pid` (of this pid namespace) as iceoryx2 records it in the ids of the
/// ports that process creates: the first `NSpid` entry of `/proc/PID/status`, which differs
/// from `pid` only inside a container whose `/proc` is the host's. `None` when the process is
/// gone.
pub fn proc_pid(pid: u32) -> Option<u32> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let first = status
        .lines()
        .find_map(|l| l.strip_prefix("NSpid:"))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|p| p.parse().ok());
    Some(first.unwrap_or(pid))
}

/// [`proc_pid`], or `pid` itself when `/proc` does not say (the process is gone already).
pub fn port_pid(pid: u32) -> u32 {
    proc_pid(pid).unwrap_or(pid)
}

impl<M: Message> Subscriber<M> {
    /// The next sample, if any, without waiting.
    pub fn try_receive(&self) -> Result<Option<Received<M>>, IpcError> {
        self.subscriber.receive().map_err(|e| IpcError::Receive {
            service: self.service.clone(),
            detail: format!("{e:?}"),
        })
    }

    /// The next sample, waiting until `deadline` at the latest.
    pub fn receive_until(&self, deadline: Instant) -> Result<Option<Received<M>>, IpcError> {
        self.receive_until_or(deadline, || false)
    }

    /// [`Subscriber::receive_until`] that also gives up (`Ok(None)`) once `stop()` holds,
    /// checked before each wait and after each wake-up: a signal handler that sets what `stop`
    /// reads interrupts the wait, so the caller hears of it at once, not at the deadline.
    pub fn receive_until_or(
        &self,
        deadline: Instant,
        stop: impl Fn() -> bool,
    ) -> Result<Option<Received<M>>, IpcError> {
        loop {
            if let Some(s) = self.try_receive()? {
                return Ok(Some(s));
            }
            let now = Instant::now();
            if now >= deadline || stop() {
                return Ok(None);
            }
            self.wait_once(deadline - now);
        }
    }

    /// Sleep until a notification or for [`wait_slice`] of `remaining`.
    fn wait_once(&self, remaining: Duration) {
        // An interrupted wait (a signal such as SIGCHLD) is spurious: the caller checks again.
        let _ = self.listener.timed_wait(|_| {}, wait_slice(remaining));
    }

    /// The next sample, waiting at most `timeout`.
    pub fn receive_timeout(&self, timeout: Duration) -> Result<Option<Received<M>>, IpcError> {
        self.receive_until(Instant::now() + timeout)
    }

    /// The newest sample, discarding older ones, without waiting.
    pub fn latest(&self) -> Result<Option<Received<M>>, IpcError> {
        let mut last = None;
        while let Some(s) = self.try_receive()? {
            last = Some(s);
        }
        let _ = self.listener.try_wait(|_| {});
        Ok(last)
    }

    /// Drop pending wake-ups (after draining samples with `try_receive`).
    pub fn clear_events(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    /// Refresh connections to publishers that appeared since the last receive.
    pub fn update_connections(&self) {
        let _ = self.subscriber.update_connections();
    }

    /// The wake-up listener, to attach to an iceoryx2 `WaitSet` that sleeps on several topics.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_names_the_process_that_published_it() {
        let ipc = Ipc::new(&format!("t_pid{}", std::process::id())).unwrap();
        let node = ipc.node("t_pid").unwrap();
        let publisher = ipc.publisher::<Heartbeat>(&node).unwrap();
        let subscriber = ipc.subscriber::<Heartbeat>(&node).unwrap();
        publisher.update_connections();
        publisher
            .publish(&Header::default(), |h| h.pid = 1)
            .unwrap();
        let s = subscriber
            .receive_timeout(Duration::from_secs(2))
            .unwrap()
            .expect("the heartbeat");
        let me = proc_pid(std::process::id()).unwrap();
        assert_eq!(publisher_pid(&s), me);
        // Not what the payload claims.
        assert_ne!(publisher_pid(&s), s.payload().pid);
    }

    #[test]
    fn a_wait_with_under_a_microsecond_left_returns() {
        // A timeout that rounds to 0 µs must not become iceoryx2's "wait forever".
        let prefix = format!("t_wait{}", std::process::id());
        let (tx, rx) = std::sync::mpsc::channel();
        let waiter = std::thread::spawn(move || {
            let ipc = Ipc::new(&prefix).unwrap();
            let node = ipc.node("t_wait").unwrap();
            let subscriber = ipc.subscriber::<Heartbeat>(&node).unwrap();
            for ns in [0, 1, 400, 999] {
                subscriber.wait_once(Duration::from_nanos(ns));
            }
            let _ = tx.send(());
        });
        assert!(
            rx.recv_timeout(Duration::from_secs(10)).is_ok(),
            "a wait of under 1 µs blocked"
        );
        // Its node and ports dropped before the test process exits: otherwise their shared
        // memory files stay behind in /dev/shm.
        waiter.join().unwrap();
    }

    #[test]
    fn a_process_that_is_gone_has_no_pid() {
        let mut c = std::process::Command::new("true").spawn().unwrap();
        let pid = c.id();
        c.wait().unwrap();
        assert_eq!(proc_pid(pid), None);
    }
}
