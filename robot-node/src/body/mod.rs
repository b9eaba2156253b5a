//! A real robot as a grid robot's body, in place of the body the world-server simulates: an
//! e-puck over its serial port or through the bridge process that holds the port ([`epuck`]), or a robot with its own controller behind the TCP
//! robot bridge protocol ([`bridged`], docs/bridge-protocol.md). The algorithm in the node does
//! not change; only where its body commands go does.
//!
//! - `Sense` still goes to the world: an e-puck's infrared sensors reach a few centimetres, far
//!   less than a grid cell's neighbours, so the 8-neighbour reading comes from the known map (a
//!   lab would use the overhead camera or a survey of the arena; docs/bridge.md).
//! - `MoveTo { cell }` drives the robot to the centre of `cell`. Once it has arrived the node
//!   sends the world the ordinary `MoveTo`, which moves the simulated body to the cell the robot
//!   reached, so the world's sensing, ground truth and metrics work as for a simulated body.
//! - Any failure (no answer at start, a bad or missing reply, a robot's fault, a goal not reached
//!   within its limit) stops the robot and ends the node with an error, which the orchestrator
//!   handles as that robot's failure.
//!
//! A formation robot (e-puck only): its odometry starts where the world's first CSC puts it,
//! facing the floor's start heading (+x, east), so its goals and poses are in the world's frame;
//! each `GoTo` is driven on the robot, and where it stopped goes to the world as `Placed`, which
//! puts the body there and answers `Arrived` (docs/bridge.md, "Formation").
//!
//! The grid on the floor (defaults, overridable by flags): square cells of `--cell-m` (0.1 m),
//! x east and y north, the origin at the north-west corner of cell (0, 0), so the centre of cell
//! (row, col) is ((col + ½)·s, −(row + ½)·s); the robot starts at its start cell's centre facing
//! north. The start cell is the one in the world's first reading.

pub mod bridged;
pub mod epuck;

use std::net::SocketAddr;
use std::path::PathBuf;

use coord::grid::Cell;

/// How a robot-node reaches a real robot (its command-line flags).
#[derive(Debug, Clone, clap::Args)]
pub struct BodyArgs {
    /// Drive an e-puck on this serial port instead of a body in the world.
    #[arg(long, conflicts_with = "bridge")]
    pub epuck: Option<PathBuf>,
    /// Drive an e-puck through the bridge process that holds its serial port (`orchestrator
    /// bridge hold --listen SOCKET`, which the orchestrator starts for every e-puck of a live
    /// run) instead of a body in the world; the bridge stops the robot if this node's heartbeat
    /// stops.
    #[arg(long, conflicts_with_all = ["epuck", "bridge"])]
    pub epuck_socket: Option<PathBuf>,
    /// With --epuck-socket: the bridge process's heartbeat timeout, milliseconds (its
    /// `--heartbeat-ms`); the node sends a heartbeat every third of it while it has nothing else
    /// to ask the robot.
    #[arg(long, default_value_t = 300)]
    pub heartbeat_ms: u64,
    /// Drive a robot that speaks the robot bridge protocol at this address instead of a body in
    /// the world.
    #[arg(long)]
    pub bridge: Option<SocketAddr>,
    /// Authenticate the robot bridge connection with the fleet secret in this file (mode 0600;
    /// docs/bridge-protocol.md, "Authentication"). The adapter must be given the same secret.
    #[arg(long, requires = "bridge")]
    pub bridge_key_file: Option<PathBuf>,
    /// Side of a grid cell on the floor, metres.
    #[arg(long, default_value_t = 0.1)]
    pub cell_m: f64,
    /// A move not finished within this many milliseconds fails the robot.
    #[arg(long, default_value_t = 30_000)]
    pub move_limit_ms: u64,
    /// e-puck: the controller's period, milliseconds (a request and reply each way per period).
    #[arg(long, default_value_t = 20)]
    pub control_ms: u64,
    /// How long to wait for the robot's first answer (and, for an e-puck, each reply),
    /// milliseconds.
    #[arg(long, default_value_t = 500)]
    pub reply_ms: u64,
}

/// What a real body reports.
#[derive(Debug, Clone, PartialEq)]
pub enum BodyReport {
    /// The robot reached the centre of `cell`, moving in iteration `round`.
    Arrived {
        /// The cell.
        cell: Cell,
        /// The iteration of the move.
        round: u64,
    },
    /// A formation robot stopped at `pose` (`[x, y, heading]`, world frame) after its goal.
    Stopped {
        /// Where, from its own odometry.
        pose: [f64; 3],
    },
    /// The robot was stopped: it cannot go on.
    Failed(String),
}

/// A real robot driven from this node.
#[derive(Debug)]
pub enum RealBody {
    /// An e-puck on a serial port.
    Epuck(epuck::EpuckBody),
    /// A robot behind the robot bridge protocol.
    Bridged(bridged::BridgedBody),
}

impl RealBody {
    /// The body the flags ask for, checked to answer; `None`: the world's.
    pub async fn open(args: &BodyArgs, rank: u16) -> anyhow::Result<Option<RealBody>> {
        if !(args.cell_m.is_finite() && args.cell_m > 0.0) {
            anyhow::bail!("--cell-m must be a positive length in metres, got {}", args.cell_m);
        }
        if let Some(port) = &args.epuck {
            return Ok(Some(RealBody::Epuck(epuck::EpuckBody::open(args, port.clone())?)));
        }
        if let Some(socket) = &args.epuck_socket {
            if args.heartbeat_ms == 0 {
                anyhow::bail!("--heartbeat-ms must be at least 1");
            }
            return Ok(Some(RealBody::Epuck(epuck::EpuckBody::connect(args, socket.clone())?)));
        }
        if let Some(address) = args.bridge {
            return Ok(Some(RealBody::Bridged(bridged::BridgedBody::connect(args, address, rank).await?)));
        }
        Ok(None)
    }

    /// Takes a reading from the world: the first one says where the robot starts.
    pub fn sensed(&mut self, at: Cell) {
        match self {
            RealBody::Epuck(body) => body.sensed(at),
            RealBody::Bridged(body) => body.sensed(at),
        }
    }

    /// Drives the robot to `cell`; [`RealBody::next_report`] says when it is there.
    pub fn move_to(&mut self, cell: Cell, round: u64) {
        match self {
            RealBody::Epuck(body) => body.move_to(cell, round),
            RealBody::Bridged(body) => body.move_to(cell, round),
        }
    }

    /// The body's next report.
    pub async fn next_report(&mut self) -> BodyReport {
        match self {
            RealBody::Epuck(body) => body.next_report().await,
            RealBody::Bridged(body) => body.next_report().await,
        }
    }
}

/// The centre of `cell` on the floor (module docs).
pub(crate) fn cell_centre(cell: Cell, cell_m: f64) -> [f64; 2] {
    [(f64::from(cell.col) + 0.5) * cell_m, -(f64::from(cell.row) + 0.5) * cell_m]
}
