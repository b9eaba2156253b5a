//! Maps: the shipped ones (compiled in from `configs/maps/`, so `--map office` works from any
//! directory) and files given by path; and the choice of start cells.

use std::path::Path;

use coord::grid::Cell;
use rand::seq::SliceRandom;
use rand::SeedableRng;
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
