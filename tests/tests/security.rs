//! Fleets across hosts that nobody else can join: a TCP fleet reachable beyond this host needs
//! a fleet secret, and with one a stranger's frames are refused (wire/src/transport/auth.rs).
//! Everything here stays on loopback; "beyond this host" is tested by the refusal before any
//! process starts.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use coord::coverage::Rank;
use fleet_tests::*;
use wire::messages::orchestrator_to_robot;
use wire::{Endpoint, Message};

const LIMIT: Duration = Duration::from_secs(120);
const SECRET: &str = FLEET_SECRET;

#[test]
fn a_fleet_reachable_beyond_this_host_needs_a_private_fleet_key_before_anything_starts() {
    let dir = fresh_out("security-refusals");
    std::fs::create_dir_all(&dir).unwrap();
    let loose = fleet_key_file(&dir, 0o644);
    // The same rule for every mission's live fleet: one launcher (`fleet_transport`) decides.
    let missions: [&[&str]; 3] = [
        &["--map", "tiny-rooms", "--robots", "2"],
        &["--mission", "formation", "--robots", "3"],
        &["--mission", "partition", "--algorithm", "kh", "--robots", "2"],
    ];
    for mission in missions {
        let out = dir.join("run");
        let out_s = out.to_str().unwrap();
        let mut base = vec!["run", "--transport", "tcp", "--bind", "0.0.0.0", "--out", out_s];
        base.extend_from_slice(mission);
        let output = orchestrator(&base, LIMIT);
        assert_eq!(output.status.code(), Some(2), "{mission:?}: {output:?}");
        assert!(String::from_utf8_lossy(&output.stderr).contains("--fleet-key-file"), "{mission:?}: {output:?}");
        assert!(!out.join("fleet.json").exists(), "{mission:?}: a refused run started a fleet");
        // A key others may read is refused too, naming the fix.
        let mut args = base.clone();
        args.extend(["--fleet-key-file", loose.to_str().unwrap()]);
        let output = orchestrator(&args, LIMIT);
        assert_eq!(output.status.code(), Some(2), "{mission:?}: {output:?}");
        assert!(String::from_utf8_lossy(&output.stderr).contains("chmod 600"), "{mission:?}: {output:?}");
        assert!(!out.join("fleet.json").exists(), "{mission:?}: a refused run started a fleet");
    }
}

/// A stranger on the network: once `target` names an address, keeps connecting to it and
/// sending it the orchestrator's `Stop` as a well-formed frame (length prefix and frame, no
/// handshake, no tag) until `stop` is raised; returns how many connections it made.
fn stranger(target: impl Fn() -> Option<SocketAddr> + Send + 'static, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u32> {
    std::thread::spawn(move || {
        use std::io::Write;
        let frame =
            wire::frame::encode(Endpoint::Orchestrator, &Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop)).unwrap();
        let mut bytes = (frame.len() as u32).to_le_bytes().to_vec();
        bytes.extend_from_slice(&frame);
        let mut attempts = 0u32;
        while !stop.load(Ordering::Relaxed) {
            if let Some(port) = target() {
                if let Ok(mut stream) = std::net::TcpStream::connect_timeout(&port, Duration::from_millis(200)) {
                    let _ = stream.write_all(&bytes);
                    attempts += 1;
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        attempts
    })
}

/// Where robot `rank` of the fleet in `out` listens over TCP, as a stranger on this host could
/// learn it: the robot's pid from `fleet.json`, its `--peers` from its command line. `None`
/// until the fleet is up.
fn tcp_address_of(out: &Path, rank: u16) -> Option<SocketAddr> {
    let entries: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("fleet.json")).ok()?).ok()?;
    let pid = entries.as_array()?.iter().find(|e| e["rank"] == rank)?["pid"].as_u64()?;
    let command_line = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let args: Vec<String> = command_line.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
    let peers = args.get(args.iter().position(|a| a == "--peers")? + 1)?;
    wire::transport::parse_tcp_addresses(peers).ok()?.get(&Endpoint::Robot(Rank(rank))).copied()
}

/// Every file under `dir` holds no byte string of the fleet secret.
fn assert_secret_written_nowhere(dir: &Path) {
    for entry in walk(dir) {
        let text = String::from_utf8_lossy(&std::fs::read(&entry).unwrap()).into_owned();
        assert!(!text.contains(SECRET), "{} contains the fleet secret", entry.display());
    }
}

/// Runs FAST on tiny-rooms with 3 robots over loopback TCP, robot 1 at a fixed port, while a
/// stranger keeps connecting to that port and sending it the orchestrator's `Stop`. Returns the
/// metrics (`None`: the run did not get as far as printing them), and the output directory.
fn run_with_a_stranger(dir: &Path, key: Option<&Path>) -> (Option<serde_json::Value>, std::path::PathBuf, String) {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let config = dir.join("fleet.toml");
    let key_line = key.map(|k| format!("fleet_key_file = \"{}\"\n", k.display())).unwrap_or_default();
    std::fs::write(
        &config,
        format!("algorithm = \"fast\"\nmap = \"tiny-rooms\"\nrobots = 3\nseed = 1\ntransport = \"tcp\"\n{key_line}\n[[nodes]]\nrank = 1\naddress = \"{port}\"\n"),
    )
    .unwrap();
    let out = dir.join("live");
    run_beside_a_stranger(&["run", config.to_str().unwrap(), "--out", out.to_str().unwrap(), "--json"], out.clone(), move || Some(port))
}

/// Runs `orchestrator ARGS` (its output directory `out`) while a stranger keeps sending robot 1
/// the orchestrator's `Stop` at the address `target` finds; checks that it reached the port and
/// that the fleet is gone. Returns the metrics (`None`: the run did not get as far as printing
/// them), `out` and the orchestrator's stderr.
fn run_beside_a_stranger(
    args: &[&str],
    out: std::path::PathBuf,
    target: impl Fn() -> Option<SocketAddr> + Send + 'static,
) -> (Option<serde_json::Value>, std::path::PathBuf, String) {
    let stop = Arc::new(AtomicBool::new(false));
    let stranger = stranger(target, Arc::clone(&stop));
    let output = orchestrator(args, LIMIT);
    stop.store(true, Ordering::Relaxed);
    let attempts = stranger.join().unwrap();
    assert!(attempts > 0, "the stranger never reached robot 1's port");
    assert_fleet_gone(&out);
    let metrics = String::from_utf8_lossy(&output.stdout).lines().last().and_then(|line| serde_json::from_str(line).ok());
    (metrics, out, String::from_utf8_lossy(&output.stderr).into_owned())
}

#[test]
fn a_stranger_cannot_stop_a_robot_of_a_keyed_fleet_and_can_of_an_open_one() {
    let _guard = fleet_lock();
    let dir = fresh_out("security-stranger");
    std::fs::create_dir_all(&dir).unwrap();
    // The control: without a key, the stranger's Stop is obeyed and robot 1 leaves the run
    // (during start-up, which ends the run, or during the mission, which is then its failure).
    let open_dir = dir.join("open");
    std::fs::create_dir_all(&open_dir).unwrap();
    let (open, open_out, stderr) = run_with_a_stranger(&open_dir, None);
    let log = std::fs::read_to_string(open_out.join("logs/robot-1.log")).unwrap();
    match open {
        Some(open) => {
            assert!(log.contains("stopped by the orchestrator"), "the control attack did not work: {log}");
            assert!(!open["failures"].as_array().unwrap().is_empty(), "{open}");
        }
        None => assert!(stderr.contains("robot-node 1 exited during start-up"), "the control attack did not work: {stderr}"),
    }
    // With the key, the same stranger is refused at every connection, and the run is the
    // simulated one.
    let keyed_dir = dir.join("keyed");
    std::fs::create_dir_all(&keyed_dir).unwrap();
    let key = fleet_key_file(&keyed_dir, 0o600);
    let (keyed, out, _) = run_with_a_stranger(&keyed_dir, Some(&key));
    let keyed = keyed.expect("the keyed run printed its metrics");
    assert_eq!(keyed["completed"], true, "{keyed}");
    assert!(keyed["failures"].as_array().unwrap().is_empty(), "{keyed}");
    let simulated = metrics_of(&orchestrator(
        &["simulate", keyed_dir.join("fleet.toml").to_str().unwrap(), "--out", keyed_dir.join("sim").to_str().unwrap(), "--json"],
        LIMIT,
    ));
    for field in ["iterations", "total_moves", "redundant_moves"] {
        assert_eq!(keyed[field], simulated[field], "{field}");
    }
    let log = std::fs::read_to_string(out.join("logs/robot-1.log")).unwrap();
    assert!(log.contains("refused a connection"), "{log}");
    // The secret itself is written nowhere in the run's artifacts.
    assert_secret_written_nowhere(&out);
}

/// A live STATE formation of 4 robots over loopback TCP (`key`: with the fleet secret), at one
/// world second per wall second so that it lasts seconds, while a stranger keeps sending robot 1
/// the orchestrator's `Stop`. Returns the metrics (`None`: the run
/// did not get as far as printing them), the output directory and the orchestrator's stderr.
fn formation_with_a_stranger(dir: &Path, key: Option<&Path>) -> (Option<serde_json::Value>, std::path::PathBuf, String) {
    let out = dir.join("live");
    let out_s = out.to_str().unwrap().to_owned();
    let mut args = vec!["run", "--mission", "formation", "--algorithm", "state", "--robots", "4", "--seed", "1", "--speedup", "1"];
    args.extend(["--transport", "tcp", "--out", &out_s, "--json"]);
    let key_s = key.map(|k| k.to_str().unwrap().to_owned());
    if let Some(key) = &key_s {
        args.extend(["--fleet-key-file", key]);
    }
    let target = out.clone();
    run_beside_a_stranger(&args, out.clone(), move || tcp_address_of(&target, 1))
}

#[test]
fn a_keyed_formation_fleet_converges_refusing_a_stranger_whom_an_open_one_obeys() {
    let _guard = fleet_lock();
    let dir = fresh_out("security-formation");
    // The control: without a key, the stranger's Stop takes robot 1 out of the formation.
    let open_dir = dir.join("open");
    std::fs::create_dir_all(&open_dir).unwrap();
    let (open, open_out, stderr) = formation_with_a_stranger(&open_dir, None);
    let log = std::fs::read_to_string(open_out.join("logs/robot-1.log")).unwrap();
    match open {
        Some(open) => {
            assert!(log.contains("stopped by the orchestrator"), "the control attack did not work: {log}");
            assert!(!open["final_ids"].as_array().unwrap().contains(&serde_json::json!(1)), "{open}");
        }
        None => assert!(stderr.contains("robot-node 1 exited during start-up"), "the control attack did not work: {stderr}"),
    }
    // With the key, every connection of the stranger is refused and the four robots form the
    // circle.
    let keyed_dir = dir.join("keyed");
    std::fs::create_dir_all(&keyed_dir).unwrap();
    let key = fleet_key_file(&keyed_dir, 0o600);
    let (keyed, out, stderr) = formation_with_a_stranger(&keyed_dir, Some(&key));
    let keyed = keyed.unwrap_or_else(|| panic!("the keyed run printed no metrics: {stderr}"));
    assert_eq!(keyed["converged"], true, "{keyed}");
    assert_eq!(keyed["final_ids"], serde_json::json!([0, 1, 2, 3]), "{keyed}");
    let log = std::fs::read_to_string(out.join("logs/robot-1.log")).unwrap();
    // (The orchestrator's own `Stop` at the end is logged as "stopped by the orchestrator" too.)
    assert!(log.contains("refused a connection"), "{log}");
    // The key's path is in the resolved config (so the run can be repeated), its secret nowhere.
    let resolved = std::fs::read_to_string(out.join("config.resolved.toml")).unwrap();
    assert!(resolved.contains(key.to_str().unwrap()), "{resolved}");
    assert_secret_written_nowhere(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_keyed_partition_fleet_refuses_a_stranger_and_partitions_as_the_simulated_one() {
    let _guard = fleet_lock();
    let dir = fresh_out("security-partition");
    std::fs::create_dir_all(&dir).unwrap();
    let key = fleet_key_file(&dir, 0o600);
    let map = test_map("room-32-32-4.map");
    let partition = |verb: &str, out: &Path, extra: &[&str]| {
        let mut args = vec![verb, "--mission", "partition", "--algorithm", "kh", "--map", map.to_str().unwrap(), "--robots", "3"];
        args.extend(["--seed", "1", "--out", out.to_str().unwrap(), "--json"]);
        args.extend_from_slice(extra);
        let output = orchestrator(&args, LIMIT);
        assert!(output.status.success(), "{args:?}: {}", String::from_utf8_lossy(&output.stderr));
        metrics_of(&output)
    };
    // A speed-up that makes the robots' part last seconds, for the stranger to try.
    let out = dir.join("live");
    let stop = Arc::new(AtomicBool::new(false));
    let target = out.clone();
    let stranger = stranger(move || tcp_address_of(&target, 1), Arc::clone(&stop));
    let live = partition("run", &out, &["--transport", "tcp", "--speedup", "1000", "--fleet-key-file", key.to_str().unwrap()]);
    stop.store(true, Ordering::Relaxed);
    assert!(stranger.join().unwrap() > 0, "the stranger never reached robot 1's port");
    assert_fleet_gone(&out);
    assert_eq!(live["host"], "live", "{live}");
    let log = std::fs::read_to_string(out.join("logs/robot-1.log")).unwrap();
    // (The orchestrator's own `Stop` at the end is logged as "stopped by the orchestrator" too.)
    assert!(log.contains("refused a connection"), "{log}");
    // The key changes nothing of the outcome: the simulated pipeline's parts.
    let simulated = partition("simulate", &dir.join("sim"), &[]);
    assert_eq!(live["part_count"], 3, "{live}");
    assert_eq!(live["parts"], simulated["parts"], "{live}");
    let resolved = std::fs::read_to_string(out.join("config.resolved.toml")).unwrap();
    assert!(resolved.contains(key.to_str().unwrap()), "{resolved}");
    assert_secret_written_nowhere(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files.extend(walk(&path));
        } else {
            files.push(path);
        }
    }
    files
}
