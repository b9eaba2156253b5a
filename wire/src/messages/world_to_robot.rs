//! The world to a robot node: what its body sensed.

use coord::coverage::SenseReading;
use serde::{Deserialize, Serialize};

/// A body report.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Message {
    /// The body sensed its surroundings (after a `Sense`, or at the end of a step).
    Sensed(SenseReading),
    /// The world refused the command; the text says why.
    Refused {
        /// Why.
        reason: String,
    },
}
