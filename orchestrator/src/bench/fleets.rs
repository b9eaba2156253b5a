//! The fleet measurements of `orchestrator bench`: live FAST fleets (token hop, critical
//! section, ring round, kill to token back) and a live formation fleet (reaction to a kill),
//! each run through the ordinary live hosts ([`crate::live::run`],
//! [`crate::formation::live::run`]) and read back from the trace they write.
//!
//! Not for: judging the algorithms (docs/results/ do that). Fleet traces stamp events with the
//! orchestrator's receive time in whole milliseconds, so per-event percentiles here are whole
//! milliseconds; means over many events are finer. Formation events carry the nodes' own
//! microsecond wall stamps.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use coord::coverage::fast::FastEvent;
use coord::coverage::Rank;
use coord::trace::{HostEvent, TraceEvent, TraceRecord};
use serde::Serialize;
use wire::transport::TransportKind;

use super::stats::Summary;
use crate::config::{self, ConfigFile, Overrides};
use crate::formation::metrics::FormationTraceLine;

/// Shared settings of every FAST fleet of the bench: FAST on a map, steps that take no time, no
/// faults unless asked for.
fn fast_overrides(transport: TransportKind, map: &str, robots: u16, out: &Path) -> Overrides {
    Overrides {
        algorithm: Some("fast".into()),
        map: Some(map.into()),
        robots: Some(robots),
        transport: Some(transport),
        move_ms: Some(0),
        out: Some(out.to_path_buf()),
        no_faults: true,
        json: true,
        timeout_s: Some(120),
        ..Overrides::default()
    }
}

/// Runs one live FAST fleet as `orchestrator run` would, quietly, and returns its metrics and
/// trace. An `Err` names the fleet; so does an end other than completion or the iteration cap.
/// Resolves a bench fleet's flags as `orchestrator run` would: its start cells chosen, its output
/// directory made and `config.resolved.toml` written.
pub(crate) fn prepare(flags: &Overrides) -> anyhow::Result<config::Resolved> {
    let mut resolved = config::resolve(ConfigFile::default(), flags, Path::new("."), "runs/bench")?;
    let terrain = crate::maps::load(&resolved.map, resolved.cell_size).with_context(|| format!("loading map {}", resolved.map))?;
    let starts = crate::maps::choose_starts(&terrain, usize::from(resolved.robots), &resolved.starts, resolved.seed)?;
    resolved.starts = starts.iter().map(|c| [c.row, c.col]).collect();
    std::fs::create_dir_all(&resolved.out).with_context(|| format!("creating {}", resolved.out.display()))?;
    crate::metrics::write_resolved(&resolved.out, &resolved)?;
    Ok(resolved)
}

async fn run_fast(label: &str, flags: &Overrides) -> anyhow::Result<(crate::metrics::Metrics, Vec<TraceRecord>)> {
    let resolved = prepare(flags)?;
    let metrics = crate::live::run(&resolved, true).await.with_context(|| format!("fleet {label} failed"))?;
    if metrics.end_reason != "completed" && metrics.end_reason != "max_iterations" {
        bail!("fleet {label} ended with {:?} after {} iterations; see {}", metrics.end_reason, metrics.iterations, resolved.out.display());
    }
    let trace = read_trace(&resolved.out).with_context(|| format!("reading fleet {label}'s trace"))?;
    Ok((metrics, trace))
}

fn read_trace(out: &Path) -> anyhow::Result<Vec<TraceRecord>> {
    let path = out.join("trace.jsonl");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .enumerate()
        .map(|(n, line)| serde_json::from_str(line).with_context(|| format!("{} line {}: not a trace record", path.display(), n + 1)))
        .collect()
}

/// The token hop of a fault-free fleet.
#[derive(Debug, Clone, Serialize)]
pub struct HopResult {
    /// `iceoryx2` or `tcp`.
    pub transport: String,
    /// The map.
    pub map: String,
    /// Team size.
    pub robots: u16,
    /// `completed`, or `max_iterations` where the bench capped the run.
    pub end_reason: String,
    /// Iterations run.
    pub iterations: u64,
    /// From one `token_accepted` to the next (any holders), ms.
    pub hop: Summary,
    /// From a holder's `token_accepted` to its `token_released`, ms.
    pub critical_section: Summary,
    /// The transport part of a hop: from the holder encoding the token to the next holder
    /// being handed it (metrics.json's `token_transport`, microsecond stamps), ms.
    pub token_transport: Option<crate::metrics::TokenTransport>,
    /// The fleet's artifacts.
    pub out: PathBuf,
}

/// A fault-free FAST fleet on `map`, run to completion or `max_iterations`.
pub async fn token_hop(
    transport: TransportKind,
    map: &str,
    robots: u16,
    max_iterations: Option<u64>,
    out: &Path,
) -> anyhow::Result<HopResult> {
    let label = format!("hop {transport} {map} {robots} robots");
    let flags = Overrides { max_iterations, ..fast_overrides(transport, map, robots, out) };
    let (metrics, trace) = run_fast(&label, &flags).await?;
    let mut accepted: Vec<(u64, Rank)> = trace
        .iter()
        .filter_map(|r| match (&r.event, r.rank) {
            (TraceEvent::Fast(FastEvent::TokenAccepted { .. }), Some(rank)) => Some((r.t_ms, rank)),
            _ => None,
        })
        .collect();
    // The trace is in the orchestrator's order of receipt (each robot's connection apart); the
    // stamps are the robots' own, and the token is one at a time: its order is the stamps'.
    accepted.sort_by_key(|(t_ms, _)| *t_ms);
    let hops: Vec<f64> = accepted.windows(2).map(|w| w[1].0.saturating_sub(w[0].0) as f64).collect();
    let hop = Summary::of(&hops, "ms", 1.0).with_context(|| format!("fleet {label}: fewer than two token_accepted events"))?;
    let critical_section =
        Summary::of(&critical_sections(&trace), "ms", 1.0).with_context(|| format!("fleet {label}: no critical section in the trace"))?;
    Ok(HopResult {
        transport: transport.to_string(),
        map: map.into(),
        robots,
        end_reason: metrics.end_reason,
        iterations: metrics.iterations,
        hop,
        critical_section,
        token_transport: metrics.token_transport,
        out: out.to_path_buf(),
    })
}

/// Each holder's time from accepting the token to releasing it.
fn critical_sections(trace: &[TraceRecord]) -> Vec<f64> {
    let mut open: std::collections::BTreeMap<Rank, u64> = std::collections::BTreeMap::new();
    let mut spans = Vec::new();
    for record in trace {
        let Some(rank) = record.rank else { continue };
        match &record.event {
            TraceEvent::Fast(FastEvent::TokenAccepted { .. }) => {
                open.insert(rank, record.t_ms);
            }
            TraceEvent::Fast(FastEvent::TokenReleased { .. }) => {
                if let Some(start) = open.remove(&rank) {
                    spans.push(record.t_ms.saturating_sub(start) as f64);
                }
            }
            _ => {}
        }
    }
    spans
}

/// The ring of a fleet of `robots`: its round before a kill, and the recovery after it.
#[derive(Debug, Clone, Serialize)]
pub struct RingResult {
    /// `iceoryx2` or `tcp`.
    pub transport: String,
    /// The map.
    pub map: String,
    /// Team size.
    pub robots: u16,
    /// The fault: `R@I` (rank R SIGKILLed when iteration I begins).
    pub kill: String,
    /// τ1, the survivors' token timeout, which dominates the recovery.
    pub token_timeout_ms: u64,
    /// τ2, the beacon timeout.
    pub beacon_timeout_ms: u64,
    /// From one `round_started` to the next before the kill, from round 2 on, ms.
    pub ring_round: Summary,
    /// From the kill to the survivors' `ring_formed`, ms (one sample).
    pub kill_to_ring_formed: Summary,
    /// From the kill to the first `token_accepted` in the new ring, ms (one sample; the same
    /// definition as metrics.json's `recovery_ms`).
    pub kill_to_token_back: Summary,
    /// Members of the first ring formed after the kill (a loaded transport can make survivors
    /// miss the beacon, and the first ring then leaves some out).
    pub first_ring_members: usize,
    /// How many rings were formed after the kill.
    pub rings_formed_after_kill: usize,
    /// From the kill to the first `token_accepted` in a ring of every survivor, ms (one
    /// sample; the same as `kill_to_token_back` unless the first ring left survivors out).
    pub kill_to_full_ring_token_back: Option<Summary>,
    /// metrics.json's `recovery_ms` of the kill, for comparison.
    pub recovery_ms: Option<u64>,
    /// `completed` or `max_iterations`.
    pub end_reason: String,
    /// The fleet's artifacts.
    pub out: PathBuf,
}

/// A FAST fleet of `robots` on `map` whose rank 1 is killed when iteration `kill_at` begins;
/// it runs `after` more iterations once the ring is back.
pub async fn ring(transport: TransportKind, map: &str, robots: u16, kill_at: u64, after: u64, out: &Path) -> anyhow::Result<RingResult> {
    let label = format!("ring {transport} {map} {robots} robots");
    let kill = format!("1@{kill_at}");
    let flags = Overrides {
        no_faults: false,
        kills: vec![kill.clone()],
        max_iterations: Some(kill_at + after),
        ..fast_overrides(transport, map, robots, out)
    };
    let (metrics, trace) = run_fast(&label, &flags).await?;
    let killed_ms = trace
        .iter()
        .find_map(|r| matches!(r.event, TraceEvent::Host(HostEvent::Killed { .. })).then_some(r.t_ms))
        .with_context(|| format!("fleet {label}: the kill never happened (coverage completed first?); see {}", out.display()))?;
    let rounds: Vec<u64> = trace
        .iter()
        .filter(|r| r.t_ms <= killed_ms)
        .filter_map(|r| match r.event {
            TraceEvent::Fast(FastEvent::RoundStarted { round }) if round >= 2 => Some(r.t_ms),
            _ => None,
        })
        .collect();
    let round_times: Vec<f64> = rounds.windows(2).map(|w| w[1].saturating_sub(w[0]) as f64).collect();
    let ring_round =
        Summary::of(&round_times, "ms", 1.0).with_context(|| format!("fleet {label}: fewer than two rounds before the kill"))?;
    // A ring formed without the victim, however its stamp compares with the kill's: the kill is
    // stamped when the orchestrator has carried it out (its receipt clock), the ring with the
    // survivor's own clock, and on a loaded machine a survivor told of the death at once can
    // stamp its ring a few milliseconds before the kill's record. The fleet has no other fault,
    // so such a ring is the kill's.
    let victim = Rank(1);
    let after_kill = |r: &TraceRecord| match &r.event {
        TraceEvent::Fast(FastEvent::RingFormed { epoch, ring, .. }) => *epoch >= 1 && !ring.contains(&victim),
        _ => false,
    };
    let formed_ms = trace
        .iter()
        .find_map(|r| after_kill(r).then_some(r.t_ms))
        .with_context(|| format!("fleet {label}: the survivors never formed a new ring; see {}", out.display()))?;
    let back_ms = trace
        .iter()
        .find_map(|r| match r.event {
            TraceEvent::Fast(FastEvent::TokenAccepted { epoch, .. }) if epoch >= 1 && r.t_ms >= formed_ms => Some(r.t_ms),
            _ => None,
        })
        .with_context(|| format!("fleet {label}: no token was accepted in the new ring; see {}", out.display()))?;
    let formed: Vec<(u64, u64, usize)> = trace
        .iter()
        .filter_map(|r| match &r.event {
            TraceEvent::Fast(FastEvent::RingFormed { epoch, ring, .. }) if after_kill(r) => Some((r.t_ms, *epoch, ring.len())),
            _ => None,
        })
        .collect();
    let survivors = usize::from(robots) - 1;
    let full_ring_back_ms = formed.iter().find(|(_, _, members)| *members == survivors).and_then(|(at, full_epoch, _)| {
        trace.iter().find_map(|r| match r.event {
            TraceEvent::Fast(FastEvent::TokenAccepted { epoch, .. }) if epoch >= *full_epoch && r.t_ms >= *at => Some(r.t_ms),
            _ => None,
        })
    });
    let single = |ms: u64| Summary::of(&[ms as f64], "ms", 1.0).context("one sample");
    Ok(RingResult {
        transport: transport.to_string(),
        map: map.into(),
        robots,
        kill,
        token_timeout_ms: metrics.token_timeout_ms,
        beacon_timeout_ms: metrics.beacon_timeout_ms,
        ring_round,
        kill_to_ring_formed: single(formed_ms.saturating_sub(killed_ms))?,
        kill_to_token_back: single(back_ms.saturating_sub(killed_ms))?,
        first_ring_members: formed.first().map_or(0, |(_, _, members)| *members),
        rings_formed_after_kill: formed.len(),
        kill_to_full_ring_token_back: full_ring_back_ms.and_then(|ms| Summary::of(&[ms.saturating_sub(killed_ms) as f64], "ms", 1.0)),
        recovery_ms: metrics.recovery_ms.first().copied().flatten(),
        end_reason: metrics.end_reason,
        out: out.to_path_buf(),
    })
}

/// A formation fleet's reaction to a kill.
#[derive(Debug, Clone, Serialize)]
pub struct FormationResult {
    /// `iceoryx2` or `tcp`.
    pub transport: String,
    /// `state`.
    pub algorithm: String,
    /// Team size.
    pub robots: u16,
    /// The robot SIGKILLed at the first convergence.
    pub killed: u16,
    /// The nodes' failure timeout (silence of the heartbeat), which dominates the reaction.
    pub failure_timeout_ms: u64,
    /// From the kill to each survivor's first declaration of the dead peer (node wall stamps), ms.
    pub kill_to_survivor_notice: Summary,
    /// From the kill to the last survivor's declaration (every survivor has reacted), ms.
    pub kill_to_all_noticed: Summary,
    /// From the kill to the world's removal of the body (orchestrator's stamp), ms.
    pub kill_to_world_removal: Option<Summary>,
    /// How many survivors never declared the peer dead.
    pub survivors_silent: usize,
    /// The run's end: `converged` once the survivors are uniform again.
    pub end_reason: String,
    /// The fleet's artifacts.
    pub out: PathBuf,
}

/// A live STATE formation of `robots` whose robot 2 is killed at the first convergence.
pub async fn formation(transport: TransportKind, robots: u16, out: &Path) -> anyhow::Result<FormationResult> {
    let label = format!("formation {transport} state {robots} robots");
    let victim = 2u16;
    let flags = Overrides {
        mission: Some("formation".into()),
        algorithm: Some("state".into()),
        robots: Some(robots),
        diameter: Some(2.0),
        kills: vec![format!("{victim}@converged")],
        transport: Some(transport),
        out: Some(out.to_path_buf()),
        json: true,
        timeout_s: Some(120),
        ..Overrides::default()
    };
    let resolved = crate::formation::config::resolve(ConfigFile::default(), &flags, Path::new("."), "runs/bench")?;
    std::fs::create_dir_all(&resolved.out).with_context(|| format!("creating {}", resolved.out.display()))?;
    crate::metrics::write_resolved(&resolved.out, &resolved)?;
    let (metrics, trace) = crate::formation::live::run(&resolved, true).await.with_context(|| format!("fleet {label} failed"))?;
    crate::formation::metrics::write_trace(&resolved.out, &trace, resolved.trace)?;
    crate::metrics::write_metrics(&resolved.out, &metrics)?;
    let killed_us = trace
        .iter()
        .find_map(|line| match line {
            FormationTraceLine::Killed { robot, wall_us, .. } if *robot == victim => Some(*wall_us),
            _ => None,
        })
        .with_context(|| format!("fleet {label}: robot {victim} was never killed (no convergence?); ended {:?}", metrics.end_reason))?;
    let survivors: Vec<u16> = (0..robots).filter(|r| *r != victim).collect();
    let notices: Vec<f64> = survivors
        .iter()
        .filter_map(|survivor| {
            trace.iter().find_map(|line| match line {
                FormationTraceLine::PeerDead { robot: Some(node), peer, wall_us, .. } if node == survivor && *peer == victim => {
                    Some(wall_us.saturating_sub(killed_us) as f64 / 1000.0)
                }
                _ => None,
            })
        })
        .collect();
    let kill_to_survivor_notice = Summary::of(&notices, "ms", 0.001)
        .with_context(|| format!("fleet {label}: no survivor declared robot {victim} dead; see {}", out.display()))?;
    let kill_to_all_noticed = Summary::of(&[kill_to_survivor_notice.max], "ms", 0.001).context("one sample")?;
    let removal_ms = trace.iter().find_map(|line| match line {
        FormationTraceLine::Removed { robot, wall_us: Some(us), .. } if *robot == victim => {
            Some(us.saturating_sub(killed_us) as f64 / 1000.0)
        }
        _ => None,
    });
    Ok(FormationResult {
        transport: transport.to_string(),
        algorithm: "state".into(),
        robots,
        killed: victim,
        failure_timeout_ms: crate::formation::live::FAILURE_TIMEOUT_MS,
        survivors_silent: survivors.len() - notices.len(),
        kill_to_survivor_notice,
        kill_to_all_noticed,
        kill_to_world_removal: removal_ms.and_then(|ms| Summary::of(&[ms], "ms", 0.001)),
        end_reason: metrics.end_reason,
        out: out.to_path_buf(),
    })
}
