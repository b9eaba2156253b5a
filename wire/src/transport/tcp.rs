//! The cross-host transport: one TCP listener per process, one outgoing connection per peer.
//!
//! Each frame travels with a 4-byte little-endian length prefix. A connection that sends
//! something that is not a frame of our protocol (garbage, another protocol version, an
//! oversized length) is logged and dropped; the process keeps running. Connections carry data
//! one way only: a process writes on the connections it opened and reads on those it accepted.
//! `TCP_NODELAY` is set on both ends, since every message here is small and latency-bound.
//!
//! # Queues and what happens when they are full
//!
//! * Outbound, per peer: at most [`OUTBOUND_CAPACITY`] messages wait for the peer's writer
//!   task. A [`Delivery::Reliable`] message to a full queue is refused with
//!   [`TcpError::QueueFull`]; a [`Delivery::DropOldest`] message evicts the oldest droppable
//!   message of that queue, or is itself dropped if all queued messages are reliable.
//! * Inbound: at most [`INBOUND_CAPACITY`] received frames wait for [`TcpMailbox::recv`]. When
//!   the channel is full the reader tasks stop reading their sockets, so TCP flow control
//!   pushes back on the senders.
//!
//! # Dead peers
//!
//! A peer never reached yet is given [`CONNECT_PATIENCE`] to start listening (fleet startup).
//! After that, a peer is marked *down* as soon as the connection is known closed: the peer
//! closed it (a killed process's sockets are closed by its kernel, which our writer sees as
//! end-of-file even while idle), a write failed (reset, broken pipe), or a connection attempt
//! was refused or timed out. Marking a peer down drops its queued messages with one warning.
//! While it is down, `send` to it fails at once with [`TcpError::PeerDown`]; the first send
//! after a backoff ([`RECONNECT_BACKOFF_MIN`], doubling up to [`RECONNECT_BACKOFF_MAX`]) is
//! queued and triggers one connection attempt, because a restarted process may come back at
//! the same address. This is the "sender can detect the receiver is unreachable" of thesis 5.4.
//! Each peer has its own writer task, so a dead peer never delays messages to live ones.
//!
//! [`TcpMailbox::poll_peer_down`] reports each transition of a peer that had been connected to
//! *down* (not peers that were never reached).

use std::collections::{BTreeMap, VecDeque};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, Notify};
use tokio::time::Instant;

use super::auth::{self, FleetKey, Opener, Sealer, FRAME_TAG};
use super::Delivery;
use crate::frame::MAX_FRAME_BYTES;

/// How long a sender keeps trying to connect to a peer it has never reached (it may still be
/// starting up) before marking it down.
pub const CONNECT_PATIENCE: Duration = Duration::from_secs(5);
/// How long one connection attempt to a peer that was reached before may take (a host that
/// vanished does not answer at all; a dead process on a live host refuses at once).
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(1);
/// First backoff after a peer is marked down; doubled on every failed reconnection.
pub const RECONNECT_BACKOFF_MIN: Duration = Duration::from_millis(50);
/// Longest backoff between reconnection attempts.
pub const RECONNECT_BACKOFF_MAX: Duration = Duration::from_secs(1);
/// Messages that may wait per peer (see the module docs).
pub const OUTBOUND_CAPACITY: usize = 4096;
/// Received frames that may wait for [`TcpMailbox::recv`].
pub const INBOUND_CAPACITY: usize = 4096;
/// Down transitions kept for [`TcpMailbox::poll_peer_down`]; older ones are forgotten.
const DOWN_EVENTS_CAPACITY: usize = 1024;
/// A writer coalesces queued frames into one write of at most this many bytes (fewer system
/// calls and packets under bursts, without delaying a lone message).
const COALESCE_BYTES: usize = 64 * 1024;
/// Pause between connection attempts to a peer not yet listening.
const CONNECT_RETRY: Duration = Duration::from_millis(25);
/// How long the fleet handshake of one connection may take (transport/auth.rs).
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(2);

/// Why the TCP transport failed.
#[derive(Debug, thiserror::Error)]
pub enum TcpError {
    /// The listener could not bind.
    #[error("cannot listen on {addr}: {cause}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The cause.
        cause: std::io::Error,
    },
    /// The peer's outbound queue holds [`OUTBOUND_CAPACITY`] messages already; a reliable
    /// message is refused rather than queued without bound.
    #[error("outbound queue to {addr} is full ({capacity} messages)")]
    QueueFull {
        /// The peer.
        addr: SocketAddr,
        /// The queue's capacity.
        capacity: usize,
    },
    /// The peer's connection is known closed (it died or restarts); the message was not queued.
    /// A later send retries the connection after a backoff.
    #[error("peer {addr} is down (connection closed or refused)")]
    PeerDown {
        /// The peer.
        addr: SocketAddr,
    },
    /// The mailbox's runtime is gone, so no writer can run.
    #[error("tcp mailbox closed")]
    Closed,
}

/// Where a peer's connection stands, as the writer last saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Link {
    /// Never connected: the writer waits up to [`CONNECT_PATIENCE`] for it.
    New,
    /// Connected (or about to reconnect after a send following a backoff).
    Up,
    /// Known closed; `send` fails until `retry_at`.
    Down { retry_at: Instant, backoff: Duration },
}

/// The state of one peer shared by `send` and the peer's writer task.
#[derive(Debug)]
struct PeerQueue {
    queue: VecDeque<(Vec<u8>, Delivery)>,
    link: Link,
    /// Set when the mailbox is dropped: the writer flushes what is queued and exits.
    closed: bool,
}

#[derive(Debug)]
struct Peer {
    state: Mutex<PeerQueue>,
    /// Wakes the writer: a message was queued or the mailbox closed.
    wake: Notify,
}

impl Peer {
    fn state(&self) -> MutexGuard<'_, PeerQueue> {
        // A poisoned lock means a thread panicked while holding it; every update leaves the
        // queue consistent, so carrying on is safe.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

type DownEvents = Arc<Mutex<VecDeque<SocketAddr>>>;

/// A process's TCP inbox and its outgoing connections.
#[derive(Debug)]
pub struct TcpMailbox {
    local: SocketAddr,
    runtime: tokio::runtime::Handle,
    inbound: mpsc::Receiver<Vec<u8>>,
    peers: Mutex<BTreeMap<SocketAddr, Arc<Peer>>>,
    down_events: DownEvents,
    key: Option<Arc<FleetKey>>,
}

impl TcpMailbox {
    /// Listens on `bind` and starts accepting peers. Must be called inside a tokio runtime.
    /// With a `key`, every connection, accepted or opened, is authenticated and its frames tagged
    /// (transport/auth.rs); a peer without the key is refused.
    pub async fn open(bind: SocketAddr, key: Option<Arc<FleetKey>>) -> Result<TcpMailbox, TcpError> {
        let listener = TcpListener::bind(bind).await.map_err(|cause| TcpError::Bind { addr: bind, cause })?;
        let local = listener.local_addr().map_err(|cause| TcpError::Bind { addr: bind, cause })?;
        let (tx, inbound) = mpsc::channel(INBOUND_CAPACITY);
        tokio::spawn(accept_loop(listener, tx, key.clone()));
        Ok(TcpMailbox {
            local,
            runtime: tokio::runtime::Handle::current(),
            inbound,
            peers: Mutex::new(BTreeMap::new()),
            down_events: Arc::new(Mutex::new(VecDeque::new())),
            key,
        })
    }

    /// The address actually bound (useful when binding port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Queues a frame for `to` as a reliable message. Never blocks; see [`TcpMailbox::send_with`].
    pub fn send(&self, to: SocketAddr, frame: Vec<u8>) -> Result<(), TcpError> {
        self.send_with(to, frame, Delivery::Reliable)
    }

    /// Queues a frame for `to`. Never blocks: it takes two short mutexes and wakes the peer's
    /// writer task (started on first use). Errors: [`TcpError::PeerDown`] while the peer is
    /// known down, [`TcpError::QueueFull`] for a reliable message to a full queue.
    pub fn send_with(&self, to: SocketAddr, frame: Vec<u8>, delivery: Delivery) -> Result<(), TcpError> {
        let peer = {
            // See `Peer::state` on poisoning.
            let mut peers = self.peers.lock().unwrap_or_else(|p| p.into_inner());
            match peers.get(&to) {
                Some(peer) => Arc::clone(peer),
                None => {
                    let peer = Arc::new(Peer {
                        state: Mutex::new(PeerQueue { queue: VecDeque::new(), link: Link::New, closed: false }),
                        wake: Notify::new(),
                    });
                    self.runtime.spawn(writer(to, Arc::clone(&peer), Arc::clone(&self.down_events), self.key.clone()));
                    peers.insert(to, Arc::clone(&peer));
                    peer
                }
            }
        };
        {
            let mut state = peer.state();
            if let Link::Down { retry_at, .. } = state.link {
                if Instant::now() < retry_at {
                    return Err(TcpError::PeerDown { addr: to });
                }
                // The writer makes one connection attempt for this message.
            }
            if state.queue.len() >= OUTBOUND_CAPACITY {
                match delivery {
                    Delivery::Reliable => return Err(TcpError::QueueFull { addr: to, capacity: OUTBOUND_CAPACITY }),
                    Delivery::DropOldest => match state.queue.iter().position(|(_, d)| *d == Delivery::DropOldest) {
                        Some(oldest) => {
                            state.queue.remove(oldest);
                        }
                        None => return Ok(()),
                    },
                }
            }
            state.queue.push_back((frame, delivery));
        }
        peer.wake.notify_one();
        Ok(())
    }

    /// The next frame received from any peer.
    pub async fn recv(&mut self) -> Option<Vec<u8>> {
        self.inbound.recv().await
    }

    /// The next peer that went down since the last call: a peer this mailbox had a connection
    /// to, whose connection closed or failed, or which refused a reconnection. Peers never
    /// reached are not reported. A peer that flaps is reported once per transition.
    pub fn poll_peer_down(&self) -> Option<SocketAddr> {
        // See `Peer::state` on poisoning.
        self.down_events.lock().unwrap_or_else(|p| p.into_inner()).pop_front()
    }
}

impl Drop for TcpMailbox {
    fn drop(&mut self) {
        // Writers flush what is queued (to connected peers) and exit.
        let peers = self.peers.lock().unwrap_or_else(|p| p.into_inner());
        for peer in peers.values() {
            peer.state().closed = true;
            peer.wake.notify_one();
        }
    }
}

async fn accept_loop(listener: TcpListener, tx: mpsc::Sender<Vec<u8>>, key: Option<Arc<FleetKey>>) {
    loop {
        tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    let _ = stream.set_nodelay(true);
                    tokio::spawn(read_frames(stream, peer, tx.clone(), key.clone()));
                }
                Err(error) => {
                    tracing::warn!(%error, "accepting a connection failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            },
            () = tx.closed() => return,
        }
    }
}

/// Reads frames from one accepted connection until it closes, misbehaves, or the mailbox is
/// dropped; in the last case the connection is closed at once, so the peer's writer sees the
/// same end-of-file as when this process dies.
async fn read_frames(stream: TcpStream, peer: SocketAddr, tx: mpsc::Sender<Vec<u8>>, key: Option<Arc<FleetKey>>) {
    tokio::select! {
        () = read_frames_until_closed(stream, peer, &tx, key.as_deref()) => {}
        () = tx.closed() => {}
    }
}

async fn read_frames_until_closed(mut stream: TcpStream, peer: SocketAddr, tx: &mpsc::Sender<Vec<u8>>, key: Option<&FleetKey>) {
    let mut opener: Option<Opener> = None;
    if let Some(key) = key {
        match tokio::time::timeout(HANDSHAKE_TIMEOUT, auth::accept(&mut stream, key)).await {
            Ok(Ok(checked)) => opener = Some(checked),
            Ok(Err(error)) => {
                tracing::warn!(%peer, %error, "refused a connection: it failed the fleet handshake");
                return;
            }
            Err(_) => {
                tracing::warn!(%peer, "refused a connection: no fleet handshake within {HANDSHAKE_TIMEOUT:?}");
                return;
            }
        }
    }
    loop {
        let mut len = [0u8; 4];
        if stream.read_exact(&mut len).await.is_err() {
            return;
        }
        let len = u32::from_le_bytes(len) as usize;
        if !(6..=MAX_FRAME_BYTES).contains(&len) {
            tracing::warn!(%peer, len, "dropping connection: length prefix is not a plausible frame (garbage or another protocol)");
            return;
        }
        let mut frame = vec![0u8; len];
        if stream.read_exact(&mut frame).await.is_err() {
            tracing::warn!(%peer, "dropping connection: it closed in the middle of a frame");
            return;
        }
        if let Some(opener) = opener.as_mut() {
            let mut tag = [0u8; FRAME_TAG];
            if stream.read_exact(&mut tag).await.is_err() {
                tracing::warn!(%peer, "dropping connection: it closed before a frame's tag");
                return;
            }
            if !opener.open(&frame, &tag) {
                tracing::warn!(%peer, "dropping connection: a frame failed its authentication tag (forged, replayed or reordered)");
                return;
            }
        }
        // Check the header here so a bad peer is cut off at once; the receiver decodes the body.
        if let Err(error) = crate::frame::check_header(&frame) {
            tracing::warn!(%peer, %error, "dropping connection");
            return;
        }
        // Waiting here when the inbox is full stops reading the socket: back-pressure.
        if tx.send(frame).await.is_err() {
            return;
        }
    }
}

/// What the writer took from the queue: frames of at most [`COALESCE_BYTES`] in all (or one).
fn take_batch(state: &mut PeerQueue) -> Vec<Vec<u8>> {
    let mut batch = Vec::new();
    let mut bytes = 0;
    while let Some((frame, _)) = state.queue.front() {
        if !batch.is_empty() && bytes + frame.len() + 4 > COALESCE_BYTES {
            break;
        }
        let Some((frame, _)) = state.queue.pop_front() else { break };
        bytes += frame.len() + 4;
        batch.push(frame);
    }
    batch
}

/// The bytes of `frames` as they travel on a connection: each length-prefixed, and tagged when
/// the connection is authenticated.
fn encode_batch(frames: &[Vec<u8>], sealer: Option<&mut Sealer>, out: &mut Vec<u8>) {
    out.clear();
    match sealer {
        Some(sealer) => frames.iter().for_each(|frame| sealer.seal(frame, out)),
        None => {
            for frame in frames {
                out.extend_from_slice(&(frame.len() as u32).to_le_bytes());
                out.extend_from_slice(frame);
            }
        }
    }
}

/// Marks the peer down, drops its queue, and reports the transition if it had been up.
fn mark_down(to: SocketAddr, peer: &Peer, down_events: &DownEvents, why: &str, lost_in_flight: bool) {
    let mut state = peer.state();
    let backoff = match state.link {
        Link::Down { backoff, .. } => (backoff * 2).min(RECONNECT_BACKOFF_MAX),
        Link::New | Link::Up => RECONNECT_BACKOFF_MIN,
    };
    let was_up = state.link == Link::Up;
    state.link = Link::Down { retry_at: Instant::now() + backoff, backoff };
    let dropped = state.queue.len() + usize::from(lost_in_flight);
    state.queue.clear();
    drop(state);
    if dropped > 0 {
        tracing::warn!(%to, dropped, why, "peer down; dropping its queued messages");
    } else {
        tracing::debug!(%to, why, "peer down");
    }
    if was_up {
        // See `Peer::state` on poisoning.
        let mut events = down_events.lock().unwrap_or_else(|p| p.into_inner());
        if events.len() >= DOWN_EVENTS_CAPACITY {
            events.pop_front();
        }
        events.push_back(to);
    }
}

async fn writer(to: SocketAddr, peer: Arc<Peer>, down_events: DownEvents, key: Option<Arc<FleetKey>>) {
    let key = key.as_deref();
    // The connection and, when authenticated, the tagger of its frames.
    let mut stream: Option<(TcpStream, Option<Sealer>)> = None;
    let mut bytes = Vec::new();
    let mut scratch = [0u8; 64];
    loop {
        // Wait for work; while idle, watch the connection so a dead peer is noticed at once.
        let (idle, closed) = {
            let state = peer.state();
            (state.queue.is_empty(), state.closed)
        };
        if idle {
            if closed {
                return;
            }
            match stream.as_mut() {
                Some((s, _)) => {
                    tokio::select! {
                        () = peer.wake.notified() => {}
                        read = s.read(&mut scratch) => {
                            // Peers never write on this connection: data is a protocol error,
                            // end-of-file or an error means the peer closed it.
                            stream = None;
                            let why = match read {
                                Ok(0) => "connection closed by the peer",
                                Ok(_) => "peer wrote on a send-only connection",
                                Err(_) => "connection reset",
                            };
                            mark_down(to, &peer, &down_events, why, false);
                        }
                    }
                }
                None => peer.wake.notified().await,
            }
            continue;
        }

        // Connect before taking messages out of the queue, so they stay counted against its
        // capacity (and can still be evicted) while the peer is starting up.
        if stream.is_none() {
            let link = peer.state().link;
            stream = match link {
                Link::New => connect_patiently(to, key).await,
                Link::Up | Link::Down { .. } => connect_once(to, key).await,
            };
            match &stream {
                Some(_) => peer.state().link = Link::Up,
                None => {
                    mark_down(to, &peer, &down_events, "connection failed", false);
                    continue;
                }
            }
        }
        let batch = take_batch(&mut peer.state());
        let Some((s, sealer)) = stream.as_mut() else { continue };
        encode_batch(&batch, sealer.as_mut(), &mut bytes);
        if let Err(error) = s.write_all(&bytes).await {
            tracing::debug!(%to, %error, "write failed; reconnecting once");
            // The old connection is gone; the peer may have restarted at the same address. A new
            // connection has a new session: the batch is tagged again for it.
            stream = connect_once(to, key).await;
            let retried = match stream.as_mut() {
                Some((s, sealer)) => {
                    encode_batch(&batch, sealer.as_mut(), &mut bytes);
                    s.write_all(&bytes).await.is_ok()
                }
                None => false,
            };
            if !retried {
                stream = None;
                mark_down(to, &peer, &down_events, "write failed", true);
            }
        }
    }
}

/// Connects, retrying while the peer is not yet listening, for up to [`CONNECT_PATIENCE`].
async fn connect_patiently(to: SocketAddr, key: Option<&FleetKey>) -> Option<(TcpStream, Option<Sealer>)> {
    let deadline = Instant::now() + CONNECT_PATIENCE;
    loop {
        if let Some(stream) = connect_once(to, key).await {
            return Some(stream);
        }
        if Instant::now() >= deadline {
            return None;
        }
        tokio::time::sleep(CONNECT_RETRY).await;
    }
}

/// One connection attempt, bounded by [`CONNECT_TIMEOUT`], and with a key its handshake,
/// bounded by [`HANDSHAKE_TIMEOUT`].
async fn connect_once(to: SocketAddr, key: Option<&FleetKey>) -> Option<(TcpStream, Option<Sealer>)> {
    match tokio::time::timeout(CONNECT_TIMEOUT, TcpStream::connect(to)).await {
        Ok(Ok(mut stream)) => {
            let _ = stream.set_nodelay(true);
            let Some(key) = key else { return Some((stream, None)) };
            match tokio::time::timeout(HANDSHAKE_TIMEOUT, auth::connect(&mut stream, key)).await {
                Ok(Ok(sealer)) => Some((stream, Some(sealer))),
                Ok(Err(error)) => {
                    tracing::warn!(%to, %error, "the peer failed the fleet handshake; not sending to it");
                    None
                }
                Err(_) => {
                    tracing::warn!(%to, "no fleet handshake from the peer within {HANDSHAKE_TIMEOUT:?}");
                    None
                }
            }
        }
        Ok(Err(error)) => {
            tracing::debug!(%to, %error, "connect failed");
            None
        }
        Err(_) => None,
    }
}
