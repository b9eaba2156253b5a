//! Steps 2-4 of the pipeline (thesis 6.6), which on their own are the KH baseline (Hungerford
//! 2014, 2016; thesis 6.3): the robots cut the plane into Voronoi cells around their positions,
//! find by wall following which part of its cell each can reach, and auction the parts they
//! cannot reach to their neighbours, the least loaded bidder winning.
//!
//! - Step 2 ([`voronoi_cells`]): the robots do not know the map, so a robot's cell is its
//!   region of dominance in the plane, the free cells nearer to it than to any other robot by
//!   Euclidean distance (ties to the lower rank), whatever walls lie between.
//! - Step 3 ([`discover_cell`], [`boundary_walk`]): a robot may not leave its cell (the others'
//!   cells are obstacles to it) and follows walls and its cell's bounds (Bug-2: along an m-line
//!   until blocked, then wall following). What it can reach is the 4-connected component of its
//!   cell's free cells that holds it, its territory; every other component of its cell is an
//!   inaccessible portion. The territory is computed here by flood fill, which gives exactly
//!   the set the walk would discover; the walk itself ([`boundary_walk`], a left-hand wall
//!   follower on the 4-grid) is run to measure the distance the robots travel, KH's cost.
//! - Step 4 ([`bid`], [`auction_winner`], [`kh`]): the portions are auctioned one at a time.
//!   Every robot whose territory touches the portion (4-adjacency: it can reach the portion
//!   without leaving its territory and the portion) bids the area it already holds; the lowest
//!   bid wins, ties to the lower rank; the winner's territory grows by the portion and the
//!   winner walks its new bounds again.
//!
//! The order of the auctions, which the thesis leaves open, is rounds: in each round the
//! auctioneers take turns in rank order, each auctioning its pending portions largest first
//! (ties: the portion with the lower first cell index). A portion nobody touches yet stays with
//! its auctioneer for the next round; territories grow, so on a connected floor every round
//! sells at least one portion and the rounds end (see [`kh`] for the rule when they cannot).
//!
//! Robots that fail ([`Death`]) leave `n - 1` parts: one dead before step 2 is no generator at
//! all; one dead once its cell is known owns nothing, and every component of its cell becomes
//! an orphaned portion, auctioned by the lowest surviving rank like any other.
//!
//! Robots are named by rank, their index in the `robots` slice; labels in the outputs are
//! `rank + 1`, 0 for blocked cells. Areas are counted in cells (times
//! [`Floor::cell_area_m2`] for square metres).

use serde::{Deserialize, Serialize};

use super::{nearest_generator, CellIndex, Floor, PartitionError};

/// Step 2: every free cell labelled `1..=n` with the Euclidean-nearest of `generators` (by
/// cell centre, ties to the lower index, [`nearest_generator`]); blocked cells get 0, as do all
/// cells when there are no generators.
pub fn voronoi_cells(floor: &Floor, generators: &[CellIndex]) -> Vec<u32> {
    let points: Vec<(f64, f64)> = generators
        .iter()
        .map(|&g| {
            let (row, col) = floor.row_col(g);
            (row as f64, col as f64)
        })
        .collect();
    (0..floor.len())
        .map(|cell| {
            if !floor.is_free(cell) {
                return 0;
            }
            let (row, col) = floor.row_col(cell);
            nearest_generator(row, col, &points).map_or(0, |i| i as u32 + 1)
        })
        .collect()
}

/// What one robot learns of its cell in step 3.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CellDiscovery {
    /// The free cells of its cell it can reach: the 4-connected component holding the robot,
    /// in index order.
    pub territory: Vec<CellIndex>,
    /// The other components of its cell, each in index order, listed by first cell.
    pub portions: Vec<Vec<CellIndex>>,
}

/// Step 3 for the robot standing at `robot_cell` whose cell is labelled `label` in `cells`:
/// its territory and its inaccessible portions, by flood fill of the cell's free cells. If the
/// robot does not stand in its cell the territory is empty and every component is a portion.
pub fn discover_cell(floor: &Floor, cells: &[u32], label: u32, robot_cell: CellIndex) -> CellDiscovery {
    let (components, sizes) = floor.components_of(|i| cells.get(i) == Some(&label));
    let own = components.get(robot_cell).copied().unwrap_or(0);
    let mut territory = Vec::new();
    let mut portions: Vec<Vec<CellIndex>> = vec![Vec::new(); sizes.len()];
    for (cell, &component) in components.iter().enumerate() {
        if component == 0 {
            continue;
        }
        if component == own {
            territory.push(cell);
        } else {
            portions[component as usize - 1].push(cell);
        }
    }
    // Components are numbered in order of their first cell, so the portions are already listed
    // by first cell; dropping the territory's slot leaves only the empty vector to remove.
    portions.retain(|p| !p.is_empty());
    CellDiscovery { territory, portions }
}

/// A heading on the 4-grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Heading {
    North,
    East,
    South,
    West,
}

impl Heading {
    fn left(self) -> Heading {
        match self {
            Heading::North => Heading::West,
            Heading::West => Heading::South,
            Heading::South => Heading::East,
            Heading::East => Heading::North,
        }
    }

    fn right(self) -> Heading {
        match self {
            Heading::North => Heading::East,
            Heading::East => Heading::South,
            Heading::South => Heading::West,
            Heading::West => Heading::North,
        }
    }

    fn bit(self) -> u8 {
        match self {
            Heading::North => 1,
            Heading::East => 2,
            Heading::South => 4,
            Heading::West => 8,
        }
    }

    const ALL: [Heading; 4] = [Heading::North, Heading::West, Heading::East, Heading::South];
}

/// The in-grid neighbour of `cell` towards `heading`.
fn neighbour(floor: &Floor, cell: CellIndex, heading: Heading) -> Option<CellIndex> {
    let (row, col) = floor.row_col(cell);
    match heading {
        Heading::North => (row > 0).then(|| cell - floor.width()),
        Heading::South => (row + 1 < floor.height()).then(|| cell + floor.width()),
        Heading::West => (col > 0).then(|| cell - 1),
        Heading::East => (col + 1 < floor.width()).then(|| cell + 1),
    }
}

/// One robot's walk along the bounds of its territory (step 3, and step 4 after each won
/// auction): the cells it passes through, in order, from `start` (4-adjacent in turn, so the
/// walk's length in metres is `(cells - 1) · cell_m`). The territory is the free cells where
/// `territory_mask` holds; everything else (walls, the grid's edge, other robots' cells) is an
/// obstacle. Empty if `start` is not in the territory.
///
/// Bug-2 in the small: the robot heads north (its m-line) until the cell ahead is an obstacle,
/// turns right so the obstacle is on its left, and follows it with the left-hand rule (turn
/// left if it can, else go straight, else turn right) until it is back in the cell and heading
/// where the wall following began. On the 4-grid the left-hand rule follows the cracks between
/// the territory and the obstacles one by one and can be run backwards, so it always comes back
/// to where it began, having passed every crack of that contour. A territory with holes in it
/// (a pillar) has one contour per hole: the robot then goes by a shortest path in its territory
/// to the first crack no walk has passed (in cell order) and follows that contour too, until
/// every boundary cell of the part of the territory it can reach has been visited.
pub fn boundary_walk(floor: &Floor, territory_mask: &[bool], start: CellIndex) -> Vec<CellIndex> {
    let inside = |cell: Option<CellIndex>| cell.is_some_and(|c| floor.is_free(c) && territory_mask.get(c) == Some(&true));
    if !inside(Some(start)) {
        return Vec::new();
    }
    let mut path = vec![start];
    let mut cell = start;
    while inside(neighbour(floor, cell, Heading::North)) {
        cell -= floor.width();
        path.push(cell);
    }
    // The cracks walked so far, one bit per side of each cell.
    let mut passed = vec![0u8; floor.len()];
    follow_contour(floor, &inside, cell, Heading::East, &mut passed, &mut path);
    let reach = floor.distances_from(&[start], |c| inside(Some(c)));
    loop {
        let unpassed = (0..floor.len()).filter(|&c| reach[c] != u32::MAX).find_map(|c| {
            Heading::ALL.into_iter().find(|&side| passed[c] & side.bit() == 0 && !inside(neighbour(floor, c, side))).map(|side| (c, side))
        });
        let Some((target, side)) = unpassed else { break };
        // The walk ends each contour where it began, in the territory, so a path exists.
        let here = path.last().copied().unwrap_or(start);
        let to_target = floor.distances_from(&[target], |c| inside(Some(c)));
        let mut at = here;
        while at != target {
            let Some(next) = floor.neighbours4(at).find(|&n| to_target[n] != u32::MAX && to_target[n] + 1 == to_target[at]) else {
                break;
            };
            at = next;
            path.push(at);
        }
        // Facing with the unpassed crack on the left: the heading to the right of its side.
        follow_contour(floor, &inside, target, side.right(), &mut passed, &mut path);
    }
    path
}

/// The left-hand rule from `cell` heading `heading` (the obstacle on the left) back to that same
/// cell and heading, appending every cell entered to `path` and marking every crack passed.
fn follow_contour(
    floor: &Floor,
    inside: &impl Fn(Option<CellIndex>) -> bool,
    start: CellIndex,
    start_heading: Heading,
    passed: &mut [u8],
    path: &mut Vec<CellIndex>,
) {
    let (mut cell, mut heading) = (start, start_heading);
    // Each state is one crack (the left side of the cell) and the rule is a permutation of the
    // cracks, so the start recurs within as many steps as there are cracks; the bound only
    // guards against a broken invariant.
    for _ in 0..=4 * floor.len() {
        passed[cell] |= heading.left().bit();
        let ahead = neighbour(floor, cell, heading);
        match ahead {
            Some(next) if inside(ahead) => {
                let round_the_corner = neighbour(floor, next, heading.left());
                path.push(next);
                match round_the_corner {
                    Some(corner) if inside(round_the_corner) => {
                        path.push(corner);
                        cell = corner;
                        heading = heading.left();
                    }
                    _ => cell = next,
                }
            }
            _ => heading = heading.right(),
        }
        if (cell, heading) == (start, start_heading) {
            return;
        }
    }
}

/// Step 4, one robot's bid for `portion`: the area it already holds, `allocated_cells`, if its
/// territory (the cells where `owns` holds) touches the portion (some portion cell 4-adjacent
/// to an owned cell); `None` (no bid) otherwise.
pub fn bid(floor: &Floor, portion: &[CellIndex], owns: impl Fn(CellIndex) -> bool, allocated_cells: usize) -> Option<usize> {
    portion.iter().any(|&cell| floor.neighbours4(cell).any(&owns)).then_some(allocated_cells)
}

/// Step 4, the auctioneer's decision among `(rank, bid)` pairs: the lowest bid, ties to the
/// lower rank; `None` without bids.
pub fn auction_winner(bids: &[(usize, usize)]) -> Option<usize> {
    bids.iter().min_by_key(|&&(rank, amount)| (amount, rank)).map(|&(rank, _)| rank)
}

/// When a robot fails (thesis 6.6 assumes none do; this is the rule the fleet runtime needs).
/// Each moment is one the robots themselves can be stopped at (the live host's milestone trap,
/// [`crate::host::Driver::trap_at`]), so a kill means the same on both hosts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub enum DeathStage {
    /// `dispersion`: before the robots move (live: before the mission starts). The robot is no
    /// Voronoi generator, and the others' cells cover the floor between them.
    BeforeVoronoi,
    /// `walls`: the moment it learns its Voronoi cell, before its wall following. Its cell was
    /// computed with it as a generator; it owns nothing, bids for nothing, walks nothing, and its
    /// cell is nobody's until the sweep (see [`kh`]).
    AfterCellKnown,
    /// `auction`: the moment it is first called for a bid by another robot, before it answers
    /// (a bidder dying in the middle of an auction). What it held then (its territory and what
    /// it had won) becomes nobody's, as do the portions it had not sold; what it had sold stays
    /// with the buyers. A robot nobody ever calls (no other robot auctions anything) does not
    /// die.
    InAuction,
}

/// A robot that fails, and when.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Death {
    /// Its rank.
    pub robot: usize,
    /// When it fails.
    pub stage: DeathStage,
}

/// Step 2 for a fleet some of whose robots are no generators (dead before step 2): every free
/// cell labelled `rank + 1` of the Euclidean-nearest of the `Some` entries of `generators`
/// (indexed by rank; ties to the lower rank), blocked cells 0.
pub fn voronoi_by_rank(floor: &Floor, generators: &[Option<CellIndex>]) -> Vec<u32> {
    let ranks: Vec<usize> = (0..generators.len()).filter(|&r| generators[r].is_some()).collect();
    let cells: Vec<CellIndex> = generators.iter().flatten().copied().collect();
    voronoi_cells(floor, &cells).into_iter().map(|g| if g == 0 { 0 } else { ranks[g as usize - 1] as u32 + 1 }).collect()
}

/// The sweep of a dead robot's land (the death rule of [`kh`]): the free cells in `unowned`
/// that no pending portion holds, as 4-connected pieces listed by first cell, each ascending.
/// `floor` only gives adjacency: a robot passes its plane (every cell free), the simulated
/// pipeline the floor, and both give the same pieces of the same cells.
pub fn orphan_pieces(floor: &Floor, unowned: &[bool], pending: &[&[CellIndex]]) -> Vec<Vec<CellIndex>> {
    let mut orphan = unowned.to_vec();
    for portion in pending {
        for &cell in *portion {
            if let Some(slot) = orphan.get_mut(cell) {
                *slot = false;
            }
        }
    }
    let (components, sizes) = floor.components_of(|c| orphan.get(c) == Some(&true));
    let mut pieces: Vec<Vec<CellIndex>> = vec![Vec::new(); sizes.len()];
    for (cell, &component) in components.iter().enumerate() {
        if component > 0 {
            pieces[component as usize - 1].push(cell);
        }
    }
    pieces.retain(|p| !p.is_empty());
    pieces
}

/// One auction of step 4.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Auction {
    /// The round it was held in, from 1.
    pub round: usize,
    /// The rank that auctioned the portion.
    pub auctioneer: usize,
    /// The portion's cells, in index order.
    pub portion_cells: Vec<CellIndex>,
    /// The bids, `(rank, cells already held)`, in rank order; empty only for a portion handed
    /// back by the no-progress rule of [`kh`].
    pub bids: Vec<(usize, usize)>,
    /// The rank that got the portion.
    pub winner: usize,
}

/// The outcome of the KH algorithm.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct KhOutcome {
    /// Step 2: each cell's Voronoi cell, `rank + 1` of its generator (0 blocked).
    pub voronoi: Vec<u32>,
    /// Step 4: each cell's owner, `rank + 1` (0 blocked). A robot that died owns no cell.
    pub territory: Vec<u32>,
    /// The auctions in the order they were held.
    pub auctions: Vec<Auction>,
    /// Moves each robot made following walls and bounds (steps 3 and 4), by rank: one cell side
    /// per move. 0 for a robot that died.
    pub walked_cells: Vec<usize>,
    /// The robots that died, ascending (a robot killed at [`DeathStage::InAuction`] whom nobody
    /// called is not among them).
    pub dead: Vec<usize>,
}

impl KhOutcome {
    /// Each rank's area in cells (0 for a robot that died).
    pub fn areas(&self) -> Vec<usize> {
        let mut areas = vec![0; self.walked_cells.len()];
        for &label in &self.territory {
            if label > 0 {
                areas[label as usize - 1] += 1;
            }
        }
        areas
    }
}

/// The KH algorithm (steps 2-4) for robots standing at `robots` (rank order; distinct free
/// cells, typically [`super::dispersion::Dispersion::cells`]), of which `deaths` fail.
///
/// The floor's free space should be one 4-connected component (the caller partitions
/// [`Floor::largest_component`]); then every territory ends 4-connected, and together they
/// cover the free space. Should a round sell nothing (only possible on a disconnected floor,
/// where a portion lies in a component no surviving territory reaches), every pending portion
/// goes to its auctioneer without bids and the auctions end, so the algorithm always
/// terminates.
///
/// The death rule ([`DeathStage`]): the survivors go on without the dead robot (it is called for
/// no bid once dead and its turns are skipped). When the auctions would end (a round sold
/// nothing or left nothing pending) and some robot has died since the last sweep, the lowest
/// surviving rank sweeps instead: every free cell that no survivor holds or has pending (the
/// dead robots' land) becomes a portion of its own, one per 4-connected piece, and the rounds go
/// on, so the dead robot's land is auctioned among the survivors who can reach it. A robot dead
/// before step 2 has no land and needs no sweep.
///
/// Errors: no robots, or none surviving; a robot on a blocked cell, off the floor or on
/// another's cell; a death naming no robot.
pub fn kh(floor: &Floor, robots: &[CellIndex], deaths: &[Death]) -> Result<KhOutcome, PartitionError> {
    let n = robots.len();
    if n == 0 {
        return Err(PartitionError::ZeroRobots);
    }
    let mut occupied = vec![false; floor.len()];
    for &cell in robots {
        if !floor.is_free(cell) || occupied[cell] {
            return Err(PartitionError::InvalidParameter {
                name: "robots",
                reason: format!("cell {cell} is not a free cell or holds two robots"),
            });
        }
        occupied[cell] = true;
    }
    let mut stage: Vec<Option<DeathStage>> = vec![None; n];
    for death in deaths {
        let Some(slot) = stage.get_mut(death.robot) else {
            return Err(PartitionError::InvalidParameter { name: "deaths", reason: format!("there is no robot {}", death.robot) });
        };
        // A robot that dies twice is dead from the earlier of the two.
        *slot = Some(slot.map_or(death.stage, |s| s.min(death.stage)));
    }
    if stage.iter().all(Option::is_some) {
        return Err(PartitionError::ZeroRobots);
    }
    let is_generator = |r: usize| stage[r] != Some(DeathStage::BeforeVoronoi);
    let mut dead: Vec<bool> = stage.iter().map(|s| matches!(s, Some(DeathStage::BeforeVoronoi | DeathStage::AfterCellKnown))).collect();
    // Dead robots whose land has been swept (one dead before step 2 has none).
    let mut swept: Vec<bool> = (0..n).map(|r| !is_generator(r)).collect();

    // Step 2.
    let generator_cells: Vec<Option<CellIndex>> = (0..n).map(|r| is_generator(r).then_some(robots[r])).collect();
    let voronoi = voronoi_by_rank(floor, &generator_cells);

    // Step 3.
    let mut territory = vec![0u32; floor.len()];
    let mut area = vec![0usize; n];
    // Pending portions: (auctioneer, cells).
    let mut pending: Vec<(usize, Vec<CellIndex>)> = Vec::new();
    for rank in (0..n).filter(|&r| is_generator(r) && !dead[r]) {
        let label = rank as u32 + 1;
        let discovery = discover_cell(floor, &voronoi, label, robots[rank]);
        for &cell in &discovery.territory {
            territory[cell] = label;
        }
        area[rank] = discovery.territory.len();
        pending.extend(discovery.portions.into_iter().map(|p| (rank, p)));
    }
    let mut walked_cells = vec![0usize; n];
    let mut standing: Vec<CellIndex> = robots.to_vec();
    let walk = |rank: usize, territory: &[u32], walked_cells: &mut [usize], standing: &mut [CellIndex]| {
        let mask: Vec<bool> = territory.iter().map(|&l| l == rank as u32 + 1).collect();
        let path = boundary_walk(floor, &mask, standing[rank]);
        walked_cells[rank] += path.len().saturating_sub(1);
        if let Some(&end) = path.last() {
            standing[rank] = end;
        }
    };
    for rank in (0..n).filter(|&r| !dead[r]) {
        walk(rank, &territory, &mut walked_cells, &mut standing);
    }

    // Step 4.
    let mut auctions = Vec::new();
    let mut round = 0;
    loop {
        if pending.is_empty() && !sweep(floor, &dead, &mut swept, &territory, &mut pending) {
            break;
        }
        round += 1;
        pending.sort_by(|a, b| a.0.cmp(&b.0).then(b.1.len().cmp(&a.1.len())).then(a.1.first().cmp(&b.1.first())));
        let mut unsold = Vec::new();
        let mut sold_any = false;
        for (auctioneer, portion) in std::mem::take(&mut pending) {
            if dead[auctioneer] {
                // It died earlier in this round: its portions are nobody's until the sweep.
                continue;
            }
            // A robot to be killed in an auction dies when first called, before it bids.
            let victims: Vec<usize> = (0..n).filter(|&r| r != auctioneer && !dead[r] && stage[r] == Some(DeathStage::InAuction)).collect();
            for victim in victims {
                dead[victim] = true;
                walked_cells[victim] = 0;
                area[victim] = 0;
                for label in territory.iter_mut().filter(|l| **l == victim as u32 + 1) {
                    *label = 0;
                }
            }
            let bids: Vec<(usize, usize)> = (0..n)
                .filter(|&r| !dead[r])
                .filter_map(|r| bid(floor, &portion, |c| territory[c] == r as u32 + 1, area[r]).map(|b| (r, b)))
                .collect();
            let Some(winner) = auction_winner(&bids) else {
                unsold.push((auctioneer, portion));
                continue;
            };
            sold_any = true;
            for &cell in &portion {
                territory[cell] = winner as u32 + 1;
            }
            area[winner] += portion.len();
            walk(winner, &territory, &mut walked_cells, &mut standing);
            auctions.push(Auction { round, auctioneer, portion_cells: portion, bids, winner });
        }
        unsold.retain(|(auctioneer, _)| !dead[*auctioneer]);
        let over = !sold_any || unsold.is_empty();
        pending = unsold;
        if over && !sweep(floor, &dead, &mut swept, &territory, &mut pending) {
            if !sold_any {
                for (auctioneer, portion) in std::mem::take(&mut pending) {
                    for &cell in &portion {
                        territory[cell] = auctioneer as u32 + 1;
                    }
                    area[auctioneer] += portion.len();
                    auctions.push(Auction { round, auctioneer, portion_cells: portion, bids: Vec::new(), winner: auctioneer });
                }
            }
            break;
        }
    }
    let dead = (0..n).filter(|&r| dead[r]).collect();
    Ok(KhOutcome { voronoi, territory, auctions, walked_cells, dead })
}

/// The sweep of [`kh`]'s death rule, if some robot died since the last one: the free cells no
/// survivor holds or has pending go to the lowest survivor as portions, and it returns true.
fn sweep(floor: &Floor, dead: &[bool], swept: &mut [bool], territory: &[u32], pending: &mut Vec<(usize, Vec<CellIndex>)>) -> bool {
    if (0..dead.len()).all(|r| !dead[r] || swept[r]) {
        return false;
    }
    for r in 0..dead.len() {
        swept[r] |= dead[r];
    }
    let Some(sweeper) = (0..dead.len()).find(|&r| !dead[r]) else { return false };
    let unowned: Vec<bool> = (0..floor.len()).map(|c| floor.is_free(c) && territory[c] == 0).collect();
    let held: Vec<&[CellIndex]> = pending.iter().map(|(_, p)| p.as_slice()).collect();
    let pieces = orphan_pieces(floor, &unowned, &held);
    pending.extend(pieces.into_iter().map(|p| (sweeper, p)));
    true
}

#[cfg(test)]
mod tests;
