//! Properties a run's trace must have, checked the same way for both hosts.

use std::collections::{BTreeMap, BTreeSet};

use coord::coverage::fast::{FastEvent, Incarnation};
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

/// Which pairs of living robots mutual exclusion holds between.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExclusionScope {
    /// Robots that share a ring: each one's current configuration (the one it formed or
    /// adopted last; the whole team before any) lists the other. A fleet that delays beyond τ2
    /// splits into rings that each run on their own (docs/algorithms.md, "Delays beyond τ2 can
    /// split the fleet"); such rings exclude each other, and the token of one never orders the
    /// other's selections. A restarted robot that several of them took in is in the ring of the
    /// configuration it adopted, not in the others' that list it. Robots a configuration left
    /// out no longer count (they stop when they hear of it).
    SharedRing,
    /// Robots that hold the same configuration (number and monitor). This is what FAST
    /// guarantees when the network may lose messages or cut links: with no quorum (a lone
    /// survivor must carry on, so a partition cannot be told from deaths; thesis 5.7 and
    /// docs/algorithms.md, FAST's known limitations) the two sides of a partition each form a
    /// ring, and may list each other, and cover apart until one hears of the other's newer
    /// configuration and stops.
    SameConfiguration,
}

/// Mutual exclusion of frontier targets ([`ExclusionScope::SharedRing`]): no two living robots
/// of one ring ever hold the same frontier.
pub fn check_mutual_exclusion(trace: &[TraceRecord]) -> Result<(), String> {
    check_mutual_exclusion_within(trace, ExclusionScope::SharedRing)
}

/// Mutual exclusion of frontier targets between the robots `scope` names.
///
/// A robot holds the target of its latest `target_selected` event until it selects another or
/// dies. A live trace can show events a robot sent just before it was killed after its `killed`
/// record (they were in flight); a robot's death is final for its incarnation, so they are
/// ignored, until a `restarted` record starts the rank's next incarnation, which holds nothing
/// until it selects. Returns the first violation found.
pub fn check_mutual_exclusion_within(trace: &[TraceRecord], scope: ExclusionScope) -> Result<(), String> {
    let mut holding: BTreeMap<Rank, Cell> = BTreeMap::new();
    let mut dead: BTreeSet<Rank> = BTreeSet::new();
    // A configuration is its number, its monitor and the monitor's incarnation (a restarted
    // monitor that heard from nobody numbers its rings afresh).
    let mut rings_formed: BTreeMap<(u64, Rank, Incarnation), Vec<Rank>> = BTreeMap::new();
    let mut incarnation_of: BTreeMap<Rank, Incarnation> = BTreeMap::new();
    // Each robot's current configuration, and its ring; absent (or a ring of `None`): the
    // initial configuration, the whole team.
    let mut configuration: BTreeMap<Rank, (u64, Rank, Incarnation)> = BTreeMap::new();
    let mut ring_of: BTreeMap<Rank, Option<Vec<Rank>>> = BTreeMap::new();
    let lists = |ring_of: &BTreeMap<Rank, Option<Vec<Rank>>>, rank: Rank, other: Rank| {
        ring_of.get(&rank).is_none_or(|ring| ring.as_ref().is_none_or(|ring| ring.contains(&other)))
    };
    for record in trace {
        let Some(rank) = record.rank else { continue };
        if let TraceEvent::Host(HostEvent::Restarted { incarnation, .. }) = record.event {
            incarnation_of.insert(rank, incarnation);
            dead.remove(&rank);
            holding.remove(&rank);
            configuration.remove(&rank);
            ring_of.remove(&rank);
        }
        // Whoever formed it, a configuration says who its adopters share a ring with.
        if let TraceEvent::Fast(FastEvent::RingFormed { epoch, ring, .. }) = &record.event {
            rings_formed.insert((*epoch, rank, incarnation_of.get(&rank).copied().unwrap_or_default()), ring.clone());
        }
        if dead.contains(&rank) {
            continue;
        }
        match &record.event {
            TraceEvent::Fast(FastEvent::TargetSelected { cell, seq }) => {
                holding.remove(&rank);
                let Some(cell) = cell else { continue };
                let held_to = |other: Rank| match scope {
                    ExclusionScope::SharedRing => lists(&ring_of, rank, other) && lists(&ring_of, other, rank),
                    ExclusionScope::SameConfiguration => configuration.get(&rank) == configuration.get(&other),
                };
                if let Some((other, _)) = holding.iter().find(|(other, held)| *held == cell && held_to(**other)) {
                    let within = match (scope, configuration.get(&rank)) {
                        (ExclusionScope::SharedRing, _) => String::new(),
                        (ExclusionScope::SameConfiguration, None) => " of the same configuration (the first)".to_owned(),
                        (ExclusionScope::SameConfiguration, Some((epoch, monitor, incarnation))) => {
                            format!(" of the same configuration ({epoch} of monitor {monitor}, incarnation {incarnation})")
                        }
                    };
                    return Err(format!(
                        "at {} ms robot {rank} selected {cell} (token {seq}) while robot {other}{within} held it",
                        record.t_ms
                    ));
                }
                holding.insert(rank, *cell);
            }
            TraceEvent::Host(HostEvent::Killed { .. } | HostEvent::Excluded { .. }) => {
                holding.remove(&rank);
                dead.insert(rank);
            }
            TraceEvent::Fast(FastEvent::RingAdopted { epoch, monitor, monitor_incarnation, .. }) => {
                let key = (*epoch, *monitor, *monitor_incarnation);
                configuration.insert(rank, key);
                // A configuration whose formation the trace lacks counts as the whole team.
                ring_of.insert(rank, rings_formed.get(&key).cloned());
            }
            TraceEvent::Fast(FastEvent::RingFormed { removed, .. }) if scope == ExclusionScope::SharedRing => {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn record(rank: u16, event: FastEvent) -> TraceRecord {
        TraceRecord { t_ms: 1, rank: Some(Rank(rank)), event: TraceEvent::Fast(event) }
    }
    fn formed(rank: u16, ring: &[u16]) -> TraceRecord {
        let ring = ring.iter().copied().map(Rank).collect();
        record(rank, FastEvent::RingFormed { epoch: 1, ring, removed: Vec::new(), resume_from: Rank(rank) })
    }
    fn adopted(rank: u16, monitor: u16) -> TraceRecord {
        record(rank, FastEvent::RingAdopted { epoch: 1, monitor: Rank(monitor), monitor_incarnation: Incarnation(0), cleared_flags: 0 })
    }
    fn selected(rank: u16) -> TraceRecord {
        record(rank, FastEvent::TargetSelected { cell: Some(Cell::new(3, 4)), seq: 9 })
    }

    #[test]
    fn robots_of_one_ring_never_share_a_target_and_robots_of_rings_apart_are_not_held_to_it() {
        // The whole team is one ring until a configuration says otherwise.
        assert!(check_mutual_exclusion(&[selected(0), selected(1)]).is_err());
        let one_ring = [formed(0, &[0, 1]), adopted(0, 0), adopted(1, 0), selected(0), selected(1)];
        assert!(check_mutual_exclusion(&one_ring).is_err());
        // A fleet split into two rings (each formed by its own monitor).
        let split = [formed(0, &[0]), adopted(0, 0), formed(1, &[1]), adopted(1, 1), selected(0), selected(1)];
        assert!(check_mutual_exclusion(&split).is_ok());
        // A joiner (rank 2) both rings listed is in the one it adopted, and held to it there.
        let listed_by_both = [formed(0, &[0, 2]), adopted(0, 0), formed(1, &[1, 2]), adopted(1, 1), adopted(2, 1)];
        let beside_the_other_ring = [listed_by_both.to_vec(), vec![selected(0), selected(2)]].concat();
        assert!(check_mutual_exclusion(&beside_the_other_ring).is_ok());
        let within_its_ring = [listed_by_both.to_vec(), vec![selected(1), selected(2)]].concat();
        let error = check_mutual_exclusion(&within_its_ring).unwrap_err();
        assert!(error.contains("robot 2 selected (3, 4) (token 9) while robot 1 held it"), "{error}");
    }
}
