//! [`PauseClock`]: the one rule of a paused run, that time stops for the mission while the
//! operator holds it.
//!
//! A pause of a live fleet (`orchestrator pause`) must not look like a failure to the
//! algorithms: FAST (thesis 5.4, 5.9.1) reads a token that does not come within τ1 as a lost
//! token, and a beacon that goes unanswered within τ2 as a dead robot. Stopping the processes
//! (SIGSTOP) does not stop their clocks, so every deadline that fell due during the pause would
//! fire on resume. Instead each host takes the paused time out of the time it hands its node:
//! the node's clock reads the same at resume as it did at pause, so each deadline it set lies as
//! far ahead of it after the pause as before. The driver ([`super::Driver::pause`]) and the
//! world-server's step clock both count through this type, so the rule is written once.
//!
//! This is not a simulated-host feature: the simulated host has no operator and nothing to pause.

use crate::time::Millis;

/// Host time with the paused stretches taken out ("mission time").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PauseClock {
    /// The host instant the pause in progress began.
    paused_at: Option<Millis>,
    /// Milliseconds of the pauses that have ended.
    paused_ms: u64,
}

impl PauseClock {
    /// Pauses at host time `now`; `false` (and nothing changes) if already paused.
    pub fn pause(&mut self, now: Millis) -> bool {
        if self.paused_at.is_some() {
            return false;
        }
        self.paused_at = Some(now);
        true
    }

    /// Ends the pause at host time `now`; its length, or `None` if not paused.
    pub fn resume(&mut self, now: Millis) -> Option<u64> {
        let at = self.paused_at.take()?;
        let length = now.0.saturating_sub(at.0);
        self.paused_ms += length;
        Some(length)
    }

    /// Whether a pause is in progress.
    pub fn is_paused(&self) -> bool {
        self.paused_at.is_some()
    }

    /// The time of the ended pauses, in milliseconds.
    pub fn paused_ms(&self) -> u64 {
        self.paused_ms
    }

    /// The mission time at host time `now`: `now` less the ended pauses; while paused, the
    /// mission time at which the pause began (the clock stands still).
    pub fn mission(&self, now: Millis) -> Millis {
        let now = self.paused_at.map_or(now, |at| Millis(at.0.min(now.0)));
        Millis(now.0.saturating_sub(self.paused_ms))
    }

    /// The host time at which mission time reaches `at` (if no further pause comes).
    pub fn host(&self, at: Millis) -> Millis {
        at.plus(self.paused_ms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_stands_still_while_paused_and_deadlines_move_by_the_pause() {
        let mut clock = PauseClock::default();
        assert_eq!(clock.mission(Millis(100)), Millis(100));
        assert!(clock.pause(Millis(100)));
        assert!(!clock.pause(Millis(150)), "a second pause is no pause");
        assert_eq!(clock.mission(Millis(400)), Millis(100));
        assert_eq!(clock.resume(Millis(500)), Some(400));
        assert_eq!(clock.resume(Millis(600)), None);
        assert_eq!(clock.mission(Millis(520)), Millis(120));
        // A deadline set at mission time 150 falls due 400 ms later on the host's clock.
        assert_eq!(clock.host(Millis(150)), Millis(550));
        assert_eq!(clock.paused_ms(), 400);
    }
}
