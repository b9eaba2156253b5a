//! Live fleets of real processes, on both transports, against the simulated host.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use fleet_tests::*;
use sim_host::checks::check_mutual_exclusion;

const LIMIT: Duration = Duration::from_secs(120);

/// Runs `orchestrator COMMAND` on `map` with seed 3 and 2 ms steps plus `extra` flags; returns
/// the metrics, the output directory and whether it exited 0.
fn orchestrate(
    command: &str,
    map: &str,
    robots: u16,
    extra: &[&str],
    label: &str,
    config: Option<&str>,
) -> (serde_json::Value, std::path::PathBuf, bool) {
    let out = fresh_out(label);
    let robots = robots.to_string();
    let out_s = out.display().to_string();
    let mut args = vec![command];
    args.extend(config);
    args.extend(["--map", map, "--robots", &robots, "--seed", "3", "--move-ms", "2", "--out", &out_s, "--json"]);
    args.extend_from_slice(extra);
    let output = orchestrator(&args, LIMIT);
    (metrics_of(&output), out, output.status.success())
}

fn live(map: &str, robots: u16, transport: &str, extra: &[&str], label: &str) -> (serde_json::Value, std::path::PathBuf, bool) {
    let mut flags = vec!["--transport", transport];
    flags.extend_from_slice(extra);
    orchestrate("run", map, robots, &flags, label, None)
}

/// A config with τ1 and τ2 floors far above any stall a loaded machine produces: this test is
/// about identical decisions, and a token timeout taken for a failure would change them (the
/// fault tests below exercise recovery).
fn patient_config() -> std::path::PathBuf {
    let dir = fresh_out("patient-config");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("patient.toml");
    std::fs::write(&path, "[timing]\ntoken_timeout_floor_ms = 15000\nbeacon_timeout_floor_ms = 5000\n").unwrap();
    path
}

#[test]
fn live_fleets_cover_on_both_transports_and_match_the_simulated_host() {
    let _guard = fleet_lock();
    let map = test_map("room-32-32-4.map");
    let map = map.to_str().unwrap();
    let config = patient_config();
    let config = config.to_str().unwrap();
    for transport in ["iceoryx2", "tcp"] {
        for robots in [2u16, 4, 8] {
            let label = format!("{transport}-{robots}");
            let (metrics, out, ok) = orchestrate("run", map, robots, &["--transport", transport], &label, Some(config));
            assert!(ok, "{label}: {metrics}");
            assert_eq!(metrics["completed"], true, "{label}");
            assert_eq!(metrics["cells_unvisited"], 0, "{label}");
            assert_eq!(metrics["host"], "processes");
            assert_eq!(metrics["transport"], transport);
            assert_eq!(metrics["token_timeout_ms"], 15000, "{label}: the patient τ1 was not applied");
            let (sim, sim_out, sim_ok) = orchestrate("simulate", map, robots, &[], &format!("sim-{label}"), Some(config));
            assert!(sim_ok, "simulate failed: {sim}");
            let _ = std::fs::remove_dir_all(&sim_out);
            // On a mismatch, say whether token timeouts (a stalled process) were involved.
            let beacons = read_trace(&out).iter().filter(|r| format!("{:?}", r.event).contains("Beacon")).count();
            assert_eq!(
                metrics["iterations"],
                sim["iterations"],
                "{label}: live and simulated iterations differ ({beacons} beacon events; trace kept in {})",
                out.display()
            );
            assert_eq!(metrics["total_moves"], sim["total_moves"], "{label}: live and simulated moves differ");
            check_mutual_exclusion(&read_trace(&out)).unwrap();
            assert_fleet_gone(&out);
            let _ = std::fs::remove_dir_all(&out);
        }
    }
}

#[test]
fn killed_robots_do_not_stop_the_mission() {
    let _guard = fleet_lock();
    let map = test_map("room-32-32-4.map");
    let map = map.to_str().unwrap();
    // One robot; two at once; the monitor (rank 0).
    let cases: [(&str, &[&str]); 3] =
        [("one", &["--kill", "1@10"]), ("two-at-once", &["--kill", "1@10", "--kill", "2@10"]), ("monitor", &["--kill", "0@10"])];
    for (label, kills) in cases {
        for transport in ["iceoryx2", "tcp"] {
            let (metrics, out, ok) = live(map, 4, transport, kills, label);
            assert!(ok, "{label} over {transport}: {metrics}");
            assert_eq!(metrics["cells_unvisited"], 0, "{label}");
            let failures = metrics["failures"].as_array().unwrap();
            assert_eq!(failures.len(), kills.len() / 2, "{label}: {metrics}");
            assert!(metrics["recovery_ms"].as_array().unwrap().iter().all(|r| r.as_u64().is_some()), "{label}: {metrics}");
            check_mutual_exclusion(&read_trace(&out)).unwrap();
            assert_fleet_gone(&out);
            let _ = std::fs::remove_dir_all(&out);
        }
    }
}

#[test]
fn a_robot_killed_while_it_holds_the_token_is_recovered_from() {
    let _guard = fleet_lock();
    // Each robot holds the token 150 ms (a real robot's critical-section time), so the kill that
    // follows its token_accepted event lands while it still holds the token.
    let config = fresh_out("hold-config");
    std::fs::create_dir_all(&config).unwrap();
    let config_file = config.join("hold.toml");
    std::fs::write(&config_file, "map = \"tiny-rooms\"\nrobots = 3\n[timing]\ntoken_hold_ms = 150\n").unwrap();
    let out = fresh_out("holding");
    let output =
        orchestrator(&["run", config_file.to_str().unwrap(), "--kill", "1@3:token", "--out", out.to_str().unwrap(), "--json"], LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["cells_unvisited"], 0);
    let trace = read_trace(&out);
    // The victim's last words: it accepted the token and never released it.
    let victim: Vec<_> = trace.iter().filter(|r| r.rank == Some(coord::coverage::Rank(1))).collect();
    let last_fast = victim.iter().rev().find(|r| matches!(r.event, coord::trace::TraceEvent::Fast(_))).unwrap();
    assert!(
        matches!(last_fast.event, coord::trace::TraceEvent::Fast(coord::coverage::fast::FastEvent::TokenAccepted { .. })),
        "robot 1 was not killed while holding the token: {last_fast:?}"
    );
    check_mutual_exclusion(&trace).unwrap();
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&config);
}

/// Without a hold the token leaves a robot within microseconds, far sooner than a SIGKILL could
/// follow the orchestrator's reading of its event: the robot's driver stops it holding the token
/// (the token trap, `coord::host::Driver::trap_token_from`), so the kill still finds the token.
#[test]
fn a_token_kill_finds_the_token_even_without_a_hold() {
    let _guard = fleet_lock();
    for transport in ["iceoryx2", "tcp"] {
        let out = fresh_out(&format!("trap-{transport}"));
        let output = orchestrator(
            &[
                "run",
                "--map",
                "tiny-rooms",
                "--robots",
                "3",
                "--transport",
                transport,
                "--kill",
                "1@3:token",
                "--out",
                out.to_str().unwrap(),
                "--json",
            ],
            LIMIT,
        );
        let metrics = metrics_of(&output);
        assert!(output.status.success(), "{transport}: {metrics}");
        assert_eq!(metrics["cells_unvisited"], 0, "{transport}");
        let trace = read_trace(&out);
        let victim: Vec<_> = trace.iter().filter(|r| r.rank == Some(coord::coverage::Rank(1))).collect();
        let last_fast = victim.iter().rev().find(|r| matches!(r.event, coord::trace::TraceEvent::Fast(_))).unwrap();
        assert!(
            matches!(last_fast.event, coord::trace::TraceEvent::Fast(coord::coverage::fast::FastEvent::TokenAccepted { .. })),
            "{transport}: robot 1 was not killed while holding the token: {last_fast:?}"
        );
        // Nobody accepted a token robot 1 released after its fatal acceptance.
        check_mutual_exclusion(&trace).unwrap();
        assert_fleet_gone(&out);
        let _ = std::fs::remove_dir_all(&out);
    }
}

#[test]
fn a_robot_killed_by_hand_is_survived() {
    let _guard = fleet_lock();
    let out = fresh_out("by-hand");
    let mut child =
        spawn_orchestrator(&["run", "--map", "office", "--robots", "3", "--move-ms", "10", "--out", out.to_str().unwrap(), "--json"]);
    // SIGKILL robot 2 part way, as a user would with `kill -9 PID` from fleet.json.
    let victim = wait_for_pid(&out, Some(2));
    std::thread::sleep(Duration::from_millis(1500));
    send_signal(victim, libc::SIGKILL);
    let output = wait_output(&mut child, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["cells_unvisited"], 0);
    assert_eq!(metrics["failures"].as_array().unwrap().len(), 1, "{metrics}");
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_robot_stalled_past_its_timeouts_is_excluded_for_good_and_fenced() {
    let _guard = fleet_lock();
    for transport in ["iceoryx2", "tcp"] {
        let out = fresh_out(&format!("stalled-{transport}"));
        std::fs::create_dir_all(&out).unwrap();
        // τ1 and τ2 from the fleet with a 250 ms scheduling allowance: about half a second from
        // a lost token to a ring without the stalled robot, well inside its 1.5 s stop.
        let config = out.join("stall.toml");
        std::fs::write(&config, "[timing]\nscheduling_slack_ms = 250\n").unwrap();
        let args = [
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
            out.to_str().unwrap(),
            "--json",
        ];
        let mut child = spawn_orchestrator(&args);
        let stalled = wait_for_pid(&out, Some(2));
        std::thread::sleep(Duration::from_millis(1500));
        send_signal(stalled, libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(1500));
        send_signal(stalled, libc::SIGCONT);
        let output = wait_output(&mut child, LIMIT);
        let metrics = metrics_of(&output);
        assert!(output.status.success(), "{transport}: {metrics}");
        assert_eq!(metrics["cells_unvisited"], 0, "{transport}: {metrics}");
        assert_eq!(metrics["failures"].as_array().unwrap().len(), 0, "{transport}: nobody was killed: {metrics}");
        let excluded: Vec<u64> = metrics["excluded"].as_array().unwrap().iter().map(|f| f["rank"].as_u64().unwrap()).collect();
        assert_eq!(excluded, vec![2], "{transport}: the stalled robot, and only it, left the team: {metrics}");
        // Once it ran again it heard it was out and stopped: no token of it was accepted after the
        // ring that left it out, and the orchestrator fenced its process.
        let trace = read_trace(&out);
        let ring_without = trace
            .iter()
            .position(|r| matches!(&r.event, coord::trace::TraceEvent::Fast(coord::coverage::fast::FastEvent::RingFormed { removed, .. }) if removed.contains(&coord::coverage::Rank(2))))
            .expect("a ring without robot 2 was formed");
        assert!(
            !trace[ring_without..].iter().any(|r| matches!(&r.event, coord::trace::TraceEvent::Fast(coord::coverage::fast::FastEvent::TokenAccepted { from, .. }) if *from == coord::coverage::Rank(2))),
            "{transport}: a token from the excluded robot was accepted"
        );
        check_mutual_exclusion(&trace).unwrap();
        assert!(!process_exists(stalled), "{transport}: the excluded robot's process was not fenced");
        assert_fleet_gone(&out);
        let _ = std::fs::remove_dir_all(&out);
    }
}

/// Starts `orchestrator run CONFIG` whose config names a remote rank, then that rank's
/// robot-node by hand from the command line the orchestrator prints, as a user would; returns
/// both children and the output directory.
fn start_with_a_remote_rank(label: &str, config_text: &str) -> (std::process::Child, std::process::Child, std::path::PathBuf) {
    let config = fresh_out(&format!("{label}-config"));
    std::fs::create_dir_all(&config).unwrap();
    let config_file = config.join("remote.toml");
    std::fs::write(&config_file, config_text).unwrap();
    let out = fresh_out(label);
    let (orchestrator, args) = run_with_remote_rank(&config_file, &out);
    let remote = std::process::Command::new(bin("robot-node")).args(&args).stderr(std::process::Stdio::null()).spawn().unwrap();
    let _ = std::fs::remove_dir_all(&config);
    (orchestrator, remote, out)
}

#[test]
fn a_remote_rank_started_by_hand_joins_the_fleet() {
    let _guard = fleet_lock();
    let (mut orchestrator, mut remote, out) =
        start_with_a_remote_rank("remote", "map = \"tiny-rooms\"\nrobots = 3\ntransport = \"tcp\"\n[[nodes]]\nrank = 2\nremote = true\n");
    let output = wait_output(&mut orchestrator, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["cells_unvisited"], 0);
    // The orchestrator told the remote node to stop; it must exit on its own.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while remote.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > deadline {
            let _ = remote.kill();
            let _ = remote.wait();
            panic!("the remote robot-node did not stop");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let fleet = std::fs::read_to_string(out.join("fleet.json")).unwrap();
    assert!(fleet.contains("robot-node (remote)"), "{fleet}");
    let _ = std::fs::remove_dir_all(&out);
}

/// A robot started by hand is no child of the orchestrator, so only the transport can tell it
/// died: over TCP the connection the robot's kernel closes, over iceoryx2 its node listed dead.
/// τ1 and τ2 of 100 s: if the death were not noticed that way, the survivors would wait far
/// beyond this test's limit before beaconing.
fn a_remote_rank_that_dies_is_noticed_by_the_transport(transport: &str) {
    let _guard = fleet_lock();
    let config = format!(
        "map = \"office\"\nrobots = 3\ntransport = \"{transport}\"\n[timing]\nmove_ms = 10\n\
         token_timeout_floor_ms = 100000\nbeacon_timeout_floor_ms = 100000\n[[nodes]]\nrank = 2\nremote = true\n"
    );
    let (mut orchestrator, mut remote, out) = start_with_a_remote_rank(&format!("remote-dies-{transport}"), &config);
    let _ = wait_for_pid(&out, Some(2));
    std::thread::sleep(Duration::from_millis(1500));
    remote.kill().unwrap();
    remote.wait().unwrap();
    let output = wait_output(&mut orchestrator, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{transport}: {metrics}");
    assert_eq!(metrics["cells_unvisited"], 0, "{transport}: {metrics}");
    let failures: Vec<u64> = metrics["failures"].as_array().unwrap().iter().map(|f| f["rank"].as_u64().unwrap()).collect();
    assert_eq!(failures, vec![2], "{transport}: {metrics}");
    let recovery_ms = metrics["recovery_ms"][0].as_u64().unwrap_or_else(|| panic!("{transport}: the survivors never re-formed: {metrics}"));
    // Below τ1 + τ2 (200 s): the ring re-formed on the transport's signal, not on the timeouts.
    assert!(recovery_ms < 100_000, "{transport}: recovery took {recovery_ms} ms: {metrics}");
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_remote_rank_that_dies_is_noticed_by_its_closed_connection() {
    a_remote_rank_that_dies_is_noticed_by_the_transport("tcp");
}

#[test]
fn a_remote_rank_that_dies_is_noticed_by_iceoryx2_dead_node_detection() {
    a_remote_rank_that_dies_is_noticed_by_the_transport("iceoryx2");
}

#[test]
fn a_capped_live_run_exits_non_zero_and_leaves_nothing_behind() {
    let _guard = fleet_lock();
    let (metrics, out, ok) = live("office", 3, "iceoryx2", &["--max-iterations", "30"], "capped");
    assert!(!ok);
    assert_eq!(metrics["completed"], false);
    assert_eq!(metrics["end_reason"], "max_iterations");
    assert!(out.join("trace.jsonl").is_file());
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn sigterm_stops_the_fleet_cleanly_and_keeps_partial_artifacts() {
    let _guard = fleet_lock();
    let out = fresh_out("sigterm");
    let mut child =
        spawn_orchestrator(&["run", "--map", "office", "--robots", "3", "--move-ms", "20", "--out", out.to_str().unwrap(), "--json"]);
    wait_for_pid(&out, None);
    // Mid-run: the fleet has started (a fixed pause was too short once on a loaded machine).
    wait_for_trace(&out);
    send_signal(child.id(), libc::SIGTERM);
    let output = wait_output(&mut child, LIMIT);
    assert_eq!(output.status.code(), Some(1));
    let metrics = metrics_of(&output);
    assert_eq!(metrics["end_reason"], "interrupted");
    assert!(out.join("metrics.json").is_file());
    assert!(!read_trace(&out).is_empty());
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn every_coverage_algorithm_runs_as_a_live_fleet_of_processes() {
    let _guard = fleet_lock();
    // FAST has its own tests above; each other algorithm once, alternating the transports.
    let algorithms = ["yamauchi", "burgard", "puig", "cac", "bsa", "bsa-cm", "bsa-cmi"];
    for (i, algorithm) in algorithms.iter().enumerate() {
        let transport = if i % 2 == 0 { "tcp" } else { "iceoryx2" };
        let label = format!("live-{algorithm}");
        let (metrics, out, ok) = live("tiny-rooms", 3, transport, &["--algorithm", algorithm], &label);
        assert!(ok, "{label} over {transport}: {metrics}");
        assert_eq!(metrics["algorithm"], *algorithm);
        assert_eq!(metrics["cells_unvisited"], 0, "{label}");
        let fleet: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("fleet.json")).unwrap()).unwrap();
        let planners = fleet.as_array().unwrap().iter().filter(|e| e["role"] == "coverage-planner").count();
        let expected = usize::from(matches!(*algorithm, "puig" | "cac" | "bsa-cmi"));
        assert_eq!(planners, expected, "{label}: planner processes in fleet.json: {fleet}");
        assert_fleet_gone(&out);
        let _ = std::fs::remove_dir_all(&out);
    }
}
