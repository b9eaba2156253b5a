//! The accuracy table of docs/results/localizer.md: for every realism preset, frames of nine
//! robots at seeded random poses rendered at 640x480 over a 1.6 m x 1.2 m arena (2.5 mm per
//! pixel), decoded with three calibrations: `exact` (the camera's own geometry), `spanning`
//! (the plain scale, as with no calibration), `learned` (`localizer::learn` from two frames of
//! nine markers on a grid).
//!
//! `cargo run --release -p localizer --example accuracy [FRAMES]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use localizer::calibrate::{learn, Calibration, KnownFrame};
use localizer::scenario::{mean_p95, scatter, Score};
use localizer::{render, Arena, CameraModel, Localizer, MarkerId, MarkerPose, Realism};

fn grid(arena: &Arena, offset: f64) -> Vec<MarkerPose> {
    (0..9)
        .map(|k| MarkerPose {
            id: MarkerId(k),
            x_m: arena.x0 + arena.width_m * (0.15 + 0.35 * f64::from(k % 3)) + offset,
            y_m: arena.y0 + arena.height_m * (0.15 + 0.35 * f64::from(k / 3)) - offset,
            heading_rad: f64::from(k) * 0.7 + offset * 10.0,
        })
        .collect()
}

fn main() {
    let frames: u64 = std::env::args().nth(1).map_or(40, |a| a.parse().expect("FRAMES is a number"));
    let arena = Arena { x0: 0.0, y0: 0.0, width_m: 1.6, height_m: 1.2 };
    println!("| setting | calibration | position mean mm | position p95 mm | heading mean deg | heading p95 deg | identity errors | missed | unidentified |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for name in Realism::PRESETS {
        let mut camera = CameraModel::new(640, 480, arena);
        camera.realism = Realism::preset(name, 7).unwrap();
        let known: Vec<KnownFrame> = [0.0, 0.03]
            .iter()
            .enumerate()
            .map(|(k, &offset)| {
                let markers = grid(&arena, offset);
                KnownFrame { frame: render(&camera, &markers, 1000 + k as u64, 0).unwrap(), markers }
            })
            .collect();
        let spanning = Calibration::spanning(640, 480, arena);
        let (learned, _report) = learn(&known, &spanning).expect("calibration");
        let calibrations = [("exact", Calibration::from_camera(&camera)), ("spanning", spanning), ("learned", learned)];
        for (label, calibration) in calibrations {
            let mut localizer = Localizer::new(calibration).unwrap();
            let mut total = Score::default();
            let mut robots = 0;
            let mut reasons = std::collections::BTreeMap::new();
            for seq in 0..frames {
                let truth = scatter(&arena, 9, 0.05, seq).unwrap();
                robots += truth.len();
                let frame = render(&camera, &truth, seq, seq * 100_000_000).unwrap();
                let config = localizer.decode(&frame).unwrap();
                for u in &config.unidentified {
                    *reasons.entry(format!("{:?}", u.reason)).or_insert(0) += 1;
                }
                total.merge(Score::of(&truth, &config));
            }
            let (pm, pp) = mean_p95(&total.position_mm);
            let (hm, hp) = mean_p95(&total.heading_deg);
            println!(
                "| {name} | {label} | {pm:.2} | {pp:.2} | {hm:.2} | {hp:.2} | {} | {} of {robots} | {} {} |",
                total.identity_errors,
                total.missed,
                total.unidentified,
                if reasons.is_empty() { String::new() } else { format!("{reasons:?}") }
            );
        }
    }
}
