//! Coordinated exploration, Burgard et al. 2005 (thesis 4.3.2, eqs. 4.2-4.5), as a coverage
//! baseline, made distributed.
//!
//! A robot that needs a target scores every frontier it can reach and takes the best one:
//! - cost (eq. 4.2): V_t = path(t) / max over reachable frontiers f of path(f), the robot's
//!   shortest-path length to t over known-free cells divided by that of its farthest reachable
//!   frontier, so 0 < V_t <= 1;
//! - utility: U_t starts at 1 and every target already assigned to another robot lowers it by
//!   P(d) = 1 - d / λ if d < λ, else 0, where d is the distance between t and that target
//!   (Burgard 2005's discount, see below);
//! - benefit (eq. 4.5): U_t - β V_t; the largest wins, ties to the smallest (row, column).
//!
//! **Deviation from the thesis.** As printed, eqs. 4.3-4.4 make the utility the *sum* of d / λ
//! over the other robots' targets closer than λ: a frontier near someone else's target gains
//! utility, which pulls robots together, the opposite of the stated intent ("the utility of x
//! is lesser when the targets in the neighbourhood of x are assigned to other robots"). This
//! module implements Burgard 2005's own rule, U_t = 1 - Σ P(d(t, t_j)), which is largest far
//! from other targets and reaches no reduction at d = λ.
//!
//! Choices where the thesis is silent (also in docs/algorithms.md):
//! - **Distance in P** is the path length over known-free cells between the two targets (the
//!   same metric as the cost, and like it over unknown cells too with
//!   [`Params::plan_through_unknown`]), not the Euclidean distance. Two targets on either side of a wall
//!   cover disjoint cells, so they should not discount each other. Each announced target costs
//!   one breadth-first search bounded by λ, i.e. a few dozen cells.
//! - **λ = 3** (the thesis gives no value). Burgard's λ is the sensor range: the discount is
//!   the expected overlap of what two robots will sense. Here a robot senses the 3 x 3 window
//!   around its cell; two windows d cells apart along an axis share 3(3 - d) of their 9 cells,
//!   a fraction 1 - d/3: exactly P(d) with λ = 3. (λ = 10 was slightly worse on office.map
//!   with 4 robots: 685 iterations instead of 662.)
//! - **β = 1**, as eq. 4.5 prints it (no weight): both U and V lie in [0, 1], so neither term
//!   dominates by its units alone.
//! - **Normalisation** uses the farthest reachable frontier including t itself (the thesis's
//!   max over F - {f_r} exceeds 1 for the farthest frontier and is undefined for a single one).
//!
//! **Distribution and fault tolerance.** Burgard 2005 assigns targets one after another in a
//! central loop. Here each robot chooses for itself, and "already assigned" means the latest
//! target each teammate announced:
//! - every robot broadcasts each sensing together with its current target (one message per
//!   step), and a new target chosen between steps at once; maps are merged on receipt, as
//!   Burgard shares maps continuously;
//! - a robot chooses anew only when it has no target, has reached it, or its target has been
//!   visited by anyone (it keeps it otherwise, as in Burgard's sequential assignment);
//! - simultaneous choices of the same cell: when a robot hears a teammate of lower rank newly
//!   announce its own current target, it chooses again (with that cell now discounted), and
//!   the lower rank keeps it; a robot never waits for an answer;
//! - an announcement stops discounting once its cell is visited, once its sender announces
//!   another target or none (a robot that is done says so), or once the sender has been silent
//!   for [`Params::announcement_expiry_moves`] of the listener's own moves. A live robot is
//!   heard once per move, so the silence of a dead one shows within a few moves, counted in
//!   steps rather than milliseconds so the rule is the same on every host. The discount only
//!   ever biases a choice and never forbids a frontier, so completion never depends on it.
//! - A robot is done when no frontier is reachable from its cell; since every cell it marks
//!   visited came with its sensing, this means its component is covered.
//!
//! **The printed utility, as a switch.** [`Params::utility`] = [`Utility::Printed`] computes
//! eqs. 4.3-4.4 literally instead: U_t = Σ d(t, t_j) / λ over the other robots' targets t_j with
//! d < λ (0 when none is that close), with the same cost, β and distance. A frontier beside a
//! teammate's target then scores higher than a lone one, so robots bunch up, which is what the
//! thesis's account of its Burgard runs describes (4.9.2: robots "come close to each other and
//! do not spread out further"). It exists to measure how much of the thesis's chapter 4 ranking
//! that reading explains (docs/results/coverage.md); the default stays Burgard 2005's rule.

use std::collections::{BTreeMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::coverage::map::{CellState, CoverageMap};
use crate::coverage::node::{CoverageEvent, CoverageMessage, CoverageNode, NodeEvent, NodeOutput, Peer, RobotSetup, WORLD_COUNTS_ROUND};
use crate::coverage::paths::{FlatSearch, PathCells};
use crate::coverage::{BodyCommand, Rank, SenseReading};
use crate::grid::{Cell, GridSize};
use crate::time::Millis;

/// Messages of the coordinated exploration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// The sender sensed at `reading.at` (now visited); `target` is its target after that step.
    Sensed {
        /// The sensing.
        reading: SenseReading,
        /// The sender's current target (None: it has none).
        target: Option<Cell>,
    },
    /// The sender changed target between two steps (None: it is done).
    Target {
        /// The new target.
        target: Option<Cell>,
    },
}

/// Parameters of the coordinated exploration (thesis 4.3.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// λ of eq. 4.4, the sphere of influence, in path-length cells: a target within distance
    /// d < λ of another robot's target loses 1 - d/λ of its utility. Default 3, the overlap of
    /// two 3 x 3 sensing windows (the thesis gives no value).
    pub lambda: f64,
    /// β of Burgard's benefit U - βV (eq. 4.5 prints it as 1). Default 1.
    pub beta: f64,
    /// How many of its own moves a robot keeps discounting a silent teammate's last announced
    /// target (fault tolerance; not in the thesis). Default 10.
    pub announcement_expiry_moves: u64,
    /// Which utility a frontier gets from the other robots' targets. Default
    /// [`Utility::Burgard2005`].
    pub utility: Utility,
    /// Whether paths (eq. 4.2's cost, the distance in P and the path walked) may cross unknown
    /// cells ([`PathCells::NotKnownBlocked`]). Default false: the thesis's Burgard uses
    /// Yamauchi's path function, which gives unknown cells infinite cost.
    pub plan_through_unknown: bool,
}

impl Default for Params {
    fn default() -> Self {
        Self { lambda: 3.0, beta: 1.0, announcement_expiry_moves: 10, utility: Utility::Burgard2005, plan_through_unknown: false }
    }
}

impl Params {
    /// Which cells a path may use.
    pub fn path_cells(&self) -> PathCells {
        PathCells::through_unknown(self.plan_through_unknown)
    }
}

/// The utility of a frontier t given the other robots' targets t_j (`[params.burgard] utility`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Utility {
    /// Burgard 2005: U_t = 1 - Σ (1 - d(t, t_j)/λ) over the t_j with d < λ; largest far from
    /// every other target.
    #[default]
    Burgard2005,
    /// Eqs. 4.3-4.4 as printed: U_t = Σ d(t, t_j)/λ over the t_j with d < λ; largest just inside
    /// λ of other targets, so it draws robots together.
    Printed,
}

/// What a robot last heard from a teammate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Announcement {
    target: Option<Cell>,
    /// The listener's move count when it last heard from that teammate.
    heard_at_move: u64,
}

/// Where a robot stands in its mission.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Waiting for the first sensing.
    Starting,
    /// Heading for targets.
    Exploring,
    /// Nothing reachable is left.
    Done,
}

/// One robot running the coordinated exploration.
#[derive(Debug)]
pub struct Robot {
    rank: Rank,
    teammates: Vec<Rank>,
    params: Params,
    /// The robot's map: its own sensing and every teammate's, merged on receipt.
    map: CoverageMap,
    position: Option<Cell>,
    target: Option<Cell>,
    /// Steps completed so far: the clock announcements expire by.
    moves: u64,
    announcements: BTreeMap<Rank, Announcement>,
    phase: Phase,
    scratch: Scratch,
    outputs: VecDeque<NodeOutput>,
}

impl Robot {
    /// A robot at start-up.
    pub fn new(setup: &RobotSetup) -> Self {
        let mut teammates: Vec<Rank> = setup.team.iter().copied().filter(|r| *r != setup.rank).collect();
        teammates.sort();
        teammates.dedup();
        Self {
            rank: setup.rank,
            teammates,
            params: setup.params.burgard.clone(),
            map: CoverageMap::new(setup.size),
            position: None,
            target: None,
            moves: 0,
            announcements: BTreeMap::new(),
            phase: Phase::Starting,
            scratch: Scratch::default(),
            outputs: VecDeque::new(),
        }
    }

    /// The robot's map.
    pub fn map(&self) -> &CoverageMap {
        &self.map
    }

    /// The robot's current target.
    pub fn target(&self) -> Option<Cell> {
        self.target
    }

    /// The teammates' targets that currently lower utilities: announced, still frontiers, and
    /// heard from within the expiry. In rank order.
    pub fn assigned_targets(&self) -> Vec<Cell> {
        self.announcements
            .values()
            .filter(|a| self.moves.saturating_sub(a.heard_at_move) <= self.params.announcement_expiry_moves)
            .filter_map(|a| a.target)
            .filter(|t| self.map.state(*t) == CellState::Frontier)
            .collect()
    }

    fn event(&mut self, event: CoverageEvent) {
        self.outputs.push_back(NodeOutput::Event(NodeEvent::Coverage(event)));
    }

    fn broadcast(&mut self, message: Message) {
        for &to in &self.teammates {
            self.outputs.push_back(NodeOutput::Send { to: Peer::Robot(to), message: CoverageMessage::Burgard(message.clone()) });
        }
    }

    /// Chooses a target from the current map and announced targets; records a change.
    fn choose_target(&mut self) {
        let Some(at) = self.position else { return };
        let assigned = self.assigned_targets();
        let chosen = self.scratch.select_target(&self.map, at, &assigned, &self.params);
        if chosen != self.target {
            self.target = chosen;
            if chosen.is_some() {
                self.event(CoverageEvent::GoalSet { cell: chosen });
            }
        }
    }

    fn needs_target(&self) -> bool {
        match (self.target, self.position) {
            (Some(target), Some(at)) => target == at || self.map.state(target) != CellState::Frontier,
            _ => true,
        }
    }

    /// After a sensing: keep or choose a target, announce, step.
    fn advance(&mut self, reading: SenseReading) {
        let Some(at) = self.position else { return };
        if self.needs_target() {
            self.choose_target();
        }
        let mut step = self.target.and_then(|t| self.scratch.from_robot.first_step(&self.map, at, t, self.params.path_cells()));
        if step.is_none() && self.target.is_some() {
            // The path is gone (it cannot be on a map that only grows, but never stall on it).
            self.target = None;
            self.choose_target();
            step = self.target.and_then(|t| self.scratch.from_robot.first_step(&self.map, at, t, self.params.path_cells()));
        }
        self.broadcast(Message::Sensed { reading, target: self.target });
        match step {
            Some(cell) => self.outputs.push_back(NodeOutput::Body(BodyCommand::MoveTo { cell, round: WORLD_COUNTS_ROUND })),
            None => self.finish(),
        }
    }

    /// Hears a teammate's current target; loses a simultaneous choice to a lower rank.
    fn hear_target(&mut self, sender: Rank, target: Option<Cell>) {
        let previous = self.announcements.insert(sender, Announcement { target, heard_at_move: self.moves });
        let newly_announced = previous.is_none_or(|p| p.target != target);
        if newly_announced && target.is_some() && target == self.target && sender < self.rank && self.phase == Phase::Exploring {
            let lost = target;
            self.choose_target();
            if let Some(cell) = lost {
                self.event(CoverageEvent::Note { what: format!("target {cell} kept by robot {sender}; chose {:?}", self.target) });
            }
            if self.target != lost {
                self.broadcast(Message::Target { target: self.target });
            }
        }
    }

    fn finish(&mut self) {
        if self.phase != Phase::Done {
            self.phase = Phase::Done;
            // The sensing just broadcast carried `target: None`, which tells the team.
            self.target = None;
            self.event(CoverageEvent::Done);
        }
    }
}

/// Burgard's choice for a robot at `at`: the reachable frontier maximising U_t - β V_t, where
/// V_t is eq. 4.2's normalised path length and U_t = 1 - Σ P(d(t, a)) over the `assigned`
/// targets of other robots. Ties go to the smallest cell. None if no frontier is reachable.
pub fn select_target(map: &CoverageMap, at: Cell, assigned: &[Cell], params: &Params) -> Option<Cell> {
    Scratch::default().select_target(map, at, assigned, params)
}

/// Buffers reused from one choice to the next, so that a choice (made about once per step)
/// allocates nothing and touches only the cells its searches reach: this is the bulk of a
/// run's time.
#[derive(Debug, Default)]
struct Scratch {
    /// The search from the robot.
    from_robot: FlatSearch,
    /// The search around one assigned target.
    around_target: FlatSearch,
    /// Σ P(d) per cell (0 between choices).
    discount: Vec<f64>,
    /// Cells whose discount is not 0.
    discounted: Vec<usize>,
}

impl Scratch {
    fn select_target(&mut self, map: &CoverageMap, at: Cell, assigned: &[Cell], params: &Params) -> Option<Cell> {
        let size = map.size();
        if !size.contains(at) {
            return None;
        }
        if self.discount.len() != size.cell_count() {
            self.discount = vec![0.0; size.cell_count()];
        }
        let chosen = self.choose(map, size.index(at), assigned, params);
        for idx in self.discounted.drain(..) {
            self.discount[idx] = 0.0;
        }
        chosen.map(|idx| size.cell_at(idx))
    }

    fn choose(&mut self, map: &CoverageMap, from: usize, assigned: &[Cell], params: &Params) -> Option<usize> {
        let size = map.size();
        let states = map.cells();
        // The robot's own cell counts as free.
        let cells = params.path_cells();
        let free = |idx: usize| idx == from || states.get(idx).is_some_and(|s| cells.admits(*s));
        let is_frontier = |idx: usize| states.get(idx) == Some(&CellState::Frontier);

        // First search only as deep as the nearest frontiers.
        self.from_robot.run(size, from, u32::MAX, &free, &is_frontier);
        let lengths = self.from_robot.lengths();
        let mut nearest: Vec<usize> = self.from_robot.order().iter().copied().filter(|idx| is_frontier(*idx)).collect();
        let nearest_length = nearest.iter().map(|idx| lengths[*idx]).min()?;
        nearest.retain(|idx| lengths[*idx] == nearest_length);
        nearest.sort_unstable();
        self.add_discounts(size, &free, assigned, params);
        // With β > 0 an undiscounted nearest frontier wins outright: every other frontier has
        // U <= 1 and V at least as large, and equality is a tie that the smaller cell wins. The
        // farthest frontier, and so the full search, are only needed when all the nearest ones
        // are discounted; the full computation below would give the same answer, only slower.
        // The printed utility has no such bound (a farther frontier may gain utility), so it
        // always takes the full computation.
        if params.beta > 0.0 && params.utility == Utility::Burgard2005 {
            if let Some(&idx) = nearest.iter().find(|idx| self.discount[**idx] <= 0.0) {
                return Some(idx);
            }
        }

        // Path lengths to every reachable frontier, for eq. 4.2's normaliser.
        self.from_robot.run(size, from, u32::MAX, &free, &|_| false);
        let lengths = self.from_robot.lengths();
        let mut frontiers: Vec<usize> = self.from_robot.order().iter().copied().filter(|idx| is_frontier(*idx)).collect();
        let farthest = frontiers.iter().map(|idx| lengths[*idx]).max()?.max(1);

        // Row-major order and a strict comparison: ties go to the smallest cell.
        frontiers.sort_unstable();
        let mut best: Option<(f64, usize)> = None;
        for idx in frontiers {
            let cost = f64::from(lengths[idx]) / f64::from(farthest);
            let utility = match params.utility {
                Utility::Burgard2005 => 1.0 - self.discount[idx],
                Utility::Printed => self.discount[idx],
            };
            let benefit = utility - params.beta * cost;
            if best.is_none_or(|(b, _)| benefit > b) {
                best = Some((benefit, idx));
            }
        }
        best.map(|(_, idx)| idx)
    }

    /// Adds P(d) to `discount` for every cell within d < λ steps of an assigned target over
    /// known-free cells: 1 - d/λ, Burgard 2005's utility reduction, or d/λ, eq. 4.4's term as
    /// printed ([`Utility::Printed`]).
    fn add_discounts(&mut self, size: GridSize, free: &impl Fn(usize) -> bool, assigned: &[Cell], params: &Params) {
        if !(params.lambda > 0.0 && params.lambda.is_finite()) {
            return;
        }
        // d < λ means at most ceil(λ) - 1 steps.
        let reach = (params.lambda.ceil() as u32).saturating_sub(1);
        for target in assigned.iter().filter(|t| size.contains(**t)) {
            let origin = size.index(*target);
            if !free(origin) {
                continue;
            }
            self.around_target.run(size, origin, reach, free, &|_| false);
            let lengths = self.around_target.lengths();
            for &idx in self.around_target.order() {
                let d = f64::from(lengths[idx]);
                if d < params.lambda {
                    // A cell may be pushed twice when its term is 0 (d = 0, printed); the reset
                    // only writes 0 again.
                    if self.discount[idx] <= 0.0 {
                        self.discounted.push(idx);
                    }
                    self.discount[idx] += match params.utility {
                        Utility::Burgard2005 => 1.0 - d / params.lambda,
                        Utility::Printed => d / params.lambda,
                    };
                }
            }
        }
    }
}

impl CoverageNode for Robot {
    fn handle_start(&mut self, _now: Millis) {
        self.outputs.push_back(NodeOutput::Body(BodyCommand::Sense));
    }

    fn handle_body_report(&mut self, _now: Millis, reading: SenseReading) {
        if self.phase == Phase::Done || !self.map.size().contains(reading.at) {
            return;
        }
        if self.phase == Phase::Exploring {
            self.moves += 1;
        }
        self.phase = Phase::Exploring;
        self.position = Some(reading.at);
        self.map.integrate_sensing(&reading);
        self.advance(reading);
    }

    fn handle_message(&mut self, _now: Millis, from: Peer, message: CoverageMessage) {
        let (Peer::Robot(sender), CoverageMessage::Burgard(message)) = (from, message) else {
            return;
        };
        if self.phase == Phase::Done || sender == self.rank || !self.teammates.contains(&sender) {
            return;
        }
        let in_grid = |c: Option<Cell>| c.is_none_or(|c| self.map.size().contains(c));
        match message {
            Message::Sensed { reading, target } => {
                if !self.map.size().contains(reading.at) || !in_grid(target) {
                    return;
                }
                self.map.integrate_sensing(&reading);
                self.hear_target(sender, target);
            }
            Message::Target { target } => {
                if in_grid(target) {
                    self.hear_target(sender, target);
                }
            }
        }
    }

    fn poll_output(&mut self) -> Option<NodeOutput> {
        self.outputs.pop_front()
    }

    fn is_finished(&self) -> bool {
        self.phase == Phase::Done
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coverage::testing::{drain, moves, open_reading, robot_setup as setup};
    use crate::grid::GridSize;

    /// A 3x7 map, all visited but two frontiers (1,0) and (1,6), each 3 steps from (1,3).
    fn two_frontier_map() -> CoverageMap {
        let size = GridSize { height: 3, width: 7 };
        let mut map = CoverageMap::new(size);
        for idx in 0..size.cell_count() {
            map.set(size.cell_at(idx), CellState::Visited);
        }
        map.set(Cell::new(1, 0), CellState::Frontier);
        map.set(Cell::new(1, 6), CellState::Frontier);
        map
    }

    #[test]
    fn a_frontier_near_another_robots_target_loses_to_an_equally_far_one() {
        let map = two_frontier_map();
        let params = Params::default();
        let at = Cell::new(1, 3);
        // Alone, the tie goes to the smaller cell.
        assert_eq!(select_target(&map, at, &[], &params), Some(Cell::new(1, 0)));
        // A teammate's target next to (1,0) discounts it: the far side wins.
        assert_eq!(select_target(&map, at, &[Cell::new(1, 1)], &params), Some(Cell::new(1, 6)));
        // And the other way round.
        assert_eq!(select_target(&map, at, &[Cell::new(1, 5)], &params), Some(Cell::new(1, 0)));
        // Beyond λ there is no reduction, so the tie-break decides again.
        assert_eq!(select_target(&map, at, &[Cell::new(1, 3)], &params), Some(Cell::new(1, 0)));
    }

    #[test]
    fn the_printed_utility_prefers_the_frontier_near_another_robots_target() {
        let map = two_frontier_map();
        let at = Cell::new(1, 3);
        let printed = Params { utility: Utility::Printed, ..Params::default() };
        // A teammate's target two steps from (1,6): Burgard 2005 sends this robot the other way,
        // the printed eqs. 4.3-4.4 send it after the teammate.
        assert_eq!(select_target(&map, at, &[Cell::new(1, 4)], &Params::default()), Some(Cell::new(1, 0)));
        assert_eq!(select_target(&map, at, &[Cell::new(1, 4)], &printed), Some(Cell::new(1, 6)));
        // A target on the frontier itself contributes d/λ = 0, so the tie-break decides.
        assert_eq!(select_target(&map, at, &[Cell::new(1, 6)], &printed), Some(Cell::new(1, 0)));
    }

    #[test]
    fn planning_through_unknown_cells_changes_the_cost_and_so_the_choice() {
        use crate::coverage::testing::{shortcut_map, SHORTCUT_AT, SHORTCUT_TARGET};
        // A teammate heads for (3,0), which discounts the three frontiers beside the robot.
        // Over known-free cells (2,4) is the farthest frontier (V = 1) and a discounted
        // neighbour wins; through the unknown cells it is 4 steps away of 5 and wins.
        let map = shortcut_map();
        let through = Params { plan_through_unknown: true, ..Params::default() };
        assert_eq!(select_target(&map, SHORTCUT_AT, &[Cell::new(3, 0)], &Params::default()), Some(Cell::new(2, 1)));
        assert_eq!(select_target(&map, SHORTCUT_AT, &[Cell::new(3, 0)], &through), Some(SHORTCUT_TARGET));
    }

    #[test]
    fn discount_falls_linearly_to_nothing_at_lambda() {
        let map = two_frontier_map();
        let size = map.size();
        let free = |idx: usize| map.cells()[idx].is_known_free();
        let mut scratch = Scratch { discount: vec![0.0; size.cell_count()], ..Scratch::default() };
        scratch.add_discounts(size, &free, &[Cell::new(1, 3)], &Params::default());
        let at = |r, c| scratch.discount[size.index(Cell::new(r, c))];
        assert_eq!(at(1, 3), 1.0);
        assert!((at(1, 4) - 2.0 / 3.0).abs() < 1e-12);
        assert!((at(0, 5) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(at(1, 6), 0.0);
        // Within two steps of (1,3): columns 1 to 5 of all three rows.
        assert_eq!(scratch.discounted.len(), 15);
    }

    #[test]
    fn the_flat_search_agrees_with_the_shared_one() {
        // Maps with walls and unknown cells, so diagonal steps are sometimes forbidden.
        let size = GridSize { height: 6, width: 7 };
        let mut search = FlatSearch::default();
        for shift in 0..5 {
            let mut map = CoverageMap::new(size);
            for idx in 0..size.cell_count() {
                let cell = size.cell_at(idx);
                let state = match (cell.row * 7 + cell.col * 3 + shift) % 5 {
                    0 => CellState::Occupied,
                    1 => CellState::Unknown,
                    2 => CellState::Frontier,
                    _ => CellState::Visited,
                };
                map.set(cell, state);
            }
            let from = Cell::new(2, 3);
            map.set(from, CellState::Visited);
            for cells in [PathCells::KnownFree, PathCells::NotKnownBlocked] {
                let expected = crate::coverage::paths::path_lengths(&map, from, cells, |_| false);
                let free = |idx: usize| cells.admits(map.cells()[idx]);
                search.run(size, size.index(from), u32::MAX, &free, &|_| false);
                assert_eq!(search.lengths(), &expected[..]);
                for idx in 0..size.cell_count() {
                    let target = size.cell_at(idx);
                    let shared = crate::coverage::paths::next_step(&map, from, target, cells);
                    assert_eq!(search.first_step(&map, from, target, cells), shared, "to {target}, {cells:?}");
                    // A step lands on a sensed free cell only, whatever the path may cross.
                    assert!(shared.is_none_or(|s| map.state(s).is_known_free() || s == target), "{s:?}", s = shared);
                }
            }
        }
    }

    /// Eqs. 4.2 and 4.5 with Burgard's discount, computed the slow and obvious way.
    fn reference_choice(map: &CoverageMap, at: Cell, assigned: &[Cell], params: &Params) -> Option<Cell> {
        use crate::coverage::paths::path_lengths;
        let size = map.size();
        let lengths = path_lengths(map, at, params.path_cells(), |_| false);
        let frontiers: Vec<usize> =
            (0..size.cell_count()).filter(|i| lengths[*i] != u32::MAX && map.cells()[*i] == CellState::Frontier).collect();
        let farthest = frontiers.iter().map(|i| lengths[*i]).max()?.max(1);
        let around: Vec<Vec<u32>> = assigned.iter().map(|a| path_lengths(map, *a, params.path_cells(), |_| false)).collect();
        let mut best: Option<(f64, usize)> = None;
        for idx in frontiers {
            let near = around.iter().map(|d| f64::from(d[idx])).filter(|d| *d < params.lambda);
            let utility = match params.utility {
                Utility::Burgard2005 => 1.0 - near.map(|d| 1.0 - d / params.lambda).sum::<f64>(),
                Utility::Printed => near.map(|d| d / params.lambda).sum::<f64>(),
            };
            let benefit = utility - params.beta * f64::from(lengths[idx]) / f64::from(farthest);
            if best.is_none_or(|(b, _)| benefit > b + 1e-12) {
                best = Some((benefit, idx));
            }
        }
        best.map(|(_, idx)| size.cell_at(idx))
    }

    #[test]
    fn the_fast_choice_equals_the_obvious_computation() {
        let size = GridSize { height: 12, width: 13 };
        let mut state = 0x2545_F491_4F6C_DD1D_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut checked = 0;
        for _ in 0..300 {
            let mut map = CoverageMap::new(size);
            for idx in 0..size.cell_count() {
                let state = match next() % 10 {
                    0 | 1 => CellState::Occupied,
                    2 => CellState::Unknown,
                    3 | 4 => CellState::Frontier,
                    _ => CellState::Visited,
                };
                map.set(size.cell_at(idx), state);
            }
            let at = size.cell_at((next() % size.cell_count() as u64) as usize);
            map.set(at, CellState::Visited);
            let assigned: Vec<Cell> = (0..next() % 5).map(|_| size.cell_at((next() % size.cell_count() as u64) as usize)).collect();
            let assigned: Vec<Cell> = assigned.into_iter().filter(|c| map.state(*c).is_known_free()).collect();
            let printed = Params { utility: Utility::Printed, ..Params::default() };
            for params in [
                Params::default(),
                Params { lambda: 5.5, beta: 0.3, ..Params::default() },
                Params { beta: 0.0, ..Params::default() },
                printed.clone(),
                Params { lambda: 5.5, beta: 0.3, ..printed.clone() },
                Params { plan_through_unknown: true, ..Params::default() },
                Params { plan_through_unknown: true, ..printed },
            ] {
                assert_eq!(
                    select_target(&map, at, &assigned, &params),
                    reference_choice(&map, at, &assigned, &params),
                    "{at} {assigned:?} {params:?}"
                );
                checked += 1;
            }
        }
        assert_eq!(checked, 2100);
    }

    #[test]
    fn cost_trades_against_utility() {
        // Frontiers at (1,4) (1 step) and (1,0) (3 steps) from (1,3); a teammate heads for (1,4).
        let mut map = two_frontier_map();
        map.set(Cell::new(1, 6), CellState::Visited);
        map.set(Cell::new(1, 4), CellState::Frontier);
        let at = Cell::new(1, 3);
        let params = Params::default();
        assert_eq!(select_target(&map, at, &[], &params), Some(Cell::new(1, 4)));
        // U = 0 - V = 1/3 versus U = 1 - V = 1: the far frontier wins.
        assert_eq!(select_target(&map, at, &[Cell::new(1, 4)], &params), Some(Cell::new(1, 0)));
        // With a heavy cost weight the near one wins anyway.
        let greedy = Params { beta: 10.0, ..Params::default() };
        assert_eq!(select_target(&map, at, &[Cell::new(1, 4)], &greedy), Some(Cell::new(1, 4)));
    }

    /// Robot `rank` of a 2-robot team on an open 5x5 grid at (2,2), after its first sensing.
    fn started(rank: u16) -> (Robot, GridSize) {
        let size = GridSize { height: 5, width: 5 };
        let mut robot = Robot::new(&setup(rank, 2, size));
        robot.handle_start(Millis(0));
        robot.handle_body_report(Millis(1), open_reading(size, Cell::new(2, 2)));
        (robot, size)
    }

    #[test]
    fn announces_its_target_with_every_sensing() {
        let (mut robot, size) = started(0);
        let out = drain(&mut robot);
        let reading = open_reading(size, Cell::new(2, 2));
        let sensed = CoverageMessage::Burgard(Message::Sensed { reading, target: Some(Cell::new(1, 1)) });
        assert!(out.contains(&NodeOutput::Send { to: Peer::Robot(Rank(1)), message: sensed }));
        assert_eq!(moves(&out), vec![Cell::new(1, 1)]);
    }

    #[test]
    fn the_higher_rank_gives_up_a_simultaneous_choice() {
        let (mut high, size) = started(1);
        drain(&mut high);
        assert_eq!(high.target(), Some(Cell::new(1, 1)));
        // Robot 0 chose the same cell at the same time.
        let same =
            CoverageMessage::Burgard(Message::Sensed { reading: open_reading(size, Cell::new(2, 2)), target: Some(Cell::new(1, 1)) });
        high.handle_message(Millis(2), Peer::Robot(Rank(0)), same.clone());
        let out = drain(&mut high);
        let changed = high.target();
        assert!(changed.is_some() && changed != Some(Cell::new(1, 1)));
        assert!(out.contains(&NodeOutput::Send {
            to: Peer::Robot(Rank(0)),
            message: CoverageMessage::Burgard(Message::Target { target: changed })
        }));
        // The lower rank keeps its target when it hears the same conflict.
        let (mut low, _) = started(0);
        drain(&mut low);
        low.handle_message(Millis(2), Peer::Robot(Rank(1)), same);
        assert_eq!(low.target(), Some(Cell::new(1, 1)));
    }

    #[test]
    fn a_silent_teammates_target_expires() {
        let (mut robot, size) = started(0);
        drain(&mut robot);
        let target = Cell::new(3, 3);
        robot.handle_message(Millis(2), Peer::Robot(Rank(1)), CoverageMessage::Burgard(Message::Target { target: Some(target) }));
        assert_eq!(robot.assigned_targets(), vec![target]);
        // Robot 0 walks along row 2 and back while robot 1 says nothing more.
        let expiry = Params::default().announcement_expiry_moves;
        for step in 0..=expiry {
            let col = if step % 2 == 0 { 1 } else { 2 };
            robot.handle_body_report(Millis(10 + step), open_reading(size, Cell::new(2, col)));
            drain(&mut robot);
            if step < expiry {
                assert_eq!(robot.assigned_targets(), vec![target], "expired after {} moves", step + 1);
            }
        }
        assert!(robot.assigned_targets().is_empty());
    }

    #[test]
    fn a_visited_target_stops_discounting() {
        let (mut robot, size) = started(0);
        drain(&mut robot);
        let target = Cell::new(3, 3);
        robot.handle_message(Millis(2), Peer::Robot(Rank(1)), CoverageMessage::Burgard(Message::Target { target: Some(target) }));
        assert_eq!(robot.assigned_targets(), vec![target]);
        let visit = CoverageMessage::Burgard(Message::Sensed { reading: open_reading(size, target), target: Some(Cell::new(4, 4)) });
        robot.handle_message(Millis(3), Peer::Robot(Rank(1)), visit);
        assert_eq!(robot.assigned_targets(), vec![Cell::new(4, 4)]);
    }

    #[test]
    fn finishes_and_says_so_when_nothing_is_reachable() {
        let size = GridSize { height: 1, width: 1 };
        let mut robot = Robot::new(&setup(0, 2, size));
        robot.handle_start(Millis(0));
        robot.handle_body_report(Millis(1), SenseReading { at: Cell::new(0, 0), neighbours: [None; 8] });
        let out = drain(&mut robot);
        assert!(robot.is_finished());
        let reading = SenseReading { at: Cell::new(0, 0), neighbours: [None; 8] };
        let last = CoverageMessage::Burgard(Message::Sensed { reading, target: None });
        assert!(out.contains(&NodeOutput::Send { to: Peer::Robot(Rank(1)), message: last }));
        assert!(out.contains(&NodeOutput::Event(NodeEvent::Coverage(CoverageEvent::Done))));
    }
}
