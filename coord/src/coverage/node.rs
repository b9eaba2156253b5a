//! One interface for every coverage algorithm (thesis chapters 4 and 5), so that one host runs
//! them all.
//!
//! A [`CoverageNode`] is a robot's decision maker, or the central planner/station of the
//! algorithms that have one (Puig's clustering 4.3.3, CAC's planner 4.5-4.8, BSA-CMI's station
//! 5.8). Hosts feed it a start, body reports, peer messages and timer expiries, and drain its
//! [`NodeOutput`]s. Nothing in here does IO: randomness comes from [`RobotSetup::seed`].
//!
//! Iterations. FAST tags each move with its token round. The asynchronous algorithms tag their
//! moves with round 0, which asks the world to count the iteration by its own step clock: a move
//! starting at `t` belongs to iteration `t / move_ms + 1`. A body's steps never overlap, so every
//! robot makes at most one move per iteration, which is the definition the thesis's comparison
//! needs (an iteration is one step in which every live robot moves at most once).

use serde::{Deserialize, Serialize};

use crate::coverage::fast::{FastConfig, FastEvent, FastMessage, FastRobot, FastTiming, Output as FastOutput, PreferredDirection};
use crate::coverage::{bsa, burgard, cac, puig, yamauchi, BodyCommand, Rank, SenseReading};
use crate::grid::{Cell, GridSize};
use crate::time::Millis;

/// The round a move is tagged with when the world should count its iteration by the step clock.
pub const WORLD_COUNTS_ROUND: u64 = 0;

/// Who a node talks to: a robot or the central node ([`crate::host::NodeId`]).
pub type Peer = crate::host::NodeId;

/// The coverage algorithms, as `--algorithm` names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// Yamauchi 1998, nearest frontier (4.3.1).
    Yamauchi,
    /// Burgard et al. 2005, coordinated utility/cost frontier assignment (4.3.2).
    Burgard,
    /// Puig et al. 2011, K-means dispersion (4.3.3).
    Puig,
    /// Clustering, Assignment and Coverage (4.5-4.8).
    Cac,
    /// Backtracking spiral, each robot for itself on a shared map (5.3.1).
    Bsa,
    /// BSA with auctions for backtracking points (5.3.2).
    BsaCm,
    /// BSA-CM improved: a central station holds the backtracking list (5.8).
    BsaCmi,
    /// Frontier Allocation Synchronized by Token passing (5.4-5.7).
    Fast,
}

impl Algorithm {
    /// Every algorithm, in the order the thesis introduces them.
    pub const ALL: [Algorithm; 8] = [
        Algorithm::Yamauchi,
        Algorithm::Burgard,
        Algorithm::Puig,
        Algorithm::Cac,
        Algorithm::Bsa,
        Algorithm::BsaCm,
        Algorithm::BsaCmi,
        Algorithm::Fast,
    ];

    /// The name `--algorithm` takes.
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Yamauchi => "yamauchi",
            Algorithm::Burgard => "burgard",
            Algorithm::Puig => "puig",
            Algorithm::Cac => "cac",
            Algorithm::Bsa => "bsa",
            Algorithm::BsaCm => "bsa-cm",
            Algorithm::BsaCmi => "bsa-cmi",
            Algorithm::Fast => "fast",
        }
    }

    /// Parses a name produced by [`Algorithm::name`].
    pub fn parse(name: &str) -> Option<Algorithm> {
        Algorithm::ALL.into_iter().find(|a| a.name() == name)
    }

    /// Whether the algorithm runs a central planner or station beside the robots.
    pub fn has_planner(self) -> bool {
        matches!(self, Algorithm::Puig | Algorithm::Cac | Algorithm::BsaCmi)
    }
}

impl std::fmt::Display for Algorithm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A message between coverage nodes: one variant per algorithm family.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum CoverageMessage {
    /// FAST's token ring.
    Fast(FastMessage),
    /// Yamauchi's map broadcasts.
    Yamauchi(yamauchi::Message),
    /// Burgard's coordination.
    Burgard(burgard::Message),
    /// Puig's planner and robots.
    Puig(puig::Message),
    /// CAC's planner and robots.
    Cac(cac::Message),
    /// BSA, BSA-CM and BSA-CMI.
    Bsa(bsa::Message),
}

/// Progress that the non-FAST algorithms report for the trace.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CoverageEvent {
    /// The robot's goal changed (None: it has none and waits).
    GoalSet {
        /// The new goal.
        cell: Option<Cell>,
    },
    /// A planner computed an allocation.
    PlanComputed {
        /// How many regions or clusters it made.
        clusters: usize,
        /// How many robots it assigned.
        robots: usize,
    },
    /// Something algorithm-specific worth a trace line (an auction won, a reservation).
    Note {
        /// What happened.
        what: String,
    },
    /// The node sees nothing left to cover and stops.
    Done,
    /// A CAC robot passed a stage of its activation cycle (Algorithm 4.2): what the idle-time
    /// counts of docs/results/coverage.md are computed from.
    Cycle {
        /// The activation cycle the stage belongs to (0: start-up).
        activation: u64,
        /// Which stage.
        stage: cac::CycleStage,
    },
}

/// A trace event from any coverage node.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum NodeEvent {
    /// From a FAST node.
    Fast(FastEvent),
    /// From any other algorithm.
    Coverage(CoverageEvent),
}

impl NodeEvent {
    /// What the event means to the fault schedule (5.9.1): FAST's `round_started` begins an
    /// iteration, its `token_accepted` takes the token. Every other event is none of the host's
    /// business.
    pub fn milestone(&self) -> Option<crate::host::Milestone> {
        match self {
            NodeEvent::Fast(event) => event.milestone(),
            NodeEvent::Coverage(_) => None,
        }
    }
}

/// What a node asks its host to do.
#[derive(Debug, Clone, PartialEq)]
pub enum NodeOutput {
    /// Send a message (a broadcast is one `Send` per receiver).
    Send {
        /// The receiver.
        to: Peer,
        /// The message.
        message: CoverageMessage,
    },
    /// Command this robot's body. Planners never do.
    Body(BodyCommand),
    /// Record an event in the trace.
    Event(NodeEvent),
    /// The node is busy for `ms` before its later outputs (FAST's critical section on a real
    /// robot, 5.9.2: [`RobotSetup::token_hold_ms`]); see [`crate::host::Output::Hold`].
    Hold {
        /// How long.
        ms: u64,
    },
}

/// A coverage robot or planner, hosted by a process or by the simulated host.
///
/// Every `handle_*` call may queue outputs; drain [`CoverageNode::poll_output`] after each, and
/// call [`CoverageNode::handle_timeout`] once [`CoverageNode::poll_timeout`]'s instant has come.
pub trait CoverageNode: Send {
    /// The team is set up. A robot senses its start cell; a planner may plan.
    fn handle_start(&mut self, now: Millis);
    /// The body finished sensing, after the start or after a step.
    fn handle_body_report(&mut self, now: Millis, reading: SenseReading);
    /// A message from a peer.
    fn handle_message(&mut self, now: Millis, from: Peer, message: CoverageMessage);
    /// Fires every timer due at or before `now`. Nodes without timers keep the default.
    fn handle_timeout(&mut self, _now: Millis) {}
    /// The host's failure detector declared `peer` dead (a closed connection, a dead iceoryx2
    /// node, a silent heartbeat); `incarnation` is the process that died, when the reporter
    /// knows it. Algorithms that do not use it ignore it; FAST starts its beacon round at once
    /// instead of waiting for its token timeout.
    fn handle_peer_down(&mut self, _now: Millis, _peer: Peer, _incarnation: Option<crate::coverage::fast::Incarnation>) {}
    /// The next output, if any.
    fn poll_output(&mut self) -> Option<NodeOutput>;
    /// The earliest instant the node wants [`CoverageNode::handle_timeout`] called (never, by
    /// default).
    fn poll_timeout(&self) -> Option<Millis> {
        None
    }
    /// Whether the node sees coverage as complete and has stopped.
    fn is_finished(&self) -> bool;
    /// The node's map of the terrain, if it keeps one the host may read (FAST's local map); the
    /// fault search checks with it that nothing visited is forgotten. `None` by default.
    fn coverage_map(&self) -> Option<&crate::coverage::map::CoverageMap> {
        None
    }
}

/// Tuning of the algorithms whose thesis description leaves a parameter open. Each struct's
/// fields name the thesis section they come from; docs/algorithms.md gives the values chosen.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlgorithmParams {
    /// Yamauchi (4.3.1).
    pub yamauchi: yamauchi::Params,
    /// Burgard (4.3.2).
    pub burgard: burgard::Params,
    /// Puig (4.3.3).
    pub puig: puig::Params,
    /// CAC (4.5-4.8).
    pub cac: cac::Params,
    /// BSA, BSA-CM, BSA-CMI (5.3, 5.8).
    pub bsa: bsa::Params,
    /// FAST (5.4-5.7).
    pub fast: crate::coverage::fast::Params,
}

/// A combination of parameters that no algorithm can honour, found by
/// [`AlgorithmParams::validate`] before any node is built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParamsError {
    /// `[params.bsa] plan_through_unknown = true`. BSA's spiral steps only onto sensed
    /// 4-neighbours, so there is nothing to plan there; its one planned path, the return to a
    /// backtracking point, is computed once when the point is chosen and then walked without a
    /// re-plan, so a path through unknown cells would walk into the first obstacle on it. The
    /// switch would need a re-planning return that the thesis's BSA does not have.
    #[error(
        "[params.bsa] plan_through_unknown = true is refused: BSA's spiral steps onto sensed neighbours only, and its return to a backtracking point walks a path fixed when the point is chosen, without re-planning, so a path through unknown cells would walk into obstacles (docs/algorithms.md, BSA)"
    )]
    BsaCannotPlanThroughUnknown,
}

impl AlgorithmParams {
    /// Refuses the combinations no algorithm can honour ([`ParamsError`]). Hosts call it when
    /// they resolve a run or a sweep, so bad input is a named error and never a wrong run.
    pub fn validate(&self) -> Result<(), ParamsError> {
        if self.bsa.plan_through_unknown {
            return Err(ParamsError::BsaCannotPlanThroughUnknown);
        }
        Ok(())
    }
}

/// Everything a robot node is configured with at start-up.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotSetup {
    /// This robot's rank.
    pub rank: Rank,
    /// Every robot of the team at start-up, including this one.
    pub team: Vec<Rank>,
    /// The grid's dimensions (its content is discovered by sensing).
    pub size: GridSize,
    /// θ_P (FAST 5.6.3; BSA's spiral also starts from it).
    pub preferred_direction: PreferredDirection,
    /// FAST's τ1 and τ2.
    pub fast_timing: FastTiming,
    /// Seed for the node's own random number generator.
    pub seed: u64,
    /// Algorithm parameters.
    pub params: AlgorithmParams,
    /// How long FAST holds the token after accepting it: the emulated computing time of a real
    /// robot's critical section (5.9.2 measured 0.654 s; 0 by default). The node says so with a
    /// [`NodeOutput::Hold`] right after its `token_accepted` event.
    pub token_hold_ms: u64,
    /// `None`: a robot of the team at network set-up. `Some(incarnation)`: a robot started
    /// later (restarted, or added), which joins the running fleet as that incarnation (FAST:
    /// [`crate::coverage::fast::join`]; the other algorithms start as they always do).
    pub join: Option<crate::coverage::fast::Incarnation>,
}

/// Everything a planner or station is configured with at start-up.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerSetup {
    /// The robots it serves.
    pub team: Vec<Rank>,
    /// The grid's dimensions.
    pub size: GridSize,
    /// Seed for the planner's random number generator (K-means initialisation).
    pub seed: u64,
    /// Algorithm parameters.
    pub params: AlgorithmParams,
}

/// The robot node of `algorithm`.
pub fn robot_node(algorithm: Algorithm, setup: &RobotSetup) -> Box<dyn CoverageNode> {
    match algorithm {
        Algorithm::Fast => Box::new(FastNode {
            robot: FastRobot::new(FastConfig {
                rank: setup.rank,
                team: setup.team.clone(),
                size: setup.size,
                preferred_direction: setup.preferred_direction,
                timing: setup.fast_timing,
                reselect: setup.params.fast.reselect,
                path_cells: crate::coverage::paths::PathCells::through_unknown(setup.params.fast.plan_through_unknown),
                join: setup.join,
            }),
            token_hold_ms: setup.token_hold_ms,
            hold_next: false,
        }),
        Algorithm::Yamauchi => Box::new(yamauchi::Robot::new(setup)),
        Algorithm::Burgard => Box::new(burgard::Robot::new(setup)),
        Algorithm::Puig => Box::new(puig::Robot::new(setup)),
        Algorithm::Cac => Box::new(cac::Robot::new(setup)),
        Algorithm::Bsa | Algorithm::BsaCm | Algorithm::BsaCmi => Box::new(bsa::Robot::new(algorithm, setup)),
    }
}

/// The planner or station of `algorithm`, if it has one.
pub fn planner_node(algorithm: Algorithm, setup: &PlannerSetup) -> Option<Box<dyn CoverageNode>> {
    match algorithm {
        Algorithm::Puig => Some(Box::new(puig::Planner::new(setup))),
        Algorithm::Cac => Some(Box::new(cac::Planner::new(setup))),
        Algorithm::BsaCmi => Some(Box::new(bsa::Station::new(setup))),
        _ => None,
    }
}

/// FAST behind the common interface. Messages of other families are ignored.
struct FastNode {
    robot: FastRobot,
    token_hold_ms: u64,
    /// The last output was `token_accepted`: the hold comes next.
    hold_next: bool,
}

impl CoverageNode for FastNode {
    fn handle_start(&mut self, now: Millis) {
        self.robot.handle_start(now);
    }

    fn handle_body_report(&mut self, now: Millis, reading: SenseReading) {
        self.robot.handle_body_report(now, reading);
    }

    fn handle_message(&mut self, now: Millis, from: Peer, message: CoverageMessage) {
        if let (Peer::Robot(from), CoverageMessage::Fast(message)) = (from, message) {
            self.robot.handle_peer_message(now, from, message);
        }
    }

    fn handle_timeout(&mut self, now: Millis) {
        self.robot.handle_timeout(now);
    }

    fn handle_peer_down(&mut self, now: Millis, peer: Peer, incarnation: Option<crate::coverage::fast::Incarnation>) {
        if let Peer::Robot(rank) = peer {
            self.robot.handle_peer_down(now, rank, incarnation);
        }
    }

    fn poll_output(&mut self) -> Option<NodeOutput> {
        if std::mem::take(&mut self.hold_next) {
            return Some(NodeOutput::Hold { ms: self.token_hold_ms });
        }
        Some(match self.robot.poll_output()? {
            FastOutput::Send { to, message } => NodeOutput::Send { to: Peer::Robot(to), message: CoverageMessage::Fast(message) },
            FastOutput::Body(command) => NodeOutput::Body(command),
            FastOutput::Event(event) => {
                self.hold_next = self.token_hold_ms > 0 && matches!(event, FastEvent::TokenAccepted { .. });
                NodeOutput::Event(NodeEvent::Fast(event))
            }
        })
    }

    fn poll_timeout(&self) -> Option<Millis> {
        self.robot.poll_timeout()
    }

    fn is_finished(&self) -> bool {
        self.robot.is_finished()
    }

    fn coverage_map(&self) -> Option<&crate::coverage::map::CoverageMap> {
        Some(self.robot.map())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bsa_refuses_to_plan_through_unknown_cells_by_name() {
        assert_eq!(AlgorithmParams::default().validate(), Ok(()));
        let mut params = AlgorithmParams::default();
        params.yamauchi.plan_through_unknown = true;
        params.burgard.plan_through_unknown = true;
        params.puig.plan_through_unknown = true;
        params.cac.plan_through_unknown = true;
        params.fast.plan_through_unknown = true;
        assert_eq!(params.validate(), Ok(()));
        params.bsa.plan_through_unknown = true;
        assert_eq!(params.validate(), Err(ParamsError::BsaCannotPlanThroughUnknown));
    }
}
