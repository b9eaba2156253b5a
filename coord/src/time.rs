//! Time as a value handed to nodes, never read from a clock.
//!
//! Hosts decide what a millisecond is: the process host passes wall-clock milliseconds since the
//! node started, the simulated host passes virtual milliseconds since the simulation began.

use serde::{Deserialize, Serialize};

/// A point in (wall or virtual) time, in milliseconds since the host's epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
pub struct Millis(pub u64);

impl Millis {
    /// `self + ms`, saturating.
    pub fn plus(self, ms: u64) -> Millis {
        Millis(self.0.saturating_add(ms))
    }

    /// Milliseconds from `earlier` to `self`, zero if `earlier` is later.
    pub fn since(self, earlier: Millis) -> u64 {
        self.0.saturating_sub(earlier.0)
    }
}
