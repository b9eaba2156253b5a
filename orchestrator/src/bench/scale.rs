//! The `scale` section of `orchestrator bench`: whole simulated missions as they grow, each run as
//! its own `orchestrator simulate` process so that its CPU time and peak resident memory are its
//! own (`wait4`'s resource usage of the child), and a fitted growth over the map and the team.
//!
//! The cases (the full variant; `--quick` runs a handful of small ones):
//! - FAST (thesis chapter 5) on open square maps from 50x50 to 1000x1000 with 2, 10 and 100
//!   robots, and on a generated office layout (rooms along corridors) from 100x100 to 1000x1000
//!   with 10 robots;
//! - every coverage algorithm (chapters 4 and 5) on an open 200x200 map with 20 robots;
//! - STATE and DK (chapter 3) with 10, 100 and 1000 robots, random placement on a circle of
//!   0.09 m of diameter per robot, at least 1.5 m (at least three body widths between neighbours
//!   once uniform, as the shipped formation-scale experiment spaces its teams: 1.5, 9 and 90 m),
//!   DK capped at 2000 activations per robot; DK's 1000 start scattered and stop at 5 000
//!   activations (from the random placement a team that large passes the convergence test at
//!   once).
//!
//! For FAST each result also carries the run's token update counts and the frame bytes of its
//! largest token and of a full-map token, computed with the wire's encoder
//! (`token_frame_bytes`).
//!
//! Growth is a least-squares line through (log x, log y): for FAST on open and office maps,
//! CPU time per move against the free cells; for STATE and DK, CPU time per activation against
//! the team. An exponent near 0 is a cost per step independent of the map (or team), 1 linear.
//! Nothing here asserts a time.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;

/// One whole mission measured.
#[derive(Debug, Clone, Serialize)]
pub struct ScaleResult {
    /// `fast-open-1000x1000-100`, ...
    pub name: String,
    /// `coverage` or `formation`.
    pub mission: String,
    /// The algorithm.
    pub algorithm: String,
    /// `open`, `office` (generated) or `circle` (formation).
    pub layout: String,
    /// Map side in cells (coverage; 0 for formation).
    pub side: u32,
    /// Free cells (coverage; 0 for formation).
    pub free_cells: u64,
    /// Team size.
    pub robots: u16,
    /// Whether the mission completed (coverage) or converged (formation).
    pub completed: bool,
    /// The run's `end_reason`.
    pub end_reason: String,
    /// Coverage: iterations; formation: activations.
    pub steps: u64,
    /// Coverage: moves; formation: activations.
    pub moves: u64,
    /// The process's wall time, s.
    pub wall_s: f64,
    /// The process's user + system CPU time, s.
    pub cpu_s: f64,
    /// The process's peak resident set, KiB (`ru_maxrss`).
    pub peak_rss_kib: u64,
    /// `moves / cpu_s`.
    pub moves_per_cpu_s: f64,
    /// `cpu_s / moves`, µs.
    pub cpu_us_per_move: f64,
    /// FAST: the mean number of cell updates a token carried (the run's `token_updates_mean`).
    pub token_updates_mean: Option<f64>,
    /// FAST: the most cell updates one token carried (`token_updates_max`).
    pub token_updates_max: Option<u64>,
    /// FAST: the bytes of a frame carrying a token with `token_updates_max` updates, each of the
    /// map's last cell flagged by the team's last rank (the longest an update encodes to on this
    /// map), encoded by the wire's own encoder ([`token_frame_bytes`]): a bound on the largest
    /// token frame of the run, computed, not captured.
    pub token_frame_bytes_max: Option<u64>,
    /// FAST: the bytes of the frame that carries a whole map after a re-formation (thesis
    /// 5.7.2), for this map with every free cell visited and every other cell occupied, encoded
    /// the same way.
    pub full_map_frame_bytes: Option<u64>,
    /// The command line of the run, to repeat it.
    pub command: String,
}

/// A fitted power law `y = a · x^exponent` over some of the results.
#[derive(Debug, Clone, Serialize)]
pub struct GrowthFit {
    /// What is fitted.
    pub name: String,
    /// What x and y are.
    pub definition: String,
    /// The exponent (slope in log-log).
    pub exponent: f64,
    /// How many points.
    pub points: usize,
    /// The points, (x, y).
    pub data: Vec<(f64, f64)>,
}

/// One case to run.
struct Case {
    name: String,
    mission: &'static str,
    algorithm: &'static str,
    layout: &'static str,
    side: u32,
    robots: u16,
    args: Vec<String>,
}

/// The cases of the variant.
fn cases(quick: bool, maps: &Path) -> anyhow::Result<Vec<Case>> {
    let mut cases = Vec::new();
    let mut coverage = |algorithm: &'static str, layout: &'static str, side: u32, robots: u16| -> anyhow::Result<()> {
        let map = write_map(maps, layout, side)?;
        let args = vec![
            "--algorithm".to_owned(),
            algorithm.to_owned(),
            "--map".to_owned(),
            map.display().to_string(),
            "--robots".to_owned(),
            robots.to_string(),
            "--seed".to_owned(),
            "1".to_owned(),
            // Whole missions on the largest maps take more iterations and virtual time than the
            // defaults allow.
            "--max-iterations".to_owned(),
            "100000000".to_owned(),
            "--timeout".to_owned(),
            "100000000".to_owned(),
        ];
        cases.push(Case {
            name: format!("{algorithm}-{layout}-{side}x{side}-{robots}"),
            mission: "coverage",
            algorithm,
            layout,
            side,
            robots,
            args,
        });
        Ok(())
    };
    if quick {
        for side in [50, 100] {
            coverage("fast", "open", side, 4)?;
        }
        coverage("fast", "office", 100, 4)?;
        coverage("yamauchi", "open", 50, 4)?;
    } else {
        for robots in [2, 10, 100] {
            for side in [50, 100, 200, 500, 1000] {
                coverage("fast", "open", side, robots)?;
            }
        }
        for side in [100, 200, 500, 1000] {
            coverage("fast", "office", side, 10)?;
        }
        for algorithm in ["fast", "yamauchi", "burgard", "puig", "cac", "bsa", "bsa-cm", "bsa-cmi"] {
            coverage(algorithm, "open", 200, 20)?;
        }
    }
    let formation_teams: &[u16] = if quick { &[10] } else { &[10, 100, 1000] };
    for algorithm in ["state", "dk"] {
        for &robots in formation_teams {
            let diameter = (f64::from(robots) * 0.09).max(1.5);
            let mut args: Vec<String> = [
                "--mission",
                "formation",
                "--algorithm",
                algorithm,
                "--robots",
                &robots.to_string(),
                "--diameter",
                &diameter.to_string(),
                "--placement",
                // From the random placement a team of more than 314 passes the convergence test
                // at once (its 0.02 rad exceeds the uniform gap 2π/N), so DK's large team starts
                // scattered (docs/results/benchmarks.md).
                if algorithm == "dk" && robots > 314 { "scattered" } else { "random" },
                "--seed",
                "1",
            ]
            .iter()
            .map(|s| (*s).to_owned())
            .collect();
            // DK converges slowly at large teams (docs/results/benchmarks.md): a capped run
            // measures its cost per activation, STATE runs to convergence.
            // Its 1000-robot run is capped at its first 5 000 activations (about 4 s).
            let cap = match (algorithm, robots) {
                ("dk", 1000..) => 5_000,
                ("dk", _) => 2000 * u64::from(robots).max(1),
                _ => 5_000_000,
            };
            args.extend(["--max-activations".to_owned(), cap.to_string()]);
            cases.push(Case {
                name: format!("{algorithm}-circle-{robots}"),
                mission: "formation",
                algorithm,
                layout: "circle",
                side: 0,
                robots,
                args,
            });
        }
    }
    Ok(cases)
}

/// Runs the section: every case as a child process of this binary, one at a time.
pub fn run(quick: bool, dir: &Path, say: &dyn Fn(String)) -> anyhow::Result<(Vec<ScaleResult>, Vec<GrowthFit>)> {
    let maps = dir.join("maps");
    std::fs::create_dir_all(&maps).with_context(|| format!("creating {}", maps.display()))?;
    let exe = std::env::current_exe().context("finding this orchestrator binary")?;
    let mut results = Vec::new();
    for case in cases(quick, &maps)? {
        let out = dir.join("runs").join(&case.name);
        let mut args: Vec<String> = vec!["simulate".into()];
        args.extend(case.args.iter().cloned());
        args.extend(["--trace".into(), "none".into(), "--json".into(), "--out".into(), out.display().to_string()]);
        say(format!("scale: {}", case.name));
        let started = Instant::now();
        let child = Command::new(&exe).args(&args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::null()).spawn();
        let mut child = child.with_context(|| format!("starting {}", case.name))?;
        let stdout = child.stdout.take().context("the child's stdout")?;
        // Read its output while it runs (a full pipe would stop it), then reap it with wait4.
        let reader = std::thread::spawn(move || std::io::read_to_string(stdout).unwrap_or_default());
        let usage = wait_with_usage(child.id()).with_context(|| format!("waiting for {}", case.name))?;
        let wall_s = started.elapsed().as_secs_f64();
        let text = reader.join().unwrap_or_default();
        let metrics: serde_json::Value =
            text.lines().last().and_then(|line| serde_json::from_str(line).ok()).with_context(|| {
                format!("{}: no metrics line on stdout (exit {:?}); the run: {}", case.name, usage.status, args.join(" "))
            })?;
        let formation = case.mission == "formation";
        let (steps, moves, completed) = if formation {
            let activations = metrics["total_activations"].as_u64().unwrap_or(0);
            (activations, activations, metrics["converged"].as_bool().unwrap_or(false))
        } else {
            (
                metrics["iterations"].as_u64().unwrap_or(0),
                metrics["total_moves"].as_u64().unwrap_or(0),
                metrics["completed"].as_bool().unwrap_or(false),
            )
        };
        let cpu_s = usage.cpu_s;
        let free_cells = metrics["free_cells"].as_u64().unwrap_or(0);
        let fast = case.algorithm == "fast";
        let token_updates_max = metrics["token_updates_max"].as_u64().filter(|_| fast);
        let frames = token_updates_max.map(|updates| token_frame_bytes(case.side, free_cells, case.robots, updates)).transpose()?;
        results.push(ScaleResult {
            name: case.name.clone(),
            mission: case.mission.into(),
            algorithm: case.algorithm.into(),
            layout: case.layout.into(),
            side: case.side,
            free_cells,
            robots: case.robots,
            completed,
            end_reason: metrics["end_reason"].as_str().unwrap_or("").to_owned(),
            steps,
            moves,
            wall_s: round3(wall_s),
            cpu_s: round3(cpu_s),
            peak_rss_kib: usage.peak_rss_kib,
            moves_per_cpu_s: if cpu_s > 0.0 { (moves as f64 / cpu_s).round() } else { 0.0 },
            cpu_us_per_move: if moves > 0 { round3(cpu_s * 1e6 / moves as f64) } else { 0.0 },
            token_updates_mean: metrics["token_updates_mean"].as_f64().filter(|_| fast),
            token_updates_max,
            token_frame_bytes_max: frames.map(|(token, _)| token),
            full_map_frame_bytes: frames.map(|(_, full)| full),
            command: format!("orchestrator {}", args.join(" ")),
        });
    }
    let fits = fits(&results);
    Ok((results, fits))
}

/// The frame bytes of a FAST token with `updates` cell updates on a `side` x `side` map, each
/// update the map's last cell flagged by the last rank of `robots` (postcard's varints are
/// longest there), and of the token that carries the whole map after a re-formation, with
/// `free_cells` cells visited and the rest occupied: (token, full map). Encoded by
/// [`wire::encode`], the one place messages become bytes, so the figures follow the format.
fn token_frame_bytes(side: u32, free_cells: u64, robots: u16, updates: u64) -> anyhow::Result<(u64, u64)> {
    use coord::coverage::fast::{Epoch, FastMessage, Token};
    use coord::coverage::map::{CellState, CellUpdate};
    use coord::coverage::node::CoverageMessage;
    use coord::coverage::Rank;
    use coord::grid::Cell;
    let last = u16::try_from(side.saturating_sub(1)).unwrap_or(u16::MAX);
    let rank = Rank(robots.saturating_sub(1));
    let token = |updates: Vec<CellUpdate>, full_map: Option<Vec<CellState>>| {
        let message = wire::Message::RobotToRobot(CoverageMessage::Fast(FastMessage::Token(Token {
            seq: u64::from(u32::MAX),
            epoch: Epoch::first(Rank(0)),
            round: u64::from(u32::MAX),
            from: rank,
            to: Rank(0),
            updates,
            full_map,
            complete_by: None,
        })));
        wire::encode(wire::Endpoint::Robot(rank), &message).map(|frame| frame.len() as u64).context("encoding a token frame")
    };
    let update = CellUpdate { cell: Cell::new(last, last), state: CellState::Flagged(rank) };
    let largest = token(vec![update; usize::try_from(updates).unwrap_or(usize::MAX)], None)?;
    let cells = u64::from(side) * u64::from(side);
    let whole: Vec<CellState> = (0..cells).map(|i| if i < free_cells { CellState::Visited } else { CellState::Occupied }).collect();
    let full = token(Vec::new(), Some(whole))?;
    Ok((largest, full))
}

/// The fitted growths of `results` (those with at least two points).
fn fits(results: &[ScaleResult]) -> Vec<GrowthFit> {
    let mut fits = Vec::new();
    let mut fit = |name: &str, definition: &str, data: Vec<(f64, f64)>| {
        if let Some(exponent) = log_log_slope(&data) {
            fits.push(GrowthFit { name: name.into(), definition: definition.into(), exponent: round3(exponent), points: data.len(), data });
        }
    };
    let fast_on = |layout: &str, robots: u16| -> Vec<(f64, f64)> {
        results
            .iter()
            .filter(|r| r.algorithm == "fast" && r.layout == layout && r.robots == robots && r.completed && r.moves > 0)
            .map(|r| (r.free_cells as f64, r.cpu_us_per_move))
            .collect()
    };
    for (layout, robots) in [("open", 4), ("open", 10), ("open", 100), ("office", 4), ("office", 10)] {
        fit(
            &format!("fast_{layout}_{robots}_cpu_per_move_vs_cells"),
            &format!("FAST, {robots} robots, {layout} maps: CPU µs per move against free cells (exponent 0: a move's cost does not grow with the map)"),
            fast_on(layout, robots),
        );
    }
    for algorithm in ["state", "dk"] {
        let data = results
            .iter()
            .filter(|r| r.algorithm == algorithm && r.moves > 0)
            .map(|r| (f64::from(r.robots), r.cpu_s * 1e6 / r.moves as f64))
            .collect();
        fit(
            &format!("{algorithm}_cpu_per_activation_vs_robots"),
            &format!("{algorithm}, random placement: CPU µs per activation against the team (exponent 1: an activation's cost grows with the team)"),
            data,
        );
    }
    fits
}

/// The least-squares slope of log y over log x, for two or more points with positive values.
fn log_log_slope(data: &[(f64, f64)]) -> Option<f64> {
    let points: Vec<(f64, f64)> = data.iter().filter(|(x, y)| *x > 0.0 && *y > 0.0).map(|(x, y)| (x.ln(), y.ln())).collect();
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let (mean_x, mean_y) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = points.iter().map(|p| (p.0 - mean_x).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mean_x) * (p.1 - mean_y)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// Writes the `layout` map of `side` x `side` cells as a Moving AI file under `dir` (once).
fn write_map(dir: &Path, layout: &str, side: u32) -> anyhow::Result<PathBuf> {
    let path = dir.join(format!("{layout}-{side}.map"));
    if !path.exists() {
        let rows = match layout {
            "office" => office_layout(side),
            _ => vec![".".repeat(side as usize); side as usize],
        };
        let text = format!("type octile\nheight {side}\nwidth {side}\nmap\n{}\n", rows.join("\n"));
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(path)
}

/// An office floor of `side` x `side` cells: bands of rooms 9 cells deep along 3-cell corridors,
/// rooms 9 cells wide between 1-cell walls, each with a 2-cell door onto its corridor, and a
/// corridor along the west side joining the bands. Deterministic, connected.
fn office_layout(side: u32) -> Vec<String> {
    let side = side as usize;
    let mut grid = vec![vec![b'@'; side]; side];
    let free = |grid: &mut Vec<Vec<u8>>, row: usize, col: usize| {
        if row < side && col < side {
            grid[row][col] = b'.';
        }
    };
    // The west corridor.
    for row in 1..side.saturating_sub(1) {
        for col in 1..4 {
            free(&mut grid, row, col);
        }
    }
    // Bands: a wall row, rooms (9 rows), a corridor (3 rows), rooms (9 rows), ...: period 13.
    let mut top = 1;
    while top + 12 < side {
        let corridor = top + 9;
        for row in corridor..corridor + 3 {
            for col in 4..side - 1 {
                free(&mut grid, row, col);
            }
        }
        // Rooms above the corridor, each 9 wide with a wall column between.
        let mut left = 5;
        while left + 9 < side {
            for row in top..corridor - 1 {
                for col in left..left + 9 {
                    free(&mut grid, row, col);
                }
            }
            // A door through the wall row between the room and the corridor.
            free(&mut grid, corridor - 1, left + 4);
            free(&mut grid, corridor - 1, left + 5);
            left += 10;
        }
        top += 13;
    }
    grid.into_iter().map(|row| String::from_utf8(row).unwrap_or_default()).collect()
}

/// A reaped child's status and resource usage.
struct Usage {
    status: Option<i32>,
    cpu_s: f64,
    peak_rss_kib: u64,
}

/// Waits for child `pid` with `wait4`, which returns the child's own CPU time and peak resident
/// set (std's `Child::wait` gives only the status).
#[allow(unsafe_code)]
fn wait_with_usage(pid: u32) -> anyhow::Result<Usage> {
    let mut status: libc::c_int = 0;
    // SAFETY: `rusage` is plain data that wait4 fills in; zeroed is a valid value of it.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    loop {
        // SAFETY: both pointers are to live locals of the right types for the call's duration.
        let reaped = unsafe { libc::wait4(pid as libc::pid_t, &mut status, 0, &mut usage) };
        if reaped == pid as libc::pid_t {
            break;
        }
        let error = std::io::Error::last_os_error();
        if error.kind() != std::io::ErrorKind::Interrupted {
            return Err(error).context("wait4");
        }
    }
    let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    Ok(Usage {
        status: libc::WIFEXITED(status).then(|| libc::WEXITSTATUS(status)),
        cpu_s: seconds(usage.ru_utime) + seconds(usage.ru_stime),
        // Linux reports ru_maxrss in KiB.
        peak_rss_kib: u64::try_from(usage.ru_maxrss).unwrap_or(0),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn the_log_log_slope_of_a_power_law_is_its_exponent() {
        let data: Vec<(f64, f64)> = [10.0, 100.0, 1000.0].iter().map(|x: &f64| (*x, 3.0 * x.powf(0.5))).collect();
        assert!((log_log_slope(&data).unwrap() - 0.5).abs() < 1e-12);
        assert!(log_log_slope(&data[..1]).is_none());
        assert!(log_log_slope(&[(1.0, 1.0), (1.0, 2.0)]).is_none());
    }

    #[test]
    fn the_office_layout_is_one_connected_floor_of_rooms_and_corridors() {
        for side in [50u32, 100, 137] {
            let rows = office_layout(side);
            assert_eq!(rows.len(), side as usize);
            assert!(rows.iter().all(|r| r.len() == side as usize));
            let terrain =
                world::Terrain::parse_moving_ai("office", &format!("type octile\nheight {side}\nwidth {side}\nmap\n{}\n", rows.join("\n")))
                    .unwrap();
            let free = terrain.free_cell_count();
            assert!(free > (side * side / 3) as usize && free < (side * side) as usize, "{side}: {free} free");
            assert_eq!(terrain.components().len(), 1, "{side}: the floor is in pieces");
        }
    }
}
