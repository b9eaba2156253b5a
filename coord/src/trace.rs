//! The run trace: one record per event, the same shape whichever host ran the fleet, so a live
//! run and a simulated one can be compared line by line (`trace.jsonl`).

use serde::{Deserialize, Serialize};

use crate::coverage::fast::FastEvent;
use crate::coverage::node::CoverageEvent;
use crate::coverage::Rank;
use crate::grid::Cell;

/// One line of `trace.jsonl`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TraceRecord {
    /// Milliseconds since the run began (virtual on the simulated host, wall clock otherwise).
    pub t_ms: u64,
    /// The robot the event concerns, if any.
    pub rank: Option<Rank>,
    /// What happened, as `{"kind": {fields}}`, e.g. `{"token_accepted": {"seq": 4, ...}}`.
    pub event: TraceEvent,
}

/// Everything a trace records.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TraceEvent {
    /// Reported by a FAST node.
    Fast(FastEvent),
    /// Reported by a host or the world.
    Host(HostEvent),
    /// Reported by a node of any other coverage algorithm.
    Coverage(CoverageEvent),
}

/// Events that hosts and the world report.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HostEvent {
    /// A robot completed a one-cell step.
    Moved {
        /// Where it came from.
        from: Cell,
        /// Where it now stands.
        to: Cell,
        /// The iteration the step was decided in.
        round: u64,
        /// Whether the cell had been visited before.
        redundant: bool,
    },
    /// The fault schedule killed a robot.
    Killed {
        /// The iteration during which it was killed.
        round: u64,
        /// Where its body stopped.
        cell: Option<Cell>,
    },
    /// The fault schedule froze a robot (live: SIGSTOP; simulated: its inputs wait, its timers
    /// do not fire); it resumes `duration_ms` later with what it held.
    Frozen {
        /// The iteration during which it froze.
        round: u64,
        /// How long it stays frozen.
        duration_ms: u64,
        /// Whether it froze holding the token (a `:token` freeze).
        holding_token: bool,
    },
    /// A frozen robot resumed.
    Thawed {
        /// The iteration during which it resumed.
        round: u64,
    },
    /// The fault schedule restarted a robot (`--restart`): killed if it was alive, then started
    /// again at once as a new incarnation, which joins the fleet (FAST: `coverage::fast::join`);
    /// its body goes on from where it stopped.
    Restarted {
        /// The iteration during which it was restarted.
        round: u64,
        /// The incarnation started.
        incarnation: crate::coverage::fast::Incarnation,
        /// Where its body stands.
        cell: Option<Cell>,
    },
    /// The host removed a robot that the others took for dead and that learned it was left out
    /// ([`crate::host::Milestone::LeftTeam`]); live, its process was killed (fenced).
    Excluded {
        /// The iteration during which it was removed.
        round: u64,
        /// Where its body stopped.
        cell: Option<Cell>,
    },
    /// The operator paused a live run (the control socket's `pause`): from here every node's,
    /// the world's and the orchestrator's mission clock stands still. The record's `t_ms` is the
    /// wall clock, which runs on.
    Paused {
        /// The iteration during which it was paused.
        round: u64,
        /// The mission's clock at the pause: milliseconds since the run began, less every
        /// earlier pause.
        mission_ms: u64,
    },
    /// The operator resumed a paused live run; every mission clock goes on from where it stood.
    Resumed {
        /// The iteration during which it was resumed.
        round: u64,
        /// The mission's clock at the resume (the same as at its pause).
        mission_ms: u64,
        /// How long the pause lasted on the wall clock.
        paused_ms: u64,
    },
    /// Every reachable free cell has been visited.
    CoverageComplete {
        /// The iteration of the last first visit.
        round: u64,
    },
}

/// How much of a run's trace is written (`--trace`, `trace = "..."` in a run config).
///
/// The level decides only what reaches `trace.jsonl`: hosts tally their metrics from every
/// record as it happens, so `metrics.json` is the same at every level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TraceLevel {
    /// Every record (the default).
    #[default]
    Full,
    /// Everything but the records every step makes ([`TraceRecord::is_per_step`]): kills,
    /// freezes, exclusions, ring formations, dropped tokens, plans and completion.
    Events,
    /// No trace file.
    None,
}

impl TraceLevel {
    /// Whether a trace at this level holds `record`.
    pub fn keeps(self, record: &TraceRecord) -> bool {
        match self {
            TraceLevel::Full => true,
            TraceLevel::Events => !record.is_per_step(),
            TraceLevel::None => false,
        }
    }

    /// The level's name, as `--trace` takes it.
    pub fn name(self) -> &'static str {
        match self {
            TraceLevel::Full => "full",
            TraceLevel::Events => "events",
            TraceLevel::None => "none",
        }
    }
}

/// A `--trace` value that is none of `full`, `events`, `none`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown trace level {0:?} (expected full, events or none)")]
pub struct UnknownTraceLevel(pub String);

impl std::str::FromStr for TraceLevel {
    type Err = UnknownTraceLevel;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text {
            "full" => Ok(TraceLevel::Full),
            "events" => Ok(TraceLevel::Events),
            "none" => Ok(TraceLevel::None),
            other => Err(UnknownTraceLevel(other.to_owned())),
        }
    }
}

impl TraceRecord {
    /// Whether this is one of the records a run makes at every step, whose number grows with
    /// the map: moves, and FAST's token passes, target choices, iteration starts and beacons, or
    /// another algorithm's goal changes. [`TraceLevel::Events`] leaves them out.
    pub fn is_per_step(&self) -> bool {
        match &self.event {
            TraceEvent::Host(event) => matches!(event, HostEvent::Moved { .. }),
            TraceEvent::Fast(event) => matches!(
                event,
                FastEvent::RoundStarted { .. }
                    | FastEvent::TokenAccepted { .. }
                    | FastEvent::TargetSelected { .. }
                    | FastEvent::TokenReleased { .. }
                    | FastEvent::BeaconIssued { .. }
                    | FastEvent::BeaconAcknowledged { .. }
            ),
            TraceEvent::Coverage(event) => matches!(event, CoverageEvent::GoalSet { .. }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(event: TraceEvent) -> TraceRecord {
        TraceRecord { t_ms: 7, rank: Some(Rank(1)), event }
    }

    #[test]
    fn events_leave_out_moves_and_token_passes_but_keep_kills_and_rings() {
        let moved = record(TraceEvent::Host(HostEvent::Moved { from: Cell::new(0, 0), to: Cell::new(0, 1), round: 3, redundant: false }));
        let accepted = record(TraceEvent::Fast(FastEvent::TokenAccepted { seq: 1, round: 3, epoch: 0, from: Rank(0) }));
        let killed = record(TraceEvent::Host(HostEvent::Killed { round: 3, cell: None }));
        let ring =
            record(TraceEvent::Fast(FastEvent::RingFormed { epoch: 1, ring: vec![Rank(0)], removed: vec![Rank(1)], resume_from: Rank(0) }));
        let done = record(TraceEvent::Coverage(CoverageEvent::Done));
        for kept in [&killed, &ring, &done] {
            assert!(TraceLevel::Events.keeps(kept) && TraceLevel::Full.keeps(kept) && !TraceLevel::None.keeps(kept), "{kept:?}");
        }
        for dropped in [&moved, &accepted] {
            assert!(!TraceLevel::Events.keeps(dropped) && TraceLevel::Full.keeps(dropped), "{dropped:?}");
        }
    }

    #[test]
    fn levels_parse_by_name_and_refuse_others() {
        for level in [TraceLevel::Full, TraceLevel::Events, TraceLevel::None] {
            assert_eq!(level.name().parse::<TraceLevel>(), Ok(level));
        }
        assert_eq!("some".parse::<TraceLevel>(), Err(UnknownTraceLevel("some".into())));
    }
}
