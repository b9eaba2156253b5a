//! The robot node, the thesis's "Vrobot" (3.6.2.2): one robot's coordination node, its transport
//! to its peers, and its body client; and, in the same host code, the central planner or station
//! of the coverage algorithms that have one (CAC 4.5-4.8, Puig 4.3.3, BSA-CMI 5.8), which runs as
//! its own process, `coverage-planner`.
//!
//! This process is a host and nothing more: it pumps a [`coord::coverage::node::CoverageNode`],
//! turning the node's outputs into messages (to peers, to the body in the world, to the
//! orchestrator as telemetry) and incoming messages and timer expiries into the node's inputs.
//! The body is the simulated one served by world-server, or a real robot (`--epuck PORT`, or
//! `--bridge ADDR` for the robot bridge protocol; [`body`]: the robot drives each move, then the
//! world hears of it as an ordinary `MoveTo`).
//!
//! Start-up follows thesis 5.7.1: the node opens its inbox, reports `Ready` to the orchestrator
//! (repeatedly, so a node started by hand before the orchestrator is fine), and receives the
//! algorithm, team and timing in `Start`. Peer messages that arrive first are kept
//! ([`coord::host::early`]) and handed to the node once it has started.
//!
//! Everything between inputs and effects is [`coord::host::Driver`], the same code the simulated
//! host runs: the critical-section hold, the token trap of a `:token` kill. This file only turns
//! messages into inputs, the driver's wake-up into a tokio timer, and effects into messages.
//!
//! # Effects leave in the order the next node needs them
//!
//! The effects of one input are carried out body commands first, then messages to peers, then
//! events for the orchestrator. Each class goes to its own destinations (the world, peers, the
//! orchestrator), so the order a destination sees is the driver's; what changes is only which
//! destination is served first. A FAST holder's outputs are `token_accepted`, `target_selected`,
//! `token_released`, the token, the move: sent in that order, the token waited behind three
//! telemetry messages (on iceoryx2 each one a publish and a wake-up of the orchestrator), and the
//! orchestrator was woken before the next holder, competing for the same cores. The move goes
//! before the token, though: once the token is out, the next holder's move can reach the world
//! within microseconds, and the world must see a robot's move before the moves it made
//! possible, or two overlapping steps complete in the other order than on the simulated host
//! (and with them the iteration that completes coverage; a live run then reports one iteration
//! fewer). The world sees messages from different senders in the order they reach it, so the
//! move must be in its inbox before the token leaves.
//!
//! Being in an inbox is not being woken, though: the move and the events go out with
//! [`Mailbox::send_deferred`] and their receivers are woken ([`Mailbox::wake_deferred`]) only
//! after the token has left, so on iceoryx2 the next holder is the first process woken and the
//! orchestrator is woken once for the three events, not three times (on two cores a woken
//! process took the sender's core; the move's and the token's sends cost 33 and 52 µs of a
//! 170 µs hop, the move's now 5 µs). Over TCP a send to an idle connection is written at once
//! (wire's TCP transport), so the move, the token and the events leave in that order while this
//! task runs, and the kernel wakes each receiver as its bytes arrive: the world before the next
//! holder, which TCP offers no way to put off.
//!
//! # Event stamps
//!
//! Every event carries this process's wall clock (`wall_us`), which the trace uses. A
//! [milestone](coord::host::Milestone) (an iteration began, the token was taken) is stamped when
//! the node was handed the input that caused it; every other event when the node had finished
//! with that input (the driver returned its effects), before any effect is carried out. So for
//! a FAST holder `token_accepted` to `token_released` is its critical section (reading the token,
//! updating the map, selecting a target, building the next token), and the rest of the time
//! from one holder's `token_accepted` to the next one's is the hand-over: encoding, the
//! transport, and the next holder's wake-up and decoding. The simulated host stamps both with
//! the same virtual instant.

pub mod body;
mod formation;
mod partition;

use std::time::Duration;

use anyhow::Context;
use coord::coverage::node::{planner_node, robot_node, CoverageMessage, CoverageNode, Peer, PlannerSetup, RobotSetup};
use coord::coverage::{BodyCommand, Rank};
use coord::host::early::EarlyInputs;
use coord::host::{CoverageFamily, Driver, Effect, Family, Input};
use coord::time::Millis;
use tokio::time::Instant;
use tracing::Instrument;
use wire::messages::orchestrator_to_robot::{self, Start};
use wire::messages::{robot_to_orchestrator, robot_to_world, world_to_robot, Message};
use wire::transport::Mailbox;
use wire::Endpoint;

/// The robot node's command line.
#[derive(Debug, clap::Parser)]
#[command(name = "robot-node", about = "One robot of a fleet: its coordination node, peer transport and body client")]
pub struct Args {
    /// This robot's rank, 0..N-1.
    #[arg(long)]
    pub rank: u16,
    /// How the fleet talks.
    #[command(flatten)]
    pub transport: fleet_process::TransportArgs,
    /// A real robot in place of the world's body (coverage missions).
    #[command(flatten)]
    pub body: body::BodyArgs,
}

/// The planner's command line.
#[derive(Debug, clap::Parser)]
#[command(name = "coverage-planner", about = "The central planner or station of a coverage fleet (CAC, Puig, BSA-CMI)")]
pub struct PlannerArgs {
    /// How the fleet talks.
    #[command(flatten)]
    pub transport: fleet_process::TransportArgs,
}

/// Runs a robot node until the orchestrator stops it.
pub async fn run(args: Args) -> anyhow::Result<()> {
    let body = body::RealBody::open(&args.body, args.rank).await.with_context(|| format!("robot {}: its real body", args.rank))?;
    host(Peer::Robot(Rank(args.rank)), &args.transport, body).await
}

/// Runs the planner until the orchestrator stops it.
pub async fn run_planner(args: PlannerArgs) -> anyhow::Result<()> {
    host(Peer::Central, &args.transport, None).await
}

async fn host(me: Peer, transport: &fleet_process::TransportArgs, real_body: Option<body::RealBody>) -> anyhow::Result<()> {
    let endpoint = Endpoint::from(me);
    let directory = transport.directory(endpoint).map_err(anyhow::Error::msg)?;
    let mailbox = Mailbox::open(endpoint, &directory).await.with_context(|| format!("opening the inbox of {me}"))?;
    let span = match me {
        Peer::Robot(rank) => tracing::info_span!("robot", rank = rank.0),
        Peer::Central => tracing::info_span!("planner"),
    };
    serve_on(mailbox, me, real_body).instrument(span).await
}

/// Serves node `me` (a robot with the world's body, or the central node) on an open mailbox
/// until the orchestrator stops it: the whole host loop of this process, without its start-up.
/// Besides [`run`] and [`run_planner`], tests use it to drive the live environment's code in one
/// process (`robot-node/tests/environments.rs`).
pub async fn serve(mailbox: Mailbox, me: Peer) -> anyhow::Result<()> {
    serve_on(mailbox, me, None).await
}

async fn serve_on(mailbox: Mailbox, me: Peer, real_body: Option<body::RealBody>) -> anyhow::Result<()> {
    NodeHost { mailbox, me, real_body, epoch: Instant::now(), commands: Vec::new(), sends: Vec::new(), events: Vec::new() }.serve().await
}

/// What the orchestrator started: a coverage or a formation mission.
enum Begin {
    Coverage(Box<Start>),
    Formation(Box<wire::messages::orchestrator_to_robot::FormationStart>),
    Partition(Box<wire::messages::orchestrator_to_robot::PartitionStart>),
}

struct NodeHost {
    mailbox: Mailbox,
    me: Peer,
    /// A real robot driven from here instead of the world's body ([`body`]).
    real_body: Option<body::RealBody>,
    epoch: Instant,
    /// Body commands and events of the effects being carried out, kept between calls so
    /// carrying out allocates nothing in the steady state (see the module docs on the order).
    commands: Vec<BodyCommand>,
    sends: Vec<(Peer, CoverageMessage)>,
    events: Vec<coord::coverage::node::NodeEvent>,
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

    /// Like [`NodeHost::send`], but the receiver is woken only by the next
    /// [`Mailbox::wake_deferred`] (see the module docs on the order).
    fn send_deferred(&self, to: Endpoint, message: Message) {
        if let Err(error) = self.mailbox.send_deferred(to, &message) {
            tracing::warn!(%to, %error, "send failed");
        }
    }

    fn build(&self, start: Start) -> anyhow::Result<Box<dyn CoverageNode>> {
        match self.me {
            Peer::Robot(rank) => Ok(robot_node(
                start.algorithm,
                &RobotSetup {
                    rank,
                    team: start.team,
                    size: start.size,
                    preferred_direction: start.preferred_direction,
                    fast_timing: start.timing,
                    seed: start.seed,
                    params: start.params,
                    token_hold_ms: start.token_hold_ms,
                    join: start.join,
                },
            )),
            Peer::Central => {
                let setup = PlannerSetup { team: start.team, size: start.size, seed: start.seed, params: start.params };
                planner_node(start.algorithm, &setup).with_context(|| format!("{} has no planner", start.algorithm))
            }
        }
    }

    async fn serve(mut self) -> anyhow::Result<()> {
        let mut terminate =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("installing the SIGTERM handler")?;
        let mut early = EarlyInputs::default();
        let mut early_formation = formation::Early::default();
        let mut early_partition = partition::Early::default();
        let start = match self.await_start(&mut terminate, &mut early, &mut early_formation, &mut early_partition).await? {
            None => return Ok(()),
            Some(Begin::Coverage(start)) => *start,
            Some(Begin::Formation(start)) => {
                let NodeHost { mailbox, me, real_body, .. } = self;
                return formation::FormationHost::new(mailbox, me, *start, real_body)?.serve(early_formation, &mut terminate).await;
            }
            Some(Begin::Partition(start)) => {
                let NodeHost { mailbox, me, .. } = self;
                return partition::PartitionHost::new(mailbox, me, &start)?.serve(early_partition, &mut terminate).await;
            }
        };
        tracing::info!(team = start.team.len(), algorithm = %start.algorithm, "mission started");
        prepare_routes(&self.mailbox, self.me, &start.team, start.algorithm.has_planner(), false);
        let trap = start.token_trap;
        let mut driver = Driver::new(self.build(start)?);
        if let Some(round) = trap {
            driver.trap_token_from(round);
        }
        if early.dropped() > 0 {
            tracing::warn!(dropped = early.dropped(), "peer messages dropped before the start");
        }
        let taken_us = fleet_process::wall_us();
        driver.handle(self.now(), Input::Start(()));
        for (from, message) in early.take() {
            driver.handle(self.now(), Input::Message { from, message });
        }
        self.carry_out(&mut driver, taken_us, 0);
        loop {
            let deadline = driver.next_wakeup().map(|t| self.epoch + Duration::from_millis(t.0));
            // When the input below is handed to the driver (see the module docs on stamps), and,
            // for a peer's message, when its sender encoded it.
            let taken_us;
            let mut input_sent_us = 0;
            tokio::select! {
                received = self.mailbox.recv_envelope() => {
                    taken_us = fleet_process::wall_us();
                    let Some(envelope) = received else { anyhow::bail!("the inbox of {} closed", self.me) };
                    let now = self.now();
                    match (envelope.from.as_peer(), envelope.message) {
                        (Some(from), Message::RobotToRobot(message)) => {
                            input_sent_us = envelope.sent_us;
                            driver.handle(now, Input::Message { from, message });
                        }
                        (_, Message::WorldToRobot(world_to_robot::Message::Sensed(reading))) => {
                            if let Some(real_body) = self.real_body.as_mut() {
                                real_body.sensed(reading.at);
                            }
                            driver.handle(now, Input::Observation(reading));
                        }
                        (_, Message::WorldToRobot(world_to_robot::Message::Refused { reason })) => {
                            anyhow::bail!("the world refused {}'s body command: {reason}", self.me);
                        }
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::ReleaseTrap)) => driver.release_trap(now),
                        // The operator's pause: the driver stops the node's clock (see
                        // `coord::host::pause`), so no τ1 or τ2 falls due during it.
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Pause)) => {
                            tracing::info!("paused by the operator");
                            driver.pause(now);
                        }
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Resume)) => {
                            tracing::info!("resumed by the operator");
                            driver.resume(now);
                        }
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::PeerDown { peer, incarnation })) => {
                            if peer != self.me {
                                tracing::info!(%peer, ?incarnation, "the supervisor reports a peer down");
                                driver.handle(now, Input::PeerDown { peer, incarnation });
                            }
                        }
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop)) => {
                            tracing::info!("stopped by the orchestrator");
                            return Ok(());
                        }
                        (_, other) => tracing::warn!(from = %envelope.from, ?other, "unexpected message"),
                    }
                }
                _ = sleep_until(deadline) => {
                    taken_us = fleet_process::wall_us();
                    driver.wake(self.now());
                }
                report = or_never(self.real_body.as_mut().map(|body| body.next_report())) => {
                    match report {
                        // The robot is where the node sent it: now the world moves its body there.
                        body::BodyReport::Arrived { cell, round } => {
                            let Peer::Robot(rank) = self.me else { anyhow::bail!("the central node has no body") };
                            self.send(Endpoint::World, Message::RobotToWorld(robot_to_world::Message::MoveTo { rank, cell, round }));
                        }
                        body::BodyReport::Failed(reason) => anyhow::bail!("{}'s real body failed and was stopped: {reason}", self.me),
                        body::BodyReport::Stopped { .. } => anyhow::bail!("{}'s real body reported a formation stop in a coverage mission", self.me),
                    }
                    continue;
                }
                _ = terminate.recv() => {
                    tracing::info!("SIGTERM: exiting");
                    return Ok(());
                }
            }
            self.carry_out(&mut driver, taken_us, input_sent_us);
        }
    }

    /// Reports `Ready` every half second until `Start` arrives, keeping peer messages in `early`.
    /// `None`: told to stop first.
    async fn await_start(
        &mut self,
        terminate: &mut tokio::signal::unix::Signal,
        early: &mut EarlyInputs<(Peer, CoverageMessage)>,
        early_formation: &mut formation::Early,
        early_partition: &mut partition::Early,
    ) -> anyhow::Result<Option<Begin>> {
        let ready = Message::RobotToOrchestrator(robot_to_orchestrator::Message::Ready { node: self.me, pid: std::process::id() });
        let mut ticker = tokio::time::interval(Duration::from_millis(500));
        // While routes asked for by `OpenRoutes` are being opened: check every few ms and answer
        // `RoutesOpen` when they are.
        let mut opening = false;
        let mut route_check = tokio::time::interval(Duration::from_millis(2));
        loop {
            tokio::select! {
                _ = ticker.tick() => self.send(Endpoint::Orchestrator, ready.clone()),
                _ = route_check.tick(), if opening => {
                    if self.mailbox.routes_being_prepared() == 0 {
                        opening = false;
                        self.send(Endpoint::Orchestrator, Message::RobotToOrchestrator(robot_to_orchestrator::Message::RoutesOpen { node: self.me }));
                    }
                }
                received = self.mailbox.recv_envelope() => match received {
                    None => anyhow::bail!("the inbox of {} closed before the mission started", self.me),
                    Some(envelope) => match (envelope.from.as_peer(), envelope.message) {
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Start(start))) => {
                            return Ok(Some(Begin::Coverage(start)));
                        }
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::StartFormation(start))) => {
                            return Ok(Some(Begin::Formation(start)));
                        }
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::StartPartition(start))) => {
                            return Ok(Some(Begin::Partition(start)));
                        }
                        (_, Message::Partition(message)) => {
                            early_partition.inputs.keep((envelope.from, message));
                        }
                        (_, Message::WorldToRobot(world_to_robot::Message::Csc { robots, .. })) => {
                            early_formation.csc = Some(robots);
                        }
                        (_, Message::FormationPeer(message)) => {
                            early_formation.messages.keep((envelope.from, message));
                        }
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop)) => {
                            tracing::info!("stopped by the orchestrator before the mission started");
                            return Ok(None);
                        }
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::OpenRoutes { team, has_central })) => {
                            prepare_routes(&self.mailbox, self.me, &team, has_central, true);
                            opening = true;
                        }
                        (_, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Ping { seq })) => {
                            self.send(Endpoint::Orchestrator, Message::RobotToOrchestrator(robot_to_orchestrator::Message::Pong { node: self.me, seq }));
                        }
                        (Some(from), Message::RobotToRobot(message)) => {
                            early.keep((from, message));
                        }
                        (_, other) => tracing::warn!(from = %envelope.from, ?other, "dropped before start"),
                    },
                },
                _ = terminate.recv() => return Ok(None),
            }
        }
    }

    /// Carries out the driver's effects: body commands to the world, then messages to peers,
    /// then events to the orchestrator (see the module docs on the order and on the stamps;
    /// `taken_us` is when the driver was handed the input, and the driver has already run it;
    /// `input_sent_us` when a peer encoded the message that was the input, else 0). A closed
    /// token trap leaves the node silent until the orchestrator's SIGKILL (or its `ReleaseTrap`).
    fn carry_out(&mut self, driver: &mut Driver<CoverageFamily, Box<dyn CoverageNode>>, taken_us: u64, input_sent_us: u64) {
        let done_us = fleet_process::wall_us();
        let mut commands = std::mem::take(&mut self.commands);
        let mut events = std::mem::take(&mut self.events);
        let mut sends = std::mem::take(&mut self.sends);
        while let Some(effect) = driver.poll_effect() {
            match effect {
                Effect::Send { to, message } => sends.push((to, message)),
                Effect::Command(command) => commands.push(command),
                Effect::Event(event) => events.push(event),
                Effect::Trapped => tracing::info!("token trap closed: holding the token until the orchestrator's kill"),
            }
        }
        for command in commands.drain(..) {
            let Peer::Robot(rank) = self.me else {
                tracing::error!(?command, "the central node asked for a body command; ignored");
                continue;
            };
            let message = match (command, self.real_body.as_mut()) {
                (BodyCommand::Sense, _) => robot_to_world::Message::Sense { rank },
                (BodyCommand::MoveTo { cell, round }, Some(real_body)) => {
                    // The real robot drives first; the world hears of the move on arrival.
                    real_body.move_to(cell, round);
                    continue;
                }
                (BodyCommand::MoveTo { cell, round }, None) => robot_to_world::Message::MoveTo { rank, cell, round },
            };
            self.send_deferred(Endpoint::World, Message::RobotToWorld(message));
        }
        for (to, message) in sends.drain(..) {
            self.send(Endpoint::from(to), Message::RobotToRobot(message));
        }
        for event in events.drain(..) {
            tracing::debug!(t_ms = self.now().0, ?event, "event");
            let wall_us = if CoverageFamily::milestone(&event).is_some() { taken_us } else { done_us };
            self.send_deferred(
                Endpoint::Orchestrator,
                Message::RobotToOrchestrator(robot_to_orchestrator::Message::Event { node: self.me, event, wall_us, input_sent_us }),
            );
        }
        self.mailbox.wake_deferred();
        self.commands = commands;
        self.sends = sends;
        self.events = events;
    }
}

/// Opens the transport's way to every node this one may talk to (the team, the world, the central
/// node if the algorithm has one), before the first message needs it, so a beacon to the whole
/// team (FAST 5.4) or a first heartbeat does not pay for it. `now`: at once (the fleet is not
/// running yet), else spaced out in the background.
pub(crate) fn prepare_routes(mailbox: &Mailbox, me: Peer, team: &[Rank], has_central: bool, now: bool) {
    let central = has_central.then_some(Endpoint::Planner);
    for to in team.iter().map(|r| Endpoint::Robot(*r)).chain([Endpoint::World]).chain(central) {
        if to.as_peer() == Some(me) {
            continue;
        }
        if let Err(error) = mailbox.prepare(to, now) {
            tracing::warn!(%to, %error, "cannot prepare the route");
        }
    }
}

/// What `future` gives, or never without one (a `select!` branch that only a real body has).
pub(crate) async fn or_never<F: std::future::Future>(future: Option<F>) -> F::Output {
    match future {
        Some(future) => future.await,
        None => std::future::pending().await,
    }
}

async fn sleep_until(deadline: Option<Instant>) {
    match deadline {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}
