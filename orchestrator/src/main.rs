//! The orchestrator binary: see the `orchestrator` library.

use clap::Parser;

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()))
        .with_writer(std::io::stderr)
        .init();
    orchestrator::cli::main(orchestrator::cli::Cli::parse())
}
