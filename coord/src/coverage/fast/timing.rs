//! The two timeouts of FAST (thesis 5.9.2, eqs. 5.4 and 5.5).
//!
//! τ1 = ⌈t1 + t2⌉, where t1 is the time for the token to come back to a robot after it released
//! it and t2 the time of one move; τ2 = ⌈t3 + t4⌉, where t3 is a message round trip and t4 the
//! time to set up a new ring. The thesis measured t1 = 3.27 s, t2 = 6 s, t3 = 65.84 ms and
//! t4 = 200 ms on Firebird V robots. Hosts here pass their own measurements or configured values,
//! and a floor, so a loaded machine does not mistake a slow peer for a dead one.

use serde::{Deserialize, Serialize};

/// τ1 and τ2 in milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FastTiming {
    /// τ1: token timer.
    pub token_timeout_ms: u64,
    /// τ2: beacon timer, and how long a beacon sender gathers acknowledgements.
    pub beacon_timeout_ms: u64,
}

impl FastTiming {
    /// Eqs. 5.4 and 5.5 from the measured components (all in milliseconds), each raised to at
    /// least its floor.
    pub fn from_measurements(t1: f64, t2: f64, t3: f64, t4: f64, floors: FastTiming) -> FastTiming {
        let ceil = |ms: f64| if ms.is_finite() && ms > 0.0 { ms.ceil() as u64 } else { 0 };
        FastTiming {
            token_timeout_ms: ceil(t1 + t2).max(floors.token_timeout_ms),
            beacon_timeout_ms: ceil(t3 + t4).max(floors.beacon_timeout_ms),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_measurements_give_thesis_timeouts() {
        let none = FastTiming { token_timeout_ms: 0, beacon_timeout_ms: 0 };
        let t = FastTiming::from_measurements(3270.0, 6000.0, 65.84, 200.0, none);
        assert_eq!(t.token_timeout_ms, 9270);
        assert_eq!(t.beacon_timeout_ms, 266);
        let floored = FastTiming::from_measurements(1.0, 1.0, 1.0, 1.0, FastTiming { token_timeout_ms: 1500, beacon_timeout_ms: 400 });
        assert_eq!(floored, FastTiming { token_timeout_ms: 1500, beacon_timeout_ms: 400 });
    }
}
