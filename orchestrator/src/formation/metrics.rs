//! `metrics.json` of a formation run, for either host, and the trace of activations.
//!
//! Definitions (also in docs/interface.md):
//! - an activation is one Look-Compute-Move cycle of one robot (thesis 3.7's "activation
//!   steps"), a silent one (the robot decided to stay) included; `total_activations` sums them
//!   over all robots, removed ones too;
//! - `max_time_s` is the world time at which the true poses were first found uniform after the
//!   last removal (thesis 3.7's MAX_TIME, the time the last robot finished), or the world time
//!   at the end if they never were; simulated world seconds in both hosts;
//! - `max_angle_error_rad` is the largest `|gap − 2π/N|` between consecutive robots of the
//!   pattern on the final true poses, `sec` the smallest enclosing circle of those poses;
//! - `final_positions` are the true final positions, in the world's frame, of the robots left
//!   on the floor, in id order (`final_ids`).

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use coord::formation::convergence::Check;
use coord::formation::geometry::Point;
use coord::formation::node::RobotId;
use coord::trace::TraceLevel;
use serde::{Deserialize, Serialize};

pub use crate::metrics::LatencySummary;

use crate::formation::config::FormationResolved;

/// The smallest enclosing circle, as written.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SecJson {
    /// `[x, y]` in metres.
    pub center: [f64; 2],
    /// Metres.
    pub radius: f64,
}

/// A removal that happened.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RemovalJson {
    /// The robot.
    pub robot: u16,
    /// World seconds.
    pub at_s: f64,
}

/// `metrics.json`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FormationMetrics {
    /// Always `formation`.
    pub mission: String,
    /// `state`, `dk`, `leader` or `token`.
    pub algorithm: String,
    /// DK's P_r (recorded for every algorithm; only DK uses it).
    pub activation_probability: f64,
    /// Team size at the start.
    pub robots: u16,
    /// `best`, `random`, `worst`, `scattered` or `given`.
    pub placement: String,
    /// The placement circle's diameter.
    pub diameter_m: f64,
    /// The seed.
    pub seed: u64,
    /// `simulated` or `live`.
    pub host: String,
    /// `none`, `iceoryx2` or `tcp`.
    pub transport: String,
    /// Whether the run ended uniform (after every removal).
    pub converged: bool,
    /// `converged`, `max_activations`, `timeout`, `stalled` or `failed`.
    pub end_reason: String,
    /// All activation cycles.
    pub total_activations: u64,
    /// Activation cycles per robot, by id.
    pub activations: Vec<u64>,
    /// See the module doc.
    pub max_time_s: f64,
    /// World seconds of the first convergence (before any removal), if any.
    pub first_converged_s: Option<f64>,
    /// On the final true poses.
    pub max_angle_error_rad: Option<f64>,
    /// The largest distance from the circle over its radius (and the leader's from the centre).
    pub max_radius_error: Option<f64>,
    /// The final poses' SEC.
    pub sec: Option<SecJson>,
    /// Ids of the robots on the floor at the end.
    pub final_ids: Vec<u16>,
    /// True final positions `[x, y]`.
    pub final_positions: Vec<[f64; 2]>,
    /// Removals.
    pub removed: Vec<RemovalJson>,
    /// Pairs of ring neighbours (of the start's ring) ever active at the same moment.
    pub neighbour_overlaps: u64,
    /// The convergence tolerance: the largest gap error (rad).
    pub angle_tolerance_rad: f64,
    /// The convergence tolerance: the largest radius error (fraction).
    pub radius_tolerance: f64,
    /// Wall-clock milliseconds the run took.
    pub wall_ms: u64,
    /// A camera run (`--localization camera`): what the camera did; absent with `truth`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<sim_host::camera::CameraStats>,
    /// A live camera run: how old the pixels behind a robot's view were (see [`CameraLatency`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_latency: Option<CameraLatency>,
}

/// A live camera run's end-to-end latency, over every Look of a robot that held a camera view.
/// A frame's clock starts when the world-server hands it to the frame stream (after rendering);
/// `render_to_robot_ms` ends when the robot node received the configuration decoded from it,
/// `render_to_look_ms` when the robot looked at it (its activation began). The second includes
/// the time a configuration waits for the robot to activate, which the first does not.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraLatency {
    /// Looks measured.
    pub looks: u64,
    /// Frame published to configuration received.
    pub render_to_robot_ms: LatencySummary,
    /// Frame published to the Look.
    pub render_to_look_ms: LatencySummary,
}

/// What a host measured, before it is written.
#[derive(Debug)]
pub struct FormationOutcome<'a> {
    /// `simulated` or `live`.
    pub host: &'static str,
    /// Transport name.
    pub transport: String,
    /// End reason.
    pub end_reason: &'static str,
    /// Per robot, by id.
    pub activations: Vec<u64>,
    /// World seconds (see the module doc).
    pub max_time_s: f64,
    /// First convergence.
    pub first_converged_s: Option<f64>,
    /// The final check.
    pub check: Option<Check>,
    /// True final positions.
    pub final_positions: &'a [(RobotId, Point)],
    /// Removals.
    pub removed: &'a [(RobotId, f64)],
    /// Ring neighbours active at once.
    pub neighbour_overlaps: u64,
    /// Wall time.
    pub wall_ms: u64,
}

/// Builds the metrics of a run.
pub fn assemble(resolved: &FormationResolved, outcome: &FormationOutcome<'_>) -> FormationMetrics {
    let converged = outcome.end_reason == "converged";
    FormationMetrics {
        mission: "formation".into(),
        algorithm: resolved.algorithm.name().into(),
        activation_probability: resolved.activation_probability,
        robots: resolved.robots,
        placement: resolved.placement.clone(),
        diameter_m: resolved.diameter_m,
        seed: resolved.seed,
        host: outcome.host.into(),
        transport: outcome.transport.clone(),
        converged,
        end_reason: outcome.end_reason.into(),
        total_activations: outcome.activations.iter().sum(),
        activations: outcome.activations.clone(),
        max_time_s: outcome.max_time_s,
        first_converged_s: outcome.first_converged_s,
        max_angle_error_rad: outcome.check.map(|c| c.max_angle_error_rad),
        max_radius_error: outcome.check.map(|c| c.max_radius_error),
        sec: outcome.check.map(|c| SecJson { center: [c.sec.center.x, c.sec.center.y], radius: c.sec.radius }),
        final_ids: outcome.final_positions.iter().map(|(id, _)| id.0).collect(),
        final_positions: outcome.final_positions.iter().map(|(_, p)| [p.x, p.y]).collect(),
        removed: outcome.removed.iter().map(|(id, at_s)| RemovalJson { robot: id.0, at_s: *at_s }).collect(),
        neighbour_overlaps: outcome.neighbour_overlaps,
        angle_tolerance_rad: resolved.tolerance.angle_rad,
        radius_tolerance: resolved.tolerance.radius_fraction,
        wall_ms: outcome.wall_ms,
        camera: None,
        camera_latency: None,
    }
}

/// One line of a formation `trace.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum FormationTraceLine {
    /// A robot began an activation cycle.
    ActivationStarted {
        /// World seconds.
        t_s: f64,
        /// The robot.
        robot: u16,
        /// Live runs: the node's wall-clock stamp (µs since the Unix epoch), which orders events
        /// across processes on one host.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        wall_us: Option<u64>,
    },
    /// A robot ended one.
    ActivationEnded {
        /// World seconds.
        t_s: f64,
        /// The robot.
        robot: u16,
        /// Whether it moved.
        moved: bool,
        /// As for `activation_started`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        wall_us: Option<u64>,
    },
    /// Live runs: the orchestrator killed a robot's process.
    Killed {
        /// World seconds.
        t_s: f64,
        /// The robot.
        robot: u16,
        /// The orchestrator's wall-clock stamp of the kill (µs since the Unix epoch).
        wall_us: u64,
    },
    /// Live runs: a node declared a peer dead (its heartbeat fell silent).
    PeerDead {
        /// World seconds (from the node's wall stamp).
        t_s: f64,
        /// The node that noticed (`None`: DK's clock).
        robot: Option<u16>,
        /// The dead peer.
        peer: u16,
        /// The node's wall-clock stamp (µs since the Unix epoch).
        wall_us: u64,
    },
    /// A robot's body left the floor (it died).
    Removed {
        /// World seconds.
        t_s: f64,
        /// The robot.
        robot: u16,
        /// Live runs: the orchestrator's wall-clock stamp when it learnt of the removal (µs since
        /// the Unix epoch).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        wall_us: Option<u64>,
    },
    /// The true positions after a change of the CSC.
    Positions {
        /// World seconds.
        t_s: f64,
        /// `[id, x, y]` per robot.
        robots: Vec<(u16, f64, f64)>,
    },
}

/// Writes `trace.jsonl`, the lines `level` keeps: every line at `full`, all but the positions at
/// `events` (a line of N positions at every change of the CSC is nearly all of a large team's
/// trace), no file at `none`.
pub fn write_trace(out: &Path, lines: &[FormationTraceLine], level: TraceLevel) -> anyhow::Result<()> {
    let path = out.join("trace.jsonl");
    if level == TraceLevel::None {
        return match std::fs::remove_file(&path) {
            Err(error) if error.kind() != std::io::ErrorKind::NotFound => {
                Err(error).with_context(|| format!("removing {}", path.display()))
            }
            _ => Ok(()),
        };
    }
    let file = std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
    let mut writer = std::io::BufWriter::new(file);
    for line in lines {
        if level == TraceLevel::Events && matches!(line, FormationTraceLine::Positions { .. }) {
            continue;
        }
        serde_json::to_writer(&mut writer, line).context("serialising a trace line")?;
        writer.write_all(b"\n").with_context(|| format!("writing {}", path.display()))?;
    }
    writer.flush().with_context(|| format!("writing {}", path.display()))
}

/// The human summary printed at the end of a run.
pub fn summary(metrics: &FormationMetrics, out: &Path) -> String {
    format!(
        "{} {}: {} robots, {} activations, {:.1} world s, largest gap error {:.4} rad; wrote {}",
        metrics.algorithm,
        if metrics.converged { "converged" } else { "did not converge" },
        metrics.robots,
        metrics.total_activations,
        metrics.max_time_s,
        metrics.max_angle_error_rad.unwrap_or(f64::NAN),
        out.display()
    )
}
