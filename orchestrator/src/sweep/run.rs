//! Running a sweep: the experiment's axes, the runs in parallel on the simulated host, and the
//! files they add up to (`runs.csv`, `report.md`, `summary.json`, `plots/*.svg`).
//!
//! Every run is a full `orchestrator simulate` of one (map, algorithm, team size, seed), with the
//! start cells drawn from the seed alone, so that the runs of two algorithms with the same seed
//! start from the same cells and can be paired (thesis 4.9.1 and 5.9.1 average 25 runs with random
//! starts; pairing is what makes the Wilcoxon signed-rank test applicable). A run that fails or
//! does not complete is still a row; the sweep writes everything and then reports them.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::{bail, Context};
use coord::coverage::node::{Algorithm, AlgorithmParams};
use serde::{Deserialize, Serialize};
use world::Terrain;

use super::report::{self, RunRow};
use crate::config::{self, ConfigFile, FaultsFile, Overrides, TimingFile};
use crate::metrics::Metrics;

/// An experiment file: every key optional; flags override it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentFile {
    /// `coverage` (default) or `formation` (thesis 3.7; see [`super::formation`]).
    pub mission: Option<String>,
    /// The report's title.
    pub title: Option<String>,
    /// `coverage` (default) or `failure` (thesis 5.9.1's failure experiment: FAST, Burgard and
    /// Yamauchi with one random robot killed every 250 iterations, unless set otherwise).
    pub kind: Option<String>,
    /// Shipped map names or map file paths (relative to the experiment file).
    pub maps: Option<Vec<String>>,
    /// Algorithm names as `--algorithm` takes them.
    pub algorithms: Option<Vec<String>>,
    /// Team sizes.
    pub robots: Option<Vec<u16>>,
    /// Seeds: `25` (1..=25), `"26..50"` or `[1, 4, 9]`.
    pub seeds: Option<crate::command_line::Seeds>,
    /// Comparisons `a:b` (is a lower than b?).
    pub compare: Option<Vec<String>>,
    /// `kill-every:K`, or `none`.
    pub failures: Option<String>,
    /// Coverage: the fault schedule of every run, as a run config's `[faults]` (`kill_at`,
    /// `freeze`, `restart`, `[faults.network]`, ...; `kill_every` is `failures`).
    pub faults: Option<FaultsFile>,
    /// Algorithm parameters, as in a run config.
    pub params: Option<AlgorithmParams>,
    /// Timing, as in a run config.
    pub timing: Option<TimingFile>,
    /// Iteration cap per run.
    pub max_iterations: Option<u64>,
    /// Cap on each run's (virtual) duration in seconds, as a run config's `timeout_s` (default
    /// 300): an experiment with the test-bed's 6 s moves needs more.
    pub timeout_s: Option<u64>,
    /// Map downsampling, as in a run config.
    pub cell_size: Option<f64>,
    /// Formation: placement-circle diameters in metres.
    pub diameters: Option<Vec<f64>>,
    /// Formation: `best`, `random`, `worst`, `scattered`.
    pub placements: Option<Vec<String>>,
    /// Formation: DK's P_r values.
    pub activation_probabilities: Option<Vec<f64>>,
    /// Formation: explicit (team size, diameters) pairs instead of the product robots x diameters.
    pub teams: Option<Vec<TeamFile>>,
    /// Formation: the activation cap of each run.
    pub max_activations: Option<u64>,
    /// Formation: `truth` (default) or `camera`: every run's views from the simulated overhead
    /// camera (`orchestrator simulate --localization camera`).
    pub localization: Option<String>,
    /// Formation camera sweeps: the camera's realism preset (`clean` by default).
    pub camera_realism: Option<String>,
    /// Formation: STATE's `phi_main` in every STATE run (`corrected` by default).
    pub state_rule: Option<String>,
}

/// One `[[teams]]` entry of a formation experiment: a team size and the diameters it runs on.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeamFile {
    /// Team size.
    pub robots: u16,
    /// Diameters in metres for this team size.
    pub diameters: Vec<f64>,
}

/// `orchestrator sweep`'s flags.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, clap::Args)]
pub struct SweepFlags {
    /// `coverage` (default), `formation` or `partition`.
    #[arg(long, value_parser = crate::command_line::missions())]
    pub mission: Option<String>,
    /// Maps: shipped names or file paths, comma-separated.
    #[arg(long, value_delimiter = ',', help = crate::command_line::map_help())]
    pub maps: Option<Vec<String>>,
    /// Algorithms, comma-separated.
    #[arg(long, value_delimiter = ',', value_parser = crate::command_line::algorithms())]
    pub algorithms: Option<Vec<String>>,
    /// Team sizes, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub robots: Option<Vec<u16>>,
    /// Seeds: a count N (seeds 1..N), a range FIRST..LAST (both included) or a list A,B,C.
    #[arg(long, value_name = "N|FIRST..LAST|A,B,C")]
    pub seeds: Option<crate::command_line::Seeds>,
    /// A comparison `a:b` (repeatable): improvement of a over b, and whether a is lower.
    #[arg(long)]
    pub compare: Vec<String>,
    /// `kill-every:K` (a random robot every K iterations until one is left) or `none`.
    #[arg(long)]
    pub failures: Option<String>,
    /// Coverage: SIGKILL rank R in every run, in `run`'s grammar (`R@I`, `R@I:token`, `R@Ts`).
    /// Repeatable; with --freeze and --restart, replaces the experiment's `[faults]` kills,
    /// freezes and restarts.
    #[arg(long = "kill", value_name = "RANK@MOMENT")]
    #[serde(default)]
    pub kills: Vec<String>,
    /// Coverage: freeze rank R in every run (`R@I+MS`, `R@Ts+MS`, `R@I:token+MS`). Repeatable.
    #[arg(long = "freeze", value_name = "RANK@MOMENT+MS")]
    #[serde(default)]
    pub freezes: Vec<String>,
    /// Coverage: restart rank R in every run, a new incarnation that joins (`R@I`, `R@Ts`).
    /// Repeatable.
    #[arg(long = "restart", value_name = "RANK@MOMENT")]
    #[serde(default)]
    pub restarts: Vec<String>,
    /// Output directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads (default: the available cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Run only every N-th case, from the K-th (`K/N`), and write `shard.json` for `sweep merge`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<super::shard::Shard>,
    /// Formation: placement-circle diameters in metres, comma-separated.
    #[arg(long, value_delimiter = ',', value_name = "METRES")]
    pub diameters: Option<Vec<f64>>,
    /// Formation: start placements, comma-separated.
    #[arg(long, value_delimiter = ',', value_parser = crate::command_line::placements())]
    pub placements: Option<Vec<String>>,
    /// Formation: DK's activation probabilities P_r, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub activation_probabilities: Option<Vec<f64>>,
    /// Formation: `truth` (default) or `camera` (every run localizes by the simulated overhead
    /// camera).
    #[arg(long, value_parser = crate::command_line::localizations())]
    pub localization: Option<String>,
    /// Formation: STATE's `phi_main` in every STATE run: `corrected` (default), `printed` or
    /// `printed-completed`.
    #[arg(long, value_parser = crate::command_line::state_rules())]
    pub state_rule: Option<String>,
    /// Write every run's pictures (coverage: `coverage*.svg|png` and `timeline.csv`;
    /// formation: `formation.svg|png`) into OUT/pictures/RUN/; off by default, so sweeps stay
    /// fast.
    #[arg(long)]
    pub pictures: bool,
}

/// The mission a sweep runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mission {
    /// Coverage (chapters 4 and 5): [`resolve`] and [`run`].
    Coverage,
    /// Uniform circle formation (chapter 3): [`super::formation`].
    Formation,
    /// Balanced partitioning (chapter 6): [`super::partition`].
    Partition,
}

/// The mission of a sweep: the flag, else the experiment's `mission` key, else coverage.
pub fn mission(file: Option<&ExperimentFile>, flags: &SweepFlags) -> anyhow::Result<Mission> {
    match flags.mission.as_deref().or(file.and_then(|f| f.mission.as_deref())) {
        None | Some("coverage") => Ok(Mission::Coverage),
        Some("formation") => Ok(Mission::Formation),
        Some("partition") => Ok(Mission::Partition),
        Some(other) => bail!("mission {other:?}: expected \"coverage\", \"formation\" or \"partition\""),
    }
}

/// Refuses the first setting that is given but belongs to the other mission: `settings` pairs a
/// flag or key name with whether it was given.
pub(crate) fn refuse_other_mission(settings: &[(&str, bool)], other: &str, this: &str) -> anyhow::Result<()> {
    if let Some((name, _)) = settings.iter().find(|(_, given)| *given) {
        bail!("{name} is a {other} sweep setting; a {this} sweep does not use it");
    }
    Ok(())
}

/// The resolved axes of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Experiment {
    /// Report title.
    pub title: String,
    /// Maps as given.
    pub maps: Vec<String>,
    /// Algorithms.
    pub algorithms: Vec<Algorithm>,
    /// Team sizes.
    pub robots: Vec<u16>,
    /// The seeds.
    pub seeds: crate::command_line::Seeds,
    /// Comparisons.
    pub compare: Vec<(Algorithm, Algorithm)>,
    /// Kill a random robot every this many iterations.
    pub kill_every: Option<u64>,
    /// The experiment's `[faults]` (without `kill_every`, which is [`Self::kill_every`]).
    #[serde(skip)]
    faults: Option<FaultsFile>,
    /// `--kill`, `--freeze` and `--restart` as given, in every run.
    pub kills: Vec<String>,
    /// See [`Self::kills`].
    pub freezes: Vec<String>,
    /// See [`Self::kills`].
    pub restarts: Vec<String>,
    /// Output directory.
    pub out: PathBuf,
    /// Worker threads.
    pub jobs: usize,
    #[serde(skip)]
    params: AlgorithmParams,
    #[serde(skip)]
    timing: Option<TimingFile>,
    max_iterations: Option<u64>,
    timeout_s: Option<u64>,
    cell_size: Option<f64>,
    /// `--pictures`: every run's pictures under `out/pictures/`.
    #[serde(skip)]
    pub pictures: bool,
}

fn parse_algorithm(name: &str, context: &str) -> anyhow::Result<Algorithm> {
    Algorithm::parse(name.trim()).with_context(|| {
        let known: Vec<&str> = Algorithm::ALL.iter().map(|a| a.name()).collect();
        format!("{context}: unknown algorithm {name:?}: expected one of {}", known.join(", "))
    })
}

/// Merges an experiment file (if any) and flags, and checks every axis.
pub fn resolve(file: Option<(&Path, ExperimentFile)>, flags: &SweepFlags) -> anyhow::Result<Experiment> {
    let (base, file) = match file {
        Some((path, file)) => (path.parent().map(Path::to_path_buf).unwrap_or_default(), file),
        None => (PathBuf::from("."), ExperimentFile::default()),
    };
    if mission(Some(&file), flags)? != Mission::Coverage {
        bail!("this is a formation sweep: resolve it with sweep::formation::resolve");
    }
    refuse_other_mission(
        &[
            ("--diameters", flags.diameters.is_some()),
            ("--placements", flags.placements.is_some()),
            ("--activation-probabilities", flags.activation_probabilities.is_some()),
            ("--localization", flags.localization.is_some()),
            ("--state-rule", flags.state_rule.is_some()),
            ("diameters", file.diameters.is_some()),
            ("placements", file.placements.is_some()),
            ("activation_probabilities", file.activation_probabilities.is_some()),
            ("teams", file.teams.is_some()),
            ("max_activations", file.max_activations.is_some()),
            ("localization", file.localization.is_some()),
            ("camera_realism", file.camera_realism.is_some()),
            ("state_rule", file.state_rule.is_some()),
        ],
        "formation",
        "coverage",
    )?;
    let failure_kind = match file.kind.as_deref() {
        None | Some("coverage") => false,
        Some("failure") => true,
        Some(other) => bail!("experiment kind {other:?}: expected \"coverage\" or \"failure\""),
    };
    let default_algorithms: Vec<String> = if failure_kind {
        ["fast", "burgard", "yamauchi"].map(String::from).to_vec()
    } else {
        Algorithm::ALL.iter().map(|a| a.name().to_owned()).collect()
    };
    let maps = match (&flags.maps, file.maps) {
        (Some(maps), _) => maps.clone(),
        (None, Some(maps)) => {
            maps.into_iter().map(|m| if crate::maps::is_shipped(&m) { m } else { base.join(m).display().to_string() }).collect()
        }
        (None, None) => vec!["free-world".into(), "outdoor".into(), "office".into()],
    };
    let algorithms = flags.algorithms.clone().or(file.algorithms).unwrap_or(default_algorithms);
    let robots = flags.robots.clone().or(file.robots).unwrap_or_else(|| vec![2, 4, 6, 8, 10]);
    let seeds = flags.seeds.clone().or(file.seeds).unwrap_or(crate::command_line::Seeds::Count(25));
    for (axis, empty) in [("maps", maps.is_empty()), ("algorithms", algorithms.is_empty()), ("robots", robots.is_empty())] {
        if empty {
            bail!("the sweep's {axis} axis is empty: give at least one value");
        }
    }
    if let Some(zero) = robots.iter().find(|r| **r == 0) {
        bail!("the sweep's robots axis has a team size of {zero}: every team needs at least 1 robot");
    }
    let algorithms = algorithms.iter().map(|a| parse_algorithm(a, "the algorithms axis")).collect::<anyhow::Result<Vec<_>>>()?;
    let compare_texts = if flags.compare.is_empty() { file.compare.unwrap_or_default() } else { flags.compare.clone() };
    let mut compare = Vec::new();
    for text in &compare_texts {
        let (a, b) = text.split_once(':').with_context(|| format!("--compare {text:?}: expected A:B, e.g. fast:cac"))?;
        let (a, b) = (parse_algorithm(a, "--compare")?, parse_algorithm(b, "--compare")?);
        for side in [a, b] {
            if !algorithms.contains(&side) {
                bail!("--compare {text:?}: {side} is not on the algorithms axis");
            }
        }
        compare.push((a, b));
    }
    let faults = file.faults;
    if faults.as_ref().is_some_and(|faults| faults.kill_every.is_some()) {
        bail!("[faults] kill_every: a sweep's random kills are `failures = \"kill-every:K\"` (or --failures)");
    }
    let failures = flags.failures.clone().or(file.failures).or_else(|| failure_kind.then(|| "kill-every:250".to_owned()));
    let kill_every = match failures.as_deref() {
        None | Some("none") => None,
        // The fault grammar's `--kill-every` value (`kill-every:K`, or `K` alone), read by the
        // one parser every run uses.
        Some(text) => Some(coord::host::faults::parse_kill_every(text).map_err(|e| anyhow::anyhow!("--failures {text:?}: {e}; or none"))?),
    };
    let jobs = flags.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)).max(1);
    let default_title = if failure_kind { "Failure experiment" } else { "Coverage sweep" };
    let params = file.params.unwrap_or_default();
    params.validate()?;
    Ok(Experiment {
        title: file.title.unwrap_or_else(|| default_title.to_owned()),
        maps,
        algorithms,
        robots,
        seeds,
        compare,
        kill_every,
        faults,
        kills: flags.kills.clone(),
        freezes: flags.freezes.clone(),
        restarts: flags.restarts.clone(),
        out: flags.out.clone().unwrap_or_else(|| PathBuf::from("runs/sweep")),
        jobs,
        params,
        timing: file.timing,
        max_iterations: file.max_iterations,
        timeout_s: file.timeout_s,
        cell_size: file.cell_size,
        pictures: flags.pictures,
    })
}

/// One run of the product.
#[derive(Debug, Clone)]
struct Job {
    map: String,
    algorithm: Algorithm,
    robots: u16,
    seed: u64,
}

/// What a sweep produced.
#[derive(Debug)]
pub struct SweepOutcome {
    /// One row per run.
    pub rows: Vec<RunRow>,
    /// The comparisons.
    pub comparisons: Vec<report::Comparison>,
    /// Runs that failed or did not complete, described.
    pub problems: Vec<String>,
    /// Moves made over all runs (for the moves-per-second figure of the benchmark).
    pub total_moves: u64,
}

/// Runs the sweep and writes its files into `experiment.out`.
pub fn run(experiment: &Experiment) -> anyhow::Result<SweepOutcome> {
    run_shard(experiment, None)
}

/// Runs the cases of `shard` (every case without one) and writes their files, and for a shard
/// `shard.json` ([`super::shard`]).
pub fn run_shard(experiment: &Experiment, shard: Option<&super::shard::ShardPlan>) -> anyhow::Result<SweepOutcome> {
    std::fs::create_dir_all(&experiment.out).with_context(|| format!("creating {}", experiment.out.display()))?;
    // Load every map first: a bad map is an error of the sweep, not of each of its runs.
    let mut terrains: BTreeMap<String, Terrain> = BTreeMap::new();
    for map in &experiment.maps {
        let terrain = crate::maps::load(map, experiment.cell_size).with_context(|| format!("loading map {map}"))?;
        if terrain.free_cell_count() == 0 {
            bail!("map {map} has no free cell to cover");
        }
        // A team that cannot be placed fails every run the same way: an error of the sweep.
        if let Some(largest) = experiment.robots.iter().max() {
            crate::maps::choose_starts(&terrain, usize::from(*largest), &[], 1).with_context(|| format!("map {map}, {largest} robots"))?;
        }
        terrains.insert(map.clone(), terrain);
    }
    let jobs = jobs_of(experiment);
    check_faults(experiment, &jobs)?;
    let cases = super::shard::cases_of(jobs.len(), shard.map(|plan| plan.shard));
    let selected: Vec<Job> = cases.iter().map(|case| jobs[*case].clone()).collect();
    let results =
        run_parallel(&selected, experiment.jobs, |job| run_one(experiment, job, &terrains[&job.map]).map_err(|e| format!("{e:#}")))?;
    if let Some(plan) = shard {
        super::shard::write(&experiment.out, plan, "coverage", experiment.jobs, jobs.len(), &cases, &results)?;
    }
    finish(experiment, &selected, results)
}

/// A fault schedule that does not fit a team (a rank outside it, a bad moment) fails every run
/// of that team the same way: an error of the sweep, named once, before anything runs. Resolved
/// by the code every run resolves with.
fn check_faults(experiment: &Experiment, jobs: &[Job]) -> anyhow::Result<()> {
    let mut checked = std::collections::BTreeSet::new();
    for job in jobs {
        if checked.insert((job.algorithm, job.robots)) {
            config::resolve(case_file(experiment), &case_flags(experiment, job), Path::new("."), &experiment.out.display().to_string())
                .with_context(|| format!("the sweep's faults with {} and {} robots", job.algorithm, job.robots))?;
        }
    }
    Ok(())
}

/// Writes the files of a sweep whose shards ran elsewhere, from their results in case order.
pub fn merge(experiment: &Experiment, results: Vec<Option<Result<Metrics, String>>>) -> anyhow::Result<SweepOutcome> {
    std::fs::create_dir_all(&experiment.out).with_context(|| format!("creating {}", experiment.out.display()))?;
    let jobs = jobs_of(experiment);
    if results.len() != jobs.len() {
        bail!("the shards hold {} cases but this sweep has {}", results.len(), jobs.len());
    }
    finish(experiment, &jobs, results)
}

/// The sweep's cases in their fixed order: maps, team sizes, seeds, algorithms.
fn jobs_of(experiment: &Experiment) -> Vec<Job> {
    let mut jobs = Vec::new();
    for map in &experiment.maps {
        for robots in &experiment.robots {
            for seed in experiment.seeds.values() {
                for algorithm in &experiment.algorithms {
                    jobs.push(Job { map: map.clone(), algorithm: *algorithm, robots: *robots, seed });
                }
            }
        }
    }
    jobs
}

/// The rows, comparisons and problems of `jobs` and their results, and the sweep's files.
fn finish(experiment: &Experiment, jobs: &[Job], results: Vec<Option<Result<Metrics, String>>>) -> anyhow::Result<SweepOutcome> {
    let mut rows = Vec::with_capacity(jobs.len());
    let mut metrics_rows = Vec::with_capacity(jobs.len());
    let mut problems = Vec::new();
    for (job, result) in jobs.iter().zip(results) {
        let label = format!("{} on {} with {} robots, seed {}", job.algorithm, job.map, job.robots, job.seed);
        let command = reproduce(experiment, job);
        match result {
            Some(Ok(metrics)) => {
                if !metrics.completed {
                    problems.push(format!(
                        "{label}: did not complete ({}, {} cells unvisited); reproduce: {command}",
                        metrics.end_reason, metrics.cells_unvisited
                    ));
                }
                rows.push(row_of(job, Some(&metrics), None));
                metrics_rows.push((job.clone(), Some(metrics), None));
            }
            Some(Err(error)) => {
                problems.push(format!("{label}: failed: {error}; reproduce: {command}"));
                rows.push(row_of(job, None, Some(error.clone())));
                metrics_rows.push((job.clone(), None, Some(error)));
            }
            None => {
                problems.push(format!("{label}: never ran; reproduce: {command}"));
                rows.push(row_of(job, None, Some("never ran".into())));
                metrics_rows.push((job.clone(), None, Some("never ran".into())));
            }
        }
    }
    let pairs: Vec<(String, String)> = experiment.compare.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect();
    let comparisons = report::compare(&rows, &pairs);
    let total_moves = metrics_rows.iter().filter_map(|(_, m, _)| m.as_ref()).map(|m| m.total_moves).sum();
    let file = case_file(experiment);
    if !problems.is_empty() && file != ConfigFile::default() {
        let path = experiment.out.join("case.toml");
        let text = toml::to_string(&file).context("writing case.toml")?;
        std::fs::write(&path, format!("# The settings of this sweep's runs that have no flag; see problems.txt.\n{text}"))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    write_outputs(experiment, &rows, &metrics_rows, &comparisons, &problems)?;
    Ok(SweepOutcome { rows, comparisons, problems, total_moves })
}

/// Runs `work` on every job in up to `threads` worker threads, with a progress bar, and returns
/// the results in job order; `None` marks a job that never ran. Both sweeps run through here.
pub(crate) fn run_parallel<J: Sync, R: Send>(jobs: &[J], threads: usize, work: impl Fn(&J) -> R + Sync) -> anyhow::Result<Vec<Option<R>>> {
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} runs ({per_sec}, eta {eta}) {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<R>>> = Mutex::new(jobs.iter().map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1).min(jobs.len()) {
            scope.spawn(|| loop {
                let index = next.fetch_add(1, Ordering::Relaxed);
                let Some(job) = jobs.get(index) else { break };
                let result = work(job);
                if let Ok(mut results) = results.lock() {
                    results[index] = Some(result);
                }
                bar.inc(1);
            });
        }
    });
    bar.finish_and_clear();
    results.into_inner().map_err(|_| anyhow::anyhow!("a sweep worker panicked"))
}

/// The settings of a case that no flag sets (the algorithms' parameters and the timing): the
/// config file its reproduce command names, written as `DIR/case.toml` when it is not empty.
fn case_file(experiment: &Experiment) -> ConfigFile {
    ConfigFile {
        params: (experiment.params != AlgorithmParams::default()).then(|| experiment.params.clone()),
        timing: experiment.timing.clone(),
        faults: experiment.faults.clone(),
        ..ConfigFile::default()
    }
}

/// The flags of the `orchestrator simulate` that is this case (with [`case_file`]).
fn case_flags(experiment: &Experiment, job: &Job) -> Overrides {
    Overrides {
        algorithm: Some(job.algorithm.name().to_owned()),
        map: Some(job.map.clone()),
        cell_size: experiment.cell_size,
        robots: Some(job.robots),
        seed: Some(job.seed),
        kill_every: experiment.kill_every.map(|k| k.to_string()),
        kills: experiment.kills.clone(),
        freezes: experiment.freezes.clone(),
        restarts: experiment.restarts.clone(),
        max_iterations: experiment.max_iterations,
        timeout_s: experiment.timeout_s,
        ..Overrides::default()
    }
}

/// The command that gives this case back, as every sweep's failing cases print it.
fn reproduce(experiment: &Experiment, job: &Job) -> String {
    let file = (case_file(experiment) != ConfigFile::default()).then(|| experiment.out.join("case.toml"));
    let flags = Overrides { out: Some("runs/reproduce".into()), ..case_flags(experiment, job) };
    super::reproduce::command(file.as_deref(), &flags)
}

fn run_one(experiment: &Experiment, job: &Job, terrain: &Terrain) -> anyhow::Result<Metrics> {
    let mut resolved =
        config::resolve(case_file(experiment), &case_flags(experiment, job), Path::new("."), &experiment.out.display().to_string())?;
    let starts = crate::maps::choose_starts(terrain, usize::from(job.robots), &[], job.seed)?;
    resolved.starts = starts.iter().map(|c| [c.row, c.col]).collect();
    if experiment.pictures {
        let name = format!("{}-{}-n{}-s{}", super::plot::file_stem(&job.map), job.algorithm.name(), job.robots, job.seed);
        return crate::simulate::simulate_with_pictures(&resolved, terrain.clone(), &experiment.out.join("pictures").join(name));
    }
    crate::simulate::simulate_metrics(&resolved, terrain.clone())
}

/// The report's `failures` setting: the random kills and the fixed schedule.
fn failures_setting(experiment: &Experiment) -> String {
    let mut parts = Vec::new();
    if let Some(k) = experiment.kill_every {
        parts.push(format!("a random robot killed every {k} iterations until one is left"));
    }
    let flag_given = !(experiment.kills.is_empty() && experiment.freezes.is_empty() && experiment.restarts.is_empty());
    let file = experiment.faults.as_ref().filter(|_| !flag_given);
    let list = |flag: &str, given: &[String], in_file: Option<&Vec<String>>| -> Option<String> {
        let values: Vec<&String> =
            if flag_given { given.iter().collect() } else { in_file.map(|v| v.iter().collect()).unwrap_or_default() };
        (!values.is_empty()).then(|| format!("{flag} {}", values.iter().map(|v| v.as_str()).collect::<Vec<_>>().join(", ")))
    };
    parts.extend(list("kill", &experiment.kills, file.and_then(|f| f.kill_at.as_ref())));
    parts.extend(list("freeze", &experiment.freezes, file.and_then(|f| f.freeze.as_ref())));
    parts.extend(list("restart", &experiment.restarts, file.and_then(|f| f.restart.as_ref())));
    if experiment.faults.as_ref().is_some_and(|f| f.network.is_some()) {
        parts.push("network faults ([faults.network], case.toml)".to_owned());
    }
    if parts.is_empty() {
        "none".to_owned()
    } else {
        parts.join("; ")
    }
}

fn row_of(job: &Job, metrics: Option<&Metrics>, failed: Option<String>) -> RunRow {
    RunRow {
        map: job.map.clone(),
        algorithm: job.algorithm.to_string(),
        robots: job.robots,
        seed: job.seed,
        completed: metrics.is_some_and(|m| m.completed),
        iterations: metrics.map_or(0, |m| m.iterations),
        redundancy_pct: metrics.map_or(f64::NAN, |m| m.redundancy_pct),
        largest_region_pct: metrics.map_or([None; 3], |m| [m.largest_region_pct_25, m.largest_region_pct_50, m.largest_region_pct_75]),
        failed,
    }
}

fn write_outputs(
    experiment: &Experiment,
    rows: &[RunRow],
    metrics: &[(Job, Option<Metrics>, Option<String>)],
    comparisons: &[report::Comparison],
    problems: &[String],
) -> anyhow::Result<()> {
    let out = &experiment.out;
    let write = |name: &str, text: &str| -> anyhow::Result<()> {
        let path = out.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
    };
    write("runs.csv", &runs_csv(metrics))?;
    write("summary.json", &(serde_json::to_string_pretty(comparisons).context("serialising summary.json")? + "\n"))?;
    let mut markdown = report::render_markdown(rows, comparisons, &experiment.title);
    markdown.push_str(&format!(
        "\n## Settings\n\n- maps: {}\n- algorithms: {}\n- robots: {}\n- seeds: {}\n- failures: {}\n- version: {}\n",
        experiment.maps.join(", "),
        experiment.algorithms.iter().map(|a| a.name()).collect::<Vec<_>>().join(", "),
        experiment.robots.iter().map(|r| r.to_string()).collect::<Vec<_>>().join(", "),
        experiment.seeds,
        failures_setting(experiment),
        crate::version(),
    ));
    write("report.md", &markdown)?;
    let plots = out.join("plots");
    std::fs::create_dir_all(&plots).with_context(|| format!("creating {}", plots.display()))?;
    for (name, svg, csv) in super::plot::sweep_plots(rows) {
        let path = plots.join(&name);
        std::fs::write(&path, svg).with_context(|| format!("writing {}", path.display()))?;
        let path = path.with_extension("csv");
        std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;
    }
    if !problems.is_empty() {
        let mut file = std::fs::File::create(out.join("problems.txt")).context("writing problems.txt")?;
        for problem in problems {
            writeln!(file, "{problem}").context("writing problems.txt")?;
        }
    }
    Ok(())
}

/// `runs.csv`: one row per run, every scalar field of metrics.json as a column (in its order),
/// each list field as the number of its non-null entries (`failures_count`; `recovery_ms_count`,
/// the failures recovered from), plus `error` for runs that failed.
fn runs_csv(runs: &[(Job, Option<Metrics>, Option<String>)]) -> String {
    // The columns come from the metrics type itself, so the header is the same whether or not any
    // run succeeded.
    let mut columns: Vec<String> = ["algorithm", "map", "robots", "seed"].map(String::from).to_vec();
    if let Some(object) = serde_json::to_value(Metrics::default()).ok().as_ref().and_then(|v| v.as_object()) {
        for (key, field) in object {
            let column = if field.is_array() { format!("{key}_count") } else { key.clone() };
            if !columns.contains(&column) {
                columns.push(column);
            }
        }
    }
    let mut records: Vec<BTreeMap<String, String>> = Vec::new();
    for (job, metrics, error) in runs {
        let mut record = BTreeMap::new();
        let value = metrics.as_ref().and_then(|m| serde_json::to_value(m).ok());
        let base = serde_json::json!({ "algorithm": job.algorithm.name(), "map": job.map, "robots": job.robots, "seed": job.seed });
        for source in [Some(&base), value.as_ref()].into_iter().flatten() {
            if let Some(object) = source.as_object() {
                for (key, field) in object {
                    if let serde_json::Value::Array(items) = field {
                        let column = format!("{key}_count");
                        if !columns.contains(&column) {
                            columns.push(column.clone());
                        }
                        record.insert(column, items.iter().filter(|item| !item.is_null()).count().to_string());
                        continue;
                    }
                    let text = match field {
                        serde_json::Value::String(s) => s.clone(),
                        serde_json::Value::Number(n) => n.to_string(),
                        serde_json::Value::Bool(b) => b.to_string(),
                        serde_json::Value::Null => String::new(),
                        _ => continue,
                    };
                    if !columns.contains(key) {
                        columns.push(key.clone());
                    }
                    record.insert(key.clone(), text);
                }
            }
        }
        record.insert("error".into(), error.clone().unwrap_or_default());
        records.push(record);
    }
    columns.push("error".into());
    let mut text = columns.iter().map(|c| csv_field(c)).collect::<Vec<_>>().join(",") + "\n";
    for record in records {
        let line: Vec<String> = columns.iter().map(|c| csv_field(record.get(c).map(String::as_str).unwrap_or(""))).collect();
        text.push_str(&line.join(","));
        text.push('\n');
    }
    text
}

/// A CSV field, quoted when it holds a comma, a quote or a line break.
pub(crate) fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_owned()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn empty_axes_and_bad_names_are_refused_by_name() {
        let empty = SweepFlags { robots: Some(vec![]), ..SweepFlags::default() };
        assert!(resolve(None, &empty).unwrap_err().to_string().contains("robots axis is empty"));
        let file = ExperimentFile { algorithms: Some(vec![]), ..ExperimentFile::default() };
        assert!(resolve(Some((Path::new("x.toml"), file)), &SweepFlags::default()).unwrap_err().to_string().contains("algorithms axis"));
        let bad = SweepFlags { algorithms: Some(vec!["fats".into()]), ..SweepFlags::default() };
        assert!(resolve(None, &bad).unwrap_err().to_string().contains("\"fats\""));
        let zero = SweepFlags { robots: Some(vec![2, 0]), ..SweepFlags::default() };
        assert!(resolve(None, &zero).unwrap_err().to_string().contains("team size of 0"));
        let off_axis = SweepFlags { algorithms: Some(vec!["fast".into()]), compare: vec!["fast:cac".into()], ..SweepFlags::default() };
        assert!(resolve(None, &off_axis).unwrap_err().to_string().contains("not on the algorithms axis"));
        let failures = SweepFlags { failures: Some("kill-every:0".into()), ..SweepFlags::default() };
        assert!(resolve(None, &failures).is_err());
    }

    #[test]
    fn the_failure_kind_defaults_to_the_thesis_experiment() {
        let file = ExperimentFile { kind: Some("failure".into()), ..ExperimentFile::default() };
        let experiment = resolve(Some((Path::new("f.toml"), file)), &SweepFlags::default()).unwrap();
        assert_eq!(experiment.algorithms, vec![Algorithm::Fast, Algorithm::Burgard, Algorithm::Yamauchi]);
        assert_eq!(experiment.kill_every, Some(250));
    }

    #[test]
    fn csv_quotes_what_needs_quoting() {
        assert_eq!(csv_field("plain"), "plain");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
    }
}
