//! Names of the processes of a fleet.

use coord::coverage::Rank;
use serde::{Deserialize, Serialize};

/// One process of a fleet: the world, the orchestrator, or a robot node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Endpoint {
    /// The world-server.
    World,
    /// The orchestrator.
    Orchestrator,
    /// The robot node of this rank.
    Robot(Rank),
}

impl Endpoint {
    /// The name used for the endpoint's inbox and in logs: `world`, `orchestrator`, `robot-3`.
    pub fn name(&self) -> String {
        match self {
            Endpoint::World => "world".to_owned(),
            Endpoint::Orchestrator => "orchestrator".to_owned(),
            Endpoint::Robot(rank) => format!("robot-{}", rank.0),
        }
    }

    /// Parses a name produced by [`Endpoint::name`].
    pub fn parse(name: &str) -> Option<Endpoint> {
        match name {
            "world" => Some(Endpoint::World),
            "orchestrator" => Some(Endpoint::Orchestrator),
            _ => name.strip_prefix("robot-")?.parse().ok().map(|r| Endpoint::Robot(Rank(r))),
        }
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}
