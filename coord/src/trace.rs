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
    /// The host removed a robot that the others took for dead and that learned it was left out
    /// ([`crate::host::Milestone::LeftTeam`]); live, its process was killed (fenced).
    Excluded {
        /// The iteration during which it was removed.
        round: u64,
        /// Where its body stopped.
        cell: Option<Cell>,
    },
    /// Every reachable free cell has been visited.
    CoverageComplete {
        /// The iteration of the last first visit.
        round: u64,
    },
}
