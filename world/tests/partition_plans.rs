//! The floor plans of thesis chapter 6 shipped in `configs/maps/partition/` (Hospital, Office,
//! Banquet Hall; drawn by `draw_plans.py` there): each loads with the ROS map loader at its own
//! resolution as one connected building of about the free area the thesis gives (6.8.1), and its
//! ground-truth image holds the rooms the drawing has, each lying on free floor. Also the room
//! reader's refusals, that an RGB copy of a ground truth reads the same as the grey one, and that
//! its labels feed `coord::partition::score` directly.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use world::terrain::{load_room_labels, RosMap};
use world::{Terrain, TerrainError};

/// Metres per pixel of every plan (thesis 6.8.1).
const RESOLUTION: f64 = 0.05;

fn plan_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../configs/maps/partition")
}

/// (file stem, area the thesis gives in m², free pixels of the drawing (the README's figures),
/// rooms and corridors of the drawing).
const PLANS: [(&str, f64, usize, usize); 3] =
    [("hospital", 1000.0, 400_717, 22), ("office", 750.0, 300_280, 21), ("banquet_hall", 500.0, 200_016, 5)];

#[test]
fn plans_load_as_one_building_of_the_thesis_area() {
    for (name, area_m2, free_pixels, _) in PLANS {
        let path = plan_dir().join(format!("{name}.yaml"));
        let map = RosMap::load(&path).unwrap();
        assert_eq!(map.yaml().resolution, RESOLUTION);
        let terrain = Terrain::load(&path).unwrap();
        assert_eq!(terrain.name(), name);
        assert_eq!(terrain.free_cell_count(), free_pixels, "{name}");
        let free_m2 = terrain.free_cell_count() as f64 * RESOLUTION * RESOLUTION;
        assert!((free_m2 - area_m2).abs() <= 0.01 * area_m2, "{name}: {free_m2} m² free, the thesis gives {area_m2}");
        let components = terrain.components();
        assert_eq!(components.len(), 1, "{name}: every room is reachable");
    }
}

#[test]
fn ground_truth_rooms_are_the_drawn_rooms_on_free_floor() {
    for (name, _, _, rooms) in PLANS {
        let terrain = Terrain::load(&plan_dir().join(format!("{name}.yaml"))).unwrap();
        let labels = load_room_labels(&plan_dir().join(format!("{name}_gt_segmentation.png"))).unwrap();
        assert_eq!(labels.rooms, rooms, "{name}");
        let size = terrain.size();
        assert_eq!((labels.height, labels.width), (usize::from(size.height), usize::from(size.width)), "{name}");
        // The ground truth is the plan with doorway lines drawn in: room pixels are free cells,
        // and only the doorway lines' free cells are in no room.
        let mut free_outside_rooms = 0;
        for (i, &label) in labels.labels.iter().enumerate() {
            let cell = size.cell_at(i);
            if label > 0 {
                assert!(terrain.is_free(cell), "{name}: room pixel {cell:?} is not free");
            } else if terrain.is_free(cell) {
                free_outside_rooms += 1;
            }
        }
        assert!(free_outside_rooms < terrain.free_cell_count() / 100, "{name}: {free_outside_rooms} free cells in no room");
        assert!(labels.room_sizes().iter().all(|&s| s > 100));
    }
}

#[test]
fn rgb_ground_truth_reads_like_grey() {
    let grey_path = plan_dir().join("banquet_hall_gt_segmentation.png");
    let grey = load_room_labels(&grey_path).unwrap();
    let decoded = image::open(&grey_path).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let rgb_path = dir.path().join("banquet_hall_rgb_gt_segmentation.png");
    decoded.to_rgb8().save(&rgb_path).unwrap();
    assert_eq!(load_room_labels(&rgb_path).unwrap(), grey);
}

#[test]
fn room_reader_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nowhere_gt_segmentation.png");
    let err = load_room_labels(&missing).unwrap_err();
    assert!(matches!(&err, TerrainError::ImageNotFound { image } if *image == missing), "{err:?}");
    assert!(err.to_string().contains("nowhere_gt_segmentation.png"), "{err}");

    let garbage = dir.path().join("garbage_gt_segmentation.png");
    std::fs::write(&garbage, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let err = load_room_labels(&garbage).unwrap_err();
    assert!(matches!(&err, TerrainError::ImageUnreadable { image, .. } if *image == garbage), "{err:?}");
    assert!(err.to_string().contains("garbage_gt_segmentation.png"), "{err}");
}

#[test]
fn ground_truth_feeds_the_partition_scores() {
    use coord::partition::score::{rooms_cut, segmentation_scores};
    let labels = load_room_labels(&plan_dir().join("office_gt_segmentation.png")).unwrap();
    let s = segmentation_scores(&labels.labels, &labels.labels).unwrap();
    assert_eq!((s.recall, s.precision, s.f1_iou, s.matched, s.rooms), (1.0, 1.0, 1.0, 21, 21));
    assert_eq!(rooms_cut(&labels.labels, &labels.labels).unwrap(), 0);
    // Cutting the corridor (the largest region) in two halves cuts exactly one room.
    let sizes = labels.room_sizes();
    let corridor = 1 + (0..sizes.len()).max_by_key(|&i| sizes[i]).unwrap() as u32;
    let parts: Vec<u32> = labels
        .labels
        .iter()
        .enumerate()
        .map(|(i, &l)| if l == corridor && i % labels.width >= labels.width / 2 { 100 } else { l })
        .collect();
    assert_eq!(rooms_cut(&parts, &labels.labels).unwrap(), 1);
}
