//! Hand-driven Puig nodes: the planner's clustering and assignment, eq. 4.9's choices, and
//! failures.

use super::*;
use crate::coverage::node::{CoverageEvent, CoverageMessage, CoverageNode, NodeEvent, NodeOutput, Peer};
use crate::coverage::testing::{drain, moves, planner_setup, robot_setup, Truth};
use crate::time::Millis;

fn puig(message: Message) -> CoverageMessage {
    CoverageMessage::Puig(message)
}

fn regions_sent(outputs: &[NodeOutput]) -> Vec<(Peer, Vec<Cell>, Vec<RegionAssignment>)> {
    outputs
        .iter()
        .filter_map(|o| match o {
            NodeOutput::Send { to, message: CoverageMessage::Puig(Message::Regions { centroids, assignment, .. }) } => {
                Some((*to, centroids.clone(), assignment.clone()))
            }
            _ => None,
        })
        .collect()
}

fn goal(outputs: &[NodeOutput]) -> Option<Option<Cell>> {
    outputs.iter().rev().find_map(|o| match o {
        NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::GoalSet { cell })) => Some(*cell),
        _ => None,
    })
}

const OPEN: [&str; 7] = ["..............."; 7];

#[test]
fn the_planner_gives_each_robot_the_region_on_its_side_and_drops_the_silent() {
    let truth = Truth::new(&OPEN);
    let mut planner = Planner::new(&planner_setup(2, truth.size()));
    planner.handle_start(Millis(0));
    let west = truth.reading(Cell::new(3, 1));
    let east = truth.reading(Cell::new(3, 13));
    planner.handle_message(Millis(2), Peer::Robot(Rank(0)), puig(Message::Sensed { reading: west, target: None }));
    assert!(regions_sent(&drain(&mut planner)).is_empty(), "waits for every robot's first sensing");
    planner.handle_message(Millis(2), Peer::Robot(Rank(1)), puig(Message::Sensed { reading: east, target: None }));
    let outputs = drain(&mut planner);
    let sent = regions_sent(&outputs);
    assert_eq!(sent.len(), 2);
    assert!(outputs.contains(&NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::PlanComputed { clusters: 2, robots: 2 }))));
    let (_, centroids, assignment) = &sent[0];
    for a in assignment {
        let centroid = centroids[usize::from(a.region.unwrap())];
        match a.rank {
            Rank(0) => assert!(centroid.col < 7, "west robot got {centroid}"),
            _ => assert!(centroid.col > 7, "east robot got {centroid}"),
        }
        // Both see frontiers beside their region's cells.
        assert!(a.accessible);
    }
    // Robot 0 keeps reporting, robot 1 falls silent: after robot_timeout_ms the planner
    // re-clusters for robot 0 alone.
    planner.handle_message(
        Millis(60),
        Peer::Robot(Rank(0)),
        puig(Message::Sensed { reading: truth.reading(Cell::new(3, 2)), target: None }),
    );
    drain(&mut planner);
    let due = planner.poll_timeout().unwrap();
    assert_eq!(due, Millis(2 + Params::default().robot_timeout_ms));
    planner.handle_timeout(due);
    let sent = regions_sent(&drain(&mut planner));
    assert_eq!(sent.len(), 1);
    assert_eq!(sent[0].0, Peer::Robot(Rank(0)));
    assert_eq!(sent[0].2.len(), 1);
    assert_eq!(sent[0].1.len(), 1);
}

/// A robot of a two-robot team that has sensed at `at`.
fn robot_at(truth: &Truth, rank: u16, at: Cell) -> Robot {
    let mut robot = Robot::new(&robot_setup(rank, 2, truth.size()));
    robot.handle_start(Millis(0));
    robot.handle_body_report(Millis(1), truth.reading(at));
    robot
}

#[test]
fn eq_4_9_prefers_frontiers_in_the_robots_region_and_avoids_those_taken() {
    let truth = Truth::new(&OPEN);
    let at = Cell::new(3, 7);
    // Without a region every neighbour is one step away: the smallest cell wins.
    let mut robot = robot_at(&truth, 0, at);
    let outputs = drain(&mut robot);
    assert_eq!(moves(&outputs), vec![Cell::new(2, 6)]);

    // With the east region (cells nearer (3, 14) than (3, 0): columns 8 and up) the east
    // neighbours cost nothing extra; column 7 and west pay their distance to the region.
    let mut robot = Robot::new(&robot_setup(0, 2, truth.size()));
    robot.handle_start(Millis(0));
    let assignment = vec![
        RegionAssignment { rank: Rank(0), region: Some(1), accessible: true },
        RegionAssignment { rank: Rank(1), region: Some(0), accessible: true },
    ];
    robot.handle_message(
        Millis(0),
        Peer::Central,
        puig(Message::Regions { epoch: 1, centroids: vec![Cell::new(3, 0), Cell::new(3, 14)], assignment }),
    );
    // Robot 1 has already chosen (2, 8).
    let peer = truth.reading(Cell::new(1, 9));
    robot.handle_message(Millis(0), Peer::Robot(Rank(1)), puig(Message::Sensed { reading: peer, target: Some(Cell::new(2, 8)) }));
    robot.handle_body_report(Millis(1), truth.reading(at));
    let outputs = drain(&mut robot);
    // (2, 8) pays ρ2: (3, 8) is next in row-major order among the free east neighbours.
    assert_eq!(moves(&outputs), vec![Cell::new(3, 8)]);
    assert_eq!(goal(&outputs), Some(Some(Cell::new(3, 8))));
    // The sensing goes to the peer and the planner, with the target for ρ2.
    let sensed: Vec<Peer> = outputs
        .iter()
        .filter_map(|o| match o {
            NodeOutput::Send { to, message: CoverageMessage::Puig(Message::Sensed { target, .. }) } => {
                assert_eq!(*target, Some(Cell::new(3, 8)));
                Some(*to)
            }
            _ => None,
        })
        .collect();
    assert_eq!(sensed, vec![Peer::Robot(Rank(1)), Peer::Central]);
}

#[test]
fn a_robot_without_precedence_gives_up_a_contested_target() {
    let truth = Truth::new(&["......."]);
    // Robot 1 stands at (0, 3) between cells its peers have visited; its frontiers are (0, 1)
    // and (0, 5), two steps each, and it takes the smaller.
    let contest = |announcer: u16| {
        let mut robot = Robot::new(&robot_setup(1, 3, truth.size()));
        robot.handle_start(Millis(0));
        for peer_at in [Cell::new(0, 2), Cell::new(0, 4)] {
            robot.handle_message(Millis(0), Peer::Robot(Rank(2)), puig(Message::Sensed { reading: truth.reading(peer_at), target: None }));
        }
        robot.handle_body_report(Millis(1), truth.reading(Cell::new(0, 3)));
        assert_eq!(moves(&drain(&mut robot)), vec![Cell::new(0, 2)]);
        assert_eq!(robot.target(), Some(Cell::new(0, 1)));
        robot.handle_message(Millis(2), Peer::Robot(Rank(announcer)), puig(Message::Target { target: Some(Cell::new(0, 1)) }));
        assert!(drain(&mut robot).is_empty(), "a moving robot decides after its step");
        robot.handle_body_report(Millis(6), truth.reading(Cell::new(0, 2)));
        (moves(&drain(&mut robot)), robot.target())
    };
    // Robot 0 goes first: robot 1 turns round for (0, 5), ρ2 making (0, 1) dearer.
    assert_eq!(contest(0), (vec![Cell::new(0, 3)], Some(Cell::new(0, 5))));
    // Robot 2 does not: robot 1 keeps its target.
    assert_eq!(contest(2), (vec![Cell::new(0, 1)], Some(Cell::new(0, 1))));
}

#[test]
fn a_robot_with_nothing_reachable_stops_and_reports_done_once() {
    let truth = Truth::new(&["#####", "#...#", "#####"]);
    let mut robot = robot_at(&truth, 0, Cell::new(1, 1));
    assert_eq!(moves(&drain(&mut robot)), vec![Cell::new(1, 2)]);
    robot.handle_body_report(Millis(6), truth.reading(Cell::new(1, 2)));
    assert_eq!(moves(&drain(&mut robot)), vec![Cell::new(1, 3)]);
    robot.handle_body_report(Millis(11), truth.reading(Cell::new(1, 3)));
    let outputs = drain(&mut robot);
    assert!(moves(&outputs).is_empty());
    assert!(outputs.contains(&NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::Done))));
    assert_eq!(goal(&outputs), Some(None));
    assert!(robot.is_finished());
    // A peer's sensing of known ground brings nothing new: no move, no second Done.
    robot.handle_message(Millis(12), Peer::Robot(Rank(1)), puig(Message::Sensed { reading: truth.reading(Cell::new(1, 2)), target: None }));
    assert!(drain(&mut robot).is_empty());
    assert_eq!(robot.poll_timeout(), None);
}

#[test]
fn lines_are_blocked_by_known_obstacles_only() {
    let truth = Truth::new(&[".....", "..#..", "....."]);
    let mut map = CoverageMap::new(truth.size());
    assert!(!line_blocked(&map, Cell::new(1, 0), Cell::new(1, 4)));
    map.set(Cell::new(1, 2), CellState::Occupied);
    assert!(line_blocked(&map, Cell::new(1, 0), Cell::new(1, 4)));
    assert!(line_blocked(&map, Cell::new(1, 4), Cell::new(1, 0)));
    assert!(!line_blocked(&map, Cell::new(0, 0), Cell::new(0, 4)));
    // Endpoints do not count.
    assert!(!line_blocked(&map, Cell::new(1, 2), Cell::new(1, 4)));
    assert_eq!(tenths(Cell::new(0, 0), Cell::new(3, 4)), 50);
    assert_eq!(tenths(Cell::new(0, 0), Cell::new(1, 1)), 14);
}

#[test]
fn malformed_messages_are_ignored() {
    let truth = Truth::new(&OPEN);
    let mut robot = robot_at(&truth, 0, Cell::new(3, 7));
    drain(&mut robot);
    let far = crate::coverage::SenseReading { at: Cell::new(500, 500), neighbours: [Some(true); 8] };
    robot.handle_message(Millis(2), Peer::Robot(Rank(1)), puig(Message::Sensed { reading: far, target: None }));
    robot.handle_message(
        Millis(2),
        Peer::Central,
        puig(Message::Regions {
            epoch: 1,
            centroids: vec![],
            assignment: vec![RegionAssignment { rank: Rank(0), region: Some(9), accessible: false }],
        }),
    );
    assert!(moves(&drain(&mut robot)).is_empty());
    let mut planner = Planner::new(&planner_setup(1, truth.size()));
    planner.handle_start(Millis(0));
    planner.handle_message(Millis(1), Peer::Robot(Rank(0)), puig(Message::Sensed { reading: far, target: None }));
    planner.handle_message(Millis(1), Peer::Robot(Rank(9)), puig(Message::Target { target: None }));
    assert!(regions_sent(&drain(&mut planner)).is_empty());
}
