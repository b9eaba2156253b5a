//! End-to-end runs of the two frontier baselines of thesis 4.3 (Yamauchi 1998, 4.3.1; Burgard
//! et al. 2005, 4.3.2) on the simulated host: they must cover every reachable cell on open,
//! office-like and room maps with 1, 3 and 8 robots, and still do so when robots die.

// Helpers outside #[test] functions load fixtures; a missing fixture should fail loudly.
#![allow(clippy::expect_used)]

mod common;

use coord::coverage::node::{Algorithm, CoverageEvent};
use coord::coverage::Rank;
use coord::trace::TraceEvent;
use sim_host::{FaultSchedule, Kill, KillEvery, SimulationSetup};
use world::Terrain;

use common::{office, open_10x10, room_32, run_to_completion as run, starts};

const ALGORITHMS: [Algorithm; 2] = [Algorithm::Yamauchi, Algorithm::Burgard];

fn covers(terrain: &Terrain) {
    for algorithm in ALGORITHMS {
        for robots in [1, 3, 8] {
            let setup = SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts(terrain, robots));
            run(&setup);
        }
    }
}

#[test]
fn both_cover_an_open_map() {
    covers(&open_10x10());
}

#[test]
fn both_cover_the_office_map() {
    covers(&office());
}

#[test]
fn both_cover_the_room_map() {
    covers(&room_32());
}

#[test]
fn runs_are_deterministic() {
    let terrain = office();
    for algorithm in ALGORITHMS {
        let setup = SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts(&terrain, 4));
        let (a, b) = (run(&setup), run(&setup));
        assert_eq!((a.truth.total_moves, a.truth.completed_at_round), (b.truth.total_moves, b.truth.completed_at_round));
    }
}

#[test]
fn a_killed_robot_does_not_stop_the_others() {
    let terrain = office();
    for algorithm in ALGORITHMS {
        let mut setup = SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts(&terrain, 3));
        setup.faults = FaultSchedule {
            kills: vec![Kill { rank: Rank(1), at_iteration: 20, while_holding_token: false }],
            every: None,
            ..FaultSchedule::default()
        };
        let outcome = run(&setup);
        let killed = outcome.trace.iter().filter(|r| matches!(r.event, TraceEvent::Host(coord::trace::HostEvent::Killed { .. }))).count();
        assert_eq!(killed, 1, "{algorithm}: the kill happened");
    }
}

#[test]
fn periodic_kills_down_to_one_robot_still_complete() {
    // The failure experiment of 5.9.1 kills a robot every 250 iterations; a shorter period on
    // a small map kills all but one before coverage ends.
    let terrain = office();
    for algorithm in ALGORITHMS {
        let mut setup = SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts(&terrain, 8));
        setup.faults = FaultSchedule { kills: Vec::new(), every: Some(KillEvery { iterations: 25, seed: 7 }), ..FaultSchedule::default() };
        let outcome = run(&setup);
        let killed = outcome.trace.iter().filter(|r| matches!(r.event, TraceEvent::Host(coord::trace::HostEvent::Killed { .. }))).count();
        assert!(killed >= 3, "{algorithm}: only {killed} kills");
    }
}

#[test]
fn every_robot_sets_goals_and_the_survivors_report_done_or_the_world_stops_first() {
    let terrain = open_10x10();
    for algorithm in ALGORITHMS {
        let setup = SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts(&terrain, 3));
        let outcome = run(&setup);
        for rank in 0..3 {
            let goals = outcome
                .trace
                .iter()
                .filter(|r| r.rank == Some(Rank(rank)) && matches!(r.event, TraceEvent::Coverage(CoverageEvent::GoalSet { .. })))
                .count();
            assert!(goals > 0, "{algorithm}: robot {rank} never set a goal");
        }
    }
}

#[test]
fn yamauchi_with_the_smallest_cell_tie_break_also_completes() {
    let terrain = office();
    let mut setup = SimulationSetup::for_algorithm(Algorithm::Yamauchi, terrain.clone(), starts(&terrain, 3));
    setup.params.yamauchi.tie_break = coord::coverage::yamauchi::TieBreak::Smallest;
    run(&setup);
}
