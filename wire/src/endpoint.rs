//! Names of the processes of a fleet.

use coord::coverage::node::Peer;
use coord::coverage::Rank;
use serde::{Deserialize, Serialize};

/// One process of a fleet: the world, the orchestrator, a robot node, or the coverage planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Endpoint {
    /// The world-server.
    World,
    /// The orchestrator.
    Orchestrator,
    /// The robot node of this rank.
    Robot(Rank),
    /// The central planner or station of the algorithms that have one.
    Planner,
    /// The overhead-camera localizer of a camera run (`localizer serve`).
    Localizer,
}

impl Endpoint {
    /// The name used for the endpoint's inbox and in logs: `world`, `orchestrator`, `robot-3`.
    pub fn name(&self) -> String {
        match self {
            Endpoint::World => "world".to_owned(),
            Endpoint::Orchestrator => "orchestrator".to_owned(),
            Endpoint::Robot(rank) => format!("robot-{}", rank.0),
            Endpoint::Planner => "planner".to_owned(),
            Endpoint::Localizer => "localizer".to_owned(),
        }
    }

    /// Parses a name produced by [`Endpoint::name`].
    pub fn parse(name: &str) -> Option<Endpoint> {
        match name {
            "world" => Some(Endpoint::World),
            "orchestrator" => Some(Endpoint::Orchestrator),
            "planner" => Some(Endpoint::Planner),
            "localizer" => Some(Endpoint::Localizer),
            _ => name.strip_prefix("robot-")?.parse().ok().map(|r| Endpoint::Robot(Rank(r))),
        }
    }
}

impl Endpoint {
    /// The coverage node behind this endpoint, if it is one.
    pub fn as_peer(self) -> Option<Peer> {
        match self {
            Endpoint::Robot(rank) => Some(Peer::Robot(rank)),
            Endpoint::Planner => Some(Peer::Central),
            Endpoint::World | Endpoint::Orchestrator | Endpoint::Localizer => None,
        }
    }
}

impl From<Peer> for Endpoint {
    fn from(peer: Peer) -> Self {
        match peer {
            Peer::Robot(rank) => Endpoint::Robot(rank),
            Peer::Central => Endpoint::Planner,
        }
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}
