//! Driving single FAST nodes by hand: the figure 5.2 state machine, the token discipline, and
//! bad peer input. Whole-fleet scenarios live in sim-host.

use super::*;
use crate::coverage::map::CellUpdate;

const TIMING: FastTiming = FastTiming { token_timeout_ms: 100, beacon_timeout_ms: 40 };

fn robot(rank: u16, team: u16) -> FastRobot {
    FastRobot::new(FastConfig {
        rank: Rank(rank),
        team: (0..team).map(Rank).collect(),
        size: GridSize { height: 5, width: 5 },
        preferred_direction: PreferredDirection::North,
        timing: TIMING,
        reselect: Reselect::OnArrival,
        path_cells: PathCells::KnownFree,
        join: None,
    })
}

/// An open 5x5 reading: every neighbour free.
fn reading(at: Cell) -> SenseReading {
    crate::coverage::testing::open_reading(GridSize { height: 5, width: 5 }, at)
}

fn drain(robot: &mut FastRobot) -> Vec<Output> {
    std::iter::from_fn(|| robot.poll_output()).collect()
}

fn sent_token(outputs: &[Output]) -> Option<Token> {
    outputs.iter().find_map(|o| match o {
        Output::Send { message: FastMessage::Token(t), .. } => Some(t.clone()),
        _ => None,
    })
}

#[test]
fn the_robot_walks_through_the_states_of_figure_5_2() {
    let mut monitor = robot(0, 2);
    monitor.handle_start(Millis(0));
    assert_eq!(drain(&mut monitor), vec![Output::Body(BodyCommand::Sense)]);
    assert_eq!(monitor.fsm_state(), FsmState::SenseNeighbouringCells);

    // Sensing done: the monitor generates the token, runs its critical section, moves.
    monitor.handle_body_report(Millis(1), reading(Cell::new(2, 2)));
    let outputs = drain(&mut monitor);
    let token = sent_token(&outputs).expect("the monitor releases the token");
    assert_eq!((token.seq, token.round, token.to), (1, 1, Rank(1)));
    assert!(outputs.contains(&Output::Body(BodyCommand::MoveTo { cell: Cell::new(1, 2), round: 1 })), "north first: {outputs:?}");
    assert_eq!(monitor.fsm_state(), FsmState::MoveTowardsTarget);
    assert_eq!(monitor.poll_timeout(), None, "no token timer while moving");

    // Step done: back to waiting, token timer τ1 armed.
    monitor.handle_body_report(Millis(10), reading(Cell::new(1, 2)));
    assert_eq!(monitor.fsm_state(), FsmState::WaitForToken);
    assert_eq!(monitor.poll_timeout(), Some(Millis(10 + TIMING.token_timeout_ms)));

    // No token in time: handle the timeout with a beacon to the team.
    monitor.handle_timeout(Millis(110));
    let outputs = drain(&mut monitor);
    assert!(outputs.iter().any(|o| matches!(o, Output::Send { to: Rank(1), message: FastMessage::Beacon { .. } })), "{outputs:?}");
    assert_eq!(monitor.fsm_state(), FsmState::HandleTimeout);
}

#[test]
fn a_token_waits_until_the_move_and_sensing_are_done() {
    let mut monitor = robot(0, 2);
    let mut other = robot(1, 2);
    monitor.handle_start(Millis(0));
    other.handle_start(Millis(0));
    monitor.handle_body_report(Millis(1), reading(Cell::new(4, 0)));
    let token = sent_token(&drain(&mut monitor)).unwrap();
    drain(&mut other);
    // Robot 1 is still sensing its start cell when the token arrives.
    other.handle_peer_message(Millis(2), Rank(0), FastMessage::Token(token));
    assert!(sent_token(&drain(&mut other)).is_none(), "accepted the token before sensing finished");
    other.handle_body_report(Millis(3), reading(Cell::new(0, 4)));
    let released = sent_token(&drain(&mut other)).expect("accepted once sensing was done");
    assert_eq!((released.seq, released.to), (2, Rank(0)));
}

#[test]
fn a_token_that_overtakes_the_start_waits_for_the_first_sensing() {
    let mut monitor = robot(0, 2);
    let mut other = robot(1, 2);
    monitor.handle_start(Millis(0));
    monitor.handle_body_report(Millis(1), reading(Cell::new(4, 0)));
    let token = sent_token(&drain(&mut monitor)).unwrap();
    // Robot 1's host hands it the token before the start: it must not select from nowhere.
    other.handle_peer_message(Millis(2), Rank(0), FastMessage::Token(token));
    let outputs = drain(&mut other);
    assert!(sent_token(&outputs).is_none(), "accepted the token before knowing its position: {outputs:?}");
    assert!(!outputs.iter().any(|o| matches!(o, Output::Body(BodyCommand::MoveTo { .. }))), "{outputs:?}");
    other.handle_start(Millis(3));
    assert_eq!(drain(&mut other), vec![Output::Body(BodyCommand::Sense)]);
    other.handle_body_report(Millis(4), reading(Cell::new(0, 4)));
    let released = sent_token(&drain(&mut other)).expect("accepted once the start cell was sensed");
    assert_eq!((released.seq, released.to), (2, Rank(0)));
}

#[test]
fn stale_tokens_are_dropped() {
    let mut monitor = robot(0, 2);
    let mut other = robot(1, 2);
    monitor.handle_start(Millis(0));
    other.handle_start(Millis(0));
    other.handle_body_report(Millis(1), reading(Cell::new(0, 4)));
    monitor.handle_body_report(Millis(1), reading(Cell::new(4, 0)));
    let token = sent_token(&drain(&mut monitor)).unwrap();
    drain(&mut other);
    other.handle_peer_message(Millis(2), Rank(0), FastMessage::Token(token.clone()));
    assert!(sent_token(&drain(&mut other)).is_some());
    // The same token again: a duplicate.
    other.handle_peer_message(Millis(3), Rank(0), FastMessage::Token(token.clone()));
    let outputs = drain(&mut other);
    assert!(sent_token(&outputs).is_none());
    assert!(outputs.iter().any(|o| matches!(o, Output::Event(FastEvent::TokenDropped { .. }))));
}

#[test]
fn bad_peer_input_does_not_panic() {
    let mut monitor = robot(0, 2);
    let mut other = robot(1, 2);
    monitor.handle_start(Millis(0));
    other.handle_start(Millis(0));
    other.handle_body_report(Millis(1), reading(Cell::new(0, 4)));
    drain(&mut other);
    let mut token = Token {
        seq: 7,
        epoch: Epoch::INITIAL,
        round: 1,
        from: Rank(0),
        to: Rank(1),
        updates: vec![CellUpdate { cell: Cell::new(900, 900), state: CellState::Visited }],
        full_map: Some(vec![CellState::Visited; 3]),
        complete_by: None,
    };
    other.handle_peer_message(Millis(2), Rank(0), FastMessage::Token(token.clone()));
    let outputs = drain(&mut other);
    assert!(
        outputs.iter().any(|o| matches!(o, Output::Event(FastEvent::TokenDropped { reason, .. }) if reason.contains("wrong size"))),
        "{outputs:?}"
    );
    token.to = Rank(9);
    other.handle_peer_message(Millis(3), Rank(0), FastMessage::Token(token));
    other.handle_peer_message(
        Millis(4),
        Rank(5),
        FastMessage::BeaconResults { beacon: BeaconId { from: Rank(5), attempt: 1 }, acknowledgements: vec![] },
    );
    other.handle_peer_message(
        Millis(5),
        Rank(5),
        FastMessage::RingConfig(RingConfig {
            epoch: Epoch { number: 3, monitor: Rank(5), monitor_incarnation: Incarnation(0) },
            ring: vec![],
            resume_from: Rank(5),
            resume: TokenStamp::default(),
            flags: vec![],
            timing: TIMING,
            incarnations: vec![],
            joined: vec![],
        }),
    );
    drain(&mut other);
}

#[test]
fn counters_near_overflow_are_rejected_not_wrapped() {
    let mut other = robot(1, 2);
    other.handle_start(Millis(0));
    other.handle_body_report(Millis(1), reading(Cell::new(0, 4)));
    drain(&mut other);
    let token = Token {
        seq: u64::MAX,
        epoch: Epoch::INITIAL,
        round: u64::MAX,
        from: Rank(0),
        to: Rank(1),
        updates: vec![],
        full_map: None,
        complete_by: None,
    };
    other.handle_peer_message(Millis(2), Rank(0), FastMessage::Token(token));
    let outputs = drain(&mut other);
    assert!(sent_token(&outputs).is_none());
    assert!(outputs.iter().any(|o| matches!(o, Output::Event(FastEvent::TokenDropped { reason, .. }) if reason.contains("implausible"))));
    let config = RingConfig {
        epoch: Epoch { number: u64::MAX, monitor: Rank(0), monitor_incarnation: Incarnation(0) },
        ring: vec![Rank(0), Rank(1)],
        resume_from: Rank(1),
        resume: TokenStamp { seq: u64::MAX, round: 1 },
        flags: vec![],
        timing: TIMING,
        incarnations: vec![],
        joined: vec![],
    };
    other.handle_peer_message(Millis(3), Rank(0), FastMessage::RingConfig(config));
    assert!(sent_token(&drain(&mut other)).is_none());
    assert_eq!(other.monitor(), Rank(0));
    assert_eq!(other.ring(), &[Rank(0), Rank(1)]);
}

#[test]
fn a_team_without_rank_zero_starts_from_its_lowest_rank() {
    let config = |rank| FastConfig {
        rank: Rank(rank),
        team: vec![Rank(3), Rank(5)],
        size: GridSize { height: 5, width: 5 },
        preferred_direction: PreferredDirection::North,
        timing: TIMING,
        reselect: Reselect::OnArrival,
        path_cells: PathCells::KnownFree,
        join: None,
    };
    let mut lowest = FastRobot::new(config(3));
    assert_eq!(lowest.monitor(), Rank(3));
    lowest.handle_start(Millis(0));
    lowest.handle_body_report(Millis(1), reading(Cell::new(2, 2)));
    let token = sent_token(&drain(&mut lowest)).expect("the lowest rank generates the token");
    assert_eq!(token.to, Rank(5));
}

/// Robot 1 of two at (0,0) on the 5x5 grid, after a first token whose updates leave one
/// frontier, (0,4), four steps away; it has flagged (0,4) and stepped to (0,1). Then a second
/// token reports a new frontier (2,0), two steps from (0,1) against three to (0,4).
fn robot_offered_a_nearer_frontier(reselect: Reselect) -> FastRobot {
    let mut robot = FastRobot::new(FastConfig {
        rank: Rank(1),
        team: vec![Rank(0), Rank(1)],
        size: GridSize { height: 5, width: 5 },
        preferred_direction: PreferredDirection::North,
        timing: TIMING,
        reselect,
        path_cells: PathCells::KnownFree,
        join: None,
    });
    robot.handle_start(Millis(0));
    robot.handle_body_report(Millis(1), reading(Cell::new(0, 0)));
    drain(&mut robot);
    let updates = (0..2)
        .flat_map(|row| (0..5).map(move |col| Cell::new(row, col)))
        .map(|cell| CellUpdate { cell, state: if cell == Cell::new(0, 4) { CellState::Frontier } else { CellState::Visited } })
        .collect();
    let token = |seq, round, updates| Token {
        seq,
        epoch: Epoch::INITIAL,
        round,
        from: Rank(0),
        to: Rank(1),
        updates,
        full_map: None,
        complete_by: None,
    };
    robot.handle_peer_message(Millis(2), Rank(0), FastMessage::Token(token(1, 1, updates)));
    let outputs = drain(&mut robot);
    assert!(outputs.contains(&Output::Body(BodyCommand::MoveTo { cell: Cell::new(0, 1), round: 1 })), "{outputs:?}");
    assert_eq!(robot.target(), Some(Cell::new(0, 4)));
    robot.handle_body_report(Millis(3), reading(Cell::new(0, 1)));
    drain(&mut robot);
    let nearer = vec![CellUpdate { cell: Cell::new(2, 0), state: CellState::Frontier }];
    robot.handle_peer_message(Millis(4), Rank(0), FastMessage::Token(token(3, 2, nearer)));
    drain(&mut robot);
    robot
}

#[test]
fn re_selecting_every_section_moves_the_target_to_a_nearer_frontier() {
    // Keeping the target until arrival (the default) ignores the nearer frontier.
    let keeps = robot_offered_a_nearer_frontier(Reselect::OnArrival);
    assert_eq!(keeps.target(), Some(Cell::new(0, 4)));
    assert_eq!(keeps.map().state(Cell::new(2, 0)), CellState::Frontier);
    // Algorithm 5.2 line 16 as printed selects again and hands (0,4) back.
    let moves = robot_offered_a_nearer_frontier(Reselect::EverySection);
    assert_eq!(moves.target(), Some(Cell::new(2, 0)));
    assert_eq!(moves.map().state(Cell::new(2, 0)), CellState::Flagged(Rank(1)));
    assert_eq!(moves.map().state(Cell::new(0, 4)), CellState::Frontier);
}

/// The join rule on one member by hand: a rank taken for dead announces a newer incarnation,
/// which ends its exclusion; a beacon of the old incarnation is then ignored, one of the new is
/// answered with the new incarnation; a joiner takes no token and is not made a member by a
/// configuration that lists its old incarnation.
#[test]
fn a_newer_incarnation_ends_the_exclusion_and_the_old_ones_messages_stay_rejected() {
    let mut member = robot(0, 3);
    member.handle_start(Millis(0));
    member.handle_body_report(Millis(1), reading(Cell::new(2, 2)));
    drain(&mut member);
    member.handle_peer_down(Millis(2), Rank(2), None);
    drain(&mut member);
    let beacon = |attempt, incarnation| FastMessage::Beacon {
        beacon: BeaconId { from: Rank(2), attempt },
        incarnation: Incarnation(incarnation),
        epoch: Epoch::INITIAL,
    };
    member.handle_peer_message(Millis(3), Rank(2), FastMessage::Join { incarnation: Incarnation(1) });
    drain(&mut member);
    member.handle_peer_message(Millis(4), Rank(2), beacon(7, 0));
    assert!(
        drain(&mut member).iter().all(|o| !matches!(o, Output::Send { message: FastMessage::Acknowledgement(_), .. })),
        "an old incarnation's beacon is answered"
    );
    member.handle_peer_message(Millis(5), Rank(2), beacon(1, 1));
    let answered = drain(&mut member).iter().any(|o| matches!(o, Output::Send { to: Rank(2), message: FastMessage::Acknowledgement(a) } if a.incarnation == Incarnation(0) && !a.needs_map));
    assert!(answered, "the new incarnation's beacon is answered");

    let mut joiner = FastRobot::new(FastConfig { join: Some(Incarnation(1)), ..robot(2, 3).config.clone() });
    joiner.handle_start(Millis(0));
    joiner.handle_body_report(Millis(1), reading(Cell::new(4, 4)));
    let outputs = drain(&mut joiner);
    assert!(outputs.contains(&Output::Event(FastEvent::JoinAnnounced { incarnation: Incarnation(1) })));
    assert_eq!(outputs.iter().filter(|o| matches!(o, Output::Send { message: FastMessage::Join { .. }, .. })).count(), 2);
    assert!(sent_token(&outputs).is_none(), "a joiner never forms the initial token");
    let token =
        Token { seq: 5, epoch: Epoch::INITIAL, round: 1, from: Rank(1), to: Rank(2), updates: vec![], full_map: None, complete_by: None };
    joiner.handle_peer_message(Millis(2), Rank(1), FastMessage::Token(token));
    assert!(drain(&mut joiner).iter().any(|o| matches!(o, Output::Event(FastEvent::TokenDropped { .. }))));
    let old = RingConfig {
        epoch: Epoch { number: 1, monitor: Rank(0), monitor_incarnation: Incarnation(0) },
        ring: vec![Rank(0), Rank(1), Rank(2)],
        resume_from: Rank(2),
        resume: TokenStamp::default(),
        flags: vec![],
        timing: TIMING,
        incarnations: vec![(Rank(2), Incarnation(0))],
        joined: vec![],
    };
    joiner.handle_peer_message(Millis(3), Rank(0), FastMessage::RingConfig(old));
    let outputs = drain(&mut joiner);
    assert!(sent_token(&outputs).is_none() && !joiner.is_excluded(), "{outputs:?}");
}

/// The supervisor's notice of a dead process and the announcement of the rank's next
/// incarnation come by different routes: a notice naming the old incarnation that arrives after
/// the new one's `Join` must not shut the new one out (found by the live soak, seed 155), while
/// a notice naming no incarnation, or the newest one, still excludes the rank.
#[test]
fn a_late_notice_of_a_replaced_incarnation_leaves_the_new_one_in() {
    let beacon = FastMessage::Beacon { beacon: BeaconId { from: Rank(2), attempt: 1 }, incarnation: Incarnation(1), epoch: Epoch::INITIAL };
    let answers =
        |outputs: &[Output]| outputs.iter().any(|o| matches!(o, Output::Send { to: Rank(2), message: FastMessage::Acknowledgement(_) }));
    for (notice, excluded) in [(Some(Incarnation(0)), false), (Some(Incarnation(1)), true), (None, true)] {
        let mut member = robot(0, 3);
        member.handle_start(Millis(0));
        member.handle_body_report(Millis(1), reading(Cell::new(2, 2)));
        drain(&mut member);
        member.handle_peer_message(Millis(2), Rank(2), FastMessage::Join { incarnation: Incarnation(1) });
        drain(&mut member);
        member.handle_peer_down(Millis(3), Rank(2), notice);
        drain(&mut member);
        member.handle_peer_message(Millis(4), Rank(2), beacon.clone());
        assert_eq!(answers(&drain(&mut member)), !excluded, "notice {notice:?}");
    }
}

/// A member that took rank 2's first incarnation for dead, and never heard the second one's
/// `Join` (lost, or cut off), acts on that incarnation's token once a configuration lists it:
/// the monitor took it in. A configuration listing the very incarnation taken for dead does not
/// end the exclusion (fault search seed 2625: the member ignored every token of the new
/// incarnation and the ring stalled).
#[test]
fn a_configuration_listing_a_newer_incarnation_ends_the_exclusion_of_the_old_one() {
    for (listed, acted_on) in [(Incarnation(1), true), (Incarnation(0), false)] {
        let mut member = robot(1, 3);
        member.handle_start(Millis(0));
        member.handle_body_report(Millis(1), reading(Cell::new(0, 4)));
        drain(&mut member);
        member.handle_peer_down(Millis(2), Rank(2), Some(Incarnation(0)));
        drain(&mut member);
        let config = RingConfig {
            epoch: Epoch { number: 1, monitor: Rank(0), monitor_incarnation: Incarnation(0) },
            ring: vec![Rank(0), Rank(1), Rank(2)],
            resume_from: Rank(0),
            resume: TokenStamp { seq: 5, round: 2 },
            flags: vec![],
            timing: TIMING,
            incarnations: vec![(Rank(0), Incarnation(0)), (Rank(1), Incarnation(0)), (Rank(2), listed)],
            joined: vec![Rank(2)],
        };
        member.handle_peer_message(Millis(4), Rank(0), FastMessage::RingConfig(config));
        drain(&mut member);
        let token = Token {
            seq: 9,
            epoch: Epoch { number: 1, monitor: Rank(0), monitor_incarnation: Incarnation(0) },
            round: 3,
            from: Rank(2),
            to: Rank(1),
            updates: vec![],
            full_map: None,
            complete_by: None,
        };
        member.handle_peer_message(Millis(5), Rank(2), FastMessage::Token(token));
        let passed = sent_token(&drain(&mut member));
        assert_eq!(passed.is_some(), acted_on, "listed at {listed}: {passed:?}");
        if let Some(passed) = passed {
            assert_eq!((passed.seq, passed.to), (10, Rank(2)));
        }
    }
}

/// A split fleet merging again: rank 1 adopted one side's configuration, which left rank 0 out
/// (its monitor did not hear 0); a newer configuration lists rank 0 at the same incarnation, so
/// 0 answered that monitor and was never out. Rank 1 takes its token. Had a report of 0's death
/// excluded it instead, the listing would not end the exclusion (fault search seeds 12 333 and
/// 28 557 stalled for ever on the first case).
#[test]
fn a_configuration_listing_a_rank_another_one_left_out_ends_the_exclusion_but_not_a_reported_death() {
    let config = |number, monitor, ring: Vec<u16>| RingConfig {
        epoch: Epoch { number, monitor: Rank(monitor), monitor_incarnation: Incarnation(0) },
        ring: ring.iter().copied().map(Rank).collect(),
        resume_from: Rank(monitor),
        resume: TokenStamp { seq: 5, round: 2 },
        flags: vec![],
        timing: TIMING,
        incarnations: ring.iter().map(|r| (Rank(*r), Incarnation(0))).collect(),
        joined: vec![],
    };
    for (reported_dead, acted_on) in [(false, true), (true, false)] {
        let mut member = robot(1, 3);
        member.handle_start(Millis(0));
        member.handle_body_report(Millis(1), reading(Cell::new(0, 4)));
        drain(&mut member);
        if reported_dead {
            member.handle_peer_down(Millis(2), Rank(0), Some(Incarnation(0)));
        } else {
            member.handle_peer_message(Millis(2), Rank(2), FastMessage::RingConfig(config(1, 2, vec![1, 2])));
        }
        drain(&mut member);
        member.handle_peer_message(Millis(4), Rank(2), FastMessage::RingConfig(config(2, 2, vec![0, 1, 2])));
        drain(&mut member);
        let token = Token {
            seq: 9,
            epoch: Epoch { number: 2, monitor: Rank(2), monitor_incarnation: Incarnation(0) },
            round: 3,
            from: Rank(0),
            to: Rank(1),
            updates: vec![],
            full_map: None,
            complete_by: None,
        };
        member.handle_peer_message(Millis(5), Rank(0), FastMessage::Token(token));
        let passed = sent_token(&drain(&mut member));
        assert_eq!(passed.is_some(), acted_on, "reported dead: {reported_dead}: {passed:?}");
        if let Some(passed) = passed {
            assert_eq!((passed.seq, passed.to), (10, Rank(2)));
        }
    }
}

#[test]
fn a_respondent_learns_a_configuration_older_than_the_beacon_but_waits_for_the_ring_it_forms() {
    let mut respondent = robot(1, 3);
    respondent.handle_start(Millis(0));
    respondent.handle_body_report(Millis(1), reading(Cell::new(0, 4)));
    drain(&mut respondent);
    let config = |number, resume_from| RingConfig {
        epoch: Epoch { number, monitor: Rank(0), monitor_incarnation: Incarnation(0) },
        ring: vec![Rank(0), Rank(1), Rank(2)],
        resume_from: Rank(resume_from),
        resume: TokenStamp { seq: 5, round: 2 },
        flags: vec![],
        timing: TIMING,
        incarnations: vec![],
        joined: vec![],
    };
    // Rank 2 beacons in configuration 1, which has not reached rank 1 yet.
    let beacon = FastMessage::Beacon {
        beacon: BeaconId { from: Rank(2), attempt: 1 },
        incarnation: Incarnation(0),
        epoch: Epoch { number: 1, monitor: Rank(0), monitor_incarnation: Incarnation(0) },
    };
    respondent.handle_peer_message(Millis(2), Rank(2), beacon);
    assert!(drain(&mut respondent).iter().any(|o| matches!(o, Output::Send { to: Rank(2), message: FastMessage::Acknowledgement(_) })));
    assert_eq!(respondent.fsm_state(), FsmState::HandleTimeout);

    // Configuration 1 arrives late, naming rank 1 to resume: learned, not acted on.
    respondent.handle_peer_message(Millis(3), Rank(0), FastMessage::RingConfig(config(1, 1)));
    assert!(sent_token(&drain(&mut respondent)).is_none(), "a ring older than the awaited one does not resume");
    assert_eq!(respondent.fsm_state(), FsmState::HandleTimeout);
    let token = Token {
        seq: 6,
        epoch: Epoch { number: 1, monitor: Rank(0), monitor_incarnation: Incarnation(0) },
        round: 2,
        from: Rank(0),
        to: Rank(1),
        updates: vec![],
        full_map: None,
        complete_by: None,
    };
    respondent.handle_peer_message(Millis(4), Rank(0), FastMessage::Token(token));
    assert!(sent_token(&drain(&mut respondent)).is_none(), "no critical section while waiting for the beacon's ring");

    // The beacon round's configuration (2) ends the wait.
    respondent.handle_peer_message(Millis(5), Rank(0), FastMessage::RingConfig(config(2, 1)));
    let resumed = sent_token(&drain(&mut respondent)).expect("the respondent named to resume sends the map on");
    assert_eq!((resumed.epoch.number, resumed.to), (2, Rank(2)));
    assert!(resumed.full_map.is_some());
}
