//! The orchestrator to the world-server.

use coord::coverage::Rank;
use serde::{Deserialize, Serialize};

/// An orchestrator command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Message {
    /// This robot's process was killed: stop its body where it is.
    Killed {
        /// The robot.
        rank: Rank,
    },
    /// Report the final ground truth and exit.
    Stop,
    /// Formation: start the world clock and publish the first CSC.
    StartFormation,
    /// Partition: start step 1 (or, without dispersion, place the robots).
    StartPartition,
    /// Coverage: the operator paused the run. Robots' commands wait, no step completes, and the
    /// step clock stands still (`coord::host::PauseClock`) until `Resume`.
    Pause,
    /// Coverage: the operator resumed the run; steps in progress complete as much later as the
    /// pause lasted.
    Resume,
    /// Coverage: this robot's process was started again (a restart): its body, stopped where
    /// the old process died, takes commands again.
    Restarted {
        /// The robot.
        rank: Rank,
    },
}
