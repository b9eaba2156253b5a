//! `orchestrator bridge hold --port PATH --listen SOCKET [--heartbeat-ms MS]`: the bridge process
//! that holds one e-puck's serial port and serves one robot-node at a time on a Unix socket,
//! relaying the node's SerCom request lines to the robot and the robot's bytes back unchanged
//! (wheel speeds clamped). When it must stop the robot is the IO-free rule
//! [`bridge::hold::Hold`]; this is the loop around it: the port, the socket, the clock, the
//! signals. The orchestrator starts one per e-puck of a live run (docs/bridge.md, "The bridge
//! process").
//!
//! A Unix socket rather than loopback TCP: it lives in the run's directory, so only the user
//! who owns the run can reach it (a TCP port on loopback is open to every local user), it needs
//! no port to be reserved, and it goes with the run's files.
//!
//! The port is opened exclusively (a second opener, a robot-node by hand or a probe, is
//! refused while it is held). The process asks to be sent SIGTERM when its parent dies, so a
//! dead orchestrator's robots are stopped too. Exit: 0 after SIGTERM or SIGINT (the robot
//! stopped), 2 for bad flags or a port or socket it cannot open, 1 when the robot's port fails
//! while it runs.

use std::io::{Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use bridge::hold::{Hold, Input, LineBuffer, Relay, Stop, DEFAULT_HEARTBEAT_TIMEOUT};
use bridge::sercom::{Reply, Request};
use serialport::{SerialPort, TTYPort};
use tokio::io::unix::AsyncFd;
use tokio::io::AsyncReadExt;
use tokio::net::{UnixListener, UnixStream};
use tokio::signal::unix::{signal, SignalKind};

/// How long the bridge waits for the robot's `s` after it sent `S`, to log the stop.
const STOP_ACK_LIMIT: Duration = Duration::from_millis(500);

/// `orchestrator bridge hold` flags.
#[derive(Debug, Clone, clap::Args)]
pub struct HoldFlags {
    /// The robot's serial port (`/dev/rfcomm0`, `/dev/ttyUSB0`, or an emulator's link).
    #[arg(long)]
    pub port: PathBuf,
    /// The Unix socket to serve the robot-node on (created, mode 0600; removed at exit).
    #[arg(long)]
    pub listen: PathBuf,
    /// Stop the robot when nothing came from the node for this many milliseconds (its requests
    /// and heartbeats, or the robot's last reply to it); give the node the same number.
    #[arg(long, default_value_t = DEFAULT_HEARTBEAT_TIMEOUT.as_millis() as u64)]
    pub heartbeat_ms: u64,
}

/// A flag or a file that makes the bridge unable to start (exit 2).
#[derive(Debug, thiserror::Error)]
pub enum HoldError {
    /// `--heartbeat-ms 0`.
    #[error("--heartbeat-ms must be at least 1")]
    ZeroHeartbeat,
    /// The port could not be opened.
    #[error(transparent)]
    Port(#[from] bridge_serial::LinkError),
    /// Something that is not a socket is where the socket should go.
    #[error("{0} exists and is not a socket; refusing to replace it")]
    NotASocket(PathBuf),
    /// The socket could not be made.
    #[error("cannot listen on {path}: {source}")]
    Listen {
        /// Where.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Runs the bridge until SIGTERM or SIGINT.
pub fn execute(flags: &HoldFlags) -> anyhow::Result<std::process::ExitCode> {
    if flags.heartbeat_ms == 0 {
        return Err(HoldError::ZeroHeartbeat.into());
    }
    fleet_process::die_with_parent();
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the bridge's runtime")?;
    runtime.block_on(serve(flags))
}

/// The node being served.
struct Node {
    stream: UnixStream,
    lines: LineBuffer,
}

/// What woke the loop.
enum Wake {
    Signal,
    Accepted(std::io::Result<UnixStream>),
    FromNode(std::io::Result<usize>),
    FromRobot(std::io::Result<usize>),
    Deadline,
}

async fn serve(flags: &HoldFlags) -> anyhow::Result<std::process::ExitCode> {
    let port_name = flags.port.display().to_string();
    let mut serial = bridge_serial::open_port(&flags.port).map_err(HoldError::Port)?;
    // Reads and writes below wait for readiness in the runtime, never in the port.
    serial.set_timeout(Duration::ZERO).context("setting the port's timeout")?;
    let mut port = watch(serial)?;
    let listener = listen(&flags.listen)?;
    let _socket = RemoveOnDrop(flags.listen.clone());
    let mut terminate = signal(SignalKind::terminate()).context("catching SIGTERM")?;
    let mut interrupt = signal(SignalKind::interrupt()).context("catching SIGINT")?;
    let mut hold = Hold::new(Duration::from_millis(flags.heartbeat_ms));
    let epoch = Instant::now();
    tracing::info!(port = %port_name, socket = %flags.listen.display(), heartbeat_ms = flags.heartbeat_ms, "holding the robot's port");
    println!("holding {port_name} for one robot-node at a time on {}", flags.listen.display());
    let mut node: Option<Node> = None;
    let mut from_node = [0u8; 512];
    let mut from_robot = [0u8; 512];
    loop {
        let deadline = hold.deadline().map(|at| tokio::time::Instant::from_std(epoch + at));
        let wake = tokio::select! {
            _ = terminate.recv() => Wake::Signal,
            _ = interrupt.recv() => Wake::Signal,
            // The served node first: its end is seen before a successor's connection.
            read = read_node(&mut node, &mut from_node) => Wake::FromNode(read),
            read = read_port(&mut port, &mut from_robot) => Wake::FromRobot(read),
            accepted = listener.accept() => Wake::Accepted(accepted.map(|(stream, _)| stream)),
            _ = sleep_until(deadline) => Wake::Deadline,
        };
        let now = epoch.elapsed();
        match wake {
            Wake::Signal => {
                let stop = hold.signalled();
                stop_robot(&mut port, &stop).await;
                return Ok(std::process::ExitCode::SUCCESS);
            }
            Wake::Accepted(Err(error)) => tracing::warn!(%error, "accepting a robot-node failed"),
            Wake::Accepted(Ok(stream)) => match hold.connect(now) {
                Ok(()) => {
                    tracing::info!("a robot-node connected");
                    node = Some(Node { stream, lines: LineBuffer::default() });
                }
                Err(busy) => tracing::error!(%busy, "refused a second robot-node"),
            },
            Wake::FromNode(read) => {
                let stop = match read {
                    // A node that dies with replies unread resets the connection: it closed it.
                    Ok(0) => hold.node_closed(),
                    Err(error) if error.kind() == std::io::ErrorKind::ConnectionReset => hold.node_closed(),
                    Ok(read) => relay_to_robot(&mut hold, node.as_mut(), &from_node[..read], now, &mut port).await,
                    Err(error) => hold.node_failed(error.to_string()),
                };
                if let Some(stop) = stop {
                    node = None;
                    stop_robot(&mut port, &stop).await;
                }
            }
            Wake::FromRobot(Err(error)) => {
                // The robot's link is gone: nothing can be stopped through it any more.
                tracing::error!(port = %port_name, %error, "the robot's port failed: stop the robot by hand");
                eprintln!("orchestrator: error: reading the robot's port {port_name}: {error}; stop the robot by hand");
                return Ok(std::process::ExitCode::FAILURE);
            }
            Wake::FromRobot(Ok(read)) => {
                let bytes = &from_robot[..read];
                let Some(served) = node.as_mut() else {
                    tracing::debug!(bytes = %String::from_utf8_lossy(bytes).trim(), "the robot spoke with no node to hear it");
                    continue;
                };
                if bytes.contains(&b'\n') {
                    hold.robot_line(now);
                }
                let stop = match served.stream.try_write(bytes) {
                    Ok(written) if written == bytes.len() => None,
                    Ok(_) => hold.node_not_reading(),
                    Err(error) if error.kind() == std::io::ErrorKind::WouldBlock => hold.node_not_reading(),
                    Err(error) => hold.node_failed(error.to_string()),
                };
                if let Some(stop) = stop {
                    node = None;
                    stop_robot(&mut port, &stop).await;
                }
            }
            Wake::Deadline => {
                if let Some(stop) = hold.tick(now) {
                    node = None;
                    stop_robot(&mut port, &stop).await;
                }
            }
        }
    }
}

/// Relays the node's complete lines to the robot; the stop if one is refused.
async fn relay_to_robot(
    hold: &mut Hold,
    node: Option<&mut Node>,
    bytes: &[u8],
    now: Duration,
    port: &mut AsyncFd<TTYPort>,
) -> Option<Stop> {
    let node = node?;
    for input in node.lines.push(bytes) {
        let relay = match input {
            Input::Line(line) => hold.node_line(&line, now),
            Input::Overlong(length) => hold.node_overlong(length).map_or(Relay::Nothing, Relay::Stop),
        };
        match relay {
            Relay::Forward(line) => {
                if let Err(error) = write_port(port, line.as_bytes()).await {
                    tracing::error!(%error, "writing to the robot's port failed");
                    return hold.node_failed(format!("the robot's port failed: {error}"));
                }
            }
            Relay::Stop(stop) => return Some(stop),
            Relay::Nothing => {}
        }
    }
    None
}

/// Sends `S` and logs why, and whether and how fast the robot acknowledged it.
async fn stop_robot(port: &mut AsyncFd<TTYPort>, stop: &Stop) {
    let since = Instant::now();
    let [left, right] = stop.wheels;
    tracing::warn!(reason = %stop.reason, left, right, "stopping the robot");
    if let Err(error) = write_port(port, Request::Stop.line().as_bytes()).await {
        tracing::error!(%error, reason = %stop.reason, "could not send S to the robot: stop it by hand");
        return;
    }
    let acknowledged = tokio::time::timeout(STOP_ACK_LIMIT, async {
        let mut received: Vec<u8> = Vec::new();
        let mut buffer = [0u8; 256];
        loop {
            let read = read_port(port, &mut buffer).await?;
            received.extend_from_slice(&buffer[..read]);
            while let Some(end) = received.iter().position(|&byte| byte == b'\n') {
                let line: Vec<u8> = received.drain(..=end).collect();
                let line = String::from_utf8_lossy(&line);
                if Reply::answers(&Request::Stop, &line) {
                    return Ok::<bool, std::io::Error>(matches!(Reply::parse(&Request::Stop, &line), Ok(Reply::Done)));
                }
            }
            if received.len() > 4 * bridge::sercom::MAX_LINE {
                received.clear();
            }
        }
    })
    .await;
    let stop_ms = since.elapsed().as_secs_f64() * 1000.0;
    match acknowledged {
        Ok(Ok(true)) => tracing::warn!(reason = %stop.reason, left, right, stop_ms, "stopped the robot (it acknowledged S)"),
        Ok(Ok(false)) => tracing::error!(reason = %stop.reason, "the robot refused S: stop it by hand"),
        Ok(Err(error)) => tracing::error!(%error, reason = %stop.reason, "reading the robot's answer to S failed: stop it by hand"),
        Err(_) => {
            tracing::error!(reason = %stop.reason, limit_ms = STOP_ACK_LIMIT.as_millis() as u64, "no answer to S: stop the robot by hand")
        }
    }
}

/// The port in the runtime's reactor, so its reads and writes wait there.
#[allow(unsafe_code)]
fn watch(serial: TTYPort) -> anyhow::Result<AsyncFd<TTYPort>> {
    // SAFETY: a `TTYPort` owns its descriptor and closes it only when dropped, and the
    // `AsyncFd` owns the port from here on (it is never swapped through `get_mut`), so the
    // descriptor stays open and the same for the `AsyncFd`'s whole life, as `register` requires.
    unsafe { AsyncFd::register(serial) }.map_err(|error| anyhow::anyhow!("watching the serial port: {error}"))
}

/// The next bytes from the node being served; never, if none is.
async fn read_node(node: &mut Option<Node>, buffer: &mut [u8]) -> std::io::Result<usize> {
    match node {
        Some(node) => node.stream.read(buffer).await,
        None => std::future::pending().await,
    }
}

/// The next bytes from the robot.
async fn read_port(port: &mut AsyncFd<TTYPort>, buffer: &mut [u8]) -> std::io::Result<usize> {
    loop {
        let mut ready = port.readable_mut().await?;
        match ready.try_io(|inner| would_block(inner.get_mut().read(buffer))) {
            Ok(Ok(0)) => return Err(std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "the port closed")),
            Ok(result) => return result,
            Err(_not_ready) => continue,
        }
    }
}

async fn write_port(port: &mut AsyncFd<TTYPort>, mut bytes: &[u8]) -> std::io::Result<()> {
    while !bytes.is_empty() {
        let mut ready = port.writable_mut().await?;
        match ready.try_io(|inner| would_block(inner.get_mut().write(bytes))) {
            Ok(Ok(written)) => bytes = &bytes[written..],
            Ok(Err(error)) => return Err(error),
            Err(_not_ready) => continue,
        }
    }
    Ok(())
}

/// The port waits for readiness itself, for at most its (zero) timeout, and says `TimedOut`
/// when it is not ready: to the runtime that is "would block".
fn would_block<T>(result: std::io::Result<T>) -> std::io::Result<T> {
    result.map_err(|error| if error.kind() == std::io::ErrorKind::TimedOut { std::io::ErrorKind::WouldBlock.into() } else { error })
}

async fn sleep_until(deadline: Option<tokio::time::Instant>) {
    match deadline {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}

/// Binds the socket at `path`, replacing a stale socket there (a bridge that was SIGKILLed) but
/// nothing else, readable and writable by this user alone.
fn listen(path: &Path) -> Result<UnixListener, HoldError> {
    use std::os::unix::fs::FileTypeExt;
    match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.file_type().is_socket() => {
            std::fs::remove_file(path).map_err(|source| HoldError::Listen { path: path.to_owned(), source })?;
        }
        Ok(_) => return Err(HoldError::NotASocket(path.to_owned())),
        Err(_) => {}
    }
    let listener = UnixListener::bind(path).map_err(|source| HoldError::Listen { path: path.to_owned(), source })?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))
        .map_err(|source| HoldError::Listen { path: path.to_owned(), source })?;
    Ok(listener)
}

/// Removes the socket when the bridge ends, however it ends short of a SIGKILL.
#[derive(Debug)]
struct RemoveOnDrop(PathBuf);

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}
