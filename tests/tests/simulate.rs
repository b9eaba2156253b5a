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
    let map = test_map("room-64-64-16.map");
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

/// The fault grammar of `run` and `simulate` on a sweep: an experiment's `[faults]` table (as a
/// run config's) and the flags (`--kill`, `--freeze`, `--restart`, which replace the table's
/// schedule, as on `simulate`) apply to every run, and each case equals `orchestrator simulate`
/// with the same faults; a schedule that names a rank outside a team is an error of the sweep
/// (exit 2) naming it, before anything runs.
#[test]
fn a_sweep_applies_the_fault_grammar_to_every_run_as_simulate_does() {
    let out = fresh_out("sweep-fault-grammar");
    std::fs::create_dir_all(&out).unwrap();
    let faults = "[faults]\nfreeze = [\"3@50+40\"]\nrestart = [\"1@20\"]\n";
    let experiment = out.join("faults.toml");
    std::fs::write(&experiment, format!("maps = [\"office\"]\nalgorithms = [\"fast\"]\nrobots = [4]\nseeds = 2\n\n{faults}")).unwrap();
    let config = out.join("case.toml");
    std::fs::write(&config, faults).unwrap();
    // (flags, faults applied, failures) per sweep: the table's freeze and restart; then a kill
    // flag, which replaces them.
    let kill = ["--kill", "2@40:token"];
    for (label, flags, applied, failures) in [("table", &[][..], "2", "0"), ("flags", &kill[..], "1", "1")] {
        let sweep_out = out.join(label);
        let mut args = vec!["sweep", experiment.to_str().unwrap(), "--out", sweep_out.to_str().unwrap()];
        args.extend(flags);
        let output = orchestrator(&args, LIMIT);
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        let csv = std::fs::read_to_string(sweep_out.join("runs.csv")).unwrap();
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let column = |name: &str| header.iter().position(|c| *c == name).unwrap();
        let rows: Vec<Vec<String>> = lines.map(|line| line.split(',').map(str::to_owned).collect()).collect();
        assert_eq!(rows.len(), 2);
        for (index, row) in rows.iter().enumerate() {
            assert_eq!(row[column("faults_count")], applied, "{label}: {row:?}");
            assert_eq!(row[column("failures_count")], failures, "{label}: {row:?}");
            assert_eq!(row[column("cells_unvisited")], "0", "{label}: {row:?}");
            let alone = out.join(format!("{label}-alone-{index}"));
            let seed = (index + 1).to_string();
            let mut args = vec!["simulate", config.to_str().unwrap(), "--map", "office", "--algorithm", "fast", "--robots", "4"];
            args.extend(["--seed", &seed]);
            args.extend(flags);
            args.extend(["--out", alone.to_str().unwrap(), "--json"]);
            let output = orchestrator(&args, LIMIT);
            let metrics = metrics_of(&output);
            assert!(output.status.success(), "{metrics}");
            assert_eq!(row[column("iterations")], metrics["iterations"].to_string(), "{label}, seed {seed}");
            assert_eq!(row[column("total_moves")], metrics["total_moves"].to_string(), "{label}, seed {seed}");
        }
        let report = std::fs::read_to_string(sweep_out.join("report.md")).unwrap();
        let setting = if flags.is_empty() { "- failures: freeze 3@50+40; restart 1@20" } else { "- failures: kill 2@40:token\n" };
        assert!(report.contains(setting), "{report}");
    }

    let refused_out = out.join("refused");
    let refused = orchestrator(
        &[
            "sweep",
            "--maps",
            "office",
            "--algorithms",
            "fast",
            "--robots",
            "2,4",
            "--seeds",
            "1",
            "--restart",
            "3@20",
            "--out",
            refused_out.to_str().unwrap(),
        ],
        LIMIT,
    );
    assert_eq!(refused.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("2 robots") && stderr.contains("rank 3"), "{stderr}");
    assert!(!refused_out.join("runs.csv").exists());
    let formation =
        orchestrator(&["sweep", "--mission", "formation", "--restart", "1@20", "--out", out.join("formation").to_str().unwrap()], LIMIT);
    assert_eq!(formation.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&formation.stderr).contains("--restart"));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_formation_sweep_writes_the_thesis_tables_and_plots() {
    let out = fresh_out("formation-sweep");
    let args = ["sweep", "--mission", "formation", "--robots", "4", "--diameters", "1", "--seeds", "2", "--out", out.to_str().unwrap()];
    let output = orchestrator(&args, LIMIT);
    assert_eq!(output.status.code(), Some(0), "{}", String::from_utf8_lossy(&output.stderr));
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for column in ["algorithm", "activation_probability", "placement", "diameter_m", "seed", "converged", "total_activations", "max_time_s"]
    {
        assert!(header.contains(&column), "runs.csv lacks {column}: {header:?}");
    }
    // 3 placements x 2 seeds x (STATE + DK at 4 P_r).
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 3 * 2 * 5, "{csv}");
    assert_eq!(rows.iter().filter(|r| r.starts_with("state,,")).count(), 6, "STATE runs once per placement and seed, without a P_r");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["cells"].as_array().unwrap().len(), 3 * 5, "{summary}");
    let comparisons = summary["comparisons"].as_array().unwrap();
    // 3 placements x 4 P_r x 2 metrics.
    assert_eq!(comparisons.len(), 24, "{summary}");
    for comparison in comparisons {
        assert_eq!((comparison["a"].as_str(), comparison["b"].as_str(), comparison["n"].as_u64()), (Some("state"), Some("dk"), Some(2)));
        let (a, b) = (comparison["mean_a"].as_f64().unwrap(), comparison["mean_b"].as_f64().unwrap());
        assert!((comparison["improvement_pct"].as_f64().unwrap() - 100.0 * (b - a) / b).abs() < 1e-9, "{comparison}");
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "## (a) Total_activations and MAX_TIME per configuration",
        "(the form of Tables 3.1-3.3)",
        "| Placement | dk P_r=0 activations | dk P_r=0 time |",
        "### Activations (Table 3.4 form)",
        "### Time (Table 3.5 form)",
        "## (d) Failed or unconverged runs\n\nNone.",
    ] {
        assert!(report.contains(needle), "report.md lacks {needle:?}:\n{report}");
    }
    for plot in ["activations-n4-d1m.svg", "time-n4-d1m.svg", "trajectory-state-worst-n4-d1m.svg", "trajectory-dk-p0.5-worst-n4-d1m.svg"] {
        let svg = std::fs::read_to_string(out.join("plots").join(plot)).unwrap();
        assert!(svg.starts_with("<?xml") && svg.trim_end().ends_with("</svg>"), "{plot}");
    }
    assert!(!out.join("problems.txt").exists());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn an_unconverged_formation_sweep_exits_1_naming_the_runs_and_their_commands() {
    let out = fresh_out("formation-sweep-capped");
    let experiment = out.with_extension("toml");
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    std::fs::write(&experiment, "mission = \"formation\"\nalgorithms = [\"dk\"]\nactivation_probabilities = [1]\nplacements = [\"worst\"]\nrobots = [5]\ndiameters = [1]\nseeds = 1\nmax_activations = 5\n").unwrap();
    let output = orchestrator(&["sweep", experiment.to_str().unwrap(), "--out", out.to_str().unwrap()], LIMIT);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    let command = "orchestrator simulate --mission formation --algorithm dk --activation-probability 1 --robots 5 --placement worst --diameter 1 --seed 1 --max-activations 5";
    assert!(stderr.contains("did not converge (max_activations") && stderr.contains(command), "{stderr}");
    let problems = std::fs::read_to_string(out.join("problems.txt")).unwrap();
    assert_eq!(problems.lines().count(), 1, "{problems}");
    assert!(std::fs::read_to_string(out.join("report.md")).unwrap().contains(command));
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_file(&experiment);
}

/// `--trace` decides only what `trace.jsonl` holds: the metrics (tallied from every record as the
/// run makes them) are the same at every level, `events` is the full trace without its per-step
/// records, and `none` writes no file.
#[test]
fn the_trace_level_changes_the_file_and_never_the_metrics() {
    let run = |level: &str| {
        let out = fresh_out(&format!("trace-{level}"));
        let args =
            ["simulate", "--map", "office", "--robots", "4", "--kill", "1@40", "--trace", level, "--out", out.to_str().unwrap(), "--json"];
        let output = orchestrator(&args, LIMIT);
        assert!(output.status.success(), "{level}: {}", String::from_utf8_lossy(&output.stderr));
        let mut metrics = metrics_of(&output);
        metrics.as_object_mut().unwrap().remove("wall_ms");
        (out, metrics)
    };
    let (full_out, full) = run("full");
    assert_eq!(full["failures"].as_array().unwrap().len(), 1, "{full}");
    assert!(full["recovery_ms"][0].as_u64().is_some(), "the kill is recovered from: {full}");
    let full_trace = read_trace(&full_out);
    let (events_out, events) = run("events");
    assert_eq!(events, full);
    let kept: Vec<_> = full_trace.iter().filter(|r| !r.is_per_step()).cloned().collect();
    assert!(kept.len() < full_trace.len() / 10, "{} of {} records kept", kept.len(), full_trace.len());
    assert_eq!(read_trace(&events_out), kept);
    let (none_out, none) = run("none");
    assert_eq!(none, full);
    assert!(!none_out.join("trace.jsonl").exists());
    assert!(none_out.join("metrics.json").is_file());
    for out in [full_out, events_out, none_out] {
        let _ = std::fs::remove_dir_all(&out);
    }
}

/// A generated open 1000x1000 map (a million free cells) with a small team, capped: the mission
/// sets up and runs its first iterations within seconds, its cost per step independent of the
/// map. (The largest benchmark maps, Berlin_1_256 and den312d, are covered whole in
/// `coverage_suite`.)
#[test]
fn a_million_cell_map_runs_capped_within_seconds() {
    let out = fresh_out("open-1000");
    std::fs::create_dir_all(&out).unwrap();
    let map = out.join("open-1000.map");
    let row = ".".repeat(1000);
    let mut text = String::from("type octile\nheight 1000\nwidth 1000\nmap\n");
    for _ in 0..1000 {
        text.push_str(&row);
        text.push('\n');
    }
    std::fs::write(&map, text).unwrap();
    let args = [
        "simulate",
        "--map",
        map.to_str().unwrap(),
        "--robots",
        "4",
        "--max-iterations",
        "30",
        "--trace",
        "events",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    let output = orchestrator(&args, LIMIT);
    assert_eq!(output.status.code(), Some(1), "capped, so incomplete: {}", String::from_utf8_lossy(&output.stderr));
    let metrics = metrics_of(&output);
    assert_eq!(metrics["end_reason"], "max_iterations");
    assert_eq!(metrics["free_cells"], 1_000_000);
    assert!(metrics["total_moves"].as_u64().unwrap() >= 4 * 25, "{metrics}");
    let _ = std::fs::remove_dir_all(&out);
}
