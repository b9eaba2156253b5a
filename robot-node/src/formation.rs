//! The formation mission's host (thesis chapter 3): pumps one robot's
//! [`coord::formation::node::FormationNode`] (STATE, DK, leader, token), or DK's clock in the
//! planner process.
//!
//! What it translates:
//! - the world's published CSC (world frame) into the robot's [`LocalView`], through the
//!   robot's own frame ([`robot_frame`]: rotation, translation and scale, same handedness, drawn
//!   from the mission seed, so a simulated run shows the robot the same view). The view is a
//!   [`LocalView::published`] of the host's [`PublishedCsc`], converted only when the node looks,
//!   and a CSC that changes no position is not handed on (as on the simulated host);
//! - `MoveTo` in the local frame into a `GoTo` in the world frame, and the world's `Arrived`
//!   into `handle_arrived`;
//! - the algorithm's messages to and from peers;
//! - trace events to the orchestrator, stamped with the wall clock *at the input that caused
//!   them* (before anything the node sends because of it), so that on one host an event caused
//!   by a neighbour's message always has a later stamp than the neighbour's event that preceded
//!   the message: the trace orders a fork's release before its next use.
//!
//! Inputs, effects and the failure detector are [`coord::host`]'s, the same code the simulated
//! host runs. Failure detection ([`coord::host::FailureDetector`]): every `heartbeat_ms` the node
//! sends `Heartbeat` to every watched peer (the other robots, the clock) and to the world; a peer
//! silent for `failure_timeout_ms` is dead and the node gets `PeerDown` (STATE's neighbours
//! regenerate the fork between them, the clock stops waiting). It works the same over iceoryx2
//! and TCP.
//!
//! A camera run (`FormationStart::camera_max_age_ms`): the world's CSC is ignored; views come
//! only from the localizer's `Configuration`s, whose arrival is the notification to pull the
//! latest (3.6.2.2), under the rule of `coord::formation::localization` (the host calls its
//! [`CameraGate`]): the robot starts on the first configuration that shows the whole team, the
//! world's `Arrived` is handed to the node once a configuration captured at or after it came,
//! and a configuration older than the age limit is replaced by an empty view.

use std::time::Duration;

use anyhow::Context;
use coord::coverage::node::Peer;
use coord::coverage::Rank;
use coord::formation::geometry::{Frame, Point};
use coord::formation::localization::{shows_team, CameraGate, CameraRule};
use coord::formation::node::{formation_clock, formation_robot, FormationNode, FormationSetup, LocalView, PublishedCsc};
use coord::formation::placement::robot_frame;
use coord::host::early::EarlyInputs;
use coord::host::{Driver, Effect, FailureDetector, FormationFamily, FormationObservation, Input, NodeId};
use coord::time::Millis;
use tokio::time::Instant;
use wire::messages::orchestrator_to_robot::{self, FormationStart};
use wire::messages::{formation_peers, localizer_to_robot, robot_to_orchestrator, robot_to_world, world_to_robot, Message};
use wire::transport::Mailbox;
use wire::Endpoint;

use crate::body::epuck::EpuckBody;
use crate::body::{BodyReport, RealBody};

/// A published CSC as the wire carries it: `(id, [x, y])` in the world's frame.
pub(crate) type Csc = Vec<(Rank, [f64; 2])>;

/// What arrived before `StartFormation`: the latest CSC and peer messages.
#[derive(Debug, Default)]
pub(crate) struct Early {
    pub(crate) csc: Option<Csc>,
    pub(crate) messages: EarlyInputs<(Endpoint, formation_peers::Message)>,
}

pub(crate) struct FormationHost {
    mailbox: Mailbox,
    /// An e-puck driven from here instead of the world's body ([`crate::body`]).
    real_body: Option<EpuckBody>,
    me: Peer,
    start: FormationStart,
    frame: Frame,
    driver: Driver<FormationFamily, Box<dyn FormationNode>>,
    epoch: Instant,
    detector: FailureDetector,
    /// The CSC last handed to the node, in the world's frame.
    published: PublishedCsc,
    /// A camera run's rule; `None` when views come from the world.
    camera: Option<CameraGate>,
    /// A camera run: the frame behind the latest configuration, sent with every trace event so
    /// the orchestrator can tell how old a view was when the robot looked.
    view_stamp: Option<robot_to_orchestrator::ViewStamp>,
}

use fleet_process::wall_us;

impl FormationHost {
    pub(crate) fn new(mailbox: Mailbox, me: Peer, start: FormationStart, real_body: Option<RealBody>) -> anyhow::Result<FormationHost> {
        let real_body = match real_body {
            None => None,
            Some(RealBody::Epuck(body)) => Some(body),
            Some(RealBody::Bridged(_)) => {
                anyhow::bail!("a robot behind the bridge protocol cannot run a formation: its protocol has no point goals yet")
            }
        };
        if real_body.is_some() && start.camera_max_age_ms.is_some() {
            anyhow::bail!("an e-puck body in a camera run is not supported: its pose comes from its odometry");
        }
        let node = match me {
            Peer::Robot(rank) => {
                if !start.team.contains(&rank) {
                    anyhow::bail!("robot {rank} is not in the team {:?}", start.team);
                }
                let setup =
                    // Live fleets run the default STATE rule; the printed ones are a simulated switch.
                    FormationSetup {
                        me: rank,
                        team: start.team.clone(),
                        seed: start.seed,
                        angle_tolerance_rad: start.angle_tolerance_rad,
                        state_rule: Default::default(),
                    };
                formation_robot(start.algorithm, &setup)
            }
            Peer::Central => formation_clock(start.algorithm, &start.team, start.activation_probability, start.seed)
                .with_context(|| format!("{} has no clock", start.algorithm.name()))?,
        };
        let frame = match me {
            Peer::Robot(rank) => robot_frame(start.seed, rank),
            Peer::Central => Frame::identity(),
        };
        let mut watched: Vec<NodeId> = start.team.iter().map(|r| NodeId::Robot(*r)).filter(|p| *p != me).collect();
        if start.algorithm.has_clock() && me != Peer::Central {
            watched.push(NodeId::Central);
        }
        let detector = FailureDetector::new(start.heartbeat_ms.max(10), start.failure_timeout_ms, watched, Millis(0));
        let camera = start.camera_max_age_ms.map(|max_age_ms| CameraGate::new(CameraRule { max_age_ms }));
        Ok(FormationHost {
            camera,
            real_body,
            mailbox,
            me,
            start,
            frame,
            driver: Driver::new(node),
            epoch: Instant::now(),
            detector,
            published: PublishedCsc::new(Vec::new()),
            view_stamp: None,
        })
    }

    fn now(&self) -> Millis {
        Millis(self.epoch.elapsed().as_millis() as u64)
    }

    fn send(&self, to: Endpoint, message: Message) {
        if let Err(error) = self.mailbox.send(to, &message) {
            tracing::warn!(%to, %error, "send failed");
        }
    }

    /// Heartbeats may be dropped, oldest first, when a receiver's queue is full: a newer one
    /// says the same.
    fn send_heartbeat(&self, to: Endpoint, message: Message) {
        if let Err(error) = self.mailbox.send_droppable(to, &message) {
            tracing::debug!(%to, %error, "heartbeat not sent");
        }
    }

    /// Publishes `robots` (world frame) to the node's side; returns whether any position changed.
    fn publish(&mut self, robots: &[(Rank, [f64; 2])]) -> bool {
        self.published.update(robots.iter().map(|(id, [x, y])| (*id, Point::new(*x, *y))).collect())
    }

    /// The node's view of the last publication, converted into its frame when it looks; the
    /// central node (DK's clock) has no view.
    fn view(&self) -> Option<LocalView> {
        let Peer::Robot(me) = self.me else { return None };
        Some(LocalView::published(me, self.frame, &self.published))
    }

    fn heard(&mut self, from: Endpoint) {
        if let Some(peer) = from.as_peer() {
            let now = self.now();
            self.detector.heard(peer, now);
        }
    }

    fn handle_peer(&mut self, from: Endpoint, message: formation_peers::Message) {
        self.heard(from);
        let Some(peer) = from.as_peer() else { return };
        if self.detector.is_declared(peer) {
            // That incarnation was declared dead; the others have moved on without it.
            return;
        }
        if let formation_peers::Message::Node(message) = message {
            let now = self.now();
            self.driver.handle(now, Input::Message { from: peer, message });
        }
    }

    fn carry_out(&mut self, stamp: u64) {
        while let Some(effect) = self.driver.poll_effect() {
            match effect {
                Effect::Send { to, message } => {
                    self.send(Endpoint::from(to), Message::FormationPeer(formation_peers::Message::Node(message)));
                }
                Effect::Command(local) => {
                    let Peer::Robot(rank) = self.me else { continue };
                    let goal = self.frame.to_global(&local);
                    tracing::debug!(?goal, "move to");
                    match self.real_body.as_mut() {
                        // The robot drives; the world hears where it stopped (`Placed`).
                        Some(body) => body.go_to([goal.x, goal.y]),
                        None => self
                            .send(Endpoint::World, Message::RobotToWorld(robot_to_world::Message::GoTo { rank, goal: [goal.x, goal.y] })),
                    }
                }
                Effect::Event(event) => {
                    tracing::debug!(?event, stamp, "event");
                    self.send(
                        Endpoint::Orchestrator,
                        Message::RobotToOrchestrator(robot_to_orchestrator::Message::Formation {
                            robot: self.me.rank(),
                            event,
                            wall_us: stamp,
                            view: self.view_stamp,
                        }),
                    );
                }
                Effect::Trapped => {}
            }
        }
    }

    /// Sends heartbeats if due and hands the peers the detector declared dead to the node.
    fn watch(&mut self, started: bool) {
        let now = self.now();
        if self.detector.handle_timeout(now) {
            for peer in self.detector.watched() {
                self.send_heartbeat(Endpoint::from(peer), Message::FormationPeer(formation_peers::Message::Heartbeat));
            }
            if let Peer::Robot(rank) = self.me {
                self.send_heartbeat(Endpoint::World, Message::RobotToWorld(robot_to_world::Message::Heartbeat { rank }));
            }
        }
        if !started {
            return;
        }
        while let Some(peer) = self.detector.poll_down() {
            match peer {
                NodeId::Robot(rank) => {
                    tracing::warn!(%rank, "peer declared dead");
                    let report =
                        robot_to_orchestrator::Message::FormationPeerDead { robot: self.me.rank(), peer: rank, wall_us: wall_us() };
                    self.send(Endpoint::Orchestrator, Message::RobotToOrchestrator(report));
                }
                NodeId::Central => tracing::warn!("the clock is silent: no more ticks will come"),
            }
            // The detector knows which rank went silent, not which of its processes.
            self.driver.handle(now, Input::PeerDown { peer, incarnation: None });
        }
    }

    pub(crate) async fn serve(mut self, early: Early, terminate: &mut tokio::signal::unix::Signal) -> anyhow::Result<()> {
        tracing::info!(algorithm = self.start.algorithm.name(), team = self.start.team.len(), "formation started");
        crate::prepare_routes(&self.mailbox, self.me, &self.start.team, self.start.algorithm.has_clock(), false);
        let mut csc = early.csc;
        let mut started = false;
        let mut pending = early.messages;
        loop {
            // A robot starts with its first view; the clock at once.
            if !started && (self.me == Peer::Central || csc.is_some()) {
                started = true;
                let stamp = wall_us();
                if let (Some(body), Peer::Robot(rank)) = (self.real_body.as_mut(), self.me) {
                    // The real robot stands where the world put its body, facing the floor's start
                    // heading: its odometry starts there.
                    match csc.as_deref().unwrap_or_default().iter().find(|(id, _)| *id == rank) {
                        Some((_, at)) => body.start_at(*at, 0.0),
                        None => anyhow::bail!("the world's first CSC does not show robot {rank}: its e-puck's start is unknown"),
                    }
                }
                self.publish(csc.as_deref().unwrap_or_default());
                let view = self.view();
                let now = self.now();
                self.driver.handle(now, Input::Start(view));
                for (from, message) in pending.take() {
                    self.handle_peer(from, message);
                }
                self.carry_out(stamp);
            }
            let node_deadline = self.driver.next_wakeup();
            let watch_deadline = self.detector.poll_timeout();
            let stale_deadline = self.camera.as_ref().and_then(CameraGate::poll_timeout);
            let deadline = |t: Option<Millis>| t.map(|t| self.epoch + Duration::from_millis(t.0));
            tokio::select! {
                received = self.mailbox.recv_envelope() => {
                    let stamp = wall_us();
                    let Some(envelope) = received else { anyhow::bail!("the inbox of {} closed", self.me) };
                    match envelope.message {
                        Message::FormationPeer(message) if !started => {
                            self.heard(envelope.from);
                            pending.keep((envelope.from, message));
                        }
                        Message::FormationPeer(message) => self.handle_peer(envelope.from, message),
                        Message::WorldToRobot(world_to_robot::Message::Csc { .. }) if self.camera.is_some() => {}
                        Message::LocalizerToRobot(localizer_to_robot::Message::Configuration(configuration)) if self.camera.is_some() => {
                            let robots: Csc = configuration.robots.iter().map(|fix| (fix.id, [fix.x_m, fix.y_m])).collect();
                            let view_stamp = robot_to_orchestrator::ViewStamp {
                                frame: configuration.sequence,
                                frame_wall_us: configuration.frame_wall_time_ns / 1000,
                                received_wall_us: stamp,
                            };
                            if started {
                                self.view_stamp = Some(view_stamp);
                                let now = self.now();
                                let captured_ms = configuration.capture_time_ns / 1_000_000;
                                let release = self.camera.as_mut().is_some_and(|gate| gate.handle_configuration(now, captured_ms));
                                if self.publish(&robots) {
                                    if let Some(view) = self.view() {
                                        self.driver.handle(now, Input::Observation(FormationObservation::View(view)));
                                    }
                                }
                                if release {
                                    self.driver.handle(now, Input::Observation(FormationObservation::Arrived));
                                }
                            } else if shows_team(&robots.iter().map(|(id, _)| *id).collect::<Vec<_>>(), &self.start.team) {
                                let now = self.now();
                                if let Some(gate) = self.camera.as_mut() {
                                    gate.handle_configuration(now, configuration.capture_time_ns / 1_000_000);
                                }
                                self.view_stamp = Some(view_stamp);
                                csc = Some(robots);
                            }
                        }
                        Message::WorldToRobot(world_to_robot::Message::Csc { robots, .. }) => {
                            // A CSC that changes no position is not handed on (as on the
                            // simulated host); the node keeps its last view.
                            if started && self.publish(&robots) {
                                if let Some(view) = self.view() {
                                    let now = self.now();
                                    self.driver.handle(now, Input::Observation(FormationObservation::View(view)));
                                }
                            }
                            csc = Some(robots);
                        }
                        Message::WorldToRobot(world_to_robot::Message::Arrived { time_s }) if started => {
                            tracing::debug!(time_s, "arrived");
                            let now = self.now();
                            let report = self.camera.as_mut().is_none_or(|gate| gate.handle_arrived((time_s * 1000.0) as u64));
                            if report {
                                self.driver.handle(now, Input::Observation(FormationObservation::Arrived));
                            }
                        }
                        Message::OrchestratorToRobot(orchestrator_to_robot::Message::PeerDown { peer, .. }) => {
                            self.detector.transport_closed(peer);
                            self.watch(started);
                        }
                        Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop) => {
                            tracing::info!("stopped by the orchestrator");
                            return Ok(());
                        }
                        other => tracing::warn!(from = %envelope.from, ?other, "unexpected message"),
                    }
                    self.carry_out(stamp);
                }
                report = crate::or_never(self.real_body.as_mut().map(|body| body.next_report())) => {
                    let Peer::Robot(rank) = self.me else { anyhow::bail!("the clock has no body") };
                    match report {
                        BodyReport::Stopped { pose } => {
                            self.send(Endpoint::World, Message::RobotToWorld(robot_to_world::Message::Placed { rank, pose }));
                        }
                        BodyReport::Arrived { cell, .. } => anyhow::bail!("{}'s e-puck reported a grid cell {cell} in a formation", self.me),
                        BodyReport::Failed(reason) => anyhow::bail!("{}'s real body failed and was stopped: {reason}", self.me),
                    }
                }
                _ = crate::sleep_until(deadline(watch_deadline)) => {
                    let stamp = wall_us();
                    self.watch(started);
                    self.carry_out(stamp);
                }
                _ = crate::sleep_until(deadline(stale_deadline)) => {
                    let stamp = wall_us();
                    let now = self.now();
                    if self.camera.as_mut().is_some_and(|gate| gate.handle_timeout(now)) && started {
                        tracing::warn!("the configuration is stale: an empty view until the next one");
                        if self.publish(&[]) {
                            if let Some(view) = self.view() {
                                self.driver.handle(now, Input::Observation(FormationObservation::View(view)));
                            }
                        }
                    }
                    self.carry_out(stamp);
                }
                _ = crate::sleep_until(deadline(node_deadline)) => {
                    let stamp = wall_us();
                    let now = self.now();
                    self.driver.wake(now);
                    self.carry_out(stamp);
                }
                _ = terminate.recv() => {
                    tracing::info!("SIGTERM: exiting");
                    return Ok(());
                }
            }
        }
    }
}
