//! `kill -9` leaves nothing behind: no process of the fleet and no iceoryx2 file of the fleet,
//! whether the orchestrator itself is SIGKILLed or one of its robot nodes and its world-server.
//!
//! # Which iceoryx2 files are this fleet's
//!
//! Other fleets run on this machine at the same time, so a test may only look at its own files:
//! those carrying the pid of one of the fleet's processes (the orchestrator this test spawned and
//! every pid in its `fleet.json`) that were not there before it started, and the services named
//! by its fleet (read from the world-server's `--fleet` argument while it runs). The rule is
//! `orchestrator::soak::leftovers`, which `orchestrator soak` applies after every run. Each test
//! also checks that the rule finds the files of its running fleet, so that "no file left" cannot
//! pass because the rule finds nothing. Nothing here deletes a file, and no lock across test
//! binaries is needed: the rule is by pid, not by a difference of directory listings.
//!
//! iceoryx2's dead-node cleanup is machine-wide: any process of any fleet that opens a mailbox
//! meanwhile removes this fleet's dead nodes too. So a regression can pass unnoticed while
//! another fleet starts during the wait, but a pass never hides a process left running, and a
//! failure is always real.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use fleet_tests::*;
use orchestrator::soak::leftovers::{iceoryx2_files, pids_in, FleetFiles};

/// How long the fleet's processes and files may take to go.
const GONE_WITHIN: Duration = Duration::from_secs(10);
/// How long an orchestrator stopped by SIGTERM may take to exit.
const LIMIT: Duration = Duration::from_secs(60);
const ROBOTS: u16 = 3;

/// The fleet's pids that hold no iceoryx2 file (yet).
fn pids_without_files(fleet: &FleetFiles) -> Vec<u32> {
    let files = fleet.now();
    fleet.pids.iter().copied().filter(|pid| !files.iter().any(|path| pids_in(path).contains(pid))).collect()
}

/// The value of `--fleet` on a running process's command line.
fn fleet_name_of(pid: u32) -> String {
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).expect("the world-server's command line");
    let args: Vec<String> = cmdline.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
    let at = args.iter().position(|a| a == "--fleet").expect("the world-server has a --fleet argument");
    args[at + 1].clone()
}

/// Starts an iceoryx2 fleet of `ROBOTS` robots and waits (bounded) until every process of it has
/// opened its mailbox: each holds iceoryx2 files.
fn start_fleet(label: &str) -> (KillOnDrop, PathBuf, FleetFiles) {
    let out = fresh_out(label);
    let before = iceoryx2_files();
    let robots = ROBOTS.to_string();
    let child = spawn_orchestrator(&[
        "run",
        "--map",
        "office",
        "--robots",
        &robots,
        "--transport",
        "iceoryx2",
        "--move-ms",
        "20",
        "--no-faults",
        "--timeout",
        "60",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    let world = wait_for_pid(&out, None);
    for rank in 0..ROBOTS {
        wait_for_pid(&out, Some(rank));
    }
    let mut pids: BTreeSet<u32> = fleet_pids(&out).into_iter().collect();
    pids.insert(child.id());
    let fleet = FleetFiles { before, pids, fleet: Some(fleet_name_of(world)) };
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let waiting = pids_without_files(&fleet);
        if waiting.is_empty() {
            break;
        }
        assert!(Instant::now() < deadline, "these processes never opened their iceoryx2 mailbox: {waiting:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(fleet.now().iter().any(|p| p.extension().is_some_and(|e| e == "service")), "the rule finds no service of the running fleet");
    // Let the mission start, so every process has publishers to its peers.
    std::thread::sleep(Duration::from_millis(1000));
    (child, out, fleet)
}

/// Waits (bounded) until no process of the fleet exists and no iceoryx2 file of it is left.
fn assert_nothing_left(fleet: &FleetFiles) {
    let started = Instant::now();
    loop {
        let processes: Vec<u32> = fleet.pids.iter().copied().filter(|pid| process_exists(*pid)).collect();
        let files = fleet.now();
        if processes.is_empty() && files.is_empty() {
            eprintln!("fleet and its iceoryx2 files gone {:?} after the kill", started.elapsed());
            return;
        }
        if started.elapsed() > GONE_WITHIN {
            let names: Vec<String> = files.iter().map(|p| p.display().to_string()).collect();
            panic!(
                "{GONE_WITHIN:?} after the kill: processes left {processes:?}, {} iceoryx2 files of the fleet left:\n{}",
                names.len(),
                names.join("\n")
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_sigkilled_orchestrator_leaves_no_process_and_no_iceoryx2_file() {
    let _guard = fleet_lock();
    let (mut child, out, fleet) = start_fleet("kill-orchestrator");
    eprintln!("running fleet: {} iceoryx2 files", fleet.now().len());
    child.kill().expect("SIGKILL the orchestrator");
    child.wait().expect("reap the orchestrator");
    assert_nothing_left(&fleet);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_sigkilled_robot_node_and_world_server_leave_nothing_once_the_fleet_stops() {
    let _guard = fleet_lock();
    let (mut child, out, fleet) = start_fleet("kill-robot-and-world");
    let robot = wait_for_pid(&out, Some(1));
    let world = wait_for_pid(&out, None);
    send_signal(robot, libc::SIGKILL);
    std::thread::sleep(Duration::from_millis(500));
    send_signal(world, libc::SIGKILL);
    std::thread::sleep(Duration::from_millis(500));
    // The world is gone, so the mission cannot finish: stop the fleet as a user would.
    send_signal(child.id(), libc::SIGTERM);
    let output = wait_output(&mut child, LIMIT);
    assert!(output.status.code().is_some(), "the orchestrator exits by itself on SIGTERM");
    assert_nothing_left(&fleet);
    let _ = std::fs::remove_dir_all(&out);
}
