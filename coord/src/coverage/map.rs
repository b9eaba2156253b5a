//! A robot's local instance of the coverage map: a thresholded occupancy grid with the states of
//! thesis 5.6.4 (visited, flagged, unvisited, frontier, occupied).
//!
//! "Unvisited" in the thesis is a cell nobody has sensed yet; here it is [`CellState::Unknown`].
//! A frontier is a cell known to be free that nobody has visited; a flagged cell is a frontier
//! allotted to one robot.

use serde::{Deserialize, Serialize};

use super::{Rank, SenseReading};
use crate::grid::{Cell, GridSize};

/// The state of one cell in a robot's local map (thesis 5.6.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
pub enum CellState {
    /// Not sensed by anyone yet ("unvisited" in the thesis).
    #[default]
    Unknown,
    /// Sensed as an obstacle.
    Occupied,
    /// Sensed as free, not visited, not allotted.
    Frontier,
    /// A frontier allotted to the robot of this rank.
    Flagged(Rank),
    /// Visited by some robot.
    Visited,
}

impl CellState {
    /// Whether a robot may plan a path through a cell in this state. Unknown cells are treated as
    /// blocked: a robot only plans over cells someone has sensed.
    pub fn is_known_free(self) -> bool {
        matches!(self, CellState::Frontier | CellState::Flagged(_) | CellState::Visited)
    }
}

/// One changed cell, as carried by the token (thesis eq. 5.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CellUpdate {
    /// The cell.
    pub cell: Cell,
    /// Its new state.
    pub state: CellState,
}

/// A robot's local map.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CoverageMap {
    size: GridSize,
    cells: Vec<CellState>,
}

impl CoverageMap {
    /// An all-unknown map of `size`.
    pub fn new(size: GridSize) -> Self {
        Self { size, cells: vec![CellState::Unknown; size.cell_count()] }
    }

    /// A map from a row-major state vector, if its length matches `size`.
    pub fn from_cells(size: GridSize, cells: Vec<CellState>) -> Option<Self> {
        (cells.len() == size.cell_count()).then_some(Self { size, cells })
    }

    /// The grid's dimensions.
    pub fn size(&self) -> GridSize {
        self.size
    }

    /// Row-major cell states.
    pub fn cells(&self) -> &[CellState] {
        &self.cells
    }

    /// The state of `cell`; cells outside the grid read as [`CellState::Occupied`].
    pub fn state(&self, cell: Cell) -> CellState {
        if self.size.contains(cell) {
            self.cells[self.size.index(cell)]
        } else {
            CellState::Occupied
        }
    }

    /// Sets `cell` to `state`; cells outside the grid are ignored, since they come from peers
    /// and a bad update must not panic the node.
    pub fn set(&mut self, cell: Cell, state: CellState) {
        if self.size.contains(cell) {
            let idx = self.size.index(cell);
            self.cells[idx] = state;
        }
    }

    /// Records a sensing ([`sensing_writes`]).
    pub fn integrate_sensing(&mut self, reading: &SenseReading) {
        for (cell, state) in sensing_writes(self.size, reading, |cell| self.state(cell)) {
            self.set(cell, state);
        }
    }

    /// Overwrites cells with the states carried by a token.
    pub fn apply(&mut self, updates: &[CellUpdate]) {
        for update in updates {
            self.set(update.cell, update.state);
        }
    }

    /// The cells whose state differs from `earlier` (the exclusive-or of eq. 5.2), in row-major
    /// order. `earlier` must have the same size.
    pub fn diff_since(&self, earlier: &CoverageMap) -> Vec<CellUpdate> {
        self.cells
            .iter()
            .zip(earlier.cells.iter())
            .enumerate()
            .filter(|(_, (now, then))| now != then)
            .map(|(idx, (now, _))| CellUpdate { cell: self.size.cell_at(idx), state: *now })
            .collect()
    }

    /// Turns every cell flagged by a rank that `keep` rejects back into a frontier (thesis 5.7.2:
    /// the cells chosen by failed robots are assumed unvisited). Returns how many were cleared.
    pub fn clear_flags_except(&mut self, keep: impl Fn(Rank) -> bool) -> usize {
        let mut cleared = 0;
        for state in &mut self.cells {
            if let CellState::Flagged(rank) = *state {
                if !keep(rank) {
                    *state = CellState::Frontier;
                    cleared += 1;
                }
            }
        }
        cleared
    }

    /// Whether any frontier, allotted or not, remains.
    pub fn has_open_frontiers(&self) -> bool {
        self.cells.iter().any(|s| matches!(s, CellState::Frontier | CellState::Flagged(_)))
    }

    /// The loop condition of Algorithm 5.2: whether some frontier is still allotted, or some
    /// unallotted frontier can be reached from a visited cell over known-free cells.
    ///
    /// Every free cell that a visited cell can truly reach has a reachable frontier on the way
    /// (the first unvisited cell of the path is a sensed neighbour of a visited one), so once
    /// this is false nothing reachable is left, even though unreachable frontiers may remain.
    pub fn has_reachable_frontiers(&self) -> bool {
        if self.cells.iter().any(|s| matches!(s, CellState::Flagged(_))) {
            return true;
        }
        let size = self.size;
        let passable = |c: Cell| self.state(c).is_known_free();
        let mut seen: Vec<bool> = self.cells.iter().map(|s| *s == CellState::Visited).collect();
        let mut stack: Vec<Cell> = (0..self.cells.len()).filter(|i| seen[*i]).map(|i| size.cell_at(i)).collect();
        while let Some(cell) = stack.pop() {
            for next in size.steps(cell, &passable) {
                let idx = size.index(next);
                if seen[idx] {
                    continue;
                }
                if self.cells[idx] == CellState::Frontier {
                    return true;
                }
                seen[idx] = true;
                stack.push(next);
            }
        }
        false
    }

    /// All unallotted frontier cells, in row-major order.
    pub fn frontiers(&self) -> impl Iterator<Item = Cell> + '_ {
        self.cells.iter().enumerate().filter(|(_, s)| **s == CellState::Frontier).map(|(idx, _)| self.size.cell_at(idx))
    }
}

impl GridSize {
    /// Pairs each in-grid neighbour of a reading's cell with whether it was sensed free.
    pub fn neighbours_with_reading(self, reading: &SenseReading) -> impl Iterator<Item = (Cell, bool)> + '_ {
        let at = reading.at;
        crate::grid::NEIGHBOUR_OFFSETS
            .into_iter()
            .zip(reading.neighbours)
            .filter_map(move |(offset, free)| Some((self.offset(at, offset)?, free?)))
    }
}

/// What a sensing writes into a map whose cells read `state` (thesis 5.6.5, the robot's own
/// updates): the robot's own cell becomes visited, free unknown neighbours become frontiers and
/// blocked neighbours become occupied. The one statement of the rule, for [`CoverageMap`] and for
/// FAST's change-tracking map.
pub fn sensing_writes(size: GridSize, reading: &SenseReading, state: impl Fn(Cell) -> CellState) -> Vec<(Cell, CellState)> {
    let mut writes = vec![(reading.at, CellState::Visited)];
    for (cell, free) in size.neighbours_with_reading(reading) {
        match (free, state(cell)) {
            (true, CellState::Unknown) => writes.push((cell, CellState::Frontier)),
            (false, _) => writes.push((cell, CellState::Occupied)),
            _ => {}
        }
    }
    writes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensing_marks_visited_frontiers_and_obstacles() {
        let size = GridSize { height: 3, width: 3 };
        let mut map = CoverageMap::new(size);
        let mut neighbours = [Some(true); 8];
        neighbours[0] = Some(false);
        map.integrate_sensing(&SenseReading { at: Cell::new(1, 1), neighbours });
        assert_eq!(map.state(Cell::new(1, 1)), CellState::Visited);
        assert_eq!(map.state(Cell::new(0, 1)), CellState::Occupied);
        assert_eq!(map.state(Cell::new(0, 0)), CellState::Frontier);
        assert_eq!(map.frontiers().count(), 7);
    }

    #[test]
    fn diff_is_exactly_the_changed_cells() {
        let size = GridSize { height: 4, width: 4 };
        let before = CoverageMap::new(size);
        let mut after = before.clone();
        after.set(Cell::new(2, 3), CellState::Flagged(Rank(1)));
        after.set(Cell::new(0, 0), CellState::Visited);
        let diff = after.diff_since(&before);
        assert_eq!(diff.len(), 2);
        let mut replayed = before.clone();
        replayed.apply(&diff);
        assert_eq!(replayed, after);
    }

    #[test]
    fn a_frontier_touched_only_diagonally_between_obstacles_is_not_reachable() {
        // The centre (1,1) is free but its four orthogonal neighbours are obstacles: sensed from
        // a corner, it is a frontier nobody can step to.
        let size = GridSize { height: 3, width: 3 };
        let mut map = CoverageMap::new(size);
        for c in [Cell::new(0, 1), Cell::new(1, 0), Cell::new(1, 2), Cell::new(2, 1)] {
            map.set(c, CellState::Occupied);
        }
        for c in [Cell::new(0, 0), Cell::new(0, 2), Cell::new(2, 0), Cell::new(2, 2)] {
            map.set(c, CellState::Visited);
        }
        map.set(Cell::new(1, 1), CellState::Frontier);
        assert!(map.has_open_frontiers());
        assert!(!map.has_reachable_frontiers());
        // A reachable frontier, or any flag, keeps the mission going.
        map.set(Cell::new(1, 2), CellState::Frontier);
        assert!(map.has_reachable_frontiers());
        map.set(Cell::new(1, 2), CellState::Occupied);
        map.set(Cell::new(1, 1), CellState::Flagged(Rank(0)));
        assert!(map.has_reachable_frontiers());
    }

    #[test]
    fn clearing_flags_keeps_the_living() {
        let size = GridSize { height: 1, width: 3 };
        let mut map = CoverageMap::new(size);
        map.set(Cell::new(0, 0), CellState::Flagged(Rank(0)));
        map.set(Cell::new(0, 1), CellState::Flagged(Rank(1)));
        assert_eq!(map.clear_flags_except(|r| r == Rank(0)), 1);
        assert_eq!(map.state(Cell::new(0, 1)), CellState::Frontier);
        assert_eq!(map.state(Cell::new(0, 0)), CellState::Flagged(Rank(0)));
    }
}
