//! `metrics.json` of a partition run (thesis chapter 6, Tables 6.1-6.8's figures).
//!
//! Definitions (also in docs/interface.md):
//! - areas are in m² (cells times the cell's area); a part's area counts every cell of it,
//!   critical-line cells included;
//! - `sd_m2` is the sample standard deviation (n - 1, as the thesis's printed SDs are), `cv` is
//!   `sd_m2` over the mean part area, `balancing_factor` is eq. 6.1: `n * max_area / total`
//!   (1 is perfect; the thesis's target is 1.05);
//! - `rooms_cut`: ground-truth rooms split between parts (a second part holds at least 5% of
//!   the room); null without a ground-truth image;
//! - `unreachable_m2`: free area outside the largest connected free component, which is the one
//!   partitioned;
//! - `stage_ms`: wall time of each pipeline stage, in the order run.

use std::path::Path;

use coord::partition::score::{BalanceStats, SegmentationScores};
use serde::{Deserialize, Serialize};

/// One part of the partition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartMetrics {
    /// The part's number, 1..=n, as in `parts.png`.
    pub id: u32,
    /// The robot (rank) it is assigned to.
    pub robot: usize,
    /// Its area.
    pub area_m2: f64,
    /// The simple regions it is made of, as numbered in `regions.png`.
    pub regions: Vec<u32>,
}

/// One stage's wall time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    /// The stage (`dispersion`, `clearance`, ..., `assignment`).
    pub stage: String,
    /// Milliseconds.
    pub ms: f64,
}

/// The metrics object: `metrics.json`, and the last stdout line with `--json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartitionMetrics {
    /// Always `partition`.
    pub mission: String,
    /// `mbcp`, `kh` or `darp`.
    pub algorithm: String,
    /// The map as given.
    pub map: String,
    /// Team size asked for.
    pub robots: u16,
    /// Seed.
    pub seed: u64,
    /// `simulated`, or `live` when a fleet ran steps 1-4.
    pub host: String,
    /// Metres per cell.
    pub cell_m: f64,
    /// Area of the partitioned component.
    pub free_m2: f64,
    /// See the module doc.
    pub unreachable_m2: f64,
    /// Robots killed, as given (`R@dispersion`, `R@walls`, `R@auction`).
    pub kills: Vec<String>,
    /// Number of parts (the robots alive at the end).
    pub part_count: usize,
    /// See the module doc.
    pub sd_m2: f64,
    /// See the module doc.
    pub cv: f64,
    /// Largest part.
    pub max_area_m2: f64,
    /// Smallest part.
    pub min_area_m2: f64,
    /// Largest minus smallest.
    pub max_minus_min_m2: f64,
    /// Eq. 6.1.
    pub balancing_factor: f64,
    /// See the module doc.
    pub rooms_cut: Option<usize>,
    /// Ground-truth rooms in the image used, if any.
    pub ground_truth_rooms: Option<usize>,
    /// The simple regions (steps 5-8) scored against the ground-truth rooms, if any: recall and
    /// precision as ipa_room_segmentation defines them, and an IoU-matched F1.
    pub segmentation: Option<SegmentationScores>,
    /// Doors (critical lines) between different parts.
    pub doors_cut: Option<usize>,
    /// The parts.
    pub parts: Vec<PartMetrics>,
    /// The simple regions' areas, by region number.
    pub region_areas_m2: Vec<f64>,
    /// What the method reports of itself (auctions, GA generations, DARP iterations, ...).
    pub method: serde_json::Value,
    /// See the module doc.
    pub stage_ms: Vec<StageTime>,
    /// Wall time of the whole pipeline.
    pub wall_ms: f64,
}

impl PartitionMetrics {
    /// Fills the balance figures from the parts' areas.
    pub fn set_balance(&mut self, stats: &BalanceStats) {
        self.sd_m2 = stats.sd;
        self.cv = stats.cv;
        self.max_area_m2 = stats.max;
        self.min_area_m2 = stats.min;
        self.max_minus_min_m2 = stats.range;
        self.balancing_factor = stats.balancing_factor;
    }
}

/// The one-paragraph summary printed after a run.
pub fn summary(metrics: &PartitionMetrics, out: &Path) -> String {
    let areas: Vec<String> = metrics.parts.iter().map(|p| format!("{:.1}", p.area_m2)).collect();
    let rooms = match metrics.rooms_cut {
        Some(cut) => format!(", {cut} rooms cut"),
        None => String::new(),
    };
    format!(
        "{} parts of {:.1} m² ({} m²): SD {:.1} m², CV {:.3}, balancing factor {:.3}, max - min {:.1} m²{rooms}; {:.0} ms; wrote metrics.json, parts.png, regions.png, partition.svg in {}",
        metrics.part_count,
        metrics.free_m2,
        areas.join(" / "),
        metrics.sd_m2,
        metrics.cv,
        metrics.balancing_factor,
        metrics.max_minus_min_m2,
        metrics.wall_ms,
        out.display()
    )
}
