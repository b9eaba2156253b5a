//! Run configuration: the TOML file, the command-line flags that override it, and the resolved
//! settings a run actually uses (written back as `config.resolved.toml`).
//!
//! Every setting has a default, so the file is optional. Unknown keys and wrong types are errors
//! that name the key. Flags override the file; `--kill` replaces the file's fault schedule and
//! `--no-faults` clears it.

use std::path::{Path, PathBuf};

use coord::coverage::fast::{FastTiming, PreferredDirection, TimingBasis, TimingComponents};
use coord::coverage::node::{Algorithm, AlgorithmParams};
use coord::grid::Cell;
use coord::host::faults::{self as fault_grammar, FaultSpecError};
use coord::trace::TraceLevel;
use serde::{Deserialize, Serialize};
use sim_host::{FaultSchedule, Kill, KillEvery, NetworkFaults};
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
    /// A fault flag or `[faults]` entry does not follow the fault grammar (docs/interface.md).
    #[error("invalid fault: {0}")]
    Fault(#[from] FaultSpecError),
    /// The `[params.*]` ask for a combination no algorithm can honour (the message names the
    /// key and says why).
    #[error(transparent)]
    Params(#[from] coord::coverage::node::ParamsError),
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
    /// The fleet secret (a file of mode 0600) every TCP connection is authenticated with;
    /// required when the fleet is reachable beyond this host (docs/reliability.md, security).
    /// Relative to the config file. Only its path is recorded, never its contents.
    pub fleet_key_file: Option<PathBuf>,
    /// θ_P: `north`, `south`, `east` or `west`.
    pub preferred_direction: Option<PreferredDirection>,
    /// Stop (incomplete) after this many iterations.
    pub max_iterations: Option<u64>,
    /// Stop (incomplete) after this many seconds (wall clock live, virtual when simulated).
    pub timeout_s: Option<u64>,
    /// Output directory.
    pub out: Option<PathBuf>,
    /// How much of the trace `trace.jsonl` holds: `full` (the default), `events` or `none`.
    pub trace: Option<TraceLevel>,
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
    /// Kills in the `--kill` grammar, `R@MOMENT[:token]` (an iteration or `Ts` world seconds).
    pub kill_at: Option<Vec<String>>,
    /// Freezes in the `--freeze` grammar, `R@MOMENT+MS` or `R@I:token+MS`.
    pub freeze: Option<Vec<String>>,
    /// Restarts in the `--restart` grammar, `R@MOMENT` (an iteration or `Ts` world seconds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart: Option<Vec<String>>,
    /// `[faults.network]`: delay, duplication, reordering, loss and cuts in time windows
    /// (simulated host only).
    pub network: Option<NetworkFaults>,
    /// `simulate` checks the fault search's invariants on the run and fails (exit 1) naming the
    /// first broken one (the replay configs of `fuzz-faults` set it).
    pub check_invariants: Option<bool>,
    /// Simulated host only: the supervisor's death notice (`PeerDown`, naming the incarnation
    /// that died) reaches every survivor this many ms after a kill or a restart, as a live
    /// fleet's orchestrator sends it when it reaps the process. Absent: no notice, the thesis's
    /// setting (5.9.1 has no failure detector). A live fleet always has its supervisor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub death_notice_ms: Option<u64>,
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
    /// The robot's body, when it is not the world's: `{ kind = "epuck", port = "/dev/rfcomm0" }`
    /// (docs/bridge.md). `simulate` simulates it as an ordinary body.
    pub body: Option<BodyFile>,
}

/// A body other than the one the world-server simulates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum BodyFile {
    /// The world's simulated body (the default).
    World,
    /// An e-puck (version 1, stock SerCom firmware) on a serial port.
    Epuck {
        /// The serial port (`/dev/rfcomm0`, `/dev/ttyUSB0`, an emulator's link), relative to
        /// the config file.
        port: PathBuf,
        /// The marker it wears for the overhead camera; unused in grid missions, which have no
        /// camera: their pose comes from the robot's step counters.
        marker_id: Option<u16>,
        /// Side of a grid cell on the floor, metres (default 0.1).
        cell_m: Option<f64>,
        /// The controller's period, milliseconds (default 20).
        control_ms: Option<u64>,
        /// A move not finished within this many milliseconds fails the robot (default 30000).
        move_limit_ms: Option<u64>,
        /// The bridge process that holds the port stops the robot when nothing came from its
        /// robot-node for this many milliseconds (default 300; docs/bridge.md).
        heartbeat_ms: Option<u64>,
    },
    /// A robot with its own controller behind the robot bridge protocol
    /// (docs/bridge-protocol.md), reached over TCP.
    Bridge {
        /// Its adapter's address, `HOST:PORT`.
        address: String,
        /// Side of a grid cell on the floor, metres (default 0.1).
        cell_m: Option<f64>,
        /// A move not finished within this many milliseconds fails the robot (default 30000).
        move_limit_ms: Option<u64>,
    },
}

/// How long an e-puck may take for one diagonal step of a `cell_m` grid under the bridge's
/// default controller, milliseconds ([`bridge::controller::ControllerConfig::move_time_bound`]).
pub fn epuck_step_bound_ms(cell_m: f64, control_ms: u64) -> f64 {
    let config = bridge::controller::ControllerConfig::default();
    config.move_time_bound(cell_m * std::f64::consts::SQRT_2, std::time::Duration::from_millis(control_ms)).as_secs_f64() * 1000.0
}

impl BodyFile {
    /// The robot-node flags that select this body; a robot bridge connection is authenticated
    /// with the fleet secret when the fleet has one.
    ///
    /// An e-puck is reached through the bridge process holding its port when `held` names that
    /// process's socket (what the orchestrator does), else through its port directly.
    pub fn robot_node_args(&self, fleet_key_file: Option<&Path>, held: Option<&Path>) -> Vec<String> {
        match self {
            BodyFile::World => Vec::new(),
            BodyFile::Bridge { address, cell_m, move_limit_ms } => {
                let mut args = vec!["--bridge".to_owned(), address.clone()];
                if let Some(path) = fleet_key_file {
                    args.extend(["--bridge-key-file".to_owned(), path.display().to_string()]);
                }
                let options = [("--cell-m", cell_m.map(|v| v.to_string())), ("--move-limit-ms", move_limit_ms.map(|v| v.to_string()))];
                for (flag, value) in options {
                    if let Some(value) = value {
                        args.extend([flag.to_owned(), value]);
                    }
                }
                args
            }
            BodyFile::Epuck { port, cell_m, control_ms, move_limit_ms, heartbeat_ms, .. } => {
                let mut args = match held {
                    Some(socket) => vec![
                        "--epuck-socket".to_owned(),
                        socket.display().to_string(),
                        "--heartbeat-ms".to_owned(),
                        heartbeat_ms.unwrap_or(bridge::hold::DEFAULT_HEARTBEAT_TIMEOUT.as_millis() as u64).to_string(),
                    ],
                    None => vec!["--epuck".to_owned(), port.display().to_string()],
                };
                let options = [
                    ("--cell-m", cell_m.map(|v| v.to_string())),
                    ("--control-ms", control_ms.map(|v| v.to_string())),
                    ("--move-limit-ms", move_limit_ms.map(|v| v.to_string())),
                ];
                for (flag, value) in options {
                    if let Some(value) = value {
                        args.extend([flag.to_owned(), value]);
                    }
                }
                args
            }
        }
    }
}

impl BodyFile {
    /// An e-puck's heartbeat timeout as the config gives it.
    pub fn heartbeat_ms(&self) -> Option<u64> {
        match self {
            BodyFile::Epuck { heartbeat_ms, .. } => *heartbeat_ms,
            _ => None,
        }
    }
}

/// Flags that override the file (see the CLI).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Overrides {
    /// Mission: `coverage` (the default), `formation` or `partition`.
    #[arg(long, value_parser = crate::command_line::missions())]
    pub mission: Option<String>,
    /// Algorithm: yamauchi, burgard, puig, cac, bsa, bsa-cm, bsa-cmi or fast (coverage); state,
    /// dk, leader or token (formation); mbcp, kh or darp (partition).
    #[arg(long, value_parser = crate::command_line::algorithms())]
    pub algorithm: Option<String>,
    /// A shipped map's name, a Moving AI `.map` path or a ROS map_server `.yaml` path.
    #[arg(long, help = crate::command_line::map_help())]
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
    /// Live runs (`run`, `demo`): `iceoryx2` or `tcp`.
    #[arg(long, value_parser = crate::command_line::transports())]
    pub transport: Option<TransportKind>,
    /// SIGKILL rank R when iteration I begins: `R@I`; `R@I:token` kills it while it holds the
    /// token; `R@Ts` at world time T seconds (`2.5s`); formation: `R@converged`. Repeatable;
    /// with --freeze and --kill-every, replaces the config's faults.
    #[arg(long = "kill", value_name = "RANK@MOMENT")]
    pub kills: Vec<String>,
    /// Freeze rank R at MOMENT for MS milliseconds (live: SIGSTOP, then SIGCONT): `R@I+MS`,
    /// `R@Ts+MS`, or `R@I:token+MS` (frozen holding the token). Repeatable.
    #[arg(long = "freeze", value_name = "RANK@MOMENT+MS")]
    pub freezes: Vec<String>,
    /// Restart rank R at MOMENT (coverage): kill it, then start a fresh process of the same rank
    /// at once, a new incarnation that joins the running fleet (FAST: docs/algorithms.md, joining
    /// robots): `R@I` or `R@Ts`. Repeatable.
    #[arg(long = "restart", value_name = "RANK@MOMENT")]
    pub restarts: Vec<String>,
    /// Kill a pseudo-random robot every K iterations, never the last (thesis 5.9.1);
    /// `kill-every:K` is the same.
    #[arg(long = "kill-every", value_name = "K")]
    pub kill_every: Option<String>,
    /// Clear the fault schedule.
    #[arg(long)]
    pub no_faults: bool,
    /// run: skip the sim-to-real check of bridged robots (`orchestrator check`).
    #[arg(long)]
    pub no_check: bool,
    /// TCP: the fleet secret (a file of mode 0600); required for a fleet reachable beyond this
    /// host.
    #[arg(long)]
    pub fleet_key_file: Option<PathBuf>,
    /// Stop (incomplete) after this many iterations.
    #[arg(long)]
    pub max_iterations: Option<u64>,
    /// Stop (incomplete) after this many seconds.
    #[arg(long = "timeout", value_name = "SECONDS")]
    pub timeout_s: Option<u64>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// What `trace.jsonl` holds: `full` (every record, the default), `events` (no per-step
    /// records: kills, freezes, rings, completion) or `none` (no file); metrics are the same.
    #[arg(long, value_parser = crate::command_line::trace_levels())]
    pub trace: Option<TraceLevel>,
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
    #[arg(long, value_parser = crate::command_line::placements())]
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
    #[arg(long, value_parser = crate::command_line::localizations())]
    pub localization: Option<String>,
    /// Formation, camera runs: write every rendered frame as PNG, with the true poses as JSON
    /// beside it, into this directory.
    #[arg(long, value_name = "DIR")]
    pub save_frames: Option<PathBuf>,
    /// Formation, STATE, simulated: which `phi_main` the robots run: `corrected` (the default),
    /// `printed` (Algorithm 3.1 as printed) or `printed-completed` (printed, plus the branch it
    /// lacks); docs/algorithms.md.
    #[arg(long, value_parser = crate::command_line::state_rules())]
    pub state_rule: Option<String>,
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
    /// What `trace.jsonl` holds (written only when not `full`, so the default config reads as
    /// before).
    #[serde(default, skip_serializing_if = "is_full_trace")]
    pub trace: TraceLevel,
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
    /// Network faults (simulated host only).
    #[serde(default, skip_serializing_if = "NetworkFaults::is_empty")]
    pub network: NetworkFaults,
    /// Check the fault search's invariants after a simulated run.
    #[serde(default)]
    pub check_invariants: bool,
    /// The simulated supervisor's death-notice delay (`[faults] death_notice_ms`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub death_notice_ms: Option<u64>,
    /// Ranks started by hand elsewhere.
    pub remote_ranks: Vec<u16>,
    /// Fixed TCP addresses of nodes, `[rank, "HOST:PORT"]`.
    pub node_addresses: Vec<(u16, String)>,
    /// The fleet secret's file (its path; the secret never leaves the file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fleet_key_file: Option<PathBuf>,
    /// Ranks whose body is not the world's (live runs; `simulate` simulates them as ordinary
    /// bodies), ports resolved against the config file's folder.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bodies: Vec<(u16, BodyFile)>,
    /// A ROS map's frame (filled in once the map is loaded, like `starts`; derived from the map,
    /// so not written): metrics.json then also gives the start cells in metres.
    #[serde(skip)]
    pub map_frame: Option<crate::maps::MapFrame>,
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

    /// The config that resolves to these settings again (with an empty base folder, since every
    /// path in them is already resolved): what `run|simulate DIR/config.resolved.toml` runs.
    pub fn to_config_file(&self) -> ConfigFile {
        use fault_grammar::Moment;
        let faults = &self.faults;
        let kill_at: Vec<String> = faults.timed_kills.iter().map(|k| format!("{}@{}", k.rank, Moment::WorldMs(k.at_ms))).collect();
        let freeze: Vec<String> = faults
            .freezes
            .iter()
            .map(|f| format!("{}@{}{}+{}", f.rank, f.at, if f.while_holding_token { ":token" } else { "" }, f.duration_ms))
            .collect();
        let restart: Vec<String> = faults.restarts.iter().map(|r| format!("{}@{}", r.rank, r.at)).collect();
        let mut ranks: Vec<u16> = self.remote_ranks.clone();
        ranks.extend(self.node_addresses.iter().map(|(rank, _)| *rank));
        ranks.extend(self.bodies.iter().map(|(rank, _)| *rank));
        ranks.sort_unstable();
        ranks.dedup();
        let nodes: Vec<NodeFile> = ranks
            .into_iter()
            .map(|rank| NodeFile {
                rank,
                remote: self.remote_ranks.contains(&rank),
                address: self.node_addresses.iter().find(|(r, _)| *r == rank).map(|(_, a)| a.clone()),
                body: self.bodies.iter().find(|(r, _)| *r == rank).map(|(_, b)| b.clone()),
            })
            .collect();
        let basis = &self.timing_basis;
        ConfigFile {
            mission: Some(self.mission.clone()),
            algorithm: Some(self.algorithm.name().to_owned()),
            params: Some(self.params.clone()),
            map: Some(self.map.clone()),
            cell_size: self.cell_size,
            robots: Some(self.robots),
            seed: Some(self.seed),
            starts: (!self.starts.is_empty()).then(|| self.starts.clone()),
            transport: Some(self.transport),
            bind: Some(self.bind.clone()),
            fleet_key_file: self.fleet_key_file.clone(),
            preferred_direction: Some(self.preferred_direction),
            max_iterations: Some(self.max_iterations),
            timeout_s: Some(self.timeout_s),
            out: Some(self.out.clone()),
            trace: Some(self.trace),
            timing: Some(TimingFile {
                move_ms: Some(self.move_ms),
                token_hold_ms: Some(self.token_hold_ms),
                message_latency_ms: Some(self.message_latency_ms),
                t1_ms: basis.given.t1_ms,
                t2_ms: basis.given.t2_ms,
                t3_ms: basis.given.t3_ms,
                t4_ms: basis.given.t4_ms,
                scheduling_slack_ms: Some(basis.slack_ms),
                token_timeout_floor_ms: Some(basis.floors.token_timeout_ms),
                beacon_timeout_floor_ms: Some(basis.floors.beacon_timeout_ms),
            }),
            faults: Some(FaultsFile {
                kill: (!faults.kills.is_empty()).then(|| faults.kills.clone()),
                kill_every: faults.every.map(|every| every.iterations),
                kill_at: (!kill_at.is_empty()).then_some(kill_at),
                freeze: (!freeze.is_empty()).then_some(freeze),
                restart: (!restart.is_empty()).then_some(restart),
                network: (!self.network.is_empty()).then(|| self.network.clone()),
                check_invariants: Some(self.check_invariants),
                death_notice_ms: self.death_notice_ms,
            }),
            nodes: (!nodes.is_empty()).then_some(nodes),
            formation: None,
            partition: None,
        }
    }
}

/// Whether `level` is the default, full trace (left out of `config.resolved.toml`).
pub fn is_full_trace(level: &TraceLevel) -> bool {
    *level == TraceLevel::Full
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

/// A config file given to `run`, `simulate` or `check`, read.
#[derive(Debug, Clone, PartialEq)]
pub struct RunFile {
    /// The config.
    pub file: ConfigFile,
    /// Whether it was a run's `config.resolved.toml` (recognised by its `version` key), turned
    /// back into the config that resolves to the same settings: its paths are then as the run
    /// saw them, not relative to the file.
    pub resolved: bool,
}

/// Reads a config file: a hand-written one, or a run's `config.resolved.toml`, which reproduces
/// the run it came from (the resolved settings of the mission named by its `mission` key).
pub fn read_run_file(path: &Path) -> Result<RunFile, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|cause| ConfigError::Read { path: path.to_owned(), cause })?;
    let parse_error = |e: toml::de::Error| ConfigError::Parse { path: path.to_owned(), message: e.to_string().trim().to_owned() };
    let table: toml::Table = toml::from_str(&text).map_err(parse_error)?;
    let Some(version) = table.get("version") else {
        return toml::from_str(&text).map(|file| RunFile { file, resolved: false }).map_err(parse_error);
    };
    if version.as_str() != Some(crate::version().as_str()) {
        tracing::warn!(path = %path.display(), resolved_by = %version, this = %crate::version(), "the config was resolved by another version");
    }
    let file = match table.get("mission").and_then(toml::Value::as_str).unwrap_or("coverage") {
        "formation" => toml::from_str::<crate::formation::config::FormationResolved>(&text).map_err(parse_error)?.to_config_file(),
        "partition" => toml::from_str::<crate::partition::config::PartitionResolved>(&text).map_err(parse_error)?.to_config_file(),
        _ => toml::from_str::<Resolved>(&text).map_err(parse_error)?.to_config_file(),
    };
    Ok(RunFile { file, resolved: true })
}

/// Parses `R@I` or `R@I:token` (the iteration kills; [`fault_schedule`] takes every moment).
pub fn parse_kill(text: &str) -> Result<Kill, ConfigError> {
    let spec = fault_grammar::parse_fault(text)?;
    let mut schedule = FaultSchedule::default();
    schedule.add_kill(text, spec)?;
    schedule.kills.pop().ok_or_else(|| ConfigError::Invalid(format!("--kill {text:?}: this kill needs an iteration moment")))
}

/// The coverage fault schedule of kill texts (`R@MOMENT[:token]`), freeze texts
/// (`R@MOMENT+MS`), restart texts (`R@MOMENT`) and a kill period (`K` or `kill-every:K`), parsed
/// by the one fault grammar.
pub fn fault_schedule(
    kills: &[String],
    freezes: &[String],
    restarts: &[String],
    kill_every: Option<&str>,
) -> Result<FaultSchedule, ConfigError> {
    let mut schedule = FaultSchedule::default();
    for text in kills {
        schedule.add_kill(text, fault_grammar::parse_fault(text)?)?;
    }
    for text in freezes {
        schedule.freezes.push(fault_grammar::parse_freeze(text)?);
    }
    for text in restarts {
        schedule.restarts.push(fault_grammar::parse_restart(text)?);
    }
    if let Some(text) = kill_every {
        schedule.every = Some(KillEvery { iterations: fault_grammar::parse_kill_every(text)?, seed: 0 });
    }
    Ok(schedule)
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
        ("--state-rule", flags.state_rule.is_some()),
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
    let mut timing_basis = TimingBasis {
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
    let mut network = NetworkFaults::default();
    let mut check_invariants = false;
    let mut death_notice_ms = None;
    if let Some(f) = file.faults {
        death_notice_ms = f.death_notice_ms;
        faults = fault_schedule(&f.kill_at.unwrap_or_default(), &f.freeze.unwrap_or_default(), &f.restart.unwrap_or_default(), None)?;
        faults.kills.splice(0..0, f.kill.unwrap_or_default());
        faults.every = f.kill_every.map(|iterations| KillEvery { iterations, seed: 0 });
        network = f.network.unwrap_or_default();
        check_invariants = f.check_invariants.unwrap_or(false);
    }
    if !flags.kills.is_empty() || !flags.freezes.is_empty() || !flags.restarts.is_empty() || flags.kill_every.is_some() {
        faults = fault_schedule(&flags.kills, &flags.freezes, &flags.restarts, flags.kill_every.as_deref())?;
    }
    if flags.no_faults {
        faults = FaultSchedule::default();
        network = NetworkFaults::default();
    }
    let seed = flags.seed.or(file.seed).unwrap_or(1);
    if let Some(every) = &mut faults.every {
        every.seed = seed;
    }
    if let Some(rank) = faults.ranks().find(|rank| rank.0 >= robots) {
        return Err(ConfigError::Invalid(format!("a fault names rank {}, but the team has ranks 0..{}", rank.0, robots - 1)));
    }
    if let Some(rank) = faults.doubly_trapped_rank() {
        return Err(ConfigError::Invalid(format!("rank {} has two :token faults; a robot's token trap fires once", rank.0)));
    }
    network.validate(robots).map_err(|e| ConfigError::Invalid(e.to_string()))?;
    let mut remote_ranks = Vec::new();
    let mut node_addresses = Vec::new();
    let mut bodies = Vec::new();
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
        match node.body {
            None | Some(BodyFile::World) => {}
            Some(BodyFile::Epuck { .. } | BodyFile::Bridge { .. }) if node.remote => {
                return Err(ConfigError::Invalid(format!(
                    "[[nodes]] rank {}: a remote node's body is set on its own host (robot-node --epuck PORT)",
                    node.rank
                )))
            }
            Some(BodyFile::Epuck { port, marker_id, cell_m, control_ms, move_limit_ms, heartbeat_ms }) => {
                if cell_m.is_some_and(|side| !(side.is_finite() && side > 0.0)) {
                    return Err(ConfigError::Invalid(format!("[[nodes]] rank {}: cell_m must be a positive length", node.rank)));
                }
                if heartbeat_ms == Some(0) {
                    return Err(ConfigError::Invalid(format!("[[nodes]] rank {}: heartbeat_ms must be at least 1", node.rank)));
                }
                let port = if port.is_relative() { base_dir.join(port) } else { port };
                bodies.push((node.rank, BodyFile::Epuck { port, marker_id, cell_m, control_ms, move_limit_ms, heartbeat_ms }));
            }
            Some(BodyFile::Bridge { address, cell_m, move_limit_ms }) => {
                if address.parse::<std::net::SocketAddr>().is_err() {
                    return Err(ConfigError::Invalid(format!("[[nodes]] rank {}: bridge address {address:?} is not IP:PORT", node.rank)));
                }
                if cell_m.is_some_and(|side| !(side.is_finite() && side > 0.0)) {
                    return Err(ConfigError::Invalid(format!("[[nodes]] rank {}: cell_m must be a positive length", node.rank)));
                }
                bodies.push((node.rank, BodyFile::Bridge { address, cell_m, move_limit_ms }));
            }
        }
    }
    // A real e-puck's move takes seconds, not the world's `move_ms`: FAST's t2 (eq. 5.4) is the
    // slowest bridged e-puck's bound for a diagonal step, unless given outright, so no survivor
    // takes its driving for a failure (docs/bridge.md).
    if timing_basis.given.t2_ms.is_none() {
        let slowest = bodies
            .iter()
            .filter_map(|(_, body)| match body {
                BodyFile::Epuck { cell_m, control_ms, .. } => Some(epuck_step_bound_ms(cell_m.unwrap_or(0.1), control_ms.unwrap_or(20))),
                _ => None,
            })
            .fold(None, |slowest: Option<f64>, ms| Some(slowest.map_or(ms, |s| s.max(ms))));
        if let Some(ms) = slowest {
            timing_basis.given.t2_ms = Some(ms.max(move_ms as f64));
        }
    }
    if let Some(starts) = &file.starts {
        if starts.len() != usize::from(robots) {
            return Err(ConfigError::Invalid(format!("starts lists {} cells for {robots} robots", starts.len())));
        }
    }
    let params = file.params.unwrap_or_default();
    params.validate()?;
    Ok(Resolved {
        version: crate::version(),
        mission,
        algorithm,
        params,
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
        trace: flags.trace.or(file.trace).unwrap_or_default(),
        move_ms,
        token_hold_ms,
        message_latency_ms: timing.message_latency_ms.unwrap_or(1),
        timing_basis,
        faults,
        network,
        check_invariants,
        death_notice_ms,
        remote_ranks,
        node_addresses,
        fleet_key_file: fleet_key_file(flags, file.fleet_key_file, base_dir),
        bodies,
        map_frame: None,
    })
}

/// The fleet secret's file of a live run of any mission: `--fleet-key-file`, else the config's
/// `fleet_key_file` (relative to the config file's folder). Only the path is kept and written to
/// `config.resolved.toml`; the secret itself is read from the file by the processes that use it
/// (`crate::live::fleet_transport` checks it, and refuses a fleet beyond this host without one).
pub(crate) fn fleet_key_file(flags: &Overrides, from_file: Option<PathBuf>, base_dir: &Path) -> Option<PathBuf> {
    flags.fleet_key_file.clone().or_else(|| from_file.map(|path| if path.is_relative() { base_dir.join(path) } else { path }))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use coord::coverage::Rank;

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
    fn plan_through_unknown_parses_for_every_algorithm_and_bsa_refuses_it_by_name() {
        let file = parse(
            "[params.yamauchi]\nplan_through_unknown = true\n[params.burgard]\nplan_through_unknown = true\n\
             [params.puig]\nplan_through_unknown = true\n[params.cac]\nplan_through_unknown = true\n\
             [params.fast]\nplan_through_unknown = true\n",
        )
        .unwrap();
        let params = file.params.clone().unwrap();
        assert!(params.yamauchi.plan_through_unknown && params.burgard.plan_through_unknown && params.puig.plan_through_unknown);
        assert!(params.cac.plan_through_unknown && params.fast.plan_through_unknown);
        assert!(resolve(file, &Overrides::default(), Path::new("."), "o").is_ok());
        // The default is the behaviour before the switch existed: known-free cells only.
        let defaults = coord::coverage::node::AlgorithmParams::default();
        assert!(!defaults.cac.plan_through_unknown && !defaults.yamauchi.plan_through_unknown && !defaults.bsa.plan_through_unknown);
        let bsa = parse("algorithm = \"bsa-cm\"\n[params.bsa]\nplan_through_unknown = true\n").unwrap();
        let err = resolve(bsa, &Overrides::default(), Path::new("."), "o").unwrap_err();
        assert!(matches!(err, ConfigError::Params(coord::coverage::node::ParamsError::BsaCannotPlanThroughUnknown)), "{err}");
        assert!(err.to_string().contains("plan_through_unknown"), "{err}");
    }

    #[test]
    fn an_epuck_body_becomes_robot_node_flags_and_what_is_not_built_is_refused() {
        let resolve_text = |text: &str| resolve(parse(text).unwrap(), &Overrides::default(), Path::new("/lab"), "out");
        let resolved = resolve_text(
            "robots = 3\n[[nodes]]\nrank = 2\nbody = { kind = \"epuck\", port = \"pts/epuck\", marker_id = 5, cell_m = 0.05 }\n",
        )
        .unwrap();
        let [(rank, body)] = &resolved.bodies[..] else { panic!("{:?}", resolved.bodies) };
        assert_eq!(*rank, 2);
        // FAST's t2 is the e-puck's step, seconds rather than the world's milliseconds.
        let t2 = resolved.timing_basis.given.t2_ms.unwrap();
        assert_eq!(t2, epuck_step_bound_ms(0.05, 20));
        assert!(t2 > 1000.0, "{t2}");
        let given =
            resolve_text("robots = 3\n[timing]\nt2_ms = 7.0\n[[nodes]]\nrank = 2\nbody = { kind = \"epuck\", port = \"p\" }\n").unwrap();
        assert_eq!(given.timing_basis.given.t2_ms, Some(7.0));
        // A relative port is the config file's neighbour.
        assert_eq!(body.robot_node_args(None, None), ["--epuck", "/lab/pts/epuck", "--cell-m", "0.05"]);
        // Through the bridge process that holds the port, with its heartbeat timeout.
        assert_eq!(
            body.robot_node_args(None, Some(Path::new("/run/bridge-2.sock"))),
            ["--epuck-socket", "/run/bridge-2.sock", "--heartbeat-ms", "300", "--cell-m", "0.05"]
        );
        let slow =
            resolve_text("robots = 3\n[[nodes]]\nrank = 2\nbody = { kind = \"epuck\", port = \"p\", heartbeat_ms = 900 }\n").unwrap();
        assert_eq!(slow.bodies[0].1.heartbeat_ms(), Some(900));
        assert!(resolve_text("robots = 3\n[[nodes]]\nrank = 2\nbody = { kind = \"epuck\", port = \"p\", heartbeat_ms = 0 }\n").is_err());
        assert!(resolve_text("robots = 3\n[[nodes]]\nrank = 1\nbody = { kind = \"world\" }\n").unwrap().bodies.is_empty());
        let refused = |text: &str| match resolve_text(text) {
            Err(ConfigError::Invalid(message)) => message,
            other => panic!("{other:?}"),
        };
        let bridged =
            resolve_text("robots = 3\n[[nodes]]\nrank = 1\nbody = { kind = \"bridge\", address = \"10.0.0.12:7400\" }\n").unwrap();
        assert_eq!(bridged.bodies[0].1.robot_node_args(None, None), ["--bridge", "10.0.0.12:7400"]);
        let keyed = bridged.bodies[0].1.robot_node_args(Some(Path::new("/lab/fleet.key")), None);
        assert_eq!(keyed, ["--bridge", "10.0.0.12:7400", "--bridge-key-file", "/lab/fleet.key"]);
        assert!(refused("robots = 3\n[[nodes]]\nrank = 1\nbody = { kind = \"bridge\", address = \"robot-3\" }\n").contains("IP:PORT"));
        assert!(refused("robots = 3\n[[nodes]]\nrank = 1\nremote = true\nbody = { kind = \"epuck\", port = \"x\" }\n").contains("own host"));
        assert!(refused("robots = 3\n[[nodes]]\nrank = 1\nbody = { kind = \"epuck\", port = \"x\", cell_m = -1.0 }\n").contains("cell_m"));
        let err = parse("[[nodes]]\nrank = 1\nbody = { kind = \"epuck\", prt = \"x\" }\n").unwrap_err();
        assert!(err.contains("prt"), "{err}");
        let err = parse("[[nodes]]\nrank = 1\nbody = { kind = \"roomba\" }\n").unwrap_err();
        assert!(err.contains("roomba"), "{err}");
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
    fn the_fault_grammar_reaches_the_schedule_from_flags_and_file() {
        let flags = Overrides {
            kills: vec!["1@2.5s".into(), "2@7:token".into()],
            freezes: vec!["0@3+400".into(), "3@1.5s+20".into()],
            kill_every: Some("kill-every:40".into()),
            seed: Some(5),
            ..Overrides::default()
        };
        let resolved = resolve(ConfigFile::default(), &flags, Path::new("."), "o").unwrap();
        let faults = &resolved.faults;
        assert_eq!(faults.timed_kills, vec![sim_host::TimedKill { rank: Rank(1), at_ms: 2500 }]);
        assert_eq!(faults.kills, vec![Kill { rank: Rank(2), at_iteration: 7, while_holding_token: true }]);
        assert_eq!(faults.freezes.len(), 2);
        assert_eq!(faults.freezes[1].at, sim_host::Moment::WorldMs(1500));
        assert_eq!(faults.every, Some(KillEvery { iterations: 40, seed: 5 }));
        let file = parse(
            "[faults]\nkill_at = [\"1@0.5s\"]\nfreeze = [\"2@4:token+30\"]\ncheck_invariants = true\n\
             [[faults.network.window]]\nfrom_ms = 10\nuntil_ms = 90\nduplicate = 0.2\ncut = [[0, 1]]\n",
        )
        .unwrap();
        let resolved = resolve(file, &Overrides::default(), Path::new("."), "o").unwrap();
        assert!(resolved.check_invariants);
        assert_eq!(resolved.faults.timed_kills.len(), 1);
        assert!(resolved.faults.freezes[0].while_holding_token);
        assert_eq!(resolved.network.windows[0].cut, vec![[0, 1]]);
        let bad = |flags: Overrides| resolve(ConfigFile::default(), &flags, Path::new("."), "o").unwrap_err().to_string();
        assert!(bad(Overrides { freezes: vec!["1@3+x".into()], ..Overrides::default() }).contains("\"x\""));
        assert!(bad(Overrides { kills: vec!["1@converged".into()], ..Overrides::default() }).contains("converged"));
        assert!(bad(Overrides { kill_every: Some("0".into()), ..Overrides::default() }).contains("\"0\""));
        assert!(bad(Overrides { freezes: vec!["9@3+5".into()], ..Overrides::default() }).contains("rank 9"));
        assert!(bad(Overrides { kills: vec!["1@3:token".into()], freezes: vec!["1@5:token+9".into()], ..Overrides::default() })
            .contains("two :token faults"));
        let cut = parse("[[faults.network.window]]\nfrom_ms = 10\nuntil_ms = 90\ncut = [[0, 7]]\n").unwrap();
        assert!(resolve(cut, &Overrides::default(), Path::new("."), "o").unwrap_err().to_string().contains("rank 7"));
    }

    /// Writes `text` to a fresh file and reads it back as `run|simulate FILE` does.
    pub(crate) fn read_back(label: &str, text: &str) -> RunFile {
        let dir = std::env::temp_dir().join(format!("mrc-resolved-{label}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("config.resolved.toml");
        std::fs::write(&path, text).unwrap();
        let file = read_run_file(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        file
    }

    #[test]
    fn a_resolved_config_resolves_to_the_same_settings() {
        let file = parse(
            "robots = 3\nseed = 4\nalgorithm = \"fast\"\nstarts = [[1, 1], [2, 2], [3, 3]]\ntrace = \"events\"\n\
             [timing]\nt1_ms = 9.5\nmove_ms = 7\n[params.fast]\nreselect = \"every-section\"\n\
             [faults]\nkill_every = 40\nkill_at = [\"1@0.5s\", \"2@0.001s\"]\nfreeze = [\"2@4:token+30\", \"0@1.25s+9\"]\n\
             [[faults.kill]]\nrank = 0\nat_iteration = 7\n[[faults.network.window]]\nfrom_ms = 10\nuntil_ms = 90\nduplicate = 0.2\n\
             [[nodes]]\nrank = 1\nremote = true\naddress = \"10.0.0.2:7001\"\n",
        )
        .unwrap();
        let resolved = resolve(file, &Overrides { kills: vec![], ..Overrides::default() }, Path::new("/lab"), "runs/x").unwrap();
        let text = toml::to_string_pretty(&resolved).unwrap();
        let again = read_back("coverage", &text);
        assert!(again.resolved, "not recognised as resolved:\n{text}");
        let again = resolve(again.file, &Overrides::default(), Path::new(""), "elsewhere").unwrap();
        assert_eq!(again, resolved);
        // A hand-written config is read as before.
        assert_eq!(read_back("plain", "robots = 2\n"), RunFile { file: parse("robots = 2\n").unwrap(), resolved: false });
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
