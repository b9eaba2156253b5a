//! Robot node to its body in the world.

use coord::coverage::Rank;
use coord::grid::Cell;
use serde::{Deserialize, Serialize};

/// A body command.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Sense where the body stands.
    Sense {
        /// The robot.
        rank: Rank,
    },
    /// Step to a neighbouring cell, then sense.
    MoveTo {
        /// The robot.
        rank: Rank,
        /// The neighbouring cell.
        cell: Cell,
        /// The iteration in which the step was decided.
        round: u64,
    },
    /// Formation: drive the body to `[x, y]`, in the world's frame (metres). The node converts
    /// from its own local frame; the world answers `Arrived` when the body stops there.
    GoTo {
        /// The robot.
        rank: Rank,
        /// The goal.
        goal: [f64; 2],
    },
    /// Formation, a real robot's body (an e-puck driven from its node): the robot has stopped at
    /// `pose` (`[x, y, heading]`, world frame, metres and radians, from its own odometry) after
    /// the goal of its last move. The world puts the body there, without physics, and answers
    /// `Arrived`, so the world's CSC, the camera and the metrics see the robot where it is.
    Placed {
        /// The robot.
        rank: Rank,
        /// Where it stopped.
        pose: [f64; 3],
    },
    /// Formation: this robot's process is alive (see `formation_peers::Message::Heartbeat`).
    Heartbeat {
        /// The robot.
        rank: Rank,
    },
}
