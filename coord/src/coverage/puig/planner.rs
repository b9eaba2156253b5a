//! Puig's planner: clusters the unknown region and assigns regions to robots (eqs. 4.6-4.8).

use std::collections::{BTreeMap, VecDeque};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::coverage::cac::assignment::assign;
use crate::coverage::cac::kmeans::{kmeans, squared_euclidean, CentreRule, Clustering, Euclidean, KMeansConfig};
use crate::coverage::map::{CellState, CoverageMap};
use crate::coverage::node::{CoverageEvent, CoverageMessage, CoverageNode, NodeEvent, NodeOutput, Peer, PlannerSetup};
use crate::coverage::paths::path_lengths;
use crate::coverage::puig::{line_blocked, tenths, Message, Params, RegionAssignment, LINE_CHECKS, TENTHS};
use crate::coverage::{Rank, SenseReading};
use crate::grid::{Cell, GridSize};
use crate::time::Millis;

/// What the planner knows of one robot.
#[derive(Debug, Clone, Copy)]
struct RobotView {
    at: Option<Cell>,
    /// Not presumed dead.
    alive: bool,
    last_heard: Millis,
}

/// Puig's planner.
#[derive(Debug)]
pub struct Planner {
    size: GridSize,
    params: Params,
    rng: ChaCha8Rng,
    map: CoverageMap,
    robots: BTreeMap<Rank, RobotView>,
    epoch: u64,
    /// Until the first clustering: when to stop waiting for every robot's first sensing.
    startup_deadline: Option<Millis>,
    /// The map changed since the last clustering.
    dirty: bool,
    next_recluster: Option<Millis>,
    outputs: VecDeque<NodeOutput>,
}

impl Planner {
    /// The planner at start-up.
    pub fn new(setup: &PlannerSetup) -> Self {
        Self {
            size: setup.size,
            params: setup.params.puig.clone(),
            rng: ChaCha8Rng::seed_from_u64(setup.seed),
            map: CoverageMap::new(setup.size),
            robots: setup.team.iter().map(|r| (*r, RobotView { at: None, alive: true, last_heard: Millis(0) })).collect(),
            epoch: 0,
            startup_deadline: None,
            dirty: false,
            next_recluster: None,
            outputs: VecDeque::new(),
        }
    }

    /// The planner's map, merged from every robot's sensing.
    pub fn map(&self) -> &CoverageMap {
        &self.map
    }

    /// How many clusterings it has made.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    fn event(&mut self, event: CoverageEvent) {
        self.outputs.push_back(NodeOutput::Event(NodeEvent::Coverage(event)));
    }

    /// Eqs. 4.6-4.8: the distance from a robot at `at` to each region, in tenths of a cell, and
    /// whether its least value came from an accessible cell.
    fn region_distances(&self, at: Cell, clustering: &Clustering) -> Vec<(Option<u64>, bool)> {
        let size = self.size;
        let k = clustering.len();
        let mut label = vec![usize::MAX; size.cell_count()];
        for (p, l) in clustering.points.iter().zip(&clustering.labels) {
            label[size.index(*p)] = *l;
        }
        // Eq. 4.6: region cells beside a reachable frontier, at the path length to it.
        let lengths = path_lengths(&self.map, at, self.params.path_cells(), |_| false);
        let mut accessible: Vec<Option<u64>> = vec![None; k];
        let mut has_access = vec![false; size.cell_count()];
        for (idx, state) in self.map.cells().iter().enumerate() {
            if *state != CellState::Frontier || lengths[idx] == u32::MAX {
                continue;
            }
            let f = size.cell_at(idx);
            for c in size.neighbours(f) {
                let l = label[size.index(c)];
                if l < k {
                    has_access[size.index(c)] = true;
                    let d = u64::from(lengths[idx]) * TENTHS;
                    accessible[l] = Some(accessible[l].map_or(d, |a| a.min(d)));
                }
            }
        }
        // Eq. 4.7: other region cells at the straight-line distance, plus ρ behind an obstacle.
        let rho = u64::from(self.params.rho) * TENTHS;
        let mut by_region: Vec<Vec<(u64, Cell)>> = vec![Vec::new(); k];
        for (p, l) in clustering.points.iter().zip(&clustering.labels) {
            if !has_access[size.index(*p)] {
                by_region[*l].push((squared_euclidean(at, *p), *p));
            }
        }
        by_region
            .into_iter()
            .zip(accessible)
            .map(|(mut cells, acc)| {
                cells.sort();
                let mut inaccessible: Option<u64> = None;
                if let Some((_, nearest)) = cells.first() {
                    let floor = tenths(at, *nearest);
                    let mut best = floor + rho;
                    for (_, c) in cells.iter().take(LINE_CHECKS) {
                        let g = tenths(at, *c);
                        if g >= best {
                            break;
                        }
                        if !line_blocked(&self.map, at, *c) {
                            best = g;
                            break;
                        }
                    }
                    inaccessible = Some(best);
                }
                // Eq. 4.8: the least over both kinds of cell.
                match (acc, inaccessible) {
                    (Some(a), Some(i)) if i < a => (Some(i), false),
                    (Some(a), _) => (Some(a), true),
                    (None, i) => (i, false),
                }
            })
            .collect()
    }

    /// K-means over the unknown cells, eq. 4.8's costs, the Hungarian assignment, and the news
    /// to every live robot.
    fn recluster(&mut self, now: Millis) {
        self.startup_deadline = None;
        self.dirty = false;
        self.next_recluster = Some(now.plus(self.params.recluster_period_ms.max(1)));
        let live: Vec<(Rank, Cell)> = self.robots.iter().filter(|(_, v)| v.alive).filter_map(|(r, v)| Some((*r, v.at?))).collect();
        if live.is_empty() {
            return;
        }
        let unknown: Vec<Cell> =
            self.map.cells().iter().enumerate().filter(|(_, s)| **s == CellState::Unknown).map(|(i, _)| self.size.cell_at(i)).collect();
        let config = KMeansConfig {
            restarts: self.params.kmeans_restarts,
            iterations: self.params.kmeans_iterations,
            centre: CentreRule::MeanNearest,
        };
        let clustering = kmeans(&unknown, live.len(), &Euclidean, config, &mut self.rng);
        let (centroids, assignment) = match &clustering {
            Some(clustering) => {
                let per_robot: Vec<Vec<(Option<u64>, bool)>> = live.iter().map(|(_, at)| self.region_distances(*at, clustering)).collect();
                let costs: Vec<Vec<Option<u64>>> = (0..clustering.len()).map(|j| per_robot.iter().map(|d| d[j].0).collect()).collect();
                let region_of = assign(&costs, live.len());
                let assignment = live
                    .iter()
                    .zip(&region_of)
                    .enumerate()
                    .map(|(i, ((rank, _), region))| RegionAssignment {
                        rank: *rank,
                        region: region.and_then(|j| u16::try_from(j).ok()),
                        accessible: region.is_none_or(|j| per_robot[i][j].1),
                    })
                    .collect();
                (clustering.centroids.clone(), assignment)
            }
            None => (Vec::new(), live.iter().map(|(rank, _)| RegionAssignment { rank: *rank, region: None, accessible: true }).collect()),
        };
        self.epoch += 1;
        let message = Message::Regions { epoch: self.epoch, centroids: centroids.clone(), assignment };
        for (rank, _) in &live {
            self.outputs.push_back(NodeOutput::Send { to: Peer::Robot(*rank), message: CoverageMessage::Puig(message.clone()) });
        }
        self.event(CoverageEvent::PlanComputed { clusters: centroids.len(), robots: live.len() });
    }

    fn liveness_deadline(&self) -> Option<Millis> {
        self.robots.values().filter(|v| v.alive).map(|v| v.last_heard.plus(self.params.robot_timeout_ms)).min()
    }
}

impl CoverageNode for Planner {
    fn handle_start(&mut self, now: Millis) {
        self.startup_deadline = Some(now.plus(self.params.robot_timeout_ms));
        for view in self.robots.values_mut() {
            view.last_heard = now;
        }
    }

    /// A planner has no body.
    fn handle_body_report(&mut self, _now: Millis, _reading: SenseReading) {}

    fn handle_message(&mut self, now: Millis, from: Peer, message: CoverageMessage) {
        let (Peer::Robot(rank), CoverageMessage::Puig(message)) = (from, message) else { return };
        let Some(view) = self.robots.get_mut(&rank) else { return };
        view.last_heard = now;
        if !view.alive {
            view.alive = true;
            self.dirty = true;
        }
        if let Message::Sensed { reading, .. } = message {
            if !self.size.contains(reading.at) {
                return;
            }
            view.at = Some(reading.at);
            self.map.integrate_sensing(&reading);
            self.dirty = true;
            if self.next_recluster.is_none() && self.startup_deadline.is_none() {
                self.next_recluster = Some(now.plus(self.params.recluster_period_ms.max(1)));
            }
        }
        if self.startup_deadline.is_some() && self.robots.values().all(|v| v.at.is_some()) {
            self.recluster(now);
        }
    }

    fn handle_timeout(&mut self, now: Millis) {
        let timeout = self.params.robot_timeout_ms;
        let silent: Vec<Rank> = self.robots.iter().filter(|(_, v)| v.alive && v.last_heard.plus(timeout) <= now).map(|(r, _)| *r).collect();
        for rank in &silent {
            if let Some(view) = self.robots.get_mut(rank) {
                view.alive = false;
            }
            self.event(CoverageEvent::Note { what: format!("robot {rank} presumed dead") });
        }
        let startup_over = self.startup_deadline.is_some_and(|t| t <= now);
        let period_over = self.next_recluster.is_some_and(|t| t <= now);
        if startup_over || (!silent.is_empty() && self.startup_deadline.is_none()) || (period_over && self.dirty) {
            self.recluster(now);
        } else if period_over {
            // Nothing changed: wait for news before clustering again.
            self.next_recluster = None;
        }
    }

    fn poll_output(&mut self) -> Option<NodeOutput> {
        self.outputs.pop_front()
    }

    fn poll_timeout(&self) -> Option<Millis> {
        [self.startup_deadline, self.next_recluster, self.liveness_deadline()].into_iter().flatten().min()
    }

    fn is_finished(&self) -> bool {
        self.robots.values().any(|v| v.at.is_some()) && !self.map.has_reachable_frontiers()
    }
}
