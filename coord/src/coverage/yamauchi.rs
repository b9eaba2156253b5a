//! Pure frontier exploration, Yamauchi 1998 (thesis 4.3.1), as a coverage baseline.
//!
//! Every robot keeps its own copy of the global grid map and greedily heads for the nearest
//! frontier (eq. 4.1: the frontier with the shortest path from the robot's cell over known-free
//! cells). It walks there one cell at a time, sensing its eight neighbours after every step. What
//! it senses goes into its own map at once and is broadcast to every teammate. What it *receives*
//! is only stored: a robot merges the stored observations into its map when it reaches its
//! destination, and only then picks the next frontier. Targets are not coordinated, so two
//! robots may head for the same frontier, and a robot keeps walking towards a frontier that a
//! teammate has meanwhile visited because it has not merged that news yet. That delayed merge is
//! the algorithm's source of redundancy in the thesis's comparison (4.9.2), and it is kept.
//!
//! Choices where the thesis is silent (also in docs/algorithms.md):
//! - Targets are single frontier cells ([`Target::Cell`]). With one-cell sensing, Yamauchi's
//!   clustering of frontier cells into sequences whose midpoints are the targets, and the
//!   dropping of short sequences, would leave cells uncovered; every frontier cell is a candidate
//!   instead. [`Params::target`] = [`Target::Centroid`] keeps the clustering without the
//!   dropping: frontier cells are grouped into 8-connected regions, each region's target is its
//!   member nearest (Euclidean) to the region's mean (the centroid itself may be an unknown or
//!   blocked cell, and a target must be a frontier for arrival to be defined), and the robot
//!   heads for the nearest such target by path length. Regions of one cell are kept, and a robot
//!   that can reach no region's target but some frontier cell heads for the nearest frontier cell
//!   (a region joined only diagonally may have its target beyond a corner the robot cannot cut),
//!   so nothing reachable is left uncovered.
//! - Path lengths are breadth-first step counts under the 8-connected, no-corner-cutting rule,
//!   over cells known free (Dijkstra on unit weights), as the thesis's account gives unknown
//!   cells infinite cost; [`Params::plan_through_unknown`] lets them cross unknown cells
//!   ([`PathCells`]). Ties between first steps go to the smallest (row, column).
//! - Ties between equally near frontiers ([`Params::tie_break`]) are broken by a uniform pick
//!   from the robot's own generator (seeded by the run's seed and the rank), not by the smallest
//!   cell. With the smallest cell, robots that step in lockstep fall into a chase: a robot one
//!   cell behind a teammate learns of the teammate's last step only after choosing its own, sees
//!   the same nearest frontiers, prefers the same one and trails the teammate cell by cell for
//!   the rest of the run (office, 2 robots: one of them made 2358 redundant moves out of 2393).
//!   That is an artefact of identical tie-breaks under synchronous steps, not of Yamauchi's
//!   method; [`TieBreak::Smallest`] keeps it available for comparison.
//! - An observation is the raw sensing (the cell stood on and its eight neighbours), so a
//!   receiver merges it exactly as its sender did; merging is order-independent.
//! - "Reaching the destination" includes the start: observations received before the first
//!   sensing are merged when the first frontier is chosen. More generally the stored
//!   observations are merged every time a new frontier is chosen, which is exactly when the
//!   robot has reached (or given up) its destination.
//! - Re-planning happens on arrival and when the goal cannot be reached any more (thesis cases
//!   (b) and (c)); the timed re-plan (a) is left out because goals are a few cells away.
//! - A robot is done when, after merging everything it has stored, no frontier can be reached
//!   from its cell. Its map then holds the sensing of every cell it marks visited, so this
//!   means the whole component it stands in is covered; it stops and ignores later messages.
//!
//! Fault tolerance needs nothing extra: no robot ever waits for another.

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::coverage::map::{CellState, CoverageMap};
use crate::coverage::node::{CoverageEvent, CoverageMessage, CoverageNode, NodeEvent, NodeOutput, Peer, RobotSetup, WORLD_COUNTS_ROUND};
use crate::coverage::paths::{FlatSearch, PathCells};
use crate::coverage::{BodyCommand, Rank, SenseReading};
use crate::grid::Cell;
use crate::time::Millis;

/// Messages of Yamauchi's algorithm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// The sender sensed at `reading.at` (which it has now visited) and saw its neighbours.
    Observation(SenseReading),
}

/// Parameters of Yamauchi's algorithm (4.3.1).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// How a robot breaks ties between equally near frontiers (eq. 4.1 does not say).
    /// Default [`TieBreak::Seeded`].
    pub tie_break: TieBreak,
    /// Which frontier cells are candidate targets. Default [`Target::Cell`].
    pub target: Target,
    /// Whether paths (eq. 4.1's nearest frontier and the path to it) may cross unknown cells
    /// ([`PathCells::NotKnownBlocked`]). Default false: the thesis's account of Yamauchi gives
    /// unknown cells infinite cost.
    pub plan_through_unknown: bool,
}

/// Which frontier cells a robot may choose as its target (`[params.yamauchi] target`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Target {
    /// Every frontier cell.
    #[default]
    Cell,
    /// One cell per 8-connected frontier region: the member nearest to the region's mean
    /// (Yamauchi 1998's region centroids).
    Centroid,
}

/// How ties between equally near frontiers are broken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TieBreak {
    /// A uniform pick from the robot's own generator, seeded by the run's seed and the rank.
    #[default]
    Seeded,
    /// The smallest (row, column): every robot prefers the same cell.
    Smallest,
}

/// Where a robot stands in its mission.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Waiting for the first sensing.
    Starting,
    /// Heading for a frontier (or about to choose one).
    Exploring,
    /// Nothing reachable is left.
    Done,
}

/// One robot running Yamauchi's pure frontier exploration.
#[derive(Debug)]
pub struct Robot {
    rank: Rank,
    /// Every teammate but this robot, in rank order.
    teammates: Vec<Rank>,
    /// The robot's local instance of the global grid map.
    map: CoverageMap,
    position: Option<Cell>,
    /// The frontier it is heading for.
    goal: Option<Cell>,
    /// Observations received from teammates, not yet merged (merged on arrival).
    received: Vec<SenseReading>,
    phase: Phase,
    tie_break: TieBreak,
    target: Target,
    /// Which cells its paths may use (`plan_through_unknown`).
    path_cells: PathCells,
    rng: ChaCha8Rng,
    /// Search buffers reused between steps.
    search: FlatSearch,
    outputs: VecDeque<NodeOutput>,
}

impl Robot {
    /// A robot at start-up.
    pub fn new(setup: &RobotSetup) -> Self {
        let mut teammates: Vec<Rank> = setup.team.iter().copied().filter(|r| *r != setup.rank).collect();
        teammates.sort();
        teammates.dedup();
        Self {
            rank: setup.rank,
            teammates,
            map: CoverageMap::new(setup.size),
            position: None,
            goal: None,
            received: Vec::new(),
            phase: Phase::Starting,
            tie_break: setup.params.yamauchi.tie_break,
            target: setup.params.yamauchi.target,
            path_cells: PathCells::through_unknown(setup.params.yamauchi.plan_through_unknown),
            // Each robot its own stream: the same seed must not make teammates pick alike.
            rng: ChaCha8Rng::seed_from_u64(setup.seed ^ u64::from(setup.rank.0).wrapping_mul(0x9E37_79B9_7F4A_7C15)),
            search: FlatSearch::default(),
            outputs: VecDeque::new(),
        }
    }

    /// This robot's rank.
    pub fn rank(&self) -> Rank {
        self.rank
    }

    /// The robot's local map (its own sensing and the observations merged so far).
    pub fn map(&self) -> &CoverageMap {
        &self.map
    }

    /// The frontier the robot is heading for.
    pub fn goal(&self) -> Option<Cell> {
        self.goal
    }

    /// How many received observations wait to be merged.
    pub fn stored_observations(&self) -> usize {
        self.received.len()
    }

    fn event(&mut self, event: CoverageEvent) {
        self.outputs.push_back(NodeOutput::Event(NodeEvent::Coverage(event)));
    }

    fn broadcast(&mut self, reading: SenseReading) {
        for &to in &self.teammates {
            self.outputs
                .push_back(NodeOutput::Send { to: Peer::Robot(to), message: CoverageMessage::Yamauchi(Message::Observation(reading)) });
        }
    }

    /// Merges every stored observation into the map (the robot has reached its destination).
    fn merge_received(&mut self) {
        for reading in std::mem::take(&mut self.received) {
            self.map.integrate_sensing(&reading);
        }
    }

    /// Eq. 4.1: the frontier nearest to `at` by path length; ties go to the smallest cell.
    fn nearest_frontier(&mut self, at: Cell) -> Option<Cell> {
        let size = self.map.size();
        if !size.contains(at) {
            return None;
        }
        let from = size.index(at);
        let states = self.map.cells();
        let cells = self.path_cells;
        let free = |idx: usize| idx == from || states.get(idx).is_some_and(|s| cells.admits(*s));
        let is_frontier = |idx: usize| states.get(idx) == Some(&CellState::Frontier);
        let mut nearest: Vec<usize> = match self.target {
            Target::Cell => {
                self.search.run(size, from, u32::MAX, &free, &is_frontier);
                // The search stopped after the first layer holding a frontier, so the frontiers
                // it reached all lie at the minimum length.
                self.search.order().iter().copied().filter(|idx| is_frontier(*idx)).collect()
            }
            Target::Centroid => {
                let targets = region_targets(&self.map);
                let is_target = |idx: usize| targets.binary_search(&idx).is_ok();
                self.search.run(size, from, u32::MAX, &free, &is_target);
                let reached: Vec<usize> = self.search.order().iter().copied().filter(|idx| is_target(*idx)).collect();
                if reached.is_empty() {
                    // Every region's target is out of reach, but a member of some region may not
                    // be: frontier cells touching only diagonally form one region, yet the
                    // no-corner-cutting rule can forbid that step. Fall back to the nearest
                    // frontier cell so no reachable frontier is left unvisited.
                    self.search.run(size, from, u32::MAX, &free, &is_frontier);
                    self.search.order().iter().copied().filter(|idx| is_frontier(*idx)).collect()
                } else {
                    reached
                }
            }
        };
        nearest.sort_unstable();
        let nearest: Vec<Cell> = nearest.into_iter().map(|idx| size.cell_at(idx)).collect();
        match self.tie_break {
            TieBreak::Smallest => nearest.first().copied(),
            TieBreak::Seeded => {
                if nearest.is_empty() {
                    None
                } else {
                    let pick = self.rng.random_range(0..nearest.len());
                    nearest.get(pick).copied()
                }
            }
        }
    }

    /// Chooses the next goal and takes one step towards it, or finishes.
    fn advance(&mut self) {
        let Some(at) = self.position else { return };
        if self.goal == Some(at) || self.goal.is_some_and(|g| self.map.state(g) != CellState::Frontier) {
            // Arrived (or the goal stopped being a frontier in this robot's own view).
            self.goal = None;
        }
        // Two rounds at most: a goal chosen on the current map is reachable on it.
        for _ in 0..2 {
            if self.goal.is_none() {
                self.merge_received();
                let chosen = self.nearest_frontier(at);
                let Some(goal) = chosen else {
                    self.finish();
                    return;
                };
                self.goal = Some(goal);
                self.event(CoverageEvent::GoalSet { cell: Some(goal) });
            }
            if let Some(step) = self.goal.and_then(|goal| self.search.first_step(&self.map, at, goal, self.path_cells)) {
                self.outputs.push_back(NodeOutput::Body(BodyCommand::MoveTo { cell: step, round: WORLD_COUNTS_ROUND }));
                return;
            }
            // The path is blocked: re-plan (thesis case (c)).
            self.goal = None;
        }
        self.finish();
    }

    fn finish(&mut self) {
        if self.phase != Phase::Done {
            self.phase = Phase::Done;
            self.goal = None;
            self.event(CoverageEvent::Done);
        }
    }
}

/// The target of every 8-connected region of frontier cells on `map`: the member with the
/// smallest squared Euclidean distance to the region's mean, ties to the smallest cell. Sorted
/// row-major indices. Hand-written: a flood fill over one cell state is shorter than adapting a
/// graph crate to the grid.
pub fn region_targets(map: &CoverageMap) -> Vec<usize> {
    let size = map.size();
    let states = map.cells();
    let mut seen = vec![false; size.cell_count()];
    let mut targets = Vec::new();
    let mut region = Vec::new();
    for start in 0..size.cell_count() {
        if seen[start] || states[start] != CellState::Frontier {
            continue;
        }
        seen[start] = true;
        region.clear();
        region.push(start);
        let mut head = 0;
        while let Some(&idx) = region.get(head) {
            head += 1;
            for next in size.neighbours(size.cell_at(idx)) {
                let next = size.index(next);
                if !seen[next] && states[next] == CellState::Frontier {
                    seen[next] = true;
                    region.push(next);
                }
            }
        }
        let count = region.len() as f64;
        let (rows, cols) =
            region.iter().map(|idx| size.cell_at(*idx)).fold((0.0, 0.0), |(r, c), cell| (r + f64::from(cell.row), c + f64::from(cell.col)));
        let mean = (rows / count, cols / count);
        let distance = |idx: usize| {
            let cell = size.cell_at(idx);
            (f64::from(cell.row) - mean.0).powi(2) + (f64::from(cell.col) - mean.1).powi(2)
        };
        // The region is never empty (it holds `start`); a strict comparison keeps the smallest.
        let mut best = start;
        for &idx in &region {
            if distance(idx) < distance(best) || (distance(idx) == distance(best) && idx < best) {
                best = idx;
            }
        }
        targets.push(best);
    }
    targets.sort_unstable();
    targets
}

impl CoverageNode for Robot {
    fn handle_start(&mut self, _now: Millis) {
        self.outputs.push_back(NodeOutput::Body(BodyCommand::Sense));
    }

    fn handle_body_report(&mut self, _now: Millis, reading: SenseReading) {
        if self.phase == Phase::Done || !self.map.size().contains(reading.at) {
            return;
        }
        self.phase = Phase::Exploring;
        self.position = Some(reading.at);
        // Its own impression goes into its map at once, and to every teammate.
        self.map.integrate_sensing(&reading);
        self.broadcast(reading);
        self.advance();
    }

    fn handle_message(&mut self, _now: Millis, from: Peer, message: CoverageMessage) {
        let (Peer::Robot(sender), CoverageMessage::Yamauchi(Message::Observation(reading))) = (from, message) else {
            return;
        };
        if self.phase == Phase::Done || !self.teammates.contains(&sender) || !self.map.size().contains(reading.at) {
            return;
        }
        // Stored, not merged: the robot uses it once it reaches its destination.
        self.received.push(reading);
    }

    fn poll_output(&mut self) -> Option<NodeOutput> {
        self.outputs.pop_front()
    }

    fn is_finished(&self) -> bool {
        self.phase == Phase::Done
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coverage::testing::{drain, moves, open_reading, robot_setup};
    use crate::grid::GridSize;

    /// A robot setup with the smallest-cell tie-break, so expected cells are easy to state.
    fn setup(rank: u16, team: u16, size: GridSize) -> RobotSetup {
        let mut setup = robot_setup(rank, team, size);
        setup.params.yamauchi.tie_break = TieBreak::Smallest;
        setup
    }

    fn observation(reading: SenseReading) -> CoverageMessage {
        CoverageMessage::Yamauchi(Message::Observation(reading))
    }

    #[test]
    fn planning_through_unknown_cells_takes_the_short_way_to_the_goal() {
        use crate::coverage::testing::{shortcut_map, SHORTCUT_AT, SHORTCUT_TARGET};
        let first_move = |plan_through_unknown: bool| {
            let mut setup = setup(0, 1, shortcut_map().size());
            setup.params.yamauchi.plan_through_unknown = plan_through_unknown;
            let mut robot = Robot::new(&setup);
            robot.map = shortcut_map();
            robot.position = Some(SHORTCUT_AT);
            robot.phase = Phase::Exploring;
            robot.goal = Some(SHORTCUT_TARGET);
            robot.advance();
            moves(&drain(&mut robot))
        };
        assert_eq!(first_move(false), vec![Cell::new(1, 0)]);
        assert_eq!(first_move(true), vec![Cell::new(2, 1)]);
    }

    #[test]
    fn senses_first_then_broadcasts_and_steps_to_the_smallest_nearest_frontier() {
        let size = GridSize { height: 3, width: 3 };
        let mut robot = Robot::new(&setup(0, 3, size));
        robot.handle_start(Millis(0));
        assert_eq!(drain(&mut robot), vec![NodeOutput::Body(BodyCommand::Sense)]);
        let reading = open_reading(size, Cell::new(1, 1));
        robot.handle_body_report(Millis(1), reading);
        let out = drain(&mut robot);
        let sends: Vec<Peer> = out
            .iter()
            .filter_map(|o| match o {
                NodeOutput::Send { to, message } if *message == observation(reading) => Some(*to),
                _ => None,
            })
            .collect();
        assert_eq!(sends, vec![Peer::Robot(Rank(1)), Peer::Robot(Rank(2))]);
        // All eight neighbours are one step away; (0,0) is the smallest.
        assert_eq!(moves(&out), vec![Cell::new(0, 0)]);
        assert_eq!(robot.goal(), Some(Cell::new(0, 0)));
    }

    #[test]
    fn seeded_ties_pick_among_the_nearest_and_differ_between_ranks() {
        let size = GridSize { height: 3, width: 3 };
        let first_goal = |rank: u16, seed: u64| {
            let mut setup = setup(rank, 8, size);
            setup.params.yamauchi.tie_break = TieBreak::Seeded;
            setup.seed = seed;
            let mut robot = Robot::new(&setup);
            robot.handle_start(Millis(0));
            robot.handle_body_report(Millis(1), open_reading(size, Cell::new(1, 1)));
            robot.goal()
        };
        let goals: Vec<Option<Cell>> = (0..8).map(|rank| first_goal(rank, 1)).collect();
        // Every pick is one of the eight equally near neighbours, reproducibly.
        assert!(goals.iter().all(|g| g.is_some_and(|c| c.is_neighbour(Cell::new(1, 1)))));
        assert_eq!(goals, (0..8).map(|rank| first_goal(rank, 1)).collect::<Vec<_>>());
        // The ranks do not all agree (which is what makes robots stop trailing each other).
        assert!(goals.iter().any(|g| *g != goals[0]));
    }

    /// A 1x10 corridor. Robot 1 has walked (0,1)..(0,4) and (0,6)..(0,8); robot 0 starts at
    /// (0,5), so the frontiers it knows of are (0,0) (5 steps) and (0,9) (4 steps).
    fn corridor_robot() -> (Robot, GridSize) {
        let size = GridSize { height: 1, width: 10 };
        let mut robot = Robot::new(&setup(0, 2, size));
        robot.handle_start(Millis(0));
        for col in (1..=4).chain(6..=8) {
            robot.handle_message(Millis(0), Peer::Robot(Rank(1)), observation(open_reading(size, Cell::new(0, col))));
        }
        drain(&mut robot);
        (robot, size)
    }

    #[test]
    fn observations_received_before_the_start_are_merged_at_the_first_choice() {
        let (mut robot, size) = corridor_robot();
        assert_eq!(robot.stored_observations(), 7);
        robot.handle_body_report(Millis(1), open_reading(size, Cell::new(0, 5)));
        assert_eq!(robot.stored_observations(), 0);
        assert_eq!(robot.goal(), Some(Cell::new(0, 9)));
        assert_eq!(moves(&drain(&mut robot)), vec![Cell::new(0, 6)]);
    }

    #[test]
    fn news_heard_on_the_way_waits_until_arrival() {
        let (mut robot, size) = corridor_robot();
        robot.handle_body_report(Millis(1), open_reading(size, Cell::new(0, 5)));
        drain(&mut robot);
        // Meanwhile robot 1 visits the goal (0,9).
        robot.handle_message(Millis(2), Peer::Robot(Rank(1)), observation(open_reading(size, Cell::new(0, 9))));
        assert_eq!(robot.stored_observations(), 1);
        assert_eq!(robot.map().state(Cell::new(0, 9)), CellState::Frontier);
        // Robot 0 does not know yet and walks on to it: the redundancy of 4.3.1.
        let mut walked = Vec::new();
        for col in 6..=9 {
            robot.handle_body_report(Millis(10 * u64::from(col)), open_reading(size, Cell::new(0, col)));
            walked.extend(moves(&drain(&mut robot)));
            if col < 9 {
                assert_eq!(robot.stored_observations(), 1, "merged before arriving at (0,{col})");
            }
        }
        // On arrival it merged the news and turned back to the one frontier left, (0,0).
        assert_eq!(robot.stored_observations(), 0);
        assert_eq!(robot.goal(), Some(Cell::new(0, 0)));
        assert_eq!(walked, vec![Cell::new(0, 7), Cell::new(0, 8), Cell::new(0, 9), Cell::new(0, 8)]);
    }

    #[test]
    fn merges_what_it_stored_before_declaring_done() {
        // A 1x3 corridor: robot 0 at (0,0), robot 1 already walked (0,1) and (0,2).
        let size = GridSize { height: 1, width: 3 };
        let mut robot = Robot::new(&setup(0, 2, size));
        robot.handle_start(Millis(0));
        robot.handle_body_report(Millis(1), open_reading(size, Cell::new(0, 0)));
        assert_eq!(moves(&drain(&mut robot)), vec![Cell::new(0, 1)]);
        for col in 1..=2 {
            robot.handle_message(Millis(2), Peer::Robot(Rank(1)), observation(open_reading(size, Cell::new(0, col))));
        }
        // On arrival at (0,1) its own map would still show (0,2) as a frontier; after merging it
        // knows the corridor is covered and stops without walking on.
        robot.handle_body_report(Millis(6), open_reading(size, Cell::new(0, 1)));
        let out = drain(&mut robot);
        assert!(moves(&out).is_empty());
        assert!(out.contains(&NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::Done))));
        assert!(robot.is_finished());
    }

    #[test]
    fn centroid_targets_send_the_robot_to_the_middle_of_a_frontier_region() {
        // A 1x9 corridor, all visited but the frontier run (0,4)..(0,8); the robot at (0,0).
        let size = GridSize { height: 1, width: 9 };
        let mut map = CoverageMap::new(size);
        for col in 0..9 {
            map.set(Cell::new(0, col), if col < 4 { CellState::Visited } else { CellState::Frontier });
        }
        assert_eq!(region_targets(&map), vec![6]);
        let chosen = |target: Target| {
            let mut setup = setup(0, 1, size);
            setup.params.yamauchi.target = target;
            let mut robot = Robot::new(&setup);
            robot.map = map.clone();
            robot.nearest_frontier(Cell::new(0, 0))
        };
        assert_eq!(chosen(Target::Cell), Some(Cell::new(0, 4)));
        assert_eq!(chosen(Target::Centroid), Some(Cell::new(0, 6)));
    }

    #[test]
    fn a_robot_that_can_reach_no_region_target_heads_for_a_frontier_cell() {
        // 3x3, '#' occupied, 'F' frontier, '.' visited; the robot at (2,0):
        //   # F #
        //   F # #
        //   . . .
        // The two frontiers touch diagonally, so they form one region, whose target is the
        // smaller of the two equally central cells, (0,1); no step reaches it (the diagonal from
        // (1,0) would cut the corners (0,0) and (1,1)). (1,0) is one step away.
        let size = GridSize { height: 3, width: 3 };
        let mut map = CoverageMap::new(size);
        for (row, line) in ["#F#", "F##", "..."].iter().enumerate() {
            for (col, ch) in line.chars().enumerate() {
                let state = match ch {
                    '#' => CellState::Occupied,
                    'F' => CellState::Frontier,
                    _ => CellState::Visited,
                };
                map.set(Cell::new(row as u16, col as u16), state);
            }
        }
        assert_eq!(region_targets(&map), vec![size.index(Cell::new(0, 1))]);
        let mut setup = setup(0, 1, size);
        setup.params.yamauchi.target = Target::Centroid;
        let mut robot = Robot::new(&setup);
        robot.map = map;
        assert_eq!(robot.nearest_frontier(Cell::new(2, 0)), Some(Cell::new(1, 0)));
    }

    #[test]
    fn every_frontier_region_gets_one_target() {
        // Two regions on a 3x3 map: the corner (0,0) alone, and the L of (0,2), (1,2), (2,2),
        // (2,1); the L's mean is (1.25, 1.75), nearest to (1,2).
        let size = GridSize { height: 3, width: 3 };
        let mut map = CoverageMap::new(size);
        for idx in 0..size.cell_count() {
            map.set(size.cell_at(idx), CellState::Visited);
        }
        for cell in [Cell::new(0, 0), Cell::new(0, 2), Cell::new(1, 2), Cell::new(2, 2), Cell::new(2, 1)] {
            map.set(cell, CellState::Frontier);
        }
        assert_eq!(region_targets(&map), vec![size.index(Cell::new(0, 0)), size.index(Cell::new(1, 2))]);
    }

    #[test]
    fn ignores_foreign_and_out_of_grid_messages() {
        let size = GridSize { height: 2, width: 2 };
        let mut robot = Robot::new(&setup(0, 2, size));
        let outside = SenseReading { at: Cell::new(5, 5), neighbours: [Some(true); 8] };
        robot.handle_message(Millis(0), Peer::Robot(Rank(1)), observation(outside));
        robot.handle_message(Millis(0), Peer::Central, observation(open_reading(size, Cell::new(0, 0))));
        assert_eq!(robot.stored_observations(), 0);
    }
}
