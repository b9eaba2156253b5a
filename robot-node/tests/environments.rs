//! The live environment of the host runtime, in one process, against the simulated host.
//!
//! `sim-host/tests/environments.rs` compares the simulated host with a first-in first-out
//! environment built from the same `coord::host` components. This test does the same for the
//! live environment's own code rather than processes: this crate's host loop
//! ([`robot_node::serve`]: tokio, real timers, the driver's wake-ups) for every robot, the
//! world-server's loop (`world_server::server::serve`) for the world, each on its own iceoryx2
//! mailbox (a fleet name unique to the test), and a stand-in for the orchestrator that starts the
//! robots, records their events and stops everyone when the world reports coverage complete.
//! FAST serialises its decisions through the token, so the order of the token's acceptances and
//! of the targets chosen must be the simulated host's, and so must the moves and the completion
//! iteration (the world's truth at completion, as a live run reports it).
//! `tests/tests/fleet.rs` makes the same comparison through real processes.

#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

#[path = "../../sim-host/tests/common/mod.rs"]
mod common;

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use common::{decision, Decision};
use coord::coverage::node::{Algorithm, NodeEvent, Peer};
use coord::coverage::Rank;
use coord::grid::Cell;
use sim_host::{simulate, EndReason, SimulationSetup};
use wire::messages::orchestrator_to_robot::{self, Start};
use wire::messages::orchestrator_to_world;
use wire::messages::world_to_orchestrator::{self, TruthReport};
use wire::messages::{robot_to_orchestrator, Message};
use wire::transport::iceoryx2::Iceoryx2Sizing;
use wire::transport::{Directory, Mailbox};
use wire::Endpoint;
use world::{Terrain, World};

/// The longest any stage of a run may take before the test fails (a bound, not a measurement).
const STAGE_LIMIT: Duration = Duration::from_secs(60);

fn fleet_name() -> String {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    format!("robot-node-env-{}-{}", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed))
}

/// `decisions` (each robot's in its own order, the robots' interleaved as their events reached
/// the orchestrator) in the token's order: each acceptance, by its sequence number, with the
/// targets its holder chose before its next acceptance. Events of different robots reach the
/// orchestrator from different senders, so their arrival order is not the order of decisions;
/// the token's sequence number is.
fn in_token_order(decisions: Vec<Decision>) -> Vec<Decision> {
    let mut sections: Vec<(u64, Vec<Decision>)> = Vec::new();
    let mut open_section: std::collections::BTreeMap<Rank, usize> = Default::default();
    for decision in decisions {
        match decision {
            Decision::Accepted { rank, seq, .. } => {
                open_section.insert(rank, sections.len());
                sections.push((seq, vec![decision]));
            }
            Decision::Target { rank, .. } => {
                let section = *open_section.get(&rank).expect("a target chosen before any acceptance");
                sections[section].1.push(decision);
            }
        }
    }
    sections.sort_by_key(|(seq, _)| *seq);
    sections.into_iter().flat_map(|(_, decisions)| decisions).collect()
}

/// What the stand-in orchestrator saw: the decisions in the token's order, and the world's truth
/// when coverage completed.
struct LiveRun {
    decisions: Vec<Decision>,
    truth: TruthReport,
}

async fn next(mailbox: &mut Mailbox) -> wire::frame::Envelope {
    match tokio::time::timeout(STAGE_LIMIT, mailbox.recv_envelope()).await {
        Ok(Some(envelope)) => envelope,
        Ok(None) => panic!("the orchestrator's inbox closed"),
        Err(_) => panic!("no message for the orchestrator within {STAGE_LIMIT:?}"),
    }
}

/// Runs `setup`'s FAST mission on the live environment's code and returns what it decided.
async fn live(setup: &SimulationSetup) -> LiveRun {
    let team: Vec<Rank> = (0..setup.starts.len() as u16).map(Rank).collect();
    let directory = Directory::Iceoryx2 { fleet: fleet_name(), sizing: Iceoryx2Sizing::for_fleet(team.len() + 2, 64 * 1024) };
    let mut orchestrator = Mailbox::open(Endpoint::Orchestrator, &directory).await.unwrap();
    let mut nodes = tokio::task::JoinSet::new();
    let world = World::new(setup.terrain.clone(), &setup.starts).unwrap();
    let world_mailbox = Mailbox::open(Endpoint::World, &directory).await.unwrap();
    nodes.spawn(world_server::server::serve(world, world_mailbox, Duration::from_millis(setup.move_ms)));
    for rank in &team {
        let mailbox = Mailbox::open(Endpoint::Robot(*rank), &directory).await.unwrap();
        nodes.spawn(robot_node::serve(mailbox, Peer::Robot(*rank)));
    }

    // Every node reports `Ready` once its inbox is open (robots repeat it until they start).
    let mut waiting: BTreeSet<Endpoint> = team.iter().map(|r| Endpoint::Robot(*r)).chain([Endpoint::World]).collect();
    while !waiting.is_empty() {
        let envelope = next(&mut orchestrator).await;
        match envelope.message {
            Message::RobotToOrchestrator(robot_to_orchestrator::Message::Ready { node, .. }) => {
                waiting.remove(&Endpoint::from(node));
            }
            Message::WorldToOrchestrator(world_to_orchestrator::Message::Ready { .. }) => {
                waiting.remove(&Endpoint::World);
            }
            _ => {}
        }
    }
    let start = Start {
        algorithm: setup.algorithm,
        params: setup.params.clone(),
        seed: setup.seed,
        team: team.clone(),
        size: setup.terrain.size(),
        preferred_direction: setup.preferred_direction,
        timing: setup.timing,
        token_trap: None,
        join: None,
        token_hold_ms: setup.token_hold_ms,
    };
    for rank in &team {
        let message = Message::OrchestratorToRobot(orchestrator_to_robot::Message::Start(Box::new(start.clone())));
        orchestrator.send(Endpoint::Robot(*rank), &message).unwrap();
    }

    let mut decisions = Vec::new();
    let truth = loop {
        let envelope = next(&mut orchestrator).await;
        match envelope.message {
            Message::RobotToOrchestrator(robot_to_orchestrator::Message::Event {
                node: Peer::Robot(rank),
                event: NodeEvent::Fast(event),
                ..
            }) => decisions.extend(decision(rank, &event)),
            Message::WorldToOrchestrator(world_to_orchestrator::Message::CoverageComplete(truth)) => break truth,
            Message::WorldToOrchestrator(world_to_orchestrator::Message::Refused { rank, reason }) => {
                panic!("the world refused robot {rank}'s command: {reason}")
            }
            _ => {}
        }
    };
    for rank in &team {
        orchestrator.send(Endpoint::Robot(*rank), &Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop)).unwrap();
    }
    orchestrator.send(Endpoint::World, &Message::OrchestratorToWorld(orchestrator_to_world::Message::Stop)).unwrap();
    let stopped = tokio::time::timeout(STAGE_LIMIT, async {
        while let Some(ended) = nodes.join_next().await {
            ended.expect("a node task panicked").expect("a node ended with an error");
        }
    })
    .await;
    assert!(stopped.is_ok(), "the nodes did not stop within {STAGE_LIMIT:?}");
    LiveRun { decisions: in_token_order(decisions), truth }
}

fn case(terrain: Terrain, robots: usize) -> SimulationSetup {
    let starts: Vec<Cell> = common::starts(&terrain, robots);
    SimulationSetup::for_algorithm(Algorithm::Fast, terrain, starts)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_live_environment_decides_as_the_simulated_host() {
    for (terrain, robots) in [(common::open_10x10(), 3), (common::room_32(), 4), (common::office(), 6)] {
        let setup = case(terrain, robots);
        let name = setup.terrain.name().to_owned();
        let outcome = simulate(&setup).unwrap();
        assert_eq!(outcome.end, EndReason::Completed, "{name}: the simulated run");
        let simulated = common::simulated_decisions(&outcome);
        let live = live(&setup).await;
        assert!(simulated.len() > 10, "{name}: the run decided something");
        // The live run's events after completion are not read; the simulated run may have a
        // decision or two in flight at completion.
        let common_len = live.decisions.len().min(simulated.len());
        assert_eq!(live.decisions[..common_len], simulated[..common_len], "{name}: the decisions differ");
        assert!(simulated.len() - common_len <= robots * 2 && live.decisions.len() - common_len <= robots * 2, "{name}");
        assert_eq!(live.truth.total_moves, outcome.truth.total_moves, "{name}: moves differ");
        assert_eq!(live.truth.completed_at_round, outcome.truth.completed_at_round, "{name}: completion iteration differs");
    }
}
