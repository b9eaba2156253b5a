//! What every fleet process does the same way at start-up: choose its transport from the command
//! line, die with the orchestrator that started it, log to stderr under `RUST_LOG`, and turn its
//! result into an exit code.
//!
//! This is process plumbing, not protocol: it lives here rather than in `wire` so that `wire`
//! (messages, frames, transports) carries no command-line parser, log subscriber or `prctl`, and
//! a library that only speaks the protocol does not pull them in. Used by the `world-server`,
//! `robot-node`, `coverage-planner` and `formation-clock` binaries, and by the orchestrator for
//! its logging.

use std::net::SocketAddr;

use wire::transport::iceoryx2::Iceoryx2Sizing;
use wire::transport::{parse_tcp_addresses, Directory, TransportKind};
use wire::Endpoint;

/// Transport flags shared by `world-server` and `robot-node`.
#[derive(Debug, Clone, clap::Args)]
pub struct TransportArgs {
    /// `iceoryx2` (same host) or `tcp` (across hosts).
    #[arg(long, default_value = "iceoryx2")]
    pub transport: TransportKind,
    /// iceoryx2: the fleet's service prefix, unique per run.
    #[arg(long, default_value = "fleet")]
    pub fleet: String,
    /// iceoryx2: processes in the fleet (robots + world + orchestrator), for service sizing.
    #[arg(long, default_value_t = 16)]
    pub fleet_processes: usize,
    /// iceoryx2: largest message in bytes (a full-map token), for service sizing.
    #[arg(long, default_value_t = 65536)]
    pub max_message_bytes: usize,
    /// tcp: every endpoint's address, `world=HOST:PORT,orchestrator=HOST:PORT,robot-0=HOST:PORT,...`.
    #[arg(long, default_value = "")]
    pub peers: String,
    /// tcp: listen here instead of on this endpoint's address in `--peers`.
    #[arg(long)]
    pub bind: Option<SocketAddr>,
}

impl TransportArgs {
    /// The directory these flags describe, checked for `me`.
    pub fn directory(&self, me: Endpoint) -> Result<Directory, String> {
        match self.transport {
            TransportKind::Iceoryx2 => Ok(Directory::Iceoryx2 {
                fleet: self.fleet.clone(),
                sizing: Iceoryx2Sizing::for_fleet(self.fleet_processes, self.max_message_bytes),
            }),
            TransportKind::Tcp => {
                let addresses = parse_tcp_addresses(&self.peers).map_err(|e| format!("--peers: {e}"))?;
                if !addresses.contains_key(&me) && self.bind.is_none() {
                    return Err(format!("--peers has no address for {me} and no --bind was given"));
                }
                Ok(Directory::Tcp { addresses, bind: self.bind })
            }
        }
    }
}

/// Asks the kernel to SIGKILL this process when its parent dies, so a fleet never outlives the
/// orchestrator that started it. Returns false where unsupported.
#[allow(unsafe_code)]
pub fn die_with_parent() -> bool {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: prctl(PR_SET_PDEATHSIG, sig) takes plain integers and touches no memory of ours.
        let rc = unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong, 0, 0, 0) };
        rc == 0
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

/// Installs the process's log subscriber: to stderr, filtered by `RUST_LOG`, or by
/// `default_filter` when `RUST_LOG` is unset or unreadable. Call once, first thing in `main`.
pub fn init_logging(default_filter: &str) {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter)),
        )
        .with_writer(std::io::stderr)
        .init();
}

/// The body of a fleet process's `main`: dies with its parent, installs a stderr log subscriber
/// (`RUST_LOG`, default `info`), runs `body` on a current-thread tokio runtime, and prints an
/// error as one line prefixed with `name` before exiting non-zero.
pub fn run_process<F, E>(name: &str, body: F) -> std::process::ExitCode
where
    F: std::future::Future<Output = Result<(), E>>,
    E: std::fmt::Display,
{
    die_with_parent();
    init_logging("info");
    let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
        Ok(runtime) => runtime,
        Err(error) => {
            eprintln!("{name}: cannot start the async runtime: {error}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match runtime.block_on(body) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("{name}: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
