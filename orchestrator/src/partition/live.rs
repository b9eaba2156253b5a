//! `orchestrator run --mission partition`: steps 1-4 of thesis 6.6 by a live fleet, one
//! world-server serving the partition world (`world_server::partition_server`) and one
//! robot-node per robot running `coord::partition::robot::PartitionRobot`, over iceoryx2 or TCP
//! (launched as the other missions' fleets are, [`crate::live::fleet_transport`]: with the
//! fleet secret when one is given, and refused beyond this host without one);
//! then steps 5-11 here, on the merged map the robots' territories make up.
//!
//! The orchestrator writes the world's setup (`partition-world.json`: the partitioned
//! component and the start cells the seed drew), starts the processes, waits for them to be
//! ready and their routes open, sends `StartPartition` to the robots and then to the world, and
//! follows their trace events into `trace.jsonl` until every robot alive has reported its final
//! territory.
//!
//! Kills (`--kill R@dispersion|walls|auction`, the moments of
//! `coord::partition::kh::DeathStage`): a robot killed at `dispersion` is killed once the
//! robots have their start and before the world's, so it never moves and is no generator; one
//! killed at `walls` or `auction` has its driver's milestone trap armed (`PartitionStart::death`)
//! and is killed when its event for that milestone arrives, having done nothing after it. Each
//! kill is a SIGKILL, a reap, and `Killed` to the world and `PeerDown` to every other robot
//! (`Fleet::kill`); the survivors' death rule does the rest. A robot process that exits
//! otherwise fails the run (the death rule is defined at those moments, not at any instant), as
//! does the wall-clock limit (`timeout_s`).
//!
//! `orchestrator run` gives the fleet part the control surface of the other missions
//! ([`crate::control`]: `status`, and `stop`, which fails the run like SIGTERM; no kill, for the
//! reason above, and no pause) and with `--view` the live view of the robots' events
//! ([`crate::view::partition`]); once the robots have finished, the surface is handed on with the
//! fleet gone: the view goes on to show steps 5-11 and the final parts, and the socket answers
//! `status`, and `stop`, which ends the run after the step under way ([`super::execute`]).

use std::collections::BTreeMap;
use std::io::Write;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use coord::coverage::Rank;
use coord::host::Family;
use coord::partition::kh::DeathStage;
use coord::partition::pipeline::{Method, Pipeline, RobotStages};
use coord::partition::robot::{death_milestone, CellRuns, PartitionEvent, PartitionFamily, RobotReports};
use serde::Serialize;
use tokio::process::Command;
use wire::messages::orchestrator_to_robot::{self, PartitionStart};
use wire::messages::{orchestrator_to_world, robot_to_orchestrator, Message};
use wire::transport::Mailbox;
use wire::Endpoint;
use world_server::partition_server::WorldSetup;

use super::config::PartitionResolved;
use crate::control::{Surface, SurfaceOptions};
use crate::live::{fleet_transport, sibling_binary, spawn, Fleet, STARTUP_PATIENCE};
use crate::view::partition::PartitionPicture;
use crate::view::picture::Picture;

/// One line of a live partition run's `trace.jsonl`.
#[derive(Debug, Serialize)]
struct TraceLine<'a> {
    /// Milliseconds since the robots were started, by their stamps.
    t_ms: f64,
    robot: u16,
    event: &'a PartitionEvent,
}

/// Refuses what a live partition run cannot do, before anything is started or written: DARP
/// (no robot behaviour) and kills that do not parse.
pub fn refuse_unsupported(resolved: &PartitionResolved) -> anyhow::Result<()> {
    if resolved.algorithm == Method::Darp {
        bail!("darp has no robot behaviour to run live (it is computed centrally); use `orchestrator simulate --mission partition --algorithm darp`");
    }
    kill_moments(resolved)?;
    Ok(())
}

/// Each rank's kill moment (the earlier one if a rank is named twice).
fn kill_moments(resolved: &PartitionResolved) -> anyhow::Result<Vec<Option<DeathStage>>> {
    let mut moments = vec![None; usize::from(resolved.robots)];
    for kill in &resolved.kills {
        let death = super::config::parse_kill(kill)?;
        let Some(slot) = moments.get_mut(death.robot) else { bail!("--kill {kill:?} names no robot of the team") };
        *slot = Some(slot.map_or(death.stage, |s: DeathStage| s.min(death.stage)));
    }
    Ok(moments)
}

/// What the fleet part hands on: the robots' stages, its wall time in milliseconds, and the
/// surface it opened, still serving, for the central steps to be shown on, with the flag its
/// `stop` raises from now on ([`Surface::answer_central`]: no fleet is left to steer).
pub type FleetPart = (RobotStages, f64, Option<(Surface, Arc<AtomicBool>)>);

/// Runs steps 1-4 on a live fleet for `pipeline` (which has run no stage yet) and returns what
/// the robots came to, and the wall time it took in milliseconds. With `surface`, the fleet part
/// has the control socket (`status`, `stop`; no kill or pause) and, if asked for, the live view
/// of its robots' events ([`crate::view::partition`]); when the robots have finished, the
/// surface is returned, answering `status` and `stop` on its own, so that the view goes on to
/// show steps 5-11, and on a failure it is closed here.
pub async fn run_robot_stages(
    resolved: &PartitionResolved,
    pipeline: &Pipeline,
    quiet: bool,
    surface: Option<&SurfaceOptions>,
) -> anyhow::Result<FleetPart> {
    refuse_unsupported(resolved)?;
    let out = &resolved.out;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let floor = pipeline.floor();
    let robots = usize::from(resolved.robots);
    let free: Vec<usize> = (0..floor.len()).filter(|&c| floor.is_free(c)).collect();
    let free = CellRuns::from_sorted(&free);
    let setup = WorldSetup {
        height: floor.height(),
        width: floor.width(),
        cell_m: floor.cell_m(),
        starts: pipeline.start_cells().to_vec(),
        dispersion: (resolved.algorithm == Method::Mbcp).then(|| resolved.dispersion.clone()),
        free,
    };
    // The largest message is a territory or a portion as runs of cells: at most the free runs,
    // each cut by every robot's cell boundary once per row.
    let max_message_bytes = ((setup.free.0.len() + floor.height() * robots) * 8 + 4096).clamp(64 * 1024, wire::frame::MAX_FRAME_BYTES);
    let setup_path = out.join("partition-world.json");
    std::fs::write(&setup_path, serde_json::to_string(&setup).context("serialising the world's setup")?)
        .with_context(|| format!("writing {}", setup_path.display()))?;

    let world_bin = sibling_binary("world-server")?;
    let robot_bin = sibling_binary("robot-node")?;
    let team: Vec<Rank> = (0..resolved.robots).map(Rank).collect();
    let mut endpoints = vec![Endpoint::World, Endpoint::Orchestrator];
    endpoints.extend(team.iter().map(|r| Endpoint::Robot(*r)));
    let (directory, transport_args) = fleet_transport(
        resolved.transport,
        &resolved.bind,
        &endpoints,
        &BTreeMap::new(),
        robots + 2,
        max_message_bytes,
        resolved.fleet_key_file.as_deref(),
    )?;
    let mailbox = Mailbox::open(Endpoint::Orchestrator, &directory).await.context("opening the orchestrator's inbox")?;
    let mut world_cmd = Command::new(&world_bin);
    world_cmd.arg("--partition").arg(&setup_path).arg("--speedup").arg(resolved.speedup.to_string()).args(&transport_args);
    let world = spawn(world_cmd, &logs.join("world-server.log")).context("starting world-server")?;
    let mut fleet = Fleet::new(mailbox, world, resolved.transport, "none");
    for rank in &team {
        fleet.start_robot(&robot_bin, *rank, &transport_args, &logs).await?;
    }
    fleet.write_fleet_json(out)?;
    if !quiet {
        println!("fleet up: world-server pid {}; robot-node pids {}", fleet.world.pid, fleet.robot_pids_text());
    }
    let mut surface = match surface {
        Some(options) => {
            let picture = PartitionPicture::new(
                resolved.algorithm.name().to_owned(),
                floor.height(),
                floor.width(),
                |i| floor.is_free(i),
                resolved.robots,
                floor.cell_m(),
            );
            match Surface::open(out, options, Picture::Partition(picture), &resolved.map).await {
                Ok(surface) => {
                    surface.announce_view(quiet);
                    Some(surface)
                }
                Err(error) => {
                    fleet.shutdown().await;
                    return Err(error);
                }
            }
        }
        None => None,
    };
    let started = Instant::now();
    let result = follow(&mut fleet, resolved, &team, pipeline, &logs, quiet, surface.as_mut()).await;
    fleet.shutdown().await;
    let stages = match result {
        Ok(stages) => stages,
        Err(error) => {
            if let Some(surface) = surface.as_mut() {
                surface.finish("the fleet failed").await;
            }
            return Err(error);
        }
    };
    let surface = surface.map(|mut surface| {
        let stop = Arc::new(AtomicBool::new(false));
        surface.answer_central(Arc::clone(&stop));
        (surface, stop)
    });
    Ok((stages, started.elapsed().as_secs_f64() * 1e3, surface))
}

async fn follow(
    fleet: &mut Fleet,
    resolved: &PartitionResolved,
    team: &[Rank],
    pipeline: &Pipeline,
    logs: &std::path::Path,
    quiet: bool,
    mut surface: Option<&mut Surface>,
) -> anyhow::Result<RobotStages> {
    let tap = surface.as_ref().map(|s| s.tap());
    let floor = pipeline.floor();
    let moments = kill_moments(resolved)?;
    fleet.await_ready(team, STARTUP_PATIENCE, logs, |_, _, _| Ok(())).await?;
    for rank in team {
        let start = PartitionStart {
            team: resolved.robots,
            height: floor.height() as u32,
            width: floor.width() as u32,
            dispersion: resolved.dispersion.clone(),
            death: moments[usize::from(rank.0)].filter(|&m| m != DeathStage::BeforeVoronoi),
        };
        fleet.send(Endpoint::Robot(*rank), Message::OrchestratorToRobot(orchestrator_to_robot::Message::StartPartition(Box::new(start))));
    }
    let robots = team.len();
    let mut reports = RobotReports::new(robots);
    let mut killed = std::collections::BTreeSet::new();
    // Deaths before the team moves: after the robots' start (so the `PeerDown` that follows it
    // on the same route reaches a started robot) and before the world's (so the world begins
    // without the body).
    for rank in team.iter().copied().filter(|r| moments[usize::from(r.0)] == Some(DeathStage::BeforeVoronoi)) {
        let how = fleet.kill(rank).await;
        killed.insert(rank);
        reports.record_death(usize::from(rank.0));
        if let Some(tap) = &tap {
            tap.record_partition(0, rank.0, None);
        }
        if !quiet {
            println!("killed robot {rank} ({how}) at dispersion");
        }
    }
    fleet.send(Endpoint::World, Message::OrchestratorToWorld(orchestrator_to_world::Message::StartPartition));
    let trace_path = resolved.out.join("trace.jsonl");
    let mut trace =
        std::io::BufWriter::new(std::fs::File::create(&trace_path).with_context(|| format!("creating {}", trace_path.display()))?);
    let mission_start_us = fleet_process::wall_us();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(resolved.timeout_s);
    let mut terminate =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("installing the SIGTERM handler")?;
    let mut reap = tokio::time::interval(crate::live::REAP_EVERY);
    reap.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    while !reports.unfinished().is_empty() {
        tokio::select! {
            received = fleet.mailbox.recv_envelope() => {
                let Some(envelope) = received else { bail!("the orchestrator's inbox closed") };
                let Message::RobotToOrchestrator(robot_to_orchestrator::Message::Partition { robot, event, wall_us }) = envelope.message else {
                    continue;
                };
                let slot = usize::from(robot.0);
                if slot >= robots {
                    continue;
                }
                let line = TraceLine { t_ms: wall_us.saturating_sub(mission_start_us) as f64 / 1e3, robot: robot.0, event: &event };
                if serde_json::to_writer(&mut trace, &line).is_ok() {
                    let _ = trace.write_all(b"\n");
                }
                if let Some(tap) = &tap {
                    tap.record_partition(line.t_ms as u64, robot.0, Some(&event));
                }
                reports.record(slot, &event);
                let moment = moments[slot];
                let due = moment.and_then(death_milestone).is_some_and(|m| PartitionFamily::milestone(&event) == Some(m));
                if due && killed.insert(robot) {
                    let how = fleet.kill(robot).await;
                    reports.record_death(slot);
                    if let Some(tap) = &tap {
                        tap.record_partition(line.t_ms as u64, robot.0, None);
                    }
                    if !quiet {
                        println!("killed robot {robot} ({how}) at {}", if moment == Some(DeathStage::InAuction) { "auction" } else { "walls" });
                    }
                }
            }
            _ = reap.tick() => {
                let gone = fleet.crashed_robots(&killed);
                if !gone.is_empty() {
                    bail!("robot-node {} exited during the run, not at a kill's moment (the death rule is defined at dispersion, walls and auction only); see {}", gone.iter().map(|r| r.to_string()).collect::<Vec<_>>().join(", "), logs.display());
                }
                if fleet.exited_early().is_some_and(|which| which == "world-server") {
                    bail!("world-server exited during the run; see {}", logs.display());
                }
            }
            _ = tokio::time::sleep_until(deadline) => {
                let waiting: Vec<String> = reports.unfinished().iter().map(|r| r.to_string()).collect();
                bail!("the robots did not finish within timeout_s = {} s (waiting for ranks {})", resolved.timeout_s, waiting.join(", "));
            }
            command = crate::control::next_command(&mut surface) => {
                let alive: std::collections::BTreeSet<Rank> = team.iter().copied().filter(|r| !killed.contains(r)).collect();
                if crate::control::answer_partition(command, fleet, &alive) == crate::control::Act::Stop {
                    bail!("stopped through the control socket (`orchestrator stop`) before the robots finished");
                }
            }
            _ = terminate.recv() => bail!("SIGTERM: the run was stopped"),
        }
    }
    trace.flush().with_context(|| format!("writing {}", trace_path.display()))?;
    let overlaps = reports.overlaps(floor.len());
    if overlaps > 0 {
        bail!("the robots finished with {overlaps} cells claimed twice");
    }
    reports.stages(floor.len(), pipeline.start_cells()).context("a robot finished without reporting where it came to rest")
}
