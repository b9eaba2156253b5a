use super::*;

fn setup(rank: usize, team: usize) -> PartitionSetup {
    PartitionSetup { rank, team, height: 3, width: 5, dispersion: DispersionParams::default() }
}

fn drain(robot: &mut PartitionRobot) -> Vec<Output<PartitionFamily>> {
    std::iter::from_fn(|| robot.poll_output()).collect()
}

#[test]
fn runs_round_trip_and_merge_consecutive_cells() {
    let runs = CellRuns::from_sorted(&[1, 2, 3, 7, 9, 10]);
    assert_eq!(runs.0, vec![(1, 3), (7, 1), (9, 2)]);
    assert_eq!(runs.cells().collect::<Vec<_>>(), vec![1, 2, 3, 7, 9, 10]);
    assert_eq!(runs.len(), 6);
    assert_eq!(runs.first(), Some(1));
    assert!(CellRuns::from_sorted(&[]).is_empty());
}

#[test]
fn a_sensing_is_answered_with_the_dispersion_rule() {
    let mut robot = PartitionRobot::new(setup(0, 2)).unwrap();
    let sensing = sensing_from_parts([Some(0.3); SENSOR_COUNT], &[(1, [0.5, 0.0])]);
    let velocity = Displacement::new(0.1, 0.0);
    robot.handle(Millis(0), Input::Observation(PartitionObservation::Sensed { step: 4, sensing: sensing.clone(), velocity }));
    let expected = dispersion_step(0, velocity, &sensing, &DispersionParams::default());
    match drain(&mut robot).as_slice() {
        [Output::Command(PartitionCommand::Velocity { step: 4, velocity })] => assert_eq!(*velocity, expected),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_call_for_bids_waits_for_the_awards_sent_before_it() {
    // Robot 1 of 3 owns cell 0 (row 0, col 0); robot 2 calls for cell 2 and says robot 1 must
    // first take one award (robot 0's award of cell 1, still in flight).
    let mut robot = PartitionRobot::new(setup(1, 3)).unwrap();
    robot.handle(Millis(0), Input::Observation(PartitionObservation::Placed { cell: 0, steps: 0, absent: Vec::new() }));
    for (rank, cell) in [(0, 6), (2, 8)] {
        robot.handle(Millis(0), Input::Message { from: NodeId::Robot(Rank(rank)), message: PartitionMessage::Generator { cell } });
    }
    robot.handle(
        Millis(0),
        Input::Observation(PartitionObservation::Discovered { territory: CellRuns::from_sorted(&[0]), portions: Vec::new() }),
    );
    drain(&mut robot);
    let call = PartitionMessage::Call { auction: 0, portion: CellRuns::from_sorted(&[2]), awards_to_you: 1 };
    robot.handle(Millis(0), Input::Message { from: NodeId::Robot(Rank(2)), message: call });
    assert!(drain(&mut robot).iter().all(|o| !matches!(o, Output::Send { .. })), "bid before the award arrived");
    let award = PartitionMessage::Award { auction: 0, portion: CellRuns::from_sorted(&[1]) };
    robot.handle(Millis(0), Input::Message { from: NodeId::Robot(Rank(0)), message: award });
    let bids: Vec<_> = drain(&mut robot)
        .into_iter()
        .filter_map(|o| match o {
            Output::Send { to, message: PartitionMessage::Bid { held, .. } } => Some((to, held)),
            _ => None,
        })
        .collect();
    // Cell 2 touches cell 1, which it now owns: it bids the two cells it holds.
    assert_eq!(bids, vec![(NodeId::Robot(Rank(2)), Some(2))]);
}

#[test]
fn a_rank_outside_the_team_is_refused() {
    assert!(PartitionRobot::new(setup(3, 3)).is_err());
}
