//! The grid world's physics and ground truth (thesis 5.4 problem statement, 5.9.1 metrics).
//!
//! Robot bodies stand on cells, step to one of their eight neighbours without cutting corners,
//! and sense the eight neighbours once a step is done. Bodies never block cells: several robots
//! may share one, as in the thesis's simulations, so a robot that dies in a doorway cannot make
//! the mission impossible. A killed robot stays where it stopped; a step it had begun is
//! abandoned.
//!
//! The world also keeps the ground truth the orchestrator judges a run by: which reachable free
//! cells have been visited, how many moves were made and how many of them entered an
//! already-visited cell, and the iteration in which the last reachable cell was first visited.
//!
//! This is a library with no IO: the world-server process serves it over `wire`, and the
//! simulated host calls it in-process.

use std::collections::BTreeMap;

use coord::coverage::{Rank, SenseReading};
use coord::grid::{Cell, NEIGHBOUR_OFFSETS};
use serde::{Deserialize, Serialize};

use crate::terrain::Terrain;

/// Why the world refused a request.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WorldError {
    /// No robot of this rank was placed in the world.
    #[error("no robot with rank {0}")]
    UnknownRobot(Rank),
    /// A start cell is outside the map or on an obstacle.
    #[error("start cell {cell} of robot {rank} is not a free cell of the map")]
    StartNotFree {
        /// The robot.
        rank: Rank,
        /// Its start cell.
        cell: Cell,
    },
    /// The robot is dead and can no longer move or sense.
    #[error("robot {0} has been killed")]
    Dead(Rank),
    /// A step was requested while another was in progress.
    #[error("robot {0} is already moving")]
    Busy(Rank),
    /// A step completion was reported for a robot that is not moving.
    #[error("robot {0} is not moving")]
    NotMoving(Rank),
    /// The requested cell is not a legal one-cell step from where the robot stands.
    #[error("robot {rank} cannot step from {from} to {to}: {reason}")]
    IllegalStep {
        /// The robot.
        rank: Rank,
        /// Where it stands.
        from: Cell,
        /// Where it was asked to go.
        to: Cell,
        /// What is wrong with the step.
        reason: &'static str,
    },
}

/// A robot body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Body {
    /// The cell it stands on.
    pub cell: Cell,
    /// Whether its process is alive.
    pub alive: bool,
    /// A step in progress: the destination and the iteration it was decided in.
    pub stepping_to: Option<(Cell, u64)>,
}

/// The world's ground-truth counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct GroundTruth {
    /// Free cells reachable from the start cells.
    pub free_cells: usize,
    /// Reachable free cells visited so far (start cells included).
    pub visited_cells: usize,
    /// Free cells not reachable from any start cell.
    pub cells_unreachable: usize,
    /// Completed steps (changes of cell).
    pub total_moves: u64,
    /// Steps into a cell that had already been visited (thesis 4.9.2 (b)).
    pub redundant_moves: u64,
    /// Once every reachable cell is visited, the latest iteration in which one was first
    /// visited. The latest in iteration order, not the iteration of the step that happened to
    /// complete last: two robots' steps of consecutive iterations overlap in time, and a live
    /// world may see them complete in either order (the rare live-versus-simulated 508/509
    /// mismatch); iterations never decrease along a robot's run, so both hosts agree on this.
    pub completed_at_round: Option<u64>,
    /// The latest iteration in which a reachable cell was first visited so far.
    pub latest_first_visit_round: u64,
    /// The highest iteration seen in any step so far.
    pub last_round: u64,
}

impl GroundTruth {
    /// Reachable free cells still unvisited.
    pub fn cells_unvisited(&self) -> usize {
        self.free_cells - self.visited_cells
    }

    /// Whether every reachable free cell has been visited.
    pub fn is_complete(&self) -> bool {
        self.visited_cells == self.free_cells
    }
}

/// The world: terrain, bodies, and ground truth.
#[derive(Debug, Clone)]
pub struct World {
    terrain: Terrain,
    bodies: BTreeMap<Rank, Body>,
    visited: Vec<bool>,
    reachable: Vec<bool>,
    truth: GroundTruth,
}

impl World {
    /// A world with one body per start cell; rank i starts on `starts[i]`.
    pub fn new(terrain: Terrain, starts: &[Cell]) -> Result<World, WorldError> {
        let size = terrain.size();
        let mut reachable = vec![false; size.cell_count()];
        let mut bodies = BTreeMap::new();
        for (i, cell) in starts.iter().enumerate() {
            let rank = Rank(i as u16);
            if !terrain.is_free(*cell) {
                return Err(WorldError::StartNotFree { rank, cell: *cell });
            }
            if !reachable[size.index(*cell)] {
                for (slot, member) in reachable.iter_mut().zip(terrain.component_of(*cell)) {
                    *slot |= member;
                }
            }
            bodies.insert(rank, Body { cell: *cell, alive: true, stepping_to: None });
        }
        let free_cells = reachable.iter().filter(|r| **r).count();
        let mut world = World {
            truth: GroundTruth { free_cells, cells_unreachable: terrain.free_cell_count() - free_cells, ..GroundTruth::default() },
            visited: vec![false; size.cell_count()],
            reachable,
            bodies,
            terrain,
        };
        for cell in starts {
            world.mark_visited(*cell, 0);
        }
        Ok(world)
    }

    /// The terrain.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// The bodies, by rank.
    pub fn bodies(&self) -> &BTreeMap<Rank, Body> {
        &self.bodies
    }

    /// The ground-truth counters.
    pub fn ground_truth(&self) -> GroundTruth {
        self.truth
    }

    /// Whether `cell` has been visited.
    pub fn is_visited(&self, cell: Cell) -> bool {
        self.terrain.size().contains(cell) && self.visited[self.terrain.size().index(cell)]
    }

    /// What the robot's sensors see where it stands.
    pub fn sense(&self, rank: Rank) -> Result<SenseReading, WorldError> {
        let body = self.live_body(rank)?;
        let size = self.terrain.size();
        let mut neighbours = [None; 8];
        for (slot, offset) in neighbours.iter_mut().zip(NEIGHBOUR_OFFSETS) {
            *slot = size.offset(body.cell, offset).map(|c| self.terrain.is_free(c));
        }
        Ok(SenseReading { at: body.cell, neighbours })
    }

    /// Starts a one-cell step; the host calls [`World::complete_step`] when the step's duration
    /// has passed.
    pub fn begin_step(&mut self, rank: Rank, to: Cell, round: u64) -> Result<(), WorldError> {
        let body = self.live_body(rank)?;
        if body.stepping_to.is_some() {
            return Err(WorldError::Busy(rank));
        }
        let from = body.cell;
        let illegal = |reason| WorldError::IllegalStep { rank, from, to, reason };
        if !from.is_neighbour(to) {
            return Err(illegal("not a neighbouring cell"));
        }
        let terrain = &self.terrain;
        if !terrain.is_free(to) {
            return Err(illegal("the cell is an obstacle or off the map"));
        }
        if !terrain.size().is_step(from, to, &|c| terrain.is_free(c)) {
            return Err(illegal("a diagonal step may not cut an obstacle's corner"));
        }
        if let Some(body) = self.bodies.get_mut(&rank) {
            body.stepping_to = Some((to, round));
        }
        Ok(())
    }

    /// Finishes the robot's step and returns what it senses at its new cell.
    pub fn complete_step(&mut self, rank: Rank) -> Result<SenseReading, WorldError> {
        let body = self.live_body(rank)?;
        let Some((to, round)) = body.stepping_to else {
            return Err(WorldError::NotMoving(rank));
        };
        if let Some(body) = self.bodies.get_mut(&rank) {
            body.cell = to;
            body.stepping_to = None;
        }
        self.truth.total_moves += 1;
        self.truth.last_round = self.truth.last_round.max(round);
        if self.is_visited(to) {
            self.truth.redundant_moves += 1;
        } else {
            self.mark_visited(to, round);
        }
        self.sense(rank)
    }

    /// The robot's process died: its body stops where it is, abandoning a step in progress.
    pub fn kill(&mut self, rank: Rank) -> Result<Cell, WorldError> {
        let body = self.bodies.get_mut(&rank).ok_or(WorldError::UnknownRobot(rank))?;
        body.alive = false;
        body.stepping_to = None;
        Ok(body.cell)
    }

    /// The robot's process was started again (a restart): its body, stopped where the old
    /// process died, takes commands again.
    pub fn revive(&mut self, rank: Rank) -> Result<Cell, WorldError> {
        let body = self.bodies.get_mut(&rank).ok_or(WorldError::UnknownRobot(rank))?;
        body.alive = true;
        body.stepping_to = None;
        Ok(body.cell)
    }

    fn live_body(&self, rank: Rank) -> Result<Body, WorldError> {
        let body = *self.bodies.get(&rank).ok_or(WorldError::UnknownRobot(rank))?;
        if !body.alive {
            return Err(WorldError::Dead(rank));
        }
        Ok(body)
    }

    fn mark_visited(&mut self, cell: Cell, round: u64) {
        let idx = self.terrain.size().index(cell);
        if self.visited[idx] {
            return;
        }
        self.visited[idx] = true;
        if self.reachable[idx] {
            self.truth.visited_cells += 1;
            self.truth.latest_first_visit_round = self.truth.latest_first_visit_round.max(round);
            if self.truth.is_complete() && self.truth.completed_at_round.is_none() {
                self.truth.completed_at_round = Some(self.truth.latest_first_visit_round);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corridor() -> Terrain {
        let rows = ["....", ".@@.", "...."];
        match Terrain::from_rows("corridor", &rows) {
            Ok(t) => t,
            Err(e) => panic!("test terrain: {e}"),
        }
    }

    #[test]
    fn steps_are_checked_and_counted() {
        let mut world = World::new(corridor(), &[Cell::new(0, 0)]).unwrap();
        assert_eq!(world.ground_truth().free_cells, 10);
        assert!(matches!(world.begin_step(Rank(0), Cell::new(1, 1), 1), Err(WorldError::IllegalStep { .. })));
        // (0,0) -> (1,1) is an obstacle; (0,1) -> (1,0) would cut the corner of (1,1).
        world.begin_step(Rank(0), Cell::new(0, 1), 1).unwrap();
        world.complete_step(Rank(0)).unwrap();
        assert!(matches!(world.begin_step(Rank(0), Cell::new(1, 0), 1), Err(WorldError::IllegalStep { .. })));
        world.begin_step(Rank(0), Cell::new(0, 0), 2).unwrap();
        world.complete_step(Rank(0)).unwrap();
        let truth = world.ground_truth();
        assert_eq!((truth.total_moves, truth.redundant_moves, truth.visited_cells), (2, 1, 2));
    }

    #[test]
    fn killed_robots_stop_and_refuse_commands() {
        let mut world = World::new(corridor(), &[Cell::new(0, 0), Cell::new(2, 3)]).unwrap();
        world.begin_step(Rank(1), Cell::new(2, 2), 1).unwrap();
        assert_eq!(world.kill(Rank(1)).unwrap(), Cell::new(2, 3));
        assert_eq!(world.complete_step(Rank(1)), Err(WorldError::Dead(Rank(1))));
        assert_eq!(world.sense(Rank(1)), Err(WorldError::Dead(Rank(1))));
        assert!(world.sense(Rank(0)).is_ok());
    }

    #[test]
    fn start_on_an_obstacle_is_an_error() {
        let err = World::new(corridor(), &[Cell::new(1, 1)]).unwrap_err();
        assert!(err.to_string().contains("not a free cell"), "{err}");
    }

    #[test]
    fn completion_records_the_iteration() {
        let terrain = Terrain::from_rows("pair", &[".."]).unwrap();
        let mut world = World::new(terrain, &[Cell::new(0, 0)]).unwrap();
        world.begin_step(Rank(0), Cell::new(0, 1), 7).unwrap();
        world.complete_step(Rank(0)).unwrap();
        assert_eq!(world.ground_truth().completed_at_round, Some(7));
        assert!(world.ground_truth().is_complete());
    }

    #[test]
    fn completion_does_not_depend_on_the_order_overlapping_steps_complete_in() {
        // Two robots' last steps, of iterations 508 and 509, overlap; either may complete last.
        for later_completes_first in [false, true] {
            let terrain = Terrain::from_rows("four", &["...."]).unwrap();
            let mut world = World::new(terrain, &[Cell::new(0, 0), Cell::new(0, 3)]).unwrap();
            world.begin_step(Rank(0), Cell::new(0, 1), 508).unwrap();
            world.begin_step(Rank(1), Cell::new(0, 2), 509).unwrap();
            let order = if later_completes_first { [Rank(1), Rank(0)] } else { [Rank(0), Rank(1)] };
            for rank in order {
                world.complete_step(rank).unwrap();
            }
            assert_eq!(world.ground_truth().completed_at_round, Some(509), "iteration 509 completed first: {later_completes_first}");
        }
    }
}
