//! The whole partitioning pipeline of thesis 6.6 (figure 6.6) and its two baselines as one
//! stage machine: a host creates a [`Pipeline`], calls [`Pipeline::run_next_stage`] until it
//! returns `None` (timing each stage if it likes: `coord` reads no clock), then takes the
//! [`PartitionOutcome`].
//!
//! The three methods:
//! - `mbcp`, the thesis's method: the robots gather at a compact start (the `n` free cells
//!   nearest a start point), disperse (step 1), take Voronoi cells and auction what they cannot
//!   reach (steps 2-4, which in the thesis is how the robots come to know the whole map); then
//!   the merged map is segmented (steps 5-8), turned into the topological graph (step 9),
//!   partitioned by the genetic algorithm (step 10) and the parts assigned to the robots where
//!   they stand (step 11). The parts depend only on the map, `n` and the GA's seed, never on
//!   where the robots started; only the assignment does.
//! - `kh`, the KH baseline (Hungerford 2016; thesis 6.3): steps 2-4 only, from `n` random free
//!   cells drawn from the seed, as the thesis ran it (100 random placements per case); its
//!   parts are the robots' final territories.
//! - `darp`, the DARP baseline (Kapoutsis 2017, from outside the thesis), from the same random
//!   cells as `kh` for the same seed.
//!
//! Free space in several components: the largest is partitioned and the rest reported as
//! unreachable. Parts are numbered 1..=n in row-major order of their first cell, so a label
//! image does not depend on the internal numbering of a method.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::darp::{darp, DarpParams};
use super::dispersion::{compact_start, disperse, DispersionParams};
use super::kh::{kh, voronoi_by_rank, Death, DeathStage};
use super::mbcp::{exact_partition, partition_ga, tree_partition, GaParams};

use super::segment::{SegmentParams, SegmentStage, Segmenter};
use super::topology::TopologicalGraph;

use super::{assign, Boundary, CellIndex, Floor, PartitionError};

/// The largest topological graph whose optimum the pipeline also computes exactly, to report
/// beside the GA's result (the branch and bound takes about 0.1 s at 20 vertices).
pub const EXACT_LIMIT: usize = 20;

/// A partitioning method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The thesis's maximally balanced connected partitioning (6.6-6.7).
    Mbcp,
    /// The KH baseline: Voronoi cells and auctions only.
    Kh,
    /// The DARP baseline.
    Darp,
}

impl Method {
    /// Every method, in the order the sweep reports them.
    pub const ALL: [Method; 3] = [Method::Mbcp, Method::Kh, Method::Darp];

    /// The method's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Method::Mbcp => "mbcp",
            Method::Kh => "kh",
            Method::Darp => "darp",
        }
    }

    /// The method called `name`, if any.
    pub fn parse(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The stages the method runs, in order.
    pub fn stages(self) -> &'static [Stage] {
        match self {
            Method::Mbcp => &[
                Stage::Dispersion,
                Stage::Territories,
                Stage::Clearance,
                Stage::VoronoiGraph,
                Stage::CriticalLines,
                Stage::Regions,
                Stage::Topology,
                Stage::Balancing,
                Stage::OptimumCheck,
                Stage::Assignment,
            ],
            Method::Kh => &[Stage::Territories],
            Method::Darp => &[Stage::Darp],
        }
    }
}

/// One stage of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Stage {
    /// Step 1: the potential-field dispersion from the compact start.
    Dispersion,
    /// Steps 2-4: Voronoi cells, reachable portions and auctions.
    Territories,
    /// Step 5, first half: the Euclidean distance transform (clearance and basis points).
    Clearance,
    /// Step 5: Thrun's Voronoi graph.
    VoronoiGraph,
    /// Steps 6-7 and the Cline rule of step 8: critical points and critical lines.
    CriticalLines,
    /// Step 8: simple regions, the splits of large regions, and their boundaries.
    Regions,
    /// Step 9: the topological graph.
    Topology,
    /// Step 10: the genetic algorithm.
    Balancing,
    /// Not the thesis's: the topological graph's exact optimum where it can be found (a tree, or
    /// at most [`EXACT_LIMIT`] regions), reported beside the GA's result. A stage of its own so
    /// that `balancing`'s time is the GA's alone.
    OptimumCheck,
    /// Step 11: the Hungarian assignment.
    Assignment,
    /// The DARP baseline.
    Darp,
}

impl Stage {
    /// The stage's name in metrics.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Dispersion => "dispersion",
            Stage::Territories => "territories",
            Stage::Clearance => "clearance",
            Stage::VoronoiGraph => "voronoi_graph",
            Stage::CriticalLines => "critical_lines",
            Stage::Regions => "regions",
            Stage::Topology => "topology",
            Stage::Balancing => "balancing",
            Stage::OptimumCheck => "optimum_check",
            Stage::Assignment => "assignment",
            Stage::Darp => "darp",
        }
    }
}

/// The tunables of every stage.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PipelineParams {
    /// The compact start's point (mbcp); drawn from the seed when `None`.
    pub start: Option<CellIndex>,
    /// Step 1.
    pub dispersion: DispersionParams,
    /// Steps 5-8.
    pub segment: SegmentParams,
    /// Step 10.
    pub ga: GaParams,
    /// DARP.
    pub darp: DarpParams,
    /// Robots that fail, and when (see [`Pipeline::new`] for the rule).
    pub deaths: Vec<Death>,
}

/// What a method says about its own run, for metrics.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MethodReport {
    /// Dispersion steps until the robots came to rest (mbcp).
    pub dispersion_steps: Option<usize>,
    /// Auctions held (mbcp, kh).
    pub auctions: Option<usize>,
    /// Cells each robot walked while following boundaries (mbcp, kh).
    pub walked_cells: Option<Vec<usize>>,
    /// Simple regions cut by the critical lines, before step 8's splits (mbcp).
    pub simple_regions: Option<usize>,
    /// Regions after the splits: the topological graph's vertices (mbcp).
    pub regions: Option<usize>,
    /// Critical points kept (mbcp).
    pub critical_points: Option<usize>,
    /// Regions split by step 8 (mbcp).
    pub splits: Option<usize>,
    /// The GA's generations (mbcp).
    pub generations: Option<usize>,
    /// The topological graph's balancing factor as the GA reached it, on region weights (mbcp).
    pub graph_balancing_factor: Option<f64>,
    /// The graph's optimal balancing factor, where it can be found exactly: by branch and bound
    /// on graphs of at most [`EXACT_LIMIT`] regions, or by the tree algorithm on a tree (mbcp).
    pub optimum_balancing_factor: Option<f64>,
    /// The topological graph's vertices and edges (mbcp).
    pub graph_vertices: Option<usize>,
    /// See `graph_vertices`.
    pub graph_edges: Option<usize>,
    /// DARP's iterations and whether it met its tolerance (darp).
    pub darp_iterations: Option<usize>,
    /// See `darp_iterations`.
    pub darp_converged: Option<bool>,
}

/// The result of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct PartitionOutcome {
    /// The method.
    pub method: Method,
    /// Part of each cell: 1..=parts for every cell of the partitioned component, 0 elsewhere.
    pub parts: Vec<u32>,
    /// Region of each cell, the same cells as `parts`: mbcp's simple regions; kh's auctioned
    /// units (each robot's reachable portion and every portion it auctioned); darp's parts.
    pub regions: Vec<u32>,
    /// Cells per part (`part_cells[p - 1]`).
    pub part_cells: Vec<usize>,
    /// The robot (index into the team) each part is assigned to.
    pub part_robot: Vec<usize>,
    /// The regions of each part, ascending.
    pub part_regions: Vec<Vec<u32>>,
    /// Cells per region.
    pub region_cells: Vec<usize>,
    /// The boundaries between regions (the topological graph's edges, for mbcp).
    pub boundaries: Vec<Boundary>,
    /// Doors (critical lines) whose two regions are in different parts (mbcp).
    pub doors_cut: Option<usize>,
    /// Where each robot started.
    pub start_cells: Vec<CellIndex>,
    /// Where each robot is when the parts are assigned.
    pub robot_cells: Vec<CellIndex>,
    /// Free cells outside the partitioned component.
    pub unreachable_cells: usize,
    /// The method's own figures.
    pub report: MethodReport,
}

/// What robots that ran steps 1-4 themselves (the partitioning robots of
/// [`super::robot`], live or on the simulated host's in-process fleet) hand to the pipeline.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotStages {
    /// Where each robot came to rest after step 1 (its Voronoi generator), by rank.
    pub placed: Vec<CellIndex>,
    /// Each cell's owner, `rank + 1` (0: nobody's).
    pub territory: Vec<u32>,
    /// Cell sides each robot walked in steps 3-4, by rank.
    pub walked_cells: Vec<usize>,
    /// Dispersion steps (0 without dispersion).
    pub dispersion_steps: usize,
    /// Auctions that placed a portion (sold, or kept by the no-progress rule).
    pub auctions: usize,
    /// The robots that died, ascending (they own nothing; their `placed` entry is where they
    /// started if they died before coming to rest).
    pub dead: Vec<usize>,
}

/// The stage machine: see the module doc. Cloning it after some stages lets a benchmark time
/// one stage on its own.
#[derive(Debug, Clone)]
pub struct Pipeline {
    floor: Floor,
    unreachable_cells: usize,
    method: Method,
    robots: usize,
    seed: u64,
    params: PipelineParams,
    next: usize,
    start_cells: Vec<CellIndex>,
    robot_cells: Vec<CellIndex>,
    /// Labels of each cell per robot index + 1 (territories, DARP parts, or GA parts).
    owner: Vec<u32>,
    regions: Vec<u32>,
    boundaries: Vec<Boundary>,
    segmenter: Option<Segmenter>,
    graph: Option<TopologicalGraph>,
    doors_cut: Option<usize>,
    part_robot: Vec<usize>,
    report: MethodReport,
    /// The robots that died in steps 1-4, once they have run (`None` before: then the deaths
    /// configured are taken as they are).
    dead: Option<Vec<usize>>,
}

impl Pipeline {
    /// Prepares a run of `method` for `robots` robots on the largest free component of
    /// `map`. Fails with a named error for zero robots, a map with no free cell, more robots
    /// than free cells in that component, a death that names no robot of the team, every robot
    /// dying, or (mbcp) a start that is not a free cell of that component.
    ///
    /// Deaths (`params.deaths`): the survivors finish with one part each. A robot that fails
    /// during dispersion is left out of the simulated dispersion from its start and is no
    /// Voronoi generator; one that fails when it learns its cell or when it is first called for
    /// a bid had a Voronoi cell, and the survivors sweep its land and auction it between them
    /// (the rule of `kh::kh`, which the robots of `super::robot` follow too). For mbcp the graph
    /// is then partitioned into as many parts as there are survivors and assigned to them; DARP
    /// runs with the survivors from the start.
    pub fn new(map: &Floor, method: Method, robots: usize, seed: u64, params: PipelineParams) -> Result<Pipeline, PartitionError> {
        if robots == 0 {
            return Err(PartitionError::ZeroRobots);
        }
        if let Some(death) = params.deaths.iter().find(|d| d.robot >= robots) {
            return Err(PartitionError::InvalidParameter {
                name: "kill",
                reason: format!("robot {} is not in the team of {robots} (ranks 0..{})", death.robot, robots - 1),
            });
        }
        if params.deaths.iter().map(|d| d.robot).collect::<std::collections::BTreeSet<_>>().len() >= robots {
            return Err(PartitionError::InvalidParameter { name: "kill", reason: "every robot of the team would die".into() });
        }
        let (floor, unreachable_cells) = map.largest_component()?;
        if let Some(start) = params.start.filter(|&s| method == Method::Mbcp && map.is_free(s) && !floor.is_free(s)) {
            // compact_start would call it "not a free cell", which is true of the partitioned
            // floor but puzzling to whoever drew the map.
            return Err(PartitionError::InvalidParameter {
                name: "start",
                reason: format!("cell {start} is free but not in the largest free component, the one partitioned"),
            });
        }
        let free_cells = floor.free_count();
        if robots > free_cells {
            return Err(PartitionError::TooManyRobots { robots, free_cells });
        }
        let start_cells = match method {
            Method::Mbcp => compact_start(&floor, robots, params.start, seed)?,
            Method::Kh | Method::Darp => random_cells(&floor, robots, seed),
        };
        Ok(Pipeline {
            robot_cells: start_cells.clone(),
            start_cells,
            floor,
            unreachable_cells,
            method,
            robots,
            seed,
            params,
            next: 0,
            owner: Vec::new(),
            regions: Vec::new(),
            boundaries: Vec::new(),
            segmenter: None,
            graph: None,
            doors_cut: None,
            part_robot: Vec::new(),
            report: MethodReport::default(),
            dead: None,
        })
    }

    /// Whether robot `r` fails at `stage` or earlier.
    fn dies_at(&self, r: usize, stage: DeathStage) -> bool {
        self.params.deaths.iter().any(|d| d.robot == r && d.stage <= stage)
    }

    /// The robots that finish, by rank: those that did not die in steps 1-4 once they have run
    /// (a robot killed in an auction nobody called it to survives), else those no death names.
    fn survivors(&self) -> Vec<usize> {
        match &self.dead {
            Some(dead) => (0..self.robots).filter(|r| !dead.contains(r)).collect(),
            None => (0..self.robots).filter(|&r| !self.params.deaths.iter().any(|d| d.robot == r)).collect(),
        }
    }

    /// The partitioned component (the map with every other free cell blocked).
    pub fn floor(&self) -> &Floor {
        &self.floor
    }

    /// Where each robot starts (the compact start for mbcp, random cells for kh and darp).
    pub fn start_cells(&self) -> &[CellIndex] {
        &self.start_cells
    }

    /// Takes steps 1-4 from robots that ran them (a live fleet) instead of running them here:
    /// the next stage is then the first after `territories`. The territories must cover every
    /// free cell of the partitioned component and nothing else (the merged map of 6.6 is then
    /// exactly the floor), with one placed cell per robot.
    ///
    /// Robots that died (`stages.dead`) own nothing; the survivors share the floor.
    ///
    /// Errors: a method without robot stages (darp), stages already run, territories that do
    /// not cover the floor or that a dead robot holds, or no survivor.
    pub fn adopt_robot_stages(&mut self, stages: RobotStages) -> Result<(), PartitionError> {
        if self.method == Method::Darp || self.next != 0 {
            return Err(PartitionError::StageOrder("robot stages adopted by darp or after a stage ran"));
        }
        let dead_label = |label: u32| label > 0 && stages.dead.contains(&(label as usize - 1));
        let covered = stages.territory.len() == self.floor.len()
            && (0..self.floor.len()).all(|c| (stages.territory[c] > 0) == self.floor.is_free(c))
            && stages.territory.iter().all(|&label| label as usize <= self.robots && !dead_label(label))
            && stages.dead.len() < self.robots;
        if !covered || stages.placed.len() != self.robots || stages.walked_cells.len() != self.robots {
            return Err(PartitionError::InvalidParameter {
                name: "territories",
                reason: "the robots' territories do not cover exactly the free cells of the floor, one label per robot".into(),
            });
        }
        self.robot_cells = stages.placed;
        self.report.auctions = Some(stages.auctions);
        self.report.walked_cells = Some(stages.walked_cells);
        if self.method == Method::Mbcp {
            self.report.dispersion_steps = Some(stages.dispersion_steps);
        }
        if self.method == Method::Kh {
            // The Voronoi cells had a generator for every robot alive at step 2.
            let generators: Vec<Option<CellIndex>> =
                (0..self.robots).map(|r| (!self.dies_at(r, DeathStage::BeforeVoronoi)).then_some(self.robot_cells[r])).collect();
            let voronoi = voronoi_by_rank(&self.floor, &generators);
            self.regions = self.floor.components_by_key(&voronoi).0;
            self.part_robot = (0..self.robots).collect();
        }
        self.dead = Some(stages.dead);
        self.owner = stages.territory;
        self.next = self.method.stages().iter().position(|&s| s == Stage::Territories).map_or(0, |i| i + 1);
        Ok(())
    }

    /// Runs the next stage and returns it, or `None` when every stage has run.
    pub fn run_next_stage(&mut self) -> Result<Option<Stage>, PartitionError> {
        let Some(&stage) = self.method.stages().get(self.next) else { return Ok(None) };
        self.next += 1;
        match stage {
            Stage::Dispersion => {
                let moving: Vec<usize> = (0..self.robots).filter(|&r| !self.dies_at(r, DeathStage::BeforeVoronoi)).collect();
                let starts: Vec<CellIndex> = moving.iter().map(|&r| self.start_cells[r]).collect();
                let dispersion = disperse(&self.floor, &starts, &self.params.dispersion)?;
                self.report.dispersion_steps = Some(dispersion.steps);
                for (&r, &cell) in moving.iter().zip(&dispersion.cells) {
                    self.robot_cells[r] = cell;
                }
            }
            Stage::Territories => {
                // Only the robots that reach step 2 are handed to KH, their ranks mapped back
                // after. A robot that failed in step 1 is no generator, and the simulated
                // dispersion does not treat it as an obstacle, so a survivor may have come to
                // rest on its cell, which KH would refuse as two robots on one cell.
                let generators: Vec<usize> = (0..self.robots).filter(|&r| !self.dies_at(r, DeathStage::BeforeVoronoi)).collect();
                let cells: Vec<CellIndex> = generators.iter().map(|&r| self.robot_cells[r]).collect();
                let deaths: Vec<Death> = self
                    .params
                    .deaths
                    .iter()
                    .filter_map(|d| generators.iter().position(|&g| g == d.robot).map(|robot| Death { robot, stage: d.stage }))
                    .collect();
                let outcome = kh(&self.floor, &cells, &deaths)?;
                let rank_label = |label: &u32| if *label == 0 { 0 } else { generators[*label as usize - 1] as u32 + 1 };
                let mut dead: Vec<usize> = (0..self.robots).filter(|&r| self.dies_at(r, DeathStage::BeforeVoronoi)).collect();
                dead.extend(outcome.dead.iter().map(|&g| generators[g]));
                dead.sort_unstable();
                self.dead = Some(dead);
                let mut walked_cells = vec![0; self.robots];
                for (&rank, &walked) in generators.iter().zip(&outcome.walked_cells) {
                    walked_cells[rank] = walked;
                }
                self.report.auctions = Some(outcome.auctions.len());
                self.report.walked_cells = Some(walked_cells);
                self.owner = outcome.territory.iter().map(rank_label).collect();
                if self.method == Method::Kh {
                    // KH's regions are the units it deals in: the pieces of each robot's
                    // Voronoi cell that walls cut apart (its reachable piece and each portion).
                    self.regions = self.floor.components_by_key(&outcome.voronoi).0;
                    self.part_robot = (0..self.robots).collect();
                }
            }
            Stage::Clearance | Stage::VoronoiGraph | Stage::CriticalLines | Stage::Regions => {
                let step = match stage {
                    Stage::Clearance => SegmentStage::Clearance,
                    Stage::VoronoiGraph => SegmentStage::VoronoiGraph,
                    Stage::CriticalLines => SegmentStage::CriticalLines,
                    _ => SegmentStage::Regions,
                };
                if step == SegmentStage::Clearance {
                    // Deaths happen in steps 1-4, so step 8 already knows how many robots will
                    // share the floor.
                    self.segmenter = Some(Segmenter::new(&self.floor, self.survivors().len(), &self.params.segment)?);
                }
                let segmenter = self.segmenter.as_mut().ok_or(PartitionError::StageOrder("segmentation before clearance"))?;
                segmenter.run(&self.floor, step)?;
                if let Some(segmentation) = segmenter.segmentation() {
                    self.report.simple_regions = Some(segmenter.simple_region_count());
                    self.report.regions = Some(segmentation.region_count());
                    self.report.critical_points = Some(segmentation.critical_points.len());
                    self.report.splits = Some(segmentation.splits);
                    self.regions = segmentation.labels.clone();
                    self.boundaries = segmentation.boundaries.clone();
                }
            }
            Stage::Topology => {
                let segmentation = self.segmenter.as_ref().and_then(Segmenter::segmentation);
                let segmentation = segmentation.ok_or(PartitionError::StageOrder("topology before regions"))?;
                self.graph = Some(TopologicalGraph::new(&segmentation.region_areas, &segmentation.boundaries)?);
            }
            Stage::Balancing => {
                let graph = self.graph.as_ref().ok_or(PartitionError::StageOrder("balancing before topology"))?;
                let partition = partition_ga(graph, self.survivors().len(), &self.params.ga, self.seed)?;
                self.report.generations = Some(partition.generations_run);
                self.report.graph_balancing_factor = Some(partition.balancing_factor);
                self.report.graph_vertices = Some(graph.vertex_count());
                self.report.graph_edges = Some(graph.edge_count());
                self.doors_cut = Some(partition.doors_cut);
                let part_of_region = partition.part_of;
                self.owner = self.regions.iter().map(|&r| if r == 0 { 0 } else { part_of_region[r as usize - 1] as u32 + 1 }).collect();
            }
            Stage::OptimumCheck => {
                let graph = self.graph.as_ref().ok_or(PartitionError::StageOrder("optimum check before topology"))?;
                let n = self.survivors().len();
                let optimum = tree_partition(graph, n).or_else(|| exact_partition(graph, n, EXACT_LIMIT));
                self.report.optimum_balancing_factor = optimum.map(|o| o.balancing_factor);
            }
            Stage::Assignment => {
                let survivors = self.survivors();
                let cells: Vec<CellIndex> = survivors.iter().map(|&r| self.robot_cells[r]).collect();
                self.part_robot = assign::assign_parts(&self.floor, &self.owner, &cells)?.into_iter().map(|i| survivors[i]).collect();
            }
            Stage::Darp => {
                let survivors = self.survivors();
                let cells: Vec<CellIndex> = survivors.iter().map(|&r| self.robot_cells[r]).collect();
                let outcome = darp(&self.floor, &cells, &self.params.darp)?;
                self.report.darp_iterations = Some(outcome.iterations);
                self.report.darp_converged = Some(outcome.converged);
                self.owner = outcome.part_of_cell;
                self.part_robot = survivors;
            }
        }
        Ok(Some(stage))
    }

    /// The outcome, once every stage has run: parts renumbered 1..=n in row-major order of
    /// their first cell, with their robots, regions and areas.
    pub fn finish(self) -> Result<PartitionOutcome, PartitionError> {
        if self.next < self.method.stages().len() {
            return Err(PartitionError::StageOrder("finish before the last stage"));
        }
        // `owner` numbers parts by the method's own index + 1 (a robot for kh and darp, a GA part
        // for mbcp); `part_robot` maps that index to a robot.
        let mut renumber = vec![0u32; self.owner.iter().copied().max().unwrap_or(0) as usize + 1];
        let mut next = 0u32;
        for &o in &self.owner {
            if o > 0 && renumber[o as usize] == 0 {
                next += 1;
                renumber[o as usize] = next;
            }
        }
        let parts: Vec<u32> = self.owner.iter().map(|&o| renumber[o as usize]).collect();
        let count = next as usize;
        let mut part_cells = vec![0usize; count];
        let mut part_robot = vec![0usize; count];
        for (old, &new) in renumber.iter().enumerate().skip(1) {
            if new > 0 {
                part_robot[new as usize - 1] = self.part_robot.get(old - 1).copied().unwrap_or(old - 1);
            }
        }
        // DARP deals in no regions of its own: its regions are its parts, with their numbering.
        let regions = if self.method == Method::Darp { parts.clone() } else { self.regions };
        let region_count = regions.iter().copied().max().unwrap_or(0) as usize;
        let mut region_cells = vec![0usize; region_count];
        let mut part_regions = vec![Vec::new(); count];
        for (i, &p) in parts.iter().enumerate() {
            if p > 0 {
                part_cells[p as usize - 1] += 1;
                let r = regions[i];
                if r > 0 {
                    region_cells[r as usize - 1] += 1;
                    part_regions[p as usize - 1].push(r);
                }
            }
        }
        for list in &mut part_regions {
            list.sort_unstable();
            list.dedup();
        }

        Ok(PartitionOutcome {
            method: self.method,
            parts,
            regions,
            part_cells,
            part_robot,
            part_regions,
            region_cells,
            boundaries: self.boundaries,
            doors_cut: self.doors_cut,
            start_cells: self.start_cells,
            robot_cells: self.robot_cells,
            unreachable_cells: self.unreachable_cells,
            report: self.report,
        })
    }
}

/// `n` distinct free cells drawn uniformly from the seed (KH's and DARP's random placements).
fn random_cells(floor: &Floor, n: usize, seed: u64) -> Vec<CellIndex> {
    let mut free: Vec<CellIndex> = (0..floor.len()).filter(|&i| floor.is_free(i)).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // A partial Fisher-Yates shuffle: the first `n` entries become a uniform draw without
    // replacement (the caller has checked that `n` does not exceed the free cells).
    for i in 0..n.min(free.len()) {
        let j = rng.random_range(i..free.len());
        free.swap(i, j);
    }
    free.truncate(n);
    free
}
