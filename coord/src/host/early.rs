//! Inputs that arrive before a node exists.
//!
//! A process opens its inbox, reports ready, and builds its node only when `Start` arrives
//! (thesis 5.7.1). Peers that got their `Start` first may already be talking (the monitor's first
//! token can overtake this node's `Start` on another connection); dropping those messages would
//! cost a token-loss recovery and make a live run diverge from the simulated one. They are kept
//! here, up to a bound, and handed to the node once it has started.

/// How many early inputs are kept; more are dropped so that a misbehaving peer cannot grow the
/// buffer without bound.
pub const EARLY_INPUTS: usize = 1024;

/// A bounded first-in first-out buffer of early inputs.
#[derive(Debug)]
pub struct EarlyInputs<T> {
    kept: Vec<T>,
    dropped: u64,
}

impl<T> Default for EarlyInputs<T> {
    fn default() -> Self {
        EarlyInputs { kept: Vec::new(), dropped: 0 }
    }
}

impl<T> EarlyInputs<T> {
    /// Keeps `input` if there is room; returns whether it was kept.
    pub fn keep(&mut self, input: T) -> bool {
        if self.kept.len() < EARLY_INPUTS {
            self.kept.push(input);
            true
        } else {
            self.dropped += 1;
            false
        }
    }

    /// How many were dropped.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Everything kept, in arrival order.
    pub fn take(&mut self) -> Vec<T> {
        std::mem::take(&mut self.kept)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_in_order_up_to_the_bound() {
        let mut early = EarlyInputs::default();
        for i in 0..EARLY_INPUTS + 3 {
            early.keep(i);
        }
        assert_eq!(early.dropped(), 3);
        let kept = early.take();
        assert_eq!(kept.len(), EARLY_INPUTS);
        assert_eq!(kept[0], 0);
        assert_eq!(kept[EARLY_INPUTS - 1], EARLY_INPUTS - 1);
        assert!(early.take().is_empty());
    }
}
