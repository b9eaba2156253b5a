//! The simulated host: a whole FAST fleet and its world in one process, driven by an event
//! queue in virtual time.
//!
//! It runs the very same [`coord::coverage::fast::FastRobot`] nodes and the very same
//! [`world_server::World`] as the live fleet; only the delivery of messages, the passing of time
//! and the kills are simulated. Events are ordered by (virtual time, insertion number), so a
//! configuration reproduces a run bit for bit. Messages take `message_latency_ms`, a step takes
//! `move_ms`, and a token is held for `token_hold_ms` before it leaves (the time a real robot
//! spends in its critical section; thesis 5.9.2 measured 0.654 s).
//!
//! This crate is for tests and sweeps; it is not a place for algorithm logic.

pub mod checks;
pub mod faults;
pub mod recovery;

use std::collections::{BTreeMap, BTreeSet};

use coord::coverage::fast::{FastConfig, FastEvent, FastMessage, FastRobot, FastTiming, Output, PreferredDirection};
use coord::coverage::{BodyCommand, Rank};
use coord::grid::Cell;
use coord::time::Millis;
use coord::trace::{HostEvent, TraceEvent, TraceRecord};
use world_server::{GroundTruth, Terrain, World, WorldError};

pub use faults::{FaultSchedule, Kill, KillEvery};
pub use recovery::{recovery_times, Failure};

/// Everything a simulated run needs.
#[derive(Debug, Clone)]
pub struct SimulationSetup {
    /// The terrain.
    pub terrain: Terrain,
    /// Start cell of each rank.
    pub starts: Vec<Cell>,
    /// θ_P.
    pub preferred_direction: PreferredDirection,
    /// τ1 and τ2.
    pub timing: FastTiming,
    /// One-way message delay.
    pub message_latency_ms: u64,
    /// Duration of one step.
    pub move_ms: u64,
    /// Time a robot holds the token before releasing it.
    pub token_hold_ms: u64,
    /// Who dies when.
    pub faults: FaultSchedule,
    /// Extra delays for messages sent within time windows (a congested or flaky network).
    pub delays: Vec<DelayWindow>,
    /// Stop (incomplete) after this many iterations.
    pub max_iterations: u64,
    /// Stop (incomplete) after this much virtual time.
    pub max_virtual_ms: u64,
}

/// Every message sent in `[from_ms, until_ms)` of virtual time takes `extra_ms` longer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DelayWindow {
    /// Start of the window.
    pub from_ms: u64,
    /// End of the window (exclusive).
    pub until_ms: u64,
    /// Added delay.
    pub extra_ms: u64,
}

/// Why a simulated run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// Every reachable free cell was visited.
    Completed,
    /// The iteration cap was reached.
    MaxIterations,
    /// The virtual time cap was reached.
    Timeout,
    /// Nothing was left to happen, yet coverage was incomplete.
    Stalled,
}

/// What a simulated run produced.
#[derive(Debug, Clone)]
pub struct SimulationOutcome {
    /// How it ended.
    pub end: EndReason,
    /// The world's ground truth at the end.
    pub truth: GroundTruth,
    /// Every event, in order.
    pub trace: Vec<TraceRecord>,
    /// The highest iteration begun.
    pub last_round: u64,
    /// Virtual time at the end.
    pub virtual_ms: u64,
}

/// A robot did something the world refused: a bug in a node, reported rather than hidden.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SimulationError {
    /// The world rejected a body command.
    #[error("robot {rank} at {at_ms} ms: {refusal}")]
    World {
        /// The robot.
        rank: Rank,
        /// Virtual time.
        at_ms: u64,
        /// The refusal.
        refusal: WorldError,
    },
    /// The setup cannot be simulated.
    #[error("invalid setup: {0}")]
    Setup(String),
}

#[derive(Debug, Clone)]
enum Scheduled {
    Deliver { to: Rank, from: Rank, message: FastMessage },
    BodyDone { rank: Rank },
}

/// Runs a fleet to completion (or a cap) and returns its outcome.
pub fn simulate(setup: &SimulationSetup) -> Result<SimulationOutcome, SimulationError> {
    Simulation::new(setup)?.run()
}

struct Simulation<'a> {
    setup: &'a SimulationSetup,
    now: Millis,
    queue: BTreeMap<(Millis, u64), Scheduled>,
    next_id: u64,
    robots: BTreeMap<Rank, FastRobot>,
    alive: BTreeSet<Rank>,
    killed: BTreeSet<Rank>,
    world: World,
    trace: Vec<TraceRecord>,
    round: u64,
    complete_logged: bool,
}

impl<'a> Simulation<'a> {
    fn new(setup: &'a SimulationSetup) -> Result<Self, SimulationError> {
        if setup.starts.is_empty() {
            return Err(SimulationError::Setup("a fleet needs at least one robot".into()));
        }
        let world = World::new(setup.terrain.clone(), &setup.starts).map_err(|source| SimulationError::World {
            rank: Rank(0),
            at_ms: 0,
            refusal: source,
        })?;
        let team: Vec<Rank> = (0..setup.starts.len()).map(|i| Rank(i as u16)).collect();
        let robots = team
            .iter()
            .map(|rank| {
                let config = FastConfig {
                    rank: *rank,
                    team: team.clone(),
                    size: setup.terrain.size(),
                    preferred_direction: setup.preferred_direction,
                    timing: setup.timing,
                };
                (*rank, FastRobot::new(config))
            })
            .collect();
        Ok(Self {
            setup,
            now: Millis(0),
            queue: BTreeMap::new(),
            next_id: 0,
            robots,
            alive: team.iter().copied().collect(),
            killed: BTreeSet::new(),
            world,
            trace: Vec::new(),
            round: 0,
            complete_logged: false,
        })
    }

    fn run(mut self) -> Result<SimulationOutcome, SimulationError> {
        let ranks: Vec<Rank> = self.robots.keys().copied().collect();
        for rank in ranks {
            if let Some(robot) = self.robots.get_mut(&rank) {
                robot.handle_start(self.now);
            }
            self.pump(rank)?;
        }
        let end = loop {
            if self.world.ground_truth().is_complete() {
                break EndReason::Completed;
            }
            if self.round > self.setup.max_iterations {
                break EndReason::MaxIterations;
            }
            let next_event = self.queue.keys().next().map(|(t, _)| *t);
            let next_timer = self.alive.iter().filter_map(|r| self.robots.get(r)?.poll_timeout()).min();
            let Some(next) = [next_event, next_timer].into_iter().flatten().min() else {
                break EndReason::Stalled;
            };
            if next.0 > self.setup.max_virtual_ms {
                break EndReason::Timeout;
            }
            self.now = self.now.max(next);
            if next_event == Some(next) {
                if let Some((_, event)) = self.queue.pop_first() {
                    self.dispatch(event)?;
                }
            } else {
                let due: Vec<Rank> = self
                    .alive
                    .iter()
                    .copied()
                    .filter(|r| self.robots.get(r).and_then(FastRobot::poll_timeout).is_some_and(|t| t <= self.now))
                    .collect();
                for rank in due {
                    if let Some(robot) = self.robots.get_mut(&rank) {
                        robot.handle_timeout(self.now);
                    }
                    self.pump(rank)?;
                }
            }
        };
        Ok(SimulationOutcome { end, truth: self.world.ground_truth(), trace: self.trace, last_round: self.round, virtual_ms: self.now.0 })
    }

    fn schedule(&mut self, delay_ms: u64, event: Scheduled) {
        self.next_id += 1;
        self.queue.insert((self.now.plus(delay_ms), self.next_id), event);
    }

    fn record(&mut self, rank: Option<Rank>, event: TraceEvent) {
        self.trace.push(TraceRecord { t_ms: self.now.0, rank, event });
    }

    fn dispatch(&mut self, event: Scheduled) -> Result<(), SimulationError> {
        match event {
            Scheduled::Deliver { to, from, message } => {
                if !self.alive.contains(&to) {
                    return Ok(());
                }
                if let Some(robot) = self.robots.get_mut(&to) {
                    robot.handle_peer_message(self.now, from, message);
                }
                self.pump(to)
            }
            Scheduled::BodyDone { rank } => {
                if !self.alive.contains(&rank) {
                    return Ok(());
                }
                let at_ms = self.now.0;
                let world_error = |refusal| SimulationError::World { rank, at_ms, refusal };
                let stepping = self.world.bodies().get(&rank).and_then(|b| b.stepping_to);
                let reading = match stepping {
                    Some((to, round)) => {
                        let from = self.world.bodies().get(&rank).map(|b| b.cell).unwrap_or(to);
                        let redundant = self.world.is_visited(to);
                        let reading = self.world.complete_step(rank).map_err(world_error)?;
                        self.record(Some(rank), TraceEvent::Host(HostEvent::Moved { from, to, round, redundant }));
                        reading
                    }
                    None => self.world.sense(rank).map_err(world_error)?,
                };
                if let (Some(round), false) = (self.world.ground_truth().completed_at_round, self.complete_logged) {
                    self.complete_logged = true;
                    self.record(None, TraceEvent::Host(HostEvent::CoverageComplete { round }));
                }
                if let Some(robot) = self.robots.get_mut(&rank) {
                    robot.handle_body_report(self.now, reading);
                }
                self.pump(rank)
            }
        }
    }

    /// Carries out a node's outputs. Kills triggered at the start of an iteration take effect
    /// once the node's outputs are out, as on the live host where the kill follows the event;
    /// a kill of the token holder takes effect at once, so the token dies with it.
    fn pump(&mut self, rank: Rank) -> Result<(), SimulationError> {
        let mut deferred_kills = Vec::new();
        loop {
            if !self.alive.contains(&rank) {
                return Ok(());
            }
            let Some(output) = self.robots.get_mut(&rank).and_then(FastRobot::poll_output) else {
                break;
            };
            match output {
                Output::Send { to, message } => {
                    let hold = if matches!(message, FastMessage::Token(_)) { self.setup.token_hold_ms } else { 0 };
                    let now = self.now.0;
                    let extra: u64 = self.setup.delays.iter().filter(|w| (w.from_ms..w.until_ms).contains(&now)).map(|w| w.extra_ms).sum();
                    self.schedule(self.setup.message_latency_ms + hold + extra, Scheduled::Deliver { to, from: rank, message });
                }
                Output::Body(BodyCommand::Sense) => {
                    self.schedule(self.setup.message_latency_ms, Scheduled::BodyDone { rank });
                }
                Output::Body(BodyCommand::MoveTo { cell, round }) => {
                    let at_ms = self.now.0;
                    self.world.begin_step(rank, cell, round).map_err(|refusal| SimulationError::World { rank, at_ms, refusal })?;
                    self.schedule(self.setup.move_ms, Scheduled::BodyDone { rank });
                }
                Output::Event(event) => {
                    match &event {
                        FastEvent::RoundStarted { round } => {
                            self.round = self.round.max(*round);
                            deferred_kills.extend(self.setup.faults.victims_at_round_start(*round, &self.alive, &self.killed));
                        }
                        FastEvent::TokenAccepted { round, .. }
                            if self.setup.faults.kills_on_token(rank, *round, &self.killed) && self.alive.len() > 1 =>
                        {
                            self.record(Some(rank), TraceEvent::Fast(event));
                            self.kill(rank);
                            return Ok(());
                        }
                        _ => {}
                    }
                    self.record(Some(rank), TraceEvent::Fast(event));
                }
            }
        }
        for victim in deferred_kills {
            if self.alive.len() > 1 {
                self.kill(victim);
            }
        }
        Ok(())
    }

    fn kill(&mut self, rank: Rank) {
        if !self.alive.remove(&rank) {
            return;
        }
        self.killed.insert(rank);
        let cell = self.world.kill(rank).ok();
        self.record(Some(rank), TraceEvent::Host(HostEvent::Killed { round: self.round, cell }));
    }
}

#[cfg(test)]
mod tests;
