//! `orchestrator sweep --mission formation`: STATE against DK at several activation
//! probabilities, over circle sizes, start placements, team sizes and seeds, on the simulated
//! host (thesis 3.7: Tables 3.1-3.5, figures 3.19-3.24), and the files they add up to.
//!
//! Every run is an `orchestrator simulate --mission formation` of one (team size, diameter,
//! placement, seed, algorithm, P_r), resolved from the same flags that command takes, so a run's
//! reproduce command gives it back exactly. P_r applies only to the algorithms with DK's clock
//! ([`FormationAlgorithm::has_clock`]): STATE runs once per (team, diameter, placement, seed). The
//! seed alone draws the start positions and the robots' frames, so run s of STATE and run s of DK
//! at every P_r start from the same positions, which pairs them for the Wilcoxon test.
//!
//! The coverage sweep is [`super::run`]; both share its parallel runner, the statistics of
//! [`super::stats`] and the SVG writer of [`super::plot`]. The tables are in [`report`].

pub mod report;

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use coord::formation::node::FormationAlgorithm;
use coord::formation::placement::{place, Placement};
use coord::formation::state::StateRule;
use serde::Serialize;

use super::run::{mission, refuse_other_mission, run_parallel, ExperimentFile, Mission, SweepFlags};
use crate::config::{ConfigFile, Overrides};
use crate::formation::config::{resolve as resolve_run, FormationResolved};
use crate::formation::metrics::FormationMetrics;
use report::{FormationComparison, FormationRow};

/// The e-puck's radius, for the trajectory plots' body markers.
const BODY_RADIUS_M: f64 = 0.035;

/// A team size on one circle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Team {
    /// Team size.
    pub robots: u16,
    /// Placement-circle diameter, metres.
    pub diameter_m: f64,
}

/// An algorithm at one P_r (`None` for the algorithms without DK's clock).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RunVariant {
    /// The algorithm.
    pub algorithm: FormationAlgorithm,
    /// Its P_r, if it uses one.
    pub activation_probability: Option<f64>,
}

/// The resolved axes of a formation sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FormationExperiment {
    /// Report title.
    pub title: String,
    /// Algorithms, in report order.
    pub algorithms: Vec<FormationAlgorithm>,
    /// DK's P_r values.
    pub activation_probabilities: Vec<f64>,
    /// (team size, diameter) pairs: the product of the robots and diameters axes, or the
    /// experiment's `[[teams]]`.
    pub teams: Vec<Team>,
    /// Start placements.
    pub placements: Vec<Placement>,
    /// The seeds (a count is written as a number in summary.json, as before).
    pub seeds: crate::command_line::Seeds,
    /// Activation cap per run (`None`: `orchestrator simulate`'s default).
    pub max_activations: Option<u64>,
    /// Camera sweeps (`localization = "camera"`): the camera's realism preset; every run's views
    /// come from the simulated overhead camera. `None`: the world's exact poses (`truth`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera_realism: Option<String>,
    /// STATE's `phi_main` in every STATE run (`None`: the default, `corrected`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state_rule: Option<StateRule>,
    /// Output directory.
    pub out: PathBuf,
    /// Worker threads.
    pub jobs: usize,
    /// `--pictures`: every run's `formation.svg|png` under `out/pictures/`.
    #[serde(skip)]
    pub pictures: bool,
}

impl FormationExperiment {
    /// The sweep-wide settings every run's reproduce command repeats.
    pub fn settings(&self) -> report::SweepSettings<'_> {
        report::SweepSettings {
            max_activations: self.max_activations,
            camera_realism: self.camera_realism.as_deref(),
            state_rule: self.state_rule,
        }
    }

    /// Every algorithm at every P_r it uses, in report order.
    pub fn variants(&self) -> Vec<RunVariant> {
        self.algorithms
            .iter()
            .flat_map(|algorithm| {
                let probabilities: Vec<Option<f64>> =
                    if algorithm.has_clock() { self.activation_probabilities.iter().map(|p| Some(*p)).collect() } else { vec![None] };
                probabilities.into_iter().map(|activation_probability| RunVariant { algorithm: *algorithm, activation_probability })
            })
            .collect()
    }

    /// The number of runs.
    pub fn run_count(&self) -> usize {
        self.teams.len() * self.placements.len() * self.seeds.len() * self.variants().len()
    }
}

fn refuse_duplicates<T: PartialEq + std::fmt::Debug>(axis: &str, values: &[T]) -> anyhow::Result<()> {
    for (i, value) in values.iter().enumerate() {
        if values[..i].contains(value) {
            bail!("the sweep's {axis} axis lists {value:?} twice");
        }
    }
    Ok(())
}

fn check_diameter(diameter_m: f64) -> anyhow::Result<()> {
    if !(diameter_m.is_finite() && diameter_m > 0.0) {
        bail!("the sweep's diameters axis has {diameter_m}: every diameter must be a positive number of metres");
    }
    Ok(())
}

/// Merges an experiment file (if any) and flags into a formation sweep, checking every axis and
/// that every team can be placed on its circle.
pub fn resolve(file: Option<(&Path, ExperimentFile)>, flags: &SweepFlags) -> anyhow::Result<FormationExperiment> {
    let file = file.map(|(_, file)| file).unwrap_or_default();
    if mission(Some(&file), flags)? != Mission::Formation {
        bail!("this is a coverage sweep: resolve it with sweep::run::resolve");
    }
    refuse_other_mission(
        &[
            ("--maps", flags.maps.is_some()),
            ("--compare", !flags.compare.is_empty()),
            ("--failures", flags.failures.is_some()),
            ("--kill", !flags.kills.is_empty()),
            ("--freeze", !flags.freezes.is_empty()),
            ("--restart", !flags.restarts.is_empty()),
            ("faults", file.faults.is_some()),
            ("maps", file.maps.is_some()),
            ("compare", file.compare.is_some()),
            ("failures", file.failures.is_some()),
            ("kind", file.kind.is_some()),
            ("params", file.params.is_some()),
            ("timing", file.timing.is_some()),
            ("max_iterations", file.max_iterations.is_some()),
            ("timeout_s", file.timeout_s.is_some()),
            ("cell_size", file.cell_size.is_some()),
        ],
        "coverage",
        "formation",
    )?;

    let names = flags.algorithms.clone().or(file.algorithms).unwrap_or_else(|| vec!["state".into(), "dk".into()]);
    if names.is_empty() {
        bail!("the sweep's algorithms axis is empty: give at least one value");
    }
    let algorithms = names
        .iter()
        .map(|name| {
            FormationAlgorithm::parse(name.trim()).with_context(|| {
                let known: Vec<&str> = FormationAlgorithm::ALL.iter().map(|a| a.name()).collect();
                format!("the algorithms axis: unknown formation algorithm {name:?}: expected one of {}", known.join(", "))
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    refuse_duplicates("algorithms", &algorithms)?;

    let probabilities_given = flags.activation_probabilities.is_some() || file.activation_probabilities.is_some();
    let activation_probabilities =
        flags.activation_probabilities.clone().or(file.activation_probabilities).unwrap_or_else(|| vec![0.0, 0.25, 0.5, 1.0]);
    if algorithms.iter().any(|a| a.has_clock()) {
        if activation_probabilities.is_empty() {
            bail!("the sweep's activation_probabilities axis is empty: give at least one value");
        }
        if let Some(bad) = activation_probabilities.iter().find(|p| !(0.0..=1.0).contains(*p)) {
            bail!("the sweep's activation_probabilities axis has {bad}: every P_r must be in [0, 1]");
        }
        refuse_duplicates("activation_probabilities", &activation_probabilities)?;
    } else if probabilities_given {
        bail!("activation probabilities apply only to dk (the algorithms with DK's clock), and none is on the algorithms axis");
    }

    let placement_names =
        flags.placements.clone().or(file.placements).unwrap_or_else(|| vec!["best".into(), "random".into(), "worst".into()]);
    if placement_names.is_empty() {
        bail!("the sweep's placements axis is empty: give at least one value");
    }
    let placements = placement_names
        .iter()
        .map(|name| {
            Placement::parse(name.trim()).with_context(|| {
                let known: Vec<&str> = Placement::ALL.iter().map(|p| p.name()).collect();
                format!("the placements axis: unknown placement {name:?}: expected one of {}", known.join(", "))
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    refuse_duplicates("placements", &placements)?;

    let teams = match file.teams {
        Some(teams) => {
            for (given, name) in [
                (flags.robots.is_some(), "--robots"),
                (flags.diameters.is_some(), "--diameters"),
                (file.robots.is_some(), "robots"),
                (file.diameters.is_some(), "diameters"),
            ] {
                if given {
                    bail!("the experiment's [[teams]] fix the team sizes and diameters: drop {name} or the [[teams]]");
                }
            }
            if teams.is_empty() {
                bail!("the experiment's teams list is empty: give at least one [[teams]] entry");
            }
            let mut list = Vec::new();
            for team in teams {
                if team.diameters.is_empty() {
                    bail!("the [[teams]] entry for {} robots has no diameters", team.robots);
                }
                for diameter_m in team.diameters {
                    list.push(Team { robots: team.robots, diameter_m });
                }
            }
            list
        }
        None => {
            let robots = flags.robots.clone().or(file.robots).unwrap_or_else(|| vec![5]);
            let diameters = flags.diameters.clone().or(file.diameters).unwrap_or_else(|| vec![1.0, 2.0, 3.0]);
            for (axis, empty) in [("robots", robots.is_empty()), ("diameters", diameters.is_empty())] {
                if empty {
                    bail!("the sweep's {axis} axis is empty: give at least one value");
                }
            }
            refuse_duplicates("robots", &robots)?;
            refuse_duplicates("diameters", &diameters)?;
            robots.iter().flat_map(|robots| diameters.iter().map(|diameter_m| Team { robots: *robots, diameter_m: *diameter_m })).collect()
        }
    };
    refuse_duplicates("teams", &teams)?;
    for team in &teams {
        if team.robots < 2 {
            bail!("the sweep's robots axis has a team size of {}: a formation needs at least 2 robots", team.robots);
        }
        check_diameter(team.diameter_m)?;
        // A team that cannot be placed fails every run the same way: an error of the sweep.
        for placement in &placements {
            place(*placement, usize::from(team.robots), team.diameter_m, 1)
                .with_context(|| format!("{} robots, {} placement on a {} m circle", team.robots, placement.name(), team.diameter_m))?;
        }
    }

    let seeds = flags.seeds.clone().or(file.seeds).unwrap_or(crate::command_line::Seeds::Count(25));
    if file.max_activations == Some(0) {
        bail!("max_activations must be at least 1");
    }
    let localization = flags.localization.clone().or(file.localization).unwrap_or_else(|| "truth".to_owned());
    let camera_realism = match localization.trim() {
        "truth" => {
            if file.camera_realism.is_some() {
                bail!("camera_realism needs localization = \"camera\"");
            }
            None
        }
        "camera" => {
            let realism = file.camera_realism.unwrap_or_else(|| "clean".to_owned());
            localizer::Realism::preset(&realism, 0).with_context(|| format!("camera_realism: unknown realism preset {realism:?}"))?;
            Some(realism)
        }
        other => bail!("unknown localization {other:?}: expected truth or camera"),
    };
    let state_rule = match flags.state_rule.clone().or(file.state_rule) {
        None => None,
        Some(text) => Some(text.parse::<StateRule>().map_err(anyhow::Error::msg).context("state_rule")?),
    }
    .filter(|rule| *rule != StateRule::default());
    if state_rule.is_some() && !algorithms.contains(&FormationAlgorithm::State) {
        bail!("state_rule is a setting of STATE, which this sweep does not run");
    }
    let jobs = flags.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)).max(1);
    Ok(FormationExperiment {
        title: file.title.unwrap_or_else(|| "Formation sweep".to_owned()),
        algorithms,
        activation_probabilities,
        teams,
        placements,
        seeds,
        max_activations: file.max_activations,
        camera_realism,
        state_rule,
        out: flags.out.clone().unwrap_or_else(|| PathBuf::from("runs/sweep-formation")),
        jobs,
        pictures: flags.pictures,
    })
}

/// One run of the product.
#[derive(Debug, Clone, Copy)]
struct Job {
    team: Team,
    placement: Placement,
    seed: u64,
    variant: RunVariant,
}

impl Job {
    /// The flags of the `orchestrator simulate` that is this run.
    fn overrides(&self, experiment: &FormationExperiment) -> Overrides {
        Overrides {
            mission: Some("formation".into()),
            algorithm: Some(self.variant.algorithm.name().to_owned()),
            activation_probability: self.variant.activation_probability,
            robots: Some(self.team.robots),
            placement: Some(self.placement.name().to_owned()),
            diameter: Some(self.team.diameter_m),
            seed: Some(self.seed),
            max_activations: experiment.max_activations,
            localization: experiment.camera_realism.as_ref().map(|_| "camera".to_owned()),
            state_rule: experiment.state_rule.filter(|_| self.variant.algorithm == FormationAlgorithm::State).map(|rule| rule.to_string()),
            ..Overrides::default()
        }
    }

    fn resolved(&self, experiment: &FormationExperiment) -> anyhow::Result<FormationResolved> {
        let file = ConfigFile {
            formation: experiment
                .camera_realism
                .as_ref()
                .map(|realism| crate::formation::config::FormationFile { camera_realism: Some(realism.clone()), ..Default::default() }),
            ..ConfigFile::default()
        };
        Ok(resolve_run(file, &self.overrides(experiment), Path::new("."), "runs/reproduce")?)
    }

    fn row(&self, metrics: Option<&FormationMetrics>, error: Option<String>) -> FormationRow {
        FormationRow {
            algorithm: self.variant.algorithm.name().to_owned(),
            activation_probability: self.variant.activation_probability,
            robots: self.team.robots,
            placement: self.placement.name().to_owned(),
            diameter_m: self.team.diameter_m,
            seed: self.seed,
            converged: metrics.is_some_and(|m| m.converged),
            end_reason: metrics.map_or_else(|| "failed".to_owned(), |m| m.end_reason.clone()),
            total_activations: metrics.map_or(0, |m| m.total_activations),
            max_time_s: metrics.map_or(f64::NAN, |m| m.max_time_s),
            max_angle_error_rad: metrics.and_then(|m| m.max_angle_error_rad),
            error,
        }
    }
}

/// What a formation sweep produced.
#[derive(Debug)]
pub struct FormationSweepOutcome {
    /// One row per run, in job order.
    pub rows: Vec<FormationRow>,
    /// STATE against every other variant.
    pub comparisons: Vec<FormationComparison>,
    /// Runs that failed or did not converge, described, with their reproduce commands.
    pub problems: Vec<String>,
    /// Activations over all runs.
    pub total_activations: u64,
}

/// Runs the sweep and writes its files into `experiment.out`.
pub fn run(experiment: &FormationExperiment) -> anyhow::Result<FormationSweepOutcome> {
    run_shard(experiment, None)
}

/// Runs the cases of `shard` (every case without one) and writes their files, and for a shard
/// `shard.json` ([`crate::sweep::shard`]).
pub fn run_shard(
    experiment: &FormationExperiment,
    shard: Option<&crate::sweep::shard::ShardPlan>,
) -> anyhow::Result<FormationSweepOutcome> {
    std::fs::create_dir_all(&experiment.out).with_context(|| format!("creating {}", experiment.out.display()))?;
    let jobs = jobs_of(experiment);
    let cases = crate::sweep::shard::cases_of(jobs.len(), shard.map(|plan| plan.shard));
    let selected: Vec<Job> = cases.iter().map(|case| jobs[*case]).collect();
    let results = run_parallel(&selected, experiment.jobs, |job| {
        job.resolved(experiment).and_then(|resolved| run_one(experiment, job, &resolved)).map_err(|error| format!("{error:#}"))
    })?;
    if let Some(plan) = shard {
        crate::sweep::shard::write(&experiment.out, plan, "formation", experiment.jobs, jobs.len(), &cases, &results)?;
    }
    finish(experiment, &selected, results)
}

/// Writes the files of a sweep whose shards ran elsewhere, from their results in case order.
pub fn merge(
    experiment: &FormationExperiment,
    results: Vec<Option<Result<FormationMetrics, String>>>,
) -> anyhow::Result<FormationSweepOutcome> {
    std::fs::create_dir_all(&experiment.out).with_context(|| format!("creating {}", experiment.out.display()))?;
    let jobs = jobs_of(experiment);
    if results.len() != jobs.len() {
        bail!("the shards hold {} cases but this sweep has {}", results.len(), jobs.len());
    }
    finish(experiment, &jobs, results)
}

/// The sweep's cases in their fixed order: teams, placements, seeds, variants.
fn jobs_of(experiment: &FormationExperiment) -> Vec<Job> {
    let mut jobs = Vec::with_capacity(experiment.run_count());
    for team in &experiment.teams {
        for placement in &experiment.placements {
            for seed in experiment.seeds.values() {
                for variant in experiment.variants() {
                    jobs.push(Job { team: *team, placement: *placement, seed, variant });
                }
            }
        }
    }
    jobs
}

/// The rows, comparisons and problems of `jobs` and their results, and the sweep's files.
fn finish(
    experiment: &FormationExperiment,
    jobs: &[Job],
    results: Vec<Option<Result<FormationMetrics, String>>>,
) -> anyhow::Result<FormationSweepOutcome> {
    let rows: Vec<FormationRow> = jobs
        .iter()
        .zip(results)
        .map(|(job, result)| match result {
            Some(Ok(metrics)) => job.row(Some(&metrics), None),
            Some(Err(error)) => job.row(None, Some(error)),
            None => job.row(None, Some("never ran".into())),
        })
        .collect();
    let problems: Vec<String> = rows
        .iter()
        .filter(|row| !row.succeeded())
        .map(|row| format!("{}; reproduce: {}", report::describe_problem(row), report::reproduce_command(row, &experiment.settings())))
        .collect();
    let comparisons = report::compare(&rows);
    let total_activations = rows.iter().map(|row| row.total_activations).sum();
    write_outputs(experiment, &rows, &comparisons, &problems)?;
    write_trajectories(experiment)?;
    Ok(FormationSweepOutcome { rows, comparisons, problems, total_activations })
}

/// summary.json: the settings, the per-cell summaries and the comparisons.
#[derive(Serialize)]
struct Summary<'a> {
    experiment: &'a FormationExperiment,
    alpha: f64,
    improvement: &'static str,
    cells: Vec<report::CellSummary>,
    comparisons: &'a [FormationComparison],
}

fn write_outputs(
    experiment: &FormationExperiment,
    rows: &[FormationRow],
    comparisons: &[FormationComparison],
    problems: &[String],
) -> anyhow::Result<()> {
    let out = &experiment.out;
    let write = |name: &str, text: &str| -> anyhow::Result<()> {
        let path = out.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
    };
    write("runs.csv", &runs_csv(rows))?;
    let summary = Summary {
        experiment,
        alpha: report::ALPHA,
        improvement: "100 * (mean_b - mean_a) / mean_b",
        cells: report::cells(rows),
        comparisons,
    };
    write("summary.json", &(serde_json::to_string_pretty(&summary).context("serialising summary.json")? + "\n"))?;
    let mut markdown = report::render_markdown(rows, comparisons, &experiment.title, &experiment.settings());
    let teams: Vec<String> = experiment.teams.iter().map(|t| format!("{} robots on {} m", t.robots, t.diameter_m)).collect();
    markdown.push_str(&format!(
        "\n## Settings\n\n- algorithms: {}\n- DK's P_r: {}\n- teams: {}\n- placements: {}\n- seeds: {}\n- activation cap: {}\n- version: {}\n",
        experiment.algorithms.iter().map(|a| a.name()).collect::<Vec<_>>().join(", "),
        experiment.activation_probabilities.iter().map(|p| p.to_string()).collect::<Vec<_>>().join(", "),
        teams.join(", "),
        experiment.placements.iter().map(|p| p.name()).collect::<Vec<_>>().join(", "),
        experiment.seeds,
        experiment.max_activations.map_or_else(|| "the simulate default (100000)".to_owned(), |cap| cap.to_string()),
        crate::version(),
    ));
    if let Some(realism) = &experiment.camera_realism {
        markdown.push_str(&format!("- localization: camera (simulated overhead camera, realism `{realism}`)\n"));
    }
    if let Some(rule) = experiment.state_rule {
        markdown.push_str(&format!("- STATE rule: `{rule}` (docs/algorithms.md; the default is `corrected`)\n"));
    }
    write("report.md", &markdown)?;
    let plots = out.join("plots");
    std::fs::create_dir_all(&plots).with_context(|| format!("creating {}", plots.display()))?;
    for (name, svg, csv) in bar_charts(rows) {
        let path = plots.join(&name);
        std::fs::write(&path, svg).with_context(|| format!("writing {}", path.display()))?;
        let path = path.with_extension("csv");
        std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;
    }
    let path = out.join("problems.txt");
    if problems.is_empty() {
        // A problems.txt left by an earlier sweep into the same directory would be misread.
        let _ = std::fs::remove_file(&path);
    } else {
        let mut file = std::fs::File::create(&path).context("writing problems.txt")?;
        for problem in problems {
            writeln!(file, "{problem}").context("writing problems.txt")?;
        }
    }
    Ok(())
}

/// runs.csv's columns, in order.
pub const CSV_COLUMNS: [&str; 12] = [
    "algorithm",
    "activation_probability",
    "robots",
    "placement",
    "diameter_m",
    "seed",
    "converged",
    "end_reason",
    "total_activations",
    "max_time_s",
    "max_angle_error_rad",
    "error",
];

/// runs.csv: one row per run; `activation_probability` is empty for the algorithms that do not
/// use it, `max_time_s` for runs that could not run.
fn runs_csv(rows: &[FormationRow]) -> String {
    let optional = |value: Option<f64>| value.filter(|v| v.is_finite()).map_or_else(String::new, |v| v.to_string());
    let mut text = CSV_COLUMNS.join(",") + "\n";
    for row in rows {
        let fields = [
            row.algorithm.clone(),
            optional(row.activation_probability),
            row.robots.to_string(),
            row.placement.clone(),
            row.diameter_m.to_string(),
            row.seed.to_string(),
            row.converged.to_string(),
            row.end_reason.clone(),
            row.total_activations.to_string(),
            optional(Some(row.max_time_s)),
            optional(row.max_angle_error_rad),
            row.error.clone().unwrap_or_default(),
        ];
        let fields: Vec<String> = fields.iter().map(|f| super::run::csv_field(f)).collect();
        text.push_str(&fields.join(","));
        text.push('\n');
    }
    text
}

/// A file-name fragment for a team: `n5-d2m`.
fn team_stem(robots: u16, diameter_m: f64) -> String {
    format!("n{robots}-d{diameter_m}m")
}

/// What a bar chart shows of a cell: `(mean, sd)`, if any run converged.
type CellValue = fn(&report::CellSummary) -> Option<(f64, f64)>;

/// Per team (in order) two bar charts like figures 3.19-3.24: mean Total_activations and mean
/// MAX_TIME per placement (groups) and variant (bars), over the converged runs, ±sd.
fn bar_charts(rows: &[FormationRow]) -> Vec<(String, String, String)> {
    let cells = report::cells(rows);
    let teams = super::report::first_seen(cells.iter().map(|c| (c.robots, c.diameter_m)));
    let placements: Vec<String> =
        super::report::first_seen(cells.iter().map(|c| c.placement.as_str())).into_iter().map(String::from).collect();
    let variants = super::report::first_seen(
        cells.iter().map(|c| report::Variant { algorithm: c.algorithm.clone(), activation_probability: c.activation_probability }),
    );
    let mut plots = Vec::new();
    for (robots, diameter_m) in teams {
        let charts: [(&str, &str, &str, CellValue); 2] = [
            ("activations", "Average of Total_activations", "Total_activations", |c| {
                c.activations_mean.map(|m| (m, c.activations_sd.unwrap_or(0.0)))
            }),
            ("time", "Average of MAX_TIME", "MAX_TIME (world s)", |c| c.time_mean_s.map(|m| (m, c.time_sd_s.unwrap_or(0.0)))),
        ];
        for (stem, caption, y_label, value) in charts {
            let series: Vec<super::plot::BarSeries> = variants
                .iter()
                .map(|variant| {
                    let values = placements
                        .iter()
                        .map(|placement| {
                            cells
                                .iter()
                                .find(|c| {
                                    c.robots == robots
                                        && c.diameter_m == diameter_m
                                        && c.placement == *placement
                                        && c.algorithm == variant.algorithm
                                        && c.activation_probability == variant.activation_probability
                                })
                                .and_then(value)
                        })
                        .collect();
                    (variant.label(), values)
                })
                .collect();
            let title = format!("{caption}, {robots} robots, {diameter_m} m circle");
            let svg = super::plot::bar_chart_svg(&title, "Placement", y_label, &placements, &series);
            let csv = super::plot::bar_chart_csv("placement", &placements, &series);
            plots.push((format!("{stem}-{}.svg", team_stem(robots, diameter_m)), svg, csv));
        }
    }
    plots
}

/// One run of the sweep; with `--pictures` its trajectory is kept and drawn into
/// `pictures/VARIANT-PLACEMENT-TEAM-sSEED/`.
fn run_one(experiment: &FormationExperiment, job: &Job, resolved: &FormationResolved) -> anyhow::Result<FormationMetrics> {
    if !experiment.pictures {
        return crate::formation::simulate(resolved, false).map(|(metrics, _)| metrics);
    }
    let (metrics, run) = crate::formation::simulate(resolved, true)?;
    let name = format!(
        "{}-{}-{}-s{}",
        variant_stem(&job.variant),
        job.placement.name(),
        team_stem(job.team.robots, job.team.diameter_m),
        job.seed
    );
    let dir = experiment.out.join("pictures").join(name);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    crate::artefacts::formation::write(&dir, &resolved.starts(), &crate::formation::trace_of(&run), &metrics)?;
    Ok(metrics)
}

/// A file-name fragment for a variant: `dk-p0.5`, `state`.
fn variant_stem(variant: &RunVariant) -> String {
    match variant.activation_probability {
        Some(p) => format!("{}-p{p}", variant.algorithm.name()),
        None => variant.algorithm.name().to_owned(),
    }
}

/// The example runs drawn as trajectories: seed 1 of every variant, on the first team with a 2 m
/// circle (else the first team), from the worst placement (else the first placement).
fn examples(experiment: &FormationExperiment) -> Vec<Job> {
    let Some(team) = experiment.teams.iter().find(|t| t.diameter_m == 2.0).or(experiment.teams.first()) else { return Vec::new() };
    let Some(placement) = experiment.placements.iter().find(|p| **p == Placement::Worst).or(experiment.placements.first()) else {
        return Vec::new();
    };
    experiment.variants().into_iter().map(|variant| Job { team: *team, placement: *placement, seed: 1, variant }).collect()
}

/// Re-runs the examples with their trajectories recorded (the simulated host is deterministic,
/// so these are the sweep's own runs) and writes `plots/trajectory-*.svg`.
fn write_trajectories(experiment: &FormationExperiment) -> anyhow::Result<()> {
    for job in examples(experiment) {
        let resolved = job.resolved(experiment)?;
        let (metrics, run) = match crate::formation::simulate(&resolved, true) {
            Ok(result) => result,
            // Already a problem row of the sweep; there is nothing to draw.
            Err(error) => {
                tracing::warn!(error = %format!("{error:#}"), "example run failed; no trajectory plot");
                continue;
            }
        };
        // A robot's path: its positions at the CSC's changes, leaving out moves under 1 mm,
        // which keep 100-robot plots small without changing how they look.
        let mut paths: std::collections::BTreeMap<u16, Vec<(f64, f64)>> = std::collections::BTreeMap::new();
        for (_, positions) in &run.trajectory {
            for (id, point) in positions {
                let path = paths.entry(id.0).or_default();
                if path.last().is_none_or(|(x, y)| (x - point.x).hypot(y - point.y) >= 1e-3) {
                    path.push((point.x, point.y));
                }
            }
        }
        for (id, point) in &run.final_positions {
            let path = paths.entry(id.0).or_default();
            if path.last() != Some(&(point.x, point.y)) {
                path.push((point.x, point.y));
            }
        }
        let paths: Vec<Vec<(f64, f64)>> = paths.into_values().collect();
        let circle = run.check.map(|c| (c.sec.center.x, c.sec.center.y, c.sec.radius));
        let variant = report::Variant {
            algorithm: job.variant.algorithm.name().to_owned(),
            activation_probability: job.variant.activation_probability,
        };
        let title = format!(
            "{}, {} placement, {} robots, {} m circle, seed 1",
            variant.label(),
            job.placement.name(),
            job.team.robots,
            job.team.diameter_m
        );
        let subtitle = format!(
            "{}: {} activations, {:.1} world s",
            if metrics.converged { "converged" } else { "did not converge" },
            metrics.total_activations,
            metrics.max_time_s
        );
        let svg = super::plot::trajectory_svg(&title, &subtitle, &paths, circle, BODY_RADIUS_M);
        let variant_stem = variant_stem(&job.variant);
        let name = format!("trajectory-{variant_stem}-{}-{}.svg", job.placement.name(), team_stem(job.team.robots, job.team.diameter_m));
        let path = experiment.out.join("plots").join(name);
        std::fs::write(&path, svg).with_context(|| format!("writing {}", path.display()))?;
        let path = path.with_extension("csv");
        let csv = super::plot::trajectory_csv(&paths, circle);
        std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::sweep::run::TeamFile;

    fn flags() -> SweepFlags {
        SweepFlags { mission: Some("formation".into()), ..SweepFlags::default() }
    }

    #[test]
    fn defaults_are_the_thesis_experiment() {
        let experiment = resolve(None, &flags()).unwrap();
        assert_eq!(experiment.algorithms, vec![FormationAlgorithm::State, FormationAlgorithm::Dk]);
        assert_eq!(experiment.activation_probabilities, vec![0.0, 0.25, 0.5, 1.0]);
        assert_eq!(experiment.placements, vec![Placement::Best, Placement::Random, Placement::Worst]);
        let teams: Vec<(u16, f64)> = experiment.teams.iter().map(|t| (t.robots, t.diameter_m)).collect();
        assert_eq!(teams, vec![(5, 1.0), (5, 2.0), (5, 3.0)]);
        assert_eq!(experiment.seeds, crate::command_line::Seeds::Count(25));
        // STATE once, DK at each of the four P_r: 3 x 3 x 25 x 5.
        assert_eq!(experiment.variants().len(), 5);
        assert_eq!(experiment.variants()[0], RunVariant { algorithm: FormationAlgorithm::State, activation_probability: None });
        assert_eq!(experiment.run_count(), 1125);
    }

    #[test]
    fn a_camera_sweep_runs_every_run_on_the_camera_and_says_so() {
        let camera = resolve(None, &SweepFlags { localization: Some("camera".into()), ..flags() }).unwrap();
        assert_eq!(camera.camera_realism.as_deref(), Some("clean"));
        let job = Job { team: camera.teams[0], placement: camera.placements[0], seed: 1, variant: camera.variants()[0] };
        let resolved = job.resolved(&camera).unwrap();
        assert_eq!(resolved.localization, coord::formation::localization::Localization::Camera);
        assert_eq!(resolved.camera.as_ref().map(|c| c.realism.as_str()), Some("clean"));
        let truth = resolve(None, &flags()).unwrap();
        assert_eq!(truth.camera_realism, None);
        assert_eq!(job.resolved(&truth).unwrap().localization, coord::formation::localization::Localization::Truth);
        // The truth sweep's summary.json is as before: no camera key.
        assert!(!serde_json::to_string(&truth).unwrap().contains("camera"));
        let file = ExperimentFile {
            mission: Some("formation".into()),
            localization: Some("camera".into()),
            camera_realism: Some("all".into()),
            ..ExperimentFile::default()
        };
        let all = resolve(Some((Path::new("e.toml"), file)), &SweepFlags::default()).unwrap();
        assert_eq!(all.camera_realism.as_deref(), Some("all"));
        let bad = |file: ExperimentFile| format!("{:#}", resolve(Some((Path::new("e.toml"), file)), &SweepFlags::default()).unwrap_err());
        let base = ExperimentFile { mission: Some("formation".into()), ..ExperimentFile::default() };
        assert!(bad(ExperimentFile { camera_realism: Some("all".into()), ..base.clone() }).contains("needs localization"));
        assert!(bad(ExperimentFile { localization: Some("sonar".into()), ..base.clone() }).contains("unknown localization"));
        assert!(bad(ExperimentFile { localization: Some("camera".into()), camera_realism: Some("fog".into()), ..base }).contains("fog"));
        let coverage = SweepFlags { localization: Some("camera".into()), ..SweepFlags::default() };
        assert!(crate::sweep::run::resolve(None, &coverage).unwrap_err().to_string().contains("--localization"));
    }

    #[test]
    fn the_other_missions_settings_and_bad_axes_are_refused_by_name() {
        let err = |flags: SweepFlags| format!("{:#}", resolve(None, &flags).unwrap_err());
        assert!(err(SweepFlags { maps: Some(vec!["office".into()]), ..flags() }).contains("--maps is a coverage sweep setting"));
        assert!(err(SweepFlags { failures: Some("none".into()), ..flags() }).contains("--failures"));
        assert!(err(SweepFlags { algorithms: Some(vec!["fast".into()]), ..flags() }).contains("unknown formation algorithm \"fast\""));
        assert!(err(SweepFlags { placements: Some(vec!["sideways".into()]), ..flags() }).contains("unknown placement"));
        assert!(err(SweepFlags { activation_probabilities: Some(vec![1.5]), ..flags() }).contains("[0, 1]"));
        assert!(err(SweepFlags { diameters: Some(vec![0.0]), ..flags() }).contains("positive"));
        assert!(err(SweepFlags { diameters: Some(vec![1.0, 1.0]), ..flags() }).contains("twice"));
        assert!(err(SweepFlags { robots: Some(vec![1]), ..flags() }).contains("at least 2 robots"));
        assert!(err(SweepFlags { robots: Some(vec![40]), diameters: Some(vec![1.0]), ..flags() }).contains("do not fit"));
        let state_only = SweepFlags { algorithms: Some(vec!["state".into()]), activation_probabilities: Some(vec![0.5]), ..flags() };
        assert!(err(state_only).contains("apply only to dk"));
        let file = ExperimentFile { mission: Some("formation".into()), cell_size: Some(2.0), ..ExperimentFile::default() };
        assert!(resolve(Some((Path::new("e.toml"), file)), &SweepFlags::default()).unwrap_err().to_string().contains("cell_size"));
        // And the coverage sweep refuses the formation axes.
        let coverage = SweepFlags { diameters: Some(vec![1.0]), ..SweepFlags::default() };
        assert!(crate::sweep::run::resolve(None, &coverage).unwrap_err().to_string().contains("--diameters is a formation sweep setting"));
        let unknown = SweepFlags { mission: Some("patrol".into()), ..SweepFlags::default() };
        assert!(crate::sweep::run::resolve(None, &unknown).unwrap_err().to_string().contains("\"patrol\""));
    }

    #[test]
    fn teams_replace_the_product_and_exclude_the_robots_and_diameters_axes() {
        let teams = vec![TeamFile { robots: 10, diameters: vec![1.5] }, TeamFile { robots: 25, diameters: vec![3.0, 4.0] }];
        let file = ExperimentFile { mission: Some("formation".into()), teams: Some(teams), ..ExperimentFile::default() };
        let experiment = resolve(Some((Path::new("e.toml"), file.clone())), &SweepFlags::default()).unwrap();
        let got: Vec<(u16, f64)> = experiment.teams.iter().map(|t| (t.robots, t.diameter_m)).collect();
        assert_eq!(got, vec![(10, 1.5), (25, 3.0), (25, 4.0)]);
        let clash = SweepFlags { robots: Some(vec![5]), ..SweepFlags::default() };
        assert!(resolve(Some((Path::new("e.toml"), file)), &clash).unwrap_err().to_string().contains("drop --robots"));
    }

    #[test]
    fn the_shipped_experiments_resolve() {
        let read = |text: &str| -> ExperimentFile { toml::from_str(text).unwrap() };
        let ch3 = read(include_str!("../../../../configs/experiments/thesis-ch3.toml"));
        let ch3 = resolve(Some((Path::new("thesis-ch3.toml"), ch3)), &SweepFlags::default()).unwrap();
        assert_eq!(ch3.run_count(), 1125);
        let scale = read(include_str!("../../../../configs/experiments/formation-scale.toml"));
        let scale = resolve(Some((Path::new("formation-scale.toml"), scale)), &SweepFlags::default()).unwrap();
        let teams: Vec<(u16, f64)> = scale.teams.iter().map(|t| (t.robots, t.diameter_m)).collect();
        assert_eq!(teams, vec![(10, 1.5), (25, 3.0), (100, 9.0)]);
        // Three body widths between uniform neighbours: the arc 2πr/N is at least 4 x 0.07 m.
        for team in &scale.teams {
            assert!(std::f64::consts::PI * team.diameter_m / f64::from(team.robots) >= 4.0 * 0.07, "{team:?}");
        }
        assert_eq!(scale.run_count(), 3 * 3 * 5 * 3);
        let camera = read(include_str!("../../../../configs/experiments/formation-camera.toml"));
        let camera = resolve(Some((Path::new("formation-camera.toml"), camera)), &SweepFlags::default()).unwrap();
        assert_eq!((camera.camera_realism.as_deref(), camera.run_count()), (Some("clean"), 60));
        let all = read(include_str!("../../../../configs/experiments/formation-camera-all.toml"));
        let all = resolve(Some((Path::new("formation-camera-all.toml"), all)), &SweepFlags::default()).unwrap();
        assert_eq!((all.camera_realism.as_deref(), all.run_count()), (Some("all"), 60));
        let truth = SweepFlags { localization: Some("truth".into()), ..SweepFlags::default() };
        let camera = read(include_str!("../../../../configs/experiments/formation-camera.toml"));
        assert_eq!(resolve(Some((Path::new("formation-camera.toml"), camera)), &truth).unwrap().camera_realism, None);
    }

    #[test]
    fn csv_has_the_documented_columns_and_blank_p_for_state() {
        let row = FormationRow {
            algorithm: "state".into(),
            activation_probability: None,
            robots: 5,
            placement: "best".into(),
            diameter_m: 1.0,
            seed: 3,
            converged: true,
            end_reason: "converged".into(),
            total_activations: 7,
            max_time_s: 8.25,
            max_angle_error_rad: Some(0.001),
            error: None,
        };
        let text = runs_csv(&[row]);
        let mut lines = text.lines();
        assert_eq!(lines.next().unwrap(), CSV_COLUMNS.join(","));
        assert_eq!(lines.next().unwrap(), "state,,5,best,1,3,true,converged,7,8.25,0.001,");
    }
}
