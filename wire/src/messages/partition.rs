//! The partition mission (thesis chapter 6, steps 1-4) in all three of its directions: between
//! robot nodes (the Voronoi generators, calls for bids, bids, awards, the gavel), from a robot
//! node to its body in the world (velocities, "walk my cell", "walk my bounds"), and from the
//! world to the robot (sensing, where it came to rest, what it discovered, walks done). The
//! types are `coord::partition::robot`'s; the wire only carries them.

use coord::coverage::Rank;
use coord::partition::robot::{PartitionCommand, PartitionMessage, PartitionObservation};
use serde::{Deserialize, Serialize};

/// A partition mission message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Between robot nodes.
    Peer(PartitionMessage),
    /// A robot node to its body.
    ToWorld {
        /// The robot.
        rank: Rank,
        /// The command.
        command: PartitionCommand,
    },
    /// The world to a robot node.
    FromWorld(PartitionObservation),
}
