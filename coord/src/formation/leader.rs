//! The centralized leader-follower algorithm of thesis 3.3.2, and the node machinery it shares
//! with the token-passing variant of 3.3.3 ([`crate::formation::token`]).
//!
//! # What it does
//! One robot leads and is not part of the pattern; the others, the followers, end uniformly
//! spread on the smallest enclosing circle (SEC) of their positions when the leader plans, with
//! the leader at its centre. Each planning round of the leader is one activation of its own:
//! 1. it computes the SEC of the followers (every live robot but itself) and drives to its centre;
//! 2. it picks the FirstFollower, a follower on the circumference, which keeps its place;
//! 3. it lays out `n` slots on the SEC, `2π/n` apart, starting at the FirstFollower (`n` is the
//!    number of followers, so slot 0 is the FirstFollower's own place);
//! 4. it gives the other `n − 1` slots to the other `n − 1` followers by the Hungarian method
//!    (`pathfinding`'s `kuhn_munkres_min`), so that the total distance driven is least;
//! 5. it tells every follower its slot ([`FormationMessage::LeaderAssign`]), which ends its
//!    activation. Each follower, told, runs one activation: it drives to its slot and reports
//!    ([`FormationMessage::FollowerDone`]) when the body has arrived.
//!
//! This is a baseline: the thesis presents it (and 3.3.3) as a first, centralized attempt before
//! the decentralized algorithms of 3.4-3.5. In the thesis the leader is a single point of
//! failure; here a successor takes over (see below), but a round still waits on one robot.
//!
//! # Frames: what goes over the wire
//! Every robot sees the configuration in a frame of its own (rotated, shifted and scaled, with
//! the same handedness), so a point in the leader's coordinates means nothing to a follower.
//! A slot is therefore sent as an angle: slot `k` of `n` lies `2πk/n` counter-clockwise of the
//! FirstFollower's direction around the centre of the followers' SEC, on that SEC. The SEC is a
//! function of the positions alone and angles survive rotation and scale, so a follower that
//! computes the followers' SEC in its own view (every live robot but the sender) finds the same
//! point. The conversion happens when the assignment arrives: nobody has moved yet at that moment
//! (the hosts publish a position only on arrival), so every follower converts against the
//! configuration the leader planned on, even when the robots that define the SEC (say two
//! diametral ones) are about to leave their places and change it.
//!
//! # Where the thesis is silent or wrong, and what is done here
//! - Who leads. The thesis assumes an elected leader ([Dieudonné 2007]); robots here have unique
//!   ids, so the leader is the lowest live id ([`FormationAlgorithm::leader`] tells hosts the
//!   same). Nobody needs to run an election, and a dead leader's successor is known to everyone.
//! - The slot formula. Step 5 as printed computes `y·cos(iθ) − x·sin(iθ)` for the second
//!   coordinate, which is not a rotation (its determinant is `cos²−sin²`: points drift off the
//!   circle), and its `θ = 2π/n−1` would put the last slot on the FirstFollower if read as
//!   `2π/(n−1)`. Here slot `k` is the proper rotation by `2πk/n` of the FirstFollower's direction,
//!   placed at the SEC's radius (so a FirstFollower slightly inside the circle still gets a slot
//!   on it).
//! - The FirstFollower is the lowest-id follower on the circumference (within the stay fraction
//!   below); the thesis picks one at random, and any choice works. It is told its slot (0) like
//!   everyone else and runs a silent activation (it "will not move", but the thesis counts it as
//!   active in that round).
//! - Costs. The Hungarian method wants integers: a cost is the distance in millionths of the
//!   SEC radius ([`COST_UNITS_PER_RADIUS`]), which is the same in every frame.
//! - Followers inside the circle, even at its centre, are assigned like any other: a target is
//!   referred to the FirstFollower, never to a follower's own direction from the centre, so a
//!   follower at the centre is no special case. (The leader driving to a centre a follower stands
//!   on is a contact for a physical floor to resolve; the thesis ignores collisions.)
//! - The leader drives to the centre first and plans on arrival (the thesis's order), so its
//!   planning activation spans its own move; it plans from where it is if already there.
//! - Robustness: once every follower has reported, the leader checks in its own view whether the
//!   followers are uniform and it is at their centre, with [`REPLAN_TOLERANCE`], tighter than the
//!   default test of [`convergence`]; if not (a body blocked or pushed on a physical floor, a
//!   robot gone), it runs another round from the configuration as it now is. At most
//!   [`MAX_ROUNDS`] rounds run per leader and team (the budget is renewed when a robot dies), so
//!   a formation that cannot be completed ends quiescent instead of looping; and a formation that
//!   already passes the default test gets another round only while rounds still shrink its error
//!   (by [`MIN_IMPROVEMENT`]), since a body's arrival precision on a small circle can exceed the
//!   tighter tolerance for good.
//! - "Already there": a follower whose slot is within the stay fraction of the SEC radius (the
//!   setup's angle tolerance, but at most half [`REPLAN_TOLERANCE`]'s radius fraction, so that
//!   staying can never fail the leader's check) runs a silent activation; the leader counts as at
//!   the centre within the same fraction.
//! - Fewer than two followers (or all at one point) have no circle: the leader's activation is
//!   silent and the team stays as it is.
//!
//! # Robots that die ([`FormationNode::handle_peer_removed`])
//! - A follower: the leader renews its round budget and stops waiting for it. If the followers
//!   are moving, the round ends when the others have reported and the check (which now sees a
//!   gap) starts a new round with the remaining followers; if the team was idle or done, a round
//!   starts at once; if the leader is still planning, it plans with the followers that are left.
//! - The leader: the next lowest id leads. Every follower drops what the dead leader had started
//!   and tells the new leader when its body is at rest (at once, or on arrival if it is moving);
//!   the new leader starts its first round when all of them have (so nobody is moving when it
//!   plans), which begins with its own drive to the new followers' centre.
//! - Messages that cannot be handled yet (from a robot that is about to lead, or of a round whose
//!   plan has not arrived) are kept and looked at again when the round or the team changes.
//!
//! What this module is not: a host. It does not move bodies, detect failures or deliver messages.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::f64::consts::TAU;

use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[cfg(doc)]
use crate::formation::node::FormationAlgorithm;

use crate::formation::convergence::{self, Tolerance};
use crate::formation::geometry::{angle_around, distance, smallest_enclosing_circle, Circle, Point};
use crate::formation::node::{
    FormationEvent, FormationMessage, FormationNode, FormationOutput, FormationPeer, FormationSetup, LocalView, RobotId,
};
use crate::formation::token::Auction;
use crate::time::Millis;

/// The seed of the shuffle inside Welzl's algorithm: fixed, so that a robot's SEC depends only on
/// the positions it sees.
pub const SEC_SHUFFLE_SEED: u64 = 0x1EAD;

/// Planning rounds per leader and team before the leader gives up on a formation it cannot
/// complete.
pub const MAX_ROUNDS: u32 = 8;

/// The leader's own test of a finished round: half the default tolerance of
/// [`convergence::Tolerance`], so that a round it accepts passes the hosts' test with room to
/// spare, and still above what a physical floor's arrival precision does to a metre-sized circle.
pub const REPLAN_TOLERANCE: Tolerance = Tolerance { angle_rad: 0.01, radius_fraction: 0.005 };

/// A round that leaves the formation within the default [`convergence::Tolerance`] but not
/// within [`REPLAN_TOLERANCE`] is followed by another only while rounds shrink the error at least
/// to this fraction of the previous round's.
pub const MIN_IMPROVEMENT: f64 = 0.8;

/// Integer cost units per SEC radius in the Hungarian method.
pub const COST_UNITS_PER_RADIUS: f64 = 1e6;

/// How many messages that cannot be handled yet a robot keeps (the oldest go first).
const STASH_LIMIT: usize = 4096;

/// The stay fraction (of the SEC radius) for a setup's angle tolerance: see the module doc.
fn stay_fraction(angle_tolerance_rad: f64) -> f64 {
    let cap = REPLAN_TOLERANCE.radius_fraction / 2.0;
    if angle_tolerance_rad.is_finite() {
        angle_tolerance_rad.clamp(1e-9, cap)
    } else {
        cap
    }
}

// ---------------------------------------------------------------------------------------------
// Geometry of a round
// ---------------------------------------------------------------------------------------------

/// The followers of a round as one robot sees them: their positions in its frame and their SEC.
#[derive(Debug, Clone, PartialEq)]
pub struct Followers {
    /// `(id, position)` of every follower, sorted by id.
    pub robots: Vec<(RobotId, Point)>,
    /// Their smallest enclosing circle.
    pub sec: Circle,
}

impl Followers {
    /// The robots of `view` for which `member` holds, or `None` if fewer than two of them or
    /// they are all at one point (no circle to form).
    pub fn of(view: &LocalView, member: impl Fn(RobotId) -> bool) -> Option<Followers> {
        let mut robots: Vec<(RobotId, Point)> = view.robots().iter().filter(|(id, _)| member(*id)).copied().collect();
        robots.sort_by_key(|(id, _)| *id);
        robots.dedup_by_key(|(id, _)| *id);
        if robots.len() < 2 {
            return None;
        }
        let points: Vec<Point> = robots.iter().map(|(_, p)| *p).collect();
        let sec = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(SEC_SHUFFLE_SEED)).ok()?;
        (sec.radius > 0.0 && sec.radius.is_finite()).then_some(Followers { robots, sec })
    }

    /// The followers' ids, sorted.
    pub fn ids(&self) -> Vec<RobotId> {
        self.robots.iter().map(|(id, _)| *id).collect()
    }

    /// A follower's position.
    pub fn position_of(&self, id: RobotId) -> Option<Point> {
        self.robots.iter().find(|(r, _)| *r == id).map(|(_, p)| *p)
    }

    /// The FirstFollower: the lowest id within `on_sec_fraction` of the radius from the
    /// circumference, or, should rounding leave nobody there, the follower farthest from the
    /// centre.
    pub fn first_follower(&self, on_sec_fraction: f64) -> Option<RobotId> {
        let from_centre = |p: &Point| distance(&self.sec.center, p);
        let rim = self.sec.radius * (1.0 - on_sec_fraction);
        self.robots
            .iter()
            .find(|(_, p)| from_centre(p) >= rim)
            .map(|(id, _)| *id)
            .or_else(|| self.robots.iter().max_by(|a, b| from_centre(&a.1).total_cmp(&from_centre(&b.1))).map(|(id, _)| *id))
    }

    /// Slot `slot` of `slots`, for a FirstFollower at `first`: `2π·slot/slots` counter-clockwise
    /// of its direction around the centre, on the SEC.
    pub fn slot(&self, first: &Point, slot: u32, slots: u32) -> Point {
        let step = TAU * f64::from(slot) / f64::from(slots.max(1));
        self.sec.point_at_angle(angle_around(&self.sec.center, first) + step)
    }

    /// Every slot of the round whose FirstFollower is `first`, slot 0 first.
    pub fn slots(&self, first: RobotId) -> Option<Vec<Point>> {
        let at = self.position_of(first)?;
        let n = u32::try_from(self.robots.len()).ok()?;
        Some((0..n).map(|k| self.slot(&at, k, n)).collect())
    }
}

/// For each of `robots`, the index of its target in `targets`, such that the total distance is
/// least (Hungarian method); distances become integer costs in units of `unit /`
/// [`COST_UNITS_PER_RADIUS`]. `None` when there are more robots than targets.
pub fn optimal_assignment(robots: &[Point], targets: &[Point], unit: f64) -> Option<Vec<usize>> {
    if robots.len() > targets.len() {
        return None;
    }
    if robots.is_empty() {
        return Some(Vec::new());
    }
    let cost = |a: &Point, b: &Point| {
        let units = (distance(a, b) / unit * COST_UNITS_PER_RADIUS).round();
        // A NaN or overflowing cost (a degenerate unit) must still leave the sum representable.
        if units.is_finite() {
            units.clamp(0.0, 1e15) as i64
        } else {
            1 << 50
        }
    };
    let weights = Matrix::from_fn(robots.len(), targets.len(), |(i, j)| cost(&robots[i], &targets[j]));
    let (_, assignment) = kuhn_munkres_min(&weights);
    Some(assignment)
}

/// Every follower's slot, given the slots some already hold (`held`, which the FirstFollower's
/// slot 0 should be part of): the rest go to the rest by [`optimal_assignment`]. Held entries of
/// robots that are not followers, or for slots out of range or held twice, are ignored.
pub fn fill_slots(followers: &Followers, first: RobotId, held: &BTreeMap<RobotId, u32>) -> Option<BTreeMap<RobotId, u32>> {
    let n = u32::try_from(followers.robots.len()).ok()?;
    let first_at = followers.position_of(first)?;
    let mut slots = BTreeMap::new();
    let mut taken = BTreeSet::new();
    for (id, slot) in held {
        if followers.position_of(*id).is_some() && *slot < n && taken.insert(*slot) {
            slots.insert(*id, *slot);
        }
    }
    let free_robots: Vec<(RobotId, Point)> = followers.robots.iter().filter(|(id, _)| !slots.contains_key(id)).copied().collect();
    let free_slots: Vec<u32> = (0..n).filter(|k| !taken.contains(k)).collect();
    let targets: Vec<Point> = free_slots.iter().map(|k| followers.slot(&first_at, *k, n)).collect();
    let points: Vec<Point> = free_robots.iter().map(|(_, p)| *p).collect();
    let assignment = optimal_assignment(&points, &targets, followers.sec.radius)?;
    for ((id, _), j) in free_robots.iter().zip(assignment) {
        slots.insert(*id, *free_slots.get(j)?);
    }
    Some(slots)
}

/// The centralized plan (3.3.2 steps 3-6): the FirstFollower keeps slot 0, the others share the
/// rest at least total distance.
pub fn centralized_slots(followers: &Followers, first: RobotId) -> Option<BTreeMap<RobotId, u32>> {
    fill_slots(followers, first, &BTreeMap::from([(first, 0)]))
}

// ---------------------------------------------------------------------------------------------
// The node
// ---------------------------------------------------------------------------------------------

/// How the leader gives out the slots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Allocation {
    /// All by the Hungarian method (3.3.2).
    Hungarian,
    /// Followers bid first (3.3.3); the leader places those left over.
    Bidding,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Motion {
    /// The leader's drive to the centre.
    Centre,
    /// A follower's drive to its slot of this round.
    Slot { round: u32 },
}

/// The leader's side of the protocol.
#[derive(Debug, Clone, PartialEq)]
enum Lead {
    /// This robot does not lead.
    Follow,
    /// A new leader, waiting until these followers' bodies are at rest.
    Gathering { waiting: BTreeSet<RobotId> },
    /// The planning activation, driving to the centre of the followers `aimed` at (`moved`: it
    /// has driven in this activation).
    Centring { moved: bool, aimed: Vec<RobotId> },
    /// The planning activation of the token variant, while the followers bid.
    Bidding { moved: bool, followers: Followers, first: RobotId },
    /// The followers are on their way; these have not reported.
    Awaiting { waiting: BTreeSet<RobotId> },
    /// Converged, given up, or nothing to form: idle until the team changes.
    Done,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Assignment {
    round: u32,
    first_follower: RobotId,
    slot: u32,
    slots: u32,
}

/// A robot of the centralized algorithm (3.3.2): leader if it has the lowest live id, follower
/// otherwise (see the module doc).
#[derive(Debug)]
pub struct LeaderRobot {
    me: RobotId,
    team: BTreeSet<RobotId>,
    allocation: Allocation,
    stay_fraction: f64,
    started: bool,
    view: Option<LocalView>,
    /// The latest planning round seen or run.
    round: u32,
    /// The round whose assignment this follower last acted on (a repeat is ignored).
    assigned_round: Option<u32>,
    rounds_left: u32,
    /// The previous round's error, relative to [`REPLAN_TOLERANCE`] (since the team last changed).
    last_error: Option<f64>,
    motion: Option<Motion>,
    lead: Lead,
    /// An assignment that came while the body was still moving.
    pending: Option<Assignment>,
    auction: Option<Auction>,
    stash: VecDeque<(RobotId, FormationMessage)>,
    replaying: bool,
    replay_again: bool,
    outputs: VecDeque<FormationOutput>,
}

impl LeaderRobot {
    /// The robot `setup.me` of `setup.team`, idle until [`FormationNode::handle_start`].
    pub fn new(setup: &FormationSetup) -> Self {
        Self::with_allocation(setup, Allocation::Hungarian)
    }

    pub(crate) fn with_allocation(setup: &FormationSetup, allocation: Allocation) -> Self {
        let mut team: BTreeSet<RobotId> = setup.team.iter().copied().collect();
        team.insert(setup.me);
        Self {
            me: setup.me,
            team,
            allocation,
            stay_fraction: stay_fraction(setup.angle_tolerance_rad),
            started: false,
            view: None,
            round: 0,
            assigned_round: None,
            rounds_left: MAX_ROUNDS,
            last_error: None,
            motion: None,
            lead: Lead::Follow,
            pending: None,
            auction: None,
            stash: VecDeque::new(),
            replaying: false,
            replay_again: false,
            outputs: VecDeque::new(),
        }
    }

    /// The current leader: the lowest live id.
    pub fn leader(&self) -> Option<RobotId> {
        self.team.first().copied()
    }

    /// Whether this robot leads.
    pub fn is_leader(&self) -> bool {
        self.leader() == Some(self.me)
    }

    /// The latest planning round this robot has seen (or run, as the leader).
    pub fn round(&self) -> u32 {
        self.round
    }

    /// Whether this robot leads and considers the formation finished (or impossible).
    pub fn is_done(&self) -> bool {
        self.is_leader() && self.lead == Lead::Done
    }

    fn send(&mut self, to: RobotId, message: FormationMessage) {
        self.outputs.push_back(FormationOutput::Send { to: FormationPeer::Robot(to), message });
    }

    fn event(&mut self, event: FormationEvent) {
        self.outputs.push_back(FormationOutput::Event(event));
    }

    /// The followers of the current leader in this robot's view.
    fn followers(&self) -> Option<Followers> {
        let leader = self.leader()?;
        Followers::of(self.view.as_ref()?, |id| id != leader && self.team.contains(&id))
    }

    fn my_position(&self) -> Option<Point> {
        self.view.as_ref().and_then(LocalView::my_position)
    }

    // -- The leader ------------------------------------------------------------------------------

    fn start_round(&mut self) {
        if self.rounds_left == 0 {
            tracing::warn!(leader = %self.me, round = self.round, "formation rounds exhausted; the leader stops");
            self.lead = Lead::Done;
            return;
        }
        self.rounds_left -= 1;
        self.event(FormationEvent::ActivationStarted);
        self.centre_or_plan(false);
    }

    /// Within the planning activation: drives to the followers' centre, or plans if there.
    fn centre_or_plan(&mut self, moved: bool) {
        let (Some(followers), Some(me)) = (self.followers(), self.my_position()) else { return self.give_up_planning(moved) };
        let centre = followers.sec.center;
        if distance(&me, &centre) > self.stay_fraction * followers.sec.radius {
            self.motion = Some(Motion::Centre);
            self.lead = Lead::Centring { moved: true, aimed: followers.ids() };
            self.outputs.push_back(FormationOutput::MoveTo(centre));
        } else {
            self.plan(moved);
        }
    }

    /// Plans a round from the current view, within the planning activation. A drive to the centre
    /// that ended off it (a blocked body) is not repeated here: the round's check catches it.
    fn plan(&mut self, moved: bool) {
        let Some(followers) = self.followers() else { return self.give_up_planning(moved) };
        let Some(first) = followers.first_follower(self.stay_fraction) else { return self.give_up_planning(moved) };
        self.round += 1;
        tracing::debug!(leader = %self.me, round = self.round, %first, followers = followers.robots.len(), "formation round planned");
        match self.allocation {
            Allocation::Hungarian => match centralized_slots(&followers, first) {
                Some(slots) => self.assign(moved, first, &slots),
                None => self.give_up_planning(moved),
            },
            Allocation::Bidding => {
                let Some(slot_points) = followers.slots(first) else { return self.give_up_planning(moved) };
                let ids = followers.ids();
                for id in &ids {
                    self.send(*id, FormationMessage::TokenPlan { round: self.round, first_follower: first, followers: ids.clone() });
                }
                self.auction = Some(Auction::new(self.round, self.me, self.me, ids, first, slot_points, Some(followers.sec), None));
                self.lead = Lead::Bidding { moved, followers, first };
                self.pump_auction();
            }
        }
    }

    fn give_up_planning(&mut self, moved: bool) {
        self.event(FormationEvent::ActivationEnded { moved });
        self.auction = None;
        self.lead = Lead::Done;
    }

    fn assign(&mut self, moved: bool, first: RobotId, slots: &BTreeMap<RobotId, u32>) {
        let n = u32::try_from(slots.len()).unwrap_or(u32::MAX);
        for (id, slot) in slots {
            self.send(*id, FormationMessage::LeaderAssign { round: self.round, first_follower: first, slot: *slot, slots: n });
        }
        self.event(FormationEvent::ActivationEnded { moved });
        self.lead = Lead::Awaiting { waiting: slots.keys().copied().collect() };
    }

    /// Sends what the auction wants sent; as the leader, places everyone once it is over.
    fn pump_auction(&mut self) {
        let mut sends = Vec::new();
        let mut over = false;
        if let Some(auction) = self.auction.as_mut() {
            while let Some(send) = auction.poll_send() {
                sends.push(send);
            }
            over = auction.is_done();
        }
        for (to, message) in sends {
            self.send(to, message);
        }
        if !(over && self.is_leader() && matches!(self.lead, Lead::Bidding { .. })) {
            return;
        }
        let held = self.auction.take().map(|a| a.holdings()).unwrap_or_default();
        if let Lead::Bidding { moved, followers, first } = std::mem::replace(&mut self.lead, Lead::Done) {
            match fill_slots(&followers, first, &held) {
                Some(slots) => self.assign(moved, first, &slots),
                None => self.give_up_planning(moved),
            }
        }
    }

    fn finish_round(&mut self) {
        let check = match (self.followers(), self.my_position()) {
            (Some(followers), Some(me)) => {
                let points: Vec<Point> = followers.robots.iter().map(|(_, p)| *p).collect();
                convergence::check(&points, Some(me), &REPLAN_TOLERANCE)
            }
            _ => None,
        };
        // No verdict means no circle to form (too few followers, or all at one point).
        let Some(check) = check.filter(|c| !c.converged) else {
            tracing::debug!(leader = %self.me, round = self.round, "formation round accepted");
            self.lead = Lead::Done;
            return;
        };
        let error = (check.max_angle_error_rad / REPLAN_TOLERANCE.angle_rad).max(check.max_radius_error / REPLAN_TOLERANCE.radius_fraction);
        let previous = self.last_error.replace(error);
        // A body that cannot get closer than its arrival precision would have the leader re-plan
        // until the budget is gone; once the hosts' own test passes, a round must pay.
        let acceptable =
            check.max_angle_error_rad <= Tolerance::default().angle_rad && check.max_radius_error <= Tolerance::default().radius_fraction;
        if acceptable && previous.is_some_and(|p| error > MIN_IMPROVEMENT * p) {
            tracing::debug!(leader = %self.me, round = self.round, error, "formation round accepted: no further progress");
            self.lead = Lead::Done;
        } else {
            tracing::debug!(leader = %self.me, round = self.round, ?check, "formation round rejected; planning again");
            self.start_round();
        }
    }

    fn try_proceed(&mut self) {
        if !self.started || self.motion.is_some() || !self.is_leader() {
            return;
        }
        match &self.lead {
            Lead::Gathering { waiting } if waiting.is_empty() => self.start_round(),
            Lead::Awaiting { waiting } if waiting.is_empty() => self.finish_round(),
            _ => {}
        }
    }

    fn on_follower_done(&mut self, from: RobotId, round: u32) {
        if !self.is_leader() {
            // It may be for this robot as the next leader, once it learns the leader died.
            self.keep(from, FormationMessage::FollowerDone { round });
            return;
        }
        match &mut self.lead {
            Lead::Gathering { waiting } => {
                waiting.remove(&from);
                self.round = self.round.max(round);
            }
            Lead::Awaiting { waiting } if round == self.round => {
                waiting.remove(&from);
            }
            _ => return,
        }
        self.try_proceed();
    }

    // -- The follower ----------------------------------------------------------------------------

    /// Whether a plan or an assignment from `from` is for this robot now, later (kept), or never.
    fn is_for_me_now(&mut self, from: RobotId, message: &FormationMessage) -> bool {
        if Some(from) == self.leader() && !self.is_leader() {
            return true;
        }
        // A robot between the current leader and this one leads once the lower ones are gone.
        if self.leader().is_some_and(|l| from > l) && from < self.me {
            self.keep(from, message.clone());
        }
        false
    }

    fn on_assign(&mut self, from: RobotId, assignment: Assignment) {
        let message = FormationMessage::LeaderAssign {
            round: assignment.round,
            first_follower: assignment.first_follower,
            slot: assignment.slot,
            slots: assignment.slots,
        };
        if !self.is_for_me_now(from, &message) || assignment.round < self.round || self.assigned_round == Some(assignment.round) {
            return;
        }
        self.round = assignment.round;
        self.assigned_round = Some(assignment.round);
        self.auction = None;
        if self.motion.is_some() {
            self.pending = Some(assignment);
        } else {
            self.follow(assignment);
        }
    }

    /// The follower's activation: convert the slot in its own view, then drive or stay.
    fn follow(&mut self, assignment: Assignment) {
        self.event(FormationEvent::ActivationStarted);
        let target = self.followers().and_then(|followers| {
            let first = followers.position_of(assignment.first_follower)?;
            Some((followers.slot(&first, assignment.slot, assignment.slots), followers.sec.radius))
        });
        match (target, self.my_position()) {
            (Some((target, radius)), Some(me)) if distance(&target, &me) > self.stay_fraction * radius => {
                self.motion = Some(Motion::Slot { round: assignment.round });
                self.outputs.push_back(FormationOutput::MoveTo(target));
            }
            _ => {
                self.event(FormationEvent::ActivationEnded { moved: false });
                self.report(assignment.round);
            }
        }
    }

    fn report(&mut self, round: u32) {
        if let Some(leader) = self.leader().filter(|l| *l != self.me) {
            self.send(leader, FormationMessage::FollowerDone { round });
        }
    }

    fn on_plan(&mut self, from: RobotId, round: u32, first: RobotId, ids: Vec<RobotId>) {
        let message = FormationMessage::TokenPlan { round, first_follower: first, followers: ids.clone() };
        if self.allocation != Allocation::Bidding || !self.is_for_me_now(from, &message) || round <= self.round {
            return;
        }
        self.round = round;
        let geometry =
            self.view.as_ref().and_then(|v| Followers::of(v, |id| ids.contains(&id))).and_then(|f| Some((f.slots(first)?, f.sec)));
        let (slots, sec) = match geometry {
            Some((slots, sec)) => (slots, Some(sec)),
            None => (Vec::new(), None),
        };
        self.auction = Some(Auction::new(round, self.me, from, ids, first, slots, sec, self.my_position()));
        self.pump_auction();
        self.replay_stash();
    }

    fn on_bidding(&mut self, from: RobotId, round: u32, message: FormationMessage) {
        if round > self.round {
            self.keep(from, message);
            return;
        }
        if round < self.round {
            return;
        }
        if let Some(auction) = self.auction.as_mut() {
            auction.handle(from, &message);
            self.pump_auction();
        }
    }

    // -- Messages kept for later -----------------------------------------------------------------

    fn keep(&mut self, from: RobotId, message: FormationMessage) {
        if self.stash.len() >= STASH_LIMIT {
            self.stash.pop_front();
        }
        self.stash.push_back((from, message));
    }

    fn replay_stash(&mut self) {
        if self.replaying {
            self.replay_again = true;
            return;
        }
        self.replaying = true;
        loop {
            self.replay_again = false;
            let kept = std::mem::take(&mut self.stash);
            for (from, message) in kept {
                self.dispatch(from, message);
            }
            if !self.replay_again {
                break;
            }
        }
        self.replaying = false;
    }

    fn dispatch(&mut self, from: RobotId, message: FormationMessage) {
        if from == self.me || !self.team.contains(&from) {
            return;
        }
        if !self.started {
            self.keep(from, message);
            return;
        }
        match message {
            FormationMessage::LeaderAssign { round, first_follower, slot, slots } => {
                self.on_assign(from, Assignment { round, first_follower, slot, slots });
            }
            FormationMessage::FollowerDone { round } => self.on_follower_done(from, round),
            FormationMessage::TokenPlan { round, first_follower, followers } => self.on_plan(from, round, first_follower, followers),
            FormationMessage::TokenClaim { round, .. }
            | FormationMessage::Token { round, .. }
            | FormationMessage::TokenWon { round, .. } => {
                self.on_bidding(from, round, message);
            }
            FormationMessage::Philosopher(_) | FormationMessage::Tick { .. } | FormationMessage::TickDone { .. } => {}
        }
    }
}

impl FormationNode for LeaderRobot {
    fn handle_start(&mut self, _now: Millis, view: LocalView) {
        if self.started || view.me != self.me {
            return;
        }
        self.started = true;
        self.view = Some(view);
        if self.is_leader() {
            self.start_round();
        }
        self.replay_stash();
    }

    fn handle_view(&mut self, _now: Millis, view: LocalView) {
        if view.me == self.me {
            self.view = Some(view);
        }
    }

    fn handle_arrived(&mut self, _now: Millis) {
        match self.motion.take() {
            None => {}
            Some(Motion::Centre) => {
                if let Lead::Centring { moved, aimed } = &self.lead {
                    // Once more only if a follower died on the way: the centre has moved.
                    let (moved, same) = (*moved, self.followers().is_some_and(|f| f.ids() == *aimed));
                    if same {
                        self.plan(moved);
                    } else {
                        self.centre_or_plan(moved);
                    }
                }
            }
            Some(Motion::Slot { round }) => {
                self.event(FormationEvent::ActivationEnded { moved: true });
                if self.is_leader() {
                    // It was following when its leader died: now its followers may be gathered.
                    self.try_proceed();
                } else {
                    self.report(round);
                    if let Some(assignment) = self.pending.take() {
                        self.follow(assignment);
                    }
                }
            }
        }
    }

    fn handle_message(&mut self, _now: Millis, from: FormationPeer, message: FormationMessage) {
        if let FormationPeer::Robot(from) = from {
            self.dispatch(from, message);
        }
    }

    fn handle_peer_removed(&mut self, _now: Millis, peer: RobotId) {
        if peer == self.me || !self.team.contains(&peer) {
            return;
        }
        let old_leader = self.leader();
        self.team.remove(&peer);
        self.rounds_left = MAX_ROUNDS;
        self.last_error = None;
        if old_leader == Some(peer) {
            tracing::debug!(me = %self.me, dead = %peer, leader = ?self.leader(), "formation leader removed");
            self.auction = None;
            self.pending = None;
            if self.is_leader() {
                let waiting = self.team.iter().copied().filter(|id| *id != self.me).collect();
                self.lead = Lead::Gathering { waiting };
            } else if self.motion.is_none() {
                self.report(self.round);
            }
        } else if self.is_leader() {
            match &mut self.lead {
                Lead::Gathering { waiting } | Lead::Awaiting { waiting } => {
                    waiting.remove(&peer);
                }
                Lead::Bidding { moved, .. } => {
                    // The ring or the claims may wait for the dead robot for ever: bid again
                    // without it, in the same activation.
                    let moved = *moved;
                    self.auction = None;
                    self.centre_or_plan(moved);
                }
                Lead::Done => {
                    if self.started && self.motion.is_none() {
                        self.start_round();
                    }
                }
                // Planning after the drive to the centre uses the team as it is then.
                Lead::Centring { .. } | Lead::Follow => {}
            }
        }
        self.try_proceed();
        self.replay_again = true;
        self.replay_stash();
    }

    fn poll_output(&mut self) -> Option<FormationOutput> {
        self.outputs.pop_front()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
pub(crate) mod tests {
    use std::collections::BTreeMap;

    use rand::Rng;

    use super::*;
    use crate::coverage::Rank;
    use crate::formation::convergence::Tolerance;
    use crate::formation::geometry::Frame;
    use crate::formation::harness;
    use crate::formation::node::{formation_robot, FormationAlgorithm};

    pub(crate) const TOL: f64 = 1e-6;

    pub(crate) fn setup(me: u16, team: &[u16]) -> FormationSetup {
        FormationSetup {
            me: Rank(me),
            team: team.iter().map(|i| Rank(*i)).collect(),
            seed: 3,
            angle_tolerance_rad: TOL,
            state_rule: Default::default(),
        }
    }

    /// Whether `positions` are a finished leader formation: the followers uniform on their SEC
    /// and `leader` at its centre, by the default tolerance.
    pub(crate) fn leader_converged(positions: &BTreeMap<RobotId, Point>, leader: RobotId) -> bool {
        let followers: Vec<Point> = positions.iter().filter(|(id, _)| **id != leader).map(|(_, p)| *p).collect();
        convergence::check(&followers, positions.get(&leader).copied(), &Tolerance::default()).is_some_and(|c| c.converged)
    }

    /// Runs every placement for N = 3..12 over `seeds` seeds on the kinematic harness and returns
    /// the failures, the largest number of planning rounds (leader activations) and the mean
    /// activations per run.
    pub(crate) fn sweep(make: impl Fn(&FormationSetup) -> Box<dyn FormationNode>, seeds: u64) -> (Vec<String>, u64, f64) {
        let mut failures = Vec::new();
        let mut most_rounds = 0;
        let (mut activations, mut runs) = (0u64, 0u64);
        for n in 3..=12u16 {
            for kind in ["best", "random", "worst", "scattered"] {
                for seed in 0..seeds {
                    let diameter = 1.0 + (seed % 3) as f64;
                    let starts = harness::placement(kind, usize::from(n), diameter, seed * 31 + u64::from(n));
                    let team: Vec<u16> = (0..n).collect();
                    let robots: BTreeMap<RobotId, Box<dyn FormationNode>> =
                        team.iter().map(|i| (Rank(*i), make(&setup(*i, &team)))).collect();
                    let outcome = harness::run(robots, None, &starts, seed + 100, 3_000_000);
                    runs += 1;
                    activations += outcome.activations.values().sum::<u64>();
                    most_rounds = most_rounds.max(outcome.activations[&Rank(0)]);
                    if !leader_converged(&outcome.positions, Rank(0)) || outcome.time_ms >= 3_000_000 {
                        failures.push(format!("n={n} {kind} seed={seed}"));
                    }
                    // Every follower ran at least one activation; nobody ran away.
                    for (id, count) in &outcome.activations {
                        if *id != Rank(0) && *count == 0 {
                            failures.push(format!("n={n} {kind} seed={seed}: robot {id} never activated"));
                        }
                    }
                }
            }
        }
        (failures, most_rounds, activations as f64 / runs as f64)
    }

    #[test]
    fn converges_from_every_placement() {
        let (failures, most_rounds, mean) = sweep(|s| formation_robot(FormationAlgorithm::Leader, s), 3);
        assert!(failures.is_empty(), "{failures:?}");
        // On the kinematic harness the first round is exact, so the leader never plans twice.
        assert_eq!(most_rounds, 1);
        println!("leader: mean activations per run {mean:.1}");
    }

    #[test]
    fn the_algorithm_enum_knows_both_variants_and_their_leader() {
        for (algorithm, name) in [(FormationAlgorithm::Leader, "leader"), (FormationAlgorithm::Token, "token")] {
            assert_eq!(algorithm.name(), name);
            assert_eq!(FormationAlgorithm::parse(name), Some(algorithm));
            assert!(FormationAlgorithm::ALL.contains(&algorithm));
            assert!(!algorithm.has_clock());
            assert_eq!(algorithm.leader(&[Rank(4), Rank(2), Rank(7)]), Some(Rank(2)));
            assert_eq!(algorithm.leader(&[]), None);
        }
        assert_eq!(FormationAlgorithm::State.leader(&[Rank(1)]), None);
        assert_eq!(FormationAlgorithm::Dk.leader(&[Rank(1)]), None);
    }

    #[test]
    fn the_hungarian_assignment_beats_greedy_on_a_hand_example() {
        // Robot 1 is nearest to target 0, but giving it target 0 sends robot 0 far: the optimum
        // is 0→0 and 1→1 (2√2 ≈ 2.83 against 1 + √5 ≈ 3.24).
        let robots = [Point::new(0.0, 0.0), Point::new(1.0, 0.0)];
        let targets = [Point::new(1.0, 1.0), Point::new(2.0, 1.0)];
        assert_eq!(optimal_assignment(&robots, &targets, 1.0).unwrap(), vec![0, 1]);
        // Three robots, four targets: the spare target is the far one.
        let targets = [Point::new(10.0, 10.0), Point::new(2.0, 1.0), Point::new(1.0, 1.0), Point::new(0.0, -1.0)];
        let robots = [Point::new(0.0, 0.0), Point::new(1.0, 0.0), Point::new(2.0, 0.0)];
        let found = optimal_assignment(&robots, &targets, 1.0).unwrap();
        assert_eq!(found, vec![3, 2, 1]);
        assert!(optimal_assignment(&targets, &robots, 1.0).is_none());
        assert_eq!(optimal_assignment(&[], &robots, 1.0).unwrap(), Vec::<usize>::new());
    }

    #[test]
    fn the_hungarian_assignment_is_optimal_on_random_instances() {
        fn permutations(n: usize) -> Vec<Vec<usize>> {
            if n == 0 {
                return vec![Vec::new()];
            }
            let mut out = Vec::new();
            for p in permutations(n - 1) {
                for i in 0..=p.len() {
                    let mut q = p.clone();
                    q.insert(i, n - 1);
                    out.push(q);
                }
            }
            out
        }
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for n in 1..=6 {
            for _ in 0..20 {
                let mut draw = || Point::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                let robots: Vec<Point> = (0..n).map(|_| draw()).collect();
                let targets: Vec<Point> = (0..n).map(|_| draw()).collect();
                let total = |a: &[usize]| a.iter().enumerate().map(|(i, j)| distance(&robots[i], &targets[*j])).sum::<f64>();
                let found = optimal_assignment(&robots, &targets, 1.0).unwrap();
                let best = permutations(n).iter().map(|p| total(p)).fold(f64::INFINITY, f64::min);
                // Costs are rounded to 1e-6 of the unit.
                assert!(total(&found) <= best + 1e-5 * n as f64, "{} > {best}", total(&found));
            }
        }
    }

    #[test]
    fn a_slot_is_the_same_point_in_every_frame() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let global: Vec<(RobotId, Point)> =
            (0..7).map(|i| (Rank(i), Point::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)))).collect();
        let leader = Rank(0);
        let mut seen: Option<Vec<Point>> = None;
        for _ in 0..5 {
            let frame = Frame::new(
                Point::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)),
                rng.random_range(0.0..TAU),
                rng.random_range(0.2..5.0),
            )
            .unwrap();
            let view = LocalView::new(Rank(3), global.iter().map(|(id, p)| (*id, frame.to_local(p))).collect());
            let followers = Followers::of(&view, |id| id != leader).unwrap();
            let first = followers.first_follower(TOL).unwrap();
            let slots: Vec<Point> = followers.slots(first).unwrap().iter().map(|p| frame.to_global(p)).collect();
            if let Some(previous) = &seen {
                for (a, b) in previous.iter().zip(&slots) {
                    assert!(distance(a, b) < 1e-9, "{a:?} vs {b:?}");
                }
            }
            seen = Some(slots);
        }
        // The slots are uniform on the followers' SEC, the first on the FirstFollower.
        let slots = seen.unwrap();
        let check = convergence::check(&slots, None, &Tolerance { angle_rad: 1e-9, radius_fraction: 1e-9 }).unwrap();
        assert!(check.converged);
    }

    #[test]
    fn two_diametral_followers_and_an_odd_count_keep_the_first_circle() {
        // Followers 1 and 2 alone define the SEC; with five followers one of them must leave its
        // place, which changes the SEC as soon as it arrives: targets converted before anyone
        // moved still land on the first circle.
        let starts: BTreeMap<RobotId, Point> =
            [(0, (0.4, 0.6)), (1, (-1.0, 0.0)), (2, (1.0, 0.0)), (3, (0.1, 0.2)), (4, (-0.3, -0.5)), (5, (0.0, 0.0))]
                .iter()
                .map(|(i, (x, y))| (Rank(*i), Point::new(*x, *y)))
                .collect();
        for frames_seed in 0..5 {
            let team: Vec<u16> = (0..6).collect();
            let robots: BTreeMap<RobotId, Box<dyn FormationNode>> =
                team.iter().map(|i| (Rank(*i), Box::new(LeaderRobot::new(&setup(*i, &team))) as Box<dyn FormationNode>)).collect();
            let outcome = harness::run(robots, None, &starts, frames_seed, 1_000_000);
            assert!(leader_converged(&outcome.positions, Rank(0)), "frames {frames_seed}: {:?}", outcome.positions);
            assert!(distance(&outcome.positions[&Rank(0)], &Point::origin()) < 1e-6);
            for id in 1..6 {
                assert!((outcome.positions[&Rank(id)].coords.norm() - 1.0).abs() < 1e-6);
            }
            // The leader planned once and moved; robot 1 (the FirstFollower) stayed.
            assert_eq!(outcome.activations[&Rank(0)], 1);
            assert_eq!(outcome.positions[&Rank(1)], starts[&Rank(1)]);
        }
    }

    // -- A fleet driven by hand, for removals -----------------------------------------------------

    /// Robots in random frames, messages delivered one at a time in order, bodies that arrive
    /// when told to.
    pub(crate) struct Fleet {
        pub(crate) nodes: BTreeMap<RobotId, Box<dyn FormationNode>>,
        frames: BTreeMap<RobotId, Frame>,
        pub(crate) positions: BTreeMap<RobotId, Point>,
        messages: VecDeque<(RobotId, RobotId, FormationMessage)>,
        pub(crate) goals: BTreeMap<RobotId, Point>,
        pub(crate) activations: BTreeMap<RobotId, u64>,
        active: BTreeSet<RobotId>,
        /// Where a robot's next arrival lands instead of its goal (a blocked body).
        pub(crate) detours: BTreeMap<RobotId, Point>,
    }

    impl Fleet {
        pub(crate) fn new(make: impl Fn(&FormationSetup) -> Box<dyn FormationNode>, starts: &BTreeMap<RobotId, Point>, seed: u64) -> Self {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let team: Vec<u16> = starts.keys().map(|id| id.0).collect();
            let frames = starts
                .keys()
                .map(|id| {
                    let origin = Point::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0));
                    (*id, Frame::new(origin, rng.random_range(0.0..TAU), rng.random_range(0.2..5.0)).unwrap())
                })
                .collect();
            let nodes = starts.keys().map(|id| (*id, make(&setup(id.0, &team)))).collect();
            let mut fleet = Fleet {
                nodes,
                frames,
                positions: starts.clone(),
                messages: VecDeque::new(),
                goals: BTreeMap::new(),
                activations: starts.keys().map(|id| (*id, 0)).collect(),
                active: BTreeSet::new(),
                detours: BTreeMap::new(),
            };
            let ids: Vec<RobotId> = fleet.nodes.keys().copied().collect();
            for id in ids {
                let view = fleet.view_of(id);
                fleet.nodes.get_mut(&id).unwrap().handle_start(Millis(0), view);
            }
            fleet.drain();
            fleet
        }

        fn view_of(&self, id: RobotId) -> LocalView {
            LocalView::new(id, self.positions.iter().map(|(r, p)| (*r, self.frames[&id].to_local(p))).collect())
        }

        fn drain(&mut self) {
            let ids: Vec<RobotId> = self.nodes.keys().copied().collect();
            for id in ids {
                while let Some(output) = self.nodes.get_mut(&id).unwrap().poll_output() {
                    match output {
                        FormationOutput::Send { to: FormationPeer::Robot(to), message } => self.messages.push_back((id, to, message)),
                        FormationOutput::Send { .. } => panic!("no clock here"),
                        FormationOutput::MoveTo(local) => {
                            assert!(self.goals.insert(id, self.frames[&id].to_global(&local)).is_none(), "{id} moved twice");
                        }
                        FormationOutput::Event(FormationEvent::ActivationStarted) => {
                            assert!(self.active.insert(id), "{id} started twice");
                            *self.activations.get_mut(&id).unwrap() += 1;
                        }
                        FormationOutput::Event(FormationEvent::ActivationEnded { moved }) => {
                            assert!(self.active.remove(&id), "{id} ended an activation it did not start");
                            assert!(!(moved && self.goals.contains_key(&id)), "{id} ended while moving");
                        }
                        FormationOutput::Event(_) => {}
                    }
                }
            }
        }

        /// Delivers one message; false if none.
        pub(crate) fn deliver_one(&mut self) -> bool {
            let Some((from, to, message)) = self.messages.pop_front() else { return false };
            if let Some(node) = self.nodes.get_mut(&to) {
                node.handle_message(Millis(0), FormationPeer::Robot(from), message);
            }
            self.drain();
            true
        }

        pub(crate) fn deliver_all(&mut self) {
            let mut count = 0;
            while self.deliver_one() {
                count += 1;
                assert!(count < 1_000_000, "messages never stop");
            }
        }

        /// One body arrives (the lowest id that is moving); false if none moves.
        pub(crate) fn arrive_one(&mut self) -> bool {
            let Some((id, goal)) = self.goals.pop_first() else { return false };
            let at = self.detours.remove(&id).unwrap_or(goal);
            self.positions.insert(id, at);
            self.publish();
            self.nodes.get_mut(&id).unwrap().handle_arrived(Millis(0));
            self.drain();
            true
        }

        fn publish(&mut self) {
            let ids: Vec<RobotId> = self.nodes.keys().copied().collect();
            for id in ids {
                let view = self.view_of(id);
                self.nodes.get_mut(&id).unwrap().handle_view(Millis(0), view);
            }
        }

        /// Until nothing moves and no message is in flight.
        pub(crate) fn settle(&mut self) {
            for _ in 0..10_000 {
                self.deliver_all();
                if !self.arrive_one() {
                    return;
                }
            }
            panic!("the fleet never settles");
        }

        /// The robot's process dies: it leaves the floor at once, its peers learn of it now.
        pub(crate) fn kill(&mut self, id: RobotId) {
            self.nodes.remove(&id);
            self.positions.remove(&id);
            self.goals.remove(&id);
            self.active.remove(&id);
            self.publish();
            let ids: Vec<RobotId> = self.nodes.keys().copied().collect();
            for other in ids {
                self.nodes.get_mut(&other).unwrap().handle_peer_removed(Millis(0), id);
                self.drain();
            }
        }

        pub(crate) fn idle(&self) -> bool {
            self.active.is_empty() && self.goals.is_empty() && self.messages.is_empty()
        }
    }

    pub(crate) fn scattered(n: usize, seed: u64) -> BTreeMap<RobotId, Point> {
        harness::placement("scattered", n, 2.0, seed)
    }

    #[test]
    fn the_fleet_converges_by_hand_too() {
        let starts = scattered(7, 1);
        let mut fleet = Fleet::new(|s| Box::new(LeaderRobot::new(s)), &starts, 2);
        fleet.settle();
        assert!(fleet.idle());
        assert!(leader_converged(&fleet.positions, Rank(0)));
    }

    #[test]
    fn the_leader_dies_mid_round_and_the_next_lowest_id_takes_over() {
        for seed in 0..6 {
            let starts = scattered(8, seed);
            let mut fleet = Fleet::new(|s| Box::new(LeaderRobot::new(s)), &starts, seed);
            // The leader reaches the centre and sends the assignments; some followers arrive.
            fleet.deliver_all();
            fleet.arrive_one();
            fleet.deliver_all();
            for _ in 0..seed % 4 {
                fleet.arrive_one();
            }
            fleet.kill(Rank(0));
            fleet.settle();
            assert!(fleet.idle(), "seed {seed}");
            assert!(leader_converged(&fleet.positions, Rank(1)), "seed {seed}: {:?}", fleet.positions);
            assert!(fleet.activations[&Rank(1)] >= 2, "robot 1 followed, then planned");
        }
    }

    #[test]
    fn the_leader_dies_before_it_planned_and_after_it_finished() {
        let starts = scattered(6, 4);
        let mut fleet = Fleet::new(|s| Box::new(LeaderRobot::new(s)), &starts, 4);
        fleet.kill(Rank(0));
        fleet.settle();
        assert!(leader_converged(&fleet.positions, Rank(1)));
        // Now the new leader dies too, after the circle stands.
        fleet.kill(Rank(1));
        fleet.settle();
        assert!(leader_converged(&fleet.positions, Rank(2)), "{:?}", fleet.positions);
    }

    #[test]
    fn a_follower_dies_while_the_others_move_and_the_leader_plans_again() {
        for seed in 0..6 {
            let starts = scattered(9, seed + 20);
            let mut fleet = Fleet::new(|s| Box::new(LeaderRobot::new(s)), &starts, seed);
            fleet.deliver_all();
            fleet.arrive_one();
            fleet.deliver_all();
            fleet.arrive_one();
            let victim = Rank(2 + (seed % 7) as u16);
            fleet.kill(victim);
            fleet.settle();
            assert!(leader_converged(&fleet.positions, Rank(0)), "seed {seed}: {:?}", fleet.positions);
            assert!(fleet.activations[&Rank(0)] >= 2, "a second round");
        }
    }

    #[test]
    fn a_blocked_follower_makes_the_leader_plan_again() {
        let starts = scattered(6, 9);
        let mut fleet = Fleet::new(|s| Box::new(LeaderRobot::new(s)), &starts, 9);
        fleet.deliver_all();
        fleet.arrive_one();
        fleet.deliver_all();
        // Robot 3 stops part of the way (a blocked body reports arrival where it stands).
        let goal = fleet.goals[&Rank(3)];
        fleet.detours.insert(Rank(3), nalgebra::center(&goal, &fleet.positions[&Rank(3)]));
        fleet.settle();
        assert!(leader_converged(&fleet.positions, Rank(0)));
        assert_eq!(fleet.activations[&Rank(0)], 2, "one more round");
    }

    #[test]
    fn the_rounds_are_bounded() {
        // A body that is always stopped half way can never complete the circle.
        let starts = scattered(5, 2);
        let mut fleet = Fleet::new(|s| Box::new(LeaderRobot::new(s)), &starts, 2);
        for _ in 0..10_000 {
            fleet.deliver_all();
            if let Some(goal) = fleet.goals.get(&Rank(4)).copied() {
                let here = fleet.positions[&Rank(4)];
                if distance(&goal, &here) > 1e-3 {
                    fleet.detours.insert(Rank(4), here + (goal - here) * 0.5);
                }
            }
            if !fleet.arrive_one() {
                break;
            }
        }
        assert!(fleet.idle());
        assert!(fleet.activations[&Rank(0)] <= u64::from(MAX_ROUNDS));
    }

    #[test]
    fn messages_from_strangers_and_repeats_change_nothing() {
        let team = [0, 1, 2, 3];
        let mut robot = LeaderRobot::new(&setup(2, &team));
        let view = LocalView::new(
            Rank(2),
            vec![
                (Rank(0), Point::new(0.0, 0.0)),
                (Rank(1), Point::new(1.0, 0.0)),
                (Rank(2), Point::new(-1.0, 0.0)),
                (Rank(3), Point::new(0.0, 0.5)),
            ],
        );
        robot.handle_start(Millis(0), view);
        assert!(robot.poll_output().is_none(), "a follower waits");
        let assign = FormationMessage::LeaderAssign { round: 1, first_follower: Rank(1), slot: 0, slots: 3 };
        robot.handle_message(Millis(1), FormationPeer::Robot(Rank(3)), assign.clone());
        robot.handle_message(Millis(1), FormationPeer::Robot(Rank(7)), assign.clone());
        robot.handle_message(Millis(1), FormationPeer::Central, assign.clone());
        assert!(robot.poll_output().is_none());
        // Slot 0 of 3 from robot 1's place (angle 0) is (1, 0): robot 2 drives there.
        robot.handle_message(Millis(1), FormationPeer::Robot(Rank(0)), assign.clone());
        assert_eq!(robot.poll_output(), Some(FormationOutput::Event(FormationEvent::ActivationStarted)));
        let Some(FormationOutput::MoveTo(target)) = robot.poll_output() else { panic!() };
        assert!(distance(&target, &Point::new(1.0, 0.0)) < 1e-9);
        robot.handle_message(Millis(1), FormationPeer::Robot(Rank(0)), assign);
        assert!(robot.poll_output().is_none(), "a repeated assignment");
        robot.handle_arrived(Millis(2));
        assert_eq!(robot.poll_output(), Some(FormationOutput::Event(FormationEvent::ActivationEnded { moved: true })));
        assert_eq!(
            robot.poll_output(),
            Some(FormationOutput::Send { to: FormationPeer::Robot(Rank(0)), message: FormationMessage::FollowerDone { round: 1 } })
        );
        robot.handle_arrived(Millis(3));
        assert!(robot.poll_output().is_none(), "a stray arrival");
    }
}
