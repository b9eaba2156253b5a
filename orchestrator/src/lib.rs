//! The orchestrator: launches fleets as processes ([`live`]) or on the simulated host
//! ([`simulate`]), applies fault schedules, and writes the run's artifacts ([`metrics`]).
//!
//! The command line is a contract other tools script against; it is documented in
//! docs/interface.md.

pub mod artefacts;
pub mod bench;
pub mod bridge;
pub mod cli;
pub mod command_line;
pub mod config;
pub mod control;
pub mod formation;
pub mod fuzz;
pub mod live;
pub mod maps;
pub mod metrics;
pub mod partition;
pub mod simulate;
pub mod soak;
pub mod sweep;
pub mod view;

/// The project version and, when built from a git checkout, the commit.
pub fn version() -> String {
    match option_env!("MRC_GIT_COMMIT") {
        Some(commit) if !commit.is_empty() => format!("{} ({commit})", env!("CARGO_PKG_VERSION")),
        _ => env!("CARGO_PKG_VERSION").to_owned(),
    }
}
