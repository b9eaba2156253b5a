//! Run configuration: the TOML file, the command-line flags that override it, and the resolved
//! settings a run actually uses (written back as `config.resolved.toml`).
//!
//! Every setting has a default, so the file is optional. Unknown keys and wrong types are errors
//! that name the key. Flags override the file; `--kill` replaces the file's fault schedule and
//! `--no-faults` clears it.

use std::path::{Path, PathBuf};

use coord::coverage::fast::{FastTiming, PreferredDirection, TimingBasis, TimingComponents};
use coord::coverage::node::{Algorithm, AlgorithmParams};
use coord::coverage::Rank;
use coord::grid::Cell;
use serde::{Deserialize, Serialize};
use sim_host::{FaultSchedule, Kill, KillEvery};
use wire::transport::TransportKind;

/// Why a configuration is unusable.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {cause}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// The file is not valid TOML for this schema (unknown key, wrong type, ...).
    #[error("invalid config {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's explanation, naming the key.
        message: String,
    },
    /// A value is out of range or inconsistent.
    #[error("invalid setting: {0}")]
    Invalid(String),
}

/// The config file's schema. Every key is optional.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    /// `coverage` (the default), `formation` (thesis chapter 3; its keys are in `[formation]`) or
    /// `partition` (chapter 6; its keys are in `[partition]`).
    pub mission: Option<String>,
    /// `yamauchi`, `burgard`, `puig`, `cac`, `bsa`, `bsa-cm`, `bsa-cmi` or `fast`.
    pub algorithm: Option<String>,
    /// Parameters the thesis leaves open, per algorithm: `[params.burgard]`, `[params.cac]`, ...
    /// (see docs/algorithms.md).
    pub params: Option<AlgorithmParams>,
    /// A shipped map's name (`office`, `outdoor`, `free-world`, `tiny-rooms`) or a `.map` path,
    /// relative to the config file.
    pub map: Option<String>,
    /// Downsamples the map to robot-footprint cells: metres per cell for a ROS map_server
    /// `.yaml`, map cells per side (a whole number) for a `.map`.
    pub cell_size: Option<f64>,
    /// Team size.
    pub robots: Option<u16>,
    /// Seeds the start cells.
    pub seed: Option<u64>,
    /// Start cells `[[row, col], ...]`, one per rank; drawn from the seed when absent.
    pub starts: Option<Vec<[u16; 2]>>,
    /// `iceoryx2` or `tcp` (live runs only).
    pub transport: Option<TransportKind>,
    /// TCP listen address for the processes started here (default 127.0.0.1).
    pub bind: Option<String>,
    /// θ_P: `north`, `south`, `east` or `west`.
    pub preferred_direction: Option<PreferredDirection>,
    /// Stop (incomplete) after this many iterations.
    pub max_iterations: Option<u64>,
    /// Stop (incomplete) after this many seconds (wall clock live, virtual when simulated).
    pub timeout_s: Option<u64>,
    /// Output directory.
    pub out: Option<PathBuf>,
    /// Timing of moves, tokens and timeouts.
    pub timing: Option<TimingFile>,
    /// The fault schedule.
    pub faults: Option<FaultsFile>,
    /// Per-rank overrides, e.g. `{ rank = 3, remote = true }`.
    pub nodes: Option<Vec<NodeFile>>,
    /// `[formation]`: the formation mission's settings (see `formation::config`).
    pub formation: Option<crate::formation::config::FormationFile>,
    /// `[partition]`: the partition mission's settings (see `partition::config`).
    pub partition: Option<crate::partition::config::PartitionFile>,
}

/// `[timing]`: thesis 5.9.2's components of τ1 and τ2, and the host's pacing.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingFile {
    /// Duration of one step.
    pub move_ms: Option<u64>,
    /// How long a robot holds the token (its critical-section time).
    pub token_hold_ms: Option<u64>,
    /// One-way message delay on the simulated host.
    pub message_latency_ms: Option<u64>,
    /// t1: a token round.
    pub t1_ms: Option<f64>,
    /// t2: one move.
    pub t2_ms: Option<f64>,
    /// t3: a message round trip.
    pub t3_ms: Option<f64>,
    /// t4: ring re-formation time.
    pub t4_ms: Option<f64>,
    /// The scheduling allowance added to τ1 and τ2.
    pub scheduling_slack_ms: Option<f64>,
    /// Floor under τ1.
    pub token_timeout_floor_ms: Option<u64>,
    /// Floor under τ2.
    pub beacon_timeout_floor_ms: Option<u64>,
}

/// `[faults]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultsFile {
    /// `[[faults.kill]]` entries.
    pub kill: Option<Vec<Kill>>,
    /// Kill a random robot every this many iterations (thesis 5.9.1: 250).
    pub kill_every: Option<u64>,
}

/// `[[nodes]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeFile {
    /// The rank.
    pub rank: u16,
    /// Started by hand on another host instead of by the orchestrator.
    #[serde(default)]
    pub remote: bool,
    /// TCP address (`HOST:PORT`) at which the others reach this node; for a remote node, an
    /// address of its host. Default: the `bind` address with a free port.
    pub address: Option<String>,
}

/// Flags that override the file (see the CLI).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Overrides {
    /// Mission: `coverage` (the default), `formation` or `partition`.
    #[arg(long)]
    pub mission: Option<String>,
    /// Algorithm: yamauchi, burgard, puig, cac, bsa, bsa-cm, bsa-cmi or fast (coverage); state,
    /// dk, leader or token (formation).
    #[arg(long)]
    pub algorithm: Option<String>,
    /// A shipped map's name, a Moving AI `.map` path or a ROS map_server `.yaml` path.
    #[arg(long)]
    pub map: Option<String>,
    /// Downsample the map: metres per cell (ROS maps) or map cells per side (`.map`).
    #[arg(long)]
    pub cell_size: Option<f64>,
    /// Team size.
    #[arg(long)]
    pub robots: Option<u16>,
    /// Seed for the start cells.
    #[arg(long)]
    pub seed: Option<u64>,
    /// `iceoryx2` or `tcp`.
    #[arg(long)]
    pub transport: Option<TransportKind>,
    /// SIGKILL rank R when iteration I begins: `R@I`; `R@I:token` kills it while it holds the
    /// token. Repeatable; replaces the config's faults.
    #[arg(long = "kill", value_name = "RANK@ITERATION")]
    pub kills: Vec<String>,
    /// Clear the fault schedule.
    #[arg(long)]
    pub no_faults: bool,
    /// Stop (incomplete) after this many iterations.
    #[arg(long)]
    pub max_iterations: Option<u64>,
    /// Stop (incomplete) after this many seconds.
    #[arg(long = "timeout", value_name = "SECONDS")]
    pub timeout_s: Option<u64>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// TCP listen address for the processes started here.
    #[arg(long)]
    pub bind: Option<String>,
    /// Duration of one step in milliseconds.
    #[arg(long)]
    pub move_ms: Option<u64>,
    /// Print the metrics object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
    /// Formation: DK's activation probability P_r (0 means one robot per tick).
    #[arg(long)]
    pub activation_probability: Option<f64>,
    /// Formation: `best`, `random`, `worst` or `scattered`.
    #[arg(long)]
    pub placement: Option<String>,
    /// Formation: the placement circle's diameter in metres.
    #[arg(long, value_name = "METRES")]
    pub diameter: Option<f64>,
    /// Formation, live: world seconds per wall-clock second.
    #[arg(long)]
    pub speedup: Option<f64>,
    /// Formation: stop (not converged) after this many activations.
    #[arg(long)]
    pub max_activations: Option<u64>,
    /// Formation: where robots' views come from, `truth` (the world's poses, the default) or
    /// `camera` (only the overhead-camera localizer's decoded frames).
    #[arg(long)]
    pub localization: Option<String>,
    /// Formation, camera runs: write every rendered frame as PNG, with the true poses as JSON
    /// beside it, into this directory.
    #[arg(long, value_name = "DIR")]
    pub save_frames: Option<PathBuf>,
}

/// Every setting of a run, as used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Resolved {
    /// The project version and commit that ran.
    pub version: String,
    /// Mission.
    pub mission: String,
    /// Algorithm.
    pub algorithm: Algorithm,
    /// Its parameters.
    pub params: AlgorithmParams,
    /// The map as given (name or path).
    pub map: String,
    /// The map's downsampling, if any.
    pub cell_size: Option<f64>,
    /// Team size.
    pub robots: u16,
    /// Seed.
    pub seed: u64,
    /// Start cells `[row, col]` by rank.
    pub starts: Vec<[u16; 2]>,
    /// Transport (live runs).
    pub transport: TransportKind,
    /// TCP listen address.
    pub bind: String,
    /// θ_P.
    pub preferred_direction: PreferredDirection,
    /// Iteration cap.
    pub max_iterations: u64,
    /// Time cap in seconds.
    pub timeout_s: u64,
    /// Output directory.
    pub out: PathBuf,
    /// Step duration.
    pub move_ms: u64,
    /// Token hold time.
    pub token_hold_ms: u64,
    /// Simulated one-way message delay.
    pub message_latency_ms: u64,
    /// What τ1 and τ2 are computed from (eqs. 5.4-5.5); the hop time comes from the host.
    pub timing_basis: TimingBasis,
    /// Faults.
    pub faults: FaultSchedule,
    /// Ranks started by hand elsewhere.
    pub remote_ranks: Vec<u16>,
    /// Fixed TCP addresses of nodes, `[rank, "HOST:PORT"]`.
    pub node_addresses: Vec<(u16, String)>,
}

impl Resolved {
    /// τ1 and τ2 for a fleet whose messages take `hop_ms` between two nodes.
    pub fn timing(&self, hop_ms: f64) -> FastTiming {
        self.timing_basis.timing(hop_ms)
    }

    /// τ1 and τ2 on the simulated host, whose hop is its configured latency.
    pub fn simulated_timing(&self) -> FastTiming {
        self.timing(self.message_latency_ms as f64)
    }

    /// Start cells.
    pub fn start_cells(&self) -> Vec<Cell> {
        self.starts.iter().map(|[r, c]| Cell::new(*r, *c)).collect()
    }
}

/// The scheduling allowance added to τ1 and τ2 unless `[timing] scheduling_slack_ms` says
/// otherwise: on a 2-core machine busy with other processes a node can be descheduled for tens of
/// milliseconds, rarely for a few hundred; a robot silent for that long is suspected, and one
/// whose process died is reported by the supervisor at once anyway.
pub const DEFAULT_SCHEDULING_SLACK_MS: f64 = 200.0;

/// Reads a config file.
pub fn read_file(path: &Path) -> Result<ConfigFile, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|cause| ConfigError::Read { path: path.to_owned(), cause })?;
    toml::from_str(&text).map_err(|e| ConfigError::Parse { path: path.to_owned(), message: e.to_string().trim().to_owned() })
}

/// Parses `R@I` or `R@I:token`.
pub fn parse_kill(text: &str) -> Result<Kill, ConfigError> {
    let bad = || ConfigError::Invalid(format!("--kill {text:?}: expected RANK@ITERATION or RANK@ITERATION:token"));
    let (spec, holding) = match text.split_once(':') {
        Some((spec, "token")) => (spec, true),
        Some(_) => return Err(bad()),
        None => (text, false),
    };
    let (rank, iteration) = spec.split_once('@').ok_or_else(bad)?;
    Ok(Kill {
        rank: Rank(rank.trim().parse().map_err(|_| bad())?),
        at_iteration: iteration.trim().parse().map_err(|_| bad())?,
        while_holding_token: holding,
    })
}

/// Merges file and flags into the settings of a run; `starts` are filled in later, once the map
/// is known. `base_dir` resolves relative map paths in the file.
pub fn resolve(file: ConfigFile, flags: &Overrides, base_dir: &Path, default_out: &str) -> Result<Resolved, ConfigError> {
    let mission = flags.mission.clone().or(file.mission).unwrap_or_else(|| "coverage".into());
    if mission != "coverage" {
        return Err(ConfigError::Invalid(format!("unknown mission {mission:?}: expected coverage, formation or partition")));
    }
    let formation_only = [
        ("[formation]", file.formation.is_some()),
        ("[partition]", file.partition.is_some()),
        ("--activation-probability", flags.activation_probability.is_some()),
        ("--placement", flags.placement.is_some()),
        ("--diameter", flags.diameter.is_some()),
        ("--speedup", flags.speedup.is_some()),
        ("--max-activations", flags.max_activations.is_some()),
    ];
    if let Some((key, _)) = formation_only.iter().find(|(_, set)| *set) {
        return Err(ConfigError::Invalid(format!("{key} is a formation setting; add --mission formation")));
    }
    let algorithm_name = flags.algorithm.clone().or(file.algorithm).unwrap_or_else(|| "fast".into());
    let algorithm = Algorithm::parse(&algorithm_name).ok_or_else(|| {
        let known: Vec<&str> = Algorithm::ALL.iter().map(|a| a.name()).collect();
        ConfigError::Invalid(format!("unknown algorithm {algorithm_name:?}: expected one of {}", known.join(", ")))
    })?;
    let map = match (&flags.map, file.map) {
        (Some(flag), _) => flag.clone(),
        (None, Some(from_file)) if crate::maps::is_shipped(&from_file) => from_file,
        (None, Some(from_file)) => base_dir.join(from_file).display().to_string(),
        (None, None) => "office".into(),
    };
    let robots = flags.robots.or(file.robots).unwrap_or(4);
    if robots == 0 {
        return Err(ConfigError::Invalid("robots must be at least 1".into()));
    }
    let timing = file.timing.unwrap_or_default();
    let move_ms = flags.move_ms.or(timing.move_ms).unwrap_or(5);
    let token_hold_ms = timing.token_hold_ms.unwrap_or(0);
    // Eqs. 5.4 and 5.5 from the team, the step, the hold and (given by the host at start) the hop
    // time; the scheduling allowance is what a loaded 2-core machine may deschedule a process
    // for without it being taken for dead (docs/algorithms.md, FAST item 15b).
    let slack_ms = timing.scheduling_slack_ms.unwrap_or(DEFAULT_SCHEDULING_SLACK_MS);
    for (key, value) in [
        ("scheduling_slack_ms", Some(slack_ms)),
        ("t1_ms", timing.t1_ms),
        ("t2_ms", timing.t2_ms),
        ("t3_ms", timing.t3_ms),
        ("t4_ms", timing.t4_ms),
    ] {
        if let Some(v) = value {
            if !v.is_finite() || v < 0.0 {
                return Err(ConfigError::Invalid(format!("[timing] {key} = {v}: expected a non-negative number of milliseconds")));
            }
        }
    }
    let timing_basis = TimingBasis {
        team_size: robots,
        move_ms: move_ms as f64,
        hold_ms: token_hold_ms as f64,
        slack_ms,
        given: TimingComponents { t1_ms: timing.t1_ms, t2_ms: timing.t2_ms, t3_ms: timing.t3_ms, t4_ms: timing.t4_ms },
        floors: FastTiming {
            token_timeout_ms: timing.token_timeout_floor_ms.unwrap_or(0),
            beacon_timeout_ms: timing.beacon_timeout_floor_ms.unwrap_or(0),
        },
    };

    let mut faults = FaultSchedule::default();
    if let Some(f) = file.faults {
        faults.kills = f.kill.unwrap_or_default();
        faults.every = f.kill_every.map(|iterations| KillEvery { iterations, seed: 0 });
    }
    if !flags.kills.is_empty() {
        faults = FaultSchedule { kills: flags.kills.iter().map(|k| parse_kill(k)).collect::<Result<_, _>>()?, every: None };
    }
    if flags.no_faults {
        faults = FaultSchedule::default();
    }
    let seed = flags.seed.or(file.seed).unwrap_or(1);
    if let Some(every) = &mut faults.every {
        every.seed = seed;
    }
    for kill in &faults.kills {
        if kill.rank.0 >= robots {
            return Err(ConfigError::Invalid(format!("a fault kills rank {}, but the team has ranks 0..{}", kill.rank.0, robots - 1)));
        }
    }
    let mut remote_ranks = Vec::new();
    let mut node_addresses = Vec::new();
    for node in file.nodes.unwrap_or_default() {
        if let Some(address) = &node.address {
            if address.parse::<std::net::SocketAddr>().is_err() {
                return Err(ConfigError::Invalid(format!("[[nodes]] rank {}: address {address:?} is not HOST:PORT", node.rank)));
            }
            node_addresses.push((node.rank, address.clone()));
        }
        if node.rank >= robots {
            return Err(ConfigError::Invalid(format!("[[nodes]] names rank {}, but the team has ranks 0..{}", node.rank, robots - 1)));
        }
        if node.remote {
            remote_ranks.push(node.rank);
        }
    }
    if let Some(starts) = &file.starts {
        if starts.len() != usize::from(robots) {
            return Err(ConfigError::Invalid(format!("starts lists {} cells for {robots} robots", starts.len())));
        }
    }
    Ok(Resolved {
        version: crate::version(),
        mission,
        algorithm,
        params: file.params.unwrap_or_default(),
        map,
        cell_size: flags.cell_size.or(file.cell_size),
        robots,
        seed,
        starts: file.starts.unwrap_or_default(),
        transport: flags.transport.or(file.transport).unwrap_or(TransportKind::Iceoryx2),
        bind: flags.bind.clone().or(file.bind).unwrap_or_else(|| "127.0.0.1".into()),
        preferred_direction: file.preferred_direction.unwrap_or_default(),
        max_iterations: flags.max_iterations.or(file.max_iterations).unwrap_or(20_000),
        timeout_s: flags.timeout_s.or(file.timeout_s).unwrap_or(300),
        out: flags.out.clone().or(file.out).unwrap_or_else(|| PathBuf::from(default_out)),
        move_ms,
        token_hold_ms,
        message_latency_ms: timing.message_latency_ms.unwrap_or(1),
        timing_basis,
        faults,
        remote_ranks,
        node_addresses,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ConfigFile, String> {
        toml::from_str(text).map_err(|e: toml::de::Error| e.to_string())
    }

    #[test]
    fn unknown_keys_and_wrong_types_name_the_key() {
        let err = parse("robts = 4").unwrap_err();
        assert!(err.contains("robts"), "{err}");
        let err = parse("robots = \"four\"").unwrap_err();
        assert!(err.contains("robots"), "{err}");
        let err = parse("[timing]\nmove = 3").unwrap_err();
        assert!(err.contains("move"), "{err}");
    }

    #[test]
    fn the_fidelity_switches_parse_and_their_misspellings_are_named() {
        use coord::coverage::{burgard, fast, yamauchi};
        let file = parse(
            "[params.burgard]\nutility = \"printed\"\n[params.yamauchi]\ntarget = \"centroid\"\n[params.fast]\nreselect = \"every-section\"\n",
        )
        .unwrap();
        let params = file.params.unwrap();
        assert_eq!(params.burgard.utility, burgard::Utility::Printed);
        assert_eq!(params.yamauchi.target, yamauchi::Target::Centroid);
        assert_eq!(params.fast.reselect, fast::Reselect::EverySection);
        // The defaults are the behaviour before the switches existed.
        let defaults = coord::coverage::node::AlgorithmParams::default();
        assert_eq!(defaults.burgard.utility, burgard::Utility::Burgard2005);
        assert_eq!(defaults.yamauchi.target, yamauchi::Target::Cell);
        assert_eq!(defaults.fast.reselect, fast::Reselect::OnArrival);
        let err = parse("[params.fast]\nreselct = \"every-section\"").unwrap_err();
        assert!(err.contains("reselct"), "{err}");
        let err = parse("[params.fast]\nreselect = \"always\"").unwrap_err();
        assert!(err.contains("always") || err.contains("every-section"), "{err}");
        let err = parse("[params.burgard]\nutility = \"printd\"").unwrap_err();
        assert!(err.contains("printd") || err.contains("printed"), "{err}");
    }

    #[test]
    fn flags_override_the_file_and_kill_replaces_faults() {
        let file = parse("robots = 3\nseed = 9\n[faults]\nkill_every = 250\n[[faults.kill]]\nrank = 1\nat_iteration = 5").unwrap();
        let flags = Overrides { robots: Some(5), kills: vec!["2@10:token".into()], ..Overrides::default() };
        let resolved = resolve(file, &flags, Path::new("."), "runs/x").unwrap();
        assert_eq!(resolved.robots, 5);
        assert_eq!(resolved.seed, 9);
        assert_eq!(resolved.faults.kills, vec![Kill { rank: Rank(2), at_iteration: 10, while_holding_token: true }]);
        assert!(resolved.faults.every.is_none());
        let cleared = resolve(
            ConfigFile::default(),
            &Overrides { no_faults: true, kills: vec!["1@1".into()], ..Overrides::default() },
            Path::new("."),
            "o",
        )
        .unwrap();
        assert!(cleared.faults.is_empty());
    }

    #[test]
    fn bad_values_are_refused() {
        assert!(parse_kill("x@1").is_err());
        assert!(parse_kill("1@2:later").is_err());
        let zero = resolve(ConfigFile { robots: Some(0), ..ConfigFile::default() }, &Overrides::default(), Path::new("."), "o");
        assert!(zero.unwrap_err().to_string().contains("at least 1"));
        let out_of_team = resolve(
            ConfigFile::default(),
            &Overrides { robots: Some(2), kills: vec!["5@1".into()], ..Overrides::default() },
            Path::new("."),
            "o",
        );
        assert!(out_of_team.unwrap_err().to_string().contains("rank 5"));
    }

    #[test]
    fn timeouts_follow_the_fleet_without_a_second_scale_floor() {
        let resolved = resolve(ConfigFile::default(), &Overrides::default(), Path::new("."), "o").unwrap();
        // 4 robots, 5 ms steps, no hold, the simulated 1 ms hop: t1 = 4, t2 = 5, t3 = 2, t4 = 6.
        assert_eq!(resolved.simulated_timing(), FastTiming { token_timeout_ms: 4 + 5 + 200, beacon_timeout_ms: 2 + 6 + 200 });
        let file = parse("[timing]\nmove_ms = 6000\nscheduling_slack_ms = 0\n").unwrap();
        let slow = resolve(file, &Overrides::default(), Path::new("."), "o").unwrap();
        assert_eq!(slow.timing(0.5), FastTiming { token_timeout_ms: 6002, beacon_timeout_ms: 4 });
        let floored = parse("[timing]\ntoken_timeout_floor_ms = 1500\nbeacon_timeout_floor_ms = 500\n").unwrap();
        let floored = resolve(floored, &Overrides::default(), Path::new("."), "o").unwrap();
        assert_eq!(floored.timing(0.1), FastTiming { token_timeout_ms: 1500, beacon_timeout_ms: 500 });
        let negative = parse("[timing]\nt1_ms = -3.0\n").unwrap();
        let err = resolve(negative, &Overrides::default(), Path::new("."), "o").unwrap_err().to_string();
        assert!(err.contains("t1_ms"), "{err}");
    }
}
