//! The coverage-planner process: the central planner or station of CAC, Puig and BSA-CMI; see
//! the `robot_node` library.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = robot_node::PlannerArgs::parse();
    fleet_process::run_process("coverage-planner", args.transport.transport, robot_node::run_planner(args))
}
