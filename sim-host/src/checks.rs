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

/// A ring configuration as a robot holds it: its number and its monitor (`None` before the
/// robot adopted one: the first ring, or a joiner not yet taken in).
pub type ConfigurationId = Option<(u64, Rank)>;

/// Mutual exclusion of frontier targets within each ring configuration: no two living robots
/// that hold the same configuration (number and monitor) hold the same target at once.
///
/// This is what FAST guarantees when the network may lose messages or cut links: with no quorum
/// (a lone survivor must carry on, so a partition cannot be told from deaths; thesis 5.7 and
/// docs/algorithms.md, FAST's known limitations) the two sides of a partition each form a ring
/// and cover apart until one hears of the other's newer configuration and stops. Robots of two
/// different configurations may therefore hold one cell; two robots of one configuration never
/// may. A robot holds the target of its latest `target_selected` until it selects another, dies
/// or is restarted, and counts in the configuration it adopted last. Returns the first
/// violation found.
pub fn check_mutual_exclusion_per_configuration(trace: &[TraceRecord]) -> Result<(), String> {
    let mut holding: BTreeMap<Rank, Cell> = BTreeMap::new();
    let mut configuration: BTreeMap<Rank, ConfigurationId> = BTreeMap::new();
    let mut dead: BTreeSet<Rank> = BTreeSet::new();
    for record in trace {
        let Some(rank) = record.rank else { continue };
        if matches!(record.event, TraceEvent::Host(HostEvent::Restarted { .. })) {
            dead.remove(&rank);
            holding.remove(&rank);
            configuration.remove(&rank);
        }
        if dead.contains(&rank) {
            continue;
        }
        match &record.event {
            TraceEvent::Fast(FastEvent::RingAdopted { epoch, monitor, .. }) => {
                configuration.insert(rank, Some((*epoch, *monitor)));
            }
            TraceEvent::Fast(FastEvent::TargetSelected { cell, seq }) => {
                holding.remove(&rank);
                if let Some(cell) = cell {
                    let mine = configuration.get(&rank).copied().flatten();
                    let other = holding.iter().find(|(other, held)| *held == cell && configuration.get(*other).copied().flatten() == mine);
                    if let Some((other, _)) = other {
                        let named = mine.map_or("the first".to_owned(), |(epoch, monitor)| format!("{epoch} of monitor {monitor}"));
                        return Err(format!(
                            "at {} ms robot {rank} selected {cell} (token {seq}) while robot {other} of the same configuration ({named}) held it",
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
            _ => {}
        }
    }
    Ok(())
}
