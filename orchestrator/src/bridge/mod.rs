//! `orchestrator bridge`: the process side of the real robot bridge. `hold` is the bridge
//! process that holds an e-puck's serial port for its robot-node and stops the robot when the
//! node's connection or heartbeat drops (the rule is `bridge::hold`); `emulate` serves an
//! emulated e-puck on a pseudo-terminal; `probe` checks a robot (real or emulated) over its
//! serial port through `bridge_serial`, the SerCom link robot-node's e-puck body uses too: the
//! code a real e-puck meets. The protocol, odometry, controller and firmware model are IO-free,
//! in the `bridge` crate.
//!
//! [`check`] is the sim-to-real gate (`orchestrator check`, and `run` before a fleet with a
//! bridged robot). docs/bridge.md says what exists and what does not.

pub mod check;
pub mod emulate;
pub mod hold;
pub mod probe;

/// `orchestrator bridge` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum BridgeCommand {
    /// Hold an e-puck's serial port for one robot-node at a time on a Unix socket, and stop the
    /// robot when the node's connection or heartbeat drops.
    Hold(hold::HoldFlags),
    /// Emulate an e-puck (stock SerCom firmware) on a pseudo-terminal linked at --link.
    Emulate(emulate::EmulateFlags),
    /// Check a robot over its serial port: version, proximity, a nudge of the wheels.
    Probe(probe::ProbeFlags),
}

/// Runs a `bridge` subcommand.
pub fn execute(command: &BridgeCommand) -> anyhow::Result<std::process::ExitCode> {
    match command {
        BridgeCommand::Hold(flags) => return hold::execute(flags),
        BridgeCommand::Emulate(flags) => emulate::execute(flags)?,
        BridgeCommand::Probe(flags) => probe::execute(flags)?,
    }
    Ok(std::process::ExitCode::SUCCESS)
}
