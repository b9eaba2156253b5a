//! The overhead camera of a formation run with `--localization camera` (thesis 3.6.1): a camera
//! model looking at the floor, and the simulated host's use of it (render the true poses at the
//! frame rate of world time, decode, hand the decoded configuration to the robots).
//!
//! The camera sees the square around the starts' smallest enclosing circle with
//! [`CAMERA_MARGIN_M`] on every side (STATE and DK keep every robot inside that circle), widened
//! to the frame's aspect so pixels are square, and centred on the circle. Rank `r` wears marker
//! id `r`, with as many identity colours as the team needs ([`MarkerSet::for_robots`]).
//!
//! The world-server uses [`camera_model`] too, so a live fleet's frames are the simulated
//! host's frames for the same poses.

use coord::formation::geometry::{smallest_enclosing_circle, Point};
use coord::formation::node::RobotId;
use localizer::{Arena, CameraModel, Configuration, Frame, MarkerId, MarkerPose, MarkerSet, Realism};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Room the camera sees beyond the starts' enclosing circle, metres: a body's radius (35 mm)
/// and its marker card with room to spare, so a robot on the circle is never at the frame's edge.
pub const CAMERA_MARGIN_M: f64 = 0.15;

/// Default frame width of camera runs, pixels.
pub const DEFAULT_WIDTH: u32 = 960;
/// Default frame height of camera runs, pixels.
pub const DEFAULT_HEIGHT: u32 = 720;
/// Default frames per world second.
pub const DEFAULT_FPS: f64 = 10.0;
/// Default age limit of a configuration, in world seconds (ten frames at the default rate).
pub const DEFAULT_MAX_AGE_S: f64 = 1.0;

/// The camera of a camera run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraSettings {
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Frames per second of world time.
    pub fps: f64,
    /// The realism preset's name ([`Realism::PRESETS`]), `clean` by default.
    pub realism: String,
    /// A configuration older than this (world seconds) is stale (see
    /// `coord::formation::localization`).
    pub max_age_s: f64,
}

impl Default for CameraSettings {
    fn default() -> Self {
        CameraSettings {
            width: DEFAULT_WIDTH,
            height: DEFAULT_HEIGHT,
            fps: DEFAULT_FPS,
            realism: "clean".into(),
            max_age_s: DEFAULT_MAX_AGE_S,
        }
    }
}

/// Why a camera cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// A setting is out of range.
    #[error("invalid camera: {0}")]
    Invalid(String),
    /// More robots than markers.
    #[error("{0} robots need more marker colours than the marker set has")]
    TooManyRobots(usize),
    /// The camera does not see the whole team at the start (rule 1 of
    /// `coord::formation::localization`: a team starts on a configuration that shows everyone).
    #[error("the camera's first frame does not show robots {0:?}")]
    NotSeen(Vec<u16>),
    /// Rendering or decoding failed.
    #[error("camera: {0}")]
    Localizer(String),
}

impl CameraSettings {
    /// The frame period in world milliseconds (at least 1).
    pub fn period_ms(&self) -> u64 {
        ((1000.0 / self.fps).round() as u64).max(1)
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// [`CameraError::Invalid`] naming the setting.
    pub fn validate(&self) -> Result<(), CameraError> {
        localizer::frame::frame_len(self.width, self.height).map_err(|e| CameraError::Invalid(e.to_string()))?;
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 1000.0) {
            return Err(CameraError::Invalid(format!("camera_fps {} must be in (0, 1000]", self.fps)));
        }
        if Realism::preset(&self.realism, 0).is_none() {
            return Err(CameraError::Invalid(format!(
                "unknown camera_realism {:?}: expected one of {}",
                self.realism,
                Realism::PRESETS.join(", ")
            )));
        }
        if !(self.max_age_s.is_finite() && self.max_age_s > 0.0) {
            return Err(CameraError::Invalid(format!("camera_max_age_s {} must be positive", self.max_age_s)));
        }
        Ok(())
    }
}

/// The camera model of `settings` over the floor of `starts`, its realism seeded by `seed`.
///
/// # Errors
/// Invalid settings, or more robots than marker ids.
pub fn camera_model(settings: &CameraSettings, starts: &[(RobotId, Point)], seed: u64) -> Result<CameraModel, CameraError> {
    settings.validate()?;
    let points: Vec<Point> = starts.iter().map(|(_, p)| *p).collect();
    let sec = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(0))
        .map_err(|_| CameraError::Invalid("a camera needs at least one robot".into()))?;
    let half = sec.radius + CAMERA_MARGIN_M;
    let aspect = f64::from(settings.width) / f64::from(settings.height);
    // The square around the circle, widened along the frame's longer side.
    let (width_m, height_m) = if aspect >= 1.0 { (2.0 * half * aspect, 2.0 * half) } else { (2.0 * half, 2.0 * half / aspect) };
    let arena = Arena { x0: sec.center.x - width_m / 2.0, y0: sec.center.y - height_m / 2.0, width_m, height_m };
    let top = starts.iter().map(|(id, _)| usize::from(id.0) + 1).max().unwrap_or(0);
    let mut model = CameraModel::new(settings.width, settings.height, arena);
    model.markers = MarkerSet::for_robots(top).map_err(|_| CameraError::TooManyRobots(top))?;
    // Checked in `validate`.
    model.realism = Realism::preset(&settings.realism, seed).unwrap_or_default();
    Ok(model)
}

/// Robot `id`'s marker: rank `r` wears id `r`.
pub fn marker_of(id: RobotId, position: Point, heading_rad: f64) -> MarkerPose {
    MarkerPose { id: MarkerId(u32::from(id.0)), x_m: position.x, y_m: position.y, heading_rad }
}

/// The robots of a decoded configuration as a CSC in the world's frame, by id (markers outside
/// the team's id range are not robots of the team and are left out).
pub fn configuration_csc(configuration: &Configuration) -> Vec<(RobotId, Point)> {
    configuration
        .robots
        .iter()
        .filter_map(|fix| Some((coord::coverage::Rank(u16::try_from(fix.id.0).ok()?), Point::new(fix.x_m, fix.y_m))))
        .collect()
}

/// A frame the simulated camera took: what was rendered, the poses it shows, what was decoded.
#[derive(Debug)]
pub struct Shot<'a> {
    /// The frame.
    pub frame: &'a Frame,
    /// The true poses rendered.
    pub truth: &'a [MarkerPose],
    /// The decoded configuration.
    pub configuration: &'a Configuration,
}

/// What the camera did during a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraStats {
    /// Frames rendered and decoded.
    pub frames: u64,
    /// Robot fixes compared with the truth (decoded under the right id), over all frames.
    pub fixes: u64,
    /// The mean distance of a decoded position from the true one, mm.
    pub mean_position_error_mm: f64,
    /// The largest distance of a decoded position from the true one, mm.
    pub max_position_error_mm: f64,
    /// The largest heading error, degrees.
    pub max_heading_error_deg: f64,
    /// Robots of the team not decoded under their id, summed over frames.
    pub missed: u64,
    /// Markers listed as unidentified, summed over frames.
    pub unidentified: u64,
    /// Decoded robots nearer another robot's true position than their own, summed over frames.
    pub identity_errors: u64,
}

impl CameraStats {
    /// Adds one frame's comparison of `configuration` with `truth`.
    pub fn add(&mut self, truth: &[MarkerPose], configuration: &Configuration) {
        let score = localizer::scenario::Score::of(truth, configuration);
        let sum = self.mean_position_error_mm * self.fixes as f64 + score.position_mm.iter().sum::<f64>();
        self.frames += 1;
        self.fixes += score.position_mm.len() as u64;
        if self.fixes > 0 {
            self.mean_position_error_mm = sum / self.fixes as f64;
        }
        self.max_position_error_mm = score.position_mm.iter().copied().fold(self.max_position_error_mm, f64::max);
        self.max_heading_error_deg = score.heading_deg.iter().copied().fold(self.max_heading_error_deg, f64::max);
        self.missed += score.missed as u64;
        self.unidentified += score.unidentified as u64;
        self.identity_errors += score.identity_errors as u64;
    }
}

/// The nodes' angle tolerance for a camera run: the default for the team
/// ([`crate::formation::default_node_tolerance`]), raised to half a pixel over the circle's
/// radius (the decoder's position error on clean frames is at most 0.45 px: 2.1 mm at 4.8 mm
/// per pixel in `tests/camera.rs`, docs/results/localizer.md), but never above the convergence
/// test's angle tolerance over the team, the bound that keeps errors along the ring from adding
/// up past the test. Below the camera's error a robot would chase its own measurement noise.
pub fn camera_node_tolerance(
    model: &CameraModel,
    starts: &[(RobotId, Point)],
    tolerance: &coord::formation::convergence::Tolerance,
) -> f64 {
    let robots = starts.len().max(1);
    let default = crate::formation::default_node_tolerance(robots, tolerance);
    let points: Vec<Point> = starts.iter().map(|(_, p)| *p).collect();
    let radius = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(0)).map(|c| c.radius).unwrap_or(0.0);
    if radius <= 0.0 {
        return default;
    }
    let pixel_m = model.arena.height_m / f64::from(model.height);
    default.max(0.5 * pixel_m / radius).min(tolerance.angle_rad / robots as f64).max(default)
}
