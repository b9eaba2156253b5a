//! The command line a new user meets: `--help` lists the closed value sets and the shipped maps,
//! flags a verb would ignore are errors, a run's `config.resolved.toml` reproduces it, a run
//! replaces an earlier run in its directory, the demo takes other team sizes and the formation
//! mission, and a ROS map's frame reaches metrics.json.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::time::Duration;

use fleet_tests::*;

const LIMIT: Duration = Duration::from_secs(180);

fn stderr_of(output: &std::process::Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

fn exits_2_with(args: &[&str], needle: &str) {
    let output = orchestrator(args, LIMIT);
    let stderr = stderr_of(&output);
    assert_eq!(output.status.code(), Some(2), "{args:?}: expected exit 2, stderr:\n{stderr}");
    assert!(!stderr.contains("panicked"), "{args:?} panicked:\n{stderr}");
    assert!(stderr.contains(needle), "{args:?}: expected {needle:?} in:\n{stderr}");
}

/// metrics.json without its wall-clock fields (`wall_ms`; a partition's `stage_ms` timings).
fn metrics_without_wall_clock(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("metrics.json")).unwrap_or_else(|e| panic!("{}: {e}", out.display()));
    let mut metrics: serde_json::Value = serde_json::from_str(&text).unwrap();
    let object = metrics.as_object_mut().unwrap();
    object.remove("wall_ms");
    object.remove("stage_ms");
    metrics
}

#[test]
fn help_lists_the_closed_value_sets_and_every_shipped_map() {
    let output = orchestrator(&["simulate", "--help"], LIMIT);
    assert!(output.status.success());
    let help = String::from_utf8_lossy(&output.stdout).replace('\n', " ");
    let help: String = help.split_whitespace().collect::<Vec<_>>().join(" ");
    for values in [
        "coverage, formation, partition",
        "yamauchi, burgard, puig, cac, bsa, bsa-cm, bsa-cmi, fast, state, dk, leader, token, mbcp, kh, darp",
        "best, random, worst, scattered",
        "truth, camera",
        "full, events, none",
    ] {
        assert!(help.contains(values), "--help does not list {values:?}:\n{help}");
    }
    for map in orchestrator::maps::shipped_names() {
        assert!(help.contains(map), "--help does not name the shipped map {map}");
    }
    for plan in orchestrator::partition::config::SHIPPED_PLANS {
        assert!(help.contains(plan), "--help does not name the shipped partition plan {plan}");
    }
    let run = String::from_utf8_lossy(&orchestrator(&["run", "--help"], LIMIT).stdout).into_owned();
    assert!(run.contains("iceoryx2, tcp"), "{run}");
    let sweep = String::from_utf8_lossy(&orchestrator(&["sweep", "--help"], LIMIT).stdout).into_owned();
    assert!(sweep.contains("FIRST..LAST"), "{sweep}");
}

#[test]
fn flags_a_verb_would_ignore_and_bad_values_exit_2_naming_them() {
    exits_2_with(&["simulate", "--transport", "tcp"], "--transport does not apply");
    exits_2_with(&["simulate", "--bind", "0.0.0.0"], "--bind does not apply");
    exits_2_with(&["simulate", "--mission", "formation", "--timeout", "5"], "--timeout does not apply");
    exits_2_with(&["simulate", "--localization", "camera"], "--localization does not apply");
    exits_2_with(&["simulate", "--mission", "partition", "--trace", "none"], "--trace does not apply");
    exits_2_with(&["check", "--mission", "partition"], "`check` gates");
    exits_2_with(&["simulate", "--mission", "patrol"], "patrol");
    exits_2_with(&["simulate", "--algorithm", "fats"], "fats");
    exits_2_with(&["simulate", "--mission", "formation", "--placement", "sideways"], "sideways");
    exits_2_with(&["simulate", "--trace", "some"], "some");
    for (seeds, needle) in [("0", "count of 0"), ("9..3", "9..3"), ("1,x", "\"x\""), ("2,2", "listed twice")] {
        exits_2_with(&["sweep", "--seeds", seeds, "--out", fresh_out("bad-seeds").to_str().unwrap()], needle);
    }
}

#[test]
fn a_resolved_config_reproduces_the_run_it_came_from() {
    let cases: [(&str, Vec<&str>); 3] = [
        (
            "coverage",
            vec!["--map", "tiny-rooms", "--robots", "3", "--seed", "5", "--kill", "1@4", "--freeze", "2@0.05s+30", "--trace", "events"],
        ),
        ("formation", vec!["--mission", "formation", "--algorithm", "dk", "--robots", "4", "--seed", "3", "--kill", "1@converged"]),
        ("partition", vec!["--mission", "partition", "--algorithm", "kh", "--map", "office", "--robots", "4", "--seed", "2"]),
    ];
    for (mission, flags) in cases {
        let first = fresh_out(&format!("reproduce-{mission}"));
        let mut args = vec!["simulate"];
        args.extend(&flags);
        args.extend(["--out", first.to_str().unwrap(), "--json"]);
        let output = orchestrator(&args, LIMIT);
        assert!(output.status.success(), "{mission}: {}", stderr_of(&output));
        let resolved = first.join("config.resolved.toml");
        let again = fresh_out(&format!("reproduced-{mission}"));
        let output = orchestrator(&["simulate", resolved.to_str().unwrap(), "--out", again.to_str().unwrap(), "--json"], LIMIT);
        assert!(output.status.success(), "{mission}: the resolved config did not run: {}", stderr_of(&output));
        assert_eq!(metrics_without_wall_clock(&again), metrics_without_wall_clock(&first), "{mission}");
        // The run it reproduces is not replaced by it.
        exits_2_with(&["simulate", resolved.to_str().unwrap()], "--out NEW_DIR");
        assert!(first.join("metrics.json").is_file());
        let _ = std::fs::remove_dir_all(&first);
        let _ = std::fs::remove_dir_all(&again);
    }
}

#[test]
fn a_run_replaces_an_earlier_run_and_keeps_other_files() {
    let out = fresh_out("replace");
    let out_s = out.to_str().unwrap();
    let output = orchestrator(&["simulate", "--map", "tiny-rooms", "--robots", "4", "--out", out_s], LIMIT);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    std::fs::create_dir_all(out.join("logs")).unwrap();
    std::fs::write(out.join("logs/robot-3.log"), "an earlier run's log\n").unwrap();
    std::fs::write(out.join("notes.txt"), "mine\n").unwrap();
    let output = orchestrator(&["simulate", "--map", "tiny-rooms", "--robots", "2", "--trace", "none", "--out", out_s], LIMIT);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(!out.join("logs").exists(), "a stale log survived the new run");
    assert!(!out.join("trace.jsonl").exists(), "the earlier run's trace survived a run that writes none");
    assert_eq!(metrics_without_wall_clock(&out)["robots"], 2);
    assert_eq!(std::fs::read_to_string(out.join("notes.txt")).unwrap(), "mine\n", "a file the run did not write was touched");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_ros_map_reports_its_frame_and_the_starts_in_metres() {
    let plan = test_map("floor_plan.yaml");
    let out = fresh_out("ros-frame");
    let output =
        orchestrator(&["simulate", "--map", plan.to_str().unwrap(), "--cell-size", "0.5", "--out", out.to_str().unwrap(), "--json"], LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    let frame = &metrics["map_frame"];
    let yaml = std::fs::read_to_string(&plan).unwrap();
    let resolution: f64 = yaml.lines().find_map(|l| l.strip_prefix("resolution:")).unwrap().trim().parse().unwrap();
    assert_eq!(frame["resolution_m"].as_f64(), Some(resolution), "{frame}");
    assert!((frame["cell_m"].as_f64().unwrap() - 0.5).abs() < resolution, "{frame}");
    assert_eq!(frame["origin"].as_array().map(Vec::len), Some(3), "{frame}");
    let starts = frame["starts_m"].as_array().unwrap();
    assert_eq!(starts.len(), metrics["robots"].as_u64().unwrap() as usize);
    // The trace places every step in metres too: each `moved` record's `at_m` is its `to` cell's
    // centre by the frame's rule (`origin + R(yaw) · ((col + 0.5) · cell_m, height_m − (row +
    // 0.5) · cell_m)`).
    let (cell_m, [ox, oy, yaw]) = (frame["cell_m"].as_f64().unwrap(), [0, 1, 2].map(|i| frame["origin"][i].as_f64().unwrap()));
    let height_m = frame["image_height_px"].as_f64().unwrap() * resolution;
    let trace = std::fs::read_to_string(out.join("trace.jsonl")).unwrap();
    let mut placed = 0;
    for line in trace.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()) {
        let Some(to) = line["event"].get("moved").map(|m| &m["to"]) else {
            assert!(line.get("at_m").is_none() || line["event"].get("killed").is_some() || line["event"].get("excluded").is_some());
            continue;
        };
        let (row, col) = (to["row"].as_f64().unwrap(), to["col"].as_f64().unwrap());
        let (x, y) = ((col + 0.5) * cell_m, height_m - (row + 0.5) * cell_m);
        let expected = [ox + yaw.cos() * x - yaw.sin() * y, oy + yaw.sin() * x + yaw.cos() * y];
        let at = [0, 1].map(|i| line["at_m"][i].as_f64().unwrap_or_else(|| panic!("no at_m in {line}")));
        assert!((at[0] - expected[0]).abs() < 1e-9 && (at[1] - expected[1]).abs() < 1e-9, "{line}: expected {expected:?}");
        placed += 1;
    }
    assert!(placed > 0, "the run made moves");
    // The MCAP export puts the poses in the same metres: each robot's pose messages after its
    // start are its `moved` records' `at_m`, in order, and the grid is `cell_m` wide cells.
    let mcap_file = out.join("run.mcap");
    let exported = orchestrator(&["export", out.to_str().unwrap(), "--mcap", mcap_file.to_str().unwrap()], LIMIT);
    assert!(exported.status.success(), "{}", stderr_of(&exported));
    let bytes = std::fs::read(&mcap_file).unwrap();
    let mut poses: std::collections::BTreeMap<String, Vec<[f64; 2]>> = std::collections::BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let value: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
        if message.channel.topic == "/map" {
            assert!((value["cell_size"]["x"].as_f64().unwrap() - cell_m).abs() < 1e-12, "{}", value["cell_size"]);
        } else if message.channel.topic.starts_with("/robots/") {
            let position = &value["pose"]["position"];
            poses
                .entry(message.channel.topic.clone())
                .or_default()
                .push([position["x"].as_f64().unwrap(), position["y"].as_f64().unwrap()]);
        }
    }
    for (rank, start) in starts.iter().enumerate() {
        let mut expected = vec![[start[0].as_f64().unwrap(), start[1].as_f64().unwrap()]];
        for line in trace.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()) {
            if line["rank"].as_u64() == Some(rank as u64) && line["event"].get("moved").is_some() {
                expected.push([line["at_m"][0].as_f64().unwrap(), line["at_m"][1].as_f64().unwrap()]);
            }
        }
        let got = &poses[&format!("/robots/{rank}/pose")];
        assert_eq!(got.len(), expected.len(), "robot {rank}'s poses");
        for (a, b) in got.iter().zip(&expected) {
            assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9, "robot {rank}: pose {a:?}, at_m {b:?}");
        }
    }
    let verified = orchestrator(&["verify", out.to_str().unwrap()], LIMIT);
    assert!(verified.status.success(), "a ROS map's run verifies, map_frame too: {}", String::from_utf8_lossy(&verified.stderr));
    // The existing fields are unchanged, and a Moving AI map, which has no frame, has none.
    assert!(metrics["iterations"].as_u64().is_some());
    let plain = fresh_out("no-frame");
    let output = orchestrator(&["simulate", "--map", "tiny-rooms", "--out", plain.to_str().unwrap(), "--json"], LIMIT);
    assert!(metrics_of(&output).get("map_frame").is_none());
    assert!(!std::fs::read_to_string(plain.join("trace.jsonl")).unwrap().contains("at_m"), "no metres without a frame");
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&plain);
}

#[test]
fn the_demo_takes_two_robots_and_the_formation_mission() {
    let _lock = fleet_lock();
    let out = fresh_out("demo-two");
    let output = orchestrator(&["demo", "--robots", "2", "--out", out.to_str().unwrap(), "--json"], LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "demo --robots 2: {metrics}\n{}", stderr_of(&output));
    assert_eq!(metrics["robots"], 2);
    // The demo's fault fits the team: the last rank of two.
    assert_eq!(metrics["failures"][0]["rank"], 1, "{metrics}");
    let formation = fresh_out("demo-formation");
    let output = orchestrator(&["demo", "--mission", "formation", "--out", formation.to_str().unwrap(), "--json"], LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "demo --mission formation: {metrics}\n{}", stderr_of(&output));
    assert_eq!(metrics["converged"], true, "{metrics}");
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&formation);
}

#[test]
fn a_failing_coverage_sweep_case_prints_the_command_that_reproduces_it() {
    let dir = fresh_out("sweep-reproduce");
    std::fs::create_dir_all(&dir).unwrap();
    let experiment = dir.join("experiment.toml");
    std::fs::write(&experiment, "maps = [\"office\"]\nalgorithms = [\"fast\"]\nrobots = [2]\nseeds = 1\nmax_iterations = 5\n").unwrap();
    let out = dir.join("sweep");
    let output = orchestrator(&["sweep", experiment.to_str().unwrap(), "--out", out.to_str().unwrap(), "--jobs", "1"], LIMIT);
    assert_eq!(output.status.code(), Some(1), "a case that does not complete fails the sweep: {}", stderr_of(&output));
    let stderr = stderr_of(&output);
    let line = stderr.lines().find(|l| l.contains("did not complete (")).unwrap_or_else(|| panic!("no failing case in:\n{stderr}"));
    let (_, command) = line.split_once("reproduce: ").unwrap_or_else(|| panic!("no reproduce command in {line:?}"));
    let words: Vec<&str> = command.split_whitespace().collect();
    assert_eq!(words[..2], ["orchestrator", "simulate"], "{command}");
    // The command, into a directory of its own, gives the case's row back.
    let again = dir.join("again");
    let mut args: Vec<&str> = words[1..].to_vec();
    let at = args.iter().position(|w| *w == "--out").unwrap();
    args[at + 1] = again.to_str().unwrap();
    args.push("--json");
    let rerun = orchestrator(&args, LIMIT);
    let metrics = metrics_of(&rerun);
    assert_eq!(metrics["end_reason"], "max_iterations", "{metrics}");
    let unvisited = metrics["cells_unvisited"].as_u64().unwrap();
    assert!(line.contains(&format!("{unvisited} cells unvisited")), "{line} against {metrics}");
    let runs = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let mut rows = runs.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let row: Vec<&str> = rows.next().unwrap().split(',').collect();
    let column = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
    assert_eq!(column("total_moves"), metrics["total_moves"].to_string());
    assert_eq!(column("iterations"), metrics["iterations"].to_string());
    let _ = std::fs::remove_dir_all(&dir);
}
