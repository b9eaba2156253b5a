//! BSA-CMI's central station (thesis 5.8): the global list of backtracking points, handed to one
//! robot at a time.
//!
//! Robots report every covered cell and every backtracking point they find
//! ([`Message::Progress`]), so the list holds every point found and not yet covered or picked. A
//! robot whose spiral has ended asks for the list ([`Message::Request`]); the station grants it
//! to one robot at a time, in order of request ([`Message::Grant`]), and the robot answers with
//! its pick ([`Message::Release`]), which leaves the list.
//!
//! Penalties. The thesis penalises every point within σ of a picked point Δ by δ, so that the
//! next robots settle elsewhere, and is silent on how long a penalty lasts and whether penalties
//! add up. By default ([`PenaltyRule::WhileActive`]) a pick stays *active* while its robot works
//! from it, that is until the same robot asks again (or is presumed dead), and a point's penalty
//! is δ if it lies within σ (Manhattan, the metric of the cost) of some active pick, 0
//! otherwise: penalties do not stack, and are lifted when the robot that caused them has moved
//! on. [`PenaltyRule::Permanent`] is the literal reading: the points listed within σ of Δ when
//! Δ is picked carry δ from then on.
//!
//! Faults. The lock is a lease: if the holder has not released it within
//! [`Params::station_lease_ms`] the station passes it on, so a robot dying with the lock stalls
//! nobody for long. A late release is still honoured if its point is still listed. A robot
//! silent for [`Params::reservation_lease_ms`] is presumed dead: its active pick is dropped and,
//! if still uncovered, goes back to the list.
//!
//! The station does not know where robots are or what they cover beyond what they report.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use serde::{Deserialize, Serialize};

use super::search::manhattan;
use super::{GrantedPoint, Message, Params};
use crate::coverage::node::{CoverageEvent, CoverageMessage, CoverageNode, NodeEvent, NodeOutput, Peer, PlannerSetup};
use crate::coverage::{Rank, SenseReading};
use crate::grid::{Cell, GridSize};
use crate::time::Millis;

/// How long the penalty δ around a picked point lasts (5.8 does not say).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PenaltyRule {
    /// While the robot that picked the point works from it (until it asks again or is presumed
    /// dead); points near several active picks still carry δ once.
    #[default]
    WhileActive,
    /// From the pick on, for the points listed within σ at that moment.
    Permanent,
}

/// Who holds the station's lock, until when.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Lock {
    robot: Rank,
    grant: u64,
    deadline: Millis,
}

/// BSA-CMI's central station (5.8).
#[derive(Debug)]
pub struct Station {
    team: BTreeSet<Rank>,
    size: GridSize,
    params: Params,
    /// The global list of backtracking points, with their permanent penalties (always 0 under
    /// [`PenaltyRule::WhileActive`]).
    points: BTreeMap<Cell, u32>,
    /// Cells reported covered, so a late report of a point already covered does not list it.
    covered: Vec<bool>,
    /// Each robot's active pick Δ.
    picks: BTreeMap<Rank, Cell>,
    /// Where each robot last asked from.
    positions: BTreeMap<Rank, Cell>,
    last_heard: BTreeMap<Rank, Millis>,
    queue: VecDeque<Rank>,
    lock: Option<Lock>,
    grants: u64,
    outputs: VecDeque<NodeOutput>,
}

impl Station {
    /// At start-up.
    pub fn new(setup: &PlannerSetup) -> Self {
        Self {
            team: setup.team.iter().copied().collect(),
            size: setup.size,
            params: setup.params.bsa.clone(),
            points: BTreeMap::new(),
            covered: vec![false; setup.size.cell_count()],
            picks: BTreeMap::new(),
            positions: BTreeMap::new(),
            last_heard: BTreeMap::new(),
            queue: VecDeque::new(),
            lock: None,
            grants: 0,
            outputs: VecDeque::new(),
        }
    }

    /// The penalty of `point`: δ within σ of an active pick (5.8).
    pub fn penalty(&self, point: Cell) -> u32 {
        match self.params.penalty_rule {
            PenaltyRule::WhileActive if self.picks.values().any(|pick| manhattan(*pick, point) <= self.params.sigma) => self.params.delta,
            PenaltyRule::WhileActive => 0,
            PenaltyRule::Permanent => self.points.get(&point).copied().unwrap_or(0),
        }
    }

    /// The listed backtracking points.
    pub fn points(&self) -> impl Iterator<Item = Cell> + '_ {
        self.points.keys().copied()
    }

    /// The robot holding the lock, if any.
    pub fn lock_holder(&self) -> Option<Rank> {
        self.lock.map(|l| l.robot)
    }

    fn note(&mut self, what: String) {
        self.outputs.push_back(NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::Note { what })));
    }

    fn is_covered(&self, cell: Cell) -> bool {
        self.covered[self.size.index(cell)]
    }

    fn handle_progress(&mut self, at: Cell, found: Vec<Cell>) {
        if self.size.contains(at) {
            let idx = self.size.index(at);
            self.covered[idx] = true;
            self.points.remove(&at);
        }
        for point in found {
            if self.size.contains(point) && !self.is_covered(point) && !self.picks.values().any(|p| *p == point) {
                self.points.entry(point).or_insert(0);
            }
        }
    }

    fn handle_request(&mut self, now: Millis, from: Rank, at: Cell) {
        if !self.size.contains(at) {
            return;
        }
        self.positions.insert(from, at);
        // The robot has left its last pick behind: lift the penalty around it.
        if let Some(pick) = self.picks.remove(&from) {
            if !self.is_covered(pick) {
                self.points.entry(pick).or_insert(0);
            }
        }
        if self.lock.is_some_and(|l| l.robot == from) {
            // It gave up waiting for the grant it holds and asks again: the lock is free.
            self.lock = None;
        }
        if !self.queue.contains(&from) {
            self.queue.push_back(from);
        }
        self.grant_next(now);
    }

    fn handle_release(&mut self, now: Millis, from: Rank, grant: u64, picked: Option<Cell>) {
        let holds = self.lock.is_some_and(|l| l.robot == from && l.grant == grant);
        if let Some(point) = picked.filter(|p| self.size.contains(*p)) {
            // A late release is honoured too: the robot goes to its pick anyway, and the
            // penalty keeps the others away from it.
            self.points.remove(&point);
            self.picks.insert(from, point);
            if self.params.penalty_rule == PenaltyRule::Permanent {
                let (sigma, delta) = (self.params.sigma, self.params.delta);
                for (cell, penalty) in self.points.iter_mut() {
                    if manhattan(*cell, point) <= sigma {
                        *penalty = delta;
                    }
                }
            }
        }
        if holds {
            self.lock = None;
            self.grant_next(now);
        }
    }

    /// Grants the lock to the first robot waiting, with the points cheapest for it.
    fn grant_next(&mut self, now: Millis) {
        if self.lock.is_some() {
            return;
        }
        while let Some(robot) = self.queue.pop_front() {
            let Some(at) = self.positions.get(&robot).copied() else { continue };
            let mut costed: Vec<(u32, Cell, u32)> = self
                .points
                .keys()
                .map(|p| {
                    let penalty = self.penalty(*p);
                    (manhattan(at, *p).saturating_add(penalty), *p, penalty)
                })
                .collect();
            costed.sort_unstable();
            costed.truncate(self.params.grant_points);
            let points = costed.into_iter().map(|(_, cell, penalty)| GrantedPoint { cell, penalty }).collect();
            self.grants += 1;
            let grant = self.grants;
            self.lock = Some(Lock { robot, grant, deadline: now.plus(self.params.station_lease_ms) });
            self.outputs
                .push_back(NodeOutput::Send { to: Peer::Robot(robot), message: CoverageMessage::Bsa(Message::Grant { grant, points }) });
            return;
        }
    }

    fn pick_expiry(&self) -> Option<Millis> {
        self.picks.keys().filter_map(|r| self.last_heard.get(r)).map(|t| t.plus(self.params.reservation_lease_ms)).min()
    }
}

impl CoverageNode for Station {
    fn handle_start(&mut self, _now: Millis) {}

    fn handle_body_report(&mut self, _now: Millis, _reading: SenseReading) {}

    fn handle_message(&mut self, now: Millis, from: Peer, message: CoverageMessage) {
        let (Peer::Robot(from), CoverageMessage::Bsa(message)) = (from, message) else { return };
        if !self.team.contains(&from) {
            return;
        }
        self.last_heard.insert(from, now);
        match message {
            Message::Progress { at, found } => self.handle_progress(at, found),
            Message::Request { at } => self.handle_request(now, from, at),
            Message::Release { grant, picked } => self.handle_release(now, from, grant, picked),
            // Robot-to-robot messages are not for the station.
            _ => {}
        }
    }

    fn handle_timeout(&mut self, now: Millis) {
        if let Some(lock) = self.lock.filter(|l| l.deadline <= now) {
            self.lock = None;
            self.note(format!("lease of robot {} expired", lock.robot));
            self.grant_next(now);
        }
        let lease = self.params.reservation_lease_ms;
        let silent: Vec<Rank> =
            self.picks.keys().copied().filter(|r| self.last_heard.get(r).is_some_and(|t| t.plus(lease) <= now)).collect();
        for robot in silent {
            if let Some(pick) = self.picks.remove(&robot) {
                if !self.is_covered(pick) {
                    self.points.entry(pick).or_insert(0);
                }
                self.note(format!("robot {robot} silent, pick {pick} dropped"));
            }
        }
    }

    fn poll_output(&mut self) -> Option<NodeOutput> {
        self.outputs.pop_front()
    }

    fn poll_timeout(&self) -> Option<Millis> {
        [self.lock.map(|l| l.deadline), self.pick_expiry()].into_iter().flatten().min()
    }

    fn is_finished(&self) -> bool {
        false
    }
}
