//! CAC's central planner, Algorithm 4.1 (*CAC_Planner*).

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::coverage::cac::assignment::assign;
use crate::coverage::cac::kmeans::{kmeans, CentreRule, Geodesic, KMeansConfig};
use crate::coverage::cac::{MapDelta, Message, Params};
use crate::coverage::map::{CellState, CoverageMap};
use crate::coverage::node::{CoverageEvent, CoverageMessage, CoverageNode, NodeEvent, NodeOutput, Peer, PlannerSetup};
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

/// Where the planner is in Algorithm 4.1.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Stage {
    /// Waiting for map reports until `deadline`: the robots' first sensing at start-up, or their
    /// maps after endActivation (line 18).
    Gathering { waiting: BTreeSet<Rank>, deadline: Millis },
    /// Waiting for completion messages (line 16).
    Covering { waiting: BTreeSet<Rank> },
    /// No live robot to plan for: the next message from one plans.
    Idle,
    /// No frontier was left (line 20). A report with new frontiers starts a new cycle.
    Terminated,
}

/// CAC's central planner.
#[derive(Debug)]
pub struct Planner {
    team: Vec<Rank>,
    size: GridSize,
    params: Params,
    rng: ChaCha8Rng,
    /// The global map.
    map: CoverageMap,
    robots: BTreeMap<Rank, RobotView>,
    /// The current activation cycle (0 before the first allocation).
    activation: u64,
    stage: Stage,
    outputs: VecDeque<NodeOutput>,
}

impl Planner {
    /// The planner at start-up.
    pub fn new(setup: &PlannerSetup) -> Self {
        let robots = setup.team.iter().map(|r| (*r, RobotView { at: None, alive: true, last_heard: Millis(0) })).collect();
        Self {
            team: setup.team.clone(),
            size: setup.size,
            params: setup.params.cac.clone(),
            rng: ChaCha8Rng::seed_from_u64(setup.seed),
            map: CoverageMap::new(setup.size),
            robots,
            activation: 0,
            stage: Stage::Idle,
            outputs: VecDeque::new(),
        }
    }

    /// The global map.
    pub fn map(&self) -> &CoverageMap {
        &self.map
    }

    /// The current activation cycle.
    pub fn activation(&self) -> u64 {
        self.activation
    }

    fn send(&mut self, to: Rank, message: Message) {
        self.outputs.push_back(NodeOutput::Send { to: Peer::Robot(to), message: CoverageMessage::Cac(message) });
    }

    fn event(&mut self, event: CoverageEvent) {
        self.outputs.push_back(NodeOutput::Event(NodeEvent::Coverage(event)));
    }

    fn live(&self) -> Vec<(Rank, Cell)> {
        self.robots.iter().filter(|(_, v)| v.alive).filter_map(|(r, v)| Some((*r, v.at?))).collect()
    }

    fn presume_dead(&mut self, rank: Rank) {
        if let Some(view) = self.robots.get_mut(&rank) {
            if view.alive {
                view.alive = false;
                self.event(CoverageEvent::Note { what: format!("robot {rank} presumed dead") });
            }
        }
    }

    /// Frontier cells a live robot can reach over the cells a path may use (line 2).
    fn reachable_frontiers(&self, from: &[Cell]) -> Vec<Cell> {
        let size = self.size;
        let cells = self.params.path_cells();
        let passable = |c: Cell| cells.admits(self.map.state(c));
        let mut seen = vec![false; size.cell_count()];
        let mut stack: Vec<Cell> = Vec::new();
        for c in from {
            if size.contains(*c) && !seen[size.index(*c)] {
                seen[size.index(*c)] = true;
                stack.push(*c);
            }
        }
        let mut frontiers = Vec::new();
        while let Some(cell) = stack.pop() {
            if self.map.state(cell) == CellState::Frontier {
                frontiers.push(cell);
            }
            for next in size.steps(cell, &passable) {
                let idx = size.index(next);
                if !seen[idx] {
                    seen[idx] = true;
                    stack.push(next);
                }
            }
        }
        frontiers.sort();
        frontiers
    }

    /// Lines 2-15 (and 19-20 when no frontier is left).
    fn plan(&mut self, now: Millis) {
        let _ = now;
        let live = self.live();
        if live.is_empty() {
            self.stage = Stage::Idle;
            return;
        }
        let positions: Vec<Cell> = live.iter().map(|(_, c)| *c).collect();
        let frontiers = self.reachable_frontiers(&positions);
        if frontiers.is_empty() {
            if self.stage != Stage::Terminated {
                for (rank, _) in &live {
                    self.send(*rank, Message::Terminate);
                }
                self.event(CoverageEvent::Note { what: "no frontier left: termination".into() });
            }
            self.stage = Stage::Terminated;
            return;
        }
        // Lines 3-8: k is the number of robots, or of frontier cells when fewer.
        let k = live.len().min(frontiers.len());
        let metric = Geodesic::new(&self.map, self.params.path_cells());
        let centre = match self.params.centre {
            super::Centre::MeanNearest => CentreRule::MeanNearest,
            super::Centre::GeodesicMedoid => CentreRule::Medoid,
        };
        let config = KMeansConfig { restarts: self.params.kmeans_restarts, iterations: self.params.kmeans_iterations, centre };
        let Some(clustering) = kmeans(&frontiers, k, &metric, config, &mut self.rng) else {
            self.stage = Stage::Idle;
            return;
        };
        // Lines 9-13: eq. 4.10's costs, path length from each centroid to each robot, padded
        // with zero rows inside `assign` when there are fewer clusters than robots.
        let costs: Vec<Vec<Option<u64>>> =
            clustering.centroids.iter().map(|c| metric.distances(*c, &positions).into_iter().map(|d| d.map(u64::from)).collect()).collect();
        let cluster_of = assign(&costs, live.len());
        // Lines 14-15.
        self.activation += 1;
        let cells = self.map.cells().to_vec();
        for ((rank, _), cluster) in live.iter().zip(&cluster_of) {
            let allotted = cluster.map(|c| clustering.members(c)).unwrap_or_default();
            self.send(*rank, Message::Allocation { activation: self.activation, allotted, map: cells.clone() });
        }
        self.event(CoverageEvent::PlanComputed { clusters: clustering.len(), robots: live.len() });
        self.stage = Stage::Covering { waiting: live.iter().map(|(r, _)| *r).collect() };
    }

    /// Line 17.
    fn end_activation(&mut self, now: Millis) {
        let alive: BTreeSet<Rank> = self.robots.iter().filter(|(_, v)| v.alive).map(|(r, _)| *r).collect();
        for rank in &alive {
            self.send(*rank, Message::EndActivation { activation: self.activation });
        }
        if alive.is_empty() {
            self.plan(now);
        } else {
            self.stage = Stage::Gathering { waiting: alive, deadline: now.plus(self.params.map_timeout_ms) };
        }
    }

    fn handle_report(&mut self, now: Millis, rank: Rank, activation: u64, at: Cell, map: &MapDelta) {
        map.merge_into(&mut self.map);
        if let Some(view) = self.robots.get_mut(&rank) {
            if self.size.contains(at) {
                view.at = Some(at);
            }
        }
        match &mut self.stage {
            Stage::Gathering { waiting, .. } => {
                if activation == self.activation {
                    waiting.remove(&rank);
                }
                if waiting.is_empty() {
                    self.plan(now);
                }
            }
            Stage::Idle => self.plan(now),
            Stage::Terminated => {
                let positions: Vec<Cell> = self.live().iter().map(|(_, c)| *c).collect();
                if !self.reachable_frontiers(&positions).is_empty() {
                    self.plan(now);
                }
            }
            Stage::Covering { .. } => {}
        }
    }

    fn handle_completion(&mut self, now: Millis, rank: Rank, activation: u64, at: Cell) {
        if let Some(view) = self.robots.get_mut(&rank) {
            if self.size.contains(at) {
                view.at = Some(at);
            }
        }
        if let Stage::Covering { waiting } = &mut self.stage {
            if activation == self.activation {
                waiting.remove(&rank);
            }
            if waiting.is_empty() {
                self.end_activation(now);
            }
        }
    }
}

impl CoverageNode for Planner {
    fn handle_start(&mut self, now: Millis) {
        self.stage = Stage::Gathering { waiting: self.team.iter().copied().collect(), deadline: now.plus(self.params.map_timeout_ms) };
    }

    /// A planner has no body.
    fn handle_body_report(&mut self, _now: Millis, _reading: SenseReading) {}

    fn handle_message(&mut self, now: Millis, from: Peer, message: CoverageMessage) {
        let (Peer::Robot(rank), CoverageMessage::Cac(message)) = (from, message) else { return };
        let Some(view) = self.robots.get_mut(&rank) else { return };
        view.last_heard = now;
        if !view.alive {
            view.alive = true;
            self.event(CoverageEvent::Note { what: format!("robot {rank} heard again") });
        }
        match message {
            Message::MapReport { activation, at, map } => self.handle_report(now, rank, activation, at, &map),
            Message::Completion { activation, at } => self.handle_completion(now, rank, activation, at),
            Message::Working { .. } => {}
            // Planner-to-robot messages sent to the planner are ignored.
            Message::Allocation { .. } | Message::EndActivation { .. } | Message::Terminate => {}
        }
        // Idle, the planner took every robot for dead; whoever speaks again may have covered
        // and discovered much since its last map report (a robot whose allocation is late roams,
        // one that completed covers its bonus list), and is likely to stand where the global map
        // knows nothing. Planning on that map would see no reachable frontier and terminate the
        // mission (found by the fault search, docs/reliability.md): the maps are gathered first,
        // as after any activation (line 18). A map report has merged its map already.
        if self.stage == Stage::Idle {
            self.end_activation(now);
        }
    }

    fn handle_timeout(&mut self, now: Millis) {
        match &self.stage {
            Stage::Gathering { waiting, deadline } if *deadline <= now => {
                let missing: Vec<Rank> = waiting.iter().copied().collect();
                for rank in missing {
                    self.presume_dead(rank);
                }
                self.plan(now);
            }
            Stage::Covering { waiting } => {
                let timeout = self.params.robot_timeout_ms;
                let silent: Vec<Rank> =
                    waiting.iter().copied().filter(|r| self.robots.get(r).is_none_or(|v| v.last_heard.plus(timeout) <= now)).collect();
                if silent.is_empty() {
                    return;
                }
                for rank in &silent {
                    self.presume_dead(*rank);
                }
                if let Stage::Covering { waiting } = &mut self.stage {
                    for rank in &silent {
                        waiting.remove(rank);
                    }
                    if waiting.is_empty() {
                        self.end_activation(now);
                    }
                }
            }
            _ => {}
        }
    }

    fn poll_output(&mut self) -> Option<NodeOutput> {
        self.outputs.pop_front()
    }

    fn poll_timeout(&self) -> Option<Millis> {
        match &self.stage {
            Stage::Gathering { deadline, .. } => Some(*deadline),
            Stage::Covering { waiting } => {
                waiting.iter().filter_map(|r| self.robots.get(r)).map(|v| v.last_heard.plus(self.params.robot_timeout_ms)).min()
            }
            Stage::Idle | Stage::Terminated => None,
        }
    }

    fn is_finished(&self) -> bool {
        self.stage == Stage::Terminated
    }
}
