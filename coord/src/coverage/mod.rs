//! Online terrain coverage on a grid (thesis chapters 4 and 5).
//!
//! Shared vocabulary for every coverage algorithm: robot ranks, what a body reports after it
//! senses (thesis 5.4: obstacles within one cell), what a node asks its body to do, and the local
//! occupancy map each robot keeps (thesis 5.6.4).

pub mod bsa;
pub mod burgard;
pub mod cac;
pub mod fast;
pub mod map;
pub mod node;
pub mod paths;
pub mod puig;
#[cfg(test)]
pub(crate) mod testing;
pub mod yamauchi;

use serde::{Deserialize, Serialize};

use crate::grid::Cell;

pub use map::{CellState, CoverageMap};

/// A robot's rank: its unique id, 0..N-1 (thesis 5.6.2). The token travels in increasing rank order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Rank(pub u16);

impl std::fmt::Display for Rank {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// What a body reports after it has sensed its surroundings: where it stands and, for each of the
/// eight neighbours in [`crate::grid::NEIGHBOUR_OFFSETS`] order, `None` if the neighbour lies
/// outside the grid, `Some(true)` if it is free and `Some(false)` if it is an obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SenseReading {
    /// The cell the robot stands on.
    pub at: Cell,
    /// Occupancy of the eight neighbours.
    pub neighbours: [Option<bool>; 8],
}

/// A request from a node to its body (simulated in the world, or a real robot).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BodyCommand {
    /// Fire the sensors where the robot stands and report a [`SenseReading`].
    Sense,
    /// Step to a neighbouring cell, then sense there and report a [`SenseReading`].
    ///
    /// `round` is the token round (iteration) in which the move was decided, so the world can
    /// count iterations without seeing the token.
    MoveTo {
        /// The neighbouring cell to step to.
        cell: Cell,
        /// The iteration in which the step was decided.
        round: u64,
    },
}
