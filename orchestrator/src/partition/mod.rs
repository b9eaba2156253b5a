//! The partition mission (thesis chapter 6) in the orchestrator: its settings ([`config`]), its
//! metrics ([`metrics`]) and pictures ([`render`]), and the run: the floor plan is loaded, the
//! IO-free pipeline of `coord::partition::pipeline` is pumped one stage at a time (each stage
//! timed here, since `coord` reads no clock), and the artifacts are written.
//!
//! `simulate` computes steps 1-4 with the pipeline's fleet-wide functions; `run` has a live
//! fleet do them ([`live`]: a world-server and one robot-node per robot) and hands their
//! territories to the pipeline for steps 5-11. The robots' own code equals the fleet-wide
//! functions (sim-host's `partition_robots` tests), so both give the same parts for a seed.

pub mod config;
pub mod live;
pub mod metrics;
pub mod render;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use coord::partition::pipeline::{PartitionOutcome, Pipeline, PipelineParams, RobotStages};
use coord::partition::score::{rooms_cut, segmentation_scores, BalanceStats};
use coord::partition::Floor;
use world::terrain::{load_room_labels, RoomLabels};
use world::Terrain;

use crate::config::{ConfigFile, Overrides};
use config::PartitionResolved;
use metrics::{PartMetrics, PartitionMetrics, StageTime};

/// `orchestrator run|simulate --mission partition`: resolves, runs, writes the artifacts and
/// returns the exit code (0 on success).
/// `config` is the file being run, which the output directory must not hold
/// ([`crate::command_line::replace_out_dir`]). A live run's fleet part has the control socket,
/// and with `surface.view` the live view, which goes on to show each of steps 5-11 as it
/// completes and the final parts.
pub fn execute(
    live: bool,
    file: ConfigFile,
    base_dir: &Path,
    config: Option<&Path>,
    flags: &Overrides,
    default_out: &str,
    surface: &crate::control::SurfaceOptions,
) -> anyhow::Result<ExitCode> {
    let resolved = config::resolve(file, flags, base_dir, default_out)?;
    if live {
        live::refuse_unsupported(&resolved)?;
    }
    let plan = load_plan(&resolved)?;
    let resolved = PartitionResolved { ground_truth: plan.ground_truth.clone(), ..resolved };
    let floor = &plan.floor;
    if !flags.json {
        println!(
            "{} {} partitioning of {} ({}x{} cells at {} m) among {} robots, seed {}{}",
            if live { "running" } else { "simulating" },
            resolved.algorithm.name(),
            resolved.map,
            floor.width(),
            floor.height(),
            floor.cell_m(),
            resolved.robots,
            resolved.seed,
            if resolved.kills.is_empty() { String::new() } else { format!(", killing {}", resolved.kills.join(", ")) }
        );
    }
    // The run comes first: a request the pipeline refuses (too many robots, say) leaves no
    // output directory behind.
    let (outcome, metrics) = if live {
        crate::command_line::replace_out_dir(&resolved.out, config)?;
        let runtime =
            tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("starting the async runtime")?;
        // The fleet part's surface goes on serving (on the runtime's workers) while this thread
        // runs steps 5-11, each shown on the view as it completes, then the final parts.
        let opened = std::cell::OnceCell::<(crate::control::Surface, std::sync::Arc<std::sync::atomic::AtomicBool>)>::new();
        let result = run_pipeline(
            &resolved,
            &plan,
            "live",
            |pipeline| {
                let (stages, ms, surface) = runtime.block_on(live::run_robot_stages(&resolved, pipeline, flags.json, Some(surface)))?;
                if let Some(surface) = surface {
                    let _ = opened.set(surface);
                }
                Ok(Some((stages, ms)))
            },
            &|stage, ms| {
                let Some((surface, stop)) = opened.get() else { return Ok(()) };
                surface.tap().partition_stage(stage, ms);
                if stop.load(std::sync::atomic::Ordering::SeqCst) {
                    anyhow::bail!("stopped through the control socket (`orchestrator stop`) during steps 5-11, after {stage}");
                }
                Ok(())
            },
        );
        if let Some((mut surface, _)) = opened.into_inner() {
            let reason = match &result {
                Ok((outcome, metrics)) => {
                    let parts = metrics
                        .parts
                        .iter()
                        .map(|p| crate::view::partition::FinalPart { id: p.id, robot: p.robot, area_m2: p.area_m2 })
                        .collect();
                    surface.tap().partition_parts(&outcome.parts, parts);
                    "partition complete: the final parts are shown"
                }
                Err(_) => "steps 5-11 failed",
            };
            runtime.block_on(surface.finish(reason));
        }
        result?
    } else {
        simulate(&resolved, &plan)?
    };
    if !live {
        crate::command_line::replace_out_dir(&resolved.out, config)?;
    }
    crate::metrics::write_resolved(&resolved.out, &resolved)?;
    write_artifacts(&resolved.out, floor, &outcome, &metrics)?;
    if flags.json {
        println!("{}", serde_json::to_string(&metrics).context("serialising metrics")?);
    } else {
        println!("{}", metrics::summary(&metrics, &resolved.out));
    }
    Ok(ExitCode::SUCCESS)
}

/// A floor plan as a run uses it: the floor and, when there is one, its ground-truth rooms.
/// A sweep loads each plan once and shares it between its runs.
#[derive(Debug)]
pub struct Plan {
    /// The floor at the plan's own cell size.
    pub floor: Floor,
    /// The ground-truth room image, if any.
    pub ground_truth: Option<PathBuf>,
    /// Its rooms, read as ipa_room_segmentation's evaluator reads them, checked to be the
    /// floor's size.
    pub rooms: Option<RoomLabels>,
}

/// Loads the floor plan at its own resolution (a ROS map) or at `cell_m` metres per cell (a
/// Moving AI map), and its ground-truth rooms: the configured image, or
/// `<stem>_gt_segmentation.png` beside a ROS map when it exists.
pub fn load_plan(resolved: &PartitionResolved) -> anyhow::Result<Plan> {
    let path = if config::SHIPPED_PLANS.contains(&resolved.map.as_str()) {
        config::shipped_plan_dir().join(format!("{}.yaml", resolved.map))
    } else {
        PathBuf::from(&resolved.map)
    };
    let (terrain, cell_m, beside) = if world::terrain::is_ros_yaml(&path) {
        if resolved.cell_m.is_some() {
            anyhow::bail!("[partition] cell_m is for Moving AI maps; the ROS map {} has its own resolution", path.display());
        }
        let map = world::terrain::RosMap::load(&path).with_context(|| format!("loading map {}", resolved.map))?;
        let terrain = map.to_terrain(1).with_context(|| format!("loading map {}", resolved.map))?;
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let beside = path.with_file_name(format!("{stem}_gt_segmentation.png"));
        (terrain, map.yaml().resolution, beside.exists().then_some(beside))
    } else {
        let terrain = crate::maps::load(&resolved.map, None).with_context(|| format!("loading map {}", resolved.map))?;
        (terrain, resolved.cell_m.unwrap_or(1.0), None)
    };
    let floor = floor_of(&terrain, cell_m)?;
    let ground_truth = resolved.ground_truth.clone().or(beside);
    let rooms = match &ground_truth {
        Some(path) => {
            let rooms = load_room_labels(path).with_context(|| format!("loading ground-truth rooms {}", path.display()))?;
            if (rooms.height, rooms.width) != (floor.height(), floor.width()) {
                anyhow::bail!(
                    "ground-truth image {} is {}x{} pixels but the map is {}x{}",
                    path.display(),
                    rooms.width,
                    rooms.height,
                    floor.width(),
                    floor.height()
                );
            }
            Some(rooms)
        }
        None => None,
    };
    Ok(Plan { floor, ground_truth, rooms })
}

/// The terrain as a partition floor.
pub fn floor_of(terrain: &Terrain, cell_m: f64) -> anyhow::Result<Floor> {
    let size = terrain.size();
    let (h, w) = (usize::from(size.height), usize::from(size.width));
    let free = (0..h * w).map(|i| terrain.is_free(coord::Cell::new((i / w) as u16, (i % w) as u16))).collect();
    Ok(Floor::new(h, w, free, cell_m)?)
}

/// Runs the pipeline on `floor`, timing each stage, and computes the metrics. Sweeps call this
/// once per run.
pub fn simulate(resolved: &PartitionResolved, plan: &Plan) -> anyhow::Result<(PartitionOutcome, PartitionMetrics)> {
    run_pipeline(resolved, plan, "simulated", |_| Ok(None), &|_, _| Ok(()))
}

/// Runs the pipeline, with steps 1-4 from `robot_stages` when it returns them (a live fleet's
/// territories and its wall time in ms, reported as the stage `robots`), else computed here;
/// `on_stage` hears of each stage run here as it completes, with its time in ms, and ends the
/// run with its error (a `stop` through the control socket).
fn run_pipeline(
    resolved: &PartitionResolved,
    plan: &Plan,
    host: &str,
    robot_stages: impl FnOnce(&Pipeline) -> anyhow::Result<Option<(RobotStages, f64)>>,
    on_stage: &dyn Fn(&str, f64) -> anyhow::Result<()>,
) -> anyhow::Result<(PartitionOutcome, PartitionMetrics)> {
    let (floor, rooms) = (&plan.floor, plan.rooms.as_ref());
    let start = match resolved.start {
        Some([row, col]) if row < floor.height() && col < floor.width() => Some(floor.index(row, col)),
        Some([row, col]) => anyhow::bail!(
            "[partition] start = [{row}, {col}] is outside the map ({} rows, {} columns; start is [row, column] from 0)",
            floor.height(),
            floor.width()
        ),
        None => None,
    };
    let params = PipelineParams {
        start,
        dispersion: resolved.dispersion.clone(),
        segment: resolved.segment.clone(),
        ga: resolved.ga.clone(),
        darp: resolved.darp.clone(),
        deaths: resolved.kills.iter().map(|k| config::parse_kill(k)).collect::<Result<_, _>>()?,
    };
    let started = Instant::now();
    let mut pipeline = Pipeline::new(floor, resolved.algorithm, usize::from(resolved.robots), resolved.seed, params)?;
    let mut stage_ms = Vec::new();
    if let Some((stages, ms)) = robot_stages(&pipeline)? {
        pipeline.adopt_robot_stages(stages).context("taking the robots' territories")?;
        stage_ms.push(StageTime { stage: "robots".into(), ms });
    }
    loop {
        let before = Instant::now();
        let Some(stage) = pipeline.run_next_stage()? else { break };
        let ms = before.elapsed().as_secs_f64() * 1e3;
        on_stage(stage.name(), ms)?;
        stage_ms.push(StageTime { stage: stage.name().into(), ms });
    }
    let outcome = pipeline.finish()?;
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;

    let cell_area = floor.cell_area_m2();
    let part_areas: Vec<f64> = outcome.part_cells.iter().map(|&c| c as f64 * cell_area).collect();
    let (rooms, cut, scores) = match rooms {
        Some(rooms) => {
            let cut = rooms_cut(&outcome.parts, &rooms.labels).context("counting the rooms cut")?;
            let scores = segmentation_scores(&outcome.regions, &rooms.labels).context("scoring the simple regions")?;
            (Some(rooms.rooms), Some(cut), Some(scores))
        }
        None => (None, None, None),
    };
    let mut metrics = PartitionMetrics {
        mission: "partition".into(),
        algorithm: resolved.algorithm.name().into(),
        map: resolved.map.clone(),
        robots: resolved.robots,
        seed: resolved.seed,
        host: host.into(),
        cell_m: floor.cell_m(),
        free_m2: outcome.parts.iter().filter(|&&p| p > 0).count() as f64 * cell_area,
        unreachable_m2: outcome.unreachable_cells as f64 * cell_area,
        kills: resolved.kills.clone(),
        part_count: outcome.part_cells.len(),
        sd_m2: 0.0,
        cv: 0.0,
        max_area_m2: 0.0,
        min_area_m2: 0.0,
        max_minus_min_m2: 0.0,
        balancing_factor: 0.0,
        rooms_cut: cut,
        ground_truth_rooms: rooms,
        segmentation: scores,
        doors_cut: outcome.doors_cut,
        parts: (0..outcome.part_cells.len())
            .map(|p| PartMetrics {
                id: p as u32 + 1,
                robot: outcome.part_robot[p],
                area_m2: part_areas[p],
                regions: outcome.part_regions[p].clone(),
            })
            .collect(),
        region_areas_m2: outcome.region_cells.iter().map(|&c| c as f64 * cell_area).collect(),
        method: serde_json::to_value(&outcome.report).context("serialising the method's report")?,
        stage_ms,
        wall_ms,
    };
    metrics.set_balance(&BalanceStats::of(&part_areas).context("the parts' areas")?);
    Ok((outcome, metrics))
}

/// Writes metrics.json, parts.png, regions.png, partition.png and partition.svg.
pub fn write_artifacts(out: &Path, floor: &Floor, outcome: &PartitionOutcome, metrics: &PartitionMetrics) -> anyhow::Result<()> {
    crate::metrics::write_metrics(out, metrics)?;
    render::write_label_png(&out.join("parts.png"), floor.height(), floor.width(), &outcome.parts)?;
    render::write_label_png(&out.join("regions.png"), floor.height(), floor.width(), &outcome.regions)?;
    let robots: Vec<(usize, usize)> = outcome.robot_cells.iter().map(|&c| floor.row_col(c)).collect();
    let edges: Vec<(u32, u32, bool)> =
        outcome.boundaries.iter().map(|b| (b.a, b.b, b.kind == coord::partition::BoundaryKind::CriticalLine)).collect();
    let picture = render::Picture {
        height: floor.height(),
        width: floor.width(),
        free: floor.free_mask(),
        parts: &outcome.parts,
        regions: &outcome.regions,
        edges: &edges,
        robots: &robots,
    };
    render::write_partition_pictures(out, &picture)
}
