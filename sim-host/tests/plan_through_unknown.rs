//! Every algorithm that takes `plan_through_unknown` (paths that may cross unknown cells, eqs.
//! 4.10 and 5.1) still covers every reachable cell with it, and never asks the world for a step
//! onto an obstacle: the world refuses such a step (`IllegalStep`), which would end the
//! simulation with an error and fail [`run_to_completion`].

// Helpers outside #[test] functions load fixtures; a missing fixture should fail loudly.
#![allow(clippy::expect_used)]

mod common;

use coord::coverage::node::Algorithm;
use sim_host::SimulationSetup;

use common::{office, open_10x10, room_32, run_to_completion as run, starts};

const ALGORITHMS: [Algorithm; 5] = [Algorithm::Yamauchi, Algorithm::Burgard, Algorithm::Puig, Algorithm::Cac, Algorithm::Fast];

#[test]
fn every_algorithm_covers_every_map_through_unknown_cells_without_stepping_into_an_obstacle() {
    for terrain in [open_10x10(), office(), room_32()] {
        for algorithm in ALGORITHMS {
            for robots in [1, 3, 6] {
                let mut setup = SimulationSetup::for_algorithm(algorithm, terrain.clone(), starts(&terrain, robots));
                let params = &mut setup.params;
                params.yamauchi.plan_through_unknown = true;
                params.burgard.plan_through_unknown = true;
                params.puig.plan_through_unknown = true;
                params.cac.plan_through_unknown = true;
                params.fast.plan_through_unknown = true;
                run(&setup);
            }
        }
    }
}
