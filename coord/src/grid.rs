//! Grid geometry shared by every coverage algorithm: cells, the 8-neighbourhood and the
//! no-corner-cutting rule (thesis 5.4: square cells the size of a robot's footprint; a robot
//! senses and moves to its eight neighbours).
//!
//! This module knows nothing about what a cell contains; callers pass a predicate that says
//! whether a cell is passable. The same rule decides both moves and connected components, so a
//! component computed here is exactly the set of cells a robot can reach.

use serde::{Deserialize, Serialize};

/// A grid cell, addressed by row (growing southwards) and column (growing eastwards).
///
/// The derived order (row, then column) is the deterministic tie-break used wherever the thesis
/// says "ties are broken arbitrarily".
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Cell {
    /// Row index, 0 at the north edge.
    pub row: u16,
    /// Column index, 0 at the west edge.
    pub col: u16,
}

impl Cell {
    /// A cell at `row`, `col`.
    pub const fn new(row: u16, col: u16) -> Self {
        Self { row, col }
    }

    /// Chebyshev distance: the number of 8-connected steps on an empty grid.
    pub fn chebyshev(self, other: Cell) -> u32 {
        let dr = (i32::from(self.row) - i32::from(other.row)).unsigned_abs();
        let dc = (i32::from(self.col) - i32::from(other.col)).unsigned_abs();
        dr.max(dc)
    }

    /// Whether `other` is one of this cell's eight neighbours.
    pub fn is_neighbour(self, other: Cell) -> bool {
        self != other && self.chebyshev(other) == 1
    }
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({}, {})", self.row, self.col)
    }
}

/// The eight compass offsets (row delta, column delta), in a fixed order: N, NE, E, SE, S, SW, W, NW.
///
/// Sensing readings are reported in this order.
pub const NEIGHBOUR_OFFSETS: [(i32, i32); 8] = [(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)];

/// The dimensions of a rectangular grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct GridSize {
    /// Number of rows.
    pub height: u16,
    /// Number of columns.
    pub width: u16,
}

impl GridSize {
    /// Total number of cells.
    pub fn cell_count(self) -> usize {
        usize::from(self.height) * usize::from(self.width)
    }

    /// Whether `cell` lies inside the grid.
    pub fn contains(self, cell: Cell) -> bool {
        cell.row < self.height && cell.col < self.width
    }

    /// Row-major index of `cell`; the caller guarantees `contains(cell)`.
    pub fn index(self, cell: Cell) -> usize {
        usize::from(cell.row) * usize::from(self.width) + usize::from(cell.col)
    }

    /// The cell at a row-major index.
    pub fn cell_at(self, index: usize) -> Cell {
        let width = usize::from(self.width.max(1));
        // Both quotients fit in u16 because index < height * width.
        Cell::new((index / width) as u16, (index % width) as u16)
    }

    /// The cell at `offset` from `cell`, if it is inside the grid.
    pub fn offset(self, cell: Cell, (dr, dc): (i32, i32)) -> Option<Cell> {
        let row = i32::from(cell.row) + dr;
        let col = i32::from(cell.col) + dc;
        if row < 0 || col < 0 || row >= i32::from(self.height) || col >= i32::from(self.width) {
            return None;
        }
        Some(Cell::new(row as u16, col as u16))
    }

    /// All in-grid neighbours of `cell`, in [`NEIGHBOUR_OFFSETS`] order.
    pub fn neighbours(self, cell: Cell) -> impl Iterator<Item = Cell> {
        NEIGHBOUR_OFFSETS.into_iter().filter_map(move |off| self.offset(cell, off))
    }

    /// The cells a robot standing on `from` can step to: passable neighbours, where a diagonal
    /// step also needs both orthogonal cells it passes between to be passable (no corner cutting).
    pub fn steps<'a, F>(self, from: Cell, passable: &'a F) -> impl Iterator<Item = Cell> + 'a
    where
        F: Fn(Cell) -> bool,
    {
        NEIGHBOUR_OFFSETS.into_iter().filter_map(move |(dr, dc)| {
            let to = self.offset(from, (dr, dc))?;
            if !passable(to) {
                return None;
            }
            if dr != 0 && dc != 0 {
                let side_a = self.offset(from, (dr, 0))?;
                let side_b = self.offset(from, (0, dc))?;
                if !passable(side_a) || !passable(side_b) {
                    return None;
                }
            }
            Some(to)
        })
    }

    /// Whether a robot may step from `from` to `to` under [`GridSize::steps`]' rule.
    pub fn is_step<F: Fn(Cell) -> bool>(self, from: Cell, to: Cell, passable: &F) -> bool {
        from.is_neighbour(to) && self.steps(from, passable).any(|c| c == to)
    }

    /// The connected component of `start` under the stepping rule, as a row-major membership mask.
    pub fn component<F: Fn(Cell) -> bool>(self, start: Cell, passable: &F) -> Vec<bool> {
        let mut member = vec![false; self.cell_count()];
        if !self.contains(start) || !passable(start) {
            return member;
        }
        let mut stack = vec![start];
        member[self.index(start)] = true;
        while let Some(cell) = stack.pop() {
            for next in self.steps(cell, passable) {
                let idx = self.index(next);
                if !member[idx] {
                    member[idx] = true;
                    stack.push(next);
                }
            }
        }
        member
    }
}

/// The cells of the Bresenham line from `from` to `to`, both ends included, in order; cells are
/// `(row, col)` and may lie off any grid (the caller decides what a cell outside means). The one
/// line rasteriser of the crate: Puig's line of sight (thesis 4.3.3) and chapter 6's critical
/// lines (6.6 step 7) both walk it.
pub fn bresenham(from: (i32, i32), to: (i32, i32)) -> impl Iterator<Item = (i32, i32)> {
    let (dr, dc) = ((to.0 - from.0).abs(), -(to.1 - from.1).abs());
    let (sr, sc) = ((to.0 - from.0).signum(), (to.1 - from.1).signum());
    let mut next = Some(from);
    let mut err = dr + dc;
    std::iter::from_fn(move || {
        let (r, c) = next?;
        next = if (r, c) == to {
            None
        } else {
            let (mut r2, mut c2) = (r, c);
            let e2 = 2 * err;
            if e2 >= dc {
                err += dc;
                r2 += sr;
            }
            if e2 <= dr {
                err += dr;
                c2 += sc;
            }
            Some((r2, c2))
        };
        Some((r, c))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bresenham_lines_include_both_ends_and_step_to_neighbours() {
        let line: Vec<(i32, i32)> = bresenham((0, 0), (2, 4)).collect();
        // Half-way rows round away from the start (row 0.5 at column 1 is row 1).
        assert_eq!(line, vec![(0, 0), (1, 1), (1, 2), (2, 3), (2, 4)]);
        assert_eq!(bresenham((3, -1), (3, -1)).collect::<Vec<_>>(), vec![(3, -1)]);
        let back: Vec<(i32, i32)> = bresenham((5, 2), (-3, 7)).collect();
        assert_eq!((back[0], back[back.len() - 1]), ((5, 2), (-3, 7)));
        assert!(back.windows(2).all(|w| (w[0].0 - w[1].0).abs() <= 1 && (w[0].1 - w[1].1).abs() <= 1));
        assert_eq!(back.len(), 9, "one cell per step of the longer axis");
    }

    #[test]
    fn diagonal_step_needs_both_orthogonal_cells() {
        let size = GridSize { height: 3, width: 3 };
        let blocked = Cell::new(0, 1);
        let passable = |c: Cell| c != blocked;
        assert!(!size.is_step(Cell::new(1, 0), Cell::new(0, 1), &passable));
        // (1,0) -> (0,0) is orthogonal and allowed; (1,1) -> (0,0) cuts the blocked corner.
        assert!(size.is_step(Cell::new(1, 0), Cell::new(0, 0), &passable));
        assert!(!size.is_step(Cell::new(1, 1), Cell::new(0, 0), &passable));
        assert!(size.is_step(Cell::new(1, 1), Cell::new(2, 2), &passable));
    }

    #[test]
    fn component_does_not_leak_through_diagonal_gaps() {
        // Two free cells touching only at a corner between two walls are separate components.
        let size = GridSize { height: 2, width: 2 };
        let passable = |c: Cell| c == Cell::new(0, 0) || c == Cell::new(1, 1);
        let comp = size.component(Cell::new(0, 0), &passable);
        assert_eq!(comp.iter().filter(|m| **m).count(), 1);
    }

    #[test]
    fn index_round_trips() {
        let size = GridSize { height: 7, width: 5 };
        for i in 0..size.cell_count() {
            assert_eq!(size.index(size.cell_at(i)), i);
        }
    }
}
