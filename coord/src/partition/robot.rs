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
//! # Deaths
//!
//! The rule is [`super::kh::kh`]'s ([`super::kh::DeathStage`]), and the host tells a robot of a
//! death with [`Input::PeerDown`] (the orchestrator reaps the killed process and tells every
//! node; the simulated host does the same in-process). A robot that learns of a death:
//! - leaves it out of step 2 only if the world did not place it (its `Placed` lists the robots
//!   gone before step 1 ended): a robot placed told its position before anything could kill it;
//! - counts it as no bid in an auction waiting for its answer, and calls it no more;
//! - never hands the gavel to it: the gavel goes to the next rank only once that rank has said
//!   it is ready ([`PartitionMessage::Ready`], sent when it knows its cell) or is known dead, and
//!   it carries the ranks known dead, so every later holder skips them;
//! - starts the first round itself if every lower rank died before it was ready (a robot that
//!   was ready had started the rounds, or handed the gavel on, itself).
//!
//! One assumption about delivery: the news of a death reaches a robot after whatever the dead
//! robot sent it before dying (live, the news needs the robot's last event to reach the
//! orchestrator, a SIGKILL and a reap, and a message back, while the robot's own messages went
//! straight to their receivers; the simulated host delivers the news on the dead robot's own
//! channel, after them).
//!
//! When the auctions would end and the gavel names a death not yet swept, the last rank hands the
//! gavel to the lowest survivor for a sweep instead of finishing: that robot asks every survivor
//! to settle (take the awards the gavel counts and finish its walks) and to tell it the portions
//! it has pending ([`PartitionMessage::Settle`], [`PartitionMessage::Settled`]), then asks the
//! world which free cells no survivor holds ([`PartitionCommand::Unowned`]), takes those not
//! pending anywhere as portions of its own, one per 4-connected piece
//! ([`super::kh::orphan_pieces`]), and starts the next round. Causality makes the world's answer
//! exact: a survivor settles only after the world has answered its last walk, so every cell a
//! survivor took has reached the world before the question.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::dispersion::{dispersion_step, DispersionParams, Displacement, Peer, Sensing, SENSOR_COUNT};
use super::kh::{auction_winner, bid, orphan_pieces, DeathStage};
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
    /// Step 3: the sender knows its cell and takes part in the auctions (the gavel may come).
    Ready,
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
    /// Step 4: the receiver's turn to auction in `round` (or, with `sweep`, to sweep the dead
    /// robots' land first).
    Gavel(Gavel),
    /// The sweep: settle once you have taken `awards_to_you` awards (and finished your walks),
    /// then answer with `Settled`.
    Settle {
        /// Awards the receiver must have taken first.
        awards_to_you: u32,
    },
    /// The answer to `Settle`: the portions the sender has pending.
    Settled {
        /// Its pending portions.
        pending: Vec<CellRuns>,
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

/// The gavel of step 4: whose turn it is and what the round has done so far.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Gavel {
    /// The round, from 1.
    pub round: u32,
    /// Whether anything was sold in this round so far.
    pub sold: bool,
    /// Whether an auctioneer of this round kept a portion nobody bid for.
    pub pending: bool,
    /// Awards sent to each rank so far.
    pub awards: Vec<u32>,
    /// Ranks known dead, ascending.
    pub dead: Vec<u16>,
    /// Dead ranks whose land has been swept (or who had none), ascending.
    pub swept: Vec<u16>,
    /// The receiver (the lowest survivor) sweeps before its turn.
    pub sweep: bool,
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
        /// Ranks whose bodies had left the floor by then (killed before step 2): they are no
        /// Voronoi generators. Every other robot was placed and tells its position, dead later
        /// or not, so whom step 2 waits for never depends on when news of a death arrives.
        absent: Vec<u16>,
    },
    /// The sweep: the free cells no survivor holds (the world's record of the walks).
    Unowned {
        /// The cells.
        cells: CellRuns,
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
        /// Every robot's cell, by rank; `None` for a robot dead before step 2 (no generator).
        generators: Vec<Option<u32>>,
    },
    /// The sweep: which free cells does no robot hold but the `dead` ones?
    Unowned {
        /// The ranks known dead.
        dead: Vec<u16>,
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
    /// Step 4: this robot was called for a bid for the first time (by `auctioneer`).
    FirstCall {
        /// Who called.
        auctioneer: u16,
    },
    /// Step 4: this robot swept the dead robots' land into `pieces` portions of its own.
    Swept {
        /// The dead ranks swept.
        dead: Vec<u16>,
        /// Portions made.
        pieces: usize,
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

    fn milestone(event: &PartitionEvent) -> Option<Milestone> {
        match event {
            PartitionEvent::Discovered { .. } => Some(Milestone::CellKnown),
            PartitionEvent::FirstCall { .. } => Some(Milestone::FirstCall),
            _ => None,
        }
    }
}

/// The milestone at which a robot killed at `stage` dies, for the host's trap
/// ([`crate::host::Driver::trap_at`]); `None` for a death before step 2, which the host carries
/// out before the mission starts.
pub fn death_milestone(stage: DeathStage) -> Option<Milestone> {
    match stage {
        DeathStage::BeforeVoronoi => None,
        DeathStage::AfterCellKnown => Some(Milestone::CellKnown),
        DeathStage::InAuction => Some(Milestone::FirstCall),
    }
}

/// The auction the robot is running.
#[derive(Debug)]
struct OpenAuction {
    id: u32,
    portion: Vec<CellIndex>,
    /// Bids by rank; `Some(None)`: answered without a bid (or dead).
    answers: Vec<Option<Option<u64>>>,
}

/// The robot's turn with the gavel.
#[derive(Debug)]
struct Turn {
    gavel: Gavel,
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

/// A sweep this robot runs (it is the lowest survivor).
#[derive(Debug)]
struct Sweep {
    gavel: Gavel,
    /// Survivors' pending portions, by rank, once they have settled.
    settled: Vec<Option<Vec<CellRuns>>>,
    /// The dead ranks the world was asked about (`None`: not asked yet).
    asked: Option<Vec<u16>>,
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
    called: bool,
    gavel: Option<Gavel>,
    /// A gavel waiting to be handed to a rank that is not ready yet.
    passing: Option<Gavel>,
    rounds_opened: bool,
    turn: Option<Turn>,
    sweep: Option<Sweep>,
    /// A sweep's request to settle: (sweeper, awards to take first).
    settle: Option<(usize, u32)>,
    dead: Vec<bool>,
    /// Ranks not placed in step 1 (dead before it ended): no generators.
    absent: Vec<bool>,
    ready: Vec<bool>,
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
            placed: false,
            asked_for_cell: false,
            discovered: false,
            area: 0,
            pending: Vec::new(),
            awards_taken: 0,
            calls: Vec::new(),
            called: false,
            gavel: None,
            passing: None,
            rounds_opened: false,
            turn: None,
            sweep: None,
            settle: None,
            dead: vec![false; setup.team],
            absent: vec![false; setup.team],
            ready: vec![false; setup.team],
            auctions_held: 0,
            finish: None,
            walks_outstanding: 0,
            walked_cells: 0,
            done: false,
            outputs: VecDeque::new(),
            setup,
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

    /// The other robots not known dead.
    fn others(&self) -> Vec<usize> {
        let me = self.me();
        (0..self.setup.team).filter(|&r| r != me && !self.dead[r]).collect()
    }

    fn known_dead(&self) -> Vec<u16> {
        (0..self.setup.team).filter(|&r| self.dead[r]).map(|r| r as u16).collect()
    }

    /// The lowest rank not known dead.
    fn first_survivor(&self) -> usize {
        (0..self.setup.team).find(|&r| !self.dead[r]).unwrap_or(self.me())
    }

    fn on_sensed(&mut self, step: u32, sensing: &Sensing, velocity: Displacement) {
        if self.placed {
            return;
        }
        let velocity = dispersion_step(self.me(), velocity, sensing, &self.setup.dispersion);
        self.outputs.push_back(Output::Command(PartitionCommand::Velocity { step, velocity }));
    }

    fn on_placed(&mut self, cell: u32, steps: u32, absent: &[u16]) {
        if self.placed {
            return;
        }
        self.placed = true;
        for &r in absent {
            if let Some(slot) = self.absent.get_mut(usize::from(r)) {
                *slot = true;
            }
        }
        self.outputs.push_back(Output::Event(PartitionEvent::Placed { cell, steps }));
        let me = self.me();
        self.generators[me] = Some(cell);
        for to in self.others() {
            self.send(to, PartitionMessage::Generator { cell });
        }
        self.ask_for_cell();
    }

    /// Step 3 once the position of every robot placed in step 1 is known.
    fn ask_for_cell(&mut self) {
        if !self.placed || self.discovered || self.asked_for_cell {
            return;
        }
        if (0..self.setup.team).any(|r| self.generators[r].is_none() && !self.absent[r]) {
            return;
        }
        self.asked_for_cell = true;
        let generators: Vec<Option<u32>> = (0..self.setup.team).map(|r| self.generators[r].filter(|_| !self.absent[r])).collect();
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
        for to in self.others() {
            self.send(to, PartitionMessage::Ready);
        }
        self.pending = portions.iter().map(|p| p.cells().collect()).collect();
        self.walk(territory);
        self.open_rounds();
        self.progress();
    }

    /// The lowest survivor starts the first round, once it knows its cell, unless a lower rank
    /// said it was ready before it died: that one started the rounds (a robot is ready and opens
    /// the rounds in one step), and the gavel is under way.
    fn open_rounds(&mut self) {
        if self.rounds_opened || !self.discovered || (0..self.me()).any(|r| !self.dead[r] || self.ready[r]) {
            return;
        }
        self.rounds_opened = true;
        // A robot dead before step 2 had no cell: nothing of it to sweep.
        let swept = (0..self.setup.team).filter(|&r| self.absent[r]).map(|r| r as u16).collect();
        self.gavel = Some(Gavel {
            round: 1,
            sold: false,
            pending: false,
            awards: vec![0; self.setup.team],
            dead: self.known_dead(),
            swept,
            sweep: false,
        });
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

    /// Does whatever waited for discovery, for awards in flight or for walks: answer calls,
    /// take the gavel, settle for a sweep, finish.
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
        if let Some((sweeper, awards_to_you)) = self.settle {
            if self.awards_taken >= awards_to_you && self.walks_outstanding == 0 {
                self.settle = None;
                let pending = self.pending.iter().map(|p| CellRuns::from_sorted(p)).collect();
                self.send(sweeper, PartitionMessage::Settled { pending });
            }
        }
        let due = self.gavel.as_ref().is_some_and(|g| g.awards.get(self.me()).copied().unwrap_or(0) <= self.awards_taken);
        if due {
            if let Some(mut gavel) = self.gavel.take() {
                for &r in &gavel.dead {
                    if let Some(slot) = self.dead.get_mut(usize::from(r)) {
                        *slot = true;
                    }
                }
                gavel.dead = self.known_dead();
                if gavel.sweep {
                    self.start_sweep(gavel);
                } else {
                    self.start_turn(gavel);
                }
            }
        }
        self.check_sweep();
        self.try_finish();
    }

    fn start_turn(&mut self, gavel: Gavel) {
        let mut queue = std::mem::take(&mut self.pending);
        queue.sort_by(|a, b| b.len().cmp(&a.len()).then(a.first().cmp(&b.first())));
        self.turn = Some(Turn { gavel, queue: queue.into(), unsold: Vec::new(), open: None });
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
        // The dead are answered already: no bid.
        let mut answers: Vec<Option<Option<u64>>> = self.dead.iter().map(|&d| d.then_some(None)).collect();
        answers[me] = Some(self.my_bid(&portion));
        let runs = CellRuns::from_sorted(&portion);
        let others = self.others();
        let Some(turn) = self.turn.as_mut() else { return };
        let awards = turn.gavel.awards.clone();
        turn.open = Some(OpenAuction { id, portion, answers });
        for to in others {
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
        let event = PartitionEvent::AuctionHeld {
            round: turn.gavel.round,
            portion_cells: open.portion.len(),
            bids: bids.iter().map(|&(r, held)| (r as u16, held as u64)).collect(),
            winner: winner.map(|w| w as u16),
        };
        match winner {
            None => turn.unsold.push(open.portion),
            Some(winner) => {
                turn.gavel.sold = true;
                if winner != me {
                    if let Some(count) = turn.gavel.awards.get_mut(winner) {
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
        let Some(turn) = self.turn.take() else { return };
        let mut gavel = turn.gavel;
        gavel.pending = gavel.pending || !turn.unsold.is_empty();
        gavel.dead = self.known_dead();
        self.pending = turn.unsold;
        self.forward(gavel);
    }

    /// Hands the gavel to the next surviving rank of the round once it is ready, or ends the
    /// round if there is none.
    fn forward(&mut self, mut gavel: Gavel) {
        gavel.dead = self.known_dead();
        let next = (self.me() + 1..self.setup.team).find(|&r| !self.dead[r]);
        match next {
            Some(next) if self.ready[next] => self.send(next, PartitionMessage::Gavel(gavel)),
            // Not ready yet: it may still die before it knows its cell (see `on_peer_down`).
            Some(_) => self.passing = Some(gavel),
            None => self.end_round(gavel),
        }
    }

    /// This robot is the last survivor of the round.
    fn end_round(&mut self, gavel: Gavel) {
        let me = self.me();
        let first = self.first_survivor();
        if gavel.sold && gavel.pending {
            let next = Gavel { round: gavel.round + 1, sold: false, pending: false, sweep: false, ..gavel };
            self.hand_gavel(first, next);
            return;
        }
        if gavel.dead.iter().any(|d| !gavel.swept.contains(d)) {
            self.hand_gavel(first, Gavel { sweep: true, ..gavel });
            return;
        }
        let keep_unsold = !gavel.sold;
        for to in self.others() {
            let awards_to_you = gavel.awards.get(to).copied().unwrap_or(0);
            self.send(to, PartitionMessage::Finish { keep_unsold, awards_to_you });
        }
        self.finish = Some((keep_unsold, gavel.awards.get(me).copied().unwrap_or(0)));
        self.try_finish();
    }

    fn hand_gavel(&mut self, to: usize, gavel: Gavel) {
        if to == self.me() {
            self.gavel = Some(gavel);
            self.progress();
        } else {
            self.send(to, PartitionMessage::Gavel(gavel));
        }
    }

    fn start_sweep(&mut self, gavel: Gavel) {
        for to in self.others() {
            let awards_to_you = gavel.awards.get(to).copied().unwrap_or(0);
            self.send(to, PartitionMessage::Settle { awards_to_you });
        }
        self.sweep = Some(Sweep { gavel, settled: vec![None; self.setup.team], asked: None });
        self.check_sweep();
    }

    /// Asks the world once every survivor has settled (this robot included: its awards are in,
    /// as it took the gavel, and its walks are done).
    fn check_sweep(&mut self) {
        let Some(sweep) = self.sweep.as_ref() else { return };
        if sweep.asked.is_some() || self.walks_outstanding > 0 {
            return;
        }
        if self.others().iter().any(|&r| sweep.settled[r].is_none()) {
            return;
        }
        let dead = self.known_dead();
        if let Some(sweep) = self.sweep.as_mut() {
            sweep.asked = Some(dead.clone());
        }
        self.outputs.push_back(Output::Command(PartitionCommand::Unowned { dead }));
    }

    fn on_unowned(&mut self, cells: CellRuns) {
        let Some(sweep) = self.sweep.take_if(|s| s.asked.is_some()) else { return };
        let mut unowned = vec![false; self.plane.len()];
        for cell in cells.cells() {
            if let Some(slot) = unowned.get_mut(cell) {
                *slot = true;
            }
        }
        let theirs: Vec<Vec<CellIndex>> = sweep.settled.iter().flatten().flatten().map(|p| p.cells().collect()).collect();
        let held: Vec<&[CellIndex]> = theirs.iter().chain(self.pending.iter()).map(Vec::as_slice).collect();
        let pieces = orphan_pieces(&self.plane, &unowned, &held);
        let swept = sweep.asked.unwrap_or_default();
        self.outputs.push_back(Output::Event(PartitionEvent::Swept { dead: swept.clone(), pieces: pieces.len() }));
        self.pending.extend(pieces);
        let gavel = Gavel { round: sweep.gavel.round + 1, sold: false, pending: false, swept, sweep: false, ..sweep.gavel };
        self.start_turn(gavel);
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

    /// A peer died (the host's failure detector, or the gavel's list).
    fn on_peer_down(&mut self, rank: usize) {
        if rank == self.me() || self.dead.get(rank) != Some(&false) {
            return;
        }
        self.dead[rank] = true;
        if let Some(open) = self.turn.as_mut().and_then(|t| t.open.as_mut()) {
            if let Some(slot @ None) = open.answers.get_mut(rank) {
                *slot = Some(None);
            }
        }
        self.maybe_close_auction();
        if let Some(gavel) = self.passing.take() {
            self.forward(gavel);
        }
        self.open_rounds();
        self.progress();
    }

    fn on_message(&mut self, from: usize, message: PartitionMessage) {
        match message {
            PartitionMessage::Generator { cell } => {
                if let Some(slot) = self.generators.get_mut(from) {
                    *slot = Some(cell);
                }
                self.ask_for_cell();
            }
            PartitionMessage::Ready => {
                if let Some(slot) = self.ready.get_mut(from) {
                    *slot = true;
                }
                if let Some(gavel) = self.passing.take() {
                    self.forward(gavel);
                }
            }
            PartitionMessage::Call { auction, portion, awards_to_you } => {
                if !self.called {
                    self.called = true;
                    self.outputs.push_back(Output::Event(PartitionEvent::FirstCall { auctioneer: from as u16 }));
                }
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
            PartitionMessage::Gavel(gavel) => {
                self.gavel = Some(gavel);
                self.progress();
            }
            PartitionMessage::Settle { awards_to_you } => {
                self.settle = Some((from, awards_to_you));
                self.progress();
            }
            PartitionMessage::Settled { pending } => {
                if let Some(slot) = self.sweep.as_mut().and_then(|s| s.settled.get_mut(from)) {
                    *slot = Some(pending);
                }
                self.check_sweep();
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
            Input::Observation(PartitionObservation::Placed { cell, steps, absent }) => self.on_placed(cell, steps, &absent),
            Input::Observation(PartitionObservation::Discovered { territory, portions }) => self.on_discovered(territory, portions),
            Input::Observation(PartitionObservation::Unowned { cells }) => self.on_unowned(cells),
            Input::Observation(PartitionObservation::Walked { cells }) => {
                self.walks_outstanding = self.walks_outstanding.saturating_sub(1);
                self.walked_cells += cells;
                self.progress();
            }
            Input::PeerDown { peer: NodeId::Robot(rank), .. } => self.on_peer_down(usize::from(rank.0)),
            Input::Timeout | Input::PeerDown { .. } => {}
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
    dead: Vec<bool>,
    auctions: usize,
    dispersion_steps: usize,
}

impl RobotReports {
    /// Reports of a team of `team` robots, none in yet.
    pub fn new(team: usize) -> RobotReports {
        RobotReports { placed: vec![None; team], finished: vec![None; team], dead: vec![false; team], auctions: 0, dispersion_steps: 0 }
    }

    /// Robot `rank` was killed: it will not finish, and whatever it reported of its territory
    /// is void (ranks outside the team are ignored).
    pub fn record_death(&mut self, rank: usize) {
        if let Some(slot) = self.dead.get_mut(rank) {
            *slot = true;
            self.finished[rank] = None;
        }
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
            PartitionEvent::AuctionHeld { winner: None, .. }
            | PartitionEvent::Discovered { .. }
            | PartitionEvent::FirstCall { .. }
            | PartitionEvent::Swept { .. } => {}
        }
    }

    /// The ranks alive that have not reported their final territory.
    pub fn unfinished(&self) -> Vec<usize> {
        (0..self.finished.len()).filter(|&r| self.finished[r].is_none() && !self.dead[r]).collect()
    }

    /// The ranks killed, ascending.
    pub fn dead(&self) -> Vec<usize> {
        (0..self.dead.len()).filter(|&r| self.dead[r]).collect()
    }

    /// Cells that two finished robots both claim (a broken death rule would show here; the
    /// merged map needs none).
    pub fn overlaps(&self, cells: usize) -> usize {
        let mut claims = vec![0u8; cells];
        for (runs, _) in self.finished.iter().flatten() {
            for cell in runs.cells() {
                if let Some(slot) = claims.get_mut(cell) {
                    *slot = slot.saturating_add(1);
                }
            }
        }
        claims.iter().filter(|&&c| c > 1).count()
    }

    /// The pipeline's view of steps 1-4 on a floor of `cells` cells, once every robot alive
    /// has finished; `None` before. A robot that died before it came to rest is placed at its
    /// start (`starts`, by rank), as the simulated pipeline leaves it.
    pub fn stages(&self, cells: usize, starts: &[CellIndex]) -> Option<RobotStages> {
        let placed = (0..self.placed.len())
            .map(|r| self.placed[r].or_else(|| self.dead[r].then(|| starts.get(r).copied()).flatten()))
            .collect::<Option<Vec<_>>>()?;
        let mut territory = vec![0u32; cells];
        let mut walked_cells = Vec::with_capacity(self.finished.len());
        for (rank, done) in self.finished.iter().enumerate() {
            if self.dead[rank] {
                walked_cells.push(0);
                continue;
            }
            let (runs, walked) = done.as_ref()?;
            for cell in runs.cells() {
                if let Some(slot) = territory.get_mut(cell) {
                    *slot = rank as u32 + 1;
                }
            }
            walked_cells.push(*walked as usize);
        }
        Some(RobotStages {
            placed,
            territory,
            walked_cells,
            dispersion_steps: self.dispersion_steps,
            auctions: self.auctions,
            dead: self.dead(),
        })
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
