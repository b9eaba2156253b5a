//! The go-to-goal controller of a bridged robot: a motion goal (a point on the floor: the centre
//! of the next grid cell, or a formation target) and the pose feed in, wheel speeds out.
//!
//! The stock firmware only sets wheel speeds, so the bridge closes the loop itself. The rule is
//! the usual turn-then-drive law of a differential-drive robot (no thesis section prescribes
//! one; 3.6.2 only says the robots were driven by wheel-speed commands):
//!
//! - the bearing error α is the angle from the robot's heading to the goal;
//! - while |α| exceeds [`ControllerConfig::turn_in_place_rad`] the robot turns on the spot at a
//!   speed proportional to α;
//! - otherwise it drives at a speed proportional to the distance, scaled by cos α, and steers
//!   proportionally to α;
//! - both wheel speeds are then scaled together (so the curve keeps its shape) to stay within
//!   [`ControllerConfig::max_wheel_speed`];
//! - within [`ControllerConfig::arrival_tolerance_m`] of the goal it stops and reports arrival.
//!
//! It stops with an error, and never drives blind, when the goal's time limit passes or the
//! newest pose is older than [`ControllerConfig::stale_pose_ms`]: the node then treats the robot
//! as failed (a stock e-puck keeps driving at its last speed until told to stop).

use std::time::Duration;

use thiserror::Error;

use crate::odometry::Wheels;
use crate::sercom::MAX_WHEEL_SPEED;
use crate::{wrap_angle, Pose};

/// The controller's settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// The robot's wheels.
    pub wheels: Wheels,
    /// Arrived within this distance of the goal, metres (default 5 mm: a tenth of a 5 cm cell).
    pub arrival_tolerance_m: f64,
    /// Turn on the spot while the bearing error exceeds this, radians (default 0.35, 20°).
    pub turn_in_place_rad: f64,
    /// Forward speed per metre of distance, 1/s (default 4: full speed from 3 cm out).
    pub distance_gain: f64,
    /// Turn rate per radian of bearing error, 1/s (default 6).
    pub bearing_gain: f64,
    /// The fastest wheel speed commanded, steps/s (default and at most 1000).
    pub max_wheel_speed: i32,
    /// A pose older than this stops the robot, milliseconds (default 500).
    pub stale_pose_ms: u64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            wheels: Wheels::EPUCK,
            arrival_tolerance_m: 0.005,
            turn_in_place_rad: 0.35,
            distance_gain: 4.0,
            bearing_gain: 6.0,
            max_wheel_speed: MAX_WHEEL_SPEED,
            stale_pose_ms: 500,
        }
    }
}

impl ControllerConfig {
    /// The controller of a formation robot's moves: the default, stopping within
    /// [`FORMATION_ARRIVAL_TOLERANCE_M`] (what robot-node drives, and what the sim-to-real check
    /// bounds a formation move with).
    pub fn formation() -> Self {
        Self { arrival_tolerance_m: FORMATION_ARRIVAL_TOLERANCE_M, ..Self::default() }
    }

    /// The fastest the robot drives straight, metres per second (the e-puck's 1000 steps/s are
    /// 0.129 m/s).
    pub fn top_speed_mps(&self) -> f64 {
        f64::from(self.max_wheel_speed.clamp(1, MAX_WHEEL_SPEED)) * self.wheels.metres_per_step()
    }

    /// An upper bound on how long this controller takes to drive `distance_m` from a standstill
    /// facing away from the goal: a half turn on the spot at the top turn rate, the distance at
    /// the top speed, the two proportional tails (the turn slowing from its saturation angle to
    /// the drive threshold; the drive slowing from its saturation distance to the arrival
    /// tolerance, each an exponential approach at its gain), plus one control period per phase
    /// change and half a second of margin for the link. FAST's t2 (eq. 5.4) for a bridged
    /// e-puck is this bound for a diagonal cell step (checked against the emulated firmware in
    /// the tests).
    pub fn move_time_bound(&self, distance_m: f64, control_period: Duration) -> Duration {
        let top_speed = self.top_speed_mps();
        let top_turn = 2.0 * top_speed / self.wheels.axle_m;
        let turn = std::f64::consts::PI / top_turn;
        let drive = distance_m.max(0.0) / top_speed;
        let tail = |saturated_at: f64, stop_at: f64, gain: f64| {
            if saturated_at > stop_at && gain > 0.0 {
                (saturated_at / stop_at).ln() / gain
            } else {
                0.0
            }
        };
        let turn_tail = tail(top_turn / self.bearing_gain, self.turn_in_place_rad, self.bearing_gain);
        let drive_tail = tail(top_speed / self.distance_gain, self.arrival_tolerance_m, self.distance_gain);
        Duration::from_secs_f64(turn + drive + turn_tail + drive_tail + 0.5) + control_period * 4
    }
}

/// What to do with the wheels now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// Set these wheel speeds, steps/s.
    Wheels {
        /// Left wheel.
        left: i32,
        /// Right wheel.
        right: i32,
    },
    /// At the goal: stop (the goal is cleared).
    Arrived,
    /// No goal: keep still.
    Idle,
    /// Stop: the goal failed (the goal is cleared).
    Failed(DriveError),
}

/// Why a goal failed.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum DriveError {
    /// The time limit passed before arrival.
    #[error("the robot did not reach its goal within {0:?}")]
    TimedOut(Duration),
    /// The newest pose is too old to steer by.
    #[error("the newest pose is {age:?} old (the limit is {limit:?})")]
    StalePose {
        /// Its age.
        age: Duration,
        /// The limit.
        limit: Duration,
    },
}

/// The arrival tolerance of a formation robot's moves: its goals are points of a circle that
/// its neighbours measure it on, so it stops closer than a grid robot (whose goal is a cell's
/// centre, [`ControllerConfig::arrival_tolerance_m`]).
pub const FORMATION_ARRIVAL_TOLERANCE_M: f64 = 0.001;

/// A pose and when it was taken, on the caller's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedPose {
    /// The pose.
    pub pose: Pose,
    /// When, as time since the caller's epoch.
    pub at: Duration,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Goal {
    point: [f64; 2],
    set_at: Duration,
    limit: Duration,
}

/// The go-to-goal controller (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct GoToGoal {
    config: ControllerConfig,
    goal: Option<Goal>,
}

impl GoToGoal {
    /// A controller with no goal.
    pub fn new(config: ControllerConfig) -> Self {
        Self { config, goal: None }
    }

    /// Drive to `point` (metres), failing if not there within `limit` of `now`.
    pub fn set_goal(&mut self, point: [f64; 2], now: Duration, limit: Duration) {
        self.goal = Some(Goal { point, set_at: now, limit });
    }

    /// Forget the goal.
    pub fn clear(&mut self) {
        self.goal = None;
    }

    /// Whether a goal is being driven to.
    pub fn has_goal(&self) -> bool {
        self.goal.is_some()
    }

    /// The wheel speeds for the newest pose at time `now`.
    pub fn step(&mut self, now: Duration, latest: StampedPose) -> Drive {
        let Some(goal) = self.goal else { return Drive::Idle };
        let stale_limit = Duration::from_millis(self.config.stale_pose_ms);
        let age = now.saturating_sub(latest.at);
        if age > stale_limit {
            self.goal = None;
            return Drive::Failed(DriveError::StalePose { age, limit: stale_limit });
        }
        let pose = latest.pose;
        let (dx, dy) = (goal.point[0] - pose.x, goal.point[1] - pose.y);
        let distance = dx.hypot(dy);
        if distance <= self.config.arrival_tolerance_m {
            self.goal = None;
            return Drive::Arrived;
        }
        if now.saturating_sub(goal.set_at) > goal.limit {
            self.goal = None;
            return Drive::Failed(DriveError::TimedOut(goal.limit));
        }
        let bearing = wrap_angle(dy.atan2(dx) - pose.heading);
        let wheels = self.config.wheels;
        let top = self.config.top_speed_mps();
        let forward = if bearing.abs() > self.config.turn_in_place_rad {
            0.0
        } else {
            (self.config.distance_gain * distance).min(top) * bearing.cos()
        };
        let turn = self.config.bearing_gain * bearing;
        let half_axle = wheels.axle_m / 2.0;
        let (mut left, mut right) = (forward - turn * half_axle, forward + turn * half_axle);
        let fastest = left.abs().max(right.abs());
        if fastest > top {
            left *= top / fastest;
            right *= top / fastest;
        }
        let to_steps = |metres_per_second: f64| {
            let steps = (metres_per_second / wheels.metres_per_step()).round() as i32;
            // A wheel command below one step per second would stall the robot short of the goal.
            if steps == 0 && metres_per_second != 0.0 {
                metres_per_second.signum() as i32
            } else {
                steps
            }
        };
        Drive::Wheels { left: to_steps(left), right: to_steps(right) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Drives a simulated e-puck (exact kinematics, commands held for `dt`) to `goal`.
    fn drive_to(start: Pose, goal: [f64; 2]) -> (Pose, Duration) {
        let config = ControllerConfig::default();
        let mut controller = GoToGoal::new(config);
        let dt = Duration::from_millis(20);
        let mut now = Duration::ZERO;
        let mut pose = start;
        controller.set_goal(goal, now, Duration::from_secs(30));
        loop {
            match controller.step(now, StampedPose { pose, at: now }) {
                Drive::Wheels { left, right } => {
                    assert!(left.abs() <= MAX_WHEEL_SPEED && right.abs() <= MAX_WHEEL_SPEED);
                    let per_step = config.wheels.metres_per_step() * dt.as_secs_f64();
                    pose = config.wheels.advance(pose, f64::from(left) * per_step, f64::from(right) * per_step);
                }
                Drive::Arrived => return (pose, now),
                other => panic!("{other:?} at {now:?}, pose {pose:?}"),
            }
            now += dt;
        }
    }

    #[test]
    fn it_reaches_goals_in_every_direction_including_behind_it() {
        for (i, heading) in [0.0, 90.0, 180.0, 270.0].into_iter().enumerate() {
            for goal in [[0.1, 0.0], [0.0, 0.1], [-0.1, 0.0], [0.0, -0.1], [0.3, 0.2]] {
                let start = Pose::new(0.0, 0.0, f64::to_radians(heading));
                let (end, took) = drive_to(start, goal);
                let miss = (end.x - goal[0]).hypot(end.y - goal[1]);
                assert!(miss <= 0.005, "case {i}, goal {goal:?}: missed by {miss}");
                assert!(took < Duration::from_secs(10), "case {i}, goal {goal:?}: took {took:?}");
            }
        }
    }

    #[test]
    fn the_move_time_bound_holds_for_a_diagonal_step_from_every_heading() {
        let config = ControllerConfig::default();
        let bound = config.move_time_bound(0.1 * std::f64::consts::SQRT_2, Duration::from_millis(20));
        for heading in (0..16).map(|k| f64::from(k) * std::f64::consts::TAU / 16.0) {
            let (_, took) = drive_to(Pose::new(0.0, 0.0, heading), [0.1, 0.1]);
            assert!(took <= bound, "heading {heading}: took {took:?}, bound {bound:?}");
            // Not a vacuous bound: within a few times the real worst case.
            assert!(bound < took * 4, "heading {heading}: took {took:?}, bound {bound:?}");
        }
    }

    #[test]
    fn a_stale_pose_or_a_passed_time_limit_stops_the_robot() {
        let mut controller = GoToGoal::new(ControllerConfig::default());
        let pose = Pose::new(0.0, 0.0, 0.0);
        controller.set_goal([1.0, 0.0], Duration::ZERO, Duration::from_secs(5));
        let old = StampedPose { pose, at: Duration::ZERO };
        assert!(matches!(controller.step(Duration::from_millis(100), old), Drive::Wheels { .. }));
        assert!(matches!(controller.step(Duration::from_millis(600), old), Drive::Failed(DriveError::StalePose { .. })));
        assert_eq!(controller.step(Duration::from_millis(700), old), Drive::Idle);
        controller.set_goal([1.0, 0.0], Duration::ZERO, Duration::from_secs(5));
        let fresh = StampedPose { pose, at: Duration::from_secs(6) };
        assert_eq!(controller.step(Duration::from_secs(6), fresh), Drive::Failed(DriveError::TimedOut(Duration::from_secs(5))));
    }
}
