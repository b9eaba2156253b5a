//! Bad input gets a clear error and a non-zero exit, never a panic.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::net::TcpStream;
use std::time::Duration;

use fleet_tests::*;

const LIMIT: Duration = Duration::from_secs(60);

fn fails_with(args: &[&str], needle: &str) {
    let output = orchestrator(args, LIMIT);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{args:?} succeeded");
    assert!(!stderr.contains("panicked"), "{args:?} panicked:\n{stderr}");
    assert!(stderr.contains(needle), "{args:?}: expected {needle:?} in:\n{stderr}");
}

fn config_file(label: &str, text: &str) -> std::path::PathBuf {
    let dir = fresh_out(label);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("config.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn config_errors_name_the_key() {
    let unknown = config_file("unknown-key", "robots = 2\nrobts = 3\n");
    fails_with(&["simulate", unknown.to_str().unwrap()], "robts");
    let wrong_type = config_file("wrong-type", "robots = \"two\"\n");
    fails_with(&["simulate", wrong_type.to_str().unwrap()], "robots");
    let nested = config_file("nested", "[timing]\nmove_ms = -3\n");
    fails_with(&["simulate", nested.to_str().unwrap()], "move_ms");
    fails_with(&["simulate", "/nonexistent/config.toml"], "/nonexistent/config.toml");
}

#[test]
fn map_errors_name_the_file_and_line() {
    fails_with(&["simulate", "--map", "/nonexistent/map.map"], "/nonexistent/map.map");
    let dir = fresh_out("bad-map");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.map");
    std::fs::write(&path, "type octile\nheight 3\nwidth 4\nmap\n....\n..x.\n....\n").unwrap();
    fails_with(&["simulate", "--map", path.to_str().unwrap()], "line 6");
}

#[test]
fn impossible_teams_are_refused() {
    fails_with(&["simulate", "--map", "tiny-rooms", "--robots", "500"], "do not fit");
    // Row 0, column 6 of tiny-rooms is its dividing wall.
    let on_wall = config_file("on-wall", "map = \"tiny-rooms\"\nrobots = 1\nstarts = [[0, 6]]\n");
    fails_with(&["simulate", on_wall.to_str().unwrap()], "not a free cell");
    fails_with(&["simulate", "--kill", "9@1", "--robots", "2"], "rank 9");
    fails_with(&["simulate", "--kill", "one@two"], "\"one\" is not a rank");
    fails_with(&["run", "--transport", "carrier-pigeon"], "carrier-pigeon");
}

#[test]
fn garbage_and_other_protocol_versions_on_a_tcp_port_are_dropped() {
    let _guard = fleet_lock();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let orchestrator_port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let peers = format!("robot-0=127.0.0.1:{port},orchestrator=127.0.0.1:{orchestrator_port}");
    let mut node = std::process::Command::new(bin("robot-node"))
        .args(["--rank", "0", "--transport", "tcp", "--peers", &peers])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let addr = format!("127.0.0.1:{port}");
    let connect = || {
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        loop {
            match TcpStream::connect(&addr) {
                Ok(stream) => return stream,
                Err(_) if std::time::Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
                Err(e) => panic!("robot-node never listened on {addr}: {e}"),
            }
        }
    };
    // Garbage: an HTTP request.
    connect().write_all(b"GET / HTTP/1.1\r\nHost: robot\r\n\r\n").unwrap();
    // A well-formed frame of another protocol version.
    let stop = wire::Message::OrchestratorToRobot(wire::messages::orchestrator_to_robot::Message::Stop);
    let mut frame = wire::encode(wire::Endpoint::Orchestrator, &stop).unwrap();
    frame[4..6].copy_from_slice(&999u16.to_le_bytes());
    let mut bytes = (frame.len() as u32).to_le_bytes().to_vec();
    bytes.extend_from_slice(&frame);
    connect().write_all(&bytes).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    assert!(node.try_wait().unwrap().is_none(), "robot-node died on bad input");
    // It still listens and obeys a proper Stop.
    let frame = wire::encode(wire::Endpoint::Orchestrator, &stop).unwrap();
    let mut bytes = (frame.len() as u32).to_le_bytes().to_vec();
    bytes.extend_from_slice(&frame);
    connect().write_all(&bytes).unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(status) = node.try_wait().unwrap() {
            break status;
        }
        if std::time::Instant::now() > deadline {
            let _ = node.kill();
            let _ = node.wait();
            panic!("robot-node ignored a valid Stop");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(node.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "{stderr}");
    assert!(stderr.contains("dropping connection"), "{stderr}");
    assert!(stderr.contains("protocol version mismatch: peer speaks version 999"), "{stderr}");
}

#[test]
fn a_run_without_the_fleet_binaries_names_the_build_command() {
    let dir = fresh_out("lonely");
    std::fs::create_dir_all(&dir).unwrap();
    let lonely = dir.join("orchestrator");
    std::fs::copy(bin("orchestrator"), &lonely).unwrap();
    let output = run_bounded(std::process::Command::new(&lonely).args(["run", "--out", dir.join("out").to_str().unwrap()]), LIMIT);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("world-server not found beside the orchestrator") && stderr.contains("cargo build --release"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn coverage_suite_inputs_are_checked() {
    // A closed value set is checked by the parser, which names the value and lists the allowed ones.
    fails_with(&["simulate", "--algorithm", "fats"], "invalid value 'fats' for '--algorithm");
    fails_with(&["simulate", "--robots", "0"], "at least 1");
    fails_with(&["simulate", "--trace", "some"], "invalid value 'some' for '--trace");
    fails_with(&["sweep", "--robots", "4,0", "--seeds", "1"], "team size of 0");
    fails_with(&["sweep", "--algorithms", "fast,nope", "--seeds", "1"], "invalid value 'nope' for '--algorithms");
    let dir = fresh_out("walls");
    std::fs::create_dir_all(&dir).unwrap();
    let walls = dir.join("walls.map");
    std::fs::write(&walls, "type octile\nheight 2\nwidth 3\nmap\n@@@\n@@@\n").unwrap();
    fails_with(&["simulate", "--map", walls.to_str().unwrap()], "no free cell");
    fails_with(&["sweep", "--maps", walls.to_str().unwrap(), "--seeds", "1", "--out", dir.join("s").to_str().unwrap()], "no free cell");
    let empty_axis = config_file("empty-axis", "maps = []\n");
    fails_with(&["sweep", empty_axis.to_str().unwrap()], "maps axis is empty");
    let unknown_key = config_file("experiment-key", "robot = [2]\n");
    fails_with(&["sweep", unknown_key.to_str().unwrap()], "robot");
    let bad_cell = config_file("cell-size", "cell_size = 1.5\n");
    fails_with(&["simulate", bad_cell.to_str().unwrap()], "cell size");
}

#[test]
fn formation_sweep_inputs_are_checked_with_exit_2() {
    let fails_2 = |args: &[&str], needle: &str| {
        let output = orchestrator(args, LIMIT);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{args:?}:\n{stderr}");
        assert!(!stderr.contains("panicked"), "{args:?} panicked:\n{stderr}");
        assert!(stderr.contains(needle), "{args:?}: expected {needle:?} in:\n{stderr}");
    };
    fails_2(&["sweep", "--mission", "formation", "--maps", "office"], "--maps is a coverage sweep setting");
    fails_2(&["sweep", "--mission", "formation", "--compare", "state:dk"], "--compare is a coverage sweep setting");
    fails_2(&["sweep", "--diameters", "1,2"], "--diameters is a formation sweep setting");
    fails_2(&["sweep", "--mission", "formation", "--algorithms", "state,fast"], "unknown formation algorithm \"fast\"");
    fails_2(&["sweep", "--mission", "formation", "--placements", "best,sideways"], "invalid value 'sideways' for '--placements");
    fails_2(&["sweep", "--mission", "formation", "--activation-probabilities", "0.5,2"], "in [0, 1]");
    fails_2(&["sweep", "--mission", "formation", "--robots", "40", "--diameters", "1"], "do not fit");
    fails_2(&["sweep", "--mission", "patrol"], "[possible values: coverage, formation, partition]");
    let coverage_key = config_file("formation-experiment", "mission = \"formation\"\nmax_iterations = 10\n");
    fails_2(&["sweep", coverage_key.to_str().unwrap()], "max_iterations is a coverage sweep setting");
    let clash = config_file("formation-teams", "mission = \"formation\"\n[[teams]]\nrobots = 10\ndiameters = [1.5]\n");
    fails_2(&["sweep", clash.to_str().unwrap(), "--robots", "5"], "drop --robots");
}
