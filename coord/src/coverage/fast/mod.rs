//! FAST: Frontier Allocation Synchronized by Token passing (thesis chapter 5, sections 5.4-5.7).
//!
//! One [`FastRobot`] is one robot's decision maker. It holds the robot's local map, takes part
//! in the token ring and, when it holds the token, picks its next frontier (Algorithm 5.3,
//! [`select`]) and asks its body for a one-cell move. Failures are handled by the beacon protocol
//! of Algorithms 5.4 and 5.5 ([`fault`]).
//!
//! The robot finite-state machine of thesis figure 5.2 appears as [`FsmState`]: *sense
//! neighbouring cells* while the body senses, *wait for token* with the token timer τ1 armed,
//! *critical section* (one call, atomic), *move towards target* while the body steps, and
//! *handle timeout* during a re-formation. A robot accepts the token only once its move and
//! sensing are done, so the order of decisions is fixed by the ring alone: this is what lets a
//! live fleet and the simulated host produce the same run.
//!
//! Choices where the thesis is silent, also listed in docs/algorithms.md:
//! - A robot keeps its allotted frontier until someone visits it or it is cleared; it only calls
//!   SelectNextTarget when it holds none. This keeps the token's updates within nine cells per
//!   robot (5.6.4: seven new frontiers, one flag, one visit). Algorithm 5.2 line 16 as printed
//!   calls SelectNextTarget in every critical section; [`Params::reselect`] =
//!   [`Reselect::EverySection`] does that: the robot unflags its target, selects again from the
//!   map it now holds (the old target included) and flags the result, so a target can move to a
//!   nearer frontier that sensing uncovered meanwhile.
//! - The first robot to see no frontier left marks the token complete; it makes one more lap so
//!   every robot stops, instead of robots dropping out of the ring one by one.
//!
//! A critical section costs what the token carries, not what the map holds (5.6.4 argues the
//! token is independent of the map; the bookkeeping here makes the computation so too):
//! - The exclusive-or of eq. 5.2 is kept as cells change ([`local_map`]): each write remembers
//!   the state its cell had at the last release, and the release reads the remembered cells that
//!   differ, in row-major order. That is the same list, in the same order, as comparing a copy of
//!   the map taken at the last release with the map now, without the copy or the comparison.
//! - The unallotted frontiers and the flagged cells are kept as sets. SelectNextTarget (5.6.3,
//!   [`select`]) searches breadth-first only as far as the first layer holding an unallotted
//!   frontier, with buffers kept from one call to the next, and is skipped when there is no
//!   unallotted frontier at all; the one-cell move searches from the target only as far as the
//!   robot. Both cost the cells within the distance to the target.
//! - The loop condition (Algorithm 5.2, line 20) is true at once while any cell is flagged; with
//!   no flag it looks at the neighbours of each unallotted frontier for a visited cell one step
//!   away (see [`local_map::LocalMap::has_reachable_frontiers`] for why that is the same answer).
//! - Only a re-formation (5.7.2) still costs the whole map: the resuming survivor sends its whole
//!   map, and the receiver takes it cell by cell.
//!
//! This module is not a host: it never sends anything itself. Drain [`FastRobot::poll_output`]
//! after every input and wake the node at [`FastRobot::poll_timeout`].

pub mod fault;
pub mod join;
pub mod local_map;
pub mod messages;
pub mod select;
pub mod timing;

use std::collections::{BTreeMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::coverage::map::{CellState, CoverageMap};
use crate::coverage::paths::PathCells;
use crate::coverage::{BodyCommand, Rank, SenseReading};
use crate::grid::{Cell, GridSize};
use crate::time::Millis;
use local_map::LocalMap;

pub use messages::{Acknowledgement, BeaconId, Epoch, FastMessage, Incarnation, RingConfig, Token, TokenStamp};
pub use select::PreferredDirection;
pub use timing::{Components as TimingComponents, FastTiming, TimingBasis};

/// Everything a FAST robot is configured with at network set-up (thesis 5.7.1).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FastConfig {
    /// This robot's rank.
    pub rank: Rank,
    /// Every robot of the team at start-up, including this one.
    pub team: Vec<Rank>,
    /// The grid's dimensions (the map itself is unknown and discovered by sensing).
    pub size: GridSize,
    /// The global preferred direction θ_P (5.6.3).
    pub preferred_direction: PreferredDirection,
    /// τ1 and τ2.
    pub timing: FastTiming,
    /// When SelectNextTarget runs ([`Params::reselect`]).
    pub reselect: Reselect,
    /// Which cells eq. 5.1's paths may use ([`Params::plan_through_unknown`]).
    pub path_cells: PathCells,
    /// `None`: a member of the team at network set-up. `Some(incarnation)`: started after it (a
    /// restarted or an added robot), so it joins the running fleet ([`join`]) as that
    /// incarnation instead of taking part in the set-up.
    pub join: Option<Incarnation>,
}

/// Parameters of FAST that the thesis leaves open or that switch a deviation from its printed
/// algorithms back (`[params.fast]`).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// When a robot calls SelectNextTarget. Default [`Reselect::OnArrival`].
    pub reselect: Reselect,
    /// Whether eq. 5.1's paths (the distance ρ of Algorithm 5.3 and the path walked, line 19)
    /// may cross unknown cells, as eq. 5.1 allows ([`PathCells::NotKnownBlocked`]). Default
    /// false: paths over known-free cells only.
    pub plan_through_unknown: bool,
}

/// When a FAST robot calls SelectNextTarget (Algorithm 5.2, line 16).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reselect {
    /// Only when it holds no allotted frontier: its target was visited, reached or cleared.
    #[default]
    OnArrival,
    /// In every critical section, as Algorithm 5.2 prints it: the held target is released and
    /// the selection made again.
    EverySection,
}

/// The states of the robot FSM of thesis figure 5.2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FsmState {
    /// The body is sensing the neighbouring cells.
    SenseNeighbouringCells,
    /// Waiting for the token, token timer armed.
    WaitForToken,
    /// Holding the token. Never observable between calls: the critical section is one call.
    CriticalSection,
    /// The body is stepping towards the target.
    MoveTowardsTarget,
    /// A timeout is being handled: beacon, acknowledgements, ring re-formation.
    HandleTimeout,
    /// Coverage is complete.
    Finished,
}

/// Something worth recording in a run's trace, reported by a node (the host adds rank and time).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FastEvent {
    /// The monitor accepted the token and so began a new iteration.
    RoundStarted {
        /// The iteration that began.
        round: u64,
    },
    /// This robot entered its critical section.
    TokenAccepted {
        /// The token's sequence number as received.
        seq: u64,
        /// The iteration.
        round: u64,
        /// The ring configuration number.
        epoch: u64,
        /// The sender.
        from: Rank,
    },
    /// This robot's allotted frontier changed (None: it holds none and stays where it is).
    TargetSelected {
        /// The new target.
        cell: Option<Cell>,
        /// The token sequence number under which it was chosen.
        seq: u64,
    },
    /// This robot released the token.
    TokenReleased {
        /// The released token's sequence number.
        seq: u64,
        /// The receiver.
        to: Rank,
        /// How many cell updates it carried.
        updates: usize,
        /// Whether it carried a whole map (the first token after a re-formation).
        full_map: bool,
    },
    /// A token was ignored (stale sequence number or configuration, or not addressed to us).
    TokenDropped {
        /// Its sequence number.
        seq: u64,
        /// Why.
        reason: String,
    },
    /// The token timer (or a beacon back-off) expired and this robot issued a beacon.
    BeaconIssued {
        /// The beacon.
        beacon: BeaconId,
    },
    /// This robot acknowledged a beacon.
    BeaconAcknowledged {
        /// The beacon.
        beacon: BeaconId,
    },
    /// This robot, as monitor, formed a new ring.
    RingFormed {
        /// The new configuration number.
        epoch: u64,
        /// Members.
        ring: Vec<Rank>,
        /// Members of the previous ring that did not answer.
        removed: Vec<Rank>,
        /// The survivor that resumes the token.
        resume_from: Rank,
    },
    /// This robot joined a new ring configuration.
    RingAdopted {
        /// The configuration number.
        epoch: u64,
        /// Its monitor.
        monitor: Rank,
        /// The monitor's incarnation when it formed the configuration (0 when a trace written
        /// before it was recorded is read).
        #[serde(default)]
        monitor_incarnation: Incarnation,
        /// Flags of departed robots cleared in this robot's map.
        cleared_flags: usize,
    },
    /// Coverage is complete as far as this robot can see.
    Finished {
        /// The iteration in which it learned so.
        round: u64,
    },
    /// This robot started after the network set-up and announced itself to the team ([`join`]).
    JoinAnnounced {
        /// Its incarnation.
        incarnation: Incarnation,
    },
    /// This robot, as monitor, took robots that announced themselves into the configuration it
    /// formed (by a splice at its token pass, or in a re-formation); a `ring_formed` precedes it.
    RobotsAdmitted {
        /// The configuration number.
        epoch: u64,
        /// The robots taken in, each with its incarnation.
        admitted: Vec<(Rank, Incarnation)>,
    },
    /// A newer configuration left this robot out: the others took it for dead (it answered a
    /// beacon too late, or not at all while it was stalled). It stops for good, and its host
    /// removes it from the mission as it would a dead robot ([`FastRobot::handle_peer_down`]).
    Excluded {
        /// The configuration number that left it out.
        epoch: u64,
        /// That configuration's monitor.
        monitor: Rank,
    },
}

impl FastEvent {
    /// What the event means to the host: `round_started` begins an iteration and
    /// `token_accepted` takes the token (the fault schedule of 5.9.1 counts both); `excluded`
    /// means the node left the team. Every other event is none of the host's business.
    pub fn milestone(&self) -> Option<crate::host::Milestone> {
        match self {
            FastEvent::RoundStarted { round } => Some(crate::host::Milestone::IterationBegan(*round)),
            FastEvent::TokenAccepted { round, .. } => Some(crate::host::Milestone::TokenTaken(*round)),
            FastEvent::Excluded { .. } => Some(crate::host::Milestone::LeftTeam),
            _ => None,
        }
    }
}

/// What a [`FastRobot`] asks its host to do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Output {
    /// Send a message to one peer (a broadcast is one `Send` per peer).
    Send {
        /// The receiver.
        to: Rank,
        /// The message.
        message: FastMessage,
    },
    /// Command the body.
    Body(BodyCommand),
    /// Record an event in the trace.
    Event(FastEvent),
}

/// Where the robot's protocol stands (the token-ring part of figure 5.2's states).
#[derive(Debug, Clone, PartialEq, Eq)]
enum Protocol {
    /// In a ring, taking turns with the token.
    Running,
    /// This robot issued a beacon and is gathering acknowledgements until the gather deadline
    /// (Algorithm 5.4, lines 1-2).
    Gathering { beacon: BeaconId, acknowledgements: BTreeMap<Rank, Acknowledgement> },
    /// Acknowledged a beacon (or forwarded results to the monitor) and waits for a new ring,
    /// beacon timer armed (Algorithm 5.5, lines 4-12; Algorithm 5.4, lines 5-10).
    AwaitingRing,
    /// The beacon timer expired; waiting rank x τ2 / 2 before beaconing (Algorithm 5.5, line 6).
    BackingOff,
    /// Coverage complete.
    Finished,
    /// Left out of a newer configuration: stopped for good ([`FastEvent::Excluded`]).
    Excluded,
}

/// The armed deadlines. Each kind is armed at most once; re-arming replaces the deadline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Timers {
    /// τ1: the token should be back by then.
    token: Option<Millis>,
    /// τ2 after a beacon this robot issued: stop gathering acknowledgements.
    gather: Option<Millis>,
    /// τ2 after acknowledging: a new ring should be set up by then.
    beacon: Option<Millis>,
    /// End of the rank-proportional back-off before beaconing.
    backoff: Option<Millis>,
}

impl Timers {
    fn earliest(&self) -> Option<Millis> {
        [self.token, self.gather, self.beacon, self.backoff].into_iter().flatten().min()
    }
}

/// An incarnation of a rank this robot takes for dead.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Exclusion {
    incarnation: Incarnation,
    cause: ExclusionCause,
}

/// What took an incarnation for dead here; it decides what ends the exclusion (see
/// `take_config`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ExclusionCause {
    /// The host's failure detector reported it dead ([`FastRobot::handle_peer_down`]).
    ReportedDead,
    /// A configuration this robot adopted left it out. With competing configurations of one
    /// number (a split fleet, each side's monitor leaving out the other's), being left out says
    /// only that one monitor did not hear it.
    LeftOut,
}

/// One robot running FAST.
#[derive(Debug, Clone)]
pub struct FastRobot {
    config: FastConfig,
    /// The local map, M_i (5.6.4), with the changes since the last release (eq. 5.2) and its
    /// frontier and flag sets kept as cells change.
    map: LocalMap,
    /// SelectNextTarget's and the move's searches, with buffers kept between critical sections.
    search: select::TargetSearch,
    position: Option<Cell>,
    /// Sensings not yet written into the map; they are integrated in the critical section (5.6.5).
    pending_sensings: Vec<SenseReading>,
    /// The frontier allotted to this robot.
    target: Option<Cell>,
    /// Whether a body command is outstanding.
    body_busy: bool,
    protocol: Protocol,
    epoch: Epoch,
    ring: Vec<Rank>,
    /// The sequence number of the last token this robot accepted.
    last_accepted_seq: Option<u64>,
    last_released: TokenStamp,
    /// A token that arrived while the body was busy or before its configuration was adopted.
    held_token: Option<Token>,
    /// The held token was already held when this robot last answered or issued a beacon, and no
    /// configuration was adopted since: it cannot be a token of the configuration that round
    /// forms (docs/algorithms.md, FAST item 12c).
    held_token_predates_round: bool,
    /// Whether the initial monitor has generated the first token.
    token_generated: bool,
    beacon_attempts: u32,
    /// Peers taken for dead: reported by the host's failure detector
    /// ([`FastRobot::handle_peer_down`]) or left out of a configuration this robot adopted. They
    /// are not waited for when gathering acknowledgements and their later messages are ignored
    /// (a beacon is answered with the configuration that left its sender out), so a process that
    /// was only stalled cannot bring a stale token or configuration back. Each with the
    /// incarnation taken for dead (a rank's newer incarnation is not excluded: its `Join`, or a
    /// configuration that lists it, ends the exclusion; see `join`), and why.
    excluded: BTreeMap<Rank, Exclusion>,
    /// While waiting for the ring of a beacon round this robot acknowledged: the configuration
    /// that beacon's sender held, which that ring supersedes.
    superseded_by_awaited_ring: Option<Epoch>,
    /// The configuration this robot adopted last (none before the first re-formation).
    last_config: Option<RingConfig>,
    /// This robot's incarnation ([`FastConfig::join`]).
    incarnation: Incarnation,
    /// Started after the network set-up and not yet a member of a configuration that lists it
    /// at its incarnation ([`join`]).
    joining: bool,
    /// Whether this robot holds the mission's map: from the start for the robots of the set-up,
    /// for a joining robot from the first whole map a token brings it.
    has_map: bool,
    /// The newest incarnation heard of, per rank (0 for the team at set-up).
    incarnations: BTreeMap<Rank, Incarnation>,
    /// Robots that announced an incarnation the ring does not have yet: the monitor splices them
    /// in at its next critical section, a re-formation takes them in from their answers.
    joiners: BTreeMap<Rank, Incarnation>,
    /// The member after this one that joined and has no map yet: the next token released to it
    /// carries the whole map.
    full_map_for: Option<Rank>,
    /// τ1 and τ2 in force: the configured ones, τ1 raised by re-formations that found nobody
    /// dead (see [`fault`]).
    timing: FastTiming,
    timers: Timers,
    outputs: VecDeque<Output>,
}

impl FastRobot {
    /// A robot at network set-up: the ring is the whole team, rank 0 is the monitor.
    pub fn new(config: FastConfig) -> Self {
        let mut ring = config.team.clone();
        ring.sort();
        ring.dedup();
        let map = LocalMap::new(config.size);
        // The lowest rank is the initial monitor (rank 0 in a full team, thesis 5.6.2).
        let epoch = Epoch::first(ring.first().copied().unwrap_or(config.rank));
        Self {
            map,
            search: select::TargetSearch::new(config.path_cells),
            position: None,
            pending_sensings: Vec::new(),
            target: None,
            body_busy: false,
            protocol: Protocol::Running,
            epoch,
            ring,
            last_accepted_seq: None,
            last_released: TokenStamp::default(),
            held_token: None,
            held_token_predates_round: false,
            token_generated: false,
            beacon_attempts: 0,
            excluded: BTreeMap::new(),
            superseded_by_awaited_ring: None,
            last_config: None,
            incarnation: config.join.unwrap_or_default(),
            joining: config.join.is_some(),
            has_map: config.join.is_none(),
            incarnations: config.team.iter().map(|r| (*r, Incarnation::default())).collect(),
            joiners: BTreeMap::new(),
            full_map_for: None,
            timing: config.timing,
            timers: Timers::default(),
            outputs: VecDeque::new(),
            config,
        }
    }

    /// This robot's rank.
    pub fn rank(&self) -> Rank {
        self.config.rank
    }

    /// The robot's local map.
    pub fn map(&self) -> &CoverageMap {
        self.map.coverage_map()
    }

    /// The current ring members, in rank order.
    pub fn ring(&self) -> &[Rank] {
        &self.ring
    }

    /// The current monitor.
    pub fn monitor(&self) -> Rank {
        self.epoch.monitor
    }

    /// The frontier allotted to this robot, if any.
    pub fn target(&self) -> Option<Cell> {
        self.target
    }

    /// Whether coverage is complete as far as this robot knows.
    pub fn is_finished(&self) -> bool {
        self.protocol == Protocol::Finished
    }

    /// Whether a newer configuration left this robot out, so it has stopped for good.
    pub fn is_excluded(&self) -> bool {
        self.protocol == Protocol::Excluded
    }

    /// Whether the robot has stopped taking part: coverage complete, or excluded.
    fn has_stopped(&self) -> bool {
        matches!(self.protocol, Protocol::Finished | Protocol::Excluded)
    }

    /// The state of figure 5.2 the robot is in.
    pub fn fsm_state(&self) -> FsmState {
        match self.protocol {
            Protocol::Finished | Protocol::Excluded => FsmState::Finished,
            Protocol::Gathering { .. } | Protocol::AwaitingRing | Protocol::BackingOff => FsmState::HandleTimeout,
            Protocol::Running if self.body_busy && self.position.is_none() => FsmState::SenseNeighbouringCells,
            Protocol::Running if self.body_busy => FsmState::MoveTowardsTarget,
            Protocol::Running => FsmState::WaitForToken,
        }
    }

    /// The team has been set up: sense the start cell.
    pub fn handle_start(&mut self, _now: Millis) {
        self.body_busy = true;
        self.outputs.push_back(Output::Body(BodyCommand::Sense));
    }

    /// The body finished sensing (after start-up or after a move).
    pub fn handle_body_report(&mut self, now: Millis, reading: SenseReading) {
        self.body_busy = false;
        self.position = Some(reading.at);
        self.pending_sensings.push(reading);
        if self.protocol != Protocol::Running {
            return;
        }
        // The initial monitor creates the token once it has sensed its start cell (5.6.2).
        if !self.token_generated
            && !self.joining
            && self.epoch.number == 0
            && self.config.rank == self.epoch.monitor
            && self.last_accepted_seq.is_none()
        {
            self.token_generated = true;
            let me = self.config.rank;
            self.held_token = Some(Token {
                seq: 0,
                epoch: self.epoch,
                round: 0,
                from: me,
                to: me,
                updates: Vec::new(),
                full_map: None,
                complete_by: None,
            });
        }
        self.enter_entry_section(now);
    }

    /// A message from a peer.
    pub fn handle_peer_message(&mut self, now: Millis, from: Rank, message: FastMessage) {
        if self.has_stopped() {
            return;
        }
        // A newer incarnation of a rank taken for dead is not that rank's old self: its
        // announcement is heard whatever became of the old one.
        if let FastMessage::Join { incarnation } = message {
            self.receive_join(now, from, incarnation);
            return;
        }
        if self.excluded.contains_key(&from) {
            self.answer_excluded(from, &message);
            return;
        }
        if !messages::is_plausible(&message) {
            self.event(FastEvent::TokenDropped { seq: 0, reason: format!("implausible counters in a message from {from}") });
            return;
        }
        match message {
            FastMessage::Token(token) => self.receive_token(now, token),
            FastMessage::Beacon { beacon, incarnation, epoch } => {
                if self.is_stale_incarnation(from, incarnation) {
                    return;
                }
                self.acknowledge_beacon(now, beacon, epoch)
            }
            FastMessage::Acknowledgement(ack) => self.receive_acknowledgement(now, ack),
            FastMessage::BeaconResults { beacon, acknowledgements } => self.receive_beacon_results(now, from, beacon, acknowledgements),
            FastMessage::RingConfig(config) => self.adopt_ring(now, config),
            FastMessage::Join { .. } => {}
        }
    }

    /// Fires every timer whose deadline is at or before `now`.
    pub fn handle_timeout(&mut self, now: Millis) {
        let due = |deadline: Option<Millis>| deadline.is_some_and(|d| d <= now);
        if due(self.timers.token) {
            self.timers.token = None;
            self.issue_beacon(now);
        }
        if due(self.timers.gather) {
            self.timers.gather = None;
            self.finish_gathering(now);
        }
        if due(self.timers.beacon) {
            self.timers.beacon = None;
            self.back_off(now);
        }
        if due(self.timers.backoff) {
            self.timers.backoff = None;
            self.issue_beacon(now);
        }
    }

    /// The host's failure detector declared `peer` dead. This is an addition to Algorithms
    /// 5.4-5.5, which notice a death only by the token timeout τ1 and wait the whole τ2 for
    /// acknowledgements that will never come:
    /// - if the dead robot is this robot's Nearest Downstream Neighbour (so the token it passes
    ///   on would be lost) and this robot is waiting for the token, its token timer expires now
    ///   and it beacons at once (if it is busy in its remainder section, it beacons when it next
    ///   waits for the token instead of arming τ1); the other survivors keep their timers, so one
    ///   beacon starts the round rather than N-1 concurrent ones;
    /// - a beacon's gathering ends as soon as every robot of the team not reported down has
    ///   answered, instead of at τ2;
    /// - that incarnation is excluded for good: its later messages are ignored, so a process that
    ///   was only stalled cannot bring a stale token or configuration back;
    /// - a notice naming an incarnation older than one this robot has heard announce itself
    ///   (`Join`) is ignored: that process is already replaced, and the notice only came late
    ///   (the supervisor's notice and the new incarnation's announcement travel by different
    ///   routes). A notice that names no incarnation (a heartbeat timeout, a closed connection)
    ///   is about whichever process the rank runs.
    ///
    /// τ1 and τ2 stay the fallback for a death no detector reports. A host without a detector
    /// (the simulated host unless it models the supervisor, as in the thesis's setting and the
    /// sweeps) never calls this, and the node behaves exactly as printed.
    pub fn handle_peer_down(&mut self, now: Millis, peer: Rank, incarnation: Option<Incarnation>) {
        if incarnation.is_some_and(|dead| self.is_stale_incarnation(peer, dead)) {
            return;
        }
        if peer == self.config.rank || self.has_stopped() {
            return;
        }
        let dead = incarnation.unwrap_or_else(|| self.known_incarnation(peer));
        if !self.exclude(peer, dead, ExclusionCause::ReportedDead) {
            return;
        }
        if self.whole_team_answered() {
            self.timers.gather = None;
            self.finish_gathering(now);
            return;
        }
        if self.ring.contains(&peer) && self.downstream() == peer && self.timers.token.is_some_and(|deadline| deadline > now) {
            self.timers.token = Some(now);
            self.handle_timeout(now);
        }
    }

    /// The earliest instant at which [`FastRobot::handle_timeout`] should be called.
    pub fn poll_timeout(&self) -> Option<Millis> {
        self.timers.earliest()
    }

    /// The next output, if any.
    pub fn poll_output(&mut self) -> Option<Output> {
        self.outputs.pop_front()
    }

    /// Takes incarnation `incarnation` of `rank` for dead (or a later one it already took), for
    /// `cause`; returns whether the rank was not excluded before. A report of death outlasts a
    /// configuration's leaving out: once reported, the exclusion stays reported.
    fn exclude(&mut self, rank: Rank, incarnation: Incarnation, cause: ExclusionCause) -> bool {
        match self.excluded.get_mut(&rank) {
            Some(excluded) => {
                excluded.incarnation = excluded.incarnation.max(incarnation);
                if cause == ExclusionCause::ReportedDead {
                    excluded.cause = cause;
                }
                false
            }
            None => {
                self.excluded.insert(rank, Exclusion { incarnation, cause });
                true
            }
        }
    }

    /// The next robot in the ring after this one, the Nearest Downstream Neighbour (5.7.1).
    fn downstream(&self) -> Rank {
        let me = self.config.rank;
        self.ring.iter().copied().find(|r| *r > me).or_else(|| self.ring.first().copied()).unwrap_or(me)
    }

    fn event(&mut self, event: FastEvent) {
        self.outputs.push_back(Output::Event(event));
    }

    fn send(&mut self, to: Rank, message: FastMessage) {
        self.outputs.push_back(Output::Send { to, message });
    }

    /// Entry section (Algorithm 5.2, line 3): take a waiting token, or arm the token timer.
    fn enter_entry_section(&mut self, now: Millis) {
        // Without a first sensing the robot does not know where it stands: a token that came
        // before the start waits for it.
        if self.protocol != Protocol::Running || self.body_busy || self.position.is_none() {
            return;
        }
        if self.joining {
            self.announce_join(now);
            return;
        }
        if let Some(token) = self.held_token.take() {
            if token.epoch == self.epoch && !self.has_map && token.full_map.is_none() {
                // Acting on updates without the map they update would select frontiers others
                // hold: the token is dropped, and the re-formation its loss leads to names this
                // robot as one without a map, so the robot before it sends the whole map.
                self.event(FastEvent::TokenDropped { seq: token.seq, reason: "no map yet, and the token carries none".to_owned() });
            } else if token.epoch == self.epoch {
                self.critical_section(now, token);
                return;
            }
            if token.epoch > self.epoch {
                // Its configuration has not reached us yet; keep it for when it does.
                self.held_token = Some(token);
            }
        }
        if self.excluded.contains_key(&self.downstream()) || self.joiners.contains_key(&self.downstream()) {
            // The token went (or would go) to a robot reported dead, or to a rank whose newer
            // incarnation announced itself (so the one in the ring is gone): it is lost, and
            // waiting τ1 for it would only delay the beacon (see `handle_peer_down`).
            self.issue_beacon(now);
            return;
        }
        self.timers.token = Some(now.plus(self.timing.token_timeout_ms));
    }

    fn receive_token(&mut self, now: Millis, token: Token) {
        let drop_reason = if token.to != self.config.rank {
            Some(format!("addressed to {}", token.to))
        } else if self.joining {
            Some("not yet a member: this incarnation has not been taken into a ring".to_owned())
        } else if token.epoch < self.epoch {
            Some(format!("stale configuration {}", token.epoch.number))
        } else {
            self.last_accepted_seq.filter(|seen| token.seq <= *seen).map(|seen| format!("stale sequence number (accepted {seen} already)"))
        };
        if let Some(reason) = drop_reason {
            self.event(FastEvent::TokenDropped { seq: token.seq, reason });
            return;
        }
        let newer = self.held_token.as_ref().is_none_or(|held| (token.epoch, token.seq) > (held.epoch, held.seq));
        if newer {
            self.held_token = Some(token);
            self.held_token_predates_round = false;
        }
        self.enter_entry_section(now);
    }

    /// Critical section (Algorithm 5.2, lines 14-18), then the move of the remainder section.
    fn critical_section(&mut self, now: Millis, token: Token) {
        self.timers.token = None;
        let me = self.config.rank;
        let round = if me == self.epoch.monitor { token.round.saturating_add(1) } else { token.round };
        if me == self.epoch.monitor {
            self.event(FastEvent::RoundStarted { round });
        }
        self.event(FastEvent::TokenAccepted { seq: token.seq, round, epoch: token.epoch.number, from: token.from });

        // Line 14: read the token and update the map (5.6.5): others' changes first, then ours,
        // which are newer.
        match &token.full_map {
            Some(cells) => {
                if self.map.replace_with(cells) {
                    self.has_map = true;
                } else {
                    self.event(FastEvent::TokenDropped {
                        seq: token.seq,
                        reason: "full map of the wrong size; its updates were applied without it".to_owned(),
                    });
                    self.map.apply(&token.updates);
                }
            }
            None => self.map.apply(&token.updates),
        }
        for reading in std::mem::take(&mut self.pending_sensings) {
            self.map.integrate_sensing(&reading);
        }

        // Line 15: the sequence number.
        self.last_accepted_seq = Some(token.seq);
        let seq = token.seq.saturating_add(1);

        if let Some(origin) = token.complete_by {
            self.finish(round);
            let next = self.downstream();
            if next != origin && next != me {
                self.release(Token { seq, round, from: me, to: next, complete_by: Some(origin), ..token });
            }
            return;
        }

        // Lines 16-17: keep the allotted frontier while it is still ours, else select and flag.
        // Re-selecting every section first hands the held target back to the unallotted set, so
        // the selection sees the map as if this robot held nothing; choosing the same cell again
        // leaves no trace in the token (the exclusive-or of eq. 5.2 compares with the release).
        let mut still_ours = self.target.is_some_and(|cell| self.map.state(cell) == CellState::Flagged(me));
        if still_ours && self.config.reselect == Reselect::EverySection {
            if let Some(cell) = self.target {
                self.map.set(cell, CellState::Frontier);
            }
            still_ours = false;
        }
        if !still_ours {
            let at = self.position.unwrap_or(Cell::new(0, 0));
            // With no unallotted frontier anywhere there is nothing to search for.
            let selected = if !self.map.has_unallotted_frontiers() {
                None
            } else {
                self.search.select_next_target(self.map.coverage_map(), at, self.config.preferred_direction)
            };
            if let Some(cell) = selected {
                self.map.set(cell, CellState::Flagged(me));
            }
            if selected != self.target {
                self.event(FastEvent::TargetSelected { cell: selected, seq });
            }
            self.target = selected;
        }

        let next = self.downstream();
        // Line 20: nothing left to cover (a frontier no visited cell can reach, e.g. a free cell
        // touched only diagonally between obstacles, does not count), or nothing left that a
        // living robot can reach: no robot holds a flag and this one found nothing to select,
        // so every frontier left lies beyond the reach of every survivor (it was sensed by a
        // robot that died where no one else can follow; a frontier is always reachable by the
        // robot that sensed it, which flags it in its next critical section). Never in the
        // first iteration, whose token has not yet carried every robot's first sensing: a
        // monitor boxed in at its start would otherwise end the mission for everyone (both found
        // by the fault search, docs/algorithms.md FAST item 5). One last lap tells everyone.
        let out_of_reach = self.target.is_none() && !self.map.has_flags();
        if round >= 2 && (out_of_reach || !self.map.has_reachable_frontiers()) {
            self.finish(round);
            if next != me {
                self.release(Token {
                    seq,
                    round,
                    from: me,
                    to: next,
                    updates: self.map.changes_since_release(),
                    full_map: None,
                    complete_by: Some(me),
                    epoch: self.epoch,
                });
            }
            return;
        }

        // A joining robot is spliced in at the monitor's token pass ([`join`]): the token goes on
        // in the new configuration, so no map is lost on the way.
        let next = if me == self.epoch.monitor && !self.joiners.is_empty() {
            self.splice_joiners(TokenStamp { seq, round });
            self.downstream()
        } else {
            next
        };

        // Line 18: release the token with the exclusive-or of our map (eq. 5.2).
        let updates = self.map.changes_since_release();
        self.release(Token { seq, epoch: self.epoch, round, from: me, to: next, updates, full_map: None, complete_by: None });

        // Line 19: one step closer to the target. Without one the robot stays, and waits again.
        let step = match (self.position, self.target) {
            (Some(at), Some(target)) => self.search.first_step(self.map.coverage_map(), at, target),
            _ => None,
        };
        match step {
            Some(cell) => {
                self.body_busy = true;
                self.outputs.push_back(Output::Body(BodyCommand::MoveTo { cell, round }));
            }
            None => self.enter_entry_section(now),
        }
    }

    fn release(&mut self, mut token: Token) {
        // A member that joined and has no map yet gets the whole map with its first token.
        if token.full_map.is_none() && self.full_map_for == Some(token.to) {
            token.full_map = Some(self.map.cells().to_vec());
        }
        if self.full_map_for == Some(token.to) {
            self.full_map_for = None;
        }
        self.map.mark_released();
        self.last_released = TokenStamp { seq: token.seq, round: token.round };
        self.event(FastEvent::TokenReleased {
            seq: token.seq,
            to: token.to,
            updates: token.updates.len(),
            full_map: token.full_map.is_some(),
        });
        let to = token.to;
        self.send(to, FastMessage::Token(token));
    }

    fn finish(&mut self, round: u64) {
        self.protocol = Protocol::Finished;
        self.timers = Timers::default();
        self.held_token = None;
        self.event(FastEvent::Finished { round });
    }
}

#[cfg(test)]
mod tests;
