//! The formation mission (thesis chapter 3) in the orchestrator: its settings ([`config`]), its
//! metrics and trace ([`metrics`]), and the simulated host's run ([`simulate`]); live fleets are
//! launched by [`live`].

pub mod config;
pub mod live;
pub mod metrics;

use std::collections::BTreeSet;
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use coord::formation::node::{LocalView, RobotId};
use coord::formation::state::{initial_ring, ring_neighbours};
use sim_host::formation::{
    overlapping_pairs_among, simulate_formation_observed, ActivationSpan, FormationEnd, FormationRun, FormationSimulation,
};

use crate::config::{ConfigFile, Overrides};
use config::FormationResolved;
use metrics::{FormationMetrics, FormationOutcome, FormationTraceLine};

/// `orchestrator run|simulate|check --mission formation`: resolves, runs, writes the artifacts
/// and returns the exit code (0 converged, 1 not). `check`, and `run` of a fleet with an e-puck
/// body (unless `--no-check`), pass the sim-to-real gate first (`crate::bridge::check::gate`).
/// `config` is the file being run, which the output directory must not hold
/// ([`crate::command_line::replace_out_dir`]).
/// A live run has the control socket, and with `surface.view` the live view.
pub fn execute(
    verb: crate::command_line::Verb,
    file: ConfigFile,
    config: Option<&Path>,
    flags: &Overrides,
    default_out: &str,
    surface: &crate::control::SurfaceOptions,
) -> anyhow::Result<ExitCode> {
    let mut file = file;
    // An e-puck's port is relative to the config file, as in a coverage config.
    let base_dir = config.and_then(Path::parent).unwrap_or(Path::new("."));
    for node in file.nodes.iter_mut().flatten() {
        if let Some(crate::config::BodyFile::Epuck { port, .. }) = node.body.as_mut() {
            if port.is_relative() {
                *port = base_dir.join(&*port);
            }
        }
    }
    let live = verb.is_live();
    let resolved = config::resolve(file, flags, base_dir, default_out)?;
    // The check gates a live run, which runs only the corrected rule.
    if (live || verb == crate::command_line::Verb::Check) && resolved.state_rule != coord::formation::state::StateRule::default() {
        return Err(crate::config::ConfigError::Invalid(format!(
            "--state-rule {} is for the simulated host (`orchestrator simulate`); live fleets run the corrected rule",
            resolved.state_rule
        ))
        .into());
    }
    let check = || Ok(crate::bridge::check::formation::check_formation(&resolved));
    if crate::bridge::check::gate(verb, flags.no_check, flags.json, !resolved.bodies.is_empty(), check)? {
        return Ok(ExitCode::SUCCESS);
    }
    crate::command_line::replace_out_dir(&resolved.out, config)?;
    crate::metrics::write_resolved(&resolved.out, &resolved)?;
    if !flags.json {
        println!(
            "{} {} formation of {} robots ({} placement, {} m circle), seed {}",
            if live { "running" } else { "simulating" },
            resolved.algorithm.name(),
            resolved.robots,
            resolved.placement,
            resolved.diameter_m,
            resolved.seed
        );
    }
    let write = |metrics: &FormationMetrics, trace: &[FormationTraceLine]| -> anyhow::Result<()> {
        metrics::write_trace(&resolved.out, trace, resolved.trace)?;
        crate::metrics::write_metrics(&resolved.out, metrics)?;
        crate::artefacts::formation::write(&resolved.out, &resolved.starts(), trace, metrics)
    };
    let metrics = if live {
        let runtime =
            tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("starting the async runtime")?;
        runtime.block_on(async {
            let (metrics, trace, surface) = live::run_with(&resolved, flags.json, Some(surface)).await?;
            write(&metrics, &trace)?;
            // The control file goes once the artifacts are written (what `stop` waits for).
            if let Some(mut surface) = surface {
                surface.finish(&metrics.end_reason).await;
            }
            anyhow::Ok(metrics)
        })?
    } else {
        // The trajectory is kept whatever the trace level: the picture draws it.
        let (metrics, run) = simulate(&resolved, true)?;
        write(&metrics, &trace_of(&run))?;
        metrics
    };
    Ok(report(&metrics, &resolved.out, flags.json))
}

/// Runs `resolved` on the simulated host; `record_trajectory` keeps the positions after every
/// change (for the trace and plots). Sweeps call this once per run.
pub fn simulate(resolved: &FormationResolved, record_trajectory: bool) -> anyhow::Result<(FormationMetrics, FormationRun)> {
    let mut setup = FormationSimulation::new(resolved.algorithm, resolved.starts());
    setup.activation_probability = resolved.activation_probability;
    setup.seed = resolved.seed;
    setup.node_angle_tolerance_rad = resolved.node_angle_tolerance_rad;
    setup.tolerance = resolved.tolerance;
    setup.message_latency_ms = resolved.message_latency_ms;
    setup.removals = resolved.removal_schedule();
    setup.max_activations = resolved.max_activations;
    setup.max_time_s = resolved.max_time_s;
    setup.record_trajectory = record_trajectory;
    // Only a full trace writes every robot's position at every change; the picture needs only
    // the moves.
    setup.record_changes_only = resolved.trace != coord::trace::TraceLevel::Full;
    setup.localization = resolved.localization;
    setup.state_rule = resolved.state_rule;
    // The real bodies' closest approaches, for the sim-to-real check; watching changes nothing.
    setup.watch_approaches = resolved.bodies.iter().map(|(rank, _)| coord::coverage::Rank(*rank)).collect();
    if let Some(camera) = &resolved.camera {
        setup.camera = camera.clone();
    }
    let started = Instant::now();
    let mut saver = resolved.save_frames.as_deref().map(FrameSaver::new).transpose()?;
    let mut save_error = None;
    let run = simulate_formation_observed(&setup, &mut |shot| {
        if let (Some(saver), None) = (saver.as_mut(), &save_error) {
            save_error = saver.save(shot.frame, shot.truth).err();
        }
    })
    .context("simulating the formation")?;
    if let Some(error) = save_error {
        return Err(error);
    }
    let wall_ms = started.elapsed().as_millis() as u64;
    let end = match run.end {
        FormationEnd::Converged => "converged",
        FormationEnd::MaxActivations => "max_activations",
        FormationEnd::Timeout => "timeout",
        FormationEnd::Stalled => "stalled",
    };
    let team: Vec<RobotId> = resolved.starts().iter().map(|(id, _)| *id).collect();
    let metrics = metrics::assemble(
        resolved,
        &FormationOutcome {
            host: "simulated",
            transport: "none".into(),
            end_reason: end,
            activations: team.iter().map(|id| run.activations.get(id).copied().unwrap_or(0)).collect(),
            max_time_s: run.time_s,
            first_converged_s: run.first_converged_s,
            check: run.check,
            final_positions: &run.final_positions,
            removed: &run.removed,
            neighbour_overlaps: neighbour_overlaps(resolved, &run.spans),
            wall_ms,
        },
    );
    let metrics = FormationMetrics { camera: run.camera, ..metrics };
    Ok((metrics, run))
}

/// `--save-frames DIR`: every rendered frame as `frame-SEQUENCE.png`, with the true poses it
/// shows as `frame-SEQUENCE.json` (a list of `{id, x_m, y_m, heading_rad}`) beside it.
#[derive(Debug)]
pub struct FrameSaver {
    dir: std::path::PathBuf,
}

impl FrameSaver {
    /// Creates the directory.
    ///
    /// # Errors
    /// The directory cannot be created.
    pub fn new(dir: &Path) -> anyhow::Result<FrameSaver> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(FrameSaver { dir: dir.to_owned() })
    }

    /// Writes one frame and its poses.
    ///
    /// # Errors
    /// Encoding or writing failed (naming the file).
    pub fn save(&mut self, frame: &localizer::Frame, truth: &[localizer::MarkerPose]) -> anyhow::Result<()> {
        let files = localizer::saved_frame_files(frame, truth).with_context(|| format!("encoding frame {}", frame.header().sequence))?;
        for (name, bytes) in files {
            let path = self.dir.join(name);
            std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
        }
        Ok(())
    }
}

/// Pairs of neighbours on the start's ring (angular order around the starts' SEC) whose
/// activation cycles overlapped.
pub fn neighbour_overlaps(resolved: &FormationResolved, spans: &[ActivationSpan]) -> u64 {
    let view = LocalView::new(coord::coverage::Rank(0), resolved.starts());
    let ring = initial_ring(&view, resolved.node_angle_tolerance_rad);
    let neighbours: BTreeSet<(RobotId, RobotId)> = ring
        .iter()
        .filter_map(|id| ring_neighbours(&ring, *id).map(|(_, next)| ((*id).min(next), (*id).max(next))))
        .filter(|(a, b)| a != b)
        .collect();
    overlapping_pairs_among(spans, &neighbours).len() as u64
}

/// The trace of a simulated run: activations, removals and positions, in time order.
pub fn trace_of(run: &FormationRun) -> Vec<FormationTraceLine> {
    let mut lines: Vec<(f64, u8, FormationTraceLine)> = Vec::new();
    for span in &run.spans {
        lines.push((span.start_s, 1, FormationTraceLine::ActivationStarted { t_s: span.start_s, robot: span.robot.0, wall_us: None }));
        if let Some(end) = span.end_s {
            lines.push((end, 0, FormationTraceLine::ActivationEnded { t_s: end, robot: span.robot.0, moved: span.moved, wall_us: None }));
        }
    }
    for (robot, t_s) in &run.removed {
        lines.push((*t_s, 0, FormationTraceLine::Removed { t_s: *t_s, robot: robot.0, wall_us: None }));
    }
    for (t_s, positions) in &run.trajectory {
        lines.push((
            *t_s,
            0,
            FormationTraceLine::Positions { t_s: *t_s, robots: positions.iter().map(|(id, p)| (id.0, p.x, p.y)).collect() },
        ));
    }
    // Ends before starts at one instant, so a trace never shows a false overlap.
    lines.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    lines.into_iter().map(|(_, _, line)| line).collect()
}

fn report(metrics: &FormationMetrics, out: &Path, json: bool) -> ExitCode {
    if json {
        match serde_json::to_string(metrics) {
            Ok(line) => println!("{line}"),
            Err(error) => eprintln!("orchestrator: cannot print metrics: {error}"),
        }
    } else {
        println!("{}", metrics::summary(metrics, out));
    }
    if metrics.converged {
        ExitCode::SUCCESS
    } else {
        eprintln!("orchestrator: the formation did not converge: {}", metrics.end_reason);
        ExitCode::FAILURE
    }
}
