//! STATE, the uniform circle formation of thesis 3.5 (Algorithm 3.1, `phi_STATE` and `phi_main`),
//! run under the order-preserving schedule of 3.5.4 (b): ring neighbours exclude each other
//! through the distributed dining philosophers ([`Philosopher`]).
//!
//! # The algorithm (3.5.5)
//! Every activation, a robot looks at the whole configuration in its own frame and computes the
//! smallest enclosing circle (SEC, step 2); all robots find the same circle, since it depends on
//! the positions alone. Then:
//! - Off the SEC (step 3), it moves to the nearest point of the circumference,
//!   `C + r (p − C)/|p − C|`. Robots on the SEC wait meanwhile: Algorithm 3.1 has "every robot is
//!   on the SEC" as its precondition, so it runs only once everyone has arrived.
//! - On the SEC, with every robot on it, it applies `phi_STATE`: a robot whose angular gaps to its
//!   clockwise neighbour `next` and anticlockwise neighbour `prev` both equal the characteristic
//!   angle `θ = 2π/N` (2-stable) stays; otherwise it moves to `phi_main`'s point. With `α` the arc
//!   from `prev` to `next` through the robot: for `α = 2θ` it takes the angular mid-point of its
//!   neighbours (both gaps become `θ`); for `α < θ` it stays (no gap `θ` fits); otherwise it makes
//!   one gap `θ`: `p1` is `θ` clockwise of `prev`, `p2` is `θ` anticlockwise of `next`, and
//!   `λ1`/`λ2` are the gaps beyond `prev` and beyond `next`. If both or neither of `λ1`, `λ2` are
//!   `θ`, the robot takes the nearer of `p1`, `p2` (`p2` on a tie, as the printed `<` says), subject
//!   to the progress guard below.
//!
//! # Choices where the thesis is silent or loose
//! - Angles are directed arcs around the SEC's centre, not unsigned angles in `[0, π]`: the gaps
//!   `prev → me → next` and `λ1`, `λ2` are clockwise arcs between consecutive robots, and `α` is
//!   the arc from `prev` to `next` that contains the robot (with unsigned angles, `α = 2θ` could
//!   never hold for `N = 3`). "Nearer" in line 10 is the arc from the robot to `p1`/`p2` inside its
//!   own arc, the way it moves. Equalities hold within `angle_tolerance_rad`.
//! - Exactly one of `λ1`, `λ2` equal to `θ` has no branch in the printed `phi_main`. The robot then
//!   makes its gap `θ` on that side: if `λ1 = θ` it goes to `p1` (so `prev`, `θ` from `prev(prev)`
//!   already, becomes 2-stable), if `λ2 = θ` to `p2`. This is what the prose after the algorithm
//!   describes ("if making 1-stable configuration with one ... of the neighbours can make them
//!   2-stable").
//! - A progress guard, where the printed algorithm is wrong. As printed, `phi_main` gets stuck:
//!   with `N = 4` and gaps `(θ − d, θ, θ + d, θ)` every robot is 1-stable and its nearer point is
//!   where it stands, so nobody moves, for ever; with the branch above, each robot instead passes
//!   the error `d` to the next gap and the formation circles round for ever (both seen in the
//!   harness; in a quick simulation of random sequential activations the printed rule fails in
//!   most runs of 3-12 robots). Write the gaps' error as `V = Σ (g − θ)²`. Making one gap `θ`
//!   changes `V` by `2 (a − θ)(b − θ)` for old gaps `a`, `b`: it helps only when the two gaps
//!   straddle `θ` (one longer, one shorter). So the 1-stable move is taken only then; otherwise
//!   (both gaps longer than `θ`, both shorter, or one already `θ`) the robot goes to the angular
//!   mid-point of its neighbours, `phi_main`'s own line 2 and the move the thesis's summary (3.8)
//!   calls STATE's ("the robots directly move to the mid-point of their neighbors"), which lowers
//!   `V` by `(a − b)²/2`. Hence no move raises `V`, and no configuration but the uniform one has
//!   every robot silent: a robot with unequal gaps moves unless `α < θ`, and if every robot with
//!   unequal gaps had `α < θ`, the ends of any gap of at least `θ` would have equal gaps, which
//!   spreads round the ring to all gaps equal.
//! - The two corrections above are switches ([`StateRule`]), so the printed rule can be measured
//!   beside them (docs/results/formation.md): `printed` runs lines 1-16 as they stand (exactly one
//!   `λ` equal to `θ` returns nothing, so the robot stays; the 1-stable move is taken whenever a
//!   branch gives one), `printed-completed` adds the missing branch only, `corrected` (the
//!   default) adds the branch and the progress guard.
//! - `α = θ` (within the tolerance) is treated like `α < θ`: the only point `θ` from a neighbour
//!   is then the other neighbour's position.
//! - `next`/`prev` of `phi_main` are the angular neighbours in the current view (what the robot
//!   "determines" in its SENSE state, step 4); the schedule's ring is fixed at start (below). The
//!   two agree because every move stays inside the robot's arc between its neighbours.
//! - SEC invariance (step 2's three restrictions). (1) No target is outside the SEC: every target
//!   is on the circumference. (2) A robot on the SEC only moves to another point of it, and only
//!   once every robot is on it. (3) The thesis's third restriction ("at least three robots on the
//!   circumference with distinct positions") stands for what it protects: the SEC of points on a
//!   circle is that circle iff no angular gap between them exceeds `π`. STATE's moves keep that:
//!   the mid-point's new gaps are `α/2 ≤ π`, and a straddling 1-stable move leaves gaps no longer
//!   than the longer old one. The target is still clamped into the part of the arc that keeps
//!   both new gaps at most `π` (it never binds on an SEC; it is there so that no rounding or view
//!   can ever make a robot break the circle). Two diametral robots are therefore never moved
//!   along the circle while they alone define it (restriction 3), since only robots on the SEC
//!   stay while some robot is off it. The check is on the end point: the host publishes a
//!   position when the body arrives (a neighbour's Look never sees a body mid-chord), which is
//!   the model of 3.5.3. Robots joining the SEC land on it, which never changes the SEC.
//! - "On the SEC" is a distance from the circumference of at most `angle_tolerance_rad` times the
//!   radius (as in DK); "at the centre" is closer than [`CENTRE_FRACTION`] of the radius, where a
//!   robot's direction from the centre is no longer reliable across frames.
//! - Robots that would land on the same point. Radial projection keeps angles, so it preserves the
//!   angular order except among robots on one ray (within the tolerance), such as the interior
//!   robots of a collinear start, which all project onto the two ends. On such a ray the outermost
//!   robot projects as usual; the innermost goes anticlockwise of the ray by half the gap to the
//!   next robot in that direction; the ones in between wait (silent activations) until they are
//!   the innermost left. That lands them in the order the ring gives them (innermost most
//!   anticlockwise), at distinct points.
//! - A robot at the centre has no nearest point. It waits until every other robot is on the SEC,
//!   then takes the angular mid-point of the (empty) arc between its ring neighbours: its place in
//!   the ring, and a point no one else heads for.
//! - The SEC is computed with a generator of a fixed seed ([`SEC_SHUFFLE_SEED`]), so a robot's
//!   decision is a function of what it sees.
//! - Coincident robots are outside the model: rejecting such a start is the host's job. They do
//!   not make a robot panic; they count as robots on one ray, ordered by id.
//!
//! # The schedule (3.5.4 (b))
//! The conflict graph is the ring of the first view: every robot's clockwise and anticlockwise
//! neighbours by angle around the SEC's centre (robots off the SEC join by their angle, robots on
//! one ray by distance from the centre, innermost first clockwise, then by id; robots at the centre
//! just anticlockwise of the ray of the lowest-id robot, in id order). The cyclic order is started
//! at the middle of the largest angular gap, so that every frame finds the same ring. STATE keeps
//! the angular order, so the ring stays the neighbourhood of the geometry. Each robot is one
//! [`Philosopher`] on the ring: hungry means it wants an activation, eating is the activation
//! (`ActivationStarted`, Look-Compute, then `MoveTo` and arrival, or stay), and `finish_eating`
//! ends it. No two ring neighbours are ever active at once.
//!
//! A robot that moved becomes hungry again at once. A robot whose activation was silent becomes
//! hungry again when the configuration it sees has changed (or a robot was removed): robots are
//! oblivious and deterministic, so a second Look at the same configuration would decide the same,
//! and, with 1 ms messages against seconds of travel, an always-hungry silent robot would run
//! thousands of empty activations per move of a neighbour. This is the thesis's idle state
//! (3.5.2 (a), "within a bounded time"), with the bound given by the next change. If no robot can
//! change anything, everyone stays idle and the host sees a quiescent, non-uniform run.
//!
//! A move whose arrival leaves the configuration as the robot looked at it counts as silent in
//! the same way: the body did not move (the floor refused the goal, or the goal was where the
//! body stood), so the next Look would decide the same move again. The robot waits for its view
//! to change instead. Without this, a host that answers a refused goal with an arrival at once
//! (both do, so that no activation waits for ever) sent such a robot round its cycle again and
//! again at one instant: the simulated host never let virtual time advance (a fault-search run
//! logged 134 million refusals of one goal), the live one ran a round trip per cycle.
//!
//! A removed robot (its process died) leaves the ring; its two neighbours become neighbours, the
//! lower id holding the regenerated fork (see the philosophers module), and `N` is the number of
//! live robots in the view.
//!
//! What this module is not: a host. It moves no body, detects no failure and rejects no start.

use std::collections::VecDeque;
use std::f64::consts::{PI, TAU};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::formation::geometry::{
    angle_around, angles_equal, clockwise_angle, clockwise_neighbours, distance, normalize_angle, smallest_enclosing_circle, Circle, Point,
    SecShuffle,
};
use crate::formation::node::{
    FormationEvent, FormationMessage, FormationNode, FormationOutput, FormationPeer, FormationSetup, LocalView, RobotId,
};
use crate::formation::philosophers::{Philosopher, PhilosopherOutput};
use crate::time::Millis;

/// The seed of the shuffle inside Welzl's algorithm: fixed, so that a robot's SEC, and with it
/// its decision, depends only on the positions it sees.
pub const SEC_SHUFFLE_SEED: u64 = 0x57A7E;

/// A robot closer to the SEC's centre than this fraction of the radius is "at the centre": its
/// direction from the centre could differ between frames by more than the angle tolerance (the
/// centres computed in two frames agree to about `1e-15` of the scale).
pub const CENTRE_FRACTION: f64 = 1e-7;

/// Angles closer than this fraction of the angle tolerance count as the same direction when a
/// robot leaving a ray looks for the next robot anticlockwise: far above the rounding of `atan2`,
/// far below any gap a robot is asked to split.
const RAY_GAP_FRACTION_OF_TOLERANCE: f64 = 1e-3;

/// What one activation decided, and why (for traces and tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StateDecision {
    /// Move to this point of the robot's frame.
    MoveTo(Point),
    /// Stay where it is.
    Stay(StayReason),
}

/// Why an activation was silent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StayReason {
    /// The view does not contain this robot, or the SEC has no extent.
    NoGeometry,
    /// On the SEC while some robot is still off it (Algorithm 3.1's precondition).
    WaitingForOthers,
    /// Off the SEC, but another robot on the same ray joins the SEC first.
    WaitingOnRay,
    /// 2-stable (`phi_STATE`'s loop condition), or fewer than three robots.
    Converged,
    /// `phi_main` returns the robot's own position (`α ≤ θ`, or already at its target).
    AlreadyThere,
    /// The move would open a gap above `π` and break the SEC, and no part of it is allowed.
    SecInvariance,
    /// [`StateRule::Printed`]: exactly one `λ` equals `θ`, where the printed `phi_main` has no
    /// branch.
    NoPrintedBranch,
}

/// Which `phi_main` a STATE robot runs (see the module doc).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StateRule {
    /// Algorithm 3.1 as printed: no branch for exactly one `λ` equal to `θ` (the robot stays),
    /// the nearer 1-stable point whenever a branch gives one.
    Printed,
    /// The printed rule plus the branch for exactly one `λ` equal to `θ`.
    PrintedCompleted,
    /// The branch and the progress guard: no move raises the gaps' squared error.
    #[default]
    Corrected,
}

impl StateRule {
    /// Every rule, in the order the docs list them.
    pub const ALL: [StateRule; 3] = [StateRule::Printed, StateRule::PrintedCompleted, StateRule::Corrected];

    /// The name used in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            StateRule::Printed => "printed",
            StateRule::PrintedCompleted => "printed-completed",
            StateRule::Corrected => "corrected",
        }
    }
}

impl std::fmt::Display for StateRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for StateRule {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        StateRule::ALL
            .into_iter()
            .find(|rule| rule.name() == text)
            .ok_or_else(|| format!("unknown STATE rule {text:?}; expected printed, printed-completed or corrected"))
    }
}

/// A STATE robot: its ring, its philosopher and its activation cycle.
#[derive(Debug, Clone)]
pub struct StateRobot {
    me: RobotId,
    team: Vec<RobotId>,
    angle_tolerance_rad: f64,
    rule: StateRule,
    /// The live robots in clockwise order, fixed by the first view and shrunk by removals.
    ring: Vec<RobotId>,
    philosopher: Philosopher,
    /// The SEC's shuffle for the team size, kept between looks.
    sec_shuffle: SecShuffle,
    started: bool,
    view: Option<LocalView>,
    /// While a `MoveTo` is under way (the activation ends on arrival): the view the robot
    /// looked at when it decided to move. An arrival that leaves the view unchanged (the body
    /// did not move: the floor refused the goal, or the goal was where the body stood) ends the
    /// activation as a silent one.
    moving_from: Option<LocalView>,
    /// After a silent activation: the positions it looked at. The robot becomes hungry again
    /// when the view differs.
    idle_since_look: Option<LocalView>,
    outputs: VecDeque<FormationOutput>,
}

impl StateRobot {
    /// A robot of the team in `setup`, thinking until [`FormationNode::handle_start`] gives it
    /// the first view (which fixes the ring).
    pub fn new(setup: &FormationSetup) -> Self {
        Self {
            me: setup.me,
            team: setup.team.clone(),
            angle_tolerance_rad: setup.angle_tolerance_rad,
            rule: setup.state_rule,
            ring: Vec::new(),
            philosopher: Philosopher::new(setup.me, &[]),
            sec_shuffle: SecShuffle::new(SEC_SHUFFLE_SEED),
            started: false,
            view: None,
            moving_from: None,
            idle_since_look: None,
            outputs: VecDeque::new(),
        }
    }

    /// The live robots in clockwise order (empty before the start).
    pub fn ring(&self) -> &[RobotId] {
        &self.ring
    }

    /// The current ring neighbours `(anticlockwise, clockwise)`, if the robot has any.
    pub fn ring_neighbours(&self) -> Option<(RobotId, RobotId)> {
        ring_neighbours(&self.ring, self.me)
    }

    fn pump(&mut self) {
        while let Some(output) = self.philosopher.poll_output() {
            match output {
                PhilosopherOutput::Send { to, message } => self
                    .outputs
                    .push_back(FormationOutput::Send { to: FormationPeer::Robot(to), message: FormationMessage::Philosopher(message) }),
                PhilosopherOutput::StartEating => self.activate(),
            }
        }
    }

    /// One activation cycle: Look at the latest view, Compute, then Move or stay.
    fn activate(&mut self) {
        self.outputs.push_back(FormationOutput::Event(FormationEvent::ActivationStarted));
        let decision = match &self.view {
            Some(view) => state_decision_with(view, &self.ring, self.angle_tolerance_rad, self.rule, &mut self.sec_shuffle),
            None => StateDecision::Stay(StayReason::NoGeometry),
        };
        tracing::trace!(me = %self.me, ?decision, "STATE activation");
        match decision {
            StateDecision::MoveTo(target) => {
                self.moving_from = Some(self.view.clone().unwrap_or_else(|| LocalView::new(self.me, Vec::new())));
                self.outputs.push_back(FormationOutput::MoveTo(target));
            }
            StateDecision::Stay(_) => {
                self.outputs.push_back(FormationOutput::Event(FormationEvent::ActivationEnded { moved: false }));
                self.idle_since_look = Some(self.view.clone().unwrap_or_else(|| LocalView::new(self.me, Vec::new())));
                self.philosopher.finish_eating();
            }
        }
    }

    fn become_hungry(&mut self) {
        self.idle_since_look = None;
        self.philosopher.become_hungry();
        self.pump();
    }
}

impl FormationNode for StateRobot {
    fn handle_start(&mut self, _now: Millis, view: LocalView) {
        if self.started || view.me != self.me {
            return;
        }
        self.started = true;
        self.ring = initial_ring(&view, self.angle_tolerance_rad);
        // Robots the setup names but the view lacks (or the reverse) are no one's neighbours: the
        // ring is what everyone sees, so every robot agrees on it.
        if self.ring.is_empty() {
            self.ring = self.team.clone();
        }
        let neighbours: Vec<RobotId> = self.ring_neighbours().map(|(prev, next)| vec![prev, next]).unwrap_or_default();
        self.philosopher = Philosopher::new(self.me, &neighbours);
        self.view = Some(view);
        self.become_hungry();
    }

    fn handle_view(&mut self, _now: Millis, view: LocalView) {
        if view.me != self.me {
            return;
        }
        let changed = self.idle_since_look.as_ref().is_some_and(|looked| !view.same_positions_as(looked));
        self.view = Some(view);
        if changed && self.started {
            self.become_hungry();
        }
    }

    fn handle_arrived(&mut self, _now: Millis) {
        let Some(looked) = self.moving_from.take() else { return };
        // Oblivious and deterministic: if the configuration is what the robot looked at (its
        // body did not move, so nothing was published), a second Look would decide the same
        // move again, and on a host that answers a refused goal at once, again and again in no
        // time at all. So it waits, as after a silent activation, for the view to change.
        let stayed = self.view.as_ref().is_some_and(|view| view.same_positions_as(&looked));
        self.outputs.push_back(FormationOutput::Event(FormationEvent::ActivationEnded { moved: !stayed }));
        self.philosopher.finish_eating();
        if stayed {
            self.idle_since_look = Some(looked);
            self.pump();
        } else {
            self.become_hungry();
        }
    }

    fn handle_message(&mut self, _now: Millis, from: FormationPeer, message: FormationMessage) {
        // The philosopher ignores (and counts) messages from robots that are not its neighbours.
        if let (FormationPeer::Robot(from), FormationMessage::Philosopher(message)) = (from, message) {
            self.philosopher.handle_message(from, message);
            self.pump();
        }
    }

    fn handle_peer_removed(&mut self, _now: Millis, peer: RobotId) {
        if peer == self.me || !self.ring.contains(&peer) {
            return;
        }
        let before: Vec<RobotId> = self.ring_neighbours().map(|(p, n)| vec![p, n]).unwrap_or_default();
        self.ring.retain(|id| *id != peer);
        let after: Vec<RobotId> = self.ring_neighbours().map(|(p, n)| vec![p, n]).unwrap_or_default();
        for gone in before.iter().filter(|id| !after.contains(id)) {
            self.philosopher.remove_neighbour(*gone);
        }
        for new in after.iter().filter(|id| !before.contains(id)) {
            // The philosophers module's convention: the lower id holds the regenerated fork.
            self.philosopher.add_neighbour(*new, self.me < *new);
        }
        self.pump();
        // N changed: a robot idle after a silent look has something new to look at.
        if self.idle_since_look.is_some() && self.moving_from.is_none() && !self.philosopher.is_eating() {
            self.become_hungry();
        }
    }

    fn poll_output(&mut self) -> Option<FormationOutput> {
        self.outputs.pop_front()
    }
}

// ---------------------------------------------------------------------------------------------
// The ring
// ---------------------------------------------------------------------------------------------

/// `(anticlockwise, clockwise)` neighbours of `me` in the clockwise cycle `ring`; both are the
/// same robot in a ring of two, and there are none in a ring of one or if `me` is not in it.
pub fn ring_neighbours(ring: &[RobotId], me: RobotId) -> Option<(RobotId, RobotId)> {
    let n = ring.len();
    let i = ring.iter().position(|id| *id == me)?;
    (n >= 2).then(|| (ring[(i + n - 1) % n], ring[(i + 1) % n]))
}

/// The ring of the first view (see the module doc): every robot in clockwise order around the
/// SEC's centre. Frame-independent: the cyclic order starts in the middle of the largest gap, far
/// from any robot, so no run of robots on one ray is split differently in different frames.
pub fn initial_ring(view: &LocalView, angle_tolerance_rad: f64) -> Vec<RobotId> {
    let mut ids: Vec<RobotId> = view.robots().iter().map(|(id, _)| *id).collect();
    ids.sort();
    ids.dedup();
    let points: Vec<Point> = view.robots().iter().map(|(_, p)| *p).collect();
    let Ok(sec) = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(SEC_SHUFFLE_SEED)) else {
        return ids;
    };
    let (centre, around): (Vec<_>, Vec<_>) = view.robots().iter().partition(|(_, p)| at_centre(&sec, p));
    if around.is_empty() {
        return ids;
    }
    let mut angles: Vec<f64> = around.iter().map(|(_, p)| angle_around(&sec.center, p)).collect();
    angles.sort_by(f64::total_cmp);
    // The largest anticlockwise gap between consecutive angles, and its middle.
    let seam = (0..angles.len())
        .map(|k| {
            let from = angles[k];
            let gap = if k + 1 == angles.len() { angles[0] + TAU - from } else { angles[k + 1] - from };
            (gap, from + gap / 2.0)
        })
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map_or(0.0, |(_, middle)| middle);
    // (clockwise angle from the seam, distance from the centre, id)
    let mut keyed: Vec<(f64, f64, RobotId)> =
        around.iter().map(|(id, p)| (normalize_angle(seam - angle_around(&sec.center, p)), distance(&sec.center, p), *id)).collect();
    keyed.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)));
    let mut runs: Vec<Vec<(f64, f64, RobotId)>> = Vec::new();
    for key in keyed {
        match runs.last_mut() {
            Some(run) if run.first().is_some_and(|first| key.0 - first.0 <= angle_tolerance_rad) => run.push(key),
            _ => runs.push(vec![key]),
        }
    }
    for run in &mut runs {
        // Innermost first clockwise: the innermost robot of a ray joins the SEC most anticlockwise.
        run.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.2.cmp(&b.2)));
    }
    let mut centre_ids: Vec<RobotId> = centre.iter().map(|(id, _)| *id).collect();
    centre_ids.sort();
    let lowest = around.iter().map(|(id, _)| *id).min();
    let mut ring = Vec::with_capacity(view.robots().len());
    for run in runs {
        if run.iter().any(|key| Some(key.2) == lowest) {
            ring.append(&mut centre_ids);
        }
        ring.extend(run.iter().map(|key| key.2));
    }
    ring.dedup();
    ring
}

fn at_centre(sec: &Circle, p: &Point) -> bool {
    distance(&sec.center, p) <= CENTRE_FRACTION * sec.radius
}

// ---------------------------------------------------------------------------------------------
// One activation: step 3, then phi_STATE / phi_main
// ---------------------------------------------------------------------------------------------

/// The decision of an activation of `view.me` (3.5.5), in its frame. `ring` is the schedule's
/// clockwise ring; it is used only to place a robot that starts at the centre.
pub fn state_decision(view: &LocalView, ring: &[RobotId], angle_tolerance_rad: f64, rule: StateRule) -> StateDecision {
    state_decision_with(view, ring, angle_tolerance_rad, rule, &mut SecShuffle::new(SEC_SHUFFLE_SEED))
}

/// [`state_decision`] with the SEC's shuffle kept by the robot between looks (the same circle to
/// the last bit, see [`SecShuffle`]); `sec_shuffle` must have been made with [`SEC_SHUFFLE_SEED`].
fn state_decision_with(
    view: &LocalView,
    ring: &[RobotId],
    angle_tolerance_rad: f64,
    rule: StateRule,
    sec_shuffle: &mut SecShuffle,
) -> StateDecision {
    let Some(me) = view.robots().iter().position(|(id, _)| *id == view.me) else {
        return StateDecision::Stay(StayReason::NoGeometry);
    };
    let points: Vec<Point> = view.robots().iter().map(|(_, p)| *p).collect();
    let Ok(sec) = sec_shuffle.smallest_enclosing_circle(&points) else {
        return StateDecision::Stay(StayReason::NoGeometry);
    };
    let has_extent = sec.radius > 0.0 && sec.radius.is_finite();
    if !has_extent {
        return StateDecision::Stay(StayReason::NoGeometry);
    }
    let on_sec = |p: &Point| (distance(&sec.center, p) - sec.radius).abs() <= angle_tolerance_rad * sec.radius;
    let everyone_on_sec = points.iter().all(on_sec);
    if !on_sec(&points[me]) {
        if at_centre(&sec, &points[me]) {
            return leave_centre(view, &points, me, &sec, ring, &on_sec);
        }
        return join_sec(view, &points, me, &sec, angle_tolerance_rad);
    }
    if !everyone_on_sec {
        return StateDecision::Stay(StayReason::WaitingForOthers);
    }
    phi_state(&points, me, &sec, angle_tolerance_rad, rule)
}

/// Step 3 for a robot off the SEC and away from its centre: the nearest point of the
/// circumference, unless another robot is on the same ray (see the module doc).
fn join_sec(view: &LocalView, points: &[Point], me: usize, sec: &Circle, tolerance: f64) -> StateDecision {
    let centre = sec.center;
    let my_angle = angle_around(&centre, &points[me]);
    let rank = |i: usize| (distance(&centre, &points[i]), view.robots()[i].0);
    let ray: Vec<usize> = (0..points.len())
        .filter(|&i| i != me && !at_centre(sec, &points[i]))
        .filter(|&i| angles_equal(angle_around(&centre, &points[i]), my_angle, tolerance))
        .collect();
    let outermost = ray.iter().all(|&i| rank(i) < rank(me));
    if outermost {
        return StateDecision::MoveTo(sec.point_at_angle(my_angle));
    }
    let innermost = ray.iter().all(|&i| rank(i) > rank(me));
    if !innermost {
        return StateDecision::Stay(StayReason::WaitingOnRay);
    }
    // Half way to the next robot anticlockwise (robots at the centre have no direction).
    let threshold = RAY_GAP_FRACTION_OF_TOLERANCE * tolerance;
    let gap = (0..points.len())
        .filter(|&i| i != me && !at_centre(sec, &points[i]))
        .map(|i| normalize_angle(angle_around(&centre, &points[i]) - my_angle))
        .filter(|gap| *gap > threshold)
        .fold(TAU, f64::min);
    StateDecision::MoveTo(sec.point_at_angle(my_angle + gap / 2.0))
}

/// Step 3 for a robot at the centre: once everyone else is on the SEC, the middle of the arc
/// between its ring neighbours.
fn leave_centre(
    view: &LocalView,
    points: &[Point],
    me: usize,
    sec: &Circle,
    ring: &[RobotId],
    on_sec: &dyn Fn(&Point) -> bool,
) -> StateDecision {
    let others_on_sec = points.iter().enumerate().all(|(i, p)| i == me || on_sec(p));
    if !others_on_sec {
        return StateDecision::Stay(StayReason::WaitingForOthers);
    }
    // Ring neighbours that are not in the view (removed, not yet reported) are skipped over.
    let live: Vec<RobotId> = ring.iter().copied().filter(|id| *id == view.me || view.position_of(*id).is_some()).collect();
    let neighbours = ring_neighbours(&live, view.me).and_then(|(prev, next)| Some((view.position_of(prev)?, view.position_of(next)?)));
    let target_angle = match neighbours {
        Some((prev, next)) => {
            let arc = clockwise_angle(&sec.center, &prev, &next);
            // Two robots: the arc is the whole circle.
            let arc = if arc <= 0.0 { TAU } else { arc };
            angle_around(&sec.center, &prev) - arc / 2.0
        }
        // Alone with no ring (cannot happen with other robots on the SEC): any point will do.
        None => 0.0,
    };
    StateDecision::MoveTo(sec.point_at_angle(target_angle))
}

/// `phi_STATE` (Algorithm 3.1) for `points[me]`, every robot being on the SEC.
fn phi_state(points: &[Point], me: usize, sec: &Circle, tolerance: f64, rule: StateRule) -> StateDecision {
    let n = points.len();
    if n < 3 {
        // One robot, or two on the SEC, which are then its diameter: uniform.
        return StateDecision::Stay(StayReason::Converged);
    }
    // Two neighbours on each side of the clockwise order, without ordering the whole team.
    let &[prev_prev, prev, mine, next, next_next] = clockwise_neighbours(&sec.center, points, me, 2).as_slice() else {
        return StateDecision::Stay(StayReason::NoGeometry);
    };
    let (prev_prev, prev, mine, next, next_next) = (points[prev_prev], points[prev], points[mine], points[next], points[next_next]);
    let gaps = MainGaps {
        before: clockwise_angle(&sec.center, &prev, &mine),
        after: clockwise_angle(&sec.center, &mine, &next),
        lambda1: clockwise_angle(&sec.center, &prev_prev, &prev),
        lambda2: clockwise_angle(&sec.center, &next, &next_next),
    };
    match phi_main(&gaps, TAU / n as f64, tolerance, rule) {
        Ok(gap_from_prev) => StateDecision::MoveTo(sec.point_at_angle(angle_around(&sec.center, &prev) - gap_from_prev)),
        Err(reason) => StateDecision::Stay(reason),
    }
}

/// The clockwise arcs `phi_main` is written in: `prev(prev) -λ1- prev -before- me -after- next
/// -λ2- next(next)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MainGaps {
    before: f64,
    after: f64,
    lambda1: f64,
    lambda2: f64,
}

/// `phi_STATE`'s loop condition, then `phi_main` (Algorithm 3.1), clamped by SEC invariance: the
/// new clockwise gap from `prev` to the robot, or why it stays.
fn phi_main(gaps: &MainGaps, theta: f64, tolerance: f64, rule: StateRule) -> Result<f64, StayReason> {
    let equal = |a: f64, b: f64| (a - b).abs() <= tolerance;
    if equal(gaps.before, theta) && equal(gaps.after, theta) {
        return Err(StayReason::Converged);
    }
    let alpha = gaps.before + gaps.after;
    let wanted = if equal(alpha, 2.0 * theta) {
        alpha / 2.0
    } else if alpha <= theta + tolerance {
        return Err(StayReason::AlreadyThere);
    } else {
        let p1 = theta;
        let p2 = alpha - theta;
        let one_stable = match (equal(gaps.lambda1, theta), equal(gaps.lambda2, theta)) {
            // No branch of the printed algorithm returns a point here: the robot stays.
            (true, false) | (false, true) if rule == StateRule::Printed => return Err(StayReason::NoPrintedBranch),
            // The branch the printed algorithm lacks: complete the neighbour that can be.
            (true, false) => p1,
            (false, true) => p2,
            _ if (gaps.before - p1).abs() < (gaps.before - p2).abs() => p1,
            _ => p2,
        };
        // The progress guard (see the module doc): the 1-stable move only when the two gaps
        // straddle θ, which is when it lowers the squared error of the gaps; else the mid-point.
        let straddle = !equal(gaps.before, theta) && !equal(gaps.after, theta) && (gaps.before - theta) * (gaps.after - theta) < 0.0;
        if straddle || rule != StateRule::Corrected {
            one_stable
        } else {
            alpha / 2.0
        }
    };
    // SEC invariance: both new gaps at most π (the other gaps do not change).
    let lowest = (alpha - PI).max(0.0);
    let highest = PI.min(alpha);
    if lowest > highest {
        return Err(StayReason::SecInvariance);
    }
    let clamped = wanted.clamp(lowest, highest);
    if equal(clamped, gaps.before) {
        return Err(if clamped == wanted { StayReason::AlreadyThere } else { StayReason::SecInvariance });
    }
    Ok(clamped)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use std::collections::{BTreeMap, BTreeSet};

    use super::*;
    use crate::coverage::Rank;
    use crate::formation::harness;

    const TOL: f64 = 1e-6;

    fn setup(me: u16, n: usize) -> FormationSetup {
        FormationSetup {
            me: Rank(me),
            team: (0..n as u16).map(Rank).collect(),
            seed: 7 + u64::from(me),
            angle_tolerance_rad: TOL,
            state_rule: StateRule::Corrected,
        }
    }

    fn global_view(starts: &BTreeMap<RobotId, Point>) -> LocalView {
        LocalView::new(*starts.keys().next().unwrap(), starts.iter().map(|(id, p)| (*id, *p)).collect())
    }

    fn ring_pairs(ring: &[RobotId]) -> BTreeSet<(RobotId, RobotId)> {
        (0..ring.len())
            .filter_map(|i| {
                let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
                (a != b).then(|| (a.min(b), a.max(b)))
            })
            .collect()
    }

    /// Runs STATE from `starts` and checks the schedule: no two ring neighbours of the initial
    /// ring were ever active together.
    fn run(starts: &BTreeMap<RobotId, Point>, frames_seed: u64) -> harness::HarnessOutcome {
        let n = starts.len();
        let robots: BTreeMap<RobotId, Box<dyn FormationNode>> =
            starts.keys().map(|id| (*id, Box::new(StateRobot::new(&setup(id.0, n))) as Box<dyn FormationNode>)).collect();
        let outcome = harness::run(robots, None, starts, frames_seed, 3_000_000);
        let pairs = ring_pairs(&initial_ring(&global_view(starts), TOL));
        for overlap in &outcome.overlaps {
            assert!(!pairs.contains(overlap), "ring neighbours {overlap:?} active together");
        }
        outcome
    }

    fn points(ps: &[(f64, f64)]) -> BTreeMap<RobotId, Point> {
        ps.iter().enumerate().map(|(i, (x, y))| (Rank(i as u16), Point::new(*x, *y))).collect()
    }

    #[test]
    fn converges_from_every_placement() {
        let mut failures = Vec::new();
        for n in 3..=12 {
            for kind in ["random", "best", "worst", "scattered"] {
                for seed in 0..6u64 {
                    let diameter = 1.0 + (seed % 3) as f64;
                    let starts = harness::placement(kind, n, diameter, seed * 31 + n as u64);
                    let outcome = run(&starts, seed + 100);
                    if !outcome.converged {
                        failures.push((n, kind, seed));
                    }
                }
            }
        }
        assert!(failures.is_empty(), "did not converge: {failures:?}");
    }

    #[test]
    fn five_robots_over_25_seeds_per_placement() {
        let mut concurrent_runs = 0;
        for kind in ["best", "random", "worst", "scattered"] {
            let (mut activations, mut time) = (0u64, 0u64);
            for seed in 0..25u64 {
                let starts = harness::placement(kind, 5, 2.0, seed);
                let outcome = run(&starts, seed);
                assert!(outcome.converged, "{kind} seed {seed}");
                concurrent_runs += usize::from(!outcome.overlaps.is_empty());
                activations += outcome.activations.values().sum::<u64>();
                time += outcome.time_ms;
            }
            println!("STATE N=5 d=2m {kind}: mean activations {:.1}, mean time {:.1} s", activations as f64 / 25.0, time as f64 / 25_000.0);
        }
        // The exclusion check above is not vacuous: robots that are not neighbours do overlap.
        assert!(concurrent_runs > 0);
    }

    #[test]
    fn two_robots_are_already_uniform() {
        let outcome = run(&points(&[(0.0, 0.0), (1.0, 0.3)]), 1);
        assert!(outcome.converged);
    }

    #[test]
    fn two_robots_define_the_sec_and_the_rest_join() {
        // Robots 0 and 1 are a diameter; the others are inside. The SEC must stay that circle.
        let starts = points(&[(-1.0, 0.0), (1.0, 0.0), (0.2, 0.3), (-0.4, -0.1), (0.1, -0.7), (0.5, 0.5)]);
        let outcome = run(&starts, 3);
        assert!(outcome.converged);
        for p in outcome.positions.values() {
            assert!((p.coords.norm() - 1.0).abs() < 1e-6, "{p:?} is off the original SEC");
        }
    }

    #[test]
    fn collinear_starts_converge() {
        // With a robot at the centre, with several robots on one ray, and both.
        let cases: [&[(f64, f64)]; 4] = [
            &[(-1.0, 0.0), (0.0, 0.0), (1.0, 0.0)],
            &[(-1.0, 0.0), (-0.6, 0.0), (-0.3, 0.0), (0.2, 0.0), (0.5, 0.0), (1.0, 0.0)],
            &[(-1.0, -1.0), (-0.5, -0.5), (0.0, 0.0), (0.25, 0.25), (0.5, 0.5), (0.75, 0.75), (1.0, 1.0)],
            &[(0.0, -1.5), (0.0, -1.0), (0.0, -0.2), (0.0, 0.4), (0.0, 1.5)],
        ];
        for (k, case) in cases.iter().enumerate() {
            for seed in 0..3 {
                let outcome = run(&points(case), seed);
                assert!(outcome.converged, "collinear case {k}, frames seed {seed}");
            }
        }
    }

    #[test]
    fn ring_is_the_same_in_every_frame() {
        let starts = points(&[(-1.0, 0.0), (-0.6, 0.0), (0.0, 0.0), (0.2, 0.0), (1.0, 0.0), (0.3, 0.6), (0.1, -0.9)]);
        let expected = initial_ring(&global_view(&starts), TOL);
        let rotate = |ring: &[RobotId]| {
            let start = ring.iter().position(|id| *id == expected[0]).unwrap();
            ring[start..].iter().chain(&ring[..start]).copied().collect::<Vec<_>>()
        };
        for k in 0..20 {
            let frame =
                crate::formation::geometry::Frame::new(Point::new(k as f64 - 3.0, 0.7 * k as f64), 0.37 * k as f64, 0.3 + 0.2 * k as f64)
                    .unwrap();
            let view = LocalView::new(Rank(0), starts.iter().map(|(id, p)| (*id, frame.to_local(p))).collect());
            assert_eq!(rotate(&initial_ring(&view, TOL)), expected, "frame {k}");
        }
        // The centre robot (2) sits just anticlockwise of the ray of robot 0, the innermost of a
        // ray first clockwise: [.., 2, 1, 0, ..] around the negative x axis.
        let at = |id: u16| expected.iter().position(|r| *r == Rank(id)).unwrap();
        let n = expected.len();
        assert_eq!((at(2) + 1) % n, at(1));
        assert_eq!((at(1) + 1) % n, at(0));
    }

    fn gaps(before: f64, after: f64, lambda1: f64, lambda2: f64) -> MainGaps {
        MainGaps { before, after, lambda1, lambda2 }
    }

    #[test]
    fn phi_main_branches() {
        let theta = TAU / 6.0;
        // 2-stable.
        assert_eq!(phi_main(&gaps(theta, theta, 0.3, 0.4), theta, TOL, StateRule::Corrected), Err(StayReason::Converged));
        // α = 2θ: the mid-point.
        assert!((phi_main(&gaps(0.3, 2.0 * theta - 0.3, 0.1, 0.1), theta, TOL, StateRule::Corrected).unwrap() - theta).abs() < 1e-12);
        // α ≤ θ: stay.
        assert_eq!(phi_main(&gaps(0.2, theta - 0.2, 1.0, 1.0), theta, TOL, StateRule::Corrected), Err(StayReason::AlreadyThere));
        assert_eq!(phi_main(&gaps(0.2, theta - 0.2 + 1e-9, 1.0, 1.0), theta, TOL, StateRule::Corrected), Err(StayReason::AlreadyThere));
        // Neither λ is θ: the nearer of p1 (θ from prev) and p2 (θ before next).
        let (before, after) = (0.3, 1.5 * theta - 0.3);
        assert!((phi_main(&gaps(before, after, 0.5, 0.6), theta, TOL, StateRule::Corrected).unwrap() - 0.5 * theta).abs() < 1e-12);
        let (before, after) = (1.2 * theta, 0.3 * theta);
        assert!((phi_main(&gaps(before, after, 0.5, 0.6), theta, TOL, StateRule::Corrected).unwrap() - theta).abs() < 1e-12);
        // Both λ are θ: the same rule.
        assert!(
            (phi_main(&gaps(0.3, 1.5 * theta - 0.3, theta, theta), theta, TOL, StateRule::Corrected).unwrap() - 0.5 * theta).abs() < 1e-12
        );
        // Exactly one λ is θ: that side, even when the other point is nearer.
        assert!((phi_main(&gaps(0.3, 1.5 * theta - 0.3, theta, 0.6), theta, TOL, StateRule::Corrected).unwrap() - theta).abs() < 1e-12);
        assert!(
            (phi_main(&gaps(1.2 * theta, 0.3 * theta, 0.5, theta), theta, TOL, StateRule::Corrected).unwrap() - 0.5 * theta).abs() < 1e-12
        );
        // Gaps that do not straddle θ (both longer, or both shorter): the mid-point instead.
        assert!(
            (phi_main(&gaps(1.2 * theta, 1.3 * theta, theta, 0.6), theta, TOL, StateRule::Corrected).unwrap() - 1.25 * theta).abs() < 1e-12
        );
        assert!(
            (phi_main(&gaps(0.7 * theta, 0.8 * theta, 0.5, 0.6), theta, TOL, StateRule::Corrected).unwrap() - 0.75 * theta).abs() < 1e-12
        );
        // A 1-stable robot (one gap θ already) whose α is not 2θ: the mid-point, not a move that
        // only passes its error on.
        assert!((phi_main(&gaps(theta, 0.9 * theta, 0.5, theta), theta, TOL, StateRule::Corrected).unwrap() - 0.95 * theta).abs() < 1e-12);
    }

    #[test]
    fn the_rule_switch_changes_exactly_the_decisions_it_names() {
        let theta = TAU / 6.0;
        let decide = |g: MainGaps, rule| phi_main(&g, theta, TOL, rule);
        // Exactly one λ is θ: printed has no branch (stays); printed-completed and corrected
        // complete that neighbour.
        let one_lambda = gaps(0.3, 1.5 * theta - 0.3, theta, 0.6);
        assert_eq!(decide(one_lambda, StateRule::Printed), Err(StayReason::NoPrintedBranch));
        for rule in [StateRule::PrintedCompleted, StateRule::Corrected] {
            assert!((decide(one_lambda, rule).unwrap() - theta).abs() < 1e-12, "{rule}");
        }
        // Gaps that do not straddle θ, no λ equal to θ: both printed rules take the nearer
        // 1-stable point (θ after prev, 0.2θ away, against 0.3θ to θ before next), corrected the
        // mid-point (1.25θ).
        let both_long = gaps(1.2 * theta, 1.3 * theta, 0.5, 0.6);
        for rule in [StateRule::Printed, StateRule::PrintedCompleted] {
            assert!((decide(both_long, rule).unwrap() - theta).abs() < 1e-12, "{rule}");
        }
        assert!((decide(both_long, StateRule::Corrected).unwrap() - 1.25 * theta).abs() < 1e-12);
        // Straddling gaps: all three agree.
        let straddling = gaps(1.2 * theta, 0.3 * theta, 0.5, 0.6);
        for rule in StateRule::ALL {
            assert!((decide(straddling, rule).unwrap() - theta).abs() < 1e-12, "{rule}");
        }
        for rule in StateRule::ALL {
            assert_eq!(rule.name().parse::<StateRule>(), Ok(rule));
        }
        assert!("as-printed".parse::<StateRule>().is_err());
    }

    #[test]
    fn phi_main_keeps_the_sec() {
        // On an SEC no gap exceeds π, and then no STATE move opens one: the mid-point and the
        // straddling 1-stable move both give gaps no longer than the longer old one.
        let theta = TAU / 6.0;
        for (before, after) in [(0.5, PI), (PI, PI - 0.1), (0.1, 3.0), (PI, 0.2)] {
            let x = phi_main(&gaps(before, after, 1.0, 1.0), theta, TOL, StateRule::Corrected).unwrap();
            assert!(x <= PI + 1e-12 && before + after - x <= PI + 1e-12, "{before} {after} -> {x}");
        }
        // A gap above π (not an SEC any more, so only defensive): the move is clamped to the
        // point where the long gap is exactly π.
        let x = phi_main(&gaps(0.5, 4.0, 1.0, 1.0), theta, TOL, StateRule::Corrected).unwrap();
        assert!((x - (4.5 - PI)).abs() < 1e-12, "{x}");
    }

    #[test]
    fn unknown_peers_and_stray_messages_are_ignored() {
        use crate::formation::philosophers::PhilosopherMessage;
        let starts = points(&[(1.0, 0.0), (-0.5, 0.8), (-0.5, -0.8), (0.9, 0.1)]);
        let mut robot = StateRobot::new(&setup(0, 4));
        robot.handle_start(Millis(0), global_view(&starts));
        while robot.poll_output().is_some() {}
        robot.handle_message(Millis(1), FormationPeer::Central, FormationMessage::Philosopher(PhilosopherMessage::RequestFork));
        robot.handle_message(Millis(1), FormationPeer::Robot(Rank(77)), FormationMessage::Philosopher(PhilosopherMessage::RequestFork));
        robot.handle_message(Millis(1), FormationPeer::Robot(Rank(1)), FormationMessage::TickDone { number: 1, activated: true });
        robot.handle_arrived(Millis(2));
        robot.handle_peer_removed(Millis(3), Rank(99));
        assert_eq!(robot.poll_output(), None);
        assert_eq!(robot.poll_timeout(), None);
    }

    #[test]
    fn a_move_that_changes_nothing_ends_as_a_silent_activation() {
        // Robot 2 is inside the SEC of 0 and 1 and holds both forks (the higher rank): it looks
        // and moves at once.
        let starts = points(&[(-1.0, 0.0), (1.0, 0.0), (0.2, 0.3)]);
        let view = |robots: &BTreeMap<RobotId, Point>| LocalView::new(Rank(2), robots.iter().map(|(id, p)| (*id, *p)).collect());
        let drained = |robot: &mut StateRobot| std::iter::from_fn(|| robot.poll_output()).collect::<Vec<_>>();
        let started = |outputs: &[FormationOutput]| {
            outputs.iter().filter(|o| **o == FormationOutput::Event(FormationEvent::ActivationStarted)).count()
        };
        let mut robot = StateRobot::new(&setup(2, 3));
        robot.handle_start(Millis(0), view(&starts));
        let first = drained(&mut robot);
        assert_eq!(started(&first), 1);
        let Some(FormationOutput::MoveTo(target)) = first.iter().find(|o| matches!(o, FormationOutput::MoveTo(_))).cloned() else {
            panic!("robot 2 should move: {first:?}")
        };
        // The floor refused the goal: the arrival comes with no new view. The activation ends as
        // a silent one, and the robot does not look again at what it has seen.
        robot.handle_arrived(Millis(1));
        let refused = drained(&mut robot);
        assert!(refused.contains(&FormationOutput::Event(FormationEvent::ActivationEnded { moved: false })), "{refused:?}");
        assert_eq!(started(&refused), 0, "{refused:?}");
        robot.handle_view(Millis(2), view(&starts));
        assert!(drained(&mut robot).is_empty(), "the same configuration again changes nothing");
        // A configuration that did change (here: robot 2 stands where it wanted to go) makes it
        // hungry again, as after any silent activation.
        let mut moved = starts.clone();
        moved.insert(Rank(2), target);
        robot.handle_view(Millis(3), view(&moved));
        assert_eq!(started(&drained(&mut robot)), 1);
    }

    #[test]
    fn a_move_that_arrives_somewhere_new_goes_on_at_once() {
        let starts = points(&[(-1.0, 0.0), (1.0, 0.0), (0.2, 0.3), (0.1, -0.4)]);
        let view = |robots: &BTreeMap<RobotId, Point>| LocalView::new(Rank(3), robots.iter().map(|(id, p)| (*id, *p)).collect());
        let mut robot = StateRobot::new(&setup(3, 4));
        robot.handle_start(Millis(0), view(&starts));
        let first: Vec<_> = std::iter::from_fn(|| robot.poll_output()).collect();
        let Some(FormationOutput::MoveTo(target)) = first.iter().find(|o| matches!(o, FormationOutput::MoveTo(_))).cloned() else {
            panic!("robot 3 should move: {first:?}")
        };
        let mut arrived = starts.clone();
        arrived.insert(Rank(3), target);
        robot.handle_view(Millis(1), view(&arrived));
        robot.handle_arrived(Millis(1));
        let after: Vec<_> = std::iter::from_fn(|| robot.poll_output()).collect();
        assert!(after.contains(&FormationOutput::Event(FormationEvent::ActivationEnded { moved: true })), "{after:?}");
        assert!(after.contains(&FormationOutput::Event(FormationEvent::ActivationStarted)), "hungry again at once: {after:?}");
    }

    #[test]
    fn removal_closes_the_ring() {
        // No harness run: the harness has no removal. Only the ring and the new edge are checked.
        let starts = points(&[(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)]);
        let mut robot = StateRobot::new(&setup(0, 4));
        robot.handle_start(Millis(0), global_view(&starts));
        let (prev, next) = robot.ring_neighbours().unwrap();
        assert_eq!((prev, next), (Rank(1), Rank(3)));
        robot.handle_peer_removed(Millis(5), Rank(1));
        assert_eq!(robot.ring_neighbours(), Some((Rank(2), Rank(3))));
        assert_eq!(robot.ring().len(), 3);
    }

    // Coincident starts are the host's error to reject (the model has distinct positions); a
    // robot given one does not panic, which `state_decision` on a duplicate shows.
    #[test]
    fn coincident_positions_do_not_panic() {
        let view = LocalView::new(
            Rank(1),
            vec![(Rank(0), Point::new(0.0, 0.0)), (Rank(1), Point::new(0.0, 0.0)), (Rank(2), Point::new(1.0, 0.0))],
        );
        let ring = initial_ring(&view, TOL);
        assert_eq!(ring.len(), 3);
        let _ = state_decision(&view, &ring, TOL, StateRule::Corrected);
        let alone = LocalView::new(Rank(0), vec![(Rank(0), Point::new(0.0, 0.0))]);
        assert_eq!(state_decision(&alone, &[Rank(0)], TOL, StateRule::Corrected), StateDecision::Stay(StayReason::NoGeometry));
    }
}
