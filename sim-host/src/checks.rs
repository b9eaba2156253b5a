//! Properties a run's trace must have, checked the same way for both hosts.

use std::collections::{BTreeMap, BTreeSet};

use coord::coverage::fast::FastEvent;
use coord::coverage::Rank;
use coord::grid::Cell;
use coord::trace::{HostEvent, TraceEvent, TraceRecord};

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
