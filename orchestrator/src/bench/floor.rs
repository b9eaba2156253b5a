//! The transport floor: a ping-pong between this process and an echo peer, a second copy of the
//! orchestrator's own executable started as `orchestrator bench-echo`.
//!
//! Both sides talk through [`wire::transport::Mailbox`], the very path a fleet's messages take
//! (frame encoding, the transport's IO thread or tokio streams, decoding), so the round trip is
//! the least a token hop can cost on that transport. On TCP a bare-socket ping-pong (blocking
//! std sockets, `TCP_NODELAY`, no framing) is measured too, as the kernel's own floor. A bare
//! iceoryx2 ping-pong without the `Mailbox` is a criterion bench in `wire`, not here.
//!
//! The peer dies with the orchestrator (`PR_SET_PDEATHSIG`), is told to stop when the
//! measurement ends, and is always reaped.

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use coord::coverage::fast::messages::{Epoch, FastMessage, Token};
use coord::coverage::map::{CellState, CellUpdate};
use coord::coverage::node::{CoverageEvent, CoverageMessage, NodeEvent, Peer};
use coord::coverage::Rank;
use coord::grid::Cell;
use fleet_process::TransportArgs;
use serde::Serialize;
use tokio::process::Command;
use wire::messages::{orchestrator_to_robot, robot_to_orchestrator, Message};
use wire::transport::{Mailbox, TransportKind};
use wire::Endpoint;

use super::stats::Summary;
use crate::live::{fleet_transport, spawn, STARTUP_PATIENCE, STOP_PATIENCE};

/// The endpoint the echo peer answers as.
const PEER: Endpoint = Endpoint::Robot(Rank(0));
/// How long one reply may take before the measurement is abandoned.
const REPLY_PATIENCE: Duration = Duration::from_secs(5);
/// Round trips discarded before measuring (connections, page faults, caches).
const WARMUP: usize = 50;

/// `orchestrator bench-echo`: the peer's flags (hidden from `--help`).
#[derive(Debug, Clone, clap::Args)]
pub struct EchoFlags {
    /// The Mailbox transport, as every fleet process takes it.
    #[command(flatten)]
    pub transport: TransportArgs,
    /// Instead of a Mailbox: connect to this address and echo blocks of `--bytes` bytes.
    #[arg(long)]
    pub bare_tcp: Option<SocketAddr>,
    /// The block size of `--bare-tcp`.
    #[arg(long, default_value_t = 256)]
    pub bytes: usize,
}

/// One floor measurement.
#[derive(Debug, Clone, Serialize)]
pub struct FloorResult {
    /// `iceoryx2` or `tcp`.
    pub transport: String,
    /// `mailbox` (wire's Mailbox on both sides) or `bare-socket` (TCP only, no framing).
    pub path: String,
    /// `256-byte` or `fast-token` (a FAST token carrying nine cell updates per robot of a team of four).
    pub payload: String,
    /// Bytes on the wire per message (the whole frame for `mailbox`).
    pub frame_bytes: usize,
    /// Round-trip time.
    pub round_trip: Summary,
}

/// The peer's main: echoes every message back to its sender until told to stop.
pub fn echo_main(flags: &EchoFlags) -> anyhow::Result<()> {
    fleet_process::die_with_parent();
    if let Some(address) = flags.bare_tcp {
        return bare_echo(address, flags.bytes);
    }
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    runtime.block_on(async {
        let directory = flags.transport.directory(PEER).map_err(|e| anyhow::anyhow!("bench-echo: {e}"))?;
        let mut mailbox = Mailbox::open(PEER, &directory).await.context("opening the echo peer's inbox")?;
        let ready =
            Message::RobotToOrchestrator(robot_to_orchestrator::Message::Ready { node: Peer::Robot(Rank(0)), pid: std::process::id() });
        mailbox.send(Endpoint::Orchestrator, &ready).context("reporting ready")?;
        // Repeat `Ready` until the first ping, as robot nodes do: a message sent before the
        // transport has connected both ends may be lost.
        let mut pinged = false;
        let mut repeat = tokio::time::interval(std::time::Duration::from_millis(200));
        loop {
            let received = tokio::select! {
                received = mailbox.recv() => received,
                _ = repeat.tick(), if !pinged => {
                    mailbox.send(Endpoint::Orchestrator, &ready).context("reporting ready")?;
                    continue;
                }
            };
            let Some(received) = received else { break };
            pinged = true;
            match received {
                Ok(envelope) => match envelope.message {
                    Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop) => break,
                    message => mailbox.send(envelope.from, &message).with_context(|| format!("echoing to {}", envelope.from))?,
                },
                Err(error) => tracing::warn!(%error, "dropping a malformed frame"),
            }
        }
        Ok(())
    })
}

fn bare_echo(address: SocketAddr, bytes: usize) -> anyhow::Result<()> {
    let mut stream = TcpStream::connect(address).with_context(|| format!("connecting to {address}"))?;
    stream.set_nodelay(true).context("setting TCP_NODELAY")?;
    let mut buffer = vec![0u8; bytes];
    loop {
        match stream.read_exact(&mut buffer) {
            Ok(()) => stream.write_all(&buffer).context("echoing")?,
            // The bench closed the connection: done.
            Err(error) if error.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(error) => return Err(error).context("reading a block"),
        }
    }
}

/// The two payloads: a frame of exactly 256 bytes (a trace note padded to size) and a FAST token
/// with 36 cell updates, the most a team of four carries (nine cells per robot per round).
fn payloads() -> anyhow::Result<Vec<(&'static str, Message)>> {
    let note = |length: usize| {
        Message::RobotToOrchestrator(robot_to_orchestrator::Message::Event {
            node: Peer::Robot(Rank(0)),
            event: NodeEvent::Coverage(CoverageEvent::Note { what: "x".repeat(length) }),
            wall_us: 0,
            input_sent_us: 0,
        })
    };
    let frame_len = |message: &Message| wire::frame::encode(Endpoint::Orchestrator, message).map(|b| b.len());
    let mut length = 0;
    while frame_len(&note(length)).context("encoding the 256-byte payload")? < 256 {
        length += 1;
    }
    let updates = (0..36u16).map(|i| CellUpdate { cell: Cell::new(10 + i / 6, 10 + i % 6), state: CellState::Frontier }).collect();
    let token =
        Token { seq: 1234, epoch: Epoch::INITIAL, round: 77, from: Rank(0), to: Rank(1), updates, full_map: None, complete_by: None };
    Ok(vec![("256-byte", note(length)), ("fast-token", Message::RobotToRobot(CoverageMessage::Fast(FastMessage::Token(token))))])
}

/// Measures the Mailbox round trip on `kind` with `samples` round trips per payload; the peer's
/// log goes to `logs/echo-<kind>.log`.
pub async fn mailbox_floor(kind: TransportKind, samples: usize, logs: &Path) -> anyhow::Result<Vec<FloorResult>> {
    let payloads = payloads()?;
    let max_bytes = 64 * 1024;
    let (directory, transport_args) =
        fleet_transport(kind, "127.0.0.1", &[Endpoint::Orchestrator, PEER], &BTreeMap::new(), 2, max_bytes, None)?;
    let mut mailbox = Mailbox::open(Endpoint::Orchestrator, &directory).await.context("opening the bench's inbox")?;
    let me = std::env::current_exe().context("locating the orchestrator executable")?;
    let mut cmd = Command::new(me);
    cmd.arg("bench-echo").args(&transport_args);
    let mut peer = spawn(cmd, &logs.join(format!("echo-{kind}.log"))).context("starting the echo peer")?;
    let measured = async {
        await_peer_ready(&mut mailbox).await?;
        let mut results = Vec::new();
        for (label, message) in &payloads {
            let frame_bytes = wire::frame::encode(Endpoint::Orchestrator, message).context("encoding a payload")?.len();
            let mut times = Vec::with_capacity(samples);
            for i in 0..WARMUP + samples {
                let sent = Instant::now();
                mailbox.send(PEER, message).context("sending a ping")?;
                loop {
                    match tokio::time::timeout(REPLY_PATIENCE, mailbox.recv()).await {
                        // A repeated `Ready` sent before the peer saw its first ping.
                        Ok(Some(Ok(envelope))) if is_ready(&envelope.message) => continue,
                        Ok(Some(Ok(_))) => break,
                        Ok(Some(Err(error))) => bail!("the echo peer sent a malformed frame: {error}"),
                        Ok(None) => bail!("the bench's inbox closed"),
                        Err(_) => bail!("no echo within {} s ({label}, round trip {i})", REPLY_PATIENCE.as_secs()),
                    }
                }
                if i >= WARMUP {
                    times.push(sent.elapsed().as_secs_f64() * 1e6);
                }
            }
            let round_trip = Summary::of(&times, "us", 0.001).context("no round trips measured")?;
            results.push(FloorResult {
                transport: kind.to_string(),
                path: "mailbox".into(),
                payload: (*label).into(),
                frame_bytes,
                round_trip,
            });
        }
        Ok(results)
    }
    .await;
    // Stop and reap the peer whatever happened.
    let _ = mailbox.send(PEER, &Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop));
    if tokio::time::timeout(STOP_PATIENCE, peer.child.wait()).await.is_err() {
        let _ = peer.child.start_kill();
        let _ = tokio::time::timeout(STOP_PATIENCE, peer.child.wait()).await;
    }
    drop(mailbox);
    if kind == TransportKind::Iceoryx2 {
        if let Err(error) = wire::transport::iceoryx2::cleanup_dead_nodes() {
            tracing::warn!(%error, "iceoryx2 dead-node cleanup failed");
        }
    }
    measured.with_context(|| format!("the {kind} Mailbox ping-pong failed; see {}", logs.join(format!("echo-{kind}.log")).display()))
}

fn is_ready(message: &Message) -> bool {
    matches!(message, Message::RobotToOrchestrator(robot_to_orchestrator::Message::Ready { .. }))
}

async fn await_peer_ready(mailbox: &mut Mailbox) -> anyhow::Result<()> {
    let deadline = tokio::time::Instant::now() + STARTUP_PATIENCE;
    loop {
        match tokio::time::timeout_at(deadline, mailbox.recv()).await {
            Ok(Some(Ok(envelope))) => {
                if is_ready(&envelope.message) {
                    return Ok(());
                }
            }
            Ok(Some(Err(error))) => tracing::warn!(%error, "dropping a malformed frame"),
            Ok(None) => bail!("the bench's inbox closed"),
            Err(_) => bail!("the echo peer did not report ready within {} s", STARTUP_PATIENCE.as_secs()),
        }
    }
}

/// The bare TCP floor: 256-byte blocks over one loopback connection, blocking sockets on both
/// sides. Runs without the async runtime (it would only add wake-ups to the floor).
pub fn bare_tcp_floor(samples: usize, logs: &Path) -> anyhow::Result<FloorResult> {
    const BYTES: usize = 256;
    let listener = TcpListener::bind("127.0.0.1:0").context("binding a loopback listener")?;
    let address = listener.local_addr().context("reading the listener's address")?;
    let me = std::env::current_exe().context("locating the orchestrator executable")?;
    let log_path = logs.join("echo-bare-tcp.log");
    let log = std::fs::File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
    let mut peer = std::process::Command::new(me)
        .args(["bench-echo", "--bare-tcp", &address.to_string(), "--bytes", &BYTES.to_string()])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(log)
        .spawn()
        .context("starting the bare-TCP echo peer")?;
    let measured = (|| {
        listener.set_nonblocking(true).context("making the listener non-blocking")?;
        let deadline = Instant::now() + STARTUP_PATIENCE;
        let mut stream = loop {
            match listener.accept() {
                Ok((stream, _)) => break stream,
                Err(error) if error.kind() == std::io::ErrorKind::WouldBlock => {
                    if Instant::now() > deadline {
                        bail!("the bare-TCP echo peer did not connect within {} s", STARTUP_PATIENCE.as_secs());
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(error) => return Err(error).context("accepting the echo peer"),
            }
        };
        stream.set_nonblocking(false).context("making the connection blocking")?;
        stream.set_nodelay(true).context("setting TCP_NODELAY")?;
        stream.set_read_timeout(Some(REPLY_PATIENCE)).context("setting a read timeout")?;
        let ping = [0x5au8; BYTES];
        let mut pong = [0u8; BYTES];
        let mut times = Vec::with_capacity(samples);
        for i in 0..WARMUP + samples {
            let sent = Instant::now();
            stream.write_all(&ping).context("sending a ping")?;
            stream.read_exact(&mut pong).with_context(|| format!("reading echo {i}"))?;
            if i >= WARMUP {
                times.push(sent.elapsed().as_secs_f64() * 1e6);
            }
        }
        let round_trip = Summary::of(&times, "us", 0.001).context("no round trips measured")?;
        Ok(FloorResult { transport: "tcp".into(), path: "bare-socket".into(), payload: "256-byte".into(), frame_bytes: BYTES, round_trip })
    })();
    // Closing the connection ends the peer; kill it if it lingers, and reap it either way.
    let deadline = Instant::now() + STOP_PATIENCE;
    while matches!(peer.try_wait(), Ok(None)) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = peer.kill();
    let _ = peer.wait();
    measured.with_context(|| format!("the bare TCP ping-pong failed; see {}", log_path.display()))
}
