//! Every coverage algorithm completes on every shipped map and every benchmark map in
//! `tests/data/maps/`, on the simulated host. This is the sample that
//! keeps `cargo test` to minutes: team sizes 1, 4 and 10 with one seed; the 256x256 Berlin map
//! and the project's ROS floor plan with FAST only. The full matrix is `scripts/coverage-matrix.sh` (docs/results/coverage.md).
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use fleet_tests::*;
use orchestrator::sweep::run::{self, ExperimentFile, SweepFlags};

fn sweep(maps: Vec<String>, algorithms: &[&str], robots: Vec<u16>, cell_size: Option<f64>, label: &str) -> run::SweepOutcome {
    let out = fresh_out(label);
    let file = ExperimentFile { cell_size, ..ExperimentFile::default() };
    let flags = SweepFlags {
        maps: Some(maps),
        algorithms: Some(algorithms.iter().map(|a| a.to_string()).collect()),
        robots: Some(robots),
        seeds: Some(orchestrator::command_line::Seeds::Count(1)),
        out: Some(out.clone()),
        ..SweepFlags::default()
    };
    let experiment = run::resolve(Some((std::path::Path::new("test.toml"), file)), &flags).unwrap();
    let outcome = run::run(&experiment).unwrap();
    for artifact in ["runs.csv", "report.md", "summary.json"] {
        assert!(out.join(artifact).is_file(), "{label}: no {artifact}");
    }
    let _ = std::fs::remove_dir_all(&out);
    outcome
}

const ALL: [&str; 8] = ["yamauchi", "burgard", "puig", "cac", "bsa", "bsa-cm", "bsa-cmi", "fast"];

fn assert_all_complete(outcome: &run::SweepOutcome, expected_runs: usize) {
    assert_eq!(outcome.rows.len(), expected_runs);
    assert!(outcome.problems.is_empty(), "{} runs went wrong:\n{}", outcome.problems.len(), outcome.problems.join("\n"));
    assert!(outcome.rows.iter().all(|r| r.completed && r.failed.is_none()));
}

#[test]
fn every_algorithm_completes_on_every_shipped_map() {
    let maps: Vec<String> =
        ["free-world", "outdoor", "office", "tiny-rooms", "circular-maze", "bar-maze", "living-room"].map(String::from).to_vec();
    let outcome = sweep(maps.clone(), &ALL, vec![1, 4, 10], None, "suite-shipped");
    assert_all_complete(&outcome, maps.len() * ALL.len() * 3);
}

#[test]
fn every_algorithm_completes_on_the_public_benchmark_maps() {
    let maps: Vec<String> = ["room-32-32-4.map", "maze-32-32-2.map", "random-32-32-10.map", "den312d.map", "room-64-64-16.map"]
        .iter()
        .map(|m| test_map(m).display().to_string())
        .collect();
    let outcome = sweep(maps.clone(), &ALL, vec![1, 4, 10], None, "suite-public");
    assert_all_complete(&outcome, maps.len() * ALL.len() * 3);
}

#[test]
fn fast_covers_the_berlin_city_map_and_a_ros_floor_plan() {
    let berlin = sweep(vec![test_map("Berlin_1_256.map").display().to_string()], &["fast"], vec![10], None, "suite-berlin");
    assert_all_complete(&berlin, 1);
    // The project's floor plan (ROS map_server YAML + PNG) at 0.05 m per pixel, in 0.5 m
    // robot-footprint cells: the loader classifies free, unknown and occupied pixels, and the
    // downsampling must keep every door passable for the run to complete.
    let plan = test_map("floor_plan.yaml");
    let cells = orchestrator::maps::load(&plan.display().to_string(), Some(0.5)).unwrap();
    assert_eq!((cells.size().width, cells.size().height), (42, 30), "10x10-pixel cells of the 420x300 plan");
    assert_eq!(cells.components().len(), 1, "every room reachable through its doors at 0.5 m cells");
    let ros = sweep(vec![plan.display().to_string()], &["fast"], vec![4], Some(0.5), "suite-ros");
    assert_all_complete(&ros, 1);
}
