//! The partition mission's robots (thesis 6.6, steps 1-4) on the virtual environment: one
//! [`PartitionRobot`] per robot, each driven through [`coord::host::Driver`] as robot-node drives
//! it live, and the [`PartitionWorld`] the world-server serves, called in-process.
//!
//! Delivery keeps what the transports promise and nothing more: messages from one sender to one
//! receiver arrive in order; between channels the order is first-sent-first-delivered, or, with
//! a delivery seed, drawn at random, which is how the tests show that the robots' result does not
//! depend on timing. World time is not simulated (the world's reply delays only pace a live run
//! and change no decision).
//!
//! Deaths (`deaths`, the rule of `coord::partition::kh::DeathStage`) happen as on a live fleet:
//! a robot killed at `dispersion` leaves before the mission starts; one killed at `walls` or
//! `auction` is stopped by its driver's milestone trap the moment it reports that milestone
//! (`coord::host::Driver::trap_at`), then taken off the floor, and every other robot gets
//! `PeerDown`, as the orchestrator sends it, after whatever the dead robot had sent it (see
//! `coord::partition::robot` on this assumption); what was still on its way to the dead robot is
//! dropped.
//!
//! The simulated pipeline (`coord::partition::pipeline`) computes steps 1-4 with the fleet-wide
//! functions `disperse` and `kh`; this fleet must come to exactly their result, which
//! `sim-host/tests/partition_robots.rs` checks on several floors and team sizes.

use std::collections::{BTreeMap, VecDeque};

use coord::coverage::Rank;
use coord::host::{Driver, Effect, Input, NodeId};
use coord::partition::dispersion::DispersionParams;
use coord::partition::kh::{Death, DeathStage};
use coord::partition::pipeline::RobotStages;
use coord::partition::robot::{death_milestone, PartitionFamily, PartitionRobot, PartitionSetup, RobotReports};
use coord::partition::{CellIndex, Floor, PartitionError};
use coord::time::Millis;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use world::partition::{PartitionWorld, PartitionWorldError};

/// Why the in-process fleet could not finish.
#[derive(Debug, thiserror::Error)]
pub enum RobotStagesError {
    /// A robot or the world refused its setup.
    #[error(transparent)]
    Partition(#[from] PartitionError),
    /// The world refused a command.
    #[error(transparent)]
    World(#[from] PartitionWorldError),
    /// Nothing is left to deliver and some robot has not finished.
    #[error("the robots stopped before finishing: ranks {0:?} never finished")]
    Stalled(Vec<usize>),
    /// Two robots finished claiming the same cells.
    #[error("two robots claim the same {0} cells")]
    Overlap(usize),
    /// More deliveries than any run of this size needs.
    #[error("more than {0} deliveries: the robots do not converge")]
    Runaway(u64),
}

/// Deliveries waiting on each channel (sender, receiver), each stamped with a global sequence.
type Channels = BTreeMap<(Source, usize), VecDeque<(u64, Input<PartitionFamily>)>>;

/// Where a delivery comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Source {
    World,
    Supervisor,
    Robot(usize),
}

/// Runs steps 1-4 with robots starting at `starts` (rank order) on `floor`: with dispersion
/// (`Some(params)`, the thesis's method) or from the starts (`None`, KH). `delivery_seed`:
/// between channels, deliver in a seeded random order instead of first-sent-first. `deaths`:
/// robots killed, and when (a robot named twice dies at the earlier moment).
pub fn robot_stages(
    floor: &Floor,
    starts: &[CellIndex],
    dispersion: Option<&DispersionParams>,
    delivery_seed: Option<u64>,
    deaths: &[Death],
) -> Result<RobotStages, RobotStagesError> {
    let team = starts.len();
    let mut world = PartitionWorld::new(floor.clone(), starts, dispersion)?;
    let params = dispersion.cloned().unwrap_or_default();
    let mut drivers = (0..team)
        .map(|rank| {
            let setup = PartitionSetup { rank, team, height: floor.height(), width: floor.width(), dispersion: params.clone() };
            PartitionRobot::new(setup).map(Driver::<PartitionFamily, PartitionRobot>::new)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut channels: Channels = BTreeMap::new();
    let mut sequence = 0u64;
    let mut post = |channels: &mut Channels, from: Source, to: usize, input| {
        sequence += 1;
        channels.entry((from, to)).or_default().push_back((sequence, input));
    };
    let mut rng = delivery_seed.map(ChaCha8Rng::seed_from_u64);
    let mut reports = RobotReports::new(team);
    let mut dead = vec![false; team];
    let mut first_death: Vec<Option<DeathStage>> = vec![None; team];
    for death in deaths.iter().filter(|d| d.robot < team) {
        let slot = &mut first_death[death.robot];
        *slot = Some(slot.map_or(death.stage, |s| s.min(death.stage)));
    }
    for (rank, driver) in drivers.iter_mut().enumerate() {
        driver.handle(Millis(0), Input::Start(()));
        if let Some(milestone) = first_death[rank].and_then(death_milestone) {
            driver.trap_at(milestone);
        }
    }
    for rank in (0..team).filter(|&r| first_death[r] == Some(DeathStage::BeforeVoronoi)) {
        dead[rank] = true;
        reports.record_death(rank);
        // Before the mission starts: nothing is released.
        let _ = world.remove(rank);
        for other in (0..team).filter(|&o| o != rank) {
            post(&mut channels, Source::Supervisor, other, Input::PeerDown { peer: NodeId::Robot(Rank(rank as u16)), incarnation: None });
        }
    }
    for reply in world.begin() {
        post(&mut channels, Source::World, reply.rank, Input::Observation(reply.observation));
    }
    let limit = 1_000_000 + 10_000 * (team as u64) * (params.max_steps as u64 + floor.len() as u64 / 16);
    let mut deliveries = 0u64;
    loop {
        // Carry out every effect before the next delivery.
        let mut trapped = Vec::new();
        for (rank, driver) in drivers.iter_mut().enumerate() {
            while let Some(effect) = driver.poll_effect() {
                match effect {
                    Effect::Send { to: NodeId::Robot(Rank(to)), message } => post(
                        &mut channels,
                        Source::Robot(rank),
                        usize::from(to),
                        Input::Message { from: NodeId::Robot(Rank(rank as u16)), message },
                    ),
                    Effect::Send { to: NodeId::Central, .. } => {}
                    Effect::Trapped => trapped.push(rank),
                    Effect::Command(command) => {
                        for reply in world.command(rank, command)? {
                            post(&mut channels, Source::World, reply.rank, Input::Observation(reply.observation));
                        }
                    }
                    Effect::Event(event) => reports.record(rank, &event),
                }
            }
        }
        // A trapped robot is killed: its body leaves the floor, the others are told.
        for rank in trapped {
            dead[rank] = true;
            reports.record_death(rank);
            for reply in world.remove(rank) {
                post(&mut channels, Source::World, reply.rank, Input::Observation(reply.observation));
            }
            // On the dead robot's own channel: after whatever it sent before it died (the
            // delivery assumption of `coord::partition::robot`).
            for other in (0..team).filter(|&o| o != rank && !dead[o]) {
                post(
                    &mut channels,
                    Source::Robot(rank),
                    other,
                    Input::PeerDown { peer: NodeId::Robot(Rank(rank as u16)), incarnation: None },
                );
            }
        }
        let heads: Vec<(Source, usize)> = channels.iter().filter(|(_, q)| !q.is_empty()).map(|(k, _)| *k).collect();
        let Some(&first) = heads.first() else { break };
        let chosen = match rng.as_mut() {
            Some(rng) => heads[rng.random_range(0..heads.len())],
            None => *heads.iter().min_by_key(|k| channels[*k].front().map_or(u64::MAX, |(s, _)| *s)).unwrap_or(&first),
        };
        let Some((_, input)) = channels.get_mut(&chosen).and_then(VecDeque::pop_front) else { continue };
        deliveries += 1;
        if deliveries > limit {
            return Err(RobotStagesError::Runaway(limit));
        }
        if dead[chosen.1] {
            continue;
        }
        drivers[chosen.1].handle(Millis(0), input);
    }
    match reports.overlaps(floor.len()) {
        0 => reports.stages(floor.len(), starts).ok_or_else(|| RobotStagesError::Stalled(reports.unfinished())),
        cells => Err(RobotStagesError::Overlap(cells)),
    }
}
