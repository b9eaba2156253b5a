//! Distributed dining philosophers: the synchronisation behind STATE's order-preserving schedule
//! (thesis 3.5.4), after the hygienic solution of Chandy and Misra (1984).
//!
//! STATE activates a robot only while its clockwise and anticlockwise neighbours stay silent, and
//! it does so without a clock or a coordinator: the robots exclude each other by passing messages.
//! That is distributed mutual exclusion on a *conflict graph* whose vertices are robots and whose
//! edges join robots that must not be active together. One [`Philosopher`] is one robot's share of
//! the protocol: *thinking* is STATE's idle state, *hungry* is a robot that wants to run its
//! activation cycle, *eating* is the activation cycle itself. The graph is arbitrary; STATE uses a
//! ring, and with two robots both ring neighbours are the same peer, which shares a single fork.
//!
//! # The hygienic solution
//! Every edge carries one *fork* and one *request token*. A robot eats only while it holds the
//! forks of all its edges, which is why two neighbours never eat at once. A hungry robot that holds
//! an edge's token but not its fork sends the token to ask for the fork ([`PhilosopherMessage::RequestFork`]).
//! Forks are *dirty* once used: a robot that holds a dirty fork and the token hands the fork over,
//! cleaned, as soon as it is not eating; a clean fork is kept until its holder has eaten with it.
//! Finishing a meal dirties every fork the robot holds.
//!
//! The forks define a *precedence graph*: the edge {u, v} points from u to v (u goes first) when u
//! holds the fork clean, when the fork is on its way to u clean, or when v holds it dirty (or it
//! is on its way to v dirty). Handing a fork over never turns an edge round; only finishing a meal
//! does, and it turns every edge of the robot towards it (the *edge reversal* of 3.5.4), making it
//! a sink. As long as this graph has no cycle there is neither deadlock nor starvation: among the
//! hungry robots waiting for each other, one with no hungry predecessor is handed every fork it
//! lacks, and once a hungry robot's request has reached a neighbour, that neighbour eats at most
//! once more before it (a second time it would need back a fork the hungry robot keeps clean).
//!
//! # Why the graph stays acyclic: meal clocks
//! Each robot keeps a *meal clock*. Finishing a meal sets it one above the largest clock it has
//! heard from a neighbour (every fork carries its sender's clock), so it exceeds the clock of every
//! neighbour. Every edge points from the endpoint with the smaller stamp `(meal clock, id)` to the
//! one with the larger: it is true at the start (all clocks are zero, see below), a meal turns all
//! the eater's edges towards it just as its stamp becomes the largest among its neighbours, and a
//! neighbour's clock cannot move while we hold the fork it would need to eat. A graph whose every
//! edge climbs a total order has no cycle.
//!
//! Initial placement: the fork of {a, b} starts dirty at the higher id, the token at the lower id.
//! All clocks start at zero, so stamps order by id and every edge points from the lower id to the
//! higher: the lower id has precedence and gets the fork first when both are hungry.
//!
//! # Regeneration when a robot dies
//! When a robot dies, its neighbours drop the edges to it ([`Philosopher::remove_neighbour`]), and
//! in a ring the two robots either side of it become neighbours ([`Philosopher::add_neighbour`]).
//! No orientation fixed by ids alone is safe for that new edge: in a ring 0, 1, 2, 3 where 0, 1
//! and 2 ate in that order, 3's death leaves the path 0 → 1 → 2, and a new fork dirty at 0 would
//! close the cycle 2 → 0 → 1 → 2, in which three hungry robots can each keep one clean fork and wait
//! for the next forever. The new edge is therefore oriented by the meal clocks, like every other:
//! - One end (the caller says which; the lower id is the natural choice) starts with the fork, but
//!   may not eat with it or give it away yet; the other end starts with neither fork nor token.
//! - The other end sends its meal clock and the token in [`PhilosopherMessage::NewEdge`] once it is
//!   not eating. It cannot eat again before it gets the fork, so that clock stays current.
//! - When the holder has that message and is not eating, it compares stamps. If its own stamp is
//!   the larger, it keeps the fork, dirty, and returns the token; otherwise it sends the fork,
//!   dirty, and keeps the token. Either way the edge points from the smaller stamp to the larger,
//!   so the argument above covers it and the graph stays acyclic.
//!
//! A new edge excludes its two ends from the moment both have added it, except for meals already
//! under way at that moment.
//!
//! # What this module is not
//! It does no IO, keeps no time and detects no failures: the host delivers messages (reliably, in
//! any order: FIFO is not needed), decides when a robot is hungry and when its activation ends,
//! and tells the philosopher which neighbours died and which appeared.

use std::collections::{BTreeMap, VecDeque};
use std::fmt::Debug;

use serde::{Deserialize, Serialize};

use crate::coverage::Rank;

/// At most this many [`PhilosopherMessage::NewEdge`] messages from robots that are not (yet)
/// neighbours are kept. A ring closing over one dead robot needs one; the cap keeps
/// misbehaving peers from growing the table.
const MAX_EARLY_NEW_EDGES: usize = 16;

/// A message between two neighbours about the fork of the edge they share.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PhilosopherMessage {
    /// The edge's request token. A hungry robot sends it to ask for the fork; the holder of a
    /// regenerated fork also sends it back once the new edge is oriented.
    RequestFork,
    /// The edge's fork.
    Fork {
        /// The sender's meal clock.
        meal_clock: u64,
        /// Whether the fork arrives dirty: only the first hand-over of a regenerated fork does.
        dirty: bool,
    },
    /// The first message over a regenerated edge, from the end without the fork: its meal clock,
    /// and with it the request token.
    NewEdge {
        /// The sender's meal clock.
        meal_clock: u64,
    },
}

/// What a philosopher asks its host to do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PhilosopherOutput<Id = Rank> {
    /// Deliver `message` to neighbour `to`.
    Send {
        /// The neighbour.
        to: Id,
        /// The message.
        message: PhilosopherMessage,
    },
    /// This robot holds every fork: its activation cycle may run. Call
    /// [`Philosopher::finish_eating`] when it is done.
    StartEating,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Appetite {
    Thinking,
    Hungry,
    Eating,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hygiene {
    Clean,
    Dirty,
}

/// Where an edge is in its life: plain Chandy-Misra, or one of the two ends of a regenerated edge
/// that is not yet oriented.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum EdgePhase {
    /// Oriented: the plain rules apply.
    Settled,
    /// This end holds a regenerated fork and waits for the other end's meal clock (and then for
    /// its own meal, if any, to end) before orienting the edge.
    AwaitingPeerClock { peer_meal_clock: Option<u64> },
    /// This end has no fork and must send its meal clock once it is not eating.
    OwesMealClock,
}

#[derive(Debug, Clone)]
struct Edge {
    fork: Option<Hygiene>,
    token: bool,
    /// The largest meal clock heard from the neighbour: the next meal's clock must exceed it.
    peer_meal_clock: u64,
    phase: EdgePhase,
}

/// One robot's part of the distributed dining philosophers: feed it with the `become_hungry`,
/// `finish_eating`, `handle_message`, `remove_neighbour` and `add_neighbour` inputs and drain
/// [`Philosopher::poll_output`] after each.
#[derive(Debug, Clone)]
pub struct Philosopher<Id = Rank> {
    me: Id,
    appetite: Appetite,
    meal_clock: u64,
    edges: BTreeMap<Id, Edge>,
    /// `NewEdge` messages that arrived before the host added their sender as a neighbour: the two
    /// ends of a regenerated edge learn about it at different times.
    early_new_edges: BTreeMap<Id, u64>,
    outputs: VecDeque<PhilosopherOutput<Id>>,
    duplicate_forks: u64,
    ignored_messages: u64,
}

impl<Id: Ord + Copy + Debug> Philosopher<Id> {
    /// A thinking philosopher at start-up, with an edge to each of `neighbours` (duplicates, as
    /// when a ring of two lists the same peer clockwise and anticlockwise, share one edge; `me`
    /// itself is skipped). The fork of each edge starts dirty at the higher id and its token at
    /// the lower, so the precedence graph is ordered by id and acyclic.
    pub fn new(me: Id, neighbours: &[Id]) -> Self {
        let edges = neighbours
            .iter()
            .filter(|&&peer| peer != me)
            .map(|&peer| {
                let fork = (me > peer).then_some(Hygiene::Dirty);
                (peer, Edge { fork, token: fork.is_none(), peer_meal_clock: 0, phase: EdgePhase::Settled })
            })
            .collect();
        Self {
            me,
            appetite: Appetite::Thinking,
            meal_clock: 0,
            edges,
            early_new_edges: BTreeMap::new(),
            outputs: VecDeque::new(),
            duplicate_forks: 0,
            ignored_messages: 0,
        }
    }

    /// This robot's id.
    pub fn id(&self) -> Id {
        self.me
    }

    /// The current neighbours, in id order.
    pub fn neighbours(&self) -> impl Iterator<Item = Id> + '_ {
        self.edges.keys().copied()
    }

    /// Whether the robot waits for forks to start its activation cycle.
    pub fn is_hungry(&self) -> bool {
        self.appetite == Appetite::Hungry
    }

    /// Whether the robot's activation cycle is running.
    pub fn is_eating(&self) -> bool {
        self.appetite == Appetite::Eating
    }

    /// The meal clock: how late this robot's last meal was in the order that orients the edges.
    pub fn meal_clock(&self) -> u64 {
        self.meal_clock
    }

    /// How many forks arrived for an edge whose fork this robot already held (and were ignored).
    pub fn duplicate_forks(&self) -> u64 {
        self.duplicate_forks
    }

    /// How many other messages were ignored: from non-neighbours, duplicate tokens, or out of turn.
    pub fn ignored_messages(&self) -> u64 {
        self.ignored_messages
    }

    /// The robot wants to run its activation cycle. No effect unless it is thinking.
    pub fn become_hungry(&mut self) {
        if self.appetite == Appetite::Thinking {
            self.appetite = Appetite::Hungry;
            self.advance();
        }
    }

    /// The activation cycle is over: the forks become dirty and requests that were deferred while
    /// eating are answered. No effect unless the robot is eating.
    pub fn finish_eating(&mut self) {
        if self.appetite != Appetite::Eating {
            return;
        }
        let heard = self.edges.values().map(|edge| edge.peer_meal_clock).max().unwrap_or(0);
        // Above every neighbour's clock: this meal turns all our edges towards us, and the stamps
        // must agree with that orientation.
        self.meal_clock = self.meal_clock.max(heard).saturating_add(1);
        for edge in self.edges.values_mut() {
            if edge.fork.is_some() {
                edge.fork = Some(Hygiene::Dirty);
            }
        }
        self.appetite = Appetite::Thinking;
        self.advance();
    }

    /// A message from a peer. Anything that does not fit the protocol's state (a non-neighbour, a
    /// second fork or token for one edge) is ignored and counted, never trusted.
    pub fn handle_message(&mut self, from: Id, message: PhilosopherMessage) {
        if from == self.me {
            self.ignore(from, message, "from itself");
            return;
        }
        let Some(edge) = self.edges.get_mut(&from) else {
            match message {
                // The sender may have added the edge before our host told us about it.
                PhilosopherMessage::NewEdge { meal_clock }
                    if self.early_new_edges.len() < MAX_EARLY_NEW_EDGES || self.early_new_edges.contains_key(&from) =>
                {
                    self.early_new_edges.insert(from, meal_clock);
                }
                _ => self.ignore(from, message, "not a neighbour"),
            }
            return;
        };
        match message {
            PhilosopherMessage::RequestFork => {
                if edge.token || edge.phase != EdgePhase::Settled {
                    self.ignore(from, message, "token already here or edge not oriented");
                    return;
                }
                edge.token = true;
            }
            PhilosopherMessage::Fork { meal_clock, dirty } => {
                if edge.fork.is_some() {
                    self.duplicate_forks += 1;
                    self.ignore(from, message, "fork already here");
                    return;
                }
                if edge.phase != EdgePhase::Settled {
                    self.ignore(from, message, "edge not oriented");
                    return;
                }
                edge.fork = Some(if dirty { Hygiene::Dirty } else { Hygiene::Clean });
                edge.peer_meal_clock = edge.peer_meal_clock.max(meal_clock);
            }
            PhilosopherMessage::NewEdge { meal_clock } => {
                if edge.phase != (EdgePhase::AwaitingPeerClock { peer_meal_clock: None }) {
                    self.ignore(from, message, "no regenerated fork awaiting a clock");
                    return;
                }
                edge.phase = EdgePhase::AwaitingPeerClock { peer_meal_clock: Some(meal_clock) };
                edge.token = true;
            }
        }
        self.advance();
    }

    /// Neighbour `peer` died: its edge, fork and token go. This may let a hungry robot eat.
    pub fn remove_neighbour(&mut self, peer: Id) {
        self.early_new_edges.remove(&peer);
        if self.edges.remove(&peer).is_some() {
            self.advance();
        }
    }

    /// `peer` became a neighbour (a ring closing over a dead robot): a new edge with a regenerated
    /// fork. Exactly one of its two ends must pass `holds_fork = true` (the lower id, say); that
    /// only says where the fork waits while the ends agree on its orientation by their meal clocks
    /// (see the module documentation). No effect if `peer` is already a neighbour, as when a ring
    /// of three loses one robot, or is this robot.
    pub fn add_neighbour(&mut self, peer: Id, holds_fork: bool) {
        if peer == self.me || self.edges.contains_key(&peer) {
            return;
        }
        let early_clock = self.early_new_edges.remove(&peer);
        let edge = if holds_fork {
            Edge {
                fork: Some(Hygiene::Dirty),
                // The token travels with the other end's NewEdge.
                token: early_clock.is_some(),
                peer_meal_clock: 0,
                phase: EdgePhase::AwaitingPeerClock { peer_meal_clock: early_clock },
            }
        } else {
            Edge { fork: None, token: false, peer_meal_clock: 0, phase: EdgePhase::OwesMealClock }
        };
        self.edges.insert(peer, edge);
        self.advance();
    }

    /// The next output, if any.
    pub fn poll_output(&mut self) -> Option<PhilosopherOutput<Id>> {
        self.outputs.pop_front()
    }

    fn ignore(&mut self, from: Id, message: PhilosopherMessage, reason: &str) {
        self.ignored_messages += 1;
        tracing::debug!(me = ?self.me, ?from, ?message, reason, "philosopher ignored a message");
    }

    /// Applies every rule that the current state enables. The rules depend only on the state, not
    /// on the order in which messages arrived, which is why delivery need not be FIFO.
    fn advance(&mut self) {
        let me = self.me;
        let meal_clock = self.meal_clock;
        let eating = self.appetite == Appetite::Eating;
        let hungry = self.appetite == Appetite::Hungry;
        for (&peer, edge) in self.edges.iter_mut() {
            // A regenerated edge is oriented only outside meals, so that the clocks compared are
            // final until the fork moves.
            if !eating {
                match edge.phase {
                    EdgePhase::OwesMealClock => {
                        edge.phase = EdgePhase::Settled;
                        self.outputs.push_back(PhilosopherOutput::Send { to: peer, message: PhilosopherMessage::NewEdge { meal_clock } });
                    }
                    EdgePhase::AwaitingPeerClock { peer_meal_clock: Some(theirs) } => {
                        edge.phase = EdgePhase::Settled;
                        edge.peer_meal_clock = theirs;
                        // The fork ends dirty at the end with the larger stamp, so the edge points
                        // from the smaller stamp to the larger, like every other edge.
                        if (meal_clock, me) > (theirs, peer) {
                            edge.fork = Some(Hygiene::Dirty);
                            edge.token = false;
                            self.outputs.push_back(PhilosopherOutput::Send { to: peer, message: PhilosopherMessage::RequestFork });
                        } else {
                            edge.fork = None;
                            edge.token = true;
                            self.outputs.push_back(PhilosopherOutput::Send {
                                to: peer,
                                message: PhilosopherMessage::Fork { meal_clock, dirty: true },
                            });
                        }
                    }
                    EdgePhase::AwaitingPeerClock { peer_meal_clock: None } | EdgePhase::Settled => {}
                }
            }
            if edge.phase != EdgePhase::Settled {
                continue;
            }
            // The neighbour asked and we have used this fork: it has precedence now. This holds
            // even when we are hungry, which is what prevents starvation.
            if !eating && edge.token && edge.fork == Some(Hygiene::Dirty) {
                edge.fork = None;
                self.outputs
                    .push_back(PhilosopherOutput::Send { to: peer, message: PhilosopherMessage::Fork { meal_clock, dirty: false } });
            }
            if hungry && edge.token && edge.fork.is_none() {
                edge.token = false;
                self.outputs.push_back(PhilosopherOutput::Send { to: peer, message: PhilosopherMessage::RequestFork });
            }
        }
        if hungry && self.edges.values().all(|edge| edge.phase == EdgePhase::Settled && edge.fork.is_some()) {
            self.appetite = Appetite::Eating;
            self.outputs.push_back(PhilosopherOutput::StartEating);
        }
    }
}

#[cfg(test)]
mod tests {
    //! The scheduler below delivers in-flight messages in a seeded random order: either FIFO per
    //! ordered pair of robots with random interleaving across pairs, or fully random (any message
    //! in flight may overtake any other). The protocol only needs reliable delivery, so both must
    //! pass.

    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn ring_neighbours(i: u16, n: u16) -> [Rank; 2] {
        [Rank((i + 1) % n), Rank((i + n - 1) % n)]
    }

    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    enum Delivery {
        FifoPerPair,
        Random,
    }

    #[derive(Debug, Clone, Copy)]
    struct Envelope {
        from: Rank,
        to: Rank,
        message: PhilosopherMessage,
    }

    /// A whole table of philosophers and the messages between them, with the checks of every
    /// property run after every input.
    struct Table {
        rng: ChaCha8Rng,
        delivery: Delivery,
        philosophers: BTreeMap<Rank, Philosopher>,
        /// The living robots in ring order.
        ring: Vec<Rank>,
        in_flight: Vec<Envelope>,
        /// One per input (and per idle tick): the order in which things happened.
        event: u64,
        meal_started: BTreeMap<Rank, u64>,
        meal_ends: BTreeMap<Rank, u64>,
        hungry_since: BTreeMap<Rank, u64>,
        /// (me, peer) -> the event at which me added peer; edges from `new` count as event 0.
        added_at: BTreeMap<(Rank, Rank), u64>,
        /// (hungry u, neighbour v) -> meals v started holding u's request while u stayed hungry.
        overtakes: BTreeMap<(Rank, Rank), u32>,
        meals: BTreeMap<Rank, u64>,
        longest_wait: u64,
        most_eating_at_once: usize,
        max_meal: u64,
    }

    impl Table {
        fn ring(n: u16, seed: u64, delivery: Delivery) -> Self {
            let philosophers = (0..n).map(|i| (Rank(i), Philosopher::new(Rank(i), &ring_neighbours(i, n)))).collect();
            Self {
                rng: ChaCha8Rng::seed_from_u64(seed),
                delivery,
                philosophers,
                ring: (0..n).map(Rank).collect(),
                in_flight: Vec::new(),
                event: 0,
                meal_started: BTreeMap::new(),
                meal_ends: BTreeMap::new(),
                hungry_since: BTreeMap::new(),
                added_at: BTreeMap::new(),
                overtakes: BTreeMap::new(),
                meals: BTreeMap::new(),
                longest_wait: 0,
                most_eating_at_once: 0,
                max_meal: 12,
            }
        }

        fn mutual(&self, u: Rank, v: Rank) -> bool {
            let has = |a: Rank, b: Rank| self.philosophers.get(&a).is_some_and(|p| p.edges.contains_key(&b));
            has(u, v) && has(v, u)
        }

        fn input(&mut self, robot: Rank, apply: impl FnOnce(&mut Philosopher)) {
            self.event += 1;
            let Some(philosopher) = self.philosophers.get_mut(&robot) else { return };
            apply(philosopher);
            let mut outputs = Vec::new();
            while let Some(output) = philosopher.poll_output() {
                outputs.push(output);
            }
            for output in outputs {
                match output {
                    PhilosopherOutput::Send { to, message } => self.in_flight.push(Envelope { from: robot, to, message }),
                    PhilosopherOutput::StartEating => self.started_eating(robot),
                }
            }
            self.check_exclusion();
            self.check_forks_and_orientation();
        }

        fn started_eating(&mut self, v: Rank) {
            assert!(self.philosophers[&v].is_eating());
            self.meal_started.insert(v, self.event);
            let length = self.rng.random_range(1..=self.max_meal);
            self.meal_ends.insert(v, self.event + length);
            *self.meals.entry(v).or_default() += 1;
            let since = self.hungry_since.remove(&v).unwrap_or(self.event);
            self.longest_wait = self.longest_wait.max(self.event - since);
            self.overtakes.retain(|&(u, _), _| u != v);
            let neighbours: Vec<Rank> = self.philosophers[&v].neighbours().collect();
            for u in neighbours {
                // Only meals begun after u's request reached v count: until then v cannot know.
                if self.mutual(u, v) && self.philosophers[&u].is_hungry() && self.philosophers[&v].edges[&u].token {
                    let count = self.overtakes.entry((u, v)).or_default();
                    *count += 1;
                    assert!(*count <= 1, "{v} ate twice while its neighbour {u} stayed hungry");
                }
            }
            let eating = self.philosophers.values().filter(|p| p.is_eating()).count();
            self.most_eating_at_once = self.most_eating_at_once.max(eating);
        }

        fn hungry(&mut self, robot: Rank) {
            let Some(philosopher) = self.philosophers.get(&robot) else { return };
            if !philosopher.is_hungry() && !philosopher.is_eating() {
                self.hungry_since.insert(robot, self.event + 1);
                self.input(robot, |p| p.become_hungry());
            }
        }

        fn finish(&mut self, robot: Rank) {
            self.meal_started.remove(&robot);
            self.meal_ends.remove(&robot);
            self.input(robot, |p| p.finish_eating());
        }

        fn deliver(&mut self, index: usize) {
            let envelope = self.in_flight.remove(index);
            if self.philosophers.contains_key(&envelope.to) {
                self.input(envelope.to, |p| p.handle_message(envelope.from, envelope.message));
            }
        }

        /// Delivers one message chosen at random under the table's delivery discipline.
        fn deliver_random(&mut self) {
            let picked = self.rng.random_range(0..self.in_flight.len());
            let index = match self.delivery {
                Delivery::Random => picked,
                // The oldest message of the picked message's pair goes first.
                Delivery::FifoPerPair => {
                    let Envelope { from, to, .. } = self.in_flight[picked];
                    self.in_flight.iter().position(|e| e.from == from && e.to == to).unwrap_or(picked)
                }
            };
            self.deliver(index);
        }

        /// Delivers everything in flight, oldest first, until nothing is left.
        fn deliver_all(&mut self) {
            while !self.in_flight.is_empty() {
                self.deliver(0);
            }
        }

        fn eating(&self) -> Vec<Rank> {
            self.philosophers.iter().filter(|(_, p)| p.is_eating()).map(|(&r, _)| r).collect()
        }

        /// Robot `dead` vanishes with its state; its messages in flight are still delivered.
        fn kill(&mut self, dead: Rank) -> (Rank, Rank) {
            let Some(at) = self.ring.iter().position(|&r| r == dead) else { panic!("{dead} is not alive") };
            let len = self.ring.len();
            let (before, after) = (self.ring[(at + len - 1) % len], self.ring[(at + 1) % len]);
            self.ring.remove(at);
            self.philosophers.remove(&dead);
            self.meal_started.remove(&dead);
            self.meal_ends.remove(&dead);
            self.hungry_since.remove(&dead);
            self.overtakes.retain(|&(u, v), _| u != dead && v != dead);
            (before, after)
        }

        /// What the host of `robot` does when it learns that `dead` died and `new_neighbour` is
        /// its neighbour across the gap.
        fn repair(&mut self, robot: Rank, dead: Rank, new_neighbour: Rank) {
            self.input(robot, |p| p.remove_neighbour(dead));
            let is_new = new_neighbour != robot && self.philosophers.get(&robot).is_some_and(|p| !p.edges.contains_key(&new_neighbour));
            if is_new {
                // Recorded first: the checks run inside `input`.
                self.added_at.insert((robot, new_neighbour), self.event + 1);
                self.input(robot, |p| p.add_neighbour(new_neighbour, robot < new_neighbour));
            }
        }

        fn quiescent(&self) -> bool {
            self.in_flight.iter().all(|e| !self.philosophers.contains_key(&e.to))
                && self.philosophers.values().all(|p| !p.is_hungry() && !p.is_eating())
        }

        /// No two neighbours eat at once, unless both meals began before their own end added
        /// the edge (they were not neighbours when they started).
        fn check_exclusion(&self) {
            for (&u, p) in &self.philosophers {
                if !p.is_eating() {
                    continue;
                }
                for v in p.neighbours().filter(|&v| v > u) {
                    if !self.mutual(u, v) || !self.philosophers[&v].is_eating() {
                        continue;
                    }
                    let predates = |a: Rank, b: Rank| self.meal_started[&a] < self.added_at.get(&(a, b)).copied().unwrap_or(0);
                    assert!(predates(u, v) && predates(v, u), "neighbours {u} and {v} eat at once (event {})", self.event);
                }
            }
        }

        /// Every oriented edge has exactly one fork and one token, held or in flight, and points
        /// from the smaller stamp (meal clock, rank) to the larger: the precedence graph is
        /// acyclic. A thinking robot holds only dirty forks.
        fn check_forks_and_orientation(&self) {
            for (&u, p) in &self.philosophers {
                if !p.is_hungry() && !p.is_eating() {
                    assert!(p.edges.values().all(|e| e.fork != Some(Hygiene::Clean)), "thinking {u} holds a clean fork");
                }
                for (&v, eu) in p.edges.iter().filter(|(&v, _)| v > u) {
                    if !self.mutual(u, v) {
                        continue;
                    }
                    let ev = &self.philosophers[&v].edges[&u];
                    let between = || self.in_flight.iter().filter(|e| (e.from == u && e.to == v) || (e.from == v && e.to == u));
                    let forks_in_flight: Vec<Envelope> =
                        between().filter(|e| matches!(e.message, PhilosopherMessage::Fork { .. })).copied().collect();
                    let forks = usize::from(eu.fork.is_some()) + usize::from(ev.fork.is_some()) + forks_in_flight.len();
                    assert!(forks <= 1, "edge {u}-{v} has {forks} forks");
                    if eu.phase != EdgePhase::Settled || ev.phase != EdgePhase::Settled {
                        continue;
                    }
                    assert_eq!(forks, 1, "edge {u}-{v} has no fork");
                    let tokens = usize::from(eu.token)
                        + usize::from(ev.token)
                        + between()
                            .filter(|e| matches!(e.message, PhilosopherMessage::RequestFork | PhilosopherMessage::NewEdge { .. }))
                            .count();
                    assert_eq!(tokens, 1, "edge {u}-{v} has {tokens} tokens");
                    // Who yields precedence on this edge?
                    let yields = match (eu.fork, ev.fork, forks_in_flight.first()) {
                        (Some(Hygiene::Dirty), _, _) | (_, Some(Hygiene::Clean), _) => u,
                        (Some(Hygiene::Clean), _, _) | (_, Some(Hygiene::Dirty), _) => v,
                        (None, None, Some(Envelope { to, message: PhilosopherMessage::Fork { dirty, .. }, .. })) => {
                            let other = if *to == u { v } else { u };
                            if *dirty {
                                *to
                            } else {
                                other
                            }
                        }
                        _ => unreachable!("one fork was counted"),
                    };
                    let other = if yields == u { v } else { u };
                    let stamp = |r: Rank| (self.philosophers[&r].meal_clock, r);
                    assert!(stamp(yields) > stamp(other), "edge {u}-{v}: {yields} yields but has the smaller stamp");
                }
            }
        }
    }

    #[derive(Debug, Clone, Copy)]
    struct Scenario {
        n: u16,
        seed: u64,
        delivery: Delivery,
        kills: usize,
        /// Steps during which robots become hungry; then the table drains.
        steps: u64,
    }

    /// The longest a hungry robot may wait, in events (inputs and idle ticks). The longest seen
    /// over all the scenarios here is about 100 (rings of 12); this is the "bounded" of the
    /// starvation check.
    const WAIT_BOUND: u64 = 1_000;
    /// Steps allowed after the last hunger for every hungry robot to eat and every message to land.
    const DRAIN_BOUND: u64 = 50_000;

    /// Random hunger, random meal lengths, random delivery, and `kills` robots killed one after
    /// the other (each after the previous gap is repaired), with their neighbours repairing the
    /// ring at independent random moments.
    fn run(scenario: Scenario) -> Table {
        let mut table = Table::ring(scenario.n, scenario.seed, scenario.delivery);
        let mut kill_steps: Vec<u64> = (0..scenario.kills.min(usize::from(scenario.n) - 1))
            .map(|_| table.rng.random_range(scenario.steps / 4..scenario.steps * 3 / 4))
            .collect();
        kill_steps.sort_unstable();
        kill_steps.reverse();
        // (due event, robot, dead, new neighbour)
        let mut repairs: Vec<(u64, Rank, Rank, Rank)> = Vec::new();
        let mut step = 0;
        loop {
            step += 1;
            let feeding = step <= scenario.steps;
            if !feeding && repairs.is_empty() && table.quiescent() {
                break;
            }
            assert!(step <= scenario.steps + DRAIN_BOUND, "{scenario:?}: no quiescence: deadlock or starvation");
            if let Some((&robot, _)) = table.meal_ends.iter().find(|(_, &end)| end <= table.event) {
                table.finish(robot);
                continue;
            }
            if let Some(at) = repairs.iter().position(|&(due, ..)| due <= table.event) {
                let (_, robot, dead, new_neighbour) = repairs.remove(at);
                table.repair(robot, dead, new_neighbour);
                continue;
            }
            if repairs.is_empty() && kill_steps.last().is_some_and(|&at| at <= step) {
                kill_steps.pop();
                let dead = table.ring[table.rng.random_range(0..table.ring.len())];
                let (before, after) = table.kill(dead);
                for (robot, new_neighbour) in [(before, after), (after, before)] {
                    let due = table.event + table.rng.random_range(0..40);
                    repairs.push((due, robot, dead, new_neighbour));
                }
                if before == after {
                    repairs.pop();
                }
                continue;
            }
            if feeding && table.rng.random_bool(0.2) {
                let robot = table.ring[table.rng.random_range(0..table.ring.len())];
                table.hungry(robot);
            } else if !table.in_flight.is_empty() {
                table.deliver_random();
            } else {
                // Nothing to deliver: let time pass so that meals end.
                table.event += 1;
            }
        }
        assert!(table.longest_wait <= WAIT_BOUND, "{scenario:?}: a robot waited {} events", table.longest_wait);
        assert!(table.hungry_since.is_empty());
        table
    }

    fn everyone_eats(table: &Table) {
        for robot in &table.ring {
            assert!(table.meals.get(robot).copied().unwrap_or(0) > 0, "{robot} never ate");
        }
    }

    #[test]
    fn two_philosophers_share_one_fork() {
        let mut table = Table::ring(2, 0, Delivery::FifoPerPair);
        for p in table.philosophers.values() {
            assert_eq!(p.edges.len(), 1, "both ring neighbours are the same peer: one edge");
        }
        // The higher rank starts with the dirty fork, the lower with the token.
        assert_eq!(table.philosophers[&Rank(1)].edges[&Rank(0)].fork, Some(Hygiene::Dirty));
        assert!(table.philosophers[&Rank(0)].edges[&Rank(1)].token);

        table.hungry(Rank(0));
        assert_eq!(table.in_flight.len(), 1, "rank 0 asks for the fork");
        table.hungry(Rank(1));
        assert_eq!(table.eating(), vec![Rank(1)], "the request is still on its way: rank 1 holds the fork and eats");
        table.deliver_all();
        assert_eq!(table.eating(), vec![Rank(1)], "a fork is not taken from a meal");
        table.finish(Rank(1));
        table.hungry(Rank(1));
        table.deliver_all();
        assert_eq!(table.eating(), vec![Rank(0)], "rank 1 must hand over its dirty fork before eating again");
        assert!(table.philosophers[&Rank(1)].is_hungry());
        table.finish(Rank(0));
        table.deliver_all();
        assert_eq!(table.eating(), vec![Rank(1)]);
        table.finish(Rank(1));
        // Nobody asked for rank 1's dirty fork: it may eat again at once.
        table.hungry(Rank(1));
        assert_eq!(table.eating(), vec![Rank(1)]);
        table.finish(Rank(1));
        table.hungry(Rank(0));
        table.deliver_all();
        assert_eq!(table.eating(), vec![Rank(0)]);
    }

    #[test]
    fn a_lone_philosopher_eats_at_once() {
        let mut p = Philosopher::new(Rank(4), &[Rank(4)]);
        p.become_hungry();
        assert_eq!(p.poll_output(), Some(PhilosopherOutput::StartEating));
        assert!(p.is_eating());
        p.finish_eating();
        assert!(!p.is_eating() && !p.is_hungry());
        assert_eq!(p.poll_output(), None);
    }

    /// All hungry at once, messages delivered in sending order, meals ended one at a time: each
    /// eats exactly once, and neighbours never together.
    fn all_hungry_round(n: u16) -> Vec<Vec<Rank>> {
        let mut table = Table::ring(n, 0, Delivery::FifoPerPair);
        for i in 0..n {
            table.hungry(Rank(i));
        }
        let mut rounds = Vec::new();
        loop {
            table.deliver_all();
            let eating = table.eating();
            if eating.is_empty() {
                break;
            }
            rounds.push(eating.clone());
            for robot in eating {
                table.finish(robot);
            }
        }
        assert!(table.philosophers.values().all(|p| !p.is_hungry()), "someone is still hungry: deadlock");
        for i in 0..n {
            assert_eq!(table.meals[&Rank(i)], 1);
        }
        rounds
    }

    #[test]
    fn ring_of_three_all_hungry() {
        let rounds = all_hungry_round(3);
        // A triangle: nobody can eat together.
        assert!(rounds.iter().all(|round| round.len() == 1), "{rounds:?}");
        assert_eq!(rounds.len(), 3);
    }

    #[test]
    fn ring_of_five_all_hungry() {
        let rounds = all_hungry_round(5);
        assert!(rounds.len() <= 5, "{rounds:?}");
        assert!(rounds.iter().all(|round| round.len() <= 2), "at most two of five can eat together: {rounds:?}");
    }

    #[test]
    fn ring_of_twelve_all_hungry() {
        let rounds = all_hungry_round(12);
        // The initial precedence graph is the chain 0 -> 1 -> ... -> 11 and the meals happen to
        // follow it (11 holds both its forks, then 0, 1, ...): correct, but sequential. Robots
        // that get hungry at different times eat concurrently (`random_rings_without_failures`).
        assert_eq!(rounds.len(), 12, "{rounds:?}");
        assert_eq!(rounds[0], vec![Rank(11)]);
    }

    #[test]
    fn random_rings_without_failures() {
        for n in [2, 3, 5, 12] {
            for seed in 0..10 {
                for delivery in [Delivery::FifoPerPair, Delivery::Random] {
                    let table = run(Scenario { n, seed, delivery, kills: 0, steps: 3_000 });
                    everyone_eats(&table);
                    if n >= 5 {
                        assert!(table.most_eating_at_once >= 2, "n={n} seed={seed}: never two at once");
                    }
                }
            }
        }
    }

    #[test]
    fn random_rings_with_kills() {
        for n in [2, 3, 4, 5, 12] {
            for seed in 0..10 {
                for delivery in [Delivery::FifoPerPair, Delivery::Random] {
                    let table = run(Scenario { n, seed, delivery, kills: 3, steps: 4_000 });
                    assert_eq!(table.ring.len(), usize::from(n) - 3.min(usize::from(n) - 1));
                    everyone_eats(&table);
                }
            }
        }
    }

    #[test]
    fn waits_stay_short() {
        let table = run(Scenario { n: 12, seed: 7, delivery: Delivery::Random, kills: 2, steps: 20_000 });
        assert!(table.longest_wait < WAIT_BOUND / 10, "longest wait {}", table.longest_wait);
    }

    /// Ranks 0, 1 and 2 of a ring of four eat in that order, so the path 0 -> 1 -> 2 is directed;
    /// then 3 dies. A fork dirty at 0 on the new edge would close a cycle; the meal clocks put it
    /// dirty at 2 instead.
    #[test]
    fn regenerated_fork_follows_the_meal_clocks() {
        let mut table = Table::ring(4, 0, Delivery::FifoPerPair);
        for i in 0..3 {
            table.hungry(Rank(i));
            table.deliver_all();
            assert_eq!(table.eating(), vec![Rank(i)]);
            table.finish(Rank(i));
            table.deliver_all();
        }
        let clocks: Vec<u64> = (0..4).map(|i| table.philosophers[&Rank(i)].meal_clock()).collect();
        assert_eq!(clocks, vec![1, 2, 3, 0]);
        table.kill(Rank(3));
        table.repair(Rank(0), Rank(3), Rank(2));
        // Rank 0 holds the regenerated fork but may not use it before the edge is oriented.
        assert_eq!(table.philosophers[&Rank(0)].edges[&Rank(2)].fork, Some(Hygiene::Dirty));
        table.hungry(Rank(0));
        table.deliver_all();
        assert_eq!(table.eating(), vec![], "the new edge is not oriented yet");
        table.repair(Rank(2), Rank(3), Rank(0));
        table.deliver_all();
        // Rank 2 ate last: the fork went to it dirty, and came back clean because rank 0 was hungry.
        assert_eq!(table.eating(), vec![Rank(0)]);
        assert_eq!(table.philosophers[&Rank(0)].edges[&Rank(2)].fork, Some(Hygiene::Clean));
        table.finish(Rank(0));
        for i in 0..3 {
            table.hungry(Rank(i));
        }
        let mut eaten = 0;
        while eaten < 3 {
            table.deliver_all();
            let eating = table.eating();
            assert!(!eating.is_empty(), "deadlock");
            eaten += eating.len();
            for robot in eating {
                table.finish(robot);
            }
        }
        assert!(table.philosophers.values().all(|p| !p.is_hungry()));
    }

    /// Why the new edge is not simply given to the lower rank: after 0, 1, 2 ate in that order and
    /// 3 died, a fork dirty at 0 (token at 2) closes the cycle 0 -> 1 -> 2 -> 0, and three hungry
    /// robots deadlock, each keeping one clean fork.
    #[test]
    fn regeneration_by_rank_alone_can_deadlock() {
        let mut table = Table::ring(4, 0, Delivery::FifoPerPair);
        for i in 0..3 {
            table.hungry(Rank(i));
            table.deliver_all();
            table.finish(Rank(i));
            table.deliver_all();
        }
        table.kill(Rank(3));
        // The naive orientation forced into the state, bypassing `Table::input` whose
        // orientation check rightly rejects it: fork dirty at 0, token at 2.
        let mut philosophers = std::mem::take(&mut table.philosophers);
        for (robot, fork, token) in [(Rank(0), Some(Hygiene::Dirty), false), (Rank(2), None, true)] {
            let p = philosophers.get_mut(&robot).unwrap();
            p.remove_neighbour(Rank(3));
            let peer = if robot == Rank(0) { Rank(2) } else { Rank(0) };
            p.edges.insert(peer, Edge { fork, token, peer_meal_clock: 0, phase: EdgePhase::Settled });
        }
        let mut in_flight: VecDeque<(Rank, Rank, PhilosopherMessage)> = VecDeque::new();
        let drain = |from: Rank, p: &mut Philosopher, in_flight: &mut VecDeque<_>| {
            while let Some(output) = p.poll_output() {
                match output {
                    PhilosopherOutput::Send { to, message } => in_flight.push_back((from, to, message)),
                    PhilosopherOutput::StartEating => panic!("{from} ate: no deadlock"),
                }
            }
        };
        for (&robot, p) in philosophers.iter_mut() {
            p.become_hungry();
            drain(robot, p, &mut in_flight);
        }
        while let Some((from, to, message)) = in_flight.pop_front() {
            let p = philosophers.get_mut(&to).unwrap();
            p.handle_message(from, message);
            drain(to, p, &mut in_flight);
        }
        // All hungry, nothing in flight, and each keeps one clean fork: deadlock.
        for (robot, p) in &philosophers {
            assert!(p.is_hungry());
            assert_eq!(p.edges.values().filter(|e| e.fork == Some(Hygiene::Clean)).count(), 1, "{robot}");
        }
    }

    #[test]
    fn new_edge_before_the_holder_knows_is_kept() {
        let mut table = Table::ring(4, 0, Delivery::FifoPerPair);
        table.kill(Rank(3));
        // The non-holder's host learns first; its NewEdge reaches 0 before 0's host repairs.
        table.repair(Rank(2), Rank(3), Rank(0));
        table.deliver_all();
        assert_eq!(table.philosophers[&Rank(0)].early_new_edges.get(&Rank(2)), Some(&0));
        table.repair(Rank(0), Rank(3), Rank(2));
        table.deliver_all();
        for i in 0..3 {
            let edges = &table.philosophers[&Rank(i)].edges;
            assert!(edges.values().all(|e| e.phase == EdgePhase::Settled), "{i}: {edges:?}");
        }
        // Both clocks are 0, so rank 2 has the larger stamp and holds the fork dirty.
        assert_eq!(table.philosophers[&Rank(2)].edges[&Rank(0)].fork, Some(Hygiene::Dirty));
        for i in 0..3 {
            table.hungry(Rank(i));
        }
        table.deliver_all();
        assert!(!table.eating().is_empty());
    }

    #[test]
    fn ring_of_three_losing_one_keeps_its_fork() {
        let mut table = Table::ring(3, 0, Delivery::FifoPerPair);
        let (before, after) = table.kill(Rank(1));
        assert_eq!((before, after), (Rank(0), Rank(2)));
        table.repair(Rank(0), Rank(1), Rank(2));
        table.repair(Rank(2), Rank(1), Rank(0));
        assert!(table.in_flight.is_empty(), "0 and 2 were neighbours already: nothing regenerated");
        table.hungry(Rank(0));
        table.hungry(Rank(2));
        table.deliver_all();
        assert_eq!(table.eating().len(), 1);
    }

    #[test]
    fn network_input_never_panics_and_is_counted() {
        let mut p = Philosopher::new(Rank(1), &[Rank(0), Rank(2)]);
        // Rank 1 holds the dirty fork of {0, 1}; a second one is a duplicate.
        p.handle_message(Rank(0), PhilosopherMessage::Fork { meal_clock: 5, dirty: false });
        assert_eq!(p.duplicate_forks(), 1);
        // A stranger, itself, and a token that is already here.
        p.handle_message(Rank(9), PhilosopherMessage::RequestFork);
        p.handle_message(Rank(9), PhilosopherMessage::Fork { meal_clock: u64::MAX, dirty: true });
        p.handle_message(Rank(1), PhilosopherMessage::RequestFork);
        p.handle_message(Rank(2), PhilosopherMessage::RequestFork);
        // A NewEdge over an edge that is not being regenerated.
        p.handle_message(Rank(0), PhilosopherMessage::NewEdge { meal_clock: 3 });
        assert_eq!(p.ignored_messages(), 6);
        assert_eq!(p.poll_output(), None);
        // Out-of-turn calls are no-ops.
        p.finish_eating();
        p.add_neighbour(Rank(0), true);
        p.add_neighbour(Rank(1), true);
        p.remove_neighbour(Rank(7));
        assert_eq!(p.neighbours().collect::<Vec<_>>(), vec![Rank(0), Rank(2)]);
        assert_eq!(p.poll_output(), None);
        // A huge clock from a peer saturates instead of overflowing.
        p.become_hungry();
        while p.poll_output().is_some() {}
        p.handle_message(Rank(2), PhilosopherMessage::Fork { meal_clock: u64::MAX, dirty: false });
        p.handle_message(Rank(0), PhilosopherMessage::RequestFork);
        assert!(p.is_eating());
        p.finish_eating();
        assert_eq!(p.meal_clock(), u64::MAX);
    }

    #[test]
    fn messages_are_serde() {
        // A compile-time check: the messages cross process boundaries, so `wire` must be able to
        // encode them.
        fn assert_serde<T: Serialize + for<'de> Deserialize<'de>>() {}
        assert_serde::<PhilosopherMessage>();
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]

        #[test]
        fn safe_and_live_on_any_ring(seed in any::<u64>(), n in 2u16..=12, fully_random in any::<bool>(), kills in 0usize..=3) {
            let delivery = if fully_random { Delivery::Random } else { Delivery::FifoPerPair };
            let table = run(Scenario { n, seed, delivery, kills, steps: 2_000 });
            prop_assert!(table.philosophers.values().all(|p| !p.is_hungry() && !p.is_eating()));
        }
    }
}
