//! Connected components the CMVision way (Bruce, Balch and Veloso 2000): each row is classified
//! and run-length encoded in one pass ([`encode_runs`]), runs of the same class that overlap a
//! run of the row above are merged with union-find ([`connect_runs`]), and each component's
//! area, centroid and bounding box are summed from its runs ([`blobs`]).
//!
//! Why by hand rather than `imageproc::region_labelling::connected_components`: that labels
//! every pixel of a class image, so it needs the class image written first and then a second
//! full pass, and yields labels, not statistics; the run form only ever touches the marker
//! pixels after the classification pass, which is what makes 300 frames per second reachable
//! (benches/decode.rs measures both). Connectivity is 4-neighbour: two runs join when they share
//! a column in adjacent rows.

use crate::colour::{Class, ColourTable};
use crate::frame::FrameRef;

/// A horizontal run of pixels of one class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Run {
    /// The row.
    pub y: u32,
    /// The first column.
    pub x0: u32,
    /// One past the last column.
    pub x1: u32,
    /// The class (never background: background is not encoded).
    pub class: u8,
    /// The union-find parent (an index into the run list); a root is its own parent.
    parent: u32,
}

/// The runs of a frame, with where each row's runs begin.
#[derive(Debug, Clone, Default)]
pub struct Runs {
    /// Every run, row by row, left to right.
    pub runs: Vec<Run>,
    /// `row_start[y]` is the index of row `y`'s first run; one extra entry closes the last row.
    pub row_start: Vec<usize>,
}

/// Classifies every pixel through `table` and run-length encodes the non-background classes,
/// reusing `out`'s buffers.
pub fn encode_runs(table: &ColourTable, frame: FrameRef<'_>, out: &mut Runs) {
    let (width, height) = (frame.header().width as usize, frame.header().height as usize);
    out.runs.clear();
    out.row_start.clear();
    // A fixed-size array lets the compiler drop the bounds check of the masked index.
    let Ok(lut) = <&[u8; 1 << (3 * crate::colour::TABLE_BITS)]>::try_from(table.entries()) else { unreachable_table() };
    for (y, row) in frame.pixels().chunks_exact(width * 3).take(height).enumerate() {
        out.row_start.push(out.runs.len());
        let mut current = 0u8;
        let mut start = 0u32;
        for (x, px) in row.chunks_exact(3).enumerate() {
            let class = lut[ColourTable::index(px[0], px[1], px[2]) & (lut.len() - 1)];
            if class != current {
                if current != 0 {
                    let index = out.runs.len() as u32;
                    out.runs.push(Run { y: y as u32, x0: start, x1: x as u32, class: current, parent: index });
                }
                current = class;
                start = x as u32;
            }
        }
        if current != 0 {
            let index = out.runs.len() as u32;
            out.runs.push(Run { y: y as u32, x0: start, x1: width as u32, class: current, parent: index });
        }
    }
    out.row_start.push(out.runs.len());
}

/// The table is built with `1 << (3 * TABLE_BITS)` entries and never resized.
#[cold]
fn unreachable_table() -> ! {
    unreachable!("a colour table always has 2^(3 * TABLE_BITS) entries")
}

fn find(runs: &mut [Run], mut i: usize) -> usize {
    let mut root = i;
    while runs[root].parent as usize != root {
        root = runs[root].parent as usize;
    }
    // Path compression: point every run on the way at the root.
    while runs[i].parent as usize != root {
        let next = runs[i].parent as usize;
        runs[i].parent = root as u32;
        i = next;
    }
    root
}

/// Merges runs of the same class that overlap in adjacent rows. The root of a component is its
/// first run in raster order (the smaller index always wins a union), so [`blobs`] lists
/// components in the raster order of their top-left run.
pub fn connect_runs(runs: &mut Runs) {
    let rows = runs.row_start.len().saturating_sub(1);
    for y in 1..rows {
        let (above, here) = ((runs.row_start[y - 1], runs.row_start[y]), (runs.row_start[y], runs.row_start[y + 1]));
        // Runs of the previous row must be the row directly above.
        if above.0 == above.1 || here.0 == here.1 || runs.runs[above.0].y + 1 != runs.runs[here.0].y {
            continue;
        }
        let (mut a, mut b) = (above.0, here.0);
        while a < above.1 && b < here.1 {
            let (ra, rb) = (runs.runs[a], runs.runs[b]);
            if ra.class == rb.class && ra.x0 < rb.x1 && rb.x0 < ra.x1 {
                let (pa, pb) = (find(&mut runs.runs, a), find(&mut runs.runs, b));
                if pa != pb {
                    let (keep, join) = if pa < pb { (pa, pb) } else { (pb, pa) };
                    runs.runs[join].parent = keep as u32;
                }
            }
            // Advance whichever run ends first; both when they end together.
            if ra.x1 <= rb.x1 {
                a += 1;
            }
            if rb.x1 <= ra.x1 {
                b += 1;
            }
        }
    }
}

/// A connected component of one class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Its class.
    pub class: Class,
    /// Its area in pixels.
    pub area: u32,
    /// The mean of its pixel centres (pixel `(i, j)`'s centre is `(i + 0.5, j + 0.5)`).
    pub centroid: (f64, f64),
    /// The first column, first row, last column and last row it covers (inclusive).
    pub bbox: [u32; 4],
}

/// The components of connected runs, in the raster order of their first run, with at least
/// `min_area` pixels.
pub fn blobs(runs: &mut Runs, min_area: u32, out: &mut Vec<Blob>) {
    out.clear();
    let n = runs.runs.len();
    // Sums per root; roots are runs, so one slot per run.
    let mut slot = vec![u32::MAX; n];
    let mut sums: Vec<(u64, u64, u64, [u32; 4], u8)> = Vec::new();
    for i in 0..n {
        let root = find(&mut runs.runs, i);
        let run = runs.runs[i];
        if slot[root] == u32::MAX {
            slot[root] = sums.len() as u32;
            sums.push((0, 0, 0, [u32::MAX, u32::MAX, 0, 0], run.class));
        }
        let s = &mut sums[slot[root] as usize];
        let len = u64::from(run.x1 - run.x0);
        s.0 += len;
        // Sum of x over [x0, x1) times two: (x0 + x1 - 1) * len; pixel centres add len / 2 later.
        s.1 += (u64::from(run.x0) + u64::from(run.x1) - 1) * len;
        s.2 += u64::from(run.y) * len;
        s.3 = [s.3[0].min(run.x0), s.3[1].min(run.y), s.3[2].max(run.x1 - 1), s.3[3].max(run.y)];
    }
    out.extend(sums.into_iter().filter(|s| s.0 >= u64::from(min_area)).map(|(area, sx2, sy, bbox, class)| {
        let a = area as f64;
        Blob { class: Class(class), area: area as u32, centroid: (sx2 as f64 / (2.0 * a) + 0.5, sy as f64 / a + 0.5), bbox }
    }));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::colour::ColourModel;
    use crate::frame::{Frame, FrameHeader};
    use crate::marker::MarkerColour;

    /// A frame from a character picture: `.` floor, `c` cyan, `r` red.
    fn picture(rows: &[&str]) -> Frame {
        let (w, h) = (rows[0].len() as u32, rows.len() as u32);
        let mut pixels = Vec::new();
        for row in rows {
            for ch in row.chars() {
                pixels.extend(match ch {
                    'c' => MarkerColour::Cyan.rgb(),
                    'r' => MarkerColour::Red.rgb(),
                    _ => [140, 140, 135],
                });
            }
        }
        Frame::from_pixels(FrameHeader { width: w, height: h, ..FrameHeader::default() }, pixels).unwrap()
    }

    fn components(rows: &[&str]) -> Vec<Blob> {
        let table = ColourTable::build(&ColourModel::default());
        let frame = picture(rows);
        let mut runs = Runs::default();
        encode_runs(&table, frame.as_ref(), &mut runs);
        connect_runs(&mut runs);
        let mut out = Vec::new();
        blobs(&mut runs, 1, &mut out);
        out
    }

    #[test]
    fn components_follow_four_connectivity_and_class() {
        let found = components(&["cc..r", "c..rr", "cc.r.", "...r.", "c.c.."]);
        // A U-shaped cyan blob, one red blob, and two single cyan pixels (diagonal is not joined).
        let summary: Vec<(u8, u32)> = found.iter().map(|b| (b.class.0, b.area)).collect();
        assert_eq!(summary, vec![(1, 5), (2, 5), (1, 1), (1, 1)]);
        let u = found[0];
        assert_eq!(u.bbox, [0, 0, 1, 2]);
        assert!((u.centroid.0 - 0.9).abs() < 1e-12 && (u.centroid.1 - 1.5).abs() < 1e-12, "{:?}", u.centroid);
    }

    #[test]
    fn a_spiral_merges_late_and_counts_once() {
        // Two arms that only meet on the last row.
        let found = components(&["c.c.c", "c.c.c", "c.c.c", "ccccc"]);
        assert_eq!(found.len(), 1);
        assert_eq!(found[0].area, 14);
    }
}
