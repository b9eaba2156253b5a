//! Maps: the shipped ones (compiled in from `configs/maps/`, so `--map office` works from any
//! directory) and files given by path; and the choice of start cells.

use std::path::Path;

use coord::grid::Cell;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use world::{Terrain, TerrainError};

/// The shipped maps: the thesis's three 50x50 maps (5.9.1), its three 10x10 test-bed maps
/// (4.9.3, 5.9.2; drawn to their names, see docs/maps.md) and a small test map.
const SHIPPED: [(&str, &str); 7] = [
    ("free-world", include_str!("../../configs/maps/free-world.map")),
    ("outdoor", include_str!("../../configs/maps/outdoor.map")),
    ("office", include_str!("../../configs/maps/office.map")),
    ("tiny-rooms", include_str!("../../configs/maps/tiny-rooms.map")),
    ("circular-maze", include_str!("../../configs/maps/circular-maze.map")),
    ("bar-maze", include_str!("../../configs/maps/bar-maze.map")),
    ("living-room", include_str!("../../configs/maps/living-room.map")),
];

/// Whether `name` is a shipped map's name.
pub fn is_shipped(name: &str) -> bool {
    SHIPPED.iter().any(|(n, _)| *n == name)
}

/// The names of the shipped maps.
pub fn shipped_names() -> Vec<&'static str> {
    SHIPPED.iter().map(|(n, _)| *n).collect()
}

/// Loads a shipped map by name, or a map file by path: Moving AI `.map`, or a ROS map_server
/// `.yaml` (with its image beside it). `cell_size` downsamples to robot-footprint cells: metres
/// per cell for a ROS map, map cells per side for a `.map` (see docs/maps.md).
pub fn load(name_or_path: &str, cell_size: Option<f64>) -> Result<Terrain, TerrainError> {
    match SHIPPED.iter().find(|(n, _)| *n == name_or_path) {
        Some((name, text)) => {
            let terrain = Terrain::parse_moving_ai(name, text)?;
            match cell_size {
                Some(size) => terrain.downsample_by(size),
                None => Ok(terrain),
            }
        }
        None => Terrain::load_with_cell_size(Path::new(name_or_path), cell_size),
    }
}

/// Where a ROS map_server map's cells lie in its `map` frame: the YAML's `origin` (the pose of
/// the image's lower-left corner) and `resolution`, and the cell size the map was coarsened to.
/// A Moving AI map has no frame (no scale, no origin), so it has none of this.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MapFrame {
    /// Metres per image pixel (the YAML's `resolution`).
    pub resolution_m: f64,
    /// Metres per grid cell side: `resolution_m` times the pixels per cell side.
    pub cell_m: f64,
    /// The YAML's `origin`: `[x, y, yaw]` of the image's lower-left pixel corner, metres and
    /// radians.
    pub origin: [f64; 3],
    /// The image's height in pixels (row 0 is its top edge, the map frame's y grows upwards).
    pub image_height_px: usize,
}

impl MapFrame {
    /// The centre of grid cell `cell` in the map frame, metres: the cell covers image rows
    /// `row*k..row*k+k` and columns `col*k..col*k+k` (`k = cell_m / resolution_m`), counted
    /// from the image's top-left, while the frame's origin is its bottom-left, turned by yaw.
    pub fn cell_centre(&self, cell: Cell) -> [f64; 2] {
        let local_x = (f64::from(cell.col) + 0.5) * self.cell_m;
        let local_y = self.image_height_px as f64 * self.resolution_m - (f64::from(cell.row) + 0.5) * self.cell_m;
        let [x0, y0, yaw] = self.origin;
        let (sin, cos) = yaw.sin_cos();
        [x0 + cos * local_x - sin * local_y, y0 + sin * local_x + cos * local_y]
    }
}

/// [`load`], and for a ROS map_server map the frame its cells lie in (read from the same file).
pub fn load_framed(name_or_path: &str, cell_size: Option<f64>) -> Result<(Terrain, Option<MapFrame>), TerrainError> {
    let path = Path::new(name_or_path);
    if is_shipped(name_or_path) || !world::terrain::is_ros_yaml(path) {
        return load(name_or_path, cell_size).map(|terrain| (terrain, None));
    }
    let map = world::terrain::RosMap::load(path)?;
    let k = match cell_size {
        Some(size) => map.cells_per_side(size)?,
        None => 1,
    };
    let terrain = map.to_terrain(k)?;
    let resolution_m = map.yaml().resolution;
    let frame = MapFrame { resolution_m, cell_m: resolution_m * k as f64, origin: map.yaml().origin, image_height_px: map.height() };
    Ok((terrain, Some(frame)))
}

/// Why start cells cannot be chosen.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// More robots than free cells in the component they start in.
    #[error("{robots} robots do not fit on the {free} free cells of the map's largest connected region")]
    TooManyRobots {
        /// Team size.
        robots: usize,
        /// Free cells available.
        free: usize,
    },
    /// A configured start cell is blocked or off the map.
    #[error("start cell ({row}, {col}) of rank {rank} is not a free cell of the map")]
    NotFree {
        /// The rank.
        rank: usize,
        /// Row.
        row: u16,
        /// Column.
        col: u16,
    },
    /// The map has no free cell at all.
    #[error("the map has no free cell")]
    NoFreeSpace,
}

/// Checks configured starts, or draws `robots` distinct cells from the largest component with a
/// seeded ChaCha8 generator (stable across platforms and releases of `rand_chacha`).
pub fn choose_starts(terrain: &Terrain, robots: usize, configured: &[[u16; 2]], seed: u64) -> Result<Vec<Cell>, StartError> {
    if !configured.is_empty() {
        return configured
            .iter()
            .enumerate()
            .map(|(rank, [row, col])| {
                let cell = Cell::new(*row, *col);
                if terrain.is_free(cell) {
                    Ok(cell)
                } else {
                    Err(StartError::NotFree { rank, row: *row, col: *col })
                }
            })
            .collect();
    }
    let components = terrain.components();
    let largest = components.first().ok_or(StartError::NoFreeSpace)?;
    if robots > largest.len() {
        return Err(StartError::TooManyRobots { robots, free: largest.len() });
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut cells = largest.clone();
    cells.shuffle(&mut rng);
    cells.truncate(robots);
    Ok(cells)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_centre_is_measured_from_the_images_lower_left_corner() {
        // A 10-pixel-high image at 0.05 m/px, 2 px per cell (0.1 m cells), origin (-1, 2).
        let frame = MapFrame { resolution_m: 0.05, cell_m: 0.1, origin: [-1.0, 2.0, 0.0], image_height_px: 10 };
        let [x, y] = frame.cell_centre(Cell::new(0, 0));
        assert!((x - -0.95).abs() < 1e-12 && (y - 2.45).abs() < 1e-12, "({x}, {y})");
        let [x, y] = frame.cell_centre(Cell::new(4, 3));
        assert!((x - -0.65).abs() < 1e-12 && (y - 2.05).abs() < 1e-12, "({x}, {y})");
        // A quarter turn about the origin: local (0.05, 0.45) becomes (-0.45, 0.05).
        let turned = MapFrame { origin: [0.0, 0.0, std::f64::consts::FRAC_PI_2], ..frame };
        let [x, y] = turned.cell_centre(Cell::new(0, 0));
        assert!((x - -0.45).abs() < 1e-12 && (y - 0.05).abs() < 1e-12, "({x}, {y})");
    }

    #[test]
    fn every_shipped_map_loads() {
        for name in shipped_names() {
            let terrain = load(name, None).unwrap();
            assert!(terrain.free_cell_count() > 0, "{name}");
        }
    }

    #[test]
    fn starts_are_seeded_distinct_and_checked() {
        let terrain = load("office", None).unwrap();
        let a = choose_starts(&terrain, 8, &[], 3).unwrap();
        assert_eq!(a, choose_starts(&terrain, 8, &[], 3).unwrap());
        let mut sorted = a.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), 8);
        let tiny = load("tiny-rooms", None).unwrap();
        let err = choose_starts(&tiny, 10_000, &[], 1).unwrap_err();
        assert!(err.to_string().contains("do not fit"), "{err}");
        let blocked = (0..tiny.size().height)
            .flat_map(|r| (0..tiny.size().width).map(move |c| (r, c)))
            .find(|(r, c)| !tiny.is_free(Cell::new(*r, *c)))
            .unwrap();
        let err = choose_starts(&tiny, 1, &[[blocked.0, blocked.1]], 1).unwrap_err();
        assert!(err.to_string().contains("not a free cell"), "{err}");
    }
}
