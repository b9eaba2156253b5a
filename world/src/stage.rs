//! The formation mission's world as both hosts run it (thesis 3.5.1-3.5.3): the continuous
//! [`Floor`] plus the overhead camera's *published* configuration.
//!
//! What is published, and when: the CSC a robot Looks at is the pose of every body, as of the
//! last change of the configuration. A change is a body's arrival (or its stop when blocked) and
//! a robot's removal. A body that is driving keeps its last rest position in the published CSC
//! until it arrives: a Move is atomic for the others (3.5.3 models the activation cycle as one
//! critical section), so no Look ever sees a body part-way along its chord. Idle bodies that a
//! driver pushed appear where they were pushed to at the next change.
//!
//! A body that is blocked ([`FloorEvent::Blocked`], thesis 3.5.1 leaves avoidance to the robot)
//! gives up its goal; once it has braked to a stop it reports arrival where it stands, so an
//! activation always ends.
//!
//! The floor is the square around the starts' smallest enclosing circle with
//! [`FLOOR_MARGIN_M`] of room on every side, so every point of that circle (and the centre) is a
//! reachable goal.

use std::collections::{BTreeMap, BTreeSet};

use coord::coverage::Rank;
use coord::formation::geometry::{smallest_enclosing_circle, Point};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::floor::{BodySpec, Bounds, Floor, FloorError, FloorEvent};

/// Room between the starts' enclosing circle and the floor's edge, in metres.
pub const FLOOR_MARGIN_M: f64 = 0.5;

/// Something that changed the published configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StageEvent {
    /// The body reached its goal (or, if `blocked`, stopped short of it for good).
    Arrived {
        /// The robot.
        id: Rank,
        /// Where it stopped.
        at: Point,
        /// Whether it gave up on a goal it could not reach.
        blocked: bool,
    },
}

/// The floor, the published CSC, and who is driving.
#[derive(Debug, Clone)]
pub struct Stage {
    floor: Floor,
    published: BTreeMap<Rank, Point>,
    /// Bodies that gave up their goal and are braking; they arrive once stopped.
    settling: BTreeSet<Rank>,
}

impl Stage {
    /// A stage with e-puck bodies at `starts` (headings 0) on the floor described above.
    ///
    /// # Errors
    /// Two robots at the same point, overlapping bodies, a repeated id, a non-finite start (see
    /// [`FloorError`]), or no start at all ([`FloorError::InvalidBounds`]).
    pub fn new(starts: &[(Rank, Point)]) -> Result<Stage, FloorError> {
        let points: Vec<Point> = starts.iter().map(|(_, p)| *p).collect();
        if points.iter().any(|p| !(p.x.is_finite() && p.y.is_finite())) {
            let (id, _) = starts.iter().find(|(_, p)| !(p.x.is_finite() && p.y.is_finite())).copied().unwrap_or((Rank(0), Point::origin()));
            return Err(FloorError::NonFiniteStart(id));
        }
        let sec = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(0))
            .map_err(|_| FloorError::InvalidBounds("a formation needs at least one robot"))?;
        let half = sec.radius + FLOOR_MARGIN_M;
        let bounds = Bounds::Rectangle {
            min: Point::new(sec.center.x - half, sec.center.y - half),
            max: Point::new(sec.center.x + half, sec.center.y + half),
        };
        let floor = Floor::new(BodySpec::default(), bounds, &starts.iter().map(|(id, p)| (*id, *p, 0.0)).collect::<Vec<_>>())?;
        Ok(Stage { floor, published: starts.iter().copied().collect(), settling: BTreeSet::new() })
    }

    /// The published CSC: `(id, position)` of every body on the floor, sorted by id.
    pub fn published(&self) -> Vec<(Rank, Point)> {
        self.published.iter().map(|(id, p)| (*id, *p)).collect()
    }

    /// The bodies' true positions now, sorted by id.
    pub fn true_positions(&self) -> Vec<(Rank, Point)> {
        self.floor.csc().iter().map(|pose| (pose.id, pose.position)).collect()
    }

    /// The floor underneath (true poses, headings, wheel speeds).
    pub fn floor(&self) -> &Floor {
        &self.floor
    }

    /// The world time in seconds.
    pub fn time_s(&self) -> f64 {
        self.floor.time_s()
    }

    /// Whether any body is driving or braking: stepping would change something.
    pub fn is_moving(&self) -> bool {
        !self.floor.is_at_rest() || !self.settling.is_empty()
    }

    /// Sends a body to `goal`.
    ///
    /// # Errors
    /// An unknown robot, a non-finite goal, or a goal off the floor.
    pub fn set_goal(&mut self, id: Rank, goal: Point) -> Result<(), FloorError> {
        self.settling.remove(&id);
        self.floor.set_goal(id, goal)
    }

    /// A real robot stopped at `at` facing `heading` ([`Floor::place`]): its body is put there and
    /// the CSC published with it, as at an arrival. Returns that arrival.
    ///
    /// # Errors
    /// As [`Floor::place`].
    pub fn place(&mut self, id: Rank, at: Point, heading: f64) -> Result<StageEvent, FloorError> {
        self.floor.place(id, at, heading)?;
        self.settling.remove(&id);
        self.publish_resting();
        Ok(StageEvent::Arrived { id, at, blocked: false })
    }

    /// Takes a robot off the floor and out of the published CSC (its process died).
    ///
    /// # Errors
    /// An unknown robot.
    pub fn remove(&mut self, id: Rank) -> Result<(), FloorError> {
        self.floor.remove(id)?;
        self.settling.remove(&id);
        self.published.remove(&id);
        self.publish_resting();
        Ok(())
    }

    /// Advances physics by `dt_s` seconds and returns the arrivals, after which the published
    /// CSC is already updated.
    pub fn step(&mut self, dt_s: f64) -> Vec<StageEvent> {
        let mut events = Vec::new();
        for event in self.floor.step(dt_s) {
            match event {
                FloorEvent::Arrived { id, at } => events.push(StageEvent::Arrived { id, at, blocked: false }),
                FloorEvent::Blocked { id } => {
                    // `id` is on the floor: it just reported.
                    let _ = self.floor.clear_goal(id);
                    self.settling.insert(id);
                }
            }
        }
        let stopped: Vec<Rank> =
            self.settling.iter().copied().filter(|id| self.floor.wheel_speeds_mps(*id).is_none_or(|(l, r)| l == 0.0 && r == 0.0)).collect();
        for id in stopped {
            self.settling.remove(&id);
            if let Some(pose) = self.floor.pose(id) {
                events.push(StageEvent::Arrived { id, at: pose.position, blocked: true });
            }
        }
        if !events.is_empty() {
            self.publish_resting();
        }
        events
    }

    fn publish_resting(&mut self) {
        for pose in self.floor.csc() {
            let driving = self.floor.goal(pose.id).is_some() || self.settling.contains(&pose.id);
            if !driving {
                self.published.insert(pose.id, pose.position);
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn stage(starts: &[(u16, f64, f64)]) -> Stage {
        Stage::new(&starts.iter().map(|(id, x, y)| (Rank(*id), Point::new(*x, *y))).collect::<Vec<_>>()).unwrap()
    }

    fn run_until_arrival(stage: &mut Stage) -> Vec<StageEvent> {
        for _ in 0..10_000 {
            let events = stage.step(0.02);
            if !events.is_empty() {
                return events;
            }
        }
        panic!("no arrival in 200 s");
    }

    #[test]
    fn a_driving_body_is_published_only_when_it_arrives() {
        let mut stage = stage(&[(0, 0.0, 0.0), (1, 1.0, 0.0), (2, 0.0, 1.0)]);
        stage.set_goal(Rank(0), Point::new(0.3, 0.3)).unwrap();
        stage.step(0.5);
        assert!(stage.is_moving());
        assert_eq!(stage.published()[0].1, Point::new(0.0, 0.0), "mid-move the CSC keeps the rest pose");
        assert!((stage.true_positions()[0].1 - Point::new(0.0, 0.0)).norm() > 0.01);
        let events = run_until_arrival(&mut stage);
        assert!(matches!(events[..], [StageEvent::Arrived { id: Rank(0), blocked: false, .. }]));
        assert!((stage.published()[0].1 - Point::new(0.3, 0.3)).norm() < 0.003);
        assert!(!stage.is_moving());
    }

    #[test]
    fn coincident_starts_are_an_error_naming_both_robots() {
        let err = Stage::new(&[(Rank(0), Point::new(0.0, 0.0)), (Rank(3), Point::new(0.0, 0.0))]).unwrap_err();
        assert_eq!(err, FloorError::CoincidentStarts { a: Rank(0), b: Rank(3) });
        assert!(err.to_string().contains("same point"));
    }

    #[test]
    fn a_blocked_body_still_arrives_where_it_stopped() {
        // Robot 1 drives straight into robot 2, which is pushed, against robot 3, which a wall
        // of the floor holds: the push jams and robot 1 gives up.
        let mut stage = stage(&[(0, -1.0, 0.0), (1, 0.0, 0.0), (2, 0.07, 0.0), (3, 0.14, 0.0), (4, 1.0, 0.0)]);
        stage.set_goal(Rank(3), Point::new(1.0 - 0.07, 0.0)).unwrap();
        stage.set_goal(Rank(1), Point::new(0.9, 0.0)).unwrap();
        stage.set_goal(Rank(4), Point::new(0.14 + 0.07, 0.0)).unwrap();
        let mut arrived = BTreeSet::new();
        for _ in 0..20 {
            for StageEvent::Arrived { id, .. } in run_until_arrival(&mut stage) {
                arrived.insert(id);
            }
            if arrived.len() == 3 {
                break;
            }
        }
        assert_eq!(arrived, [Rank(1), Rank(3), Rank(4)].into_iter().collect(), "every goal ends in an arrival");
    }

    #[test]
    fn a_placed_body_is_published_where_it_was_put_and_a_place_off_the_floor_is_refused() {
        let mut stage = stage(&[(0, 0.0, 0.0), (1, 1.0, 0.0)]);
        stage.set_goal(Rank(0), Point::new(0.5, 0.5)).unwrap();
        stage.step(0.1);
        let event = stage.place(Rank(0), Point::new(0.2, 0.4), 1.0).unwrap();
        assert_eq!(event, StageEvent::Arrived { id: Rank(0), at: Point::new(0.2, 0.4), blocked: false });
        assert_eq!(stage.published()[0], (Rank(0), Point::new(0.2, 0.4)));
        assert_eq!(stage.floor().pose(Rank(0)).unwrap().heading, 1.0);
        assert!(!stage.is_moving(), "the placed body has no goal left and stands still");
        assert!(matches!(stage.place(Rank(0), Point::new(50.0, 0.0), 0.0), Err(FloorError::PoseOutsideBounds { .. })));
        assert!(matches!(stage.place(Rank(0), Point::new(f64::NAN, 0.0), 0.0), Err(FloorError::NonFinitePose(_))));
        assert!(matches!(stage.place(Rank(7), Point::new(0.0, 0.0), 0.0), Err(FloorError::UnknownRobot(_))));
        assert_eq!(stage.published()[0], (Rank(0), Point::new(0.2, 0.4)), "a refused place changes nothing");
    }

    #[test]
    fn a_removed_robot_leaves_the_csc() {
        let mut stage = stage(&[(0, 0.0, 0.0), (1, 1.0, 0.0)]);
        stage.remove(Rank(1)).unwrap();
        assert_eq!(stage.published(), vec![(Rank(0), Point::new(0.0, 0.0))]);
        assert!(stage.remove(Rank(1)).is_err());
    }
}
