//! The partition mission's settings (thesis chapter 6): the `[partition]` keys of the config
//! file, the flags that apply to it, and the resolved settings a run uses (written back as
//! `config.resolved.toml`).
//!
//! The rules are the other missions': every setting has a default, the file is optional, flags
//! override it, unknown keys are errors, and keys that belong to another mission are errors
//! naming the key.

use std::path::{Path, PathBuf};

use coord::partition::darp::DarpParams;
use coord::partition::dispersion::DispersionParams;
use coord::partition::kh::{Death, DeathStage};
use coord::partition::mbcp::GaParams;
use coord::partition::pipeline::Method;
use coord::partition::segment::SegmentParams;
use serde::{Deserialize, Serialize};
use wire::transport::TransportKind;

use crate::config::{ConfigError, ConfigFile, Overrides};

/// `[partition]`: every key optional.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartitionFile {
    /// The point `[row, col]` the compact start of the proposed method gathers around (its `n`
    /// free cells nearest to it); drawn from the seed when absent.
    pub start: Option<[usize; 2]>,
    /// Metres per cell of a Moving AI `.map` (which has no scale of its own; default 1). A ROS
    /// map is read at its own resolution and refuses this key.
    pub cell_m: Option<f64>,
    /// A ground-truth room image (`*_gt_segmentation.png`, the ipa_room_segmentation
    /// convention) for `rooms_cut` and the segmentation scores; default: the map's
    /// `<stem>_gt_segmentation.png` beside it, when there is one.
    pub ground_truth: Option<PathBuf>,
    /// Robots that fail: `R@dispersion` (before the team moves), `R@walls` (when it learns its
    /// cell) or `R@auction` (when first called for a bid) (see [`parse_kill`]).
    pub kill: Option<Vec<String>>,
    /// `[partition.dispersion]`: step 1's potential field.
    pub dispersion: Option<DispersionParams>,
    /// `[partition.segment]`: steps 5-8.
    pub segment: Option<SegmentParams>,
    /// `[partition.ga]`: step 10's genetic algorithm.
    pub ga: Option<GaParams>,
    /// `[partition.darp]`: the DARP baseline.
    pub darp: Option<DarpParams>,
    /// Live runs: world seconds per wall-clock second (default [`DEFAULT_SPEEDUP`]).
    pub speedup: Option<f64>,
}

/// The default speed-up of a live partition run: the robots move at their configured speed
/// (the dispersion's `max_speed_m_s`, 0.5 m/s) in world time, 50 times faster than the wall
/// clock, so a 500-750 m² plan takes seconds (dispersion) plus the longest robot's walks.
pub const DEFAULT_SPEEDUP: f64 = 50.0;

/// The default wall-clock limit of a live partition run, in seconds.
pub const DEFAULT_TIMEOUT_S: u64 = 300;

/// Every setting of a partition run, as used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartitionResolved {
    /// The project version and commit that ran.
    pub version: String,
    /// Always `partition`.
    pub mission: String,
    /// `mbcp` (the thesis's method), `kh` or `darp`.
    pub algorithm: Method,
    /// The map as given (a shipped plan's name or a path).
    pub map: String,
    /// Team size.
    pub robots: u16,
    /// Draws the compact start (mbcp) or the random positions (kh, darp), and seeds the GA.
    pub seed: u64,
    /// See [`PartitionFile::start`].
    pub start: Option<[usize; 2]>,
    /// See [`PartitionFile::cell_m`].
    pub cell_m: Option<f64>,
    /// The ground-truth room image used, if any.
    pub ground_truth: Option<PathBuf>,
    /// Robots that fail (`R@dispersion`, `R@walls`, `R@auction`).
    pub kills: Vec<String>,
    /// Step 1.
    pub dispersion: DispersionParams,
    /// Steps 5-8.
    pub segment: SegmentParams,
    /// Step 10.
    pub ga: GaParams,
    /// DARP.
    pub darp: DarpParams,
    /// Live runs: `iceoryx2` or `tcp`.
    pub transport: TransportKind,
    /// Live runs over TCP: the address the processes listen on.
    pub bind: String,
    /// The fleet secret's file (its path; the secret never leaves the file): TCP fleets
    /// authenticate every connection with it, and need it beyond this host (docs/security.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fleet_key_file: Option<PathBuf>,
    /// Live runs: world seconds per wall-clock second.
    pub speedup: f64,
    /// Live runs: the wall-clock limit in seconds.
    pub timeout_s: u64,
    /// Output directory.
    pub out: PathBuf,
}

impl PartitionResolved {
    /// The config that resolves to these settings again (with an empty base folder: every path
    /// in them is already resolved): what `run|simulate DIR/config.resolved.toml` runs.
    pub fn to_config_file(&self) -> ConfigFile {
        ConfigFile {
            mission: Some(self.mission.clone()),
            algorithm: Some(self.algorithm.name().to_owned()),
            map: Some(self.map.clone()),
            robots: Some(self.robots),
            seed: Some(self.seed),
            transport: Some(self.transport),
            bind: Some(self.bind.clone()),
            fleet_key_file: self.fleet_key_file.clone(),
            timeout_s: Some(self.timeout_s),
            out: Some(self.out.clone()),
            partition: Some(PartitionFile {
                start: self.start,
                cell_m: self.cell_m,
                ground_truth: self.ground_truth.clone(),
                kill: (!self.kills.is_empty()).then(|| self.kills.clone()),
                dispersion: Some(self.dispersion.clone()),
                segment: Some(self.segment.clone()),
                ga: Some(self.ga.clone()),
                darp: Some(self.darp.clone()),
                speedup: Some(self.speedup),
            }),
            ..ConfigFile::default()
        }
    }
}

/// The shipped floor plans of chapter 6 (drawn to the thesis's descriptions; see
/// configs/maps/partition/README.md), by name.
pub const SHIPPED_PLANS: [&str; 3] = ["hospital", "office", "banquet_hall"];

/// The folder the shipped plans live in: beside this crate in the repository.
pub fn shipped_plan_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/maps/partition")
}

/// Parses a partition fault: `R@dispersion` (the robot fails before the team moves),
/// `R@walls` (the moment it learns its Voronoi cell, before its boundary walk) or `R@auction`
/// (the moment it is first called for a bid): the moments of
/// `coord::partition::kh::DeathStage`, the same on both hosts.
pub fn parse_kill(text: &str) -> Result<Death, ConfigError> {
    let bad = || ConfigError::Invalid(format!("--kill {text:?}: for a partition, expected ROBOT@dispersion, ROBOT@walls or ROBOT@auction"));
    let (robot, when) = text.split_once('@').ok_or_else(bad)?;
    let robot: usize = robot.trim().parse().map_err(|_| bad())?;
    let stage = match when.trim() {
        "dispersion" => DeathStage::BeforeVoronoi,
        "walls" => DeathStage::AfterCellKnown,
        "auction" => DeathStage::InAuction,
        _ => return Err(bad()),
    };
    Ok(Death { robot, stage })
}

/// Merges file and flags into the settings of a partition run. `base_dir` resolves relative
/// paths in the file.
pub fn resolve(file: ConfigFile, flags: &Overrides, base_dir: &Path, default_out: &str) -> Result<PartitionResolved, ConfigError> {
    let other_missions = [
        ("cell_size (use [partition] cell_m for a .map)", file.cell_size.is_some() || flags.cell_size.is_some()),
        ("starts", file.starts.is_some()),
        ("preferred_direction", file.preferred_direction.is_some()),
        ("max_iterations", file.max_iterations.is_some() || flags.max_iterations.is_some()),
        ("timing", file.timing.is_some() || flags.move_ms.is_some()),
        ("faults (use [partition] kill or --kill R@dispersion|walls|auction)", file.faults.is_some()),
        ("--freeze", !flags.freezes.is_empty()),
        ("--restart", !flags.restarts.is_empty()),
        ("--kill-every", flags.kill_every.is_some()),
        ("params", file.params.is_some()),
        ("nodes", file.nodes.is_some()),
        ("[formation]", file.formation.is_some()),
        ("--activation-probability", flags.activation_probability.is_some()),
        ("--placement", flags.placement.is_some()),
        ("--diameter", flags.diameter.is_some()),
        ("--max-activations", flags.max_activations.is_some()),
    ];
    if let Some((key, _)) = other_missions.iter().find(|(_, set)| *set) {
        return Err(ConfigError::Invalid(format!("{key} is not a partition setting")));
    }
    let partition = file.partition.unwrap_or_default();
    let algorithm_name = flags.algorithm.clone().or(file.algorithm).unwrap_or_else(|| "mbcp".into());
    let algorithm = Method::parse(&algorithm_name).ok_or_else(|| {
        let known: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
        ConfigError::Invalid(format!("unknown partition algorithm {algorithm_name:?}: expected one of {}", known.join(", ")))
    })?;
    let map = match (&flags.map, file.map) {
        (Some(flag), _) => flag.clone(),
        (None, Some(from_file)) if SHIPPED_PLANS.contains(&from_file.as_str()) => from_file,
        (None, Some(from_file)) => base_dir.join(from_file).display().to_string(),
        (None, None) => "office".into(),
    };
    let robots = flags.robots.or(file.robots).unwrap_or(5);
    if robots == 0 {
        return Err(ConfigError::Invalid("robots must be at least 1".into()));
    }
    if let Some(cell_m) = partition.cell_m {
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return Err(ConfigError::Invalid(format!("[partition] cell_m must be a positive number of metres, got {cell_m}")));
        }
    }
    let ground_truth = partition.ground_truth.map(|p| base_dir.join(p));
    let kills = if flags.kills.is_empty() { partition.kill.unwrap_or_default() } else { flags.kills.clone() };
    let kills = if flags.no_faults { Vec::new() } else { kills };
    for kill in &kills {
        let death = parse_kill(kill)?;
        if death.robot >= usize::from(robots) {
            return Err(ConfigError::Invalid(format!(
                "--kill {kill:?} names robot {}, but the team has ranks 0..{}",
                death.robot,
                robots - 1
            )));
        }
    }
    let speedup = flags.speedup.or(partition.speedup).unwrap_or(DEFAULT_SPEEDUP);
    if !(speedup.is_finite() && speedup > 0.0) {
        return Err(ConfigError::Invalid(format!("speedup must be a positive number, got {speedup}")));
    }
    Ok(PartitionResolved {
        version: crate::version(),
        mission: "partition".into(),
        algorithm,
        map,
        robots,
        seed: flags.seed.or(file.seed).unwrap_or(1),
        start: partition.start,
        cell_m: partition.cell_m,
        ground_truth,
        kills,
        dispersion: partition.dispersion.unwrap_or_default(),
        segment: partition.segment.unwrap_or_default(),
        ga: partition.ga.unwrap_or_default(),
        darp: partition.darp.unwrap_or_default(),
        transport: flags.transport.or(file.transport).unwrap_or(TransportKind::Iceoryx2),
        bind: flags.bind.clone().or(file.bind).unwrap_or_else(|| "127.0.0.1".into()),
        fleet_key_file: crate::config::fleet_key_file(flags, file.fleet_key_file, base_dir),
        speedup,
        timeout_s: flags.timeout_s.or(file.timeout_s).unwrap_or(DEFAULT_TIMEOUT_S),
        out: flags.out.clone().or(file.out).unwrap_or_else(|| PathBuf::from(default_out)),
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn a_resolved_partition_config_resolves_to_the_same_settings() {
        let flags = Overrides {
            mission: Some("partition".into()),
            algorithm: Some("kh".into()),
            robots: Some(4),
            seed: Some(3),
            kills: vec!["1@walls".into()],
            ..Overrides::default()
        };
        let file = ConfigFile {
            partition: Some(PartitionFile { start: Some([3, 4]), ground_truth: Some("gt.png".into()), ..PartitionFile::default() }),
            fleet_key_file: Some("fleet.key".into()),
            ..ConfigFile::default()
        };
        let resolved = resolve(file, &flags, Path::new("/plans"), "o").unwrap();
        assert_eq!(resolved.fleet_key_file.as_deref(), Some(Path::new("/plans/fleet.key")));
        let text = toml::to_string_pretty(&resolved).unwrap();
        let again = crate::config::tests::read_back("partition", &text);
        assert!(again.resolved, "not resolved:\n{text}");
        assert_eq!(resolve(again.file, &Overrides::default(), Path::new(""), "elsewhere").unwrap(), resolved);
    }
}
