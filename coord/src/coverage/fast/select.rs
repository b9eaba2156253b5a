//! SelectNextTarget (thesis Algorithm 5.3, section 5.6.3) and the one-cell move of the remainder
//! section (Algorithm 5.2, line 19).
//!
//! Distances are shortest-path lengths over cells known to be free (eq. 5.1; with
//! `plan_through_unknown` over every cell not known to be blocked, as eq. 5.1 allows:
//! [`PathCells`]), under the grid's stepping rule, computed by a breadth-first search ([`FlatSearch`]) that stops after the first
//! layer holding an unallotted frontier and keeps its buffers between calls: a selection costs
//! the cells no farther than the closest frontier, however large the map. Among the closest
//! unallotted frontiers the one whose direction from the robot deviates least from the global
//! preferred direction wins. The thesis breaks the remaining ties arbitrarily; here they go to the
//! smallest cell in (row, column) order, so a seed reproduces a run exactly.
//!
//! Angles are compared exactly, in integers: with an axis-aligned preferred direction `p` and a
//! direction vector `v`, a smaller deviation means a larger `cos = (v . p) / |v|`, which can be
//! compared by cross-multiplying squares without any floating point.

use std::cmp::Ordering;

use serde::{Deserialize, Serialize};

use crate::coverage::map::{CellState, CoverageMap};
use crate::coverage::paths::{FlatSearch, PathCells};
use crate::grid::Cell;

/// The global preferred direction θ_P (thesis 5.6.3). North is the direction of decreasing rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PreferredDirection {
    /// Towards row 0 (the thesis's setting in every simulation).
    #[default]
    North,
    /// Towards the last row.
    South,
    /// Towards the last column.
    East,
    /// Towards column 0.
    West,
}

impl PreferredDirection {
    /// The direction as a vector (x east, y north).
    fn vector(self) -> (i64, i64) {
        match self {
            PreferredDirection::North => (0, 1),
            PreferredDirection::South => (0, -1),
            PreferredDirection::East => (1, 0),
            PreferredDirection::West => (-1, 0),
        }
    }
}

/// Algorithm 5.3: the closest unallotted frontier whose direction deviates least from
/// `preferred`, or `None` when no unallotted frontier is reachable. A one-off search; a robot
/// keeps a [`TargetSearch`] instead, which gives the same answer without allocating the grid.
pub fn select_next_target(map: &CoverageMap, at: Cell, preferred: PreferredDirection) -> Option<Cell> {
    TargetSearch::default().select_next_target(map, at, preferred)
}

/// The searches of one FAST robot, with their buffers kept from one critical section to the
/// next, so a search costs the cells it reaches rather than the grid ([`FlatSearch`]).
#[derive(Debug, Default, Clone)]
pub struct TargetSearch {
    search: FlatSearch,
    /// Which cells the paths may use (known-free by default).
    cells: PathCells,
    /// The closest unallotted frontiers of the last selection, reused between calls.
    closest: Vec<usize>,
}

impl TargetSearch {
    /// The searches of a robot whose paths use `cells` (eq. 5.1; `plan_through_unknown`).
    pub fn new(cells: PathCells) -> Self {
        Self { cells, ..Self::default() }
    }

    /// Algorithm 5.3, as [`select_next_target`]. The breadth-first search from `at` stops after
    /// the first layer that holds an unallotted frontier, so it reaches only the cells no farther
    /// than the closest frontier; that layer's frontiers are the list L of line 1.
    pub fn select_next_target(&mut self, map: &CoverageMap, at: Cell, preferred: PreferredDirection) -> Option<Cell> {
        let size = map.size();
        if !size.contains(at) {
            return None;
        }
        let from = size.index(at);
        let states = map.cells();
        // The robot's own cell is always passable, whatever its state in the map.
        let cells = self.cells;
        let free = |idx: usize| idx == from || states.get(idx).is_some_and(|s| cells.admits(*s));
        let is_frontier = |idx: usize| states.get(idx) == Some(&CellState::Frontier);
        self.search.run(size, from, u32::MAX, &free, &is_frontier);
        let lengths = self.search.lengths();
        // Cells come in order of depth and the search stopped after the first layer holding a
        // frontier, so only the deepest layer can hold one.
        let deepest = lengths[*self.search.order().last()?];
        self.closest.clear();
        self.closest.extend(self.search.order().iter().rev().take_while(|idx| lengths[**idx] == deepest).filter(|idx| is_frontier(**idx)));
        // Line 1: L in row-major order. Lines 2-6: least deviation from the preferred direction;
        // ties to the smallest cell, which `min_by` keeps because L is in row-major order.
        self.closest.sort_unstable();
        self.closest.iter().map(|idx| size.cell_at(*idx)).min_by(|a, b| compare_deviation(at, *a, *b, preferred))
    }

    /// The first step of a shortest path from `at` to `target` over the cells this search's
    /// paths may use, ties to the smallest cell (Algorithm 5.2, line 19):
    /// [`crate::coverage::paths::next_step`]'s answer.
    pub fn first_step(&mut self, map: &CoverageMap, at: Cell, target: Cell) -> Option<Cell> {
        self.search.first_step(map, at, target, self.cells)
    }
}

/// Orders two cells by how far their direction from `at` deviates from `preferred` (smaller first).
fn compare_deviation(at: Cell, a: Cell, b: Cell, preferred: PreferredDirection) -> Ordering {
    let (px, py) = preferred.vector();
    let vector = |c: Cell| {
        let dx = i64::from(c.col) - i64::from(at.col);
        let dy = i64::from(at.row) - i64::from(c.row);
        (dx, dy)
    };
    let (ax, ay) = vector(a);
    let (bx, by) = vector(b);
    let dot_a = ax * px + ay * py;
    let dot_b = bx * px + by * py;
    let norm_a = ax * ax + ay * ay;
    let norm_b = bx * bx + by * by;
    // cos_a = dot_a / sqrt(norm_a). Larger cos is smaller deviation, so "a before b" means cos_a > cos_b.
    let cos_order = match (dot_a.signum(), dot_b.signum()) {
        (sa, sb) if sa != sb => sa.cmp(&sb),
        (sign, _) => {
            // Same sign: compare dot^2 / norm, reversing the order for negative dots.
            let lhs = (dot_a * dot_a) as i128 * norm_b as i128;
            let rhs = (dot_b * dot_b) as i128 * norm_a as i128;
            if sign >= 0 {
                lhs.cmp(&rhs)
            } else {
                rhs.cmp(&lhs)
            }
        }
    };
    cos_order.reverse()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coverage::paths::next_step;
    use crate::coverage::Rank;
    use crate::grid::GridSize;

    fn open_map(size: GridSize, known: &[Cell], frontier: &[Cell]) -> CoverageMap {
        let mut map = CoverageMap::new(size);
        for c in known {
            map.set(*c, CellState::Visited);
        }
        for c in frontier {
            map.set(*c, CellState::Frontier);
        }
        map
    }

    #[test]
    fn prefers_the_frontier_straight_north() {
        let size = GridSize { height: 5, width: 5 };
        let at = Cell::new(2, 2);
        let ring: Vec<Cell> = size.neighbours(at).collect();
        let map = open_map(size, &[at], &ring);
        assert_eq!(select_next_target(&map, at, PreferredDirection::North), Some(Cell::new(1, 2)));
        assert_eq!(select_next_target(&map, at, PreferredDirection::West), Some(Cell::new(2, 1)));
    }

    #[test]
    fn equal_deviation_ties_go_to_the_smallest_cell() {
        let size = GridSize { height: 5, width: 5 };
        let at = Cell::new(2, 2);
        // North-east and north-west deviate equally from north; the orthogonal cells are known,
        // so the diagonal steps do not cut unknown corners.
        let known = [at, Cell::new(1, 2), Cell::new(2, 1), Cell::new(2, 3)];
        let map = open_map(size, &known, &[Cell::new(1, 1), Cell::new(1, 3)]);
        assert_eq!(select_next_target(&map, at, PreferredDirection::North), Some(Cell::new(1, 1)));
    }

    #[test]
    fn distance_beats_direction_and_flags_are_skipped() {
        let size = GridSize { height: 5, width: 5 };
        let at = Cell::new(4, 2);
        let mut map = open_map(size, &[at, Cell::new(3, 2), Cell::new(2, 2)], &[Cell::new(1, 2), Cell::new(4, 3)]);
        assert_eq!(select_next_target(&map, at, PreferredDirection::North), Some(Cell::new(4, 3)));
        map.set(Cell::new(4, 3), CellState::Flagged(Rank(1)));
        assert_eq!(select_next_target(&map, at, PreferredDirection::North), Some(Cell::new(1, 2)));
        map.set(Cell::new(1, 2), CellState::Flagged(Rank(1)));
        assert_eq!(select_next_target(&map, at, PreferredDirection::North), None);
    }

    #[test]
    fn planning_through_unknown_cells_changes_the_closest_frontier() {
        use crate::coverage::testing::{shortcut_map, SHORTCUT_AT, SHORTCUT_TARGET};
        // Teammates hold the frontiers beside the robot; of the two left, (1,4) is closer over
        // known-free cells (7 steps against 8) and (2,4) through the unknown ones (4 against 5).
        let mut map = shortcut_map();
        for c in [Cell::new(2, 1), Cell::new(3, 0), Cell::new(3, 1)] {
            map.set(c, CellState::Flagged(Rank(1)));
        }
        let north = PreferredDirection::North;
        assert_eq!(TargetSearch::new(PathCells::KnownFree).select_next_target(&map, SHORTCUT_AT, north), Some(Cell::new(1, 4)));
        let mut through = TargetSearch::new(PathCells::NotKnownBlocked);
        assert_eq!(through.select_next_target(&map, SHORTCUT_AT, north), Some(SHORTCUT_TARGET));
        assert_eq!(through.first_step(&map, SHORTCUT_AT, SHORTCUT_TARGET), Some(Cell::new(2, 1)));
    }

    /// Algorithm 5.3 as first written: a whole-grid search, then every frontier of the map
    /// scanned for the closest. The bounded search must agree with it everywhere.
    fn select_by_scanning_the_map(map: &CoverageMap, at: Cell, preferred: PreferredDirection, cells: PathCells) -> Option<Cell> {
        let size = map.size();
        let lengths = crate::coverage::paths::path_lengths(map, at, cells, |c| map.state(c) == CellState::Frontier);
        let closest = map.frontiers().filter_map(|c| Some(lengths[size.index(c)]).filter(|l| *l != u32::MAX)).min()?;
        map.frontiers().filter(|c| lengths[size.index(*c)] == closest).min_by(|a, b| compare_deviation(at, *a, *b, preferred))
    }

    proptest::proptest! {
        #[test]
        fn the_bounded_search_selects_what_the_whole_map_scan_selects(
            states in proptest::collection::vec(0u8..8, 100),
            at in 0usize..100,
            direction in 0u8..4,
            through_unknown in proptest::bool::ANY,
        ) {
            let size = GridSize { height: 10, width: 10 };
            let cells = states
                .iter()
                .map(|s| match s {
                    0 => CellState::Unknown,
                    1 => CellState::Occupied,
                    2 | 3 => CellState::Frontier,
                    4 => CellState::Flagged(Rank(1)),
                    _ => CellState::Visited,
                })
                .collect();
            let map = CoverageMap::from_cells(size, cells).unwrap();
            let preferred = [PreferredDirection::North, PreferredDirection::South, PreferredDirection::East, PreferredDirection::West][usize::from(direction)];
            let at = size.cell_at(at);
            let path_cells = PathCells::through_unknown(through_unknown);
            let mut search = TargetSearch::new(path_cells);
            // Twice with the same buffers: the second search must not see the first one's cells.
            for _ in 0..2 {
                proptest::prop_assert_eq!(search.select_next_target(&map, at, preferred), select_by_scanning_the_map(&map, at, preferred, path_cells));
            }
            if let Some(target) = select_by_scanning_the_map(&map, at, preferred, path_cells) {
                proptest::prop_assert_eq!(search.first_step(&map, at, target), next_step(&map, at, target, path_cells));
            }
        }
    }

    #[test]
    fn next_step_walks_a_shortest_path() {
        let size = GridSize { height: 1, width: 5 };
        let at = Cell::new(0, 0);
        let map = open_map(size, &[at, Cell::new(0, 1), Cell::new(0, 2), Cell::new(0, 3)], &[Cell::new(0, 4)]);
        assert_eq!(next_step(&map, at, Cell::new(0, 4), PathCells::KnownFree), Some(Cell::new(0, 1)));
        assert_eq!(next_step(&map, Cell::new(0, 4), Cell::new(0, 4), PathCells::KnownFree), None);
    }
}
