//! DARP, the Divide Areas algorithm of Kapoutsis, Chatzichristofis and Kosmatopoulos (J. Intell.
//! Robot. Syst. 2017): a baseline for chapter 6's balanced partitioning (thesis 6.8), from
//! outside the thesis.
//!
//! What DARP does, in our words. Every robot `i` keeps an evaluation value `E_i(x)` for every
//! free cell `x`, at first its distance to the cell; each cell belongs to the robot with the
//! least value (a Voronoi partition). Then it iterates: a robot with more cells than the fair
//! share `f = free / n` has all its values scaled up by `m_i > 1`, a robot with fewer scaled
//! down, so cells drift from crowded to starved robots along the boundaries; and a robot whose
//! region has fallen apart has its values scaled cell by cell by a correction `C_i` that is
//! smaller near the piece holding the robot and larger near the stray pieces, so the stray
//! pieces go to neighbours and the robot's own piece grows. It stops when every region is
//! 4-connected and every count is within `tolerance_cells` of the fair share.
//!
//! What this module adds to the paper, each a decision of ours:
//! - **Pieces.** DARP's cost is `n` values per node per iteration, so it does not run on floor
//!   cells but on blocks of `cell_m` (default 0.25 m), `k = round(cell_m / floor.cell_m)` floor
//!   cells per side, each block split into the 4-connected pieces of its free floor cells
//!   (within the block). A piece is DARP's node, weighted by its floor cells; two pieces are
//!   neighbours when a floor cell of one is 4-adjacent to a floor cell of the other. Blocks
//!   alone are not enough on real plans: walls 0.15-0.2 m thick at positions off the 0.25 m
//!   grid leave blocks holding floor of two rooms, such a block joins the rooms in DARP's graph
//!   though no robot can cross there, and once it is mapped back the far side has to be handed
//!   to whoever borders it (on the shipped office plan with 5 robots, parts of 228, 306, 151,
//!   34 and 32 m² from a run DARP called converged). With pieces a region is connected in the
//!   graph exactly when its floor cells are connected on the floor, and mapping back is exact.
//! - **Weights.** A piece along a wall holds fewer floor cells than a whole block, so by
//!   default (`weigh_by_floor_cells`) DARP balances floor cells: `k_i` and `f` count the floor
//!   cells of the pieces, and the tolerance is `tolerance_cells` whole blocks
//!   (`tolerance_cells * k * k` floor cells). Turned off, it is the paper's plain count of
//!   nodes (pieces).
//! - **Robots on pieces.** A robot sits on the piece holding its floor cell. When an earlier
//!   robot (lower index) already has that piece, the later one takes the nearest piece no robot
//!   has (breadth-first over the piece graph, neighbours in ascending piece order). A robot's
//!   piece is pinned to it throughout.
//! - **The update.** The paper scales by `m_i = 1 + c (k_i - f)`; we divide the difference by
//!   `f`, `m_i = 1 + c (k_i - f) / f`, so one value of `c` suits every grid size (the boundary
//!   moves by about `c (k_i - f)` cells per iteration whatever `f` is). `0 < c < 1` keeps
//!   `m_i` positive. The connectivity correction of a robot with stray pieces is
//!   `d_R(x)/max d_R - d_Q(x)/max d_Q` (distance to the robot's piece minus distance to the
//!   strays, each normalised to [0, 1]), mapped linearly onto
//!   `[1 - connectivity_variation, 1 + connectivity_variation]`. As in the authors' reference
//!   implementation, each value is also multiplied by a seeded random factor in
//!   `[1 - random_level, 1 + random_level]`, which breaks ties and cycles (a SplitMix64
//!   stream keyed by one draw per iteration of a ChaCha8 generator seeded with `seed`).
//! - **Distances.** [`DarpMetric::Euclidean`] is the paper's: straight-line distances that
//!   ignore walls. The initial `E_i` uses the distance between the centroids of the robot's
//!   piece and each piece; the correction uses an exact Euclidean distance transform over the
//!   blocks, a block being a source when one of its pieces is, and every piece reading its
//!   block's value (the pieces of one block are within a block of each other, and this metric
//!   ignores walls anyway). [`DarpMetric::Geodesic`], our default, uses breadth-first step
//!   counts over the piece graph for both. On floors with rooms the Euclidean regions keep
//!   leaking through walls into rooms they cannot reach and the correction fights the
//!   balancing: on a 40 m x 25 m floor of 5 m rooms with 4-7 robots (the test
//!   `rooms_floor_measurement` in a release build), Euclidean runs took 130-7000 iterations
//!   and one of twelve did not converge in 10000, geodesic runs all converged within 530.
//! - **Stopping.** At most `max_iterations` updates, with no restart: the authors' reference
//!   implementation relaxes the tolerance and restarts when the budget runs out, we instead
//!   return the best assignment seen and say `converged: false`. "Best" is the least worst
//!   `|k_i - f|` plus the weight of all stray pieces (which the repair will hand to others).
//! - **Back to the floor.** Each free floor cell takes its piece's part. A robot whose floor
//!   cell landed in another robot's piece (two robots in one piece) gets the shortest
//!   4-connected floor path from its cell to its own part, avoiding the other robots' cells.
//!   Then every part keeps the 4-connected piece of floor holding its robot and every other
//!   piece of floor goes to the neighbouring part it shares the longest border with (ties to
//!   the lower part), merging with that part's pieces it touches, until every part is one
//!   piece. Each hand-over lowers the number of pieces on the floor by at least one and the
//!   robots' pieces never move, so the repair ends after fewer hand-overs than there were
//!   pieces. After a converged run with one robot per piece it changes nothing
//!   ([`DarpOutcome::repaired_cells`] is 0).
//! - **Convergence on the shipped plans.** On the chapter 6 plans (`configs/maps/partition`)
//!   the paper's update often does not settle: on the hospital with 5 robots (seed 1), from
//!   iteration 250 to 2000 the worst `|k_i - f|` stays between 28 000 and 33 000 floor cells
//!   and 50 000-78 000 floor cells lie in stray pieces, three to five regions being in pieces
//!   (`c` 0.02 or 0.05 with `connectivity_variation` 0.01, 0.1 or 0.3 all behave alike). Two
//!   things drive it. A multiplicative factor on geodesic distances changes the ratio
//!   `E_i / E_j` least far away, so a favoured robot's region reaches past its neighbours into
//!   whatever lies behind them, and the small correction cannot pull it back before the
//!   balance moves again. And a dead-end room is reached through its door by everyone, so
//!   much of it flips between two robots at once. An additive update (the paper's update
//!   applied to `exp(d_i)`, which keeps geodesic regions connected) was tried and rejected:
//!   it makes every dead-end room indivisible, and the loads jumped between whole rooms. So
//!   DARP is kept as published, and a run that does not converge returns the best assignment
//!   seen ("Stopping" above).
//!
//! Not for: the thesis's own pipeline ([`super`]); DARP here only divides, it plans no
//! coverage paths (the paper's spanning-tree coverage of each region is left out).

use std::collections::{BTreeMap, VecDeque};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{CellIndex, Floor, PartitionError};

/// Which distance DARP's evaluation values and connectivity correction use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DarpMetric {
    /// Straight-line distance between piece centroids, through walls (the paper's choice).
    Euclidean,
    /// Breadth-first step count over the piece graph, around walls.
    Geodesic,
}

/// DARP's parameters (see the module docs for what each rule is).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DarpParams {
    /// Side of a block in metres; rounded to a whole number of floor cells (at least one).
    /// Default 0.25.
    pub cell_m: f64,
    /// Gain of the balancing update `m_i = 1 + c (k_i - f) / f`, strictly between 0 and 1.
    /// Default 0.05: on floors with rooms and 4-7 robots, 0.1 and more sometimes oscillate
    /// around the fair share without meeting the tolerance, 0.02 converges but more slowly.
    pub c: f64,
    /// Half-width of the connectivity correction's range `[1 - v, 1 + v]`, in [0, 1).
    /// Default 0.01 (the reference implementation's value).
    pub connectivity_variation: f64,
    /// Half-width of the random factor `[1 - r, 1 + r]` per value and iteration, in [0, 1); 0
    /// turns it off. Default 0.0001 (the reference implementation's value).
    pub random_level: f64,
    /// The largest `|k_i - f|`, in whole blocks of floor cells, that counts as balanced.
    /// Default 1.
    pub tolerance_cells: usize,
    /// Updates at most. Default 10000.
    pub max_iterations: usize,
    /// Distance used for the evaluation values and the correction. Default geodesic (module
    /// docs: why not the paper's Euclidean).
    pub metric: DarpMetric,
    /// Balance free floor cells (a piece weighs its floor cells, the tolerance is
    /// `tolerance_cells` whole blocks of floor cells) rather than pieces. Default true.
    pub weigh_by_floor_cells: bool,
    /// Seed of the random factor.
    pub seed: u64,
}

impl Default for DarpParams {
    fn default() -> Self {
        DarpParams {
            cell_m: 0.25,
            c: 0.05,
            connectivity_variation: 0.01,
            random_level: 1e-4,
            tolerance_cells: 1,
            max_iterations: 10_000,
            metric: DarpMetric::Geodesic,
            weigh_by_floor_cells: true,
            seed: 0,
        }
    }
}

/// What DARP found.
#[derive(Debug, Clone, PartialEq)]
pub struct DarpOutcome {
    /// The part (1..=n, robot `i` owns part `i + 1`) of every floor cell, 0 for blocked cells;
    /// every part is 4-connected and holds its robot's cell.
    pub part_of_cell: Vec<u32>,
    /// Updates performed on the piece graph.
    pub iterations: usize,
    /// Whether the assignment of pieces met the stopping rule (every region connected, every
    /// load within the tolerance) before the iteration budget ran out.
    pub converged: bool,
    /// Pieces of each robot's region in the returned assignment of pieces.
    pub piece_counts: Vec<usize>,
    /// Pieces in all (DARP's nodes).
    pub pieces: usize,
    /// Floor cells of each part after the repair.
    pub part_sizes: Vec<usize>,
    /// Free floor cells whose part the repair changed (a robot sharing a piece with another,
    /// or a region DARP left in pieces); 0 when DARP converged with one robot per piece.
    pub repaired_cells: usize,
    /// Floor cells per block side.
    pub coarse_cells_per_side: usize,
}

/// Divides the free cells of `floor` (one 4-connected component) among the robots standing on
/// the floor cells `robots` by DARP on the pieces of a block grid, then maps the result back to
/// the floor and repairs what is left unconnected (module docs).
pub fn darp(floor: &Floor, robots: &[CellIndex], params: &DarpParams) -> Result<DarpOutcome, PartitionError> {
    validate(params)?;
    if robots.is_empty() {
        return Err(PartitionError::ZeroRobots);
    }
    for (i, &robot) in robots.iter().enumerate() {
        if !floor.is_free(robot) {
            return Err(PartitionError::InvalidParameter {
                name: "robots",
                reason: format!("robot {i} is on cell {robot}, which is blocked or off the floor"),
            });
        }
        if let Some(j) = robots[..i].iter().position(|&other| other == robot) {
            return Err(PartitionError::InvalidParameter { name: "robots", reason: format!("robots {j} and {i} share cell {robot}") });
        }
    }
    let (_, sizes) = floor.components();
    if sizes.len() != 1 {
        return Err(PartitionError::InvalidParameter {
            name: "floor",
            reason: format!("DARP needs one 4-connected free component, the floor has {}", sizes.len()),
        });
    }

    let k = ((params.cell_m / floor.cell_m()).round() as usize).max(1);
    let graph = PieceGraph::new(floor, k);
    if robots.len() > graph.len() {
        return Err(PartitionError::TooManyRobots { robots: robots.len(), free_cells: graph.len() });
    }
    let robot_pieces = place_robots(&graph, robots.iter().map(|&r| graph.piece_of_cell[r] as usize));
    let run = divide_areas(&graph, &robot_pieces, params);

    // Every free floor cell lies in exactly one piece, so this is exact.
    let part_of_cell: Vec<u32> = graph.piece_of_cell.iter().map(|&p| if p == NONE { 0 } else { run.owner[p as usize] + 1 }).collect();
    let mut repaired = part_of_cell.clone();
    connect_displaced_robots(floor, &mut repaired, robots);
    repair_connectivity(floor, &mut repaired, robots);
    let repaired_cells = repaired.iter().zip(&part_of_cell).filter(|(a, b)| a != b).count();
    let part_of_cell = repaired;
    let mut part_sizes = vec![0usize; robots.len()];
    for &p in &part_of_cell {
        if p > 0 {
            part_sizes[p as usize - 1] += 1;
        }
    }
    tracing::debug!(iterations = run.iterations, converged = run.converged, k, pieces = graph.len(), repaired_cells, "darp done");
    Ok(DarpOutcome {
        part_of_cell,
        iterations: run.iterations,
        converged: run.converged,
        piece_counts: run.counts,
        pieces: graph.len(),
        part_sizes,
        repaired_cells,
        coarse_cells_per_side: k,
    })
}

fn validate(params: &DarpParams) -> Result<(), PartitionError> {
    let invalid = |name, reason: &str| Err(PartitionError::InvalidParameter { name, reason: reason.to_string() });
    if !(params.cell_m.is_finite() && params.cell_m > 0.0) {
        return invalid("cell_m", "must be a positive number of metres");
    }
    if !(params.c > 0.0 && params.c < 1.0) {
        return invalid("c", "must lie strictly between 0 and 1");
    }
    if !(0.0..1.0).contains(&params.connectivity_variation) {
        return invalid("connectivity_variation", "must lie in [0, 1)");
    }
    if !(0.0..1.0).contains(&params.random_level) {
        return invalid("random_level", "must lie in [0, 1)");
    }
    Ok(())
}

/// No piece: the end of a list, or a cell without a piece.
const NONE: u32 = u32::MAX;

/// DARP's nodes (module docs, "Pieces"): every `k` x `k` block of the floor (partial blocks
/// along the south and east edges) split into the 4-connected pieces of its free floor cells.
/// Two pieces are neighbours when a free floor cell of one is 4-adjacent to a free floor cell
/// of the other, so a region of pieces is 4-connected in this graph exactly when its floor
/// cells are 4-connected on the floor.
#[derive(Debug)]
struct PieceGraph {
    /// Floor cells per block side.
    k: usize,
    /// The piece of every floor cell, `NONE` for blocked cells.
    piece_of_cell: Vec<u32>,
    /// Free floor cells of every piece.
    weight: Vec<usize>,
    /// The centroid of every piece's floor cells (row, column), in blocks.
    centroid: Vec<(f64, f64)>,
    /// The neighbours of piece `p` are `adjacency[offsets[p]..offsets[p + 1]]`, ascending.
    offsets: Vec<usize>,
    /// See `offsets`.
    adjacency: Vec<u32>,
    /// The blocks as a floor, a block free when it holds a piece (for the distance transform).
    grid: Floor,
    /// The grid index of every free block.
    blocks: Vec<CellIndex>,
    /// The dense number (index into `blocks`) of every piece's block.
    block_of_piece: Vec<u32>,
}

impl PieceGraph {
    fn new(floor: &Floor, k: usize) -> PieceGraph {
        let height = floor.height().div_ceil(k);
        let width = floor.width().div_ceil(k);
        let block_of = |cell: CellIndex| {
            let (row, col) = floor.row_col(cell);
            (row / k) * width + col / k
        };
        // Pieces are the components of the free cells keyed by their block, numbered in
        // row-major order of their first floor cell.
        let key: Vec<u32> = (0..floor.len()).map(|c| if floor.is_free(c) { block_of(c) as u32 + 1 } else { 0 }).collect();
        let (labels, weight) = floor.components_by_key(&key);
        let piece_of_cell: Vec<u32> = labels.iter().map(|&l| if l == 0 { NONE } else { l - 1 }).collect();
        let count = weight.len();

        let mut sums = vec![(0usize, 0usize); count];
        let mut block_grid = vec![NONE; height * width];
        let mut piece_block = vec![0usize; count];
        let mut edges: Vec<(u32, u32)> = Vec::new();
        for cell in 0..floor.len() {
            let a = piece_of_cell[cell];
            if a == NONE {
                continue;
            }
            let (row, col) = floor.row_col(cell);
            sums[a as usize].0 += row;
            sums[a as usize].1 += col;
            piece_block[a as usize] = block_of(cell);
            block_grid[block_of(cell)] = 0;
            let east = (col + 1 < floor.width()).then(|| cell + 1);
            let south = (row + 1 < floor.height()).then(|| cell + floor.width());
            for next in [east, south].into_iter().flatten() {
                let b = piece_of_cell[next];
                if b != NONE && b != a {
                    edges.push((a, b));
                    edges.push((b, a));
                }
            }
        }
        edges.sort_unstable();
        edges.dedup();
        let mut offsets = vec![0usize; count + 1];
        for &(a, _) in &edges {
            offsets[a as usize + 1] += 1;
        }
        for p in 0..count {
            offsets[p + 1] += offsets[p];
        }
        let adjacency = edges.iter().map(|&(_, b)| b).collect();
        let centroid = sums
            .iter()
            .zip(&weight)
            .map(|(&(r, c), &w)| ((r as f64 / w as f64 + 0.5) / k as f64, (c as f64 / w as f64 + 0.5) / k as f64))
            .collect();
        let blocks: Vec<CellIndex> = (0..block_grid.len()).filter(|&b| block_grid[b] != NONE).collect();
        for (d, &b) in blocks.iter().enumerate() {
            block_grid[b] = d as u32;
        }
        let block_of_piece = piece_block.iter().map(|&b| block_grid[b]).collect();
        let free: Vec<bool> = block_grid.iter().map(|&d| d != NONE).collect();
        // `height` and `width` are at least one because the floor has cells, `free` is built to
        // size and the cell size is positive, so construction cannot fail; the fallback is
        // never taken.
        let grid = Floor::new(height, width, free, floor.cell_m() * k as f64).unwrap_or_else(|_| floor.clone());
        PieceGraph { k, piece_of_cell, weight, centroid, offsets, adjacency, grid, blocks, block_of_piece }
    }

    /// How many pieces there are.
    fn len(&self) -> usize {
        self.weight.len()
    }

    /// The neighbours of piece `p`.
    fn neighbours(&self, p: usize) -> &[u32] {
        &self.adjacency[self.offsets[p]..self.offsets[p + 1]]
    }

    /// Breadth-first step counts over the piece graph from the pieces where `source` holds,
    /// into `distance` (reused between calls); `queue` is scratch space.
    fn hops(&self, source: impl Fn(usize) -> bool, distance: &mut [f64], queue: &mut VecDeque<usize>) {
        distance.fill(f64::INFINITY);
        for (x, d) in distance.iter_mut().enumerate() {
            if source(x) {
                *d = 0.0;
                queue.push_back(x);
            }
        }
        while let Some(x) = queue.pop_front() {
            let next_distance = distance[x] + 1.0;
            for &next in self.neighbours(x) {
                if distance[next as usize] == f64::INFINITY {
                    distance[next as usize] = next_distance;
                    queue.push_back(next as usize);
                }
            }
        }
        // The floor is one component, so every piece is reached.
    }

    /// Straight-line distance, in blocks, from every piece's block to the nearest block
    /// holding a piece where `source` holds (module docs, "Distances").
    fn straight(&self, source: impl Fn(usize) -> bool, distance: &mut [f64]) {
        let mut is_source = vec![false; self.blocks.len()];
        for (x, &b) in self.block_of_piece.iter().enumerate() {
            if source(x) {
                is_source[b as usize] = true;
            }
        }
        let by_block = euclidean_distances(&self.grid, &self.blocks, |b| is_source[b]);
        for (d, &b) in distance.iter_mut().zip(&self.block_of_piece) {
            *d = by_block[b as usize];
        }
    }
}

/// Each robot's piece; a robot whose piece an earlier robot holds takes the nearest piece
/// nobody holds, breadth-first over the piece graph (module docs). The caller has checked there
/// are enough pieces.
fn place_robots(graph: &PieceGraph, wanted: impl Iterator<Item = usize>) -> Vec<usize> {
    let mut taken = vec![false; graph.len()];
    let mut placed = Vec::new();
    for start in wanted {
        let mut chosen = start;
        if taken[start] {
            let mut seen = vec![false; graph.len()];
            let mut queue = VecDeque::from([start]);
            seen[start] = true;
            while let Some(x) = queue.pop_front() {
                if !taken[x] {
                    chosen = x;
                    break;
                }
                for &next in graph.neighbours(x) {
                    if !seen[next as usize] {
                        seen[next as usize] = true;
                        queue.push_back(next as usize);
                    }
                }
            }
        }
        taken[chosen] = true;
        placed.push(chosen);
    }
    placed
}

/// The result of DARP proper on the piece graph.
struct PieceRun {
    /// The robot (0-based) of every piece.
    owner: Vec<u32>,
    iterations: usize,
    converged: bool,
    /// Pieces of each robot's region.
    counts: Vec<usize>,
}

/// DARP's iteration on the piece graph (the paper's algorithm; written here because it is the
/// baseline under study).
fn divide_areas(graph: &PieceGraph, robot_piece: &[usize], params: &DarpParams) -> PieceRun {
    let n = robot_piece.len();
    let size = graph.len();
    let mut distance = vec![0.0f64; size];
    let mut queue = VecDeque::new();

    // The evaluation values, piece-major (`value[x * n + i]`) so that the assignment reads each
    // piece's values together.
    let mut value = vec![0.0f64; n * size];
    for (i, &robot) in robot_piece.iter().enumerate() {
        match params.metric {
            DarpMetric::Euclidean => {
                let (rr, rc) = graph.centroid[robot];
                for (d, &(r, c)) in distance.iter_mut().zip(&graph.centroid) {
                    *d = ((r - rr) * (r - rr) + (c - rc) * (c - rc)).sqrt();
                }
            }
            DarpMetric::Geodesic => graph.hops(|x| x == robot, &mut distance, &mut queue),
        }
        for (x, &d) in distance.iter().enumerate() {
            value[x * n + i] = d;
        }
    }

    // What is balanced: free floor cells, or pieces (module docs).
    let weight: Vec<f64> = graph.weight.iter().map(|&w| if params.weigh_by_floor_cells { w as f64 } else { 1.0 }).collect();
    let unit = if params.weigh_by_floor_cells { (graph.k * graph.k) as f64 } else { 1.0 };
    let fair = weight.iter().sum::<f64>() / n as f64;
    let tolerance = params.tolerance_cells as f64 * unit;
    let mut is_robot = vec![false; size];
    for &r in robot_piece {
        is_robot[r] = true;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut owner = vec![0u32; size];
    let mut component = vec![0u32; size];
    let mut load = vec![0.0f64; n];
    let mut counts = vec![0usize; n];
    let mut own_piece = vec![0.0f64; n];
    // Per robot, its correction this iteration (only robots whose region is in pieces).
    let mut correction: Vec<Option<Vec<f64>>> = vec![None; n];
    let mut to_stray = vec![0.0f64; size];
    // The best assignment so far (least score, below) and its counts.
    let mut best: Option<f64> = None;
    let mut best_owner = Vec::new();
    let mut best_counts = Vec::new();
    let mut iterations = 0;
    let mut converged = false;

    loop {
        assign(&value, n, robot_piece, &is_robot, &mut owner);
        load.fill(0.0);
        counts.fill(0);
        for (x, &o) in owner.iter().enumerate() {
            load[o as usize] += weight[x];
            counts[o as usize] += 1;
        }
        label_regions(graph, &owner, &weight, robot_piece, &mut component, &mut own_piece, &mut queue);
        let disconnected: Vec<bool> = (0..n).map(|i| own_piece[i] < load[i]).collect();
        let broken = disconnected.iter().filter(|d| **d).count();
        let worst = load.iter().map(|&l| (l - fair).abs()).fold(0.0, f64::max);
        // The repair on the floor will hand the stray pieces to neighbours, so an assignment is
        // as good as its worst imbalance plus what its stray pieces weigh.
        let stray: f64 = (0..n).map(|i| load[i] - own_piece[i]).sum();
        let score = worst + stray;
        if best.is_none_or(|b| score < b) {
            best = Some(score);
            best_owner.clone_from(&owner);
            best_counts.clone_from(&counts);
        }
        if broken == 0 && worst <= tolerance {
            converged = true;
            break;
        }
        if iterations >= params.max_iterations {
            break;
        }
        iterations += 1;

        for i in 0..n {
            correction[i] = None;
            if disconnected[i] && params.connectivity_variation > 0.0 {
                let mut to_own = vec![0.0f64; size];
                let own = component[robot_piece[i]];
                connectivity_correction(graph, i as u32, &owner, &component, own, params, &mut to_own, &mut to_stray, &mut queue);
                correction[i] = Some(to_own);
            }
        }
        let scale: Vec<f64> = load.iter().map(|&l| 1.0 + params.c * (l - fair) / fair).collect();
        // One ChaCha8 draw per iteration keys a SplitMix64 stream for the per-value factors:
        // the factors need no cryptographic quality, and a ChaCha8 draw per value would cost
        // more than the rest of the iteration (rand_chacha is unoptimised in test builds).
        let mut stream = SplitMix64(rng.random::<u64>());
        let noisy = params.random_level > 0.0;
        for (x, values) in value.chunks_exact_mut(n).enumerate() {
            for (i, v) in values.iter_mut().enumerate() {
                let mut factor = scale[i];
                if let Some(c) = &correction[i] {
                    factor *= c[x];
                }
                if noisy {
                    factor *= 1.0 - params.random_level + 2.0 * params.random_level * stream.next_unit();
                }
                *v *= factor;
            }
        }
    }

    // The first pass through the loop set the best assignment.
    PieceRun { owner: best_owner, iterations, converged, counts: best_counts }
}

/// Sebastiano Vigna's SplitMix64, a tiny seeded generator for the random factors.
struct SplitMix64(u64);

impl SplitMix64 {
    /// A uniform number in [0, 1) from the top 53 bits of the next output.
    fn next_unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// Each piece to the robot with the least value (ties to the lower robot), the robots' own
/// pieces pinned to them.
fn assign(value: &[f64], n: usize, robots: &[usize], is_robot: &[bool], owner: &mut [u32]) {
    for (x, (slot, values)) in owner.iter_mut().zip(value.chunks_exact(n)).enumerate() {
        if is_robot[x] {
            continue;
        }
        let mut best = 0;
        let mut best_value = values[0];
        for (i, &v) in values.iter().enumerate().skip(1) {
            if v < best_value {
                best = i;
                best_value = v;
            }
        }
        *slot = best as u32;
    }
    for (i, &r) in robots.iter().enumerate() {
        owner[r] = i as u32;
    }
}

/// Labels the connected pieces of every robot's region in the piece graph (`component`,
/// numbered from 0) and writes the weight of the one holding each robot into `own_piece`.
fn label_regions(
    graph: &PieceGraph,
    owner: &[u32],
    weight: &[f64],
    robots: &[usize],
    component: &mut [u32],
    own_piece: &mut [f64],
    queue: &mut VecDeque<usize>,
) {
    component.fill(NONE);
    let mut sizes = Vec::new();
    for start in 0..owner.len() {
        if component[start] != NONE {
            continue;
        }
        let label = sizes.len() as u32;
        let mut total = 0.0;
        component[start] = label;
        queue.push_back(start);
        while let Some(x) = queue.pop_front() {
            total += weight[x];
            for &next in graph.neighbours(x) {
                if component[next as usize] == NONE && owner[next as usize] == owner[x] {
                    component[next as usize] = label;
                    queue.push_back(next as usize);
                }
            }
        }
        sizes.push(total);
    }
    for (slot, &r) in own_piece.iter_mut().zip(robots) {
        *slot = sizes[component[r] as usize];
    }
}

/// The paper's connectivity correction `C_i` for a robot whose region is in pieces: per piece,
/// in `[1 - v, 1 + v]`, low near the robot's connected part and high near its strays. Written
/// into `out`; `to_stray` and `queue` are scratch space.
#[allow(clippy::too_many_arguments)]
fn connectivity_correction(
    graph: &PieceGraph,
    robot: u32,
    owner: &[u32],
    component: &[u32],
    own: u32,
    params: &DarpParams,
    out: &mut [f64],
    to_stray: &mut [f64],
    queue: &mut VecDeque<usize>,
) {
    let in_own = |x: usize| component[x] == own;
    let in_stray = |x: usize| owner[x] == robot && component[x] != own;
    match params.metric {
        DarpMetric::Euclidean => {
            graph.straight(in_own, out);
            graph.straight(in_stray, to_stray);
        }
        DarpMetric::Geodesic => {
            graph.hops(in_own, out, queue);
            graph.hops(in_stray, to_stray, queue);
        }
    }
    let max_own = out.iter().copied().fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let max_stray = to_stray.iter().copied().fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let mut low = f64::INFINITY;
    let mut high = f64::NEG_INFINITY;
    for (a, b) in out.iter_mut().zip(to_stray.iter()) {
        *a = *a / max_own - b / max_stray;
        low = low.min(*a);
        high = high.max(*a);
    }
    let v = params.connectivity_variation;
    if high - low <= 0.0 {
        out.fill(1.0);
        return;
    }
    for r in out.iter_mut() {
        *r = 1.0 - v + 2.0 * v * (*r - low) / (high - low);
    }
}

/// Straight-line distance (through walls) from every dense free cell to the nearest cell where
/// `source` holds, by the exact two-pass Euclidean distance transform of Felzenszwalb and
/// Huttenlocher (2012) over the whole block grid, on the envelope that the clearance of step 5
/// uses too ([`super::clearance::lower_envelope`]).
fn euclidean_distances(coarse: &Floor, cells: &[CellIndex], source: impl Fn(usize) -> bool) -> Vec<f64> {
    let (height, width) = (coarse.height(), coarse.width());
    // A finite stand-in for infinity: far above any squared distance on a grid that fits in
    // memory, far enough below 2^53 that adding a squared index stays exact.
    const FAR: f64 = 1e15;
    let mut grid = vec![FAR; height * width];
    for (x, &cell) in cells.iter().enumerate() {
        if source(x) {
            grid[cell] = 0.0;
        }
    }
    let longest = height.max(width);
    let mut line = vec![0.0; longest];
    let mut out = vec![0.0; longest];
    let mut hull = vec![0usize; longest];
    let mut bounds = vec![0.0; longest + 1];
    let mut argmin = vec![0usize; longest];
    for col in 0..width {
        for row in 0..height {
            line[row] = grid[row * width + col];
        }
        squared_distance_1d(&line[..height], &mut out[..height], &mut hull, &mut bounds, &mut argmin);
        for row in 0..height {
            grid[row * width + col] = out[row];
        }
    }
    for row in 0..height {
        line[..width].copy_from_slice(&grid[row * width..(row + 1) * width]);
        squared_distance_1d(&line[..width], &mut out[..width], &mut hull, &mut bounds, &mut argmin);
        grid[row * width..(row + 1) * width].copy_from_slice(&out[..width]);
    }
    cells.iter().map(|&cell| grid[cell].sqrt()).collect()
}

/// One dimension of the distance transform: `out[q] = min_p (q - p)^2 + f[p]`.
fn squared_distance_1d(f: &[f64], out: &mut [f64], hull: &mut [usize], bounds: &mut [f64], argmin: &mut [usize]) {
    super::clearance::lower_envelope(f, hull, bounds, argmin);
    for (q, o) in out.iter_mut().enumerate() {
        let p = argmin[q];
        let d = q as f64 - p as f64;
        *o = d * d + f[p];
    }
}

/// Gives a robot whose floor cell lies outside its part (it shared a piece with an earlier
/// robot) the shortest floor path to its part, avoiding the other robots' cells; without such a
/// path it gets its own cell alone. Every robot's cell ends in its own part.
fn connect_displaced_robots(floor: &Floor, part: &mut [u32], robots: &[CellIndex]) {
    let mut is_robot = vec![false; floor.len()];
    for &r in robots {
        is_robot[r] = true;
    }
    for (i, &start) in robots.iter().enumerate() {
        let own = i as u32 + 1;
        if part[start] == own {
            continue;
        }
        let mut parent = vec![usize::MAX; floor.len()];
        parent[start] = start;
        let mut queue = VecDeque::from([start]);
        let mut reached = None;
        while let Some(cell) = queue.pop_front() {
            if part[cell] == own {
                reached = Some(cell);
                break;
            }
            for next in floor.neighbours4(cell) {
                if parent[next] == usize::MAX && floor.is_free(next) && !is_robot[next] {
                    parent[next] = cell;
                    queue.push_back(next);
                }
            }
        }
        if let Some(mut cell) = reached {
            while cell != start {
                part[cell] = own;
                cell = parent[cell];
            }
        }
        part[start] = own;
    }
}

/// Makes every part one 4-connected piece: the piece holding the part's robot stays, every
/// other piece goes to the neighbouring part with the longest shared border (ties to the lower
/// part) and merges with the pieces of that part it touches (module docs: why this ends).
/// Every robot's cell must already be in its own part.
fn repair_connectivity(floor: &Floor, part: &mut [u32], robots: &[CellIndex]) {
    // Pieces: 4-connected sets of floor cells of one part.
    let mut piece = vec![NONE; floor.len()];
    let mut piece_part: Vec<u32> = Vec::new();
    let mut queue = VecDeque::new();
    for start in 0..floor.len() {
        if !floor.is_free(start) || piece[start] != NONE {
            continue;
        }
        let label = piece_part.len() as u32;
        piece_part.push(part[start]);
        piece[start] = label;
        queue.push_back(start);
        while let Some(cell) = queue.pop_front() {
            for next in floor.neighbours4(cell) {
                if floor.is_free(next) && piece[next] == NONE && part[next] == part[start] {
                    piece[next] = label;
                    queue.push_back(next);
                }
            }
        }
    }
    let count = piece_part.len();
    if count == robots.len() {
        return;
    }
    let mut anchored = vec![false; count];
    for &r in robots {
        anchored[piece[r] as usize] = true;
    }
    // Shared border lengths between pieces; keys may name pieces since merged away, so they
    // are read through `find`.
    let mut border: Vec<BTreeMap<u32, usize>> = vec![BTreeMap::new(); count];
    for cell in 0..floor.len() {
        if !floor.is_free(cell) {
            continue;
        }
        let (row, col) = floor.row_col(cell);
        let east = (col + 1 < floor.width()).then(|| cell + 1);
        let south = (row + 1 < floor.height()).then(|| cell + floor.width());
        for next in [east, south].into_iter().flatten() {
            let (a, b) = (piece[cell], piece[next]);
            if floor.is_free(next) && a != b {
                *border[a as usize].entry(b).or_default() += 1;
                *border[b as usize].entry(a).or_default() += 1;
            }
        }
    }
    let mut parent: Vec<u32> = (0..count as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            let up = parent[parent[x as usize] as usize];
            parent[x as usize] = up;
            x = up;
        }
        x
    }

    let mut orphans: VecDeque<u32> = (0..count as u32).filter(|&p| !anchored[p as usize]).collect();
    while let Some(orphan) = orphans.pop_front() {
        if find(&mut parent, orphan) != orphan || anchored[orphan as usize] {
            continue;
        }
        // Border length with each other part.
        let mut by_part: BTreeMap<u32, usize> = BTreeMap::new();
        let mut touching: Vec<u32> = Vec::new();
        let keys: Vec<(u32, usize)> = border[orphan as usize].iter().map(|(&k, &v)| (k, v)).collect();
        for (key, length) in keys {
            let other = find(&mut parent, key);
            if other == orphan {
                continue;
            }
            *by_part.entry(piece_part[other as usize]).or_default() += length;
            touching.push(other);
        }
        // Pieces of one part never touch, so every neighbour is of another part; the floor is
        // one component and holds at least one anchored piece besides this one, so there is a
        // neighbour. Without one (impossible) the piece is left as it is.
        let Some((&target, _)) = by_part.iter().max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0))) else {
            continue;
        };
        let mut root = orphan;
        piece_part[orphan as usize] = target;
        touching.sort_unstable();
        touching.dedup();
        for other in touching {
            if piece_part[other as usize] != target {
                continue;
            }
            let other = find(&mut parent, other);
            if other == root {
                continue;
            }
            // Merge the smaller border map into the larger.
            let (keep, gone) = if border[root as usize].len() >= border[other as usize].len() { (root, other) } else { (other, root) };
            let moved = std::mem::take(&mut border[gone as usize]);
            for (key, length) in moved {
                *border[keep as usize].entry(key).or_default() += length;
            }
            parent[gone as usize] = keep;
            anchored[keep as usize] |= anchored[gone as usize];
            piece_part[keep as usize] = target;
            root = keep;
        }
        if !anchored[root as usize] {
            orphans.push_back(root);
        }
    }
    for cell in 0..floor.len() {
        if floor.is_free(cell) {
            let root = find(&mut parent, piece[cell]);
            part[cell] = piece_part[root as usize];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An open `height` x `width` floor at 0.05 m.
    fn open(height: usize, width: usize) -> Floor {
        Floor::new(height, width, vec![true; height * width], 0.05).unwrap()
    }

    /// A floor with a grid of rooms: outer wall, inner walls `wall` cells thick every
    /// `room` cells, and a door `door` cells wide in the middle of every wall segment.
    fn rooms(height: usize, width: usize, room: usize, wall: usize, door: usize) -> Floor {
        let mut free = vec![true; height * width];
        for row in 0..height {
            for col in 0..width {
                let outer = row < wall || col < wall || row + wall >= height || col + wall >= width;
                let in_row_wall = row % room < wall;
                let in_col_wall = col % room < wall;
                // Doors: the middle of each wall segment between two wall crossings.
                let door_in_row_wall = in_row_wall && (col % room).abs_diff(room / 2) < door / 2;
                let door_in_col_wall = in_col_wall && (row % room).abs_diff(room / 2) < door / 2;
                let blocked = outer || (in_row_wall && !door_in_row_wall) || (in_col_wall && !door_in_col_wall);
                free[row * width + col] = !blocked;
            }
        }
        Floor::new(height, width, free, 0.05).unwrap().largest_component().unwrap().0
    }

    /// The `count` free cells nearest, in row-major order, to evenly spread points.
    fn spread_robots(floor: &Floor, count: usize) -> Vec<CellIndex> {
        let free: Vec<CellIndex> = (0..floor.len()).filter(|&c| floor.is_free(c)).collect();
        (0..count).map(|i| free[(2 * i + 1) * free.len() / (2 * count)]).collect()
    }

    /// `count` distinct free cells drawn with a seeded generator.
    fn random_robots(floor: &Floor, count: usize, seed: u64) -> Vec<CellIndex> {
        let free: Vec<CellIndex> = (0..floor.len()).filter(|&c| floor.is_free(c)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut robots: Vec<CellIndex> = Vec::new();
        while robots.len() < count {
            let cell = free[rng.random_range(0..free.len())];
            if !robots.contains(&cell) {
                robots.push(cell);
            }
        }
        robots
    }

    /// Every free cell in a part 1..=n, blocked cells 0, each part one 4-connected piece holding
    /// its robot. Returns the part sizes.
    fn assert_valid(floor: &Floor, robots: &[CellIndex], outcome: &DarpOutcome) -> Vec<usize> {
        let n = robots.len() as u32;
        assert_eq!(outcome.part_of_cell.len(), floor.len());
        for (cell, &p) in outcome.part_of_cell.iter().enumerate() {
            if floor.is_free(cell) {
                assert!((1..=n).contains(&p), "free cell {cell} in part {p}");
            } else {
                assert_eq!(p, 0, "blocked cell {cell} in part {p}");
            }
        }
        let mut sizes = Vec::new();
        for (i, &robot) in robots.iter().enumerate() {
            let p = i as u32 + 1;
            assert_eq!(outcome.part_of_cell[robot], p, "robot {i} outside its part");
            let (_, pieces) = floor.components_of(|c| outcome.part_of_cell[c] == p);
            assert_eq!(pieces.len(), 1, "part {p} in {} pieces", pieces.len());
            sizes.push(pieces[0]);
        }
        assert_eq!(sizes.iter().sum::<usize>(), floor.free_count());
        sizes
    }

    #[test]
    fn open_square_converges_within_tolerance() {
        let floor = open(100, 100);
        let robots = [floor.index(5, 5), floor.index(10, 90), floor.index(90, 50), floor.index(50, 52)];
        let params = DarpParams::default();
        let outcome = darp(&floor, &robots, &params).unwrap();
        assert!(outcome.converged, "{outcome:?}");
        assert_eq!(outcome.coarse_cells_per_side, 5);
        let fair = 400.0 / 4.0;
        for &count in &outcome.piece_counts {
            assert!((count as f64 - fair).abs() <= 1.0, "{:?}", outcome.piece_counts);
        }
        assert!(outcome.iterations > 0);
        let sizes = assert_valid(&floor, &robots, &outcome);
        // On an open floor every block is one whole piece, and the floor parts are DARP's regions.
        for (size, count) in sizes.iter().zip(&outcome.piece_counts) {
            assert_eq!(*size, count * 25);
        }
    }

    #[test]
    fn geodesic_metric_converges_on_rooms() {
        let floor = rooms(125, 200, 40, 3, 20);
        let robots = spread_robots(&floor, 5);
        let params = DarpParams { metric: DarpMetric::Geodesic, ..DarpParams::default() };
        let outcome = darp(&floor, &robots, &params).unwrap();
        assert!(outcome.converged, "{outcome:?}");
        let sizes = assert_valid(&floor, &robots, &outcome);
        let fair = floor.free_count() as f64 / 5.0;
        for size in sizes {
            assert!((size as f64 - fair).abs() < 0.1 * fair, "part of {size} cells, fair share {fair}");
        }
    }

    /// A 12 m x 9 m floor at 0.05 m whose 0.15 m walls (3 cells) lie at offsets that are not
    /// multiples of the 5-cell block: three of the four walls start one cell into a block, so
    /// the blocks along them hold floor cells of two rooms. Doors 1 m wide.
    fn misaligned_rooms() -> Floor {
        let (height, width) = (180, 240);
        let walls_at_col = [56, 117, 181];
        let wall_at_row = 86;
        let mut free = vec![true; height * width];
        for row in 0..height {
            for col in 0..width {
                let outer = row < 3 || col < 3 || row + 3 >= height || col + 3 >= width;
                let in_col_wall = walls_at_col.iter().any(|&w| (w..w + 3).contains(&col));
                let in_row_wall = (wall_at_row..wall_at_row + 3).contains(&row);
                // One door in each column wall's northern and southern half, one per room on
                // the row wall.
                let col_door = (31..51).contains(&row) || (123..143).contains(&row);
                let row_door = [17, 78, 141, 203].iter().any(|&d| (d..d + 20).contains(&col));
                let blocked = outer || (in_col_wall && !col_door) || (in_row_wall && !row_door && !in_col_wall);
                free[row * width + col] = !blocked;
            }
        }
        Floor::new(height, width, free, 0.05).unwrap().largest_component().unwrap().0
    }

    #[test]
    fn walls_off_the_block_grid_give_fair_parts_on_the_floor() {
        let floor = misaligned_rooms();
        let params = DarpParams::default();
        // The blocks along three walls hold floor cells of two rooms (two pieces).
        let graph = PieceGraph::new(&floor, 5);
        let blocks = graph.blocks.len();
        assert!(graph.len() > blocks + 80, "{} pieces in {blocks} blocks", graph.len());
        for (n, seed) in [(4, 1), (5, 2), (6, 3)] {
            let robots = random_robots(&floor, n, seed);
            let outcome = darp(&floor, &robots, &params).unwrap();
            assert!(outcome.converged, "n={n}: {outcome:?}");
            assert_eq!(outcome.repaired_cells, 0);
            let sizes = assert_valid(&floor, &robots, &outcome);
            // Converged: every part within one block's floor cells of the fair share.
            let fair = floor.free_count() as f64 / n as f64;
            for size in sizes {
                assert!((size as f64 - fair).abs() <= 25.0, "n={n}: part of {size} cells, fair share {fair:.1}");
            }
        }
    }

    #[test]
    fn euclidean_metric_on_rooms_gives_connected_parts() {
        let floor = rooms(125, 200, 40, 3, 20);
        for n in [4, 7] {
            let robots = spread_robots(&floor, n);
            let outcome = darp(&floor, &robots, &DarpParams::default()).unwrap();
            assert_valid(&floor, &robots, &outcome);
        }
    }

    #[test]
    fn robots_sharing_a_piece_each_get_a_connected_part() {
        let floor = rooms(60, 60, 30, 2, 10);
        // Three robots within one 5x5 block, a fourth far away.
        let robots = [floor.index(11, 11), floor.index(12, 12), floor.index(13, 11), floor.index(50, 50)];
        let outcome = darp(&floor, &robots, &DarpParams::default()).unwrap();
        assert_valid(&floor, &robots, &outcome);
    }

    #[test]
    fn repair_hands_stray_pieces_to_the_longest_border() {
        // Part 1 (robot at cell 0) has a stray column at the east edge, bordering part 2 along
        // two cell sides and part 3 along three.
        let floor = Floor::from_ascii(&["....", "....", "....", "....", "...."], 1.0).unwrap();
        #[rustfmt::skip]
        let mut part = vec![
            1, 1, 2, 2,
            1, 2, 2, 1,
            3, 3, 3, 1,
            3, 3, 3, 1,
            3, 3, 3, 1,
        ];
        repair_connectivity(&floor, &mut part, &[0, 5, 8]);
        #[rustfmt::skip]
        let expected = vec![
            1, 1, 2, 2,
            1, 2, 2, 3,
            3, 3, 3, 3,
            3, 3, 3, 3,
            3, 3, 3, 3,
        ];
        assert_eq!(part, expected);
        // One row fewer, the borders tie at two and the lower part wins.
        let floor = Floor::from_ascii(&["....", "....", "....", "...."], 1.0).unwrap();
        let mut part = vec![1, 1, 2, 2, 1, 2, 2, 1, 3, 3, 3, 1, 3, 3, 3, 1];
        repair_connectivity(&floor, &mut part, &[0, 5, 8]);
        assert_eq!(part, vec![1, 1, 2, 2, 1, 2, 2, 2, 3, 3, 3, 2, 3, 3, 3, 2]);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]

        /// On random cluttered floors (the largest component of random blocked 2x2 squares)
        /// with random robots, the parts are valid whatever DARP did.
        #[test]
        fn parts_are_connected_and_cover_on_random_floors(
            blocked in proptest::collection::vec(proptest::prelude::any::<bool>(), 15 * 15),
            picks in proptest::collection::vec(0usize..10_000, 1..6),
            geodesic in proptest::prelude::any::<bool>(),
        ) {
            let (height, width) = (30, 30);
            let mut free = vec![true; height * width];
            for (b, &wall) in blocked.iter().enumerate() {
                // About one square in four is blocked.
                if wall && b % 2 == 0 {
                    let (r, c) = (2 * (b / 15), 2 * (b % 15));
                    for (dr, dc) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                        free[(r + dr) * width + c + dc] = false;
                    }
                }
            }
            let floor = Floor::new(height, width, free, 0.05).unwrap().largest_component().unwrap().0;
            let cells: Vec<CellIndex> = (0..floor.len()).filter(|&c| floor.is_free(c)).collect();
            let mut robots: Vec<CellIndex> = picks.iter().map(|p| cells[p % cells.len()]).collect();
            robots.dedup();
            robots.sort_unstable();
            robots.dedup();
            let metric = if geodesic { DarpMetric::Geodesic } else { DarpMetric::Euclidean };
            let params = DarpParams { cell_m: 0.15, max_iterations: 300, metric, ..DarpParams::default() };
            match darp(&floor, &robots, &params) {
                Ok(outcome) => {
                    assert_valid(&floor, &robots, &outcome);
                    proptest::prop_assert_eq!(outcome.part_sizes.iter().sum::<usize>(), floor.free_count());
                }
                Err(PartitionError::TooManyRobots { .. }) => {}
                Err(other) => proptest::prop_assert!(false, "unexpected error {other:?}"),
            }
        }
    }

    #[test]
    fn distance_transform_is_exact() {
        let floor = Floor::from_ascii(&[".....", ".....", "....."], 1.0).unwrap();
        let cells: Vec<CellIndex> = (0..floor.len()).collect();
        let d = euclidean_distances(&floor, &cells, |x| x == 0 || x == 14);
        for (x, &got) in d.iter().enumerate() {
            let (r, c) = floor.row_col(x);
            let to = |(a, b): (usize, usize)| ((r as f64 - a as f64).powi(2) + (c as f64 - b as f64).powi(2)).sqrt();
            assert!((got - to((0, 0)).min(to((2, 4)))).abs() < 1e-9, "cell {x}");
        }
    }

    #[test]
    fn same_seed_same_result() {
        let floor = rooms(80, 120, 40, 3, 14);
        let robots = spread_robots(&floor, 4);
        let params = DarpParams { seed: 7, ..DarpParams::default() };
        let a = darp(&floor, &robots, &params).unwrap();
        let b = darp(&floor, &robots, &params).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn one_robot_takes_everything() {
        let floor = rooms(60, 60, 30, 2, 10);
        let robots = spread_robots(&floor, 1);
        let outcome = darp(&floor, &robots, &DarpParams::default()).unwrap();
        assert!(outcome.converged);
        assert_eq!(outcome.iterations, 0);
        assert_valid(&floor, &robots, &outcome);
    }

    #[test]
    fn bad_requests_are_named_errors() {
        let floor = Floor::from_ascii(&["....#", ".....", "....."], 0.05).unwrap();
        let params = DarpParams::default();
        assert_eq!(darp(&floor, &[], &params), Err(PartitionError::ZeroRobots));
        assert!(matches!(darp(&floor, &[4], &params), Err(PartitionError::InvalidParameter { name: "robots", .. })));
        assert!(matches!(darp(&floor, &[99], &params), Err(PartitionError::InvalidParameter { name: "robots", .. })));
        assert!(matches!(darp(&floor, &[1, 1], &params), Err(PartitionError::InvalidParameter { name: "robots", .. })));
        // At 0.25 m the whole 3x5 floor is one piece.
        assert_eq!(darp(&floor, &[0, 1], &params), Err(PartitionError::TooManyRobots { robots: 2, free_cells: 1 }));
        let bad_c = DarpParams { c: 1.0, ..DarpParams::default() };
        assert!(matches!(darp(&floor, &[0], &bad_c), Err(PartitionError::InvalidParameter { name: "c", .. })));
        let bad_cell = DarpParams { cell_m: 0.0, ..DarpParams::default() };
        assert!(matches!(darp(&floor, &[0], &bad_cell), Err(PartitionError::InvalidParameter { name: "cell_m", .. })));
        let split = Floor::from_ascii(&["..#..", "..#.."], 0.05).unwrap();
        assert!(matches!(darp(&split, &[0], &params), Err(PartitionError::InvalidParameter { name: "floor", .. })));
    }

    #[test]
    fn params_refuse_unknown_keys() {
        use serde::de::value::{Error, MapDeserializer};
        use serde::Deserialize;
        let read = |entries: Vec<(&'static str, f64)>| DarpParams::deserialize(MapDeserializer::<_, Error>::new(entries.into_iter()));
        let params = read(vec![("c", 0.2)]).unwrap();
        assert_eq!(params, DarpParams { c: 0.2, ..DarpParams::default() });
        assert!(read(vec![("gain", 0.2)]).is_err());
    }

    /// A 800 x 500 floor (40 m x 25 m at 0.05 m) with rooms and 4 to 7 robots: full size in
    /// release builds, a quarter of each side in the dev profile so the default test run stays
    /// fast. Asserts validity and prints iterations and balance (times are the criterion
    /// bench's job: `coord` reads no clock, not even in its tests).
    #[test]
    fn rooms_floor_measurement() {
        let (height, width, room) = if cfg!(debug_assertions) { (125, 200, 40) } else { (500, 800, 100) };
        let floor = rooms(height, width, room, 3, 20);
        for metric in [DarpMetric::Euclidean, DarpMetric::Geodesic] {
            for (n, placement) in (4..=7).flat_map(|n| (0..3).map(move |p| (n, p))) {
                let robots = if placement == 0 { spread_robots(&floor, n) } else { random_robots(&floor, n, placement) };
                let params = DarpParams { metric, ..DarpParams::default() };
                let outcome = darp(&floor, &robots, &params).unwrap();
                let sizes = assert_valid(&floor, &robots, &outcome);
                let fair = floor.free_count() as f64 / n as f64;
                let spread = sizes.iter().map(|&s| (s as f64 - fair).abs() / fair).fold(0.0, f64::max);
                println!(
                    "darp {height}x{width} {metric:?} n={n} placement {placement}: {} iterations, converged {}, pieces {:?}, \
                     worst floor part off fair share by {:.2}%",
                    outcome.iterations,
                    outcome.converged,
                    outcome.piece_counts,
                    spread * 100.0
                );
            }
        }
    }
}
