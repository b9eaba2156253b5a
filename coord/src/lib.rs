//! Coordination algorithms as deterministic, IO-free state machines.
//!
//! `coord` contains no networking code, starts no threads, reads no clock and owns no global
//! random number generator. A node is fed inputs through `handle_*` methods (a peer message, a
//! body report, the current time) and its outputs are drained with `poll_output`; the next
//! instant it wants to be woken at is read with `poll_timeout`. The same node is hosted by a real
//! process (`robot-node`) and by the in-process simulated host (`sim-host`), which is what makes a
//! simulated sweep and a live fleet run the very same decisions.
//!
//! Families, named as in the thesis:
//! - [`coverage::fast`]: FAST, token-ring frontier allocation with fault tolerance (chapter 5,
//!   sections 5.4-5.7).
//! - [`partition`]: balanced partitioning of an unknown region (chapter 6): the KH baseline's
//!   Voronoi cells and auctions, Thrun's critical lines, the topological graph and its
//!   maximally balanced connected partitioning.

pub mod coverage;
pub mod formation;
pub mod grid;
pub mod host;
pub mod partition;
pub mod time;
pub mod trace;

pub use grid::{Cell, GridSize};
pub use time::Millis;
