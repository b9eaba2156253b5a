//! Benchmarks of the chapter 6 partition pipeline (thesis 6.6, steps 1-11) on the shipped
//! 1000 m² Hospital plan at its own 0.05 m per cell (900x504 cells), for 5 and 7 robots: every
//! stage of the proposed method on its own, then the proposed method, the KH baseline and the
//! DARP baseline end to end. Run with `cargo bench -p orchestrator --bench partition`;
//! docs/results/benchmarks.md reports one run.
//!
//! A stage is timed alone by cloning a pipeline that has already run every stage before it
//! (`Pipeline` is `Clone` for this), so a sample pays for that one `run_next_stage` call and
//! nothing upstream of it. The benchmark ids are the stage names of metrics.json's `stage_ms`,
//! so the two can be read side by side.
#![allow(clippy::expect_used)]

use std::time::Duration;

use coord::partition::pipeline::{Method, PartitionOutcome, Pipeline, PipelineParams};
use coord::partition::Floor;
use criterion::measurement::WallTime;
use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkGroup, Criterion, SamplingMode};
use orchestrator::partition::config::shipped_plan_dir;
use orchestrator::partition::floor_of;
use world::terrain::RosMap;

/// The team sizes of the thesis's Hospital runs that this bench covers.
const TEAMS: [usize; 2] = [5, 7];

/// The seed `orchestrator simulate --mission partition` uses by default: it draws the compact
/// start (mbcp), the random placements (kh, darp) and seeds the GA.
const SEED: u64 = 1;

/// The update caps DARP is timed at (see [`darp_capped`]).
const DARP_CAPS: [usize; 2] = [100, 200];

/// The Hospital plan as `simulate --mission partition --map hospital` loads it: the ROS map at
/// its own resolution, one pixel per cell.
fn hospital() -> Floor {
    let path = shipped_plan_dir().join("hospital.yaml");
    let map = RosMap::load(&path).expect("the shipped Hospital plan loads");
    let terrain = map.to_terrain(1).expect("the Hospital plan fits a terrain");
    floor_of(&terrain, map.yaml().resolution).expect("the Hospital plan has free cells")
}

fn pipeline(floor: &Floor, method: Method, robots: usize, params: PipelineParams) -> Pipeline {
    Pipeline::new(floor, method, robots, SEED, params).expect("the Hospital plan takes this team")
}

/// DARP with its updates capped at `iterations`. On this plan DARP does not meet its tolerance
/// within its default 10 000 updates, so a full run is 10 000 updates of the same cost: about
/// a minute at 5 robots and a minute and a half at 7 on the 2-core machine, too long for ten
/// criterion samples. Two caps give the fixed cost and the cost per update, from which a full
/// run follows (docs/results/benchmarks.md checks that against one full run). Coarsening the
/// floor to 0.1 m does not help: DARP works on its own 0.25 m blocks whatever the floor's
/// cell, and the updates, not the floor, are what cost.
fn darp_capped(iterations: usize) -> PipelineParams {
    let mut params = PipelineParams::default();
    params.darp.max_iterations = iterations;
    params
}

/// Runs every remaining stage and takes the outcome: what a whole run costs after `new`.
fn run_to_end(mut pipeline: Pipeline) -> PartitionOutcome {
    while pipeline.run_next_stage().expect("the stage runs").is_some() {}
    pipeline.finish().expect("every stage ran")
}

/// A group with few samples in flat mode: the slowest stages take seconds per run, and
/// criterion's default (100 samples, linearly growing iteration counts) would take many
/// minutes on the 2-core machine.
fn group<'a>(c: &'a mut Criterion, name: String) -> BenchmarkGroup<'a, WallTime> {
    let mut group = c.benchmark_group(name);
    group
        .sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    group
}

fn stages(c: &mut Criterion) {
    let floor = hospital();
    for robots in TEAMS {
        let mut group = group(c, format!("partition_hospital_{robots}_robots"));
        // `before` has run every stage ahead of `stage`; each batch clones it.
        let mut before = pipeline(&floor, Method::Mbcp, robots, PipelineParams::default());
        for &stage in Method::Mbcp.stages() {
            group.bench_function(stage.name(), |b| {
                b.iter_batched(
                    || before.clone(),
                    |mut p| {
                        let ran = p.run_next_stage().expect("the stage runs");
                        assert_eq!(ran, Some(stage), "the clone is one stage short of {}", stage.name());
                        p
                    },
                    BatchSize::LargeInput,
                )
            });
            before.run_next_stage().expect("the stage runs");
        }
        // End to end: `Pipeline::new` (the largest component, the start cells) to `finish`.
        for method in [Method::Mbcp, Method::Kh] {
            group.bench_function(format!("{}_end_to_end", method.name()), |b| {
                b.iter(|| run_to_end(pipeline(&floor, method, robots, PipelineParams::default())))
            });
        }
        for iterations in DARP_CAPS {
            group.bench_function(format!("darp_end_to_end_{iterations}_iterations"), |b| {
                b.iter(|| {
                    let outcome = run_to_end(pipeline(&floor, Method::Darp, robots, darp_capped(iterations)));
                    assert_eq!(outcome.report.darp_iterations, Some(iterations), "DARP stopped early: time a full run instead");
                    outcome
                })
            });
        }
        group.finish();
    }
}

criterion_group!(benches, stages);
criterion_main!(benches);
