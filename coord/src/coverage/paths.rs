//! Shortest paths over a robot's local map, shared by every coverage algorithm (thesis eq. 5.1:
//! distance is the length of a shortest path over cells known to be free, under the grid's
//! stepping rule of no corner cutting).

use crate::coverage::map::CoverageMap;
use crate::grid::{Cell, GridSize, NEIGHBOUR_OFFSETS};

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

/// A breadth-first search over a flat grid that keeps its buffers from one run to the next
/// and resets only the cells the previous run reached, so a short search on a large grid costs
/// only what it explores. [`path_lengths`] allocates and fills a whole grid per call, which
/// dominates runs on 256 x 256 maps; the frontier baselines search with this instead.
#[derive(Debug, Default, Clone)]
pub struct FlatSearch {
    /// Step counts of the last run (u32::MAX where it did not reach).
    lengths: Vec<u32>,
    /// Cells the last run reached, in order of depth.
    order: Vec<usize>,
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
        if self.lengths.len() != size.cell_count() {
            self.lengths = vec![u32::MAX; size.cell_count()];
        } else {
            for &idx in &self.order {
                self.lengths[idx] = u32::MAX;
            }
        }
        self.order.clear();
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

    /// The first step of a shortest path from `at` to `target` over known-free cells, or None
    /// if the target is unreachable or reached; ties go to the smallest cell. The same answer as
    /// [`next_step`].
    pub fn first_step(&mut self, map: &CoverageMap, at: Cell, target: Cell) -> Option<Cell> {
        let size = map.size();
        if at == target || !size.contains(at) || !size.contains(target) {
            return None;
        }
        let (at_idx, target_idx) = (size.index(at), size.index(target));
        let states = map.cells();
        let free = |idx: usize| idx == target_idx || states.get(idx).is_some_and(|s| s.is_known_free());
        // Lengths from the target; the stepping rule is symmetric, so they are lengths to it.
        self.run(size, target_idx, u32::MAX, &free, &|idx| idx == at_idx);
        let here = self.lengths[at_idx];
        if here == u32::MAX {
            return None;
        }
        let passable = |c: Cell| free(size.index(c));
        size.steps(at, &passable).filter(|next| self.lengths[size.index(*next)].wrapping_add(1) == here).min()
    }
}
