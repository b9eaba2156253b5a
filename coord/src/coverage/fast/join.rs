//! Robots that join a running FAST fleet: a restarted robot (a new incarnation of its rank) or
//! an added one (a new rank). An addition to the thesis, which says FAST lets robots be added
//! and removed (1.5 (d)) but gives a protocol only for failures (5.7); docs/algorithms.md
//! (FAST, joining robots) states the rule and why.
//!
//! The rule, in the order it happens:
//! 1. A robot started after the network set-up is a *joiner* of incarnation `n`
//!    ([`super::FastConfig::join`]), higher than every earlier start of its rank. It senses its
//!    cell, broadcasts [`FastMessage::Join`] to the team and waits, its token timer τ1 armed. It
//!    takes no token, sends no beacon results and never forms the initial token.
//! 2. Every member records the newest incarnation it heard of per rank. A `Join` of a newer
//!    incarnation ends the exclusion of that rank (exclusion was of the old incarnation) and
//!    makes the rank a *pending joiner*; a `Join` of an older incarnation, and a beacon or an
//!    acknowledgement of one, is ignored. A ring member whose newer incarnation announced itself
//!    is gone: the token sent to it is lost, so the robot before it beacons at once, as for a
//!    peer reported down.
//! 3. The monitor splices the pending joiners in at its next critical section (its token pass):
//!    it forms configuration `epoch + 1` of the ring and the joiners, with itself as monitor,
//!    sends it to every member, and releases the token it holds in the new configuration. The
//!    token goes on, so the exclusive-or chain of eq. 5.2 is unbroken and nothing is re-sent but
//!    the whole map, once, to each joiner (step 5).
//! 4. If the token never comes (the monitor died, the token was lost), the joiner's τ1 expires
//!    and it beacons like any member (Algorithm 5.4); it also answers others' beacons. Its
//!    acknowledgement says it has no map, so the re-formation takes it in but never resumes from
//!    it and never takes it for the monitor: a restarted rank 0 does not take the monitor role
//!    back from a live monitor, and if the monitor is dead the beacon sender becomes the monitor
//!    as in 5.7.2. A joiner that hears nobody forms a ring of itself and covers from what it
//!    senses.
//! 5. A configuration lists every member's incarnation and the members without a map
//!    (`joined`). A joiner becomes a member only by a configuration that lists it at its own
//!    incarnation (one in flight to its old incarnation does not count, and does not stop it);
//!    members answer a `Join` with the configuration they hold, so the joiner's own
//!    configuration number never falls behind the fleet's.
//!    The flags of a joined rank are cleared, as a failed robot's are (5.7.2: its old
//!    incarnation's target is not known to be visited), and the member before it in the ring
//!    sends it the whole map with the first token it passes on; a member still without a map
//!    drops a token that carries none, and the re-formation that follows names it again.

use super::{FastEvent, FastMessage, FastRobot, Incarnation, RingConfig, TokenStamp};
use crate::coverage::Rank;
use crate::time::Millis;

impl FastRobot {
    /// The newest incarnation of `rank` this robot has heard of (0 if none).
    pub(super) fn known_incarnation(&self, rank: Rank) -> Incarnation {
        self.incarnations.get(&rank).copied().unwrap_or_default()
    }

    /// Whether `from`'s message comes from an incarnation older than the newest heard of.
    pub(super) fn is_stale_incarnation(&self, from: Rank, incarnation: Incarnation) -> bool {
        self.incarnations.get(&from).is_some_and(|known| incarnation < *known)
    }

    /// Step 1: tell the team this incarnation is here; τ1 bounds the wait for admission.
    pub(super) fn announce_join(&mut self, now: Millis) {
        let me = self.config.rank;
        let incarnation = self.incarnation;
        if self.timers.token.is_none() {
            self.event(FastEvent::JoinAnnounced { incarnation });
            let team: Vec<Rank> = self.config.team.iter().copied().filter(|r| *r != me && !self.excluded.contains_key(r)).collect();
            for rank in team {
                self.send(rank, FastMessage::Join { incarnation });
            }
        }
        self.timers.token = Some(now.plus(self.timing.token_timeout_ms));
    }

    /// Step 2: a robot announced incarnation `incarnation` of rank `from`.
    pub(super) fn receive_join(&mut self, now: Millis, from: Rank, incarnation: Incarnation) {
        if from == self.config.rank || self.is_stale_incarnation(from, incarnation) {
            return;
        }
        let known = self.incarnations.get(&from).copied();
        let member_as_announced = self.ring.contains(&from) && known == Some(incarnation) && !self.joiners.contains_key(&from);
        if member_as_announced {
            // Already a member at that incarnation, and it has not heard: the monitor repeats
            // the configuration that took it in.
            if self.epoch.monitor == self.config.rank {
                if let Some(config) = self.last_config.clone().filter(|c| c.incarnation_of(from) == Some(incarnation)) {
                    self.send(from, FastMessage::RingConfig(config));
                }
            }
            return;
        }
        self.incarnations.insert(from, incarnation);
        self.excluded.remove(&from);
        if !self.config.team.contains(&from) {
            self.config.team.push(from);
            self.config.team.sort();
        }
        self.joiners.insert(from, incarnation);
        // The joiner learns how far the configurations have come, so a ring it may have to
        // form never reuses a configuration number.
        if let Some(config) = self.last_config.clone() {
            self.send(from, FastMessage::RingConfig(config));
        }
        // The ring's old incarnation of `from` is gone: a token passed to it is lost.
        let token_went_to_it = self.ring.contains(&from) && self.downstream() == from;
        if !self.joining && token_went_to_it && self.timers.token.is_some_and(|deadline| deadline > now) {
            self.timers.token = Some(now);
            self.handle_timeout(now);
        }
    }

    /// Step 3: the monitor, in its critical section, forms the next configuration with the
    /// pending joiners and adopts it; the caller then releases the token it holds in it.
    pub(super) fn splice_joiners(&mut self, stamp: TokenStamp) {
        let me = self.config.rank;
        let admitted: Vec<(Rank, Incarnation)> = std::mem::take(&mut self.joiners).into_iter().collect();
        let mut ring = self.ring.clone();
        ring.extend(admitted.iter().map(|(rank, _)| *rank));
        ring.sort();
        ring.dedup();
        let joined: Vec<Rank> = admitted.iter().map(|(rank, _)| *rank).collect();
        let config = RingConfig {
            epoch: super::Epoch { number: self.epoch.number.saturating_add(1), monitor: me, monitor_incarnation: self.incarnation },
            ring: ring.clone(),
            resume_from: me,
            resume: stamp,
            flags: Vec::new(),
            timing: self.timing,
            incarnations: ring.iter().map(|r| (*r, self.known_incarnation(*r))).collect(),
            joined,
        };
        self.event(FastEvent::RingFormed { epoch: config.epoch.number, ring: ring.clone(), removed: Vec::new(), resume_from: me });
        self.event(FastEvent::RobotsAdmitted { epoch: config.epoch.number, admitted });
        for rank in ring.iter().copied().filter(|r| *r != me) {
            self.send(rank, FastMessage::RingConfig(config.clone()));
        }
        self.take_config(&config);
    }

    /// The incarnations `config` names, learned by every member that adopts it; joiners it
    /// admits are no longer pending.
    pub(super) fn learn_incarnations(&mut self, config: &RingConfig) {
        for (rank, incarnation) in &config.incarnations {
            let known = self.incarnations.entry(*rank).or_default();
            *known = (*known).max(*incarnation);
            if self.joiners.get(rank).is_some_and(|pending| pending <= incarnation) {
                self.joiners.remove(rank);
            }
            if !self.config.team.contains(rank) {
                self.config.team.push(*rank);
                self.config.team.sort();
            }
        }
    }
}
