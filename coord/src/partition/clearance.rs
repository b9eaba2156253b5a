//! Clearance of free space (thesis 6.6, step 5): for every free cell, its Euclidean distance to
//! the nearest blocked cell and that cell itself, the cell's *basis point* in Thrun 1998's words.
//! The Voronoi graph ([`super::voronoi`]), the critical points and the critical lines
//! ([`super::critical`]) all read it.
//!
//! The transform is exact, not a chamfer approximation: squared distances are integers, computed
//! by the two-pass lower-envelope algorithm of Felzenszwalb and Huttenlocher ("Distance
//! Transforms of Sampled Functions", 2012). A first pass finds, in every column, the nearest
//! blocked row; a second pass, row by row, takes the lower envelope of the parabolas
//! `(x - q)^2 + column_distance(q)^2` over the columns `q` and keeps which parabola wins, so the
//! argmin (the feature transform) comes for free. Both passes are linear, so the whole transform
//! is O(cells). No crate in the workspace offers a feature transform, so it is written here.
//!
//! The floor is treated as walled in: the ring of cells just outside the grid counts as blocked,
//! so a free cell on the edge has clearance 1 and may have a basis point outside the grid
//! (row or column `-1`, `height` or `width`). Blocked cells have clearance 0 and are their own
//! basis point.

use super::{CellIndex, Floor};

/// A blocked cell nearest to some free cell: in-grid, or on the ring just outside the grid
/// (row `-1` or `height`, column `-1` or `width`), which counts as wall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct BasisPoint {
    /// Row, `-1..=height`.
    pub row: i32,
    /// Column, `-1..=width`.
    pub col: i32,
}

impl BasisPoint {
    /// Squared Euclidean distance from this point to the centre of (`row`, `col`), in cells².
    pub fn squared_distance_to(self, row: usize, col: usize) -> u32 {
        let dr = i64::from(self.row) - row as i64;
        let dc = i64::from(self.col) - col as i64;
        (dr * dr + dc * dc) as u32
    }

    /// Chebyshev (king-move) distance between two basis points: 0 or 1 for the same or touching
    /// cells of one wall.
    pub fn chebyshev(self, other: BasisPoint) -> u32 {
        self.row.abs_diff(other.row).max(self.col.abs_diff(other.col))
    }
}

/// The exact Euclidean distance transform of a floor's free space with its feature transform.
#[derive(Debug, Clone, PartialEq)]
pub struct Clearance {
    width: usize,
    squared: Vec<u32>,
    distance: Vec<f32>,
    basis: Vec<BasisPoint>,
}

impl Clearance {
    /// The clearance of every cell of `floor` (0 on blocked cells), with one nearest blocked cell
    /// per cell. Where several blocked cells are equally near, the one kept is a deterministic
    /// function of the floor (the envelope keeps the earlier parabola on exact ties).
    pub fn compute(floor: &Floor) -> Clearance {
        let (height, width) = (floor.height(), floor.width());
        // Work on a grid padded by one blocked cell on every side: the outside-is-wall rule,
        // and it guarantees every padded column and row has a blocked cell.
        let (ph, pw) = (height + 2, width + 2);
        let blocked =
            |pr: usize, pc: usize| pr == 0 || pc == 0 || pr == ph - 1 || pc == pw - 1 || !floor.is_free((pr - 1) * width + (pc - 1));

        // Pass 1: per column, the nearest blocked row above (forward sweep) and below (backward
        // sweep), row by row so the memory walk stays sequential.
        let mut nearest_row = vec![0i32; ph * pw];
        for pr in 0..ph {
            for pc in 0..pw {
                nearest_row[pr * pw + pc] = if blocked(pr, pc) { pr as i32 } else { nearest_row[(pr - 1) * pw + pc] };
            }
        }
        let mut below = vec![(ph - 1) as i32; pw];
        for pr in (0..ph).rev() {
            for pc in 0..pw {
                if blocked(pr, pc) {
                    below[pc] = pr as i32;
                }
                let (here, up) = (pr as i32, nearest_row[pr * pw + pc]);
                // Ties go to the row above, so the choice is fixed by the floor alone.
                if below[pc] - here < here - up {
                    nearest_row[pr * pw + pc] = below[pc];
                }
            }
        }

        // Pass 2: per interior row, the lower envelope of the column parabolas.
        let cells = height * width;
        let mut squared = vec![0u32; cells];
        let mut basis = vec![BasisPoint { row: 0, col: 0 }; cells];
        let mut f = vec![0f64; pw];
        let mut v = vec![0usize; pw];
        let mut z = vec![0f64; pw + 1];
        let mut nearest_col = vec![0usize; pw];
        for pr in 1..=height {
            for (pc, fq) in f.iter_mut().enumerate() {
                let d = pr as f64 - f64::from(nearest_row[pr * pw + pc]);
                *fq = d * d;
            }
            // Integers below ~1e7 and their quotients: f64 compares the intersections exactly
            // enough (two distinct quotients with denominators below 2*pw differ by far more
            // than an ulp), so the envelope equals the integer one.
            lower_envelope(&f, &mut v, &mut z, &mut nearest_col);
            for (q, &p) in nearest_col.iter().enumerate().take(width + 1).skip(1) {
                let index = (pr - 1) * width + (q - 1);
                let dq = q as i64 - p as i64;
                squared[index] = (dq * dq) as u32 + f[p] as u32;
                basis[index] = BasisPoint { row: nearest_row[pr * pw + p] - 1, col: p as i32 - 1 };
            }
        }
        let distance = squared.iter().map(|&s| (s as f32).sqrt()).collect();
        Clearance { width, squared, distance, basis }
    }

    /// Clearance of `cell` in cells (0 for a blocked cell).
    pub fn distance(&self, cell: CellIndex) -> f32 {
        self.distance[cell]
    }

    /// Every cell's clearance in cells, row-major.
    pub fn distances(&self) -> &[f32] {
        &self.distance
    }

    /// Squared clearance of `cell` in cells², exact.
    pub fn squared(&self, cell: CellIndex) -> u32 {
        self.squared[cell]
    }

    /// The nearest blocked cell of `cell` (itself if blocked).
    pub fn basis(&self, cell: CellIndex) -> BasisPoint {
        self.basis[cell]
    }

    /// Every cell's nearest blocked cell, row-major.
    pub fn bases(&self) -> &[BasisPoint] {
        &self.basis
    }

    /// Columns of the floor this was computed on.
    pub fn width(&self) -> usize {
        self.width
    }
}

/// One dimension of Felzenszwalb and Huttenlocher's distance transform: for every `q`, the `p`
/// that minimises `(q - p)² + f[p]`, written to `argmin[q]`, found by the lower envelope of the
/// parabolas rooted at every `p` (on exact ties the earlier parabola is kept). `hull` and
/// `bounds` are scratch space of at least `f.len()` and `f.len() + 1` entries. The one
/// envelope of the crate: the clearance here and DARP's Euclidean distances both use it.
pub(super) fn lower_envelope(f: &[f64], hull: &mut [usize], bounds: &mut [f64], argmin: &mut [usize]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let mut k = 0usize;
    hull[0] = 0;
    bounds[0] = f64::NEG_INFINITY;
    bounds[1] = f64::INFINITY;
    for q in 1..n {
        let fq = f[q] + (q * q) as f64;
        let mut s;
        loop {
            let p = hull[k];
            s = (fq - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64));
            if s <= bounds[k] {
                // bounds[0] is minus infinity and `s` finite, so k > 0 here.
                k -= 1;
            } else {
                break;
            }
        }
        k += 1;
        hull[k] = q;
        bounds[k] = s;
        bounds[k + 1] = f64::INFINITY;
    }
    k = 0;
    for (q, slot) in argmin.iter_mut().enumerate().take(n) {
        while bounds[k + 1] < q as f64 {
            k += 1;
        }
        *slot = hull[k];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Brute force: the minimum squared distance to every blocked cell and every cell of the
    /// outside ring.
    fn brute_force(floor: &Floor) -> Vec<u32> {
        let (h, w) = (floor.height() as i32, floor.width() as i32);
        let mut obstacles = Vec::new();
        for r in -1..=h {
            for c in -1..=w {
                if !floor.is_free_at(r as isize, c as isize) {
                    obstacles.push(BasisPoint { row: r, col: c });
                }
            }
        }
        (0..floor.len())
            .map(|i| {
                let (r, c) = floor.row_col(i);
                obstacles.iter().map(|b| b.squared_distance_to(r, c)).min().unwrap()
            })
            .collect()
    }

    proptest! {
        #[test]
        fn transform_is_exact(height in 1usize..14, width in 1usize..14, seed in any::<u64>(), density in 0.0f64..0.6) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let free: Vec<bool> = (0..height * width).map(|_| !rng.random_bool(density)).collect();
            let floor = Floor::new(height, width, free, 1.0).unwrap();
            let clearance = Clearance::compute(&floor);
            let expected = brute_force(&floor);
            for (i, &want) in expected.iter().enumerate() {
                let (r, c) = floor.row_col(i);
                prop_assert_eq!(clearance.squared(i), want, "cell {:?}", (r, c));
                let b = clearance.basis(i);
                // The basis point is blocked (or outside) and realises the distance.
                prop_assert!(!floor.is_free_at(b.row as isize, b.col as isize));
                prop_assert_eq!(b.squared_distance_to(r, c), want);
                prop_assert!((clearance.distance(i) - (want as f32).sqrt()).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn open_floor_is_walled_by_the_outside() {
        let floor = Floor::from_ascii(&[".....", ".....", "....."], 1.0).unwrap();
        let clearance = Clearance::compute(&floor);
        // The centre (1, 2) is 2 cells from the outside ring north and south, 3 east and west.
        assert_eq!(clearance.squared(floor.index(1, 2)), 4);
        assert_eq!(clearance.squared(floor.index(0, 0)), 1);
        let b = clearance.basis(floor.index(0, 4));
        assert!(b.row == -1 || b.col == 5);
    }

    #[test]
    fn large_floor_is_linear_enough() {
        // 400k cells (a 1000 m² plan at 0.05 m): must finish quickly even in the test profile.
        let (h, w) = (500, 800);
        let free: Vec<bool> = (0..h * w).map(|i| (i / w) % 50 != 0 || (i % w) % 40 < 4).collect();
        let floor = Floor::new(h, w, free, 0.05).unwrap();
        let clearance = Clearance::compute(&floor);
        // A cell midway between two walls 50 rows apart.
        assert_eq!(clearance.squared(floor.index(25, 30)), 25 * 25);
    }
}
