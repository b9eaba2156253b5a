//! The one node interface every host drives.
//!
//! A node of either family takes five kinds of input ([`Input`]: start, a peer's message, an
//! observation of its body or of the world, a timeout, a peer declared down) and produces four
//! kinds of output ([`Output`]: a message to a peer, a command to its body, an event for the
//! trace, and a hold: "I am busy for this long"). A family fixes the types of message,
//! observation, command and event; the host moves them without looking inside. The one thing a
//! host needs to know about an event is whether it is a [`Milestone`] (an iteration began, the
//! token was taken), which the fault schedule keys on; the family says so
//! ([`Family::milestone`]), so the host never matches on an algorithm's events.

use serde::{Deserialize, Serialize};

use crate::coverage::fast::Incarnation;
use crate::coverage::node::{CoverageMessage, CoverageNode, NodeEvent, NodeOutput};
use crate::coverage::{BodyCommand, Rank, SenseReading};
use crate::formation::geometry::Point;
use crate::formation::node::{FormationEvent, FormationMessage, FormationNode, FormationOutput, LocalView};
use crate::time::Millis;

/// A node of a fleet: a robot, or the central node. The central node is whatever one process
/// an algorithm has besides its robots: CAC's and Puig's planner (4.3.3, 4.5-4.8), BSA-CMI's
/// station (5.8), DK's clock (3.4.1). An algorithm without one simply never addresses it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum NodeId {
    /// The robot of this rank.
    Robot(Rank),
    /// The central node.
    Central,
}

impl NodeId {
    /// The robot's rank; `None` for the central node.
    pub fn rank(self) -> Option<Rank> {
        match self {
            NodeId::Robot(rank) => Some(rank),
            NodeId::Central => None,
        }
    }
}

impl std::fmt::Display for NodeId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NodeId::Robot(rank) => write!(f, "robot {rank}"),
            NodeId::Central => f.write_str("the central node"),
        }
    }
}

/// A moment of a run that the fault schedule keys on (thesis 5.9.1: a robot dies when an
/// iteration begins, or while it holds the token).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Milestone {
    /// Iteration `round` began (FAST: the monitor accepted the token).
    IterationBegan(u64),
    /// This node took the token in iteration `round`.
    TokenTaken(u64),
    /// The others took this node for dead and formed a team without it (FAST: a newer ring
    /// configuration left it out); it has stopped, and the host removes it from the mission
    /// ([`crate::host::FaultPlan::fences`]).
    LeftTeam,
    /// A partitioning robot learned its Voronoi cell and begins following its walls (thesis 6.6
    /// step 3): the `walls` moment of a partition kill.
    CellKnown,
    /// A partitioning robot was called for a bid for the first time (step 4): the `auction`
    /// moment of a partition kill.
    FirstCall,
}

/// The types a family of algorithms talks in.
pub trait Family: 'static {
    /// What a node needs to start (a formation robot starts with its first view).
    type Start: std::fmt::Debug;
    /// A message between nodes.
    type Message: std::fmt::Debug + Clone + Send;
    /// What a body or the world reports to a robot.
    type Observation: std::fmt::Debug;
    /// What a robot asks of its body.
    type Command: std::fmt::Debug;
    /// A trace event.
    type Event: std::fmt::Debug + Clone;

    /// Whether `event` is a milestone of the run.
    fn milestone(event: &Self::Event) -> Option<Milestone>;
}

/// An input to a node.
#[derive(Debug)]
pub enum Input<F: Family> {
    /// The mission starts.
    Start(F::Start),
    /// A peer's message.
    Message {
        /// The sender.
        from: NodeId,
        /// The message.
        message: F::Message,
    },
    /// The body or the world reports.
    Observation(F::Observation),
    /// A time the node asked for ([`HostedNode::poll_timeout`]) has come.
    Timeout,
    /// The failure detector declared a peer dead.
    PeerDown {
        /// Who died.
        peer: NodeId,
        /// Which of its processes died, when the reporter knows (a supervisor that reaped its own
        /// child does; a heartbeat timeout or a closed connection does not). A notice of an
        /// incarnation older than one the node has already heard from is about a process that
        /// is already replaced: the notice and the new process's first message come by
        /// different routes, so a live host can deliver them in either order.
        incarnation: Option<Incarnation>,
    },
}

/// An output of a node.
#[derive(Debug, Clone)]
pub enum Output<F: Family> {
    /// Send a message to a peer.
    Send {
        /// The receiver.
        to: NodeId,
        /// The message.
        message: F::Message,
    },
    /// Command the body.
    Command(F::Command),
    /// Report an event.
    Event(F::Event),
    /// The node is busy for `ms` (a real robot's computing time in its critical section, 5.9.2):
    /// its later outputs wait, and it takes no input, until the hold ends.
    Hold {
        /// How long.
        ms: u64,
    },
}

/// A node as every host drives it.
pub trait HostedNode<F: Family>: Send {
    /// Takes one input at `now`.
    fn handle(&mut self, now: Millis, input: Input<F>);
    /// The next output, if any.
    fn poll_output(&mut self) -> Option<Output<F>>;
    /// The next instant the node wants a [`Input::Timeout`].
    fn poll_timeout(&self) -> Option<Millis>;
}

/// The coverage algorithms of chapters 4 and 5.
#[derive(Debug)]
pub enum CoverageFamily {}

impl Family for CoverageFamily {
    type Start = ();
    type Message = CoverageMessage;
    type Observation = SenseReading;
    type Command = BodyCommand;
    type Event = NodeEvent;

    fn milestone(event: &NodeEvent) -> Option<Milestone> {
        event.milestone()
    }
}

impl HostedNode<CoverageFamily> for Box<dyn CoverageNode> {
    fn handle(&mut self, now: Millis, input: Input<CoverageFamily>) {
        match input {
            Input::Start(()) => self.handle_start(now),
            Input::Message { from, message } => self.handle_message(now, from, message),
            Input::Observation(reading) => self.handle_body_report(now, reading),
            Input::Timeout => self.handle_timeout(now),
            Input::PeerDown { peer, incarnation } => self.handle_peer_down(now, peer, incarnation),
        }
    }

    fn poll_output(&mut self) -> Option<Output<CoverageFamily>> {
        Some(match self.as_mut().poll_output()? {
            NodeOutput::Send { to, message } => Output::Send { to, message },
            NodeOutput::Body(command) => Output::Command(command),
            NodeOutput::Event(event) => Output::Event(event),
            NodeOutput::Hold { ms } => Output::Hold { ms },
        })
    }

    fn poll_timeout(&self) -> Option<Millis> {
        self.as_ref().poll_timeout()
    }
}

/// The uniform circle formation algorithms of chapter 3.
#[derive(Debug)]
pub enum FormationFamily {}

/// What a formation robot observes.
#[derive(Debug, Clone, PartialEq)]
pub enum FormationObservation {
    /// A new system configuration, in the robot's local frame (3.5.1).
    View(LocalView),
    /// The body reached the destination of the last move.
    Arrived,
}

impl Family for FormationFamily {
    /// A robot starts with its first view of the configuration; the central node (DK's clock)
    /// sees none and starts with `None`.
    type Start = Option<LocalView>;
    type Message = FormationMessage;
    type Observation = FormationObservation;
    type Command = Point;
    type Event = FormationEvent;

    fn milestone(_event: &FormationEvent) -> Option<Milestone> {
        None
    }
}

impl HostedNode<FormationFamily> for Box<dyn FormationNode> {
    fn handle(&mut self, now: Millis, input: Input<FormationFamily>) {
        match input {
            Input::Start(Some(view)) => self.handle_start(now, view),
            Input::Start(None) => self.handle_central_start(now),
            Input::Message { from, message } => self.handle_message(now, from, message),
            Input::Observation(FormationObservation::View(view)) => self.handle_view(now, view),
            Input::Observation(FormationObservation::Arrived) => self.handle_arrived(now),
            Input::Timeout => self.handle_timeout(now),
            Input::PeerDown { peer: NodeId::Robot(rank), .. } => self.handle_peer_removed(now, rank),
            // The clock does not die alone; its robots have nothing to do about it.
            Input::PeerDown { peer: NodeId::Central, .. } => {}
        }
    }

    fn poll_output(&mut self) -> Option<Output<FormationFamily>> {
        Some(match self.as_mut().poll_output()? {
            FormationOutput::Send { to, message } => Output::Send { to, message },
            FormationOutput::MoveTo(point) => Output::Command(point),
            FormationOutput::Event(event) => Output::Event(event),
        })
    }

    fn poll_timeout(&self) -> Option<Millis> {
        self.as_ref().poll_timeout()
    }
}
