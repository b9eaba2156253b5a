//! Robot node to the orchestrator: readiness and the node's trace events.

use coord::coverage::fast::FastEvent;
use coord::coverage::Rank;
use serde::{Deserialize, Serialize};

/// A node report.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Message {
    /// The node's inbox is open; it waits for `Start`.
    Ready {
        /// The node's rank.
        rank: Rank,
        /// Its process id, for `fleet.json` (remote nodes report theirs too).
        pid: u32,
    },
    /// An event the node's algorithm reported.
    Event {
        /// The node's rank.
        rank: Rank,
        /// The event.
        event: FastEvent,
    },
}
