//! The spiral of BSA (thesis 5.3.1, Algorithm 5.1) and the detection of backtracking points.
//!
//! Algorithm 5.1 is a reactive rule applied at every cell. The robot has a heading among the four
//! compass directions and a reference lateral side (RLS, here left by default): it hugs whatever
//! blocks that side, real obstacles and covered cells ("virtual obstacles") alike. In order:
//! if all four sides are blocked the spiral has ended and the robot must backtrack (line 1);
//! if the RLS is open it turns towards it and steps (lines 3-5); if the front is blocked it turns
//! towards the opposite lateral side (OLS) without moving (lines 6-7); otherwise it steps forward
//! (line 8). Started beside a wall this winds inwards; started in the open it winds outwards
//! around the cells it has covered until it meets walls, which the thesis's figure 5.1 also shows.
//!
//! The spiral moves in the 4-neighbourhood only, as the thesis's BSA does: every move is then a
//! legal 8-neighbour step with nothing to cut. Travel to a backtracking point (in `search`) uses
//! the full 8-neighbourhood without corner cutting.

use serde::{Deserialize, Serialize};

use crate::coverage::fast::PreferredDirection;
use crate::coverage::map::{CellState, CoverageMap};
use crate::grid::{Cell, GridSize};

/// Which side of the robot the spiral keeps obstacles on: the Reference Lateral Side (5.3.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LateralSide {
    /// Obstacles on the left: the spiral turns clockwise at walls.
    #[default]
    Left,
    /// Obstacles on the right: the spiral turns counter-clockwise at walls.
    Right,
}

impl LateralSide {
    /// The other side (the OLS when `self` is the RLS).
    pub fn opposite(self) -> LateralSide {
        match self {
            LateralSide::Left => LateralSide::Right,
            LateralSide::Right => LateralSide::Left,
        }
    }
}

/// A spiral heading: one of the four compass directions. North is towards row 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Heading {
    /// Towards row 0.
    North,
    /// Towards the last column.
    East,
    /// Towards the last row.
    South,
    /// Towards column 0.
    West,
}

impl Heading {
    /// The four headings, clockwise from north.
    pub const ALL: [Heading; 4] = [Heading::North, Heading::East, Heading::South, Heading::West];

    /// The heading of θ_P, which BSA's spiral starts from.
    pub fn from_preferred(direction: PreferredDirection) -> Heading {
        match direction {
            PreferredDirection::North => Heading::North,
            PreferredDirection::East => Heading::East,
            PreferredDirection::South => Heading::South,
            PreferredDirection::West => Heading::West,
        }
    }

    /// The heading after a quarter turn towards `side`.
    pub fn turned(self, side: LateralSide) -> Heading {
        let clockwise = match self {
            Heading::North => Heading::East,
            Heading::East => Heading::South,
            Heading::South => Heading::West,
            Heading::West => Heading::North,
        };
        match side {
            LateralSide::Right => clockwise,
            // Three clockwise quarter turns are one counter-clockwise turn.
            LateralSide::Left => clockwise.turned(LateralSide::Right).turned(LateralSide::Right),
        }
    }

    /// The (row, column) offset of one step along this heading.
    pub fn offset(self) -> (i32, i32) {
        match self {
            Heading::North => (-1, 0),
            Heading::East => (0, 1),
            Heading::South => (1, 0),
            Heading::West => (0, -1),
        }
    }
}

/// The outcome of one application of Algorithm 5.1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpiralStep {
    /// Step to `to`, which leaves the robot facing `heading`.
    Move {
        /// The orthogonal neighbour to step to.
        to: Cell,
        /// The heading after the step.
        heading: Heading,
    },
    /// Obstacles all around (line 1): the spiral has ended, backtrack.
    Blocked,
}

/// Algorithm 5.1 at `at`, facing `heading`, with `rls` as the reference lateral side. `blocked`
/// says whether a cell is a real or virtual obstacle; cells outside the grid are real obstacles.
/// The turns of lines 6-7 cost no move, so they are repeated until the robot steps.
pub fn spiral_step(size: GridSize, at: Cell, heading: Heading, rls: LateralSide, blocked: impl Fn(Cell) -> bool) -> SpiralStep {
    let open = |h: Heading| size.offset(at, h.offset()).filter(|c| !blocked(*c));
    // Line 1: obstacles all around.
    if Heading::ALL.into_iter().all(|h| open(h).is_none()) {
        return SpiralStep::Blocked;
    }
    let mut heading = heading;
    // Some side is open, so one of four headings steps.
    for _ in 0..4 {
        let side = heading.turned(rls);
        // Lines 3-5: nothing on the RLS: turn to it and move forward.
        if let Some(to) = open(side) {
            return SpiralStep::Move { to, heading: side };
        }
        // Line 8: the RLS is blocked and the front is open: move forward.
        if let Some(to) = open(heading) {
            return SpiralStep::Move { to, heading };
        }
        // Lines 6-7: obstacle in front: turn to the OLS.
        heading = heading.turned(rls.opposite());
    }
    SpiralStep::Blocked
}

/// The heading a spiral starts (or resumes at a backtracking point) with: the first one, turning
/// from θ_P towards the OLS, that has an obstacle on the RLS and an open front, since BSA wants
/// the robot to begin beside an obstacle on its RLS (5.3.1); θ_P itself if there is none (in
/// the open the spiral then winds outwards).
pub fn starting_heading(size: GridSize, at: Cell, preferred: Heading, rls: LateralSide, blocked: impl Fn(Cell) -> bool) -> Heading {
    let is_blocked = |h: Heading| size.offset(at, h.offset()).is_none_or(&blocked);
    let mut heading = preferred;
    for _ in 0..4 {
        if is_blocked(heading.turned(rls)) && !is_blocked(heading) {
            return heading;
        }
        heading = heading.turned(rls.opposite());
    }
    preferred
}

/// The backtracking points beside `at` (5.3.1): its orthogonal neighbours that are free and not
/// covered. Every uncovered cell reachable from covered ones has a 4-connected path to them
/// (under the no-corner-cutting rule 8-connected reachability is 4-connected reachability), so
/// recording these at every covered cell misses no region.
pub fn backtracking_points(map: &CoverageMap, at: Cell) -> impl Iterator<Item = Cell> + '_ {
    let size = map.size();
    Heading::ALL.into_iter().filter_map(move |h| size.offset(at, h.offset())).filter(|c| map.state(*c) == CellState::Frontier)
}
