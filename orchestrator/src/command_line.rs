//! What the command line accepts, in one place: the closed value sets of its flags (so `--help`
//! lists them and a wrong value is refused by clap with exit 2), the one parser of seed sets
//! (`--seeds 25`, `26..50`, `1,4,9`), and which flags a verb and a mission take, so a flag that
//! would change nothing is an error rather than silently ignored (docs/interface.md, "Flags that
//! do not apply"), and how a run's output directory is made ready ([`replace_out_dir`]).
//!
//! The value sets are built from the enums that own the names (`coord`'s `Algorithm::ALL`,
//! `FormationAlgorithm::ALL`, `Method::ALL`, `Placement::ALL`, `Localization::ALL`, the shipped
//! maps), never from a second list, so a new algorithm or map shows in `--help` by itself.
//!
//! They are clap possible-values parsers rather than `#[derive(clap::ValueEnum)]` types: the
//! enums that own the names live in `coord` and `wire`, which may not depend on clap
//! (`tests/tests/architecture.rs`), so a value enum here would be a second list of the same
//! names; and `--algorithm` is one set across three missions' enums. What a value enum gives a
//! user, the values listed under each flag in `--help` (`[possible values: ...]`) and a wrong
//! value refused by clap with exit 2 naming the valid ones, the parsers give the same way
//! (`tests/tests/command_line.rs`).

use std::path::Path;

use clap::builder::{PossibleValuesParser, TypedValueParser};
use coord::coverage::node::Algorithm;
use coord::formation::localization::Localization;
use coord::formation::node::FormationAlgorithm;
use coord::formation::placement::Placement;
use coord::partition::pipeline::Method;
use coord::trace::TraceLevel;
use serde::{Deserialize, Serialize};
use wire::transport::TransportKind;

use crate::config::Overrides;

/// The missions, as `--mission` and `mission = "..."` name them.
pub const MISSIONS: [&str; 3] = ["coverage", "formation", "partition"];

/// `--mission`.
pub fn missions() -> PossibleValuesParser {
    PossibleValuesParser::new(MISSIONS)
}

/// Every algorithm name of every mission, coverage first (what `--algorithm` and
/// `--algorithms` take; which mission a name belongs to is checked when the run resolves).
pub fn algorithm_names() -> Vec<&'static str> {
    let mut names: Vec<&'static str> = Algorithm::ALL.iter().map(|a| a.name()).collect();
    names.extend(FormationAlgorithm::ALL.iter().map(|a| a.name()));
    names.extend(Method::ALL.iter().map(|m| m.name()));
    names
}

/// `--algorithm` / `--algorithms`.
pub fn algorithms() -> PossibleValuesParser {
    PossibleValuesParser::new(algorithm_names())
}

/// `--placement` / `--placements`.
pub fn placements() -> PossibleValuesParser {
    PossibleValuesParser::new(Placement::ALL.iter().map(|p| p.name()))
}

/// `--localization`.
pub fn localizations() -> PossibleValuesParser {
    PossibleValuesParser::new(Localization::ALL.iter().map(|l| l.name()))
}

/// `--state-rule`.
pub fn state_rules() -> PossibleValuesParser {
    PossibleValuesParser::new(coord::formation::state::StateRule::ALL.iter().map(|r| r.name()))
}

/// `--transport`.
pub fn transports() -> impl TypedValueParser<Value = TransportKind> {
    PossibleValuesParser::new(["iceoryx2", "tcp"]).try_map(|name| name.parse::<TransportKind>())
}

/// `--trace`.
pub fn trace_levels() -> impl TypedValueParser<Value = TraceLevel> {
    PossibleValuesParser::new(["full", "events", "none"]).try_map(|name| name.parse::<TraceLevel>())
}

/// The help of `--map`: every shipped map by mission (an open set: a path is also a map).
pub fn map_help() -> String {
    format!(
        "A shipped map, a Moving AI `.map` path or a ROS map_server `.yaml` path. Shipped coverage maps: {}. Shipped partition \
         plans: {}",
        crate::maps::shipped_names().join(", "),
        crate::partition::config::SHIPPED_PLANS.join(", ")
    )
}

/// Why a seed set does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SeedsError {
    /// Nothing was given.
    #[error("no seeds given; expected a count N (seeds 1..N), a range FIRST..LAST or a list A,B,C")]
    Empty,
    /// A part is not a whole number.
    #[error("{part:?} is not a seed (a whole number); expected a count N, a range FIRST..LAST or a list A,B,C")]
    NotANumber {
        /// The offending part.
        part: String,
    },
    /// A count of zero.
    #[error("a count of 0 seeds runs nothing; give at least 1")]
    ZeroCount,
    /// A range whose end comes before its start.
    #[error("the range {first}..{last} is empty: its last seed comes before its first")]
    Reversed {
        /// First seed.
        first: u64,
        /// Last seed.
        last: u64,
    },
    /// A seed listed twice.
    #[error("seed {0} is listed twice")]
    Duplicate(u64),
}

/// A set of seeds: `N` (seeds 1..=N, the historical meaning), `FIRST..LAST` (both included, so
/// `1..25` and `26..50` split 50 seeds in two), or a list `A,B,C` in the order given.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Seeds {
    /// Seeds 1..=N.
    Count(u64),
    /// Seeds first..=last.
    Range {
        /// First seed.
        first: u64,
        /// Last seed (included).
        last: u64,
    },
    /// These seeds, in this order.
    List(Vec<u64>),
}

impl Seeds {
    /// Seeds 1..=`count`.
    pub fn count(count: u64) -> Result<Seeds, SeedsError> {
        if count == 0 {
            return Err(SeedsError::ZeroCount);
        }
        Ok(Seeds::Count(count))
    }

    /// A list, checked for duplicates.
    pub fn list(seeds: Vec<u64>) -> Result<Seeds, SeedsError> {
        if seeds.is_empty() {
            return Err(SeedsError::Empty);
        }
        for (i, seed) in seeds.iter().enumerate() {
            if seeds[..i].contains(seed) {
                return Err(SeedsError::Duplicate(*seed));
            }
        }
        Ok(Seeds::List(seeds))
    }

    /// The seeds, in run order.
    pub fn values(&self) -> Vec<u64> {
        match self {
            Seeds::Count(n) => (1..=*n).collect(),
            Seeds::Range { first, last } => (*first..=*last).collect(),
            Seeds::List(list) => list.clone(),
        }
    }

    /// How many seeds.
    pub fn len(&self) -> usize {
        match self {
            Seeds::Count(n) => *n as usize,
            Seeds::Range { first, last } => (last - first + 1) as usize,
            Seeds::List(list) => list.len(),
        }
    }

    /// Never true: every constructor refuses an empty set.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The first seed.
    pub fn first(&self) -> u64 {
        match self {
            Seeds::Count(_) => 1,
            Seeds::Range { first, .. } => *first,
            Seeds::List(list) => list.first().copied().unwrap_or(1),
        }
    }
}

impl std::fmt::Display for Seeds {
    /// As the flag takes it back: `1..25` for a count (so reports read as before), `26..50`,
    /// `1,4,9`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Seeds::Count(n) => write!(f, "1..{n}"),
            Seeds::Range { first, last } => write!(f, "{first}..{last}"),
            Seeds::List(list) => write!(f, "{}", list.iter().map(u64::to_string).collect::<Vec<_>>().join(",")),
        }
    }
}

impl std::str::FromStr for Seeds {
    type Err = SeedsError;

    /// The one parser of seed sets, for every verb and experiment file that takes seeds.
    fn from_str(text: &str) -> Result<Seeds, SeedsError> {
        let text = text.trim();
        if text.is_empty() {
            return Err(SeedsError::Empty);
        }
        let number = |part: &str| part.trim().parse::<u64>().map_err(|_| SeedsError::NotANumber { part: part.trim().to_owned() });
        if let Some((first, last)) = text.split_once("..") {
            let (first, last) = (number(first)?, number(last.strip_prefix('=').unwrap_or(last))?);
            if last < first {
                return Err(SeedsError::Reversed { first, last });
            }
            return Ok(Seeds::Range { first, last });
        }
        if text.contains(',') {
            return Seeds::list(text.split(',').map(number).collect::<Result<_, _>>()?);
        }
        Seeds::count(number(text)?)
    }
}

/// A count stays a number in every JSON written (summary.json as before); a range is its text,
/// a list an array.
impl Serialize for Seeds {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match self {
            Seeds::Count(n) => serializer.serialize_u64(*n),
            Seeds::Range { .. } => serializer.collect_str(self),
            Seeds::List(list) => list.serialize(serializer),
        }
    }
}

impl<'de> Deserialize<'de> for Seeds {
    /// `seeds = 25`, `seeds = "26..50"` or `seeds = [1, 4, 9]` in an experiment file.
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Seeds, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Given {
            Count(u64),
            Text(String),
            List(Vec<u64>),
        }
        let seeds = match Given::deserialize(deserializer)? {
            Given::Count(n) => Seeds::count(n),
            Given::Text(text) => text.parse(),
            Given::List(list) => Seeds::list(list),
        };
        seeds.map_err(serde::de::Error::custom)
    }
}

/// The verbs that start a run of one mission.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verb {
    /// `run`: a live fleet.
    Run,
    /// `demo`: a live fleet with the demo's settings.
    Demo,
    /// `simulate`: the simulated host.
    Simulate,
    /// `check`: the sim-to-real gate, which starts nothing.
    Check,
}

impl Verb {
    /// The verb as typed.
    pub fn name(self) -> &'static str {
        match self {
            Verb::Run => "run",
            Verb::Demo => "demo",
            Verb::Simulate => "simulate",
            Verb::Check => "check",
        }
    }

    /// Whether the verb starts processes.
    pub fn is_live(self) -> bool {
        matches!(self, Verb::Run | Verb::Demo)
    }
}

/// Refuses the first flag that `verb` with `mission` would ignore. Mission-specific settings of
/// the other missions (`--placement` for coverage, `--move-ms` for a formation, ...) are refused
/// by each mission's own resolver, which also sees the config file; this covers what depends on
/// the verb, and the formation flags that no resolver looked at.
pub fn refuse_flags_that_do_not_apply(verb: Verb, mission: &str, flags: &Overrides) -> Result<(), crate::config::ConfigError> {
    let live_only = [
        ("--transport", flags.transport.is_some()),
        ("--bind", flags.bind.is_some()),
        ("--fleet-key-file", flags.fleet_key_file.is_some()),
        ("--no-check", flags.no_check),
        ("--speedup", flags.speedup.is_some()),
    ];
    let refuse = |flag: &str, why: String| Err(crate::config::ConfigError::Invalid(format!("{flag} does not apply here: {why}")));
    if !verb.is_live() {
        if let Some((flag, _)) = live_only.iter().find(|(_, given)| *given) {
            return refuse(flag, format!("`{}` starts no processes (it is for `run` and `demo`)", verb.name()));
        }
    }
    if verb == Verb::Check && mission == "partition" {
        return refuse(
            "--mission",
            "`check` gates the bridged robots of a coverage or formation fleet, not a partition mission".to_owned(),
        );
    }
    if mission != "formation" {
        let formation_only = [
            ("--localization", flags.localization.is_some()),
            ("--save-frames", flags.save_frames.is_some()),
            ("--state-rule", flags.state_rule.is_some()),
        ];
        if let Some((flag, _)) = formation_only.iter().find(|(_, given)| *given) {
            return refuse(flag, format!("it is a formation setting, and this is a {mission} mission"));
        }
    }
    // A simulated formation or partition stops on its own caps (activations and world time, or
    // the pipeline's end); `--timeout` is the wall-clock limit of their live runs.
    if verb == Verb::Simulate && mission != "coverage" && flags.timeout_s.is_some() {
        return refuse(
            "--timeout",
            format!("a simulated {mission} run has no wall-clock limit (--timeout caps live runs; a formation's world time is [formation] max_time_s)"),
        );
    }
    if mission == "partition" && flags.trace.is_some() {
        return refuse("--trace", "a partition run writes no trace.jsonl".to_owned());
    }
    Ok(())
}

/// Every file and folder a run of any mission writes into its output directory, on either host:
/// what [`replace_out_dir`] removes before a new run. A new artifact is added here, or an
/// earlier run's copy of it would be left beside the new run's files.
pub const RUN_ARTIFACTS: [&str; 26] = [
    "config.resolved.toml",
    "metrics.json",
    "trace.jsonl",
    "map.map",
    "fleet.json",
    "logs",
    crate::control::CONTROL_FILE,
    crate::control::VIEW_URL_FILE,
    "parts.png",
    "regions.png",
    "partition.png",
    "partition.svg",
    "partition-world.json",
    "camera.json",
    "calibration.json",
    // The run's pictures and its per-iteration timeline.
    "coverage.svg",
    "coverage.png",
    "coverage-25.svg",
    "coverage-25.png",
    "coverage-50.svg",
    "coverage-50.png",
    "coverage-75.svg",
    "coverage-75.png",
    "formation.svg",
    "formation.png",
    "timeline.csv",
];

/// Makes `out` ready for a run's artifacts: every artifact of an earlier run
/// ([`RUN_ARTIFACTS`]) is removed, so none is left beside the new run's (a robot log of a bigger
/// team, a trace the new run does not write); any other file (a config kept beside its runs, a
/// user's notes) is left alone; a missing directory is created. `config`, the file being run,
/// must not be that earlier run's `config.resolved.toml`: replacing the run would destroy what
/// is being reproduced.
pub fn replace_out_dir(out: &Path, config: Option<&Path>) -> anyhow::Result<()> {
    use anyhow::Context as _;
    if out.exists() && !out.is_dir() {
        anyhow::bail!("output directory {} is a file", out.display());
    }
    if let Some(config) = config {
        let earlier = out.join("config.resolved.toml");
        if let (Ok(config), Ok(earlier)) = (config.canonicalize(), earlier.canonicalize()) {
            if config == earlier {
                anyhow::bail!(
                    "the run would replace the run in {} whose config it reproduces: pass --out NEW_DIR to reproduce it elsewhere",
                    out.display()
                );
            }
        }
    }
    for name in RUN_ARTIFACTS {
        let path = out.join(name);
        let removed = match std::fs::symlink_metadata(&path) {
            Err(_) => continue,
            Ok(meta) if meta.is_dir() => std::fs::remove_dir_all(&path),
            Ok(_) => std::fs::remove_file(&path),
        };
        removed.with_context(|| format!("removing the earlier run's {}", path.display()))?;
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn seeds_take_a_count_a_range_or_a_list_and_name_what_is_wrong() {
        assert_eq!("25".parse::<Seeds>().unwrap().values(), (1..=25).collect::<Vec<_>>());
        let range: Seeds = "26..50".parse().unwrap();
        assert_eq!((range.len(), range.first(), range.values().last().copied()), (25, 26, Some(50)));
        assert_eq!("26..=50".parse::<Seeds>().unwrap(), range);
        assert_eq!("1,4,9".parse::<Seeds>().unwrap().values(), vec![1, 4, 9]);
        assert_eq!("7".parse::<Seeds>().unwrap().to_string(), "1..7");
        assert_eq!(" 3 , 1 ".parse::<Seeds>().unwrap().to_string(), "3,1");
        assert_eq!("".parse::<Seeds>(), Err(SeedsError::Empty));
        assert_eq!("0".parse::<Seeds>(), Err(SeedsError::ZeroCount));
        assert_eq!("9..3".parse::<Seeds>(), Err(SeedsError::Reversed { first: 9, last: 3 }));
        assert_eq!("1,4,1".parse::<Seeds>(), Err(SeedsError::Duplicate(1)));
        assert_eq!("1,x".parse::<Seeds>(), Err(SeedsError::NotANumber { part: "x".into() }));
        assert_eq!("-3".parse::<Seeds>(), Err(SeedsError::NotANumber { part: "-3".into() }));
    }

    #[test]
    fn an_experiment_file_takes_the_same_forms_and_a_count_is_written_as_before() {
        #[derive(Deserialize)]
        struct File {
            seeds: Seeds,
        }
        let read = |text: &str| toml::from_str::<File>(text).map(|f| f.seeds).map_err(|e| e.to_string());
        assert_eq!(read("seeds = 25").unwrap(), Seeds::Count(25));
        assert_eq!(read("seeds = \"26..50\"").unwrap(), Seeds::Range { first: 26, last: 50 });
        assert_eq!(read("seeds = [1, 4, 9]").unwrap(), Seeds::List(vec![1, 4, 9]));
        assert!(read("seeds = 0").unwrap_err().contains("count of 0"));
        assert!(read("seeds = \"9..3\"").unwrap_err().contains("9..3"));
        assert_eq!(serde_json::to_string(&Seeds::Count(25)).unwrap(), "25");
        assert_eq!(serde_json::to_string(&Seeds::Range { first: 2, last: 4 }).unwrap(), "\"2..4\"");
        assert_eq!(serde_json::to_string(&Seeds::List(vec![1, 4])).unwrap(), "[1,4]");
    }

    #[test]
    fn the_value_sets_come_from_the_enums_that_own_the_names() {
        let names = algorithm_names();
        for expected in ["fast", "cac", "state", "dk", "mbcp", "darp"] {
            assert!(names.contains(&expected), "{expected} missing from {names:?}");
        }
        let help = map_help();
        for map in crate::maps::shipped_names() {
            assert!(help.contains(map), "{map} missing from {help}");
        }
        assert!(help.contains("banquet_hall"), "{help}");
    }

    #[test]
    fn flags_a_verb_would_ignore_are_refused_by_name() {
        let refused = |verb, mission, flags: Overrides| refuse_flags_that_do_not_apply(verb, mission, &flags).unwrap_err().to_string();
        let tcp = Overrides { transport: Some(TransportKind::Tcp), ..Overrides::default() };
        assert!(refused(Verb::Simulate, "coverage", tcp.clone()).contains("--transport"));
        assert!(refuse_flags_that_do_not_apply(Verb::Run, "coverage", &tcp).is_ok());
        let timeout = Overrides { timeout_s: Some(5), ..Overrides::default() };
        assert!(refused(Verb::Simulate, "formation", timeout.clone()).contains("--timeout"));
        assert!(refuse_flags_that_do_not_apply(Verb::Simulate, "coverage", &timeout).is_ok());
        assert!(refuse_flags_that_do_not_apply(Verb::Run, "formation", &timeout).is_ok());
        let camera = Overrides { localization: Some("camera".into()), ..Overrides::default() };
        assert!(refused(Verb::Simulate, "coverage", camera).contains("--localization"));
        assert!(refused(Verb::Check, "partition", Overrides::default()).contains("check"));
        assert!(refuse_flags_that_do_not_apply(Verb::Check, "formation", &Overrides::default()).is_ok());
        let trace = Overrides { trace: Some(TraceLevel::Events), ..Overrides::default() };
        assert!(refused(Verb::Simulate, "partition", trace).contains("--trace"));
    }

    #[test]
    fn an_earlier_run_is_replaced_and_other_files_are_not_touched() {
        let dir = std::env::temp_dir().join(format!("mrc-out-dir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let out = dir.join("run");
        replace_out_dir(&out, None).unwrap();
        std::fs::create_dir_all(out.join("logs")).unwrap();
        std::fs::write(out.join("config.resolved.toml"), "robots = 8\n").unwrap();
        std::fs::write(out.join("trace.jsonl"), "{}\n").unwrap();
        std::fs::write(out.join("logs/robot-7.log"), "old\n").unwrap();
        std::fs::write(out.join("fleet.toml"), "robots = 8\n").unwrap();
        replace_out_dir(&out, Some(&out.join("fleet.toml"))).unwrap();
        let left: Vec<String> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        assert_eq!(left, vec!["fleet.toml".to_owned()], "the earlier run's artifacts are gone, the config beside them is kept");
        std::fs::write(out.join("config.resolved.toml"), "robots = 8\n").unwrap();
        let err = replace_out_dir(&out, Some(&out.join("config.resolved.toml"))).unwrap_err().to_string();
        assert!(err.contains("--out NEW_DIR"), "{err}");
        assert!(out.join("config.resolved.toml").is_file());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
