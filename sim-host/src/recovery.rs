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
    let mut tally = RecoveryTally::default();
    for record in trace {
        tally.observe(record);
    }
    tally.finish()
}

/// [`recovery_times`] read record by record, so a host can tally a run whose trace it does not
/// keep: each kill waits for the first ring formed without its robot, then for the first token
/// accepted in that ring's epoch or a later one.
#[derive(Debug, Clone, Default)]
pub struct RecoveryTally {
    failures: Vec<Failure>,
    recoveries: Vec<Option<u64>>,
    /// Kills still waiting: their index in `failures`, the kill's time, and the epoch of the
    /// first ring formed without the robot once one has been.
    waiting: Vec<(usize, u64, Option<u64>)>,
}

impl RecoveryTally {
    /// Takes the next record of the trace.
    pub fn observe(&mut self, record: &TraceRecord) {
        // The kills before this record see it first; a kill sees only the records after it.
        let failures = &self.failures;
        let recoveries = &mut self.recoveries;
        self.waiting.retain_mut(|(index, killed_at, excluding_epoch)| {
            let rank = failures[*index].rank;
            match (&record.event, *excluding_epoch) {
                (TraceEvent::Fast(FastEvent::RingFormed { epoch, ring, .. }), None) if !ring.contains(&rank) => {
                    *excluding_epoch = Some(*epoch);
                    true
                }
                (TraceEvent::Fast(FastEvent::TokenAccepted { epoch, .. }), Some(needed)) if *epoch >= needed => {
                    recoveries[*index] = Some(record.t_ms.saturating_sub(*killed_at));
                    false
                }
                _ => true,
            }
        });
        if let (Some(rank), TraceEvent::Host(HostEvent::Killed { round, .. })) = (record.rank, &record.event) {
            self.waiting.push((self.failures.len(), record.t_ms, None));
            self.failures.push(Failure { rank, at_iteration: *round });
            self.recoveries.push(None);
        }
    }

    /// The failures and their recovery times (None for a kill never recovered from).
    pub fn finish(self) -> (Vec<Failure>, Vec<Option<u64>>) {
        (self.failures, self.recoveries)
    }
}

/// The robots the host removed because the others took them for dead (`excluded` in
/// metrics.json), with the iteration of each removal.
pub fn exclusions(trace: &[TraceRecord]) -> Vec<Failure> {
    trace.iter().filter_map(exclusion).collect()
}

/// The removal `record` reports, if it reports one ([`exclusions`] record by record).
pub fn exclusion(record: &TraceRecord) -> Option<Failure> {
    match (record.rank, &record.event) {
        (Some(rank), TraceEvent::Host(HostEvent::Excluded { round, .. })) => Some(Failure { rank, at_iteration: *round }),
        _ => None,
    }
}
