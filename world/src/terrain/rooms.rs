//! Ground-truth rooms of a floor plan, for scoring a partition or a segmentation against them
//! (thesis 6.8.2 compares partitions of the Hospital, Office and Banquet Hall plans; the scores
//! are in `coord::partition::score`).
//!
//! The image convention is the one of ipa_room_segmentation's evaluator (Bormann et al., "Room
//! Segmentation: Survey, Implementation, and Analysis", ICRA 2016; the reading is in
//! `ipa_room_segmentation/common/src/evaluation_segmentation.cpp` of ipa320/ipa_coverage_planning,
//! `computePrecisionRecall` and `groundTruthVectorCalculation`): a grey copy of the floor plan in
//! which a dark line is drawn across every doorway, so that each room is a closed region of
//! bright pixels. The evaluator keeps the pixels brighter than 250, fills each 8-connected region
//! of them with its own id in row-major scan order, and then drops the regions of 100 pixels or
//! fewer (specks between lines, not rooms). [`load_room_labels`] reads an image the same way.
//!
//! Two deliberate details: a pixel's value is the mean of its channels, alpha included, decoded
//! by the same code as the occupancy images of `ros.rs` (the evaluator reads the file as 8-bit
//! grey, which for the grey images it is used with is the same value); and image row 0, the top,
//! is label row 0, as in the terrain, so labels and terrain cells line up index for index at one
//! cell per pixel. This module does no scoring and knows nothing of partitions.

use std::path::Path;

use super::ros::read_image;
use super::TerrainError;

/// A pixel belongs to a room when its value (the mean of its channels) is above this, as the
/// evaluator's `cv::threshold(gt_map, bw_map, 250, 255, THRESH_BINARY)` keeps it.
pub const ROOM_PIXEL_ABOVE: f64 = 250.0;

/// A region is a room only if it has more than this many pixels; smaller ones are labelled 0, as
/// the evaluator removes "mini rooms" of at most 100 pixels.
pub const ROOM_MIN_PIXELS_ABOVE: usize = 100;

/// The ground-truth rooms of an image: one label per pixel, row-major, row 0 the image's top row.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RoomLabels {
    /// Image rows.
    pub height: usize,
    /// Image columns.
    pub width: usize,
    /// `labels[row * width + col]`: the room (1..=`rooms`) the pixel belongs to, 0 for walls,
    /// doorway lines, outside and specks too small to be rooms.
    pub labels: Vec<u32>,
    /// The number of rooms.
    pub rooms: usize,
}

impl RoomLabels {
    /// The pixel count of every room: entry `i` is room `i + 1`'s.
    pub fn room_sizes(&self) -> Vec<usize> {
        let mut sizes = vec![0; self.rooms];
        for &label in &self.labels {
            if label > 0 {
                // Labels are 1..=rooms by construction.
                if let Some(size) = sizes.get_mut(label as usize - 1) {
                    *size += 1;
                }
            }
        }
        sizes
    }
}

/// Reads a ground-truth room image (`*_gt_segmentation.png`; PNG, PGM or PPM, 8-bit grey, grey
/// and alpha, RGB or RGBA) and labels its rooms as ipa_room_segmentation's evaluator does:
/// 8-connected regions of pixels above [`ROOM_PIXEL_ABOVE`] with more than
/// [`ROOM_MIN_PIXELS_ABOVE`] pixels, numbered 1, 2, .. in row-major order of their first pixel,
/// and 0 everywhere else.
///
/// A missing file is [`TerrainError::ImageNotFound`], an unreadable or undecodable one
/// [`TerrainError::ImageUnreadable`]; both name `path`.
pub fn load_room_labels(path: &Path) -> Result<RoomLabels, TerrainError> {
    let (width, height, values) = read_image(path)?;
    let bright: Vec<bool> = values.iter().map(|&v| v > ROOM_PIXEL_ABOVE).collect();
    Ok(label_rooms(height, width, &bright))
}

/// Labels the 8-connected regions of `bright` (row-major, `height` x `width`) with more than
/// [`ROOM_MIN_PIXELS_ABOVE`] pixels, in row-major order of their first pixel.
fn label_rooms(height: usize, width: usize, bright: &[bool]) -> RoomLabels {
    let mut labels = vec![0u32; bright.len()];
    let mut seen = vec![false; bright.len()];
    let mut rooms = 0u32;
    let mut stack = Vec::new();
    let mut members = Vec::new();
    for start in 0..bright.len() {
        if seen[start] || !bright[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        members.clear();
        while let Some(i) = stack.pop() {
            members.push(i);
            let (row, col) = (i / width, i % width);
            for r in row.saturating_sub(1)..=(row + 1).min(height - 1) {
                for c in col.saturating_sub(1)..=(col + 1).min(width - 1) {
                    let j = r * width + c;
                    if bright[j] && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        if members.len() > ROOM_MIN_PIXELS_ABOVE {
            rooms += 1;
            for &i in &members {
                labels[i] = rooms;
            }
        }
    }
    RoomLabels { height, width, labels, rooms: rooms as usize }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// A `height` x `width` mask with the half-open rectangles (row0, col0, row1, col1) bright.
    fn painted(height: usize, width: usize, rects: &[(usize, usize, usize, usize)]) -> Vec<bool> {
        let mut bright = vec![false; height * width];
        for &(r0, c0, r1, c1) in rects {
            for r in r0..r1 {
                bright[r * width + c0..r * width + c1].fill(true);
            }
        }
        bright
    }

    #[test]
    fn regions_are_eight_connected_and_small_ones_dropped() {
        let (h, w) = (30, 40);
        let bright = painted(
            h,
            w,
            &[
                (0, 0, 11, 11),   // 121 pixels,
                (11, 11, 22, 22), // 121 more, touching the first only at a corner: one region;
                (0, 25, 10, 35),  // exactly 100 pixels: dropped;
                (20, 28, 30, 39), // 110 pixels: a room.
            ],
        );
        let labels = label_rooms(h, w, &bright);
        assert_eq!(labels.rooms, 2);
        assert_eq!(labels.room_sizes(), vec![242, 110]);
        assert_eq!(labels.labels[0], 1);
        assert_eq!(labels.labels[21 * w + 21], 1);
        assert_eq!(labels.labels[25], 0);
        assert_eq!(labels.labels[20 * w + 28], 2);
        assert_eq!(labels.labels[11], 0, "a dark pixel is in no room");
    }

    #[test]
    fn numbering_follows_the_first_pixel_in_row_major_order() {
        // The right room starts one row higher than the left one, so it is room 1; a speck of
        // four pixels comes first of all and is no room.
        let (h, w) = (20, 40);
        let bright = painted(h, w, &[(0, 0, 2, 2), (4, 0, 16, 12), (3, 22, 15, 34)]);
        let labels = label_rooms(h, w, &bright);
        assert_eq!(labels.rooms, 2);
        assert_eq!(labels.labels[0], 0);
        assert_eq!(labels.labels[3 * w + 22], 1);
        assert_eq!(labels.labels[4 * w], 2);
        assert_eq!(labels.room_sizes(), vec![144, 144]);
        assert_eq!((labels.height, labels.width, labels.labels.len()), (h, w, h * w));
    }
}
