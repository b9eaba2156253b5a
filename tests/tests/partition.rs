//! `orchestrator simulate|run --mission partition` end to end (thesis chapter 6): the shipped
//! floor plans through the orchestrator binary, simulated and by a live fleet, checked from what a user gets, `parts.png`,
//! `regions.png` and `metrics.json`; and bad input, which must exit with code 2 and name the
//! problem without a panic.
//!
//! For speed the plans (0.05 m per pixel) are partitioned as copies downsampled here to 0.2 m per
//! pixel: a ROS map is read at its own resolution, so the copy is a new PGM and YAML in a temp dir.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

use coord::partition::Floor;
use fleet_tests::*;

const LIMIT: Duration = Duration::from_secs(120);

/// Metres per pixel of the downsampled copies, and the shipped plans' own resolution.
const CELL_M: f64 = 0.2;
const PLAN_M: f64 = 0.05;

/// A downsampled copy of a shipped plan: its YAML, a config for it, and the free mask it
/// encodes.
struct Plan {
    name: &'static str,
    yaml: PathBuf,
    /// `mission = "partition"` with DARP's budget cut to 200 updates: on these plans DARP seldom
    /// meets its tolerance, and its default 10000 updates take a minute or more per run.
    config: PathBuf,
    height: usize,
    width: usize,
    /// Row-major, row 0 the image's top row.
    free: Vec<bool>,
}

impl Plan {
    fn floor(&self) -> Floor {
        Floor::new(self.height, self.width, self.free.clone(), CELL_M).unwrap()
    }
}

/// Writes `name`'s plan downsampled to [`CELL_M`] into a fresh temp dir: a pixel of the copy is
/// free (254) only when all the plan's pixels under it are free by map_server's rule with the
/// plan's thresholds (occupancy `(255 - v) / 255 < 0.196`), and blocked (0) otherwise, partial
/// blocks along the bottom and right edges included.
fn downsampled_plan(name: &'static str) -> Plan {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/maps/partition");
    let yaml_text = std::fs::read_to_string(dir.join(format!("{name}.yaml"))).unwrap();
    assert!(yaml_text.contains("resolution: 0.05") && yaml_text.contains("free_thresh: 0.196") && yaml_text.contains("negate: 0"));
    let image = image::open(dir.join(format!("{name}.png"))).unwrap();
    assert!(!image.color().has_alpha() && !image.color().has_color(), "{name}.png is expected to be greyscale");
    let image = image.into_luma8();
    let (w, h) = (image.width() as usize, image.height() as usize);
    let k = (CELL_M / PLAN_M).round() as usize;
    let (height, width) = (h.div_ceil(k), w.div_ceil(k));
    let pixel_free = |r: usize, c: usize| (255.0 - f64::from(image.get_pixel(c as u32, r as u32).0[0])) / 255.0 < 0.196;
    let free: Vec<bool> = (0..height * width)
        .map(|i| {
            let (row, col) = (i / width, i % width);
            (row + 1) * k <= h && (col + 1) * k <= w && (row * k..(row + 1) * k).all(|r| (col * k..(col + 1) * k).all(|c| pixel_free(r, c)))
        })
        .collect();
    let out = fresh_out(&format!("plan-{name}"));
    std::fs::create_dir_all(&out).unwrap();
    let mut pgm = format!("P5\n{width} {height}\n255\n").into_bytes();
    pgm.extend(free.iter().map(|&f| if f { 254u8 } else { 0 }));
    std::fs::write(out.join(format!("{name}.pgm")), pgm).unwrap();
    let yaml = out.join(format!("{name}.yaml"));
    std::fs::write(
        &yaml,
        format!("image: {name}.pgm\nresolution: {CELL_M}\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"),
    )
    .unwrap();
    let config = out.join("partition.toml");
    std::fs::write(&config, "mission = \"partition\"\n[partition.darp]\nmax_iterations = 200\n").unwrap();
    Plan { name, yaml, config, height, width, free }
}

/// Runs a partition and returns its output directory, failing with stderr if it fails.
fn partition(plan: &Plan, algorithm: &str, robots: usize, seed: u64, extra: &[&str]) -> (PathBuf, serde_json::Value) {
    let out = fresh_out(&format!("{}-{algorithm}-{robots}", plan.name));
    let metrics = run_partition("simulate", plan, algorithm, robots, seed, extra, &out);
    (out, metrics)
}

/// `orchestrator VERB` (`simulate` or `run`) of a partition of `plan` into `out`, with `extra`
/// flags; its metrics, which must also be metrics.json's (the run must succeed).
fn run_partition(verb: &str, plan: &Plan, algorithm: &str, robots: usize, seed: u64, extra: &[&str], out: &Path) -> serde_json::Value {
    let robots_text = robots.to_string();
    let seed_text = seed.to_string();
    let mut args = vec![
        verb,
        plan.config.to_str().unwrap(),
        "--mission",
        "partition",
        "--algorithm",
        algorithm,
        "--map",
        plan.yaml.to_str().unwrap(),
        "--robots",
        &robots_text,
        "--seed",
        &seed_text,
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    let output = orchestrator(&args, LIMIT);
    assert!(output.status.success(), "{args:?} failed:\n{}", String::from_utf8_lossy(&output.stderr));
    let metrics = metrics_of(&output);
    let on_disk: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics, on_disk, "the --json line and metrics.json differ");
    metrics
}

/// A 16-bit label image as row-major labels, checked to be at the plan's size.
fn labels(plan: &Plan, path: &Path) -> Vec<u32> {
    let image = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(image.color(), image::ColorType::L16, "{} is not 16-bit greyscale", path.display());
    let image = image.into_luma16();
    assert_eq!((image.width() as usize, image.height() as usize), (plan.width, plan.height), "{}", path.display());
    image.as_raw().iter().map(|&v| u32::from(v)).collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

/// Everything `parts.png`, `regions.png` and `metrics.json` of a finished run must agree on.
fn check_run(plan: &Plan, out: &Path, metrics: &serde_json::Value, robots: usize, dead: &[usize]) {
    let what = format!("{} {} {robots} robots", plan.name, metrics["algorithm"]);
    let floor = plan.floor();
    let (component, unreachable) = floor.largest_component().unwrap();
    let parts = labels(plan, &out.join("parts.png"));
    let regions = labels(plan, &out.join("regions.png"));
    let n = robots - dead.len();
    let cell_area = CELL_M * CELL_M;

    // Every free pixel of the largest component in exactly one part, nothing else labelled.
    for i in 0..parts.len() {
        assert_eq!(parts[i] > 0, component.is_free(i), "{what}: pixel {i} has part {}", parts[i]);
        assert_eq!(regions[i] > 0, parts[i] > 0, "{what}: pixel {i}: regions.png and parts.png differ");
    }
    let counts: Vec<usize> = (1..=n as u32).map(|p| parts.iter().filter(|&&l| l == p).count()).collect();
    assert!(parts.iter().all(|&p| p as usize <= n), "{what}: a part label above {n}");
    let mut first_seen = Vec::new();
    for &p in &parts {
        if p > 0 && !first_seen.contains(&p) {
            first_seen.push(p);
        }
    }
    assert_eq!(first_seen, (1..=n as u32).collect::<Vec<_>>(), "{what}: parts not numbered 1..={n} by first pixel");
    for p in 1..=n as u32 {
        let first = parts.iter().position(|&l| l == p).unwrap();
        let reached = floor.distances_from(&[first], |i| parts[i] == p);
        assert!(parts.iter().enumerate().all(|(i, &l)| l != p || reached[i] != u32::MAX), "{what}: part {p} is not 4-connected");
    }

    // metrics.json against the image.
    assert_eq!(metrics["mission"], "partition");
    assert_eq!(metrics["robots"], robots);
    assert_eq!(metrics["part_count"], n, "{what}");
    assert!(close(metrics["cell_m"].as_f64().unwrap(), CELL_M));
    let total = component.free_count() as f64 * cell_area;
    assert!(close(metrics["free_m2"].as_f64().unwrap(), total), "{what}: free_m2 {} vs {total}", metrics["free_m2"]);
    assert!(close(metrics["unreachable_m2"].as_f64().unwrap(), unreachable as f64 * cell_area), "{what}: unreachable_m2");
    let listed = metrics["parts"].as_array().unwrap();
    assert_eq!(listed.len(), n);
    let mut robots_seen = Vec::new();
    for (p, part) in listed.iter().enumerate() {
        assert_eq!(part["id"], p + 1, "{what}: parts[{p}].id");
        let area = part["area_m2"].as_f64().unwrap();
        assert!(close(area, counts[p] as f64 * cell_area), "{what}: part {} is {area} m² but has {} pixels", p + 1, counts[p]);
        robots_seen.push(part["robot"].as_u64().unwrap() as usize);
        let in_image: BTreeSet<u64> = (0..parts.len()).filter(|&i| parts[i] == p as u32 + 1).map(|i| u64::from(regions[i])).collect();
        let in_metrics: BTreeSet<u64> = part["regions"].as_array().unwrap().iter().map(|r| r.as_u64().unwrap()).collect();
        assert_eq!(in_metrics, in_image, "{what}: part {}'s regions", p + 1);
    }
    robots_seen.sort_unstable();
    let survivors: Vec<usize> = (0..robots).filter(|r| !dead.contains(r)).collect();
    assert_eq!(robots_seen, survivors, "{what}: parts' robots");
    let max = counts.iter().copied().max().unwrap() as f64 * cell_area;
    let min = counts.iter().copied().min().unwrap() as f64 * cell_area;
    let factor = n as f64 * max / total;
    assert!(
        close(metrics["balancing_factor"].as_f64().unwrap(), factor),
        "{what}: balancing factor {} vs {factor}",
        metrics["balancing_factor"]
    );
    assert!(close(metrics["max_area_m2"].as_f64().unwrap(), max));
    assert!(close(metrics["min_area_m2"].as_f64().unwrap(), min));
    let region_areas = metrics["region_areas_m2"].as_array().unwrap();
    assert_eq!(region_areas.len() as u32, regions.iter().copied().max().unwrap(), "{what}: region count");
    for (r, area) in region_areas.iter().enumerate() {
        let pixels = regions.iter().filter(|&&l| l == r as u32 + 1).count();
        assert!(pixels > 0, "{what}: region {} is empty", r + 1);
        assert!(close(area.as_f64().unwrap(), pixels as f64 * cell_area), "{what}: region {} area", r + 1);
    }
    if metrics["algorithm"] == "mbcp" {
        for r in 1..=region_areas.len() as u32 {
            let holders: BTreeSet<u32> = (0..parts.len()).filter(|&i| regions[i] == r).map(|i| parts[i]).collect();
            assert_eq!(holders.len(), 1, "{what}: region {r} lies in parts {holders:?}");
        }
    }
    if metrics["algorithm"] == "darp" {
        assert!(metrics["method"]["darp_iterations"].as_u64().unwrap() <= 200, "{what}: the config's DARP budget was not used");
    }
    for artifact in ["partition.png", "partition.svg", "config.resolved.toml"] {
        assert!(out.join(artifact).is_file(), "{what}: no {artifact}");
    }
}

#[test]
fn every_shipped_plan_is_partitioned_by_every_method() {
    // mbcp, the thesis's method, with every team size from 2 to 10 on every plan; the baselines
    // with every team size once, spread over the three plans.
    for (offset, name) in ["hospital", "office", "banquet_hall"].into_iter().enumerate() {
        let plan = downsampled_plan(name);
        assert!(plan.free.iter().filter(|&&f| f).count() > 1000, "{name}: the downsampled copy lost its floor");
        for algorithm in ["mbcp", "kh", "darp"] {
            let teams: Vec<usize> = if algorithm == "mbcp" { (2..=10).collect() } else { (2 + offset..=10).step_by(3).collect() };
            for robots in teams {
                let (out, metrics) = partition(&plan, algorithm, robots, 1, &[]);
                check_run(&plan, &out, &metrics, robots, &[]);
                let _ = std::fs::remove_dir_all(&out);
            }
        }
        let _ = std::fs::remove_dir_all(plan.yaml.parent().unwrap());
    }
}

#[test]
fn the_same_seed_gives_the_same_parts_png() {
    let plan = downsampled_plan("office");
    for algorithm in ["mbcp", "kh", "darp"] {
        let (first, _) = partition(&plan, algorithm, 4, 9, &[]);
        let (second, _) = partition(&plan, algorithm, 4, 9, &[]);
        for image in ["parts.png", "regions.png"] {
            let (a, b) = (std::fs::read(first.join(image)).unwrap(), std::fs::read(second.join(image)).unwrap());
            assert!(a == b, "{algorithm}: {image} differs between two runs of seed 9");
        }
        let _ = std::fs::remove_dir_all(&first);
        let _ = std::fs::remove_dir_all(&second);
    }
    let _ = std::fs::remove_dir_all(plan.yaml.parent().unwrap());
}

#[test]
fn a_robot_killed_during_its_wall_walk_leaves_three_parts_of_four() {
    let plan = downsampled_plan("hospital");
    for algorithm in ["mbcp", "kh", "darp"] {
        let (out, metrics) = partition(&plan, algorithm, 4, 2, &["--kill", "1@walls"]);
        assert_eq!(metrics["kills"], serde_json::json!(["1@walls"]));
        check_run(&plan, &out, &metrics, 4, &[1]);
        let _ = std::fs::remove_dir_all(&out);
    }
    let _ = std::fs::remove_dir_all(plan.yaml.parent().unwrap());
}

/// Exit code 2, `needle` in stderr, no panic.
fn fails_with(args: &[&str], needle: &str) -> Output {
    let output = orchestrator(args, LIMIT);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{args:?}: expected exit code 2, stderr:\n{stderr}");
    assert!(!stderr.contains("panicked"), "{args:?} panicked:\n{stderr}");
    assert!(stderr.contains(needle), "{args:?}: expected {needle:?} in:\n{stderr}");
    output
}

const YAML: &str = "resolution: 0.2\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";

#[test]
fn bad_partition_input_exits_2_and_names_the_problem() {
    let dir = fresh_out("partition-bad");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("out");
    let simulate = |map: &Path, extra: &[&str], needle: &str| {
        let mut args = vec!["simulate", "--mission", "partition", "--map", map.to_str().unwrap(), "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        fails_with(&args, needle);
    };
    // A 4x3 map with 6 free pixels, 3 of them (the top row's) the largest component.
    let tiny = dir.join("tiny.yaml");
    std::fs::write(dir.join("tiny.pgm"), [b"P5\n4 3\n255\n".as_slice(), &[254, 254, 254, 0, 0, 0, 0, 0, 254, 0, 254, 254]].concat())
        .unwrap();
    std::fs::write(&tiny, format!("image: tiny.pgm\n{YAML}")).unwrap();

    let missing_image = dir.join("missing-image.yaml");
    std::fs::write(&missing_image, format!("image: nowhere.pgm\n{YAML}")).unwrap();
    simulate(&missing_image, &[], "nowhere.pgm");

    let malformed_yaml = dir.join("malformed.yaml");
    std::fs::write(&malformed_yaml, "image: [tiny.pgm\nresolution: : 0.2\n").unwrap();
    simulate(&malformed_yaml, &[], "malformed.yaml");
    let missing_key = dir.join("missing-key.yaml");
    std::fs::write(&missing_key, format!("image: tiny.pgm\n{}", YAML.replace("free_thresh: 0.196\n", ""))).unwrap();
    simulate(&missing_key, &[], "free_thresh");

    // Four pixels promised, three given.
    std::fs::write(dir.join("short.pgm"), b"P5\n2 2\n255\n\xfe\xfe\xfe").unwrap();
    let malformed_pgm = dir.join("short.yaml");
    std::fs::write(&malformed_pgm, format!("image: short.pgm\n{YAML}")).unwrap();
    simulate(&malformed_pgm, &[], "short.pgm");

    simulate(&tiny, &["--robots", "0"], "robots");
    // Only the largest component is shared: 4 robots do not fit its 3 pixels.
    simulate(&tiny, &["--robots", "4"], "only 3 free cells");
    simulate(&tiny, &["--algorithm", "voronoi-magic"], "voronoi-magic");
    simulate(&tiny, &["--robots", "3", "--kill", "1@lunch"], "1@lunch");
    simulate(&tiny, &["--robots", "3", "--kill", "7@walls"], "robot 7");
    // A Moving AI map's cell size does not apply to a ROS map.
    let with_cell = dir.join("cell.toml");
    std::fs::write(&with_cell, "mission = \"partition\"\nmap = \"tiny.yaml\"\n[partition]\ncell_m = 0.5\n").unwrap();
    fails_with(&["simulate", with_cell.to_str().unwrap(), "--out", out.to_str().unwrap()], "cell_m");
    // Row 1 of the tiny map is all wall.
    let on_wall = dir.join("on-wall.toml");
    std::fs::write(&on_wall, "mission = \"partition\"\nmap = \"tiny.yaml\"\nrobots = 2\n[partition]\nstart = [1, 0]\n").unwrap();
    fails_with(&["simulate", on_wall.to_str().unwrap(), "--out", out.to_str().unwrap()], "start");
    let off_map = dir.join("off-map.toml");
    std::fs::write(&off_map, "mission = \"partition\"\nmap = \"tiny.yaml\"\nrobots = 2\n[partition]\nstart = [0, 4]\n").unwrap();
    fails_with(&["simulate", off_map.to_str().unwrap(), "--out", out.to_str().unwrap()], "start = [0, 4] is outside the map");
    let unknown_key = dir.join("unknown.toml");
    std::fs::write(&unknown_key, "mission = \"partition\"\n[partition]\nstrat = [1, 1]\n").unwrap();
    fails_with(&["simulate", unknown_key.to_str().unwrap(), "--out", out.to_str().unwrap()], "strat");

    // The same tiny map is fine with a team that fits.
    let output = orchestrator(
        &[
            "simulate",
            "--mission",
            "partition",
            "--algorithm",
            "kh",
            "--map",
            tiny.to_str().unwrap(),
            "--robots",
            "2",
            "--out",
            out.to_str().unwrap(),
            "--json",
        ],
        LIMIT,
    );
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let metrics = metrics_of(&output);
    assert_eq!(metrics["part_count"], 2);
    assert!((metrics["unreachable_m2"].as_f64().unwrap() - 3.0 * CELL_M * CELL_M).abs() < 1e-9);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The live fleet (a world-server and one robot-node per robot) gives the same partition as the
/// simulated pipeline for the same seed, over both transports: byte-identical `parts.png` and
/// `regions.png`, the same walks, auctions and dispersion steps; and it leaves no process behind.
#[test]
fn a_live_partition_equals_the_simulated_one_on_both_transports() {
    let _fleet = fleet_lock();
    let plan = downsampled_plan("office");
    for algorithm in ["mbcp", "kh"] {
        let (simulated, expected) = partition(&plan, algorithm, 4, 5, &[]);
        for transport in ["iceoryx2", "tcp"] {
            let out = fresh_out(&format!("live-{algorithm}-{transport}"));
            let what = format!("{algorithm} over {transport}");
            let live = run_live(&plan, algorithm, transport, &[], &out);
            assert_same_partition(&live, &expected, &simulated, &out, &["parts.png", "regions.png"], &what);
            assert!(live["stage_ms"].as_array().unwrap().iter().any(|s| s["stage"] == "robots"));
            check_run(&plan, &out, &live, 4, &[]);
            assert_fleet_gone(&out);
            let _ = std::fs::remove_dir_all(&out);
        }
        let _ = std::fs::remove_dir_all(&simulated);
    }
    let _ = std::fs::remove_dir_all(plan.yaml.parent().unwrap());
}

/// A live partition of `plan`'s downsampled floor by 4 robots, seed 5, over `transport` at a
/// speed-up of 5000, with `extra` flags; its metrics (the run must succeed on the live host).
fn run_live(plan: &Plan, algorithm: &str, transport: &str, extra: &[&str], out: &Path) -> serde_json::Value {
    let mut flags = vec!["--transport", transport, "--speedup", "5000"];
    flags.extend_from_slice(extra);
    let live = run_partition("run", plan, algorithm, 4, 5, &flags, out);
    assert_eq!(live["host"], "live");
    live
}

/// The live run gave the simulated run's partition: the same `images`, byte for byte, and the
/// same walks, auctions, dispersion steps and parts.
fn assert_same_partition(
    live: &serde_json::Value,
    expected: &serde_json::Value,
    simulated: &Path,
    out: &Path,
    images: &[&str],
    what: &str,
) {
    for image in images {
        let (a, b) = (std::fs::read(simulated.join(image)).unwrap(), std::fs::read(out.join(image)).unwrap());
        assert!(a == b, "{what}: {image} differs from the simulated run's");
    }
    for key in ["walked_cells", "auctions", "dispersion_steps"] {
        assert_eq!(live["method"][key], expected["method"][key], "{what}: {key}");
    }
    assert_eq!(live["parts"], expected["parts"], "{what}");
}

/// Robots killed in a live run, one at each moment (`dispersion`, `walls`, `auction`): the
/// survivors finish with one part fewer, connected, disjoint and covering the floor, and the
/// partition is the simulated run's for the same kill (byte-identical `parts.png`, the same walks
/// and auctions); the killed process and the rest of the fleet are gone afterwards.
#[test]
fn a_live_partition_with_a_robot_killed_equals_the_simulated_one() {
    let _fleet = fleet_lock();
    let plan = downsampled_plan("office");
    for (algorithm, kill, victim, transport) in
        [("mbcp", "0@dispersion", 0, "iceoryx2"), ("kh", "2@walls", 2, "tcp"), ("mbcp", "1@auction", 1, "tcp")]
    {
        let (simulated, expected) = partition(&plan, algorithm, 4, 5, &["--kill", kill]);
        assert_eq!(expected["part_count"], 3, "{algorithm} {kill}: the simulated kill did not happen");
        let out = fresh_out(&format!("live-kill-{algorithm}-{transport}"));
        let live = run_live(&plan, algorithm, transport, &["--kill", kill], &out);
        assert_eq!(live["kills"], serde_json::json!([kill]));
        assert_same_partition(&live, &expected, &simulated, &out, &["parts.png"], &format!("{algorithm} {kill} over {transport}"));
        check_run(&plan, &out, &live, 4, &[victim]);
        assert_fleet_gone(&out);
        let _ = std::fs::remove_dir_all(&out);
        let _ = std::fs::remove_dir_all(&simulated);
    }
    let _ = std::fs::remove_dir_all(plan.yaml.parent().unwrap());
}

#[test]
fn what_a_live_partition_cannot_do_is_refused_before_anything_starts() {
    let out = fresh_out("partition-live");
    let out_text = out.to_str().unwrap();
    fails_with(&["run", "--mission", "partition", "--robots", "3", "--kill", "1@lunch", "--out", out_text], "1@lunch");
    fails_with(&["run", "--mission", "partition", "--algorithm", "darp", "--out", out_text], "darp has no robot behaviour");
    assert!(!out.join("fleet.json").exists(), "a refused live run started a fleet in {}", out.display());
    let _ = std::fs::remove_dir_all(&out);
}
