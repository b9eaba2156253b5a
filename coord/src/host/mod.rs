//! The host side of every node, written once and IO-free, so that a robot-node process and the
//! simulated host run not only the same algorithms but the same host protocol.
//!
//! A host is a loop that feeds a node its inputs and carries out its outputs. Before this module
//! there were five such loops (the robot-node's coverage and formation hosts, the simulated
//! host's two missions and the formation harness), and the rules between them had drifted: the
//! critical-section hold, the step clock, when a token holder dies, how a dead peer is noticed.
//! Here is each rule once:
//!
//! - [`node`]: the one node interface, [`HostedNode`], over two families of algorithms
//!   ([`CoverageFamily`], chapters 4-5; [`FormationFamily`], chapter 3), with [`NodeId`] naming a
//!   robot or *the central node* (a coverage planner, BSA-CMI's station, DK's clock: thesis 4.5,
//!   5.8, 3.4.1).
//! - [`driver`]: [`Driver`], the one loop body: inputs in, effects out, the next wake-up, with the
//!   emulated critical-section hold (a node's generic [`Output::Hold`]) and the token trap of a
//!   `:token` kill. The live environment (robot-node: tokio, a mailbox, real timers) and the
//!   virtual one (sim-host: an event queue in virtual time) differ only in how they deliver.
//! - [`clock`]: the world's step clock, which counts the iterations of the asynchronous
//!   algorithms (an iteration is a step in which every live robot moves at most once, 4.9).
//! - [`faults`]: the fault schedule (kills by iteration, `:token`, every K iterations; thesis
//!   5.9.1) and [`faults::FaultPlan`], its bookkeeping, applied by the orchestrator and by the
//!   simulated host alike.
//! - [`network`]: network faults (delay, duplication, reordering, loss, cuts in time windows),
//!   the rule the simulated host applies to every message sent.
//! - [`failure`]: the failure detector both missions use (a transport's own death signal, and
//!   heartbeats for a peer that is frozen or cut off).
//! - [`early`]: the bounded buffer of inputs that arrive before a node has started.
//! - [`pause`]: [`PauseClock`], an operator's pause of a live run, in which the mission's clock
//!   stands still (the driver's and the world's).

pub mod clock;
pub mod driver;
pub mod early;
pub mod failure;
pub mod faults;
pub mod network;
pub mod node;
pub mod pause;

pub use clock::StepClock;
pub use driver::{Driver, Effect};
pub use failure::FailureDetector;
pub use node::{CoverageFamily, Family, FormationFamily, FormationObservation, HostedNode, Input, Milestone, NodeId, Output};
pub use pause::PauseClock;
