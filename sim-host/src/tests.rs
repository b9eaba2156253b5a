use super::*;
use checks::{check_mutual_exclusion, check_token_bound};
use coord::coverage::fast::FastEvent;
use proptest::prelude::*;

fn setup(rows: &[&str], starts: &[Cell]) -> SimulationSetup {
    SimulationSetup {
        timing: FastTiming { token_timeout_ms: 500, beacon_timeout_ms: 100 },
        move_ms: 10,
        max_iterations: 10_000,
        max_virtual_ms: 10_000_000,
        ..SimulationSetup::for_algorithm(Algorithm::Fast, Terrain::from_rows("test", rows).unwrap(), starts.to_vec())
    }
}

const ROOMS: [&str; 8] = ["..........", "..........", "....@.....", "....@.....", "....@.....", "....@.....", "..........", ".........."];

fn count(trace: &[TraceRecord], pred: impl Fn(&TraceEvent) -> bool) -> usize {
    trace.iter().filter(|r| pred(&r.event)).count()
}

#[test]
fn a_single_robot_covers_a_small_map() {
    let outcome = simulate(&setup(&ROOMS, &[Cell::new(7, 0)])).unwrap();
    assert_eq!(outcome.end, EndReason::Completed);
    assert_eq!(outcome.truth.cells_unvisited(), 0);
    // 76 free cells, one robot, one new cell per iteration at best.
    assert!(outcome.truth.completed_at_round.unwrap() >= 75);
}

#[test]
fn a_team_covers_and_is_deterministic() {
    let s = setup(&ROOMS, &[Cell::new(7, 0), Cell::new(0, 9), Cell::new(3, 3)]);
    let a = simulate(&s).unwrap();
    let b = simulate(&s).unwrap();
    assert_eq!(a.end, EndReason::Completed);
    assert_eq!(a.trace, b.trace);
    check_mutual_exclusion(&a.trace).unwrap();
    check_token_bound(&a.trace, 3).unwrap();
}

#[test]
fn the_token_stays_within_nine_cells_per_robot_on_a_large_map() {
    let rows: Vec<String> = (0..40).map(|r| (0..40).map(|c| if (r * 7 + c * 3) % 23 == 0 { '@' } else { '.' }).collect()).collect();
    let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
    let starts = [Cell::new(1, 1), Cell::new(38, 38), Cell::new(1, 38), Cell::new(38, 2), Cell::new(20, 20), Cell::new(10, 30)];
    let outcome = simulate(&setup(&rows, &starts)).unwrap();
    assert_eq!(outcome.end, EndReason::Completed);
    check_token_bound(&outcome.trace, starts.len()).unwrap();
    // The bound is about content, not map size: the largest token is far below the map's 1600 cells.
    let largest = outcome
        .trace
        .iter()
        .filter_map(|r| match &r.event {
            TraceEvent::Fast(FastEvent::TokenReleased { updates, full_map: false, .. }) => Some(*updates),
            _ => None,
        })
        .max()
        .unwrap();
    assert!(largest <= 9 * starts.len() + 9, "largest token carried {largest} updates");
}

#[test]
fn killing_robots_still_completes() {
    let mut s = setup(&ROOMS, &[Cell::new(7, 0), Cell::new(0, 9), Cell::new(3, 3), Cell::new(7, 9)]);
    s.faults.kills = vec![
        Kill { rank: Rank(0), at_iteration: 3, while_holding_token: false },
        Kill { rank: Rank(2), at_iteration: 5, while_holding_token: true },
    ];
    let outcome = simulate(&s).unwrap();
    assert_eq!(outcome.end, EndReason::Completed, "{:?}", outcome.truth);
    let (failures, recoveries) = recovery_times(&outcome.trace);
    assert_eq!(failures.len(), 2);
    assert!(recoveries.iter().all(Option::is_some), "{recoveries:?}");
    check_mutual_exclusion(&outcome.trace).unwrap();
    // The monitor died, so some survivor formed a ring without it.
    assert!(count(&outcome.trace, |e| matches!(e, TraceEvent::Fast(FastEvent::RingFormed { ring, .. }) if !ring.contains(&Rank(0)))) >= 1);
}

#[test]
fn the_supervisor_signal_recovers_within_milliseconds_and_decides_the_same() {
    let mut s = setup(&ROOMS, &[Cell::new(7, 0), Cell::new(0, 9), Cell::new(3, 3), Cell::new(7, 9)]);
    s.faults.kills = vec![
        Kill { rank: Rank(0), at_iteration: 3, while_holding_token: false },
        Kill { rank: Rank(2), at_iteration: 5, while_holding_token: true },
    ];
    let timeouts_only = simulate(&s).unwrap();
    s.peer_down_after_ms = Some(1);
    let signalled = simulate(&s).unwrap();
    assert_eq!(signalled.end, EndReason::Completed, "{:?}", signalled.truth);
    check_mutual_exclusion(&signalled.trace).unwrap();
    let (_, slow) = recovery_times(&timeouts_only.trace);
    let (failures, fast) = recovery_times(&signalled.trace);
    assert_eq!(failures.len(), 2);
    for (slow, fast) in slow.iter().zip(&fast) {
        let (Some(slow), Some(fast)) = (slow, fast) else { panic!("a failure without recovery: {slow:?} {fast:?}") };
        // τ1 is 500 ms here; with the signal a recovery is a beacon round of 1 ms messages.
        assert!(*fast < 50, "recovery took {fast} ms with the signal ({slow} ms without)");
        assert!(*slow >= 100, "without the signal the token timeout is waited for ({slow} ms)");
    }
    // The signal changes when the ring re-forms, not what the robots decide.
    assert_eq!(signalled.truth.total_moves, timeouts_only.truth.total_moves);
    assert_eq!(signalled.truth.redundant_moves, timeouts_only.truth.redundant_moves);
    assert_eq!(signalled.truth.completed_at_round, timeouts_only.truth.completed_at_round);
}

#[test]
fn all_but_one_robot_can_die() {
    let mut s = setup(&ROOMS, &[Cell::new(7, 0), Cell::new(0, 9), Cell::new(3, 3), Cell::new(7, 9)]);
    s.faults.kills = (0..3).map(|r| Kill { rank: Rank(r), at_iteration: 2, while_holding_token: false }).collect();
    let outcome = simulate(&s).unwrap();
    assert_eq!(outcome.end, EndReason::Completed);
    assert_eq!(count(&outcome.trace, |e| matches!(e, TraceEvent::Host(HostEvent::Killed { .. }))), 3);
}

#[test]
fn spurious_beacons_while_everyone_lives_change_nothing() {
    let starts = [Cell::new(7, 0), Cell::new(0, 9), Cell::new(3, 3)];
    let mut calm = setup(&ROOMS, &starts);
    calm.message_latency_ms = 2;
    let calm = simulate(&calm).unwrap();
    // τ1 shorter than a token hop (latency 2 ms): robots time out although nobody failed, until
    // the false alarms have raised τ1 enough.
    let mut jumpy = setup(&ROOMS, &starts);
    jumpy.message_latency_ms = 2;
    jumpy.timing = FastTiming { token_timeout_ms: 1, beacon_timeout_ms: 50 };
    let spurious = simulate(&jumpy).unwrap();
    assert!(count(&spurious.trace, |e| matches!(e, TraceEvent::Fast(FastEvent::BeaconIssued { .. }))) > 0);
    assert_eq!(spurious.end, EndReason::Completed);
    assert_eq!(spurious.truth.completed_at_round, calm.truth.completed_at_round);
    assert_eq!(spurious.truth.total_moves, calm.truth.total_moves);
    check_mutual_exclusion(&spurious.trace).unwrap();
}

#[test]
fn the_failure_experiment_schedule_kills_until_one_is_left() {
    let rows: Vec<String> = (0..30).map(|_| ".".repeat(30)).collect();
    let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
    let mut s = setup(&rows, &[Cell::new(0, 0), Cell::new(29, 29), Cell::new(0, 29), Cell::new(29, 0)]);
    s.faults.every = Some(KillEvery { iterations: 40, seed: 7 });
    let outcome = simulate(&s).unwrap();
    assert_eq!(outcome.end, EndReason::Completed);
    let kills = count(&outcome.trace, |e| matches!(e, TraceEvent::Host(HostEvent::Killed { .. })));
    assert_eq!(kills, 3, "one robot every 40 iterations until one is left");
}

#[test]
fn delays_beyond_tau2_during_recovery_exclude_one_side_and_shorter_ones_change_nothing() {
    // Robot 2 dies holding the token; then, for one millisecond somewhere in the recovery, every
    // message is delayed. Beyond τ2 the survivors may take each other for dead and form rings
    // apart (FAST, like any protocol without a quorum, cannot tell a partition from a death):
    // then the side of the newer configuration goes on, the other learns it was left out, stops,
    // and is removed, and coverage completes. Below τ2 nobody may be taken for dead.
    let rows: Vec<String> = (0..30).map(|_| ".".repeat(30)).collect();
    let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
    let base = || {
        let mut s = setup(&rows, &[Cell::new(29, 0), Cell::new(0, 29), Cell::new(15, 15)]);
        s.timing = FastTiming { token_timeout_ms: 500, beacon_timeout_ms: 100 };
        s.faults.kills = vec![Kill { rank: Rank(2), at_iteration: 5, while_holding_token: true }];
        s
    };
    let calm = simulate(&base()).unwrap();
    let mut splits = 0;
    for window_start in 480..760 {
        for (extra_ms, may_split) in [(150, true), (60, false)] {
            let mut s = base();
            s.delays = vec![DelayWindow { from_ms: window_start, until_ms: window_start + 1, extra_ms }];
            let outcome = simulate(&s).unwrap();
            let label = format!("window at {window_start} ms, +{extra_ms} ms");
            assert_eq!(outcome.end, EndReason::Completed, "{label}");
            assert_eq!(outcome.truth.cells_unvisited(), 0, "{label}");
            let rounds = outcome.truth.completed_at_round.unwrap();
            assert!(rounds <= 2 * calm.truth.completed_at_round.unwrap(), "{label}: {rounds} iterations");
            let excluded = excluded_at(&outcome.trace);
            let last_ring = outcome.trace.iter().rev().find_map(|r| match &r.event {
                TraceEvent::Fast(FastEvent::RingFormed { ring, .. }) => Some(ring.clone()),
                _ => None,
            });
            match excluded.as_slice() {
                [] => {
                    assert_eq!(last_ring, Some(vec![Rank(0), Rank(1)]), "{label}");
                    check_mutual_exclusion(&outcome.trace).unwrap_or_else(|v| panic!("{label}: {v}"));
                }
                [(gone, at_ms)] if may_split => {
                    splits += 1;
                    let survivor = if *gone == Rank(0) { Rank(1) } else { Rank(0) };
                    assert_eq!(last_ring, Some(vec![survivor]), "{label}: the survivor's ring");
                    // After its removal nothing of the excluded robot happens any more.
                    assert!(
                        !outcome.trace.iter().any(|r| r.t_ms > *at_ms && r.rank == Some(*gone) && matches!(r.event, TraceEvent::Fast(_))),
                        "{label}: robot {gone} acted after it was removed"
                    );
                }
                other => panic!("{label}: unexpected exclusions {other:?}"),
            }
        }
    }
    // Not an assertion on the protocol, a record of how often the long delay split the fleet.
    println!("{splits} of 280 long-delay windows split the fleet; one side went on each time");
}

/// (robot, virtual ms) of every removal of a robot the others took for dead.
fn excluded_at(trace: &[TraceRecord]) -> Vec<(Rank, u64)> {
    trace
        .iter()
        .filter_map(|r| match (r.rank, &r.event) {
            (Some(rank), TraceEvent::Host(HostEvent::Excluded { .. })) => Some((rank, r.t_ms)),
            _ => None,
        })
        .collect()
}

/// A ROOMS setup from generated start cells (those on the wall dropped) and kills (those of
/// ranks beyond the team dropped); `None` if no start cell is left.
fn rooms_with(starts: &[(u16, u16)], kills: &[(u16, u64, bool)]) -> Option<SimulationSetup> {
    let starts: Vec<Cell> = starts.iter().map(|(r, c)| Cell::new(*r, *c)).filter(|c| !(2..6).contains(&c.row) || c.col != 4).collect();
    if starts.is_empty() {
        return None;
    }
    let mut s = setup(&ROOMS, &starts);
    s.faults.kills = kills
        .iter()
        .filter(|(r, _, _)| usize::from(*r) < starts.len())
        .map(|(r, at, holding)| Kill { rank: Rank(*r), at_iteration: *at, while_holding_token: *holding })
        .collect();
    Some(s)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// Whatever the starts, the team size and the kills, coverage completes, no two robots hold
    /// the same frontier, and the same setup replays identically.
    #[test]
    fn coverage_completes_with_mutual_exclusion(
        starts in proptest::collection::vec((0u16..8, 0u16..10), 1..6),
        kills in proptest::collection::vec((0u16..6, 1u64..30, any::<bool>()), 0..3),
    ) {
        let Some(s) = rooms_with(&starts, &kills) else {
            return Err(proptest::test_runner::TestCaseError::reject("every start cell was on the wall"));
        };
        let outcome = simulate(&s).unwrap();
        prop_assert_eq!(outcome.end, EndReason::Completed);
        prop_assert_eq!(outcome.truth.cells_unvisited(), 0);
        prop_assert!(check_mutual_exclusion(&outcome.trace).is_ok(), "{:?}", check_mutual_exclusion(&outcome.trace));
        let again = simulate(&s).unwrap();
        prop_assert_eq!(again.trace, outcome.trace);
    }

    /// The same with random message latency, step time and token hold, and τ1/τ2 chosen as
    /// eqs. 5.4 and 5.5 intend (τ1 at least a token lap plus a move, τ2 above a round trip).
    #[test]
    fn coverage_completes_with_mutual_exclusion_under_any_sane_timing(
        starts in proptest::collection::vec((0u16..8, 0u16..10), 1..6),
        kills in proptest::collection::vec((0u16..6, 1u64..30, any::<bool>()), 0..4),
        latency in 1u64..6,
        move_ms in 1u64..30,
        hold in 0u64..5,
        slack in 0u64..200,
    ) {
        let Some(mut s) = rooms_with(&starts, &kills) else {
            return Err(proptest::test_runner::TestCaseError::reject("every start cell was on the wall"));
        };
        s.message_latency_ms = latency;
        s.move_ms = move_ms;
        s.token_hold_ms = hold;
        let lap = s.starts.len() as u64 * (latency + hold) + move_ms;
        let tau2 = 2 * latency + 1 + slack % 20;
        s.timing = FastTiming { token_timeout_ms: lap + slack + 2 * tau2, beacon_timeout_ms: tau2 };
        let outcome = simulate(&s).unwrap();
        prop_assert_eq!(outcome.end, EndReason::Completed);
        prop_assert!(check_mutual_exclusion(&outcome.trace).is_ok(), "{:?}", check_mutual_exclusion(&outcome.trace));
    }
}

/// A freeze of `ms` of robot 1 at iteration 4, holding the token or not.
fn frozen(ms: u64, holding_token: bool) -> SimulationOutcome {
    frozen_on(&ROOMS, ms, holding_token)
}

fn frozen_on(rows: &[&str], ms: u64, holding_token: bool) -> SimulationOutcome {
    let mut s = setup(rows, &[Cell::new(7, 0), Cell::new(0, 9), Cell::new(3, 3)]);
    s.faults.freezes = vec![Freeze { rank: Rank(1), at: Moment::Iteration(4), while_holding_token: holding_token, duration_ms: ms }];
    simulate(&s).unwrap()
}

#[test]
fn a_freeze_shorter_than_the_timeouts_changes_no_decision() {
    let calm = simulate(&setup(&ROOMS, &[Cell::new(7, 0), Cell::new(0, 9), Cell::new(3, 3)])).unwrap();
    for holding in [false, true] {
        // τ1 = 500 ms, τ2 = 100 ms here: 60 ms frozen is a slow robot, not a dead one.
        let outcome = frozen(60, holding);
        assert_eq!(outcome.end, EndReason::Completed);
        let froze =
            count(&outcome.trace, |e| matches!(e, TraceEvent::Host(HostEvent::Frozen { holding_token, .. }) if *holding_token == holding));
        assert_eq!(froze, 1, "holding {holding}");
        assert_eq!(count(&outcome.trace, |e| matches!(e, TraceEvent::Host(HostEvent::Thawed { .. }))), 1);
        assert_eq!(count(&outcome.trace, |e| matches!(e, TraceEvent::Fast(FastEvent::BeaconIssued { .. }))), 0, "holding {holding}");
        assert_eq!(outcome.truth.total_moves, calm.truth.total_moves, "holding {holding}");
        assert_eq!(outcome.truth.completed_at_round, calm.truth.completed_at_round, "holding {holding}");
        let targets = |o: &SimulationOutcome| {
            o.trace
                .iter()
                .filter(|r| matches!(r.event, TraceEvent::Fast(FastEvent::TargetSelected { .. })))
                .map(|r| (r.rank, r.event.clone()))
                .collect::<Vec<_>>()
        };
        assert_eq!(targets(&outcome), targets(&calm), "holding {holding}: the same targets in the same order");
        // Time moved on by the freeze, nothing else did.
        assert!(outcome.virtual_ms > calm.virtual_ms);
    }
}

#[test]
fn a_robot_frozen_past_the_timeouts_comes_back_left_out_and_corrupts_nothing() {
    for holding in [false, true] {
        // Frozen 900 ms against τ1 + τ2 = 600 ms: the others re-form without it; when it thaws
        // (before the 400 cells are covered) it learns it was left out (a newer configuration
        // without it), stops and is removed.
        let rows: Vec<String> = (0..20).map(|_| ".".repeat(20)).collect();
        let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
        let outcome = frozen_on(&rows, 900, holding);
        assert_eq!(outcome.end, EndReason::Completed, "holding {holding}");
        assert_eq!(outcome.truth.cells_unvisited(), 0);
        let excluded = excluded_at(&outcome.trace);
        assert_eq!(excluded.iter().map(|(r, _)| *r).collect::<Vec<_>>(), vec![Rank(1)], "holding {holding}");
        check_mutual_exclusion(&outcome.trace).unwrap();
        search::check_one_token(&outcome.trace).unwrap();
        let ring_without = outcome
            .trace
            .iter()
            .position(|r| matches!(&r.event, TraceEvent::Fast(FastEvent::RingFormed { removed, .. }) if removed.contains(&Rank(1))))
            .expect("a ring without robot 1");
        assert!(
            !outcome.trace[ring_without..]
                .iter()
                .any(|r| matches!(&r.event, TraceEvent::Fast(FastEvent::TokenAccepted { from, .. }) if *from == Rank(1))),
            "holding {holding}: a token of the frozen robot was accepted after the ring that left it out"
        );
        let thawed = outcome.trace.iter().position(|r| matches!(r.event, TraceEvent::Host(HostEvent::Thawed { .. }))).unwrap();
        assert!(thawed > ring_without, "it thawed after the others had re-formed");
    }
}

#[test]
fn a_frozen_robots_inputs_wait_and_its_body_finishes_its_step() {
    // Frozen right after it starts a step: the world completes the step at its time, the reading
    // waits for the thaw, and the run completes as if the robot had been slow.
    let outcome = frozen(60, false);
    let frozen_at = outcome.trace.iter().find(|r| matches!(r.event, TraceEvent::Host(HostEvent::Frozen { .. }))).unwrap().t_ms;
    let thawed_at = outcome.trace.iter().find(|r| matches!(r.event, TraceEvent::Host(HostEvent::Thawed { .. }))).unwrap().t_ms;
    assert_eq!(thawed_at, frozen_at + 60);
    assert!(!outcome
        .trace
        .iter()
        .any(|r| r.rank == Some(Rank(1)) && r.t_ms > frozen_at && r.t_ms < thawed_at && matches!(r.event, TraceEvent::Fast(_))));
}

#[test]
fn timed_kills_and_network_windows_apply_on_the_simulated_host() {
    use coord::host::network::NetworkWindow;
    let mut s = setup(&ROOMS, &[Cell::new(7, 0), Cell::new(0, 9), Cell::new(3, 3)]);
    s.faults.timed_kills = vec![TimedKill { rank: Rank(2), at_ms: 150 }];
    s.network.windows =
        vec![NetworkWindow { from_ms: 50, until_ms: 400, duplicate: 0.5, reorder_ms: 3, delay_ms: 2, ..NetworkWindow::default() }];
    let outcome = simulate(&s).unwrap();
    assert_eq!(outcome.end, EndReason::Completed);
    let kill = outcome.trace.iter().find(|r| matches!(r.event, TraceEvent::Host(HostEvent::Killed { .. }))).unwrap();
    assert_eq!((kill.rank, kill.t_ms), (Some(Rank(2)), 150));
    let effect = outcome.network[0].1;
    assert!(effect.messages > 0 && effect.duplicated > 0 && effect.reordered == effect.messages, "{effect:?}");
    check_mutual_exclusion(&outcome.trace).unwrap();
    search::check_one_token(&outcome.trace).unwrap();
    assert_eq!(simulate(&s).unwrap().trace, outcome.trace, "seeded: the same run again");
}

#[test]
fn a_monitor_boxed_in_at_its_start_does_not_end_the_mission_in_the_first_iteration() {
    // Found by the fault search (seed 733): rank 0's start cell has no legal step (its only free
    // neighbour is diagonal past two walls), so in iteration 1, before the token had carried the
    // others' first sensing, it saw no reachable frontier and declared coverage complete.
    let rows = [".@....", "@.....", "......", "......"];
    let outcome = simulate(&setup(&rows, &[Cell::new(0, 0), Cell::new(3, 5), Cell::new(2, 2)])).unwrap();
    assert_eq!(outcome.end, EndReason::Completed, "{:?}", outcome.truth);
    assert!(outcome.last_round >= 2);
}

#[test]
fn a_lone_survivor_walled_in_ends_instead_of_circling_forever() {
    // Found by the fault search (seed 908): the survivor's pocket is covered, the rest of the map
    // could only be reached by the robot that died; the old rule saw frontiers reachable from
    // the dead robot's visited cells and passed the token to itself until the iteration cap.
    let rows = ["......@..", "......@..", "......@..", "......@..", "......@.."];
    let mut s = setup(&rows, &[Cell::new(0, 8), Cell::new(2, 2)]);
    s.faults.kills = vec![Kill { rank: Rank(1), at_iteration: 3, while_holding_token: false }];
    let outcome = simulate(&s).unwrap();
    assert_eq!(outcome.end, EndReason::Stalled, "{:?}", outcome.truth);
    assert_eq!(outcome.unvisited_within_reach, 0);
    assert!(outcome.last_round < 100, "finished at iteration {}", outcome.last_round);
}

/// CAC's `planner_latency = "zero"` (its central link without delay): every allocation is
/// computed the instant the last map report is sent and adopted the instant it is computed,
/// where with the host's latency each of those costs one message delay.
#[test]
fn a_zero_latency_planner_link_costs_cac_no_time_between_cycles() {
    use coord::coverage::cac::CycleStage;
    use coord::coverage::node::CoverageEvent;
    let run = |central_latency_ms| {
        let setup = SimulationSetup {
            algorithm: Algorithm::Cac,
            message_latency_ms: 3,
            central_latency_ms,
            ..setup(&ROOMS, &[Cell::new(7, 0), Cell::new(0, 9)])
        };
        let outcome = simulate(&setup).unwrap();
        assert_eq!(outcome.end, EndReason::Completed);
        let at = |want: CycleStage| -> Vec<(u64, u64)> {
            outcome
                .trace
                .iter()
                .filter_map(|r| match &r.event {
                    TraceEvent::Coverage(CoverageEvent::Cycle { activation, stage }) if *stage == want => Some((*activation, r.t_ms)),
                    _ => None,
                })
                .collect()
        };
        let plans: Vec<u64> = outcome
            .trace
            .iter()
            .filter(|r| matches!(r.event, TraceEvent::Coverage(CoverageEvent::PlanComputed { .. })))
            .map(|r| r.t_ms)
            .collect();
        // For each cycle after the first: the delay from the last map report to the plan, and
        // from the plan to the last robot adopting it.
        let (maps, adopted) = (at(CycleStage::MapSent), at(CycleStage::Allocated));
        let mut gaps = Vec::new();
        for (index, plan) in plans.iter().enumerate() {
            let activation = index as u64 + 1;
            let last_map = maps.iter().filter(|(a, _)| *a + 1 == activation).map(|(_, t)| *t).max().unwrap();
            let last_adopted = adopted.iter().filter(|(a, _)| *a == activation).map(|(_, t)| *t).max().unwrap();
            gaps.push((plan - last_map, last_adopted - plan));
        }
        assert!(gaps.len() >= 2, "several cycles: {gaps:?}");
        gaps
    };
    assert!(run(Some(0)).iter().all(|gap| *gap == (0, 0)));
    assert!(run(None).iter().all(|gap| *gap == (3, 3)));
}

/// A restart scenario on the rooms map with four robots, checked for everything the fault search
/// checks: coverage complete, no two robots on one target, one token per sequence number, no
/// visited cell forgotten. Returns the trace.
fn restarted(restarts: &[(u16, Moment)], peer_down_after_ms: Option<u64>) -> Vec<TraceRecord> {
    let mut s = setup(&ROOMS, &[Cell::new(7, 0), Cell::new(0, 9), Cell::new(3, 3), Cell::new(7, 9)]);
    s.faults.restarts = restarts.iter().map(|(rank, at)| Restart { rank: Rank(*rank), at: *at }).collect();
    s.watch_knowledge = true;
    s.peer_down_after_ms = peer_down_after_ms;
    let outcome = simulate(&s).unwrap();
    assert_eq!(outcome.end, EndReason::Completed, "{:?}", outcome.truth);
    assert_eq!(outcome.truth.cells_unvisited(), 0);
    assert!(outcome.forgotten.is_empty(), "{:?}", outcome.forgotten);
    check_mutual_exclusion(&outcome.trace).unwrap();
    search::check_one_token(&outcome.trace).unwrap();
    assert_eq!(count(&outcome.trace, |e| matches!(e, TraceEvent::Host(HostEvent::Restarted { .. }))), restarts.len());
    outcome.trace
}

/// The incarnations a robot was admitted at, from the monitors' `robots_admitted` records.
fn admitted(trace: &[TraceRecord], rank: u16) -> Vec<Incarnation> {
    trace
        .iter()
        .filter_map(|r| match &r.event {
            TraceEvent::Fast(FastEvent::RobotsAdmitted { admitted, .. }) => {
                admitted.iter().find(|(a, _)| *a == Rank(rank)).map(|(_, i)| *i)
            }
            _ => None,
        })
        .collect()
}

/// After its (last) restart, whether robot `rank` took the token, selected a target and moved.
fn covers_after_restart(trace: &[TraceRecord], rank: u16) -> bool {
    let Some(at) =
        trace.iter().rposition(|r| r.rank == Some(Rank(rank)) && matches!(r.event, TraceEvent::Host(HostEvent::Restarted { .. })))
    else {
        return false;
    };
    let later = &trace[at..];
    let mine = |pred: &dyn Fn(&TraceEvent) -> bool| later.iter().any(|r| r.rank == Some(Rank(rank)) && pred(&r.event));
    mine(&|e| matches!(e, TraceEvent::Fast(FastEvent::TokenAccepted { .. })))
        && mine(&|e| matches!(e, TraceEvent::Fast(FastEvent::TargetSelected { cell: Some(_), .. })))
        && mine(&|e| matches!(e, TraceEvent::Host(HostEvent::Moved { .. })))
}

#[test]
fn a_restarted_robot_joins_receives_the_map_and_covers() {
    let trace = restarted(&[(2, Moment::Iteration(4))], None);
    assert_eq!(admitted(&trace, 2), vec![Incarnation(1)]);
    assert!(covers_after_restart(&trace, 2));
    // Its first token in the ring that took it in carried the whole map.
    let joined_at = trace.iter().position(|r| matches!(&r.event, TraceEvent::Fast(FastEvent::RobotsAdmitted { .. }))).unwrap();
    let first = trace[joined_at..]
        .iter()
        .find_map(|r| match &r.event {
            TraceEvent::Fast(FastEvent::TokenReleased { to: Rank(2), full_map, .. }) => Some(*full_map),
            _ => None,
        })
        .unwrap();
    assert!(first, "the first token to the joined robot carries the whole map");
}

/// How a restarted robot was taken in: `Some(true)` by the monitor's splice at its token pass
/// (no beacon since the restart; the ring formed by the monitor, resuming from itself, removing
/// nobody), `Some(false)` by a re-formation (a beacon round), `None` never.
fn spliced(trace: &[TraceRecord]) -> Option<bool> {
    let restart = trace.iter().position(|r| matches!(r.event, TraceEvent::Host(HostEvent::Restarted { .. })))?;
    let admitted = restart + trace[restart..].iter().position(|r| matches!(r.event, TraceEvent::Fast(FastEvent::RobotsAdmitted { .. })))?;
    let beacons = trace[restart..admitted].iter().any(|r| matches!(r.event, TraceEvent::Fast(FastEvent::BeaconIssued { .. })));
    let by_monitor = trace[restart..admitted].iter().rev().find_map(|r| match &r.event {
        TraceEvent::Fast(FastEvent::RingFormed { removed, resume_from, .. }) => Some(removed.is_empty() && Some(*resume_from) == r.rank),
        _ => None,
    })?;
    Some(by_monitor && !beacons)
}

/// Both ways in happen, and both keep every invariant: robot 1 restarted at each of 60
/// consecutive world milliseconds is taken in by the monitor's splice when its announcement
/// reaches the monitor before the token reaches its old incarnation, and by a re-formation when
/// the token was lost to it first.
#[test]
fn a_joiner_is_spliced_in_at_the_token_pass_or_taken_in_by_a_re_formation() {
    let ways: Vec<Option<bool>> = (100..160).map(|ms| spliced(&restarted(&[(1, Moment::WorldMs(ms))], None))).collect();
    assert!(ways.iter().all(Option::is_some), "{ways:?}");
    assert!(ways.contains(&Some(true)) && ways.contains(&Some(false)), "{ways:?}");
}

#[test]
fn a_robot_restarted_several_times_joins_each_time() {
    let trace = restarted(&[(1, Moment::Iteration(3)), (1, Moment::Iteration(9)), (1, Moment::Iteration(15))], None);
    assert_eq!(admitted(&trace, 1), vec![Incarnation(1), Incarnation(2), Incarnation(3)]);
    assert!(covers_after_restart(&trace, 1));
}

#[test]
fn a_restarted_monitor_does_not_take_the_monitor_role_back() {
    let trace = restarted(&[(0, Moment::Iteration(4))], None);
    assert_eq!(admitted(&trace, 0), vec![Incarnation(1)]);
    assert!(covers_after_restart(&trace, 0));
    // Every configuration formed after the restart has another monitor than rank 0.
    let restart = trace.iter().position(|r| matches!(r.event, TraceEvent::Host(HostEvent::Restarted { .. }))).unwrap();
    let monitors: Vec<Rank> = trace[restart..]
        .iter()
        .filter(|r| matches!(r.event, TraceEvent::Fast(FastEvent::RingFormed { .. })))
        .filter_map(|r| r.rank)
        .collect();
    assert!(!monitors.is_empty() && !monitors.contains(&Rank(0)), "{monitors:?}");
}

#[test]
fn restarts_at_world_times_and_with_a_failure_detector_complete() {
    // Rank 0 twice (the second time a member, no longer the monitor) and rank 3 with it.
    restarted(&[(0, Moment::WorldMs(100)), (3, Moment::WorldMs(100)), (0, Moment::Iteration(14))], Some(2));
    restarted(&[(1, Moment::Iteration(2)), (2, Moment::Iteration(2))], Some(5));
}

/// The supervisor's notice of a restarted robot's old process reaches the survivors well after
/// the new incarnation has announced itself (as the live soak saw, seed 155): the notice names
/// the old incarnation, so it does not shut the new one out: the new one is never left out, and
/// covers.
#[test]
fn a_death_notice_that_arrives_after_the_new_incarnation_spoke_leaves_it_in() {
    for rank in [1, 2] {
        let trace = restarted(&[(rank, Moment::Iteration(4))], Some(40));
        let restart = trace.iter().position(|r| matches!(r.event, TraceEvent::Host(HostEvent::Restarted { .. }))).unwrap();
        let join = trace[restart..].iter().find(|r| matches!(r.event, TraceEvent::Fast(FastEvent::JoinAnnounced { .. }))).unwrap();
        assert!(join.t_ms < trace[restart].t_ms + 40, "the announcement comes before the notice");
        assert_eq!(admitted(&trace, rank), vec![Incarnation(1)]);
        assert!(covers_after_restart(&trace, rank), "rank {rank}");
        let left_out =
            trace[restart..].iter().any(|r| r.rank == Some(Rank(rank)) && matches!(r.event, TraceEvent::Fast(FastEvent::Excluded { .. })));
        assert!(!left_out, "rank {rank}'s new incarnation was left out");
    }
}

#[test]
fn runs_without_restarts_never_mention_incarnations() {
    let s = setup(&ROOMS, &[Cell::new(7, 0), Cell::new(0, 9), Cell::new(3, 3)]);
    let outcome = simulate(&s).unwrap();
    assert_eq!(
        count(&outcome.trace, |e| matches!(e, TraceEvent::Fast(FastEvent::JoinAnnounced { .. } | FastEvent::RobotsAdmitted { .. }))),
        0
    );
}
