//! The sim-to-real gate for a formation (thesis chapter 3) whose `[[nodes]]` give some robots an
//! e-puck body: the mission is simulated exactly as `orchestrator simulate` runs it, the e-pucks
//! as ordinary bodies of the floor, and the simulated run is held to what real robots can do.
//! It reads the trajectory (the true positions the simulated host records at the start and at
//! every change of the configuration, what formation.svg draws) and, for collisions, the closest
//! approach of every pair with a real body over every physics step, which the simulated host
//! keeps for the bodies it is told to watch ([`sim_host::formation::ApproachWatch`]):
//!
//! - **collisions**: two real bodies whose centres come closer than their footprints (an e-puck
//!   is [`EPUCK_DIAMETER_M`] across) plus [`CLEARANCE_M`] at any physics step are refused. The
//!   simulated floor resolves contacts by pushing the bodies apart, so a collision shows as two
//!   bodies in contact, never overlapping; a real e-puck drives blind to its goal and would hit
//!   the other. A real body against a simulated one is reported, not refused: nothing physical
//!   meets (the simulated body exists only in the world), though the world then pushes the real
//!   robot's body away from where its odometry says it is;
//! - **the arena**: with `[formation] arena = [xmin, ymin, xmax, ymax]` (metres, world frame)
//!   every recorded position of a real body must keep its footprint inside; without it the
//!   footprints' bounding box is reported, for comparison with the lab's floor;
//! - **actuator limits**: wheel commands are clamped to the firmware's ±1000 steps/s, so they
//!   cannot be exceeded: reported. The floor drives bodies at up to
//!   [`world::floor::BodySpec::max_wheel_speed_mps`] (0.130 m/s), within 1 % of the e-puck's
//!   0.129 m/s, so between two recorded instants a body's average speed (a lower bound on its
//!   top speed over that interval) is reported, and refused only above the floor's own limit,
//!   which no wheel can give. Every move must fit the robot's `move_limit_ms` under the bridge's
//!   controller ([`bridge::controller::ControllerConfig::move_time_bound`] for the move's
//!   length), and the robot's driving at its top speed must fit the live run's wall-clock
//!   `timeout_s`. The trajectory's times are world seconds: a real e-puck drives in real time,
//!   so the world's `speedup` only stretches its moves on the world's clock (reported);
//! - **the nodes' own tolerance**: a given `node_angle_tolerance_rad` under
//!   [`epuck_node_tolerance_floor`] would have the e-puck's node command corrections that end
//!   without moving, for ever; the simulated bodies place themselves within 0.5 mm and do not show
//!   it, so it is refused by the rule itself;
//! - **convergence**: the simulated mission must converge within its caps.
//!
//! What it is not: a continuous collision test. Bodies are compared after every physics step
//! (20 ms; at the e-puck's top speed two bodies close by 5 mm in that time), and the floor's
//! contact resolution runs inside a step, so a contact shows as bodies in contact at the step's
//! end; one made and undone within a single step is not seen.

use std::collections::BTreeMap;

use bridge::controller::{ControllerConfig, FORMATION_ARRIVAL_TOLERANCE_M};
use coord::coverage::Rank;
use coord::formation::geometry::{distance, Point};
use coord::formation::node::RobotId;
use sim_host::formation::{Approach, ApproachWatch, FormationEnd, FormationRun};

use super::{Findings, EPUCK_DIAMETER_M};
use crate::config::BodyFile;
use crate::formation::config::{epuck_node_tolerance_floor, FormationResolved};

/// The room two real bodies need beyond touching: each real robot stops within
/// [`FORMATION_ARRIVAL_TOLERANCE_M`] of where its simulated body stopped, so two bodies closer
/// than a diameter plus twice that may touch in the real run.
pub const CLEARANCE_M: f64 = 2.0 * FORMATION_ARRIVAL_TOLERANCE_M;

/// A real body in the team and the limits its `body` gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealBody {
    /// Its robot.
    pub robot: RobotId,
    /// The bridge's control period, milliseconds.
    pub control_ms: u64,
    /// A move not finished within this many milliseconds fails the robot.
    pub move_limit_ms: u64,
}

/// What the run as a whole holds the real bodies to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunLimits {
    /// The lab's floor, `[xmin, ymin, xmax, ymax]` metres, if given.
    pub arena: Option<[f64; 4]>,
    /// The live run's wall-clock limit, seconds.
    pub timeout_s: u64,
    /// World seconds per wall-clock second of the live run.
    pub speedup: f64,
    /// The simulated run's activation cap.
    pub max_activations: u64,
    /// The simulated run's world-time cap, seconds.
    pub max_time_s: f64,
}

/// Checks a formation config: simulates it (as `orchestrator simulate` does) and judges the run.
/// A config that cannot be simulated (overlapping starts, ...) is refused with the simulator's
/// reason, after its real bodies' starts are judged for collisions.
pub fn check_formation(resolved: &FormationResolved) -> Findings {
    let mut findings = Findings::default();
    let real = real_bodies(resolved);
    let limits = RunLimits {
        arena: resolved.arena,
        timeout_s: resolved.timeout_s,
        speedup: resolved.speedup,
        max_activations: resolved.max_activations,
        max_time_s: resolved.max_time_s,
    };
    judge_node_tolerance(resolved, &real, &mut findings);
    // The check writes nothing: no frames either.
    let quiet = FormationResolved { save_frames: None, ..resolved.clone() };
    match crate::formation::simulate(&quiet, true) {
        Ok((_, run)) => judge_run(&real, &limits, &run, &mut findings),
        Err(error) => {
            let mut starts = ApproachWatch::new(&real.iter().map(|body| body.robot).collect::<Vec<_>>());
            starts.observe(0.0, &resolved.starts());
            judge_collisions(&real, &starts.approaches(), "the start", &mut findings);
            // The chain without the links that only repeat the one before (a source whose text
            // its wrapper already shows).
            let mut reasons: Vec<String> = Vec::new();
            for cause in error.chain() {
                let text = cause.to_string();
                if !reasons.last().is_some_and(|last| last.contains(&text)) {
                    reasons.push(text);
                }
            }
            findings.refused.push(format!("the formation cannot be simulated: {}", reasons.join(": ")));
        }
    }
    findings
}

/// The e-puck bodies of `resolved`, with their controller settings' defaults filled in.
fn real_bodies(resolved: &FormationResolved) -> Vec<RealBody> {
    let mut real: Vec<RealBody> = resolved
        .bodies
        .iter()
        .filter_map(|(rank, body)| match body {
            BodyFile::Epuck { control_ms, move_limit_ms, .. } => {
                Some(RealBody { robot: Rank(*rank), control_ms: control_ms.unwrap_or(20), move_limit_ms: move_limit_ms.unwrap_or(30_000) })
            }
            BodyFile::World | BodyFile::Bridge { .. } => None,
        })
        .collect();
    real.sort_by_key(|body| body.robot);
    real
}

/// `robot 1`, or `robots 1, 3`, and the possessive that goes with it.
fn names(real: &[RealBody]) -> (String, &'static str) {
    let ranks: Vec<String> = real.iter().map(|body| body.robot.0.to_string()).collect();
    match ranks.as_slice() {
        [one] => (format!("robot {one}"), "its"),
        _ => (format!("robots {}", ranks.join(", ")), "their"),
    }
}

/// The nodes' own tolerance against what an e-puck can place itself to (docs/bridge.md, "The
/// nodes' own tolerance").
fn judge_node_tolerance(resolved: &FormationResolved, real: &[RealBody], findings: &mut Findings) {
    if real.is_empty() {
        return;
    }
    let floor = epuck_node_tolerance_floor(resolved.diameter_m);
    let given = resolved.node_angle_tolerance_rad;
    let radius_m = resolved.diameter_m / 2.0;
    if given < floor * (1.0 - 1e-9) {
        findings.refused.push(format!(
            "{}: node_angle_tolerance_rad = {given} is {:.2} mm on the {radius_m} m circle, less than twice an e-puck's {} mm arrival tolerance ({floor:.4} rad): {} node would command corrections that end without moving, for ever (the simulated bodies stop within 0.5 mm and do not show it)",
            names(real).0,
            given * radius_m * 1000.0,
            FORMATION_ARRIVAL_TOLERANCE_M * 1000.0,
            names(real).1,
        ));
    } else {
        findings.notes.push(format!(
            "the nodes' tolerance ({given:.4} rad, {:.2} mm on the {radius_m} m circle) is at least twice an e-puck's arrival tolerance",
            given * radius_m * 1000.0
        ));
    }
}

/// Every recorded instant of `trajectory` with every robot on the floor then: a record that
/// holds only the robots that moved (the simulated host's `record_changes_only`) is completed
/// with the others' last positions; a removed robot leaves at its removal.
pub fn instants(trajectory: &[(f64, Vec<(RobotId, Point)>)], removed: &[(RobotId, f64)]) -> Vec<(f64, BTreeMap<RobotId, Point>)> {
    let mut now: BTreeMap<RobotId, Point> = BTreeMap::new();
    let mut out = Vec::with_capacity(trajectory.len());
    for (t_s, positions) in trajectory {
        now.extend(positions.iter().copied());
        for (robot, removed_s) in removed {
            if removed_s <= t_s && !positions.iter().any(|(id, _)| id == robot) {
                now.remove(robot);
            }
        }
        out.push((*t_s, now.clone()));
    }
    out
}

/// Judges a simulated run: collisions, the arena, speeds, moves and convergence.
pub fn judge_run(real: &[RealBody], limits: &RunLimits, run: &FormationRun, findings: &mut Findings) {
    let instants = instants(&run.trajectory, &run.removed);
    if !real.is_empty() {
        judge_collisions(real, &run.closest_approaches, "every physics step of the simulated run", findings);
        judge_arena(real, limits.arena, &instants, findings);
        judge_speeds(real, &instants, findings);
        judge_moves(real, limits, run, &instants, findings);
        findings.notes.push("wheel commands are clamped to ±1000 steps/s (0.129 m/s): they cannot exceed the firmware's limit".into());
        if limits.speedup != 1.0 {
            findings.notes.push(format!(
                "the world runs at speed-up {}: a real e-puck drives in real time, so its moves take {} times longer on the world's clock than in the simulated run (the algorithm waits for its arrival); set [formation] speedup = 1 for real robots, or give an emulator --speedup {}",
                limits.speedup, limits.speedup, limits.speedup
            ));
        }
    }
    let activations: u64 = run.activations.values().sum();
    if run.end == FormationEnd::Converged {
        findings
            .notes
            .push(format!("the formation converges when simulated, after {:.1} s of world time and {activations} activations", run.time_s));
    } else {
        let end = match run.end {
            FormationEnd::Converged => "converged",
            FormationEnd::MaxActivations => "reaching max_activations",
            FormationEnd::Timeout => "reaching max_time_s",
            FormationEnd::Stalled => "stalling (nothing left to happen)",
        };
        findings.refused.push(format!(
            "the formation does not converge when simulated: it ended by {end} after {:.1} s of world time and {activations} activations (caps: max_activations = {}, max_time_s = {})",
            run.time_s, limits.max_activations, limits.max_time_s
        ));
    }
}

/// `approaches` are the closest approaches `over` some instants (`"every physics step of the
/// simulated run"`, or `"the start"` of a run that cannot be simulated).
fn judge_collisions(real: &[RealBody], approaches: &[Approach], over: &str, findings: &mut Findings) {
    let is_real = |robot: &RobotId| real.iter().any(|body| body.robot == *robot);
    let needed = EPUCK_DIAMETER_M + CLEARANCE_M;
    let mut real_pairs = 0;
    let mut closest_real: Option<&Approach> = None;
    for approach in approaches {
        let both_real = is_real(&approach.a) && is_real(&approach.b);
        if both_real && closest_real.is_none_or(|closest| approach.distance_m < closest.distance_m) {
            closest_real = Some(approach);
        }
        if approach.distance_m >= needed {
            continue;
        }
        let detail = format!(
            "their centres come {:.4} m apart at {:.2} s (the closest over {over}), less than an e-puck's {EPUCK_DIAMETER_M} m plus {:.0} mm of clearance",
            approach.distance_m,
            approach.at_s,
            CLEARANCE_M * 1000.0
        );
        if both_real {
            real_pairs += 1;
            findings.refused.push(format!("robots {} and {} (both real) would collide: {detail}", approach.a.0, approach.b.0));
        } else {
            let (real_one, simulated) = if is_real(&approach.a) { (approach.a, approach.b) } else { (approach.b, approach.a) };
            findings.notes.push(format!(
                "robot {} (real) touches robot {} (simulated): {detail}; nothing physical meets, but the world pushes the real robot's body from where its odometry puts it",
                real_one.0, simulated.0
            ));
        }
    }
    if let (0, Some(closest)) = (real_pairs, closest_real) {
        findings.notes.push(format!(
            "no two real bodies come within {EPUCK_DIAMETER_M} m + {:.0} mm of each other over {over} (the closest: robots {} and {}, {:.3} m apart at {:.2} s)",
            CLEARANCE_M * 1000.0,
            closest.a.0,
            closest.b.0,
            closest.distance_m,
            closest.at_s
        ));
    }
}

fn judge_arena(real: &[RealBody], arena: Option<[f64; 4]>, instants: &[(f64, BTreeMap<RobotId, Point>)], findings: &mut Findings) {
    let radius = EPUCK_DIAMETER_M / 2.0;
    let Some([xmin, ymin, xmax, ymax]) = arena else {
        let mut bounds: Option<[f64; 4]> = None;
        for (_, positions) in instants {
            for body in real {
                let Some(p) = positions.get(&body.robot) else { continue };
                let [x0, y0, x1, y1] = bounds.get_or_insert([p.x, p.y, p.x, p.y]);
                *x0 = x0.min(p.x);
                *y0 = y0.min(p.y);
                *x1 = x1.max(p.x);
                *y1 = y1.max(p.y);
            }
        }
        if let Some([x0, y0, x1, y1]) = bounds {
            findings.notes.push(format!(
                "{}: {} footprints stay within x {:.3}..{:.3} m, y {:.3}..{:.3} m of the world frame; no arena given (set [formation] arena = [xmin, ymin, xmax, ymax] to hold real bodies to the lab's floor)",
                names(real).0,
                names(real).1,
                x0 - radius,
                x1 + radius,
                y0 - radius,
                y1 + radius
            ));
        }
        return;
    };
    let arena_text = format!("[{xmin}, {ymin}, {xmax}, {ymax}]");
    for body in real {
        // How far the centre is beyond the arena shrunk by the radius.
        let beyond = |p: &Point| {
            [xmin + radius - p.x, p.x - (xmax - radius), ymin + radius - p.y, p.y - (ymax - radius)].into_iter().fold(0.0_f64, f64::max)
        };
        let outside: Vec<(f64, Point, f64)> = instants
            .iter()
            .filter_map(|(t_s, positions)| positions.get(&body.robot).map(|p| (*t_s, *p, beyond(p))))
            .filter(|(_, _, by)| *by > 0.0)
            .collect();
        match outside.first() {
            None => findings.notes.push(format!("robot {}: its footprint stays inside the arena {arena_text} m", body.robot.0)),
            Some((t_s, p, by)) => {
                let worst = outside.iter().map(|(_, _, by)| *by).fold(0.0_f64, f64::max);
                findings.refused.push(format!(
                    "robot {} leaves the arena {arena_text} m: at {t_s:.2} s its centre is at ({:.3}, {:.3}), {by:.3} m beyond the arena less its {radius} m radius (at most {worst:.3} m, at {} of {} recorded instants)",
                    body.robot.0,
                    p.x,
                    p.y,
                    outside.len(),
                    instants.len()
                ));
            }
        }
    }
}

fn judge_speeds(real: &[RealBody], instants: &[(f64, BTreeMap<RobotId, Point>)], findings: &mut Findings) {
    let epuck_mps = ControllerConfig::formation().top_speed_mps();
    let floor_mps = world::floor::BodySpec::default().max_wheel_speed_mps;
    for body in real {
        let track: Vec<(f64, Point)> =
            instants.iter().filter_map(|(t_s, positions)| positions.get(&body.robot).map(|p| (*t_s, *p))).collect();
        // The fastest average speed between two recorded instants of distinct times.
        let fastest = track
            .windows(2)
            .filter(|pair| pair[1].0 > pair[0].0)
            .map(|pair| (pair[0].0, pair[1].0, distance(&pair[0].1, &pair[1].1)))
            .max_by(|a, b| (a.2 / (a.1 - a.0)).total_cmp(&(b.2 / (b.1 - b.0))));
        let Some((from_s, to_s, metres)) = fastest else { continue };
        let speed = metres / (to_s - from_s);
        let between = format!("between {from_s:.2} s and {to_s:.2} s of world time it covers {metres:.3} m, {speed:.3} m/s on average");
        if speed > floor_mps * (1.0 + 1e-9) {
            findings.refused.push(format!(
                "robot {}: {between}, faster than the floor's wheels drive ({floor_mps} m/s) and an e-puck's top speed ({epuck_mps:.3} m/s): its simulated body was moved by something other than its wheels",
                body.robot.0
            ));
        } else {
            let against = if speed > epuck_mps {
                format!("above an e-puck's {epuck_mps:.3} m/s but within the floor's {floor_mps} m/s: a real e-puck takes up to 1 % longer there")
            } else {
                format!("within an e-puck's {epuck_mps:.3} m/s")
            };
            findings.notes.push(format!("robot {}: its fastest stretch: {between}, {against}", body.robot.0));
        }
    }
}

/// The last recorded position of `robot` at or before `t_s`.
fn position_at(instants: &[(f64, BTreeMap<RobotId, Point>)], robot: RobotId, t_s: f64) -> Option<Point> {
    let upto = instants.partition_point(|(t, _)| *t <= t_s);
    instants[..upto].iter().rev().find_map(|(_, positions)| positions.get(&robot).copied())
}

fn judge_moves(
    real: &[RealBody],
    limits: &RunLimits,
    run: &FormationRun,
    instants: &[(f64, BTreeMap<RobotId, Point>)],
    findings: &mut Findings,
) {
    let controller = ControllerConfig::formation();
    let top_mps = controller.top_speed_mps();
    for body in real {
        // Each move of the robot: from where it rested when it looked to where it arrived, both
        // recorded (an arrival changes the configuration, so it is an instant of the trajectory).
        let moves: Vec<(f64, f64)> = run
            .spans
            .iter()
            .filter(|span| span.robot == body.robot && span.moved)
            .filter_map(|span| {
                let end_s = span.end_s?;
                let from = position_at(instants, body.robot, span.start_s)?;
                let to = position_at(instants, body.robot, end_s)?;
                Some((span.start_s, distance(&from, &to)))
            })
            .collect();
        let period = std::time::Duration::from_millis(body.control_ms);
        let limit_s = body.move_limit_ms as f64 / 1000.0;
        let mut over = moves.iter().map(|(t_s, metres)| (*t_s, *metres, controller.move_time_bound(*metres, period).as_secs_f64()));
        if let Some((t_s, metres, bound_s)) = over.find(|(_, _, bound_s)| *bound_s > limit_s) {
            findings.refused.push(format!(
                "robot {}: its move at {t_s:.2} s covers {metres:.3} m, which may take {bound_s:.1} s, more than its move limit of {limit_s} s (move_limit_ms)",
                body.robot.0
            ));
        }
        let total_m: f64 = moves.iter().map(|(_, metres)| metres).sum();
        let longest_m = moves.iter().map(|(_, metres)| *metres).fold(0.0_f64, f64::max);
        let driving_s = total_m / top_mps;
        if driving_s > limits.timeout_s as f64 {
            findings.refused.push(format!(
                "robot {}: it drives {total_m:.2} m in the simulated run, at least {driving_s:.0} s at an e-puck's top speed, more than the live run's wall-clock limit of {} s (timeout_s)",
                body.robot.0, limits.timeout_s
            ));
        }
        findings.notes.push(format!(
            "robot {}: {} moves in the simulated run, {total_m:.3} m in all, the longest {longest_m:.3} m (at most {:.1} s, move limit {limit_s} s); at least {driving_s:.1} s of driving at the top speed (timeout_s {})",
            body.robot.0,
            moves.len(),
            controller.move_time_bound(longest_m, period).as_secs_f64(),
            limits.timeout_s
        ));
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use sim_host::formation::ActivationSpan;

    fn epuck(rank: u16) -> RealBody {
        RealBody { robot: Rank(rank), control_ms: 20, move_limit_ms: 30_000 }
    }

    fn limits() -> RunLimits {
        RunLimits { arena: None, timeout_s: 300, speedup: 1.0, max_activations: 100_000, max_time_s: 20_000.0 }
    }

    /// A hand-made run: `trajectory` as recorded, one moving span per robot between two
    /// instants when `moves` names them.
    fn run(end: FormationEnd, trajectory: Vec<(f64, Vec<(RobotId, Point)>)>, spans: Vec<ActivationSpan>) -> FormationRun {
        let time_s = trajectory.last().map(|(t, _)| *t).unwrap_or(0.0);
        // Every robot is watched, as if it were real; the check judges the pairs it is given.
        let mut watch = ApproachWatch::new(&(0..4).map(Rank).collect::<Vec<_>>());
        for (t_s, positions) in instants(&trajectory, &[]) {
            watch.observe(t_s, &positions.into_iter().collect::<Vec<_>>());
        }
        FormationRun {
            end,
            activations: spans.iter().fold(BTreeMap::new(), |mut counts, span| {
                *counts.entry(span.robot).or_insert(0) += 1;
                counts
            }),
            time_s,
            first_converged_s: None,
            check: None,
            final_positions: trajectory.last().map(|(_, p)| p.clone()).unwrap_or_default(),
            trajectory,
            spans,
            removed: Vec::new(),
            camera: None,
            closest_approaches: watch.approaches(),
        }
    }

    fn at(id: u16, x: f64, y: f64) -> (RobotId, Point) {
        (Rank(id), Point::new(x, y))
    }

    fn span(id: u16, start_s: f64, end_s: f64) -> ActivationSpan {
        ActivationSpan { robot: Rank(id), start_s, end_s: Some(end_s), moved: true }
    }

    fn judged(real: &[RealBody], limits: &RunLimits, run: &FormationRun) -> Findings {
        let mut findings = Findings::default();
        judge_run(real, limits, run, &mut findings);
        findings
    }

    #[test]
    fn a_sound_run_passes_and_reports_the_footprints_box_without_an_arena() {
        // Robot 1 (real) drives 0.2 m in 2 s while robot 0 and 2 rest far away.
        let trajectory = vec![
            (0.0, vec![at(0, 0.0, 0.0), at(1, 0.5, 0.0), at(2, -0.5, 0.0)]),
            (2.0, vec![at(0, 0.0, 0.0), at(1, 0.5, 0.2), at(2, -0.5, 0.0)]),
        ];
        let findings = judged(&[epuck(1)], &limits(), &run(FormationEnd::Converged, trajectory, vec![span(1, 0.0, 2.0)]));
        assert!(findings.refused.is_empty(), "{findings:?}");
        let notes = findings.notes.join("\n");
        assert!(notes.contains("x 0.465..0.535 m, y -0.035..0.235 m"), "{notes}");
        assert!(notes.contains("1 moves in the simulated run, 0.200 m in all"), "{notes}");
        assert!(notes.contains("0.100 m/s on average"), "{notes}");
        assert!(notes.contains("converges when simulated"), "{notes}");
    }

    #[test]
    fn two_real_bodies_driven_into_contact_are_refused_naming_both_and_the_time() {
        // Robots 1 and 2 end touching (as the floor leaves bodies it pushed apart); robot 0 is
        // simulated and touches robot 1 at the start.
        let trajectory = vec![
            (0.0, vec![at(0, 0.0, 0.0), at(1, 0.07, 0.0), at(2, 0.5, 0.0)]),
            (2.0, vec![at(1, 0.2, 0.0)]),
            (4.0, vec![at(2, 0.27, 0.0)]),
        ];
        let findings = judged(&[epuck(1), epuck(2)], &limits(), &run(FormationEnd::Converged, trajectory, Vec::new()));
        let refused = findings.refused.join("\n");
        assert_eq!(findings.refused.len(), 1, "{refused}");
        assert!(refused.contains("robots 1 and 2 (both real) would collide: their centres come 0.0700 m apart at 4.00 s"), "{refused}");
        let notes = findings.notes.join("\n");
        assert!(notes.contains("robot 1 (real) touches robot 0 (simulated): their centres come 0.0700 m apart at 0.00 s"), "{notes}");
    }

    #[test]
    fn a_real_body_beyond_the_arena_less_its_radius_is_refused_and_one_inside_passes() {
        let trajectory = vec![(0.0, vec![at(0, 0.0, 0.0), at(1, 0.5, 0.0)]), (5.0, vec![at(1, 0.95, 0.0)])];
        let spans = vec![span(1, 0.0, 5.0)];
        let small = RunLimits { arena: Some([-1.0, -1.0, 0.9, 1.0]), ..limits() };
        let findings = judged(&[epuck(1)], &small, &run(FormationEnd::Converged, trajectory.clone(), spans.clone()));
        let refused = findings.refused.join("\n");
        assert!(
            refused.contains("robot 1 leaves the arena [-1, -1, 0.9, 1] m: at 5.00 s its centre is at (0.950, 0.000), 0.085 m beyond"),
            "{refused}"
        );
        let roomy = RunLimits { arena: Some([-1.0, -1.0, 1.0, 1.0]), ..limits() };
        let findings = judged(&[epuck(1)], &roomy, &run(FormationEnd::Converged, trajectory, spans));
        assert!(findings.refused.is_empty(), "{findings:?}");
        assert!(findings.notes.join("\n").contains("stays inside the arena"), "{findings:?}");
    }

    #[test]
    fn a_body_faster_than_wheels_a_move_beyond_its_limit_and_a_long_drive_are_refused() {
        // 1 m in 1 s: no wheel of the floor does that.
        let trajectory = vec![(0.0, vec![at(0, 0.0, 0.0), at(1, 0.5, 0.0)]), (1.0, vec![at(1, 1.5, 0.0)])];
        let short = RealBody { move_limit_ms: 5_000, ..epuck(1) };
        let hurried = RunLimits { timeout_s: 5, ..limits() };
        let findings = judged(&[short], &hurried, &run(FormationEnd::Converged, trajectory, vec![span(1, 0.0, 1.0)]));
        let refused = findings.refused.join("\n");
        assert!(refused.contains("robot 1: between 0.00 s and 1.00 s of world time it covers 1.000 m, 1.000 m/s"), "{refused}");
        assert!(refused.contains("robot 1: its move at 0.00 s covers 1.000 m, which may take"), "{refused}");
        assert!(refused.contains("more than its move limit of 5 s"), "{refused}");
        assert!(refused.contains("at least 8 s at an e-puck's top speed, more than the live run's wall-clock limit of 5 s"), "{refused}");
    }

    #[test]
    fn a_run_that_does_not_converge_is_refused_with_how_it_ended() {
        let trajectory = vec![(0.0, vec![at(0, 0.0, 0.0), at(1, 0.5, 0.0)]), (20.0, vec![at(1, 0.5, 0.1)])];
        let findings = judged(&[epuck(1)], &limits(), &run(FormationEnd::MaxActivations, trajectory, vec![span(1, 19.0, 20.0)]));
        let refused = findings.refused.join("\n");
        assert!(refused.contains("does not converge when simulated: it ended by reaching max_activations after 20.0 s"), "{refused}");
    }

    #[test]
    fn instants_complete_partial_records_and_drop_removed_robots() {
        let trajectory = vec![(0.0, vec![at(0, 0.0, 0.0), at(1, 1.0, 0.0)]), (1.0, vec![at(1, 2.0, 0.0)]), (2.0, vec![at(0, 0.5, 0.0)])];
        let all = instants(&trajectory, &[(Rank(1), 1.5)]);
        assert_eq!(all[1].1.get(&Rank(0)), Some(&Point::new(0.0, 0.0)));
        assert_eq!(all[1].1.get(&Rank(1)), Some(&Point::new(2.0, 0.0)));
        assert_eq!(all[2].1.keys().copied().collect::<Vec<_>>(), vec![Rank(0)]);
    }

    fn resolved(text: &str) -> FormationResolved {
        let flags = crate::config::Overrides { mission: Some("formation".into()), ..Default::default() };
        crate::formation::config::resolve(toml::from_str(text).unwrap(), &flags, std::path::Path::new("."), "o").unwrap()
    }

    const FIVE: &str =
        "robots = 5\nseed = 4\n[formation]\npositions = [[0.5, 0.0], [0.2, 0.45], [-0.45, 0.2], [-0.35, -0.35], [0.15, -0.47]]\n";

    #[test]
    fn a_simulated_formation_with_one_epuck_passes_and_overlapping_epucks_are_refused() {
        let sound = check_formation(&resolved(&format!("{FIVE}[[nodes]]\nrank = 1\nbody = {{ kind = \"epuck\", port = \"p\" }}\n")));
        assert!(sound.refused.is_empty(), "{sound:?}");
        assert!(sound.notes.join("\n").contains("converges when simulated"), "{sound:?}");
        let text = "robots = 3\n[formation]\npositions = [[0.0, 0.0], [0.05, 0.0], [0.3, 0.6]]\n[[nodes]]\nrank = 0\nbody = { kind = \"epuck\", port = \"p\" }\n[[nodes]]\nrank = 1\nbody = { kind = \"epuck\", port = \"q\" }\n";
        let overlapping = check_formation(&resolved(text));
        let refused = overlapping.refused.join("\n");
        assert!(refused.contains("robots 0 and 1 (both real) would collide: their centres come 0.0500 m apart at 0.00 s"), "{refused}");
        assert!(refused.contains("cannot be simulated"), "{refused}");
    }

    #[test]
    fn a_given_node_tolerance_an_epuck_cannot_meet_is_refused_by_name() {
        let text = format!("{FIVE}node_angle_tolerance_rad = 0.001\n[[nodes]]\nrank = 2\nbody = {{ kind = \"epuck\", port = \"p\" }}\n");
        let findings = check_formation(&resolved(&text));
        let refused = findings.refused.join("\n");
        assert!(refused.contains("robot 2: node_angle_tolerance_rad = 0.001 is 0.50 mm on the 0.5 m circle"), "{refused}");
    }
}
