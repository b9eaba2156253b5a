//! The robot-node process: see the `robot_node` library.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = robot_node::Args::parse();
    fleet_process::run_process("robot-node", args.transport.transport, robot_node::run(args))
}
