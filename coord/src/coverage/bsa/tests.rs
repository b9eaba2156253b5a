//! Driving BSA nodes by hand (the spiral, backtracking points, auctions, the station), and a
//! small in-process fleet that checks complete coverage on a few maps. Whole-fleet scenarios on
//! the real simulated host live in sim-host/tests/bsa_family.rs.

use std::collections::{BTreeMap, BTreeSet};

use super::*;
use crate::coverage::fast::FastTiming;
use crate::coverage::node::{planner_node, robot_node, AlgorithmParams, PlannerSetup};
use crate::coverage::testing::{drain, moves, robot_setup};
use crate::host::{CoverageFamily, Driver, Effect, Input};

// ----- a tiny world ------------------------------------------------------------------------

/// A terrain from rows of '.' (free) and '@' (obstacle).
#[derive(Debug, Clone)]
struct Terrain {
    size: GridSize,
    free: Vec<bool>,
}

impl Terrain {
    fn parse(rows: &[&str]) -> Terrain {
        let size = GridSize { height: rows.len() as u16, width: rows[0].len() as u16 };
        let free = rows.iter().flat_map(|r| r.chars().map(|c| c == '.')).collect();
        Terrain { size, free }
    }

    fn open(height: u16, width: u16) -> Terrain {
        Terrain { size: GridSize { height, width }, free: vec![true; usize::from(height) * usize::from(width)] }
    }

    /// A perfect maze of `cells` x `cells` rooms with one-cell walls, carved from a seed.
    fn maze(cells: u16, seed: u64) -> Terrain {
        let side = 2 * cells + 1;
        let size = GridSize { height: side, width: side };
        let mut free = vec![false; size.cell_count()];
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut rand = move |n: usize| {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 33) as usize) % n
        };
        let room = |r: u16, c: u16| Cell::new(2 * r + 1, 2 * c + 1);
        let mut seen = vec![false; usize::from(cells) * usize::from(cells)];
        let mut stack = vec![(0u16, 0u16)];
        seen[0] = true;
        free[size.index(room(0, 0))] = true;
        while let Some(&(r, c)) = stack.last() {
            let options: Vec<(u16, u16)> = [(0i32, 1i32), (1, 0), (0, -1), (-1, 0)]
                .into_iter()
                .filter_map(|(dr, dc)| {
                    let (nr, nc) = (i32::from(r) + dr, i32::from(c) + dc);
                    (nr >= 0 && nc >= 0 && nr < i32::from(cells) && nc < i32::from(cells)).then_some((nr as u16, nc as u16))
                })
                .filter(|(nr, nc)| !seen[usize::from(*nr) * usize::from(cells) + usize::from(*nc)])
                .collect();
            if options.is_empty() {
                stack.pop();
                continue;
            }
            let (nr, nc) = options[rand(options.len())];
            seen[usize::from(nr) * usize::from(cells) + usize::from(nc)] = true;
            let wall = Cell::new(r + nr + 1, c + nc + 1);
            free[size.index(wall)] = true;
            free[size.index(room(nr, nc))] = true;
            stack.push((nr, nc));
        }
        Terrain { size, free }
    }

    fn is_free(&self, cell: Cell) -> bool {
        self.size.contains(cell) && self.free[self.size.index(cell)]
    }

    fn reading(&self, at: Cell) -> SenseReading {
        let mut neighbours = [None; 8];
        for (slot, offset) in neighbours.iter_mut().zip(crate::grid::NEIGHBOUR_OFFSETS) {
            *slot = self.size.offset(at, offset).map(|c| self.is_free(c));
        }
        SenseReading { at, neighbours }
    }
}

const ROOMS: [&str; 14] = [
    "..............",
    ".....@........",
    ".....@...@@@@.",
    "@@.@@@...@....",
    ".....@...@....",
    ".....@...@@.@@",
    ".....@........",
    "@@@.@@@@@@..@@",
    "..........@...",
    "...@@@....@...",
    "...@......@...",
    "...@..@@@.@...",
    "...@..........",
    "..........@...",
];

fn setup(algorithm_params: Params, rank: u16, team: u16, size: GridSize) -> RobotSetup {
    RobotSetup {
        fast_timing: FastTiming { token_timeout_ms: 100, beacon_timeout_ms: 40 },
        params: AlgorithmParams { bsa: algorithm_params, ..AlgorithmParams::default() },
        ..robot_setup(rank, team, size)
    }
}

// ----- an in-process fleet -------------------------------------------------------------------

#[derive(Debug)]
enum Scheduled {
    Deliver { to: Peer, from: Peer, message: CoverageMessage },
    BodyDone { rank: Rank },
}

/// What a fleet run observed.
#[derive(Debug, Default)]
struct Outcome {
    completed: bool,
    end_ms: u64,
    moves: u64,
    redundant: u64,
    free_cells: usize,
    visited: usize,
    notes: Vec<String>,
    done: BTreeSet<Rank>,
}

/// A fleet on `terrain` with 5 ms moves and 1 ms messages (the sim host's defaults), robots
/// killed at the given instants. Every step is checked against the stepping rule, and no
/// second command may precede a body's report.
struct Fleet {
    terrain: Terrain,
    /// Every node behind the host protocol the process and the simulated host use.
    nodes: BTreeMap<Peer, Driver<CoverageFamily, Box<dyn CoverageNode>>>,
    at: BTreeMap<Rank, Cell>,
    busy: BTreeSet<Rank>,
    visited: Vec<bool>,
    queue: BTreeMap<(u64, u64), Scheduled>,
    seq: u64,
    now: u64,
    outcome: Outcome,
}

impl Fleet {
    fn new(algorithm: Algorithm, terrain: Terrain, starts: &[Cell], params: Params) -> Fleet {
        let team = starts.len() as u16;
        let mut nodes: BTreeMap<Peer, Driver<CoverageFamily, Box<dyn CoverageNode>>> = BTreeMap::new();
        let mut at = BTreeMap::new();
        for (i, start) in starts.iter().enumerate() {
            let rank = Rank(i as u16);
            nodes.insert(Peer::Robot(rank), Driver::new(robot_node(algorithm, &setup(params.clone(), i as u16, team, terrain.size))));
            at.insert(rank, *start);
        }
        let planner = PlannerSetup {
            team: (0..team).map(Rank).collect(),
            size: terrain.size,
            seed: 1,
            params: AlgorithmParams { bsa: params, ..AlgorithmParams::default() },
        };
        if let Some(station) = planner_node(algorithm, &planner) {
            nodes.insert(Peer::Central, Driver::new(station));
        }
        let mut visited = vec![false; terrain.size.cell_count()];
        for start in starts {
            visited[terrain.size.index(*start)] = true;
        }
        Fleet { terrain, nodes, at, busy: BTreeSet::new(), visited, queue: BTreeMap::new(), seq: 0, now: 0, outcome: Outcome::default() }
    }

    fn schedule(&mut self, delay: u64, what: Scheduled) {
        self.seq += 1;
        self.queue.insert((self.now + delay, self.seq), what);
    }

    fn pump(&mut self, peer: Peer) {
        loop {
            let Some(node) = self.nodes.get_mut(&peer) else { return };
            assert!(!node.is_holding(), "BSA never holds");
            let Some(effect) = node.poll_effect() else { return };
            match effect {
                Effect::Send { to, message } => self.schedule(1, Scheduled::Deliver { to, from: peer, message }),
                Effect::Trapped => panic!("no token trap is set"),
                Effect::Command(command) => {
                    let Peer::Robot(rank) = peer else { panic!("the station commanded a body") };
                    assert!(self.busy.insert(rank), "robot {rank} commanded its body before the last report");
                    match command {
                        BodyCommand::Sense => self.schedule(1, Scheduled::BodyDone { rank }),
                        BodyCommand::MoveTo { cell, round } => {
                            assert_eq!(round, WORLD_COUNTS_ROUND);
                            let from = self.at[&rank];
                            let terrain = &self.terrain;
                            assert!(
                                terrain.size.is_step(from, cell, &|c| terrain.is_free(c)),
                                "robot {rank}: illegal step {from} -> {cell}"
                            );
                            let idx = self.terrain.size.index(cell);
                            self.outcome.moves += 1;
                            if self.visited[idx] {
                                self.outcome.redundant += 1;
                            }
                            self.visited[idx] = true;
                            self.at.insert(rank, cell);
                            self.schedule(5, Scheduled::BodyDone { rank });
                        }
                    }
                }
                Effect::Event(NodeEvent::Coverage(CoverageEvent::Note { what })) => self.outcome.notes.push(what),
                Effect::Event(NodeEvent::Coverage(CoverageEvent::Done)) => {
                    if let Peer::Robot(rank) = peer {
                        assert!(self.outcome.done.insert(rank), "robot {rank} reported done twice");
                    }
                }
                Effect::Event(_) => {}
            }
        }
    }

    fn reachable(&self) -> Vec<bool> {
        let mut all = vec![false; self.terrain.size.cell_count()];
        for start in self.at.values() {
            let comp = self.terrain.size.component(*start, &|c| self.terrain.is_free(c));
            for (a, b) in all.iter_mut().zip(comp) {
                *a |= b;
            }
        }
        all
    }

    fn start(&mut self) {
        let peers: Vec<Peer> = self.nodes.keys().copied().collect();
        for peer in peers {
            if let Some(node) = self.nodes.get_mut(&peer) {
                node.handle(Millis(0), Input::Start(()));
            }
            self.pump(peer);
        }
    }

    /// The earlier of the next scheduled event and the next node timer.
    fn next_wake(&self, next_event: Option<u64>) -> Option<u64> {
        let next_timer = self.nodes.values().filter_map(|n| n.next_wakeup()).map(|t| t.0).min();
        [next_event, next_timer].into_iter().flatten().min()
    }

    /// Delivers the next scheduled event (`is_event`) or fires the timers due at `now`; false
    /// when the queue unexpectedly ran dry.
    fn handle_next(&mut self, is_event: bool, now: Millis) -> bool {
        if !is_event {
            let due: Vec<Peer> = self.nodes.iter().filter(|(_, n)| n.next_wakeup().is_some_and(|t| t <= now)).map(|(p, _)| *p).collect();
            for peer in due {
                if let Some(node) = self.nodes.get_mut(&peer) {
                    node.wake(now);
                }
                self.pump(peer);
            }
            return true;
        }
        let Some((_, what)) = self.queue.pop_first() else { return false };
        match what {
            Scheduled::Deliver { to, from, message } => {
                if let Some(node) = self.nodes.get_mut(&to) {
                    node.handle(now, Input::Message { from, message });
                    self.pump(to);
                }
            }
            Scheduled::BodyDone { rank } => {
                self.busy.remove(&rank);
                let reading = self.terrain.reading(self.at[&rank]);
                if let Some(node) = self.nodes.get_mut(&Peer::Robot(rank)) {
                    node.handle(now, Input::Observation(reading));
                    self.pump(Peer::Robot(rank));
                }
            }
        }
        true
    }

    fn run(mut self, kills: &[(u64, Rank)], limit_ms: u64) -> Outcome {
        let reachable = self.reachable();
        self.outcome.free_cells = reachable.iter().filter(|r| **r).count();
        self.start();
        let mut kills: Vec<(u64, Rank)> = kills.to_vec();
        loop {
            let visited = reachable.iter().zip(&self.visited).filter(|(r, v)| **r && **v).count();
            self.outcome.visited = visited;
            if visited == self.outcome.free_cells {
                self.outcome.completed = true;
                break;
            }
            let next_event = self.queue.keys().next().map(|(t, _)| *t);
            let Some(next) = self.next_wake(next_event) else { break };
            if next > limit_ms {
                break;
            }
            self.now = self.now.max(next);
            let now = Millis(self.now);
            kills.retain(|(t, rank)| {
                if *t <= self.now {
                    self.nodes.remove(&Peer::Robot(*rank));
                    false
                } else {
                    true
                }
            });
            if !self.handle_next(next_event == Some(next), now) {
                break;
            }
        }
        self.outcome.end_ms = self.now;
        self.outcome
    }
}

fn free_starts(terrain: &Terrain, count: usize) -> Vec<Cell> {
    // Spread over the free cells, deterministically.
    let free: Vec<Cell> = (0..terrain.size.cell_count()).map(|i| terrain.size.cell_at(i)).filter(|c| terrain.is_free(*c)).collect();
    (0..count).map(|i| free[(i * 7919 + 13) % free.len()]).collect::<BTreeSet<_>>().into_iter().collect()
}

// ----- the spiral ----------------------------------------------------------------------------

/// Walks one robot alone on `terrain` from `start` until it stops moving, returning its path.
fn walk(algorithm: Algorithm, terrain: &Terrain, start: Cell) -> (Robot, Vec<Cell>, Vec<NodeOutput>) {
    let mut robot = Robot::new(algorithm, &setup(Params::default(), 0, 1, terrain.size));
    robot.handle_start(Millis(0));
    assert_eq!(drain(&mut robot), vec![NodeOutput::Body(BodyCommand::Sense)]);
    let mut at = start;
    let mut path = vec![start];
    let mut all = Vec::new();
    for t in 1..10_000 {
        robot.handle_body_report(Millis(t * 5), terrain.reading(at));
        let outputs = drain(&mut robot);
        let step = moves(&outputs);
        all.extend(outputs);
        match step.as_slice() {
            [] => break,
            [next] => {
                assert!(terrain.size.is_step(at, *next, &|c| terrain.is_free(c)));
                at = *next;
                path.push(at);
            }
            more => panic!("several moves at once: {more:?}"),
        }
    }
    (robot, path, all)
}

#[test]
fn an_empty_room_is_one_inward_spiral_from_a_corner() {
    let terrain = Terrain::open(5, 5);
    let (robot, path, outputs) = walk(Algorithm::Bsa, &terrain, Cell::new(0, 0));
    // Heading north with the wall on the left, the first turn is east: along the top row, down
    // the east side, back along the bottom, and inwards ring by ring.
    let expected_start = [Cell::new(0, 0), Cell::new(0, 1), Cell::new(0, 2), Cell::new(0, 3), Cell::new(0, 4), Cell::new(1, 4)];
    assert_eq!(&path[..6], &expected_start);
    assert_eq!(path.len(), 25, "24 moves: {path:?}");
    assert_eq!(path.iter().collect::<BTreeSet<_>>().len(), 25, "no cell twice");
    assert_eq!(*path.last().unwrap(), Cell::new(2, 2), "the spiral ends in the centre");
    assert!(path.windows(2).all(|w| w[0].row == w[1].row || w[0].col == w[1].col), "4-neighbour moves only");
    assert!(
        !outputs.iter().any(|o| matches!(o, NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::GoalSet { cell: Some(_) })))),
        "no backtracking"
    );
    assert!(robot.is_finished());
    assert!(outputs.contains(&NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::Done))));
}

#[test]
fn in_the_open_algorithm_5_1_winds_outwards_and_still_covers_the_room() {
    let terrain = Terrain::open(5, 5);
    let (robot, path, _) = walk(Algorithm::Bsa, &terrain, Cell::new(2, 2));
    // No obstacle on the RLS: turn left (west) and step, then keep the covered cells on the left.
    assert_eq!(&path[..4], &[Cell::new(2, 2), Cell::new(2, 1), Cell::new(3, 1), Cell::new(3, 2)]);
    assert_eq!(path.len(), 25, "24 moves, no backtracking: {path:?}");
    assert!(robot.is_finished());
}

#[test]
fn algorithm_5_1_rules_in_order() {
    let size = GridSize { height: 3, width: 3 };
    let centre = Cell::new(1, 1);
    let rls = LateralSide::Left;
    // Line 1: boxed in.
    assert_eq!(spiral_step(size, centre, Heading::North, rls, |_| true), SpiralStep::Blocked);
    // Lines 3-5: the left is open: turn left and move.
    assert_eq!(spiral_step(size, centre, Heading::North, rls, |_| false), SpiralStep::Move { to: Cell::new(1, 0), heading: Heading::West });
    // Line 8: left blocked, front open: straight on.
    let left_blocked = |c: Cell| c == Cell::new(1, 0);
    assert_eq!(
        spiral_step(size, centre, Heading::North, rls, left_blocked),
        SpiralStep::Move { to: Cell::new(0, 1), heading: Heading::North }
    );
    // Lines 6-7: left and front blocked: turn right (to the OLS), then move forward.
    let corner = |c: Cell| c == Cell::new(1, 0) || c == Cell::new(0, 1);
    assert_eq!(spiral_step(size, centre, Heading::North, rls, corner), SpiralStep::Move { to: Cell::new(1, 2), heading: Heading::East });
    // The mirror image with the RLS on the right.
    assert_eq!(
        spiral_step(size, centre, Heading::North, LateralSide::Right, |_| false),
        SpiralStep::Move { to: Cell::new(1, 2), heading: Heading::East }
    );
}

#[test]
fn backtracking_points_are_the_uncovered_cells_passed_by() {
    // A corridor with a side pocket: the spiral passes the pocket's mouth and records it.
    let terrain = Terrain::parse(&["@@@@@@@", "@.....@", "@@@.@@@", "@@@.@@@", "@@@@@@@"]);
    let mut robot = Robot::new(Algorithm::Bsa, &setup(Params::default(), 0, 1, terrain.size));
    robot.handle_start(Millis(0));
    drain(&mut robot);
    robot.handle_body_report(Millis(1), terrain.reading(Cell::new(1, 1)));
    assert_eq!(moves(&drain(&mut robot)), vec![Cell::new(1, 2)], "heading east along the corridor");
    robot.handle_body_report(Millis(6), terrain.reading(Cell::new(1, 2)));
    drain(&mut robot);
    // At (1,2) the robot sees (1,3) ahead; at (1,3) the pocket (2,3) opens to its right.
    robot.handle_body_report(Millis(11), terrain.reading(Cell::new(1, 3)));
    // Wall on the left, corridor ahead: straight on; the pocket on the right is recorded.
    assert_eq!(moves(&drain(&mut robot)), vec![Cell::new(1, 4)]);
    assert_eq!(robot.own_points().collect::<Vec<_>>(), vec![Cell::new(1, 4), Cell::new(2, 3)]);
    // Covering a point removes it.
    let (robot, path, outputs) = walk(Algorithm::Bsa, &terrain, Cell::new(1, 1));
    assert_eq!(path.iter().collect::<BTreeSet<_>>().len(), 7, "every free cell: {path:?}");
    assert_eq!(robot.own_points().count(), 0);
    // The spiral ends at the corridor's east end and backtracks to the pocket.
    assert!(outputs.contains(&NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::GoalSet { cell: Some(Cell::new(2, 3)) }))), "{path:?}");
}

#[test]
fn travel_to_a_backtracking_point_never_cuts_corners() {
    let terrain = Terrain::parse(&ROOMS);
    let (_, path, _) = walk(Algorithm::Bsa, &terrain, Cell::new(0, 0));
    let free = (0..terrain.size.cell_count()).filter(|i| terrain.free[*i]).count();
    assert_eq!(path.iter().collect::<BTreeSet<_>>().len(), free, "one robot covers everything");
}

#[test]
fn malformed_input_is_ignored() {
    let size = GridSize { height: 4, width: 4 };
    let mut robot = Robot::new(Algorithm::BsaCm, &setup(Params::default(), 0, 2, size));
    robot.handle_start(Millis(0));
    drain(&mut robot);
    let outside = SenseReading { at: Cell::new(40, 40), neighbours: [Some(true); 8] };
    robot.handle_body_report(Millis(1), outside);
    assert!(drain(&mut robot).is_empty());
    for message in [
        Message::Sensed { reading: outside, next: Some(Cell::new(99, 99)) },
        Message::Call { auction: 1, points: vec![Cell::new(99, 99); 5000] },
        Message::Award { auction: 1, point: Cell::new(99, 99), cost: 0 },
        Message::Reserve { point: Some(Cell::new(99, 99)), cost: 0 },
        Message::Bid { auction: 7, costs: vec![1; 3] },
        Message::Grant { grant: 1, points: vec![] },
    ] {
        robot.handle_message(Millis(2), Peer::Robot(Rank(1)), CoverageMessage::Bsa(message.clone()));
        robot.handle_message(Millis(2), Peer::Robot(Rank(9)), CoverageMessage::Bsa(message.clone()));
        robot.handle_message(Millis(2), Peer::Central, CoverageMessage::Bsa(message));
    }
    let mut station = Station::new(&PlannerSetup { team: vec![Rank(0)], size, seed: 0, params: AlgorithmParams::default() });
    for message in [
        Message::Progress { at: Cell::new(99, 0), found: vec![Cell::new(0, 99)] },
        Message::Request { at: Cell::new(99, 99) },
        Message::Release { grant: 42, picked: Some(Cell::new(99, 99)) },
    ] {
        station.handle_message(Millis(2), Peer::Robot(Rank(0)), CoverageMessage::Bsa(message.clone()));
        station.handle_message(Millis(2), Peer::Robot(Rank(5)), CoverageMessage::Bsa(message));
    }
    assert_eq!(station.points().count(), 0);
    assert!(drain(&mut station).is_empty());
}

// ----- BSA-CM ------------------------------------------------------------------------------

#[test]
fn greedy_settlement_gives_each_point_to_its_cheapest_bidder() {
    let points = [Cell::new(0, 0), Cell::new(0, 5), Cell::new(5, 5)];
    let bids: BTreeMap<Rank, Vec<u32>> =
        [(Rank(0), vec![2, 3, 9]), (Rank(1), vec![1, 8, 8]), (Rank(2), vec![u32::MAX, u32::MAX, u32::MAX])].into_iter().collect();
    let settled = auction::winners(&points, &bids);
    assert_eq!(settled, vec![(Rank(1), Cell::new(0, 0), 1), (Rank(0), Cell::new(0, 5), 3)]);
}

/// A robot of a two-robot BSA-CM team on an open 5x5 room, sensed at `at`, its spiral boxed in.
fn idle_cm_robot(rank: u16) -> Robot {
    let size = GridSize { height: 5, width: 5 };
    let terrain = Terrain::open(5, 5);
    let mut robot = Robot::new(Algorithm::BsaCm, &setup(Params::default(), rank, 2, size));
    robot.handle_start(Millis(0));
    drain(&mut robot);
    // The teammate covered a ring around (0,0) except (1,1): robot `rank` at (0,0) is boxed in.
    for cell in [Cell::new(0, 1), Cell::new(1, 0), Cell::new(1, 1)] {
        robot.handle_message(
            Millis(0),
            Peer::Robot(Rank(1 - rank)),
            CoverageMessage::Bsa(Message::Sensed { reading: terrain.reading(cell), next: None }),
        );
    }
    robot
}

#[test]
fn an_ended_spiral_calls_an_auction_that_times_out_on_a_silent_teammate() {
    let terrain = Terrain::open(5, 5);
    let mut robot = idle_cm_robot(0);
    robot.handle_body_report(Millis(1), terrain.reading(Cell::new(0, 0)));
    let outputs = drain(&mut robot);
    let call = outputs.iter().find_map(|o| match o {
        NodeOutput::Send { to: Peer::Robot(Rank(1)), message: CoverageMessage::Bsa(Message::Call { auction, points }) } => {
            Some((*auction, points.clone()))
        }
        _ => None,
    });
    let (auction, points) = call.expect("an auction call");
    assert_eq!(auction, 1);
    assert_eq!(points[0], Cell::new(0, 2), "nearest first: {points:?}");
    assert!(moves(&outputs).is_empty(), "no move before the auction closes");
    assert_eq!(robot.poll_timeout(), Some(Millis(1 + Params::default().auction_timeout_ms)));
    // The teammate is dead: the auction closes at its deadline and the robot takes its point.
    robot.handle_timeout(Millis(21));
    let outputs = drain(&mut robot);
    assert_eq!(robot.target(), Some(Cell::new(0, 2)));
    assert_eq!(moves(&outputs), vec![Cell::new(0, 1)]);
    assert!(outputs
        .iter()
        .any(|o| matches!(o, NodeOutput::Send { message: CoverageMessage::Bsa(Message::Reserve { point: Some(_), .. }), .. })));
}

#[test]
fn a_cheaper_bidder_gets_an_award_and_the_auctioneer_auctions_again() {
    let terrain = Terrain::open(5, 5);
    let mut robot = idle_cm_robot(0);
    robot.handle_body_report(Millis(1), terrain.reading(Cell::new(0, 0)));
    let outputs = drain(&mut robot);
    let points = outputs
        .iter()
        .find_map(|o| match o {
            NodeOutput::Send { message: CoverageMessage::Bsa(Message::Call { points, .. }), .. } => Some(points.clone()),
            _ => None,
        })
        .unwrap();
    // The teammate bids 0 for every point: it wins the first, the auctioneer the next one.
    let costs = vec![0; points.len()];
    robot.handle_message(Millis(3), Peer::Robot(Rank(1)), CoverageMessage::Bsa(Message::Bid { auction: 1, costs }));
    let outputs = drain(&mut robot);
    let award = outputs.iter().find_map(|o| match o {
        NodeOutput::Send { to: Peer::Robot(Rank(1)), message: CoverageMessage::Bsa(Message::Award { point, .. }) } => Some(*point),
        _ => None,
    });
    assert_eq!(award, Some(points[0]));
    assert_eq!(robot.target(), Some(points[1]), "the auctioneer takes the best point left");
}

#[test]
fn the_winner_of_an_auction_sits_out_the_next_one() {
    let terrain = Terrain::open(5, 5);
    let mut robot = idle_cm_robot(1);
    robot.handle_body_report(Millis(1), terrain.reading(Cell::new(0, 0)));
    drain(&mut robot);
    // While its own auction runs, robot 1 wins (0,2) in robot 0's auction.
    robot.handle_message(
        Millis(2),
        Peer::Robot(Rank(0)),
        CoverageMessage::Bsa(Message::Award { auction: 1, point: Cell::new(0, 2), cost: 1 }),
    );
    assert_eq!(robot.target(), Some(Cell::new(0, 2)));
    drain(&mut robot);
    // The point is covered by robot 0 before robot 1 gets there: robot 1 is idle again, and
    // calls an auction of its own, in which it bids.
    robot.handle_message(
        Millis(3),
        Peer::Robot(Rank(0)),
        CoverageMessage::Bsa(Message::Sensed { reading: terrain.reading(Cell::new(0, 2)), next: None }),
    );
    robot.handle_body_report(Millis(6), terrain.reading(Cell::new(0, 1)));
    drain(&mut robot);
    assert_eq!(robot.target(), None);
    // Robot 0's next auction: robot 1 declines although idle...
    let call = |auction| CoverageMessage::Bsa(Message::Call { auction, points: vec![Cell::new(4, 4)] });
    robot.handle_message(Millis(7), Peer::Robot(Rank(0)), call(2));
    let outputs = drain(&mut robot);
    assert!(
        outputs.iter().any(|o| matches!(o, NodeOutput::Send { message: CoverageMessage::Bsa(Message::Decline { auction: 2 }), .. })),
        "{outputs:?}"
    );
    // ...and bids in the one after.
    robot.handle_message(Millis(8), Peer::Robot(Rank(0)), call(3));
    let outputs = drain(&mut robot);
    assert!(
        outputs.iter().any(|o| matches!(o, NodeOutput::Send { message: CoverageMessage::Bsa(Message::Bid { auction: 3, .. }), .. })),
        "{outputs:?}"
    );
}

#[test]
fn of_two_robots_heading_for_one_point_the_costlier_yields() {
    let terrain = Terrain::open(5, 5);
    let mut robot = idle_cm_robot(1);
    robot.handle_body_report(Millis(1), terrain.reading(Cell::new(0, 0)));
    drain(&mut robot);
    robot.handle_timeout(Millis(100));
    let target = robot.target().expect("took a point");
    drain(&mut robot);
    // Robot 0 reserves the same point with a shorter path: robot 1 gives it up at its next step.
    robot.handle_message(Millis(101), Peer::Robot(Rank(0)), CoverageMessage::Bsa(Message::Reserve { point: Some(target), cost: 0 }));
    robot.handle_body_report(Millis(105), terrain.reading(Cell::new(0, 1)));
    let outputs = drain(&mut robot);
    assert_ne!(robot.target(), Some(target));
    assert!(outputs
        .iter()
        .any(|o| matches!(o, NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::Note { what })) if what.starts_with("yields"))));
    // A costlier reservation changes nothing.
    let mut other = idle_cm_robot(1);
    other.handle_body_report(Millis(1), terrain.reading(Cell::new(0, 0)));
    other.handle_timeout(Millis(100));
    let target = other.target().unwrap();
    other.handle_message(Millis(101), Peer::Robot(Rank(0)), CoverageMessage::Bsa(Message::Reserve { point: Some(target), cost: 50 }));
    other.handle_body_report(Millis(105), terrain.reading(Cell::new(0, 1)));
    assert_eq!(other.target(), Some(target));
}

// ----- BSA-CMI -----------------------------------------------------------------------------

fn station(team: u16, size: GridSize) -> Station {
    Station::new(&PlannerSetup { team: (0..team).map(Rank).collect(), size, seed: 0, params: AlgorithmParams::default() })
}

fn bsa(message: Message) -> CoverageMessage {
    CoverageMessage::Bsa(message)
}

fn grant_of(outputs: &[NodeOutput], robot: Rank) -> Option<(u64, Vec<GrantedPoint>)> {
    outputs.iter().find_map(|o| match o {
        NodeOutput::Send { to: Peer::Robot(r), message: CoverageMessage::Bsa(Message::Grant { grant, points }) } if *r == robot => {
            Some((*grant, points.clone()))
        }
        _ => None,
    })
}

#[test]
fn a_pick_penalises_the_points_within_sigma_until_its_robot_asks_again() {
    let size = GridSize { height: 30, width: 30 };
    let mut station = station(2, size);
    let points = [Cell::new(10, 10), Cell::new(10, 15), Cell::new(10, 16), Cell::new(13, 12), Cell::new(20, 20)];
    station.handle_message(Millis(0), Peer::Robot(Rank(0)), bsa(Message::Progress { at: Cell::new(0, 0), found: points.to_vec() }));
    station.handle_message(Millis(1), Peer::Robot(Rank(0)), bsa(Message::Request { at: Cell::new(10, 9) }));
    let (grant, granted) = grant_of(&drain(&mut station), Rank(0)).expect("granted at once");
    assert_eq!(granted[0], GrantedPoint { cell: Cell::new(10, 10), penalty: 0 }, "no penalty before any pick");
    // Robot 1 asks while robot 0 holds the lock: it waits.
    station.handle_message(Millis(2), Peer::Robot(Rank(1)), bsa(Message::Request { at: Cell::new(10, 14) }));
    assert!(drain(&mut station).is_empty(), "mutual exclusion");
    station.handle_message(Millis(3), Peer::Robot(Rank(0)), bsa(Message::Release { grant, picked: Some(Cell::new(10, 10)) }));
    let (_, granted) = grant_of(&drain(&mut station), Rank(1)).expect("the lock passes on");
    let penalties: BTreeMap<Cell, u32> = granted.iter().map(|p| (p.cell, p.penalty)).collect();
    // Manhattan distances from (10,10): (10,15) 5, (13,12) 5 are within σ = 5; (10,16) 6 and
    // (20,20) 20 are not. The picked point left the list.
    assert_eq!(
        penalties,
        [(Cell::new(10, 15), 100), (Cell::new(13, 12), 100), (Cell::new(10, 16), 0), (Cell::new(20, 20), 0)].into_iter().collect()
    );
    // Cost = Manhattan + penalty: from (10,14), (10,16) (cost 2) comes before (10,15) (1 + 100).
    assert_eq!(granted[0].cell, Cell::new(10, 16));
    assert_eq!(station.penalty(Cell::new(13, 12)), 100);
    station.handle_message(Millis(4), Peer::Robot(Rank(1)), bsa(Message::Release { grant: 2, picked: None }));
    // Robot 0 comes back for a new point: the penalty around its last pick is lifted.
    station.handle_message(Millis(5), Peer::Robot(Rank(0)), bsa(Message::Request { at: Cell::new(11, 10) }));
    assert_eq!(station.penalty(Cell::new(13, 12)), 0);
    assert!(grant_of(&drain(&mut station), Rank(0)).is_some());
}

#[test]
fn under_the_permanent_rule_a_penalty_outlives_the_pick() {
    let size = GridSize { height: 30, width: 30 };
    let params = Params { penalty_rule: PenaltyRule::Permanent, ..Params::default() };
    let mut station = Station::new(&PlannerSetup {
        team: vec![Rank(0)],
        size,
        seed: 0,
        params: AlgorithmParams { bsa: params, ..AlgorithmParams::default() },
    });
    let found = vec![Cell::new(10, 10), Cell::new(10, 13), Cell::new(20, 20)];
    station.handle_message(Millis(0), Peer::Robot(Rank(0)), bsa(Message::Progress { at: Cell::new(0, 0), found }));
    station.handle_message(Millis(1), Peer::Robot(Rank(0)), bsa(Message::Request { at: Cell::new(10, 9) }));
    let (grant, _) = grant_of(&drain(&mut station), Rank(0)).unwrap();
    station.handle_message(Millis(2), Peer::Robot(Rank(0)), bsa(Message::Release { grant, picked: Some(Cell::new(10, 10)) }));
    assert_eq!(station.penalty(Cell::new(10, 13)), 100);
    // A point found later near the pick is not penalised; the old penalty stays after the
    // robot asks again.
    station.handle_message(
        Millis(3),
        Peer::Robot(Rank(0)),
        bsa(Message::Progress { at: Cell::new(10, 10), found: vec![Cell::new(10, 11)] }),
    );
    station.handle_message(Millis(4), Peer::Robot(Rank(0)), bsa(Message::Request { at: Cell::new(10, 10) }));
    assert_eq!(station.penalty(Cell::new(10, 13)), 100);
    assert_eq!(station.penalty(Cell::new(10, 11)), 0);
    assert_eq!(station.penalty(Cell::new(20, 20)), 0);
}

#[test]
fn a_lock_holder_that_dies_loses_the_lock_at_the_end_of_its_lease() {
    let size = GridSize { height: 10, width: 10 };
    let mut station = station(2, size);
    station.handle_message(Millis(0), Peer::Robot(Rank(0)), bsa(Message::Progress { at: Cell::new(0, 0), found: vec![Cell::new(5, 5)] }));
    station.handle_message(Millis(0), Peer::Robot(Rank(0)), bsa(Message::Request { at: Cell::new(0, 0) }));
    station.handle_message(Millis(1), Peer::Robot(Rank(1)), bsa(Message::Request { at: Cell::new(9, 9) }));
    assert!(grant_of(&drain(&mut station), Rank(0)).is_some());
    assert_eq!(station.lock_holder(), Some(Rank(0)));
    let lease = Params::default().station_lease_ms;
    assert_eq!(station.poll_timeout(), Some(Millis(lease)));
    station.handle_timeout(Millis(lease - 1));
    assert!(grant_of(&drain(&mut station), Rank(1)).is_none());
    station.handle_timeout(Millis(lease));
    let (_, granted) = grant_of(&drain(&mut station), Rank(1)).expect("robot 1 gets the lock");
    assert_eq!(granted, vec![GrantedPoint { cell: Cell::new(5, 5), penalty: 0 }]);
    assert_eq!(station.lock_holder(), Some(Rank(1)));
}

#[test]
fn a_dead_robots_pick_returns_to_the_list() {
    let size = GridSize { height: 10, width: 10 };
    let mut station = station(2, size);
    station.handle_message(
        Millis(0),
        Peer::Robot(Rank(0)),
        bsa(Message::Progress { at: Cell::new(0, 0), found: vec![Cell::new(5, 5), Cell::new(5, 7)] }),
    );
    station.handle_message(Millis(0), Peer::Robot(Rank(0)), bsa(Message::Request { at: Cell::new(0, 0) }));
    let (grant, _) = grant_of(&drain(&mut station), Rank(0)).unwrap();
    station.handle_message(Millis(1), Peer::Robot(Rank(0)), bsa(Message::Release { grant, picked: Some(Cell::new(5, 5)) }));
    assert_eq!(station.points().collect::<Vec<_>>(), vec![Cell::new(5, 7)]);
    assert_eq!(station.penalty(Cell::new(5, 7)), 100);
    let lease = Params::default().reservation_lease_ms;
    station.handle_timeout(Millis(1 + lease));
    assert_eq!(station.points().collect::<Vec<_>>(), vec![Cell::new(5, 5), Cell::new(5, 7)]);
    assert_eq!(station.penalty(Cell::new(5, 7)), 0);
}

#[test]
fn a_cmi_robot_reports_its_points_and_picks_by_manhattan_plus_penalty() {
    let terrain = Terrain::open(5, 5);
    let mut robot = Robot::new(Algorithm::BsaCmi, &setup(Params::default(), 0, 1, terrain.size));
    robot.handle_start(Millis(0));
    drain(&mut robot);
    robot.handle_body_report(Millis(1), terrain.reading(Cell::new(2, 2)));
    let outputs = drain(&mut robot);
    let progress = outputs.iter().find_map(|o| match o {
        NodeOutput::Send { to: Peer::Central, message: CoverageMessage::Bsa(Message::Progress { at, found }) } => {
            Some((*at, found.clone()))
        }
        _ => None,
    });
    // Its four orthogonal neighbours, clockwise from north.
    assert_eq!(progress, Some((Cell::new(2, 2), vec![Cell::new(1, 2), Cell::new(2, 3), Cell::new(3, 2), Cell::new(2, 1)])));
    // Drive it into a boxed-in state: everything around (2,2) covered by a (virtual) teammate.
    let mut robot = Robot::new(Algorithm::BsaCmi, &setup(Params::default(), 0, 2, terrain.size));
    robot.handle_start(Millis(0));
    drain(&mut robot);
    for cell in [Cell::new(1, 2), Cell::new(2, 1), Cell::new(2, 3), Cell::new(3, 2)] {
        robot.handle_message(Millis(0), Peer::Robot(Rank(1)), bsa(Message::Sensed { reading: terrain.reading(cell), next: None }));
    }
    robot.handle_body_report(Millis(1), terrain.reading(Cell::new(2, 2)));
    let outputs = drain(&mut robot);
    assert!(outputs.iter().any(|o| matches!(o, NodeOutput::Send { to: Peer::Central, message: CoverageMessage::Bsa(Message::Request { at }) } if *at == Cell::new(2, 2))));
    // (0,2) is 2 away with a penalty, (1,4) is 3 away without: (1,4) costs less.
    let points = vec![GrantedPoint { cell: Cell::new(0, 2), penalty: 100 }, GrantedPoint { cell: Cell::new(1, 4), penalty: 0 }];
    robot.handle_message(Millis(2), Peer::Central, bsa(Message::Grant { grant: 7, points }));
    let outputs = drain(&mut robot);
    assert!(outputs
        .contains(&NodeOutput::Send { to: Peer::Central, message: bsa(Message::Release { grant: 7, picked: Some(Cell::new(1, 4)) }) }));
    assert_eq!(robot.target(), Some(Cell::new(1, 4)));
    // A grant it no longer waits for is released at once.
    robot.handle_message(Millis(3), Peer::Central, bsa(Message::Grant { grant: 8, points: vec![] }));
    assert!(drain(&mut robot).contains(&NodeOutput::Send { to: Peer::Central, message: bsa(Message::Release { grant: 8, picked: None }) }));
}

// ----- whole fleets --------------------------------------------------------------------------

fn check(algorithm: Algorithm, terrain: Terrain, robots: usize, kills: &[(u64, Rank)]) -> Outcome {
    let starts = free_starts(&terrain, robots);
    let outcome = Fleet::new(algorithm, terrain, &starts, Params::default()).run(kills, 2_000_000);
    assert!(
        outcome.completed,
        "{algorithm} with {robots} robots: {}/{} cells by {} ms",
        outcome.visited, outcome.free_cells, outcome.end_ms
    );
    outcome
}

#[test]
fn every_variant_covers_open_rooms_and_mazes_with_any_team() {
    for algorithm in [Algorithm::Bsa, Algorithm::BsaCm, Algorithm::BsaCmi] {
        for robots in [1, 2, 3, 5, 8] {
            check(algorithm, Terrain::open(12, 12), robots, &[]);
            check(algorithm, Terrain::parse(&ROOMS), robots, &[]);
            check(algorithm, Terrain::maze(6, robots as u64), robots, &[]);
        }
    }
}

#[test]
fn coverage_completes_when_robots_die() {
    for algorithm in [Algorithm::Bsa, Algorithm::BsaCm, Algorithm::BsaCmi] {
        check(algorithm, Terrain::parse(&ROOMS), 3, &[(30, Rank(1))]);
        check(algorithm, Terrain::open(15, 15), 4, &[(20, Rank(0)), (60, Rank(2))]);
        check(algorithm, Terrain::maze(7, 3), 3, &[(100, Rank(2))]);
    }
}

#[test]
fn every_robot_reports_done_when_nothing_is_left() {
    for algorithm in [Algorithm::Bsa, Algorithm::BsaCm, Algorithm::BsaCmi] {
        // A room with an unreachable pocket at (3,5): robots stop although it stays unvisited.
        let terrain = Terrain::parse(&["......", "......", "....@@", "....@."]);
        let starts = [Cell::new(0, 0), Cell::new(3, 0)];
        let outcome = Fleet::new(algorithm, terrain, &starts, Params::default()).run_to_quiet(10_000);
        assert_eq!(outcome.visited, 20, "{algorithm}");
        assert_eq!(outcome.done, [Rank(0), Rank(1)].into_iter().collect(), "{algorithm}: {:?}", outcome.notes);
    }
}

impl Fleet {
    /// Runs until nothing is scheduled any more (every robot stopped), ignoring completion.
    fn run_to_quiet(mut self, limit_ms: u64) -> Outcome {
        self.start();
        loop {
            let next_event = self.queue.keys().next().map(|(t, _)| *t);
            let Some(next) = self.next_wake(next_event) else { break };
            if next > limit_ms {
                break;
            }
            self.now = self.now.max(next);
            let now = Millis(self.now);
            if !self.handle_next(next_event == Some(next), now) {
                break;
            }
        }
        self.outcome.visited = self.visited.iter().filter(|v| **v).count();
        self.outcome.end_ms = self.now;
        self.outcome
    }
}
