//! The weakly centralized token-passing variant of thesis 3.3.3: the leader lays out the slots
//! as in the centralized algorithm (3.3.2, [`crate::formation::leader`]), but the followers
//! share most of them out among themselves by bidding, which takes that work off the leader.
//!
//! # The protocol
//! 1. The leader runs its planning activation as in 3.3.2 (drive to the centre of the followers'
//!    SEC, pick the FirstFollower) and announces the round ([`FormationMessage::TokenPlan`]): the
//!    followers and the FirstFollower, from which every follower lays out the `n` slots in its
//!    own frame (slot `k` at `2πk/n` counter-clockwise of the FirstFollower, on the SEC).
//! 2. Stage 0: every follower but the FirstFollower sends everyone (followers and leader) a
//!    [`FormationMessage::TokenClaim`]: a follower outside the circle of half the SEC radius
//!    claims the free slot nearest to it; one inside it claims nothing.
//! 3. A slot with one claimant is its. The claimants of a slot claimed more than once form a
//!    virtual ring in id order; the lowest id starts a [`FormationMessage::Token`] round the ring
//!    carrying the lowest bid so far; when the token is back, it announces the winner to everyone
//!    ([`FormationMessage::TokenWon`]).
//! 4. When every contest of a stage is decided, the losers claim again, among the slots still
//!    free (the next stage), until a stage has no claimants.
//! 5. The leader gives the free slots to the followers without one (those inside the half
//!    circle, which never bid) by the Hungarian method, and sends every follower its slot in a
//!    [`FormationMessage::LeaderAssign`]; from there on everything is as in 3.3.2 (each follower
//!    drives there in one activation and reports, the leader checks the round and re-plans if
//!    needed, the same handling of robots that die).
//!
//! The result is in general not the least total distance (the thesis says so): greedy claims
//! ignore what a loser will be left with.
//!
//! # Where the thesis is silent, and what is done here
//! - Bids are distances in SEC radii, not in a robot's own units, so robots whose frames differ
//!   in scale compare like with like. Equal bids go to the lower id. "Nearest" slot ties go to
//!   the lower slot.
//! - The FirstFollower holds slot 0 from the start and does not bid (it "will not move" in 3.3.2;
//!   it would win slot 0 with a bid of 0 anyway).
//! - Stages are synchronous: each follower (and the leader) knows who must claim in a stage (in
//!   stage 0 every follower but the FirstFollower, later the losers of the previous stage, which
//!   everyone learned from the same messages), so a stage is over when all of them have claimed
//!   and every contested slot has a winner. Inner followers say so explicitly (a claim of
//!   nothing) rather than leaving others to judge "inside half the radius" in their own frames,
//!   where a follower near that circle could be judged differently.
//! - A claim of a slot that is already held, or out of range, sends its claimant to the next
//!   stage; at most `n` stages run, after which anyone left is placed by the leader.
//! - Nobody moves until the leader's final assignment ("then everyone moves"): claims and bids
//!   are all made on one configuration, and the slots a follower computed for bidding are the
//!   ones it drives to. The leader's planning activation lasts through the bidding.
//! - The leader's "assigns the unoccupied positions to the unallocated robots" is the Hungarian
//!   method, as in 3.3.2.
//! - A follower that dies during the bidding would stall it (a claim that never comes, a token
//!   that cannot go round): the leader abandons that round and plans another with the followers
//!   left, in the same activation; the new round number makes every robot drop the old bidding.
//!   A leader that dies is replaced as in 3.3.2.
//!
//! What this module is not: a host.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use crate::formation::geometry::{distance, Circle, Point};
use crate::formation::leader::{Allocation, LeaderRobot};
use crate::formation::node::{FormationMessage, FormationNode, FormationOutput, FormationPeer, FormationSetup, LocalView, RobotId};
use crate::time::Millis;

// ---------------------------------------------------------------------------------------------
// The bidding of one round
// ---------------------------------------------------------------------------------------------

/// One robot's copy of a round's bidding: a follower's (which claims and bids) or the leader's
/// (which only follows it, to know when it is over). Every copy sees the same messages and so
/// reaches the same holders.
#[derive(Debug, Clone)]
pub(crate) struct Auction {
    round: u32,
    me: RobotId,
    leader: RobotId,
    /// The round's followers, sorted.
    followers: Vec<RobotId>,
    /// The slots in this robot's frame (empty if it could not lay them out).
    slots: Vec<Point>,
    radius: f64,
    /// Where this robot stands, if it is a follower that can bid.
    position: Option<Point>,
    /// Whether it is outside the half circle, so bids at all.
    bids: bool,
    stage: u32,
    /// Who must claim in the current stage.
    claimants: BTreeSet<RobotId>,
    claims: BTreeMap<(u32, RobotId), Option<u32>>,
    wins: BTreeMap<(u32, u32), RobotId>,
    /// The current stage's contested slots and their rings, once every claim is in.
    contests: Option<BTreeMap<u32, Vec<RobotId>>>,
    /// Claimants of the current stage who claimed a slot no one can have.
    retry: Vec<RobotId>,
    holders: BTreeMap<u32, RobotId>,
    done: bool,
    outbox: VecDeque<(RobotId, FormationMessage)>,
}

impl Auction {
    /// The bidding of `round`, as `me` takes part in it. `slots` (slot 0 first) and `sec` are in
    /// `me`'s frame; `position` is `me`'s own (`None` for the leader).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        round: u32,
        me: RobotId,
        leader: RobotId,
        mut followers: Vec<RobotId>,
        first: RobotId,
        slots: Vec<Point>,
        sec: Option<Circle>,
        position: Option<Point>,
    ) -> Self {
        followers.sort();
        followers.dedup();
        let position = position.filter(|_| me != leader && followers.contains(&me));
        let bids = match (position, sec) {
            (Some(p), Some(sec)) => !slots.is_empty() && distance(&p, &sec.center) > sec.radius / 2.0,
            _ => false,
        };
        let holders = if followers.contains(&first) { BTreeMap::from([(0, first)]) } else { BTreeMap::new() };
        let claimants = followers.iter().copied().filter(|id| *id != first).collect();
        let mut auction = Auction {
            round,
            me,
            leader,
            followers,
            slots,
            radius: sec.map_or(1.0, |c| c.radius),
            position,
            bids,
            stage: 0,
            claimants,
            claims: BTreeMap::new(),
            wins: BTreeMap::new(),
            contests: None,
            retry: Vec::new(),
            holders,
            done: false,
            outbox: VecDeque::new(),
        };
        if auction.claimants.contains(&me) {
            auction.claim();
        }
        auction.advance();
        auction
    }

    /// Whether no stage is left: every slot that was bid for has its holder.
    pub(crate) fn is_done(&self) -> bool {
        self.done
    }

    /// The slot of every follower that holds one.
    pub(crate) fn holdings(&self) -> BTreeMap<RobotId, u32> {
        let mut held = BTreeMap::new();
        for (slot, id) in &self.holders {
            held.entry(*id).or_insert(*slot);
        }
        held
    }

    /// The next message to send.
    pub(crate) fn poll_send(&mut self) -> Option<(RobotId, FormationMessage)> {
        self.outbox.pop_front()
    }

    /// A bidding message from `from` (of this round).
    pub(crate) fn handle(&mut self, from: RobotId, message: &FormationMessage) {
        if !self.followers.contains(&from) || self.done {
            return;
        }
        match message {
            FormationMessage::TokenClaim { round, stage, slot } if *round == self.round && *stage >= self.stage => {
                self.claims.entry((*stage, from)).or_insert(*slot);
            }
            FormationMessage::Token { round, stage, slot, ring, best, bid } if *round == self.round => {
                self.pass_token(*stage, *slot, ring, *best, *bid);
            }
            FormationMessage::TokenWon { round, stage, slot, winner } if *round == self.round => {
                self.wins.entry((*stage, *slot)).or_insert(*winner);
            }
            _ => return,
        }
        self.advance();
    }

    fn slot_count(&self) -> u32 {
        u32::try_from(self.followers.len()).unwrap_or(u32::MAX)
    }

    /// This robot's bid for `slot`: its distance in SEC radii.
    fn bid(&self, slot: u32) -> f64 {
        match (self.position, self.slots.get(slot as usize)) {
            (Some(p), Some(s)) => distance(&p, s) / self.radius,
            _ => f64::MAX,
        }
    }

    fn broadcast(&mut self, message: &FormationMessage) {
        for id in self.followers.iter().copied().filter(|id| *id != self.me) {
            self.outbox.push_back((id, message.clone()));
        }
        if self.leader != self.me {
            self.outbox.push_back((self.leader, message.clone()));
        }
    }

    /// The greedy claim of the current stage: the nearest free slot, or none from the half circle.
    fn claim(&mut self) {
        let slot = if self.bids {
            (0..self.slot_count())
                .filter(|k| !self.holders.contains_key(k))
                .map(|k| (k, self.bid(k)))
                .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
                .map(|(k, _)| k)
        } else {
            None
        };
        self.claims.insert((self.stage, self.me), slot);
        let message = FormationMessage::TokenClaim { round: self.round, stage: self.stage, slot };
        self.broadcast(&message);
    }

    fn pass_token(&mut self, stage: u32, slot: u32, ring: &[RobotId], best: RobotId, bid: f64) {
        let Some(at) = ring.iter().position(|id| *id == self.me) else { return };
        if at == 0 {
            // Back at the robot that started it: every claimant has bid.
            if let std::collections::btree_map::Entry::Vacant(entry) = self.wins.entry((stage, slot)) {
                entry.insert(best);
                let message = FormationMessage::TokenWon { round: self.round, stage, slot, winner: best };
                self.broadcast(&message);
            }
            return;
        }
        let mine = self.bid(slot);
        let (best, bid) = if mine < bid || (mine == bid && self.me < best) { (self.me, mine) } else { (best, bid) };
        let next = ring[(at + 1) % ring.len()];
        self.outbox.push_back((next, FormationMessage::Token { round: self.round, stage, slot, ring: ring.to_vec(), best, bid }));
    }

    /// Moves through the stages as far as the messages so far allow.
    fn advance(&mut self) {
        loop {
            if self.done {
                return;
            }
            if self.contests.is_none() {
                if !self.claimants.iter().all(|id| self.claims.contains_key(&(self.stage, *id))) {
                    return;
                }
                let mut groups: BTreeMap<u32, Vec<RobotId>> = BTreeMap::new();
                let mut retry = Vec::new();
                for id in &self.claimants {
                    match self.claims.get(&(self.stage, *id)).copied().flatten() {
                        // Not bidding: the leader places it.
                        None => {}
                        Some(slot) if slot < self.slot_count() && !self.holders.contains_key(&slot) => {
                            groups.entry(slot).or_default().push(*id)
                        }
                        Some(_) => retry.push(*id),
                    }
                }
                let mut contests = BTreeMap::new();
                for (slot, ring) in groups {
                    if let [only] = ring[..] {
                        self.holders.insert(slot, only);
                    } else {
                        contests.insert(slot, ring);
                    }
                }
                for (slot, ring) in &contests {
                    if ring.first() == Some(&self.me) {
                        let token = FormationMessage::Token {
                            round: self.round,
                            stage: self.stage,
                            slot: *slot,
                            ring: ring.clone(),
                            best: self.me,
                            bid: self.bid(*slot),
                        };
                        self.outbox.push_back((ring[1], token));
                    }
                }
                self.contests = Some(contests);
                self.retry = retry;
            }
            let Some(contests) = self.contests.as_ref() else { return };
            if !contests.keys().all(|slot| self.wins.contains_key(&(self.stage, *slot))) {
                return;
            }
            let mut next: BTreeSet<RobotId> = self.retry.drain(..).collect();
            let mut won = Vec::new();
            for (slot, ring) in contests {
                let winner = self.wins.get(&(self.stage, *slot)).copied().filter(|w| ring.contains(w));
                if let Some(winner) = winner {
                    won.push((*slot, winner));
                }
                next.extend(ring.iter().copied().filter(|id| Some(*id) != winner));
            }
            self.holders.extend(won);
            self.contests = None;
            self.stage += 1;
            self.claimants = next;
            tracing::trace!(me = %self.me, round = self.round, stage = self.stage, claimants = ?self.claimants, "token stage");
            if self.claimants.is_empty() || self.stage > self.slot_count() {
                self.done = true;
                return;
            }
            if self.claimants.contains(&self.me) {
                self.claim();
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The node
// ---------------------------------------------------------------------------------------------

/// A robot of the token-passing variant (3.3.3): leader if it has the lowest live id, follower
/// otherwise; the node of [`crate::formation::leader`] with the bidding in front of the final
/// assignment.
#[derive(Debug)]
pub struct TokenRobot(LeaderRobot);

impl TokenRobot {
    /// The robot `setup.me` of `setup.team`, idle until [`FormationNode::handle_start`].
    pub fn new(setup: &FormationSetup) -> Self {
        TokenRobot(LeaderRobot::with_allocation(setup, Allocation::Bidding))
    }

    /// The current leader: the lowest live id.
    pub fn leader(&self) -> Option<RobotId> {
        self.0.leader()
    }

    /// Whether this robot leads and considers the formation finished (or impossible).
    pub fn is_done(&self) -> bool {
        self.0.is_done()
    }
}

impl FormationNode for TokenRobot {
    fn handle_start(&mut self, now: Millis, view: LocalView) {
        self.0.handle_start(now, view);
    }

    fn handle_view(&mut self, now: Millis, view: LocalView) {
        self.0.handle_view(now, view);
    }

    fn handle_arrived(&mut self, now: Millis) {
        self.0.handle_arrived(now);
    }

    fn handle_message(&mut self, now: Millis, from: FormationPeer, message: FormationMessage) {
        self.0.handle_message(now, from, message);
    }

    fn handle_peer_removed(&mut self, now: Millis, peer: RobotId) {
        self.0.handle_peer_removed(now, peer);
    }

    fn poll_output(&mut self) -> Option<FormationOutput> {
        self.0.poll_output()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use std::f64::consts::TAU;

    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::coverage::Rank;
    use crate::formation::geometry::Frame;
    use crate::formation::leader::tests::{leader_converged, scattered, sweep, Fleet};
    use crate::formation::leader::Followers;
    use crate::formation::node::{formation_robot, FormationAlgorithm};

    #[test]
    fn converges_from_every_placement() {
        let (failures, most_rounds, mean) = sweep(|s| formation_robot(FormationAlgorithm::Token, s), 3);
        assert!(failures.is_empty(), "{failures:?}");
        assert_eq!(most_rounds, 1);
        println!("token: mean activations per run {mean:.1}");
    }

    /// Runs the bidding alone among robots at `global` (robot 0 leads) in random frames, and
    /// returns the leader's holdings and every robot's slot points mapped back to the global frame.
    fn bid(global: &BTreeMap<RobotId, Point>, frames_seed: u64) -> (BTreeMap<RobotId, u32>, Vec<Point>) {
        let mut rng = ChaCha8Rng::seed_from_u64(frames_seed);
        let leader = Rank(0);
        let ids: Vec<RobotId> = global.keys().copied().filter(|id| *id != leader).collect();
        let global_view = LocalView::new(leader, global.iter().map(|(id, p)| (*id, *p)).collect());
        let first = Followers::of(&global_view, |id| id != leader).unwrap().first_follower(1e-9).unwrap();
        let mut slots_global = Vec::new();
        let mut auctions: BTreeMap<RobotId, Auction> = global
            .keys()
            .map(|me| {
                let frame = Frame::new(
                    Point::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)),
                    rng.random_range(0.0..TAU),
                    rng.random_range(0.2..5.0),
                )
                .unwrap();
                let view = LocalView::new(*me, global.iter().map(|(id, p)| (*id, frame.to_local(p))).collect());
                let followers = Followers::of(&view, |id| id != leader).unwrap();
                let slots = followers.slots(first).unwrap();
                slots_global = slots.iter().map(|p| frame.to_global(p)).collect();
                let position = (*me != leader).then(|| view.my_position().unwrap());
                (*me, Auction::new(1, *me, leader, ids.clone(), first, slots, Some(followers.sec), position))
            })
            .collect();
        let mut queue: VecDeque<(RobotId, RobotId, FormationMessage)> = VecDeque::new();
        loop {
            for (id, auction) in auctions.iter_mut() {
                while let Some((to, message)) = auction.poll_send() {
                    queue.push_back((*id, to, message));
                }
            }
            let Some((from, to, message)) = queue.pop_front() else { break };
            auctions.get_mut(&to).unwrap().handle(from, &message);
        }
        let held = auctions[&leader].holdings();
        assert!(auctions[&leader].is_done());
        for (id, auction) in &auctions {
            assert_eq!(auction.holdings(), held, "robot {id} disagrees");
        }
        (held, slots_global)
    }

    fn on_unit_circle(degrees: f64, radius: f64) -> Point {
        let a = degrees.to_radians();
        Point::new(radius * a.cos(), radius * a.sin())
    }

    #[test]
    fn a_contested_slot_goes_to_the_nearest_claimant_and_the_loser_claims_again() {
        // Five followers: slots every 72° from robot 1 at 0°. Robots 2 (at 150°) and 4 (at 138°,
        // radius 0.8) both want the slot at 144°; robot 2 is nearer. Robot 3 (at 220°) takes the
        // slot at 216°. Robot 4 then takes the nearest free slot, 72°. Robot 5, inside the half
        // circle, does not bid: the leader gives it what is left, 288°.
        let global: BTreeMap<RobotId, Point> = [
            (0, Point::new(0.05, 0.0)),
            (1, on_unit_circle(0.0, 1.0)),
            (2, on_unit_circle(150.0, 1.0)),
            (3, on_unit_circle(220.0, 1.0)),
            (4, on_unit_circle(138.0, 0.8)),
            (5, Point::new(0.1, 0.1)),
        ]
        .into_iter()
        .map(|(i, p)| (Rank(i), p))
        .collect();
        for frames_seed in 0..5 {
            let (held, slots) = bid(&global, frames_seed);
            assert_eq!(held, BTreeMap::from([(Rank(1), 0), (Rank(2), 2), (Rank(3), 3), (Rank(4), 1)]));
            assert!(distance(&slots[2], &on_unit_circle(144.0, 1.0)) < 1e-9);
        }
    }

    #[test]
    fn a_three_way_contest_goes_round_the_whole_ring_and_the_losers_bid_again() {
        // Five followers, slots every 72° from robot 1 at 0°. Robots 2 (90°), 3 (60°, radius
        // 0.9) and 4 (75°) all claim the slot at 72°; robot 4 is nearest and wins although the
        // token starts at robot 2. Robot 5 (225°) takes 216°. In stage 1, robots 2 and 3 both
        // claim 144°; robot 2 is nearer. In stage 2 robot 3 takes the last slot, 288°.
        let global: BTreeMap<RobotId, Point> = [
            (0, Point::new(0.0, 0.0)),
            (1, on_unit_circle(0.0, 1.0)),
            (2, on_unit_circle(90.0, 1.0)),
            (3, on_unit_circle(60.0, 0.9)),
            (4, on_unit_circle(75.0, 1.0)),
            (5, on_unit_circle(225.0, 1.0)),
        ]
        .into_iter()
        .map(|(i, p)| (Rank(i), p))
        .collect();
        for frames_seed in 0..5 {
            let (held, _) = bid(&global, frames_seed);
            assert_eq!(held, BTreeMap::from([(Rank(1), 0), (Rank(2), 2), (Rank(3), 4), (Rank(4), 1), (Rank(5), 3)]));
        }
    }

    #[test]
    fn the_bidding_agrees_in_every_frame_on_random_configurations() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for case in 0..40 {
            let n = rng.random_range(3..12);
            let global: BTreeMap<RobotId, Point> =
                (0..n).map(|i| (Rank(i), Point::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)))).collect();
            // `bid` asserts that every robot, in its own frame, ends with the leader's holdings.
            let (held, slots) = bid(&global, case);
            let distinct: BTreeSet<u32> = held.values().copied().collect();
            assert_eq!(distinct.len(), held.len());
            assert!(held.values().all(|s| (*s as usize) < slots.len()));
        }
    }

    #[test]
    fn the_leader_dies_during_the_bidding_and_the_rest_converge() {
        for seed in 0..6 {
            let starts = scattered(8, seed);
            let mut fleet = Fleet::new(|s| Box::new(TokenRobot::new(s)), &starts, seed);
            // The leader reaches the centre, announces the plan; a few bidding messages go.
            fleet.deliver_all();
            fleet.arrive_one();
            for _ in 0..(5 + seed * 7) {
                fleet.deliver_one();
            }
            fleet.kill(Rank(0));
            fleet.settle();
            assert!(fleet.idle());
            assert!(leader_converged(&fleet.positions, Rank(1)), "seed {seed}: {:?}", fleet.positions);
        }
    }

    #[test]
    fn a_follower_dies_during_the_bidding_and_the_leader_bids_again() {
        for seed in 0..6 {
            let starts = scattered(9, seed + 40);
            let mut fleet = Fleet::new(|s| Box::new(TokenRobot::new(s)), &starts, seed);
            fleet.deliver_all();
            fleet.arrive_one();
            for _ in 0..(3 + seed * 5) {
                fleet.deliver_one();
            }
            fleet.kill(Rank(3 + seed as u16));
            fleet.settle();
            assert!(leader_converged(&fleet.positions, Rank(0)), "seed {seed}: {:?}", fleet.positions);
            // The drive to the centre, then planning again, was one activation.
            assert_eq!(fleet.activations[&Rank(0)], 1, "seed {seed}");
        }
    }

    #[test]
    fn the_leader_dies_while_followers_move() {
        let starts = scattered(7, 3);
        let mut fleet = Fleet::new(|s| Box::new(TokenRobot::new(s)), &starts, 3);
        fleet.deliver_all();
        fleet.arrive_one();
        fleet.deliver_all();
        fleet.arrive_one();
        fleet.arrive_one();
        fleet.kill(Rank(0));
        fleet.settle();
        assert!(leader_converged(&fleet.positions, Rank(1)), "{:?}", fleet.positions);
    }
}
