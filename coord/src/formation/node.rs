//! One interface for the formation algorithms of thesis chapter 3 (STATE 3.5, DK 3.4.1, and the
//! leader and token variants of 3.3), so that one host runs them all.
//!
//! The model is the thesis's Look-Compute-Move cycle (3.5.1-3.5.4): a robot, when its schedule
//! activates it, looks at the current system configuration (CSC) *in its own local frame*
//! ([`LocalView`]: positions only, in a frame that differs from every other robot's by rotation,
//! translation and scale but not handedness), computes a destination, and moves there; the
//! activation ends when the body reports arrival (or at once, for a robot that decides to stay:
//! a silent activation, which still counts). Schedules are messages: STATE's neighbours
//! synchronise by the dining philosophers ([`super::philosophers`]); DK's robots answer the ticks
//! of a clock node ([`FormationPeer::Clock`]).
//!
//! Nothing in here does IO; time is [`Millis`] of the host's clock (virtual on the simulated
//! host), and randomness comes from a seed in the setup.

use serde::{Deserialize, Serialize};

use crate::coverage::Rank;
use crate::formation::geometry::Point;
use crate::formation::philosophers::PhilosopherMessage;
use crate::time::Millis;

/// A robot's unique id (thesis 3.5.1: robots are distinguishable).
pub type RobotId = Rank;

/// The CSC as one robot sees it: every live robot's position in this robot's local frame, its
/// own included, sorted by id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocalView {
    /// Who is looking.
    pub me: RobotId,
    /// `(id, position)` of every live robot, in `me`'s frame.
    pub robots: Vec<(RobotId, Point)>,
}

impl LocalView {
    /// This robot's own position in its frame.
    pub fn my_position(&self) -> Option<Point> {
        self.position_of(self.me)
    }

    /// A robot's position in this frame.
    pub fn position_of(&self, id: RobotId) -> Option<Point> {
        self.robots.iter().find(|(r, _)| *r == id).map(|(_, p)| *p)
    }
}

/// Who a formation node talks to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum FormationPeer {
    /// The robot node with this id.
    Robot(RobotId),
    /// DK's clock node, which sends the probabilistic schedule's ticks (3.5.4 (a)).
    Clock,
}

/// Who a DK tick activates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum TickActivation {
    /// Every robot activates independently with this probability P_r (3.8).
    Probability(f64),
    /// Exactly this robot activates: how the thesis's "P_r = 0" runs are run here, since taken
    /// literally P_r = 0 activates nobody ever (the clock picks one robot per tick uniformly).
    Only(RobotId),
}

/// Messages between formation nodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum FormationMessage {
    /// STATE's dining-philosophers traffic between ring neighbours.
    Philosopher(PhilosopherMessage),
    /// DK: the clock's tick `number`.
    Tick {
        /// Tick number, from 1.
        number: u64,
        /// Who may activate.
        activation: TickActivation,
    },
    /// DK: a robot is done with tick `number` (activated and arrived, or not activated).
    TickDone {
        /// The tick answered.
        number: u64,
        /// Whether the robot activated in this tick.
        activated: bool,
    },
}

/// Trace events of formation nodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FormationEvent {
    /// The robot began an activation cycle (it looked at the CSC).
    ActivationStarted,
    /// The activation ended; `moved` is false for a silent one.
    ActivationEnded {
        /// Whether the robot moved.
        moved: bool,
    },
    /// The clock sent a tick.
    TickSent {
        /// Tick number.
        number: u64,
    },
}

/// What a formation node asks its host to do.
#[derive(Debug, Clone, PartialEq)]
pub enum FormationOutput {
    /// Send a message.
    Send {
        /// The receiver.
        to: FormationPeer,
        /// The message.
        message: FormationMessage,
    },
    /// Drive the body to this point of the robot's *local* frame; the host converts it and
    /// reports [`FormationNode::handle_arrived`] when the body gets there.
    MoveTo(Point),
    /// Record an event.
    Event(FormationEvent),
}

/// A formation robot or the DK clock, hosted by a process or by the simulated host.
pub trait FormationNode: Send {
    /// The team is set up; `view` is the first CSC the robot sees (the clock gets an empty one).
    fn handle_start(&mut self, now: Millis, view: LocalView);
    /// A new CSC was published (after any body moved, or a robot was removed).
    fn handle_view(&mut self, now: Millis, view: LocalView);
    /// The body reached the point of the last [`FormationOutput::MoveTo`].
    fn handle_arrived(&mut self, now: Millis);
    /// A message from a peer.
    fn handle_message(&mut self, now: Millis, from: FormationPeer, message: FormationMessage);
    /// A peer is gone (its process died): neighbours regenerate forks, the clock stops waiting.
    fn handle_peer_removed(&mut self, now: Millis, peer: RobotId);
    /// Fires the timers due at or before `now`. Nodes without timers keep the default.
    fn handle_timeout(&mut self, _now: Millis) {}
    /// The next output, if any.
    fn poll_output(&mut self) -> Option<FormationOutput>;
    /// The earliest instant the node wants [`FormationNode::handle_timeout`] called (never, by
    /// default).
    fn poll_timeout(&self) -> Option<Millis> {
        None
    }
}

/// Everything a formation robot is configured with.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationSetup {
    /// This robot.
    pub me: RobotId,
    /// Every robot at start-up.
    pub team: Vec<RobotId>,
    /// Seed of the node's own generator (DK's activation draws).
    pub seed: u64,
    /// Angles within this are equal (rad) in the algorithm's decisions.
    pub angle_tolerance_rad: f64,
}

/// The formation algorithms a fleet can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FormationAlgorithm {
    /// STATE (3.5) under the order-preserving schedule.
    State,
    /// DK (3.4.1) under the clock's probabilistic schedule.
    Dk,
}

impl FormationAlgorithm {
    /// Every algorithm, in the order reports list them.
    pub const ALL: [FormationAlgorithm; 2] = [FormationAlgorithm::State, FormationAlgorithm::Dk];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            FormationAlgorithm::State => "state",
            FormationAlgorithm::Dk => "dk",
        }
    }

    /// Parses a name produced by [`FormationAlgorithm::name`].
    pub fn parse(name: &str) -> Option<FormationAlgorithm> {
        FormationAlgorithm::ALL.into_iter().find(|a| a.name() == name)
    }

    /// Whether the fleet has a clock node (DK's global clock).
    pub fn has_clock(self) -> bool {
        matches!(self, FormationAlgorithm::Dk)
    }

    /// The leader of `team` for the leader-follower variants, which is not part of the pattern;
    /// `None` for the algorithms where every robot is.
    pub fn leader(self, _team: &[RobotId]) -> Option<RobotId> {
        None
    }
}

/// The formation node of robot `setup.me` for `algorithm`.
pub fn formation_robot(algorithm: FormationAlgorithm, setup: &FormationSetup) -> Box<dyn FormationNode> {
    match algorithm {
        FormationAlgorithm::State => Box::new(crate::formation::state::StateRobot::new(setup)),
        FormationAlgorithm::Dk => Box::new(crate::formation::dk::DkRobot::new(setup)),
    }
}

/// The clock node of `team`, for the algorithms that have one ([`FormationAlgorithm::has_clock`]).
pub fn formation_clock(
    algorithm: FormationAlgorithm,
    team: &[RobotId],
    activation_probability: f64,
    seed: u64,
) -> Option<Box<dyn FormationNode>> {
    algorithm
        .has_clock()
        .then(|| Box::new(crate::formation::dk::DkClock::new(team, activation_probability, seed)) as Box<dyn FormationNode>)
}
