//! `timeline.csv`: one row per iteration of a coverage run, folded from its trace records.
//!
//! Columns: `iteration`, `coverage_pct` (visited cells, starts included, over the reachable
//! free cells, to 2 decimals, after every move of the iteration), `visited_cells`,
//! `robots_alive` (the team less the robots killed or excluded in or before the iteration),
//! `token_holder` (FAST: the last robot to accept the token in the iteration; empty for the
//! other algorithms, and for an iteration in which no token was accepted), `moves` and
//! `redundant_moves` (made in the iteration), `total_moves` and `total_redundant_moves` (so
//! far), `mission_ms` (the mission's clock at the iteration's last record: the record's stamp
//! less the operator's pauses before it, [`MissionClock`]) and `paused_ms` (how long the
//! operator's pauses that ended in the iteration lasted). Row 0 is the start. Iterations are the ones metrics.json counts (section
//! "Iterations" of ARCHITECTURE.md): each move is counted in the iteration it is tagged with,
//! not the one under way when its record arrived, since a live robot's step may end after the
//! next token round began.
//!
//! The last row's totals are metrics.json's `total_moves` and `redundant_moves`; its
//! `coverage_pct` is 100 when coverage completed.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use coord::coverage::fast::FastEvent;
use coord::coverage::Rank;
use coord::trace::{HostEvent, TraceEvent, TraceRecord};

/// What happened in one iteration.
#[derive(Debug, Clone, Copy, Default)]
struct Iteration {
    moves: u64,
    redundant_moves: u64,
    first_visits: u64,
    downs: u64,
    token_holder: Option<Rank>,
    /// The mission's clock at the latest record of the iteration.
    mission_ms: Option<u64>,
    paused_ms: u64,
}

/// A run's mission clock as its trace tells it: a record's `t_ms` less the operator's pauses
/// before it, and during a pause the clock where the pause stopped it (the `paused` record's
/// `mission_ms`). After a `resumed` record the clock runs on from that record's `mission_ms`, so
/// the offset is the records' own numbers, not a second measurement. A simulated run, which
/// has no pause, has the trace's `t_ms` as its mission clock. The one rule of the timeline's
/// `mission_ms` and the MCAP export's log times.
#[derive(Debug, Clone, Copy, Default)]
pub struct MissionClock {
    /// Trace ms minus mission ms since the last resume.
    offset_ms: u64,
    /// The mission clock of the pause in progress.
    paused_at: Option<u64>,
}

impl MissionClock {
    /// The mission time of `record`, taking its pause or resume into account.
    pub fn observe(&mut self, record: &TraceRecord) -> u64 {
        match &record.event {
            TraceEvent::Host(HostEvent::Paused { mission_ms, .. }) => self.paused_at = Some(*mission_ms),
            TraceEvent::Host(HostEvent::Resumed { mission_ms, .. }) => {
                self.paused_at = None;
                self.offset_ms = record.t_ms.saturating_sub(*mission_ms);
            }
            _ => {}
        }
        self.paused_at.unwrap_or_else(|| record.t_ms.saturating_sub(self.offset_ms))
    }

    /// Whether a pause is in progress.
    pub fn is_paused(&self) -> bool {
        self.paused_at.is_some()
    }
}

/// The run's timeline so far.
#[derive(Debug, Clone)]
pub struct Timeline {
    free_cells: u64,
    start_cells: u64,
    team: u64,
    fast: bool,
    iterations: BTreeMap<u64, Iteration>,
    last: u64,
    clock: MissionClock,
}

impl Timeline {
    /// The timeline of a team of `team` robots on `start_cells` distinct start cells, with
    /// `free_cells` reachable free cells; `fast` says whether token holders are recorded.
    pub fn new(free_cells: u64, start_cells: u64, team: u64, fast: bool) -> Timeline {
        Timeline { free_cells, start_cells, team, fast, iterations: BTreeMap::new(), last: 0, clock: MissionClock::default() }
    }

    /// Folds one record in.
    pub fn observe(&mut self, record: &TraceRecord) {
        let mission_ms = self.clock.observe(record);
        let round = match &record.event {
            TraceEvent::Host(
                HostEvent::Moved { round, .. }
                | HostEvent::Killed { round, .. }
                | HostEvent::Excluded { round, .. }
                | HostEvent::Resumed { round, .. },
            ) => *round,
            TraceEvent::Fast(FastEvent::TokenAccepted { round, .. } | FastEvent::RoundStarted { round }) => *round,
            _ => return,
        };
        self.last = self.last.max(round);
        let iteration = self.iterations.entry(round).or_default();
        iteration.mission_ms = Some(iteration.mission_ms.map_or(mission_ms, |ms| ms.max(mission_ms)));
        match &record.event {
            TraceEvent::Host(HostEvent::Resumed { paused_ms, .. }) => iteration.paused_ms += paused_ms,
            TraceEvent::Host(HostEvent::Moved { redundant, .. }) => {
                iteration.moves += 1;
                if *redundant {
                    iteration.redundant_moves += 1;
                } else {
                    iteration.first_visits += 1;
                }
            }
            TraceEvent::Host(HostEvent::Killed { .. } | HostEvent::Excluded { .. }) => iteration.downs += 1,
            TraceEvent::Fast(FastEvent::TokenAccepted { .. }) if self.fast => iteration.token_holder = record.rank,
            _ => {}
        }
    }

    /// The CSV, rows 0 to the last iteration seen.
    pub fn csv(&self) -> String {
        let mut text = String::from(
            "iteration,coverage_pct,visited_cells,robots_alive,token_holder,moves,redundant_moves,total_moves,total_redundant_moves,mission_ms,paused_ms\n",
        );
        let (mut visited, mut down, mut total, mut redundant) = (self.start_cells, 0u64, 0u64, 0u64);
        // An iteration without records keeps the clock where the last one left it.
        let mut mission_ms = 0u64;
        let none = Iteration::default();
        for iteration in 0..=self.last {
            let this = self.iterations.get(&iteration).unwrap_or(&none);
            visited += this.first_visits;
            down += this.downs;
            total += this.moves;
            redundant += this.redundant_moves;
            let pct = (100.0 * visited.min(self.free_cells) as f64 / self.free_cells.max(1) as f64 * 100.0).round() / 100.0;
            let holder = this.token_holder.map(|r| r.0.to_string()).unwrap_or_default();
            mission_ms = mission_ms.max(this.mission_ms.unwrap_or(0));
            // `write!` into a String cannot fail.
            let _ = writeln!(
                text,
                "{iteration},{pct:.2},{visited},{},{holder},{},{},{total},{redundant},{mission_ms},{}",
                self.team.saturating_sub(down),
                this.moves,
                this.redundant_moves,
                this.paused_ms
            );
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use coord::grid::Cell;

    fn record(rank: u16, event: TraceEvent) -> TraceRecord {
        TraceRecord { t_ms: 0, rank: Some(Rank(rank)), event }
    }

    fn at(t_ms: u64, rank: Option<u16>, event: TraceEvent) -> TraceRecord {
        TraceRecord { t_ms, rank: rank.map(Rank), event }
    }

    fn moved(rank: u16, round: u64, redundant: bool) -> TraceRecord {
        record(rank, TraceEvent::Host(HostEvent::Moved { from: Cell::new(0, 0), to: Cell::new(0, 1), round, redundant }))
    }

    #[test]
    fn moves_count_in_the_iteration_they_are_tagged_with() {
        let mut timeline = Timeline::new(8, 2, 2, true);
        timeline.observe(&record(0, TraceEvent::Fast(FastEvent::TokenAccepted { seq: 1, round: 1, epoch: 0, from: Rank(1) })));
        timeline.observe(&moved(0, 1, false));
        timeline.observe(&record(1, TraceEvent::Fast(FastEvent::TokenAccepted { seq: 2, round: 1, epoch: 0, from: Rank(0) })));
        timeline.observe(&record(0, TraceEvent::Fast(FastEvent::TokenAccepted { seq: 3, round: 2, epoch: 0, from: Rank(1) })));
        // Robot 1's step of iteration 1 ends after iteration 2 began.
        timeline.observe(&moved(1, 1, true));
        timeline.observe(&moved(0, 2, false));
        timeline.observe(&record(1, TraceEvent::Host(HostEvent::Killed { round: 2, cell: None })));
        timeline.observe(&moved(0, 4, false));
        let csv = timeline.csv();
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(rows[1], "0,25.00,2,2,,0,0,0,0,0,0");
        assert_eq!(rows[2], "1,37.50,3,2,1,2,1,2,1,0,0");
        assert_eq!(rows[3], "2,50.00,4,1,0,1,0,3,1,0,0");
        assert_eq!(rows[4], "3,50.00,4,1,,0,0,3,1,0,0", "an iteration without records repeats the state");
        assert_eq!(rows[5], "4,62.50,5,1,,1,0,4,1,0,0");
        assert_eq!(rows.len(), 6);
    }

    #[test]
    fn other_algorithms_have_no_token_holder() {
        let mut timeline = Timeline::new(4, 1, 1, false);
        timeline.observe(&record(0, TraceEvent::Fast(FastEvent::TokenAccepted { seq: 1, round: 1, epoch: 0, from: Rank(0) })));
        timeline.observe(&moved(0, 1, false));
        assert_eq!(timeline.csv().lines().nth(2), Some("1,50.00,2,1,,1,0,1,0,0,0"));
    }

    #[test]
    fn the_mission_clock_stands_still_in_a_pause_and_rows_do_not_count_it() {
        let moved_at = |t_ms, round| {
            at(t_ms, Some(0), TraceEvent::Host(HostEvent::Moved { from: Cell::new(0, 0), to: Cell::new(0, 1), round, redundant: true }))
        };
        let mut timeline = Timeline::new(4, 1, 1, false);
        timeline.observe(&moved_at(100, 1));
        // Paused at 150 ms of mission time, resumed 1000 ms later; a kill in the pause is at
        // the pause's mission time.
        timeline.observe(&at(150, None, TraceEvent::Host(HostEvent::Paused { round: 2, mission_ms: 150 })));
        let mut clock = timeline.clock;
        assert!(clock.is_paused());
        assert_eq!(clock.observe(&moved_at(700, 2)), 150);
        timeline.observe(&at(1150, None, TraceEvent::Host(HostEvent::Resumed { round: 2, mission_ms: 150, paused_ms: 1000 })));
        timeline.observe(&moved_at(1250, 2));
        timeline.observe(&moved_at(1300, 3));
        let csv = timeline.csv();
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(rows[2], "1,25.00,1,1,,1,1,1,1,100,0");
        assert_eq!(rows[3], "2,25.00,1,1,,1,1,2,2,250,1000", "the pause's length counts in its iteration, not in the clock");
        assert_eq!(rows[4], "3,25.00,1,1,,1,1,3,3,300,0");
    }
}
