//! The orchestrator to a robot node: the network set-up of thesis 5.7.1, and shutdown.

use coord::coverage::fast::{FastTiming, PreferredDirection};
use coord::coverage::node::{Algorithm, AlgorithmParams};
use coord::coverage::Rank;
use coord::grid::GridSize;
use serde::{Deserialize, Serialize};

/// Everything a node needs to start the algorithm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Start {
    /// The coverage algorithm.
    pub algorithm: Algorithm,
    /// Its parameters.
    pub params: AlgorithmParams,
    /// Seed for the nodes' random number generators.
    pub seed: u64,
    /// Every rank of the team.
    pub team: Vec<Rank>,
    /// The map's dimensions.
    pub size: GridSize,
    /// θ_P.
    pub preferred_direction: PreferredDirection,
    /// τ1 and τ2.
    pub timing: FastTiming,
    /// How long to hold the token before releasing it (emulates a robot's critical section time).
    pub token_hold_ms: u64,
}

/// An orchestrator command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Start the mission.
    Start(Box<Start>),
    /// Stop and exit.
    Stop,
}
