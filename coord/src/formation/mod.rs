//! Uniform circle formation (thesis chapter 3): the shared geometry ([`geometry`]), the
//! dining-philosophers synchronisation of STATE's order-preserving schedule ([`philosophers`],
//! 3.5.4), the Look-Compute-Move node interface ([`node`]), and two algorithms: [`state`] (3.5,
//! Algorithm 3.1) and [`dk`] (3.4.1). Not yet here: the leader and token variants of 3.3, and a
//! host (the simulated host and processes with the continuous floor of
//! `world_server::floor`); until then the algorithms are tested on a kinematic harness.

pub mod convergence;
pub mod dk;
pub mod geometry;
#[cfg(test)]
pub(crate) mod harness;
pub mod node;
pub mod philosophers;
pub mod placement;
pub mod state;
