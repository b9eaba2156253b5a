//! `orchestrator verify DIR`: recompute a coverage run's `metrics.json` from what the run left
//! in DIR (`trace.jsonl`, `config.resolved.toml`, and the map: `map.map` of a live run, else the
//! map the config names) and report every field that differs.
//!
//! The recomputation is the hosts' own: the trace's steps are replayed into a fresh
//! [`world::World`] (which recounts the free cells, the visits, the moves and the redundant
//! moves, and checks that every step is one the world allows and that each `moved` record's
//! `redundant` flag is the world's), every record is folded into a [`TraceTally`], and
//! [`metrics::assemble`] builds the metrics object as the host did at the end of the run.
//!
//! A few fields are not in the trace and are taken from metrics.json as recorded ([`SKIPPED`]):
//! the wall clock (`wall_ms`, `mission_ms`, live the measured `hop_ms` and `token_transport`,
//! read off the frames' stamps), which host and
//! transport ran it (`host`, `transport`), why a run that did not complete ended
//! (`end_reason`; a completed run must say `completed`), the network windows of `faults` (the
//! simulated host's delivery, not a trace record), and, for a run that did not complete with an
//! algorithm counted by the world's step clock, `iterations` (the clock's last iteration is not
//! a record), and for a live run stopped while paused, `paused_ms` (the last pause's length is
//! not a record; otherwise `paused_ms` is the sum of the `resumed` records). τ1 and τ2 (`token_timeout_ms`, `beacon_timeout_ms`) are recomputed from the
//! config and the hop time (recorded `hop_ms` live, the configured latency simulated).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use coord::coverage::fast::FastEvent;
use coord::coverage::node::Algorithm;
use coord::trace::{HostEvent, TraceEvent, TraceLevel, TraceRecord};
use serde_json::Value;
use world::World;

use crate::config::Resolved;
use crate::metrics::{self, Metrics, RunOutcome, TraceTally};

/// The metrics.json fields taken as recorded rather than recomputed (see the module doc).
pub const SKIPPED: [&str; 6] = ["wall_ms", "mission_ms", "hop_ms", "host", "transport", "token_transport"];

/// Why DIR cannot be verified: bad input, exit 2.
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    /// DIR is not a directory.
    #[error("{0} is not a run directory")]
    NoDirectory(PathBuf),
    /// A file the run should have written is missing.
    #[error("{path} is missing: {what}")]
    Missing {
        /// The file.
        path: PathBuf,
        /// What it is for.
        what: &'static str,
    },
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A file is not what the run writes.
    #[error("{path}: {detail}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the line where there is one.
        detail: String,
    },
    /// The run is not of the coverage mission.
    #[error("verify recomputes coverage runs only; {0} is a {1} run")]
    NotCoverage(PathBuf, String),
    /// The trace was written at a level that leaves out what the metrics need.
    #[error("{0} was written with --trace {1}, which leaves out the steps the metrics are computed from; verify needs --trace full")]
    TraceLevel(PathBuf, &'static str),
    /// The map could not be loaded.
    #[error("cannot load the run's map {map}: {detail}")]
    Map {
        /// The map as named.
        map: String,
        /// Why.
        detail: String,
    },
}

/// One field whose recomputed value is not the recorded one.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    /// The field's name in metrics.json, or `trace` for a record the world refuses.
    pub field: String,
    /// As metrics.json has it.
    pub recorded: Value,
    /// As recomputed.
    pub recomputed: Value,
}

/// What [`verify`] found.
#[derive(Debug, Clone)]
pub struct Verdict {
    /// The fields compared.
    pub compared: Vec<String>,
    /// The fields taken as recorded, with the reason.
    pub skipped: Vec<(String, &'static str)>,
    /// The fields that differ.
    pub differences: Vec<Difference>,
}

fn read(path: &Path, what: &'static str) -> Result<String, VerifyError> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(text),
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => Err(VerifyError::Missing { path: path.to_owned(), what }),
        Err(source) => Err(VerifyError::Unreadable { path: path.to_owned(), source }),
    }
}

/// Reads DIR's resolved config and trace (checked for the full level).
pub fn load_run(dir: &Path) -> Result<(Resolved, Vec<TraceRecord>), VerifyError> {
    if !dir.is_dir() {
        return Err(VerifyError::NoDirectory(dir.to_owned()));
    }
    let config_path = dir.join("config.resolved.toml");
    let text = read(&config_path, "the run's resolved config")?;
    let table: toml::Table =
        toml::from_str(&text).map_err(|e| VerifyError::Malformed { path: config_path.clone(), detail: e.to_string().trim().to_owned() })?;
    let mission = table.get("mission").and_then(|m| m.as_str()).unwrap_or("coverage");
    if mission != "coverage" {
        return Err(VerifyError::NotCoverage(dir.to_owned(), mission.to_owned()));
    }
    let resolved: Resolved =
        toml::from_str(&text).map_err(|e| VerifyError::Malformed { path: config_path.clone(), detail: e.to_string().trim().to_owned() })?;
    let trace_path = dir.join("trace.jsonl");
    match resolved.trace {
        TraceLevel::Full => {}
        level => return Err(VerifyError::TraceLevel(trace_path, level.name())),
    }
    let text = read(&trace_path, "the run's trace")?;
    let mut trace = Vec::new();
    for (number, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let record: TraceRecord = serde_json::from_str(line)
            .map_err(|e| VerifyError::Malformed { path: trace_path.clone(), detail: format!("line {}: {e}", number + 1) })?;
        trace.push(record);
    }
    Ok((resolved, trace))
}

/// The map of the run in `dir`: the live host's `map.map` (the map as served, downsampled
/// already), else the config's map.
pub fn load_terrain(dir: &Path, resolved: &Resolved) -> Result<world::Terrain, VerifyError> {
    let served = dir.join("map.map");
    let (name, cell_size) =
        if served.is_file() { (served.display().to_string(), None) } else { (resolved.map.clone(), resolved.cell_size) };
    crate::maps::load(&name, cell_size).map_err(|e| VerifyError::Map { map: name, detail: format!("{e:#}") })
}

/// Recomputes DIR's metrics.json and compares it field by field.
pub fn verify(dir: &Path) -> Result<Verdict, VerifyError> {
    let (mut resolved, trace) = load_run(dir)?;
    // A ROS map's frame is read from the map as the run read it (config.resolved.toml does not
    // hold it); a map that cannot be read again leaves none, and the difference shows.
    resolved.map_frame = crate::maps::load_framed(&resolved.map, resolved.cell_size).ok().and_then(|(_, frame)| frame);
    let metrics_path = dir.join("metrics.json");
    let text = read(&metrics_path, "the metrics to verify")?;
    let recorded: Value =
        serde_json::from_str(&text).map_err(|e| VerifyError::Malformed { path: metrics_path.clone(), detail: e.to_string() })?;
    let recorded_metrics: Metrics = serde_json::from_value(recorded.clone())
        .map_err(|e| VerifyError::Malformed { path: metrics_path.clone(), detail: e.to_string() })?;
    let terrain = load_terrain(dir, &resolved)?;
    let mut world = World::new(terrain, &resolved.start_cells())
        .map_err(|e| VerifyError::Malformed { path: dir.join("config.resolved.toml"), detail: format!("the start cells: {e}") })?;

    let mut differences = Vec::new();
    // Kills are not replayed into the world: a live world may complete a step that was under
    // way when the orchestrator recorded the robot's kill, and the trace then has the step's
    // `moved` after the `killed`. Every `moved` record is a step the world completed.
    let mut tally = TraceTally::for_algorithm(resolved.algorithm);
    let mut last_round = 0u64;
    for (index, record) in trace.iter().enumerate() {
        tally.observe(record);
        match (&record.event, record.rank) {
            (TraceEvent::Host(HostEvent::Moved { to, round, redundant, .. }), Some(rank)) => {
                last_round = last_round.max(*round);
                let was_visited = world.is_visited(*to);
                let stepped = world.begin_step(rank, *to, *round).and_then(|()| world.complete_step(rank));
                if let Err(error) = stepped {
                    differences.push(trace_problem(index, format!("the world refuses robot {rank}'s step: {error}")));
                } else if was_visited != *redundant {
                    differences.push(trace_problem(
                        index,
                        format!(
                            "robot {rank}'s step to {to:?} is marked redundant: {redundant}, but the cell was {}visited",
                            if was_visited { "" } else { "not " }
                        ),
                    ));
                }
            }
            (TraceEvent::Fast(FastEvent::RoundStarted { round }), _) => last_round = last_round.max(*round),
            _ => {}
        }
    }
    let truth = world_server::server::truth_report(world.ground_truth());
    let completed = truth.free_cells == truth.visited_cells;
    let simulated = recorded_metrics.host == "simulated";
    let timing = if simulated { resolved.simulated_timing() } else { resolved.timing(recorded_metrics.hop_ms) };
    let mut skipped: Vec<(String, &'static str)> = vec![
        ("wall_ms".into(), "wall clock"),
        ("mission_ms".into(), "the run's duration on its host's clock"),
        ("hop_ms".into(), if simulated { "the configured latency" } else { "measured at start-up" }),
        ("host".into(), "not in the trace"),
        ("transport".into(), "not in the trace"),
    ];
    if recorded_metrics.token_transport.is_some() {
        skipped.push(("token_transport".into(), "the frames' wall-clock stamps, not in the trace"));
    }
    let end_reason = if completed {
        "completed".to_owned()
    } else {
        skipped.push(("end_reason".into(), "why an incomplete run ended is not in the trace"));
        recorded_metrics.end_reason.clone()
    };
    // FAST's iterations are begun by `round_started` records; the others' are the world's clock,
    // whose last tick is not a record.
    let last_round = if !completed && resolved.algorithm != Algorithm::Fast {
        skipped.push(("iterations".into(), "an incomplete run's last step-clock iteration is not in the trace"));
        recorded_metrics.iterations
    } else {
        last_round
    };
    // A live run's pauses are the sum of its `resumed` records; one that was still going on at
    // the end has no record of its length.
    let paused_ms = match (recorded_metrics.paused_ms, tally.pauses()) {
        (None, _) => None,
        (Some(_), (ended, false)) => Some(ended),
        (Some(recorded), (_, true)) => {
            skipped.push(("paused_ms".into(), "the run ended paused, and the last pause's length is not in the trace"));
            Some(recorded)
        }
    };
    let recomputed = metrics::assemble(
        &resolved,
        &RunOutcome {
            host: &recorded_metrics.host,
            transport: recorded_metrics.transport.clone(),
            truth,
            last_round,
            end_reason: &end_reason,
            wall_ms: recorded_metrics.wall_ms,
            mission_ms: recorded_metrics.mission_ms,
            paused_ms,
            tally: &tally,
            timing,
            hop_ms: recorded_metrics.hop_ms,
            network: &[],
            token_transport: recorded_metrics.token_transport,
        },
    );
    let mut recomputed =
        serde_json::to_value(&recomputed).map_err(|e| VerifyError::Malformed { path: metrics_path.clone(), detail: e.to_string() })?;
    // The network windows are the simulated host's delivery, not trace records: compared as
    // recorded, the kills and freezes recomputed.
    let mut recorded = recorded;
    if let Some(faults) = recorded.get_mut("faults").and_then(Value::as_array_mut) {
        let windows: Vec<Value> = faults.iter().filter(|f| f["kind"] == "network").cloned().collect();
        if !windows.is_empty() {
            skipped.push(("faults (network windows)".into(), "the simulated host's delivery, not in the trace"));
            if let Some(mine) = recomputed.get_mut("faults").and_then(Value::as_array_mut) {
                mine.extend(windows);
            }
        }
    }
    let (Some(recorded_fields), Some(recomputed_fields)) = (recorded.as_object(), recomputed.as_object()) else {
        return Err(VerifyError::Malformed { path: metrics_path, detail: "not a JSON object".into() });
    };
    let mut compared = Vec::new();
    for (field, mine) in recomputed_fields {
        if SKIPPED.contains(&field.as_str()) {
            continue;
        }
        compared.push(field.clone());
        let theirs = recorded_fields.get(field).cloned().unwrap_or(Value::Null);
        if &theirs != mine {
            differences.push(Difference { field: field.clone(), recorded: theirs, recomputed: mine.clone() });
        }
    }
    for field in recorded_fields.keys().filter(|f| !recomputed_fields.contains_key(*f)) {
        differences.push(Difference { field: field.clone(), recorded: recorded_fields[field].clone(), recomputed: Value::Null });
    }
    Ok(Verdict { compared, skipped, differences })
}

fn trace_problem(index: usize, detail: String) -> Difference {
    Difference { field: "trace".into(), recorded: Value::String(format!("line {}", index + 1)), recomputed: Value::String(detail) }
}

/// `orchestrator verify DIR`: 0 if every compared field agrees, 1 listing each difference;
/// bad input is an error (exit 2).
pub fn execute(dir: &Path) -> anyhow::Result<ExitCode> {
    let verdict = verify(dir)?;
    let skipped: Vec<String> = verdict.skipped.iter().map(|(field, why)| format!("{field} ({why})")).collect();
    if verdict.differences.is_empty() {
        println!(
            "verified {}: {} fields of metrics.json recomputed from trace.jsonl agree; taken as recorded: {}",
            dir.display(),
            verdict.compared.len(),
            skipped.join(", ")
        );
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!("orchestrator: {} does not verify: {} difference(s)", dir.display(), verdict.differences.len());
    for difference in &verdict.differences {
        eprintln!("  {}: recorded {}, recomputed {}", difference.field, difference.recorded, difference.recomputed);
    }
    Ok(ExitCode::FAILURE)
}
