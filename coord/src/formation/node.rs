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
//! of a clock node ([`FormationPeer::Central`]).
//!
//! Nothing in here does IO; time is [`Millis`] of the host's clock (virtual on the simulated
//! host), and randomness comes from a seed in the setup.

use std::sync::{Arc, OnceLock};

use serde::{Deserialize, Serialize};

use crate::coverage::Rank;
use crate::formation::geometry::{Frame, Point};
use crate::formation::philosophers::PhilosopherMessage;
use crate::time::Millis;

/// A robot's unique id (thesis 3.5.1: robots are distinguishable).
pub type RobotId = Rank;

/// The published CSC in the world's frame, as a host holds it: shared by every robot's
/// [`LocalView`] of it, and stamped with a version that changes exactly when the positions do.
///
/// Why it exists (thesis 3.6.2.2): a robot pulls the configuration when it is activated; it does
/// not need the CSC in its frame every time a body arrives. A host therefore hands each node a
/// view that shares this one copy, and a node pays for the conversion into its frame only when
/// it looks ([`LocalView::robots`]). Without it, every publication cost `N` conversions of `N`
/// positions.
#[derive(Debug, Clone)]
pub struct PublishedCsc {
    version: u64,
    robots: Arc<[(RobotId, Point)]>,
}

impl PublishedCsc {
    /// The first publication: `robots` in the world's frame, sorted by id.
    pub fn new(robots: Vec<(RobotId, Point)>) -> Self {
        PublishedCsc { version: 0, robots: robots.into() }
    }

    /// Publishes `robots`; returns whether anything differs from the current publication. The
    /// version is bumped only then, so two views of one version show the same positions.
    pub fn update(&mut self, robots: Vec<(RobotId, Point)>) -> bool {
        if *self.robots == *robots {
            return false;
        }
        self.version += 1;
        self.robots = robots.into();
        true
    }

    /// The positions, in the world's frame.
    pub fn robots(&self) -> &[(RobotId, Point)] {
        &self.robots
    }

    /// The version: bumped by every [`PublishedCsc::update`] that changed something.
    pub fn version(&self) -> u64 {
        self.version
    }
}

/// The CSC as one robot sees it: every live robot's position in this robot's local frame, its
/// own included, sorted by id.
///
/// Either given directly in the local frame ([`LocalView::new`]), or a published CSC with the
/// robot's frame ([`LocalView::published`]), converted the first time the positions are asked
/// for and then kept (clones share the conversion).
#[derive(Debug, Clone)]
pub struct LocalView {
    /// Who is looking.
    pub me: RobotId,
    inner: Arc<ViewInner>,
}

#[derive(Debug)]
struct ViewInner {
    /// The publication and the frame it is converted with; `None` for a view given locally.
    source: Option<(PublishedCsc, Frame)>,
    robots: OnceLock<Vec<(RobotId, Point)>>,
}

impl LocalView {
    /// A view of `robots`, already in `me`'s frame.
    pub fn new(me: RobotId, robots: Vec<(RobotId, Point)>) -> Self {
        LocalView { me, inner: Arc::new(ViewInner { source: None, robots: OnceLock::from(robots) }) }
    }

    /// `me`'s view of `csc`, through `frame` (`me`'s frame in the world's coordinates); nothing
    /// is converted until the positions are asked for.
    pub fn published(me: RobotId, frame: Frame, csc: &PublishedCsc) -> Self {
        LocalView { me, inner: Arc::new(ViewInner { source: Some((csc.clone(), frame)), robots: OnceLock::new() }) }
    }

    /// `(id, position)` of every live robot, in `me`'s frame (the Look of 3.5.1).
    pub fn robots(&self) -> &[(RobotId, Point)] {
        self.inner.robots.get_or_init(|| match &self.inner.source {
            Some((csc, frame)) => csc.robots().iter().map(|(id, p)| (*id, frame.to_local(p))).collect(),
            // A local view is created with its positions set; an empty one is the safe reading.
            None => Vec::new(),
        })
    }

    /// Whether this view shows the same positions as `earlier`. Two views of the same
    /// [`PublishedCsc`] (one host's, updated in place) through the same frame compare by
    /// version, without converting anything; any other pair compares positions.
    ///
    /// Comparing versions compares the positions in the world's frame, of which the positions
    /// in a robot's frame are a function: equal world positions give equal local ones. Different
    /// world positions could in principle round to equal local ones, but a body that moves
    /// moves by far more than the rounding of a coordinate.
    pub fn same_positions_as(&self, earlier: &LocalView) -> bool {
        if Arc::ptr_eq(&self.inner, &earlier.inner) {
            return true;
        }
        match (&self.inner.source, &earlier.inner.source) {
            (Some((csc, frame)), Some((earlier_csc, earlier_frame))) if frame == earlier_frame => {
                Arc::ptr_eq(&csc.robots, &earlier_csc.robots)
                    || (csc.version() == earlier_csc.version() && csc.robots() == earlier_csc.robots())
            }
            _ => self.robots() == earlier.robots(),
        }
    }

    /// The version of the publication this view shows, if it is one.
    pub fn version(&self) -> Option<u64> {
        self.inner.source.as_ref().map(|(csc, _)| csc.version())
    }

    /// This robot's own position in its frame.
    pub fn my_position(&self) -> Option<Point> {
        self.position_of(self.me)
    }

    /// A robot's position in this frame.
    pub fn position_of(&self, id: RobotId) -> Option<Point> {
        self.robots().iter().find(|(r, _)| *r == id).map(|(_, p)| *p)
    }
}

impl PartialEq for LocalView {
    fn eq(&self, other: &LocalView) -> bool {
        self.me == other.me && self.robots() == other.robots()
    }
}

/// Who a formation node talks to: a robot or the central node, DK's clock, which sends the
/// probabilistic schedule's ticks (3.5.4 (a)) ([`crate::host::NodeId`]).
pub type FormationPeer = crate::host::NodeId;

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
    /// Leader and token variants (3.3): the leader places the receiver on slot `slot` of
    /// `slots` uniform positions on the SEC of the followers (every live robot but the sender),
    /// slot `k` lying `2πk/slots` counter-clockwise of `first_follower` around the SEC's centre.
    /// An angle, not coordinates, so that each robot converts it in its own frame.
    LeaderAssign {
        /// The leader's planning round (stale rounds are ignored).
        round: u32,
        /// The reference robot, on the SEC, which holds slot 0.
        first_follower: RobotId,
        /// The receiver's slot.
        slot: u32,
        /// The number of slots: the number of followers.
        slots: u32,
    },
    /// Leader and token variants: a follower is idle, having reached (or already standing on)
    /// its slot of `round`, or telling a new leader that it is not moving.
    FollowerDone {
        /// The last round the follower was placed in.
        round: u32,
    },
    /// Token variant (3.3.3): the leader opens the bidding for `followers.len()` slots, laid out
    /// as in [`FormationMessage::LeaderAssign`]; `first_follower` holds slot 0.
    TokenPlan {
        /// The leader's planning round.
        round: u32,
        /// The reference robot, on the SEC.
        first_follower: RobotId,
        /// Every follower of the round, sorted by id.
        followers: Vec<RobotId>,
    },
    /// Token variant: a follower's greedy claim in `stage` of the bidding; `None` from a
    /// follower that does not bid (inside half the SEC radius).
    TokenClaim {
        /// The leader's planning round.
        round: u32,
        /// The bidding stage, from 0.
        stage: u32,
        /// The slot claimed.
        slot: Option<u32>,
    },
    /// Token variant: the token going round the ring of the claimants of `slot`, carrying the
    /// lowest bid so far.
    Token {
        /// The leader's planning round.
        round: u32,
        /// The bidding stage.
        stage: u32,
        /// The contested slot.
        slot: u32,
        /// The claimants, sorted by id; the first started the token and announces the winner.
        ring: Vec<RobotId>,
        /// Who bid lowest so far.
        best: RobotId,
        /// That bid: a distance to the slot, in radii of the SEC (frame-independent).
        bid: f64,
    },
    /// Token variant: `winner` bid lowest for `slot` in `stage`.
    TokenWon {
        /// The leader's planning round.
        round: u32,
        /// The bidding stage.
        stage: u32,
        /// The slot.
        slot: u32,
        /// Its new holder.
        winner: RobotId,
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
    /// The team is set up; `view` is the first CSC the robot sees.
    fn handle_start(&mut self, now: Millis, view: LocalView);
    /// The team is set up, for the central node (DK's clock), which sees no configuration. A robot
    /// has nothing to do until its first view.
    fn handle_central_start(&mut self, _now: Millis) {}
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
    /// STATE only: which `phi_main` it runs ([`crate::formation::state::StateRule`]).
    pub state_rule: crate::formation::state::StateRule,
}

/// The formation algorithms a fleet can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FormationAlgorithm {
    /// STATE (3.5) under the order-preserving schedule.
    State,
    /// DK (3.4.1) under the clock's probabilistic schedule.
    Dk,
    /// The centralized leader-follower algorithm (3.3.2): the leader assigns every slot.
    Leader,
    /// The weakly centralized token-passing variant (3.3.3): followers bid for their slots.
    Token,
}

impl FormationAlgorithm {
    /// Every algorithm, in the order reports list them.
    pub const ALL: [FormationAlgorithm; 4] =
        [FormationAlgorithm::State, FormationAlgorithm::Dk, FormationAlgorithm::Leader, FormationAlgorithm::Token];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            FormationAlgorithm::State => "state",
            FormationAlgorithm::Dk => "dk",
            FormationAlgorithm::Leader => "leader",
            FormationAlgorithm::Token => "token",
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

    /// The leader of `team` for the leader-follower variants, which is not part of the pattern
    /// (it ends at the centre of the followers' circle): the lowest id, as the nodes elect it.
    /// The nodes re-elect among the live robots when the leader dies, so a host testing a team
    /// after removals should pass the live team. `None` for the algorithms where every robot is
    /// part of the pattern.
    pub fn leader(self, team: &[RobotId]) -> Option<RobotId> {
        match self {
            FormationAlgorithm::Leader | FormationAlgorithm::Token => team.iter().min().copied(),
            FormationAlgorithm::State | FormationAlgorithm::Dk => None,
        }
    }
}

/// The formation node of robot `setup.me` for `algorithm`.
pub fn formation_robot(algorithm: FormationAlgorithm, setup: &FormationSetup) -> Box<dyn FormationNode> {
    match algorithm {
        FormationAlgorithm::State => Box::new(crate::formation::state::StateRobot::new(setup)),
        FormationAlgorithm::Dk => Box::new(crate::formation::dk::DkRobot::new(setup)),
        FormationAlgorithm::Leader => Box::new(crate::formation::leader::LeaderRobot::new(setup)),
        FormationAlgorithm::Token => Box::new(crate::formation::token::TokenRobot::new(setup)),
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

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::coverage::Rank;

    fn csc(xs: &[f64]) -> Vec<(RobotId, Point)> {
        xs.iter().enumerate().map(|(i, x)| (Rank(i as u16), Point::new(*x, 1.0))).collect()
    }

    #[test]
    fn a_published_view_converts_like_an_eager_one() {
        let frame = Frame::new(Point::new(0.3, -2.0), 1.1, 0.7).unwrap();
        let published = PublishedCsc::new(csc(&[0.0, 1.0, 2.5]));
        let lazy = LocalView::published(Rank(1), frame, &published);
        let eager = LocalView::new(Rank(1), published.robots().iter().map(|(id, p)| (*id, frame.to_local(p))).collect());
        assert_eq!(lazy.robots(), eager.robots());
        assert_eq!(lazy.my_position(), Some(frame.to_local(&Point::new(1.0, 1.0))));
        assert_eq!(lazy, eager);
    }

    #[test]
    fn the_version_changes_exactly_when_a_position_does() {
        let frame = Frame::new(Point::new(1.0, 0.0), 0.4, 2.0).unwrap();
        let mut published = PublishedCsc::new(csc(&[0.0, 1.0]));
        let first = LocalView::published(Rank(0), frame, &published);
        assert!(!published.update(csc(&[0.0, 1.0])));
        assert_eq!(published.version(), 0);
        let same = LocalView::published(Rank(0), frame, &published);
        assert!(same.same_positions_as(&first));
        assert!(published.update(csc(&[0.0, 1.5])));
        assert_eq!(published.version(), 1);
        let moved = LocalView::published(Rank(0), frame, &published);
        assert!(!moved.same_positions_as(&first));
        // Views of separate publications of equal positions compare by the positions.
        let again = LocalView::published(Rank(0), frame, &PublishedCsc::new(csc(&[0.0, 1.0])));
        assert!(again.same_positions_as(&first));
        let other = LocalView::published(Rank(0), frame, &PublishedCsc::new(csc(&[0.0, 1.25])));
        assert!(!other.same_positions_as(&first));
        // And a view given locally against a published one, by the positions in the frame.
        let local = LocalView::new(Rank(0), first.robots().to_vec());
        assert!(local.same_positions_as(&first) && first.same_positions_as(&local));
    }
}
