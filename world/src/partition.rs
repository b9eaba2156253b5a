//! The partition mission's world (thesis 6.5.2, 6.8.1): the floor plan, the robots' bodies as
//! point masses, their proximity sensors, and the walks of steps 3-4, answering the commands of
//! [`coord::partition::robot::PartitionRobot`]. The live world-server serves it over `wire`; the
//! simulated host's in-process fleet calls it directly; both therefore move bodies and discover
//! cells with the same code.
//!
//! - Step 1: the bodies move in lockstep ([`Lockstep`]). When every robot on the floor has
//!   commanded its velocity for the current step, all move at once, and each gets its next
//!   sensing `dt_s` world seconds later; when the fleet's stopping rule holds, each gets the cell
//!   it rests in. A mission without dispersion (KH) places the robots at their starts at once.
//! - Step 3: `Discover` with the generators answers with the robot's territory and the other
//!   portions of its Euclidean Voronoi cell ([`voronoi_cells`], [`discover_cell`]).
//! - Steps 3-4: `Walk` adds cells to the robot's territory and walks its bounds
//!   ([`boundary_walk`], from where the last walk ended); the answer comes after the walk's
//!   length at the walking speed.
//! - Deaths: a robot whose process died leaves the floor ([`PartitionWorld::remove`]); the
//!   survivors' sweep of its land asks `Unowned`, answered from the walks: the free cells whose
//!   territory is nobody's or a dead robot's.
//!
//! The walking speed is the dispersion's top speed (`max_speed_m_s`, default 0.5 m/s): the thesis
//! gives no figure for the wall following, and one speed for a body is the simplest reading.

use coord::partition::dispersion::{DispersionParams, Displacement, Lockstep};
use coord::partition::kh::{boundary_walk, discover_cell, voronoi_by_rank};
use coord::partition::robot::{CellRuns, PartitionCommand, PartitionObservation};
use coord::partition::{CellIndex, Floor, PartitionError};

/// An observation for robot `rank`, due `after_s` world seconds after the command that caused it.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    /// The robot.
    pub rank: usize,
    /// What it observes.
    pub observation: PartitionObservation,
    /// World seconds until it is observed.
    pub after_s: f64,
    /// The reply ends a motion that occupies the body (a walk): the body's next such motion
    /// starts only after it, so a host that paces replies queues them per robot.
    pub occupies_body: bool,
}

/// A command the world refuses: the robot-node and the world disagree, which no run of a
/// correct fleet causes, so the world names it instead of guessing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PartitionWorldError {
    /// There is no robot of that rank on the floor.
    #[error("robot {0} is not on the floor")]
    NoSuchRobot(usize),
    /// A generator list of the wrong length or with a cell off the floor.
    #[error("robot {rank} sent {got} generators for a team of {team}, or a cell off the floor")]
    BadGenerators {
        /// The robot.
        rank: usize,
        /// Generators sent.
        got: usize,
        /// The team.
        team: usize,
    },
    /// A walk that adds a cell that is blocked or off the floor.
    #[error("robot {rank} claimed cell {cell}, which is not a free cell of the floor")]
    BadCell {
        /// The robot.
        rank: usize,
        /// The cell.
        cell: usize,
    },
    /// The floor or the starts were refused.
    #[error(transparent)]
    Partition(#[from] PartitionError),
}

/// The world of a partition mission: see the module docs.
#[derive(Debug, Clone)]
pub struct PartitionWorld {
    floor: Floor,
    lockstep: Option<Lockstep>,
    dt_s: f64,
    walk_speed_m_s: f64,
    /// Velocities commanded for the current step, by rank.
    commanded: Vec<Option<Displacement>>,
    present: Vec<bool>,
    placed: bool,
    /// Where step 1 left the robots (their Voronoi generators).
    placed_cells: Vec<CellIndex>,
    standing: Vec<CellIndex>,
    /// Each cell's territory, `rank + 1` (0: nobody's).
    labels: Vec<u32>,
}

impl PartitionWorld {
    /// Robots at `starts` (rank order) on `floor`; `dispersion`: step 1 runs with these
    /// parameters, `None`: the robots are placed where they start (KH).
    pub fn new(floor: Floor, starts: &[CellIndex], dispersion: Option<&DispersionParams>) -> Result<PartitionWorld, PartitionWorldError> {
        let params = dispersion.cloned().unwrap_or_default();
        params.validate()?;
        // The lockstep checks the starts; without dispersion it is built only for that check.
        let lockstep = Lockstep::new(&floor, starts, &params)?;
        Ok(PartitionWorld {
            labels: vec![0; floor.len()],
            lockstep: dispersion.map(|_| lockstep),
            dt_s: params.dt_s,
            walk_speed_m_s: params.max_speed_m_s,
            commanded: vec![None; starts.len()],
            present: vec![true; starts.len()],
            placed: false,
            placed_cells: Vec::new(),
            standing: starts.to_vec(),
            floor,
        })
    }

    /// The floor.
    pub fn floor(&self) -> &Floor {
        &self.floor
    }

    /// Dispersion steps taken (0 without dispersion).
    pub fn dispersion_steps(&self) -> usize {
        self.lockstep.as_ref().map_or(0, Lockstep::steps)
    }

    /// Where step 1 left each robot, by rank (empty before).
    pub fn placed_cells(&self) -> &[CellIndex] {
        &self.placed_cells
    }

    /// Where each robot stands now, by rank.
    pub fn standing(&self) -> &[CellIndex] {
        &self.standing
    }

    /// The first observations: the sensing of step 0, or (without dispersion) the start cells.
    pub fn begin(&mut self) -> Vec<Reply> {
        match &self.lockstep {
            Some(_) => self.sensings(0.0),
            None => self.place(),
        }
    }

    /// Takes robot `rank` off the floor (its process died): it is no longer sensed, moved or
    /// waited for. Returns what that releases (a step nobody else was waiting on).
    pub fn remove(&mut self, rank: usize) -> Vec<Reply> {
        if let Some(slot) = self.present.get_mut(rank) {
            *slot = false;
        }
        if let Some(lockstep) = self.lockstep.as_mut() {
            lockstep.remove(rank);
        }
        self.step_if_complete()
    }

    /// Robot `rank`'s command, and what it causes.
    pub fn command(&mut self, rank: usize, command: PartitionCommand) -> Result<Vec<Reply>, PartitionWorldError> {
        if !self.present.get(rank).copied().unwrap_or(false) {
            return Err(PartitionWorldError::NoSuchRobot(rank));
        }
        match command {
            PartitionCommand::Velocity { step, velocity } => {
                let current = self.dispersion_steps() as u32;
                // A late or repeated answer (after the dispersion, or for a past step) is
                // ignored: the step it was for has been taken.
                if self.placed || step != current || !(velocity.x.is_finite() && velocity.y.is_finite()) {
                    return Ok(Vec::new());
                }
                self.commanded[rank] = Some(velocity);
                Ok(self.step_if_complete())
            }
            PartitionCommand::Discover { generators } => {
                let team = self.present.len();
                if generators.len() != team || generators.iter().flatten().any(|&g| g as usize >= self.floor.len()) {
                    return Err(PartitionWorldError::BadGenerators { rank, got: generators.len(), team });
                }
                let cells: Vec<Option<CellIndex>> = generators.iter().map(|g| g.map(|g| g as CellIndex)).collect();
                let voronoi = voronoi_by_rank(&self.floor, &cells);
                let discovery = discover_cell(&self.floor, &voronoi, rank as u32 + 1, self.standing[rank]);
                let observation = PartitionObservation::Discovered {
                    territory: CellRuns::from_sorted(&discovery.territory),
                    portions: discovery.portions.iter().map(|p| CellRuns::from_sorted(p)).collect(),
                };
                Ok(vec![Reply { rank, observation, after_s: 0.0, occupies_body: false }])
            }
            PartitionCommand::Unowned { dead } => {
                let dead_label = |label: u32| label > 0 && dead.contains(&((label - 1) as u16));
                let cells: Vec<CellIndex> = (0..self.floor.len())
                    .filter(|&c| self.floor.is_free(c) && (self.labels[c] == 0 || dead_label(self.labels[c])))
                    .collect();
                let observation = PartitionObservation::Unowned { cells: CellRuns::from_sorted(&cells) };
                Ok(vec![Reply { rank, observation, after_s: 0.0, occupies_body: false }])
            }
            PartitionCommand::Walk { added } => {
                let label = rank as u32 + 1;
                for cell in added.cells() {
                    if !self.floor.is_free(cell) {
                        return Err(PartitionWorldError::BadCell { rank, cell });
                    }
                    self.labels[cell] = label;
                }
                let mask: Vec<bool> = self.labels.iter().map(|&l| l == label).collect();
                let path = boundary_walk(&self.floor, &mask, self.standing[rank]);
                if let Some(&end) = path.last() {
                    self.standing[rank] = end;
                }
                let cells = path.len().saturating_sub(1) as u64;
                let after_s = cells as f64 * self.floor.cell_m() / self.walk_speed_m_s;
                Ok(vec![Reply { rank, observation: PartitionObservation::Walked { cells }, after_s, occupies_body: true }])
            }
        }
    }

    /// Moves the fleet if every robot on the floor has commanded this step.
    fn step_if_complete(&mut self) -> Vec<Reply> {
        if self.placed {
            return Vec::new();
        }
        let Some(lockstep) = self.lockstep.as_mut() else { return Vec::new() };
        if (0..self.present.len()).any(|r| self.present[r] && self.commanded[r].is_none()) {
            return Vec::new();
        }
        let commanded: Vec<Displacement> = self.commanded.iter_mut().map(|c| c.take().unwrap_or_else(Displacement::zeros)).collect();
        lockstep.apply(&self.floor, &commanded);
        if lockstep.is_over() {
            return self.place();
        }
        self.sensings(self.dt_s)
    }

    fn sensings(&self, after_s: f64) -> Vec<Reply> {
        let Some(lockstep) = &self.lockstep else { return Vec::new() };
        let step = lockstep.steps() as u32;
        lockstep
            .present()
            .map(|rank| Reply {
                rank,
                observation: PartitionObservation::Sensed {
                    step,
                    sensing: lockstep.sensing(&self.floor, rank),
                    velocity: lockstep.velocity(rank),
                },
                after_s,
                occupies_body: false,
            })
            .collect()
    }

    fn place(&mut self) -> Vec<Reply> {
        self.placed = true;
        if let Some(lockstep) = &self.lockstep {
            self.standing = lockstep.cells(&self.floor);
        }
        self.placed_cells = self.standing.clone();
        let steps = self.dispersion_steps() as u32;
        let absent: Vec<u16> = (0..self.present.len()).filter(|&r| !self.present[r]).map(|r| r as u16).collect();
        (0..self.present.len())
            .filter(|&r| self.present[r])
            .map(|rank| Reply {
                rank,
                observation: PartitionObservation::Placed { cell: self.standing[rank] as u32, steps, absent: absent.clone() },
                after_s: 0.0,
                occupies_body: false,
            })
            .collect()
    }
}
