//! The true static terrain of the grid world: which cells are free and which are blocked.
//!
//! The world server owns this ground truth; robots only learn it cell by cell through sensing
//! (thesis 5.4: the environment is a grid of square cells the size of a robot's footprint, each
//! either free or occupied by an obstacle). Terrain comes from two file formats:
//!
//! - the Moving AI `.map` benchmark format, the format of the thesis's evaluation maps (5.9.1:
//!   Free World, Outdoor, Office; 5.9.2 / 4.9.3: the 10x10 test-bed maps) shipped in
//!   `configs/maps/` and of the public benchmark maps used in tests (parser in `moving_ai.rs`);
//! - the ROS `map_server` format, a YAML file beside a PGM or PNG occupancy image, which is what
//!   a real robot's SLAM run leaves behind (loader in `ros.rs`, see [`RosMap`]).
//!
//! Both can be coarsened to robot-footprint cells with [`Terrain::downsample`]: a coarse cell is
//! free only if every fine cell inside it is free, because the robot must fit in it. This module
//! is not a world model: bodies, sensing and ground truth live in `world`.
//!
//! Beside the terrain, `rooms.rs` reads ground-truth room images (ipa_room_segmentation's
//! `*_gt_segmentation.png`) into room labels for scoring partitions ([`load_room_labels`]).
//!
//! # Moving AI format
//!
//! ```text
//! type octile
//! height 3
//! width 4
//! map
//! ..@.
//! .T..
//! ....
//! ```
//!
//! Header lines `type <anything>`, `height <H>` and `width <W>` (each exactly once, any order,
//! blank lines ignored) precede a line `map`, followed by exactly `H` rows of exactly `W`
//! characters. `.`, `G` and `S` are free; `@`, `O`, `T` and `W` (water) are blocked; any other
//! character is an error. CRLF line endings, trailing whitespace and blank trailing lines are
//! accepted. Both dimensions must lie in `1..=65535`. Every error carries the 1-based line number
//! it was found on.
//!
//! # ROS `map_server` format
//!
//! A YAML file with `image`, `resolution`, `origin`, `negate`, `occupied_thresh`, `free_thresh`
//! and optionally `mode`; pixels are classified exactly as `map_server` does (see [`RosMap`]).
//! Image row 0 (the top, north edge) becomes terrain row 0; unknown pixels are not free.
//!
//! # Connectivity
//!
//! Connectivity follows [`GridSize::steps`]: 8-neighbour moves without corner cutting, so the
//! components computed here are exactly the regions a robot can reach.

mod moving_ai;
mod rooms;
mod ros;

use std::path::{Path, PathBuf};

use coord::grid::{Cell, GridSize};

pub use rooms::{load_room_labels, RoomLabels, ROOM_MIN_PIXELS_ABOVE, ROOM_PIXEL_ABOVE};
pub use ros::{decode_image, MapMode, Occupancy, RosMap, RosMapYaml, MAX_IMAGE_BYTES, MAX_IMAGE_SIDE};

/// The static terrain of a rectangular grid world.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Terrain {
    size: GridSize,
    /// Row-major: `blocked[size.index(cell)]` is true for an obstacle cell.
    blocked: Vec<bool>,
    name: String,
}

/// Why a map could not be read or parsed.
///
/// Line numbers are 1-based lines of the map text (for [`Terrain::from_rows`], 1-based row
/// numbers); columns are 1-based characters within the line. Errors from a file are wrapped in
/// [`TerrainError::InFile`], which names it.
#[derive(Debug, thiserror::Error)]
pub enum TerrainError {
    /// The map file could not be read.
    #[error("cannot read map file {}: {cause}", path.display())]
    Io {
        /// The file that was being read.
        path: PathBuf,
        /// The underlying IO error.
        cause: std::io::Error,
    },
    /// The map file was read but its contents are malformed.
    #[error("map file {}: {problem}", path.display())]
    InFile {
        /// The file that was being parsed.
        path: PathBuf,
        /// What was wrong with it.
        problem: Box<TerrainError>,
    },
    /// A header line before `map` is not `type`, `height`, `width` or `map`.
    #[error("line {line}: unknown header line `{text}` (expected `type`, `height`, `width` or `map`)")]
    UnknownHeader {
        /// Line number.
        line: usize,
        /// The offending line, trimmed.
        text: String,
    },
    /// A header key appears twice.
    #[error("line {line}: duplicate `{key}` header (first given on line {first})")]
    DuplicateHeader {
        /// Line number of the repetition.
        line: usize,
        /// The repeated key.
        key: &'static str,
        /// Line number of the first occurrence.
        first: usize,
    },
    /// A `height` or `width` value is not a non-negative integer.
    #[error("line {line}: invalid {key} `{value}`: expected a whole number")]
    InvalidDimension {
        /// Line number.
        line: usize,
        /// `height` or `width`.
        key: &'static str,
        /// The value as written.
        value: String,
    },
    /// A `height` or `width` is zero or larger than 65535.
    #[error("line {line}: {key} {value} is out of range (must be 1..=65535)")]
    DimensionOutOfRange {
        /// Line number (for [`Terrain::from_rows`], 1).
        line: usize,
        /// `height` or `width`.
        key: &'static str,
        /// The value given.
        value: u64,
    },
    /// The `map` line was reached (or the text ended) without a required header key.
    #[error("line {line}: missing `{key}` header before the `map` line")]
    MissingHeader {
        /// Line number of the `map` line, or of the end of the text.
        line: usize,
        /// The missing key.
        key: &'static str,
    },
    /// The text ended before the `map` line.
    #[error("line {line}: text ended before the `map` line")]
    MissingMapLine {
        /// The line number just past the last line.
        line: usize,
    },
    /// A grid row does not have exactly `width` characters.
    #[error("line {line}: row {row} has {found} cells, expected {expected}")]
    RowLength {
        /// Line number.
        line: usize,
        /// 1-based grid row.
        row: usize,
        /// The declared width.
        expected: usize,
        /// The number of characters found (after trimming trailing whitespace).
        found: usize,
    },
    /// A grid row contains a character that is neither a free nor a blocked terrain code.
    #[error("line {line}, column {column}: unknown terrain character {ch:?} (free: . G S; blocked: @ O T W)")]
    UnknownChar {
        /// Line number.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The character found.
        ch: char,
    },
    /// The text ended before `height` rows were read.
    #[error("line {line}: expected {expected} rows, found only {found}")]
    MissingRows {
        /// The line number just past the last line.
        line: usize,
        /// The declared height.
        expected: usize,
        /// Rows actually present.
        found: usize,
    },
    /// A non-blank line follows the last declared row.
    #[error("line {line}: unexpected text after the last of {height} rows")]
    ExtraRow {
        /// Line number.
        line: usize,
        /// The declared height.
        height: usize,
    },
    /// A ROS map YAML file is not valid YAML, or a key has the wrong type.
    #[error("invalid map YAML: {message}")]
    InvalidYaml {
        /// The YAML parser's description, with its line and column.
        message: String,
    },
    /// A ROS map YAML file lacks a required key.
    #[error("missing key `{key}` (a map_server YAML needs image, resolution, origin, negate, occupied_thresh and free_thresh)")]
    MissingKey {
        /// The missing key.
        key: &'static str,
    },
    /// `resolution` is not a positive finite number.
    #[error("resolution {value} must be a positive number of metres per pixel")]
    InvalidResolution {
        /// The value given.
        value: f64,
    },
    /// `origin` is not three numbers.
    #[error("origin must be [x, y, yaw], found {found} numbers")]
    InvalidOrigin {
        /// How many numbers it held.
        found: usize,
    },
    /// `negate` is neither an integer nor a boolean.
    #[error("negate must be 0 or 1 (or true/false), found {value}")]
    InvalidNegate {
        /// The value as YAML text.
        value: String,
    },
    /// The thresholds do not satisfy `0 <= free_thresh < occupied_thresh <= 1`.
    #[error("bad thresholds: need 0 <= free_thresh < occupied_thresh <= 1, found free_thresh {free}, occupied_thresh {occupied}")]
    InvalidThresholds {
        /// `free_thresh`.
        free: f64,
        /// `occupied_thresh`.
        occupied: f64,
    },
    /// `mode` is not `trinary`, `scale` or `raw`.
    #[error("unknown mode `{mode}` (expected trinary, scale or raw)")]
    UnknownMode {
        /// The value given.
        mode: String,
    },
    /// The occupancy image named by `image` does not exist.
    #[error("image {} (named by `image`) not found", image.display())]
    ImageNotFound {
        /// The image path, resolved against the YAML file's folder.
        image: PathBuf,
    },
    /// The occupancy image could not be read or decoded (only PGM, PPM and PNG are supported).
    #[error("image {} is unreadable: {reason}", image.display())]
    ImageUnreadable {
        /// The image path, resolved against the YAML file's folder.
        image: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A cell size is not usable.
    #[error("cell size {value} is invalid: {reason}")]
    InvalidCellSize {
        /// The cell size given.
        value: f64,
        /// Why it was refused.
        reason: &'static str,
    },
    /// The terrain would have more than 65535 rows or columns.
    #[error("the grid would be {width}x{height} cells (width x height); each must be at most 65535, so choose a larger cell size")]
    GridTooLarge {
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
    },
}

/// Coarsens a row-major `height` x `width` mask by `k` cells per side: a coarse cell is blocked
/// if any fine cell inside it is blocked, and the partial blocks along the bottom and right edges
/// (where `k` does not divide the size) are blocked too, since part of the robot would stand off
/// the map. Returns the coarse height, width and mask. `k` must be at least 1.
fn coarsen(height: usize, width: usize, blocked: &[bool], k: usize) -> (usize, usize, Vec<bool>) {
    let coarse_height = height.div_ceil(k);
    let coarse_width = width.div_ceil(k);
    let mut coarse = vec![false; coarse_height * coarse_width];
    for (row, fine_row) in blocked.chunks(width.max(1)).enumerate() {
        let base = (row / k) * coarse_width;
        for (col, &b) in fine_row.iter().enumerate() {
            if b {
                coarse[base + col / k] = true;
            }
        }
    }
    // `k` does not divide the size (written without `is_multiple_of`, which needs Rust 1.87; an
    // overflowing product means a partial block too).
    if coarse_height.checked_mul(k) != Some(height) {
        let last = (coarse_height - 1) * coarse_width;
        coarse[last..].fill(true);
    }
    if coarse_width.checked_mul(k) != Some(width) {
        for row in 0..coarse_height {
            coarse[row * coarse_width + coarse_width - 1] = true;
        }
    }
    (coarse_height, coarse_width, coarse)
}

/// Whether `path` names a ROS map YAML file (extension `.yaml` or `.yml`, any case).
/// Whether `path` names a ROS `map_server` YAML (`.yaml` / `.yml`, any case) rather than a
/// Moving AI map: the one rule every loader uses to choose the format.
pub fn is_ros_yaml(path: &Path) -> bool {
    path.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("yaml") || e.eq_ignore_ascii_case("yml"))
}

/// The number of Moving AI cells per coarse cell side for a `cell_size` given in map cells: a
/// Moving AI map has no physical scale, so its cell is the unit and the size must be whole.
fn whole_cells(cell_size: f64) -> Result<usize, TerrainError> {
    if !cell_size.is_finite() || cell_size < 1.0 {
        return Err(TerrainError::InvalidCellSize {
            value: cell_size,
            reason: "a Moving AI map's cell size counts map cells and must be at least 1",
        });
    }
    if cell_size.fract() != 0.0 {
        return Err(TerrainError::InvalidCellSize {
            value: cell_size,
            reason: "a Moving AI map's cell size counts map cells and must be a whole number",
        });
    }
    // Saturates for absurd sizes, which then give a 1x1 grid.
    Ok(cell_size as usize)
}

impl Terrain {
    /// Reads a map file, choosing the format by extension: `.yaml` / `.yml` is a ROS
    /// `map_server` map at one terrain cell per pixel, anything else (normally `.map`) Moving AI.
    /// The terrain is named after the file stem.
    ///
    /// Same as [`Terrain::load_with_cell_size`] with no cell size. Every error names `path`.
    pub fn load(path: &Path) -> Result<Terrain, TerrainError> {
        Self::load_with_cell_size(path, None)
    }

    /// Reads a map file as [`Terrain::load`] does, then coarsens it to cells of `cell_size_m` per
    /// side (see [`Terrain::downsample`]).
    ///
    /// For a ROS map the size is in metres and gives `round(cell_size_m / resolution)` pixels per
    /// cell side, at least 1. A Moving AI map has no scale: there the size counts map cells and
    /// must be a whole number of at least 1. `None` keeps the file's own cells.
    pub fn load_with_cell_size(path: &Path, cell_size_m: Option<f64>) -> Result<Terrain, TerrainError> {
        if is_ros_yaml(path) {
            let map = RosMap::load(path)?;
            let k = match cell_size_m {
                Some(size) => map.cells_per_side(size)?,
                None => 1,
            };
            return map.to_terrain(k);
        }
        let terrain = moving_ai::load(path)?;
        match cell_size_m {
            None => Ok(terrain),
            Some(size) => {
                let k = whole_cells(size).map_err(|e| TerrainError::InFile { path: path.to_owned(), problem: Box::new(e) })?;
                Ok(terrain.downsample(k))
            }
        }
    }

    /// Reads a ROS `map_server` map (YAML plus image) and coarsens it to square cells of
    /// `cell_size_m` metres per side: `k = round(cell_size_m / resolution)` pixels, at least 1.
    /// A cell is free only if all its pixels are free; unknown pixels count as not free, and the
    /// partial cells along the bottom and right edges are obstacles. Image row 0 is terrain row 0.
    ///
    /// Every error names `path`.
    pub fn load_ros_yaml(path: &Path, cell_size_m: f64) -> Result<Terrain, TerrainError> {
        let map = RosMap::load(path)?;
        let k = map.cells_per_side(cell_size_m)?;
        map.to_terrain(k)
    }

    /// Coarsens the terrain by `k` cells per side (`k` 0 is taken as 1): coarse cell `(r, c)`
    /// covers the cells of rows `r*k .. r*k + k` and columns `c*k .. c*k + k`, and is free only if
    /// all of them are free, since a robot the size of a coarse cell must fit. Where `k` does not
    /// divide the height or width, the last row or column of coarse cells would stick out past
    /// the map and is blocked. The name is kept.
    pub fn downsample(&self, k: usize) -> Terrain {
        self.coarsened(k)
    }

    /// [`Terrain::downsample`] by a cell size given as a number of map cells per side, which must
    /// be a whole number of at least 1.
    pub fn downsample_by(&self, cell_size: f64) -> Result<Terrain, TerrainError> {
        Ok(self.coarsened(whole_cells(cell_size)?))
    }

    fn coarsened(&self, k: usize) -> Terrain {
        let k = k.max(1);
        let (height, width, blocked) = coarsen(usize::from(self.size.height), usize::from(self.size.width), &self.blocked, k);
        // The coarse grid is never larger than this one, so both dimensions fit in u16.
        let size = GridSize { height: u16::try_from(height).unwrap_or(u16::MAX), width: u16::try_from(width).unwrap_or(u16::MAX) };
        Terrain { size, blocked, name: self.name.clone() }
    }

    /// The terrain's label (the file stem for [`Terrain::load`]).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The grid dimensions.
    pub fn size(&self) -> GridSize {
        self.size
    }

    /// Whether `cell` is inside the grid and free of obstacles.
    pub fn is_free(&self, cell: Cell) -> bool {
        self.size.contains(cell) && !self.blocked[self.size.index(cell)]
    }

    /// The number of free cells.
    pub fn free_cell_count(&self) -> usize {
        self.blocked.iter().filter(|b| !**b).count()
    }

    /// Connected components of free space under the stepping rule, largest first (ties: the one
    /// containing the smallest cell first); each a sorted `Vec<Cell>`.
    pub fn components(&self) -> Vec<Vec<Cell>> {
        let size = self.size;
        let passable = |c: Cell| self.is_free(c);
        let mut seen = vec![false; size.cell_count()];
        let mut components = Vec::new();
        let mut stack = Vec::new();
        // Scanning in row-major order discovers components in order of their smallest cell.
        for start in 0..size.cell_count() {
            if seen[start] || self.blocked[start] {
                continue;
            }
            seen[start] = true;
            stack.push(size.cell_at(start));
            let mut members = Vec::new();
            while let Some(cell) = stack.pop() {
                members.push(cell);
                for next in size.steps(cell, &passable) {
                    let idx = size.index(next);
                    if !seen[idx] {
                        seen[idx] = true;
                        stack.push(next);
                    }
                }
            }
            members.sort_unstable();
            components.push(members);
        }
        // Stable: equal sizes keep discovery (smallest-cell) order.
        components.sort_by_key(|c| std::cmp::Reverse(c.len()));
        components
    }

    /// Row-major membership mask of the component containing `cell` (all false if `cell` is
    /// blocked or outside the grid).
    pub fn component_of(&self, cell: Cell) -> Vec<bool> {
        self.size.component(cell, &|c: Cell| self.is_free(c))
    }

    /// The free cells in the components of `survivors` (where the surviving robots stand) that
    /// `visited` says were never visited: what the fleet left undone that it could still have
    /// reached. A pocket reachable only from where a dead robot stood is beyond everyone and not
    /// counted. The one coverage rule of the fault search and the live soak
    /// (docs/reliability.md, invariant 3).
    pub fn unvisited_within_reach(&self, survivors: impl IntoIterator<Item = Cell>, visited: impl Fn(Cell) -> bool) -> usize {
        let mut within = vec![false; self.size.cell_count()];
        for cell in survivors {
            if !self.size.contains(cell) || within[self.size.index(cell)] {
                continue;
            }
            for (slot, member) in within.iter_mut().zip(self.component_of(cell)) {
                *slot |= member;
            }
        }
        within.iter().enumerate().filter(|(i, w)| **w && !visited(self.size.cell_at(*i))).count()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn only_the_survivors_pieces_count_as_within_reach() {
        let t = Terrain::from_rows("two", &["..@...", "..@..."]).unwrap();
        let visited = |c: Cell| c.col == 0;
        // The survivor stands left: of its four cells, two were never visited.
        assert_eq!(t.unvisited_within_reach([Cell::new(0, 1)], visited), 2);
        // Both pieces: the six right cells too; the same piece twice counts once.
        assert_eq!(t.unvisited_within_reach([Cell::new(0, 1), Cell::new(1, 5), Cell::new(0, 4)], visited), 8);
        assert_eq!(t.unvisited_within_reach([], visited), 0);
    }

    #[test]
    fn components_largest_first_and_no_corner_cutting() {
        // Left region 2x2 = 4 cells, right region 3x2 = 6 cells, and an isolated single cell.
        let t = Terrain::from_rows(
            "two",
            &[
                "..@...", //
                "..@...", //
                "@@@@@@", //
                "@@@@@.", //
            ],
        )
        .unwrap();
        let comps = t.components();
        assert_eq!(comps.iter().map(Vec::len).collect::<Vec<_>>(), vec![6, 4, 1]);
        assert_eq!(comps[0][0], Cell::new(0, 3));
        assert_eq!(comps[1], vec![Cell::new(0, 0), Cell::new(0, 1), Cell::new(1, 0), Cell::new(1, 1)]);
        let mask = t.component_of(Cell::new(1, 1));
        assert_eq!(mask.iter().filter(|m| **m).count(), 4);
        assert!(mask[t.size().index(Cell::new(0, 0))]);
        assert!(!mask[t.size().index(Cell::new(0, 3))]);
        assert!(t.component_of(Cell::new(0, 2)).iter().all(|m| !m));
        assert!(t.component_of(Cell::new(9, 9)).iter().all(|m| !m));
        // Two free cells meeting only at a corner are not connected.
        let diag = Terrain::from_rows("d", &[".@", "@."]).unwrap();
        assert_eq!(diag.components().len(), 2);
    }

    #[test]
    fn ties_break_by_smallest_cell() {
        let t = Terrain::from_rows("tie", &["..@..", "@@@@@", "..@.."]).unwrap();
        let firsts: Vec<Cell> = t.components().iter().map(|c| c[0]).collect();
        assert_eq!(firsts, vec![Cell::new(0, 0), Cell::new(0, 3), Cell::new(2, 0), Cell::new(2, 3)]);
    }

    #[test]
    fn coarsen_blocks_any_blocked_cell_and_partial_edges() {
        // 3x5 mask, k = 2: coarse 2x3; the third coarse column and second coarse row are partial.
        let fine = [
            false, false, false, true, false, //
            false, false, false, false, false, //
            false, false, false, false, false, //
        ];
        let (h, w, coarse) = coarsen(3, 5, &fine, 2);
        assert_eq!((h, w), (2, 3));
        assert_eq!(coarse, vec![false, true, true, true, true, true]);
        // k dividing the size leaves no partial blocks.
        let (h, w, coarse) = coarsen(2, 4, &[false; 8], 2);
        assert_eq!((h, w, coarse), (1, 2, vec![false, false]));
        // k larger than the map: one partial, blocked cell.
        assert_eq!(coarsen(2, 2, &[false; 4], 3), (1, 1, vec![true]));
        assert_eq!(coarsen(2, 2, &[false; 4], usize::MAX), (1, 1, vec![true]));
        assert_eq!(coarsen(2, 2, &[false, true, false, false], 1), (2, 2, vec![false, true, false, false]));
    }

    #[test]
    fn downsample_keeps_name_and_treats_zero_as_one() {
        let t = Terrain::from_rows("d", &["....", "...@", "....", "...."]).unwrap();
        assert_eq!(t.downsample(0), t);
        assert_eq!(t.downsample(1), t);
        let half = t.downsample(2);
        assert_eq!(half.name(), "d");
        assert_eq!(half.size(), GridSize { height: 2, width: 2 });
        assert_eq!(half.to_moving_ai(), "type octile\nheight 2\nwidth 2\nmap\n.@\n..\n");
    }

    #[test]
    fn cell_sizes_for_moving_ai_maps_must_be_whole() {
        assert_eq!(whole_cells(1.0).unwrap(), 1);
        assert_eq!(whole_cells(3.0).unwrap(), 3);
        for bad in [0.0, -2.0, 0.5, 2.5, f64::NAN, f64::INFINITY] {
            assert!(whole_cells(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn format_is_chosen_by_extension() {
        assert!(is_ros_yaml(Path::new("a/b.yaml")));
        assert!(is_ros_yaml(Path::new("b.YML")));
        assert!(!is_ros_yaml(Path::new("b.map")));
        assert!(!is_ros_yaml(Path::new("yaml")));
    }
}
