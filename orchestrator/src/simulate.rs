//! `orchestrator simulate`: the same coverage nodes and world on the simulated host.

use std::time::Instant;

use anyhow::Context;
use coord::coverage::node::Algorithm;
use coord::trace::TraceRecord;
use sim_host::search::{check_outcome, Violation};
use sim_host::{EndReason, SimulationSetup};
use world::Terrain;

use crate::config::Resolved;
use crate::metrics::{self, Metrics, RunOutcome};

/// Runs the resolved configuration on the simulated host and writes the artifacts.
pub fn simulate(resolved: &Resolved) -> anyhow::Result<(Metrics, Vec<Violation>)> {
    let terrain = crate::maps::load(&resolved.map, resolved.cell_size).with_context(|| format!("loading map {}", resolved.map))?;
    let (metrics, trace, violations) = simulate_checked(resolved, terrain)?;
    metrics::write_trace(&resolved.out, &trace)?;
    metrics::write_metrics(&resolved.out, &metrics)?;
    Ok((metrics, violations))
}

/// Runs the resolved configuration on `terrain` (its map, already loaded) and returns the metrics
/// and the trace without writing anything; sweeps call this once per run.
pub fn simulate_on(resolved: &Resolved, terrain: Terrain) -> anyhow::Result<(Metrics, Vec<TraceRecord>)> {
    simulate_checked(resolved, terrain).map(|(metrics, trace, _)| (metrics, trace))
}

/// [`simulate_on`], and with `[faults] check_invariants` the fault search's invariants checked
/// on the run (`sim_host::search::check_outcome`): the broken ones are returned.
pub fn simulate_checked(resolved: &Resolved, terrain: Terrain) -> anyhow::Result<(Metrics, Vec<TraceRecord>, Vec<Violation>)> {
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
        peer_down_after_ms: None,
        max_iterations: resolved.max_iterations,
        max_virtual_ms: resolved.timeout_s.saturating_mul(1000),
    };
    let started = Instant::now();
    let outcome = sim_host::simulate(&setup).context("simulating the fleet")?;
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
            trace: &outcome.trace,
            timing: setup.timing,
            hop_ms: resolved.message_latency_ms as f64,
            network: &outcome.network,
        },
    );
    let violations = if resolved.check_invariants { check_outcome(setup.starts.len(), &outcome) } else { Vec::new() };
    Ok((metrics, outcome.trace, violations))
}
