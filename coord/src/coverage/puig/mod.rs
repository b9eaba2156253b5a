//! Dispersion-based exploration of Puig et al. 2011, as the thesis restates it (4.3.3) and
//! adapts it to coverage (end of 4.3: every frontier stays a target until a robot visits it).
//!
//! The idea: spread the robots globally. The unknown cells of the map are clustered into as many
//! regions as there are robots by K-means on Euclidean distance from random seeds; robots and
//! regions are matched optimally; and each robot then picks frontiers with a cost that adds,
//! to the path length, penalties for frontiers away from its region, behind obstacles from it,
//! or already chosen by another robot.
//!
//! Restated (distances in cells):
//! - Robot to region (eqs. 4.6-4.8). A region cell c with a reachable frontier f beside it is
//!   *accessible*, at the shortest-path length p(r, f) from robot r (the least over such f,
//!   eq. 4.6). Any other region cell is *inaccessible*, at the straight-line distance g(r, c),
//!   plus ρ if a known obstacle lies on that line (eq. 4.7). The distance from r to the region is
//!   the least over its cells (eq. 4.8), and the optimal assignment minimises the sum of these
//!   ("linear programming" in the thesis; the Hungarian method here, [`assignment`]).
//! - Frontier choice (eq. 4.9, garbled in the thesis's typesetting). Robot r ranks frontier f by
//!   δ(r, f) + g(f, nc) + ρ1·[an obstacle lies between f and nc] + ρ2·[another robot has chosen
//!   f], where δ is the shortest path over known-free cells (also over unknown ones with
//!   [`Params::plan_through_unknown`]) and nc the cell of r's region nearest
//!   to f. A frontier inside the region has g = 0 and no ρ1: inside its region a robot takes the
//!   nearest frontier nobody else has chosen, which is what the thesis's "Burgard's algorithm
//!   within the region" amounts to with a one-cell sensor (the utility of a frontier falls when
//!   another robot targets it). Robots assigned an inaccessible region have precedence: when two
//!   robots pick the same frontier, the one without precedence picks again.
//!
//! [`assignment`]: crate::coverage::cac::assignment
//!
//! Choices where the thesis is silent, also in docs/algorithms.md:
//! - Who clusters: the thesis notes the method is centralised in effect; a planner node does the
//!   clustering and the assignment ([`Planner`]); robots choose their own frontiers ([`Robot`]).
//!   Every robot sends each sensing (with its current target) to the planner and to every other
//!   robot, so all maps are the same up to message delay.
//! - K-means is the shared medoid-like K-means of [`crate::coverage::cac::kmeans`] with the
//!   Euclidean metric and k-means++ seeding from the planner's seeded generator; centroids are
//!   unknown cells. The clusters are exactly the unknown cells nearest (Euclidean) to each
//!   centroid, so the planner sends only the centroids; a robot's *region* is the set of all
//!   cells, known or not, nearest to its centroid (ties: lower index). "A frontier in the region"
//!   is then simply a frontier inside that area.
//! - g(f, nc) uses the region cell found by a breadth-first sweep of the grid from the region
//!   (nearest in 8-connected steps), then the straight-line distance to it; "an obstacle
//!   between" is a known occupied cell on the Bresenham line, endpoints excluded. For eq. 4.7's
//!   inaccessible cells the planner checks the line for the nearest cells only (at most
//!   [`LINE_CHECKS`] of them) and otherwise charges ρ.
//! - When to re-cluster (the thesis names no criterion, and says both that Puig re-clusters
//!   repeatedly and that it does not re-plan): at start-up once every robot has sensed (or after
//!   [`Params::robot_timeout_ms`]), then every [`Params::recluster_period_ms`] if the map has
//!   changed, and at once when a robot is presumed dead.
//! - Robots keep a target until it is visited (by anyone), a new assignment arrives, or a robot
//!   with precedence announces the same target.
//! - Failures: the planner presumes dead a robot silent for [`Params::robot_timeout_ms`] (an
//!   active robot reports every step) and re-clusters without it; robots forget the targets of
//!   robots missing from an assignment. A robot that sees no reachable frontier stops and reports
//!   done, and resumes if a peer's sensing brings new frontiers.
//! - Penalty defaults (the thesis gives no values): ρ = 10, ρ1 = 5, ρ2 = 10 cells.

mod planner;
mod robot;

#[cfg(test)]
mod tests;

use serde::{Deserialize, Serialize};

use crate::coverage::map::{CellState, CoverageMap};
use crate::coverage::paths::PathCells;
use crate::coverage::{Rank, SenseReading};
use crate::grid::Cell;

pub use planner::Planner;
pub use robot::Robot;

/// How many of the nearest inaccessible cells of a region the planner checks for a clear line
/// of sight (eq. 4.7) before charging ρ.
pub const LINE_CHECKS: usize = 32;

/// Distances are kept in tenths of a cell, so straight-line distances stay integers.
const TENTHS: u64 = 10;

/// Messages of Puig's dispersion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Robot to every peer and the planner: what it sensed after a step, and its target.
    Sensed {
        /// The sensing.
        reading: SenseReading,
        /// The frontier the robot is heading for.
        target: Option<Cell>,
    },
    /// Robot to every peer and the planner: its target changed without a step.
    Target {
        /// The new target.
        target: Option<Cell>,
    },
    /// Planner to robots: a new clustering of the unknown region and who got which region.
    Regions {
        /// Counts clusterings from 1.
        epoch: u64,
        /// One centroid (an unknown cell) per region.
        centroids: Vec<Cell>,
        /// Every live robot's region.
        assignment: Vec<RegionAssignment>,
    },
}

/// One robot's share of a clustering.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RegionAssignment {
    /// The robot.
    pub rank: Rank,
    /// Its region, an index into the centroids; `None` when there are fewer regions than
    /// robots.
    pub region: Option<u16>,
    /// Whether the region was accessible to it (eq. 4.6); robots with inaccessible regions have
    /// precedence.
    pub accessible: bool,
}

/// Puig's parameters (4.3.3). Distances in cells; times in the host's milliseconds, suited to
/// the default 5 ms step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// ρ of eq. 4.7: added to the straight-line distance from a robot to an inaccessible region
    /// cell when a known obstacle lies on the line. Default 10.
    pub rho: u32,
    /// ρ1 of eq. 4.9: added when a known obstacle lies between a frontier and the nearest cell of
    /// the robot's region. Default 5.
    pub rho1: u32,
    /// ρ2 of eq. 4.9: added when another robot has chosen the frontier. Default 10.
    pub rho2: u32,
    /// K-means runs from fresh k-means++ initialisations per clustering (4.3.3 says only
    /// "random" seeds). Default 3.
    pub kmeans_restarts: u32,
    /// Update/assign rounds per K-means run at most. Default 10.
    pub kmeans_iterations: u32,
    /// The planner re-clusters this often while the map changes (not in the thesis). Default
    /// 250.
    pub recluster_period_ms: u64,
    /// The planner presumes a robot silent this long dead and re-clusters without it; also how
    /// long it waits for every robot's first sensing. Default 100.
    pub robot_timeout_ms: u64,
    /// Whether paths (eq. 4.6's path to a frontier, eq. 4.9's path length and the path walked)
    /// may cross unknown cells ([`PathCells::NotKnownBlocked`]). Default false: the thesis's
    /// Puig uses the "shortest real path" of the approaches before it, over known cells.
    pub plan_through_unknown: bool,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            rho: 10,
            rho1: 5,
            rho2: 10,
            kmeans_restarts: 3,
            kmeans_iterations: 10,
            recluster_period_ms: 250,
            robot_timeout_ms: 100,
            plan_through_unknown: false,
        }
    }
}

impl Params {
    /// Which cells a path may use (`plan_through_unknown`).
    pub fn path_cells(&self) -> PathCells {
        PathCells::through_unknown(self.plan_through_unknown)
    }
}

/// Straight-line distance between cell centres, in tenths of a cell (rounded down).
fn tenths(a: Cell, b: Cell) -> u64 {
    let squared = crate::coverage::cac::kmeans::squared_euclidean(a, b) * TENTHS * TENTHS;
    squared.isqrt()
}

/// Whether a known obstacle lies on the Bresenham line from `a` to `b`, endpoints excluded.
fn line_blocked(map: &CoverageMap, a: Cell, b: Cell) -> bool {
    let (from, to) = ((i32::from(a.row), i32::from(a.col)), (i32::from(b.row), i32::from(b.col)));
    crate::grid::bresenham(from, to)
        .filter(|&p| p != from && p != to)
        // Inside the grid: the line runs between two cells of it.
        .any(|(r, c)| map.state(Cell::new(r as u16, c as u16)) == CellState::Occupied)
}
