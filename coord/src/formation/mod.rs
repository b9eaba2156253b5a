//! Uniform circle formation (thesis chapter 3): the geometry every formation algorithm shares,
//! and the distributed dining-philosophers synchronisation of STATE's order-preserving schedule
//! (3.5.4). The algorithms themselves (STATE, DK, the leader and token variants) and the
//! continuous world are still to come (issue 4).

pub mod dk;
pub mod geometry;
#[cfg(test)]
pub(crate) mod harness;
pub mod node;
pub mod philosophers;
pub mod state;
