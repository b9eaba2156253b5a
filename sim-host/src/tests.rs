use super::*;

fn setup(rows: &[&str], starts: &[Cell]) -> SimulationSetup {
    SimulationSetup {
        terrain: Terrain::from_rows("test", rows).unwrap(),
        starts: starts.to_vec(),
        preferred_direction: PreferredDirection::North,
        timing: FastTiming { token_timeout_ms: 500, beacon_timeout_ms: 100 },
        message_latency_ms: 1,
        move_ms: 10,
        token_hold_ms: 0,
        faults: FaultSchedule::default(),
        max_iterations: 10_000,
        max_virtual_ms: 10_000_000,
    }
}

const ROOMS: [&str; 8] = ["..........", "..........", "....@.....", "....@.....", "....@.....", "....@.....", "..........", ".........."];

#[test]
fn a_single_robot_covers_a_small_map() {
    let outcome = simulate(&setup(&ROOMS, &[Cell::new(7, 0)])).unwrap();
    assert_eq!(outcome.end, EndReason::Completed);
    assert_eq!(outcome.truth.cells_unvisited(), 0);
    assert!(outcome.truth.completed_at_round.unwrap() >= 75);
}

#[test]
fn a_team_covers_and_is_deterministic() {
    let s = setup(&ROOMS, &[Cell::new(7, 0), Cell::new(0, 9), Cell::new(3, 3)]);
    let a = simulate(&s).unwrap();
    let b = simulate(&s).unwrap();
    assert_eq!(a.end, EndReason::Completed);
    assert_eq!(a.trace, b.trace);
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
}
