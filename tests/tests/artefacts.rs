//! The files a run writes for people and other tools: the coverage and formation pictures,
//! `timeline.csv`, `orchestrator verify` and `orchestrator export --mcap`, on simulated and
//! live runs.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::time::Duration;

use fleet_tests::*;

const LIMIT: Duration = Duration::from_secs(120);

fn simulate(label: &str, extra: &[&str]) -> (serde_json::Value, std::path::PathBuf) {
    let out = fresh_out(label);
    let mut args = vec!["simulate", "--map", "office", "--robots", "4", "--kill", "1@40", "--out", out.to_str().unwrap(), "--json"];
    args.extend_from_slice(extra);
    let output = orchestrator(&args, LIMIT);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    (metrics_of(&output), out)
}

/// The timeline's rows as maps from column to value.
fn timeline(out: &Path) -> Vec<std::collections::BTreeMap<String, String>> {
    let text = std::fs::read_to_string(out.join("timeline.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines.map(|line| header.iter().cloned().zip(line.split(',').map(String::from)).collect()).collect()
}

/// The pictures and the timeline are there, and the timeline's last row agrees with the metrics.
fn check_pictures_and_timeline(out: &Path, metrics: &serde_json::Value) {
    for name in ["coverage.svg", "coverage.png", "coverage-25.svg", "coverage-50.png", "coverage-75.svg", "timeline.csv"] {
        assert!(out.join(name).is_file(), "no {name} in {}", out.display());
    }
    let svg = std::fs::read_to_string(out.join("coverage.svg")).unwrap();
    let robots = metrics["robots"].as_u64().unwrap() as usize;
    assert_eq!(svg.matches(r#"class="robot""#).count(), robots, "one trail per robot");
    assert_eq!(svg.matches(r#"class="killed""#).count(), metrics["failures"].as_array().unwrap().len());
    let png = std::fs::read(out.join("coverage.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let rows = timeline(out);
    let last = rows.last().unwrap();
    assert_eq!(last["total_moves"], metrics["total_moves"].to_string());
    assert_eq!(last["total_redundant_moves"], metrics["redundant_moves"].to_string());
    assert_eq!(last["coverage_pct"], "100.00");
    let alive = robots - metrics["failures"].as_array().unwrap().len();
    assert_eq!(last["robots_alive"], alive.to_string());
    // The iteration in which coverage completed is the first row at 100%.
    let first_full = rows.iter().find(|row| row["coverage_pct"] == "100.00").unwrap();
    assert_eq!(first_full["iteration"], metrics["iterations"].to_string());
    // FAST: each iteration has a token holder once the ring runs.
    assert!(rows[1..].iter().filter(|row| row["moves"] != "0").all(|row| !row["token_holder"].is_empty()));
}

/// Exports the run in `out` as MCAP, reads it back with the `mcap` crate and checks its schemas,
/// its message counts against the trace, and that log times never go back.
fn check_export(out: &Path) {
    use base64::Engine;
    use coord::coverage::fast::FastEvent;
    use coord::trace::{HostEvent, TraceEvent};
    let file = out.join("run.mcap");
    let output = orchestrator(&["export", out.to_str().unwrap(), "--mcap", file.to_str().unwrap()], LIMIT);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let trace = read_trace(out);
    let metrics: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let robots = metrics["robots"].as_u64().unwrap() as u16;
    let mut expected: std::collections::BTreeMap<String, u64> = std::collections::BTreeMap::new();
    expected.insert("/map".into(), 1);
    for rank in 0..robots {
        let moves = trace
            .iter()
            .filter(|r| r.rank.map(|r| r.0) == Some(rank) && matches!(r.event, TraceEvent::Host(HostEvent::Moved { .. })))
            .count() as u64;
        expected.insert(format!("/robots/{rank}/pose"), 1 + moves);
    }
    let token = trace
        .iter()
        .filter(|r| {
            matches!(
                r.event,
                TraceEvent::Fast(
                    FastEvent::TokenAccepted { .. }
                        | FastEvent::TokenReleased { .. }
                        | FastEvent::TokenDropped { .. }
                        | FastEvent::RingFormed { .. }
                        | FastEvent::RingAdopted { .. }
                )
            )
        })
        .count() as u64;
    expected.insert("/token".into(), token);
    let kills =
        trace.iter().filter(|r| matches!(r.event, TraceEvent::Host(HostEvent::Killed { .. } | HostEvent::Excluded { .. }))).count() as u64;
    assert!(kills > 0 && token > 0);
    expected.insert("/kills".into(), kills);
    let pauses =
        trace.iter().filter(|r| matches!(r.event, TraceEvent::Host(HostEvent::Paused { .. } | HostEvent::Resumed { .. }))).count() as u64;
    // A channel without messages is not in the stream (a run without a pause has none).
    if pauses > 0 {
        expected.insert("/pauses".into(), pauses);
    }

    let bytes = std::fs::read(&file).unwrap();
    let mut counts: std::collections::BTreeMap<String, u64> = std::collections::BTreeMap::new();
    let mut last_time = 0;
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let topic = message.channel.topic.clone();
        let schema = message.channel.schema.as_ref().unwrap();
        let expected_schema = match topic.as_str() {
            "/map" => "foxglove.Grid",
            "/token" => "mrc.TraceRecord",
            "/kills" | "/pauses" => "foxglove.Log",
            _ => "foxglove.PoseInFrame",
        };
        assert_eq!(schema.name, expected_schema, "{topic}");
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(message.channel.message_encoding, "json");
        assert!(message.log_time >= last_time, "{topic}: log time {} after {last_time}", message.log_time);
        last_time = message.log_time;
        let value: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
        if topic == "/map" {
            let data = base64::engine::general_purpose::STANDARD.decode(value["data"].as_str().unwrap()).unwrap();
            let cols = value["column_count"].as_u64().unwrap() as usize;
            assert_eq!(data.len() % cols, 0);
            assert!(data.iter().all(|v| *v == 0 || *v == 100));
        }
        *counts.entry(topic).or_default() += 1;
    }
    assert_eq!(counts, expected);
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(summary.stats.unwrap().message_count, expected.values().sum::<u64>());
}

fn verify(out: &Path) -> std::process::Output {
    orchestrator(&["verify", out.to_str().unwrap()], LIMIT)
}

#[test]
fn a_simulated_run_draws_its_pictures_and_verifies_and_a_tampered_one_does_not() {
    let (metrics, out) = simulate("verify-sim", &[]);
    check_pictures_and_timeline(&out, &metrics);
    let output = verify(&out);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(String::from_utf8_lossy(&output.stdout).contains("agree"));
    check_export(&out);

    // Two fields changed by hand: both named, exit 1.
    let path = out.join("metrics.json");
    let mut tampered: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    tampered["total_moves"] = (metrics["total_moves"].as_u64().unwrap() + 1).into();
    tampered["recovery_ms"][0] = 1.into();
    // A wall-clock field is not compared.
    tampered["wall_ms"] = 123_456.into();
    std::fs::write(&path, serde_json::to_string_pretty(&tampered).unwrap()).unwrap();
    let output = verify(&out);
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("2 difference(s)"), "{stderr}");
    assert!(stderr.contains("total_moves: recorded") && stderr.contains("recovery_ms: recorded"), "{stderr}");

    // A trace line changed by hand: the world refuses the step.
    std::fs::write(&path, serde_json::to_string_pretty(&metrics).unwrap()).unwrap();
    let trace = std::fs::read_to_string(out.join("trace.jsonl")).unwrap();
    let moved = trace.lines().position(|l| l.contains("\"moved\"")).unwrap();
    let edited: Vec<String> = trace
        .lines()
        .enumerate()
        .map(|(i, l)| if i == moved { l.replace("\"redundant\":false", "\"redundant\":true") } else { l.to_owned() })
        .collect();
    std::fs::write(out.join("trace.jsonl"), edited.join("\n") + "\n").unwrap();
    let output = verify(&out);
    assert_eq!(output.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&output.stderr).contains(&format!("trace: recorded \"line {}\"", moved + 1)));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn verify_refuses_what_it_cannot_recompute_with_exit_2() {
    let missing = fresh_out("verify-missing");
    let output = verify(&missing);
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("is not a run directory"));
    for level in ["events", "none"] {
        // The pictures and timeline are built from every record, whatever the file keeps.
        let (metrics, out) = simulate(&format!("verify-{level}"), &["--trace", level]);
        check_pictures_and_timeline(&out, &metrics);
        let output = verify(&out);
        assert_eq!(output.status.code(), Some(2), "{level}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(&format!("--trace {level}")) && stderr.contains("verify needs --trace full"), "{stderr}");
        let file = out.join("run.mcap");
        let output = orchestrator(&["export", out.to_str().unwrap(), "--mcap", file.to_str().unwrap()], LIMIT);
        assert_eq!(output.status.code(), Some(2), "export at --trace {level}");
        let _ = std::fs::remove_dir_all(&out);
    }
    let (_, out) = simulate("verify-no-trace", &[]);
    std::fs::remove_file(out.join("trace.jsonl")).unwrap();
    let output = verify(&out);
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("trace.jsonl is missing"));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_live_run_draws_its_pictures_and_verifies() {
    let _guard = fleet_lock();
    let out = fresh_out("verify-live");
    let map = test_map("room-32-32-4.map");
    let args = [
        "run",
        "--map",
        map.to_str().unwrap(),
        "--robots",
        "3",
        "--seed",
        "3",
        "--move-ms",
        "2",
        "--kill",
        "1@10",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    let output = orchestrator(&args, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    check_pictures_and_timeline(&out, &metrics);
    let output = verify(&out);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(String::from_utf8_lossy(&output.stdout).contains("hop_ms (measured at start-up)"));
    check_export(&out);
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_formation_run_draws_its_trajectories_and_circle() {
    let out = fresh_out("formation-picture");
    let output =
        orchestrator(&["simulate", "--mission", "formation", "--robots", "5", "--trace", "none", "--out", out.to_str().unwrap()], LIMIT);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let svg = std::fs::read_to_string(out.join("formation.svg")).unwrap();
    assert_eq!(svg.matches(r#"class="robot""#).count(), 5);
    assert!(svg.contains(r#"class="circle""#));
    assert!(out.join("formation.png").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_sweep_writes_pictures_only_when_asked_and_a_csv_beside_every_chart() {
    for pictures in [false, true] {
        let out = fresh_out("sweep-pictures");
        let mut args =
            vec!["sweep", "--maps", "office", "--algorithms", "fast", "--robots", "2", "--seeds", "1", "--out", out.to_str().unwrap()];
        if pictures {
            args.push("--pictures");
        }
        let output = orchestrator(&args, LIMIT);
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        let plots: Vec<_> = std::fs::read_dir(out.join("plots")).unwrap().map(|e| e.unwrap().path()).collect();
        let svgs: Vec<_> = plots.iter().filter(|p| p.extension().is_some_and(|e| e == "svg")).collect();
        assert!(!svgs.is_empty());
        for svg in svgs {
            let csv = std::fs::read_to_string(svg.with_extension("csv")).unwrap();
            assert!(csv.starts_with("series,robots,mean,sd\nfast,2,"), "{csv}");
        }
        let run = out.join("pictures/office-fast-n2-s1");
        assert_eq!(run.join("coverage.svg").is_file(), pictures);
        assert_eq!(run.join("timeline.csv").is_file(), pictures);
        let _ = std::fs::remove_dir_all(&out);
    }
}
