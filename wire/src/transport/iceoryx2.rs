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
//!   receiving task wakes up at once.
//!
//! # Threading
//!
//! Each mailbox has a dedicated std thread, the IO thread, which owns its node and the slow or
//! waiting work: opening a destination's publisher (10-30 ms), retrying a full receiver,
//! cleaning up dead nodes. The services are of the `ipc_threadsafe` flavour (the same
//! shared-memory layout as `ipc`, with mutex-protected internals), so ports the IO thread
//! created can be used from the caller's thread too.
//!
//! Receiving happens on the caller's thread: [`Iceoryx2Mailbox::recv`] registers the own wake
//! event's descriptor (a unix datagram socket) with tokio's reactor, so a sender's notification
//! wakes the receiving task directly, which then takes the sample from the subscriber. Before,
//! the IO thread waited on the event and handed each message to the task through a channel: two
//! wake-ups and context switches per message instead of one, about 60 µs of a FAST token hop's
//! 170 µs on the 2-core development machine. The IO thread still drains the subscriber when it
//! wakes on its own (see "Queues"), so a consumer that does not read for a while does not make
//! its senders give up.
//!
//! `send` publishes from the caller's thread when it can: if the destination's route is open
//! and nothing is queued for it, it publishes and notifies the receiver's wake event right
//! there (a few microseconds, never waiting: a full receiver fails at once). Otherwise (no
//! route yet, a backlog, a full receiver) it appends the message to the destination's queue and
//! unparks the IO thread. Both sides deliver only while holding the destination's queue lock,
//! so a direct publish never overtakes a queued message.
//! [`Iceoryx2Mailbox::send_deferred`] publishes the same way but leaves the receiver's wake-up
//! for [`Iceoryx2Mailbox::wake_deferred`]: a burst of messages to several receivers can wake
//! the one that matters first (on two cores a woken receiver takes the sender's core), and a
//! receiver of several messages once. The IO thread's timed waits are only a fallback:
//! [`BUSY_WAIT`] while it retries a full receiver, [`IDLE_WAIT`] otherwise.
//!
//! Nothing on the caller's side waits: `send` takes one short mutex, publishes at most one
//! sample without blocking, and never waits for the IO thread; the first send to an endpoint
//! only creates its queue, and the IO thread opens the publisher itself.
//! [`Iceoryx2Mailbox::open_async`] awaits the IO thread's readiness on a tokio oneshot channel.
//!
//! # Queues and what happens when they are full
//!
//! * Outbound, per destination: at most [`OUTBOUND_CAPACITY`] messages wait (for the IO thread,
//!   or for a full receiver). A [`Delivery::Reliable`] message to a full queue is refused with
//!   [`Iceoryx2Error::QueueFull`] (back-pressure: the caller decides, e.g. the token holder
//!   retries later); a [`Delivery::DropOldest`] message to a full queue evicts the oldest
//!   droppable message of that queue, or is itself dropped if every queued message is
//!   reliable (a heartbeat is never worth an error).
//! * Inbound: messages wait in the subscriber's buffer ([`Iceoryx2Sizing::subscriber_buffer`]
//!   samples) until [`Iceoryx2Mailbox::recv`] takes them. The IO thread moves them into a queue
//!   of at most [`INBOUND_CAPACITY`] messages when it wakes on its own (every 20 ms at most),
//!   so a consumer busy for longer than a sender's [`GIVE_UP_AFTER`] loses nothing; once
//!   that queue is full the subscriber buffer fills and the senders' publishers fail
//!   (`DiscardDataAndFail`) and retry: a slow consumer pushes back on its senders instead of
//!   growing memory.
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
//! * If the IO thread cannot open an endpoint's services at all (e.g. a service of the same
//!   name with an incompatible configuration), the messages queued for it are dropped with a
//!   warning and `send` to it fails with [`Iceoryx2Error::SendFailed`] for
//!   [`OPEN_RETRY_AFTER`]; the next send after that tries again.

//!
//! # Deaths
//!
//! Each mailbox's iceoryx2 node is named `{fleet}/{endpoint}`. A process that dies without
//! closing its mailbox (SIGKILL) leaves its node listed as dead by iceoryx2 until someone removes
//! its stale resources ([`cleanup_dead_nodes`]). [`Iceoryx2Mailbox::watch`] turns that into a
//! peer-down report ([`NodeWatch`]) for endpoints no supervisor of ours started, the shared-memory
//! counterpart of a TCP connection the dead peer's kernel closes.
//!
//! A process SIGKILLed while it is still starting up can leave files that iceoryx2's cleanup
//! never removes (it was writing one of its node's files). A supervisor that reaped it removes
//! them with [`cleanup_after`], which knows the process's nodes by the pid and the creation time
//! in their ids, and, once a whole fleet is reaped, [`cleanup_after_fleet`] (see [`reaped`]).
//! One thing such a process leaves, an empty dynamic config of a service it was creating, would
//! make iceoryx2's own cleanup wait for ever; every cleanup here removes it first.

use std::collections::{HashMap, VecDeque};
use std::hash::{BuildHasher, Hasher};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc as std_mpsc;
use std::sync::{Arc, Mutex, MutexGuard, Once};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ::iceoryx2::config::Config;
use ::iceoryx2::node::{Node, NodeBuilder, NodeState, NodeView as _};
use ::iceoryx2::port::listener::Listener;
use ::iceoryx2::port::notifier::Notifier;
use ::iceoryx2::port::publisher::Publisher;
use ::iceoryx2::port::subscriber::Subscriber;
use ::iceoryx2::port::{BackpressureAction, BackpressureInfo, SendError};
use ::iceoryx2::prelude::{
    ipc_threadsafe, AllocationStrategy, CallbackProgression, LogLevel, NodeName, PortFactory as _, ServiceName, SignalHandlingMode,
};
use ::iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use ::iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use tokio::sync::oneshot;

pub use super::Delivery;
pub use reaped::{cleanup_after, cleanup_after_fleet, Cleaned, ReapedProcess};

pub mod reaped;

/// The iceoryx2 service flavour of every port here: `ipc` with thread-safe internals, so the
/// public side can hold a `Notifier` on its own wake event (see the module docs). It shares
/// `ipc`'s shared-memory layout, so dead-node listing with `ipc` sees the same nodes.
type Svc = ipc_threadsafe::Service;

/// Extra publishers/notifiers/nodes per service on top of `max_processes` (restarted processes
/// whose dead predecessors are not yet cleaned up, tools, tests).
const MARGIN: usize = 4;
/// Subscribers / listeners per inbox: the owner plus one stale or restarting predecessor.
const MAX_RECEIVERS: usize = 2;
/// The IO thread's park when nothing is pending. Every queued message unparks it, so this is
/// only a safety net (and the cadence of its fallback drain of the inbox, see `Inbox`); it is
/// not on the message path.
pub const IDLE_WAIT: Duration = Duration::from_millis(100);
/// The longest [`Iceoryx2Mailbox::recv`] waits for its wake event before it looks for messages
/// anyway. Every message is announced by a notification, so this is a watchdog, not the message
/// path: live fleets twice stopped receiving for good in one process (a FAST robot-node, a
/// world-server) with messages waiting. The cause was a lost wake-up in iceoryx2's event (see
/// `Iceoryx2Mailbox::consume_notifications`), now avoided; the watchdog stays for the narrow
/// case that avoidance cannot close. An idle receiver pays one wake-up per period.
pub const RECV_WATCHDOG: Duration = Duration::from_millis(20);
/// The IO thread's park while outbound messages wait for a full receiver (which does not
/// notify when room appears).
pub const BUSY_WAIT: Duration = Duration::from_millis(1);
/// Messages that may wait per destination (see "Queues" in the module docs). A few thousand:
/// far above any burst of the algorithms (one message per peer per step), small enough that a
/// receiver that stops reading costs at most a few MiB per sender.
pub const OUTBOUND_CAPACITY: usize = 4096;
/// Received messages the IO thread's fallback drain keeps for [`Iceoryx2Mailbox::recv`]
/// (beyond the subscriber's own buffer).
pub const INBOUND_CAPACITY: usize = 4096;
/// How long `send` to an endpoint whose services could not be opened fails before the IO
/// thread tries to open them again.
pub const OPEN_RETRY_AFTER: Duration = Duration::from_secs(1);
/// How often at most the IO thread drains its own subscriber when nothing else wakes it (see
/// `Inbox`). Shorter than [`LINGER`]: a sample of a publisher that is about to go is readable
/// only once the subscriber has connected to it, which happens on a receive, and the consumer
/// may not be receiving while the sender lingers.
const DRAIN_EVERY: Duration = Duration::from_millis(20);
/// How long the IO thread keeps its publishers alive after the last delivery when the mailbox
/// is dropped. A sample is only readable while its publisher exists *or* after the subscriber
/// has connected to it; receivers connect on their next poll (woken by the notification), so a
/// short linger makes "send, then drop the mailbox" reliable (the receiver's IO thread drains
/// its subscriber every [`DRAIN_EVERY`] even when its consumer is not receiving).
const LINGER: Duration = Duration::from_millis(50);
/// How long a message may wait for a full (or dead) receiver before it is dropped.
pub const GIVE_UP_AFTER: Duration = Duration::from_secs(1);
/// How long `Drop` lets the IO thread flush messages that are still queued.
const FINAL_FLUSH: Duration = Duration::from_millis(250);
/// How long `open` waits for the IO thread to set up its node and services.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(10);
/// Attempts to create the node / inbox (with dead-node cleanup in between).
const OPEN_ATTEMPTS: usize = 3;
/// Minimum interval between repeated warnings of the same kind.
const WARN_INTERVAL: Duration = Duration::from_secs(1);
/// The pause between two routes opened for `prepare`, per process of the fleet: every process
/// prepares its whole team at the start, and the fleet as a whole should open no more than
/// about one publisher per this long. Opened back to back (a thousand publishers at once for 32
/// robots), or 20 ms apart, they slowed a 32-robot fleet's first token rounds past τ1 (9 to 16
/// spurious beacons with `--move-ms 0`); at 6 ms per process one run in three still had them,
/// at 12 ms none of six. A team of N is fully prepared after about N x N x 12 ms (1 s for 8
/// robots, 13 s for 32).
const PREPARE_SPACING_PER_PROCESS: Duration = Duration::from_millis(12);
/// Samples a publisher starts with room for (bytes); larger frames grow its data segment.
const INITIAL_SLICE_LEN: usize = 4096;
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
    /// The endpoint's outbound queue holds [`OUTBOUND_CAPACITY`] messages already; a reliable
    /// message is refused rather than queued without bound (the receiver is slow or stuck).
    #[error("outbound queue to endpoint {endpoint:?} is full ({capacity} messages)")]
    QueueFull {
        /// The destination endpoint.
        endpoint: String,
        /// The queue's capacity.
        capacity: usize,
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
pub(crate) fn init_iceoryx2_logging() {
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

pub(crate) fn service_name(name: &str) -> Result<ServiceName, Iceoryx2Error> {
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
/// dead-node listing and stale-resource removal (Node::list + DeadNodeView::try_remove_stale_resources). It deletes two
/// kinds of file by hand, both made by a process that no longer runs: first a service's empty dynamic config, because
/// iceoryx2's cleanup would wait on it for ever ([`reaped::remove_half_made_dynamic_configs`]), and last a listener's
/// event segment that no cleanup of iceoryx2's knows ([`reaped::remove_orphan_listener_events`]).
/// Returns how many dead nodes were cleaned.
pub fn cleanup_dead_nodes() -> Result<usize, Iceoryx2Error> {
    init_iceoryx2_logging();
    let half_made = reaped::remove_half_made_dynamic_configs();
    if half_made > 0 {
        tracing::info!(half_made, "iceoryx2: removed empty dynamic configs of services whose creator is gone");
    }
    let mut cleaned = 0usize;
    let mut dead = 0usize;
    Node::<Svc>::list(Config::global_config(), |state| {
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
    let orphans = reaped::remove_orphan_listener_events();
    if orphans > 0 {
        tracing::info!(orphans, "iceoryx2: removed listener events of processes that are gone, which no cleanup knew");
    }
    Ok(cleaned)
}

/// One message waiting in a destination's queue.
struct Outgoing {
    /// Header (sender id, sequence number) followed by the payload. The sequence number is
    /// written by the IO thread on the first delivery attempt (see [`Lane`]).
    frame: Vec<u8>,
    delivery: Delivery,
    /// Whether the IO thread has written the sequence number (and so possibly delivered it to
    /// some subscriber); a retry must reuse that number so receivers can drop the duplicate.
    sequenced: bool,
}

/// The queue towards one destination, shared by the public side (appends) and the IO thread
/// (delivers). Its length is what [`OUTBOUND_CAPACITY`] bounds.
#[derive(Default)]
struct Lane {
    queue: VecDeque<Outgoing>,
    /// Set by the IO thread when it cannot open the destination's services: until then `send`
    /// fails fast instead of queueing messages that would only be dropped.
    unreachable_until: Option<Instant>,
    /// Asked for by [`Iceoryx2Mailbox::prepare`]: open the destination's publisher now, before
    /// its first message.
    prepare: bool,
    /// Asked for by `prepare(to, true)`: open it at once, like a destination with messages waiting,
    /// not spaced with the other prepared routes.
    prepare_now: bool,
    /// The destination's ports, once the IO thread has opened them. Used by whichever side
    /// holds the lock: `send` while the queue is empty, the IO thread to drain the queue.
    target: Option<Target>,
    /// A message was published here by [`Iceoryx2Mailbox::send_deferred`] and the receiver has
    /// not been woken for it yet ([`Iceoryx2Mailbox::wake_deferred`], or the IO thread's next
    /// loop as a safety net).
    wake_deferred: bool,
}

/// State shared between the public side and the IO thread.
#[derive(Default)]
struct Shared {
    lanes: Mutex<HashMap<String, Lane>>,
    stop: AtomicBool,
    /// The last time a message was handed to at least one receiver, by either side (the IO
    /// thread lingers after it when the mailbox closes, see [`LINGER`]).
    last_delivery: Mutex<Option<Instant>>,
}

impl Shared {
    fn lanes(&self) -> MutexGuard<'_, HashMap<String, Lane>> {
        // A poisoned lock means another thread panicked while holding it; every operation on
        // the map leaves it consistent, so carrying on is safe.
        self.lanes.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn delivered(&self, at: Instant) {
        // See `lanes` on poisoning.
        *self.last_delivery.lock().unwrap_or_else(|p| p.into_inner()) = Some(at);
    }

    fn last_delivery(&self) -> Option<Instant> {
        *self.last_delivery.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// What the IO thread hands to the public side once its node and inbox exist: the inbox (shared
/// with the IO thread, which drains it only as a fallback) and the listener of the own wake event.
type Ready = Result<(Arc<Inbox>, Listener<Svc>), Iceoryx2Error>;

/// The receiving side of a mailbox: its subscriber, the messages already taken from it, and the
/// duplicate filter. [`Iceoryx2Mailbox::recv`] receives on the caller's thread; the IO thread
/// drains the subscriber into `pending` only when it wakes on its own (every [`DRAIN_EVERY`]
/// at most), so a consumer that does not read for a while (a busy orchestrator) does not
/// make its senders give up ([`GIVE_UP_AFTER`]). Both take samples only while holding the lock,
/// so `pending` followed by the subscriber is always the arrival order.
struct Inbox {
    state: Mutex<InboxState>,
}

struct InboxState {
    /// Messages the IO thread took from the subscriber, oldest first; at most
    /// [`INBOUND_CAPACITY`].
    pending: VecDeque<Vec<u8>>,
    subscriber: Subscriber<Svc, [u8], ()>,
    /// Highest sequence number seen per sender id (duplicate suppression).
    last_seq: HashMap<u64, u64>,
    warn: Throttle,
}

impl Inbox {
    fn state(&self) -> MutexGuard<'_, InboxState> {
        // See `Shared::lanes` on poisoning.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The oldest message not yet returned: from `pending`, else straight from the subscriber.
    fn take(&self, endpoint: &str) -> Option<Vec<u8>> {
        let mut state = self.state();
        if let Some(payload) = state.pending.pop_front() {
            return Some(payload);
        }
        state.receive_one(endpoint)
    }

    /// Moves what the subscriber holds into `pending` while it has room (the IO thread's
    /// fallback drain). A full `pending` leaves the rest in the subscriber's buffer, which
    /// pushes back on the senders.
    fn drain(&self, endpoint: &str) {
        let mut state = self.state();
        while state.pending.len() < INBOUND_CAPACITY {
            let Some(payload) = state.receive_one(endpoint) else { break };
            state.pending.push_back(payload);
        }
    }
}

impl InboxState {
    /// The next new message in the subscriber (malformed frames and duplicates skipped).
    fn receive_one(&mut self, endpoint: &str) -> Option<Vec<u8>> {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    let frame = sample.payload();
                    let Some((sender, seq, body)) = split_frame(frame) else {
                        if self.warn.ready() {
                            tracing::warn!(endpoint, bytes = frame.len(), "iceoryx2: malformed frame dropped");
                        }
                        continue;
                    };
                    let last = self.last_seq.entry(sender).or_insert(0);
                    if seq <= *last {
                        tracing::debug!(endpoint, sender, seq, "iceoryx2: duplicate dropped");
                        continue;
                    }
                    *last = seq;
                    tracing::trace!(endpoint, bytes = body.len(), "iceoryx2: received");
                    return Some(body.to_vec());
                }
                Ok(None) => return None,
                Err(e) => {
                    if self.warn.ready() {
                        tracing::warn!(endpoint, error = ?e, "iceoryx2: receive failed");
                    }
                    return None;
                }
            }
        }
    }
}

/// The raw descriptor of the own wake event's listener, for tokio's reactor: a notification
/// (a datagram on a unix socket) makes it readable.
struct WakeFd(std::os::fd::RawFd);

impl std::os::fd::AsRawFd for WakeFd {
    fn as_raw_fd(&self) -> std::os::fd::RawFd {
        self.0
    }
}

/// Registers the listener's descriptor with the current tokio runtime's reactor.
///
/// The only `unsafe` code of the crate (the workspace denies it elsewhere): iceoryx2 hands the
/// descriptor out through an `unsafe` accessor whose contract is "never close it, and do not use
/// the number after the listener is gone", and tokio's registration of a borrowed descriptor
/// asks the same (it stays open and is not replaced while registered). [`Iceoryx2Mailbox`]
/// keeps the returned `AsyncFd` in a field dropped before the listener's (see its field order),
/// and nothing here closes the descriptor: the `AsyncFd` only deregisters it.
#[allow(unsafe_code)]
fn register_wake_fd(listener: &Listener<Svc>) -> std::io::Result<tokio::io::unix::AsyncFd<WakeFd>> {
    use ::iceoryx2::prelude::FileDescriptorBased as _;
    // SAFETY: see the function's doc.
    let fd = WakeFd(unsafe { listener.file_descriptor().native_handle() });
    // SAFETY: see the function's doc.
    unsafe { tokio::io::unix::AsyncFd::register_with_interest(fd, tokio::io::Interest::READABLE) }
        .map_err(|e| std::io::Error::other(e.to_string()))
}

/// One endpoint's inbox (receiving side) plus an IO thread that also sends to other inboxes.
pub struct Iceoryx2Mailbox {
    fleet: String,
    endpoint: String,
    sizing: Iceoryx2Sizing,
    sender_id: u64,
    shared: Arc<Shared>,
    /// The own wake event's descriptor in tokio's reactor, registered by the first `recv` (or
    /// `open_async`). Declared before `listener`, so it is deregistered before the listener
    /// closes the descriptor.
    readiness: Option<tokio::io::unix::AsyncFd<WakeFd>>,
    /// Set when the descriptor could not be registered: `recv` then polls (see `recv`).
    readiness_failed: bool,
    /// Listens on the own wake event, which every sender notifies after publishing.
    listener: Listener<Svc>,
    inbox: Arc<Inbox>,
    thread: Option<JoinHandle<()>>,
    /// The dead-node watch, started by the first [`Iceoryx2Mailbox::watch`].
    watch: Mutex<Option<NodeWatch>>,
    /// Rate limit of the receive watchdog's warning.
    missed_wakeups: Throttle,
    /// Messages the receive watchdog found (see [`Iceoryx2Mailbox::found_by_watchdog`]).
    found_by_watchdog: u64,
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

// The mailbox must be movable into tokio tasks and shareable by reference across them.
const _: fn() = || {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<Iceoryx2Mailbox>();
};

/// A mailbox whose IO thread is starting: everything but the readiness report.
struct Starting {
    fleet: String,
    endpoint: String,
    sizing: Iceoryx2Sizing,
    sender_id: u64,
    shared: Arc<Shared>,
    thread: JoinHandle<()>,
}

impl Starting {
    /// Starts the IO thread; it reports its readiness through `report` (which returns false
    /// if nobody waits for it any more).
    fn spawn(
        fleet: &str,
        endpoint: &str,
        sizing: Iceoryx2Sizing,
        report: impl FnOnce(Ready) -> bool + Send + 'static,
    ) -> Result<Starting, Iceoryx2Error> {
        init_iceoryx2_logging();
        check_component("fleet", fleet)?;
        check_component("endpoint", endpoint)?;
        service_name(&inbox_service(fleet, endpoint))?;
        service_name(&wake_service(fleet, endpoint))?;

        let shared = Arc::new(Shared::default());
        let sender_id = new_sender_id();
        let thread = {
            let fleet = fleet.to_owned();
            let endpoint = endpoint.to_owned();
            let shared = Arc::clone(&shared);
            std::thread::Builder::new()
                .name(format!("iox2-{endpoint}"))
                .spawn(move || {
                    let (io, inbox, listener) = match Io::open(&fleet, &endpoint, sizing) {
                        Ok(v) => v,
                        Err(e) => {
                            report(Err(e));
                            return;
                        }
                    };
                    if !report(Ok((Arc::clone(&inbox), listener))) {
                        // `open` gave up waiting; nobody will ever use this mailbox.
                        return;
                    }
                    io.run(&inbox, &shared);
                })
                .map_err(|e| Iceoryx2Error::Startup { reason: e.to_string() })?
        };
        Ok(Starting { fleet: fleet.to_owned(), endpoint: endpoint.to_owned(), sizing, sender_id, shared, thread })
    }

    /// The mailbox, once the IO thread reported `ready`.
    fn finish(self, ready: Result<Ready, String>) -> Result<Iceoryx2Mailbox, Iceoryx2Error> {
        match ready {
            Ok(Ok((inbox, listener))) => {
                tracing::debug!(fleet = %self.fleet, endpoint = %self.endpoint, "iceoryx2 mailbox opened");
                Ok(Iceoryx2Mailbox {
                    fleet: self.fleet,
                    endpoint: self.endpoint,
                    sizing: self.sizing,
                    sender_id: self.sender_id,
                    shared: self.shared,
                    readiness: None,
                    readiness_failed: false,
                    listener,
                    inbox,
                    thread: Some(self.thread),
                    watch: Mutex::new(None),
                    missed_wakeups: Throttle::default(),
                    found_by_watchdog: 0,
                })
            }
            Ok(Err(e)) => {
                // The thread returns right after reporting an error.
                let _ = self.thread.join();
                Err(e)
            }
            Err(reason) => {
                // Do not join: the thread may be stuck inside iceoryx2; it exits on its own
                // once its readiness report finds nobody waiting, or it sees the stop flag.
                self.shared.stop.store(true, Ordering::Relaxed);
                Err(Iceoryx2Error::Startup { reason: format!("io thread did not report readiness: {reason}") })
            }
        }
    }
}

impl Iceoryx2Mailbox {
    /// Opens this endpoint's inbox (creating the services if needed) and starts its IO thread,
    /// blocking the calling thread until the IO thread is ready. In async code use
    /// [`Iceoryx2Mailbox::open_async`].
    pub fn open(fleet: &str, endpoint: &str, sizing: Iceoryx2Sizing) -> Result<Self, Iceoryx2Error> {
        let (ready_tx, ready_rx) = std_mpsc::sync_channel::<Ready>(1);
        let starting = Starting::spawn(fleet, endpoint, sizing, move |ready| ready_tx.send(ready).is_ok())?;
        let ready = ready_rx.recv_timeout(STARTUP_TIMEOUT).map_err(|e| e.to_string());
        starting.finish(ready)
    }

    /// Like [`Iceoryx2Mailbox::open`], but awaits the IO thread's readiness without blocking the
    /// runtime thread.
    pub async fn open_async(fleet: &str, endpoint: &str, sizing: Iceoryx2Sizing) -> Result<Self, Iceoryx2Error> {
        let (ready_tx, ready_rx) = oneshot::channel::<Ready>();
        let starting = Starting::spawn(fleet, endpoint, sizing, move |ready| ready_tx.send(ready).is_ok())?;
        let ready = match tokio::time::timeout(STARTUP_TIMEOUT, ready_rx).await {
            Ok(Ok(ready)) => Ok(ready),
            Ok(Err(_)) => Err("the io thread exited".to_owned()),
            Err(_) => Err(format!("timed out after {STARTUP_TIMEOUT:?}")),
        };
        let mut mailbox = starting.finish(ready)?;
        mailbox.readiness = Some(
            register_wake_fd(&mailbox.listener)
                .map_err(|e| Iceoryx2Error::Startup { reason: format!("registering the wake event with the async runtime: {e}") })?,
        );
        Ok(mailbox)
    }

    /// The fleet prefix this mailbox belongs to.
    pub fn fleet(&self) -> &str {
        &self.fleet
    }

    /// This mailbox's endpoint name.
    pub fn endpoint(&self) -> &str {
        &self.endpoint
    }

    /// Queues `payload` for `to`'s inbox as a [`Delivery::Reliable`] message; see
    /// [`Iceoryx2Mailbox::send_with`].
    pub fn send(&self, to: &str, payload: Vec<u8>) -> Result<(), Iceoryx2Error> {
        self.send_with(to, payload, Delivery::Reliable)
    }

    /// Queues `payload` for `to`'s inbox and wakes the IO thread. Never blocks: the first send
    /// to an endpoint only creates its queue (the IO thread opens the publisher).
    ///
    /// Sending to an endpoint whose process has died or never existed does not hang or panic;
    /// the message is lost (see the module docs). Errors: [`Iceoryx2Error::PayloadTooLarge`],
    /// [`Iceoryx2Error::InvalidName`], [`Iceoryx2Error::QueueFull`] (reliable messages only),
    /// [`Iceoryx2Error::SendFailed`] (the endpoint's services could not be opened recently),
    /// [`Iceoryx2Error::Closed`].
    pub fn send_with(&self, to: &str, payload: Vec<u8>, delivery: Delivery) -> Result<(), Iceoryx2Error> {
        self.send_inner(to, payload, delivery, false)
    }

    /// Like [`Iceoryx2Mailbox::send_with`], but a message published on the caller's thread does
    /// not wake its receiver yet: [`Iceoryx2Mailbox::wake_deferred`] does, for every receiver
    /// left unwoken this way (the IO thread's next loop also does, as a safety net). The message
    /// is in the receiver's inbox at once, so the order a receiver sees is unchanged; what
    /// changes is who is woken first. A host sends a burst (a body command, the token, three
    /// events) with only the token's receiver woken at once, and then the others, once each.
    /// Messages that wait in the queue are delivered and woken by the IO thread as usual.
    pub fn send_deferred(&self, to: &str, payload: Vec<u8>, delivery: Delivery) -> Result<(), Iceoryx2Error> {
        self.send_inner(to, payload, delivery, true)
    }

    /// Wakes every receiver that [`Iceoryx2Mailbox::send_deferred`] left unwoken.
    pub fn wake_deferred(&self) {
        let mut lanes = self.shared.lanes();
        for (to, lane) in lanes.iter_mut().filter(|(_, lane)| lane.wake_deferred) {
            lane.wake_deferred = false;
            if let Some(target) = lane.target.as_mut() {
                target.notify(&self.endpoint, to);
            }
        }
    }

    fn send_inner(&self, to: &str, payload: Vec<u8>, delivery: Delivery, defer_wake: bool) -> Result<(), Iceoryx2Error> {
        let limit = self.sizing.max_payload_bytes.max(1);
        if payload.len() > limit {
            return Err(Iceoryx2Error::PayloadTooLarge { size: payload.len(), limit });
        }
        if self.thread.as_ref().is_none_or(|t| t.is_finished()) {
            return Err(Iceoryx2Error::Closed);
        }
        let mut frame = Vec::with_capacity(HEADER_LEN + payload.len());
        frame.extend_from_slice(&self.sender_id.to_le_bytes());
        frame.extend_from_slice(&0u64.to_le_bytes());
        frame.extend_from_slice(&payload);
        {
            let mut lanes = self.shared.lanes();
            if !lanes.contains_key(to) {
                check_component("endpoint", to)?;
                service_name(&inbox_service(&self.fleet, to))?;
                service_name(&wake_service(&self.fleet, to))?;
            }
            let lane = lanes.entry(to.to_owned()).or_default();
            if let Some(until) = lane.unreachable_until {
                if Instant::now() < until {
                    return Err(Iceoryx2Error::SendFailed {
                        endpoint: to.to_owned(),
                        reason: "its services could not be opened; retrying shortly".to_owned(),
                    });
                }
                lane.unreachable_until = None;
            }
            let mut message = Outgoing { frame, delivery, sequenced: false };
            if lane.queue.is_empty() {
                if let Some(target) = lane.target.as_mut() {
                    // The route is open and nothing waits before this message: publish it here.
                    // If the receiver is full it is queued below (sequenced, so a retry that
                    // reaches a second subscriber is dropped there as a duplicate).
                    if let Ok(receivers) = deliver(target, &mut message) {
                        if defer_wake {
                            lane.wake_deferred = true;
                        } else {
                            target.notify(&self.endpoint, to);
                        }
                        drop(lanes);
                        if receivers == 0 {
                            tracing::debug!(from = %self.endpoint, to, "iceoryx2: no inbox for endpoint, message lost");
                        } else {
                            self.shared.delivered(Instant::now());
                        }
                        return Ok(());
                    }
                }
            }
            if lane.queue.len() >= OUTBOUND_CAPACITY {
                match delivery {
                    Delivery::Reliable => return Err(Iceoryx2Error::QueueFull { endpoint: to.to_owned(), capacity: OUTBOUND_CAPACITY }),
                    Delivery::DropOldest => match lane.queue.iter().position(|m| m.delivery == Delivery::DropOldest) {
                        Some(oldest) => {
                            lane.queue.remove(oldest);
                            tracing::debug!(from = %self.endpoint, to, "iceoryx2: queue full, dropped the oldest droppable message");
                        }
                        None => {
                            tracing::debug!(from = %self.endpoint, to, "iceoryx2: queue full of reliable messages, droppable message dropped");
                            return Ok(());
                        }
                    },
                }
            }
            lane.queue.push_back(message);
        }
        self.wake();
        Ok(())
    }

    /// Opens the publisher for `to` in the background, so that its first message does not pay
    /// for it: creating an iceoryx2 publisher and notifier takes 10-30 ms on this machine, which
    /// a beacon to the whole team would otherwise pay once per peer, in series (a ring only ever
    /// talks to its next neighbour, so the other publishers do not exist when a robot dies).
    /// Never blocks; an endpoint that cannot be opened is retried on its first real send.
    ///
    /// `now`: open it without the spacing ([`PREPARE_SPACING_PER_PROCESS`]), for a fleet that is
    /// not running yet (the orchestrator's start-up handshake), where nothing waits behind it.
    pub fn prepare(&self, to: &str, now: bool) -> Result<(), Iceoryx2Error> {
        {
            let mut lanes = self.shared.lanes();
            if !lanes.contains_key(to) {
                check_component("endpoint", to)?;
                service_name(&inbox_service(&self.fleet, to))?;
                service_name(&wake_service(&self.fleet, to))?;
            }
            let lane = lanes.entry(to.to_owned()).or_default();
            lane.prepare = true;
            lane.prepare_now |= now;
        }
        self.wake();
        Ok(())
    }

    /// How many routes asked for by [`Iceoryx2Mailbox::prepare`] are not open yet (a route that
    /// could not be opened is not counted: it is retried on its first real send).
    pub fn routes_being_prepared(&self) -> usize {
        self.shared.lanes().values().filter(|lane| lane.prepare && lane.target.is_none()).count()
    }

    /// Wakes the IO thread (it parks between its loops).
    fn wake(&self) {
        if let Some(thread) = &self.thread {
            thread.thread().unpark();
        }
    }

    /// The next payload delivered to this inbox, from any sender; None once the IO thread has
    /// stopped.
    ///
    /// Receives on the caller's thread: the own wake event's descriptor is in tokio's reactor,
    /// so a sender's notification wakes this task directly, not an IO thread that then wakes
    /// the task (one wake-up per message instead of two). Must be called inside a tokio
    /// runtime with IO enabled; if the descriptor cannot be registered there, this logs an
    /// error once and looks for messages every [`BUSY_WAIT`] instead.
    ///
    /// Cancel safe (usable in `tokio::select!`): a message is taken only when it is returned.
    pub async fn recv(&mut self) -> Option<Vec<u8>> {
        loop {
            // Take before waiting: a message may have arrived (or been drained by the IO thread)
            // since the last notification was consumed.
            if let Some(payload) = self.try_recv() {
                return Some(payload);
            }
            if self.thread.as_ref().is_none_or(|t| t.is_finished()) {
                return None;
            }
            if self.readiness.is_none() && !self.readiness_failed {
                match register_wake_fd(&self.listener) {
                    Ok(fd) => self.readiness = Some(fd),
                    Err(error) => {
                        tracing::error!(endpoint = %self.endpoint, %error, "iceoryx2: cannot register the wake event with the async runtime; polling");
                        self.readiness_failed = true;
                    }
                }
            }
            match &self.readiness {
                Some(fd) => match tokio::time::timeout(RECV_WATCHDOG, fd.readable()).await {
                    Err(_elapsed) => {
                        // No wake-up for a while: consume whatever notifications are queued (a
                        // full queue of them would stop senders from notifying again) and look
                        // for messages once more. A message found here arrived without waking
                        // this task; say so, since the wake-up path lost it.
                        let notifications = self.consume_notifications();
                        if let Some(payload) = self.try_recv() {
                            self.found_by_watchdog += 1;
                            if self.missed_wakeups.ready() {
                                // `notifications`: how many were pending without waking this
                                // task (a lost wake-up of the event), 0 if the message came
                                // without one.
                                tracing::warn!(endpoint = %self.endpoint, notifications, found = self.found_by_watchdog, "iceoryx2: a message was waiting without a wake-up; found by the receive watchdog");
                            }
                            return Some(payload);
                        }
                    }
                    Ok(Ok(mut guard)) => {
                        // Consume the notifications, then forget the readiness: the next
                        // loop takes every message they announced (each was published before
                        // its notification), and a notification that arrives after this
                        // point makes the descriptor ready again.
                        self.consume_notifications();
                        guard.clear_ready();
                    }
                    Ok(Err(error)) => {
                        tracing::error!(endpoint = %self.endpoint, %error, "iceoryx2: waiting for the wake event failed; polling");
                        self.readiness = None;
                        self.readiness_failed = true;
                    }
                },
                None => tokio::time::sleep(BUSY_WAIT).await,
            }
        }
    }

    /// Consumes the own wake event's notifications, until one pass finds none.
    ///
    /// One `try_wait` is not enough when the descriptor is what wakes us. iceoryx2 0.10's event
    /// keeps a notification state beside its socket: a notifier that finds it "notified" sends
    /// no datagram, and `try_wait` resets it to idle *before* it empties the socket. A notifier
    /// that runs in between (state idle, so it sends, then marks the state notified) has its
    /// datagram emptied by that same `try_wait`, which leaves the state "notified" with an empty
    /// socket: every later notifier skips its datagram, and a receiver that waits on the
    /// descriptor is never woken again. iceoryx2's own blocking waits do not hang on it, since
    /// they look at the state first. `examples/iceoryx2_wake_race.rs` reproduces it with raw
    /// iceoryx2 ports: in 10 s runs of three busy notifiers on the 2-core development machine,
    /// one `try_wait` per wake-up left the listener unwoken 17, 1, 0, 0 and 1 times (the large
    /// count on an idle machine, the others while builds ran); this loop, 0 times in six runs.
    ///
    /// A second pass that finds the state "notified" resets it; a pass that drains no event
    /// means no notifier finished in between. A notifier stalled between its event bit and its
    /// state change can still slip through both passes; [`RECV_WATCHDOG`] is the backstop.
    /// Returns how many notifications it consumed.
    fn consume_notifications(&self) -> u64 {
        const MAX_PASSES: usize = 8;
        let mut consumed = 0;
        for _ in 0..MAX_PASSES {
            match self.listener.try_wait(|_| {}) {
                Ok(0) => break,
                Ok(count) => consumed += count,
                Err(e) => {
                    tracing::debug!(endpoint = %self.endpoint, error = ?e, "iceoryx2: consuming notifications failed");
                    break;
                }
            }
        }
        consumed
    }

    /// How many times [`Iceoryx2Mailbox::recv`] returned a message that no wake-up announced,
    /// found by its [`RECV_WATCHDOG`]: zero unless a wake-up was lost.
    pub fn found_by_watchdog(&self) -> u64 {
        self.found_by_watchdog
    }

    /// A payload already delivered to this inbox, without waiting.
    pub fn try_recv(&mut self) -> Option<Vec<u8>> {
        self.inbox.take(&self.endpoint)
    }

    /// Asks this mailbox to report `endpoint`'s death through [`Iceoryx2Mailbox::poll_peer_down`]:
    /// the transport's own signal for a process no supervisor of ours started (a robot-node
    /// started by hand on this host). See [`NodeWatch`].
    pub fn watch(&self, endpoint: &str) {
        let mut watch = self.watch.lock().unwrap_or_else(|p| p.into_inner());
        watch.get_or_insert_with(|| NodeWatch::start(&self.fleet)).add(endpoint);
    }

    /// The next watched endpoint whose process is gone since the last call (one report per
    /// endpoint), if any.
    pub fn poll_peer_down(&self) -> Option<String> {
        self.watch.lock().unwrap_or_else(|p| p.into_inner()).as_ref()?.poll()
    }
}

/// How often [`NodeWatch`] lists the host's iceoryx2 nodes. Listing reads one small file per
/// node; at 10 ms a fleet of a few dozen nodes costs well under 1% of a core.
pub const WATCH_EVERY: Duration = Duration::from_millis(10);
/// Death reports [`NodeWatch`] keeps until they are polled; more are dropped with a warning
/// (an endpoint is reported once, so this bounds a fleet of this many watched endpoints).
pub const WATCH_REPORTS: usize = 256;

/// The iceoryx2 node name of `endpoint` in `fleet`: fleet-qualified, so a dead node of another
/// fleet on the same host (parallel test fleets all have a `robot-1`) is never taken for ours.
fn node_name(fleet: &str, endpoint: &str) -> String {
    format!("{fleet}/{endpoint}")
}

/// Watches chosen endpoints of one fleet for the death of their process, from iceoryx2's own
/// dead-node detection (`Node::list`: a node whose owner process is gone is listed as dead, until
/// someone removes its stale resources). A thread of its own lists the nodes every
/// [`WATCH_EVERY`]; an endpoint is reported down once, when its node is listed dead, or is no
/// longer listed at all after it had been seen alive (another process of the fleet cleaned the
/// dead node up before this listing, or the process closed its mailbox and exited). A restarted
/// process of the same endpoint is a new node: the endpoint is reported again only if it is
/// watched again.
///
/// Shared memory has no connection whose loss the kernel reports, unlike TCP, so this polls; the
/// listing is read-only and never removes anything.
pub struct NodeWatch {
    state: Arc<Mutex<WatchState>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

#[derive(Default)]
struct WatchState {
    /// Watched endpoints and whether their node has been listed alive.
    watched: HashMap<String, bool>,
    down: VecDeque<String>,
}

impl std::fmt::Debug for NodeWatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        f.debug_struct("NodeWatch").field("watched", &state.watched).field("unread_reports", &state.down.len()).finish()
    }
}

impl NodeWatch {
    /// Starts the listing thread for `fleet` (nothing watched yet).
    pub fn start(fleet: &str) -> NodeWatch {
        init_iceoryx2_logging();
        let state = Arc::new(Mutex::new(WatchState::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let prefix = node_name(fleet, "");
        let thread = {
            let (state, stop) = (state.clone(), stop.clone());
            std::thread::Builder::new()
                .name("iox2-watch".into())
                .spawn(move || {
                    let mut warned = Throttle::default();
                    while !stop.load(Ordering::Acquire) {
                        if let Err(error) = Self::list_once(&prefix, &state) {
                            if warned.ready() {
                                tracing::warn!(%error, "iceoryx2: listing the nodes for the dead-node watch failed");
                            }
                        }
                        std::thread::sleep(WATCH_EVERY);
                    }
                })
                .map_err(|error| tracing::error!(%error, "iceoryx2: could not start the dead-node watch; deaths are left to the timeouts"))
                .ok()
        };
        NodeWatch { state, stop, thread }
    }

    /// Watches `endpoint` from now on.
    pub fn add(&mut self, endpoint: &str) {
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        state.watched.insert(endpoint.to_owned(), false);
    }

    /// The next endpoint reported down, if any.
    pub fn poll(&self) -> Option<String> {
        self.state.lock().unwrap_or_else(|p| p.into_inner()).down.pop_front()
    }

    fn list_once(prefix: &str, state: &Mutex<WatchState>) -> Result<(), Iceoryx2Error> {
        let mut alive = Vec::new();
        let mut dead = Vec::new();
        Node::<Svc>::list(Config::global_config(), |node| {
            let (list, details) = match &node {
                NodeState::Alive(view) => (&mut alive, view.details()),
                NodeState::Dead(view) => (&mut dead, view.details()),
                // A node being created or removed, or one of another user: not decided yet.
                _ => return CallbackProgression::Continue,
            };
            if let Some(endpoint) = details.as_ref().and_then(|d| d.name().as_str().strip_prefix(prefix)) {
                list.push(endpoint.to_owned());
            }
            CallbackProgression::Continue
        })
        .map_err(|e| Iceoryx2Error::Cleanup { reason: format!("{e:?}") })?;
        let mut state = state.lock().unwrap_or_else(|p| p.into_inner());
        let WatchState { watched, down } = &mut *state;
        watched.retain(|endpoint, seen_alive| {
            let is_dead = dead.contains(endpoint);
            let is_alive = alive.contains(endpoint);
            if is_alive && !is_dead {
                *seen_alive = true;
                return true;
            }
            if is_dead || *seen_alive {
                if down.len() < WATCH_REPORTS {
                    down.push_back(endpoint.clone());
                } else {
                    tracing::warn!(%endpoint, "iceoryx2: too many unread death reports; dropping one");
                }
                return false;
            }
            true
        });
        Ok(())
    }
}

impl Drop for NodeWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

impl Drop for Iceoryx2Mailbox {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        self.wake();
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() {
                tracing::warn!(endpoint = %self.endpoint, "iceoryx2 mailbox io thread panicked");
            }
        }
        // The subscriber and the listener are ports of the IO thread's node; they are dropped
        // after the thread is done (with the fields, `readiness` first).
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
    publisher: Publisher<Svc, [u8], ()>,
    notifier: Notifier<Svc>,
    inbox: PubSubFactory<Svc, [u8], ()>,
    _wake: EventFactory<Svc>,
    next_seq: u64,
    /// When the front message first failed to be delivered.
    stalled_since: Option<Instant>,
    warn: Throttle,
}

impl Target {
    /// Wakes the receiver after one or more samples were published to it. A failed notification
    /// only delays them until the receiver's next timed wait, so it is logged, not returned.
    fn notify(&mut self, from: &str, to: &str) {
        if let Err(e) = self.notifier.notify() {
            if self.warn.ready() {
                tracing::warn!(from, to, error = ?e, "iceoryx2: wake notification failed");
            }
        }
    }
}

/// Publishes `message` on `target` (writing its sequence number on the first attempt) and
/// returns the receivers it reached. An error leaves the message to be retried as it is.
fn deliver(target: &mut Target, message: &mut Outgoing) -> Result<usize, SendError> {
    if !message.sequenced {
        message.frame[8..HEADER_LEN].copy_from_slice(&target.next_seq.to_le_bytes());
        target.next_seq += 1;
        message.sequenced = true;
    }
    let receivers = send_frame(&target.publisher, &message.frame)?;
    // iceoryx2 reports success without delivering when a subscriber exists but has not
    // connected to this publisher yet and the connection's buffer is full
    // (`NoConnectedReceiverAndBufferIsFull` is swallowed). Compare with the registered
    // subscribers to catch that, and retry like a full buffer.
    if receivers < target.inbox.dynamic_config().number_of_subscribers() {
        return Err(SendError::UnableToDeliver);
    }
    target.stalled_since = None;
    Ok(receivers)
}

/// Everything iceoryx2 of one mailbox that only the IO thread touches (the routes to other
/// endpoints are in [`Shared`]'s lanes, see the module docs).
/// Field order matters: ports are dropped before the services and the node.
struct Io {
    fleet: String,
    endpoint: String,
    sizing: Iceoryx2Sizing,
    _inbox: PubSubFactory<Svc, [u8], ()>,
    _wake: EventFactory<Svc>,
    /// When the next route asked for by `prepare` may be opened ([`PREPARE_SPACING_PER_PROCESS`]).
    next_prepare: Instant,
    node: Node<Svc>,
}

pub(crate) fn create_node(endpoint: &str) -> Result<Node<Svc>, Iceoryx2Error> {
    let mut builder = NodeBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled);
    let short: String = endpoint.chars().take(100).collect();
    if let Ok(name) = NodeName::new(&short) {
        builder = builder.name(&name);
    }
    builder.create::<Svc>().map_err(|e| Iceoryx2Error::NodeCreation { reason: format!("{e:?}") })
}

fn open_inbox_service(node: &Node<Svc>, name: &str, sizing: &Iceoryx2Sizing) -> Result<PubSubFactory<Svc, [u8], ()>, Iceoryx2Error> {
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

fn open_wake_service(node: &Node<Svc>, name: &str, sizing: &Iceoryx2Sizing) -> Result<EventFactory<Svc>, Iceoryx2Error> {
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
    /// Creates the node, the own inbox (subscriber) and wake event (listener); the last two are
    /// for the public side, which receives (see the module docs).
    fn open(fleet: &str, endpoint: &str, sizing: Iceoryx2Sizing) -> Result<(Self, Arc<Inbox>, Listener<Svc>), Iceoryx2Error> {
        // iceoryx2 also cleans dead nodes on node creation by default, but that can be turned off
        // by a config file; stale inboxes of a SIGKILLed predecessor must not block us.
        if let Err(e) = cleanup_dead_nodes() {
            tracing::debug!(error = %e, "iceoryx2: dead node cleanup before open failed");
        }
        let node = with_cleanup_retry("node", || create_node(&node_name(fleet, endpoint)))?;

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
            _inbox: inbox,
            _wake: wake,
            next_prepare: Instant::now(),
            node,
        };
        let state = InboxState { pending: VecDeque::new(), subscriber, last_seq: HashMap::new(), warn: Throttle::default() };
        Ok((io, Arc::new(Inbox { state: Mutex::new(state) }), listener))
    }

    fn open_target(&self, to: &str) -> Result<Target, Iceoryx2Error> {
        let inbox_name = inbox_service(&self.fleet, to);
        let wake_name = wake_service(&self.fleet, to);
        let sizing = self.sizing;
        let (inbox, publisher) = with_cleanup_retry(&inbox_name, || {
            let inbox = open_inbox_service(&self.node, &inbox_name, &sizing)?;
            let publisher = inbox
                .publisher_builder()
                // Sized for an ordinary message and grown (powers of two) when a larger one, a
                // full-map token, is sent: a publisher whose every sample had room for the
                // largest message took 10-30 ms to create and megabytes of shared memory each.
                .initial_max_slice_len(INITIAL_SLICE_LEN.min(sizing.max_slice_len()))
                .allocation_strategy(AllocationStrategy::PowerOfTwo)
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
        Ok(Target { publisher, notifier, inbox, _wake: wake, next_seq: 1, stalled_since: None, warn: Throttle::default() })
    }

    fn run(mut self, inbox: &Inbox, shared: &Shared) {
        loop {
            if shared.stop.load(Ordering::Acquire) {
                break;
            }
            let now = Instant::now();
            let next_prepare = self.open_new_targets(shared, now);
            let pending = self.flush(shared, now);
            // The consumer receives on its own thread; this only keeps senders from giving up
            // on a consumer that has not read for a while (see `Inbox`).
            inbox.drain(&self.endpoint);
            // Every queued message unparks this thread, so only a retry needs a short timeout,
            // and routes still to prepare their spacing; see the module docs.
            let idle = next_prepare.map_or(IDLE_WAIT, |at| at.saturating_duration_since(Instant::now()).clamp(BUSY_WAIT, IDLE_WAIT));
            std::thread::park_timeout(if pending { BUSY_WAIT } else { idle.min(DRAIN_EVERY) });
        }

        // Final flush: deliver what was sent before the mailbox was dropped (bounded).
        let deadline = Instant::now() + FINAL_FLUSH;
        loop {
            let now = Instant::now();
            let _ = self.open_new_targets(shared, now);
            if !self.flush(shared, now) || now >= deadline {
                break;
            }
            std::thread::sleep(BUSY_WAIT);
        }
        if let Some(last) = shared.last_delivery() {
            let linger_until = last + LINGER;
            let now = Instant::now();
            if linger_until > now {
                std::thread::sleep(linger_until - now);
            }
        }
        let lost: usize = {
            let mut lanes = shared.lanes();
            // The routes are ports of this thread's node: close them before it.
            for lane in lanes.values_mut() {
                lane.target = None;
            }
            lanes.values().map(|lane| lane.queue.len()).sum()
        };
        if lost > 0 {
            tracing::warn!(endpoint = %self.endpoint, lost, "iceoryx2 mailbox closed with undelivered messages");
        }
        tracing::debug!(endpoint = %self.endpoint, "iceoryx2 mailbox io thread stopped");
    }

    /// Opens publisher and notifier for every destination that has messages queued but no
    /// target yet. On failure its queued messages are dropped and `send` to it fails for
    /// [`OPEN_RETRY_AFTER`], so a bad destination cannot make this thread retry in a loop.
    fn open_new_targets(&mut self, shared: &Shared, now: Instant) -> Option<Instant> {
        // Destinations with messages waiting first, all of them; destinations only asked for by
        // `prepare` one at a time, [`PREPARE_SPACING_PER_PROCESS`] x the fleet apart, so opening a whole team's
        // publishers never holds up delivery for long. Returns when to open the next prepared one.
        let (mut new, prepared): (Vec<String>, Vec<String>) = {
            let lanes = shared.lanes();
            let urgent = lanes
                .iter()
                .filter(|(_, lane)| (!lane.queue.is_empty() || lane.prepare_now) && lane.target.is_none())
                .map(|(to, _)| to.clone());
            let prepared = lanes
                .iter()
                .filter(|(_, lane)| lane.prepare && !lane.prepare_now && lane.queue.is_empty() && lane.target.is_none())
                .map(|(to, _)| to.clone());
            (urgent.collect(), prepared.collect())
        };
        let due = now >= self.next_prepare;
        let more_prepared = prepared.len() > usize::from(due);
        if due && !prepared.is_empty() {
            self.next_prepare = now + PREPARE_SPACING_PER_PROCESS * self.sizing.max_processes().max(1) as u32;
            new.extend(prepared.into_iter().take(1));
        }
        for to in new {
            if let Some(lane) = shared.lanes().get_mut(&to) {
                lane.prepare = false;
                lane.prepare_now = false;
            }
            match self.open_target(&to) {
                Ok(target) => {
                    shared.lanes().entry(to).or_default().target = Some(target);
                }
                Err(e) => {
                    let mut lanes = shared.lanes();
                    let lane = lanes.entry(to.clone()).or_default();
                    let dropped = lane.queue.len();
                    lane.queue.clear();
                    lane.unreachable_until = Some(now + OPEN_RETRY_AFTER);
                    tracing::warn!(from = %self.endpoint, to = %to, dropped, error = %e, "iceoryx2: cannot open endpoint, dropping its messages");
                }
            }
        }
        more_prepared.then_some(self.next_prepare)
    }

    /// Tries to deliver all queued messages. Returns true if messages are still pending.
    ///
    /// Delivers while holding the lanes' lock, so a `send` on the caller's thread, which
    /// publishes directly only into an empty queue, can never overtake a message in flight here.
    /// The lock is held for the publishes only (microseconds each, never a wait: a full receiver
    /// fails at once).
    fn flush(&mut self, shared: &Shared, now: Instant) -> bool {
        let mut any_pending = false;
        let mut need_cleanup = false;
        let mut delivered = false;
        let mut lanes = shared.lanes();
        for (to, lane) in lanes.iter_mut() {
            let Some(target) = lane.target.as_mut() else { continue };
            let mut sent = 0usize;
            while let Some(message) = lane.queue.front_mut() {
                match deliver(target, message) {
                    Ok(receivers) => {
                        if receivers == 0 {
                            tracing::debug!(from = %self.endpoint, to = %to, "iceoryx2: no inbox for endpoint, message lost");
                        } else {
                            tracing::trace!(from = %self.endpoint, to = %to, bytes = message.frame.len() - HEADER_LEN, "iceoryx2: sent");
                            delivered = true;
                        }
                        lane.queue.pop_front();
                        sent += 1;
                    }
                    Err(e) => {
                        let since = *target.stalled_since.get_or_insert(now);
                        if now.duration_since(since) >= GIVE_UP_AFTER {
                            tracing::warn!(
                                from = %self.endpoint,
                                to = %to,
                                dropped = lane.queue.len(),
                                error = ?e,
                                "iceoryx2: receiver made no progress for {GIVE_UP_AFTER:?}, dropping queued messages"
                            );
                            lane.queue.clear();
                            target.stalled_since = None;
                            need_cleanup = true;
                        } else {
                            any_pending = true;
                            if !matches!(e, SendError::UnableToDeliver) && target.warn.ready() {
                                tracing::warn!(from = %self.endpoint, to = %to, error = ?e, "iceoryx2: send failed, retrying");
                            }
                        }
                        break;
                    }
                }
            }
            if sent > 0 || lane.wake_deferred {
                lane.wake_deferred = false;
                target.notify(&self.endpoint, to);
            }
        }
        drop(lanes);
        if delivered {
            shared.delivered(now);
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
}

fn send_frame(publisher: &Publisher<Svc, [u8], ()>, frame: &[u8]) -> Result<usize, SendError> {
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
