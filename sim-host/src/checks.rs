//! Properties a run's trace must have, checked the same way for both hosts.

use std::collections::{BTreeMap, BTreeSet};

use coord::coverage::fast::FastEvent;
use coord::coverage::Rank;
use coord::grid::Cell;
use coord::trace::{HostEvent, TraceEvent, TraceRecord};

/// The robots a trace leaves gone: killed or left out (`excluded`) since their last start; a
/// `restarted` record brings its rank back. The survivor count of the fault search's coverage
/// and termination checks and of the live soak.
pub fn gone_at_end(trace: &[TraceRecord]) -> BTreeSet<Rank> {
    let mut gone = BTreeSet::new();
    for record in trace {
        match (&record.event, record.rank) {
            (TraceEvent::Host(HostEvent::Killed { .. } | HostEvent::Excluded { .. }), Some(rank)) => {
                gone.insert(rank);
            }
            (TraceEvent::Host(HostEvent::Restarted { .. }), Some(rank)) => {
                gone.remove(&rank);
            }
            _ => {}
        }
    }
    gone
}

/// Where a trace leaves a team that started on `starts` (by rank): every cell visited (the
/// starts and every step's destination) and where each survivor ([`gone_at_end`]) stands.
/// With [`world::Terrain::unvisited_within_reach`], the coverage invariant for a host whose
/// world is in another process (the live soak); the simulated host asks its world directly.
pub fn visited_and_survivors(starts: &[Cell], trace: &[TraceRecord]) -> (BTreeSet<Cell>, Vec<Cell>) {
    let mut visited: BTreeSet<Cell> = starts.iter().copied().collect();
    let mut positions: BTreeMap<Rank, Cell> = starts.iter().enumerate().map(|(rank, cell)| (Rank(rank as u16), *cell)).collect();
    for record in trace {
        if let (TraceEvent::Host(HostEvent::Moved { to, .. }), Some(rank)) = (&record.event, record.rank) {
            visited.insert(*to);
            positions.insert(rank, *to);
        }
    }
    let gone = gone_at_end(trace);
    let survivors = positions.into_iter().filter(|(rank, _)| !gone.contains(rank)).map(|(_, cell)| cell).collect();
    (visited, survivors)
}

/// Mutual exclusion of frontier targets: no two living robots ever hold the same frontier.
///
/// A robot holds the target of its latest `target_selected` event until it selects another or
/// dies. A live trace can show events a robot sent just before it was killed after its `killed`
/// record (they were in flight); a robot's death is final for its incarnation, so they are
/// ignored, until a `restarted` record starts the rank's next incarnation, which holds nothing
/// until it selects. Returns the first violation found.
pub fn check_mutual_exclusion(trace: &[TraceRecord]) -> Result<(), String> {
    let mut holding: BTreeMap<Rank, Cell> = BTreeMap::new();
    let mut dead: BTreeSet<Rank> = BTreeSet::new();
    for record in trace {
        let Some(rank) = record.rank else { continue };
        if matches!(record.event, TraceEvent::Host(HostEvent::Restarted { .. })) {
            dead.remove(&rank);
        }
        if dead.contains(&rank) {
            continue;
        }
        match &record.event {
            TraceEvent::Fast(FastEvent::TargetSelected { cell, seq }) => {
                holding.remove(&rank);
                if let Some(cell) = cell {
                    if let Some((other, _)) = holding.iter().find(|(_, c)| *c == cell) {
                        return Err(format!(
                            "at {} ms robot {rank} selected {cell} (token {seq}) while robot {other} held it",
                            record.t_ms
                        ));
                    }
                    holding.insert(rank, *cell);
                }
            }
            TraceEvent::Host(HostEvent::Killed { .. } | HostEvent::Excluded { .. }) => {
                holding.remove(&rank);
                dead.insert(rank);
            }
            TraceEvent::Host(HostEvent::Restarted { .. }) => {
                holding.remove(&rank);
            }
            // A configuration without them takes them for dead: their flags are cleared and
            // whatever they do later no longer counts (they stop when they hear of it).
            TraceEvent::Fast(FastEvent::RingFormed { removed, .. }) => {
                for gone in removed {
                    holding.remove(gone);
                    dead.insert(*gone);
                }
            }
            _ => {}
        }
    }
    Ok(())
}

/// The token's size bound of thesis 5.6.4: after the first iteration, a token that carries
/// updates (not a whole map) carries at most nine per robot of the team.
pub fn check_token_bound(trace: &[TraceRecord], team: usize) -> Result<(), String> {
    let mut round = 0;
    for record in trace {
        match &record.event {
            TraceEvent::Fast(FastEvent::TokenAccepted { round: r, .. }) => round = *r,
            TraceEvent::Fast(FastEvent::TokenReleased { seq, updates, full_map: false, .. }) if round > 1 && *updates > 9 * team => {
                return Err(format!("token {seq} in iteration {round} carried {updates} updates, more than 9 x {team}"));
            }
            _ => {}
        }
    }
    Ok(())
}
