//! What every fleet process does the same way at start-up: choose its transport from the command
//! line, die with the orchestrator that started it, log to stderr under `RUST_LOG`, and turn its
//! result into an exit code.
//!
//! This is process plumbing, not protocol: it lives here rather than in `wire` so that `wire`
//! (messages, frames, transports) carries no command-line parser, log subscriber or `prctl`, and
//! a library that only speaks the protocol does not pull them in. Used by the `world-server`,
//! `robot-node`, `coverage-planner` and `formation-clock` binaries, and by the orchestrator for
//! its logging.
//!
//! # Exiting without leaving iceoryx2 resources behind
//!
//! An iceoryx2 node that is dropped removes its ports, and the last node of a service removes the
//! service, so a process that exits through its destructors leaves nothing in `/dev/shm`. A
//! process that dies hard (SIGKILL, or a signal's default action) leaves its node behind as a
//! *dead* node, with every file of its ports and of the services it held, until some process
//! runs iceoryx2's dead-node cleanup. So [`run_process`]:
//!
//! * asks for SIGTERM, not SIGKILL, when the parent dies ([`die_with_parent`]);
//! * turns SIGTERM, SIGINT and the parent's death (seen by a watchdog thread through
//!   `getppid()`, in case the signal was missed) into an orderly exit: the body's future is
//!   dropped, which drops its mailbox and so its iceoryx2 node;
//! * once the parent is gone, runs the dead-node cleanup itself on the way out (an iceoryx2
//!   process): the orchestrator that would have cleaned up after its children is gone, and if it
//!   was SIGKILLed its own dead node still holds every service it used;
//! * exits hard if the body has not stopped within [`EXIT_GRACE`] of the request, or the
//!   clean-up has not finished within another [`EXIT_GRACE`], so that a process stuck in a
//!   blocking call never outlives its fleet. Its node is then left dead, for the next process
//!   that opens a mailbox (which runs the dead-node cleanup first) to remove.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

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
    /// tcp: authenticate every connection with the fleet secret in this file (mode 0600); every
    /// process of the fleet needs the same one.
    #[arg(long)]
    pub fleet_key_file: Option<std::path::PathBuf>,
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
                let key = match &self.fleet_key_file {
                    Some(path) => Some(std::sync::Arc::new(
                        wire::transport::auth::FleetKey::from_file(path).map_err(|e| format!("--fleet-key-file: {e}"))?,
                    )),
                    None => None,
                };
                Ok(Directory::Tcp { addresses, bind: self.bind, key })
            }
        }
    }
}

/// How long a fleet process has, once asked to exit (SIGTERM, SIGINT, its parent's death), for its
/// body to stop, and then again for its clean-up, before it exits hard.
pub const EXIT_GRACE: Duration = Duration::from_secs(1);
/// How often the watchdog looks for an exit signal or a dead parent.
const WATCH_INTERVAL: Duration = Duration::from_millis(50);
/// The exit code of a process that did not stop within [`EXIT_GRACE`].
const HARD_EXIT_CODE: i32 = 3;

/// Set from the SIGTERM / SIGINT handler; read by the watchdog thread.
static EXIT_SIGNALLED: AtomicBool = AtomicBool::new(false);

/// The wall clock in microseconds since the Unix epoch (0 if the clock is set before it): the
/// unit of the stamps fleet processes put on their events, so that the orchestrator can place
/// them on its own timeline.
pub fn wall_us() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or_default()
}

/// Asks the kernel to send this process SIGTERM when its parent dies, so a fleet never outlives
/// the orchestrator that started it, and exits through its destructors (see the module docs; the
/// process must handle SIGTERM, as [`run_process`] does). Returns false where unsupported.
///
/// The signal comes when the *thread* that spawned this process exits; the watchdog of
/// [`run_process`] also compares `getppid()` with the parent seen at start, which covers a
/// parent that died before this call.
#[allow(unsafe_code)]
pub fn die_with_parent() -> bool {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: prctl(PR_SET_PDEATHSIG, sig) takes plain integers and touches no memory of ours.
        let rc = unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong, 0, 0, 0) };
        rc == 0
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

/// This process's parent, as the kernel reports it now.
#[allow(unsafe_code)]
fn parent_pid() -> libc::pid_t {
    // SAFETY: getppid(2) takes no arguments and cannot fail.
    unsafe { libc::getppid() }
}

/// Routes SIGTERM and SIGINT to [`EXIT_SIGNALLED`] instead of their default action (which would
/// end the process without running a destructor). [`run_process`] calls it; a blocking loop
/// outside it that must clean up before it exits (`orchestrator bridge emulate` removes its
/// link) calls it and polls [`exit_signalled`]. Returns false if a handler could not be
/// installed.
#[allow(unsafe_code)]
pub fn catch_exit_signals() -> bool {
    [libc::SIGTERM, libc::SIGINT].into_iter().all(|signal| {
        // SAFETY: the action only stores to an atomic, which is async-signal-safe; registry
        // handlers are chained, so tokio's own SIGTERM handling in the body still sees it.
        unsafe { signal_hook_registry::register(signal, || EXIT_SIGNALLED.store(true, Ordering::SeqCst)) }.is_ok()
    })
}

/// Whether SIGTERM or SIGINT has arrived since [`catch_exit_signals`].
pub fn exit_signalled() -> bool {
    EXIT_SIGNALLED.load(Ordering::SeqCst)
}

/// Why a process was asked to exit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ExitRequest {
    /// SIGTERM or SIGINT (also the parent-death signal).
    Signal,
    /// `getppid()` changed: the parent died and the process was re-parented.
    ParentGone,
}

impl std::fmt::Display for ExitRequest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ExitRequest::Signal => "SIGTERM/SIGINT",
            ExitRequest::ParentGone => "the parent process is gone",
        })
    }
}

/// The watchdog thread's view of the main thread: whether it has reached its clean-up.
#[derive(Debug, Default)]
struct Progress {
    cleaning: AtomicBool,
}

/// Starts the watchdog thread: it reports the first exit request on `request`, then exits the
/// process hard if the body is still running [`EXIT_GRACE`] later, or the clean-up (which
/// re-arms the deadline once, whether or not there was a request) takes longer than that.
fn start_watchdog(
    name: &str,
    parent: libc::pid_t,
    request: tokio::sync::oneshot::Sender<ExitRequest>,
    progress: Arc<Progress>,
) -> std::io::Result<()> {
    let name = name.to_owned();
    std::thread::Builder::new().name("exit-watchdog".to_owned()).spawn(move || {
        let mut request = Some(request);
        let mut deadline: Option<Instant> = None;
        let mut cleaning = false;
        loop {
            std::thread::sleep(WATCH_INTERVAL);
            if let Some(why) = request.as_ref().and_then(|_| exit_request(parent)) {
                if let Some(sender) = request.take() {
                    // A closed receiver means the body has already returned; the clean-up
                    // deadline below still applies.
                    let _ = sender.send(why);
                }
                deadline = Some(Instant::now() + EXIT_GRACE);
            }
            if !cleaning && progress.cleaning.load(Ordering::SeqCst) {
                cleaning = true;
                deadline = Some(Instant::now() + EXIT_GRACE);
            }
            if deadline.is_some_and(|at| Instant::now() >= at) {
                let stage = if cleaning { "clean up" } else { "stop" };
                eprintln!("{name}: did not {stage} within {EXIT_GRACE:?} of being asked to exit; exiting now");
                hard_exit();
            }
        }
    })?;
    Ok(())
}

/// The exit request pending now, if any.
fn exit_request(parent: libc::pid_t) -> Option<ExitRequest> {
    if EXIT_SIGNALLED.load(Ordering::SeqCst) {
        Some(ExitRequest::Signal)
    } else if parent_pid() != parent {
        Some(ExitRequest::ParentGone)
    } else {
        None
    }
}

/// Ends the process at once, without destructors or `atexit` handlers (the main thread may hold
/// any lock).
#[allow(unsafe_code)]
fn hard_exit() -> ! {
    // SAFETY: _exit(2) takes a plain integer and does not return.
    unsafe { libc::_exit(HARD_EXIT_CODE) }
}

/// Installs the process's log subscriber: to stderr, filtered by `RUST_LOG`, or by
/// `default_filter` when `RUST_LOG` is unset or unreadable. Call once, first thing in `main`.
/// Colour codes only when stderr is a terminal: a fleet process's stderr is its log file
/// (`DIR/logs/*.log`), which must hold plain text for `orchestrator logs` and for people.
pub fn init_logging(default_filter: &str) {
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter)),
        )
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .init();
}

/// The body of a fleet process's `main`: dies with its parent, installs a stderr log subscriber
/// (`RUST_LOG`, default `info`), runs `body` on a current-thread tokio runtime until it returns or
/// the process is asked to exit (SIGTERM, SIGINT, the parent's death: `body` is then dropped,
/// with its mailbox), cleans up dead iceoryx2 nodes if the parent is gone and `transport` is
/// iceoryx2, and prints an error as one line prefixed with `name` before exiting non-zero. See
/// the module docs for why, and for the hard exit after [`EXIT_GRACE`].
pub fn run_process<F, E>(name: &str, transport: TransportKind, body: F) -> std::process::ExitCode
where
    F: std::future::Future<Output = Result<(), E>>,
    E: std::fmt::Display,
{
    let parent = parent_pid();
    die_with_parent();
    init_logging("info");
    let progress = Arc::new(Progress::default());
    let (request_tx, request_rx) = tokio::sync::oneshot::channel::<ExitRequest>();
    if !catch_exit_signals() {
        tracing::warn!("cannot handle SIGTERM/SIGINT; they will end the process without clean-up");
    }
    if let Err(error) = start_watchdog(name, parent, request_tx, Arc::clone(&progress)) {
        tracing::warn!(%error, "cannot start the exit watchdog; the parent's death is only seen through its signal");
    }
    let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
        Ok(runtime) => runtime,
        Err(error) => {
            eprintln!("{name}: cannot start the async runtime: {error}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let requested = async {
        match request_rx.await {
            Ok(why) => why,
            // No watchdog: nothing will ever ask.
            Err(_) => std::future::pending().await,
        }
    };
    let result = runtime.block_on(async {
        tokio::select! {
            result = body => result.map_err(|error| format!("{error:#}")),
            why = requested => {
                tracing::info!(reason = %why, "asked to exit: stopping");
                Ok(())
            }
        }
    });
    // Tasks the body spawned may hold transport resources too; they go with the runtime.
    runtime.shutdown_timeout(EXIT_GRACE);
    progress.cleaning.store(true, Ordering::SeqCst);
    if transport == TransportKind::Iceoryx2 && parent_pid() != parent {
        match wire::transport::iceoryx2::cleanup_dead_nodes() {
            Ok(cleaned) => tracing::debug!(cleaned, "iceoryx2: dead nodes cleaned up after the parent's death"),
            Err(error) => tracing::warn!(%error, "iceoryx2 dead-node cleanup failed"),
        }
    }
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("{name}: {error}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_os = "linux")]
    #[test]
    #[allow(unsafe_code)]
    fn the_parent_death_signal_is_sigterm_so_the_process_can_clean_up() {
        assert!(die_with_parent());
        let mut signal: libc::c_int = 0;
        // SAFETY: PR_GET_PDEATHSIG writes one c_int through the pointer, which points at `signal`.
        let rc = unsafe { libc::prctl(libc::PR_GET_PDEATHSIG, &mut signal as *mut libc::c_int as libc::c_ulong, 0, 0, 0) };
        assert_eq!(rc, 0);
        assert_eq!(signal, libc::SIGTERM);
    }

    #[test]
    fn no_exit_is_requested_while_the_parent_lives_and_no_signal_came() {
        assert_eq!(exit_request(parent_pid()), None);
        assert_eq!(exit_request(parent_pid() + 1), Some(ExitRequest::ParentGone));
    }
}
