//! The partition mission's host (thesis chapter 6, steps 1-4): pumps one robot's
//! [`coord::partition::robot::PartitionRobot`] through [`coord::host::Driver`], the same code
//! the simulated host's in-process fleet runs (`sim_host::partition`).
//!
//! It translates the robot's messages to and from peers, its commands to its body in the world,
//! the world's observations, and its trace events to the orchestrator (stamped with the wall
//! clock when the node finished with the input that caused them). The robot has no timers.
//!
//! A peer's death comes from the orchestrator, which reaps the killed process (`PeerDown`), and
//! goes to the robot as [`Input::PeerDown`]: the robot's death rule is
//! `coord::partition::robot`'s. A robot the orchestrator will kill at `walls` or `auction`
//! (`PartitionStart::death`) has its driver's milestone trap armed: it stops the moment it
//! reports that milestone, whose event tells the orchestrator to kill it.

use anyhow::Context;
use coord::coverage::node::Peer;
use coord::host::early::EarlyInputs;
use coord::host::{Driver, Effect, Input, NodeId};
use coord::partition::robot::{death_milestone, PartitionFamily, PartitionRobot, PartitionSetup};
use coord::time::Millis;
use tokio::time::Instant;
use wire::messages::orchestrator_to_robot::{self, PartitionStart};
use wire::messages::{partition, robot_to_orchestrator, Message};
use wire::transport::Mailbox;
use wire::Endpoint;

/// What arrived before `StartPartition`: peers' messages and the world's first observations.
#[derive(Debug, Default)]
pub(crate) struct Early {
    pub(crate) inputs: EarlyInputs<(Endpoint, partition::Message)>,
}

pub(crate) struct PartitionHost {
    mailbox: Mailbox,
    rank: coord::coverage::Rank,
    driver: Driver<PartitionFamily, PartitionRobot>,
    epoch: Instant,
}

impl PartitionHost {
    pub(crate) fn new(mailbox: Mailbox, me: Peer, start: &PartitionStart) -> anyhow::Result<PartitionHost> {
        let Peer::Robot(rank) = me else { anyhow::bail!("the partition mission has no central node") };
        let setup = PartitionSetup {
            rank: usize::from(rank.0),
            team: usize::from(start.team),
            height: start.height as usize,
            width: start.width as usize,
            dispersion: start.dispersion.clone(),
        };
        let robot = PartitionRobot::new(setup).with_context(|| format!("setting up partitioning robot {rank}"))?;
        let mut driver = Driver::new(robot);
        if let Some(milestone) = start.death.and_then(death_milestone) {
            driver.trap_at(milestone);
        }
        Ok(PartitionHost { mailbox, rank, driver, epoch: Instant::now() })
    }

    fn now(&self) -> Millis {
        Millis(self.epoch.elapsed().as_millis() as u64)
    }

    fn send(&self, to: Endpoint, message: Message) {
        if let Err(error) = self.mailbox.send(to, &message) {
            tracing::warn!(%to, %error, "send failed");
        }
    }

    fn handle(&mut self, from: Endpoint, message: partition::Message) {
        let now = self.now();
        match message {
            partition::Message::Peer(message) => {
                let Some(from @ NodeId::Robot(_)) = from.as_peer() else {
                    tracing::warn!(%from, "a partition peer message from a non-robot; dropped");
                    return;
                };
                self.driver.handle(now, Input::Message { from, message });
            }
            partition::Message::FromWorld(observation) if from == Endpoint::World => {
                self.driver.handle(now, Input::Observation(observation));
            }
            other => tracing::warn!(%from, ?other, "unexpected partition message"),
        }
    }

    fn carry_out(&mut self) {
        let stamp = fleet_process::wall_us();
        while let Some(effect) = self.driver.poll_effect() {
            match effect {
                Effect::Send { to, message } => self.send(Endpoint::from(to), Message::Partition(partition::Message::Peer(message))),
                Effect::Command(command) => {
                    let message = partition::Message::ToWorld { rank: self.rank, command };
                    self.send(Endpoint::World, Message::Partition(message));
                }
                Effect::Event(event) => {
                    tracing::debug!(?event, "event");
                    let report = robot_to_orchestrator::Message::Partition { robot: self.rank, event, wall_us: stamp };
                    self.send(Endpoint::Orchestrator, Message::RobotToOrchestrator(report));
                }
                Effect::Trapped => tracing::warn!("stopped at the moment of this robot's kill; the orchestrator kills it now"),
            }
        }
    }

    pub(crate) async fn serve(mut self, early: Early, terminate: &mut tokio::signal::unix::Signal) -> anyhow::Result<()> {
        tracing::info!("partition started");
        let now = self.now();
        self.driver.handle(now, Input::Start(()));
        let mut early = early.inputs;
        for (from, message) in early.take() {
            self.handle(from, message);
        }
        self.carry_out();
        loop {
            tokio::select! {
                received = self.mailbox.recv_envelope() => {
                    let Some(envelope) = received else { anyhow::bail!("the inbox of robot {} closed", self.rank) };
                    match envelope.message {
                        Message::Partition(message) => self.handle(envelope.from, message),
                        Message::OrchestratorToRobot(orchestrator_to_robot::Message::PeerDown { peer, incarnation }) => {
                            let now = self.now();
                            tracing::warn!(%peer, "a peer is down");
                            self.driver.handle(now, Input::PeerDown { peer, incarnation });
                        }
                        Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop) => {
                            tracing::info!("stopped by the orchestrator");
                            return Ok(());
                        }
                        other => tracing::warn!(from = %envelope.from, ?other, "unexpected message"),
                    }
                    self.carry_out();
                }
                _ = terminate.recv() => {
                    tracing::info!("SIGTERM: exiting");
                    return Ok(());
                }
            }
        }
    }
}
