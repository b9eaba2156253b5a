//! A kinematic test host for formation nodes: bodies move in straight lines at the e-puck's
//! speed and arrive exactly, messages take a fixed latency, every robot sees the CSC in its own
//! random frame (rotation, translation, scale; same handedness). It exists so the algorithms can
//! be tested inside `coord`; the real simulated host (with the continuous floor's physics and
//! contacts) lives outside this crate.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::formation::convergence;
use crate::formation::geometry::{Frame, Point};
use crate::formation::node::{FormationEvent, FormationMessage, FormationNode, LocalView, RobotId};
use crate::host::{Driver, Effect, FormationFamily, FormationObservation, Input, NodeId};
use crate::time::Millis;

/// Body speed (m/s), the e-puck's wheel limit.
pub const SPEED_MPS: f64 = 0.13;
/// One-way message latency.
pub const LATENCY_MS: u64 = 1;

/// What a harness run produced.
#[derive(Debug, Clone)]
pub struct HarnessOutcome {
    /// Whether the robots ended uniform on one circle within the tolerances.
    pub converged: bool,
    /// Activation cycles per robot (silent ones included).
    pub activations: BTreeMap<RobotId, u64>,
    /// True final positions (global frame).
    pub positions: BTreeMap<RobotId, Point>,
    /// Virtual time at the end.
    pub time_ms: u64,
    /// Pairs of robots that were ever active at the same moment, as (a, b) with a < b.
    pub overlaps: Vec<(RobotId, RobotId)>,
}

enum Event {
    Deliver { to: NodeId, from: NodeId, message: FormationMessage },
    Arrive { id: RobotId, at: Point },
}

/// Whether `positions` are uniform on one circle within `angle_tol` (rad) and `radius_tol` (a
/// fraction of the radius): [`convergence::check`] without a leader.
pub fn is_uniform(positions: &[Point], angle_tol: f64, radius_tol: f64) -> bool {
    let tolerance = convergence::Tolerance { angle_rad: angle_tol, radius_fraction: radius_tol };
    positions.len() < 2 || convergence::check(positions, None, &tolerance).is_some_and(|c| c.converged)
}

type Hosted = Driver<FormationFamily, Box<dyn FormationNode>>;

/// Runs `robots` (and the optional DK `clock`) from `starts` until uniform or `max_ms` of virtual
/// time. `frames_seed` draws each robot's local frame. Every node is pumped through
/// [`Driver`], the host protocol the process and the simulated host use.
pub fn run(
    robots: BTreeMap<RobotId, Box<dyn FormationNode>>,
    clock: Option<Box<dyn FormationNode>>,
    starts: &BTreeMap<RobotId, Point>,
    frames_seed: u64,
    max_ms: u64,
) -> HarnessOutcome {
    let mut rng = ChaCha8Rng::seed_from_u64(frames_seed);
    let frames: BTreeMap<RobotId, Frame> = starts
        .keys()
        .map(|id| {
            let origin = Point::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0));
            let frame = Frame::new(origin, rng.random_range(0.0..std::f64::consts::TAU), rng.random_range(0.2..5.0))
                .unwrap_or_else(|_| Frame::identity());
            (*id, frame)
        })
        .collect();
    let mut robots: BTreeMap<RobotId, Hosted> = robots.into_iter().map(|(id, node)| (id, Driver::new(node))).collect();
    let mut clock: Option<Hosted> = clock.map(Driver::new);
    let mut positions = starts.clone();
    let mut queue: BTreeMap<(u64, u64), Event> = BTreeMap::new();
    let mut seq = 0u64;
    let mut now = 0u64;
    let mut active: BTreeMap<RobotId, bool> = starts.keys().map(|id| (*id, false)).collect();
    let mut activations: BTreeMap<RobotId, u64> = starts.keys().map(|id| (*id, 0)).collect();
    let mut overlaps = Vec::new();
    // Positions change only on arrival; the (SEC-computing) uniformity check runs only then, or
    // when the last active robot ends its activation.
    let mut check_uniform = true;
    let view_of = |id: RobotId, positions: &BTreeMap<RobotId, Point>| {
        LocalView::new(id, positions.iter().map(|(r, p)| (*r, frames[&id].to_local(p))).collect())
    };
    for (id, robot) in robots.iter_mut() {
        robot.handle(Millis(0), Input::Start(Some(view_of(*id, &positions))));
    }
    if let Some(clock) = clock.as_mut() {
        clock.handle(Millis(0), Input::Start(None));
    }
    loop {
        // Carry out every node's effects.
        let mut progressed = true;
        while progressed {
            progressed = false;
            let ids: Vec<RobotId> = robots.keys().copied().collect();
            for id in ids {
                while let Some(effect) = robots.get_mut(&id).and_then(|r| r.poll_effect()) {
                    progressed = true;
                    match effect {
                        Effect::Send { to, message } => {
                            seq += 1;
                            queue.insert((now + LATENCY_MS, seq), Event::Deliver { to, from: NodeId::Robot(id), message });
                        }
                        Effect::Command(local) => {
                            let target = frames[&id].to_global(&local);
                            let travel = ((target - positions[&id]).norm() / SPEED_MPS * 1000.0).ceil() as u64;
                            seq += 1;
                            queue.insert((now + travel.max(1), seq), Event::Arrive { id, at: target });
                        }
                        Effect::Event(FormationEvent::ActivationStarted) => {
                            *activations.entry(id).or_default() += 1;
                            for (other, on) in &active {
                                if *on && *other != id {
                                    overlaps.push((id.min(*other), id.max(*other)));
                                }
                            }
                            active.insert(id, true);
                        }
                        Effect::Event(FormationEvent::ActivationEnded { .. }) => {
                            active.insert(id, false);
                        }
                        Effect::Event(_) | Effect::Trapped => {}
                    }
                }
            }
            if let Some(clock) = clock.as_mut() {
                while let Some(effect) = clock.poll_effect() {
                    progressed = true;
                    if let Effect::Send { to, message } = effect {
                        seq += 1;
                        queue.insert((now + LATENCY_MS, seq), Event::Deliver { to, from: NodeId::Central, message });
                    }
                }
            }
        }
        let idle = active.values().all(|a| !a);
        if check_uniform && idle {
            check_uniform = false;
            let all: Vec<Point> = positions.values().copied().collect();
            if is_uniform(&all, 0.02, 0.01) {
                return HarnessOutcome { converged: true, activations, positions, time_ms: now, overlaps };
            }
        }
        let next_timer = robots.values().filter_map(|r| r.next_wakeup()).chain(clock.iter().filter_map(|c| c.next_wakeup())).min();
        let next_event = queue.keys().next().map(|(t, _)| *t);
        let Some(next) = [next_event, next_timer.map(|t| t.0)].into_iter().flatten().min() else {
            return HarnessOutcome { converged: false, activations, positions, time_ms: now, overlaps };
        };
        if next > max_ms {
            return HarnessOutcome { converged: false, activations, positions, time_ms: now, overlaps };
        }
        now = now.max(next);
        if next_event == Some(next) {
            let Some((_, event)) = queue.pop_first() else { continue };
            match event {
                Event::Deliver { to: NodeId::Robot(id), from, message } => {
                    if let Some(robot) = robots.get_mut(&id) {
                        robot.handle(Millis(now), Input::Message { from, message });
                    }
                }
                Event::Deliver { to: NodeId::Central, from, message } => {
                    if let Some(clock) = clock.as_mut() {
                        clock.handle(Millis(now), Input::Message { from, message });
                    }
                }
                Event::Arrive { id, at } => {
                    positions.insert(id, at);
                    check_uniform = true;
                    let ids: Vec<RobotId> = robots.keys().copied().collect();
                    for other in ids {
                        let view = view_of(other, &positions);
                        if let Some(robot) = robots.get_mut(&other) {
                            robot.handle(Millis(now), Input::Observation(FormationObservation::View(view)));
                        }
                    }
                    if let Some(robot) = robots.get_mut(&id) {
                        robot.handle(Millis(now), Input::Observation(FormationObservation::Arrived));
                    }
                }
            }
        } else {
            for robot in robots.values_mut().chain(clock.as_mut()) {
                if robot.next_wakeup().is_some_and(|t| t.0 <= now) {
                    robot.wake(Millis(now));
                }
            }
        }
    }
}

/// Start positions: `n` robots on a circle of `diameter` (best: nearly balanced; random;
/// worst: clustered on a short arc), or `scattered` inside it, as figures 3.16-3.18 describe.
pub fn placement(kind: &str, n: usize, diameter: f64, seed: u64) -> BTreeMap<RobotId, Point> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let r = diameter / 2.0;
    let tau = std::f64::consts::TAU;
    (0..n)
        .map(|i| {
            let angle = match kind {
                "best" => tau * i as f64 / n as f64 + rng.random_range(-0.1..0.1) * tau / n as f64,
                "worst" => rng.random_range(0.0..tau / 4.0),
                _ => rng.random_range(0.0..tau),
            };
            let radius = if kind == "scattered" && i > 1 { r * rng.random_range(0.1..1.0) } else { r };
            // Two robots on the circle at opposite ends keep the scattered set's SEC this circle.
            let angle = if kind == "scattered" && i < 2 { std::f64::consts::PI * i as f64 } else { angle };
            (crate::coverage::Rank(i as u16), Point::new(radius * angle.cos(), radius * angle.sin()))
        })
        .collect()
}
