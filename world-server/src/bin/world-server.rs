//! The world-server process: see `world_server::server`.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = world_server::server::Args::parse();
    fleet_process::run_process("world-server", args.transport.transport, world_server::server::run(args))
}
