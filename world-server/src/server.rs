//! The world-server process: serves a [`World`] over `wire`.
//!
//! Robot nodes send body commands (sense, step); a step completes after `move_ms` of wall-clock
//! time, and the node then gets what its body senses at the new cell. The orchestrator gets every
//! completed step (for the trace and its progress line), the moment coverage completes, and the
//! final ground truth when it stops the world. Commands the world refuses are answered with a
//! reason; nothing a peer sends can panic the process.
//!
//! The operator's pause (`orchestrator pause`, the orchestrator's `Pause`) stops the world's
//! clock with the robots' ([`coord::host::PauseClock`]): robot commands that arrive meanwhile
//! wait in order, no step completes, and at `Resume` every step in progress is due as much later
//! as the pause lasted and the step clock goes on from where it stood.

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use coord::coverage::Rank;
use coord::grid::Cell;
use coord::host::{PauseClock, StepClock};
use coord::time::Millis;
use tokio::time::Instant;
use wire::messages::world_to_orchestrator::TruthReport;
use wire::messages::{orchestrator_to_world, robot_to_world, world_to_orchestrator, world_to_robot, Message};
use wire::transport::Mailbox;
use wire::Endpoint;

use world::terrain::Terrain;
use world::world::{GroundTruth, World};

/// The world-server's command line.
#[derive(Debug, clap::Parser)]
#[command(name = "world-server", about = "Serves the grid world (physics, sensing, ground truth) to a fleet")]
pub struct Args {
    /// Coverage: the map, in Moving AI `.map` format.
    #[arg(long, required_unless_present_any = ["floor", "partition"])]
    pub map: Option<PathBuf>,
    /// Coverage: start cells in rank order, `ROW,COL;ROW,COL;...`.
    #[arg(long, required_unless_present_any = ["floor", "partition"])]
    pub starts: Option<String>,
    /// Formation: serve the continuous floor instead, with robots at `X,Y;X,Y;...` (metres,
    /// in id order).
    #[arg(long, conflicts_with_all = ["map", "starts", "partition"])]
    pub floor: Option<String>,
    /// Partition: serve the partition world described by this JSON file
    /// ([`crate::partition_server::WorldSetup`], written by the orchestrator).
    #[arg(long, conflicts_with_all = ["map", "starts"])]
    pub partition: Option<PathBuf>,
    /// Formation and partition: world seconds per wall-clock second.
    #[arg(long, default_value_t = 20.0)]
    pub speedup: f64,
    /// Formation: a robot silent for this long (wall ms) is dead and its body leaves the floor.
    #[arg(long, default_value_t = 3000)]
    pub failure_timeout_ms: u64,
    /// Wall-clock duration of one step, in milliseconds.
    #[arg(long, default_value_t = 5)]
    pub move_ms: u64,
    /// Formation, camera runs: render the overhead camera described by this JSON file (a
    /// `localizer::CameraModel`, written by the orchestrator) instead of sending robots the CSC.
    #[arg(long, requires_all = ["floor", "camera_stream"])]
    pub camera: Option<PathBuf>,
    /// Camera runs: frames per world second.
    #[arg(long, default_value_t = 10.0)]
    pub camera_fps: f64,
    /// Camera runs: the iceoryx2 prefix of the frame stream (`PREFIX/camera/samples`).
    #[arg(long)]
    pub camera_stream: Option<String>,
    /// Camera runs: also write every rendered frame into this directory as
    /// `frame-SEQUENCE.png`, with the true poses it shows as `frame-SEQUENCE.json`.
    #[arg(long, requires = "camera")]
    pub save_frames: Option<PathBuf>,
    /// How the fleet talks.
    #[command(flatten)]
    pub transport: fleet_process::TransportArgs,
}

/// Parses `ROW,COL;ROW,COL;...`.
pub fn parse_cells(text: &str) -> Result<Vec<Cell>, String> {
    text.split(';')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|pair| {
            let (r, c) = pair.split_once(',').ok_or_else(|| format!("{pair:?} is not ROW,COL"))?;
            let row = r.trim().parse().map_err(|_| format!("{r:?} is not a row number"))?;
            let col = c.trim().parse().map_err(|_| format!("{c:?} is not a column number"))?;
            Ok(Cell::new(row, col))
        })
        .collect()
}

/// Formats cells for [`parse_cells`].
pub fn format_cells(cells: &[Cell]) -> String {
    cells.iter().map(|c| format!("{},{}", c.row, c.col)).collect::<Vec<_>>().join(";")
}

/// The ground truth as the wire reports it.
pub fn truth_report(truth: GroundTruth) -> TruthReport {
    TruthReport {
        free_cells: truth.free_cells as u64,
        visited_cells: truth.visited_cells as u64,
        cells_unreachable: truth.cells_unreachable as u64,
        total_moves: truth.total_moves,
        redundant_moves: truth.redundant_moves,
        completed_at_round: truth.completed_at_round,
    }
}

/// Runs the world-server until the orchestrator stops it.
pub async fn run(args: Args) -> anyhow::Result<()> {
    if let Some(setup) = &args.partition {
        return crate::partition_server::run(setup, args.speedup, &args.transport).await;
    }
    if let Some(floor) = &args.floor {
        let camera = match (&args.camera, &args.camera_stream) {
            (Some(path), Some(stream)) => {
                let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
                let model = serde_json::from_str(&text).with_context(|| format!("parsing the camera model {}", path.display()))?;
                Some(crate::floor_server::CameraArgs {
                    model,
                    fps: args.camera_fps,
                    stream: stream.clone(),
                    save_frames: args.save_frames.clone(),
                })
            }
            _ => None,
        };
        return crate::floor_server::run(floor, args.speedup, Duration::from_millis(args.failure_timeout_ms), &args.transport, camera)
            .await;
    }
    let (Some(map), Some(starts)) = (&args.map, &args.starts) else { anyhow::bail!("--map and --starts are required without --floor") };
    let terrain = Terrain::load(map).with_context(|| format!("loading map {}", map.display()))?;
    let starts = parse_cells(starts).map_err(anyhow::Error::msg).context("parsing --starts")?;
    let world = World::new(terrain, &starts).context("placing the robots")?;
    let directory = args.transport.directory(Endpoint::World).map_err(anyhow::Error::msg)?;
    let mailbox = Mailbox::open(Endpoint::World, &directory).await.context("opening the world's inbox")?;
    serve(world, mailbox, Duration::from_millis(args.move_ms)).await
}

/// Robot commands kept while the run is paused; more are refused (a robot sends one or two per
/// step, and a paused robot sends none, so only those in flight at the pause arrive).
const MAX_COMMANDS_DURING_PAUSE: usize = 4096;

/// The steps in progress and the step clock, as the world-server keeps them.
struct Steps {
    /// When each step completes (host instant, a tie-breaking id), and whose it is.
    due: BTreeMap<(Instant, u64), Rank>,
    next_id: u64,
    duration: Duration,
    clock: StepClock,
    /// The mission time of the first robot command: the step clock of moves tagged
    /// WORLD_COUNTS_ROUND starts then, when the robots start the mission.
    clock_epoch: Option<Millis>,
    /// The operator's pauses (`coord::host::PauseClock`): the step clock stands still and no
    /// step completes while paused.
    pause: PauseClock,
    started: Instant,
}

impl Steps {
    fn host_now(&self) -> Millis {
        Millis(self.started.elapsed().as_millis() as u64)
    }

    fn pause(&mut self) {
        self.pause.pause(self.host_now());
    }

    /// Ends a pause: every step in progress completes as much later as the pause lasted.
    fn resume(&mut self) {
        let Some(length) = self.pause.resume(self.host_now()) else { return };
        let shift = Duration::from_millis(length);
        self.due = std::mem::take(&mut self.due).into_iter().map(|((at, id), rank)| ((at + shift, id), rank)).collect();
    }
}

/// Carries out one robot's command.
fn robot_command(world: &mut World, mailbox: &Mailbox, steps: &mut Steps, command: robot_to_world::Message) {
    let mission_now = steps.pause.mission(steps.host_now());
    steps.clock_epoch.get_or_insert(mission_now);
    match command {
        robot_to_world::Message::Sense { rank } => {
            let reply = match world.sense(rank) {
                Ok(reading) => world_to_robot::Message::Sensed(reading),
                Err(error) => world_to_robot::Message::Refused { reason: error.to_string() },
            };
            send(mailbox, Endpoint::Robot(rank), Message::WorldToRobot(reply));
        }
        robot_to_world::Message::MoveTo { rank, cell, round } => {
            let elapsed = mission_now.0.saturating_sub(steps.clock_epoch.map_or(0, |e| e.0));
            let round = steps.clock.stamp(round, Millis(elapsed));
            match world.begin_step(rank, cell, round) {
                Ok(()) => {
                    steps.next_id += 1;
                    steps.due.insert((Instant::now() + steps.duration, steps.next_id), rank);
                }
                Err(error) => {
                    tracing::warn!(%rank, %error, "refused a step");
                    send(
                        mailbox,
                        Endpoint::Robot(rank),
                        Message::WorldToRobot(world_to_robot::Message::Refused { reason: error.to_string() }),
                    );
                    send(
                        mailbox,
                        Endpoint::Orchestrator,
                        Message::WorldToOrchestrator(world_to_orchestrator::Message::Refused { rank, reason: error.to_string() }),
                    );
                }
            }
        }
        other => tracing::warn!(?other, "unexpected robot command"),
    }
}

fn send(mailbox: &Mailbox, to: Endpoint, message: Message) {
    if let Err(error) = mailbox.send(to, &message) {
        tracing::warn!(%to, %error, "send failed");
    }
}

/// Serves `world` on `mailbox` until told to stop.
pub async fn serve(mut world: World, mut mailbox: Mailbox, move_time: Duration) -> anyhow::Result<()> {
    send(&mailbox, Endpoint::Orchestrator, Message::WorldToOrchestrator(world_to_orchestrator::Message::Ready { pid: std::process::id() }));
    let mut steps = Steps {
        due: BTreeMap::new(),
        next_id: 0,
        duration: move_time,
        clock: StepClock::new(move_time.as_millis() as u64),
        clock_epoch: None,
        pause: PauseClock::default(),
        started: Instant::now(),
    };
    // Robot commands that arrived while paused, in order.
    let mut held: VecDeque<robot_to_world::Message> = VecDeque::new();
    let mut completion_reported = false;
    let mut terminate =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("installing the SIGTERM handler")?;
    loop {
        let next_step = if steps.pause.is_paused() { None } else { steps.due.keys().next().map(|(at, _)| *at) };
        tokio::select! {
            received = mailbox.recv_envelope() => {
                let Some(envelope) = received else { anyhow::bail!("the world's inbox closed") };
                match envelope.message {
                    Message::RobotToWorld(command) if steps.pause.is_paused() => {
                        if held.len() < MAX_COMMANDS_DURING_PAUSE {
                            held.push_back(command);
                        } else {
                            tracing::warn!(?command, "a robot command dropped: too many arrived during the pause");
                        }
                    }
                    Message::RobotToWorld(command) => robot_command(&mut world, &mailbox, &mut steps, command),
                    Message::OrchestratorToWorld(orchestrator_to_world::Message::Pause) => {
                        tracing::info!("paused by the operator");
                        steps.pause();
                    }
                    Message::OrchestratorToWorld(orchestrator_to_world::Message::Resume) => {
                        tracing::info!(held = held.len(), "resumed by the operator");
                        steps.resume();
                        while let Some(command) = held.pop_front() {
                            robot_command(&mut world, &mailbox, &mut steps, command);
                        }
                    }
                    Message::OrchestratorToWorld(orchestrator_to_world::Message::Killed { rank }) => {
                        match world.kill(rank) {
                            Ok(cell) => tracing::info!(%rank, %cell, "robot killed; its body stays where it stopped"),
                            Err(error) => tracing::warn!(%rank, %error, "kill of an unknown robot"),
                        }
                    }
                    Message::OrchestratorToWorld(orchestrator_to_world::Message::Restarted { rank }) => {
                        match world.revive(rank) {
                            Ok(cell) => tracing::info!(%rank, %cell, "robot restarted; its body goes on from where it stopped"),
                            Err(error) => tracing::warn!(%rank, %error, "restart of an unknown robot"),
                        }
                    }
                    Message::OrchestratorToWorld(orchestrator_to_world::Message::Stop) => {
                        let truth = truth_report(world.ground_truth());
                        send(&mailbox, Endpoint::Orchestrator, Message::WorldToOrchestrator(world_to_orchestrator::Message::Final(truth)));
                        // Give the transport a moment to deliver the final report before exiting.
                        tokio::time::sleep(Duration::from_millis(100)).await;
                        return Ok(());
                    }
                    other => tracing::warn!(from = %envelope.from, ?other, "unexpected message"),
                }
            }
            _ = sleep_until(next_step) => {
                let Some(((_, _), rank)) = steps.due.pop_first() else { continue };
                let from = world.bodies().get(&rank).map(|b| b.cell);
                let target = world.bodies().get(&rank).and_then(|b| b.stepping_to);
                let (Some(from), Some((to, round))) = (from, target) else { continue };
                let redundant = world.is_visited(to);
                match world.complete_step(rank) {
                    Ok(reading) => {
                        send(&mailbox, Endpoint::Robot(rank), Message::WorldToRobot(world_to_robot::Message::Sensed(reading)));
                        send(&mailbox, Endpoint::Orchestrator, Message::WorldToOrchestrator(world_to_orchestrator::Message::Moved { rank, from, to, round, redundant }));
                    }
                    Err(error) => tracing::debug!(%rank, %error, "step abandoned"),
                }
                let truth = world.ground_truth();
                if truth.is_complete() && !completion_reported {
                    completion_reported = true;
                    tracing::info!(round = ?truth.completed_at_round, "coverage complete");
                    send(&mailbox, Endpoint::Orchestrator, Message::WorldToOrchestrator(world_to_orchestrator::Message::CoverageComplete(truth_report(truth))));
                }
            }
            _ = terminate.recv() => {
                tracing::info!("SIGTERM: exiting");
                return Ok(());
            }
        }
    }
}

/// Waits until `deadline`; at once if it has passed. tokio's timer rounds a deadline up to its
/// next millisecond tick, so a step of `--move-ms 0` (due the moment it begins) waited 0-2 ms
/// for the tick, and with it the robot's sensing and, often, the token it was to accept.
async fn sleep_until(deadline: Option<Instant>) {
    match deadline {
        Some(at) if at <= Instant::now() => {}
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}
