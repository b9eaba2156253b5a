//! `orchestrator check [CONFIG]`: the sim-to-real gate, in the spirit of the Robotarium's check
//! before a user's code meets real robots. It refuses, with the reasons, a config whose bridged
//! robots would be asked for more than they can do, and `run` performs it first when the fleet
//! has a bridged robot (unless `--no-check`): [`gate`] is that rule, for every mission that has
//! one.
//!
//! Grid (coverage) missions share cells by design (bodies never block one another), so what can
//! be checked is limits and bounds, not collisions ([`check_coverage`]):
//! - the robot fits in a cell (an e-puck is 70 mm across);
//! - its slowest step (a diagonal, from facing away: [`bridge::controller::ControllerConfig::move_time_bound`])
//!   fits in the move limit, and in FAST's t2 (eq. 5.4) when t2 was given outright, or the
//!   survivors would take its driving for a failure;
//! - wheel speeds: every command is clamped to the firmware's ±1000 steps/s (0.129 m/s) before it
//!   is sent, so no config can exceed them; reported, not refused;
//! - bounds: every goal is a free cell's centre, inside the map's extent, which is reported so a
//!   user can compare it with the arena;
//! - the mission itself, simulated with the bridged robots as ordinary bodies: it must complete,
//!   and each bridged robot's number of moves times its slowest step bounds its driving time.
//!
//! A robot behind the bridge protocol runs its own controller, whose limits the config does not
//! know: only the simulated run is checked for it.
//!
//! A formation's robots move continuously, so there collisions between real bodies count too
//! ([`formation`]).

use coord::trace::{HostEvent, TraceEvent};
use serde::Serialize;
use world::Terrain;

use crate::command_line::Verb;
use crate::config::{epuck_step_bound_ms, BodyFile, Resolved};

pub mod formation;

/// An e-puck's diameter, metres.
pub const EPUCK_DIAMETER_M: f64 = 0.070;

/// What the check found.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Findings {
    /// Why the config is refused (empty: it passes).
    pub refused: Vec<String>,
    /// What was checked and holds, or is only reported.
    pub notes: Vec<String>,
}

/// Checks a coverage run's `resolved` on its map (`terrain`, loaded) and returns the findings.
pub fn check_coverage(resolved: &Resolved, terrain: Terrain) -> anyhow::Result<Findings> {
    let mut findings = Findings::default();
    let size = terrain.size();
    let t2_given = resolved.timing_basis.given.t2_ms;
    for (rank, body) in &resolved.bodies {
        match body {
            BodyFile::Epuck { cell_m, control_ms, move_limit_ms, .. } => {
                let cell_m = cell_m.unwrap_or(0.1);
                let step_ms = epuck_step_bound_ms(cell_m, control_ms.unwrap_or(20));
                let refused_before = findings.refused.len();
                if cell_m < EPUCK_DIAMETER_M {
                    findings.refused.push(format!(
                        "robot {rank}: cells of {cell_m} m are narrower than an e-puck ({EPUCK_DIAMETER_M} m): it cannot stand in one between walls"
                    ));
                }
                let limit_ms = move_limit_ms.unwrap_or(30_000) as f64;
                if limit_ms < step_ms {
                    findings.refused.push(format!(
                        "robot {rank}: a diagonal step may take {step_ms:.0} ms, more than its move limit of {limit_ms:.0} ms (move_limit_ms)"
                    ));
                }
                if let Some(t2) = t2_given.filter(|t2| *t2 < step_ms) {
                    findings.refused.push(format!(
                        "robot {rank}: [timing] t2_ms = {t2} is shorter than its slowest step ({step_ms:.0} ms): the others would take its driving for a failure"
                    ));
                }
                if findings.refused.len() == refused_before {
                    findings
                        .notes
                        .push(format!("robot {rank}: fits a cell; slowest step {step_ms:.0} ms, within the move limit and FAST's t2"));
                }
                findings.notes.push(format!(
                    "robot {rank}: the grid spans {:.2} m x {:.2} m (cells of {cell_m} m); wheel commands are clamped to 0.129 m/s",
                    f64::from(size.width) * cell_m,
                    f64::from(size.height) * cell_m
                ));
            }
            BodyFile::Bridge { .. } => findings.notes.push(format!(
                "robot {rank}: behind the bridge protocol, its controller's limits are its own; only the simulated run is checked"
            )),
            BodyFile::World => {}
        }
    }
    let (metrics, trace) = crate::simulate::simulate_on(resolved, terrain)?;
    if !metrics.completed {
        findings.refused.push(format!("the mission does not complete when simulated (end reason {})", metrics.end_reason));
    }
    for (rank, body) in &resolved.bodies {
        let moves = trace
            .iter()
            .filter(|record| record.rank.map(|r| r.0) == Some(*rank))
            .filter(|record| matches!(record.event, TraceEvent::Host(HostEvent::Moved { .. })))
            .count();
        let bound = match body {
            BodyFile::Epuck { cell_m, control_ms, .. } => {
                let step_ms = epuck_step_bound_ms(cell_m.unwrap_or(0.1), control_ms.unwrap_or(20));
                format!(", at most {:.0} s of driving", moves as f64 * step_ms / 1000.0)
            }
            _ => String::new(),
        };
        findings.notes.push(format!("robot {rank}: {moves} moves in the simulated run{bound}"));
    }
    Ok(findings)
}

/// The gate before a mission starts, the one rule of every mission that has a check:
/// `orchestrator check` (`verb` [`Verb::Check`]) always checks and starts nothing after; `run`
/// and `demo` check first when the fleet has a bridged robot (`bridged`), unless `--no-check`.
/// `findings` checks the mission's resolved config. Returns true when the caller must stop here
/// with success (a `check` that passed).
///
/// # Errors
/// The check refused the config (its reasons printed first: exit 2), or could not run.
pub fn gate(
    verb: Verb,
    no_check: bool,
    json: bool,
    bridged: bool,
    findings: impl FnOnce() -> anyhow::Result<Findings>,
) -> anyhow::Result<bool> {
    let checking = verb == Verb::Check;
    if !(checking || (verb.is_live() && bridged && !no_check)) {
        return Ok(false);
    }
    let to = match (checking, json) {
        (true, true) => ReportTo::Json,
        (true, false) => ReportTo::Stdout,
        (false, _) => ReportTo::Stderr,
    };
    if !report(&findings()?, to) {
        anyhow::bail!("the sim-to-real check refused this config (above); fix it, or skip the check with --no-check");
    }
    Ok(checking)
}

/// How [`report`] prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReportTo {
    /// `orchestrator check`: text on stdout.
    Stdout,
    /// `orchestrator check --json`: one JSON object on stdout.
    Json,
    /// Before `run`: text on stderr, so `run --json` still prints only its metrics.
    Stderr,
}

/// Prints the findings; true when the config passes.
pub fn report(findings: &Findings, to: ReportTo) -> bool {
    let mut lines: Vec<String> = findings.notes.iter().map(|note| format!("check: {note}")).collect();
    lines.extend(findings.refused.iter().map(|reason| format!("check: REFUSED: {reason}")));
    if findings.refused.is_empty() {
        lines.push("check: passed".into());
    }
    match to {
        ReportTo::Json => println!("{}", serde_json::to_string(findings).unwrap_or_else(|_| "{}".into())),
        ReportTo::Stdout => lines.iter().for_each(|line| println!("{line}")),
        ReportTo::Stderr => lines.iter().for_each(|line| eprintln!("{line}")),
    }
    findings.refused.is_empty()
}
