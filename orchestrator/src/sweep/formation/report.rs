//! The tables of a formation sweep (thesis 3.7): per configuration the mean ± sd of
//! Total_activations and MAX_TIME, STATE's percentage improvement over DK at each P_r (Tables
//! 3.1-3.3), the one-tailed Wilcoxon signed-rank p-values (Tables 3.4-3.5), and report.md.
//!
//! The thesis compares STATE with DK, from 25 runs per circle size, placement and P_r, as
//! `improvement = 100 (mean_DK − mean_STATE) / mean_DK` and as a one-tailed Wilcoxon test at α =
//! 0.05. [`compare`] computes both over runs paired by seed (the same start positions and robot
//! frames for STATE and DK), from the runs in which both converged: a run that did not converge
//! has no MAX_TIME, only the time it was stopped at. The reference is always `state`; every other
//! variant on the axes (DK at each P_r, and any algorithm without DK's clock) is compared with it.
//!
//! Pure functions of the rows; the caller writes the files. Orderings are the rows' first-seen
//! orders, which the runner makes the experiment's.

use std::fmt::Write as _;

use coord::formation::node::FormationAlgorithm;
use coord::formation::state::StateRule;
use serde::{Deserialize, Serialize};

use crate::sweep::report::{cell, first_seen, improvement_pct, mean_sd, p_text, single_line};
use crate::sweep::stats::{mean, sample_sd, wilcoxon_less};

/// The significance level of the thesis's Wilcoxon tests (3.7).
pub const ALPHA: f64 = 0.05;

/// The algorithm every other variant is compared with.
pub const REFERENCE: &str = "state";

/// One run of a formation sweep: a row of runs.csv.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FormationRow {
    /// The algorithm's name.
    pub algorithm: String,
    /// DK's P_r; `None` for an algorithm without DK's clock, which does not use it.
    pub activation_probability: Option<f64>,
    /// Team size.
    pub robots: u16,
    /// The start placement.
    pub placement: String,
    /// The placement circle's diameter.
    pub diameter_m: f64,
    /// The seed: the same seed gives every variant the same starts and robot frames.
    pub seed: u64,
    /// Whether the true poses ended uniform.
    pub converged: bool,
    /// metrics.json's `end_reason` (`failed` when the run could not run).
    pub end_reason: String,
    /// Activation cycles of all robots, silent ones included.
    pub total_activations: u64,
    /// World seconds to convergence (or to the end, when it did not converge).
    pub max_time_s: f64,
    /// The largest gap error on the final poses.
    pub max_angle_error_rad: Option<f64>,
    /// Why the run failed, if it could not run.
    pub error: Option<String>,
}

impl FormationRow {
    /// Converged without an error: only such runs enter means, plots and pairs.
    pub fn succeeded(&self) -> bool {
        self.converged && self.error.is_none()
    }

    /// The variant this run belongs to.
    pub fn variant(&self) -> Variant {
        Variant { algorithm: self.algorithm.clone(), activation_probability: self.activation_probability }
    }

    fn setting(&self) -> Setting {
        Setting { robots: self.robots, diameter_m: self.diameter_m }
    }

    fn metric(&self, metric: Metric) -> f64 {
        match metric {
            Metric::TotalActivations => self.total_activations as f64,
            Metric::MaxTime => self.max_time_s,
        }
    }
}

/// An algorithm with its P_r, if it uses one: a bar of figures 3.19-3.24.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    /// The algorithm's name.
    pub algorithm: String,
    /// DK's P_r.
    pub activation_probability: Option<f64>,
}

impl Variant {
    /// `state`, `dk P_r=0.25`.
    pub fn label(&self) -> String {
        match self.activation_probability {
            Some(p) => format!("{} P_r={p}", self.algorithm),
            None => self.algorithm.clone(),
        }
    }

    fn is_reference(&self) -> bool {
        self.algorithm == REFERENCE && self.activation_probability.is_none()
    }
}

/// A team size on a circle size: one table of the thesis (it has only five robots).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Setting {
    robots: u16,
    diameter_m: f64,
}

impl Setting {
    fn heading(self) -> String {
        format!("{} robots, diameter {} m", self.robots, self.diameter_m)
    }
}

/// A compared metric; lower is better for both.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// Total_activations.
    TotalActivations,
    /// MAX_TIME.
    MaxTime,
}

impl Metric {
    /// Both, in the thesis's order.
    pub const ALL: [Metric; 2] = [Metric::TotalActivations, Metric::MaxTime];

    /// The name in summary.json and runs.csv.
    pub fn name(self) -> &'static str {
        match self {
            Metric::TotalActivations => "total_activations",
            Metric::MaxTime => "max_time_s",
        }
    }

    fn short(self) -> &'static str {
        match self {
            Metric::TotalActivations => "activations",
            Metric::MaxTime => "time",
        }
    }
}

/// The runs of one variant in one configuration: an element of summary.json's `cells`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellSummary {
    /// Team size.
    pub robots: u16,
    /// Circle diameter.
    pub diameter_m: f64,
    /// Placement.
    pub placement: String,
    /// Algorithm.
    pub algorithm: String,
    /// DK's P_r, if the algorithm uses it.
    pub activation_probability: Option<f64>,
    /// Runs in the cell.
    pub runs: usize,
    /// Of which converged.
    pub converged: usize,
    /// Mean Total_activations over the converged runs.
    pub activations_mean: Option<f64>,
    /// Its sample standard deviation.
    pub activations_sd: Option<f64>,
    /// Mean MAX_TIME (world seconds) over the converged runs.
    pub time_mean_s: Option<f64>,
    /// Its sample standard deviation.
    pub time_sd_s: Option<f64>,
}

/// STATE against one other variant in one configuration, for one metric: an element of
/// summary.json's `comparisons`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FormationComparison {
    /// Team size.
    pub robots: u16,
    /// Circle diameter.
    pub diameter_m: f64,
    /// Placement.
    pub placement: String,
    /// `total_activations` or `max_time_s`.
    pub metric: String,
    /// Always `state`.
    pub a: String,
    /// The other algorithm.
    pub b: String,
    /// Its P_r, if it uses one.
    pub b_activation_probability: Option<f64>,
    /// Mean of `a` over the pairs.
    pub mean_a: f64,
    /// Mean of `b` over the pairs.
    pub mean_b: f64,
    /// `100 * (mean_b - mean_a) / mean_b`: positive when STATE is better (NaN, written `null`,
    /// when only `mean_b` is 0).
    pub improvement_pct: f64,
    /// One-tailed Wilcoxon signed-rank p-value for "a lower than b"; `None` when every pair ties.
    pub p_value: Option<f64>,
    /// `p_value < ALPHA`.
    pub significant: bool,
    /// Pairs: seeds for which both converged.
    pub n: usize,
}

/// Per configuration (setting, placement) and variant, in first-seen order, the summary of its runs.
pub fn cells(rows: &[FormationRow]) -> Vec<CellSummary> {
    let mut cells = Vec::new();
    for setting in first_seen(rows.iter().map(FormationRow::setting)) {
        for placement in first_seen(rows.iter().map(|row| row.placement.as_str())) {
            for variant in first_seen(rows.iter().map(FormationRow::variant)) {
                let runs: Vec<&FormationRow> =
                    rows.iter().filter(|row| row.setting() == setting && row.placement == placement && row.variant() == variant).collect();
                if runs.is_empty() {
                    continue;
                }
                let done: Vec<&FormationRow> = runs.iter().copied().filter(|row| row.succeeded()).collect();
                let activations: Vec<f64> = done.iter().map(|row| row.metric(Metric::TotalActivations)).collect();
                let time: Vec<f64> = done.iter().map(|row| row.metric(Metric::MaxTime)).collect();
                cells.push(CellSummary {
                    robots: setting.robots,
                    diameter_m: setting.diameter_m,
                    placement: placement.to_owned(),
                    algorithm: variant.algorithm.clone(),
                    activation_probability: variant.activation_probability,
                    runs: runs.len(),
                    converged: done.len(),
                    activations_mean: mean(&activations),
                    activations_sd: sample_sd(&activations),
                    time_mean_s: mean(&time),
                    time_sd_s: sample_sd(&time),
                });
            }
        }
    }
    cells
}

/// The pairs (reference run, other run) of one configuration, by seed ascending: seeds for which
/// both converged, the first run of each seed.
pub fn pair_by_seed<'a>(
    rows: &'a [FormationRow],
    robots: u16,
    diameter_m: f64,
    placement: &str,
    a: &Variant,
    b: &Variant,
) -> Vec<(&'a FormationRow, &'a FormationRow)> {
    let of = |variant: &Variant| {
        let mut by_seed: std::collections::BTreeMap<u64, &'a FormationRow> = std::collections::BTreeMap::new();
        for row in rows.iter().filter(|row| {
            row.robots == robots
                && row.diameter_m == diameter_m
                && row.placement == placement
                && row.variant() == *variant
                && row.succeeded()
        }) {
            by_seed.entry(row.seed).or_insert(row);
        }
        by_seed
    };
    let (runs_a, runs_b) = (of(a), of(b));
    runs_a.iter().filter_map(|(seed, run_a)| runs_b.get(seed).map(|run_b| (*run_a, *run_b))).collect()
}

/// STATE against every other variant, per setting, placement and metric; configurations without
/// a pair (or without STATE) get no comparison.
pub fn compare(rows: &[FormationRow]) -> Vec<FormationComparison> {
    let variants = first_seen(rows.iter().map(FormationRow::variant));
    let Some(reference) = variants.iter().find(|v| v.is_reference()) else { return Vec::new() };
    let mut comparisons = Vec::new();
    for setting in first_seen(rows.iter().map(FormationRow::setting)) {
        for placement in first_seen(rows.iter().map(|row| row.placement.as_str())) {
            for other in variants.iter().filter(|v| !v.is_reference()) {
                let paired = pair_by_seed(rows, setting.robots, setting.diameter_m, placement, reference, other);
                if paired.is_empty() {
                    continue;
                }
                for metric in Metric::ALL {
                    let values: Vec<(f64, f64)> = paired.iter().map(|(a, b)| (a.metric(metric), b.metric(metric))).collect();
                    let side_a: Vec<f64> = values.iter().map(|(a, _)| *a).collect();
                    let side_b: Vec<f64> = values.iter().map(|(_, b)| *b).collect();
                    // `paired` is non-empty, so both means exist; the fallback is never taken.
                    let (mean_a, mean_b) = (mean(&side_a).unwrap_or(f64::NAN), mean(&side_b).unwrap_or(f64::NAN));
                    let p_value = wilcoxon_less(&values).p_value;
                    comparisons.push(FormationComparison {
                        robots: setting.robots,
                        diameter_m: setting.diameter_m,
                        placement: placement.to_owned(),
                        metric: metric.name().to_owned(),
                        a: reference.algorithm.clone(),
                        b: other.algorithm.clone(),
                        b_activation_probability: other.activation_probability,
                        mean_a,
                        mean_b,
                        improvement_pct: improvement_pct(mean_a, mean_b),
                        p_value,
                        significant: p_value.is_some_and(|p| p < ALPHA),
                        n: values.len(),
                    });
                }
            }
        }
    }
    comparisons
}

/// The sweep-wide settings a run's reproduce command must repeat.
#[derive(Debug, Clone, Copy, Default)]
pub struct SweepSettings<'a> {
    /// The activation cap (`None`: `simulate`'s default).
    pub max_activations: Option<u64>,
    /// A camera sweep's realism preset.
    pub camera_realism: Option<&'a str>,
    /// STATE's rule, if not the default.
    pub state_rule: Option<StateRule>,
}

/// The command that reproduces one run by itself.
///
/// A camera sweep's runs add `--localization camera`; a realism other than `clean` is a
/// `[formation] camera_realism` key, which no flag sets, so the command says to add it. A
/// STATE run of a sweep with another rule adds `--state-rule`.
pub fn reproduce_command(row: &FormationRow, settings: &SweepSettings<'_>) -> String {
    let SweepSettings { max_activations, camera_realism, state_rule } = *settings;
    let flags = crate::config::Overrides {
        mission: Some("formation".into()),
        algorithm: Some(row.algorithm.clone()),
        activation_probability: row.activation_probability,
        robots: Some(row.robots),
        placement: Some(row.placement.clone()),
        diameter: Some(row.diameter_m),
        seed: Some(row.seed),
        max_activations,
        localization: camera_realism.map(|_| "camera".to_owned()),
        state_rule: state_rule.filter(|_| row.algorithm == FormationAlgorithm::State.name()).map(|rule| rule.to_string()),
        out: Some("runs/reproduce".into()),
        json: true,
        ..crate::config::Overrides::default()
    };
    let mut command = crate::sweep::reproduce::command(None, &flags);
    if let Some(realism) = camera_realism.filter(|r| *r != "clean") {
        let _ = write!(command, " (with camera_realism = \"{realism}\" under [formation] in a config file)");
    }
    command
}

/// One line on a run that went wrong, without the command.
pub fn describe_problem(row: &FormationRow) -> String {
    let what = format!(
        "{}, {} robots, {} placement, {} m, seed {}",
        row.variant().label(),
        row.robots,
        single_line(&row.placement),
        row.diameter_m,
        row.seed
    );
    match &row.error {
        Some(error) => format!("{what}: failed: {}", single_line(error)),
        None => format!(
            "{what}: did not converge ({} after {} activations, {:.1} world s, largest gap error {})",
            row.end_reason,
            row.total_activations,
            row.max_time_s,
            row.max_angle_error_rad.map_or_else(|| "n/a".to_owned(), |e| format!("{e:.4} rad"))
        ),
    }
}

/// report.md: (a) means ± sd per configuration and variant; (b) the improvement tables in the
/// form of Tables 3.1-3.3; (c) the p-value tables in the form of Tables 3.4-3.5; (d) the runs that
/// went wrong, each with the command that reproduces it.
pub fn render_markdown(rows: &[FormationRow], comparisons: &[FormationComparison], title: &str, settings: &SweepSettings<'_>) -> String {
    let mut out = String::new();
    let converged = rows.iter().filter(|row| row.succeeded()).count();
    let failed = rows.iter().filter(|row| row.error.is_some()).count();
    // `write!` into a String cannot fail; its Result is discarded throughout.
    let _ = writeln!(out, "# {}\n", single_line(title));
    let _ = writeln!(
        out,
        "{} runs: {converged} converged, {failed} failed, {} did not converge.\n",
        rows.len(),
        rows.len() - converged - failed
    );
    let _ = writeln!(
        out,
        "Definitions (docs/interface.md): an activation is one Look-Compute-Move cycle of one robot, a silent one \
         (the robot stays) included; Total_activations sums them over the team. MAX_TIME is the simulated world time, \
         in seconds, at which the true poses were first uniform (e-puck bodies, 0.13 m/s wheels). DK's P_r = 0 is run \
         as one uniformly chosen robot per clock tick (P_r = 0 taken literally activates nobody). Means and sds are \
         over converged runs only.\n"
    );
    render_cells(&mut out, rows);
    render_improvements(&mut out, rows, comparisons);
    render_p_values(&mut out, rows, comparisons);
    render_problems(&mut out, rows, settings);
    out
}

fn render_cells(out: &mut String, rows: &[FormationRow]) {
    let _ = writeln!(out, "## (a) Total_activations and MAX_TIME per configuration\n");
    let _ = writeln!(out, "Mean ± sample standard deviation over the converged runs (figures 3.19-3.24 plot the means).\n");
    let cells = cells(rows);
    for setting in first_seen(rows.iter().map(FormationRow::setting)) {
        let _ = writeln!(out, "### {}\n", setting.heading());
        let _ = writeln!(out, "| Placement | Algorithm | Converged | Total_activations | MAX_TIME (s) |");
        let _ = writeln!(out, "|---|---|---:|---:|---:|");
        for summary in cells.iter().filter(|c| c.robots == setting.robots && c.diameter_m == setting.diameter_m) {
            let runs: Vec<&FormationRow> = rows
                .iter()
                .filter(|row| {
                    row.setting() == setting
                        && row.placement == summary.placement
                        && row.algorithm == summary.algorithm
                        && row.activation_probability == summary.activation_probability
                        && row.succeeded()
                })
                .collect();
            let activations: Vec<f64> = runs.iter().map(|row| row.metric(Metric::TotalActivations)).collect();
            let time: Vec<f64> = runs.iter().map(|row| row.metric(Metric::MaxTime)).collect();
            let variant = Variant { algorithm: summary.algorithm.clone(), activation_probability: summary.activation_probability };
            let _ = writeln!(
                out,
                "| {} | {} | {}/{} | {} | {} |",
                cell(&summary.placement),
                cell(&variant.label()),
                summary.converged,
                summary.runs,
                mean_sd(&activations, 1),
                mean_sd(&time, 2)
            );
        }
        out.push('\n');
    }
}

fn others(rows: &[FormationRow]) -> Vec<Variant> {
    first_seen(rows.iter().map(FormationRow::variant)).into_iter().filter(|v| !v.is_reference()).collect()
}

fn find<'a>(
    comparisons: &'a [FormationComparison],
    setting: Setting,
    placement: &str,
    other: &Variant,
    metric: Metric,
) -> Option<&'a FormationComparison> {
    comparisons.iter().find(|c| {
        c.robots == setting.robots
            && c.diameter_m == setting.diameter_m
            && c.placement == placement
            && c.b == other.algorithm
            && c.b_activation_probability == other.activation_probability
            && c.metric == metric.name()
    })
}

fn render_improvements(out: &mut String, rows: &[FormationRow], comparisons: &[FormationComparison]) {
    let _ = writeln!(out, "## (b) Percentage improvement of STATE over DK (the form of Tables 3.1-3.3)\n");
    if comparisons.is_empty() {
        let _ = writeln!(out, "No comparison: STATE and another variant never both converged on one seed (or STATE is not on the axes).\n");
        return;
    }
    let _ = writeln!(
        out,
        "improvement = 100 · (mean_DK − mean_STATE) / mean_DK, the means taken over the runs paired by seed (same start \
         positions) in which both converged; positive means STATE needs fewer activations (less time). One table per \
         circle size, rows = placement, two columns (activations, time) per P_r of DK.\n"
    );
    let others = others(rows);
    let placements = first_seen(rows.iter().map(|row| row.placement.as_str()));
    for setting in first_seen(rows.iter().map(FormationRow::setting)) {
        let _ = writeln!(out, "### {}\n", setting.heading());
        let header: Vec<String> = others.iter().flat_map(|v| Metric::ALL.map(|m| format!("{} {}", cell(&v.label()), m.short()))).collect();
        let _ = writeln!(out, "| Placement | {} |", header.join(" | "));
        let _ = writeln!(out, "|---|{}", "---:|".repeat(header.len()));
        for placement in &placements {
            let cells: Vec<String> = others
                .iter()
                .flat_map(|other| {
                    Metric::ALL.map(|metric| {
                        find(comparisons, setting, placement, other, metric).map_or_else(
                            || "—".to_owned(),
                            |c| if c.improvement_pct.is_finite() { format!("{:.2}%", c.improvement_pct) } else { "n/a".to_owned() },
                        )
                    })
                })
                .collect();
            let _ = writeln!(out, "| {} | {} |", cell(placement), cells.join(" | "));
        }
        out.push('\n');
    }
}

fn render_p_values(out: &mut String, rows: &[FormationRow], comparisons: &[FormationComparison]) {
    let _ = writeln!(out, "## (c) Wilcoxon signed-rank p-values (the form of Tables 3.4-3.5)\n");
    if comparisons.is_empty() {
        let _ = writeln!(out, "No comparison.\n");
        return;
    }
    let _ = writeln!(
        out,
        "One-tailed Wilcoxon signed-rank test on the runs paired by seed, alternative \"STATE lower than DK\" (scipy's \
         `wilcoxon(state, dk, alternative=\"less\")`), α = {ALPHA}. **Bold** with * marks p < α: STATE significantly \
         lower. n, the number of pairs, is shown where it is less than the configuration's number of seeds (a run did \
         not converge).\n"
    );
    let others = others(rows);
    let placements = first_seen(rows.iter().map(|row| row.placement.as_str()));
    for (metric, heading) in [(Metric::TotalActivations, "Activations (Table 3.4 form)"), (Metric::MaxTime, "Time (Table 3.5 form)")] {
        let _ = writeln!(out, "### {heading}\n");
        let header: Vec<String> =
            others.iter().flat_map(|v| placements.iter().map(move |p| format!("{} {}", cell(&v.label()), cell(p)))).collect();
        let _ = writeln!(out, "| Robots | Diameter (m) | {} |", header.join(" | "));
        let _ = writeln!(out, "|---:|---:|{}", "---:|".repeat(header.len()));
        for setting in first_seen(rows.iter().map(FormationRow::setting)) {
            let cells: Vec<String> = others
                .iter()
                .flat_map(|other| {
                    placements.iter().map(move |placement| {
                        let seeds =
                            first_seen(rows.iter().filter(|r| r.setting() == setting && r.placement == *placement).map(|r| r.seed)).len();
                        find(comparisons, setting, placement, other, metric).map_or_else(|| "—".to_owned(), |c| p_cell(c, seeds))
                    })
                })
                .collect();
            let _ = writeln!(out, "| {} | {} | {} |", setting.robots, setting.diameter_m, cells.join(" | "));
        }
        out.push('\n');
    }
}

fn p_cell(comparison: &FormationComparison, seeds: usize) -> String {
    let p = p_text(comparison.p_value);
    let p = if comparison.significant { format!("**{p}** *") } else { p };
    if comparison.n < seeds {
        format!("{p} (n={})", comparison.n)
    } else {
        p
    }
}

fn render_problems(out: &mut String, rows: &[FormationRow], settings: &SweepSettings<'_>) {
    let _ = writeln!(out, "## (d) Failed or unconverged runs\n");
    let problems: Vec<&FormationRow> = rows.iter().filter(|row| !row.succeeded()).collect();
    if problems.is_empty() {
        let _ = writeln!(out, "None.");
        return;
    }
    for row in problems {
        let _ = writeln!(out, "- {}; reproduce: `{}`", describe_problem(row), reproduce_command(row, settings));
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn row(algorithm: &str, p: Option<f64>, placement: &str, diameter_m: f64, seed: u64, activations: u64, time: f64) -> FormationRow {
        FormationRow {
            algorithm: algorithm.to_owned(),
            activation_probability: p,
            robots: 5,
            placement: placement.to_owned(),
            diameter_m,
            seed,
            converged: true,
            end_reason: "converged".to_owned(),
            total_activations: activations,
            max_time_s: time,
            max_angle_error_rad: Some(0.001),
            error: None,
        }
    }

    fn comparison<'a>(comparisons: &'a [FormationComparison], placement: &str, p: Option<f64>, metric: Metric) -> &'a FormationComparison {
        comparisons.iter().find(|c| c.placement == placement && c.b_activation_probability == p && c.metric == metric.name()).unwrap()
    }

    #[test]
    fn improvement_is_the_thesis_formula_over_dk() {
        let rows = vec![
            row("state", None, "worst", 1.0, 1, 10, 20.0),
            row("state", None, "worst", 1.0, 2, 14, 30.0),
            row("dk", Some(0.5), "worst", 1.0, 1, 20, 40.0),
            row("dk", Some(0.5), "worst", 1.0, 2, 20, 40.0),
        ];
        let comparisons = compare(&rows);
        assert_eq!(comparisons.len(), 2);
        let activations = comparison(&comparisons, "worst", Some(0.5), Metric::TotalActivations);
        // (20 - 12) / 20 = 40%: the thesis's 100 (mean_DK - mean_STATE) / mean_DK.
        assert_eq!((activations.mean_a, activations.mean_b, activations.n), (12.0, 20.0, 2));
        assert!((activations.improvement_pct - 40.0).abs() < 1e-12);
        assert_eq!((activations.a.as_str(), activations.b.as_str()), ("state", "dk"));
        let time = comparison(&comparisons, "worst", Some(0.5), Metric::MaxTime);
        assert!((time.improvement_pct - 100.0 * (40.0 - 25.0) / 40.0).abs() < 1e-12);
        // Two pairs, both STATE lower: the exact one-tailed p is 1/4, not below α.
        assert_eq!(time.p_value, Some(0.25));
        assert!(!time.significant);
    }

    #[test]
    fn a_worse_state_gives_a_negative_improvement_and_a_large_p() {
        let rows = vec![row("state", None, "best", 2.0, 1, 30, 9.0), row("dk", Some(1.0), "best", 2.0, 1, 20, 6.0)];
        let comparisons = compare(&rows);
        let activations = comparison(&comparisons, "best", Some(1.0), Metric::TotalActivations);
        assert!((activations.improvement_pct - -50.0).abs() < 1e-12);
        assert_eq!(activations.p_value, Some(1.0));
    }

    #[test]
    fn pairs_are_by_seed_and_need_both_runs_converged() {
        let mut unconverged = row("dk", Some(0.0), "random", 3.0, 2, 100_000, 900.0);
        unconverged.converged = false;
        unconverged.end_reason = "max_activations".to_owned();
        let mut failed = row("state", None, "random", 3.0, 3, 0, 0.0);
        failed.converged = false;
        failed.error = Some("invalid start positions".to_owned());
        let rows = vec![
            row("state", None, "random", 3.0, 1, 10, 10.0),
            row("state", None, "random", 3.0, 2, 11, 11.0),
            failed,
            row("state", None, "random", 3.0, 4, 12, 12.0),
            row("dk", Some(0.0), "random", 3.0, 1, 30, 30.0),
            unconverged,
            row("dk", Some(0.0), "random", 3.0, 3, 31, 31.0),
            row("dk", Some(0.0), "random", 3.0, 4, 32, 32.0),
            row("dk", Some(0.0), "random", 3.0, 5, 1, 1.0),     // no STATE run with seed 5
            row("dk", Some(0.0), "random", 3.0, 1, 999, 999.0), // a repeated seed: the first counts
            row("dk", Some(0.0), "random", 2.0, 4, 1, 1.0),     // another circle
            row("dk", Some(0.25), "random", 3.0, 4, 1, 1.0),    // another P_r
        ];
        let state = Variant { algorithm: "state".into(), activation_probability: None };
        let dk = Variant { algorithm: "dk".into(), activation_probability: Some(0.0) };
        let pairs = pair_by_seed(&rows, 5, 3.0, "random", &state, &dk);
        let seeds: Vec<(u64, u64, u64)> = pairs.iter().map(|(a, b)| (a.seed, a.total_activations, b.total_activations)).collect();
        assert_eq!(seeds, vec![(1, 10, 30), (4, 12, 32)]);
        let comparisons = compare(&rows);
        let activations = comparison(&comparisons, "random", Some(0.0), Metric::TotalActivations);
        assert_eq!((activations.n, activations.mean_a, activations.mean_b), (2, 11.0, 31.0));
    }

    #[test]
    fn cells_count_runs_and_average_only_converged_ones() {
        let mut unconverged = row("dk", Some(0.5), "best", 1.0, 3, 100_000, 900.0);
        unconverged.converged = false;
        let rows = vec![
            row("dk", Some(0.5), "best", 1.0, 1, 20, 2.0),
            row("dk", Some(0.5), "best", 1.0, 2, 30, 4.0),
            unconverged,
            row("state", None, "best", 1.0, 1, 7, 1.0),
        ];
        let cells = cells(&rows);
        assert_eq!(cells.len(), 2);
        let dk = &cells[0];
        assert_eq!(
            (dk.algorithm.as_str(), dk.runs, dk.converged, dk.activations_mean, dk.time_mean_s),
            ("dk", 3, 2, Some(25.0), Some(3.0))
        );
        assert!((dk.activations_sd.unwrap() - 50f64.sqrt()).abs() < 1e-12);
        assert_eq!((cells[1].runs, cells[1].activations_sd), (1, None));
    }

    #[test]
    fn markdown_has_the_four_parts_in_the_thesis_layout() {
        let mut rows = Vec::new();
        for seed in 1..=6 {
            for placement in ["best", "worst"] {
                rows.push(row("state", None, placement, 1.0, seed, 5 + seed, 8.0 + seed as f64));
                for p in [0.0, 1.0] {
                    rows.push(row("dk", Some(p), placement, 1.0, seed, 40 + seed, 30.0 + 2.0 * seed as f64));
                }
            }
        }
        let mut stuck = row("dk", Some(1.0), "worst", 2.0, 7, 100_000, 185.7);
        stuck.converged = false;
        stuck.end_reason = "max_activations".to_owned();
        stuck.max_angle_error_rad = Some(0.0219);
        rows.push(stuck);
        let comparisons = compare(&rows);
        let report = render_markdown(
            &rows,
            &comparisons,
            "Chapter 3",
            &SweepSettings { max_activations: Some(200_000), ..SweepSettings::default() },
        );
        assert!(report.starts_with("# Chapter 3\n\n37 runs: 36 converged, 0 failed, 1 did not converge."), "{report}");
        assert!(report.contains("| best | state | 6/6 | 8.5 ± 1.9 | 11.50 ± 1.87 |"), "{report}");
        assert!(report.contains("| Placement | dk P_r=0 activations | dk P_r=0 time | dk P_r=1 activations | dk P_r=1 time |"), "{report}");
        // 100 (43.5 - 8.5) / 43.5 = 80.46%; time 100 (37 - 11.5) / 37 = 68.92%.
        assert!(report.contains("| best | 80.46% | 68.92% | 80.46% | 68.92% |"), "{report}");
        assert!(report.contains("100 · (mean_DK − mean_STATE) / mean_DK"), "{report}");
        // Six pairs all lower: exact p = 1/64 = 0.0156, significant.
        assert!(report.contains("| Robots | Diameter (m) | dk P_r=0 best | dk P_r=0 worst | dk P_r=1 best | dk P_r=1 worst |"), "{report}");
        assert!(report.contains("| 5 | 1 | **0.016** * | **0.016** * | **0.016** * | **0.016** * |"), "{report}");
        // The 2 m circle has no STATE run, hence dashes.
        assert!(report.contains("| 5 | 2 | — | — | — | — |"), "{report}");
        assert!(report.contains("### Time (Table 3.5 form)"), "{report}");
        assert!(report.contains(
            "- dk P_r=1, 5 robots, worst placement, 2 m, seed 7: did not converge (max_activations after 100000 activations, 185.7 world s, \
             largest gap error 0.0219 rad); reproduce: `orchestrator simulate --mission formation --algorithm dk --activation-probability 1 \
             --robots 5 --placement worst --diameter 2 --seed 7 --max-activations 200000 --out runs/reproduce --json`"
        ), "{report}");
    }

    #[test]
    fn without_state_there_are_no_tables_and_problems_say_none() {
        let rows = vec![row("dk", Some(0.5), "best", 1.0, 1, 20, 2.0)];
        assert!(compare(&rows).is_empty());
        let report = render_markdown(&rows, &[], "t", &SweepSettings::default());
        assert!(report.contains("No comparison"), "{report}");
        assert!(report.ends_with("## (d) Failed or unconverged runs\n\nNone.\n"), "{report}");
    }

    #[test]
    fn a_camera_run_reproduces_on_the_camera() {
        let row = row("dk", Some(0.5), "best", 2.0, 4, 9, 1.0);
        let camera = |realism| SweepSettings { camera_realism: Some(realism), ..SweepSettings::default() };
        let clean = reproduce_command(&row, &camera("clean"));
        assert!(clean.ends_with("--seed 4 --localization camera --out runs/reproduce --json"), "{clean}");
        let all = reproduce_command(&row, &camera("all"));
        assert!(all.contains("--localization camera") && all.contains("camera_realism = \"all\""), "{all}");
    }

    #[test]
    fn state_reproduces_without_a_probability() {
        let command = reproduce_command(&row("state", None, "random", 1.5, 3, 1, 1.0), &SweepSettings::default());
        assert_eq!(command, "orchestrator simulate --mission formation --algorithm state --robots 5 --placement random --diameter 1.5 --seed 3 --out runs/reproduce --json");
    }

    #[test]
    fn a_state_rule_sweep_reproduces_its_state_runs_with_the_rule() {
        let printed = SweepSettings { state_rule: Some(StateRule::Printed), ..SweepSettings::default() };
        let state = reproduce_command(&row("state", None, "worst", 1.0, 2, 1, 1.0), &printed);
        assert!(state.ends_with("--seed 2 --state-rule printed --out runs/reproduce --json"), "{state}");
        // DK runs of the same sweep have no rule to repeat.
        let dk = reproduce_command(&row("dk", Some(0.5), "worst", 1.0, 2, 1, 1.0), &printed);
        assert!(!dk.contains("--state-rule"), "{dk}");
    }
}
