//! DK, the uniform circle formation of Défago and Konagaya (thesis 3.4.1), run under the
//! probabilistic schedule of a global clock (3.5.4 (a), 3.8): the benchmark STATE is compared
//! against.
//!
//! # The algorithm (3.4.1)
//! Each robot, whenever it is activated, looks at the whole configuration in its own frame and
//! computes the smallest enclosing circle (SEC); every robot finds the same circle, since the SEC
//! depends on the positions alone. Then:
//! - `phi_circle`, while some robot is off the SEC: robots on the SEC stay where they are (so the
//!   SEC never changes during this phase), and a robot inside it heads for the circumference
//!   through its own Voronoi cell. If its cell meets the circumference, it takes the point of the
//!   circumference inside its cell nearest to it (the thesis's first situation; the third one,
//!   several equally near points, is resolved by [`cell_arc_target`]'s rule: the smallest polar
//!   angle in the robot's own frame, which is as arbitrary as the thesis's random pick, since the
//!   frames are). If its cell does not reach the circumference (second situation), it takes the
//!   point of its cell nearest to the circumference.
//! - `phi_uniform`, once every robot is on the SEC: a robot moves half way towards the mid-point,
//!   on the circle, of the arc between its two angular neighbours. Half way, not all the way,
//!   because robots whose neighbours activate with them would otherwise oscillate for ever between
//!   two configurations when perfectly synchronised (3.4.1, after Souissi 2004). The move is along
//!   the circle (its target is a point of the circumference, at the mean of the robot's angle and
//!   the mid-point's), so `phi_circle` never comes back; no gap can grow past π by such a move,
//!   so the SEC stays the same circle too.
//!
//! # Choices where the thesis is silent
//! - Targets on the boundary of a cell. The nearest point of a cell's arc can be an end of the
//!   arc, and the point of a cell nearest to the circumference is a vertex; both lie on a
//!   bisector, so a neighbour activated in the same tick may pick the very same point and the two
//!   would collide. A robot therefore never aims at its cell's boundary: an arc end is moved along
//!   the circle into the arc by half the arc or [`ARC_END_INSET_OF_GAP`] of the uniform gap `2π/N`,
//!   whichever is smaller, and a vertex target is replaced by the point [`VERTEX_APPROACH`] of the
//!   way to it. Targets in the interior of one's own (convex) cell keep simultaneous straight-line
//!   moves apart, as Voronoi cells do not overlap.
//! - "On the SEC" is a distance from the circumference of at most `angle_tolerance_rad` times the
//!   radius: the arc an angle of that size subtends, so one tolerance of the setup serves both
//!   decisions. A robot on the SEC whose `phi_uniform` move would be below the angle tolerance
//!   stays (a silent activation).
//! - The SEC is computed with a generator of fixed seed, so a robot's decision is a function of
//!   what it sees (Welzl's shuffle changes the circle only by rounding).
//! - Coincident robots are outside the model (DK assumes distinct positions): rejecting such a
//!   start is the host's job. Should two robots coincide anyway, they share one Voronoi cell.
//!
//! # The schedule (3.5.4 (a), 3.8)
//! [`DkClock`] sends numbered ticks to every robot; each tick says who may activate. With
//! `TickActivation::Probability(P_r)` every robot activates independently with probability
//! `P_r`, drawing from its own generator (seeded from the setup's seed, on a stream of its own
//! id). As in the thesis's implementation, the next tick goes out only once every robot activated
//! by the current one has finished; here every robot answers every tick ([`FormationMessage::TickDone`],
//! at once if it did not activate, on arrival if it did), so the clock simply waits for all
//! answers. A robot that is not activated does not run a cycle and emits no activation events;
//! an activated robot that decides to stay has a silent activation, and the metric
//! `total_activations` (3.7) counts every activation cycle, silent ones included.
//!
//! `P_r = 0`, taken literally, activates nobody ever. The thesis nevertheless reports runs at
//! `P_r = 0` that converge more slowly than at `P_r = 0.25`; they are read here as the least
//! synchronous schedule: each tick activates exactly one robot, drawn uniformly by the clock
//! ([`TickActivation::Only`]). Any `P_r` that is not above 0 (including NaN) gets this schedule,
//! and a `P_r` above 1 counts as 1.
//!
//! What this module is not: a host. It does not move bodies, detect failures or deliver
//! messages; the clock learns that a robot died from [`FormationNode::handle_peer_removed`] and
//! then stops waiting for it.

use std::collections::{BTreeSet, VecDeque};
use std::f64::consts::TAU;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::formation::geometry::{
    angle_around, cell_arc_target, cell_point_nearest_circumference, clockwise_neighbours, counter_clockwise_angle, distance,
    signed_angle_difference, voronoi_cell, Circle, Point, SecShuffle,
};
use crate::formation::node::{
    FormationEvent, FormationMessage, FormationNode, FormationOutput, FormationPeer, FormationSetup, LocalView, RobotId, TickActivation,
};
use crate::time::Millis;

/// The seed of the shuffle inside Welzl's algorithm: fixed, so a robot's SEC depends only on the
/// positions it sees.
const SEC_SHUFFLE_SEED: u64 = 0x5EC;

/// How far into its arc a robot whose nearest arc point is an arc end moves instead, as a
/// fraction of the uniform gap `2π/N` (and never more than half the arc).
pub const ARC_END_INSET_OF_GAP: f64 = 0.125;

/// The fraction of the way to its cell's vertex nearest the circumference that a robot whose cell
/// does not reach the circumference travels (second situation of 3.4.1).
pub const VERTEX_APPROACH: f64 = 0.9;

// ---------------------------------------------------------------------------------------------
// The computation of one activation: phi_circle, then phi_uniform
// ---------------------------------------------------------------------------------------------

/// The destination of an activation of `view.me` (3.4.1), in its frame, or `None` to stay.
///
/// `angle_tolerance_rad` decides "on the SEC" (as a fraction of the radius) and "too small a
/// move to make".
pub fn dk_target(view: &LocalView, angle_tolerance_rad: f64) -> Option<Point> {
    dk_target_with(view, angle_tolerance_rad, &mut SecShuffle::new(SEC_SHUFFLE_SEED))
}

/// [`dk_target`] with the SEC's shuffle kept by the robot between looks (the same circle to the
/// last bit, see [`SecShuffle`]); `sec_shuffle` must have been made with [`SEC_SHUFFLE_SEED`].
fn dk_target_with(view: &LocalView, angle_tolerance_rad: f64, sec_shuffle: &mut SecShuffle) -> Option<Point> {
    let me = view.robots().iter().position(|(id, _)| *id == view.me)?;
    let points: Vec<Point> = view.robots().iter().map(|(_, p)| *p).collect();
    if points.len() < 2 {
        return None;
    }
    let sec = sec_shuffle.smallest_enclosing_circle(&points).ok()?;
    let has_extent = sec.radius > 0.0;
    if !has_extent {
        return None;
    }
    let on_sec = |p: &Point| (distance(&sec.center, p) - sec.radius).abs() <= angle_tolerance_rad * sec.radius;
    if !on_sec(&points[me]) {
        phi_circle(&points, me, &sec, angle_tolerance_rad)
    } else if points.iter().all(on_sec) {
        phi_uniform(&points, me, &sec, angle_tolerance_rad)
    } else {
        // Robots on the SEC wait for the interior ones (3.4.1): moving now could change the SEC.
        None
    }
}

/// `phi_circle` (3.4.1) for the interior robot `points[i]`.
fn phi_circle(points: &[Point], i: usize, sec: &Circle, angle_tolerance_rad: f64) -> Option<Point> {
    let p = points[i];
    let cell = voronoi_cell(points, i, sec).ok()?;
    if let Some(target) = cell_arc_target(&cell, sec, &p) {
        // First and third situations.
        return Some(inset_arc_end(points, i, sec, &target, angle_tolerance_rad));
    }
    // Second situation: the cell lies inside the disc.
    let vertex = cell_point_nearest_circumference(&cell, sec, &p)?;
    let target = p + (vertex - p) * VERTEX_APPROACH;
    (distance(&p, &target) > angle_tolerance_rad * sec.radius).then_some(target)
}

/// `target`, a point of the circumference in the cell of `points[i]`, moved along the circle into
/// the cell's arc if it is an end of that arc (see the module doc), else unchanged.
///
/// The arc is found without the polygon: on the circle `C + r·u(θ)`, a point is at least as near
/// to `p_i` as to `p_k` iff `cos(θ − φ_k) ≥ c_k`, where `φ_k` is the direction of `p_i − p_k`
/// and `c_k = (|p_i − C|² − |p_k − C|²) / (2r|p_i − p_k|)`: an interval of half width
/// `acos c_k` around `φ_k`. The room on either side of `target` is the least room any of these
/// intervals leaves.
fn inset_arc_end(points: &[Point], i: usize, sec: &Circle, target: &Point, angle_tolerance_rad: f64) -> Point {
    let theta = angle_around(&sec.center, target);
    let a = points[i] - sec.center;
    let mut counter_clockwise_room = f64::INFINITY;
    let mut clockwise_room = f64::INFINITY;
    for (k, q) in points.iter().enumerate() {
        let b = q - sec.center;
        let w = a - b;
        let separation = w.norm();
        if k == i || separation <= angle_tolerance_rad * sec.radius {
            continue;
        }
        let c = (a.norm_squared() - b.norm_squared()) / (2.0 * sec.radius * separation);
        if c <= -1.0 {
            // The whole circle is nearer to p_i than to p_k.
            continue;
        }
        let half_width = c.min(1.0).acos();
        let offset = signed_angle_difference(w.y.atan2(w.x), theta);
        counter_clockwise_room = counter_clockwise_room.min(half_width - offset);
        clockwise_room = clockwise_room.min(half_width + offset);
    }
    let inset_cap = ARC_END_INSET_OF_GAP * TAU / points.len() as f64;
    let at_clockwise_end = clockwise_room <= angle_tolerance_rad;
    let at_counter_clockwise_end = counter_clockwise_room <= angle_tolerance_rad;
    match (at_clockwise_end, at_counter_clockwise_end) {
        (true, false) => sec.point_at_angle(theta + (counter_clockwise_room / 2.0).min(inset_cap)),
        (false, true) => sec.point_at_angle(theta - (clockwise_room / 2.0).min(inset_cap)),
        // Inside the arc, or an arc of a single point (a cell vertex on the circle): nowhere to go
        // but the thesis's point.
        _ => *target,
    }
}

/// `phi_uniform` (3.4.1) for `points[i]`, every robot being on `sec`.
fn phi_uniform(points: &[Point], i: usize, sec: &Circle, angle_tolerance_rad: f64) -> Option<Point> {
    let center = sec.center;
    // One neighbour on each side of the clockwise order, without ordering the whole team.
    let &[previous, _, next] = clockwise_neighbours(&center, points, i, 1).as_slice() else {
        return None;
    };
    // The arc from the clockwise neighbour, counter-clockwise through this robot, to the
    // counter-clockwise neighbour; with two robots both neighbours are the other one, and the arc
    // is the whole circle.
    let span = if next == previous { TAU } else { counter_clockwise_angle(&center, &points[next], &points[previous]) };
    let offset = counter_clockwise_angle(&center, &points[next], &points[i]).min(span);
    let step = (span / 2.0 - offset) / 2.0;
    if step.abs() <= angle_tolerance_rad {
        return None;
    }
    Some(sec.point_at_angle(angle_around(&center, &points[next]) + offset + step))
}

// ---------------------------------------------------------------------------------------------
// The robot
// ---------------------------------------------------------------------------------------------

/// A DK robot: answers the clock's ticks, running `phi_circle`/`phi_uniform` when activated.
#[derive(Debug)]
pub struct DkRobot {
    me: RobotId,
    angle_tolerance_rad: f64,
    /// The activation draws (3.8): a stream of the setup's seed of this robot's own.
    rng: ChaCha8Rng,
    /// The SEC's shuffle for the team size, kept between looks.
    sec_shuffle: SecShuffle,
    view: Option<LocalView>,
    /// The tick whose activation is under way (the body is moving).
    activation: Option<u64>,
    /// The last tick answered: a repeated delivery of it is ignored.
    last_answered: Option<u64>,
    /// Ticks that arrived during an activation, answered (not activated) when it ends.
    deferred: Vec<u64>,
    outputs: VecDeque<FormationOutput>,
}

impl DkRobot {
    /// The robot `setup.me`, idle until the clock's first tick.
    pub fn new(setup: &FormationSetup) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(setup.seed);
        rng.set_stream(u64::from(setup.me.0));
        Self {
            me: setup.me,
            angle_tolerance_rad: setup.angle_tolerance_rad,
            rng,
            sec_shuffle: SecShuffle::new(SEC_SHUFFLE_SEED),
            view: None,
            activation: None,
            last_answered: None,
            deferred: Vec::new(),
            outputs: VecDeque::new(),
        }
    }

    fn is_activated_by(&mut self, activation: TickActivation) -> bool {
        match activation {
            // `random::<f64>()` is in [0, 1): P_r = 1 always activates, P_r = 0 never does.
            TickActivation::Probability(probability) => self.rng.random::<f64>() < probability,
            TickActivation::Only(id) => id == self.me,
        }
    }

    fn handle_tick(&mut self, number: u64, activation: TickActivation) {
        if self.activation == Some(number) || self.last_answered == Some(number) || self.deferred.contains(&number) {
            return;
        }
        if self.activation.is_some() {
            // The clock does not send a tick before this activation is answered; a tick now
            // comes from a confused or restarted clock and is answered as not activating.
            self.deferred.push(number);
            return;
        }
        if !self.is_activated_by(activation) {
            self.answer(number, false);
            return;
        }
        self.outputs.push_back(FormationOutput::Event(FormationEvent::ActivationStarted));
        let target = self.view.as_ref().and_then(|view| dk_target_with(view, self.angle_tolerance_rad, &mut self.sec_shuffle));
        tracing::debug!(robot = %self.me, tick = number, ?target, "dk activation");
        match target {
            Some(target) => {
                self.activation = Some(number);
                self.outputs.push_back(FormationOutput::MoveTo(target));
            }
            None => {
                self.outputs.push_back(FormationOutput::Event(FormationEvent::ActivationEnded { moved: false }));
                self.answer(number, true);
            }
        }
    }

    fn answer(&mut self, number: u64, activated: bool) {
        self.last_answered = Some(number);
        self.outputs
            .push_back(FormationOutput::Send { to: FormationPeer::Central, message: FormationMessage::TickDone { number, activated } });
    }
}

impl FormationNode for DkRobot {
    fn handle_start(&mut self, now: Millis, view: LocalView) {
        self.handle_view(now, view);
    }

    fn handle_view(&mut self, _now: Millis, view: LocalView) {
        if view.me == self.me {
            self.view = Some(view);
        }
    }

    fn handle_arrived(&mut self, _now: Millis) {
        let Some(number) = self.activation.take() else { return };
        self.outputs.push_back(FormationOutput::Event(FormationEvent::ActivationEnded { moved: true }));
        self.answer(number, true);
        for deferred in std::mem::take(&mut self.deferred) {
            self.answer(deferred, false);
        }
    }

    fn handle_message(&mut self, _now: Millis, from: FormationPeer, message: FormationMessage) {
        // Only the clock talks to DK robots; anything else is ignored.
        if let (FormationPeer::Central, FormationMessage::Tick { number, activation }) = (from, message) {
            self.handle_tick(number, activation);
        }
    }

    fn handle_peer_removed(&mut self, _now: Millis, _peer: RobotId) {
        // Nothing to do: the next view no longer shows the robot.
    }

    fn poll_output(&mut self) -> Option<FormationOutput> {
        self.outputs.pop_front()
    }
}

// ---------------------------------------------------------------------------------------------
// The clock
// ---------------------------------------------------------------------------------------------

/// DK's global clock (3.5.4 (a), 3.8): tick `n + 1` goes out only when every live robot has
/// answered tick `n`.
#[derive(Debug)]
pub struct DkClock {
    /// The live robots.
    team: BTreeSet<RobotId>,
    /// The live robots that have not answered the current tick.
    waiting: BTreeSet<RobotId>,
    /// P_r, or `None` for the one-robot-per-tick reading of P_r = 0.
    probability: Option<f64>,
    /// Picks the robot of a one-robot tick.
    rng: ChaCha8Rng,
    /// The current tick, 0 before the start.
    tick: u64,
    outputs: VecDeque<FormationOutput>,
}

impl DkClock {
    /// The clock of `team` with activation probability P_r = `activation_probability` (see the
    /// module doc for P_r ≤ 0 and P_r > 1); `seed` seeds the draws of one-robot ticks.
    pub fn new(team: &[RobotId], activation_probability: f64, seed: u64) -> Self {
        let probability = (activation_probability > 0.0).then(|| activation_probability.min(1.0));
        Self {
            team: team.iter().copied().collect(),
            waiting: BTreeSet::new(),
            probability,
            rng: ChaCha8Rng::seed_from_u64(seed),
            tick: 0,
            outputs: VecDeque::new(),
        }
    }

    /// The number of the last tick sent, 0 before the first.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    fn send_next_tick(&mut self) {
        if self.team.is_empty() {
            // Nobody is left to tick.
            return;
        }
        let activation = match self.probability {
            Some(probability) => TickActivation::Probability(probability),
            None => {
                let drawn = self.rng.random_range(0..self.team.len());
                let Some(&only) = self.team.iter().nth(drawn) else { return };
                TickActivation::Only(only)
            }
        };
        self.tick += 1;
        self.waiting = self.team.clone();
        for &id in &self.team {
            self.outputs.push_back(FormationOutput::Send {
                to: FormationPeer::Robot(id),
                message: FormationMessage::Tick { number: self.tick, activation },
            });
        }
        tracing::trace!(tick = self.tick, ?activation, "dk tick");
        self.outputs.push_back(FormationOutput::Event(FormationEvent::TickSent { number: self.tick }));
    }
}

impl FormationNode for DkClock {
    fn handle_start(&mut self, now: Millis, _view: LocalView) {
        self.handle_central_start(now);
    }

    fn handle_central_start(&mut self, _now: Millis) {
        if self.tick == 0 {
            self.send_next_tick();
        }
    }

    fn handle_view(&mut self, _now: Millis, _view: LocalView) {}

    fn handle_arrived(&mut self, _now: Millis) {}

    fn handle_message(&mut self, _now: Millis, from: FormationPeer, message: FormationMessage) {
        let (FormationPeer::Robot(id), FormationMessage::TickDone { number, .. }) = (from, message) else { return };
        // Answers to older ticks, repeated answers and answers from unknown robots change nothing.
        if self.tick > 0 && number == self.tick && self.waiting.remove(&id) && self.waiting.is_empty() {
            self.send_next_tick();
        }
    }

    fn handle_peer_removed(&mut self, _now: Millis, peer: RobotId) {
        self.team.remove(&peer);
        if self.waiting.remove(&peer) && self.waiting.is_empty() {
            self.send_next_tick();
        }
    }

    fn poll_output(&mut self) -> Option<FormationOutput> {
        self.outputs.pop_front()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::coverage::Rank;
    use crate::formation::harness;

    const TOLERANCE: f64 = 1e-6;

    fn setup(me: u16, team: &[RobotId], seed: u64) -> FormationSetup {
        FormationSetup { me: Rank(me), team: team.to_vec(), seed, angle_tolerance_rad: TOLERANCE, state_rule: Default::default() }
    }

    fn run(starts: &BTreeMap<RobotId, Point>, probability: f64, seed: u64) -> harness::HarnessOutcome {
        let team: Vec<RobotId> = starts.keys().copied().collect();
        let robots: BTreeMap<RobotId, Box<dyn FormationNode>> =
            team.iter().map(|id| (*id, Box::new(DkRobot::new(&setup(id.0, &team, seed))) as Box<dyn FormationNode>)).collect();
        let clock: Box<dyn FormationNode> = Box::new(DkClock::new(&team, probability, seed ^ 0xC10C));
        harness::run(robots, Some(clock), starts, seed.wrapping_mul(31).wrapping_add(7), 20_000_000)
    }

    fn drain(node: &mut dyn FormationNode) -> Vec<FormationOutput> {
        std::iter::from_fn(|| node.poll_output()).collect()
    }

    fn view(me: u16, points: &[Point]) -> LocalView {
        LocalView::new(Rank(me), points.iter().enumerate().map(|(i, p)| (Rank(i as u16), *p)).collect())
    }

    /// Every placement of the thesis (3.7) plus scattered starts, N = 3..12, diameters 1-3 m,
    /// two seeds each up to N = 7 and one above (the larger teams dominate the run time).
    fn assert_converges_everywhere(probability: f64) {
        let mut failures = Vec::new();
        for kind in ["random", "best", "worst", "scattered"] {
            for n in 3..=12 {
                for seed in 0..if n <= 7 { 2 } else { 1 } {
                    let diameter = 1.0 + ((n as u64 + seed) % 3) as f64;
                    let starts = harness::placement(kind, n, diameter, seed * 1000 + n as u64);
                    let outcome = run(&starts, probability, seed);
                    if !outcome.converged {
                        failures.push((kind, n, seed));
                    }
                }
            }
        }
        assert!(failures.is_empty(), "P_r = {probability}: no convergence for (placement, N, seed) = {failures:?}");
    }

    #[test]
    fn converges_with_one_robot_per_tick() {
        assert_converges_everywhere(0.0);
    }

    #[test]
    fn converges_with_probability_a_quarter() {
        assert_converges_everywhere(0.25);
    }

    #[test]
    fn converges_with_probability_a_half() {
        assert_converges_everywhere(0.5);
    }

    #[test]
    fn converges_fully_synchronous() {
        assert_converges_everywhere(1.0);
    }

    #[test]
    fn two_robots_are_uniform_at_once() {
        let starts: BTreeMap<RobotId, Point> = [(Rank(0), Point::new(0.3, -0.2)), (Rank(1), Point::new(-1.1, 0.7))].into();
        let outcome = run(&starts, 1.0, 3);
        assert!(outcome.converged);
        assert_eq!(outcome.activations.values().sum::<u64>(), 0);
    }

    #[test]
    fn converges_when_two_robots_define_the_sec() {
        // Two robots at the ends of a diameter, the rest inside, one of them exactly at the centre
        // (where the direction to the circumference is undefined) and two on the same ray.
        let inside = [(0.0, 0.0), (0.2, 0.1), (0.4, 0.2), (-0.3, 0.5), (0.1, -0.6), (-0.5, -0.2)];
        for probability in [0.0, 0.25, 0.5, 1.0] {
            for count in 1..=inside.len() {
                let mut starts: BTreeMap<RobotId, Point> = [(Rank(0), Point::new(-1.0, 0.0)), (Rank(1), Point::new(1.0, 0.0))].into();
                for (k, (x, y)) in inside.iter().take(count).enumerate() {
                    starts.insert(Rank(k as u16 + 2), Point::new(*x, *y));
                }
                let outcome = run(&starts, probability, count as u64);
                assert!(outcome.converged, "P_r = {probability}, {count} inside");
            }
        }
    }

    #[test]
    fn converges_from_collinear_starts() {
        // All on one line: every interior cell is a strip that meets the circle in two arcs,
        // equally near (the third situation), and the middle robot sits at the centre.
        for probability in [0.0, 0.25, 0.5, 1.0] {
            for n in 3..=8 {
                let starts: BTreeMap<RobotId, Point> =
                    (0..n).map(|i| (Rank(i as u16), Point::new(i as f64 * 0.3, 0.5 + i as f64 * 0.15))).collect();
                for seed in 0..3 {
                    assert!(run(&starts, probability, seed).converged, "P_r = {probability}, N = {n}, seed {seed}");
                }
            }
        }
    }

    #[test]
    fn runs_are_reproducible_from_their_seed() {
        let starts = harness::placement("scattered", 7, 2.0, 11);
        let first = run(&starts, 0.5, 4);
        let second = run(&starts, 0.5, 4);
        assert_eq!(first.activations, second.activations);
        assert_eq!(first.time_ms, second.time_ms);
        assert_eq!(first.positions, second.positions);
    }

    // -- The clock, driven by hand --------------------------------------------------------------

    /// The ticks in `outputs`, as (receiver, number, activation), and the `TickSent` numbers.
    fn ticks(outputs: &[FormationOutput]) -> (Vec<(RobotId, u64, TickActivation)>, Vec<u64>) {
        let mut sent = Vec::new();
        let mut events = Vec::new();
        for output in outputs {
            match output {
                FormationOutput::Send { to: FormationPeer::Robot(id), message: FormationMessage::Tick { number, activation } } => {
                    sent.push((*id, *number, *activation));
                }
                FormationOutput::Event(FormationEvent::TickSent { number }) => events.push(*number),
                other => panic!("unexpected clock output {other:?}"),
            }
        }
        (sent, events)
    }

    fn done(number: u64) -> FormationMessage {
        FormationMessage::TickDone { number, activated: false }
    }

    #[test]
    fn clock_sends_the_first_tick_to_everyone_and_waits_for_every_answer() {
        let team = [Rank(0), Rank(1), Rank(2)];
        let mut clock = DkClock::new(&team, 0.5, 1);
        assert!(drain(&mut clock).is_empty(), "nothing before the start");
        clock.handle_central_start(Millis(0));
        let (sent, events) = ticks(&drain(&mut clock));
        assert_eq!(sent, team.iter().map(|id| (*id, 1, TickActivation::Probability(0.5))).collect::<Vec<_>>());
        assert_eq!(events, vec![1]);

        clock.handle_message(Millis(1), FormationPeer::Robot(Rank(0)), done(1));
        clock.handle_message(Millis(1), FormationPeer::Robot(Rank(0)), done(1));
        clock.handle_message(Millis(1), FormationPeer::Robot(Rank(2)), done(0));
        clock.handle_message(Millis(1), FormationPeer::Robot(Rank(2)), done(2));
        clock.handle_message(Millis(1), FormationPeer::Robot(Rank(9)), done(1));
        clock.handle_message(Millis(1), FormationPeer::Central, done(1));
        clock.handle_message(
            Millis(1),
            FormationPeer::Robot(Rank(1)),
            FormationMessage::Tick { number: 1, activation: TickActivation::Only(Rank(1)) },
        );
        clock.handle_message(Millis(1), FormationPeer::Robot(Rank(1)), done(1));
        assert!(drain(&mut clock).is_empty(), "robot 2 has not answered tick 1");
        clock.handle_message(Millis(2), FormationPeer::Robot(Rank(2)), FormationMessage::TickDone { number: 1, activated: true });
        let (sent, events) = ticks(&drain(&mut clock));
        assert_eq!(sent.iter().map(|s| (s.0, s.1)).collect::<Vec<_>>(), vec![(Rank(0), 2), (Rank(1), 2), (Rank(2), 2)]);
        assert_eq!(events, vec![2]);
        clock.handle_central_start(Millis(3));
        assert!(drain(&mut clock).is_empty(), "a second start does not restart the ticks");
    }

    #[test]
    fn clock_never_sends_a_tick_before_every_answer_to_the_previous_one() {
        let mut driver = ChaCha8Rng::seed_from_u64(42);
        for probability in [0.0, 0.5] {
            let team: Vec<RobotId> = (0..6).map(Rank).collect();
            let mut clock = DkClock::new(&team, probability, 8);
            clock.handle_central_start(Millis(0));
            let (sent, _) = ticks(&drain(&mut clock));
            let mut current = 1u64;
            let mut unanswered: BTreeSet<RobotId> = sent.iter().map(|s| s.0).collect();
            let mut answered_ticks = 0;
            for _ in 0..20_000 {
                // Any robot, answering the current, the previous or the next tick, possibly twice.
                let id = Rank(driver.random_range(0..7));
                let number = current + driver.random_range(0..3) - 1;
                clock.handle_message(Millis(0), FormationPeer::Robot(id), done(number));
                if number == current {
                    unanswered.remove(&id);
                }
                let (sent, events) = ticks(&drain(&mut clock));
                if sent.is_empty() {
                    assert!(events.is_empty());
                    assert!(!unanswered.is_empty(), "every robot answered tick {current} but no tick {} came", current + 1);
                    continue;
                }
                assert!(unanswered.is_empty(), "tick {} sent while {unanswered:?} owe tick {current}", current + 1);
                current += 1;
                answered_ticks += 1;
                assert_eq!(events, vec![current]);
                assert!(sent.iter().all(|s| s.1 == current));
                unanswered = sent.iter().map(|s| s.0).collect();
                assert_eq!(unanswered, team.iter().copied().collect());
            }
            assert!(answered_ticks > 100, "only {answered_ticks} ticks completed");
        }
    }

    #[test]
    fn one_robot_ticks_draw_every_robot_uniformly() {
        let team: Vec<RobotId> = (0..4).map(Rank).collect();
        for probability in [0.0, -1.0, f64::NAN] {
            let mut clock = DkClock::new(&team, probability, 5);
            clock.handle_central_start(Millis(0));
            let mut counts: BTreeMap<RobotId, u32> = BTreeMap::new();
            for _ in 0..4000 {
                let (sent, _) = ticks(&drain(&mut clock));
                let TickActivation::Only(only) = sent[0].2 else { panic!("P_r = {probability} must give one-robot ticks") };
                assert!(sent.iter().all(|s| s.2 == TickActivation::Only(only)), "one tick names one robot");
                *counts.entry(only).or_default() += 1;
                for id in &team {
                    clock.handle_message(Millis(0), FormationPeer::Robot(*id), done(clock.tick()));
                }
            }
            assert_eq!(counts.len(), 4);
            assert!(counts.values().all(|&c| (850..=1150).contains(&c)), "{counts:?}");
        }
    }

    #[test]
    fn clock_clamps_probabilities_above_one() {
        let mut clock = DkClock::new(&[Rank(0)], 3.0, 0);
        clock.handle_central_start(Millis(0));
        let (sent, _) = ticks(&drain(&mut clock));
        assert_eq!(sent, vec![(Rank(0), 1, TickActivation::Probability(1.0))]);
    }

    #[test]
    fn clock_stops_waiting_for_a_removed_robot() {
        let team = [Rank(0), Rank(1), Rank(2)];
        let mut clock = DkClock::new(&team, 0.0, 2);
        clock.handle_central_start(Millis(0));
        drain(&mut clock);
        clock.handle_message(Millis(1), FormationPeer::Robot(Rank(0)), done(1));
        clock.handle_message(Millis(1), FormationPeer::Robot(Rank(1)), done(1));
        assert!(drain(&mut clock).is_empty());
        clock.handle_peer_removed(Millis(2), Rank(2));
        let (sent, _) = ticks(&drain(&mut clock));
        assert_eq!(sent.iter().map(|s| (s.0, s.1)).collect::<Vec<_>>(), vec![(Rank(0), 2), (Rank(1), 2)]);
        assert!(sent.iter().all(|s| s.2 != TickActivation::Only(Rank(2))));
        // Removing a robot that already answered changes nothing; removing the last one owing an
        // answer moves on; an empty team gets no ticks.
        clock.handle_message(Millis(3), FormationPeer::Robot(Rank(1)), done(2));
        clock.handle_peer_removed(Millis(3), Rank(1));
        assert!(drain(&mut clock).is_empty());
        clock.handle_peer_removed(Millis(4), Rank(0));
        assert!(drain(&mut clock).is_empty());
        clock.handle_peer_removed(Millis(4), Rank(7));
        assert!(drain(&mut clock).is_empty());
    }

    // -- The robot ------------------------------------------------------------------------------

    fn tick(number: u64, activation: TickActivation) -> FormationMessage {
        FormationMessage::Tick { number, activation }
    }

    fn square_with_one_inside() -> Vec<Point> {
        vec![Point::new(1.0, 0.0), Point::new(0.0, 1.0), Point::new(-1.0, 0.0), Point::new(0.0, -1.0), Point::new(0.3, 0.3)]
    }

    #[test]
    fn a_robot_not_activated_answers_at_once_without_a_cycle() {
        let team: Vec<RobotId> = (0..5).map(Rank).collect();
        let mut robot = DkRobot::new(&setup(4, &team, 0));
        robot.handle_start(Millis(0), view(4, &square_with_one_inside()));
        robot.handle_message(Millis(1), FormationPeer::Central, tick(1, TickActivation::Only(Rank(2))));
        robot.handle_message(Millis(1), FormationPeer::Central, tick(2, TickActivation::Probability(0.0)));
        let expected = [1, 2].map(|number| FormationOutput::Send {
            to: FormationPeer::Central,
            message: FormationMessage::TickDone { number, activated: false },
        });
        assert_eq!(drain(&mut robot), expected.to_vec());
    }

    #[test]
    fn an_activated_robot_moves_and_answers_on_arrival() {
        let team: Vec<RobotId> = (0..5).map(Rank).collect();
        let mut robot = DkRobot::new(&setup(4, &team, 0));
        robot.handle_start(Millis(0), view(4, &square_with_one_inside()));
        robot.handle_message(Millis(1), FormationPeer::Central, tick(1, TickActivation::Only(Rank(4))));
        let outputs = drain(&mut robot);
        assert_eq!(outputs.len(), 2, "{outputs:?}");
        assert_eq!(outputs[0], FormationOutput::Event(FormationEvent::ActivationStarted));
        let FormationOutput::MoveTo(target) = outputs[1] else { panic!("{outputs:?}") };
        // The radial projection of (0.3, 0.3) onto the unit circle is inside its cell.
        let expected = Point::new(0.3, 0.3) / 0.18f64.sqrt();
        assert!(distance(&target, &expected) < 1e-9, "{target:?}");
        // A repeated tick, a tick from a robot and a tick during the move change nothing now.
        robot.handle_message(Millis(2), FormationPeer::Central, tick(1, TickActivation::Only(Rank(4))));
        robot.handle_message(Millis(2), FormationPeer::Robot(Rank(0)), tick(7, TickActivation::Only(Rank(4))));
        robot.handle_message(Millis(2), FormationPeer::Central, tick(2, TickActivation::Only(Rank(4))));
        assert!(drain(&mut robot).is_empty());
        robot.handle_arrived(Millis(3));
        assert_eq!(
            drain(&mut robot),
            vec![
                FormationOutput::Event(FormationEvent::ActivationEnded { moved: true }),
                FormationOutput::Send { to: FormationPeer::Central, message: FormationMessage::TickDone { number: 1, activated: true } },
                FormationOutput::Send { to: FormationPeer::Central, message: FormationMessage::TickDone { number: 2, activated: false } },
            ]
        );
        robot.handle_arrived(Millis(4));
        assert!(drain(&mut robot).is_empty(), "a stray arrival is ignored");
    }

    #[test]
    fn a_robot_on_the_sec_stays_while_another_is_inside() {
        let team: Vec<RobotId> = (0..5).map(Rank).collect();
        let mut robot = DkRobot::new(&setup(0, &team, 0));
        robot.handle_start(Millis(0), view(0, &square_with_one_inside()));
        robot.handle_message(Millis(1), FormationPeer::Central, tick(1, TickActivation::Probability(1.0)));
        assert_eq!(
            drain(&mut robot),
            vec![
                FormationOutput::Event(FormationEvent::ActivationStarted),
                FormationOutput::Event(FormationEvent::ActivationEnded { moved: false }),
                FormationOutput::Send { to: FormationPeer::Central, message: FormationMessage::TickDone { number: 1, activated: true } },
            ]
        );
    }

    #[test]
    fn activation_draws_follow_the_probability_and_the_seed() {
        let team: Vec<RobotId> = (0..2).map(Rank).collect();
        let draws = |me: u16, seed: u64| {
            let mut robot = DkRobot::new(&setup(me, &team, seed));
            (1..=2000u64)
                .map(|number| {
                    robot.handle_message(Millis(0), FormationPeer::Central, tick(number, TickActivation::Probability(0.25)));
                    let activated =
                        drain(&mut robot).iter().any(|o| matches!(o, FormationOutput::Event(FormationEvent::ActivationStarted)));
                    activated
                })
                .collect::<Vec<bool>>()
        };
        let first = draws(0, 9);
        assert_eq!(first, draws(0, 9), "same seed and id, same draws");
        assert_ne!(first, draws(1, 9), "each robot has its own stream");
        let rate = first.iter().filter(|a| **a).count() as f64 / first.len() as f64;
        assert!((0.22..0.28).contains(&rate), "{rate}");
    }

    // -- phi_circle and phi_uniform -------------------------------------------------------------

    #[test]
    fn phi_uniform_moves_half_way_to_the_mid_point_of_the_neighbours() {
        let angles = [0.0f64, 1.0, 3.0, 4.5];
        let points: Vec<Point> = angles.iter().map(|a| Point::new(2.0 * a.cos() + 1.0, 2.0 * a.sin() - 3.0)).collect();
        // Robot 1 is between 0 and 2: mid-point 1.5, half way from 1.0 is 1.25.
        let target = dk_target(&view(1, &points), TOLERANCE).unwrap();
        let angle = angle_around(&Point::new(1.0, -3.0), &target);
        assert!((angle - 1.25).abs() < 1e-9, "{angle}");
        assert!((distance(&target, &Point::new(1.0, -3.0)) - 2.0).abs() < 1e-9);
        // Robot 0's arc runs from 3 (at 4.5) through 2π to 1: mid-point (4.5 + 1 + 2π)/2.
        let target = dk_target(&view(0, &points), TOLERANCE).unwrap();
        let mid = (4.5 + 1.0 + TAU) / 2.0;
        let expected = crate::formation::geometry::normalize_angle(TAU + (mid - TAU) / 2.0);
        let angle = angle_around(&Point::new(1.0, -3.0), &target);
        assert!(signed_angle_difference(angle, expected).abs() < 1e-9, "{angle} vs {expected}");
    }

    #[test]
    fn a_uniform_robot_stays() {
        let points: Vec<Point> = (0..5).map(|k| Point::new((TAU * k as f64 / 5.0).cos(), (TAU * k as f64 / 5.0).sin())).collect();
        assert!((0..5).all(|k| dk_target(&view(k, &points), TOLERANCE).is_none()));
    }

    #[test]
    fn an_arc_end_target_is_moved_into_the_arc() {
        // Robot 2 is behind robot 3 (same direction, nearer the centre): its radial projection is
        // in 3's cell, so its nearest arc point is an end of its arc, on a bisector.
        let points = vec![Point::new(-1.0, 0.0), Point::new(1.0, 0.0), Point::new(0.0, 0.2), Point::new(0.0, 0.6)];
        let target = dk_target(&view(2, &points), TOLERANCE).unwrap();
        assert!((distance(&target, &Point::origin()) - 1.0).abs() < 1e-9, "on the circle: {target:?}");
        let own = distance(&target, &points[2]);
        for (k, q) in points.iter().enumerate().filter(|(k, _)| *k != 2) {
            assert!(own < distance(&target, q) - 1e-6, "inside the cell, strictly, against robot {k}: {target:?}");
        }
    }

    #[test]
    fn a_cell_inside_the_disc_heads_for_its_vertex_nearest_the_circle() {
        // Robot 6 at the centre of six robots on the circle: its cell, a hexagon of inradius 1/2,
        // does not reach the circle.
        let mut points: Vec<Point> = (0..6).map(|k| Point::new((TAU * k as f64 / 6.0).cos(), (TAU * k as f64 / 6.0).sin())).collect();
        points.push(Point::new(0.01, 0.0));
        let target = dk_target(&view(6, &points), TOLERANCE).unwrap();
        let reach = distance(&target, &Point::origin());
        assert!(reach > 0.5 && reach < 1.0 / 3f64.sqrt(), "{target:?}");
    }
}
