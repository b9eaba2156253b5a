//! Live camera runs (`--localization camera`, thesis 3.6.1): the world-server renders frames
//! into iceoryx2 shared memory, `localizer serve` decodes them and sends the configurations to
//! the robot nodes, which see nothing else. Small frames (640x480 at 10 world frames per
//! second) keep the 2-core machine free for the fleet.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::time::{Duration, Instant};

use fleet_tests::*;

const LIMIT: Duration = Duration::from_secs(120);

/// A camera run's config: STATE (or `algorithm`), 5 robots on a 2 m circle, small frames.
fn camera_config(out: &Path, algorithm: &str) -> std::path::PathBuf {
    camera_config_over(out, algorithm, "iceoryx2")
}

fn camera_config_over(out: &Path, algorithm: &str, transport: &str) -> std::path::PathBuf {
    std::fs::create_dir_all(out).unwrap();
    let path = out.join("camera.toml");
    std::fs::write(
        &path,
        format!(
            "mission = \"formation\"\nalgorithm = \"{algorithm}\"\nrobots = 5\nseed = 3\ntransport = \"{transport}\"\n\
             [formation]\ndiameter = 2.0\nlocalization = \"camera\"\ncamera_width = 640\ncamera_height = 480\ncamera_fps = 10.0\n"
        ),
    )
    .unwrap();
    path
}

/// The fleet's iceoryx2 prefix, as the localizer logged it.
fn fleet_prefix(out: &Path) -> String {
    let log = std::fs::read_to_string(out.join("logs/localizer.log")).unwrap();
    let at = log.find("mrc-").expect("the localizer logs its stream");
    log[at..].chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '-').collect()
}

fn assert_no_shm_of(prefix: &str) {
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| d.filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).filter(|n| n.contains(prefix)).collect())
        .unwrap_or_default();
    assert!(left.is_empty(), "iceoryx2 files of {prefix} left behind: {left:?}");
}

fn localizer_entries(out: &Path) -> Vec<serde_json::Value> {
    let entries: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("fleet.json")).unwrap()).unwrap();
    entries.as_array().unwrap().iter().filter(|e| e["role"] == "localizer").cloned().collect()
}

/// A live STATE camera run over `transport` converges on the true poses, reports its latency
/// from frame to Look, and (`--save-frames`) leaves the frames it rendered with their truth.
fn state_converges_on_camera_views_alone(transport: &str) {
    let _lock = fleet_lock();
    let out = fresh_out(&format!("camera-state-{transport}"));
    let config = camera_config_over(&out, "state", transport);
    let out_s = out.display().to_string();
    let frames = out.join("frames");
    let frames_s = frames.display().to_string();
    let output = orchestrator(&["run", config.to_str().unwrap(), "--out", &out_s, "--save-frames", &frames_s, "--json"], LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["end_reason"], "converged");
    assert_eq!(metrics["transport"], transport);
    // The default test on the true poses.
    assert!(metrics["max_angle_error_rad"].as_f64().unwrap() <= 0.02);
    assert!(metrics["max_radius_error"].as_f64().unwrap() <= 0.01);
    // Every Look of a robot had a camera view, so every activation is a latency sample; a
    // configuration reaches a robot before the robot can look at it.
    let latency = &metrics["camera_latency"];
    assert_eq!(latency["looks"], metrics["total_activations"], "{latency}");
    let ms = |what: &str, stat: &str| latency[what][stat].as_f64().unwrap();
    assert!(ms("render_to_robot_ms", "p50") > 0.0, "{latency}");
    assert!(ms("render_to_robot_ms", "p50") <= ms("render_to_robot_ms", "max"), "{latency}");
    assert!(ms("render_to_robot_ms", "mean") <= ms("render_to_look_ms", "mean"), "{latency}");
    assert_eq!(localizer_entries(&out).len(), 1, "the localizer is in fleet.json");
    assert!(out.join("logs/localizer.log").is_file());
    let resolved = std::fs::read_to_string(out.join("config.resolved.toml")).unwrap();
    assert!(resolved.contains("localization = \"camera\""), "{resolved}");
    assert_fleet_gone(&out);
    assert_no_shm_of(&fleet_prefix(&out));
    // --save-frames: frame 0 (taken before anything moved) shows the five robots at their
    // starts, and its PNG has the camera's size.
    let truth: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(frames.join("frame-000000.json")).unwrap()).unwrap();
    assert_eq!(truth["frame"], 0);
    let ids: Vec<u64> = truth["robots"].as_array().unwrap().iter().map(|r| r["id"].as_u64().unwrap()).collect();
    assert_eq!(ids, vec![0, 1, 2, 3, 4]);
    let png = image::open(frames.join("frame-000000.png")).unwrap();
    assert_eq!((png.width(), png.height()), (640, 480));
    let saved = std::fs::read_dir(&frames).unwrap().filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "png")).count();
    assert!(saved > 10, "only {saved} frames saved");
}

#[test]
fn live_state_converges_on_camera_views_alone() {
    state_converges_on_camera_views_alone("iceoryx2");
}

/// Frames still travel by shared memory on the camera's host; the configurations travel over
/// the fleet's TCP connections.
#[test]
fn live_state_converges_on_camera_views_over_tcp() {
    state_converges_on_camera_views_alone("tcp");
}

#[test]
fn a_killed_localizer_ends_the_run_as_localizer_lost() {
    let _lock = fleet_lock();
    let out = fresh_out("camera-lost");
    let config = camera_config(&out, "dk");
    let out_s = out.display().to_string();
    let mut child = spawn_orchestrator(&["run", config.to_str().unwrap(), "--out", &out_s, "--json"]);
    // Bounded: the fleet is up within the start-up patience, or the test fails.
    let deadline = Instant::now() + Duration::from_secs(30);
    let pid = loop {
        if let Some(entry) = out.join("fleet.json").is_file().then(|| localizer_entries(&out).pop()).flatten() {
            break entry["pid"].as_u64().unwrap() as u32;
        }
        assert!(Instant::now() < deadline, "no localizer in fleet.json");
        std::thread::sleep(Duration::from_millis(20));
    };
    // Let the robots start moving on the camera's configurations first.
    std::thread::sleep(Duration::from_millis(1500));
    send_signal(pid, libc::SIGKILL);
    let output = wait_output(&mut child, LIMIT);
    assert_eq!(output.status.code(), Some(1), "a lost localizer is a failed run");
    let metrics = metrics_of(&output);
    assert_eq!(metrics["end_reason"], "localizer_lost");
    assert_eq!(metrics["converged"], false);
    assert_fleet_gone(&out);
    assert_no_shm_of(&fleet_prefix(&out));
}
