//! The deterministic fault search, in the spirit of TigerBeetle's VOPR and FoundationDB's
//! simulation testing: from a seed, a random small world, team and fault schedule, run on the
//! simulated host within a bounded budget, and the invariants checked on its trace.
//!
//! Everything here is a function of the seed ([`SearchCase::generate`]), so a violation is
//! replayed by its seed alone, or (outside this crate) by `orchestrator simulate` with the case
//! written out as a config and a map. The generator draws:
//! - a map of 8x8 to 24x24 cells: open, rooms (walls with doorways) or random obstacles;
//! - 2 to 8 robots on distinct free cells, FAST (the algorithm with a fault protocol, thesis 5.7);
//! - pacing (step 5-20 ms, message latency 1-3 ms, a token hold of 0-3 ms) and a scheduling
//!   allowance of 0-200 ms, from which τ1 and τ2 follow by eqs. 5.4-5.5 as in every run;
//! - up to five faults: kills at an iteration, at a world time, while holding the token, of the
//!   monitor (rank 0), of several robots in the same iteration; freezes short (below τ2: nothing
//!   may change) and long (past τ1 + τ2: the robot is left out for good, thesis 5.7 with the
//!   "left out means out" rule of docs/algorithms.md), at an iteration, a time or holding the
//!   token; network windows of extra delay, duplication and reordering;
//! - up to two restarts (a robot killed and started again as a new incarnation that joins, the
//!   monitor among them), at an iteration or a world time, drawn from a second generator of the
//!   seed so the rest of a case is what it was before restarts existed
//!   ([`SearchCase::generate_base`], which the fixed seeds below were found with).
//!
//! - up to two windows of message loss (1-20%) or of a link cut between two robots, drawn from a
//!   third generator of the seed ([`SearchCase::generate_with_loss`]; half of the cases have
//!   none and are what [`SearchCase::generate_with_restarts`] drew);
//! - for half of the cases, from a fourth generator, a supervisor: every survivor hears of a
//!   kill or a restart by a death notice naming the incarnation that died, 0 to 4 message
//!   latencies after it, as a live fleet's orchestrator reports the processes it reaps
//!   ([`SearchCase::generate`]). The notice of a restarted robot's old process may then arrive
//!   after its new incarnation's announcement, an order only the live host produced before.
//!
//! FAST assumes reliable delivery (5.4) and has no retransmission: a lost token or beacon answer
//! is read as a death and a live robot is left out for good, and lost or cut messages can split
//! the fleet into groups that each form a ring and cover apart (there is no quorum: a lone
//! survivor must carry on, so a partition cannot be told from deaths) until one hears of the
//! other's newer configuration and stops. That is the documented design, so under loss and cuts
//! the exclusion and one-token invariants are checked within each configuration (its number and
//! its monitor), which is what FAST still guarantees; every other invariant is checked as is.
//!
//! [`SearchCase::generate_for`] runs a seed's case by another coverage algorithm (Yamauchi,
//! Burgard, Puig, CAC and the BSA family): the same map, team, pacing and faults, less restarts
//! (only FAST has a join rule) and with token faults made plain (there is no token). For those
//! the invariants that apply are coverage by the survivors, termination and the world's
//! refusals; exclusive targets, the one token and the knowledge watch are FAST's.
//!
//! Invariants ([`check_outcome`]): no two robots hold the same target at once (under loss or
//! cuts: no two of one configuration); at most one token acted on per sequence number within a
//! configuration (the sequence numbers accepted in a configuration strictly increase); every
//! reachable free cell visited while at least one robot lives (precisely: every free cell a
//! survivor can reach from where it ends; a pocket reachable only from where a dead robot stood
//! is beyond anyone); no robot's map forgets a visited cell; the run ends within its budget.

use std::collections::{BTreeMap, BTreeSet};

use coord::coverage::fast::{FastEvent, FastTiming, PreferredDirection, TimingBasis, TimingComponents};
use coord::coverage::node::{Algorithm, AlgorithmParams};
use coord::coverage::Rank;
use coord::grid::Cell;
use coord::host::network::{NetworkFaults, NetworkWindow};
use coord::trace::{HostEvent, TraceEvent, TraceRecord};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use world::Terrain;

use crate::checks::{check_mutual_exclusion_within, ExclusionScope};
use crate::{
    simulate, EndReason, FaultSchedule, Freeze, Kill, KillEvery, Moment, Restart, SimulationError, SimulationOutcome, SimulationSetup,
    TimedKill,
};

/// The shape of a generated map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapKind {
    /// No obstacle.
    Open,
    /// Walls across the map with doorways.
    Rooms,
    /// Random obstacle cells.
    Obstacles,
}

/// One generated run: everything [`SearchCase::setup`] needs, and what a replay config names.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchCase {
    /// The seed it was generated from (also the run's seed).
    pub seed: u64,
    /// The map's shape.
    pub map_kind: MapKind,
    /// The map, `.` free and `@` blocked.
    pub rows: Vec<String>,
    /// Start cells by rank.
    pub starts: Vec<Cell>,
    /// The algorithm.
    pub algorithm: Algorithm,
    /// Duration of a step.
    pub move_ms: u64,
    /// One-way message latency.
    pub message_latency_ms: u64,
    /// Critical-section hold.
    pub token_hold_ms: u64,
    /// The scheduling allowance added to τ1 and τ2.
    pub slack_ms: u64,
    /// Kills and freezes.
    pub faults: FaultSchedule,
    /// Network windows.
    pub network: NetworkFaults,
    /// The iteration budget.
    pub max_iterations: u64,
    /// The virtual-time budget.
    pub max_virtual_ms: u64,
    /// The supervisor's death-notice delay (`None`: no supervisor, the thesis's setting).
    pub death_notice_ms: Option<u64>,
}

/// A broken invariant.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Violation {
    /// Which invariant: `mutual_exclusion`, `one_token`, `coverage`, `forgotten`,
    /// `termination` or `world_refused`.
    pub invariant: &'static str,
    /// What happened, with the virtual time.
    pub detail: String,
}

/// A run of the search.
#[derive(Debug, Clone)]
pub struct CaseResult {
    /// The case.
    pub case: SearchCase,
    /// How it ended (`None`: the world refused a command).
    pub end: Option<EndReason>,
    /// Faults applied, by kind (`kill`, `freeze`, `excluded`, and per network window kind).
    pub faults: BTreeMap<&'static str, u64>,
    /// The invariants it broke.
    pub violations: Vec<Violation>,
}

impl SearchCase {
    /// The case of `seed`: [`SearchCase::generate_with_loss`] and, for half of the cases, from
    /// a fourth generator of the seed, a supervisor whose death notices reach the survivors 0 to
    /// 4 message latencies after a kill or a restart (the other half are exactly the case of
    /// [`SearchCase::generate_with_loss`]).
    pub fn generate(seed: u64) -> SearchCase {
        let mut case = SearchCase::generate_with_loss(seed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5E9E_4A1D_0DEA_7D00);
        if rng.random_bool(0.5) {
            case.death_notice_ms = Some(rng.random_range(0..=4 * case.message_latency_ms));
        }
        case
    }

    /// The case of `seed` as the search drew it before the supervisor's notices were searched:
    /// [`SearchCase::generate_with_restarts`] and, from a third generator of the seed, up to two windows of message loss or link cuts (half of the cases have none,
    /// and are exactly the case of [`SearchCase::generate_with_restarts`]).
    ///
    /// A loss window loses each message sent in it with a probability of 1-20%; a cut window
    /// drops every message between two robots, both ways, for up to the span of a fault-free
    /// run (a cut that outlasts the mission is a lasting partition). Both fall inside the run.
    pub fn generate_with_loss(seed: u64) -> SearchCase {
        let mut case = SearchCase::generate_with_restarts(seed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1055_C075_0F7E_4B1D);
        let team = case.starts.len() as u16;
        let (_, span_ms) = case.fault_span();
        let span_ms = span_ms.max(2);
        for _ in 0..[0, 0, 1, 2][rng.random_range(0..4)] {
            let from_ms = rng.random_range(1..=span_ms);
            let until_ms = from_ms + rng.random_range(1..=span_ms);
            let window = if team >= 2 && rng.random_bool(0.5) {
                let a = rng.random_range(0..team);
                let b = (a + rng.random_range(1..team)) % team;
                NetworkWindow { from_ms, until_ms, cut: vec![[a, b]], ..NetworkWindow::default() }
            } else {
                NetworkWindow { from_ms, until_ms, loss: rng.random_range(0.01..0.2), ..NetworkWindow::default() }
            };
            case.network.windows.push(window);
        }
        case
    }

    /// The case of `seed` run by `algorithm`: for FAST exactly [`SearchCase::generate`], so a
    /// FAST seed's case is the same whatever else is searched; for every other coverage
    /// algorithm the same map, team, pacing and faults, less what its host cannot apply to it:
    /// a restart is dropped (the thesis and this project give a join rule to FAST only; no other
    /// algorithm takes a new incarnation of a rank in), and a kill or freeze "while holding the
    /// token" becomes the same fault at its iteration (there is no token). Kills at an
    /// iteration (the world's step clock counts them) or a world time, `kill-every`, freezes and
    /// every network window apply as for FAST; the planner or station of Puig, CAC and BSA-CMI
    /// is never a victim (the fault plan names robots only).
    pub fn generate_for(seed: u64, algorithm: Algorithm) -> SearchCase {
        let mut case = SearchCase::generate(seed);
        if algorithm == Algorithm::Fast {
            return case;
        }
        case.algorithm = algorithm;
        case.faults.restarts.clear();
        for kill in &mut case.faults.kills {
            kill.while_holding_token = false;
        }
        for freeze in &mut case.faults.freezes {
            freeze.while_holding_token = false;
        }
        case
    }

    /// The case of `seed` as the search drew it before loss and cuts were searched:
    /// [`SearchCase::generate_base`] and up to two restarts.
    pub fn generate_with_restarts(seed: u64) -> SearchCase {
        let mut case = SearchCase::generate_base(seed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x2E57_A27E_D0B0_7500);
        let team = case.starts.len() as u16;
        let (iterations, span_ms) = case.fault_span();
        for _ in 0..[0, 0, 1, 2][rng.random_range(0..4)] {
            let rank = if rng.random_bool(0.3) { Rank(0) } else { Rank(rng.random_range(0..team)) };
            let at = if rng.random_bool(0.5) {
                Moment::Iteration(rng.random_range(1..=iterations))
            } else {
                Moment::WorldMs(rng.random_range(1..=span_ms.max(2)))
            };
            case.faults.restarts.push(Restart { rank, at });
        }
        case
    }

    /// The iterations and the virtual time a fault-free run of this case needs, roughly, so
    /// that faults fall inside the run.
    fn fault_span(&self) -> (u64, u64) {
        let free = self.rows.iter().map(|row| row.chars().filter(|c| *c == '.').count()).sum::<usize>();
        let team = self.starts.len().max(1);
        let iterations = (free / team).max(4) as u64 + 4;
        let lap_ms = team as u64 * (self.message_latency_ms + self.token_hold_ms) + self.move_ms;
        (iterations, iterations * lap_ms)
    }

    /// The case of `seed` as the search drew it before restarts existed: map, team, pacing,
    /// kills, freezes and network windows.
    pub fn generate_base(seed: u64) -> SearchCase {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EA5_C4F0_0D15_EA5E);
        let height = rng.random_range(8..=24usize);
        let width = rng.random_range(8..=24usize);
        let map_kind = match rng.random_range(0..3) {
            0 => MapKind::Open,
            1 => MapKind::Rooms,
            _ => MapKind::Obstacles,
        };
        let rows = draw_map(&mut rng, map_kind, height, width);
        let free: Vec<Cell> = rows
            .iter()
            .enumerate()
            .flat_map(|(r, row)| row.chars().enumerate().filter(|(_, c)| *c == '.').map(move |(c, _)| Cell::new(r as u16, c as u16)))
            .collect();
        let team = rng.random_range(2..=8usize).min(free.len());
        let mut starts = Vec::with_capacity(team);
        while starts.len() < team {
            let cell = free[rng.random_range(0..free.len())];
            if !starts.contains(&cell) {
                starts.push(cell);
            }
        }
        let move_ms = [5, 10, 20][rng.random_range(0..3)];
        let message_latency_ms = rng.random_range(1..=3);
        let token_hold_ms = rng.random_range(0..=3);
        let slack_ms = [0, 20, 50, 200][rng.random_range(0..4)];
        let mut case = SearchCase {
            seed,
            map_kind,
            rows,
            starts,
            algorithm: Algorithm::Fast,
            move_ms,
            message_latency_ms,
            token_hold_ms,
            slack_ms,
            faults: FaultSchedule::default(),
            network: NetworkFaults::default(),
            max_iterations: 40 * free.len() as u64 + 200,
            max_virtual_ms: 600_000,
            death_notice_ms: None,
        };
        let timing = case.timing();
        // Iterations and time a fault-free run needs, roughly, so faults fall inside the run.
        let iterations = (free.len() / team).max(4) as u64 + 4;
        let lap_ms = team as u64 * (message_latency_ms + token_hold_ms) + move_ms;
        let span_ms = iterations * lap_ms;
        let (mut faults, mut network) = (FaultSchedule::default(), NetworkFaults::default());
        let mut trapped = BTreeSet::new();
        for _ in 0..rng.random_range(0..=5) {
            let rank = Rank(rng.random_range(0..team as u16));
            let at_iteration = rng.random_range(1..=iterations);
            let at_ms = rng.random_range(1..=span_ms.max(2));
            let short_ms = rng.random_range(1..=(timing.beacon_timeout_ms / 2).max(1));
            let long_ms = timing.token_timeout_ms + timing.beacon_timeout_ms * rng.random_range(2..=4);
            match rng.random_range(0..12) {
                0 | 1 => faults.kills.push(Kill { rank, at_iteration, while_holding_token: false }),
                2 if trapped.insert(rank) => faults.kills.push(Kill { rank, at_iteration, while_holding_token: true }),
                3 => faults.kills.push(Kill { rank: Rank(0), at_iteration, while_holding_token: false }),
                4 => {
                    let other = Rank((rank.0 + 1) % team as u16);
                    faults.kills.push(Kill { rank, at_iteration, while_holding_token: false });
                    faults.kills.push(Kill { rank: other, at_iteration, while_holding_token: false });
                }
                5 => faults.timed_kills.push(TimedKill { rank, at_ms }),
                6 => faults.freezes.push(Freeze {
                    rank,
                    at: Moment::Iteration(at_iteration),
                    while_holding_token: false,
                    duration_ms: short_ms,
                }),
                7 => faults.freezes.push(Freeze { rank, at: Moment::WorldMs(at_ms), while_holding_token: false, duration_ms: long_ms }),
                8 if trapped.insert(rank) => {
                    let duration_ms = if rng.random_bool(0.5) { short_ms } else { long_ms };
                    faults.freezes.push(Freeze { rank, at: Moment::Iteration(at_iteration), while_holding_token: true, duration_ms });
                }
                9 => network.windows.push(NetworkWindow {
                    from_ms: at_ms,
                    until_ms: at_ms + rng.random_range(1..=span_ms.max(2)),
                    delay_ms: rng.random_range(1..=2 * timing.beacon_timeout_ms.max(1)),
                    ..NetworkWindow::default()
                }),
                10 => network.windows.push(NetworkWindow {
                    from_ms: at_ms,
                    until_ms: at_ms + rng.random_range(1..=span_ms.max(2)),
                    duplicate: rng.random_range(0.05..0.5),
                    ..NetworkWindow::default()
                }),
                11 => network.windows.push(NetworkWindow {
                    from_ms: at_ms,
                    until_ms: at_ms + rng.random_range(1..=span_ms.max(2)),
                    reorder_ms: rng.random_range(1..=4 * message_latency_ms),
                    ..NetworkWindow::default()
                }),
                _ => faults.every = Some(KillEvery { iterations: (iterations / 3).max(2), seed }),
            }
        }
        case.faults = faults;
        case.network = network;
        case
    }

    /// τ1 and τ2 as a run of this case's pacing computes them (eqs. 5.4-5.5, the hop being the
    /// message latency): the same rule `orchestrator simulate` applies to its `[timing]`.
    pub fn timing(&self) -> FastTiming {
        TimingBasis {
            team_size: self.starts.len() as u16,
            move_ms: self.move_ms as f64,
            hold_ms: self.token_hold_ms as f64,
            slack_ms: self.slack_ms as f64,
            given: TimingComponents::default(),
            floors: FastTiming { token_timeout_ms: 0, beacon_timeout_ms: 0 },
        }
        .timing(self.message_latency_ms as f64)
    }

    /// The map as terrain (an error only if the rows were edited into an invalid map).
    pub fn terrain(&self) -> Result<Terrain, SimulationError> {
        let rows: Vec<&str> = self.rows.iter().map(String::as_str).collect();
        Terrain::from_rows(&format!("search-{}", self.seed), &rows).map_err(|e| SimulationError::Setup(e.to_string()))
    }

    /// The simulated run of this case.
    pub fn setup(&self) -> Result<SimulationSetup, SimulationError> {
        Ok(SimulationSetup {
            algorithm: self.algorithm,
            params: AlgorithmParams::default(),
            seed: self.seed,
            terrain: self.terrain()?,
            starts: self.starts.clone(),
            preferred_direction: PreferredDirection::North,
            timing: self.timing(),
            message_latency_ms: self.message_latency_ms,
            central_latency_ms: None,
            move_ms: self.move_ms,
            token_hold_ms: self.token_hold_ms,
            faults: self.faults.clone(),
            delays: Vec::new(),
            network: self.network.clone(),
            watch_knowledge: true,
            peer_down_after_ms: self.death_notice_ms,
            max_iterations: self.max_iterations,
            max_virtual_ms: self.max_virtual_ms,
        })
    }
}

/// A map of `kind`, `height` x `width`, drawn from `rng` (`.` free, `@` blocked): open; rooms
/// (one wall each way, with doorways on both halves of each, so every room is reachable); or
/// 5-25% random obstacles (which can wall off pockets). The search's maps, and the live soak's.
pub fn draw_map(rng: &mut ChaCha8Rng, kind: MapKind, height: usize, width: usize) -> Vec<String> {
    let mut grid = vec![vec!['.'; width]; height];
    match kind {
        MapKind::Open => {}
        MapKind::Rooms => {
            // One wall across each way, each with one or two doorways.
            let col = rng.random_range(2..width - 2);
            let row = rng.random_range(2..height - 2);
            for line in grid.iter_mut() {
                line[col] = '@';
            }
            for cell in grid[row].iter_mut() {
                *cell = '@';
            }
            for _ in 0..rng.random_range(1..=2) {
                let r = rng.random_range(0..height);
                grid[r][col] = '.';
                let c = rng.random_range(0..width);
                grid[row][c] = '.';
            }
            // Doorways on both halves of each wall, so every room is reachable.
            grid[rng.random_range(0..row)][col] = '.';
            grid[rng.random_range(row + 1..height)][col] = '.';
            grid[row][rng.random_range(0..col)] = '.';
            grid[row][rng.random_range(col + 1..width)] = '.';
        }
        MapKind::Obstacles => {
            let density = rng.random_range(0.05..0.25);
            for line in grid.iter_mut() {
                for cell in line.iter_mut() {
                    if rng.random_bool(density) {
                        *cell = '@';
                    }
                }
            }
        }
    }
    grid.into_iter().map(|line| line.into_iter().collect()).collect()
}

/// Runs `case` and checks every invariant.
pub fn run_case(case: &SearchCase) -> CaseResult {
    match case.setup().and_then(|setup| simulate(&setup).map(|outcome| (setup, outcome))) {
        Ok((setup, outcome)) => {
            let violations = check_outcome(setup.starts.len(), &outcome);
            CaseResult { case: case.clone(), end: Some(outcome.end), faults: faults_applied(&outcome), violations }
        }
        Err(error) => CaseResult {
            case: case.clone(),
            end: None,
            faults: BTreeMap::new(),
            violations: vec![Violation { invariant: "world_refused", detail: error.to_string() }],
        },
    }
}

/// The faults a run actually applied, by kind.
pub fn faults_applied(outcome: &SimulationOutcome) -> BTreeMap<&'static str, u64> {
    let mut counts = BTreeMap::new();
    for record in &outcome.trace {
        let kind = match &record.event {
            TraceEvent::Host(HostEvent::Killed { .. }) => "kill",
            TraceEvent::Host(HostEvent::Frozen { holding_token: true, .. }) => "freeze_holding_token",
            TraceEvent::Host(HostEvent::Frozen { .. }) => "freeze",
            TraceEvent::Host(HostEvent::Excluded { .. }) => "excluded",
            TraceEvent::Host(HostEvent::Restarted { .. }) => "restart",
            _ => continue,
        };
        *counts.entry(kind).or_insert(0) += 1;
    }
    for (_, effect) in &outcome.network {
        for (kind, n) in [
            ("delayed_messages", effect.delayed),
            ("duplicated_messages", effect.duplicated),
            ("reordered_messages", effect.reordered),
            ("lost_messages", effect.lost),
            ("cut_messages", effect.cut),
        ] {
            if n > 0 {
                *counts.entry(kind).or_insert(0) += n;
            }
        }
    }
    counts
}

/// Every invariant of the search, checked on a finished run of a team of `team`.
pub fn check_outcome(team: usize, outcome: &SimulationOutcome) -> Vec<Violation> {
    let mut violations = Vec::new();
    // Lost or cut messages can partition the fleet, whose sides FAST lets cover apart (no
    // quorum): exclusion and the one token then hold within each configuration.
    let partitioning = outcome.network.iter().any(|(window, _)| window.loss > 0.0 || !window.cut.is_empty());
    let scope = if partitioning { ExclusionScope::SameConfiguration } else { ExclusionScope::SharedRing };
    let exclusion = check_mutual_exclusion_within(&outcome.trace, scope);
    if let Err(detail) = exclusion {
        violations.push(Violation { invariant: "mutual_exclusion", detail });
    }
    if let Err(detail) = check_one_token_within(&outcome.trace, partitioning) {
        violations.push(Violation { invariant: "one_token", detail });
    }
    for detail in outcome.forgotten.iter().take(1) {
        violations.push(Violation { invariant: "forgotten", detail: detail.clone() });
    }
    let gone = crate::checks::gone_at_end(&outcome.trace);
    let survivors = team.saturating_sub(gone.len());
    match outcome.end {
        EndReason::Completed => {}
        // Every robot gone (the last one left out by a configuration whose members then died):
        // nobody is left to cover, which is not the protocol's to prevent.
        _ if survivors == 0 => {}
        // The fleet stopped with every cell a survivor can reach visited: what is left could only
        // be reached by robots that died (a walled-in pocket of the map).
        EndReason::Stalled if outcome.unvisited_within_reach == 0 => {}
        EndReason::Stalled => violations.push(Violation {
            invariant: "coverage",
            detail: format!(
                "stalled at {} ms with {} cells unvisited that {survivors} surviving robots could reach",
                outcome.virtual_ms, outcome.unvisited_within_reach
            ),
        }),
        EndReason::MaxIterations | EndReason::Timeout => violations.push(Violation {
            invariant: "termination",
            detail: format!(
                "{:?} at {} ms (iteration {}) with {} cells unvisited and {survivors} robots alive",
                outcome.end,
                outcome.virtual_ms,
                outcome.last_round,
                outcome.truth.cells_unvisited()
            ),
        }),
    }
    violations
}

/// At most one token acted on per sequence number within a ring configuration: in every
/// configuration, the sequence numbers of the tokens accepted strictly increase in the order they
/// were accepted, so no token was accepted twice and no second token circulated beside the first.
/// Robots dead, excluded or left out of a newer ring no longer count (as in
/// [`check_mutual_exclusion`]).
///
/// A configuration is its number, and, if the monitor that formed it was a restarted robot, that
/// monitor and its incarnation: a robot restarted with nobody left who remembers the fleet's
/// configurations (a lone survivor, restarted) numbers its own from the start again, and its old
/// incarnation's configurations died with it. Without restarts a configuration is its number
/// alone.
pub fn check_one_token(trace: &[TraceRecord]) -> Result<(), String> {
    check_one_token_within(trace, false)
}

/// [`check_one_token`], with `by_monitor` a configuration being its number and its monitor
/// always: under loss and cuts the sides of a partition each form rings, and two formed apart
/// with the same number are different configurations (ordered by monitor rank when they meet,
/// docs/algorithms.md FAST item 7), each with its own token.
pub fn check_one_token_within(trace: &[TraceRecord], by_monitor: bool) -> Result<(), String> {
    type Configuration = (u64, Option<(Rank, u32)>);
    let mut last: BTreeMap<Configuration, (u64, Rank)> = BTreeMap::new();
    let mut out: BTreeSet<Rank> = BTreeSet::new();
    // Restarts per rank, and the configuration each robot adopted last: (number, the monitor's
    // restarts when it formed it).
    let mut restarts: BTreeMap<Rank, u32> = BTreeMap::new();
    let mut adopted: BTreeMap<Rank, Configuration> = BTreeMap::new();
    for record in trace {
        match (&record.event, record.rank) {
            (TraceEvent::Host(HostEvent::Killed { .. } | HostEvent::Excluded { .. }), Some(rank)) => {
                out.insert(rank);
            }
            (TraceEvent::Host(HostEvent::Restarted { .. }), Some(rank)) => {
                out.remove(&rank);
                adopted.remove(&rank);
                *restarts.entry(rank).or_default() += 1;
            }
            // Left out, a robot no longer counts; unless partitions are searched, where the side
            // left out goes on in its own configurations, which are checked on their own.
            (TraceEvent::Fast(FastEvent::RingFormed { removed, .. }), _) if !by_monitor => out.extend(removed.iter().copied()),
            (TraceEvent::Fast(FastEvent::RingAdopted { epoch, monitor, .. }), Some(rank)) => {
                let restarted_monitor = match restarts.get(monitor) {
                    Some(n) => Some((*monitor, *n)),
                    None => by_monitor.then_some((*monitor, 0)),
                };
                adopted.insert(rank, (*epoch, restarted_monitor));
            }
            (TraceEvent::Fast(FastEvent::TokenAccepted { seq, epoch, .. }), Some(rank)) if !out.contains(&rank) => {
                let configuration = adopted.get(&rank).copied().filter(|(number, _)| number == epoch).unwrap_or((*epoch, None));
                if let Some((previous, by)) = last.get(&configuration) {
                    if seq <= previous {
                        return Err(format!(
                            "at {} ms robot {rank} accepted token {seq} of configuration {epoch} after robot {by} accepted token {previous}",
                            record.t_ms
                        ));
                    }
                }
                last.insert(configuration, (*seq, rank));
            }
            _ => {}
        }
    }
    Ok(())
}

/// What a search found.
#[derive(Debug, Clone, Default)]
pub struct SearchSummary {
    /// Runs made.
    pub runs: u64,
    /// Faults applied, by kind, over every run.
    pub faults: BTreeMap<&'static str, u64>,
    /// Runs that broke an invariant.
    pub failures: Vec<CaseResult>,
}

impl SearchSummary {
    /// Adds one run's result.
    pub fn add(&mut self, result: CaseResult) {
        self.runs += 1;
        for (kind, n) in &result.faults {
            *self.faults.entry(kind).or_insert(0) += n;
        }
        if !result.violations.is_empty() {
            self.failures.push(result);
        }
    }
}

/// Runs the FAST cases of seeds `first .. first + runs`, one after another (a CI-sized search).
pub fn search(first: u64, runs: u64) -> SearchSummary {
    search_algorithms(first, runs, &[Algorithm::Fast])
}

/// Runs the cases of seeds `first .. first + seeds` with each of `algorithms`
/// ([`SearchCase::generate_for`]), one after another.
pub fn search_algorithms(first: u64, seeds: u64, algorithms: &[Algorithm]) -> SearchSummary {
    let mut summary = SearchSummary::default();
    for seed in first..first.saturating_add(seeds) {
        for algorithm in algorithms {
            summary.add(run_case(&SearchCase::generate_for(seed, *algorithm)));
        }
    }
    summary
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_case_is_a_function_of_its_seed() {
        assert_eq!(SearchCase::generate(11), SearchCase::generate(11));
        assert_ne!(SearchCase::generate(11), SearchCase::generate(12));
        let case = SearchCase::generate(11);
        assert!((2..=8).contains(&case.starts.len()));
        assert!((8..=24).contains(&case.rows.len()));
    }

    #[test]
    fn the_one_token_check_catches_a_second_token_in_a_configuration() {
        let accepted = |t_ms, rank, seq, epoch| TraceRecord {
            t_ms,
            rank: Some(Rank(rank)),
            event: TraceEvent::Fast(FastEvent::TokenAccepted { seq, round: 1, epoch, from: Rank(0) }),
        };
        assert!(check_one_token(&[accepted(1, 0, 1, 0), accepted(2, 1, 2, 0), accepted(3, 0, 2, 1)]).is_ok());
        let error = check_one_token(&[accepted(1, 0, 1, 0), accepted(2, 1, 2, 0), accepted(3, 2, 2, 0)]).unwrap_err();
        assert!(error.contains("token 2 of configuration 0"), "{error}");
    }

    #[test]
    fn under_partitions_exclusion_is_checked_within_each_configuration() {
        let record = |t_ms, rank, event| TraceRecord { t_ms, rank: Some(Rank(rank)), event: TraceEvent::Fast(event) };
        let adopted_of = |t_ms, rank, epoch, monitor, incarnation| {
            record(
                t_ms,
                rank,
                FastEvent::RingAdopted {
                    epoch,
                    monitor: Rank(monitor),
                    monitor_incarnation: coord::coverage::fast::Incarnation(incarnation),
                    cleared_flags: 0,
                },
            )
        };
        let adopted = |t_ms, rank, epoch, monitor| adopted_of(t_ms, rank, epoch, monitor, 0);
        let selected = |t_ms, rank, seq| record(t_ms, rank, FastEvent::TargetSelected { cell: Some(Cell::new(2, 3)), seq });
        // Two sides of a partition, each in its own configuration 1, take the same cell: allowed.
        let apart = [adopted(1, 0, 1, 0), adopted(1, 1, 1, 1), selected(2, 0, 5), selected(3, 1, 5)];
        assert!(check_mutual_exclusion_within(&apart, ExclusionScope::SameConfiguration).is_ok());
        assert!(crate::checks::check_mutual_exclusion(&apart).is_err(), "the global check sees both");
        // Two robots of one configuration: a violation.
        let together = [adopted(1, 0, 1, 0), adopted(1, 1, 1, 0), selected(2, 0, 5), selected(3, 1, 6)];
        let error = check_mutual_exclusion_within(&together, ExclusionScope::SameConfiguration).unwrap_err();
        assert!(error.contains("same configuration (1 of monitor 0, incarnation 0)"), "{error}");
        // A restarted monitor's configuration 1 is not its old incarnation's configuration 1.
        let restarted_monitor = [adopted(1, 1, 1, 0), adopted_of(1, 0, 1, 0, 1), selected(2, 0, 5), selected(3, 1, 5)];
        assert!(check_mutual_exclusion_within(&restarted_monitor, ExclusionScope::SameConfiguration).is_ok());
        // One token per configuration, the monitor being part of it.
        let accepted = |t_ms, rank, seq, epoch| record(t_ms, rank, FastEvent::TokenAccepted { seq, round: 1, epoch, from: Rank(0) });
        let two_rings = [adopted(1, 0, 1, 0), adopted(1, 1, 1, 1), accepted(2, 0, 7, 1), accepted(3, 1, 7, 1)];
        assert!(check_one_token_within(&two_rings, true).is_ok());
        assert!(check_one_token_within(&two_rings, false).is_err());
    }

    /// The CI-sized search: fixed seeds, a few seconds; every seed it ever failed on is also a
    /// regression test below.
    #[test]
    fn a_ci_sized_search_finds_no_violation() {
        let summary = search(1, 60);
        let report: Vec<String> = summary.failures.iter().map(|f| format!("seed {}: {:?}", f.case.seed, f.violations)).collect();
        assert!(report.is_empty(), "{}", report.join("\n"));
        assert!(summary.faults.get("kill").copied().unwrap_or(0) > 0, "{:?}", summary.faults);
        assert!(summary.faults.get("freeze").copied().unwrap_or(0) > 0, "{:?}", summary.faults);
        assert!(summary.faults.get("restart").copied().unwrap_or(0) > 0, "{:?}", summary.faults);
        assert!(summary.faults.get("lost_messages").copied().unwrap_or(0) > 0, "{:?}", summary.faults);
        assert!(summary.faults.get("cut_messages").copied().unwrap_or(0) > 0, "{:?}", summary.faults);
    }

    /// The CI-sized search of the other coverage algorithms: the same fixed seeds' cases, less
    /// restarts and token faults, each run by every algorithm but FAST.
    #[test]
    fn a_ci_sized_search_of_the_other_algorithms_finds_no_violation() {
        let others: Vec<Algorithm> = Algorithm::ALL.into_iter().filter(|a| *a != Algorithm::Fast).collect();
        let summary = search_algorithms(1, 8, &others);
        assert_eq!(summary.runs, 8 * 7);
        let report: Vec<String> =
            summary.failures.iter().map(|f| format!("seed {} {}: {:?}", f.case.seed, f.case.algorithm, f.violations)).collect();
        assert!(report.is_empty(), "{}", report.join("\n"));
        assert!(summary.faults.get("kill").copied().unwrap_or(0) > 0, "{:?}", summary.faults);
        assert!(summary.faults.get("freeze").copied().unwrap_or(0) > 0, "{:?}", summary.faults);
        assert!(summary.faults.get("lost_messages").copied().unwrap_or(0) > 0, "{:?}", summary.faults);
        assert!(!summary.faults.contains_key("restart"), "{:?}", summary.faults);
    }

    /// Seeds the search with restarts once failed on, each fixed since: an answer of a gone
    /// incarnation formed a ring (1295); a joiner taken in by two rings of a split fleet was
    /// held to mutual exclusion with the ring it did not join (239, 7398, 9183: the check was wrong,
    /// `checks::check_mutual_exclusion`); a robot restarted while frozen acted on the inputs its
    /// old incarnation had waiting (23968); robots that had acknowledged a beacon went back to
    /// work in a configuration older than it (24698), and the first version of that rule left a
    /// beacon sender that had acknowledged an earlier beacon waiting for its own ring for ever
    /// (32233, 42769). Seeds 5, 1 and 18 are in the CI-sized search.
    #[test]
    fn the_join_seeds_once_found_failing_pass() {
        for seed in [1295, 239, 7398, 9183, 23968, 24698, 32233, 42769] {
            let result = run_case(&SearchCase::generate_with_loss(seed));
            assert!(result.violations.is_empty(), "seed {seed}: {:?}", result.violations);
        }
    }

    /// Seeds the search once failed on (of this generator), each fixed since: a monitor boxed
    /// in at its start ended the mission in iteration 1 (733, 992, 1340, 2602, 2763, 3301); a
    /// lone survivor walled in circled the token until the iteration cap (908, 1849, 2377,
    /// 2578, 2829, 3350). Run on their own so a change of the generator shows here first.
    #[test]
    fn the_seeds_once_found_failing_pass() {
        for seed in [733, 992, 1340, 2602, 2763, 3301, 908, 1849, 2377, 2578, 2829, 3350] {
            let result = run_case(&SearchCase::generate_base(seed));
            assert!(result.violations.is_empty(), "seed {seed}: {:?}", result.violations);
        }
    }

    /// Seeds the search of the other algorithms once failed on, fixed since: CAC's planner, having
    /// taken its lone survivor for dead during a delay window, heard from it again and planned on
    /// a global map that did not know where it stood, saw no frontier and ended the mission with
    /// 52 cells unvisited (3792: `coverage`; docs/reliability.md).
    #[test]
    fn the_seeds_once_found_failing_with_the_other_algorithms_pass() {
        const FOUND: [(u64, Algorithm); 1] = [(3792, Algorithm::Cac)];
        for (seed, algorithm) in FOUND {
            let result = run_case(&SearchCase::generate_for(seed, algorithm));
            assert!(result.violations.is_empty(), "seed {seed} {algorithm}: {:?}", result.violations);
        }
    }

    /// Seeds the search with a supervisor's death notices once failed on (all with restarts
    /// and cuts or loss), fixed since: a member that took a restarted robot's old incarnation
    /// for dead and never heard its new one's `Join` ignored the new one's tokens for good,
    /// though every configuration listed it (2625, 1530 and 74: `termination`;
    /// docs/algorithms.md FAST item 12d).
    #[test]
    fn the_seeds_once_found_failing_with_a_supervisor_pass() {
        const FOUND: [u64; 3] = [74, 1530, 2625];
        for seed in FOUND {
            let case = SearchCase::generate(seed);
            assert!(case.death_notice_ms.is_some() && !case.faults.restarts.is_empty(), "seed {seed}'s case has changed");
            let result = run_case(&case);
            assert!(result.violations.is_empty(), "seed {seed}: {:?}", result.violations);
        }
    }

    /// Seeds the search once failed on where the fleet split into two sides whose monitors
    /// each formed a configuration of the same number leaving the other side out, and merged
    /// again: a member that had adopted one side's ignored, for good, a member of the other side
    /// that the merged ring listed, and the ring stalled when it passed the token between them
    /// (12333, 26120 and 28557: `termination`; docs/algorithms.md FAST item 12d).
    #[test]
    fn the_seeds_once_found_failing_with_a_split_fleet_pass() {
        const FOUND: [u64; 3] = [12333, 26120, 28557];
        for seed in FOUND {
            let result = run_case(&SearchCase::generate(seed));
            assert!(result.violations.is_empty(), "seed {seed}: {:?}", result.violations);
        }
    }

    /// Seeds the search once failed on with restarts and freezes, fixed since: a survivor took
    /// a token whose updates had a cell it had visited as unvisited (the sender never learnt of
    /// the visit: a restarted robot's first token after a whole map that lacked it, or a
    /// difference taken after a dropped token) and forgot the visit (14205 and 29882:
    /// `forgotten`; docs/algorithms.md FAST item 12e); a monitor restarted while its only peer was frozen formed a ring numbered as
    /// its old incarnation's, and the peer, thawed, acted on the old one's token beside it
    /// (27408: `mutual_exclusion`; item 12f).
    #[test]
    fn the_seeds_once_found_failing_with_restarts_and_freezes_pass() {
        const FOUND: [u64; 3] = [14205, 29882, 27408];
        for seed in FOUND {
            let case = SearchCase::generate(seed);
            assert!(!case.faults.restarts.is_empty() || !case.faults.freezes.is_empty(), "seed {seed}'s case has changed");
            let result = run_case(&case);
            assert!(result.violations.is_empty(), "seed {seed}: {:?}", result.violations);
        }
    }

    /// Seeds the search with loss and cuts once failed on, fixed since: a token that waited for
    /// a lost configuration was accepted in the same-numbered ring of its monitor's restarted
    /// incarnation, beside the ring's own token (1581: `one_token`, then `termination`;
    /// docs/algorithms.md FAST item 12c).
    #[test]
    fn the_seeds_once_found_failing_with_loss_and_cuts_pass() {
        const FOUND: [u64; 1] = [1581];
        for seed in FOUND {
            let case = SearchCase::generate_with_loss(seed);
            assert!(case.network.windows.iter().any(|w| w.loss > 0.0), "seed {seed}'s case has changed");
            let result = run_case(&case);
            assert!(result.violations.is_empty(), "seed {seed}: {:?}", result.violations);
        }
    }
}
