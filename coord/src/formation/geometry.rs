//! Plane geometry shared by every uniform-circle-formation algorithm (thesis chapter 3).
//!
//! What is here:
//! - [`Point`]/[`Vector`] (nalgebra) and the angle helpers the formation rules are written in:
//!   the angle of a robot around the circle's centre, normalisation into `[0, 2π)`, signed
//!   differences in `(-π, π]`, comparison within [`ANGLE_TOLERANCE_RAD`], and the clockwise order
//!   of robots around the centre that gives each robot its `next`/`prev` neighbours (3.5.5,
//!   Algorithm 3.1).
//! - The smallest enclosing circle, SEC (3.3, 3.4.1, 3.5.5 step 2): every robot computes it from
//!   the positions it senses, and because the SEC is determined by the positions alone, all robots
//!   agree on it without talking. [`smallest_enclosing_circle`] is Welzl's randomised algorithm;
//!   the thesis cites Skyum's algorithm (1991), and Welzl's is used here as the accepted
//!   substitute: it yields the same, unique circle, in expected linear time, and is simpler to
//!   make robust to duplicates and collinear points. A robot keeps the shuffle's permutation
//!   for its team size between looks ([`SecShuffle`]); the circle is the same to the bit.
//! - The move to the circumference (3.5.5 step 3): the thesis intersects the line through the
//!   centre and the robot with the circle (its equations 3.1-3.6) and keeps the nearer of the two
//!   points; [`nearest_point_on_circle`] is the same point, written as a radial projection.
//! - Local frames (3.4 (h), 3.5.1): each robot senses the configuration (the CSC) in its own
//!   coordinates, which differ from every other robot's by a rotation, a translation and a
//!   uniform scale, but never by a reflection. [`Frame`] converts between them; the SEC and the
//!   clockwise order commute with it, which is what makes the algorithms frame-independent.
//! - Voronoi cells for DK's `phi_circle` (3.4.1): an interior robot heads for the part of the
//!   circumference that lies in its own Voronoi cell ([`voronoi_cell`], [`cell_arc_target`]),
//!   or, when its cell does not reach the circumference, for the point of its cell nearest to it
//!   ([`cell_point_nearest_circumference`]). Only generators that can cut a cell are clipped
//!   with, in index order.
//!
//! What is not here: any decision of an algorithm (who may move, STATE's stability rules, DK's
//! schedule), and the convergence tolerance of a run, which is a parameter of the caller.
//!
//! Floating point: the algorithms decide on computed positions, so every membership test takes a
//! slack proportional to the size of the numbers involved (the larger of the radius and the
//! coordinates' magnitude), because rounding errors scale with the coordinates, not with the
//! radius alone.

use std::f64::consts::{FRAC_PI_4, PI, TAU};

use nalgebra::{Point2, Rotation2, Vector2};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

/// A position in the plane, in some robot's frame or in the global one.
pub type Point = Point2<f64>;

/// A displacement in the plane.
pub type Vector = Vector2<f64>;

/// The tolerance, in radians, under which two angles count as equal in an algorithm's decisions
/// (for example two robots on the same ray from the centre). It is far below any angle the
/// formations aim at (`2π/N` for `N ≤ 100` is above 0.06) and far above the rounding of `atan2`.
pub const ANGLE_TOLERANCE_RAD: f64 = 1e-6;

/// The relative slack of the membership test inside [`smallest_enclosing_circle`]: a point counts
/// as enclosed when it is outside by no more than this fraction of the configuration's scale.
/// Without it, a point lying on the circle could be judged outside by one rounding error and
/// force a needless (and possibly degenerate) recomputation.
pub const SEC_RELATIVE_EPSILON: f64 = 1e-12;

/// How far, as a fraction of the configuration's scale, a point must be from the centre of a
/// circle for its direction from the centre to mean anything (see [`nearest_point_on_circle`]).
pub const CENTRE_RELATIVE_EPSILON: f64 = 1e-12;

/// The relative tolerance of the Voronoi computations: clipping, the point-in-cell test, edge
/// intersections with the circle and ties between equally near targets.
pub const CELL_RELATIVE_EPSILON: f64 = 1e-9;

/// The Voronoi cells are clipped to an axis-aligned square centred on the bounding circle whose
/// half side is this factor times the circle's radius (or times the farthest generator's
/// distance from the centre, if that is larger). A factor above 1 keeps the square's edges
/// strictly outside the disc, so clipping never creates or removes a crossing of the cell with
/// the circumference: the part of a cell that `phi_circle` looks at is exact.
pub const VORONOI_BOUND_FACTOR: f64 = 2.0;

/// Why a geometric computation was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// A smallest enclosing circle was asked of no points.
    #[error("no points given")]
    NoPoints,
    /// A point has a NaN or infinite coordinate, so no circle or cell of the set means anything.
    #[error("point {index} has a non-finite coordinate")]
    NonFinitePoint {
        /// The position of the point in the input slice.
        index: usize,
    },
    /// The index of a Voronoi generator is not an index of the point slice.
    #[error("index {index} is out of range for {len} points")]
    IndexOutOfRange {
        /// The index asked for.
        index: usize,
        /// The number of points.
        len: usize,
    },
    /// A circle has a non-finite centre, or a radius that is negative or not finite.
    #[error("invalid circle: non-finite centre or radius {radius} not finite and non-negative")]
    InvalidCircle {
        /// The circle's radius.
        radius: f64,
    },
    /// A frame's scale is zero, negative or not finite (a negative scale would be a reflection,
    /// which the system model excludes: all robots share the same handedness).
    #[error("frame scale must be finite and positive, got {scale}")]
    InvalidFrameScale {
        /// The scale given.
        scale: f64,
    },
    /// A frame's origin or rotation is not finite.
    #[error("frame origin and rotation must be finite")]
    NonFiniteFrame,
}

// ---------------------------------------------------------------------------------------------
// Distances and angles
// ---------------------------------------------------------------------------------------------

/// The Euclidean distance between two points.
pub fn distance(a: &Point, b: &Point) -> f64 {
    nalgebra::distance(a, b)
}

/// `angle` brought into `[0, 2π)`. A NaN stays NaN.
pub fn normalize_angle(angle: f64) -> f64 {
    let reduced = angle.rem_euclid(TAU);
    // `rem_euclid` of a tiny negative angle rounds up to exactly 2π, outside the range; and a
    // negative zero would sort before a positive one under `total_cmp`.
    if reduced >= TAU || reduced == 0.0 {
        0.0
    } else {
        reduced
    }
}

/// The signed angle that turns `from` into `to`, in `(-π, π]`: positive counter-clockwise.
pub fn signed_angle_difference(from: f64, to: f64) -> f64 {
    let difference = normalize_angle(to - from);
    if difference > PI {
        difference - TAU
    } else {
        difference
    }
}

/// Whether two angles are equal up to `tolerance` radians, across the `0`/`2π` seam.
pub fn angles_equal(a: f64, b: f64, tolerance: f64) -> bool {
    signed_angle_difference(a, b).abs() <= tolerance
}

/// The polar angle of `p` around `center`, in `[0, 2π)`, measured counter-clockwise from the
/// frame's positive x axis. A point at the centre itself has angle 0 (atan2's convention).
pub fn angle_around(center: &Point, p: &Point) -> f64 {
    let offset = p - center;
    normalize_angle(offset.y.atan2(offset.x))
}

/// The angle swept going clockwise around `center` from the direction of `from` to the
/// direction of `to`, in `[0, 2π)`.
pub fn clockwise_angle(center: &Point, from: &Point, to: &Point) -> f64 {
    normalize_angle(angle_around(center, from) - angle_around(center, to))
}

/// The angle swept going counter-clockwise around `center` from `from` to `to`, in `[0, 2π)`.
pub fn counter_clockwise_angle(center: &Point, from: &Point, to: &Point) -> f64 {
    normalize_angle(angle_around(center, to) - angle_around(center, from))
}

/// The indices of `points` in clockwise order around `center`, starting from the frame's
/// positive x axis.
///
/// "Clockwise" is the direction of decreasing polar angle in a right-handed frame (x right,
/// y up); since every robot's frame has the same handedness (3.5.1), every robot finds the same
/// cyclic order, whatever its rotation (only the starting robot differs).
///
/// Points whose angles are within [`ANGLE_TOLERANCE_RAD`] of the first point of their run count
/// as one direction and are ordered by distance from the centre, then by index, so coincident
/// robots get a stable order. A run is not merged across the starting ray: a point just before
/// it comes last and one just after it comes first, which is still the same cyclic order.
pub fn clockwise_order(center: &Point, points: &[Point]) -> Vec<usize> {
    let mut keyed: Vec<(f64, f64, usize)> =
        points.iter().enumerate().map(|(index, p)| (normalize_angle(-angle_around(center, p)), distance(center, p), index)).collect();
    // Exact keys here: a comparator with a tolerance would not be a total order, and the
    // standard sort may panic on one that is not. The index makes every key distinct, so an
    // unstable sort gives the one order a stable sort would, faster.
    keyed.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)));
    let mut order = Vec::with_capacity(keyed.len());
    let mut start = 0;
    while start < keyed.len() {
        let run_angle = keyed[start].0;
        let end = keyed[start..].iter().position(|k| k.0 - run_angle > ANGLE_TOLERANCE_RAD).map_or(keyed.len(), |offset| start + offset);
        let run = &mut keyed[start..end];
        run.sort_unstable_by(|a, b| a.1.total_cmp(&b.1).then(a.2.cmp(&b.2)));
        order.extend(run.iter().map(|k| k.2));
        start = end;
    }
    order
}

/// The robots around `points[me]` in [`clockwise_order`]: the indices at offsets `-reach` to
/// `reach` from `me` (cyclically, so with fewer than `2 reach + 1` points some repeat), the same
/// indices `clockwise_order(center, points)` has there, found without ordering the whole team.
///
/// Why (formation at scale): `phi_main` and `phi_uniform` look at two neighbours on
/// each side at most, and sorting `N` angles (`N` `atan2`s and a sort) was a quarter of a
/// 1000-robot activation. The order is the thesis's cyclic order of 3.5.5; how it is found here
/// (a window of directions around `me`, widened until it decides) is this crate's own.
///
/// The answer is exact, not approximate: inside a window of directions around `me`, every point
/// is keyed exactly as [`clockwise_order`] keys it, and the runs of near-equal directions are
/// rebuilt only from a point where a run certainly starts (after a gap wider than
/// [`ANGLE_TOLERANCE_RAD`], or at the start of the order) and only while the window holds the
/// whole run. A window that cannot decide is doubled; a team of at most
/// [`WINDOWED_ORDER_MIN_POINTS`] points, a non-finite point, or a window of more than `π/4` on
/// either side falls back to the full order.
pub fn clockwise_neighbours(center: &Point, points: &[Point], me: usize, reach: usize) -> Vec<usize> {
    let n = points.len();
    if me >= n {
        return Vec::new();
    }
    // A robot at the centre has no direction to centre a window on.
    let has_direction = distance(center, &points[me]) > 0.0;
    if n > WINDOWED_ORDER_MIN_POINTS && has_direction && is_finite(center) && points.iter().all(is_finite) {
        // About `reach + 3` robots on each side if they were spread evenly, so that a window
        // usually decides at the first try.
        let mut half_width = 2.0 * (reach as f64 + 3.0) * TAU / n as f64;
        while half_width <= FRAC_PI_4 {
            if let Some(found) = clockwise_window(center, points, me, reach, half_width) {
                return found;
            }
            half_width *= 2.0;
        }
    }
    let order = clockwise_order(center, points);
    let Some(k) = order.iter().position(|&i| i == me) else {
        return Vec::new();
    };
    let reach = reach as isize;
    (-reach..=reach).map(|offset| order[(k as isize + offset).rem_euclid(n as isize) as usize]).collect()
}

/// Teams up to this size are ordered in full by [`clockwise_neighbours`]: a window saves nothing
/// there, and the thesis's teams (at most 12 robots) keep the plain path.
pub const WINDOWED_ORDER_MIN_POINTS: usize = 64;

/// [`clockwise_neighbours`] from the points whose directions lie within `half_width` of `me`'s,
/// or `None` if that window does not decide.
fn clockwise_window(center: &Point, points: &[Point], me: usize, reach: usize, half_width: f64) -> Option<Vec<usize>> {
    // The key [`clockwise_order`] sorts by, computed the same way to the bit.
    let key = |i: usize| (normalize_angle(-angle_around(center, &points[i])), distance(center, &points[i]), i);
    let mine = key(me);
    let u = points[me] - center;
    let u_length = u.norm();
    // Written so that a NaN length gives `None` too.
    if u_length.is_nan() || u_length <= 0.0 {
        return None;
    }
    // A cheap, generous first cut (twice the window, by the cosine of the angle between the
    // directions), then the exact one on the keys. A point at the centre passes the cut (its
    // dot product is zero and the cosine of at most π/2 is not negative) and is placed by its
    // key, as the full order places it.
    let cut = (2.0 * half_width).cos();
    let low = mine.0 - half_width;
    let high = mine.0 + half_width;
    let wraps = low < 0.0 || high >= TAU;
    // `after_wrap`: keys at the start of the order (small angles) when the window crosses angle 0.
    let mut before_wrap: Vec<(f64, f64, usize)> = Vec::new();
    let mut after_wrap: Vec<(f64, f64, usize)> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        let v = p - center;
        if u.dot(&v) < cut * u_length * v.norm() {
            continue;
        }
        let k = key(i);
        let difference = (k.0 - mine.0).abs();
        if difference.min(TAU - difference) > half_width {
            continue;
        }
        if wraps && k.0 <= PI {
            after_wrap.push(k);
        } else {
            before_wrap.push(k);
        }
    }
    if before_wrap.len() + after_wrap.len() >= points.len() {
        return None;
    }
    let by_angle = |a: &(f64, f64, usize), b: &(f64, f64, usize)| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2));
    before_wrap.sort_unstable_by(by_angle);
    after_wrap.sort_unstable_by(by_angle);
    // Where each part's known runs end: the window's far edge (less a margin) unless the part
    // ends the whole order (the part before the wrap, when the window crosses angle 0).
    let margin = 2.0 * ANGLE_TOLERANCE_RAD;
    let mut sequence: Vec<usize> = Vec::new();
    if wraps {
        // The part before the wrap ends the order; its runs are known from a certain start on.
        if let Some(start) = certain_run_start(&before_wrap) {
            sequence = ordered_runs(&mut before_wrap[start..], f64::INFINITY)?;
        }
        if !after_wrap.is_empty() {
            // The first key after the wrap starts the order, so a run starts there; the part
            // before the wrap, if decided, was decided to its end, so the two join.
            let edge = if high >= TAU { high - TAU } else { high };
            sequence.extend(ordered_runs(&mut after_wrap, edge - margin)?);
        }
    } else {
        let start = certain_run_start(&before_wrap)?;
        sequence = ordered_runs(&mut before_wrap[start..], high - margin)?;
    }
    let k = sequence.iter().position(|&i| i == me)?;
    (k >= reach && k + reach < sequence.len()).then(|| sequence[k - reach..=k + reach].to_vec())
}

/// The first position of `keyed` (sorted by angle) where a run of [`clockwise_order`] certainly
/// starts: after a gap wider than [`ANGLE_TOLERANCE_RAD`]. (The gap exceeds the tolerance measured
/// from any earlier start, as rounding of a subtraction is monotone.)
fn certain_run_start(keyed: &[(f64, f64, usize)]) -> Option<usize> {
    (1..keyed.len()).find(|&j| keyed[j].0 - keyed[j - 1].0 > ANGLE_TOLERANCE_RAD)
}

/// The indices of `keyed` (sorted by angle, starting with a run) in [`clockwise_order`]'s order,
/// run by run, as far as the runs are known: a run that starts at or beyond `edge` (past which
/// keys may be missing) and every run after it are left out. `None` if no run is known.
fn ordered_runs(keyed: &mut [(f64, f64, usize)], edge: f64) -> Option<Vec<usize>> {
    let mut order = Vec::with_capacity(keyed.len());
    let mut start = 0;
    while start < keyed.len() {
        let run_angle = keyed[start].0;
        let limit = run_angle + ANGLE_TOLERANCE_RAD;
        if limit.is_nan() || limit >= edge {
            break;
        }
        let end = keyed[start..].iter().position(|k| k.0 - run_angle > ANGLE_TOLERANCE_RAD).map_or(keyed.len(), |offset| start + offset);
        let run = &mut keyed[start..end];
        run.sort_unstable_by(|a, b| a.1.total_cmp(&b.1).then(a.2.cmp(&b.2)));
        order.extend(run.iter().map(|k| k.2));
        start = end;
    }
    (!order.is_empty()).then_some(order)
}

fn is_finite(p: &Point) -> bool {
    p.x.is_finite() && p.y.is_finite()
}

fn first_non_finite(points: &[Point]) -> Result<(), GeometryError> {
    match points.iter().position(|p| !is_finite(p)) {
        Some(index) => Err(GeometryError::NonFinitePoint { index }),
        None => Ok(()),
    }
}

// ---------------------------------------------------------------------------------------------
// Circles and the smallest enclosing circle
// ---------------------------------------------------------------------------------------------

/// A circle in the plane: the SEC, or any circle a formation is asked to reach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// The centre.
    pub center: Point,
    /// The radius, non-negative.
    pub radius: f64,
}

impl Circle {
    /// The circle of centre `center` and radius `radius`.
    pub fn new(center: Point, radius: f64) -> Self {
        Circle { center, radius }
    }

    /// The circle having the segment `[a, b]` as a diameter.
    pub fn diametral(a: &Point, b: &Point) -> Self {
        let center = nalgebra::center(a, b);
        // The larger of the two computed distances, so that both ends are inside despite the
        // rounding of the midpoint.
        let radius = distance(&center, a).max(distance(&center, b));
        Circle { center, radius }
    }

    /// The circle through `a`, `b` and `c`, or `None` when they are collinear (or so nearly
    /// that the circle would be meaningless): the area of the triangle is below
    /// [`SEC_RELATIVE_EPSILON`] times the square of its longest side.
    pub fn circumscribed(a: &Point, b: &Point, c: &Point) -> Option<Self> {
        // Working relative to `a` keeps the products small and the cancellation mild.
        let ab = b - a;
        let ac = c - a;
        let cross = ab.perp(&ac);
        let longest = ab.norm_squared().max(ac.norm_squared()).max((c - b).norm_squared());
        // Written so that a NaN counts as degenerate.
        let general_position = cross.abs() > SEC_RELATIVE_EPSILON * longest;
        if !general_position {
            return None;
        }
        let denominator = 2.0 * cross;
        let ab2 = ab.norm_squared();
        let ac2 = ac.norm_squared();
        let offset = Vector::new(ac.y * ab2 - ab.y * ac2, ab.x * ac2 - ac.x * ab2) / denominator;
        let center = a + offset;
        let radius = distance(&center, a).max(distance(&center, b)).max(distance(&center, c));
        Some(Circle { center, radius })
    }

    /// Whether `p` lies in the closed disc, with a slack of `eps` times the scale of the numbers
    /// involved (the largest of the radius and the absolute coordinates of the centre and of
    /// `p`). A zero-radius circle thus still contains a recomputed copy of its centre.
    pub fn contains(&self, p: &Point, eps: f64) -> bool {
        distance(&self.center, p) <= self.radius + self.slack(p, eps)
    }

    /// Whether `p` lies on the circumference, within the same slack as [`Circle::contains`].
    /// This is the "robot on the SEC" test of the SEC-invariance restrictions (3.5.5).
    pub fn on_circumference(&self, p: &Point, eps: f64) -> bool {
        (distance(&self.center, p) - self.radius).abs() <= self.slack(p, eps)
    }

    /// The point of the circumference at polar angle `angle` (radians, counter-clockwise from
    /// the frame's positive x axis).
    pub fn point_at_angle(&self, angle: f64) -> Point {
        self.center + Vector::new(angle.cos(), angle.sin()) * self.radius
    }

    fn scale_with(&self, p: &Point) -> f64 {
        self.radius.max(self.center.coords.amax()).max(p.coords.amax())
    }

    fn slack(&self, p: &Point, eps: f64) -> f64 {
        eps * self.scale_with(p)
    }

    fn is_valid(&self) -> bool {
        is_finite(&self.center) && self.radius.is_finite() && self.radius >= 0.0
    }
}

/// The circle through `a` and `b` and `c` if they are in general position; otherwise (the three
/// are collinear) the diametral circle of the farthest pair, which then encloses all three.
fn circle_through_three(a: &Point, b: &Point, c: &Point) -> Circle {
    if let Some(circle) = Circle::circumscribed(a, b, c) {
        return circle;
    }
    let ab = distance(a, b);
    let ac = distance(a, c);
    let bc = distance(b, c);
    if ab >= ac && ab >= bc {
        Circle::diametral(a, b)
    } else if ac >= bc {
        Circle::diametral(a, c)
    } else {
        Circle::diametral(b, c)
    }
}

/// The smallest enclosing circle of `points` (3.5.5 step 2), by Welzl's randomised algorithm.
///
/// The thesis cites Skyum's algorithm; Welzl's is the accepted substitute: the SEC is unique, so
/// both return the same circle, and Welzl's runs in expected linear time. It is written here in
/// its iterative form (three nested loops, as in de Berg et al.'s `MiniDisc`), so no input size
/// can exhaust the stack: points are shuffled with `rng`, then each point found outside the
/// current circle is put on the boundary of the next one.
///
/// Robust to duplicates (a copy of an enclosed point is enclosed), to collinear points (three
/// collinear points never give a circumcircle: the diametral circle of the farthest pair is used
/// instead) and to rounding (membership has the slack [`SEC_RELATIVE_EPSILON`]).
///
/// Deterministic for a given `rng` state. Different shuffles give the same circle up to
/// rounding, so robots that compute it independently agree to about `1e-15` of its scale.
///
/// # Errors
/// [`GeometryError::NoPoints`] for an empty slice, [`GeometryError::NonFinitePoint`] if a
/// coordinate is NaN or infinite.
pub fn smallest_enclosing_circle<R: Rng + ?Sized>(points: &[Point], rng: &mut R) -> Result<Circle, GeometryError> {
    first_non_finite(points)?;
    let mut shuffled = points.to_vec();
    shuffled.shuffle(rng);
    smallest_enclosing_circle_of_shuffled(&shuffled)
}

/// Welzl's loops of [`smallest_enclosing_circle`] over points already shuffled.
///
/// The membership test is [`Circle::contains`] with [`SEC_RELATIVE_EPSILON`], with the parts of
/// its slack that do not change from one test to the next computed once: each point's largest
/// absolute coordinate, and the circle's `max(radius, |centre|)`. The maximum of the same
/// numbers is the same number in any grouping, so every test decides exactly as
/// `circle.contains(p, eps)` does.
fn smallest_enclosing_circle_of_shuffled(shuffled: &[Point]) -> Result<Circle, GeometryError> {
    let Some(first) = shuffled.first() else {
        return Err(GeometryError::NoPoints);
    };
    let magnitudes: Vec<f64> = shuffled.iter().map(|p| p.coords.amax()).collect();
    let mut disc = SlackedCircle::new(Circle::new(*first, 0.0));
    for (i, pi) in shuffled.iter().enumerate().skip(1) {
        if disc.contains(pi, magnitudes[i]) {
            continue;
        }
        // The SEC of the first i + 1 points has `pi` on its boundary.
        disc = SlackedCircle::new(Circle::new(*pi, 0.0));
        for (j, pj) in shuffled[..i].iter().enumerate() {
            if disc.contains(pj, magnitudes[j]) {
                continue;
            }
            // ... and then `pj` too.
            disc = SlackedCircle::new(Circle::diametral(pi, pj));
            for (pk, magnitude) in shuffled[..j].iter().zip(&magnitudes) {
                if !disc.contains(pk, *magnitude) {
                    disc = SlackedCircle::new(circle_through_three(pi, pj, pk));
                }
            }
        }
    }
    Ok(disc.circle)
}

/// A circle with the point-independent part of [`Circle::contains`]'s scale.
struct SlackedCircle {
    circle: Circle,
    /// `max(radius, |centre|)`, the scale before the point's own coordinates.
    scale: f64,
}

impl SlackedCircle {
    fn new(circle: Circle) -> Self {
        SlackedCircle { circle, scale: circle.radius.max(circle.center.coords.amax()) }
    }

    /// `circle.contains(p, SEC_RELATIVE_EPSILON)`, given `p`'s largest absolute coordinate.
    fn contains(&self, p: &Point, magnitude: f64) -> bool {
        distance(&self.circle.center, p) <= self.circle.radius + SEC_RELATIVE_EPSILON * self.scale.max(magnitude)
    }
}

/// [`smallest_enclosing_circle`] with a generator of fixed seed, as a robot computes it at every
/// look, with the one part of the work that does not depend on the positions kept between looks:
/// the shuffle. Welzl's shuffle of `N` points draws the same swaps from a generator of the same
/// seed whatever the points are (rand's Fisher–Yates depends on the length alone), so the
/// permutation is computed once per team size and applied to each new view: the points reach
/// Welzl's loops in exactly the order [`smallest_enclosing_circle`] puts them in, and the circle
/// is the same to the last bit.
///
/// What is not kept: the circle of a view that differs from the last one only in points inside
/// it. The SEC of such a view is the same circle in exact arithmetic (it is determined by its
/// support points), but the computed one need not be the same to the last bit: the loops end with
/// the circle through the support points in the roles they meet them in, and which intermediate
/// circles (hence which roles, and whether a fourth point within the slack of the circumference
/// takes a support point's place) the loops go through depends on the interior points too. A
/// different last bit of the SEC can flip a later decision ("on the SEC" within the tolerance),
/// so such a reuse could change a run's rows.
#[derive(Debug, Clone)]
pub struct SecShuffle {
    seed: u64,
    /// `order[k]` is the index of the point Welzl's loops take `k`-th, for `order.len()` points.
    order: Vec<u32>,
}

impl SecShuffle {
    /// The SEC of every view as [`smallest_enclosing_circle`] computes it with
    /// `ChaCha8Rng::seed_from_u64(seed)`.
    pub fn new(seed: u64) -> Self {
        SecShuffle { seed, order: Vec::new() }
    }

    /// The smallest enclosing circle of `points`, equal to the last bit to
    /// `smallest_enclosing_circle(points, &mut ChaCha8Rng::seed_from_u64(seed))`.
    ///
    /// # Errors
    /// As [`smallest_enclosing_circle`].
    pub fn smallest_enclosing_circle(&mut self, points: &[Point]) -> Result<Circle, GeometryError> {
        first_non_finite(points)?;
        if points.len() >= u32::MAX as usize {
            // rand shuffles slices this long with other draws; no team is this large.
            return smallest_enclosing_circle(points, &mut rand_chacha::ChaCha8Rng::seed_from_u64(self.seed));
        }
        if self.order.len() != points.len() {
            let mut order: Vec<u32> = (0..points.len()).map(|k| k as u32).collect();
            order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(self.seed));
            self.order = order;
        }
        let shuffled: Vec<Point> = self.order.iter().map(|&k| points[k as usize]).collect();
        smallest_enclosing_circle_of_shuffled(&shuffled)
    }
}

/// The indices of the points lying on the circumference of `circle`, within `eps` (see
/// [`Circle::on_circumference`]). The SEC-invariance restrictions of 3.5.5 are stated on this
/// set: its robots stay on the circle, and may move along it only while it holds at least three
/// distinct positions.
pub fn circumference_members(points: &[Point], circle: &Circle, eps: f64) -> Vec<usize> {
    points.iter().enumerate().filter(|(_, p)| circle.on_circumference(p, eps)).map(|(index, _)| index).collect()
}

/// The point of the circumference nearest to `p` (3.5.5 step 3): `C + r (p − C) / |p − C|`.
///
/// For `p` at the centre (closer than [`CENTRE_RELATIVE_EPSILON`] times the configuration's
/// scale) every point of the circumference is equally near, and the direction of `p − C` is
/// rounding noise: this returns `None` and the caller decides (DK picks within its Voronoi cell,
/// see [`cell_arc_target`]; a caller with no better rule can take `circle.point_at_angle(0.0)`,
/// the positive x axis of its own frame). A zero-radius circle's only point is its centre, which
/// is returned for every `p`.
pub fn nearest_point_on_circle(circle: &Circle, p: &Point) -> Option<Point> {
    if circle.radius == 0.0 {
        return Some(circle.center);
    }
    let offset = p - circle.center;
    let length = offset.norm();
    // Written so that a NaN distance gives `None` too.
    let has_direction = length > CENTRE_RELATIVE_EPSILON * circle.scale_with(p);
    if !has_direction {
        return None;
    }
    Some(circle.center + offset * (circle.radius / length))
}

// ---------------------------------------------------------------------------------------------
// Local frames
// ---------------------------------------------------------------------------------------------

/// A robot's local coordinate system, described in global coordinates (3.5.1): its origin, the
/// direction of its positive x axis, and the global length of its unit. There is no reflection:
/// all robots share the handedness, so clockwise means the same to all of them.
///
/// `to_global(l) = origin + scale · R(rotation_rad) · l`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    origin: Point,
    rotation_rad: f64,
    scale: f64,
}

impl Frame {
    /// The frame with local origin at global `origin`, local x axis at global angle
    /// `rotation_rad` (normalised into `[0, 2π)`), and local unit `scale` global units long.
    ///
    /// # Errors
    /// [`GeometryError::InvalidFrameScale`] unless `scale` is finite and positive;
    /// [`GeometryError::NonFiniteFrame`] for a non-finite origin or rotation.
    pub fn new(origin: Point, rotation_rad: f64, scale: f64) -> Result<Self, GeometryError> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(GeometryError::InvalidFrameScale { scale });
        }
        if !(is_finite(&origin) && rotation_rad.is_finite()) {
            return Err(GeometryError::NonFiniteFrame);
        }
        Ok(Frame { origin, rotation_rad: normalize_angle(rotation_rad), scale })
    }

    /// The global frame itself.
    pub fn identity() -> Self {
        Frame { origin: Point::origin(), rotation_rad: 0.0, scale: 1.0 }
    }

    /// The global position of the local origin.
    pub fn origin(&self) -> Point {
        self.origin
    }

    /// The global angle of the local positive x axis, in `[0, 2π)`.
    pub fn rotation_rad(&self) -> f64 {
        self.rotation_rad
    }

    /// The global length of one local unit.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// A local position in global coordinates.
    pub fn to_global(&self, local: &Point) -> Point {
        self.origin + self.vector_to_global(&local.coords)
    }

    /// A global position in local coordinates.
    pub fn to_local(&self, global: &Point) -> Point {
        Point::from(self.vector_to_local(&(global - self.origin)))
    }

    /// A local displacement in global coordinates (rotated and scaled, not translated).
    pub fn vector_to_global(&self, local: &Vector) -> Vector {
        Rotation2::new(self.rotation_rad) * local * self.scale
    }

    /// A global displacement in local coordinates.
    pub fn vector_to_local(&self, global: &Vector) -> Vector {
        Rotation2::new(-self.rotation_rad) * global / self.scale
    }

    /// A local polar angle as a global one, in `[0, 2π)`.
    pub fn angle_to_global(&self, local: f64) -> f64 {
        normalize_angle(local + self.rotation_rad)
    }

    /// A global polar angle as a local one, in `[0, 2π)`.
    pub fn angle_to_local(&self, global: f64) -> f64 {
        normalize_angle(global - self.rotation_rad)
    }

    /// A local circle in global coordinates: the centre maps, the radius scales.
    pub fn circle_to_global(&self, local: &Circle) -> Circle {
        Circle::new(self.to_global(&local.center), local.radius * self.scale)
    }

    /// A global circle in local coordinates.
    pub fn circle_to_local(&self, global: &Circle) -> Circle {
        Circle::new(self.to_local(&global.center), global.radius / self.scale)
    }

    /// The frame `inner`, whose parameters are given in this frame's coordinates, described
    /// globally: `self.compose(inner).to_global(x) == self.to_global(inner.to_global(x))`.
    ///
    /// # Errors
    /// [`GeometryError::InvalidFrameScale`] if the product of the scales over- or underflows.
    pub fn compose(&self, inner: &Frame) -> Result<Frame, GeometryError> {
        Frame::new(self.to_global(&inner.origin), self.rotation_rad + inner.rotation_rad, self.scale * inner.scale)
    }

    /// The frame whose `to_global` is this frame's `to_local`: the global frame described in
    /// this frame's coordinates.
    ///
    /// # Errors
    /// [`GeometryError::InvalidFrameScale`] if `1 / scale` overflows.
    pub fn inverse(&self) -> Result<Frame, GeometryError> {
        Frame::new(self.to_local(&Point::origin()), -self.rotation_rad, 1.0 / self.scale)
    }
}

// ---------------------------------------------------------------------------------------------
// Voronoi cells and DK's targets
// ---------------------------------------------------------------------------------------------

/// The Voronoi cell of `points[i]`: the convex polygon of the points at least as near to
/// `points[i]` as to any other generator (3.4.1), clipped to the square of half side
/// [`VORONOI_BOUND_FACTOR`] × max(`bound.radius`, farthest generator's distance from
/// `bound.center`) centred on `bound.center`. With `bound` the SEC, the square strictly contains
/// the disc, so the cell's intersection with the disc and its circumference is exact.
///
/// Vertices are returned counter-clockwise (positive orientation), without repeated vertices.
/// Generators that coincide with `points[i]` are ignored (they share its cell); DK assumes
/// distinct positions. If the bound and all points collapse to one point, the cell is that point.
///
/// The cell is computed directly, by clipping the square with the half-plane of the
/// perpendicular bisector of every other generator (Sutherland–Hodgman), in index order. This is
/// preferred to a Delaunay triangulation (such as the `spade` crate's) because the inputs
/// formations produce are exactly a triangulation's degenerate cases: one or two robots,
/// collinear robots (no triangles at all), and robots cocircular on the SEC (every Voronoi vertex
/// at the centre), each of which would need a separate path.
///
/// Only generators that can cut the cell are clipped with (see [`CellClipper`]): a generator
/// farther than twice the cell's reach costs one distance, one nearer whose bisector leaves the
/// cell whole one side test per vertex. They are found by looking at every generator, not
/// through a spatial index: a robot computes one cell per look, so the index would be built for
/// one search, and a uniform grid measured about twice as slow in teams of 100 to 1000
/// (docs/results/benchmarks.md, "Formation at scale").
///
/// # Errors
/// [`GeometryError::IndexOutOfRange`] if `i` is not an index of `points`,
/// [`GeometryError::NonFinitePoint`] for a non-finite coordinate,
/// [`GeometryError::InvalidCircle`] for an invalid `bound`.
pub fn voronoi_cell(points: &[Point], i: usize, bound: &Circle) -> Result<Vec<Point>, GeometryError> {
    let site = *points.get(i).ok_or(GeometryError::IndexOutOfRange { index: i, len: points.len() })?;
    first_non_finite(points)?;
    if !bound.is_valid() {
        return Err(GeometryError::InvalidCircle { radius: bound.radius });
    }
    let reach = points.iter().map(|p| (p - bound.center).amax()).fold(bound.radius, f64::max);
    let half_side = VORONOI_BOUND_FACTOR * reach;
    let center = bound.center;
    let has_extent = half_side > 0.0;
    if !has_extent {
        return Ok(vec![center]);
    }
    let mut clipper = CellClipper::new(site, center, half_side);
    for (j, other) in points.iter().enumerate() {
        if j != i && !clipper.clip(other) {
            break;
        }
    }
    Ok(clipper.cell)
}

/// A Voronoi cell under construction: the bounding square, clipped by bisectors one at a time.
///
/// Why a generator may be skipped, to the bit: the cell is convex and every vertex lies within
/// `reach` of the site. The half-plane of generator `q`, at distance `d` from the site, is
/// `(x − m)·n ≤ 0` with `m` the mid-point and `n` the unit vector towards `q`; for a vertex `v`,
/// `(v − m)·n = (v − site)·n − d/2 ≤ reach − d/2`. So a generator farther than twice the reach
/// (with room for rounding: `d/2 > reach + 2·tolerance`) leaves every vertex on its side by more
/// than the clipping tolerance; [`clip_by_half_plane`] would keep every vertex and add none, and
/// [`remove_repeated_vertices`] would remove none (consecutive vertices of a clipped cell are
/// already farther apart than the tolerance, and the square's corners are far apart): the very
/// same polygon. The same holds of any generator whose half-plane holds every vertex, which
/// [`CellClipper::clip`] checks vertex by vertex for the generators within range before it builds
/// a clipped polygon. Skipping such a generator, however it is recognised, leaves the sequence of
/// polygons the clipping goes through unchanged, so the cell does not depend on which far
/// generators were looked at, only on the order of those that cut it, which stays the index order.
#[derive(Debug)]
struct CellClipper {
    site: Point,
    tolerance: f64,
    cell: Vec<Point>,
    /// The largest distance from the site to a vertex of `cell`.
    reach: f64,
}

impl CellClipper {
    fn new(site: Point, center: Point, half_side: f64) -> Self {
        let cell = vec![
            center + Vector::new(-half_side, -half_side),
            center + Vector::new(half_side, -half_side),
            center + Vector::new(half_side, half_side),
            center + Vector::new(-half_side, half_side),
        ];
        let tolerance = CELL_RELATIVE_EPSILON * half_side.max(center.coords.amax());
        let reach = Self::reach_of(&cell, &site);
        CellClipper { site, tolerance, cell, reach }
    }

    fn reach_of(cell: &[Point], site: &Point) -> f64 {
        cell.iter().map(|v| distance(v, site)).fold(0.0, f64::max)
    }

    /// Clips the cell by the bisector of `other` if it can cut it; `false` once the cell has
    /// collapsed to fewer than two vertices, when no further generator can change it.
    fn clip(&mut self, other: &Point) -> bool {
        let normal = other - self.site;
        let length = normal.norm();
        let distinct = length > self.tolerance;
        if !distinct || length / 2.0 > self.reach + 2.0 * self.tolerance {
            return true;
        }
        let on_line = nalgebra::center(&self.site, other);
        let unit_normal = normal / length;
        // Every vertex on the kept side (by the very test `clip_by_half_plane` applies): the
        // clipping would return the same polygon, so it is not built.
        if self.cell.iter().all(|v| (v - on_line).dot(&unit_normal) <= self.tolerance) {
            return true;
        }
        self.cell = clip_by_half_plane(&self.cell, &on_line, &unit_normal, self.tolerance);
        if self.cell.len() < 2 {
            return false;
        }
        self.reach = Self::reach_of(&self.cell, &self.site);
        true
    }
}

/// The part of the convex polygon `polygon` where `(x − on_line) · unit_normal ≤ 0`, the side of
/// the line away from the normal; vertices within `tolerance` of the line count as inside.
fn clip_by_half_plane(polygon: &[Point], on_line: &Point, unit_normal: &Vector, tolerance: f64) -> Vec<Point> {
    let side = |p: &Point| (p - on_line).dot(unit_normal);
    let mut clipped = Vec::with_capacity(polygon.len() + 1);
    for (k, current) in polygon.iter().enumerate() {
        let next = &polygon[(k + 1) % polygon.len()];
        let (current_side, next_side) = (side(current), side(next));
        let current_inside = current_side <= tolerance;
        if current_inside {
            clipped.push(*current);
        }
        if current_inside != (next_side <= tolerance) {
            // The edge crosses the line; the sides differ in sign, so the division is safe, and
            // the clamp absorbs a vertex that was inside only by the tolerance.
            let t = (current_side / (current_side - next_side)).clamp(0.0, 1.0);
            clipped.push(current + (next - current) * t);
        }
    }
    remove_repeated_vertices(clipped, tolerance)
}

fn remove_repeated_vertices(polygon: Vec<Point>, tolerance: f64) -> Vec<Point> {
    let mut kept: Vec<Point> = Vec::with_capacity(polygon.len());
    for p in polygon {
        if kept.last().is_none_or(|last| distance(last, &p) > tolerance) {
            kept.push(p);
        }
    }
    while kept.len() > 1 && kept.first().zip(kept.last()).is_some_and(|(first, last)| distance(first, last) <= tolerance) {
        kept.pop();
    }
    kept
}

/// Whether `q` lies in the convex polygon `cell` (counter-clockwise, as [`voronoi_cell`] returns
/// it), within `tolerance` of its boundary. A one- or two-vertex cell is a point or a segment.
fn cell_contains(cell: &[Point], q: &Point, tolerance: f64) -> bool {
    match cell {
        [] => false,
        [only] => distance(only, q) <= tolerance,
        [a, b] => distance_to_segment(a, b, q) <= tolerance,
        _ => cell.iter().zip(cell.iter().cycle().skip(1)).all(|(a, b)| {
            let edge = b - a;
            let length = edge.norm();
            // A zero-length edge says nothing about the side.
            length == 0.0 || edge.perp(&(q - a)) >= -tolerance * length
        }),
    }
}

fn distance_to_segment(a: &Point, b: &Point, q: &Point) -> f64 {
    let edge = b - a;
    let length_squared = edge.norm_squared();
    if length_squared == 0.0 {
        return distance(a, q);
    }
    let t = ((q - a).dot(&edge) / length_squared).clamp(0.0, 1.0);
    distance(&(a + edge * t), q)
}

/// The edges of a polygon as segments: none for a point, one for a segment, `n` for `n ≥ 3`.
fn polygon_edges(cell: &[Point]) -> impl Iterator<Item = (&Point, &Point)> {
    let edge_count = match cell.len() {
        0 | 1 => 0,
        2 => 1,
        n => n,
    };
    cell.iter().zip(cell.iter().cycle().skip(1)).take(edge_count)
}

/// The points where the segment `[a, b]` meets the circumference, projected exactly onto it.
fn segment_circle_intersections(a: &Point, b: &Point, circle: &Circle, tolerance: f64) -> Vec<Point> {
    let direction = b - a;
    let from_center = a - circle.center;
    let quadratic = direction.norm_squared();
    if quadratic == 0.0 {
        return Vec::new();
    }
    // |a + t·direction − C|² = r², divided by |direction|²: t² + 2·half_b·t + c = 0.
    let half_b = from_center.dot(&direction) / quadratic;
    let constant = (from_center.norm_squared() - circle.radius * circle.radius) / quadratic;
    let discriminant = half_b * half_b - constant;
    let length = quadratic.sqrt();
    // A tangent edge gives a slightly negative discriminant through rounding; in units of t the
    // tolerance is `tolerance / length`, and the discriminant's error is its square's order.
    let t_tolerance = tolerance / length;
    if discriminant < -t_tolerance * t_tolerance {
        return Vec::new();
    }
    let root = discriminant.max(0.0).sqrt();
    let mut found = Vec::with_capacity(2);
    for t in [-half_b - root, -half_b + root] {
        if (-t_tolerance..=1.0 + t_tolerance).contains(&t) {
            let on_segment = a + direction * t.clamp(0.0, 1.0);
            let on_circle = nearest_point_on_circle(circle, &on_segment).unwrap_or(on_segment);
            found.push(on_circle);
        }
    }
    found
}

/// Among `candidates`, the one nearest to `p`; distances within `tolerance` tie, and ties go to
/// the smallest polar angle around `center`, so the choice is deterministic in the caller's frame.
fn nearest_with_angle_tie_break(candidates: &[Point], p: &Point, center: &Point, tolerance: f64) -> Option<Point> {
    let nearest = candidates.iter().map(|q| distance(q, p)).min_by(f64::total_cmp)?;
    candidates
        .iter()
        .filter(|q| distance(q, p) <= nearest + tolerance)
        .min_by(|a, b| angle_around(center, a).total_cmp(&angle_around(center, b)))
        .copied()
}

/// The point of `circle`'s circumference inside the convex polygon `cell` that is nearest to
/// `p`: DK's `phi_circle` target for a robot whose Voronoi cell reaches the SEC (3.4.1, first and
/// third situations). `None` when the cell does not meet the circumference (second situation,
/// see [`cell_point_nearest_circumference`]).
///
/// The cell meets the circumference in arcs; along an arc the distance to `p` grows with the
/// angle away from `p`'s direction, so the nearest point is either the radial projection of `p`
/// (if it is in the cell) or an end of an arc, which is where an edge crosses the circle. Those
/// are the only candidates examined.
///
/// Equally near candidates (within [`CELL_RELATIVE_EPSILON`]; DK's third situation, which the
/// thesis resolves at random) go to the smallest polar angle in the caller's frame. For `p` at
/// the centre every point of the circumference is equally near, so the same rule applies: the
/// point at angle 0 if it is in the cell, otherwise the first arc end counter-clockwise from it.
pub fn cell_arc_target(cell: &[Point], circle: &Circle, p: &Point) -> Option<Point> {
    let scale = cell.iter().map(|v| v.coords.amax()).fold(circle.scale_with(p), f64::max);
    let tolerance = CELL_RELATIVE_EPSILON * scale;
    if circle.radius == 0.0 {
        return cell_contains(cell, &circle.center, tolerance).then_some(circle.center);
    }
    let mut candidates: Vec<Point> = polygon_edges(cell).flat_map(|(a, b)| segment_circle_intersections(a, b, circle, tolerance)).collect();
    let projection = nearest_point_on_circle(circle, p).unwrap_or_else(|| circle.point_at_angle(0.0));
    if cell_contains(cell, &projection, tolerance) {
        candidates.push(projection);
    }
    nearest_with_angle_tie_break(&candidates, p, &circle.center, tolerance)
}

/// The point of the convex polygon `cell` nearest to `circle`'s circumference, for a cell that
/// lies inside the disc: DK's second situation (3.4.1), where a robot's Voronoi cell does not
/// reach the SEC and it heads for the point of its cell closest to it. Distance to the
/// circumference is then `r − |q − C|`, and `|q − C|` is convex, so the nearest point is the
/// vertex farthest from the centre. Equally far vertices (within [`CELL_RELATIVE_EPSILON`]) go to
/// the one nearest to `p`, then to the smallest polar angle. `None` for an empty cell.
///
/// For a cell that reaches the circumference use [`cell_arc_target`] instead: this function does
/// not look for crossings.
pub fn cell_point_nearest_circumference(cell: &[Point], circle: &Circle, p: &Point) -> Option<Point> {
    let scale = cell.iter().map(|v| v.coords.amax()).fold(circle.scale_with(p), f64::max);
    let tolerance = CELL_RELATIVE_EPSILON * scale;
    let farthest = cell.iter().map(|v| distance(v, &circle.center)).max_by(f64::total_cmp)?;
    let far_vertices: Vec<Point> = cell.iter().filter(|v| distance(v, &circle.center) >= farthest - tolerance).copied().collect();
    nearest_with_angle_tie_break(&far_vertices, p, &circle.center, tolerance)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn pt(x: f64, y: f64) -> Point {
        Point::new(x, y)
    }

    fn rng() -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(7)
    }

    fn close(a: f64, b: f64, tolerance: f64) -> bool {
        (a - b).abs() <= tolerance
    }

    fn points_close(a: &Point, b: &Point, tolerance: f64) -> bool {
        distance(a, b) <= tolerance
    }

    fn polygon_area(polygon: &[Point]) -> f64 {
        polygon.iter().zip(polygon.iter().cycle().skip(1)).map(|(a, b)| a.coords.perp(&b.coords)).sum::<f64>() / 2.0
    }

    /// The scale rounding errors are measured against: the radius or the largest coordinate.
    fn configuration_scale(points: &[Point], circle: &Circle) -> f64 {
        points.iter().map(|p| p.coords.amax()).fold(circle.radius, f64::max).max(f64::MIN_POSITIVE)
    }

    /// The smallest circle among all pairs' diametral circles and all triples' circumcircles that
    /// encloses every point: the SEC, by its characterisation (it is determined by two or three
    /// of the points).
    fn brute_force_sec(points: &[Point]) -> Circle {
        let mut candidates = vec![Circle::new(points[0], 0.0)];
        for (i, a) in points.iter().enumerate() {
            for (j, b) in points.iter().enumerate().skip(i + 1) {
                candidates.push(Circle::diametral(a, b));
                for c in &points[j + 1..] {
                    candidates.extend(Circle::circumscribed(a, b, c));
                }
            }
        }
        candidates
            .into_iter()
            .filter(|circle| points.iter().all(|p| circle.contains(p, SEC_RELATIVE_EPSILON)))
            .min_by(|a, b| a.radius.total_cmp(&b.radius))
            .expect("the diametral circle of the farthest pair encloses every point")
    }

    // --- angles ---

    #[test]
    fn normalize_angle_lands_in_range() {
        assert!(close(normalize_angle(-0.1), TAU - 0.1, 1e-15));
        assert_eq!(normalize_angle(TAU), 0.0);
        assert!(close(normalize_angle(7.0 * PI), PI, 1e-12));
        let tiny = normalize_angle(-1e-18);
        assert!((0.0..TAU).contains(&tiny));
        assert!(normalize_angle(-0.0).is_sign_positive());
        assert!(normalize_angle(f64::NAN).is_nan());
    }

    #[test]
    fn signed_difference_is_in_half_open_range() {
        assert!(close(signed_angle_difference(0.1, TAU - 0.1), -0.2, 1e-12));
        assert!(close(signed_angle_difference(TAU - 0.1, 0.1), 0.2, 1e-12));
        assert_eq!(signed_angle_difference(0.0, PI), PI);
        assert_eq!(signed_angle_difference(PI, 0.0), PI);
        assert!(close(signed_angle_difference(1.0, 1.0), 0.0, 0.0));
    }

    #[test]
    fn angles_compare_across_the_seam() {
        assert!(angles_equal(1e-9, TAU - 1e-9, ANGLE_TOLERANCE_RAD));
        assert!(!angles_equal(0.0, 1e-5, ANGLE_TOLERANCE_RAD));
    }

    #[test]
    fn angle_around_a_centre() {
        let c = pt(1.0, 1.0);
        assert!(close(angle_around(&c, &pt(2.0, 1.0)), 0.0, 0.0));
        assert!(close(angle_around(&c, &pt(1.0, 2.0)), PI / 2.0, 1e-15));
        assert!(close(angle_around(&c, &pt(0.0, 1.0)), PI, 1e-15));
        assert!(close(angle_around(&c, &pt(1.0, 0.0)), 1.5 * PI, 1e-15));
        assert_eq!(angle_around(&c, &c), 0.0);
        let o = Point::origin();
        assert!(close(clockwise_angle(&o, &pt(1.0, 0.0), &pt(0.0, -1.0)), PI / 2.0, 1e-15));
        assert!(close(counter_clockwise_angle(&o, &pt(1.0, 0.0), &pt(0.0, -1.0)), 1.5 * PI, 1e-15));
    }

    #[test]
    fn clockwise_order_starts_at_the_x_axis_and_goes_clockwise() {
        let o = Point::origin();
        let points = [pt(0.0, 1.0), pt(1.0, 0.0), pt(0.0, -1.0), pt(-1.0, 0.0)];
        assert_eq!(clockwise_order(&o, &points), vec![1, 2, 3, 0]);
        assert!(clockwise_order(&o, &[]).is_empty());
    }

    #[test]
    fn clockwise_order_breaks_ties_by_distance_then_index() {
        let o = Point::origin();
        // Indices 0, 2 and 3 share a ray (3 within the tolerance); 0 and 2 coincide.
        let points = [pt(2.0, 2.0), pt(0.0, -1.0), pt(2.0, 2.0), pt(1.0, 1.0 + 1e-9), pt(-1.0, 0.0)];
        assert_eq!(clockwise_order(&o, &points), vec![1, 4, 3, 0, 2]);
    }

    // --- smallest enclosing circle ---

    #[test]
    fn sec_rejects_empty_and_non_finite_input() {
        assert_eq!(smallest_enclosing_circle(&[], &mut rng()), Err(GeometryError::NoPoints));
        assert_eq!(
            smallest_enclosing_circle(&[pt(0.0, 0.0), pt(f64::NAN, 1.0)], &mut rng()),
            Err(GeometryError::NonFinitePoint { index: 1 })
        );
        assert_eq!(smallest_enclosing_circle(&[pt(f64::INFINITY, 0.0)], &mut rng()), Err(GeometryError::NonFinitePoint { index: 0 }));
    }

    #[test]
    fn sec_of_one_and_two_points() {
        let one = smallest_enclosing_circle(&[pt(3.0, -2.0)], &mut rng()).unwrap();
        assert_eq!(one, Circle::new(pt(3.0, -2.0), 0.0));
        let two = smallest_enclosing_circle(&[pt(0.0, 0.0), pt(4.0, 0.0)], &mut rng()).unwrap();
        assert!(points_close(&two.center, &pt(2.0, 0.0), 1e-15));
        assert!(close(two.radius, 2.0, 1e-15));
    }

    #[test]
    fn sec_with_duplicates() {
        let same = smallest_enclosing_circle(&[pt(1.0, 1.0); 5], &mut rng()).unwrap();
        assert_eq!(same, Circle::new(pt(1.0, 1.0), 0.0));
        let pairs = [pt(0.0, 0.0), pt(0.0, 0.0), pt(0.0, 6.0), pt(0.0, 6.0), pt(0.0, 6.0)];
        let circle = smallest_enclosing_circle(&pairs, &mut rng()).unwrap();
        assert!(points_close(&circle.center, &pt(0.0, 3.0), 1e-15));
        assert!(close(circle.radius, 3.0, 1e-15));
    }

    #[test]
    fn sec_of_collinear_points_is_the_farthest_pairs_diametral_circle() {
        let points = [pt(1.0, 1.0), pt(3.0, 3.0), pt(0.0, 0.0), pt(5.0, 5.0), pt(2.0, 2.0), pt(4.0, 4.0)];
        for seed in 0..20 {
            let circle = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
            assert!(points_close(&circle.center, &pt(2.5, 2.5), 1e-12));
            assert!(close(circle.radius, 2.5 * 2.0_f64.sqrt(), 1e-12));
        }
    }

    #[test]
    fn sec_of_triangles() {
        // Acute: the circumcircle.
        let h = 3.0_f64.sqrt() / 2.0;
        let acute = smallest_enclosing_circle(&[pt(-0.5, 0.0), pt(0.5, 0.0), pt(0.0, h)], &mut rng()).unwrap();
        assert!(close(acute.radius, 1.0 / 3.0_f64.sqrt(), 1e-14));
        // Obtuse: the diametral circle of the longest side.
        let obtuse = smallest_enclosing_circle(&[pt(0.0, 0.0), pt(10.0, 0.0), pt(5.0, 1.0)], &mut rng()).unwrap();
        assert!(points_close(&obtuse.center, &pt(5.0, 0.0), 1e-14));
        assert!(close(obtuse.radius, 5.0, 1e-14));
    }

    #[test]
    fn sec_of_a_formation_on_a_circle() {
        let circle = Circle::new(pt(2.0, -1.0), 3.0);
        let mut points: Vec<Point> = (0..7).map(|k| circle.point_at_angle(k as f64 * TAU / 7.0)).collect();
        points.push(pt(2.5, -0.5));
        let sec = smallest_enclosing_circle(&points, &mut rng()).unwrap();
        assert!(points_close(&sec.center, &circle.center, 1e-12));
        assert!(close(sec.radius, 3.0, 1e-12));
        assert_eq!(circumference_members(&points, &sec, 1e-9), (0..7).collect::<Vec<_>>());
    }

    #[test]
    fn sec_of_many_points_is_iterative_and_seed_independent() {
        let mut source = ChaCha8Rng::seed_from_u64(99);
        let points: Vec<Point> = (0..20_000).map(|_| pt(source.random_range(-1e3..1e3), source.random_range(-1e3..1e3))).collect();
        let a = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        let b = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
        assert!(points.iter().all(|p| a.contains(p, 1e-12)));
        assert!(close(a.radius, b.radius, 1e-9));
        assert!(points_close(&a.center, &b.center, 1e-9));
        let again = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        assert_eq!(a, again);
    }

    #[test]
    fn circumscribed_refuses_collinear_triples() {
        assert_eq!(Circle::circumscribed(&pt(0.0, 0.0), &pt(1.0, 1.0), &pt(3.0, 3.0)), None);
        assert_eq!(Circle::circumscribed(&pt(0.0, 0.0), &pt(0.0, 0.0), &pt(3.0, 3.0)), None);
        let right = Circle::circumscribed(&pt(0.0, 0.0), &pt(2.0, 0.0), &pt(0.0, 2.0)).unwrap();
        assert!(points_close(&right.center, &pt(1.0, 1.0), 1e-15));
    }

    #[test]
    fn contains_has_a_scale_relative_slack() {
        let circle = Circle::new(pt(1e6, 0.0), 1.0);
        assert!(circle.contains(&pt(1e6 + 1.0 + 1e-7, 0.0), 1e-12));
        assert!(!circle.contains(&pt(1e6 + 1.0 + 1e-5, 0.0), 1e-12));
        assert!(circle.on_circumference(&pt(1e6, -1.0), 1e-12));
        assert!(!circle.on_circumference(&pt(1e6, -0.5), 1e-12));
    }

    // --- nearest point on the circle ---

    #[test]
    fn nearest_point_on_circle_projects_radially() {
        let circle = Circle::new(pt(1.0, 1.0), 2.0);
        assert!(points_close(&nearest_point_on_circle(&circle, &pt(1.5, 1.0)).unwrap(), &pt(3.0, 1.0), 1e-15));
        assert!(points_close(&nearest_point_on_circle(&circle, &pt(1.0, 10.0)).unwrap(), &pt(1.0, 3.0), 1e-15));
        // The thesis's secant construction (3.5.5, eq. 3.1-3.6) picks the nearer of the two
        // crossings of the line through the centre: the same point.
        let p = pt(0.2, 0.3);
        let target = nearest_point_on_circle(&circle, &p).unwrap();
        let opposite = circle.center - (target - circle.center);
        assert!(distance(&p, &target) < distance(&p, &opposite));
        assert!(circle.on_circumference(&target, 1e-12));
    }

    #[test]
    fn nearest_point_on_circle_at_the_centre_is_left_to_the_caller() {
        let circle = Circle::new(pt(1.0, 1.0), 2.0);
        assert_eq!(nearest_point_on_circle(&circle, &pt(1.0, 1.0)), None);
        assert_eq!(nearest_point_on_circle(&circle, &pt(1.0 + 1e-14, 1.0)), None);
        assert!(nearest_point_on_circle(&circle, &pt(1.0 + 1e-9, 1.0)).is_some());
        let point = Circle::new(pt(1.0, 1.0), 0.0);
        assert_eq!(nearest_point_on_circle(&point, &pt(1.0, 1.0)), Some(pt(1.0, 1.0)));
        assert_eq!(nearest_point_on_circle(&point, &pt(5.0, 1.0)), Some(pt(1.0, 1.0)));
    }

    // --- frames ---

    #[test]
    fn frame_round_trips_composes_and_inverts() {
        let frame = Frame::new(pt(3.0, -1.0), 2.0, 0.5).unwrap();
        let local = pt(1.5, 4.0);
        assert!(points_close(&frame.to_local(&frame.to_global(&local)), &local, 1e-12));
        // Local unit x is half a global unit long, along global angle 2 rad.
        let unit_x = frame.to_global(&pt(1.0, 0.0));
        assert!(points_close(&unit_x, &(pt(3.0, -1.0) + Vector::new(2.0_f64.cos(), 2.0_f64.sin()) * 0.5), 1e-15));
        let inner = Frame::new(pt(-2.0, 0.5), 5.0, 3.0).unwrap();
        let composed = frame.compose(&inner).unwrap();
        assert!(points_close(&composed.to_global(&local), &frame.to_global(&inner.to_global(&local)), 1e-12));
        let inverse = frame.inverse().unwrap();
        assert!(points_close(&inverse.to_global(&local), &frame.to_local(&local), 1e-12));
        let identity = frame.compose(&inverse).unwrap();
        assert!(points_close(&identity.to_global(&local), &local, 1e-12));
        assert!(close(frame.angle_to_local(frame.angle_to_global(1.0)), 1.0, 1e-15));
        assert_eq!(Frame::identity().to_global(&local), local);
    }

    #[test]
    fn frame_rejects_reflections_and_non_finite_parameters() {
        assert_eq!(Frame::new(pt(0.0, 0.0), 0.0, -1.0), Err(GeometryError::InvalidFrameScale { scale: -1.0 }));
        assert_eq!(Frame::new(pt(0.0, 0.0), 0.0, 0.0), Err(GeometryError::InvalidFrameScale { scale: 0.0 }));
        assert_eq!(Frame::new(pt(f64::NAN, 0.0), 0.0, 1.0), Err(GeometryError::NonFiniteFrame));
        assert_eq!(Frame::new(pt(0.0, 0.0), f64::INFINITY, 1.0), Err(GeometryError::NonFiniteFrame));
        let tiny = Frame::new(pt(0.0, 0.0), 0.0, 1e-320).unwrap();
        assert!(matches!(tiny.inverse(), Err(GeometryError::InvalidFrameScale { .. })));
    }

    // --- Voronoi cells ---

    #[test]
    fn voronoi_cell_of_one_point_is_the_bounding_square() {
        let bound = Circle::new(pt(1.0, 1.0), 2.0);
        let cell = voronoi_cell(&[pt(1.0, 1.0)], 0, &bound).unwrap();
        assert_eq!(cell.len(), 4);
        assert!(close(polygon_area(&cell), 64.0, 1e-12));
    }

    #[test]
    fn voronoi_cells_of_two_points_split_the_square() {
        let points = [pt(-1.0, 0.0), pt(1.0, 0.0)];
        let bound = Circle::new(pt(0.0, 0.0), 1.0);
        let left = voronoi_cell(&points, 0, &bound).unwrap();
        let right = voronoi_cell(&points, 1, &bound).unwrap();
        assert!(close(polygon_area(&left), 8.0, 1e-12));
        assert!(close(polygon_area(&right), 8.0, 1e-12));
        assert!(left.iter().all(|v| v.x <= 1e-12));
        assert!(right.iter().all(|v| v.x >= -1e-12));
    }

    #[test]
    fn voronoi_cells_of_collinear_points_are_strips() {
        let points = [pt(-2.0, 0.0), pt(0.0, 0.0), pt(2.0, 0.0)];
        let bound = Circle::new(pt(0.0, 0.0), 2.0);
        let middle = voronoi_cell(&points, 1, &bound).unwrap();
        assert_eq!(middle.len(), 4);
        assert!(close(polygon_area(&middle), 2.0 * 8.0, 1e-12));
        assert!(middle.iter().all(|v| close(v.x.abs(), 1.0, 1e-12)));
    }

    #[test]
    fn voronoi_cell_ignores_a_coincident_generator() {
        let points = [pt(0.0, 0.0), pt(0.0, 0.0), pt(2.0, 0.0)];
        let bound = Circle::new(pt(1.0, 0.0), 1.0);
        let a = voronoi_cell(&points, 0, &bound).unwrap();
        let b = voronoi_cell(&points, 1, &bound).unwrap();
        assert_eq!(a, b);
        assert!(close(polygon_area(&a), 8.0, 1e-12));
    }

    #[test]
    fn voronoi_cell_rejects_bad_input() {
        let bound = Circle::new(pt(0.0, 0.0), 1.0);
        assert_eq!(voronoi_cell(&[pt(0.0, 0.0)], 1, &bound), Err(GeometryError::IndexOutOfRange { index: 1, len: 1 }));
        assert_eq!(voronoi_cell(&[pt(0.0, 0.0), pt(f64::NAN, 0.0)], 0, &bound), Err(GeometryError::NonFinitePoint { index: 1 }));
        assert_eq!(voronoi_cell(&[pt(0.0, 0.0)], 0, &Circle::new(pt(0.0, 0.0), -1.0)), Err(GeometryError::InvalidCircle { radius: -1.0 }));
        assert_eq!(voronoi_cell(&[pt(2.0, 2.0)], 0, &Circle::new(pt(2.0, 2.0), 0.0)), Ok(vec![pt(2.0, 2.0)]));
    }

    #[test]
    fn voronoi_cells_of_a_regular_formation_meet_at_the_centre() {
        let circle = Circle::new(pt(0.0, 0.0), 1.0);
        let points: Vec<Point> = (0..6).map(|k| circle.point_at_angle(k as f64 * TAU / 6.0)).collect();
        let cell = voronoi_cell(&points, 0, &circle).unwrap();
        assert!(cell.iter().any(|v| points_close(v, &circle.center, 1e-12)));
        // The robot's own position is the arc target of its own cell.
        assert!(points_close(&cell_arc_target(&cell, &circle, &points[0]).unwrap(), &points[0], 1e-12));
    }

    // --- DK targets ---

    #[test]
    fn arc_target_is_the_projection_when_it_lies_in_the_cell() {
        let circle = Circle::new(pt(0.0, 0.0), 4.0);
        let points = [pt(1.0, 0.0), pt(-1.0, 0.0)];
        let cell = voronoi_cell(&points, 0, &circle).unwrap();
        let target = cell_arc_target(&cell, &circle, &points[0]).unwrap();
        assert!(points_close(&target, &pt(4.0, 0.0), 1e-12));
    }

    #[test]
    fn arc_target_is_an_arc_end_when_the_projection_is_outside_the_cell() {
        // Robot 0's right neighbour blocks the direct way out: its cell (x ≤ 1.5) meets the
        // circle in an arc whose nearer end is the upper crossing of the bisector.
        let circle = Circle::new(pt(0.0, 0.0), 4.0);
        let points = [pt(0.5, 0.3), pt(2.5, 0.3)];
        let cell = voronoi_cell(&points, 0, &circle).unwrap();
        let target = cell_arc_target(&cell, &circle, &points[0]).unwrap();
        assert!(circle.on_circumference(&target, 1e-12));
        assert!(cell_contains(&cell, &target, 1e-9));
        let projection = nearest_point_on_circle(&circle, &points[0]).unwrap();
        assert!(!cell_contains(&cell, &projection, 1e-9));
        // Brute force over the circumference.
        let best = (0..100_000)
            .map(|k| circle.point_at_angle(k as f64 * TAU / 100_000.0))
            .filter(|q| cell_contains(&cell, q, 1e-9))
            .map(|q| distance(&q, &points[0]))
            .fold(f64::INFINITY, f64::min);
        assert!(distance(&target, &points[0]) <= best + 1e-9);
        assert!(points_close(&target, &pt(1.5, (16.0_f64 - 2.25).sqrt()), 1e-12));
    }

    #[test]
    fn arc_target_is_none_when_the_cell_stays_inside() {
        let circle = Circle::new(pt(0.0, 0.0), 10.0);
        let mut points = vec![pt(0.0, 0.0)];
        points.extend((0..8).map(|k| Circle::new(pt(0.0, 0.0), 2.0).point_at_angle(k as f64 * TAU / 8.0)));
        let cell = voronoi_cell(&points, 0, &circle).unwrap();
        assert_eq!(cell_arc_target(&cell, &circle, &points[0]), None);
        // DK's second situation: the vertex farthest from the centre, ties to the smallest angle.
        let fallback = cell_point_nearest_circumference(&cell, &circle, &points[0]).unwrap();
        let expected_distance = 1.0 / (PI / 8.0).cos();
        assert!(close(distance(&fallback, &circle.center), expected_distance, 1e-12));
        assert!(close(angle_around(&circle.center, &fallback), PI / 8.0, 1e-9));
        assert_eq!(cell_point_nearest_circumference(&[], &circle, &points[0]), None);
    }

    #[test]
    fn arc_target_ties_go_to_the_smallest_angle() {
        // DK's third situation: a robot at the centre of a symmetric cell.
        let circle = Circle::new(pt(0.0, 0.0), 2.0);
        let whole = voronoi_cell(&[pt(0.0, 0.0)], 0, &circle).unwrap();
        assert!(points_close(&cell_arc_target(&whole, &circle, &pt(0.0, 0.0)).unwrap(), &pt(2.0, 0.0), 1e-12));
        // The cell left of x = 1 at the centre: every crossing is equally near, the one at
        // angle π/3 comes first.
        let points = [pt(0.0, 0.0), pt(2.0, 0.0)];
        let cell = voronoi_cell(&points, 0, &circle).unwrap();
        let target = cell_arc_target(&cell, &circle, &pt(0.0, 0.0)).unwrap();
        assert!(points_close(&target, &circle.point_at_angle(PI / 3.0), 1e-12));
        // Symmetric crossings seen from a point on the axis of symmetry.
        let target = cell_arc_target(&cell, &circle, &pt(-0.5, 0.0)).unwrap();
        assert!(points_close(&target, &pt(-2.0, 0.0), 1e-12));
    }

    #[test]
    fn arc_target_handles_degenerate_cells_and_circles() {
        let circle = Circle::new(pt(0.0, 0.0), 1.0);
        assert_eq!(cell_arc_target(&[], &circle, &pt(0.0, 0.0)), None);
        assert!(points_close(&cell_arc_target(&[pt(1.0, 0.0)], &circle, &pt(0.0, 0.0)).unwrap(), &pt(1.0, 0.0), 1e-15));
        let segment = [pt(0.0, -2.0), pt(0.0, 2.0)];
        assert!(points_close(&cell_arc_target(&segment, &circle, &pt(0.0, 0.5)).unwrap(), &pt(0.0, 1.0), 1e-15));
        let point_circle = Circle::new(pt(0.0, 0.0), 0.0);
        let square = [pt(-1.0, -1.0), pt(1.0, -1.0), pt(1.0, 1.0), pt(-1.0, 1.0)];
        assert_eq!(cell_arc_target(&square, &point_circle, &pt(0.5, 0.5)), Some(pt(0.0, 0.0)));
    }

    /// `clockwise_neighbours` from the full order, as the callers computed it before.
    fn neighbours_from_full_order(order: &[usize], me: usize, reach: usize) -> Vec<usize> {
        let n = order.len() as isize;
        let k = order.iter().position(|&i| i == me).unwrap() as isize;
        (-(reach as isize)..=reach as isize).map(|offset| order[(k + offset).rem_euclid(n) as usize]).collect()
    }

    /// Teams of 65 to 1000 points laid out as formations are (evenly and unevenly on a circle,
    /// clustered on a short arc, scattered in the disc), with the cases the runs of
    /// `clockwise_order` exist for: several points on one ray, directions closer than the
    /// tolerance, directions on either side of angle 0, and points at the centre.
    fn layouts(rng: &mut ChaCha8Rng) -> Vec<(Point, Vec<Point>)> {
        let mut sets = Vec::new();
        for n in [65usize, 100, 300, 1000] {
            for layout in 0..6 {
                let center = pt(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0));
                let radius = 0.045 * n as f64;
                let mut points: Vec<Point> = (0..n)
                    .map(|k| {
                        let (angle, r) = match layout {
                            0 => (TAU * k as f64 / n as f64, radius),
                            1 => (rng.random::<f64>() * TAU, radius),
                            2 => (rng.random::<f64>() * 0.8, radius),
                            3 => (rng.random::<f64>() * TAU, radius * rng.random::<f64>().sqrt()),
                            // Directions on a coarse grid of 64, so rays hold several points.
                            4 => (TAU * f64::from(rng.random_range(0..64u32)) / 64.0, radius * rng.random_range(0.5..1.0)),
                            // Clusters within the tolerance, some straddling angle 0.
                            _ => {
                                let base = if k % 3 == 0 { 0.0 } else { TAU * f64::from(rng.random_range(0..40u32)) / 40.0 };
                                (base + rng.random_range(-2.0..2.0) * ANGLE_TOLERANCE_RAD, radius)
                            }
                        };
                        center + Vector::new(r * angle.cos(), r * angle.sin())
                    })
                    .collect();
                if layout >= 3 {
                    points[n / 2] = center;
                    points[n / 3] = center;
                }
                sets.push((center, points));
            }
        }
        sets
    }

    #[test]
    fn clockwise_neighbours_are_those_of_the_full_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut decided_by_a_window = 0usize;
        for (center, points) in layouts(&mut rng) {
            let order = clockwise_order(&center, &points);
            let first_width = |reach: usize| 2.0 * (reach as f64 + 3.0) * TAU / points.len() as f64;
            for me in 0..points.len() {
                for reach in [1, 2] {
                    let expected = neighbours_from_full_order(&order, me, reach);
                    assert_eq!(clockwise_neighbours(&center, &points, me, reach), expected, "n = {}, me = {me}", points.len());
                    // And every window that decides decides right, from the first width up.
                    let mut width = first_width(reach);
                    while width <= FRAC_PI_4 {
                        if let Some(found) = clockwise_window(&center, &points, me, reach, width) {
                            assert_eq!(found, expected, "n = {}, me = {me}, width {width}", points.len());
                            decided_by_a_window += 1;
                        }
                        width *= 2.0;
                    }
                }
            }
        }
        assert!(decided_by_a_window > 10_000, "windows decided only {decided_by_a_window} times");
    }

    // --- properties ---

    /// Point sets of 1 to 11 points: spread out, on a small integer grid (many duplicates,
    /// collinear and cocircular points), on one line, or with explicit copies.
    fn point_sets() -> impl Strategy<Value = Vec<Point>> {
        let spread = prop::collection::vec((-100.0..100.0f64, -100.0..100.0f64), 1..12);
        let grid = prop::collection::vec((-3i32..=3, -3i32..=3), 1..12)
            .prop_map(|v| v.into_iter().map(|(x, y)| (f64::from(x), f64::from(y))).collect());
        let line = (-50.0..50.0f64, -50.0..50.0f64, 0.0..TAU, prop::collection::vec(-20.0..20.0f64, 1..12))
            .prop_map(|(x, y, angle, ts)| ts.into_iter().map(|t| (x + t * angle.cos(), y + t * angle.sin())).collect());
        let copies =
            prop::collection::vec((-10.0..10.0f64, -10.0..10.0f64), 1..6).prop_map(|v| v.iter().chain(v.iter()).copied().collect());
        prop_oneof![spread, grid, line, copies].prop_map(|v: Vec<(f64, f64)>| v.into_iter().map(|(x, y)| pt(x, y)).collect())
    }

    fn distinct_point_sets() -> impl Strategy<Value = Vec<Point>> {
        prop::collection::vec((-50.0..50.0f64, -50.0..50.0f64), 1..10).prop_map(|v| {
            let mut points: Vec<Point> = Vec::new();
            for (x, y) in v {
                let p = pt(x, y);
                if points.iter().all(|q| distance(q, &p) > 1e-3) {
                    points.push(p);
                }
            }
            points
        })
    }

    fn frames() -> impl Strategy<Value = Frame> {
        (-100.0..100.0f64, -100.0..100.0f64, 0.0..TAU, 0.01..100.0f64)
            .prop_map(|(x, y, angle, scale)| Frame::new(pt(x, y), angle, scale).unwrap())
    }

    /// Welzl's loops as written before the membership test's scale was kept between tests, with
    /// `Circle::contains` itself: the reference the kept scale must match to the bit.
    fn smallest_enclosing_circle_by_contains(points: &[Point], seed: u64) -> Circle {
        let mut shuffled = points.to_vec();
        shuffled.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        let eps = SEC_RELATIVE_EPSILON;
        let mut circle = Circle::new(shuffled[0], 0.0);
        for (i, pi) in shuffled.iter().enumerate().skip(1) {
            if circle.contains(pi, eps) {
                continue;
            }
            circle = Circle::new(*pi, 0.0);
            for (j, pj) in shuffled[..i].iter().enumerate() {
                if circle.contains(pj, eps) {
                    continue;
                }
                circle = Circle::diametral(pi, pj);
                for pk in &shuffled[..j] {
                    if !circle.contains(pk, eps) {
                        circle = circle_through_three(pi, pj, pk);
                    }
                }
            }
        }
        circle
    }

    fn bits(circle: &Circle) -> (u64, u64, u64) {
        (circle.center.x.to_bits(), circle.center.y.to_bits(), circle.radius.to_bits())
    }

    /// [`voronoi_cell`] without its skip of far generators: every bisector clips.
    fn voronoi_cell_clipping_every_bisector(points: &[Point], i: usize, bound: &Circle) -> Vec<Point> {
        let site = points[i];
        let reach = points.iter().map(|p| (p - bound.center).amax()).fold(bound.radius, f64::max);
        let half_side = VORONOI_BOUND_FACTOR * reach;
        let center = bound.center;
        if half_side <= 0.0 {
            return vec![center];
        }
        let tolerance = CELL_RELATIVE_EPSILON * half_side.max(center.coords.amax());
        let mut cell = vec![
            center + Vector::new(-half_side, -half_side),
            center + Vector::new(half_side, -half_side),
            center + Vector::new(half_side, half_side),
            center + Vector::new(-half_side, half_side),
        ];
        for (j, other) in points.iter().enumerate() {
            let normal = other - site;
            let length = normal.norm();
            if j == i || length <= tolerance {
                continue;
            }
            cell = clip_by_half_plane(&cell, &nalgebra::center(&site, other), &(normal / length), tolerance);
            if cell.len() < 2 {
                break;
            }
        }
        cell
    }

    #[test]
    fn skipping_far_generators_gives_the_same_cell_to_the_bit() {
        // Teams of up to 400 robots scattered in a disc, and on a circle with a few inside: most
        // generators are far from any one cell.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut skipped_somewhere = false;
        for n in [3usize, 10, 50, 400] {
            for layout in 0..2 {
                let points: Vec<Point> = (0..n)
                    .map(|k| {
                        let angle = rng.random::<f64>() * TAU;
                        let radius = if layout == 0 || k % 7 == 0 { rng.random::<f64>().sqrt() } else { 1.0 };
                        pt(3.0 + 10.0 * radius * angle.cos(), -2.0 + 10.0 * radius * angle.sin())
                    })
                    .collect();
                let sec = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
                for i in 0..n {
                    let cell = voronoi_cell(&points, i, &sec).unwrap();
                    assert_eq!(cell, voronoi_cell_clipping_every_bisector(&points, i, &sec), "n = {n}, layout {layout}, cell {i}");
                    let reach = cell.iter().map(|v| distance(v, &points[i])).fold(0.0, f64::max);
                    skipped_somewhere |= points.iter().any(|q| distance(q, &points[i]) / 2.0 > 2.0 * reach);
                }
            }
        }
        assert!(skipped_somewhere, "no generator was far enough to be skipped");
    }

    /// `n` points of one of the layouts that test the cells and the SEC: scattered in a
    /// disc, clustered (a few tight clusters with exact duplicates), collinear (with duplicates),
    /// on a circle with some inside, or on a ring of rays; far from the origin for some seeds.
    fn formation_layout(kind: u8, n: usize, seed: u64) -> Vec<Point> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let offset = if seed.is_multiple_of(3) {
            Vector::new(1e4, -3e4)
        } else {
            Vector::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0))
        };
        let radius = 0.045 * n as f64;
        let centres: Vec<Point> = (0..4).map(|_| pt(rng.random_range(-radius..radius), rng.random_range(-radius..radius))).collect();
        let mut points: Vec<Point> = (0..n)
            .map(|k| {
                let local = match kind % 5 {
                    0 => {
                        let (angle, r) = (rng.random::<f64>() * TAU, radius * rng.random::<f64>().sqrt());
                        pt(r * angle.cos(), r * angle.sin())
                    }
                    1 => centres[k % 4] + Vector::new(rng.random_range(-1e-3..1e-3), rng.random_range(-1e-3..1e-3)),
                    2 => {
                        let t = rng.random_range(-radius..radius);
                        pt(t, 0.5 * t)
                    }
                    3 => {
                        let angle = rng.random::<f64>() * TAU;
                        let r = if k % 5 == 0 { radius * rng.random::<f64>() } else { radius };
                        pt(r * angle.cos(), r * angle.sin())
                    }
                    _ => {
                        let angle = TAU * f64::from(rng.random_range(0..16u32)) / 16.0;
                        let r = radius * f64::from(rng.random_range(1..8u32)) / 8.0;
                        pt(r * angle.cos(), r * angle.sin())
                    }
                };
                local + offset
            })
            .collect();
        // Exact duplicates of earlier points.
        for k in (7..n).step_by(7) {
            points[k] = points[k / 2];
        }
        points
    }

    #[test]
    fn sec_with_the_kept_scale_and_shuffle_is_the_same_to_the_bit() {
        // Formations' configurations, cocircular ones included (every robot on one circle, within
        // rounding: the slack decides there), teams of 65 to 1000.
        let mut rng = ChaCha8Rng::seed_from_u64(29);
        let mut kept = SecShuffle::new(0x5EC);
        for (_, points) in layouts(&mut rng) {
            let reference = smallest_enclosing_circle_by_contains(&points, 0x5EC);
            assert_eq!(bits(&smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(0x5EC)).unwrap()), bits(&reference));
            assert_eq!(bits(&kept.smallest_enclosing_circle(&points).unwrap()), bits(&reference), "{} points", points.len());
        }
    }

    #[test]
    fn large_teams_cells_are_those_of_every_bisector_to_the_bit() {
        // The layouts of the clockwise-order tests (rays, sub-tolerance clusters, points at the
        // centre), teams of 65 to 1000.
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        for (_, points) in layouts(&mut rng) {
            let sec = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
            for i in (0..points.len()).step_by(1 + points.len() / 150) {
                assert_eq!(
                    voronoi_cell(&points, i, &sec).unwrap(),
                    voronoi_cell_clipping_every_bisector(&points, i, &sec),
                    "{} points, cell {i}",
                    points.len()
                );
            }
        }
    }

    proptest! {
        #[test]
        fn clockwise_neighbours_match_the_full_order(
            angles in prop::collection::vec((0u32..500, -3i32..=3, 0.2..1.0f64), 65..160),
            cx in -3.0..3.0f64,
            cy in -3.0..3.0f64,
        ) {
            // Directions on a grid of 500 with offsets of a fraction of the tolerance: rays with
            // several points, runs cut by the tolerance, and runs across angle 0.
            let center = pt(cx, cy);
            let points: Vec<Point> = angles
                .iter()
                .map(|&(step, offset, r)| {
                    let angle = TAU * f64::from(step) / 500.0 + f64::from(offset) * 0.4 * ANGLE_TOLERANCE_RAD;
                    center + Vector::new(r * angle.cos(), r * angle.sin())
                })
                .collect();
            let order = clockwise_order(&center, &points);
            for me in 0..points.len() {
                prop_assert_eq!(clockwise_neighbours(&center, &points, me, 2), neighbours_from_full_order(&order, me, 2));
            }
        }

        #[test]
        fn cells_of_formation_layouts_are_those_of_every_bisector_to_the_bit(kind in 0u8..5, n in 2usize..500, seed in 0u64..1_000_000) {
            let points = formation_layout(kind, n, seed);
            let sec = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
            for i in (0..n).step_by(1 + n / 60) {
                prop_assert_eq!(voronoi_cell(&points, i, &sec).unwrap(), voronoi_cell_clipping_every_bisector(&points, i, &sec));
            }
        }

        #[test]
        fn kept_shuffle_gives_the_same_sec_to_the_bit(kind in 0u8..5, n in 1usize..400, seed in 0u64..1_000_000, looks in 1usize..4) {
            // One robot's looks at views of changing size and content, as a team that loses robots.
            let mut kept = SecShuffle::new(seed);
            for look in 0..looks {
                let points = formation_layout(kind, n.saturating_sub(look * 7).max(1), seed + look as u64);
                let reference = smallest_enclosing_circle_by_contains(&points, seed);
                let fresh = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
                let circle = kept.smallest_enclosing_circle(&points).unwrap();
                prop_assert_eq!(bits(&fresh), bits(&reference));
                prop_assert_eq!(bits(&circle), bits(&reference));
            }
            prop_assert_eq!(kept.smallest_enclosing_circle(&[]), Err(GeometryError::NoPoints));
            prop_assert_eq!(kept.smallest_enclosing_circle(&[pt(f64::NAN, 0.0)]), Err(GeometryError::NonFinitePoint { index: 0 }));
        }

        #[test]
        fn voronoi_skip_is_exact(points in distinct_point_sets()) {
            let sec = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
            for i in 0..points.len() {
                prop_assert_eq!(voronoi_cell(&points, i, &sec).unwrap(), voronoi_cell_clipping_every_bisector(&points, i, &sec));
            }
        }

        #[test]
        fn sec_matches_brute_force(points in point_sets(), seed in any::<u64>()) {
            let circle = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
            let expected = brute_force_sec(&points);
            let scale = configuration_scale(&points, &expected);
            prop_assert!(close(circle.radius, expected.radius, 1e-9 * scale), "{circle:?} vs {expected:?}");
            prop_assert!(points_close(&circle.center, &expected.center, 1e-6 * scale), "{circle:?} vs {expected:?}");
            for p in &points {
                prop_assert!(circle.contains(p, 1e-9), "{p:?} outside {circle:?}");
            }
        }

        #[test]
        fn sec_and_clockwise_order_commute_with_frames(points in point_sets(), frame in frames(), seed in any::<u64>()) {
            let local: Vec<Point> = points.iter().map(|p| frame.to_local(p)).collect();
            let global_sec = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
            let local_sec = smallest_enclosing_circle(&local, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
            let mapped = frame.circle_to_global(&local_sec);
            let scale = configuration_scale(&points, &global_sec).max(frame.origin().coords.amax());
            prop_assert!(close(mapped.radius, global_sec.radius, 1e-9 * scale), "{mapped:?} vs {global_sec:?}");
            prop_assert!(points_close(&mapped.center, &global_sec.center, 1e-6 * scale), "{mapped:?} vs {global_sec:?}");

            // Clockwise order is the same cycle in both frames, for robots at distinct angles.
            let center = global_sec.center;
            let mut angles: Vec<f64> = points.iter().map(|p| angle_around(&center, p)).collect();
            angles.sort_by(f64::total_cmp);
            let separated = angles.windows(2).all(|w| w[1] - w[0] > 1e-6)
                && angles.len() > 1
                && angles.first().zip(angles.last()).is_some_and(|(first, last)| first + TAU - last > 1e-6)
                && points.iter().all(|p| distance(p, &center) > 1e-6 * scale);
            if separated {
                let global_order = clockwise_order(&center, &points);
                let local_order = clockwise_order(&frame.to_local(&center), &local);
                let shift = local_order.iter().position(|&i| i == global_order[0]).unwrap();
                let rotated: Vec<usize> = local_order[shift..].iter().chain(&local_order[..shift]).copied().collect();
                prop_assert_eq!(rotated, global_order);
            }
        }

        #[test]
        fn voronoi_cells_partition_the_square(points in distinct_point_sets()) {
            let bound = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(0)).unwrap();
            let half_side = VORONOI_BOUND_FACTOR * bound.radius;
            let cells: Vec<Vec<Point>> = (0..points.len()).map(|i| voronoi_cell(&points, i, &bound).unwrap()).collect();
            let area: f64 = cells.iter().map(|cell| polygon_area(cell)).sum();
            if half_side > 0.0 {
                prop_assert!(close(area, 4.0 * half_side * half_side, 1e-9 * half_side * half_side));
            }
            for (i, cell) in cells.iter().enumerate() {
                prop_assert!(polygon_area(cell) >= 0.0, "cell {i} is not counter-clockwise");
                for v in cell {
                    let own = distance(v, &points[i]);
                    prop_assert!(points.iter().all(|q| own <= distance(v, q) + 1e-9 * half_side));
                }
            }
            // Sampled points fall in the cell of their nearest generator.
            let mut sampler = ChaCha8Rng::seed_from_u64(5);
            for _ in 0..50 {
                let q = bound.center + Vector::new(sampler.random_range(-1.0..1.0), sampler.random_range(-1.0..1.0)) * half_side;
                let nearest = (0..points.len()).min_by(|&a, &b| distance(&q, &points[a]).total_cmp(&distance(&q, &points[b]))).unwrap();
                prop_assert!(cell_contains(&cells[nearest], &q, 1e-9 * half_side.max(1.0)));
            }
        }

        #[test]
        fn arc_target_is_the_nearest_point_of_the_arc(points in distinct_point_sets()) {
            let circle = smallest_enclosing_circle(&points, &mut ChaCha8Rng::seed_from_u64(0)).unwrap();
            if circle.radius <= 1e-3 {
                return Ok(());
            }
            for (i, p) in points.iter().enumerate() {
                let cell = voronoi_cell(&points, i, &circle).unwrap();
                let samples: Vec<Point> = (0..4096)
                    .map(|k| circle.point_at_angle(k as f64 * TAU / 4096.0))
                    .filter(|q| cell_contains(&cell, q, 1e-9 * circle.radius))
                    .collect();
                match cell_arc_target(&cell, &circle, p) {
                    Some(target) => {
                        prop_assert!(circle.on_circumference(&target, 1e-9));
                        prop_assert!(cell_contains(&cell, &target, 1e-8 * circle.radius));
                        let best = samples.iter().map(|q| distance(q, p)).fold(f64::INFINITY, f64::min);
                        prop_assert!(distance(&target, p) <= best + 1e-9 * circle.radius);
                    }
                    None => prop_assert!(samples.is_empty(), "cell {i} meets the circle but no target"),
                }
            }
        }
    }
}
