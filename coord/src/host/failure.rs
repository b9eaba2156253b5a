//! The failure detector of both missions and both environments.
//!
//! Two sources declare a peer dead:
//! - the transport's own signal, where there is one ([`FailureDetector::transport_closed`]): a
//!   TCP connection the kernel closed because the process died, an iceoryx2 node found dead.
//!   It comes within milliseconds of a crash;
//! - silence: every watched peer is expected to be heard (any message counts, and the host sends
//!   a heartbeat to each watched peer every `heartbeat_ms`); one silent for `timeout_ms` is
//!   declared dead. This catches what no transport reports: a frozen process, a cut link.
//!
//! A declaration is final for that incarnation: later messages from it do not revive it
//! ([`FailureDetector::heard`] ignores them), so a process that was only stalled cannot come back
//! into a ring that has been re-formed without it; the algorithms reject its messages by epoch.
//! Time is the host's [`Millis`]: wall-clock in a process, virtual on the simulated host.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use super::node::NodeId;
use crate::time::Millis;

/// Who is alive, as far as one node can tell.
#[derive(Debug, Clone)]
pub struct FailureDetector {
    heartbeat_ms: u64,
    timeout_ms: u64,
    last_heard: BTreeMap<NodeId, Millis>,
    declared: BTreeSet<NodeId>,
    down: VecDeque<NodeId>,
    next_beat: Millis,
}

impl FailureDetector {
    /// Watches `peers` from `now` on: heartbeats every `heartbeat_ms` (at least 1), silence
    /// longer than `timeout_ms` is death.
    pub fn new(heartbeat_ms: u64, timeout_ms: u64, peers: impl IntoIterator<Item = NodeId>, now: Millis) -> Self {
        let heartbeat_ms = heartbeat_ms.max(1);
        FailureDetector {
            heartbeat_ms,
            timeout_ms,
            last_heard: peers.into_iter().map(|peer| (peer, now)).collect(),
            declared: BTreeSet::new(),
            down: VecDeque::new(),
            next_beat: now,
        }
    }

    /// A message from `peer` arrived at `now`.
    pub fn heard(&mut self, peer: NodeId, now: Millis) {
        if let Some(at) = self.last_heard.get_mut(&peer) {
            *at = (*at).max(now);
        }
    }

    /// The transport reports `peer` gone (its connection closed, its node dead).
    pub fn transport_closed(&mut self, peer: NodeId) {
        self.declare(peer);
    }

    /// Whether `peer` has been declared dead.
    pub fn is_declared(&self, peer: NodeId) -> bool {
        self.declared.contains(&peer)
    }

    /// The peers still watched (whom to send heartbeats to).
    pub fn watched(&self) -> impl Iterator<Item = NodeId> + '_ {
        self.last_heard.keys().copied()
    }

    /// The next instant [`FailureDetector::handle_timeout`] has something to do.
    pub fn poll_timeout(&self) -> Option<Millis> {
        let expiry = self.last_heard.values().map(|at| at.plus(self.timeout_ms).plus(1)).min();
        Some(expiry.map_or(self.next_beat, |e| e.min(self.next_beat)))
    }

    /// Declares the peers silent for longer than the timeout at `now`; returns whether a heartbeat
    /// round is due (the host then sends one to every [`FailureDetector::watched`] peer).
    pub fn handle_timeout(&mut self, now: Millis) -> bool {
        let silent: Vec<NodeId> =
            self.last_heard.iter().filter(|(_, at)| now.since(**at) > self.timeout_ms).map(|(peer, _)| *peer).collect();
        for peer in silent {
            self.declare(peer);
        }
        if now >= self.next_beat {
            self.next_beat = now.plus(self.heartbeat_ms);
            true
        } else {
            false
        }
    }

    /// The next peer declared dead since the last call.
    pub fn poll_down(&mut self) -> Option<NodeId> {
        self.down.pop_front()
    }

    fn declare(&mut self, peer: NodeId) {
        if self.last_heard.remove(&peer).is_some() && self.declared.insert(peer) {
            self.down.push_back(peer);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coverage::Rank;

    fn robots(n: u16) -> impl Iterator<Item = NodeId> {
        (0..n).map(|r| NodeId::Robot(Rank(r)))
    }

    #[test]
    fn silence_past_the_timeout_declares_a_peer_once() {
        let mut detector = FailureDetector::new(100, 300, robots(3), Millis(0));
        assert!(detector.handle_timeout(Millis(0)), "the first heartbeat round is due at once");
        detector.heard(NodeId::Robot(Rank(0)), Millis(250));
        detector.heard(NodeId::Robot(Rank(1)), Millis(250));
        assert!(!detector.handle_timeout(Millis(50)));
        detector.handle_timeout(Millis(301));
        assert_eq!(detector.poll_down(), Some(NodeId::Robot(Rank(2))));
        assert_eq!(detector.poll_down(), None);
        detector.heard(NodeId::Robot(Rank(2)), Millis(400));
        detector.handle_timeout(Millis(600));
        // Robot 2's late message does not revive it; 0 and 1 have now been silent too long.
        assert_eq!(detector.poll_down(), Some(NodeId::Robot(Rank(0))));
        assert_eq!(detector.poll_down(), Some(NodeId::Robot(Rank(1))));
        assert_eq!(detector.poll_down(), None);
        assert!(detector.is_declared(NodeId::Robot(Rank(2))), "a declared peer stays declared");
        assert_eq!(detector.watched().count(), 0);
    }

    #[test]
    fn a_transport_signal_declares_at_once_and_ends_the_watch() {
        let mut detector = FailureDetector::new(100, 3000, robots(2), Millis(0));
        detector.transport_closed(NodeId::Robot(Rank(1)));
        detector.transport_closed(NodeId::Robot(Rank(1)));
        assert_eq!(detector.poll_down(), Some(NodeId::Robot(Rank(1))));
        assert_eq!(detector.poll_down(), None);
        assert_eq!(detector.watched().collect::<Vec<_>>(), vec![NodeId::Robot(Rank(0))]);
        assert_eq!(detector.poll_timeout(), Some(Millis(0)));
    }
}
