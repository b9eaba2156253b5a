//! Test scenes and scoring: seeded marker placements, and a decoded configuration scored
//! against the true poses. Shared by the tests, the accuracy example (docs/results/localizer.md)
//! and the benchmark, so all three measure the same thing.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::decode::Configuration;
use crate::marker::MarkerId;
use crate::render::{Arena, MarkerPose};

/// The e-puck's diameter: no two robots' centres are closer.
pub const ROBOT_DIAMETER_M: f64 = 0.07;

/// `n` robots with ids `0..n` at seeded uniform positions at least `margin_m` inside the arena
/// and a robot diameter apart (rejection sampling: a candidate that touches an earlier robot is
/// drawn again), with uniform headings. `None` if 10 000 draws do not place them all.
pub fn scatter(arena: &Arena, n: usize, margin_m: f64, seed: u64) -> Option<Vec<MarkerPose>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut poses: Vec<MarkerPose> = Vec::with_capacity(n);
    let mut draws = 0;
    while poses.len() < n {
        draws += 1;
        if draws > 10_000 {
            return None;
        }
        let x = rng.random_range(arena.x0 + margin_m..arena.x0 + arena.width_m - margin_m);
        let y = rng.random_range(arena.y0 + margin_m..arena.y0 + arena.height_m - margin_m);
        if poses.iter().any(|p| (p.x_m - x).hypot(p.y_m - y) < ROBOT_DIAMETER_M) {
            continue;
        }
        let heading_rad = rng.random_range(0.0..std::f64::consts::TAU);
        poses.push(MarkerPose { id: MarkerId(poses.len() as u32), x_m: x, y_m: y, heading_rad });
    }
    Some(poses)
}

/// A decoded configuration against the truth.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Score {
    /// For each decoded robot whose nearest true robot wears its id, the distance to it in mm.
    pub position_mm: Vec<f64>,
    /// For the same robots, the absolute heading error in degrees (0 to 180).
    pub heading_deg: Vec<f64>,
    /// Decoded robots whose nearest true robot wears another id (or whose id no true robot
    /// wears).
    pub identity_errors: usize,
    /// True robots not decoded at all (listed as unidentified or not seen).
    pub missed: usize,
    /// Unidentified markers reported.
    pub unidentified: usize,
}

impl Score {
    /// Scores `decoded` against `truth`.
    pub fn of(truth: &[MarkerPose], decoded: &Configuration) -> Score {
        let mut score = Score { unidentified: decoded.unidentified.len(), ..Score::default() };
        for fix in &decoded.robots {
            let nearest =
                truth.iter().min_by(|a, b| (a.x_m - fix.x_m).hypot(a.y_m - fix.y_m).total_cmp(&(b.x_m - fix.x_m).hypot(b.y_m - fix.y_m)));
            // An identity error is a fix whose nearest true robot wears another id; a fix of the
            // right robot that is merely far off counts in the position error instead.
            match (nearest, truth.iter().find(|t| t.id == fix.id)) {
                (Some(n), Some(t)) if n.id == fix.id => {
                    score.position_mm.push((t.x_m - fix.x_m).hypot(t.y_m - fix.y_m) * 1000.0);
                    let e = (fix.heading_rad - t.heading_rad).rem_euclid(std::f64::consts::TAU);
                    score.heading_deg.push(e.min(std::f64::consts::TAU - e).to_degrees());
                }
                _ => score.identity_errors += 1,
            }
        }
        score.missed = truth.iter().filter(|t| !decoded.robots.iter().any(|f| f.id == t.id)).count();
        score
    }

    /// Adds another score's samples and counts.
    pub fn merge(&mut self, other: Score) {
        self.position_mm.extend(other.position_mm);
        self.heading_deg.extend(other.heading_deg);
        self.identity_errors += other.identity_errors;
        self.missed += other.missed;
        self.unidentified += other.unidentified;
    }
}

/// The mean and the 95th percentile (nearest rank) of `values`; zeros when empty.
pub fn mean_p95(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((0.95 * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    (sorted.iter().sum::<f64>() / sorted.len() as f64, sorted[rank - 1])
}
