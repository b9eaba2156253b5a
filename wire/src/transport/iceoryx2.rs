//! Same-host "mailbox" transport over iceoryx2 (shared memory, zero copy between processes).
//!
//! Every process of a fleet owns one inbox, identified by an endpoint name (`"world"`,
//! `"robot-3"`, `"orchestrator"`, ...) inside a fleet prefix (unique per fleet run). Anyone can
//! send a byte payload to any endpoint's inbox.
//!
//! # Services
//!
//! Per endpoint there are two iceoryx2 services:
//!
//! * `{fleet}/inbox/{endpoint}`: publish-subscribe with a dynamic `[u8]` payload. The owner of the
//!   inbox holds the (only) subscriber, every sender holds one publisher. Safe overflow is
//!   disabled, so a full subscriber buffer never silently overwrites old messages.
//! * `{fleet}/wake/{endpoint}`: event service. Senders notify it after publishing so the owner's
//!   IO thread wakes up immediately instead of at the end of its (short) timed wait.
//!
//! # Threading
//!
//! iceoryx2 ports of `ipc::Service` are neither `Send` nor `Sync`, so the node and all ports of a
//! mailbox live inside one dedicated std thread. The public [`Iceoryx2Mailbox`] talks to it
//! through channels: an outbound `std::sync::mpsc` queue of commands and an inbound
//! `tokio::sync::mpsc` unbounded channel of received payloads.
//!
//! # Delivery guarantees
//!
//! * Per sender/receiver pair messages arrive in send order.
//! * A full receiver buffer does not lose messages: the publisher is configured to fail instead of
//!   discarding (`BackpressureAction::DiscardDataAndFail`), the IO thread keeps the message queued
//!   and retries on its next loop iteration (it keeps draining its own inbox in the meantime, so
//!   two mailboxes sending to each other can never deadlock). After [`GIVE_UP_AFTER`] without
//!   progress (e.g. the receiver was SIGKILLed and its subscriber still exists), the queued
//!   messages for that endpoint are dropped with a warning and dead nodes are cleaned up.
//! * Because a retry may re-deliver to other (e.g. stale) subscribers of the same inbox, every
//!   message carries a small header (sender id, sequence number) and the receiver drops
//!   duplicates.
//! * Messages sent to an endpoint that has no inbox (never opened, or the process died and was
//!   cleaned up) are lost silently; iceoryx2 history is deliberately not used, so a restarted
//!   endpoint never receives messages meant for its previous incarnation.

use std::collections::{HashMap, HashSet, VecDeque};
use std::hash::{BuildHasher, Hasher};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc as std_mpsc;
use std::sync::{Arc, Mutex, Once};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ::iceoryx2::config::Config;
use ::iceoryx2::node::{Node, NodeBuilder, NodeState};
use ::iceoryx2::port::listener::Listener;
use ::iceoryx2::port::notifier::Notifier;
use ::iceoryx2::port::publisher::Publisher;
use ::iceoryx2::port::subscriber::Subscriber;
use ::iceoryx2::port::{BackpressureAction, BackpressureInfo, SendError};
use ::iceoryx2::prelude::{
    ipc, AllocationStrategy, CallbackProgression, LogLevel, NodeName, PortFactory as _, ServiceName, SignalHandlingMode, WaitSetBuilder,
};
use ::iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use ::iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use ::iceoryx2::waitset::WaitSet;
use tokio::sync::mpsc as tokio_mpsc;

/// Extra publishers/notifiers/nodes per service on top of `max_processes` (restarted processes
/// whose dead predecessors are not yet cleaned up, tools, tests).
const MARGIN: usize = 4;
/// Subscribers / listeners per inbox: the owner plus one stale or restarting predecessor.
const MAX_RECEIVERS: usize = 2;
/// Timed wait on the own wake event when nothing is pending. It also bounds the latency of
/// outbound messages, which are only picked up between waits.
const IDLE_WAIT: Duration = Duration::from_millis(2);
/// Timed wait on the own wake event while outbound messages wait for a full receiver.
const BUSY_WAIT: Duration = Duration::from_millis(1);
/// How long the IO thread keeps its publishers alive after the last delivery when the mailbox
/// is dropped. A sample is only readable while its publisher exists *or* after the subscriber
/// has connected to it; receivers connect on their next poll (woken by the notification), so a
/// short linger makes "send, then drop the mailbox" reliable.
const LINGER: Duration = Duration::from_millis(50);
/// How long a message may wait for a full (or dead) receiver before it is dropped.
pub const GIVE_UP_AFTER: Duration = Duration::from_secs(1);
/// How long `Drop` lets the IO thread flush messages that are still queued.
const FINAL_FLUSH: Duration = Duration::from_millis(250);
/// How long `open` waits for the IO thread to set up its node and services.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(10);
/// How long `send` waits for the IO thread to open the publisher for a new endpoint.
const OPEN_TARGET_TIMEOUT: Duration = Duration::from_secs(5);
/// Attempts to create the node / inbox (with dead-node cleanup in between).
const OPEN_ATTEMPTS: usize = 3;
/// Minimum interval between repeated warnings of the same kind.
const WARN_INTERVAL: Duration = Duration::from_secs(1);
/// Frame header: sender id (u64 LE) + sequence number (u64 LE).
const HEADER_LEN: usize = 16;

/// Sizing for every service of a fleet; all processes of one fleet must use the same values.
#[derive(Debug, Clone, Copy)]
pub struct Iceoryx2Sizing {
    /// Processes in the fleet (robots + world + orchestrator); size publishers/nodes for this plus a margin.
    pub max_processes: usize,
    /// Largest payload in bytes (a full-map message; e.g. 64 KiB). Payload is a dynamic u8 slice.
    pub max_payload_bytes: usize,
    /// Messages a subscriber buffers before it is read (at least max_processes, so N simultaneous acknowledgements fit).
    pub subscriber_buffer: usize,
}

impl Iceoryx2Sizing {
    /// The sizing every process of a fleet derives from the same two numbers: the processes in
    /// the fleet and the largest message in bytes. The orchestrator and every process it starts
    /// call this with the same arguments, so their services agree.
    pub fn for_fleet(fleet_processes: usize, max_message_bytes: usize) -> Self {
        Iceoryx2Sizing {
            max_processes: fleet_processes,
            max_payload_bytes: max_message_bytes,
            // Every other process may answer at once (beacon acknowledgements), with room to spare.
            subscriber_buffer: (fleet_processes * 4).max(64),
        }
    }

    fn max_processes(&self) -> usize {
        self.max_processes.max(1)
    }
    fn max_ports(&self) -> usize {
        self.max_processes() + MARGIN
    }
    fn max_nodes(&self) -> usize {
        // senders + the owner + stale predecessors
        self.max_processes() + MARGIN + MAX_RECEIVERS
    }
    fn subscriber_buffer(&self) -> usize {
        self.subscriber_buffer.max(self.max_processes()).max(1)
    }
    fn max_slice_len(&self) -> usize {
        self.max_payload_bytes.max(1) + HEADER_LEN
    }
}

/// Errors of the iceoryx2 mailbox transport.
#[derive(Debug, thiserror::Error)]
pub enum Iceoryx2Error {
    /// The iceoryx2 node could not be created.
    #[error("iceoryx2 node creation failed: {reason}")]
    NodeCreation {
        /// What iceoryx2 reported.
        reason: String,
    },
    /// A fleet, endpoint or derived service name is not acceptable to iceoryx2.
    #[error("invalid iceoryx2 name {name:?}: {reason}")]
    InvalidName {
        /// The offending name.
        name: String,
        /// Why it was rejected.
        reason: String,
    },
    /// A service could not be opened or created.
    #[error("iceoryx2 service {service:?} open/create failed: {reason}")]
    Service {
        /// The full service name.
        service: String,
        /// What iceoryx2 reported.
        reason: String,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("iceoryx2 {port} creation on service {service:?} failed: {reason}")]
    Port {
        /// Kind of port.
        port: &'static str,
        /// The full service name.
        service: String,
        /// What iceoryx2 reported.
        reason: String,
    },
    /// Sending to an endpoint failed.
    #[error("send to endpoint {endpoint:?} failed: {reason}")]
    SendFailed {
        /// The destination endpoint.
        endpoint: String,
        /// Why it failed.
        reason: String,
    },
    /// The payload exceeds `Iceoryx2Sizing::max_payload_bytes`.
    #[error("payload too large: {size} bytes exceeds the limit of {limit} bytes")]
    PayloadTooLarge {
        /// Size of the rejected payload.
        size: usize,
        /// Configured limit.
        limit: usize,
    },
    /// Listing or cleaning up dead nodes failed.
    #[error("iceoryx2 dead node cleanup failed: {reason}")]
    Cleanup {
        /// What iceoryx2 reported.
        reason: String,
    },
    /// The mailbox IO thread could not be started or did not start in time.
    #[error("mailbox io thread failed to start: {reason}")]
    Startup {
        /// Why it failed.
        reason: String,
    },
    /// The mailbox IO thread has stopped.
    #[error("mailbox closed")]
    Closed,
}

/// iceoryx2 logs to the console (stderr) at `info` level by default. Set its level to `error`
/// (unless `IOX2_LOG_LEVEL` is set, e.g. `IOX2_LOG_LEVEL=warn`) once per process, before
/// iceoryx2 loads its global config.
fn init_iceoryx2_logging() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        if std::env::var_os("IOX2_LOG_LEVEL").is_some() {
            ::iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Warn);
            let _ = Config::global_config();
        } else {
            // iceoryx2 warnings dump whole Debug structs (several KiB per line) and fire for
            // routine events here, e.g. "Detected dead node ... Trying to cleanup stale
            // resources" after every SIGKILLed robot, or "No config file was loaded" in every
            // process. This module reports problems itself through `tracing`.
            ::iceoryx2::prelude::set_log_level(LogLevel::Error);
            let _ = Config::global_config();
        }
    });
}

fn service_name(name: &str) -> Result<ServiceName, Iceoryx2Error> {
    ServiceName::new(name).map_err(|e| Iceoryx2Error::InvalidName { name: name.to_owned(), reason: format!("{e:?}") })
}

fn check_component(kind: &str, value: &str) -> Result<(), Iceoryx2Error> {
    if value.is_empty() {
        return Err(Iceoryx2Error::InvalidName { name: value.to_owned(), reason: format!("{kind} must not be empty") });
    }
    Ok(())
}

fn inbox_service(fleet: &str, endpoint: &str) -> String {
    format!("{fleet}/inbox/{endpoint}")
}

fn wake_service(fleet: &str, endpoint: &str) -> String {
    format!("{fleet}/wake/{endpoint}")
}

/// A random id for one mailbox instance (used to de-duplicate re-delivered messages).
fn new_sender_id() -> u64 {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut hasher = std::collections::hash_map::RandomState::new().build_hasher();
    hasher.write_u32(std::process::id());
    hasher.write_u64(COUNTER.fetch_add(1, Ordering::Relaxed));
    if let Ok(since_epoch) = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH) {
        hasher.write_u128(since_epoch.as_nanos());
    }
    hasher.finish()
}

/// Removes the iceoryx2 resources left by dead processes (nodes whose process died, e.g. by SIGKILL), using iceoryx2's own
/// dead-node listing and stale-resource removal (Node::list + DeadNodeView::try_remove_stale_resources); never deletes /dev/shm files by hand.
/// Returns how many dead nodes were cleaned.
pub fn cleanup_dead_nodes() -> Result<usize, Iceoryx2Error> {
    init_iceoryx2_logging();
    let mut cleaned = 0usize;
    let mut dead = 0usize;
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            dead += 1;
            match view.try_remove_stale_resources() {
                Ok(()) => cleaned += 1,
                Err(e) => {
                    // Another process/thread cleaning the same node concurrently is expected.
                    tracing::debug!(error = ?e, "iceoryx2: could not remove stale resources of a dead node");
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| Iceoryx2Error::Cleanup { reason: format!("{e:?}") })?;
    if cleaned > 0 {
        tracing::info!(cleaned, dead, "iceoryx2: removed stale resources of dead nodes");
    }
    Ok(cleaned)
}

/// Commands from the public side to the IO thread.
enum Command {
    /// Open publisher + notifier for an endpoint (first use); reply with the outcome.
    Open { to: String, reply: std_mpsc::SyncSender<Result<(), Iceoryx2Error>> },
    /// Queue a payload for an endpoint.
    Send { to: String, payload: Vec<u8> },
}

/// One endpoint's inbox (receiving side) plus an IO thread that also sends to other inboxes.
pub struct Iceoryx2Mailbox {
    fleet: String,
    endpoint: String,
    sizing: Iceoryx2Sizing,
    commands: std_mpsc::Sender<Command>,
    inbound: tokio_mpsc::UnboundedReceiver<Vec<u8>>,
    /// Endpoints the IO thread has a publisher for (so `send` does not need a round trip).
    known_targets: Mutex<HashSet<String>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Iceoryx2Mailbox {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Iceoryx2Mailbox")
            .field("fleet", &self.fleet)
            .field("endpoint", &self.endpoint)
            .field("sizing", &self.sizing)
            .field("running", &self.thread.as_ref().is_some_and(|t| !t.is_finished()))
            .finish()
    }
}

// The mailbox must be movable into tokio tasks.
const _: fn() = || {
    fn assert_send<T: Send>() {}
    assert_send::<Iceoryx2Mailbox>();
};

impl Iceoryx2Mailbox {
    /// Opens this endpoint's inbox (creating the services if needed) and starts its IO thread.
    pub fn open(fleet: &str, endpoint: &str, sizing: Iceoryx2Sizing) -> Result<Self, Iceoryx2Error> {
        init_iceoryx2_logging();
        check_component("fleet", fleet)?;
        check_component("endpoint", endpoint)?;
        service_name(&inbox_service(fleet, endpoint))?;
        service_name(&wake_service(fleet, endpoint))?;

        let (commands_tx, commands_rx) = std_mpsc::channel::<Command>();
        let (inbound_tx, inbound_rx) = tokio_mpsc::unbounded_channel::<Vec<u8>>();
        let (ready_tx, ready_rx) = std_mpsc::sync_channel::<Result<(), Iceoryx2Error>>(1);
        let stop = Arc::new(AtomicBool::new(false));

        let thread = {
            let fleet = fleet.to_owned();
            let endpoint = endpoint.to_owned();
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name(format!("iox2-{endpoint}"))
                .spawn(move || {
                    let (io, listener) = match Io::open(&fleet, &endpoint, sizing) {
                        Ok(v) => v,
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                            return;
                        }
                    };
                    if ready_tx.send(Ok(())).is_err() {
                        // `open` gave up waiting; nobody will ever use this mailbox.
                        return;
                    }
                    io.run(&listener, commands_rx, inbound_tx, &stop);
                })
                .map_err(|e| Iceoryx2Error::Startup { reason: e.to_string() })?
        };

        match ready_rx.recv_timeout(STARTUP_TIMEOUT) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(e) => {
                // Do not join: the thread may be stuck inside iceoryx2; it exits on its own
                // once it notices the stop flag (or its result cannot be delivered).
                stop.store(true, Ordering::Relaxed);
                return Err(Iceoryx2Error::Startup { reason: format!("io thread did not report readiness: {e}") });
            }
        }
        tracing::debug!(fleet, endpoint, "iceoryx2 mailbox opened");

        Ok(Self {
            fleet: fleet.to_owned(),
            endpoint: endpoint.to_owned(),
            sizing,
            commands: commands_tx,
            inbound: inbound_rx,
            known_targets: Mutex::new(HashSet::new()),
            stop,
            thread: Some(thread),
        })
    }

    /// The fleet prefix this mailbox belongs to.
    pub fn fleet(&self) -> &str {
        &self.fleet
    }

    /// This mailbox's endpoint name.
    pub fn endpoint(&self) -> &str {
        &self.endpoint
    }

    /// Queues `payload` for `to`'s inbox (opening a publisher for it on first use). Does not block on the receiver.
    /// Sending to an endpoint whose process has died or never existed must not hang or panic; it may succeed silently (the message is lost) or return an error.
    ///
    /// The first send to an endpoint waits (bounded) for the IO thread to open the endpoint's
    /// services; later sends only enqueue.
    pub fn send(&self, to: &str, payload: Vec<u8>) -> Result<(), Iceoryx2Error> {
        let limit = self.sizing.max_payload_bytes.max(1);
        if payload.len() > limit {
            return Err(Iceoryx2Error::PayloadTooLarge { size: payload.len(), limit });
        }
        let known = {
            let targets = self.known_targets.lock().unwrap_or_else(|p| p.into_inner());
            targets.contains(to)
        };
        if !known {
            self.open_target(to)?;
        }
        self.commands.send(Command::Send { to: to.to_owned(), payload }).map_err(|_| Iceoryx2Error::Closed)
    }

    fn open_target(&self, to: &str) -> Result<(), Iceoryx2Error> {
        check_component("endpoint", to)?;
        service_name(&inbox_service(&self.fleet, to))?;
        service_name(&wake_service(&self.fleet, to))?;
        let (reply_tx, reply_rx) = std_mpsc::sync_channel(1);
        self.commands.send(Command::Open { to: to.to_owned(), reply: reply_tx }).map_err(|_| Iceoryx2Error::Closed)?;
        match reply_rx.recv_timeout(OPEN_TARGET_TIMEOUT) {
            Ok(Ok(())) => {
                let mut targets = self.known_targets.lock().unwrap_or_else(|p| p.into_inner());
                targets.insert(to.to_owned());
                Ok(())
            }
            Ok(Err(e)) => Err(e),
            Err(std_mpsc::RecvTimeoutError::Disconnected) => Err(Iceoryx2Error::Closed),
            Err(std_mpsc::RecvTimeoutError::Timeout) => Err(Iceoryx2Error::SendFailed {
                endpoint: to.to_owned(),
                reason: format!("opening the endpoint took longer than {OPEN_TARGET_TIMEOUT:?}"),
            }),
        }
    }

    /// The next payload delivered to this inbox, from any sender; None once the IO thread has stopped.
    ///
    /// Cancel safe (usable in `tokio::select!`): no message is lost if the future is dropped.
    pub async fn recv(&mut self) -> Option<Vec<u8>> {
        self.inbound.recv().await
    }

    /// A payload already delivered to this inbox, without waiting.
    pub fn try_recv(&mut self) -> Option<Vec<u8>> {
        self.inbound.try_recv().ok()
    }
}

impl Drop for Iceoryx2Mailbox {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() {
                tracing::warn!(endpoint = %self.endpoint, "iceoryx2 mailbox io thread panicked");
            }
        }
        tracing::debug!(fleet = %self.fleet, endpoint = %self.endpoint, "iceoryx2 mailbox closed");
    }
}

/// Rate limiter for repeated warnings.
#[derive(Default)]
struct Throttle(Option<Instant>);

impl Throttle {
    fn ready(&mut self) -> bool {
        let now = Instant::now();
        match self.0 {
            Some(last) if now.duration_since(last) < WARN_INTERVAL => false,
            _ => {
                self.0 = Some(now);
                true
            }
        }
    }
}

/// Sending side towards one endpoint, owned by the IO thread.
struct Target {
    publisher: Publisher<ipc::Service, [u8], ()>,
    notifier: Notifier<ipc::Service>,
    inbox: PubSubFactory<ipc::Service, [u8], ()>,
    _wake: EventFactory<ipc::Service>,
    /// Framed messages not yet delivered, oldest first.
    pending: VecDeque<Vec<u8>>,
    next_seq: u64,
    /// When the front message first failed to be delivered.
    stalled_since: Option<Instant>,
    warn: Throttle,
}

/// Everything iceoryx2 of one mailbox; lives on the IO thread only.
/// Field order matters: ports are dropped before the services and the node.
struct Io {
    fleet: String,
    endpoint: String,
    sizing: Iceoryx2Sizing,
    sender_id: u64,
    targets: HashMap<String, Target>,
    subscriber: Subscriber<ipc::Service, [u8], ()>,
    _inbox: PubSubFactory<ipc::Service, [u8], ()>,
    _wake: EventFactory<ipc::Service>,
    /// Highest sequence number seen per sender id (duplicate suppression).
    last_seq: HashMap<u64, u64>,
    receive_warn: Throttle,
    wait_warn: Throttle,
    /// Last time a message was handed to at least one receiver.
    last_delivery: Option<Instant>,
    node: Node<ipc::Service>,
}

fn create_node(endpoint: &str) -> Result<Node<ipc::Service>, Iceoryx2Error> {
    let mut builder = NodeBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled);
    let short: String = endpoint.chars().take(100).collect();
    if let Ok(name) = NodeName::new(&short) {
        builder = builder.name(&name);
    }
    builder.create::<ipc::Service>().map_err(|e| Iceoryx2Error::NodeCreation { reason: format!("{e:?}") })
}

fn open_inbox_service(
    node: &Node<ipc::Service>,
    name: &str,
    sizing: &Iceoryx2Sizing,
) -> Result<PubSubFactory<ipc::Service, [u8], ()>, Iceoryx2Error> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<[u8]>()
        .enable_safe_overflow(false)
        .history_size(0)
        .subscriber_max_buffer_size(sizing.subscriber_buffer())
        .subscriber_max_borrowed_samples(2)
        .max_publishers(sizing.max_ports())
        .max_subscribers(MAX_RECEIVERS)
        .max_nodes(sizing.max_nodes())
        .open_or_create()
        .map_err(|e| Iceoryx2Error::Service { service: name.to_owned(), reason: format!("{e:?}") })
}

fn open_wake_service(node: &Node<ipc::Service>, name: &str, sizing: &Iceoryx2Sizing) -> Result<EventFactory<ipc::Service>, Iceoryx2Error> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(sizing.max_ports())
        .max_listeners(MAX_RECEIVERS)
        .max_nodes(sizing.max_nodes())
        .open_or_create()
        .map_err(|e| Iceoryx2Error::Service { service: name.to_owned(), reason: format!("{e:?}") })
}

/// Runs `f` up to `OPEN_ATTEMPTS` times, cleaning up dead nodes (whose stale ports may occupy
/// the service's slots) between attempts.
fn with_cleanup_retry<T>(what: &str, mut f: impl FnMut() -> Result<T, Iceoryx2Error>) -> Result<T, Iceoryx2Error> {
    let mut attempt = 1;
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) if attempt < OPEN_ATTEMPTS => {
                tracing::debug!(what, attempt, error = %e, "iceoryx2: open failed, cleaning dead nodes and retrying");
                if let Err(ce) = cleanup_dead_nodes() {
                    tracing::debug!(error = %ce, "iceoryx2: dead node cleanup failed");
                }
                std::thread::sleep(Duration::from_millis(20 * attempt as u64));
                attempt += 1;
            }
            Err(e) => return Err(e),
        }
    }
}

impl Io {
    /// Creates the node, the own inbox (subscriber) and wake event (listener, returned separately
    /// because the wait set in [`Io::run`] borrows it).
    fn open(fleet: &str, endpoint: &str, sizing: Iceoryx2Sizing) -> Result<(Self, Listener<ipc::Service>), Iceoryx2Error> {
        // iceoryx2 also cleans dead nodes on node creation by default, but that can be turned off
        // by a config file; stale inboxes of a SIGKILLed predecessor must not block us.
        if let Err(e) = cleanup_dead_nodes() {
            tracing::debug!(error = %e, "iceoryx2: dead node cleanup before open failed");
        }
        let node = with_cleanup_retry("node", || create_node(endpoint))?;

        let inbox_name = inbox_service(fleet, endpoint);
        let wake_name = wake_service(fleet, endpoint);
        let (inbox, subscriber) = with_cleanup_retry(&inbox_name, || {
            let inbox = open_inbox_service(&node, &inbox_name, &sizing)?;
            let subscriber = inbox
                .subscriber_builder()
                .buffer_size(sizing.subscriber_buffer())
                .create()
                .map_err(|e| Iceoryx2Error::Port { port: "subscriber", service: inbox_name.clone(), reason: format!("{e:?}") })?;
            Ok((inbox, subscriber))
        })?;
        let subscribers = inbox.dynamic_config().number_of_subscribers();
        if subscribers > 1 {
            tracing::warn!(
                service = %inbox_name,
                subscribers,
                "iceoryx2: inbox already has another subscriber (endpoint opened twice, or a dead predecessor not yet cleaned up)"
            );
        }
        let (wake, listener) = with_cleanup_retry(&wake_name, || {
            let wake = open_wake_service(&node, &wake_name, &sizing)?;
            let listener = wake.listener_builder().create().map_err(|e| Iceoryx2Error::Port {
                port: "listener",
                service: wake_name.clone(),
                reason: format!("{e:?}"),
            })?;
            Ok((wake, listener))
        })?;

        let io = Self {
            fleet: fleet.to_owned(),
            endpoint: endpoint.to_owned(),
            sizing,
            sender_id: new_sender_id(),
            targets: HashMap::new(),
            subscriber,
            _inbox: inbox,
            _wake: wake,
            last_seq: HashMap::new(),
            receive_warn: Throttle::default(),
            wait_warn: Throttle::default(),
            last_delivery: None,
            node,
        };
        Ok((io, listener))
    }

    fn open_target(&self, to: &str) -> Result<Target, Iceoryx2Error> {
        let inbox_name = inbox_service(&self.fleet, to);
        let wake_name = wake_service(&self.fleet, to);
        let sizing = self.sizing;
        let (inbox, publisher) = with_cleanup_retry(&inbox_name, || {
            let inbox = open_inbox_service(&self.node, &inbox_name, &sizing)?;
            let publisher = inbox
                .publisher_builder()
                .initial_max_slice_len(sizing.max_slice_len())
                .allocation_strategy(AllocationStrategy::Static)
                .max_loaned_samples(1)
                // Never block the IO thread on a full receiver: fail right away, the message
                // stays queued and is retried on the next loop iteration.
                .set_backpressure_handler(|_: &BackpressureInfo| BackpressureAction::DiscardDataAndFail)
                .create()
                .map_err(|e| Iceoryx2Error::Port { port: "publisher", service: inbox_name.clone(), reason: format!("{e:?}") })?;
            Ok((inbox, publisher))
        })?;
        let (wake, notifier) = with_cleanup_retry(&wake_name, || {
            let wake = open_wake_service(&self.node, &wake_name, &sizing)?;
            let notifier = wake.notifier_builder().create().map_err(|e| Iceoryx2Error::Port {
                port: "notifier",
                service: wake_name.clone(),
                reason: format!("{e:?}"),
            })?;
            Ok((wake, notifier))
        })?;
        tracing::debug!(from = %self.endpoint, to, "iceoryx2: opened publisher");
        Ok(Target {
            publisher,
            notifier,
            inbox,
            _wake: wake,
            pending: VecDeque::new(),
            next_seq: 1,
            stalled_since: None,
            warn: Throttle::default(),
        })
    }

    fn run(
        mut self,
        listener: &Listener<ipc::Service>,
        commands: std_mpsc::Receiver<Command>,
        inbound: tokio_mpsc::UnboundedSender<Vec<u8>>,
        stop: &AtomicBool,
    ) {
        // `Listener::timed_wait` (unix datagram socket receive timeout) has a granularity of
        // several milliseconds (a 1 ms wait takes ~8 ms); a WaitSet (select/epoll) is accurate.
        let waitset = WaitSetBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<ipc::Service>();
        let waitset = match waitset {
            Ok(ws) => Some(ws),
            Err(e) => {
                tracing::warn!(endpoint = %self.endpoint, error = ?e, "iceoryx2: waitset creation failed, falling back to listener waits");
                None
            }
        };
        let guard = waitset.as_ref().and_then(|ws| match ws.attach_notification(listener) {
            Ok(guard) => Some(guard),
            Err(e) => {
                tracing::warn!(endpoint = %self.endpoint, error = ?e, "iceoryx2: waitset attach failed, falling back to listener waits");
                None
            }
        });
        let waitset = waitset.as_ref().filter(|_| guard.is_some());

        loop {
            let disconnected = self.drain_commands(&commands);
            if stop.load(Ordering::Relaxed) || disconnected || inbound.is_closed() {
                break;
            }
            let pending = self.flush(Instant::now());
            self.wait_for_wake(waitset, listener, if pending { BUSY_WAIT } else { IDLE_WAIT });
            self.receive(&inbound);
        }

        // Final flush: deliver what was sent before the mailbox was dropped (bounded).
        self.drain_commands(&commands);
        let deadline = Instant::now() + FINAL_FLUSH;
        while self.flush(Instant::now()) && Instant::now() < deadline {
            std::thread::sleep(BUSY_WAIT);
        }
        if let Some(last) = self.last_delivery {
            let linger_until = last + LINGER;
            let now = Instant::now();
            if linger_until > now {
                std::thread::sleep(linger_until - now);
            }
        }
        let lost: usize = self.targets.values().map(|t| t.pending.len()).sum();
        if lost > 0 {
            tracing::warn!(endpoint = %self.endpoint, lost, "iceoryx2 mailbox closed with undelivered messages");
        }
        tracing::debug!(endpoint = %self.endpoint, "iceoryx2 mailbox io thread stopped");
    }

    /// Waits (at most `timeout`) for a notification on the own wake event and consumes it.
    fn wait_for_wake(&mut self, waitset: Option<&WaitSet<ipc::Service>>, listener: &Listener<ipc::Service>, timeout: Duration) {
        let result = match waitset {
            Some(ws) => ws
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
                .map(|_| ())
                .map_err(|e| format!("{e:?}"))
                .and_then(|()| listener.try_wait(|_| {}).map(|_| ()).map_err(|e| format!("{e:?}"))),
            None => listener.timed_wait(|_| {}, timeout).map(|_| ()).map_err(|e| format!("{e:?}")),
        };
        if let Err(e) = result {
            if self.wait_warn.ready() {
                tracing::warn!(endpoint = %self.endpoint, error = %e, "iceoryx2: waiting for the wake event failed");
            }
            std::thread::sleep(timeout);
        }
    }

    /// Moves all queued commands into the per-target queues. Returns true if the public side is gone.
    fn drain_commands(&mut self, commands: &std_mpsc::Receiver<Command>) -> bool {
        loop {
            match commands.try_recv() {
                Ok(Command::Open { to, reply }) => {
                    let result = if self.targets.contains_key(&to) {
                        Ok(())
                    } else {
                        self.open_target(&to).map(|target| {
                            self.targets.insert(to.clone(), target);
                        })
                    };
                    if let Err(e) = &result {
                        tracing::warn!(from = %self.endpoint, to = %to, error = %e, "iceoryx2: cannot open endpoint");
                    }
                    let _ = reply.send(result);
                }
                Ok(Command::Send { to, payload }) => {
                    let Some(target) = self.targets.get_mut(&to) else {
                        // Cannot happen: `send` opens the target first (through this queue).
                        tracing::warn!(from = %self.endpoint, to = %to, "iceoryx2: message for an unopened endpoint dropped");
                        continue;
                    };
                    let mut frame = Vec::with_capacity(HEADER_LEN + payload.len());
                    frame.extend_from_slice(&self.sender_id.to_le_bytes());
                    frame.extend_from_slice(&target.next_seq.to_le_bytes());
                    frame.extend_from_slice(&payload);
                    target.next_seq += 1;
                    target.pending.push_back(frame);
                }
                Err(std_mpsc::TryRecvError::Empty) => return false,
                Err(std_mpsc::TryRecvError::Disconnected) => return true,
            }
        }
    }

    /// Tries to deliver all queued messages. Returns true if messages are still pending.
    fn flush(&mut self, now: Instant) -> bool {
        let mut any_pending = false;
        let mut need_cleanup = false;
        for (to, target) in &mut self.targets {
            let mut sent = 0usize;
            while let Some(frame) = target.pending.front() {
                let result = send_frame(&target.publisher, frame).and_then(|receivers| {
                    // iceoryx2 reports success without delivering when a subscriber exists but
                    // has not connected to this publisher yet and the connection's buffer is
                    // full (`NoConnectedReceiverAndBufferIsFull` is swallowed). Compare with
                    // the registered subscribers to catch that, and retry like a full buffer.
                    let subscribers = target.inbox.dynamic_config().number_of_subscribers();
                    if receivers < subscribers {
                        Err(SendError::UnableToDeliver)
                    } else {
                        Ok(receivers)
                    }
                });
                match result {
                    Ok(receivers) => {
                        if receivers == 0 {
                            tracing::debug!(from = %self.endpoint, to = %to, "iceoryx2: no inbox for endpoint, message lost");
                        } else {
                            tracing::debug!(from = %self.endpoint, to = %to, bytes = frame.len() - HEADER_LEN, "iceoryx2: sent");
                        }
                        target.pending.pop_front();
                        target.stalled_since = None;
                        sent += 1;
                        if receivers > 0 {
                            self.last_delivery = Some(now);
                        }
                    }
                    Err(e) => {
                        let since = *target.stalled_since.get_or_insert(now);
                        if now.duration_since(since) >= GIVE_UP_AFTER {
                            tracing::warn!(
                                from = %self.endpoint,
                                to = %to,
                                dropped = target.pending.len(),
                                error = ?e,
                                "iceoryx2: receiver made no progress for {GIVE_UP_AFTER:?}, dropping queued messages"
                            );
                            target.pending.clear();
                            target.stalled_since = None;
                            need_cleanup = true;
                        } else if !matches!(e, SendError::UnableToDeliver) && target.warn.ready() {
                            tracing::warn!(from = %self.endpoint, to = %to, error = ?e, "iceoryx2: send failed, retrying");
                        }
                        break;
                    }
                }
            }
            if sent > 0 {
                if let Err(e) = target.notifier.notify() {
                    if target.warn.ready() {
                        tracing::warn!(from = %self.endpoint, to = %to, error = ?e, "iceoryx2: wake notification failed");
                    }
                }
            }
            any_pending |= !target.pending.is_empty();
        }
        if need_cleanup {
            // A receiver that is stuck for a second is most likely dead: remove its stale ports
            // so later messages no longer wait for it.
            if let Err(e) = cleanup_dead_nodes() {
                tracing::debug!(error = %e, "iceoryx2: dead node cleanup failed");
            }
        }
        any_pending
    }

    /// Moves all received samples into the inbound channel.
    fn receive(&mut self, inbound: &tokio_mpsc::UnboundedSender<Vec<u8>>) {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    let frame = sample.payload();
                    let Some((sender, seq, body)) = split_frame(frame) else {
                        if self.receive_warn.ready() {
                            tracing::warn!(endpoint = %self.endpoint, bytes = frame.len(), "iceoryx2: malformed frame dropped");
                        }
                        continue;
                    };
                    let last = self.last_seq.entry(sender).or_insert(0);
                    if seq <= *last {
                        tracing::debug!(endpoint = %self.endpoint, sender, seq, "iceoryx2: duplicate dropped");
                        continue;
                    }
                    *last = seq;
                    tracing::debug!(endpoint = %self.endpoint, bytes = body.len(), "iceoryx2: received");
                    if inbound.send(body.to_vec()).is_err() {
                        return;
                    }
                }
                Ok(None) => return,
                Err(e) => {
                    if self.receive_warn.ready() {
                        tracing::warn!(endpoint = %self.endpoint, error = ?e, "iceoryx2: receive failed");
                    }
                    return;
                }
            }
        }
    }
}

fn send_frame(publisher: &Publisher<ipc::Service, [u8], ()>, frame: &[u8]) -> Result<usize, SendError> {
    let sample = publisher.loan_slice_uninit(frame.len())?;
    sample.write_from_slice(frame).send()
}

fn split_frame(frame: &[u8]) -> Option<(u64, u64, &[u8])> {
    if frame.len() < HEADER_LEN {
        return None;
    }
    let (header, body) = frame.split_at(HEADER_LEN);
    let (sender, seq) = header.split_at(8);
    Some((u64::from_le_bytes(sender.try_into().ok()?), u64::from_le_bytes(seq.try_into().ok()?), body))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_round_trip() {
        let mut frame = Vec::new();
        frame.extend_from_slice(&7u64.to_le_bytes());
        frame.extend_from_slice(&9u64.to_le_bytes());
        frame.extend_from_slice(b"abc");
        assert_eq!(split_frame(&frame), Some((7, 9, &b"abc"[..])));
        assert_eq!(split_frame(&frame[..15]), None);
    }
}
