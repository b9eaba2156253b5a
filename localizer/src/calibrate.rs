//! The calibration (frame size, pixels to metres, colour model, marker geometry and set), its
//! file format (JSON), and learning it from frames of markers at known poses.
//!
//! Learning ([`learn`]) has three steps:
//! 1. Correspondences: the cyan blobs of every frame (through the starting calibration's colour
//!    table) are matched to the known markers predicted through the starting geometry, mutual
//!    nearest neighbours within half the smallest spacing of the known markers in pixels; a
//!    homography is fitted to the matches and the matching repeated with it (three rounds), so a
//!    starting geometry off by a good part of a marker spacing (a tilted camera seen as a plain
//!    scale) still converges.
//! 2. Geometry: the lens coefficient `k1` that minimises the floor residual of the fitted
//!    homography, by a grid over `[-0.15, 0.15]` in steps of 0.005 and a golden-section search
//!    around the best (with fewer than six matches `k1` stays at its starting value: four
//!    points fit any `k1` exactly), and the homography refitted at that `k1`.
//! 3. Colours: the pixels whose centres fall inside the middle 60% (each way) of each strip of
//!    each known marker are that strip's samples; each colour's Gaussian is fitted to its samples
//!    ([`ColourClassModel::fit`]); colours with too few samples keep their starting model.
//!
//! The report says how many markers matched, the residual, `k1`, which colours were learned and
//! how many background pixels the new table claims.

use serde::{Deserialize, Serialize};

use crate::colour::{Class, ColourClassModel, ColourModel, ColourTable};
use crate::components::{blobs, connect_runs, encode_runs, Runs};
use crate::frame::Frame;
use crate::geometry::{GeometryError, Homography, PixelToFloor, Point2, RadialLens};
use crate::marker::{MarkerColour, MarkerGeometry, MarkerSet, Part};
use crate::render::{Arena, CameraModel, MarkerPose};

/// Everything the decoder needs to know about a camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The frame width it is for.
    pub frame_width: u32,
    /// The frame height it is for.
    pub frame_height: u32,
    /// Pixels to floor metres.
    pub pixel_to_floor: PixelToFloor,
    /// What fills the colour table.
    pub colours: ColourModel,
    /// The markers' dimensions.
    pub marker: MarkerGeometry,
    /// The identity colours in use.
    pub markers: MarkerSet,
}

/// Errors of calibrations.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file is not a calibration.
    #[error("not a calibration file: {0}")]
    Parse(#[from] serde_json::Error),
    /// Fewer than four known markers were found in the frames.
    #[error("only {0} known markers were found in the frames; calibration needs at least four")]
    TooFewMatches(usize),
    /// The matches do not determine a homography.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// A frame's size differs from the others'.
    #[error("frame {index} is {width}x{height}, the first is {first_width}x{first_height}")]
    MixedSizes {
        /// Which frame.
        index: usize,
        /// Its width.
        width: u32,
        /// Its height.
        height: u32,
        /// The first frame's width.
        first_width: u32,
        /// The first frame's height.
        first_height: u32,
    },
    /// No frames.
    #[error("calibration needs at least one frame")]
    NoFrames,
    /// The calibration's contents are unusable.
    #[error("invalid calibration: {0}")]
    Invalid(String),
}

impl Calibration {
    /// The frame spans `arena` exactly, perfect lens, default colours and markers.
    pub fn spanning(width: u32, height: u32, arena: Arena) -> Calibration {
        Calibration {
            frame_width: width,
            frame_height: height,
            pixel_to_floor: PixelToFloor {
                lens: RadialLens::centred(0.0, width, height),
                homography: Homography::spanning(width, height, arena.x0, arena.y0, arena.width_m, arena.height_m),
            },
            colours: ColourModel::default(),
            marker: MarkerGeometry::default(),
            markers: MarkerSet::default(),
        }
    }

    /// What decoding assumes with no calibration given: [`Calibration::spanning`] the default
    /// arena ([`Arena::default_for`]: 2 m wide, square pixels).
    pub fn default_for(width: u32, height: u32) -> Calibration {
        Calibration::spanning(width, height, Arena::default_for(width, height))
    }

    /// The exact geometry of a camera model, default colours: what the world-server hands its
    /// localizer, since it knows its own camera.
    pub fn from_camera(camera: &CameraModel) -> Calibration {
        Calibration {
            frame_width: camera.width,
            frame_height: camera.height,
            pixel_to_floor: camera.pixel_to_floor(),
            colours: ColourModel::default(),
            marker: camera.marker,
            markers: camera.markers,
        }
    }

    /// The calibration as pretty JSON.
    pub fn to_json(&self) -> String {
        // A struct of numbers, strings and vectors always serialises.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Reads a calibration from JSON and checks it.
    ///
    /// # Errors
    /// [`CalibrationError::Parse`] or [`CalibrationError::Invalid`].
    pub fn from_json(text: &str) -> Result<Calibration, CalibrationError> {
        let calibration: Calibration = serde_json::from_str(text)?;
        calibration.colours.validate().map_err(|e| CalibrationError::Invalid(e.to_string()))?;
        crate::frame::frame_len(calibration.frame_width, calibration.frame_height).map_err(|e| CalibrationError::Invalid(e.to_string()))?;
        if calibration.pixel_to_floor.homography.inverse().is_none() {
            return Err(CalibrationError::Invalid("the homography is singular".into()));
        }
        Ok(calibration)
    }

    /// Floor metres to frame pixels (the inverse of the calibration's map).
    pub fn floor_to_pixel(&self, p: Point2) -> Option<Point2> {
        let inverse = self.pixel_to_floor.homography.inverse()?;
        inverse.apply(p).map(|q| self.pixel_to_floor.lens.distort(q))
    }
}

/// What [`learn`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationReport {
    /// Known markers matched to a cyan blob, over all frames.
    pub matched: usize,
    /// Known markers in the frames.
    pub known: usize,
    /// Root mean square distance between the known centres and the mapped cyan centroids, mm.
    pub residual_mm: f64,
    /// The lens coefficient chosen.
    pub radial_k1: f64,
    /// The colours whose model was learned (the others kept their starting model).
    pub learned_colours: Vec<MarkerColour>,
    /// The fraction of sampled background pixels (away from every marker) the new table puts in
    /// a marker colour.
    pub background_claimed: f64,
}

/// One frame of markers at known poses.
#[derive(Debug, Clone)]
pub struct KnownFrame {
    /// The frame.
    pub frame: Frame,
    /// The markers in it.
    pub markers: Vec<MarkerPose>,
}

/// Cyan centroids (pixels, at least 4 pixels big) of a frame under a colour table.
fn cyan_centroids(table: &ColourTable, frame: &Frame) -> Vec<Point2> {
    let mut runs = Runs::default();
    encode_runs(table, frame.as_ref(), &mut runs);
    connect_runs(&mut runs);
    let mut found = Vec::new();
    blobs(&mut runs, 4, &mut found);
    found.iter().filter(|b| b.class == Class::CYAN).map(|b| b.centroid).collect()
}

/// Mutual nearest neighbours between predicted and found pixels within `gate`.
fn match_points(predicted: &[Point2], found: &[Point2], gate: f64) -> Vec<(usize, usize)> {
    let dist = |a: Point2, b: Point2| (a.0 - b.0).hypot(a.1 - b.1);
    let nearest = |p: Point2, among: &[Point2]| {
        among.iter().enumerate().map(|(i, &q)| (dist(p, q), i)).min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
    };
    let mut out = Vec::new();
    for (i, &p) in predicted.iter().enumerate() {
        let Some((d, j)) = nearest(p, found) else { continue };
        if d <= gate && nearest(found[j], predicted).map(|(_, back)| back) == Some(i) {
            out.push((i, j));
        }
    }
    out
}

/// The homography from undistorted pixels to floor for `k1`, and its RMS floor residual.
fn fit_at(k1: f64, width: u32, height: u32, pairs: &[(Point2, Point2)]) -> Result<(PixelToFloor, f64), GeometryError> {
    let lens = RadialLens::centred(k1, width, height);
    let undistorted: Vec<(Point2, Point2)> = pairs.iter().map(|&(px, floor)| (lens.undistort(px), floor)).collect();
    let homography = Homography::fit(&undistorted)?;
    let map = PixelToFloor { lens, homography };
    let mut sum = 0.0;
    for &(px, floor) in pairs {
        let q = map.map(px).ok_or(GeometryError::Degenerate)?;
        sum += (q.0 - floor.0).powi(2) + (q.1 - floor.1).powi(2);
    }
    Ok((map, (sum / pairs.len() as f64).sqrt()))
}

/// Learns a calibration from frames of known markers, starting from `initial` (its geometry to
/// find the markers, its colour model to see them, its marker geometry and set kept).
///
/// # Errors
/// [`CalibrationError`] for no frames, frames of different sizes, fewer than four markers found.
pub fn learn(frames: &[KnownFrame], initial: &Calibration) -> Result<(Calibration, CalibrationReport), CalibrationError> {
    let first = frames.first().ok_or(CalibrationError::NoFrames)?;
    let (width, height) = (first.frame.width(), first.frame.height());
    for (index, known) in frames.iter().enumerate() {
        if (known.frame.width(), known.frame.height()) != (width, height) {
            return Err(CalibrationError::MixedSizes {
                index,
                width: known.frame.width(),
                height: known.frame.height(),
                first_width: width,
                first_height: height,
            });
        }
    }
    let start_table = ColourTable::build(&initial.colours);
    let found: Vec<Vec<Point2>> = frames.iter().map(|k| cyan_centroids(&start_table, &k.frame)).collect();
    let known: usize = frames.iter().map(|k| k.markers.len()).sum();

    // Step 1: correspondences, refined with the fitted map.
    let mut current = Calibration { frame_width: width, frame_height: height, ..initial.clone() };
    if (initial.frame_width, initial.frame_height) != (width, height) {
        current.pixel_to_floor = Calibration::default_for(width, height).pixel_to_floor;
    }
    let mut pairs: Vec<(Point2, Point2)> = Vec::new();
    for _round in 0..3 {
        pairs.clear();
        for (k, frame) in frames.iter().enumerate() {
            let predicted: Vec<Point2> =
                frame.markers.iter().map(|m| current.floor_to_pixel((m.x_m, m.y_m)).unwrap_or((f64::MAX, f64::MAX))).collect();
            let mut spacing = f64::MAX;
            for (i, a) in predicted.iter().enumerate() {
                for b in &predicted[i + 1..] {
                    spacing = spacing.min((a.0 - b.0).hypot(a.1 - b.1));
                }
            }
            let gate = if spacing == f64::MAX { f64::from(width.max(height)) / 4.0 } else { (spacing / 2.0).max(3.0) };
            for (i, j) in match_points(&predicted, &found[k], gate) {
                pairs.push((found[k][j], (frame.markers[i].x_m, frame.markers[i].y_m)));
            }
        }
        if pairs.len() < 4 {
            return Err(CalibrationError::TooFewMatches(pairs.len()));
        }
        current.pixel_to_floor = fit_at(current.pixel_to_floor.lens.k1, width, height, &pairs)?.0;
    }

    // Step 2: the lens coefficient.
    let mut k1 = current.pixel_to_floor.lens.k1;
    if pairs.len() >= 6 {
        let residual = |k: f64| fit_at(k, width, height, &pairs).map_or(f64::MAX, |(_, r)| r);
        let mut best = (residual(k1), k1);
        for step in -30..=30 {
            let k = f64::from(step) * 0.005;
            let r = residual(k);
            if r < best.0 {
                best = (r, k);
            }
        }
        // Golden section on the bracket around the best grid point.
        let (mut lo, mut hi) = (best.1 - 0.005, best.1 + 0.005);
        let phi = (5f64.sqrt() - 1.0) / 2.0;
        for _ in 0..30 {
            let (a, b) = (hi - phi * (hi - lo), lo + phi * (hi - lo));
            if residual(a) < residual(b) {
                hi = b;
            } else {
                lo = a;
            }
        }
        k1 = (lo + hi) / 2.0;
    }
    let (map, residual) = fit_at(k1, width, height, &pairs)?;
    current.pixel_to_floor = map;

    // Step 3: colours.
    let set = &current.markers;
    let geometry = current.marker;
    let mut samples: Vec<(MarkerColour, Vec<[u8; 3]>)> =
        std::iter::once(MarkerColour::Cyan).chain(set.identity_colours().iter().copied()).map(|c| (c, Vec::new())).collect();
    let mut far_from_markers = Vec::new();
    for known_frame in frames {
        let pixels = known_frame.frame.pixels();
        let w = width as usize;
        let mut near = vec![false; pixels.len() / 3];
        for pose in &known_frame.markers {
            let Ok((large, small)) = set.colours_of(pose.id) else { continue };
            let Some(centre) = current.floor_to_pixel((pose.x_m, pose.y_m)) else { continue };
            // A pixel box comfortably larger than the card.
            let reach =
                current.floor_to_pixel((pose.x_m + 2.0 * geometry.radius(), pose.y_m)).map_or(50.0, |p| (p.0 - centre.0).abs() + 3.0);
            let (x0, x1) = ((centre.0 - reach).max(0.0) as usize, ((centre.0 + reach).max(0.0) as usize).min(w));
            let (y0, y1) = ((centre.1 - reach).max(0.0) as usize, ((centre.1 + reach).max(0.0) as usize).min(height as usize));
            let (sin, cos) = pose.heading_rad.sin_cos();
            for y in y0..y1 {
                for x in x0..x1 {
                    near[y * w + x] = true;
                    let Some((fx, fy)) = current.pixel_to_floor.map((x as f64 + 0.5, y as f64 + 0.5)) else { continue };
                    let (dx, dy) = (fx - pose.x_m, fy - pose.y_m);
                    let (mx, my) = (cos * dx + sin * dy, -sin * dx + cos * dy);
                    let inner = |strip: &crate::marker::Strip| {
                        let half_len = (strip.x_max - strip.x_min) / 2.0;
                        (mx - strip.centre_x()).abs() < 0.6 * half_len && my.abs() < 0.6 * strip.half_width
                    };
                    let part = if inner(&geometry.cyan) {
                        Part::Cyan
                    } else if inner(&geometry.large) {
                        Part::Large
                    } else if inner(&geometry.small) {
                        Part::Small
                    } else {
                        continue;
                    };
                    let colour = match part {
                        Part::Cyan => MarkerColour::Cyan,
                        Part::Large => large,
                        Part::Small => small,
                    };
                    let i = (y * w + x) * 3;
                    if let Some((_, list)) = samples.iter_mut().find(|(c, _)| *c == colour) {
                        list.push([pixels[i], pixels[i + 1], pixels[i + 2]]);
                    }
                }
            }
        }
        // Every 7th background pixel, for the report.
        for (k, is_near) in near.iter().enumerate().step_by(7) {
            if !is_near {
                far_from_markers.push([pixels[3 * k], pixels[3 * k + 1], pixels[3 * k + 2]]);
            }
        }
    }
    let mut learned_colours = Vec::new();
    for (colour, list) in &samples {
        if let Ok(model) = ColourClassModel::fit(*colour, list) {
            learned_colours.push(*colour);
            match current.colours.classes.iter_mut().find(|c| c.colour == *colour) {
                Some(slot) => *slot = model,
                None => current.colours.classes.push(model),
            }
        }
    }
    let table = ColourTable::build(&current.colours);
    let claimed = far_from_markers.iter().filter(|p| table.class(p[0], p[1], p[2]) != 0).count();
    let report = CalibrationReport {
        matched: pairs.len(),
        known,
        residual_mm: residual * 1000.0,
        radial_k1: k1,
        learned_colours,
        background_claimed: if far_from_markers.is_empty() { 0.0 } else { claimed as f64 / far_from_markers.len() as f64 },
    };
    Ok((current, report))
}
