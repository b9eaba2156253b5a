//! The continuous floor of the formation mission (thesis chapter 3): differential-drive bodies
//! modelled on the e-puck, moving on a bounded plane in metres and seconds, and the current
//! system configuration (CSC) the overhead camera reports.
//!
//! Why it exists: in the thesis's test bed (3.5.1, 3.6) five e-puck robots move on a floor, and
//! a localisation sub-system (an overhead camera, 3.6.1) reads the ID, position and orientation
//! of every robot, the CSC, which each robot pulls in its Look state (3.5.2). The formation
//! algorithms (STATE, DK) compute a destination point and the robot moves there (Move state).
//! This module is that floor and that camera: a body accepts a motion goal ([`Floor::set_goal`]),
//! drives there under the e-puck's wheel-speed and acceleration limits, and reports its arrival
//! ([`FloorEvent::Arrived`]); [`Floor::csc`] is what the camera would see. A host publishes the
//! CSC to the robot nodes after each change.
//!
//! What it is not: a localiser with noise or latency (the CSC here is exact ground truth), an
//! obstacle-avoidance or path-planning layer (robots that drive into each other are stopped by
//! contact, and a robot that cannot make progress is reported [`FloorEvent::Blocked`]; avoiding
//! that is the robot's business, as in 3.5.1), or a dynamics engine.
//!
//! The model:
//! - Kinematics: a body is a disc with two wheels on an axle of [`BodySpec::wheel_base_m`];
//!   wheel speeds are clamped to ±[`BodySpec::max_wheel_speed_mps`] and change by at most
//!   [`BodySpec::max_acceleration_mps2`] per second. A step integrates the unicycle model with
//!   the midpoint heading, which is exact for straight lines and second-order on arcs.
//! - Controller (per body, `wheel_targets`): turn towards the goal, and drive forward once the
//!   goal is less than 90° off the heading, with a speed that brakes at half the maximum
//!   acceleration so the robot stops on the goal, that never overshoots it within one step, and
//!   that keeps the robot on an arc through the goal so it never circles it.
//! - Contacts are resolved positionally, with no momentum: after integration, overlapping discs
//!   are pushed apart symmetrically along their centre line (what the bounds stop one of them
//!   from taking goes to the other) for up to [`CONTACT_PASSES`] passes, found by a sweep over
//!   x. If overlaps remain (a jam), the bodies still involved go back to their poses before the
//!   substep, which did not overlap, and their wheels stall; so after every step no two bodies
//!   overlap by more than [`CONTACT_EPSILON_M`] and every body lies inside the bounds. A driving
//!   robot can push an idle one, at half its speed, as an e-puck does; two robots pushing
//!   against each other stall.
//!
//! Everything is deterministic: no clock (time is the argument of [`Floor::step`]), no
//! randomness, bodies kept in a `Vec` sorted by id and visited in that order.

use coord::coverage::Rank;
use coord::formation::geometry::{normalize_angle, signed_angle_difference, Circle, Point, Vector};

/// A body is considered arrived when its centre is within this distance of its goal and it can
/// stop within the step (0.5 mm: well under the 7 cm body, and above the controller's final
/// error. A formation on a 1 m circle must place robots within 0.02 rad, 1 cm, of their arc
/// points; a coarser tolerance would eat half of that).
pub const ARRIVAL_TOLERANCE_M: f64 = 0.0005;

/// A robot with a goal that has not come [`BLOCKED_PROGRESS_M`] closer to it than its best for
/// this long is reported [`FloorEvent::Blocked`]. Two seconds is several times the longest turn
/// in place of an e-puck (half a turn takes under a second), so turning is never mistaken for
/// being stuck.
pub const BLOCKED_AFTER_S: f64 = 2.0;

/// The progress, towards its goal, that re-arms a robot's blocked timer (5 mm).
pub const BLOCKED_PROGRESS_M: f64 = 0.005;

/// After [`Floor::step`] no two bodies' centres are closer than a diameter minus this (1 µm).
pub const CONTACT_EPSILON_M: f64 = 1e-6;

/// The most push-apart passes of the contact resolution in a substep, before the fallback of
/// putting the bodies still in contact back where they were. Two bodies, or one pinned against
/// a wall, separate in one pass; a short chain in a few. The passes also stop early once a pass
/// fails to halve the deepest overlap: that is a jam, which more passes would not untangle.
pub const CONTACT_PASSES: usize = 8;

/// [`Floor::step`] splits its `dt` into substeps of at most this length (10 ms), so that the
/// controller and the contact resolution behave the same whatever step the host chooses.
pub const MAX_SUBSTEP_S: f64 = 0.01;

/// Overlaps below this are rounding and are left alone, so that bodies resting in contact do not
/// make every contact pass look busy.
const CONTACT_SLOP_M: f64 = 1e-9;

/// The fraction of the maximum acceleration the controller's braking profiles plan with. The
/// margin lets the per-step acceleration limit follow the profile without overshooting.
const BRAKING_FRACTION: f64 = 0.5;

/// The physical parameters shared by every body on the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodySpec {
    /// The body's diameter (the e-puck's is 7 cm).
    pub diameter_m: f64,
    /// The largest speed of either wheel (the e-puck's is about 0.13 m/s, 1000 steps/s).
    pub max_wheel_speed_mps: f64,
    /// The largest rate of change of either wheel's speed. The e-puck's stepper motors have no
    /// published figure; 0.5 m/s² reaches full speed in 0.26 s over 1.7 cm, which matches
    /// the robot's brisk but not instantaneous starts.
    pub max_acceleration_mps2: f64,
    /// The distance between the wheels' contact points (the e-puck's axle, 5.3 cm).
    pub wheel_base_m: f64,
}

impl Default for BodySpec {
    /// The e-puck.
    fn default() -> Self {
        BodySpec { diameter_m: 0.07, max_wheel_speed_mps: 0.13, max_acceleration_mps2: 0.5, wheel_base_m: 0.053 }
    }
}

impl BodySpec {
    /// Half the diameter.
    pub fn radius_m(&self) -> f64 {
        self.diameter_m / 2.0
    }

    fn validate(&self) -> Result<(), FloorError> {
        let fields = [
            (self.diameter_m, "the diameter must be finite and positive"),
            (self.max_wheel_speed_mps, "the wheel speed limit must be finite and positive"),
            (self.max_acceleration_mps2, "the acceleration limit must be finite and positive"),
            (self.wheel_base_m, "the wheel base must be finite and positive"),
        ];
        for (value, reason) in fields {
            // Written so that a NaN is refused too.
            if !(value.is_finite() && value > 0.0) {
                return Err(FloorError::InvalidSpec(reason));
            }
        }
        Ok(())
    }
}

/// The region the bodies must stay in, in metres. A body is inside when its whole disc is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bounds {
    /// An axis-aligned rectangle between two corners.
    Rectangle {
        /// The corner with the smallest coordinates.
        min: Point,
        /// The corner with the largest coordinates.
        max: Point,
    },
    /// A disc.
    Circle(Circle),
}

impl Bounds {
    /// Whether a disc of radius `radius` centred on `p` lies inside, up to `slack` metres.
    pub fn contains_disc(&self, p: &Point, radius: f64, slack: f64) -> bool {
        match self {
            Bounds::Rectangle { min, max } => {
                p.x >= min.x + radius - slack
                    && p.x <= max.x - radius + slack
                    && p.y >= min.y + radius - slack
                    && p.y <= max.y - radius + slack
            }
            Bounds::Circle(circle) => (p - circle.center).norm() <= circle.radius - radius + slack,
        }
    }

    /// The nearest centre to `p` at which a disc of radius `radius` lies inside.
    fn clamp_disc(&self, p: &Point, radius: f64) -> Point {
        match self {
            Bounds::Rectangle { min, max } => {
                Point::new(p.x.clamp(min.x + radius, max.x - radius), p.y.clamp(min.y + radius, max.y - radius))
            }
            Bounds::Circle(circle) => {
                let offset = p - circle.center;
                let length = offset.norm();
                let reach = circle.radius - radius;
                if length <= reach {
                    *p
                } else {
                    // `length > reach >= 0`, so the division is by a positive number.
                    circle.center + offset * (reach / length)
                }
            }
        }
    }

    fn validate(&self, spec: &BodySpec) -> Result<(), FloorError> {
        let finite = |p: &Point| p.x.is_finite() && p.y.is_finite();
        match self {
            Bounds::Rectangle { min, max } => {
                if !(finite(min) && finite(max)) {
                    return Err(FloorError::InvalidBounds("the rectangle's corners must be finite"));
                }
                if max.x - min.x < spec.diameter_m || max.y - min.y < spec.diameter_m {
                    return Err(FloorError::InvalidBounds("the rectangle must be at least a body's diameter wide and high"));
                }
            }
            Bounds::Circle(circle) => {
                if !(finite(&circle.center) && circle.radius.is_finite()) {
                    return Err(FloorError::InvalidBounds("the circle's centre and radius must be finite"));
                }
                if circle.radius < spec.radius_m() {
                    return Err(FloorError::InvalidBounds("the circle's radius must be at least a body's radius"));
                }
            }
        }
        Ok(())
    }
}

/// Why the floor refused a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FloorError {
    /// A parameter of the body spec is out of range.
    #[error("invalid body spec: {0}")]
    InvalidSpec(&'static str),
    /// The bounds are not finite or too small to hold a body.
    #[error("invalid bounds: {0}")]
    InvalidBounds(&'static str),
    /// Two starts name the same robot.
    #[error("robot {0} is given more than one start")]
    DuplicateRobot(Rank),
    /// A start position or heading is NaN or infinite.
    #[error("the start pose of robot {0} is not finite")]
    NonFiniteStart(Rank),
    /// A start does not leave the robot's whole disc inside the bounds.
    #[error("robot {id} starts at ({x}, {y}), where its body is not inside the bounds")]
    StartOutsideBounds {
        /// The robot.
        id: Rank,
        /// Its start's x coordinate.
        x: f64,
        /// Its start's y coordinate.
        y: f64,
    },
    /// Two robots start at the same point.
    #[error("robots {a} and {b} start at the same point: positions must be distinct")]
    CoincidentStarts {
        /// The robot of lower id.
        a: Rank,
        /// The robot of higher id.
        b: Rank,
    },
    /// Two robots' bodies overlap at the start.
    #[error("the bodies of robots {a} and {b} overlap at the start: their centres are {distance_m} m apart")]
    OverlappingStarts {
        /// The robot of lower id.
        a: Rank,
        /// The robot of higher id.
        b: Rank,
        /// The distance between their centres, less than a diameter.
        distance_m: f64,
    },
    /// No body with this id is on the floor (never placed, or removed).
    #[error("no robot {0} on the floor")]
    UnknownRobot(Rank),
    /// A goal is NaN or infinite.
    #[error("the goal of robot {0} is not finite")]
    NonFiniteGoal(Rank),
    /// A real robot reported a pose that is NaN or infinite.
    #[error("the reported pose of robot {0} is not finite")]
    NonFinitePose(Rank),
    /// A real robot reported a position where its body would not be inside the bounds.
    #[error("robot {id} reported itself at ({x}, {y}), where its body would not be inside the bounds")]
    PoseOutsideBounds {
        /// The robot.
        id: Rank,
        /// The reported x coordinate.
        x: f64,
        /// The reported y coordinate.
        y: f64,
    },
    /// A goal at which the robot's body would not be inside the bounds.
    #[error("robot {id} cannot reach ({x}, {y}): its body would not be inside the bounds there")]
    GoalOutsideBounds {
        /// The robot.
        id: Rank,
        /// The goal's x coordinate.
        x: f64,
        /// The goal's y coordinate.
        y: f64,
    },
}

/// One robot's entry in the current system configuration (thesis 3.5.1): what the overhead
/// camera reads from its marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// The robot's unique id.
    pub id: Rank,
    /// The centre of its body, in metres.
    pub position: Point,
    /// The direction it faces, in radians counter-clockwise from the x axis, in `[0, 2π)`.
    pub heading: f64,
}

/// Something that happened to a body during [`Floor::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FloorEvent {
    /// The body reached its goal, within [`ARRIVAL_TOLERANCE_M`], and stopped; the goal is
    /// cleared.
    Arrived {
        /// The robot.
        id: Rank,
        /// Where it stopped.
        at: Point,
    },
    /// The body has not come [`BLOCKED_PROGRESS_M`] closer to its goal for [`BLOCKED_AFTER_S`].
    /// It keeps trying; this is reported once until it makes progress again.
    Blocked {
        /// The robot.
        id: Rank,
    },
}

/// How a body is doing on its current goal, for [`FloorEvent::Blocked`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Progress {
    /// The nearest it has been to the goal at a re-arming of the timer.
    best_distance_m: f64,
    /// When it last got [`BLOCKED_PROGRESS_M`] closer.
    since_s: f64,
    /// Whether it has been reported blocked since then.
    reported: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Body {
    id: Rank,
    position: Point,
    heading: f64,
    left_mps: f64,
    right_mps: f64,
    goal: Option<(Point, Progress)>,
}

impl Body {
    fn pose(&self) -> Pose {
        Pose { id: self.id, position: self.position, heading: self.heading }
    }
}

/// The floor: its bounds, the bodies on it and the virtual time.
#[derive(Debug, Clone)]
pub struct Floor {
    spec: BodySpec,
    bounds: Bounds,
    /// Sorted by id, so that every pass visits bodies in the same order.
    bodies: Vec<Body>,
    time_s: f64,
}

impl Floor {
    /// A floor with one body at rest per start `(id, position, heading in radians)`, at time 0.
    ///
    /// # Errors
    /// An invalid spec or bounds, a duplicated id, a non-finite start, a start whose body is not
    /// inside the bounds, or two bodies that coincide or overlap (touching is allowed).
    pub fn new(spec: BodySpec, bounds: Bounds, starts: &[(Rank, Point, f64)]) -> Result<Floor, FloorError> {
        spec.validate()?;
        bounds.validate(&spec)?;
        let mut bodies = Vec::with_capacity(starts.len());
        for &(id, position, heading) in starts {
            if !(position.x.is_finite() && position.y.is_finite() && heading.is_finite()) {
                return Err(FloorError::NonFiniteStart(id));
            }
            if !bounds.contains_disc(&position, spec.radius_m(), 0.0) {
                return Err(FloorError::StartOutsideBounds { id, x: position.x, y: position.y });
            }
            bodies.push(Body { id, position, heading: normalize_angle(heading), left_mps: 0.0, right_mps: 0.0, goal: None });
        }
        bodies.sort_by_key(|b| b.id);
        if let Some(pair) = bodies.windows(2).find(|pair| pair[0].id == pair[1].id) {
            return Err(FloorError::DuplicateRobot(pair[0].id));
        }
        for (i, a) in bodies.iter().enumerate() {
            for b in &bodies[i + 1..] {
                let distance_m = (b.position - a.position).norm();
                if distance_m == 0.0 {
                    return Err(FloorError::CoincidentStarts { a: a.id, b: b.id });
                }
                // The same slack as after a step, so that bodies laid out touching (at a spacing
                // of one diameter, rounded) are accepted.
                if distance_m < spec.diameter_m - CONTACT_EPSILON_M {
                    return Err(FloorError::OverlappingStarts { a: a.id, b: b.id, distance_m });
                }
            }
        }
        Ok(Floor { spec, bounds, bodies, time_s: 0.0 })
    }

    /// The bodies' parameters.
    pub fn spec(&self) -> &BodySpec {
        &self.spec
    }

    /// The region the bodies stay in.
    pub fn bounds(&self) -> &Bounds {
        &self.bounds
    }

    /// The virtual time: the sum of the `dt`s stepped so far.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The number of bodies on the floor.
    pub fn len(&self) -> usize {
        self.bodies.len()
    }

    /// Whether no body is left on the floor.
    pub fn is_empty(&self) -> bool {
        self.bodies.is_empty()
    }

    /// The current system configuration (3.5.1): the pose of every body, sorted by id.
    pub fn csc(&self) -> Vec<Pose> {
        self.bodies.iter().map(Body::pose).collect()
    }

    /// One robot's pose.
    pub fn pose(&self, id: Rank) -> Option<Pose> {
        self.body(id).map(Body::pose)
    }

    /// The goal a robot is driving to, if any.
    pub fn goal(&self, id: Rank) -> Option<Point> {
        self.body(id).and_then(|b| b.goal.map(|(goal, _)| goal))
    }

    /// A robot's wheel speeds `(left, right)`, in metres per second.
    pub fn wheel_speeds_mps(&self, id: Rank) -> Option<(f64, f64)> {
        self.body(id).map(|b| (b.left_mps, b.right_mps))
    }

    /// Whether every body is stopped and none has a goal: stepping would change nothing, so a
    /// host may stop publishing the CSC until the next goal.
    pub fn is_at_rest(&self) -> bool {
        self.bodies.iter().all(|b| b.goal.is_none() && b.left_mps == 0.0 && b.right_mps == 0.0)
    }

    /// Sends a robot to `goal`, replacing any goal it had. It reports [`FloorEvent::Arrived`]
    /// once there.
    ///
    /// # Errors
    /// An unknown robot, a non-finite goal, or a goal where the robot's body would not be inside
    /// the bounds.
    pub fn set_goal(&mut self, id: Rank, goal: Point) -> Result<(), FloorError> {
        if !(goal.x.is_finite() && goal.y.is_finite()) {
            return Err(FloorError::NonFiniteGoal(id));
        }
        let radius = self.spec.radius_m();
        let inside = self.bounds.contains_disc(&goal, radius, 0.0);
        let now = self.time_s;
        let body = self.body_mut(id)?;
        if !inside {
            return Err(FloorError::GoalOutsideBounds { id, x: goal.x, y: goal.y });
        }
        let progress = Progress { best_distance_m: (goal - body.position).norm(), since_s: now, reported: false };
        body.goal = Some((goal, progress));
        Ok(())
    }

    /// Puts a robot's body at `position` facing `heading`, at rest and without a goal, with no
    /// physics on the way: a real robot reported where it stopped, and its body in the world
    /// follows it. Bodies it now overlaps are pushed apart by the next step's contacts.
    ///
    /// # Errors
    /// An unknown robot, a non-finite pose, or a position where the body would not be inside the
    /// bounds.
    pub fn place(&mut self, id: Rank, position: Point, heading: f64) -> Result<(), FloorError> {
        if !(position.x.is_finite() && position.y.is_finite() && heading.is_finite()) {
            return Err(FloorError::NonFinitePose(id));
        }
        let inside = self.bounds.contains_disc(&position, self.spec.radius_m(), 0.0);
        let body = self.body_mut(id)?;
        if !inside {
            return Err(FloorError::PoseOutsideBounds { id, x: position.x, y: position.y });
        }
        body.position = position;
        body.heading = heading;
        body.left_mps = 0.0;
        body.right_mps = 0.0;
        body.goal = None;
        Ok(())
    }

    /// Cancels a robot's goal; it brakes to a stop where it is.
    ///
    /// # Errors
    /// An unknown robot.
    pub fn clear_goal(&mut self, id: Rank) -> Result<(), FloorError> {
        self.body_mut(id)?.goal = None;
        Ok(())
    }

    /// Takes a robot's body off the floor (its process was killed): it leaves the CSC and no
    /// longer blocks anyone. Returns its last pose.
    ///
    /// # Errors
    /// An unknown robot.
    pub fn remove(&mut self, id: Rank) -> Result<Pose, FloorError> {
        let index = self.index(id)?;
        Ok(self.bodies.remove(index).pose())
    }

    /// Advances the virtual time by `dt_s` seconds, in substeps of at most [`MAX_SUBSTEP_S`]:
    /// control, integration, contacts. A `dt_s` that is not finite and positive does nothing.
    pub fn step(&mut self, dt_s: f64) -> Vec<FloorEvent> {
        let mut events = Vec::new();
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return events;
        }
        // At least one substep; `ceil` of a positive finite ratio is a positive whole number.
        let substeps = (dt_s / MAX_SUBSTEP_S).ceil().max(1.0) as usize;
        let h = dt_s / substeps as f64;
        for _ in 0..substeps {
            self.substep(h, &mut events);
        }
        events
    }

    fn substep(&mut self, h: f64, events: &mut Vec<FloorEvent>) {
        let spec = self.spec;
        let max_change = spec.max_acceleration_mps2 * h;
        let before: Vec<(Point, f64)> = self.bodies.iter().map(|b| (b.position, b.heading)).collect();

        for body in &mut self.bodies {
            let (left, right) = match body.goal {
                Some((goal, _)) => {
                    let arrived = (goal - body.position).norm() <= ARRIVAL_TOLERANCE_M
                        && body.left_mps.abs() <= max_change
                        && body.right_mps.abs() <= max_change;
                    if arrived {
                        body.goal = None;
                        events.push(FloorEvent::Arrived { id: body.id, at: body.position });
                        (0.0, 0.0)
                    } else {
                        wheel_targets(&spec, body.position, body.heading, goal, h)
                    }
                }
                None => (0.0, 0.0),
            };
            // The two wheels' changes are scaled by one factor, so the limit slows a manoeuvre
            // down without bending it.
            let (change_left, change_right) = (left - body.left_mps, right - body.right_mps);
            let largest = change_left.abs().max(change_right.abs());
            let scale = if largest > max_change { max_change / largest } else { 1.0 };
            let limit = spec.max_wheel_speed_mps;
            body.left_mps = (body.left_mps + change_left * scale).clamp(-limit, limit);
            body.right_mps = (body.right_mps + change_right * scale).clamp(-limit, limit);

            let speed = (body.left_mps + body.right_mps) / 2.0;
            let turn_rate = (body.right_mps - body.left_mps) / spec.wheel_base_m;
            let mid_heading = body.heading + turn_rate * h / 2.0;
            body.position += Vector::new(mid_heading.cos(), mid_heading.sin()) * (speed * h);
            body.heading = normalize_angle(body.heading + turn_rate * h);
        }

        self.resolve_contacts(&before);
        self.time_s += h;
        self.track_progress(events);
    }

    /// Pushes overlapping bodies apart and into the bounds; see the module doc.
    fn resolve_contacts(&mut self, before: &[(Point, f64)]) {
        let diameter = self.spec.diameter_m;
        let radius = self.spec.radius_m();
        let bounds = self.bounds;
        // Integration may have carried a body out of the bounds.
        for body in &mut self.bodies {
            body.position = bounds.clamp_disc(&body.position, radius);
        }
        let mut order: Vec<usize> = (0..self.bodies.len()).collect();
        order.sort_unstable_by(|&a, &b| by_x(&self.bodies, a, b));
        let mut previous_deepest = f64::INFINITY;
        for _ in 0..CONTACT_PASSES {
            // Sweep and prune on x: only bodies less than a diameter apart in x can touch. The
            // order is restored before each pass (cheaply: pushes barely change it); pushes
            // during a pass may still leave it stale, which only delays a pair to the next
            // pass, and the final check below sweeps an exact order.
            insertion_sort_by_x(&self.bodies, &mut order);
            let mut deepest = 0.0_f64;
            for (rank, &i) in order.iter().enumerate() {
                for &j in &order[rank + 1..] {
                    let (a, b) = (self.bodies[i].position, self.bodies[j].position);
                    if b.x - a.x >= diameter {
                        break;
                    }
                    let offset = b - a;
                    let distance = offset.norm();
                    let depth = diameter - distance;
                    if depth <= CONTACT_SLOP_M {
                        continue;
                    }
                    deepest = deepest.max(depth);
                    // Coincident centres have no centre line; any fixed direction will do, and
                    // a fixed one keeps the run deterministic.
                    let normal = if distance > 0.0 { offset / distance } else { Vector::x() };
                    // Each body takes half the push, but what the bounds stop one body from
                    // taking goes to the other: a body pinned against a wall by another is then
                    // separated in one pass instead of halving the overlap at every pass.
                    let mut b_new = bounds.clamp_disc(&(b + normal * (depth / 2.0)), radius);
                    let b_share = (b_new - b).dot(&normal);
                    let a_new = bounds.clamp_disc(&(a - normal * (depth - b_share)), radius);
                    let a_share = (a - a_new).dot(&normal);
                    if a_share + b_share < depth {
                        b_new = bounds.clamp_disc(&(b + normal * (depth - a_share)), radius);
                    }
                    self.bodies[i].position = a_new;
                    self.bodies[j].position = b_new;
                }
            }
            // Overlaps this shallow were corrected by moves too small to matter. And a pass that
            // did not halve the deepest overlap is a jam that more passes will not untangle:
            // the fallback below deals with it, for much less work.
            if deepest <= CONTACT_EPSILON_M / 4.0 || deepest > previous_deepest / 2.0 {
                break;
            }
            previous_deepest = deepest;
        }
        // The final check, exact whatever the passes did: bodies still overlapping (a jam the
        // passes could not untangle) go back to their poses before this substep, which did not
        // overlap, until no overlap is left. Each round puts back at least one more body or
        // ends, so this terminates.
        let mut restored = vec![false; self.bodies.len()];
        let mut overlapping = Vec::new();
        loop {
            insertion_sort_by_x(&self.bodies, &mut order);
            overlapping.clear();
            for (rank, &i) in order.iter().enumerate() {
                for &j in &order[rank + 1..] {
                    let (a, b) = (self.bodies[i].position, self.bodies[j].position);
                    if b.x - a.x >= diameter {
                        break;
                    }
                    if (b - a).norm() < diameter - CONTACT_EPSILON_M {
                        overlapping.extend([i, j]);
                    }
                }
            }
            let mut changed = false;
            for &k in &overlapping {
                if !restored[k] {
                    restored[k] = true;
                    changed = true;
                    let body = &mut self.bodies[k];
                    (body.position, body.heading) = before[k];
                    // It hit something: its wheels stall.
                    body.left_mps = 0.0;
                    body.right_mps = 0.0;
                }
            }
            if !changed {
                break;
            }
        }
    }

    fn track_progress(&mut self, events: &mut Vec<FloorEvent>) {
        let now = self.time_s;
        for body in &mut self.bodies {
            let Some((goal, progress)) = &mut body.goal else {
                continue;
            };
            let distance = (*goal - body.position).norm();
            if distance <= progress.best_distance_m - BLOCKED_PROGRESS_M {
                *progress = Progress { best_distance_m: distance, since_s: now, reported: false };
            } else if !progress.reported && now - progress.since_s >= BLOCKED_AFTER_S {
                progress.reported = true;
                events.push(FloorEvent::Blocked { id: body.id });
            }
        }
    }

    fn index(&self, id: Rank) -> Result<usize, FloorError> {
        self.bodies.binary_search_by_key(&id, |b| b.id).map_err(|_| FloorError::UnknownRobot(id))
    }

    fn body(&self, id: Rank) -> Option<&Body> {
        self.index(id).ok().map(|index| &self.bodies[index])
    }

    fn body_mut(&mut self, id: Rank) -> Result<&mut Body, FloorError> {
        let index = self.index(id)?;
        Ok(&mut self.bodies[index])
    }
}

/// The contact sweep's order: by x, ties by index (so it is a total order, and the same on every
/// run).
fn by_x(bodies: &[Body], a: usize, b: usize) -> std::cmp::Ordering {
    bodies[a].position.x.total_cmp(&bodies[b].position.x).then(a.cmp(&b))
}

/// Restores the sweep order after bodies moved a little: insertion sort, linear when the order
/// is nearly right, as it is between contact passes.
fn insertion_sort_by_x(bodies: &[Body], order: &mut [usize]) {
    for k in 1..order.len() {
        let mut m = k;
        while m > 0 && by_x(bodies, order[m - 1], order[m]).is_gt() {
            order.swap(m - 1, m);
            m -= 1;
        }
    }
}

/// The wheel speeds `(left, right)` the controller asks for, before the acceleration limit, for
/// a body at `position` facing `heading` that drives to `goal` in steps of `h` seconds.
///
/// - Turn rate: towards the goal's bearing, at most the rate of the wheels at full speed in
///   opposite directions, braking (at [`BRAKING_FRACTION`] of the wheels' acceleration) so as to
///   stop facing the goal, and never turning past it within one step.
/// - Forward speed: zero while the goal is more than 90° off the heading (turn in place first);
///   otherwise the wheel speed left over by the turn, braking so as to stop on the goal, never
///   passing it within one step, and no faster than the arc through the goal tangent to the
///   heading allows (radius `d / (2 sin e)` for a distance `d` and a heading error `e`), so the
///   robot turns at least as tightly as that arc and cannot circle the goal.
fn wheel_targets(spec: &BodySpec, position: Point, heading: f64, goal: Point, h: f64) -> (f64, f64) {
    let offset = goal - position;
    let distance = offset.norm();
    let error = signed_angle_difference(heading, offset.y.atan2(offset.x));
    let half_base = spec.wheel_base_m / 2.0;
    let max_turn_rate = spec.max_wheel_speed_mps / half_base;
    let turn_braking = BRAKING_FRACTION * spec.max_acceleration_mps2 / half_base;
    let turn_rate_magnitude = max_turn_rate.min((2.0 * turn_braking * error.abs()).sqrt()).min(error.abs() / h);
    let turn_rate = turn_rate_magnitude.copysign(error);
    let speed = if error.abs() > std::f64::consts::FRAC_PI_2 {
        0.0
    } else {
        let braking = BRAKING_FRACTION * spec.max_acceleration_mps2;
        let mut speed =
            (spec.max_wheel_speed_mps - turn_rate_magnitude * half_base).min((2.0 * braking * distance).sqrt()).min(distance / h);
        let sine = error.abs().sin();
        if sine > 0.0 {
            speed = speed.min(turn_rate_magnitude * distance / (2.0 * sine));
        }
        speed.max(0.0)
    };
    (speed - turn_rate * half_base, speed + turn_rate * half_base)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const DT: f64 = 0.01;

    fn square(side: f64) -> Bounds {
        Bounds::Rectangle { min: Point::new(0.0, 0.0), max: Point::new(side, side) }
    }

    fn overlaps(floor: &Floor) -> Vec<(Rank, Rank, f64)> {
        let csc = floor.csc();
        let mut found = Vec::new();
        for (i, a) in csc.iter().enumerate() {
            for b in &csc[i + 1..] {
                let distance = (b.position - a.position).norm();
                if distance < floor.spec().diameter_m - CONTACT_EPSILON_M {
                    found.push((a.id, b.id, distance));
                }
            }
        }
        found
    }

    fn overlaps_any(floor: &Floor) -> bool {
        !overlaps(floor).is_empty()
    }

    fn all_inside(floor: &Floor) -> bool {
        floor.csc().iter().all(|p| floor.bounds().contains_disc(&p.position, floor.spec().radius_m(), CONTACT_EPSILON_M))
    }

    #[test]
    fn a_robot_drives_half_a_metre_within_the_speed_limit() {
        let spec = BodySpec::default();
        // Facing away from the goal, so the run includes a half turn.
        let mut floor = Floor::new(spec, square(2.0), &[(Rank(0), Point::new(0.5, 1.0), std::f64::consts::PI)]).unwrap();
        let goal = Point::new(1.0, 1.0);
        floor.set_goal(Rank(0), goal).unwrap();
        let mut arrived = None;
        let mut previous = floor.pose(Rank(0)).unwrap().position;
        for _ in 0..2000 {
            let events = floor.step(DT);
            let position = floor.pose(Rank(0)).unwrap().position;
            assert!((position - previous).norm() <= spec.max_wheel_speed_mps * DT + 1e-12, "too fast at {}", floor.time_s());
            let (left, right) = floor.wheel_speeds_mps(Rank(0)).unwrap();
            assert!(left.abs() <= spec.max_wheel_speed_mps && right.abs() <= spec.max_wheel_speed_mps);
            previous = position;
            assert!(!events.iter().any(|e| matches!(e, FloorEvent::Blocked { .. })));
            if let Some(FloorEvent::Arrived { id, at }) = events.first() {
                assert_eq!(*id, Rank(0));
                arrived = Some((floor.time_s(), *at));
                break;
            }
        }
        let (time, at) = arrived.unwrap();
        assert!((at - goal).norm() <= ARRIVAL_TOLERANCE_M);
        // 0.5 / 0.13 = 3.85 s at full speed; a half turn, the acceleration and the braking add
        // about a second and a half.
        assert!(time > 0.5 / 0.13 && time < 6.0, "arrived after {time} s");
        assert_eq!(floor.goal(Rank(0)), None);
        // It stopped: further steps change nothing.
        floor.step(DT);
        assert_eq!(floor.pose(Rank(0)).unwrap().position, at);
        assert!(floor.is_at_rest());
    }

    #[test]
    fn a_robot_facing_its_goal_arrives_close_to_the_ideal_time() {
        let mut floor = Floor::new(BodySpec::default(), square(2.0), &[(Rank(3), Point::new(0.5, 1.0), 0.0)]).unwrap();
        floor.set_goal(Rank(3), Point::new(1.0, 1.0)).unwrap();
        let mut time = None;
        while time.is_none() && floor.time_s() < 10.0 {
            if !floor.step(DT).is_empty() {
                time = Some(floor.time_s());
            }
        }
        let time = time.unwrap();
        assert!(time > 0.5 / 0.13 && time < 0.5 / 0.13 + 1.0, "arrived after {time} s");
    }

    #[test]
    fn two_robots_driven_head_on_never_overlap_and_report_blocked() {
        let starts = [(Rank(0), Point::new(0.5, 1.0), 0.0), (Rank(1), Point::new(1.5, 1.0), std::f64::consts::PI)];
        let mut floor = Floor::new(BodySpec::default(), square(2.0), &starts).unwrap();
        floor.set_goal(Rank(0), Point::new(1.5, 1.0)).unwrap();
        floor.set_goal(Rank(1), Point::new(0.5, 1.0)).unwrap();
        let mut blocked = Vec::new();
        for _ in 0..1500 {
            for event in floor.step(DT) {
                if let FloorEvent::Blocked { id } = event {
                    blocked.push(id);
                }
            }
            assert_eq!(overlaps(&floor), vec![]);
            assert!(all_inside(&floor));
        }
        // Exactly opposed, neither can pass: both are reported once.
        assert_eq!(blocked, vec![Rank(0), Rank(1)]);
    }

    #[test]
    fn a_driving_robot_pushes_an_idle_one() {
        let starts = [(Rank(0), Point::new(0.5, 1.0), 0.0), (Rank(1), Point::new(0.8, 1.0), 0.0)];
        let mut floor = Floor::new(BodySpec::default(), square(2.0), &starts).unwrap();
        floor.set_goal(Rank(0), Point::new(1.0, 1.0)).unwrap();
        let mut arrived = false;
        for _ in 0..3000 {
            arrived |= floor.step(DT).iter().any(|e| matches!(e, FloorEvent::Arrived { .. }));
            assert_eq!(overlaps(&floor), vec![]);
        }
        assert!(arrived);
        let (pusher, pushed) = (floor.pose(Rank(0)).unwrap().position, floor.pose(Rank(1)).unwrap().position);
        assert!((pusher - Point::new(1.0, 1.0)).norm() <= ARRIVAL_TOLERANCE_M);
        assert!(pushed.x >= pusher.x + 0.07 - CONTACT_EPSILON_M, "{pusher:?} {pushed:?}");
    }

    #[test]
    fn a_robot_pinned_against_a_wall_stays_inside_and_apart() {
        let starts = [(Rank(0), Point::new(0.5, 1.0), 0.0), (Rank(1), Point::new(1.9, 1.0), 0.0)];
        let mut floor = Floor::new(BodySpec::default(), square(2.0), &starts).unwrap();
        // The goal is where robot 1 sits against the wall: robot 0 pushes it there and stalls.
        floor.set_goal(Rank(0), Point::new(1.95, 1.0)).unwrap();
        let mut blocked = false;
        for _ in 0..2500 {
            blocked |= floor.step(DT).contains(&FloorEvent::Blocked { id: Rank(0) });
            assert_eq!(overlaps(&floor), vec![]);
            assert!(all_inside(&floor));
        }
        assert!(blocked);
    }

    #[test]
    fn starts_are_checked() {
        let spec = BodySpec::default();
        let p = Point::new(0.5, 0.5);
        let start = |id, x, y| (Rank(id), Point::new(x, y), 0.0);
        assert_eq!(
            Floor::new(spec, square(1.0), &[start(4, 0.5, 0.5), start(2, 0.5, 0.5)]).unwrap_err(),
            FloorError::CoincidentStarts { a: Rank(2), b: Rank(4) }
        );
        assert!(matches!(
            Floor::new(spec, square(1.0), &[start(0, 0.5, 0.5), start(1, 0.55, 0.5)]),
            Err(FloorError::OverlappingStarts { a: Rank(0), b: Rank(1), .. })
        ));
        // Touching is not overlapping.
        assert!(Floor::new(spec, square(1.0), &[start(0, 0.5, 0.5), start(1, 0.57, 0.5)]).is_ok());
        assert_eq!(
            Floor::new(spec, square(1.0), &[start(7, 0.02, 0.5)]).unwrap_err(),
            FloorError::StartOutsideBounds { id: Rank(7), x: 0.02, y: 0.5 }
        );
        assert_eq!(
            Floor::new(spec, square(1.0), &[start(1, 0.2, 0.2), start(1, 0.8, 0.8)]).unwrap_err(),
            FloorError::DuplicateRobot(Rank(1))
        );
        assert_eq!(Floor::new(spec, square(1.0), &[(Rank(5), p, f64::NAN)]).unwrap_err(), FloorError::NonFiniteStart(Rank(5)));
        let disc = Bounds::Circle(Circle::new(Point::new(0.0, 0.0), 0.5));
        assert!(Floor::new(spec, disc, &[start(0, 0.46, 0.0)]).is_ok());
        assert!(matches!(Floor::new(spec, disc, &[start(0, 0.47, 0.0)]), Err(FloorError::StartOutsideBounds { .. })));
        assert!(matches!(Floor::new(spec, square(0.05), &[]), Err(FloorError::InvalidBounds(_))));
        let slow = BodySpec { max_wheel_speed_mps: 0.0, ..spec };
        assert!(matches!(Floor::new(slow, square(1.0), &[]), Err(FloorError::InvalidSpec(_))));
    }

    #[test]
    fn goals_are_checked() {
        let mut floor = Floor::new(BodySpec::default(), square(1.0), &[(Rank(0), Point::new(0.5, 0.5), 0.0)]).unwrap();
        assert_eq!(floor.set_goal(Rank(1), Point::new(0.5, 0.6)), Err(FloorError::UnknownRobot(Rank(1))));
        assert_eq!(floor.set_goal(Rank(0), Point::new(f64::INFINITY, 0.6)), Err(FloorError::NonFiniteGoal(Rank(0))));
        assert_eq!(floor.set_goal(Rank(0), Point::new(0.99, 0.5)), Err(FloorError::GoalOutsideBounds { id: Rank(0), x: 0.99, y: 0.5 }));
        assert_eq!(floor.clear_goal(Rank(9)), Err(FloorError::UnknownRobot(Rank(9))));
    }

    #[test]
    fn a_cleared_goal_stops_the_robot_short() {
        let mut floor = Floor::new(BodySpec::default(), square(2.0), &[(Rank(0), Point::new(0.5, 1.0), 0.0)]).unwrap();
        floor.set_goal(Rank(0), Point::new(1.5, 1.0)).unwrap();
        for _ in 0..100 {
            floor.step(DT);
        }
        floor.clear_goal(Rank(0)).unwrap();
        for _ in 0..100 {
            assert!(floor.step(DT).is_empty());
        }
        assert!(floor.is_at_rest());
        assert!(floor.pose(Rank(0)).unwrap().position.x < 1.0);
    }

    #[test]
    fn a_removed_robot_leaves_the_csc_and_frees_its_place() {
        let starts = [(Rank(0), Point::new(0.5, 1.0), 0.0), (Rank(1), Point::new(1.0, 1.0), 0.0), (Rank(2), Point::new(1.5, 1.0), 0.0)];
        let mut floor = Floor::new(BodySpec::default(), square(2.0), &starts).unwrap();
        let removed = floor.remove(Rank(1)).unwrap();
        assert_eq!(removed, Pose { id: Rank(1), position: Point::new(1.0, 1.0), heading: 0.0 });
        assert_eq!(floor.csc().iter().map(|p| p.id).collect::<Vec<_>>(), vec![Rank(0), Rank(2)]);
        assert_eq!(floor.remove(Rank(1)), Err(FloorError::UnknownRobot(Rank(1))));
        assert_eq!(floor.set_goal(Rank(1), Point::new(1.0, 1.0)), Err(FloorError::UnknownRobot(Rank(1))));
        // Robot 0 can now drive through where robot 1 stood.
        floor.set_goal(Rank(0), Point::new(1.0, 1.0)).unwrap();
        let arrived = (0..1000).flat_map(|_| floor.step(DT)).any(|e| matches!(e, FloorEvent::Arrived { id: Rank(0), .. }));
        assert!(arrived);
    }

    #[test]
    fn a_coarse_step_is_split_into_substeps() {
        let start = [(Rank(0), Point::new(0.5, 1.0), 0.0)];
        let mut fine = Floor::new(BodySpec::default(), square(2.0), &start).unwrap();
        let mut coarse = fine.clone();
        fine.set_goal(Rank(0), Point::new(1.0, 1.2)).unwrap();
        coarse.set_goal(Rank(0), Point::new(1.0, 1.2)).unwrap();
        for _ in 0..10 {
            fine.step(0.01);
        }
        coarse.step(0.1);
        let (a, b) = (fine.pose(Rank(0)).unwrap(), coarse.pose(Rank(0)).unwrap());
        assert!((a.position - b.position).norm() < 1e-12 && (a.heading - b.heading).abs() < 1e-12);
        assert!(coarse.step(f64::NAN).is_empty() && coarse.step(-1.0).is_empty());
    }

    fn scenario(n: u16) -> Floor {
        let starts: Vec<_> =
            (0..n).map(|i| (Rank(i), Point::new(0.1 + 0.15 * f64::from(i % 10), 0.1 + 0.15 * f64::from(i / 10)), f64::from(i))).collect();
        let mut floor = Floor::new(BodySpec::default(), square(1.6), &starts).unwrap();
        for i in 0..n {
            // Everyone drives to another's start, crossing paths all over the floor.
            let target = (u32::from(i) * 37 + 11) % u32::from(n);
            floor.set_goal(Rank(i), starts[target as usize].1).unwrap();
        }
        floor
    }

    #[test]
    fn identical_runs_give_identical_cscs() {
        let (mut a, mut b) = (scenario(30), scenario(30));
        for _ in 0..2000 {
            assert_eq!(a.step(DT), b.step(DT));
            assert_eq!(a.csc(), b.csc());
        }
    }

    /// The worst case: a hundred robots crossing a crowded floor without avoiding each other
    /// jam for most of the run; the contact model must keep them apart, and stay cheap.
    #[test]
    fn a_hundred_robots_in_a_jam_for_a_hundred_seconds_keep_apart() {
        let mut floor = scenario(100);
        let mut arrivals = 0;
        for _ in 0..10_000 {
            arrivals += floor.step(DT).iter().filter(|e| matches!(e, FloorEvent::Arrived { .. })).count();
        }
        assert!((floor.time_s() - 100.0).abs() < 1e-6);
        assert_eq!(overlaps(&floor), vec![]);
        assert!(all_inside(&floor));
        assert!(arrivals > 0);
    }

    /// The formation mission's usual motion: a hundred robots spread from a grid to a circle
    /// (thesis 3.5.5 step 3), everyone arriving.
    #[test]
    fn a_hundred_robots_spread_to_a_circle() {
        let centre = Point::new(2.0, 2.0);
        let starts: Vec<_> = (0..100u16)
            .map(|i| (Rank(i), centre + Vector::new(0.15 * (f64::from(i % 10) - 4.5), 0.15 * (f64::from(i / 10) - 4.5)), 0.0))
            .collect();
        let mut floor = Floor::new(BodySpec::default(), square(4.0), &starts).unwrap();
        // Uniformly spaced on the circle, in the robots' angular order around the centre, so
        // that paths barely cross.
        let points: Vec<Point> = starts.iter().map(|s| s.1).collect();
        let circle = Circle::new(centre, 1.5);
        let offset = std::f64::consts::PI / 100.0;
        for (slot, index) in coord::formation::geometry::clockwise_order(&centre, &points).into_iter().enumerate() {
            floor.set_goal(starts[index].0, circle.point_at_angle(-std::f64::consts::TAU * slot as f64 / 100.0 - offset)).unwrap();
        }
        let mut arrived = 0;
        for _ in 0..10_000 {
            arrived += floor.step(DT).iter().filter(|e| matches!(e, FloorEvent::Arrived { .. })).count();
            assert!(!overlaps_any(&floor));
        }
        assert_eq!(arrived, 100);
        assert!(floor.is_at_rest());
    }

    fn bounds_strategy() -> impl Strategy<Value = Bounds> {
        prop_oneof![Just(square(1.0)), Just(Bounds::Circle(Circle::new(Point::new(0.5, 0.5), 0.72)))]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Random goals, some crowded into a small square: after every step no two bodies
        /// overlap and all are inside.
        #[test]
        fn bodies_never_overlap_and_stay_inside(
            bounds in bounds_strategy(),
            n in 2u16..10,
            crowded in any::<bool>(),
            goals in proptest::collection::vec((0.0f64..1.0, 0.0f64..1.0), 20),
            headings in proptest::collection::vec(-4.0f64..4.0, 10),
        ) {
            // Starts on a 3 x 3 (plus one) grid inside both bounds.
            let starts: Vec<_> = (0..n)
                .map(|i| (Rank(i), Point::new(0.2 + 0.2 * f64::from(i % 4), 0.2 + 0.2 * f64::from(i / 4)), headings[usize::from(i)]))
                .collect();
            let mut floor = Floor::new(BodySpec::default(), bounds, &starts).unwrap();
            let goal_of = |k: usize| {
                let (x, y) = goals[k % goals.len()];
                if crowded { Point::new(0.4 + 0.2 * x, 0.4 + 0.2 * y) } else { Point::new(0.1 + 0.8 * x, 0.1 + 0.8 * y) }
            };
            for round in 0..2 {
                for i in 0..n {
                    let goal = goal_of(usize::from(i) + round * 10);
                    // A goal outside a disc's bounds is refused, which is not the point here.
                    let _ = floor.set_goal(Rank(i), goal);
                }
                for _ in 0..400 {
                    floor.step(DT);
                    prop_assert_eq!(overlaps(&floor), vec![]);
                    prop_assert!(all_inside(&floor));
                }
            }
        }
    }
}
