//! One setup, two environments of the host runtime (`coord::host`): the simulated host's event
//! queue in virtual time, and a second environment written here from the same components, with
//! a different delivery discipline (first in, first out, no latency, bodies that finish a step
//! at their turn in the queue, a clock that never moves). Both drive every node through
//! `coord::host::Driver`; FAST serialises its decisions through the token, so the order of the
//! token's acceptances and of the targets chosen must be the same in both, and so must the
//! moves and the completion iteration. The live fleet is a third such environment (tokio, a
//! mailbox, real timers); `tests/tests/fleet.rs` and `scripts/live-equals-simulated.sh` compare
//! it with the simulated host through real processes.

#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

mod common;

use common::{decision, Decision};

use std::collections::VecDeque;

use coord::coverage::fast::{FastTiming, PreferredDirection};
use coord::coverage::node::{robot_node, Algorithm, AlgorithmParams, CoverageNode, NodeEvent, Peer, RobotSetup, WORLD_COUNTS_ROUND};
use coord::coverage::{BodyCommand, Rank};
use coord::grid::Cell;
use coord::host::{CoverageFamily, Driver, Effect, Input};
use coord::time::Millis;
use sim_host::{simulate, EndReason, SimulationSetup};
use world::{Terrain, World};

enum Pending {
    Deliver { to: Rank, from: Peer, message: coord::coverage::node::CoverageMessage },
    BodyDone(Rank),
}

/// The first-in first-out environment: returns the decisions, total moves and completion round.
fn first_in_first_out(terrain: &Terrain, starts: &[Cell]) -> (Vec<Decision>, u64, Option<u64>) {
    let team: Vec<Rank> = (0..starts.len() as u16).map(Rank).collect();
    let mut world = World::new(terrain.clone(), starts).unwrap();
    let mut drivers: Vec<Driver<CoverageFamily, Box<dyn CoverageNode>>> = team
        .iter()
        .map(|rank| {
            Driver::new(robot_node(
                Algorithm::Fast,
                &RobotSetup {
                    rank: *rank,
                    team: team.clone(),
                    size: terrain.size(),
                    preferred_direction: PreferredDirection::North,
                    fast_timing: FastTiming { token_timeout_ms: 1500, beacon_timeout_ms: 500 },
                    seed: 1,
                    params: AlgorithmParams::default(),
                    token_hold_ms: 0,
                    join: None,
                },
            ))
        })
        .collect();
    let now = Millis(0);
    let mut queue: VecDeque<Pending> = VecDeque::new();
    let mut decisions = Vec::new();
    let carry_out = |rank: Rank,
                     driver: &mut Driver<CoverageFamily, Box<dyn CoverageNode>>,
                     world: &mut World,
                     queue: &mut VecDeque<Pending>,
                     decisions: &mut Vec<Decision>| {
        while let Some(effect) = driver.poll_effect() {
            match effect {
                Effect::Send { to: Peer::Robot(to), message } => queue.push_back(Pending::Deliver { to, from: Peer::Robot(rank), message }),
                Effect::Send { to: Peer::Central, .. } => panic!("FAST has no central node"),
                Effect::Command(BodyCommand::Sense) => queue.push_back(Pending::BodyDone(rank)),
                Effect::Command(BodyCommand::MoveTo { cell, round }) => {
                    assert_ne!(round, WORLD_COUNTS_ROUND, "FAST tags its moves with its rounds");
                    world.begin_step(rank, cell, round).unwrap();
                    queue.push_back(Pending::BodyDone(rank));
                }
                Effect::Event(NodeEvent::Fast(event)) => decisions.extend(decision(rank, &event)),
                Effect::Event(NodeEvent::Coverage(_)) => {}
                Effect::Trapped => panic!("no token trap is armed"),
            }
        }
    };
    for rank in &team {
        let driver = &mut drivers[usize::from(rank.0)];
        driver.handle(now, Input::Start(()));
        carry_out(*rank, driver, &mut world, &mut queue, &mut decisions);
    }
    let mut steps = 0u64;
    while let Some(pending) = queue.pop_front() {
        if world.ground_truth().is_complete() {
            break;
        }
        steps += 1;
        assert!(steps < 10_000_000, "the first-in first-out run did not finish");
        let rank = match pending {
            Pending::Deliver { to, from, message } => {
                drivers[usize::from(to.0)].handle(now, Input::Message { from, message });
                to
            }
            Pending::BodyDone(rank) => {
                let reading = if world.bodies()[&rank].stepping_to.is_some() { world.complete_step(rank) } else { world.sense(rank) };
                drivers[usize::from(rank.0)].handle(now, Input::Observation(reading.unwrap()));
                rank
            }
        };
        carry_out(rank, &mut drivers[usize::from(rank.0)], &mut world, &mut queue, &mut decisions);
    }
    let truth = world.ground_truth();
    assert!(truth.is_complete(), "the first-in first-out run stopped before coverage was complete");
    (decisions, truth.total_moves, truth.completed_at_round)
}

#[test]
fn the_simulated_host_and_a_first_in_first_out_host_decide_the_same() {
    for (terrain, robots) in [(common::open_10x10(), 3), (common::room_32(), 4), (common::office(), 6)] {
        let starts = common::starts(&terrain, robots);
        let outcome = simulate(&SimulationSetup::for_algorithm(Algorithm::Fast, terrain.clone(), starts.clone())).unwrap();
        assert_eq!(outcome.end, EndReason::Completed);
        let simulated = common::simulated_decisions(&outcome);
        let (fifo, moves, completed) = first_in_first_out(&terrain, &starts);
        assert!(simulated.len() > 10, "{}: the run decided something", terrain.name());
        // The first-in first-out run stops the moment coverage completes; the simulated one may
        // have a decision or two in flight then.
        let common_len = fifo.len().min(simulated.len());
        assert_eq!(fifo[..common_len], simulated[..common_len], "{}: the decisions differ", terrain.name());
        assert!(simulated.len() - common_len <= robots * 2 && fifo.len() - common_len <= robots * 2);
        assert_eq!(moves, outcome.truth.total_moves, "{}: moves differ", terrain.name());
        assert_eq!(completed, outcome.truth.completed_at_round, "{}: completion iteration differs", terrain.name());
    }
}
