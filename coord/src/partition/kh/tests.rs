use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::partition::dispersion::{compact_start, disperse, DispersionParams};
use crate::partition::score::BalanceStats;

/// The wall-cut case of the thesis's figure 6.5: robot 0 stands west of a wall that reaches down
/// from the north edge and turns east at its foot, and its Voronoi cell reaches past the wall.
const WALL_CUT: [&str; 8] = [
    "......#.......",
    "......#.......",
    "......#.......",
    "......#.......",
    "......##......",
    "..............",
    "..............",
    "..............",
];

fn is_boundary(floor: &Floor, mask: &[bool], cell: CellIndex) -> bool {
    let (row, col) = floor.row_col(cell);
    let (row, col) = (row as isize, col as isize);
    [(row - 1, col), (row + 1, col), (row, col - 1), (row, col + 1)]
        .into_iter()
        .any(|(r, c)| !floor.is_free_at(r, c) || !mask[floor.index(r as usize, c as usize)])
}

/// Checks a walk: it starts at `start`, stays in the territory, moves between 4-adjacent cells
/// and passes every boundary cell it can reach.
fn check_walk(floor: &Floor, mask: &[bool], start: CellIndex, path: &[CellIndex]) {
    assert_eq!(path.first(), Some(&start));
    for pair in path.windows(2) {
        assert!(floor.neighbours4(pair[0]).any(|n| n == pair[1]), "{} -> {}", pair[0], pair[1]);
    }
    assert!(path.iter().all(|&c| mask[c] && floor.is_free(c)));
    let reach = floor.distances_from(&[start], |c| mask[c]);
    let mut visited = vec![false; floor.len()];
    for &c in path {
        visited[c] = true;
    }
    for cell in 0..floor.len() {
        if reach[cell] != u32::MAX && is_boundary(floor, mask, cell) {
            assert!(visited[cell], "boundary cell {cell} not visited");
        }
    }
}

fn assert_partition(floor: &Floor, outcome: &KhOutcome, owners: &[usize]) {
    for cell in 0..floor.len() {
        assert_eq!(floor.is_free(cell), outcome.territory[cell] != 0, "cell {cell}");
    }
    let labels: Vec<u32> = {
        let mut l: Vec<u32> = outcome.territory.iter().copied().filter(|&l| l > 0).collect();
        l.sort_unstable();
        l.dedup();
        l
    };
    assert_eq!(labels, owners.iter().map(|&r| r as u32 + 1).collect::<Vec<_>>());
    for &label in &labels {
        let (_, sizes) = floor.components_of(|c| outcome.territory[c] == label);
        assert_eq!(sizes.len(), 1, "territory {label} is not 4-connected");
    }
}

/// A random floor of `height` x `width` cells with blocked cells drawn by `mask`, reduced to its
/// largest component.
fn random_floor(height: usize, width: usize, mask: &[bool]) -> Floor {
    Floor::new(height, width, mask.to_vec(), 1.0).unwrap().largest_component().unwrap().0
}

fn pick_robots(floor: &Floor, picks: &[usize]) -> Vec<CellIndex> {
    let free: Vec<CellIndex> = (0..floor.len()).filter(|&c| floor.is_free(c)).collect();
    let mut robots: Vec<CellIndex> = Vec::new();
    for &p in picks {
        let cell = free[p % free.len()];
        if !robots.contains(&cell) {
            robots.push(cell);
        }
    }
    robots
}

#[test]
fn voronoi_cells_are_euclidean_and_ignore_walls() {
    let floor = Floor::from_ascii(&[".....", "..#..", "....."], 1.0).unwrap();
    let cells = voronoi_cells(&floor, &[floor.index(1, 1), floor.index(1, 3)]);
    // Column 2 is equidistant: the lower index; the wall cell is 0.
    assert_eq!(cells, vec![1, 1, 1, 2, 2, 1, 1, 0, 2, 2, 1, 1, 1, 2, 2]);
    assert_eq!(voronoi_cells(&floor, &[]), vec![0; 15]);
}

#[test]
fn discovery_splits_a_cell_by_its_walls() {
    let floor = Floor::from_ascii(&WALL_CUT, 1.0).unwrap();
    let cells = voronoi_cells(&floor, &[floor.index(1, 5), floor.index(6, 10), floor.index(1, 12)]);
    let discovery = discover_cell(&floor, &cells, 1, floor.index(1, 5));
    assert!(discovery.territory.contains(&floor.index(1, 5)));
    assert_eq!(discovery.portions, vec![vec![7, 8, 21, 22, 35, 36, 49, 50]]);
    let elsewhere = discover_cell(&floor, &cells, 1, floor.index(0, 7));
    assert!(elsewhere.territory.contains(&7));
    assert_eq!(elsewhere.portions.len(), 1);
}

#[test]
fn the_cut_off_portion_goes_to_the_neighbour_with_less_area() {
    let floor = Floor::from_ascii(&WALL_CUT, 1.0).unwrap();
    // Rank 1 in the south-east holds more than rank 2 in the north-east; the portion east of
    // the wall touches both, so the area, not the rank, decides.
    let robots = [floor.index(1, 5), floor.index(6, 10), floor.index(1, 12)];
    let outcome = kh(&floor, &robots, &[]).unwrap();
    assert_eq!(outcome.auctions.len(), 1);
    let auction = &outcome.auctions[0];
    assert_eq!(auction.auctioneer, 0);
    assert_eq!(auction.portion_cells, vec![7, 8, 21, 22, 35, 36, 49, 50]);
    assert_eq!(auction.bids, vec![(1, 30), (2, 20)]);
    assert_eq!(auction.winner, 2);
    assert!(auction.portion_cells.iter().all(|&c| outcome.territory[c] == 3));
    assert_eq!(outcome.areas(), vec![48, 30, 28]);
    assert_partition(&floor, &outcome, &[0, 1, 2]);
    // Every robot walked its bounds, and the winner walked again.
    assert!(outcome.walked_cells.iter().all(|&w| w > 0));
}

#[test]
fn bids_need_contact_and_the_lowest_bid_wins_ties_low() {
    let floor = Floor::from_ascii(&["....."], 1.0).unwrap();
    assert_eq!(bid(&floor, &[2], |c| c == 1, 7), Some(7));
    assert_eq!(bid(&floor, &[3], |c| c == 1, 7), None);
    assert_eq!(auction_winner(&[(0, 5), (1, 3), (2, 3)]), Some(1));
    assert_eq!(auction_winner(&[]), None);
}

#[test]
fn the_walk_of_a_corridor_goes_to_the_end_and_back() {
    let floor = Floor::from_ascii(&["#######", "#.....#", "#######"], 1.0).unwrap();
    let mask = vec![true; floor.len()];
    let path = boundary_walk(&floor, &mask, 8);
    assert_eq!(path, vec![8, 9, 10, 11, 12, 11, 10, 9, 8]);
    assert_eq!(boundary_walk(&floor, &mask, 0), Vec::<CellIndex>::new());
    let single = Floor::from_ascii(&["."], 1.0).unwrap();
    assert_eq!(boundary_walk(&single, &[true], 0), vec![0]);
}

#[test]
fn the_walk_visits_every_boundary_cell_of_a_simple_territory() {
    // An L-shaped territory (the cells marked true) on an open floor: its bounds are other
    // robots' cells, not walls, and one of its corners is concave.
    let floor = Floor::from_ascii(&["........", "........", "........", "........", "........", "........"], 1.0).unwrap();
    let mut mask = vec![false; floor.len()];
    for row in 1..5 {
        for col in 1..3 {
            mask[floor.index(row, col)] = true;
        }
    }
    for col in 3..7 {
        mask[floor.index(4, col)] = true;
        mask[floor.index(3, col)] = true;
    }
    let start = floor.index(4, 5);
    let path = boundary_walk(&floor, &mask, start);
    check_walk(&floor, &mask, start, &path);
    // The m-line goes north to (3, 5); the wall following ends where it began.
    assert_eq!(path[1], floor.index(3, 5));
    assert_eq!(path.last(), Some(&floor.index(3, 5)));
}

#[test]
fn the_walk_goes_round_a_pillar_too() {
    let floor = Floor::from_ascii(&[".......", ".......", "..##...", "..##...", ".......", "......."], 1.0).unwrap();
    let mask = vec![true; floor.len()];
    let start = floor.index(5, 6);
    let path = boundary_walk(&floor, &mask, start);
    check_walk(&floor, &mask, start, &path);
    for cell in [floor.index(1, 2), floor.index(2, 4), floor.index(4, 3), floor.index(3, 1)] {
        assert!(path.contains(&cell), "pillar neighbour {cell} missed");
    }
}

#[test]
fn a_robot_dead_before_the_voronoi_step_is_no_generator() {
    let floor = Floor::from_ascii(&WALL_CUT, 1.0).unwrap();
    let robots = [floor.index(1, 5), floor.index(6, 10), floor.index(1, 12)];
    let outcome = kh(&floor, &robots, &[Death { robot: 1, stage: DeathStage::BeforeVoronoi }]).unwrap();
    assert!(!outcome.voronoi.contains(&2));
    assert_partition(&floor, &outcome, &[0, 2]);
    assert_eq!(outcome.walked_cells[1], 0);
    let without = kh(&floor, &[robots[0], robots[2]], &[]).map(|o| relabel(o, &[0, 2])).unwrap();
    assert_eq!(outcome.dead, vec![1]);
    assert_eq!(outcome, KhOutcome { dead: vec![1], ..without });
}

/// An outcome of a fleet of `ranks.len()` robots seen as the ranks `ranks` of a larger fleet.
fn relabel(outcome: KhOutcome, ranks: &[usize]) -> KhOutcome {
    let label = |l: u32| if l == 0 { 0 } else { ranks[l as usize - 1] as u32 + 1 };
    let size = ranks.iter().max().map_or(0, |m| m + 1);
    let mut walked_cells = vec![0; size];
    for (i, &r) in ranks.iter().enumerate() {
        walked_cells[r] = outcome.walked_cells[i];
    }
    KhOutcome {
        voronoi: outcome.voronoi.into_iter().map(label).collect(),
        territory: outcome.territory.into_iter().map(label).collect(),
        auctions: outcome
            .auctions
            .into_iter()
            .map(|a| Auction {
                round: a.round,
                auctioneer: ranks[a.auctioneer],
                portion_cells: a.portion_cells,
                bids: a.bids.into_iter().map(|(r, b)| (ranks[r], b)).collect(),
                winner: ranks[a.winner],
            })
            .collect(),
        walked_cells,
        dead: outcome.dead.into_iter().map(|r| ranks[r]).collect(),
    }
}

#[test]
fn a_robot_dead_once_its_cell_is_known_has_its_cell_auctioned() {
    let floor = Floor::from_ascii(&WALL_CUT, 1.0).unwrap();
    let robots = [floor.index(1, 5), floor.index(6, 10), floor.index(1, 12)];
    let outcome = kh(&floor, &robots, &[Death { robot: 0, stage: DeathStage::AfterCellKnown }]).unwrap();
    assert!(outcome.voronoi.contains(&1));
    assert_partition(&floor, &outcome, &[1, 2]);
    assert_eq!(outcome.walked_cells[0], 0);
    assert_eq!(outcome.dead, vec![0]);
    // Robot 0's cell is swept once the survivors' own auctions are over: its pieces are
    // auctioned by the lowest survivor, after every auction of the survivors' own portions.
    let cell0: Vec<CellIndex> = (0..floor.len()).filter(|&c| outcome.voronoi[c] == 1).collect();
    let swept: Vec<&Auction> = outcome.auctions.iter().filter(|a| a.portion_cells.iter().all(|c| cell0.contains(c))).collect();
    assert!(swept.len() >= 2, "{:?}", outcome.auctions);
    assert!(swept.iter().all(|a| a.auctioneer == 1));
    assert_eq!(swept.iter().map(|a| a.portion_cells.len()).sum::<usize>(), cell0.len());
    let first_swept = outcome.auctions.iter().position(|a| a.portion_cells.iter().all(|c| cell0.contains(c))).unwrap();
    assert!(outcome.auctions[first_swept..].iter().all(|a| a.portion_cells.iter().all(|c| cell0.contains(c))));
}

#[test]
fn a_robot_dead_in_an_auction_loses_what_it_held_and_keeps_no_bid() {
    let floor = Floor::from_ascii(&WALL_CUT, 1.0).unwrap();
    let robots = [floor.index(1, 5), floor.index(6, 10), floor.index(1, 12)];
    let alive = kh(&floor, &robots, &[]).unwrap();
    let first = alive.auctions.first().expect("the floor has portions to sell").clone();
    for victim in 0..3 {
        let outcome = kh(&floor, &robots, &[Death { robot: victim, stage: DeathStage::InAuction }]).unwrap();
        if outcome.dead.is_empty() {
            // Nobody else ever auctioned: the victim was never called.
            assert!(alive.auctions.iter().all(|a| a.auctioneer == victim));
            continue;
        }
        assert_eq!(outcome.dead, vec![victim]);
        let survivors: Vec<usize> = (0..3).filter(|&r| r != victim).collect();
        assert_partition(&floor, &outcome, &survivors);
        assert_eq!(outcome.walked_cells[victim], 0);
        // It never bid once called: the first auction by another robot has no bid from it.
        let called = outcome.auctions.iter().find(|a| a.auctioneer != victim).unwrap();
        assert!(called.bids.iter().all(|&(r, _)| r != victim));
        if first.auctioneer != victim {
            assert_eq!(called.portion_cells, first.portion_cells);
        }
    }
}

#[test]
fn unreachable_portions_go_back_to_their_auctioneer() {
    // Two components: robot 1's cell reaches into the one nobody stands in.
    let floor = Floor::from_ascii(&["..#.."], 1.0).unwrap();
    let outcome = kh(&floor, &[0, 1], &[]).unwrap();
    assert_eq!(outcome.territory, vec![1, 2, 0, 2, 2]);
    assert_eq!(outcome.auctions, vec![Auction { round: 1, auctioneer: 1, portion_cells: vec![3, 4], bids: vec![], winner: 1 }]);
}

#[test]
fn bad_requests_are_named_errors() {
    let floor = Floor::from_ascii(&["...", ".#."], 1.0).unwrap();
    assert_eq!(kh(&floor, &[], &[]), Err(PartitionError::ZeroRobots));
    assert!(matches!(kh(&floor, &[4], &[]), Err(PartitionError::InvalidParameter { name: "robots", .. })));
    assert!(matches!(kh(&floor, &[0, 0], &[]), Err(PartitionError::InvalidParameter { name: "robots", .. })));
    assert!(matches!(kh(&floor, &[99], &[]), Err(PartitionError::InvalidParameter { name: "robots", .. })));
    let death = Death { robot: 3, stage: DeathStage::BeforeVoronoi };
    assert!(matches!(kh(&floor, &[0], &[death]), Err(PartitionError::InvalidParameter { name: "deaths", .. })));
    let death = Death { robot: 0, stage: DeathStage::AfterCellKnown };
    assert_eq!(kh(&floor, &[0], &[death]), Err(PartitionError::ZeroRobots));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn kh_territories_partition_the_floor(
        mask in proptest::collection::vec(proptest::bool::weighted(0.75), 12 * 16),
        picks in proptest::collection::vec(0usize..1000, 1..7),
    ) {
        let floor = random_floor(12, 16, &mask);
        let robots = pick_robots(&floor, &picks);
        let outcome = kh(&floor, &robots, &[]).unwrap();
        let ranks: Vec<usize> = (0..robots.len()).collect();
        assert_partition(&floor, &outcome, &ranks);
        for (rank, &cell) in robots.iter().enumerate() {
            prop_assert_eq!(outcome.territory[cell], rank as u32 + 1);
        }
        prop_assert_eq!(outcome.areas().iter().sum::<usize>(), floor.free_count());
        prop_assert!(outcome.auctions.iter().all(|a| !a.bids.is_empty()));
        prop_assert_eq!(&outcome, &kh(&floor, &robots, &[]).unwrap());
    }

    #[test]
    fn survivors_share_the_floor_between_them(
        mask in proptest::collection::vec(proptest::bool::weighted(0.75), 12 * 16),
        picks in proptest::collection::vec(0usize..1000, 2..7),
        victim in 0usize..7,
        late in 0usize..3,
    ) {
        let floor = random_floor(12, 16, &mask);
        let robots = pick_robots(&floor, &picks);
        prop_assume!(robots.len() >= 2);
        let victim = victim % robots.len();
        let stage = [DeathStage::BeforeVoronoi, DeathStage::AfterCellKnown, DeathStage::InAuction][late];
        let outcome = kh(&floor, &robots, &[Death { robot: victim, stage }]).unwrap();
        // An auction victim nobody called survives.
        prop_assert!(outcome.dead == vec![victim] || (stage == DeathStage::InAuction && outcome.dead.is_empty()));
        let survivors: Vec<usize> = (0..robots.len()).filter(|r| !outcome.dead.contains(r)).collect();
        assert_partition(&floor, &outcome, &survivors);
        if !outcome.dead.is_empty() {
            prop_assert_eq!(outcome.walked_cells[victim], 0);
        }
    }

    #[test]
    fn walks_visit_every_reachable_boundary_cell(
        mask in proptest::collection::vec(proptest::bool::weighted(0.7), 10 * 12),
        territory in proptest::collection::vec(proptest::bool::weighted(0.8), 10 * 12),
        pick in 0usize..1000,
    ) {
        let floor = Floor::new(10, 12, mask, 1.0).unwrap();
        let inside: Vec<CellIndex> = (0..floor.len()).filter(|&c| floor.is_free(c) && territory[c]).collect();
        prop_assume!(!inside.is_empty());
        let start = inside[pick % inside.len()];
        let path = boundary_walk(&floor, &territory, start);
        check_walk(&floor, &territory, start, &path);
        // Each crack is passed once per contour, plus the m-line and the transits.
        prop_assert!(path.len() <= 1 + 4 * floor.len() + floor.len() * floor.len());
    }
}

/// A floor of rooms: twelve rooms of 3.5 m x 5.5 m at 0.5 m per cell, six each side of a 2.5 m
/// corridor, each with a 1 m door onto it.
fn rooms_floor() -> Floor {
    let (height, width) = (31, 49);
    let mut free = vec![false; height * width];
    for row in 1..height - 1 {
        for col in 1..width - 1 {
            let wall_row = row == 12 || row == 18;
            let wall_col = col % 8 == 0 && !(13..=17).contains(&row);
            let door = wall_row && (col % 8 == 3 || col % 8 == 4);
            free[row * width + col] = (!wall_row && !wall_col) || door;
        }
    }
    Floor::new(height, width, free, 0.5).unwrap()
}

/// Prints KH's imbalance (the CV of the territories' areas) on [`rooms_floor`] with 5 robots over
/// 20 seeds, for three starts: the compact start of step 1 around a random free cell, the
/// same around the middle of the corridor, and robots placed uniformly at random (the thesis's
/// KH runs, 6.8.2). Only sanity is asserted; the numbers are for the docs.
#[test]
fn kh_imbalance_on_a_floor_of_rooms() {
    let floor = rooms_floor();
    assert_eq!(floor.components().1.len(), 1);
    let n = 5;
    let runs = 20;
    let params = DispersionParams::default();
    let free: Vec<CellIndex> = (0..floor.len()).filter(|&c| floor.is_free(c)).collect();
    let (mut anywhere, mut in_corridor, mut random) = (Vec::new(), Vec::new(), Vec::new());
    let cv_of = |robots: &[CellIndex], into: &mut Vec<f64>| {
        let outcome = kh(&floor, robots, &[]).unwrap();
        assert_partition(&floor, &outcome, &(0..n).collect::<Vec<_>>());
        let areas: Vec<f64> = outcome.areas().iter().map(|&a| a as f64).collect();
        into.push(BalanceStats::of(&areas).unwrap().cv);
    };
    for seed in 0..runs {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let corridor = floor.index(rng.random_range(13..=17), rng.random_range(1..=47));
        for (start, into) in [(None, &mut anywhere), (Some(corridor), &mut in_corridor)] {
            let starts = compact_start(&floor, n, start, seed).unwrap();
            cv_of(&disperse(&floor, &starts, &params).unwrap().cells, into);
        }
        let mut robots = Vec::new();
        while robots.len() < n {
            let cell = free[rng.random_range(0..free.len())];
            if !robots.contains(&cell) {
                robots.push(cell);
            }
        }
        cv_of(&robots, &mut random);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    println!(
        "KH on {} m² of rooms, {n} robots, {runs} seeds, area CV mean (max): dispersed from a random cell {:.3} ({:.3}), \
         dispersed from the corridor {:.3} ({:.3}), placed at random {:.3} ({:.3})",
        floor.free_count() as f64 * floor.cell_area_m2(),
        mean(&anywhere),
        max(&anywhere),
        mean(&in_corridor),
        max(&in_corridor),
        mean(&random),
        max(&random)
    );
    // The CV of n areas (sample SD, as everywhere in the chapter) is at most sqrt(n), reached
    // when one robot holds everything.
    for cv in anywhere.iter().chain(&in_corridor).chain(&random) {
        assert!(cv.is_finite() && *cv >= 0.0 && *cv <= (n as f64).sqrt() + 1e-9, "{cv}");
    }
    // Voronoi cells of scattered robots are never all equal on this floor.
    assert!(mean(&random) > 0.0);
}
