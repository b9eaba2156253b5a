//! The formation-clock process: DK's global clock (thesis 3.5.4 (a)), which sends the
//! probabilistic schedule's ticks; the same host code as the coverage planner, see the
//! `robot_node` library.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = robot_node::PlannerArgs::parse();
    fleet_process::run_process("formation-clock", args.transport.transport, robot_node::run_planner(args))
}
