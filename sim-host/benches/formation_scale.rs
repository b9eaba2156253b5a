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
#![allow(clippy::expect_used)]

use std::time::Duration;

use coord::formation::node::FormationAlgorithm;
use coord::formation::placement::{place, Placement};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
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

criterion_group!(benches, missions);
criterion_main!(benches);
