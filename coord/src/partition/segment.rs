//! The segmentation of a known floor into simple regions (thesis 6.6, steps 5-8), the stages in
//! order: clearance and Voronoi graph (step 5, [`super::clearance`], [`super::voronoi`]),
//! critical points with their Clines reduced (steps 6 and 8, [`super::critical`]), critical
//! lines (step 7) and the simple regions they bound, then the splitting of regions larger than
//! one robot's share (step 8, [`super::regions`]). Its output is what the topological graph of
//! step 9 is built from: one vertex per region weighted by its area, one edge per boundary.
//!
//! [`segment`] runs everything; each stage is also public so a caller can time them one by one
//! (the orchestrator does, since `coord` reads no clock), calling them in the order [`segment`]
//! does with [`SegmentParams::critical_params`] and [`SegmentParams::min_region_cells`].

use super::clearance::Clearance;
use super::critical::{critical_lines, critical_points, CriticalParams};
use super::regions::{boundaries, simple_regions, split_large_regions};
use super::voronoi::voronoi_graph;
use super::{Boundary, CellIndex, Floor, PartitionError};

/// Every tunable of steps 5-8, in metres where it is a length, so one config fits every cell
/// size. Unknown keys are refused; missing keys take the defaults below.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentParams {
    /// How far along the Voronoi graph a critical point must be the clearance minimum, in metres
    /// (at least 2 cells are used). Default 0.5 m: ten cells at the thesis's 0.05 m, enough to
    /// ignore the one-cell ripples of a rasterised wall, small against a room.
    pub critical_radius_m: f64,
    /// The largest clearance (half the passage width) of a critical point, in metres: wider
    /// places are halls, not passages, and get no critical line (the area rule of step 8 still
    /// splits them if they are too large). Default 1.5 m, passages up to 3 m wide, which keeps
    /// doors and ordinary corridors.
    pub max_critical_clearance_m: f64,
    /// Regions below this area in square metres are merged into their neighbour with the
    /// longest shared boundary. Default 0.5 m²: slivers between close critical lines, not rooms.
    pub min_region_m2: f64,
    /// The smallest angle in degrees between the directions from a critical point to its two
    /// basis points. Default 120°: walls on opposite sides, as in a door or a corridor, and not
    /// the two walls of a room corner (90°).
    pub min_basis_angle_deg: f64,
    /// A cap on the number of step-8 cuts, a guard only (the loop ends by itself). Default
    /// 100000.
    pub max_splits: usize,
}

impl Default for SegmentParams {
    fn default() -> SegmentParams {
        SegmentParams {
            critical_radius_m: 0.5,
            max_critical_clearance_m: 1.5,
            min_region_m2: 0.5,
            min_basis_angle_deg: 120.0,
            max_splits: 100_000,
        }
    }
}

impl SegmentParams {
    /// Refuses negative, NaN or zero-where-it-matters values, naming the key.
    pub fn validate(&self) -> Result<(), PartitionError> {
        let bad = |name: &'static str, reason: &str| Err(PartitionError::InvalidParameter { name, reason: reason.to_owned() });
        if !(self.critical_radius_m.is_finite() && self.critical_radius_m >= 0.0) {
            return bad("critical_radius_m", "must be a finite number of metres, at least 0");
        }
        // Infinity is allowed here: every minimum is then a critical point.
        if self.max_critical_clearance_m.is_nan() || self.max_critical_clearance_m <= 0.0 {
            return bad("max_critical_clearance_m", "must be a positive number of metres");
        }
        if !(self.min_basis_angle_deg.is_finite() && (0.0..=180.0).contains(&self.min_basis_angle_deg)) {
            return bad("min_basis_angle_deg", "must be between 0 and 180 degrees");
        }
        if !(self.min_region_m2.is_finite() && self.min_region_m2 >= 0.0) {
            return bad("min_region_m2", "must be a finite number of square metres, at least 0");
        }
        Ok(())
    }

    /// The critical-point tunables in cells of `floor`.
    pub fn critical_params(&self, floor: &Floor) -> CriticalParams {
        CriticalParams {
            radius_cells: ((self.critical_radius_m / floor.cell_m()).round() as usize).max(2),
            max_clearance_cells: self.max_critical_clearance_m / floor.cell_m(),
            min_basis_angle_deg: self.min_basis_angle_deg,
        }
    }

    /// The minimum region area in cells of `floor` (regions with fewer cells are merged).
    pub fn min_region_cells(&self, floor: &Floor) -> usize {
        (self.min_region_m2 / floor.cell_area_m2()).ceil() as usize
    }
}

/// The simple regions of a floor and how they were found.
#[derive(Debug, Clone, PartialEq)]
pub struct Segmentation {
    /// Per cell, row-major: region label 1..=m for every free cell, 0 for a blocked cell.
    pub labels: Vec<u32>,
    /// Cells per region, `region_areas[label - 1]`.
    pub region_areas: Vec<usize>,
    /// Every pair of touching regions, sorted by labels.
    pub boundaries: Vec<Boundary>,
    /// The critical points kept after the Clines rule, each with a critical line.
    pub critical_points: Vec<CellIndex>,
    /// The free cells of each critical line, in the order of `critical_points`.
    pub critical_lines: Vec<Vec<CellIndex>>,
    /// The Voronoi graph's cells, increasing.
    pub voronoi_graph: Vec<CellIndex>,
    /// Step-8 cuts made.
    pub splits: usize,
}

impl Segmentation {
    /// Number of regions.
    pub fn region_count(&self) -> usize {
        self.region_areas.len()
    }
}

/// The four stages of steps 5-8, in the order they run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SegmentStage {
    /// Step 5, first half: the distance transform (clearance and basis points).
    Clearance,
    /// Step 5: Thrun's Voronoi graph.
    VoronoiGraph,
    /// Steps 6-7 and the Cline rule of step 8: critical points and critical lines.
    CriticalLines,
    /// Step 8: simple regions, the splits of large regions, and the boundaries between them.
    Regions,
}

impl SegmentStage {
    /// Every stage, in order.
    pub const ALL: [SegmentStage; 4] =
        [SegmentStage::Clearance, SegmentStage::VoronoiGraph, SegmentStage::CriticalLines, SegmentStage::Regions];
}

/// Steps 5-8 one stage at a time, so a host can time each ([`segment`] runs them all). The
/// floor is passed to every call rather than held, so the segmenter can live beside it.
#[derive(Debug, Clone)]
pub struct Segmenter {
    robots: usize,
    params: SegmentParams,
    clearance: Option<Clearance>,
    graph: Vec<CellIndex>,
    critical_points: Vec<CellIndex>,
    critical_lines: Vec<Vec<CellIndex>>,
    segmentation: Option<Segmentation>,
    simple_regions: usize,
}

impl Segmenter {
    /// Checks the request: at least one robot, valid parameters, a free cell.
    pub fn new(floor: &Floor, robots: usize, params: &SegmentParams) -> Result<Segmenter, PartitionError> {
        if robots == 0 {
            return Err(PartitionError::ZeroRobots);
        }
        params.validate()?;
        if floor.free_count() == 0 {
            return Err(PartitionError::NoFreeCell);
        }
        Ok(Segmenter {
            robots,
            params: params.clone(),
            clearance: None,
            graph: Vec::new(),
            critical_points: Vec::new(),
            critical_lines: Vec::new(),
            segmentation: None,
            simple_regions: 0,
        })
    }

    /// Runs `stage` on `floor` (the floor given to [`Segmenter::new`]); stages must come in
    /// the order of [`SegmentStage::ALL`].
    pub fn run(&mut self, floor: &Floor, stage: SegmentStage) -> Result<(), PartitionError> {
        match stage {
            SegmentStage::Clearance => self.clearance = Some(Clearance::compute(floor)),
            SegmentStage::VoronoiGraph => {
                let clearance = self.clearance.as_ref().ok_or(PartitionError::StageOrder("voronoi graph before clearance"))?;
                self.graph = voronoi_graph(floor, clearance);
            }
            SegmentStage::CriticalLines => {
                let clearance = self.clearance.as_ref().ok_or(PartitionError::StageOrder("critical lines before clearance"))?;
                let (_, kept) = critical_points(floor, clearance, &self.graph, &self.params.critical_params(floor));
                self.critical_lines = critical_lines(floor, clearance, &kept).into_iter().map(|l| l.cells).collect();
                self.critical_points = kept;
            }
            SegmentStage::Regions => {
                if self.clearance.is_none() {
                    return Err(PartitionError::StageOrder("regions before clearance"));
                }
                let simple = simple_regions(floor, &self.critical_lines, self.params.min_region_cells(floor));
                self.simple_regions = simple.count();
                let (regions, splits) = split_large_regions(floor, &simple, self.robots, self.params.max_splits);
                let boundaries = boundaries(floor, &regions.labels, &simple.labels);
                tracing::debug!(
                    graph = self.graph.len(),
                    critical = self.critical_points.len(),
                    simple = simple.count(),
                    regions = regions.count(),
                    splits,
                    "segmented"
                );
                self.segmentation = Some(Segmentation {
                    labels: regions.labels,
                    region_areas: regions.areas,
                    boundaries,
                    critical_points: std::mem::take(&mut self.critical_points),
                    critical_lines: std::mem::take(&mut self.critical_lines),
                    voronoi_graph: std::mem::take(&mut self.graph),
                    splits,
                });
            }
        }
        Ok(())
    }

    /// The number of simple regions the critical lines cut, before step 8's splits (known once
    /// [`SegmentStage::Regions`] has run).
    pub fn simple_region_count(&self) -> usize {
        self.simple_regions
    }

    /// The segmentation, once every stage has run.
    pub fn segmentation(&self) -> Option<&Segmentation> {
        self.segmentation.as_ref()
    }
}

/// Steps 5-8 on `floor` for `robots` robots. The pipeline passes one connected component; on a
/// floor with several, each is segmented all the same and every free cell is labelled.
pub fn segment(floor: &Floor, robots: usize, params: &SegmentParams) -> Result<Segmentation, PartitionError> {
    let mut segmenter = Segmenter::new(floor, robots, params)?;
    for stage in SegmentStage::ALL {
        segmenter.run(floor, stage)?;
    }
    segmenter.segmentation.ok_or(PartitionError::StageOrder("segmentation unfinished"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::partition::BoundaryKind;
    use proptest::prelude::*;

    /// The properties every segmentation must have; panics with a message otherwise.
    fn check_invariants(floor: &Floor, seg: &Segmentation) {
        let m = seg.region_count() as u32;
        let mut areas = vec![0usize; m as usize];
        for i in 0..floor.len() {
            let l = seg.labels[i];
            if floor.is_free(i) {
                assert!((1..=m).contains(&l), "free cell {i} has label {l} of {m}");
                areas[l as usize - 1] += 1;
            } else {
                assert_eq!(l, 0, "blocked cell {i}");
            }
        }
        assert_eq!(areas, seg.region_areas);
        assert!(areas.iter().all(|&a| a > 0), "labels are contiguous");
        for label in 1..=m {
            let (_, parts) = floor.components_of(|i| seg.labels[i] == label);
            assert_eq!(parts.len(), 1, "region {label} is 4-connected");
        }
        // Boundaries: exactly the 4-adjacent pairs of different labels, counted once.
        let mut expected: std::collections::BTreeMap<(u32, u32), usize> = Default::default();
        for u in 0..floor.len() {
            for v in floor.neighbours4(u).filter(|&v| v > u) {
                let (a, b) = (seg.labels[u], seg.labels[v]);
                if a != 0 && b != 0 && a != b {
                    *expected.entry((a.min(b), a.max(b))).or_default() += 1;
                }
            }
        }
        let got: std::collections::BTreeMap<(u32, u32), usize> = seg.boundaries.iter().map(|b| ((b.a, b.b), b.length)).collect();
        assert_eq!(got.len(), seg.boundaries.len(), "one boundary per pair");
        assert!(seg.boundaries.iter().all(|b| b.a < b.b));
        assert_eq!(got, expected);
    }

    fn no_region_above_share(seg: &Segmentation, robots: usize) -> bool {
        let total: usize = seg.region_areas.iter().sum();
        seg.region_areas.iter().all(|&a| a == 1 || a * robots <= total)
    }

    /// Cell size for the drawings: 0.1 m, so a 10-cell room is 1 m across.
    const CELL: f64 = 0.1;

    fn small_params() -> SegmentParams {
        SegmentParams { critical_radius_m: 0.3, max_critical_clearance_m: 10.0, min_region_m2: 0.05, ..SegmentParams::default() }
    }

    #[test]
    fn a_door_is_closed_by_a_critical_line() {
        let rows = [
            "#############",
            "#...........#",
            "#...........#",
            "#...........#",
            "#...........#",
            "#...........#",
            "######..#####",
            "#...........#",
            "#...........#",
            "#...........#",
            "#...........#",
            "#...........#",
            "#############",
        ];
        let floor = Floor::from_ascii(&rows, CELL).unwrap();
        // Passages up to 0.2 m half-width only: the rooms' own medial lines are too wide.
        let params = SegmentParams { max_critical_clearance_m: 0.2, ..small_params() };
        let seg = segment(&floor, 1, &params).unwrap();
        check_invariants(&floor, &seg);
        assert_eq!(seg.region_count(), 2, "{:?}", seg.critical_points);
        assert_eq!(seg.splits, 0);
        let top = seg.labels[floor.index(2, 3)];
        let bottom = seg.labels[floor.index(10, 3)];
        assert_ne!(top, bottom);
        assert_eq!(seg.boundaries.len(), 1);
        assert_eq!(seg.boundaries[0].kind, BoundaryKind::CriticalLine);
        assert_eq!(seg.boundaries[0].length, 2);
    }

    #[test]
    fn rooms_on_a_corridor_are_separate_regions() {
        // Four rooms north of a corridor, each with a two-cell door.
        let rows = [
            "#####################",
            "#....#....#....#....#",
            "#....#....#....#....#",
            "#....#....#....#....#",
            "#....#....#....#....#",
            "##..####..####..##..#",
            "#...................#",
            "#...................#",
            "#...................#",
            "#####################",
        ];
        let floor = Floor::from_ascii(&rows, CELL).unwrap();
        let seg = segment(&floor, 1, &SegmentParams { max_critical_clearance_m: 0.12, ..small_params() }).unwrap();
        check_invariants(&floor, &seg);
        let rooms: Vec<u32> = [1, 6, 11, 16].iter().map(|&c| seg.labels[floor.index(2, c + 1)]).collect();
        let corridor = seg.labels[floor.index(7, 10)];
        let mut distinct = rooms.clone();
        distinct.push(corridor);
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), 5, "rooms {rooms:?}, corridor {corridor}");
        assert!(seg.boundaries.iter().filter(|b| b.kind == BoundaryKind::CriticalLine).count() >= 4);
    }

    #[test]
    fn an_open_square_is_split_until_no_region_exceeds_the_share() {
        let rows: Vec<String> = (0..20).map(|_| ".".repeat(20)).collect();
        let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
        let floor = Floor::from_ascii(&rows, CELL).unwrap();
        for robots in [1, 2, 4, 7] {
            let seg = segment(&floor, robots, &small_params()).unwrap();
            check_invariants(&floor, &seg);
            assert!(no_region_above_share(&seg, robots), "robots {robots}: {:?}", seg.region_areas);
            assert!(seg.region_count() >= robots);
            if robots == 1 {
                assert_eq!(seg.splits, 0);
            }
        }
    }

    #[test]
    fn zero_robots_and_bad_parameters_are_errors() {
        let floor = Floor::from_ascii(&["...", "..."], CELL).unwrap();
        assert_eq!(segment(&floor, 0, &SegmentParams::default()), Err(PartitionError::ZeroRobots));
        let bad = SegmentParams { min_region_m2: -1.0, ..SegmentParams::default() };
        assert!(matches!(segment(&floor, 1, &bad), Err(PartitionError::InvalidParameter { name: "min_region_m2", .. })));
        let blocked = Floor::from_ascii(&["##"], CELL).unwrap();
        assert_eq!(segment(&blocked, 1, &SegmentParams::default()), Err(PartitionError::NoFreeCell));
    }

    #[test]
    fn disconnected_floors_are_labelled_everywhere() {
        let floor = Floor::from_ascii(&["....#....", "....#....", "....#...."], CELL).unwrap();
        let seg = segment(&floor, 2, &small_params()).unwrap();
        check_invariants(&floor, &seg);
        assert!(seg.region_count() >= 2);
    }

    /// Rooms along corridors, drawn in code: `rooms_x` by `rooms_y` rooms of `room` cells square
    /// with one-cell walls, and corridors of `corridor` rows above every even row of rooms and
    /// below the last; every room has a door of `door` cells into its corridor. Returns the floor
    /// and each room's centre cell.
    fn office(rooms_x: usize, rooms_y: usize, room: usize, corridor: usize, door: usize, cell_m: f64) -> (Floor, Vec<CellIndex>) {
        // Rooms span columns 1..east; a vertical corridor east of them joins the corridors.
        let east = rooms_x * (room + 1);
        let width = east + corridor + 2;
        let in_east_corridor = |c: usize| c > east && c <= east + corridor;
        let row_where = |inside: &dyn Fn(usize) -> bool| (0..width).map(|c| inside(c) || in_east_corridor(c)).collect::<Vec<bool>>();
        let is_room = |c: usize| c < east && !c.is_multiple_of(room + 1);
        let is_door = |c: usize| is_room(c) && (room / 2 - door / 2 + 1..=room / 2 - door / 2 + door).contains(&(c % (room + 1)));
        let mut rows: Vec<Vec<bool>> = vec![vec![false; width]];
        let mut centres = Vec::new();
        let corridor_rows = |rows: &mut Vec<Vec<bool>>| {
            for _ in 0..corridor {
                rows.push(row_where(&|c| c >= 1 && c <= east));
            }
        };
        for y in 0..rooms_y {
            if y % 2 == 0 {
                corridor_rows(&mut rows);
                rows.push(row_where(&is_door));
            }
            let top = rows.len();
            for _ in 0..room {
                rows.push(row_where(&is_room));
            }
            for x in 0..rooms_x {
                centres.push((top + room / 2) * width + x * (room + 1) + 1 + room / 2);
            }
            rows.push(if y % 2 == 1 { row_where(&is_door) } else { row_where(&|_| false) });
        }
        if rooms_y.is_multiple_of(2) {
            corridor_rows(&mut rows);
        }
        rows.push(vec![false; width]);
        let height = rows.len();
        (Floor::new(height, width, rows.concat(), cell_m).unwrap(), centres)
    }

    #[test]
    fn a_generated_office_segments_into_rooms() {
        // About 240 x 250 cells at 0.05 m: 6 x 4 rooms of 2 m, 1.2 m corridors, 0.8 m doors.
        let (floor, centres) = office(6, 4, 40, 24, 16, 0.05);
        assert!(floor.height() > 200 && floor.width() > 200, "{}x{}", floor.height(), floor.width());
        assert_eq!(floor.components().1.len(), 1);
        let seg = segment(&floor, 5, &SegmentParams::default()).unwrap();
        check_invariants(&floor, &seg);
        assert!(no_region_above_share(&seg, 5));
        // No region spans two rooms.
        let mut labels: Vec<u32> = centres.iter().map(|&c| seg.labels[c]).collect();
        labels.sort_unstable();
        labels.dedup();
        assert_eq!(labels.len(), centres.len(), "{} regions", seg.region_count());
        assert!(seg.boundaries.iter().filter(|b| b.kind == BoundaryKind::CriticalLine).count() >= centres.len());
        // Deterministic.
        assert_eq!(segment(&floor, 5, &SegmentParams::default()).unwrap(), seg);
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]
        #[test]
        fn random_floors_keep_every_invariant(height in 1usize..24, width in 1usize..24, seed in any::<u64>(), density in 0.0f64..0.4, robots in 1usize..6) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut free: Vec<bool> = (0..height * width).map(|_| !rng.random_bool(density)).collect();
            free[0] = true;
            let floor = Floor::new(height, width, free, CELL).unwrap();
            let seg = segment(&floor, robots, &small_params()).unwrap();
            check_invariants(&floor, &seg);
            prop_assert!(no_region_above_share(&seg, robots));
            prop_assert_eq!(segment(&floor, robots, &small_params()).unwrap(), seg);
        }
    }
}
