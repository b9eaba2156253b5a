//! The partitioning robots (steps 1-4 as nodes, `sim_host::partition`) come to exactly the
//! result of the fleet-wide functions the simulated pipeline uses (`disperse`, then `kh`): the
//! same cells after dispersion, the same territories, the same walks; and the result does not
//! depend on the order in which messages from different senders arrive.

// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used)]

use coord::partition::dispersion::{compact_start, disperse, DispersionParams};
use coord::partition::kh::kh;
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
                    let got = robot_stages(&floor, &starts, None, delivery).unwrap();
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
            let got = robot_stages(&floor, &starts, Some(&params), delivery).unwrap();
            assert_eq!(got.dispersion_steps, dispersion.steps, "n {n}");
            assert_eq!(got.placed, dispersion.cells, "n {n}");
            assert_eq!(got.territory, expected.territory, "n {n}");
            assert_eq!(got.walked_cells, expected.walked_cells, "n {n}");
        }
    }
}
