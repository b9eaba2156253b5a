//! `orchestrator run --mission formation`: a live formation fleet (thesis chapter 3, 3.6): one
//! world-server serving the e-puck floor, one robot-node per robot, and for DK one
//! formation-clock, talking over iceoryx2 or TCP. A TCP fleet is launched as a coverage fleet is
//! ([`crate::live::fleet_transport`]): with `--fleet-key-file` every process authenticates every
//! connection, and without one a fleet reachable beyond this host is refused before anything
//! starts (docs/security.md).
//!
//! The orchestrator starts them (binaries beside its own executable), writes `fleet.json`, waits
//! for every process to report ready, sends `StartFormation` to the nodes and then to the world
//! (whose clock starts then), and follows the run: the nodes' activation events (counted, and
//! written to `trace.jsonl` with their wall-clock stamps), the world's true poses (convergence is
//! checked whenever every body rests, on the robots still alive) and removals. Robots are
//! killed as scheduled (SIGKILL, then waitpid): at the first convergence (`R@converged`) or at a
//! world time (`R@Ts`). The survivors and the world notice by the heartbeat's silence (the
//! world-server ignores the orchestrator's note of the kill), the world takes the body off the
//! floor, and the run goes on until the survivors are uniform. Every process is stopped and reaped at the end, on a cap, or on Ctrl-C / SIGTERM.
//!
//! `orchestrator run` gives the run the control surface of a coverage run ([`crate::control`]:
//! `status`, `kill` through the same kill path as the schedule's, `stop`; `pause` is refused, as
//! the nodes take none) and with `--view` the live view of its trace lines
//! ([`crate::view::formation`]).
//!
//! A camera run (`--localization camera`) adds one process, `localizer serve` (role
//! `localizer` in `fleet.json`, `logs/localizer.log`), started before the world and the robots:
//! the orchestrator writes the camera model (`camera.json`, `sim_host::camera::camera_model`,
//! the simulated host's camera) and its exact calibration (`calibration.json`), the world-server
//! renders frames into the iceoryx2 stream `FLEET/camera` (the fleet's own service prefix, or a
//! fresh one on TCP), and the localizer sends each decoded configuration to the robots. If the
//! localizer process ends before the run does, the robots stop (their configuration goes stale)
//! and the run ends with `end_reason = "localizer_lost"`.

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use coord::coverage::Rank;
use coord::formation::geometry::Point;
use coord::formation::node::{FormationEvent, RobotId};
use sim_host::formation::{formation_check_of, ActivationSpan, RemovalTime};
use tokio::process::Command;
use wire::messages::orchestrator_to_robot::{self, FormationStart};
use wire::messages::{orchestrator_to_world, robot_to_orchestrator, world_to_orchestrator, Message};
use wire::transport::Mailbox;
use wire::Endpoint;

use crate::control::{Surface, SurfaceOptions};
use crate::formation::config::FormationResolved;
use crate::formation::metrics::{self, CameraLatency, FormationMetrics, FormationOutcome, FormationTraceLine, LatencySummary};
use crate::live::{fleet_transport, sibling_binary, spawn, Fleet, Spawned, STARTUP_PATIENCE};
use crate::view::formation::FormationPicture;
use crate::view::picture::Picture;

/// How often a node sends its heartbeat (wall ms).
pub const HEARTBEAT_MS: u64 = 200;
/// Silence after which a peer is dead (wall ms): long enough that a loaded 2-core machine does
/// not stall a live process past it.
pub const FAILURE_TIMEOUT_MS: u64 = 3000;

/// The age limit of a configuration on the robots' wall clocks: `max_age_s` world seconds at the
/// speed-up, but at least [`MIN_CAMERA_AGE_MS`].
pub fn camera_max_age_wall_ms(max_age_s: f64, speedup: f64) -> u64 {
    ((max_age_s / speedup * 1000.0) as u64).max(MIN_CAMERA_AGE_MS)
}

/// The shortest age limit live (wall ms): a loaded 2-core machine can hold a process back for a
/// few hundred milliseconds, which must not blank every robot's view.
pub const MIN_CAMERA_AGE_MS: u64 = 500;

/// Runs a live formation fleet without a control socket. Returns the metrics and the trace, also
/// when the formation did not converge; an `Err` means the fleet could not be run at all.
pub async fn run(resolved: &FormationResolved, quiet: bool) -> anyhow::Result<(FormationMetrics, Vec<FormationTraceLine>)> {
    let (metrics, trace, _) = run_with(resolved, quiet, None).await?;
    Ok((metrics, trace))
}

/// [`run`] with the control socket (`orchestrator status | kill | stop DIR`) and, if asked for,
/// the live view, the same surface as a coverage run's ([`crate::control`]): returned open, so
/// that the caller closes it (removing `control.json`) once the artifacts are written.
pub async fn run_with(
    resolved: &FormationResolved,
    quiet: bool,
    surface: Option<&SurfaceOptions>,
) -> anyhow::Result<(FormationMetrics, Vec<FormationTraceLine>, Option<Surface>)> {
    let started = Instant::now();
    let out = &resolved.out;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let world_bin = sibling_binary("world-server")?;
    let robot_bin = sibling_binary("robot-node")?;
    let clock_bin = if resolved.algorithm.has_clock() { Some(sibling_binary("formation-clock")?) } else { None };
    let team: Vec<Rank> = (0..resolved.robots).map(Rank).collect();
    // A CSC of N robots and the largest node message fit easily.
    let max_message_bytes = 64 * 1024 + usize::from(resolved.robots) * 64;
    let fleet_processes = usize::from(resolved.robots) + 2 + usize::from(clock_bin.is_some());
    let mut endpoints = vec![Endpoint::World, Endpoint::Orchestrator];
    endpoints.extend(team.iter().map(|r| Endpoint::Robot(*r)));
    if clock_bin.is_some() {
        endpoints.push(Endpoint::Planner);
    }
    if resolved.camera.is_some() {
        endpoints.push(Endpoint::Localizer);
    }
    let fleet_processes = fleet_processes + usize::from(resolved.camera.is_some());
    let (directory, transport_args) = fleet_transport(
        resolved.transport,
        &resolved.bind,
        &endpoints,
        &BTreeMap::new(),
        fleet_processes,
        max_message_bytes,
        resolved.fleet_key_file.as_deref(),
    )?;
    let mailbox = Mailbox::open(Endpoint::Orchestrator, &directory).await.context("opening the orchestrator's inbox")?;
    let mut localizer = match &resolved.camera {
        Some(settings) => Some(start_localizer(resolved, settings, &directory, &transport_args, &logs)?),
        None => None,
    };
    let starts: Vec<Point> = resolved.starts().iter().map(|(_, p)| *p).collect();
    let mut world_cmd = Command::new(&world_bin);
    world_cmd
        // `=`: the first coordinate may be negative, which would read as a flag.
        .arg(format!("--floor={}", world_server::floor_server::format_points(&starts)))
        .arg("--speedup")
        .arg(resolved.speedup.to_string())
        .arg("--failure-timeout-ms")
        .arg(FAILURE_TIMEOUT_MS.to_string())
        .args(&transport_args);
    if let (Some(settings), Some(camera)) = (&resolved.camera, &localizer) {
        world_cmd
            .arg("--camera")
            .arg(out.join("camera.json"))
            .arg("--camera-fps")
            .arg(settings.fps.to_string())
            .arg("--camera-stream")
            .arg(&camera.stream);
        if let Some(dir) = &resolved.save_frames {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let dir = dir.canonicalize().with_context(|| format!("resolving {}", dir.display()))?;
            world_cmd.arg("--save-frames").arg(dir);
        }
    }
    let world = spawn(world_cmd, &logs.join("world-server.log")).context("starting world-server")?;
    let mut fleet = Fleet::new(mailbox, world, resolved.transport, "formation-clock");
    if let Some(clock_bin) = &clock_bin {
        fleet.start_planner(clock_bin, &transport_args, &logs).await?;
    }
    for rank in &team {
        let mut args = transport_args.clone();
        if let Some((_, body)) = resolved.bodies.iter().find(|(r, _)| *r == rank.0) {
            // An e-puck driven from the robot's node through the bridge process that holds its
            // port, which stops it if the node dies or freezes.
            let held = fleet.hold_epuck(*rank, body, out, &logs).await?;
            args.extend(body.robot_node_args(resolved.fleet_key_file.as_deref(), held.as_deref()));
        }
        fleet.start_robot(&robot_bin, *rank, &args, &logs).await?;
    }
    fleet.write_fleet_json(out)?;
    if let Some(camera) = &localizer {
        add_to_fleet_json(out, camera.process.pid)?;
    }
    if !quiet {
        let clock = fleet.planner.as_ref().map(|c| format!("; formation-clock pid {}", c.pid)).unwrap_or_default();
        println!("fleet up: world-server pid {}; robot-node pids {}{clock}", fleet.world.pid, fleet.robot_pids_text());
        println!("kill a robot by hand with `kill -9 PID`; the pids are also in {}", out.join("fleet.json").display());
    }
    let mut surface = match surface {
        Some(options) => match open_surface(options, resolved, quiet).await {
            Ok(surface) => Some(surface),
            Err(error) => {
                if let Some(camera) = localizer.as_mut() {
                    fleet.send(Endpoint::Localizer, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop));
                    stop_process(&mut camera.process).await;
                }
                fleet.shutdown().await;
                return Err(error);
            }
        },
        None => None,
    };
    let result = follow(&mut fleet, resolved, &team, quiet, localizer.as_mut().map(|c| &mut c.process), surface.as_mut()).await;
    if let Some(camera) = localizer.as_mut() {
        fleet.send(Endpoint::Localizer, Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop));
        stop_process(&mut camera.process).await;
    }
    fleet.shutdown().await;
    let followed = result?;
    let wall_ms = started.elapsed().as_millis() as u64;
    let final_positions: Vec<(RobotId, Point)> = followed.poses.clone();
    let survivors: Vec<RobotId> = final_positions.iter().map(|(id, _)| *id).collect();
    let check = formation_check_of(&final_positions, resolved.algorithm.leader(&survivors), &resolved.tolerance);
    let spans = spans_of(&followed.trace);
    let metrics = metrics::assemble(
        resolved,
        &FormationOutcome {
            host: "live",
            transport: resolved.transport.to_string(),
            end_reason: followed.end_reason,
            activations: team.iter().map(|r| followed.activations.get(r).copied().unwrap_or(0)).collect(),
            max_time_s: followed.max_time_s,
            first_converged_s: followed.first_converged_s,
            check,
            final_positions: &final_positions,
            removed: &followed.removed,
            neighbour_overlaps: crate::formation::neighbour_overlaps(resolved, &spans),
            wall_ms,
        },
    );
    let metrics = FormationMetrics { camera_latency: followed.camera_latency, ..metrics };
    Ok((metrics, followed.trace, surface))
}

/// The control socket and, if asked for, the live view of a formation run, its picture the
/// robots at their starts; prints the view's URL.
async fn open_surface(options: &SurfaceOptions, resolved: &FormationResolved, quiet: bool) -> anyhow::Result<Surface> {
    let picture = Picture::Formation(FormationPicture::new(resolved.algorithm, &resolved.starts(), resolved.tolerance));
    let surface = Surface::open(&resolved.out, options, picture, "formation floor").await?;
    surface.announce_view(quiet);
    Ok(surface)
}

/// The trace as the run makes it, every line also shown to the control surface's picture.
struct TraceLines {
    lines: Vec<FormationTraceLine>,
    tap: Option<crate::control::Tap>,
}

impl TraceLines {
    fn push(&mut self, line: FormationTraceLine) {
        if let Some(tap) = &self.tap {
            tap.record_formation(&line);
        }
        self.lines.push(line);
    }
}

/// Activation spans from a live trace, timed by the nodes' wall-clock stamps. Each robot's
/// events arrive in the order it emitted them (one channel per sender), so its spans are paired
/// in arrival order; a silent activation starts and ends at one stamp.
fn spans_of(trace: &[FormationTraceLine]) -> Vec<ActivationSpan> {
    let mut open: BTreeMap<u16, usize> = BTreeMap::new();
    let mut spans = Vec::new();
    for line in trace {
        match line {
            FormationTraceLine::ActivationStarted { robot, wall_us, .. } => {
                open.insert(*robot, spans.len());
                let t = wall_us.unwrap_or(0) as f64 / 1e6;
                spans.push(ActivationSpan { robot: Rank(*robot), start_s: t, end_s: None, moved: false });
            }
            FormationTraceLine::ActivationEnded { robot, moved, wall_us, .. } => {
                if let Some(index) = open.remove(robot) {
                    spans[index].end_s = Some(wall_us.unwrap_or(0) as f64 / 1e6);
                    spans[index].moved = *moved;
                }
            }
            // A robot killed mid-activation is active no longer.
            FormationTraceLine::Killed { robot, wall_us, .. } => {
                if let Some(index) = open.remove(robot) {
                    spans[index].end_s = Some(*wall_us as f64 / 1e6);
                }
            }
            _ => {}
        }
    }
    // `overlapping_pairs` wants start order.
    spans.sort_by(|a: &ActivationSpan, b: &ActivationSpan| a.start_s.total_cmp(&b.start_s));
    spans
}

struct Followed {
    end_reason: &'static str,
    activations: BTreeMap<Rank, u64>,
    max_time_s: f64,
    first_converged_s: Option<f64>,
    poses: Vec<(RobotId, Point)>,
    removed: Vec<(RobotId, f64)>,
    trace: Vec<FormationTraceLine>,
    camera_latency: Option<CameraLatency>,
}

/// A camera run's latencies, one sample per Look (`ActivationStarted`) of a robot holding a
/// camera view: from the frame entering the camera's stream to the robot node receiving its
/// configuration, and to the Look. Both stamps are the one host's wall clock (camera, localizer
/// and robots run on one host in a live camera run).
#[derive(Debug, Default)]
struct CameraLatencySamples {
    to_robot_us: Vec<u64>,
    to_look_us: Vec<u64>,
}

impl CameraLatencySamples {
    fn look(&mut self, view: &robot_to_orchestrator::ViewStamp, look_wall_us: u64) {
        if view.frame_wall_us == 0 {
            return;
        }
        self.to_robot_us.push(view.received_wall_us.saturating_sub(view.frame_wall_us));
        self.to_look_us.push(look_wall_us.saturating_sub(view.frame_wall_us));
    }

    fn summary(mut self) -> CameraLatency {
        CameraLatency {
            looks: self.to_look_us.len() as u64,
            render_to_robot_ms: LatencySummary::of(&mut self.to_robot_us),
            render_to_look_ms: LatencySummary::of(&mut self.to_look_us),
        }
    }
}

/// The localizer process of a camera run and its frame stream's prefix.
struct CameraProcess {
    process: Spawned,
    stream: String,
}

/// Writes the camera model and its calibration into the output directory and starts
/// `localizer serve`.
fn start_localizer(
    resolved: &FormationResolved,
    settings: &sim_host::camera::CameraSettings,
    directory: &wire::transport::Directory,
    transport_args: &[String],
    logs: &std::path::Path,
) -> anyhow::Result<CameraProcess> {
    let model = sim_host::camera::camera_model(settings, &resolved.starts(), resolved.seed)?;
    let camera_path = resolved.out.join("camera.json");
    std::fs::write(&camera_path, serde_json::to_string_pretty(&model)?).with_context(|| format!("writing {}", camera_path.display()))?;
    let calibration_path = resolved.out.join("calibration.json");
    let calibration = localizer::Calibration::from_camera(&model).to_json();
    std::fs::write(&calibration_path, calibration).with_context(|| format!("writing {}", calibration_path.display()))?;
    // The fleet's own iceoryx2 prefix, so the stream is as unique as the fleet; TCP fleets have
    // none, and get one made the same way.
    let stream = match directory {
        wire::transport::Directory::Iceoryx2 { fleet, .. } => fleet.clone(),
        _ => {
            let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or_default();
            format!("mrc-{}-{stamp:x}", std::process::id())
        }
    };
    let mut cmd = Command::new(sibling_binary("localizer")?);
    cmd.arg("serve")
        .arg("--calibration")
        .arg(&calibration_path)
        .arg("--stream")
        .arg(&stream)
        .arg("--team")
        .arg(resolved.robots.to_string())
        .args(transport_args);
    let process = spawn(cmd, &logs.join("localizer.log")).context("starting the localizer")?;
    Ok(CameraProcess { process, stream })
}

/// Adds the localizer to `fleet.json`.
fn add_to_fleet_json(out: &std::path::Path, pid: u32) -> anyhow::Result<()> {
    let path = out.join("fleet.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut entries: Vec<serde_json::Value> = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    entries.push(serde_json::json!({ "rank": null, "pid": pid, "role": "localizer" }));
    std::fs::write(&path, serde_json::to_string_pretty(&entries)? + "\n").with_context(|| format!("writing {}", path.display()))
}

/// Waits for a process told to stop; kills it if it does not.
async fn stop_process(process: &mut Spawned) {
    if process.is_reaped() {
        return;
    }
    if tokio::time::timeout(crate::live::STOP_PATIENCE, process.child.wait()).await.is_err() {
        let _ = process.child.start_kill();
        let _ = tokio::time::timeout(crate::live::STOP_PATIENCE, process.child.wait()).await;
    }
    process.mark_reaped();
}

async fn follow(
    fleet: &mut Fleet,
    resolved: &FormationResolved,
    team: &[Rank],
    quiet: bool,
    mut localizer: Option<&mut Spawned>,
    mut surface: Option<&mut Surface>,
) -> anyhow::Result<Followed> {
    // Start-up: every process reports ready.
    fleet.await_ready(team, STARTUP_PATIENCE, &resolved.out.join("logs"), |_, _, _| Ok(())).await?;
    let start = FormationStart {
        algorithm: resolved.algorithm,
        activation_probability: resolved.activation_probability,
        team: team.to_vec(),
        seed: resolved.seed,
        angle_tolerance_rad: resolved.node_angle_tolerance_rad,
        heartbeat_ms: HEARTBEAT_MS,
        failure_timeout_ms: FAILURE_TIMEOUT_MS,
        camera_max_age_ms: resolved.camera.as_ref().map(|c| camera_max_age_wall_ms(c.max_age_s, resolved.speedup)),
    };
    let begin = Message::OrchestratorToRobot(orchestrator_to_robot::Message::StartFormation(Box::new(start)));
    // The clock and the robots first, so they are up when the first CSC comes.
    if fleet.planner.is_some() {
        fleet.send(Endpoint::Planner, begin.clone());
    }
    for rank in team {
        fleet.send(Endpoint::Robot(*rank), begin.clone());
    }
    fleet.send(Endpoint::World, Message::OrchestratorToWorld(orchestrator_to_world::Message::StartFormation));
    let mut removals = resolved.removal_schedule();
    let mut alive: BTreeSet<Rank> = team.iter().copied().collect();
    let mut killed: BTreeSet<Rank> = BTreeSet::new();
    let mut activations: BTreeMap<Rank, u64> = BTreeMap::new();
    // Robots whose activation has started and not yet ended, as far as their events have come.
    let mut open: BTreeSet<Rank> = BTreeSet::new();
    let mut trace = TraceLines { lines: Vec::new(), tap: surface.as_ref().map(|s| s.tap()) };
    // Kills asked for through the control socket, answered once applied.
    let mut control_kills = Vec::new();
    let mut poses: Vec<(RobotId, Point)> = resolved.starts();
    let mut world_s = 0.0f64;
    let mut first_converged_s = None;
    let mut removed: Vec<(RobotId, f64)> = Vec::new();
    let mut latency = CameraLatencySamples::default();
    // Node events carry wall stamps; their `t_s` is the world time they correspond to, at the
    // world's pace (the world's clock starts a moment later, with its StartFormation).
    let mission_start_us = fleet_process::wall_us();
    let world_of = |wall_us: u64| wall_us.saturating_sub(mission_start_us) as f64 / 1e6 * resolved.speedup;
    let run_deadline = tokio::time::Instant::now() + Duration::from_secs(resolved.timeout_s);
    let mut terminate =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("installing the SIGTERM handler")?;
    let mut progress = tokio::time::interval(Duration::from_secs(1));
    progress.tick().await;
    let mut reap = tokio::time::interval(crate::live::REAP_EVERY);
    reap.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let end_reason = loop {
        let total: u64 = activations.values().sum();
        if total >= resolved.max_activations {
            break "max_activations";
        }
        if world_s > resolved.max_time_s {
            break "timeout";
        }
        let mut kill_now: Vec<Rank> = Vec::new();
        tokio::select! {
            received = fleet.mailbox.recv_envelope() => {
                let Some(envelope) = received else { bail!("the orchestrator's inbox closed") };
                match envelope.message {
                    Message::RobotToOrchestrator(robot_to_orchestrator::Message::Formation { robot: Some(robot), event, wall_us, view }) => {
                        let t_s = world_of(wall_us);
                        match event {
                            FormationEvent::ActivationStarted => {
                                if let Some(view) = view {
                                    latency.look(&view, wall_us);
                                }
                                open.insert(robot);
                                *activations.entry(robot).or_default() += 1;
                                trace.push(FormationTraceLine::ActivationStarted { t_s, robot: robot.0, wall_us: Some(wall_us) });
                            }
                            FormationEvent::ActivationEnded { moved } => {
                                open.remove(&robot);
                                trace.push(FormationTraceLine::ActivationEnded { t_s, robot: robot.0, moved, wall_us: Some(wall_us) });
                            }
                            _ => {}
                        }
                    }
                    Message::RobotToOrchestrator(robot_to_orchestrator::Message::Formation { robot: None, .. }) => {}
                    Message::RobotToOrchestrator(robot_to_orchestrator::Message::FormationPeerDead { robot, peer, wall_us }) => {
                        let t_s = world_of(wall_us);
                        trace.push(FormationTraceLine::PeerDead { t_s, robot: robot.map(|r| r.0), peer: peer.0, wall_us });
                    }
                    Message::WorldToOrchestrator(world_to_orchestrator::Message::Poses { time_s, at_rest, robots }) => {
                        world_s = world_s.max(time_s);
                        let changed = robots.iter().map(|(id, [x, y])| (*id, Point::new(*x, *y))).collect::<Vec<_>>();
                        let on_floor: BTreeSet<Rank> = changed.iter().map(|(id, _)| *id).collect();
                        if changed != poses {
                            trace.push(FormationTraceLine::Positions { t_s: time_s, robots: changed.iter().map(|(id, p)| (id.0, p.x, p.y)).collect() });
                        }
                        poses = changed;
                        // Convergence counts only once the world's floor holds exactly the live robots.
                        if at_rest && on_floor == alive {
                            let leader = resolved.algorithm.leader(&alive.iter().copied().collect::<Vec<_>>());
                            let converged = formation_check_of(&poses, leader, &resolved.tolerance).is_some_and(|c| c.converged);
                            if converged {
                                first_converged_s.get_or_insert(time_s);
                                let due: Vec<Rank> = removals.iter().filter(|r| r.when == RemovalTime::AfterConvergence).map(|r| r.robot).collect();
                                removals.retain(|r| r.when != RemovalTime::AfterConvergence);
                                if due.is_empty() && removals.is_empty() {
                                    world_s = time_s;
                                    break "converged";
                                }
                                kill_now.extend(due);
                            }
                        }
                        let due: Vec<Rank> = removals.iter().filter(|r| matches!(r.when, RemovalTime::AtSecond(s) if s <= time_s)).map(|r| r.robot).collect();
                        removals.retain(|r| !matches!(r.when, RemovalTime::AtSecond(s) if s <= time_s));
                        kill_now.extend(due);
                    }
                    Message::WorldToOrchestrator(world_to_orchestrator::Message::Removed { rank, time_s }) => {
                        let wall_us = Some(fleet_process::wall_us());
                        trace.push(FormationTraceLine::Removed { t_s: time_s, robot: rank.0, wall_us });
                        removed.push((rank, time_s));
                        if !quiet {
                            println!("the world removed robot {rank}'s body at {time_s:.1} world s");
                        }
                    }
                    Message::RobotToOrchestrator(robot_to_orchestrator::Message::Ready { .. }) => {}
                    other => tracing::debug!(?other, "unexpected message"),
                }
            }
            _ = progress.tick() => {
                if !quiet {
                    let total: u64 = activations.values().sum();
                    println!("world {world_s:.1} s | activations {total} | robots alive {}", alive.len());
                }
            }
            _ = reap.tick() => {
                for rank in fleet.crashed_robots(&killed) {
                    tracing::warn!(%rank, "a robot process exited on its own");
                    alive.remove(&rank);
                }
                if let Some(process) = localizer.as_deref_mut() {
                    if let Ok(Some(status)) = process.child.try_wait() {
                        process.mark_reaped();
                        tracing::warn!(%status, "the localizer process ended: the robots' configuration goes stale");
                        if !quiet {
                            println!("the localizer ({}) is gone at {world_s:.1} world s: localizer_lost", process.pid);
                        }
                        break "localizer_lost";
                    }
                }
            }
            command = crate::control::next_command(&mut surface) => {
                if crate::control::answer_formation(command, fleet, &alive, &mut kill_now, &mut control_kills) == crate::control::Act::Stop {
                    break "stopped";
                }
            }
            _ = tokio::time::sleep_until(run_deadline) => break "timeout",
            _ = tokio::signal::ctrl_c() => break "interrupted",
            _ = terminate.recv() => break "interrupted",
        }
        for rank in kill_now {
            if alive.len() <= 2 || !alive.remove(&rank) {
                continue;
            }
            killed.insert(rank);
            let pid = fleet.kill(rank).await;
            let wall_us = fleet_process::wall_us();
            trace.push(FormationTraceLine::Killed { t_s: world_s, robot: rank.0, wall_us });
            if !quiet {
                println!("killed robot {rank} ({pid}) at {world_s:.1} world s");
            }
        }
        crate::control::settle_formation_kills(&mut control_kills, &killed, world_s);
    };
    // The ends of activations under way at the end are still on their way (a robot's last
    // arrival and the world's poses travel on different channels): wait briefly for them, so the
    // trace pairs every start. Activations that start now are past the end and not counted.
    let grace = tokio::time::Instant::now() + Duration::from_millis(500);
    while !open.is_empty() {
        tokio::select! {
            received = fleet.mailbox.recv_envelope() => match received {
                Some(envelope) => {
                    if let Message::RobotToOrchestrator(robot_to_orchestrator::Message::Formation {
                        robot: Some(robot),
                        event: FormationEvent::ActivationEnded { moved },
                        wall_us,
                        ..
                    }) = envelope.message
                    {
                        if open.remove(&robot) {
                            let t_s = world_of(wall_us);
                            trace.push(FormationTraceLine::ActivationEnded { t_s, robot: robot.0, moved, wall_us: Some(wall_us) });
                        }
                    }
                }
                None => break,
            },
            _ = tokio::time::sleep_until(grace) => break,
        }
    }
    Ok(Followed {
        end_reason,
        activations,
        max_time_s: world_s,
        first_converged_s,
        poses,
        // The world's removals, or the kills if the world never got to remove them.
        removed,
        trace: trace.lines,
        camera_latency: resolved.camera.as_ref().map(|_| latency.summary()),
    })
}
