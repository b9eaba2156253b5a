//! Maximally balanced connected partitioning (MBCP) of the topological graph into one part per
//! robot (thesis 6.6, step 10; 6.7, eq. 6.1).
//!
//! The problem: split the vertices of G_T into `n` non-empty, disjoint parts, each inducing a
//! connected subgraph, so that the heaviest part is as light as possible. Its measure is the
//! balancing factor of eq. 6.1: with the weights normalised to sum to one, `n` times the weight
//! of the heaviest part, so 1 is a perfect split and the thesis accepts up to t = 1.05. The
//! problem is NP-hard on general graphs (Chlebíková 1996), which is why the thesis uses a genetic
//! algorithm; it names Cincotti et al. 2002 as the source of its fitness and gives no parameters.
//!
//! What this module ranks, in order (smaller is better), and the same in every solver:
//! 1. the weight of the heaviest part (equivalently the balancing factor);
//! 2. the doors cut: edges of kind [`BoundaryKind::CriticalLine`] whose ends lie in different
//!    parts (the "minimum cut objective" of 6.7, restricted to doors, since cutting a split line
//!    through a corridor costs a robot nothing);
//! 3. the split lines cut;
//! 4. the partition itself, by its canonical labelling (below) compared lexicographically, so
//!    that an optimum is unique.
//!
//! Parts are labelled canonically: part 0 holds vertex 0, part 1 the lowest vertex not in part
//! 0, and so on. Step 11 ([`super::assign`]) chooses which robot gets which part.
//!
//! Three solvers:
//! - [`partition_ga`], the thesis's genetic algorithm (the general case);
//! - [`exact_partition`], a branch and bound over all connected partitions, for small graphs and
//!   as the reference the GA is tested against;
//! - [`tree_partition`], an exact polynomial algorithm when G_T is a tree.
//!
//! # The genetic algorithm and how it relates to Cincotti et al. 2002
//!
//! Cincotti et al. evolve vertex-to-part assignments for balanced graph partitioning, where a
//! part need not be connected, and score them by balance and cut. Here connectivity is a hard
//! constraint, and a random assignment is almost never connected, so the GA is a memetic one
//! (a GA whose offspring are repaired and improved by a local search before they compete):
//! - a chromosome is an assignment of every vertex to a part `0..n`;
//! - the initial population is made by random seeding: `n` distinct random vertices, then a
//!   balanced region growing in which the lightest part that touches an unassigned vertex takes
//!   a random one of them, until every vertex is assigned. Every part is connected by
//!   construction;
//! - crossover first renames the second parent's parts to match the first's (the renaming of
//!   largest common weight, by the Hungarian method), since part labels are arbitrary, then takes
//!   every vertex the parents agree on and a random parent's part for the others (uniform
//!   crossover);
//! - mutation first, with probability `regrow_rate`, dissolves a random part and a random part
//!   next to it (their vertices become loose, to be regrown from new seeds: a large step that
//!   lets a part move across the map), then moves each vertex with probability `mutation_rate`
//!   into the part of a random neighbour;
//! - repair makes any assignment a valid partition: each part keeps its heaviest connected piece,
//!   an empty part is reseeded (at a random loose vertex, or else at a vertex the heaviest part
//!   can spare), and the balanced region growing gives the loose vertices back (preferring the
//!   part the chromosome named);
//! - local search then moves single vertices to a neighbouring part while that keeps both parts
//!   connected and never raises (heaviest weight, parts at that weight). It runs twice: first
//!   lowering the sum of squared part weights, which passes weight along chains of parts toward
//!   a light one even across doors, then lowering (doors cut, splits cut). Counting the parts at
//!   the heaviest weight makes a move out of one of several equally heavy parts count as
//!   progress. The improved partition is written back into the chromosome (Lamarckian
//!   learning), and a child equal to one already in the next generation is drawn again (up to
//!   one population's worth of redraws per generation) to keep the population diverse;
//! - fitness is the ranking above; selection is by tournament, the best `elitism` individuals
//!   survive unchanged, and the run stops after `generations`, after `stall_generations` without
//!   a better best, when the best reaches `target_balance` if one is set, or when the best is
//!   provably optimal (heaviest part at the lower bound max(⌈W/n⌉, heaviest vertex), no door and
//!   exactly n - 1 splits cut).
//!
//! All randomness comes from one `ChaCha8Rng` seeded by the caller, and every choice among equals
//! goes to the lowest index, so a seed reproduces a run exactly.

use pathfinding::kuhn_munkres::kuhn_munkres;
use pathfinding::matrix::Matrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::topology::TopologicalGraph;
use super::{BoundaryKind, PartitionError};

/// Marks a vertex that belongs to no part yet, during repair.
const UNASSIGNED: usize = usize::MAX;

/// Parameters of [`partition_ga`]. The thesis gives none (it cites Cincotti et al. 2002); the
/// defaults are small because the local search does most of the work. Measured with them (release
/// build, on a shared machine): a 100-region graph with 260 edges split for 7 robots takes about
/// 0.13 s; on random graphs of up to 32 regions the heaviest part matched the exact optimum in all
/// but a few dense cases (within 1.3%), while the number of doors cut, a tie-break, was often one
/// to a few doors above the optimum on graphs of more than 20 regions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaParams {
    /// Individuals per generation, at least 2. Default 40.
    pub population: usize,
    /// Generations after the initial population, at most. Default 200.
    pub generations: usize,
    /// Probability that a child is made by crossover rather than copied from its first parent,
    /// in [0, 1]. Default 0.9.
    pub crossover_rate: f64,
    /// Probability that each vertex of a child moves into a random neighbour's part, in [0, 1].
    /// Default 0.05.
    pub mutation_rate: f64,
    /// Probability that a child's mutation first dissolves two adjacent parts and regrows them
    /// from new random seeds (module doc), in [0, 1]. Default 0.3.
    pub regrow_rate: f64,
    /// Best individuals copied unchanged into the next generation, below `population`.
    /// Default 2.
    pub elitism: usize,
    /// Individuals drawn per tournament, 1 to `population`. Default 3.
    pub tournament_size: usize,
    /// Stop after this many generations without a better best individual, at least 1.
    /// Default 40.
    pub stall_generations: usize,
    /// Stop as soon as the best balancing factor is at most this (the thesis's t = 1.05), at
    /// least 1. Default none: stopping at t would give up better balance and fewer doors that
    /// further generations may still find, and the run is fast enough without it.
    pub target_balance: Option<f64>,
}

impl Default for GaParams {
    fn default() -> Self {
        GaParams {
            population: 40,
            generations: 200,
            crossover_rate: 0.9,
            mutation_rate: 0.05,
            regrow_rate: 0.3,
            elitism: 2,
            tournament_size: 3,
            stall_generations: 40,
            target_balance: None,
        }
    }
}

impl GaParams {
    /// Checks every parameter's range, naming the first one outside it.
    pub fn validate(&self) -> Result<(), PartitionError> {
        let bad = |name: &'static str, reason: &str| Err(PartitionError::InvalidParameter { name, reason: reason.to_string() });
        let probability = |p: f64| p.is_finite() && (0.0..=1.0).contains(&p);
        if self.population < 2 {
            return bad("population", "must be at least 2");
        }
        if !probability(self.crossover_rate) {
            return bad("crossover_rate", "must be a probability in [0, 1]");
        }
        if !probability(self.mutation_rate) {
            return bad("mutation_rate", "must be a probability in [0, 1]");
        }
        if !probability(self.regrow_rate) {
            return bad("regrow_rate", "must be a probability in [0, 1]");
        }
        if self.elitism >= self.population {
            return bad("elitism", "must be below population");
        }
        if self.tournament_size == 0 || self.tournament_size > self.population {
            return bad("tournament_size", "must be between 1 and population");
        }
        if self.stall_generations == 0 {
            return bad("stall_generations", "must be at least 1");
        }
        if let Some(t) = self.target_balance {
            if !(t.is_finite() && t >= 1.0) {
                return bad("target_balance", "must be a number of at least 1");
            }
        }
        Ok(())
    }
}

/// A partition of the vertices of G_T into connected parts, with its measures.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphPartition {
    /// The part (0-based, canonically labelled: parts in the order of their lowest vertex) of
    /// every vertex.
    pub part_of: Vec<usize>,
    /// The area in cells of every part.
    pub part_weights: Vec<u64>,
    /// Eq. 6.1: n times the heaviest part's share of the total weight (1 is perfect).
    pub balancing_factor: f64,
    /// Edges of kind door (critical line) between different parts.
    pub doors_cut: usize,
    /// Edges of kind split between different parts.
    pub splits_cut: usize,
    /// Generations the GA ran after its initial population (0 for the exact solvers).
    pub generations_run: usize,
}

impl GraphPartition {
    /// Measures `part_of` (any labelling with `n` labels) on `graph`, relabelled canonically.
    fn measure(graph: &TopologicalGraph, n: usize, part_of: &[usize], generations_run: usize) -> GraphPartition {
        let part_of = canonical(part_of, n);
        let (part_weights, score) = evaluate(graph, n, &part_of);
        GraphPartition {
            part_of,
            part_weights,
            balancing_factor: balancing_factor(score.max, n, graph.total_weight()),
            doors_cut: score.doors,
            splits_cut: score.splits,
            generations_run,
        }
    }

    /// Number of parts.
    pub fn part_count(&self) -> usize {
        self.part_weights.len()
    }

    /// The heaviest part's weight in cells.
    pub fn max_part_weight(&self) -> u64 {
        self.part_weights.iter().copied().max().unwrap_or(0)
    }

    /// The vertices of every part, each in increasing order.
    pub fn parts(&self) -> Vec<Vec<usize>> {
        let mut parts = vec![Vec::new(); self.part_count()];
        for (v, &p) in self.part_of.iter().enumerate() {
            parts[p].push(v);
        }
        parts
    }

    /// Whether the balancing factor is within the tolerance `t` of eq. 6.1.
    pub fn meets(&self, t: f64) -> bool {
        self.balancing_factor <= t
    }

    #[cfg(test)]
    fn score(&self) -> Score {
        Score { max: self.max_part_weight(), doors: self.doors_cut, splits: self.splits_cut }
    }
}

/// Whether `part_of` splits every vertex of `graph` into exactly `n` non-empty parts `0..n`, each
/// inducing a connected subgraph: the hard constraints of MBCP.
pub fn is_connected_partition(graph: &TopologicalGraph, n: usize, part_of: &[usize]) -> bool {
    part_of.len() == graph.vertex_count()
        && part_of.iter().all(|p| *p < n)
        && (0..n).all(|p| graph.is_connected_subset(|v| part_of[v] == p))
}

/// The ranking of the module doc, less the final tie-break on the labelling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Score {
    max: u64,
    doors: usize,
    splits: usize,
}

fn balancing_factor(max: u64, n: usize, total: u64) -> f64 {
    n as f64 * max as f64 / total as f64
}

/// Relabels parts in the order of their lowest vertex. Labels must be below `n`.
fn canonical(part_of: &[usize], n: usize) -> Vec<usize> {
    let mut rename = vec![UNASSIGNED; n];
    let mut next = 0;
    part_of
        .iter()
        .map(|&p| {
            if rename[p] == UNASSIGNED {
                rename[p] = next;
                next += 1;
            }
            rename[p]
        })
        .collect()
}

/// The part weights and score of a complete assignment.
fn evaluate(graph: &TopologicalGraph, n: usize, part_of: &[usize]) -> (Vec<u64>, Score) {
    let mut weights = vec![0u64; n];
    for (v, &p) in part_of.iter().enumerate() {
        weights[p] += graph.weight(v);
    }
    let (mut doors, mut splits) = (0, 0);
    for (u, v, edge) in graph.edges() {
        if part_of[u] != part_of[v] {
            match edge.kind {
                BoundaryKind::CriticalLine => doors += 1,
                BoundaryKind::Split => splits += 1,
            }
        }
    }
    let max = weights.iter().copied().max().unwrap_or(0);
    (weights, Score { max, doors, splits })
}

/// No part can be lighter than an equal share or than the heaviest single region.
fn lower_bound(graph: &TopologicalGraph, n: usize) -> u64 {
    let heaviest = graph.weights().iter().copied().max().unwrap_or(0);
    graph.total_weight().div_ceil(n as u64).max(heaviest)
}

/// The checks every solver shares: at least one robot, no more robots than regions, and a
/// connected graph.
fn check_request(graph: &TopologicalGraph, n: usize) -> Result<(), PartitionError> {
    if n == 0 {
        return Err(PartitionError::ZeroRobots);
    }
    if n > graph.vertex_count() {
        return Err(PartitionError::TooFewRegions { robots: n, regions: graph.vertex_count() });
    }
    let components = graph.component_count();
    if components != 1 {
        return Err(PartitionError::DisconnectedGraph { components });
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// The genetic algorithm.

/// The GA of the module doc: the best connected partition of `graph` into `n` parts found from
/// `seed`.
///
/// Errors: `n = 0` ([`PartitionError::ZeroRobots`]); more robots than regions
/// ([`PartitionError::TooFewRegions`]: every robot needs a region of its own, so the caller must
/// split regions further, step 8); a disconnected graph ([`PartitionError::DisconnectedGraph`]);
/// parameters out of range ([`PartitionError::InvalidParameter`]).
pub fn partition_ga(graph: &TopologicalGraph, n: usize, params: &GaParams, seed: u64) -> Result<GraphPartition, PartitionError> {
    params.validate()?;
    check_request(graph, n)?;
    let mut ga = Ga { graph, n, params, rng: ChaCha8Rng::seed_from_u64(seed), scratch: Scratch::new(graph.vertex_count()) };
    Ok(ga.run())
}

/// A valid partition in the population, canonically labelled.
#[derive(Debug, Clone)]
struct Individual {
    genes: Vec<usize>,
    score: Score,
}

impl Individual {
    /// The full ranking of the module doc.
    fn rank_key(&self) -> (Score, &[usize]) {
        (self.score, &self.genes)
    }
}

/// Reusable buffers for connectivity checks (a visit stamp per vertex).
#[derive(Debug)]
struct Scratch {
    stamp: Vec<u32>,
    current: u32,
    stack: Vec<usize>,
}

impl Scratch {
    fn new(m: usize) -> Scratch {
        Scratch { stamp: vec![0; m], current: 0, stack: Vec::new() }
    }

    /// Whether part `part` (connected, of `size` vertices) stays connected without its vertex
    /// `without`. It does exactly when the neighbours of `without` in the part can still reach
    /// each other: one such neighbour (a leaf of the part) needs no search, and the search stops
    /// as soon as all are found.
    fn part_connected_without(&mut self, graph: &TopologicalGraph, part_of: &[usize], part: usize, size: usize, without: usize) -> bool {
        if size < 2 {
            return false;
        }
        let inner = graph.neighbours(without).iter().filter(|(w, _)| part_of[*w] == part).count();
        if inner <= 1 {
            return inner == 1;
        }
        self.current = self.current.wrapping_add(1);
        if self.current == 0 {
            self.stamp.fill(0);
            self.current = 1;
        }
        let Some(&(start, _)) = graph.neighbours(without).iter().find(|(w, _)| part_of[*w] == part) else {
            return false;
        };
        self.stamp[without] = self.current;
        self.stamp[start] = self.current;
        self.stack.clear();
        self.stack.push(start);
        let mut found = 1;
        while let Some(v) = self.stack.pop() {
            for &(w, _) in graph.neighbours(v) {
                if part_of[w] == part && self.stamp[w] != self.current {
                    self.stamp[w] = self.current;
                    if graph.neighbours(without).iter().any(|(u, _)| *u == w) {
                        found += 1;
                        if found == inner {
                            return true;
                        }
                    }
                    self.stack.push(w);
                }
            }
        }
        false
    }
}

#[derive(Debug)]
struct Ga<'a> {
    graph: &'a TopologicalGraph,
    n: usize,
    params: &'a GaParams,
    rng: ChaCha8Rng,
    scratch: Scratch,
}

impl Ga<'_> {
    fn run(&mut self) -> GraphPartition {
        let (graph, n) = (self.graph, self.n);
        if n == 1 {
            return GraphPartition::measure(graph, n, &vec![0; graph.vertex_count()], 0);
        }
        let bound = lower_bound(graph, n);
        let proven_optimal = |s: &Score| s.max == bound && s.doors == 0 && s.splits == n - 1;
        let target = self.params.target_balance;
        let reached_target = |s: &Score| target.is_some_and(|t| balancing_factor(s.max, n, graph.total_weight()) <= t);

        let mut population: Vec<Individual> = (0..self.params.population).map(|_| self.random_individual()).collect();
        sort_population(&mut population);
        let mut best = population[0].clone();
        let mut stall = 0;
        let mut generations_run = 0;
        while generations_run < self.params.generations
            && stall < self.params.stall_generations
            && !proven_optimal(&best.score)
            && !reached_target(&best.score)
        {
            let mut next: Vec<Individual> = population[..self.params.elitism].to_vec();
            // Children that copy an individual already in the next generation are drawn again,
            // up to one population's worth of times, to keep the population diverse.
            let mut redraws = 0;
            while next.len() < self.params.population {
                let first = self.tournament(population.len());
                let mut genes = if self.rng.random_bool(self.params.crossover_rate) {
                    let second = self.tournament(population.len());
                    self.crossover(&population[first].genes, &population[second].genes)
                } else {
                    population[first].genes.clone()
                };
                self.mutate(&mut genes);
                let child = self.repair_and_improve(genes);
                if redraws < self.params.population && next.iter().any(|other| other.genes == child.genes) {
                    redraws += 1;
                    continue;
                }
                next.push(child);
            }
            sort_population(&mut next);
            population = next;
            generations_run += 1;
            if population[0].rank_key() < best.rank_key() {
                if population[0].score < best.score {
                    stall = 0;
                } else {
                    stall += 1;
                }
                best = population[0].clone();
            } else {
                stall += 1;
            }
        }
        GraphPartition::measure(graph, n, &best.genes, generations_run)
    }

    /// The index of a tournament's winner in a population sorted best first.
    fn tournament(&mut self, len: usize) -> usize {
        (0..self.params.tournament_size).map(|_| self.rng.random_range(0..len)).min().unwrap_or(0)
    }

    /// Random seeding and random balanced growth, then local search.
    fn random_individual(&mut self) -> Individual {
        let m = self.graph.vertex_count();
        let mut order: Vec<usize> = (0..m).collect();
        for i in 0..self.n {
            let j = self.rng.random_range(i..m);
            order.swap(i, j);
        }
        let mut part_of = vec![UNASSIGNED; m];
        for (p, &v) in order[..self.n].iter().enumerate() {
            part_of[v] = p;
        }
        self.grow(&mut part_of, None);
        self.improve(part_of)
    }

    /// Renames `second`'s parts to agree with `first` as much as possible (by weight), then takes
    /// their common assignments and a random parent's part elsewhere.
    fn crossover(&mut self, first: &[usize], second: &[usize]) -> Vec<usize> {
        let n = self.n;
        let mut overlap = Matrix::new(n, n, 0i64);
        for v in 0..first.len() {
            overlap[(second[v], first[v])] += self.graph.weight(v) as i64;
        }
        // `rename[j]` is the label in `first` matched to part `j` of `second`.
        let (_, rename) = kuhn_munkres(&overlap);
        (0..first.len())
            .map(|v| {
                let other = rename[second[v]];
                if other == first[v] || self.rng.random_bool(0.5) {
                    first[v]
                } else {
                    other
                }
            })
            .collect()
    }

    /// Moves each vertex with probability `mutation_rate` to a random neighbour's part.
    fn mutate(&mut self, genes: &mut [usize]) {
        if self.rng.random_bool(self.params.regrow_rate) {
            self.dissolve_two_parts(genes);
        }
        for v in 0..genes.len() {
            if self.rng.random_bool(self.params.mutation_rate) {
                let neighbours = self.graph.neighbours(v);
                if !neighbours.is_empty() {
                    let (w, _) = neighbours[self.rng.random_range(0..neighbours.len())];
                    if genes[w] != UNASSIGNED {
                        genes[v] = genes[w];
                    }
                }
            }
        }
    }

    /// The regrowing mutation: a random part and a random part adjacent to it lose all their
    /// vertices, which repair then shares out again from two new random seeds among them.
    fn dissolve_two_parts(&mut self, genes: &mut [usize]) {
        let first = self.rng.random_range(0..self.n);
        let mut adjacent: Vec<usize> = (0..genes.len())
            .filter(|&v| genes[v] == first)
            .flat_map(|v| self.graph.neighbours(v).iter().map(|&(w, _)| genes[w]))
            .filter(|&q| q != first && q != UNASSIGNED)
            .collect();
        adjacent.sort_unstable();
        adjacent.dedup();
        if adjacent.is_empty() {
            return;
        }
        let second = adjacent[self.rng.random_range(0..adjacent.len())];
        for gene in genes.iter_mut() {
            if *gene == first || *gene == second {
                *gene = UNASSIGNED;
            }
        }
    }

    /// Makes `genes` a valid partition (module doc, "repair") and improves it. Genes may be
    /// [`UNASSIGNED`] (left loose by the regrowing mutation).
    fn repair_and_improve(&mut self, genes: Vec<usize>) -> Individual {
        let (graph, n, m) = (self.graph, self.n, self.graph.vertex_count());
        // Keep the heaviest connected piece of every part (the first found among equals).
        let mut piece = vec![UNASSIGNED; m];
        let mut kept: Vec<Option<(u64, usize)>> = vec![None; n];
        let mut pieces = 0;
        for start in 0..m {
            if piece[start] != UNASSIGNED || genes[start] == UNASSIGNED {
                continue;
            }
            let p = genes[start];
            piece[start] = pieces;
            let mut stack = vec![start];
            let mut weight = 0;
            while let Some(v) = stack.pop() {
                weight += graph.weight(v);
                for &(w, _) in graph.neighbours(v) {
                    if piece[w] == UNASSIGNED && genes[w] == p {
                        piece[w] = pieces;
                        stack.push(w);
                    }
                }
            }
            if kept[p].is_none_or(|(best, _)| weight > best) {
                kept[p] = Some((weight, pieces));
            }
            pieces += 1;
        }
        let mut part_of: Vec<usize> = (0..m)
            .map(|v| if genes[v] != UNASSIGNED && kept[genes[v]].is_some_and(|(_, k)| k == piece[v]) { genes[v] } else { UNASSIGNED })
            .collect();
        // Reseed empty parts: from a loose vertex if there is one, else from the heaviest part
        // that can spare a vertex and stay connected.
        let empty: Vec<usize> = (0..n).filter(|&p| kept[p].is_none()).collect();
        for p in empty {
            let loose: Vec<usize> = (0..m).filter(|&v| part_of[v] == UNASSIGNED).collect();
            if !loose.is_empty() {
                part_of[loose[self.rng.random_range(0..loose.len())]] = p;
            } else {
                self.steal_seed(&mut part_of, p);
            }
        }
        self.grow(&mut part_of, Some(&genes));
        self.improve(part_of)
    }

    /// Gives empty part `p` a vertex taken from the heaviest part (of at least two vertices) that
    /// stays connected without it. Only called when every vertex is assigned, so with `n <= m`
    /// such a part exists, and every connected part of two or more vertices has a vertex it can
    /// spare (a leaf of a spanning tree).
    fn steal_seed(&mut self, part_of: &mut [usize], p: usize) {
        let graph = self.graph;
        let mut weights = vec![0u64; self.n];
        let mut sizes = vec![0usize; self.n];
        for (v, &q) in part_of.iter().enumerate() {
            if q != UNASSIGNED {
                weights[q] += graph.weight(v);
                sizes[q] += 1;
            }
        }
        let mut donors: Vec<usize> = (0..self.n).filter(|&q| q != p && sizes[q] >= 2).collect();
        donors.sort_by_key(|&q| (std::cmp::Reverse(weights[q]), q));
        for q in donors {
            for v in 0..part_of.len() {
                if part_of[v] == q && self.scratch.part_connected_without(graph, part_of, q, sizes[q], v) {
                    part_of[v] = p;
                    return;
                }
            }
        }
    }

    /// Balanced region growing: until no vertex is loose, the lightest part (lowest label among
    /// equals) that touches a loose vertex takes one: a random one without `prefer`, else the
    /// lowest one `prefer` puts in that part, else the lowest one. Each part stays connected.
    /// The graph is connected and every part non-empty, so every loose vertex is reached.
    fn grow(&mut self, part_of: &mut [usize], prefer: Option<&[usize]>) {
        let graph = self.graph;
        let n = self.n;
        let mut weights = vec![0u64; n];
        // frontier[p]: the loose vertices adjacent to part p, sorted.
        let mut frontier: Vec<Vec<usize>> = vec![Vec::new(); n];
        let mut loose = 0;
        for v in 0..part_of.len() {
            match part_of[v] {
                UNASSIGNED => loose += 1,
                p => {
                    weights[p] += graph.weight(v);
                    for &(w, _) in graph.neighbours(v) {
                        if part_of[w] == UNASSIGNED {
                            frontier[p].push(w);
                        }
                    }
                }
            }
        }
        for list in &mut frontier {
            list.sort_unstable();
            list.dedup();
        }
        while loose > 0 {
            let Some(p) = (0..n).filter(|&p| !frontier[p].is_empty()).min_by_key(|&p| (weights[p], p)) else {
                // Unreachable for a connected graph with non-empty parts; stop rather than loop.
                break;
            };
            let list = &frontier[p];
            let index = match prefer {
                None => self.rng.random_range(0..list.len()),
                Some(genes) => list.iter().position(|&v| genes[v] == p).unwrap_or(0),
            };
            let v = list[index];
            part_of[v] = p;
            weights[p] += graph.weight(v);
            loose -= 1;
            for list in &mut frontier {
                if let Ok(i) = list.binary_search(&v) {
                    list.remove(i);
                }
            }
            for &(w, _) in graph.neighbours(v) {
                if part_of[w] == UNASSIGNED {
                    if let Err(i) = frontier[p].binary_search(&w) {
                        frontier[p].insert(i, w);
                    }
                }
            }
        }
    }

    /// Local search (module doc), then scoring.
    fn improve(&mut self, mut part_of: Vec<usize>) -> Individual {
        local_search(self.graph, self.n, &mut part_of, &mut self.scratch, Phase::Balance);
        local_search(self.graph, self.n, &mut part_of, &mut self.scratch, Phase::Doors);
        let genes = canonical(&part_of, self.n);
        let (_, score) = evaluate(self.graph, self.n, &genes);
        Individual { genes, score }
    }
}

fn sort_population(population: &mut [Individual]) {
    population.sort_by(|a, b| a.rank_key().cmp(&b.rank_key()));
}

/// What a pass of the local search lowers, after the heaviest weight and the number of parts at
/// it (which no move may raise).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// The sum of squared part weights, then doors and splits cut: spreads weight, so that a
    /// light part can take weight passed along a chain of parts even when that cuts doors.
    Balance,
    /// Doors cut, then splits cut, then the sum of squares.
    Doors,
}

/// The heaviest part weight and the number of parts at it.
fn heaviest(weights: &[u64]) -> (u64, usize) {
    let max = weights.iter().copied().max().unwrap_or(0);
    (max, weights.iter().filter(|w| **w == max).count())
}

/// First-improvement descent over single-vertex moves between adjacent parts that keep both
/// parts connected and non-empty, in vertex order, until a whole pass finds none. A move must
/// lower (heaviest weight, parts at it, then the phase's terms) lexicographically; that key
/// strictly decreases over a finite set, so the descent terminates.
///
/// The sum of squares needs no bookkeeping: moving weight w from a part of weight a to one of
/// weight b changes it by 2w(b + w - a), so only the sign of b + w - a matters.
fn local_search(graph: &TopologicalGraph, n: usize, part_of: &mut [usize], scratch: &mut Scratch, phase: Phase) {
    let m = part_of.len();
    let mut weights = vec![0u64; n];
    let mut sizes = vec![0usize; n];
    for (v, &p) in part_of.iter().enumerate() {
        weights[p] += graph.weight(v);
        sizes[p] += 1;
    }
    let (_, score) = evaluate(graph, n, part_of);
    let (mut doors, mut splits) = (score.doors, score.splits);
    let mut top = heaviest(&weights);
    // A vertex whose part stayed disconnected without it need not be checked again until that
    // part changes: `refused[v]` holds (part, version of the part) at the failed check.
    let mut version = vec![0u32; n];
    let mut refused: Vec<(usize, u32)> = vec![(UNASSIGNED, 0); m];
    let mut targets: Vec<usize> = Vec::new();
    let mut since_last_move = 0;
    let mut v = 0;
    while since_last_move < m {
        let from = part_of[v];
        let mut moved = false;
        if sizes[from] >= 2 && refused[v] != (from, version[from]) {
            // The parts next to v, each once, in neighbour order (empty inside a part).
            targets.clear();
            for &(u, _) in graph.neighbours(v) {
                let p = part_of[u];
                if p != from && !targets.contains(&p) {
                    targets.push(p);
                }
            }
            let w = graph.weight(v);
            for &to in &targets {
                let (a, b) = (weights[from], weights[to] + w);
                // The heaviest part may not grow, and a balancing move must pass weight to a
                // lighter part.
                if b > top.0 || (phase == Phase::Balance && b >= a) {
                    continue;
                }
                // Cut edges at v before and after the move.
                let (mut new_doors, mut new_splits) = (doors, splits);
                for &(u, edge) in graph.neighbours(v) {
                    let before = usize::from(part_of[u] != from);
                    let after = usize::from(part_of[u] != to);
                    match edge.kind {
                        BoundaryKind::CriticalLine => new_doors = new_doors + after - before,
                        BoundaryKind::Split => new_splits = new_splits + after - before,
                    }
                }
                weights[from] -= w;
                weights[to] += w;
                let new_top = heaviest(&weights);
                let squares = b.cmp(&a);
                let better = match new_top.cmp(&top) {
                    std::cmp::Ordering::Less => true,
                    std::cmp::Ordering::Greater => false,
                    std::cmp::Ordering::Equal => match phase {
                        // b < a here, so the squares fell.
                        Phase::Balance => true,
                        Phase::Doors => (new_doors, new_splits, squares) < (doors, splits, std::cmp::Ordering::Equal),
                    },
                };
                if better {
                    if scratch.part_connected_without(graph, part_of, from, sizes[from], v) {
                        part_of[v] = to;
                        sizes[from] -= 1;
                        sizes[to] += 1;
                        version[from] += 1;
                        version[to] += 1;
                        doors = new_doors;
                        splits = new_splits;
                        top = new_top;
                        moved = true;
                        break;
                    }
                    refused[v] = (from, version[from]);
                    weights[from] += w;
                    weights[to] -= w;
                    break;
                }
                weights[from] += w;
                weights[to] -= w;
            }
        }
        since_last_move = if moved { 0 } else { since_last_move + 1 };
        v = (v + 1) % m;
    }
}

// ---------------------------------------------------------------------------------------------
// Exact branch and bound.

/// The optimum of the module doc's ranking by exhaustive branch and bound, or `None` when the
/// graph has more than `limit` vertices (or more than 64), or the request is one
/// [`partition_ga`] would refuse (no robot, more robots than regions, a disconnected graph).
///
/// The search builds parts in canonical order: each new part is a connected set of unassigned
/// vertices containing the lowest unassigned one, so every partition is met exactly once. It
/// prunes on the heaviest part so far, an equal share of what is left, the doors and splits
/// already certain to be cut, and on a remainder with more components than parts left. Cost
/// grows with the number of connected vertex sets: measured in a release build on random sparse
/// graphs, up to 20 vertices take at most about 0.1 s, 24 vertices 0.15 s, 28 vertices up to 3 s
/// and 32 vertices up to minutes, so keep `limit` near 20-24.
pub fn exact_partition(graph: &TopologicalGraph, n: usize, limit: usize) -> Option<GraphPartition> {
    let m = graph.vertex_count();
    if m > limit.min(64) || check_request(graph, n).is_err() {
        return None;
    }
    let bit = |v: usize| 1u64 << v;
    let mut search = Exact {
        n,
        weights: graph.weights(),
        adjacent: vec![0; m],
        doors: vec![0; m],
        splits: vec![0; m],
        parts: Vec::with_capacity(n),
        best: None,
    };
    for (u, v, edge) in graph.edges() {
        search.adjacent[u] |= bit(v);
        search.adjacent[v] |= bit(u);
        let kind = match edge.kind {
            BoundaryKind::CriticalLine => &mut search.doors,
            BoundaryKind::Split => &mut search.splits,
        };
        kind[u] |= bit(v);
        kind[v] |= bit(u);
    }
    let all = if m == 64 { u64::MAX } else { bit(m) - 1 };
    search.search(all, 0, 0, 0);
    search.best.map(|(_, part_of)| GraphPartition::measure(graph, n, &part_of, 0))
}

#[derive(Debug)]
struct Exact<'a> {
    n: usize,
    weights: &'a [u64],
    /// Per vertex, bit masks of its neighbours, its door neighbours and its split neighbours.
    adjacent: Vec<u64>,
    doors: Vec<u64>,
    splits: Vec<u64>,
    /// The parts decided so far, in canonical order.
    parts: Vec<u64>,
    best: Option<(Score, Vec<usize>)>,
}

fn bits(mut mask: u64) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let v = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            v
        })
    })
}

impl Exact<'_> {
    fn weight(&self, mask: u64) -> u64 {
        bits(mask).map(|v| self.weights[v]).sum()
    }

    fn components(&self, mask: u64) -> usize {
        let mut left = mask;
        let mut count = 0;
        while left != 0 {
            let mut reached = left & left.wrapping_neg();
            loop {
                let grown = bits(reached).fold(reached, |acc, v| acc | (self.adjacent[v] & left));
                if grown == reached {
                    break;
                }
                reached = grown;
            }
            left &= !reached;
            count += 1;
        }
        count
    }

    /// Whether a partial solution whose score can only grow from `bound` may still beat or tie
    /// the incumbent.
    fn hopeful(&self, bound: Score) -> bool {
        self.best.as_ref().is_none_or(|(best, _)| bound <= *best)
    }

    /// Chooses the remaining `n - parts.len()` parts among `unassigned`.
    fn search(&mut self, unassigned: u64, max: u64, doors: usize, splits: usize) {
        let left = self.n - self.parts.len();
        if left == 0 {
            if unassigned == 0 {
                self.record(Score { max, doors, splits });
            }
            return;
        }
        if (unassigned.count_ones() as usize) < left {
            return;
        }
        let share = self.weight(unassigned).div_ceil(left as u64);
        if !self.hopeful(Score { max: max.max(share), doors, splits }) || self.components(unassigned) > left {
            return;
        }
        if left == 1 {
            self.place(unassigned, unassigned, max, doors, splits);
            return;
        }
        let lowest = unassigned & unassigned.wrapping_neg();
        let first = lowest.trailing_zeros() as usize;
        let frontier = self.adjacent[first] & unassigned;
        self.enumerate(unassigned, lowest, self.weights[first], frontier, 0, max, doors, splits);
    }

    /// Visits every connected set of `unassigned` vertices that contains `set`, extends it only
    /// through `frontier` and avoids `excluded`, and places each as the next part. Each set is
    /// reached by exactly one sequence of include/exclude decisions on the lowest frontier
    /// vertex.
    #[allow(clippy::too_many_arguments)]
    fn enumerate(
        &mut self,
        unassigned: u64,
        set: u64,
        set_weight: u64,
        frontier: u64,
        excluded: u64,
        max: u64,
        doors: usize,
        splits: usize,
    ) {
        if frontier == 0 {
            // The rest must be able to hold the remaining parts.
            if (unassigned & !set).count_ones() as usize >= self.n - self.parts.len() - 1 {
                self.place(unassigned, set, max, doors, splits);
            }
            return;
        }
        let v = frontier.trailing_zeros() as usize;
        let vbit = 1u64 << v;
        let heavier = set_weight + self.weights[v];
        // Positive weights: a set too heavy now stays too heavy with more vertices.
        if self.best.as_ref().is_none_or(|(best, _)| heavier <= best.max) {
            let grown = set | vbit;
            let next_frontier = (frontier | self.adjacent[v]) & unassigned & !grown & !excluded;
            self.enumerate(unassigned, grown, heavier, next_frontier, excluded, max, doors, splits);
        }
        self.enumerate(unassigned, set, set_weight, frontier & !vbit, excluded | vbit, max, doors, splits);
    }

    /// Makes `set` the next part and searches the rest. Edges from the part to the rest are cut
    /// whatever follows; edges to earlier parts were counted when those were placed.
    fn place(&mut self, unassigned: u64, set: u64, max: u64, doors: usize, splits: usize) {
        let rest = unassigned & !set;
        let cut_doors: usize = bits(set).map(|v| (self.doors[v] & rest).count_ones() as usize).sum();
        let cut_splits: usize = bits(set).map(|v| (self.splits[v] & rest).count_ones() as usize).sum();
        let max = max.max(self.weight(set));
        let (doors, splits) = (doors + cut_doors, splits + cut_splits);
        if !self.hopeful(Score { max, doors, splits }) {
            return;
        }
        self.parts.push(set);
        self.search(rest, max, doors, splits);
        self.parts.pop();
    }

    fn record(&mut self, score: Score) {
        let mut part_of = vec![0; self.weights.len()];
        for (p, &set) in self.parts.iter().enumerate() {
            for v in bits(set) {
                part_of[v] = p;
            }
        }
        let better = match &self.best {
            None => true,
            Some((best, best_parts)) => (score, &part_of) < (*best, best_parts),
        };
        if better {
            self.best = Some((score, part_of));
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Trees.

/// The exact min-max connected partition of a tree into `n` parts, or `None` if `graph` is not a
/// tree or the request is one [`partition_ga`] would refuse.
///
/// For a bound B, the fewest connected parts of weight at most B are found by the greedy of
/// Kundu and Misra ("A linear tree partitioning algorithm", SIAM J. Comput. 6(1), 1977): visit
/// the vertices children first; each vertex gathers itself and what its children did not cut
/// off, and while that exceeds B it cuts off its heaviest remaining child. The fewest parts only
/// drops as B grows, so a binary search over B in [heaviest vertex, W] finds the smallest B
/// needing at most `n` parts, which is the optimum. Parts are then split (the heaviest first,
/// at the edge that best halves it) until there are exactly `n`; with positive weights splitting
/// never makes the heaviest part heavier.
///
/// Optimal on the balancing factor only: every partition of a tree into `n` connected parts cuts
/// exactly `n - 1` edges, and the mix of doors and splits among them is not optimised.
pub fn tree_partition(graph: &TopologicalGraph, n: usize) -> Option<GraphPartition> {
    if !graph.is_tree() || check_request(graph, n).is_err() {
        return None;
    }
    let tree = RootedTree::new(graph);
    let (mut lo, mut hi) = (graph.weights().iter().copied().max().unwrap_or(0), graph.total_weight());
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if tree.greedy_cuts(graph, mid).1 <= n {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    let (mut cut, mut parts) = tree.greedy_cuts(graph, lo);
    while parts < n {
        tree.split_heaviest(graph, &mut cut);
        parts += 1;
    }
    Some(GraphPartition::measure(graph, n, &tree.part_of(&cut), 0))
}

/// A tree rooted at vertex 0.
#[derive(Debug)]
struct RootedTree {
    /// `parent[v]`, none for the root.
    parent: Vec<Option<usize>>,
    /// Vertices in depth-first preorder: every parent before its children.
    preorder: Vec<usize>,
    children: Vec<Vec<usize>>,
}

impl RootedTree {
    fn new(graph: &TopologicalGraph) -> RootedTree {
        let m = graph.vertex_count();
        let mut parent = vec![None; m];
        let mut children = vec![Vec::new(); m];
        let mut preorder = Vec::with_capacity(m);
        let mut seen = vec![false; m];
        let mut stack = vec![0];
        seen[0] = true;
        while let Some(v) = stack.pop() {
            preorder.push(v);
            for &(w, _) in graph.neighbours(v) {
                if !seen[w] {
                    seen[w] = true;
                    parent[w] = Some(v);
                    children[v].push(w);
                    stack.push(w);
                }
            }
        }
        RootedTree { parent, preorder, children }
    }

    /// Kundu-Misra for bound `bound` (at least the heaviest vertex): which vertices have the edge
    /// to their parent cut, and the number of parts.
    fn greedy_cuts(&self, graph: &TopologicalGraph, bound: u64) -> (Vec<bool>, usize) {
        let m = graph.vertex_count();
        let mut cut = vec![false; m];
        let mut residual = vec![0u64; m];
        let mut parts = 1;
        let mut kids: Vec<(u64, usize)> = Vec::new();
        for &v in self.preorder.iter().rev() {
            kids.clear();
            kids.extend(self.children[v].iter().map(|&c| (residual[c], c)));
            // Heaviest first, lower vertex first among equals.
            kids.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
            let mut total = graph.weight(v) + kids.iter().map(|k| k.0).sum::<u64>();
            for &(w, c) in &kids {
                if total <= bound {
                    break;
                }
                total -= w;
                cut[c] = true;
                parts += 1;
            }
            residual[v] = total;
        }
        (cut, parts)
    }

    /// Labels the components left by the cut edges, in preorder.
    fn part_of(&self, cut: &[bool]) -> Vec<usize> {
        let mut part_of = vec![0; cut.len()];
        let mut next = 0;
        for &v in &self.preorder {
            part_of[v] = match self.parent[v] {
                Some(p) if !cut[v] => part_of[p],
                _ => {
                    next += 1;
                    next - 1
                }
            };
        }
        part_of
    }

    /// Cuts one more edge: inside the heaviest part that has one (lowest label among equals), the
    /// edge whose heavier side is lightest (lowest child vertex among equals).
    fn split_heaviest(&self, graph: &TopologicalGraph, cut: &mut [bool]) {
        let part_of = self.part_of(cut);
        let parts = part_of.iter().copied().max().map_or(0, |p| p + 1);
        let mut weights = vec![0u64; parts];
        let mut sizes = vec![0usize; parts];
        for (v, &p) in part_of.iter().enumerate() {
            weights[p] += graph.weight(v);
            sizes[p] += 1;
        }
        let Some(target) = (0..parts).filter(|&p| sizes[p] >= 2).min_by_key(|&p| (std::cmp::Reverse(weights[p]), p)) else {
            return;
        };
        // Weight of each vertex's subtree within the target part.
        let mut below = vec![0u64; cut.len()];
        for &v in self.preorder.iter().rev() {
            if part_of[v] == target {
                below[v] += graph.weight(v);
                if let Some(p) = self.parent[v] {
                    if !cut[v] {
                        below[p] += below[v];
                    }
                }
            }
        }
        let best = (0..cut.len())
            .filter(|&v| part_of[v] == target && self.parent[v].is_some() && !cut[v])
            .min_by_key(|&v| (below[v].max(weights[target] - below[v]), v));
        if let Some(v) = best {
            cut[v] = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use rand::Rng;

    use super::*;
    use crate::partition::Boundary;

    /// A random connected graph: a random tree (each vertex joined to a random earlier one) plus
    /// each other pair with probability `extra`; weights 1 to 100, kinds at random.
    fn random_graph(seed: u64, m: usize, extra: f64) -> TopologicalGraph {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let areas: Vec<usize> = (0..m).map(|_| rng.random_range(1..=100)).collect();
        let kind = |rng: &mut ChaCha8Rng| if rng.random_bool(0.5) { BoundaryKind::CriticalLine } else { BoundaryKind::Split };
        let mut boundaries = Vec::new();
        for v in 1..m {
            let u = rng.random_range(0..v);
            boundaries.push(Boundary { a: u as u32 + 1, b: v as u32 + 1, kind: kind(&mut rng), length: 1 });
        }
        for u in 0..m {
            for v in u + 1..m {
                let present = boundaries.iter().any(|b| (b.a, b.b) == (u as u32 + 1, v as u32 + 1));
                if !present && rng.random_bool(extra) {
                    boundaries.push(Boundary { a: u as u32 + 1, b: v as u32 + 1, kind: kind(&mut rng), length: 1 });
                }
            }
        }
        TopologicalGraph::new(&areas, &boundaries).unwrap()
    }

    fn edge(a: u32, b: u32, kind: BoundaryKind) -> Boundary {
        Boundary { a, b, kind, length: 1 }
    }

    /// Every labelling of `n^m`, keeping the connected ones: the reference for tiny graphs.
    fn brute_force(graph: &TopologicalGraph, n: usize) -> GraphPartition {
        let m = graph.vertex_count();
        let mut best: Option<GraphPartition> = None;
        let mut labels = vec![0usize; m];
        loop {
            if is_connected_partition(graph, n, &labels) && (0..n).all(|p| labels.contains(&p)) {
                let candidate = GraphPartition::measure(graph, n, &labels, 0);
                if best.as_ref().is_none_or(|b| (candidate.score(), &candidate.part_of) < (b.score(), &b.part_of)) {
                    best = Some(candidate);
                }
            }
            let Some(i) = labels.iter().position(|l| *l + 1 < n) else { break };
            labels[i] += 1;
            labels[..i].fill(0);
        }
        best.unwrap()
    }

    fn assert_valid(graph: &TopologicalGraph, n: usize, p: &GraphPartition) {
        assert!(is_connected_partition(graph, n, &p.part_of), "{p:?}");
        assert_eq!(p.part_of, canonical(&p.part_of, n));
        assert_eq!(p.part_count(), n);
        assert!(p.part_weights.iter().all(|w| *w > 0), "an empty part: {p:?}");
        assert_eq!(p.part_weights.iter().sum::<u64>(), graph.total_weight());
        let (weights, score) = evaluate(graph, n, &p.part_of);
        assert_eq!(weights, p.part_weights);
        assert_eq!((score.doors, score.splits), (p.doors_cut, p.splits_cut));
        let expected = n as f64 * p.max_part_weight() as f64 / graph.total_weight() as f64;
        assert!((p.balancing_factor - expected).abs() < 1e-12);
        assert!(p.balancing_factor >= 1.0 - 1e-12);
    }

    #[test]
    fn exact_agrees_with_brute_force_on_tiny_graphs() {
        for seed in 0..24 {
            let m = 4 + seed as usize % 5;
            let n = 2 + seed as usize % 3;
            let graph = random_graph(seed, m, 0.3);
            let exact = exact_partition(&graph, n, 20).unwrap();
            assert_valid(&graph, n, &exact);
            assert_eq!(exact, brute_force(&graph, n), "seed {seed}");
        }
    }

    #[test]
    fn ga_reaches_the_exact_optimum_on_small_random_graphs() {
        let params = GaParams::default();
        let mut same_score = 0;
        for seed in 0..30 {
            let m = 8 + seed as usize % 7;
            let n = 2 + seed as usize % 4;
            let graph = random_graph(1000 + seed, m, 0.25);
            let exact = exact_partition(&graph, n, 20).unwrap();
            let ga = partition_ga(&graph, n, &params, seed).unwrap();
            assert_valid(&graph, n, &ga);
            // The exact search is optimal, so the GA cannot do better; it must come within 1%.
            assert!(ga.balancing_factor >= exact.balancing_factor - 1e-12, "seed {seed}");
            assert!(ga.balancing_factor <= exact.balancing_factor * 1.01, "seed {seed}: GA {ga:?} exact {exact:?}");
            same_score += usize::from(ga.score() == exact.score());
        }
        // The door tie-break too, on all but a few.
        assert!(same_score >= 27, "{same_score} of 30 match on balance, doors and splits");
    }

    #[test]
    fn ga_reaches_the_tree_optimum_on_random_trees() {
        let params = GaParams::default();
        for seed in 0..20 {
            let m = 10 + 4 * (seed as usize % 9);
            let n = 2 + seed as usize % 6;
            let graph = random_graph(2000 + seed, m, 0.0);
            assert!(graph.is_tree());
            let tree = tree_partition(&graph, n).unwrap();
            assert_valid(&graph, n, &tree);
            let ga = partition_ga(&graph, n, &params, seed).unwrap();
            assert_valid(&graph, n, &ga);
            assert!(ga.max_part_weight() >= tree.max_part_weight(), "seed {seed}");
            assert!(ga.balancing_factor <= tree.balancing_factor * 1.01, "seed {seed}: GA {ga:?} tree {tree:?}");
        }
    }

    #[test]
    fn tree_partition_agrees_with_exact_on_small_trees() {
        for seed in 0..30 {
            let m = 6 + seed as usize % 10;
            let n = 1 + seed as usize % 5;
            let graph = random_graph(3000 + seed, m, 0.0);
            let tree = tree_partition(&graph, n).unwrap();
            assert_valid(&graph, n, &tree);
            assert_eq!(tree.max_part_weight(), exact_partition(&graph, n, 20).unwrap().max_part_weight(), "seed {seed}");
        }
        // Every region its own part.
        let graph = random_graph(7, 6, 0.0);
        assert_eq!(tree_partition(&graph, 6).unwrap().part_of, vec![0, 1, 2, 3, 4, 5]);
    }

    #[test]
    fn fewer_doors_break_ties_in_balance() {
        use BoundaryKind::{CriticalLine as Door, Split};
        // A ring of four equal rooms: {1, 2} + {3, 4} cuts two splits, {2, 3} + {4, 1} two doors.
        let graph =
            TopologicalGraph::new(&[5, 5, 5, 5], &[edge(1, 2, Door), edge(2, 3, Split), edge(3, 4, Door), edge(4, 1, Split)]).unwrap();
        let exact = exact_partition(&graph, 2, 20).unwrap();
        assert_eq!(exact.part_of, vec![0, 0, 1, 1]);
        assert_eq!((exact.doors_cut, exact.splits_cut), (0, 2));
        assert_eq!(exact.balancing_factor, 1.0);
        assert!(exact.meets(1.05));
        assert_eq!(partition_ga(&graph, 2, &GaParams::default(), 3).unwrap().part_of, exact.part_of);
        // Balance still comes first: with one heavy room the doors must be cut.
        let graph =
            TopologicalGraph::new(&[5, 5, 5, 15], &[edge(1, 2, Door), edge(2, 3, Split), edge(3, 4, Door), edge(4, 1, Split)]).unwrap();
        let exact = exact_partition(&graph, 2, 20).unwrap();
        assert_eq!(exact.parts(), vec![vec![0, 1, 2], vec![3]]);
        assert_eq!(exact.doors_cut, 1);
    }

    #[test]
    fn a_seed_reproduces_a_run() {
        let graph = random_graph(11, 40, 0.08);
        let params = GaParams { generations: 30, ..GaParams::default() };
        let a = partition_ga(&graph, 5, &params, 99).unwrap();
        assert_eq!(a, partition_ga(&graph, 5, &params, 99).unwrap());
        assert!(a.generations_run >= 1 && a.generations_run <= 30);
    }

    #[test]
    fn repair_reseeds_empty_parts_from_full_ones() {
        // Everything in part 0: parts 1 and 2 take their seeds from it.
        let graph = random_graph(21, 9, 0.2);
        let params = GaParams::default();
        let mut ga = Ga { graph: &graph, n: 3, params: &params, rng: ChaCha8Rng::seed_from_u64(1), scratch: Scratch::new(9) };
        let child = ga.repair_and_improve(vec![0; 9]);
        assert_valid(&graph, 3, &GraphPartition::measure(&graph, 3, &child.genes, 0));
    }

    #[test]
    fn one_robot_takes_everything() {
        let graph = random_graph(5, 9, 0.2);
        let p = partition_ga(&graph, 1, &GaParams::default(), 0).unwrap();
        assert_eq!(p.part_of, vec![0; 9]);
        assert_eq!(p.balancing_factor, 1.0);
        assert_eq!((p.doors_cut, p.splits_cut, p.generations_run), (0, 0, 0));
    }

    #[test]
    fn the_target_stops_the_run_early() {
        let graph = random_graph(12, 60, 0.05);
        let loose = GaParams { target_balance: Some(2.0), ..GaParams::default() };
        let p = partition_ga(&graph, 4, &loose, 1).unwrap();
        assert!(p.meets(2.0));
        assert_eq!(p.generations_run, 0, "the initial population already meets t = 2");
    }

    #[test]
    fn bad_requests_are_named_errors() {
        use BoundaryKind::Split;
        let params = GaParams::default();
        let graph = random_graph(1, 5, 0.0);
        assert_eq!(partition_ga(&graph, 0, &params, 0), Err(PartitionError::ZeroRobots));
        assert_eq!(partition_ga(&graph, 6, &params, 0), Err(PartitionError::TooFewRegions { robots: 6, regions: 5 }));
        let split = TopologicalGraph::new(&[1, 1, 1], &[edge(1, 2, Split)]).unwrap();
        assert_eq!(partition_ga(&split, 2, &params, 0), Err(PartitionError::DisconnectedGraph { components: 2 }));
        for (name, bad) in [
            ("population", GaParams { population: 1, ..params.clone() }),
            ("crossover_rate", GaParams { crossover_rate: 1.5, ..params.clone() }),
            ("mutation_rate", GaParams { mutation_rate: f64::NAN, ..params.clone() }),
            ("regrow_rate", GaParams { regrow_rate: -0.1, ..params.clone() }),
            ("elitism", GaParams { elitism: 40, ..params.clone() }),
            ("tournament_size", GaParams { tournament_size: 0, ..params.clone() }),
            ("stall_generations", GaParams { stall_generations: 0, ..params.clone() }),
            ("target_balance", GaParams { target_balance: Some(0.9), ..params.clone() }),
        ] {
            assert!(
                matches!(partition_ga(&graph, 2, &bad, 0), Err(PartitionError::InvalidParameter { name: n, .. }) if n == name),
                "{name}"
            );
        }
        // The exact solvers decline what the GA refuses, graphs above their limit and non-trees.
        assert_eq!(exact_partition(&graph, 0, 20), None);
        assert_eq!(exact_partition(&graph, 6, 20), None);
        assert_eq!(exact_partition(&split, 2, 20), None);
        assert_eq!(exact_partition(&graph, 2, 4), None);
        assert_eq!(tree_partition(&split, 2), None);
        assert_eq!(tree_partition(&graph, 6), None);
        assert_eq!(tree_partition(&random_graph(1, 8, 0.5), 2), None);
    }

    #[test]
    fn params_parse_with_defaults_and_refuse_unknown_keys() {
        use serde::de::value::{Error, MapDeserializer};
        // coord has no format crate; serde's own map deserializer stands in for a config file.
        let parse = |key: &'static str| GaParams::deserialize(MapDeserializer::<_, Error>::new([(key, 10usize)].into_iter()));
        assert_eq!(parse("population").unwrap(), GaParams { population: 10, ..GaParams::default() });
        assert!(parse("populaton").is_err());
    }

    /// The size the pipeline meets (a hundred regions, seven robots): the result is valid and
    /// within the thesis's t (its time is measured by the criterion bench, not here).
    #[test]
    fn a_hundred_regions_for_seven_robots() {
        let graph = random_graph(42, 100, 0.03);
        let p = partition_ga(&graph, 7, &GaParams::default(), 7).unwrap();
        assert_valid(&graph, 7, &p);
        println!(
            "GA, 100 vertices / {} edges, n = 7: {} generations, balancing factor {:.4}, doors {}, lower bound {:.4}",
            graph.edge_count(),
            p.generations_run,
            p.balancing_factor,
            p.doors_cut,
            balancing_factor(lower_bound(&graph, 7), 7, graph.total_weight())
        );
        assert!(p.meets(1.05), "{p:?}");
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

        /// Any chromosome, even one with loose vertices, missing parts or scattered parts,
        /// repairs into a valid partition.
        #[test]
        fn repair_makes_any_assignment_a_connected_partition(
            graph_seed in any::<u64>(), m in 2usize..30, n in 2usize..8, extra in 0.0f64..0.3, seed in any::<u64>(),
            labels in proptest::collection::vec(0usize..10, 30),
        ) {
            let n = n.min(m);
            let graph = random_graph(graph_seed, m, extra);
            let params = GaParams::default();
            let mut ga = Ga { graph: &graph, n, params: &params, rng: ChaCha8Rng::seed_from_u64(seed), scratch: Scratch::new(m) };
            // Labels at or above n stand for loose vertices; few distinct labels leave parts empty.
            let genes: Vec<usize> = labels[..m].iter().map(|&l| if l < n { l } else { UNASSIGNED }).collect();
            let child = ga.repair_and_improve(genes);
            let p = GraphPartition::measure(&graph, n, &child.genes, 0);
            assert_valid(&graph, n, &p);
            prop_assert_eq!(child.score, p.score());
        }

        #[test]
        fn every_solver_returns_connected_disjoint_covering_nonempty_parts(
            graph_seed in any::<u64>(), m in 2usize..16, n in 1usize..6, extra in 0.0f64..0.4, seed in any::<u64>(),
        ) {
            let n = n.min(m);
            let graph = random_graph(graph_seed, m, extra);
            let params = GaParams { population: 8, generations: 5, ..GaParams::default() };
            let ga = partition_ga(&graph, n, &params, seed).unwrap();
            assert_valid(&graph, n, &ga);
            let exact = exact_partition(&graph, n, 16).unwrap();
            assert_valid(&graph, n, &exact);
            prop_assert!(exact.score() <= ga.score());
            if let Some(tree) = tree_partition(&graph, n) {
                assert_valid(&graph, n, &tree);
                prop_assert_eq!(tree.max_part_weight(), exact.max_part_weight());
            }
        }
    }
}
