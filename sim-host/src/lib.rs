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
//! Faults come from [`coord::host::faults::FaultPlan`] (kills and freezes, by iteration, world
//! time or token) and [`coord::host::network::NetworkModel`] (delay, duplication, reordering,
//! loss and cuts in time windows), the rules the live orchestrator shares. A frozen robot
//! neither receives nor fires timers: every input for it waits (in order) until it thaws, its
//! body's step in progress completes in the world as a real body's would, and its reading waits
//! too. A restarted robot (`--restart`) is killed if alive and started again at once as a new
//! incarnation that joins the fleet: its body goes on from where it stopped, whatever its old
//! incarnation's body had under way is dropped, and with a failure detector modelled
//! ([`SimulationSetup::peer_down_after_ms`]) the survivors hear of the old incarnation's death
//! that long after the restart, whatever the new incarnation has said meanwhile: a live
//! supervisor announces the death before it starts the new process, but the notice and the new
//! process's first messages travel by different routes and may arrive in either order. The
//! notice names the incarnation that died. [`search`] is the deterministic fault search built on this host, [`formation_search`]
//! its formation counterpart.
//!
//! This crate is for tests and sweeps; it is not a place for algorithm logic.

pub mod camera;
pub mod checks;
pub mod formation;
pub mod formation_search;
pub mod partition;
pub mod recovery;
pub mod search;

use std::collections::{BTreeMap, BTreeSet};

use coord::coverage::fast::{FastTiming, Incarnation, PreferredDirection};
use coord::coverage::map::CellState;
use coord::coverage::node::{
    planner_node, robot_node, Algorithm, AlgorithmParams, CoverageMessage, CoverageNode, NodeEvent, Peer, PlannerSetup, RobotSetup,
};
use coord::coverage::{BodyCommand, Rank, SenseReading};
use coord::grid::Cell;
use coord::host::faults::TrapAction;
use coord::host::network::{NetworkModel, NetworkWindow, WindowEffect};
use coord::host::{CoverageFamily, Driver, Effect, Family, Input, StepClock};
use coord::time::Millis;
use coord::trace::{HostEvent, TraceEvent, TraceRecord};
use world::{GroundTruth, Terrain, World, WorldError};

pub use coord::host::faults::{FaultPlan, FaultSchedule, Freeze, Kill, KillEvery, Moment, Restart, TimedKill};
pub use coord::host::network::NetworkFaults;
pub use recovery::{exclusion, exclusions, recovery_times, Failure, RecoveryTally};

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
    /// One-way delay of the messages to and from the central node (a planner, a station), when
    /// it differs from `message_latency_ms`: an idealised link such as CAC's
    /// `planner_latency = "zero"` ([`coord::coverage::cac::Params::central_latency_ms`]).
    pub central_latency_ms: Option<u64>,
    /// Duration of one step.
    pub move_ms: u64,
    /// Time a robot holds the token before releasing it.
    pub token_hold_ms: u64,
    /// Who dies when.
    pub faults: FaultSchedule,
    /// Extra delays for messages sent within time windows (a congested or flaky network).
    pub delays: Vec<DelayWindow>,
    /// Network faults (`[faults.network]`): delay, duplication, reordering, loss and cuts.
    pub network: NetworkFaults,
    /// Check after every step of a FAST robot that its map has forgotten no visited cell (the
    /// fault search's invariant; it costs a pass over the map per input, so sweeps leave it off).
    pub watch_knowledge: bool,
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
            central_latency_ms: None,
            move_ms: 5,
            token_hold_ms: 0,
            faults: FaultSchedule::default(),
            delays: Vec::new(),
            network: NetworkFaults::default(),
            watch_knowledge: false,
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
    /// Every event, in order ([`simulate`]; empty from [`simulate_into`], whose sink had them).
    pub trace: Vec<TraceRecord>,
    /// The highest iteration begun.
    pub last_round: u64,
    /// Virtual time at the end.
    pub virtual_ms: u64,
    /// Each network window and what it did.
    pub network: Vec<(NetworkWindow, WindowEffect)>,
    /// With [`SimulationSetup::watch_knowledge`]: every time a robot's map lost a visited cell.
    pub forgotten: Vec<String>,
    /// Free cells a surviving robot could still reach from where it stands that nobody visited
    /// (0 when coverage completed); with robots dead or left out, the cells only they could
    /// reach are not counted.
    pub unvisited_within_reach: usize,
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
    Deliver {
        to: Peer,
        from: Peer,
        /// Boxed: a message is ten times the size of the other events, and the queue's B-tree
        /// moves its values on every pop (10% of a BSA sweep's time was that memmove).
        message: Box<CoverageMessage>,
    },
    PeerDown {
        to: Peer,
        peer: Peer,
        /// The incarnation that died.
        incarnation: Incarnation,
    },
    /// The body of `incarnation` of `rank` finished its command (dropped if the robot was
    /// restarted meanwhile: the new incarnation did not ask for it).
    BodyDone { rank: Rank, incarnation: Incarnation },
    /// A body's reading held back while its robot was frozen.
    Observe { rank: Rank, incarnation: Incarnation, reading: SenseReading },
}

/// Runs a fleet to completion (or a cap) and returns its outcome, the whole trace with it.
pub fn simulate(setup: &SimulationSetup) -> Result<SimulationOutcome, SimulationError> {
    let mut trace = Vec::new();
    let mut outcome = simulate_into(setup, &mut trace)?;
    outcome.trace = trace;
    Ok(outcome)
}

/// Runs a fleet like [`simulate`], handing each trace record to `sink` as it happens instead of
/// keeping it: a long run on a large map need not hold its trace in memory. The outcome's
/// `trace` is empty.
pub fn simulate_into(setup: &SimulationSetup, sink: &mut dyn TraceSink) -> Result<SimulationOutcome, SimulationError> {
    Simulation::new(setup, sink)?.run()
}

/// Where a simulated run's trace records go, in order, as they happen.
pub trait TraceSink {
    /// Takes the next record.
    fn record(&mut self, record: TraceRecord);
}

impl TraceSink for Vec<TraceRecord> {
    fn record(&mut self, record: TraceRecord) {
        self.push(record);
    }
}

/// A coverage node and the host protocol around it.
type Hosted = Driver<CoverageFamily, Box<dyn CoverageNode>>;

struct Simulation<'a> {
    setup: &'a SimulationSetup,
    /// Where the trace goes.
    sink: &'a mut dyn TraceSink,
    now: Millis,
    queue: BTreeMap<(Millis, u64), Scheduled>,
    next_id: u64,
    /// Robots and the central node.
    nodes: BTreeMap<Peer, Hosted>,
    faults: FaultPlan,
    world: World,
    clock: StepClock,
    /// Whether iterations come from the step clock (every algorithm but FAST).
    clock_counted: bool,
    complete_logged: bool,
    /// Frozen robots: until when, and whether the token trap is to be released at the thaw.
    frozen: BTreeMap<Rank, (Millis, bool)>,
    /// The queue keys of the inputs each frozen robot has waiting for its thaw.
    held: BTreeMap<Rank, Vec<(Millis, u64)>>,
    network: NetworkModel,
    /// With `watch_knowledge`: each FAST robot's visited cells at its latest input.
    knowledge: BTreeMap<Rank, BTreeSet<usize>>,
    forgotten: Vec<String>,
    /// Every node's next wake-up ([`Driver::next_wakeup`]) in time order, so the run's loop finds
    /// the earliest without asking every node at every event (with 100 robots that asking was
    /// a fifth of a mission's time). Kept exact by `stale_wakeups`: any node handed out mutably
    /// ([`Simulation::node_mut`]) is looked at again before the next query.
    wakeups: BTreeSet<(Millis, Peer)>,
    /// The entry of each node in `wakeups`.
    wakeup_of: BTreeMap<Peer, Millis>,
    /// Nodes whose wake-up may have changed since `wakeups` was last brought up to date.
    stale_wakeups: BTreeSet<Peer>,
}

impl<'a> Simulation<'a> {
    fn new(setup: &'a SimulationSetup, sink: &'a mut dyn TraceSink) -> Result<Self, SimulationError> {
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
                let mut driver = Driver::new(robot_node(setup.algorithm, &robot_setup(setup, *rank, None)));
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
        let stale_wakeups = nodes.keys().copied().collect();
        Ok(Self {
            setup,
            sink,
            now: Millis(0),
            queue: BTreeMap::new(),
            next_id: 0,
            nodes,
            faults,
            world,
            clock: StepClock::new(setup.move_ms),
            clock_counted: setup.algorithm != Algorithm::Fast,
            complete_logged: false,
            frozen: BTreeMap::new(),
            held: BTreeMap::new(),
            network: NetworkModel::new(&setup.network, setup.seed),
            knowledge: BTreeMap::new(),
            forgotten: Vec::new(),
            wakeups: BTreeSet::new(),
            wakeup_of: BTreeMap::new(),
            stale_wakeups,
        })
    }

    /// A node, to act on: its wake-up is looked at again before the next query.
    fn node_mut(&mut self, peer: Peer) -> Option<&mut Hosted> {
        self.stale_wakeups.insert(peer);
        self.nodes.get_mut(&peer)
    }

    /// The earliest wake-up of a running node that is not frozen: the minimum over those nodes
    /// of [`Driver::next_wakeup`], read from `wakeups` once the stale entries are redone.
    fn next_timer(&mut self) -> Option<Millis> {
        for peer in std::mem::take(&mut self.stale_wakeups) {
            if let Some(at) = self.wakeup_of.remove(&peer) {
                self.wakeups.remove(&(at, peer));
            }
            if let Some(at) = self.nodes.get(&peer).and_then(|node| node.next_wakeup()) {
                self.wakeups.insert((at, peer));
                self.wakeup_of.insert(peer, at);
            }
        }
        self.wakeups.iter().find(|(_, peer)| self.is_running(*peer) && !self.is_frozen(*peer)).map(|(at, _)| *at)
    }

    fn run(mut self) -> Result<SimulationOutcome, SimulationError> {
        // The central node first, so that it is ready when the robots' first reports come.
        let peers: Vec<Peer> = self.nodes.keys().copied().rev().collect();
        for peer in peers {
            let now = self.now;
            if let Some(node) = self.node_mut(peer) {
                node.handle(now, Input::Start(()));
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
            let next_timer = self.next_timer();
            // A thaw, or a fault due at a world time, is a moment of its own.
            let next_thaw = self.frozen.values().map(|(until, _)| *until).min();
            let next_fault = self.faults.next_timed_ms().map(|ms| Millis(ms).max(self.now));
            let next_host = [next_thaw, next_fault].into_iter().flatten().min();
            // With a step clock and a fault schedule, every iteration's start is a moment at which
            // someone may die, whether or not a robot moves then.
            let next_iteration = (self.clock_counted && !self.setup.faults.is_empty() && self.faults.alive().len() > 1)
                .then(|| self.clock.start_of_round_after(self.faults.round()));
            let Some(next) = [next_event, next_timer, next_host].into_iter().flatten().min() else {
                break EndReason::Stalled;
            };
            let next = next_iteration.map_or(next, |at| at.min(next));
            if self.clock_counted
                && next_iteration == Some(next)
                && next_event != Some(next)
                && next_timer != Some(next)
                && next_host != Some(next)
            {
                self.now = self.now.max(next);
                self.advance_clock_rounds()?;
                continue;
            }
            if next.0 > self.setup.max_virtual_ms {
                break EndReason::Timeout;
            }
            self.now = self.now.max(next);
            if self.clock_counted {
                self.advance_clock_rounds()?;
            }
            if next_host == Some(next) {
                self.host_faults()?;
                continue;
            }
            if next_event == Some(next) {
                if let Some((_, event)) = self.queue.pop_first() {
                    self.dispatch(event)?;
                }
            } else {
                let now = self.now;
                let due: Vec<Peer> = self
                    .running()
                    .filter(|p| !self.is_frozen(*p) && self.nodes.get(p).and_then(|n| n.next_wakeup()).is_some_and(|t| t <= now))
                    .collect();
                for peer in due {
                    let now = self.now;
                    if let Some(node) = self.node_mut(peer) {
                        node.wake(now);
                    }
                    self.pump(peer)?;
                }
            }
        };
        let unvisited_within_reach = self.unvisited_within_reach();
        Ok(SimulationOutcome {
            unvisited_within_reach,
            end,
            truth: self.world.ground_truth(),
            trace: Vec::new(),
            last_round: self.faults.round(),
            virtual_ms: self.now.0,
            network: self.network.effects().map(|(w, e)| (w.clone(), *e)).collect(),
            forgotten: self.forgotten,
        })
    }

    /// The nodes still running: live robots and the central node.
    fn running(&self) -> impl Iterator<Item = Peer> + use<'_, 'a> {
        self.nodes.keys().copied().filter(|p| self.is_running(*p))
    }

    fn is_running(&self, peer: Peer) -> bool {
        match peer {
            Peer::Robot(rank) => self.faults.alive().contains(&rank),
            Peer::Central => self.nodes.contains_key(&Peer::Central),
        }
    }

    /// Free cells in the components of the surviving bodies that were never visited.
    fn unvisited_within_reach(&self) -> usize {
        let survivors = self.world.bodies().values().filter(|b| b.alive).map(|b| b.cell);
        self.world.terrain().unvisited_within_reach(survivors, |cell| self.world.is_visited(cell))
    }

    fn is_frozen(&self, peer: Peer) -> bool {
        matches!(peer, Peer::Robot(rank) if self.frozen.contains_key(&rank))
    }

    /// Thaws the robots whose freeze is over (their waiting inputs are already queued for this
    /// moment), then fires the faults due at this world time.
    fn host_faults(&mut self) -> Result<(), SimulationError> {
        let now = self.now;
        let thawed: Vec<(Rank, bool)> =
            self.frozen.iter().filter(|(_, (until, _))| *until <= now).map(|(rank, (_, release))| (*rank, *release)).collect();
        for (rank, release) in thawed {
            self.frozen.remove(&rank);
            self.held.remove(&rank);
            if !self.faults.alive().contains(&rank) {
                continue;
            }
            let round = self.faults.round();
            self.record(Some(rank), TraceEvent::Host(HostEvent::Thawed { round }));
            if let Some(node) = self.node_mut(Peer::Robot(rank)) {
                if release {
                    node.release_trap(now);
                }
                // A hold that ended while frozen ends now.
                node.wake(now);
            }
            self.pump(Peer::Robot(rank))?;
        }
        for (victim, at) in self.faults.on_time(now.0) {
            self.kill_at(victim, at);
        }
        self.start_due_freezes();
        self.start_due_restarts()
    }

    /// Restarts whom the fault plan names now.
    fn start_due_restarts(&mut self) -> Result<(), SimulationError> {
        for rank in self.faults.restarts_due(self.now.0) {
            self.restart(rank)?;
        }
        Ok(())
    }

    /// Kills `rank` if it is alive and starts it again as its next incarnation, which joins
    /// the fleet (see the module doc).
    fn restart(&mut self, rank: Rank) -> Result<(), SimulationError> {
        let round = self.faults.round();
        let ended = self.faults.incarnation(rank);
        let was_alive = self.faults.record_death(rank);
        self.forget_inputs_of_ended_incarnation(rank);
        self.knowledge.remove(&rank);
        let at_ms = self.now.0;
        let cell = self.world.revive(rank).map_err(|refusal| SimulationError::World { rank, at_ms, refusal })?;
        let incarnation = self.faults.record_restart(rank);
        self.record(Some(rank), TraceEvent::Host(HostEvent::Restarted { round, incarnation, cell: Some(cell) }));
        if let (Some(delay), true) = (self.setup.peer_down_after_ms, was_alive) {
            // The supervisor killed the old incarnation; its notice takes the detector's delay
            // like any other, so it may land after the new incarnation's announcement (and a
            // notice of an earlier kill still in flight is left where it is, for the same reason).
            let survivors: Vec<Peer> = self.running().filter(|p| *p != Peer::Robot(rank)).collect();
            for to in survivors {
                self.schedule(delay, Scheduled::PeerDown { to, peer: Peer::Robot(rank), incarnation: ended });
            }
        }
        let mut driver = Driver::new(robot_node(self.setup.algorithm, &self.robot_setup(rank, Some(incarnation))));
        if let Some(round) = self.faults.token_trap(rank) {
            driver.trap_token_from(round);
        }
        driver.handle(self.now, Input::Start(()));
        self.nodes.insert(Peer::Robot(rank), driver);
        self.stale_wakeups.insert(Peer::Robot(rank));
        self.pump(Peer::Robot(rank))
    }

    /// The setup of robot `rank`, a member of the team at set-up (`join` None) or a later
    /// incarnation that joins.
    fn robot_setup(&self, rank: Rank, join: Option<Incarnation>) -> RobotSetup {
        robot_setup(self.setup, rank, join)
    }

    /// Freezes whom the fault plan names now.
    fn start_due_freezes(&mut self) {
        for (rank, duration_ms) in self.faults.freezes_due(self.now.0) {
            self.freeze(rank, duration_ms, false);
        }
    }

    fn freeze(&mut self, rank: Rank, duration_ms: u64, holding_token: bool) {
        let until = self.now.plus(duration_ms);
        let entry = self.frozen.entry(rank).or_insert((until, false));
        entry.0 = entry.0.max(until);
        entry.1 |= holding_token;
        let round = self.faults.round();
        self.record(Some(rank), TraceEvent::Host(HostEvent::Frozen { round, duration_ms, holding_token }));
    }

    /// An input for a frozen robot waits until it thaws (inserted after everything already
    /// waiting, so the order is kept).
    fn hold_for_thaw(&mut self, rank: Rank, event: Scheduled) -> bool {
        let Some((until, _)) = self.frozen.get(&rank).copied() else { return false };
        self.next_id += 1;
        self.queue.insert((until, self.next_id), event);
        self.held.entry(rank).or_default().push((until, self.next_id));
        true
    }

    /// The incarnation of `rank` ends (killed or restarted): what was already its own dies with
    /// it, as with a process: the inputs it was handed while frozen (a stopped process's socket
    /// buffers) and the messages it sent itself (a ring of one passes the token to itself). A
    /// later incarnation must never act on them. Messages others sent stay in flight.
    fn forget_inputs_of_ended_incarnation(&mut self, rank: Rank) {
        self.frozen.remove(&rank);
        for key in self.held.remove(&rank).unwrap_or_default() {
            self.queue.remove(&key);
        }
        let own = Peer::Robot(rank);
        self.queue.retain(|_, event| !matches!(event, Scheduled::Deliver { to, from, .. } if *to == own && *from == own));
    }

    /// With `watch_knowledge`: records a violation if `rank`'s map lost a visited cell.
    fn watch(&mut self, rank: Rank) {
        if !self.setup.watch_knowledge || !self.faults.alive().contains(&rank) {
            return;
        }
        let Some(map) = self.nodes.get(&Peer::Robot(rank)).and_then(|n| n.node().coverage_map()) else { return };
        let visited: BTreeSet<usize> =
            map.cells().iter().enumerate().filter(|(_, state)| **state == CellState::Visited).map(|(i, _)| i).collect();
        let before = self.knowledge.entry(rank).or_default();
        if let Some(lost) = before.difference(&visited).next() {
            let width = usize::from(map.size().width.max(1));
            self.forgotten.push(format!(
                "at {} ms robot {rank} forgot that cell ({}, {}) was visited",
                self.now.0,
                lost / width,
                lost % width
            ));
        }
        *before = visited;
    }

    fn schedule(&mut self, delay_ms: u64, event: Scheduled) {
        self.next_id += 1;
        self.queue.insert((self.now.plus(delay_ms), self.next_id), event);
    }

    fn record(&mut self, rank: Option<Rank>, event: TraceEvent) {
        self.sink.record(TraceRecord { t_ms: self.now.0, rank, event });
    }

    fn dispatch(&mut self, event: Scheduled) -> Result<(), SimulationError> {
        match event {
            Scheduled::Deliver { to, from, message } => {
                if !self.is_running(to) {
                    return Ok(());
                }
                if let Peer::Robot(rank) = to {
                    if self.frozen.contains_key(&rank) {
                        self.hold_for_thaw(rank, Scheduled::Deliver { to, from, message });
                        return Ok(());
                    }
                }
                let now = self.now;
                if let Some(node) = self.node_mut(to) {
                    node.handle(now, Input::Message { from, message: *message });
                }
                self.pump(to)
            }
            Scheduled::PeerDown { to, peer, incarnation } => {
                if !self.is_running(to) {
                    return Ok(());
                }
                if let Peer::Robot(rank) = to {
                    if self.hold_for_thaw(rank, Scheduled::PeerDown { to, peer, incarnation }) {
                        return Ok(());
                    }
                }
                let now = self.now;
                if let Some(node) = self.node_mut(to) {
                    node.handle(now, Input::PeerDown { peer, incarnation: Some(incarnation) });
                }
                self.pump(to)
            }
            Scheduled::BodyDone { rank, incarnation } => {
                if !self.faults.alive().contains(&rank) || incarnation != self.faults.incarnation(rank) {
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
                self.observe(rank, reading)
            }
            Scheduled::Observe { rank, incarnation, reading } => {
                if !self.faults.alive().contains(&rank) || incarnation != self.faults.incarnation(rank) {
                    return Ok(());
                }
                self.observe(rank, reading)
            }
        }
    }

    /// Carries out a node's effects. Kills triggered at the start of an iteration take effect
    /// once the node's effects are out, as on the live host where the kill follows the event;
    /// a robot caught by its token trap is killed at once, so the token dies with it.
    /// Hands a robot its body's reading, or keeps it for the thaw while the robot is frozen.
    fn observe(&mut self, rank: Rank, reading: SenseReading) -> Result<(), SimulationError> {
        if self.frozen.contains_key(&rank) {
            let incarnation = self.faults.incarnation(rank);
            self.hold_for_thaw(rank, Scheduled::Observe { rank, incarnation, reading });
            return Ok(());
        }
        let now = self.now;
        if let Some(node) = self.node_mut(Peer::Robot(rank)) {
            node.handle(now, Input::Observation(reading));
        }
        self.pump(Peer::Robot(rank))
    }

    fn pump(&mut self, peer: Peer) -> Result<(), SimulationError> {
        let mut deferred_kills = Vec::new();
        let mut freezes_may_be_due = false;
        loop {
            if !self.is_running(peer) {
                return Ok(());
            }
            // A frozen robot's later effects wait in its driver until it thaws.
            if self.is_frozen(peer) {
                break;
            }
            let Some(effect) = self.node_mut(peer).and_then(|n| n.poll_effect()) else {
                break;
            };
            match effect {
                Effect::Send { to, message } => {
                    let now = self.now.0;
                    let extra: u64 = self.setup.delays.iter().filter(|w| (w.from_ms..w.until_ms).contains(&now)).map(|w| w.extra_ms).sum();
                    let latency = match self.setup.central_latency_ms {
                        Some(central) if peer == Peer::Central || to == Peer::Central => central,
                        _ => self.setup.message_latency_ms,
                    };
                    let mut copies = self.network.deliveries(self.now, peer, to);
                    let last = copies.pop();
                    for copy in copies {
                        self.schedule(latency + extra + copy, Scheduled::Deliver { to, from: peer, message: Box::new(message.clone()) });
                    }
                    if let Some(copy) = last {
                        self.schedule(latency + extra + copy, Scheduled::Deliver { to, from: peer, message: Box::new(message) });
                    }
                }
                Effect::Command(command) => {
                    let Peer::Robot(rank) = peer else {
                        return Err(SimulationError::Setup(format!("the central node of {} sent a body command", self.setup.algorithm)));
                    };
                    match command {
                        BodyCommand::Sense => {
                            let incarnation = self.faults.incarnation(rank);
                            self.schedule(self.setup.message_latency_ms, Scheduled::BodyDone { rank, incarnation });
                        }
                        BodyCommand::MoveTo { cell, round } => {
                            let round = self.clock.stamp(round, self.now);
                            let at_ms = self.now.0;
                            self.world.begin_step(rank, cell, round).map_err(|refusal| SimulationError::World { rank, at_ms, refusal })?;
                            let incarnation = self.faults.incarnation(rank);
                            self.schedule(self.setup.move_ms, Scheduled::BodyDone { rank, incarnation });
                        }
                    }
                }
                Effect::Event(event) => {
                    let mut fenced = None;
                    if let (Some(milestone), Peer::Robot(rank)) = (CoverageFamily::milestone(&event), peer) {
                        deferred_kills.extend(self.faults.on_milestone(rank, milestone));
                        freezes_may_be_due = true;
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
                    match self.faults.on_trapped(rank) {
                        TrapAction::Kill => {
                            deferred_kills.retain(|(victim, _)| *victim != rank);
                            let round = self.faults.round();
                            self.kill_at(rank, round);
                            break;
                        }
                        TrapAction::Freeze(duration_ms) => {
                            self.freeze(rank, duration_ms, true);
                            break;
                        }
                        TrapAction::Release => {
                            let now = self.now;
                            if let Some(node) = self.node_mut(peer) {
                                node.release_trap(now);
                            }
                        }
                    }
                }
            }
        }
        for (victim, at) in deferred_kills {
            if self.faults.may_kill(victim) {
                self.kill_at(victim, at);
            }
        }
        if freezes_may_be_due {
            self.start_due_freezes();
            self.start_due_restarts()?;
        }
        if let Peer::Robot(rank) = peer {
            self.watch(rank);
        }
        Ok(())
    }

    /// Moves the step clock's iteration count forward to now and kills whom the fault schedule
    /// names for the iterations begun, each recorded at its own iteration.
    fn advance_clock_rounds(&mut self) -> Result<(), SimulationError> {
        let round = self.clock.round_at(self.now);
        for (victim, at) in self.faults.on_clock(round) {
            self.kill_at(victim, at);
        }
        self.start_due_freezes();
        self.start_due_restarts()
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
        self.forget_inputs_of_ended_incarnation(rank);
        self.knowledge.remove(&rank);
        let cell = self.world.kill(rank).ok();
        let event = if fenced { HostEvent::Excluded { round, cell } } else { HostEvent::Killed { round, cell } };
        self.record(Some(rank), TraceEvent::Host(event));
        if let Some(delay) = self.setup.peer_down_after_ms {
            let incarnation = self.faults.incarnation(rank);
            let survivors: Vec<Peer> = self.running().collect();
            for to in survivors {
                self.schedule(delay, Scheduled::PeerDown { to, peer: Peer::Robot(rank), incarnation });
            }
        }
    }
}

/// The setup of robot `rank` in `setup`'s fleet: a member of the team at set-up (`join` None) or
/// a later incarnation that joins.
fn robot_setup(setup: &SimulationSetup, rank: Rank, join: Option<Incarnation>) -> RobotSetup {
    RobotSetup {
        rank,
        team: (0..setup.starts.len()).map(|i| Rank(i as u16)).collect(),
        size: setup.terrain.size(),
        preferred_direction: setup.preferred_direction,
        fast_timing: setup.timing,
        seed: setup.seed,
        params: setup.params.clone(),
        token_hold_ms: setup.token_hold_ms,
        join,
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
