//! The world's step clock: how the asynchronous algorithms' iterations are counted.
//!
//! FAST numbers its iterations by its token rounds. Every other coverage algorithm tags its
//! moves with [`crate::coverage::node::WORLD_COUNTS_ROUND`], and the world counts them by this
//! clock instead: a step that starts `t` ms into the mission belongs to iteration
//! `t / move_ms + 1`. Steps take `move_ms` and a body's steps never overlap, so each robot moves
//! at most once per iteration, the definition the thesis's comparisons need (4.9, 5.9). The
//! world-server, the orchestrator (which fires the fault schedule when an iteration begins) and
//! the simulated host all read this one clock.

use crate::coverage::node::WORLD_COUNTS_ROUND;
use crate::time::Millis;

/// The step clock of a mission whose steps take `move_ms`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepClock {
    move_ms: u64,
}

impl StepClock {
    /// A clock for steps of `move_ms` (0 counts as 1 ms, so the clock always advances).
    pub fn new(move_ms: u64) -> StepClock {
        StepClock { move_ms: move_ms.max(1) }
    }

    /// The iteration in progress `t` ms into the mission.
    pub fn round_at(&self, t: Millis) -> u64 {
        t.0 / self.move_ms + 1
    }

    /// When iteration `round + 1` begins.
    pub fn start_of_round_after(&self, round: u64) -> Millis {
        Millis(round.saturating_mul(self.move_ms))
    }

    /// The iteration a move starting at `t` is counted in: its own tag, or the clock's for a
    /// move tagged [`WORLD_COUNTS_ROUND`].
    pub fn stamp(&self, tagged: u64, t: Millis) -> u64 {
        if tagged == WORLD_COUNTS_ROUND {
            self.round_at(t)
        } else {
            tagged
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iterations_begin_every_step() {
        let clock = StepClock::new(5);
        assert_eq!(clock.round_at(Millis(0)), 1);
        assert_eq!(clock.round_at(Millis(4)), 1);
        assert_eq!(clock.round_at(Millis(5)), 2);
        assert_eq!(clock.start_of_round_after(1), Millis(5));
        assert_eq!(clock.stamp(WORLD_COUNTS_ROUND, Millis(12)), 3);
        assert_eq!(clock.stamp(7, Millis(12)), 7);
        assert_eq!(StepClock::new(0).round_at(Millis(3)), 4);
    }
}
