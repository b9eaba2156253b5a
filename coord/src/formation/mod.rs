//! Uniform circle formation (thesis chapter 3): the shared geometry ([`geometry`]), the
//! dining-philosophers synchronisation of STATE's order-preserving schedule ([`philosophers`],
//! 3.5.4), the Look-Compute-Move node interface ([`node`]), and four algorithms: [`state`] (3.5,
//! Algorithm 3.1), [`dk`] (3.4.1), and the leader-follower initial attempts of 3.3, [`leader`]
//! (centralized, 3.3.2) and [`token`] (token-passing bids, 3.3.3); the convergence test on true
//! poses ([`convergence`]), the seeded starts and local frames ([`placement`]), and the rule for
//! views that come from an overhead camera instead of the world's exact poses ([`localization`]).
//! The hosts are elsewhere (`sim_host::formation`, and robot-node with
//! `world_server::floor_server`); inside this crate the algorithms are tested on a kinematic
//! harness.

pub mod convergence;
pub mod dk;
pub mod geometry;
#[cfg(test)]
pub(crate) mod harness;
pub mod leader;
pub mod localization;
pub mod node;
pub mod philosophers;
pub mod placement;
pub mod state;
pub mod token;
