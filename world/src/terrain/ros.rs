//! The ROS `map_server` map format: a YAML file naming an occupancy image (PGM or PNG) and how
//! to read it. A real robot's SLAM run (gmapping, Cartographer, slam_toolbox) saves its map this
//! way, so loading it lets the fleet cover a mapped room (thesis 4.9.3 and 5.9.2 ran on physical
//! robots in 10x10-cell arenas).
//!
//! Pixels are classified exactly as `map_server` does: with `p = (255 - v) / 255` (or `v / 255`
//! when `negate` is set), where `v` is the mean of the pixel's channels, a pixel is occupied if
//! `p > occupied_thresh`, free if `p < free_thresh` and unknown otherwise. Unlike `map_server`,
//! which flips the image so that its cell (0, 0) is the bottom-left pixel, image row 0 (north)
//! stays row 0 here, matching the terrain's row-grows-southwards convention. This module knows
//! nothing about coverage; [`RosMap::to_terrain`] turns the classification into free/blocked
//! robot-footprint cells, where unknown is not free.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use coord::grid::GridSize;

use super::{coarsen, Terrain, TerrainError};

/// How `map_server` turns pixel values into occupancy (`mode` in the YAML; default trinary).
///
/// This loader classifies every mode as [`MapMode::Trinary`]: for coverage only "free" matters,
/// and scale mode's in-between values (neither free nor occupied) are not free either. The
/// difference left is that scale mode leaves alpha out of the channel mean and raw mode takes
/// pixel values as occupancy percentages; both are read as trinary all the same.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapMode {
    /// Occupied, free or unknown by the two thresholds.
    Trinary,
    /// Like trinary, with in-between values scaled to partial occupancies.
    Scale,
    /// Pixel values are occupancy values.
    Raw,
}

/// The classification of one image pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Occupancy {
    /// Occupancy below `free_thresh`.
    Free,
    /// Occupancy above `occupied_thresh`.
    Occupied,
    /// Neither: not free for coverage.
    Unknown,
}

/// The contents of a `map_server` YAML file, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct RosMapYaml {
    /// The occupancy image as written in the file (relative paths are relative to the YAML
    /// file's folder).
    pub image: PathBuf,
    /// Metres per pixel, positive.
    pub resolution: f64,
    /// The pose of the image's bottom-left pixel in the map frame: x and y in metres, yaw in
    /// radians (kept for a real robot's bridge; the terrain itself has no frame).
    pub origin: [f64; 3],
    /// Whether white means occupied and black free, instead of the other way round.
    pub negate: bool,
    /// Pixels more occupied than this are occupied.
    pub occupied_thresh: f64,
    /// Pixels less occupied than this are free.
    pub free_thresh: f64,
    /// The `mode` key, default [`MapMode::Trinary`].
    pub mode: MapMode,
}

/// The YAML keys as written; each checked by [`RosMapYaml::parse`]. Unknown keys are ignored, as
/// `map_server` ignores them.
#[derive(Default, Deserialize)]
#[serde(default)]
struct RawYaml {
    image: Option<String>,
    resolution: Option<f64>,
    origin: Option<Vec<f64>>,
    negate: Option<serde_norway::Value>,
    occupied_thresh: Option<f64>,
    free_thresh: Option<f64>,
    mode: Option<String>,
}

/// Unwraps a required key.
fn required<T>(value: Option<T>, key: &'static str) -> Result<T, TerrainError> {
    value.ok_or(TerrainError::MissingKey { key })
}

impl RosMapYaml {
    /// Parses and checks the YAML text of a map (no IO): all keys but `mode` are required,
    /// `resolution` must be positive, `origin` three numbers, `negate` an integer (non-zero
    /// means negate, as in `map_server`) or a boolean, and `0 <= free_thresh < occupied_thresh
    /// <= 1`.
    pub fn parse(text: &str) -> Result<RosMapYaml, TerrainError> {
        // An empty document has no keys at all rather than being a syntax error.
        let raw: RawYaml = if text.trim().is_empty() {
            RawYaml::default()
        } else {
            serde_norway::from_str(text).map_err(|e| TerrainError::InvalidYaml { message: e.to_string() })?
        };
        let image = PathBuf::from(required(raw.image, "image")?);
        let resolution = required(raw.resolution, "resolution")?;
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(TerrainError::InvalidResolution { value: resolution });
        }
        let origin = required(raw.origin, "origin")?;
        let origin: [f64; 3] = origin.as_slice().try_into().map_err(|_| TerrainError::InvalidOrigin { found: origin.len() })?;
        let negate = match required(raw.negate, "negate")? {
            serde_norway::Value::Bool(b) => b,
            serde_norway::Value::Number(n) if n.as_i64().is_some() || n.as_u64().is_some() => n.as_i64() != Some(0),
            other => {
                let value = serde_norway::to_string(&other).map(|s| s.trim().to_owned()).unwrap_or_else(|_| format!("{other:?}"));
                return Err(TerrainError::InvalidNegate { value });
            }
        };
        let occupied_thresh = required(raw.occupied_thresh, "occupied_thresh")?;
        let free_thresh = required(raw.free_thresh, "free_thresh")?;
        // Written so that NaN fails too.
        if !(0.0 <= free_thresh && free_thresh < occupied_thresh && occupied_thresh <= 1.0) {
            return Err(TerrainError::InvalidThresholds { free: free_thresh, occupied: occupied_thresh });
        }
        let mode = match raw.mode.as_deref() {
            None | Some("trinary") => MapMode::Trinary,
            Some("scale") => MapMode::Scale,
            Some("raw") => MapMode::Raw,
            Some(other) => return Err(TerrainError::UnknownMode { mode: other.to_owned() }),
        };
        Ok(RosMapYaml { image, resolution, origin, negate, occupied_thresh, free_thresh, mode })
    }

    /// Classifies a pixel whose channel mean is `mean` (0 black ..= 255 white), as `map_server`
    /// does in trinary mode.
    pub fn classify(&self, mean: f64) -> Occupancy {
        let p = if self.negate { mean / 255.0 } else { (255.0 - mean) / 255.0 };
        if p > self.occupied_thresh {
            Occupancy::Occupied
        } else if p < self.free_thresh {
            Occupancy::Free
        } else {
            Occupancy::Unknown
        }
    }
}

/// A loaded `map_server` map: its YAML and every pixel's classification.
#[derive(Debug, Clone)]
pub struct RosMap {
    /// The YAML file, for naming it in errors.
    path: PathBuf,
    yaml: RosMapYaml,
    width: usize,
    height: usize,
    /// Row-major, row 0 the image's top row.
    pixels: Vec<Occupancy>,
}

/// Reads and decodes the image, returning (width, height, channel means row-major).
///
/// The mean is over all channels, alpha included: `map_server` averages alpha in with the colour
/// channels in trinary mode, and a grey-and-alpha image counts its grey three times (it is
/// expanded to RGBA first), which `to_rgba8` reproduces. The ground-truth room images of
/// `rooms.rs` are decoded here too, so both readers agree on what a pixel's value is.
pub(super) fn read_image(image: &Path) -> Result<(usize, usize, Vec<f64>), TerrainError> {
    let bytes = std::fs::read(image).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => TerrainError::ImageNotFound { image: image.to_owned() },
        _ => TerrainError::ImageUnreadable { image: image.to_owned(), reason: e.to_string() },
    })?;
    decode_image(&bytes, image)
}

/// The largest side of a map image, in pixels: 16 384 pixels at 0.05 m is 819 m, past any
/// floor plan, and caps what a forged header can make the decoder allocate.
pub const MAX_IMAGE_SIDE: u32 = 16_384;
/// The most bytes the decoder may allocate for one image.
pub const MAX_IMAGE_BYTES: u64 = 512 * 1024 * 1024;

/// [`read_image`] on bytes already read (`image` names them in errors): what the fuzz target
/// of map images runs.
pub fn decode_image(bytes: &[u8], image: &Path) -> Result<(usize, usize, Vec<f64>), TerrainError> {
    let unreadable = |reason: String| TerrainError::ImageUnreadable { image: image.to_owned(), reason };
    // The format is taken from the content, not the extension, so a PGM named `.png` still loads.
    let mut reader = image::ImageReader::new(Cursor::new(bytes)).with_guessed_format().map_err(|e| unreadable(e.to_string()))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(MAX_IMAGE_BYTES);
    reader.limits(limits.clone());
    let (width, height) = reader.into_dimensions().map_err(|e| unreadable(e.to_string()))?;
    // One mean (8 bytes) per pixel is kept beside the decoded image.
    if u64::from(width) * u64::from(height) * 8 > MAX_IMAGE_BYTES {
        return Err(unreadable(format!("the image is {width}x{height} pixels, more than this reader takes")));
    }
    let mut reader = image::ImageReader::new(Cursor::new(bytes)).with_guessed_format().map_err(|e| unreadable(e.to_string()))?;
    reader.limits(limits);
    let decoded = reader.decode().map_err(|e| unreadable(e.to_string()))?;
    let (width, height) = (decoded.width() as usize, decoded.height() as usize);
    if width == 0 || height == 0 {
        return Err(unreadable(format!("the image is {width}x{height} pixels")));
    }
    let mean = |px: &[u8]| f64::from(px.iter().map(|&v| u32::from(v)).sum::<u32>()) / px.len() as f64;
    let means: Vec<f64> = if decoded.color().has_alpha() {
        decoded.to_rgba8().as_raw().chunks_exact(4).map(mean).collect()
    } else if decoded.color().has_color() {
        decoded.to_rgb8().as_raw().chunks_exact(3).map(mean).collect()
    } else {
        decoded.to_luma8().as_raw().iter().map(|&v| f64::from(v)).collect()
    };
    Ok((width, height, means))
}

impl RosMap {
    /// Reads a `map_server` YAML file and its image (PGM P2/P5, PPM or PNG; 16-bit samples are
    /// scaled to 8 bits). Every error names `path`.
    pub fn load(path: &Path) -> Result<RosMap, TerrainError> {
        Self::load_inner(path).map_err(|e| match e {
            e @ TerrainError::Io { .. } => e,
            e => TerrainError::InFile { path: path.to_owned(), problem: Box::new(e) },
        })
    }

    fn load_inner(path: &Path) -> Result<RosMap, TerrainError> {
        let text = std::fs::read_to_string(path).map_err(|cause| TerrainError::Io { path: path.to_owned(), cause })?;
        let yaml = RosMapYaml::parse(&text)?;
        if yaml.mode != MapMode::Trinary {
            tracing::warn!(path = %path.display(), mode = ?yaml.mode, "map mode is read as trinary: only free pixels are free");
        }
        // As in map_server: a relative image path is relative to the YAML file's folder.
        let image = path.parent().unwrap_or(Path::new("")).join(&yaml.image);
        let (width, height, means) = read_image(&image)?;
        let pixels = means.into_iter().map(|m| yaml.classify(m)).collect();
        Ok(RosMap { path: path.to_owned(), yaml, width, height, pixels })
    }

    /// The YAML contents.
    pub fn yaml(&self) -> &RosMapYaml {
        &self.yaml
    }

    /// Image width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Image height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The classification of the pixel at `row` (0 the top row) and `col` (0 the left column),
    /// or `None` outside the image.
    pub fn occupancy(&self, row: usize, col: usize) -> Option<Occupancy> {
        if row >= self.height || col >= self.width {
            return None;
        }
        self.pixels.get(row * self.width + col).copied()
    }

    /// Pixels per cell side for square cells of `cell_size_m` metres: `round(cell_size_m /
    /// resolution)`, at least 1 (so a cell size below the resolution gives one pixel per cell).
    /// The size must be positive and finite.
    pub fn cells_per_side(&self, cell_size_m: f64) -> Result<usize, TerrainError> {
        if !(cell_size_m.is_finite() && cell_size_m > 0.0) {
            let problem = TerrainError::InvalidCellSize { value: cell_size_m, reason: "it must be a positive number of metres" };
            return Err(TerrainError::InFile { path: self.path.clone(), problem: Box::new(problem) });
        }
        // `as` saturates, and a huge k just gives a 1x1 grid.
        Ok(((cell_size_m / self.yaml.resolution).round() as usize).max(1))
    }

    /// The terrain of cells `k` pixels per side (`k` 0 is taken as 1), named after the YAML
    /// file's stem: a cell is free only if every pixel in it is free, and the partial cells along
    /// the bottom and right edges are blocked (see [`Terrain::downsample`]). Fails if the grid
    /// would exceed 65535 cells per side.
    pub fn to_terrain(&self, k: usize) -> Result<Terrain, TerrainError> {
        let blocked: Vec<bool> = self.pixels.iter().map(|p| *p != Occupancy::Free).collect();
        let (height, width, blocked) = coarsen(self.height, self.width, &blocked, k.max(1));
        let (Ok(h), Ok(w)) = (u16::try_from(height), u16::try_from(width)) else {
            return Err(TerrainError::InFile { path: self.path.clone(), problem: Box::new(TerrainError::GridTooLarge { width, height }) });
        };
        let name = self.path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        Ok(Terrain { size: GridSize { height: h, width: w }, blocked, name })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    const YAML: &str = "image: m.pgm\nresolution: 0.05\norigin: [-1.0, 2, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";

    #[test]
    fn parses_the_map_saver_layout() {
        let y = RosMapYaml::parse(YAML).unwrap();
        assert_eq!(y.image, PathBuf::from("m.pgm"));
        assert_eq!(y.resolution, 0.05);
        assert_eq!(y.origin, [-1.0, 2.0, 0.0]);
        assert!(!y.negate);
        assert_eq!(y.mode, MapMode::Trinary);
        let y = RosMapYaml::parse(&format!("{YAML}mode: scale\nextra_key: 3\n")).unwrap();
        assert_eq!(y.mode, MapMode::Scale);
        assert!(RosMapYaml::parse(&YAML.replace("negate: 0", "negate: true")).unwrap().negate);
        assert!(RosMapYaml::parse(&YAML.replace("negate: 0", "negate: 2")).unwrap().negate);
    }

    #[test]
    fn classifies_as_map_server_does() {
        let y = RosMapYaml::parse(YAML).unwrap();
        // p = (255 - v) / 255: white is free, black occupied, mid-grey unknown.
        assert_eq!(y.classify(255.0), Occupancy::Free);
        assert_eq!(y.classify(254.0), Occupancy::Free);
        assert_eq!(y.classify(0.0), Occupancy::Occupied);
        assert_eq!(y.classify(205.0), Occupancy::Unknown);
        // The boundaries are strict: p == free_thresh is not free, p == occupied_thresh not occupied.
        let y = RosMapYaml { free_thresh: 0.2, occupied_thresh: 0.6, ..y };
        assert_eq!(y.classify(204.0), Occupancy::Unknown); // p = 0.2
        assert_eq!(y.classify(102.0), Occupancy::Unknown); // p = 0.6
        let negated = RosMapYaml { negate: true, ..y };
        assert_eq!(negated.classify(0.0), Occupancy::Free);
        assert_eq!(negated.classify(255.0), Occupancy::Occupied);
    }

    #[test]
    fn refuses_bad_keys() {
        let cases: &[(String, &str)] = &[
            (YAML.replace("resolution: 0.05\n", ""), "missing key `resolution`"),
            (YAML.replace("image: m.pgm\n", ""), "missing key `image`"),
            (String::new(), "missing key `image`"),
            (YAML.replace("0.05", "0"), "resolution 0"),
            (YAML.replace("[-1.0, 2, 0.0]", "[1, 2]"), "found 2 numbers"),
            (YAML.replace("negate: 0", "negate: yes please"), "negate"),
            (YAML.replace("0.196", "0.7"), "bad thresholds"),
            (YAML.replace("0.65", "1.5"), "bad thresholds"),
            (format!("{YAML}mode: fancy\n"), "unknown mode `fancy`"),
            (YAML.replace("0.05", "fine"), "invalid map YAML"),
            ("image: [unclosed\n".to_owned(), "invalid map YAML"),
        ];
        for (text, needle) in cases {
            let msg = RosMapYaml::parse(text).unwrap_err().to_string();
            assert!(msg.contains(needle), "{msg:?} should contain {needle:?}");
        }
    }
}
