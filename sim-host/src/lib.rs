//! The simulated host: a whole coverage fleet (robots, and the planner or station of the
//! algorithms that have one) and its world in one process, driven by an event queue in virtual
//! time.
//!
//! It runs the very same [`coord::coverage::node::CoverageNode`]s and the very same
//! [`world::World`] as the live fleet; only the delivery of messages, the passing of time
//! and the kills are simulated. Moves tagged [`WORLD_COUNTS_ROUND`] (every algorithm but FAST)
//! are counted by the world's step clock: a step starting at `t` belongs to iteration
//! `t / move_ms + 1`. Events are ordered by (virtual time, insertion number), so a
//! configuration reproduces a run bit for bit. Messages take `message_latency_ms`, a step takes
//! `move_ms`, and a token is held for `token_hold_ms` before it leaves (the time a real robot
//! spends in its critical section; thesis 5.9.2 measured 0.654 s).
//!
//! This crate is for tests and sweeps; it is not a place for algorithm logic.

pub mod camera;
pub mod checks;
pub mod formation;
pub mod partition;
pub mod recovery;

use std::collections::BTreeMap;

use coord::coverage::fast::{FastTiming, PreferredDirection};
use coord::coverage::node::{
    planner_node, robot_node, Algorithm, AlgorithmParams, CoverageMessage, CoverageNode, NodeEvent, Peer, PlannerSetup, RobotSetup,
};
use coord::coverage::{BodyCommand, Rank};
use coord::grid::Cell;
use coord::host::{CoverageFamily, Driver, Effect, Family, Input, StepClock};
use coord::time::Millis;
use coord::trace::{HostEvent, TraceEvent, TraceRecord};
use world::{GroundTruth, Terrain, World, WorldError};

pub use coord::host::faults::{FaultPlan, FaultSchedule, Kill, KillEvery};
pub use recovery::{exclusions, recovery_times, Failure};

/// Everything a simulated run needs.
#[derive(Debug, Clone)]
pub struct SimulationSetup {
    /// The coverage algorithm.
    pub algorithm: Algorithm,
    /// Its parameters.
    pub params: AlgorithmParams,
    /// Seed handed to the nodes' random number generators.
    pub seed: u64,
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
    /// The supervisor's death signal: every surviving node gets `PeerDown` this long after a kill,
    /// as a live fleet's nodes get it from the orchestrator that reaped the process. `None`, the
    /// thesis's setting and the sweeps' (5.9.1 has no failure detector), leaves deaths to the
    /// algorithms' own timeouts.
    pub peer_down_after_ms: Option<u64>,
    /// Stop (incomplete) after this many iterations.
    pub max_iterations: u64,
    /// Stop (incomplete) after this much virtual time.
    pub max_virtual_ms: u64,
}

impl SimulationSetup {
    /// A setup with the defaults of `orchestrator simulate`: 1 ms messages, 5 ms steps, τ1 and
    /// τ2 from the default floors, no faults, caps of 100 000 iterations and an hour of virtual
    /// time.
    pub fn for_algorithm(algorithm: Algorithm, terrain: Terrain, starts: Vec<Cell>) -> Self {
        Self {
            algorithm,
            params: AlgorithmParams::default(),
            seed: 1,
            terrain,
            starts,
            preferred_direction: PreferredDirection::North,
            timing: FastTiming { token_timeout_ms: 1500, beacon_timeout_ms: 500 },
            message_latency_ms: 1,
            move_ms: 5,
            token_hold_ms: 0,
            faults: FaultSchedule::default(),
            delays: Vec::new(),
            peer_down_after_ms: None,
            max_iterations: 100_000,
            max_virtual_ms: 3_600_000,
        }
    }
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
    Deliver { to: Peer, from: Peer, message: CoverageMessage },
    PeerDown { to: Peer, peer: Peer },
    BodyDone { rank: Rank },
}

/// Runs a fleet to completion (or a cap) and returns its outcome.
pub fn simulate(setup: &SimulationSetup) -> Result<SimulationOutcome, SimulationError> {
    Simulation::new(setup)?.run()
}

/// A coverage node and the host protocol around it.
type Hosted = Driver<CoverageFamily, Box<dyn CoverageNode>>;

struct Simulation<'a> {
    setup: &'a SimulationSetup,
    now: Millis,
    queue: BTreeMap<(Millis, u64), Scheduled>,
    next_id: u64,
    /// Robots and the central node.
    nodes: BTreeMap<Peer, Hosted>,
    faults: FaultPlan,
    world: World,
    clock: StepClock,
    trace: Vec<TraceRecord>,
    /// Whether iterations come from the step clock (every algorithm but FAST).
    clock_counted: bool,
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
        let faults = FaultPlan::new(setup.faults.clone(), team.iter().copied());
        let mut nodes: BTreeMap<Peer, Hosted> = team
            .iter()
            .map(|rank| {
                let robot = RobotSetup {
                    rank: *rank,
                    team: team.clone(),
                    size: setup.terrain.size(),
                    preferred_direction: setup.preferred_direction,
                    fast_timing: setup.timing,
                    seed: setup.seed,
                    params: setup.params.clone(),
                    token_hold_ms: setup.token_hold_ms,
                };
                let mut driver = Driver::new(robot_node(setup.algorithm, &robot));
                if let Some(round) = faults.token_trap(*rank) {
                    driver.trap_token_from(round);
                }
                (Peer::Robot(*rank), driver)
            })
            .collect();
        let planner = PlannerSetup { team: team.clone(), size: setup.terrain.size(), seed: setup.seed, params: setup.params.clone() };
        if let Some(planner) = planner_node(setup.algorithm, &planner) {
            nodes.insert(Peer::Central, Driver::new(planner));
        }
        Ok(Self {
            setup,
            now: Millis(0),
            queue: BTreeMap::new(),
            next_id: 0,
            nodes,
            faults,
            world,
            clock: StepClock::new(setup.move_ms),
            trace: Vec::new(),
            clock_counted: setup.algorithm != Algorithm::Fast,
            complete_logged: false,
        })
    }

    fn run(mut self) -> Result<SimulationOutcome, SimulationError> {
        // The central node first, so that it is ready when the robots' first reports come.
        let peers: Vec<Peer> = self.nodes.keys().copied().rev().collect();
        for peer in peers {
            if let Some(node) = self.nodes.get_mut(&peer) {
                node.handle(self.now, Input::Start(()));
            }
            self.pump(peer)?;
        }
        let end = loop {
            if self.world.ground_truth().is_complete() {
                break EndReason::Completed;
            }
            if self.faults.round() > self.setup.max_iterations {
                break EndReason::MaxIterations;
            }
            let next_event = self.queue.keys().next().map(|(t, _)| *t);
            let next_timer = self.running().filter_map(|p| self.nodes.get(&p)?.next_wakeup()).min();
            // With a step clock and a fault schedule, every iteration's start is a moment at which
            // someone may die, whether or not a robot moves then.
            let next_iteration = (self.clock_counted && !self.setup.faults.is_empty() && self.faults.alive().len() > 1)
                .then(|| self.clock.start_of_round_after(self.faults.round()));
            let Some(next) = [next_event, next_timer].into_iter().flatten().min() else {
                break EndReason::Stalled;
            };
            let next = next_iteration.map_or(next, |at| at.min(next));
            if self.clock_counted && next_iteration == Some(next) && next_event != Some(next) && next_timer != Some(next) {
                self.now = self.now.max(next);
                self.advance_clock_rounds();
                continue;
            }
            if next.0 > self.setup.max_virtual_ms {
                break EndReason::Timeout;
            }
            self.now = self.now.max(next);
            if self.clock_counted {
                self.advance_clock_rounds();
            }
            if next_event == Some(next) {
                if let Some((_, event)) = self.queue.pop_first() {
                    self.dispatch(event)?;
                }
            } else {
                let now = self.now;
                let due: Vec<Peer> =
                    self.running().filter(|p| self.nodes.get(p).and_then(|n| n.next_wakeup()).is_some_and(|t| t <= now)).collect();
                for peer in due {
                    if let Some(node) = self.nodes.get_mut(&peer) {
                        node.wake(self.now);
                    }
                    self.pump(peer)?;
                }
            }
        };
        Ok(SimulationOutcome {
            end,
            truth: self.world.ground_truth(),
            trace: self.trace,
            last_round: self.faults.round(),
            virtual_ms: self.now.0,
        })
    }

    /// The nodes still running: live robots and the central node.
    fn running(&self) -> impl Iterator<Item = Peer> + '_ {
        self.nodes.keys().copied().filter(|p| self.is_running(*p))
    }

    fn is_running(&self, peer: Peer) -> bool {
        match peer {
            Peer::Robot(rank) => self.faults.alive().contains(&rank),
            Peer::Central => self.nodes.contains_key(&Peer::Central),
        }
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
                if !self.is_running(to) {
                    return Ok(());
                }
                if let Some(node) = self.nodes.get_mut(&to) {
                    node.handle(self.now, Input::Message { from, message });
                }
                self.pump(to)
            }
            Scheduled::PeerDown { to, peer } => {
                if !self.is_running(to) {
                    return Ok(());
                }
                if let Some(node) = self.nodes.get_mut(&to) {
                    node.handle(self.now, Input::PeerDown(peer));
                }
                self.pump(to)
            }
            Scheduled::BodyDone { rank } => {
                if !self.faults.alive().contains(&rank) {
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
                if let Some(node) = self.nodes.get_mut(&Peer::Robot(rank)) {
                    node.handle(self.now, Input::Observation(reading));
                }
                self.pump(Peer::Robot(rank))
            }
        }
    }

    /// Carries out a node's effects. Kills triggered at the start of an iteration take effect
    /// once the node's effects are out, as on the live host where the kill follows the event;
    /// a robot caught by its token trap is killed at once, so the token dies with it.
    fn pump(&mut self, peer: Peer) -> Result<(), SimulationError> {
        let mut deferred_kills = Vec::new();
        loop {
            if !self.is_running(peer) {
                return Ok(());
            }
            let Some(effect) = self.nodes.get_mut(&peer).and_then(|n| n.poll_effect()) else {
                break;
            };
            match effect {
                Effect::Send { to, message } => {
                    let now = self.now.0;
                    let extra: u64 = self.setup.delays.iter().filter(|w| (w.from_ms..w.until_ms).contains(&now)).map(|w| w.extra_ms).sum();
                    self.schedule(self.setup.message_latency_ms + extra, Scheduled::Deliver { to, from: peer, message });
                }
                Effect::Command(command) => {
                    let Peer::Robot(rank) = peer else {
                        return Err(SimulationError::Setup(format!("the central node of {} sent a body command", self.setup.algorithm)));
                    };
                    match command {
                        BodyCommand::Sense => self.schedule(self.setup.message_latency_ms, Scheduled::BodyDone { rank }),
                        BodyCommand::MoveTo { cell, round } => {
                            let round = self.clock.stamp(round, self.now);
                            let at_ms = self.now.0;
                            self.world.begin_step(rank, cell, round).map_err(|refusal| SimulationError::World { rank, at_ms, refusal })?;
                            self.schedule(self.setup.move_ms, Scheduled::BodyDone { rank });
                        }
                    }
                }
                Effect::Event(event) => {
                    let mut fenced = None;
                    if let (Some(milestone), Peer::Robot(rank)) = (CoverageFamily::milestone(&event), peer) {
                        deferred_kills.extend(self.faults.on_milestone(rank, milestone));
                        fenced = self.faults.fences(rank, milestone).map(|round| (rank, round));
                    }
                    self.record(peer.rank(), trace_event(event));
                    if let Some((rank, round)) = fenced {
                        self.remove(rank, round, true);
                        break;
                    }
                }
                Effect::Trapped => {
                    let Peer::Robot(rank) = peer else { continue };
                    if self.faults.may_kill(rank) {
                        deferred_kills.retain(|(victim, _)| *victim != rank);
                        let round = self.faults.round();
                        self.kill_at(rank, round);
                        break;
                    }
                    if let Some(node) = self.nodes.get_mut(&peer) {
                        node.release_trap(self.now);
                    }
                }
            }
        }
        for (victim, at) in deferred_kills {
            if self.faults.may_kill(victim) {
                self.kill_at(victim, at);
            }
        }
        Ok(())
    }

    /// Moves the step clock's iteration count forward to now and kills whom the fault schedule
    /// names for the iterations begun, each recorded at its own iteration.
    fn advance_clock_rounds(&mut self) {
        let round = self.clock.round_at(self.now);
        for (victim, at) in self.faults.on_clock(round) {
            self.kill_at(victim, at);
        }
    }

    fn kill_at(&mut self, rank: Rank, round: u64) {
        if !self.faults.record_death(rank) {
            return;
        }
        self.remove(rank, round, false);
    }

    /// Takes a robot the fault plan has recorded dead out of the run: its body leaves the world,
    /// the trace records a kill or (`fenced`) an exclusion, and the survivors hear of it after
    /// the failure detector's delay, if the run models one.
    fn remove(&mut self, rank: Rank, round: u64, fenced: bool) {
        let cell = self.world.kill(rank).ok();
        let event = if fenced { HostEvent::Excluded { round, cell } } else { HostEvent::Killed { round, cell } };
        self.record(Some(rank), TraceEvent::Host(event));
        if let Some(delay) = self.setup.peer_down_after_ms {
            let survivors: Vec<Peer> = self.running().collect();
            for to in survivors {
                self.schedule(delay, Scheduled::PeerDown { to, peer: Peer::Robot(rank) });
            }
        }
    }
}

/// A coverage node's event as the trace records it.
fn trace_event(event: NodeEvent) -> TraceEvent {
    match event {
        NodeEvent::Fast(event) => TraceEvent::Fast(event),
        NodeEvent::Coverage(event) => TraceEvent::Coverage(event),
    }
}

#[cfg(test)]
mod tests;
