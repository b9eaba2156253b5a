//! The formation mission's settings: the keys of the config file and flags that apply to it, and
//! the resolved settings a run uses (written back as `config.resolved.toml`).
//!
//! The rules are the coverage mission's: every setting has a default, the file is optional,
//! flags override it, unknown keys are errors. Keys that belong to the other mission (a map, a
//! FAST timing, ...) are errors naming the key rather than silently ignored.

use std::path::{Path, PathBuf};

use coord::coverage::Rank;
use coord::formation::convergence::Tolerance;
use coord::formation::geometry::Point;
use coord::formation::localization::Localization;
use coord::formation::node::{FormationAlgorithm, RobotId};
use coord::formation::placement::{place, Placement};
use coord::formation::state::StateRule;
use serde::{Deserialize, Serialize};
use sim_host::camera::{camera_model, camera_node_tolerance, CameraSettings};
use sim_host::formation::{default_node_tolerance, Removal, RemovalTime};
use wire::transport::TransportKind;

use crate::config::{BodyFile, ConfigError, ConfigFile, NodeFile, Overrides};

/// Every setting of a formation run, as used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FormationResolved {
    /// The project version and commit that ran.
    pub version: String,
    /// Always `formation`.
    pub mission: String,
    /// `state`, `dk`, `leader` or `token`.
    pub algorithm: FormationAlgorithm,
    /// DK's P_r (0: one robot per tick).
    pub activation_probability: f64,
    /// Team size.
    pub robots: u16,
    /// How the starts were drawn, or `given` for explicit positions.
    pub placement: String,
    /// The diameter of the placement circle, in metres.
    pub diameter_m: f64,
    /// Seeds the placement, the robots' frames and DK's draws.
    pub seed: u64,
    /// The start positions `[x, y]` in metres, by robot id.
    pub positions: Vec<[f64; 2]>,
    /// Transport (live runs).
    pub transport: TransportKind,
    /// TCP listen address.
    pub bind: String,
    /// The fleet secret's file (its path; the secret never leaves the file): TCP fleets
    /// authenticate every connection with it, and need it beyond this host (docs/security.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fleet_key_file: Option<PathBuf>,
    /// Live runs: world seconds per wall-clock second.
    pub speedup: f64,
    /// The convergence test on the true poses.
    pub tolerance: Tolerance,
    /// The nodes' own angle tolerance.
    pub node_angle_tolerance_rad: f64,
    /// Stop (not converged) after this many activations.
    pub max_activations: u64,
    /// Stop (not converged) after this many world seconds.
    pub max_time_s: f64,
    /// Live runs: stop (not converged) after this many wall-clock seconds.
    pub timeout_s: u64,
    /// Simulated one-way message delay.
    pub message_latency_ms: u64,
    /// Robots removed during the run (`ROBOT@converged` or `ROBOT@SECONDSs`).
    pub removals: Vec<String>,
    /// Output directory.
    pub out: PathBuf,
    /// What `trace.jsonl` holds: `full` (activations, removals and the positions at every change),
    /// `events` (no positions: the trajectory is not even kept) or `none` (no file).
    #[serde(default, skip_serializing_if = "crate::config::is_full_trace")]
    pub trace: coord::trace::TraceLevel,
    /// Where robots' views come from.
    #[serde(default)]
    pub localization: Localization,
    /// The camera of a camera run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraSettings>,
    /// Camera runs: where rendered frames are saved, if anywhere.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub save_frames: Option<PathBuf>,
    /// STATE's `phi_main` (simulated runs; live fleets run the default).
    #[serde(default, skip_serializing_if = "is_default_rule")]
    pub state_rule: StateRule,
    /// Ranks whose body is an e-puck (`[[nodes]] body = { kind = "epuck", port }`): a live run
    /// drives it from the robot's node, `simulate` simulates it as an ordinary body
    /// (docs/bridge.md, "Formation").
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bodies: Vec<(u16, BodyFile)>,
    /// The lab's floor the real bodies must stay on, `[xmin, ymin, xmax, ymax]` in metres of the
    /// world frame (`orchestrator check` holds them to it; the simulated floor is not bounded by
    /// it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arena: Option<[f64; 4]>,
}

fn is_default_rule(rule: &StateRule) -> bool {
    *rule == StateRule::default()
}

impl FormationResolved {
    /// The start positions as points with ids.
    pub fn starts(&self) -> Vec<(RobotId, Point)> {
        self.positions.iter().enumerate().map(|(i, [x, y])| (Rank(i as u16), Point::new(*x, *y))).collect()
    }

    /// The config that resolves to these settings again: what `run|simulate
    /// DIR/config.resolved.toml` runs. A drawn placement is given by its name (the seed draws
    /// the same positions, and metrics.json names the placement as before); explicit positions
    /// as positions. `--save-frames` is a flag of the run, not a setting, and is not carried.
    pub fn to_config_file(&self) -> ConfigFile {
        let given = self.placement == "given";
        let camera = self.camera.as_ref();
        ConfigFile {
            mission: Some(self.mission.clone()),
            algorithm: Some(self.algorithm.name().to_owned()),
            robots: Some(self.robots),
            seed: Some(self.seed),
            transport: Some(self.transport),
            bind: Some(self.bind.clone()),
            fleet_key_file: self.fleet_key_file.clone(),
            timeout_s: Some(self.timeout_s),
            out: Some(self.out.clone()),
            trace: Some(self.trace),
            formation: Some(FormationFile {
                activation_probability: Some(self.activation_probability),
                placement: (!given).then(|| self.placement.clone()),
                diameter: Some(self.diameter_m),
                positions: given.then(|| self.positions.clone()),
                speedup: Some(self.speedup),
                angle_tolerance_rad: Some(self.tolerance.angle_rad),
                radius_tolerance: Some(self.tolerance.radius_fraction),
                node_angle_tolerance_rad: Some(self.node_angle_tolerance_rad),
                max_activations: Some(self.max_activations),
                max_time_s: Some(self.max_time_s),
                kill: (!self.removals.is_empty()).then(|| self.removals.clone()),
                localization: Some(self.localization.name().to_owned()),
                camera_width: camera.map(|c| c.width),
                camera_height: camera.map(|c| c.height),
                camera_fps: camera.map(|c| c.fps),
                camera_realism: camera.map(|c| c.realism.clone()),
                camera_max_age_s: camera.map(|c| c.max_age_s),
                state_rule: (self.state_rule != StateRule::default()).then(|| self.state_rule.to_string()),
                arena: self.arena,
            }),
            nodes: (!self.bodies.is_empty()).then(|| {
                self.bodies
                    .iter()
                    .map(|(rank, body)| NodeFile { rank: *rank, remote: false, address: None, body: Some(body.clone()) })
                    .collect()
            }),
            ..ConfigFile::default()
        }
    }

    /// The removals, parsed (they were checked when resolving).
    pub fn removal_schedule(&self) -> Vec<Removal> {
        self.removals.iter().filter_map(|r| parse_removal(r).ok()).collect()
    }
}

/// Parses `R@converged` or `R@Ts` (world seconds, e.g. `2@12.5s`) with the one fault grammar
/// (`coord::host::faults`); an iteration moment or `:token` is refused, a formation has neither.
pub fn parse_removal(text: &str) -> Result<Removal, ConfigError> {
    use coord::host::faults::{parse_fault, Moment};
    let bad = || ConfigError::Invalid(format!("--kill {text:?}: for a formation, expected ROBOT@converged or ROBOT@SECONDSs"));
    let spec = parse_fault(text).map_err(|e| ConfigError::Invalid(format!("{e} (a formation takes ROBOT@converged or ROBOT@SECONDSs)")))?;
    let when = match (spec.at, spec.on_token) {
        (Moment::Converged, false) => RemovalTime::AfterConvergence,
        (Moment::WorldMs(ms), false) => RemovalTime::AtSecond(ms as f64 / 1000.0),
        _ => return Err(bad()),
    };
    Ok(Removal { robot: spec.rank, when })
}

/// Merges file and flags into the settings of a formation run and draws the starts; a relative
/// `fleet_key_file` in the file is relative to `base_dir`, the file's folder.
pub fn resolve(file: ConfigFile, flags: &Overrides, base_dir: &Path, default_out: &str) -> Result<FormationResolved, ConfigError> {
    let coverage_only = [
        ("map", file.map.is_some() || flags.map.is_some()),
        ("cell_size", file.cell_size.is_some() || flags.cell_size.is_some()),
        ("starts", file.starts.is_some()),
        ("preferred_direction", file.preferred_direction.is_some()),
        ("max_iterations", file.max_iterations.is_some() || flags.max_iterations.is_some()),
        ("timing", file.timing.is_some() || flags.move_ms.is_some()),
        ("faults", file.faults.is_some()),
        ("--freeze", !flags.freezes.is_empty()),
        ("--restart", !flags.restarts.is_empty()),
        ("--kill-every", flags.kill_every.is_some()),
        ("params", file.params.is_some()),
        ("[partition]", file.partition.is_some()),
    ];
    if let Some((key, _)) = coverage_only.iter().find(|(_, set)| *set) {
        return Err(ConfigError::Invalid(format!("{key} is a coverage setting; the formation mission does not use it")));
    }
    let formation = file.formation.unwrap_or_default();
    let algorithm_name = flags.algorithm.clone().or(file.algorithm).unwrap_or_else(|| "state".into());
    let algorithm = FormationAlgorithm::parse(&algorithm_name).ok_or_else(|| {
        let known: Vec<&str> = FormationAlgorithm::ALL.iter().map(|a| a.name()).collect();
        ConfigError::Invalid(format!("unknown formation algorithm {algorithm_name:?}: expected one of {}", known.join(", ")))
    })?;
    let activation_probability = flags.activation_probability.or(formation.activation_probability).unwrap_or(0.5);
    if !(0.0..=1.0).contains(&activation_probability) {
        return Err(ConfigError::Invalid(format!("activation probability {activation_probability} is not in [0, 1]")));
    }
    let seed = flags.seed.or(file.seed).unwrap_or(1);
    let diameter_m = flags.diameter.or(formation.diameter).unwrap_or(1.0);
    if !(diameter_m.is_finite() && diameter_m > 0.0) {
        return Err(ConfigError::Invalid(format!("diameter {diameter_m} m must be a positive number of metres")));
    }
    let (placement, positions) = match (&formation.positions, flags.placement.clone().or(formation.placement)) {
        (Some(_), Some(placement)) => {
            return Err(ConfigError::Invalid(format!("both positions and placement {placement:?} are given: choose one")));
        }
        (Some(positions), None) => {
            if let Some(robots) = flags.robots.or(file.robots) {
                if usize::from(robots) != positions.len() {
                    return Err(ConfigError::Invalid(format!("positions lists {} robots, but robots is {robots}", positions.len())));
                }
            }
            check_distinct(positions)?;
            ("given".to_owned(), positions.clone())
        }
        (None, name) => {
            let name = name.unwrap_or_else(|| "random".into());
            let placement = Placement::parse(&name).ok_or_else(|| {
                let known: Vec<&str> = Placement::ALL.iter().map(|p| p.name()).collect();
                ConfigError::Invalid(format!("unknown placement {name:?}: expected one of {}", known.join(", ")))
            })?;
            let robots = flags.robots.or(file.robots).unwrap_or(5);
            let starts = place(placement, usize::from(robots), diameter_m, seed).map_err(|e| ConfigError::Invalid(e.to_string()))?;
            (name, starts.iter().map(|(_, p)| [p.x, p.y]).collect())
        }
    };
    let robots = positions.len();
    if robots < 2 {
        return Err(ConfigError::Invalid(format!("a formation needs at least 2 robots, got {robots}")));
    }
    let robots = u16::try_from(robots).map_err(|_| ConfigError::Invalid(format!("{robots} robots is too many")))?;
    if algorithm.leader(&[Rank(0)]).is_some() && robots < 3 {
        return Err(ConfigError::Invalid(format!(
            "{} needs at least 3 robots (a leader and two followers to form a circle), got {robots}",
            algorithm.name()
        )));
    }
    let tolerance = Tolerance {
        angle_rad: formation.angle_tolerance_rad.unwrap_or(Tolerance::default().angle_rad),
        radius_fraction: formation.radius_tolerance.unwrap_or(Tolerance::default().radius_fraction),
    };
    if !(tolerance.angle_rad > 0.0 && tolerance.radius_fraction > 0.0) {
        return Err(ConfigError::Invalid("the convergence tolerances must be positive".into()));
    }
    // Camera runs render and decode a frame every 1/fps world seconds: at 20 world seconds per
    // wall second that is 200 frames a wall second, more than a 2-core machine shares with a
    // fleet; 5 is 50 (docs/results/localizer.md).
    let camera_run = flags.localization.as_deref().or(formation.localization.as_deref()) == Some("camera");
    let speedup = flags.speedup.or(formation.speedup).unwrap_or(if camera_run { 5.0 } else { 20.0 });
    if !(speedup.is_finite() && speedup > 0.0) {
        return Err(ConfigError::Invalid(format!("speedup {speedup} must be a positive number")));
    }
    let removals: Vec<String> = if flags.kills.is_empty() { formation.kill.unwrap_or_default() } else { flags.kills.clone() };
    let removals = if flags.no_faults { Vec::new() } else { removals };
    for text in &removals {
        let removal = parse_removal(text)?;
        if removal.robot.0 >= robots {
            return Err(ConfigError::Invalid(format!(
                "--kill {text:?} names robot {}, but the team has 0..{}",
                removal.robot.0,
                robots - 1
            )));
        }
    }
    let localization_name = flags.localization.clone().or(formation.localization.clone()).unwrap_or_else(|| "truth".into());
    let localization = Localization::parse(&localization_name)
        .ok_or_else(|| ConfigError::Invalid(format!("unknown localization {localization_name:?}: expected truth or camera")))?;
    let camera_keys = formation.camera_width.is_some()
        || formation.camera_height.is_some()
        || formation.camera_fps.is_some()
        || formation.camera_realism.is_some()
        || formation.camera_max_age_s.is_some();
    let camera = match localization {
        Localization::Truth => {
            if camera_keys || flags.save_frames.is_some() {
                return Err(ConfigError::Invalid("camera settings and --save-frames need localization = \"camera\"".into()));
            }
            None
        }
        Localization::Camera => {
            let defaults = CameraSettings::default();
            let settings = CameraSettings {
                width: formation.camera_width.unwrap_or(defaults.width),
                height: formation.camera_height.unwrap_or(defaults.height),
                fps: formation.camera_fps.unwrap_or(defaults.fps),
                realism: formation.camera_realism.clone().unwrap_or(defaults.realism),
                max_age_s: formation.camera_max_age_s.unwrap_or(defaults.max_age_s),
            };
            settings.validate().map_err(|e| ConfigError::Invalid(e.to_string()))?;
            Some(settings)
        }
    };
    let state_rule = match flags.state_rule.as_deref().or(formation.state_rule.as_deref()) {
        None => StateRule::default(),
        Some(text) => {
            let rule: StateRule = text.parse().map_err(ConfigError::Invalid)?;
            if algorithm != FormationAlgorithm::State && rule != StateRule::default() {
                return Err(ConfigError::Invalid(format!("--state-rule {rule} is a setting of STATE, not of {}", algorithm.name())));
            }
            rule
        }
    };
    let starts: Vec<(RobotId, Point)> = positions.iter().enumerate().map(|(i, [x, y])| (Rank(i as u16), Point::new(*x, *y))).collect();
    let node_angle_tolerance_rad = match (&camera, formation.node_angle_tolerance_rad) {
        (_, Some(given)) => given,
        (Some(settings), None) => {
            let model = camera_model(settings, &starts, seed).map_err(|e| ConfigError::Invalid(e.to_string()))?;
            camera_node_tolerance(&model, &starts, &tolerance)
        }
        (None, None) => default_node_tolerance(usize::from(robots), &tolerance),
    };
    let bodies = formation_bodies(file.nodes.unwrap_or_default(), robots, localization)?;
    // An e-puck stops within `FORMATION_ARRIVAL_TOLERANCE_M` of a goal, not the floor's 0.5 mm:
    // a node asking for more would command corrections its robot cannot make, for ever (each
    // one a move of nothing). So with an e-puck in the team, unless given, the nodes count
    // themselves in place within twice that distance on the placement circle (docs/bridge.md).
    let node_angle_tolerance_rad = if bodies.is_empty() || formation.node_angle_tolerance_rad.is_some() {
        node_angle_tolerance_rad
    } else {
        node_angle_tolerance_rad.max(epuck_node_tolerance_floor(diameter_m))
    };
    if let Some(arena @ [xmin, ymin, xmax, ymax]) = formation.arena {
        if !(arena.iter().all(|v| v.is_finite()) && xmin < xmax && ymin < ymax) {
            return Err(ConfigError::Invalid(format!(
                "arena {arena:?} must be [xmin, ymin, xmax, ymax] in metres, finite, with xmin < xmax and ymin < ymax"
            )));
        }
    }
    Ok(FormationResolved {
        version: crate::version(),
        mission: "formation".into(),
        algorithm,
        activation_probability,
        robots,
        placement,
        diameter_m,
        seed,
        positions,
        transport: flags.transport.or(file.transport).unwrap_or(TransportKind::Iceoryx2),
        bind: flags.bind.clone().or(file.bind).unwrap_or_else(|| "127.0.0.1".into()),
        fleet_key_file: crate::config::fleet_key_file(flags, file.fleet_key_file, base_dir),
        speedup,
        tolerance,
        node_angle_tolerance_rad,
        max_activations: flags.max_activations.or(formation.max_activations).unwrap_or(100_000),
        max_time_s: formation.max_time_s.unwrap_or(20_000.0),
        timeout_s: flags.timeout_s.or(file.timeout_s).unwrap_or(300),
        message_latency_ms: 1,
        removals,
        out: flags.out.clone().or(file.out).unwrap_or_else(|| PathBuf::from(default_out)),
        trace: flags.trace.or(file.trace).unwrap_or_default(),
        localization,
        camera,
        save_frames: flags.save_frames.clone(),
        state_rule,
        bodies,
        arena: formation.arena,
    })
}

/// The smallest nodes' angle tolerance a team with an e-puck can meet on a placement circle of
/// `diameter_m`: twice the robot's arrival tolerance
/// ([`bridge::controller::FORMATION_ARRIVAL_TOLERANCE_M`]) as an angle on the circle. A node
/// asking for less commands corrections shorter than the robot's arrival tolerance, which end at
/// once without moving, for ever. The default of a team with an e-puck, and what
/// `orchestrator check` refuses a given tolerance below.
pub fn epuck_node_tolerance_floor(diameter_m: f64) -> f64 {
    2.0 * bridge::controller::FORMATION_ARRIVAL_TOLERANCE_M / (diameter_m / 2.0)
}

/// The `[[nodes]]` of a formation: only e-puck bodies of local robots, in runs whose views come
/// from the world (an e-puck's pose is its odometry; the camera's marker is not read yet).
fn formation_bodies(nodes: Vec<NodeFile>, robots: u16, localization: Localization) -> Result<Vec<(u16, BodyFile)>, ConfigError> {
    let mut bodies = Vec::new();
    for node in nodes {
        let refuse = |what: &str| Err(ConfigError::Invalid(format!("[[nodes]] rank {}: {what}", node.rank)));
        if node.rank >= robots {
            return refuse(&format!("the team has ranks 0..{}", robots - 1));
        }
        if node.remote || node.address.is_some() {
            return refuse("remote nodes and node addresses are coverage settings; a formation's nodes are all local");
        }
        match node.body {
            None | Some(BodyFile::World) => {}
            Some(BodyFile::Bridge { .. }) => {
                return refuse("a robot behind the bridge protocol cannot run a formation yet (no point goals)")
            }
            Some(BodyFile::Epuck { cell_m: Some(_), .. }) => return refuse("cell_m is a grid setting; a formation has no cells"),
            Some(BodyFile::Epuck { heartbeat_ms: Some(0), .. }) => return refuse("heartbeat_ms must be at least 1"),
            Some(body @ BodyFile::Epuck { .. }) => {
                if localization != Localization::Truth {
                    return refuse("an e-puck body needs `localization = \"truth\"`: its pose comes from its odometry");
                }
                if bodies.iter().any(|(rank, _)| *rank == node.rank) {
                    return refuse("named twice");
                }
                bodies.push((node.rank, body));
            }
        }
    }
    Ok(bodies)
}

/// Positions must be finite and pairwise distinct (thesis 3.5.1: robots are points at distinct
/// places); bodies that merely overlap are refused later by the floor, with their distance.
fn check_distinct(positions: &[[f64; 2]]) -> Result<(), ConfigError> {
    for (i, [x, y]) in positions.iter().enumerate() {
        if !(x.is_finite() && y.is_finite()) {
            return Err(ConfigError::Invalid(format!("position of robot {i} is not finite")));
        }
        if let Some(j) = positions[..i].iter().position(|q| q == &[*x, *y]) {
            return Err(ConfigError::Invalid(format!("robots {j} and {i} start at the same point ({x}, {y}): positions must be distinct")));
        }
    }
    Ok(())
}

/// `[formation]` in the config file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FormationFile {
    /// DK's P_r.
    pub activation_probability: Option<f64>,
    /// `best`, `random`, `worst` or `scattered`.
    pub placement: Option<String>,
    /// The placement circle's diameter, in metres.
    pub diameter: Option<f64>,
    /// Explicit start positions `[[x, y], ...]` in metres, instead of a placement.
    pub positions: Option<Vec<[f64; 2]>>,
    /// Live runs: world seconds per wall-clock second.
    pub speedup: Option<f64>,
    /// Convergence: the largest error of an angular gap (rad).
    pub angle_tolerance_rad: Option<f64>,
    /// Convergence: the largest distance from the circle, as a fraction of its radius.
    pub radius_tolerance: Option<f64>,
    /// The nodes' own angle tolerance (rad).
    pub node_angle_tolerance_rad: Option<f64>,
    /// Activation cap.
    pub max_activations: Option<u64>,
    /// World-time cap, in seconds.
    pub max_time_s: Option<f64>,
    /// Removals, `ROBOT@converged` or `ROBOT@SECONDSs`.
    pub kill: Option<Vec<String>>,
    /// `truth` (default) or `camera`.
    pub localization: Option<String>,
    /// Camera runs: frame width in pixels.
    pub camera_width: Option<u32>,
    /// Camera runs: frame height in pixels.
    pub camera_height: Option<u32>,
    /// Camera runs: frames per world second.
    pub camera_fps: Option<f64>,
    /// Camera runs: a realism preset (`clean`, `noise`, `blur`, `lighting`, `tilt`, `lens`,
    /// `crop`, `all`).
    pub camera_realism: Option<String>,
    /// Camera runs: the age limit of a configuration, world seconds.
    pub camera_max_age_s: Option<f64>,
    /// STATE, simulated: `corrected` (default), `printed` or `printed-completed`.
    pub state_rule: Option<String>,
    /// The lab's floor for real bodies, `[xmin, ymin, xmax, ymax]` metres in the world frame.
    pub arena: Option<[f64; 4]>,
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn flags() -> Overrides {
        Overrides { mission: Some("formation".into()), ..Overrides::default() }
    }

    #[test]
    fn the_state_rule_is_a_setting_of_state_and_named_when_unknown() {
        assert_eq!(resolve(ConfigFile::default(), &flags(), Path::new("."), "o").unwrap().state_rule, StateRule::Corrected);
        let printed = Overrides { state_rule: Some("printed".into()), ..flags() };
        assert_eq!(resolve(ConfigFile::default(), &printed, Path::new("."), "o").unwrap().state_rule, StateRule::Printed);
        let dk = Overrides { algorithm: Some("dk".into()), ..printed };
        assert!(resolve(ConfigFile::default(), &dk, Path::new("."), "o").unwrap_err().to_string().contains("setting of STATE"));
        let unknown = Overrides { state_rule: Some("as-printed".into()), ..flags() };
        assert!(resolve(ConfigFile::default(), &unknown, Path::new("."), "o")
            .unwrap_err()
            .to_string()
            .contains("unknown STATE rule \"as-printed\""));
    }

    #[test]
    fn defaults_draw_five_robots_on_a_one_metre_circle() {
        let resolved = resolve(ConfigFile::default(), &flags(), Path::new("."), "o").unwrap();
        assert_eq!(resolved.robots, 5);
        assert_eq!(resolved.algorithm, FormationAlgorithm::State);
        assert_eq!(resolved.placement, "random");
        for [x, y] in &resolved.positions {
            assert!(((x * x + y * y).sqrt() - 0.5).abs() < 1e-9);
        }
    }

    #[test]
    fn coincident_positions_are_an_error_naming_both_robots() {
        let file = ConfigFile {
            formation: Some(FormationFile { positions: Some(vec![[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]]), ..FormationFile::default() }),
            ..ConfigFile::default()
        };
        let err = resolve(file, &flags(), Path::new("."), "o").unwrap_err().to_string();
        assert!(err.contains("robots 0 and 2 start at the same point"), "{err}");
    }

    #[test]
    fn coverage_keys_and_bad_values_are_refused() {
        let err = resolve(ConfigFile { map: Some("office".into()), ..ConfigFile::default() }, &flags(), Path::new("."), "o").unwrap_err();
        assert!(err.to_string().contains("map is a coverage setting"), "{err}");
        let bad = Overrides { activation_probability: Some(1.5), ..flags() };
        assert!(resolve(ConfigFile::default(), &bad, Path::new("."), "o").unwrap_err().to_string().contains("activation probability"));
        let bad = Overrides { placement: Some("sideways".into()), ..flags() };
        assert!(resolve(ConfigFile::default(), &bad, Path::new("."), "o").unwrap_err().to_string().contains("unknown placement"));
        let bad = Overrides { algorithm: Some("fast".into()), ..flags() };
        assert!(resolve(ConfigFile::default(), &bad, Path::new("."), "o").unwrap_err().to_string().contains("unknown formation algorithm"));
        let bad = Overrides { robots: Some(40), ..flags() };
        assert!(resolve(ConfigFile::default(), &bad, Path::new("."), "o").unwrap_err().to_string().contains("do not fit"));
        let bad = Overrides { algorithm: Some("leader".into()), robots: Some(2), ..flags() };
        assert!(resolve(ConfigFile::default(), &bad, Path::new("."), "o").unwrap_err().to_string().contains("at least 3 robots"));
        let two = Overrides { algorithm: Some("dk".into()), robots: Some(2), ..flags() };
        assert_eq!(resolve(ConfigFile::default(), &two, Path::new("."), "o").unwrap().positions.len(), 2);
        for arena in [[0.0, 0.0, -1.0, 1.0], [0.0, 0.0, 1.0, f64::NAN]] {
            let file =
                ConfigFile { formation: Some(FormationFile { arena: Some(arena), ..FormationFile::default() }), ..ConfigFile::default() };
            assert!(resolve(file, &flags(), Path::new("."), "o").unwrap_err().to_string().contains("xmin < xmax"), "{arena:?}");
        }
        let bad = Overrides { kills: vec!["1@later".into()], ..flags() };
        assert!(resolve(ConfigFile::default(), &bad, Path::new("."), "o").unwrap_err().to_string().contains("ROBOT@converged"));
    }

    #[test]
    fn an_epuck_body_is_taken_with_a_wider_node_tolerance_and_what_a_formation_cannot_drive_is_refused() {
        let with_body = |body: &str| {
            let text = format!("robots = 5\n[[nodes]]\nrank = 1\nbody = {body}\n");
            resolve(toml::from_str(&text).unwrap(), &flags(), Path::new("."), "o")
        };
        let resolved = with_body("{ kind = \"epuck\", port = \"/dev/rfcomm0\" }").unwrap();
        assert_eq!(resolved.bodies.len(), 1);
        let plain = resolve(ConfigFile { robots: Some(5), ..ConfigFile::default() }, &flags(), Path::new("."), "o").unwrap();
        assert!(resolved.node_angle_tolerance_rad > plain.node_angle_tolerance_rad);
        assert_eq!(resolved.node_angle_tolerance_rad, 2.0 * bridge::controller::FORMATION_ARRIVAL_TOLERANCE_M / 0.5);
        // The body survives the resolved config's round trip.
        assert_eq!(resolve(resolved.to_config_file(), &flags(), Path::new("."), "o").unwrap().bodies, resolved.bodies);
        for (body, named) in [
            ("{ kind = \"bridge\", address = \"127.0.0.1:7400\" }", "bridge protocol"),
            ("{ kind = \"epuck\", port = \"p\", cell_m = 0.1 }", "cell_m is a grid setting"),
        ] {
            let err = with_body(body).unwrap_err().to_string();
            assert!(err.contains(named), "{err}");
        }
        let camera = Overrides { localization: Some("camera".into()), ..flags() };
        let text = "robots = 5\n[[nodes]]\nrank = 1\nbody = { kind = \"epuck\", port = \"p\" }\n";
        let err = resolve(toml::from_str(text).unwrap(), &camera, Path::new("."), "o").unwrap_err().to_string();
        assert!(err.contains("localization"), "{err}");
        let err = resolve(
            toml::from_str("robots = 5\n[[nodes]]\nrank = 7\nbody = { kind = \"epuck\", port = \"p\" }\n").unwrap(),
            &flags(),
            Path::new("."),
            "o",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("ranks 0..4"), "{err}");
    }

    #[test]
    fn the_fleet_key_file_is_the_flag_or_the_configs_beside_it_and_survives_the_round_trip() {
        let file = ConfigFile { fleet_key_file: Some("fleet.key".into()), ..ConfigFile::default() };
        let resolved = resolve(file.clone(), &flags(), Path::new("/configs"), "o").unwrap();
        assert_eq!(resolved.fleet_key_file.as_deref(), Some(Path::new("/configs/fleet.key")));
        let text = toml::to_string_pretty(&resolved).unwrap();
        let again = crate::config::tests::read_back("keyed", &text);
        assert_eq!(resolve(again.file, &Overrides::default(), Path::new(""), "elsewhere").unwrap(), resolved);
        let flagged = Overrides { fleet_key_file: Some("/keys/k".into()), ..flags() };
        assert_eq!(resolve(file, &flagged, Path::new("/configs"), "o").unwrap().fleet_key_file.as_deref(), Some(Path::new("/keys/k")));
        assert_eq!(resolve(ConfigFile::default(), &flags(), Path::new("."), "o").unwrap().fleet_key_file, None);
    }

    #[test]
    fn a_resolved_formation_config_resolves_to_the_same_settings() {
        for (label, file) in [
            ("drawn", ConfigFile { seed: Some(7), ..ConfigFile::default() }),
            (
                "given",
                ConfigFile {
                    formation: Some(FormationFile {
                        positions: Some(vec![[0.0, 0.0], [1.0, 0.1], [0.3, 0.9]]),
                        kill: Some(vec!["1@converged".into()]),
                        arena: Some([-1.0, -0.5, 1.5, 1.2]),
                        ..FormationFile::default()
                    }),
                    ..ConfigFile::default()
                },
            ),
            (
                "camera",
                ConfigFile {
                    formation: Some(FormationFile {
                        localization: Some("camera".into()),
                        camera_realism: Some("noise".into()),
                        ..FormationFile::default()
                    }),
                    ..ConfigFile::default()
                },
            ),
        ] {
            let resolved = resolve(file, &flags(), Path::new("."), "o").unwrap();
            let text = toml::to_string_pretty(&resolved).unwrap();
            let again = crate::config::tests::read_back(label, &text);
            assert!(again.resolved, "{label}: not resolved");
            assert_eq!(resolve(again.file, &Overrides::default(), Path::new(""), "elsewhere").unwrap(), resolved, "{label}");
        }
    }

    #[test]
    fn removals_parse() {
        assert_eq!(parse_removal("3@converged").unwrap(), Removal { robot: Rank(3), when: RemovalTime::AfterConvergence });
        assert_eq!(parse_removal("1@2.5s").unwrap(), Removal { robot: Rank(1), when: RemovalTime::AtSecond(2.5) });
        assert!(parse_removal("1@-2s").is_err());
    }
}
