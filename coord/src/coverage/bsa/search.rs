//! Shortest paths for the backtracking half of BSA (thesis 5.3.1: "the robot adopts a shortest
//! path to reach the nearest backtracking point").
//!
//! Lengths are counted in 8-neighbour steps without corner cutting over cells known to be free,
//! covered or not (covered cells are virtual obstacles to the spiral only), exactly as
//! [`crate::coverage::paths`] counts them. That module's search stops after the first layer that
//! holds any target; an auction needs the k nearest points and a bid needs the lengths to a given
//! set, so this search stops after the layer in which enough targets have been settled.

use crate::coverage::map::CoverageMap;
use crate::grid::Cell;

/// Step counts from one cell, `u32::MAX` where not reached.
#[derive(Debug, Clone)]
pub struct Lengths {
    from: Cell,
    lengths: Vec<u32>,
}

impl Lengths {
    /// The step count to `cell`, `None` if it was not reached (or lies outside the grid).
    pub fn to(&self, map: &CoverageMap, cell: Cell) -> Option<u32> {
        let size = map.size();
        if !size.contains(cell) {
            return None;
        }
        Some(self.lengths[size.index(cell)]).filter(|l| *l != u32::MAX)
    }

    /// The cells of a shortest path to `target`, first step first, ending with `target`; `None`
    /// if `target` was not reached. Ties go to the smallest cell, so the path is deterministic.
    pub fn path(&self, map: &CoverageMap, target: Cell) -> Option<Vec<Cell>> {
        let size = map.size();
        let mut length = self.to(map, target)?;
        let passable = |c: Cell| c == self.from || map.state(c).is_known_free();
        let mut reversed = Vec::with_capacity(length as usize);
        let mut cell = target;
        while length > 0 {
            reversed.push(cell);
            // The stepping rule is symmetric, so a neighbour one step closer to `from` is a step
            // back along some shortest path.
            cell = size.steps(cell, &passable).filter(|p| self.lengths[size.index(*p)] == length - 1).min()?;
            length -= 1;
        }
        reversed.reverse();
        Some(reversed)
    }
}

/// Breadth-first search from `from` over known-free cells that stops after the layer in which the
/// `enough`-th cell satisfying `is_target` was reached (never, with `usize::MAX`).
pub fn search(map: &CoverageMap, from: Cell, is_target: impl Fn(Cell) -> bool, enough: usize) -> Lengths {
    search_collecting(map, from, is_target, enough).0
}

/// [`search`], also returning the targets reached as (length, cell) pairs in order of length.
fn search_collecting(map: &CoverageMap, from: Cell, is_target: impl Fn(Cell) -> bool, enough: usize) -> (Lengths, Vec<(u32, Cell)>) {
    let size = map.size();
    let mut lengths = vec![u32::MAX; size.cell_count()];
    let mut found = Vec::new();
    if !size.contains(from) {
        return (Lengths { from, lengths }, found);
    }
    let passable = |c: Cell| c == from || map.state(c).is_known_free();
    lengths[size.index(from)] = 0;
    if is_target(from) {
        found.push((0, from));
    }
    let mut layer = vec![from];
    let mut depth = 0;
    while !layer.is_empty() && found.len() < enough {
        depth += 1;
        let mut next_layer = Vec::new();
        for cell in layer {
            for next in size.steps(cell, &passable) {
                let idx = size.index(next);
                if lengths[idx] == u32::MAX {
                    lengths[idx] = depth;
                    if is_target(next) {
                        found.push((depth, next));
                    }
                    next_layer.push(next);
                }
            }
        }
        layer = next_layer;
    }
    (Lengths { from, lengths }, found)
}

/// The (up to) `count` reachable cells satisfying `is_candidate` nearest to `from`, as (length,
/// cell) pairs sorted by length then cell, with the search that found them.
pub fn nearest(map: &CoverageMap, from: Cell, is_candidate: impl Fn(Cell) -> bool, count: usize) -> (Vec<(u32, Cell)>, Lengths) {
    let (lengths, mut found) = search_collecting(map, from, is_candidate, count);
    // The whole last layer was searched, so ties at the cut go to the smallest cells.
    found.sort_unstable();
    found.truncate(count);
    (found, lengths)
}

/// Manhattan distance between two cells (BSA-CMI's cost, 5.8).
pub fn manhattan(a: Cell, b: Cell) -> u32 {
    let dr = (i32::from(a.row) - i32::from(b.row)).unsigned_abs();
    let dc = (i32::from(a.col) - i32::from(b.col)).unsigned_abs();
    dr + dc
}
