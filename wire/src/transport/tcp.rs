//! The cross-host transport: one TCP listener per process, one outgoing connection per peer.
//!
//! Each frame travels with a 4-byte little-endian length prefix. A connection that sends
//! something that is not a frame of our protocol (garbage, another protocol version, an
//! oversized length) is logged and dropped; the process keeps running. Outgoing connections are
//! opened on first use and retried for a bounded time, which covers peers still starting up;
//! messages to a peer that stays unreachable (a dead robot) are dropped with a warning, which is
//! the "sender can detect the receiver is unreachable" of thesis 5.4.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Mutex;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;

use crate::frame::MAX_FRAME_BYTES;

/// How long a sender keeps trying to connect to a peer before dropping what it queued.
const CONNECT_PATIENCE: Duration = Duration::from_secs(5);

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
}

/// A process's TCP inbox and its outgoing connections.
#[derive(Debug)]
pub struct TcpMailbox {
    local: SocketAddr,
    inbound: mpsc::UnboundedReceiver<Vec<u8>>,
    outgoing: Mutex<BTreeMap<SocketAddr, mpsc::UnboundedSender<Vec<u8>>>>,
}

impl TcpMailbox {
    /// Listens on `bind` and starts accepting peers. Must be called inside a tokio runtime.
    pub async fn open(bind: SocketAddr) -> Result<TcpMailbox, TcpError> {
        let listener = TcpListener::bind(bind).await.map_err(|cause| TcpError::Bind { addr: bind, cause })?;
        let local = listener.local_addr().map_err(|cause| TcpError::Bind { addr: bind, cause })?;
        let (tx, inbound) = mpsc::unbounded_channel();
        tokio::spawn(accept_loop(listener, tx));
        Ok(TcpMailbox { local, inbound, outgoing: Mutex::new(BTreeMap::new()) })
    }

    /// The address actually bound (useful when binding port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Queues a frame for `to`. Never blocks.
    pub fn send(&self, to: SocketAddr, frame: Vec<u8>) {
        // A poisoned lock only means another sender panicked mid-insert; the map is still usable.
        let mut outgoing = self.outgoing.lock().unwrap_or_else(|e| e.into_inner());
        let sender = outgoing.entry(to).or_insert_with(|| {
            let (tx, rx) = mpsc::unbounded_channel();
            tokio::spawn(writer(to, rx));
            tx
        });
        if let Err(mpsc::error::SendError(frame)) = sender.send(frame) {
            // The writer gave up on this peer earlier; start a fresh one.
            let (tx, rx) = mpsc::unbounded_channel();
            tokio::spawn(writer(to, rx));
            let _ = tx.send(frame);
            *sender = tx;
        }
    }

    /// The next frame received from any peer.
    pub async fn recv(&mut self) -> Option<Vec<u8>> {
        self.inbound.recv().await
    }
}

async fn accept_loop(listener: TcpListener, tx: mpsc::UnboundedSender<Vec<u8>>) {
    loop {
        match listener.accept().await {
            Ok((stream, peer)) => {
                let _ = stream.set_nodelay(true);
                tokio::spawn(read_frames(stream, peer, tx.clone()));
            }
            Err(error) => {
                tracing::warn!(%error, "accepting a connection failed");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
        if tx.is_closed() {
            return;
        }
    }
}

async fn read_frames(mut stream: TcpStream, peer: SocketAddr, tx: mpsc::UnboundedSender<Vec<u8>>) {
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
        // Check the header here so a bad peer is cut off at once; the receiver decodes the body.
        if let Err(error) = crate::frame::check_header(&frame) {
            tracing::warn!(%peer, %error, "dropping connection");
            return;
        }
        if tx.send(frame).is_err() {
            return;
        }
    }
}

async fn writer(to: SocketAddr, mut rx: mpsc::UnboundedReceiver<Vec<u8>>) {
    let mut stream: Option<TcpStream> = None;
    while let Some(frame) = rx.recv().await {
        let mut attempts = 0;
        loop {
            if stream.is_none() {
                stream = connect(to).await;
                if stream.is_none() {
                    tracing::warn!(%to, "peer unreachable; dropping a message");
                    break;
                }
            }
            let Some(s) = stream.as_mut() else { break };
            let mut bytes = Vec::with_capacity(frame.len() + 4);
            bytes.extend_from_slice(&(frame.len() as u32).to_le_bytes());
            bytes.extend_from_slice(&frame);
            match s.write_all(&bytes).await {
                Ok(()) => break,
                Err(error) => {
                    stream = None;
                    attempts += 1;
                    if attempts > 1 {
                        tracing::warn!(%to, %error, "peer unreachable; dropping a message");
                        break;
                    }
                }
            }
        }
    }
}

async fn connect(to: SocketAddr) -> Option<TcpStream> {
    let deadline = tokio::time::Instant::now() + CONNECT_PATIENCE;
    loop {
        match TcpStream::connect(to).await {
            Ok(stream) => {
                let _ = stream.set_nodelay(true);
                return Some(stream);
            }
            Err(_) if tokio::time::Instant::now() < deadline => tokio::time::sleep(Duration::from_millis(25)).await,
            Err(_) => return None,
        }
    }
}
