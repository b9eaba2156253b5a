//! The grid world: terrain, robot bodies, sensing and ground truth (thesis 5.4, 5.9.1), plus
//! the pieces of the world-server process that serves it over `wire`.
//!
//! The simulated host uses [`world::World`] in-process; the `world-server` binary wraps the same
//! type in a transport loop ([`server`]).

pub mod floor;
pub mod floor_server;
pub mod server;
pub mod stage;
pub mod terrain;
pub mod world;

pub use terrain::{Terrain, TerrainError};
pub use world::{GroundTruth, World, WorldError};
