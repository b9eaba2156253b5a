//! `orchestrator sweep --mission partition`: the thesis's method (mbcp) against the KH and
//! DARP baselines over floor plans and team sizes (thesis 6.8.2, Tables 6.1-6.8), on the
//! simulated host, and the files they add up to (`runs.csv`, `report.md`, `summary.json`).
//!
//! The proposed method runs once per (map, team size): for a fixed GA seed its parts do not
//! depend on where the robots start (the pipeline's tests check this), so more seeds would only
//! repeat it. KH and DARP run once per seed 1..=S, each seed drawing the random placement, as the
//! thesis averaged KH over 100 random placements. Every run is an `orchestrator simulate
//! --mission partition` resolved from the same flags, so a row's reproduce command gives it back.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use coord::partition::pipeline::Method;
use serde::Serialize;

use super::run::{run_parallel, ExperimentFile, SweepFlags};
use super::stats::{mean, sample_sd};
use crate::config::{ConfigFile, Overrides};
use crate::partition::config::{resolve as resolve_run, PartitionResolved};
use crate::partition::metrics::PartitionMetrics;

/// The resolved axes of a partition sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PartitionExperiment {
    /// Report title.
    pub title: String,
    /// Maps as given.
    pub maps: Vec<String>,
    /// Methods, in report order.
    pub algorithms: Vec<Method>,
    /// Team sizes.
    pub robots: Vec<u16>,
    /// KH and DARP run these seeds; mbcp the first of them.
    pub seeds: crate::command_line::Seeds,
    /// Output directory.
    pub out: PathBuf,
    /// Worker threads.
    pub jobs: usize,
}

/// One run's row of `runs.csv`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PartitionRow {
    /// Map as given.
    pub map: String,
    /// Method.
    pub algorithm: String,
    /// Team size.
    pub robots: u16,
    /// Seed.
    pub seed: u64,
    /// Parts made.
    pub parts: usize,
    /// Sample SD of the part areas, m².
    pub sd_m2: f64,
    /// Largest part, m².
    pub max_area_m2: f64,
    /// Smallest part, m².
    pub min_area_m2: f64,
    /// Largest minus smallest, m².
    pub max_minus_min_m2: f64,
    /// SD over mean.
    pub cv: f64,
    /// Eq. 6.1.
    pub balancing_factor: f64,
    /// Rooms split between parts (empty without ground truth).
    pub rooms_cut: Option<usize>,
    /// mbcp: the topological graph's exact optimum, where the pipeline could compute it.
    pub optimum_balancing_factor: Option<f64>,
    /// Partitioned area, m².
    pub free_m2: f64,
    /// Pipeline wall time, ms.
    pub wall_ms: f64,
    /// The command that gives this run back.
    pub reproduce: String,
}

/// Merges the experiment file and flags.
pub fn resolve(file: Option<(&Path, ExperimentFile)>, flags: &SweepFlags) -> anyhow::Result<PartitionExperiment> {
    let (base, file) = match file {
        Some((path, file)) => (path.parent().map(Path::to_path_buf).unwrap_or_default(), file),
        None => (PathBuf::from("."), ExperimentFile::default()),
    };
    let coverage_or_formation = [
        ("--compare", !flags.compare.is_empty() || file.compare.is_some()),
        ("--failures", flags.failures.is_some() || file.failures.is_some()),
        ("--kill", !flags.kills.is_empty()),
        ("--freeze", !flags.freezes.is_empty()),
        ("--restart", !flags.restarts.is_empty()),
        ("faults", file.faults.is_some()),
        ("--diameters", flags.diameters.is_some() || file.diameters.is_some()),
        ("--placements", flags.placements.is_some() || file.placements.is_some()),
        ("--activation-probabilities", flags.activation_probabilities.is_some() || file.activation_probabilities.is_some()),
        ("params", file.params.is_some()),
        ("timing", file.timing.is_some()),
        ("max_iterations", file.max_iterations.is_some()),
        ("timeout_s", file.timeout_s.is_some()),
        ("cell_size", file.cell_size.is_some()),
        ("teams", file.teams.is_some()),
        ("max_activations", file.max_activations.is_some()),
        ("--localization", flags.localization.is_some() || file.localization.is_some()),
        ("camera_realism", file.camera_realism.is_some()),
        ("kind", file.kind.is_some()),
    ];
    if let Some((name, _)) = coverage_or_formation.iter().find(|(_, given)| *given) {
        bail!("{name} is not a partition sweep setting");
    }
    let maps: Vec<String> = match (&flags.maps, file.maps) {
        (Some(maps), _) => maps.clone(),
        (None, Some(maps)) => maps
            .into_iter()
            .map(|m| if crate::partition::config::SHIPPED_PLANS.contains(&m.as_str()) { m } else { base.join(m).display().to_string() })
            .collect(),
        (None, None) => crate::partition::config::SHIPPED_PLANS.iter().map(|s| s.to_string()).collect(),
    };
    let names = flags.algorithms.clone().or(file.algorithms).unwrap_or_else(|| Method::ALL.iter().map(|m| m.name().to_owned()).collect());
    let algorithms = names
        .iter()
        .map(|n| Method::parse(n).ok_or_else(|| anyhow::anyhow!("unknown partition algorithm {n:?}: expected mbcp, kh or darp")))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let robots = flags.robots.clone().or(file.robots).unwrap_or_else(|| vec![4, 5, 6, 7]);
    if robots.contains(&0) {
        bail!("team sizes must be at least 1");
    }
    let seeds = flags.seeds.clone().or(file.seeds).unwrap_or(crate::command_line::Seeds::Count(100));
    Ok(PartitionExperiment {
        title: file.title.unwrap_or_else(|| "Balanced partitioning (thesis 6.8.2)".into()),
        maps,
        algorithms,
        robots,
        seeds,
        out: flags.out.clone().unwrap_or_else(|| PathBuf::from("runs/sweep-partition")),
        jobs: flags.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
    })
}

/// What a sweep produced.
#[derive(Debug)]
pub struct PartitionSweepOutcome {
    /// One row per run, in job order.
    pub rows: Vec<PartitionRow>,
    /// Runs that failed, with their reproduce command.
    pub problems: Vec<String>,
}

#[derive(Debug, Clone)]
struct Job {
    map: String,
    algorithm: Method,
    robots: u16,
    seed: u64,
}

/// The flags of the `orchestrator simulate` that is this run.
fn overrides(job: &Job) -> Overrides {
    Overrides {
        mission: Some("partition".into()),
        algorithm: Some(job.algorithm.name().into()),
        map: Some(job.map.clone()),
        robots: Some(job.robots),
        seed: Some(job.seed),
        ..Overrides::default()
    }
}

fn resolved_for(experiment: &PartitionExperiment, job: &Job) -> anyhow::Result<PartitionResolved> {
    Ok(resolve_run(ConfigFile::default(), &overrides(job), Path::new("."), &experiment.out.display().to_string())?)
}

fn reproduce(job: &Job) -> String {
    super::reproduce::command(None, &overrides(job))
}

/// Runs every job on `jobs` threads and writes the sweep's files.
pub fn run(experiment: &PartitionExperiment) -> anyhow::Result<PartitionSweepOutcome> {
    run_shard(experiment, None)
}

/// Runs the cases of `shard` (every case without one) and writes their files, and for a shard
/// `shard.json` ([`super::shard`]).
pub fn run_shard(experiment: &PartitionExperiment, shard: Option<&super::shard::ShardPlan>) -> anyhow::Result<PartitionSweepOutcome> {
    std::fs::create_dir_all(&experiment.out).with_context(|| format!("creating {}", experiment.out.display()))?;
    let jobs = jobs_of(experiment);
    let cases = super::shard::cases_of(jobs.len(), shard.map(|plan| plan.shard));
    let selected: Vec<Job> = cases.iter().map(|case| jobs[*case].clone()).collect();
    // Each plan (floor and ground-truth rooms) is loaded once; a plan that does not load fails
    // the sweep before any run.
    let mut floors = BTreeMap::new();
    for map in &experiment.maps {
        let probe = resolved_for(experiment, &Job { map: map.clone(), algorithm: Method::Mbcp, robots: 1, seed: 1 })?;
        floors.insert(map.clone(), crate::partition::load_plan(&probe)?);
    }
    println!("sweep: {} simulated partition runs on {} threads into {}", selected.len(), experiment.jobs, experiment.out.display());
    let results = run_parallel(&selected, experiment.jobs, |job| -> Result<PartitionMetrics, String> {
        let resolved = resolved_for(experiment, job).map_err(|e| format!("{e:#}"))?;
        Ok(crate::partition::simulate(&resolved, &floors[&job.map]).map_err(|e| format!("{e:#}"))?.1)
    })?;
    if let Some(plan) = shard {
        super::shard::write(&experiment.out, plan, "partition", experiment.jobs, jobs.len(), &cases, &results)?;
    }
    finish(experiment, &selected, results)
}

/// Writes the files of a sweep whose shards ran elsewhere, from their results in case order.
pub fn merge(
    experiment: &PartitionExperiment,
    results: Vec<Option<Result<PartitionMetrics, String>>>,
) -> anyhow::Result<PartitionSweepOutcome> {
    std::fs::create_dir_all(&experiment.out).with_context(|| format!("creating {}", experiment.out.display()))?;
    let jobs = jobs_of(experiment);
    if results.len() != jobs.len() {
        bail!("the shards hold {} cases but this sweep has {}", results.len(), jobs.len());
    }
    finish(experiment, &jobs, results)
}

/// The sweep's cases in their fixed order: maps, team sizes, methods, seeds.
fn jobs_of(experiment: &PartitionExperiment) -> Vec<Job> {
    let mut jobs = Vec::new();
    for map in &experiment.maps {
        for &robots in &experiment.robots {
            for &algorithm in &experiment.algorithms {
                // The proposed method's parts do not depend on the seed (module doc): one run.
                let seeds = if algorithm == Method::Mbcp { vec![experiment.seeds.first()] } else { experiment.seeds.values() };
                for seed in seeds {
                    jobs.push(Job { map: map.clone(), algorithm, robots, seed });
                }
            }
        }
    }
    jobs
}

/// The rows and problems of `jobs` and their results, and the sweep's files.
fn finish(
    experiment: &PartitionExperiment,
    jobs: &[Job],
    results: Vec<Option<Result<PartitionMetrics, String>>>,
) -> anyhow::Result<PartitionSweepOutcome> {
    let mut rows = Vec::new();
    let mut problems = Vec::new();
    for (job, result) in jobs.iter().zip(results) {
        match result {
            Some(Ok(m)) => rows.push(PartitionRow {
                map: job.map.clone(),
                algorithm: job.algorithm.name().into(),
                robots: job.robots,
                seed: job.seed,
                parts: m.part_count,
                sd_m2: m.sd_m2,
                max_area_m2: m.max_area_m2,
                min_area_m2: m.min_area_m2,
                max_minus_min_m2: m.max_minus_min_m2,
                cv: m.cv,
                balancing_factor: m.balancing_factor,
                rooms_cut: m.rooms_cut,
                optimum_balancing_factor: m.method.get("optimum_balancing_factor").and_then(serde_json::Value::as_f64),
                free_m2: m.free_m2,
                wall_ms: m.wall_ms,
                reproduce: reproduce(job),
            }),
            Some(Err(error)) => problems.push(format!("{}: {error}", reproduce(job))),
            None => problems.push(format!("{}: the run did not finish", reproduce(job))),
        }
    }
    write_csv(&experiment.out.join("runs.csv"), &rows)?;
    let summary = summarise(experiment, &rows);
    let path = experiment.out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary).context("serialising the summary")? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    let path = experiment.out.join("report.md");
    std::fs::write(&path, report(experiment, &summary)).with_context(|| format!("writing {}", path.display()))?;
    if !problems.is_empty() {
        let path = experiment.out.join("problems.txt");
        std::fs::write(&path, problems.join("\n") + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(PartitionSweepOutcome { rows, problems })
}

fn write_csv(path: &Path, rows: &[PartitionRow]) -> anyhow::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?);
    writeln!(
        out,
        "map,algorithm,robots,seed,parts,sd_m2,max_area_m2,min_area_m2,max_minus_min_m2,cv,balancing_factor,rooms_cut,optimum_balancing_factor,free_m2,wall_ms,reproduce"
    )?;
    for r in rows {
        writeln!(
            out,
            "{},{},{},{},{},{:.3},{:.3},{:.3},{:.3},{:.5},{:.5},{},{},{:.3},{:.1},\"{}\"",
            r.map,
            r.algorithm,
            r.robots,
            r.seed,
            r.parts,
            r.sd_m2,
            r.max_area_m2,
            r.min_area_m2,
            r.max_minus_min_m2,
            r.cv,
            r.balancing_factor,
            r.rooms_cut.map(|c| c.to_string()).unwrap_or_default(),
            r.optimum_balancing_factor.map(|b| format!("{b:.5}")).unwrap_or_default(),
            r.free_m2,
            r.wall_ms,
            r.reproduce
        )?;
    }
    out.flush().with_context(|| format!("writing {}", path.display()))
}

/// The mean (and SD over runs) of each figure for one (map, method, team size).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseSummary {
    /// Map.
    pub map: String,
    /// Method.
    pub algorithm: String,
    /// Team size.
    pub robots: u16,
    /// Runs averaged.
    pub runs: usize,
    /// Free area partitioned, m².
    pub free_m2: f64,
    /// Mean SD of part areas, m² (Table 6.4 for KH).
    pub sd_m2: f64,
    /// Mean largest part, m² (Table 6.5).
    pub max_area_m2: f64,
    /// Mean smallest part, m² (Table 6.6).
    pub min_area_m2: f64,
    /// Mean largest minus smallest, m² (Table 6.8).
    pub max_minus_min_m2: f64,
    /// Mean SD/mean.
    pub cv: f64,
    /// SD of the CV over runs (0 for one run).
    pub cv_sd: f64,
    /// Mean balancing factor (eq. 6.1).
    pub balancing_factor: f64,
    /// Mean of max/min part area.
    pub max_over_min: f64,
    /// Mean of the graph's exact optimum balancing factor (mbcp, where computed).
    pub optimum_balancing_factor: Option<f64>,
    /// Mean rooms cut, when the map has ground truth.
    pub rooms_cut: Option<f64>,
    /// Mean pipeline wall time, ms.
    pub wall_ms: f64,
}

fn summarise(experiment: &PartitionExperiment, rows: &[PartitionRow]) -> Vec<CaseSummary> {
    let mut out = Vec::new();
    for map in &experiment.maps {
        for &algorithm in &experiment.algorithms {
            for &robots in &experiment.robots {
                let case: Vec<&PartitionRow> =
                    rows.iter().filter(|r| &r.map == map && r.algorithm == algorithm.name() && r.robots == robots).collect();
                if case.is_empty() {
                    continue;
                }
                let avg = |f: &dyn Fn(&PartitionRow) -> f64| mean(&case.iter().map(|r| f(r)).collect::<Vec<_>>()).unwrap_or(f64::NAN);
                let cvs: Vec<f64> = case.iter().map(|r| r.cv).collect();
                let rooms: Vec<f64> = case.iter().filter_map(|r| r.rooms_cut.map(|c| c as f64)).collect();
                out.push(CaseSummary {
                    map: map.clone(),
                    algorithm: algorithm.name().into(),
                    robots,
                    runs: case.len(),
                    free_m2: avg(&|r| r.free_m2),
                    sd_m2: avg(&|r| r.sd_m2),
                    max_area_m2: avg(&|r| r.max_area_m2),
                    min_area_m2: avg(&|r| r.min_area_m2),
                    max_minus_min_m2: avg(&|r| r.max_minus_min_m2),
                    cv: avg(&|r| r.cv),
                    cv_sd: sample_sd(&cvs).unwrap_or(0.0),
                    balancing_factor: avg(&|r| r.balancing_factor),
                    max_over_min: avg(&|r| if r.min_area_m2 > 0.0 { r.max_area_m2 / r.min_area_m2 } else { f64::INFINITY }),
                    optimum_balancing_factor: {
                        let optima: Vec<f64> = case.iter().filter_map(|r| r.optimum_balancing_factor).collect();
                        (optima.len() == case.len()).then(|| mean(&optima).unwrap_or(f64::NAN))
                    },
                    rooms_cut: (rooms.len() == case.len()).then(|| mean(&rooms).unwrap_or(0.0)),
                    wall_ms: avg(&|r| r.wall_ms),
                });
            }
        }
    }
    out
}

fn report(experiment: &PartitionExperiment, summary: &[CaseSummary]) -> String {
    use std::fmt::Write as _;
    let mut md = String::new();
    let _ = writeln!(md, "# {}\n", experiment.title);
    let _ = writeln!(
        md,
        "Simulated host. mbcp runs once per case (its parts do not depend on the start); kh and darp are the mean over seeds {} (random placements). Areas in m². CV = SD/mean (sample SD, n-1); BF = balancing factor of eq. 6.1 (1 is perfect, the thesis's target 1.05).\n",
        match &experiment.seeds {
            crate::command_line::Seeds::Count(n) => format!("1..={n}"),
            other => other.to_string(),
        }
    );
    type Figure = (&'static str, fn(&CaseSummary) -> String);
    let figures: [Figure; 9] = [
        ("SD of part areas, m² (Tables 6.1-6.4, 6.7)", |c| format!("{:.1}", c.sd_m2)),
        ("Largest part, m² (Tables 6.1-6.3, 6.5)", |c| format!("{:.1}", c.max_area_m2)),
        ("Smallest part, m² (Tables 6.1-6.3, 6.6)", |c| format!("{:.1}", c.min_area_m2)),
        ("Largest minus smallest, m² (Table 6.8)", |c| format!("{:.1}", c.max_minus_min_m2)),
        ("CV (SD / mean)", |c| if c.runs > 1 { format!("{:.3} ± {:.3}", c.cv, c.cv_sd) } else { format!("{:.3}", c.cv) }),
        ("Balancing factor (eq. 6.1)", |c| format!("{:.3}", c.balancing_factor)),
        ("The topological graph's exact optimum balancing factor (mbcp, graphs of at most 20 regions or trees)", |c| {
            c.optimum_balancing_factor.map(|b| format!("{b:.3}")).unwrap_or_else(|| "-".into())
        }),
        ("Largest / smallest part", |c| format!("{:.2}", c.max_over_min)),
        ("Rooms cut", |c| c.rooms_cut.map(|r| format!("{r:.2}")).unwrap_or_else(|| "-".into())),
    ];
    for map in &experiment.maps {
        let free = summary.iter().find(|c| &c.map == map).map_or(0.0, |c| c.free_m2);
        let _ = writeln!(md, "## {map} ({free:.1} m² partitioned)\n");
        for (title, value) in &figures {
            let _ = writeln!(md, "### {title}\n");
            let header: Vec<String> = experiment.robots.iter().map(|r| format!("R={r}")).collect();
            let _ = writeln!(md, "| method | {} |", header.join(" | "));
            let _ = writeln!(md, "|---|{}", "---|".repeat(experiment.robots.len()));
            for &algorithm in &experiment.algorithms {
                let cells: Vec<String> = experiment
                    .robots
                    .iter()
                    .map(|&r| {
                        summary
                            .iter()
                            .find(|c| &c.map == map && c.algorithm == algorithm.name() && c.robots == r)
                            .map_or_else(|| "-".into(), value)
                    })
                    .collect();
                let _ = writeln!(md, "| {} | {} |", algorithm.name(), cells.join(" | "));
            }
            let _ = writeln!(md);
        }
    }
    md
}
