//! Robot node to the orchestrator: readiness and the node's trace events.

use coord::coverage::node::{NodeEvent, Peer};
use serde::{Deserialize, Serialize};

/// A node report.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Message {
    /// The node's inbox is open; it waits for `Start`.
    Ready {
        /// Which node: a robot or the planner.
        node: Peer,
        /// Its process id, for `fleet.json` (remote nodes report theirs too).
        pid: u32,
    },
    /// An event the node's algorithm reported.
    Event {
        /// Which node.
        node: Peer,
        /// The event.
        event: NodeEvent,
    },
}
