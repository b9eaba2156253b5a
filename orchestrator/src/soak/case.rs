//! One soak run, drawn from its seed: a small map, a team, FAST, and one to three faults, as
//! the `orchestrator run` flags that replay it.

use std::path::{Path, PathBuf};

use coord::coverage::Rank;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim_host::search::{draw_map, MapKind};
use wire::transport::TransportKind;

use crate::config::Overrides;

/// A freeze no longer than this is *short*: well under τ2 (200 ms of scheduling allowance and
/// more by default, `config::DEFAULT_SCHEDULING_SLACK_MS`), so the robot resumes and nobody
/// notices (as the fault search's short freezes, at most τ2 / 2).
pub const SHORT_FREEZE_MS: std::ops::RangeInclusive<u64> = 40..=100;
/// A *long* freeze: past τ1 + τ2 (about half a second by default on this machine), so the
/// others re-form without the robot, and when it runs again it is left out and fenced.
pub const LONG_FREEZE_MS: std::ops::RangeInclusive<u64> = 1500..=3000;

/// The kinds of fault a soak run draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum FaultKind {
    /// SIGKILL when an iteration begins (`--kill R@I`).
    Kill,
    /// SIGKILL once the robot holds the token (`--kill R@I:token`).
    KillHoldingToken,
    /// SIGSTOP, SIGCONT a moment later (`--freeze R@I+MS`, MS in [`SHORT_FREEZE_MS`]).
    ShortFreeze,
    /// SIGSTOP for longer than the timeouts (MS in [`LONG_FREEZE_MS`]).
    LongFreeze,
    /// SIGKILL, then a fresh process of the same rank (`--restart R@I`).
    Restart,
}

impl FaultKind {
    /// Every kind, in report order.
    pub const ALL: [FaultKind; 5] =
        [FaultKind::Kill, FaultKind::KillHoldingToken, FaultKind::ShortFreeze, FaultKind::LongFreeze, FaultKind::Restart];

    /// Its name in the report.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Kill => "kill",
            FaultKind::KillHoldingToken => "kill_holding_token",
            FaultKind::ShortFreeze => "short_freeze",
            FaultKind::LongFreeze => "long_freeze",
            FaultKind::Restart => "restart",
        }
    }
}

/// One fault of a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SoakFault {
    /// What.
    pub kind: FaultKind,
    /// To whom.
    pub rank: Rank,
    /// The iteration it fires at (or from, for a kill holding the token).
    pub iteration: u64,
    /// A freeze's length.
    pub freeze_ms: u64,
}

impl SoakFault {
    /// The flag and its value, as `orchestrator run` takes them.
    pub fn flag(&self) -> (&'static str, String) {
        let (rank, at) = (self.rank.0, self.iteration);
        match self.kind {
            FaultKind::Kill => ("--kill", format!("{rank}@{at}")),
            FaultKind::KillHoldingToken => ("--kill", format!("{rank}@{at}:token")),
            FaultKind::ShortFreeze | FaultKind::LongFreeze => ("--freeze", format!("{rank}@{at}+{}", self.freeze_ms)),
            FaultKind::Restart => ("--restart", format!("{rank}@{at}")),
        }
    }
}

/// One soak run.
#[derive(Debug, Clone, PartialEq)]
pub struct SoakCase {
    /// Its place in the soak, from 0.
    pub index: u64,
    /// Its seed: the case is drawn from it, and it is the run's `--seed`.
    pub seed: u64,
    /// The transport.
    pub transport: TransportKind,
    /// The map's shape.
    pub map_kind: MapKind,
    /// The map, `.` free and `@` blocked; one connected free space.
    pub rows: Vec<String>,
    /// Team size.
    pub robots: u16,
    /// Duration of a step.
    pub move_ms: u64,
    /// The faults, each on a robot of its own.
    pub faults: Vec<SoakFault>,
}

impl SoakCase {
    /// The case of `seed` on `transport`: a 12x12 to 24x24 map (open, rooms, or random
    /// obstacles, as the fault search draws them, with every free cell outside the largest
    /// connected piece walled up), 3 to 6 robots, steps of
    /// 10 or 20 ms, and 1 to 3 faults among kills at an iteration, kills holding the token, short
    /// and long freezes and restarts. Each fault has a robot of its own, and there are fewer
    /// faults than robots, so at least one robot is never touched: a run always has a survivor.
    /// The iterations fall in the first three quarters of a fault-free run's (about free cells /
    /// robots, as the fault search estimates it).
    pub fn generate(index: u64, seed: u64, transport: TransportKind) -> SoakCase {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0050_A40F_F1EE_7000);
        let height = rng.random_range(12..=24usize);
        let width = rng.random_range(12..=24usize);
        let map_kind = [MapKind::Open, MapKind::Rooms, MapKind::Obstacles][rng.random_range(0..3)];
        let rows = largest_piece(&draw_map(&mut rng, map_kind, height, width));
        let robots = rng.random_range(3..=6u16);
        let move_ms = [10, 20][rng.random_range(0..2)];
        let free = rows.iter().map(|row| row.chars().filter(|c| *c == '.').count()).sum::<usize>();
        let last_iteration = ((free / usize::from(robots)) * 3 / 4).max(4) as u64;
        let count = rng.random_range(1..=3usize).min(usize::from(robots) - 1);
        let mut ranks: Vec<u16> = (0..robots).collect();
        ranks.shuffle(&mut rng);
        let faults = ranks
            .into_iter()
            .take(count)
            .map(|rank| {
                let kind = FaultKind::ALL[rng.random_range(0..FaultKind::ALL.len())];
                let freeze_ms = match kind {
                    FaultKind::ShortFreeze => rng.random_range(SHORT_FREEZE_MS),
                    FaultKind::LongFreeze => rng.random_range(LONG_FREEZE_MS),
                    _ => 0,
                };
                SoakFault { kind, rank: Rank(rank), iteration: rng.random_range(1..=last_iteration), freeze_ms }
            })
            .collect();
        SoakCase { index, seed, transport, map_kind, rows, robots, move_ms, faults }
    }

    /// The map as a Moving AI `.map` file's text.
    pub fn map_text(&self) -> anyhow::Result<String> {
        let rows: Vec<&str> = self.rows.iter().map(String::as_str).collect();
        Ok(world::Terrain::from_rows(&format!("soak-{}", self.seed), &rows)?.to_moving_ai())
    }

    /// The `orchestrator run` arguments of this case (after `run`), its map at `map`, its
    /// artifacts into `out`, bounded by `timeout_s`.
    pub fn run_args(&self, map: &Path, out: &Path, timeout_s: u64) -> Vec<String> {
        let mut args: Vec<String> = vec![
            "--map".into(),
            map.display().to_string(),
            "--robots".into(),
            self.robots.to_string(),
            "--seed".into(),
            self.seed.to_string(),
            "--move-ms".into(),
            self.move_ms.to_string(),
            "--transport".into(),
            self.transport.to_string(),
            "--timeout".into(),
            timeout_s.to_string(),
        ];
        for fault in &self.faults {
            let (flag, value) = fault.flag();
            args.extend([flag.to_owned(), value]);
        }
        args.extend(["--out".into(), out.display().to_string()]);
        args
    }

    /// The same settings as the flags of [`SoakCase::run_args`], which is what the soak runs:
    /// the replay command it prints is the run it made.
    pub fn overrides(&self, map: &Path, out: &Path, timeout_s: u64) -> Overrides {
        let mut flags = Overrides {
            map: Some(map.display().to_string()),
            robots: Some(self.robots),
            seed: Some(self.seed),
            move_ms: Some(self.move_ms),
            transport: Some(self.transport),
            timeout_s: Some(timeout_s),
            out: Some(PathBuf::from(out)),
            ..Overrides::default()
        };
        for fault in &self.faults {
            let (flag, value) = fault.flag();
            match flag {
                "--kill" => flags.kills.push(value),
                "--freeze" => flags.freezes.push(value),
                _ => flags.restarts.push(value),
            }
        }
        flags
    }

    /// A one-line description for the progress report.
    pub fn describe(&self) -> String {
        let faults: Vec<String> = self.faults.iter().map(|f| f.flag()).map(|(flag, value)| format!("{flag} {value}")).collect();
        format!(
            "{} {:?} {}x{}, {} robots, {} ms steps, {}",
            self.transport,
            self.map_kind,
            self.rows.len(),
            self.rows.first().map_or(0, String::len),
            self.robots,
            self.move_ms,
            faults.join(" ")
        )
    }
}

/// `rows` with every free cell outside the largest connected piece of free space blocked. A
/// robot placed in a pocket walled off from the rest would leave it beyond the others when it
/// dies, and the live host, which stops when every reachable cell is visited, would wait out
/// its timeout (the fault search's simulated host stops when every robot has concluded).
fn largest_piece(rows: &[String]) -> Vec<String> {
    let text: Vec<&str> = rows.iter().map(String::as_str).collect();
    let Ok(terrain) = world::Terrain::from_rows("soak", &text) else { return rows.to_vec() };
    let largest: std::collections::BTreeSet<coord::grid::Cell> =
        terrain.components().into_iter().next().unwrap_or_default().into_iter().collect();
    rows.iter()
        .enumerate()
        .map(|(row, line)| {
            line.chars()
                .enumerate()
                .map(|(col, c)| if c == '.' && !largest.contains(&coord::grid::Cell::new(row as u16, col as u16)) { '@' } else { c })
                .collect()
        })
        .collect()
}

/// Whether the free cells of `rows` form one connected space.
#[cfg(test)]
fn in_one_piece(rows: &[String]) -> bool {
    let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
    world::Terrain::from_rows("soak", &rows).is_ok_and(|terrain| terrain.components().len() == 1)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn a_case_is_a_function_of_its_seed_and_always_leaves_a_robot_untouched() {
        let mut kinds = std::collections::BTreeSet::new();
        for seed in 1..400 {
            let case = SoakCase::generate(0, seed, TransportKind::Iceoryx2);
            assert_eq!(case, SoakCase::generate(0, seed, TransportKind::Iceoryx2));
            assert!((3..=6).contains(&case.robots));
            assert!((1..=3).contains(&case.faults.len()));
            assert!(case.faults.len() < usize::from(case.robots), "seed {seed}");
            let ranks: std::collections::BTreeSet<Rank> = case.faults.iter().map(|f| f.rank).collect();
            assert_eq!(ranks.len(), case.faults.len(), "seed {seed}: a robot of its own for each fault");
            assert!(ranks.iter().all(|r| r.0 < case.robots));
            assert!(in_one_piece(&case.rows), "seed {seed}");
            assert!((12..=24).contains(&case.rows.len()));
            kinds.extend(case.faults.iter().map(|f| f.kind));
        }
        assert_eq!(kinds.len(), FaultKind::ALL.len(), "every kind is drawn");
    }

    /// The printed replay command parses to the very settings the soak ran with.
    #[test]
    fn the_replay_arguments_are_the_runs_settings() {
        for seed in [1, 2, 3, 7, 11] {
            let case = SoakCase::generate(0, seed, TransportKind::Tcp);
            let (map, out) = (Path::new("/tmp/soak/case.map"), Path::new("/tmp/soak/run"));
            let mut argv = vec!["orchestrator".to_owned(), "run".to_owned()];
            argv.extend(case.run_args(map, out, 60));
            let cli = crate::cli::Cli::try_parse_from(&argv).unwrap();
            let crate::cli::Command::Run { config: None, flags, .. } = cli.command else { panic!("not a run: {argv:?}") };
            let expected = case.overrides(map, out, 60);
            assert_eq!(format!("{flags:?}"), format!("{expected:?}"), "seed {seed}");
        }
    }
}
