//! The world-server binary refuses bad input with a clear error (this test also makes
//! `cargo test --workspace` build the binary the fleet tests start).

#[test]
fn a_missing_map_is_named() {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_world-server"))
        .args(["--map", "/nonexistent/w.map", "--starts", "0,0", "--transport", "tcp", "--peers", "world=127.0.0.1:1"])
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("/nonexistent/w.map"), "{stderr}");
}

#[test]
fn bad_start_cells_are_refused() {
    let map = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/maps/tiny-rooms.map");
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_world-server"))
        .args(["--map", map, "--starts", "0,6", "--transport", "tcp", "--peers", "world=127.0.0.1:1"])
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("not a free cell"), "{stderr}");
}
