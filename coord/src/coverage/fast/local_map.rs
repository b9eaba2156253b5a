//! A FAST robot's local map M_i with its bookkeeping kept as cells change (thesis 5.6.4-5.6.5,
//! eq. 5.2), so that a critical section costs what the token carries, not what the map holds.
//!
//! Eq. 5.2 defines the token's updates as the exclusive-or of the map at the last release,
//! M_i^{t-1}, with the map now, M_i^t. Computed literally, that is a copy of the whole map at
//! every release and a comparison of every cell at the next one. Here every write records the
//! state a cell had at the last release the first time the cell changes after it; at release the
//! recorded cells whose state differs from that record are the exclusive-or, read in row-major
//! order (the order of a whole-map comparison, so the token is the same). A critical section
//! writes at most the 9N cells of the incoming token (5.6.4), the robot's own sensings and one
//! flag, so the record stays that small.
//!
//! Beside the record the map keeps the set of unallotted frontiers and the set of flagged cells,
//! which answer FAST's loop condition (Algorithm 5.2, line 20) without a search of the map: see
//! [`LocalMap::has_reachable_frontiers`].
//!
//! Only a re-formation (5.7.2) still costs the whole map: the survivor that resumes the ring
//! sends its whole map, and the receiver compares it cell by cell with its own. That message is
//! itself as large as the map.
//!
//! This is FAST's own bookkeeping; the other algorithms use [`CoverageMap`] directly.

use std::collections::BTreeSet;

use fixedbitset::FixedBitSet;

use crate::coverage::map::{CellState, CellUpdate, CoverageMap};
use crate::coverage::{Rank, SenseReading};
use crate::grid::{Cell, GridSize};

/// A robot's local map with the changes since its last release and its frontier and flag sets.
///
/// The sets are bit sets over the grid, not trees: a critical section of a large team applies
/// up to 9N updates, and tree insertions and removals were about 45% of a 100-robot mission's
/// time (`perf`, open 200x200); with bit sets that mission takes 0.4 of the time. The record of changes is a list in write order with a bit set of
/// the cells listed, sorted at release (it holds what one critical section wrote).
#[derive(Debug, Clone)]
pub struct LocalMap {
    map: CoverageMap,
    /// For each cell written to a different state since the last release, by row-major index,
    /// in the order first written: its state at that release (its cell of M_i^{t-1}).
    released_states: Vec<(usize, CellState)>,
    /// The cells listed in `released_states`.
    recorded: FixedBitSet,
    /// Cells the next release carries whatever their state then (see
    /// [`LocalMap::clear_flags_and_resend`]).
    resend: BTreeSet<usize>,
    /// Row-major indices of the cells in state [`CellState::Frontier`] (unallotted frontiers),
    /// and how many there are.
    frontiers: FixedBitSet,
    frontier_count: usize,
    /// Row-major indices of the cells in state [`CellState::Flagged`], and how many there are.
    flags: FixedBitSet,
    flag_count: usize,
}

impl LocalMap {
    /// An all-unknown map of `size`, released as it is (nothing has changed yet).
    pub fn new(size: GridSize) -> Self {
        Self {
            map: CoverageMap::new(size),
            released_states: Vec::new(),
            recorded: FixedBitSet::with_capacity(size.cell_count()),
            resend: BTreeSet::new(),
            frontiers: FixedBitSet::with_capacity(size.cell_count()),
            frontier_count: 0,
            flags: FixedBitSet::with_capacity(size.cell_count()),
            flag_count: 0,
        }
    }

    /// The map itself.
    pub fn coverage_map(&self) -> &CoverageMap {
        &self.map
    }

    /// The grid's dimensions.
    pub fn size(&self) -> GridSize {
        self.map.size()
    }

    /// Row-major cell states.
    pub fn cells(&self) -> &[CellState] {
        self.map.cells()
    }

    /// The state of `cell`; cells outside the grid read as [`CellState::Occupied`].
    pub fn state(&self, cell: Cell) -> CellState {
        self.map.state(cell)
    }

    /// The unallotted frontiers, as row-major indices in increasing order.
    pub fn frontier_indices(&self) -> impl Iterator<Item = usize> + '_ {
        self.frontiers.ones()
    }

    /// Whether some cell is an unallotted frontier.
    pub fn has_unallotted_frontiers(&self) -> bool {
        self.frontier_count > 0
    }

    /// Sets `cell` to `state`; cells outside the grid are ignored, since they come from peers and
    /// a bad update must not panic the node.
    pub fn set(&mut self, cell: Cell, state: CellState) {
        let size = self.map.size();
        if size.contains(cell) {
            self.set_index(size.index(cell), state);
        }
    }

    /// The one place a cell's state changes, so the record and the sets cannot drift from the map.
    fn set_index(&mut self, idx: usize, state: CellState) {
        let old = self.map.cells()[idx];
        if old == state {
            return;
        }
        if !self.recorded.put(idx) {
            self.released_states.push((idx, old));
        }
        match old {
            CellState::Frontier => {
                self.frontiers.set(idx, false);
                self.frontier_count -= 1;
            }
            CellState::Flagged(_) => {
                self.flags.set(idx, false);
                self.flag_count -= 1;
            }
            _ => {}
        }
        match state {
            CellState::Frontier => {
                self.frontiers.insert(idx);
                self.frontier_count += 1;
            }
            CellState::Flagged(_) => {
                self.flags.insert(idx);
                self.flag_count += 1;
            }
            _ => {}
        }
        self.map.set(self.map.size().cell_at(idx), state);
    }

    /// Records a sensing, as [`CoverageMap::integrate_sensing`] does (thesis 5.6.5).
    pub fn integrate_sensing(&mut self, reading: &SenseReading) {
        for (cell, state) in crate::coverage::map::sensing_writes(self.map.size(), reading, |cell| self.state(cell)) {
            self.set(cell, state);
        }
    }

    /// Overwrites cells with the states carried by a token, except that a cell this map knows
    /// as visited stays visited, and the next release carries it (as in
    /// [`LocalMap::replace_with`]). A token says a visited cell is anything else only when its
    /// sender never learnt of the visit: the token that carried it was dropped on the way (stale
    /// after a re-formation) and the next one, a difference against the dropped one's release,
    /// no longer had it, or a whole map that lacked it was passed on (fault search seed 14 205:
    /// a restarted robot's first token overwrote a survivor's visit with the flag its whole map
    /// still had). In a run without faults no token ever does, so nothing changes there.
    pub fn apply(&mut self, updates: &[CellUpdate]) {
        for update in updates {
            if self.state(update.cell) == CellState::Visited && update.state != CellState::Visited {
                self.resend.insert(self.map.size().index(update.cell));
                continue;
            }
            self.set(update.cell, update.state);
        }
    }

    /// Takes on a whole map received after a re-formation (5.7.2), if its length matches; cells
    /// that differ count as changes, exactly as if each had been written. Returns whether the
    /// map was taken.
    ///
    /// A cell this map knows as visited stays visited, and the next release carries it: the
    /// sender's map lacks it only if the two robots covered apart (a partition, or groups that
    /// a restarted robot joined one after the other; fault search seed 1 698), and a visit is a
    /// fact no later map can undo. In a fleet that never split the freshest survivor's map
    /// holds every visit released (5.7.2), so nothing is kept this way.
    pub fn replace_with(&mut self, cells: &[CellState]) -> bool {
        if cells.len() != self.map.cells().len() {
            return false;
        }
        for (idx, state) in cells.iter().enumerate() {
            if self.map.cells()[idx] == CellState::Visited && *state != CellState::Visited {
                self.resend.insert(idx);
                continue;
            }
            self.set_index(idx, *state);
        }
        true
    }

    /// Turns every cell flagged by a rank that `keep` rejects back into a frontier (5.7.2).
    /// Returns how many were cleared.
    pub fn clear_flags_except(&mut self, keep: impl Fn(Rank) -> bool) -> usize {
        let departed: Vec<usize> =
            self.flags.ones().filter(|idx| matches!(self.map.cells()[*idx], CellState::Flagged(rank) if !keep(rank))).collect();
        for idx in &departed {
            self.set_index(*idx, CellState::Frontier);
        }
        departed.len()
    }

    /// Like [`LocalMap::clear_flags_except`], and the next release carries every cleared cell
    /// whatever its state then. For the flags of a robot that joined again (FAST's join): every
    /// member clears them itself, and when the rank's new incarnation flags the same cell again,
    /// a member whose state at its last release was that very flag would see no change and not
    /// pass it on, so the members after it would take the cell for an unallotted frontier.
    pub fn clear_flags_and_resend(&mut self, keep: impl Fn(Rank) -> bool) -> usize {
        let departed: Vec<usize> =
            self.flags.ones().filter(|idx| matches!(self.map.cells()[*idx], CellState::Flagged(rank) if !keep(rank))).collect();
        for idx in &departed {
            self.set_index(*idx, CellState::Frontier);
            self.resend.insert(*idx);
        }
        departed.len()
    }

    /// The exclusive-or of eq. 5.2: every cell whose state differs from the one it had at the
    /// last release, with its state now, in row-major order. The same list as
    /// [`CoverageMap::diff_since`] against a copy taken at the release.
    pub fn changes_since_release(&self) -> Vec<CellUpdate> {
        let size = self.map.size();
        let cells = self.map.cells();
        let mut indices: Vec<usize> = self.released_states.iter().filter(|(idx, then)| cells[*idx] != *then).map(|(idx, _)| *idx).collect();
        indices.extend(self.resend.iter().copied());
        // Row-major order, each cell once (a resent cell may have changed too).
        indices.sort_unstable();
        indices.dedup();
        indices.into_iter().map(|idx| CellUpdate { cell: size.cell_at(idx), state: cells[idx] }).collect()
    }

    /// The token was released: the map as it is now becomes M_i^{t-1}.
    pub fn mark_released(&mut self) {
        for (idx, _) in self.released_states.drain(..) {
            self.recorded.set(idx, false);
        }
        self.resend.clear();
    }

    /// Whether some frontier is allotted to a robot.
    pub fn has_flags(&self) -> bool {
        self.flag_count > 0
    }

    /// The loop condition of Algorithm 5.2, the same answer as
    /// [`CoverageMap::has_reachable_frontiers`]: whether some frontier is allotted, or some
    /// unallotted frontier can be reached from a visited cell over known-free cells.
    ///
    /// With no flag in the map every known-free cell is visited or an unallotted frontier, so a
    /// path from a visited cell reaches a frontier exactly when some frontier is one legal step
    /// from a visited cell (steps are symmetric: a diagonal needs the same two side cells either
    /// way). That looks at the eight neighbours of each frontier instead of searching the map,
    /// and it is only needed when no robot holds a flag, which is at the end of a mission.
    pub fn has_reachable_frontiers(&self) -> bool {
        if self.flag_count > 0 {
            return true;
        }
        let size = self.map.size();
        let passable = |c: Cell| self.map.state(c).is_known_free();
        self.frontiers.ones().any(|idx| size.steps(size.cell_at(idx), &passable).any(|next| self.map.state(next) == CellState::Visited))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A random sequence of writes, with a release now and then, must give the same tokens as
    /// copying the map at every release and diffing, and the same loop condition as a search.
    fn check_against_the_literal_map(size: GridSize, writes: &[(usize, u8, bool)]) -> Result<(), TestCaseError> {
        let mut tracked = LocalMap::new(size);
        let mut literal = CoverageMap::new(size);
        let mut released = literal.clone();
        for (raw_idx, raw_state, release) in writes {
            let cell = size.cell_at(raw_idx % size.cell_count());
            let state = match raw_state % 6 {
                0 => CellState::Unknown,
                1 => CellState::Occupied,
                2 | 3 => CellState::Frontier,
                4 => CellState::Flagged(Rank(u16::from(*raw_state % 3))),
                _ => CellState::Visited,
            };
            tracked.set(cell, state);
            literal.set(cell, state);
            if *release {
                prop_assert_eq!(tracked.changes_since_release(), literal.diff_since(&released));
                tracked.mark_released();
                released = literal.clone();
            }
            prop_assert_eq!(tracked.has_reachable_frontiers(), literal.has_reachable_frontiers());
            let frontiers: Vec<Cell> = tracked.frontier_indices().map(|i| size.cell_at(i)).collect();
            prop_assert_eq!(tracked.has_unallotted_frontiers(), !frontiers.is_empty());
            prop_assert_eq!(frontiers, literal.frontiers().collect::<Vec<_>>());
        }
        prop_assert_eq!(tracked.coverage_map(), &literal);
        let cleared_tracked = tracked.clear_flags_except(|r| r == Rank(1));
        let cleared_literal = literal.clear_flags_except(|r| r == Rank(1));
        prop_assert_eq!(cleared_tracked, cleared_literal);
        prop_assert_eq!(tracked.changes_since_release(), literal.diff_since(&released));
        prop_assert_eq!(tracked.has_reachable_frontiers(), literal.has_reachable_frontiers());
        Ok(())
    }

    proptest! {
        #[test]
        fn tracked_changes_equal_the_exclusive_or_of_copies(
            writes in proptest::collection::vec((0usize..64, 0u8..12, proptest::bool::weighted(0.2)), 0..120)
        ) {
            check_against_the_literal_map(GridSize { height: 8, width: 8 }, &writes)?;
        }
    }

    #[test]
    fn a_write_undone_before_the_release_is_no_update() {
        let size = GridSize { height: 3, width: 3 };
        let mut map = LocalMap::new(size);
        map.set(Cell::new(1, 1), CellState::Frontier);
        map.set(Cell::new(1, 1), CellState::Unknown);
        map.set(Cell::new(2, 2), CellState::Visited);
        map.set(Cell::new(0, 0), CellState::Occupied);
        assert_eq!(
            map.changes_since_release(),
            vec![
                CellUpdate { cell: Cell::new(0, 0), state: CellState::Occupied },
                CellUpdate { cell: Cell::new(2, 2), state: CellState::Visited }
            ]
        );
        map.mark_released();
        assert!(map.changes_since_release().is_empty());
    }

    #[test]
    fn a_whole_map_counts_as_the_cells_it_changes() {
        let size = GridSize { height: 2, width: 2 };
        let mut map = LocalMap::new(size);
        map.set(Cell::new(0, 0), CellState::Visited);
        map.mark_released();
        let whole = [CellState::Visited, CellState::Frontier, CellState::Unknown, CellState::Flagged(Rank(2))];
        assert!(map.replace_with(&whole));
        assert_eq!(map.cells(), &whole);
        assert_eq!(map.changes_since_release().len(), 2);
        assert!(!map.replace_with(&whole[..3]), "a map of the wrong size is refused");
        assert_eq!(map.frontier_indices().collect::<Vec<_>>(), vec![1]);
        assert!(map.has_reachable_frontiers());
    }

    #[test]
    fn an_update_never_undoes_a_visit_and_the_visit_is_sent_on() {
        let size = GridSize { height: 2, width: 2 };
        let mut map = LocalMap::new(size);
        map.set(Cell::new(0, 1), CellState::Visited);
        map.mark_released();
        map.apply(&[
            CellUpdate { cell: Cell::new(0, 1), state: CellState::Flagged(Rank(3)) },
            CellUpdate { cell: Cell::new(1, 0), state: CellState::Frontier },
        ]);
        assert_eq!(map.state(Cell::new(0, 1)), CellState::Visited);
        assert_eq!(map.state(Cell::new(1, 0)), CellState::Frontier);
        assert_eq!(
            map.changes_since_release(),
            vec![
                CellUpdate { cell: Cell::new(0, 1), state: CellState::Visited },
                CellUpdate { cell: Cell::new(1, 0), state: CellState::Frontier }
            ]
        );
    }
}
