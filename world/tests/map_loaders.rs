//! The map loaders from the outside: ROS `map_server` maps (YAML plus PGM or PNG, written to a
//! temporary folder by each test) classified and coarsened as documented, every refusal typed and
//! naming the file, and the thesis's three 10x10 test-bed maps (4.9.3, 5.9.2) shipped in
//! `configs/maps/` each one connected region.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use coord::grid::{Cell, GridSize};
use world::terrain::{MapMode, Occupancy, RosMap};
use world::{Terrain, TerrainError};

const WHITE: u8 = 255;
const BLACK: u8 = 0;
/// The grey `map_saver` writes for unknown space: p = 50/255 = 0.196.. is just above free_thresh.
const GREY: u8 = 205;

/// A binary (P5) PGM of `rows`.
fn pgm_p5(rows: &[Vec<u8>]) -> Vec<u8> {
    let mut out = format!("P5\n# written by a test\n{} {}\n255\n", rows[0].len(), rows.len()).into_bytes();
    for row in rows {
        out.extend_from_slice(row);
    }
    out
}

/// An ASCII (P2) PGM of `rows`.
fn pgm_p2(rows: &[Vec<u8>]) -> Vec<u8> {
    let mut out = format!("P2\n{} {}\n255\n", rows[0].len(), rows.len());
    for row in rows {
        let line: Vec<String> = row.iter().map(u8::to_string).collect();
        out.push_str(&line.join(" "));
        out.push('\n');
    }
    out.into_bytes()
}

/// A grey PNG of `rows`, encoded with the image crate.
fn png_grey(path: &Path, rows: &[Vec<u8>]) {
    let data: Vec<u8> = rows.concat();
    let img = image::GrayImage::from_raw(rows[0].len() as u32, rows.len() as u32, data).unwrap();
    img.save_with_format(path, image::ImageFormat::Png).unwrap();
}

/// `map_saver`'s YAML for `image` with the given `negate`, resolution 0.05 m.
fn yaml(image: &str, negate: u8) -> String {
    format!(
        "image: {image}\nresolution: 0.050000\norigin: [-10.0, -5.5, 0.0]\nnegate: {negate}\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
}

/// Writes `map.yaml` (with `yaml_text`) and the image bytes into `dir`; returns the YAML path.
fn write_map(dir: &Path, yaml_text: &str, image_name: &str, image_bytes: &[u8]) -> PathBuf {
    std::fs::write(dir.join(image_name), image_bytes).unwrap();
    let path = dir.join("map.yaml");
    std::fs::write(&path, yaml_text).unwrap();
    path
}

/// The problem inside the [`TerrainError::InFile`] that names `path`.
fn problem_in(err: TerrainError, path: &Path) -> TerrainError {
    let msg = err.to_string();
    assert!(msg.contains(&path.display().to_string()), "{msg:?} should name {}", path.display());
    match err {
        TerrainError::InFile { path: p, problem } => {
            assert_eq!(p, path);
            *problem
        }
        other => panic!("expected InFile, got {other:?}"),
    }
}

fn rows_of(t: &Terrain) -> Vec<String> {
    t.to_moving_ai().lines().skip(4).map(str::to_owned).collect()
}

#[test]
fn classifies_pixels_with_and_without_negate() {
    let dir = tempfile::tempdir().unwrap();
    let rows = vec![vec![WHITE, BLACK, GREY, 100, 254]];
    for (negate, expected) in [
        // p = (255 - v) / 255: 0, 1, 0.196.., 0.608, 0.004.
        (0, [Occupancy::Free, Occupancy::Occupied, Occupancy::Unknown, Occupancy::Unknown, Occupancy::Free]),
        // p = v / 255: 1, 0, 0.804, 0.392, 0.996.
        (1, [Occupancy::Occupied, Occupancy::Free, Occupancy::Occupied, Occupancy::Unknown, Occupancy::Occupied]),
    ] {
        let path = write_map(dir.path(), &yaml("m.pgm", negate), "m.pgm", &pgm_p5(&rows));
        let map = RosMap::load(&path).unwrap();
        assert_eq!((map.width(), map.height()), (5, 1));
        assert_eq!(map.yaml().negate, negate == 1);
        assert_eq!(map.yaml().mode, MapMode::Trinary);
        assert_eq!(map.yaml().origin, [-10.0, -5.5, 0.0]);
        let found: Vec<Occupancy> = (0..5).map(|c| map.occupancy(0, c).unwrap()).collect();
        assert_eq!(found, expected, "negate {negate}");
        assert_eq!(map.occupancy(1, 0), None);
        // Unknown counts as not free: only Free pixels are free cells.
        let t = Terrain::load_ros_yaml(&path, 0.05).unwrap();
        assert_eq!(t.name(), "map");
        assert_eq!(t.size(), GridSize { height: 1, width: 5 });
        for (c, occupancy) in expected.iter().enumerate() {
            assert_eq!(t.is_free(Cell::new(0, c as u16)), *occupancy == Occupancy::Free, "negate {negate}, pixel {c}");
        }
    }
}

#[test]
fn p5_p2_and_png_load_alike() {
    let dir = tempfile::tempdir().unwrap();
    let rows = vec![vec![WHITE, BLACK, WHITE], vec![GREY, WHITE, WHITE]];
    let expected = vec![".@.".to_owned(), "@..".to_owned()];
    let p5 = write_map(dir.path(), &yaml("a.pgm", 0), "a.pgm", &pgm_p5(&rows));
    assert_eq!(rows_of(&Terrain::load(&p5).unwrap()), expected);
    let p2 = write_map(dir.path(), &yaml("b.pgm", 0), "b.pgm", &pgm_p2(&rows));
    assert_eq!(rows_of(&Terrain::load(&p2).unwrap()), expected);
    png_grey(&dir.path().join("c.png"), &rows);
    let png = dir.path().join("map.yml");
    std::fs::write(&png, yaml("c.png", 0)).unwrap();
    assert_eq!(rows_of(&Terrain::load(&png).unwrap()), expected);
    // An absolute image path is used as it is.
    let abs = dir.path().join("abs.yaml");
    std::fs::write(&abs, yaml(&dir.path().join("a.pgm").display().to_string(), 0)).unwrap();
    assert_eq!(rows_of(&Terrain::load(&abs).unwrap()), expected);
}

#[test]
fn colour_pixels_use_the_channel_mean() {
    // map_server averages the channels; (255, 255, 0) has mean 170, p = 0.333: unknown (a
    // luminance-weighted grey would be about 226 and free). With alpha, alpha is averaged in:
    // (255, 255, 255, 0) has mean 191.25, p = 0.25: unknown.
    let dir = tempfile::tempdir().unwrap();
    let img = image::RgbaImage::from_raw(3, 1, vec![255, 255, 0, 255, 255, 255, 255, 0, 255, 255, 255, 255]).unwrap();
    img.save_with_format(dir.path().join("c.png"), image::ImageFormat::Png).unwrap();
    let path = dir.path().join("map.yaml");
    std::fs::write(&path, yaml("c.png", 0)).unwrap();
    let map = RosMap::load(&path).unwrap();
    let found: Vec<Occupancy> = (0..3).map(|c| map.occupancy(0, c).unwrap()).collect();
    assert_eq!(found, [Occupancy::Unknown, Occupancy::Unknown, Occupancy::Free]);
}

#[test]
fn top_image_row_is_terrain_row_zero() {
    let dir = tempfile::tempdir().unwrap();
    let rows = vec![vec![BLACK, BLACK, WHITE], vec![WHITE; 3], vec![WHITE; 3]];
    let path = write_map(dir.path(), &yaml("m.pgm", 0), "m.pgm", &pgm_p5(&rows));
    let map = RosMap::load(&path).unwrap();
    assert_eq!(map.occupancy(0, 0), Some(Occupancy::Occupied));
    assert_eq!(map.occupancy(2, 0), Some(Occupancy::Free));
    let t = Terrain::load_ros_yaml(&path, 0.05).unwrap();
    assert_eq!(rows_of(&t), ["@@.", "...", "..."]);
}

#[test]
fn downsampling_needs_every_pixel_free() {
    let dir = tempfile::tempdir().unwrap();
    // 4x4, one occupied pixel at (1, 2) and one unknown at (3, 0); k = 2.
    let mut rows = vec![vec![WHITE; 4]; 4];
    rows[1][2] = BLACK;
    let path = write_map(dir.path(), &yaml("m.pgm", 0), "m.pgm", &pgm_p5(&rows));
    let t = Terrain::load_ros_yaml(&path, 0.1).unwrap();
    assert_eq!(t.size(), GridSize { height: 2, width: 2 });
    assert_eq!(rows_of(&t), [".@", ".."]);
    rows[3][0] = GREY;
    let path = write_map(dir.path(), &yaml("m.pgm", 0), "m.pgm", &pgm_p5(&rows));
    assert_eq!(rows_of(&Terrain::load_ros_yaml(&path, 0.1).unwrap()), [".@", "@."]);
    // k = round(cell / resolution): 0.12 / 0.05 = 2.4 gives 2, and a cell smaller than a pixel gives 1.
    assert_eq!(Terrain::load_ros_yaml(&path, 0.12).unwrap().size(), GridSize { height: 2, width: 2 });
    assert_eq!(Terrain::load_ros_yaml(&path, 0.001).unwrap().size(), GridSize { height: 4, width: 4 });
    assert_eq!(Terrain::load_with_cell_size(&path, Some(0.1)).unwrap(), Terrain::load_ros_yaml(&path, 0.1).unwrap());
    assert_eq!(Terrain::load_with_cell_size(&path, None).unwrap().size(), GridSize { height: 4, width: 4 });
}

#[test]
fn partial_edge_blocks_are_obstacles() {
    let dir = tempfile::tempdir().unwrap();
    let rows = vec![vec![WHITE; 5]; 5];
    let path = write_map(dir.path(), &yaml("m.pgm", 0), "m.pgm", &pgm_p5(&rows));
    let t = Terrain::load_ros_yaml(&path, 0.1).unwrap();
    assert_eq!(rows_of(&t), ["..@", "..@", "@@@"]);
    // The same rule for a Moving AI map, whose cell size counts cells.
    let map = dir.path().join("five.map");
    std::fs::write(&map, "type octile\nheight 5\nwidth 5\nmap\n.....\n.....\n.....\n.....\n.....\n").unwrap();
    let coarse = Terrain::load_with_cell_size(&map, Some(2.0)).unwrap();
    assert_eq!(coarse, Terrain::load(&map).unwrap().downsample(2));
    assert_eq!(rows_of(&coarse), ["..@", "..@", "@@@"]);
}

#[test]
fn disconnected_free_space_loads() {
    let dir = tempfile::tempdir().unwrap();
    let rows = vec![vec![WHITE, BLACK, WHITE, WHITE]; 3];
    let path = write_map(dir.path(), &yaml("m.pgm", 0), "m.pgm", &pgm_p5(&rows));
    let t = Terrain::load(&path).unwrap();
    assert_eq!(t.components().iter().map(Vec::len).collect::<Vec<_>>(), [6, 3]);
}

#[test]
fn refusals_are_typed_and_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let rows = vec![vec![WHITE; 2]; 2];
    let good = yaml("m.pgm", 0);

    let path = write_map(dir.path(), &good.replace("resolution: 0.050000\n", ""), "m.pgm", &pgm_p5(&rows));
    assert!(matches!(problem_in(Terrain::load(&path).unwrap_err(), &path), TerrainError::MissingKey { key: "resolution" }));

    let path = write_map(dir.path(), &good.replace("negate: 0\n", ""), "m.pgm", &pgm_p5(&rows));
    assert!(matches!(problem_in(Terrain::load(&path).unwrap_err(), &path), TerrainError::MissingKey { key: "negate" }));

    for (free, occupied) in [("0.7", "0.65"), ("0.65", "0.65"), ("-0.1", "0.65"), ("0.196", "1.2")] {
        let text = good
            .replace("free_thresh: 0.196", &format!("free_thresh: {free}"))
            .replace("occupied_thresh: 0.65", &format!("occupied_thresh: {occupied}"));
        let path = write_map(dir.path(), &text, "m.pgm", &pgm_p5(&rows));
        let problem = problem_in(Terrain::load(&path).unwrap_err(), &path);
        assert!(matches!(problem, TerrainError::InvalidThresholds { .. }), "{free} {occupied}: {problem:?}");
    }

    let path = write_map(dir.path(), &yaml("missing.pgm", 0), "m.pgm", &pgm_p5(&rows));
    let err = Terrain::load(&path).unwrap_err();
    assert!(err.to_string().contains("missing.pgm"), "{err}");
    match problem_in(err, &path) {
        TerrainError::ImageNotFound { image } => assert_eq!(image, dir.path().join("missing.pgm")),
        other => panic!("expected ImageNotFound, got {other:?}"),
    }

    for (name, bytes) in [("junk.pgm", b"not an image at all".to_vec()), ("cut.pgm", b"P5\n4 4\n255\n\xff\xff".to_vec())] {
        let path = write_map(dir.path(), &yaml(name, 0), name, &bytes);
        let err = Terrain::load(&path).unwrap_err();
        assert!(err.to_string().contains(name), "{err}");
        assert!(matches!(problem_in(err, &path), TerrainError::ImageUnreadable { .. }), "{name}");
    }

    let path = write_map(dir.path(), &good, "m.pgm", &pgm_p5(&rows));
    for bad in [0.0, -0.5, f64::NAN] {
        let problem = problem_in(Terrain::load_ros_yaml(&path, bad).unwrap_err(), &path);
        assert!(matches!(problem, TerrainError::InvalidCellSize { .. }), "{bad}: {problem:?}");
    }
    let map = dir.path().join("small.map");
    std::fs::write(&map, "type octile\nheight 2\nwidth 2\nmap\n..\n..\n").unwrap();
    for bad in [0.0, 1.5] {
        let problem = problem_in(Terrain::load_with_cell_size(&map, Some(bad)).unwrap_err(), &map);
        assert!(matches!(problem, TerrainError::InvalidCellSize { .. }), "{bad}: {problem:?}");
    }

    let missing = dir.path().join("nope.yaml");
    let err = Terrain::load(&missing).unwrap_err();
    assert!(matches!(err, TerrainError::Io { .. }) && err.to_string().contains("nope.yaml"), "{err}");
}

#[test]
fn test_bed_maps_are_10x10_and_connected() {
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/maps"));
    for name in ["circular-maze", "bar-maze", "living-room"] {
        let t = Terrain::load(&dir.join(format!("{name}.map"))).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(t.size(), GridSize { height: 10, width: 10 }, "{name}");
        let comps = t.components();
        assert_eq!(comps.len(), 1, "{name}: free space has {} components", comps.len());
        assert_eq!(comps[0].len(), t.free_cell_count(), "{name}: some free cell is unreachable");
        assert!(t.free_cell_count() >= 50, "{name}");
    }
}

/// The project's own floor plan (`tests/data/maps/floor_plan.yaml`, drawn by the script beside
/// it; coordinates below are the script's metres over 0.05 m pixels): a PNG with all three
/// classes of pixel, loaded through the YAML and coarsened to 0.5 m cells with every door kept.
#[test]
fn the_project_floor_plan_loads_and_coarsens_with_its_doors() {
    let yaml = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/maps/floor_plan.yaml"));
    let map = RosMap::load(yaml).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((map.width(), map.height()), (420, 300));
    // Outside the building is unknown; the outer wall (from 0.5 m) occupied; an office free;
    // the cupboard at (6.5..7.5, 2..3) m unknown.
    assert_eq!(map.occupancy(0, 0), Some(Occupancy::Unknown));
    assert_eq!(map.occupancy(10, 100), Some(Occupancy::Occupied));
    assert_eq!(map.occupancy(100, 60), Some(Occupancy::Free));
    assert_eq!(map.occupancy(50, 140), Some(Occupancy::Unknown));

    let k = map.cells_per_side(0.5).unwrap();
    assert_eq!(k, 10);
    let cells = map.to_terrain(k).unwrap();
    assert_eq!(cells.size(), GridSize { height: 30, width: 42 });
    // Unknown is not free: neither outside the building nor the cupboard.
    assert!(!cells.is_free(Cell::new(0, 0)));
    assert!(!cells.is_free(Cell::new(5, 14)));
    // The door between the second and third offices (the wall at x = 10.5 m, open for
    // y = 2.0..3.2 m) leaves coarse cells (4, 21) and (5, 21) free, the wall above and below it
    // blocked.
    assert!(cells.is_free(Cell::new(4, 21)) && cells.is_free(Cell::new(5, 21)));
    assert!(!cells.is_free(Cell::new(3, 21)) && !cells.is_free(Cell::new(6, 21)));
    // Every room is reachable: one component holds every free cell.
    let components = cells.components();
    assert_eq!(components.len(), 1, "free space has {} components", components.len());
    assert_eq!(components[0].len(), cells.free_cell_count());
    assert_eq!(Terrain::load_with_cell_size(yaml, Some(0.5)).unwrap(), cells);
}
