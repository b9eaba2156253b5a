//! Transports behind one interface: a [`Mailbox`] per process, opened from a [`Directory`].
//!
//! - [`iceoryx2`]: same host, shared memory, one publish-subscribe inbox per endpoint plus an
//!   event service for wake-ups (pinned to iceoryx2 0.10.0).
//! - [`tcp`]: across hosts, length-prefixed frames over tokio TCP streams.
//!
//! The configuration picks one with `transport = "iceoryx2" | "tcp"`. Either way a process sees
//! the same thing: `send(endpoint, message)` and `recv() -> Envelope`.

pub mod iceoryx2;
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

#[derive(Debug)]
enum Inner {
    Tcp(TcpMailbox, BTreeMap<Endpoint, SocketAddr>),
    Iceoryx2(Iceoryx2Mailbox),
}

/// One process's inbox plus its way of reaching the others.
#[derive(Debug)]
pub struct Mailbox {
    me: Endpoint,
    inner: Inner,
}

impl Mailbox {
    /// Opens `me`'s inbox. Must be called inside a tokio runtime.
    pub async fn open(me: Endpoint, directory: &Directory) -> Result<Mailbox, TransportError> {
        let inner = match directory {
            Directory::Tcp { addresses, bind } => {
                let addr = bind.or_else(|| addresses.get(&me).copied()).ok_or(TransportError::UnknownEndpoint(me))?;
                Inner::Tcp(TcpMailbox::open(addr).await?, addresses.clone())
            }
            Directory::Iceoryx2 { fleet, sizing } => Inner::Iceoryx2(Iceoryx2Mailbox::open(fleet, &me.name(), *sizing)?),
        };
        Ok(Mailbox { me, inner })
    }

    /// This process's endpoint.
    pub fn endpoint(&self) -> Endpoint {
        self.me
    }

    /// The TCP address actually listened on, if TCP.
    pub fn tcp_local_addr(&self) -> Option<SocketAddr> {
        match &self.inner {
            Inner::Tcp(mailbox, _) => Some(mailbox.local_addr()),
            Inner::Iceoryx2(_) => None,
        }
    }

    /// Sends `message` to `to`. Does not wait for delivery.
    pub fn send(&self, to: Endpoint, message: &Message) -> Result<(), TransportError> {
        let bytes = frame::encode(self.me, message)?;
        match &self.inner {
            Inner::Tcp(mailbox, addresses) => {
                let addr = addresses.get(&to).copied().ok_or(TransportError::UnknownEndpoint(to))?;
                mailbox.send(addr, bytes);
                Ok(())
            }
            Inner::Iceoryx2(mailbox) => Ok(mailbox.send(&to.name(), bytes)?),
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
