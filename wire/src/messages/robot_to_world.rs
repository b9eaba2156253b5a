//! Robot node to its body in the world.

use coord::coverage::Rank;
use coord::grid::Cell;
use serde::{Deserialize, Serialize};

/// A body command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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
}
