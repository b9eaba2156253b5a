//! A Puig robot: shares its sensing, keeps the team's map, and picks frontiers by eq. 4.9.

use std::collections::{BTreeMap, VecDeque};

use crate::coverage::cac::kmeans::squared_euclidean;
use crate::coverage::map::{CellState, CoverageMap};
use crate::coverage::node::{CoverageEvent, CoverageMessage, CoverageNode, NodeEvent, NodeOutput, Peer, RobotSetup, WORLD_COUNTS_ROUND};
use crate::coverage::paths::FlatSearch;
use crate::coverage::puig::{line_blocked, tenths, Message, Params, RegionAssignment, TENTHS};
use crate::coverage::{BodyCommand, Rank, SenseReading};
use crate::grid::{Cell, GridSize};
use crate::time::Millis;

/// The robot's region, ready for eq. 4.9: for every grid cell, the region cell nearest to it.
#[derive(Debug, Clone)]
struct Region {
    nearest: Vec<Cell>,
}

impl Region {
    /// The cells nearest (Euclidean, ties to the lower index) to `centroids[index]`, then a
    /// breadth-first sweep of the whole grid from them that hands each cell its nearest one.
    fn new(size: GridSize, centroids: &[Cell], index: usize) -> Option<Self> {
        centroids.get(index)?;
        let count = size.cell_count();
        let mut nearest: Vec<Option<Cell>> = vec![None; count];
        let mut layer = Vec::new();
        for (idx, slot) in nearest.iter_mut().enumerate() {
            let cell = size.cell_at(idx);
            let owner = centroids.iter().enumerate().min_by_key(|(j, c)| (squared_euclidean(**c, cell), *j)).map(|(j, _)| j);
            if owner == Some(index) {
                *slot = Some(cell);
                layer.push(cell);
            }
        }
        while !layer.is_empty() {
            let mut next_layer = Vec::new();
            for cell in layer {
                let Some(source) = nearest[size.index(cell)] else { continue };
                for next in size.neighbours(cell) {
                    let idx = size.index(next);
                    if nearest[idx].is_none() {
                        nearest[idx] = Some(source);
                        next_layer.push(next);
                    }
                }
            }
            layer = next_layer;
        }
        Some(Self { nearest: nearest.into_iter().enumerate().map(|(idx, c)| c.unwrap_or(size.cell_at(idx))).collect() })
    }
}

/// A Puig robot.
#[derive(Debug)]
pub struct Robot {
    rank: Rank,
    team: Vec<Rank>,
    size: GridSize,
    params: Params,
    map: CoverageMap,
    at: Option<Cell>,
    moving: bool,
    target: Option<Cell>,
    /// The target must be chosen again (a new assignment arrived).
    reselect: bool,
    /// The latest target each peer announced.
    peer_targets: BTreeMap<Rank, Cell>,
    epoch: u64,
    region: Option<Region>,
    /// Robots assigned inaccessible regions (they have precedence).
    inaccessible: BTreeMap<Rank, bool>,
    goal: Option<Cell>,
    finished: bool,
    done_reported: bool,
    outputs: VecDeque<NodeOutput>,
    /// The path search's buffers, kept between moves.
    search: FlatSearch,
}

impl Robot {
    /// A robot at start-up.
    pub fn new(setup: &RobotSetup) -> Self {
        Self {
            rank: setup.rank,
            team: setup.team.clone(),
            size: setup.size,
            params: setup.params.puig.clone(),
            map: CoverageMap::new(setup.size),
            at: None,
            moving: false,
            target: None,
            reselect: false,
            peer_targets: BTreeMap::new(),
            epoch: 0,
            region: None,
            inaccessible: BTreeMap::new(),
            goal: None,
            finished: false,
            done_reported: false,
            outputs: VecDeque::new(),
            search: FlatSearch::default(),
        }
    }

    /// The robot's map.
    pub fn map(&self) -> &CoverageMap {
        &self.map
    }

    /// The frontier it is heading for.
    pub fn target(&self) -> Option<Cell> {
        self.target
    }

    fn broadcast(&mut self, message: Message) {
        for peer in &self.team {
            if *peer != self.rank {
                self.outputs.push_back(NodeOutput::Send { to: Peer::Robot(*peer), message: CoverageMessage::Puig(message.clone()) });
            }
        }
        self.outputs.push_back(NodeOutput::Send { to: Peer::Central, message: CoverageMessage::Puig(message) });
    }

    fn event(&mut self, event: CoverageEvent) {
        self.outputs.push_back(NodeOutput::Event(NodeEvent::Coverage(event)));
    }

    /// Whether `rank` goes before this robot when both want the same frontier: robots with an
    /// inaccessible region first, then lower ranks.
    fn yields_to(&self, rank: Rank) -> bool {
        let key = |r: Rank| (!self.inaccessible.get(&r).copied().unwrap_or(false), r);
        key(rank) < key(self.rank)
    }

    /// Eq. 4.9's penalty for frontier `f` beyond the path length, in tenths of a cell.
    fn penalty(&self, f: Cell) -> u64 {
        let mut penalty = 0;
        if let Some(region) = &self.region {
            let nc = region.nearest[self.size.index(f)];
            if nc != f {
                penalty += tenths(f, nc);
                if line_blocked(&self.map, f, nc) {
                    penalty += u64::from(self.params.rho1) * TENTHS;
                }
            }
        }
        if self.peer_targets.values().any(|t| *t == f) {
            penalty += u64::from(self.params.rho2) * TENTHS;
        }
        penalty
    }

    /// Eq. 4.9: the reachable frontier of least cost (ties: the smaller cell). A breadth-first
    /// search by layers that stops once the path length alone exceeds the best cost found.
    fn select_target(&self) -> Option<Cell> {
        let at = self.at?;
        let size = self.size;
        let cells = self.params.path_cells();
        let passable = |c: Cell| c == at || cells.admits(self.map.state(c));
        let mut seen = vec![false; size.cell_count()];
        seen[size.index(at)] = true;
        let mut layer = vec![at];
        let mut depth: u64 = 0;
        let mut best: Option<(u64, Cell)> = None;
        while !layer.is_empty() {
            if best.is_some_and(|(cost, _)| depth * TENTHS > cost) {
                break;
            }
            for cell in &layer {
                if self.map.state(*cell) == CellState::Frontier {
                    let cost = depth * TENTHS + self.penalty(*cell);
                    if best.is_none_or(|b| (cost, *cell) < b) {
                        best = Some((cost, *cell));
                    }
                }
            }
            let mut next_layer = Vec::new();
            for cell in layer {
                for next in size.steps(cell, &passable) {
                    let idx = size.index(next);
                    if !seen[idx] {
                        seen[idx] = true;
                        next_layer.push(next);
                    }
                }
            }
            layer = next_layer;
            depth += 1;
        }
        best.map(|(_, c)| c)
    }

    /// Keeps or replaces the target, then steps towards it. Returns whether the target changed.
    fn decide(&mut self) -> bool {
        if self.moving || self.at.is_none() {
            return false;
        }
        let before = self.target;
        if let Some(t) = self.target {
            let contested = self.peer_targets.iter().any(|(r, c)| *c == t && self.yields_to(*r));
            if self.map.state(t) != CellState::Frontier || self.reselect || contested {
                self.target = None;
            }
        }
        self.reselect = false;
        for _ in 0..2 {
            if self.target.is_none() {
                self.target = self.select_target();
            }
            let (Some(at), Some(target)) = (self.at, self.target) else { break };
            if let Some(next) = self.search.first_step(&self.map, at, target, self.params.path_cells()) {
                self.finished = false;
                if self.goal != Some(target) {
                    self.goal = Some(target);
                    self.event(CoverageEvent::GoalSet { cell: Some(target) });
                }
                self.outputs.push_back(NodeOutput::Body(BodyCommand::MoveTo { cell: next, round: WORLD_COUNTS_ROUND }));
                self.moving = true;
                return self.target != before;
            }
            self.target = None;
        }
        self.target = None;
        if self.goal.is_some() {
            self.goal = None;
            self.event(CoverageEvent::GoalSet { cell: None });
        }
        // No reachable frontier in the team's map: stop until a peer's sensing brings one.
        self.finished = true;
        if !self.done_reported {
            self.done_reported = true;
            self.event(CoverageEvent::Done);
        }
        self.target != before
    }

    fn adopt_regions(&mut self, epoch: u64, centroids: &[Cell], assignment: &[RegionAssignment]) {
        if epoch <= self.epoch {
            return;
        }
        self.epoch = epoch;
        let mine = assignment.iter().find(|a| a.rank == self.rank);
        self.region = mine.and_then(|a| a.region).and_then(|index| Region::new(self.size, centroids, usize::from(index)));
        self.inaccessible = assignment.iter().map(|a| (a.rank, !a.accessible)).collect();
        // Robots left out of the assignment are presumed dead: their targets no longer count.
        self.peer_targets.retain(|rank, _| assignment.iter().any(|a| a.rank == *rank));
        self.reselect = true;
    }
}

impl CoverageNode for Robot {
    fn handle_start(&mut self, _now: Millis) {
        self.moving = true;
        self.outputs.push_back(NodeOutput::Body(BodyCommand::Sense));
    }

    fn handle_body_report(&mut self, _now: Millis, reading: SenseReading) {
        if !self.size.contains(reading.at) {
            return;
        }
        self.moving = false;
        self.at = Some(reading.at);
        self.map.integrate_sensing(&reading);
        self.decide();
        self.broadcast(Message::Sensed { reading, target: self.target });
    }

    fn handle_message(&mut self, _now: Millis, from: Peer, message: CoverageMessage) {
        let CoverageMessage::Puig(message) = message else { return };
        match (from, message) {
            (Peer::Robot(rank), Message::Sensed { reading, target }) if rank != self.rank => {
                if !self.size.contains(reading.at) {
                    return;
                }
                self.map.integrate_sensing(&reading);
                match target {
                    Some(t) => self.peer_targets.insert(rank, t),
                    None => self.peer_targets.remove(&rank),
                };
            }
            (Peer::Robot(rank), Message::Target { target }) if rank != self.rank => {
                match target {
                    Some(t) => self.peer_targets.insert(rank, t),
                    None => self.peer_targets.remove(&rank),
                };
            }
            (Peer::Central, Message::Regions { epoch, centroids, assignment }) => self.adopt_regions(epoch, &centroids, &assignment),
            _ => return,
        }
        // An idle robot reconsiders at once; a moving one at its next sensing.
        if !self.moving && self.at.is_some() && self.decide() {
            self.broadcast(Message::Target { target: self.target });
        }
    }

    fn poll_output(&mut self) -> Option<NodeOutput> {
        self.outputs.pop_front()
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
    fn planning_through_unknown_cells_takes_the_short_way_to_the_target() {
        let first_move = |plan_through_unknown: bool| {
            let map = shortcut_map();
            let mut setup = robot_setup(0, 1, map.size());
            setup.params.puig.plan_through_unknown = plan_through_unknown;
            let mut robot = Robot::new(&setup);
            robot.map = map;
            robot.at = Some(SHORTCUT_AT);
            robot.target = Some(SHORTCUT_TARGET);
            robot.decide();
            moves(&drain(&mut robot))
        };
        assert_eq!(first_move(false), vec![Cell::new(1, 0)]);
        assert_eq!(first_move(true), vec![Cell::new(2, 1)]);
    }
}
