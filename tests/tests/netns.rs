//! A fleet across hosts, on one machine: a robot-node in a network namespace of the test's own,
//! reached over a veth pair, as a remote rank of a keyed TCP fleet bound to the pair's address.
//! Its link is cut (`ip link set down`) while the mission runs and restored later: the survivors
//! take the silent robot for failed and re-form without it, the robot, once it hears again, finds
//! itself left out and stops (docs/reliability.md), and the mission completes with every cell
//! covered.
//!
//! It needs root (or `CAP_NET_ADMIN` and `CAP_SYS_ADMIN`) and `ip` (Debian's iproute2); without
//! them it is skipped with a message, except under `CI=true`, where a missing privilege fails it.
//! The namespace and the veth pair are the test's own (unique names; addresses from 198.18.0.0/15,
//! the range set aside for benchmarking) and are removed when the test ends, failed or not.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use coord::coverage::fast::FastEvent;
use coord::coverage::Rank;
use coord::trace::TraceEvent;
use fleet_tests::*;

const LIMIT: Duration = Duration::from_secs(120);

/// Runs `ip ARGS`; the error names the command and what it printed.
fn ip(args: &[&str]) -> Result<(), String> {
    let output = Command::new("ip").args(args).stdin(Stdio::null()).output().map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if output.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&output.stderr).trim()))
    }
}

/// A network namespace with one end of a veth pair, the other end in this namespace; both ends
/// addressed in a /30 of 198.18.0.0/15. Removed on drop (the pair goes with the namespace).
struct Namespace {
    name: String,
    host_link: String,
    host_address: String,
    inner_address: String,
}

impl Namespace {
    fn create() -> Result<Namespace, String> {
        let pid = std::process::id();
        // Interface names have at most 15 bytes; the pid keeps them apart from other test
        // processes', and so does the /30 taken from it.
        let tag = pid % 10_000_000;
        let subnet = pid % (2 * 256 * 64);
        let (second, third, fourth) = (18 + subnet / (256 * 64), (subnet / 64) % 256, (subnet % 64) * 4);
        let namespace = Namespace {
            name: format!("mrc-test-{pid}"),
            host_link: format!("mrh{tag}"),
            host_address: format!("198.{second}.{third}.{}", fourth + 1),
            inner_address: format!("198.{second}.{third}.{}", fourth + 2),
        };
        let inner_link = format!("mrn{tag}");
        ip(&["netns", "add", &namespace.name])?;
        // From here on, drop removes what was made.
        let host_cidr = format!("{}/30", namespace.host_address);
        let inner_cidr = format!("{}/30", namespace.inner_address);
        ip(&["link", "add", &namespace.host_link, "type", "veth", "peer", "name", &inner_link])?;
        ip(&["link", "set", &inner_link, "netns", &namespace.name])?;
        ip(&["addr", "add", &host_cidr, "dev", &namespace.host_link])?;
        ip(&["link", "set", &namespace.host_link, "up"])?;
        ip(&["netns", "exec", &namespace.name, "ip", "addr", "add", &inner_cidr, "dev", &inner_link])?;
        ip(&["netns", "exec", &namespace.name, "ip", "link", "set", &inner_link, "up"])?;
        ip(&["netns", "exec", &namespace.name, "ip", "link", "set", "lo", "up"])?;
        Ok(namespace)
    }

    fn cut(&self) {
        ip(&["link", "set", &self.host_link, "down"]).unwrap();
    }

    fn restore(&self) {
        ip(&["link", "set", &self.host_link, "up"]).unwrap();
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        let _ = ip(&["link", "del", &self.host_link]);
        let _ = ip(&["netns", "del", &self.name]);
    }
}

/// A namespace, or the reason there is none: skipped outside CI, a failure under `CI=true`.
fn namespace_or_skip() -> Option<Namespace> {
    // Without the privilege, `ip netns add` says so ("Permission denied"), which is the reason
    // given.
    let why = match Namespace::create() {
        Ok(namespace) => return Some(namespace),
        Err(error) => format!("no network namespace could be made (it needs root, and Debian's iproute2): {error}"),
    };
    assert!(std::env::var("CI").as_deref() != Ok("true"), "under CI=true the network namespace test must run, but {why}");
    eprintln!("skipped: {why}");
    None
}

/// Whether `rank` has accepted a token in the run's trace so far.
fn took_a_token(out: &Path, rank: u16) -> bool {
    let Ok(text) = std::fs::read_to_string(out.join("trace.jsonl")) else { return false };
    text.lines()
        .filter_map(|line| serde_json::from_str::<coord::trace::TraceRecord>(line).ok())
        .any(|record| record.rank == Some(Rank(rank)) && matches!(record.event, TraceEvent::Fast(FastEvent::TokenAccepted { .. })))
}

#[test]
fn a_remote_robot_in_another_network_namespace_whose_link_is_cut_is_left_out_and_the_mission_completes() {
    let _guard = fleet_lock();
    let Some(namespace) = namespace_or_skip() else { return };
    let dir = fresh_out("netns");
    std::fs::create_dir_all(&dir).unwrap();
    let key = fleet_key_file(&dir, 0o600);
    let config = dir.join("netns.toml");
    std::fs::write(
        &config,
        format!(
            "map = \"office\"\nrobots = 3\ntransport = \"tcp\"\nbind = \"{}\"\nfleet_key_file = \"{}\"\n[timing]\nmove_ms = 10\n\
             [[nodes]]\nrank = 2\nremote = true\naddress = \"{}:7402\"\n",
            namespace.host_address,
            key.display(),
            namespace.inner_address
        ),
    )
    .unwrap();
    let out = dir.join("run");
    let (mut orchestrator, args) = run_with_remote_rank(&config, &out);
    // `ip netns exec` runs the program in place, so this child is the robot-node itself.
    let mut remote = Command::new("ip")
        .args(["netns", "exec", &namespace.name])
        .arg(bin("robot-node"))
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();

    // Cut the link once the remote robot has taken part (it took a token), and restore it after
    // far longer than the survivors' timeouts.
    let deadline = Instant::now() + Duration::from_secs(60);
    while !took_a_token(&out, 2) {
        assert!(Instant::now() < deadline, "the remote robot never took a token");
        std::thread::sleep(Duration::from_millis(20));
    }
    namespace.cut();
    std::thread::sleep(Duration::from_secs(3));
    namespace.restore();

    let output = wait_output(&mut orchestrator, LIMIT);
    let metrics = metrics_of(&output);
    // The remote robot is ours to end if it has not stopped on its own.
    let stopped = (0..250).any(|_| {
        std::thread::sleep(Duration::from_millis(20));
        remote.try_wait().unwrap().is_some()
    });
    if !stopped {
        let _ = remote.kill();
        let _ = remote.wait();
    }
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["cells_unvisited"], 0, "{metrics}");
    let excluded: Vec<u64> = metrics["excluded"].as_array().unwrap().iter().map(|f| f["rank"].as_u64().unwrap()).collect();
    let failed: Vec<u64> = metrics["failures"].as_array().unwrap().iter().map(|f| f["rank"].as_u64().unwrap()).collect();
    eprintln!(
        "left out {excluded:?}, failed {failed:?}, recovery_ms {}, iterations {}, the remote robot {}",
        metrics["recovery_ms"],
        metrics["iterations"],
        if stopped { "stopped on its own" } else { "was killed" }
    );
    assert!(excluded == vec![2] || failed == vec![2], "the cut robot was neither left out nor failed: {metrics}");
    let trace = read_trace(&out);
    assert!(trace
        .iter()
        .any(|r| matches!(&r.event, TraceEvent::Fast(FastEvent::RingFormed { removed, .. }) if removed.contains(&Rank(2)))));
    sim_host::checks::check_mutual_exclusion(&trace).unwrap();
    assert!(stopped, "the remote robot did not stop once its link was back and the run was over");
    assert_fleet_gone(&out);
    drop(namespace);
    let _ = std::fs::remove_dir_all(&dir);
}
