//! What FAST robots say to each other (thesis figure 5.3 and Algorithms 5.4-5.5).
//!
//! These are the payloads; `wire` wraps them in versioned frames for the transports.

use std::cmp::Ordering;

use serde::{Deserialize, Serialize};

use super::FastTiming;
use crate::coverage::map::{CellState, CellUpdate};
use crate::coverage::Rank;
use crate::grid::Cell;

/// A token-ring configuration's identity. A newer configuration has a larger `number`; two
/// configurations formed concurrently with the same number are ordered by the monitor's rank, the
/// lower rank winning, so every robot settles on the same one; and two that one rank formed with
/// the same number, in different incarnations, by the incarnation, the newer winning.
///
/// The incarnation is part of the identity because a restarted monitor that heard from nobody
/// numbers its rings afresh: without it, its first ring and one its old incarnation formed were
/// the same configuration, and a robot that had been frozen through the restart went on acting
/// on the old one's token beside the new one's (fault search seed 27 408: two robots held one
/// target; docs/algorithms.md FAST item 12f).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Epoch {
    /// How many re-formations precede this configuration.
    pub number: u64,
    /// The monitor that formed it.
    pub monitor: Rank,
    /// The monitor's incarnation when it formed it.
    pub monitor_incarnation: Incarnation,
}

impl Epoch {
    /// The configuration set up at start-up: rank 0 is the initial monitor (thesis 5.6.2).
    pub const INITIAL: Epoch = Epoch::first(Rank(0));

    /// The configuration at network set-up, with `monitor` its (first-incarnation) monitor.
    pub const fn first(monitor: Rank) -> Epoch {
        Epoch { number: 0, monitor, monitor_incarnation: Incarnation(0) }
    }
}

impl Ord for Epoch {
    fn cmp(&self, other: &Self) -> Ordering {
        self.number
            .cmp(&other.number)
            .then_with(|| other.monitor.cmp(&self.monitor))
            .then_with(|| self.monitor_incarnation.cmp(&other.monitor_incarnation))
    }
}

impl PartialOrd for Epoch {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Which start of a robot's process this is: 0 for the robots of the team at network set-up
/// (thesis 5.7.1), one more for every later start of the same rank (a restarted robot), so a
/// rank's newer incarnation is told from its older ones and the older ones' messages stay
/// rejected (docs/algorithms.md, FAST, joining robots).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Incarnation(pub u32);

impl std::fmt::Display for Incarnation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// Identifies one released token: enough for a beacon sender to tell the freshest survivor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TokenStamp {
    /// The token's sequence number (0: this robot never released a token).
    pub seq: u64,
    /// The iteration it belonged to.
    pub round: u64,
}

/// The token (thesis figure 5.3): sequence number, sender, receiver and map updates.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Token {
    /// Incremented by every holder; the highest sequence number wins after a failure.
    pub seq: u64,
    /// The ring configuration this token circulates in; tokens of older configurations are stale.
    pub epoch: Epoch,
    /// The iteration: the monitor increments it each time the token reaches it.
    pub round: u64,
    /// Sender rank.
    pub from: Rank,
    /// Receiver rank.
    pub to: Rank,
    /// The exclusive-or of the sender's map before and after its critical section (eq. 5.2),
    /// which carries every change of the last ring round: at most nine cells per robot.
    pub updates: Vec<CellUpdate>,
    /// A whole map, sent only by the survivor that resumes the ring after a re-formation
    /// (thesis 5.7.2, "receive map from NAUN"), in row-major order.
    pub full_map: Option<Vec<CellState>>,
    /// Set by the first robot that sees no frontier left; the token then makes one last lap so
    /// every robot learns that coverage is complete (Algorithm 5.2, line 20).
    pub complete_by: Option<Rank>,
}

/// Names one beacon: who issued it and which of its attempts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct BeaconId {
    /// The beacon sender.
    pub from: Rank,
    /// The sender's attempt counter.
    pub attempt: u32,
}

/// The answer to a beacon (Algorithm 5.5, line 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Acknowledgement {
    /// The beacon being answered.
    pub beacon: BeaconId,
    /// The responding robot.
    pub rank: Rank,
    /// The last token this robot released.
    pub last_released: TokenStamp,
    /// The frontier this robot holds, if any, so its flag survives the re-formation.
    pub target: Option<Cell>,
    /// The configuration this robot is in, and so who it believes the monitor is.
    pub epoch: Epoch,
    /// The responder's incarnation: a ring formed from this answer lists the responder at it.
    pub incarnation: Incarnation,
    /// The responder has no map of the mission yet (a joining robot, or one admitted whose first
    /// token has not reached it): it is never the one that resumes the ring, never counts as the
    /// monitor, and the robot before it in the new ring sends it the whole map.
    pub needs_map: bool,
}

/// A new ring configuration, sent by the monitor to every member (Algorithm 5.4, line 14).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RingConfig {
    /// The new configuration's identity; its `monitor` is the robot that formed it.
    pub epoch: Epoch,
    /// Members in increasing rank order.
    pub ring: Vec<Rank>,
    /// The member whose last released token is the freshest; it sends its map on (the NAUN).
    pub resume_from: Rank,
    /// That token's stamp.
    pub resume: TokenStamp,
    /// The frontiers the members reported holding, re-asserted so a flag set just before a
    /// failure is not lost.
    pub flags: Vec<(Rank, Cell)>,
    /// τ1 and τ2 for the new configuration.
    pub timing: FastTiming,
    /// The incarnation of every member: a robot is a member only at the incarnation listed.
    pub incarnations: Vec<(Rank, Incarnation)>,
    /// The members that have no map yet (joined in this configuration, or admitted earlier and
    /// still without one): the flags an older incarnation of theirs set are void, and the member
    /// before each in the ring sends it the whole map with the first token it passes on.
    pub joined: Vec<Rank>,
}

impl RingConfig {
    /// The incarnation at which `rank` is a member, if it is one.
    pub fn incarnation_of(&self, rank: Rank) -> Option<Incarnation> {
        self.ring.contains(&rank).then(|| self.incarnations.iter().find(|(r, _)| *r == rank).map_or(Incarnation::default(), |(_, i)| *i))
    }
}

/// Every message a FAST robot sends to another.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum FastMessage {
    /// The token.
    Token(Token),
    /// A beacon (Algorithm 5.4, line 1): who is alive?
    Beacon {
        /// The beacon's id.
        beacon: BeaconId,
        /// The sender's incarnation: a beacon of an incarnation older than the receiver knows of
        /// is ignored.
        incarnation: Incarnation,
        /// The configuration its sender held when it issued it: the ring the beacon round forms
        /// supersedes it, so a robot that acknowledged the beacon and then receives it (or an
        /// older one) goes on waiting for that ring.
        epoch: Epoch,
    },
    /// An acknowledgement of a beacon.
    Acknowledgement(Acknowledgement),
    /// The beacon sender forwards what it gathered to a living monitor (Algorithm 5.4, line 4).
    BeaconResults {
        /// The beacon the acknowledgements answered.
        beacon: BeaconId,
        /// Every acknowledgement, the sender's own included.
        acknowledgements: Vec<Acknowledgement>,
    },
    /// A new ring configuration.
    RingConfig(RingConfig),
    /// A robot started after the network set-up (restarted, or added) announces itself to the
    /// team: the monitor splices it into the ring at its next token pass, or the next
    /// re-formation takes it in (docs/algorithms.md, FAST, joining robots).
    Join {
        /// The joiner's incarnation, higher than any earlier one of its rank.
        incarnation: Incarnation,
    },
}

/// Counters beyond this come from a broken or hostile peer: at one token hop per microsecond a
/// real fleet would need nine years to reach it. Rejecting them keeps every `+ 1` safe.
pub const MAX_PLAUSIBLE_COUNTER: u64 = 1 << 48;

/// Whether every counter in `message` is below [`MAX_PLAUSIBLE_COUNTER`].
pub fn is_plausible(message: &FastMessage) -> bool {
    let ok = |n: u64| n < MAX_PLAUSIBLE_COUNTER;
    let ack_ok = |a: &Acknowledgement| ok(a.epoch.number) && ok(a.last_released.seq) && ok(a.last_released.round);
    match message {
        FastMessage::Token(t) => ok(t.seq) && ok(t.round) && ok(t.epoch.number),
        FastMessage::Beacon { .. } | FastMessage::Join { .. } => true,
        FastMessage::Acknowledgement(a) => ack_ok(a),
        FastMessage::BeaconResults { acknowledgements, .. } => acknowledgements.iter().all(ack_ok),
        FastMessage::RingConfig(c) => ok(c.epoch.number) && ok(c.resume.seq) && ok(c.resume.round),
    }
}
