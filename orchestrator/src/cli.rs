//! The command line: `run`, `simulate`, `demo`, `sweep`, `bench`, `fuzz-faults`, `soak` and the rest.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use sim_host::Kill;

use crate::config::{self, ConfigFile, Overrides, Resolved};
use crate::metrics::{self, Metrics};

/// Launches multi-robot fleets and collects their metrics.
#[derive(Debug, Parser)]
#[command(name = "orchestrator", version = env!("CARGO_PKG_VERSION"))]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a live fleet: one world-server and one robot-node process per robot.
    Run {
        /// A TOML config (optional; every setting has a default).
        config: Option<PathBuf>,
        /// Overrides.
        #[command(flatten)]
        flags: Overrides,
        /// The live view.
        #[command(flatten)]
        view: crate::view::ViewFlags,
    },
    /// Run the same nodes in one process on the deterministic simulated host.
    Simulate {
        /// A TOML config (optional).
        config: Option<PathBuf>,
        /// Overrides.
        #[command(flatten)]
        flags: Overrides,
    },
    /// The demo: four robot processes cover the office map with FAST; one is killed part way.
    Demo {
        /// Overrides.
        #[command(flatten)]
        flags: Overrides,
        /// The live view.
        #[command(flatten)]
        view: crate::view::ViewFlags,
    },
    /// Many simulated runs (coverage: maps x algorithms x team sizes x seeds; formation:
    /// diameters x placements x team sizes x algorithms/P_r x seeds) in parallel, and their report.
    #[command(args_conflicts_with_subcommands = true)]
    Sweep {
        /// `merge`: join the shards of a sweep run with `--shard K/N`.
        #[command(subcommand)]
        merge: Option<crate::sweep::shard::SweepCommand>,
        /// An experiment TOML (optional; its axes are also flags).
        experiment: Option<PathBuf>,
        /// Axes and output.
        #[command(flatten)]
        flags: crate::sweep::run::SweepFlags,
    },
    /// Measure this machine: transport round trips, FAST token hops, ring recovery after a kill
    /// and a formation's reaction to one; writes DIR/bench.json.
    Bench(crate::bench::BenchFlags),
    /// The sim-to-real gate: refuse a coverage or formation config whose bridged robots would be
    /// asked for more than they can do, or collide (exit 2, with the reasons); `run` does it
    /// first for such a fleet.
    Check {
        /// A TOML config (optional).
        config: Option<PathBuf>,
        /// Overrides.
        #[command(flatten)]
        flags: Overrides,
    },
    /// The real robot bridge: hold an e-puck's port for its robot-node, emulate an e-puck on a
    /// pseudo-terminal, or probe a robot's port.
    #[command(subcommand)]
    Bridge(crate::bridge::BridgeCommand),
    /// Talk to a live run: status, kill, pause, resume, stop, logs.
    #[command(flatten)]
    Control(crate::control::client::ControlVerb),
    /// The deterministic fault search: random small maps, teams and fault schedules on the
    /// simulated host, each run checked against the invariants of docs/reliability.md.
    FuzzFaults(crate::fuzz::FuzzFlags),
    /// Repeated live runs with real faults: random maps and teams, SIGKILLs (at an iteration and
    /// holding the token), SIGSTOP/SIGCONT freezes short and long, and restarts; each run
    /// checked for hanging, lost coverage and processes or iceoryx2 files left behind, each
    /// failure with the `orchestrator run` command that replays it (exit 1 if any run failed).
    Soak(crate::soak::SoakFlags),
    /// The echo peer `bench` starts (internal).
    #[command(hide = true)]
    BenchEcho(crate::bench::floor::EchoFlags),
    /// Recompute a coverage run's metrics.json from its trace.jsonl and fail (exit 1) listing
    /// every field that differs (wall-clock fields aside).
    Verify {
        /// The run's output directory.
        dir: PathBuf,
    },
    /// Export a finished coverage run as MCAP (map, robot poses, token events, kills).
    Export {
        /// The run's output directory.
        dir: PathBuf,
        /// The MCAP file to write.
        #[arg(long, value_name = "FILE")]
        mcap: PathBuf,
    },
    /// Replay a finished coverage, formation or live partition run's trace.jsonl on the live
    /// view's page, with pause and seek (`--speed X`: X times as fast as the run went).
    Replay(crate::view::replay::ReplayFlags),
}

/// Runs the command line and returns the process exit code.
pub fn main(cli: Cli) -> ExitCode {
    match execute(cli) {
        Ok(code) => code,
        Err(error) => {
            eprintln!("orchestrator: error: {error:#}");
            ExitCode::from(2)
        }
    }
}

fn execute(cli: Cli) -> anyhow::Result<ExitCode> {
    use crate::command_line::Verb;
    let mut view = crate::view::ViewFlags::default();
    let (verb, config_path, mut flags, default_out) = match cli.command {
        Command::Run { config, flags, view: asked } => {
            view = asked;
            (Verb::Run, config, flags, "runs/latest")
        }
        Command::Simulate { config, flags } => (Verb::Simulate, config, flags, "runs/simulated"),
        Command::Demo { flags, view: asked } => {
            view = asked;
            (Verb::Demo, None, flags, "runs/demo")
        }
        Command::Control(verb) => return crate::control::client::execute(&verb),
        Command::Check { config, flags } => (Verb::Check, config, flags, "runs/check"),
        Command::Sweep { merge: Some(crate::sweep::shard::SweepCommand::Merge { shards, out }), .. } => return sweep_merge(&shards, &out),
        Command::Sweep { merge: None, experiment, flags } => return sweep(experiment.as_deref(), &flags),
        Command::Bench(flags) => return crate::bench::execute(&flags),
        Command::Bridge(command) => return crate::bridge::execute(&command),
        Command::BenchEcho(flags) => return crate::bench::floor::echo_main(&flags).map(|()| ExitCode::SUCCESS),
        Command::FuzzFaults(flags) => return crate::fuzz::execute(&flags),
        Command::Soak(flags) => return crate::soak::execute(&flags),
        Command::Verify { dir } => return crate::artefacts::verify::execute(&dir),
        Command::Export { dir, mcap } => return crate::artefacts::export::execute(&dir, &mcap),
        Command::Replay(flags) => return crate::view::replay::execute(&flags),
    };
    let live = verb.is_live();
    let (file, base_dir) = match &config_path {
        // A resolved config's paths are already resolved (as the run saw them): nothing is
        // joined to its folder.
        Some(path) => match config::read_run_file(path)? {
            config::RunFile { file, resolved: false } => (file, path.parent().map(Path::to_path_buf).unwrap_or_default()),
            config::RunFile { file, resolved: true } => (file, PathBuf::new()),
        },
        None => (ConfigFile::default(), PathBuf::from(".")),
    };
    let mission = flags.mission.clone().or(file.mission.clone()).unwrap_or_else(|| "coverage".into());
    crate::command_line::refuse_flags_that_do_not_apply(verb, &mission, &flags)?;
    if verb == Verb::Demo && mission == "coverage" && flags.kills.is_empty() && !flags.no_faults {
        // The demo's own fault: robot 2 dies a third of the way through the office map (the
        // last rank of a smaller team; a lone robot is never killed). The formation and
        // partition demos run without one unless asked.
        match flags.robots.or(file.robots).unwrap_or(4) {
            0 | 1 => {}
            2 => flags.kills.push("1@150".into()),
            _ => flags.kills.push("2@150".into()),
        }
    }
    let surface = crate::control::SurfaceOptions { view: view.address()? };
    if mission == "partition" {
        return crate::partition::execute(live, file, &base_dir, config_path.as_deref(), &flags, default_out, &surface);
    }
    if mission == "formation" {
        return crate::formation::execute(verb, file, config_path.as_deref(), &flags, default_out, &surface);
    }
    let json = flags.json;
    let (resolved, terrain) = resolve_placed(file, &flags, &base_dir, default_out)?;
    if live && resolved.params.cac.central_latency_ms().is_some() && resolved.algorithm == coord::coverage::node::Algorithm::Cac {
        anyhow::bail!(
            "[params.cac] planner_latency = \"zero\" idealises the planner's link: simulated host only (`orchestrator simulate`)"
        );
    }
    let check = || crate::bridge::check::check_coverage(&resolved, terrain.clone());
    if crate::bridge::check::gate(verb, flags.no_check, json, !resolved.bodies.is_empty(), check)? {
        return Ok(ExitCode::SUCCESS);
    }
    crate::command_line::replace_out_dir(&resolved.out, config_path.as_deref())?;
    metrics::write_resolved(&resolved.out, &resolved)?;
    if !json {
        println!(
            "{} {} on {} with {} robots, seed {}{}",
            if live { "running" } else { "simulating" },
            resolved.algorithm,
            resolved.map,
            resolved.robots,
            resolved.seed,
            describe_faults(&resolved)
        );
    }
    if live && !resolved.network.is_empty() {
        anyhow::bail!("[faults.network] is simulated-host only: a live transport's delivery cannot be bent from the orchestrator (use `orchestrator simulate`)");
    }
    let mut violations = Vec::new();
    let metrics = if live {
        let runtime =
            tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("starting the async runtime")?;
        runtime.block_on(crate::live::run_with(&resolved, json, Some(&surface)))?
    } else {
        let (metrics, broken) = crate::simulate::simulate(&resolved)?;
        violations = broken;
        metrics
    };
    let code = report(&metrics, &resolved, json);
    for violation in &violations {
        eprintln!("orchestrator: invariant {} violated: {}", violation.invariant, violation.detail);
    }
    if code != ExitCode::SUCCESS || !violations.is_empty() {
        eprintln!("orchestrator: replay with: {}", replay_command(resolved.seed));
        return Ok(ExitCode::FAILURE);
    }
    Ok(code)
}

/// A coverage run's settings resolved from `file` and `flags`, with its map loaded and its robots
/// placed (the configured starts, or the seed's): what `run` and `simulate` start from, and what
/// `orchestrator soak` builds each of its runs with, so that its replay command is the same run.
pub fn resolve_placed(
    file: ConfigFile,
    flags: &Overrides,
    base_dir: &Path,
    default_out: &str,
) -> anyhow::Result<(Resolved, world::Terrain)> {
    let mut resolved = config::resolve(file, flags, base_dir, default_out)?;
    let (terrain, map_frame) =
        crate::maps::load_framed(&resolved.map, resolved.cell_size).with_context(|| format!("loading map {}", resolved.map))?;
    resolved.map_frame = map_frame;
    let starts = crate::maps::choose_starts(&terrain, usize::from(resolved.robots), &resolved.starts, resolved.seed)?;
    resolved.starts = starts.iter().map(|c| [c.row, c.col]).collect();
    Ok((resolved, terrain))
}

/// The command line of this process with the seed made explicit: what replays a failing run
/// (exactly on the simulated host; with the same settings on a live fleet).
fn replay_command(seed: u64) -> String {
    let mut args: Vec<String> = std::env::args().collect();
    if let Some(first) = args.first_mut() {
        *first = "orchestrator".into();
    }
    let has_seed = args.iter().any(|a| a == "--seed" || a.starts_with("--seed="));
    if !has_seed {
        args.push("--seed".into());
        args.push(seed.to_string());
    }
    args.iter().map(|a| shell_quote(a)).collect::<Vec<_>>().join(" ")
}

/// `text` quoted for a POSIX shell when it needs it.
pub(crate) fn shell_quote(text: &str) -> String {
    if !text.is_empty() && text.chars().all(|c| c.is_ascii_alphanumeric() || "-_./:@+=,".contains(c)) {
        text.to_owned()
    } else {
        format!("'{}'", text.replace('\'', "'\\''"))
    }
}

fn sweep(experiment: Option<&Path>, flags: &crate::sweep::run::SweepFlags) -> anyhow::Result<ExitCode> {
    use crate::sweep::run;
    let file = match experiment {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("cannot read experiment {}", path.display()))?;
            let file: run::ExperimentFile =
                toml::from_str(&text).map_err(|e| anyhow::anyhow!("invalid experiment {}: {}", path.display(), e.to_string().trim()))?;
            Some((path, file))
        }
        None => None,
    };
    let shard = flags.shard.map(|shard| crate::sweep::shard::ShardPlan {
        shard,
        inputs: crate::sweep::shard::SweepInputs::new(file.as_ref().map(|(path, file)| (*path, file)), flags),
    });
    match run::mission(file.as_ref().map(|(_, f)| f), flags)? {
        run::Mission::Formation => return formation_sweep(file, flags, shard.as_ref()),
        run::Mission::Partition => return partition_sweep(file, flags, shard.as_ref()),
        run::Mission::Coverage => {}
    }
    let experiment = run::resolve(file, flags)?;
    let runs = experiment.maps.len() * experiment.algorithms.len() * experiment.robots.len() * experiment.seeds.len();
    println!("sweep: {runs} simulated runs on {} threads into {}", experiment.jobs, experiment.out.display());
    let started = std::time::Instant::now();
    let outcome = run::run_shard(&experiment, shard.as_ref())?;
    let seconds = started.elapsed().as_secs_f64();
    println!(
        "{} runs in {seconds:.1} s ({} moves, {:.0} moves/s); wrote runs.csv, report.md, summary.json and plots/ in {}",
        outcome.rows.len(),
        outcome.total_moves,
        outcome.total_moves as f64 / seconds.max(1e-9),
        experiment.out.display()
    );
    if outcome.problems.is_empty() {
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!("orchestrator: {} of {} runs failed or did not complete:", outcome.problems.len(), outcome.rows.len());
    for problem in outcome.problems.iter().take(20) {
        eprintln!("  {problem}");
    }
    if outcome.problems.len() > 20 {
        eprintln!("  ... and {} more (all in {})", outcome.problems.len() - 20, experiment.out.join("problems.txt").display());
    }
    Ok(ExitCode::FAILURE)
}

fn formation_sweep(
    file: Option<(&Path, crate::sweep::run::ExperimentFile)>,
    flags: &crate::sweep::run::SweepFlags,
    shard: Option<&crate::sweep::shard::ShardPlan>,
) -> anyhow::Result<ExitCode> {
    use crate::sweep::formation;
    let experiment = formation::resolve(file, flags)?;
    println!("sweep: {} simulated formation runs on {} threads into {}", experiment.run_count(), experiment.jobs, experiment.out.display());
    let started = std::time::Instant::now();
    let outcome = formation::run_shard(&experiment, shard)?;
    let seconds = started.elapsed().as_secs_f64();
    println!(
        "{} runs in {seconds:.1} s ({} activations); wrote runs.csv, report.md, summary.json and plots/ in {}",
        outcome.rows.len(),
        outcome.total_activations,
        experiment.out.display()
    );
    if outcome.problems.is_empty() {
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!("orchestrator: {} of {} runs failed or did not converge:", outcome.problems.len(), outcome.rows.len());
    for problem in outcome.problems.iter().take(20) {
        eprintln!("  {problem}");
    }
    if outcome.problems.len() > 20 {
        eprintln!("  ... and {} more (all in {})", outcome.problems.len() - 20, experiment.out.join("problems.txt").display());
    }
    Ok(ExitCode::FAILURE)
}

fn partition_sweep(
    file: Option<(&Path, crate::sweep::run::ExperimentFile)>,
    flags: &crate::sweep::run::SweepFlags,
    shard: Option<&crate::sweep::shard::ShardPlan>,
) -> anyhow::Result<ExitCode> {
    use crate::sweep::partition;
    let experiment = partition::resolve(file, flags)?;
    let started = std::time::Instant::now();
    let outcome = partition::run_shard(&experiment, shard)?;
    println!(
        "{} runs in {:.1} s; wrote runs.csv, report.md and summary.json in {}",
        outcome.rows.len(),
        started.elapsed().as_secs_f64(),
        experiment.out.display()
    );
    if outcome.problems.is_empty() {
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!("orchestrator: {} runs failed:", outcome.problems.len());
    for problem in outcome.problems.iter().take(20) {
        eprintln!("  {problem}");
    }
    Ok(ExitCode::FAILURE)
}

/// `orchestrator sweep merge SHARD_DIR... --out DIR`: the sweep the shards are parts of,
/// re-resolved from their inputs, written from their results (exit 0 if every case succeeded,
/// 1 if some did not, 2 if the shards are not the parts of one sweep).
fn sweep_merge(shards: &[PathBuf], out: &Path) -> anyhow::Result<ExitCode> {
    use crate::sweep::{formation, partition, run, shard};
    let header = shard::check_headers(shards)?;
    let flags = run::SweepFlags { out: Some(out.to_owned()), jobs: Some(header.jobs), ..header.inputs.flags.clone() };
    let path = header.inputs.experiment_path.clone().unwrap_or_default();
    let file = header.inputs.experiment.clone().map(|file| (path.as_path(), file));
    let problems = match header.mission.as_str() {
        "formation" => formation::merge(&formation::resolve(file, &flags)?, shard::read_results(shards, header.cases)?)?.problems,
        "partition" => partition::merge(&partition::resolve(file, &flags)?, shard::read_results(shards, header.cases)?)?.problems,
        _ => run::merge(&run::resolve(file, &flags)?, shard::read_results(shards, header.cases)?)?.problems,
    };
    println!("merged {} shards ({} runs) into {}: runs.csv, report.md, summary.json", shards.len(), header.cases, out.display());
    if problems.is_empty() {
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!("orchestrator: {} runs failed or did not finish:", problems.len());
    for problem in problems.iter().take(20) {
        eprintln!("  {problem}");
    }
    Ok(ExitCode::FAILURE)
}

fn describe_faults(resolved: &Resolved) -> String {
    let kills: Vec<String> = resolved
        .faults
        .kills
        .iter()
        .map(|k: &Kill| {
            format!("robot {} at iteration {}{}", k.rank, k.at_iteration, if k.while_holding_token { " (holding the token)" } else { "" })
        })
        .collect();
    let mut parts = kills;
    parts.extend(resolved.faults.timed_kills.iter().map(|k| format!("robot {} at {} ms", k.rank, k.at_ms)));
    if let Some(every) = resolved.faults.every {
        parts.push(format!("a random robot every {} iterations", every.iterations));
    }
    let freezes: Vec<String> = resolved
        .faults
        .freezes
        .iter()
        .map(|f| {
            format!(
                "robot {} at {} for {} ms{}",
                f.rank,
                f.at,
                f.duration_ms,
                if f.while_holding_token { " (holding the token)" } else { "" }
            )
        })
        .collect();
    let mut text = if parts.is_empty() { String::new() } else { format!("; kills {}", parts.join(", ")) };
    if !freezes.is_empty() {
        text.push_str(&format!("; freezes {}", freezes.join(", ")));
    }
    let restarts: Vec<String> = resolved.faults.restarts.iter().map(|r| format!("robot {} at {}", r.rank, r.at)).collect();
    if !restarts.is_empty() {
        text.push_str(&format!("; restarts {}", restarts.join(", ")));
    }
    if !resolved.network.is_empty() {
        text.push_str(&format!("; {} network fault windows", resolved.network.windows.len()));
    }
    text
}

fn report(metrics: &Metrics, resolved: &Resolved, json: bool) -> ExitCode {
    if json {
        match serde_json::to_string(metrics) {
            Ok(line) => println!("{line}"),
            Err(error) => eprintln!("orchestrator: cannot print metrics: {error}"),
        }
    } else {
        println!("{}", metrics::summary(metrics, &resolved.out));
    }
    if metrics.completed {
        ExitCode::SUCCESS
    } else {
        eprintln!("orchestrator: mission did not complete: {} ({} cells unvisited)", metrics.end_reason, metrics.cells_unvisited);
        ExitCode::FAILURE
    }
}
