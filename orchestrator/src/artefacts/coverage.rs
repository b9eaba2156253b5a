//! The picture of a coverage run: `coverage.svg` and `coverage.png` (the final map), and
//! `coverage-25`, `-50`, `-75` `.svg`/`.png` (the map at the moment the visited cells first
//! reach that share of the free cells, the moments metrics.json's `largest_region_pct_*` are
//! measured at).
//!
//! The style is that of the thesis's figures 5.5-5.7 (snapshots of FAST's progress on the free
//! world, outdoor and office maps) and 5.24-5.26 (the Firebird V runs): obstacles dark, cells not
//! yet covered white, covered cells shaded, one coloured trail per robot. Here a covered cell is
//! shaded in a light tint of the robot that first visited it, so the regions each robot claimed
//! show; a start is a hollow disc, where a robot stands a filled one, and a robot that was killed
//! or excluded is crossed out where it stopped (figure 5.26's failed robots).
//!
//! [`CoverageCanvas`] is folded from the trace records alone, so a live run and a simulated one
//! are drawn by the same code from the same kind of input. It keeps, per cell, its first visitor
//! and the order of its first visit, and per robot every cell it entered: memory grows with the
//! map and the moves, not with the records. A snapshot is only a count of first visits and of
//! trail cells, cut out of the final state when drawn.

use std::fmt::Write as _;

use anyhow::Context;
use base64::Engine;
use coord::grid::{Cell, GridSize};
use coord::trace::{HostEvent, TraceEvent, TraceRecord};
use image::{Rgb, RgbImage};

/// Coverage levels (in % of the free cells) a snapshot is kept at.
pub const SNAPSHOT_LEVELS: [u64; 3] = [25, 50, 75];

/// Trail colours by rank, cycled: the "category10" palette, as the sweep's plots use.
const COLOURS: [[u8; 3]; 10] = [
    [0x1f, 0x77, 0xb4],
    [0xd6, 0x27, 0x28],
    [0x2c, 0xa0, 0x2c],
    [0xff, 0x7f, 0x0e],
    [0x94, 0x67, 0xbd],
    [0x8c, 0x56, 0x4b],
    [0xe3, 0x77, 0xc2],
    [0x7f, 0x7f, 0x7f],
    [0xbc, 0xbd, 0x22],
    [0x17, 0xbe, 0xcf],
];
const OBSTACLE: [u8; 3] = [0x30, 0x30, 0x30];
const UNVISITED: [u8; 3] = [0xff, 0xff, 0xff];
/// Free cells no robot can reach (another component of the map).
const UNREACHABLE: [u8; 3] = [0xc8, 0xc8, 0xc8];
/// The longest side of the PNG, in pixels (each cell stays at least one pixel).
const PNG_SIDE: usize = 800;

/// The colour of robot `rank`'s trail.
pub fn robot_colour(rank: usize) -> [u8; 3] {
    COLOURS[rank % COLOURS.len()]
}

/// A light tint of `colour` for the cells its robot covered.
fn tint(colour: [u8; 3]) -> [u8; 3] {
    colour.map(|c| (u16::from(c) + 3 * 255).div_ceil(4) as u8)
}

fn hex(colour: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", colour[0], colour[1], colour[2])
}

/// Why a robot stopped before the end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Down {
    Killed,
    Excluded,
}

/// A robot as the records tell it.
#[derive(Debug, Clone)]
struct Robot {
    /// Its start cell, then every cell it entered.
    trail: Vec<Cell>,
    /// How and at which trail length it went down (its body stays where it stopped).
    down: Option<(Down, usize, Option<Cell>)>,
}

/// The state at the moment the visited cells first reached a level.
#[derive(Debug, Clone)]
struct Snapshot {
    level: u64,
    /// First visits (start cells included) made by then.
    visits: u32,
    /// Each robot's trail length then.
    trail_lengths: Vec<usize>,
    /// The highest iteration seen then.
    iteration: u64,
}

/// The run's map, visits and trails, folded from its trace records.
#[derive(Debug, Clone)]
pub struct CoverageCanvas {
    size: GridSize,
    /// Per cell: blocked, free and reachable, or free and unreachable.
    ground: Vec<[u8; 3]>,
    free_cells: u64,
    /// Per cell: the rank that first visited it (`u16::MAX` if none) and the visit's number.
    first: Vec<(u16, u32)>,
    visits: u32,
    robots: Vec<Robot>,
    iteration: u64,
    snapshots: Vec<Snapshot>,
}

impl CoverageCanvas {
    /// The picture before the first move: the robots on `starts`, which count as visited.
    /// `reachable` marks the free cells reachable from the starts (`free_cells` of them).
    pub fn new(size: GridSize, free: &[bool], reachable: &[bool], starts: &[Cell]) -> CoverageCanvas {
        let ground = (0..size.cell_count())
            .map(|i| match (free.get(i).copied().unwrap_or(false), reachable.get(i).copied().unwrap_or(false)) {
                (false, _) => OBSTACLE,
                (true, true) => UNVISITED,
                (true, false) => UNREACHABLE,
            })
            .collect();
        let mut canvas = CoverageCanvas {
            size,
            ground,
            free_cells: reachable.iter().filter(|r| **r).count() as u64,
            first: vec![(u16::MAX, u32::MAX); size.cell_count()],
            visits: 0,
            robots: starts.iter().map(|cell| Robot { trail: vec![*cell], down: None }).collect(),
            iteration: 0,
            snapshots: Vec::new(),
        };
        for (rank, cell) in starts.iter().enumerate() {
            canvas.visit(*cell, rank as u16);
        }
        canvas
    }

    fn visit(&mut self, cell: Cell, rank: u16) {
        if !self.size.contains(cell) {
            return;
        }
        let slot = &mut self.first[self.size.index(cell)];
        if slot.0 != u16::MAX {
            return;
        }
        *slot = (rank, self.visits);
        self.visits += 1;
        while let Some(level) = SNAPSHOT_LEVELS.get(self.snapshots.len()) {
            if u64::from(self.visits) * 100 < level * self.free_cells.max(1) {
                break;
            }
            self.snapshots.push(Snapshot {
                level: *level,
                visits: self.visits,
                trail_lengths: self.robots.iter().map(|r| r.trail.len()).collect(),
                iteration: self.iteration,
            });
        }
    }

    /// Folds one record in; records of robots outside the team or cells off the map are ignored.
    pub fn observe(&mut self, record: &TraceRecord) {
        let Some(rank) = record.rank.map(|r| usize::from(r.0)) else { return };
        if rank >= self.robots.len() {
            return;
        }
        match &record.event {
            TraceEvent::Host(HostEvent::Moved { to, round, .. }) => {
                self.iteration = self.iteration.max(*round);
                self.robots[rank].trail.push(*to);
                self.visit(*to, rank as u16);
            }
            TraceEvent::Host(HostEvent::Killed { cell, .. }) | TraceEvent::Host(HostEvent::Excluded { cell, .. }) => {
                let how = if matches!(record.event, TraceEvent::Host(HostEvent::Killed { .. })) { Down::Killed } else { Down::Excluded };
                let robot = &mut self.robots[rank];
                if robot.down.is_none() {
                    robot.down = Some((how, robot.trail.len(), *cell));
                }
            }
            _ => {}
        }
    }

    /// The coverage levels reached, in order: each names a snapshot for [`CoverageCanvas::draw`].
    pub fn snapshot_levels(&self) -> Vec<u64> {
        self.snapshots.iter().map(|s| s.level).collect()
    }

    /// What a picture shows: the final state, or the snapshot at `level`.
    fn cut(&self, level: Option<u64>) -> Option<Cut> {
        match level {
            None => Some(Cut {
                visits: self.visits,
                trail_lengths: self.robots.iter().map(|r| r.trail.len()).collect(),
                iteration: self.iteration,
            }),
            Some(level) => self.snapshots.iter().find(|s| s.level == level).map(|s| Cut {
                visits: s.visits,
                trail_lengths: s.trail_lengths.clone(),
                iteration: s.iteration,
            }),
        }
    }

    /// Per cell its colour at `cut`: ground, or the tint of its first visitor.
    fn cells(&self, cut: &Cut) -> Vec<[u8; 3]> {
        self.ground
            .iter()
            .zip(&self.first)
            .map(|(ground, (rank, order))| if *order < cut.visits { tint(robot_colour(usize::from(*rank))) } else { *ground })
            .collect()
    }

    /// A robot's state at `cut`: its trail then, and how it went down if it had by then.
    fn robot_at<'a>(&'a self, rank: usize, cut: &Cut) -> (&'a [Cell], Option<Down>) {
        let robot = &self.robots[rank];
        let length = cut.trail_lengths.get(rank).copied().unwrap_or(0).min(robot.trail.len());
        let down = robot.down.filter(|(_, at, _)| *at <= length).map(|(how, _, _)| how);
        (&robot.trail[..length], down)
    }

    /// The picture as (SVG, PNG bytes), of the final state (`level` None) or of the snapshot at
    /// `level` (None if coverage never reached it). `title` heads the SVG.
    pub fn draw(&self, title: &str, level: Option<u64>) -> anyhow::Result<Option<(String, Vec<u8>)>> {
        let Some(cut) = self.cut(level) else { return Ok(None) };
        let cells = self.cells(&cut);
        let svg = self.svg(title, &cut, &cells)?;
        let png = self.png(&cut, &cells)?;
        Ok(Some((svg, png)))
    }

    /// The share of free cells visited at `cut`, in %.
    fn coverage_pct(&self, cut: &Cut) -> f64 {
        100.0 * f64::from(cut.visits).min(self.free_cells as f64) / self.free_cells.max(1) as f64
    }

    fn svg(&self, title: &str, cut: &Cut, cells: &[[u8; 3]]) -> anyhow::Result<String> {
        let (rows, cols) = (usize::from(self.size.height), usize::from(self.size.width));
        // Cells of a size that makes the longer side about 640 units; the map is embedded as an
        // image of one pixel per cell, scaled up without smoothing.
        let scale = (640.0 / rows.max(cols).max(1) as f64).max(0.5);
        let (map_w, map_h) = (cols as f64 * scale, rows as f64 * scale);
        let (left, top, legend_w) = (20.0, 60.0, 150.0);
        let (width, height) = (left + map_w + legend_w, top + map_h + 20.0);
        let raster = raster(cols, rows, cells)?;
        let png = encode_png(&raster).context("encoding the map picture")?;
        let encoded = base64::engine::general_purpose::STANDARD.encode(&png);
        let mut svg = String::new();
        // `write!` into a String cannot fail; its Result is discarded throughout.
        let _ = writeln!(svg, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
        let _ = writeln!(
            svg,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.1} {height:.1}" font-family="sans-serif" font-size="13">"#
        );
        let _ = writeln!(svg, r#"<rect x="0" y="0" width="{width:.1}" height="{height:.1}" fill="white"/>"#);
        let _ = writeln!(svg, r#"<text x="{left}" y="22" font-size="15">{}</text>"#, escape(title));
        let _ = writeln!(
            svg,
            r#"<text x="{left}" y="42">{:.1}% of {} free cells covered, iteration {}</text>"#,
            self.coverage_pct(cut),
            self.free_cells,
            cut.iteration
        );
        let _ = writeln!(
            svg,
            r#"<image x="{left}" y="{top}" width="{map_w:.2}" height="{map_h:.2}" preserveAspectRatio="none" style="image-rendering:pixelated" href="data:image/png;base64,{encoded}"/>"#
        );
        let _ = writeln!(svg, r##"<rect x="{left}" y="{top}" width="{map_w:.2}" height="{map_h:.2}" fill="none" stroke="#303030"/>"##);
        let centre = |cell: Cell| (left + (f64::from(cell.col) + 0.5) * scale, top + (f64::from(cell.row) + 0.5) * scale);
        let radius = (scale * 0.4).max(2.5);
        let line = (scale * 0.18).clamp(0.6, 3.0);
        for rank in 0..self.robots.len() {
            let (trail, down) = self.robot_at(rank, cut);
            let colour = hex(robot_colour(rank));
            let _ = writeln!(svg, r#"<g class="robot" stroke="{colour}" fill="{colour}"><title>robot {rank}</title>"#);
            let points: Vec<String> = trail
                .iter()
                .map(|cell| {
                    let (x, y) = centre(*cell);
                    format!("{x:.2},{y:.2}")
                })
                .collect();
            let _ =
                writeln!(svg, r#"<polyline points="{}" fill="none" stroke-width="{line:.2}" stroke-linejoin="round"/>"#, points.join(" "));
            if let (Some(start), Some(end)) = (trail.first(), trail.last()) {
                let (sx, sy) = centre(*start);
                let _ =
                    writeln!(svg, r#"<circle cx="{sx:.2}" cy="{sy:.2}" r="{radius:.2}" fill="white" stroke-width="1.5" class="start"/>"#);
                let (ex, ey) = centre(*end);
                let _ = writeln!(svg, r#"<circle cx="{ex:.2}" cy="{ey:.2}" r="{radius:.2}" class="end"/>"#);
                if let Some(how) = down {
                    let d = radius * 1.6;
                    let _ = writeln!(
                        svg,
                        r#"<path d="M{:.2},{:.2}L{:.2},{:.2}M{:.2},{:.2}L{:.2},{:.2}" stroke="black" stroke-width="2" class="{}"/>"#,
                        ex - d,
                        ey - d,
                        ex + d,
                        ey + d,
                        ex - d,
                        ey + d,
                        ex + d,
                        ey - d,
                        match how {
                            Down::Killed => "killed",
                            Down::Excluded => "excluded",
                        }
                    );
                }
            }
            let _ = writeln!(svg, "</g>");
        }
        // The legend: one entry per robot (at most 20 listed), then the cell shades.
        let legend_x = left + map_w + 16.0;
        let mut y = top + 8.0;
        for rank in 0..self.robots.len().min(20) {
            let (_, down) = self.robot_at(rank, cut);
            let colour = hex(robot_colour(rank));
            let state = match down {
                Some(Down::Killed) => " (killed)",
                Some(Down::Excluded) => " (excluded)",
                None => "",
            };
            let _ = writeln!(
                svg,
                r#"<g class="legend"><rect x="{legend_x:.1}" y="{:.1}" width="22" height="10" fill="{colour}"/><text x="{:.1}" y="{:.1}">robot {rank}{state}</text></g>"#,
                y - 5.0,
                legend_x + 28.0,
                y + 4.0
            );
            y += 18.0;
        }
        if self.robots.len() > 20 {
            let _ = writeln!(svg, r#"<text x="{legend_x:.1}" y="{:.1}">… {} robots</text>"#, y + 4.0, self.robots.len());
            y += 18.0;
        }
        y += 8.0;
        for (label, colour) in [("obstacle", OBSTACLE), ("not covered", UNVISITED), ("unreachable", UNREACHABLE)] {
            let _ = writeln!(
                svg,
                r##"<g class="legend"><rect x="{legend_x:.1}" y="{:.1}" width="22" height="10" fill="{}" stroke="#909090"/><text x="{:.1}" y="{:.1}">{label}</text></g>"##,
                y - 5.0,
                hex(colour),
                legend_x + 28.0,
                y + 4.0
            );
            y += 18.0;
        }
        let _ = writeln!(svg, "</svg>");
        Ok(svg)
    }

    fn png(&self, cut: &Cut, cells: &[[u8; 3]]) -> anyhow::Result<Vec<u8>> {
        let (rows, cols) = (usize::from(self.size.height), usize::from(self.size.width));
        let scale = (PNG_SIDE / rows.max(cols).max(1)).clamp(1, 24);
        let mut image = RgbImage::from_pixel(dimension(cols * scale)?, dimension(rows * scale)?, Rgb(UNVISITED));
        for (index, colour) in cells.iter().enumerate() {
            let (row, col) = (index / cols.max(1), index % cols.max(1));
            fill(&mut image, col * scale, row * scale, scale, scale, *colour);
        }
        let centre = |cell: Cell| ((usize::from(cell.col) * scale + scale / 2) as i32, (usize::from(cell.row) * scale + scale / 2) as i32);
        let thickness = (scale / 5).max(1);
        for rank in 0..self.robots.len() {
            let (trail, down) = self.robot_at(rank, cut);
            let colour = robot_colour(rank);
            for pair in trail.windows(2) {
                for (x, y) in coord::grid::bresenham(centre(pair[0]), centre(pair[1])) {
                    dot(&mut image, x, y, thickness, colour);
                }
            }
            if let (Some(start), Some(end)) = (trail.first(), trail.last()) {
                let marker = (scale * 2 / 3).max(1);
                let (sx, sy) = centre(*start);
                ring(&mut image, sx, sy, marker, colour);
                let (ex, ey) = centre(*end);
                dot(&mut image, ex, ey, marker, colour);
                if down.is_some() {
                    let d = marker as i32 + 1;
                    for (a, b) in [((ex - d, ey - d), (ex + d, ey + d)), ((ex - d, ey + d), (ex + d, ey - d))] {
                        for (x, y) in coord::grid::bresenham(a, b) {
                            dot(&mut image, x, y, thickness, [0, 0, 0]);
                        }
                    }
                }
            }
        }
        encode_png(&image).context("encoding the coverage picture")
    }
}

/// What one picture shows.
#[derive(Debug)]
struct Cut {
    visits: u32,
    trail_lengths: Vec<usize>,
    iteration: u64,
}

/// `image` as PNG bytes, compressed for speed: pictures of flat colours compress well anyway,
/// and a sweep with `--pictures` writes five per run.
pub fn encode_png(image: &RgbImage) -> image::ImageResult<Vec<u8>> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Adaptive).write_image(
        image.as_raw(),
        image.width(),
        image.height(),
        image::ExtendedColorType::Rgb8,
    )?;
    Ok(bytes)
}

/// The cells as an image of one pixel per cell.
fn raster(cols: usize, rows: usize, cells: &[[u8; 3]]) -> anyhow::Result<RgbImage> {
    let bytes: Vec<u8> = cells.iter().flatten().copied().collect();
    RgbImage::from_raw(dimension(cols)?, dimension(rows)?, bytes).context("the map picture's size does not match the map")
}

fn dimension(pixels: usize) -> anyhow::Result<u32> {
    u32::try_from(pixels.max(1)).map_err(|_| anyhow::anyhow!("a picture of {pixels} pixels is too large"))
}

fn fill(image: &mut RgbImage, x: usize, y: usize, w: usize, h: usize, colour: [u8; 3]) {
    for py in y..(y + h).min(image.height() as usize) {
        for px in x..(x + w).min(image.width() as usize) {
            image.put_pixel(px as u32, py as u32, Rgb(colour));
        }
    }
}

/// A filled square of side about `size` centred on (x, y), clipped to the image.
fn dot(image: &mut RgbImage, x: i32, y: i32, size: usize, colour: [u8; 3]) {
    let half = (size / 2) as i32;
    for py in (y - half)..(y - half + size.max(1) as i32) {
        for px in (x - half)..(x - half + size.max(1) as i32) {
            if px >= 0 && py >= 0 && (px as u32) < image.width() && (py as u32) < image.height() {
                image.put_pixel(px as u32, py as u32, Rgb(colour));
            }
        }
    }
}

/// A hollow square (white inside, `colour` outline) of side about `size`: a start.
fn ring(image: &mut RgbImage, x: i32, y: i32, size: usize, colour: [u8; 3]) {
    dot(image, x, y, size + 2, colour);
    if size >= 2 {
        dot(image, x, y, size - 1, UNVISITED);
    }
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use coord::coverage::Rank;

    fn moved(rank: u16, to: (u16, u16), round: u64) -> TraceRecord {
        TraceRecord {
            t_ms: round,
            rank: Some(Rank(rank)),
            event: TraceEvent::Host(HostEvent::Moved { from: Cell::new(0, 0), to: Cell::new(to.0, to.1), round, redundant: false }),
        }
    }

    fn canvas() -> CoverageCanvas {
        // A 2 x 4 map, cell (1, 3) an obstacle: 7 free cells, two robots on the left.
        let size = GridSize { height: 2, width: 4 };
        let free = [true, true, true, true, true, true, true, false];
        CoverageCanvas::new(size, &free, &free, &[Cell::new(0, 0), Cell::new(1, 0)])
    }

    #[test]
    fn snapshots_are_taken_when_coverage_first_reaches_each_level() {
        let mut c = canvas();
        // 2 of 7 is 28%: the 25% snapshot is the start.
        assert_eq!(c.snapshot_levels(), vec![25]);
        c.observe(&moved(0, (0, 1), 1));
        c.observe(&moved(1, (1, 1), 1));
        assert_eq!(c.snapshot_levels(), vec![25, 50]);
        c.observe(&moved(0, (0, 2), 2));
        c.observe(&moved(1, (1, 2), 2));
        assert_eq!(c.snapshot_levels(), vec![25, 50, 75]);
        let half = c.cut(Some(50)).unwrap();
        assert_eq!((half.visits, half.trail_lengths.clone(), half.iteration), (4, vec![2, 2], 1));
        // The snapshot shows robot 0's trail as it was then, not as it ended.
        let (trail, _) = c.robot_at(0, &half);
        assert_eq!(trail, &[Cell::new(0, 0), Cell::new(0, 1)]);
        let cells = c.cells(&half);
        assert_eq!(cells[2], UNVISITED, "(0, 2) was visited after the 50% snapshot");
        assert_eq!(cells[1], tint(robot_colour(0)));
        assert_eq!(cells[7], OBSTACLE);
    }

    #[test]
    fn a_killed_robot_is_crossed_out_from_its_kill_on() {
        let mut c = canvas();
        c.observe(&moved(1, (1, 1), 1));
        c.observe(&TraceRecord {
            t_ms: 3,
            rank: Some(Rank(1)),
            event: TraceEvent::Host(HostEvent::Killed { round: 2, cell: Some(Cell::new(1, 1)) }),
        });
        let end = c.cut(None).unwrap();
        assert_eq!(c.robot_at(1, &end).1, Some(Down::Killed));
        let (svg, png) = c.draw("test", None).unwrap().unwrap();
        assert!(svg.contains(r#"class="killed""#) && svg.contains("robot 1 (killed)"));
        let decoded = image::load_from_memory(&png).unwrap();
        assert_eq!((decoded.width(), decoded.height()), (4 * 24, 2 * 24));
        // Never reached: no picture.
        assert!(c.draw("test", Some(75)).unwrap().is_none());
    }

    #[test]
    fn records_of_unknown_robots_and_cells_off_the_map_change_nothing() {
        let mut c = canvas();
        c.observe(&moved(5, (0, 1), 1));
        c.observe(&moved(0, (9, 9), 1));
        assert_eq!(c.visits, 2);
    }
}
