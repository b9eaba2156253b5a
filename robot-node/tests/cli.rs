//! The robot-node binary refuses a bad command line with a clear error (this test also makes
//! `cargo test --workspace` build the binary the fleet tests start).

#[test]
fn tcp_without_an_address_for_itself_is_an_error() {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_robot-node"))
        .args(["--rank", "3", "--transport", "tcp", "--peers", "world=127.0.0.1:1"])
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("no address for robot-3"), "{stderr}");
}
