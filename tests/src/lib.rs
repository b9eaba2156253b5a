//! Helpers for the end-to-end tests in `tests/`: find the fleet's binaries, run the orchestrator
//! with a bounded wait, read its artifacts, and check that nothing it started is left running.
//!
//! Fleet tests take [`fleet_lock`] so that only one fleet runs at a time on a 2-core machine.
//! This is test support: a panic here is how a test fails, hence the allowances below.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use coord::trace::TraceRecord;

static FLEET_LOCK: Mutex<()> = Mutex::new(());
static NEXT_DIR: AtomicU32 = AtomicU32::new(0);

/// Serialises fleets within one test binary (cargo runs test binaries one after another).
pub fn fleet_lock() -> MutexGuard<'static, ()> {
    FLEET_LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// The directory holding the workspace's binaries (`target/debug` for `cargo test`).
pub fn bin_dir() -> PathBuf {
    // Test executables live in target/<profile>/deps.
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent().and_then(Path::parent).expect("target/<profile>").to_path_buf()
}

/// A fleet binary, with a clear message when it has not been built.
pub fn bin(name: &str) -> PathBuf {
    let path = bin_dir().join(name);
    assert!(path.is_file(), "{} is missing: run `cargo build --workspace` (cargo test --workspace builds it)", path.display());
    path
}

/// The fleet secret the tests' key files hold.
pub const FLEET_SECRET: &str = "correct horse battery staple, and then some";

/// Writes `DIR/fleet.key` holding [`FLEET_SECRET`] (and a newline, as a user's file would) with
/// permission bits `mode`.
pub fn fleet_key_file(dir: &Path, mode: u32) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join("fleet.key");
    std::fs::write(&path, format!("{FLEET_SECRET}\n")).unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode)).unwrap_or_else(|e| panic!("chmod {}: {e}", path.display()));
    path
}

/// A fresh output directory under the system's temp dir.
pub fn fresh_out(label: &str) -> PathBuf {
    let n = NEXT_DIR.fetch_add(1, Ordering::SeqCst);
    let dir = std::env::temp_dir().join(format!("fleet-tests-{}-{label}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The path of a map in the repository's test maps (`tests/data/maps/`: the Moving AI benchmark
/// maps and the project's own ROS floor plan; see the README there).
pub fn test_map(name: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/maps").join(name);
    assert!(path.is_file(), "test map {} is missing", path.display());
    path
}

/// Runs `orchestrator ARGS`, killing it if it outlives `limit`.
pub fn orchestrator(args: &[&str], limit: Duration) -> Output {
    run_bounded(Command::new(bin("orchestrator")).args(args), limit)
}

/// Runs a command to completion with a bounded wait; on time-out kills exactly that child.
pub fn run_bounded(cmd: &mut Command, limit: Duration) -> Output {
    let mut child = cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("spawn");
    let started = Instant::now();
    loop {
        if child.try_wait().expect("try_wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if started.elapsed() > limit {
            let _ = child.kill();
            let output = child.wait_with_output().expect("output");
            panic!(
                "command did not finish within {limit:?}\nstdout:\n{}\nstderr:\n{}",
                String::from_utf8_lossy(&output.stdout),
                String::from_utf8_lossy(&output.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The metrics object: the last stdout line of a `--json` run.
pub fn metrics_of(output: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&output.stdout);
    let last = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(last).unwrap_or_else(|e| {
        panic!("last stdout line is not metrics JSON ({e}):\nstdout:\n{stdout}\nstderr:\n{}", String::from_utf8_lossy(&output.stderr))
    })
}

/// Reads `trace.jsonl`.
pub fn read_trace(out: &Path) -> Vec<TraceRecord> {
    let text = std::fs::read_to_string(out.join("trace.jsonl")).expect("trace.jsonl");
    text.lines().map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("bad trace line {l}: {e}"))).collect()
}

/// Waits (at most 60 s) until the run in `out` has written at least one trace record: the fleet
/// has started, however long its processes took to come up on a loaded machine.
pub fn wait_for_trace(out: &Path) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::fs::read_to_string(out.join("trace.jsonl")).map_or(true, |text| text.lines().next().is_none()) {
        assert!(Instant::now() < deadline, "{} never got a trace record", out.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The restarts a run's metrics.json lists under `faults`, each as (rank, incarnation).
pub fn restarts_in(metrics: &serde_json::Value) -> Vec<(u64, u64)> {
    let faults = metrics["faults"].as_array().unwrap_or_else(|| panic!("no faults in {metrics}"));
    faults.iter().filter(|f| f["kind"] == "restart").map(|f| (f["rank"].as_u64().unwrap(), f["incarnation"].as_u64().unwrap())).collect()
}

/// The pids in `fleet.json`.
pub fn fleet_pids(out: &Path) -> Vec<u32> {
    let text = std::fs::read_to_string(out.join("fleet.json")).expect("fleet.json");
    let entries: serde_json::Value = serde_json::from_str(&text).expect("fleet.json is JSON");
    entries.as_array().expect("fleet.json is an array").iter().map(|e| e["pid"].as_u64().expect("pid") as u32).collect()
}

/// Whether a process with this pid exists (zombies count as existing).
pub fn process_exists(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// Asserts that no process of the fleet in `out` is left, waiting briefly for the kernel.
pub fn assert_fleet_gone(out: &Path) {
    let pids = fleet_pids(out);
    assert!(!pids.is_empty());
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let left: Vec<u32> = pids.iter().copied().filter(|p| process_exists(*p)).collect();
        if left.is_empty() {
            return;
        }
        assert!(Instant::now() < deadline, "processes left behind: {left:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A child process this test started, SIGKILLed and reaped when dropped if it is still running:
/// a test that fails half-way leaves nothing behind.
#[derive(Debug)]
pub struct KillOnDrop(pub std::process::Child);

impl std::ops::Deref for KillOnDrop {
    type Target = std::process::Child;
    fn deref(&self) -> &std::process::Child {
        &self.0
    }
}

impl std::ops::DerefMut for KillOnDrop {
    fn deref_mut(&mut self) -> &mut std::process::Child {
        &mut self.0
    }
}

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Starts `orchestrator ARGS` in the background (stdout captured for the metrics line); killed
/// when dropped if the test did not reap it.
pub fn spawn_orchestrator(args: &[&str]) -> KillOnDrop {
    KillOnDrop(
        Command::new(bin("orchestrator"))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn orchestrator"),
    )
}

/// Waits (bounded) until `fleet.json` in `out` lists `rank` (`None`: the world-server), and
/// returns that process's pid.
pub fn wait_for_pid(out: &Path, rank: Option<u16>) -> u32 {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Ok(text) = std::fs::read_to_string(out.join("fleet.json")) {
            if let Ok(entries) = serde_json::from_str::<serde_json::Value>(&text) {
                let wanted = rank.map_or(serde_json::Value::Null, serde_json::Value::from);
                if let Some(e) = entries.as_array().and_then(|a| a.iter().find(|e| e["rank"] == wanted)) {
                    return e["pid"].as_u64().expect("pid") as u32;
                }
            }
        }
        assert!(Instant::now() < deadline, "fleet.json in {} never listed {rank:?}", out.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits (bounded) for a background orchestrator and collects its stdout; on time-out kills
/// exactly that child.
pub fn wait_output(child: &mut std::process::Child, limit: Duration) -> Output {
    let deadline = Instant::now() + limit;
    while child.try_wait().expect("try_wait").is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("orchestrator did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut stdout = Vec::new();
    if let Some(mut pipe) = child.stdout.take() {
        let _ = std::io::Read::read_to_end(&mut pipe, &mut stdout);
    }
    Output { status: child.wait().expect("wait"), stdout, stderr: Vec::new() }
}

/// Sends `signal` to `pid`, a process this test started (or one of its children).
#[allow(unsafe_code)]
pub fn send_signal(pid: u32, signal: i32) {
    // SAFETY: kill(2) takes plain integers; the pid comes from a process the test started.
    let rc = unsafe { libc::kill(pid as i32, signal) };
    assert_eq!(rc, 0, "kill({pid}, {signal}) failed");
}

/// The text of `path` once a process has written it (non-empty), waiting at most `limit`.
pub fn wait_for_file_within(path: &Path, limit: Duration) -> String {
    let deadline = Instant::now() + limit;
    loop {
        if let Ok(text) = std::fs::read_to_string(path) {
            if !text.is_empty() {
                return text;
            }
        }
        assert!(Instant::now() < deadline, "{} never appeared", path.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// [`wait_for_file_within`] 30 s.
pub fn wait_for_file(path: &Path) -> String {
    wait_for_file_within(path, Duration::from_secs(30))
}

/// Starts `orchestrator run CONFIG --out OUT --json` for a config with a remote rank, and reads
/// from its stderr the `robot-node ...` command it prints for that rank: the child (stdout
/// piped) and the command's arguments. The rest of its stderr is drained so it never blocks on
/// a full pipe.
pub fn run_with_remote_rank(config: &Path, out: &Path) -> (std::process::Child, Vec<String>) {
    let mut orchestrator = Command::new(bin("orchestrator"))
        .args(["run", config.to_str().unwrap(), "--out", out.to_str().unwrap(), "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = orchestrator.stderr.take().unwrap();
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(stderr));
    let command = loop {
        let line = lines.next().expect("orchestrator ended before printing the remote command").unwrap();
        if let Some(rest) = line.trim().strip_prefix("robot-node ") {
            break rest.to_owned();
        }
    };
    std::thread::spawn(move || lines.for_each(drop));
    let args = command.split_whitespace().map(|a| a.trim_matches('\'').to_owned()).collect();
    (orchestrator, args)
}
