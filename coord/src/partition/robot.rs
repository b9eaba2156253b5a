//! Steps 1-4 of the pipeline (thesis 6.6) as one robot does them, a node a host drives through
//! [`crate::host::Driver`] like every other: the robot-node process on a live fleet, the
//! in-process fleet of `sim-host` on the virtual one.
//!
//! What the robot decides, and what the world does for it:
//! - **Step 1, dispersion** (6.5.2, 6.8.1): each step the world reports what the robot's 12
//!   proximity sensors read, the peers it sees and how fast its body actually moved
//!   ([`PartitionObservation::Sensed`]); the robot answers with the velocity of
//!   [`dispersion_step`], its own rule. The world moves every body in lockstep and applies the
//!   fleet's stopping rule ([`super::dispersion::Lockstep`]), then tells each robot the cell it
//!   came to rest in ([`PartitionObservation::Placed`]). KH starts there at once, from its random
//!   cells.
//! - **Step 2, Voronoi cells**: every robot tells every other where it stands
//!   ([`PartitionMessage::Generator`]); with all positions known, the Euclidean Voronoi cell of
//!   each robot is fixed.
//! - **Step 3, the boundary walk**: the robot asks its body to walk its cell
//!   ([`PartitionCommand::Discover`] with the generators) and learns its territory and the
//!   portions of its cell it cannot reach ([`PartitionObservation::Discovered`], computed by the
//!   world exactly as [`super::kh::discover_cell`]: the flood fill gives the set a Bug-2 walk
//!   discovers). It then walks the bounds of its territory ([`PartitionCommand::Walk`]), and
//!   walks them again after every auction it wins, as [`super::kh::kh`] does; the walks cost time
//!   and distance and change nothing else.
//! - **Step 4, auctions**, between the robots with messages. The order is [`super::kh::kh`]'s:
//!   rounds, in each round the robots take turns in rank order (a gavel passed from rank to
//!   rank, [`PartitionMessage::Gavel`]), each auctioning its pending portions largest first
//!   (ties: lower first cell). For each portion the auctioneer calls for bids from every other
//!   robot ([`PartitionMessage::Call`]); a robot bids the area it holds if its territory touches
//!   the portion ([`super::kh::bid`]); the lowest bid wins, ties to the lower rank
//!   ([`super::kh::auction_winner`]); the winner is told ([`PartitionMessage::Award`]) and takes
//!   the portion. A round that sells nothing ends the auctions with every robot keeping its
//!   unsold portions; a round that leaves nothing pending ends them too
//!   ([`PartitionMessage::Finish`], from the last rank).
//!
//! # Why messages carry award counts
//!
//! Messages from one sender arrive in order, but from different senders they may not: robot 2
//! may hear robot 1's call for bids before robot 0's award that grew its territory, and would
//! then bid too little. So the gavel carries how many awards each robot has been sent so far,
//! and a call for bids and the finish carry the receiver's count: a robot bids, starts its turn
//! or finishes only once it has taken that many awards. The result is then exactly
//! [`super::kh::kh`]'s, whatever the delivery delays, which the in-process fleet's tests check
//! against it.
//!
//! Failures: a robot killed during a live partition run is not handled yet (the orchestrator
//! refuses `--kill` for the live mission); the simulated pipeline has the rule
//! ([`super::kh::DeathStage`]).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::dispersion::{dispersion_step, DispersionParams, Displacement, Peer, Sensing, SENSOR_COUNT};
use super::kh::{auction_winner, bid};
use super::pipeline::RobotStages;
use super::{CellIndex, Floor, PartitionError};
use crate::coverage::Rank;
use crate::host::node::{Family, HostedNode, Input, Milestone, NodeId, Output};
use crate::time::Millis;

/// A set of cells as runs of consecutive indices, `(first, length)`, ascending and disjoint: a
/// room of a 0.05 m map is a few hundred runs where its cell list would be tens of thousands
/// of indices, so territories and portions fit in a message.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CellRuns(pub Vec<(u32, u32)>);

impl CellRuns {
    /// The runs of `cells`, which must be ascending (as [`super::kh::CellDiscovery`] lists them).
    pub fn from_sorted(cells: &[CellIndex]) -> CellRuns {
        let mut runs: Vec<(u32, u32)> = Vec::new();
        for &cell in cells {
            let cell = cell as u32;
            match runs.last_mut() {
                Some((first, len)) if *first + *len == cell => *len += 1,
                _ => runs.push((cell, 1)),
            }
        }
        CellRuns(runs)
    }

    /// The cells, ascending.
    pub fn cells(&self) -> impl Iterator<Item = CellIndex> + '_ {
        self.0.iter().flat_map(|&(first, len)| (first..first + len).map(|c| c as CellIndex))
    }

    /// How many cells.
    pub fn len(&self) -> usize {
        self.0.iter().map(|&(_, len)| len as usize).sum()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The first cell, if any.
    pub fn first(&self) -> Option<CellIndex> {
        self.0.first().map(|&(first, _)| first as CellIndex)
    }
}

/// What a partitioning robot needs to know before it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct PartitionSetup {
    /// Its rank; the team is ranks `0..team`.
    pub rank: usize,
    /// The team's size.
    pub team: usize,
    /// The floor's size in cells (the robot does not know the floor, only its extent and
    /// grid, which fix the geometry of Voronoi cells and adjacency).
    pub height: usize,
    /// See `height`.
    pub width: usize,
    /// Step 1's parameters.
    pub dispersion: DispersionParams,
}

/// A message between partitioning robots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum PartitionMessage {
    /// Step 2: the sender stands in `cell`.
    Generator {
        /// Its cell.
        cell: u32,
    },
    /// Step 4: the sender auctions `portion` (its `auction`-th auction); answer with a bid once
    /// you have taken `awards_to_you` awards.
    Call {
        /// The auctioneer's own count of its auctions, from 0.
        auction: u32,
        /// The portion.
        portion: CellRuns,
        /// Awards the receiver must have taken before it bids (see the module docs).
        awards_to_you: u32,
    },
    /// Step 4: the answer to `Call`: the area held, if the bidder's territory touches the portion.
    Bid {
        /// The auction answered.
        auction: u32,
        /// Cells held, or `None` for no bid.
        held: Option<u64>,
    },
    /// Step 4: the receiver won `portion`.
    Award {
        /// The auction won.
        auction: u32,
        /// The portion.
        portion: CellRuns,
    },
    /// Step 4: the receiver's turn to auction in `round`.
    Gavel {
        /// The round, from 1.
        round: u32,
        /// Whether anything was sold in this round so far.
        sold: bool,
        /// Whether an auctioneer of this round kept a portion nobody bid for.
        pending: bool,
        /// Awards sent to each rank so far.
        awards: Vec<u32>,
    },
    /// Step 4 is over: finish once you have taken `awards_to_you` awards; with `keep_unsold`,
    /// keep your pending portions (a round sold nothing).
    Finish {
        /// Keep what did not sell.
        keep_unsold: bool,
        /// Awards the receiver must have taken first.
        awards_to_you: u32,
    },
}

/// What the world reports to a partitioning robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum PartitionObservation {
    /// Step 1: the sensors at the start of dispersion step `step` and the body's velocity over
    /// the last step.
    Sensed {
        /// The step, from 0.
        step: u32,
        /// The sensing.
        sensing: Sensing,
        /// How fast the body moved in the last step, m/s.
        velocity: Displacement,
    },
    /// Step 1 is over: the robot rests in `cell` (KH: its random start).
    Placed {
        /// The cell.
        cell: u32,
        /// Dispersion steps the fleet took (0 without dispersion).
        steps: u32,
    },
    /// Step 3: the robot's territory and the portions of its cell it cannot reach.
    Discovered {
        /// The territory.
        territory: CellRuns,
        /// The portions, listed by first cell.
        portions: Vec<CellRuns>,
    },
    /// A walk of the territory's bounds is done: it passed `cells` cell sides.
    Walked {
        /// Moves made.
        cells: u64,
    },
}

/// What a partitioning robot asks of its body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum PartitionCommand {
    /// Step 1: move at `velocity` (m/s) during step `step`.
    Velocity {
        /// The step answered.
        step: u32,
        /// The velocity.
        velocity: Displacement,
    },
    /// Step 3: walk the cell these generators (rank order) give this robot and report it.
    Discover {
        /// Every robot's cell, by rank.
        generators: Vec<u32>,
    },
    /// Take `added` into the territory and walk the territory's bounds.
    Walk {
        /// Cells new to the territory (the whole territory the first time).
        added: CellRuns,
    },
}

/// A partitioning robot's trace event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartitionEvent {
    /// Step 1 ended with the robot in `cell`.
    Placed {
        /// The cell.
        cell: u32,
        /// Dispersion steps the fleet took.
        steps: u32,
    },
    /// Step 3: the robot found its territory and its cell's other portions.
    Discovered {
        /// Cells of the territory.
        territory_cells: usize,
        /// Portions to auction.
        portions: usize,
    },
    /// Step 4: this robot auctioned a portion.
    AuctionHeld {
        /// The round.
        round: u32,
        /// The portion's size in cells.
        portion_cells: usize,
        /// The bids, `(rank, held)`, in rank order.
        bids: Vec<(u16, u64)>,
        /// Who won; `None`: nobody bid, the portion waits for the next round.
        winner: Option<u16>,
    },
    /// The robot is done: its final territory and the cells it walked.
    Finished {
        /// The territory.
        territory: CellRuns,
        /// Cell sides walked in steps 3 and 4.
        walked_cells: u64,
        /// Portions kept unsold because a round sold nothing (each counts as an auction, as in
        /// [`super::kh::KhOutcome::auctions`]).
        kept_unsold: u32,
    },
}

/// The partitioning robots of chapter 6 (steps 1-4).
#[derive(Debug)]
pub enum PartitionFamily {}

impl Family for PartitionFamily {
    type Start = ();
    type Message = PartitionMessage;
    type Observation = PartitionObservation;
    type Command = PartitionCommand;
    type Event = PartitionEvent;

    fn milestone(_event: &PartitionEvent) -> Option<Milestone> {
        None
    }
}

/// The auction the robot is running.
#[derive(Debug)]
struct OpenAuction {
    id: u32,
    portion: Vec<CellIndex>,
    /// Bids by rank; `Some(None)`: answered without a bid.
    answers: Vec<Option<Option<u64>>>,
}

/// The robot's turn with the gavel.
#[derive(Debug)]
struct Turn {
    round: u32,
    sold: bool,
    pending: bool,
    awards: Vec<u32>,
    queue: VecDeque<Vec<CellIndex>>,
    unsold: Vec<Vec<CellIndex>>,
    open: Option<OpenAuction>,
}

/// A call for bids waiting for awards still in flight.
#[derive(Debug)]
struct WaitingCall {
    from: usize,
    auction: u32,
    portion: CellRuns,
    awards_to_you: u32,
}

/// One partitioning robot: see the module docs.
#[derive(Debug)]
pub struct PartitionRobot {
    setup: PartitionSetup,
    /// The plane the robot reasons on: its grid, every cell free (it does not know the walls;
    /// it only needs adjacency).
    plane: Floor,
    generators: Vec<Option<u32>>,
    placed: bool,
    asked_for_cell: bool,
    discovered: bool,
    owned: Vec<bool>,
    area: usize,
    /// Portions the robot auctions at its next turn (after its turn: the ones that did not sell).
    pending: Vec<Vec<CellIndex>>,
    awards_taken: u32,
    calls: Vec<WaitingCall>,
    gavel: Option<PartitionMessage>,
    turn: Option<Turn>,
    auctions_held: u32,
    finish: Option<(bool, u32)>,
    walks_outstanding: u32,
    walked_cells: u64,
    done: bool,
    outputs: VecDeque<Output<PartitionFamily>>,
}

impl PartitionRobot {
    /// A robot that has not started. Errors: a rank outside the team, an empty floor, or
    /// dispersion parameters [`DispersionParams::validate`] refuses.
    pub fn new(setup: PartitionSetup) -> Result<PartitionRobot, PartitionError> {
        setup.dispersion.validate()?;
        if setup.rank >= setup.team {
            return Err(PartitionError::InvalidParameter {
                name: "rank",
                reason: format!("rank {} is not in a team of {}", setup.rank, setup.team),
            });
        }
        let plane = Floor::new(setup.height, setup.width, vec![true; setup.height * setup.width], 1.0)?;
        Ok(PartitionRobot {
            generators: vec![None; setup.team],
            owned: vec![false; plane.len()],
            plane,
            setup,
            placed: false,
            asked_for_cell: false,
            discovered: false,
            area: 0,
            pending: Vec::new(),
            awards_taken: 0,
            calls: Vec::new(),
            gavel: None,
            turn: None,
            auctions_held: 0,
            finish: None,
            walks_outstanding: 0,
            walked_cells: 0,
            done: false,
            outputs: VecDeque::new(),
        })
    }

    /// Whether the robot has finished steps 1-4.
    pub fn is_done(&self) -> bool {
        self.done
    }

    fn me(&self) -> usize {
        self.setup.rank
    }

    fn send(&mut self, to: usize, message: PartitionMessage) {
        self.outputs.push_back(Output::Send { to: NodeId::Robot(Rank(to as u16)), message });
    }

    fn others(&self) -> impl Iterator<Item = usize> {
        let me = self.me();
        (0..self.setup.team).filter(move |&r| r != me)
    }

    fn on_sensed(&mut self, step: u32, sensing: &Sensing, velocity: Displacement) {
        if self.placed {
            return;
        }
        let velocity = dispersion_step(self.me(), velocity, sensing, &self.setup.dispersion);
        self.outputs.push_back(Output::Command(PartitionCommand::Velocity { step, velocity }));
    }

    fn on_placed(&mut self, cell: u32, steps: u32) {
        if self.placed {
            return;
        }
        self.placed = true;
        self.outputs.push_back(Output::Event(PartitionEvent::Placed { cell, steps }));
        let me = self.me();
        self.generators[me] = Some(cell);
        for to in self.others().collect::<Vec<_>>() {
            self.send(to, PartitionMessage::Generator { cell });
        }
        self.ask_for_cell();
    }

    fn ask_for_cell(&mut self) {
        if !self.placed || self.discovered {
            return;
        }
        if self.asked_for_cell {
            return;
        }
        let Some(generators) = self.generators.iter().copied().collect::<Option<Vec<u32>>>() else { return };
        self.asked_for_cell = true;
        self.outputs.push_back(Output::Command(PartitionCommand::Discover { generators }));
    }

    fn on_discovered(&mut self, territory: CellRuns, portions: Vec<CellRuns>) {
        if self.discovered {
            return;
        }
        self.discovered = true;
        let cells: Vec<CellIndex> = territory.cells().collect();
        self.own(&cells);
        self.outputs.push_back(Output::Event(PartitionEvent::Discovered { territory_cells: self.area, portions: portions.len() }));
        self.pending = portions.iter().map(|p| p.cells().collect()).collect();
        self.walk(territory);
        if self.me() == 0 {
            self.gavel = Some(PartitionMessage::Gavel { round: 1, sold: false, pending: false, awards: vec![0; self.setup.team] });
        }
        self.progress();
    }

    fn walk(&mut self, added: CellRuns) {
        self.walks_outstanding += 1;
        self.outputs.push_back(Output::Command(PartitionCommand::Walk { added }));
    }

    /// Adds `portion` (ascending, as every portion here is: they come from [`CellRuns`]) to the
    /// territory.
    fn own(&mut self, portion: &[CellIndex]) {
        for &cell in portion {
            if let Some(slot) = self.owned.get_mut(cell) {
                *slot = true;
            }
        }
        self.area += portion.len();
    }

    /// Wins `portion`: owns it and walks the new bounds.
    fn take(&mut self, portion: &[CellIndex]) {
        self.own(portion);
        self.walk(CellRuns::from_sorted(portion));
    }

    fn my_bid(&self, portion: &[CellIndex]) -> Option<u64> {
        bid(&self.plane, portion, |c| self.owned.get(c) == Some(&true), self.area).map(|b| b as u64)
    }

    /// Does whatever waited for discovery or for awards in flight: answer calls, take the
    /// gavel, finish.
    fn progress(&mut self) {
        if !self.discovered || self.done {
            return;
        }
        let ready: Vec<WaitingCall> = {
            let taken = self.awards_taken;
            let (ready, waiting) = std::mem::take(&mut self.calls).into_iter().partition(|c| c.awards_to_you <= taken);
            self.calls = waiting;
            ready
        };
        for call in ready {
            let portion: Vec<CellIndex> = call.portion.cells().collect();
            let held = self.my_bid(&portion);
            self.send(call.from, PartitionMessage::Bid { auction: call.auction, held });
        }
        if let Some(PartitionMessage::Gavel { awards, .. }) = &self.gavel {
            if awards.get(self.me()).copied().unwrap_or(0) <= self.awards_taken {
                if let Some(PartitionMessage::Gavel { round, sold, pending, awards }) = self.gavel.take() {
                    self.start_turn(round, sold, pending, awards);
                }
            }
        }
        self.try_finish();
    }

    fn start_turn(&mut self, round: u32, sold: bool, pending: bool, awards: Vec<u32>) {
        let mut queue = std::mem::take(&mut self.pending);
        queue.sort_by(|a, b| b.len().cmp(&a.len()).then(a.first().cmp(&b.first())));
        self.turn = Some(Turn { round, sold, pending, awards, queue: queue.into(), unsold: Vec::new(), open: None });
        self.next_auction();
    }

    fn next_auction(&mut self) {
        let me = self.me();
        let Some(portion) = self.turn.as_mut().and_then(|turn| turn.queue.pop_front()) else {
            self.end_turn();
            return;
        };
        let id = self.auctions_held;
        self.auctions_held += 1;
        let mut answers = vec![None; self.setup.team];
        answers[me] = Some(self.my_bid(&portion));
        let runs = CellRuns::from_sorted(&portion);
        let Some(turn) = self.turn.as_mut() else { return };
        let awards = turn.awards.clone();
        turn.open = Some(OpenAuction { id, portion, answers });
        for to in self.others().collect::<Vec<_>>() {
            let awards_to_you = awards.get(to).copied().unwrap_or(0);
            self.send(to, PartitionMessage::Call { auction: id, portion: runs.clone(), awards_to_you });
        }
        self.maybe_close_auction();
    }

    fn on_bid(&mut self, from: usize, auction: u32, held: Option<u64>) {
        let Some(open) = self.turn.as_mut().and_then(|t| t.open.as_mut()) else { return };
        if open.id != auction {
            return;
        }
        if let Some(slot) = open.answers.get_mut(from) {
            *slot = Some(held);
        }
        self.maybe_close_auction();
    }

    fn maybe_close_auction(&mut self) {
        let me = self.me();
        let Some(turn) = self.turn.as_mut() else { return };
        let Some(open) = turn.open.as_ref() else { return };
        if open.answers.iter().any(Option::is_none) {
            return;
        }
        let Some(open) = turn.open.take() else { return };
        let bids: Vec<(usize, usize)> =
            open.answers.iter().enumerate().filter_map(|(rank, answer)| answer.flatten().map(|held| (rank, held as usize))).collect();
        let winner = auction_winner(&bids);
        let round = turn.round;
        let event = PartitionEvent::AuctionHeld {
            round,
            portion_cells: open.portion.len(),
            bids: bids.iter().map(|&(r, held)| (r as u16, held as u64)).collect(),
            winner: winner.map(|w| w as u16),
        };
        match winner {
            None => turn.unsold.push(open.portion),
            Some(winner) => {
                turn.sold = true;
                if winner != me {
                    if let Some(count) = turn.awards.get_mut(winner) {
                        *count += 1;
                    }
                }
                self.outputs.push_back(Output::Event(event));
                if winner == me {
                    self.take(&open.portion);
                } else {
                    let portion = CellRuns::from_sorted(&open.portion);
                    self.send(winner, PartitionMessage::Award { auction: open.id, portion });
                }
                self.next_auction();
                return;
            }
        }
        self.outputs.push_back(Output::Event(event));
        self.next_auction();
    }

    fn end_turn(&mut self) {
        let me = self.me();
        let Some(turn) = self.turn.take() else { return };
        let pending = turn.pending || !turn.unsold.is_empty();
        self.pending = turn.unsold;
        let last = me + 1 == self.setup.team;
        let next = if last { 0 } else { me + 1 };
        if !last {
            self.hand_gavel(next, PartitionMessage::Gavel { round: turn.round, sold: turn.sold, pending, awards: turn.awards });
            return;
        }
        if !turn.sold || !pending {
            let keep_unsold = !turn.sold;
            for to in self.others().collect::<Vec<_>>() {
                let awards_to_you = turn.awards.get(to).copied().unwrap_or(0);
                self.send(to, PartitionMessage::Finish { keep_unsold, awards_to_you });
            }
            self.finish = Some((keep_unsold, turn.awards.get(me).copied().unwrap_or(0)));
            self.try_finish();
        } else {
            self.hand_gavel(next, PartitionMessage::Gavel { round: turn.round + 1, sold: false, pending: false, awards: turn.awards });
        }
    }

    fn hand_gavel(&mut self, to: usize, gavel: PartitionMessage) {
        if to == self.me() {
            self.gavel = Some(gavel);
            self.progress();
        } else {
            self.send(to, gavel);
        }
    }

    fn try_finish(&mut self) {
        let Some((keep_unsold, awards_to_you)) = self.finish else { return };
        if self.done || !self.discovered || self.awards_taken < awards_to_you || self.walks_outstanding > 0 {
            return;
        }
        let mut kept_unsold = 0;
        if keep_unsold {
            // The no-progress rule of `kh`: unsold portions stay with their auctioneer, unwalked.
            for portion in std::mem::take(&mut self.pending) {
                kept_unsold += 1;
                self.own(&portion);
            }
        }
        self.done = true;
        let territory: Vec<CellIndex> = (0..self.owned.len()).filter(|&c| self.owned[c]).collect();
        let territory = CellRuns::from_sorted(&territory);
        self.outputs.push_back(Output::Event(PartitionEvent::Finished { territory, walked_cells: self.walked_cells, kept_unsold }));
    }

    fn on_message(&mut self, from: usize, message: PartitionMessage) {
        match message {
            PartitionMessage::Generator { cell } => {
                if let Some(slot) = self.generators.get_mut(from) {
                    *slot = Some(cell);
                }
                self.ask_for_cell();
            }
            PartitionMessage::Call { auction, portion, awards_to_you } => {
                self.calls.push(WaitingCall { from, auction, portion, awards_to_you });
                self.progress();
            }
            PartitionMessage::Bid { auction, held } => self.on_bid(from, auction, held),
            PartitionMessage::Award { portion, .. } => {
                let cells: Vec<CellIndex> = portion.cells().collect();
                self.awards_taken += 1;
                self.take(&cells);
                self.progress();
            }
            gavel @ PartitionMessage::Gavel { .. } => {
                self.gavel = Some(gavel);
                self.progress();
            }
            PartitionMessage::Finish { keep_unsold, awards_to_you } => {
                self.finish = Some((keep_unsold, awards_to_you));
                self.progress();
            }
        }
    }
}

impl HostedNode<PartitionFamily> for PartitionRobot {
    fn handle(&mut self, _now: Millis, input: Input<PartitionFamily>) {
        match input {
            Input::Start(()) => {}
            Input::Message { from: NodeId::Robot(rank), message } if usize::from(rank.0) < self.setup.team => {
                self.on_message(usize::from(rank.0), message);
            }
            Input::Message { .. } => {}
            Input::Observation(PartitionObservation::Sensed { step, sensing, velocity }) => self.on_sensed(step, &sensing, velocity),
            Input::Observation(PartitionObservation::Placed { cell, steps }) => self.on_placed(cell, steps),
            Input::Observation(PartitionObservation::Discovered { territory, portions }) => self.on_discovered(territory, portions),
            Input::Observation(PartitionObservation::Walked { cells }) => {
                self.walks_outstanding = self.walks_outstanding.saturating_sub(1);
                self.walked_cells += cells;
                self.try_finish();
            }
            Input::Timeout | Input::PeerDown(_) => {}
        }
    }

    fn poll_output(&mut self) -> Option<Output<PartitionFamily>> {
        self.outputs.pop_front()
    }

    fn poll_timeout(&self) -> Option<Millis> {
        None
    }
}

/// What a supervisor (the orchestrator of a live fleet, the simulated host's in-process fleet)
/// gathers from the robots' events: where each came to rest, its final territory and walks, and
/// the auctions that placed a portion. Both hosts read the events through this one type.
#[derive(Debug, Clone, Default)]
pub struct RobotReports {
    placed: Vec<Option<CellIndex>>,
    finished: Vec<Option<(CellRuns, u64)>>,
    auctions: usize,
    dispersion_steps: usize,
}

impl RobotReports {
    /// Reports of a team of `team` robots, none in yet.
    pub fn new(team: usize) -> RobotReports {
        RobotReports { placed: vec![None; team], finished: vec![None; team], auctions: 0, dispersion_steps: 0 }
    }

    /// Takes robot `rank`'s event (ranks outside the team are ignored).
    pub fn record(&mut self, rank: usize, event: &PartitionEvent) {
        if rank >= self.placed.len() {
            return;
        }
        match event {
            PartitionEvent::Placed { cell, steps } => {
                self.placed[rank] = Some(*cell as CellIndex);
                self.dispersion_steps = self.dispersion_steps.max(*steps as usize);
            }
            PartitionEvent::AuctionHeld { winner: Some(_), .. } => self.auctions += 1,
            PartitionEvent::Finished { territory, walked_cells, kept_unsold } => {
                self.finished[rank] = Some((territory.clone(), *walked_cells));
                self.auctions += *kept_unsold as usize;
            }
            PartitionEvent::AuctionHeld { winner: None, .. } | PartitionEvent::Discovered { .. } => {}
        }
    }

    /// The ranks that have not reported their final territory.
    pub fn unfinished(&self) -> Vec<usize> {
        (0..self.finished.len()).filter(|&r| self.finished[r].is_none()).collect()
    }

    /// The pipeline's view of steps 1-4 on a floor of `cells` cells, once every robot has
    /// finished; `None` before.
    pub fn stages(&self, cells: usize) -> Option<RobotStages> {
        let placed = self.placed.iter().copied().collect::<Option<Vec<_>>>()?;
        let mut territory = vec![0u32; cells];
        let mut walked_cells = Vec::with_capacity(self.finished.len());
        for (rank, done) in self.finished.iter().enumerate() {
            let (runs, walked) = done.as_ref()?;
            for cell in runs.cells() {
                if let Some(slot) = territory.get_mut(cell) {
                    *slot = rank as u32 + 1;
                }
            }
            walked_cells.push(*walked as usize);
        }
        Some(RobotStages { placed, territory, walked_cells, dispersion_steps: self.dispersion_steps, auctions: self.auctions })
    }
}

/// A sensing as the wire carries it: the 12 ranges and the peers' offsets.
pub fn sensing_from_parts(ranges: [Option<f64>; SENSOR_COUNT], peers: &[(u16, [f64; 2])]) -> Sensing {
    Sensing {
        ranges,
        peers: peers.iter().map(|&(rank, [x, y])| Peer { rank: usize::from(rank), offset: Displacement::new(x, y) }).collect(),
    }
}

#[cfg(test)]
mod tests;
