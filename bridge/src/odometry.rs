//! The e-puck's wheels and what its step counters say about where it is: the pose feed of a
//! bridged robot when no camera runs (the thesis's robots were localised by the overhead camera
//! of 3.6.1; odometry is the fallback a lab without one has).
//!
//! Each wheel is driven by a stepper motor, 1000 steps per wheel turn, and the firmware counts
//! the steps in a signed 16-bit integer, which wraps after 32,768 steps (about 4.2 m of travel).
//! [`Counter`] unwraps it, on the assumption that fewer than 32,768 steps pass between two reads
//! (33 s at the top speed; the bridge reads several times a second). [`Odometry`] integrates the
//! two wheels' travel along the arc they describe (differential drive).

use crate::{wrap_angle, Pose};

/// The wheels of a differential-drive robot.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Wheels {
    /// Wheel diameter, metres (e-puck: 41 mm).
    pub diameter_m: f64,
    /// Distance between the wheels' contact points, metres (e-puck: 53 mm).
    pub axle_m: f64,
    /// Motor steps per wheel turn (e-puck: 1000).
    pub steps_per_turn: f64,
}

impl Wheels {
    /// The e-puck (version 1).
    pub const EPUCK: Wheels = Wheels { diameter_m: 0.041, axle_m: 0.053, steps_per_turn: 1000.0 };

    /// Metres of travel per motor step.
    pub fn metres_per_step(&self) -> f64 {
        std::f64::consts::PI * self.diameter_m / self.steps_per_turn
    }

    /// The pose reached from `pose` when the left and right wheels travel `left_m` and `right_m`
    /// (the exact arc, a straight line when both are equal).
    pub fn advance(&self, pose: Pose, left_m: f64, right_m: f64) -> Pose {
        let distance = (left_m + right_m) / 2.0;
        let turn = (right_m - left_m) / self.axle_m;
        let (dx, dy) = if turn.abs() < 1e-12 {
            (distance * pose.heading.cos(), distance * pose.heading.sin())
        } else {
            let radius = distance / turn;
            let end = pose.heading + turn;
            (radius * (end.sin() - pose.heading.sin()), -radius * (end.cos() - pose.heading.cos()))
        };
        Pose { x: pose.x + dx, y: pose.y + dy, heading: wrap_angle(pose.heading + turn) }
    }
}

/// One wheel's step counter, unwrapped from the firmware's 16 bits.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counter {
    last: Option<i16>,
    total: i64,
}

impl Counter {
    /// Takes a raw reading and returns the steps counted since the first one.
    pub fn update(&mut self, raw: i16) -> i64 {
        if let Some(last) = self.last {
            // The shortest signed difference modulo 2^16: right as long as fewer than 2^15
            // steps pass between reads (the module docs).
            self.total += i64::from(raw.wrapping_sub(last));
        }
        self.last = Some(raw);
        self.total
    }

    /// Steps counted so far.
    pub fn total(&self) -> i64 {
        self.total
    }
}

/// Dead reckoning from the two step counters.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    wheels: Wheels,
    left: Counter,
    right: Counter,
    pose: Pose,
}

impl Odometry {
    /// Starts at `pose`; the first reading sets the counters' zero.
    pub fn new(wheels: Wheels, pose: Pose) -> Self {
        Self { wheels, left: Counter::default(), right: Counter::default(), pose }
    }

    /// Takes a raw counter reading (`Q`) and returns the new pose.
    pub fn update(&mut self, left_raw: i16, right_raw: i16) -> Pose {
        let (left_before, right_before) = (self.left.total(), self.right.total());
        let left = self.left.update(left_raw) - left_before;
        let right = self.right.update(right_raw) - right_before;
        let per_step = self.wheels.metres_per_step();
        self.pose = self.wheels.advance(self.pose, left as f64 * per_step, right as f64 * per_step);
        self.pose
    }

    /// The current estimate.
    pub fn pose(&self) -> Pose {
        self.pose
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_counter_unwraps_across_the_16_bit_boundary_both_ways() {
        let mut counter = Counter::default();
        assert_eq!(counter.update(32_000), 0);
        assert_eq!(counter.update(-32_000), 1_536);
        assert_eq!(counter.update(32_000), 0);
        assert_eq!(counter.update(-100), -32_100);
    }

    #[test]
    fn six_metres_of_wrapped_counts_come_out_as_six_metres() {
        let wheels = Wheels::EPUCK;
        let mut odometry = Odometry::new(wheels, Pose::new(0.0, 0.0, 0.0));
        odometry.update(0, 0);
        let steps_for_six_metres = (6.0 / wheels.metres_per_step()).round() as i64;
        let mut counted = 0i64;
        while counted < steps_for_six_metres {
            counted = (counted + 20_000).min(steps_for_six_metres);
            let raw = counted as i16;
            odometry.update(raw, raw);
        }
        let pose = odometry.pose();
        assert!((pose.x - 6.0).abs() < 1e-3, "{pose:?}");
        assert!(pose.y.abs() < 1e-9 && pose.heading.abs() < 1e-9, "{pose:?}");
    }

    #[test]
    fn opposite_wheels_turn_in_place_and_a_quarter_turn_is_a_quarter_turn() {
        let wheels = Wheels::EPUCK;
        // A quarter turn in place: each wheel travels a quarter of the circle of diameter axle.
        let quarter = std::f64::consts::FRAC_PI_2 * wheels.axle_m / 2.0;
        let pose = wheels.advance(Pose::new(1.0, 1.0, 0.0), -quarter, quarter);
        assert!((pose.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((pose.x - 1.0).abs() < 1e-12 && (pose.y - 1.0).abs() < 1e-12);
        // A half circle of radius r to the left ends 2r to the left, facing back.
        let radius = 0.1;
        let (left, right) = (std::f64::consts::PI * (radius - wheels.axle_m / 2.0), std::f64::consts::PI * (radius + wheels.axle_m / 2.0));
        let pose = wheels.advance(Pose::new(0.0, 0.0, 0.0), left, right);
        assert!(pose.x.abs() < 1e-12 && (pose.y - 2.0 * radius).abs() < 1e-12, "{pose:?}");
        assert!((pose.heading.abs() - std::f64::consts::PI).abs() < 1e-12);
    }
}
