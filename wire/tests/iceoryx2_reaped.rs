//! Processes SIGKILLed while they start up, the way a restarted robot is fenced ~130 ms after
//! its start, leave no iceoryx2 file once the supervisor that reaped them calls
//! `cleanup_after_fleet`. With iceoryx2's dead-node cleanup alone, about one kill in five left a node
//! directory for good (a tag or the node's details file that iceoryx2 never finished writing),
//! and some runs a service's static config (see `wire::transport::iceoryx2::reaped`).
//!
//! The victims are the `iceoryx2_victim` example (`cargo test` builds it beside the tests), in a
//! fleet of this test's own; the files looked at are those carrying a victim's pid (node
//! directories and monitor files, `/dev/shm`) and the services named by the fleet.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use wire::transport::iceoryx2::{cleanup_after_fleet, Iceoryx2Mailbox, Iceoryx2Sizing, ReapedProcess};

/// As the victim sizes its mailbox.
const SIZING: Iceoryx2Sizing = Iceoryx2Sizing { max_processes: 12, max_payload_bytes: 64 * 1024, subscriber_buffer: 12 };

/// How many victims are killed.
const KILLS: u32 = 40;
/// The kills are spread over this much of a victim's start-up (a debug build opens its mailbox
/// in about this time on the development machine).
const START_UP: Duration = Duration::from_millis(60);

/// The pids in the iceoryx2 ids of a file name (runs of 20 or more digits; bits 64..96).
fn pids_in(name: &str) -> Vec<u32> {
    name.split(|c: char| !c.is_ascii_digit())
        .filter(|part| part.len() >= 20)
        .filter_map(|part| part.parse::<u128>().ok())
        .map(|id| (id >> 64) as u32)
        .collect()
}

/// The `iceoryx2_victim` example, which `cargo test` builds beside the tests.
#[allow(clippy::unwrap_used)] // a test without its victim cannot run
fn victim_program() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let victim = exe.parent().and_then(|deps| deps.parent()).unwrap().join("examples").join("iceoryx2_victim");
    assert!(victim.is_file(), "{} is missing: cargo test builds it", victim.display());
    victim
}

/// The iceoryx2 files of the victims or of the fleet.
fn left_by(pids: &[u32], fleet: &str) -> Vec<PathBuf> {
    let mut left = Vec::new();
    for dir in ["/tmp/iceoryx2/nodes", "/dev/shm"] {
        let Ok(entries) = std::fs::read_dir(dir) else { continue };
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if pids_in(&name).iter().any(|pid| pids.contains(pid)) {
                left.push(entry.path());
            }
        }
    }
    if let Ok(entries) = std::fs::read_dir("/tmp/iceoryx2/services") {
        for entry in entries.flatten() {
            if std::fs::read_to_string(entry.path()).is_ok_and(|text| text.contains(&format!("service_name = \"{fleet}/"))) {
                left.push(entry.path());
            }
        }
    }
    left
}

/// With the kills spread over the start-up, a victim killed while it created its inbox's service
/// can leave that service's dynamic config empty, on which iceoryx2's own dead-node cleanup waited
/// without end (this test hung once in six runs while it did), and one killed while it created
/// its listener a `/dev/shm` event file no cleanup of iceoryx2's knows (two runs in five). The
/// cleanup now removes both (`wire::transport::iceoryx2::reaped`); the test below makes the first
/// on purpose.
#[test]
fn processes_killed_while_starting_leave_nothing_once_cleaned_up_after() {
    let fleet = format!("wire-reaped-{}", std::process::id());
    let victim = victim_program();
    let mut reaped = Vec::new();
    for kill in 0..KILLS {
        let started = Instant::now();
        let mut child = Command::new(&victim).arg(&fleet).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
        // Spread over the start-up, at a different moment each time (37 and KILLS share no factor).
        std::thread::sleep(START_UP * ((kill * 37) % KILLS) / KILLS);
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        reaped.push(ReapedProcess { pid: child.id(), started, reaped: Instant::now() });
    }
    let pids: Vec<u32> = reaped.iter().map(|p| p.pid).collect();
    let before = left_by(&pids, &fleet);
    let cleaned = cleanup_after_fleet(&fleet, &reaped).unwrap();
    eprintln!("{} files of the victims before the cleanup; {cleaned:?}", before.len());
    assert!(cleaned.nodes > 0, "the victims' nodes were not found, so nothing here was tested");
    let left = left_by(&pids, &fleet);
    let names: Vec<String> = left.iter().map(|p| p.display().to_string()).collect();
    assert!(left.is_empty(), "{} iceoryx2 files of the killed victims are left:\n{}", left.len(), names.join("\n"));
    assert_eq!(cleaned.left, 0);
}

/// A process killed between creating a service's shared-memory dynamic config and giving it its
/// size leaves the segment empty, and iceoryx2 0.10's own dead-node cleanup then waits for the
/// size without end (the hang the test above met once in six runs). That moment is a few
/// microseconds wide, so it is made here on purpose: a victim opens its mailbox (creating its
/// inbox's and its wake event's services), is SIGKILLed, and the dynamic configs it created are
/// emptied, as its death in the middle of creating them would have left them. The cleanup must
/// return, remove them, and leave nothing of the victim's. (The parent never opens the victim's
/// services, which would map the segments that are emptied.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_empty_dynamic_config_left_by_a_killed_creator_does_not_hang_the_cleanup() {
    let fleet = format!("wire-half-made-{}", std::process::id());
    let mut parent = Iceoryx2Mailbox::open(&fleet, "parent", SIZING).unwrap();
    let started = Instant::now();
    let mut child = Command::new(victim_program()).arg(&fleet).stdout(Stdio::null()).spawn().unwrap();
    let ready = tokio::time::timeout(Duration::from_secs(30), parent.recv()).await;
    assert!(matches!(&ready, Ok(Some(payload)) if payload == b"ready"), "the victim never said it was ready: {ready:?}");
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let victim = ReapedProcess { pid: child.id(), started, reaped: Instant::now() };

    let mut emptied = 0;
    for path in left_by(&[victim.pid], "-") {
        if path.starts_with("/dev/shm") && path.to_string_lossy().ends_with(".dynamic") {
            std::fs::OpenOptions::new().write(true).open(&path).unwrap().set_len(0).unwrap();
            emptied += 1;
        }
    }
    assert!(emptied >= 2, "the victim's inbox and wake services should have dynamic configs of its own; found {emptied}");

    // On a thread of its own, so that a hang fails the test instead of stopping it.
    let (answer, cleanup) = std::sync::mpsc::channel();
    let fleet_name = fleet.clone();
    std::thread::spawn(move || answer.send(cleanup_after_fleet(&fleet_name, &[victim])));
    let cleaned = cleanup.recv_timeout(Duration::from_secs(60)).expect("the cleanup did not return within 60 s").unwrap();
    eprintln!("{emptied} dynamic configs emptied; {cleaned:?}");
    assert!(cleaned.half_made_dynamic_configs >= emptied, "{cleaned:?}");
    // The connection from the victim's publisher to the parent's inbox goes with the parent's
    // subscriber, as it would in a fleet.
    drop(parent);
    let left = left_by(&[victim.pid], &format!("{fleet}/victim"));
    assert!(left.is_empty(), "iceoryx2 files of the killed victim are left: {left:?}");
}
