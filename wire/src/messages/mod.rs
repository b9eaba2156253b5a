//! Every message of the fleet, one module per direction (sender_to_receiver), gathered in one
//! closed enum so each process's main loop matches on a single type.

pub mod formation_peers;
pub mod localizer_to_robot;
pub mod orchestrator_to_robot;
pub mod orchestrator_to_world;
pub mod partition;
pub mod robot_to_orchestrator;
pub mod robot_to_robot;
pub mod robot_to_world;
pub mod world_to_orchestrator;
pub mod world_to_robot;

use serde::{Deserialize, Serialize};

/// Any message, tagged with its direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Between robot nodes.
    RobotToRobot(robot_to_robot::Message),
    /// Between formation nodes (robots and DK's clock).
    FormationPeer(formation_peers::Message),
    /// The partition mission, between its robots and with their bodies.
    Partition(partition::Message),
    /// A node to its (simulated) body.
    RobotToWorld(robot_to_world::Message),
    /// A body's reports to its node.
    WorldToRobot(world_to_robot::Message),
    /// A node's readiness and telemetry.
    RobotToOrchestrator(robot_to_orchestrator::Message),
    /// Start-up configuration and shutdown.
    OrchestratorToRobot(orchestrator_to_robot::Message),
    /// Ground truth and progress.
    WorldToOrchestrator(world_to_orchestrator::Message),
    /// Kills and shutdown.
    OrchestratorToWorld(orchestrator_to_world::Message),
    /// The overhead-camera localizer's decoded configurations.
    LocalizerToRobot(localizer_to_robot::Message),
}
