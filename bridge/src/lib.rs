//! The robot side of the real robot bridge (the thesis's test-bed of 3.6.2: e-puck robots
//! driven over Bluetooth by one PC process per robot), written without IO so that the code a
//! real e-puck meets is the code the tests and the emulator run.
//!
//! - [`sercom`]: the stock e-puck (version 1) SerCom text protocol, one request line
//!   `LETTER[,args]` ending in CR, one reply line starting with the letter in lower case. The
//!   thesis's asynchronous BTCom (3.6.2.1) was never published, so the bridge speaks the stock
//!   request/reply protocol.
//! - [`odometry`]: the e-puck's wheels and step counters: 16-bit counters unwrapped, steps into
//!   a pose by differential-drive dead reckoning.
//! - [`controller`]: a go-to-goal controller that turns a motion goal and a pose feed into wheel
//!   speeds, with an arrival tolerance, a time limit and a stop on a stale pose.
//! - [`protocol`]: the robot bridge protocol, JSON lines over TCP, for robots that run their own
//!   controller (docs/bridge-protocol.md).
//! - [`hold`]: when the bridge process that holds a robot's serial port for its robot-node
//!   must stop the robot (connection lost, heartbeat lost, a refused line, a signal).
//! - [`firmware`]: the stock firmware as a state machine (request lines in, reply lines out,
//!   wheels moved by an explicit time step), which `orchestrator bridge emulate` serves on a
//!   pseudo-terminal.
//!
//! Not here: the serial port, the pseudo-terminal, clocks and processes
//! (`orchestrator/src/bridge/`), and the robot-node body that will use them.

pub mod controller;
pub mod firmware;
pub mod hold;
pub mod odometry;
pub mod protocol;
pub mod sercom;

/// A robot's pose on the floor: metres in the arena's frame, heading in radians counter-clockwise
/// from the x axis (so "north", the y axis, is π/2).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// Heading, radians.
    pub heading: f64,
}

impl Pose {
    /// A pose.
    pub fn new(x: f64, y: f64, heading: f64) -> Self {
        Self { x, y, heading }
    }
}

/// `angle` in (-π, π].
pub fn wrap_angle(angle: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let wrapped = angle.rem_euclid(tau);
    if wrapped > std::f64::consts::PI {
        wrapped - tau
    } else {
        wrapped
    }
}
