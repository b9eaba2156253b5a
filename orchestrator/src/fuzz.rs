//! `orchestrator fuzz-faults`: the deterministic fault search (`sim_host::search`) run for a
//! wall-clock budget on every core, FAST alone or with the other coverage algorithms
//! (`--algorithms`), with each violation written out as a config and a map that
//! `orchestrator simulate` replays exactly (docs/reliability.md).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::Context;
use coord::coverage::node::Algorithm;
use serde::Serialize;
use sim_host::formation::RemovalTime;
use sim_host::formation_search::{run_formation_case, FormationCase, FormationCaseResult};
use sim_host::search::{run_case, SearchCase, SearchSummary};

use crate::config::{ConfigFile, FaultsFile, TimingFile};

/// `fuzz-faults` flags.
#[derive(Debug, Clone, clap::Args)]
pub struct FuzzFlags {
    /// Wall-clock budget in minutes.
    #[arg(long, default_value_t = 1.0)]
    pub minutes: f64,
    /// The first seed; runs take seeds SEED, SEED + 1, ...
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this many runs even if time is left.
    #[arg(long)]
    pub runs: Option<u64>,
    /// Print one JSON object `{runs, faults, violations}` instead of the text report.
    #[arg(long)]
    pub json: bool,
    /// Where the replay configs of violations go (default runs/fuzz-faults).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads (default: available cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// The coverage algorithms searched: `fast` (the default), `all`, or a comma-separated
    /// list (`fast,cac,bsa-cmi`). Each seed is run by each of them in turn.
    #[arg(long, default_value = "fast")]
    pub algorithms: String,
    /// `coverage` (the default) or `formation`: the seeded formation search of STATE and DK
    /// (`sim_host::formation_search`; `--algorithms` does not apply, each case draws its own).
    #[arg(long, default_value = "coverage")]
    pub mission: String,
}

/// The algorithms of `--algorithms`: `all`, or names separated by commas, each once.
pub fn parse_algorithms(text: &str) -> anyhow::Result<Vec<Algorithm>> {
    if text.trim() == "all" {
        return Ok(Algorithm::ALL.to_vec());
    }
    let mut algorithms = Vec::new();
    for name in text.split(',').map(str::trim) {
        let Some(algorithm) = Algorithm::parse(name) else {
            let known: Vec<&str> = Algorithm::ALL.iter().map(|a| a.name()).collect();
            anyhow::bail!("--algorithms {text:?}: unknown coverage algorithm {name:?} (expected all, or some of {})", known.join(", "));
        };
        if !algorithms.contains(&algorithm) {
            algorithms.push(algorithm);
        }
    }
    Ok(algorithms)
}

/// One violation as `--json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct ViolationReport {
    /// The case's seed.
    pub seed: u64,
    /// The coverage algorithm of the case.
    pub algorithm: String,
    /// The invariant broken.
    pub invariant: String,
    /// What happened.
    pub detail: String,
    /// The command that replays it exactly.
    pub replay: String,
}

/// The `--json` object.
#[derive(Debug, Clone, Serialize)]
pub struct FuzzReport {
    /// Runs made.
    pub runs: u64,
    /// Faults applied, by kind.
    pub faults: BTreeMap<String, u64>,
    /// Every violation found.
    pub violations: Vec<ViolationReport>,
    /// The first seed.
    pub first_seed: u64,
    /// The algorithms searched, each seed run by each.
    pub algorithms: Vec<String>,
    /// Wall-clock seconds spent.
    pub seconds: f64,
}

/// Runs the search and reports it; exit 1 if any invariant broke.
pub fn execute(flags: &FuzzFlags) -> anyhow::Result<ExitCode> {
    if !(flags.minutes.is_finite() && flags.minutes > 0.0) {
        anyhow::bail!("--minutes {}: expected a positive number", flags.minutes);
    }
    match flags.mission.as_str() {
        "coverage" => {}
        "formation" => return execute_formation(flags),
        other => anyhow::bail!("--mission {other:?}: expected coverage or formation"),
    }
    let algorithms = parse_algorithms(&flags.algorithms)?;
    let out = flags.out.clone().unwrap_or_else(|| PathBuf::from("runs/fuzz-faults"));
    let jobs = jobs_of(flags);
    let summary = Mutex::new(SearchSummary::default());
    let seconds = run_within_budget(flags, jobs, |index| {
        // Run `index` is seed SEED + index / k with the (index mod k)-th algorithm.
        let per_seed = algorithms.len() as u64;
        let seed = flags.seed.wrapping_add(index / per_seed);
        let result = run_case(&SearchCase::generate_for(seed, algorithms[(index % per_seed) as usize]));
        summary.lock().map(|mut summary| summary.add(result)).is_ok()
    });
    let mut summary = summary.into_inner().map_err(|_| anyhow::anyhow!("a search thread panicked"))?;
    let position = |a: Algorithm| algorithms.iter().position(|b| *b == a);
    summary.failures.sort_by_key(|f| (f.case.seed, position(f.case.algorithm)));
    let mut violations = Vec::new();
    for failure in &summary.failures {
        let dir = out.join(case_dir_name(&failure.case));
        let config = write_case(&failure.case, &dir)?;
        for violation in &failure.violations {
            violations.push(ViolationReport {
                seed: failure.case.seed,
                algorithm: failure.case.algorithm.name().to_owned(),
                invariant: violation.invariant.to_owned(),
                detail: violation.detail.clone(),
                replay: format!("orchestrator simulate {}", crate::cli::shell_quote(&config.display().to_string())),
            });
        }
    }
    let report = FuzzReport {
        runs: summary.runs,
        faults: summary.faults.iter().map(|(k, v)| ((*k).to_owned(), *v)).collect(),
        violations,
        first_seed: flags.seed,
        algorithms: algorithms.iter().map(|a| a.name().to_owned()).collect(),
        seconds,
    };
    print_report(&report, flags, jobs)
}

/// Prints `report` as `--json` or text; exit 1 if it has a violation.
fn print_report(report: &FuzzReport, flags: &FuzzFlags, jobs: usize) -> anyhow::Result<ExitCode> {
    if flags.json {
        println!("{}", serde_json::to_string(report).context("printing the report")?);
    } else {
        println!(
            "fuzz-faults: {} runs of {} in {:.1} s from seed {} ({:.0} runs/minute) on {jobs} threads",
            report.runs,
            report.algorithms.join(", "),
            report.seconds,
            flags.seed,
            report.runs as f64 / (report.seconds / 60.0).max(1e-9)
        );
        let faults: Vec<String> = report.faults.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!("faults applied: {}", if faults.is_empty() { "none".to_owned() } else { faults.join(", ") });
        println!("violations: {}", report.violations.len());
        for violation in &report.violations {
            println!(
                "  seed {} {} {}: {}\n    replay: {}",
                violation.seed, violation.algorithm, violation.invariant, violation.detail, violation.replay
            );
        }
    }
    Ok(if report.violations.is_empty() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

/// The worker threads `--jobs` asks for (default: the available cores).
fn jobs_of(flags: &FuzzFlags) -> usize {
    flags.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)).max(1)
}

/// Runs `run(index)` for the indices 0, 1, ... on `jobs` threads, each index once, until the
/// wall-clock budget (`--minutes`, checked between runs) or `--runs` is spent, or a run returns
/// false; the seconds it took.
fn run_within_budget(flags: &FuzzFlags, jobs: usize, run: impl Fn(u64) -> bool + Sync) -> f64 {
    let started = Instant::now();
    let deadline = started + Duration::from_secs_f64(flags.minutes * 60.0);
    let next = AtomicU64::new(0);
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                if Instant::now() >= deadline {
                    break;
                }
                let index = next.fetch_add(1, Ordering::Relaxed);
                if flags.runs.is_some_and(|runs| index >= runs) || !run(index) {
                    break;
                }
            });
        }
    });
    started.elapsed().as_secs_f64()
}

/// `--mission formation`: the formation search for the budget, each violation with the
/// `orchestrator simulate` command that replays it.
fn execute_formation(flags: &FuzzFlags) -> anyhow::Result<ExitCode> {
    let jobs = jobs_of(flags);
    let results = Mutex::new((0u64, 0u64, Vec::<FormationCaseResult>::new()));
    let seconds = run_within_budget(flags, jobs, |index| {
        let result = run_formation_case(&FormationCase::generate(flags.seed.wrapping_add(index)));
        let Ok(mut results) = results.lock() else { return false };
        results.0 += 1;
        results.1 += result.removed as u64;
        if !result.violations.is_empty() {
            results.2.push(result);
        }
        true
    });
    let (runs, removals, mut failures) = results.into_inner().map_err(|_| anyhow::anyhow!("a search thread panicked"))?;
    failures.sort_by_key(|f| f.case.seed);
    let violations = failures
        .iter()
        .flat_map(|failure| {
            failure.violations.iter().map(|violation| ViolationReport {
                seed: failure.case.seed,
                algorithm: failure.case.algorithm.name().to_owned(),
                invariant: violation.invariant.to_owned(),
                detail: violation.detail.clone(),
                replay: formation_replay(&failure.case),
            })
        })
        .collect();
    let report = FuzzReport {
        runs,
        faults: [("removal".to_owned(), removals)].into_iter().collect(),
        violations,
        first_seed: flags.seed,
        algorithms: vec!["state".to_owned(), "dk".to_owned()],
        seconds,
    };
    print_report(&report, flags, jobs)
}

/// The `orchestrator simulate` command that runs `case` exactly: its placement is drawn from its
/// seed as the search drew it, and its removals are `--kill` faults.
pub fn formation_replay(case: &FormationCase) -> String {
    let mut command = format!(
        "orchestrator simulate --mission formation --algorithm {} --activation-probability {} --robots {} --placement {} --diameter {} --seed {}",
        case.algorithm.name(),
        case.activation_probability,
        case.robots,
        case.placement.name(),
        case.diameter_m,
        case.seed
    );
    for removal in &case.removals {
        let when = match removal.when {
            RemovalTime::AfterConvergence => "converged".to_owned(),
            RemovalTime::AtSecond(s) => sim_host::Moment::WorldMs((s * 1000.0).round() as u64).to_string(),
        };
        command.push_str(&format!(" --kill {}@{when}", removal.robot));
    }
    command
}

/// Where a violation's case is written under `--out`: `seed-N` for FAST (as before other
/// algorithms were searched), `seed-N-ALGORITHM` for the others.
pub fn case_dir_name(case: &SearchCase) -> String {
    match case.algorithm {
        Algorithm::Fast => format!("seed-{}", case.seed),
        other => format!("seed-{}-{}", case.seed, other.name()),
    }
}

/// Writes `case` as `DIR/map.map` and `DIR/case.toml`, a config `orchestrator simulate` replays
/// bit for bit (with `[faults] check_invariants`); returns the config's path.
pub fn write_case(case: &SearchCase, dir: &Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let terrain = case.terrain()?;
    std::fs::write(dir.join("map.map"), terrain.to_moving_ai()).with_context(|| format!("writing {}/map.map", dir.display()))?;
    let path = dir.join("case.toml");
    let text = format!(
        "# fuzz-faults case {} ({:?} map): replay with `orchestrator simulate {}`\n{}",
        case.seed,
        case.map_kind,
        path.display(),
        case_config(case)?
    );
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The config of `case`, its map at `map.map` beside it.
pub fn case_config(case: &SearchCase) -> anyhow::Result<String> {
    let kill_at: Vec<String> =
        case.faults.timed_kills.iter().map(|k| format!("{}@{}", k.rank, sim_host::Moment::WorldMs(k.at_ms))).collect();
    let freeze: Vec<String> = case
        .faults
        .freezes
        .iter()
        .map(|f| format!("{}@{}{}+{}", f.rank, f.at, if f.while_holding_token { ":token" } else { "" }, f.duration_ms))
        .collect();
    let restart: Vec<String> = case.faults.restarts.iter().map(|r| format!("{}@{}", r.rank, r.at)).collect();
    let file = ConfigFile {
        algorithm: Some(case.algorithm.name().to_owned()),
        map: Some("map.map".into()),
        robots: Some(case.starts.len() as u16),
        seed: Some(case.seed),
        starts: Some(case.starts.iter().map(|c| [c.row, c.col]).collect()),
        max_iterations: Some(case.max_iterations),
        timeout_s: Some(case.max_virtual_ms / 1000),
        timing: Some(TimingFile {
            move_ms: Some(case.move_ms),
            token_hold_ms: Some(case.token_hold_ms),
            message_latency_ms: Some(case.message_latency_ms),
            scheduling_slack_ms: Some(case.slack_ms as f64),
            ..TimingFile::default()
        }),
        faults: Some(FaultsFile {
            kill: (!case.faults.kills.is_empty()).then(|| case.faults.kills.clone()),
            kill_every: case.faults.every.map(|every| every.iterations),
            kill_at: (!kill_at.is_empty()).then_some(kill_at),
            freeze: (!freeze.is_empty()).then_some(freeze),
            restart: (!restart.is_empty()).then_some(restart),
            network: (!case.network.is_empty()).then(|| case.network.clone()),
            check_invariants: Some(true),
            death_notice_ms: case.death_notice_ms,
        }),
        ..ConfigFile::default()
    };
    toml::to_string(&file).context("writing the case's config")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn algorithms_are_all_or_a_list_of_known_names() {
        assert_eq!(parse_algorithms("fast").unwrap(), vec![Algorithm::Fast]);
        assert_eq!(parse_algorithms("all").unwrap(), Algorithm::ALL.to_vec());
        assert_eq!(parse_algorithms("cac, bsa-cmi,cac").unwrap(), vec![Algorithm::Cac, Algorithm::BsaCmi]);
        let error = parse_algorithms("fast,state").unwrap_err().to_string();
        assert!(error.contains("unknown coverage algorithm \"state\""), "{error}");
    }

    use clap::Parser;

    /// A formation case's replay command, parsed and resolved as `orchestrator simulate` does,
    /// runs the very run the search made.
    #[test]
    fn a_formation_case_replays_exactly_through_simulate() {
        let timed = |c: &FormationCase| c.removals.iter().any(|r| matches!(r.when, RemovalTime::AtSecond(_)));
        let converged = |c: &FormationCase| c.removals.iter().any(|r| r.when == RemovalTime::AfterConvergence);
        let small = |c: &FormationCase| c.robots <= 10;
        let cases: Vec<FormationCase> = [
            (1..)
                .map(FormationCase::generate)
                .find(|c| small(c) && timed(c) && c.algorithm == coord::formation::node::FormationAlgorithm::State),
            (1..)
                .map(FormationCase::generate)
                .find(|c| small(c) && converged(c) && c.algorithm == coord::formation::node::FormationAlgorithm::Dk),
        ]
        .into_iter()
        .flatten()
        .collect();
        assert_eq!(cases.len(), 2);
        for case in cases {
            let replay = formation_replay(&case);
            let cli = crate::cli::Cli::try_parse_from(replay.split_whitespace()).unwrap();
            let crate::cli::Command::Simulate { flags, .. } = cli.command else { panic!("{replay}: not a simulate command") };
            let resolved =
                crate::formation::config::resolve(crate::config::ConfigFile::default(), &flags, std::path::Path::new("."), "o").unwrap();
            let (_, replayed) = crate::formation::simulate(&resolved, false).unwrap();
            let direct = sim_host::formation::simulate_formation(&case.setup().unwrap()).unwrap();
            assert_eq!(
                format!("{:?}", (replayed.end, &replayed.spans, &replayed.removed, &replayed.final_positions)),
                format!("{:?}", (direct.end, &direct.spans, &direct.removed, &direct.final_positions)),
                "{replay}"
            );
            assert!(!direct.removed.is_empty(), "{replay}: nothing was removed");
        }
    }

    /// A case written out and read back through the config resolves to the very run the search
    /// made: same trace, same invariants.
    #[test]
    fn a_written_case_replays_exactly_through_simulate() {
        let dir = std::env::temp_dir().join(format!("fuzz-replay-{}", std::process::id()));
        // Three seeds, and the first with a loss window and the first with a cut.
        let first = |has: fn(&coord::host::network::NetworkWindow) -> bool| {
            (1..).find(|seed| SearchCase::generate(*seed).network.windows.iter().any(has)).unwrap()
        };
        let fast = [3, 17, 29, first(|w| w.loss > 0.0), first(|w| !w.cut.is_empty())].map(|seed| (seed, Algorithm::Fast));
        let others = Algorithm::ALL.into_iter().filter(|a| *a != Algorithm::Fast).zip([3, 5, 7, 9, 11, 13, 17]);
        for (seed, algorithm) in fast.into_iter().chain(others.map(|(a, seed)| (seed, a))) {
            let case = SearchCase::generate_for(seed, algorithm);
            let dir = dir.join(case_dir_name(&case));
            let config = write_case(&case, &dir).unwrap();
            let file = crate::config::read_file(&config).unwrap();
            let resolved = crate::config::resolve(file, &crate::config::Overrides::default(), &dir, "o").unwrap();
            assert!(resolved.check_invariants);
            let terrain = crate::maps::load(&resolved.map, resolved.cell_size).unwrap();
            let (_, trace, violations) = crate::simulate::simulate_checked(&resolved, terrain).unwrap();
            let direct = sim_host::simulate(&case.setup().unwrap()).unwrap();
            assert_eq!(trace, direct.trace, "seed {seed} {algorithm}");
            assert_eq!(violations, sim_host::search::check_outcome(case.starts.len(), &direct), "seed {seed} {algorithm}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
