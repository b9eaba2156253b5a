//! `orchestrator replay DIR [--speed X] [--view-addr ADDR] [--stay]`: a finished coverage,
//! formation or live partition run's `trace.jsonl` streamed again to the live view's page, with
//! pause, resume and seek.
//!
//! Nothing here draws or serves: the replay folds the trace's records into the same picture the
//! live run folds them into ([`ViewState`] for coverage, [`FormationPicture`] for formation, the
//! lines' world seconds as its stamps; [`PartitionPicture`] for partition, its robots' events
//! and then, after the last of them, each central step at its recorded time (metrics.json's
//! `stage_ms`) and the final parts (metrics.json's `parts`, `parts.png`'s cells)), at the pace of
//! their stamps times `--speed`, and
//! the same control surface ([`Surface`]: the control socket with `DIR/control.json`, and the
//! view server) serves it. The page's buttons and the command-line verbs (`orchestrator status |
//! pause | resume | seek | stop DIR`) reach this loop through the same control path
//! ([`crate::control::Handle::execute`], a bounded queue of [`Command`]s) as a
//! live run's reach its follow loop; here `pause` and `resume` stop and restart the replay's
//! clock, `seek` rebuilds the picture from the trace's start up to the iteration asked for (for a
//! formation run: the activations begun; for a partition run: the lines shown; the page's
//! streams start over from a fresh `init`),
//! `kill` is refused (a replay has no
//! processes) and `stop` ends the replay. A simulated run's trace replays as well as a live
//! one's (its stamps are virtual milliseconds).
//!
//! Input, checked before anything is served, each a [`ReplayError`] (exit 2): the directory must
//! hold a coverage or formation run's `config.resolved.toml` and a full `trace.jsonl` (a run with
//! `--trace none` wrote none; `--trace events` has no moves or positions to replay), every line
//! of which must parse; a partition run must be a live one (a simulated partition run computes
//! steps 1-4 centrally and writes no trace) with its metrics.json and `parts.png`. A partition
//! trace does not record kills, so a partition replay does not mark killed robots.
//! The replay ends by itself once it has shown the last record, unless `--stay` keeps it serving
//! (to seek back), and on `stop`, Ctrl-C or SIGTERM.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use coord::grid::Cell;
use coord::trace::TraceRecord;

use coord::partition::robot::PartitionEvent;

use super::formation::FormationPicture;
use super::partition::{FinalPart, PartitionPicture};
use super::picture::Picture;
use super::state::{ReplayInfo, ReplayPosition, ViewState};
use crate::control::{Command, FleetStatus, Handle, PauseAnswer, Surface, SurfaceOptions};
use crate::formation::config::FormationResolved;
use crate::formation::metrics::FormationTraceLine;
use crate::partition::config::PartitionResolved;

/// How often the replay folds in the records that fell due.
const STEP_EVERY: Duration = Duration::from_millis(20);

/// `orchestrator replay`'s flags.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayFlags {
    /// The finished run's output directory (with config.resolved.toml and a full trace.jsonl).
    pub dir: PathBuf,
    /// Trace milliseconds per wall millisecond (2: twice as fast as the run went).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// The view's address; loopback only (default 127.0.0.1:0, an ephemeral port).
    #[arg(long, value_name = "ADDR")]
    pub view_addr: Option<SocketAddr>,
    /// Keep serving after the last record has been shown (to seek back) until `orchestrator
    /// stop DIR`, Ctrl-C or SIGTERM; without it the replay ends with the recording.
    #[arg(long)]
    pub stay: bool,
}

/// Why a directory cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// No `config.resolved.toml`: not a run's output directory.
    #[error("{0} is not a run's output directory (no config.resolved.toml)")]
    NotARun(PathBuf),
    /// The config does not say what the replay needs.
    #[error("{path}: {why}")]
    BadConfig {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// A mission replay does not know.
    #[error("replay shows coverage, formation and partition runs, and {dir} holds a {mission} run")]
    NotReplayable {
        /// The directory.
        dir: PathBuf,
        /// Its mission.
        mission: String,
    },
    /// The run was made with `--trace none`.
    #[error("{0} was run with --trace none and has no trace.jsonl to replay; run it again with the default --trace full")]
    TraceNone(PathBuf),
    /// The run was made with `--trace events`: no per-step records.
    #[error(
        "{0} was run with --trace events, whose trace.jsonl holds no moves or positions to replay; run it again with the default --trace full"
    )]
    TraceEvents(PathBuf),
    /// No trace file.
    #[error("no trace to replay: {0} does not exist")]
    NoTrace(PathBuf),
    /// A simulated partition run: its steps 1-4 were computed centrally, with no trace.
    #[error(
        "{0} holds a simulated partition run, which writes no trace.jsonl (steps 1-4 are computed centrally); replay a live one (`orchestrator run --mission partition`)"
    )]
    PartitionWithoutTrace(PathBuf),
    /// A partition run's result files are missing or unreadable.
    #[error("{path}: {why}")]
    PartitionResult {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// A line that is not a trace record.
    #[error("{path} line {line} is not a trace record: {why}")]
    BadTrace {
        /// The file.
        path: PathBuf,
        /// The line number, from 1.
        line: usize,
        /// The parser's message.
        why: String,
    },
    /// The run is still going, or is being replayed.
    #[error(
        "the run in {0} is still going or being replayed (control.json names a live process): watch a live run with --view, replay it once it has ended"
    )]
    StillRunning(PathBuf),
    /// A speed that is not a positive number.
    #[error("--speed {0} is not a positive number")]
    BadSpeed(f64),
}

/// The lines of a run's `trace.jsonl`, in file order, of the mission's type.
#[derive(Debug)]
pub enum Lines {
    /// A coverage run's records.
    Coverage(Vec<TraceRecord>),
    /// A formation run's lines.
    Formation(Vec<FormationTraceLine>),
    /// A live partition run's robot events, then its central steps and parts.
    Partition(Vec<PartitionLine>),
}

/// One line of a partition replay.
#[derive(Debug, Clone)]
pub enum PartitionLine {
    /// A line of `trace.jsonl`: robot `robot`'s event at `t_ms`.
    Robot {
        /// Milliseconds since the robots were started.
        t_ms: f64,
        /// The robot.
        robot: u16,
        /// Its event.
        event: PartitionEvent,
    },
    /// A central step, as metrics.json's `stage_ms` times it.
    Stage {
        /// When it completed: after the last robot event and the steps before it.
        t_ms: f64,
        /// The step's name.
        stage: String,
        /// Its time, ms.
        ms: f64,
    },
    /// The final parts: `parts.png`'s cells and metrics.json's `parts`.
    Parts {
        /// After the last step.
        t_ms: f64,
        /// Each cell's part.
        labels: Vec<u32>,
        /// Each part's robot and area.
        parts: Vec<FinalPart>,
    },
}

impl PartitionLine {
    fn t_ms(&self) -> f64 {
        match self {
            PartitionLine::Robot { t_ms, .. } | PartitionLine::Stage { t_ms, .. } | PartitionLine::Parts { t_ms, .. } => *t_ms,
        }
    }
}

/// A line of a live partition run's `trace.jsonl`, as its follow loop writes it.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PartitionTraceLine {
    t_ms: f64,
    robot: u16,
    event: PartitionEvent,
}

impl Lines {
    fn len(&self) -> usize {
        match self {
            Lines::Coverage(records) => records.len(),
            Lines::Formation(lines) => lines.len(),
            Lines::Partition(lines) => lines.len(),
        }
    }

    /// Line `i`'s stamp in trace milliseconds (a formation line's world seconds, in ms).
    fn stamp_ms(&self, i: usize) -> Option<f64> {
        match self {
            Lines::Coverage(records) => records.get(i).map(|r| r.t_ms as f64),
            Lines::Formation(lines) => lines.get(i).map(|l| formation_t_s(l) * 1000.0),
            Lines::Partition(lines) => lines.get(i).map(PartitionLine::t_ms),
        }
    }

    /// Folds line `i` into `picture`.
    fn fold(&self, i: usize, picture: &mut Picture) {
        match self {
            Lines::Coverage(records) => {
                if let Some(record) = records.get(i) {
                    picture.record(record);
                }
            }
            Lines::Formation(lines) => {
                if let Some(line) = lines.get(i) {
                    picture.record_formation(line);
                }
            }
            Lines::Partition(lines) => {
                let (Some(line), Some(picture)) = (lines.get(i), picture.partition_mut()) else { return };
                match line {
                    PartitionLine::Robot { t_ms, robot, event } => picture.record(*t_ms as u64, *robot, event),
                    PartitionLine::Stage { stage, ms, .. } => picture.stage_done(stage, *ms),
                    PartitionLine::Parts { labels, parts, .. } => picture.parts_done(labels, parts.clone()),
                }
            }
        }
    }
}

/// A formation line's world time.
fn formation_t_s(line: &FormationTraceLine) -> f64 {
    match line {
        FormationTraceLine::ActivationStarted { t_s, .. }
        | FormationTraceLine::ActivationEnded { t_s, .. }
        | FormationTraceLine::Killed { t_s, .. }
        | FormationTraceLine::PeerDead { t_s, .. }
        | FormationTraceLine::Removed { t_s, .. }
        | FormationTraceLine::Positions { t_s, .. } => *t_s,
    }
}

/// A run, read for replay.
#[derive(Debug)]
pub struct Recorded {
    /// The picture before the first line.
    pub initial: Picture,
    /// Every line of `trace.jsonl`, in file order.
    pub lines: Lines,
    /// The map as the config names it (`formation floor` for a formation run).
    pub map: String,
}

/// Reads `dir` for replay at `speed`.
pub fn load(dir: &Path, speed: f64) -> Result<Recorded, ReplayError> {
    if !(speed.is_finite() && speed > 0.0) {
        return Err(ReplayError::BadSpeed(speed));
    }
    let config_path = dir.join("config.resolved.toml");
    let text = std::fs::read_to_string(&config_path).map_err(|_| ReplayError::NotARun(dir.to_path_buf()))?;
    let bad = |why: String| ReplayError::BadConfig { path: config_path.clone(), why };
    let config: toml::Table = text.parse().map_err(|e: toml::de::Error| bad(e.message().to_owned()))?;
    let mission = config.get("mission").and_then(|v| v.as_str()).unwrap_or("coverage");
    if !matches!(mission, "coverage" | "formation" | "partition") {
        return Err(ReplayError::NotReplayable { dir: dir.to_path_buf(), mission: mission.to_owned() });
    }
    match config.get("trace").and_then(|v| v.as_str()) {
        Some("none") => return Err(ReplayError::TraceNone(dir.to_path_buf())),
        Some("events") => return Err(ReplayError::TraceEvents(dir.to_path_buf())),
        _ => {}
    }
    if control_file_is_live(dir) {
        return Err(ReplayError::StillRunning(dir.to_path_buf()));
    }
    if mission == "formation" {
        return load_formation(dir, &text, speed);
    }
    if mission == "partition" {
        return load_partition(dir, &text, speed);
    }
    let algorithm = config.get("algorithm").and_then(|v| v.as_str()).ok_or_else(|| bad("no algorithm".into()))?.to_owned();
    let map = config.get("map").and_then(|v| v.as_str()).ok_or_else(|| bad("no map".into()))?.to_owned();
    let cell_size = config.get("cell_size").and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)));
    let starts: Vec<Cell> = config
        .get("starts")
        .and_then(|v| v.as_array())
        .ok_or_else(|| bad("no starts".into()))?
        .iter()
        .map(|pair| {
            let pair = pair.as_array().filter(|p| p.len() == 2)?;
            let row = u16::try_from(pair[0].as_integer()?).ok()?;
            let col = u16::try_from(pair[1].as_integer()?).ok()?;
            Some(Cell::new(row, col))
        })
        .collect::<Option<_>>()
        .ok_or_else(|| bad("starts is not a list of [row, col]".into()))?;
    // A live run keeps the map it used; a simulated one names a shipped map or a file.
    let kept = dir.join("map.map");
    let terrain = if kept.is_file() {
        world::terrain::Terrain::load(&kept).map_err(|e| bad(format!("the run's map {}: {e}", kept.display())))?
    } else {
        crate::maps::load(&map, cell_size).map_err(|e| bad(format!("map {map}: {e}")))?
    };
    let free_cells = world::World::new(terrain.clone(), &starts)
        .map(|w| w.ground_truth().free_cells as u64)
        .map_err(|e| bad(format!("the start cells do not fit the map: {e}")))?
        .max(1);

    let records: Vec<TraceRecord> = read_lines(dir)?;

    let size = terrain.size();
    let blocked: Vec<bool> = (0..size.cell_count()).map(|i| !terrain.is_free(size.cell_at(i))).collect();
    let fast = algorithm == "fast";
    let frame = crate::artefacts::export::recorded_frame(dir, &map, cell_size);
    let mut initial = ViewState::new(algorithm, size, &blocked, free_cells, &starts, fast).in_frame(frame);
    let mut whole = initial.clone();
    for record in &records {
        whole.record(record);
    }
    let end_ms = records.iter().map(|r| r.t_ms).max().unwrap_or(0);
    initial.set_replay(ReplayInfo { last_iteration: whole.iteration(), end_ms, speed });
    Ok(Recorded { initial: Picture::Coverage(initial), lines: Lines::Coverage(records), map })
}

/// Every line of `dir/trace.jsonl` as a `T`, or the first that is not one.
fn read_lines<T: serde::de::DeserializeOwned>(dir: &Path) -> Result<Vec<T>, ReplayError> {
    let trace_path = dir.join("trace.jsonl");
    let text = std::fs::read_to_string(&trace_path).map_err(|_| ReplayError::NoTrace(trace_path.clone()))?;
    text.lines()
        .enumerate()
        .filter(|(_, line)| !line.trim().is_empty())
        .map(|(i, line)| {
            serde_json::from_str::<T>(line).map_err(|e| ReplayError::BadTrace { path: trace_path.clone(), line: i + 1, why: e.to_string() })
        })
        .collect()
}

/// A live partition run (`config` its resolved config's text): its floor, its robots' events,
/// then its central steps and parts as the run recorded them.
fn load_partition(dir: &Path, config: &str, speed: f64) -> Result<Recorded, ReplayError> {
    let config_path = dir.join("config.resolved.toml");
    let resolved: PartitionResolved =
        toml::from_str(config).map_err(|e| ReplayError::BadConfig { path: config_path.clone(), why: e.message().to_owned() })?;
    if !dir.join("trace.jsonl").is_file() {
        return Err(ReplayError::PartitionWithoutTrace(dir.to_path_buf()));
    }
    let plan = crate::partition::load_plan(&resolved).map_err(|e| ReplayError::BadConfig { path: config_path, why: format!("{e:#}") })?;
    let floor = &plan.floor;
    let trace: Vec<PartitionTraceLine> = read_lines(dir)?;
    let metrics_path = dir.join("metrics.json");
    let result = |why: String| ReplayError::PartitionResult { path: metrics_path.clone(), why };
    let metrics: crate::partition::metrics::PartitionMetrics = std::fs::read_to_string(&metrics_path)
        .map_err(|e| result(e.to_string()))
        .and_then(|text| serde_json::from_str(&text).map_err(|e| result(e.to_string())))?;
    let parts_path = dir.join("parts.png");
    let labels = crate::partition::render::read_label_png(&parts_path, floor.height(), floor.width())
        .map_err(|e| ReplayError::PartitionResult { path: parts_path.clone(), why: format!("{e:#}") })?;
    let mut t_ms = trace.iter().map(|l| l.t_ms).fold(0.0, f64::max);
    let mut lines: Vec<PartitionLine> =
        trace.into_iter().map(|l| PartitionLine::Robot { t_ms: l.t_ms, robot: l.robot, event: l.event }).collect();
    for stage in metrics.stage_ms.iter().filter(|s| s.stage != "robots") {
        t_ms += stage.ms.max(0.0);
        lines.push(PartitionLine::Stage { t_ms, stage: stage.stage.clone(), ms: stage.ms });
    }
    let parts = metrics.parts.iter().map(|p| FinalPart { id: p.id, robot: p.robot, area_m2: p.area_m2 }).collect();
    lines.push(PartitionLine::Parts { t_ms, labels, parts });
    let mut initial = PartitionPicture::new(
        resolved.algorithm.name().to_owned(),
        floor.height(),
        floor.width(),
        |i| floor.is_free(i),
        resolved.robots,
        floor.cell_m(),
    );
    initial.set_replay(ReplayInfo { last_iteration: lines.len() as u64, end_ms: t_ms as u64, speed });
    Ok(Recorded { initial: Picture::Partition(initial), lines: Lines::Partition(lines), map: resolved.map.clone() })
}

/// A formation run (`config` its resolved config's text): the robots at their starts, then
/// its trace lines at their world seconds.
fn load_formation(dir: &Path, config: &str, speed: f64) -> Result<Recorded, ReplayError> {
    let resolved: FormationResolved = toml::from_str(config)
        .map_err(|e| ReplayError::BadConfig { path: dir.join("config.resolved.toml"), why: e.message().to_owned() })?;
    let lines: Vec<FormationTraceLine> = read_lines(dir)?;
    let mut initial = FormationPicture::new(resolved.algorithm, &resolved.starts(), resolved.tolerance);
    let activations = lines.iter().filter(|l| matches!(l, FormationTraceLine::ActivationStarted { .. })).count() as u64;
    let end_ms = lines.iter().map(|l| formation_t_s(l) * 1000.0).fold(0.0, f64::max) as u64;
    initial.set_replay(ReplayInfo { last_iteration: activations, end_ms, speed });
    Ok(Recorded { initial: Picture::Formation(initial), lines: Lines::Formation(lines), map: "formation floor".to_owned() })
}

/// Whether `dir/control.json` names a process that is still there (a live run, or another
/// replay); a file left by a SIGKILLed process is stale and is replaced.
fn control_file_is_live(dir: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(dir.join(crate::control::CONTROL_FILE)) else { return false };
    match serde_json::from_str::<crate::control::ControlFile>(&text) {
        Ok(file) => Path::new(&format!("/proc/{}", file.pid)).exists(),
        // Half a file, or not one: treat it as in use rather than overwrite what we do not know.
        Err(_) => true,
    }
}

/// The replay's clock and place in the trace.
#[derive(Debug)]
struct Player {
    recorded: Recorded,
    /// The next record to fold in.
    next: usize,
    /// The trace time shown.
    position_ms: f64,
    speed: f64,
    playing: bool,
}

impl Player {
    fn position(&self) -> ReplayPosition {
        ReplayPosition { t_ms: self.position_ms as u64, finished: self.next >= self.recorded.lines.len() }
    }

    /// Advances the clock by `wall` (if playing) and folds in every line that fell due.
    fn advance(&mut self, handle: &Handle, wall: Duration) {
        if !self.playing {
            return;
        }
        self.position_ms += wall.as_secs_f64() * 1000.0 * self.speed;
        let lines = &self.recorded.lines;
        let mut state = handle.state().lock();
        while let Some(stamp) = lines.stamp_ms(self.next) {
            if stamp > self.position_ms {
                break;
            }
            lines.fold(self.next, &mut state);
            self.next += 1;
        }
        if self.next >= lines.len() {
            self.position_ms = self.position_ms.min(lines.len().checked_sub(1).and_then(|i| lines.stamp_ms(i)).unwrap_or(0.0));
        }
        state.set_position(self.position());
    }

    /// Rebuilds the picture at the first line at which the seek position (coverage: the
    /// iteration; formation: the activations begun) reaches `to` (the end of the trace if it
    /// never does); returns the position shown.
    fn seek(&mut self, handle: &Handle, to: u64) -> u64 {
        let lines = &self.recorded.lines;
        let mut state = self.recorded.initial.clone();
        let mut next = 0;
        while next < lines.len() {
            if state.replay_steps() >= to {
                break;
            }
            lines.fold(next, &mut state);
            next += 1;
        }
        self.next = next;
        self.position_ms = next.checked_sub(1).and_then(|i| lines.stamp_ms(i)).unwrap_or(0.0);
        state.set_position(self.position());
        let shown = state.replay_steps();
        handle.state().lock().replace_with(state);
        shown
    }

    /// Answers one command of the page; `false` to end the replay.
    fn answer(&mut self, handle: &Handle, command: Command) -> bool {
        // Pause and resume answer the seek position (coverage: the iteration; formation: the
        // activations begun); status has a coverage run's iteration (a formation's is 0).
        let (iteration, steps, alive) = {
            let state = handle.state().lock();
            (state.iteration(), state.replay_steps(), state.alive())
        };
        match command {
            Command::Status(reply) => {
                let status = FleetStatus { paused: !self.playing, replay: true, ..FleetStatus::of_processes(iteration, alive, Vec::new()) };
                let _ = reply.send(status);
            }
            Command::Kill { reply, .. } => {
                let _ = reply.send(Err("a replay has no processes to kill".into()));
            }
            Command::Restart { reply, .. } => {
                let _ = reply.send(Err(crate::control::RESTART_LIVE_COVERAGE_ONLY.into()));
            }
            Command::Pause(reply) => {
                let answer = if self.playing {
                    self.playing = false;
                    Ok(PauseAnswer { iteration: steps, paused_ms: None })
                } else {
                    Err("the replay is paused already".into())
                };
                let _ = reply.send(answer);
            }
            Command::Resume(reply) => {
                let answer = if self.playing {
                    Err("the replay is not paused".into())
                } else {
                    self.playing = true;
                    Ok(PauseAnswer { iteration: steps, paused_ms: None })
                };
                let _ = reply.send(answer);
            }
            Command::Seek { iteration, reply } => {
                let shown = self.seek(handle, iteration);
                let _ = reply.send(Ok(PauseAnswer { iteration: shown, paused_ms: None }));
            }
            Command::Stop(reply) => {
                let _ = reply.send(());
                return false;
            }
        }
        true
    }
}

/// Runs `orchestrator replay`.
pub fn execute(flags: &ReplayFlags) -> anyhow::Result<ExitCode> {
    let recorded = load(&flags.dir, flags.speed)?;
    let addr = crate::view::ViewFlags { view: true, view_addr: flags.view_addr }.address()?.context("the view's address")?;
    let runtime =
        tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("starting the async runtime")?;
    runtime.block_on(serve(recorded, flags, addr))?;
    Ok(ExitCode::SUCCESS)
}

async fn serve(recorded: Recorded, flags: &ReplayFlags, addr: SocketAddr) -> anyhow::Result<()> {
    let options = SurfaceOptions { view: Some(addr) };
    let mut surface = Surface::open(&flags.dir, &options, recorded.initial.clone(), &recorded.map).await?;
    let url = surface.view_url().unwrap_or_default().to_owned();
    println!("replaying {} records of {} at {}x: {url}", recorded.lines.len(), flags.dir.display(), flags.speed);
    let handle = surface.handle().clone();
    let mut player = Player { recorded, next: 0, position_ms: 0.0, speed: flags.speed, playing: true };
    let mut ticks = tokio::time::interval(STEP_EVERY);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut last = tokio::time::Instant::now();
    let mut terminate =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("installing the SIGTERM handler")?;
    let mut commands = Some(&mut surface);
    let reason = loop {
        tokio::select! {
            _ = ticks.tick() => {
                let now = tokio::time::Instant::now();
                player.advance(&handle, now - last);
                last = now;
                if player.position().finished && !flags.stay {
                    break "replay finished";
                }
            }
            command = crate::control::next_command(&mut commands) => {
                if !player.answer(&handle, command) {
                    break "replay stopped";
                }
            }
            _ = tokio::signal::ctrl_c() => break "replay stopped",
            _ = terminate.recv() => break "replay stopped",
        }
    };
    surface.finish(reason).await;
    println!("{reason}");
    // Dropping the surface removes control.json and view.url.
    drop(surface);
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use coord::coverage::Rank;
    use coord::grid::GridSize;
    use coord::trace::{HostEvent, TraceEvent};

    use super::*;
    use crate::view::state::Cursor;

    fn moved(t_ms: u64, to: u16, round: u64) -> TraceRecord {
        TraceRecord {
            t_ms,
            rank: Some(Rank(0)),
            event: TraceEvent::Host(HostEvent::Moved { from: Cell::new(0, to - 1), to: Cell::new(0, to), round, redundant: false }),
        }
    }

    fn player(speed: f64) -> (Player, Handle) {
        let size = GridSize { height: 1, width: 6 };
        let initial = ViewState::new("fast".into(), size, &[false; 6], 6, &[Cell::new(0, 0)], true);
        let records = (1..=5).map(|i| moved(10 * i, i as u16, i)).collect();
        let recorded = Recorded { initial: Picture::Coverage(initial.clone()), lines: Lines::Coverage(records), map: "test".into() };
        let (handle, _commands) = Handle::new(Picture::Coverage(initial), "test");
        (Player { recorded, next: 0, position_ms: 0.0, speed, playing: true }, handle)
    }

    #[test]
    fn the_replay_folds_records_at_their_stamps_times_the_speed() {
        let (mut player, handle) = player(2.0);
        player.advance(&handle, Duration::from_millis(10));
        assert_eq!(handle.state().lock().iteration(), 2, "20 trace ms in 10 wall ms at 2x");
        player.playing = false;
        player.advance(&handle, Duration::from_secs(1));
        assert_eq!(handle.state().lock().iteration(), 2, "a paused replay stands still");
        player.playing = true;
        player.advance(&handle, Duration::from_secs(1));
        assert_eq!(handle.state().lock().iteration(), 5);
        assert!(player.position().finished);
    }

    #[test]
    fn a_formation_replay_plays_world_seconds_and_seeks_by_activations() {
        use coord::formation::convergence::Tolerance;
        use coord::formation::geometry::Point;
        use coord::formation::node::FormationAlgorithm;
        let starts: Vec<_> =
            [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)].iter().enumerate().map(|(i, (x, y))| (Rank(i as u16), Point::new(*x, *y))).collect();
        let mut initial = FormationPicture::new(FormationAlgorithm::Dk, &starts, Tolerance::default());
        initial.set_replay(ReplayInfo { last_iteration: 3, end_ms: 3000, speed: 1.0 });
        let lines: Vec<FormationTraceLine> =
            (1..=3u16).map(|i| FormationTraceLine::ActivationStarted { t_s: f64::from(i), robot: i - 1, wall_us: None }).collect();
        let recorded =
            Recorded { initial: Picture::Formation(initial.clone()), lines: Lines::Formation(lines), map: "formation floor".into() };
        let (handle, _commands) = Handle::new(Picture::Formation(initial), "formation floor");
        let mut player = Player { recorded, next: 0, position_ms: 0.0, speed: 1.0, playing: true };
        player.advance(&handle, Duration::from_millis(2500));
        assert_eq!(handle.state().lock().replay_steps(), 2, "two activations by 2.5 world s");
        let generation = handle.state().lock().generation();
        assert_eq!(player.seek(&handle, 1), 1);
        assert_eq!(handle.state().lock().generation(), generation + 1, "a seek starts every reader over");
        assert_eq!(player.position().t_ms, 1000);
        assert_eq!(player.seek(&handle, 9), 3, "past the end: the end of the trace");
        assert!(player.position().finished);
    }

    #[test]
    fn a_partition_replay_shows_the_robots_then_the_steps_then_the_parts() {
        let mut initial = PartitionPicture::new("kh".into(), 1, 4, |_| true, 2, 1.0);
        initial.set_replay(ReplayInfo { last_iteration: 4, end_ms: 30, speed: 1.0 });
        let lines = vec![
            PartitionLine::Robot { t_ms: 5.0, robot: 0, event: PartitionEvent::Placed { cell: 0, steps: 1 } },
            PartitionLine::Robot { t_ms: 10.0, robot: 1, event: PartitionEvent::Placed { cell: 3, steps: 1 } },
            PartitionLine::Stage { t_ms: 20.0, stage: "assignment".into(), ms: 10.0 },
            PartitionLine::Parts {
                t_ms: 20.0,
                labels: vec![1, 1, 2, 2],
                parts: vec![FinalPart { id: 1, robot: 0, area_m2: 2.0 }, FinalPart { id: 2, robot: 1, area_m2: 2.0 }],
            },
        ];
        let recorded = Recorded { initial: Picture::Partition(initial.clone()), lines: Lines::Partition(lines), map: "office".into() };
        let (handle, _commands) = Handle::new(Picture::Partition(initial), "office");
        let mut player = Player { recorded, next: 0, position_ms: 0.0, speed: 1.0, playing: true };
        player.advance(&handle, Duration::from_millis(12));
        assert_eq!(handle.state().lock().replay_steps(), 2, "the robots' lines by 12 ms");
        player.advance(&handle, Duration::from_millis(20));
        let frame = handle.state().lock().partition().unwrap().frame(&mut Cursor::default());
        assert_eq!(frame.stages.len(), 1);
        assert_eq!(frame.final_parts.unwrap().runs, vec![(0, 2, 1), (2, 2, 2)]);
        assert!(player.position().finished);
        assert_eq!(player.seek(&handle, 1), 1, "a seek to the first line");
        assert!(handle.state().lock().partition().unwrap().frame(&mut Cursor::default()).final_parts.is_none());
    }

    #[test]
    fn a_seek_rebuilds_the_picture_at_the_iteration_and_starts_every_reader_over() {
        let (mut player, handle) = player(1.0);
        player.advance(&handle, Duration::from_millis(45));
        let generation = handle.state().lock().generation();
        assert_eq!(player.seek(&handle, 2), 2);
        let state = handle.state().lock();
        assert_eq!((state.iteration(), state.visited()), (2, 3));
        assert_eq!(state.generation(), generation + 1);
        drop(state);
        assert_eq!(player.position().t_ms, 20);
        assert_eq!(player.seek(&handle, 99), 5, "past the end: the end of the trace");
    }
}
