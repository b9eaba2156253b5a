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
    /// A `:token` kill of this robot: from this iteration on, its driver stops it when it takes
    /// the token, and the orchestrator kills it then ([`coord::host::Driver::trap_token_from`]).
    pub token_trap: Option<u64>,
    /// How long to hold the token before releasing it (emulates a robot's critical section time).
    pub token_hold_ms: u64,
    /// `None`: a robot of the team at network set-up. `Some(incarnation)`: a robot started
    /// after it (a restart, an added robot), which joins the running fleet as that incarnation
    /// ([`coord::coverage::node::RobotSetup::join`]).
    pub join: Option<coord::coverage::fast::Incarnation>,
}

/// An orchestrator command.
/// The formation mission's start-up configuration (thesis chapter 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FormationStart {
    /// The algorithm.
    pub algorithm: coord::formation::node::FormationAlgorithm,
    /// DK's P_r (0: one robot per tick).
    pub activation_probability: f64,
    /// Every robot.
    pub team: Vec<Rank>,
    /// Seeds the nodes' generators and the robots' local frames.
    pub seed: u64,
    /// The nodes' own angle tolerance (rad).
    pub angle_tolerance_rad: f64,
    /// How often a node tells its peers and the world it is alive (wall ms).
    pub heartbeat_ms: u64,
    /// Silence after which a peer is declared dead (wall ms).
    pub failure_timeout_ms: u64,
    /// `Some(age limit, wall ms)`: views come only from the localizer's configurations
    /// (`--localization camera`, `coord::formation::localization`); `None`: from the world's CSC.
    pub camera_max_age_ms: Option<u64>,
}

/// The partition mission's start-up configuration (thesis chapter 6, steps 1-4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartitionStart {
    /// The team's size (ranks `0..team`).
    pub team: u16,
    /// The floor's extent in cells (the robots do not know its walls).
    pub height: u32,
    /// See `height`.
    pub width: u32,
    /// Step 1's potential field.
    pub dispersion: coord::partition::dispersion::DispersionParams,
    /// A kill of this robot at `walls` or `auction`: its driver stops it at that moment's
    /// milestone (`coord::partition::robot::death_milestone`), and the orchestrator kills it on
    /// seeing the milestone's event.
    pub death: Option<coord::partition::kh::DeathStage>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Start the mission.
    Start(Box<Start>),
    /// The formation mission starts with this configuration.
    StartFormation(Box<FormationStart>),
    /// The partition mission starts with this configuration.
    StartPartition(Box<PartitionStart>),
    /// The fleet's supervisor saw this peer's process end (it reaped the child, or the peer's
    /// connection to it closed): the failure detector's fastest signal, handed to the node as
    /// `PeerDown` ([`coord::host::FailureDetector::transport_closed`]).
    PeerDown {
        /// Who died.
        peer: coord::host::NodeId,
        /// Which of its processes died (`None`: not known here, e.g. a robot started by hand
        /// on another host). A node that has already heard from a newer incarnation of the
        /// same rank ignores the notice ([`coord::host::Input::PeerDown`]).
        incarnation: Option<coord::coverage::fast::Incarnation>,
    },
    /// Open the routes to these nodes now, before the mission starts, and answer `RoutesOpen`
    /// once they are open: a fleet that starts with every route open pays nothing for one later
    /// (a beacon to the whole team on iceoryx2 would otherwise open a publisher per peer while
    /// the others wait for its acknowledgements).
    OpenRoutes {
        /// The team.
        team: Vec<coord::coverage::Rank>,
        /// Whether the fleet has a central node (planner, station, DK's clock).
        has_central: bool,
    },
    /// Answer with `Pong` at once: the live host times these during its ready handshake to learn
    /// the fleet's hop time, from which τ1 and τ2 are computed (eqs. 5.4-5.5).
    Ping {
        /// Echoed in the answer.
        seq: u32,
    },
    /// The token trap closed but the robot is not to be killed (it is the last one alive): go on.
    ReleaseTrap,
    /// Stop and exit.
    Stop,
    /// The operator paused the run: stop the node's clock (`coord::host::Driver::pause`); inputs
    /// wait and no timer fires until `Resume`.
    Pause,
    /// The operator resumed the run: the node's clock goes on from where it stood
    /// (`coord::host::Driver::resume`).
    Resume,
}
