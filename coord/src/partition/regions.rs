//! Simple regions (thesis 6.6, steps 7 and 8): the rooms, halls and corridors that the critical
//! lines cut free space into, the splitting of regions too large for one robot, and the
//! boundaries between regions that the topological graph of step 9 is built from.
//!
//! Rules, in the order [`super::segment::segment`] applies them:
//! 1. [`simple_regions`]: the 4-connected components of free space without the critical-line
//!    cells are the regions. Each line cell then joins a region touching it: line cells are
//!    handed out in waves outwards from the regions (breadth first), a cell taking the lowest
//!    label among the already-labelled 4-neighbours of the previous wave, so every region stays
//!    4-connected. Line cells that touch no region at all (a free component entirely covered by
//!    lines) become regions of their own.
//! 2. Still in [`simple_regions`]: a region smaller than the minimum area (slivers between two
//!    nearby lines, the corner a short line cuts off) is merged into the neighbour it shares the
//!    longest boundary with (most 4-adjacent cell pairs; ties to the lower label), smallest
//!    region first (ties to the lower label). A small region with no neighbour stays.
//! 3. [`split_large_regions`] (step 8): while the largest region has more than `W / n` cells
//!    (`W` free cells in all, `n` robots) and more than one cell, it is cut in two by a
//!    two-generator Euclidean Voronoi split. With `Xl, Xm` its lowest and highest column and
//!    `Yl, Ym` its lowest and highest row, the generators are `((2Xl + Xm)/3, (2Yl + Ym)/3)` and
//!    `((Xl + 2Xm)/3, (Yl + 2Ym)/3)`, the points a third and two thirds along its bounding box's
//!    diagonal (the thesis prints them without the brackets). A generator whose nearest cell is
//!    not in the region is moved to the region's cell nearest to it (ties to the lower index).
//!    Cells go to the nearer generator ([`super::nearest_generator`], ties to the first). Should
//!    one side be empty (both generators moved onto one cell), the region is instead cut in half
//!    along the longer side of its box (cells ordered by that coordinate, then index). A half
//!    that is not 4-connected becomes one region per component. Each cut adds at least one
//!    region and there cannot be more regions than cells, so the loop ends; a cap on the number
//!    of cuts guards it all the same.
//! 4. Labels are renumbered 1..=m in row-major order of each region's first cell, so the result
//!    depends only on the floor, the lines and the parameters.
//! 5. [`boundaries`]: one [`Boundary`] per pair of 4-adjacent regions, with its length in
//!    adjacent cell pairs; a door ([`BoundaryKind::CriticalLine`]) when any of its pairs already
//!    separated two simple regions before step 8, a [`BoundaryKind::Split`] otherwise. Before
//!    step 8, two regions only ever touch across a line cell, so that is "runs through a
//!    critical line".

use std::cmp::Reverse;
use std::collections::{BTreeMap, BTreeSet, BinaryHeap};

use super::{nearest_generator, Boundary, BoundaryKind, CellIndex, Floor};

/// A labelling of free space into regions.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Regions {
    /// Per cell, row-major: the region label 1..=m of a free cell, 0 for a blocked cell.
    pub labels: Vec<u32>,
    /// Cells per region, `areas[label - 1]`.
    pub areas: Vec<usize>,
}

impl Regions {
    /// Number of regions.
    pub fn count(&self) -> usize {
        self.areas.len()
    }
}

/// Working form: cells per region slot (an empty slot is a merged-away region) and labels as
/// slot + 1.
struct Work {
    labels: Vec<u32>,
    cells: Vec<Vec<CellIndex>>,
}

impl Work {
    fn from_regions(regions: &Regions) -> Work {
        let mut cells = vec![Vec::new(); regions.count()];
        for (i, &l) in regions.labels.iter().enumerate() {
            if l != 0 {
                cells[l as usize - 1].push(i);
            }
        }
        Work { labels: regions.labels.clone(), cells }
    }

    /// Renumbers 1..=m by first cell in row-major order, dropping empty slots.
    fn into_regions(self) -> Regions {
        let mut renumber = vec![0u32; self.cells.len()];
        let mut areas = Vec::new();
        let mut labels = self.labels;
        for label in labels.iter_mut() {
            if *label == 0 {
                continue;
            }
            let slot = *label as usize - 1;
            if renumber[slot] == 0 {
                areas.push(self.cells[slot].len());
                renumber[slot] = areas.len() as u32;
            }
            *label = renumber[slot];
        }
        Regions { labels, areas }
    }
}

/// Steps 7-8, rules 1, 2 and 4 of the module doc: the simple regions that `lines` (critical-line
/// cells) cut free space into, regions below `min_region_cells` merged away.
pub fn simple_regions(floor: &Floor, lines: &[Vec<CellIndex>], min_region_cells: usize) -> Regions {
    let mut on_line = vec![false; floor.len()];
    for &c in lines.iter().flatten() {
        if floor.is_free(c) {
            on_line[c] = true;
        }
    }
    let (mut labels, sizes) = floor.components_of(|i| !on_line[i]);
    let mut next_label = sizes.len() as u32;

    // Line cells join the region of the previous wave's lowest labelled neighbour.
    let mut pending: Vec<CellIndex> = (0..floor.len()).filter(|&i| on_line[i]).collect();
    loop {
        let wave: Vec<(CellIndex, u32)> =
            pending.iter().filter_map(|&c| floor.neighbours4(c).map(|n| labels[n]).filter(|&l| l != 0).min().map(|l| (c, l))).collect();
        if wave.is_empty() {
            break;
        }
        for &(c, l) in &wave {
            labels[c] = l;
        }
        pending.retain(|&c| labels[c] == 0);
    }
    // Whatever is left is line cells cut off from every region: regions of their own.
    if !pending.is_empty() {
        let (rest, rest_sizes) = floor.components_of(|i| labels[i] == 0);
        for &c in &pending {
            labels[c] = next_label + rest[c];
        }
        next_label += rest_sizes.len() as u32;
    }
    let mut cells = vec![Vec::new(); next_label as usize];
    for (i, &l) in labels.iter().enumerate() {
        if l != 0 {
            cells[l as usize - 1].push(i);
        }
    }
    let mut work = Work { labels, cells };
    merge_small(floor, &mut work, min_region_cells);
    work.into_regions()
}

/// Rule 2: merge regions below `min_cells` into their longest-boundary neighbour.
fn merge_small(floor: &Floor, work: &mut Work, min_cells: usize) {
    let mut small: BTreeSet<(usize, u32)> =
        work.cells.iter().enumerate().filter(|(_, c)| !c.is_empty() && c.len() < min_cells).map(|(s, c)| (c.len(), s as u32 + 1)).collect();
    while let Some((_, label)) = small.pop_first() {
        let mut shared: BTreeMap<u32, usize> = BTreeMap::new();
        for &c in &work.cells[label as usize - 1] {
            for n in floor.neighbours4(c) {
                let l = work.labels[n];
                if l != 0 && l != label {
                    *shared.entry(l).or_default() += 1;
                }
            }
        }
        // Longest shared boundary, then the lowest label (BTreeMap order, strict `>`).
        let Some(target) =
            shared.iter().fold(None::<(u32, usize)>, |best, (&l, &n)| if best.is_none_or(|(_, bn)| n > bn) { Some((l, n)) } else { best })
        else {
            continue;
        };
        let target = target.0;
        let moved = std::mem::take(&mut work.cells[label as usize - 1]);
        for &c in &moved {
            work.labels[c] = target;
        }
        let target_cells = &mut work.cells[target as usize - 1];
        let before = target_cells.len();
        target_cells.extend(moved);
        if small.remove(&(before, target)) && target_cells.len() < min_cells {
            small.insert((target_cells.len(), target));
        }
    }
}

/// Step 8, rule 3 of the module doc: splits regions larger than `W / robots` cells until none
/// is (or it has one cell, or `max_splits` cuts were made). Returns the new regions and the
/// number of cuts. `robots` must be positive (0 is treated as 1).
pub fn split_large_regions(floor: &Floor, regions: &Regions, robots: usize, max_splits: usize) -> (Regions, usize) {
    let robots = robots.max(1);
    let total: usize = regions.areas.iter().sum();
    let too_large = |area: usize| area > 1 && area * robots > total;
    let mut work = Work::from_regions(regions);
    let mut heap: BinaryHeap<(usize, Reverse<u32>)> =
        work.cells.iter().enumerate().map(|(s, c)| (c.len(), Reverse(s as u32 + 1))).collect();
    let mut splits = 0;
    let mut side = vec![u8::MAX; floor.len()];
    while let Some((area, Reverse(label))) = heap.pop() {
        let slot = label as usize - 1;
        if work.cells[slot].len() != area {
            continue; // stale entry
        }
        if !too_large(area) || splits >= max_splits {
            break;
        }
        let cells = std::mem::take(&mut work.cells[slot]);
        halve(floor, &work.labels, label, &cells, &mut side);
        splits += 1;
        // Each 4-connected component of each half is a region; the first keeps the label.
        let mut first = true;
        for &start in &cells {
            if side[start] >= 2 {
                continue; // already taken into a component
            }
            let half = side[start];
            let mut component = vec![start];
            side[start] = 2;
            let mut next = 0;
            while next < component.len() {
                let c = component[next];
                next += 1;
                for n in floor.neighbours4(c) {
                    if side[n] == half {
                        side[n] = 2;
                        component.push(n);
                    }
                }
            }
            component.sort_unstable();
            let new_label = if first {
                first = false;
                label
            } else {
                work.cells.push(Vec::new());
                work.cells.len() as u32
            };
            for &c in &component {
                work.labels[c] = new_label;
            }
            heap.push((component.len(), Reverse(new_label)));
            work.cells[new_label as usize - 1] = component;
        }
        for &c in &cells {
            side[c] = u8::MAX;
        }
    }
    (work.into_regions(), splits)
}

/// Marks each of `cells` (the region `label`, sorted) with side 0 or 1 in `side`.
fn halve(floor: &Floor, labels: &[u32], label: u32, cells: &[CellIndex], side: &mut [u8]) {
    let coords = |c: CellIndex| floor.row_col(c);
    let (mut yl, mut ym, mut xl, mut xm) = (usize::MAX, 0, usize::MAX, 0);
    for &c in cells {
        let (r, col) = coords(c);
        (yl, ym, xl, xm) = (yl.min(r), ym.max(r), xl.min(col), xm.max(col));
    }
    let (yl, ym, xl, xm) = (yl as f64, ym as f64, xl as f64, xm as f64);
    let generators = [((2.0 * yl + ym) / 3.0, (2.0 * xl + xm) / 3.0), ((yl + 2.0 * ym) / 3.0, (xl + 2.0 * xm) / 3.0)].map(|g| {
        // The generator lies inside the bounding box, so its rounded cell is on the grid.
        let cell = floor.index(g.0.round() as usize, g.1.round() as usize);
        if labels[cell] == label {
            return g;
        }
        let mut best = (f64::INFINITY, g);
        for &c in cells {
            let (r, col) = coords(c);
            let d = (r as f64 - g.0).powi(2) + (col as f64 - g.1).powi(2);
            if d < best.0 {
                best = (d, (r as f64, col as f64));
            }
        }
        best.1
    });
    let mut counts = [0usize; 2];
    for &c in cells {
        let (r, col) = coords(c);
        // Two generators: the index is 0 or 1.
        let s = nearest_generator(r, col, &generators).unwrap_or(0);
        side[c] = s as u8;
        counts[s] += 1;
    }
    if counts[0] == 0 || counts[1] == 0 {
        let by_rows = ym - yl >= xm - xl;
        let mut order: Vec<CellIndex> = cells.to_vec();
        order.sort_by_key(|&c| {
            let (r, col) = coords(c);
            (if by_rows { r } else { col }, c)
        });
        let half = order.len().div_ceil(2);
        for (k, &c) in order.iter().enumerate() {
            side[c] = u8::from(k >= half);
        }
    }
}

/// Rule 5 of the module doc: every pair of 4-adjacent regions of `labels`, sorted by labels;
/// `simple_labels` is the labelling before step 8 (the same floor), which tells doors from
/// splits.
pub fn boundaries(floor: &Floor, labels: &[u32], simple_labels: &[u32]) -> Vec<Boundary> {
    let mut pairs: BTreeMap<(u32, u32), (usize, bool)> = BTreeMap::new();
    let width = floor.width();
    for u in 0..floor.len() {
        if labels[u] == 0 {
            continue;
        }
        let east = (u % width + 1 < width).then_some(u + 1);
        let south = (u + width < floor.len()).then_some(u + width);
        for v in [east, south].into_iter().flatten() {
            let (a, b) = (labels[u], labels[v]);
            if b == 0 || a == b {
                continue;
            }
            let entry = pairs.entry((a.min(b), a.max(b))).or_default();
            entry.0 += 1;
            entry.1 |= simple_labels[u] != simple_labels[v];
        }
    }
    pairs
        .into_iter()
        .map(|((a, b), (length, door))| Boundary {
            a,
            b,
            kind: if door { BoundaryKind::CriticalLine } else { BoundaryKind::Split },
            length,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_cells_join_a_neighbouring_region() {
        // A vertical line at column 2 splits a 3x5 room; its cells go to the lower label (left).
        let floor = Floor::from_ascii(&[".....", ".....", "....."], 1.0).unwrap();
        let line = vec![floor.index(0, 2), floor.index(1, 2), floor.index(2, 2)];
        let regions = simple_regions(&floor, &[line], 0);
        assert_eq!(regions.areas, vec![9, 6]);
        assert_eq!(regions.labels[floor.index(1, 2)], 1);
        let b = boundaries(&floor, &regions.labels, &regions.labels);
        assert_eq!(b, vec![Boundary { a: 1, b: 2, kind: BoundaryKind::CriticalLine, length: 3 }]);
    }

    #[test]
    fn slivers_merge_into_the_longest_boundary() {
        // Lines at columns 1 and 6 leave a one-column sliver at column 0.
        let floor = Floor::from_ascii(&["..........", "..........", ".........."], 1.0).unwrap();
        let line = |col| (0..3).map(|r| floor.index(r, col)).collect::<Vec<_>>();
        let regions = simple_regions(&floor, &[line(1), line(6)], 7);
        // The sliver (column 0 and, as the lower label, the line of column 1: 6 cells) merges
        // into the middle region; the east region (9 cells) stays.
        assert_eq!(regions.count(), 2);
        assert_eq!(regions.labels[floor.index(0, 0)], regions.labels[floor.index(0, 3)]);
    }

    #[test]
    fn splitting_respects_the_limit_and_counts_cuts() {
        let floor = Floor::from_ascii(&["........", "........", "........", "........"], 1.0).unwrap();
        let regions = simple_regions(&floor, &[], 0);
        let (split, cuts) = split_large_regions(&floor, &regions, 4, 1000);
        assert!(split.areas.iter().all(|&a| a * 4 <= 32), "{:?}", split.areas);
        assert!(cuts >= 3);
        let b = boundaries(&floor, &split.labels, &regions.labels);
        assert!(b.iter().all(|b| b.kind == BoundaryKind::Split));
        // The cap stops the loop.
        let (capped, cuts) = split_large_regions(&floor, &regions, 4, 1);
        assert_eq!((capped.count(), cuts), (2, 1));
    }
}
