//! The fault schedule on step-clock iterations (every algorithm but FAST): a robot dies when its
//! iteration begins, even while nobody moves, once per scheduled iteration, never the last one.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use coord::coverage::node::Algorithm;
use coord::grid::Cell;
use sim_host::{simulate, EndReason, FaultSchedule, KillEvery, SimulationSetup};

#[test]
fn kill_every_k_iterations_fires_at_each_multiple_of_k_for_clock_counted_algorithms() {
    let terrain = common::office();
    let starts: Vec<Cell> = (0..8).map(|i| Cell::new(25, 3 + 5 * i)).collect();
    assert!(starts.iter().all(|c| terrain.is_free(*c)), "start cells must be free on office.map");
    // CAC robots wait for their planner between activation cycles, so some iterations pass
    // with nobody moving: the kills must still come on time.
    for algorithm in [Algorithm::Cac, Algorithm::Burgard, Algorithm::BsaCmi] {
        for seed in 1..=4 {
            let mut setup = SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts.clone());
            setup.seed = seed;
            setup.faults = FaultSchedule { kills: Vec::new(), every: Some(KillEvery { iterations: 10, seed }), ..FaultSchedule::default() };
            let outcome = simulate(&setup).unwrap();
            assert_eq!(outcome.end, EndReason::Completed, "{algorithm} seed {seed}");
            let (failures, _) = sim_host::recovery_times(&outcome.trace);
            let at: Vec<u64> = failures.iter().map(|f| f.at_iteration).collect();
            assert_eq!(at, vec![10, 20, 30, 40, 50, 60, 70], "{algorithm} seed {seed}: kills at {at:?}");
            let mut ranks: Vec<u16> = failures.iter().map(|f| f.rank.0).collect();
            ranks.sort();
            ranks.dedup();
            assert_eq!(ranks.len(), 7, "{algorithm} seed {seed}: a robot was picked twice");
        }
    }
}
