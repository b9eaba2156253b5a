//! Fleets across hosts that nobody else can join: a TCP fleet reachable beyond this host needs
//! a fleet secret, and with one a stranger's frames are refused (wire/src/transport/auth.rs).
//! Everything here stays on loopback; "beyond this host" is tested by the refusal before any
//! process starts.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use fleet_tests::*;
use wire::messages::orchestrator_to_robot;
use wire::{Endpoint, Message};

const LIMIT: Duration = Duration::from_secs(120);
const SECRET: &str = FLEET_SECRET;

#[test]
fn a_fleet_reachable_beyond_this_host_needs_a_private_fleet_key_before_anything_starts() {
    let dir = fresh_out("security-refusals");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("run");
    let out_s = out.to_str().unwrap();
    let base = ["run", "--map", "tiny-rooms", "--robots", "2", "--transport", "tcp", "--bind", "0.0.0.0", "--out", out_s];
    let output = orchestrator(&base, LIMIT);
    assert_eq!(output.status.code(), Some(2), "{output:?}");
    assert!(String::from_utf8_lossy(&output.stderr).contains("--fleet-key-file"), "{output:?}");
    assert!(!out.join("fleet.json").exists(), "a refused run started a fleet");
    // A key others may read is refused too, naming the fix.
    let loose = fleet_key_file(&dir, 0o644);
    let mut args = base.to_vec();
    args.extend(["--fleet-key-file", loose.to_str().unwrap()]);
    let output = orchestrator(&args, LIMIT);
    assert_eq!(output.status.code(), Some(2), "{output:?}");
    assert!(String::from_utf8_lossy(&output.stderr).contains("chmod 600"), "{output:?}");
    assert!(!out.join("fleet.json").exists(), "a refused run started a fleet");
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
    let stop = Arc::new(AtomicBool::new(false));
    let stranger = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            use std::io::Write;
            let frame =
                wire::frame::encode(Endpoint::Orchestrator, &Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop)).unwrap();
            let mut bytes = (frame.len() as u32).to_le_bytes().to_vec();
            bytes.extend_from_slice(&frame);
            let mut attempts = 0u32;
            while !stop.load(Ordering::Relaxed) {
                if let Ok(mut stream) = std::net::TcpStream::connect_timeout(&port, Duration::from_millis(200)) {
                    let _ = stream.write_all(&bytes);
                    attempts += 1;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            attempts
        })
    };
    let out = dir.join("live");
    let output = orchestrator(&["run", config.to_str().unwrap(), "--out", out.to_str().unwrap(), "--json"], LIMIT);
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
    for entry in walk(&out) {
        let text = String::from_utf8_lossy(&std::fs::read(&entry).unwrap()).into_owned();
        assert!(!text.contains(SECRET), "{} contains the fleet secret", entry.display());
    }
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
