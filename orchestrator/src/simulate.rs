//! `orchestrator simulate`: the same coverage nodes and world on the simulated host.
//!
//! Beside metrics.json and the trace it writes the run's pictures and `timeline.csv`
//! ([`crate::artefacts::RunArtefacts`], fed every record whatever `--trace` keeps).
//!
//! The trace is not kept: each record goes, as the run makes it, to the metrics' tally and (at
//! the `--trace` level) to `trace.jsonl`, so a mission on a large map runs in memory that does
//! not grow with its millions of records. Only the fault search's invariants
//! (`[faults] check_invariants`) and callers that ask for the records keep them.

use std::time::Instant;

use anyhow::Context;
use coord::coverage::node::Algorithm;
use coord::trace::TraceRecord;
use sim_host::search::{check_outcome, Violation};
use sim_host::{EndReason, SimulationSetup, TraceSink};
use world::Terrain;

use crate::artefacts::RunArtefacts;
use crate::config::Resolved;
use crate::metrics::{self, Metrics, RunOutcome, TraceFile, TraceTally};

/// Runs the resolved configuration on the simulated host and writes the artifacts.
pub fn simulate(resolved: &Resolved) -> anyhow::Result<(Metrics, Vec<Violation>)> {
    let terrain = crate::maps::load(&resolved.map, resolved.cell_size).with_context(|| format!("loading map {}", resolved.map))?;
    let mut file = TraceFile::create(&resolved.out, resolved.trace)?.in_frame(resolved.map_frame);
    let mut artefacts = RunArtefacts::new(resolved, &terrain);
    let (metrics, _, violations) = run(resolved, terrain, Some(&mut file), Some(&mut artefacts), false)?;
    file.flush()?;
    metrics::write_metrics(&resolved.out, &metrics)?;
    artefacts.write(&resolved.out)?;
    Ok((metrics, violations))
}

/// The metrics, keeping no trace, with the run's pictures and timeline
/// ([`crate::artefacts::RunArtefacts`]) written into `pictures`: a sweep's run with `--pictures`.
pub fn simulate_with_pictures(resolved: &Resolved, terrain: Terrain, pictures: &std::path::Path) -> anyhow::Result<Metrics> {
    let mut artefacts = RunArtefacts::new(resolved, &terrain);
    let (metrics, _, _) = run(resolved, terrain, None, Some(&mut artefacts), false)?;
    std::fs::create_dir_all(pictures).with_context(|| format!("creating {}", pictures.display()))?;
    artefacts.write(pictures)?;
    Ok(metrics)
}

/// Runs the resolved configuration on `terrain` (its map, already loaded) and returns the metrics
/// and the whole trace without writing anything.
pub fn simulate_on(resolved: &Resolved, terrain: Terrain) -> anyhow::Result<(Metrics, Vec<TraceRecord>)> {
    run(resolved, terrain, None, None, true).map(|(metrics, trace, _)| (metrics, trace))
}

/// The metrics alone, keeping no trace: what a sweep needs of each run.
pub fn simulate_metrics(resolved: &Resolved, terrain: Terrain) -> anyhow::Result<Metrics> {
    run(resolved, terrain, None, None, false).map(|(metrics, _, _)| metrics)
}

/// [`simulate_on`], and with `[faults] check_invariants` the fault search's invariants checked
/// on the run (`sim_host::search::check_outcome`): the broken ones are returned.
pub fn simulate_checked(resolved: &Resolved, terrain: Terrain) -> anyhow::Result<(Metrics, Vec<TraceRecord>, Vec<Violation>)> {
    run(resolved, terrain, None, None, true)
}

/// Where the simulated host's records go: the tally always, the file and the pictures if there
/// are, and a copy in memory when the caller or the invariant check needs the records.
struct Recorder<'a> {
    tally: TraceTally,
    file: Option<&'a mut TraceFile>,
    artefacts: Option<&'a mut RunArtefacts>,
    kept: Option<Vec<TraceRecord>>,
}

impl TraceSink for Recorder<'_> {
    fn record(&mut self, record: TraceRecord) {
        self.tally.observe(&record);
        if let Some(file) = self.file.as_deref_mut() {
            file.write(&record);
        }
        if let Some(artefacts) = self.artefacts.as_deref_mut() {
            artefacts.observe(&record);
        }
        if let Some(kept) = &mut self.kept {
            kept.push(record);
        }
    }
}

/// One simulated run: its metrics, its records if `keep_trace` (or the invariants need them),
/// and the broken invariants.
fn run(
    resolved: &Resolved,
    terrain: Terrain,
    file: Option<&mut TraceFile>,
    artefacts: Option<&mut RunArtefacts>,
    keep_trace: bool,
) -> anyhow::Result<(Metrics, Vec<TraceRecord>, Vec<Violation>)> {
    let setup = SimulationSetup {
        algorithm: resolved.algorithm,
        params: resolved.params.clone(),
        seed: resolved.seed,
        terrain,
        starts: resolved.start_cells(),
        preferred_direction: resolved.preferred_direction,
        timing: resolved.simulated_timing(),
        message_latency_ms: resolved.message_latency_ms,
        // CAC's `planner_latency = "zero"`: the one algorithm switch that idealises a link.
        central_latency_ms: match resolved.algorithm {
            Algorithm::Cac => resolved.params.cac.central_latency_ms(),
            _ => None,
        },
        move_ms: resolved.move_ms,
        token_hold_ms: resolved.token_hold_ms,
        faults: resolved.faults.clone(),
        delays: Vec::new(),
        network: resolved.network.clone(),
        watch_knowledge: resolved.check_invariants,
        // The thesis's experiments (and so the sweeps) have no failure detector: deaths are
        // found by FAST's own timeouts. A live fleet also gets its supervisor's signal.
        peer_down_after_ms: resolved.death_notice_ms,
        max_iterations: resolved.max_iterations,
        max_virtual_ms: resolved.timeout_s.saturating_mul(1000),
    };
    let mut recorder = Recorder {
        tally: TraceTally::for_algorithm(resolved.algorithm),
        file,
        artefacts,
        kept: (keep_trace || resolved.check_invariants).then(Vec::new),
    };
    let started = Instant::now();
    let mut outcome = sim_host::simulate_into(&setup, &mut recorder).context("simulating the fleet")?;
    let wall_ms = started.elapsed().as_millis() as u64;
    let end = match outcome.end {
        EndReason::Completed => "completed",
        EndReason::MaxIterations => "max_iterations",
        EndReason::Timeout => "timeout",
        EndReason::Stalled => "stalled",
    };
    let metrics = metrics::assemble(
        resolved,
        &RunOutcome {
            host: "simulated",
            transport: "none".into(),
            truth: world_server::server::truth_report(outcome.truth),
            last_round: outcome.last_round,
            end_reason: end,
            wall_ms,
            mission_ms: outcome.virtual_ms,
            paused_ms: None,
            tally: &recorder.tally,
            timing: setup.timing,
            hop_ms: resolved.message_latency_ms as f64,
            network: &outcome.network,
            token_transport: None,
        },
    );
    outcome.trace = recorder.kept.unwrap_or_default();
    let violations = if resolved.check_invariants { check_outcome(setup.starts.len(), &outcome) } else { Vec::new() };
    Ok((metrics, outcome.trace, violations))
}
