//! Thrun 1998's Voronoi graph of free space (thesis 6.6, step 5): the free points that are
//! equally near two or more different basis points, the skeleton that runs down the middle of
//! every corridor, door and room. Critical points ([`super::critical`]) are searched on it.
//!
//! On a grid no cell is exactly equidistant in general, so the graph is the discrete rule of Lau,
//! Sprunk and Burgard ("Efficient grid-based spatial representations for robot navigation in
//! dynamic environments", 2013), restated:
//!
//! - two 4-adjacent free cells `p` and `q` whose basis points are *different walls*, i.e. more
//!   than one cell apart (Chebyshev distance > 1, so two cells of one straight or diagonal wall
//!   never count), straddle the Voronoi line;
//! - of the two, the one that lies closer to the line is marked: `p`'s *stability* is how much
//!   farther `q`'s basis point is from `p` than `p`'s own (`|p - b(q)|² - |p - b(p)|²`), and the
//!   cell with the smaller stability is on the graph. On a tie (a corridor of even width, whose
//!   medial line runs between two rows of cells) only the lower cell index is marked, so the
//!   graph stays one cell wide there instead of Lau's two;
//! - a free cell squeezed between two blocked cells (north and south, or east and west, the
//!   outside counting as blocked) is exactly equidistant from both and is always on the graph:
//!   that keeps one-cell passages on it, which the pair rule misses when both sides of the cell
//!   share its basis point.
//!
//! Unlike Lau, cells right next to a wall are not excluded (a two-cell door has clearance 1 and
//! must be on the graph for its critical point to exist). No spur is pruned: the branches that
//! run into concave room corners stay, since their clearance falls monotonically towards the
//! corner and the tests of the critical points ([`super::critical`], rules 1 and 4: the graph
//! runs through the point, walls on opposite sides) keep their tips from becoming critical
//! points. The graph is mostly one cell wide and 8-connected, in places two cells wide; nothing
//! downstream counts on it being thinner.

use super::clearance::Clearance;
use super::{CellIndex, Floor};

/// The Voronoi graph as a per-cell mask (row-major): `true` for graph cells, always free.
pub fn voronoi_mask(floor: &Floor, clearance: &Clearance) -> Vec<bool> {
    let (height, width) = (floor.height(), floor.width());
    let mut mask = vec![false; floor.len()];
    for row in 0..height {
        for col in 0..width {
            let p = floor.index(row, col);
            if !floor.is_free(p) {
                continue;
            }
            let (r, c) = (row as isize, col as isize);
            let squeezed = (!floor.is_free_at(r - 1, c) && !floor.is_free_at(r + 1, c))
                || (!floor.is_free_at(r, c - 1) && !floor.is_free_at(r, c + 1));
            if squeezed {
                mask[p] = true;
            }
            // Each unordered 4-adjacent pair once: p and its east or south neighbour.
            let east = (col + 1 < width).then(|| (p + 1, row, col + 1));
            let south = (row + 1 < height).then(|| (p + width, row + 1, col));
            for (q, qr, qc) in [east, south].into_iter().flatten() {
                if !floor.is_free(q) {
                    continue;
                }
                let (bp, bq) = (clearance.basis(p), clearance.basis(q));
                if bp.chebyshev(bq) <= 1 {
                    continue;
                }
                // Both are >= 0 because each basis point is its own cell's nearest.
                let stability_p = bq.squared_distance_to(row, col) - clearance.squared(p);
                let stability_q = bp.squared_distance_to(qr, qc) - clearance.squared(q);
                if stability_p <= stability_q {
                    mask[p] = true;
                } else {
                    mask[q] = true;
                }
            }
        }
    }
    mask
}

/// The Voronoi graph (step 5): its cells in increasing index order.
pub fn voronoi_graph(floor: &Floor, clearance: &Clearance) -> Vec<CellIndex> {
    voronoi_mask(floor, clearance).iter().enumerate().filter_map(|(i, &on)| on.then_some(i)).collect()
}

/// The up-to-eight in-grid neighbours of `cell` (row-major order of the 3x3 window): the
/// graph's own connectivity, since a skeleton one cell wide runs diagonally.
pub fn neighbours8(floor: &Floor, cell: CellIndex) -> impl Iterator<Item = CellIndex> + '_ {
    let (row, col) = floor.row_col(cell);
    let (h, w) = (floor.height() as isize, floor.width() as isize);
    (-1isize..=1).flat_map(move |dr| (-1isize..=1).map(move |dc| (dr, dc))).filter_map(move |(dr, dc)| {
        let (r, c) = (row as isize + dr, col as isize + dc);
        ((dr, dc) != (0, 0) && r >= 0 && c >= 0 && r < h && c < w).then(|| r as usize * w as usize + c as usize)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph_of(rows: &[&str]) -> (Floor, Vec<bool>) {
        let floor = Floor::from_ascii(rows, 1.0).unwrap();
        let clearance = Clearance::compute(&floor);
        let mask = voronoi_mask(&floor, &clearance);
        (floor, mask)
    }

    #[test]
    fn even_corridor_gives_one_thin_line() {
        // Four free rows between walls: the medial line runs between rows 2 and 3.
        let (floor, mask) =
            graph_of(&["##############", "#............#", "#............#", "#............#", "#............#", "##############"]);
        // Away from the ends, each column has exactly one graph cell, on row 2 or 3.
        for col in 4..10 {
            let on: Vec<usize> = (0..6).filter(|&r| mask[floor.index(r, col)]).collect();
            assert_eq!(on, vec![2], "column {col}");
        }
    }

    #[test]
    fn doors_and_one_cell_passages_are_on_the_graph() {
        let (floor, mask) = graph_of(&["#######", "#.....#", "#.....#", "###..##", "#.....#", "#.....#", "#######"]);
        // The two-cell door of row 3: exactly one of its cells is marked.
        assert_eq!(mask[floor.index(3, 3)] as u8 + mask[floor.index(3, 4)] as u8, 1);
        let (floor, mask) = graph_of(&["#####", "#...#", "##.##", "#...#", "#####"]);
        assert!(mask[floor.index(2, 2)]);
        // A cell next to a straight wall with the wall's cells as its neighbours' basis points
        // is not on the graph.
        let (floor, mask) = graph_of(&["..........", "..........", "..........", "..........", ".........."]);
        assert!(!mask[floor.index(0, 5)]);
        assert!(mask.iter().enumerate().all(|(i, &on)| !on || floor.is_free(i)));
    }

    #[test]
    fn neighbours8_stay_on_the_grid() {
        let floor = Floor::from_ascii(&["...", "...", "..."], 1.0).unwrap();
        assert_eq!(neighbours8(&floor, 0).collect::<Vec<_>>(), vec![1, 3, 4]);
        assert_eq!(neighbours8(&floor, 4).count(), 8);
    }
}
