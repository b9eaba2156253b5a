//! The two timeouts of FAST (thesis 5.9.2, eqs. 5.4 and 5.5), computed from the fleet they run in.
//!
//! τ1 = ⌈t1 + t2⌉, where t1 is the time for the token to come back to a robot after it released
//! it and t2 the time of one move; τ2 = ⌈t3 + t4⌉, where t3 is a message round trip and t4 the
//! time to set up a new ring. The thesis measured t1 = 3.27 s, t2 = 6 s, t3 = 65.84 ms and
//! t4 = 200 ms on Firebird V robots and set the timeouts from those figures once.
//!
//! Here the components come from the fleet itself ([`TimingBasis`]): the team size, the step
//! time, the token hold time and the time of one message between two nodes (the live host
//! measures it during its ready handshake; the simulated host uses its configured latency), so a
//! slow body (the thesis's 6 s moves, an e-puck) gets a long τ1 through t2, and a fast simulated
//! fleet gets milliseconds. Two additions, both in docs/algorithms.md:
//! - a *scheduling allowance* added to both timeouts, the longest a node of this host may be
//!   descheduled without being taken for dead (the thesis's robots ran one program each on their
//!   own CPU; a fleet of processes on a 2-core machine does not);
//! - optional floors, for a user who wants the old fixed timeouts.
//!
//! A death the host's failure detector reports is handled at once and does not wait for either
//! timeout (`FastRobot::handle_peer_down`); τ1 and τ2 bound the recovery from a robot that
//! stops answering without dying (frozen, cut off).

use serde::{Deserialize, Serialize};

/// τ1 and τ2 in milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FastTiming {
    /// τ1: token timer.
    pub token_timeout_ms: u64,
    /// τ2: beacon timer, and how long a beacon sender gathers acknowledgements.
    pub beacon_timeout_ms: u64,
}

/// What τ1 and τ2 are computed from (milliseconds throughout).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimingBasis {
    /// Robots in the team.
    pub team_size: u16,
    /// One move of a body.
    pub move_ms: f64,
    /// How long a robot holds the token in its critical section.
    pub hold_ms: f64,
    /// The scheduling allowance added to both timeouts (see the module doc).
    pub slack_ms: f64,
    /// t1..t4 given outright, each replacing its estimate.
    pub given: Components,
    /// Floors under τ1 and τ2 (0: none).
    pub floors: FastTiming,
}

/// Eqs. 5.4-5.5's four components; `None` where not given.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Components {
    /// t1: the token's way round the ring.
    pub t1_ms: Option<f64>,
    /// t2: one move.
    pub t2_ms: Option<f64>,
    /// t3: a message round trip.
    pub t3_ms: Option<f64>,
    /// t4: setting up a new ring.
    pub t4_ms: Option<f64>,
}

impl TimingBasis {
    /// The four components for a fleet whose messages take `hop_ms` from one node to another:
    /// - t1: a lap of N critical sections and N hops;
    /// - t2: one move;
    /// - t3: two hops;
    /// - t4: the monitor sends the configuration to the N-1 other members one after another,
    ///   then the resuming robot's token takes one more hop: N + 1 hops, one more for the
    ///   results a beacon sender forwards to a living monitor.
    pub fn components(&self, hop_ms: f64) -> [f64; 4] {
        let hop = if hop_ms.is_finite() { hop_ms.max(0.0) } else { 0.0 };
        let n = f64::from(self.team_size.max(1));
        [
            self.given.t1_ms.unwrap_or(n * (self.hold_ms + hop)),
            self.given.t2_ms.unwrap_or(self.move_ms),
            self.given.t3_ms.unwrap_or(2.0 * hop),
            self.given.t4_ms.unwrap_or((n + 2.0) * hop),
        ]
    }

    /// τ1 and τ2 for that fleet: eqs. 5.4 and 5.5 plus the scheduling allowance, each raised to
    /// its floor.
    pub fn timing(&self, hop_ms: f64) -> FastTiming {
        let [t1, t2, t3, t4] = self.components(hop_ms);
        let slack = if self.slack_ms.is_finite() { self.slack_ms.max(0.0) } else { 0.0 };
        FastTiming {
            token_timeout_ms: ceil_ms(t1 + t2 + slack).max(self.floors.token_timeout_ms).max(1),
            beacon_timeout_ms: ceil_ms(t3 + t4 + slack).max(self.floors.beacon_timeout_ms).max(1),
        }
    }
}

fn ceil_ms(ms: f64) -> u64 {
    if ms.is_finite() && ms > 0.0 {
        ms.ceil() as u64
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn thesis_basis() -> TimingBasis {
        TimingBasis {
            team_size: 4,
            move_ms: 0.0,
            hold_ms: 0.0,
            slack_ms: 0.0,
            given: Components { t1_ms: Some(3270.0), t2_ms: Some(6000.0), t3_ms: Some(65.84), t4_ms: Some(200.0) },
            floors: FastTiming { token_timeout_ms: 0, beacon_timeout_ms: 0 },
        }
    }

    #[test]
    fn thesis_measurements_give_thesis_timeouts() {
        let t = thesis_basis().timing(123.0);
        assert_eq!(t, FastTiming { token_timeout_ms: 9270, beacon_timeout_ms: 266 });
    }

    #[test]
    fn estimates_follow_the_fleet() {
        let basis = TimingBasis { given: Components::default(), move_ms: 5.0, hold_ms: 1.0, ..thesis_basis() };
        // t1 = 4 x (1 + 0.5), t2 = 5, t3 = 1, t4 = 6 x 0.5.
        assert_eq!(basis.components(0.5), [6.0, 5.0, 1.0, 3.0]);
        assert_eq!(basis.timing(0.5), FastTiming { token_timeout_ms: 11, beacon_timeout_ms: 4 });
        // A slow body lengthens τ1 and leaves τ2 alone; a slow network lengthens both.
        let slow_body = TimingBasis { move_ms: 6000.0, ..basis };
        assert_eq!(slow_body.timing(0.5), FastTiming { token_timeout_ms: 6006, beacon_timeout_ms: 4 });
        let slow_link = basis.timing(30.0);
        assert_eq!(slow_link, FastTiming { token_timeout_ms: 4 * 31 + 5, beacon_timeout_ms: 60 + 180 });
    }

    #[test]
    fn slack_and_floors_are_added_and_applied() {
        let basis = TimingBasis { given: Components::default(), move_ms: 5.0, hold_ms: 0.0, slack_ms: 100.0, ..thesis_basis() };
        assert_eq!(basis.timing(1.0), FastTiming { token_timeout_ms: 109, beacon_timeout_ms: 108 });
        let floored = TimingBasis { floors: FastTiming { token_timeout_ms: 1500, beacon_timeout_ms: 400 }, ..basis };
        assert_eq!(floored.timing(1.0), FastTiming { token_timeout_ms: 1500, beacon_timeout_ms: 400 });
        // Nonsense in, a usable timer out: never 0, never a panic.
        let broken = TimingBasis { move_ms: f64::NAN, slack_ms: -5.0, ..basis };
        assert_eq!(broken.timing(f64::INFINITY), FastTiming { token_timeout_ms: 1, beacon_timeout_ms: 1 });
    }
}
