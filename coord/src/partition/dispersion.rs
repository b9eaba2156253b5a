//! Step 1 of the pipeline (thesis 6.6, step 1; 6.5.2; 6.8.1): the robots leave a compact start
//! and spread over the unknown floor by a potential field, after Howard, Matarić and Sukhatme
//! 2002 ("Mobile sensor network deployment using potential fields").
//!
//! Howard et al. treat every sensed obstacle point and every other robot as a like charge: each
//! pushes the robot away with a force that falls with the square of the distance, and a viscous
//! friction term makes the robots come to rest once the pushes balance or fade out of sensor
//! range. Here, as in the thesis's simulation (6.8.1), a robot is a point mass with 12 infrared
//! proximity sensors 30° apart (6.5.2, assumption 1): each sensor is a ray that reports the
//! distance to the nearest blocked cell (or the edge of the grid) up to the sensor range. Robots
//! localise themselves and their peers (6.5.2, assumption 3), so a robot also knows the offset of
//! every other robot within sensor range, and each of those pushes it too.
//!
//! The module is split the way the two hosts need it:
//! - [`dispersion_step`] is one robot's rule: given its velocity and its sensing, the velocity it
//!   commands next. A robot node runs exactly this.
//! - [`sense`] and [`clip_move`] are the world's side: the simulated sensors (ray casting on the
//!   floor) and the body that cannot move into a wall.
//! - [`disperse`] is the whole fleet on the simulated host: it calls the two sides in lockstep
//!   until the fleet is at rest.
//!
//! A potential field has local minima, and doors are one: pushes fade beyond the sensor range
//! and a narrow door's jambs push a robot back, so robots that start packed inside a room
//! spread over that room and rarely leave it. On the rooms floor of the KH tests
//! (`kh_imbalance_on_a_floor_of_rooms`) five robots started in a random cell end with a
//! territory area CV near 1.96 (sample SD; the worst possible for five is √5 ≈ 2.24), against
//! about 0.66 for robots placed at random. The thesis's KH figures use random placements (6.8.2).
//!
//! It is not the partitioning itself: the robots' final cells are the Voronoi generators of step
//! 2 ([`super::kh`]).
//!
//! Coordinates are metres with x along columns and y along rows (y grows southward, with the row
//! index): cell (r, c) spans `[c·s, (c+1)·s) x [r·s, (r+1)·s)` for a cell side `s`, its centre at
//! `((c + 0.5)·s, (r + 0.5)·s)`. Sensor k points at `k·30°` from +x towards +y.

use std::f64::consts::PI;

use nalgebra::{Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{CellIndex, Floor, PartitionError};

/// A position in metres (x along columns, y along rows).
pub type Position = Point2<f64>;

/// A velocity or displacement in metres (per second for a velocity).
pub type Displacement = Vector2<f64>;

/// Proximity sensors per robot (thesis 6.5.2, assumption 1).
pub const SENSOR_COUNT: usize = 12;

/// The angle between two neighbouring sensors: 30°.
pub const SENSOR_SPACING_RAD: f64 = PI / 6.0;

/// How far short of a blocked cell a clipped move stops, as a fraction of the cell side: enough
/// to keep the robot's cell (the floor of its coordinates) the free cell it stands in despite
/// rounding, far below anything a sensor or a force could notice.
const WALL_MARGIN_CELLS: f64 = 1e-6;

/// Parameters of the potential-field dispersion. Howard et al. give no values for an indoor map
/// at the thesis's scale; the defaults below are chosen for robots a fraction of a metre wide in
/// rooms a few metres across (thesis 6.8.1: maps of 500 to 1000 m²).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DispersionParams {
    /// How far the proximity sensors see, and how far away another robot still pushes, in metres.
    /// Default 2: the reach of a long-range infrared ranger (the Sharp GP2Y0A02 family reads to
    /// 1.5 m) rounded up, and about the width of the thesis maps' corridors, so a robot in a
    /// room feels the room's walls and its roommates and spreads over the room, while robots in
    /// different rooms stop pushing each other once a wall or 2 m separates them.
    pub sensor_range_m: f64,
    /// `k_o`: the strength of an obstacle hit; a hit at distance d pushes with `k_o / d²`
    /// (m³/s² for a unit mass). Default 0.1: a wall 1 m ahead accelerates the robot by about
    /// 0.1 m/s² per sensor that sees it.
    pub obstacle_gain: f64,
    /// `k_n`: the strength of another robot; a robot at distance d pushes with `k_n / d²`.
    /// Default 0.1, the same as a wall hit, as in Howard et al. where both are like charges.
    pub robot_gain: f64,
    /// `ν`: viscous friction, the velocity lost per second per metre per second. Default 1: a
    /// robot left alone loses 10 % of its speed per default step, so it settles within a few
    /// seconds of its pushes fading.
    pub damping_per_s: f64,
    /// Distances below this count as this in the inverse-square terms, in metres, so a robot
    /// touching a wall or another robot feels a large but finite push. Default 0.05 (one cell
    /// of the thesis's 0.05 m maps).
    pub min_distance_m: f64,
    /// The fastest a robot moves, in m/s. Default 0.5, a walking pace for an indoor robot.
    pub max_speed_m_s: f64,
    /// The time step, in seconds. Default 0.1.
    pub dt_s: f64,
    /// A robot slower than this is at rest, in m/s. Default 0.01.
    pub stop_speed_m_s: f64,
    /// The dispersion ends once every robot has been at rest for this many consecutive steps.
    /// Default 20 (2 s at the default step).
    pub stop_steps: usize,
    /// The dispersion ends after this many steps even if the fleet is still moving. Default 3000
    /// (5 minutes of simulated time at the default step).
    pub max_steps: usize,
}

impl Default for DispersionParams {
    fn default() -> Self {
        Self {
            sensor_range_m: 2.0,
            obstacle_gain: 0.1,
            robot_gain: 0.1,
            damping_per_s: 1.0,
            min_distance_m: 0.05,
            max_speed_m_s: 0.5,
            dt_s: 0.1,
            stop_speed_m_s: 0.01,
            stop_steps: 20,
            max_steps: 3000,
        }
    }
}

impl DispersionParams {
    /// Refuses values the simulation cannot run with: non-finite numbers, non-positive ranges,
    /// speeds and steps, negative gains or damping, and a zero `stop_steps`.
    pub fn validate(&self) -> Result<(), PartitionError> {
        let positive = [
            ("sensor_range_m", self.sensor_range_m),
            ("min_distance_m", self.min_distance_m),
            ("max_speed_m_s", self.max_speed_m_s),
            ("dt_s", self.dt_s),
            ("stop_speed_m_s", self.stop_speed_m_s),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(PartitionError::InvalidParameter { name, reason: format!("must be a positive number, got {value}") });
            }
        }
        let non_negative = [("obstacle_gain", self.obstacle_gain), ("robot_gain", self.robot_gain), ("damping_per_s", self.damping_per_s)];
        for (name, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PartitionError::InvalidParameter { name, reason: format!("must be a non-negative number, got {value}") });
            }
        }
        if self.stop_steps == 0 {
            return Err(PartitionError::InvalidParameter { name: "stop_steps", reason: "must be at least 1".into() });
        }
        Ok(())
    }
}

/// Another robot as one robot senses it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Peer {
    /// The other robot's rank (its index in the fleet).
    pub rank: usize,
    /// Its position minus the sensing robot's, in metres.
    pub offset: Displacement,
}

/// What one robot senses at one instant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sensing {
    /// Sensor k's reading: the distance in metres along the ray at `k·30°` to the nearest
    /// blocked cell or the grid's edge; `None` when nothing is within range.
    pub ranges: [Option<f64>; SENSOR_COUNT],
    /// The other robots within sensor range, in rank order.
    pub peers: Vec<Peer>,
}

/// The unit vector of sensor `k` (`k·30°` from +x towards +y).
pub fn sensor_direction(k: usize) -> Displacement {
    let angle = k as f64 * SENSOR_SPACING_RAD;
    Displacement::new(angle.cos(), angle.sin())
}

/// The centre of `cell`, in metres.
pub fn cell_centre(floor: &Floor, cell: CellIndex) -> Position {
    let (row, col) = floor.row_col(cell);
    let s = floor.cell_m();
    Position::new((col as f64 + 0.5) * s, (row as f64 + 0.5) * s)
}

/// The cell `position` lies in, or `None` off the grid.
pub fn cell_of(floor: &Floor, position: Position) -> Option<CellIndex> {
    let s = floor.cell_m();
    let (col, row) = ((position.x / s).floor(), (position.y / s).floor());
    let inside = col >= 0.0 && row >= 0.0 && (col as usize) < floor.width() && (row as usize) < floor.height();
    inside.then(|| floor.index(row as usize, col as usize))
}

/// Walks the cells a ray from `origin` along the unit vector `direction` crosses, in order, up to
/// `length_m` metres (Amanatides and Woo's grid traversal), and returns the distance in metres at
/// which it first enters a cell that is blocked or off the grid, if within `length_m`. Where the
/// ray passes exactly through a cell corner it steps along x first, so consecutive cells are
/// always 4-adjacent and a move never slips diagonally between two blocked cells.
fn first_blocked_along(floor: &Floor, origin: Position, direction: Displacement, length_m: f64) -> Option<f64> {
    let s = floor.cell_m();
    let (px, py) = (origin.x / s, origin.y / s);
    let (mut col, mut row) = (px.floor() as isize, py.floor() as isize);
    if !floor.is_free_at(row, col) {
        return Some(0.0);
    }
    let length = length_m / s;
    let step_col: isize = if direction.x > 0.0 { 1 } else { -1 };
    let step_row: isize = if direction.y > 0.0 { 1 } else { -1 };
    let (mut next_x, delta_x) = if direction.x > 0.0 {
        ((col as f64 + 1.0 - px) / direction.x, 1.0 / direction.x)
    } else if direction.x < 0.0 {
        ((px - col as f64) / -direction.x, -1.0 / direction.x)
    } else {
        (f64::INFINITY, f64::INFINITY)
    };
    let (mut next_y, delta_y) = if direction.y > 0.0 {
        ((row as f64 + 1.0 - py) / direction.y, 1.0 / direction.y)
    } else if direction.y < 0.0 {
        ((py - row as f64) / -direction.y, -1.0 / direction.y)
    } else {
        (f64::INFINITY, f64::INFINITY)
    };
    loop {
        let t = next_x.min(next_y);
        if t > length {
            return None;
        }
        if next_x <= next_y {
            col += step_col;
            next_x += delta_x;
        } else {
            row += step_row;
            next_y += delta_y;
        }
        if !floor.is_free_at(row, col) {
            return Some(t * s);
        }
    }
}

/// Casts one proximity sensor: the distance from `origin` along the unit vector `direction` to
/// the nearest blocked cell or grid edge, or `None` if there is none within `range_m`.
pub fn ray_cast(floor: &Floor, origin: Position, direction: Displacement, range_m: f64) -> Option<f64> {
    first_blocked_along(floor, origin, direction, range_m)
}

/// The simulated sensors of robot `me` when the fleet stands at `positions`: its 12 ray-cast
/// readings and the other robots within `params.sensor_range_m` (straight-line distance: the
/// robots localise each other and share positions, thesis 6.5.2 and 6.8.1, so walls do not hide
/// a peer).
pub fn sense(floor: &Floor, positions: &[Position], me: usize, params: &DispersionParams) -> Sensing {
    let origin = positions[me];
    let ranges = std::array::from_fn(|k| ray_cast(floor, origin, sensor_direction(k), params.sensor_range_m));
    let peers = positions
        .iter()
        .enumerate()
        .filter(|(rank, _)| *rank != me)
        .map(|(rank, p)| Peer { rank, offset: p - origin })
        .filter(|peer| peer.offset.norm() <= params.sensor_range_m)
        .collect();
    Sensing { ranges, peers }
}

/// One robot's rule (Howard et al.'s control law, integrated by one Euler step): the velocity
/// robot `rank` commands next, given its current `velocity` and its `sensing`.
///
/// Force = Σ over sensor hits of `k_o / d²` pointing away from the hit + Σ over peers of
/// `k_n / d²` pointing away from the peer − `ν`·velocity; the new velocity is the old plus
/// force·dt (unit mass), capped at the maximum speed. Two robots at exactly one point have no
/// direction between them: the lower rank is pushed towards −x and the higher towards +x, so
/// they separate deterministically.
pub fn dispersion_step(rank: usize, velocity: Displacement, sensing: &Sensing, params: &DispersionParams) -> Displacement {
    let mut force = Displacement::zeros();
    for (k, reading) in sensing.ranges.iter().enumerate() {
        if let Some(d) = reading {
            let d = d.max(params.min_distance_m);
            force -= sensor_direction(k) * (params.obstacle_gain / (d * d));
        }
    }
    for peer in &sensing.peers {
        let distance = peer.offset.norm();
        let towards_peer = if distance > 0.0 {
            peer.offset / distance
        } else if rank < peer.rank {
            Displacement::new(1.0, 0.0)
        } else {
            Displacement::new(-1.0, 0.0)
        };
        let d = distance.max(params.min_distance_m);
        force -= towards_peer * (params.robot_gain / (d * d));
    }
    force -= velocity * params.damping_per_s;
    let next = velocity + force * params.dt_s;
    let speed = next.norm();
    if speed > params.max_speed_m_s {
        next * (params.max_speed_m_s / speed)
    } else {
        next
    }
}

/// The body's side of a move: where a robot at `from` ends when it tries to go straight to `to`.
/// It stops just short of the first blocked cell (or the grid's edge) on the way, so it never
/// enters one; otherwise it reaches `to`. The cells it passes through are 4-adjacent in turn,
/// so a robot never leaves its 4-connected component of free space.
pub fn clip_move(floor: &Floor, from: Position, to: Position) -> Position {
    let delta = to - from;
    let length = delta.norm();
    if length == 0.0 {
        return from;
    }
    let direction = delta / length;
    match first_blocked_along(floor, from, direction, length) {
        None => to,
        Some(hit) => from + direction * (hit - WALL_MARGIN_CELLS * floor.cell_m()).max(0.0),
    }
}

/// The result of a dispersion.
#[derive(Debug, Clone, PartialEq)]
pub struct Dispersion {
    /// Each robot's final position, in metres, by rank.
    pub positions: Vec<Position>,
    /// Each robot's final cell, by rank, all distinct: the Voronoi generators of step 2. A robot
    /// whose position lies in a cell a lower rank already holds takes the free cell nearest to
    /// its position's cell by 4-connected path length that no lower rank holds (ties to the
    /// lower cell index); its position is left as simulated.
    pub cells: Vec<CellIndex>,
    /// Time steps simulated.
    pub steps: usize,
}

/// `n` free cells packed around a start point: the compact initial configuration of step 1.
/// The cells are the `n` nearest to `start` by 4-connected path length, the start itself
/// first, ties going to the lower row-major index; without a start, a free cell drawn uniformly
/// by `ChaCha8Rng::seed_from_u64(seed)` is the start point (the seed is unused otherwise).
/// Errors: no robots, no free cell, a start that is not a free cell, or fewer than `n` cells
/// reachable from the start.
pub fn compact_start(floor: &Floor, n: usize, start: Option<CellIndex>, seed: u64) -> Result<Vec<CellIndex>, PartitionError> {
    if n == 0 {
        return Err(PartitionError::ZeroRobots);
    }
    let free: Vec<CellIndex> = (0..floor.len()).filter(|&i| floor.is_free(i)).collect();
    if free.is_empty() {
        return Err(PartitionError::NoFreeCell);
    }
    let start = match start {
        Some(cell) if floor.is_free(cell) => cell,
        Some(cell) => {
            return Err(PartitionError::InvalidParameter { name: "start", reason: format!("cell {cell} is not a free cell") });
        }
        None => free[ChaCha8Rng::seed_from_u64(seed).random_range(0..free.len())],
    };
    let distance = floor.distances_from(&[start], |_| true);
    let mut reachable: Vec<(u32, CellIndex)> = free.iter().filter(|&&i| distance[i] != u32::MAX).map(|&i| (distance[i], i)).collect();
    if reachable.len() < n {
        return Err(PartitionError::TooManyRobots { robots: n, free_cells: reachable.len() });
    }
    reachable.sort_unstable();
    Ok(reachable.into_iter().take(n).map(|(_, cell)| cell).collect())
}

/// The whole fleet on the simulated host: robots start at the centres of `starts` (rank order),
/// and every step each robot senses the fleet as it stood at the start of the step
/// ([`sense`]), commands a velocity ([`dispersion_step`]) and moves by velocity·dt, clipped at
/// walls ([`clip_move`]); its velocity becomes what it actually moved over dt (a robot that
/// bumps into a wall stops there). It ends when every robot has been slower than
/// `stop_speed_m_s` for `stop_steps` consecutive steps, or after `max_steps`.
///
/// Errors: invalid parameters, no robots, or a start that is not a free cell or is shared.
pub fn disperse(floor: &Floor, starts: &[CellIndex], params: &DispersionParams) -> Result<Dispersion, PartitionError> {
    let mut lockstep = Lockstep::new(floor, starts, params)?;
    let ranks: Vec<usize> = (0..starts.len()).collect();
    while !lockstep.is_over() {
        let commands: Vec<Displacement> =
            ranks.iter().map(|&rank| dispersion_step(rank, lockstep.velocity(rank), &lockstep.sensing(floor, rank), params)).collect();
        lockstep.apply(floor, &commands);
    }
    Ok(Dispersion { cells: lockstep.cells(floor), positions: lockstep.positions, steps: lockstep.steps })
}

/// The world's side of a dispersion, one step at a time: where the bodies are, how fast each
/// moved in the last step (its odometry), and the stopping rule. [`disperse`] drives it with
/// every robot's rule in one loop; a live world-server drives the same type with the velocities
/// its robot nodes command, so both hosts move the bodies by the same arithmetic in the same
/// order and a seed gives the same cells on both.
///
/// The stopping rule is the fleet's, so the world applies it (a robot alone cannot know that
/// the others have come to rest): the dispersion is over once every live robot has been slower
/// than `stop_speed_m_s` for `stop_steps` consecutive steps, or after `max_steps`.
#[derive(Debug, Clone)]
pub struct Lockstep {
    params: DispersionParams,
    positions: Vec<Position>,
    velocities: Vec<Displacement>,
    /// Robots taken off the floor (their process died); they are neither sensed nor moved.
    removed: Vec<bool>,
    calm_steps: usize,
    steps: usize,
}

impl Lockstep {
    /// Bodies at the centres of `starts`, in rank order, at rest.
    ///
    /// Errors: invalid parameters, no robots, or a start that is not a free cell or holds two
    /// robots.
    pub fn new(floor: &Floor, starts: &[CellIndex], params: &DispersionParams) -> Result<Lockstep, PartitionError> {
        params.validate()?;
        if starts.is_empty() {
            return Err(PartitionError::ZeroRobots);
        }
        let mut seen = vec![false; floor.len()];
        for &cell in starts {
            if !floor.is_free(cell) || seen[cell] {
                return Err(PartitionError::InvalidParameter {
                    name: "starts",
                    reason: format!("cell {cell} is not a free cell or holds two robots"),
                });
            }
            seen[cell] = true;
        }
        Ok(Lockstep {
            params: params.clone(),
            positions: starts.iter().map(|&c| cell_centre(floor, c)).collect(),
            velocities: vec![Displacement::zeros(); starts.len()],
            removed: vec![false; starts.len()],
            calm_steps: 0,
            steps: 0,
        })
    }

    /// Whether the stopping rule holds.
    pub fn is_over(&self) -> bool {
        self.steps >= self.params.max_steps || self.calm_steps >= self.params.stop_steps
    }

    /// Steps taken so far.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The robots still on the floor, by rank.
    pub fn present(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.positions.len()).filter(|&r| !self.removed[r])
    }

    /// What robot `rank` senses now: the walls, and the other robots on the floor.
    pub fn sensing(&self, floor: &Floor, rank: usize) -> Sensing {
        let mut sensing = sense(floor, &self.positions, rank, &self.params);
        sensing.peers.retain(|peer| !self.removed[peer.rank]);
        sensing
    }

    /// How fast robot `rank` moved in the last step (zero before the first).
    pub fn velocity(&self, rank: usize) -> Displacement {
        self.velocities[rank]
    }

    /// Robot `rank`'s position.
    pub fn position(&self, rank: usize) -> Position {
        self.positions[rank]
    }

    /// Takes robot `rank` off the floor (out of range: ignored).
    pub fn remove(&mut self, rank: usize) {
        if let Some(slot) = self.removed.get_mut(rank) {
            *slot = true;
        }
    }

    /// One step: every robot on the floor moves by its commanded velocity (`commanded[rank]`,
    /// sensed from where the fleet stood before this step) times dt, clipped at walls, in rank
    /// order; its velocity becomes what it actually moved over dt. Removed robots' entries are
    /// ignored, as are ranks past the end of `commanded` (they stand still).
    pub fn apply(&mut self, floor: &Floor, commanded: &[Displacement]) {
        let dt = self.params.dt_s;
        for rank in 0..self.positions.len() {
            if self.removed[rank] {
                continue;
            }
            let velocity = commanded.get(rank).copied().unwrap_or_else(Displacement::zeros);
            let from = self.positions[rank];
            let reached = clip_move(floor, from, from + velocity * dt);
            self.velocities[rank] = (reached - from) / dt;
            self.positions[rank] = reached;
        }
        self.steps += 1;
        let stop = self.params.stop_speed_m_s;
        if self.present().all(|r| self.velocities[r].norm() < stop) {
            self.calm_steps += 1;
        } else {
            self.calm_steps = 0;
        }
    }

    /// The distinct cells the robots end in (rank order; removed robots included, so ranks
    /// keep their places): see [`Dispersion::cells`]. A removed robot's entry is the cell it
    /// stood in, which it does not take from the others: its body left the floor, so a fleet
    /// that lost a robot rests where the same fleet without it would.
    pub fn cells(&self, floor: &Floor) -> Vec<CellIndex> {
        distinct_cells(floor, &self.positions, &self.removed)
    }
}

/// Each position's cell, made distinct by rank (removed robots take none): see
/// [`Dispersion::cells`].
fn distinct_cells(floor: &Floor, positions: &[Position], removed: &[bool]) -> Vec<CellIndex> {
    let mut taken = vec![false; floor.len()];
    let mut cells = Vec::with_capacity(positions.len());
    for (rank, &position) in positions.iter().enumerate() {
        if removed.get(rank) == Some(&true) {
            cells.push(cell_of(floor, position).unwrap_or(0));
            continue;
        }
        // A robot only ever moves through free cells (`clip_move`), so its position's cell is
        // free; the fallback to cell 0 cannot be taken.
        let own = cell_of(floor, position).unwrap_or(0);
        let cell = if taken[own] {
            let distance = floor.distances_from(&[own], |_| true);
            // The robots in one component started in distinct cells of it and never leave it, so
            // it has an untaken cell for each of them; keeping the shared cell is unreachable.
            (0..floor.len()).filter(|&i| distance[i] != u32::MAX && !taken[i]).min_by_key(|&i| (distance[i], i)).unwrap_or(own)
        } else {
            own
        };
        taken[cell] = true;
        cells.push(cell);
    }
    cells
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room(height: usize, width: usize) -> Floor {
        Floor::new(height, width, vec![true; height * width], 0.5).unwrap()
    }

    #[test]
    fn rays_stop_at_walls_and_the_grid_edge() {
        // Row 1 of a 3x5 floor at 1 m, a wall in column 3.
        let floor = Floor::from_ascii(&[".....", "...#.", "....."], 1.0).unwrap();
        let origin = cell_centre(&floor, floor.index(1, 0));
        let east = ray_cast(&floor, origin, sensor_direction(0), 10.0).unwrap();
        assert!((east - 2.5).abs() < 1e-9, "{east}");
        let west = ray_cast(&floor, origin, sensor_direction(6), 10.0).unwrap();
        assert!((west - 0.5).abs() < 1e-9, "{west}");
        assert_eq!(ray_cast(&floor, origin, sensor_direction(0), 2.0), None);
        // 30° below east: leaves the grid through its south edge at y = 3, 1.5 m down.
        let south_east = ray_cast(&floor, origin, sensor_direction(1), 10.0).unwrap();
        assert!((south_east - 3.0).abs() < 1e-9, "{south_east}");
    }

    #[test]
    fn moves_stop_short_of_walls() {
        let floor = Floor::from_ascii(&["..#", "..."], 1.0).unwrap();
        let from = cell_centre(&floor, 0);
        let to = Position::new(2.7, 0.5);
        let reached = clip_move(&floor, from, to);
        assert!(reached.x < 2.0 && reached.x > 1.99, "{reached}");
        assert_eq!(cell_of(&floor, reached), Some(1));
        // Diagonally through the corner point between two blocked cells: the move stops in
        // the first cell, since the two free cells are not 4-connected.
        let diagonal = Floor::from_ascii(&[".#", "#."], 1.0).unwrap();
        let reached = clip_move(&diagonal, Position::new(0.5, 0.5), Position::new(1.5, 1.5));
        assert_eq!(cell_of(&diagonal, reached), Some(0));
        assert_eq!(clip_move(&floor, from, from), from);
    }

    #[test]
    fn a_lone_robot_is_pushed_away_from_a_near_wall() {
        let params = DispersionParams::default();
        let floor = room(4, 20);
        let mut positions = vec![Position::new(0.3, 1.0)];
        let sensing = sense(&floor, &positions, 0, &params);
        let velocity = dispersion_step(0, Displacement::zeros(), &sensing, &params);
        assert!(velocity.x > 0.0, "{velocity}");
        assert!(velocity.norm() <= params.max_speed_m_s + 1e-12);
        // Two robots at one point separate, lower rank towards -x.
        positions = vec![Position::new(5.0, 1.0), Position::new(5.0, 1.0)];
        let v0 = dispersion_step(0, Displacement::zeros(), &sense(&floor, &positions, 0, &params), &params);
        let v1 = dispersion_step(1, Displacement::zeros(), &sense(&floor, &positions, 1, &params), &params);
        assert!(v0.x < 0.0 && v1.x > 0.0, "{v0} {v1}");
    }

    #[test]
    fn compact_start_packs_nearest_cells_with_low_index_ties() {
        let floor = Floor::from_ascii(&["....", "..#.", "...."], 1.0).unwrap();
        let cells = compact_start(&floor, 4, Some(floor.index(1, 1)), 0).unwrap();
        // Distance 0: (1,1); distance 1: (0,1), (1,0), (2,1) in index order.
        assert_eq!(cells, vec![5, 1, 4, 9]);
        let seeded = compact_start(&floor, 3, None, 7).unwrap();
        assert_eq!(seeded, compact_start(&floor, 3, None, 7).unwrap());
        assert_eq!(compact_start(&floor, 0, None, 0), Err(PartitionError::ZeroRobots));
        assert_eq!(compact_start(&floor, 12, Some(0), 0), Err(PartitionError::TooManyRobots { robots: 12, free_cells: 11 }));
        assert!(matches!(compact_start(&floor, 1, Some(6), 0), Err(PartitionError::InvalidParameter { name: "start", .. })));
    }

    #[test]
    fn the_fleet_spreads_out_and_comes_to_rest_in_free_distinct_cells() {
        // A 10 m x 15 m hall at 0.5 m per cell with a pillar.
        let mut rows = vec!["..............................".to_string(); 20];
        rows[10] = "..........#####...............".into();
        let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
        let floor = Floor::from_ascii(&rows, 0.5).unwrap();
        let params = DispersionParams::default();
        let starts = compact_start(&floor, 6, Some(floor.index(2, 2)), 0).unwrap();
        let spread = |centres: &[Position]| {
            let mut least = f64::INFINITY;
            for i in 0..centres.len() {
                for j in 0..i {
                    least = least.min((centres[i] - centres[j]).norm());
                }
            }
            least
        };
        let outcome = disperse(&floor, &starts, &params).unwrap();
        assert!(outcome.steps < params.max_steps, "the fleet should come to rest");
        assert!(outcome.cells.iter().all(|&c| floor.is_free(c)));
        let mut distinct = outcome.cells.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), 6);
        // From 0.5 m apart to about the sensor range apart: pushes fade beyond it.
        let before: Vec<Position> = starts.iter().map(|&c| cell_centre(&floor, c)).collect();
        assert_eq!(spread(&before), 0.5);
        assert!(spread(&outcome.positions) > 1.5, "{}", spread(&outcome.positions));
        assert_eq!(outcome, disperse(&floor, &starts, &params).unwrap());
    }

    #[test]
    fn robots_never_cross_walls() {
        // Two rooms joined by nothing: the robots of the west room stay there.
        let floor = Floor::from_ascii(&["....#....", "....#....", "....#....", "....#...."], 1.0).unwrap();
        let params = DispersionParams { max_steps: 500, ..DispersionParams::default() };
        let outcome = disperse(&floor, &[0, 1, 9], &params).unwrap();
        for &cell in &outcome.cells {
            assert!(floor.row_col(cell).1 < 4, "{cell}");
        }
    }

    #[test]
    fn bad_requests_are_named_errors() {
        let floor = room(3, 3);
        let params = DispersionParams::default();
        assert_eq!(disperse(&floor, &[], &params), Err(PartitionError::ZeroRobots));
        assert!(matches!(disperse(&floor, &[1, 1], &params), Err(PartitionError::InvalidParameter { name: "starts", .. })));
        let bad = DispersionParams { dt_s: 0.0, ..params.clone() };
        assert!(matches!(disperse(&floor, &[1], &bad), Err(PartitionError::InvalidParameter { name: "dt_s", .. })));
        assert!(params_from(&[("sensor_rnage_m", 1.0)]).is_err());
        let parsed = params_from(&[("sensor_range_m", 1.0)]).unwrap();
        assert_eq!(parsed, DispersionParams { sensor_range_m: 1.0, ..DispersionParams::default() });
    }

    /// Parameters from a config map, through serde's value deserializer (no JSON crate is a
    /// dependency of `coord`): missing keys take their defaults, a misspelt key is refused.
    fn params_from(entries: &[(&'static str, f64)]) -> Result<DispersionParams, serde::de::value::Error> {
        use serde::de::IntoDeserializer;
        let map: std::collections::BTreeMap<&str, f64> = entries.iter().copied().collect();
        DispersionParams::deserialize(map.into_deserializer())
    }
}
