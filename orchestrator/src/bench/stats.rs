//! Summaries of measured samples: the one shape every measurement of `bench.json` has.

use serde::{Deserialize, Serialize};

/// A distribution of samples in one unit: count, nearest-rank p50 and p99, mean, min and max.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// `us` or `ms`.
    pub unit: String,
    /// How many samples.
    pub samples: usize,
    /// Median (nearest rank).
    pub p50: f64,
    /// 99th percentile (nearest rank).
    pub p99: f64,
    /// Arithmetic mean.
    pub mean: f64,
    /// Smallest sample.
    pub min: f64,
    /// Largest sample.
    pub max: f64,
    /// The clock's resolution in `unit`: fleet traces stamp events to the millisecond, so their
    /// percentiles are whole milliseconds while their means are finer.
    pub resolution: f64,
}

impl Summary {
    /// Summarises `samples` (in `unit`, read with a clock of `resolution`); `None` if empty.
    pub fn of(samples: &[f64], unit: &str, resolution: f64) -> Option<Summary> {
        if samples.is_empty() {
            return None;
        }
        let mut sorted = samples.to_vec();
        sorted.sort_by(f64::total_cmp);
        let rank = |q: f64| {
            // Nearest rank: the smallest sample with at least q of the samples at or below it.
            let index = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
            sorted[index]
        };
        let mean = sorted.iter().sum::<f64>() / sorted.len() as f64;
        Some(Summary {
            unit: unit.to_owned(),
            samples: sorted.len(),
            p50: round3(rank(0.50)),
            p99: round3(rank(0.99)),
            mean: round3(mean),
            min: round3(sorted[0]),
            max: round3(sorted[sorted.len() - 1]),
            resolution,
        })
    }

    /// The same distribution in milliseconds.
    pub fn mean_ms(&self) -> f64 {
        if self.unit == "us" {
            self.mean / 1000.0
        } else {
            self.mean
        }
    }

    /// The median in milliseconds.
    pub fn p50_ms(&self) -> f64 {
        if self.unit == "us" {
            self.p50 / 1000.0
        } else {
            self.p50
        }
    }
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let samples: Vec<f64> = (1..=100).map(f64::from).collect();
        let s = Summary::of(&samples, "ms", 1.0).unwrap();
        assert_eq!((s.samples, s.p50, s.p99, s.min, s.max), (100, 50.0, 99.0, 1.0, 100.0));
        assert!((s.mean - 50.5).abs() < 1e-9);
        let one = Summary::of(&[7.0], "us", 0.001).unwrap();
        assert_eq!((one.p50, one.p99, one.mean), (7.0, 7.0, 7.0));
        assert!(Summary::of(&[], "ms", 1.0).is_none());
        assert!((one.mean_ms() - 0.007).abs() < 1e-12);
    }
}
