//! The orchestrator's command line as a user meets it (this test also makes
//! `cargo test --workspace` build the binary the fleet tests start).

#[test]
fn help_lists_the_commands() {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_orchestrator")).arg("--help").output().unwrap();
    assert!(output.status.success());
    let stdout = String::from_utf8_lossy(&output.stdout);
    for command in ["run", "simulate", "demo"] {
        assert!(stdout.contains(command), "--help does not mention {command}:\n{stdout}");
    }
}

#[test]
fn an_unknown_flag_is_an_error() {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_orchestrator")).args(["simulate", "--robts", "3"]).output().unwrap();
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("--robts"));
}
