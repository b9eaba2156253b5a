//! Helpers shared by the coverage algorithms' unit tests: hand-driven nodes need a setup, a
//! sensed world and a way to read what they asked for.

use crate::coverage::fast::{FastTiming, PreferredDirection};
use crate::coverage::node::{AlgorithmParams, CoverageNode, NodeOutput, PlannerSetup, RobotSetup};
use crate::coverage::{BodyCommand, Rank, SenseReading};
use crate::grid::{Cell, GridSize, NEIGHBOUR_OFFSETS};

/// A world given as rows of '.' (free) and '#' (obstacle).
pub(crate) struct Truth(Vec<Vec<bool>>);

impl Truth {
    pub(crate) fn new(rows: &[&str]) -> Self {
        Truth(rows.iter().map(|r| r.chars().map(|c| c != '#').collect()).collect())
    }

    pub(crate) fn size(&self) -> GridSize {
        GridSize { height: self.0.len() as u16, width: self.0[0].len() as u16 }
    }

    pub(crate) fn reading(&self, at: Cell) -> SenseReading {
        let size = self.size();
        let mut neighbours = [None; 8];
        for (slot, offset) in neighbours.iter_mut().zip(NEIGHBOUR_OFFSETS) {
            *slot = size.offset(at, offset).map(|c| self.0[usize::from(c.row)][usize::from(c.col)]);
        }
        SenseReading { at, neighbours }
    }
}

pub(crate) fn robot_setup(rank: u16, team: u16, size: GridSize) -> RobotSetup {
    RobotSetup {
        rank: Rank(rank),
        team: (0..team).map(Rank).collect(),
        size,
        preferred_direction: PreferredDirection::North,
        fast_timing: FastTiming { token_timeout_ms: 1500, beacon_timeout_ms: 500 },
        seed: 1,
        params: AlgorithmParams::default(),
        token_hold_ms: 0,
        join: None,
    }
}

pub(crate) fn planner_setup(team: u16, size: GridSize) -> PlannerSetup {
    PlannerSetup { team: (0..team).map(Rank).collect(), size, seed: 1, params: AlgorithmParams::default() }
}

pub(crate) fn drain(node: &mut dyn CoverageNode) -> Vec<NodeOutput> {
    std::iter::from_fn(|| node.poll_output()).collect()
}

pub(crate) fn moves(outputs: &[NodeOutput]) -> Vec<Cell> {
    outputs
        .iter()
        .filter_map(|o| match o {
            NodeOutput::Body(BodyCommand::MoveTo { cell, .. }) => Some(*cell),
            _ => None,
        })
        .collect()
}

/// The reading at `at` of an obstacle-free grid of `size`.
pub(crate) fn open_reading(size: GridSize, at: Cell) -> SenseReading {
    let mut neighbours = [None; 8];
    for (slot, offset) in neighbours.iter_mut().zip(NEIGHBOUR_OFFSETS) {
        *slot = size.offset(at, offset).map(|_| true);
    }
    SenseReading { at, neighbours }
}

/// A map as sensing leaves it (every neighbour of a visited cell is known) in which the short
/// way from the robot at [`SHORTCUT_AT`] to the frontier [`SHORTCUT_TARGET`] crosses two
/// unknown cells, while the way over known-free cells goes round by the top row:
///
/// ```text
///   V V V V V        V visited, F frontier, O occupied, U unknown
///   V O O O F
///   V F U U F        robot at (2,0), target (2,4)
///   F F U U U
/// ```
///
/// Over known-free cells the target is 8 steps away and the first step is (1,0); through the
/// unknown cells it is 4 steps away and the first step is (2,1). The frontier (1,4) is 7 steps
/// away over known-free cells and 5 through the unknown ones.
pub(crate) fn shortcut_map() -> crate::coverage::map::CoverageMap {
    use crate::coverage::map::{CellState, CoverageMap};
    let rows = ["VVVVV", "VOOOF", "VFUUF", "FFUUU"];
    let size = GridSize { height: 4, width: 5 };
    let mut map = CoverageMap::new(size);
    for (r, row) in rows.iter().enumerate() {
        for (c, ch) in row.chars().enumerate() {
            let state = match ch {
                'V' => CellState::Visited,
                'F' => CellState::Frontier,
                'O' => CellState::Occupied,
                _ => CellState::Unknown,
            };
            map.set(Cell::new(r as u16, c as u16), state);
        }
    }
    map
}

/// Where the robot stands in [`shortcut_map`].
pub(crate) const SHORTCUT_AT: Cell = Cell::new(2, 0);
/// The frontier it heads for in [`shortcut_map`].
pub(crate) const SHORTCUT_TARGET: Cell = Cell::new(2, 4);
