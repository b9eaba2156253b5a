//! Fixtures shared by the end-to-end tests of the coverage algorithms on the simulated host.

// Not every test file uses every fixture.
#![allow(dead_code, clippy::expect_used)]

use std::path::Path;

use coord::coverage::fast::FastEvent;
use coord::coverage::Rank;
use coord::grid::Cell;
use coord::trace::TraceEvent;
use sim_host::{simulate, EndReason, SimulationOutcome, SimulationSetup};
use world::Terrain;

/// A 10x10 room without obstacles.
pub fn open_10x10() -> Terrain {
    Terrain::from_rows("open-10x10", &[".........."; 10]).expect("a valid open map")
}

/// The shipped office map.
pub fn office() -> Terrain {
    Terrain::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/maps/office.map")).expect("office.map loads")
}

/// The Moving AI room map (64 rooms of 3x3 cells), from the repository's test maps.
pub fn room_32() -> Terrain {
    Terrain::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/maps/room-32-32-4.map")).expect("room-32-32-4.map loads")
}

/// `count` distinct start cells spread evenly, in row-major order, over the largest connected
/// component.
pub fn starts(terrain: &Terrain, count: usize) -> Vec<Cell> {
    let mut cells = terrain.components().into_iter().max_by_key(|c| c.len()).expect("the map has free cells");
    assert!(cells.len() >= count, "not enough free cells");
    cells.sort();
    (0..count).map(|i| cells[i * cells.len() / count]).collect()
}

/// Simulates `setup` and checks that every reachable cell was visited.
pub fn run_to_completion(setup: &SimulationSetup) -> SimulationOutcome {
    let outcome = simulate(setup).expect("the world accepts every command");
    assert_eq!(
        outcome.end,
        EndReason::Completed,
        "{} on {} with {} robots ended {:?} with {} of {} cells visited",
        setup.algorithm,
        setup.terrain.name(),
        setup.starts.len(),
        outcome.end,
        outcome.truth.visited_cells,
        outcome.truth.free_cells
    );
    assert_eq!(outcome.truth.visited_cells, outcome.truth.free_cells);
    outcome
}

/// What a FAST run decided, in order: each token acceptance (seq, round, who) and each target
/// chosen. The token serialises these, so every environment of the host runtime must agree on
/// them (`tests/environments.rs` here, `robot-node/tests/environments.rs` for the live one).
#[derive(Debug, PartialEq, Eq)]
pub enum Decision {
    Accepted { rank: Rank, seq: u64, round: u64 },
    Target { rank: Rank, cell: Option<Cell> },
}

/// The decision `event` of robot `rank` records, if it is one.
pub fn decision(rank: Rank, event: &FastEvent) -> Option<Decision> {
    match event {
        FastEvent::TokenAccepted { seq, round, .. } => Some(Decision::Accepted { rank, seq: *seq, round: *round }),
        FastEvent::TargetSelected { cell, .. } => Some(Decision::Target { rank, cell: *cell }),
        _ => None,
    }
}

/// The decisions of a simulated FAST run, from its trace.
pub fn simulated_decisions(outcome: &SimulationOutcome) -> Vec<Decision> {
    outcome
        .trace
        .iter()
        .filter_map(|r| match (&r.event, r.rank) {
            (TraceEvent::Fast(event), Some(rank)) => decision(rank, event),
            _ => None,
        })
        .collect()
}
