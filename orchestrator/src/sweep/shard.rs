//! Sweeps past one machine: `orchestrator sweep ... --shard K/N` runs every N-th case of the
//! sweep (cases K-1, K-1+N, ... of its fixed case order) and writes, beside the usual files of
//! those cases, `shard.json`: what the sweep was resolved from and every case's result (the
//! metrics object, or the error). `orchestrator sweep merge DIR... --out DIR` checks that the
//! shards are the N parts of one sweep, re-resolves it from the same inputs, puts the results
//! back in case order and writes the files from them with the code an unsharded sweep uses, so
//! runs.csv, report.md and summary.json come out the same (docs/interface.md, "Sharded
//! sweeps"; the simulated host is deterministic, so a case gives the same metrics anywhere).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::run::{ExperimentFile, SweepFlags};

/// `shard.json`'s schema name.
pub const SCHEMA: &str = "mrc-sweep-shard/1";

/// `orchestrator sweep merge`.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum SweepCommand {
    /// Join the shards of one sweep (its `--shard K/N` runs, K = 1..N) into the runs.csv,
    /// report.md and summary.json of the whole sweep.
    Merge {
        /// The shards' output directories, in any order.
        #[arg(required = true, value_name = "SHARD_DIR")]
        shards: Vec<PathBuf>,
        /// Where the merged sweep's files go.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
}

/// Why `--shard` does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShardError {
    /// Not `K/N`.
    #[error("{0:?} is not a shard; expected K/N, e.g. 2/8 (the second of eight)")]
    Format(String),
    /// K or N out of range.
    #[error("shard {index}/{count} does not exist: K runs from 1 to N")]
    OutOfRange {
        /// K.
        index: u64,
        /// N.
        count: u64,
    },
}

/// One of `count` equal parts of a sweep: the cases whose position in the case order, counted
/// from 0, is `index - 1` modulo `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// K, from 1.
    pub index: u64,
    /// N.
    pub count: u64,
}

impl Shard {
    /// Whether case `case` (its position in the case order, from 0) is this shard's.
    pub fn takes(&self, case: usize) -> bool {
        case as u64 % self.count == self.index - 1
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl std::str::FromStr for Shard {
    type Err = ShardError;

    fn from_str(text: &str) -> Result<Shard, ShardError> {
        let bad = || ShardError::Format(text.to_owned());
        let (index, count) = text.trim().split_once('/').ok_or_else(bad)?;
        let (index, count): (u64, u64) = (index.trim().parse().map_err(|_| bad())?, count.trim().parse().map_err(|_| bad())?);
        if index == 0 || count == 0 || index > count {
            return Err(ShardError::OutOfRange { index, count });
        }
        Ok(Shard { index, count })
    }
}

/// What a sweep was resolved from: merge re-resolves the sweep from these, so every shard must
/// carry the same. The output directory, the worker threads and the shard are not part of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepInputs {
    /// The experiment file's path as given (relative maps in it are relative to its folder).
    pub experiment_path: Option<PathBuf>,
    /// The experiment file, as read.
    pub experiment: Option<ExperimentFile>,
    /// The flags, without `--out`, `--jobs` and `--shard`.
    pub flags: SweepFlags,
}

impl SweepInputs {
    /// The inputs of a sweep started with `experiment` and `flags`.
    pub fn new(experiment: Option<(&Path, &ExperimentFile)>, flags: &SweepFlags) -> SweepInputs {
        SweepInputs {
            experiment_path: experiment.map(|(path, _)| path.to_owned()),
            experiment: experiment.map(|(_, file)| file.clone()),
            flags: SweepFlags { out: None, jobs: None, shard: None, ..flags.clone() },
        }
    }
}

/// A shard to run: which part, and what to record so it can be merged.
#[derive(Debug, Clone, PartialEq)]
pub struct ShardPlan {
    /// The part.
    pub shard: Shard,
    /// The sweep's inputs.
    pub inputs: SweepInputs,
}

/// `shard.json` without its results: what merge checks first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardHeader {
    /// [`SCHEMA`].
    pub schema: String,
    /// The version that ran the shard (shards of different versions are not merged).
    pub version: String,
    /// `coverage`, `formation` or `partition`.
    pub mission: String,
    /// What the sweep was resolved from.
    pub inputs: SweepInputs,
    /// The shard's worker threads (the merged formation summary.json records the first shard's).
    pub jobs: usize,
    /// Which part this is.
    pub shard: Shard,
    /// The sweep's number of cases, all shards together.
    pub cases: usize,
}

/// One case's result: the metrics, the error that stopped it, or `None` if it never ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseResult<R> {
    /// Its position in the case order, from 0.
    pub case: usize,
    /// What it gave.
    pub result: Option<Result<R, String>>,
}

#[derive(Serialize, Deserialize)]
struct ShardFile<R> {
    #[serde(flatten)]
    header: ShardHeader,
    results: Vec<CaseResult<R>>,
}

/// The cases (positions in the case order) a shard runs: all of them without one.
pub fn cases_of(total: usize, shard: Option<Shard>) -> Vec<usize> {
    (0..total).filter(|case| shard.is_none_or(|shard| shard.takes(*case))).collect()
}

/// Writes `DIR/shard.json` for the cases `cases` (of `total`) and their `results`, in order.
pub fn write<R: Serialize>(
    out: &Path,
    plan: &ShardPlan,
    mission: &str,
    jobs: usize,
    total: usize,
    cases: &[usize],
    results: &[Option<Result<R, String>>],
) -> anyhow::Result<()> {
    let header = ShardHeader {
        schema: SCHEMA.to_owned(),
        version: crate::version(),
        mission: mission.to_owned(),
        inputs: plan.inputs.clone(),
        jobs,
        shard: plan.shard,
        cases: total,
    };
    let results = cases.iter().zip(results).map(|(case, result)| CaseResultRef { case: *case, result: result.as_ref() }).collect();
    let path = out.join("shard.json");
    let text = serde_json::to_string(&ShardFileRef { header, results }).context("serialising shard.json")?;
    std::fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))
}

#[derive(Serialize)]
struct CaseResultRef<'a, R> {
    case: usize,
    result: Option<&'a Result<R, String>>,
}

#[derive(Serialize)]
struct ShardFileRef<'a, R> {
    #[serde(flatten)]
    header: ShardHeader,
    results: Vec<CaseResultRef<'a, R>>,
}

fn read_text(dir: &Path) -> anyhow::Result<String> {
    let path = dir.join("shard.json");
    std::fs::read_to_string(&path).with_context(|| format!("{} is not a sweep shard: cannot read {}", dir.display(), path.display()))
}

/// Reads the shards' headers and checks that they are the N parts of one sweep, each once;
/// returns the first header.
pub fn check_headers(dirs: &[PathBuf]) -> anyhow::Result<ShardHeader> {
    let mut headers: Vec<(PathBuf, ShardHeader)> = Vec::new();
    for dir in dirs {
        let text = read_text(dir)?;
        let header: ShardHeader =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}/shard.json is not a sweep shard's file: {e}", dir.display()))?;
        if header.schema != SCHEMA {
            bail!("{}/shard.json has schema {:?}; this version reads {SCHEMA:?}", dir.display(), header.schema);
        }
        headers.push((dir.clone(), header));
    }
    let Some((first_dir, first)) = headers.first().cloned() else { bail!("sweep merge needs at least one shard directory") };
    for (dir, header) in &headers[1..] {
        let differs = [
            ("version", header.version != first.version),
            ("mission", header.mission != first.mission),
            ("experiment file", header.inputs.experiment != first.inputs.experiment),
            ("experiment path", header.inputs.experiment_path != first.inputs.experiment_path),
            ("flags", header.inputs.flags != first.inputs.flags),
            ("number of cases", header.cases != first.cases),
        ];
        if let Some((what, _)) = differs.iter().find(|(_, differ)| *differ) {
            bail!(
                "{} and {} are shards of different sweeps (their {what} differs): merge the shards of one sweep",
                first_dir.display(),
                dir.display()
            );
        }
        if header.shard.count != first.shard.count {
            bail!(
                "{} is shard {} but {} is shard {}: the shards of one merge split the sweep into the same number of parts",
                first_dir.display(),
                first.shard,
                dir.display(),
                header.shard
            );
        }
    }
    for index in 1..=first.shard.count {
        let holders: Vec<&PathBuf> = headers.iter().filter(|(_, h)| h.shard.index == index).map(|(dir, _)| dir).collect();
        match holders.as_slice() {
            [] => bail!("shard {index}/{} is missing: give the directories of all {} shards", first.shard.count, first.shard.count),
            [_] => {}
            [a, b, ..] => bail!("{} and {} are both shard {index}/{}: the shards overlap", a.display(), b.display(), first.shard.count),
        }
    }
    Ok(first)
}

/// Every case's result from the shards (checked by [`check_headers`]), in case order.
pub fn read_results<R: DeserializeOwned>(dirs: &[PathBuf], cases: usize) -> anyhow::Result<Vec<Option<Result<R, String>>>> {
    let mut all: Vec<Option<Option<Result<R, String>>>> = (0..cases).map(|_| None).collect();
    for dir in dirs {
        let file: ShardFile<R> = serde_json::from_str(&read_text(dir)?)
            .map_err(|e| anyhow::anyhow!("{}/shard.json does not hold this mission's results: {e}", dir.display()))?;
        for CaseResult { case, result } in file.results {
            if !file.header.shard.takes(case) || case >= cases {
                bail!("{}/shard.json holds case {case}, which is not shard {}'s", dir.display(), file.header.shard);
            }
            all[case] = Some(result);
        }
    }
    all.into_iter()
        .enumerate()
        .map(|(case, result)| result.with_context(|| format!("no shard holds case {case}: a shard.json was cut short")))
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_split_the_cases_between_them() {
        let shard: Shard = "2/3".parse().unwrap();
        assert_eq!(cases_of(8, Some(shard)), vec![1, 4, 7]);
        assert_eq!(cases_of(3, None), vec![0, 1, 2]);
        let mut all: Vec<usize> = (1..=3).flat_map(|k| cases_of(8, Some(Shard { index: k, count: 3 }))).collect();
        all.sort_unstable();
        assert_eq!(all, (0..8).collect::<Vec<_>>());
        assert_eq!("0/3".parse::<Shard>(), Err(ShardError::OutOfRange { index: 0, count: 3 }));
        assert_eq!("4/3".parse::<Shard>(), Err(ShardError::OutOfRange { index: 4, count: 3 }));
        assert_eq!("2".parse::<Shard>(), Err(ShardError::Format("2".into())));
        assert_eq!("a/b".parse::<Shard>(), Err(ShardError::Format("a/b".into())));
    }
}
