//! The backtracking spiral family: BSA (thesis 5.3.1, after Gonzalez 2003), BSA-CM (5.3.2, after
//! Gerlein 2011) and BSA-CMI (5.8, the thesis's improvement), as one robot state machine
//! ([`Robot`]) with three ways of getting a backtracking point, and BSA-CMI's central
//! [`Station`].
//!
//! Every robot covers by spirals ([`spiral`], Algorithm 5.1): covered cells are virtual
//! obstacles, so a spiral winds along walls and along what has been covered until it is boxed
//! in. Along the way the robot records backtracking points, the free uncovered cells beside its
//! path. When the spiral is boxed in, the robot takes a shortest path ([`mod@search`]) to a
//! backtracking point that is still uncovered and spirals again from there. The variants differ
//! only in how that point is chosen:
//! - BSA (5.3.1): the nearest (by path length) of the robot's own points. With several robots
//!   this is the naive baseline: a shared map of covered cells and no coordination at all.
//! - BSA-CM (5.3.2): an auction among the idle robots for the points nearest the auctioneer,
//!   bids being path lengths, winners sitting out the next auction ([`auction`]), and
//!   reservations: a robot heading for a point says so, and of two robots heading for the same
//!   point the one with the longer path (then the higher rank) yields.
//! - BSA-CMI (5.8): the robot asks the central station for the global list under mutual
//!   exclusion and takes the point of least Manhattan distance plus penalty; the points within
//!   σ of a picked point carry δ while its robot works from it ([`station`], [`PenaltyRule`]).
//!
//! Choices where the thesis is silent, also listed in docs/algorithms.md:
//! - The shared map (5.3.2, 5.8: "each robot receives map updates at the end of every time
//!   step from every other robot") is a broadcast of each sensing ([`Message::Sensed`]); BSA uses
//!   it too, as the brief of the naive baseline asks, so teammates' covered cells are virtual
//!   obstacles for everybody.
//! - Gerlein's reservation mechanism broadcasts "the next cell it is going to move to"; BSA-CM
//!   and BSA-CMI robots attach it to every sensing, and a teammate's announced next cell is a
//!   virtual obstacle to the spiral until that teammate reports again. BSA does not.
//! - Backtracking points are recorded at every covered cell, not only on spirals: every free
//!   uncovered orthogonal neighbour (see [`spiral::backtracking_points`]). A point is used only
//!   while it is still uncovered. BSA-CM robots derive the whole team's points from the shared
//!   sensings (the same cells Gerlein's robots broadcast); BSA-CMI robots send theirs to the
//!   station.
//! - When no backtracking point is available but a frontier (a cell sensed free and not covered)
//!   is reachable, the robot treats the nearest frontier as a backtracking point. A correct BSA
//!   implies this, since every free uncovered cell next to a covered one is a backtracking
//!   candidate; it is what keeps coverage complete when a robot dies with its own list, and what
//!   the thesis means by robots "pulled by random cells in the free space that are still
//!   uncovered" (5.8).
//! - A robot is done when no frontier is reachable from it over known-free cells. A BSA-CM robot
//!   whose reachable frontiers are all reserved by others waits [`Params::retry_ms`] and tries
//!   again.
//! - Reservations and announced next cells lapse when their robot has not been heard from for
//!   [`Params::reservation_lease_ms`], so a dead robot blocks nothing for long.
//! - A BSA-CMI robot that hears nothing from the station within [`Params::station_timeout_ms`]
//!   chooses as BSA-CM robots would without an auction (nearest point of the team's).
//! - Of a grant, a BSA-CMI robot skips the points its own map shows covered or unreachable, and
//!   teammates' announced next cells; if none is left it takes the nearest frontier, and in
//!   either case tells the station its pick when it releases the lock.
//! - The heading a spiral starts with (at the start cell and at every backtracking point) is the
//!   first, turning from θ_P towards the OLS, with an obstacle on the RLS and an open front
//!   ([`spiral::starting_heading`]); without one it is θ_P, and in the open the spiral winds
//!   outwards.
//!
//! The spiral moves in the 4-neighbourhood (always a legal step); travel to a backtracking point
//! takes 8-neighbour steps without corner cutting over known-free cells.

pub mod auction;
pub mod search;
pub mod spiral;
pub mod station;

#[cfg(test)]
mod tests;

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use serde::{Deserialize, Serialize};

use crate::coverage::map::{CellState, CoverageMap};
use crate::coverage::node::{
    Algorithm, CoverageEvent, CoverageMessage, CoverageNode, NodeEvent, NodeOutput, Peer, RobotSetup, WORLD_COUNTS_ROUND,
};
use crate::coverage::{BodyCommand, Rank, SenseReading};
use crate::grid::{Cell, GridSize};
use crate::time::Millis;

use auction::{winners, Auction};
use search::{manhattan, nearest, search, Lengths};
use spiral::{backtracking_points, spiral_step, starting_heading, Heading, SpiralStep};

pub use spiral::LateralSide;
pub use station::{PenaltyRule, Station};

/// The most points a received auction call or grant is read for; the rest of a longer (so
/// malformed) message is ignored.
const MAX_POINTS_READ: usize = 1024;

/// A backtracking point of a grant, with its current penalty (5.8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct GrantedPoint {
    /// The point.
    pub cell: Cell,
    /// δ if it lies within σ of a point another robot works from, else 0.
    pub penalty: u32,
}

/// Messages of the three variants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Robot to robot, every variant: the sender sensed `reading` where it now stands (so that
    /// cell is covered), and steps into `next` (BSA-CM, BSA-CMI; always `None` in BSA).
    Sensed {
        /// The sensing.
        reading: SenseReading,
        /// The cell the sender moves to next, if it moves.
        next: Option<Cell>,
    },
    /// BSA-CM: the sender auctions these backtracking points.
    Call {
        /// The auction's number among the sender's auctions.
        auction: u64,
        /// The points offered.
        points: Vec<Cell>,
    },
    /// BSA-CM: a bid, one path length per offered point (`u32::MAX`: cannot reach it).
    Bid {
        /// The auction.
        auction: u64,
        /// The lengths.
        costs: Vec<u32>,
    },
    /// BSA-CM: the sender does not bid (busy, done, or sitting out after a win).
    Decline {
        /// The auction.
        auction: u64,
    },
    /// BSA-CM: the receiver won `point` in the sender's auction.
    Award {
        /// The auction.
        auction: u64,
        /// The point won.
        point: Cell,
        /// The receiver's bid for it.
        cost: u32,
    },
    /// BSA-CM: the sender is heading for `point` with a path of `cost` steps (`None`: for no
    /// point). Of two robots heading for the same point, the costlier yields.
    Reserve {
        /// The point.
        point: Option<Cell>,
        /// The sender's path length to it.
        cost: u32,
    },
    /// BSA-CMI, robot to station: the sender covered `at` and found these backtracking points.
    Progress {
        /// The cell just covered.
        at: Cell,
        /// Backtracking points first recorded there.
        found: Vec<Cell>,
    },
    /// BSA-CMI, robot to station: the sender's spiral has ended at `at`; it asks for the list.
    Request {
        /// Where it stands.
        at: Cell,
    },
    /// BSA-CMI, station to robot: the receiver holds the lock; these are the listed points of
    /// least cost for it.
    Grant {
        /// The grant's number.
        grant: u64,
        /// The points, with their penalties.
        points: Vec<GrantedPoint>,
    },
    /// BSA-CMI, robot to station: the sender releases the lock, having picked `picked`.
    Release {
        /// The grant released.
        grant: u64,
        /// The point picked, if any.
        picked: Option<Cell>,
    },
}

/// Parameters the thesis leaves open (and σ, δ of 5.8). Times assume the hosts' default 5 ms
/// move and 1 ms message latency.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// The Reference Lateral Side of Algorithm 5.1 (5.3.1). Default: left.
    pub reference_lateral_side: LateralSide,
    /// BSA-CM (5.3.2): how many backtracking points, nearest the auctioneer, an auction offers.
    /// Default: 8.
    pub auction_points: usize,
    /// BSA-CM (5.3.2): how long an auctioneer waits for bids, in ms. Default: 20 (four moves).
    pub auction_timeout_ms: u64,
    /// BSA-CM, BSA-CMI (5.3.2's reservations, 5.8's station): a teammate's reservation, announced
    /// next cell, or (at the station) active pick lapses after this long without a message from
    /// it, in ms. Must exceed the time between two moves. Default: 100.
    pub reservation_lease_ms: u64,
    /// BSA-CM, BSA-CMI: how long a robot with nothing available waits before trying again, in
    /// ms. Default: 10.
    pub retry_ms: u64,
    /// BSA-CMI (5.8): σ, the radius (Manhattan) around a picked point within which points are
    /// penalised. Default: 5, the thesis's value.
    pub sigma: u32,
    /// BSA-CMI (5.8): δ, the penalty. Default: 100, the thesis's value.
    pub delta: u32,
    /// BSA-CMI (5.8): how long a penalty lasts, which the thesis leaves open. Default:
    /// `while-active` (until the robot that picked the point asks again).
    pub penalty_rule: PenaltyRule,
    /// BSA-CMI (5.8): how long a robot may hold the station's lock, in ms. Default: 50.
    pub station_lease_ms: u64,
    /// BSA-CMI (5.8): how long a robot waits for the station's grant before choosing alone, in
    /// ms. Default: 500.
    pub station_timeout_ms: u64,
    /// BSA-CMI (5.8): how many of the cheapest listed points a grant carries. Default: 64.
    pub grant_points: usize,
    /// The switch the other algorithms take (paths through unknown cells). Accepted as a key so
    /// that it can be refused by name: true is [`crate::coverage::node::ParamsError`]'s
    /// `BsaCannotPlanThroughUnknown` (BSA's return paths are not re-planned). Default false.
    pub plan_through_unknown: bool,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            reference_lateral_side: LateralSide::Left,
            auction_points: 8,
            auction_timeout_ms: 20,
            reservation_lease_ms: 100,
            retry_ms: 10,
            sigma: 5,
            delta: 100,
            penalty_rule: PenaltyRule::WhileActive,
            station_lease_ms: 50,
            station_timeout_ms: 500,
            grant_points: 64,
            plan_through_unknown: false,
        }
    }
}

/// Which of the three algorithms a robot runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Variant {
    Bsa,
    Cm,
    Cmi,
}

/// What a robot knows of a teammate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct PeerView {
    last_heard: Option<Millis>,
    /// The cell it announced it steps into next.
    next: Option<Cell>,
    /// The point it heads for, with its path length (BSA-CM).
    reservation: Option<(Cell, u32)>,
    /// It missed the close of one of our auctions and has not been heard from since.
    suspect: bool,
}

/// Where a robot stands in its coverage (Gerlein's states: spiral, return, inactive).
#[derive(Debug, Clone, PartialEq, Eq)]
enum Mode {
    /// Sensing the start cell.
    Starting,
    /// Following Algorithm 5.1.
    Spiral,
    /// Travelling to a backtracking point by a shortest path (the remaining steps).
    Return { target: Cell, cost: u32, path: VecDeque<Cell> },
    /// BSA-CM: running an auction.
    Auction(Auction),
    /// BSA-CMI: waiting for the station's grant.
    Requesting { deadline: Millis },
    /// Nothing available for now.
    Waiting { until: Millis },
    /// Nothing reachable is left.
    Done,
}

/// A BSA, BSA-CM or BSA-CMI robot.
#[derive(Debug)]
pub struct Robot {
    variant: Variant,
    rank: Rank,
    others: Vec<Rank>,
    size: GridSize,
    params: Params,
    preferred: Heading,
    map: CoverageMap,
    at: Option<Cell>,
    heading: Heading,
    mode: Mode,
    /// A body command is outstanding.
    body_busy: bool,
    /// The step last commanded, announced with the next sensing.
    next_step: Option<Cell>,
    /// Row-major marks of the uncovered backtracking points beside this robot's own path (BSA's
    /// list). The team's points need no list: they are exactly the uncovered cells with a
    /// covered orthogonal neighbour, since a covered cell's neighbours are all sensed.
    own_points: Vec<bool>,
    own_point_count: usize,
    /// Own points not yet reported to the station (BSA-CMI).
    found: Vec<Cell>,
    peers: BTreeMap<Rank, PeerView>,
    auctions: u64,
    /// Won an auction: decline the next call (5.3.2).
    sit_out_next: bool,
    goal: Option<Cell>,
    outputs: VecDeque<NodeOutput>,
}

impl Robot {
    /// A robot at start-up running `algorithm`, one of [`Algorithm::Bsa`], [`Algorithm::BsaCm`]
    /// and [`Algorithm::BsaCmi`] (anything else runs BSA).
    pub fn new(algorithm: Algorithm, setup: &RobotSetup) -> Self {
        let variant = match algorithm {
            Algorithm::BsaCm => Variant::Cm,
            Algorithm::BsaCmi => Variant::Cmi,
            _ => Variant::Bsa,
        };
        let others: Vec<Rank> = setup.team.iter().copied().filter(|r| *r != setup.rank).collect();
        let preferred = Heading::from_preferred(setup.preferred_direction);
        Self {
            variant,
            rank: setup.rank,
            peers: others.iter().map(|r| (*r, PeerView::default())).collect(),
            others,
            size: setup.size,
            params: setup.params.bsa.clone(),
            preferred,
            map: CoverageMap::new(setup.size),
            at: None,
            heading: preferred,
            mode: Mode::Starting,
            body_busy: false,
            next_step: None,
            own_points: vec![false; setup.size.cell_count()],
            own_point_count: 0,
            found: Vec::new(),
            auctions: 0,
            sit_out_next: false,
            goal: None,
            outputs: VecDeque::new(),
        }
    }

    /// The robot's local map.
    pub fn map(&self) -> &CoverageMap {
        &self.map
    }

    /// The backtracking points this robot has recorded beside its own path and that are still
    /// uncovered.
    pub fn own_points(&self) -> impl Iterator<Item = Cell> + '_ {
        self.own_points.iter().enumerate().filter(|(_, own)| **own).map(|(idx, _)| self.size.cell_at(idx))
    }

    /// The backtracking point the robot is travelling to, if it is.
    pub fn target(&self) -> Option<Cell> {
        match self.mode {
            Mode::Return { target, .. } => Some(target),
            _ => None,
        }
    }

    // ----- knowledge -----------------------------------------------------------------------

    fn is_live(&self, view: &PeerView, now: Millis) -> bool {
        view.last_heard.is_some_and(|t| t.plus(self.params.reservation_lease_ms) > now)
    }

    /// Whether a live teammate announced `cell` as its next step.
    fn claimed_by_other(&self, now: Millis, cell: Cell) -> bool {
        self.peers.values().any(|v| v.next == Some(cell) && self.is_live(v, now))
    }

    /// Whether a live teammate heads for `cell` (with a better claim than `mine`, if given).
    fn reserved_by_other(&self, now: Millis, cell: Cell, mine: Option<(u32, Rank)>) -> bool {
        self.peers.iter().any(|(rank, v)| {
            self.is_live(v, now) && v.reservation.is_some_and(|(point, cost)| point == cell && mine.is_none_or(|mine| (cost, *rank) < mine))
        })
    }

    /// A real or virtual obstacle to the spiral (5.3.1): anything but a free uncovered cell,
    /// and, in BSA-CM and BSA-CMI, a teammate's announced next cell.
    fn blocks_spiral(&self, now: Millis, cell: Cell) -> bool {
        !matches!(self.map.state(cell), CellState::Frontier | CellState::Flagged(_))
            || (self.variant != Variant::Bsa && self.claimed_by_other(now, cell))
    }

    fn is_uncovered(&self, cell: Cell) -> bool {
        self.map.state(cell) == CellState::Frontier
    }

    /// Whether `cell` is one of this robot's own backtracking points.
    fn is_own_point(&self, cell: Cell) -> bool {
        self.size.contains(cell) && self.own_points[self.size.index(cell)]
    }

    /// Whether `cell` is a backtracking point of the team: uncovered, beside a covered cell.
    fn is_team_point(&self, cell: Cell) -> bool {
        self.is_uncovered(cell)
            && Heading::ALL.into_iter().any(|h| self.size.offset(cell, h.offset()).is_some_and(|n| self.map.state(n) == CellState::Visited))
    }

    fn set_own_point(&mut self, cell: Cell, own: bool) -> bool {
        let idx = self.size.index(cell);
        let changed = self.own_points[idx] != own;
        if changed {
            self.own_points[idx] = own;
            if own {
                self.own_point_count += 1;
            } else {
                self.own_point_count -= 1;
            }
        }
        changed
    }

    /// Records a sensing (own or a teammate's): its cell is covered, and, if it is this robot's
    /// own, its uncovered orthogonal neighbours are backtracking points of its own.
    fn record_sensing(&mut self, reading: &SenseReading, own: bool) {
        self.map.integrate_sensing(reading);
        let at = reading.at;
        self.set_own_point(at, false);
        if own {
            let points: Vec<Cell> = backtracking_points(&self.map, at).collect();
            for point in points {
                if self.set_own_point(point, true) {
                    self.found.push(point);
                }
            }
        }
    }

    fn reachable_frontier_exists(&self, at: Cell) -> bool {
        !nearest(&self.map, at, |c| self.is_uncovered(c), 1).0.is_empty()
    }

    // ----- outputs -------------------------------------------------------------------------

    fn send(&mut self, to: Peer, message: Message) {
        self.outputs.push_back(NodeOutput::Send { to, message: CoverageMessage::Bsa(message) });
    }

    fn broadcast(&mut self, message: &Message) {
        for rank in self.others.clone() {
            self.send(Peer::Robot(rank), message.clone());
        }
    }

    fn event(&mut self, event: CoverageEvent) {
        self.outputs.push_back(NodeOutput::Event(NodeEvent::Coverage(event)));
    }

    fn note(&mut self, what: String) {
        self.event(CoverageEvent::Note { what });
    }

    fn set_goal(&mut self, goal: Option<Cell>) {
        if self.goal != goal {
            self.goal = goal;
            self.event(CoverageEvent::GoalSet { cell: goal });
        }
    }

    fn step(&mut self, to: Cell) {
        self.body_busy = true;
        self.next_step = Some(to);
        self.outputs.push_back(NodeOutput::Body(BodyCommand::MoveTo { cell: to, round: WORLD_COUNTS_ROUND }));
    }

    // ----- deciding ------------------------------------------------------------------------

    /// Moves on if the body is free: one step of the spiral or of the way back, or, when the
    /// spiral is boxed in, the variant's way of getting a backtracking point.
    fn advance(&mut self, now: Millis) {
        let Some(at) = self.at else { return };
        // Three rounds suffice: spiral ended, point chosen, first step taken.
        for _ in 0..3 {
            if self.body_busy {
                return;
            }
            match &mut self.mode {
                Mode::Spiral => {
                    let rls = self.params.reference_lateral_side;
                    match spiral_step(self.size, at, self.heading, rls, |c| self.blocks_spiral(now, c)) {
                        SpiralStep::Move { to, heading } => {
                            self.heading = heading;
                            self.step(to);
                        }
                        // Algorithm 5.1, line 2: backtrack.
                        SpiralStep::Blocked => self.need_point(now),
                    }
                }
                Mode::Return { target, cost, path } => {
                    let (target, cost) = (*target, *cost);
                    let next = path.pop_front();
                    if !self.is_uncovered(target) {
                        self.need_point(now);
                    } else if self.reserved_by_other(now, target, Some((cost, self.rank))) {
                        self.note(format!("yields {target}"));
                        self.need_point(now);
                    } else if let Some(next) = next {
                        self.step(next);
                    } else {
                        // Unreachable: the target is uncovered, so not where the robot stands.
                        self.need_point(now);
                    }
                }
                _ => return,
            }
        }
        if !self.body_busy && matches!(self.mode, Mode::Spiral | Mode::Return { .. }) {
            // Never stall without a timer.
            self.wait(now);
        }
    }

    /// The spiral has ended or the point was lost: get a backtracking point.
    fn need_point(&mut self, now: Millis) {
        match self.variant {
            Variant::Bsa => self.choose_alone(now),
            Variant::Cm => self.start_auction(now),
            Variant::Cmi => {
                let Some(at) = self.at else { return };
                self.send(Peer::Central, Message::Request { at });
                self.mode = Mode::Requesting { deadline: now.plus(self.params.station_timeout_ms) };
            }
        }
    }

    /// BSA's choice (5.3.1): the nearest recorded backtracking point still uncovered, else the
    /// nearest frontier. BSA uses its own points; the others, choosing alone, the team's.
    fn choose_alone(&mut self, now: Millis) {
        let Some(at) = self.at else { return };
        let (found, lengths, exhaustive) = if self.variant == Variant::Bsa {
            self.candidates(now, at, |c| self.is_own_point(c), self.own_point_count > 0, 1)
        } else {
            self.candidates(now, at, |c| self.is_team_point(c), true, 1)
        };
        match found.first() {
            Some((_, point)) => {
                let point = *point;
                self.adopt(point, &lengths);
            }
            None if exhaustive => self.finish(),
            None => self.idle(now, at),
        }
    }

    /// The `count` nearest usable backtracking points (`is_point`, tried only if `any_points`),
    /// else the nearest usable frontiers: uncovered and not reserved by a live teammate. The
    /// flag says the frontier search was exhaustive, so an empty result means nothing reachable
    /// is left (no reservation could have hidden a frontier).
    fn candidates(
        &self,
        now: Millis,
        at: Cell,
        is_point: impl Fn(Cell) -> bool,
        any_points: bool,
        count: usize,
    ) -> (Vec<(u32, Cell)>, Lengths, bool) {
        let free = |c: Cell| self.is_uncovered(c) && !self.reserved_by_other(now, c, None);
        if any_points {
            let (found, lengths) = nearest(&self.map, at, |c| is_point(c) && free(c), count);
            if !found.is_empty() {
                return (found, lengths, false);
            }
        }
        let reservations = self.peers.values().any(|v| v.reservation.is_some() && self.is_live(v, now));
        let (found, lengths) = nearest(&self.map, at, free, count);
        (found, lengths, !reservations)
    }

    /// Nothing to take: done if nothing reachable is left, otherwise wait.
    fn idle(&mut self, now: Millis, at: Cell) {
        if self.reachable_frontier_exists(at) {
            self.wait(now);
        } else {
            self.finish();
        }
    }

    fn wait(&mut self, now: Millis) {
        self.mode = Mode::Waiting { until: now.plus(self.params.retry_ms.max(1)) };
        self.set_goal(None);
    }

    fn finish(&mut self) {
        if self.mode != Mode::Done {
            self.mode = Mode::Done;
            self.set_goal(None);
            self.event(CoverageEvent::Done);
        }
    }

    /// Heads for `point` by the shortest path in `lengths`. Returns false if it is unreachable.
    fn adopt(&mut self, point: Cell, lengths: &Lengths) -> bool {
        let (Some(path), Some(cost)) = (lengths.path(&self.map, point), lengths.to(&self.map, point)) else {
            return false;
        };
        self.mode = Mode::Return { target: point, cost, path: path.into() };
        self.set_goal(Some(point));
        if self.variant == Variant::Cm {
            self.broadcast(&Message::Reserve { point: Some(point), cost });
        }
        true
    }

    // ----- BSA-CM --------------------------------------------------------------------------

    fn is_idle(&self) -> bool {
        matches!(self.mode, Mode::Auction(_) | Mode::Waiting { .. })
    }

    /// Calls an auction for the unreserved backtracking points nearest this robot (5.3.2).
    fn start_auction(&mut self, now: Millis) {
        let Some(at) = self.at else { return };
        let count = self.params.auction_points.max(1);
        let (offered, _, exhaustive) = self.candidates(now, at, |c| self.is_team_point(c), true, count);
        if offered.is_empty() {
            if exhaustive {
                self.finish();
            } else {
                self.idle(now, at);
            }
            return;
        }
        self.auctions += 1;
        let points: Vec<Cell> = offered.iter().map(|(_, c)| *c).collect();
        let expected: BTreeSet<Rank> = self.peers.iter().filter(|(_, v)| !v.suspect).map(|(r, _)| *r).collect();
        let mut auction = Auction {
            id: self.auctions,
            points: points.clone(),
            bids: BTreeMap::new(),
            expected,
            answered: BTreeSet::new(),
            deadline: now.plus(self.params.auction_timeout_ms),
        };
        auction.record_bid(self.rank, offered.iter().map(|(l, _)| *l).collect());
        self.broadcast(&Message::Call { auction: auction.id, points });
        self.set_goal(None);
        let complete = auction.is_complete();
        self.mode = Mode::Auction(auction);
        if complete {
            self.close_auction(now);
        }
    }

    /// Settles the running auction: awards to the winners, the auctioneer's own point, or the
    /// next auction if the others took every point.
    fn close_auction(&mut self, now: Millis) {
        let Mode::Auction(auction) = std::mem::replace(&mut self.mode, Mode::Spiral) else { return };
        for rank in auction.silent() {
            if let Some(view) = self.peers.get_mut(&rank) {
                view.suspect = true;
            }
        }
        let mut mine = None;
        for (winner, point, cost) in winners(&auction.points, &auction.bids) {
            if winner == self.rank {
                mine = Some(point);
            } else {
                self.send(Peer::Robot(winner), Message::Award { auction: auction.id, point, cost });
                // Held for the winner until it says otherwise, so the next auction skips it.
                if let Some(view) = self.peers.get_mut(&winner) {
                    view.reservation = Some((point, cost));
                }
            }
        }
        let adopted = match (mine, self.at) {
            (Some(point), Some(at)) => {
                let lengths = search(&self.map, at, |c| c == point, 1);
                self.adopt(point, &lengths)
            }
            _ => false,
        };
        if adopted {
            self.sit_out_next = true;
            self.note(format!("auction {} won by {} ({} bidders)", auction.id, self.rank, auction.bids.len()));
        } else {
            self.start_auction(now);
        }
    }

    fn handle_call(&mut self, now: Millis, from: Rank, auction: u64, mut points: Vec<Cell>) {
        points.truncate(MAX_POINTS_READ);
        let idle_at = self.at.filter(|_| self.is_idle());
        let reply = match idle_at {
            _ if self.sit_out_next => {
                self.sit_out_next = false;
                self.note(format!("sits out auction {auction} of {from}"));
                Message::Decline { auction }
            }
            Some(at) => {
                let offered: BTreeSet<Cell> = points.iter().copied().collect();
                let lengths = search(&self.map, at, |c| offered.contains(&c), offered.len());
                let costs = points
                    .iter()
                    .map(|p| {
                        let usable = self.is_uncovered(*p) && !self.reserved_by_other(now, *p, None);
                        lengths.to(&self.map, *p).filter(|_| usable).unwrap_or(u32::MAX)
                    })
                    .collect();
                Message::Bid { auction, costs }
            }
            None => Message::Decline { auction },
        };
        self.send(Peer::Robot(from), reply);
    }

    fn handle_award(&mut self, now: Millis, from: Rank, point: Cell) {
        let usable = self.size.contains(point) && self.is_uncovered(point) && !self.reserved_by_other(now, point, None);
        if let (true, true, Some(at)) = (self.is_idle(), usable, self.at) {
            let lengths = search(&self.map, at, |c| c == point, 1);
            if self.adopt(point, &lengths) {
                self.sit_out_next = true;
                self.note(format!("won {point} in an auction of {from}"));
                self.advance(now);
                return;
            }
        }
        // Not taken: tell the auctioneer where this robot heads instead, so it frees the point.
        let (point, cost) = match self.mode {
            Mode::Return { target, cost, .. } => (Some(target), cost),
            _ => (None, 0),
        };
        self.send(Peer::Robot(from), Message::Reserve { point, cost });
    }

    // ----- BSA-CMI -------------------------------------------------------------------------

    /// Picks the granted point of least Manhattan distance plus penalty (5.8) that this robot's
    /// map says is uncovered and reachable, else the nearest frontier, and releases the lock.
    fn handle_grant(&mut self, now: Millis, grant: u64, mut points: Vec<GrantedPoint>) {
        let (Mode::Requesting { .. }, Some(at)) = (&self.mode, self.at) else {
            self.send(Peer::Central, Message::Release { grant, picked: None });
            return;
        };
        points.truncate(MAX_POINTS_READ);
        let choice = {
            let usable = |c: Cell| self.size.contains(c) && self.is_uncovered(c) && !self.claimed_by_other(now, c);
            let granted: BTreeSet<Cell> = points.iter().map(|p| p.cell).filter(|c| usable(*c)).collect();
            let lengths = search(&self.map, at, |c| granted.contains(&c), granted.len());
            let best = points
                .iter()
                .filter(|p| granted.contains(&p.cell) && lengths.to(&self.map, p.cell).is_some())
                .min_by_key(|p| (manhattan(at, p.cell).saturating_add(p.penalty), p.cell))
                .map(|p| p.cell);
            match best {
                Some(point) => Some((point, lengths)),
                // Nothing granted is usable: the nearest frontier is a backtracking point too.
                None => {
                    let (found, lengths) = nearest(&self.map, at, usable, 1);
                    found.first().map(|(_, point)| (*point, lengths))
                }
            }
        };
        let picked = match choice {
            Some((point, lengths)) if self.adopt(point, &lengths) => Some(point),
            _ => None,
        };
        self.send(Peer::Central, Message::Release { grant, picked });
        if picked.is_none() {
            self.idle(now, at);
        }
        self.advance(now);
    }

    // ----- messages ------------------------------------------------------------------------

    fn handle_robot_message(&mut self, now: Millis, from: Rank, message: Message) {
        let Some(view) = self.peers.get_mut(&from) else { return };
        view.last_heard = Some(now);
        view.suspect = false;
        match message {
            Message::Sensed { reading, next } => {
                if !self.size.contains(reading.at) {
                    return;
                }
                if let Some(view) = self.peers.get_mut(&from) {
                    view.next = next;
                }
                self.record_sensing(&reading, false);
            }
            Message::Call { auction, points } => self.handle_call(now, from, auction, points),
            Message::Bid { auction, costs } => {
                if let Mode::Auction(running) = &mut self.mode {
                    if running.id == auction {
                        running.record_bid(from, costs);
                        if running.is_complete() {
                            self.close_auction(now);
                            self.advance(now);
                        }
                    }
                }
            }
            Message::Decline { auction } => {
                if let Mode::Auction(running) = &mut self.mode {
                    if running.id == auction {
                        running.answered.insert(from);
                        if running.is_complete() {
                            self.close_auction(now);
                            self.advance(now);
                        }
                    }
                }
            }
            Message::Award { point, .. } => self.handle_award(now, from, point),
            Message::Reserve { point, cost } => {
                if let Some(view) = self.peers.get_mut(&from) {
                    view.reservation = point.filter(|p| self.size.contains(*p)).map(|p| (p, cost));
                }
                // A robot heading for our point with a shorter path makes us yield; that is
                // decided before our next step (`advance`).
            }
            // Station messages are not for robots.
            Message::Progress { .. } | Message::Request { .. } | Message::Grant { .. } | Message::Release { .. } => {}
        }
    }
}

impl CoverageNode for Robot {
    fn handle_start(&mut self, _now: Millis) {
        self.outputs.push_back(NodeOutput::Body(BodyCommand::Sense));
    }

    fn handle_body_report(&mut self, now: Millis, reading: SenseReading) {
        if !self.size.contains(reading.at) {
            return;
        }
        self.body_busy = false;
        self.next_step = None;
        self.at = Some(reading.at);
        self.record_sensing(&reading, true);
        let arrived = match self.mode {
            Mode::Starting => true,
            Mode::Return { target, .. } => target == reading.at,
            _ => false,
        };
        if arrived {
            // Spiral from here, with an obstacle on the RLS if there is one (5.3.1).
            let rls = self.params.reference_lateral_side;
            self.heading = starting_heading(self.size, reading.at, self.preferred, rls, |c| self.blocks_spiral(now, c));
            self.mode = Mode::Spiral;
            self.set_goal(None);
        }
        // What this step told us goes out before anything the decision sends (an auction call
        // or a request), so that teammates and the station decide on the same map.
        let mark = self.outputs.len();
        self.advance(now);
        let next = if self.variant == Variant::Bsa { None } else { self.next_step };
        let mut reports = Vec::new();
        for rank in &self.others {
            let message = Message::Sensed { reading, next };
            reports.push(NodeOutput::Send { to: Peer::Robot(*rank), message: CoverageMessage::Bsa(message) });
        }
        if self.variant == Variant::Cmi {
            let message = Message::Progress { at: reading.at, found: std::mem::take(&mut self.found) };
            reports.push(NodeOutput::Send { to: Peer::Central, message: CoverageMessage::Bsa(message) });
        }
        for (offset, report) in reports.into_iter().enumerate() {
            self.outputs.insert(mark + offset, report);
        }
    }

    fn handle_message(&mut self, now: Millis, from: Peer, message: CoverageMessage) {
        let CoverageMessage::Bsa(message) = message else { return };
        match from {
            Peer::Robot(rank) if rank != self.rank => self.handle_robot_message(now, rank, message),
            Peer::Central => {
                if let Message::Grant { grant, points } = message {
                    if self.variant == Variant::Cmi {
                        self.handle_grant(now, grant, points);
                    }
                }
            }
            Peer::Robot(_) => {}
        }
    }

    fn handle_timeout(&mut self, now: Millis) {
        match &self.mode {
            Mode::Auction(auction) if auction.deadline <= now => {
                self.close_auction(now);
                self.advance(now);
            }
            Mode::Requesting { deadline } if *deadline <= now => {
                self.note("the station is silent; choosing alone".to_owned());
                self.choose_alone(now);
                self.advance(now);
            }
            Mode::Waiting { until } if *until <= now => {
                self.need_point(now);
                self.advance(now);
            }
            _ => {}
        }
    }

    fn poll_output(&mut self) -> Option<NodeOutput> {
        self.outputs.pop_front()
    }

    fn poll_timeout(&self) -> Option<Millis> {
        match &self.mode {
            Mode::Auction(auction) => Some(auction.deadline),
            Mode::Requesting { deadline } => Some(*deadline),
            Mode::Waiting { until } => Some(*until),
            _ => None,
        }
    }

    fn is_finished(&self) -> bool {
        self.mode == Mode::Done
    }
}
