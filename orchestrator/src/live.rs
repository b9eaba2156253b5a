//! `orchestrator run`: a real fleet, one world-server process, one robot-node process per
//! robot and, for the algorithms that have one, a coverage-planner process, talking over iceoryx2
//! or TCP.
//!
//! The orchestrator opens its own inbox, starts the world and the robots (binaries found beside
//! its own executable), writes `fleet.json` at once, waits for every process to report ready,
//! sends `Start` (the network set-up of thesis 5.7.1), and then follows the run: every robot
//! event and every world step goes to `trace.jsonl`, the fault schedule is applied (SIGKILL, then
//! waitpid so no zombie keeps iceoryx2 resources alive, then a note to the world so the body
//! stops), and the world's ground truth decides completion. At the end, or on Ctrl-C / SIGTERM,
//! every process it started is stopped, reaped and its iceoryx2 resources cleaned, and the
//! artifacts are written whatever happened.

use std::collections::{BTreeMap, BTreeSet};
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use coord::coverage::fast::FastEvent;
use coord::coverage::node::{NodeEvent, Peer};
use coord::coverage::Rank;
use coord::host::faults::{FaultPlan, TrapAction};
use coord::host::{Milestone, StepClock};
use coord::time::Millis;
use coord::trace::{HostEvent, TraceEvent, TraceRecord};
use serde::Serialize;
use tokio::process::{Child, Command};
use wire::messages::orchestrator_to_robot::{self, Start};
use wire::messages::world_to_orchestrator::TruthReport;
use wire::messages::{orchestrator_to_world, robot_to_orchestrator, world_to_orchestrator, Message};
use wire::transport::iceoryx2::{Iceoryx2Sizing, ReapedProcess};
use wire::transport::{format_tcp_addresses, Directory, Mailbox, TransportKind};
use wire::Endpoint;

use crate::artefacts::RunArtefacts;
use crate::config::Resolved;
use crate::control::{self, Surface, SurfaceOptions};
use crate::metrics::{self, Metrics, RunOutcome, TraceFile, TraceTally};
use crate::view::state::ViewState;

/// Ping rounds timed during the ready handshake ([`Fleet::measure_hop`]).
const HOP_ROUNDS: u32 = 8;

/// How long processes get to come up and report ready.
pub(crate) const STARTUP_PATIENCE: Duration = Duration::from_secs(30);
/// What one route costs the fleet to open when every node opens all of its routes at once
/// (`Fleet::open_routes`): an iceoryx2 publisher takes 10-30 ms of a core, and all of them
/// share this machine's cores. A 64-robot fleet on iceoryx2 (4,356 routes on 2 cores) did not
/// have them open within [`STARTUP_PATIENCE`]; this allows it 87 s.
const ROUTE_OPEN_ALLOWANCE: Duration = Duration::from_millis(20);
/// How often the supervisor looks for robot processes that ended on their own (a `kill -9` by
/// hand, a crash): `waitpid(WNOHANG)` per child, cheap; the survivors hear of it at most this late.
pub(crate) const REAP_EVERY: Duration = Duration::from_millis(10);
/// How long a stopped process gets to exit before it is killed.
pub(crate) const STOP_PATIENCE: Duration = Duration::from_secs(3);

/// How long a bridge process may take to open its robot's port and listen on its socket.
const BRIDGE_START_PATIENCE: Duration = Duration::from_secs(10);

/// One line of `fleet.json`.
#[derive(Debug, Clone, Serialize)]
struct FleetEntry {
    rank: Option<u16>,
    pid: u32,
    role: &'static str,
}

pub(crate) struct Spawned {
    pub(crate) child: Child,
    pub(crate) pid: u32,
    /// Taken before the process was started.
    started: Instant,
    /// Taken once `waitpid` returned for it (or it was given up on after a SIGKILL).
    reaped: Option<Instant>,
}

impl Spawned {
    pub(crate) fn is_reaped(&self) -> bool {
        self.reaped.is_some()
    }

    /// Records that the process was reaped, now (the first time only).
    pub(crate) fn mark_reaped(&mut self) {
        self.reaped.get_or_insert_with(Instant::now);
    }

    /// The process's life, for the iceoryx2 clean-up after it, once it is reaped.
    fn reaped_process(&self) -> Option<ReapedProcess> {
        Some(ReapedProcess { pid: self.pid, started: self.started, reaped: self.reaped? })
    }
}

/// The fleet's processes and the orchestrator's inbox; shared by both missions.
pub(crate) struct Fleet {
    pub(crate) mailbox: Mailbox,
    pub(crate) world: Spawned,
    /// The central process (the `planner` endpoint): a coverage planner or DK's clock.
    pub(crate) planner: Option<Spawned>,
    /// Its name in `fleet.json` and messages.
    pub(crate) planner_role: &'static str,
    pub(crate) robots: BTreeMap<Rank, Spawned>,
    /// The incarnation each restarted robot's process runs (absent: 0, its first start), so a
    /// death notice names the process that died.
    pub(crate) incarnations: BTreeMap<Rank, coord::coverage::fast::Incarnation>,
    pub(crate) remote_pids: BTreeMap<Rank, u32>,
    pub(crate) transport: TransportKind,
    /// Serial ports of the real robots driven by local robot-nodes. Each is held by a bridge
    /// process ([`Fleet::hold_epuck`]), which stops the robot when its node's connection or
    /// heartbeat drops, as a stock e-puck would not by itself; should that process be gone when
    /// the node dies, the supervisor opens the port and stops the robot itself.
    pub(crate) real_bodies: BTreeMap<Rank, PathBuf>,
    /// The bridge process holding each e-puck's port, and its socket.
    pub(crate) bridges: BTreeMap<Rank, (Spawned, PathBuf)>,
    /// How each robot started here was started (binary, arguments, log folder), so a restart
    /// starts the same command again.
    pub(crate) robot_commands: BTreeMap<Rank, (PathBuf, Vec<String>, PathBuf)>,
    /// Every process started here, for a caller that checks they are all gone afterwards.
    pub(crate) footprint: Footprint,
    /// Robot processes replaced by a restart (reaped before it), for the clean-up after the fleet.
    replaced: Vec<Spawned>,
}

/// What a live run started, filled in as it starts things so that it is complete even when the
/// run is abandoned half-way (`orchestrator soak` bounds each run and then checks that nothing
/// is left): every process's pid (a restarted robot's old and new ones) and, on iceoryx2, the
/// fleet's name, the prefix of every service it opened. Clones share one record.
#[derive(Debug, Clone, Default)]
pub struct Footprint(std::sync::Arc<std::sync::Mutex<Started>>);

/// A [`Footprint`]'s contents.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Started {
    /// Every process started, in order.
    pub pids: Vec<u32>,
    /// The iceoryx2 fleet name (`--fleet`), none over TCP.
    pub iceoryx2_fleet: Option<String>,
}

impl Footprint {
    /// What was started so far.
    pub fn started(&self) -> Started {
        self.0.lock().map(|started| started.clone()).unwrap_or_default()
    }

    fn record(&self, change: impl FnOnce(&mut Started)) {
        if let Ok(mut started) = self.0.lock() {
            change(&mut started);
        }
    }

    pub(crate) fn add_pid(&self, pid: u32) {
        self.record(|started| started.pids.push(pid));
    }
}

/// Locates a fleet binary beside the orchestrator's own executable.
pub fn sibling_binary(name: &str) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe().context("locating the orchestrator executable")?;
    let dir = me.parent().context("the orchestrator executable has no parent directory")?;
    let path = dir.join(name);
    if !path.is_file() {
        bail!(
            "{name} not found beside the orchestrator (looked for {}); build the whole fleet first with `cargo build --release` (or `cargo build --workspace` for debug builds)",
            path.display()
        );
    }
    Ok(path)
}

/// The directory and the transport flags of a fleet of `endpoints`: a fresh iceoryx2 fleet name,
/// or TCP ports reserved on `bind` (with `fixed` addresses where given).
///
/// A TCP fleet that listens or is reached beyond this host (a `bind` or a fixed address that is
/// not loopback; the wildcard `0.0.0.0` counts) needs a fleet secret, `fleet_key`: without one it
/// is refused here, before anything starts. With one, every connection of every process is
/// authenticated (wire/src/transport/auth.rs). iceoryx2 stays on this host and relies on the
/// operating system's user permissions; a key given for it is not used.
pub(crate) fn fleet_transport(
    kind: TransportKind,
    bind: &str,
    endpoints: &[Endpoint],
    fixed: &BTreeMap<Endpoint, SocketAddr>,
    fleet_processes: usize,
    max_message_bytes: usize,
    fleet_key: Option<&Path>,
) -> anyhow::Result<(Directory, Vec<String>)> {
    let mut transport_args: Vec<String> = vec!["--transport".into(), kind.to_string()];
    let directory = match kind {
        TransportKind::Iceoryx2 => {
            // Unique per run: the pid alone could be reused by a later run while stale resources remain.
            let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or_default();
            let fleet = format!("mrc-{}-{stamp:x}", std::process::id());
            transport_args.extend([
                "--fleet".into(),
                fleet.clone(),
                "--fleet-processes".into(),
                fleet_processes.to_string(),
                "--max-message-bytes".into(),
                max_message_bytes.to_string(),
            ]);
            if let Err(error) = wire::transport::iceoryx2::cleanup_dead_nodes() {
                tracing::warn!(%error, "iceoryx2 dead-node cleanup failed");
            }
            Directory::Iceoryx2 { fleet, sizing: Iceoryx2Sizing::for_fleet(fleet_processes, max_message_bytes) }
        }
        TransportKind::Tcp => {
            let ip: IpAddr = bind.parse().with_context(|| format!("--bind {bind:?} is not an IP address"))?;
            let beyond_this_host = !ip.is_loopback() || fixed.values().any(|address| !address.ip().is_loopback());
            let key = match fleet_key {
                Some(path) => Some(std::sync::Arc::new(
                    wire::transport::auth::FleetKey::from_file(path).map_err(|error| anyhow::anyhow!("--fleet-key-file: {error}"))?,
                )),
                None if beyond_this_host => bail!(
                    "a TCP fleet reachable beyond this host (bind {bind}) needs a fleet secret: give --fleet-key-file FILE (mode 0600, the same file on every host)"
                ),
                None => None,
            };
            if let Some(path) = fleet_key {
                transport_args.extend(["--fleet-key-file".into(), path.display().to_string()]);
            }
            let mut ports = free_ports(ip, endpoints.len()).with_context(|| format!("reserving TCP ports on {ip}"))?.into_iter();
            let mut addresses = BTreeMap::new();
            for endpoint in endpoints {
                let port = ports.next().context("ran out of reserved ports")?;
                addresses.insert(*endpoint, fixed.get(endpoint).copied().unwrap_or(port));
            }
            transport_args.extend(["--peers".into(), format_tcp_addresses(&addresses)]);
            Directory::Tcp { addresses, bind: None, key }
        }
    };
    Ok((directory, transport_args))
}

/// A robot adapter reached beyond this host could be sent goals by anyone on its network: its
/// connection needs the fleet secret (docs/bridge-protocol.md, "Authentication"), whatever the
/// fleet's own transport.
fn refuse_unkeyed_bridges_beyond_this_host(bodies: &[(u16, crate::config::BodyFile)], fleet_key: Option<&Path>) -> anyhow::Result<()> {
    if fleet_key.is_some() {
        return Ok(());
    }
    for (rank, body) in bodies {
        if let crate::config::BodyFile::Bridge { address, .. } = body {
            let beyond = address.parse::<SocketAddr>().map(|a| !a.ip().is_loopback()).unwrap_or(true);
            if beyond {
                bail!(
                    "robot {rank}'s robot bridge at {address} is beyond this host and needs a fleet secret: give --fleet-key-file FILE (mode 0600) and the same secret to its adapter"
                );
            }
        }
    }
    Ok(())
}

/// Runs the resolved configuration as a live fleet. Returns the metrics, also when the mission
/// did not complete; an `Err` means the fleet could not be run at all.
pub async fn run(resolved: &Resolved, quiet: bool) -> anyhow::Result<Metrics> {
    run_with(resolved, quiet, None).await
}

/// [`run`], with the control socket (and the live view, if `surface.view`) of
/// [`crate::control`] open while the fleet runs.
pub async fn run_with(resolved: &Resolved, quiet: bool, surface: Option<&SurfaceOptions>) -> anyhow::Result<Metrics> {
    run_recorded(resolved, quiet, surface, Footprint::default()).await
}

/// [`run_with`], recording in `footprint` what it starts as it starts it.
pub async fn run_recorded(
    resolved: &Resolved,
    quiet: bool,
    surface: Option<&SurfaceOptions>,
    footprint: Footprint,
) -> anyhow::Result<Metrics> {
    let started = Instant::now();
    let out = &resolved.out;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let world_bin = sibling_binary("world-server")?;
    let robot_bin = sibling_binary("robot-node")?;
    let planner_bin = if resolved.algorithm.has_planner() { Some(sibling_binary("coverage-planner")?) } else { None };
    let terrain = crate::maps::load(&resolved.map, resolved.cell_size).with_context(|| format!("loading map {}", resolved.map))?;
    let map_path = out.join("map.map");
    std::fs::write(&map_path, terrain.to_moving_ai()).with_context(|| format!("writing {}", map_path.display()))?;
    let full_map_bytes = terrain.size().cell_count() * 4 + 1024;
    let size = terrain.size();
    // Reachable free cells, for the progress line; the world-server reports the same at the end.
    let free_cells = world::World::new(terrain.clone(), &resolved.start_cells())
        .map(|w| w.ground_truth().free_cells as u64)
        .context("placing the robots on the map")?
        .max(1);

    let fleet_processes = usize::from(resolved.robots) + 2 + usize::from(planner_bin.is_some());
    let mut endpoints = vec![Endpoint::World, Endpoint::Orchestrator];
    endpoints.extend((0..resolved.robots).map(|r| Endpoint::Robot(Rank(r))));
    if planner_bin.is_some() {
        endpoints.push(Endpoint::Planner);
    }
    let fixed: BTreeMap<Endpoint, SocketAddr> =
        resolved.node_addresses.iter().filter_map(|(rank, address)| Some((Endpoint::Robot(Rank(*rank)), address.parse().ok()?))).collect();
    refuse_unkeyed_bridges_beyond_this_host(&resolved.bodies, resolved.fleet_key_file.as_deref())?;
    let (directory, transport_args) = fleet_transport(
        resolved.transport,
        &resolved.bind,
        &endpoints,
        &fixed,
        fleet_processes,
        full_map_bytes,
        resolved.fleet_key_file.as_deref(),
    )?;
    if let Directory::Iceoryx2 { fleet, .. } = &directory {
        footprint.record(|started| started.iceoryx2_fleet = Some(fleet.clone()));
    }
    let mailbox = Mailbox::open(Endpoint::Orchestrator, &directory).await.context("opening the orchestrator's inbox")?;

    let mut world_cmd = Command::new(&world_bin);
    world_cmd
        .arg("--map")
        .arg(&map_path)
        .arg("--starts")
        .arg(world_server::server::format_cells(&resolved.start_cells()))
        .arg("--move-ms")
        .arg(resolved.move_ms.to_string())
        .args(&transport_args);
    let world = spawn(world_cmd, &logs.join("world-server.log")).context("starting world-server")?;
    footprint.add_pid(world.pid);
    let mut fleet = Fleet::new(mailbox, world, resolved.transport, "coverage-planner");
    fleet.footprint = footprint;
    if let Some(planner_bin) = &planner_bin {
        fleet.start_planner(planner_bin, &transport_args, &logs).await?;
    }
    for r in 0..resolved.robots {
        if resolved.remote_ranks.contains(&r) {
            // On stderr, so it is seen with --json too.
            eprintln!(
                "waiting for remote robot {r}; start it on its host with:\n  robot-node --rank {r} {}",
                transport_args.iter().map(|a| shell_quote(a)).collect::<Vec<_>>().join(" ")
            );
            continue;
        }
        let mut args = transport_args.clone();
        if let Some((_, body)) = resolved.bodies.iter().find(|(rank, _)| *rank == r) {
            let held = fleet.hold_epuck(Rank(r), body, out, &logs).await?;
            args.extend(body.robot_node_args(resolved.fleet_key_file.as_deref(), held.as_deref()));
        }
        fleet.start_robot(&robot_bin, Rank(r), &args, &logs).await?;
    }
    fleet.write_fleet_json(out)?;
    if !quiet {
        let planner = fleet.planner.as_ref().map(|p| format!("; coverage-planner pid {}", p.pid)).unwrap_or_default();
        println!("fleet up: world-server pid {}; robot-node pids {}{planner}", fleet.world.pid, fleet.robot_pids_text());
        println!("kill a robot by hand with `kill -9 PID`; the pids are also in {}", out.join("fleet.json").display());
    }
    let mut surface = match surface {
        Some(options) => match open_surface(options, resolved, &terrain, free_cells, quiet).await {
            Ok(surface) => Some(surface),
            Err(error) => {
                fleet.shutdown().await;
                return Err(error);
            }
        },
        None => None,
    };

    let result = match TraceSink::create(resolved, started, RunArtefacts::new(resolved, &terrain)) {
        Ok(trace) => follow(&mut fleet, resolved, size, free_cells, quiet, surface.as_mut(), trace).await,
        Err(error) => Err(error),
    };
    fleet.shutdown().await;
    let followed = result?;
    let wall_ms = started.elapsed().as_millis() as u64;
    let metrics = metrics::assemble(
        resolved,
        &RunOutcome {
            host: "processes",
            transport: resolved.transport.to_string(),
            truth: followed.truth.unwrap_or_default(),
            last_round: followed.last_round,
            end_reason: &followed.end_reason,
            wall_ms,
            mission_ms: wall_ms.saturating_sub(followed.paused_ms),
            paused_ms: Some(followed.paused_ms),
            tally: &followed.tally,
            timing: followed.timing,
            hop_ms: followed.hop_ms,
            network: &[],
            token_transport: followed.token_transport,
        },
    );
    metrics::write_metrics(out, &metrics)?;
    followed.artefacts.write(out)?;
    if let Some(surface) = &mut surface {
        surface.finish(&metrics.end_reason).await;
    }
    Ok(metrics)
}

/// The control socket and, if asked for, the live view, with the view's picture of the run
/// before its first move; prints the view's URL.
async fn open_surface(
    options: &SurfaceOptions,
    resolved: &Resolved,
    terrain: &world::terrain::Terrain,
    free_cells: u64,
    quiet: bool,
) -> anyhow::Result<Surface> {
    let size = terrain.size();
    let blocked: Vec<bool> = (0..size.cell_count()).map(|i| !terrain.is_free(size.cell_at(i))).collect();
    let fast = resolved.algorithm == coord::coverage::node::Algorithm::Fast;
    let state = ViewState::new(resolved.algorithm.to_string(), size, &blocked, free_cells, &resolved.start_cells(), fast)
        .in_frame(resolved.map_frame);
    let surface = Surface::open(&resolved.out, options, crate::view::picture::Picture::Coverage(state), &resolved.map).await?;
    surface.announce_view(quiet);
    Ok(surface)
}

struct Followed {
    truth: Option<TruthReport>,
    last_round: u64,
    end_reason: String,
    tally: TraceTally,
    artefacts: RunArtefacts,
    timing: coord::coverage::fast::FastTiming,
    hop_ms: f64,
    token_transport: Option<crate::metrics::TokenTransport>,
    /// The operator's pauses in all, in wall milliseconds.
    paused_ms: u64,
}

/// Start-up handshake, then the run itself until completion, a cap, or an interruption.
async fn follow(
    fleet: &mut Fleet,
    resolved: &Resolved,
    size: coord::grid::GridSize,
    free_cells: u64,
    quiet: bool,
    mut surface: Option<&mut Surface>,
    mut trace: TraceSink,
) -> anyhow::Result<Followed> {
    // The mission's clock: the trace's.
    let started = trace.started;
    trace.tap = surface.as_ref().map(|s| s.tap());
    // Kills asked for through the control socket, answered once applied.
    let mut control_kills = Vec::new();
    // Restarts asked for on the control socket, carried out with the schedule's.
    let mut control_restarts: Vec<control::PendingRestart> = Vec::new();
    let mut token_transport = crate::metrics::TokenTransportSamples::default();

    // Start-up: every process reports ready.
    let team: Vec<Rank> = (0..resolved.robots).map(Rank).collect();
    let patience = STARTUP_PATIENCE.max(Duration::from_secs(if resolved.remote_ranks.is_empty() { 0 } else { resolved.timeout_s }));
    fleet
        .await_ready(&team, patience, &resolved.out.join("logs"), |fleet, node, pid| {
            if let Peer::Robot(rank) = node {
                if resolved.remote_ranks.contains(&rank.0) {
                    fleet.watch_remote(rank, pid);
                    fleet.write_fleet_json(&resolved.out)?;
                }
            }
            Ok(())
        })
        .await?;
    let hop_ms = fleet.measure_hop(&team, &resolved.out.join("logs")).await?;
    let timing = resolved.timing(hop_ms);
    tracing::info!(hop_ms, ?timing, "measured the fleet's hop time");
    let start = Start {
        algorithm: resolved.algorithm,
        params: resolved.params.clone(),
        seed: resolved.seed,
        team: team.clone(),
        size,
        preferred_direction: resolved.preferred_direction,
        timing,
        token_trap: None,
        join: None,
        token_hold_ms: resolved.token_hold_ms,
    };
    // The same bookkeeping of the fault schedule as on the simulated host.
    let mut faults = FaultPlan::new(resolved.faults.clone(), team.iter().copied());
    // The planner first, so that it is up when the robots' first reports arrive.
    if fleet.planner.is_some() {
        fleet.send(Endpoint::Planner, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Start(Box::new(start.clone()))));
    }
    for rank in &team {
        let start = Start { token_trap: faults.token_trap(*rank), ..start.clone() };
        fleet.send(Endpoint::Robot(*rank), Message::OrchestratorToRobot(orchestrator_to_robot::Message::Start(Box::new(start))));
    }

    // Where each body stands, from the start cells and the world's steps, for the kill records.
    let mut positions: BTreeMap<Rank, coord::grid::Cell> = team.iter().copied().zip(resolved.start_cells()).collect();
    // Every algorithm but FAST has its iterations counted by the world's step clock.
    let clock_rounds = resolved.algorithm != coord::coverage::node::Algorithm::Fast;
    // The orchestrator's copy of that clock, started with the mission like the world's, so the
    // fault schedule fires when an iteration begins whether or not anyone moves then (as on the
    // simulated host).
    let mut mission_start = tokio::time::Instant::now();
    let clock = StepClock::new(resolved.move_ms);
    let mut step_clock = tokio::time::interval(Duration::from_millis(resolved.move_ms.max(1)));
    step_clock.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    // (victim, the iteration that kills it).
    let mut victims_to_kill: Vec<(Rank, u64)> = Vec::new();
    let mut visited_estimate = 0u64;
    let mut truth = None;
    let mut progress = tokio::time::interval(Duration::from_secs(1));
    progress.tick().await;
    let mut reap = tokio::time::interval(REAP_EVERY);
    reap.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut run_deadline = tokio::time::Instant::now() + Duration::from_secs(resolved.timeout_s);
    // The operator's pause (control socket): while it lasts, none of this loop's own clocks
    // (the step clock, timed faults, thaws, `--timeout`) runs, and at resume they move by it.
    let mut pause = control::OperatorPause::default();
    // The pauses that ended, in wall milliseconds (each as its `resumed` record says).
    let mut paused_ms = 0u64;
    // The mission's clock at the pause in progress.
    let mut paused_at_mission_ms = 0u64;
    let mut terminate =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("installing the SIGTERM handler")?;
    // (configuration number, ms from the latest kill to its formation), for the progress line.
    let mut last_reformation: Option<(u64, u64)> = None;
    let mut last_kill_ms: Option<u64> = None;
    // Frozen robots (SIGSTOPped): when each is to get SIGCONT, and whether its token trap is then
    // to be released (a `:token` freeze).
    let mut thaws: BTreeMap<Rank, (tokio::time::Instant, bool)> = BTreeMap::new();
    // Freezes whose moment came (rank, ms, holding the token), carried out with the kills below.
    let mut freezes_to_start: Vec<(Rank, u64, bool)> = Vec::new();
    // Restarts whose moment came, carried out after the kills and freezes.
    let mut restarts_to_start: Vec<Rank> = Vec::new();
    // Restarted robots whose new process has not started its mission yet: the `Start` each gets
    // at its `Ready` (again at each, until it announces itself).
    let mut restarting: BTreeMap<Rank, Start> = BTreeMap::new();
    let end_reason = loop {
        let next_timed = faults.next_timed_ms().map(|ms| mission_start + Duration::from_millis(ms));
        let next_thaw = thaws.values().map(|(at, _)| *at).min();
        if faults.round() > resolved.max_iterations {
            break "max_iterations".to_owned();
        }
        tokio::select! {
            received = fleet.mailbox.recv_envelope() => {
                let Some(envelope) = received else { bail!("the orchestrator's inbox closed") };
                match envelope.message {
                    Message::RobotToOrchestrator(robot_to_orchestrator::Message::Event { node, event: NodeEvent::Coverage(event), wall_us, .. }) => {
                        trace.record_stamped(node.rank(), TraceEvent::Coverage(event), wall_us);
                    }
                    Message::RobotToOrchestrator(robot_to_orchestrator::Message::Event { node: Peer::Robot(rank), event: NodeEvent::Fast(event), wall_us, input_sent_us }) => {
                        if matches!(event, FastEvent::JoinAnnounced { .. }) {
                            restarting.remove(&rank);
                        }
                        if let Some(milestone) = event.milestone() {
                            if matches!(milestone, Milestone::TokenTaken(_)) && resolved.remote_ranks.is_empty() {
                                token_transport.observe(wall_us, input_sent_us);
                            }
                            if let Some(at) = faults.fences(rank, milestone) {
                                // The others took it for dead; make sure it is (fencing).
                                let cell = fleet.kill(rank).await;
                                trace.record_stamped(Some(rank), TraceEvent::Fast(event), wall_us);
                                trace.record(Some(rank), TraceEvent::Host(HostEvent::Excluded { round: at, cell: positions.get(&rank).copied() }));
                                if !quiet {
                                    println!("robot {rank} ({cell}) was taken for dead by the others and left the team at iteration {at}");
                                }
                                continue;
                            }
                            let victims = faults.on_milestone(rank, milestone);
                            // Its driver stopped it holding the token: the one trap rule says
                            // whether it dies (then it is among the victims), freezes, or goes on
                            // (the last robot alive).
                            if faults.trap_closes(rank, milestone) && !victims.iter().any(|(victim, _)| *victim == rank) {
                                match faults.on_trapped(rank) {
                                    TrapAction::Freeze(ms) => freezes_to_start.push((rank, ms, true)),
                                    TrapAction::Kill | TrapAction::Release => {
                                        fleet.send(Endpoint::Robot(rank), Message::OrchestratorToRobot(orchestrator_to_robot::Message::ReleaseTrap));
                                    }
                                }
                            }
                            victims_to_kill.extend(victims);
                            let now_ms = mission_start.elapsed().as_millis() as u64;
                            freezes_to_start.extend(faults.freezes_due(now_ms).into_iter().map(|(r, ms)| (r, ms, false)));
                restarts_to_start.extend(faults.restarts_due(now_ms));
                        }
                        if let FastEvent::RingFormed { epoch, .. } = &event {
                            let now_ms = started.elapsed().as_millis() as u64;
                            last_reformation = Some((*epoch, now_ms.saturating_sub(last_kill_ms.unwrap_or(now_ms))));
                        }
                        trace.record_stamped(Some(rank), TraceEvent::Fast(event), wall_us);
                    }
                    Message::WorldToOrchestrator(world_to_orchestrator::Message::Moved { rank, from, to, round: r, redundant }) => {
                        positions.insert(rank, to);
                        if !redundant { visited_estimate += 1; }
                        trace.record(Some(rank), TraceEvent::Host(HostEvent::Moved { from, to, round: r, redundant }));
                    }
                    Message::WorldToOrchestrator(world_to_orchestrator::Message::CoverageComplete(report)) => {
                        trace.record(None, TraceEvent::Host(HostEvent::CoverageComplete { round: report.completed_at_round.unwrap_or(faults.round()) }));
                        truth = Some(report);
                        break "completed".to_owned();
                    }
                    Message::WorldToOrchestrator(world_to_orchestrator::Message::Refused { rank, reason }) => {
                        tracing::error!(%rank, %reason, "the world refused a robot's command");
                    }
                    Message::RobotToOrchestrator(robot_to_orchestrator::Message::Ready { node: Peer::Robot(rank), .. }) => {
                        // A restarted robot's new process is up: it joins with its `Start`, sent
                        // again at every `Ready` until it reports an event (over TCP the first
                        // may go down the old process's dead connection).
                        if let Some(start) = restarting.get(&rank) {
                            fleet.send(Endpoint::Robot(rank), Message::OrchestratorToRobot(orchestrator_to_robot::Message::Start(Box::new(start.clone()))));
                        }
                    }
                    Message::RobotToOrchestrator(robot_to_orchestrator::Message::Ready { .. }) => {}
                    other => tracing::debug!(?other, "unexpected message"),
                }
            }
            _ = progress.tick() => {
                if !quiet {
                    let coverage = 100.0 * (visited_estimate + u64::from(resolved.robots)).min(free_cells) as f64 / free_cells as f64;
                    let mut line = format!("iteration {} | coverage {coverage:.1}% | robots alive {} | kills {}", faults.round(), faults.alive().len(), faults.killed().len());
                    if pause.is_paused() {
                        line.push_str(" | paused");
                    }
                    if let Some((epoch, at)) = last_reformation {
                        line.push_str(&format!(" | ring re-formed (configuration {epoch}) {at} ms after the kill"));
                    }
                    println!("{line}");
                }
                trace.flush();
            }
            _ = reap.tick() => {
                for rank in fleet.crashed_robots(faults.killed()) {
                    if faults.record_death(rank) {
                        last_kill_ms = Some(started.elapsed().as_millis() as u64);
                        tracing::warn!(%rank, "a robot process exited on its own");
                        trace.record(Some(rank), TraceEvent::Host(HostEvent::Killed { round: faults.round(), cell: positions.get(&rank).copied() }));
                    }
                }
                if faults.alive().is_empty() {
                    break "stalled".to_owned();
                }
            }
            _ = step_clock.tick(), if clock_rounds && !pause.is_paused() => {
                let now_ms = mission_start.elapsed().as_millis() as u64;
                let now_round = clock.round_at(Millis(now_ms));
                victims_to_kill.extend(faults.on_clock(now_round));
                freezes_to_start.extend(faults.freezes_due(now_ms).into_iter().map(|(r, ms)| (r, ms, false)));
                restarts_to_start.extend(faults.restarts_due(now_ms));
            }
            _ = tokio::time::sleep_until(next_timed.unwrap_or(run_deadline)), if next_timed.is_some() && !pause.is_paused() => {
                let now_ms = mission_start.elapsed().as_millis() as u64;
                victims_to_kill.extend(faults.on_time(now_ms));
                freezes_to_start.extend(faults.freezes_due(now_ms).into_iter().map(|(r, ms)| (r, ms, false)));
                restarts_to_start.extend(faults.restarts_due(now_ms));
            }
            _ = tokio::time::sleep_until(next_thaw.unwrap_or(run_deadline)), if next_thaw.is_some() && !pause.is_paused() => {
                let now = tokio::time::Instant::now();
                let due: Vec<(Rank, bool)> = thaws.iter().filter(|(_, (at, _))| *at <= now).map(|(r, (_, release))| (*r, *release)).collect();
                for (rank, release) in due {
                    thaws.remove(&rank);
                    if !faults.alive().contains(&rank) {
                        continue;
                    }
                    fleet.signal(rank, libc::SIGCONT);
                    trace.record(Some(rank), TraceEvent::Host(HostEvent::Thawed { round: faults.round() }));
                    if release {
                        fleet.send(Endpoint::Robot(rank), Message::OrchestratorToRobot(orchestrator_to_robot::Message::ReleaseTrap));
                    }
                    if !quiet {
                        println!("robot {rank} resumed at iteration {}", faults.round());
                    }
                }
            }
            command = control::next_command(&mut surface) => {
                match control::answer(command, fleet, &faults, &mut pause, &mut victims_to_kill, &mut control_kills, &mut control_restarts) {
                    control::Act::Stop => break "stopped".to_owned(),
                    control::Act::Paused => {
                        paused_at_mission_ms = (started.elapsed().as_millis() as u64).saturating_sub(paused_ms);
                        trace.record(None, TraceEvent::Host(HostEvent::Paused { round: faults.round(), mission_ms: paused_at_mission_ms }));
                        if !quiet {
                            println!("paused at iteration {} (orchestrator resume to go on)", faults.round());
                        }
                    }
                    control::Act::Resumed(length) => {
                        mission_start += length;
                        run_deadline += length;
                        for (at, _) in thaws.values_mut() {
                            *at += length;
                        }
                        // The length as the resume's answer gives it, so that metrics.json's
                        // total is the sum of the records'.
                        let length_ms = length.as_millis() as u64;
                        paused_ms += length_ms;
                        // The mission's clock stood still.
                        let mission_ms = paused_at_mission_ms;
                        trace.record(None, TraceEvent::Host(HostEvent::Resumed { round: faults.round(), mission_ms, paused_ms: length_ms }));
                        if !quiet {
                            println!("resumed at iteration {} after a pause of {length_ms} ms", faults.round());
                        }
                    }
                    control::Act::Continue => {}
                }
            }
            _ = tokio::time::sleep_until(run_deadline), if !pause.is_paused() => break "timeout".to_owned(),
            _ = tokio::signal::ctrl_c() => break "interrupted".to_owned(),
            _ = terminate.recv() => break "interrupted".to_owned(),
        }
        for (victim, at) in std::mem::take(&mut victims_to_kill) {
            if !faults.may_kill(victim) {
                continue;
            }
            let cell = fleet.kill(victim).await;
            last_kill_ms = Some(started.elapsed().as_millis() as u64);
            faults.record_death(victim);
            trace.record(Some(victim), TraceEvent::Host(HostEvent::Killed { round: at, cell: positions.get(&victim).copied() }));
            if !quiet {
                println!("killed robot {victim} ({cell}) at iteration {at}");
            }
        }
        for (rank, ms, holding_token) in std::mem::take(&mut freezes_to_start) {
            if !faults.alive().contains(&rank) {
                continue;
            }
            fleet.signal(rank, libc::SIGSTOP);
            let until = tokio::time::Instant::now() + Duration::from_millis(ms);
            let entry = thaws.entry(rank).or_insert((until, false));
            entry.0 = entry.0.max(until);
            entry.1 |= holding_token;
            trace.record(Some(rank), TraceEvent::Host(HostEvent::Frozen { round: faults.round(), duration_ms: ms, holding_token }));
            if !quiet {
                println!("froze robot {rank} for {ms} ms at iteration {}", faults.round());
            }
        }
        // The operator's restarts join the schedule's, on the same path.
        for restart in &control_restarts {
            if !restarts_to_start.contains(&restart.rank()) {
                restarts_to_start.push(restart.rank());
            }
        }
        let mut restart_outcomes = control::RestartOutcomes::new();
        for rank in std::mem::take(&mut restarts_to_start) {
            // Kill (with its death notice to the world and the survivors), then start again: the
            // survivors hear of the old incarnation's death before the new one can speak.
            let round = faults.round();
            if faults.alive().contains(&rank) {
                fleet.kill(rank).await;
                faults.record_death(rank);
            }
            thaws.remove(&rank);
            let incarnation = faults.record_restart(rank);
            fleet.send(Endpoint::World, Message::OrchestratorToWorld(orchestrator_to_world::Message::Restarted { rank }));
            match fleet.restart_robot(rank, incarnation) {
                Ok(pid) => {
                    restart_outcomes.insert(rank, Ok((pid, incarnation)));
                    restarting.insert(rank, Start { token_trap: faults.token_trap(rank), join: Some(incarnation), ..start.clone() });
                    trace.record(
                        Some(rank),
                        TraceEvent::Host(HostEvent::Restarted { round, incarnation, cell: positions.get(&rank).copied() }),
                    );
                    if !quiet {
                        println!("restarted robot {rank} at iteration {round}: incarnation {incarnation}, pid {pid}");
                    }
                    fleet.write_fleet_json(&resolved.out)?;
                }
                Err(error) => {
                    restart_outcomes.insert(rank, Err(format!("{error:#}")));
                    tracing::error!(%rank, %error, "a restart could not start the robot again; it stays dead");
                    faults.record_death(rank);
                    trace.record(Some(rank), TraceEvent::Host(HostEvent::Killed { round, cell: positions.get(&rank).copied() }));
                }
            }
        }
        control::settle_kills(&mut control_kills, &faults);
        control::settle_restarts(&mut control_restarts, &restart_outcomes, faults.round());
    };
    // A run stopped while paused: its last pause lasted until now (no `resumed` record says so).
    paused_ms += pause.open_for().map_or(0, |open| open.as_millis() as u64);
    // A stopped process cannot obey the orderly stop that follows.
    for rank in thaws.keys() {
        fleet.signal(*rank, libc::SIGCONT);
    }
    trace.flush();
    // Ask the world for its final ground truth (it also answers when coverage did not complete).
    // A completed run keeps the truth at completion, as the simulated host reports it: robots of
    // some algorithms (CAC) go on stepping until they are stopped, and those steps are neither
    // the mission's nor in the trace, whose last moves are the completion's.
    let completed_truth = truth.take().filter(|_| end_reason == "completed");
    fleet.send(Endpoint::World, Message::OrchestratorToWorld(orchestrator_to_world::Message::Stop));
    let final_deadline = tokio::time::Instant::now() + Duration::from_secs(2);
    loop {
        tokio::select! {
            received = fleet.mailbox.recv_envelope() => match received {
                Some(envelope) => {
                    if let Message::WorldToOrchestrator(world_to_orchestrator::Message::Final(report)) = envelope.message {
                        truth = Some(report);
                        break;
                    }
                }
                None => break,
            },
            _ = tokio::time::sleep_until(final_deadline) => break,
        }
    }
    Ok(Followed {
        truth: completed_truth.or(truth),
        last_round: faults.round(),
        end_reason,
        tally: trace.tally,
        artefacts: trace.artefacts,
        timing,
        hop_ms,
        token_transport: token_transport.summary(),
        paused_ms,
    })
}

/// `trace.jsonl`, written as events arrive (at the `--trace` level) and flushed every second, so
/// an interrupted run keeps what it produced; every record is tallied for the metrics, folded
/// into the run's pictures and timeline and shown to the control surface, none is kept.
struct TraceSink {
    file: TraceFile,
    tally: TraceTally,
    artefacts: RunArtefacts,
    started: Instant,
    /// `started` on the wall clock, microseconds since the Unix epoch.
    started_wall_us: u64,
    /// The control surface's picture of the run, fed every record.
    tap: Option<control::Tap>,
}

/// How far before its receipt a node's own stamp may lie and still be used (a clock of another
/// host that is off by more, or an event read that late, is stamped at its receipt instead).
const STAMP_TRUST_MS: u64 = 5_000;

impl TraceSink {
    fn create(resolved: &Resolved, started: Instant, artefacts: RunArtefacts) -> anyhow::Result<TraceSink> {
        let file = TraceFile::create(&resolved.out, resolved.trace)?.in_frame(resolved.map_frame);
        let started_wall_us = fleet_process::wall_us().saturating_sub(started.elapsed().as_micros() as u64);
        Ok(TraceSink { file, tally: TraceTally::for_algorithm(resolved.algorithm), artefacts, started, started_wall_us, tap: None })
    }

    /// Records an event at its receipt.
    fn record(&mut self, rank: Option<Rank>, event: TraceEvent) {
        let t_ms = self.started.elapsed().as_millis() as u64;
        self.write(TraceRecord { t_ms, rank, event });
    }

    /// Records a node's event at the node's own stamp (`wall_us`), so the trace's times are the
    /// fleet's, not the moments this process got round to reading them; at its receipt if the
    /// stamp is missing or not to be trusted (later than the receipt, or [`STAMP_TRUST_MS`]
    /// before it).
    fn record_stamped(&mut self, rank: Option<Rank>, event: TraceEvent, wall_us: u64) {
        let received_ms = self.started.elapsed().as_millis() as u64;
        let stamped_ms = wall_us.checked_sub(self.started_wall_us).map(|us| us / 1000);
        let t_ms = match stamped_ms {
            Some(t) if wall_us > 0 && t <= received_ms && received_ms - t <= STAMP_TRUST_MS => t,
            _ => received_ms,
        };
        self.write(TraceRecord { t_ms, rank, event });
    }

    fn write(&mut self, record: TraceRecord) {
        self.file.write(&record);
        if let Some(tap) = &self.tap {
            tap.record(&record);
        }
        self.tally.observe(&record);
        self.artefacts.observe(&record);
    }

    fn flush(&mut self) {
        if let Err(error) = self.file.flush() {
            tracing::warn!(%error, "writing trace.jsonl failed");
        }
    }
}

impl Fleet {
    /// A fleet of the world alone, so far.
    pub(crate) fn new(mailbox: Mailbox, world: Spawned, transport: TransportKind, planner_role: &'static str) -> Fleet {
        Fleet {
            mailbox,
            world,
            planner: None,
            planner_role,
            robots: BTreeMap::new(),
            incarnations: BTreeMap::new(),
            remote_pids: BTreeMap::new(),
            transport,
            real_bodies: BTreeMap::new(),
            bridges: BTreeMap::new(),
            robot_commands: BTreeMap::new(),
            footprint: Footprint::default(),
            replaced: Vec::new(),
        }
    }

    /// Starts the central process (`bin`, logging to `logs/<role>.log`); on failure stops the
    /// fleet started so far.
    pub(crate) async fn start_planner(&mut self, bin: &Path, transport_args: &[String], logs: &Path) -> anyhow::Result<()> {
        let mut cmd = Command::new(bin);
        cmd.args(transport_args);
        match spawn(cmd, &logs.join(format!("{}.log", self.planner_role))) {
            Ok(spawned) => {
                self.footprint.add_pid(spawned.pid);
                self.planner = Some(spawned);
                Ok(())
            }
            Err(error) => {
                self.shutdown().await;
                Err(error.context(format!("starting {}", self.planner_role)))
            }
        }
    }

    /// Starts the bridge process that holds `rank`'s e-puck port (`orchestrator bridge hold`,
    /// logging to `logs/bridge-R.log`) and returns its socket, `out/bridge-R.sock`, for the
    /// node; `None` for a body that is no e-puck. Waits until the socket is there; on failure
    /// stops the fleet started so far.
    pub(crate) async fn hold_epuck(
        &mut self,
        rank: Rank,
        body: &crate::config::BodyFile,
        out: &Path,
        logs: &Path,
    ) -> anyhow::Result<Option<PathBuf>> {
        let crate::config::BodyFile::Epuck { port, .. } = body else { return Ok(None) };
        self.real_bodies.insert(rank, port.clone());
        match self.start_bridge(rank, port, body.heartbeat_ms(), out, logs).await {
            Ok(socket) => Ok(Some(socket)),
            Err(error) => {
                self.shutdown().await;
                Err(error.context(format!("starting the bridge process of robot {rank}'s e-puck ({})", port.display())))
            }
        }
    }

    async fn start_bridge(
        &mut self,
        rank: Rank,
        port: &Path,
        heartbeat_ms: Option<u64>,
        out: &Path,
        logs: &Path,
    ) -> anyhow::Result<PathBuf> {
        let socket = out.join(format!("bridge-{}.sock", rank.0));
        let log = logs.join(format!("bridge-{}.log", rank.0));
        let mut cmd = Command::new(sibling_binary("orchestrator")?);
        cmd.args(["bridge", "hold", "--port"]).arg(port).arg("--listen").arg(&socket);
        if let Some(ms) = heartbeat_ms {
            cmd.arg("--heartbeat-ms").arg(ms.to_string());
        }
        let mut spawned = spawn(cmd, &log)?;
        self.footprint.add_pid(spawned.pid);
        let deadline = tokio::time::Instant::now() + BRIDGE_START_PATIENCE;
        loop {
            if let Ok(Some(status)) = spawned.child.try_wait() {
                spawned.mark_reaped();
                let said = std::fs::read_to_string(&log).unwrap_or_default();
                bail!("it exited ({status}): {}", said.trim());
            }
            if std::fs::symlink_metadata(&socket).is_ok() {
                break;
            }
            if tokio::time::Instant::now() >= deadline {
                let _ = spawned.child.start_kill();
                let _ = tokio::time::timeout(STOP_PATIENCE, spawned.child.wait()).await;
                spawned.mark_reaped();
                bail!("its socket {} did not appear within {} s; see {}", socket.display(), BRIDGE_START_PATIENCE.as_secs(), log.display());
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        self.bridges.insert(rank, (spawned, socket.clone()));
        Ok(socket)
    }

    /// Starts robot `rank`'s node; on failure stops the fleet started so far.
    pub(crate) async fn start_robot(&mut self, bin: &Path, rank: Rank, transport_args: &[String], logs: &Path) -> anyhow::Result<()> {
        let mut cmd = Command::new(bin);
        cmd.arg("--rank").arg(rank.0.to_string()).args(transport_args);
        match spawn(cmd, &logs.join(format!("robot-{}.log", rank.0))) {
            Ok(spawned) => {
                self.footprint.add_pid(spawned.pid);
                self.robots.insert(rank, spawned);
                self.robot_commands.insert(rank, (bin.to_owned(), transport_args.to_vec(), logs.to_owned()));
                Ok(())
            }
            Err(error) => {
                self.shutdown().await;
                Err(error.context(format!("starting robot-node {rank}")))
            }
        }
    }

    /// Starts robot `rank`'s node again, as `incarnation` (a restart: the old process was
    /// killed and reaped first), with the command it was first started with; its log is
    /// `robot-R.I.log`. A robot not started here cannot be restarted from here.
    pub(crate) fn restart_robot(&mut self, rank: Rank, incarnation: coord::coverage::fast::Incarnation) -> anyhow::Result<u32> {
        let (bin, args, logs) = self.robot_commands.get(&rank).cloned().with_context(|| format!("robot {rank} was not started here"))?;
        let mut cmd = Command::new(&bin);
        cmd.arg("--rank").arg(rank.0.to_string()).args(&args);
        let spawned = spawn(cmd, &logs.join(format!("robot-{}.{}.log", rank.0, incarnation.0)))
            .with_context(|| format!("starting robot-node {rank} again"))?;
        let pid = spawned.pid;
        self.footprint.add_pid(pid);
        self.replaced.extend(self.robots.insert(rank, spawned));
        self.incarnations.insert(rank, incarnation);
        Ok(pid)
    }

    pub(crate) fn send(&self, to: Endpoint, message: Message) {
        if let Err(error) = self.mailbox.send(to, &message) {
            tracing::warn!(%to, %error, "send failed");
        }
    }

    pub(crate) fn robot_pids_text(&self) -> String {
        self.robots.iter().map(|(r, s)| format!("{r}={}", s.pid)).collect::<Vec<_>>().join(" ")
    }

    pub(crate) fn write_fleet_json(&self, out: &Path) -> anyhow::Result<()> {
        let mut entries = vec![FleetEntry { rank: None, pid: self.world.pid, role: "world-server" }];
        if let Some(planner) = &self.planner {
            entries.push(FleetEntry { rank: None, pid: planner.pid, role: self.planner_role });
        }
        for (rank, spawned) in &self.robots {
            entries.push(FleetEntry { rank: Some(rank.0), pid: spawned.pid, role: "robot-node" });
        }
        for (rank, pid) in &self.remote_pids {
            entries.push(FleetEntry { rank: Some(rank.0), pid: *pid, role: "robot-node (remote)" });
        }
        for (rank, (bridge, _)) in &self.bridges {
            entries.push(FleetEntry { rank: Some(rank.0), pid: bridge.pid, role: "bridge" });
        }
        let path = out.join("fleet.json");
        let text = serde_json::to_string_pretty(&entries).context("serialising fleet.json")?;
        std::fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))
    }

    /// Waits until the world, every robot of `team` and the planner (if any) have reported
    /// ready; `on_node_ready` is called once per node as it does. Fails if a process exits or
    /// `patience` runs out first, naming who is missing; `logs` is where to look.
    pub(crate) async fn await_ready(
        &mut self,
        team: &[Rank],
        patience: Duration,
        logs: &Path,
        mut on_node_ready: impl FnMut(&mut Fleet, Peer, u32) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let expected: BTreeSet<Endpoint> = std::iter::once(Endpoint::World).chain(self.nodes(team)).collect();
        let mut ready: BTreeSet<Endpoint> = BTreeSet::new();
        let deadline = tokio::time::Instant::now() + patience;
        while ready.len() < expected.len() {
            let Some(message) = self.startup_message(deadline, logs).await? else {
                let missing: Vec<String> = expected.iter().filter(|e| !ready.contains(e)).map(|e| e.name()).collect();
                bail!("processes did not report ready within {} s: {}", patience.as_secs(), missing.join(", "));
            };
            match message {
                Message::WorldToOrchestrator(world_to_orchestrator::Message::Ready { .. }) => {
                    ready.insert(Endpoint::World);
                }
                Message::RobotToOrchestrator(robot_to_orchestrator::Message::Ready { node, pid }) => {
                    if ready.insert(Endpoint::from(node)) {
                        on_node_ready(self, node, pid)?;
                    }
                }
                other => tracing::debug!(?other, "ignored during start-up"),
            }
        }
        self.open_routes(team, patience, logs).await
    }

    /// The nodes of the fleet: the robots of `team`, and the central node if there is one.
    /// The nodes that are alive by the fault plan's book: its live robots and the central node.
    pub(crate) fn nodes_alive(&self, faults: &FaultPlan) -> Vec<Endpoint> {
        let alive: Vec<Rank> = faults.alive().iter().copied().collect();
        self.nodes(&alive).collect()
    }

    fn nodes<'a>(&self, team: &'a [Rank]) -> impl Iterator<Item = Endpoint> + 'a {
        let central = self.planner.is_some().then_some(Endpoint::Planner);
        team.iter().map(|r| Endpoint::Robot(*r)).chain(central)
    }

    /// The next message during start-up, or `None` once `deadline` has passed; fails if the
    /// inbox closed or a process exited (its log is in `logs`). Malformed frames are skipped.
    async fn startup_message(&mut self, deadline: tokio::time::Instant, logs: &Path) -> anyhow::Result<Option<Message>> {
        loop {
            tokio::select! {
                received = self.mailbox.recv_envelope() => match received {
                    Some(envelope) => return Ok(Some(envelope.message)),
                    None => bail!("the orchestrator's inbox closed during start-up"),
                },
                _ = tokio::time::sleep(Duration::from_millis(200)) => {
                    if let Some(which) = self.exited_early() {
                        bail!("{which} exited during start-up; see {}", logs.display());
                    }
                }
                _ = tokio::time::sleep_until(deadline) => return Ok(None),
            }
        }
    }

    /// Has every node of `team` (and the central node) open its routes to the others now, while
    /// the fleet is not running (`OpenRoutes`), and waits until each says they are open, so no
    /// message of the mission pays for opening one: on iceoryx2 a publisher costs 10-30 ms, and a
    /// beacon to the whole team early in a run would otherwise open one per peer while the
    /// acknowledgements wait. On TCP nodes answer at once.
    ///
    /// Every node opens a route to every other at once, so the fleet opens about
    /// `processes²` of them together: `patience` is raised to that many times
    /// [`ROUTE_OPEN_ALLOWANCE`] where that is longer.
    async fn open_routes(&mut self, team: &[Rank], patience: Duration, logs: &Path) -> anyhow::Result<()> {
        let has_central = self.planner.is_some();
        let mut waiting: BTreeSet<Endpoint> = self.nodes(team).collect();
        // The nodes, the world and this process.
        let processes = waiting.len() as u32 + 2;
        let patience = patience.max(ROUTE_OPEN_ALLOWANCE * processes * processes);
        let ask = Message::OrchestratorToRobot(orchestrator_to_robot::Message::OpenRoutes { team: team.to_vec(), has_central });
        for node in &waiting {
            self.send(*node, ask.clone());
        }
        let deadline = tokio::time::Instant::now() + patience;
        while !waiting.is_empty() {
            let Some(message) = self.startup_message(deadline, logs).await? else {
                let missing: Vec<String> = waiting.iter().map(|e| e.name()).collect();
                bail!("routes were not open within {} s at: {}", patience.as_secs(), missing.join(", "));
            };
            match message {
                Message::RobotToOrchestrator(robot_to_orchestrator::Message::RoutesOpen { node }) => {
                    waiting.remove(&Endpoint::from(node));
                }
                other => tracing::debug!(?other, "ignored while the routes open"),
            }
        }
        Ok(())
    }

    /// Times [`HOP_ROUNDS`] rounds of `Ping`/`Pong` with every node of `team` (and the planner)
    /// and returns the fleet's hop time in milliseconds: the largest half round trip after the
    /// first round, which is not counted. A node that does not answer within [`STARTUP_PATIENCE`]
    /// fails the start, naming it.
    pub(crate) async fn measure_hop(&mut self, team: &[Rank], logs: &Path) -> anyhow::Result<f64> {
        let nodes: Vec<Endpoint> = self.nodes(team).collect();
        let mut worst_ms = 0.0f64;
        for seq in 0..HOP_ROUNDS {
            let mut sent: BTreeMap<Endpoint, Instant> = BTreeMap::new();
            for node in &nodes {
                sent.insert(*node, Instant::now());
                self.send(*node, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Ping { seq }));
            }
            // As patient as start-up: a loaded machine can stall a process for seconds (the hop
            // measured then is long, and so are the timeouts, which is what such a machine needs).
            let deadline = tokio::time::Instant::now() + STARTUP_PATIENCE;
            while !sent.is_empty() {
                let Some(message) = self.startup_message(deadline, logs).await? else {
                    let silent: Vec<String> = sent.keys().map(|e| e.name()).collect();
                    bail!("no answer to the start-up ping within {} s from {}", STARTUP_PATIENCE.as_secs(), silent.join(", "));
                };
                match message {
                    Message::RobotToOrchestrator(robot_to_orchestrator::Message::Pong { node, seq: answered }) if answered == seq => {
                        if let Some(at) = sent.remove(&Endpoint::from(node)) {
                            if seq > 0 {
                                worst_ms = worst_ms.max(at.elapsed().as_secs_f64() * 1000.0 / 2.0);
                            }
                        }
                    }
                    other => tracing::debug!(?other, "ignored while timing the hop"),
                }
            }
        }
        Ok(worst_ms)
    }

    /// The first process that has already exited, if any.
    pub(crate) fn exited_early(&mut self) -> Option<String> {
        if matches!(self.world.child.try_wait(), Ok(Some(_))) {
            self.world.mark_reaped();
            return Some("world-server".into());
        }
        if let Some(planner) = &mut self.planner {
            if matches!(planner.child.try_wait(), Ok(Some(_))) {
                planner.mark_reaped();
                return Some(self.planner_role.into());
            }
        }
        for (rank, spawned) in &mut self.robots {
            if matches!(spawned.child.try_wait(), Ok(Some(_))) {
                spawned.mark_reaped();
                return Some(format!("robot-node {rank}"));
            }
        }
        None
    }

    /// Robots whose process exited without being killed by the schedule (killed by hand, crashed),
    /// and remote robots whose TCP connection closed.
    pub(crate) fn crashed_robots(&mut self, killed: &BTreeSet<Rank>) -> Vec<Rank> {
        let mut gone = Vec::new();
        for (rank, spawned) in &mut self.robots {
            if killed.contains(rank) || spawned.is_reaped() {
                continue;
            }
            if let Ok(Some(status)) = spawned.child.try_wait() {
                spawned.mark_reaped();
                tracing::warn!(%rank, %status, "robot-node exited");
                gone.push(*rank);
            }
        }
        // A robot started by hand is no child of ours: its death shows as the transport losing
        // it (over TCP our connection to it closes, as its kernel closes the socket; over iceoryx2
        // its node is listed dead, for the endpoints `watch_remote` named). A report for a local
        // child is left to the reaping above, which is certain.
        while let Some(endpoint) = self.mailbox.poll_peer_down() {
            if let Endpoint::Robot(rank) = endpoint {
                if self.remote_pids.contains_key(&rank) && !killed.contains(&rank) && !gone.contains(&rank) {
                    tracing::warn!(%rank, "the transport lost a remote robot-node (closed connection, or dead iceoryx2 node)");
                    gone.push(rank);
                }
            }
        }
        for rank in &gone {
            self.announce_down(*rank);
        }
        gone
    }

    /// Records a robot started by hand (`pid`, as it reported) and asks the transport to report
    /// its death, which no reaping of ours can see.
    pub(crate) fn watch_remote(&mut self, rank: Rank, pid: u32) {
        self.remote_pids.insert(rank, pid);
        self.mailbox.watch(Endpoint::Robot(rank));
    }

    /// Tells the world and every other node that `rank`'s process is gone, as soon as this
    /// supervisor knows (it reaped the child): the failure detector's fastest signal, the same
    /// on both transports. The nodes' own timeouts and heartbeats stay as the fallback for what no
    /// supervisor sees (a frozen process, a cut link, a robot started by hand elsewhere).
    pub(crate) fn announce_down(&mut self, rank: Rank) {
        self.send(Endpoint::World, Message::OrchestratorToWorld(orchestrator_to_world::Message::Killed { rank }));
        // A child of ours runs a known incarnation; a robot started by hand elsewhere may not.
        let incarnation = self.robots.contains_key(&rank).then(|| self.incarnations.get(&rank).copied().unwrap_or_default());
        let down = Message::OrchestratorToRobot(orchestrator_to_robot::Message::PeerDown { peer: Peer::Robot(rank), incarnation });
        for other in self.robots.keys().chain(self.remote_pids.keys()).filter(|r| **r != rank) {
            self.send(Endpoint::Robot(*other), down.clone());
        }
        if self.planner.is_some() {
            self.send(Endpoint::Planner, down);
        }
        self.stop_real_body(rank);
    }

    /// Sends `S` to `rank`'s real robot, if it has one: its node is dead and a stock e-puck drives
    /// on at its last wheel speed. On a thread of its own (opening a serial port and waiting for
    /// the reply may take a while); the time from here to the robot's acknowledgement is logged.
    fn stop_real_body(&mut self, rank: Rank) {
        let Some(port) = self.real_bodies.get(&rank).cloned() else { return };
        if let Some((bridge, _)) = self.bridges.get_mut(&rank) {
            if !bridge.is_reaped() && matches!(bridge.child.try_wait(), Ok(None)) {
                // Its bridge process sends the `S` as the node's connection closes.
                tracing::info!(%rank, "the bridge process stops the e-puck of a dead robot-node");
                return;
            }
            bridge.mark_reaped();
            tracing::warn!(%rank, "the bridge process of a dead robot-node's e-puck is gone too; stopping the robot from here");
        }
        let since = std::time::Instant::now();
        let stopping = std::thread::Builder::new().name(format!("stop-epuck-{}", rank.0)).spawn(move || {
            let result = bridge_serial::open(&port, Duration::from_millis(500)).and_then(|mut link| link.stop());
            let ms = since.elapsed().as_secs_f64() * 1000.0;
            match result {
                Ok(()) => tracing::warn!(%rank, port = %port.display(), stop_ms = ms, "stopped the e-puck of a dead robot-node"),
                Err(error) => tracing::error!(%rank, %error, "could not stop the e-puck of a dead robot-node: stop it by hand"),
            }
        });
        if let Err(error) = stopping {
            tracing::error!(%rank, %error, "could not start the thread that stops a dead robot-node's e-puck: stop it by hand");
        }
    }

    /// Sends `signal` (SIGSTOP or SIGCONT for a freeze) to a robot process started here; a remote
    /// robot is out of reach and is logged.
    #[allow(unsafe_code)]
    pub(crate) fn signal(&self, rank: Rank, signal: libc::c_int) {
        match self.robots.get(&rank) {
            Some(spawned) if !spawned.is_reaped() => {
                // The pid is our own unreaped child's, so it cannot have been reused.
                let pid = spawned.pid as libc::pid_t;
                // SAFETY: kill(2) with a valid signal number has no memory-safety preconditions.
                if unsafe { libc::kill(pid, signal) } != 0 {
                    tracing::warn!(%rank, pid, signal, "could not signal a robot process");
                }
            }
            _ => tracing::warn!(%rank, signal, "a freeze names a robot not started here; ignored"),
        }
    }

    /// SIGKILLs a robot, reaps it, and tells the world. Returns a description for the log.
    pub(crate) async fn kill(&mut self, rank: Rank) -> String {
        let description = match self.robots.get_mut(&rank) {
            Some(spawned) => {
                let pid = spawned.pid;
                let _ = spawned.child.start_kill();
                // Reap at once: a zombie keeps its pid and file locks, and iceoryx2 would not see
                // the node as dead.
                let _ = tokio::time::timeout(STOP_PATIENCE, spawned.child.wait()).await;
                spawned.mark_reaped();
                format!("pid {pid}")
            }
            None => "remote; not killable from here".to_owned(),
        };
        self.announce_down(rank);
        if self.transport == TransportKind::Iceoryx2 {
            // Listing and removing a dead node's resources takes tens to hundreds of ms: off the
            // runtime thread, so the supervisor keeps reading the fleet meanwhile. The process's
            // own nodes first, also what iceoryx2 would leave of a process killed while starting.
            let reaped: Vec<ReapedProcess> = self.robots.get(&rank).and_then(Spawned::reaped_process).into_iter().collect();
            tokio::task::spawn_blocking(move || {
                if let Err(error) = wire::transport::iceoryx2::cleanup_after(&reaped) {
                    tracing::warn!(%error, "iceoryx2 dead-node cleanup failed");
                }
            });
        }
        description
    }

    /// Stops every process started here: a polite `Stop`, then SIGKILL after a grace period,
    /// always followed by waitpid; then cleans iceoryx2 resources of dead nodes.
    pub(crate) async fn shutdown(&mut self) {
        for rank in self.robots.keys().copied().collect::<Vec<_>>() {
            self.send(Endpoint::Robot(rank), Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop));
        }
        for rank in self.remote_pids.keys().copied().collect::<Vec<_>>() {
            self.send(Endpoint::Robot(rank), Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop));
        }
        if self.planner.is_some() {
            self.send(Endpoint::Planner, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop));
        }
        self.send(Endpoint::World, Message::OrchestratorToWorld(orchestrator_to_world::Message::Stop));
        let mut all: Vec<&mut Spawned> = self.robots.values_mut().collect();
        all.extend(self.planner.as_mut());
        all.push(&mut self.world);
        for spawned in all {
            if spawned.is_reaped() {
                continue;
            }
            if tokio::time::timeout(STOP_PATIENCE, spawned.child.wait()).await.is_err() {
                let _ = spawned.child.start_kill();
                let _ = tokio::time::timeout(STOP_PATIENCE, spawned.child.wait()).await;
            }
            spawned.mark_reaped();
        }
        self.release_epucks().await;
        if self.transport == TransportKind::Iceoryx2 {
            self.clean_up_after_the_fleet();
        }
    }

    /// Removes what the fleet's processes, all reaped, left in iceoryx2: their nodes, also what
    /// iceoryx2's own cleanup would leave of a process killed while it started (a restarted robot
    /// fenced at once), and the fleet's unfinished services; then every other dead node.
    fn clean_up_after_the_fleet(&self) {
        let mut spawned: Vec<&Spawned> = vec![&self.world];
        spawned.extend(self.planner.iter());
        spawned.extend(self.robots.values());
        spawned.extend(self.replaced.iter());
        let reaped: Vec<ReapedProcess> = spawned.into_iter().filter_map(Spawned::reaped_process).collect();
        let cleaned = match self.mailbox.iceoryx2_fleet() {
            Some(fleet) => wire::transport::iceoryx2::cleanup_after_fleet(fleet, &reaped),
            None => wire::transport::iceoryx2::cleanup_after(&reaped),
        };
        match cleaned {
            Ok(cleaned)
                if cleaned.unfinished_files
                    + cleaned.unfinished_services
                    + cleaned.half_made_dynamic_configs
                    + cleaned.orphan_listener_events
                    > 0 =>
            {
                tracing::info!(?cleaned, "iceoryx2: removed files its own cleanup leaves of processes killed while starting")
            }
            Ok(_) => {}
            Err(error) => tracing::warn!(%error, "iceoryx2 dead-node cleanup failed"),
        }
    }

    /// Ends the bridge processes, once their nodes are gone: SIGTERM (each stops its robot and
    /// removes its socket), then SIGKILL after a grace period, always followed by waitpid.
    #[allow(unsafe_code)]
    async fn release_epucks(&mut self) {
        for (rank, (bridge, socket)) in &mut self.bridges {
            if bridge.is_reaped() {
                continue;
            }
            // Our own unreaped child's pid, so it cannot have been reused.
            // SAFETY: kill(2) with a valid signal number has no memory-safety preconditions.
            if unsafe { libc::kill(bridge.pid as libc::pid_t, libc::SIGTERM) } != 0 {
                tracing::warn!(%rank, pid = bridge.pid, "could not signal a bridge process");
            }
            if tokio::time::timeout(STOP_PATIENCE, bridge.child.wait()).await.is_err() {
                tracing::warn!(%rank, "a bridge process did not end on SIGTERM; killed");
                let _ = bridge.child.start_kill();
                let _ = tokio::time::timeout(STOP_PATIENCE, bridge.child.wait()).await;
            }
            bridge.mark_reaped();
            // Removed by the process itself unless it was killed.
            let _ = std::fs::remove_file(&*socket);
        }
    }
}

pub(crate) fn spawn(mut cmd: Command, log: &Path) -> anyhow::Result<Spawned> {
    let file = std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    let stderr = file.try_clone().with_context(|| format!("duplicating {}", log.display()))?;
    cmd.stdin(Stdio::null()).stdout(Stdio::from(file)).stderr(Stdio::from(stderr)).kill_on_drop(true);
    let started = Instant::now();
    let child = cmd.spawn().context("spawning the process")?;
    let pid = child.id().context("the process exited before its pid could be read")?;
    Ok(Spawned { child, pid, started, reaped: None })
}

/// Chooses `count` distinct TCP ports that can be bound on `ip` now, for the listeners of the
/// processes about to start.
///
/// They come from below the kernel's ephemeral port range: ports handed out by `bind(:0)` lie in
/// that range, and an outgoing connection of any process could take one between this choice and
/// the child's own bind (it happened: "address already in use"). Below the range only another
/// listener can take a port in that window.
pub(crate) fn free_ports(ip: IpAddr, count: usize) -> std::io::Result<Vec<SocketAddr>> {
    let ephemeral_low = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|text| text.split_whitespace().next().and_then(|low| low.parse::<u16>().ok()))
        .unwrap_or(32768);
    let (low, high) = (10_000u16, ephemeral_low.min(32_768));
    let mut chosen: Vec<SocketAddr> = Vec::with_capacity(count);
    if high > low + 1000 {
        let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or_default();
        let mut state = stamp ^ u64::from(std::process::id()).rotate_left(32);
        let span = u64::from(high - low);
        for _ in 0..count * 50 {
            if chosen.len() == count {
                break;
            }
            // A small xorshift: the choice only needs to differ between concurrent runs.
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let addr = SocketAddr::new(ip, low + (state % span) as u16);
            if !chosen.contains(&addr) && std::net::TcpListener::bind(addr).is_ok() {
                chosen.push(addr);
            }
        }
    }
    while chosen.len() < count {
        // Fall back to whatever the kernel offers.
        let addr = std::net::TcpListener::bind(SocketAddr::new(ip, 0))?.local_addr()?;
        if !chosen.contains(&addr) {
            chosen.push(addr);
        }
    }
    Ok(chosen)
}

fn shell_quote(arg: &str) -> String {
    if arg.chars().all(|c| c.is_ascii_alphanumeric() || "-_.,:=/@".contains(c)) {
        arg.to_owned()
    } else {
        format!("'{}'", arg.replace('\'', "'\\''"))
    }
}
