//! Rendered frames decoded back: headings, fleet sizes, hard cases, accuracy bounds per realism
//! setting, calibration. Frames are 640x480 over a 1.6 m x 1.2 m arena (2.5 mm per pixel).
//!
//! The accuracy bounds, and why they can be defended: a marker's position is the centroid of a
//! 6 x 10 pixel strip, its heading the direction between two centroids 16 pixels apart. With
//! antialiased edges a centroid is good to a fraction of a pixel, so every setting must keep
//! the mean position error under 0.4 px (1 mm) and its 95th percentile under 1 px (2.5 mm), and
//! the heading's 95th percentile under 3° (two centroids each 0.3 px off across 16 px are 1.5°
//! off at worst; 3° leaves room for blur, noise and a lens). Measured values (clean p95 0.45 mm
//! and 0.75°; all switches at once 1.0 mm and 1.1°) are in docs/results/localizer.md.
//! No setting may produce an identity error; only markers cut by the frame's edge may be missed.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use localizer::calibrate::{learn, Calibration, KnownFrame};
use localizer::scenario::{mean_p95, scatter, Score};
use localizer::{
    render, Arena, CameraModel, DecodeError, Frame, FrameError, Localizer, MarkerId, MarkerPose, MarkerSet, Realism, Unidentified,
};

const ARENA: Arena = Arena { x0: 0.0, y0: 0.0, width_m: 1.6, height_m: 1.2 };

fn camera(preset: &str) -> CameraModel {
    let mut camera = CameraModel::new(640, 480, ARENA);
    camera.realism = Realism::preset(preset, 11).unwrap();
    camera
}

fn pose(id: u32, x_m: f64, y_m: f64, heading_rad: f64) -> MarkerPose {
    MarkerPose { id: MarkerId(id), x_m, y_m, heading_rad }
}

fn decode(camera: &CameraModel, poses: &[MarkerPose], sequence: u64) -> localizer::Configuration {
    let frame = render(camera, poses, sequence, sequence * 33_000_000).unwrap();
    Localizer::new(Calibration::from_camera(camera)).unwrap().decode(&frame).unwrap()
}

fn heading_error_deg(a: f64, b: f64) -> f64 {
    let e = (a - b).rem_euclid(TAU);
    e.min(TAU - e).to_degrees()
}

#[test]
fn headings_of_0_90_180_and_270_degrees() {
    for preset in ["clean", "tilt"] {
        let camera = camera(preset);
        for (k, heading) in [0.0, FRAC_PI_2, PI, 3.0 * FRAC_PI_2].into_iter().enumerate() {
            for (x, y) in [(0.8, 0.6), (0.3, 0.9)] {
                let truth = pose(k as u32, x, y, heading);
                let config = decode(&camera, &[truth], k as u64);
                assert_eq!(config.robots.len(), 1, "{preset} heading {heading}: {config:?}");
                let fix = config.robots[0];
                assert_eq!(fix.id, truth.id);
                assert!(heading_error_deg(fix.heading_rad, heading) < 1.5, "{preset}: {} deg for {heading}", fix.heading_rad.to_degrees());
                assert!((0.0..TAU).contains(&fix.heading_rad));
                assert!((fix.x_m - x).hypot(fix.y_m - y) < 0.0015, "{preset}: position {fix:?}");
            }
        }
    }
}

#[test]
fn three_five_nine_and_sixteen_robots_decode() {
    for n in [3usize, 5, 9, 16] {
        for preset in ["clean", "all"] {
            let mut camera = camera(preset);
            camera.markers = MarkerSet::for_robots(n).unwrap();
            for seed in 0..2 {
                let truth = scatter(&ARENA, n, 0.06, 100 + seed).unwrap();
                let config = decode(&camera, &truth, seed);
                let score = Score::of(&truth, &config);
                assert_eq!(
                    (score.identity_errors, score.missed, score.unidentified),
                    (0, 0, 0),
                    "{n} robots, {preset}, seed {seed}: {config:?}"
                );
                assert_eq!(config.robots.len(), n);
                assert!(mean_p95(&score.position_mm).1 < 2.5 && mean_p95(&score.heading_deg).1 < 3.0, "{n} {preset}: {score:?}");
            }
        }
    }
}

#[test]
fn two_touching_markers_decode_apart() {
    let camera = camera("blur");
    // Centres one e-puck diameter apart: the bodies touch. Same colours face each other where
    // they can: ids 0 (red, red) and 4 (green, green), 0 and 0's neighbour 1 (red, green).
    let d = 0.07;
    let cases = [
        (0.0, PI),              // large strips facing each other
        (PI, 0.0),              // small strips facing each other
        (FRAC_PI_2, FRAC_PI_2), // side by side
        (0.0, 0.0),             // nose to tail
        (1.0, 2.5),
    ];
    for (a, b) in cases {
        for ids in [(0, 1), (0, 4), (2, 6)] {
            let truth = [pose(ids.0, 0.8, 0.6, a), pose(ids.1, 0.8 + d, 0.6, b)];
            let config = decode(&camera, &truth, 0);
            let score = Score::of(&truth, &config);
            assert_eq!(
                (config.robots.len(), score.identity_errors, config.unidentified.len()),
                (2, 0, 0),
                "headings {a} {b}, ids {ids:?}: {config:?}"
            );
            assert!(score.heading_deg.iter().all(|&e| e < 3.0), "{score:?}");
        }
    }
}

#[test]
fn a_marker_half_out_of_frame_is_listed_not_guessed() {
    let camera = camera("clean");
    for heading in [0.0, FRAC_PI_2, PI, 3.0 * FRAC_PI_2, 0.7] {
        for (x, y) in [(0.0, 0.6), (1.6, 0.6), (0.8, 0.0), (0.8, 1.2), (0.01, 0.6)] {
            let truth = [pose(4, x, y, heading), pose(1, 0.8, 0.6, 0.3)];
            let config = decode(&camera, &truth, 0);
            // The whole marker stays decodable.
            assert!(config.robots.iter().any(|r| r.id == MarkerId(1)), "{config:?}");
            // The cut one is never a robot of another id, and if it is reported as robot 4 it is
            // where robot 4 is (a cut that left all three strips whole).
            for robot in &config.robots {
                assert!(robot.id == MarkerId(1) || (robot.id == MarkerId(4) && (robot.x_m - x).hypot(robot.y_m - y) < 0.003), "{config:?}");
            }
            assert!(config.unidentified.iter().all(|u| u.reason != Unidentified::DuplicateId));
        }
    }
    // Its centre on the edge: cut through the cyan strip, so it must be listed, not decoded.
    let config = decode(&camera, &[pose(4, 0.0, 0.6, 0.0)], 0);
    assert!(config.robots.is_empty(), "{config:?}");
}

#[test]
fn a_frame_with_no_robot_decodes_to_an_empty_configuration() {
    for preset in ["clean", "all"] {
        let config = decode(&camera(preset), &[], 5);
        assert!(config.robots.is_empty() && config.unidentified.is_empty(), "{preset}: {config:?}");
        assert_eq!((config.sequence, config.capture_time_ns), (5, 5 * 33_000_000));
    }
}

#[test]
fn a_frame_of_the_wrong_size_and_a_truncated_file_are_errors() {
    let camera = camera("clean");
    let mut localizer = Localizer::new(Calibration::from_camera(&camera)).unwrap();
    let other = render(&CameraModel::new(800, 600, Arena::default_for(800, 600)), &[pose(0, 0.8, 0.6, 0.0)], 0, 0).unwrap();
    assert_eq!(localizer.decode(&other), Err(DecodeError::WrongFrameSize { width: 640, height: 480, got_width: 800, got_height: 600 }));
    // Without a calibration any size is accepted, and taken to span the default arena.
    let mut uncalibrated = Localizer::uncalibrated();
    let fix = uncalibrated.decode(&other).unwrap().robots;
    assert!(fix.len() == 1 && (fix[0].x_m - 0.8).abs() < 0.002 && (fix[0].y_m - 0.6).abs() < 0.002, "{fix:?}");
    let tiny = Frame::black(localizer::FrameHeader { width: 1, height: 1, ..Default::default() }).unwrap();
    assert!(uncalibrated.decode(&tiny).unwrap().robots.is_empty());
    let png = render(&camera, &[pose(0, 0.8, 0.6, 0.0)], 0, 0).unwrap().to_png().unwrap();
    // Cut anywhere before the end of the image data: an error.
    for cut in [0, 8, 33, png.len() / 2, png.len() - 20] {
        assert!(matches!(Frame::from_image_bytes(&png[..cut], 0, 0), Err(FrameError::Image(_))), "cut at {cut}");
    }
    // Cut in the end marker (IEND, the last 12 bytes), after all pixels: the image itself is whole.
    let whole = render(&camera, &[pose(0, 0.8, 0.6, 0.0)], 0, 0).unwrap();
    assert_eq!(Frame::from_image_bytes(&png[..png.len() - 1], 0, 0).unwrap(), whole);
    let garbage: Vec<u8> = (0..5000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
    assert!(Frame::from_image_bytes(&garbage, 0, 0).is_err());
}

#[test]
fn accuracy_bounds_hold_for_every_realism_setting() {
    for preset in Realism::PRESETS {
        let camera = camera(preset);
        let mut localizer = Localizer::new(Calibration::from_camera(&camera)).unwrap();
        let mut total = Score::default();
        let mut at_edge = 0;
        for seq in 0..4 {
            let truth = scatter(&ARENA, 9, 0.05, seq).unwrap();
            // Robots whose card can leave the frame (only the crop setting has any).
            at_edge += truth
                .iter()
                .filter(|p| {
                    let r = camera.marker.radius() + 0.004;
                    [(-r, -r), (r, -r), (-r, r), (r, r)].iter().any(|(dx, dy)| match camera.project((p.x_m + dx, p.y_m + dy)) {
                        Some((u, v)) => !(1.0..639.0).contains(&u) || !(1.0..479.0).contains(&v),
                        None => true,
                    })
                })
                .count();
            let frame = render(&camera, &truth, seq, 0).unwrap();
            total.merge(Score::of(&truth, &localizer.decode(&frame).unwrap()));
        }
        let (position_mean, position_p95) = mean_p95(&total.position_mm);
        let (_, heading_p95) = mean_p95(&total.heading_deg);
        assert_eq!(total.identity_errors, 0, "{preset}: {total:?}");
        assert!(total.missed <= at_edge, "{preset}: {} missed, {at_edge} at the edge", total.missed);
        assert!(position_mean < 1.0 && position_p95 < 2.5, "{preset}: position {position_mean} / {position_p95} mm");
        assert!(heading_p95 < 3.0, "{preset}: heading p95 {heading_p95} deg");
    }
}

fn calibration_frames(camera: &CameraModel) -> Vec<KnownFrame> {
    [(0.0, 0u64), (0.04, 1)]
        .iter()
        .map(|&(offset, seq)| {
            let markers: Vec<MarkerPose> = (0..9)
                .map(|k| pose(k, 0.25 + 0.55 * f64::from(k % 3) + offset, 0.2 + 0.4 * f64::from(k / 3) - offset, f64::from(k)))
                .collect();
            KnownFrame { frame: render(camera, &markers, 100 + seq, 0).unwrap(), markers }
        })
        .collect()
}

#[test]
fn calibration_learns_a_tilted_camera_and_its_lens() {
    let camera = camera("all");
    let start = Calibration::spanning(640, 480, ARENA);
    let (learned, report) = learn(&calibration_frames(&camera), &start).unwrap();
    assert_eq!((report.matched, report.known), (18, 18), "{report:?}");
    assert!((report.radial_k1 - camera.realism.radial_k1).abs() < 0.01, "{report:?}");
    assert!(report.residual_mm < 1.0 && report.background_claimed < 1e-3, "{report:?}");
    assert_eq!(report.learned_colours.len(), 4);
    // The plain scale is centimetres off on this camera; the learned calibration is not.
    let truth = scatter(&ARENA, 9, 0.05, 77).unwrap();
    let frame = render(&camera, &truth, 9, 0).unwrap();
    let plain = Score::of(&truth, &Localizer::new(start).unwrap().decode(&frame).unwrap());
    let score = Score::of(&truth, &Localizer::new(learned.clone()).unwrap().decode(&frame).unwrap());
    assert!(mean_p95(&plain.position_mm).0 > 10.0, "{plain:?}");
    assert_eq!((score.identity_errors, score.missed), (0, 0), "{score:?}");
    assert!(mean_p95(&score.position_mm).1 < 2.5, "{score:?}");
    // The file round-trips, and a broken one is an error.
    let text = learned.to_json();
    assert_eq!(Calibration::from_json(&text).unwrap(), learned);
    assert!(Calibration::from_json(&text[..text.len() / 2]).is_err());
    assert!(Calibration::from_json("{}").is_err());
}

#[test]
fn calibration_needs_four_markers() {
    let camera = camera("clean");
    let markers = vec![pose(0, 0.4, 0.4, 0.0), pose(1, 1.2, 0.8, 0.0), pose(2, 0.4, 0.8, 0.0)];
    let frames = vec![KnownFrame { frame: render(&camera, &markers, 0, 0).unwrap(), markers }];
    assert!(matches!(learn(&frames, &Calibration::spanning(640, 480, ARENA)), Err(localizer::CalibrationError::TooFewMatches(3))));
    assert!(matches!(learn(&[], &Calibration::spanning(640, 480, ARENA)), Err(localizer::CalibrationError::NoFrames)));
}

#[test]
fn rendering_is_a_function_of_seed_poses_and_frame_number() {
    let camera = camera("all");
    let poses = scatter(&ARENA, 5, 0.05, 3).unwrap();
    let a = render(&camera, &poses, 7, 0).unwrap();
    assert_eq!(a, render(&camera, &poses, 7, 0).unwrap());
    assert_ne!(a.pixels(), render(&camera, &poses, 8, 0).unwrap().pixels(), "the noise differs per frame");
    let mut other = camera.clone();
    other.realism.seed += 1;
    assert_ne!(a.pixels(), render(&other, &poses, 7, 0).unwrap().pixels(), "and per seed");
    // Out-of-set ids and non-finite poses are errors, not panics.
    assert!(render(&camera, &[pose(9, 0.5, 0.5, 0.0)], 0, 0).is_err());
    assert!(render(&camera, &[pose(0, f64::NAN, 0.5, 0.0)], 0, 0).is_err());
}

#[test]
fn markers_that_cannot_be_identified_are_listed_with_the_reason() {
    // A (red, yellow) marker of a four-colour set, seen by a decoder of three colours.
    let mut four = camera("clean");
    four.markers = MarkerSet::new(4).unwrap();
    let frame = render(&four, &[pose(3, 0.8, 0.6, 0.0)], 0, 0).unwrap();
    let config = Localizer::new(Calibration::from_camera(&camera("clean"))).unwrap().decode(&frame).unwrap();
    assert!(config.robots.is_empty());
    assert_eq!(config.unidentified.iter().map(|u| u.reason).collect::<Vec<_>>(), [Unidentified::UnknownColour]);
    // Two markers with one id: both listed, neither guessed.
    let config = decode(&camera("clean"), &[pose(2, 0.4, 0.6, 0.0), pose(2, 1.2, 0.6, 1.0), pose(5, 0.8, 0.3, 0.0)], 0);
    assert_eq!(config.robots.iter().map(|r| r.id).collect::<Vec<_>>(), [MarkerId(5)]);
    assert_eq!(config.unidentified.iter().filter(|u| u.reason == Unidentified::DuplicateId).count(), 2);
}
