//! Critical points and critical lines (thesis 6.6, steps 6-8): the narrow places of the Voronoi
//! graph and the segments that close them, after Thrun 1998.
//!
//! - A *critical point* (step 6) is a graph cell that locally minimises clearance along the
//!   graph. Here, a graph cell `p` is critical when all of the following hold:
//!   1. it lies on a line of the graph, not at a junction or a tip: the graph cells exactly two
//!      steps from `p` along the graph (8-connected steps over graph cells) form exactly two
//!      8-connected clusters, and these lie on opposite sides of `p` (the mean directions from
//!      `p` to the two clusters are more than 90° apart, which a V-shaped tip fails). This is Thrun's "exactly two neighbours on the graph", read over a
//!      ring of radius 2 so that it also holds where the graph is two cells wide or turns a
//!      corner; the tips of the branches that run into room corners fail it;
//!   2. no graph cell within `radius` steps along the graph has a strictly smaller clearance
//!      (exact squared distances, so a plateau of equal clearance is critical throughout, which
//!      is how the thesis's *Clines* arise along corridors and rooms of constant width);
//!   3. its clearance is at most the widest passage worth closing
//!      ([`CriticalParams::max_clearance_cells`]): a critical line across a hall is not a door;
//!   4. its two basis points (below) lie on opposite sides: the directions from the point to
//!      them are at least [`CriticalParams::min_basis_angle_deg`] apart (the Voronoi
//!      segmentation evaluated by Bormann et al., "Room segmentation: survey, implementation,
//!      and analysis", 2016, checks a similar angle). Without it the tips of the branches into two neighbouring room corners, which meet in a V, pass
//!      rule 1 and would cut the corners off.
//! - *Clines* (step 8): critical points that follow one another along the graph (two critical
//!   cells within two graph steps of each other belong to one run) form runs; a run of more
//!   than two cells keeps only its middle cell, the one nearest the run's centroid (ties to the
//!   lower index), so a corridor is cut once rather than along its length. Runs of one or two
//!   cells are kept whole, as the thesis deletes only longer runs.
//! - A *critical line* (step 7) joins a kept critical point to its two basis points, one on each
//!   side of the passage. The first is the cell's own nearest blocked cell; the second is the
//!   nearest (to the point) of the basis points of the cells in its 3x3 window (5x5 if the 3x3
//!   has none) that lies on another wall, i.e. more than one cell from the first: the wall the
//!   Voronoi rule saw across the line. Each half is rasterised by Bresenham's algorithm from the
//!   point outwards and stops at the first blocked cell; the line is the free cells crossed.
//!   Bresenham's lines are 8-connected, which is enough to cut free space into 4-connected
//!   pieces.

use std::collections::VecDeque;

use super::clearance::{BasisPoint, Clearance};
use super::voronoi::neighbours8;
use super::{CellIndex, Floor};

/// Tunables of steps 6-8 in cells (the pipeline converts from metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CriticalParams {
    /// How far along the graph, in graph steps, a critical point must be a clearance minimum
    /// (at least 2 is sensible).
    pub radius_cells: usize,
    /// Points with a larger clearance (in cells) are not critical: wider than a passage.
    pub max_clearance_cells: f64,
    /// The smallest angle, in degrees, between the directions from a critical point to its two
    /// basis points: a passage has walls on opposite sides (180°), the tip of a branch in a
    /// room corner has them at right angles.
    pub min_basis_angle_deg: f64,
}

/// One critical line: the point, its two basis points and the free cells between them.
#[derive(Debug, Clone, PartialEq)]
pub struct CriticalLine {
    /// The kept critical point the line passes through.
    pub point: CellIndex,
    /// The two blocked cells (possibly on the outside ring) the line runs between.
    pub basis: [BasisPoint; 2],
    /// The free cells of the line, from the first basis point's side to the second's.
    pub cells: Vec<CellIndex>,
}

/// Steps 6 and 8 (Clines): every critical point, and the ones kept after each run of more than
/// two is reduced to its middle. Both in increasing index order; `graph` is the Voronoi graph.
pub fn critical_points(
    floor: &Floor,
    clearance: &Clearance,
    graph: &[CellIndex],
    params: &CriticalParams,
) -> (Vec<CellIndex>, Vec<CellIndex>) {
    let mut on_graph = vec![false; floor.len()];
    for &g in graph {
        on_graph[g] = true;
    }
    let radius = params.radius_cells.max(2) as u32;
    let max_squared = params.max_clearance_cells * params.max_clearance_cells;
    let mut walk = GraphWalk::new(floor.len());
    let mut critical = Vec::new();
    for &p in graph {
        if f64::from(clearance.squared(p)) > max_squared {
            continue;
        }
        let own = clearance.squared(p);
        let mut minimum = true;
        walk.run(floor, &on_graph, p, radius, |q, _| {
            if clearance.squared(q) < own {
                minimum = false;
            }
            minimum
        });
        if !minimum {
            continue;
        }
        let ring: Vec<CellIndex> = walk.reached.iter().filter(|&&(_, d)| d == 2).map(|&(q, _)| q).collect();
        if runs_through(floor, p, &ring) && faces_two_walls(floor, clearance, p, params.min_basis_angle_deg) {
            critical.push(p);
        }
    }

    // Runs: critical cells joined when within two graph steps of each other.
    let mut is_critical = vec![false; floor.len()];
    for &c in &critical {
        is_critical[c] = true;
    }
    let mut run_of = vec![usize::MAX; floor.len()];
    let mut runs: Vec<Vec<CellIndex>> = Vec::new();
    for &start in &critical {
        if run_of[start] != usize::MAX {
            continue;
        }
        let id = runs.len();
        run_of[start] = id;
        let mut members = vec![start];
        let mut next = 0;
        while next < members.len() {
            let c = members[next];
            next += 1;
            walk.run(floor, &on_graph, c, 2, |_, _| true);
            for &(q, _) in &walk.reached {
                if is_critical[q] && run_of[q] == usize::MAX {
                    run_of[q] = id;
                    members.push(q);
                }
            }
        }
        members.sort_unstable();
        runs.push(members);
    }
    let mut kept: Vec<CellIndex> =
        runs.iter().flat_map(|run| if run.len() > 2 { vec![middle_of(floor, run)] } else { run.clone() }).collect();
    kept.sort_unstable();
    (critical, kept)
}

/// Step 7: the critical line through each of `points`, in the same order.
pub fn critical_lines(floor: &Floor, clearance: &Clearance, points: &[CellIndex]) -> Vec<CriticalLine> {
    points
        .iter()
        .map(|&p| {
            let first = clearance.basis(p);
            let second = opposite_basis(floor, clearance, p, first);
            let (row, col) = floor.row_col(p);
            let mut cells = ray(floor, (row as i32, col as i32), first);
            cells.reverse();
            cells.pop(); // p itself, added back as the start of the second half
            cells.extend(ray(floor, (row as i32, col as i32), second));
            CriticalLine { point: p, basis: [first, second], cells }
        })
        .collect()
}

/// Rule 1 of the module doc: `ring` (the graph cells two steps from `p`) is two clusters on
/// opposite sides of `p` (their mean directions more than 90° apart).
fn runs_through(floor: &Floor, p: CellIndex, ring: &[CellIndex]) -> bool {
    let (cluster, count) = clusters8(floor, ring);
    if count != 2 {
        return false;
    }
    let (row, col) = floor.row_col(p);
    let mut sum = [(0.0f64, 0.0f64); 2];
    for (&c, &k) in ring.iter().zip(&cluster) {
        let (r, cc) = floor.row_col(c);
        sum[k].0 += r as f64 - row as f64;
        sum[k].1 += cc as f64 - col as f64;
    }
    sum[0].0 * sum[1].0 + sum[0].1 * sum[1].1 < 0.0
}

/// Rule 4 of the module doc: the two basis points of `p` lie on opposite sides of it.
fn faces_two_walls(floor: &Floor, clearance: &Clearance, p: CellIndex, min_angle_deg: f64) -> bool {
    let first = clearance.basis(p);
    let second = opposite_basis(floor, clearance, p, first);
    if second == first {
        return false;
    }
    let (row, col) = floor.row_col(p);
    let v = |b: BasisPoint| (f64::from(b.row) - row as f64, f64::from(b.col) - col as f64);
    let (a, b) = (v(first), v(second));
    let cos = (a.0 * b.0 + a.1 * b.1) / ((a.0 * a.0 + a.1 * a.1).sqrt() * (b.0 * b.0 + b.1 * b.1).sqrt());
    cos <= min_angle_deg.to_radians().cos() + 1e-12
}

/// The basis point across the passage from `first`, as the module doc describes; `first` when
/// no other wall is in sight (then the line is one-sided).
fn opposite_basis(floor: &Floor, clearance: &Clearance, p: CellIndex, first: BasisPoint) -> BasisPoint {
    let (row, col) = floor.row_col(p);
    let (h, w) = (floor.height() as i32, floor.width() as i32);
    for reach in [1i32, 2] {
        let mut best: Option<(u32, std::cmp::Reverse<u32>, BasisPoint)> = None;
        for dr in -reach..=reach {
            for dc in -reach..=reach {
                let (r, c) = (row as i32 + dr, col as i32 + dc);
                // Outside the grid a cell is wall and its own basis point.
                let b = if r >= 0 && c >= 0 && r < h && c < w {
                    clearance.basis(floor.index(r as usize, c as usize))
                } else {
                    BasisPoint { row: r, col: c }
                };
                if b.chebyshev(first) <= 1 {
                    continue;
                }
                // Nearest to p first, then farthest from the first basis point, then by position.
                let sep = {
                    let (a, b2) = (i64::from(b.row - first.row), i64::from(b.col - first.col));
                    (a * a + b2 * b2) as u32
                };
                let key = (b.squared_distance_to(row, col), std::cmp::Reverse(sep), b);
                if best.is_none_or(|k| key < k) {
                    best = Some(key);
                }
            }
        }
        if let Some((_, _, b)) = best {
            return b;
        }
    }
    first
}

/// The free cells of the Bresenham segment from `from` (a free cell, included) towards `to`,
/// up to the first blocked or outside cell.
fn ray(floor: &Floor, from: (i32, i32), to: BasisPoint) -> Vec<CellIndex> {
    crate::grid::bresenham(from, (to.row, to.col))
        .take_while(|&(r, c)| floor.is_free_at(r as isize, c as isize))
        .map(|(r, c)| floor.index(r as usize, c as usize))
        .collect()
}

/// The run member nearest the run's centroid, ties to the lower index (`run` is sorted).
fn middle_of(floor: &Floor, run: &[CellIndex]) -> CellIndex {
    let n = run.len() as f64;
    let (sr, sc) = run.iter().fold((0.0, 0.0), |(a, b), &i| {
        let (r, c) = floor.row_col(i);
        (a + r as f64, b + c as f64)
    });
    let (mr, mc) = (sr / n, sc / n);
    let mut best = run[0];
    let mut best_d = f64::INFINITY;
    for &i in run {
        let (r, c) = floor.row_col(i);
        let d = (r as f64 - mr).powi(2) + (c as f64 - mc).powi(2);
        if d < best_d {
            best_d = d;
            best = i;
        }
    }
    best
}

/// The 8-connected clusters among `cells` (few cells: quadratic is fine): each cell's cluster
/// and the number of clusters.
fn clusters8(floor: &Floor, cells: &[CellIndex]) -> (Vec<usize>, usize) {
    let mut cluster = vec![usize::MAX; cells.len()];
    let mut count = 0;
    for start in 0..cells.len() {
        if cluster[start] != usize::MAX {
            continue;
        }
        cluster[start] = count;
        let mut stack = vec![start];
        while let Some(i) = stack.pop() {
            let (ri, ci) = floor.row_col(cells[i]);
            for j in 0..cells.len() {
                let (rj, cj) = floor.row_col(cells[j]);
                if cluster[j] == usize::MAX && ri.abs_diff(rj) <= 1 && ci.abs_diff(cj) <= 1 {
                    cluster[j] = count;
                    stack.push(j);
                }
            }
        }
        count += 1;
    }
    (cluster, count)
}

/// A reusable bounded breadth-first walk over graph cells, so that one walk per graph cell
/// costs only the cells it reaches.
struct GraphWalk {
    distance: Vec<u32>,
    reached: Vec<(CellIndex, u32)>,
}

impl GraphWalk {
    fn new(cells: usize) -> GraphWalk {
        GraphWalk { distance: vec![u32::MAX; cells], reached: Vec::new() }
    }

    /// Walks from `start` up to `radius` steps over cells of `on_graph`, calling `visit(cell,
    /// steps)` on every reached cell but the start; stops early when `visit` returns false.
    /// Afterwards `reached` lists the cells reached with their steps.
    fn run(&mut self, floor: &Floor, on_graph: &[bool], start: CellIndex, radius: u32, mut visit: impl FnMut(CellIndex, u32) -> bool) {
        for &(c, _) in &self.reached {
            self.distance[c] = u32::MAX;
        }
        self.reached.clear();
        self.distance[start] = 0;
        let mut queue = VecDeque::from([start]);
        'walk: while let Some(cell) = queue.pop_front() {
            let d = self.distance[cell];
            if d == radius {
                continue;
            }
            for next in neighbours8(floor, cell) {
                if on_graph[next] && self.distance[next] == u32::MAX {
                    self.distance[next] = d + 1;
                    self.reached.push((next, d + 1));
                    queue.push_back(next);
                    if !visit(next, d + 1) {
                        break 'walk;
                    }
                }
            }
        }
        self.distance[start] = u32::MAX;
        // The start is reset here; the reached cells at the next run.
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::partition::voronoi::voronoi_graph;

    fn points_of(rows: &[&str], radius_cells: usize) -> (Floor, Clearance, Vec<CellIndex>, Vec<CellIndex>) {
        let floor = Floor::from_ascii(rows, 1.0).unwrap();
        let clearance = Clearance::compute(&floor);
        let graph = voronoi_graph(&floor, &clearance);
        let (all, kept) = critical_points(
            &floor,
            &clearance,
            &graph,
            &CriticalParams { radius_cells, max_clearance_cells: 100.0, min_basis_angle_deg: 120.0 },
        );
        (floor, clearance, all, kept)
    }

    const TWO_ROOMS: [&str; 11] = [
        "###########",
        "#.........#",
        "#.........#",
        "#.........#",
        "#.........#",
        "#####..####",
        "#.........#",
        "#.........#",
        "#.........#",
        "#.........#",
        "###########",
    ];

    #[test]
    fn the_door_is_a_critical_point_and_its_line_closes_it() {
        let (floor, clearance, _, kept) = points_of(&TWO_ROOMS, 3);
        let door = [floor.index(5, 5), floor.index(5, 6)];
        assert!(kept.iter().any(|p| door.contains(p)), "kept {kept:?}");
        let lines = critical_lines(&floor, &clearance, &kept);
        let line = lines.iter().find(|l| door.contains(&l.point)).unwrap();
        let mut cells = line.cells.clone();
        cells.sort_unstable();
        assert_eq!(cells, door.to_vec());
    }

    #[test]
    fn a_corridor_cline_keeps_only_its_middle() {
        // A long corridor of constant width: every line cell of its skeleton is a minimum.
        let rows = ["####################", "#..................#", "#..................#", "#..................#", "####################"];
        let (floor, _, all, kept) = points_of(&rows, 3);
        assert!(all.len() > 2, "all {all:?}");
        assert_eq!(kept.len(), 1);
        let (r, c) = floor.row_col(kept[0]);
        assert_eq!(r, 2);
        assert!((8..=11).contains(&c), "col {c}");
    }

    #[test]
    fn rays_stop_at_walls() {
        let floor = Floor::from_ascii(&["#....#"], 1.0).unwrap();
        assert_eq!(ray(&floor, (0, 2), BasisPoint { row: 0, col: 5 }), vec![2, 3, 4]);
        assert_eq!(ray(&floor, (0, 2), BasisPoint { row: 0, col: -1 }), vec![2, 1]);
        let floor = Floor::from_ascii(&["...", "...", "..."], 1.0).unwrap();
        assert_eq!(ray(&floor, (0, 0), BasisPoint { row: 3, col: 3 }), vec![0, 4, 8]);
    }

    #[test]
    fn clusters_count_diagonal_contacts() {
        let floor = Floor::from_ascii(&["....", "....", "...."], 1.0).unwrap();
        assert_eq!(clusters8(&floor, &[0, 5, 10]).1, 1);
        assert_eq!(clusters8(&floor, &[0, 2, 8]).1, 3);
        // A V (two ring cells on one side) does not run through its tip; a line does.
        assert!(!runs_through(&floor, 0, &[2, 8]));
        assert!(runs_through(&floor, 5, &[4, 7]));
    }
}
