//! The world-server process for the partition mission (thesis chapter 6, steps 1-4): serves a
//! [`PartitionWorld`] (the floor plan, the bodies, their proximity sensors and walks) over
//! `wire`.
//!
//! The world's replies carry world-time delays (a dispersion step's `dt_s`, a walk's length at
//! the walking speed); here each is delivered that long after its command divided by the
//! speed-up, so a live run takes the time its robots' motion would at that speed-up. A robot's
//! walks follow one another (its body walks one at a time). The delays change no decision: the
//! world moves the bodies in lockstep and answers every command by the same code as the
//! simulated host.
//!
//! The world learns its floor and the robots' starts from a JSON file the orchestrator writes
//! ([`WorldSetup`]), and starts with the orchestrator's `StartPartition`. A robot whose process
//! ended (the orchestrator's `Killed`) leaves the floor. A command the world refuses is logged and
//! dropped: nothing a robot sends can panic the process.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use coord::coverage::Rank;
use coord::partition::dispersion::DispersionParams;
use coord::partition::robot::CellRuns;
use coord::partition::{CellIndex, Floor};
use serde::{Deserialize, Serialize};
use tokio::time::Instant;
use wire::messages::{orchestrator_to_world, partition, world_to_orchestrator, Message};
use wire::transport::Mailbox;
use wire::Endpoint;
use world::partition::{PartitionWorld, Reply};

/// The partition world a run serves, as the orchestrator writes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldSetup {
    /// Rows of the floor.
    pub height: usize,
    /// Columns of the floor.
    pub width: usize,
    /// Metres per cell.
    pub cell_m: f64,
    /// The free cells (the partitioned component only).
    pub free: CellRuns,
    /// Each robot's start cell, by rank.
    pub starts: Vec<CellIndex>,
    /// Step 1's parameters; `None`: no dispersion (KH).
    pub dispersion: Option<DispersionParams>,
}

impl WorldSetup {
    /// The floor it describes.
    pub fn floor(&self) -> anyhow::Result<Floor> {
        let mut free = vec![false; self.height * self.width];
        for cell in self.free.cells() {
            let slot = free.get_mut(cell).with_context(|| format!("free cell {cell} is off a {}x{} floor", self.height, self.width))?;
            *slot = true;
        }
        Ok(Floor::new(self.height, self.width, free, self.cell_m)?)
    }
}

/// Runs the partition world until the orchestrator stops it.
pub async fn run(setup: &Path, speedup: f64, transport: &fleet_process::TransportArgs) -> anyhow::Result<()> {
    if !(speedup.is_finite() && speedup > 0.0) {
        anyhow::bail!("--speedup {speedup} must be a positive number");
    }
    let text = std::fs::read_to_string(setup).with_context(|| format!("reading {}", setup.display()))?;
    let setup: WorldSetup = serde_json::from_str(&text).with_context(|| format!("parsing {}", setup.display()))?;
    let world = PartitionWorld::new(setup.floor()?, &setup.starts, setup.dispersion.as_ref()).context("placing the robots")?;
    let directory = transport.directory(Endpoint::World).map_err(anyhow::Error::msg)?;
    let mailbox = Mailbox::open(Endpoint::World, &directory).await.context("opening the world's inbox")?;
    let robots = setup.starts.len();
    PartitionServer { world, mailbox, speedup, due: BTreeMap::new(), sequence: 0, walking_until: vec![None; robots] }.serve().await
}

struct PartitionServer {
    world: PartitionWorld,
    mailbox: Mailbox,
    speedup: f64,
    /// Replies waiting for their time, by (due, sequence).
    due: BTreeMap<(Instant, u64), Reply>,
    sequence: u64,
    /// When each robot's body ends the walk it is on.
    walking_until: Vec<Option<Instant>>,
}

impl PartitionServer {
    fn send(&self, to: Endpoint, message: Message) {
        if let Err(error) = self.mailbox.send(to, &message) {
            tracing::warn!(%to, %error, "send failed");
        }
    }

    fn schedule(&mut self, replies: Vec<Reply>) {
        let now = Instant::now();
        for reply in replies {
            let delay = Duration::from_secs_f64((reply.after_s / self.speedup).clamp(0.0, 3600.0));
            let at = match self.walking_until.get_mut(reply.rank) {
                Some(until) if reply.occupies_body => {
                    let at = until.map_or(now, |t| t.max(now)) + delay;
                    *until = Some(at);
                    at
                }
                _ => now + delay,
            };
            self.sequence += 1;
            self.due.insert((at, self.sequence), reply);
        }
    }

    fn deliver_due(&mut self) {
        let now = Instant::now();
        while let Some(entry) = self.due.first_entry() {
            if entry.key().0 > now {
                break;
            }
            let reply = entry.remove();
            self.send(Endpoint::Robot(Rank(reply.rank as u16)), Message::Partition(partition::Message::FromWorld(reply.observation)));
        }
    }

    async fn serve(mut self) -> anyhow::Result<()> {
        self.send(Endpoint::Orchestrator, Message::WorldToOrchestrator(world_to_orchestrator::Message::Ready { pid: std::process::id() }));
        let mut terminate =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("installing the SIGTERM handler")?;
        let mut started = false;
        loop {
            let next_due = self.due.keys().next().map(|(at, _)| *at);
            tokio::select! {
                received = self.mailbox.recv_envelope() => {
                    let Some(envelope) = received else { anyhow::bail!("the world's inbox closed") };
                    match envelope.message {
                        Message::Partition(partition::Message::ToWorld { rank, command }) => {
                            // A robot speaks for itself only.
                            if envelope.from != Endpoint::Robot(rank) {
                                tracing::warn!(from = %envelope.from, %rank, "a command for another robot's body; dropped");
                                continue;
                            }
                            match self.world.command(usize::from(rank.0), command) {
                                Ok(replies) => self.schedule(replies),
                                Err(error) => tracing::warn!(%rank, %error, "command refused"),
                            }
                        }
                        Message::OrchestratorToWorld(orchestrator_to_world::Message::StartPartition) => {
                            if !started {
                                started = true;
                                let replies = self.world.begin();
                                self.schedule(replies);
                            }
                        }
                        Message::OrchestratorToWorld(orchestrator_to_world::Message::Killed { rank }) => {
                            tracing::info!(%rank, "the orchestrator reports a robot's process gone: its body leaves the floor");
                            let replies = self.world.remove(usize::from(rank.0));
                            self.schedule(replies);
                        }
                        Message::OrchestratorToWorld(orchestrator_to_world::Message::Stop) => return Ok(()),
                        other => tracing::warn!(from = %envelope.from, ?other, "unexpected message"),
                    }
                    self.deliver_due();
                }
                _ = sleep_until(next_due) => self.deliver_due(),
                _ = terminate.recv() => {
                    tracing::info!("SIGTERM: exiting");
                    return Ok(());
                }
            }
        }
    }
}

async fn sleep_until(at: Option<Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}
