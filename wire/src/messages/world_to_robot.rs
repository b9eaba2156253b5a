//! The world to a robot node: what its body sensed.

use coord::coverage::SenseReading;
use serde::{Deserialize, Serialize};

/// A body report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// The body sensed its surroundings (after a `Sense`, or at the end of a step).
    Sensed(SenseReading),
    /// The world refused the command; the text says why.
    Refused {
        /// Why.
        reason: String,
    },
    /// Formation: the published current system configuration (thesis 3.5.1), in the world's
    /// frame, after every change; the node turns it into its own local view.
    Csc {
        /// World seconds.
        time_s: f64,
        /// `(id, [x, y])` of every robot on the floor, by id.
        robots: Vec<(coord::coverage::Rank, [f64; 2])>,
    },
    /// Formation: the body reached (or, blocked, gave up on) its last goal.
    Arrived {
        /// World seconds.
        time_s: f64,
    },
}
