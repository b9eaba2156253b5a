//! `orchestrator simulate` on the shipped configs and on public benchmark maps.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use fleet_tests::*;

const LIMIT: Duration = Duration::from_secs(120);

#[test]
fn every_shipped_config_completes_on_the_simulated_host() {
    let configs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut seen = 0;
    for entry in std::fs::read_dir(&configs).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        seen += 1;
        let out = fresh_out("config");
        let output = orchestrator(&["simulate", path.to_str().unwrap(), "--out", out.to_str().unwrap(), "--json"], LIMIT);
        let metrics = metrics_of(&output);
        assert!(output.status.success(), "{}: {metrics}", path.display());
        assert_eq!(metrics["cells_unvisited"], 0, "{}", path.display());
        for artifact in ["metrics.json", "trace.jsonl", "config.resolved.toml"] {
            assert!(out.join(artifact).is_file(), "{}: no {artifact}", path.display());
        }
        let _ = std::fs::remove_dir_all(&out);
    }
    assert!(seen >= 5, "expected the shipped configs in {}", configs.display());
}

#[test]
fn a_map_with_two_regions_covers_the_one_the_robots_start_in() {
    // room-64-64-16 has two free regions, of 3190 and 458 cells.
    let map = shared_map("room-64-64-16.map");
    let out = fresh_out("two-regions");
    let output =
        orchestrator(&["simulate", "--map", map.to_str().unwrap(), "--robots", "4", "--out", out.to_str().unwrap(), "--json"], LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["free_cells"], 3190);
    assert_eq!(metrics["cells_unreachable"], 458);
    assert_eq!(metrics["cells_unvisited"], 0);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn an_incomplete_run_exits_non_zero_with_partial_metrics() {
    let out = fresh_out("capped");
    let output = orchestrator(&["simulate", "--max-iterations", "20", "--out", out.to_str().unwrap(), "--json"], LIMIT);
    assert_eq!(output.status.code(), Some(1));
    let metrics = metrics_of(&output);
    assert_eq!(metrics["completed"], false);
    assert_eq!(metrics["end_reason"], "max_iterations");
    assert!(metrics["cells_unvisited"].as_u64().unwrap() > 0);
    assert!(out.join("metrics.json").is_file());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("did not complete"), "{stderr}");
    let _ = std::fs::remove_dir_all(&out);
}
