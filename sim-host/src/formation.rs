//! The simulated host of the formation mission (thesis chapter 3): the same
//! [`FormationNode`]s as the live fleet, on the same [`Stage`] (the e-puck floor and its
//! published CSC), in virtual time.
//!
//! Messages take `message_latency_ms`; physics steps every `physics_dt_ms` while any body moves
//! (and not at all while every body rests, when virtual time jumps to the next event). After
//! every change of the published CSC each robot gets a view of it in its own frame
//! ([`coord::formation::placement::robot_frame`]): a [`LocalView::published`], which shares the
//! one published copy and is converted into the robot's frame only when the robot looks (thesis
//! 3.6.2.2: a robot pulls the configuration when it is activated). A publication that changes no
//! position is not handed out at all. A run ends when the true poses are uniform
//! (checked whenever every body is at rest and no activation is under way) or at a cap.
//!
//! Removal (thesis 1.5 (d)): a robot removed at some instant stops existing at once (its node
//! receives nothing more, its body leaves the floor and the CSC), and every surviving node and
//! the clock learn of it `peer_down_after_ms` later: by default one message latency, as the live
//! fleet's supervisor reaps the dead process and sends `PeerDown` at once
//! ([`coord::host::FailureDetector::transport_closed`]; measured live: 0.4-2.4 ms from the kill
//! to the last survivor's reaction, docs/results/benchmarks.md). A larger value models a death no
//! supervisor sees, found by the live nodes' 3 s heartbeat timeout.
//!
//! With [`Localization::Camera`] the robots' views come only from the overhead camera
//! ([`crate::camera`]): at every frame instant `k / fps` of world time at which something can
//! have changed (a body moved or was removed since the last frame, or an arrival waits to be
//! seen) the true poses are rendered (`localizer::render`, frame `k`, so a seed renders the same
//! frames) and decoded (`Localizer::decode`), and the decoded configuration becomes the
//! published CSC every view is built from. Physics is stepped up to the frame instant first, so
//! a frame shows the bodies where they are, mid-move included. Frames of a floor unchanged since
//! the last frame are not rendered: they would show the same scene (for a noisy camera they
//! would differ only by noise, which this host does not model between changes). The rule of
//! `coord::formation::localization` applies: the team starts on frame 0, which must show every
//! robot; an arrival is reported once a frame captured at or after it has been handed out. The
//! age limit never applies here (the simulated camera never stops).

use std::collections::{BTreeMap, BTreeSet};
use std::ops::Bound;

use coord::formation::convergence::{check, Check, Tolerance};
use coord::formation::geometry::{Frame, Point};
use coord::formation::localization::{shows_team, CameraGate, CameraRule, Localization};
use coord::formation::node::{
    formation_clock, formation_robot, FormationAlgorithm, FormationEvent, FormationMessage, FormationNode, FormationPeer, FormationSetup,
    LocalView, PublishedCsc, RobotId,
};
use coord::formation::placement::robot_frame;
use coord::formation::state::StateRule;
use coord::host::{Driver, Effect, FormationFamily, FormationObservation, Input, NodeId};
use coord::time::Millis;
use localizer::{CameraModel, Localizer, MarkerPose};
use world::floor::FloorError;
use world::stage::{Stage, StageEvent};

use crate::camera::{camera_model, configuration_csc, marker_of, CameraError, CameraSettings, CameraStats, Shot};

/// When a robot is removed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RemovalTime {
    /// As soon as the team has first converged.
    AfterConvergence,
    /// At this world time, in seconds (mid-formation, beyond the thesis).
    AtSecond(f64),
}

/// A robot removed during a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Removal {
    /// Who.
    pub robot: RobotId,
    /// When.
    pub when: RemovalTime,
}

/// Everything a simulated formation run needs.
#[derive(Debug, Clone)]
pub struct FormationSimulation {
    /// The algorithm.
    pub algorithm: FormationAlgorithm,
    /// DK's P_r (0 meaning one robot per tick); ignored by the others.
    pub activation_probability: f64,
    /// Start positions in the global frame.
    pub starts: Vec<(RobotId, Point)>,
    /// Seeds the nodes' generators and the robots' frames.
    pub seed: u64,
    /// The angle tolerance of the nodes' own decisions (rad).
    pub node_angle_tolerance_rad: f64,
    /// STATE's `phi_main` (the default is the corrected rule).
    pub state_rule: StateRule,
    /// The convergence test on the true poses.
    pub tolerance: Tolerance,
    /// One-way message delay.
    pub message_latency_ms: u64,
    /// Physics step.
    pub physics_dt_ms: u64,
    /// From a robot's death to its peers' `handle_peer_removed` (the failure detector's delay).
    pub peer_down_after_ms: u64,
    /// Robots removed during the run.
    pub removals: Vec<Removal>,
    /// Stop (not converged) after this many activations in all.
    pub max_activations: u64,
    /// Stop (not converged) after this much world time.
    pub max_time_s: f64,
    /// Keep the true positions at every change of the CSC (for trajectory plots).
    pub record_trajectory: bool,
    /// With `record_trajectory`: keep, at each change, only the robots whose true position
    /// changed since the last record. A robot's path is the same (the plots add a point only
    /// where a robot moved), at a fraction of the memory: a 1000-robot STATE run keeps one
    /// robot's move per arrival instead of 1000 positions. A trace with every robot's position
    /// at every change (`--trace full`) needs the whole record.
    pub record_changes_only: bool,
    /// Where the robots' views come from.
    pub localization: Localization,
    /// The camera, for [`Localization::Camera`].
    pub camera: CameraSettings,
    /// Robots whose closest approach to every other body is kept over every physics step
    /// ([`FormationRun::closest_approaches`]): the real bodies the sim-to-real check judges.
    /// Watching changes nothing in the run.
    pub watch_approaches: Vec<RobotId>,
}

/// The largest default angle tolerance of the nodes (rad).
pub const NODE_ANGLE_TOLERANCE_RAD: f64 = 0.001;

/// The nodes' default angle tolerance for `robots` robots: [`NODE_ANGLE_TOLERANCE_RAD`], or the
/// convergence test's angle tolerance over `robots` when that is smaller.
///
/// Why it shrinks with the team: a robot stops correcting once its own error is within the
/// tolerance, a local rule, while the test is global. Errors just under the tolerance at every
/// robot can add up along the ring into a slow wave of gaps, about `N · tolerance / 2` from the
/// longest to the shortest gap, which with 0.001 rad passes the test's 0.02 rad from 25 robots
/// (seen in the scale experiment: 42 of 135 runs of 25 and 100 robots stalled or ran into the cap).
/// The bound stays above what the floor's 0.5 mm arrival precision does to an angle on the
/// circles such teams need (0.0002 rad for 100 robots is 0.9 mm on a 9 m circle).
pub fn default_node_tolerance(robots: usize, tolerance: &Tolerance) -> f64 {
    NODE_ANGLE_TOLERANCE_RAD.min(tolerance.angle_rad / robots.max(1) as f64)
}

impl FormationSimulation {
    /// A run of `algorithm` from `starts` with the defaults of `orchestrator simulate`: 1 ms
    /// messages, 20 ms physics steps, deaths reported one message later (the supervisor's
    /// signal), the default tolerances, caps of
    /// 100 000 activations and 20 000 world seconds.
    pub fn new(algorithm: FormationAlgorithm, starts: Vec<(RobotId, Point)>) -> Self {
        let node_angle_tolerance_rad = default_node_tolerance(starts.len(), &Tolerance::default());
        FormationSimulation {
            algorithm,
            activation_probability: 0.5,
            starts,
            seed: 1,
            node_angle_tolerance_rad,
            state_rule: StateRule::default(),
            tolerance: Tolerance::default(),
            message_latency_ms: 1,
            physics_dt_ms: 20,
            peer_down_after_ms: 1,
            removals: Vec::new(),
            max_activations: 100_000,
            max_time_s: 20_000.0,
            record_trajectory: false,
            record_changes_only: false,
            localization: Localization::Truth,
            camera: CameraSettings::default(),
            watch_approaches: Vec::new(),
        }
    }
}

/// The closest two bodies' centres came during a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    /// One robot (the smaller id).
    pub a: RobotId,
    /// The other.
    pub b: RobotId,
    /// Their centres' smallest distance, metres.
    pub distance_m: f64,
    /// When, world seconds (the first time, if it was reached again).
    pub at_s: f64,
}

/// Keeps, for every pair of bodies with at least one watched robot among them, their closest
/// approach over the instants it is shown. Memory is one entry per pair, whatever the run's
/// length.
#[derive(Debug, Clone, Default)]
pub struct ApproachWatch {
    watched: BTreeSet<RobotId>,
    closest: BTreeMap<(RobotId, RobotId), Approach>,
}

impl ApproachWatch {
    /// A watch on `robots`.
    pub fn new(robots: &[RobotId]) -> Self {
        ApproachWatch { watched: robots.iter().copied().collect(), closest: BTreeMap::new() }
    }

    /// Whether it watches anyone.
    pub fn is_empty(&self) -> bool {
        self.watched.is_empty()
    }

    /// Takes the bodies' positions at world time `at_s`.
    pub fn observe(&mut self, at_s: f64, positions: &[(RobotId, Point)]) {
        for (id, p) in positions.iter().filter(|(id, _)| self.watched.contains(id)) {
            for (other, q) in positions {
                // A pair of watched robots once, from the smaller id.
                if other == id || (self.watched.contains(other) && other < id) {
                    continue;
                }
                let distance_m = coord::formation::geometry::distance(p, q);
                let (a, b) = ((*id).min(*other), (*id).max(*other));
                let entry = self.closest.entry((a, b)).or_insert(Approach { a, b, distance_m, at_s });
                if distance_m < entry.distance_m {
                    *entry = Approach { a, b, distance_m, at_s };
                }
            }
        }
    }

    /// The closest approach of every pair seen, by pair.
    pub fn approaches(&self) -> Vec<Approach> {
        self.closest.values().copied().collect()
    }
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FormationEnd {
    /// The true poses are uniform (after every removal).
    Converged,
    /// The activation cap.
    MaxActivations,
    /// The world-time cap.
    Timeout,
    /// Nothing left to happen: every node idle, no message in flight, not uniform.
    Stalled,
}

/// One robot's activation cycle, for exclusion checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActivationSpan {
    /// The robot.
    pub robot: RobotId,
    /// When it looked (world seconds).
    pub start_s: f64,
    /// When it ended (`None` if it was still active at the end).
    pub end_s: Option<f64>,
    /// Whether it moved.
    pub moved: bool,
}

/// What a simulated formation run produced.
#[derive(Debug, Clone)]
pub struct FormationRun {
    /// Why it ended.
    pub end: FormationEnd,
    /// Activation cycles per robot (silent ones included), removed robots too.
    pub activations: BTreeMap<RobotId, u64>,
    /// World seconds at the end.
    pub time_s: f64,
    /// World seconds of the first convergence, if any.
    pub first_converged_s: Option<f64>,
    /// The convergence test on the final true poses.
    pub check: Option<Check>,
    /// Final true positions of the robots on the floor.
    pub final_positions: Vec<(RobotId, Point)>,
    /// `(world seconds, true positions)` at the start and after every change of the CSC.
    pub trajectory: Vec<(f64, Vec<(RobotId, Point)>)>,
    /// Every activation cycle, in start order.
    pub spans: Vec<ActivationSpan>,
    /// `(robot, world seconds)` of every removal.
    pub removed: Vec<(RobotId, f64)>,
    /// What the camera did, for a camera run.
    pub camera: Option<CameraStats>,
    /// With [`FormationSimulation::watch_approaches`]: the closest approach of every pair of
    /// bodies with a watched robot, over the start and every physics step.
    pub closest_approaches: Vec<Approach>,
}

impl FormationRun {
    /// Whether it ended converged.
    pub fn converged(&self) -> bool {
        self.end == FormationEnd::Converged
    }

    /// Activations of all robots.
    pub fn total_activations(&self) -> u64 {
        self.activations.values().sum()
    }
}

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum FormationSimError {
    /// The floor refused the starts (two robots at one point, overlapping bodies, ...).
    #[error("invalid start positions: {0}")]
    Starts(#[from] FloorError),
    /// Fewer than two robots.
    #[error("a formation needs at least 2 robots, got {0}")]
    TooFewRobots(usize),
    /// A removal names a robot that is not in the team.
    #[error("a removal names robot {0}, who is not in the team")]
    UnknownRemoval(RobotId),
    /// The camera of a camera run.
    #[error(transparent)]
    Camera(#[from] CameraError),
}

enum Event {
    Deliver { to: FormationPeer, from: FormationPeer, message: FormationMessage },
    PeerRemoved { robot: RobotId },
}

/// A formation node and the host protocol around it.
type Hosted = Driver<FormationFamily, Box<dyn FormationNode>>;

/// The camera of a camera run, and each robot's side of the camera rule.
struct SimCamera {
    model: CameraModel,
    localizer: Localizer,
    period_ms: u64,
    /// The last frame rendered.
    last_sequence: Option<u64>,
    /// A body moved or was removed since the last frame.
    scene_changed: bool,
    gates: BTreeMap<RobotId, CameraGate>,
    stats: CameraStats,
}

impl SimCamera {
    /// The next frame instant to render at, at or after `now_ms`, if something can have changed.
    fn next_frame(&self, now_ms: u64, moving: bool) -> Option<u64> {
        let holds = self.gates.values().any(CameraGate::holds_arrival);
        if !(moving || self.scene_changed || holds || self.last_sequence.is_none()) {
            return None;
        }
        let after_last = self.last_sequence.map_or(0, |k| k + 1);
        let k = now_ms.div_ceil(self.period_ms).max(after_last);
        Some(k * self.period_ms)
    }
}

struct Host {
    robots: BTreeMap<RobotId, Hosted>,
    clock: Option<Hosted>,
    stage: Stage,
    now_ms: u64,
    seq: u64,
    latency_ms: u64,
    queue: BTreeMap<(u64, u64), Event>,
    activations: BTreeMap<RobotId, u64>,
    open_spans: BTreeMap<RobotId, usize>,
    spans: Vec<ActivationSpan>,
    /// Each robot's local frame, drawn once.
    frames: BTreeMap<RobotId, Frame>,
    /// The CSC the robots last got.
    csc: PublishedCsc,
    /// Robots handed an input since their outputs were last drained: the only ones that can have
    /// outputs, so a drain visits them alone instead of every robot (the host's cost per event
    /// would otherwise grow with the team).
    touched: BTreeSet<RobotId>,
    /// Goals the floor refused, per robot: a robot whose target lies off the floor asks again at
    /// every activation, so the warning is logged at the 1st, 2nd, 4th, 8th, ... refusal only
    /// (a fault-search run once wrote gigabytes of it).
    goals_refused: BTreeMap<RobotId, u64>,
    /// Each robot's next wake-up, as it was when the robot was last drained; a wake-up changes
    /// only when the robot takes an input, and every input is followed by a drain.
    wakeups: BTreeMap<RobotId, Millis>,
    /// The sum of `activations`.
    total_activations: u64,
    /// The activation cap ([`FormationSimulation::max_activations`]): draining stops there, so
    /// nodes that keep activating in no virtual time still end the run.
    max_activations: u64,
    /// The camera of a camera run.
    camera: Option<SimCamera>,
}

impl Host {
    /// Robot `id`'s view of the current publication (converted when the robot looks).
    fn view_of(&self, id: RobotId) -> LocalView {
        let frame = self.frames.get(&id).copied().unwrap_or_else(Frame::identity);
        LocalView::published(id, frame, &self.csc)
    }

    /// Hands robot `id` an input (nothing if it is gone).
    fn handle_robot(&mut self, id: RobotId, now: Millis, input: Input<FormationFamily>) {
        if let Some(robot) = self.robots.get_mut(&id) {
            robot.handle(now, input);
            self.touched.insert(id);
        }
    }

    /// The earliest wake-up any node asked for.
    fn next_wakeup(&self) -> Option<Millis> {
        self.wakeups.values().copied().chain(self.clock.iter().filter_map(|c| c.next_wakeup())).min()
    }

    fn schedule(&mut self, at_ms: u64, event: Event) {
        self.seq += 1;
        self.queue.insert((at_ms, self.seq), event);
    }

    fn now_s(&self) -> f64 {
        self.now_ms as f64 / 1000.0
    }

    /// Drains every node's outputs until none has more: in passes over the robots in id order,
    /// then the clock, as long as a pass found something. Only touched robots are visited; a
    /// robot touched during a pass is visited in that pass if its id comes later, else in the
    /// next, which is the order a pass over every robot would take.
    ///
    /// Draining also stops once the activation cap is reached: outputs that keep coming without
    /// the clock advancing (a node that activates again at once, and again) would otherwise never
    /// let the run's loop test its caps.
    fn drain(&mut self) {
        loop {
            if self.total_activations >= self.max_activations {
                return;
            }
            let mut progressed = false;
            let mut cursor: Option<RobotId> = None;
            loop {
                let next = match cursor {
                    None => self.touched.first().copied(),
                    Some(after) => self.touched.range((Bound::Excluded(after), Bound::Unbounded)).next().copied(),
                };
                let Some(id) = next else { break };
                while let Some(output) = self.robots.get_mut(&id).and_then(|r| r.poll_effect()) {
                    progressed = true;
                    self.apply(FormationPeer::Robot(id), output);
                    if self.total_activations >= self.max_activations {
                        return;
                    }
                }
                self.touched.remove(&id);
                match self.robots.get(&id).and_then(|r| r.next_wakeup()) {
                    Some(at) => self.wakeups.insert(id, at),
                    None => self.wakeups.remove(&id),
                };
                cursor = Some(id);
            }
            while let Some(output) = self.clock.as_mut().and_then(|c| c.poll_effect()) {
                progressed = true;
                self.apply(FormationPeer::Central, output);
            }
            if !progressed {
                return;
            }
        }
    }

    fn apply(&mut self, from: FormationPeer, output: Effect<FormationFamily>) {
        let now = self.now_ms;
        match (from, output) {
            (_, Effect::Send { to, message }) => self.schedule(now + self.latency_ms, Event::Deliver { to, from, message }),
            (FormationPeer::Robot(id), Effect::Command(local)) => {
                let goal = self.frames.get(&id).copied().unwrap_or_else(Frame::identity).to_global(&local);
                if self.stage.set_goal(id, goal).is_err() {
                    // A goal off the floor (or not finite): the body stays, and the activation
                    // ends as an arrival where it stands.
                    let refused = self.goals_refused.entry(id).or_default();
                    *refused += 1;
                    if refused.is_power_of_two() {
                        tracing::warn!(robot = id.0, ?goal, refused = *refused, "goal refused by the floor; the body stays");
                    }
                    self.arrive(id);
                }
            }
            (FormationPeer::Robot(id), Effect::Event(FormationEvent::ActivationStarted)) => {
                *self.activations.entry(id).or_default() += 1;
                self.total_activations += 1;
                self.open_spans.insert(id, self.spans.len());
                self.spans.push(ActivationSpan { robot: id, start_s: self.now_s(), end_s: None, moved: false });
            }
            (FormationPeer::Robot(id), Effect::Event(FormationEvent::ActivationEnded { moved })) => {
                if let Some(index) = self.open_spans.remove(&id) {
                    self.spans[index].end_s = Some(self.now_s());
                    self.spans[index].moved = moved;
                }
            }
            (_, Effect::Event(_)) | (FormationPeer::Central, Effect::Command(_)) | (_, Effect::Trapped) => {}
        }
    }

    fn publish(&mut self) {
        if let Some(camera) = self.camera.as_mut() {
            // Views come from frames only; the floor changed, so the next frame is due.
            camera.scene_changed = true;
            return;
        }
        let csc = self.stage.published();
        self.hand_out(csc);
    }

    /// Publishes `csc` (world frame) and hands every robot its view, if any position changed.
    fn hand_out(&mut self, csc: Vec<(RobotId, Point)>) {
        // Nodes keep the last view they got, so an unchanged publication would tell them nothing.
        if !self.csc.update(csc) {
            return;
        }
        let ids: Vec<RobotId> = self.robots.keys().copied().collect();
        for id in ids {
            let view = self.view_of(id);
            self.handle_robot(id, Millis(self.now_ms), Input::Observation(FormationObservation::View(view)));
        }
    }

    /// Robot `id`'s body arrived now: reported at once, or, in a camera run, once a frame
    /// captured at or after now has been handed out.
    fn arrive(&mut self, id: RobotId) {
        let now = self.now_ms;
        if let Some(gate) = self.camera.as_mut().and_then(|c| c.gates.get_mut(&id)) {
            if !gate.handle_arrived(now) {
                return;
            }
        }
        self.handle_robot(id, Millis(now), Input::Observation(FormationObservation::Arrived));
    }

    /// Renders and decodes the frame of this instant and hands out its configuration; then
    /// reports the arrivals it shows. Returns the configuration's CSC.
    fn capture(&mut self, observer: &mut dyn FnMut(&Shot<'_>)) -> Result<Vec<(RobotId, Point)>, CameraError> {
        let now = self.now_ms;
        let Some(camera) = self.camera.as_mut() else { return Ok(Vec::new()) };
        let sequence = now / camera.period_ms;
        let truth: Vec<MarkerPose> = self.stage.floor().csc().iter().map(|pose| marker_of(pose.id, pose.position, pose.heading)).collect();
        let frame =
            localizer::render(&camera.model, &truth, sequence, now * 1_000_000).map_err(|e| CameraError::Localizer(e.to_string()))?;
        let configuration = camera.localizer.decode(&frame).map_err(|e| CameraError::Localizer(e.to_string()))?;
        camera.last_sequence = Some(sequence);
        camera.scene_changed = false;
        camera.stats.add(&truth, &configuration);
        observer(&Shot { frame: &frame, truth: &truth, configuration: &configuration });
        let csc = configuration_csc(&configuration);
        let captured_ms = configuration.capture_time_ns / 1_000_000;
        self.hand_out(csc.clone());
        let released: Vec<RobotId> = match self.camera.as_mut() {
            Some(camera) => camera
                .gates
                .iter_mut()
                .filter_map(|(id, gate)| gate.handle_configuration(Millis(now), captured_ms).then_some(*id))
                .collect(),
            None => Vec::new(),
        };
        for id in released {
            self.handle_robot(id, Millis(now), Input::Observation(FormationObservation::Arrived));
        }
        Ok(csc)
    }

    fn remove(&mut self, robot: RobotId, detection_ms: u64) {
        if self.robots.remove(&robot).is_none() {
            return;
        }
        self.touched.remove(&robot);
        self.wakeups.remove(&robot);
        if let Some(camera) = self.camera.as_mut() {
            camera.gates.remove(&robot);
        }
        let _ = self.stage.remove(robot);
        if let Some(index) = self.open_spans.remove(&robot) {
            self.spans[index].end_s = Some(self.now_s());
        }
        self.publish();
        self.schedule(self.now_ms + detection_ms, Event::PeerRemoved { robot });
    }
}

/// Runs a formation on the simulated host.
///
/// # Errors
/// Invalid starts (see [`FormationSimError`]).
pub fn simulate_formation(setup: &FormationSimulation) -> Result<FormationRun, FormationSimError> {
    simulate_formation_observed(setup, &mut |_| {})
}

/// [`simulate_formation`], showing `observer` every frame of a camera run (to save them).
///
/// # Errors
/// As [`simulate_formation`], and a camera that cannot be set up or does not see the team at
/// the start.
pub fn simulate_formation_observed(
    setup: &FormationSimulation,
    observer: &mut dyn FnMut(&Shot<'_>),
) -> Result<FormationRun, FormationSimError> {
    if setup.starts.len() < 2 {
        return Err(FormationSimError::TooFewRobots(setup.starts.len()));
    }
    let team: Vec<RobotId> = setup.starts.iter().map(|(id, _)| *id).collect();
    if let Some(removal) = setup.removals.iter().find(|r| !team.contains(&r.robot)) {
        return Err(FormationSimError::UnknownRemoval(removal.robot));
    }
    let stage = Stage::new(&setup.starts)?;
    let stage_csc = stage.published();
    let camera = match setup.localization {
        Localization::Truth => None,
        Localization::Camera => {
            let model = camera_model(&setup.camera, &setup.starts, setup.seed)?;
            let localizer =
                Localizer::new(localizer::Calibration::from_camera(&model)).map_err(|e| CameraError::Localizer(e.to_string()))?;
            // The simulated camera never stops, so the age limit is never reached (module docs).
            let rule = CameraRule { max_age_ms: u64::MAX / 4 };
            Some(SimCamera {
                model,
                localizer,
                period_ms: setup.camera.period_ms(),
                last_sequence: None,
                scene_changed: true,
                gates: team.iter().map(|id| (*id, CameraGate::new(rule))).collect(),
                stats: CameraStats::default(),
            })
        }
    };
    let robots = team
        .iter()
        .map(|id| {
            let node_setup = FormationSetup {
                me: *id,
                team: team.clone(),
                seed: setup.seed,
                angle_tolerance_rad: setup.node_angle_tolerance_rad,
                state_rule: setup.state_rule,
            };
            (*id, Driver::new(formation_robot(setup.algorithm, &node_setup)))
        })
        .collect();
    let clock = formation_clock(setup.algorithm, &team, setup.activation_probability, setup.seed).map(Driver::new);
    let mut host = Host {
        robots,
        clock,
        stage,
        now_ms: 0,
        seq: 0,
        latency_ms: setup.message_latency_ms,
        queue: BTreeMap::new(),
        activations: team.iter().map(|id| (*id, 0)).collect(),
        open_spans: BTreeMap::new(),
        spans: Vec::new(),
        frames: team.iter().map(|id| (*id, robot_frame(setup.seed, *id))).collect(),
        csc: PublishedCsc::new(stage_csc),
        touched: BTreeSet::new(),
        goals_refused: BTreeMap::new(),
        wakeups: BTreeMap::new(),
        total_activations: 0,
        max_activations: setup.max_activations,
        camera,
    };
    let mut approaches = ApproachWatch::new(&setup.watch_approaches);
    if !approaches.is_empty() {
        approaches.observe(0.0, &host.stage.true_positions());
    }
    let mut trajectory = Vec::new();
    // The positions last recorded, for `record_changes_only`.
    let mut recorded: BTreeMap<RobotId, Point> = BTreeMap::new();
    if setup.record_trajectory {
        let start = host.stage.true_positions();
        recorded.extend(start.iter().copied());
        trajectory.push((0.0, start));
    }
    if host.camera.is_some() {
        // Rule 1: the team starts on a frame that shows all of it; nothing moves before the
        // start, so if frame 0 does not, no later frame would.
        let csc = host.capture(observer)?;
        let seen: Vec<RobotId> = csc.iter().map(|(id, _)| *id).collect();
        if !shows_team(&seen, &team) {
            let missing = team.iter().filter(|id| !seen.contains(id)).map(|id| id.0).collect();
            return Err(CameraError::NotSeen(missing).into());
        }
    }
    let ids: Vec<RobotId> = host.robots.keys().copied().collect();
    for id in ids {
        let view = host.view_of(id);
        host.handle_robot(id, Millis(0), Input::Start(Some(view)));
    }
    if let Some(clock) = host.clock.as_mut() {
        clock.handle(Millis(0), Input::Start(None));
    }
    let mut pending_removals: Vec<Removal> = setup.removals.clone();
    let mut removed = Vec::new();
    let mut first_converged_s = None;
    let mut dirty = true;
    let dt_ms = setup.physics_dt_ms.max(1);
    let max_ms = (setup.max_time_s * 1000.0) as u64;
    let end = loop {
        host.drain();
        if host.total_activations >= setup.max_activations {
            break FormationEnd::MaxActivations;
        }
        // Whether a body moves is a scan of the floor; nothing below changes it before it is used.
        let moving = host.stage.is_moving();
        let idle = !moving && host.open_spans.is_empty();
        if dirty && idle {
            dirty = false;
            if formation_check(&host.stage, setup.algorithm, &setup.tolerance).is_some_and(|c| c.converged) {
                first_converged_s.get_or_insert(host.now_s());
                let due: Vec<Removal> =
                    pending_removals.iter().copied().filter(|r| matches!(r.when, RemovalTime::AfterConvergence)).collect();
                if due.is_empty() && pending_removals.is_empty() {
                    break FormationEnd::Converged;
                }
                pending_removals.retain(|r| !matches!(r.when, RemovalTime::AfterConvergence));
                for removal in due {
                    removed.push((removal.robot, host.now_s()));
                    host.remove(removal.robot, setup.peer_down_after_ms);
                    dirty = true;
                }
                continue;
            }
        }
        // The next thing to happen: a message, a timer, a timed removal, or a physics step.
        let next_event = host.queue.keys().next().map(|(t, _)| *t);
        let next_timer = host.next_wakeup().map(|t| t.0);
        let next_removal = pending_removals
            .iter()
            .filter_map(|r| match r.when {
                RemovalTime::AtSecond(s) => Some((s * 1000.0).max(0.0) as u64),
                RemovalTime::AfterConvergence => None,
            })
            .min();
        let next_physics = moving.then_some(host.now_ms + dt_ms);
        let next_frame = host.camera.as_ref().and_then(|c| c.next_frame(host.now_ms, moving));
        let Some(next) = [next_event, next_timer, next_removal, next_physics, next_frame].into_iter().flatten().min() else {
            break FormationEnd::Stalled;
        };
        if next > max_ms {
            break FormationEnd::Timeout;
        }
        let next = next.max(host.now_ms);
        // A frame shows the bodies where they are: physics is stepped up to its instant.
        let frame_now = next_frame == Some(next);
        if next_physics.is_some_and(|t| t <= next) || (frame_now && moving && next > host.now_ms) {
            let events = host.stage.step((next - host.now_ms) as f64 / 1000.0);
            host.now_ms = next;
            if !approaches.is_empty() {
                approaches.observe(host.now_s(), &host.stage.true_positions());
            }
            if let Some(camera) = host.camera.as_mut() {
                camera.scene_changed = true;
            }
            if !events.is_empty() {
                dirty = true;
                if setup.record_trajectory {
                    let mut positions = host.stage.true_positions();
                    if setup.record_changes_only {
                        positions.retain(|(id, p)| recorded.insert(*id, *p) != Some(*p));
                    }
                    if !positions.is_empty() {
                        trajectory.push((host.now_s(), positions));
                    }
                }
                host.publish();
                for StageEvent::Arrived { id, .. } in events {
                    host.arrive(id);
                }
            }
            if !frame_now {
                continue;
            }
        }
        if frame_now {
            host.now_ms = next;
            host.capture(observer)?;
            dirty = true;
            continue;
        }
        // Physics does not advance across this jump: no body is moving.
        host.now_ms = next;
        if next_removal == Some(next) {
            let due: Vec<Removal> = pending_removals
                .iter()
                .copied()
                .filter(|r| matches!(r.when, RemovalTime::AtSecond(s) if (s * 1000.0).max(0.0) as u64 <= next))
                .collect();
            pending_removals.retain(|r| !due.contains(r));
            for removal in due {
                removed.push((removal.robot, host.now_s()));
                host.remove(removal.robot, setup.peer_down_after_ms);
            }
            dirty = true;
            continue;
        }
        if next_event == Some(next) {
            let Some((_, event)) = host.queue.pop_first() else { continue };
            match event {
                Event::Deliver { to: FormationPeer::Robot(id), from, message } => {
                    host.handle_robot(id, Millis(next), Input::Message { from, message });
                }
                Event::Deliver { to: FormationPeer::Central, from, message } => {
                    if let Some(clock) = host.clock.as_mut() {
                        clock.handle(Millis(next), Input::Message { from, message });
                    }
                }
                Event::PeerRemoved { robot } => {
                    let ids: Vec<RobotId> = host.robots.keys().copied().collect();
                    for id in ids {
                        host.handle_robot(id, Millis(next), Input::PeerDown { peer: NodeId::Robot(robot), incarnation: None });
                    }
                    if let Some(clock) = host.clock.as_mut() {
                        clock.handle(Millis(next), Input::PeerDown { peer: NodeId::Robot(robot), incarnation: None });
                    }
                    dirty = true;
                }
            }
            continue;
        }
        // Waking a node that is not due does nothing, so only the due ones are woken (in id order,
        // then the clock, as before).
        let due: Vec<RobotId> = host.wakeups.iter().filter(|(_, at)| at.0 <= next).map(|(id, _)| *id).collect();
        for id in due {
            if let Some(robot) = host.robots.get_mut(&id) {
                robot.wake(Millis(next));
                host.touched.insert(id);
            }
        }
        if let Some(clock) = host.clock.as_mut() {
            clock.wake(Millis(next));
        }
    };
    let check = formation_check(&host.stage, setup.algorithm, &setup.tolerance);
    Ok(FormationRun {
        end,
        activations: host.activations,
        time_s: host.now_ms as f64 / 1000.0,
        first_converged_s,
        check,
        final_positions: host.stage.true_positions(),
        trajectory,
        spans: host.spans,
        removed,
        camera: host.camera.map(|c| c.stats),
        closest_approaches: approaches.approaches(),
    })
}

/// The convergence test on the stage's true poses: the pattern is every robot but the leader
/// (of the robots still on the floor: a dead leader is succeeded).
pub fn formation_check(stage: &Stage, algorithm: FormationAlgorithm, tolerance: &Tolerance) -> Option<Check> {
    let positions = stage.true_positions();
    let live: Vec<RobotId> = positions.iter().map(|(id, _)| *id).collect();
    formation_check_of(&positions, algorithm.leader(&live), tolerance)
}

/// The convergence test on `positions`: the pattern is every robot but the leader.
pub fn formation_check_of(positions: &[(RobotId, Point)], leader: Option<RobotId>, tolerance: &Tolerance) -> Option<Check> {
    let leader_position = leader.and_then(|l| positions.iter().find(|(id, _)| *id == l).map(|(_, p)| *p));
    let pattern: Vec<Point> = positions.iter().filter(|(id, _)| Some(*id) != leader).map(|(_, p)| *p).collect();
    check(&pattern, leader_position, tolerance)
}

/// Pairs of robots whose activation cycles overlapped in time, as `(a, b)` with `a < b`.
pub fn overlapping_pairs(spans: &[ActivationSpan]) -> BTreeSet<(RobotId, RobotId)> {
    let mut pairs = BTreeSet::new();
    for (i, a) in spans.iter().enumerate() {
        let a_end = a.end_s.unwrap_or(f64::INFINITY);
        for b in &spans[i + 1..] {
            // Spans are in start order: none later can overlap `a` either.
            if b.start_s >= a_end {
                break;
            }
            let b_end = b.end_s.unwrap_or(f64::INFINITY);
            if a.robot != b.robot && b.start_s < a_end && a.start_s < b_end {
                pairs.insert((a.robot.min(b.robot), a.robot.max(b.robot)));
            }
        }
    }
    pairs
}

/// Which of the pairs `candidates` (each `(a, b)` with `a < b`) had overlapping activation
/// cycles: the same answer as `overlapping_pairs(spans)` intersected with `candidates`, without
/// listing every overlapping pair. With hundreds of robots active at once that list holds most
/// pairs of the team; checking the ring's neighbours alone costs a binary search per span.
pub fn overlapping_pairs_among(spans: &[ActivationSpan], candidates: &BTreeSet<(RobotId, RobotId)>) -> BTreeSet<(RobotId, RobotId)> {
    /// One robot's spans as `(start, end)` sorted by start, and the latest end among the first
    /// `k + 1` of them at `k`.
    struct Cycles {
        spans: Vec<(f64, f64)>,
        latest_ends: Vec<f64>,
    }
    let mut by_robot: BTreeMap<RobotId, Vec<(f64, f64)>> = BTreeMap::new();
    for span in spans {
        by_robot.entry(span.robot).or_default().push((span.start_s, span.end_s.unwrap_or(f64::INFINITY)));
    }
    let cycles: BTreeMap<RobotId, Cycles> = by_robot
        .into_iter()
        .map(|(robot, mut spans)| {
            spans.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut latest = f64::NEG_INFINITY;
            let latest_ends = spans
                .iter()
                .map(|(_, end)| {
                    latest = latest.max(*end);
                    latest
                })
                .collect();
            (robot, Cycles { spans, latest_ends })
        })
        .collect();
    let overlap = |a: RobotId, b: RobotId| {
        let (Some(a), Some(b)) = (cycles.get(&a), cycles.get(&b)) else { return false };
        // A span [s, e) of `a` meets one of `b` iff some span of `b` that starts before `e` ends
        // after `s`, i.e. the latest end among those spans is after `s` (the test of
        // `overlapping_pairs`, strict on both sides).
        a.spans.iter().any(|&(start, end)| {
            let starting_before_end = b.spans.partition_point(|(s, _)| *s < end);
            starting_before_end > 0 && b.latest_ends[starting_before_end - 1] > start
        })
    };
    candidates.iter().copied().filter(|&(a, b)| a != b && overlap(a, b)).collect()
}
