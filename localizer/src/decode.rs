//! From a frame to the current system configuration (thesis 3.6.1, Algorithm 3.2): colour
//! classification, connected components, area filtering, pairing, identity, position, heading.
//!
//! The steps, and the choices this crate makes where the thesis leaves them open:
//! 1. Classification and run-length encoding in one pass over the pixels ([`encode_runs`],
//!    through the [`ColourTable`] of the calibration); connected runs become blobs
//!    ([`connect_runs`], [`blobs`]); blobs under [`DecodeParams::min_blob_pixels`] are noise.
//! 2. Every blob's centroid is mapped to the floor through the calibration, and its area to m²
//!    by the local pixel area there, so the filters below hold whatever the camera's height,
//!    tilt or lens. A cyan blob is a marker centre if its area is within
//!    [`DecodeParams::cyan_area`] times the cyan strip's. An identity-colour blob between
//!    [`DecodeParams::min_small_area`] times the small strip's area and
//!    [`DecodeParams::max_area`] times the large one's is a strip if a marker centre lies within
//!    [`DecodeParams::max_pair_distance_m`]; it is *large* if its area is at least
//!    `√(A_large · A_small) / A_cyan` (0.68 for the default marker) times the area of the
//!    nearest such centre, *small* otherwise. The ratio to the marker's own centre, not an
//!    absolute split, because blur and exposure grow or shrink a marker's three strips alike
//!    (σ = 1 px of blur makes a small strip larger than the absolute split). Anything else is
//!    dropped.
//! 3. Pairing, greedy by distance on the floor: every (cyan, large) pair within
//!    [`DecodeParams::max_pair_distance_m`] is listed, the list sorted by distance (ties by the
//!    blobs' raster order), and pairs taken in that order when neither blob is taken yet; then
//!    the same for (cyan, small). Taking the globally closest pair first, rather than walking the
//!    cyan blobs in some order as Algorithm 3.2 does, means that where two markers touch neither
//!    can take the other's strip while its own is closer.
//! 4. A cyan blob with both strips becomes a robot unless a check fails, in which case it is
//!    listed as unidentified with the reason, never guessed: a blob of the three touches the
//!    frame's border (cut off, so its centroid is biased); the strips are not on opposite sides
//!    of the centre (their directions from it are more than [`DecodeParams::max_bend_deg`] from
//!    opposite); a colour is not an identity colour of the marker set; or two markers decode to
//!    the same id (then both are listed).
//! 5. Identity `large · c + small` ([`crate::marker::MarkerSet::id_of`]); position the cyan
//!    centroid on the floor; heading from the small strip to the large one,
//!    `v = centroid(large) − centroid(small)`, `θ = atan2(v_y, v_x) mod 2π` on the floor
//!    (y up). In the frame (y down) that is `θ = atan2(−v_y, v_x) mod 2π`
//!    ([`heading_from_pixels`]) when the calibration is a plain scale; on the floor it also holds
//!    for a tilted camera. Thesis eqs. 3.8-3.10 are not used: they take the vector from the
//!    large blob to the image's top corner rather than from the small blob, and the middle
//!    branch of 3.10 is off by π.

use serde::{Deserialize, Serialize};

use crate::calibrate::Calibration;
use crate::colour::{Class, ColourTable};
use crate::components::{blobs, connect_runs, encode_runs, Blob, Runs};
use crate::frame::{Frame, FrameHeader, FrameRef};
use crate::geometry::Point2;
use crate::marker::MarkerId;

/// The decoder's thresholds (all relative to the marker geometry of the calibration).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DecodeParams {
    /// Blobs with fewer pixels are noise (3).
    pub min_blob_pixels: u32,
    /// A marker centre's area, as fractions of the cyan strip's (0.4 to 2.0: a strip half cut by
    /// blur or a dark corner still counts, two merged ones do not).
    pub cyan_area: (f64, f64),
    /// The largest identity blob, as a fraction of the large strip's area (2.0).
    pub max_area: f64,
    /// The smallest identity blob, as a fraction of the small strip's area (0.3).
    pub min_small_area: f64,
    /// The farthest a strip's centroid may be from its cyan centroid, metres: 1.5 times the
    /// strips' spacing (30 mm for the default marker). A touching neighbour's strips are at least
    /// 35 mm away (they lie on its own 70 mm disc), so the limit never reaches them first.
    pub max_pair_distance_m: f64,
    /// The most the directions centre-to-large and centre-to-small may bend away from opposite
    /// (30°).
    pub max_bend_deg: f64,
}

impl DecodeParams {
    /// The defaults for a marker whose strip centres are `spacing_m` apart.
    pub fn for_spacing(spacing_m: f64) -> DecodeParams {
        DecodeParams {
            min_blob_pixels: 3,
            cyan_area: (0.4, 2.0),
            max_area: 2.0,
            min_small_area: 0.3,
            max_pair_distance_m: 1.5 * spacing_m,
            max_bend_deg: 30.0,
        }
    }
}

/// A robot the frame shows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotFix {
    /// Its marker id (rank `r` wears id `r` by default).
    pub id: MarkerId,
    /// Position on the floor, metres.
    pub x_m: f64,
    /// Position on the floor, metres.
    pub y_m: f64,
    /// Heading, radians counter-clockwise from the floor's x axis, in `[0, 2π)`.
    pub heading_rad: f64,
    /// The cyan centroid in the frame, pixels (x right, y down).
    pub pixel: Point2,
}

/// Why a marker was not identified.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unidentified {
    /// No large strip within reach.
    NoLargeStrip,
    /// No small strip within reach.
    NoSmallStrip,
    /// Neither strip within reach.
    NoStrips,
    /// One of its blobs touches the frame's border.
    AtFrameEdge,
    /// Its strips are not on opposite sides of the centre.
    BadGeometry,
    /// A strip's colour is not an identity colour of the marker set.
    UnknownColour,
    /// Another marker decoded to the same id.
    DuplicateId,
}

/// A marker centre the decoder could not turn into a robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UnidentifiedMarker {
    /// The cyan centroid, pixels.
    pub pixel: Point2,
    /// The cyan centroid on the floor, metres.
    pub x_m: f64,
    /// The cyan centroid on the floor, metres.
    pub y_m: f64,
    /// Why.
    pub reason: Unidentified,
}

/// The current system configuration (CSC) one frame shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Configuration {
    /// The frame's sequence number.
    #[serde(rename = "frame")]
    pub sequence: u64,
    /// The frame's capture time, nanoseconds.
    pub capture_time_ns: u64,
    /// The robots identified, sorted by id.
    pub robots: Vec<RobotFix>,
    /// Marker centres not identified, in the raster order of their blobs.
    pub unidentified: Vec<UnidentifiedMarker>,
}

/// Errors of decoding.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// The frame's size is not the one the calibration was made for.
    #[error("the frame is {got_width}x{got_height} but the calibration is for {width}x{height}")]
    WrongFrameSize {
        /// The calibration's width.
        width: u32,
        /// The calibration's height.
        height: u32,
        /// The frame's width.
        got_width: u32,
        /// The frame's height.
        got_height: u32,
    },
    /// The calibration is unusable.
    #[error("invalid calibration: {0}")]
    Calibration(String),
}

/// `θ = atan2(−v_y, v_x) mod 2π` for `v = large − small` in frame pixels (y down): the heading
/// of a marker whose strips are at these pixels, when pixels are square and the camera looks
/// straight down.
pub fn heading_from_pixels(large: Point2, small: Point2) -> f64 {
    let (vx, vy) = (large.0 - small.0, large.1 - small.1);
    (-vy).atan2(vx).rem_euclid(std::f64::consts::TAU)
}

/// A blob placed on the floor.
#[derive(Debug, Clone, Copy)]
struct Placed {
    blob: Blob,
    floor: Point2,
    at_edge: bool,
    area_m2: f64,
}

/// The decoder: a calibration, its colour table and reusable buffers.
#[derive(Debug, Clone)]
pub struct Localizer {
    calibration: Calibration,
    table: ColourTable,
    params: DecodeParams,
    /// Whether a frame of another size gets the default calibration of its size instead of an
    /// error (no calibration given).
    any_size: bool,
    runs: Runs,
    blobs: Vec<Blob>,
}

impl Localizer {
    /// A decoder for frames of the calibration's size, with the default thresholds.
    ///
    /// # Errors
    /// [`DecodeError::Calibration`] when the colour model is invalid.
    pub fn new(calibration: Calibration) -> Result<Localizer, DecodeError> {
        calibration.colours.validate().map_err(|e| DecodeError::Calibration(e.to_string()))?;
        let table = ColourTable::build(&calibration.colours);
        let params = DecodeParams::for_spacing(calibration.marker.large.centre_x() - calibration.marker.cyan.centre_x());
        Ok(Localizer { calibration, table, params, any_size: false, runs: Runs::default(), blobs: Vec::new() })
    }

    /// A decoder without calibration: the default colour model, and for each frame the default
    /// geometry of its size ([`Calibration::default_for`]: the frame spans a 2 m wide arena).
    pub fn uncalibrated() -> Localizer {
        let calibration = Calibration::default_for(640, 480);
        let table = ColourTable::build(&calibration.colours);
        let params = DecodeParams::for_spacing(calibration.marker.large.centre_x() - calibration.marker.cyan.centre_x());
        Localizer { calibration, table, params, any_size: true, runs: Runs::default(), blobs: Vec::new() }
    }

    /// Replaces the thresholds.
    pub fn with_params(mut self, params: DecodeParams) -> Localizer {
        self.params = params;
        self
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// The colour table in use.
    pub fn table(&self) -> &ColourTable {
        &self.table
    }

    /// Decodes one frame.
    ///
    /// # Errors
    /// [`DecodeError::WrongFrameSize`] when the frame is not the calibration's size (only with a
    /// calibration).
    pub fn decode(&mut self, frame: &Frame) -> Result<Configuration, DecodeError> {
        self.decode_ref(frame.as_ref())
    }

    /// [`Localizer::decode`] of a borrowed frame (a shared-memory sample, stdin's buffer).
    ///
    /// # Errors
    /// As [`Localizer::decode`].
    pub fn decode_ref(&mut self, frame: FrameRef<'_>) -> Result<Configuration, DecodeError> {
        let header = frame.header();
        self.check_size(header)?;
        encode_runs(&self.table, frame, &mut self.runs);
        connect_runs(&mut self.runs);
        blobs(&mut self.runs, self.params.min_blob_pixels, &mut self.blobs);
        Ok(self.pair(header, &self.blobs))
    }

    fn check_size(&mut self, header: FrameHeader) -> Result<(), DecodeError> {
        let c = &self.calibration;
        if (c.frame_width, c.frame_height) == (header.width, header.height) {
            return Ok(());
        }
        if self.any_size {
            let colours = std::mem::take(&mut self.calibration.colours);
            self.calibration = Calibration { colours, ..Calibration::default_for(header.width, header.height) };
            return Ok(());
        }
        Err(DecodeError::WrongFrameSize {
            width: c.frame_width,
            height: c.frame_height,
            got_width: header.width,
            got_height: header.height,
        })
    }

    /// Steps 2 to 5 on the blobs of a frame with this header (public so the benchmark can time
    /// each step).
    pub fn pair(&self, header: FrameHeader, found: &[Blob]) -> Configuration {
        let map = &self.calibration.pixel_to_floor;
        let g = &self.calibration.marker;
        let p = &self.params;
        let (a_cyan, a_large, a_small) = (g.cyan.area(), g.large.area(), g.small.area());
        // Large against small is decided relative to the nearest marker centre: blur, exposure
        // and the colour table's reach grow or shrink the three strips of one marker alike,
        // while a fixed area split would move small strips into the large class under blur.
        let split = (a_large * a_small).sqrt() / a_cyan;
        let (mut cyans, mut strips) = (Vec::new(), Vec::new());
        for blob in found {
            let Some(floor) = map.map(blob.centroid) else { continue };
            let Some(pixel_area) = map.pixel_area(blob.centroid) else { continue };
            let area = f64::from(blob.area) * pixel_area;
            let at_edge = blob.bbox[0] == 0 || blob.bbox[1] == 0 || blob.bbox[2] + 1 >= header.width || blob.bbox[3] + 1 >= header.height;
            let placed = Placed { blob: *blob, floor, at_edge, area_m2: area };
            if blob.class == Class::CYAN {
                if area >= p.cyan_area.0 * a_cyan && area <= p.cyan_area.1 * a_cyan {
                    cyans.push(placed);
                }
            } else if blob.class != Class::BACKGROUND && area >= p.min_small_area * a_small && area <= p.max_area * a_large {
                strips.push(placed);
            }
        }
        let (mut larges, mut smalls) = (Vec::new(), Vec::new());
        for strip in strips {
            let nearest = cyans
                .iter()
                .map(|c: &Placed| ((c.floor.0 - strip.floor.0).hypot(c.floor.1 - strip.floor.1), c.area_m2))
                .filter(|(d, _)| *d <= p.max_pair_distance_m)
                .min_by(|a, b| a.0.total_cmp(&b.0));
            // A strip with no centre in reach belongs to no marker.
            let Some((_, cyan_area)) = nearest else { continue };
            if strip.area_m2 >= split * cyan_area {
                larges.push(strip);
            } else {
                smalls.push(strip);
            }
        }
        let large_of = greedy_pairs(&cyans, &larges, p.max_pair_distance_m);
        let small_of = greedy_pairs(&cyans, &smalls, p.max_pair_distance_m);

        let set = &self.calibration.markers;
        let mut robots: Vec<RobotFix> = Vec::new();
        let mut unidentified = Vec::new();
        let max_cos = -(p.max_bend_deg.to_radians().cos());
        for (i, cyan) in cyans.iter().enumerate() {
            let unknown = |reason| UnidentifiedMarker { pixel: cyan.blob.centroid, x_m: cyan.floor.0, y_m: cyan.floor.1, reason };
            let (large, small) = match (large_of[i], small_of[i]) {
                (Some(l), Some(s)) => (&larges[l], &smalls[s]),
                (None, Some(_)) => {
                    unidentified.push(unknown(Unidentified::NoLargeStrip));
                    continue;
                }
                (Some(_), None) => {
                    unidentified.push(unknown(Unidentified::NoSmallStrip));
                    continue;
                }
                (None, None) => {
                    unidentified.push(unknown(Unidentified::NoStrips));
                    continue;
                }
            };
            if cyan.at_edge || large.at_edge || small.at_edge {
                unidentified.push(unknown(Unidentified::AtFrameEdge));
                continue;
            }
            let to_large = (large.floor.0 - cyan.floor.0, large.floor.1 - cyan.floor.1);
            let to_small = (small.floor.0 - cyan.floor.0, small.floor.1 - cyan.floor.1);
            let cos = (to_large.0 * to_small.0 + to_large.1 * to_small.1) / (to_large.0.hypot(to_large.1) * to_small.0.hypot(to_small.1));
            // A NaN (a strip centroid on the centre's) fails too.
            if cos.is_nan() || cos > max_cos {
                unidentified.push(unknown(Unidentified::BadGeometry));
                continue;
            }
            let id = match (large.blob.class.colour(), small.blob.class.colour()) {
                (Some(l), Some(s)) => set.id_of(l, s),
                _ => None,
            };
            let Some(id) = id else {
                unidentified.push(unknown(Unidentified::UnknownColour));
                continue;
            };
            let v = (large.floor.0 - small.floor.0, large.floor.1 - small.floor.1);
            robots.push(RobotFix {
                id,
                x_m: cyan.floor.0,
                y_m: cyan.floor.1,
                heading_rad: v.1.atan2(v.0).rem_euclid(std::f64::consts::TAU),
                pixel: cyan.blob.centroid,
            });
        }
        // Two markers with one id: at least one is misread, and nothing says which.
        robots.sort_by_key(|r| r.id);
        let mut kept = Vec::with_capacity(robots.len());
        for (k, robot) in robots.iter().enumerate() {
            let same = |j: usize| robots.get(j).is_some_and(|r: &RobotFix| r.id == robot.id);
            if same(k + 1) || (k > 0 && same(k - 1)) {
                unidentified.push(UnidentifiedMarker {
                    pixel: robot.pixel,
                    x_m: robot.x_m,
                    y_m: robot.y_m,
                    reason: Unidentified::DuplicateId,
                });
            } else {
                kept.push(*robot);
            }
        }
        unidentified.sort_by(|a, b| (a.pixel.1, a.pixel.0).partial_cmp(&(b.pixel.1, b.pixel.0)).unwrap_or(std::cmp::Ordering::Equal));
        Configuration { sequence: header.sequence, capture_time_ns: header.capture_time_ns, robots: kept, unidentified }
    }
}

/// For each centre, the strip it gets: all pairs within `max_m`, closest first (ties by index),
/// each blob taken at most once.
fn greedy_pairs(centres: &[Placed], strips: &[Placed], max_m: f64) -> Vec<Option<usize>> {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, c) in centres.iter().enumerate() {
        for (j, s) in strips.iter().enumerate() {
            let d = (c.floor.0 - s.floor.0).hypot(c.floor.1 - s.floor.1);
            if d <= max_m {
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut of_centre = vec![None; centres.len()];
    let mut taken = vec![false; strips.len()];
    for (_, i, j) in pairs {
        if of_centre[i].is_none() && !taken[j] {
            of_centre[i] = Some(j);
            taken[j] = true;
        }
    }
    of_centre
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn heading_from_pixels_at_the_four_quarters() {
        let c = (100.0, 100.0);
        // Large strip to the right of, above, left of, below the small one (y down).
        let cases =
            [((c.0 + 10.0, c.1), 0.0), ((c.0, c.1 - 10.0), FRAC_PI_2), ((c.0 - 10.0, c.1), PI), ((c.0, c.1 + 10.0), 3.0 * FRAC_PI_2)];
        for (large, expected) in cases {
            let got = heading_from_pixels(large, c);
            assert!((got - expected).abs() < 1e-12, "{large:?}: {got} != {expected}");
        }
    }
}
