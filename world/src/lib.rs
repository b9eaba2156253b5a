//! The worlds both hosts share, without any IO but reading map files: terrain, robot bodies,
//! sensing and ground truth of the coverage mission (thesis 5.4, 5.9.1), and the continuous floor
//! of the formation mission (thesis chapter 3).
//!
//! - [`terrain`]: which cells are free; the Moving AI and ROS `map_server` loaders, downsampling
//!   to robot-footprint cells, connected components under the stepping rule.
//! - [`world`]: the grid world ([`World`]): bodies, one-cell steps, sensing, ground truth.
//! - [`floor`]: the e-puck floor (discs, a differential-drive controller, contacts).
//! - [`stage`]: the floor plus the published configuration (the overhead camera's CSC).
//! - [`partition`]: the partition mission's floor plan, bodies, sensors and walks (chapter 6).
//!
//! This crate is what the simulated host (`sim-host`) runs in-process and what the
//! `world-server` process serves over `wire`; it knows nothing of either. It has no transport,
//! async runtime, clock or command line, so a rule of the world can never differ between a live
//! and a simulated run (`tests/tests/architecture.rs` checks its dependencies).

pub mod floor;
pub mod partition;
pub mod stage;
pub mod terrain;
pub mod world;

pub use terrain::{Terrain, TerrainError};
pub use world::{GroundTruth, World, WorldError};
