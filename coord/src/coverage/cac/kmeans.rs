//! K-means whose centroids are data points, over grid cells, with either geodesic or Euclidean
//! distances. Shared by CAC (thesis 4.6: geodesic K-means over the known frontier cells,
//! [Asgharbeygi 2008]) and Puig's dispersion (4.3.3: Euclidean K-means over the unknown cells).
//!
//! Geodesic distance needs a cell to start a shortest-path search from, so a centroid is always
//! one of the clustered cells (a medoid-like K-means). Choices where the thesis is silent:
//! - Initialisation is k-means++ (D² sampling) from the caller's seeded generator; a cell that no
//!   chosen centre reaches is picked before any reachable one, so separate components get
//!   their own centre when k allows.
//! - The update moves a centroid to the member closest (Euclidean) to the cluster's mean, ties
//!   to the smallest cell ([`CentreRule::MeanNearest`]). A true geodesic medoid would need a
//!   search from every member; this needs none, and the assignment step, which is what shapes
//!   the clusters, stays geodesic. [`CentreRule::Medoid`] is the medoid under the metric in use
//!   (the member with the least sum of squared distances to its cluster, ties to the smallest
//!   cell), one search per member and iteration; under [`Geodesic`] it is the geodesic medoid.
//! - A fixed number of restarts, each iterating until the centroids stop moving or an iteration
//!   cap; the restart with the least sum of squared distances wins (ties: the first).
//! - A cell no centroid reaches is put with the Euclidean-nearest centroid and costs
//!   [`UNREACHABLE_COST`] in the objective.
//!
//! Distances come from one breadth-first search per centroid (never all pairs), stopped as soon
//! as every clustered cell has been reached.

use rand::Rng;

use crate::coverage::map::CoverageMap;
use crate::coverage::paths::PathCells;
use crate::grid::{Cell, GridSize, NEIGHBOUR_OFFSETS};

/// What a cell that no centroid reaches adds to the K-means objective.
pub const UNREACHABLE_COST: u64 = 1 << 40;

/// A distance between cells for K-means: `costs` gives, for each point, the squared distance
/// from `centre` (`None` if there is no path).
pub trait Metric {
    /// Squared distances from `centre` to each of `points`.
    fn costs(&self, centre: Cell, points: &[Cell]) -> Vec<Option<u64>>;
}

/// Squared Euclidean distance between cell centres (Puig 4.3.3).
#[derive(Debug, Clone, Copy, Default)]
pub struct Euclidean;

/// Squared Euclidean distance between two cells.
pub fn squared_euclidean(a: Cell, b: Cell) -> u64 {
    let dr = u64::from(a.row.abs_diff(b.row));
    let dc = u64::from(a.col.abs_diff(b.col));
    dr * dr + dc * dc
}

impl Metric for Euclidean {
    fn costs(&self, centre: Cell, points: &[Cell]) -> Vec<Option<u64>> {
        points.iter().map(|p| Some(squared_euclidean(centre, *p))).collect()
    }
}

/// Shortest-path length over the cells a path may use on a map (known-free ones by default,
/// [`PathCells`]), under the grid's stepping rule (thesis 4.6 and eq. 4.10: the path on the
/// known map).
#[derive(Debug, Clone)]
pub struct Geodesic {
    size: GridSize,
    /// For each cell, bit `b` set if a robot may step from it in direction
    /// [`NEIGHBOUR_OFFSETS`]`[b]` onto a known-free cell: the stepping rule evaluated once, so
    /// each search is plain index arithmetic (one runs per centroid and K-means iteration).
    steps: Vec<u8>,
    /// Index offset of each direction.
    deltas: [isize; 8],
}

impl Geodesic {
    /// The metric of `map` as it is now, over the cells `cells` admits.
    pub fn new(map: &CoverageMap, cells: PathCells) -> Self {
        let size = map.size();
        let free: Vec<bool> = map.cells().iter().map(|s| cells.admits(*s)).collect();
        let passable = |c: Cell| free[size.index(c)];
        let steps = (0..size.cell_count())
            .map(|idx| {
                let from = size.cell_at(idx);
                let mut bits = 0u8;
                for (b, offset) in NEIGHBOUR_OFFSETS.iter().enumerate() {
                    if let Some(to) = size.offset(from, *offset) {
                        if size.is_step(from, to, &passable) {
                            bits |= 1 << b;
                        }
                    }
                }
                bits
            })
            .collect();
        let width = size.width as isize;
        let deltas = NEIGHBOUR_OFFSETS.map(|(dr, dc)| dr as isize * width + dc as isize);
        Self { size, steps, deltas }
    }

    /// Path lengths from `from` to each of `targets` (`None`: unreachable). The search stops
    /// once every target is reached. `from` itself counts as passable.
    pub fn distances(&self, from: Cell, targets: &[Cell]) -> Vec<Option<u32>> {
        let size = self.size;
        if !size.contains(from) {
            return vec![None; targets.len()];
        }
        let count = size.cell_count();
        let mut is_target = vec![false; count];
        let mut remaining = 0usize;
        for t in targets {
            if size.contains(*t) && !is_target[size.index(*t)] {
                is_target[size.index(*t)] = true;
                remaining += 1;
            }
        }
        let mut lengths = vec![u32::MAX; count];
        let start = size.index(from);
        lengths[start] = 0;
        if is_target[start] {
            remaining -= 1;
        }
        // The stepping rule looks at the destination and the cells passed, never at the cell
        // left, so a start cell that is not known free (a robot's unknown cell) needs no case.
        let mut queue: Vec<usize> = Vec::with_capacity(count);
        queue.push(start);
        let mut head = 0;
        while head < queue.len() && remaining > 0 {
            let idx = queue[head];
            head += 1;
            let depth = lengths[idx] + 1;
            let bits = self.steps[idx];
            for (b, delta) in self.deltas.iter().enumerate() {
                if bits & (1 << b) == 0 {
                    continue;
                }
                // A set bit means the neighbour is inside the grid.
                let next = idx.wrapping_add_signed(*delta);
                if lengths[next] == u32::MAX {
                    lengths[next] = depth;
                    if is_target[next] {
                        remaining -= 1;
                    }
                    queue.push(next);
                }
            }
        }
        targets.iter().map(|t| if size.contains(*t) { Some(lengths[size.index(*t)]).filter(|l| *l != u32::MAX) } else { None }).collect()
    }
}

impl Metric for Geodesic {
    fn costs(&self, centre: Cell, points: &[Cell]) -> Vec<Option<u64>> {
        self.distances(centre, points).into_iter().map(|d| d.map(|d| u64::from(d) * u64::from(d))).collect()
    }
}

/// How hard K-means tries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KMeansConfig {
    /// Independent runs from fresh initialisations; the best is kept (at least one runs).
    pub restarts: u32,
    /// Update/assign rounds per run, at most.
    pub iterations: u32,
    /// Where a cluster's centroid moves in the update step.
    pub centre: CentreRule,
}

/// Where the update step of K-means puts a cluster's centroid (always one of its members).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CentreRule {
    /// The member nearest (Euclidean) to the members' mean.
    #[default]
    MeanNearest,
    /// The member with the least sum of squared distances, under the metric, to the others.
    Medoid,
}

/// The outcome of K-means.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Clustering {
    /// The clustered cells, sorted and distinct.
    pub points: Vec<Cell>,
    /// The centroid of each cluster: one of its own points.
    pub centroids: Vec<Cell>,
    /// For each point, its cluster.
    pub labels: Vec<usize>,
    /// The sum of squared distances from points to their centroids.
    pub cost: u64,
}

impl Clustering {
    /// The points of `cluster`, in row-major order.
    pub fn members(&self, cluster: usize) -> Vec<Cell> {
        self.points.iter().zip(&self.labels).filter(|(_, l)| **l == cluster).map(|(p, _)| *p).collect()
    }

    /// How many clusters there are.
    pub fn len(&self) -> usize {
        self.centroids.len()
    }

    /// Whether there are no clusters.
    pub fn is_empty(&self) -> bool {
        self.centroids.is_empty()
    }
}

/// Clusters `points` into `min(k, distinct points)` clusters under `metric`. `None` if there is
/// nothing to cluster or `k` is 0.
pub fn kmeans<M: Metric, R: Rng>(points: &[Cell], k: usize, metric: &M, config: KMeansConfig, rng: &mut R) -> Option<Clustering> {
    let mut points = points.to_vec();
    points.sort();
    points.dedup();
    let k = k.min(points.len());
    if k == 0 {
        return None;
    }
    let mut best: Option<Clustering> = None;
    for _ in 0..config.restarts.max(1) {
        let run = one_run(&points, k, metric, config.iterations, config.centre, rng);
        if best.as_ref().is_none_or(|b| run.cost < b.cost) {
            best = Some(run);
        }
    }
    best
}

fn one_run<M: Metric, R: Rng>(points: &[Cell], k: usize, metric: &M, iterations: u32, centre: CentreRule, rng: &mut R) -> Clustering {
    // k-means++: the first centre uniformly, each next one with probability proportional to its
    // squared distance from the nearest centre chosen so far.
    let mut centres: Vec<usize> = vec![rng.random_range(0..points.len())];
    let mut rows: Vec<Vec<Option<u64>>> = vec![metric.costs(points[centres[0]], points)];
    let mut nearest: Vec<Option<u64>> = rows[0].clone();
    while centres.len() < k {
        let unreached: Vec<usize> = (0..points.len()).filter(|i| nearest[*i].is_none()).collect();
        let pick = if !unreached.is_empty() {
            unreached[rng.random_range(0..unreached.len())]
        } else {
            let total: u64 = nearest.iter().map(|c| c.unwrap_or(0)).sum();
            if total == 0 {
                // Only reachable when every point is a centre already; k <= points rules it out,
                // but take the first non-centre rather than loop.
                match (0..points.len()).find(|i| !centres.contains(i)) {
                    Some(i) => i,
                    None => break,
                }
            } else {
                let mut ticket = rng.random_range(0..total);
                let mut chosen = points.len() - 1;
                for (i, c) in nearest.iter().enumerate() {
                    let w = c.unwrap_or(0);
                    if ticket < w {
                        chosen = i;
                        break;
                    }
                    ticket -= w;
                }
                chosen
            }
        };
        let row = metric.costs(points[pick], points);
        for (n, c) in nearest.iter_mut().zip(&row) {
            *n = match (*n, *c) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            };
        }
        centres.push(pick);
        rows.push(row);
    }
    let (mut labels, mut cost) = assign_points(points, &centres, &rows);
    for _ in 0..iterations {
        let moved = match centre {
            CentreRule::MeanNearest => update_centres(points, &centres, &labels),
            CentreRule::Medoid => medoids(points, &centres, &labels, metric),
        };
        if moved == centres {
            break;
        }
        for (j, (old, new)) in centres.iter().zip(&moved).enumerate() {
            if old != new {
                rows[j] = metric.costs(points[*new], points);
            }
        }
        centres = moved;
        (labels, cost) = assign_points(points, &centres, &rows);
    }
    Clustering { points: points.to_vec(), centroids: centres.iter().map(|i| points[*i]).collect(), labels, cost }
}

/// Each point goes to the centre with the least cost (ties: the lower cluster index).
fn assign_points(points: &[Cell], centres: &[usize], rows: &[Vec<Option<u64>>]) -> (Vec<usize>, u64) {
    let mut labels = Vec::with_capacity(points.len());
    let mut total: u64 = 0;
    for (i, point) in points.iter().enumerate() {
        let best = rows.iter().enumerate().filter_map(|(j, row)| Some((row[i]?, j))).min();
        match best {
            Some((c, j)) => {
                labels.push(j);
                total = total.saturating_add(c);
            }
            None => {
                let j = centres
                    .iter()
                    .enumerate()
                    .min_by_key(|(j, c)| (squared_euclidean(points[**c], *point), *j))
                    .map(|(j, _)| j)
                    .unwrap_or(0);
                labels.push(j);
                total = total.saturating_add(UNREACHABLE_COST);
            }
        }
    }
    (labels, total)
}

/// Moves each centre to the member of its cluster nearest to the cluster's mean. A centre
/// always belongs to its own cluster (it is at distance 0 from itself), so no cluster empties.
fn update_centres(points: &[Cell], centres: &[usize], labels: &[usize]) -> Vec<usize> {
    let k = centres.len();
    let mut sums = vec![(0u64, 0u64, 0u64); k];
    for (p, l) in points.iter().zip(labels) {
        let s = &mut sums[*l];
        s.0 += u64::from(p.row);
        s.1 += u64::from(p.col);
        s.2 += 1;
    }
    let mut best: Vec<Option<(u128, usize)>> = vec![None; k];
    for (i, (p, l)) in points.iter().zip(labels).enumerate() {
        let (sr, sc, n) = sums[*l];
        // n² times the squared distance from the mean, in integers.
        let dr = (i128::from(n) * i128::from(p.row) - i128::from(sr)).unsigned_abs();
        let dc = (i128::from(n) * i128::from(p.col) - i128::from(sc)).unsigned_abs();
        let d = dr * dr + dc * dc;
        if best[*l].is_none_or(|(b, _)| d < b) {
            best[*l] = Some((d, i));
        }
    }
    best.iter().zip(centres).map(|(b, c)| b.map(|(_, i)| i).unwrap_or(*c)).collect()
}

/// Moves each centre to its cluster's medoid under `metric`: the member whose squared distances
/// to the members add up least (an unreachable member costs [`UNREACHABLE_COST`]), ties to the
/// smaller index, i.e. the smaller cell. The old centre is a member, so no cluster empties.
fn medoids<M: Metric>(points: &[Cell], centres: &[usize], labels: &[usize], metric: &M) -> Vec<usize> {
    centres
        .iter()
        .enumerate()
        .map(|(cluster, old)| {
            let members: Vec<usize> = (0..points.len()).filter(|i| labels[*i] == cluster).collect();
            let cells: Vec<Cell> = members.iter().map(|i| points[*i]).collect();
            let mut best: Option<(u64, usize)> = None;
            for &member in &members {
                let total =
                    metric.costs(points[member], &cells).iter().fold(0u64, |sum, c| sum.saturating_add(c.unwrap_or(UNREACHABLE_COST)));
                if best.is_none_or(|(b, _)| total < b) {
                    best = Some((total, member));
                }
            }
            best.map_or(*old, |(_, member)| member)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::coverage::map::CellState;

    #[test]
    fn planning_through_unknown_cells_shortens_eq_4_10s_path() {
        use crate::coverage::testing::{shortcut_map, SHORTCUT_AT, SHORTCUT_TARGET};
        let map = shortcut_map();
        assert_eq!(Geodesic::new(&map, PathCells::KnownFree).distances(SHORTCUT_AT, &[SHORTCUT_TARGET]), vec![Some(8)]);
        assert_eq!(Geodesic::new(&map, PathCells::NotKnownBlocked).distances(SHORTCUT_AT, &[SHORTCUT_TARGET]), vec![Some(4)]);
    }

    /// A map whose '.' cells are known free (frontiers), '#' occupied.
    fn known(rows: &[&str]) -> CoverageMap {
        let size = GridSize { height: rows.len() as u16, width: rows[0].len() as u16 };
        let mut map = CoverageMap::new(size);
        for (r, line) in rows.iter().enumerate() {
            for (c, ch) in line.chars().enumerate() {
                let state = if ch == '#' { CellState::Occupied } else { CellState::Frontier };
                map.set(Cell::new(r as u16, c as u16), state);
            }
        }
        map
    }

    const CONFIG: KMeansConfig = KMeansConfig { restarts: 3, iterations: 20, centre: CentreRule::MeanNearest };

    #[test]
    fn the_geodesic_medoid_sits_at_the_bend_where_the_mean_falls_beside_the_wall() {
        // A U of 21 cells around a wall: the mean (row 1, column 4.8) lies in the wall and its
        // nearest member is half-way along one arm; the geodesic medoid is the middle of the
        // walk, the bend's middle cell (1,9).
        let map = known(&[
            "..........", //
            "#########.",
            "..........",
        ]);
        let mut points: Vec<Cell> = map.frontiers().collect();
        points.sort();
        let labels = vec![0; points.len()];
        let at = |c: Cell| points.iter().position(|p| *p == c).unwrap();
        let start = vec![at(Cell::new(0, 0))];
        let mean_nearest = points[update_centres(&points, &start, &labels)[0]];
        assert_eq!(mean_nearest.col, 5, "{mean_nearest}");
        assert_ne!(mean_nearest.row, 1);
        assert_eq!(points[medoids(&points, &start, &labels, &Geodesic::new(&map, PathCells::KnownFree))[0]], Cell::new(1, 9));
        // Under the Euclidean metric the medoid is a cell of an arm again.
        assert_ne!(points[medoids(&points, &start, &labels, &Euclidean)[0]], Cell::new(1, 9));
        // And through the public entry point, with one cluster: the rule decides the centroid.
        let medoid = KMeansConfig { centre: CentreRule::Medoid, ..CONFIG };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        assert_eq!(
            kmeans(&points, 1, &Geodesic::new(&map, PathCells::KnownFree), medoid, &mut rng).unwrap().centroids,
            vec![Cell::new(1, 9)]
        );
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        assert_eq!(kmeans(&points, 1, &Geodesic::new(&map, PathCells::KnownFree), CONFIG, &mut rng).unwrap().centroids, vec![mean_nearest]);
    }

    #[test]
    fn two_rooms_joined_by_a_door_split_at_the_door() {
        // Two 5x5 rooms; the wall between them (column 5) has one door, at row 2.
        let map = known(&[
            ".....#.....", //
            ".....#.....",
            "...........",
            ".....#.....",
            ".....#.....",
        ]);
        let points: Vec<Cell> = map.frontiers().collect();
        let metric = Geodesic::new(&map, PathCells::KnownFree);
        for seed in 0..10 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let clustering = kmeans(&points, 2, &metric, CONFIG, &mut rng).unwrap();
            let left = clustering.labels[clustering.points.iter().position(|c| *c == Cell::new(0, 0)).unwrap()];
            for (p, l) in clustering.points.iter().zip(&clustering.labels) {
                if p.col < 5 {
                    assert_eq!(*l, left, "seed {seed}: {p} left of the door in the other cluster");
                } else if p.col > 5 {
                    assert_ne!(*l, left, "seed {seed}: {p} right of the door with the left room");
                }
            }
        }
    }

    #[test]
    fn geodesic_clusters_follow_corridors_where_euclidean_ones_cut_across() {
        // A U: two long corridors separated by a thin wall, joined at the east end.
        let map = known(&[
            "....................", //
            "###################.",
            "....................",
        ]);
        let points: Vec<Cell> = map.frontiers().collect();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let geodesic = kmeans(&points, 2, &Geodesic::new(&map, PathCells::KnownFree), CONFIG, &mut rng).unwrap();
        let label = |c: &Clustering, cell: Cell| c.labels[c.points.iter().position(|p| *p == cell).unwrap()];
        // The far west ends of the two corridors are 39 steps apart: never one cluster.
        assert_ne!(label(&geodesic, Cell::new(0, 0)), label(&geodesic, Cell::new(2, 0)));
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let euclidean = kmeans(&points, 2, &Euclidean, CONFIG, &mut rng).unwrap();
        assert_eq!(label(&euclidean, Cell::new(0, 0)), label(&euclidean, Cell::new(2, 0)));
    }

    #[test]
    fn centroids_are_members_and_k_is_capped_by_the_points() {
        let map = known(&["...."]);
        let points: Vec<Cell> = map.frontiers().take(3).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let clustering = kmeans(&points, 5, &Geodesic::new(&map, PathCells::KnownFree), CONFIG, &mut rng).unwrap();
        assert_eq!(clustering.len(), 3);
        for (j, c) in clustering.centroids.iter().enumerate() {
            assert!(clustering.members(j).contains(c));
        }
        assert!(kmeans(&[], 2, &Euclidean, CONFIG, &mut rng).is_none());
    }

    #[test]
    fn the_same_seed_gives_the_same_clusters() {
        let map = known(&["..........", "..........", "....##....", ".........."]);
        let points: Vec<Cell> = map.frontiers().collect();
        let run =
            |seed| kmeans(&points, 3, &Geodesic::new(&map, PathCells::KnownFree), CONFIG, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
        assert_eq!(run(3), run(3));
    }
}
