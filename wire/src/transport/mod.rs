//! Transports behind one interface: a [`Mailbox`] per process, opened from a [`Directory`].
//!
//! - [`iceoryx2`]: same host, shared memory, one publish-subscribe inbox per endpoint plus an
//!   event service for wake-ups (pinned to iceoryx2 0.10.0).
//! - [`tcp`]: across hosts, length-prefixed frames over tokio TCP streams.
//!
//! The configuration picks one with `transport = "iceoryx2" | "tcp"`. Either way a process sees
//! the same thing: `send(endpoint, message)` and `recv() -> Envelope`.
//!
//! Both transports share one contract (each module documents its details):
//!
//! - `send` never blocks the caller (a tokio runtime thread): it publishes at once (iceoryx2,
//!   once the route is open) or appends to a per-destination queue and wakes the transport's IO
//!   thread or task; the first send to an endpoint does not wait for a connection or a
//!   publisher. `recv` waits on the runtime's reactor: the receiving task is woken by the
//!   sender's notification or the socket itself, not by another thread of this process.
//! - Every queue is bounded. A full outbound queue refuses a [`Delivery::Reliable`] message
//!   with an error ([`TransportError::is_queue_full`]); a [`Delivery::DropOldest`] message
//!   evicts the oldest droppable message instead. A full inbound queue stops the transport from
//!   reading, which pushes back on the senders.
//! - Messages between one pair of endpoints arrive in send order, or not at all.

pub mod auth;
pub mod iceoryx2;
pub mod samples;
pub mod tcp;

use std::collections::BTreeMap;
use std::net::SocketAddr;

use serde::{Deserialize, Serialize};

use self::iceoryx2::{Iceoryx2Error, Iceoryx2Mailbox, Iceoryx2Sizing};
use self::tcp::{TcpError, TcpMailbox};
use crate::endpoint::Endpoint;
use crate::frame::{self, Envelope, FrameError};
use crate::messages::Message;

/// Which transport a fleet uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TransportKind {
    /// Shared memory on one host.
    Iceoryx2,
    /// TCP, for fleets spanning hosts.
    Tcp,
}

impl std::str::FromStr for TransportKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "iceoryx2" => Ok(TransportKind::Iceoryx2),
            "tcp" => Ok(TransportKind::Tcp),
            other => Err(format!("unknown transport {other:?}: expected \"iceoryx2\" or \"tcp\"")),
        }
    }
}

impl std::fmt::Display for TransportKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            TransportKind::Iceoryx2 => "iceoryx2",
            TransportKind::Tcp => "tcp",
        })
    }
}

/// What a transport may do with a message whose destination queue is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Refuse it with an error: the caller learns the receiver is not keeping up (back-pressure).
    /// For messages that must not be lost silently, such as the token or a map update.
    Reliable,
    /// Make room by dropping the oldest droppable message of that queue (or this message, if
    /// the queue holds only reliable ones); never an error. For periodic messages whose newest
    /// copy supersedes the older ones, such as heartbeats.
    DropOldest,
}

/// Where every endpoint of a fleet can be reached.
#[derive(Debug, Clone)]
pub enum Directory {
    /// TCP addresses of every endpoint; `bind` overrides the address this process listens on
    /// (e.g. `0.0.0.0:PORT` on a robot reached from another host).
    Tcp {
        /// Advertised address of each endpoint.
        addresses: BTreeMap<Endpoint, SocketAddr>,
        /// Local listen address, if not the advertised one.
        bind: Option<SocketAddr>,
        /// The fleet secret every connection is authenticated with (`auth`), if any.
        key: Option<std::sync::Arc<auth::FleetKey>>,
    },
    /// A fleet name, unique per run, that prefixes every iceoryx2 service.
    Iceoryx2 {
        /// The fleet's service prefix.
        fleet: String,
        /// Service sizing, the same in every process of the fleet.
        sizing: Iceoryx2Sizing,
    },
}

/// Why a transport operation failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The iceoryx2 transport failed.
    #[error(transparent)]
    Iceoryx2(#[from] Iceoryx2Error),
    /// The TCP transport failed.
    #[error(transparent)]
    Tcp(#[from] TcpError),
    /// The directory has no address for an endpoint.
    #[error("no address known for endpoint {0}")]
    UnknownEndpoint(Endpoint),
    /// A message could not be encoded.
    #[error(transparent)]
    Encode(#[from] FrameError),
}

impl TransportError {
    /// Whether the destination's outbound queue was full (a reliable message was refused).
    pub fn is_queue_full(&self) -> bool {
        matches!(self, TransportError::Iceoryx2(Iceoryx2Error::QueueFull { .. }) | TransportError::Tcp(TcpError::QueueFull { .. }))
    }

    /// Whether the destination is known down (TCP: its connection closed or was refused).
    pub fn is_peer_down(&self) -> bool {
        matches!(self, TransportError::Tcp(TcpError::PeerDown { .. }))
    }
}

#[derive(Debug)]
enum Inner {
    Tcp(TcpMailbox, BTreeMap<Endpoint, SocketAddr>),
    // Boxed: the iceoryx2 mailbox is several times larger than the TCP one.
    Iceoryx2(Box<Iceoryx2Mailbox>),
}

/// One process's inbox plus its way of reaching the others.
#[derive(Debug)]
pub struct Mailbox {
    me: Endpoint,
    inner: Inner,
}

impl Mailbox {
    /// Opens `me`'s inbox. Must be called inside a tokio runtime; it never blocks the runtime
    /// thread (the iceoryx2 IO thread's readiness is awaited).
    pub async fn open(me: Endpoint, directory: &Directory) -> Result<Mailbox, TransportError> {
        let inner = match directory {
            Directory::Tcp { addresses, bind, key } => {
                let addr = bind.or_else(|| addresses.get(&me).copied()).ok_or(TransportError::UnknownEndpoint(me))?;
                Inner::Tcp(TcpMailbox::open(addr, key.clone()).await?, addresses.clone())
            }
            Directory::Iceoryx2 { fleet, sizing } => {
                Inner::Iceoryx2(Box::new(Iceoryx2Mailbox::open_async(fleet, &me.name(), *sizing).await?))
            }
        };
        Ok(Mailbox { me, inner })
    }

    /// This process's endpoint.
    pub fn endpoint(&self) -> Endpoint {
        self.me
    }

    /// The iceoryx2 fleet name (the prefix of its services), if iceoryx2.
    pub fn iceoryx2_fleet(&self) -> Option<&str> {
        match &self.inner {
            Inner::Tcp(..) => None,
            Inner::Iceoryx2(mailbox) => Some(mailbox.fleet()),
        }
    }

    /// The TCP address actually listened on, if TCP.
    pub fn tcp_local_addr(&self) -> Option<SocketAddr> {
        match &self.inner {
            Inner::Tcp(mailbox, _) => Some(mailbox.local_addr()),
            Inner::Iceoryx2(_) => None,
        }
    }

    /// Sends `message` to `to` as a [`Delivery::Reliable`] message. Never blocks and does not
    /// wait for delivery; fails if `to`'s outbound queue is full or (TCP) `to` is known down.
    pub fn send(&self, to: Endpoint, message: &Message) -> Result<(), TransportError> {
        self.send_with(to, message, Delivery::Reliable)
    }

    /// Sends `message` to `to` as a [`Delivery::DropOldest`] message (heartbeats and other
    /// periodic messages): a full queue drops the oldest such message instead of failing.
    pub fn send_droppable(&self, to: Endpoint, message: &Message) -> Result<(), TransportError> {
        self.send_with(to, message, Delivery::DropOldest)
    }

    /// Sends `message` to `to` with the given policy for a full queue. Never blocks.
    pub fn send_with(&self, to: Endpoint, message: &Message, delivery: Delivery) -> Result<(), TransportError> {
        let bytes = frame::encode(self.me, message)?;
        match &self.inner {
            Inner::Tcp(mailbox, addresses) => {
                let addr = addresses.get(&to).copied().ok_or(TransportError::UnknownEndpoint(to))?;
                Ok(mailbox.send_with(addr, bytes, delivery)?)
            }
            Inner::Iceoryx2(mailbox) => Ok(mailbox.send_with(&to.name(), bytes, delivery)?),
        }
    }

    /// Sends `message` to `to` as a [`Delivery::Reliable`] message whose receiver need not be
    /// woken at once: it is woken by the next [`Mailbox::wake_deferred`], which the caller must
    /// make before it next waits. The message is in the receiver's inbox (iceoryx2) or queue
    /// (TCP) when this returns, so every receiver still sees each sender's messages in send
    /// order and a message sent before another is in its inbox first; only the order of the
    /// wake-ups changes. A host uses it to wake the token's receiver before the world and the
    /// orchestrator (see robot-node). TCP: the same as [`Mailbox::send`]: the frame is written to
    /// the socket at once when the connection is idle (the kernel then wakes the receiver, which
    /// cannot be put off), else queued for the peer's writer task.
    pub fn send_deferred(&self, to: Endpoint, message: &Message) -> Result<(), TransportError> {
        let bytes = frame::encode(self.me, message)?;
        match &self.inner {
            Inner::Tcp(mailbox, addresses) => {
                let addr = addresses.get(&to).copied().ok_or(TransportError::UnknownEndpoint(to))?;
                Ok(mailbox.send_with(addr, bytes, Delivery::Reliable)?)
            }
            Inner::Iceoryx2(mailbox) => Ok(mailbox.send_deferred(&to.name(), bytes, Delivery::Reliable)?),
        }
    }

    /// Wakes every receiver that [`Mailbox::send_deferred`] has not woken yet (TCP: nothing to do,
    /// see there).
    pub fn wake_deferred(&self) {
        match &self.inner {
            Inner::Tcp(..) => {}
            Inner::Iceoryx2(mailbox) => mailbox.wake_deferred(),
        }
    }

    /// Gets ready to send to `to`, without sending: iceoryx2 opens its publisher in the
    /// background ([`Iceoryx2Mailbox::prepare`]); TCP does nothing (it connects on the first
    /// send, which costs a loopback round trip).
    /// `now`: at once rather than spaced out with the others (for a fleet not running yet).
    pub fn prepare(&self, to: Endpoint, now: bool) -> Result<(), TransportError> {
        match &self.inner {
            Inner::Tcp(..) => Ok(()),
            Inner::Iceoryx2(mailbox) => Ok(mailbox.prepare(&to.name(), now)?),
        }
    }

    /// How many routes asked for by [`Mailbox::prepare`] are not open yet (always 0 on TCP).
    pub fn routes_being_prepared(&self) -> usize {
        match &self.inner {
            Inner::Tcp(..) => 0,
            Inner::Iceoryx2(mailbox) => mailbox.routes_being_prepared(),
        }
    }

    /// Asks the transport to report `endpoint`'s death through [`Mailbox::poll_peer_down`]. TCP
    /// reports every peer it had a connection to anyway (nothing to do); iceoryx2 starts its
    /// dead-node watch ([`iceoryx2::NodeWatch`]) for it. For peers no supervisor of ours started:
    /// a supervisor that reaps its children knows of their deaths sooner and for certain.
    pub fn watch(&self, endpoint: Endpoint) {
        match &self.inner {
            Inner::Tcp(..) => {}
            Inner::Iceoryx2(mailbox) => mailbox.watch(&endpoint.name()),
        }
    }

    /// The next endpoint whose process the transport lost since the last call, if the transport
    /// can tell; one report per transition. TCP: a peer this process had a connection to, whose
    /// connection the peer's kernel closed (its process died or exited) or that failed or
    /// refused a reconnection. iceoryx2: an endpoint given to [`Mailbox::watch`] whose node is
    /// listed dead or has gone. A report means "the transport lost the peer", not "the peer is
    /// dead for good": a restarted process may come back.
    pub fn poll_peer_down(&self) -> Option<Endpoint> {
        match &self.inner {
            Inner::Tcp(mailbox, addresses) => loop {
                let addr = mailbox.poll_peer_down()?;
                // Several endpoints may share an address only in a broken directory; report the first.
                if let Some((endpoint, _)) = addresses.iter().find(|(_, a)| **a == addr) {
                    return Some(*endpoint);
                }
            },
            Inner::Iceoryx2(mailbox) => loop {
                // A name that does not parse was never given to `watch`; skip it.
                if let Some(endpoint) = Endpoint::parse(&mailbox.poll_peer_down()?) {
                    return Some(endpoint);
                }
            },
        }
    }

    /// The next message for this process: `None` once the transport has stopped, `Some(Err)` for
    /// bytes that are not a frame of this protocol (the caller logs and carries on).
    pub async fn recv(&mut self) -> Option<Result<Envelope, FrameError>> {
        let bytes = match &mut self.inner {
            Inner::Tcp(mailbox, _) => mailbox.recv().await?,
            Inner::Iceoryx2(mailbox) => mailbox.recv().await?,
        };
        Some(frame::decode(&bytes))
    }

    /// The next well-formed message, or `None` once the inbox has closed. A frame that does not
    /// decode (another protocol version, a corrupt body) is logged and skipped, so no process
    /// stops for one bad frame. Cancel-safe as [`Mailbox::recv`] is: a call cancelled after it
    /// took a malformed frame loses only that frame.
    pub async fn recv_envelope(&mut self) -> Option<Envelope> {
        loop {
            match self.recv().await? {
                Ok(envelope) => return Some(envelope),
                Err(error) => tracing::warn!(%error, "dropping a malformed frame"),
            }
        }
    }
}

/// Parses `name=host:port,name=host:port` (names as [`Endpoint::name`] writes them).
pub fn parse_tcp_addresses(text: &str) -> Result<BTreeMap<Endpoint, SocketAddr>, String> {
    let mut addresses = BTreeMap::new();
    for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (name, addr) = item.split_once('=').ok_or_else(|| format!("{item:?} is not NAME=HOST:PORT"))?;
        let endpoint = Endpoint::parse(name).ok_or_else(|| format!("{name:?} is not an endpoint (world, orchestrator, robot-N)"))?;
        let addr: SocketAddr = addr.parse().map_err(|e| format!("{addr:?} is not HOST:PORT: {e}"))?;
        addresses.insert(endpoint, addr);
    }
    Ok(addresses)
}

/// Formats addresses for [`parse_tcp_addresses`].
pub fn format_tcp_addresses(addresses: &BTreeMap<Endpoint, SocketAddr>) -> String {
    addresses.iter().map(|(e, a)| format!("{}={a}", e.name())).collect::<Vec<_>>().join(",")
}
