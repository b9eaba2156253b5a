//! Start positions for the formation experiments (thesis 3.7, figures 3.16-3.18), drawn from a
//! seed.
//!
//! Best, random and worst put every robot on the circle of the given diameter, and are redrawn
//! until no angular gap exceeds π, so that circle is the starts' smallest enclosing circle (with a
//! larger gap the SEC would be smaller than the circle asked for); scattered keeps two robots at
//! the ends of one diameter (so the circle is still the SEC) and puts the others anywhere inside
//! it, which exercises the move to the circumference:
//! - `best`: uniform, except `⌈N/4⌉` robots pushed off their place by 25-45% of the gap, as
//!   figure 3.16 shows a balanced circle but for a few robots;
//! - `random`: independent uniform angles;
//! - `worst`: figure 3.18's clusters on short arcs: three clusters (fewer for fewer robots) of
//!   robots packed 1.1 separations apart, at random angles;
//! - `scattered`: as described above.
//!
//! Two robots, whatever the placement, stand at the ends of a diameter (the only way two points
//! have the circle as their SEC).
//!
//! Bodies are 7 cm e-pucks; every placement keeps at least [`MIN_SEPARATION_M`] between centres
//! (a body width of clearance), drawing uniformly among such placements (angles: the spacing
//! transform of sorted uniform draws; scattered: rejection sampling).

use std::f64::consts::{PI, TAU};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::coverage::Rank;
use crate::formation::geometry::{Frame, Point};
use crate::formation::node::RobotId;

/// The least distance between two robots' centres at the start: two e-puck diameters.
pub const MIN_SEPARATION_M: f64 = 0.14;

/// The placements of 3.7 and `scattered`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// Figure 3.16.
    Best,
    /// Figure 3.17.
    Random,
    /// Figure 3.18.
    Worst,
    /// Anywhere inside the circle.
    Scattered,
}

impl Placement {
    /// Every placement.
    pub const ALL: [Placement; 4] = [Placement::Best, Placement::Random, Placement::Worst, Placement::Scattered];

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Placement::Best => "best",
            Placement::Random => "random",
            Placement::Worst => "worst",
            Placement::Scattered => "scattered",
        }
    }

    /// Parses a name produced by [`Placement::name`].
    pub fn parse(name: &str) -> Option<Placement> {
        Placement::ALL.into_iter().find(|p| p.name() == name)
    }
}

/// Why no placement was drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlacementError {
    /// The circle is too small for the team.
    #[error("{robots} robots do not fit on a circle of diameter {diameter_m} m with {MIN_SEPARATION_M} m between centres")]
    TooSmall {
        /// Team size.
        robots: usize,
        /// The diameter asked for.
        diameter_m: f64,
    },
    /// Not a positive finite diameter, or fewer than two robots.
    #[error("a placement needs at least 2 robots and a positive diameter (got {robots} robots, diameter {diameter_m} m)")]
    Invalid {
        /// Team size.
        robots: usize,
        /// The diameter asked for.
        diameter_m: f64,
    },
}

/// Positions of robots `0..robots`, centred on the origin.
///
/// # Errors
/// See [`PlacementError`].
pub fn place(placement: Placement, robots: usize, diameter_m: f64, seed: u64) -> Result<Vec<(RobotId, Point)>, PlacementError> {
    if robots < 2 || !(diameter_m.is_finite() && diameter_m > 0.0) {
        return Err(PlacementError::Invalid { robots, diameter_m });
    }
    let r = diameter_m / 2.0;
    let too_small = PlacementError::TooSmall { robots, diameter_m };
    if MIN_SEPARATION_M >= diameter_m {
        return Err(too_small);
    }
    // The least angle between two robots on the circle for the chord MIN_SEPARATION_M.
    let delta = 2.0 * (MIN_SEPARATION_M / diameter_m).asin();
    let n = robots as f64;
    if n * delta > TAU * 0.999 {
        return Err(too_small);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let offset = rng.random_range(0.0..TAU);
    let angles: Vec<f64> = match placement {
        // Two robots are on their SEC only at the ends of a diameter, whatever the placement.
        _ if robots == 2 => vec![0.0, PI],
        Placement::Best => {
            let gap = TAU / n;
            let mut angles: Vec<f64> = (0..robots).map(|i| gap * i as f64).collect();
            // Displaced robots are never ring neighbours, so each push only has to leave
            // `delta` to the (unmoved) neighbour it approaches.
            let mut order: Vec<usize> = (0..robots).collect();
            for i in (1..robots).rev() {
                order.swap(i, rng.random_range(0..=i));
            }
            let mut displaced: Vec<usize> = Vec::new();
            for i in order {
                if displaced.len() == robots.div_ceil(4) {
                    break;
                }
                if displaced.iter().all(|&j: &usize| (i + robots - j) % robots > 1 && (j + robots - i) % robots > 1) {
                    displaced.push(i);
                }
            }
            let most = (0.45 * gap).min(gap - delta);
            for i in displaced {
                let push = rng.random_range((0.25 * gap).min(most)..=most);
                angles[i] += if rng.random_bool(0.5) { push } else { -push };
            }
            angles
        }
        // Draws whose largest gap exceeds π are redrawn: the circle must stay the SEC.
        Placement::Random => redraw(|| spaced_angles(&mut rng, robots, TAU - delta, delta), delta).ok_or(too_small)?,
        Placement::Worst => {
            let clusters = robots.min(3);
            redraw(
                || {
                    let centres: Vec<f64> = (0..clusters).map(|_| rng.random_range(0.0..TAU)).collect();
                    (0..robots)
                        .map(|i| {
                            let (cluster, slot) = (i % clusters, i / clusters);
                            let members = robots / clusters + usize::from(cluster < robots % clusters);
                            centres[cluster] + (slot as f64 - (members as f64 - 1.0) / 2.0) * delta * 1.1
                        })
                        .collect()
                },
                delta,
            )
            .ok_or(too_small)?
        }
        Placement::Scattered => return scattered(&mut rng, robots, r, offset).ok_or(too_small),
    };
    Ok(angles.iter().enumerate().map(|(i, a)| (Rank(i as u16), Point::new(r * (a + offset).cos(), r * (a + offset).sin()))).collect())
}

/// The first of up to 10 000 draws whose robots are `delta` apart and leave no gap over π.
fn redraw(mut draw: impl FnMut() -> Vec<f64>, delta: f64) -> Option<Vec<f64>> {
    (0..10_000).map(|_| draw()).find(|angles| {
        let mut sorted: Vec<f64> = angles.iter().map(|a| a.rem_euclid(TAU)).collect();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        (0..n).all(|i| {
            let gap = if i + 1 == n { sorted[0] + TAU - sorted[i] } else { sorted[i + 1] - sorted[i] };
            gap >= delta * (1.0 - 1e-9) && gap <= PI
        })
    })
}

/// `n` angles in `[0, span]`, uniform among those at least `delta` apart, in a random order of
/// ids: sorted uniform draws on the shortened interval, spread by `i · delta`.
fn spaced_angles(rng: &mut ChaCha8Rng, n: usize, span: f64, delta: f64) -> Vec<f64> {
    let room = (span - (n as f64 - 1.0) * delta).max(0.0);
    let mut draws: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..=room)).collect();
    draws.sort_by(f64::total_cmp);
    let mut angles: Vec<f64> = draws.iter().enumerate().map(|(i, d)| d + i as f64 * delta).collect();
    // Ids in a random order around the circle, as robots dropped on a floor would be.
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        angles.swap(i, j);
    }
    angles
}

fn scattered(rng: &mut ChaCha8Rng, n: usize, r: f64, offset: f64) -> Option<Vec<(RobotId, Point)>> {
    let mut points = vec![Point::new(r * offset.cos(), r * offset.sin()), Point::new(-r * offset.cos(), -r * offset.sin())];
    for _ in 2..n {
        let mut placed = false;
        for _ in 0..10_000 {
            // Uniform in the disc of radius r, kept a body clear of the rim.
            let rho = (r - MIN_SEPARATION_M / 2.0).max(0.0) * rng.random_range(0.0f64..1.0).sqrt();
            let phi = rng.random_range(0.0..TAU);
            let p = Point::new(rho * phi.cos(), rho * phi.sin());
            if points.iter().all(|q| (p - q).norm() >= MIN_SEPARATION_M) {
                points.push(p);
                placed = true;
                break;
            }
        }
        if !placed {
            return None;
        }
    }
    Some(points.into_iter().enumerate().map(|(i, p)| (Rank(i as u16), p)).collect())
}

/// Robot `id`'s local frame for a run of `seed` (thesis 3.5.1: no agreement on origin, axes or
/// unit, but the same handedness): a random origin within 5 m, rotation and a scale in
/// `[0.2, 5)`. Both hosts draw it here, so a robot sees the same view in either.
pub fn robot_frame(seed: u64, id: RobotId) -> Frame {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_f4a3_e000_0000);
    rng.set_stream(u64::from(id.0) + 1);
    let origin = Point::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0));
    // The scale is at least 0.2, so the frame is valid.
    Frame::new(origin, rng.random_range(0.0..TAU), rng.random_range(0.2..5.0)).unwrap_or_else(|_| Frame::identity())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::formation::convergence::{check, Tolerance};

    fn min_distance(points: &[(RobotId, Point)]) -> f64 {
        let mut best = f64::INFINITY;
        for (i, (_, a)) in points.iter().enumerate() {
            for (_, b) in &points[i + 1..] {
                best = best.min((a - b).norm());
            }
        }
        best
    }

    #[test]
    fn every_placement_keeps_bodies_apart_and_the_circle_as_sec() {
        for placement in Placement::ALL {
            for (n, d) in [(3, 1.0), (5, 1.0), (12, 1.0), (25, 3.0), (100, 7.0)] {
                for seed in 0..5 {
                    let points = place(placement, n, d, seed).unwrap();
                    assert_eq!(points.len(), n);
                    assert!(min_distance(&points) >= MIN_SEPARATION_M - 1e-9, "{placement:?} n={n} seed={seed}");
                    let positions: Vec<Point> = points.iter().map(|(_, p)| *p).collect();
                    let sec = check(&positions, None, &Tolerance::default()).unwrap().sec;
                    assert!((sec.radius - d / 2.0).abs() < 1e-6, "{placement:?} n={n} seed={seed}: SEC radius {}", sec.radius);
                }
            }
        }
    }

    #[test]
    fn best_is_nearly_uniform_and_worst_is_clustered() {
        let gaps = |points: &[(RobotId, Point)]| {
            let mut a: Vec<f64> = points.iter().map(|(_, p)| p.y.atan2(p.x)).collect();
            a.sort_by(f64::total_cmp);
            let n = a.len();
            (0..n).map(|i| if i + 1 == n { a[0] + TAU - a[i] } else { a[i + 1] - a[i] }).fold(0.0, f64::max)
        };
        let best = place(Placement::Best, 10, 2.0, 3).unwrap();
        assert!(gaps(&best) < 1.5 * TAU / 10.0);
        let worst = place(Placement::Worst, 9, 2.0, 3).unwrap();
        assert!(gaps(&worst) > TAU * 0.2, "clusters leave long empty arcs");
    }

    #[test]
    fn two_robots_are_placed_on_a_diameter() {
        for placement in Placement::ALL {
            let points = place(placement, 2, 1.0, 7).unwrap();
            assert!((points[0].1 + points[1].1.coords).coords.norm() < 1e-9, "{placement:?}: {points:?}");
        }
    }

    #[test]
    fn too_many_robots_for_the_circle_is_an_error() {
        let err = place(Placement::Random, 30, 1.0, 1).unwrap_err();
        assert!(err.to_string().contains("do not fit"), "{err}");
        assert!(place(Placement::Random, 1, 1.0, 1).is_err());
        assert!(place(Placement::Random, 3, f64::NAN, 1).is_err());
    }
}
