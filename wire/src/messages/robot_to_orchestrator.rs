//! Robot node to the orchestrator: readiness and the node's trace events.

use coord::coverage::node::{NodeEvent, Peer};
use serde::{Deserialize, Serialize};

/// Formation, camera runs: where a robot's view came from, on the wall clock of the host that
/// runs both the camera and the robot (µs since the Unix epoch). With the event's own stamp it
/// gives the render-to-Look latency: `wall_us - frame_wall_us` at an `ActivationStarted`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ViewStamp {
    /// The frame's sequence number.
    pub frame: u64,
    /// When the frame entered the camera's stream (0: unknown).
    pub frame_wall_us: u64,
    /// When the robot node received the configuration decoded from it.
    pub received_wall_us: u64,
}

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
        /// If the input that caused it was a message from a peer node: that message's
        /// [`crate::frame::Envelope::sent_us`] (0 otherwise). For a milestone, stamped when the
        /// node took its input, `wall_us - input_sent_us` is the time that message spent in the
        /// transport: for a token taken, the transport part of a hop.
        input_sent_us: u64,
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
        /// A camera run: the frame behind the configuration the node held at the event.
        view: Option<ViewStamp>,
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
