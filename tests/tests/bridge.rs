//! The real robot bridge against its emulator: `orchestrator bridge emulate` serves an e-puck's
//! stock SerCom firmware on a pseudo-terminal, and the same serial code a real robot meets
//! (`orchestrator bridge probe`, robot-node's e-puck body) talks to it.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fleet_tests::*;

const LIMIT: Duration = Duration::from_secs(120);

/// An emulator started by this test, stopped (SIGTERM) and reaped when dropped. Its stdout is
/// read on a thread as it comes (it prints a line whenever the wheels start or stop), so it
/// never blocks on a full pipe.
struct Emulator {
    child: Option<Child>,
    link: PathBuf,
    lines: std::sync::mpsc::Receiver<String>,
}

impl Emulator {
    fn start(link: &Path, extra: &[&str]) -> Emulator {
        let mut child = Command::new(bin("orchestrator"))
            .args(["bridge", "emulate", "--link"])
            .arg(link)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("starting the emulator");
        let deadline = Instant::now() + Duration::from_secs(10);
        while std::fs::symlink_metadata(link).is_err() {
            if Instant::now() > deadline || child.try_wait().unwrap().is_some() {
                let _ = child.kill();
                let _ = child.wait();
                panic!("the emulator did not create {}", link.display());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let stdout = child.stdout.take().unwrap();
        let (sender, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufRead::lines(std::io::BufReader::new(stdout)).map_while(Result::ok) {
                if sender.send(line).is_err() {
                    break;
                }
            }
        });
        Emulator { child: Some(child), link: link.to_owned(), lines }
    }

    /// The wheel speeds of the next start or stop the emulator reports within `limit`.
    fn next_wheels(&self, limit: Duration) -> Option<[i64; 2]> {
        let deadline = Instant::now() + limit;
        loop {
            let line = self.lines.recv_timeout(deadline.saturating_duration_since(Instant::now())).ok()?;
            if let Ok(value) = serde_json::from_str::<serde_json::Value>(&line) {
                if let Some(wheels) = value["wheels"].as_array() {
                    return Some([wheels[0].as_i64().unwrap(), wheels[1].as_i64().unwrap()]);
                }
            }
        }
    }

    /// Forgets what the emulator reported so far.
    fn drain(&self) {
        while self.lines.try_recv().is_ok() {}
    }

    /// Stops the emulator and returns the true final pose it printed.
    fn stop(mut self) -> serde_json::Value {
        let mut child = self.child.take().unwrap();
        send_signal(child.id(), libc::SIGTERM);
        let output = wait_output(&mut child, Duration::from_secs(10));
        assert!(output.status.success(), "the emulator failed: {output:?}");
        assert!(std::fs::symlink_metadata(&self.link).is_err(), "the emulator left its link behind");
        // The reader thread ends at the end of the pipe, after the last line.
        let last = self.lines.iter().last().expect("the emulator printed its final pose");
        serde_json::from_str::<serde_json::Value>(&last).unwrap()["stopped"].clone()
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Writes `DIR/fleet.toml`: FAST on tiny-rooms with 3 robots, seed 1, rank 1's body `body` (a
/// TOML inline table).
fn fleet_config(dir: &Path, body: &str) -> PathBuf {
    let config = dir.join("fleet.toml");
    std::fs::write(
        &config,
        format!("algorithm = \"fast\"\nmap = \"tiny-rooms\"\nrobots = 3\nseed = 1\n\n[[nodes]]\nrank = 1\nbody = {body}\n"),
    )
    .unwrap();
    config
}

#[test]
fn a_probe_reads_the_emulated_robot_and_its_wheels_move_when_nudged() {
    let dir = fresh_out("bridge-probe");
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("epuck");
    let emulator = Emulator::start(&link, &[]);
    let output = orchestrator(&["bridge", "probe", link.to_str().unwrap(), "--json", "--nudge-ms", "200", "--nudge-speed", "300"], LIMIT);
    assert!(output.status.success(), "probe failed: {}", String::from_utf8_lossy(&output.stderr));
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert!(report["version"].as_str().unwrap().contains("Version"), "{report}");
    assert_eq!(report["proximity"].as_array().unwrap().len(), 8, "{report}");
    // 300 steps/s for about 200 ms, plus the time between the D and the S requests.
    for wheel in report["nudge_steps"].as_array().unwrap() {
        let steps = wheel.as_i64().unwrap();
        assert!((50..=200).contains(&steps), "a wheel moved {steps} steps: {report}");
    }
    let pose = emulator.stop();
    assert!(pose["y_m"].as_f64().unwrap() > 0.005, "the nudge drove the robot north: {pose}");
}

#[test]
fn a_port_that_does_not_answer_or_does_not_exist_is_a_named_error() {
    let dir = fresh_out("bridge-bad-port");
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("no-such-port");
    let output = orchestrator(&["bridge", "probe", missing.to_str().unwrap()], LIMIT);
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("cannot open the serial port"), "{output:?}");
    // A plain file is no serial port either.
    let file = dir.join("not-a-tty");
    std::fs::write(&file, "").unwrap();
    let output = orchestrator(&["bridge", "probe", file.to_str().unwrap(), "--reply-ms", "200"], LIMIT);
    assert_eq!(output.status.code(), Some(2), "{output:?}");
    // A serial port that never answers: a robot that is off, or not running SerCom. Neither
    // the probe nor a robot-node starts on it.
    let (_master, silent) = serialport::TTYPort::pair().unwrap();
    let silent_path = serialport::SerialPort::name(&silent).unwrap();
    let output = orchestrator(&["bridge", "probe", &silent_path, "--reply-ms", "200"], LIMIT);
    assert_eq!(output.status.code(), Some(2), "{output:?}");
    assert!(String::from_utf8_lossy(&output.stderr).contains("no answer to 'V' within 200ms"), "{output:?}");
    let output = run_bounded(
        Command::new(bin("robot-node")).args([
            "--rank",
            "0",
            "--fleet",
            "bridge-silent-test",
            "--epuck",
            &silent_path,
            "--reply-ms",
            "200",
        ]),
        LIMIT,
    );
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("no answer to 'V' within 200ms"), "{output:?}");
    let emulate_over_a_file = orchestrator(&["bridge", "emulate", "--link", file.to_str().unwrap()], LIMIT);
    assert_eq!(emulate_over_a_file.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&emulate_over_a_file.stderr).contains("is not a symbolic link"), "{emulate_over_a_file:?}");
}

/// The `moved` events of `rank` in the run's `trace.jsonl`, in order.
fn moves_of(out: &Path, rank: u64) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out.join("trace.jsonl"))
        .unwrap()
        .lines()
        .map(|line| serde_json::from_str::<serde_json::Value>(line).unwrap())
        .filter(|record| record["rank"] == rank && record["event"]["moved"].is_object())
        .map(|record| record["event"]["moved"].clone())
        .collect()
}

/// The centre of a trace cell in the e-puck body's floor frame (robot-node/src/body.rs).
fn centre(cell: &serde_json::Value, cell_m: f64) -> [f64; 2] {
    let (row, col) = (cell["row"].as_f64().unwrap(), cell["col"].as_f64().unwrap());
    [(col + 0.5) * cell_m, -(row + 0.5) * cell_m]
}

/// The offsets from a cell's centre to its own (zero) and its eight neighbours' centres.
fn neighbour_offsets(cell_m: f64) -> impl Iterator<Item = [f64; 2]> {
    (-1..=1).flat_map(move |dr: i32| (-1..=1).map(move |dc: i32| [f64::from(dc) * cell_m, f64::from(dr) * cell_m]))
}

/// The distance from `p` to the segment from `a` to `b`.
fn distance_to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (ab, ap) = ([b[0] - a[0], b[1] - a[1]], [p[0] - a[0], p[1] - a[1]]);
    let length_squared = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if length_squared == 0.0 { 0.0 } else { ((ap[0] * ab[0] + ap[1] * ab[1]) / length_squared).clamp(0.0, 1.0) };
    (ap[0] - t * ab[0]).hypot(ap[1] - t * ab[1])
}

#[test]
fn a_fast_fleet_with_an_emulated_epuck_decides_as_the_simulated_one_and_the_robot_ends_where_the_world_says() {
    let _guard = fleet_lock();
    for transport in ["iceoryx2", "tcp"] {
        let dir = fresh_out(&format!("bridge-fleet-{transport}"));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("epuck1");
        let config = fleet_config(&dir, &format!("{{ kind = \"epuck\", port = \"{}\", control_ms = 2 }}", link.display()));
        let emulator = Emulator::start(&link, &["--speedup", "20"]);
        let live_out = dir.join("live");
        let output = orchestrator(
            &["run", config.to_str().unwrap(), "--transport", transport, "--out", live_out.to_str().unwrap(), "--json"],
            LIMIT,
        );
        let live = metrics_of(&output);
        assert!(output.status.success(), "{transport}: {}", String::from_utf8_lossy(&output.stderr));
        let pose = emulator.stop();
        assert_fleet_gone(&live_out);
        let sim_out = dir.join("sim");
        let output = orchestrator(&["simulate", config.to_str().unwrap(), "--out", sim_out.to_str().unwrap(), "--json"], LIMIT);
        let simulated = metrics_of(&output);
        for key in ["completed", "iterations", "total_moves", "redundant_moves"] {
            assert_eq!(live[key], simulated[key], "{transport}: {key}");
        }
        assert_eq!(live["completed"], true);
        // Where the world put robot 1's body, against where the emulated robot truly stopped
        // (the emulator starts at its origin, the body at its start cell's centre).
        let moves: Vec<serde_json::Value> = moves_of(&live_out, 1);
        assert!(moves.len() > 5, "{transport}: robot 1 moved {} times", moves.len());
        let [start_x, start_y] = centre(&moves[0]["from"], 0.1);
        let [end_x, end_y] = centre(&moves[moves.len() - 1]["to"], 0.1);
        let (x, y) = (pose["x_m"].as_f64().unwrap(), pose["y_m"].as_f64().unwrap());
        // The robot stands where the world last put it, or, when the mission completed while it
        // drove its next move (which the world then never applied), somewhere on the way to a
        // neighbouring cell: the node's exit stops the wheels at once (docs/bridge.md).
        let last = [end_x - start_x, end_y - start_y];
        let miss = neighbour_offsets(0.1)
            .map(|[dx, dy]| distance_to_segment([x, y], last, [last[0] + dx, last[1] + dy]))
            .fold(f64::INFINITY, f64::min);
        assert!(miss < 0.01, "{transport}: the robot stopped {miss} m from its last cell and the ways out of it ({pose})");
    }
}

/// What the bridge process of `rank` logged (`logs/bridge-R.log`).
fn bridge_log(out: &Path, rank: u16) -> String {
    std::fs::read_to_string(out.join("logs").join(format!("bridge-{rank}.log"))).unwrap_or_default()
}

/// The next line `stream` receives (without its line end), `None` at the end of the stream.
fn read_line(stream: &mut std::os::unix::net::UnixStream) -> Option<String> {
    use std::io::Read;
    let mut line = Vec::new();
    let mut byte = [0u8; 1];
    loop {
        match stream.read(&mut byte) {
            Ok(0) => return None,
            Ok(_) if byte[0] == b'\n' => return Some(String::from_utf8_lossy(&line).trim_end_matches('\r').to_owned()),
            Ok(_) => line.push(byte[0]),
            Err(error) => panic!("reading from the bridge: {error}"),
        }
    }
}

/// Connects to a bridge process's socket as a robot-node would.
fn node_of(socket: &Path) -> std::os::unix::net::UnixStream {
    let stream = std::os::unix::net::UnixStream::connect(socket).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    stream
}

#[test]
fn a_killed_orchestrator_has_its_bridge_processes_stop_their_driving_robots() {
    let _guard = fleet_lock();
    let dir = fresh_out("bridge-orphan");
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("epuck1");
    let config = fleet_config(&dir, &format!("{{ kind = \"epuck\", port = \"{}\" }}", link.display()));
    let emulator = Emulator::start(&link, &["--speedup", "1"]);
    let out = dir.join("live");
    // Over TCP: the orchestrator is SIGKILLed, so it cannot clean iceoryx2's files up itself.
    let mut run = spawn_orchestrator(&["run", config.to_str().unwrap(), "--transport", "tcp", "--out", out.to_str().unwrap(), "--json"]);
    loop {
        match emulator.next_wheels(LIMIT) {
            Some([0, 0]) => {}
            Some(_) => break,
            None => panic!("the emulated robot never drove"),
        }
    }
    emulator.drain();
    run.kill().unwrap();
    run.wait().unwrap();
    // The kernel sends each fleet process SIGTERM as its parent dies: the bridge stops the robot.
    assert_eq!(emulator.next_wheels(Duration::from_secs(10)), Some([0, 0]));
    assert_fleet_gone(&out);
    let log = bridge_log(&out, 1);
    assert!(log.contains("the bridge process was told to end") && log.contains("stopped the robot (it acknowledged S)"), "{log}");
    assert!(!out.join("bridge-1.sock").exists(), "the bridge's socket was left behind");
    assert_eq!(emulator.stop()["wheel_speeds"], serde_json::json!([0, 0]));
}

#[test]
fn the_bridge_process_relays_and_refuses_a_bad_line_or_a_second_node_and_stops_the_robot_each_time() {
    use std::io::Write;
    let _guard = fleet_lock();
    let dir = fresh_out("bridge-hold");
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("epuck");
    let emulator = Emulator::start(&link, &[]);
    let hold = |port: &Path, socket: &Path, extra: &[&str]| {
        let mut args = vec!["bridge", "hold", "--port", port.to_str().unwrap(), "--listen", socket.to_str().unwrap()];
        args.extend(extra);
        orchestrator(&args, Duration::from_secs(10))
    };
    // Bad flags and files: exit 2 and a named error.
    let refused = [
        (hold(&link, &dir.join("a.sock"), &["--heartbeat-ms", "0"]), "--heartbeat-ms must be at least 1"),
        (hold(&dir.join("nothing"), &dir.join("b.sock"), &[]), "cannot open the serial port"),
        (
            {
                std::fs::write(dir.join("file.sock"), "a file").unwrap();
                hold(&link, &dir.join("file.sock"), &[])
            },
            "exists and is not a socket",
        ),
    ];
    for (output, named) in refused {
        assert_eq!(output.status.code(), Some(2), "{output:?}");
        assert!(String::from_utf8_lossy(&output.stderr).contains(named), "{output:?}");
    }
    let socket = dir.join("bridge.sock");
    let log_path = dir.join("bridge.log");
    let mut bridge = KillOnDrop(
        Command::new(bin("orchestrator"))
            .args(["bridge", "hold", "--port", link.to_str().unwrap(), "--listen", socket.to_str().unwrap(), "--heartbeat-ms", "2000"])
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log_path).unwrap())
            .spawn()
            .unwrap(),
    );
    let deadline = Instant::now() + Duration::from_secs(10);
    while !socket.exists() {
        assert!(Instant::now() < deadline && bridge.try_wait().unwrap().is_none(), "the bridge never listened");
        std::thread::sleep(Duration::from_millis(10));
    }
    // Lines are relayed as they are, the wheel speeds clamped to the firmware's range.
    let mut node = node_of(&socket);
    node.write_all(b"D,300,5000\r").unwrap();
    assert_eq!(read_line(&mut node).as_deref(), Some("d"));
    node.write_all(b"E\r").unwrap();
    assert_eq!(read_line(&mut node).as_deref(), Some("e,300,1000"));
    assert_eq!(emulator.next_wheels(Duration::from_secs(5)), Some([300, 1000]));
    // One node at a time: a second one's connection is closed at once, the first goes on.
    let mut second = node_of(&socket);
    assert_eq!(read_line(&mut second), None);
    node.write_all(b"E\r").unwrap();
    assert_eq!(read_line(&mut node).as_deref(), Some("e,300,1000"));
    // A line the bridge does not relay stops the robot and ends the session.
    node.write_all(b"X,1\r").unwrap();
    assert_eq!(read_line(&mut node), None);
    assert_eq!(emulator.next_wheels(Duration::from_secs(5)), Some([0, 0]));
    // The next node is served; a closed connection stops its robot too.
    let mut third = node_of(&socket);
    third.write_all(b"D,100,100\r").unwrap();
    assert_eq!(read_line(&mut third).as_deref(), Some("d"));
    assert_eq!(emulator.next_wheels(Duration::from_secs(5)), Some([100, 100]));
    drop(third);
    assert_eq!(emulator.next_wheels(Duration::from_secs(5)), Some([0, 0]));
    // SIGTERM: the robot is stopped again, the socket removed, exit 0.
    let mut fourth = node_of(&socket);
    fourth.write_all(b"D,-200,200\r").unwrap();
    assert_eq!(read_line(&mut fourth).as_deref(), Some("d"));
    assert_eq!(emulator.next_wheels(Duration::from_secs(5)), Some([-200, 200]));
    send_signal(bridge.id(), libc::SIGTERM);
    let status = wait_output(&mut bridge, Duration::from_secs(10)).status;
    assert!(status.success(), "{status:?}");
    assert_eq!(emulator.next_wheels(Duration::from_secs(5)), Some([0, 0]));
    assert!(!socket.exists(), "the socket was left behind");
    let log = std::fs::read_to_string(&log_path).unwrap();
    for said in [
        "refused a second robot-node",
        "refused the robot-node's line \"X,1\"",
        "the robot-node closed its connection",
        "the bridge process was told to end left=-200 right=200",
    ] {
        assert!(log.contains(said), "{said:?} not in the log:\n{log}");
    }
    assert_eq!(log.matches("stopped the robot (it acknowledged S)").count(), 3, "{log}");
    emulator.stop();
}

#[test]
fn a_killed_bridged_node_has_its_robot_stopped_by_its_bridge_process_and_the_others_finish() {
    let _guard = fleet_lock();
    let dir = fresh_out("bridge-kill");
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("epuck1");
    let config = fleet_config(&dir, &format!("{{ kind = \"epuck\", port = \"{}\", control_ms = 2 }}", link.display()));
    // The stock firmware has no watchdog: without the bridge's S the robot would drive on.
    let emulator = Emulator::start(&link, &["--speedup", "20"]);
    let out = dir.join("live");
    let output = orchestrator(&["run", config.to_str().unwrap(), "--kill", "1@20", "--out", out.to_str().unwrap(), "--json"], LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(metrics["completed"], true);
    assert_eq!(metrics["cells_unvisited"], 0);
    let pose = emulator.stop();
    assert_eq!(pose["wheel_speeds"], serde_json::json!([0, 0]), "{pose}");
    // The bridge stopped the robot as the killed node's connection dropped (and again at the
    // end, when the orchestrator ended it). A killed peer's socket reads as closed, or as a
    // failed write (EPIPE) if the bridge was writing to it at that moment: both are the drop.
    let log = bridge_log(&out, 1);
    let dropped = log.contains("the robot-node closed its connection") || log.contains("the connection to the robot-node failed");
    assert!(dropped && log.contains("stopped the robot (it acknowledged S)"), "{log}");
    assert!(!out.join("bridge-1.sock").exists(), "the bridge's socket was left behind");
    assert_fleet_gone(&out);
}

#[test]
fn a_frozen_bridged_node_has_its_driving_robot_stopped_by_its_bridge_process_and_the_others_finish() {
    let _guard = fleet_lock();
    let dir = fresh_out("bridge-freeze");
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("epuck1");
    let config = fleet_config(&dir, &format!("{{ kind = \"epuck\", port = \"{}\" }}", link.display()));
    // At real speed a move takes about a second, so the node is frozen in the middle of one.
    let emulator = Emulator::start(&link, &["--speedup", "1"]);
    let out = dir.join("live");
    let mut run = spawn_orchestrator(&["run", config.to_str().unwrap(), "--out", out.to_str().unwrap(), "--json"]);
    let node = wait_for_pid(&out, Some(1));
    let fleet = std::fs::read_to_string(out.join("fleet.json")).unwrap();
    let entries: serde_json::Value = serde_json::from_str(&fleet).unwrap();
    let role = entries.as_array().unwrap().iter().find(|e| e["pid"] == node).map(|e| e["role"].clone());
    assert_eq!(role, Some(serde_json::json!("robot-node")), "{fleet}");
    // Wheels turning: the node has just sent a D with speeds that are not zero.
    let mut turning = None;
    while turning.is_none() {
        match emulator.next_wheels(LIMIT) {
            Some([0, 0]) => {}
            Some(wheels) => turning = Some(wheels),
            None => panic!("the emulated robot never drove"),
        }
    }
    emulator.drain();
    send_signal(node, libc::SIGSTOP);
    // Frozen, the node can send nothing: only its bridge process can stop the wheels.
    let stopped = emulator.next_wheels(Duration::from_secs(10));
    // The bridge logs the stop once the robot's acknowledgement is in, just after the wheels stop.
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut log = bridge_log(&out, 1);
    while !log.contains("stopped the robot (it acknowledged S)") && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
        log = bridge_log(&out, 1);
    }
    send_signal(node, libc::SIGCONT);
    assert_eq!(stopped, Some([0, 0]), "the frozen node's robot kept driving; bridge log:\n{log}");
    assert!(log.contains("no request or heartbeat from the robot-node"), "{log}");
    assert!(log.contains("stopped the robot (it acknowledged S)"), "{log}");
    // The bridge logged the speeds the robot was driving at when it stopped it.
    let stop_line = log.lines().find(|line| line.contains("stopping the robot") && line.contains("heartbeat")).unwrap();
    assert!(!stop_line.contains("left=0 right=0"), "the robot had already stopped when the node froze: {stop_line}");
    // Thawed, the node finds its link closed, fails as a robot does, and the others finish.
    let output = wait_output(&mut run, LIMIT);
    assert!(output.status.success(), "the run failed");
    let metrics = metrics_of(&output);
    assert_eq!(metrics["completed"], true, "{metrics}");
    assert_eq!(metrics["cells_unvisited"], 0, "{metrics}");
    let pose = emulator.stop();
    assert_eq!(pose["wheel_speeds"], serde_json::json!([0, 0]), "{pose}");
    assert_fleet_gone(&out);
}

/// A robot adapter of the bridge protocol started by this test (an example client), its stdout
/// read line by line on a thread; killed and reaped when dropped.
struct Adapter {
    child: Child,
    lines: std::sync::mpsc::Receiver<String>,
    address: String,
}

impl Adapter {
    fn start(command: &mut Command) -> Adapter {
        let mut child = command
            .arg("--listen")
            .arg("127.0.0.1:0")
            .arg("--speedup")
            .arg("20")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("starting the adapter");
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            use std::io::BufRead;
            for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let first = match lines.recv_timeout(Duration::from_secs(20)) {
            Ok(line) => line,
            Err(error) => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("the adapter did not say where it listens: {error}");
            }
        };
        let address = first.strip_prefix("listening on ").unwrap_or_else(|| panic!("{first:?}")).to_owned();
        Adapter { child, lines, address }
    }

    /// Kills the adapter and returns the arrivals it printed.
    fn stop(mut self) -> Vec<serde_json::Value> {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let mut arrivals = Vec::new();
        while let Ok(line) = self.lines.recv_timeout(Duration::from_secs(2)) {
            arrivals.push(serde_json::from_str(&line).unwrap());
        }
        arrivals
    }
}

impl Drop for Adapter {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// FAST on tiny-rooms with 3 robots, rank 1 behind the bridge protocol served by `adapter`:
/// the same decisions as the simulated run, and the adapter's robot ends at the centre of the
/// last cell the world recorded for rank 1.
fn bridged_run_matches_the_simulated_one(adapter: Adapter, label: &str, run_flags: &[&str]) {
    let dir = fresh_out(label);
    std::fs::create_dir_all(&dir).unwrap();
    let config = fleet_config(&dir, &format!("{{ kind = \"bridge\", address = \"{}\" }}", adapter.address));
    let live_out = dir.join("live");
    let mut args = vec!["run", config.to_str().unwrap(), "--out", live_out.to_str().unwrap(), "--json"];
    args.extend(run_flags);
    let output = orchestrator(&args, LIMIT);
    let live = metrics_of(&output);
    assert!(output.status.success(), "{label}: {}", String::from_utf8_lossy(&output.stderr));
    assert_fleet_gone(&live_out);
    let arrivals = adapter.stop();
    let sim_out = dir.join("sim");
    let simulated = metrics_of(&orchestrator(&["simulate", config.to_str().unwrap(), "--out", sim_out.to_str().unwrap(), "--json"], LIMIT));
    for key in ["completed", "iterations", "total_moves", "redundant_moves"] {
        assert_eq!(live[key], simulated[key], "{label}: {key}");
    }
    let moves: Vec<serde_json::Value> = moves_of(&live_out, 1);
    assert_eq!(arrivals.len(), moves.len(), "{label}: one arrival per move the world recorded");
    let [x, y] = centre(&moves[moves.len() - 1]["to"], 0.1);
    let last = &arrivals[arrivals.len() - 1];
    let miss = (last["x_m"].as_f64().unwrap() - x).hypot(last["y_m"].as_f64().unwrap() - y);
    assert!(miss < 1e-9, "{label}: the adapter's robot ended {miss} m from the last cell's centre");
}

#[test]
fn the_rust_example_adapter_drives_a_bridged_robot_that_decides_as_the_simulated_one() {
    let _guard = fleet_lock();
    let example = bin_dir().join("examples/robot_adapter");
    assert!(example.is_file(), "{} is missing: `cargo test --workspace` builds the examples", example.display());
    bridged_run_matches_the_simulated_one(Adapter::start(&mut Command::new(example)), "bridge-rust-adapter", &[]);
}

#[test]
fn the_python_example_adapter_drives_a_bridged_robot_that_decides_as_the_simulated_one() {
    let _guard = fleet_lock();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bridge/examples/robot_adapter.py");
    let mut command = Command::new("python3");
    command.arg("-u").arg(script);
    bridged_run_matches_the_simulated_one(Adapter::start(&mut command), "bridge-python-adapter", &[]);
}

/// With the fleet secret (docs/bridge-protocol.md, "Authentication"): each example adapter
/// (the Rust one, and the Python one a ROS 2 user starts from) refuses a stranger that speaks the
/// protocol but has no secret (its goal is never driven: the adapter's arrivals are exactly the
/// fleet's moves) and a robot-node without the secret, then drives the robot of a fleet run with
/// the secret as the simulated run decides.
#[test]
fn keyed_adapters_refuse_strangers_and_drive_the_robot_of_a_fleet_with_the_secret() {
    use std::io::{BufRead, Write};
    let _guard = fleet_lock();
    let dir = fresh_out("bridge-keyed-adapter");
    std::fs::create_dir_all(&dir).unwrap();
    let key = fleet_key_file(&dir, 0o600);
    let example = bin_dir().join("examples/robot_adapter");
    assert!(example.is_file(), "{} is missing: `cargo test --workspace` builds the examples", example.display());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bridge/examples/robot_adapter.py");
    let mut python = Command::new("python3");
    python.arg("-u").arg(script);
    for (label, mut command) in [("rust", Command::new(example)), ("python", python)] {
        command.arg("--key-file").arg(&key);
        let adapter = Adapter::start(&mut command);

        let stranger = std::net::TcpStream::connect(&adapter.address).unwrap();
        stranger.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let mut reader = std::io::BufReader::new(stranger.try_clone().unwrap());
        let mut challenge = String::new();
        reader.read_line(&mut challenge).unwrap();
        assert!(challenge.starts_with("{\"challenge\":{\"nonce\":\""), "{label}: {challenge:?}");
        (&stranger)
            .write_all(
                b"{\"hello\":{\"protocol\":\"mrc-bridge\",\"version\":1,\"rank\":1}}\n{\"goal\":{\"id\":1,\"x_m\":0.25,\"y_m\":-0.25}}\n",
            )
            .unwrap();
        let mut answer = String::new();
        let read = reader.read_line(&mut answer).unwrap_or(0);
        assert_eq!((read, answer.as_str()), (0, ""), "{label}: the adapter answered a stranger");

        let unkeyed = ["--rank", "1", "--fleet", "bridge-keyed-test", "--bridge", &adapter.address];
        let unkeyed = run_bounded(Command::new(bin("robot-node")).args(unkeyed), LIMIT);
        assert!(!unkeyed.status.success(), "{label}");
        let stderr = String::from_utf8_lossy(&unkeyed.stderr);
        assert!(stderr.contains("asks for the fleet secret") && stderr.contains("--fleet-key-file"), "{label}: {stderr}");

        let flags = ["--fleet-key-file", key.to_str().unwrap()];
        bridged_run_matches_the_simulated_one(adapter, &format!("bridge-keyed-fleet-{label}"), &flags);
    }
}

/// A robot-node given the secret refuses an adapter that does not authenticate (one that
/// begins with its `hello`), naming what is missing; and a fleet whose adapter is beyond this
/// host is refused before anything starts unless it has the secret.
#[test]
fn a_bridge_without_authentication_is_refused_by_a_keyed_node_and_beyond_this_host() {
    let dir = fresh_out("bridge-unauthenticated");
    std::fs::create_dir_all(&dir).unwrap();
    let key = fleet_key_file(&dir, 0o600);
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let address = listener.local_addr().unwrap().to_string();
    let server = std::thread::spawn(move || {
        use std::io::Write;
        let (mut stream, _) = listener.accept().unwrap();
        stream.write_all(b"{\"hello\":{\"protocol\":\"mrc-bridge\",\"version\":1,\"robot\":\"open adapter\"}}\n").unwrap();
        std::thread::sleep(Duration::from_millis(500));
    });
    let keyed = ["--rank", "1", "--fleet", "bridge-unauthenticated-test", "--bridge", &address, "--bridge-key-file", key.to_str().unwrap()];
    let output = run_bounded(Command::new(bin("robot-node")).args(keyed), LIMIT);
    server.join().unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("not the challenge of an authenticated adapter"), "{stderr}");

    // 198.18.0.0/15 is for tests; nothing is contacted, the run is refused first.
    let config = fleet_config(&dir, "{ kind = \"bridge\", address = \"198.18.0.12:7400\" }");
    let out = dir.join("run");
    let output = orchestrator(&["run", config.to_str().unwrap(), "--out", out.to_str().unwrap()], LIMIT);
    assert_eq!(output.status.code(), Some(2), "{output:?}");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("198.18.0.12:7400") && stderr.contains("--fleet-key-file"), "{stderr}");
    assert!(!out.join("fleet.json").exists(), "a refused run started a fleet");
}

#[test]
fn a_bridged_robot_whose_adapter_dies_is_a_failed_robot_and_the_others_finish() {
    let _guard = fleet_lock();
    let example = bin_dir().join("examples/robot_adapter");
    assert!(example.is_file(), "{} is missing: `cargo test --workspace` builds the examples", example.display());
    let adapter = Adapter::start(&mut Command::new(example));
    let dir = fresh_out("bridge-adapter-dies");
    std::fs::create_dir_all(&dir).unwrap();
    let config = fleet_config(&dir, &format!("{{ kind = \"bridge\", address = \"{}\" }}", adapter.address));
    let out = dir.join("live");
    let mut run = spawn_orchestrator(&["run", config.to_str().unwrap(), "--out", out.to_str().unwrap(), "--json"]);
    // Once the robot has arrived somewhere, its adapter dies.
    let first = adapter.lines.recv_timeout(Duration::from_secs(60)).expect("the bridged robot arrived somewhere");
    assert!(first.contains("arrived"), "{first}");
    drop(adapter);
    let output = wait_output(&mut run, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(metrics["completed"], true);
    assert_eq!(metrics["cells_unvisited"], 0);
    let failed: Vec<u64> = metrics["failures"].as_array().unwrap().iter().map(|f| f["rank"].as_u64().unwrap()).collect();
    assert_eq!(failed, [1], "{metrics}");
    let log = std::fs::read_to_string(out.join("logs/robot-1.log")).unwrap();
    assert!(log.contains("closed the connection"), "{log}");
    assert_fleet_gone(&out);
}

#[test]
fn a_bridge_that_speaks_another_version_is_refused_at_start() {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let address = listener.local_addr().unwrap().to_string();
    let server = std::thread::spawn(move || {
        use std::io::Write;
        let (mut stream, _) = listener.accept().unwrap();
        stream.write_all(b"{\"hello\":{\"protocol\":\"mrc-bridge\",\"version\":9,\"robot\":\"from the future\"}}\n").unwrap();
        std::thread::sleep(Duration::from_millis(500));
    });
    let output =
        run_bounded(Command::new(bin("robot-node")).args(["--rank", "1", "--fleet", "bridge-version-test", "--bridge", &address]), LIMIT);
    server.join().unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("version 9") && stderr.contains("version 1"), "{stderr}");
}

#[test]
fn the_sim_to_real_check_passes_a_sound_config_and_refuses_one_that_asks_too_much_of_the_robot() {
    let dir = fresh_out("bridge-check");
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str, body: &str, timing: &str| {
        let path = dir.join(name);
        std::fs::write(
            &path,
            format!("algorithm = \"fast\"\nmap = \"tiny-rooms\"\nrobots = 3\nseed = 1\n{timing}\n[[nodes]]\nrank = 1\nbody = {body}\n"),
        )
        .unwrap();
        path
    };
    let sound = write("sound.toml", "{ kind = \"epuck\", port = \"nowhere\" }", "");
    let output = orchestrator(&["check", sound.to_str().unwrap(), "--json"], LIMIT);
    assert!(output.status.success(), "{output:?}");
    let findings: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert!(findings["refused"].as_array().unwrap().is_empty(), "{findings}");
    let notes = findings["notes"].to_string();
    assert!(notes.contains("moves in the simulated run"), "{notes}");
    // Cells smaller than the robot, a move limit shorter than a step, and a t2 that would make
    // the others take its driving for a failure: each named.
    let greedy =
        write("greedy.toml", "{ kind = \"epuck\", port = \"nowhere\", cell_m = 0.05, move_limit_ms = 500 }", "[timing]\nt2_ms = 5.0\n");
    let output = orchestrator(&["check", greedy.to_str().unwrap(), "--json"], LIMIT);
    assert_eq!(output.status.code(), Some(2), "{output:?}");
    let findings: serde_json::Value = serde_json::from_str(String::from_utf8_lossy(&output.stdout).lines().next().unwrap()).unwrap();
    let refused = findings["refused"].to_string();
    for reason in ["narrower than an e-puck", "move limit", "t2_ms"] {
        assert!(refused.contains(reason), "{reason}: {refused}");
    }
    // `run` performs the check first and starts nothing when it refuses.
    let out = dir.join("refused-run");
    let output = orchestrator(&["run", greedy.to_str().unwrap(), "--out", out.to_str().unwrap()], LIMIT);
    assert_eq!(output.status.code(), Some(2), "{output:?}");
    assert!(String::from_utf8_lossy(&output.stderr).contains("sim-to-real check refused"), "{output:?}");
    assert!(!out.exists(), "a refused run wrote {}", out.display());
}

/// The formation's starts in the e-puck test below: five robots near a 1 m circle, unevenly
/// spaced, so every robot has somewhere to go.
const FORMATION_STARTS: [[f64; 2]; 5] = [[0.5, 0.0], [0.2, 0.45], [-0.45, 0.2], [-0.35, -0.35], [0.15, -0.47]];

#[test]
fn the_sim_to_real_check_of_a_formation_passes_one_epuck_and_refuses_colliding_ones_and_a_small_arena() {
    let dir = fresh_out("bridge-formation-check");
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str, positions: &[[f64; 2]], arena: &str, epucks: &[u16]| {
        let positions: Vec<String> = positions.iter().map(|[x, y]| format!("[{x}, {y}]")).collect();
        let mut text = format!(
            "mission = \"formation\"\nalgorithm = \"state\"\nrobots = {}\nseed = 4\n\n[formation]\npositions = [{}]\n{arena}\n",
            positions.len(),
            positions.join(", ")
        );
        for rank in epucks {
            text.push_str(&format!("\n[[nodes]]\nrank = {rank}\nbody = {{ kind = \"epuck\", port = \"nowhere-{rank}\" }}\n"));
        }
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let check = |config: &Path| {
        let output = orchestrator(&["check", config.to_str().unwrap(), "--json"], LIMIT);
        let findings: serde_json::Value = serde_json::from_str(String::from_utf8_lossy(&output.stdout).lines().next().unwrap()).unwrap();
        (output.status.code(), findings["refused"].to_string(), findings["notes"].to_string())
    };
    let sound = write("sound.toml", &FORMATION_STARTS, "", &[1]);
    let (code, refused, notes) = check(&sound);
    assert_eq!(code, Some(0), "{refused}");
    assert_eq!(refused, "[]");
    for note in ["converges when simulated", "no arena given", "robot 1: its fastest stretch"] {
        assert!(notes.contains(note), "{note}: {notes}");
    }
    // Two e-pucks whose bodies overlap where they start.
    let mut crowded = FORMATION_STARTS;
    crowded[1] = [0.54, 0.02];
    let (code, refused, _) = check(&write("overlapping.toml", &crowded, "", &[0, 1]));
    assert_eq!(code, Some(2), "{refused}");
    assert!(refused.contains("robots 0 and 1 (both real) would collide: their centres come 0.0447 m apart at 0.00 s"), "{refused}");
    // Two e-pucks that the formation drives into each other: STATE, 10 robots scattered on a
    // 0.6 m circle, seed 1 (found by trying seeds: robots 1 and 7 meet 1.2 s in).
    let driven = dir.join("driven.toml");
    std::fs::write(
        &driven,
        "mission = \"formation\"\nalgorithm = \"state\"\nrobots = 10\nseed = 1\n[formation]\ndiameter = 0.6\nplacement = \"scattered\"\n\
         [[nodes]]\nrank = 1\nbody = { kind = \"epuck\", port = \"a\" }\n[[nodes]]\nrank = 7\nbody = { kind = \"epuck\", port = \"b\" }\n",
    )
    .unwrap();
    let (code, refused, _) = check(&driven);
    assert_eq!(code, Some(2), "{refused}");
    assert!(refused.contains("robots 1 and 7 (both real) would collide: their centres come 0.0700 m apart at 1.20 s"), "{refused}");
    // An arena the formation's real robot does not fit in: robot 1 starts at y = 0.45.
    let small = write("small-arena.toml", &FORMATION_STARTS, "arena = [-0.6, -0.6, 0.6, 0.4]", &[1]);
    let (code, refused, _) = check(&small);
    assert_eq!(code, Some(2), "{refused}");
    assert!(refused.contains("robot 1 leaves the arena [-0.6, -0.6, 0.6, 0.4] m"), "{refused}");
    // `run` performs the check first and starts nothing when it refuses.
    let out = dir.join("refused-run");
    let output = orchestrator(&["run", small.to_str().unwrap(), "--out", out.to_str().unwrap()], LIMIT);
    assert_eq!(output.status.code(), Some(2), "{output:?}");
    assert!(String::from_utf8_lossy(&output.stderr).contains("sim-to-real check refused"), "{output:?}");
    assert!(!out.exists(), "a refused run wrote {}", out.display());
}

#[test]
fn a_state_formation_with_emulated_epucks_converges_and_the_world_puts_them_where_they_stopped() {
    let _guard = fleet_lock();
    // iceoryx2 with two e-pucks, TCP with one.
    for (transport, epucks) in [("iceoryx2", &[1u16, 3][..]), ("tcp", &[2u16][..])] {
        let dir = fresh_out(&format!("bridge-formation-{transport}"));
        std::fs::create_dir_all(&dir).unwrap();
        let positions: Vec<String> = FORMATION_STARTS.iter().map(|[x, y]| format!("[{x}, {y}]")).collect();
        let mut text = format!(
            "mission = \"formation\"\nalgorithm = \"state\"\nrobots = 5\nseed = 4\n\n[formation]\npositions = [{}]\n",
            positions.join(", ")
        );
        let mut emulators = Vec::new();
        for rank in epucks {
            let link = dir.join(format!("epuck{rank}"));
            text.push_str(&format!(
                "\n[[nodes]]\nrank = {rank}\nbody = {{ kind = \"epuck\", port = \"{}\", control_ms = 2 }}\n",
                link.display()
            ));
            // Facing +x, as the world's bodies start: the emulator's frame is then the world's,
            // shifted to the robot's start.
            emulators.push((*rank, Emulator::start(&link, &["--speedup", "20", "--pose", "0,0,0"])));
        }
        let config = dir.join("formation.toml");
        std::fs::write(&config, text).unwrap();
        let live_out = dir.join("live");
        let output = orchestrator(
            &["run", config.to_str().unwrap(), "--transport", transport, "--out", live_out.to_str().unwrap(), "--json"],
            LIMIT,
        );
        let live = metrics_of(&output);
        assert!(output.status.success(), "{transport}: {}", String::from_utf8_lossy(&output.stderr));
        assert_eq!(live["converged"], true, "{transport}: {live}");
        assert!(live["max_angle_error_rad"].as_f64().unwrap() <= live["angle_tolerance_rad"].as_f64().unwrap(), "{live}");
        assert!(live["max_radius_error"].as_f64().unwrap() <= live["radius_tolerance"].as_f64().unwrap(), "{live}");
        assert_fleet_gone(&live_out);
        for (rank, emulator) in emulators {
            let pose = emulator.stop();
            assert_eq!(pose["wheel_speeds"], serde_json::json!([0, 0]), "{transport}: robot {rank} {pose}");
            // Where the world last put the robot's body, against how far the emulated robot
            // truly drove: the body follows the robot's own odometry.
            let index = live["final_ids"].as_array().unwrap().iter().position(|id| id.as_u64() == Some(u64::from(rank))).unwrap();
            let end = &live["final_positions"][index];
            let [x0, y0] = FORMATION_STARTS[usize::from(rank)];
            let world = [end[0].as_f64().unwrap() - x0, end[1].as_f64().unwrap() - y0];
            let truth = [pose["x_m"].as_f64().unwrap(), pose["y_m"].as_f64().unwrap()];
            let miss = (world[0] - truth[0]).hypot(world[1] - truth[1]);
            let drove = truth[0].hypot(truth[1]);
            assert!(drove > 0.02, "{transport}: robot {rank} hardly moved ({drove} m), so the check proves little");
            // Within the arrival tolerance, unless the run stopped while the robot drove a last
            // correction: the world hears where a real body is only when it stops (docs/bridge.md,
            // "Formation"), so the robot may be up to that correction further on. Near
            // convergence a correction moves a robot by at most its gap error along the circle
            // and its radius error across it, each within the run's tolerance (0.02 rad and 1 %
            // of the radius: 15 mm on the 0.5 m circle), plus the 1 mm arrival tolerance. (A
            // bound of the angular part alone, 10 mm, was missed once in CI, by 12.6 mm.)
            let radius = live["sec"]["radius"].as_f64().unwrap_or_else(|| panic!("{transport}: no SEC radius in {live}"));
            let correction = (live["angle_tolerance_rad"].as_f64().unwrap() + live["radius_tolerance"].as_f64().unwrap()) * radius;
            assert!(
                miss < correction + 0.001,
                "{transport}: robot {rank}: the world moved it by {world:?}, the robot drove {truth:?} (bound {correction} m + 1 mm)"
            );
        }
        // `simulate` takes the same config, the e-pucks as ordinary bodies.
        let sim_out = dir.join("sim");
        let output = orchestrator(&["simulate", config.to_str().unwrap(), "--out", sim_out.to_str().unwrap(), "--json"], LIMIT);
        assert!(output.status.success(), "{transport}: {}", String::from_utf8_lossy(&output.stderr));
        assert_eq!(metrics_of(&output)["converged"], true);
    }
}
