//! Failures and recovery times, read off a trace, identically for both hosts.
//!
//! A failure's recovery time runs from the kill to the first token accepted by a survivor in a
//! ring configuration that no longer contains the dead robot: the moment the survivors are back
//! to normal operation (thesis 5.7.2). A failure the fleet never had to recover from (coverage
//! completed first) has no recovery time.

use coord::coverage::fast::FastEvent;
use coord::coverage::Rank;
use coord::trace::{HostEvent, TraceEvent, TraceRecord};
use serde::{Deserialize, Serialize};

/// One kill, as metrics.json reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Failure {
    /// The robot killed.
    pub rank: Rank,
    /// The iteration during which it was killed.
    pub at_iteration: u64,
}

/// The failures in `trace` and, for each, its recovery time in the trace's milliseconds.
pub fn recovery_times(trace: &[TraceRecord]) -> (Vec<Failure>, Vec<Option<u64>>) {
    let mut failures = Vec::new();
    let mut recoveries = Vec::new();
    for (i, record) in trace.iter().enumerate() {
        let (Some(rank), TraceEvent::Host(HostEvent::Killed { round, .. })) = (record.rank, &record.event) else {
            continue;
        };
        failures.push(Failure { rank, at_iteration: *round });
        let mut excluding_epoch = None;
        let mut recovered = None;
        for later in &trace[i + 1..] {
            match (&later.event, excluding_epoch) {
                (TraceEvent::Fast(FastEvent::RingFormed { epoch, ring, .. }), None) if !ring.contains(&rank) => {
                    excluding_epoch = Some(*epoch);
                }
                (TraceEvent::Fast(FastEvent::TokenAccepted { epoch, .. }), Some(needed)) if *epoch >= needed => {
                    recovered = Some(later.t_ms.saturating_sub(record.t_ms));
                    break;
                }
                _ => {}
            }
        }
        recoveries.push(recovered);
    }
    (failures, recoveries)
}

/// The robots the host removed because the others took them for dead (`excluded` in
/// metrics.json), with the iteration of each removal.
pub fn exclusions(trace: &[TraceRecord]) -> Vec<Failure> {
    trace
        .iter()
        .filter_map(|record| match (record.rank, &record.event) {
            (Some(rank), TraceEvent::Host(HostEvent::Excluded { round, .. })) => Some(Failure { rank, at_iteration: *round }),
            _ => None,
        })
        .collect()
}
