//! Property tests of the frame codec (`wire::frame`).
//!
//! - Every [`Message`] of every direction, sent by every kind of [`Endpoint`], survives
//!   `decode(encode(..))` unchanged.
//! - `decode` (and `check_header`) never panic, whatever the bytes: random bytes, a valid header
//!   followed by random bytes, a valid frame with one byte corrupted.
//! - A frame whose version bytes name another version is rejected as `VersionMismatch` with that
//!   version.
//! - Every strict prefix of a valid frame is an error.
//!
//! Case counts are kept small so the file runs in a few seconds.

use coord::coverage::fast::{
    Acknowledgement, BeaconId, Epoch, FastEvent, FastMessage, FastTiming, Incarnation, PreferredDirection, RingConfig, Token, TokenStamp,
};
use coord::coverage::map::{CellState, CellUpdate};
use coord::coverage::node::{Algorithm, AlgorithmParams, CoverageEvent, CoverageMessage, NodeEvent, Peer};
use coord::coverage::{Rank, SenseReading};
use coord::formation::node::{FormationAlgorithm, FormationEvent, FormationMessage, TickActivation};
use coord::formation::philosophers::PhilosopherMessage;
use coord::grid::{Cell, GridSize};
use coord::partition::dispersion::{DispersionParams, Displacement, SENSOR_COUNT};
use coord::partition::robot::{
    sensing_from_parts, CellRuns, Gavel, PartitionCommand, PartitionEvent, PartitionMessage, PartitionObservation,
};
use proptest::collection::vec;
use proptest::option;
use proptest::prelude::*;
use wire::frame::{check_header, MAGIC, MAX_FRAME_BYTES};
use wire::messages::{
    formation_peers, localizer_to_robot, orchestrator_to_robot, orchestrator_to_world, partition, robot_to_orchestrator, robot_to_robot,
    robot_to_world, world_to_orchestrator, world_to_robot,
};
use wire::{decode, encode, Endpoint, Envelope, FrameError, Message, PROTOCOL_VERSION};

const CASES: u32 = 256;

// ---------------------------------------------------------------------------------------------
// Strategies for the payload types of `coord`.
// ---------------------------------------------------------------------------------------------

fn rank() -> impl Strategy<Value = Rank> {
    any::<u16>().prop_map(Rank)
}

fn ranks() -> impl Strategy<Value = Vec<Rank>> {
    vec(rank(), 0..12)
}

fn cell() -> impl Strategy<Value = Cell> {
    (any::<u16>(), any::<u16>()).prop_map(|(row, col)| Cell { row, col })
}

fn grid_size() -> impl Strategy<Value = GridSize> {
    (any::<u16>(), any::<u16>()).prop_map(|(height, width)| GridSize { height, width })
}

/// Any text, including multi-byte characters.
fn text() -> impl Strategy<Value = String> {
    "\\PC{0,40}"
}

fn cell_state() -> impl Strategy<Value = CellState> {
    prop_oneof![
        Just(CellState::Unknown),
        Just(CellState::Occupied),
        Just(CellState::Frontier),
        rank().prop_map(CellState::Flagged),
        Just(CellState::Visited),
    ]
}

fn cell_update() -> impl Strategy<Value = CellUpdate> {
    (cell(), cell_state()).prop_map(|(cell, state)| CellUpdate { cell, state })
}

fn epoch() -> impl Strategy<Value = Epoch> {
    (any::<u64>(), rank(), any::<u32>()).prop_map(|(number, monitor, incarnation)| Epoch {
        number,
        monitor,
        monitor_incarnation: Incarnation(incarnation),
    })
}

fn token_stamp() -> impl Strategy<Value = TokenStamp> {
    (any::<u64>(), any::<u64>()).prop_map(|(seq, round)| TokenStamp { seq, round })
}

fn beacon_id() -> impl Strategy<Value = BeaconId> {
    (rank(), any::<u32>()).prop_map(|(from, attempt)| BeaconId { from, attempt })
}

fn sense_reading() -> impl Strategy<Value = SenseReading> {
    (cell(), proptest::array::uniform8(option::of(any::<bool>()))).prop_map(|(at, neighbours)| SenseReading { at, neighbours })
}

fn preferred_direction() -> impl Strategy<Value = PreferredDirection> {
    prop_oneof![
        Just(PreferredDirection::North),
        Just(PreferredDirection::South),
        Just(PreferredDirection::East),
        Just(PreferredDirection::West),
    ]
}

fn fast_timing() -> impl Strategy<Value = FastTiming> {
    (any::<u64>(), any::<u64>()).prop_map(|(token_timeout_ms, beacon_timeout_ms)| FastTiming { token_timeout_ms, beacon_timeout_ms })
}

fn token() -> impl Strategy<Value = Token> {
    (
        any::<u64>(),
        epoch(),
        any::<u64>(),
        rank(),
        rank(),
        vec(cell_update(), 0..20),
        option::of(vec(cell_state(), 0..100)),
        option::of(rank()),
    )
        .prop_map(|(seq, epoch, round, from, to, updates, full_map, complete_by)| Token {
            seq,
            epoch,
            round,
            from,
            to,
            updates,
            full_map,
            complete_by,
        })
}

fn acknowledgement() -> impl Strategy<Value = Acknowledgement> {
    (beacon_id(), rank(), token_stamp(), option::of(cell()), epoch(), any::<u32>(), any::<bool>()).prop_map(
        |(beacon, rank, last_released, target, epoch, incarnation, needs_map)| Acknowledgement {
            beacon,
            rank,
            last_released,
            target,
            epoch,
            incarnation: Incarnation(incarnation),
            needs_map,
        },
    )
}

fn ring_config() -> impl Strategy<Value = RingConfig> {
    (
        epoch(),
        ranks(),
        rank(),
        token_stamp(),
        vec((rank(), cell()), 0..12),
        (any::<u64>(), any::<u64>()),
        vec((rank(), any::<u32>()), 0..12),
        ranks(),
    )
        .prop_map(|(epoch, ring, resume_from, resume, flags, (tau1, tau2), incarnations, joined)| RingConfig {
            epoch,
            ring,
            resume_from,
            resume,
            flags,
            timing: FastTiming { token_timeout_ms: tau1, beacon_timeout_ms: tau2 },
            incarnations: incarnations.into_iter().map(|(rank, i)| (rank, Incarnation(i))).collect(),
            joined,
        })
}

fn fast_message() -> impl Strategy<Value = FastMessage> {
    prop_oneof![
        token().prop_map(FastMessage::Token),
        (beacon_id(), any::<u32>(), epoch()).prop_map(|(beacon, incarnation, epoch)| FastMessage::Beacon {
            beacon,
            incarnation: Incarnation(incarnation),
            epoch
        }),
        any::<u32>().prop_map(|incarnation| FastMessage::Join { incarnation: Incarnation(incarnation) }),
        acknowledgement().prop_map(FastMessage::Acknowledgement),
        (beacon_id(), vec(acknowledgement(), 0..8))
            .prop_map(|(beacon, acknowledgements)| { FastMessage::BeaconResults { beacon, acknowledgements } }),
        ring_config().prop_map(FastMessage::RingConfig),
    ]
}

fn fast_event() -> BoxedStrategy<FastEvent> {
    prop_oneof![
        any::<u64>().prop_map(|round| FastEvent::RoundStarted { round }),
        (any::<u64>(), any::<u64>(), any::<u64>(), rank())
            .prop_map(|(seq, round, epoch, from)| { FastEvent::TokenAccepted { seq, round, epoch, from } }),
        (option::of(cell()), any::<u64>()).prop_map(|(cell, seq)| FastEvent::TargetSelected { cell, seq }),
        (any::<u64>(), rank(), any::<usize>(), any::<bool>()).prop_map(|(seq, to, updates, full_map)| FastEvent::TokenReleased {
            seq,
            to,
            updates,
            full_map
        }),
        (any::<u64>(), text()).prop_map(|(seq, reason)| FastEvent::TokenDropped { seq, reason }),
        beacon_id().prop_map(|beacon| FastEvent::BeaconIssued { beacon }),
        beacon_id().prop_map(|beacon| FastEvent::BeaconAcknowledged { beacon }),
        (any::<u64>(), ranks(), ranks(), rank())
            .prop_map(|(epoch, ring, removed, resume_from)| { FastEvent::RingFormed { epoch, ring, removed, resume_from } }),
        (any::<u64>(), rank(), any::<u32>(), any::<usize>()).prop_map(|(epoch, monitor, incarnation, cleared_flags)| {
            FastEvent::RingAdopted { epoch, monitor, monitor_incarnation: Incarnation(incarnation), cleared_flags }
        }),
        any::<u64>().prop_map(|round| FastEvent::Finished { round }),
        (any::<u64>(), rank()).prop_map(|(epoch, monitor)| FastEvent::Excluded { epoch, monitor }),
        any::<u32>().prop_map(|incarnation| FastEvent::JoinAnnounced { incarnation: Incarnation(incarnation) }),
        (any::<u64>(), vec((rank(), any::<u32>()), 0..8)).prop_map(|(epoch, admitted)| FastEvent::RobotsAdmitted {
            epoch,
            admitted: admitted.into_iter().map(|(rank, i)| (rank, Incarnation(i))).collect()
        }),
    ]
    .boxed()
}

fn truth_report() -> impl Strategy<Value = world_to_orchestrator::TruthReport> {
    (any::<u64>(), any::<u64>(), any::<u64>(), any::<u64>(), any::<u64>(), option::of(any::<u64>())).prop_map(
        |(free_cells, visited_cells, cells_unreachable, total_moves, redundant_moves, completed_at_round)| {
            world_to_orchestrator::TruthReport {
                free_cells,
                visited_cells,
                cells_unreachable,
                total_moves,
                redundant_moves,
                completed_at_round,
            }
        },
    )
}

// ---------------------------------------------------------------------------------------------
// Strategies for each direction, the whole `Message` and `Endpoint`.
// ---------------------------------------------------------------------------------------------

/// FAST's messages; the other families' messages are covered by the decoder's no-panic property
/// on arbitrary bytes only.
fn robot_to_robot_message() -> impl Strategy<Value = robot_to_robot::Message> {
    fast_message().prop_map(CoverageMessage::Fast)
}

fn peer() -> impl Strategy<Value = Peer> {
    prop_oneof![rank().prop_map(Peer::Robot), Just(Peer::Central)]
}

fn node_event() -> impl Strategy<Value = NodeEvent> {
    prop_oneof![
        fast_event().prop_map(NodeEvent::Fast),
        option::of(cell()).prop_map(|cell| NodeEvent::Coverage(CoverageEvent::GoalSet { cell })),
        (any::<usize>(), any::<usize>())
            .prop_map(|(clusters, robots)| NodeEvent::Coverage(CoverageEvent::PlanComputed { clusters, robots })),
        text().prop_map(|what| NodeEvent::Coverage(CoverageEvent::Note { what })),
        Just(NodeEvent::Coverage(CoverageEvent::Done)),
        (
            any::<u64>(),
            prop_oneof![
                Just(coord::coverage::cac::CycleStage::Completed),
                Just(coord::coverage::cac::CycleStage::EndHeard),
                Just(coord::coverage::cac::CycleStage::MapSent),
                Just(coord::coverage::cac::CycleStage::Allocated),
            ]
        )
            .prop_map(|(activation, stage)| NodeEvent::Coverage(CoverageEvent::Cycle { activation, stage })),
    ]
}

fn robot_to_world_message() -> impl Strategy<Value = robot_to_world::Message> {
    prop_oneof![
        rank().prop_map(|rank| robot_to_world::Message::Sense { rank }),
        (rank(), cell(), any::<u64>()).prop_map(|(rank, cell, round)| robot_to_world::Message::MoveTo { rank, cell, round }),
        (rank(), point()).prop_map(|(rank, goal)| robot_to_world::Message::GoTo { rank, goal }),
        rank().prop_map(|rank| robot_to_world::Message::Heartbeat { rank }),
        (rank(), point(), -4f64..4.0).prop_map(|(rank, [x, y], heading)| robot_to_world::Message::Placed { rank, pose: [x, y, heading] }),
    ]
}

/// Finite coordinates, so that a round trip compares equal.
fn point() -> impl Strategy<Value = [f64; 2]> {
    (-1e3f64..1e3, -1e3f64..1e3).prop_map(|(x, y)| [x, y])
}

fn csc() -> impl Strategy<Value = Vec<(Rank, [f64; 2])>> {
    vec((rank(), point()), 0..12)
}

fn formation_message() -> BoxedStrategy<FormationMessage> {
    let philosopher = prop_oneof![
        Just(PhilosopherMessage::RequestFork),
        (any::<u64>(), any::<bool>()).prop_map(|(meal_clock, dirty)| PhilosopherMessage::Fork { meal_clock, dirty }),
        any::<u64>().prop_map(|meal_clock| PhilosopherMessage::NewEdge { meal_clock }),
    ];
    let activation = prop_oneof![(0.0f64..=1.0).prop_map(TickActivation::Probability), rank().prop_map(TickActivation::Only)];
    prop_oneof![
        philosopher.prop_map(FormationMessage::Philosopher),
        (any::<u64>(), activation).prop_map(|(number, activation)| FormationMessage::Tick { number, activation }),
        (any::<u64>(), any::<bool>()).prop_map(|(number, activated)| FormationMessage::TickDone { number, activated }),
        (any::<u32>(), rank(), any::<u32>(), any::<u32>())
            .prop_map(|(round, first_follower, slot, slots)| FormationMessage::LeaderAssign { round, first_follower, slot, slots }),
        any::<u32>().prop_map(|round| FormationMessage::FollowerDone { round }),
        (any::<u32>(), rank(), ranks()).prop_map(|(round, first_follower, followers)| FormationMessage::TokenPlan {
            round,
            first_follower,
            followers
        }),
        (any::<u32>(), any::<u32>(), option::of(any::<u32>())).prop_map(|(round, stage, slot)| FormationMessage::TokenClaim {
            round,
            stage,
            slot
        }),
        (any::<u32>(), any::<u32>(), any::<u32>(), ranks(), rank(), 0.0f64..10.0)
            .prop_map(|(round, stage, slot, ring, best, bid)| FormationMessage::Token { round, stage, slot, ring, best, bid }),
        (any::<u32>(), any::<u32>(), any::<u32>(), rank()).prop_map(|(round, stage, slot, winner)| FormationMessage::TokenWon {
            round,
            stage,
            slot,
            winner
        }),
    ]
    .boxed()
}

fn formation_peers_message() -> impl Strategy<Value = formation_peers::Message> {
    prop_oneof![formation_message().prop_map(formation_peers::Message::Node), Just(formation_peers::Message::Heartbeat)]
}

fn formation_event() -> impl Strategy<Value = FormationEvent> {
    prop_oneof![
        Just(FormationEvent::ActivationStarted),
        any::<bool>().prop_map(|moved| FormationEvent::ActivationEnded { moved }),
        any::<u64>().prop_map(|number| FormationEvent::TickSent { number }),
    ]
}

fn world_to_robot_message() -> impl Strategy<Value = world_to_robot::Message> {
    prop_oneof![
        sense_reading().prop_map(world_to_robot::Message::Sensed),
        text().prop_map(|reason| world_to_robot::Message::Refused { reason }),
        (0.0f64..1e6, csc()).prop_map(|(time_s, robots)| world_to_robot::Message::Csc { time_s, robots }),
        (0.0f64..1e6).prop_map(|time_s| world_to_robot::Message::Arrived { time_s }),
    ]
}

fn robot_to_orchestrator_message() -> impl Strategy<Value = robot_to_orchestrator::Message> {
    prop_oneof![
        (peer(), any::<u32>()).prop_map(|(node, pid)| robot_to_orchestrator::Message::Ready { node, pid }),
        (peer(), any::<u32>()).prop_map(|(node, seq)| robot_to_orchestrator::Message::Pong { node, seq }),
        peer().prop_map(|node| robot_to_orchestrator::Message::RoutesOpen { node }),
        (peer(), node_event(), any::<u64>(), any::<u64>()).prop_map(|(node, event, wall_us, input_sent_us)| {
            robot_to_orchestrator::Message::Event { node, event, wall_us, input_sent_us }
        }),
        (option::of(rank()), formation_event(), any::<u64>(), option::of((any::<u64>(), any::<u64>(), any::<u64>()))).prop_map(
            |(robot, event, wall_us, view)| robot_to_orchestrator::Message::Formation {
                robot,
                event,
                wall_us,
                view: view.map(|(frame, frame_wall_us, received_wall_us)| robot_to_orchestrator::ViewStamp {
                    frame,
                    frame_wall_us,
                    received_wall_us
                }),
            }
        ),
        (option::of(rank()), rank(), any::<u64>()).prop_map(|(robot, peer, wall_us)| robot_to_orchestrator::Message::FormationPeerDead {
            robot,
            peer,
            wall_us
        }),
        (rank(), partition_event(), any::<u64>()).prop_map(|(robot, event, wall_us)| robot_to_orchestrator::Message::Partition {
            robot,
            event,
            wall_us
        }),
    ]
}

fn orchestrator_to_robot_message() -> impl Strategy<Value = orchestrator_to_robot::Message> {
    prop_oneof![
        (
            proptest::sample::select(Algorithm::ALL.to_vec()),
            any::<u64>(),
            ranks(),
            grid_size(),
            preferred_direction(),
            fast_timing(),
            any::<u64>(),
            proptest::option::of(any::<u64>()),
            proptest::option::of(any::<u32>())
        )
            .prop_map(|(algorithm, seed, team, size, preferred_direction, timing, token_hold_ms, token_trap, join)| {
                orchestrator_to_robot::Message::Start(Box::new(orchestrator_to_robot::Start {
                    algorithm,
                    params: AlgorithmParams::default(),
                    seed,
                    team,
                    size,
                    preferred_direction,
                    timing,
                    token_trap,
                    token_hold_ms,
                    join: join.map(Incarnation),
                }))
            }),
        Just(orchestrator_to_robot::Message::Stop),
        Just(orchestrator_to_robot::Message::ReleaseTrap),
        Just(orchestrator_to_robot::Message::Pause),
        Just(orchestrator_to_robot::Message::Resume),
        any::<u32>().prop_map(|seq| orchestrator_to_robot::Message::Ping { seq }),
        (proptest::collection::vec(rank(), 0..8), any::<bool>())
            .prop_map(|(team, has_central)| orchestrator_to_robot::Message::OpenRoutes { team, has_central }),
        (rank(), proptest::option::of(any::<u32>())).prop_map(|(r, incarnation)| orchestrator_to_robot::Message::PeerDown {
            peer: coord::host::NodeId::Robot(r),
            incarnation: incarnation.map(Incarnation),
        }),
        (proptest::sample::select(FormationAlgorithm::ALL.to_vec()), 0.0f64..=1.0, ranks(), any::<u64>(), any::<u64>()).prop_map(
            |(algorithm, activation_probability, team, seed, heartbeat_ms)| {
                orchestrator_to_robot::Message::StartFormation(Box::new(orchestrator_to_robot::FormationStart {
                    algorithm,
                    activation_probability,
                    team,
                    seed,
                    angle_tolerance_rad: 1e-3,
                    heartbeat_ms,
                    failure_timeout_ms: heartbeat_ms / 2,
                    camera_max_age_ms: (seed % 3 == 0).then_some(heartbeat_ms),
                }))
            }
        ),
        (1u16..8, 1u32..100, 1u32..100).prop_map(|(team, height, width)| {
            orchestrator_to_robot::Message::StartPartition(Box::new(orchestrator_to_robot::PartitionStart {
                team,
                height,
                width,
                dispersion: DispersionParams::default(),
                death: (height % 3 == 0).then_some(coord::partition::kh::DeathStage::InAuction),
            }))
        }),
    ]
}

fn orchestrator_to_world_message() -> impl Strategy<Value = orchestrator_to_world::Message> {
    prop_oneof![
        rank().prop_map(|rank| orchestrator_to_world::Message::Killed { rank }),
        Just(orchestrator_to_world::Message::Stop),
        Just(orchestrator_to_world::Message::StartFormation),
        Just(orchestrator_to_world::Message::StartPartition),
        Just(orchestrator_to_world::Message::Pause),
        Just(orchestrator_to_world::Message::Resume),
        rank().prop_map(|rank| orchestrator_to_world::Message::Restarted { rank }),
    ]
}

fn world_to_orchestrator_message() -> impl Strategy<Value = world_to_orchestrator::Message> {
    prop_oneof![
        any::<u32>().prop_map(|pid| world_to_orchestrator::Message::Ready { pid }),
        (rank(), cell(), cell(), any::<u64>(), any::<bool>())
            .prop_map(|(rank, from, to, round, redundant)| world_to_orchestrator::Message::Moved { rank, from, to, round, redundant }),
        truth_report().prop_map(world_to_orchestrator::Message::CoverageComplete),
        truth_report().prop_map(world_to_orchestrator::Message::Final),
        (rank(), text()).prop_map(|(rank, reason)| world_to_orchestrator::Message::Refused { rank, reason }),
        (0.0f64..1e6, any::<bool>(), csc()).prop_map(|(time_s, at_rest, robots)| world_to_orchestrator::Message::Poses {
            time_s,
            at_rest,
            robots
        }),
        (rank(), 0.0f64..1e6).prop_map(|(rank, time_s)| world_to_orchestrator::Message::Removed { rank, time_s }),
    ]
}

fn cell_runs() -> impl Strategy<Value = CellRuns> {
    vec((any::<u32>(), any::<u32>()), 0..6).prop_map(CellRuns)
}

fn displacement() -> impl Strategy<Value = Displacement> {
    (-10.0f64..10.0, -10.0f64..10.0).prop_map(|(x, y)| Displacement::new(x, y))
}

fn partition_peer_message() -> impl Strategy<Value = PartitionMessage> {
    prop_oneof![
        any::<u32>().prop_map(|cell| PartitionMessage::Generator { cell }),
        (any::<u32>(), cell_runs(), any::<u32>()).prop_map(|(auction, portion, awards_to_you)| PartitionMessage::Call {
            auction,
            portion,
            awards_to_you
        }),
        (any::<u32>(), option::of(any::<u64>())).prop_map(|(auction, held)| PartitionMessage::Bid { auction, held }),
        (any::<u32>(), cell_runs()).prop_map(|(auction, portion)| PartitionMessage::Award { auction, portion }),
        (
            any::<u32>(),
            any::<bool>(),
            any::<bool>(),
            vec(any::<u32>(), 0..8),
            vec(any::<u16>(), 0..3),
            vec(any::<u16>(), 0..3),
            any::<bool>()
        )
            .prop_map(|(round, sold, pending, awards, dead, swept, sweep)| PartitionMessage::Gavel(Gavel {
                round,
                sold,
                pending,
                awards,
                dead,
                swept,
                sweep
            })),
        (any::<bool>(), any::<u32>()).prop_map(|(keep_unsold, awards_to_you)| PartitionMessage::Finish { keep_unsold, awards_to_you }),
        Just(PartitionMessage::Ready),
        any::<u32>().prop_map(|awards_to_you| PartitionMessage::Settle { awards_to_you }),
        vec(cell_runs(), 0..3).prop_map(|pending| PartitionMessage::Settled { pending }),
    ]
}

fn partition_observation() -> impl Strategy<Value = PartitionObservation> {
    prop_oneof![
        (any::<u32>(), vec(option::of(0.0f64..3.0), SENSOR_COUNT), vec((any::<u16>(), -3.0f64..3.0, -3.0f64..3.0), 0..4), displacement())
            .prop_map(|(step, ranges, peers, velocity)| {
                let ranges: [Option<f64>; SENSOR_COUNT] = std::array::from_fn(|k| ranges[k]);
                let peers: Vec<(u16, [f64; 2])> = peers.into_iter().map(|(r, x, y)| (r, [x, y])).collect();
                PartitionObservation::Sensed { step, sensing: sensing_from_parts(ranges, &peers), velocity }
            }),
        (any::<u32>(), any::<u32>(), vec(any::<u16>(), 0..3)).prop_map(|(cell, steps, absent)| PartitionObservation::Placed {
            cell,
            steps,
            absent
        }),
        (cell_runs(), vec(cell_runs(), 0..4)).prop_map(|(territory, portions)| PartitionObservation::Discovered { territory, portions }),
        any::<u64>().prop_map(|cells| PartitionObservation::Walked { cells }),
        cell_runs().prop_map(|cells| PartitionObservation::Unowned { cells }),
    ]
}

fn partition_command() -> impl Strategy<Value = PartitionCommand> {
    prop_oneof![
        (any::<u32>(), displacement()).prop_map(|(step, velocity)| PartitionCommand::Velocity { step, velocity }),
        vec(option::of(any::<u32>()), 0..8).prop_map(|generators| PartitionCommand::Discover { generators }),
        vec(any::<u16>(), 0..4).prop_map(|dead| PartitionCommand::Unowned { dead }),
        cell_runs().prop_map(|added| PartitionCommand::Walk { added }),
    ]
}

fn partition_event() -> impl Strategy<Value = PartitionEvent> {
    prop_oneof![
        (any::<u32>(), any::<u32>()).prop_map(|(cell, steps)| PartitionEvent::Placed { cell, steps }),
        (any::<usize>(), any::<usize>()).prop_map(|(territory_cells, portions)| PartitionEvent::Discovered { territory_cells, portions }),
        (any::<u32>(), any::<usize>(), vec((any::<u16>(), any::<u64>()), 0..4), option::of(any::<u16>()))
            .prop_map(|(round, portion_cells, bids, winner)| PartitionEvent::AuctionHeld { round, portion_cells, bids, winner }),
        (cell_runs(), any::<u64>(), any::<u32>()).prop_map(|(territory, walked_cells, kept_unsold)| PartitionEvent::Finished {
            territory,
            walked_cells,
            kept_unsold
        }),
        any::<u16>().prop_map(|auctioneer| PartitionEvent::FirstCall { auctioneer }),
        (vec(any::<u16>(), 0..3), any::<usize>()).prop_map(|(dead, pieces)| PartitionEvent::Swept { dead, pieces }),
    ]
}

fn partition_message() -> impl Strategy<Value = partition::Message> {
    prop_oneof![
        partition_peer_message().prop_map(partition::Message::Peer),
        (rank(), partition_command()).prop_map(|(rank, command)| partition::Message::ToWorld { rank, command }),
        partition_observation().prop_map(partition::Message::FromWorld),
    ]
}

fn localizer_to_robot_message() -> impl Strategy<Value = localizer_to_robot::Message> {
    let fix = (rank(), -10.0f64..10.0, -10.0f64..10.0, 0.0f64..std::f64::consts::TAU)
        .prop_map(|(id, x_m, y_m, heading_rad)| localizer_to_robot::Fix { id, x_m, y_m, heading_rad });
    (any::<u64>(), any::<u64>(), any::<u64>(), vec(fix, 0..10), vec(point(), 0..4)).prop_map(
        |(sequence, capture_time_ns, frame_wall_time_ns, robots, unidentified)| {
            localizer_to_robot::Message::Configuration(localizer_to_robot::Configuration {
                sequence,
                capture_time_ns,
                frame_wall_time_ns,
                robots,
                unidentified,
            })
        },
    )
}

fn message() -> BoxedStrategy<Message> {
    prop_oneof![
        robot_to_robot_message().prop_map(Message::RobotToRobot),
        formation_peers_message().prop_map(Message::FormationPeer),
        robot_to_world_message().prop_map(Message::RobotToWorld),
        world_to_robot_message().prop_map(Message::WorldToRobot),
        robot_to_orchestrator_message().prop_map(Message::RobotToOrchestrator),
        orchestrator_to_robot_message().prop_map(Message::OrchestratorToRobot),
        orchestrator_to_world_message().prop_map(Message::OrchestratorToWorld),
        world_to_orchestrator_message().prop_map(Message::WorldToOrchestrator),
        partition_message().prop_map(Message::Partition),
        localizer_to_robot_message().prop_map(Message::LocalizerToRobot),
    ]
    .boxed()
}

fn endpoint() -> impl Strategy<Value = Endpoint> {
    prop_oneof![
        Just(Endpoint::World),
        Just(Endpoint::Orchestrator),
        Just(Endpoint::Planner),
        Just(Endpoint::Localizer),
        rank().prop_map(Endpoint::Robot),
    ]
}

/// Fails to compile when a variant is added anywhere in [`Message`] (or [`Endpoint`]), as a
/// reminder to extend the strategies above; it has no wildcard arm on purpose.
#[allow(dead_code)]
fn every_variant_has_a_strategy(from: Endpoint, message: &Message) {
    match from {
        Endpoint::World | Endpoint::Orchestrator | Endpoint::Planner | Endpoint::Localizer | Endpoint::Robot(_) => {}
    }
    match message {
        Message::LocalizerToRobot(localizer_to_robot::Message::Configuration(_)) => {}
        Message::Partition(m) => match m {
            partition::Message::Peer(
                PartitionMessage::Generator { .. }
                | PartitionMessage::Call { .. }
                | PartitionMessage::Bid { .. }
                | PartitionMessage::Award { .. }
                | PartitionMessage::Gavel(_)
                | PartitionMessage::Ready
                | PartitionMessage::Settle { .. }
                | PartitionMessage::Settled { .. }
                | PartitionMessage::Finish { .. },
            ) => {}
            partition::Message::ToWorld { command, .. } => match command {
                PartitionCommand::Velocity { .. }
                | PartitionCommand::Discover { .. }
                | PartitionCommand::Unowned { .. }
                | PartitionCommand::Walk { .. } => {}
            },
            partition::Message::FromWorld(
                PartitionObservation::Sensed { .. }
                | PartitionObservation::Placed { .. }
                | PartitionObservation::Discovered { .. }
                | PartitionObservation::Unowned { .. }
                | PartitionObservation::Walked { .. },
            ) => {}
        },
        Message::RobotToRobot(m) => match m {
            CoverageMessage::Fast(
                FastMessage::Token(_)
                | FastMessage::Beacon { .. }
                | FastMessage::Acknowledgement(_)
                | FastMessage::BeaconResults { .. }
                | FastMessage::RingConfig(_)
                | FastMessage::Join { .. },
            ) => {}
            CoverageMessage::Yamauchi(_)
            | CoverageMessage::Burgard(_)
            | CoverageMessage::Puig(_)
            | CoverageMessage::Cac(_)
            | CoverageMessage::Bsa(_) => {}
        },
        Message::RobotToWorld(m) => match m {
            robot_to_world::Message::Sense { .. }
            | robot_to_world::Message::MoveTo { .. }
            | robot_to_world::Message::GoTo { .. }
            | robot_to_world::Message::Placed { .. }
            | robot_to_world::Message::Heartbeat { .. } => {}
        },
        Message::WorldToRobot(m) => match m {
            world_to_robot::Message::Sensed(_)
            | world_to_robot::Message::Refused { .. }
            | world_to_robot::Message::Csc { .. }
            | world_to_robot::Message::Arrived { .. } => {}
        },
        Message::RobotToOrchestrator(m) => match m {
            robot_to_orchestrator::Message::Ready { .. }
            | robot_to_orchestrator::Message::Pong { .. }
            | robot_to_orchestrator::Message::RoutesOpen { .. }
            | robot_to_orchestrator::Message::FormationPeerDead { .. } => {}
            robot_to_orchestrator::Message::Partition { event, .. } => match event {
                PartitionEvent::Placed { .. }
                | PartitionEvent::Discovered { .. }
                | PartitionEvent::AuctionHeld { .. }
                | PartitionEvent::FirstCall { .. }
                | PartitionEvent::Swept { .. }
                | PartitionEvent::Finished { .. } => {}
            },
            robot_to_orchestrator::Message::Formation { event, .. } => match event {
                FormationEvent::ActivationStarted | FormationEvent::ActivationEnded { .. } | FormationEvent::TickSent { .. } => {}
            },
            robot_to_orchestrator::Message::Event { event: NodeEvent::Coverage(_), .. } => {}
            robot_to_orchestrator::Message::Event { event: NodeEvent::Fast(event), .. } => match event {
                FastEvent::RoundStarted { .. }
                | FastEvent::TokenAccepted { .. }
                | FastEvent::TargetSelected { .. }
                | FastEvent::TokenReleased { .. }
                | FastEvent::TokenDropped { .. }
                | FastEvent::BeaconIssued { .. }
                | FastEvent::BeaconAcknowledged { .. }
                | FastEvent::RingFormed { .. }
                | FastEvent::RingAdopted { .. }
                | FastEvent::Finished { .. }
                | FastEvent::Excluded { .. }
                | FastEvent::JoinAnnounced { .. }
                | FastEvent::RobotsAdmitted { .. } => {}
            },
        },
        Message::OrchestratorToRobot(m) => match m {
            orchestrator_to_robot::Message::Start(_)
            | orchestrator_to_robot::Message::Stop
            | orchestrator_to_robot::Message::ReleaseTrap
            | orchestrator_to_robot::Message::Pause
            | orchestrator_to_robot::Message::Resume
            | orchestrator_to_robot::Message::Ping { .. }
            | orchestrator_to_robot::Message::OpenRoutes { .. }
            | orchestrator_to_robot::Message::PeerDown { .. }
            | orchestrator_to_robot::Message::StartFormation(_)
            | orchestrator_to_robot::Message::StartPartition(_) => {}
        },
        Message::OrchestratorToWorld(m) => match m {
            orchestrator_to_world::Message::Killed { .. }
            | orchestrator_to_world::Message::Stop
            | orchestrator_to_world::Message::StartFormation
            | orchestrator_to_world::Message::StartPartition
            | orchestrator_to_world::Message::Pause
            | orchestrator_to_world::Message::Resume
            | orchestrator_to_world::Message::Restarted { .. } => {}
        },
        Message::WorldToOrchestrator(m) => match m {
            world_to_orchestrator::Message::Ready { .. }
            | world_to_orchestrator::Message::Moved { .. }
            | world_to_orchestrator::Message::CoverageComplete(_)
            | world_to_orchestrator::Message::Final(_)
            | world_to_orchestrator::Message::Refused { .. }
            | world_to_orchestrator::Message::Poses { .. }
            | world_to_orchestrator::Message::Removed { .. } => {}
        },
        Message::FormationPeer(m) => match m {
            formation_peers::Message::Heartbeat => {}
            formation_peers::Message::Node(
                FormationMessage::Philosopher(_)
                | FormationMessage::Tick { .. }
                | FormationMessage::TickDone { .. }
                | FormationMessage::LeaderAssign { .. }
                | FormationMessage::FollowerDone { .. }
                | FormationMessage::TokenPlan { .. }
                | FormationMessage::TokenClaim { .. }
                | FormationMessage::Token { .. }
                | FormationMessage::TokenWon { .. },
            ) => {}
        },
    }
}

/// A valid frame.
fn frame() -> impl Strategy<Value = Vec<u8>> {
    (endpoint(), message()).prop_filter_map("every generated message fits a frame", |(from, message)| encode(from, &message).ok())
}

/// Encodes, decodes, and checks nothing was lost.
fn assert_round_trip(from: Endpoint, message: Message) -> Result<(), TestCaseError> {
    let bytes = encode(from, &message).map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert_eq!(&bytes[..4], &MAGIC[..]);
    prop_assert_eq!(&bytes[4..6], &PROTOCOL_VERSION.to_le_bytes()[..]);
    prop_assert_eq!(check_header(&bytes), Ok(()));
    let decoded = decode(&bytes).map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert!(decoded.sent_us > 0, "the sender's stamp is missing");
    let sent_us = decoded.sent_us;
    prop_assert_eq!(decoded, Envelope { from, sent_us, message });
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// (a) Round trips, one property per direction so every inner variant is exercised, plus one
//     over the whole enum.
// ---------------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig { cases: CASES, ..ProptestConfig::default() })]

    #[test]
    fn round_trips_any_message(from in endpoint(), message in message()) {
        assert_round_trip(from, message)?;
    }

    #[test]
    fn round_trips_robot_to_robot(from in endpoint(), m in robot_to_robot_message()) {
        assert_round_trip(from, Message::RobotToRobot(m))?;
    }

    #[test]
    fn round_trips_robot_to_world(from in endpoint(), m in robot_to_world_message()) {
        assert_round_trip(from, Message::RobotToWorld(m))?;
    }

    #[test]
    fn round_trips_world_to_robot(from in endpoint(), m in world_to_robot_message()) {
        assert_round_trip(from, Message::WorldToRobot(m))?;
    }

    #[test]
    fn round_trips_robot_to_orchestrator(from in endpoint(), m in robot_to_orchestrator_message()) {
        assert_round_trip(from, Message::RobotToOrchestrator(m))?;
    }

    #[test]
    fn round_trips_every_fast_event(from in endpoint(), rank in rank(), event in fast_event()) {
        let m = robot_to_orchestrator::Message::Event {
            node: Peer::Robot(rank),
            event: NodeEvent::Fast(event),
            wall_us: u64::MAX,
            input_sent_us: u64::MAX,
        };
        assert_round_trip(from, Message::RobotToOrchestrator(m))?;
    }

    #[test]
    fn round_trips_orchestrator_to_robot(from in endpoint(), m in orchestrator_to_robot_message()) {
        assert_round_trip(from, Message::OrchestratorToRobot(m))?;
    }

    #[test]
    fn round_trips_orchestrator_to_world(from in endpoint(), m in orchestrator_to_world_message()) {
        assert_round_trip(from, Message::OrchestratorToWorld(m))?;
    }

    #[test]
    fn round_trips_world_to_orchestrator(from in endpoint(), m in world_to_orchestrator_message()) {
        assert_round_trip(from, Message::WorldToOrchestrator(m))?;
    }
}

// ---------------------------------------------------------------------------------------------
// (b) No panics on arbitrary bytes; (c) version mismatches; (d) truncation.
// ---------------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig { cases: CASES, ..ProptestConfig::default() })]

    /// Arbitrary bytes: `decode` returns, and agrees with `check_header` on the header.
    #[test]
    fn decode_never_panics_on_arbitrary_bytes(bytes in vec(any::<u8>(), 0..2048)) {
        let header = check_header(&bytes);
        let decoded = decode(&bytes);
        if let Err(e) = header {
            prop_assert_eq!(decoded, Err(e));
        }
    }

    /// A valid header followed by arbitrary bytes: `decode` returns, and any error is a body error.
    #[test]
    fn decode_never_panics_after_a_valid_header(body in vec(any::<u8>(), 0..2048)) {
        let mut bytes = Vec::with_capacity(6 + body.len());
        bytes.extend_from_slice(&MAGIC);
        bytes.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
        bytes.extend_from_slice(&body);
        prop_assert_eq!(check_header(&bytes), Ok(()));
        match decode(&bytes) {
            Ok(_) | Err(FrameError::Body(_)) => {}
            Err(other) => prop_assert!(false, "unexpected error {:?}", other),
        }
    }

    /// A valid frame with one byte of its body replaced: `decode` returns (Ok or Err).
    #[test]
    fn decode_never_panics_on_a_corrupted_frame(
        frame in frame(),
        at in any::<prop::sample::Index>(),
        byte in any::<u8>(),
    ) {
        let mut bytes = frame;
        let i = 6 + at.index(bytes.len() - 6);
        bytes[i] = byte;
        prop_assert_eq!(check_header(&bytes), Ok(()));
        let _ = decode(&bytes);
    }

    /// Any other version in the header is a `VersionMismatch` naming it, from both entry points.
    #[test]
    fn other_versions_are_rejected(
        frame in frame(),
        theirs in any::<u16>().prop_filter("another version", |v| *v != PROTOCOL_VERSION),
    ) {
        let mut bytes = frame;
        bytes[4..6].copy_from_slice(&theirs.to_le_bytes());
        let expected = FrameError::VersionMismatch { theirs, ours: PROTOCOL_VERSION };
        prop_assert_eq!(check_header(&bytes), Err(expected.clone()));
        let err = decode(&bytes).unwrap_err();
        let needle = format!("version {}", theirs);
        prop_assert!(err.to_string().contains(&needle), "message {:?} lacks {:?}", err.to_string(), needle);
        prop_assert_eq!(err, expected);
    }

    /// Every strict prefix of a valid frame is an error: too short below 6 bytes, a body error
    /// from there on.
    #[test]
    fn truncated_frames_are_errors(frame in frame(), at in any::<prop::sample::Index>()) {
        let len = at.index(frame.len());
        let truncated = &frame[..len];
        match decode(truncated) {
            Err(FrameError::TooShort(n)) => {
                prop_assert!(len < 6);
                prop_assert_eq!(n, len);
            }
            Err(FrameError::BadMagic(_)) => prop_assert!(false, "a prefix of the magic is not bad magic"),
            Err(FrameError::Body(_)) => prop_assert!(len >= 6),
            Err(other) => prop_assert!(false, "unexpected error {:?}", other),
            Ok(envelope) => prop_assert!(false, "prefix of {} bytes decoded as {:?}", len, envelope),
        }
    }

    /// Every prefix, not just a sampled one, for smaller frames.
    #[test]
    fn every_prefix_of_a_frame_is_an_error(frame in frame()) {
        for len in 0..frame.len() {
            prop_assert!(decode(&frame[..len]).is_err(), "prefix of {} bytes decoded", len);
        }
        prop_assert!(decode(&frame).is_ok());
    }
}

#[test]
fn oversized_input_is_too_large() {
    let mut bytes = vec![0u8; MAX_FRAME_BYTES + 1];
    bytes[..4].copy_from_slice(&MAGIC);
    bytes[4..6].copy_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    assert_eq!(decode(&bytes), Err(FrameError::TooLarge(MAX_FRAME_BYTES + 1)));
}

#[test]
fn an_oversized_message_is_not_encoded() {
    // A full map of 5 million cells (one byte each) exceeds the 4 MiB limit.
    let token = Token {
        seq: 1,
        epoch: Epoch::INITIAL,
        round: 1,
        from: Rank(0),
        to: Rank(1),
        updates: Vec::new(),
        full_map: Some(vec![CellState::Visited; 5_000_000]),
        complete_by: None,
    };
    let message = Message::RobotToRobot(CoverageMessage::Fast(FastMessage::Token(token)));
    assert!(matches!(encode(Endpoint::Robot(Rank(0)), &message), Err(FrameError::TooLarge(_))));
}
