//! `orchestrator soak`: repeated live runs with real faults (SIGKILLs, SIGSTOP/SIGCONT,
//! restarts), each checked for what a fleet on a real host must not do: hang, lose coverage, or
//! leave a process or an iceoryx2 resource behind (docs/reliability.md, "Soak runs").
//!
//! Each run is a [`case::SoakCase`] drawn from its seed, run in this process through the same
//! entry point as `orchestrator run` ([`crate::live::run_recorded`], with the settings resolved
//! from the very flags its replay command prints), within a hard wall-clock bound. Afterwards:
//! - *hung*: the run did not end by itself within the bound (the bound, or its own `--timeout`
//!   or iteration cap, ended it), or could not be run;
//! - *coverage lost*: free cells a surviving robot could reach were left unvisited, by the one
//!   rule of the fault search ([`world::Terrain::unvisited_within_reach`], with the survivors
//!   and visited cells read from trace.jsonl by [`sim_host::checks::visited_and_survivors`]);
//! - *processes left*: a process the run started (every pid it spawned, a restarted robot's old
//!   ones too) is still a child of this process, running or unreaped;
//! - *iceoryx2 files left*: a file in `/dev/shm` or `/tmp/iceoryx2` that is the run's by the
//!   attribution rule of [`leftovers`] (its pids, its fleet's service names).
//!
//! A failed run's output directory is kept and its replay command printed; a passing run's is
//! removed unless `--keep`. The report counts runs, faults by kind (drawn, and applied as
//! metrics.json lists them), robots left out, recoveries and their times (metrics.json's
//! `recovery_ms`), and each kind of failure.

pub mod case;
pub mod leftovers;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use coord::trace::TraceRecord;
use serde::Serialize;
use wire::transport::TransportKind;

use crate::config::ConfigFile;
use crate::live::{Footprint, Started};
use crate::metrics::Metrics;
use case::{FaultKind, SoakCase};
use leftovers::FleetFiles;

/// How long after its own `--timeout` a run may take to stop before it counts as hung and is
/// abandoned (start-up, the orderly stop and the artifacts come on top of the mission's time).
const STOP_ALLOWANCE: Duration = Duration::from_secs(45);
/// How long the processes and iceoryx2 files of a finished run get to go.
const GONE_WITHIN: Duration = Duration::from_secs(5);

/// Which transports the runs use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SoakTransport {
    /// iceoryx2 shared memory.
    Iceoryx2,
    /// TCP on loopback.
    Tcp,
    /// Alternately: even runs on iceoryx2, odd ones over TCP.
    Both,
}

impl SoakTransport {
    /// The transport of run `index`.
    pub fn of_run(self, index: u64) -> TransportKind {
        match self {
            SoakTransport::Iceoryx2 => TransportKind::Iceoryx2,
            SoakTransport::Tcp => TransportKind::Tcp,
            SoakTransport::Both if index.is_multiple_of(2) => TransportKind::Iceoryx2,
            SoakTransport::Both => TransportKind::Tcp,
        }
    }
}

/// `soak` flags.
#[derive(Debug, Clone, clap::Args)]
pub struct SoakFlags {
    /// How many live runs.
    #[arg(long)]
    pub runs: u64,
    /// The first run's seed; run K has seed SEED + K, from which its case is drawn.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The transport of the runs (`both`: alternately iceoryx2 and TCP).
    #[arg(long, value_enum, default_value_t = SoakTransport::Iceoryx2)]
    pub transport: SoakTransport,
    /// Where the runs' output directories go (default runs/soak); failed runs' are kept.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Keep every run's output directory, not only the failed ones'.
    #[arg(long)]
    pub keep: bool,
    /// Each run's `--timeout` in seconds; a run not ended by itself STOP_ALLOWANCE (45 s)
    /// after it is abandoned and counted as hung.
    #[arg(long = "run-timeout", value_name = "SECONDS", default_value_t = 60)]
    pub run_timeout_s: u64,
    /// Print one JSON object (the report) instead of the text report; progress goes to stderr.
    #[arg(long)]
    pub json: bool,
}

/// Bad `soak` input (exit 2).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SoakError {
    /// `--runs 0`.
    #[error("--runs 0 runs nothing; give at least 1")]
    NoRuns,
    /// `--run-timeout 0`.
    #[error("--run-timeout 0 leaves a run no time; give at least 1 second")]
    NoTime,
}

/// One run as the report lists it.
#[derive(Debug, Clone, Serialize)]
pub struct RunRecord {
    /// Its place in the soak, from 0.
    pub index: u64,
    /// Its seed.
    pub seed: u64,
    /// Its transport.
    pub transport: String,
    /// The map, team and faults.
    pub case: String,
    /// The kinds of the faults drawn.
    pub faults: Vec<String>,
    /// Its output directory (removed after a passing run unless `--keep`).
    pub dir: PathBuf,
    /// Whether `dir` is still there.
    pub kept: bool,
    /// How the run ended (metrics.json's `end_reason`; `abandoned` past the bound, `error` if it
    /// could not run).
    pub end_reason: String,
    /// Wall-clock seconds the run took.
    pub seconds: f64,
    /// What the run started.
    pub started: Started,
    /// Reachable cells left unvisited by the survivors (none if the trace could not be read).
    pub unvisited_within_reach: Option<usize>,
    /// Processes it started still left.
    pub processes_left: Vec<u32>,
    /// Its iceoryx2 files still left.
    pub files_left: Vec<PathBuf>,
    /// Its iceoryx2 files the same rule found while it ran (0 over TCP): the leak check's own
    /// check.
    pub files_seen_while_running: usize,
    /// Faults applied, by kind (metrics.json's `faults`).
    pub applied: BTreeMap<String, u64>,
    /// metrics.json's `recovery_ms`.
    pub recovery_ms: Vec<Option<u64>>,
    /// Robots left out (metrics.json's `excluded`).
    pub excluded: u64,
    /// What went wrong; empty for a run that passed.
    pub problems: Vec<String>,
    /// The command that replays it.
    pub replay: String,
}

/// Recoveries across the soak.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Recoveries {
    /// Failures the ring recovered from, with a time.
    pub count: u64,
    /// Failures without a recovery time (the run ended first, or it needed none).
    pub unmeasured: u64,
    /// Mean time, ms.
    pub mean_ms: Option<f64>,
    /// Median, ms.
    pub median_ms: Option<u64>,
    /// Longest, ms.
    pub max_ms: Option<u64>,
}

/// The report (`--json`: one object).
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// Runs made.
    pub runs: u64,
    /// Of those, passed.
    pub passed: u64,
    /// Of those, failed (any problem).
    pub failed: u64,
    /// Runs by transport.
    pub transports: BTreeMap<String, u64>,
    /// Faults drawn, by kind.
    pub faults: BTreeMap<String, u64>,
    /// Faults applied, by kind, as metrics.json lists them.
    pub applied: BTreeMap<String, u64>,
    /// Robots left out by the others (a long freeze, or a stall taken for one).
    pub excluded: u64,
    /// Recoveries and their times.
    pub recoveries: Recoveries,
    /// Runs that did not end by themselves within their bound (or could not run).
    pub hangs: u64,
    /// Runs that left reachable cells unvisited.
    pub coverage_losses: u64,
    /// Processes left, over all runs.
    pub leaked_processes: u64,
    /// iceoryx2 files left, over all runs.
    pub leaked_shm_files: u64,
    /// The first seed.
    pub first_seed: u64,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Every run.
    pub run_records: Vec<RunRecord>,
}

/// Runs the soak and reports it; exit 1 if any run failed.
pub fn execute(flags: &SoakFlags) -> anyhow::Result<ExitCode> {
    if flags.runs == 0 {
        return Err(SoakError::NoRuns.into());
    }
    if flags.run_timeout_s == 0 {
        return Err(SoakError::NoTime.into());
    }
    let out = flags.out.clone().unwrap_or_else(|| PathBuf::from("runs/soak"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let out = out.canonicalize().with_context(|| format!("resolving {}", out.display()))?;
    let started = Instant::now();
    let mut records = Vec::new();
    for index in 0..flags.runs {
        let seed = flags.seed.wrapping_add(index);
        let case = SoakCase::generate(index, seed, flags.transport.of_run(index));
        let record = run_case(&case, &out, flags)?;
        let line = format!(
            "soak run {}/{} seed {seed} ({}): {} in {:.1} s{}",
            index + 1,
            flags.runs,
            record.case,
            if record.problems.is_empty() { "ok" } else { "FAILED" },
            record.seconds,
            if record.problems.is_empty() { String::new() } else { format!(": {}", record.problems.join("; ")) }
        );
        if flags.json {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
        if !record.problems.is_empty() {
            eprintln!("orchestrator: replay with: {}", record.replay);
        }
        records.push(record);
    }
    let report = summarise(records, flags.seed, started.elapsed().as_secs_f64());
    if flags.json {
        println!("{}", serde_json::to_string(&report).context("printing the report")?);
    } else {
        print_report(&report);
    }
    Ok(if report.failed == 0 { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

/// Runs one case live and checks what it left.
fn run_case(case: &SoakCase, out: &Path, flags: &SoakFlags) -> anyhow::Result<RunRecord> {
    let dir = out.join(format!("run-{:04}-seed-{}-{}", case.index, case.seed, case.transport));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).with_context(|| format!("removing an earlier soak's {}", dir.display()))?;
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    // Not `map.map`, which is one of the run's own artifacts.
    let map = dir.join("case.map");
    std::fs::write(&map, case.map_text()?).with_context(|| format!("writing {}", map.display()))?;
    let run_dir = dir.join("run");
    let mut replay_args = vec!["orchestrator".to_owned(), "run".to_owned()];
    replay_args.extend(case.run_args(&map, &dir.join("replay"), flags.run_timeout_s));
    let replay = replay_args.iter().map(|a| crate::cli::shell_quote(a)).collect::<Vec<_>>().join(" ");
    let (resolved, terrain) = crate::cli::resolve_placed(
        ConfigFile::default(),
        &case.overrides(&map, &run_dir, flags.run_timeout_s),
        Path::new("."),
        "runs/soak",
    )?;
    crate::command_line::replace_out_dir(&resolved.out, None)?;
    crate::metrics::write_resolved(&resolved.out, &resolved)?;

    let mut fleet_files = FleetFiles { before: leftovers::iceoryx2_files(), ..FleetFiles::default() };
    let footprint = Footprint::default();
    let bound = Duration::from_secs(flags.run_timeout_s) + STOP_ALLOWANCE;
    let began = Instant::now();
    let running = std::sync::atomic::AtomicBool::new(true);
    let (outcome, files_seen_while_running) = std::thread::scope(|scope| {
        let probe = scope.spawn(|| files_of_the_running_fleet(&footprint, &fleet_files.before, &running));
        let outcome = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().map(|runtime| {
            let outcome = runtime
                .block_on(async { tokio::time::timeout(bound, crate::live::run_recorded(&resolved, true, None, footprint.clone())).await });
            // Lets the run's last tasks (an iceoryx2 cleanup, the reaping of children an
            // abandoned run dropped) finish.
            runtime.shutdown_timeout(GONE_WITHIN);
            outcome
        });
        running.store(false, std::sync::atomic::Ordering::Relaxed);
        (outcome, probe.join().unwrap_or(0))
    });
    let outcome = outcome.context("starting the async runtime")?;
    let seconds = began.elapsed().as_secs_f64();
    let started = footprint.started();

    let mut problems = Vec::new();
    let metrics: Option<Metrics> = match outcome {
        Err(_) => {
            problems.push(format!("hung: not ended within {} s, abandoned", bound.as_secs()));
            None
        }
        Ok(Err(error)) => {
            problems.push(format!("hung: could not run: {error:#}"));
            None
        }
        Ok(Ok(metrics)) => Some(metrics),
    };
    let end_reason = match (&metrics, problems.first()) {
        (Some(metrics), _) => metrics.end_reason.clone(),
        (None, Some(problem)) if problem.contains("abandoned") => "abandoned".to_owned(),
        (None, _) => "error".to_owned(),
    };
    if let Some(metrics) = &metrics {
        if matches!(metrics.end_reason.as_str(), "timeout" | "max_iterations" | "interrupted") {
            problems.push(format!("hung: ended by {} with {} cells unvisited", metrics.end_reason, metrics.cells_unvisited));
        }
    }
    let unvisited_within_reach = match metrics.as_ref().map(|_| read_trace(&run_dir)) {
        Some(Ok(trace)) => {
            let (visited, survivors) = sim_host::checks::visited_and_survivors(&resolved.start_cells(), &trace);
            let left = terrain.unvisited_within_reach(survivors, |cell| visited.contains(&cell));
            if left > 0 {
                problems.push(format!("coverage lost: {left} cells a surviving robot could reach were never visited"));
            }
            Some(left)
        }
        Some(Err(error)) => {
            problems.push(format!("coverage unknown: {error:#}"));
            None
        }
        None => None,
    };
    let processes_left = leftovers::children_left(&started.pids, GONE_WITHIN);
    if !processes_left.is_empty() {
        problems.push(format!("processes left: {processes_left:?}"));
    }
    fleet_files.pids = started.pids.iter().copied().chain([std::process::id()]).collect();
    fleet_files.fleet = started.iceoryx2_fleet.clone();
    let files_left = fleet_files.left_after(GONE_WITHIN);
    if !files_left.is_empty() {
        problems.push(format!(
            "{} iceoryx2 files left: {}",
            files_left.len(),
            files_left.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" ")
        ));
    }
    let mut applied = BTreeMap::new();
    for fault in metrics.iter().flat_map(|m| &m.faults) {
        let kind = if fault.holding_token == Some(true) { format!("{}_holding_token", fault.kind) } else { fault.kind.clone() };
        *applied.entry(kind).or_insert(0) += 1;
    }
    let kept = !problems.is_empty() || flags.keep;
    if !kept {
        std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    Ok(RunRecord {
        index: case.index,
        seed: case.seed,
        transport: case.transport.to_string(),
        case: case.describe(),
        faults: case.faults.iter().map(|f| f.kind.name().to_owned()).collect(),
        dir,
        kept,
        end_reason,
        seconds,
        started,
        unvisited_within_reach,
        processes_left,
        files_left,
        files_seen_while_running,
        applied,
        recovery_ms: metrics.as_ref().map(|m| m.recovery_ms.clone()).unwrap_or_default(),
        excluded: metrics.as_ref().map_or(0, |m| m.excluded.len() as u64),
        problems,
        replay,
    })
}

/// How many iceoryx2 files the attribution rule finds of the fleet while it runs (looked for
/// every 300 ms until some are found or the run ends): a check that the rule that finds none
/// left afterwards would have found them.
fn files_of_the_running_fleet(
    footprint: &Footprint,
    before: &std::collections::BTreeSet<PathBuf>,
    running: &std::sync::atomic::AtomicBool,
) -> usize {
    while running.load(std::sync::atomic::Ordering::Relaxed) {
        let started = footprint.started();
        if started.iceoryx2_fleet.is_some() && started.pids.len() > 1 {
            let files = FleetFiles {
                before: before.clone(),
                pids: started.pids.iter().copied().chain([std::process::id()]).collect(),
                fleet: started.iceoryx2_fleet,
            };
            let found = files.now().len();
            if found > 0 {
                return found;
            }
        }
        std::thread::sleep(Duration::from_millis(300));
    }
    0
}

fn read_trace(dir: &Path) -> anyhow::Result<Vec<TraceRecord>> {
    let path = dir.join("trace.jsonl");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .filter(|line| !line.trim().is_empty())
        .map(|line| serde_json::from_str(line).with_context(|| format!("a line of {}: {line}", path.display())))
        .collect()
}

/// The report of `records`.
pub fn summarise(records: Vec<RunRecord>, first_seed: u64, seconds: f64) -> SoakReport {
    let mut transports = BTreeMap::new();
    let mut faults: BTreeMap<String, u64> = FaultKind::ALL.iter().map(|k| (k.name().to_owned(), 0)).collect();
    let mut applied = BTreeMap::new();
    let mut times = Vec::new();
    let mut unmeasured = 0;
    for record in &records {
        *transports.entry(record.transport.clone()).or_insert(0) += 1;
        for (kind, n) in &record.applied {
            *applied.entry(kind.clone()).or_insert(0) += n;
        }
        for time in &record.recovery_ms {
            match time {
                Some(ms) => times.push(*ms),
                None => unmeasured += 1,
            }
        }
    }
    for fault in records.iter().flat_map(|r| &r.faults) {
        *faults.entry(fault.clone()).or_insert(0) += 1;
    }
    times.sort_unstable();
    let recoveries = Recoveries {
        count: times.len() as u64,
        unmeasured,
        mean_ms: (!times.is_empty()).then(|| times.iter().sum::<u64>() as f64 / times.len() as f64),
        median_ms: times.get(times.len() / 2).copied(),
        max_ms: times.last().copied(),
    };
    let count = |problem: &str| records.iter().filter(|r| r.problems.iter().any(|p| p.starts_with(problem))).count() as u64;
    SoakReport {
        runs: records.len() as u64,
        passed: records.iter().filter(|r| r.problems.is_empty()).count() as u64,
        failed: records.iter().filter(|r| !r.problems.is_empty()).count() as u64,
        transports,
        faults,
        applied,
        excluded: records.iter().map(|r| r.excluded).sum(),
        recoveries,
        hangs: count("hung"),
        coverage_losses: count("coverage"),
        leaked_processes: records.iter().map(|r| r.processes_left.len() as u64).sum(),
        leaked_shm_files: records.iter().map(|r| r.files_left.len() as u64).sum(),
        first_seed,
        seconds,
        run_records: records,
    }
}

fn print_report(report: &SoakReport) {
    println!(
        "soak: {} live runs in {:.0} s from seed {} ({}): {} passed, {} failed",
        report.runs,
        report.seconds,
        report.first_seed,
        report.transports.iter().map(|(t, n)| format!("{n} on {t}")).collect::<Vec<_>>().join(", "),
        report.passed,
        report.failed
    );
    let join = |map: &BTreeMap<String, u64>| map.iter().map(|(k, v)| format!("{k} {v}")).collect::<Vec<_>>().join(", ");
    println!("faults drawn: {}", join(&report.faults));
    println!("faults applied: {}; robots left out: {}", join(&report.applied), report.excluded);
    let r = &report.recoveries;
    match (r.mean_ms, r.median_ms, r.max_ms) {
        (Some(mean), Some(median), Some(max)) => println!(
            "recoveries: {} (mean {mean:.0} ms, median {median} ms, max {max} ms); {} failures without a recovery time",
            r.count, r.unmeasured
        ),
        _ => println!("recoveries: none measured; {} failures without a recovery time", r.unmeasured),
    }
    println!(
        "hangs: {}; coverage losses: {}; processes left: {}; iceoryx2 files left: {}",
        report.hangs, report.coverage_losses, report.leaked_processes, report.leaked_shm_files
    );
    for record in report.run_records.iter().filter(|r| !r.problems.is_empty()) {
        println!(
            "  run {} seed {}: {}\n    kept in {}\n    replay: {}",
            record.index,
            record.seed,
            record.problems.join("; "),
            record.dir.display(),
            record.replay
        );
    }
}
