//! Between formation nodes (robot nodes and DK's clock, thesis chapter 3): the algorithm's own
//! messages (STATE's forks and requests, DK's ticks, the leader variants' assignments) and the
//! heartbeat by which peers notice a dead process.

use coord::formation::node::FormationMessage;
use serde::{Deserialize, Serialize};

/// A formation peer message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// The algorithm's message.
    Node(FormationMessage),
    /// "I am alive": sent to every peer and the world every heartbeat period. Any message from a
    /// peer counts as one.
    Heartbeat,
}
