//! Network faults: what happens to a message sent inside a fault window, decided once and
//! IO-free, so the simulated host (and any later environment that can model it) applies the same
//! rule.
//!
//! The thesis assumes reliable delivery within τ2 (5.4, 5.9.2); these windows deliberately break
//! that assumption to search for what FAST does when it fails: extra delay, duplication (a second
//! copy), reordering (a random extra delay per copy, so later messages overtake earlier ones),
//! loss and cuts (every message between two named robots dropped, both ways). Random choices come
//! from one seeded `ChaCha8Rng`, drawn only for windows that need them, so a run without network
//! faults draws nothing and replays bit for bit. Live hosts refuse network faults for now: a real
//! transport's delivery cannot be bent from the orchestrator.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::node::NodeId;
use crate::coverage::Rank;
use crate::time::Millis;

/// One window of network faults, `[from_ms, until_ms)` of world time, applied to messages *sent*
/// inside it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkWindow {
    /// Start of the window (world milliseconds).
    pub from_ms: u64,
    /// End of the window (exclusive).
    pub until_ms: u64,
    /// Extra one-way delay of every message.
    #[serde(default)]
    pub delay_ms: u64,
    /// Probability that a message is delivered twice.
    #[serde(default)]
    pub duplicate: f64,
    /// Each copy gets a uniform extra delay in `[0, reorder_ms]`, so messages overtake each other.
    #[serde(default)]
    pub reorder_ms: u64,
    /// Probability that a message is lost.
    #[serde(default)]
    pub loss: f64,
    /// Pairs of robots that cannot reach each other (both directions).
    #[serde(default)]
    pub cut: Vec<[u16; 2]>,
}

/// `[faults.network]`: the windows and the seed of their random choices.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkFaults {
    /// Seeds duplication, reordering and loss (default: the run's seed).
    pub seed: Option<u64>,
    /// The windows.
    #[serde(default, rename = "window")]
    pub windows: Vec<NetworkWindow>,
}

/// A window that cannot be applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NetworkFaultError {
    /// `until_ms` is not after `from_ms`.
    #[error("[[faults.network.window]] {index}: until_ms {until_ms} is not after from_ms {from_ms}")]
    EmptyWindow {
        /// The window's position (0-based).
        index: usize,
        /// Its start.
        from_ms: u64,
        /// Its end.
        until_ms: u64,
    },
    /// A probability outside [0, 1].
    #[error("[[faults.network.window]] {index}: {key} = {value} is not a probability in [0, 1]")]
    Probability {
        /// The window's position.
        index: usize,
        /// `duplicate` or `loss`.
        key: &'static str,
        /// The value.
        value: f64,
    },
    /// A cut names a rank outside the team.
    #[error("[[faults.network.window]] {index}: cut names rank {rank}, but the team has ranks 0..{last}")]
    Rank {
        /// The window's position.
        index: usize,
        /// The rank.
        rank: u16,
        /// The team's last rank.
        last: u16,
    },
}

impl NetworkFaults {
    /// Whether there is no window.
    pub fn is_empty(&self) -> bool {
        self.windows.is_empty()
    }

    /// Checks every window against a team of `team` robots.
    pub fn validate(&self, team: u16) -> Result<(), NetworkFaultError> {
        for (index, w) in self.windows.iter().enumerate() {
            if w.until_ms <= w.from_ms {
                return Err(NetworkFaultError::EmptyWindow { index, from_ms: w.from_ms, until_ms: w.until_ms });
            }
            for (key, value) in [("duplicate", w.duplicate), ("loss", w.loss)] {
                if !(0.0..=1.0).contains(&value) {
                    return Err(NetworkFaultError::Probability { index, key, value });
                }
            }
            if let Some(rank) = w.cut.iter().flatten().copied().find(|r| *r >= team) {
                return Err(NetworkFaultError::Rank { index, rank, last: team.saturating_sub(1) });
            }
        }
        Ok(())
    }
}

/// What the windows did, per window, for metrics.json's `faults`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct WindowEffect {
    /// Messages sent inside the window.
    pub messages: u64,
    /// Of those, delayed by `delay_ms`.
    pub delayed: u64,
    /// Given a second copy.
    pub duplicated: u64,
    /// Given a random extra delay.
    pub reordered: u64,
    /// Lost.
    pub lost: u64,
    /// Dropped by a cut.
    pub cut: u64,
}

/// The windows during a run: the rule applied to every message sent, and its tally.
#[derive(Debug, Clone)]
pub struct NetworkModel {
    windows: Vec<NetworkWindow>,
    rng: ChaCha8Rng,
    effects: Vec<WindowEffect>,
}

impl NetworkModel {
    /// The model of `faults`, seeded by its own seed or else `run_seed`.
    pub fn new(faults: &NetworkFaults, run_seed: u64) -> NetworkModel {
        NetworkModel {
            windows: faults.windows.clone(),
            rng: ChaCha8Rng::seed_from_u64(faults.seed.unwrap_or(run_seed)),
            effects: vec![WindowEffect::default(); faults.windows.len()],
        }
    }

    /// The windows and what each did so far.
    pub fn effects(&self) -> impl Iterator<Item = (&NetworkWindow, &WindowEffect)> {
        self.windows.iter().zip(&self.effects)
    }

    /// A message sent at `now` from `from` to `to`: the extra delay of each copy to deliver
    /// (empty: it is lost). Outside every window, one copy with no extra delay. Windows apply in
    /// order; a cut or a loss in any of them drops the message.
    pub fn deliveries(&mut self, now: Millis, from: NodeId, to: NodeId) -> Vec<u64> {
        let mut copies = vec![0u64];
        for (window, effect) in self.windows.iter().zip(self.effects.iter_mut()) {
            if !(window.from_ms..window.until_ms).contains(&now.0) || copies.is_empty() {
                continue;
            }
            effect.messages += 1;
            if let (NodeId::Robot(a), NodeId::Robot(b)) = (from, to) {
                if window.cut.iter().any(|[x, y]| (Rank(*x), Rank(*y)) == (a, b) || (Rank(*x), Rank(*y)) == (b, a)) {
                    effect.cut += 1;
                    copies.clear();
                    continue;
                }
            }
            if window.loss > 0.0 && self.rng.random_bool(window.loss) {
                effect.lost += 1;
                copies.clear();
                continue;
            }
            if window.delay_ms > 0 {
                effect.delayed += 1;
                for copy in &mut copies {
                    *copy += window.delay_ms;
                }
            }
            if window.duplicate > 0.0 && self.rng.random_bool(window.duplicate) {
                effect.duplicated += 1;
                let first = copies[0];
                copies.push(first);
            }
            if window.reorder_ms > 0 {
                effect.reordered += 1;
                for copy in &mut copies {
                    *copy += self.rng.random_range(0..=window.reorder_ms);
                }
            }
        }
        copies
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window() -> NetworkWindow {
        NetworkWindow { from_ms: 10, until_ms: 20, ..NetworkWindow::default() }
    }

    #[test]
    fn outside_every_window_a_message_goes_once_undelayed() {
        let faults = NetworkFaults { seed: Some(1), windows: vec![NetworkWindow { delay_ms: 5, loss: 1.0, ..window() }] };
        let mut model = NetworkModel::new(&faults, 0);
        assert_eq!(model.deliveries(Millis(9), NodeId::Robot(Rank(0)), NodeId::Robot(Rank(1))), vec![0]);
        assert_eq!(model.deliveries(Millis(20), NodeId::Robot(Rank(0)), NodeId::Robot(Rank(1))), vec![0]);
        assert!(model.deliveries(Millis(10), NodeId::Robot(Rank(0)), NodeId::Robot(Rank(1))).is_empty());
    }

    #[test]
    fn cuts_drop_both_directions_between_the_named_robots_only() {
        let faults = NetworkFaults { seed: None, windows: vec![NetworkWindow { cut: vec![[0, 2]], ..window() }] };
        let mut model = NetworkModel::new(&faults, 3);
        assert!(model.deliveries(Millis(15), NodeId::Robot(Rank(2)), NodeId::Robot(Rank(0))).is_empty());
        assert!(model.deliveries(Millis(15), NodeId::Robot(Rank(0)), NodeId::Robot(Rank(2))).is_empty());
        assert_eq!(model.deliveries(Millis(15), NodeId::Robot(Rank(0)), NodeId::Robot(Rank(1))), vec![0]);
        assert_eq!(model.effects().next().unwrap().1.cut, 2);
    }

    #[test]
    fn duplication_and_reordering_are_seeded() {
        let faults =
            NetworkFaults { seed: Some(7), windows: vec![NetworkWindow { duplicate: 0.5, reorder_ms: 9, delay_ms: 2, ..window() }] };
        let draw = || {
            let mut model = NetworkModel::new(&faults, 0);
            (0..50).map(|_| model.deliveries(Millis(12), NodeId::Robot(Rank(0)), NodeId::Central)).collect::<Vec<_>>()
        };
        let runs = draw();
        assert_eq!(runs, draw());
        assert!(runs.iter().any(|c| c.len() == 2) && runs.iter().any(|c| c.len() == 1));
        assert!(runs.iter().flatten().all(|d| (2..=11).contains(d)));
    }

    #[test]
    fn bad_windows_are_named() {
        let empty = NetworkFaults { seed: None, windows: vec![NetworkWindow { from_ms: 5, until_ms: 5, ..window() }] };
        assert!(empty.validate(3).unwrap_err().to_string().contains("until_ms 5"));
        let odds = NetworkFaults { seed: None, windows: vec![NetworkWindow { loss: 1.5, ..window() }] };
        assert!(odds.validate(3).unwrap_err().to_string().contains("loss = 1.5"));
        let rank = NetworkFaults { seed: None, windows: vec![NetworkWindow { cut: vec![[0, 4]], ..window() }] };
        assert!(rank.validate(3).unwrap_err().to_string().contains("rank 4"));
    }
}
