//! Formation at scale: STATE and DK (P_r = 0.5) on the simulated host from 10 to 1000 robots,
//! reported per activation (criterion's throughput: one element is one activation cycle, silent
//! ones included), so that a cost per activation that grows with the team shows up as a rate
//! that falls with it.
//!
//! Each team starts from a seeded placement on a circle of `0.09 m` of diameter per robot (three
//! body widths between neighbours once uniform, as in configs/experiments/formation-scale.toml;
//! 90 m for 1000 robots): STATE from the random placement (robots on the circle), DK from the
//! scattered one (robots inside the disc, so that `phi_circle` and the Voronoi cells are
//! exercised: from the random placement, a large DK team passes the convergence test at once,
//! since the test's 0.02 rad exceeds the uniform gap of 1000 robots). Teams from 300 robots up
//! are capped by activations, so that a sample stays within seconds. Run with
//! `cargo bench -p sim-host --bench formation_scale`; docs/results/benchmarks.md ("Formation at
//! scale") has the numbers.
//!
//! The group `formation_geometry` times the two per-look computations whose cost grows with the
//! team, on DK's scattered placement: a Voronoi cell by each candidate search (every generator,
//! or the grid), and the SEC with a fresh shuffle or the kept one; both give the same results to
//! the bit (the coord unit tests check it), so only the time differs. Filter with
//! `cargo bench -p sim-host --bench formation_scale -- formation_geometry`.
#![allow(clippy::expect_used)]

use std::time::Duration;

use coord::formation::geometry::{smallest_enclosing_circle, voronoi_cell, Point, SecShuffle};
use coord::formation::node::FormationAlgorithm;
use coord::formation::placement::{place, Placement};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim_host::formation::{simulate_formation, FormationSimulation};

/// Team sizes, each with its activation cap (`None`: until converged), for STATE and for DK.
const TEAMS: [(usize, Option<u64>, Option<u64>); 5] =
    [(10, None, None), (30, None, None), (100, None, None), (300, Some(20_000), None), (1000, Some(20_000), Some(5_000))];

fn setup(algorithm: FormationAlgorithm, robots: usize, cap: Option<u64>) -> FormationSimulation {
    let placement = if algorithm == FormationAlgorithm::Dk { Placement::Scattered } else { Placement::Random };
    let starts = place(placement, robots, 0.09 * robots as f64, 1).expect("the circle has room for the team");
    let mut setup = FormationSimulation::new(algorithm, starts);
    setup.activation_probability = 0.5;
    setup.max_activations = cap.unwrap_or(5_000_000);
    setup.max_time_s = 1e9;
    setup
}

fn missions(c: &mut Criterion) {
    let mut group = c.benchmark_group("formation_scale");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(5));
    for algorithm in [FormationAlgorithm::State, FormationAlgorithm::Dk] {
        for (robots, state_cap, dk_cap) in TEAMS {
            let cap = if algorithm == FormationAlgorithm::Dk { dk_cap } else { state_cap };
            let s = setup(algorithm, robots, cap);
            // One run outside the timing, for the activation count the throughput is taken over.
            let activations = simulate_formation(&s).expect("simulation runs").total_activations();
            group.throughput(Throughput::Elements(activations));
            let name = match cap {
                Some(cap) => format!("{}_{robots}_robots_{cap}_activations", algorithm.name()),
                None => format!("{}_{robots}_robots_converged", algorithm.name()),
            };
            group.bench_function(name, |b| b.iter(|| simulate_formation(&s).expect("simulation runs")));
        }
    }
    group.finish();
}

fn geometry(c: &mut Criterion) {
    let mut group = c.benchmark_group("formation_geometry");
    group.sample_size(20).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    for robots in [100usize, 300, 1000] {
        let points: Vec<Point> = place(Placement::Scattered, robots, 0.09 * robots as f64, 1)
            .expect("the circle has room for the team")
            .into_iter()
            .map(|(_, p)| p)
            .collect();
        let sec = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(0x5EC)).expect("a SEC");
        // Every robot's cell once: one element is one cell.
        group.throughput(Throughput::Elements(robots as u64));
        group.bench_function(format!("voronoi_every_generator_{robots}_robots"), |b| {
            b.iter(|| (0..robots).map(|i| voronoi_cell(&points, i, &sec).expect("a cell").len()).sum::<usize>())
        });
        group.throughput(Throughput::Elements(1));
        group.bench_function(format!("sec_fresh_shuffle_{robots}_robots"), |b| {
            b.iter(|| smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(0x5EC)).expect("a SEC"))
        });
        let mut kept = SecShuffle::new(0x5EC);
        group.bench_function(format!("sec_kept_shuffle_{robots}_robots"), |b| {
            b.iter(|| kept.smallest_enclosing_circle(&points).expect("a SEC"))
        });
    }
    group.finish();
}

criterion_group!(benches, missions, geometry);
criterion_main!(benches);
