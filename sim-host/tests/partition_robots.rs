//! The partitioning robots (steps 1-4 as nodes, `sim_host::partition`) come to exactly the
//! result of the fleet-wide functions the simulated pipeline uses (`disperse`, then `kh`): the
//! same cells after dispersion, the same territories, the same walks; and the result does not
//! depend on the order in which messages from different senders arrive.

// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used)]

use coord::partition::dispersion::{compact_start, disperse, DispersionParams};
use coord::partition::kh::{kh, Death, DeathStage};
use coord::partition::{CellIndex, Floor};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim_host::partition::robot_stages;

/// Six rooms on two sides of a corridor, one door each, and a wall stub in the corridor: walls
/// cut most Voronoi cells apart, so step 4 has portions to sell.
fn rooms_floor() -> Floor {
    Floor::from_ascii(
        &[
            "##############################",
            "#........#.........#.........#",
            "#........#.........#.........#",
            "#........#.........#.........#",
            "#........#.........#.........#",
            "####..########..########..####",
            "#............................#",
            "#..............#.............#",
            "####..########..########..####",
            "#........#.........#.........#",
            "#........#.........#.........#",
            "#........#.........#.........#",
            "#........#.........#.........#",
            "##############################",
        ],
        0.5,
    )
    .unwrap()
}

/// A floor where a wall leaves a pocket no robot's territory touches at first.
fn pockets_floor() -> Floor {
    Floor::from_ascii(
        &[
            "..........#.........",
            "..........#.........",
            "..####....#....###..",
            "..#..#.........#.#..",
            "..#..#....#....#.#..",
            "..##.#....#....#....",
            "..........#.........",
        ],
        0.5,
    )
    .unwrap()
}

fn random_cells(floor: &Floor, n: usize, seed: u64) -> Vec<CellIndex> {
    let mut free: Vec<CellIndex> = (0..floor.len()).filter(|&c| floor.is_free(c)).collect();
    free.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    free.truncate(n);
    free
}

#[test]
fn kh_robots_reach_the_fleet_wide_result_in_any_delivery_order() {
    let mut auctions_held = 0;
    for floor in [rooms_floor(), pockets_floor()] {
        for n in 1..=6 {
            for seed in 0..4 {
                let starts = random_cells(&floor, n, seed);
                let expected = kh(&floor, &starts, &[]).unwrap();
                for delivery in [None, Some(seed), Some(seed + 100)] {
                    let got = robot_stages(&floor, &starts, None, delivery, &[]).unwrap();
                    assert_eq!(got.placed, starts);
                    assert_eq!(got.territory, expected.territory, "n {n} seed {seed} delivery {delivery:?}");
                    assert_eq!(got.walked_cells, expected.walked_cells, "n {n} seed {seed}");
                    assert_eq!(got.auctions, expected.auctions.len(), "n {n} seed {seed}");
                    assert_eq!(got.dispersion_steps, 0);
                    auctions_held += got.auctions;
                }
            }
        }
    }
    // The cases exercise step 4, not only step 3.
    assert!(auctions_held > 20, "{auctions_held}");
}

#[test]
fn dispersing_robots_rest_where_the_simulated_dispersion_leaves_them() {
    let floor = rooms_floor();
    // A short dispersion keeps the test fast; the rule is the same at any length.
    let params = DispersionParams { max_steps: 150, ..DispersionParams::default() };
    for n in [2, 4, 7] {
        let starts = compact_start(&floor, n, None, n as u64).unwrap();
        let dispersion = disperse(&floor, &starts, &params).unwrap();
        let expected = kh(&floor, &dispersion.cells, &[]).unwrap();
        for delivery in [None, Some(3)] {
            let got = robot_stages(&floor, &starts, Some(&params), delivery, &[]).unwrap();
            assert_eq!(got.dispersion_steps, dispersion.steps, "n {n}");
            assert_eq!(got.placed, dispersion.cells, "n {n}");
            assert_eq!(got.territory, expected.territory, "n {n}");
            assert_eq!(got.walked_cells, expected.walked_cells, "n {n}");
        }
    }
}

/// Every partition kill moment, on both floors, teams of 2-6 and three delivery orders: the
/// robots reach exactly `kh`'s result for the same death (territories, walks, auctions, who
/// died), and the survivors' territories are connected, disjoint and cover the floor.
#[test]
fn robots_killed_at_each_moment_leave_the_fleet_wide_result() {
    let mut fired = [0usize; 3];
    for floor in [rooms_floor(), pockets_floor()] {
        for n in 2..=6 {
            for seed in 0..3 {
                let starts = random_cells(&floor, n, seed + 10);
                for (m, stage) in [DeathStage::BeforeVoronoi, DeathStage::AfterCellKnown, DeathStage::InAuction].into_iter().enumerate() {
                    let victim = (seed as usize + n) % n;
                    let deaths = [Death { robot: victim, stage }];
                    let expected = kh(&floor, &starts, &deaths).unwrap();
                    for delivery in [None, Some(seed), Some(seed + 100)] {
                        let got = robot_stages(&floor, &starts, None, delivery, &deaths)
                            .unwrap_or_else(|e| panic!("n {n} seed {seed} {stage:?} delivery {delivery:?}: {e}"));
                        let case = format!("n {n} seed {seed} victim {victim} {stage:?} delivery {delivery:?}");
                        assert_eq!(got.dead, expected.dead, "{case}");
                        assert_eq!(got.territory, expected.territory, "{case}");
                        assert_eq!(got.walked_cells, expected.walked_cells, "{case}");
                        assert_eq!(got.auctions, expected.auctions.len(), "{case}");
                        assert_eq!(got.placed, starts, "{case}");
                        check_territories(&floor, &got.territory, n, &got.dead, &case);
                    }
                    fired[m] += usize::from(!expected.dead.is_empty());
                }
            }
        }
    }
    // Every moment was exercised, the auction kill included (it fires only if the victim is
    // called for a bid).
    assert!(fired.iter().all(|&f| f > 10), "{fired:?}");
}

/// A robot killed during dispersion: the others disperse without it, as the simulated pipeline
/// has them (a dispersion of the survivors alone), and it is no Voronoi generator.
#[test]
fn a_robot_killed_during_dispersion_is_left_out_of_it() {
    let floor = rooms_floor();
    let params = DispersionParams { max_steps: 150, ..DispersionParams::default() };
    for (n, victim) in [(3, 0), (5, 2), (6, 5)] {
        let starts = compact_start(&floor, n, None, n as u64).unwrap();
        let survivors: Vec<usize> = (0..n).filter(|&r| r != victim).collect();
        let dispersion = disperse(&floor, &survivors.iter().map(|&r| starts[r]).collect::<Vec<_>>(), &params).unwrap();
        let expected = kh(&floor, &dispersion.cells, &[]).unwrap();
        let deaths = [Death { robot: victim, stage: DeathStage::BeforeVoronoi }];
        for delivery in [None, Some(7)] {
            let got = robot_stages(&floor, &starts, Some(&params), delivery, &deaths).unwrap();
            assert_eq!(got.dead, vec![victim]);
            assert_eq!(got.dispersion_steps, dispersion.steps, "n {n}");
            let placed: Vec<CellIndex> = survivors.iter().map(|&r| got.placed[r]).collect();
            assert_eq!(placed, dispersion.cells, "n {n}");
            let relabelled: Vec<u32> =
                expected.territory.iter().map(|&l| if l == 0 { 0 } else { survivors[l as usize - 1] as u32 + 1 }).collect();
            assert_eq!(got.territory, relabelled, "n {n}");
            check_territories(&floor, &got.territory, n, &got.dead, &format!("n {n}"));
        }
    }
}

/// The survivors' territories: each 4-connected, together exactly the free cells, none the
/// dead's; one per survivor.
fn check_territories(floor: &Floor, territory: &[u32], n: usize, dead: &[usize], case: &str) {
    for (cell, &label) in territory.iter().enumerate() {
        assert_eq!(floor.is_free(cell), label != 0, "{case}: cell {cell}");
    }
    for rank in 0..n {
        let label = rank as u32 + 1;
        let cells = territory.iter().filter(|&&l| l == label).count();
        if dead.contains(&rank) {
            assert_eq!(cells, 0, "{case}: dead robot {rank} holds cells");
            continue;
        }
        assert!(cells > 0, "{case}: robot {rank} holds nothing");
        let (_, sizes) = floor.components_of(|c| territory[c] == label);
        assert_eq!(sizes.len(), 1, "{case}: territory of {rank} is not 4-connected");
    }
}
