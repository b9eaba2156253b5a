//! The comparisons and the markdown report of `orchestrator sweep`.
//!
//! A sweep runs every algorithm on every map, team size and seed; this module turns the finished
//! runs ([`RunRow`]) into the thesis's tables. The thesis's Tables 4.1-4.3 (section 4.9.2, CAC
//! against Burgard, Puig and Yamauchi) and Tables 5.1-5.3 (section 5.9.1, FAST against CAC,
//! BSA-CM and BSA-CMI) give, per map and team size, the percentage improvement of one algorithm
//! over another in completion time and in redundant coverage, from means over 25 runs with random
//! starts. [`compare`] computes the same improvements, but over runs paired by seed, so that both
//! algorithms start from the same positions, and adds a one-tailed Wilcoxon signed-rank p-value
//! (see [`super::stats`]). [`render_markdown`] lays out the per-configuration summaries, the
//! improvement tables and the runs that went wrong.
//!
//! Everything here is a pure function of its arguments; writing `summary.json` and the report to
//! disk is the caller's business. Ordering is deterministic: maps and algorithms in the order they
//! first appear in the rows, team sizes ascending, seeds ascending.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::stats::{mean, sample_sd, wilcoxon_less};

/// One finished (or failed) run of a sweep.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RunRow {
    /// The map as the sweep names it.
    pub map: String,
    /// The algorithm.
    pub algorithm: String,
    /// Team size.
    pub robots: u16,
    /// Seed; the same seed gives the same start positions for every algorithm.
    pub seed: u64,
    /// Whether every reachable free cell was visited.
    pub completed: bool,
    /// Completion time in iterations (thesis 5.9.1), or where the run stopped if it did not complete.
    pub iterations: u64,
    /// `100 * redundant_moves / free_cells`.
    pub redundancy_pct: f64,
    /// The share, in %, of visited cells that lie in the largest connected visited region when
    /// coverage reached 25, 50 and 75%; `None` where the run never got there.
    pub largest_region_pct: [Option<f64>; 3],
    /// Why the run failed, if it did.
    pub failed: Option<String>,
}

impl RunRow {
    /// Whether the run completed without an error: only such runs have a meaningful completion
    /// time, so only they enter means, plots and pairs.
    pub fn succeeded(&self) -> bool {
        self.completed && self.failed.is_none()
    }
}

/// A metric that [`compare`] compares; lower is better for both.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// Completion time in iterations.
    Iterations,
    /// `redundancy_pct`.
    RedundancyPct,
}

impl Metric {
    /// Both metrics, in report order.
    pub const ALL: [Metric; 2] = [Metric::Iterations, Metric::RedundancyPct];

    /// The name used in `summary.json`'s `metric` field.
    pub fn name(self) -> &'static str {
        match self {
            Metric::Iterations => "iterations",
            Metric::RedundancyPct => "redundancy_pct",
        }
    }

    fn value(self, row: &RunRow) -> f64 {
        match self {
            Metric::Iterations => row.iterations as f64,
            Metric::RedundancyPct => row.redundancy_pct,
        }
    }

    fn heading(self) -> &'static str {
        match self {
            Metric::Iterations => "Completion time (iterations)",
            Metric::RedundancyPct => "Redundancy (redundancy_pct), the thesis's \"non-overlapping coverage\" column",
        }
    }
}

/// Algorithm `a` against algorithm `b` on one map and team size, for one metric: an element of
/// `summary.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Comparison {
    /// The map.
    pub map: String,
    /// Team size.
    pub robots: u16,
    /// `iterations` or `redundancy_pct` ([`Metric::name`]).
    pub metric: String,
    /// The algorithm hoped to be better.
    pub a: String,
    /// The algorithm it is compared with.
    pub b: String,
    /// Mean of the metric over `a`'s paired runs.
    pub mean_a: f64,
    /// Mean of the metric over `b`'s paired runs.
    pub mean_b: f64,
    /// `100 * (mean_b - mean_a) / mean_b`: positive when `a` is better. 0 when both means are 0;
    /// NaN (written as `null` by serde_json) when only `mean_b` is 0, where no relative change exists.
    pub improvement_pct: f64,
    /// One-tailed Wilcoxon signed-rank p-value for "a lower than b"; `None` when every pair ties.
    pub p_value: Option<f64>,
    /// The number of pairs: seeds for which both algorithms completed.
    pub n: usize,
}

/// Compares each `(a, b)` in `pairs` on every map and team size present in `rows`, for both metrics.
///
/// Runs pair up by seed; a seed counts only if both runs completed, since an incomplete run's
/// iteration count is merely where it was stopped. If a configuration holds several runs with one
/// seed (a repeated sweep), the first is used. A configuration with no pair at all gets no
/// comparison, as its means would be undefined; the report shows a dash there.
pub fn compare(rows: &[RunRow], pairs: &[(String, String)]) -> Vec<Comparison> {
    let mut comparisons = Vec::new();
    for map in first_seen(rows.iter().map(|row| row.map.as_str())) {
        for robots in team_sizes(rows.iter().filter(|row| row.map == map)) {
            for (a, b) in pairs {
                let runs_a = completed_by_seed(rows, map, robots, a);
                let runs_b = completed_by_seed(rows, map, robots, b);
                let paired: Vec<(&RunRow, &RunRow)> =
                    runs_a.iter().filter_map(|(seed, run_a)| runs_b.get(seed).map(|run_b| (*run_a, *run_b))).collect();
                if paired.is_empty() {
                    continue;
                }
                for metric in Metric::ALL {
                    let values: Vec<(f64, f64)> = paired.iter().map(|(run_a, run_b)| (metric.value(run_a), metric.value(run_b))).collect();
                    let side_a: Vec<f64> = values.iter().map(|(value, _)| *value).collect();
                    let side_b: Vec<f64> = values.iter().map(|(_, value)| *value).collect();
                    // `paired` is non-empty, so both means exist; the fallback is never taken.
                    let mean_a = mean(&side_a).unwrap_or(f64::NAN);
                    let mean_b = mean(&side_b).unwrap_or(f64::NAN);
                    comparisons.push(Comparison {
                        map: map.to_owned(),
                        robots,
                        metric: metric.name().to_owned(),
                        a: a.clone(),
                        b: b.clone(),
                        mean_a,
                        mean_b,
                        improvement_pct: improvement_pct(mean_a, mean_b),
                        p_value: wilcoxon_less(&values).p_value,
                        n: values.len(),
                    });
                }
            }
        }
    }
    comparisons
}

/// `100 * (mean_b - mean_a) / mean_b`, the thesis's percentage improvement of `a` over `b`; 0 when
/// both means are 0, NaN when only `mean_b` is.
pub(crate) fn improvement_pct(mean_a: f64, mean_b: f64) -> f64 {
    if mean_b == 0.0 {
        if mean_a == 0.0 {
            0.0
        } else {
            f64::NAN
        }
    } else {
        100.0 * (mean_b - mean_a) / mean_b
    }
}

/// The completed runs of `algorithm` in one configuration, by seed, first run per seed.
fn completed_by_seed<'a>(rows: &'a [RunRow], map: &str, robots: u16, algorithm: &str) -> BTreeMap<u64, &'a RunRow> {
    let mut by_seed = BTreeMap::new();
    for row in rows.iter().filter(|row| row.map == map && row.robots == robots && row.algorithm == algorithm && row.succeeded()) {
        by_seed.entry(row.seed).or_insert(row);
    }
    by_seed
}

/// The sweep's markdown report: (a) per map and team size, each algorithm's mean ± sd of both
/// metrics, its mean largest-region shares and how many runs completed; (b) per compared pair,
/// the improvement tables in the thesis's layout with p-values; (c) the runs that failed or did
/// not complete.
pub fn render_markdown(rows: &[RunRow], comparisons: &[Comparison], title: &str) -> String {
    let mut out = String::new();
    let maps = first_seen(rows.iter().map(|row| row.map.as_str()).chain(comparisons.iter().map(|c| c.map.as_str())));
    let algorithms = first_seen(rows.iter().map(|row| row.algorithm.as_str()));
    let completed = rows.iter().filter(|row| row.succeeded()).count();
    let failed = rows.iter().filter(|row| row.failed.is_some()).count();

    // `write!` into a String cannot fail; its Result is discarded throughout.
    let _ = writeln!(out, "# {}\n", single_line(title));
    let _ = writeln!(out, "{} runs: {completed} completed, {failed} failed, {} incomplete.\n", rows.len(), rows.len() - completed - failed);

    render_configurations(&mut out, rows, &maps, &algorithms);
    render_comparisons(&mut out, rows, comparisons, &maps);
    render_problems(&mut out, rows, &maps, &algorithms);
    out
}

fn render_configurations(out: &mut String, rows: &[RunRow], maps: &[&str], algorithms: &[&str]) {
    let _ = writeln!(out, "## Results per map and team size\n");
    let _ = writeln!(
        out,
        "Means ± sample standard deviations over completed runs. \"Largest region\" is the share of visited cells \
         in the largest connected visited region when coverage reached 25, 50 and 75%, the \"large, usable chunks \
         of connected visited cells\" of thesis 5.9.1, averaged over the completed runs.\n"
    );
    for map in maps {
        let in_map: Vec<&RunRow> = rows.iter().filter(|row| row.map == *map).collect();
        if in_map.is_empty() {
            continue;
        }
        let _ = writeln!(out, "### {}\n", cell(map));
        let _ = writeln!(out, "| Robots | Algorithm | Completed | Iterations | Redundancy (%) | Largest region @25% | @50% | @75% |");
        let _ = writeln!(out, "|---:|---|---:|---:|---:|---:|---:|---:|");
        for robots in team_sizes(in_map.iter().copied()) {
            for algorithm in algorithms {
                let runs: Vec<&RunRow> = in_map.iter().copied().filter(|row| row.robots == robots && row.algorithm == *algorithm).collect();
                if runs.is_empty() {
                    continue;
                }
                let done: Vec<&RunRow> = runs.iter().copied().filter(|row| row.succeeded()).collect();
                let iterations: Vec<f64> = done.iter().map(|row| row.iterations as f64).collect();
                let redundancy: Vec<f64> = done.iter().map(|row| row.redundancy_pct).collect();
                let regions: Vec<String> = (0..3)
                    .map(|stage| {
                        let shares: Vec<f64> = done.iter().filter_map(|row| row.largest_region_pct[stage]).collect();
                        mean(&shares).map_or_else(|| "—".to_owned(), |share| format!("{share:.1}"))
                    })
                    .collect();
                let _ = writeln!(
                    out,
                    "| {robots} | {} | {}/{} | {} | {} | {} |",
                    cell(algorithm),
                    done.len(),
                    runs.len(),
                    mean_sd(&iterations, 1),
                    mean_sd(&redundancy, 2),
                    regions.join(" | ")
                );
            }
        }
        out.push('\n');
    }
}

fn render_comparisons(out: &mut String, rows: &[RunRow], comparisons: &[Comparison], maps: &[&str]) {
    let pairs = first_seen_pairs(comparisons);
    let sizes = team_sizes(rows.iter());
    let sizes = if sizes.is_empty() { team_sizes_of(comparisons) } else { sizes };
    for (a, b) in pairs {
        let of_pair: Vec<&Comparison> = comparisons.iter().filter(|c| c.a == a && c.b == b).collect();
        let _ = writeln!(out, "## {} vs. {}\n", single_line(a), single_line(b));
        let _ = writeln!(
            out,
            "Percentage improvement of {a} over {b}, 100 · (mean {b} − mean {a}) / mean {b}, over runs paired by seed \
             (same start positions) in which both completed; positive means {a} is better, as in thesis Tables 4.1-4.3 \
             and 5.1-5.3. p is the one-tailed Wilcoxon signed-rank p-value for \"{a} lower than {b}\", n the number of pairs.\n",
            a = single_line(a),
            b = single_line(b)
        );
        for metric in Metric::ALL {
            let _ = writeln!(out, "### {}\n", metric.heading());
            let header: Vec<String> = maps.iter().map(|map| cell(map)).collect();
            let _ = writeln!(out, "| Robots | {} |", header.join(" | "));
            let _ = writeln!(out, "|---:|{}", "---:|".repeat(maps.len()));
            for robots in &sizes {
                let cells: Vec<String> = maps
                    .iter()
                    .map(|map| {
                        of_pair
                            .iter()
                            .find(|c| c.map == *map && c.robots == *robots && c.metric == metric.name())
                            .map_or_else(|| "—".to_owned(), |c| improvement_cell(c))
                    })
                    .collect();
                let _ = writeln!(out, "| {robots} | {} |", cells.join(" | "));
            }
            out.push('\n');
        }
    }
}

fn render_problems(out: &mut String, rows: &[RunRow], maps: &[&str], algorithms: &[&str]) {
    let _ = writeln!(out, "## Failed or incomplete runs\n");
    let rank = |list: &[&str], name: &str| list.iter().position(|entry| *entry == name).unwrap_or(usize::MAX);
    let mut problems: Vec<&RunRow> = rows.iter().filter(|row| !row.succeeded()).collect();
    problems.sort_by_key(|row| (rank(maps, &row.map), row.robots, rank(algorithms, &row.algorithm), row.seed));
    if problems.is_empty() {
        let _ = writeln!(out, "None.");
        return;
    }
    for row in problems {
        let outcome = match &row.failed {
            Some(error) => format!("failed: {}", single_line(error)),
            None => format!("incomplete after {} iterations", row.iterations),
        };
        let _ = writeln!(
            out,
            "- {}, {}, {} robots, seed {}: {outcome}",
            single_line(&row.map),
            single_line(&row.algorithm),
            row.robots,
            row.seed
        );
    }
}

fn improvement_cell(comparison: &Comparison) -> String {
    let improvement = if comparison.improvement_pct.is_finite() { format!("{:.1}%", comparison.improvement_pct) } else { "n/a".to_owned() };
    format!("{improvement} (p={}, n={})", p_text(comparison.p_value), comparison.n)
}

/// Three decimals as the thesis-style tables want, switching to scientific notation below 0.001 so
/// that a very small p-value does not print as zero.
pub(crate) fn p_text(p_value: Option<f64>) -> String {
    match p_value {
        None => "n/a".to_owned(),
        Some(p) if p >= 0.001 => format!("{p:.3}"),
        Some(p) => format!("{p:.1e}"),
    }
}

/// `mean ± sd` with `decimals` decimals, the mean alone for one value, a dash for none.
pub(crate) fn mean_sd(sample: &[f64], decimals: usize) -> String {
    match (mean(sample), sample_sd(sample)) {
        (None, _) => "—".to_owned(),
        (Some(centre), None) => format!("{centre:.decimals$}"),
        (Some(centre), Some(spread)) => format!("{centre:.decimals$} ± {spread:.decimals$}"),
    }
}

/// Text for a table cell: a `|` would end the cell and a newline the row.
pub(crate) fn cell(text: &str) -> String {
    single_line(text).replace('|', "\\|")
}

/// Error messages and names may span lines; a report line must not.
pub(crate) fn single_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The distinct names (or other values) in the order they first appear (the reports' and plots'
/// ordering).
pub(crate) fn first_seen<T: PartialEq>(names: impl Iterator<Item = T>) -> Vec<T> {
    let mut seen: Vec<T> = Vec::new();
    for name in names {
        if !seen.contains(&name) {
            seen.push(name);
        }
    }
    seen
}

fn first_seen_pairs(comparisons: &[Comparison]) -> Vec<(&str, &str)> {
    let mut seen: Vec<(&str, &str)> = Vec::new();
    for comparison in comparisons {
        let pair = (comparison.a.as_str(), comparison.b.as_str());
        if !seen.contains(&pair) {
            seen.push(pair);
        }
    }
    seen
}

fn team_sizes<'a>(rows: impl Iterator<Item = &'a RunRow>) -> Vec<u16> {
    let mut sizes: Vec<u16> = rows.map(|row| row.robots).collect();
    sizes.sort_unstable();
    sizes.dedup();
    sizes
}

fn team_sizes_of(comparisons: &[Comparison]) -> Vec<u16> {
    let mut sizes: Vec<u16> = comparisons.iter().map(|c| c.robots).collect();
    sizes.sort_unstable();
    sizes.dedup();
    sizes
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn run(map: &str, algorithm: &str, robots: u16, seed: u64, iterations: u64, redundancy_pct: f64) -> RunRow {
        RunRow {
            map: map.to_owned(),
            algorithm: algorithm.to_owned(),
            robots,
            seed,
            completed: true,
            iterations,
            redundancy_pct,
            largest_region_pct: [Some(90.0), Some(80.0), None],
            failed: None,
        }
    }

    fn pair(a: &str, b: &str) -> Vec<(String, String)> {
        vec![(a.to_owned(), b.to_owned())]
    }

    fn find<'a>(comparisons: &'a [Comparison], map: &str, robots: u16, metric: &str) -> &'a Comparison {
        comparisons.iter().find(|c| c.map == map && c.robots == robots && c.metric == metric).unwrap()
    }

    #[test]
    fn improvement_is_positive_when_a_is_lower() {
        let rows = vec![
            run("office", "fast", 2, 1, 80, 10.0),
            run("office", "fast", 2, 2, 90, 12.0),
            run("office", "cac", 2, 1, 100, 20.0),
            run("office", "cac", 2, 2, 100, 20.0),
        ];
        let comparisons = compare(&rows, &pair("fast", "cac"));
        assert_eq!(comparisons.len(), 2);
        let iterations = find(&comparisons, "office", 2, "iterations");
        assert_eq!((iterations.mean_a, iterations.mean_b, iterations.n), (85.0, 100.0, 2));
        assert!((iterations.improvement_pct - 15.0).abs() < 1e-12);
        // Both differences negative, n = 2, exact: P(R+ <= 0) = 1/4.
        assert_eq!(iterations.p_value, Some(0.25));
        let redundancy = find(&comparisons, "office", 2, "redundancy_pct");
        assert!((redundancy.improvement_pct - 45.0).abs() < 1e-12);

        let reversed = compare(&rows, &pair("cac", "fast"));
        let iterations = find(&reversed, "office", 2, "iterations");
        assert!((iterations.improvement_pct - 100.0 * (85.0 - 100.0) / 85.0).abs() < 1e-12);
        assert!(iterations.improvement_pct < 0.0);
        assert_eq!(iterations.p_value, Some(1.0));
    }

    #[test]
    fn pairing_drops_unmatched_seeds_and_incomplete_runs() {
        let mut incomplete = run("office", "cac", 4, 3, 5000, 99.0);
        incomplete.completed = false;
        let mut failed = run("office", "fast", 4, 4, 10, 1.0);
        failed.failed = Some("world-server exited".to_owned());
        let rows = vec![
            run("office", "fast", 4, 1, 50, 5.0),
            run("office", "fast", 4, 2, 60, 6.0),
            run("office", "fast", 4, 3, 70, 7.0),
            failed,
            run("office", "fast", 4, 9, 1, 0.1), // no cac run with seed 9
            run("office", "cac", 4, 1, 100, 10.0),
            run("office", "cac", 4, 2, 120, 12.0),
            incomplete,
            run("office", "cac", 4, 4, 100, 10.0),
            run("office", "cac", 4, 1, 1000, 100.0), // a repeated seed: the first run counts
        ];
        let comparisons = compare(&rows, &pair("fast", "cac"));
        let iterations = find(&comparisons, "office", 4, "iterations");
        assert_eq!(iterations.n, 2);
        assert_eq!((iterations.mean_a, iterations.mean_b), (55.0, 110.0));
        assert!((iterations.improvement_pct - 50.0).abs() < 1e-12);
    }

    #[test]
    fn every_map_and_team_size_is_compared_in_order_and_empty_ones_are_skipped() {
        let rows = vec![
            run("outdoor", "fast", 4, 1, 50, 5.0),
            run("outdoor", "cac", 4, 1, 60, 6.0),
            run("office", "fast", 2, 1, 50, 5.0),
            run("office", "cac", 2, 1, 60, 6.0),
            run("outdoor", "fast", 2, 1, 50, 5.0),
            run("outdoor", "cac", 2, 1, 60, 6.0),
            run("office", "fast", 8, 1, 50, 5.0), // no cac at all here
        ];
        let comparisons = compare(&rows, &pair("fast", "cac"));
        let keys: Vec<(&str, u16, &str)> = comparisons.iter().map(|c| (c.map.as_str(), c.robots, c.metric.as_str())).collect();
        assert_eq!(
            keys,
            vec![
                ("outdoor", 2, "iterations"),
                ("outdoor", 2, "redundancy_pct"),
                ("outdoor", 4, "iterations"),
                ("outdoor", 4, "redundancy_pct"),
                ("office", 2, "iterations"),
                ("office", 2, "redundancy_pct"),
            ]
        );
    }

    #[test]
    fn identical_results_tie_with_no_p_value_and_zero_means_give_zero_improvement() {
        let rows = vec![run("free", "fast", 2, 1, 50, 0.0), run("free", "cac", 2, 1, 50, 0.0)];
        let comparisons = compare(&rows, &pair("fast", "cac"));
        let redundancy = find(&comparisons, "free", 2, "redundancy_pct");
        assert_eq!((redundancy.improvement_pct, redundancy.p_value, redundancy.n), (0.0, None, 1));
    }

    #[test]
    fn summary_json_has_exactly_the_documented_fields() {
        let rows = vec![run("free", "fast", 2, 1, 40, 1.0), run("free", "cac", 2, 1, 50, 2.0)];
        let comparisons = compare(&rows, &pair("fast", "cac"));
        let json = serde_json::to_value(&comparisons).unwrap();
        let first = json.as_array().unwrap()[0].as_object().unwrap();
        let mut fields: Vec<&str> = first.keys().map(String::as_str).collect();
        fields.sort_unstable();
        assert_eq!(fields, ["a", "b", "improvement_pct", "map", "mean_a", "mean_b", "metric", "n", "p_value", "robots"]);
    }

    #[test]
    fn markdown_has_summaries_thesis_tables_and_problems() {
        let mut failed = run("office", "cac", 2, 3, 0, 0.0);
        failed.completed = false;
        failed.failed = Some("robot-node 1\nexited".to_owned());
        let rows = vec![
            run("office", "fast", 2, 1, 80, 10.0),
            run("office", "fast", 2, 2, 90, 12.0),
            run("office", "cac", 2, 1, 100, 20.0),
            run("office", "cac", 2, 2, 100, 20.0),
            failed,
            run("free", "fast", 4, 1, 30, 3.0),
        ];
        let comparisons = compare(&rows, &pair("fast", "cac"));
        let report = render_markdown(&rows, &comparisons, "FAST | sweep");
        assert!(report.starts_with("# FAST | sweep\n"), "{report}");
        assert!(report.contains("6 runs: 5 completed, 1 failed, 0 incomplete."), "{report}");
        assert!(report.contains("| 2 | fast | 2/2 | 85.0 ± 7.1 | 11.00 ± 1.41 | 90.0 | 80.0 | — |"), "{report}");
        assert!(report.contains("| 2 | cac | 2/3 | 100.0 ± 0.0 | 20.00 ± 0.00 |"), "{report}");
        assert!(report.contains("| 4 | fast | 1/1 | 30.0 | 3.00 |"), "{report}");
        assert!(report.contains("## fast vs. cac"), "{report}");
        assert!(report.contains("| Robots | office | free |"), "{report}");
        assert!(report.contains("| 2 | 15.0% (p=0.250, n=2) | — |"), "{report}");
        assert!(report.contains("| 2 | 45.0% (p=0.250, n=2) | — |"), "{report}");
        assert!(report.contains("| 4 | — | — |"), "{report}");
        assert!(report.contains("- office, cac, 2 robots, seed 3: failed: robot-node 1 exited"), "{report}");
        // The maps in first-seen order: office's section comes before free's.
        assert!(report.find("### office").unwrap() < report.find("### free").unwrap());
    }

    #[test]
    fn markdown_without_problems_says_so() {
        let rows = vec![run("free", "fast", 2, 1, 40, 1.0)];
        let report = render_markdown(&rows, &[], "t");
        assert!(report.ends_with("## Failed or incomplete runs\n\nNone.\n"), "{report}");
    }

    #[test]
    fn small_p_values_do_not_print_as_zero() {
        assert_eq!(p_text(Some(0.0042)), "0.004");
        assert_eq!(p_text(Some(3.0e-8)), "3.0e-8");
        assert_eq!(p_text(None), "n/a");
    }
}
