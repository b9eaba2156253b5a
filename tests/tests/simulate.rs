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

#[test]
fn a_sweep_writes_its_tables_comparisons_and_plots() {
    let out = fresh_out("sweep-cli");
    let out_s = out.to_str().unwrap();
    let args = [
        "sweep",
        "--maps",
        "tiny-rooms,bar-maze",
        "--algorithms",
        "fast,cac,bsa-cmi",
        "--robots",
        "2,3",
        "--seeds",
        "3",
        "--compare",
        "fast:cac",
        "--compare",
        "bsa-cmi:fast",
        "--out",
        out_s,
    ];
    let output = orchestrator(&args, LIMIT);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for column in ["algorithm", "map", "robots", "seed", "iterations", "redundancy_pct", "largest_region_pct_50", "error"] {
        assert!(header.contains(&column), "runs.csv lacks {column}: {header:?}");
    }
    assert_eq!(lines.count(), 2 * 3 * 2 * 3, "one row per run");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let entries = summary.as_array().unwrap();
    // 2 maps x 2 team sizes x 2 metrics x 2 comparisons.
    assert_eq!(entries.len(), 16, "{summary}");
    for entry in entries {
        for key in ["map", "robots", "metric", "a", "b", "mean_a", "mean_b", "improvement_pct", "p_value", "n"] {
            assert!(entry.get(key).is_some(), "summary entry lacks {key}: {entry}");
        }
        assert_eq!(entry["n"], 3);
        let (a, b) = (entry["mean_a"].as_f64().unwrap(), entry["mean_b"].as_f64().unwrap());
        let improvement = entry["improvement_pct"].as_f64().unwrap();
        assert!((improvement - 100.0 * (b - a) / b).abs() < 1e-9, "{entry}");
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("fast vs. cac") && report.contains("bsa-cmi vs. fast"), "{report}");
    for plot in ["tiny-rooms-iterations.svg", "tiny-rooms-redundancy.svg", "bar-maze-iterations.svg"] {
        let svg = std::fs::read_to_string(out.join("plots").join(plot)).unwrap();
        assert!(svg.starts_with("<svg") || svg.starts_with("<?xml"), "{plot}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_failure_sweep_kills_robots_until_one_is_left() {
    let out = fresh_out("sweep-failures");
    let args = [
        "sweep",
        "--maps",
        "office",
        "--algorithms",
        "fast,burgard,yamauchi",
        "--robots",
        "4",
        "--seeds",
        "2",
        "--failures",
        "kill-every:100",
        "--out",
        out.to_str().unwrap(),
    ];
    let output = orchestrator(&args, LIMIT);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let iterations = header.iter().position(|c| *c == "iterations").unwrap();
    let failures = header.iter().position(|c| *c == "failures_count").unwrap();
    let mut runs = 0;
    for line in lines {
        let fields: Vec<&str> = line.split(',').collect();
        // Kills at iterations 100, 200 and 300 leave one of the four robots alive; every run on
        // office lasts longer than that, so each saw exactly three failures.
        let its: u64 = fields[iterations].parse().unwrap();
        assert!(its > 300, "{line}");
        assert_eq!(fields[failures], "3", "{line}");
        runs += 1;
    }
    assert_eq!(runs, 6);
    let _ = std::fs::remove_dir_all(&out);
}
