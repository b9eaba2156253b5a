//! The world-server to the orchestrator: readiness, steps and ground truth.

use coord::coverage::Rank;
use coord::grid::Cell;
use serde::{Deserialize, Serialize};

/// Ground-truth counters as the world reports them (see `world::GroundTruth`; `world_server::server::truth_report` converts it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TruthReport {
    /// Free cells reachable from the starts.
    pub free_cells: u64,
    /// Of those, visited.
    pub visited_cells: u64,
    /// Free cells not reachable from any start.
    pub cells_unreachable: u64,
    /// Completed steps.
    pub total_moves: u64,
    /// Steps into already-visited cells.
    pub redundant_moves: u64,
    /// The iteration of the last first visit, once coverage is complete.
    pub completed_at_round: Option<u64>,
}

/// A world report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// The world's inbox is open.
    Ready {
        /// Its process id.
        pid: u32,
    },
    /// A robot completed a step.
    Moved {
        /// The robot.
        rank: Rank,
        /// From.
        from: Cell,
        /// To.
        to: Cell,
        /// The iteration the step was decided in.
        round: u64,
        /// Whether the cell had been visited before.
        redundant: bool,
    },
    /// Every reachable free cell has been visited.
    CoverageComplete(TruthReport),
    /// The final ground truth, in answer to `Stop`.
    Final(TruthReport),
    /// The world refused a robot's command (a bug in a node, or a bad remote node).
    Refused {
        /// The robot.
        rank: Rank,
        /// Why.
        reason: String,
    },
    /// Formation: the bodies' true positions, after every change of the CSC and every quarter
    /// second.
    Poses {
        /// World seconds.
        time_s: f64,
        /// Whether every body is at rest.
        at_rest: bool,
        /// `(id, [x, y])` of every robot on the floor, by id.
        robots: Vec<(Rank, [f64; 2])>,
    },
    /// Formation: a robot fell silent for the failure timeout and its body left the floor.
    Removed {
        /// The robot.
        rank: Rank,
        /// World seconds.
        time_s: f64,
    },
}
