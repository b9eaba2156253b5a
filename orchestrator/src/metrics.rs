//! `metrics.json` and the artifacts every run writes, for either host.
//!
//! Definitions (also in docs/interface.md):
//! - `free_cells`: free cells reachable from the start cells;
//! - an iteration is one step in which every live robot makes at most one move: FAST's token
//!   round, or for every other algorithm the world's step clock (`move_ms` per iteration); `iterations`
//!   is the iteration in which the last reachable free cell was first visited, or the last
//!   iteration begun if coverage did not complete;
//! - a move is a change of cell; `redundant_moves` counts moves into an already-visited cell
//!   (thesis 4.9.2 (b)); `redundancy_pct = 100 * redundant_moves / free_cells`;
//! - `thesis_redundancy_pct` is eq. 5.3 as printed, `[(X + ΔX) / X] * 100` with X the free cells
//!   and X + ΔX the total moves, i.e. `100 * total_moves / free_cells`;
//! - `largest_region_pct_25`, `_50`, `_75`: when the visited cells first reach 25, 50 and 75% of
//!   the free cells, the share (in %) of them that lie in the largest connected visited region,
//!   regions joined by the robots' own 8-neighbour steps (thesis 5.7.3's claim that FAST leaves
//!   structured, usable coverage, figures 5.5-5.7); null where coverage never got there;
//! - `recovery_ms`: per failure, from the kill to the first token a survivor accepts in a ring
//!   that excludes the dead robot (null when coverage completed before any recovery was needed);
//! - `step_clock_iterations`: the completion time on the world's step clock for every algorithm,
//!   FAST included: the step-clock iteration (`t / move_ms + 1`) in which the step that visited
//!   the last reachable free cell began; null if coverage did not complete. For the algorithms
//!   the world already counts by this clock it equals `iterations`; for FAST it also charges the
//!   time the token spends between robots and every ring re-formation, which token rounds do not
//!   (thesis 5.9.1's failure experiment compares FAST's rounds with the others' steps);
//! - `completion_ms`: the completion time in the host's milliseconds (virtual on the simulated
//!   host, wall-clock from the start live): the instant the step that visited the last reachable
//!   free cell ended; 0 if the start cells cover everything, null if coverage did not complete.
//!   It is the test-bed's completion time (thesis 5.9.2: "as soon as the last robot ... finishes
//!   its coverage task"), whatever the algorithm counts as an iteration;
//! - `cac_cycles` and `cac_idle_steps_*`: CAC only (null otherwise, and when coverage did not
//!   complete), from the robots' cycle stages in the trace up to `completion_ms`: the activation
//!   cycles planned, and per barrier of a cycle the time a robot stood still there, in steps
//!   (`move_ms`) per robot, summed over the cycles: `completion` from its own completion message
//!   to the last robot's (the others still covering), `end_activation` from there to hearing
//!   endActivation (two messages), `slowest_step` from sending its map to the last robot's map
//!   (that robot finishing the step it was in), `map_report` from there to the planner's
//!   allocation (the map's trip and the planning), `allocation` from there to adopting its
//!   allocation (its trip). The first sensing's report (cycle 0) counts in the last three;
//! - `recovery_ms_total`: the sum of `recovery_ms` (0 without a recovery): with `move_ms` it
//!   says how many steps' worth of time FAST's re-formations took, which token rounds do not
//!   count;
//! - `faults`: every fault the host actually applied, in order: `{kind: "kill", rank,
//!   at_iteration, at_ms}` per kill (scheduled, by hand or a crash: the same as `failures`),
//!   `{kind: "freeze", rank, at_iteration, at_ms, duration_ms, holding_token}` per freeze,
//!   `{kind: "restart", rank, at_iteration, at_ms, incarnation}` per restart, and
//!   one entry per network window that touched a message, `{kind: "network", at_ms (its start),
//!   until_ms, messages, delayed, duplicated, reordered, lost, cut}`;
//! - `token_updates_mean`, `token_updates_max`: FAST only (null otherwise), the cell updates
//!   carried per released token, over every token that carried updates rather than a whole map
//!   (thesis 5.6.4 bounds them by 9 per robot after the first iteration);
//! - `token_transport` (live fleets on one host only, absent otherwise): `{tokens, ms: {mean,
//!   p50, p95, max}}`, the transport part of the token hops ([`TokenTransport`]).

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use std::collections::BTreeSet;

use coord::grid::Cell;
use coord::host::network::{NetworkWindow, WindowEffect};
use coord::trace::{HostEvent, TraceEvent, TraceLevel, TraceRecord};
use serde::{Deserialize, Serialize};
use sim_host::Failure;
use wire::messages::world_to_orchestrator::TruthReport;

use crate::config::Resolved;

/// The metrics object: `metrics.json`, and the last stdout line with `--json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// The algorithm.
    pub algorithm: String,
    /// The map as given.
    pub map: String,
    /// Team size.
    pub robots: u16,
    /// Seed.
    pub seed: u64,
    /// `processes` or `simulated`.
    pub host: String,
    /// `iceoryx2`, `tcp`, or `none` on the simulated host.
    pub transport: String,
    /// Whether every reachable free cell was visited.
    pub completed: bool,
    /// Why the run ended: `completed`, `max_iterations`, `timeout`, `stalled`, `interrupted`, `error`.
    pub end_reason: String,
    /// See the module doc.
    pub iterations: u64,
    /// Moves made.
    pub total_moves: u64,
    /// Moves into already-visited cells.
    pub redundant_moves: u64,
    /// Reachable free cells.
    pub free_cells: u64,
    /// Reachable free cells never visited.
    pub cells_unvisited: u64,
    /// Free cells unreachable from the starts.
    pub cells_unreachable: u64,
    /// `100 * redundant_moves / free_cells`.
    pub redundancy_pct: f64,
    /// Eq. 5.3 as printed: `100 * total_moves / free_cells`.
    pub thesis_redundancy_pct: f64,
    /// Wall-clock duration of the run, from the orchestrator's start to the end of the run,
    /// operator pauses included.
    pub wall_ms: u64,
    /// Virtual duration (simulated host); live, `wall_ms` less `paused_ms`, the time the
    /// mission's clock ran.
    pub mission_ms: u64,
    /// Live runs: the operator's pauses (the control socket's `pause` to `resume`, or to the end
    /// of a run stopped while paused) in wall milliseconds, each also in `trace.jsonl` as a
    /// `paused` and a `resumed` record. Absent on the simulated host, which has no pause.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paused_ms: Option<u64>,
    /// τ1 used.
    pub token_timeout_ms: u64,
    /// τ2 used.
    pub beacon_timeout_ms: u64,
    /// The hop time τ1 and τ2 were computed from: measured during the ready handshake live, the
    /// configured message latency on the simulated host.
    pub hop_ms: f64,
    /// Every kill.
    pub failures: Vec<Failure>,
    /// Every fault applied (kills, freezes, network windows), see the module doc.
    pub faults: Vec<AppliedFault>,
    /// One per failure, see the module doc.
    pub recovery_ms: Vec<Option<u64>>,
    /// Robots the others took for dead while they were alive (stalled past τ1 + τ2), which the
    /// host then removed ([`coord::host::Milestone::LeftTeam`]).
    pub excluded: Vec<Failure>,
    /// Share of visited cells in the largest visited region at 25% coverage.
    pub largest_region_pct_25: Option<f64>,
    /// The same at 50%.
    pub largest_region_pct_50: Option<f64>,
    /// The same at 75%.
    pub largest_region_pct_75: Option<f64>,
    /// Completion time on the world's step clock, see the module doc.
    pub step_clock_iterations: Option<u64>,
    /// Completion time in the host's milliseconds, see the module doc.
    pub completion_ms: Option<u64>,
    /// CAC: activation cycles planned before completion, see the module doc.
    pub cac_cycles: Option<u64>,
    /// CAC: steps per robot idle waiting for the other robots' completions.
    pub cac_idle_steps_completion: Option<f64>,
    /// CAC: steps per robot idle for the completion and endActivation messages.
    pub cac_idle_steps_end_activation: Option<f64>,
    /// CAC: steps per robot idle while the slowest robot finished its step.
    pub cac_idle_steps_slowest_step: Option<f64>,
    /// CAC: steps per robot idle for the last map report and the planning.
    pub cac_idle_steps_map_report: Option<f64>,
    /// CAC: steps per robot idle for the allocation message.
    pub cac_idle_steps_allocation: Option<f64>,
    /// The sum of `recovery_ms`, see the module doc.
    pub recovery_ms_total: u64,
    /// FAST: mean cell updates per token, see the module doc.
    pub token_updates_mean: Option<f64>,
    /// FAST: most cell updates in one token.
    pub token_updates_max: Option<u64>,
    /// A live fleet on one host: the transport part of its token hops (see [`TokenTransport`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub token_transport: Option<TokenTransport>,
    /// A ROS map's `map` frame and the start cells' centres in it, metres (absent for a Moving
    /// AI map, which has no frame): every cell of the trace converts with the same rule
    /// ([`crate::maps::MapFrame::cell_centre`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub map_frame: Option<MapFrameMetrics>,
}

/// metrics.json's `map_frame`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapFrameMetrics {
    /// The frame.
    #[serde(flatten)]
    pub frame: crate::maps::MapFrame,
    /// Each rank's start cell's centre, `[x, y]` metres in the map frame.
    pub starts_m: Vec<[f64; 2]>,
}

/// The transport part of a live fleet's token hops: for every token a node took
/// ([`coord::host::Milestone::TokenTaken`]) from a peer's message, the time from the sender
/// encoding that message ([`wire::frame::Envelope::sent_us`]) to the taker being handed it
/// (encoding, the send, the flight, the receive, decoding). The rest of a hop is the critical
/// section and the holder's other sends. Both stamps are wall clocks of two processes, so this
/// is given only for a fleet on one host (no `remote` ranks); a sample whose stamps are out of
/// order is left out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TokenTransport {
    /// Tokens measured.
    pub tokens: u64,
    /// Their transport times.
    pub ms: LatencySummary,
}

/// The samples behind a [`TokenTransport`], gathered as a run goes (at most [`Self::CAP`]).
#[derive(Debug, Default)]
pub struct TokenTransportSamples {
    samples_us: Vec<u64>,
}

impl TokenTransportSamples {
    /// Samples kept; a longer run is summarised over its first this many tokens.
    pub const CAP: usize = 1 << 20;

    /// A token taken at `taken_us` (the taker's clock) from a message its sender encoded at
    /// `sent_us` (0: not from a message).
    pub fn observe(&mut self, taken_us: u64, sent_us: u64) {
        if sent_us > 0 && taken_us >= sent_us && self.samples_us.len() < Self::CAP {
            self.samples_us.push(taken_us - sent_us);
        }
    }

    /// The summary, or `None` without samples.
    pub fn summary(mut self) -> Option<TokenTransport> {
        (!self.samples_us.is_empty())
            .then(|| TokenTransport { tokens: self.samples_us.len() as u64, ms: LatencySummary::of(&mut self.samples_us) })
    }
}

/// Mean, median, 95th percentile and largest of a set of durations, milliseconds (all 0 for none).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Mean.
    pub mean: f64,
    /// Median (nearest rank).
    pub p50: f64,
    /// 95th percentile (nearest rank).
    pub p95: f64,
    /// Largest.
    pub max: f64,
}

impl LatencySummary {
    /// Summarises durations in microseconds (sorted in place).
    pub fn of(samples_us: &mut [u64]) -> LatencySummary {
        if samples_us.is_empty() {
            return LatencySummary::default();
        }
        samples_us.sort_unstable();
        let ms = |us: u64| us as f64 / 1000.0;
        let rank = |q: f64| samples_us[((q * samples_us.len() as f64).ceil() as usize).clamp(1, samples_us.len()) - 1];
        LatencySummary {
            mean: samples_us.iter().map(|&us| ms(us)).sum::<f64>() / samples_us.len() as f64,
            p50: ms(rank(0.5)),
            p95: ms(rank(0.95)),
            max: ms(*samples_us.last().unwrap_or(&0)),
        }
    }
}

/// How a run went, as a host reports it.
#[derive(Debug, Clone)]
pub struct RunOutcome<'a> {
    /// `processes` or `simulated`.
    pub host: &'a str,
    /// The transport's name, or `none`.
    pub transport: String,
    /// The world's ground truth at the end.
    pub truth: TruthReport,
    /// The last iteration begun.
    pub last_round: u64,
    /// Why the run ended.
    pub end_reason: &'a str,
    /// Wall-clock duration.
    pub wall_ms: u64,
    /// Mission duration (virtual on the simulated host; live, wall less paused).
    pub mission_ms: u64,
    /// Live: the operator's pauses in all (`None` on the simulated host).
    pub paused_ms: Option<u64>,
    /// What the metrics read off the trace, tallied as the run went.
    pub tally: &'a TraceTally,
    /// τ1 and τ2 the nodes were started with.
    pub timing: coord::coverage::fast::FastTiming,
    /// The hop time they were computed from.
    pub hop_ms: f64,
    /// The network windows and what each did (simulated host; empty live).
    pub network: &'a [(NetworkWindow, WindowEffect)],
    /// Live, one host: the transport part of the token hops.
    pub token_transport: Option<TokenTransport>,
}

/// One applied fault in metrics.json's `faults` (see the module doc).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AppliedFault {
    /// `kill`, `freeze`, `restart` or `network`.
    pub kind: String,
    /// The robot (none for a network window).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rank: Option<coord::coverage::Rank>,
    /// The iteration during which it was applied (kills and freezes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_iteration: Option<u64>,
    /// When it was applied, in the trace's milliseconds (a window: its start).
    pub at_ms: u64,
    /// A freeze's length.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_ms: Option<u64>,
    /// A freeze taken holding the token.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holding_token: Option<bool>,
    /// The incarnation a restart started.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub incarnation: Option<coord::coverage::fast::Incarnation>,
    /// A network window's end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until_ms: Option<u64>,
    /// A network window's tally.
    #[serde(default, skip_serializing_if = "Option::is_none", flatten)]
    pub effect: Option<WindowEffect>,
}

/// The kill or freeze `record` reports, as metrics.json's `faults` lists it.
fn applied_fault(record: &TraceRecord) -> Option<AppliedFault> {
    match &record.event {
        TraceEvent::Host(HostEvent::Killed { round, .. }) => Some(AppliedFault {
            kind: "kill".into(),
            rank: record.rank,
            at_iteration: Some(*round),
            at_ms: record.t_ms,
            ..AppliedFault::default()
        }),
        TraceEvent::Host(HostEvent::Frozen { round, duration_ms, holding_token }) => Some(AppliedFault {
            kind: "freeze".into(),
            rank: record.rank,
            at_iteration: Some(*round),
            at_ms: record.t_ms,
            duration_ms: Some(*duration_ms),
            holding_token: Some(*holding_token),
            ..AppliedFault::default()
        }),
        TraceEvent::Host(HostEvent::Restarted { round, incarnation, .. }) => Some(AppliedFault {
            kind: "restart".into(),
            rank: record.rank,
            at_iteration: Some(*round),
            at_ms: record.t_ms,
            incarnation: Some(*incarnation),
            ..AppliedFault::default()
        }),
        _ => None,
    }
}

/// The network windows that touched a message, as metrics.json's `faults` lists them (after
/// the kills and freezes).
fn applied_windows(network: &[(NetworkWindow, WindowEffect)]) -> impl Iterator<Item = AppliedFault> + '_ {
    network.iter().filter(|(_, effect)| effect.messages > 0).map(|(window, effect)| AppliedFault {
        kind: "network".into(),
        at_ms: window.from_ms,
        until_ms: Some(window.until_ms),
        effect: Some(*effect),
        ..AppliedFault::default()
    })
}

/// Everything the metrics read off a run's trace, tallied record by record as the host makes
/// them, so that no host has to keep the trace (a mission on a large map makes millions of
/// records): the kills and freezes, the recoveries, the exclusions, FAST's token sizes, and
/// the first visits (the time and cell of every move into a cell not visited before), from
/// which the coverage-level metrics are computed at the end. Every record is tallied whatever
/// `--trace` writes.
#[derive(Debug, Clone, Default)]
pub struct TraceTally {
    recovery: sim_host::RecoveryTally,
    faults: Vec<AppliedFault>,
    excluded: Vec<Failure>,
    /// Over the released tokens that carried updates, not a whole map: how many, their
    /// updates in all, the most in one.
    token_updates: (u64, u64, u64),
    first_visits: Vec<(u64, Cell)>,
    /// CAC's cycle stages and plans, and (if `keep_steps`) every robot's steps: what
    /// [`cac_idle`] reads.
    cac_records: Vec<TraceRecord>,
    /// Whether steps are kept for [`cac_idle`] (CAC runs only: other runs would keep a record
    /// per move for nothing).
    keep_steps: bool,
    /// The operator's pauses that ended (`resumed` records), in wall milliseconds.
    resumed_pauses_ms: u64,
    /// Whether the last `paused` record has no `resumed` after it (yet).
    pause_open: bool,
}

impl TraceTally {
    /// The tally for a run of `algorithm`.
    pub fn for_algorithm(algorithm: coord::coverage::node::Algorithm) -> TraceTally {
        TraceTally { keep_steps: algorithm == coord::coverage::node::Algorithm::Cac, ..TraceTally::default() }
    }

    /// Takes the next record of the run.
    pub fn observe(&mut self, record: &TraceRecord) {
        self.recovery.observe(record);
        self.faults.extend(applied_fault(record));
        self.excluded.extend(sim_host::exclusion(record));
        match &record.event {
            TraceEvent::Fast(coord::coverage::fast::FastEvent::TokenReleased { updates, full_map: false, .. }) => {
                let (count, sum, max) = &mut self.token_updates;
                *count += 1;
                *sum += *updates as u64;
                *max = (*max).max(*updates as u64);
            }
            TraceEvent::Coverage(
                coord::coverage::node::CoverageEvent::Cycle { .. } | coord::coverage::node::CoverageEvent::PlanComputed { .. },
            ) => self.cac_records.push(record.clone()),
            TraceEvent::Host(HostEvent::Paused { .. }) => self.pause_open = true,
            TraceEvent::Host(HostEvent::Resumed { paused_ms, .. }) => {
                self.pause_open = false;
                self.resumed_pauses_ms += paused_ms;
            }
            _ => {}
        }
        if let TraceEvent::Host(HostEvent::Moved { to, redundant, .. }) = &record.event {
            if !redundant {
                self.first_visits.push((record.t_ms, *to));
            }
            if self.keep_steps {
                self.cac_records.push(record.clone());
            }
        }
    }

    /// The tally of a whole trace.
    pub fn of(trace: &[TraceRecord]) -> TraceTally {
        let mut tally = TraceTally { keep_steps: true, ..TraceTally::default() };
        for record in trace {
            tally.observe(record);
        }
        tally
    }

    /// The operator's pauses so far, in wall milliseconds: the ones that ended, and whether one
    /// is still going on (whose length no record says yet).
    pub fn pauses(&self) -> (u64, bool) {
        (self.resumed_pauses_ms, self.pause_open)
    }

    /// The mean (to 2 decimals) and the largest number of cell updates per released FAST token
    /// that carried updates, not a whole map; None if no such token was released.
    pub fn token_update_sizes(&self) -> Option<(f64, u64)> {
        let (count, sum, max) = self.token_updates;
        (count > 0).then(|| (round2(sum as f64 / count as f64), max))
    }
}

/// Assembles the metrics object.
pub fn assemble(resolved: &Resolved, run: &RunOutcome<'_>) -> Metrics {
    let truth = run.truth;
    let tally = run.tally;
    let (failures, recovery_ms) = tally.recovery.clone().finish();
    let free = truth.free_cells.max(1) as f64;
    let [largest_region_pct_25, largest_region_pct_50, largest_region_pct_75] =
        largest_region_shares(&resolved.start_cells(), &tally.first_visits, truth.free_cells, [25, 50, 75]);
    let token_updates = tally.token_update_sizes();
    let recovery_ms_total = recovery_ms.iter().flatten().sum();
    let completion_ms = completion_instant(&resolved.start_cells(), &tally.first_visits, truth.free_cells);
    let cac = match (resolved.algorithm, completion_ms) {
        (coord::coverage::node::Algorithm::Cac, Some(end_ms)) => {
            Some(cac_idle(&tally.cac_records, resolved.move_ms, resolved.robots, end_ms))
        }
        _ => None,
    };
    Metrics {
        algorithm: resolved.algorithm.to_string(),
        map: resolved.map.clone(),
        robots: resolved.robots,
        seed: resolved.seed,
        host: run.host.to_owned(),
        transport: run.transport.clone(),
        completed: truth.free_cells == truth.visited_cells,
        end_reason: run.end_reason.to_owned(),
        iterations: truth.completed_at_round.unwrap_or(run.last_round),
        total_moves: truth.total_moves,
        redundant_moves: truth.redundant_moves,
        free_cells: truth.free_cells,
        cells_unvisited: truth.free_cells - truth.visited_cells.min(truth.free_cells),
        cells_unreachable: truth.cells_unreachable,
        redundancy_pct: round2(100.0 * truth.redundant_moves as f64 / free),
        thesis_redundancy_pct: round2(100.0 * truth.total_moves as f64 / free),
        wall_ms: run.wall_ms,
        mission_ms: run.mission_ms,
        paused_ms: run.paused_ms,
        token_timeout_ms: run.timing.token_timeout_ms,
        beacon_timeout_ms: run.timing.beacon_timeout_ms,
        hop_ms: (run.hop_ms * 1000.0).round() / 1000.0,
        failures,
        faults: tally.faults.iter().cloned().chain(applied_windows(run.network)).collect(),
        recovery_ms,
        excluded: tally.excluded.clone(),
        largest_region_pct_25,
        largest_region_pct_50,
        largest_region_pct_75,
        step_clock_iterations: completion_ms.map(|t| completion_step(t, resolved.move_ms)),
        completion_ms,
        cac_cycles: cac.map(|c| c.cycles),
        cac_idle_steps_completion: cac.map(|c| c.steps[0]),
        cac_idle_steps_end_activation: cac.map(|c| c.steps[1]),
        cac_idle_steps_slowest_step: cac.map(|c| c.steps[2]),
        cac_idle_steps_map_report: cac.map(|c| c.steps[3]),
        cac_idle_steps_allocation: cac.map(|c| c.steps[4]),
        recovery_ms_total,
        token_updates_mean: token_updates.map(|(mean, _)| mean),
        token_updates_max: token_updates.map(|(_, max)| max),
        token_transport: run.token_transport,
        map_frame: resolved
            .map_frame
            .map(|frame| MapFrameMetrics { frame, starts_m: resolved.start_cells().into_iter().map(|c| frame.cell_centre(c)).collect() }),
    }
}

/// The instant (the trace's `t_ms`) at which the step that first brought the visited cells to
/// `free_cells` ended: 0 if the start cells already cover them, None if they never got there,
/// from the first visits (time, cell) of [`TraceTally`].
pub fn completion_instant(starts: &[Cell], first_visits: &[(u64, Cell)], free_cells: u64) -> Option<u64> {
    let mut visited: BTreeSet<Cell> = starts.iter().copied().collect();
    if visited.len() as u64 >= free_cells {
        return Some(0);
    }
    first_visits.iter().find_map(|(t_ms, cell)| (visited.insert(*cell) && visited.len() as u64 >= free_cells).then_some(*t_ms))
}

/// The step-clock iteration in which a step that ended at `completed_ms` began (a `moved` record
/// is written when its step ends, `move_ms` after it began); coverage by the start cells alone
/// (`completed_ms` 0) is iteration 1.
pub fn completion_step(completed_ms: u64, move_ms: u64) -> u64 {
    let clock = coord::host::clock::StepClock::new(move_ms);
    clock.round_at(coord::time::Millis(completed_ms.saturating_sub(move_ms)))
}

/// CAC's cycles and idle time up to coverage (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CacIdle {
    /// Allocations the planner computed before `end_ms`.
    pub cycles: u64,
    /// Steps per robot idle at each barrier: completion, endActivation, slowest step, map
    /// report, allocation (to 2 decimals).
    pub steps: [f64; 5],
}

/// CAC's activation cycles and the idle time at each barrier before `end_ms`, from the robots'
/// [`coord::coverage::cac::CycleStage`] events, the planner's `plan_computed` events and the
/// robots' steps (a `moved` record ends a step that began `move_ms` earlier; a robot in a step is
/// not idle).
pub fn cac_idle(trace: &[TraceRecord], move_ms: u64, robots: u16, end_ms: u64) -> CacIdle {
    use coord::coverage::cac::CycleStage;
    use coord::coverage::node::CoverageEvent;
    use std::collections::BTreeMap;
    type Stages = BTreeMap<coord::coverage::Rank, [Option<u64>; 4]>;
    let stage_index = |stage: CycleStage| match stage {
        CycleStage::Completed => 0,
        CycleStage::EndHeard => 1,
        CycleStage::MapSent => 2,
        CycleStage::Allocated => 3,
    };
    let mut stages: BTreeMap<u64, Stages> = BTreeMap::new();
    let mut plans: Vec<u64> = Vec::new();
    let mut steps: BTreeMap<coord::coverage::Rank, Vec<(u64, u64)>> = BTreeMap::new();
    for record in trace {
        match (&record.event, record.rank) {
            (TraceEvent::Coverage(CoverageEvent::Cycle { activation, stage }), Some(rank)) => {
                let slot = &mut stages.entry(*activation).or_default().entry(rank).or_default()[stage_index(*stage)];
                slot.get_or_insert(record.t_ms);
            }
            (TraceEvent::Coverage(CoverageEvent::PlanComputed { .. }), None) => plans.push(record.t_ms),
            (TraceEvent::Host(HostEvent::Moved { .. }), Some(rank)) => {
                steps.entry(rank).or_default().push((record.t_ms.saturating_sub(move_ms), record.t_ms));
            }
            _ => {}
        }
    }
    // Time in [from, until), cut at `end_ms`, that `rank` spent outside its steps.
    let idle = |rank, from: u64, until: u64| -> u64 {
        let until = until.min(end_ms);
        if until <= from {
            return 0;
        }
        let moving: u64 =
            steps.get(&rank).map_or(0, |spans| spans.iter().map(|(a, b)| (*b).min(until).saturating_sub((*a).max(from))).sum());
        (until - from).saturating_sub(moving)
    };
    let mut idle_ms = [0u64; 5];
    let empty = Stages::new();
    for (activation, ranks) in &stages {
        let last_of = |index: usize| ranks.values().filter_map(|times| times[index]).max();
        if let Some(last_completed) = last_of(0) {
            for (rank, times) in ranks {
                if let Some(completed) = times[0] {
                    idle_ms[0] += idle(*rank, completed, last_completed);
                    if let Some(heard) = times[1] {
                        idle_ms[1] += idle(*rank, last_completed, heard);
                    }
                }
            }
        }
        let Some(last_map) = last_of(2) else { continue };
        let plan = plans.iter().copied().find(|t| *t >= last_map);
        let next = stages.get(&(activation + 1)).unwrap_or(&empty);
        for (rank, times) in ranks {
            let Some(sent) = times[2] else { continue };
            idle_ms[2] += idle(*rank, sent, last_map);
            if let Some(plan) = plan {
                idle_ms[3] += idle(*rank, last_map, plan);
                if let Some(adopted) = next.get(rank).and_then(|times| times[3]) {
                    idle_ms[4] += idle(*rank, plan, adopted);
                }
            }
        }
    }
    let per_robot_step = f64::from(robots.max(1)) * move_ms.max(1) as f64;
    CacIdle { cycles: plans.iter().filter(|t| **t <= end_ms).count() as u64, steps: idle_ms.map(|ms| round2(ms as f64 / per_robot_step)) }
}

/// For each coverage level (in %), the share in % of the visited cells that lie in the largest
/// 8-connected region of visited cells at the moment the visited count first reaches that level,
/// from the first visits of [`TraceTally`].
pub fn largest_region_shares<const N: usize>(
    starts: &[Cell],
    first_visits: &[(u64, Cell)],
    free_cells: u64,
    levels_pct: [u64; N],
) -> [Option<f64>; N] {
    let mut shares = [None; N];
    let mut visited = CellMask::covering(starts.iter().chain(first_visits.iter().map(|(_, cell)| cell)));
    for cell in starts {
        visited.insert(*cell);
    }
    let mut pending = levels_pct.iter().enumerate().peekable();
    let mut check = |visited: &CellMask, shares: &mut [Option<f64>; N]| {
        while let Some((i, level)) = pending.peek() {
            if (visited.len as u64) * 100 < *level * free_cells.max(1) {
                break;
            }
            shares[*i] = Some(round2(100.0 * visited.largest_region() as f64 / visited.len.max(1) as f64));
            pending.next();
        }
    };
    check(&visited, &mut shares);
    for (_, cell) in first_visits {
        if visited.insert(*cell) {
            check(&visited, &mut shares);
        }
    }
    shares
}

/// A set of cells as a dense mask over the rows and columns its cells can have: the flood fills
/// of [`largest_region_shares`] look up each cell's eight neighbours, which a tree set made the
/// larger part of a sweep's metrics time.
struct CellMask {
    rows: usize,
    cols: usize,
    cells: Vec<bool>,
    len: usize,
}

impl CellMask {
    fn covering<'a>(cells: impl Iterator<Item = &'a Cell>) -> Self {
        let (rows, cols) =
            cells.fold((0, 0), |(rows, cols), cell| (rows.max(usize::from(cell.row) + 1), cols.max(usize::from(cell.col) + 1)));
        Self { rows, cols, cells: vec![false; rows * cols], len: 0 }
    }

    /// Adds `cell` (one of those it was made to cover); false if it was there.
    fn insert(&mut self, cell: Cell) -> bool {
        let index = usize::from(cell.row) * self.cols + usize::from(cell.col);
        let added = !self.cells[index];
        self.cells[index] = true;
        self.len += usize::from(added);
        added
    }

    /// The size of the largest 8-connected region of the set.
    fn largest_region(&self) -> usize {
        let mut seen = vec![false; self.cells.len()];
        let mut best = 0;
        let mut stack = Vec::new();
        for start in 0..self.cells.len() {
            if !self.cells[start] || seen[start] {
                continue;
            }
            seen[start] = true;
            stack.push(start);
            let mut size = 0;
            while let Some(index) = stack.pop() {
                size += 1;
                let (row, col) = ((index / self.cols) as i64, (index % self.cols) as i64);
                for (dr, dc) in coord::grid::NEIGHBOUR_OFFSETS {
                    let (r, c) = (row + i64::from(dr), col + i64::from(dc));
                    if r < 0 || c < 0 || r >= self.rows as i64 || c >= self.cols as i64 {
                        continue;
                    }
                    let next = r as usize * self.cols + c as usize;
                    if self.cells[next] && !seen[next] {
                        seen[next] = true;
                        stack.push(next);
                    }
                }
            }
            best = best.max(size);
        }
        best
    }
}

fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

/// Writes `config.resolved.toml`.
pub fn write_resolved(out: &Path, resolved: &impl Serialize) -> anyhow::Result<()> {
    let path = out.join("config.resolved.toml");
    let text = toml::to_string_pretty(resolved).context("serialising the resolved config")?;
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}

/// Writes `metrics.json`.
pub fn write_metrics(out: &Path, metrics: &impl Serialize) -> anyhow::Result<()> {
    let path = out.join("metrics.json");
    let text = serde_json::to_string_pretty(metrics).context("serialising metrics")?;
    std::fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))
}

/// `trace.jsonl` written record by record as a run makes them, holding the records `level`
/// keeps; at [`TraceLevel::None`] no file is created (and an old one is removed, so a directory
/// never shows the trace of another run). The one writer of both hosts' coverage traces.
///
/// On a ROS map ([`TraceFile::in_frame`]) a record that places a robot on a cell (`moved`: its
/// `to`; `killed`, `excluded`: its `cell`) also gets `at_m: [x, y]`, the cell's centre in metres
/// in the map frame (the rule of metrics.json's `map_frame`), beside `t_ms`, `rank` and `event`;
/// readers of [`TraceRecord`] ignore it.
#[derive(Debug)]
pub struct TraceFile {
    writer: Option<std::io::BufWriter<std::fs::File>>,
    level: TraceLevel,
    path: std::path::PathBuf,
    /// The first write that failed; later records are not written.
    failed: Option<std::io::Error>,
    /// A ROS map's frame, for `at_m`.
    frame: Option<crate::maps::MapFrame>,
}

/// A trace line with the metres of the cell it places a robot on.
#[derive(Serialize)]
struct LineInFrame<'a> {
    #[serde(flatten)]
    record: &'a TraceRecord,
    at_m: [f64; 2],
}

/// The cell a record places its robot on, if any.
fn placed_cell(record: &TraceRecord) -> Option<Cell> {
    match &record.event {
        TraceEvent::Host(HostEvent::Moved { to, .. }) => Some(*to),
        TraceEvent::Host(HostEvent::Killed { cell, .. } | HostEvent::Excluded { cell, .. }) => *cell,
        _ => None,
    }
}

impl TraceFile {
    /// Creates `out/trace.jsonl` (or, at [`TraceLevel::None`], makes sure there is none).
    pub fn create(out: &Path, level: TraceLevel) -> anyhow::Result<TraceFile> {
        let path = out.join("trace.jsonl");
        let writer = match level {
            TraceLevel::None => {
                match std::fs::remove_file(&path) {
                    Ok(()) => {}
                    Err(error) if error.kind() == std::io::ErrorKind::NotFound => {}
                    Err(error) => return Err(error).with_context(|| format!("removing {}", path.display())),
                }
                None
            }
            TraceLevel::Full | TraceLevel::Events => {
                let file = std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
                Some(std::io::BufWriter::new(file))
            }
        };
        Ok(TraceFile { writer, level, path, failed: None, frame: None })
    }

    /// Writes each placed cell's metres in `frame` too (a ROS map's; `None`: a map without a
    /// frame).
    pub fn in_frame(mut self, frame: Option<crate::maps::MapFrame>) -> TraceFile {
        self.frame = frame;
        self
    }

    /// Writes `record` if the level keeps it.
    pub fn write(&mut self, record: &TraceRecord) {
        if self.failed.is_some() || !self.level.keeps(record) {
            return;
        }
        let Some(writer) = self.writer.as_mut() else { return };
        let in_frame = self.frame.zip(placed_cell(record)).map(|(frame, cell)| LineInFrame { record, at_m: frame.cell_centre(cell) });
        let serialised = match &in_frame {
            Some(line) => serde_json::to_writer(&mut *writer, line),
            None => serde_json::to_writer(&mut *writer, record),
        };
        let written = serialised.map_err(std::io::Error::from).and_then(|()| writer.write_all(b"\n"));
        if let Err(error) = written {
            self.failed = Some(error);
        }
    }

    /// Flushes what was written so far.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        if let Some(error) = self.failed.take() {
            return Err(error).with_context(|| format!("writing {}", self.path.display()));
        }
        match self.writer.as_mut() {
            Some(writer) => writer.flush().with_context(|| format!("writing {}", self.path.display())),
            None => Ok(()),
        }
    }
}

/// The human summary printed at the end of a run.
pub fn summary(metrics: &Metrics, out: &Path) -> String {
    let mut text = format!(
        "{} on {} with {} robots ({} host{}): {} after {} iterations; {} moves, {} redundant ({:.2}% redundancy, eq. 5.3: {:.2}%); {} of {} free cells unvisited",
        metrics.algorithm,
        metrics.map,
        metrics.robots,
        metrics.host,
        if metrics.host == "processes" { format!(", {}", metrics.transport) } else { String::new() },
        if metrics.completed { "coverage complete" } else { "coverage INCOMPLETE" },
        metrics.iterations,
        metrics.total_moves,
        metrics.redundant_moves,
        metrics.redundancy_pct,
        metrics.thesis_redundancy_pct,
        metrics.cells_unvisited,
        metrics.free_cells,
    );
    if !metrics.failures.is_empty() {
        let failures: Vec<String> = metrics
            .failures
            .iter()
            .zip(&metrics.recovery_ms)
            .map(|(f, r)| match r {
                Some(ms) => format!("robot {} at iteration {} (ring re-formed, token back in {ms} ms)", f.rank, f.at_iteration),
                None => format!("robot {} at iteration {} (no recovery needed)", f.rank, f.at_iteration),
            })
            .collect();
        text.push_str(&format!("\nfailures: {}", failures.join("; ")));
    }
    text.push_str(&format!("\nartifacts: {}", out.display()));
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_transport_keeps_only_tokens_taken_from_a_message_with_ordered_stamps() {
        let mut samples = TokenTransportSamples::default();
        assert_eq!(TokenTransportSamples::default().summary(), None);
        samples.observe(1_000_300, 1_000_000); // 300 µs
        samples.observe(2_000_100, 2_000_000); // 100 µs
        samples.observe(3_000_000, 0); // taken on another input: no message stamp
        samples.observe(4_000_000, 4_000_050); // stamps out of order (another clock)
        let summary = samples.summary().unwrap();
        assert_eq!(summary.tokens, 2);
        assert_eq!(summary.ms.p50, 0.1);
        assert_eq!(summary.ms.max, 0.3);
        assert!((summary.ms.mean - 0.2).abs() < 1e-12);
    }

    fn moved(t_ms: u64, to: Cell, redundant: bool) -> TraceRecord {
        TraceRecord { t_ms, rank: None, event: TraceEvent::Host(HostEvent::Moved { from: Cell::new(0, 0), to, round: 1, redundant }) }
    }

    #[test]
    fn the_step_clock_counts_the_step_that_visited_the_last_cell() {
        let starts = [Cell::new(0, 0)];
        // Three free cells; steps of 5 ms. The last new cell is reached by the step that ended at
        // 42 ms, so began at 37 ms: step-clock iteration 37 / 5 + 1 = 8, whatever happened later.
        let trace = [
            moved(5, Cell::new(0, 1), false),
            moved(10, Cell::new(0, 0), true),
            moved(42, Cell::new(0, 2), false),
            moved(99, Cell::new(0, 1), true),
        ];
        let firsts = TraceTally::of(&trace).first_visits;
        assert_eq!(completion_instant(&starts, &firsts, 3), Some(42));
        assert_eq!(completion_step(42, 5), 8);
        // A fourth free cell that nobody visits: no completion.
        assert_eq!(completion_instant(&starts, &firsts, 4), None);
        // Covered by the start cells alone: at once, in iteration 1.
        assert_eq!(completion_instant(&starts, &[], 1), Some(0));
        assert_eq!(completion_step(0, 5), 1);
    }

    #[test]
    fn cac_idle_time_is_split_by_barrier_and_leaves_out_steps() {
        use coord::coverage::cac::CycleStage;
        use coord::coverage::node::CoverageEvent;
        use coord::coverage::Rank;
        let stage = |t_ms, rank, activation, stage| TraceRecord {
            t_ms,
            rank: Some(Rank(rank)),
            event: TraceEvent::Coverage(CoverageEvent::Cycle { activation, stage }),
        };
        let plan =
            |t_ms| TraceRecord { t_ms, rank: None, event: TraceEvent::Coverage(CoverageEvent::PlanComputed { clusters: 2, robots: 2 }) };
        let step = |t_ms, rank| TraceRecord { t_ms, rank: Some(Rank(rank)), ..moved(t_ms, Cell::new(0, 1), false) };
        // Two robots, 10 ms steps. Robot 0 completes at 20 and stands still; robot 1 completes
        // at 50; endActivation reaches both at 52; robot 1 is in a step until 60 and sends its
        // map then, robot 0 at 52; the plan comes at 62 and both adopt it at 64. Robot 0's
        // bonus step from 30 to 40 is not idle time.
        let trace = [
            stage(0, 0, 0, CycleStage::MapSent),
            stage(0, 1, 0, CycleStage::MapSent),
            plan(1),
            stage(2, 0, 1, CycleStage::Allocated),
            stage(2, 1, 1, CycleStage::Allocated),
            stage(20, 0, 1, CycleStage::Completed),
            step(40, 0),
            stage(50, 1, 1, CycleStage::Completed),
            stage(52, 0, 1, CycleStage::EndHeard),
            stage(52, 0, 1, CycleStage::MapSent),
            stage(52, 1, 1, CycleStage::EndHeard),
            step(60, 1),
            stage(60, 1, 1, CycleStage::MapSent),
            plan(62),
            stage(64, 0, 2, CycleStage::Allocated),
            stage(64, 1, 2, CycleStage::Allocated),
        ];
        let idle = cac_idle(&trace, 10, 2, 1000);
        // A CAC run's tally keeps exactly what cac_idle reads.
        let mut tally = TraceTally::for_algorithm(coord::coverage::node::Algorithm::Cac);
        trace.iter().for_each(|record| tally.observe(record));
        assert_eq!(cac_idle(&tally.cac_records, 10, 2, 1000), idle);
        // Another algorithm's keeps no steps.
        let mut fast = TraceTally::for_algorithm(coord::coverage::node::Algorithm::Fast);
        trace.iter().for_each(|record| fast.observe(record));
        assert!(fast.cac_records.iter().all(|r| !matches!(r.event, TraceEvent::Host(HostEvent::Moved { .. }))));
        assert_eq!(idle.cycles, 2);
        // ms over both robots, per robot per 10 ms step: completion (30 - 10) = 20 -> 1.0;
        // endActivation 2 (robot 1 is in a step from 50) -> 0.1; slowest step 8 -> 0.4; map
        // report (1 + 1 at start-up, 2 + 2 later) = 6 -> 0.3; allocation (1 + 1, 2 + 2) -> 0.3.
        assert_eq!(idle.steps, [1.0, 0.1, 0.4, 0.3, 0.3]);
        // Cut at completion: nothing after 55 counts, and the second plan is not a cycle.
        let cut = cac_idle(&trace, 10, 2, 55);
        assert_eq!(cut.cycles, 1);
        assert_eq!(cut.steps, [1.0, 0.1, 0.15, 0.1, 0.1]);
    }

    #[test]
    fn token_sizes_leave_out_whole_maps() {
        use coord::coverage::fast::FastEvent;
        use coord::coverage::Rank;
        let released = |updates, full_map| TraceRecord {
            t_ms: 0,
            rank: Some(Rank(0)),
            event: TraceEvent::Fast(FastEvent::TokenReleased { seq: 1, to: Rank(1), updates, full_map }),
        };
        assert_eq!(TraceTally::of(&[]).token_update_sizes(), None);
        assert_eq!(TraceTally::of(&[released(4, false), released(2500, true), released(9, false)]).token_update_sizes(), Some((6.5, 9)));
    }
}
