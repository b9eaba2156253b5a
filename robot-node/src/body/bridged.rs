//! A robot that runs its own controller, behind the robot bridge protocol
//! ([`bridge::protocol`], docs/bridge-protocol.md): the node connects to the robot's adapter,
//! checks its `hello`, gives it the start pose once the world's first reading says where it
//! stands, and then one goal at a time; the adapter drives and answers `arrived`.
//!
//! The connection is served by a task of its own, which sends a heartbeat every
//! [`HEARTBEAT_MS`] (the adapter stops its robot after [`bridge::protocol::ROBOT_WATCHDOG_MS`] of silence, which
//! covers a SIGKILLed node) and fails the robot, after sending `stop`, when the adapter reports a
//! fault, the connection closes or a frame is malformed, no pose or arrival comes for
//! [`POSE_STALE_MS`] while a goal is driven to, or a goal is not reached within its limit.
//!
//! With `--bridge-key-file` the connection is authenticated with the fleet secret before the
//! `hello`s ([`bridge::protocol::auth`]): an adapter that does not challenge, or does not know
//! the secret, is refused, and every later line in both directions carries its tag.

use std::net::SocketAddr;
use std::time::Duration;

use bridge::protocol::auth::{self, Session, NONCE_BYTES};
use bridge::protocol::{self, Decoder, FloorPose, NodeToRobot, RobotToNode, HEARTBEAT_MS, POSE_STALE_MS};
use coord::grid::Cell;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::mpsc;
use tokio::time::Instant;

use super::{cell_centre, BodyArgs, BodyReport};

#[derive(Debug, Clone, Copy)]
enum Goal {
    Origin(Cell),
    MoveTo { cell: Cell, round: u64 },
}

/// A robot behind the bridge protocol (module docs).
#[derive(Debug)]
pub struct BridgedBody {
    goals: mpsc::Sender<Goal>,
    reports: mpsc::Receiver<BodyReport>,
    origin_set: bool,
    broken: Option<String>,
    task: tokio::task::JoinHandle<()>,
}

impl BridgedBody {
    /// Connects to the adapter at `address` and exchanges `hello`s.
    pub async fn connect(args: &BodyArgs, address: SocketAddr, rank: u16) -> anyhow::Result<BridgedBody> {
        let patience = Duration::from_millis(args.reply_ms.max(1));
        let mut stream = tokio::time::timeout(patience, TcpStream::connect(address))
            .await
            .map_err(|_| anyhow::anyhow!("no robot bridge at {address} within {patience:?}"))?
            .map_err(|error| anyhow::anyhow!("connecting to the robot bridge at {address}: {error}"))?;
        stream.set_nodelay(true)?;
        let mut decoder = Decoder::default();
        let mut session = match &args.bridge_key_file {
            Some(path) => {
                let key =
                    wire::transport::auth::FleetKey::from_file(path).map_err(|error| anyhow::anyhow!("--bridge-key-file: {error}"))?;
                let session = tokio::time::timeout(patience, authenticate(&mut stream, &mut decoder, key.secret()))
                    .await
                    .map_err(|_| anyhow::anyhow!("the robot bridge at {address} sent no challenge within {patience:?}: it does not authenticate (give its adapter the fleet secret)"))?
                    .map_err(|error| anyhow::anyhow!("the robot bridge at {address}: {error}"))?;
                tracing::info!(%address, "robot bridge authenticated");
                Some(session)
            }
            None => None,
        };
        let hello = NodeToRobot::Hello { protocol: protocol::PROTOCOL.into(), version: protocol::VERSION, rank };
        stream.write_all(&protocol::encode_on(session.as_mut(), &hello)).await?;
        let answer = tokio::time::timeout(patience, read_frame(&mut stream, &mut decoder, &mut session))
            .await
            .map_err(|_| anyhow::anyhow!("the robot bridge at {address} sent no hello within {patience:?}"))??;
        match answer {
            RobotToNode::Hello { protocol, version, robot } => {
                protocol::check_version(&protocol, version).map_err(|error| anyhow::anyhow!("the robot bridge at {address}: {error}"))?;
                tracing::info!(%address, %robot, "robot bridge answered");
            }
            RobotToNode::Challenge { .. } => {
                anyhow::bail!(
                    "the robot bridge at {address} asks for the fleet secret: give --fleet-key-file (the robot-node's --bridge-key-file)"
                )
            }
            other => anyhow::bail!("the robot bridge at {address} began with {other:?}, not hello"),
        }
        // Room for the start pose and one move (see the e-puck body for why two).
        let (goals, goal_rx) = mpsc::channel(2);
        let (report_tx, reports) = mpsc::channel(1);
        let connection =
            Connection { stream, decoder, session, cell_m: args.cell_m, move_limit: Duration::from_millis(args.move_limit_ms), address };
        let task = tokio::spawn(connection.serve(goal_rx, report_tx));
        Ok(BridgedBody { goals, reports, origin_set: false, broken: None, task })
    }

    /// Takes a reading from the world: the first one says where the robot starts.
    pub fn sensed(&mut self, at: Cell) {
        if !self.origin_set {
            self.origin_set = true;
            self.give(Goal::Origin(at));
        }
    }

    /// Drives the robot to `cell`.
    pub fn move_to(&mut self, cell: Cell, round: u64) {
        self.give(Goal::MoveTo { cell, round });
    }

    fn give(&mut self, goal: Goal) {
        if let Err(error) = self.goals.try_send(goal) {
            self.broken.get_or_insert_with(|| format!("the robot bridge task did not take the goal {goal:?}: {error}"));
        }
    }

    /// The connection's next report.
    pub async fn next_report(&mut self) -> BodyReport {
        if let Some(reason) = self.broken.take() {
            return BodyReport::Failed(reason);
        }
        self.reports.recv().await.unwrap_or_else(|| BodyReport::Failed("the robot bridge connection ended".into()))
    }
}

impl Drop for BridgedBody {
    fn drop(&mut self) {
        // The task sends `stop` when the goal channel closes; if the runtime is going away first,
        // the closed connection stops the robot (the adapter's rule).
        self.task.abort();
    }
}

struct Connection {
    stream: TcpStream,
    decoder: Decoder,
    /// With the fleet secret: every line is tagged.
    session: Option<Session>,
    cell_m: f64,
    move_limit: Duration,
    address: SocketAddr,
}

/// A goal being driven to.
struct Driving {
    id: u64,
    cell: Cell,
    round: u64,
    deadline: Instant,
}

impl Connection {
    async fn serve(mut self, mut goals: mpsc::Receiver<Goal>, reports: mpsc::Sender<BodyReport>) {
        let outcome = self.run(&mut goals, &reports).await;
        let _ = self.stream.write_all(&protocol::encode_on(self.session.as_mut(), &NodeToRobot::Stop {})).await;
        if let Err(reason) = outcome {
            tracing::error!(address = %self.address, %reason, "the bridged robot failed; told it to stop");
            let _ = reports.send(BodyReport::Failed(reason)).await;
        }
    }

    async fn run(&mut self, goals: &mut mpsc::Receiver<Goal>, reports: &mpsc::Sender<BodyReport>) -> Result<(), String> {
        let mut heartbeat = tokio::time::interval(Duration::from_millis(HEARTBEAT_MS));
        let mut driving: Option<Driving> = None;
        let mut next_id = 1u64;
        let mut last_heard = Instant::now();
        let stale = Duration::from_millis(POSE_STALE_MS);
        let mut buffer = [0u8; 4096];
        loop {
            let watch = driving.as_ref().map(|goal| goal.deadline.min(last_heard + stale));
            tokio::select! {
                goal = goals.recv() => match goal {
                    None => return Ok(()),
                    Some(Goal::Origin(cell)) => {
                        let [x_m, y_m] = cell_centre(cell, self.cell_m);
                        let pose = FloorPose { x_m, y_m, heading_rad: std::f64::consts::FRAC_PI_2 };
                        self.send(&NodeToRobot::Origin { pose }).await?;
                    }
                    Some(Goal::MoveTo { cell, round }) => {
                        let [x_m, y_m] = cell_centre(cell, self.cell_m);
                        let id = next_id;
                        next_id += 1;
                        self.send(&NodeToRobot::Goal { id, x_m, y_m }).await?;
                        last_heard = Instant::now();
                        driving = Some(Driving { id, cell, round, deadline: Instant::now() + self.move_limit });
                    }
                },
                read = self.stream.read(&mut buffer) => {
                    let read = read.map_err(|error| format!("reading from the robot bridge: {error}"))?;
                    if read == 0 {
                        return Err("the robot bridge closed the connection".into());
                    }
                    last_heard = Instant::now();
                    self.decoder.push(&buffer[..read]);
                    while let Some(message) = self.decoder.next_message::<RobotToNode>(self.session.as_mut()).map_err(|error| error.to_string())? {
                        match message {
                            RobotToNode::Arrived { id } => match driving.take() {
                                Some(goal) if goal.id == id => {
                                    if reports.send(BodyReport::Arrived { cell: goal.cell, round: goal.round }).await.is_err() {
                                        return Ok(());
                                    }
                                }
                                other => {
                                    tracing::warn!(id, "an arrival for a goal not being driven to; ignored");
                                    driving = other;
                                }
                            },
                            RobotToNode::Pose { pose } => tracing::trace!(?pose, "pose"),
                            RobotToNode::Sensors { proximity } => tracing::trace!(?proximity, "sensors"),
                            RobotToNode::Fault { reason } => return Err(format!("the robot reported a fault: {reason}")),
                            RobotToNode::Hello { .. } => return Err("a second hello from the robot bridge".into()),
                            RobotToNode::Challenge { .. } | RobotToNode::Accepted { .. } => {
                                return Err("a handshake line from the robot bridge after its hello".into())
                            }
                        }
                    }
                }
                _ = heartbeat.tick() => self.send(&NodeToRobot::Heartbeat {}).await?,
                _ = sleep_until(watch) => {
                    let Some(goal) = &driving else { continue };
                    if Instant::now() >= goal.deadline {
                        return Err(format!("the robot did not reach its goal within {:?}", self.move_limit));
                    }
                    return Err(format!("no pose or arrival from the robot for {stale:?} while it drives"));
                }
            }
        }
    }

    async fn send(&mut self, message: &NodeToRobot) -> Result<(), String> {
        let line = protocol::encode_on(self.session.as_mut(), message);
        self.stream.write_all(&line).await.map_err(|error| format!("writing to the robot bridge: {error}"))
    }
}

/// The node's side of the handshake (module docs): the adapter's challenge, the node's proof,
/// the adapter's acceptance, checked.
async fn authenticate(stream: &mut TcpStream, decoder: &mut Decoder, key: &[u8]) -> anyhow::Result<Session> {
    let mut untagged = None;
    let nonce = match read_frame(stream, decoder, &mut untagged).await? {
        RobotToNode::Challenge { nonce } => nonce,
        other => anyhow::bail!("it began with {other:?}, not the challenge of an authenticated adapter (is its fleet secret missing?)"),
    };
    let mut node_nonce = [0u8; NONCE_BYTES];
    rand::fill(&mut node_nonce);
    let (proof, waiting) = auth::prove(key, &nonce, node_nonce)?;
    stream.write_all(&protocol::encode(&proof)).await?;
    match read_frame(stream, decoder, &mut untagged).await {
        Ok(RobotToNode::Accepted { mac }) => Ok(waiting.confirm(&mac)?),
        Ok(other) => anyhow::bail!("it answered the proof with {other:?}, not acceptance"),
        Err(error) => anyhow::bail!("it refused the fleet secret ({error}): the adapter has another secret"),
    }
}

async fn read_frame(stream: &mut TcpStream, decoder: &mut Decoder, session: &mut Option<Session>) -> anyhow::Result<RobotToNode> {
    let mut buffer = [0u8; 4096];
    loop {
        if let Some(message) = decoder.next_message::<RobotToNode>(session.as_mut())? {
            return Ok(message);
        }
        let read = stream.read(&mut buffer).await?;
        if read == 0 {
            anyhow::bail!("the robot bridge closed the connection");
        }
        decoder.push(&buffer[..read]);
    }
}

async fn sleep_until(deadline: Option<Instant>) {
    match deadline {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}
