//! FAST's fault tolerance: IssueBeacon and AcknowledgeBeacon (thesis 5.7.2, Algorithms 5.4 and
//! 5.5).
//!
//! A robot whose token timer τ1 expires broadcasts a beacon and gathers acknowledgements for τ2
//! (or until every member of the current ring has answered, which makes a spurious beacon cheap).
//! Each acknowledgement carries the responder's rank, its configuration and the stamp of the last
//! token it released. If the monitor answered, the beacon sender forwards the acknowledgements to
//! it; otherwise the beacon sender becomes the monitor. The monitor forms a ring of the
//! respondents and names the respondent whose released token is the freshest: that robot (the
//! Nearest Active Upstream Neighbour of the lost token) sends its whole map on as the next token,
//! with the flags of departed robots cleared so their frontiers are covered by others.
//!
//! Choices where the thesis is terse:
//! - Two robots beaconing at once: the lower rank wins; the higher one abandons its own beacon and
//!   acknowledges the other.
//! - When a beacon sender's wait for the new ring times out, Algorithm 5.4 goes back to gathering;
//!   here it backs off and issues a fresh beacon, exactly as a responder does in Algorithm 5.5,
//!   since acknowledgements are only sent in answer to a beacon.
//! - Being left out of a configuration is final for that incarnation (an addition, in
//!   docs/algorithms.md): every member of the new ring excludes the robots of its old ring that
//!   the new one lacks and ignores their later messages, answering any of them with the
//!   configuration that left the sender out; a left-out robot that receives a newer
//!   configuration without itself stops ([`FastEvent::Excluded`]) and its host removes it as it
//!   would a dead robot. The monitor also sends the new configuration to the robots it removed,
//!   so one that was only stalled learns it as soon as it runs again. So a process that stalls
//!   past τ1 + τ2 cannot come back with a stale token, and two groups that formed rings apart
//!   (each missing the other's answers) do not merge: the group of the newer configuration
//!   goes on and the other stops as soon as it hears of it.
//! - Tokens of an older configuration are dropped; a token of a newer one is kept until that
//!   configuration arrives. The highest sequence number therefore wins, as 5.7.2 requires.

use std::collections::BTreeMap;

use super::{
    Acknowledgement, BeaconId, Epoch, ExclusionCause, FastEvent, FastMessage, FastRobot, FastTiming, Incarnation, Protocol, RingConfig,
    Token,
};

/// How far τ1 and τ2 may grow above their configured values after false alarms.
const MAX_TIMEOUT_GROWTH: u64 = 64;
use crate::coverage::{CellState, Rank};
use crate::time::Millis;

impl FastRobot {
    /// Algorithm 5.4, lines 1-2: broadcast a beacon and start gathering acknowledgements.
    pub(super) fn issue_beacon(&mut self, now: Millis) {
        self.beacon_attempts += 1;
        self.held_token_predates_round |= self.held_token.is_some();
        let beacon = BeaconId { from: self.config.rank, attempt: self.beacon_attempts };
        self.timers.token = None;
        self.timers.beacon = None;
        self.timers.backoff = None;
        self.timers.gather = Some(now.plus(self.timing.beacon_timeout_ms));
        self.protocol = Protocol::Gathering { beacon, acknowledgements: BTreeMap::new() };
        // Its own round now: the ring it waits for is the one it forms (or is forwarded).
        self.superseded_by_awaited_ring = None;
        self.event(FastEvent::BeaconIssued { beacon });
        let me = self.config.rank;
        // Every robot of the team not taken for dead hears the beacon.
        let team: Vec<Rank> = self.config.team.iter().copied().filter(|r| *r != me && !self.excluded.contains_key(r)).collect();
        let incarnation = self.incarnation;
        let epoch = self.epoch;
        for rank in &team {
            self.send(*rank, FastMessage::Beacon { beacon, incarnation, epoch });
        }
        if self.whole_team_answered() {
            self.timers.gather = None;
            self.finish_gathering(now);
        }
    }

    /// Algorithm 5.5: answer a beacon and wait for the new ring.
    pub(super) fn acknowledge_beacon(&mut self, now: Millis, beacon: BeaconId, sender_epoch: Epoch) {
        if let Protocol::Gathering { beacon: mine, .. } = &self.protocol {
            if mine.from < beacon.from {
                // Our own beacon takes precedence; the other sender will answer ours.
                return;
            }
        }
        self.timers.token = None;
        self.timers.gather = None;
        self.timers.backoff = None;
        // τ2 for the beacon sender to gather, and τ2 again for the new configuration to arrive:
        // with one τ2 the timer would expire just as a timely configuration reaches us.
        self.timers.beacon = Some(now.plus(self.timing.beacon_timeout_ms.saturating_mul(2)));
        self.protocol = Protocol::AwaitingRing;
        self.superseded_by_awaited_ring = Some(sender_epoch);
        self.held_token_predates_round |= self.held_token.is_some();
        let ack = self.own_acknowledgement(beacon);
        self.event(FastEvent::BeaconAcknowledged { beacon });
        self.send(beacon.from, FastMessage::Acknowledgement(ack));
    }

    pub(super) fn receive_acknowledgement(&mut self, now: Millis, ack: Acknowledgement) {
        let gathering_this = matches!(&self.protocol, Protocol::Gathering { beacon, .. } if *beacon == ack.beacon);
        if !gathering_this || self.is_stale_incarnation(ack.rank, ack.incarnation) {
            // Too late: the beacon's ring was formed without it, and a robot left out is out.
            return;
        }
        if let Protocol::Gathering { acknowledgements, .. } = &mut self.protocol {
            acknowledgements.insert(ack.rank, ack);
        }
        if self.whole_team_answered() {
            self.timers.gather = None;
            self.finish_gathering(now);
        }
    }

    /// A robot taken for dead sent `message`: it is ignored, and if this robot knows a
    /// configuration that leaves the sender out, the sender gets it, so a stalled incarnation
    /// learns at its first message that it is out and stops.
    pub(super) fn answer_excluded(&mut self, from: Rank, message: &FastMessage) {
        if matches!(message, FastMessage::RingConfig(_)) {
            return;
        }
        if let Some(config) = self.last_config.as_ref().filter(|c| !c.ring.contains(&from)) {
            let config = config.clone();
            self.send(from, FastMessage::RingConfig(config));
        }
    }

    /// Early end of gathering: every robot of the team not taken for dead has answered.
    /// Robots the host reported dead or left out of a configuration are not waited for
    /// ([`FastRobot::handle_peer_down`]).
    pub(super) fn whole_team_answered(&self) -> bool {
        let Protocol::Gathering { acknowledgements, .. } = &self.protocol else {
            return false;
        };
        let me = self.config.rank;
        self.config.team.iter().all(|r| *r == me || acknowledgements.contains_key(r) || self.excluded.contains_key(r))
    }

    /// Algorithm 5.4, lines 3-15: hand the results to a living monitor, or become the monitor.
    pub(super) fn finish_gathering(&mut self, now: Millis) {
        let Protocol::Gathering { beacon, acknowledgements } = std::mem::replace(&mut self.protocol, Protocol::AwaitingRing) else {
            return;
        };
        let mut acks: Vec<Acknowledgement> = acknowledgements.into_values().collect();
        acks.push(self.own_acknowledgement(beacon));
        // The freshest configuration among the respondents names the monitor they follow.
        let newest = acks.iter().map(|a| a.epoch).max().unwrap_or(self.epoch);
        let monitor = newest.monitor;
        // A robot without a map is not the monitor it names, whatever its rank: a restarted
        // monitor is a new incarnation that knows nothing of the ring (see `join`).
        let monitor_alive = acks.iter().any(|a| a.rank == monitor && !a.needs_map);
        if monitor_alive && monitor != self.config.rank {
            self.timers.beacon = Some(now.plus(self.timing.beacon_timeout_ms.saturating_mul(2)));
            self.send(monitor, FastMessage::BeaconResults { beacon, acknowledgements: acks });
        } else {
            self.form_ring(now, acks);
        }
    }

    pub(super) fn receive_beacon_results(&mut self, now: Millis, _from: Rank, beacon: BeaconId, mut acks: Vec<Acknowledgement>) {
        let me = self.config.rank;
        let newest = acks.iter().map(|a| a.epoch).max().unwrap_or(self.epoch);
        // Results gathered under an older configuration than ours are stale: we have re-formed
        // since, and forming again from them could issue a second configuration. A joining
        // robot is not the monitor it may once have been.
        if newest.monitor != me || newest < self.epoch || !self.has_map {
            return;
        }
        if !acks.iter().any(|a| a.rank == me) {
            acks.push(self.own_acknowledgement(beacon));
        }
        self.form_ring(now, acks);
    }

    /// As monitor, set up the network of the living robots (Algorithm 5.4, line 14).
    fn form_ring(&mut self, now: Millis, mut acks: Vec<Acknowledgement>) {
        let me = self.config.rank;
        // An answer of an incarnation older than one that has announced itself (gathered
        // before the restart, forwarded since) speaks for a process that is gone.
        acks.retain(|a| a.rank == me || !self.is_stale_incarnation(a.rank, a.incarnation));
        let number = acks.iter().map(|a| a.epoch.number).max().unwrap_or(0).max(self.epoch.number).saturating_add(1);
        let mut ring: Vec<Rank> = acks.iter().map(|a| a.rank).collect();
        ring.sort();
        ring.dedup();
        // The freshest released token; ties (nobody released one yet) go to the lowest rank. A
        // robot without a map never resumes: its whole map would wipe the others'. If no one
        // has a map (only joiners answered), this robot resumes with what it sensed.
        let freshest = acks
            .iter()
            .filter(|a| !a.needs_map)
            .max_by(|a, b| a.last_released.seq.cmp(&b.last_released.seq).then_with(|| b.rank.cmp(&a.rank)))
            .map(|a| (a.rank, a.last_released))
            .unwrap_or((me, self.last_released));
        let removed: Vec<Rank> = self.ring.iter().copied().filter(|r| !ring.contains(r)).collect();
        let joined: Vec<Rank> = acks.iter().filter(|a| a.needs_map && a.rank != freshest.0).map(|a| a.rank).collect();
        let admitted: Vec<(Rank, Incarnation)> =
            acks.iter().filter(|a| a.needs_map && a.rank != me).map(|a| (a.rank, a.incarnation)).collect();
        // A re-formation that found everyone of the old ring alive was a false alarm: τ1 is too
        // short for this fleet, so the new configuration doubles it (up to 64 times the
        // configured value). The thesis sets τ1 empirically (5.9.2); this keeps an
        // underestimate from livelocking the fleet in endless re-formations.
        let mut timing = self.timing;
        if removed.is_empty() && joined.is_empty() {
            let cap = self.config.timing.token_timeout_ms.saturating_mul(MAX_TIMEOUT_GROWTH);
            timing.token_timeout_ms = timing.token_timeout_ms.saturating_mul(2).min(cap).max(timing.token_timeout_ms);
        }
        let config = RingConfig {
            epoch: Epoch { number, monitor: me, monitor_incarnation: self.incarnation },
            ring: ring.clone(),
            resume_from: freshest.0,
            resume: freshest.1,
            flags: acks.iter().filter(|a| !a.needs_map).filter_map(|a| Some((a.rank, a.target?))).collect(),
            timing,
            incarnations: ring
                .iter()
                .map(|r| (*r, acks.iter().find(|a| a.rank == *r).map_or(Incarnation::default(), |a| a.incarnation)))
                .collect(),
            joined,
        };
        self.event(FastEvent::RingFormed { epoch: number, ring: ring.clone(), removed: removed.clone(), resume_from: freshest.0 });
        if !admitted.is_empty() {
            self.event(FastEvent::RobotsAdmitted { epoch: number, admitted });
        }
        // The removed robots hear it too: one that was only stalled learns that it is out.
        for rank in ring.iter().copied().filter(|r| *r != me).chain(removed.iter().copied()) {
            self.send(rank, FastMessage::RingConfig(config.clone()));
        }
        self.adopt_ring(now, config);
    }

    /// Join a new configuration; the freshest survivor sends its map on as the next token. A newer
    /// configuration without this robot means the others took it for dead: it stops.
    pub(super) fn adopt_ring(&mut self, now: Millis, config: RingConfig) {
        let me = self.config.rank;
        if config.epoch <= self.epoch {
            return;
        }
        let awaited = self.superseded_by_awaited_ring.filter(|_| self.protocol == Protocol::AwaitingRing);
        if awaited.is_some_and(|beyond| config.epoch <= beyond) && config.incarnation_of(me) == Some(self.incarnation) {
            // Formed before the beacon this robot answered (the beacon's sender held it, or a
            // newer one, already): the ring that beacon round forms supersedes it, and the
            // acknowledgement this robot gave says how far its map had come. Going back to work
            // in it would move that map on behind the acknowledgement; the robot learns the
            // configuration and goes on waiting.
            self.take_config(&config);
            return;
        }
        if config.incarnation_of(me) != Some(self.incarnation) {
            // A joiner is not left out by a configuration formed before it was heard of (or
            // meant for its old incarnation): it waits to be taken in.
            if self.joining {
                // Not for this incarnation, but it says how far the configurations have come.
                self.epoch = self.epoch.max(config.epoch);
            } else {
                self.leave_team(config.epoch);
            }
            return;
        }
        self.protocol = Protocol::Running;
        self.superseded_by_awaited_ring = None;
        self.timers.gather = None;
        self.timers.beacon = None;
        self.timers.backoff = None;
        self.timers.token = None;
        self.take_config(&config);
        if config.resume_from == me {
            let seq = config.resume.seq.max(self.last_released.seq).max(self.last_accepted_seq.unwrap_or(0)).saturating_add(1);
            let to = self.downstream();
            // The map this robot sends on is the mission's from now on, whatever it had.
            self.has_map = true;
            let token = Token {
                seq,
                epoch: self.epoch,
                round: config.resume.round,
                from: me,
                to,
                updates: Vec::new(),
                full_map: Some(self.map.cells().to_vec()),
                complete_by: None,
            };
            self.release(token);
        }
        self.enter_entry_section(now);
    }

    /// Takes `config` as this robot's configuration: members, monitor, timeouts, incarnations,
    /// and the flags of the departed and of the joined cleared (5.7.2). Shared by a member that
    /// adopts a configuration and by the monitor that splices joiners in (`join`).
    pub(super) fn take_config(&mut self, config: &RingConfig) {
        // Each left out at the incarnation the old ring had (the ring at set-up: 0), not the
        // newest heard of: a newer one that has announced itself was not a member.
        let left_out: Vec<(Rank, Incarnation)> = self
            .ring
            .iter()
            .filter(|r| !config.ring.contains(r))
            .map(|r| (*r, self.last_config.as_ref().and_then(|c| c.incarnation_of(*r)).unwrap_or_default()))
            .collect();
        for (rank, incarnation) in left_out {
            self.exclude(rank, incarnation, ExclusionCause::LeftOut);
        }
        // A configuration that lists an excluded rank ends the exclusion when:
        // - it lists a newer incarnation than the one excluded here: the monitor took it in after
        //   it announced itself, as its `Join` would have (the `Join` to this robot may have been
        //   lost, or the death notice of the old process may have come after it);
        // - it lists the same incarnation, and only a configuration had left that one out, never
        //   a report of its death. A monitor lists only ranks that answered its beacon round and
        //   that it had not excluded itself, and a robot that adopts a configuration leaving it
        //   out stops for good and answers no beacon; so the listed robot is alive and has never
        //   been out. This is what a fleet split into two sides needs when the sides merge
        //   again: a member that had adopted one side's configuration (leaving out the other
        //   side) would otherwise ignore a member of the other side for good, and when the
        //   merged ring passes the token from one to the other the ring stalls for ever (fault
        //   search seeds 12 333 and 28 557). A reported death stays: the report may be younger
        //   than the answer the monitor heard.
        self.excluded.retain(|rank, exclusion| match config.incarnation_of(*rank) {
            None => true,
            Some(listed) => {
                listed < exclusion.incarnation || (listed == exclusion.incarnation && exclusion.cause == ExclusionCause::ReportedDead)
            }
        });
        self.learn_incarnations(config);
        self.joining = false;
        self.last_config = Some(config.clone());
        self.epoch = config.epoch;
        self.ring = config.ring.clone();
        // Never below the configured values, whatever a peer says.
        self.timing = FastTiming {
            token_timeout_ms: config.timing.token_timeout_ms.max(self.config.timing.token_timeout_ms),
            beacon_timeout_ms: config.timing.beacon_timeout_ms.max(self.config.timing.beacon_timeout_ms),
        };
        let ring = self.ring.clone();
        let joined = config.joined.clone();
        // The departed's flags and the joined's (an old incarnation's target) are cleared, and
        // the next release carries the cleared cells: a departed rank can come back as a new
        // incarnation and flag the same cell again, which a member whose state at its last
        // release was that very flag would not pass on (fault search seed 1 531).
        let cleared_flags = self.map.clear_flags_and_resend(|r| ring.contains(&r) && !joined.contains(&r));
        for (rank, cell) in &config.flags {
            if self.map.state(*cell) == CellState::Frontier {
                self.map.set(*cell, CellState::Flagged(*rank));
            }
        }
        let downstream = self.downstream();
        self.full_map_for = (downstream != self.config.rank && joined.contains(&downstream)).then_some(downstream);
        self.event(FastEvent::RingAdopted {
            epoch: config.epoch.number,
            monitor: config.epoch.monitor,
            monitor_incarnation: config.epoch.monitor_incarnation,
            cleared_flags,
        });
        if self.held_token.as_ref().is_some_and(|t| t.epoch < self.epoch) {
            self.held_token = None;
        }
        // A token of this very configuration (number and monitor) that was held before the
        // beacon round leading here was sent under an earlier configuration of the same number:
        // one a monitor's previous incarnation formed and whose configuration never arrived
        // (lost), the number then reused by its restarted incarnation, which never heard of it.
        // Acting on it would run a second token beside the one this configuration resumes.
        if self.held_token_predates_round {
            if let Some(token) = self.held_token.take_if(|t| t.epoch == self.epoch) {
                self.event(FastEvent::TokenDropped {
                    seq: token.seq,
                    reason: format!("held since before the beacon round that formed configuration {}", self.epoch.number),
                });
            }
        }
        self.held_token_predates_round = false;
    }

    /// Left out of configuration `epoch`: stop for good.
    fn leave_team(&mut self, epoch: Epoch) {
        self.protocol = Protocol::Excluded;
        self.timers = super::Timers::default();
        self.held_token = None;
        self.event(FastEvent::Excluded { epoch: epoch.number, monitor: epoch.monitor });
    }

    /// Algorithm 5.5, lines 5-7: the ring was not set up in time; wait rank x τ2 / 2, then beacon.
    pub(super) fn back_off(&mut self, now: Millis) {
        if self.protocol != Protocol::AwaitingRing {
            return;
        }
        self.protocol = Protocol::BackingOff;
        let wait = u64::from(self.config.rank.0) * self.timing.beacon_timeout_ms / 2;
        if wait == 0 {
            self.issue_beacon(now);
        } else {
            self.timers.backoff = Some(now.plus(wait));
        }
    }

    fn own_acknowledgement(&self, beacon: BeaconId) -> Acknowledgement {
        Acknowledgement {
            beacon,
            rank: self.config.rank,
            last_released: self.last_released,
            target: self.target,
            epoch: self.epoch,
            incarnation: self.incarnation,
            needs_map: !self.has_map,
        }
    }
}
