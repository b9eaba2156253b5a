//! Live formation fleets (thesis chapter 3): world-server serving the e-puck floor, one
//! robot-node per robot, DK's formation-clock; the robots talk only by messages.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use fleet_tests::*;

const LIMIT: Duration = Duration::from_secs(150);

fn formation(command: &str, args: &[&str], label: &str) -> (serde_json::Value, std::path::PathBuf, bool) {
    let out = fresh_out(label);
    let out_s = out.display().to_string();
    let mut all = vec![command, "--mission", "formation", "--out", &out_s, "--json"];
    all.extend_from_slice(args);
    let output = orchestrator(&all, LIMIT);
    if !output.status.success() {
        eprintln!("{}", String::from_utf8_lossy(&output.stderr));
    }
    (metrics_of(&output), out, output.status.success())
}

/// What a live `trace.jsonl` shows, read back independently of the orchestrator's own checks.
struct LiveTrace {
    /// `(robot, start_us, end_us)` of every activation, paired per robot in the order its events
    /// arrived.
    spans: Vec<Span>,
    /// The robots in angular order around the origin at the start (the placement circle's centre).
    ring: Vec<u64>,
    /// The orchestrator's wall stamp of the first removal, if any.
    removed_us: Option<u64>,
    /// `(node, dead peer, wall stamp)` of every death a robot node declared.
    deaths: Vec<(u64, u64, u64)>,
}

/// `(robot, start_us, end_us)`.
type Span = (u64, u64, u64);

impl LiveTrace {
    fn read(out: &std::path::Path) -> LiveTrace {
        let text = std::fs::read_to_string(out.join("trace.jsonl")).unwrap();
        let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        let mut open: BTreeMap<u64, u64> = BTreeMap::new();
        let mut trace = LiveTrace { spans: Vec::new(), ring: Vec::new(), removed_us: None, deaths: Vec::new() };
        for line in &lines {
            let robot = line["robot"].as_u64();
            match line["event"].as_str().unwrap() {
                "activation_started" => {
                    open.insert(robot.unwrap(), line["wall_us"].as_u64().expect("live events carry wall stamps"));
                }
                "activation_ended" => {
                    let start = open.remove(&robot.unwrap()).expect("an end follows its start");
                    trace.spans.push((robot.unwrap(), start, line["wall_us"].as_u64().unwrap()));
                }
                "positions" if trace.ring.is_empty() => {
                    let mut by_angle: Vec<(f64, u64)> = line["robots"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|r| (r[2].as_f64().unwrap().atan2(r[1].as_f64().unwrap()), r[0].as_u64().unwrap()))
                        .collect();
                    by_angle.sort_by(|a, b| a.0.total_cmp(&b.0));
                    trace.ring = by_angle.into_iter().map(|(_, id)| id).collect();
                }
                "removed" if trace.removed_us.is_none() => trace.removed_us = line["wall_us"].as_u64(),
                "peer_dead" => {
                    if let Some(node) = robot {
                        trace.deaths.push((node, line["peer"].as_u64().unwrap(), line["wall_us"].as_u64().unwrap()));
                    }
                }
                _ => {}
            }
        }
        trace
    }

    /// Neighbour pairs of the start's ring without `gone`.
    fn ring_pairs(&self, gone: &[u64]) -> BTreeSet<(u64, u64)> {
        let ring: Vec<u64> = self.ring.iter().copied().filter(|id| !gone.contains(id)).collect();
        let n = ring.len();
        (0..n).map(|i| (ring[i].min(ring[(i + 1) % n]), ring[i].max(ring[(i + 1) % n]))).collect()
    }

    /// Pairs of `neighbours` whose activations overlapped, among spans starting at or after
    /// `from_us`.
    fn neighbour_overlaps(&self, neighbours: &BTreeSet<(u64, u64)>, from_us: u64) -> Vec<(Span, Span)> {
        let spans: Vec<&Span> = self.spans.iter().filter(|s| s.1 >= from_us).collect();
        let mut found = Vec::new();
        for (i, a) in spans.iter().enumerate() {
            for b in &spans[i + 1..] {
                let pair = (a.0.min(b.0), a.0.max(b.0));
                if a.1 < b.2 && b.1 < a.2 && neighbours.contains(&pair) {
                    found.push((**a, **b));
                }
            }
        }
        found
    }
}

#[test]
fn every_formation_algorithm_converges_live_with_5_and_12_robots() {
    let _lock = fleet_lock();
    for (a, algorithm) in ["state", "dk", "leader", "token"].into_iter().enumerate() {
        for (s, (robots, diameter)) in [("5", "1"), ("12", "2")].into_iter().enumerate() {
            // Each transport carries each team size for two of the algorithms.
            let transport = if (a + s) % 2 == 0 { "iceoryx2" } else { "tcp" };
            let label = format!("formation-{algorithm}-{robots}");
            let args = [
                "--algorithm",
                algorithm,
                "--robots",
                robots,
                "--diameter",
                diameter,
                "--placement",
                "random",
                "--seed",
                "4",
                "--transport",
                transport,
            ];
            let (metrics, out, ok) = formation("run", &args, &label);
            let reproduce = format!("orchestrator run --mission formation {}", args.join(" "));
            assert!(ok, "did not converge: {reproduce}\n{metrics}");
            assert_eq!(metrics["host"], "live");
            assert_eq!(metrics["converged"], true);
            assert!(metrics["max_angle_error_rad"].as_f64().unwrap() <= 0.02, "{reproduce}");
            assert_eq!(metrics["final_positions"].as_array().unwrap().len(), robots.parse::<usize>().unwrap());
            let activations: u64 = metrics["activations"].as_array().unwrap().iter().map(|a| a.as_u64().unwrap()).sum();
            assert_eq!(activations, metrics["total_activations"].as_u64().unwrap());
            assert!(metrics["max_time_s"].as_f64().unwrap() > 0.0);
            let roles: Vec<String> = serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(out.join("fleet.json")).unwrap())
                .unwrap()
                .as_array()
                .unwrap()
                .iter()
                .map(|e| e["role"].as_str().unwrap().to_owned())
                .collect();
            assert_eq!(roles.iter().any(|r| r == "formation-clock"), algorithm == "dk", "{roles:?}");
            if algorithm == "state" {
                // The trace, read back independently: no two ring neighbours were ever active at once.
                let trace = LiveTrace::read(&out);
                assert_eq!(trace.spans.len() as u64, activations, "every activation is in the trace, start and end");
                let overlaps = trace.neighbour_overlaps(&trace.ring_pairs(&[]), 0);
                assert!(overlaps.is_empty(), "{reproduce}: ring neighbours active together: {overlaps:?}");
                assert_eq!(metrics["neighbour_overlaps"], 0);
            }
            assert_fleet_gone(&out);
        }
    }
}

#[test]
fn a_robot_killed_once_the_circle_stands_leaves_a_uniform_circle_of_the_rest() {
    let _lock = fleet_lock();
    for (algorithm, transport) in [("state", "tcp"), ("dk", "iceoryx2")] {
        let args = [
            "--algorithm",
            algorithm,
            "--robots",
            "6",
            "--diameter",
            "2",
            "--seed",
            "2",
            "--kill",
            "2@converged",
            "--transport",
            transport,
        ];
        let (metrics, out, ok) = formation("run", &args, &format!("formation-kill-{algorithm}"));
        assert!(ok, "{algorithm}: {metrics}");
        let first = metrics["first_converged_s"].as_f64().unwrap();
        let removed = metrics["removed"].as_array().unwrap();
        assert_eq!(removed.len(), 1, "the world removed the dead robot's body: {metrics}");
        assert_eq!(removed[0]["robot"], 2);
        // The orchestrator reports the death to the world at once now, so the body may leave in the
        // very tick the circle was found standing.
        assert!(removed[0]["at_s"].as_f64().unwrap() >= first);
        assert_eq!(metrics["final_ids"], serde_json::json!([0, 1, 3, 4, 5]));
        assert!(metrics["max_angle_error_rad"].as_f64().unwrap() <= 0.02);
        assert!(metrics["max_time_s"].as_f64().unwrap() > removed[0]["at_s"].as_f64().unwrap());
        let trace = LiveTrace::read(&out);
        let removed_us = trace.removed_us.expect("the removal is stamped");
        assert!(trace.spans.iter().any(|s| s.1 >= removed_us), "the survivors were active after the removal");
        // Every survivor noticed the death (the supervisor's report, or robot 2's silent heartbeat).
        let noticed: BTreeSet<u64> = trace.deaths.iter().filter(|(_, peer, _)| *peer == 2).map(|(node, _, _)| *node).collect();
        assert_eq!(noticed, [0, 1, 3, 4, 5].into_iter().collect(), "{:?}", trace.deaths);
        if algorithm == "state" {
            // Once both of robot 2's neighbours have noticed, they are neighbours of each other,
            // and the ring of five excludes them too.
            let ring = &trace.ring;
            let at = ring.iter().position(|id| *id == 2).unwrap();
            let neighbours = [ring[(at + ring.len() - 1) % ring.len()], ring[(at + 1) % ring.len()]];
            let from =
                trace.deaths.iter().filter(|(node, peer, _)| *peer == 2 && neighbours.contains(node)).map(|(_, _, t)| *t).max().unwrap();
            let overlaps = trace.neighbour_overlaps(&trace.ring_pairs(&[2]), from);
            assert!(overlaps.is_empty(), "new ring neighbours active together: {overlaps:?}");
        }
        assert_fleet_gone(&out);
    }
}

#[test]
fn formation_bad_input_is_a_named_error() {
    let dir = fresh_out("formation-bad");
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("same-point.toml");
    std::fs::write(&config, "mission = \"formation\"\n[formation]\npositions = [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]]\n").unwrap();
    let out = orchestrator(&["simulate", config.to_str().unwrap()], LIMIT);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("robots 0 and 2 start at the same point"));
    for (args, needle) in [
        (vec!["simulate", "--mission", "formation", "--placement", "diagonal"], "invalid value 'diagonal' for '--placement"),
        (vec!["simulate", "--mission", "formation", "--map", "office"], "map is a coverage setting"),
        (vec!["simulate", "--mission", "formation", "--robots", "60"], "do not fit"),
        (vec!["simulate", "--placement", "best"], "--placement is a formation setting"),
        (vec!["run", "--mission", "formation", "--kill", "1@soon"], "ROBOT@converged"),
    ] {
        let out = orchestrator(&args, LIMIT);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}

#[test]
fn simulated_formation_writes_metrics_and_a_trace() {
    let (metrics, out, ok) = formation(
        "simulate",
        &["--algorithm", "dk", "--activation-probability", "0", "--robots", "7", "--placement", "scattered", "--diameter", "2"],
        "formation-sim",
    );
    assert!(ok);
    for key in [
        "algorithm",
        "robots",
        "placement",
        "diameter_m",
        "seed",
        "host",
        "converged",
        "total_activations",
        "activations",
        "max_time_s",
        "max_angle_error_rad",
        "sec",
        "final_positions",
    ] {
        assert!(metrics.get(key).is_some(), "metrics.json lacks {key}");
    }
    assert_eq!(metrics["host"], "simulated");
    assert!((metrics["sec"]["radius"].as_f64().unwrap() - 1.0).abs() < 0.01);
    let trace = std::fs::read_to_string(out.join("trace.jsonl")).unwrap();
    assert!(trace.lines().any(|l| l.contains("\"positions\"")));
    assert!(out.join("config.resolved.toml").is_file());
}
