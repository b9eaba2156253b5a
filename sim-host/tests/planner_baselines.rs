//! End-to-end runs of the two planner-based baselines of thesis chapter 4 on the simulated
//! host: Puig et al.'s K-means dispersion (4.3.3) and CAC (4.5-4.8). Each must cover every
//! reachable cell on open, office-like and room maps with 1, 3 and 8 robots, and still finish
//! when a robot is killed mid-run.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use coord::coverage::node::Algorithm;
use coord::coverage::Rank;
use sim_host::{simulate, DelayWindow, EndReason, FaultSchedule, Kill, SimulationOutcome, SimulationSetup};
use world::Terrain;

use common::{office, open_10x10, room_32, starts};

fn run(algorithm: Algorithm, terrain: Terrain, robots: usize, faults: FaultSchedule) -> SimulationOutcome {
    let name = terrain.name().to_string();
    let starts = starts(&terrain, robots);
    let mut setup = SimulationSetup::for_algorithm(algorithm, terrain, starts);
    setup.max_iterations = 20_000;
    setup.faults = faults;
    let outcome = simulate(&setup).unwrap();
    eprintln!(
        "{algorithm} {name} robots={robots}: {:?} at iteration {:?}, moves {}, redundant {}, free {}",
        outcome.end, outcome.truth.completed_at_round, outcome.truth.total_moves, outcome.truth.redundant_moves, outcome.truth.free_cells
    );
    outcome
}

fn assert_complete(outcome: &SimulationOutcome) {
    assert_eq!(outcome.end, EndReason::Completed);
    assert_eq!(outcome.truth.visited_cells, outcome.truth.free_cells);
}

fn covers_every_map(algorithm: Algorithm) {
    for robots in [1, 3, 8] {
        assert_complete(&run(algorithm, open_10x10(), robots, FaultSchedule::default()));
        assert_complete(&run(algorithm, office(), robots, FaultSchedule::default()));
        assert_complete(&run(algorithm, room_32(), robots, FaultSchedule::default()));
    }
}

fn survives_a_kill(algorithm: Algorithm) {
    let faults = FaultSchedule {
        kills: vec![Kill { rank: Rank(1), at_iteration: 20, while_holding_token: false }],
        every: None,
        ..FaultSchedule::default()
    };
    let outcome = run(algorithm, office(), 4, faults.clone());
    assert_complete(&outcome);
    let faults = FaultSchedule {
        kills: vec![
            Kill { rank: Rank(0), at_iteration: 5, while_holding_token: false },
            Kill { rank: Rank(2), at_iteration: 60, while_holding_token: false },
        ],
        every: None,
        ..FaultSchedule::default()
    };
    assert_complete(&run(algorithm, office(), 3, faults));
}

#[test]
fn cac_covers_every_map() {
    covers_every_map(Algorithm::Cac);
}

#[test]
fn cac_survives_a_kill() {
    survives_a_kill(Algorithm::Cac);
}

#[test]
fn puig_covers_every_map() {
    covers_every_map(Algorithm::Puig);
}

#[test]
fn puig_survives_a_kill() {
    survives_a_kill(Algorithm::Puig);
}

/// Every message sent between 100 and 400 ms of virtual time takes half a second more: longer
/// than the planners' and robots' timeouts, so robots roam on their own (CAC) or are presumed
/// dead and come back (both), and the run must still finish.
fn survives_a_congested_network(algorithm: Algorithm) {
    let terrain = office();
    let mut setup = SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts(&terrain, 4));
    setup.max_iterations = 20_000;
    setup.delays = vec![DelayWindow { from_ms: 100, until_ms: 400, extra_ms: 500 }];
    let outcome = simulate(&setup).unwrap();
    eprintln!("{algorithm} office congested: {:?} at iteration {:?}", outcome.end, outcome.truth.completed_at_round);
    assert_complete(&outcome);
}

#[test]
fn cac_survives_a_congested_network() {
    survives_a_congested_network(Algorithm::Cac);
}

#[test]
fn puig_survives_a_congested_network() {
    survives_a_congested_network(Algorithm::Puig);
}

#[test]
fn runs_are_reproducible() {
    for algorithm in [Algorithm::Cac, Algorithm::Puig] {
        let a = run(algorithm, office(), 3, FaultSchedule::default());
        let b = run(algorithm, office(), 3, FaultSchedule::default());
        assert_eq!(a.trace, b.trace);
    }
}
