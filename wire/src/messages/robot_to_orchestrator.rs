//! Robot node to the orchestrator: readiness and the node's trace events.

use coord::coverage::node::{NodeEvent, Peer};
use serde::{Deserialize, Serialize};

/// A node report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
        /// When the node produced it: microseconds since the Unix epoch on the node's clock
        /// (0: unknown). The trace uses it, so a late reading by the orchestrator does not
        /// stretch a hop or a recovery.
        wall_us: u64,
    },
    /// Formation: a node's trace event, stamped with the wall clock (microseconds since the
    /// Unix epoch) at the input that caused it, so that on one host a neighbour's later event
    /// always has a later stamp.
    Formation {
        /// The robot, or `None` for DK's clock.
        robot: Option<coord::coverage::Rank>,
        /// The event.
        event: coord::formation::node::FormationEvent,
        /// The stamp.
        wall_us: u64,
    },
    /// Formation: this node declared a peer dead (silent for the failure timeout), with the
    /// wall stamp (µs since the Unix epoch) at which it did.
    FormationPeerDead {
        /// The node, or `None` for DK's clock.
        robot: Option<coord::coverage::Rank>,
        /// The dead peer.
        peer: coord::coverage::Rank,
        /// The stamp.
        wall_us: u64,
    },
    /// Partition: a robot's trace event, stamped with the wall clock (µs since the Unix epoch).
    Partition {
        /// The robot.
        robot: coord::coverage::Rank,
        /// The event.
        event: coord::partition::robot::PartitionEvent,
        /// The stamp.
        wall_us: u64,
    },
    /// Every route `OpenRoutes` asked for is open.
    RoutesOpen {
        /// Which node.
        node: Peer,
    },
    /// The answer to the orchestrator's `Ping` during the ready handshake.
    Pong {
        /// Which node.
        node: Peer,
        /// The ping's number.
        seq: u32,
    },
}
