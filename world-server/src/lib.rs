//! The world-server process: serves the `world` crate's worlds to a live fleet over `wire`.
//!
//! - [`server`]: the coverage mission, a [`world::World`] behind a [`wire::transport::Mailbox`],
//!   steps completed after `move_ms` of wall-clock time; also the `--starts` argument format and
//!   the conversion of the world's ground truth into the wire's `TruthReport`.
//! - [`floor_server`]: the formation mission, a [`world::stage::Stage`] paced against the wall
//!   clock.
//! - [`partition_server`]: the partition mission, a [`world::partition::PartitionWorld`] whose
//!   replies are paced against the wall clock.
//!
//! The worlds themselves (terrain, bodies, sensing, the floor) are in `world`, which has no IO,
//! so the simulated host runs them without tokio or a transport. This crate is the IO around
//! them; the binary only parses arguments.

pub mod floor_server;
pub mod partition_server;
pub mod server;
