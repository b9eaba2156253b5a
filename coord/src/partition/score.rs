//! How good a partition is: the balance of its parts' areas (thesis 6.7, eq. 6.1; the
//! measures of 6.8.2, tables 6.1-6.8), how many ground-truth rooms it splits between robots, and
//! how well a segmentation into regions matches the ground-truth rooms (the recall and precision
//! of ipa_room_segmentation's evaluation, and an F1 of one-to-one IoU matches).
//!
//! Everything here takes plain numbers and label arrays: areas in m², and row-major labels of one
//! grid (0 for "none", any other value names a part, a segment or a room). Reading the
//! ground-truth images is the `world` crate's (`world::terrain::load_room_labels`); this module
//! is IO-free and deterministic (overlaps are counted in `BTreeMap`s).
//!
//! # Balance (thesis 6.8.2)
//!
//! The thesis compares partitions by the standard deviation of their areas (table 6.7; it is the
//! sample standard deviation, with n - 1: table 6.1's 1086.32 for the Hospital's four parts
//! 3729, 5977, 4339 and 3625 m² is reproduced in the tests), by the largest and the smallest part
//! (tables 6.5, 6.6) and by their difference (table 6.8). The genetic algorithm's fitness is the
//! balancing factor of eq. 6.1: n times the largest part's share of the total, 1 for a perfect
//! split. [`BalanceStats`] gives all of them and the coefficient of variation (SD / mean), which
//! compares maps of different sizes.
//!
//! # Rooms cut
//!
//! A partition that hands half a room to one robot and half to another makes both work in one
//! room; [`rooms_cut`] counts such rooms. A room counts as cut only when a second part holds at
//! least [`CUT_SHARE`] (5%) of it, because a critical line drawn a pixel or two off the
//! ground truth's doorway line leaves a sliver of the room in the neighbouring part, and that is
//! not a split room.
//!
//! # Segmentation scores
//!
//! Recall and precision follow ipa_room_segmentation's evaluator (ipa320/ipa_coverage_planning,
//! `ipa_room_segmentation/common/src/evaluation_segmentation.cpp`,
//! `EvaluationSegmentation::computePrecisionRecall`; Bormann et al., "Room Segmentation:
//! Survey, Implementation, and Analysis", ICRA 2016). In our words: count, for every segment and
//! every room, the pixels they share. A room's recall is the share of it held by the one segment
//! that overlaps it most; a segment's precision is the share of it lying in the one room it
//! overlaps most. The evaluator reports both the average over rooms (resp. segments) and the
//! pooled ratio (sum of those largest overlaps over the sum of the sizes); it calls the first
//! "micro" and the second "macro", the reverse of the usual naming, so here they are
//! [`SegmentationScores::recall`] / [`SegmentationScores::precision`] (averages) and
//! [`SegmentationScores::recall_area`] / [`SegmentationScores::precision_area`] (pooled).
//! Oversegmentation (a room cut into several segments) lowers recall; undersegmentation (a
//! segment spanning several rooms) lowers precision. Like the evaluator, segments and rooms of
//! [`SPECK_CELLS`] (100) cells or fewer are left out as specks.
//!
//! One difference, on purpose: only cells labelled in both arrays count. The evaluator counts a
//! segment's cells on the ground truth's doorway lines and walls in its size, so a segmentation
//! that covers the whole free floor loses precision for the doorway lines it cannot help
//! covering, and one computed on a coarser floor loses recall for the cells along walls it
//! leaves out. Restricted to the cells both label, the scores measure where the boundaries are,
//! not how the two drawings differ at the edges.
//!
//! The F1 score is the usual one of instance matching: a segment and a room match when their
//! IoU (shared cells over the union) is at least 1/2; matches are one to one (above 1/2 a segment
//! can match only one room and the other way round; at exactly 1/2 ties are possible, and the
//! largest one-to-one set is taken), and F1 = 2 * matched / (segments + rooms).

use std::collections::BTreeMap;

use pathfinding::kuhn_munkres::kuhn_munkres;
use pathfinding::matrix::Matrix;

use super::PartitionError;

/// The share of a room (of its cells in any part) a second part must hold for the room to count
/// as cut by [`rooms_cut`]: 5%.
pub const CUT_SHARE: f64 = 0.05;

/// Segments and rooms of at most this many (jointly labelled) cells are specks and left out of
/// [`segmentation_scores`], as ipa_room_segmentation's evaluator leaves out regions of at most
/// 100 pixels.
pub const SPECK_CELLS: usize = 100;

/// The balance of a partition's part areas (thesis 6.8.2, eq. 6.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BalanceStats {
    /// Number of parts.
    pub parts: usize,
    /// Sum of the areas.
    pub total: f64,
    /// Mean area.
    pub mean: f64,
    /// Sample standard deviation (divided by n - 1), as in the thesis's tables; 0 for one part.
    pub sd: f64,
    /// Coefficient of variation, `sd / mean`.
    pub cv: f64,
    /// The largest area (the thesis's MAX_AREA).
    pub max: f64,
    /// The smallest area (MIN_AREA).
    pub min: f64,
    /// `max - min` (table 6.8).
    pub range: f64,
    /// Eq. 6.1: `n * max / total`; 1 is perfectly balanced, the thesis accepts up to 1.05.
    pub balancing_factor: f64,
}

impl BalanceStats {
    /// The balance of parts with these areas (m², or any one unit). Fails with
    /// [`PartitionError::ZeroRobots`] for no parts and [`PartitionError::InvalidParameter`] for
    /// a negative or non-finite area or a zero total.
    pub fn of(areas_m2: &[f64]) -> Result<BalanceStats, PartitionError> {
        if areas_m2.is_empty() {
            return Err(PartitionError::ZeroRobots);
        }
        if let Some(bad) = areas_m2.iter().find(|a| !(a.is_finite() && **a >= 0.0)) {
            return Err(PartitionError::InvalidParameter {
                name: "areas_m2",
                reason: format!("area {bad} is not a finite non-negative number"),
            });
        }
        let n = areas_m2.len() as f64;
        let total: f64 = areas_m2.iter().sum();
        if total <= 0.0 {
            return Err(PartitionError::InvalidParameter { name: "areas_m2", reason: "the parts have no area".to_owned() });
        }
        let mean = total / n;
        let sd = if areas_m2.len() > 1 { (areas_m2.iter().map(|a| (a - mean) * (a - mean)).sum::<f64>() / (n - 1.0)).sqrt() } else { 0.0 };
        let max = areas_m2.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let min = areas_m2.iter().copied().fold(f64::INFINITY, f64::min);
        Ok(BalanceStats {
            parts: areas_m2.len(),
            total,
            mean,
            sd,
            cv: sd / mean,
            max,
            min,
            range: max - min,
            balancing_factor: n * max / total,
        })
    }
}

/// Checks that two label arrays describe the same grid.
fn same_length(first: &[u32], first_name: &str, rooms: &[u32]) -> Result<(), PartitionError> {
    if first.len() == rooms.len() {
        return Ok(());
    }
    Err(PartitionError::InvalidParameter {
        name: "rooms",
        reason: format!("{} room labels for {} {first_name} labels: both must label the same grid", rooms.len(), first.len()),
    })
}

/// Counts the cells of every (a, b) label pair with both labels non-zero. Runs of equal pairs
/// are counted before touching the map, since labels come in long runs along a row.
fn pair_counts(a: &[u32], b: &[u32]) -> BTreeMap<(u32, u32), usize> {
    let mut counts = BTreeMap::new();
    let mut run: Option<((u32, u32), usize)> = None;
    for pair in a.iter().copied().zip(b.iter().copied()).filter(|&(x, y)| x != 0 && y != 0) {
        match &mut run {
            Some((current, n)) if *current == pair => *n += 1,
            _ => {
                if let Some((key, n)) = run.take() {
                    *counts.entry(key).or_insert(0) += n;
                }
                run = Some((pair, 1));
            }
        }
    }
    if let Some((key, n)) = run {
        *counts.entry(key).or_insert(0) += n;
    }
    counts
}

/// The number of ground-truth rooms a partition splits between parts. `parts` and `rooms` label
/// the same grid row-major (0: no part, no room). Only cells in both a room and a part count: a
/// room is cut when, of its cells that lie in some part, a part other than the one holding most
/// of them holds at least [`CUT_SHARE`] (compared exactly, `20 * cells >= room cells`). Slivers
/// do not add up: three parts each holding 2% of a room beside the main one do not cut it.
pub fn rooms_cut(parts: &[u32], rooms: &[u32]) -> Result<usize, PartitionError> {
    same_length(parts, "part", rooms)?;
    // (room, part) -> cells; per room, the largest and second-largest part counts and the total.
    let mut per_room: BTreeMap<u32, (usize, usize, usize)> = BTreeMap::new();
    for ((room, _part), cells) in pair_counts(rooms, parts) {
        let (first, second, total) = per_room.entry(room).or_insert((0, 0, 0));
        *total += cells;
        if cells > *first {
            *second = *first;
            *first = cells;
        } else if cells > *second {
            *second = cells;
        }
    }
    // 1 / CUT_SHARE = 20, in integers so that exactly 5% counts.
    Ok(per_room.values().filter(|(_, second, total)| *second > 0 && 20 * second >= *total).count())
}

/// How well a segmentation matches the ground-truth rooms (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SegmentationScores {
    /// Average over rooms of the share of the room held by its most-overlapping segment (the
    /// evaluator's `recall_micro`). Lowered by oversegmentation.
    pub recall: f64,
    /// Average over segments of the share of the segment lying in its most-overlapping room
    /// (`precision_micro`). Lowered by undersegmentation.
    pub precision: f64,
    /// Pooled recall: the sum over rooms of the largest overlap over the sum of room sizes
    /// (`recall_macro`), so large rooms weigh more.
    pub recall_area: f64,
    /// Pooled precision (`precision_macro`).
    pub precision_area: f64,
    /// `2 * matched / (segments + rooms)`.
    pub f1_iou: f64,
    /// One-to-one segment-room pairs with IoU at least 1/2.
    pub matched: usize,
    /// Segments scored (more than [`SPECK_CELLS`] jointly labelled cells).
    pub segments: usize,
    /// Rooms scored.
    pub rooms: usize,
}

/// [`segmentation_scores_with`] leaving out specks of at most [`SPECK_CELLS`] cells, as the
/// evaluator does at its pixel scale.
pub fn segmentation_scores(segments: &[u32], rooms: &[u32]) -> Result<SegmentationScores, PartitionError> {
    segmentation_scores_with(segments, rooms, SPECK_CELLS)
}

/// Scores `segments` against ground-truth `rooms`, both row-major labels of one grid (0: none),
/// counting only the cells both label, and leaving out segments and rooms of at most
/// `speck_cells` such cells (a segment left out still counts in its rooms' sizes, and a room
/// left out in its segments' sizes, as in the evaluator). Fails if the arrays differ in length
/// or no room is left to score; with rooms but no segment, every score is 0.
pub fn segmentation_scores_with(segments: &[u32], rooms: &[u32], speck_cells: usize) -> Result<SegmentationScores, PartitionError> {
    same_length(segments, "segment", rooms)?;
    let overlaps = pair_counts(segments, rooms);
    let mut segment_size: BTreeMap<u32, usize> = BTreeMap::new();
    let mut room_size: BTreeMap<u32, usize> = BTreeMap::new();
    for (&(segment, room), &cells) in &overlaps {
        *segment_size.entry(segment).or_insert(0) += cells;
        *room_size.entry(room).or_insert(0) += cells;
    }
    // Dense indices of the kept segments and rooms, in label order.
    let kept = |sizes: &BTreeMap<u32, usize>| -> BTreeMap<u32, usize> {
        sizes.iter().filter(|(_, n)| **n > speck_cells).enumerate().map(|(i, (&label, _))| (label, i)).collect()
    };
    let (segment_index, room_index) = (kept(&segment_size), kept(&room_size));
    if room_index.is_empty() {
        return Err(PartitionError::InvalidParameter {
            name: "rooms",
            reason: format!("no room has more than {speck_cells} cells that the segmentation labels too"),
        });
    }
    let (n_seg, n_room) = (segment_index.len(), room_index.len());
    let mut best_for_segment = vec![0usize; n_seg];
    let mut best_for_room = vec![0usize; n_room];
    // Pairs with IoU >= 1/2: shared >= (a + b - shared) / 2, i.e. 3 * shared >= a + b.
    let mut good_pairs = Vec::new();
    for (&(segment, room), &cells) in &overlaps {
        let (Some(&s), Some(&r)) = (segment_index.get(&segment), room_index.get(&room)) else { continue };
        best_for_segment[s] = best_for_segment[s].max(cells);
        best_for_room[r] = best_for_room[r].max(cells);
        if 3 * cells >= segment_size[&segment] + room_size[&room] {
            good_pairs.push((s, r));
        }
    }
    let sizes_of =
        |index: &BTreeMap<u32, usize>, sizes: &BTreeMap<u32, usize>| -> Vec<usize> { index.keys().map(|label| sizes[label]).collect() };
    let (seg_sizes, room_sizes) = (sizes_of(&segment_index, &segment_size), sizes_of(&room_index, &room_size));
    let average = |best: &[usize], sizes: &[usize]| -> f64 {
        if best.is_empty() {
            return 0.0;
        }
        best.iter().zip(sizes).map(|(&b, &n)| b as f64 / n as f64).sum::<f64>() / best.len() as f64
    };
    let pooled = |best: &[usize], sizes: &[usize]| -> f64 {
        let total: usize = sizes.iter().sum();
        if total == 0 {
            return 0.0;
        }
        best.iter().sum::<usize>() as f64 / total as f64
    };
    let matched = max_matching(n_seg, n_room, &good_pairs);
    Ok(SegmentationScores {
        recall: average(&best_for_room, &room_sizes),
        precision: average(&best_for_segment, &seg_sizes),
        recall_area: pooled(&best_for_room, &room_sizes),
        precision_area: pooled(&best_for_segment, &seg_sizes),
        f1_iou: 2.0 * matched as f64 / (n_seg + n_room) as f64,
        matched,
        segments: n_seg,
        rooms: n_room,
    })
}

/// The size of a largest one-to-one matching between `left` and `right` items over `pairs`
/// (left, right), by the Hungarian method on 0/1 weights (pathfinding's `kuhn_munkres`, which
/// needs no more rows than columns, so the smaller side is the rows).
fn max_matching(left: usize, right: usize, pairs: &[(usize, usize)]) -> usize {
    if pairs.is_empty() {
        return 0;
    }
    let (rows, columns, transposed) = if left <= right { (left, right, false) } else { (right, left, true) };
    let mut weights = vec![0i64; rows * columns];
    for &(l, r) in pairs {
        let (row, col) = if transposed { (r, l) } else { (l, r) };
        weights[row * columns + col] = 1;
    }
    // `weights` has exactly rows * columns entries and pairs is non-empty, so there is at least
    // one row and one column: from_vec cannot fail.
    let Ok(matrix) = Matrix::from_vec(rows, columns, weights) else { return 0 };
    let (total, _) = kuhn_munkres(&matrix);
    usize::try_from(total).unwrap_or(0)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// Labels from rows of characters: `.` is 0, a digit or letter its value in base 36.
    fn labels(rows: &[&str]) -> Vec<u32> {
        rows.iter().flat_map(|r| r.chars().map(|c| c.to_digit(36).unwrap_or(0))).collect()
    }

    fn close(a: f64, b: f64, tolerance: f64) -> bool {
        (a - b).abs() <= tolerance
    }

    #[test]
    fn balance_reproduces_the_thesis_tables() {
        // Table 6.1, the proposed approach on the Hospital map: SD 1086.32 for R = 4 and
        // 817.15 for R = 5.
        let r4 = BalanceStats::of(&[3729.0, 5977.0, 4339.0, 3625.0]).unwrap();
        assert!(close(r4.sd, 1086.32, 0.005), "{}", r4.sd);
        assert_eq!((r4.max, r4.min, r4.range), (5977.0, 3625.0, 2352.0));
        assert_eq!(r4.total, 17670.0);
        assert!(close(r4.balancing_factor, 4.0 * 5977.0 / 17670.0, 1e-12));
        assert!(close(r4.cv, r4.sd / 4417.5, 1e-12));
        let r5 = BalanceStats::of(&[4174.0, 2801.0, 3586.0, 4482.0, 2627.0]).unwrap();
        assert!(close(r5.sd, 817.15, 0.005), "{}", r5.sd);
    }

    #[test]
    fn balance_of_equal_and_single_parts() {
        let even = BalanceStats::of(&[2.5, 2.5, 2.5]).unwrap();
        assert_eq!((even.sd, even.cv, even.range, even.balancing_factor), (0.0, 0.0, 0.0, 1.0));
        let one = BalanceStats::of(&[7.0]).unwrap();
        assert_eq!((one.parts, one.sd, one.balancing_factor, one.mean), (1, 0.0, 1.0, 7.0));
        // One part holding everything among four: the factor is n.
        assert_eq!(BalanceStats::of(&[0.0, 0.0, 9.0, 0.0]).unwrap().balancing_factor, 4.0);
    }

    #[test]
    fn balance_refuses_bad_areas() {
        assert_eq!(BalanceStats::of(&[]), Err(PartitionError::ZeroRobots));
        for bad in [[1.0, -1.0], [1.0, f64::NAN], [f64::INFINITY, 1.0], [0.0, 0.0]] {
            assert!(matches!(BalanceStats::of(&bad), Err(PartitionError::InvalidParameter { name: "areas_m2", .. })), "{bad:?}");
        }
    }

    #[test]
    fn split_rooms_are_cut_and_slivers_are_not() {
        // Two rooms of 40 cells (4 x 10 each, side by side).
        let rooms = labels(&["1111111111.2222222222", "1111111111.2222222222", "1111111111.2222222222", "1111111111.2222222222"]);
        // Each room in one part: nothing cut.
        let whole = labels(&["aaaaaaaaaa.bbbbbbbbbb", "aaaaaaaaaa.bbbbbbbbbb", "aaaaaaaaaa.bbbbbbbbbb", "aaaaaaaaaa.bbbbbbbbbb"]);
        assert_eq!(rooms_cut(&whole, &rooms).unwrap(), 0);
        // Room 1 split in half between two parts: cut.
        let halves = labels(&["aaaaaccccc.bbbbbbbbbb", "aaaaaccccc.bbbbbbbbbb", "aaaaaccccc.bbbbbbbbbb", "aaaaaccccc.bbbbbbbbbb"]);
        assert_eq!(rooms_cut(&halves, &rooms).unwrap(), 1);
        // A one-cell sliver of room 2 in part a (1/40 = 2.5%): not cut.
        let sliver = labels(&["aaaaaaaaaa.abbbbbbbbb", "aaaaaaaaaa.bbbbbbbbbb", "aaaaaaaaaa.bbbbbbbbbb", "aaaaaaaaaa.bbbbbbbbbb"]);
        assert_eq!(rooms_cut(&sliver, &rooms).unwrap(), 0);
        // Two cells of 40 is exactly 5%: cut.
        let five = labels(&["aaaaaaaaaa.aabbbbbbbb", "aaaaaaaaaa.bbbbbbbbbb", "aaaaaaaaaa.bbbbbbbbbb", "aaaaaaaaaa.bbbbbbbbbb"]);
        assert_eq!(rooms_cut(&five, &rooms).unwrap(), 1);
        // Cells outside every part do not count: room 2 half unassigned, the rest one part.
        let unassigned = labels(&["aaaaaaaaaa.bbbbb.....", "aaaaaaaaaa.bbbbb.....", "aaaaaaaaaa.bbbbb.....", "aaaaaaaaaa.bbbbb....."]);
        assert_eq!(rooms_cut(&unassigned, &rooms).unwrap(), 0);
        assert!(matches!(rooms_cut(&whole[1..], &rooms), Err(PartitionError::InvalidParameter { name: "rooms", .. })));
    }

    /// A 20 x 20 grid of four 10 x 10 rooms (1, 2 on top; 3, 4 below).
    fn four_rooms() -> Vec<u32> {
        (0..400)
            .map(|i| {
                let (row, col) = (i / 20, i % 20);
                1 + u32::from(col >= 10) + 2 * u32::from(row >= 10)
            })
            .collect()
    }

    #[test]
    fn perfect_segmentation_scores_one() {
        let rooms = four_rooms();
        // Segment labels are arbitrary: a permutation of the room labels scores the same.
        let segments: Vec<u32> = rooms.iter().map(|r| 10 * (5 - r)).collect();
        let s = segmentation_scores_with(&segments, &rooms, 0).unwrap();
        assert_eq!((s.recall, s.precision, s.recall_area, s.precision_area, s.f1_iou), (1.0, 1.0, 1.0, 1.0, 1.0));
        assert_eq!((s.matched, s.segments, s.rooms), (4, 4, 4));
    }

    #[test]
    fn oversegmentation_lowers_recall_and_undersegmentation_precision() {
        let rooms = four_rooms();
        // Room 1 cut into a left 10x6 and a right 10x4 segment; the others whole.
        let over: Vec<u32> = (0..400).map(|i| if rooms[i] == 1 && i % 20 >= 6 { 9 } else { rooms[i] }).collect();
        let s = segmentation_scores_with(&over, &rooms, 0).unwrap();
        assert_eq!(s.precision, 1.0);
        assert!(close(s.recall, (0.6 + 3.0) / 4.0, 1e-12), "{}", s.recall);
        assert!(close(s.recall_area, (60.0 + 300.0) / 400.0, 1e-12));
        // The 60-cell part matches room 1 (IoU 0.6), the 40-cell one nothing (0.4).
        assert_eq!((s.matched, s.segments, s.rooms), (4, 5, 4));
        assert!(close(s.f1_iou, 8.0 / 9.0, 1e-12));

        // Rooms 1 and 2 in one segment: each room is whole in it, the segment half in each.
        let under: Vec<u32> = rooms.iter().map(|&r| if r == 2 { 1 } else { r }).collect();
        let s = segmentation_scores_with(&under, &rooms, 0).unwrap();
        assert_eq!(s.recall, 1.0);
        assert!(close(s.precision, (0.5 + 1.0 + 1.0) / 3.0, 1e-12), "{}", s.precision);
        assert!(close(s.precision_area, (100.0 + 200.0) / 400.0, 1e-12));
        // IoU of the merged segment with either room is exactly 1/2: it matches one of them.
        assert_eq!((s.matched, s.segments, s.rooms), (3, 3, 4));
        assert!(close(s.f1_iou, 6.0 / 7.0, 1e-12));
    }

    #[test]
    fn only_cells_labelled_in_both_count_and_specks_are_left_out() {
        let rooms = four_rooms();
        // The segmentation leaves a whole column of every room unlabelled and labels cells the
        // ground truth does not have: neither changes a perfect score.
        let mut segments = rooms.clone();
        for row in 0..20 {
            segments[row * 20] = 0;
        }
        let mut rooms_with_holes = rooms.clone();
        rooms_with_holes[21] = 0;
        let s = segmentation_scores_with(&segments, &rooms_with_holes, 0).unwrap();
        assert_eq!((s.recall, s.precision, s.f1_iou), (1.0, 1.0, 1.0));

        // Default specks: with 100 cells per room every room is a speck and there is nothing to
        // score; on a 40 x 40 grid of four 20 x 20 rooms a 100-cell segment inside room 1 is a
        // speck, so room 1's recall is 300 / 400 and precision stays 1.
        assert!(matches!(segmentation_scores(&rooms, &rooms), Err(PartitionError::InvalidParameter { name: "rooms", .. })));
        let big_rooms: Vec<u32> = (0..1600).map(|i| 1 + u32::from(i % 40 >= 20) + 2 * u32::from(i / 40 >= 20)).collect();
        let speckled: Vec<u32> = (0..1600).map(|i| if i / 40 < 10 && i % 40 < 10 { 7 } else { big_rooms[i] }).collect();
        let s = segmentation_scores(&speckled, &big_rooms).unwrap();
        assert_eq!((s.segments, s.rooms, s.precision), (4, 4, 1.0));
        assert!(close(s.recall, (0.75 + 3.0) / 4.0, 1e-12), "{}", s.recall);
        assert_eq!(s.matched, 4);
    }

    #[test]
    fn segmentation_scores_refuse_mismatched_grids_and_score_no_segments_zero() {
        let rooms = four_rooms();
        assert!(matches!(segmentation_scores_with(&rooms[..399], &rooms, 0), Err(PartitionError::InvalidParameter { name: "rooms", .. })));
        // No segment at all: no cell is labelled in both, so there is no room to score.
        assert!(segmentation_scores_with(&[0; 400], &rooms, 0).is_err());
        // Segments that are all specks (forty of 10 cells): the rooms are scored, every score 0.
        let tiny: Vec<u32> = (0..400).map(|i| 1 + (i / 20 / 2 * 4 + i % 20 / 5) as u32).collect();
        let s = segmentation_scores_with(&tiny, &rooms, 50).unwrap();
        assert_eq!((s.segments, s.rooms, s.matched), (0, 4, 0));
        assert_eq!((s.recall, s.precision, s.recall_area, s.precision_area, s.f1_iou), (0.0, 0.0, 0.0, 0.0, 0.0));
    }

    #[test]
    fn matching_is_one_to_one_and_maximal() {
        // Segment 0 can match room 0 or 1, segment 1 only room 0: the largest matching is 2.
        assert_eq!(max_matching(2, 2, &[(0, 0), (0, 1), (1, 0)]), 2);
        // Three segments all matching one room: one match.
        assert_eq!(max_matching(3, 1, &[(0, 0), (1, 0), (2, 0)]), 1);
        assert_eq!(max_matching(3, 4, &[]), 0);
    }
}
