//! FAST at scale: whole simulated missions on open maps from 50x50 to 1000x1000 with a team of
//! ten, reported per move (criterion's throughput: one element is one move), so that a cost per
//! critical section that grows with the map shows up as a time per move that grows with it.
//!
//! The larger maps are capped by iterations (a 1000x1000 mission is about 100 000 of them); the
//! cap keeps the robots in the same phase on every map, sweeping north from the south edge.
//! Run with `cargo bench -p sim-host --bench fast_scale`; docs/results/benchmarks.md ("FAST at
//! scale") has the numbers.
#![allow(clippy::expect_used)]

use std::time::Duration;

use coord::coverage::node::Algorithm;
use coord::grid::Cell;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use sim_host::{simulate, SimulationSetup};
use world::Terrain;

const ROBOTS: u16 = 10;

/// Map sides, each with its iteration cap (`None`: the whole mission).
const SIDES: [(u16, Option<u64>); 6] = [(50, None), (100, None), (100, Some(200)), (200, Some(200)), (500, Some(200)), (1000, Some(200))];

fn open_terrain(side: u16) -> Terrain {
    let rows: Vec<String> = (0..side).map(|_| ".".repeat(usize::from(side))).collect();
    let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
    Terrain::from_rows("open", &rows).expect("an open square is a valid terrain")
}

fn setup(side: u16, cap: Option<u64>) -> SimulationSetup {
    // Evenly spread along the south edge, as in the fleet benchmark.
    let starts = (0..ROBOTS).map(|i| Cell::new(side - 1, i * (side / ROBOTS))).collect();
    let mut setup = SimulationSetup::for_algorithm(Algorithm::Fast, open_terrain(side), starts);
    setup.max_iterations = cap.unwrap_or(1_000_000);
    setup.max_virtual_ms = u64::MAX / 2;
    setup
}

fn missions(c: &mut Criterion) {
    let mut group = c.benchmark_group("fast_scale");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(5));
    for (side, cap) in SIDES {
        let s = setup(side, cap);
        // One run outside the timing, for the move count the throughput is taken over.
        let moves = simulate(&s).expect("simulation runs").truth.total_moves;
        group.throughput(Throughput::Elements(moves));
        let name = match cap {
            Some(cap) => format!("open_{side}x{side}_{ROBOTS}_robots_{cap}_iterations"),
            None => format!("open_{side}x{side}_{ROBOTS}_robots_complete"),
        };
        group.bench_function(name, |b| b.iter(|| simulate(&s).expect("simulation runs")));
    }
    group.finish();
}

criterion_group!(benches, missions);
criterion_main!(benches);
