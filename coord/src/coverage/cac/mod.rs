//! CAC: Cluster, Allocate, Cover (thesis chapter 4, sections 4.5-4.8; Algorithms 4.1 and 4.2).
//!
//! A central planner ([`Planner`], Algorithm 4.1 *CAC_Planner*) keeps the global map. In each
//! *activation cycle* it takes the known frontier cells (4.5: free, sensed, not yet visited),
//! groups them into k *frontier clusters* by geodesic K-means (4.6; [`kmeans`]), with k the
//! number of robots, or the number of frontier cells once fewer remain, and gives each robot one
//! cluster by the Hungarian method (4.7, 4.8.1; [`assignment`]) on the cost "shortest path from
//! the cluster's centroid to the robot" (eq. 4.10), zero rows padding the matrix when there are
//! fewer clusters than robots. It sends every robot its cluster and the global map, waits for
//! every robot's completion message, broadcasts *endActivation*, merges the maps the robots
//! send back, and starts the next cycle; when no frontier is left it sends *termination*.
//!
//! A robot ([`Robot`], Algorithm 4.2 *CAC_Robot*) covers its allotted list greedily, nearest
//! cell first, while collecting the frontiers it discovers: those next to a cell of its cluster
//! go on the *extended list* (covered in the same loop, so the robot sweeps along the cluster's
//! edge instead of backtracking through explored ground; an allotted cell wins a tie), the
//! others on the *bonus list*. Once both lists are covered it reports completion and, until
//! endActivation, works on its bonus list (adding what it discovers meanwhile) or, with that
//! empty, heads for the nearest frontier it knows. On endActivation it sends its map and waits
//! for the next allocation. Robots never talk to each other: a robot's map is the last global
//! map plus its own sensing.
//!
//! Choices where the thesis is silent or would not terminate, also in docs/algorithms.md:
//! - "Nearest" is the shortest path over known-free cells (over unknown cells too with
//!   [`Params::plan_through_unknown`], as eq. 4.10 allows, for the planner's metric as well);
//!   ties go to the smallest cell in row-major order (4.8.3 allows row- or column-major). A listed cell no path reaches is
//!   skipped, or the loop of lines 7-26 would never end.
//! - The planner's frontier list holds only frontiers reachable from a live robot.
//! - Allocation and global map (Algorithm 4.1 lines 14-15) travel in one message, so a robot
//!   never starts on an allocation against an older map. The robot merges its own map into the
//!   global one (a cell only ever gains information), so nothing it sensed is lost.
//! - A robot sends only the cells that changed since the last global map it adopted (or its
//!   whole map when that is shorter); the planner merges them the same monotone way. Each robot's first sensing is sent the same way,
//!   as the map report of activation 0, so the first cycle has frontiers to cluster.
//! - Failures (CAC "is not robust to failure of robots", 7.1): a robot covering its allotted
//!   list sends a heartbeat every [`Params::heartbeat_ms`]; the planner presumes a robot dead
//!   when it has been silent for [`Params::robot_timeout_ms`] while a completion is awaited, or
//!   has not sent its map [`Params::map_timeout_ms`] after endActivation, and plans without it.
//!   Any later message from it brings it back at the next cycle. A robot whose allocation is
//!   [`Params::planner_timeout_ms`] late roams to the nearest frontier of its own map (lines
//!   39-45) instead of standing still, and stops, reporting done, when its map has none.
//! - Termination is not final: a map report that brings new reachable frontiers to a planner
//!   that has terminated starts a new cycle, and a robot adopts any newer allocation.

pub mod assignment;
pub mod kmeans;
mod planner;
mod robot;

#[cfg(test)]
mod tests;

use serde::{Deserialize, Serialize};

use crate::coverage::map::{CellState, CellUpdate, CoverageMap};
use crate::coverage::paths::PathCells;
use crate::grid::Cell;

pub use planner::Planner;
pub use robot::Robot;

/// Messages between CAC's planner and robots (thesis 4.9.1 lists them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Planner to robot: the cells of its frontier cluster and the latest global map (Algorithm
    /// 4.1 lines 14-15). `allotted` is empty for a robot that got a padding row.
    Allocation {
        /// The activation cycle, counted from 1.
        activation: u64,
        /// The allotted frontier cluster.
        allotted: Vec<Cell>,
        /// The global map, row-major.
        map: Vec<CellState>,
    },
    /// Planner to robots: stop and send your maps (line 17).
    EndActivation {
        /// The cycle that ends.
        activation: u64,
    },
    /// Planner to robots: no frontier is left (line 20).
    Terminate,
    /// Robot to planner: the allotted and extended lists are covered (Algorithm 4.2 line 27).
    Completion {
        /// The cycle whose allocation is done.
        activation: u64,
        /// Where the robot stands.
        at: Cell,
    },
    /// Robot to planner: its map (line 48), or what changed in it since the last global map it
    /// adopted; also its first sensing, with activation 0.
    MapReport {
        /// The cycle whose endActivation this answers (0: start-up).
        activation: u64,
        /// Where the robot stands.
        at: Cell,
        /// The map or its changes.
        map: MapDelta,
    },
    /// Robot to planner: still covering its allotted list (not in the thesis; lets the planner
    /// tell a slow robot from a dead one while it waits at Algorithm 4.1 line 16).
    Working {
        /// The cycle being worked on.
        activation: u64,
    },
}

/// A robot's map as sent to the planner: the changed cells, or the whole map when that is
/// shorter on the wire (a changed cell takes up to eight bytes, a cell of a whole map one or
/// two), so a report never outgrows a frame sized for one full map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum MapDelta {
    /// The cells that changed.
    Changes(Vec<CellUpdate>),
    /// Every cell, row-major.
    Whole(Vec<CellState>),
}

impl MapDelta {
    /// How `map` differs from `baseline`, in the shorter form.
    pub fn between(map: &CoverageMap, baseline: &CoverageMap) -> Self {
        let changes = map.diff_since(baseline);
        if changes.len() * 4 > map.cells().len() {
            MapDelta::Whole(map.cells().to_vec())
        } else {
            MapDelta::Changes(changes)
        }
    }

    /// Merges the news into `map`, cell by cell, keeping what knows more. A whole map of the
    /// wrong size is ignored.
    fn merge_into(&self, map: &mut CoverageMap) {
        match self {
            MapDelta::Changes(updates) => {
                for update in updates {
                    merge_cell(map, update.cell, update.state);
                }
            }
            MapDelta::Whole(cells) => {
                if let Some(other) = CoverageMap::from_cells(map.size(), cells.clone()) {
                    merge_map(map, &other);
                }
            }
        }
    }
}

/// CAC's parameters the thesis leaves open (4.6-4.8). Times are in the host's milliseconds and
/// suit the default 5 ms step; scale them with the step time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Geodesic K-means runs from fresh k-means++ initialisations per clustering; the run with
    /// the least sum of squared distances is kept (4.6). Default 3.
    pub kmeans_restarts: u32,
    /// Update/assign rounds per K-means run at most (4.6). Default 10.
    pub kmeans_iterations: u32,
    /// A robot covering its allotted list tells the planner it is alive this often (not in the
    /// thesis, see 4.8.2). Default 50.
    pub heartbeat_ms: u64,
    /// While it waits for completions (Algorithm 4.1 line 16), the planner presumes a robot that
    /// has been silent this long dead. Default 250.
    pub robot_timeout_ms: u64,
    /// The planner waits this long for the robots' maps after endActivation (Algorithm 4.1 line
    /// 18) and for their first sensing at start-up, then plans without the missing ones.
    /// Default 100.
    pub map_timeout_ms: u64,
    /// A robot that has sent its map waits this long for the next allocation (Algorithm 4.2
    /// line 4) before roaming to the nearest frontier of its own map. Default 300.
    pub planner_timeout_ms: u64,
    /// Where K-means moves a cluster's centroid in its update step (4.6 does not say).
    /// Default [`Centre::MeanNearest`].
    pub centre: Centre,
    /// What a cycle's barrier, map reports and allocation cost in time. Default
    /// [`PlannerLatency::Host`].
    pub planner_latency: PlannerLatency,
    /// Whether paths may cross unknown cells, as eq. 4.10 allows ("considering the locations of
    /// the known obstacles"): the planner's reachable frontiers, K-means distances and eq.
    /// 4.10's cost, and a robot's nearest cells and the path it walks
    /// ([`PathCells::NotKnownBlocked`]). Default false: known-free cells only.
    pub plan_through_unknown: bool,
}

/// What the messages between CAC's planner and its robots cost (`[params.cac]
/// planner_latency`): the thesis's simulations (4.9.2) count iterations as a synchronous
/// simulator would, where the planner's work between two steps takes no step at all.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlannerLatency {
    /// Every message takes what the host's messages take (on the simulated host
    /// `message_latency_ms`, live whatever the network takes).
    #[default]
    Host,
    /// Completion, endActivation, map reports and allocations arrive at the instant they are
    /// sent, so the next cycle starts as soon as the last robot's step has ended. The robots'
    /// own work is unchanged: a robot still finishes the step it is in before it sends its map.
    /// Simulated host only.
    Zero,
}

impl Params {
    /// Which cells a path may use (`plan_through_unknown`).
    pub fn path_cells(&self) -> PathCells {
        PathCells::through_unknown(self.plan_through_unknown)
    }

    /// The one-way delay of messages between the planner and its robots, when the switch fixes
    /// it: `Some(0)` with [`PlannerLatency::Zero`], else `None` (the host's own latency).
    pub fn central_latency_ms(&self) -> Option<u64> {
        match self.planner_latency {
            PlannerLatency::Host => None,
            PlannerLatency::Zero => Some(0),
        }
    }
}

/// The stages of a robot's activation cycle (Algorithm 4.2) that it reports as
/// [`crate::coverage::node::CoverageEvent::Cycle`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CycleStage {
    /// Line 27: the allotted and extended lists are covered; completion sent.
    Completed,
    /// Line 34 or 42: endActivation heard (the map goes out once the step in progress ends).
    EndHeard,
    /// Line 48: map sent (activation 0: the first sensing).
    MapSent,
    /// Lines 1-4: an allocation adopted; `activation` is the new cycle.
    Allocated,
}

/// Where CAC's K-means puts a cluster's centroid (`[params.cac] centre`); eq. 4.10's cost is
/// measured from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Centre {
    /// The member nearest (Euclidean) to the cluster's mean.
    #[default]
    MeanNearest,
    /// The geodesic medoid: the member whose squared path lengths to the other members add up
    /// least.
    GeodesicMedoid,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            kmeans_restarts: 3,
            kmeans_iterations: 10,
            heartbeat_ms: 50,
            robot_timeout_ms: 250,
            map_timeout_ms: 100,
            planner_timeout_ms: 300,
            centre: Centre::MeanNearest,
            planner_latency: PlannerLatency::Host,
            plan_through_unknown: false,
        }
    }
}

/// How much a cell state knows: merging keeps the state that knows more, so a map only ever
/// gains information (a visited cell never turns back into a frontier).
fn knowledge(state: CellState) -> u8 {
    match state {
        CellState::Unknown => 0,
        CellState::Frontier | CellState::Flagged(_) => 1,
        CellState::Visited | CellState::Occupied => 2,
    }
}

/// Merges one cell's news into `map`, keeping whichever state knows more.
fn merge_cell(map: &mut CoverageMap, cell: Cell, state: CellState) {
    if knowledge(state) > knowledge(map.state(cell)) {
        map.set(cell, state);
    }
}

/// Merges `other` into `map` cell by cell; both have the same size.
fn merge_map(map: &mut CoverageMap, other: &CoverageMap) {
    let size = map.size();
    for (idx, state) in other.cells().iter().enumerate() {
        merge_cell(map, size.cell_at(idx), *state);
    }
}
