//! The `localizer` binary end to end: render, decode (file, directory, stdin raw), marker,
//! calibrate, and the failures that must be named errors with exit code 2.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::path::Path;
use std::process::{Command, Output, Stdio};

fn localizer(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_localizer")).args(args).current_dir(dir).output().expect("running localizer")
}

fn ok(output: &Output) -> String {
    assert!(output.status.success(), "failed: {}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8(output.stdout.clone()).unwrap()
}

fn json_lines(text: &str) -> Vec<serde_json::Value> {
    text.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn render_then_decode_files_directories_and_stdin() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir_all(d.join("frames")).unwrap();
    ok(&localizer(&["render", "--out", "frames/a.png", "--circle", "5", "--realism", "noise"], d));
    ok(&localizer(&["render", "--out", "frames/b.png", "--circle", "0"], d));
    assert!(d.join("frames/a.poses.json").exists());

    let lines = json_lines(&ok(&localizer(&["decode", "--json", "frames/a.png"], d)));
    assert_eq!(lines.len(), 1);
    let robots = lines[0]["robots"].as_array().unwrap();
    let ids: Vec<u64> = robots.iter().map(|r| r["id"].as_u64().unwrap()).collect();
    assert_eq!(ids, [0, 1, 2, 3, 4]);
    for key in ["x_m", "y_m", "heading_rad", "pixel"] {
        assert!(robots[0].get(key).is_some(), "{key} in {}", robots[0]);
    }
    assert_eq!(lines[0]["frame"], 0);

    // A directory, in name order; the empty frame prints an empty list and exits 0.
    let lines = json_lines(&ok(&localizer(&["decode", "--json", "frames"], d)));
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[1]["robots"].as_array().unwrap().len(), 0);
    assert_eq!(lines[1]["frame"], 1);

    // Raw RGB8 frames on stdin: the PNG's pixels, twice.
    let frame = localizer::Frame::from_image_bytes(&std::fs::read(d.join("frames/a.png")).unwrap(), 0, 0).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_localizer"))
        .args(["decode", "-", "--json", "--width", "640", "--height", "480"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(frame.pixels()).unwrap();
    stdin.write_all(frame.pixels()).unwrap();
    drop(stdin);
    let lines = json_lines(&ok(&child.wait_with_output().unwrap()));
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[1]["robots"].as_array().unwrap().len(), 5);

    // Plain text names every robot.
    let text = ok(&localizer(&["decode", "frames/a.png"], d));
    assert!(text.starts_with("frame 0 at 0 ns: 5 robots, 0 unidentified"), "{text}");
}

#[test]
fn bad_input_is_a_named_error_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&localizer(&["render", "--out", "a.png", "--circle", "3", "--write-calibration", "cal.json"], d));
    let png = std::fs::read(d.join("a.png")).unwrap();
    std::fs::write(d.join("cut.png"), &png[..png.len() / 2]).unwrap();
    std::fs::write(d.join("text.png"), "hello").unwrap();
    ok(&localizer(&["render", "--out", "small.png", "--circle", "3", "--width", "320", "--height", "240"], d));
    let cases: [(&[&str], &str); 6] = [
        (&["decode", "cut.png"], "cut.png"),
        (&["decode", "text.png"], "text.png"),
        (&["decode", "missing.png"], "missing.png"),
        (&["decode", "small.png", "--calibration", "cal.json"], "calibration is for 640x480"),
        (&["decode", "a.png", "--calibration", "a.png"], "a.png"),
        (&["marker", "--id", "9", "--out", "m.svg"], "out of range"),
    ];
    for (args, named) in cases {
        let output = localizer(args, d);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(named), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
    // A truncated raw frame on stdin: the whole frames before it are printed, then the error.
    let mut child = Command::new(env!("CARGO_BIN_EXE_localizer"))
        .args(["decode", "-", "--width", "8", "--height", "8"])
        .current_dir(d)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(&[90u8; 8 * 8 * 3 + 5]).unwrap();
    let output = child.wait_with_output().unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert_eq!(String::from_utf8_lossy(&output.stdout).lines().count(), 1);
    assert!(String::from_utf8_lossy(&output.stderr).contains("truncated raw frame 1"));
}

#[test]
fn marker_and_calibrate() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&localizer(&["marker", "--id", "7", "--out", "7.svg"], d));
    let svg = std::fs::read_to_string(d.join("7.svg")).unwrap();
    assert!(svg.contains("large blue strip faces forward"), "{svg}");
    // Calibrate a tilted camera with a lens from two frames of known markers.
    for (name, n) in [("c1.png", "9"), ("c2.png", "7")] {
        ok(&localizer(&["render", "--out", name, "--circle", n, "--realism", "all", "--write-calibration", "exact.json"], d));
    }
    let report: serde_json::Value =
        serde_json::from_str(ok(&localizer(&["calibrate", "--out", "cal.json", "c1.png", "c2.png"], d)).trim()).unwrap();
    assert_eq!(report["matched"], 16, "{report}");
    ok(&localizer(&["render", "--out", "test.png", "--circle", "6", "--realism", "all", "--sequence", "3"], d));
    let lines = json_lines(&ok(&localizer(&["decode", "--json", "--calibration", "cal.json", "test.png"], d)));
    let truth: Vec<localizer::MarkerPose> = serde_json::from_str(&std::fs::read_to_string(d.join("test.poses.json")).unwrap()).unwrap();
    let robots = lines[0]["robots"].as_array().unwrap();
    assert_eq!(robots.len(), 6, "{}", lines[0]);
    for (robot, pose) in robots.iter().zip(&truth) {
        let error = (robot["x_m"].as_f64().unwrap() - pose.x_m).hypot(robot["y_m"].as_f64().unwrap() - pose.y_m);
        assert!(error < 0.003, "{robot} vs {pose:?}");
    }
}
