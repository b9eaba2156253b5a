//! The camera model: an overhead frame of the arena with every robot's marker at its pose, and
//! the imperfections of a real camera as seeded, deterministic switches.
//!
//! This is what the world-server will publish in place of exact poses (the design card's world
//! "plays the overhead-camera localizer"), and what the tests and the accuracy figures decode.
//! The geometry, floor to frame: the floor rectangle maps onto the frame by the spanning map of
//! [`Homography::spanning`]; a tilted camera rotates about its centre (the induced homography
//! `K R K⁻¹` of a pinhole with a 60° horizontal field of view), after which the arena is scaled
//! back into the frame; `zoom` above 1 enlarges the picture about the frame's centre so the edges
//! of the arena, and markers on them, fall out of frame; finally the lens bends the ideal pixel
//! radially ([`RadialLens`]). Markers are drawn by 4x4 supersampling of each pixel their card can
//! touch. Then, in this order: uneven lighting (a gain from 1 down to `1 − lighting`: half a
//! linear gradient in a direction drawn from the seed, half vignetting), Gaussian blur (of the
//! marker boxes only: see `blur_markers`), Gaussian sensor noise, rounding to RGB8.
//!
//! Randomness: the lighting direction comes from `ChaCha8Rng::seed_from_u64(seed)` (the same for
//! every frame of a camera, as a lamp does not move), the noise from the same seed on stream
//! `sequence + 1`, so a frame is a function of (camera, poses, sequence) and nothing else.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::frame::{frame_len, Frame, FrameError, FrameHeader};
use crate::geometry::{Homography, PixelToFloor, Point2, RadialLens};
use crate::marker::{MarkerColour, MarkerError, MarkerGeometry, MarkerId, MarkerSet, Part, CARD_RGB};

/// The floor rectangle the camera is set up to see, in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Arena {
    /// The smallest x.
    pub x0: f64,
    /// The smallest y.
    pub y0: f64,
    /// Its extent along x.
    pub width_m: f64,
    /// Its extent along y.
    pub height_m: f64,
}

impl Arena {
    /// The arena assumed when no calibration is given: 2 m wide from the origin, as tall as the
    /// frame's aspect makes it (so pixels are square): 2 m x 1.5 m for a 640x480 frame, 3.1 mm
    /// per pixel.
    pub fn default_for(width: u32, height: u32) -> Arena {
        let width_m = 2.0;
        Arena { x0: 0.0, y0: 0.0, width_m, height_m: width_m * f64::from(height) / f64::from(width) }
    }
}

/// The camera's imperfections. All zero (and `zoom` 1) is a perfect camera looking straight
/// down at an evenly lit arena that fills the frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Realism {
    /// Seeds the lighting direction and, per frame, the noise.
    pub seed: u64,
    /// Standard deviation of the sensor noise, in 8-bit levels, per channel and pixel.
    pub noise_sigma: f64,
    /// Standard deviation of the Gaussian blur, in pixels (defocus, motion).
    pub blur_sigma_px: f64,
    /// Depth of the uneven lighting: the darkest spot gets `1 − lighting` of the light (0 to 0.9).
    pub lighting: f64,
    /// How far the camera is pitched away from looking straight down, in degrees.
    pub tilt_deg: f64,
    /// Radial lens distortion coefficient ([`RadialLens::k1`]; negative is barrel).
    pub radial_k1: f64,
    /// Magnification about the frame centre; above 1 the arena's edges are out of frame.
    pub zoom: f64,
}

impl Default for Realism {
    fn default() -> Self {
        Realism { seed: 0, noise_sigma: 0.0, blur_sigma_px: 0.0, lighting: 0.0, tilt_deg: 0.0, radial_k1: 0.0, zoom: 1.0 }
    }
}

impl Realism {
    /// The named settings the tests and docs/results/localizer.md report, each alone, and
    /// `all` of them at once: `clean`, `noise` (σ = 6 levels), `blur` (σ = 1 px), `lighting`
    /// (0.4), `tilt` (10°), `lens` (k1 = −0.05), `crop` (zoom 1.08), `all`.
    pub fn preset(name: &str, seed: u64) -> Option<Realism> {
        let base = Realism { seed, ..Realism::default() };
        Some(match name {
            "clean" => base,
            "noise" => Realism { noise_sigma: 6.0, ..base },
            "blur" => Realism { blur_sigma_px: 1.0, ..base },
            "lighting" => Realism { lighting: 0.4, ..base },
            "tilt" => Realism { tilt_deg: 10.0, ..base },
            "lens" => Realism { radial_k1: -0.05, ..base },
            "crop" => Realism { zoom: 1.08, ..base },
            "all" => Realism { noise_sigma: 6.0, blur_sigma_px: 1.0, lighting: 0.4, tilt_deg: 10.0, radial_k1: -0.05, zoom: 1.0, seed },
            _ => return None,
        })
    }

    /// The names [`Realism::preset`] knows.
    pub const PRESETS: [&'static str; 8] = ["clean", "noise", "blur", "lighting", "tilt", "lens", "crop", "all"];
}

/// A marker on the floor: who wears it and where it is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MarkerPose {
    /// The marker's id.
    pub id: MarkerId,
    /// The robot's centre, metres.
    pub x_m: f64,
    /// The robot's centre, metres.
    pub y_m: f64,
    /// The direction it faces, radians counter-clockwise from the floor's x axis.
    pub heading_rad: f64,
}

/// `--save-frames`: the two files one rendered frame is saved as, `(name, bytes)`:
/// `frame-SEQUENCE.png` (the pixels) and `frame-SEQUENCE.json` (`{frame, capture_time_ns,
/// robots}`, the true poses it shows). One format for the simulated host and the world-server;
/// writing them is the caller's business.
///
/// # Errors
/// The PNG could not be encoded.
pub fn saved_frame_files(frame: &crate::Frame, truth: &[MarkerPose]) -> Result<[(String, Vec<u8>); 2], crate::FrameError> {
    let header = frame.header();
    let stem = format!("frame-{:06}", header.sequence);
    let png = frame.to_png()?;
    let json = serde_json::to_vec_pretty(&serde_json::json!({
        "frame": header.sequence,
        "capture_time_ns": header.capture_time_ns,
        "robots": truth,
    }))
    // Writing a `serde_json::Value` into memory cannot fail.
    .unwrap_or_default();
    Ok([(format!("{stem}.png"), png), (format!("{stem}.json"), json)])
}

/// Errors of rendering.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A marker id outside the marker set.
    #[error(transparent)]
    Marker(#[from] MarkerError),
    /// A bad frame size.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// A pose or a camera parameter is not finite or out of its range.
    #[error("invalid camera or pose: {0}")]
    Invalid(&'static str),
}

/// Everything that decides what a frame looks like.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// The floor rectangle the frame is set up to span.
    pub arena: Arena,
    /// The imperfections.
    pub realism: Realism,
    /// The markers' dimensions.
    pub marker: MarkerGeometry,
    /// The identity colours in use.
    pub markers: MarkerSet,
    /// The floor's colour (a light grey linoleum).
    pub floor_rgb: [u8; 3],
}

/// The horizontal field of view of the pinhole the tilt is modelled with.
const FIELD_OF_VIEW_DEG: f64 = 60.0;

/// Supersampling per pixel side when drawing markers (16 samples per pixel).
const SUPERSAMPLE: usize = 4;

impl CameraModel {
    /// A perfect camera whose `width x height` frame spans `arena`, default markers (three
    /// identity colours).
    pub fn new(width: u32, height: u32, arena: Arena) -> CameraModel {
        CameraModel {
            width,
            height,
            arena,
            realism: Realism::default(),
            marker: MarkerGeometry::default(),
            markers: MarkerSet::default(),
            floor_rgb: [140, 140, 135],
        }
    }

    fn validate(&self) -> Result<(), RenderError> {
        frame_len(self.width, self.height)?;
        let a = &self.arena;
        if !(a.x0.is_finite() && a.y0.is_finite() && a.width_m > 0.0 && a.height_m > 0.0 && a.width_m.is_finite() && a.height_m.is_finite())
        {
            return Err(RenderError::Invalid("the arena must be finite with a positive size"));
        }
        let r = &self.realism;
        let ok = r.noise_sigma.is_finite()
            && r.noise_sigma >= 0.0
            && r.blur_sigma_px.is_finite()
            && r.blur_sigma_px >= 0.0
            && (0.0..=0.9).contains(&r.lighting)
            && r.tilt_deg.abs() <= 30.0
            && r.radial_k1.abs() <= 0.2
            && r.zoom.is_finite()
            && r.zoom >= 0.5
            && r.zoom <= 4.0;
        if !ok {
            return Err(RenderError::Invalid(
                "realism out of range (noise, blur >= 0; lighting 0 to 0.9; |tilt| <= 30°; |k1| <= 0.2; zoom 0.5 to 4)",
            ));
        }
        Ok(())
    }

    /// Floor metres to ideal (undistorted) pixels.
    pub fn floor_to_ideal(&self) -> Homography {
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let a = &self.arena;
        let spanning = Homography::spanning(self.width, self.height, a.x0, a.y0, a.width_m, a.height_m);
        // The spanning map is a positive scale per axis, so it is invertible.
        let straight = spanning.inverse().unwrap_or(Homography::IDENTITY);
        let f = w / (2.0 * (FIELD_OF_VIEW_DEG.to_radians() / 2.0).tan());
        let (cx, cy) = (w / 2.0, h / 2.0);
        let t = self.realism.tilt_deg.to_radians();
        // K R K⁻¹ for a rotation about the camera's horizontal axis, written out.
        let k = Homography([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]]);
        let k_inv = Homography([[1.0 / f, 0.0, -cx / f], [0.0, 1.0 / f, -cy / f], [0.0, 0.0, 1.0]]);
        let rotation = Homography([[1.0, 0.0, 0.0], [0.0, t.cos(), -t.sin()], [0.0, t.sin(), t.cos()]]);
        let tilted = k.after(&rotation.after(&k_inv)).after(&straight);
        // Fit the tilted arena's bounding box back into the frame, centred, then zoom.
        let corners = [(a.x0, a.y0), (a.x0 + a.width_m, a.y0), (a.x0, a.y0 + a.height_m), (a.x0 + a.width_m, a.y0 + a.height_m)];
        let projected: Vec<Point2> = corners.iter().filter_map(|&c| tilted.apply(c)).collect();
        let (min_x, max_x) = projected.iter().fold((f64::MAX, f64::MIN), |m, p| (m.0.min(p.0), m.1.max(p.0)));
        let (min_y, max_y) = projected.iter().fold((f64::MAX, f64::MIN), |m, p| (m.0.min(p.1), m.1.max(p.1)));
        let s = (w / (max_x - min_x)).min(h / (max_y - min_y)) * self.realism.zoom;
        let (mx, my) = ((min_x + max_x) / 2.0, (min_y + max_y) / 2.0);
        let fit = Homography([[s, 0.0, cx - s * mx], [0.0, s, cy - s * my], [0.0, 0.0, 1.0]]);
        fit.after(&tilted)
    }

    /// The lens.
    pub fn lens(&self) -> RadialLens {
        RadialLens::centred(self.realism.radial_k1, self.width, self.height)
    }

    /// Frame pixels to floor metres, exactly as this camera makes them: the calibration a
    /// perfect calibration procedure would find.
    pub fn pixel_to_floor(&self) -> PixelToFloor {
        let homography = self.floor_to_ideal().inverse().unwrap_or(Homography::IDENTITY);
        PixelToFloor { lens: self.lens(), homography }
    }

    /// Where a floor point appears in the frame (pixels, after the lens).
    pub fn project(&self, p: Point2) -> Option<Point2> {
        self.floor_to_ideal().apply(p).map(|q| self.lens().distort(q))
    }
}

/// Renders the frame `sequence`, captured at `capture_time_ns`, of `markers` seen by `camera`.
///
/// # Errors
/// [`RenderError`] for an id outside the camera's marker set, a non-finite pose, a bad frame
/// size or realism out of range.
pub fn render(camera: &CameraModel, markers: &[MarkerPose], sequence: u64, capture_time_ns: u64) -> Result<Frame, RenderError> {
    let mut frame = Frame::black(FrameHeader { sequence, capture_time_ns, width: camera.width, height: camera.height, wall_time_ns: 0 })?;
    render_into(camera, markers, &mut frame)?;
    Ok(frame)
}

/// [`render`] into an existing frame of the camera's size, keeping its header's stamp (for a
/// shared-memory sample that is loaned, filled and sent).
///
/// # Errors
/// As [`render`], and [`RenderError::Invalid`] when the frame's size is not the camera's.
pub fn render_into(camera: &CameraModel, markers: &[MarkerPose], frame: &mut Frame) -> Result<(), RenderError> {
    camera.validate()?;
    if frame.width() != camera.width || frame.height() != camera.height {
        return Err(RenderError::Invalid("the frame's size is not the camera's"));
    }
    let parts: Vec<(MarkerPose, [[f64; 3]; 3])> = markers
        .iter()
        .map(|pose| {
            if !(pose.x_m.is_finite() && pose.y_m.is_finite() && pose.heading_rad.is_finite()) {
                return Err(RenderError::Invalid("a marker pose is not finite"));
            }
            let (large, small) = camera.markers.colours_of(pose.id)?;
            let rgb = |c: MarkerColour| c.rgb().map(f64::from);
            Ok((*pose, [rgb(MarkerColour::Cyan), rgb(large), rgb(small)]))
        })
        .collect::<Result<_, RenderError>>()?;

    let (w, h) = (camera.width as usize, camera.height as usize);
    let floor = camera.floor_rgb.map(f64::from);
    let mut image = vec![0f32; w * h * 3];
    for px in image.chunks_exact_mut(3) {
        px.copy_from_slice(&floor.map(|v| v as f32));
    }
    let to_ideal = camera.floor_to_ideal();
    let to_floor = to_ideal.inverse().ok_or(RenderError::Invalid("the camera's homography is singular"))?;
    let lens = camera.lens();
    let card = CARD_RGB.map(f64::from);
    let geometry = &camera.marker;
    // The pixel boxes markers were drawn in: the only places with edges to blur.
    let mut drawn: Vec<(usize, usize, usize, usize)> = Vec::with_capacity(parts.len());
    for (pose, colours) in &parts {
        let (sin, cos) = pose.heading_rad.sin_cos();
        // The card's corners bound its pixels (the lens bends edges by well under the margin).
        let r = geometry.radius();
        let mut bbox = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for (dx, dy) in [(-r, -r), (r, -r), (-r, r), (r, r)] {
            if let Some(p) = camera.project((pose.x_m + dx, pose.y_m + dy)) {
                bbox = (bbox.0.min(p.0), bbox.1.min(p.1), bbox.2.max(p.0), bbox.3.max(p.1));
            }
        }
        let clamp = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
        let (x0, y0) = (clamp(bbox.0.floor() - 2.0, w), clamp(bbox.1.floor() - 2.0, h));
        let (x1, y1) = (clamp(bbox.2.ceil() + 2.0, w), clamp(bbox.3.ceil() + 2.0, h));
        if x0 < x1 && y0 < y1 {
            drawn.push((x0, y0, x1, y1));
        }
        for py in y0..y1 {
            for px in x0..x1 {
                let mut sum = [0.0; 3];
                let mut on_card = 0usize;
                for sy in 0..SUPERSAMPLE {
                    for sx in 0..SUPERSAMPLE {
                        let sub = (px as f64 + (sx as f64 + 0.5) / SUPERSAMPLE as f64, py as f64 + (sy as f64 + 0.5) / SUPERSAMPLE as f64);
                        let Some((fx, fy)) = to_floor.apply(lens.undistort(sub)) else { continue };
                        let (dx, dy) = (fx - pose.x_m, fy - pose.y_m);
                        // Into the marker's frame: rotate by -heading.
                        let (mx, my) = (cos * dx + sin * dy, -sin * dx + cos * dy);
                        let Some(part) = geometry.part_at(mx, my) else { continue };
                        let rgb = match part {
                            None => card,
                            Some(Part::Cyan) => colours[0],
                            Some(Part::Large) => colours[1],
                            Some(Part::Small) => colours[2],
                        };
                        on_card += 1;
                        for c in 0..3 {
                            sum[c] += rgb[c];
                        }
                    }
                }
                if on_card > 0 {
                    let n = (SUPERSAMPLE * SUPERSAMPLE) as f64;
                    let i = (py * w + px) * 3;
                    for c in 0..3 {
                        let off = f64::from(image[i + c]) * (1.0 - on_card as f64 / n);
                        image[i + c] = (off + sum[c] / n) as f32;
                    }
                }
            }
        }
    }

    let realism = &camera.realism;
    if realism.lighting > 0.0 {
        let angle = ChaCha8Rng::seed_from_u64(realism.seed).random_range(0.0..std::f64::consts::TAU);
        let (dir_x, dir_y) = (angle.cos(), angle.sin());
        for py in 0..h {
            for px in 0..w {
                let u = 2.0 * (px as f64 + 0.5) / w as f64 - 1.0;
                let v = 2.0 * (py as f64 + 0.5) / h as f64 - 1.0;
                // Both terms lie in [0, 1]: the gradient along the drawn direction and the
                // vignetting by squared distance from the centre.
                let gradient = (1.0 + (u * dir_x + v * dir_y) / std::f64::consts::SQRT_2) / 2.0;
                let vignette = (u * u + v * v) / 2.0;
                let gain = (1.0 - realism.lighting * (gradient + vignette) / 2.0) as f32;
                let i = (py * w + px) * 3;
                for value in &mut image[i..i + 3] {
                    *value *= gain;
                }
            }
        }
    }
    if realism.blur_sigma_px > 0.0 {
        image = blur_markers(image, camera.width, camera.height, &drawn, realism.blur_sigma_px)?;
    }
    let sequence = frame.header().sequence;
    let pixels = frame.pixels_mut();
    // Rounding half up by truncation after clamping: `f32::round` is a library call per value
    // and costs more than everything else here.
    let quantise = |v: f32| (v.clamp(0.0, 255.0) + 0.5) as u8;
    if realism.noise_sigma > 0.0 {
        let mut rng = ChaCha8Rng::seed_from_u64(realism.seed);
        // Stream 0 draws the lighting; frame k's noise is stream k + 1.
        rng.set_stream(sequence.wrapping_add(1));
        let table = noise_table(&mut rng, realism.noise_sigma as f32)?;
        for chunk in pixels.chunks_mut(4).zip(image.chunks(4)) {
            // One 64-bit draw picks four samples of the table.
            let bits = rng.next_u64();
            for (k, (out, value)) in chunk.0.iter_mut().zip(chunk.1).enumerate() {
                *out = quantise(value + table[((bits >> (16 * k)) & 0xffff) as usize]);
            }
        }
    } else {
        for (out, value) in pixels.iter_mut().zip(&image) {
            *out = quantise(*value);
        }
    }
    Ok(())
}

/// Gaussian blur of the marker boxes only. Outside them the frame is the floor under a lighting
/// gain that varies over hundreds of pixels, which a blur of a few pixels leaves unchanged
/// (to far below one 8-bit level), so blurring the whole frame would spend nearly all its time
/// on pixels it does not change. Each box is cut out with a margin of 3σ + 1 pixels from the
/// unblurred frame, blurred (`image::imageops::blur`), and its inner part written back; boxes
/// that overlap write the same values where they overlap, up to the kernel's truncation.
fn blur_markers(
    image: Vec<f32>,
    width: u32,
    height: u32,
    boxes: &[(usize, usize, usize, usize)],
    sigma: f64,
) -> Result<Vec<f32>, RenderError> {
    let (w, h) = (width as usize, height as usize);
    let margin = (3.0 * sigma).ceil() as usize + 1;
    let mut out = image.clone();
    for &(x0, y0, x1, y1) in boxes {
        let (ox0, oy0) = (x0.saturating_sub(margin), y0.saturating_sub(margin));
        let (ox1, oy1) = ((x1 + margin).min(w), (y1 + margin).min(h));
        let (cw, ch) = (ox1 - ox0, oy1 - oy0);
        let mut crop = Vec::with_capacity(cw * ch * 3);
        for y in oy0..oy1 {
            crop.extend_from_slice(&image[(y * w + ox0) * 3..(y * w + ox1) * 3]);
        }
        let buffer =
            image::Rgb32FImage::from_raw(cw as u32, ch as u32, crop).ok_or(RenderError::Invalid("a blur box has the wrong size"))?;
        let blurred = image::imageops::blur(&buffer, sigma as f32).into_raw();
        for y in y0..y1 {
            let from = ((y - oy0) * cw + (x0 - ox0)) * 3;
            out[(y * w + x0) * 3..(y * w + x1) * 3].copy_from_slice(&blurred[from..from + (x1 - x0) * 3]);
        }
    }
    Ok(out)
}

/// 65 536 draws of N(0, σ²), drawn per frame: sampling it at a uniform 16-bit index is a draw
/// from the empirical distribution of the table, Gaussian to well within what 8-bit rounding
/// keeps (its tails end near 4.3σ), at the cost of a quarter of a random word per sample instead of
/// a ziggurat draw per sample, which made noise the most expensive step of a frame.
fn noise_table(rng: &mut ChaCha8Rng, sigma: f32) -> Result<Vec<f32>, RenderError> {
    let normal = Normal::new(0.0f32, sigma).map_err(|_| RenderError::Invalid("the noise sigma"))?;
    Ok((0..1 << 16).map(|_| normal.sample(rng)).collect())
}
