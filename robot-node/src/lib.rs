//! The robot node, the thesis's "Vrobot" (3.6.2.2): one robot's coordination node, its transport
//! to its peers, and its body client.
//!
//! This process is a host and nothing more: it pumps a [`coord::coverage::fast::FastRobot`],
//! turning the node's outputs into messages (to peers, to the body in the world, to the
//! orchestrator as telemetry) and incoming messages and timer expiries into the node's inputs.
//! The body is the simulated one served by world-server; a real robot bridge would answer the same
//! `robot_to_world` commands.
//!
//! Start-up follows thesis 5.7.1: the node opens its inbox, reports `Ready` to the orchestrator
//! (repeatedly, so a node started by hand before the orchestrator is fine), and receives the
//! team and timing in `Start`. Peers that got their `Start` first may already be talking (the
//! monitor's first token can overtake this node's `Start` on another connection): their messages
//! are kept, up to [`EARLY_PEER_MESSAGES`], and handed to the node once it has started. Dropping
//! them would cost a token-loss recovery and make the live run diverge from the simulated one.

use std::time::Duration;

use anyhow::Context;
use coord::coverage::fast::{FastConfig, FastEvent, FastRobot, Output};
use coord::coverage::{BodyCommand, Rank};
use coord::time::Millis;
use tokio::time::Instant;
use tracing::Instrument;
use wire::messages::orchestrator_to_robot::{self, Start};
use wire::messages::{robot_to_orchestrator, robot_to_world, world_to_robot, Message};
use wire::transport::Mailbox;
use wire::Endpoint;

/// How many peer messages that arrive before `Start` are kept; more are dropped (with a warning)
/// so that a misbehaving peer cannot grow the buffer without bound.
pub const EARLY_PEER_MESSAGES: usize = 1024;

/// The robot node's command line.
#[derive(Debug, clap::Parser)]
#[command(name = "robot-node", about = "One robot of a fleet: its coordination node, peer transport and body client")]
pub struct Args {
    /// This robot's rank, 0..N-1.
    #[arg(long)]
    pub rank: u16,
    /// How the fleet talks.
    #[command(flatten)]
    pub transport: wire::host::TransportArgs,
}

/// Runs the node until the orchestrator stops it.
pub async fn run(args: Args) -> anyhow::Result<()> {
    let rank = Rank(args.rank);
    let me = Endpoint::Robot(rank);
    let directory = args.transport.directory(me).map_err(anyhow::Error::msg)?;
    let mailbox = Mailbox::open(me, &directory).await.with_context(|| format!("opening the inbox of robot {rank}"))?;
    let span = tracing::info_span!("robot", rank = rank.0);
    NodeHost { mailbox, rank, epoch: Instant::now() }.serve().instrument(span).await
}

struct NodeHost {
    mailbox: Mailbox,
    rank: Rank,
    epoch: Instant,
}

impl NodeHost {
    fn now(&self) -> Millis {
        Millis(self.epoch.elapsed().as_millis() as u64)
    }

    fn send(&self, to: Endpoint, message: Message) {
        if let Err(error) = self.mailbox.send(to, &message) {
            tracing::warn!(%to, %error, "send failed");
        }
    }

    async fn serve(mut self) -> anyhow::Result<()> {
        let mut terminate =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("installing the SIGTERM handler")?;
        let mut early = Vec::new();
        let Some(start) = self.await_start(&mut terminate, &mut early).await? else {
            return Ok(());
        };
        tracing::info!(team = start.team.len(), "mission started");
        let hold = Duration::from_millis(start.token_hold_ms);
        let mut robot = FastRobot::new(FastConfig {
            rank: self.rank,
            team: start.team,
            size: start.size,
            preferred_direction: start.preferred_direction,
            timing: start.timing,
        });
        robot.handle_start(self.now());
        for (from, message) in early {
            robot.handle_peer_message(self.now(), from, message);
        }
        self.pump(&mut robot, hold).await;
        loop {
            let deadline = robot.poll_timeout().map(|t| self.epoch + Duration::from_millis(t.0));
            tokio::select! {
                received = self.mailbox.recv() => {
                    let Some(received) = received else { anyhow::bail!("robot {}'s inbox closed", self.rank) };
                    let envelope = match received {
                        Ok(envelope) => envelope,
                        Err(error) => { tracing::warn!(%error, "dropping a malformed frame"); continue; }
                    };
                    let now = self.now();
                    match (envelope.from, envelope.message) {
                        (Endpoint::Robot(from), Message::RobotToRobot(message)) => robot.handle_peer_message(now, from, message),
                        (_, Message::WorldToRobot(world_to_robot::Message::Sensed(reading))) => robot.handle_body_report(now, reading),
                        (_, Message::WorldToRobot(world_to_robot::Message::Refused { reason })) => {
                            anyhow::bail!("the world refused robot {}'s body command: {reason}", self.rank);
                        }
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop)) => {
                            tracing::info!("stopped by the orchestrator");
                            return Ok(());
                        }
                        (from, other) => tracing::warn!(%from, ?other, "unexpected message"),
                    }
                }
                _ = sleep_until(deadline) => robot.handle_timeout(self.now()),
                _ = terminate.recv() => {
                    tracing::info!("SIGTERM: exiting");
                    return Ok(());
                }
            }
            self.pump(&mut robot, hold).await;
        }
    }

    /// Reports `Ready` every half second until `Start` arrives, keeping peer messages in `early`.
    /// `None`: told to stop first.
    async fn await_start(
        &mut self,
        terminate: &mut tokio::signal::unix::Signal,
        early: &mut Vec<(Rank, coord::coverage::fast::FastMessage)>,
    ) -> anyhow::Result<Option<Start>> {
        let ready = Message::RobotToOrchestrator(robot_to_orchestrator::Message::Ready { rank: self.rank, pid: std::process::id() });
        let mut ticker = tokio::time::interval(Duration::from_millis(500));
        loop {
            tokio::select! {
                _ = ticker.tick() => self.send(Endpoint::Orchestrator, ready.clone()),
                received = self.mailbox.recv() => match received {
                    None => anyhow::bail!("robot {}'s inbox closed before the mission started", self.rank),
                    Some(Err(error)) => tracing::warn!(%error, "dropping a malformed frame"),
                    Some(Ok(envelope)) => match (envelope.from, envelope.message) {
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Start(start))) => return Ok(Some(start)),
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop)) => return Ok(None),
                        (Endpoint::Robot(from), Message::RobotToRobot(message)) if early.len() < EARLY_PEER_MESSAGES => {
                            early.push((from, message));
                        }
                        (from, other) => tracing::warn!(%from, ?other, "dropped before start"),
                    },
                },
                _ = terminate.recv() => return Ok(None),
            }
        }
    }

    /// Carries out everything the node asked for. After accepting the token the node pauses for
    /// `hold`: the emulated computing time of a real robot's critical section.
    async fn pump(&self, robot: &mut FastRobot, hold: Duration) {
        while let Some(output) = robot.poll_output() {
            match output {
                Output::Send { to, message } => self.send(Endpoint::Robot(to), Message::RobotToRobot(message)),
                Output::Body(BodyCommand::Sense) => {
                    self.send(Endpoint::World, Message::RobotToWorld(robot_to_world::Message::Sense { rank: self.rank }));
                }
                Output::Body(BodyCommand::MoveTo { cell, round }) => {
                    self.send(Endpoint::World, Message::RobotToWorld(robot_to_world::Message::MoveTo { rank: self.rank, cell, round }));
                }
                Output::Event(event) => {
                    tracing::debug!(t_ms = self.now().0, ?event, "event");
                    let accepted = matches!(event, FastEvent::TokenAccepted { .. });
                    self.send(
                        Endpoint::Orchestrator,
                        Message::RobotToOrchestrator(robot_to_orchestrator::Message::Event { rank: self.rank, event }),
                    );
                    if accepted && !hold.is_zero() {
                        // The critical section's computing time: the token is held, and a
                        // process killed now dies holding it.
                        tokio::time::sleep(hold).await;
                    }
                }
            }
        }
    }
}

async fn sleep_until(deadline: Option<Instant>) {
    match deadline {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}
