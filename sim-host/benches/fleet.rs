//! Benchmarks of the simulated host: how long one whole FAST mission takes, and how that grows
//! with the map. Run with `cargo bench -p sim-host`; docs/results/benchmarks.md reports ratios
//! taken in one run.
#![allow(clippy::expect_used)]

use coord::coverage::node::Algorithm;
use coord::grid::Cell;
use criterion::{criterion_group, criterion_main, Criterion};
use sim_host::{simulate, FaultSchedule, Kill, SimulationSetup};
use world::Terrain;

fn open_terrain(side: usize) -> Terrain {
    let rows: Vec<String> = (0..side).map(|_| ".".repeat(side)).collect();
    let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
    Terrain::from_rows("open", &rows).expect("an open square is a valid terrain")
}

fn setup(terrain: Terrain, robots: u16, faults: FaultSchedule) -> SimulationSetup {
    let side = terrain.size().width;
    let starts = (0..robots).map(|i| Cell::new(side - 1, i * (side / robots))).collect();
    let mut setup = SimulationSetup::for_algorithm(Algorithm::Fast, terrain, starts);
    setup.faults = faults;
    setup.max_iterations = 1_000_000;
    setup.max_virtual_ms = u64::MAX / 2;
    setup
}

fn missions(c: &mut Criterion) {
    let mut group = c.benchmark_group("fast_mission");
    group.sample_size(10);
    for side in [25usize, 50, 100] {
        let s = setup(open_terrain(side), 4, FaultSchedule::default());
        group.bench_function(format!("open_{side}x{side}_4_robots"), |b| b.iter(|| simulate(&s).expect("simulation runs")));
    }
    let with_kill = setup(
        open_terrain(50),
        4,
        FaultSchedule {
            kills: vec![Kill { rank: coord::coverage::Rank(1), at_iteration: 100, while_holding_token: false }],
            every: None,
            ..FaultSchedule::default()
        },
    );
    group.bench_function("open_50x50_4_robots_one_kill", |b| b.iter(|| simulate(&with_kill).expect("simulation runs")));
    group.finish();
}

criterion_group!(benches, missions);
criterion_main!(benches);
