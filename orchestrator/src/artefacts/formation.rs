//! The picture of a formation run (thesis chapter 3, the trajectory figures of section 3.7):
//! `formation.svg` and `formation.png`, each robot's path from its start to where it ended and
//! the final smallest enclosing circle, to equal scale on both axes.
//!
//! Both hosts hand over the same things: the trace lines of the run (whose `positions` lines are
//! the true poses at every change of the published configuration; the simulated host keeps
//! them for the picture whatever `--trace` writes) and metrics.json. The SVG is the sweep's
//! trajectory plot ([`crate::sweep::plot::trajectory_svg`]), so a run's picture and a sweep's
//! look alike.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;
use coord::formation::geometry::Point;
use coord::formation::node::RobotId;
use image::{Rgb, RgbImage};

use crate::formation::metrics::{FormationMetrics, FormationTraceLine};

/// The e-puck's body radius in metres, as the sweep's trajectory plots draw it.
const BODY_RADIUS_M: f64 = 0.035;
/// The PNG's side in pixels.
const PNG_SIDE: u32 = 600;

/// Each robot's path (metres), by id: its start, its position at every `positions` line where
/// it moved by 1 mm or more, and its final position.
pub fn paths(starts: &[(RobotId, Point)], lines: &[FormationTraceLine], metrics: &FormationMetrics) -> BTreeMap<u16, Vec<(f64, f64)>> {
    let mut paths: BTreeMap<u16, Vec<(f64, f64)>> = BTreeMap::new();
    let extend = |id: u16, x: f64, y: f64, paths: &mut BTreeMap<u16, Vec<(f64, f64)>>| {
        let path = paths.entry(id).or_default();
        if path.last().is_none_or(|(px, py)| (px - x).hypot(py - y) >= 1e-3) {
            path.push((x, y));
        }
    };
    for (id, point) in starts {
        extend(id.0, point.x, point.y, &mut paths);
    }
    for line in lines {
        if let FormationTraceLine::Positions { robots, .. } = line {
            for (id, x, y) in robots {
                extend(*id, *x, *y, &mut paths);
            }
        }
    }
    for (id, [x, y]) in metrics.final_ids.iter().zip(&metrics.final_positions) {
        let path = paths.entry(*id).or_default();
        if path.last() != Some(&(*x, *y)) {
            path.push((*x, *y));
        }
    }
    paths
}

/// Writes `formation.svg` and `formation.png` into `out`.
pub fn write(out: &Path, starts: &[(RobotId, Point)], lines: &[FormationTraceLine], metrics: &FormationMetrics) -> anyhow::Result<()> {
    let paths: Vec<Vec<(f64, f64)>> = paths(starts, lines, metrics).into_values().collect();
    let circle = metrics.sec.as_ref().map(|sec| (sec.center[0], sec.center[1], sec.radius));
    let title = format!(
        "{}, {} placement, {} robots, {} m circle, seed {}",
        metrics.algorithm, metrics.placement, metrics.robots, metrics.diameter_m, metrics.seed
    );
    let subtitle = format!(
        "{} ({} host): {} activations, {:.1} world s",
        if metrics.converged { "converged" } else { "did not converge" },
        metrics.host,
        metrics.total_activations,
        metrics.max_time_s
    );
    let svg = crate::sweep::plot::trajectory_svg(&title, &subtitle, &paths, circle, BODY_RADIUS_M);
    let path = out.join("formation.svg");
    std::fs::write(&path, svg).with_context(|| format!("writing {}", path.display()))?;
    let png = png(&paths, circle)?;
    let path = out.join("formation.png");
    std::fs::write(&path, png).with_context(|| format!("writing {}", path.display()))
}

/// The paths and the circle drawn on a white square, to scale, the floor's y axis upwards.
fn png(paths: &[Vec<(f64, f64)>], circle: Option<(f64, f64, f64)>) -> anyhow::Result<Vec<u8>> {
    let finite = |(x, y): &(f64, f64)| x.is_finite() && y.is_finite();
    let (mut low_x, mut high_x, mut low_y, mut high_y) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    let mut extend = |x: f64, y: f64, margin: f64| {
        (low_x, high_x, low_y, high_y) = (low_x.min(x - margin), high_x.max(x + margin), low_y.min(y - margin), high_y.max(y + margin));
    };
    for (x, y) in paths.iter().flatten().filter(|p| finite(p)) {
        extend(*x, *y, BODY_RADIUS_M);
    }
    let circle = circle.filter(|(x, y, r)| x.is_finite() && y.is_finite() && r.is_finite());
    if let Some((x, y, r)) = circle {
        extend(x, y, r);
    }
    if low_x > high_x {
        (low_x, high_x, low_y, high_y) = (-1.0, 1.0, -1.0, 1.0);
    }
    let span = (high_x - low_x).max(high_y - low_y).max(1e-6) * 1.1;
    let (centre_x, centre_y) = ((low_x + high_x) / 2.0, (low_y + high_y) / 2.0);
    let side = f64::from(PNG_SIDE);
    let scale = side / span;
    let to_px = |x: f64, y: f64| ((side / 2.0 + (x - centre_x) * scale) as i32, (side / 2.0 - (y - centre_y) * scale) as i32);
    let mut image = RgbImage::from_pixel(PNG_SIDE, PNG_SIDE, Rgb([255, 255, 255]));
    let put = |x: i32, y: i32, colour: [u8; 3], image: &mut RgbImage| {
        if x >= 0 && y >= 0 && (x as u32) < PNG_SIDE && (y as u32) < PNG_SIDE {
            image.put_pixel(x as u32, y as u32, Rgb(colour));
        }
    };
    if let Some((x, y, r)) = circle {
        // Dashed: every other run of 8 of the circle's points.
        let steps = ((2.0 * std::f64::consts::PI * r * scale) as usize).clamp(64, 20_000);
        for k in 0..steps {
            if (k / 8) % 2 == 0 {
                let angle = 2.0 * std::f64::consts::PI * k as f64 / steps as f64;
                let (px, py) = to_px(x + r * angle.cos(), y + r * angle.sin());
                put(px, py, [0x55, 0x55, 0x55], &mut image);
            }
        }
    }
    let body_px = ((BODY_RADIUS_M * scale) as i32).max(2);
    for (index, path) in paths.iter().enumerate() {
        let colour = super::coverage::robot_colour(index);
        let points: Vec<(i32, i32)> = path.iter().filter(|p| finite(p)).map(|(x, y)| to_px(*x, *y)).collect();
        for pair in points.windows(2) {
            for (x, y) in coord::grid::bresenham(pair[0], pair[1]) {
                put(x, y, colour, &mut image);
            }
        }
        for (at, filled) in [(points.first(), false), (points.last(), true)] {
            let Some((cx, cy)) = at else { continue };
            for dy in -body_px..=body_px {
                for dx in -body_px..=body_px {
                    let d2 = dx * dx + dy * dy;
                    let rim = d2 <= body_px * body_px && d2 > (body_px - 1) * (body_px - 1);
                    if filled && d2 <= body_px * body_px || !filled && rim {
                        put(cx + dx, cy + dy, colour, &mut image);
                    }
                }
            }
        }
    }
    super::coverage::encode_png(&image).context("encoding the formation picture")
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_path_runs_from_the_start_through_the_positions_to_the_end() {
        let starts = [(coord::coverage::Rank(0), Point::new(0.0, 0.0)), (coord::coverage::Rank(1), Point::new(1.0, 0.0))];
        let lines = [
            FormationTraceLine::Positions { t_s: 1.0, robots: vec![(0, 0.0, 0.0005), (1, 1.0, 0.5)] },
            FormationTraceLine::Positions { t_s: 2.0, robots: vec![(0, 0.0, 0.5), (1, 1.0, 0.5)] },
        ];
        let metrics =
            FormationMetrics { final_ids: vec![0, 1], final_positions: vec![[0.0, 0.5], [1.0, 1.0]], ..FormationMetrics::default() };
        let paths = paths(&starts, &lines, &metrics);
        // Robot 0's move under 1 mm is left out.
        assert_eq!(paths[&0], vec![(0.0, 0.0), (0.0, 0.5)]);
        assert_eq!(paths[&1], vec![(1.0, 0.0), (1.0, 0.5), (1.0, 1.0)]);
        let png = png(&paths.into_values().collect::<Vec<_>>(), Some((0.5, 0.5, 0.7))).unwrap();
        let decoded = image::load_from_memory(&png).unwrap();
        assert_eq!(decoded.width(), PNG_SIDE);
    }

    #[test]
    fn a_run_without_a_full_trace_keeps_only_the_moves_and_draws_the_same_paths() {
        let flags = crate::config::Overrides { mission: Some("formation".into()), robots: Some(12), ..Default::default() };
        let full = crate::formation::config::resolve(crate::config::ConfigFile::default(), &flags, std::path::Path::new("."), "o").unwrap();
        let events = crate::formation::config::FormationResolved { trace: coord::trace::TraceLevel::Events, ..full.clone() };
        let mut drawn = Vec::new();
        let mut kept = Vec::new();
        for resolved in [&full, &events] {
            let (metrics, run) = crate::formation::simulate(resolved, true).unwrap();
            kept.push(run.trajectory.iter().map(|(_, positions)| positions.len()).sum::<usize>());
            drawn.push(paths(&resolved.starts(), &crate::formation::trace_of(&run), &metrics));
        }
        assert_eq!(drawn[0], drawn[1], "the picture differs");
        assert!(kept[1] * 3 < kept[0], "the moves-only record keeps {} positions against {}", kept[1], kept[0]);
    }
}
