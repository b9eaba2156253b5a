//! The cross-host transport: one TCP listener per process, one outgoing connection per peer.
//!
//! Each frame travels with a 4-byte little-endian length prefix. A connection that sends
//! something that is not a frame of our protocol (garbage, another protocol version, an
//! oversized length) is logged and dropped; the process keeps running. Connections carry data
//! one way only: a process writes on the connections it opened and reads on those it accepted.
//! `TCP_NODELAY` is set on both ends, since every message here is small and latency-bound.
//!
//! # The direct write
//!
//! While a peer's connection is up and nothing is queued for it, [`TcpMailbox::send`] writes the
//! frame to the socket itself (one non-blocking `write`), so the message is in the peer's
//! socket when `send` returns: no task wake-up, and no waiting for the caller to yield to the
//! runtime. Otherwise the frame is queued for the peer's writer task, which also finishes a
//! direct write the socket could not take whole. Both sides write only while holding the
//! peer's lock and only when the other is not writing, so frames keep their send order.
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

use tokio::io::{AsyncReadExt, BufReader};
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
/// The reader's buffer per accepted connection.
const READ_BUFFER_BYTES: usize = 16 * 1024;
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

/// An open connection to a peer: the stream, shared by the writer task (which watches it and
/// writes batches) and `send` (the direct write), and the tagger of its frames.
#[derive(Debug)]
struct Connection {
    stream: Arc<TcpStream>,
    sealer: Option<Sealer>,
}

impl Connection {
    fn new((stream, sealer): (TcpStream, Option<Sealer>)) -> Connection {
        Connection { stream: Arc::new(stream), sealer }
    }
}

/// A frame whose direct write the socket did not take whole: the bytes still to write on the
/// same connection, and the frame itself, to tag again if the connection has to be replaced.
#[derive(Debug)]
struct Unfinished {
    frame: Vec<u8>,
    rest: Vec<u8>,
}

/// The state of one peer shared by `send` and the peer's writer task.
#[derive(Debug)]
struct PeerQueue {
    queue: VecDeque<(Vec<u8>, Delivery)>,
    link: Link,
    /// Set when the mailbox is dropped: the writer flushes what is queued and exits.
    closed: bool,
    /// The connection while it is up.
    connection: Option<Connection>,
    /// The writer has taken frames out of the queue and not yet written them: a direct write
    /// now would overtake them.
    writing: bool,
    /// A direct write to finish before anything queued.
    unfinished: Option<Unfinished>,
}

impl PeerQueue {
    /// Whether `send` may write a frame itself: connected, and nothing queued or being written.
    fn can_write_directly(&self) -> bool {
        self.connection.is_some() && self.queue.is_empty() && self.unfinished.is_none() && !self.writing && !self.closed
    }
}

#[derive(Debug)]
struct Peer {
    state: Mutex<PeerQueue>,
    /// Wakes the writer: a message was queued or the mailbox closed.
    wake: Notify,
}

impl Peer {
    fn new() -> Peer {
        Peer {
            state: Mutex::new(PeerQueue {
                queue: VecDeque::new(),
                link: Link::New,
                closed: false,
                connection: None,
                writing: false,
                unfinished: None,
            }),
            wake: Notify::new(),
        }
    }

    fn state(&self) -> MutexGuard<'_, PeerQueue> {
        // A poisoned lock means a thread panicked while holding it; every update leaves the
        // queue consistent, so carrying on is safe.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// [`TcpMailbox::send_with`] once the peer is found: the direct write, or the queue.
    fn send(&self, to: SocketAddr, frame: Vec<u8>, delivery: Delivery) -> Result<(), TcpError> {
        let mut state = self.state();
        if let Link::Down { retry_at, .. } = state.link {
            if Instant::now() < retry_at {
                return Err(TcpError::PeerDown { addr: to });
            }
            // The writer makes one connection attempt for this message.
        }
        if state.can_write_directly() {
            if let Some(unfinished) = write_directly(&mut state, frame) {
                // The socket was full or failed: the writer finishes the frame, or reconnects
                // and sends it again.
                state.unfinished = Some(unfinished);
                drop(state);
                self.wake.notify_one();
            }
            return Ok(());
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
        drop(state);
        self.wake.notify_one();
        Ok(())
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

    /// Sends a frame to `to`: written at once while the connection is up and idle (see the
    /// module docs on the direct write), else queued for the peer's writer task (started on
    /// first use). Never blocks: it takes two short mutexes and makes at most one non-blocking
    /// write. Errors: [`TcpError::PeerDown`] while the peer is known down,
    /// [`TcpError::QueueFull`] for a reliable message to a full queue.
    pub fn send_with(&self, to: SocketAddr, frame: Vec<u8>, delivery: Delivery) -> Result<(), TcpError> {
        let peer = {
            // See `Peer::state` on poisoning.
            let mut peers = self.peers.lock().unwrap_or_else(|p| p.into_inner());
            match peers.get(&to) {
                Some(peer) => Arc::clone(peer),
                None => {
                    let peer = Arc::new(Peer::new());
                    self.runtime.spawn(writer(to, Arc::clone(&peer), Arc::clone(&self.down_events), self.key.clone()));
                    peers.insert(to, Arc::clone(&peer));
                    peer
                }
            }
        };
        peer.send(to, frame, delivery)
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

async fn read_frames_until_closed(mut raw: TcpStream, peer: SocketAddr, tx: &mpsc::Sender<Vec<u8>>, key: Option<&FleetKey>) {
    let mut opener: Option<Opener> = None;
    if let Some(key) = key {
        match tokio::time::timeout(HANDSHAKE_TIMEOUT, auth::accept(&mut raw, key)).await {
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
    // One read takes whatever has arrived (often several frames, or a frame with its length),
    // instead of one system call per length prefix and one per frame.
    let mut stream = BufReader::with_capacity(READ_BUFFER_BYTES, raw);
    loop {
        let mut len = [0u8; 4];
        if stream.read_exact(&mut len).await.is_err() {
            return;
        }
        let len = u32::from_le_bytes(len) as usize;
        if !is_plausible_frame_length(len) {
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

/// Whether a length prefix read from a connection may be that of a frame of ours: at least a
/// frame header (6 bytes), at most [`MAX_FRAME_BYTES`]. Anything else is garbage or another
/// protocol, and the connection is dropped before a byte is allocated for the claimed frame.
pub fn is_plausible_frame_length(len: usize) -> bool {
    (6..=MAX_FRAME_BYTES).contains(&len)
}

/// Writes `frame` on the peer's connection with one non-blocking write. `None` when the socket
/// took it whole; otherwise what is left for the writer (the whole frame when nothing was
/// written: the socket was full, or the write failed and the writer's next write will fail too
/// and reconnect).
fn write_directly(state: &mut PeerQueue, frame: Vec<u8>) -> Option<Unfinished> {
    let connection = state.connection.as_mut()?;
    let mut bytes = Vec::with_capacity(frame.len() + 4 + FRAME_TAG);
    encode_batch(std::slice::from_ref(&frame), connection.sealer.as_mut(), &mut bytes);
    let written = connection.stream.try_write(&bytes).unwrap_or(0);
    if written == bytes.len() {
        return None;
    }
    bytes.drain(..written);
    Some(Unfinished { frame, rest: bytes })
}

/// Writes all of `bytes` on a stream that `send` may also write on (hence `&TcpStream`).
async fn write_all(stream: &TcpStream, mut bytes: &[u8]) -> std::io::Result<()> {
    while !bytes.is_empty() {
        stream.writable().await?;
        match stream.try_write(bytes) {
            Ok(0) => return Err(std::io::ErrorKind::WriteZero.into()),
            Ok(n) => bytes = &bytes[n..],
            Err(error) if error.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(error) => return Err(error),
        }
    }
    Ok(())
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

/// Appends the bytes of `frames` as they travel on a connection: each length-prefixed, and
/// tagged when the connection is authenticated.
fn encode_batch(frames: &[Vec<u8>], sealer: Option<&mut Sealer>, out: &mut Vec<u8>) {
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
fn mark_down(to: SocketAddr, peer: &Peer, down_events: &DownEvents, why: &str, lost_in_flight: usize) {
    let mut state = peer.state();
    let backoff = match state.link {
        Link::Down { backoff, .. } => (backoff * 2).min(RECONNECT_BACKOFF_MAX),
        Link::New | Link::Up => RECONNECT_BACKOFF_MIN,
    };
    let was_up = state.link == Link::Up;
    state.link = Link::Down { retry_at: Instant::now() + backoff, backoff };
    state.connection = None;
    let dropped = state.queue.len() + lost_in_flight + usize::from(state.unfinished.take().is_some());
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
    let mut bytes = Vec::new();
    let mut scratch = [0u8; 64];
    loop {
        // Wait for work; while idle, watch the connection so a dead peer is noticed at once.
        let (idle, closed, watched) = {
            let state = peer.state();
            let idle = state.queue.is_empty() && state.unfinished.is_none();
            (idle, state.closed, state.connection.as_ref().map(|c| Arc::clone(&c.stream)))
        };
        if idle {
            if closed {
                // Close the connection now rather than when the last handle goes.
                peer.state().connection = None;
                return;
            }
            match watched {
                Some(stream) => {
                    tokio::select! {
                        () = peer.wake.notified() => {}
                        readable = stream.readable() => {
                            // Peers never write on this connection: data is a protocol error,
                            // end-of-file or an error means the peer closed it.
                            let why = match readable.and_then(|()| stream.try_read(&mut scratch)) {
                                Err(error) if error.kind() == std::io::ErrorKind::WouldBlock => continue,
                                Ok(0) => "connection closed by the peer",
                                Ok(_) => "peer wrote on a send-only connection",
                                Err(_) => "connection reset",
                            };
                            mark_down(to, &peer, &down_events, why, 0);
                        }
                    }
                }
                None => peer.wake.notified().await,
            }
            continue;
        }

        // Connect before taking messages out of the queue, so they stay counted against its
        // capacity (and can still be evicted) while the peer is starting up.
        if watched.is_none() {
            let link = peer.state().link;
            let connected = match link {
                Link::New => connect_patiently(to, key).await,
                Link::Up | Link::Down { .. } => connect_once(to, key).await,
            };
            match connected {
                Some(connected) => {
                    let mut state = peer.state();
                    state.connection = Some(Connection::new(connected));
                    state.link = Link::Up;
                }
                None => mark_down(to, &peer, &down_events, "connection failed", 0),
            }
            continue;
        }
        // Take the work: an unfinished direct write first, then a batch from the queue.
        let (stream, unfinished, batch) = {
            let mut state = peer.state();
            // Only this task clears the connection, and it was there above.
            let Some(mut connection) = state.connection.take() else { continue };
            let unfinished = state.unfinished.take();
            let batch = take_batch(&mut state);
            bytes.clear();
            if let Some(unfinished) = &unfinished {
                bytes.extend_from_slice(&unfinished.rest);
            }
            encode_batch(&batch, connection.sealer.as_mut(), &mut bytes);
            let stream = Arc::clone(&connection.stream);
            state.connection = Some(connection);
            state.writing = true;
            (stream, unfinished, batch)
        };
        let written = write_all(&stream, &bytes).await;
        drop(stream);
        if let Err(error) = written {
            tracing::debug!(%to, %error, "write failed; reconnecting once");
            // The old connection is gone; the peer may have restarted at the same address. A new
            // connection has a new session: the frames are tagged again for it.
            peer.state().connection = None;
            let frames: Vec<Vec<u8>> = unfinished.map(|u| u.frame).into_iter().chain(batch).collect();
            let retried = match connect_once(to, key).await {
                Some(connected) => {
                    let mut connection = Connection::new(connected);
                    bytes.clear();
                    encode_batch(&frames, connection.sealer.as_mut(), &mut bytes);
                    let ok = write_all(&connection.stream, &bytes).await.is_ok();
                    if ok {
                        peer.state().connection = Some(connection);
                    }
                    ok
                }
                None => false,
            };
            if !retried {
                peer.state().writing = false;
                mark_down(to, &peer, &down_events, "write failed", frames.len());
                continue;
            }
        }
        peer.state().writing = false;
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

#[cfg(test)]
mod tests {
    // Test set-up: a failed step should stop the test loudly.
    #![allow(clippy::expect_used, clippy::unwrap_used)]
    use super::*;

    #[tokio::test(flavor = "current_thread")]
    async fn direct_writes_the_socket_cannot_take_fall_back_to_the_writer_in_send_order() {
        // Small kernel buffers on both ends, so a few frames fill them.
        let listening = tokio::net::TcpSocket::new_v4().unwrap();
        listening.set_recv_buffer_size(4096).unwrap();
        listening.bind("127.0.0.1:0".parse().unwrap()).unwrap();
        let listener = listening.listen(1).unwrap();
        let addr = listener.local_addr().unwrap();
        let connecting = tokio::net::TcpSocket::new_v4().unwrap();
        connecting.set_send_buffer_size(4096).unwrap();
        let (stream, accepted) = tokio::join!(connecting.connect(addr), listener.accept());
        let (mut accepted, _) = accepted.unwrap();

        let peer = Arc::new(Peer::new());
        {
            let mut state = peer.state();
            state.connection = Some(Connection::new((stream.unwrap(), None)));
            state.link = Link::Up;
        }
        let frames: Vec<Vec<u8>> = (0..400u32).map(|n| n.to_le_bytes().repeat(250)).collect();
        for frame in &frames {
            peer.send(addr, frame.clone(), Delivery::Reliable).unwrap();
        }
        // Nothing has been read, so the kernel buffers are full and later frames were queued.
        assert!(!peer.state().queue.is_empty(), "every frame fitted in the kernel buffers; the test proves nothing");
        let down_events: DownEvents = Arc::default();
        let writer = tokio::spawn(writer(addr, Arc::clone(&peer), Arc::clone(&down_events), None));

        let mut expected = Vec::new();
        encode_batch(&frames, None, &mut expected);
        let mut received = vec![0u8; expected.len()];
        tokio::time::timeout(Duration::from_secs(20), accepted.read_exact(&mut received)).await.unwrap().unwrap();
        assert!(received == expected, "the bytes on the connection are not the frames in send order");
        peer.state().closed = true;
        peer.wake.notify_one();
        tokio::time::timeout(Duration::from_secs(20), writer).await.unwrap().unwrap();
        assert!(down_events.lock().unwrap().is_empty());
    }
}
