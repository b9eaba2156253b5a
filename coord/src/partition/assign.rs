//! Which robot takes which part (thesis 6.6, step 11): an optimal assignment by the Hungarian
//! method (Kuhn 1955).
//!
//! The cost of giving part `p` to robot `r` is the geodesic distance, in 4-connected steps over
//! free cells, from the robot's cell to the nearest cell of the part: the travel before the robot
//! can start working. The assignment minimises the sum of these costs. The thesis names the
//! Hungarian method but not the cost; the travel distance is the natural reading for robots that
//! then sweep their parts, and it keeps robots from crossing each other's parts on the way.
//!
//! A robot that cannot reach a part at all (another free component) costs more than any
//! assignment of reachable pairs, so the optimum first minimises how many robots are stranded.
//! Among optimal assignments the lexicographically smallest (part 1's robot as low an index as
//! possible, then part 2's, ...) is returned, so ties never depend on the solver's internals.
//!
//! The Hungarian method itself is `pathfinding`'s `kuhn_munkres_min`; only the costs and the tie
//! rule are this module's.

use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;

use super::{CellIndex, Floor, PartitionError};

/// For every part (`distances[p]` for label `p + 1`) and every robot, the geodesic distance in
/// cells from the robot to the part's nearest cell, `None` if unreachable. Labels are as in
/// [`assign_parts`].
pub fn part_distances(floor: &Floor, part_of_cell: &[u32], robots: &[CellIndex]) -> Result<Vec<Vec<Option<u32>>>, PartitionError> {
    let n = robots.len();
    if n == 0 {
        return Err(PartitionError::ZeroRobots);
    }
    if part_of_cell.len() != floor.len() {
        return Err(PartitionError::SizeMismatch { height: floor.height(), width: floor.width(), cells: part_of_cell.len() });
    }
    let mut part_size = vec![0usize; n];
    for (cell, &label) in part_of_cell.iter().enumerate() {
        if label == 0 {
            continue;
        }
        if label as usize > n {
            return Err(PartitionError::InvalidParameter {
                name: "part_of_cell",
                reason: format!("cell {cell} has part {label} but there are {n} robots"),
            });
        }
        if !floor.is_free(cell) {
            return Err(PartitionError::InvalidParameter { name: "part_of_cell", reason: format!("blocked cell {cell} has part {label}") });
        }
        part_size[label as usize - 1] += 1;
    }
    if let Some(p) = part_size.iter().position(|s| *s == 0) {
        return Err(PartitionError::InvalidParameter { name: "part_of_cell", reason: format!("part {} has no cell", p + 1) });
    }
    if let Some((r, cell)) = robots.iter().enumerate().find(|(_, c)| !floor.is_free(**c)) {
        return Err(PartitionError::InvalidParameter { name: "robots", reason: format!("robot {r} is on cell {cell}, which is not free") });
    }
    let mut distances = vec![vec![None; n]; n];
    for (r, &start) in robots.iter().enumerate() {
        let from_robot = floor.distances_from(&[start], |_| true);
        for (cell, &label) in part_of_cell.iter().enumerate() {
            let d = from_robot[cell];
            if label != 0 && d != u32::MAX {
                let entry = &mut distances[label as usize - 1][r];
                if entry.is_none_or(|e| d < e) {
                    *entry = Some(d);
                }
            }
        }
    }
    Ok(distances)
}

/// Step 11: the robot (index into `robots`) for each part, `result[p]` for part label `p + 1`.
///
/// `part_of_cell` labels every cell of `floor` with its part, 1 to `robots.len()`, or 0 for cells
/// in no part; `robots` are the robots' cells. The sum of travel distances is minimal, ties as
/// the module doc says.
///
/// Errors: no robot ([`PartitionError::ZeroRobots`]); a label array of the wrong size
/// ([`PartitionError::SizeMismatch`]); a label above the number of robots, a labelled blocked
/// cell, a part with no cell or a robot on a blocked or off-floor cell
/// ([`PartitionError::InvalidParameter`]).
pub fn assign_parts(floor: &Floor, part_of_cell: &[u32], robots: &[CellIndex]) -> Result<Vec<usize>, PartitionError> {
    let distances = part_distances(floor, part_of_cell, robots)?;
    let n = robots.len();
    // Every reachable distance is below the number of cells, so n of them sum to less than this.
    let stranded = floor.len() as i64 * n as i64 + 1;
    let cost: Vec<Vec<i64>> = distances.iter().map(|row| row.iter().map(|d| d.map_or(stranded, i64::from)).collect()).collect();
    Ok(lexicographic_optimum(&cost))
}

/// The minimum of the Hungarian method over the given rows and columns of `cost`.
fn optimal_total(cost: &[Vec<i64>], rows: &[usize], columns: &[usize]) -> i64 {
    if rows.is_empty() {
        return 0;
    }
    let matrix = Matrix::from_fn(rows.len(), columns.len(), |(i, j)| cost[rows[i]][columns[j]]);
    kuhn_munkres_min(&matrix).0
}

/// The lexicographically smallest column-per-row vector among the minimum-cost assignments of a
/// square matrix: row by row, the lowest free column that still completes to an optimum. Costs
/// are integers, so "still optimal" is an exact comparison. O(n^5) in the worst case, nothing for
/// the few robots of a team.
fn lexicographic_optimum(cost: &[Vec<i64>]) -> Vec<usize> {
    let n = cost.len();
    let mut free: Vec<usize> = (0..n).collect();
    let mut remaining = optimal_total(cost, &(0..n).collect::<Vec<_>>(), &free);
    let mut chosen = Vec::with_capacity(n);
    for row in 0..n {
        let later: Vec<usize> = (row + 1..n).collect();
        // Some free column completes to the optimum of what is left (that optimum's own column
        // for this row does), so the search always succeeds; the fallback only avoids a panic.
        let pick = (0..free.len())
            .find(|&i| {
                let others: Vec<usize> = free.iter().enumerate().filter(|(k, _)| *k != i).map(|(_, c)| *c).collect();
                cost[row][free[i]] + optimal_total(cost, &later, &others) == remaining
            })
            .unwrap_or(0);
        let column = free.remove(pick);
        remaining -= cost[row][column];
        chosen.push(column);
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One row of free cells.
    fn corridor(len: usize) -> Floor {
        Floor::from_ascii(&[&".".repeat(len)], 1.0).unwrap()
    }

    fn labels(len: usize, parts: &[(usize, u32)]) -> Vec<u32> {
        let mut l = vec![0; len];
        for &(cell, label) in parts {
            l[cell] = label;
        }
        l
    }

    #[test]
    fn beats_greedy_nearest_first() {
        let floor = corridor(21);
        // Part 1 at cell 10, part 2 at cell 6; robot 0 at 9, robot 1 at 12.
        let part_of_cell = labels(21, &[(10, 1), (6, 2)]);
        let robots = [9, 12];
        let d = part_distances(&floor, &part_of_cell, &robots).unwrap();
        assert_eq!(d, vec![vec![Some(1), Some(2)], vec![Some(3), Some(6)]]);
        // Greedy takes the nearest pair first (robot 0 to part 1, cost 1) and then must send
        // robot 1 to part 2 (cost 6): 7 in all. The optimum swaps them: 2 + 3 = 5.
        assert_eq!(assign_parts(&floor, &part_of_cell, &robots).unwrap(), vec![1, 0]);
    }

    #[test]
    fn ties_go_to_the_lowest_robot_for_the_lowest_part() {
        let floor = corridor(8);
        let part_of_cell = labels(8, &[(0, 1), (1, 2)]);
        // Both assignments cost 10 (5 + 5 or 4 + 6), whichever robot is listed first.
        assert_eq!(assign_parts(&floor, &part_of_cell, &[5, 6]).unwrap(), vec![0, 1]);
        assert_eq!(assign_parts(&floor, &part_of_cell, &[6, 5]).unwrap(), vec![0, 1]);
        // Robots on one cell: all assignments tie.
        let part_of_cell = labels(8, &[(0, 1), (7, 2), (3, 3)]);
        assert_eq!(assign_parts(&floor, &part_of_cell, &[4, 4, 4]).unwrap(), vec![0, 1, 2]);
    }

    #[test]
    fn the_nearest_cell_of_a_part_counts_and_walls_are_walked_around() {
        let floor = Floor::from_ascii(&["....", ".##.", "...."], 1.0).unwrap();
        // Part 1 is the top row, part 2 the rest; a robot at the bottom-left corner reaches part
        // 1 in two steps up the left column.
        let mut part_of_cell = vec![2; 12];
        part_of_cell[..4].fill(1);
        part_of_cell[5] = 0;
        part_of_cell[6] = 0;
        let d = part_distances(&floor, &part_of_cell, &[8, 3]).unwrap();
        assert_eq!(d, vec![vec![Some(2), Some(0)], vec![Some(0), Some(1)]]);
        assert_eq!(assign_parts(&floor, &part_of_cell, &[8, 3]).unwrap(), vec![1, 0]);
    }

    #[test]
    fn unreachable_parts_go_to_robots_that_can_reach_them() {
        // Two rooms with no way between them; part 1 on the left, part 2 on the right.
        let floor = Floor::from_ascii(&["..#..", "..#.."], 1.0).unwrap();
        let part_of_cell = vec![1, 1, 0, 2, 2, 1, 1, 0, 2, 2];
        let d = part_distances(&floor, &part_of_cell, &[4, 0]).unwrap();
        assert_eq!(d, vec![vec![None, Some(0)], vec![Some(0), None]]);
        assert_eq!(assign_parts(&floor, &part_of_cell, &[4, 0]).unwrap(), vec![1, 0]);
        // Both robots on part 1: one is stranded whatever happens, both assignments cost the
        // same, and the tie rule gives part 1 to robot 0.
        assert_eq!(assign_parts(&floor, &part_of_cell, &[0, 1]).unwrap(), vec![0, 1]);
        assert_eq!(assign_parts(&floor, &part_of_cell, &[1, 0]).unwrap(), vec![0, 1]);
    }

    #[test]
    fn bad_requests_are_named_errors() {
        let floor = Floor::from_ascii(&["..#.."], 1.0).unwrap();
        assert_eq!(assign_parts(&floor, &[1, 1, 0, 0, 0], &[]), Err(PartitionError::ZeroRobots));
        assert_eq!(assign_parts(&floor, &[1, 1], &[0]), Err(PartitionError::SizeMismatch { height: 1, width: 5, cells: 2 }));
        let invalid = |r: Result<Vec<usize>, PartitionError>, which: &str| {
            assert!(matches!(r, Err(PartitionError::InvalidParameter { name, .. }) if name == which), "{which}");
        };
        invalid(assign_parts(&floor, &[1, 3, 0, 2, 2], &[0, 1]), "part_of_cell");
        invalid(assign_parts(&floor, &[1, 1, 1, 2, 2], &[0, 1]), "part_of_cell");
        invalid(assign_parts(&floor, &[1, 1, 0, 1, 1], &[0, 1]), "part_of_cell");
        invalid(assign_parts(&floor, &[1, 1, 0, 2, 2], &[0, 2]), "robots");
        invalid(assign_parts(&floor, &[1, 1, 0, 2, 2], &[0, 9]), "robots");
    }
}
