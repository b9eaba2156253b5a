//! Shortest paths over a robot's local map, shared by every coverage algorithm (thesis eq. 5.1:
//! distance is the length of a shortest path over cells known to be free, under the grid's
//! stepping rule of no corner cutting).

use crate::coverage::map::CoverageMap;
use crate::grid::Cell;

/// Breadth-first search over known-free cells from `from`, returning the step count of every
/// cell reached (`u32::MAX` for the rest), stopping after the first layer in which `stop` holds
/// for some cell. Hand-written rather than `pathfinding`'s generic searches: on a dense grid a
/// flat distance array with early exit is an order of magnitude faster, and this runs in every
/// critical section.
pub fn path_lengths(map: &CoverageMap, from: Cell, stop: impl Fn(Cell) -> bool) -> Vec<u32> {
    let size = map.size();
    let mut lengths = vec![u32::MAX; size.cell_count()];
    if !size.contains(from) {
        return lengths;
    }
    let passable = |c: Cell| c == from || map.state(c).is_known_free();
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

/// The first step of a shortest path from `at` to `target` over known-free cells, or `None` if
/// the target is unreachable or already reached. Ties go to the smallest cell.
pub fn next_step(map: &CoverageMap, at: Cell, target: Cell) -> Option<Cell> {
    if at == target {
        return None;
    }
    // Lengths from the target; the stepping rule is symmetric, so they are lengths to it.
    let size = map.size();
    let from_target = path_lengths(map, target, |c| c == at);
    let here = *from_target.get(size.index(at))?;
    if here == u32::MAX {
        return None;
    }
    let passable = |c: Cell| map.state(c).is_known_free() || c == target;
    size.steps(at, &passable).filter(|next| from_target[size.index(*next)].wrapping_add(1) == here).min()
}
