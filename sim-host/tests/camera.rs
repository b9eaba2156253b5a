//! Formation runs whose robots see only the overhead camera (`Localization::Camera`): STATE and
//! DK converge on a 2 m circle by the default test on the true poses, and a seed renders the
//! same frames.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use coord::formation::convergence::Tolerance;
use coord::formation::localization::Localization;
use coord::formation::node::FormationAlgorithm;
use coord::formation::placement::{place, Placement};
use sim_host::camera::{camera_model, camera_node_tolerance, CameraSettings};
use sim_host::formation::{simulate_formation, simulate_formation_observed, FormationSimulation};

/// Small frames, as the tests' camera: 640x480 at 10 world frames per second.
fn small_camera() -> CameraSettings {
    CameraSettings { width: 640, height: 480, ..CameraSettings::default() }
}

fn camera_run(algorithm: FormationAlgorithm, robots: usize, seed: u64) -> FormationSimulation {
    let starts = place(Placement::Random, robots, 2.0, seed).unwrap();
    let mut setup = FormationSimulation::new(algorithm, starts);
    setup.seed = seed;
    setup.localization = Localization::Camera;
    setup.camera = small_camera();
    let model = camera_model(&setup.camera, &setup.starts, seed).unwrap();
    setup.node_angle_tolerance_rad = camera_node_tolerance(&model, &setup.starts, &setup.tolerance);
    setup
}

fn converge_on_camera_views(robots: usize) {
    for algorithm in [FormationAlgorithm::State, FormationAlgorithm::Dk] {
        let setup = camera_run(algorithm, robots, 3);
        let run = simulate_formation(&setup).unwrap();
        let check = run.check.unwrap();
        let camera = run.camera.unwrap();
        eprintln!(
            "{algorithm:?}: {:?} in {:.1} s, {} activations, check {check:?}, camera {camera:?}",
            run.end,
            run.time_s,
            run.total_activations()
        );
        assert!(run.converged(), "{algorithm:?} ended {:?}", run.end);
        let default = Tolerance::default();
        assert!(check.max_angle_error_rad <= default.angle_rad && check.max_radius_error <= default.radius_fraction);
        assert!(camera.frames > 10, "the robots saw frames");
        assert_eq!(camera.identity_errors, 0, "never a wrong id");
        // Markers that touch while robots pass each other can go unidentified for a frame (they
        // are listed, not guessed); the robot then stays until it is seen again.
        assert!(camera.missed * 100 <= camera.fixes, "{} of {} fixes missed", camera.missed, camera.fixes);
    }
}

#[test]
fn state_and_dk_converge_on_camera_views_with_5_robots() {
    converge_on_camera_views(5);
}

#[test]
fn state_and_dk_converge_on_camera_views_with_9_robots() {
    converge_on_camera_views(9);
}

#[test]
fn a_seed_renders_the_same_frames() {
    let mut setup = camera_run(FormationAlgorithm::Dk, 3, 5);
    setup.max_activations = 6;
    let mut digests = Vec::new();
    for _ in 0..2 {
        let mut frames: Vec<(u64, u64, usize)> = Vec::new();
        simulate_formation_observed(&setup, &mut |shot| {
            let sum =
                shot.frame.pixels().iter().enumerate().fold(0u64, |h, (i, b)| h.wrapping_mul(31).wrapping_add(u64::from(*b) ^ i as u64));
            frames.push((shot.frame.header().sequence, sum, shot.configuration.robots.len()));
        })
        .unwrap();
        digests.push(frames);
    }
    assert!(digests[0].len() > 3);
    assert_eq!(digests[0], digests[1]);
}

#[test]
fn a_team_the_camera_does_not_see_does_not_start() {
    let mut setup = camera_run(FormationAlgorithm::State, 3, 1);
    // A zoomed camera whose frame misses the circle's edge.
    setup.camera.realism = "crop".into();
    setup.camera.width = 64;
    setup.camera.height = 48;
    let err = simulate_formation(&setup).unwrap_err().to_string();
    assert!(err.contains("does not show robots"), "{err}");
}
