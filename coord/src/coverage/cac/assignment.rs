//! Optimal assignment of tasks (clusters or regions) to robots by the Hungarian method (thesis
//! 4.7, [Kuhn 1955]), shared by CAC (4.8.1, eqs. 4.10-4.16) and Puig's dispersion (4.3.3).
//!
//! A thin wrapper around `pathfinding`'s Kuhn-Munkres: the cost matrix is made square by zero
//! rows when there are fewer tasks than robots (4.8.1: "appending zero rows to the cost
//! matrix"), a robot that gets a zero row gets nothing; and by zero columns in the opposite case,
//! which the thesis never meets (k <= n) but a caller might. A pair with no path costs
//! [`NO_PATH`], large but finite, so the method still returns a complete assignment and uses
//! such a pair only when nothing else is possible.

use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;

/// The cost of a task a robot cannot reach (eq. 4.10: "infinity if there is no path").
pub const NO_PATH: i64 = 1 << 40;

/// Given `costs[task][robot]` (`None`: no path) for `robots` robots, the task of each robot
/// under an assignment of least total cost, `None` for robots left without one.
pub fn assign(costs: &[Vec<Option<u64>>], robots: usize) -> Vec<Option<usize>> {
    let tasks = costs.len();
    let n = tasks.max(robots);
    if n == 0 || robots == 0 {
        return vec![None; robots];
    }
    let weights = Matrix::from_fn(n, n, |(task, robot)| {
        if task < tasks && robot < robots {
            match costs[task].get(robot).copied().flatten() {
                Some(c) => i64::try_from(c).unwrap_or(NO_PATH).min(NO_PATH),
                None => NO_PATH,
            }
        } else {
            0
        }
    });
    let (_, robot_of_task) = kuhn_munkres_min(&weights);
    let mut task_of_robot = vec![None; robots];
    for (task, robot) in robot_of_task.into_iter().enumerate().take(tasks) {
        if robot < robots {
            task_of_robot[robot] = Some(task);
        }
    }
    task_of_robot
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_thesis_example_of_figure_4_5() {
        // Rows R1..R5, columns f1..f5, as printed; `assign` wants clusters as rows.
        let by_robot = [[25, 15, 12, 18, 2], [13, 4, 1, 10, 9], [1, 14, 18, 24, 19], [10, 6, 5, 12, 10], [14, 12, 9, 13, 2]];
        let costs: Vec<Vec<Option<u64>>> = (0..5).map(|f| (0..5).map(|r| Some(by_robot[r][f])).collect()).collect();
        let assignment = assign(&costs, 5);
        // R1-f5, R2-f3, R3-f1, R4-f2, R5-f4: total 23, the optimum.
        assert_eq!(assignment, vec![Some(4), Some(2), Some(0), Some(1), Some(3)]);
    }

    #[test]
    fn fewer_clusters_than_robots_pads_with_zero_rows() {
        // Two clusters, three robots: robot 1 is far from both and gets nothing.
        let costs = vec![vec![Some(1), Some(50), Some(9)], vec![Some(8), Some(60), Some(2)]];
        assert_eq!(assign(&costs, 3), vec![Some(0), None, Some(1)]);
    }

    #[test]
    fn unreachable_pairs_are_avoided_and_more_clusters_than_robots_leave_some_out() {
        let costs = vec![vec![None, Some(3)], vec![Some(4), None], vec![Some(1), Some(1)]];
        let a = assign(&costs, 2);
        assert_eq!(a.iter().flatten().count(), 2);
        assert_ne!(a[0], a[1]);
        assert!(assign(&[], 3).iter().all(Option::is_none));
        assert!(assign(&costs, 0).is_empty());
    }
}
