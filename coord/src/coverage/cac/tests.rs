//! Hand-driven CAC nodes: Algorithm 4.2's lists, Algorithm 4.1's cycle, and the timeouts.

use super::*;
use crate::coverage::node::{CoverageEvent, CoverageMessage, CoverageNode, NodeEvent, NodeOutput, Peer};
use crate::coverage::testing::{drain, moves, planner_setup, robot_setup, Truth};
use crate::coverage::{BodyCommand, Rank};
use crate::grid::GridSize;
use crate::time::Millis;

fn sent(outputs: &[NodeOutput]) -> Vec<(Peer, Message)> {
    outputs
        .iter()
        .filter_map(|o| match o {
            NodeOutput::Send { to, message: CoverageMessage::Cac(m) } => Some((*to, m.clone())),
            _ => None,
        })
        .collect()
}

fn cac(message: Message) -> CoverageMessage {
    CoverageMessage::Cac(message)
}

/// Follows a robot's moves through `truth` until `stop` holds for a step's outputs or `limit`
/// steps have been made; returns the cells visited and the outputs of the last step.
fn walk(
    robot: &mut Robot,
    truth: &Truth,
    first: Vec<NodeOutput>,
    limit: usize,
    stop: impl Fn(&[NodeOutput]) -> bool,
) -> (Vec<Cell>, Vec<NodeOutput>) {
    let mut outputs = first;
    let mut path = Vec::new();
    for i in 0..limit {
        if stop(&outputs) {
            return (path, outputs);
        }
        let Some(next) = moves(&outputs).first().copied() else { return (path, outputs) };
        path.push(next);
        robot.handle_body_report(Millis(10 + i as u64), truth.reading(next));
        outputs = drain(robot);
    }
    (path, outputs)
}

#[test]
fn a_robot_covers_its_cluster_then_the_extended_list_then_reports_and_takes_bonus_cells() {
    // Thirty rows, so that the map report below is a list of changes rather than a whole map.
    let truth = Truth::new(&[".........."; 30]);
    let size = truth.size();
    let mut robot = Robot::new(&robot_setup(0, 1, size));
    robot.handle_start(Millis(0));
    assert_eq!(drain(&mut robot), vec![NodeOutput::Body(BodyCommand::Sense)]);
    robot.handle_body_report(Millis(1), truth.reading(Cell::new(2, 0)));
    let first = sent(&drain(&mut robot));
    assert!(matches!(first.as_slice(), [(Peer::Central, Message::MapReport { activation: 0, at, .. })] if *at == Cell::new(2, 0)));

    // The planner knows row 2 (as if it had been explored) and allots its east end.
    let mut global = robot.map().clone();
    for col in 1..9 {
        global.set(Cell::new(2, col), CellState::Visited);
    }
    global.set(Cell::new(2, 9), CellState::Frontier);
    let allotted = vec![Cell::new(2, 9)];
    robot.handle_message(Millis(2), Peer::Central, cac(Message::Allocation { activation: 1, allotted, map: global.cells().to_vec() }));
    let outputs = drain(&mut robot);
    assert_eq!(moves(&outputs), vec![Cell::new(2, 1)]);

    let completed = |o: &[NodeOutput]| sent(o).iter().any(|(_, m)| matches!(m, Message::Completion { .. }));
    let (path, last) = walk(&mut robot, &truth, outputs, 40, completed);
    // Along row 2 to the allotted cell, then the extended cells around it (ties row-major),
    // then completion (line 27).
    // (1, 9) to (3, 8) passes (2, 8), the smaller of the two middle cells.
    let expected: Vec<Cell> = (1..10)
        .map(|c| Cell::new(2, c))
        .chain([Cell::new(1, 8), Cell::new(1, 9), Cell::new(2, 8), Cell::new(3, 8), Cell::new(3, 9)])
        .collect();
    assert_eq!(path, expected);
    assert!(completed(&last));
    let (_, extended, bonus) = robot.lists();
    // Frontiers found next to the allotted cell join extendedList (lines 19-20), in discovery
    // order; the rest go to bonusList (line 22).
    assert_eq!(extended, &[Cell::new(1, 8), Cell::new(3, 8), Cell::new(1, 9), Cell::new(3, 9)]);
    for c in [Cell::new(1, 2), Cell::new(3, 2), Cell::new(1, 7), Cell::new(0, 8), Cell::new(4, 9)] {
        assert!(bonus.contains(&c), "{c} should be a bonus cell");
    }
    assert!(!bonus.contains(&Cell::new(1, 9)));
    // After completion the robot heads for the nearest bonus cell (line 30): from (3, 9), (4, 8).
    assert_eq!(moves(&last), vec![Cell::new(4, 8)]);

    // endActivation during that move: the map goes out once the move's sensing is in (lines
    // 34-36, 48), and the robot then waits.
    // The robot only records that it heard it (the stage the idle-time counts start from).
    robot.handle_message(Millis(100), Peer::Central, cac(Message::EndActivation { activation: 1 }));
    assert_eq!(
        drain(&mut robot),
        vec![NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::Cycle { activation: 1, stage: CycleStage::EndHeard }))]
    );
    robot.handle_body_report(Millis(101), truth.reading(Cell::new(4, 8)));
    let outputs = drain(&mut robot);
    assert!(moves(&outputs).is_empty());
    assert!(outputs.contains(&NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::Cycle { activation: 1, stage: CycleStage::MapSent }))));
    match sent(&outputs).as_slice() {
        [(Peer::Central, Message::MapReport { activation: 1, at, map: MapDelta::Changes(updates) })] => {
            assert_eq!(*at, Cell::new(4, 8));
            // Only what the planner's map lacks: row 2 was in it already.
            assert!(updates.iter().all(|u| u.cell.row != 2 || u.cell.col == 9));
            assert!(updates.iter().any(|u| u.cell == Cell::new(4, 8) && u.state == CellState::Visited));
        }
        other => panic!("expected one map report, got {other:?}"),
    }
    // A duplicate endActivation is not answered twice.
    robot.handle_message(Millis(102), Peer::Central, cac(Message::EndActivation { activation: 1 }));
    assert!(sent(&drain(&mut robot)).is_empty());
}

#[test]
fn an_empty_allocation_completes_at_once_and_termination_finishes() {
    let truth = Truth::new(&["...", "...", "..."]);
    let mut robot = Robot::new(&robot_setup(1, 2, truth.size()));
    robot.handle_start(Millis(0));
    robot.handle_body_report(Millis(1), truth.reading(Cell::new(1, 1)));
    drain(&mut robot);
    let map = robot.map().cells().to_vec();
    robot.handle_message(Millis(2), Peer::Central, cac(Message::Allocation { activation: 1, allotted: vec![], map }));
    let outputs = drain(&mut robot);
    assert!(sent(&outputs).iter().any(|(_, m)| matches!(m, Message::Completion { activation: 1, .. })));
    // No bonus cell: the nearest visible frontier (line 39), (0, 0) first in row-major order.
    assert_eq!(moves(&outputs), vec![Cell::new(0, 0)]);
    robot.handle_message(Millis(3), Peer::Central, cac(Message::Terminate));
    let outputs = drain(&mut robot);
    assert!(outputs.contains(&NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::Done))));
    assert!(robot.is_finished());
    robot.handle_body_report(Millis(6), truth.reading(Cell::new(0, 0)));
    assert!(moves(&drain(&mut robot)).is_empty());
}

#[test]
fn a_robot_whose_allocation_is_late_roams_and_finally_stops() {
    let truth = Truth::new(&["###", "#..", "###"]);
    let mut robot = Robot::new(&robot_setup(0, 1, truth.size()));
    robot.handle_start(Millis(0));
    robot.handle_body_report(Millis(1), truth.reading(Cell::new(1, 1)));
    drain(&mut robot);
    let due = robot.poll_timeout().unwrap();
    assert_eq!(due, Millis(1 + Params::default().planner_timeout_ms));
    robot.handle_timeout(due);
    assert_eq!(moves(&drain(&mut robot)), vec![Cell::new(1, 2)]);
    robot.handle_body_report(due.plus(5), truth.reading(Cell::new(1, 2)));
    let outputs = drain(&mut robot);
    assert!(outputs.contains(&NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::Done))));
    assert!(robot.is_finished());
    assert_eq!(robot.poll_timeout(), None);
}

/// Start-up of a planner with robots at `starts`, all of which report their first sensing.
fn started_planner(truth: &Truth, starts: &[Cell]) -> (Planner, Vec<NodeOutput>) {
    let mut planner = Planner::new(&planner_setup(starts.len() as u16, truth.size()));
    planner.handle_start(Millis(0));
    let mut outputs = drain(&mut planner);
    for (rank, at) in starts.iter().enumerate() {
        let mut robot = Robot::new(&robot_setup(rank as u16, starts.len() as u16, truth.size()));
        robot.handle_start(Millis(0));
        robot.handle_body_report(Millis(1), truth.reading(*at));
        for (_, message) in sent(&drain(&mut robot)) {
            planner.handle_message(Millis(2), Peer::Robot(Rank(rank as u16)), cac(message));
            outputs.extend(drain(&mut planner));
        }
    }
    (planner, outputs)
}

fn allocations(outputs: &[NodeOutput]) -> Vec<(Peer, Vec<Cell>)> {
    sent(outputs)
        .into_iter()
        .filter_map(|(to, m)| match m {
            Message::Allocation { allotted, .. } => Some((to, allotted)),
            _ => None,
        })
        .collect()
}

#[test]
fn the_planner_clusters_assigns_and_cycles() {
    let truth = Truth::new(&["..........", "..........", ".........."]);
    let (mut planner, outputs) = started_planner(&truth, &[Cell::new(1, 0), Cell::new(1, 9)]);
    let allocated = allocations(&outputs);
    assert_eq!(allocated.len(), 2);
    assert!(outputs.contains(&NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::PlanComputed { clusters: 2, robots: 2 }))));
    // Each robot gets the frontiers around itself.
    for (to, cells) in &allocated {
        let near_col = if *to == Peer::Robot(Rank(0)) { 0 } else { 9 };
        assert!(!cells.is_empty() && cells.iter().all(|c| c.col.abs_diff(near_col) <= 1), "{to}: {cells:?}");
    }
    // Completions (line 16) bring endActivation (line 17) to both.
    planner.handle_message(Millis(10), Peer::Robot(Rank(0)), cac(Message::Completion { activation: 1, at: Cell::new(1, 1) }));
    assert!(sent(&drain(&mut planner)).is_empty());
    planner.handle_message(Millis(11), Peer::Robot(Rank(1)), cac(Message::Completion { activation: 1, at: Cell::new(1, 8) }));
    let ends = sent(&drain(&mut planner));
    assert_eq!(ends.len(), 2);
    assert!(ends.iter().all(|(_, m)| *m == Message::EndActivation { activation: 1 }));
    // Maps showing everything visited end the mission (lines 18-20).
    let all_visited: Vec<CellUpdate> = (0..30).map(|i| CellUpdate { cell: truth.size().cell_at(i), state: CellState::Visited }).collect();
    planner.handle_message(
        Millis(12),
        Peer::Robot(Rank(0)),
        cac(Message::MapReport { activation: 1, at: Cell::new(1, 1), map: MapDelta::Changes(all_visited) }),
    );
    assert!(sent(&drain(&mut planner)).is_empty());
    planner.handle_message(
        Millis(13),
        Peer::Robot(Rank(1)),
        cac(Message::MapReport { activation: 1, at: Cell::new(1, 8), map: MapDelta::Changes(vec![]) }),
    );
    let last = sent(&drain(&mut planner));
    assert_eq!(last, vec![(Peer::Robot(Rank(0)), Message::Terminate), (Peer::Robot(Rank(1)), Message::Terminate)]);
    assert!(planner.is_finished());
    assert_eq!(planner.poll_timeout(), None);
}

#[test]
fn fewer_frontiers_than_robots_leaves_robots_without_a_cluster() {
    // A dead end: the robots in the corridor see one frontier between them.
    let truth = Truth::new(&["#####", "#...#", "#####"]);
    let (_, outputs) = started_planner(&truth, &[Cell::new(1, 1), Cell::new(1, 3)]);
    let allocated = allocations(&outputs);
    assert_eq!(allocated.len(), 2);
    assert!(outputs.contains(&NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::PlanComputed { clusters: 1, robots: 2 }))));
    let sizes: Vec<usize> = allocated.iter().map(|(_, c)| c.len()).collect();
    assert_eq!(sizes.iter().sum::<usize>(), 1);
    assert!(sizes.contains(&0));
}

#[test]
fn the_planner_does_not_wait_for_a_dead_robot() {
    let truth = Truth::new(&["..........", "..........", ".........."]);
    let mut planner = Planner::new(&planner_setup(2, truth.size()));
    planner.handle_start(Millis(0));
    // Only robot 0 reports; robot 1 died before its first sensing.
    let mut robot = Robot::new(&robot_setup(0, 2, truth.size()));
    robot.handle_start(Millis(0));
    robot.handle_body_report(Millis(1), truth.reading(Cell::new(1, 0)));
    for (_, m) in sent(&drain(&mut robot)) {
        planner.handle_message(Millis(2), Peer::Robot(Rank(0)), cac(m));
    }
    assert!(allocations(&drain(&mut planner)).is_empty());
    let due = planner.poll_timeout().unwrap();
    assert_eq!(due, Millis(Params::default().map_timeout_ms));
    planner.handle_timeout(due);
    let outputs = drain(&mut planner);
    let allocated = allocations(&outputs);
    assert_eq!(allocated.len(), 1);
    assert_eq!(allocated[0].0, Peer::Robot(Rank(0)));
    // Robot 0 now goes silent too while its completion is awaited: the planner gives up on it
    // after robot_timeout_ms and ends the cycle rather than hang.
    let due = planner.poll_timeout().unwrap();
    assert_eq!(due, Millis(2 + Params::default().robot_timeout_ms));
    planner.handle_timeout(due);
    let outputs = drain(&mut planner);
    assert!(sent(&outputs).is_empty(), "nobody is left to tell");
    assert_eq!(planner.poll_timeout(), None);
    // It speaks again: a map report re-admits it and a new cycle starts.
    planner.handle_message(
        Millis(400),
        Peer::Robot(Rank(0)),
        cac(Message::MapReport { activation: 1, at: Cell::new(1, 0), map: MapDelta::Changes(vec![]) }),
    );
    let allocated = allocations(&drain(&mut planner));
    assert_eq!(allocated.len(), 1);
}

#[test]
fn malformed_messages_are_ignored() {
    let truth = Truth::new(&["...", "...", "..."]);
    let mut robot = Robot::new(&robot_setup(0, 1, truth.size()));
    robot.handle_start(Millis(0));
    robot.handle_body_report(Millis(1), truth.reading(Cell::new(1, 1)));
    drain(&mut robot);
    // A map of the wrong size, and a message from a robot rather than the planner.
    robot.handle_message(
        Millis(2),
        Peer::Central,
        cac(Message::Allocation { activation: 1, allotted: vec![Cell::new(0, 0)], map: vec![] }),
    );
    robot.handle_message(Millis(2), Peer::Robot(Rank(3)), cac(Message::Terminate));
    assert!(drain(&mut robot).is_empty());
    assert!(!robot.is_finished());
    let mut planner = Planner::new(&planner_setup(1, truth.size()));
    planner.handle_start(Millis(0));
    let bad = CellUpdate { cell: Cell::new(900, 900), state: CellState::Visited };
    planner.handle_message(Millis(1), Peer::Robot(Rank(7)), cac(Message::Terminate));
    planner.handle_message(
        Millis(1),
        Peer::Robot(Rank(0)),
        cac(Message::MapReport { activation: 0, at: Cell::new(900, 1), map: MapDelta::Changes(vec![bad]) }),
    );
    // Robot 0 reported but from nowhere on the grid: nobody to plan for yet, and no panic.
    assert!(allocations(&drain(&mut planner)).is_empty());
}

#[test]
fn a_map_report_is_the_shorter_of_changes_and_whole_map() {
    let size = GridSize { height: 4, width: 4 };
    let baseline = CoverageMap::new(size);
    let mut map = baseline.clone();
    map.set(Cell::new(0, 0), CellState::Visited);
    assert_eq!(
        MapDelta::between(&map, &baseline),
        MapDelta::Changes(vec![CellUpdate { cell: Cell::new(0, 0), state: CellState::Visited }])
    );
    for col in 0..4 {
        map.set(Cell::new(1, col), CellState::Frontier);
    }
    let whole = MapDelta::between(&map, &baseline);
    assert_eq!(whole, MapDelta::Whole(map.cells().to_vec()));
    // Merging never loses knowledge: a visited cell stays visited when a stale map says frontier.
    let mut planner_map = baseline.clone();
    planner_map.set(Cell::new(1, 0), CellState::Visited);
    whole.merge_into(&mut planner_map);
    assert_eq!(planner_map.state(Cell::new(1, 0)), CellState::Visited);
    assert_eq!(planner_map.state(Cell::new(1, 1)), CellState::Frontier);
    assert_eq!(planner_map.state(Cell::new(0, 0)), CellState::Visited);
}
