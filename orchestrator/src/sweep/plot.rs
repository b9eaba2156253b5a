//! SVG plots of a sweep, in the manner of the thesis's result figures.
//!
//! Figures 4.13-4.18 (section 4.9.2) and 5.8-5.13 (section 5.9.1) plot, for each map, completion
//! time and percentage redundancy against the number of robots, one line with markers per
//! algorithm. [`sweep_plots`] draws the same two plots per map from a sweep's runs, adding the
//! sample standard deviation as an error bar, which the thesis does not show.
//!
//! Figures 3.19-3.24 (section 3.7) are grouped bar charts, one bar per algorithm in each
//! placement: [`bar_chart_svg`] draws them (with ±sd error bars). [`trajectory_svg`] draws the
//! paths of a formation run on the floor, to equal scale on both axes. The formation sweep
//! (`super::formation`) chooses what goes into both.
//!
//! Beside every chart the sweep writes the CSV of the numbers it draws ([`line_plot_csv`],
//! [`bar_chart_csv`], [`trajectory_csv`]), `NAME.csv` beside `NAME.svg`, so a user can replot
//! it with another tool.
//!
//! The SVG is written by hand: a few lines, markers and labels do not justify a plotting crate,
//! and plain text output keeps the plots byte-for-byte reproducible from the same rows. This module
//! only builds strings; the caller writes the files.

use std::fmt::Write as _;

use super::report::{first_seen, RunRow};
use super::stats::{mean, sample_sd};

const WIDTH: f64 = 720.0;
const HEIGHT: f64 = 450.0;
const LEFT: f64 = 80.0;
/// Room on the right for the legend.
const RIGHT: f64 = 550.0;
const TOP: f64 = 50.0;
const BOTTOM: f64 = 385.0;
const MARKER: f64 = 4.5;
/// Distinguishable colours (the "category10" palette); markers differ too, so the plots survive
/// greyscale printing.
const COLOURS: [&str; 8] = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"];

/// A point of a series: (x, mean, sd).
pub type Point = (f64, f64, f64);

/// A named series of points, drawn as one line.
pub type Series = (String, Vec<Point>);

/// A point after cleaning: the error bar only where it can be drawn.
type Cleaned<'a> = (&'a str, Vec<(f64, f64, Option<f64>)>);

/// A line plot of `series`, each a name and its points `(x, mean, sd)`, the sd drawn as an error
/// bar of ±sd. Points with a non-finite x or mean are left out; a non-finite or non-positive sd
/// draws no bar. The axes span the data (with error bars) rounded out to tick steps, and a
/// single point or a zero range is widened so that nothing divides by zero.
pub fn line_plot_svg(title: &str, x_label: &str, y_label: &str, series: &[Series]) -> String {
    let cleaned: Vec<Cleaned<'_>> = series
        .iter()
        .map(|(name, points)| {
            let mut kept: Vec<(f64, f64, Option<f64>)> = points
                .iter()
                .filter(|(x, y, _)| x.is_finite() && y.is_finite())
                .map(|(x, y, sd)| (*x, *y, if sd.is_finite() && *sd > 0.0 { Some(*sd) } else { None }))
                .collect();
            kept.sort_by(|a, b| a.0.total_cmp(&b.0));
            (name.as_str(), kept)
        })
        .collect();

    let xs: Vec<f64> = cleaned.iter().flat_map(|(_, points)| points.iter().map(|(x, _, _)| *x)).collect();
    let ys: Vec<f64> = cleaned
        .iter()
        .flat_map(|(_, points)| points.iter().flat_map(|(_, y, sd)| [*y - sd.unwrap_or(0.0), *y + sd.unwrap_or(0.0)]))
        .collect();
    let x_axis = Axis::for_x(&xs);
    let y_axis = Axis::for_values(&ys);
    let to_x = |x: f64| LEFT + (x - x_axis.low) / (x_axis.high - x_axis.low) * (RIGHT - LEFT);
    let to_y = |y: f64| BOTTOM - (y - y_axis.low) / (y_axis.high - y_axis.low) * (BOTTOM - TOP);

    // `write!` into a String cannot fail; its Result is discarded throughout.
    let mut svg = svg_header(title);

    // Grid and ticks first, so that the data is drawn over them.
    for tick in &y_axis.ticks {
        let y = to_y(*tick);
        let _ = writeln!(svg, r##"<line x1="{LEFT}" y1="{y:.2}" x2="{RIGHT}" y2="{y:.2}" stroke="#dddddd"/>"##);
        let _ = writeln!(svg, r#"<text x="{:.1}" y="{:.2}" text-anchor="end">{}</text>"#, LEFT - 6.0, y + 4.0, y_axis.label(*tick));
    }
    for tick in &x_axis.ticks {
        let x = to_x(*tick);
        let _ = writeln!(svg, r#"<line x1="{x:.2}" y1="{BOTTOM}" x2="{x:.2}" y2="{:.1}" stroke="black"/>"#, BOTTOM + 5.0);
        let _ = writeln!(svg, r#"<text x="{x:.2}" y="{:.1}" text-anchor="middle">{}</text>"#, BOTTOM + 18.0, x_axis.label(*tick));
    }
    axes_and_labels(&mut svg, x_label, y_label);

    for (index, (name, points)) in cleaned.iter().enumerate() {
        let colour = COLOURS[index % COLOURS.len()];
        let _ = writeln!(svg, r#"<g class="series" stroke="{colour}" fill="{colour}">"#);
        let _ = writeln!(svg, "<title>{}</title>", escape(name));
        for (x, y, sd) in points {
            if let Some(sd) = sd {
                let (px, low, high) = (to_x(*x), to_y(y - sd), to_y(y + sd));
                let _ = writeln!(svg, r#"<line x1="{px:.2}" y1="{low:.2}" x2="{px:.2}" y2="{high:.2}"/>"#);
                for end in [low, high] {
                    let _ = writeln!(svg, r#"<line x1="{:.2}" y1="{end:.2}" x2="{:.2}" y2="{end:.2}"/>"#, px - 4.0, px + 4.0);
                }
            }
        }
        let coordinates: Vec<String> = points.iter().map(|(x, y, _)| format!("{:.2},{:.2}", to_x(*x), to_y(*y))).collect();
        let _ = writeln!(svg, r#"<polyline points="{}" fill="none" stroke-width="2"/>"#, coordinates.join(" "));
        for (x, y, _) in points {
            let _ = writeln!(svg, "{}", marker(index, to_x(*x), to_y(*y)));
        }
        let _ = writeln!(svg, "</g>");
    }

    // The legend, one entry per series in the given order, beside the plot as in the thesis.
    for (index, (name, _)) in cleaned.iter().enumerate() {
        let colour = COLOURS[index % COLOURS.len()];
        let y = TOP + 10.0 + 22.0 * index as f64;
        let (start, end) = (RIGHT + 20.0, RIGHT + 50.0);
        let _ = writeln!(svg, r#"<g class="legend" stroke="{colour}" fill="{colour}">"#);
        let _ = writeln!(svg, r#"<line x1="{start}" y1="{y:.1}" x2="{end}" y2="{y:.1}" stroke-width="2"/>"#);
        let _ = writeln!(svg, "{}", marker(index, (start + end) / 2.0, y));
        let _ = writeln!(svg, r#"<text x="{:.1}" y="{:.1}" stroke="none" fill="black">{}</text>"#, end + 8.0, y + 4.0, escape(name));
        let _ = writeln!(svg, "</g>");
    }
    let _ = writeln!(svg, "</svg>");
    svg
}

/// One bar series: its name and, per group, `(mean, sd)` or `None` where there is no value.
pub type BarSeries = (String, Vec<Option<(f64, f64)>>);

/// A grouped bar chart: along x one group per entry of `groups`, in each group one bar per
/// series (in order, with the legend on the right), a ±sd error bar where the sd is positive.
/// The y axis starts at 0. Missing or non-finite values draw no bar; the bar's place stays empty.
pub fn bar_chart_svg(title: &str, x_label: &str, y_label: &str, groups: &[String], series: &[BarSeries]) -> String {
    let value = |entry: &Option<(f64, f64)>| entry.filter(|(mean, _)| mean.is_finite());
    let mut ys = vec![0.0];
    for (_, values) in series {
        for (mean, sd) in values.iter().filter_map(value) {
            ys.push(mean + if sd.is_finite() && sd > 0.0 { sd } else { 0.0 });
        }
    }
    let y_axis = Axis::for_values(&ys);
    let to_y = |y: f64| BOTTOM - (y - y_axis.low) / (y_axis.high - y_axis.low) * (BOTTOM - TOP);
    let group_width = (RIGHT - LEFT) / groups.len().max(1) as f64;
    let bar_width = 0.8 * group_width / series.len().max(1) as f64;

    let mut svg = svg_header(title);
    for tick in &y_axis.ticks {
        let y = to_y(*tick);
        let _ = writeln!(svg, r##"<line x1="{LEFT}" y1="{y:.2}" x2="{RIGHT}" y2="{y:.2}" stroke="#dddddd"/>"##);
        let _ = writeln!(svg, r#"<text x="{:.1}" y="{:.2}" text-anchor="end">{}</text>"#, LEFT - 6.0, y + 4.0, y_axis.label(*tick));
    }
    for (index, group) in groups.iter().enumerate() {
        let centre = LEFT + group_width * (index as f64 + 0.5);
        let _ = writeln!(svg, r#"<text x="{centre:.2}" y="{:.1}" text-anchor="middle">{}</text>"#, BOTTOM + 18.0, escape(group));
    }
    axes_and_labels(&mut svg, x_label, y_label);
    for (index, (name, values)) in series.iter().enumerate() {
        let colour = COLOURS[index % COLOURS.len()];
        let _ = writeln!(svg, r#"<g class="series" stroke="{colour}" fill="{colour}">"#);
        let _ = writeln!(svg, "<title>{}</title>", escape(name));
        for (group, entry) in values.iter().enumerate().take(groups.len()) {
            let Some((mean, sd)) = value(entry) else { continue };
            let x = LEFT + group_width * (group as f64 + 0.1) + bar_width * index as f64;
            let (top, base) = (to_y(mean.max(0.0)), to_y(0.0));
            let _ = writeln!(
                svg,
                r#"<rect x="{x:.2}" y="{top:.2}" width="{:.2}" height="{:.2}" fill-opacity="0.85"/>"#,
                bar_width * 0.9,
                (base - top).max(0.0)
            );
            if sd.is_finite() && sd > 0.0 {
                let px = x + bar_width * 0.45;
                let (low, high) = (to_y((mean - sd).max(0.0)), to_y(mean + sd));
                let _ = writeln!(svg, r#"<line x1="{px:.2}" y1="{low:.2}" x2="{px:.2}" y2="{high:.2}" stroke="black"/>"#);
                for end in [low, high] {
                    let _ =
                        writeln!(svg, r#"<line x1="{:.2}" y1="{end:.2}" x2="{:.2}" y2="{end:.2}" stroke="black"/>"#, px - 3.0, px + 3.0);
                }
            }
        }
        let _ = writeln!(svg, "</g>");
    }
    for (index, (name, _)) in series.iter().enumerate() {
        let colour = COLOURS[index % COLOURS.len()];
        let y = TOP + 10.0 + 22.0 * index as f64;
        let _ = writeln!(svg, r#"<g class="legend" stroke="{colour}" fill="{colour}">"#);
        let _ = writeln!(svg, r#"<rect x="{}" y="{:.1}" width="24" height="12"/>"#, RIGHT + 20.0, y - 6.0);
        let _ = writeln!(svg, r#"<text x="{:.1}" y="{:.1}" stroke="none" fill="black">{}</text>"#, RIGHT + 52.0, y + 4.0, escape(name));
        let _ = writeln!(svg, "</g>");
    }
    let _ = writeln!(svg, "</svg>");
    svg
}

/// A circle to draw on a trajectory plot: centre `(x, y)` and radius, in metres.
pub type Circle = (f64, f64, f64);

/// The paths of robots on the floor, to scale: each path (metres, in time order) as a line, its
/// start as a hollow disc and its end as a filled disc of the body's radius, and `circle` (the
/// final smallest enclosing circle) dashed. Robots are numbered at their end when there are at
/// most 12 of them. `subtitle` goes under the title. Non-finite points are left out.
pub fn trajectory_svg(title: &str, subtitle: &str, paths: &[Vec<(f64, f64)>], circle: Option<Circle>, body_radius_m: f64) -> String {
    let paths: Vec<Vec<(f64, f64)>> =
        paths.iter().map(|path| path.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect()).collect();
    let circle = circle.filter(|(x, y, r)| x.is_finite() && y.is_finite() && r.is_finite() && *r >= 0.0);
    let body = if body_radius_m.is_finite() && body_radius_m > 0.0 { body_radius_m } else { 0.0 };
    let (mut low_x, mut high_x, mut low_y, mut high_y) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    let mut extend = |x: f64, y: f64, margin: f64| {
        (low_x, high_x, low_y, high_y) = (low_x.min(x - margin), high_x.max(x + margin), low_y.min(y - margin), high_y.max(y + margin));
    };
    for (x, y) in paths.iter().flatten() {
        extend(*x, *y, body);
    }
    if let Some((x, y, r)) = circle {
        extend(x, y, r);
    }
    if low_x > high_x {
        (low_x, high_x, low_y, high_y) = (-1.0, 1.0, -1.0, 1.0);
    }
    let span = (high_x - low_x).max(high_y - low_y).max(1e-6) * 1.08;
    let (centre_x, centre_y) = ((low_x + high_x) / 2.0, (low_y + high_y) / 2.0);
    // A square plot area left of the legend; y grows upwards on the floor, downwards in SVG.
    let side = BOTTOM - TOP - 8.0;
    let (area_left, area_top) = (LEFT + (RIGHT - LEFT - side) / 2.0, TOP + 8.0);
    let scale = side / span;
    let to_px = |x: f64, y: f64| (area_left + side / 2.0 + (x - centre_x) * scale, area_top + side / 2.0 - (y - centre_y) * scale);
    let radius_px = (body * scale).max(2.5);

    let mut svg = svg_header(title);
    let _ = writeln!(svg, r#"<text x="{:.1}" y="46" text-anchor="middle">{}</text>"#, (LEFT + RIGHT) / 2.0, escape(subtitle));
    let _ = writeln!(
        svg,
        r##"<rect x="{area_left:.2}" y="{area_top:.2}" width="{side:.2}" height="{side:.2}" fill="none" stroke="#999999"/>"##
    );
    // A scale bar of a round length, about a fifth of the area.
    let bar = nice_step(span / 5.0);
    let bar_px = bar * scale;
    let _ = writeln!(
        svg,
        r#"<line x1="{area_left:.2}" y1="{:.1}" x2="{:.2}" y2="{:.1}" stroke="black" stroke-width="2" class="scale"/>"#,
        BOTTOM + 15.0,
        area_left + bar_px,
        BOTTOM + 15.0
    );
    let _ = writeln!(svg, r#"<text x="{:.2}" y="{:.1}">{bar} m</text>"#, area_left + bar_px + 6.0, BOTTOM + 19.0);
    if let Some((x, y, r)) = circle {
        let (px, py) = to_px(x, y);
        let _ = writeln!(
            svg,
            r##"<circle cx="{px:.2}" cy="{py:.2}" r="{:.2}" fill="none" stroke="#555555" stroke-dasharray="6 4" class="circle"/>"##,
            r * scale
        );
    }
    for (index, path) in paths.iter().enumerate() {
        let colour = COLOURS[index % COLOURS.len()];
        let (Some(first), Some(last)) = (path.first(), path.last()) else { continue };
        let _ = writeln!(svg, r#"<g class="robot" stroke="{colour}" fill="{colour}">"#);
        let coordinates: Vec<String> = path
            .iter()
            .map(|(x, y)| {
                let (px, py) = to_px(*x, *y);
                format!("{px:.2},{py:.2}")
            })
            .collect();
        let _ = writeln!(svg, r#"<polyline points="{}" fill="none" stroke-width="1.5"/>"#, coordinates.join(" "));
        let (sx, sy) = to_px(first.0, first.1);
        let _ = writeln!(svg, r#"<circle cx="{sx:.2}" cy="{sy:.2}" r="{radius_px:.2}" fill="white" stroke-width="1.5" class="start"/>"#);
        let (ex, ey) = to_px(last.0, last.1);
        let _ = writeln!(svg, r#"<circle cx="{ex:.2}" cy="{ey:.2}" r="{radius_px:.2}" class="end"/>"#);
        if paths.len() <= 12 {
            let _ = writeln!(
                svg,
                r#"<text x="{:.2}" y="{:.2}" stroke="none" fill="black" font-size="10">{index}</text>"#,
                ex + radius_px + 2.0,
                ey - radius_px - 2.0
            );
        }
        let _ = writeln!(svg, "</g>");
    }
    let legend = [
        (r##"<circle cx="{x}" cy="{y}" r="5" fill="white" stroke="#333333" stroke-width="1.5"/>"##, "start"),
        (r##"<circle cx="{x}" cy="{y}" r="5" fill="#333333"/>"##, "end"),
        (r##"<line x1="{x0}" y1="{y}" x2="{x1}" y2="{y}" stroke="#555555" stroke-dasharray="6 4"/>"##, "final SEC"),
    ];
    for (index, (shape, name)) in legend.iter().enumerate() {
        let y = TOP + 10.0 + 22.0 * index as f64;
        let x = RIGHT + 35.0;
        let shape = shape
            .replace("{x0}", &format!("{:.1}", x - 12.0))
            .replace("{x1}", &format!("{:.1}", x + 12.0))
            .replace("{x}", &format!("{x:.1}"))
            .replace("{y}", &format!("{y:.1}"));
        let _ = writeln!(svg, r#"<g class="legend">{shape}<text x="{:.1}" y="{:.1}">{}</text></g>"#, RIGHT + 55.0, y + 4.0, escape(name));
    }
    let _ = writeln!(svg, "</svg>");
    svg
}

/// A field for a CSV file, quoted when it holds a comma, a quote or a line break.
fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_owned()
    }
}

/// A number for a CSV file: empty when not finite.
fn csv_number(value: f64) -> String {
    if value.is_finite() {
        value.to_string()
    } else {
        String::new()
    }
}

/// The data of [`line_plot_svg`]: one row per point, `series,X_COLUMN,mean,sd`.
pub fn line_plot_csv(x_column: &str, series: &[Series]) -> String {
    let mut csv = format!("series,{},mean,sd\n", csv_field(x_column));
    for (name, points) in series {
        for (x, mean, sd) in points {
            let _ = writeln!(csv, "{},{},{},{}", csv_field(name), csv_number(*x), csv_number(*mean), csv_number(*sd));
        }
    }
    csv
}

/// The data of [`bar_chart_svg`]: one row per bar, `series,GROUP_COLUMN,mean,sd` (empty mean
/// and sd where the chart leaves the bar's place empty).
pub fn bar_chart_csv(group_column: &str, groups: &[String], series: &[BarSeries]) -> String {
    let mut csv = format!("series,{},mean,sd\n", csv_field(group_column));
    for (name, values) in series {
        for (group, value) in groups.iter().zip(values) {
            let (mean, sd) = value.map_or((String::new(), String::new()), |(m, s)| (csv_number(m), csv_number(s)));
            let _ = writeln!(csv, "{},{},{mean},{sd}", csv_field(name), csv_field(group));
        }
    }
    csv
}

/// The data of [`trajectory_svg`]: one row per point of each path, `robot,step,x_m,y_m`
/// (robots numbered as the plot numbers them), then the circle as `circle,,x_m,y_m` of its
/// centre and `radius,,r_m,` if there is one.
pub fn trajectory_csv(paths: &[Vec<(f64, f64)>], circle: Option<Circle>) -> String {
    let mut csv = String::from("robot,step,x_m,y_m\n");
    for (index, path) in paths.iter().enumerate() {
        for (step, (x, y)) in path.iter().enumerate() {
            let _ = writeln!(csv, "{index},{step},{},{}", csv_number(*x), csv_number(*y));
        }
    }
    if let Some((x, y, r)) = circle {
        let _ = writeln!(csv, "circle,,{},{}", csv_number(x), csv_number(y));
        let _ = writeln!(csv, "radius,,{},", csv_number(r));
    }
    csv
}

/// The XML declaration, the root element with the canvas size, a white background and the title.
fn svg_header(title: &str) -> String {
    let mut svg = String::new();
    let _ = writeln!(svg, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" viewBox="0 0 {WIDTH} {HEIGHT}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(svg, r#"<rect x="0" y="0" width="{WIDTH}" height="{HEIGHT}" fill="white"/>"#);
    let _ = writeln!(
        svg,
        r#"<text x="{:.1}" y="28" text-anchor="middle" font-size="15" font-weight="bold">{}</text>"#,
        (LEFT + RIGHT) / 2.0,
        escape(title)
    );
    svg
}

/// The two axis lines and their labels.
fn axes_and_labels(svg: &mut String, x_label: &str, y_label: &str) {
    let _ = writeln!(svg, r#"<polyline points="{LEFT},{TOP} {LEFT},{BOTTOM} {RIGHT},{BOTTOM}" fill="none" stroke="black" class="axes"/>"#);
    let _ =
        writeln!(svg, r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#, (LEFT + RIGHT) / 2.0, BOTTOM + 40.0, escape(x_label));
    let _ = writeln!(
        svg,
        r#"<text x="20" y="{middle:.1}" text-anchor="middle" transform="rotate(-90 20 {middle:.1})">{}</text>"#,
        escape(y_label),
        middle = (TOP + BOTTOM) / 2.0
    );
}

/// Per map, in first-seen order, a completion-time plot and a redundancy plot against the number
/// of robots, one series per algorithm (first-seen order) over its completed runs: the pairs
/// (file name, SVG, CSV of its data), file names like `office-iterations.svg`.
pub fn sweep_plots(rows: &[RunRow]) -> Vec<(String, String, String)> {
    let mut plots = Vec::new();
    let mut used_stems: Vec<String> = Vec::new();
    let algorithms = first_seen(rows.iter().map(|row| row.algorithm.as_str()));
    for map in first_seen(rows.iter().map(|row| row.map.as_str())) {
        let stem = unique_stem(&file_stem(map), &used_stems);
        used_stems.push(stem.clone());
        let in_map: Vec<&RunRow> = rows.iter().filter(|row| row.map == map).collect();
        let plotted = [
            ("iterations", "Completion time measured in the", "Completion time (iterations)", metric_iterations as fn(&RunRow) -> f64),
            ("redundancy", "Percentage redundancy measured in the", "Redundancy (%)", metric_redundancy),
        ];
        for (suffix, caption, y_label, value) in plotted {
            let series: Vec<Series> = algorithms
                .iter()
                .filter(|algorithm| in_map.iter().any(|row| row.algorithm == **algorithm))
                .map(|algorithm| (algorithm.to_string(), points(&in_map, algorithm, value)))
                .collect();
            let svg = line_plot_svg(&format!("{caption} {} map", display_name(map)), "Number of robots", y_label, &series);
            let csv = line_plot_csv("robots", &series);
            plots.push((format!("{stem}-{suffix}.svg"), svg, csv));
        }
    }
    plots
}

fn metric_iterations(row: &RunRow) -> f64 {
    row.iterations as f64
}

fn metric_redundancy(row: &RunRow) -> f64 {
    row.redundancy_pct
}

/// (robots, mean, sd) per team size, ascending, over the completed runs; team sizes where no run
/// completed are left out rather than drawn at zero.
fn points(rows: &[&RunRow], algorithm: &str, value: fn(&RunRow) -> f64) -> Vec<Point> {
    let mut sizes: Vec<u16> = rows.iter().filter(|row| row.algorithm == algorithm).map(|row| row.robots).collect();
    sizes.sort_unstable();
    sizes.dedup();
    sizes
        .into_iter()
        .filter_map(|robots| {
            let values: Vec<f64> = rows
                .iter()
                .filter(|row| row.algorithm == algorithm && row.robots == robots && row.succeeded())
                .map(|row| value(row))
                .collect();
            let centre = mean(&values)?;
            Some((f64::from(robots), centre, sample_sd(&values).unwrap_or(0.0)))
        })
        .collect()
}

/// A map is named as given, possibly a path such as `maps/office.map`; a title wants only `office`.
fn display_name(map: &str) -> &str {
    let last = map.rsplit(['/', '\\']).next().unwrap_or(map);
    last.strip_suffix(".map").unwrap_or(last)
}

/// The display name restricted to characters that are safe in a file name everywhere.
pub(crate) fn file_stem(map: &str) -> String {
    let stem: String = display_name(map).chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
    if stem.is_empty() {
        "map".to_owned()
    } else {
        stem
    }
}

/// Two maps in different folders may share a stem; the later one gets a numeric suffix rather
/// than overwriting the earlier one's plots.
fn unique_stem(stem: &str, used: &[String]) -> String {
    if !used.iter().any(|taken| taken == stem) {
        return stem.to_owned();
    }
    // Among len + 1 candidates at least one is free, since `used` holds only len names.
    (2..=used.len() + 2).map(|k| format!("{stem}-{k}")).find(|candidate| !used.contains(candidate)).unwrap_or_else(|| stem.to_owned())
}

/// A filled marker whose shape cycles with the series, like the spreadsheet charts in the thesis.
fn marker(index: usize, x: f64, y: f64) -> String {
    let r = MARKER;
    match index % 4 {
        0 => format!(r#"<circle cx="{x:.2}" cy="{y:.2}" r="{r}"/>"#),
        1 => format!(r#"<rect x="{:.2}" y="{:.2}" width="{:.1}" height="{:.1}"/>"#, x - r, y - r, 2.0 * r, 2.0 * r),
        2 => format!(r#"<polygon points="{x:.2},{:.2} {:.2},{:.2} {:.2},{:.2}"/>"#, y - r, x - r, y + r, x + r, y + r),
        _ => format!(r#"<polygon points="{x:.2},{:.2} {:.2},{y:.2} {x:.2},{:.2} {:.2},{y:.2}"/>"#, y - r, x + r, y + r, x - r),
    }
}

/// An axis range and its ticks.
struct Axis {
    low: f64,
    high: f64,
    ticks: Vec<f64>,
    /// Decimals needed to tell the ticks apart.
    decimals: usize,
}

impl Axis {
    /// The thesis's x axes are team sizes, a handful of integers: tick every one of them. Other
    /// data gets round ticks. Either way the range is padded so that no marker sits on an axis.
    fn for_x(values: &[f64]) -> Axis {
        let mut distinct: Vec<f64> = values.to_vec();
        distinct.sort_by(f64::total_cmp);
        distinct.dedup();
        if distinct.len() >= 2 && distinct.len() <= 12 && distinct.iter().all(|x| x.fract() == 0.0) {
            let (low, high) = (distinct[0], distinct[distinct.len() - 1]);
            let pad = (high - low) * 0.05;
            return Axis { low: low - pad, high: high + pad, ticks: distinct, decimals: 0 };
        }
        if let [only] = distinct.as_slice() {
            return Axis { low: only - 1.0, high: only + 1.0, ticks: vec![*only], decimals: decimals_of(*only) };
        }
        Axis::for_values(values)
    }

    /// Round ticks (steps of 1, 2 or 5 times a power of ten, about five of them) enclosing the values.
    fn for_values(values: &[f64]) -> Axis {
        let finite = values.iter().copied().filter(|v| v.is_finite());
        let (mut low, mut high) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
        if low > high {
            (low, high) = (0.0, 1.0);
        }
        if high - low <= f64::EPSILON * low.abs().max(high.abs()).max(1.0) {
            let widen = (low.abs() * 0.1).max(1.0);
            (low, high) = (low - widen, high + widen);
        }
        let step = nice_step((high - low) / 5.0);
        let first = (low / step).floor();
        let last = (high / step).ceil();
        let ticks: Vec<f64> = (0..=((last - first) as usize)).map(|k| (first + k as f64) * step).collect();
        let decimals = if step >= 1.0 { 0 } else { (-step.log10().floor()) as usize };
        Axis { low: first * step, high: last * step, ticks, decimals }
    }

    fn label(&self, value: f64) -> String {
        // Rounding may leave -0.0 near zero, which would print as "-0".
        let value = if value.abs() < 1e-12 { 0.0 } else { value };
        format!("{value:.*}", self.decimals)
    }
}

fn decimals_of(value: f64) -> usize {
    if value.fract() == 0.0 {
        0
    } else {
        2
    }
}

/// The smallest of 1, 2, 5 or 10 times a power of ten that is at least `rough`.
fn nice_step(rough: f64) -> f64 {
    let magnitude = 10f64.powf(rough.log10().floor());
    let fraction = rough / magnitude;
    let nice = if fraction <= 1.0 {
        1.0
    } else if fraction <= 2.0 {
        2.0
    } else if fraction <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * magnitude
}

/// Text and attribute values may contain the five XML special characters.
fn escape(text: &str) -> String {
    let mut escaped = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => escaped.push_str("&amp;"),
            '<' => escaped.push_str("&lt;"),
            '>' => escaped.push_str("&gt;"),
            '"' => escaped.push_str("&quot;"),
            '\'' => escaped.push_str("&apos;"),
            // Control characters other than tab and newline are not allowed in XML 1.0 at all.
            c if c.is_control() && c != '\t' && c != '\n' => escaped.push(' '),
            c => escaped.push(c),
        }
    }
    escaped
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// A small well-formedness check: one root, tags balance, attributes are quoted, text and
    /// attribute values contain no raw `<` and only the five predefined entities.
    fn assert_well_formed(svg: &str) {
        let mut rest = svg.trim_start();
        if let Some(after) = rest.strip_prefix("<?xml") {
            rest = &after[after.find("?>").expect("unterminated declaration") + 2..];
        }
        let mut open: Vec<&str> = Vec::new();
        let mut roots = 0;
        while let Some(start) = rest.find('<') {
            check_text(&rest[..start]);
            assert!(!open.is_empty() || rest[..start].trim().is_empty(), "text outside the root");
            let end = start + rest[start..].find('>').expect("unterminated tag");
            let tag = &rest[start + 1..end];
            rest = &rest[end + 1..];
            if let Some(name) = tag.strip_prefix('/') {
                assert_eq!(open.pop(), Some(name.trim()), "mismatched </{name}>");
                continue;
            }
            let self_closing = tag.ends_with('/');
            let body = tag.trim_end_matches('/');
            let name = body.split_whitespace().next().expect("empty tag");
            assert!(name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == ':'), "bad tag name {name:?}");
            check_attributes(&body[name.len()..]);
            if open.is_empty() {
                roots += 1;
            }
            if !self_closing {
                open.push(name);
            }
        }
        check_text(rest);
        assert!(rest.trim().is_empty(), "text after the root");
        assert!(open.is_empty(), "unclosed {open:?}");
        assert_eq!(roots, 1);
    }

    fn check_attributes(mut attributes: &str) {
        loop {
            attributes = attributes.trim_start();
            if attributes.is_empty() {
                return;
            }
            let equals = attributes.find("=\"").expect("attribute without a quoted value");
            let name = &attributes[..equals];
            assert!(name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == ':'), "bad attribute name {name:?}");
            let value_start = equals + 2;
            let value_end = value_start + attributes[value_start..].find('"').expect("unterminated attribute");
            check_text(&attributes[value_start..value_end]);
            attributes = &attributes[value_end + 1..];
        }
    }

    fn check_text(text: &str) {
        assert!(!text.contains('<'), "raw < in {text:?}");
        for (index, _) in text.match_indices('&') {
            let entity = &text[index..];
            assert!(["&amp;", "&lt;", "&gt;", "&quot;", "&apos;"].iter().any(|known| entity.starts_with(known)), "raw & in {text:?}");
        }
    }

    fn assert_no_non_numbers(svg: &str) {
        for bad in ["NaN", "inf"] {
            assert!(!svg.contains(bad), "{bad} in\n{svg}");
        }
    }

    fn series(name: &str, points: &[Point]) -> Series {
        (name.to_owned(), points.to_vec())
    }

    #[test]
    fn plot_is_well_formed_with_one_polyline_per_series_and_a_legend() {
        let data = [
            series("FAST", &[(2.0, 600.0, 20.0), (4.0, 320.0, 15.0), (6.0, 230.0, 9.0), (8.0, 180.0, 7.0), (10.0, 150.0, 5.0)]),
            series("CAC", &[(2.0, 700.0, 25.0), (4.0, 400.0, 18.0), (6.0, 300.0, 0.0), (8.0, 240.0, 8.0), (10.0, 190.0, 6.0)]),
            series("BSA-CM", &[(2.0, 650.0, 22.0), (4.0, 370.0, 10.0)]),
        ];
        let svg = line_plot_svg("Completion time measured in the office map", "Number of robots", "Iterations", &data);
        assert_well_formed(&svg);
        assert_no_non_numbers(&svg);
        // One data polyline per series, plus the axes.
        assert_eq!(svg.matches("<polyline").count(), data.len() + 1);
        assert_eq!(svg.matches(r#"class="legend""#).count(), data.len());
        // Every team size is a tick label.
        for robots in ["2", "4", "6", "8", "10"] {
            assert!(svg.contains(&format!(">{robots}</text>")), "tick {robots}");
        }
        // Error bars: a vertical line and two caps for each point with sd > 0 (11 of 12 points).
        assert_eq!(svg.matches("<line").count() - svg.matches("stroke=\"#dddddd\"").count(), 5 + 3 * 11 + 3);
    }

    #[test]
    fn text_is_escaped() {
        let svg = line_plot_svg("a <map> & \"b\"", "x's", "y", &[series("BSA<CM> & co", &[(1.0, 2.0, 0.5), (2.0, 3.0, 0.5)])]);
        assert_well_formed(&svg);
        assert!(svg.contains("a &lt;map&gt; &amp; &quot;b&quot;"));
        assert!(svg.contains("BSA&lt;CM&gt; &amp; co"));
        assert!(svg.contains("x&apos;s"));
    }

    #[test]
    fn single_point_zero_range_and_empty_input_produce_no_nan() {
        let cases = [
            vec![series("one", &[(4.0, 100.0, 0.0)])],
            vec![series("flat", &[(2.0, 5.0, 0.0), (4.0, 5.0, 0.0), (6.0, 5.0, 0.0)])],
            vec![series("zero", &[(2.0, 0.0, 0.0), (4.0, 0.0, 0.0)])],
            vec![series("empty", &[])],
            vec![series("junk", &[(f64::NAN, 1.0, 1.0), (2.0, f64::INFINITY, 0.0), (3.0, 1.0, f64::NAN)])],
            vec![],
        ];
        for data in cases {
            let svg = line_plot_svg("t", "x", "y", &data);
            assert_well_formed(&svg);
            assert_no_non_numbers(&svg);
            assert_eq!(svg.matches("<polyline").count(), data.len() + 1);
        }
    }

    #[test]
    fn round_ticks_enclose_the_data() {
        let axis = Axis::for_values(&[12.3, 47.9]);
        assert_eq!(axis.ticks, vec![10.0, 20.0, 30.0, 40.0, 50.0]);
        assert_eq!((axis.low, axis.high, axis.decimals), (10.0, 50.0, 0));
        let small = Axis::for_values(&[0.11, 0.19]);
        assert_eq!(small.decimals, 2);
        assert!(small.low <= 0.11 && small.high >= 0.19);
        assert_eq!(Axis::for_values(&[-0.2, 0.2]).label(-1e-17), "0.0");
    }

    #[test]
    fn bar_chart_has_one_bar_per_value_and_skips_missing_ones() {
        let groups: Vec<String> = ["best", "random", "worst"].map(String::from).to_vec();
        let series: Vec<BarSeries> = vec![
            ("state".into(), vec![Some((10.0, 2.0)), Some((12.0, 0.0)), Some((20.0, 5.0))]),
            ("dk P_r=0.5".into(), vec![Some((30.0, 3.0)), None, Some((f64::NAN, 1.0))]),
        ];
        let svg = bar_chart_svg("Average of <Total_activations>", "Placement", "Total_activations", &groups, &series);
        assert_well_formed(&svg);
        assert_no_non_numbers(&svg);
        // Background + 4 bars + 2 legend swatches.
        assert_eq!(svg.matches("<rect").count(), 1 + 4 + 2);
        assert!(svg.contains("&lt;Total_activations&gt;"));
        for group in &groups {
            assert!(svg.contains(&format!(">{group}</text>")), "{group}");
        }
        // Error bars (a line and two caps) for the three bars with sd > 0.
        assert_eq!(svg.matches(r#"stroke="black"/>"#).count(), 3 * 3);
        let empty = bar_chart_svg("t", "x", "y", &[], &[]);
        assert_well_formed(&empty);
        assert_no_non_numbers(&empty);
    }

    #[test]
    fn trajectory_plot_draws_each_path_with_its_ends_and_the_circle() {
        let paths = vec![vec![(0.5, 0.0), (0.3, 0.4), (0.0, 0.5)], vec![(-0.5, 0.0)], vec![(f64::NAN, 1.0), (0.0, -0.5)]];
        let svg = trajectory_svg("state & dk", "converged", &paths, Some((0.0, 0.0, 0.5)), 0.035);
        assert_well_formed(&svg);
        assert_no_non_numbers(&svg);
        assert_eq!(svg.matches(r#"class="start""#).count(), 3);
        assert_eq!(svg.matches(r#"class="end""#).count(), 3);
        assert_eq!(svg.matches(r#"class="circle""#).count(), 1);
        assert!(svg.contains("state &amp; dk"));
        // Equal scale on both axes: the circle's 0.5 m radius is the paths' reach from the centre.
        let empty = trajectory_svg("t", "", &[], None, 0.0);
        assert_well_formed(&empty);
        assert_no_non_numbers(&empty);
    }

    fn row(map: &str, algorithm: &str, robots: u16, seed: u64, iterations: u64) -> RunRow {
        RunRow {
            map: map.to_owned(),
            algorithm: algorithm.to_owned(),
            robots,
            seed,
            completed: true,
            iterations,
            redundancy_pct: iterations as f64 / 10.0,
            largest_region_pct: [None; 3],
            failed: None,
        }
    }

    #[test]
    fn sweep_plots_gives_two_plots_per_map_named_after_it() {
        let mut incomplete = row("maps/office.map", "cac", 8, 1, 9999);
        incomplete.completed = false;
        let rows = vec![
            row("maps/office.map", "fast", 2, 1, 100),
            row("maps/office.map", "fast", 2, 2, 110),
            row("maps/office.map", "fast", 4, 1, 60),
            row("maps/office.map", "cac", 2, 1, 120),
            incomplete,
            row("free", "fast", 2, 1, 80),
            row("other/office.map", "fast", 2, 1, 90),
        ];
        let plots = sweep_plots(&rows);
        let names: Vec<&str> = plots.iter().map(|(name, _, _)| name.as_str()).collect();
        assert_eq!(
            names,
            [
                "office-iterations.svg",
                "office-redundancy.svg",
                "free-iterations.svg",
                "free-redundancy.svg",
                "office-2-iterations.svg",
                "office-2-redundancy.svg"
            ]
        );
        let office = &plots[0].1;
        assert_well_formed(office);
        assert_no_non_numbers(office);
        assert!(office.contains("Completion time measured in the office map"));
        assert_eq!(office.matches("<polyline").count(), 3);
        // The incomplete 8-robot run is not drawn at its iteration cap.
        assert!(!office.contains(">8</text>"));
        assert!(plots[1].1.contains("Percentage redundancy measured in the office map"));
    }

    #[test]
    fn points_average_completed_runs_per_team_size() {
        let rows = [row("m", "fast", 4, 1, 60), row("m", "fast", 2, 1, 100), row("m", "fast", 2, 2, 110)];
        let refs: Vec<&RunRow> = rows.iter().collect();
        let got = points(&refs, "fast", metric_iterations);
        assert_eq!(got.len(), 2);
        assert_eq!((got[0].0, got[0].1), (2.0, 105.0));
        assert!((got[0].2 - 50f64.sqrt()).abs() < 1e-12);
        assert_eq!(got[1], (4.0, 60.0, 0.0));
    }
}
