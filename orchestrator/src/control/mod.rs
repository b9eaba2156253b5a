//! The control surface of a live coverage run: a loopback TCP socket that answers `status`,
//! `kill`, `pause`, `resume` and `stop` while `orchestrator run|demo` goes on, the command-line verbs that talk to
//! it ([`client`]), and the shared picture of the run that the live view draws
//! ([`crate::view`]). A live formation run opens the same surface over its own picture and
//! answers through [`answer_formation`] (no pause: its nodes take none). `orchestrator replay` opens the same surface over a finished run's trace
//! ([`crate::view::replay`]), where `pause`, `resume` and `seek` move the replay's clock.
//!
//! The socket is not a second way of running the fleet: every request becomes a [`Command`] that
//! the run's own follow loop (`live::follow`) takes from a bounded queue between two events, and
//! a kill goes through the same path as a `--kill` of the fault schedule (`FaultPlan::may_kill`,
//! `Fleet::kill`, a `killed` trace record), so metrics.json lists it under `failures` like any
//! other kill. The follow loop never waits for the socket: requests are answered from what it
//! already knows.
//!
//! The protocol (docs/interface.md, "Control socket") is one JSON object per line each way:
//! `{"token": T, "verb": "ping"|"status"|"kill"|"restart"|"pause"|"resume"|"seek"|"stop", "rank": R,
//! "iteration": N}` in,
//! [`Response`] out. The address and a per-run secret token are in `DIR/control.json` (mode
//! 0600), which exists only while the run goes on.
//!
//! **Pause** stops the mission's clock in every process at once, so that FAST (thesis 5.4,
//! 5.9.1) does not read the pause as a failure: the follow loop sends `Pause` to every robot
//! node, the planner and the world-server; each host's driver then holds its node's inputs and
//! timers and hands it mission time, host time less the paused time
//! ([`coord::host::PauseClock`], the one rule), so each τ1 and τ2 lies as far ahead after the
//! pause as before it; the world completes no step and holds the robots' commands. The follow
//! loop's own deadlines (`--timeout`, timed faults, thaws of frozen robots, the step clock of the
//! algorithms other than FAST) move by the pause too. **Resume** sends `Resume` to the world,
//! then to the nodes. Stopping the processes with SIGSTOP instead would not do: their monotonic
//! clocks run on, and every deadline that fell due in the pause would fire at SIGCONT. A kill
//! and a stop are taken while paused (a killed robot's peers learn of it at resume).

pub mod client;
mod server;

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::net::SocketAddr;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use anyhow::Context;
use coord::coverage::Rank;
use coord::host::faults::FaultPlan;
use coord::trace::TraceRecord;
use serde::{Deserialize, Serialize};
use tokio::sync::{mpsc, oneshot};

use crate::live::Fleet;
use crate::view::picture::Picture;
use wire::messages::{orchestrator_to_robot, orchestrator_to_world, Message};
use wire::Endpoint;

/// The control file's name in the run directory.
pub const CONTROL_FILE: &str = "control.json";
/// The view's address file's name in the run directory.
pub const VIEW_URL_FILE: &str = "view.url";
/// The longest request line accepted, newline included.
pub const MAX_LINE: usize = 4096;
/// Requests waiting for the follow loop; one more is refused as busy.
pub const COMMAND_QUEUE: usize = 16;
/// Connections served at once; one more gets an error line and is closed.
pub const MAX_CONNECTIONS: usize = 16;
/// A connection silent this long is closed.
pub const IDLE: Duration = Duration::from_secs(30);
/// How long a request waits for the follow loop's answer (it is busy only while it kills a
/// process or the fleet starts up).
pub const ANSWER_PATIENCE: Duration = Duration::from_secs(10);

/// How long the end of a run waits for the socket to write the answers it has (bounded, so that
/// a peer that reads nothing cannot hold the end up).
pub const ANSWER_DRAIN: Duration = Duration::from_secs(1);

/// `DIR/control.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlFile {
    /// The socket's loopback address.
    pub addr: SocketAddr,
    /// The per-run secret every request carries.
    pub token: String,
    /// The orchestrator's pid.
    pub pid: u32,
}

/// One request line.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Request {
    /// The token from `control.json`.
    pub token: String,
    /// `ping`, `status`, `kill`, `pause`, `resume`, `seek` or `stop`.
    pub verb: String,
    /// The robot to kill (`kill` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rank: Option<u16>,
    /// The iteration to show (`seek` only, which a replay takes and a live run refuses).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iteration: Option<u64>,
}

/// What a request asks for, once checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verb {
    /// Is the run there?
    Ping,
    /// Processes, iteration, coverage.
    Status,
    /// Kill this robot now.
    Kill(Rank),
    /// Start this robot's node again as its next incarnation (killing the one it runs, if
    /// alive), as `--restart R@MOMENT` does.
    Restart(Rank),
    /// End the run in order.
    Stop,
    /// Stop the mission's clock in every process.
    Pause,
    /// Let it go on.
    Resume,
    /// A replay: show the run from the start of this iteration (the view's seek; a live run
    /// refuses it).
    Seek(u64),
}

impl Request {
    /// The verb, or why the request is not one.
    pub fn verb(&self) -> Result<Verb, String> {
        if self.iteration.is_some() && self.verb != "seek" {
            return Err(format!("{} takes no iteration", self.verb));
        }
        match (self.verb.as_str(), self.rank) {
            ("ping", None) => Ok(Verb::Ping),
            ("status", None) => Ok(Verb::Status),
            ("stop", None) => Ok(Verb::Stop),
            ("pause", None) => Ok(Verb::Pause),
            ("resume", None) => Ok(Verb::Resume),
            ("seek", None) => self.iteration.map(Verb::Seek).ok_or_else(|| "seek needs an iteration".to_owned()),
            ("kill", Some(rank)) => Ok(Verb::Kill(Rank(rank))),
            ("kill", None) => Err("kill needs a rank".into()),
            ("restart", Some(rank)) => Ok(Verb::Restart(Rank(rank))),
            ("restart", None) => Err("restart needs a rank".into()),
            ("ping" | "status" | "stop" | "pause" | "resume" | "seek", Some(_)) => Err(format!("{} takes no rank", self.verb)),
            (other, _) => Err(format!("unknown verb {other:?} (ping, status, kill, restart, pause, resume, seek, stop)")),
        }
    }
}

/// Why a request failed, for scripts (the `error` text is for people).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// Not a request line (bad JSON, too long, unknown verb); the connection is closed.
    Malformed,
    /// The token does not match this run's; the connection is closed.
    Token,
    /// Too many connections or queued requests; try again.
    Busy,
    /// The run refused it (e.g. killing a dead robot or the last one alive, pausing a paused
    /// run).
    Refused,
    /// The run is ending and no longer takes requests.
    Ending,
}

/// One response line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Response {
    /// Whether the request was carried out.
    pub ok: bool,
    /// Why not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The kind of failure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub code: Option<ErrorCode>,
    /// `status`'s answer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<FleetStatus>,
    /// `kill`'s answer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub killed: Option<Killed>,
    /// `restart`'s answer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restarted: Option<Restarted>,
    /// `pause`'s and `resume`'s answer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paused: Option<PauseAnswer>,
}

/// `pause`'s and `resume`'s answer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PauseAnswer {
    /// The iteration at which the run was paused or resumed.
    pub iteration: u64,
    /// `resume`: how long the pause lasted, in milliseconds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paused_ms: Option<u64>,
}

impl Response {
    fn done() -> Response {
        Response { ok: true, error: None, code: None, status: None, killed: None, restarted: None, paused: None }
    }

    /// A failure.
    pub fn failed(code: ErrorCode, error: impl Into<String>) -> Response {
        Response { ok: false, error: Some(error.into()), code: Some(code), status: None, killed: None, restarted: None, paused: None }
    }
}

/// A live run as `status` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetStatus {
    /// The orchestrator's pid.
    pub orchestrator_pid: u32,
    /// The algorithm.
    pub algorithm: String,
    /// The map as given.
    pub map: String,
    /// The highest iteration begun (the fault schedule's count).
    pub iteration: u64,
    /// Visited cells, starts included, from the trace.
    pub visited: u64,
    /// Reachable free cells.
    pub free_cells: u64,
    /// `100 * visited / free_cells`.
    pub coverage_pct: f64,
    /// Robots alive.
    pub robots_alive: usize,
    /// Whether the operator has paused the run.
    #[serde(default)]
    pub paused: bool,
    /// Whether this is `orchestrator replay` showing a finished run (no processes).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub replay: bool,
    /// A formation run's progress (its `iteration`, `visited` and coverage are 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub formation: Option<FormationStatus>,
    /// A partition run's fleet part: robots that have reported their final territory (its
    /// `iteration`, `visited` and coverage are 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partition_finished: Option<usize>,
    /// Every process of the fleet.
    pub processes: Vec<ProcessStatus>,
}

/// A formation run's progress, as its trace tells it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FormationStatus {
    /// World seconds so far.
    pub world_s: f64,
    /// Activations begun, all robots.
    pub activations: u64,
    /// Whether the live robots pass the convergence test now.
    pub converged: bool,
}

/// One process of the fleet.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProcessStatus {
    /// `world-server`, `coverage-planner`, `robot-node` or `robot-node (remote)`.
    pub role: String,
    /// The robot's rank.
    pub rank: Option<u16>,
    /// The process id (for a remote robot, on its own host).
    pub pid: u32,
    /// For a robot: not killed and not found dead; for the others: not reaped.
    pub alive: bool,
}

/// `kill`'s answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Killed {
    /// The robot.
    pub rank: u16,
    /// Its process (none for a remote robot).
    pub pid: Option<u32>,
    /// The iteration recorded for the kill (0 for formation, which has `world_s`).
    pub iteration: u64,
    /// Formation: the world time of the kill.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world_s: Option<f64>,
}

/// `restart`'s answer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Restarted {
    /// The robot.
    pub rank: u16,
    /// Its new process.
    pub pid: u32,
    /// The incarnation the new process runs.
    pub incarnation: u32,
    /// The iteration recorded for the restart.
    pub iteration: u64,
}

/// Why every run but a live coverage run refuses `restart`.
pub const RESTART_LIVE_COVERAGE_ONLY: &str =
    "only a live coverage run can restart a robot (a formation or partition run, and a replay, cannot)";

/// A request handed to the run's follow loop.
#[derive(Debug)]
pub(crate) enum Command {
    Status(oneshot::Sender<FleetStatus>),
    Kill { rank: Rank, reply: oneshot::Sender<Result<Killed, String>> },
    Restart { rank: Rank, reply: oneshot::Sender<Result<Restarted, String>> },
    Stop(oneshot::Sender<()>),
    Pause(oneshot::Sender<Result<PauseAnswer, String>>),
    Resume(oneshot::Sender<Result<PauseAnswer, String>>),
    Seek { iteration: u64, reply: oneshot::Sender<Result<PauseAnswer, String>> },
}

/// What the follow loop does after a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Act {
    Continue,
    Stop,
    /// The run was paused.
    Paused,
    /// A pause of this length ended: move the follow loop's own deadlines by it.
    Resumed(std::time::Duration),
}

/// The operator's pause, as the follow loop keeps it.
#[derive(Debug, Default)]
pub(crate) struct OperatorPause {
    /// When the pause in progress began.
    since: Option<tokio::time::Instant>,
}

impl OperatorPause {
    /// Whether a pause is in progress.
    pub(crate) fn is_paused(&self) -> bool {
        self.since.is_some()
    }

    /// How long the pause in progress has lasted, if one is.
    pub(crate) fn open_for(&self) -> Option<std::time::Duration> {
        self.since.map(|since| since.elapsed())
    }
}

/// A kill the follow loop has scheduled and will answer once it is done.
#[derive(Debug)]
pub(crate) struct PendingKill {
    rank: Rank,
    pid: Option<u32>,
    reply: oneshot::Sender<Result<Killed, String>>,
}

/// A restart the follow loop has scheduled and will answer once it is done.
#[derive(Debug)]
pub(crate) struct PendingRestart {
    rank: Rank,
    reply: oneshot::Sender<Result<Restarted, String>>,
}

impl PendingRestart {
    /// The robot to restart.
    pub(crate) fn rank(&self) -> Rank {
        self.rank
    }
}

/// What the follow loop made of the restarts it carried out: each rank's new pid and
/// incarnation, or why it could not start it again.
pub(crate) type RestartOutcomes = BTreeMap<Rank, Result<(u32, coord::coverage::fast::Incarnation), String>>;

/// Answers the restarts of [`answer`] once the follow loop has carried them out.
pub(crate) fn settle_restarts(pending: &mut Vec<PendingRestart>, outcomes: &RestartOutcomes, iteration: u64) {
    for restart in pending.drain(..) {
        let result = match outcomes.get(&restart.rank) {
            Some(Ok((pid, incarnation))) => Ok(Restarted { rank: restart.rank.0, pid: *pid, incarnation: incarnation.0, iteration }),
            Some(Err(error)) => Err(format!("robot {} could not be started again: {error}", restart.rank.0)),
            None => Err(format!("robot {} was not restarted", restart.rank.0)),
        };
        let _ = restart.reply.send(result);
    }
}

/// The follow loop's side of a command: answers `status` at once, schedules a kill through
/// `victims` (the same list the fault schedule fills) or refuses it, schedules a restart
/// through `restarts` (carried out where the schedule's restarts are), and says whether to stop.
#[allow(clippy::too_many_arguments)]
pub(crate) fn answer(
    command: Command,
    fleet: &Fleet,
    faults: &FaultPlan,
    pause: &mut OperatorPause,
    victims: &mut Vec<(Rank, u64)>,
    pending: &mut Vec<PendingKill>,
    restarts: &mut Vec<PendingRestart>,
) -> Act {
    match command {
        Command::Status(reply) => {
            let mut status = status_of(fleet, faults);
            status.paused = pause.is_paused();
            let _ = reply.send(status);
            Act::Continue
        }
        Command::Pause(reply) => {
            if pause.is_paused() {
                let _ = reply.send(Err("the run is paused already".into()));
                return Act::Continue;
            }
            pause.since = Some(tokio::time::Instant::now());
            // The nodes first, then the world: whatever a node sent before its pause reaches a
            // world that holds it, or one that has not paused yet; either way in order.
            for node in fleet.nodes_alive(faults) {
                fleet.send(node, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Pause));
            }
            fleet.send(Endpoint::World, Message::OrchestratorToWorld(orchestrator_to_world::Message::Pause));
            let _ = reply.send(Ok(PauseAnswer { iteration: faults.round(), paused_ms: None }));
            Act::Paused
        }
        Command::Resume(reply) => {
            let Some(since) = pause.since.take() else {
                let _ = reply.send(Err("the run is not paused".into()));
                return Act::Continue;
            };
            fleet.send(Endpoint::World, Message::OrchestratorToWorld(orchestrator_to_world::Message::Resume));
            for node in fleet.nodes_alive(faults) {
                fleet.send(node, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Resume));
            }
            let length = since.elapsed();
            let _ = reply.send(Ok(PauseAnswer { iteration: faults.round(), paused_ms: Some(length.as_millis() as u64) }));
            Act::Resumed(length)
        }
        Command::Seek { reply, .. } => {
            let _ = reply.send(Err("a live run cannot seek (`orchestrator replay` can)".into()));
            Act::Continue
        }
        Command::Kill { rank, reply } => {
            let known = fleet.robots.contains_key(&rank) || fleet.remote_pids.contains_key(&rank);
            if !known {
                let _ = reply.send(Err(format!("robot {} is not in the team", rank.0)));
            } else if !faults.alive().contains(&rank) {
                let _ = reply.send(Err(format!("robot {} is already dead", rank.0)));
            } else if !faults.may_kill(rank) {
                let _ = reply.send(Err(format!("robot {} is the last one alive", rank.0)));
            } else {
                victims.push((rank, faults.round()));
                pending.push(PendingKill { rank, pid: fleet.robots.get(&rank).map(|s| s.pid), reply });
            }
            Act::Continue
        }
        Command::Restart { rank, reply } => {
            if fleet.remote_pids.contains_key(&rank) {
                let _ = reply.send(Err(format!("robot {} runs on another host: restart it there", rank.0)));
            } else if !fleet.robots.contains_key(&rank) {
                let _ = reply.send(Err(format!("robot {} is not in the team", rank.0)));
            } else if pause.is_paused() {
                let _ = reply.send(Err("the run is paused: resume it first".into()));
            } else if restarts.iter().any(|r| r.rank == rank) {
                let _ = reply.send(Err(format!("robot {} is being restarted already", rank.0)));
            } else {
                restarts.push(PendingRestart { rank, reply });
            }
            Act::Continue
        }
        Command::Stop(reply) => {
            let _ = reply.send(());
            Act::Stop
        }
    }
}

/// Answers the kills of [`answer`] once the follow loop has applied them.
pub(crate) fn settle_kills(pending: &mut Vec<PendingKill>, faults: &FaultPlan) {
    for kill in pending.drain(..) {
        let result = if faults.killed().contains(&kill.rank) {
            Ok(Killed { rank: kill.rank.0, pid: kill.pid, iteration: faults.round(), world_s: None })
        } else {
            Err(format!("robot {} was not killed (the fault schedule's rules refused it)", kill.rank.0))
        };
        let _ = kill.reply.send(result);
    }
}

/// The follow loop of a live formation run's side of a command, on the same path as a coverage
/// run's: `status` at once; a kill scheduled through `kill_now` (the list its removal schedule
/// fills, whose rule keeps at least two robots) or refused; `pause` and `resume` refused, since
/// formation nodes and the floor run on wall time and take no pause; `seek` refused.
pub(crate) fn answer_formation(
    command: Command,
    fleet: &Fleet,
    alive: &BTreeSet<Rank>,
    kill_now: &mut Vec<Rank>,
    pending: &mut Vec<PendingKill>,
) -> Act {
    match command {
        Command::Status(reply) => {
            let _ = reply.send(status_with(fleet, alive, 0));
            Act::Continue
        }
        Command::Pause(reply) | Command::Resume(reply) => {
            let _ = reply.send(Err(FORMATION_NO_PAUSE.into()));
            Act::Continue
        }
        Command::Seek { reply, .. } => {
            let _ = reply.send(Err("a live run cannot seek (`orchestrator replay` can, for coverage runs)".into()));
            Act::Continue
        }
        Command::Kill { rank, reply } => {
            if !fleet.robots.contains_key(&rank) {
                let _ = reply.send(Err(format!("robot {} is not in the team", rank.0)));
            } else if !alive.contains(&rank) {
                let _ = reply.send(Err(format!("robot {} is already dead", rank.0)));
            } else if alive.len() <= 2 {
                let _ = reply.send(Err(format!("robot {} is one of the last two alive (a formation needs two)", rank.0)));
            } else {
                kill_now.push(rank);
                pending.push(PendingKill { rank, pid: fleet.robots.get(&rank).map(|s| s.pid), reply });
            }
            Act::Continue
        }
        Command::Restart { reply, .. } => {
            let _ = reply.send(Err(RESTART_LIVE_COVERAGE_ONLY.into()));
            Act::Continue
        }
        Command::Stop(reply) => {
            let _ = reply.send(());
            Act::Stop
        }
    }
}

/// The follow loop of a live partition run's side of a command: `status` at once, `stop` ends
/// the run (as SIGTERM does: the robots' stages are incomplete, so it fails); `kill` is refused,
/// since the partition robots' death rule is defined only at the moments of `--kill
/// R@dispersion|walls|auction`, and so are `pause` and `resume` (the nodes take none) and `seek`.
pub(crate) fn answer_partition(command: Command, fleet: &Fleet, alive: &BTreeSet<Rank>) -> Act {
    match command {
        Command::Status(reply) => {
            let _ = reply.send(status_with(fleet, alive, 0));
            Act::Continue
        }
        Command::Pause(reply) | Command::Resume(reply) => {
            let _ = reply.send(Err("a partition run cannot be paused: its robot nodes take no pause".into()));
            Act::Continue
        }
        Command::Seek { reply, .. } => {
            let _ = reply.send(Err("a live run cannot seek (`orchestrator replay` can, for coverage runs)".into()));
            Act::Continue
        }
        Command::Kill { reply, .. } => {
            let _ = reply.send(Err(
                "a partition robot dies only at its kill's moment (--kill R@dispersion|walls|auction), where the death rule is defined"
                    .into(),
            ));
            Act::Continue
        }
        Command::Restart { reply, .. } => {
            let _ = reply.send(Err(RESTART_LIVE_COVERAGE_ONLY.into()));
            Act::Continue
        }
        Command::Stop(reply) => {
            let _ = reply.send(());
            Act::Stop
        }
    }
}

/// Why a formation run refuses `pause` and `resume`.
pub const FORMATION_NO_PAUSE: &str =
    "a formation run cannot be paused: its robot nodes, heartbeats and floor run on wall time and take no pause";

/// Answers the kills of [`answer_formation`] once the follow loop has applied them.
pub(crate) fn settle_formation_kills(pending: &mut Vec<PendingKill>, killed: &BTreeSet<Rank>, world_s: f64) {
    for kill in pending.drain(..) {
        let result = if killed.contains(&kill.rank) {
            Ok(Killed { rank: kill.rank.0, pid: kill.pid, iteration: 0, world_s: Some(world_s) })
        } else {
            Err(format!("robot {} was not killed (a formation keeps at least two robots)", kill.rank.0))
        };
        let _ = kill.reply.send(result);
    }
}

fn status_of(fleet: &Fleet, faults: &FaultPlan) -> FleetStatus {
    status_with(fleet, faults.alive(), faults.round())
}

fn status_with(fleet: &Fleet, alive: &BTreeSet<Rank>, iteration: u64) -> FleetStatus {
    let mut processes =
        vec![ProcessStatus { role: "world-server".into(), rank: None, pid: fleet.world.pid, alive: !fleet.world.is_reaped() }];
    if let Some(planner) = &fleet.planner {
        processes.push(ProcessStatus { role: fleet.planner_role.into(), rank: None, pid: planner.pid, alive: !planner.is_reaped() });
    }
    for (rank, spawned) in &fleet.robots {
        processes.push(ProcessStatus {
            role: "robot-node".into(),
            rank: Some(rank.0),
            pid: spawned.pid,
            alive: alive.contains(rank) && !spawned.is_reaped(),
        });
    }
    for (rank, pid) in &fleet.remote_pids {
        processes.push(ProcessStatus { role: "robot-node (remote)".into(), rank: Some(rank.0), pid: *pid, alive: alive.contains(rank) });
    }
    FleetStatus::of_processes(iteration, alive.len(), processes)
}

impl FleetStatus {
    /// This process's status at `iteration`, before the run's picture fills in what it knows
    /// (algorithm, map, coverage, formation, partition): not paused, not a replay.
    pub(crate) fn of_processes(iteration: u64, robots_alive: usize, processes: Vec<ProcessStatus>) -> FleetStatus {
        FleetStatus {
            orchestrator_pid: std::process::id(),
            algorithm: String::new(),
            map: String::new(),
            iteration,
            visited: 0,
            free_cells: 0,
            coverage_pct: 0.0,
            robots_alive,
            paused: false,
            replay: false,
            formation: None,
            partition_finished: None,
            processes,
        }
    }
}

/// The run's picture, shared between the follow loop (the only writer, one short lock per trace
/// record) and the readers (status, the view's streams).
#[derive(Debug, Clone)]
pub(crate) struct SharedState(Arc<Mutex<Picture>>);

impl SharedState {
    /// The state, also after a reader panicked while holding it (the state is a plain value that
    /// every method leaves whole).
    pub(crate) fn lock(&self) -> MutexGuard<'_, Picture> {
        self.0.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// The trace sink's tap into the shared state.
#[derive(Debug, Clone)]
pub(crate) struct Tap(SharedState);

impl Tap {
    /// Folds a trace record into the shared state.
    pub(crate) fn record(&self, record: &TraceRecord) {
        self.0.lock().record(record);
    }

    /// Folds robot `rank`'s partition event at `t_ms` into the shared state, or (`event` None)
    /// its kill.
    pub(crate) fn record_partition(&self, t_ms: u64, rank: u16, event: Option<&coord::partition::robot::PartitionEvent>) {
        if let Some(picture) = self.0.lock().partition_mut() {
            match event {
                Some(event) => picture.record(t_ms, rank, event),
                None => picture.killed(t_ms, rank),
            }
        }
    }

    /// A partition run's central step `stage` took `ms` milliseconds.
    pub(crate) fn partition_stage(&self, stage: &str, ms: f64) {
        if let Some(picture) = self.0.lock().partition_mut() {
            picture.stage_done(stage, ms);
        }
    }

    /// A partition run's final parts (see [`crate::view::partition::PartitionPicture::parts_done`]).
    pub(crate) fn partition_parts(&self, labels: &[u32], parts: Vec<crate::view::partition::FinalPart>) {
        if let Some(picture) = self.0.lock().partition_mut() {
            picture.parts_done(labels, parts);
        }
    }

    /// Folds a formation trace line into the shared state.
    pub(crate) fn record_formation(&self, line: &crate::formation::metrics::FormationTraceLine) {
        self.0.lock().record_formation(line);
    }
}

/// What the socket and the view serve with: the way into the follow loop, the token, the state.
#[derive(Debug, Clone)]
pub(crate) struct Handle {
    commands: mpsc::Sender<Command>,
    token: Arc<str>,
    state: SharedState,
    algorithm: Arc<str>,
    map: Arc<str>,
    /// Requests taken by the socket and not yet answered, so that the end of a run waits for
    /// their answers (a `stop`'s above all) before its runtime goes.
    answering: Arc<std::sync::atomic::AtomicUsize>,
}

/// Counts a request from its receipt until its answer is written.
#[derive(Debug)]
pub(crate) struct Answering(Arc<std::sync::atomic::AtomicUsize>);

impl Drop for Answering {
    fn drop(&mut self) {
        self.0.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
    }
}

impl Handle {
    /// A handle with a fresh token on `state`, and the queue of its commands.
    pub(crate) fn new(state: Picture, map: &str) -> (Handle, mpsc::Receiver<Command>) {
        let algorithm: Arc<str> = state.algorithm().into();
        let (sender, commands) = mpsc::channel(COMMAND_QUEUE);
        let handle = Handle {
            commands: sender,
            token: fresh_token().into(),
            state: SharedState(Arc::new(Mutex::new(state))),
            algorithm,
            map: map.into(),
            answering: Arc::default(),
        };
        (handle, commands)
    }

    /// Whether `token` is this run's (compared in time independent of where they differ).
    pub(crate) fn token_matches(&self, token: &str) -> bool {
        let (a, b) = (self.token.as_bytes(), token.as_bytes());
        a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
    }

    /// The run's token, for the view's URL.
    pub(crate) fn token(&self) -> &str {
        &self.token
    }

    pub(crate) fn state(&self) -> &SharedState {
        &self.state
    }

    /// Marks a request as being answered until the guard is dropped.
    pub(crate) fn answering(&self) -> Answering {
        self.answering.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        Answering(Arc::clone(&self.answering))
    }

    async fn ask<T>(&self, make: impl FnOnce(oneshot::Sender<T>) -> Command) -> Result<T, Response> {
        let (reply, answer) = oneshot::channel();
        self.commands.try_send(make(reply)).map_err(|error| match error {
            mpsc::error::TrySendError::Full(_) => Response::failed(ErrorCode::Busy, "the run has too many requests waiting; try again"),
            mpsc::error::TrySendError::Closed(_) => Response::failed(ErrorCode::Ending, "the run is ending"),
        })?;
        match tokio::time::timeout(ANSWER_PATIENCE, answer).await {
            Ok(Ok(value)) => Ok(value),
            Ok(Err(_)) => Err(Response::failed(ErrorCode::Ending, "the run is ending")),
            Err(_) => Err(Response::failed(ErrorCode::Busy, "the run did not answer in time (still starting up?)")),
        }
    }

    /// Carries out a checked request.
    pub(crate) async fn execute(&self, verb: Verb) -> Response {
        match verb {
            Verb::Ping => Response::done(),
            Verb::Status => match self.ask(Command::Status).await {
                Ok(mut status) => {
                    let state = self.state.lock();
                    status.algorithm = self.algorithm.to_string();
                    status.map = self.map.to_string();
                    status.visited = state.visited();
                    status.free_cells = state.free_cells();
                    status.coverage_pct = state.coverage_pct();
                    if let Some(picture) = state.formation() {
                        let (world_s, activations, _) = picture.progress();
                        status.formation = Some(FormationStatus { world_s, activations, converged: picture.converged() });
                    }
                    status.partition_finished = state.partition().map(|p| p.finished());
                    Response { status: Some(status), ..Response::done() }
                }
                Err(failed) => failed,
            },
            Verb::Kill(rank) => match self.ask(|reply| Command::Kill { rank, reply }).await {
                Ok(Ok(killed)) => Response { killed: Some(killed), ..Response::done() },
                Ok(Err(refused)) => Response::failed(ErrorCode::Refused, refused),
                Err(failed) => failed,
            },
            Verb::Restart(rank) => match self.ask(|reply| Command::Restart { rank, reply }).await {
                Ok(Ok(restarted)) => Response { restarted: Some(restarted), ..Response::done() },
                Ok(Err(refused)) => Response::failed(ErrorCode::Refused, refused),
                Err(failed) => failed,
            },
            Verb::Pause => match self.ask(Command::Pause).await {
                Ok(Ok(answer)) => {
                    self.state.lock().set_paused(true);
                    Response { paused: Some(answer), ..Response::done() }
                }
                Ok(Err(refused)) => Response::failed(ErrorCode::Refused, refused),
                Err(failed) => failed,
            },
            Verb::Resume => match self.ask(Command::Resume).await {
                Ok(Ok(answer)) => {
                    self.state.lock().set_paused(false);
                    Response { paused: Some(answer), ..Response::done() }
                }
                Ok(Err(refused)) => Response::failed(ErrorCode::Refused, refused),
                Err(failed) => failed,
            },
            Verb::Seek(iteration) => match self.ask(|reply| Command::Seek { iteration, reply }).await {
                Ok(Ok(answer)) => Response { paused: Some(answer), ..Response::done() },
                Ok(Err(refused)) => Response::failed(ErrorCode::Refused, refused),
                Err(failed) => failed,
            },
            Verb::Stop => match self.ask(Command::Stop).await {
                Ok(()) => Response::done(),
                Err(failed) => failed,
            },
        }
    }
}

/// What `run`/`demo` ask for beyond the control socket.
#[derive(Debug, Clone, Default)]
pub struct SurfaceOptions {
    /// Serve the live view on this loopback address.
    pub view: Option<SocketAddr>,
}

/// The control socket (and the view, if asked for) of one live run. Dropping it removes
/// `control.json` and `view.url` and stops both servers.
#[derive(Debug)]
pub struct Surface {
    commands: mpsc::Receiver<Command>,
    handle: Handle,
    out: PathBuf,
    control_task: tokio::task::JoinHandle<()>,
    view: Option<crate::view::ViewServer>,
    /// [`Surface::answer_central`]'s task, once the follow loop has handed the requests to it.
    central_task: Option<tokio::task::JoinHandle<()>>,
}

impl Surface {
    /// Opens the control socket on an ephemeral loopback port, writes `out/control.json`, and
    /// with `options.view` starts the live view and writes `out/view.url`.
    pub(crate) async fn open(out: &Path, options: &SurfaceOptions, state: Picture, map: &str) -> anyhow::Result<Surface> {
        let (handle, commands) = Handle::new(state, map);
        let token = handle.token().to_owned();
        let listener = tokio::net::TcpListener::bind((std::net::Ipv4Addr::LOCALHOST, 0)).await.context("opening the control socket")?;
        let addr = listener.local_addr().context("reading the control socket's address")?;
        let control_task = tokio::spawn(server::serve(listener, handle.clone()));
        let file = ControlFile { addr, token: token.clone(), pid: std::process::id() };
        let text = serde_json::to_string_pretty(&file).context("serialising control.json")?;
        write_private(&out.join(CONTROL_FILE), &(text + "\n"))?;
        let view = match options.view {
            Some(addr) => {
                let server = crate::view::serve(addr, handle.clone()).await?;
                write_private(&out.join(VIEW_URL_FILE), &format!("{}\n", server.url))?;
                Some(server)
            }
            None => None,
        };
        Ok(Surface { commands, handle, out: out.to_path_buf(), control_task, view, central_task: None })
    }

    /// The view's URL, token included, if the view is served.
    pub fn view_url(&self) -> Option<&str> {
        self.view.as_ref().map(|v| v.url.as_str())
    }

    /// Prints the live view's address, if there is a view: on stdout, or on stderr when
    /// `quiet` (with `--json`, whose stdout is the metrics line).
    pub fn announce_view(&self, quiet: bool) {
        if let Some(url) = self.view_url() {
            if quiet {
                eprintln!("live view: {url}");
            } else {
                println!("live view: {url}");
            }
        }
    }

    /// The way into the run (a replay's player folds records into its state).
    pub(crate) fn handle(&self) -> &Handle {
        &self.handle
    }

    /// The trace sink's tap.
    pub(crate) fn tap(&self) -> Tap {
        Tap(self.handle.state.clone())
    }

    /// Answers the requests from now on on the runtime, for a run whose fleet has gone while
    /// its central work goes on (a partition run's steps 5-11, on another thread): `status` from
    /// the picture (no processes), `stop` by raising `stop` for that work to see between its
    /// steps, and every verb that needs a fleet or a replay refused.
    pub(crate) fn answer_central(&mut self, stop: Arc<std::sync::atomic::AtomicBool>) {
        let (_, closed) = mpsc::channel(1);
        let mut commands = std::mem::replace(&mut self.commands, closed);
        let state = self.handle.state.clone();
        self.central_task = Some(tokio::spawn(async move {
            while let Some(command) = commands.recv().await {
                answer_central(command, &state, &stop);
            }
        }));
    }

    /// Marks the run ended (`reason`) so the view's streams send a last frame and close, and
    /// gives them up to [`crate::view::FINAL_FRAME_PATIENCE`] to do so.
    pub(crate) async fn finish(&mut self, reason: &str) {
        self.commands.close();
        // Its queue goes with it, so a request still waiting is answered that the run is ending.
        if let Some(task) = self.central_task.take() {
            task.abort();
        }
        self.handle.state.lock().end(reason);
        if let Some(view) = &self.view {
            view.drain().await;
        }
        // The answers already given to the follow loop's replies (the `stop` that ended the run)
        // are written before the runtime that writes them goes.
        let deadline = tokio::time::Instant::now() + ANSWER_DRAIN;
        while self.handle.answering.load(std::sync::atomic::Ordering::SeqCst) > 0 && tokio::time::Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
}

/// Why a run whose fleet has gone refuses the verbs that need one.
const CENTRAL_ONLY: &str = "the robots have finished and the fleet is gone; the run's central steps take no kill, restart, pause or seek";

/// [`Surface::answer_central`]'s side of a command.
fn answer_central(command: Command, state: &SharedState, stop: &std::sync::atomic::AtomicBool) {
    match command {
        Command::Status(reply) => {
            let _ = reply.send(FleetStatus::of_processes(0, state.lock().alive(), Vec::new()));
        }
        Command::Stop(reply) => {
            stop.store(true, std::sync::atomic::Ordering::SeqCst);
            let _ = reply.send(());
        }
        Command::Kill { reply, .. } => {
            let _ = reply.send(Err(CENTRAL_ONLY.into()));
        }
        Command::Restart { reply, .. } => {
            let _ = reply.send(Err(CENTRAL_ONLY.into()));
        }
        Command::Pause(reply) | Command::Resume(reply) | Command::Seek { reply, .. } => {
            let _ = reply.send(Err(CENTRAL_ONLY.into()));
        }
    }
}

/// The next command for the follow loop; never resolves without a surface.
pub(crate) async fn next_command(surface: &mut Option<&mut Surface>) -> Command {
    match surface {
        Some(surface) => match surface.commands.recv().await {
            Some(command) => command,
            None => std::future::pending().await,
        },
        None => std::future::pending().await,
    }
}

impl Drop for Surface {
    fn drop(&mut self) {
        self.control_task.abort();
        if let Some(task) = &self.central_task {
            task.abort();
        }
        for name in [CONTROL_FILE, VIEW_URL_FILE] {
            let _ = std::fs::remove_file(self.out.join(name));
        }
    }
}

/// 128 random bits from the operating system's generator, in hex.
fn fresh_token() -> String {
    let bytes: [u8; 16] = rand::random();
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Writes `text` to `path` readable by its owner only, through a temporary file and a rename so
/// that a reader never sees half a file.
pub(crate) fn write_private(path: &Path, text: &str) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp");
    let _ = std::fs::remove_file(&tmp);
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(&tmp)
        .with_context(|| format!("creating {}", tmp.display()))?;
    file.write_all(text.as_bytes()).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_parse_into_verbs_or_say_why_not() {
        let parse = |line: &str| serde_json::from_str::<Request>(line).map_err(|e| e.to_string()).and_then(|r| r.verb());
        assert_eq!(parse(r#"{"token":"t","verb":"kill","rank":3}"#), Ok(Verb::Kill(Rank(3))));
        assert_eq!(parse(r#"{"token":"t","verb":"restart","rank":3}"#), Ok(Verb::Restart(Rank(3))));
        assert!(parse(r#"{"token":"t","verb":"restart"}"#).unwrap_err().contains("rank"));
        assert_eq!(parse(r#"{"token":"t","verb":"status"}"#), Ok(Verb::Status));
        assert!(parse(r#"{"token":"t","verb":"kill"}"#).unwrap_err().contains("rank"));
        assert_eq!(parse(r#"{"token":"t","verb":"pause"}"#), Ok(Verb::Pause));
        assert_eq!(parse(r#"{"token":"t","verb":"resume"}"#), Ok(Verb::Resume));
        assert!(parse(r#"{"token":"t","verb":"pause","rank":1}"#).unwrap_err().contains("no rank"));
        assert!(parse(r#"{"token":"t","verb":"freeze"}"#).unwrap_err().contains("unknown verb"));
        assert_eq!(parse(r#"{"token":"t","verb":"seek","iteration":7}"#), Ok(Verb::Seek(7)));
        assert!(parse(r#"{"token":"t","verb":"seek"}"#).unwrap_err().contains("needs an iteration"));
        assert!(parse(r#"{"token":"t","verb":"pause","iteration":7}"#).unwrap_err().contains("no iteration"));
        assert!(parse(r#"{"token":"t","verb":"stop","extra":1}"#).is_err());
        assert!(parse(r#"{"verb":"stop"}"#).is_err());
        assert!(parse("not json").is_err());
    }

    #[test]
    fn with_the_fleet_gone_status_and_stop_are_answered_and_the_rest_refused() {
        let picture = crate::view::partition::PartitionPicture::new("kh".into(), 1, 2, |_| true, 2, 1.0);
        let (handle, _commands) = Handle::new(Picture::Partition(picture), "office");
        let stop = std::sync::atomic::AtomicBool::new(false);
        let (reply, mut status) = oneshot::channel();
        answer_central(Command::Status(reply), handle.state(), &stop);
        let status = status.try_recv().unwrap_or_else(|_| unreachable!("status is answered at once"));
        assert_eq!((status.robots_alive, status.processes.len()), (2, 0));
        let (reply, mut killed) = oneshot::channel();
        answer_central(Command::Kill { rank: Rank(1), reply }, handle.state(), &stop);
        assert!(killed.try_recv().is_ok_and(|answer| answer.is_err_and(|why| why.contains("fleet is gone"))));
        let (reply, mut paused) = oneshot::channel();
        answer_central(Command::Pause(reply), handle.state(), &stop);
        assert!(paused.try_recv().is_ok_and(|answer| answer.is_err()));
        assert!(!stop.load(std::sync::atomic::Ordering::SeqCst));
        let (reply, mut stopped) = oneshot::channel();
        answer_central(Command::Stop(reply), handle.state(), &stop);
        assert!(stopped.try_recv().is_ok() && stop.load(std::sync::atomic::Ordering::SeqCst), "stop raises the flag");
    }

    #[test]
    fn tokens_are_fresh_hex() {
        let (a, b) = (fresh_token(), fresh_token());
        assert_eq!(a.len(), 32);
        assert!(a.chars().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a, b);
    }
}
