//! Shortest paths over a robot's local map, shared by every coverage algorithm (thesis eq. 5.1:
//! distance is the length of a shortest path under the grid's stepping rule of no corner
//! cutting), and [`PathCells`], the one rule of which cells such a path may use.
//!
//! By default a path uses cells known to be free only. Eqs. 4.10 and 5.1 exclude only the known
//! obstacles ("considering the locations of the known obstacles"), so `plan_through_unknown =
//! true` in an algorithm's parameters ([`PathCells::NotKnownBlocked`]) lets paths cross cells
//! nobody has sensed. A robot still only ever *steps* onto a cell it knows to be free
//! ([`PathCells::admits_step`]): it senses its eight neighbours after every step, so the first
//! step of any path is onto a sensed cell, and every algorithm asks for a new first step after
//! each sensing, which is the re-plan when sensing finds an obstacle on the planned path.

use serde::{Deserialize, Serialize};

use crate::coverage::map::{CellState, CoverageMap};
use crate::grid::{Cell, GridSize, NEIGHBOUR_OFFSETS};

/// Which cells a path may use: the one statement of the rule for every planner (these searches,
/// and the algorithms' own breadth-first searches and metrics).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PathCells {
    /// Cells someone has sensed free (frontier, flagged, visited): every algorithm's default.
    #[default]
    KnownFree,
    /// Every cell not known to be blocked: the known-free cells and the unknown ones (eqs. 4.10
    /// and 5.1), chosen with `plan_through_unknown = true`.
    NotKnownBlocked,
}

impl PathCells {
    /// The rule an algorithm's `plan_through_unknown` switch selects.
    pub fn through_unknown(plan_through_unknown: bool) -> Self {
        if plan_through_unknown {
            PathCells::NotKnownBlocked
        } else {
            PathCells::KnownFree
        }
    }

    /// Whether a path may pass through a cell in `state`.
    pub fn admits(self, state: CellState) -> bool {
        match self {
            PathCells::KnownFree => state.is_known_free(),
            PathCells::NotKnownBlocked => state != CellState::Occupied,
        }
    }

    /// Whether the robot may take a step onto (or diagonally past) a cell in `state`; `is_target`
    /// says the cell is the path's target. A path may be planned through unknown cells, but a
    /// step lands only on a cell known free, so no robot ever walks into an obstacle nobody has
    /// sensed. (The default also admits the target whatever its state, as it always has; targets
    /// are frontiers, so that never admits an unknown or occupied cell in practice.)
    pub fn admits_step(self, state: CellState, is_target: bool) -> bool {
        match self {
            PathCells::KnownFree => state.is_known_free() || is_target,
            PathCells::NotKnownBlocked => state.is_known_free(),
        }
    }
}

/// Breadth-first search from `from` over the cells `cells` admits, returning the step count of
/// every cell reached (`u32::MAX` for the rest), stopping after the first layer in which `stop`
/// holds for some cell. Hand-written rather than `pathfinding`'s generic searches: on a dense grid a
/// flat distance array with early exit is an order of magnitude faster, and this runs in every
/// critical section.
pub fn path_lengths(map: &CoverageMap, from: Cell, cells: PathCells, stop: impl Fn(Cell) -> bool) -> Vec<u32> {
    let size = map.size();
    let mut lengths = vec![u32::MAX; size.cell_count()];
    if !size.contains(from) {
        return lengths;
    }
    let passable = |c: Cell| c == from || cells.admits(map.state(c));
    lengths[size.index(from)] = 0;
    let mut layer = vec![from];
    let mut depth = 0;
    while !layer.is_empty() {
        if layer.iter().any(|c| stop(*c)) {
            break;
        }
        depth += 1;
        let mut next_layer = Vec::new();
        for cell in layer {
            for next in size.steps(cell, &passable) {
                let idx = size.index(next);
                if lengths[idx] == u32::MAX {
                    lengths[idx] = depth;
                    next_layer.push(next);
                }
            }
        }
        layer = next_layer;
    }
    lengths
}

/// The first step of a shortest path from `at` to `target` over the cells `cells` admits, or
/// `None` if the target is unreachable, already reached, or no first step of a shortest path
/// lands on a cell known free ([`PathCells::admits_step`]). Ties go to the smallest cell.
pub fn next_step(map: &CoverageMap, at: Cell, target: Cell, cells: PathCells) -> Option<Cell> {
    if at == target {
        return None;
    }
    // Lengths from the target; the stepping rule is symmetric, so they are lengths to it.
    let size = map.size();
    let from_target = path_lengths(map, target, cells, |c| c == at);
    let here = *from_target.get(size.index(at))?;
    if here == u32::MAX {
        return None;
    }
    let passable = |c: Cell| cells.admits_step(map.state(c), c == target);
    size.steps(at, &passable).filter(|next| from_target[size.index(*next)].wrapping_add(1) == here).min()
}

/// A breadth-first search over a flat grid that keeps its buffers from one run to the next
/// and resets only the cells the previous run reached, so a short search on a large grid costs
/// only what it explores. [`path_lengths`] allocates and fills a whole grid per call, which
/// dominates runs on 256 x 256 maps; the frontier baselines search with this instead.
#[derive(Debug, Default, Clone)]
pub struct FlatSearch {
    /// Step counts of the last run (u32::MAX where it did not reach).
    lengths: Vec<u32>,
    /// Cells the last run reached, in order of depth (after [`FlatSearch::first_step`]: the
    /// cells it labelled, in no particular order).
    order: Vec<usize>,
    /// [`FlatSearch::first_step`]'s open list, by key (length + heuristic) modulo 3: a step
    /// raises the key by 0, 1 or 2 (the heuristic is consistent), so three buckets hold every
    /// key not yet settled.
    open: [Vec<usize>; 3],
}

impl FlatSearch {
    /// Step counts of the last run, by row-major index (u32::MAX where it did not reach).
    pub fn lengths(&self) -> &[u32] {
        &self.lengths
    }

    /// The cells the last run reached, in the order reached (so by non-decreasing depth).
    pub fn order(&self) -> &[usize] {
        &self.order
    }

    /// Searches from `from` over cells where `free` holds, under the stepping rule (eight
    /// neighbours; a diagonal step needs both orthogonal cells free), at most `max_depth` steps
    /// deep, and no deeper than the first layer holding a cell where `stop` holds.
    pub fn run(&mut self, size: GridSize, from: usize, max_depth: u32, free: &impl Fn(usize) -> bool, stop: &impl Fn(usize) -> bool) {
        self.reset(size);
        if from >= self.lengths.len() {
            return;
        }
        let (height, width) = (i32::from(size.height), i32::from(size.width));
        let open = |r: i32, c: i32| r >= 0 && c >= 0 && r < height && c < width && free((r * width + c) as usize);
        self.lengths[from] = 0;
        self.order.push(from);
        let mut limit = if stop(from) { 0 } else { max_depth };
        let mut head = 0;
        while let Some(&idx) = self.order.get(head) {
            head += 1;
            let depth = self.lengths[idx];
            // Cells come out in order of depth, and the whole next layer is already listed.
            if depth >= limit {
                break;
            }
            let (row, col) = ((idx / usize::from(size.width)) as i32, (idx % usize::from(size.width)) as i32);
            for (dr, dc) in NEIGHBOUR_OFFSETS {
                let (r, c) = (row + dr, col + dc);
                if !open(r, c) || (dr != 0 && dc != 0 && !(open(row + dr, col) && open(row, col + dc))) {
                    continue;
                }
                let next = (r * width + c) as usize;
                if self.lengths[next] == u32::MAX {
                    self.lengths[next] = depth + 1;
                    self.order.push(next);
                    if stop(next) {
                        limit = limit.min(depth + 1);
                    }
                }
            }
        }
    }

    /// The first step of a shortest path from `at` to `target` over the cells `cells` admits,
    /// or None if the target is unreachable or reached (or no first step lands on a known-free
    /// cell); ties go to the smallest cell. The same answer as [`next_step`].
    ///
    /// An A* search from the target towards `at` with the Chebyshev distance to `at` as its
    /// heuristic (admissible and consistent: a step changes it by at most one), rather than a
    /// breadth-first search, whose cost is every cell nearer the target than the robot: on a
    /// map of rooms the robot heading for a frontier rooms away paid for all of them at every
    /// step. The answer is the breadth-first one because every cell whose length is needed is
    /// settled exactly: the search goes on until the least key left exceeds `d`, the robot's
    /// length, and a neighbour of the robot one step nearer the target has key `(d - 1) + 1`.
    /// Keys come out in order (the heuristic is consistent), so a cell taken out with its
    /// current key is settled whatever the order among equal keys.
    /// Written by hand for the same reason as [`path_lengths`], and because the buffers are kept.
    pub fn first_step(&mut self, map: &CoverageMap, at: Cell, target: Cell, cells: PathCells) -> Option<Cell> {
        let size = map.size();
        if at == target || !size.contains(at) || !size.contains(target) {
            return None;
        }
        let (at_idx, target_idx) = (size.index(at), size.index(target));
        let states = map.cells();
        let free = |idx: usize| idx == target_idx || states.get(idx).is_some_and(|s| cells.admits(*s));
        self.reset(size);
        let (height, width) = (i32::from(size.height), i32::from(size.width));
        let open_cell = |r: i32, c: i32| r >= 0 && c >= 0 && r < height && c < width && free((r * width + c) as usize);
        let (at_row, at_col) = (i32::from(at.row), i32::from(at.col));
        let heuristic = |r: i32, c: i32| (r - at_row).unsigned_abs().max((c - at_col).unsigned_abs());
        // Lengths from the target; the stepping rule is symmetric, so they are lengths to it.
        self.lengths[target_idx] = 0;
        self.order.push(target_idx);
        for bucket in &mut self.open {
            bucket.clear();
        }
        let mut key = heuristic(i32::from(target.row), i32::from(target.col));
        self.open[key as usize % 3].push(target_idx);
        let mut here = None;
        loop {
            let Some(idx) = self.open[key as usize % 3].pop() else {
                if self.open.iter().all(Vec::is_empty) {
                    break;
                }
                key += 1;
                if here.is_some_and(|d| key > d) {
                    break;
                }
                continue;
            };
            let (row, col) = ((idx / usize::from(size.width)) as i32, (idx % usize::from(size.width)) as i32);
            let length = self.lengths[idx];
            if key != length + heuristic(row, col) {
                // Queued before a shorter way to the cell was found.
                continue;
            }
            if idx == at_idx {
                here = Some(length);
            }
            for (dr, dc) in NEIGHBOUR_OFFSETS {
                let (r, c) = (row + dr, col + dc);
                if !open_cell(r, c) || (dr != 0 && dc != 0 && !(open_cell(row + dr, col) && open_cell(row, col + dc))) {
                    continue;
                }
                let next = (r * width + c) as usize;
                if length + 1 < self.lengths[next] {
                    if self.lengths[next] == u32::MAX {
                        self.order.push(next);
                    }
                    self.lengths[next] = length + 1;
                    self.open[(length + 1 + heuristic(r, c)) as usize % 3].push(next);
                }
            }
        }
        let here = here?;
        let passable = |c: Cell| cells.admits_step(map.state(c), c == target);
        size.steps(at, &passable).filter(|next| self.lengths[size.index(*next)].wrapping_add(1) == here).min()
    }

    /// Clears the last search's labels (only the cells it reached) and sizes the buffers.
    fn reset(&mut self, size: GridSize) {
        if self.lengths.len() != size.cell_count() {
            self.lengths = vec![u32::MAX; size.cell_count()];
        } else {
            for &idx in &self.order {
                self.lengths[idx] = u32::MAX;
            }
        }
        self.order.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coverage::testing::{shortcut_map, SHORTCUT_AT, SHORTCUT_TARGET};

    #[test]
    fn through_unknown_cells_the_path_takes_the_short_way_the_default_does_not() {
        let map = shortcut_map();
        let (at, target) = (SHORTCUT_AT, SHORTCUT_TARGET);
        let size = map.size();
        assert_eq!(path_lengths(&map, at, PathCells::KnownFree, |_| false)[size.index(target)], 8);
        assert_eq!(path_lengths(&map, at, PathCells::NotKnownBlocked, |_| false)[size.index(target)], 4);
        // The default goes round by the top row; through the unknown cells the robot heads
        // straight along its own row.
        assert_eq!(next_step(&map, at, target, PathCells::KnownFree), Some(Cell::new(1, 0)));
        assert_eq!(next_step(&map, at, target, PathCells::NotKnownBlocked), Some(Cell::new(2, 1)));
        let mut search = FlatSearch::default();
        assert_eq!(search.first_step(&map, at, target, PathCells::KnownFree), Some(Cell::new(1, 0)));
        assert_eq!(search.first_step(&map, at, target, PathCells::NotKnownBlocked), Some(Cell::new(2, 1)));
    }

    #[test]
    fn a_step_never_lands_on_a_cell_nobody_sensed() {
        // A map in which the robot's own neighbour is unknown (its sensing not merged): a path
        // exists through it, but the step onto it is refused, so the caller re-plans.
        let size = GridSize { height: 1, width: 3 };
        let mut map = CoverageMap::new(size);
        map.set(Cell::new(0, 0), CellState::Visited);
        map.set(Cell::new(0, 2), CellState::Frontier);
        let (at, target) = (Cell::new(0, 0), Cell::new(0, 2));
        assert_eq!(path_lengths(&map, at, PathCells::NotKnownBlocked, |_| false)[2], 2);
        assert_eq!(next_step(&map, at, target, PathCells::NotKnownBlocked), None);
        assert_eq!(FlatSearch::default().first_step(&map, at, target, PathCells::NotKnownBlocked), None);
        // Known obstacles stay impassable either way.
        map.set(Cell::new(0, 1), CellState::Occupied);
        assert_eq!(path_lengths(&map, at, PathCells::NotKnownBlocked, |_| false)[2], u32::MAX);
        // Once sensed free, the step is taken.
        map.set(Cell::new(0, 1), CellState::Frontier);
        assert_eq!(next_step(&map, at, target, PathCells::NotKnownBlocked), Some(Cell::new(0, 1)));
    }

    proptest::proptest! {
        /// The A* first step against the breadth-first [`next_step`], on maps of every state
        /// (walls of occupied and unknown cells make the detours the heuristic cannot see), for
        /// several pairs of cells searched one after the other with the same buffers (each search
        /// must clear what the one before it labelled).
        #[test]
        fn the_directed_first_step_is_the_breadth_first_one(
            height in 1u16..14,
            width in 1u16..14,
            states in proptest::collection::vec(0u8..9, 14 * 14),
            pairs in proptest::collection::vec((0usize..196, 0usize..196), 1..6),
            through_unknown in proptest::bool::ANY,
        ) {
            let size = GridSize { height, width };
            let cells = states
                .iter()
                .take(size.cell_count())
                .map(|s| match s {
                    0 => CellState::Unknown,
                    1 | 2 => CellState::Occupied,
                    3 => CellState::Frontier,
                    4 => CellState::Flagged(crate::coverage::Rank(1)),
                    _ => CellState::Visited,
                })
                .collect();
            let map = CoverageMap::from_cells(size, cells).unwrap();
            let rule = PathCells::through_unknown(through_unknown);
            let mut search = FlatSearch::default();
            for (at, target) in pairs {
                let (at, target) = (size.cell_at(at % size.cell_count()), size.cell_at(target % size.cell_count()));
                proptest::prop_assert_eq!(search.first_step(&map, at, target, rule), next_step(&map, at, target, rule), "{} to {}", at, target);
            }
        }
    }

    #[test]
    fn the_switch_selects_the_rule() {
        assert_eq!(PathCells::through_unknown(false), PathCells::KnownFree);
        assert_eq!(PathCells::through_unknown(true), PathCells::NotKnownBlocked);
        assert!(PathCells::NotKnownBlocked.admits(CellState::Unknown));
        assert!(!PathCells::KnownFree.admits(CellState::Unknown));
        assert!(!PathCells::NotKnownBlocked.admits(CellState::Occupied));
    }
}
