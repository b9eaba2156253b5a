//! The orchestrator binary: see the `orchestrator` library.

use clap::Parser;

fn main() -> std::process::ExitCode {
    fleet_process::init_logging("warn");
    orchestrator::cli::main(orchestrator::cli::Cli::parse())
}
