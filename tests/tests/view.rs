//! The control socket and the live view of a running fleet, over plain HTTP/1 and the control
//! protocol: the guards (token, Host, Origin), the event stream against the run's trace, kill
//! and stop through the control path, logs, and the error cases of the verbs (exit 2).
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use coord::coverage::fast::FastEvent;
use coord::coverage::Rank;
use coord::grid::Cell;
use coord::trace::{HostEvent, TraceEvent};
use fleet_tests::*;

const LIMIT: Duration = Duration::from_secs(120);

/// `http://127.0.0.1:PORT/?token=T` into (`127.0.0.1:PORT`, `T`).
fn split_url(url: &str) -> (String, String) {
    let rest = url.trim().strip_prefix("http://").expect("an http URL");
    let (authority, query) = rest.split_once("/?token=").expect("a token in the URL");
    (authority.to_owned(), query.to_owned())
}

/// One HTTP/1.0 request (so the answer ends with the connection); returns the status code and
/// the body.
fn http(authority: &str, method: &str, target: &str, headers: &[(&str, &str)]) -> (u16, String) {
    let mut stream = TcpStream::connect(authority).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut request = format!("{method} {target} HTTP/1.0\r\n");
    if !headers.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
        request.push_str(&format!("Host: {authority}\r\n"));
    }
    for (k, v) in headers {
        request.push_str(&format!("{k}: {v}\r\n"));
    }
    request.push_str("Content-Length: 0\r\n\r\n");
    stream.write_all(request.as_bytes()).unwrap();
    let mut answer = String::new();
    let _ = stream.read_to_string(&mut answer);
    let status = answer.split_whitespace().nth(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let body = answer.split_once("\r\n\r\n").map(|(_, b)| b.to_owned()).unwrap_or_default();
    (status, body)
}

/// Reads the event stream in a thread, keeping the init event, the number of frames and the last one.
#[derive(Debug, Default)]
struct Seen {
    init: Option<serde_json::Value>,
    frames: usize,
    last: Option<serde_json::Value>,
    /// A partition run's final parts, from the one frame that carries them.
    final_parts: Option<serde_json::Value>,
}

fn watch(authority: &str, token: &str) -> (Arc<Mutex<Seen>>, std::thread::JoinHandle<()>) {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let mut stream = TcpStream::connect(authority).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    write!(stream, "GET /events?token={token} HTTP/1.0\r\nHost: {authority}\r\n\r\n").unwrap();
    let shared = Arc::clone(&seen);
    let reader = std::thread::spawn(move || {
        let mut event = String::new();
        for line in BufReader::new(stream).lines() {
            let Ok(line) = line else { break };
            if let Some(name) = line.strip_prefix("event: ") {
                event = name.to_owned();
            } else if let Some(data) = line.strip_prefix("data: ") {
                let value: serde_json::Value = serde_json::from_str(data).unwrap();
                let mut seen = shared.lock().unwrap();
                if event == "init" {
                    seen.init = Some(value);
                } else {
                    seen.frames += 1;
                    if value.get("final_parts").is_some_and(|p| !p.is_null()) {
                        seen.final_parts = Some(value["final_parts"].clone());
                    }
                    seen.last = Some(value);
                }
            }
        }
    });
    (seen, reader)
}

/// `orchestrator VERB ARGS` with a bounded wait.
fn verb(args: &[&str]) -> std::process::Output {
    orchestrator(args, Duration::from_secs(90))
}

fn stderr(output: &std::process::Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

#[test]
fn the_view_streams_the_trace_and_the_control_socket_kills_through_the_fault_path() {
    let _guard = fleet_lock();
    let out = fresh_out("view");
    let out_s = out.to_str().unwrap().to_owned();
    let mut child = spawn_orchestrator(&[
        "run",
        "--map",
        "office",
        "--robots",
        "4",
        "--move-ms",
        "15",
        "--seed",
        "3",
        "--out",
        &out_s,
        "--json",
        "--view",
    ]);
    let url = wait_for_file(&out.join("view.url"));
    let control = wait_for_file(&out.join("control.json"));
    for file in ["view.url", "control.json"] {
        let mode = std::fs::metadata(out.join(file)).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "{file} must be private to its owner");
    }
    let (authority, token) = split_url(&url);
    let port = authority.rsplit(':').next().unwrap().to_owned();
    let with_token = format!("/?token={token}");

    // The guards.
    assert_eq!(http(&authority, "GET", "/", &[]).0, 401, "no token");
    assert_eq!(http(&authority, "GET", "/?token=0000", &[]).0, 401, "a wrong token");
    assert_eq!(http(&authority, "GET", &format!("/events?token=bad{token}"), &[]).0, 401);
    let foreign_host = format!("evil.example:{port}");
    assert_eq!(http(&authority, "GET", &with_token, &[("Host", &foreign_host)]).0, 403, "a foreign Host");
    assert_eq!(http(&authority, "GET", &with_token, &[("Origin", "http://evil.example")]).0, 403, "a foreign Origin");
    let foreign_kill = format!("/api/kill?token={token}&rank=0");
    assert_eq!(http(&authority, "POST", &foreign_kill, &[("Origin", "http://localhost:1")]).0, 403, "a kill from another page");
    let (code, page) = http(&authority, "GET", &with_token, &[("Origin", &format!("http://{authority}"))]);
    assert_eq!(code, 200);
    assert!(page.contains("<canvas") && page.contains("EventSource"), "the page is served");
    assert!(!page.contains("https://") && !page.contains("src=\"http"), "the page fetches nothing from elsewhere");

    let (seen, reader) = watch(&authority, &token);

    // Malformed input on the control socket: one error line, then the connection is closed.
    let file: serde_json::Value = serde_json::from_str(&control).unwrap();
    let control_addr = file["addr"].as_str().unwrap().to_owned();
    let long = format!("{{\"token\":\"{}\"}}\n", "x".repeat(5000));
    for bad in ["not json\n", "{\"token\":\"t\",\"verb\":\"status\"}\n", "{\"verb\":\"kill\"}\n", long.as_str()] {
        let mut stream = TcpStream::connect(&control_addr).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        stream.write_all(bad.as_bytes()).unwrap();
        let mut answer = String::new();
        let _ = stream.read_to_string(&mut answer);
        let lines: Vec<&str> = answer.lines().collect();
        assert_eq!(lines.len(), 1, "one error line, then closed: {answer:?}");
        let response: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
        assert_eq!(response["ok"], false);
        assert!(["malformed", "token"].contains(&response["code"].as_str().unwrap()), "{response}");
    }

    // Status, then a kill through the control socket.
    let status = verb(&["status", &out_s, "--json"]);
    assert!(status.status.success(), "{}", stderr(&status));
    let status: serde_json::Value = serde_json::from_slice(&status.stdout).unwrap();
    let robots: Vec<&serde_json::Value> = status["processes"].as_array().unwrap().iter().filter(|p| p["role"] == "robot-node").collect();
    assert_eq!(robots.len(), 4);
    assert!(robots.iter().all(|p| p["alive"] == true));
    let victim_pid = robots.iter().find(|p| p["rank"] == 1).unwrap()["pid"].as_u64().unwrap() as u32;
    assert_eq!(victim_pid, wait_for_pid(&out, Some(1)), "status and fleet.json agree");

    // A control file from another run (same address, other token) is refused.
    let foreign = fresh_out("view-foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    let mut tampered: serde_json::Value = serde_json::from_str(&control).unwrap();
    tampered["token"] = serde_json::Value::from("f".repeat(32));
    std::fs::write(foreign.join("control.json"), tampered.to_string()).unwrap();
    let refused = verb(&["kill", "1", foreign.to_str().unwrap()]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(stderr(&refused).contains("token mismatch"), "{}", stderr(&refused));
    let _ = std::fs::remove_dir_all(&foreign);

    std::thread::sleep(Duration::from_millis(800));
    let killed = verb(&["kill", "1", &out_s]);
    assert!(killed.status.success(), "{}", stderr(&killed));
    assert!(String::from_utf8_lossy(&killed.stdout).contains(&format!("killed robot 1 (pid {victim_pid})")));
    assert!(!process_exists(victim_pid), "the kill reaps the robot's process before it answers");
    let again = verb(&["kill", "1", &out_s]);
    assert_eq!(again.status.code(), Some(2));
    assert!(stderr(&again).contains("already dead"), "{}", stderr(&again));
    let unknown = verb(&["kill", "9", &out_s]);
    assert_eq!(unknown.status.code(), Some(2));

    let logs = verb(&["logs", &out_s, "--rank", "0"]);
    assert!(logs.status.success(), "{}", stderr(&logs));
    let text = String::from_utf8_lossy(&logs.stdout);
    assert!(text.lines().count() > 0 && text.lines().all(|l| l.starts_with("robot-0 | ")), "{text}");
    assert!(!text.contains('\u{1b}'), "log files hold plain text");
    let merged = verb(&["logs", &out_s]);
    assert!(merged.status.success(), "{}", stderr(&merged));
    let merged = String::from_utf8_lossy(&merged.stdout).into_owned();
    let labels: BTreeSet<&str> = merged.lines().filter_map(|l| l.split(" | ").next()).map(str::trim).collect();
    assert!(labels.len() >= 4, "every robot's log is merged in: {labels:?}");
    let stamps: Vec<&str> = merged.lines().filter_map(|l| l.split(" | ").nth(1)?.split_whitespace().next()).collect();
    assert!(stamps.windows(2).all(|w| w[0] <= w[1]), "merged in time order:\n{merged}");

    let output = wait_output(&mut child, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["cells_unvisited"], 0);
    let failures = metrics["failures"].as_array().unwrap();
    assert_eq!(failures.len(), 1, "{metrics}");
    assert_eq!(failures[0]["rank"], 1, "the control kill is listed like a scheduled one");
    reader.join().unwrap();

    // The stream's last frame is the trace's picture of the run.
    let seen = seen.lock().unwrap();
    let init = seen.init.as_ref().expect("an init event");
    let last = seen.last.as_ref().expect("frames");
    assert!(seen.frames >= 3, "frames arrive steadily, got {}", seen.frames);
    assert_eq!(init["starts"].as_array().unwrap().len(), 4);
    assert_eq!(init["free_cells"], metrics["free_cells"]);
    assert_eq!(last["ended"], "completed");
    let trace = read_trace(&out);
    let mut visited: BTreeSet<Cell> = init["starts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| Cell::new(s[0].as_u64().unwrap() as u16, s[1].as_u64().unwrap() as u16))
        .collect();
    let mut moves = 0u64;
    for record in &trace {
        if let TraceEvent::Host(HostEvent::Moved { to, .. }) = &record.event {
            visited.insert(*to);
            moves += 1;
        }
    }
    assert_eq!(last["robots"].as_array().unwrap().len(), 4);
    assert_eq!(last["moves"], moves, "every move of the trace reached the view");
    assert_eq!(last["records"], trace.len() as u64, "every trace record reached the view");
    assert_eq!(last["visited"], visited.len() as u64);
    assert_eq!(last["alive"], 3);
    assert_eq!(last["robots"][1]["state"], "killed");
    let free = metrics["free_cells"].as_f64().unwrap();
    assert!((last["coverage_pct"].as_f64().unwrap() - 100.0 * visited.len() as f64 / free).abs() < 1e-9);
    assert!((last["coverage_pct"].as_f64().unwrap() - 100.0).abs() < 1e-9);

    // The run is over: its control files are gone and the verbs say so.
    assert!(!out.join("control.json").exists() && !out.join("view.url").exists());
    let after = verb(&["status", &out_s]);
    assert_eq!(after.status.code(), Some(2));
    assert!(stderr(&after).contains("no running fleet"), "{}", stderr(&after));
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

/// `orchestrator restart R`: the run kills robot 1's process and starts its next incarnation on
/// the path `--restart` takes; it announces itself, is taken back in and covers, and the run
/// completes with every cell covered. A robot killed by hand can be brought back the same way;
/// a rank not in the team is refused.
#[test]
fn the_control_socket_restarts_robots_that_rejoin_and_the_run_completes() {
    let _guard = fleet_lock();
    let out = fresh_out("restart-verb");
    let out_s = out.to_str().unwrap().to_owned();
    let mut child =
        spawn_orchestrator(&["run", "--map", "office", "--robots", "4", "--move-ms", "15", "--seed", "3", "--out", &out_s, "--json"]);
    wait_for_file(&out.join("control.json"));
    wait_for_trace(&out);
    let old_pid = wait_for_pid(&out, Some(1));

    let restarted = verb(&["restart", "1", &out_s]);
    assert!(restarted.status.success(), "{}", stderr(&restarted));
    let said = String::from_utf8_lossy(&restarted.stdout).into_owned();
    assert!(said.starts_with("restarted robot 1 at iteration ") && said.contains("incarnation 1, pid "), "{said}");
    let new_pid: u32 = said.trim().rsplit(' ').next().unwrap().parse().unwrap();
    assert_ne!(new_pid, old_pid);
    assert!(!process_exists(old_pid), "the old incarnation is reaped before the answer");
    assert_eq!(wait_for_pid(&out, Some(1)), new_pid, "fleet.json lists the new process");

    let killed = verb(&["kill", "2", &out_s]);
    assert!(killed.status.success(), "{}", stderr(&killed));
    let back = verb(&["restart", "2", &out_s]);
    assert!(back.status.success(), "{}", stderr(&back));
    assert!(String::from_utf8_lossy(&back.stdout).contains("incarnation 1, pid "));
    let unknown = verb(&["restart", "9", &out_s]);
    assert_eq!(unknown.status.code(), Some(2));
    assert!(stderr(&unknown).contains("not in the team"), "{}", stderr(&unknown));

    let output = wait_output(&mut child, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}\n{}", stderr(&output));
    assert_eq!(metrics["cells_unvisited"], 0, "{metrics}");
    let restarts = restarts_in(&metrics);
    assert_eq!(restarts, vec![(1, 1), (2, 1)], "{metrics}");
    let trace = read_trace(&out);
    for rank in [1u16, 2] {
        let restarted = trace
            .iter()
            .position(|r| r.rank == Some(Rank(rank)) && matches!(r.event, TraceEvent::Host(HostEvent::Restarted { .. })))
            .expect("a restarted record");
        // Its new incarnation is taken in and takes the token.
        let later = &trace[restarted..];
        assert!(
            later.iter().any(|r| r.rank == Some(Rank(rank)) && matches!(r.event, TraceEvent::Fast(FastEvent::TokenAccepted { .. }))),
            "robot {rank}'s new incarnation never took the token"
        );
    }
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn stop_through_the_control_socket_ends_the_run_in_order() {
    let _guard = fleet_lock();
    let out = fresh_out("stop");
    let out_s = out.to_str().unwrap().to_owned();
    let mut child = spawn_orchestrator(&["run", "--map", "office", "--robots", "3", "--move-ms", "40", "--out", &out_s, "--json"]);
    wait_for_file(&out.join("control.json"));
    assert!(!out.join("view.url").exists(), "no view unless asked for");
    std::thread::sleep(Duration::from_millis(500));
    // `logs --follow` prints as the run goes and returns once it has ended.
    let mut follow = std::process::Command::new(bin("orchestrator"))
        .args(["logs", &out_s, "--follow"])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let stopped = verb(&["stop", &out_s]);
    assert!(stopped.status.success(), "{}", stderr(&stopped));
    let followed = wait_output(&mut follow, Duration::from_secs(30));
    assert!(followed.status.success(), "{}", stderr(&followed));
    let followed = String::from_utf8_lossy(&followed.stdout).into_owned();
    assert!(followed.lines().any(|l| l.starts_with("robot-0 ") && l.contains(" | ")), "{followed}");
    assert!(followed.contains("stopped by the orchestrator"), "the last read takes in the end of the run:\n{followed}");
    let output = wait_output(&mut child, LIMIT);
    assert_eq!(output.status.code(), Some(1), "a stopped run did not complete");
    let metrics = metrics_of(&output);
    assert_eq!(metrics["end_reason"], "stopped");
    assert!(out.join("metrics.json").is_file() && out.join("trace.jsonl").is_file());
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_verbs_fail_with_exit_2_without_a_running_fleet() {
    // No fleet is started here, so no lock.
    let empty = fresh_out("no-fleet");
    std::fs::create_dir_all(&empty).unwrap();
    let dir = empty.to_str().unwrap();
    for args in [vec!["status", dir], vec!["kill", "0", dir], vec!["stop", dir], vec!["logs", dir], vec!["logs", dir, "--follow"]] {
        let output = verb(&args);
        assert_eq!(output.status.code(), Some(2), "{args:?}");
        assert!(stderr(&output).contains("no running fleet"), "{args:?}: {}", stderr(&output));
    }

    // A stale file: nothing listens at its address any more, and its pid is gone.
    let closed = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let stale = format!(r#"{{"addr":"{closed}","token":"{}","pid":4194304}}"#, "a".repeat(32));
    std::fs::write(empty.join("control.json"), &stale).unwrap();
    for args in [vec!["status", dir], vec!["kill", "0", dir], vec!["stop", dir], vec!["logs", dir]] {
        let output = verb(&args);
        assert_eq!(output.status.code(), Some(2), "{args:?}");
        assert!(stderr(&output).contains("stale control file"), "{args:?}: {}", stderr(&output));
    }

    // A foreign process at the address: it accepts and answers something else.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let server = std::thread::spawn(move || {
        for _ in 0..4 {
            let (mut stream, _) = listener.accept().unwrap();
            let mut line = String::new();
            let _ = BufReader::new(stream.try_clone().unwrap()).read_line(&mut line);
            let _ = stream.write_all(b"SSH-2.0-OpenSSH_9.2\r\n");
        }
    });
    let foreign = format!(r#"{{"addr":"{addr}","token":"{}","pid":{}}}"#, "a".repeat(32), std::process::id());
    std::fs::write(empty.join("control.json"), &foreign).unwrap();
    for args in [vec!["status", dir], vec!["kill", "0", dir], vec!["stop", dir], vec!["logs", dir]] {
        let output = verb(&args);
        assert_eq!(output.status.code(), Some(2), "{args:?}");
        assert!(stderr(&output).contains("not an orchestrator's control socket"), "{args:?}: {}", stderr(&output));
    }
    server.join().unwrap();

    // Not a control file at all.
    std::fs::write(empty.join("control.json"), "{").unwrap();
    let output = verb(&["status", dir]);
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("is not a control file"), "{}", stderr(&output));
    let _ = std::fs::remove_dir_all(&empty);
}

/// Pauses a live FAST fleet for longer than τ1 + τ2 and resumes it: no robot may take the pause
/// for a failure (no beacon, no exclusion, no recovery), nothing moves while paused, and the run
/// makes the same decisions as the simulated host (iterations and moves), as an unpaused run does.
#[test]
fn a_pause_longer_than_both_timeouts_is_no_failure_and_changes_no_decision() {
    let _guard = fleet_lock();
    let map = test_map("room-32-32-4.map");
    let map = map.to_str().unwrap();
    let config_dir = fresh_out("pause-config");
    std::fs::create_dir_all(&config_dir).unwrap();
    let config = config_dir.join("timing.toml");
    // τ1 and τ2 short enough for a pause to outlast both several times over, long enough that a
    // stall of a loaded machine does not fire them.
    std::fs::write(&config, "[timing]\ntoken_timeout_floor_ms = 1000\nbeacon_timeout_floor_ms = 500\n").unwrap();
    let config = config.to_str().unwrap();
    let common = ["--map", map, "--robots", "4", "--seed", "3", "--move-ms", "10", "--json"];
    let out = fresh_out("pause");
    let out_s = out.to_str().unwrap().to_owned();
    let mut args = vec!["run", config, "--out", &out_s];
    args.extend(common);
    let mut child = spawn_orchestrator(&args);
    wait_for_file(&out.join("control.json"));
    let status = |out: &str| -> serde_json::Value {
        let output = verb(&["status", out, "--json"]);
        assert!(output.status.success(), "{}", stderr(&output));
        serde_json::from_slice(&output.stdout).unwrap()
    };
    // Well into the run, with every robot under way. (The node-level half of the rule, a paused
    // robot's τ1 moving by the pause, is tested on a FAST node in `coord::host::driver`: in a
    // fault-free FAST fleet whose world holds every move, each robot ends up waiting for its own
    // step, which arms no timer, so this test cannot tell that half from the world's.)
    let deadline = Instant::now() + Duration::from_secs(60);
    while status(&out_s)["coverage_pct"].as_f64().unwrap() < 85.0 {
        assert!(Instant::now() < deadline, "the run never reached 85% coverage");
        std::thread::sleep(Duration::from_millis(50));
    }

    let paused = verb(&["pause", &out_s]);
    assert!(paused.status.success(), "{}", stderr(&paused));
    let paused_at = Instant::now();
    assert!(String::from_utf8_lossy(&paused.stdout).contains("paused at iteration"));
    let again = verb(&["pause", &out_s]);
    assert_eq!(again.status.code(), Some(2), "a paused run cannot be paused again");
    assert!(stderr(&again).contains("paused already"), "{}", stderr(&again));
    // Let what was in flight at the pause land, then nothing may move.
    std::thread::sleep(Duration::from_millis(300));
    let before = status(&out_s);
    assert_eq!(before["paused"], true);
    let pause_ms = 3000u64;
    std::thread::sleep(Duration::from_millis(pause_ms).saturating_sub(paused_at.elapsed()));
    let after = status(&out_s);
    assert_eq!((&after["iteration"], &after["visited"]), (&before["iteration"], &before["visited"]), "the fleet moved while paused");
    let resumed = verb(&["resume", &out_s]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    let not_paused = verb(&["resume", &out_s]);
    assert_eq!(not_paused.status.code(), Some(2));
    assert!(stderr(&not_paused).contains("not paused"), "{}", stderr(&not_paused));

    let output = wait_output(&mut child, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["completed"], true);
    let timeouts = metrics["token_timeout_ms"].as_u64().unwrap() + metrics["beacon_timeout_ms"].as_u64().unwrap();
    assert!(pause_ms > timeouts, "the pause ({pause_ms} ms) must outlast τ1 + τ2 ({timeouts} ms)");
    assert_eq!(metrics["excluded"], serde_json::json!([]), "{metrics}");
    assert_eq!(metrics["failures"], serde_json::json!([]), "{metrics}");
    assert_eq!(metrics["recovery_ms"], serde_json::json!([]), "{metrics}");
    let trace = read_trace(&out);
    let recovery: Vec<String> = trace
        .iter()
        .map(|r| format!("{:?}", r.event))
        .filter(|e| ["Beacon", "RingFormed", "Excluded", "TokenDropped"].iter().any(|k| e.contains(k)))
        .collect();
    assert!(recovery.is_empty(), "the pause was read as a failure: {recovery:?}");
    // The pause is in the record: one `paused` and one `resumed`, the mission's clock standing
    // still between them, and metrics.json's `paused_ms` their length, net of which `mission_ms`
    // is `wall_ms`.
    let pauses: Vec<&HostEvent> = trace
        .iter()
        .filter_map(|r| match &r.event {
            TraceEvent::Host(event @ (HostEvent::Paused { .. } | HostEvent::Resumed { .. })) => Some(event),
            _ => None,
        })
        .collect();
    let [HostEvent::Paused { mission_ms: paused_mission, .. }, HostEvent::Resumed { mission_ms: resumed_mission, paused_ms, .. }] =
        pauses.as_slice()
    else {
        panic!("expected one paused and one resumed record, got {pauses:?}");
    };
    assert_eq!(paused_mission, resumed_mission, "the mission's clock moved while paused");
    assert!(*paused_ms >= pause_ms, "the resume came after at least {pause_ms} ms, the record says {paused_ms}");
    assert_eq!(metrics["paused_ms"].as_u64(), Some(*paused_ms));
    assert_eq!(metrics["mission_ms"].as_u64(), Some(metrics["wall_ms"].as_u64().unwrap() - paused_ms));
    let verified = verb(&["verify", &out_s]);
    assert!(verified.status.success(), "a paused run verifies: {}", stderr(&verified));
    // timeline.csv counts the pause in its iteration's `paused_ms`, not in the mission clock.
    let timeline = std::fs::read_to_string(out.join("timeline.csv")).unwrap();
    let mut rows = timeline.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (mission_col, paused_col) = (column("mission_ms"), column("paused_ms"));
    let rows: Vec<Vec<u64>> = rows
        .map(|row| {
            row.split(',').enumerate().filter(|(i, _)| [mission_col, paused_col].contains(i)).map(|(_, v)| v.parse().unwrap()).collect()
        })
        .collect();
    assert_eq!(rows.iter().map(|r| r[1]).sum::<u64>(), *paused_ms, "the pause is in timeline.csv's paused_ms");
    assert!(rows.windows(2).all(|w| w[0][0] <= w[1][0]), "the mission clock never goes back");
    let last_mission = rows.last().unwrap()[0];
    assert!(last_mission <= metrics["mission_ms"].as_u64().unwrap(), "timeline.csv's clock counts no paused time: {last_mission}");
    // The MCAP export marks the pause on /pauses, at one instant of the mission clock.
    let mcap_file = out.join("run.mcap");
    let exported = verb(&["export", &out_s, "--mcap", mcap_file.to_str().unwrap()]);
    assert!(exported.status.success(), "{}", stderr(&exported));
    let bytes = std::fs::read(&mcap_file).unwrap();
    let mut pause_times = Vec::new();
    let mut last_time = 0;
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        assert!(message.log_time >= last_time, "log times go back at {}", message.channel.topic);
        last_time = message.log_time;
        if message.channel.topic == "/pauses" {
            assert_eq!(message.channel.schema.as_ref().unwrap().name, "foxglove.Log");
            pause_times.push(message.log_time);
        }
    }
    assert_eq!(pause_times.len(), 2, "one pause and one resume on /pauses");
    assert_eq!(pause_times[0], pause_times[1], "the mission clock stands still in the pause");

    let sim_out = fresh_out("pause-sim");
    let sim_s = sim_out.to_str().unwrap().to_owned();
    let mut args = vec!["simulate", config, "--out", &sim_s];
    args.extend(common);
    let sim = metrics_of(&orchestrator(&args, LIMIT));
    assert_eq!(metrics["iterations"], sim["iterations"], "paused live and simulated iterations differ (trace in {})", out.display());
    assert_eq!(metrics["total_moves"], sim["total_moves"], "paused live and simulated moves differ");
    assert_fleet_gone(&out);
    for dir in [&out, &sim_out, &config_dir] {
        let _ = std::fs::remove_dir_all(dir);
    }
}

#[test]
fn replay_names_what_is_wrong_with_its_input_and_exits_2() {
    // Simulated runs only, so no lock.
    let root = fresh_out("replay-bad");
    std::fs::create_dir_all(&root).unwrap();
    let replay = |dir: &Path| verb(&["replay", dir.to_str().unwrap()]);
    let nothing = replay(&root);
    assert_eq!(nothing.status.code(), Some(2));
    assert!(stderr(&nothing).contains("not a run's output directory"), "{}", stderr(&nothing));
    for (trace, expected) in [("none", "--trace none"), ("events", "--trace events")] {
        let out = root.join(trace);
        let simulated = verb(&["simulate", "--map", "office", "--robots", "2", "--trace", trace, "--out", out.to_str().unwrap(), "--json"]);
        assert!(simulated.status.success(), "{}", stderr(&simulated));
        let refused = replay(&out);
        assert_eq!(refused.status.code(), Some(2), "--trace {trace}");
        assert!(stderr(&refused).contains(expected), "{}", stderr(&refused));
    }
    // A simulated partition run writes no trace (its steps 1-4 are computed centrally); a
    // formation run without positions has nothing to move.
    let partition = root.join("partition");
    let simulated =
        verb(&["simulate", "--mission", "partition", "--map", "office", "--robots", "2", "--out", partition.to_str().unwrap(), "--json"]);
    assert!(simulated.status.success(), "{}", stderr(&simulated));
    let refused = replay(&partition);
    assert_eq!(refused.status.code(), Some(2));
    assert!(stderr(&refused).contains("simulated partition run, which writes no trace.jsonl"), "{}", stderr(&refused));
    let formation = root.join("formation-events");
    let simulated =
        verb(&["simulate", "--mission", "formation", "--robots", "4", "--trace", "events", "--out", formation.to_str().unwrap(), "--json"]);
    assert!(simulated.status.success(), "{}", stderr(&simulated));
    let refused = replay(&formation);
    assert_eq!(refused.status.code(), Some(2));
    assert!(stderr(&refused).contains("--trace events"), "{}", stderr(&refused));
    let full = root.join("full");
    let simulated = verb(&["simulate", "--map", "office", "--robots", "2", "--out", full.to_str().unwrap(), "--json"]);
    assert!(simulated.status.success(), "{}", stderr(&simulated));
    let too_fast = verb(&["replay", full.to_str().unwrap(), "--speed", "0"]);
    assert_eq!(too_fast.status.code(), Some(2));
    assert!(stderr(&too_fast).contains("not a positive number"), "{}", stderr(&too_fast));
    let trace = full.join("trace.jsonl");
    std::fs::write(&trace, "{\"t_ms\": 1}\n").unwrap();
    let broken = replay(&full);
    assert_eq!(broken.status.code(), Some(2));
    assert!(stderr(&broken).contains("line 1 is not a trace record"), "{}", stderr(&broken));
    std::fs::remove_file(&trace).unwrap();
    let missing = replay(&full);
    assert_eq!(missing.status.code(), Some(2));
    assert!(stderr(&missing).contains("no trace to replay"), "{}", stderr(&missing));
    let _ = std::fs::remove_dir_all(&root);
}

/// `orchestrator replay` opens the control socket of a live run: `status`, `pause`, `seek`,
/// `resume` and `stop` through the command-line verbs (`kill` refused), and without `--stay` it
/// ends by itself at the end of the recording, removing control.json and view.url.
#[test]
fn a_replay_is_steered_through_the_control_verbs_and_ends_with_its_recording() {
    // A simulated run only, so no lock.
    let out = fresh_out("replay-control");
    let out_s = out.to_str().unwrap().to_owned();
    let simulated = verb(&["simulate", "--map", "office", "--robots", "2", "--out", &out_s, "--json"]);
    assert!(simulated.status.success(), "{}", stderr(&simulated));
    let last = read_trace(&out)
        .iter()
        .filter_map(|r| match &r.event {
            TraceEvent::Host(HostEvent::Moved { round, .. }) => Some(*round),
            TraceEvent::Fast(coord::coverage::fast::FastEvent::RoundStarted { round }) => Some(*round),
            _ => None,
        })
        .max()
        .unwrap();
    let mut replay = spawn_orchestrator(&["replay", &out_s]);
    wait_for_file(&out.join("control.json"));
    assert!(std::fs::read_to_string(out.join("view.url")).is_ok_and(|u| u.contains("token=")));
    let status = || -> serde_json::Value {
        let output = verb(&["status", &out_s, "--json"]);
        assert!(output.status.success(), "{}", stderr(&output));
        serde_json::from_slice(&output.stdout).unwrap()
    };
    assert_eq!(status()["replay"], true);
    let paused = verb(&["pause", &out_s]);
    assert!(paused.status.success(), "{}", stderr(&paused));
    assert_eq!(status()["paused"], true);
    let again = verb(&["pause", &out_s]);
    assert_eq!(again.status.code(), Some(2), "a paused replay cannot be paused again");
    // Seek to the middle of the recording: the picture is the trace's up to there.
    let middle = last / 2;
    let sought = verb(&["seek", &middle.to_string(), &out_s]);
    assert!(sought.status.success(), "{}", stderr(&sought));
    assert!(String::from_utf8_lossy(&sought.stdout).contains(&format!("showing iteration {middle}")));
    let shown = status();
    assert_eq!(shown["iteration"], middle);
    // The trace's records up to the one that begins that iteration: the start cells (two
    // robots, two cells) and the first visits among them.
    let (mut iteration, mut visited) = (0u64, 2u64);
    for record in read_trace(&out) {
        if iteration >= middle {
            break;
        }
        match &record.event {
            TraceEvent::Host(HostEvent::Moved { round, redundant, .. }) => {
                iteration = iteration.max(*round);
                visited += u64::from(!redundant);
            }
            TraceEvent::Fast(coord::coverage::fast::FastEvent::RoundStarted { round }) => iteration = iteration.max(*round),
            _ => {}
        }
    }
    assert_eq!(shown["visited"].as_u64(), Some(visited), "{shown}");
    // Still paused after the seek: nothing moves.
    assert_eq!(status()["iteration"], middle);
    let killed = verb(&["kill", "0", &out_s]);
    assert_eq!(killed.status.code(), Some(2));
    assert!(stderr(&killed).contains("no processes to kill"), "{}", stderr(&killed));
    let resumed = verb(&["resume", &out_s]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    // Without --stay the replay ends by itself once the last record is shown.
    let output = wait_output(&mut replay, LIMIT);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(String::from_utf8_lossy(&output.stdout).contains("replay finished"));
    assert!(!out.join("control.json").exists() && !out.join("view.url").exists());

    // With --stay it serves on past the end until it is stopped.
    let mut staying = spawn_orchestrator(&["replay", &out_s, "--speed", "1000", "--stay"]);
    wait_for_file(&out.join("control.json"));
    let deadline = Instant::now() + LIMIT;
    while status()["iteration"] != last {
        assert!(Instant::now() < deadline, "the replay never reached the end of the recording");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(staying.try_wait().unwrap().is_none(), "a replay with --stay ended at the end of the recording");
    let seek_back = verb(&["seek", "1", &out_s]);
    assert!(seek_back.status.success(), "{}", stderr(&seek_back));
    let stopped = verb(&["stop", &out_s]);
    assert!(stopped.status.success(), "{}", stderr(&stopped));
    let output = wait_output(&mut staying, LIMIT);
    assert!(output.status.success());
    assert!(String::from_utf8_lossy(&output.stdout).contains("replay stopped"));
    assert!(!out.join("control.json").exists());
    let _ = std::fs::remove_dir_all(&out);
}

/// `orchestrator replay` of a formation run: the formation page's picture at the trace's world
/// seconds, with the same control verbs as a coverage replay; `seek N` shows the run from its
/// N-th activation.
#[test]
fn a_formation_replay_is_steered_and_seeks_by_activations() {
    // A simulated run only, so no lock.
    let out = fresh_out("replay-formation");
    let out_s = out.to_str().unwrap().to_owned();
    let simulated = verb(&["simulate", "--mission", "formation", "--algorithm", "dk", "--robots", "5", "--out", &out_s, "--json"]);
    assert!(simulated.status.success(), "{}", stderr(&simulated));
    let lines: Vec<serde_json::Value> =
        std::fs::read_to_string(out.join("trace.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let activations = lines.iter().filter(|l| l["event"] == "activation_started").count() as u64;
    assert!(activations > 4, "{activations}");
    let mut replay = spawn_orchestrator(&["replay", &out_s, "--stay"]);
    let url = wait_for_file(&out.join("view.url"));
    let (authority, token) = split_url(&url);
    let (seen, reader) = watch(&authority, &token);
    let status = || -> serde_json::Value {
        let output = verb(&["status", &out_s, "--json"]);
        assert!(output.status.success(), "{}", stderr(&output));
        serde_json::from_slice(&output.stdout).unwrap()
    };
    let paused = verb(&["pause", &out_s]);
    assert!(paused.status.success(), "{}", stderr(&paused));
    let shown = status();
    assert_eq!((&shown["replay"], &shown["paused"]), (&true.into(), &true.into()), "{shown}");
    assert!(shown["formation"].is_object(), "{shown}");
    let middle = activations / 2;
    let sought = verb(&["seek", &middle.to_string(), &out_s]);
    assert!(sought.status.success(), "{}", stderr(&sought));
    assert!(
        String::from_utf8_lossy(&sought.stdout).contains(&format!("showing activation {middle}")),
        "{}",
        String::from_utf8_lossy(&sought.stdout)
    );
    assert_eq!(status()["formation"]["activations"], middle);
    let killed = verb(&["kill", "0", &out_s]);
    assert_eq!(killed.status.code(), Some(2));
    assert!(stderr(&killed).contains("no processes to kill"), "{}", stderr(&killed));
    let stopped = verb(&["stop", &out_s]);
    assert!(stopped.status.success(), "{}", stderr(&stopped));
    let output = wait_output(&mut replay, LIMIT);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    reader.join().unwrap();
    let seen = seen.lock().unwrap();
    let init = seen.init.as_ref().expect("an init event");
    assert_eq!(init["mission"], "formation");
    assert_eq!(init["replay"]["last_iteration"], activations, "{init}");
    assert_eq!(init["pausable"], true);
    let last = seen.last.as_ref().expect("a frame");
    assert_eq!((&last["activations"], &last["paused"]), (&middle.into(), &true.into()), "the last frame is the sought picture, paused");
    assert!(!out.join("control.json").exists() && !out.join("view.url").exists());
    let _ = std::fs::remove_dir_all(&out);
}

/// A live formation run has the same control socket: `status` shows its progress and
/// processes, `kill` goes through its removal path, `pause` is refused (formation nodes take no
/// pause) and `stop` ends it in order.
#[test]
fn a_formation_run_is_steered_through_the_same_control_socket() {
    let _guard = fleet_lock();
    let out = fresh_out("formation-control");
    let out_s = out.to_str().unwrap().to_owned();
    let mut child = spawn_orchestrator(&[
        "run",
        "--mission",
        "formation",
        "--algorithm",
        "dk",
        "--robots",
        "6",
        "--placement",
        "random",
        "--seed",
        "4",
        // Slow enough to be stopped before it converges.
        "--speedup",
        "1",
        "--out",
        &out_s,
        "--json",
    ]);
    wait_for_file(&out.join("control.json"));
    assert!(!out.join("view.url").exists(), "no view without --view");
    let output = verb(&["status", &out_s, "--json"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let status: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(status["algorithm"], "dk");
    assert!(status["formation"]["world_s"].is_number(), "{status}");
    let robots = status["processes"].as_array().unwrap().iter().filter(|p| p["role"] == "robot-node").count();
    assert_eq!(robots, 6);
    let paused = verb(&["pause", &out_s]);
    assert_eq!(paused.status.code(), Some(2));
    assert!(stderr(&paused).contains("cannot be paused"), "{}", stderr(&paused));
    let killed = verb(&["kill", "2", &out_s]);
    assert!(killed.status.success(), "{}", stderr(&killed));
    assert!(String::from_utf8_lossy(&killed.stdout).contains("world s"));
    let again = verb(&["kill", "2", &out_s]);
    assert_eq!(again.status.code(), Some(2));
    assert!(stderr(&again).contains("already dead"), "{}", stderr(&again));
    let stopped = verb(&["stop", &out_s]);
    assert!(stopped.status.success(), "{}", stderr(&stopped));
    let output = wait_output(&mut child, LIMIT);
    let metrics = metrics_of(&output);
    assert_eq!(metrics["end_reason"], "stopped", "{metrics}");
    let trace = std::fs::read_to_string(out.join("trace.jsonl")).unwrap();
    assert!(trace.lines().any(|l| l.contains("\"killed\"") && l.contains("\"robot\":2")), "the kill is in the trace");
    assert!(!out.join("control.json").exists());
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

/// A live partition run's fleet part has the same control socket and view: the page's payload is
/// the robots' events (where each came to rest, its territory once it reports it), `kill` and
/// `pause` are refused, the last frame shows every robot's final territory as the trace
/// reports it, and the page goes on to show steps 5-11 and the final parts as metrics.json has
/// them.
#[test]
fn a_partition_run_streams_its_territories_on_the_same_view() {
    let _guard = fleet_lock();
    let out = fresh_out("partition-view");
    let out_s = out.to_str().unwrap().to_owned();
    let map = test_map("room-32-32-4.map");
    let mut child = spawn_orchestrator(&[
        "run",
        "--mission",
        "partition",
        "--map",
        map.to_str().unwrap(),
        "--robots",
        "3",
        "--seed",
        "5",
        // Slow enough for the stream to be open before the robots finish.
        "--speedup",
        "500",
        "--out",
        &out_s,
        "--json",
        "--view",
    ]);
    let url = wait_for_file(&out.join("view.url"));
    let (authority, token) = split_url(&url);
    let (seen, reader) = watch(&authority, &token);
    let killed = verb(&["kill", "1", &out_s]);
    assert_eq!(killed.status.code(), Some(2));
    assert!(stderr(&killed).contains("dies only at its kill's moment"), "{}", stderr(&killed));
    let paused = verb(&["pause", &out_s]);
    assert_eq!(paused.status.code(), Some(2));
    let output = wait_output(&mut child, LIMIT);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let metrics = metrics_of(&output);
    reader.join().unwrap();
    let seen = seen.lock().unwrap();
    let init = seen.init.as_ref().expect("an init event");
    assert_eq!((&init["mission"], &init["rows"], &init["cols"], &init["robots"]), (&"partition".into(), &32.into(), &32.into(), &3.into()));
    // After the fleet's part, the page shows steps 5-11 as metrics.json times them, and then the
    // final parts: each part's robot and area as metrics.json has them, its cells those areas.
    let last = seen.last.clone().expect("a frame");
    let shown: Vec<&str> = last["stages"].as_array().unwrap().iter().map(|s| s["stage"].as_str().unwrap()).collect();
    let timed: Vec<&str> =
        metrics["stage_ms"].as_array().unwrap().iter().map(|s| s["stage"].as_str().unwrap()).filter(|s| *s != "robots").collect();
    assert!(!shown.is_empty());
    assert_eq!(shown, timed, "the central steps on the page are metrics.json's");
    let final_parts = seen.final_parts.clone().expect("a frame with the final parts");
    let parts = final_parts["parts"].as_array().unwrap();
    assert_eq!(parts.len(), metrics["parts"].as_array().unwrap().len());
    let cell_area = metrics["cell_m"].as_f64().unwrap().powi(2);
    for (shown, recorded) in parts.iter().zip(metrics["parts"].as_array().unwrap()) {
        assert_eq!((&shown["id"], &shown["robot"]), (&recorded["id"], &recorded["robot"]), "{shown} against {recorded}");
        let cells: u64 =
            final_parts["runs"].as_array().unwrap().iter().filter(|r| r[2] == shown["id"]).map(|r| r[1].as_u64().unwrap()).sum();
        assert!((cells as f64 * cell_area - recorded["area_m2"].as_f64().unwrap()).abs() < 1e-6, "part {}: {cells} cells", shown["id"]);
    }
    assert!(last["ended"].is_string(), "{last}");
    assert_eq!(last["finished"], 3);
    // Each robot's territory on the page is the one its `finished` line reports.
    let trace = std::fs::read_to_string(out.join("trace.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = trace.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(last["records"].as_u64(), Some(lines.len() as u64));
    for robot in last["robots"].as_array().unwrap() {
        let finished = lines
            .iter()
            .find(|l| l["robot"] == robot["rank"] && l["event"].get("finished").is_some())
            .unwrap_or_else(|| panic!("no finished line for {robot}"));
        let cells: u64 = finished["event"]["finished"]["territory"].as_array().unwrap().iter().map(|run| run[1].as_u64().unwrap()).sum();
        assert_eq!(robot["territory_cells"].as_u64(), Some(cells), "{robot}");
    }
    assert!(!out.join("control.json").exists() && !out.join("view.url").exists());
    assert_fleet_gone(&out);
    drop(seen);

    // The finished run replays on the same page: the robots' events, then the central steps
    // and the parts as the run recorded them.
    let mut replay = spawn_orchestrator(&["replay", &out_s, "--speed", "20"]);
    let url = wait_for_file(&out.join("view.url"));
    let (authority, token) = split_url(&url);
    let (seen, reader) = watch(&authority, &token);
    let output = wait_output(&mut replay, LIMIT);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    reader.join().unwrap();
    let seen = seen.lock().unwrap();
    let init = seen.init.as_ref().expect("an init event");
    assert_eq!(init["mission"], "partition");
    let steps = (lines.len() + timed.len() + 1) as u64;
    assert_eq!(init["replay"]["last_iteration"], steps, "trace lines, central steps and the parts: {init}");
    let replayed = seen.last.as_ref().expect("a frame");
    assert_eq!(replayed["finished"], 3);
    assert_eq!(replayed["records"].as_u64(), Some(lines.len() as u64));
    assert_eq!(replayed["stages"], last["stages"], "the replay's central steps are the run's");
    let replayed_parts = seen.final_parts.as_ref().expect("the replay shows the final parts");
    assert_eq!(replayed_parts["parts"], final_parts["parts"]);
    assert_eq!(replayed_parts["runs"], final_parts["runs"], "the replayed parts' cells are the run's (parts.png)");
    assert!(!out.join("control.json").exists() && !out.join("view.url").exists());
    let _ = std::fs::remove_dir_all(&out);
}
