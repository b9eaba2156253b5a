//! SelectNextTarget (thesis Algorithm 5.3, section 5.6.3) and the one-cell move of the remainder
//! section (Algorithm 5.2, line 19).
//!
//! Distances are shortest-path lengths over cells known to be free (eq. 5.1), under the grid's
//! stepping rule, computed by breadth-first search from the `pathfinding` crate. Among the closest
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
use crate::coverage::paths::path_lengths;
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
/// `preferred`, or `None` when no unallotted frontier is reachable.
pub fn select_next_target(map: &CoverageMap, at: Cell, preferred: PreferredDirection) -> Option<Cell> {
    let size = map.size();
    let is_frontier = |c: Cell| map.state(c) == CellState::Frontier;
    let lengths = path_lengths(map, at, is_frontier);
    // Line 1: the list L of closest unallotted frontiers, in row-major order.
    let closest = map.frontiers().filter_map(|c| Some(lengths[size.index(c)]).filter(|l| *l != u32::MAX)).min()?;
    let list = map.frontiers().filter(|c| lengths[size.index(*c)] == closest);
    // Lines 2-6: least deviation from the preferred direction; ties to the smallest cell, which
    // `min_by` keeps because L is in row-major order.
    list.min_by(|a, b| compare_deviation(at, *a, *b, preferred))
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
    fn next_step_walks_a_shortest_path() {
        let size = GridSize { height: 1, width: 5 };
        let at = Cell::new(0, 0);
        let map = open_map(size, &[at, Cell::new(0, 1), Cell::new(0, 2), Cell::new(0, 3)], &[Cell::new(0, 4)]);
        assert_eq!(next_step(&map, at, Cell::new(0, 4)), Some(Cell::new(0, 1)));
        assert_eq!(next_step(&map, Cell::new(0, 4), Cell::new(0, 4)), None);
    }
}
