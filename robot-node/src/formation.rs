//! The formation mission's host (thesis chapter 3): pumps one robot's
//! [`coord::formation::node::FormationNode`] (STATE, DK, leader, token), or DK's clock in the
//! planner process.
//!
//! What it translates:
//! - the world's published CSC (world frame) into the robot's [`LocalView`], through the
//!   robot's own frame ([`robot_frame`]: rotation, translation and scale, same handedness, drawn
//!   from the mission seed, so a simulated run shows the robot the same view);
//! - `MoveTo` in the local frame into a `GoTo` in the world frame, and the world's `Arrived`
//!   into `handle_arrived`;
//! - the algorithm's messages to and from peers;
//! - trace events to the orchestrator, stamped with the wall clock *at the input that caused
//!   them* (before anything the node sends because of it), so that on one host an event caused
//!   by a neighbour's message always has a later stamp than the neighbour's event that preceded
//!   the message: the trace orders a fork's release before its next use.
//!
//! Failure detection is a heartbeat: every `heartbeat_ms` the node sends `Heartbeat` to every
//! live peer (the other robots, the clock, the world); a peer silent for `failure_timeout_ms`
//! is dead and the node gets `handle_peer_removed` (STATE's neighbours regenerate the fork
//! between them, the clock stops waiting). It works the same over iceoryx2 and TCP.

use std::collections::BTreeMap;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use coord::coverage::node::Peer;
use coord::coverage::Rank;
use coord::formation::geometry::{Frame, Point};
use coord::formation::node::{formation_clock, formation_robot, FormationNode, FormationOutput, FormationPeer, FormationSetup, LocalView};
use coord::formation::placement::robot_frame;
use coord::time::Millis;
use tokio::time::Instant;
use wire::messages::orchestrator_to_robot::{self, FormationStart};
use wire::messages::{formation_peers, robot_to_orchestrator, robot_to_world, world_to_robot, Message};
use wire::transport::Mailbox;
use wire::Endpoint;

/// A published CSC as the wire carries it: `(id, [x, y])` in the world's frame.
pub(crate) type Csc = Vec<(Rank, [f64; 2])>;

/// What arrived before `StartFormation`: the latest CSC and peer messages.
#[derive(Debug, Default)]
pub(crate) struct Early {
    pub(crate) csc: Option<Csc>,
    pub(crate) messages: Vec<(Endpoint, formation_peers::Message)>,
}

pub(crate) struct FormationHost {
    mailbox: Mailbox,
    me: Peer,
    start: FormationStart,
    frame: Frame,
    node: Box<dyn FormationNode>,
    epoch: Instant,
    /// Live peers (robots, and the clock as `None`) and when each was last heard.
    last_heard: BTreeMap<Option<Rank>, Instant>,
}

fn wall_us() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or_default()
}

impl FormationHost {
    pub(crate) fn new(mailbox: Mailbox, me: Peer, start: FormationStart) -> anyhow::Result<FormationHost> {
        let node = match me {
            Peer::Robot(rank) => {
                if !start.team.contains(&rank) {
                    anyhow::bail!("robot {rank} is not in the team {:?}", start.team);
                }
                let setup =
                    FormationSetup { me: rank, team: start.team.clone(), seed: start.seed, angle_tolerance_rad: start.angle_tolerance_rad };
                formation_robot(start.algorithm, &setup)
            }
            Peer::Planner => formation_clock(start.algorithm, &start.team, start.activation_probability, start.seed)
                .with_context(|| format!("{} has no clock", start.algorithm.name()))?,
        };
        let frame = match me {
            Peer::Robot(rank) => robot_frame(start.seed, rank),
            Peer::Planner => Frame::identity(),
        };
        let now = Instant::now();
        let mut last_heard: BTreeMap<Option<Rank>, Instant> =
            start.team.iter().filter(|r| Peer::Robot(**r) != me).map(|r| (Some(*r), now)).collect();
        if start.algorithm.has_clock() && me != Peer::Planner {
            last_heard.insert(None, now);
        }
        Ok(FormationHost { mailbox, me, start, frame, node, epoch: now, last_heard })
    }

    fn now(&self) -> Millis {
        Millis(self.epoch.elapsed().as_millis() as u64)
    }

    fn send(&self, to: Endpoint, message: Message) {
        if let Err(error) = self.mailbox.send(to, &message) {
            tracing::warn!(%to, %error, "send failed");
        }
    }

    fn view(&self, robots: &[(Rank, [f64; 2])]) -> LocalView {
        let me = match self.me {
            Peer::Robot(rank) => rank,
            Peer::Planner => Rank(u16::MAX),
        };
        LocalView { me, robots: robots.iter().map(|(id, [x, y])| (*id, self.frame.to_local(&Point::new(*x, *y)))).collect() }
    }

    fn heard(&mut self, from: Endpoint) {
        let key = match from {
            Endpoint::Robot(rank) => Some(rank),
            Endpoint::Planner => None,
            Endpoint::World | Endpoint::Orchestrator => return,
        };
        if let Some(heard) = self.last_heard.get_mut(&key) {
            *heard = Instant::now();
        }
    }

    fn handle_peer(&mut self, from: Endpoint, message: formation_peers::Message) {
        self.heard(from);
        let peer = match from {
            Endpoint::Robot(rank) => FormationPeer::Robot(rank),
            Endpoint::Planner => FormationPeer::Clock,
            Endpoint::World | Endpoint::Orchestrator => return,
        };
        if let formation_peers::Message::Node(message) = message {
            let now = self.now();
            self.node.handle_message(now, peer, message);
        }
    }

    /// Carries out the node's outputs; `stamp` is the wall time of the input that caused them.
    fn pump(&mut self, stamp: u64) {
        while let Some(output) = self.node.poll_output() {
            match output {
                FormationOutput::Send { to, message } => {
                    let to = match to {
                        FormationPeer::Robot(rank) => Endpoint::Robot(rank),
                        FormationPeer::Clock => Endpoint::Planner,
                    };
                    self.send(to, Message::FormationPeer(formation_peers::Message::Node(message)));
                }
                FormationOutput::MoveTo(local) => {
                    let Peer::Robot(rank) = self.me else { continue };
                    let goal = self.frame.to_global(&local);
                    tracing::debug!(?goal, "move to");
                    self.send(Endpoint::World, Message::RobotToWorld(robot_to_world::Message::GoTo { rank, goal: [goal.x, goal.y] }));
                }
                FormationOutput::Event(event) => {
                    tracing::debug!(?event, stamp, "event");
                    let robot = match self.me {
                        Peer::Robot(rank) => Some(rank),
                        Peer::Planner => None,
                    };
                    self.send(
                        Endpoint::Orchestrator,
                        Message::RobotToOrchestrator(robot_to_orchestrator::Message::Formation { robot, event, wall_us: stamp }),
                    );
                }
            }
        }
    }

    fn heartbeat(&self) {
        for peer in self.last_heard.keys() {
            let to = match peer {
                Some(rank) => Endpoint::Robot(*rank),
                None => Endpoint::Planner,
            };
            self.send(to, Message::FormationPeer(formation_peers::Message::Heartbeat));
        }
        if let Peer::Robot(rank) = self.me {
            self.send(Endpoint::World, Message::RobotToWorld(robot_to_world::Message::Heartbeat { rank }));
        }
    }

    /// Declares silent peers dead.
    fn detect_failures(&mut self) {
        let timeout = Duration::from_millis(self.start.failure_timeout_ms);
        let now = Instant::now();
        let dead: Vec<Option<Rank>> = self.last_heard.iter().filter(|(_, t)| now.duration_since(**t) > timeout).map(|(p, _)| *p).collect();
        for peer in dead {
            self.last_heard.remove(&peer);
            match peer {
                Some(rank) => {
                    tracing::warn!(%rank, "peer silent for the failure timeout: dead");
                    let robot = match self.me {
                        Peer::Robot(me) => Some(me),
                        Peer::Planner => None,
                    };
                    let report = robot_to_orchestrator::Message::FormationPeerDead { robot, peer: rank, wall_us: wall_us() };
                    self.send(Endpoint::Orchestrator, Message::RobotToOrchestrator(report));
                    let now = self.now();
                    self.node.handle_peer_removed(now, rank);
                }
                None => tracing::warn!("the clock is silent: no more ticks will come"),
            }
        }
    }

    pub(crate) async fn serve(mut self, early: Early, terminate: &mut tokio::signal::unix::Signal) -> anyhow::Result<()> {
        tracing::info!(algorithm = self.start.algorithm.name(), team = self.start.team.len(), "formation started");
        let mut csc = early.csc;
        let mut started = false;
        let mut pending = early.messages;
        let mut heartbeat = tokio::time::interval(Duration::from_millis(self.start.heartbeat_ms.max(10)));
        heartbeat.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        loop {
            // A robot starts with its first view; the clock at once.
            if !started && (self.me == Peer::Planner || csc.is_some()) {
                started = true;
                let stamp = wall_us();
                let view = self.view(csc.as_deref().unwrap_or_default());
                let now = self.now();
                self.node.handle_start(now, view);
                for (from, message) in std::mem::take(&mut pending) {
                    self.handle_peer(from, message);
                }
                self.pump(stamp);
            }
            let deadline = self.node.poll_timeout().map(|t| self.epoch + Duration::from_millis(t.0));
            tokio::select! {
                received = self.mailbox.recv() => {
                    let stamp = wall_us();
                    let Some(received) = received else { anyhow::bail!("the inbox of {} closed", self.me) };
                    let envelope = match received {
                        Ok(envelope) => envelope,
                        Err(error) => { tracing::warn!(%error, "dropping a malformed frame"); continue; }
                    };
                    match envelope.message {
                        Message::FormationPeer(message) if !started => {
                            self.heard(envelope.from);
                            pending.push((envelope.from, message));
                        }
                        Message::FormationPeer(message) => self.handle_peer(envelope.from, message),
                        Message::WorldToRobot(world_to_robot::Message::Csc { robots, .. }) => {
                            if started {
                                let view = self.view(&robots);
                                let now = self.now();
                                self.node.handle_view(now, view);
                            }
                            csc = Some(robots);
                        }
                        Message::WorldToRobot(world_to_robot::Message::Arrived { time_s }) if started => {
                            tracing::debug!(time_s, "arrived");
                            let now = self.now();
                            self.node.handle_arrived(now);
                        }
                        Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop) => {
                            tracing::info!("stopped by the orchestrator");
                            return Ok(());
                        }
                        other => tracing::warn!(from = %envelope.from, ?other, "unexpected message"),
                    }
                    self.pump(stamp);
                }
                _ = heartbeat.tick() => {
                    self.heartbeat();
                    if started {
                        let stamp = wall_us();
                        self.detect_failures();
                        self.pump(stamp);
                    }
                }
                _ = crate::sleep_until(deadline) => {
                    let stamp = wall_us();
                    let now = self.now();
                    self.node.handle_timeout(now);
                    self.pump(stamp);
                }
                _ = terminate.recv() => {
                    tracing::info!("SIGTERM: exiting");
                    return Ok(());
                }
            }
        }
    }
}
