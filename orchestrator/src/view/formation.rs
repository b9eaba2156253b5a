//! The view's picture of a live formation run (thesis chapter 3): the robots where the world last
//! placed them, each one's heading and trail, the smallest enclosing circle (SEC) of the pattern
//! and the target angles on it, folded from the same trace lines the run writes to
//! `trace.jsonl` ([`FormationTraceLine`]), so the page shows what the trace says.
//!
//! What the trace does not carry is derived here by one display rule each, stated so nobody
//! mistakes it for the algorithms' own state:
//! - **heading**: the floor reports positions only, so a robot's heading is the direction of its
//!   last displacement (none before it first moves);
//! - **SEC**: the circle of the convergence test ([`coord::formation::convergence::check`], the
//!   same function the hosts apply): of every live robot for STATE and DK, of the followers for
//!   the leader variants (3.3), whose leader belongs at its centre;
//! - **target angles**: where the uniform formation of 3.2 would put each pattern robot, keeping
//!   the robots' angular order around the SEC: slot `k` of the `N` robots sorted by angle is at
//!   `φ + 2πk/N`, with `φ` the circular mean of `angle_k − 2πk/N` (the rotation that fits the
//!   robots best). The nodes compute their own targets in their local frames and do not report
//!   them, so these are the view's, not the algorithm's.
//!
//! Bounded like the coverage picture: each trail by [`TRAIL_CAP`] points, the events by
//! [`EVENT_CAP`].
//!
//! The same picture serves `orchestrator replay` of a finished formation run
//! ([`crate::view::replay`]): the trace's lines folded at the replay's pace, pausable (the
//! replay's clock) and rebuilt on a seek ([`FormationPicture::replace_with`]), which a live
//! formation run is not.

use std::collections::VecDeque;
use std::f64::consts::TAU;

use coord::formation::convergence::{check, Tolerance};
use coord::formation::geometry::{angle_around, Point};
use coord::formation::node::{FormationAlgorithm, RobotId};
use serde::Serialize;

use super::state::{Cursor, EventLog, ReplayControl, ReplayInfo, ReplayPosition, ViewEvent, TRAIL_CAP};
use crate::formation::metrics::FormationTraceLine;

/// What the page needs once.
#[derive(Debug, Clone, Serialize)]
pub struct FormationInit {
    /// Always `formation`: the page's choice of drawing.
    pub mission: &'static str,
    /// The algorithm's name.
    pub algorithm: &'static str,
    /// The robots' ids.
    pub robots: Vec<u16>,
    /// Start positions `[x, y]` in metres, by id order.
    pub starts: Vec<[f64; 2]>,
    /// The convergence test's tolerances.
    pub angle_tolerance_rad: f64,
    /// As a fraction of the radius.
    pub radius_tolerance: f64,
    /// Whether the run takes `pause`: a replay's clock does; a live run's nodes do not.
    pub pausable: bool,
    /// Set when the page shows a replay (`orchestrator replay`): `last_iteration` is the
    /// trace's activations, the seek range.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<ReplayInfo>,
}

/// One robot as the trace tells it.
#[derive(Debug, Clone)]
struct RobotView {
    id: u16,
    at: Point,
    heading: Option<f64>,
    /// Positions reported so far; the trail holds the last `trail.len()` of them.
    moves: u64,
    trail: VecDeque<[f64; 2]>,
    activations: u64,
    /// `killed` or `removed`, with the world time.
    down: Option<(&'static str, f64)>,
}

/// The pattern's circle.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SecView {
    /// Centre x, metres.
    pub x: f64,
    /// Centre y, metres.
    pub y: f64,
    /// Radius, metres.
    pub r: f64,
}

/// A pattern robot's angle around the SEC and its target angle (radians, `[0, 2π)`).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TargetView {
    /// The robot.
    pub id: u16,
    /// Where it is.
    pub angle: f64,
    /// Where the uniform formation would put it.
    pub target: f64,
}

/// A robot in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct FormationFrameRobot {
    /// Its id.
    pub id: u16,
    /// Where it stands, metres.
    pub x: f64,
    /// Where it stands, metres.
    pub y: f64,
    /// The direction of its last displacement (radians), if it has moved.
    pub heading: Option<f64>,
    /// Activations begun.
    pub activations: u64,
    /// `alive`, `killed` or `removed`.
    pub state: &'static str,
    /// The world time it went down at.
    pub down_at_s: Option<f64>,
    /// Whether `trail` restarts the trail (the reader fell behind more than [`TRAIL_CAP`]).
    pub trail_reset: bool,
    /// Positions since the reader's previous frame, oldest first.
    pub trail: Vec<[f64; 2]>,
}

/// What a reader gets per tick.
#[derive(Debug, Clone, Serialize)]
pub struct FormationFrame {
    /// World seconds, as far as the trace has come.
    pub t_s: f64,
    /// Activations begun, all robots.
    pub activations: u64,
    /// Robots alive.
    pub alive: usize,
    /// The leader (leader-follower variants), which belongs at the SEC's centre.
    pub leader: Option<u16>,
    /// The pattern's SEC, once there are two distinct pattern robots.
    pub sec: Option<SecView>,
    /// Each pattern robot's angle and target angle.
    pub targets: Vec<TargetView>,
    /// The largest `|gap − 2π/N|`.
    pub max_angle_error_rad: Option<f64>,
    /// Whether the live robots pass the convergence test.
    pub converged: bool,
    /// Every robot.
    pub robots: Vec<FormationFrameRobot>,
    /// New events (kills, removals, peers found dead, first convergence).
    pub events: Vec<ViewEvent>,
    /// Why the run ended, once it has.
    pub ended: Option<String>,
    /// Trace lines folded in.
    pub records: u64,
    /// Whether a replay is paused (a live formation run never is).
    pub paused: bool,
    /// A replay's position.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<ReplayPosition>,
}

/// The run's picture.
#[derive(Debug, Clone)]
pub struct FormationPicture {
    init: FormationInit,
    algorithm: FormationAlgorithm,
    tolerance: Tolerance,
    robots: Vec<RobotView>,
    t_s: f64,
    events: EventLog,
    ever_converged: bool,
    ended: Option<String>,
    records: u64,
    /// The replay's pause, position and rebuild counter.
    pub(crate) control: ReplayControl,
}

impl FormationPicture {
    /// The picture before the first activation: the robots at their starts.
    pub fn new(algorithm: FormationAlgorithm, starts: &[(RobotId, Point)], tolerance: Tolerance) -> FormationPicture {
        let init = FormationInit {
            mission: "formation",
            algorithm: algorithm.name(),
            robots: starts.iter().map(|(id, _)| id.0).collect(),
            starts: starts.iter().map(|(_, p)| [p.x, p.y]).collect(),
            angle_tolerance_rad: tolerance.angle_rad,
            radius_tolerance: tolerance.radius_fraction,
            pausable: false,
            replay: None,
        };
        let robots = starts
            .iter()
            .map(|(id, p)| RobotView {
                id: id.0,
                at: *p,
                heading: None,
                moves: 0,
                trail: VecDeque::from([[p.x, p.y]]),
                activations: 0,
                down: None,
            })
            .collect();
        FormationPicture {
            init,
            algorithm,
            tolerance,
            robots,
            t_s: 0.0,
            events: EventLog::default(),
            ever_converged: false,
            ended: None,
            records: 0,
            control: ReplayControl::default(),
        }
    }

    /// Makes this the picture of a replay of a trace described by `info`.
    pub fn set_replay(&mut self, info: ReplayInfo) {
        self.init.replay = Some(info);
        self.init.pausable = true;
        self.control.start();
    }

    /// Replaces the picture with `next` (a replay's seek), keeping the pause and bumping the
    /// generation so that every reader starts over.
    pub fn replace_with(&mut self, mut next: FormationPicture) {
        self.control.hand_on_to(&mut next.control);
        *self = next;
    }

    /// Activations begun, all robots: a replay's seek position.
    pub fn activations(&self) -> u64 {
        self.robots.iter().map(|r| r.activations).sum()
    }

    /// The page's `init`.
    pub fn init(&self) -> &FormationInit {
        &self.init
    }

    fn robot(&mut self, id: u16) -> Option<&mut RobotView> {
        self.robots.iter_mut().find(|r| r.id == id)
    }

    fn note(&mut self, text: String) {
        // Formation traces are timed in world seconds; the panel shows them as milliseconds of
        // world time like the coverage page's.
        self.events.push(ViewEvent { t_ms: (self.t_s * 1000.0) as u64, text });
    }

    /// Folds one trace line in. Lines of unknown robots are ignored.
    pub fn record(&mut self, line: &FormationTraceLine) {
        self.records += 1;
        match line {
            FormationTraceLine::ActivationStarted { t_s, robot, .. } => {
                self.t_s = self.t_s.max(*t_s);
                if let Some(robot) = self.robot(*robot) {
                    robot.activations += 1;
                }
            }
            FormationTraceLine::ActivationEnded { t_s, .. } => self.t_s = self.t_s.max(*t_s),
            FormationTraceLine::Killed { t_s, robot, .. } | FormationTraceLine::Removed { t_s, robot, .. } => {
                self.t_s = self.t_s.max(*t_s);
                let how = if matches!(line, FormationTraceLine::Killed { .. }) { "killed" } else { "removed" };
                let at = *t_s;
                let Some(view) = self.robot(*robot) else { return };
                // A killed robot's body is removed later: it stays `killed`.
                if view.down.is_none() {
                    view.down = Some((how, at));
                }
                let text = if how == "killed" {
                    format!("robot {robot} killed at {at:.1} world s")
                } else {
                    format!("robot {robot}'s body left the floor at {at:.1} world s")
                };
                self.note(text);
            }
            FormationTraceLine::PeerDead { t_s, robot, peer, .. } => {
                self.t_s = self.t_s.max(*t_s);
                let by = robot.map_or("the clock".to_owned(), |r| format!("robot {r}"));
                self.note(format!("{by} found robot {peer} dead (its heartbeat fell silent)"));
            }
            FormationTraceLine::Positions { t_s, robots } => {
                self.t_s = self.t_s.max(*t_s);
                for (id, x, y) in robots {
                    let Some(view) = self.robot(*id) else { continue };
                    let to = Point::new(*x, *y);
                    let step = to - view.at;
                    if step.norm() > 1e-9 {
                        view.heading = Some(step.y.atan2(step.x));
                        view.at = to;
                        view.moves += 1;
                        if view.trail.len() == TRAIL_CAP {
                            view.trail.pop_front();
                        }
                        view.trail.push_back([*x, *y]);
                    }
                }
                if !self.ever_converged && self.shape().is_some_and(|s| s.converged) {
                    self.ever_converged = true;
                    let t = self.t_s;
                    self.note(format!("the live robots first pass the convergence test at {t:.1} world s"));
                }
            }
        }
    }

    /// The live robots' ids.
    fn live(&self) -> Vec<RobotId> {
        self.robots.iter().filter(|r| r.down.is_none()).map(|r| coord::coverage::Rank(r.id)).collect()
    }

    /// The SEC, the targets and the test's verdict on the live robots.
    fn shape(&self) -> Option<Shape> {
        let live = self.live();
        let leader = self.algorithm.leader(&live);
        let pattern: Vec<(u16, Point)> =
            self.robots.iter().filter(|r| r.down.is_none() && Some(coord::coverage::Rank(r.id)) != leader).map(|r| (r.id, r.at)).collect();
        let leader_at = leader.and_then(|l| self.robots.iter().find(|r| r.id == l.0)).map(|r| r.at);
        let points: Vec<Point> = pattern.iter().map(|(_, p)| *p).collect();
        let verdict = check(&points, leader_at, &self.tolerance)?;
        Some(Shape {
            leader: leader.map(|l| l.0),
            sec: SecView { x: verdict.sec.center.x, y: verdict.sec.center.y, r: verdict.sec.radius },
            targets: target_angles(&verdict.sec.center, &pattern),
            max_angle_error_rad: verdict.max_angle_error_rad,
            converged: verdict.converged,
        })
    }

    /// What is new for `cursor`, and the whole status.
    pub fn frame(&self, cursor: &mut Cursor) -> FormationFrame {
        cursor.robot_moves.resize(self.robots.len(), 0);
        let robots = self
            .robots
            .iter()
            .zip(cursor.robot_moves.iter_mut())
            .map(|(robot, seen)| {
                // `seen` is the moves this reader has had plus one (0: nothing sent yet); the
                // trail starts with the start position, one point more than the moves.
                let kept = robot.trail.len() as u64;
                let (reset, skip) = match seen.checked_sub(1) {
                    Some(had) if robot.moves - had < kept => (false, kept - (robot.moves - had)),
                    _ => (true, 0),
                };
                *seen = robot.moves + 1;
                FormationFrameRobot {
                    id: robot.id,
                    x: robot.at.x,
                    y: robot.at.y,
                    heading: robot.heading,
                    activations: robot.activations,
                    state: robot.down.map_or("alive", |(how, _)| how),
                    down_at_s: robot.down.map(|(_, at)| at),
                    trail_reset: reset,
                    trail: robot.trail.iter().skip(skip as usize).copied().collect(),
                }
            })
            .collect();
        let events = self.events.since(&mut cursor.events);
        let shape = self.shape();
        FormationFrame {
            t_s: self.t_s,
            activations: self.robots.iter().map(|r| r.activations).sum(),
            alive: self.robots.iter().filter(|r| r.down.is_none()).count(),
            leader: shape.as_ref().and_then(|s| s.leader),
            sec: shape.as_ref().map(|s| s.sec),
            targets: shape.as_ref().map(|s| s.targets.clone()).unwrap_or_default(),
            max_angle_error_rad: shape.as_ref().map(|s| s.max_angle_error_rad),
            converged: shape.is_some_and(|s| s.converged),
            robots,
            events,
            ended: self.ended.clone(),
            records: self.records,
            paused: self.control.paused(),
            replay: self.control.position(),
        }
    }

    /// Marks the run ended.
    pub fn end(&mut self, reason: &str) {
        self.ended = Some(reason.to_owned());
    }

    /// Whether the run has ended.
    pub fn ended(&self) -> bool {
        self.ended.is_some()
    }

    /// World seconds, activations begun and robots alive, for `status`.
    pub fn progress(&self) -> (f64, u64, usize) {
        (self.t_s, self.robots.iter().map(|r| r.activations).sum(), self.robots.iter().filter(|r| r.down.is_none()).count())
    }

    /// Whether the live robots pass the convergence test now.
    pub fn converged(&self) -> bool {
        self.shape().is_some_and(|s| s.converged)
    }
}

#[derive(Debug, Clone)]
struct Shape {
    leader: Option<u16>,
    sec: SecView,
    targets: Vec<TargetView>,
    max_angle_error_rad: f64,
    converged: bool,
}

/// The uniform formation that keeps the robots' angular order around `center` and fits them
/// best (see the module doc).
fn target_angles(center: &Point, pattern: &[(u16, Point)]) -> Vec<TargetView> {
    let mut around: Vec<(u16, f64)> = pattern.iter().map(|(id, p)| (*id, angle_around(center, p))).collect();
    around.sort_by(|a, b| a.1.total_cmp(&b.1));
    let n = around.len();
    if n == 0 {
        return Vec::new();
    }
    let gap = TAU / n as f64;
    let (sin, cos) = around.iter().enumerate().fold((0.0, 0.0), |(s, c), (k, (_, angle))| {
        let offset = angle - gap * k as f64;
        (s + offset.sin(), c + offset.cos())
    });
    let phase = sin.atan2(cos);
    around
        .iter()
        .enumerate()
        .map(|(k, (id, angle))| TargetView { id: *id, angle: *angle, target: (phase + gap * k as f64).rem_euclid(TAU) })
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use coord::coverage::Rank;

    use super::*;

    fn starts(points: &[(f64, f64)]) -> Vec<(RobotId, Point)> {
        points.iter().enumerate().map(|(i, (x, y))| (Rank(i as u16), Point::new(*x, *y))).collect()
    }

    #[test]
    fn targets_of_a_uniform_formation_are_where_its_robots_stand() {
        let center = Point::new(1.0, 2.0);
        let pattern: Vec<(u16, Point)> = (0..5u16)
            .map(|k| {
                let a = 0.4 + TAU * f64::from(k) / 5.0;
                (k, Point::new(center.x + a.cos(), center.y + a.sin()))
            })
            .collect();
        for t in target_angles(&center, &pattern) {
            let off = (t.angle - t.target).rem_euclid(TAU);
            assert!(off.min(TAU - off) < 1e-9, "{t:?}");
        }
    }

    #[test]
    fn targets_keep_the_order_and_are_evenly_spaced() {
        let center = Point::new(0.0, 0.0);
        let angles = [0.1f64, 1.0, 2.5, 4.0];
        let pattern: Vec<(u16, Point)> = angles.iter().enumerate().map(|(i, a)| (i as u16, Point::new(a.cos(), a.sin()))).collect();
        let targets = target_angles(&center, &pattern);
        assert_eq!(targets.iter().map(|t| t.id).collect::<Vec<_>>(), vec![0, 1, 2, 3]);
        for pair in targets.windows(2) {
            let gap = (pair[1].target - pair[0].target).rem_euclid(TAU);
            assert!((gap - TAU / 4.0).abs() < 1e-9);
        }
    }

    #[test]
    fn the_picture_folds_positions_kills_and_headings_from_the_trace() {
        let mut picture =
            FormationPicture::new(FormationAlgorithm::State, &starts(&[(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]), Tolerance::default());
        let mut cursor = Cursor::default();
        let first = picture.frame(&mut cursor);
        assert_eq!(first.alive, 3);
        assert!(first.sec.is_some());
        assert!(first.robots.iter().all(|r| r.heading.is_none() && r.trail_reset && r.trail.len() == 1));
        picture.record(&FormationTraceLine::ActivationStarted { t_s: 0.5, robot: 1, wall_us: None });
        picture.record(&FormationTraceLine::Positions { t_s: 1.0, robots: vec![(0, 0.0, 0.0), (1, 1.0, 1.0), (2, 0.0, 1.0)] });
        picture.record(&FormationTraceLine::Killed { t_s: 1.5, robot: 2, wall_us: 0 });
        let next = picture.frame(&mut cursor);
        assert_eq!((next.activations, next.alive, next.records), (1, 2, 3));
        let moved = &next.robots[1];
        assert!((moved.heading.unwrap() - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert_eq!((moved.trail_reset, moved.trail.clone()), (false, vec![[1.0, 1.0]]));
        assert_eq!(next.robots[2].state, "killed");
        assert_eq!(next.events.len(), 1);
        assert!(next.targets.iter().all(|t| t.id != 2), "a dead robot is not in the pattern");
        let quiet = picture.frame(&mut cursor);
        assert!(quiet.events.is_empty() && quiet.robots.iter().all(|r| r.trail.is_empty()));
    }
}
