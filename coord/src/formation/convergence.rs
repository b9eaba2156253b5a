//! When a formation is done: the test both hosts (and the sweep) apply to the robots' *true*
//! final positions (thesis 3.2: every robot on one circle, consecutive robots `2π/N` apart).
//!
//! For STATE and DK the circle is the smallest enclosing circle of all robots. For the leader and
//! token variants of 3.3 the leader is not part of the pattern: the followers must be uniform on
//! their own SEC and the leader at its centre.
//!
//! The tolerances are configurable ([`Tolerance`]); by default an angular gap may be off by
//! 0.02 rad and a robot off the circle by 1% of its radius.

use std::f64::consts::TAU;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::formation::geometry::{angle_around, smallest_enclosing_circle, Circle, Point};

/// How close to uniform counts as uniform.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerance {
    /// The largest error of an angular gap, in radians.
    pub angle_rad: f64,
    /// The largest distance of a robot from the circle, as a fraction of its radius.
    pub radius_fraction: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance { angle_rad: 0.02, radius_fraction: 0.01 }
    }
}

/// What the check found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Check {
    /// Every gap and radius within the tolerance (and, with a leader, the leader at the centre).
    pub converged: bool,
    /// The largest `|gap − 2π/N|` over consecutive robots.
    pub max_angle_error_rad: f64,
    /// The largest `|distance from the centre − r| / r` over the pattern's robots, and, with a
    /// leader, its distance from the centre over `r`.
    pub max_radius_error: f64,
    /// The circle of the pattern (the SEC of its robots).
    pub sec: Circle,
}

/// Checks `pattern` (the robots that must be uniform) and, for the leader variants, that
/// `leader` sits at the centre of their SEC. `None` for fewer than two pattern robots, or for
/// robots that are all at one point.
pub fn check(pattern: &[Point], leader: Option<Point>, tolerance: &Tolerance) -> Option<Check> {
    let n = pattern.len();
    if n < 2 {
        return None;
    }
    // The SEC is unique; the seed only orders Welzl's shuffle.
    let sec = smallest_enclosing_circle(pattern, &mut ChaCha8Rng::seed_from_u64(0)).ok()?;
    if sec.radius <= 0.0 {
        return None;
    }
    let mut max_radius_error = pattern.iter().map(|p| ((p - sec.center).norm() - sec.radius).abs() / sec.radius).fold(0.0, f64::max);
    if let Some(leader) = leader {
        max_radius_error = max_radius_error.max((leader - sec.center).norm() / sec.radius);
    }
    let mut angles: Vec<f64> = pattern.iter().map(|p| angle_around(&sec.center, p)).collect();
    angles.sort_by(f64::total_cmp);
    let gap = TAU / n as f64;
    let max_angle_error_rad = (0..n)
        .map(|i| {
            let next = if i + 1 == n { angles[0] + TAU } else { angles[i + 1] };
            (next - angles[i] - gap).abs()
        })
        .fold(0.0, f64::max);
    let converged = max_angle_error_rad <= tolerance.angle_rad && max_radius_error <= tolerance.radius_fraction;
    Some(Check { converged, max_angle_error_rad, max_radius_error, sec })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn on_circle(angles: &[f64], r: f64) -> Vec<Point> {
        angles.iter().map(|a| Point::new(1.0 + r * a.cos(), -2.0 + r * a.sin())).collect()
    }

    #[test]
    fn uniform_points_pass_and_report_their_circle() {
        let points = on_circle(&(0..7).map(|i| 0.3 + TAU * i as f64 / 7.0).collect::<Vec<_>>(), 1.5);
        let found = check(&points, None, &Tolerance::default()).unwrap();
        assert!(found.converged);
        assert!(found.max_angle_error_rad < 1e-9);
        assert!((found.sec.radius - 1.5).abs() < 1e-9);
        assert!((found.sec.center - Point::new(1.0, -2.0)).norm() < 1e-9);
    }

    #[test]
    fn a_gap_just_beyond_the_tolerance_fails() {
        let mut angles: Vec<f64> = (0..6).map(|i| TAU * i as f64 / 6.0).collect();
        angles[2] += 0.025;
        let found = check(&on_circle(&angles, 1.0), None, &Tolerance::default()).unwrap();
        assert!(!found.converged);
        assert!((found.max_angle_error_rad - 0.025).abs() < 1e-9);
        let loose = Tolerance { angle_rad: 0.03, ..Tolerance::default() };
        assert!(check(&on_circle(&angles, 1.0), None, &loose).unwrap().converged);
    }

    #[test]
    fn a_robot_inside_the_circle_fails() {
        let mut points = on_circle(&(0..8).map(|i| TAU * i as f64 / 8.0).collect::<Vec<_>>(), 1.0);
        points[3] = Point::new(1.0 + 0.97 * points[3].x - 0.97, -2.0 + 0.97 * (points[3].y + 2.0));
        let found = check(&points, None, &Tolerance::default()).unwrap();
        assert!(!found.converged);
        assert!((found.max_radius_error - 0.03).abs() < 1e-6);
    }

    #[test]
    fn the_leader_must_sit_at_the_centre() {
        let followers = on_circle(&(0..4).map(|i| TAU * i as f64 / 4.0).collect::<Vec<_>>(), 2.0);
        assert!(check(&followers, Some(Point::new(1.0, -2.0)), &Tolerance::default()).unwrap().converged);
        assert!(!check(&followers, Some(Point::new(1.1, -2.0)), &Tolerance::default()).unwrap().converged);
    }

    #[test]
    fn degenerate_patterns_have_no_verdict() {
        assert!(check(&[Point::new(0.0, 0.0)], None, &Tolerance::default()).is_none());
        assert!(check(&[Point::new(1.0, 1.0), Point::new(1.0, 1.0)], None, &Tolerance::default()).is_none());
    }
}
