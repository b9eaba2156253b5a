//! Properties of the whole partitioning pipeline (thesis 6.6, figure 6.6, and its two baselines)
//! on generated floors: a drawn building of rooms and corridors, and random obstacle floors from
//! proptest. Whatever the floor, method and team, a finished run must hand every free cell of the
//! largest component to exactly one robot, in 4-connected parts numbered 1..=n by their first
//! cell, with `regions` labelling the same cells, and its counts agreeing with its labels.
//!
//! These go through `Pipeline` only, as a host does: they test the stages' composition, not the
//! stages (each module has its own unit tests).
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeSet;

use coord::partition::darp::DarpParams;
use coord::partition::kh::{Death, DeathStage};
use coord::partition::pipeline::{Method, PartitionOutcome, Pipeline, PipelineParams};
use coord::partition::{Floor, PartitionError};
use proptest::prelude::*;

/// 0.2 m cells: a 60x60 floor is a 12 m square, and the default tunables in metres (critical
/// radius 0.5 m, passages up to 3 m, regions of at least 0.5 m²) come out at a few cells.
const CELL_M: f64 = 0.2;

/// Runs every stage, checking that they come in the method's order.
fn run(floor: &Floor, method: Method, robots: usize, seed: u64, params: PipelineParams) -> Result<PartitionOutcome, PartitionError> {
    let mut pipeline = Pipeline::new(floor, method, robots, seed, params)?;
    let mut stages = Vec::new();
    while let Some(stage) = pipeline.run_next_stage()? {
        stages.push(stage);
    }
    assert_eq!(stages, method.stages(), "{method:?} ran its stages out of order");
    pipeline.finish()
}

/// The default tunables, but DARP stops after 300 updates: on floors of rooms behind narrow
/// doors it seldom meets its tolerance, and then runs its whole default budget of 10000 updates
/// (seconds per run); the properties hold for its best assignment so far all the same, and the
/// repair that makes it connected is what is under test.
fn params() -> PipelineParams {
    PipelineParams { darp: DarpParams { max_iterations: 300, ..DarpParams::default() }, ..PipelineParams::default() }
}

fn deaths(list: &[(usize, DeathStage)]) -> PipelineParams {
    PipelineParams { deaths: list.iter().map(|&(robot, stage)| Death { robot, stage }).collect(), ..params() }
}

/// The building: a 3-cell-wide corridor along the middle of a 40x60 floor, four rooms north of
/// it and three south, each with a 2-cell door onto the corridor, a closet of 3x3 cells walled
/// off from everything (a second free component, so "unreachable" is exercised) and a pillar
/// in the largest room.
fn building() -> Floor {
    let (h, w) = (40, 60);
    let mut free = vec![false; h * w];
    let mut open = |r0: usize, r1: usize, c0: usize, c1: usize| {
        for r in r0..r1 {
            for c in c0..c1 {
                free[r * w + c] = true;
            }
        }
    };
    // Corridor, rows 18..21.
    open(18, 21, 1, w - 1);
    // North rooms, rows 1..17 (wall row 17), separated by one-cell walls.
    for (c0, c1, door) in [(1, 15, 6), (16, 30, 20), (31, 45, 40), (46, 59, 50)] {
        open(1, 17, c0, c1);
        open(17, 18, door, door + 2);
    }
    // South rooms, rows 22..35 (wall row 21), the first one large; the closet in the corner.
    for (c0, c1, door) in [(1, 30, 10), (31, 45, 33), (46, 59, 55)] {
        open(22, 35, c0, c1);
        open(21, 22, door, door + 2);
    }
    open(36, 39, 1, 4);
    let mut floor_free = free;
    // A pillar in the large south room.
    for r in 26..30 {
        for c in 12..16 {
            floor_free[r * w + c] = false;
        }
    }
    Floor::new(h, w, floor_free, CELL_M).unwrap()
}

/// A random obstacle floor: a border of wall, rectangles of wall and single wall cells.
fn obstacle_floor(h: usize, w: usize, rects: &[(f64, f64, usize, usize)], dots: &[u16]) -> Floor {
    let mut free = vec![true; h * w];
    for r in 0..h {
        for c in 0..w {
            if r == 0 || c == 0 || r == h - 1 || c == w - 1 {
                free[r * w + c] = false;
            }
        }
    }
    for &(fr, fc, rh, rw) in rects {
        let (r0, c0) = ((fr * h as f64) as usize, (fc * w as f64) as usize);
        for r in r0..(r0 + rh).min(h) {
            for c in c0..(c0 + rw).min(w) {
                free[r * w + c] = false;
            }
        }
    }
    for &d in dots {
        free[usize::from(d) % (h * w)] = false;
    }
    Floor::new(h, w, free, CELL_M).unwrap()
}

/// The cells of `labels` equal to `label`, and whether they form one 4-connected piece.
fn connected(floor: &Floor, labels: &[u32], label: u32) -> bool {
    let cells: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == label).collect();
    let Some(&first) = cells.first() else { return false };
    let reached = floor.distances_from(&[first], |i| labels[i] == label);
    cells.iter().all(|&i| reached[i] != u32::MAX)
}

/// Labels numbered 1..=n in row-major order of their first cell.
fn numbered_by_first_cell(labels: &[u32]) -> bool {
    let mut next = 1;
    for &l in labels {
        if l == next {
            next += 1;
        } else if l > next {
            return false;
        }
    }
    true
}

/// Every property a finished run must have, whatever the method.
fn check_outcome(floor: &Floor, robots: usize, dead: &[usize], outcome: &PartitionOutcome) {
    let (component, unreachable) = floor.largest_component().unwrap();
    let survivors: Vec<usize> = (0..robots).filter(|r| !dead.contains(r)).collect();
    let n = survivors.len();
    let method = outcome.method;

    // Parts: exactly the component's free cells, labels 1..=n, each used, numbered by first cell.
    assert_eq!(outcome.parts.len(), floor.len());
    for i in 0..floor.len() {
        assert_eq!(outcome.parts[i] > 0, component.is_free(i), "{method:?}: cell {i} labelled {} in parts", outcome.parts[i]);
    }
    assert_eq!(outcome.unreachable_cells, unreachable);
    assert_eq!(outcome.part_cells.len(), n, "{method:?}: {n} survivors of {robots}, {} parts", outcome.part_cells.len());
    assert!(outcome.parts.iter().all(|&p| p as usize <= n));
    assert!(numbered_by_first_cell(&outcome.parts), "{method:?}: parts not numbered by first cell");
    for p in 1..=n as u32 {
        let cells = outcome.parts.iter().filter(|&&l| l == p).count();
        assert_eq!(outcome.part_cells[p as usize - 1], cells, "{method:?}: part {p} cell count");
        assert!(cells > 0, "{method:?}: part {p} is empty");
        assert!(connected(floor, &outcome.parts, p), "{method:?}: part {p} is not 4-connected");
    }
    assert_eq!(outcome.part_cells.iter().sum::<usize>(), component.free_count());

    // Robots: one part each, a permutation of the survivors.
    let mut assigned = outcome.part_robot.clone();
    assigned.sort_unstable();
    assert_eq!(assigned, survivors, "{method:?}: part_robot {:?}", outcome.part_robot);
    assert_eq!(outcome.start_cells.len(), robots);
    assert_eq!(outcome.robot_cells.len(), robots);
    assert!(outcome.start_cells.iter().all(|&c| component.is_free(c)));
    assert_eq!(outcome.start_cells.iter().collect::<BTreeSet<_>>().len(), robots, "{method:?}: two robots start on one cell");

    // Regions: the same cells, counts agreeing, every label used and 4-connected.
    assert_eq!(outcome.regions.len(), floor.len());
    for i in 0..floor.len() {
        assert_eq!(outcome.regions[i] > 0, outcome.parts[i] > 0, "{method:?}: cell {i} in regions and parts differ");
    }
    assert!(numbered_by_first_cell(&outcome.regions), "{method:?}: regions not numbered by first cell");
    let region_count = outcome.region_cells.len();
    assert_eq!(outcome.regions.iter().copied().max().unwrap_or(0) as usize, region_count);
    for r in 1..=region_count as u32 {
        let cells = outcome.regions.iter().filter(|&&l| l == r).count();
        assert_eq!(outcome.region_cells[r as usize - 1], cells, "{method:?}: region {r} cell count");
        assert!(cells > 0, "{method:?}: region {r} is empty");
        assert!(connected(floor, &outcome.regions, r), "{method:?}: region {r} is not 4-connected");
    }
    // part_regions: the regions each part's cells carry.
    assert_eq!(outcome.part_regions.len(), n);
    for p in 1..=n as u32 {
        let seen: Vec<u32> =
            (0..floor.len()).filter(|&i| outcome.parts[i] == p).map(|i| outcome.regions[i]).collect::<BTreeSet<_>>().into_iter().collect();
        assert_eq!(outcome.part_regions[p as usize - 1], seen, "{method:?}: part {p}'s regions");
    }
    for b in &outcome.boundaries {
        assert!(b.a < b.b && b.b as usize <= region_count && b.length > 0, "{method:?}: boundary {b:?}");
    }
    match method {
        Method::Mbcp => {
            // A part is a union of whole regions (the GA partitions the topological graph).
            let mut part_of_region = vec![0u32; region_count + 1];
            for i in 0..floor.len() {
                let (p, r) = (outcome.parts[i], outcome.regions[i] as usize);
                if r > 0 {
                    assert!(part_of_region[r] == 0 || part_of_region[r] == p, "mbcp: region {r} lies in two parts");
                    part_of_region[r] = p;
                }
            }
            assert!(outcome.doors_cut.is_some());
            assert!(region_count >= n);
        }
        Method::Darp => assert_eq!(outcome.regions, outcome.parts, "darp's regions are its parts"),
        Method::Kh => assert!(outcome.doors_cut.is_none()),
    }
}

#[test]
fn every_method_partitions_the_building_for_two_to_ten_robots() {
    let floor = building();
    let (component, unreachable) = floor.largest_component().unwrap();
    assert_eq!(unreachable, 9, "the closet is the only other component");
    assert!(component.free_count() > 1000);
    for method in Method::ALL {
        for robots in 2..=10 {
            let seed = 7 + robots as u64;
            let outcome = run(&floor, method, robots, seed, params()).unwrap_or_else(|e| panic!("{method:?} with {robots} robots: {e}"));
            check_outcome(&floor, robots, &[], &outcome);
        }
    }
}

#[test]
fn runs_are_deterministic() {
    let floor = building();
    for method in Method::ALL {
        let first = run(&floor, method, 5, 3, params()).unwrap();
        let second = run(&floor, method, 5, 3, params()).unwrap();
        assert_eq!(first, second, "{method:?}: the same inputs gave different outcomes");
        // A clone taken mid-run finishes the same way (a benchmark times stages on clones).
        let mut pipeline = Pipeline::new(&floor, method, 5, 3, params()).unwrap();
        pipeline.run_next_stage().unwrap();
        let mut clone = pipeline.clone();
        while pipeline.run_next_stage().unwrap().is_some() {}
        while clone.run_next_stage().unwrap().is_some() {}
        assert_eq!(pipeline.finish().unwrap(), first);
        assert_eq!(clone.finish().unwrap(), first);
    }
}

#[test]
fn mbcp_parts_do_not_depend_on_the_start() {
    let floor = building();
    let at = |row: usize, col: usize| PipelineParams { start: Some(floor.index(row, col)), ..params() };
    for robots in [3, 6] {
        let reference = run(&floor, Method::Mbcp, robots, 11, at(19, 2)).unwrap();
        for (row, col) in [(19, 57), (5, 5), (30, 50), (24, 20)] {
            let other = run(&floor, Method::Mbcp, robots, 11, at(row, col)).unwrap();
            assert_ne!(other.start_cells, reference.start_cells);
            assert_eq!(other.parts, reference.parts, "{robots} robots from ({row}, {col}): different parts");
            assert_eq!(other.regions, reference.regions);
            check_outcome(&floor, robots, &[], &other);
        }
        // Without a start the seed draws one: still the same parts.
        let drawn = run(&floor, Method::Mbcp, robots, 11, params()).unwrap();
        assert_eq!(drawn.parts, reference.parts);
    }
}

#[test]
fn a_death_at_any_stage_leaves_one_part_fewer() {
    let floor = building();
    for method in Method::ALL {
        for stage in [DeathStage::BeforeVoronoi, DeathStage::AfterCellKnown] {
            for robot in [0, 2, 4] {
                let outcome = run(&floor, method, 5, 2, deaths(&[(robot, stage)]))
                    .unwrap_or_else(|e| panic!("{method:?}, robot {robot} dying {stage:?}: {e}"));
                check_outcome(&floor, 5, &[robot], &outcome);
            }
        }
        // Two deaths at different stages.
        let outcome = run(&floor, method, 6, 2, deaths(&[(1, DeathStage::BeforeVoronoi), (5, DeathStage::AfterCellKnown)])).unwrap();
        check_outcome(&floor, 6, &[1, 5], &outcome);
        // One robot left.
        let outcome = run(&floor, method, 2, 2, deaths(&[(0, DeathStage::AfterCellKnown)])).unwrap();
        check_outcome(&floor, 2, &[0], &outcome);
        assert_eq!(outcome.part_robot, vec![1]);
    }
}

#[test]
fn bad_requests_are_named_errors() {
    let floor = building();
    let free = floor.largest_component().unwrap().0.free_count();
    for method in Method::ALL {
        let new = |robots: usize, params: PipelineParams| Pipeline::new(&floor, method, robots, 1, params).map(|_| ()).unwrap_err();
        assert_eq!(new(0, params()), PartitionError::ZeroRobots);
        // The closet's cells do not count: only the largest component is shared.
        assert_eq!(new(free + 1, params()), PartitionError::TooManyRobots { robots: free + 1, free_cells: free });
        assert!(matches!(
            new(3, deaths(&[(3, DeathStage::BeforeVoronoi)])),
            PartitionError::InvalidParameter { name: "kill", ref reason } if reason.contains("robot 3")
        ));
        assert!(matches!(
            new(2, deaths(&[(0, DeathStage::BeforeVoronoi), (1, DeathStage::AfterCellKnown)])),
            PartitionError::InvalidParameter { name: "kill", .. }
        ));
        // The same robot named twice is still one death: one survivor remains.
        assert!(Pipeline::new(&floor, method, 2, 1, deaths(&[(0, DeathStage::BeforeVoronoi), (0, DeathStage::AfterCellKnown)])).is_ok());
        let walls = Floor::from_ascii(&["###", "###"], CELL_M).unwrap();
        assert_eq!(Pipeline::new(&walls, method, 1, 1, params()).map(|_| ()).unwrap_err(), PartitionError::NoFreeCell);
    }
    // mbcp's start must be a free cell of the partitioned component (not the closet).
    let closet = PipelineParams { start: Some(floor.index(37, 2)), ..params() };
    assert!(matches!(
        Pipeline::new(&floor, Method::Mbcp, 2, 1, closet).map(|_| ()).unwrap_err(),
        PartitionError::InvalidParameter { name: "start", ref reason } if reason.contains("largest free component")
    ));
    let on_wall = PipelineParams { start: Some(floor.index(0, 0)), ..params() };
    assert!(matches!(
        Pipeline::new(&floor, Method::Mbcp, 2, 1, on_wall).map(|_| ()).unwrap_err(),
        PartitionError::InvalidParameter { name: "start", .. }
    ));
    // kh and darp draw their own cells and ignore the start.
    let closet = PipelineParams { start: Some(floor.index(37, 2)), ..params() };
    assert!(Pipeline::new(&floor, Method::Kh, 2, 1, closet).is_ok());
    // Finishing early is a named host bug, not a panic.
    let pipeline = Pipeline::new(&floor, Method::Mbcp, 2, 1, params()).unwrap();
    assert!(matches!(pipeline.finish().unwrap_err(), PartitionError::StageOrder(_)));
}

fn method_strategy() -> impl Strategy<Value = Method> {
    prop_oneof![Just(Method::Mbcp), Just(Method::Kh), Just(Method::Darp)]
}

fn floor_strategy() -> impl Strategy<Value = Floor> {
    (
        12usize..=60,
        12usize..=60,
        proptest::collection::vec((0.0..1.0f64, 0.0..1.0f64, 1usize..14, 1usize..14), 0..10),
        proptest::collection::vec(any::<u16>(), 0..60),
    )
        .prop_map(|(h, w, rects, dots)| obstacle_floor(h, w, &rects, &dots))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn random_floors_are_partitioned_into_connected_covering_parts(
        floor in floor_strategy(),
        method in method_strategy(),
        robots in 2usize..=10,
        seed in any::<u64>(),
    ) {
        let free = floor.largest_component().map(|(c, _)| c.free_count()).unwrap_or(0);
        match run(&floor, method, robots, seed, params()) {
            Ok(outcome) => {
                prop_assert!(robots <= free);
                        check_outcome(&floor, robots, &[], &outcome);
            }
            Err(PartitionError::NoFreeCell) => prop_assert_eq!(free, 0),
            Err(PartitionError::TooManyRobots { robots: r, free_cells }) => {
                prop_assert_eq!((r, free_cells), (robots, free));
                prop_assert!(robots > free);
            }
            Err(e) => prop_assert!(false, "{:?} with {} robots on a floor with {} free cells: {}", method, robots, free, e),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    #[test]
    fn random_floors_with_a_death_give_one_part_fewer(
        floor in floor_strategy(),
        method in method_strategy(),
        robots in 2usize..=10,
        dead in any::<prop::sample::Index>(),
        early in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let free = floor.largest_component().map(|(c, _)| c.free_count()).unwrap_or(0);
        prop_assume!(robots <= free);
        let dead = dead.index(robots);
        let stage = if early { DeathStage::BeforeVoronoi } else { DeathStage::AfterCellKnown };
        let outcome = run(&floor, method, robots, seed, deaths(&[(dead, stage)]));
        let outcome = outcome.map_err(|e| TestCaseError::fail(format!("{method:?}, {robots} robots, {dead} dying {stage:?}: {e}")))?;
        check_outcome(&floor, robots, &[dead], &outcome);
    }
}

proptest! {
    // mbcp is the slow method (its GA): fewer cases, three runs each.
    #![proptest_config(ProptestConfig { cases: 16, ..ProptestConfig::default() })]

    #[test]
    fn mbcp_on_random_floors_ignores_the_start_and_repeats_itself(
        floor in floor_strategy(),
        robots in 2usize..=10,
        a in any::<prop::sample::Index>(),
        b in any::<prop::sample::Index>(),
        seed in any::<u64>(),
    ) {
        let component = floor.largest_component().map(|(c, _)| c);
        prop_assume!(component.is_ok());
        let component = component.unwrap();
        let free: Vec<usize> = (0..floor.len()).filter(|&i| component.is_free(i)).collect();
        prop_assume!(robots <= free.len());
        let at = |cell: usize| PipelineParams { start: Some(cell), ..params() };
        let first = run(&floor, Method::Mbcp, robots, seed, at(free[a.index(free.len())])).unwrap();
        let second = run(&floor, Method::Mbcp, robots, seed, at(free[b.index(free.len())])).unwrap();
        prop_assert_eq!(&first.parts, &second.parts);
        prop_assert_eq!(&first.regions, &second.regions);
        let again = run(&floor, Method::Mbcp, robots, seed, at(free[a.index(free.len())])).unwrap();
        prop_assert_eq!(first, again);
    }
}
