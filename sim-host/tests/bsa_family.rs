//! End-to-end runs of the backtracking spiral family on the simulated host: BSA (thesis 5.3.1),
//! BSA-CM (5.3.2) and BSA-CMI (5.8) must cover every reachable cell on open, office-like and
//! room maps with 1, 3 and 8 robots, and still do so when robots die.

// A test crate: a failed expectation in a helper is a failed test.
#![allow(clippy::expect_used)]

mod common;

use coord::coverage::node::{Algorithm, CoverageEvent};
use coord::coverage::Rank;
use coord::grid::Cell;
use coord::trace::{HostEvent, TraceEvent};
use sim_host::{FaultSchedule, Kill, SimulationSetup};
use world::Terrain;

use common::{office, open_10x10, room_32, run_to_completion as run, starts};

const ALGORITHMS: [Algorithm; 3] = [Algorithm::Bsa, Algorithm::BsaCm, Algorithm::BsaCmi];

fn covers(terrain: &Terrain) {
    for algorithm in ALGORITHMS {
        for robots in [1, 3, 8] {
            run(&SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts(terrain, robots)));
        }
    }
}

#[test]
fn all_three_cover_an_open_map() {
    covers(&open_10x10());
}

#[test]
fn all_three_cover_the_office_map() {
    covers(&office());
}

#[test]
fn all_three_cover_the_room_map() {
    covers(&room_32());
}

#[test]
fn one_robot_spirals_an_open_room_without_backtracking() {
    // From a corner, Algorithm 5.1 winds inwards ring by ring: every move reaches a new cell.
    for algorithm in ALGORITHMS {
        let outcome = run(&SimulationSetup::for_algorithm(algorithm, open_10x10(), vec![Cell::new(0, 0)]));
        assert_eq!(outcome.truth.total_moves, 99, "{algorithm}");
        assert_eq!(outcome.truth.redundant_moves, 0, "{algorithm}");
    }
}

#[test]
fn survivors_finish_after_a_kill() {
    for algorithm in ALGORITHMS {
        for terrain in [office(), open_10x10()] {
            let mut setup = SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts(&terrain, 3));
            setup.faults = FaultSchedule {
                kills: vec![Kill { rank: Rank(1), at_iteration: 20, while_holding_token: false }],
                every: None,
                ..FaultSchedule::default()
            };
            let outcome = run(&setup);
            let killed =
                outcome.trace.iter().any(|r| matches!(r.event, TraceEvent::Host(HostEvent::Killed { .. })) && r.rank == Some(Rank(1)));
            assert!(killed, "{algorithm} on {}: robot 1 should have died", terrain.name());
        }
    }
}

#[test]
fn survivors_finish_after_several_kills_on_the_room_map() {
    let terrain = room_32();
    for algorithm in ALGORITHMS {
        let mut setup = SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts(&terrain, 6));
        setup.faults = FaultSchedule {
            kills: vec![
                Kill { rank: Rank(0), at_iteration: 10, while_holding_token: false },
                Kill { rank: Rank(3), at_iteration: 60, while_holding_token: false },
                Kill { rank: Rank(5), at_iteration: 150, while_holding_token: false },
            ],
            every: None,
            ..FaultSchedule::default()
        };
        run(&setup);
    }
}

#[test]
fn the_station_beats_the_naive_baseline_on_the_office_map() {
    // Office map, 4 robots, seed 1: BSA-CMI (5.8) must finish sooner and with less redundant
    // coverage than BSA without coordination, as the thesis's comparison implies.
    let terrain = office();
    let mut results = Vec::new();
    for algorithm in ALGORITHMS {
        let outcome = run(&SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts(&terrain, 4)));
        let goals =
            outcome.trace.iter().filter(|r| matches!(&r.event, TraceEvent::Coverage(CoverageEvent::GoalSet { cell: Some(_) }))).count();
        assert!(goals > 0, "{algorithm}: robots backtrack on the office map");
        let truth = outcome.truth;
        println!(
            "{algorithm} office 4 robots seed 1: iterations {:?}, moves {}, redundant {} ({:.1}%), backtracking goals {goals}",
            truth.completed_at_round,
            truth.total_moves,
            truth.redundant_moves,
            100.0 * truth.redundant_moves as f64 / truth.total_moves.max(1) as f64,
        );
        results.push(truth);
    }
    let (bsa, cmi) = (results[0], results[2]);
    assert!(cmi.completed_at_round < bsa.completed_at_round, "{cmi:?} vs {bsa:?}");
    assert!(cmi.redundant_moves < bsa.redundant_moves, "{cmi:?} vs {bsa:?}");
}
