//! The Moving AI `.map` format (the parent module's docs give the grammar): the parser, the
//! writer, and the file loader. The thesis's evaluation maps and the public benchmark maps use
//! it; this module knows nothing about downsampling or the ROS format.

use std::path::Path;

use coord::grid::GridSize;

use super::{Terrain, TerrainError};

/// Classifies one terrain character: `Some(true)` blocked, `Some(false)` free, `None` unknown.
fn blocked_char(ch: char) -> Option<bool> {
    match ch {
        '.' | 'G' | 'S' => Some(false),
        '@' | 'O' | 'T' | 'W' => Some(true),
        _ => None,
    }
}

/// Checks a dimension lies in `1..=65535`.
fn dimension(line: usize, key: &'static str, value: u64) -> Result<u16, TerrainError> {
    match u16::try_from(value) {
        Ok(v) if v > 0 => Ok(v),
        _ => Err(TerrainError::DimensionOutOfRange { line, key, value }),
    }
}

/// Parses one grid row into `blocked`, checking its length and characters.
fn parse_row(line: usize, row: usize, text: &str, width: usize, blocked: &mut Vec<bool>) -> Result<(), TerrainError> {
    let text = text.trim_end();
    let found = text.chars().count();
    if found != width {
        return Err(TerrainError::RowLength { line, row: row + 1, expected: width, found });
    }
    for (i, ch) in text.chars().enumerate() {
        let b = blocked_char(ch).ok_or(TerrainError::UnknownChar { line, column: i + 1, ch })?;
        blocked.push(b);
    }
    Ok(())
}

/// Reads and parses a Moving AI `.map` file; the terrain is named after the file stem. Every
/// error names `path`.
pub(super) fn load(path: &Path) -> Result<Terrain, TerrainError> {
    let text = std::fs::read_to_string(path).map_err(|cause| TerrainError::Io { path: path.to_owned(), cause })?;
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    Terrain::parse_moving_ai(&name, &text).map_err(|e| TerrainError::InFile { path: path.to_owned(), problem: Box::new(e) })
}

impl Terrain {
    /// Parses Moving AI `.map` text (see the module docs). `name` labels the terrain; no IO.
    pub fn parse_moving_ai(name: &str, text: &str) -> Result<Terrain, TerrainError> {
        // `lines()` strips "\n" and "\r\n"; trailing whitespace is trimmed per line below.
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
        let mut last_line = 0;
        let mut type_line: Option<usize> = None;
        let mut height: Option<(usize, u16)> = None;
        let mut width: Option<(usize, u16)> = None;
        let mut map_line = None;

        for (line, raw) in lines.by_ref() {
            last_line = line;
            let trimmed = raw.trim();
            if trimmed.is_empty() {
                continue;
            }
            let mut parts = trimmed.splitn(2, char::is_whitespace);
            let key = parts.next().unwrap_or("");
            let value = parts.next().unwrap_or("").trim();
            match key {
                "map" if value.is_empty() => {
                    map_line = Some(line);
                    break;
                }
                "type" => {
                    if let Some(first) = type_line {
                        return Err(TerrainError::DuplicateHeader { line, key: "type", first });
                    }
                    type_line = Some(line);
                }
                "height" | "width" => {
                    let key: &'static str = if key == "height" { "height" } else { "width" };
                    let slot = if key == "height" { &mut height } else { &mut width };
                    if let Some((first, _)) = *slot {
                        return Err(TerrainError::DuplicateHeader { line, key, first });
                    }
                    let parsed: u64 = value.parse().map_err(|_| TerrainError::InvalidDimension { line, key, value: value.to_owned() })?;
                    *slot = Some((line, dimension(line, key, parsed)?));
                }
                _ => return Err(TerrainError::UnknownHeader { line, text: trimmed.to_owned() }),
            }
        }

        let Some(map_line) = map_line else {
            return Err(TerrainError::MissingMapLine { line: last_line + 1 });
        };
        if type_line.is_none() {
            return Err(TerrainError::MissingHeader { line: map_line, key: "type" });
        }
        let Some((_, height)) = height else {
            return Err(TerrainError::MissingHeader { line: map_line, key: "height" });
        };
        let Some((_, width)) = width else {
            return Err(TerrainError::MissingHeader { line: map_line, key: "width" });
        };

        let size = GridSize { height, width };
        let mut blocked = Vec::with_capacity(size.cell_count());
        let mut rows = 0;
        last_line = map_line;
        for (line, raw) in lines.by_ref() {
            last_line = line;
            parse_row(line, rows, raw, usize::from(width), &mut blocked)?;
            rows += 1;
            if rows == usize::from(height) {
                break;
            }
        }
        if rows < usize::from(height) {
            return Err(TerrainError::MissingRows { line: last_line + 1, expected: usize::from(height), found: rows });
        }
        if let Some((line, _)) = lines.find(|(_, l)| !l.trim().is_empty()) {
            return Err(TerrainError::ExtraRow { line, height: usize::from(height) });
        }
        Ok(Terrain { size, blocked, name: name.to_owned() })
    }

    /// Builds terrain from grid rows alone (no header), using the `.map` character codes.
    ///
    /// Errors number rows from 1 as "lines". An empty slice or empty rows are out of range.
    pub fn from_rows(name: &str, rows: &[&str]) -> Result<Terrain, TerrainError> {
        let height = dimension(1, "height", rows.len() as u64)?;
        let first = rows.first().map(|r| r.trim_end().chars().count()).unwrap_or(0);
        let width = dimension(1, "width", first as u64)?;
        let size = GridSize { height, width };
        let mut blocked = Vec::with_capacity(size.cell_count());
        for (i, row) in rows.iter().enumerate() {
            parse_row(i + 1, i, row, usize::from(width), &mut blocked)?;
        }
        Ok(Terrain { size, blocked, name: name.to_owned() })
    }

    /// Writes the terrain in Moving AI `.map` format (`\n` line endings, free cells as `.`,
    /// blocked cells as `@`). Parsing the output gives back an equal terrain.
    pub fn to_moving_ai(&self) -> String {
        let w = usize::from(self.size.width);
        let mut out = format!("type octile\nheight {}\nwidth {}\nmap\n", self.size.height, self.size.width);
        out.reserve(self.blocked.len() + usize::from(self.size.height));
        for row in self.blocked.chunks(w) {
            out.extend(row.iter().map(|b| if *b { '@' } else { '.' }));
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use std::path::{Path, PathBuf};

    use coord::grid::{Cell, GridSize};

    use super::*;

    const SMALL: &str = "type octile\nheight 3\nwidth 4\nmap\n..@.\n.T..\nGS.W\n";

    fn err_of(text: &str) -> String {
        match Terrain::parse_moving_ai("t", text) {
            Ok(_) => panic!("expected an error for {text:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn parses_a_small_map() {
        let t = Terrain::parse_moving_ai("small", SMALL).unwrap();
        assert_eq!(t.name(), "small");
        assert_eq!(t.size(), GridSize { height: 3, width: 4 });
        assert!(t.is_free(Cell::new(0, 0)));
        assert!(!t.is_free(Cell::new(0, 2)));
        assert!(!t.is_free(Cell::new(1, 1)));
        assert!(t.is_free(Cell::new(2, 0)));
        assert!(t.is_free(Cell::new(2, 1)));
        assert!(!t.is_free(Cell::new(2, 3)));
        assert!(!t.is_free(Cell::new(3, 0)));
        assert!(!t.is_free(Cell::new(0, 4)));
        assert_eq!(t.free_cell_count(), 9);
    }

    #[test]
    fn header_order_blank_lines_and_crlf() {
        let crlf = "height 2\r\ntype octile\r\nwidth 3\r\n\r\nmap\r\n.@.  \r\n...\r\n\r\n  \r\n";
        let t = Terrain::parse_moving_ai("crlf", crlf).unwrap();
        assert_eq!(t.size(), GridSize { height: 2, width: 3 });
        assert_eq!(t.free_cell_count(), 5);
        // No trailing newline at all is fine too.
        let t2 = Terrain::parse_moving_ai("x", "type octile\nheight 1\nwidth 2\nmap\n.@").unwrap();
        assert_eq!(t2.free_cell_count(), 1);
    }

    #[test]
    fn malformed_maps_report_line_numbers() {
        let cases: &[(&str, &[&str])] = &[
            ("type octile\nheight 2\nwidth 2\nmap\n..\n.\n", &["line 6", "expected 2", "1"]),
            ("type octile\nheight 2\nwidth 2\nmap\n..\n.x\n", &["line 6", "column 2", "'x'"]),
            ("type octile\nheight 3\nwidth 2\nmap\n..\n..\n", &["line 7", "expected 3", "only 2"]),
            ("type octile\nheight two\nwidth 2\nmap\n..\n", &["line 2", "invalid height", "two"]),
            ("type octile\nwidth 2\nmap\n..\n", &["line 3", "height"]),
            ("height 1\nwidth 2\nmap\n..\n", &["line 3", "type"]),
            ("type octile\nheight 1\nwidth 2\n", &["line 4", "`map`"]),
            ("type octile\nheight 0\nwidth 2\nmap\n", &["line 2", "out of range"]),
            ("type octile\nheight 1\nwidth 65536\nmap\n", &["line 3", "65536", "out of range"]),
            ("type octile\nheight 1\nwidth 2\nheight 1\nmap\n..\n", &["line 4", "duplicate", "line 2"]),
            ("type octile\nheigth 1\nwidth 2\nmap\n..\n", &["line 2", "unknown header"]),
            ("type octile\nheight 1\nwidth 2\nmap\n..\n\n..\n", &["line 7", "after the last"]),
        ];
        for (text, needles) in cases {
            let msg = err_of(text);
            for needle in *needles {
                assert!(msg.contains(needle), "{msg:?} should contain {needle:?}");
            }
        }
    }

    #[test]
    fn from_rows_builds_and_validates() {
        let t = Terrain::from_rows("r", &["..@", "O.T", "..."]).unwrap();
        assert_eq!(t.size(), GridSize { height: 3, width: 3 });
        assert_eq!(t.free_cell_count(), 6);
        let msg = Terrain::from_rows("r", &["...", ".."]).unwrap_err().to_string();
        assert!(msg.contains("line 2") && msg.contains("expected 3"), "{msg}");
        let msg = Terrain::from_rows("r", &["...", ".?."]).unwrap_err().to_string();
        assert!(msg.contains("line 2") && msg.contains("column 2"), "{msg}");
        assert!(Terrain::from_rows("r", &[]).is_err());
        assert!(Terrain::from_rows("r", &[""]).is_err());
    }

    #[test]
    fn round_trips_through_moving_ai_text() {
        let t = Terrain::parse_moving_ai("small", SMALL).unwrap();
        let text = t.to_moving_ai();
        assert!(text.starts_with("type octile\nheight 3\nwidth 4\nmap\n"));
        let back = Terrain::parse_moving_ai("small", &text).unwrap();
        assert_eq!(back, t);
        assert_eq!(back.to_moving_ai(), text);
    }

    #[test]
    fn load_names_the_path_in_errors() {
        let missing = Path::new("/nonexistent/definitely-not-here.map");
        let msg = Terrain::load(missing).unwrap_err().to_string();
        assert!(msg.contains("definitely-not-here.map"), "{msg}");
    }

    fn map_files(dir: &Path) -> Vec<PathBuf> {
        let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("map directory {} is missing: {e}", dir.display()));
        let mut files: Vec<PathBuf> = entries.map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|x| x == "map")).collect();
        files.sort();
        files
    }

    #[test]
    fn loads_every_benchmark_map() {
        // The Moving AI benchmark maps the tests use, kept in the repository (see the README there).
        let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/maps"));
        let files = map_files(dir);
        assert!(files.len() >= 6, "expected the 6 benchmark maps in {}, found {files:?}", dir.display());
        for path in files {
            let t = Terrain::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(t.free_cell_count() > 1, "{} has {} free cells", path.display(), t.free_cell_count());
            let comps = t.components();
            assert_eq!(comps.iter().map(Vec::len).sum::<usize>(), t.free_cell_count());
            eprintln!(
                "{}: {}x{} (w x h), {} free cells, {} components, largest {}",
                t.name(),
                t.size().width,
                t.size().height,
                t.free_cell_count(),
                comps.len(),
                comps[0].len()
            );
            let back = Terrain::parse_moving_ai(t.name(), &t.to_moving_ai()).unwrap();
            assert_eq!(back, t);
        }
    }

    #[test]
    fn shipped_maps_are_50x50_with_one_component() {
        let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/maps"));
        for name in ["free-world", "outdoor", "office"] {
            let path = dir.join(format!("{name}.map"));
            let t = Terrain::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(t.size(), GridSize { height: 50, width: 50 }, "{name}");
            let comps = t.components();
            assert_eq!(comps.len(), 1, "{name}: free space has {} components", comps.len());
            assert_eq!(comps[0].len(), t.free_cell_count());
        }
        let tiny = Terrain::load(&dir.join("tiny-rooms.map")).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(tiny.size(), GridSize { height: 12, width: 12 });
        assert_eq!(tiny.components().len(), 1);
    }

    #[test]
    fn free_world_has_no_obstacles() {
        let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/maps/free-world.map"));
        let t = Terrain::load(path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(t.free_cell_count(), 2500);
    }
}
