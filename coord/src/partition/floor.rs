//! The floor a partitioning works on: a grid of free and blocked cells at a physical cell size
//! (thesis 6.8.1: indoor maps at 0.05 m per cell), with the few grid queries every stage of the
//! pipeline shares: connected components, geodesic distances and cell areas.
//!
//! Connectivity is 4-connected everywhere in chapter 6 (free space, regions, parts): a part is
//! "connected" when a robot can sweep it moving north, south, east and west, which is the
//! stricter of the two usual readings, so a part that passes here also passes an 8-connected
//! check. Diagonal contacts never join two regions.

use std::collections::VecDeque;

use super::PartitionError;

/// A cell of the floor as a row-major index: `row * width + col`.
pub type CellIndex = usize;

/// A grid of free and blocked cells with a side length in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct Floor {
    height: usize,
    width: usize,
    free: Vec<bool>,
    cell_m: f64,
}

impl Floor {
    /// A floor of `height` x `width` cells, `free` in row-major order, each cell `cell_m` metres
    /// on a side.
    pub fn new(height: usize, width: usize, free: Vec<bool>, cell_m: f64) -> Result<Floor, PartitionError> {
        if height == 0 || width == 0 {
            return Err(PartitionError::EmptyFloor);
        }
        if free.len() != height * width {
            return Err(PartitionError::SizeMismatch { height, width, cells: free.len() });
        }
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return Err(PartitionError::InvalidCellSize(cell_m));
        }
        Ok(Floor { height, width, free, cell_m })
    }

    /// Parses rows of `.` (free) and `#` (blocked), all of one length: the tests' way of
    /// drawing a floor. Any other character is an error.
    pub fn from_ascii(rows: &[&str], cell_m: f64) -> Result<Floor, PartitionError> {
        let width = rows.first().map_or(0, |r| r.len());
        let mut free = Vec::with_capacity(rows.len() * width);
        for (row, text) in rows.iter().enumerate() {
            if text.len() != width {
                return Err(PartitionError::Ascii { row, reason: "rows differ in length" });
            }
            for ch in text.chars() {
                match ch {
                    '.' => free.push(true),
                    '#' => free.push(false),
                    _ => return Err(PartitionError::Ascii { row, reason: "only '.' and '#' are allowed" }),
                }
            }
        }
        Floor::new(rows.len(), width, free, cell_m)
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Metres per cell side.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// Square metres per cell.
    pub fn cell_area_m2(&self) -> f64 {
        self.cell_m * self.cell_m
    }

    /// Number of cells, free or not.
    pub fn len(&self) -> usize {
        self.free.len()
    }

    /// Whether the floor has no cells (never true for a constructed floor).
    pub fn is_empty(&self) -> bool {
        self.free.is_empty()
    }

    /// The free mask, row-major.
    pub fn free_mask(&self) -> &[bool] {
        &self.free
    }

    /// Whether the cell at `index` is free.
    pub fn is_free(&self, index: CellIndex) -> bool {
        self.free.get(index).copied().unwrap_or(false)
    }

    /// Whether (`row`, `col`) lies on the grid and is free; negative or too large coordinates
    /// are blocked.
    pub fn is_free_at(&self, row: isize, col: isize) -> bool {
        row >= 0
            && col >= 0
            && (row as usize) < self.height
            && (col as usize) < self.width
            && self.free[row as usize * self.width + col as usize]
    }

    /// The index of (`row`, `col`).
    pub fn index(&self, row: usize, col: usize) -> CellIndex {
        row * self.width + col
    }

    /// The (row, col) of `index`.
    pub fn row_col(&self, index: CellIndex) -> (usize, usize) {
        (index / self.width, index % self.width)
    }

    /// Number of free cells.
    pub fn free_count(&self) -> usize {
        self.free.iter().filter(|f| **f).count()
    }

    /// The up-to-four in-grid neighbours of `index` (north, west, east, south), free or not.
    pub fn neighbours4(&self, index: CellIndex) -> impl Iterator<Item = CellIndex> + '_ {
        let (row, col) = self.row_col(index);
        let north = (row > 0).then(|| index - self.width);
        let west = (col > 0).then(|| index - 1);
        let east = (col + 1 < self.width).then(|| index + 1);
        let south = (row + 1 < self.height).then(|| index + self.width);
        [north, west, east, south].into_iter().flatten()
    }

    /// Labels every free cell with its 4-connected component, numbered from 1 in row-major order
    /// of each component's first cell; blocked cells get 0. Returns the labels and each
    /// component's size (`sizes[label - 1]`).
    pub fn components(&self) -> (Vec<u32>, Vec<usize>) {
        self.components_of(|i| self.free[i])
    }

    /// [`Floor::components`] restricted to the cells for which `inside` holds (and that are
    /// free): the components of one Voronoi cell, one region or one part.
    pub fn components_of(&self, inside: impl Fn(CellIndex) -> bool) -> (Vec<u32>, Vec<usize>) {
        self.label_components(inside, |_, _| true)
    }

    /// The 4-connected components of free cells that share a nonzero `key` (cells with key 0
    /// are left out): the pieces a labelling falls into, e.g. the reachable and unreachable
    /// portions of each robot's Voronoi cell. Numbered and sized as [`Floor::components`].
    pub fn components_by_key(&self, key: &[u32]) -> (Vec<u32>, Vec<usize>) {
        self.label_components(|cell| key[cell] != 0, |cell, next| key[next] == key[cell])
    }

    /// Breadth-first labelling of the free cells for which `include` holds, a step from `cell`
    /// to its 4-neighbour `next` allowed when `joins(cell, next)` holds too.
    fn label_components(
        &self,
        include: impl Fn(CellIndex) -> bool,
        joins: impl Fn(CellIndex, CellIndex) -> bool,
    ) -> (Vec<u32>, Vec<usize>) {
        let mut labels = vec![0u32; self.len()];
        let mut sizes = Vec::new();
        let mut queue = VecDeque::new();
        for start in 0..self.len() {
            if labels[start] != 0 || !self.free[start] || !include(start) {
                continue;
            }
            sizes.push(0);
            let label = sizes.len() as u32;
            labels[start] = label;
            queue.push_back(start);
            while let Some(cell) = queue.pop_front() {
                sizes[label as usize - 1] += 1;
                for next in self.neighbours4(cell) {
                    if labels[next] == 0 && self.free[next] && include(next) && joins(cell, next) {
                        labels[next] = label;
                        queue.push_back(next);
                    }
                }
            }
        }
        (labels, sizes)
    }

    /// The largest 4-connected free component (the first in row-major order among equals) as a
    /// floor of the same size where every other cell is blocked, and the number of free cells
    /// left out. The pipeline partitions this component and reports the rest as unreachable.
    pub fn largest_component(&self) -> Result<(Floor, usize), PartitionError> {
        let (labels, sizes) = self.components();
        let Some((best, _)) = sizes.iter().enumerate().max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(&a.0))) else {
            return Err(PartitionError::NoFreeCell);
        };
        let keep = best as u32 + 1;
        let free: Vec<bool> = labels.iter().map(|l| *l == keep).collect();
        let left_out = self.free_count() - sizes[best];
        Ok((Floor { height: self.height, width: self.width, free, cell_m: self.cell_m }, left_out))
    }

    /// Breadth-first 4-connected step counts from `sources` over the free cells for which
    /// `inside` holds; `u32::MAX` where unreachable. The geodesic distance of the pipeline
    /// (assignment costs, Voronoi cells by path length) in cells.
    pub fn distances_from(&self, sources: &[CellIndex], inside: impl Fn(CellIndex) -> bool) -> Vec<u32> {
        let mut distance = vec![u32::MAX; self.len()];
        let mut queue = VecDeque::new();
        for &source in sources {
            if self.is_free(source) && inside(source) && distance[source] == u32::MAX {
                distance[source] = 0;
                queue.push_back(source);
            }
        }
        while let Some(cell) = queue.pop_front() {
            let next_distance = distance[cell] + 1;
            for next in self.neighbours4(cell) {
                if distance[next] == u32::MAX && self.free[next] && inside(next) {
                    distance[next] = next_distance;
                    queue.push_back(next);
                }
            }
        }
        distance
    }

    /// The floor with every cell for which `blocked` holds made blocked (the others unchanged).
    pub fn with_blocked(&self, blocked: impl Fn(CellIndex) -> bool) -> Floor {
        let free = (0..self.len()).map(|i| self.free[i] && !blocked(i)).collect();
        Floor { height: self.height, width: self.width, free, cell_m: self.cell_m }
    }

    /// Coarsens by `k` cells per side: a coarse cell is free only if all its cells are; the
    /// partial cells along the south and east edges are blocked. Tests partition downsampled
    /// copies of full-resolution plans to stay fast.
    pub fn downsample(&self, k: usize) -> Floor {
        let k = k.max(1);
        let height = self.height.div_ceil(k);
        let width = self.width.div_ceil(k);
        let mut free = vec![false; height * width];
        for row in 0..height {
            for col in 0..width {
                let whole = (row + 1) * k <= self.height && (col + 1) * k <= self.width;
                free[row * width + col] =
                    whole && (row * k..(row + 1) * k).all(|r| (col * k..(col + 1) * k).all(|c| self.free[r * self.width + c]));
            }
        }
        Floor { height, width, free, cell_m: self.cell_m * k as f64 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn components_are_four_connected() {
        let floor = Floor::from_ascii(&["..#", "##.", "..."], 1.0).unwrap();
        let (labels, sizes) = floor.components();
        // The top-left pair touches the rest only diagonally.
        assert_eq!(sizes, vec![2, 4]);
        assert_eq!(labels[0], 1);
        assert_eq!(labels[5], 2);
        let (largest, left_out) = floor.largest_component().unwrap();
        assert_eq!(largest.free_count(), 4);
        assert_eq!(left_out, 2);
    }

    #[test]
    fn components_by_key_split_a_label_cut_by_a_wall() {
        let floor = Floor::from_ascii(&[".#.", "..."], 1.0).unwrap();
        // Key 1 on both top cells (cut apart by the wall) and key 2 on the bottom row.
        let (labels, sizes) = floor.components_by_key(&[1, 0, 1, 2, 2, 2]);
        assert_eq!(sizes, vec![1, 1, 3]);
        assert_ne!(labels[0], labels[2]);
        assert_eq!(labels[3], labels[5]);
    }

    #[test]
    fn distances_go_around_walls() {
        let floor = Floor::from_ascii(&["...", ".#.", "..."], 1.0).unwrap();
        let d = floor.distances_from(&[0], |_| true);
        assert_eq!(d[8], 4);
        assert_eq!(d[4], u32::MAX);
    }

    #[test]
    fn bad_floors_are_named_errors() {
        assert_eq!(Floor::from_ascii(&["..", "."], 1.0), Err(PartitionError::Ascii { row: 1, reason: "rows differ in length" }));
        assert_eq!(Floor::new(0, 3, vec![], 1.0), Err(PartitionError::EmptyFloor));
        assert_eq!(Floor::new(1, 1, vec![true], 0.0), Err(PartitionError::InvalidCellSize(0.0)));
        assert_eq!(Floor::from_ascii(&["##"], 1.0).unwrap().largest_component(), Err(PartitionError::NoFreeCell));
    }

    #[test]
    fn downsampling_keeps_only_wholly_free_cells() {
        let floor = Floor::from_ascii(&["....#", ".....", "....."], 0.05).unwrap();
        let coarse = floor.downsample(2);
        assert_eq!((coarse.height(), coarse.width()), (2, 3));
        assert_eq!(coarse.free_mask(), &[true, true, false, false, false, false]);
        assert!((coarse.cell_m() - 0.1).abs() < 1e-12);
    }
}
