//! CAC's robot, Algorithm 4.2 (*CAC_Robot*).

use std::cell::RefCell;
use std::collections::VecDeque;

use crate::coverage::cac::{merge_map, CycleStage, MapDelta, Message, Params};
use crate::coverage::map::{CellState, CoverageMap};
use crate::coverage::node::{CoverageEvent, CoverageMessage, CoverageNode, NodeEvent, NodeOutput, Peer, RobotSetup, WORLD_COUNTS_ROUND};
use crate::coverage::paths::FlatSearch;
use crate::coverage::{BodyCommand, Rank, SenseReading};
use crate::grid::{Cell, GridSize};
use crate::time::Millis;

/// Where the robot is in Algorithm 4.2.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Before the first sensing.
    Starting,
    /// Map sent; waiting for an allocation (lines 1-2 and 4). `roaming` once the planner is
    /// late: the robot then heads for the nearest frontier it knows.
    AwaitingAllocation { roaming: bool },
    /// Covering the allotted and extended lists (lines 7-26).
    Allotted,
    /// Completion sent; bonus list, then nearest visible frontiers (lines 28-47).
    Bonus,
    /// Termination received.
    Terminated,
}

/// Which list the chosen cell came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source {
    /// allottedList or extendedList (lines 8-14).
    Cluster,
    /// bonusList (line 30): newly discovered frontiers join the list while heading there.
    Bonus,
    /// The nearest frontier visible (line 39, and roaming).
    Visible,
}

/// A cell list of Algorithm 4.2 with a membership mask, so that "is f next to a cell of
/// allottedList" costs eight lookups.
#[derive(Debug, Clone, Default)]
struct CellList {
    cells: Vec<Cell>,
    mask: Vec<bool>,
}

impl CellList {
    fn new(size: GridSize) -> Self {
        Self { cells: Vec::new(), mask: vec![false; size.cell_count()] }
    }

    fn from_cells(size: GridSize, cells: &[Cell]) -> Self {
        let mut list = Self::new(size);
        for c in cells {
            list.append(size, *c);
        }
        list
    }

    fn contains(&self, size: GridSize, cell: Cell) -> bool {
        size.contains(cell) && self.mask[size.index(cell)]
    }

    /// Appends `cell` unless it is outside the grid or listed already.
    fn append(&mut self, size: GridSize, cell: Cell) {
        if size.contains(cell) && !self.mask[size.index(cell)] {
            self.mask[size.index(cell)] = true;
            self.cells.push(cell);
        }
    }
}

/// A CAC robot.
#[derive(Debug)]
pub struct Robot {
    rank: Rank,
    size: GridSize,
    params: Params,
    map: CoverageMap,
    /// The last global map adopted: the planner knows at least this much, so map reports carry
    /// only what differs from it.
    baseline: CoverageMap,
    at: Option<Cell>,
    phase: Phase,
    /// The activation of the allocation held (0: none yet).
    activation: u64,
    /// The activation whose endActivation was last answered with a map.
    reported: Option<u64>,
    allotted: CellList,
    extended: CellList,
    bonus: CellList,
    chosen: Option<(Cell, Source)>,
    /// A body command is out and its report has not come back.
    moving: bool,
    /// endActivation arrived during a move: send the map once the move's sensing is in
    /// (lines 34-36 and 42-44 break after the move).
    end_requested: Option<u64>,
    heartbeat_due: Option<Millis>,
    planner_due: Option<Millis>,
    goal: Option<Cell>,
    finished: bool,
    done_reported: bool,
    outputs: VecDeque<NodeOutput>,
    /// The breadth-first searches' buffers, kept between moves (a search costs what it
    /// explores, not a grid's allocation). In a cell because the choices are made from `&self`.
    search: RefCell<FlatSearch>,
}

impl Robot {
    /// A robot at start-up.
    pub fn new(setup: &RobotSetup) -> Self {
        let size = setup.size;
        Self {
            rank: setup.rank,
            size,
            params: setup.params.cac.clone(),
            map: CoverageMap::new(size),
            baseline: CoverageMap::new(size),
            at: None,
            phase: Phase::Starting,
            activation: 0,
            reported: None,
            allotted: CellList::new(size),
            extended: CellList::new(size),
            bonus: CellList::new(size),
            chosen: None,
            moving: false,
            end_requested: None,
            heartbeat_due: None,
            planner_due: None,
            goal: None,
            finished: false,
            done_reported: false,
            outputs: VecDeque::new(),
            search: RefCell::new(FlatSearch::default()),
        }
    }

    /// This robot's rank.
    pub fn rank(&self) -> Rank {
        self.rank
    }

    /// The robot's map.
    pub fn map(&self) -> &CoverageMap {
        &self.map
    }

    /// allottedList, extendedList and bonusList, for tests.
    #[cfg(test)]
    pub(super) fn lists(&self) -> (&[Cell], &[Cell], &[Cell]) {
        (&self.allotted.cells, &self.extended.cells, &self.bonus.cells)
    }

    fn send(&mut self, message: Message) {
        self.outputs.push_back(NodeOutput::Send { to: Peer::Central, message: CoverageMessage::Cac(message) });
    }

    fn event(&mut self, event: CoverageEvent) {
        self.outputs.push_back(NodeOutput::Event(NodeEvent::Coverage(event)));
    }

    fn stage(&mut self, activation: u64, stage: CycleStage) {
        self.event(CoverageEvent::Cycle { activation, stage });
    }

    fn set_goal(&mut self, goal: Option<Cell>) {
        if self.goal != goal {
            self.goal = goal;
            self.event(CoverageEvent::GoalSet { cell: goal });
        }
    }

    fn finish(&mut self) {
        self.finished = true;
        self.set_goal(None);
        if !self.done_reported {
            self.done_reported = true;
            self.event(CoverageEvent::Done);
        }
    }

    fn is_visited(&self, cell: Cell) -> bool {
        self.map.state(cell) == CellState::Visited
    }

    /// The first nearest cell (shortest path, then row-major order) for which `candidate`
    /// holds, preferring among equally near ones those for which `preferred` holds.
    fn first_nearest(&self, candidate: impl Fn(Cell) -> bool, preferred: impl Fn(Cell) -> bool) -> Option<Cell> {
        // Breadth-first by layers over the cells a path may use, stopping at the first layer that
        // holds a candidate.
        let at = self.at?;
        let size = self.size;
        let cells = self.params.path_cells();
        let states = self.map.cells();
        let at_idx = size.index(at);
        let free = |idx: usize| idx == at_idx || cells.admits(states[idx]);
        let is_candidate = |idx: usize| candidate(size.cell_at(idx));
        let mut search = self.search.borrow_mut();
        search.run(size, at_idx, u32::MAX, &free, &is_candidate);
        let (order, lengths) = (search.order(), search.lengths());
        let depth = order.iter().filter(|idx| is_candidate(**idx)).map(|idx| lengths[*idx]).min()?;
        order
            .iter()
            .filter(|idx| lengths[**idx] == depth && is_candidate(**idx))
            .map(|idx| size.cell_at(*idx))
            .min_by_key(|c| (!preferred(*c), *c))
    }

    /// Lines 7-14: the nearest unvisited cell of allottedList or extendedList, allottedList
    /// winning ties.
    fn choose_from_cluster(&self) -> Option<Cell> {
        let size = self.size;
        let unvisited = |c: Cell| self.map.state(c) != CellState::Visited;
        // Without a candidate anywhere the search below would visit every reachable cell to
        // find none; the lists are short, the map is not.
        if !self.allotted.cells.iter().chain(&self.extended.cells).any(|c| unvisited(*c)) {
            return None;
        }
        self.first_nearest(
            |c| unvisited(c) && (self.allotted.contains(size, c) || self.extended.contains(size, c)),
            |c| self.allotted.contains(size, c),
        )
    }

    /// Line 30: the nearest unvisited cell of bonusList.
    fn choose_from_bonus(&self) -> Option<Cell> {
        let size = self.size;
        if self.bonus.cells.iter().all(|c| self.is_visited(*c)) {
            return None;
        }
        self.first_nearest(|c| self.map.state(c) != CellState::Visited && self.bonus.contains(size, c), |_| true)
    }

    /// Line 39: the nearest frontier visible in the robot's map.
    fn choose_visible(&self) -> Option<Cell> {
        // A scan of the map is far cheaper than a search that finds nothing.
        self.map.frontiers().next()?;
        self.first_nearest(|c| self.map.state(c) == CellState::Frontier, |_| true)
    }

    /// Makes the robot's next move, or leaves it standing when it has nothing to do.
    fn decide(&mut self, now: Millis) {
        if self.moving || self.at.is_none() {
            return;
        }
        // A chosen cell is kept until visited (lines 15 and 31); every pick below is reachable,
        // so at most a few rounds of this loop run.
        for _ in 0..4 {
            if let Some((cell, _)) = self.chosen {
                if !self.is_visited(cell) && self.step_towards(cell) {
                    return;
                }
                self.chosen = None;
            }
            let pick = match self.phase {
                Phase::Starting | Phase::Terminated => return,
                Phase::AwaitingAllocation { roaming: false } => {
                    self.set_goal(None);
                    return;
                }
                Phase::AwaitingAllocation { roaming: true } => match self.choose_visible() {
                    Some(cell) => (cell, Source::Visible),
                    None => {
                        // Nothing left in this robot's map and no planner answering: stop, but
                        // keep listening for an allocation.
                        self.finish();
                        return;
                    }
                },
                Phase::Allotted => match self.choose_from_cluster() {
                    Some(cell) => (cell, Source::Cluster),
                    None => {
                        self.complete(now);
                        continue;
                    }
                },
                Phase::Bonus => match self.choose_from_bonus() {
                    Some(cell) => (cell, Source::Bonus),
                    None => match self.choose_visible() {
                        Some(cell) => (cell, Source::Visible),
                        None => {
                            // Lines 28-47 with nothing to do: wait for endActivation.
                            self.set_goal(None);
                            return;
                        }
                    },
                },
            };
            self.chosen = Some(pick);
        }
    }

    /// One move towards `target` (lines 16, 32, 41). False if no path is known.
    fn step_towards(&mut self, target: Cell) -> bool {
        let Some(at) = self.at else { return false };
        let Some(next) = self.search.get_mut().first_step(&self.map, at, target, self.params.path_cells()) else { return false };
        self.set_goal(Some(target));
        self.outputs.push_back(NodeOutput::Body(BodyCommand::MoveTo { cell: next, round: WORLD_COUNTS_ROUND }));
        self.moving = true;
        true
    }

    /// Line 27: both lists are covered.
    fn complete(&mut self, _now: Millis) {
        if let Some(at) = self.at {
            self.send(Message::Completion { activation: self.activation, at });
            self.stage(self.activation, CycleStage::Completed);
        }
        self.phase = Phase::Bonus;
        self.heartbeat_due = None;
    }

    /// Line 48: send the map, then wait for the next allocation.
    fn report_map(&mut self, now: Millis, activation: u64) {
        let Some(at) = self.at else { return };
        let map = MapDelta::between(&self.map, &self.baseline);
        self.baseline = self.map.clone();
        self.send(Message::MapReport { activation, at, map });
        self.stage(activation, CycleStage::MapSent);
        self.reported = Some(activation);
        if self.phase != Phase::Terminated {
            self.phase = Phase::AwaitingAllocation { roaming: false };
            self.planner_due = Some(now.plus(self.params.planner_timeout_ms));
        }
        self.chosen = None;
        self.heartbeat_due = None;
        self.set_goal(None);
    }

    fn adopt_allocation(&mut self, now: Millis, activation: u64, allotted: &[Cell], map: Vec<CellState>) {
        if activation <= self.activation {
            return;
        }
        let Some(global) = CoverageMap::from_cells(self.size, map) else { return };
        let mut merged = global.clone();
        merge_map(&mut merged, &self.map);
        self.map = merged;
        self.baseline = global;
        self.activation = activation;
        self.allotted = CellList::from_cells(self.size, allotted);
        self.extended = CellList::new(self.size);
        self.bonus = CellList::new(self.size);
        self.chosen = None;
        self.end_requested = None;
        self.finished = false;
        self.planner_due = None;
        if self.at.is_some() || self.phase != Phase::Starting {
            self.phase = Phase::Allotted;
        }
        self.heartbeat_due = Some(now.plus(self.params.heartbeat_ms));
        self.stage(activation, CycleStage::Allocated);
        self.decide(now);
    }

    fn end_activation(&mut self, now: Millis, activation: u64) {
        if self.phase == Phase::Starting || self.reported.is_some_and(|r| r >= activation) {
            return;
        }
        self.stage(activation, CycleStage::EndHeard);
        if self.moving {
            self.end_requested = Some(activation);
        } else {
            self.report_map(now, activation);
        }
    }

    fn terminate(&mut self) {
        self.phase = Phase::Terminated;
        self.chosen = None;
        self.end_requested = None;
        self.heartbeat_due = None;
        self.planner_due = None;
        self.finish();
    }
}

impl CoverageNode for Robot {
    fn handle_start(&mut self, _now: Millis) {
        self.moving = true;
        self.outputs.push_back(NodeOutput::Body(BodyCommand::Sense));
    }

    fn handle_body_report(&mut self, now: Millis, reading: SenseReading) {
        if !self.size.contains(reading.at) {
            return;
        }
        self.moving = false;
        self.at = Some(reading.at);
        let discovered: Vec<Cell> = self
            .size
            .neighbours_with_reading(&reading)
            .filter(|(cell, free)| *free && self.map.state(*cell) == CellState::Unknown)
            .map(|(cell, _)| cell)
            .collect();
        self.map.integrate_sensing(&reading);
        let size = self.size;
        match self.phase {
            Phase::Starting => {
                // The first sensing goes to the planner as the map of activation 0; an
                // allocation that overtook it stands.
                let map = MapDelta::between(&self.map, &self.baseline);
                self.baseline = self.map.clone();
                self.send(Message::MapReport { activation: 0, at: reading.at, map });
                self.stage(0, CycleStage::MapSent);
                self.reported = Some(0);
                if self.activation > 0 {
                    self.phase = Phase::Allotted;
                } else {
                    self.phase = Phase::AwaitingAllocation { roaming: false };
                    self.planner_due = Some(now.plus(self.params.planner_timeout_ms));
                }
            }
            Phase::Allotted => {
                // Lines 17-24.
                for f in discovered {
                    if size.neighbours(f).any(|c| self.allotted.contains(size, c)) {
                        self.extended.append(size, f);
                    } else {
                        self.bonus.append(size, f);
                    }
                }
            }
            Phase::Bonus => {
                // Line 33, only while heading for a bonus cell.
                if matches!(self.chosen, Some((_, Source::Bonus))) {
                    for f in discovered {
                        self.bonus.append(size, f);
                    }
                }
            }
            Phase::AwaitingAllocation { .. } | Phase::Terminated => {}
        }
        if let Some(activation) = self.end_requested.take() {
            self.report_map(now, activation);
            return;
        }
        self.decide(now);
    }

    fn handle_message(&mut self, now: Millis, from: Peer, message: CoverageMessage) {
        let (Peer::Central, CoverageMessage::Cac(message)) = (from, message) else { return };
        match message {
            Message::Allocation { activation, allotted, map } => self.adopt_allocation(now, activation, &allotted, map),
            Message::EndActivation { activation } => self.end_activation(now, activation),
            Message::Terminate => self.terminate(),
            // Robot-to-planner messages sent to a robot are ignored.
            Message::Completion { .. } | Message::MapReport { .. } | Message::Working { .. } => {}
        }
    }

    fn handle_timeout(&mut self, now: Millis) {
        if self.heartbeat_due.is_some_and(|t| t <= now) {
            if self.phase == Phase::Allotted {
                self.send(Message::Working { activation: self.activation });
                self.heartbeat_due = Some(now.plus(self.params.heartbeat_ms.max(1)));
            } else {
                self.heartbeat_due = None;
            }
        }
        if self.planner_due.is_some_and(|t| t <= now) {
            self.planner_due = None;
            if self.phase == (Phase::AwaitingAllocation { roaming: false }) {
                self.phase = Phase::AwaitingAllocation { roaming: true };
                self.event(CoverageEvent::Note { what: "planner late: roaming to the nearest frontier".into() });
                self.decide(now);
            }
        }
    }

    fn poll_output(&mut self) -> Option<NodeOutput> {
        self.outputs.pop_front()
    }

    fn poll_timeout(&self) -> Option<Millis> {
        [self.heartbeat_due, self.planner_due].into_iter().flatten().min()
    }

    fn is_finished(&self) -> bool {
        self.finished
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coverage::testing::{drain, moves, robot_setup, shortcut_map, SHORTCUT_AT, SHORTCUT_TARGET};

    #[test]
    fn planning_through_unknown_cells_changes_the_nearest_allotted_cell_and_the_path() {
        // Allotted (1,4) and (2,4): (1,4) is nearer over known-free cells (7 steps against 8),
        // (2,4) through the unknown ones (4 against 5), and the path to it runs along row 2.
        let decide = |plan_through_unknown: bool| {
            let map = shortcut_map();
            let mut setup = robot_setup(0, 1, map.size());
            setup.params.cac.plan_through_unknown = plan_through_unknown;
            let mut robot = Robot::new(&setup);
            robot.map = map;
            robot.at = Some(SHORTCUT_AT);
            robot.allotted = CellList::from_cells(robot.size, &[Cell::new(1, 4), SHORTCUT_TARGET]);
            robot.phase = Phase::Allotted;
            let chosen = robot.choose_from_cluster();
            robot.decide(Millis(0));
            (chosen, moves(&drain(&mut robot)))
        };
        assert_eq!(decide(false), (Some(Cell::new(1, 4)), vec![Cell::new(1, 0)]));
        assert_eq!(decide(true), (Some(SHORTCUT_TARGET), vec![Cell::new(2, 1)]));
    }
}
