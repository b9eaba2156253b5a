//! The fault vocabulary on a live fleet: `--freeze` SIGSTOPs a robot process and SIGCONTs it
//! later, and the mission completes either way (a short freeze changes nothing, a long one
//! leaves the robot out for good); `--restart` kills a robot's process and starts a new
//! incarnation that joins; network faults are refused live.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use coord::coverage::fast::FastEvent;
use coord::coverage::Rank;
use coord::trace::{HostEvent, TraceEvent};
use fleet_tests::*;
use sim_host::checks::check_mutual_exclusion;

const LIMIT: Duration = Duration::from_secs(120);

/// `orchestrator run` of office with 3 robots, `slack_ms` of scheduling allowance and `extra`
/// flags; returns the output, its metrics and the output directory.
fn run_frozen(
    label: &str,
    slack_ms: u64,
    transport: &str,
    extra: &[&str],
) -> (std::process::Output, serde_json::Value, std::path::PathBuf) {
    let out = fresh_out(label);
    std::fs::create_dir_all(&out).unwrap();
    let config = out.join("freeze.toml");
    std::fs::write(&config, format!("[timing]\nscheduling_slack_ms = {slack_ms}\n")).unwrap();
    let out_s = out.join("run").display().to_string();
    let mut args = vec![
        "run",
        config.to_str().unwrap(),
        "--map",
        "office",
        "--robots",
        "3",
        "--move-ms",
        "10",
        "--transport",
        transport,
        "--out",
        &out_s,
        "--json",
    ];
    args.extend_from_slice(extra);
    let output = orchestrator(&args, LIMIT);
    let metrics = metrics_of(&output);
    (output, metrics, out)
}

#[test]
fn a_short_freeze_resumes_and_a_long_one_is_left_out_and_both_missions_complete() {
    let _guard = fleet_lock();
    // 300 ms frozen at iteration 30 against τ1 ≈ 1.2 s: the robot resumes and nobody notices.
    let (output, metrics, out) = run_frozen("freeze-short", 1000, "iceoryx2", &["--freeze", "1@30+300"]);
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["cells_unvisited"], 0, "{metrics}");
    assert_eq!(metrics["excluded"].as_array().unwrap().len(), 0, "{metrics}");
    let faults = metrics["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 1, "{metrics}");
    assert_eq!(
        (faults[0]["kind"].as_str(), faults[0]["rank"].as_u64(), faults[0]["duration_ms"].as_u64()),
        (Some("freeze"), Some(1), Some(300))
    );
    let trace = read_trace(&out.join("run"));
    let frozen = trace.iter().position(|r| matches!(r.event, TraceEvent::Host(HostEvent::Frozen { .. }))).expect("a frozen record");
    let thawed = trace.iter().position(|r| matches!(r.event, TraceEvent::Host(HostEvent::Thawed { .. }))).expect("a thawed record");
    assert!(thawed > frozen);
    // It went on after it resumed: it took the token again.
    assert!(trace[thawed..]
        .iter()
        .any(|r| r.rank == Some(Rank(1)) && matches!(r.event, TraceEvent::Fast(FastEvent::TokenAccepted { .. }))));
    check_mutual_exclusion(&trace).unwrap();
    assert_fleet_gone(&out.join("run"));
    let _ = std::fs::remove_dir_all(&out);

    // 1.5 s frozen at world second 1 against τ1 + τ2 of about half a second: the others re-form
    // without it; once it runs again it hears it was left out, stops, and its process is fenced.
    let (output, metrics, out) = run_frozen("freeze-long", 250, "tcp", &["--freeze", "2@1s+1500"]);
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["cells_unvisited"], 0, "{metrics}");
    let excluded: Vec<u64> = metrics["excluded"].as_array().unwrap().iter().map(|f| f["rank"].as_u64().unwrap()).collect();
    assert_eq!(excluded, vec![2], "{metrics}");
    assert_eq!(metrics["failures"].as_array().unwrap().len(), 0, "{metrics}");
    let trace = read_trace(&out.join("run"));
    let ring_without = trace
        .iter()
        .position(|r| matches!(&r.event, TraceEvent::Fast(FastEvent::RingFormed { removed, .. }) if removed.contains(&Rank(2))))
        .expect("a ring without robot 2");
    assert!(!trace[ring_without..]
        .iter()
        .any(|r| matches!(&r.event, TraceEvent::Fast(FastEvent::TokenAccepted { from, .. }) if *from == Rank(2))));
    check_mutual_exclusion(&trace).unwrap();
    assert_fleet_gone(&out.join("run"));
    let _ = std::fs::remove_dir_all(&out);
}

/// `--restart` on a live fleet: the orchestrator SIGKILLs the robot's process, reaps it, and
/// starts a fresh robot-node of the same rank, a new incarnation, which announces itself; the
/// monitor splices it into the ring (or a re-formation takes it in), it gets the map with its
/// first token and covers, and the mission completes with every cell covered. Rank 1 is
/// restarted, then rank 0, the monitor, which must not take the monitor role back.
fn a_live_fleet_takes_restarted_robots_back(transport: &str) {
    let (output, metrics, out) = run_frozen(&format!("restart-{transport}"), 1000, transport, &["--restart", "1@15", "--restart", "0@35"]);
    assert!(output.status.success(), "{metrics}\n{}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(metrics["cells_unvisited"], 0, "{metrics}");
    let restarts = restarts_in(&metrics);
    assert_eq!(restarts, vec![(1, 1), (0, 1)], "{metrics}");
    let trace = read_trace(&out.join("run"));
    for rank in [1u16, 0] {
        let restarted = trace
            .iter()
            .position(|r| r.rank == Some(Rank(rank)) && matches!(r.event, TraceEvent::Host(HostEvent::Restarted { .. })))
            .expect("a restarted record");
        let later = &trace[restarted..];
        let admitted = later.iter().any(|r| {
            matches!(&r.event, TraceEvent::Fast(FastEvent::RobotsAdmitted { admitted, .. }) if admitted.iter().any(|(a, i)| *a == Rank(rank) && i.0 == 1))
        });
        assert!(admitted, "robot {rank} was never taken back in");
        // Its new incarnation took the token and moved.
        assert!(later.iter().any(|r| r.rank == Some(Rank(rank)) && matches!(r.event, TraceEvent::Fast(FastEvent::TokenAccepted { .. }))));
        assert!(later.iter().any(|r| r.rank == Some(Rank(rank)) && matches!(r.event, TraceEvent::Host(HostEvent::Moved { .. }))));
    }
    // No configuration has rank 0's new incarnation as its monitor. (Asked by incarnation, not
    // by the trace's order: the old incarnation's last records can reach the trace after the
    // orchestrator's `restarted` record.)
    assert!(!trace.iter().any(|r| matches!(
        &r.event,
        TraceEvent::Fast(FastEvent::RingAdopted { monitor, monitor_incarnation, .. }) if *monitor == Rank(0) && monitor_incarnation.0 >= 1
    )));
    check_mutual_exclusion(&trace).unwrap();
    assert_fleet_gone(&out.join("run"));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn restarted_robots_rejoin_a_live_fleet_on_iceoryx2() {
    let _guard = fleet_lock();
    a_live_fleet_takes_restarted_robots_back("iceoryx2");
}

#[test]
fn restarted_robots_rejoin_a_live_fleet_over_tcp() {
    let _guard = fleet_lock();
    a_live_fleet_takes_restarted_robots_back("tcp");
}

#[test]
fn network_faults_and_bad_fault_flags_are_refused_with_exit_2() {
    let out = fresh_out("network-live");
    std::fs::create_dir_all(&out).unwrap();
    let config = out.join("net.toml");
    std::fs::write(&config, "[[faults.network.window]]\nfrom_ms = 0\nuntil_ms = 100\ndelay_ms = 5\n").unwrap();
    let output = orchestrator(&["run", config.to_str().unwrap(), "--out", out.join("run").to_str().unwrap()], LIMIT);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("[faults.network]"), "{stderr}");
    for (flag, value, token) in [
        ("--freeze", "1@5+later", "\"later\""),
        ("--kill", "1@soon", "\"soon\""),
        ("--kill-every", "x", "\"x\""),
        ("--restart", "1@5:token", "\"token\""),
    ] {
        let output = orchestrator(&["simulate", flag, value, "--out", out.join("sim").to_str().unwrap()], LIMIT);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{flag} {value}: {stderr}");
        assert!(stderr.contains(token), "{flag} {value}: {stderr}");
    }
    let _ = std::fs::remove_dir_all(&out);
}
