//! The verbs that talk to a live run: `orchestrator status | kill | restart | pause | resume | seek
//! | stop | logs [DIR]` (and to a replay, which takes `status`, `pause`, `resume`, `seek` and `stop`).
//!
//! Each reads `DIR/control.json`, connects to the socket it names (plain blocking std IO: one
//! request, one answer), and fails with a one-line error and exit code 2 when there is no
//! running fleet in `DIR` (no control file), the file is stale (nothing listens at its address)
//! or belongs to another process (the token does not match). `logs` reads `DIR/logs/*.log`
//! itself, after checking that the run is there.

use std::io::{BufRead, BufReader, Read, Seek, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Subcommand;

use super::{ControlFile, ErrorCode, FleetStatus, Request, Response, CONTROL_FILE};

/// The directory the verbs look in by default: `run`'s default output directory.
pub const DEFAULT_DIR: &str = "runs/latest";
const CONNECT_PATIENCE: Duration = Duration::from_secs(2);
/// Longer than the server's own wait for the follow loop ([`super::ANSWER_PATIENCE`]).
const ANSWER_PATIENCE: Duration = Duration::from_secs(15);
/// How long `stop` waits for the run to write its artifacts and go.
const STOP_PATIENCE: Duration = Duration::from_secs(60);
const FOLLOW_EVERY: Duration = Duration::from_millis(250);

/// The control verbs.
#[derive(Debug, Subcommand)]
pub enum ControlVerb {
    /// Show a live run's processes (role, rank, pid, alive), iteration and coverage.
    Status {
        /// The run's output directory.
        dir: Option<PathBuf>,
        /// Print the status object as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Kill robot RANK of a live run now (SIGKILL; metrics.json lists it under failures).
    Kill {
        /// The robot.
        rank: u16,
        /// The run's output directory.
        dir: Option<PathBuf>,
    },
    /// Start robot RANK of a live coverage run again as a fresh process, its next incarnation
    /// (killing the one it runs, if alive): it announces itself and FAST's monitor splices it
    /// into the ring (metrics.json lists it under faults, as `--restart` does).
    Restart {
        /// The robot.
        rank: u16,
        /// The run's output directory.
        dir: Option<PathBuf>,
    },
    /// Pause a live run: the world and every node's timers stop together, so no robot takes the
    /// pause for a failure; `orchestrator resume` lets it go on.
    Pause {
        /// The run's output directory.
        dir: Option<PathBuf>,
    },
    /// Resume a paused live run: every clock goes on from where it stood.
    Resume {
        /// The run's output directory.
        dir: Option<PathBuf>,
    },
    /// A replay (`orchestrator replay DIR`): show the run from the start of iteration
    /// ITERATION (a formation replay: from its ITERATION-th activation; a partition replay: from
    /// its ITERATION-th line; a live run refuses it).
    Seek {
        /// The iteration.
        iteration: u64,
        /// The replayed run's output directory.
        dir: Option<PathBuf>,
    },
    /// Stop a live run in order: the fleet is stopped and metrics and artifacts are written.
    Stop {
        /// The run's output directory.
        dir: Option<PathBuf>,
    },
    /// A live run's per-process logs (DIR/logs), merged in time order.
    Logs {
        /// The run's output directory.
        dir: Option<PathBuf>,
        /// Only this robot's log.
        #[arg(long)]
        rank: Option<u16>,
        /// Keep printing new lines until the run ends.
        #[arg(long)]
        follow: bool,
    },
}

/// Runs a control verb.
pub fn execute(verb: &ControlVerb) -> anyhow::Result<ExitCode> {
    let dir_of = |dir: &Option<PathBuf>| dir.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_DIR));
    match verb {
        ControlVerb::Status { dir, json } => {
            let run = Run::find(&dir_of(dir))?;
            let status = run.ask("status", None)?.status.context("the run answered status without a status")?;
            if *json {
                println!("{}", serde_json::to_string(&status).context("serialising the status")?);
            } else {
                print!("{}", describe(&status));
            }
        }
        ControlVerb::Kill { rank, dir } => {
            let run = Run::find(&dir_of(dir))?;
            let killed = run.ask("kill", Some(*rank))?.killed.context("the run answered kill without saying whom")?;
            let pid = killed.pid.map_or("remote".to_owned(), |p| format!("pid {p}"));
            match killed.world_s {
                Some(world_s) => println!("killed robot {} ({pid}) at {world_s:.1} world s", killed.rank),
                None => println!("killed robot {} ({pid}) at iteration {}", killed.rank, killed.iteration),
            }
        }
        ControlVerb::Restart { rank, dir } => {
            let run = Run::find(&dir_of(dir))?;
            let restarted = run.ask("restart", Some(*rank))?.restarted.context("the run answered restart without saying whom")?;
            println!(
                "restarted robot {} at iteration {}: incarnation {}, pid {}",
                restarted.rank, restarted.iteration, restarted.incarnation, restarted.pid
            );
        }
        ControlVerb::Pause { dir } => {
            let run = Run::find(&dir_of(dir))?;
            let answer = run.ask("pause", None)?.paused.context("the run answered pause without an iteration")?;
            println!("paused at iteration {}", answer.iteration);
        }
        ControlVerb::Resume { dir } => {
            let run = Run::find(&dir_of(dir))?;
            let answer = run.ask("resume", None)?.paused.context("the run answered resume without an iteration")?;
            match answer.paused_ms {
                Some(ms) => println!("resumed at iteration {} after a pause of {ms} ms", answer.iteration),
                None => println!("resumed at iteration {}", answer.iteration),
            }
        }
        ControlVerb::Seek { iteration, dir } => {
            let run = Run::find(&dir_of(dir))?;
            let answer = run.ask_with("seek", None, Some(*iteration))?.paused.context("the run answered seek without an iteration")?;
            // A formation replay seeks by the activations begun, a partition replay by its lines.
            let status = run.ask("status", None)?.status;
            let unit = match status {
                Some(status) if status.formation.is_some() => "activation",
                Some(status) if status.partition_finished.is_some() => "line",
                _ => "iteration",
            };
            println!("showing {unit} {}", answer.iteration);
        }
        ControlVerb::Stop { dir } => {
            let dir = dir_of(dir);
            let run = Run::find(&dir)?;
            let replay = run.ask("status", None)?.status.is_some_and(|s| s.replay);
            run.ask("stop", None)?;
            // The control file goes once the artifacts are written.
            let deadline = Instant::now() + STOP_PATIENCE;
            while dir.join(CONTROL_FILE).exists() && pid_exists(run.file.pid) {
                if Instant::now() > deadline {
                    bail!("asked the run in {} to stop, but it had not finished after {} s", dir.display(), STOP_PATIENCE.as_secs());
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            if replay {
                println!("stopped the replay of {}", dir.display());
            } else {
                println!("stopped the run in {}; its metrics and artifacts are there", dir.display());
            }
        }
        ControlVerb::Logs { dir, rank, follow } => {
            let dir = dir_of(dir);
            let run = Run::find(&dir)?;
            run.ask("ping", None)?;
            logs(&run, &dir, *rank, *follow)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// A live run found through its control file.
struct Run {
    file: ControlFile,
    path: PathBuf,
}

impl Run {
    fn find(dir: &Path) -> anyhow::Result<Run> {
        let path = dir.join(CONTROL_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => bail!(
                "no running fleet in {}: {} does not exist (the run has ended, or it is not a live run's directory)",
                dir.display(),
                path.display()
            ),
            Err(error) => return Err(error).with_context(|| format!("reading {}", path.display())),
        };
        let file: ControlFile =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{} is not a control file: {e}", path.display()))?;
        Ok(Run { file, path })
    }

    /// One request, one answer; a failed answer is an error naming the run.
    fn ask(&self, verb: &str, rank: Option<u16>) -> anyhow::Result<Response> {
        self.ask_with(verb, rank, None)
    }

    /// [`Run::ask`] with a `seek`'s iteration.
    fn ask_with(&self, verb: &str, rank: Option<u16>, iteration: Option<u64>) -> anyhow::Result<Response> {
        let stale = |why: String| {
            let owner = if pid_exists(self.file.pid) { "still exists" } else { "is gone" };
            anyhow::anyhow!(
                "stale control file {}: {why} at {} (the orchestrator, pid {}, {owner})",
                self.path.display(),
                self.file.addr,
                self.file.pid
            )
        };
        let mut stream =
            TcpStream::connect_timeout(&self.file.addr, CONNECT_PATIENCE).map_err(|e| stale(format!("cannot connect ({e})")))?;
        stream.set_read_timeout(Some(ANSWER_PATIENCE)).context("setting a read timeout")?;
        let request = Request { token: self.file.token.clone(), verb: verb.to_owned(), rank, iteration };
        let mut line = serde_json::to_string(&request).context("serialising the request")?;
        line.push('\n');
        stream.write_all(line.as_bytes()).map_err(|e| stale(format!("cannot send ({e})")))?;
        let mut answer = String::new();
        BufReader::new(stream.take(1 << 20)).read_line(&mut answer).map_err(|e| stale(format!("no answer ({e})")))?;
        if answer.is_empty() {
            return Err(stale("the connection closed without an answer".into()));
        }
        let response: Response = serde_json::from_str(&answer)
            .map_err(|e| anyhow::anyhow!("{} is not an orchestrator's control socket (answer {answer:?}: {e})", self.file.addr))?;
        if response.ok {
            return Ok(response);
        }
        let error = response.error.unwrap_or_default();
        match response.code {
            Some(ErrorCode::Token) => bail!(
                "{} does not belong to the process listening at {} (token mismatch): a stale file from another run",
                self.path.display(),
                self.file.addr
            ),
            _ => bail!("the run in {} refused {verb}: {error}", self.path.parent().unwrap_or(Path::new(".")).display()),
        }
    }
}

fn pid_exists(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// The status as a table.
pub fn describe(status: &FleetStatus) -> String {
    let mut text = match &status.formation {
        Some(formation) => format!(
            "{} formation: {:.1} world s, {} activations, {} robots alive, {}; orchestrator pid {}\n",
            status.algorithm,
            formation.world_s,
            formation.activations,
            status.robots_alive,
            if formation.converged { "converged" } else { "not converged" },
            status.orchestrator_pid
        ),
        None => match status.partition_finished {
            Some(finished) => format!(
                "{} partition on {}: {finished} robots finished steps 1-4, {} robots alive; orchestrator pid {}\n",
                status.algorithm, status.map, status.robots_alive, status.orchestrator_pid
            ),
            None => describe_coverage(status),
        },
    };
    if status.processes.is_empty() {
        return text;
    }
    text.push_str(&format!("{:<20} {:>5} {:>8}  alive\n", "role", "rank", "pid"));
    for p in &status.processes {
        let rank = p.rank.map_or("-".to_owned(), |r| r.to_string());
        text.push_str(&format!("{:<20} {rank:>5} {:>8}  {}\n", p.role, p.pid, if p.alive { "yes" } else { "no" }));
    }
    text
}

/// The first line of a coverage run's status.
fn describe_coverage(status: &FleetStatus) -> String {
    format!(
        "{} on {}: iteration {}, coverage {:.1}% ({} of {} cells), {} robots alive{}; orchestrator pid {}\n",
        status.algorithm,
        status.map,
        status.iteration,
        status.coverage_pct,
        status.visited,
        status.free_cells,
        status.robots_alive,
        match (status.replay, status.paused) {
            (true, true) => ", replay paused",
            (true, false) => ", replay",
            (false, true) => ", paused",
            (false, false) => "",
        },
        status.orchestrator_pid
    )
}

/// One log file being read.
struct LogFile {
    label: String,
    path: PathBuf,
    offset: u64,
    /// The stamp of the last stamped line, for the lines that carry none (a panic's backtrace).
    last_stamp: String,
    /// A line not yet ended by a newline.
    partial: String,
}

/// A log line with the stamp it sorts by.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogLine {
    /// RFC 3339 UTC stamp (`2026-01-01T00:00:00.000000Z`), or empty before the first stamp.
    pub stamp: String,
    /// The process, e.g. `robot-2`.
    pub label: String,
    /// The line, colour codes removed.
    pub text: String,
}

fn logs(run: &Run, dir: &Path, rank: Option<u16>, follow: bool) -> anyhow::Result<()> {
    let logs = dir.join("logs");
    let mut files = Vec::new();
    let entries = std::fs::read_dir(&logs).with_context(|| format!("reading {}", logs.display()))?;
    let mut paths: Vec<PathBuf> =
        entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "log")).collect();
    paths.sort();
    for path in paths {
        let label = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        if rank.is_some_and(|r| label != format!("robot-{r}")) {
            continue;
        }
        files.push(LogFile { label, path, offset: 0, last_stamp: String::new(), partial: String::new() });
    }
    if files.is_empty() {
        match rank {
            Some(r) => bail!("no log of robot {r} in {}", logs.display()),
            None => bail!("no logs in {}", logs.display()),
        }
    }
    let width = files.iter().map(|f| f.label.len()).max().unwrap_or(0);
    let mut out = std::io::stdout().lock();
    loop {
        // Whether the run is still there, asked before reading, so that the last read after it
        // has gone takes in everything its processes wrote.
        let going = follow && run.ask("ping", None).is_ok();
        let mut batch = Vec::new();
        for file in &mut files {
            batch.extend(read_new(file)?);
        }
        for line in merge(batch) {
            if writeln!(out, "{:<width$} | {}", line.label, line.text).is_err() {
                return Ok(()); // stdout closed (a pager quit): done.
            }
        }
        let _ = out.flush();
        if !going {
            return Ok(());
        }
        std::thread::sleep(FOLLOW_EVERY);
    }
}

/// The complete lines appended to `file` since the last read.
fn read_new(file: &mut LogFile) -> anyhow::Result<Vec<LogLine>> {
    let mut handle = std::fs::File::open(&file.path).with_context(|| format!("opening {}", file.path.display()))?;
    handle.seek(std::io::SeekFrom::Start(file.offset)).with_context(|| format!("reading {}", file.path.display()))?;
    let mut bytes = Vec::new();
    handle.read_to_end(&mut bytes).with_context(|| format!("reading {}", file.path.display()))?;
    file.offset += bytes.len() as u64;
    file.partial.push_str(&String::from_utf8_lossy(&bytes));
    let Some(end) = file.partial.rfind('\n') else { return Ok(Vec::new()) };
    let complete: String = file.partial.drain(..=end).collect();
    let mut lines = Vec::new();
    for raw in complete.lines() {
        let text = strip_ansi(raw);
        if let Some(stamp) = stamp_of(&text) {
            file.last_stamp = stamp.to_owned();
        }
        lines.push(LogLine { stamp: file.last_stamp.clone(), label: file.label.clone(), text });
    }
    Ok(lines)
}

/// Orders lines by stamp; lines of one file keep their order (a stable sort of lines already in
/// file order, and a file's stamps never go back).
pub fn merge(mut lines: Vec<LogLine>) -> Vec<LogLine> {
    lines.sort_by(|a, b| a.stamp.cmp(&b.stamp));
    lines
}

/// The leading RFC 3339 stamp of a tracing line (`2026-01-01T00:00:00.000000Z ...`): fixed
/// width, so stamps compare as strings.
fn stamp_of(line: &str) -> Option<&str> {
    let stamp = line.split_whitespace().next()?;
    let b = stamp.as_bytes();
    (b.len() >= 20 && b[4] == b'-' && b[10] == b'T' && stamp.ends_with('Z') && b[..4].iter().all(u8::is_ascii_digit)).then_some(stamp)
}

/// The line without terminal colour codes (`ESC [ ... letter`), which logs written before
/// fleet processes stopped colouring non-terminals still hold.
pub fn strip_ansi(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' && chars.peek() == Some(&'[') {
            chars.next();
            for c in chars.by_ref() {
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(stamp: &str, label: &str, text: &str) -> LogLine {
        LogLine { stamp: stamp.into(), label: label.into(), text: text.into() }
    }

    #[test]
    fn colour_codes_are_removed() {
        assert_eq!(
            strip_ansi("\u{1b}[2m2026-01-01T00:00:00.000001Z\u{1b}[0m \u{1b}[32m INFO\u{1b}[0m hi"),
            "2026-01-01T00:00:00.000001Z  INFO hi"
        );
    }

    #[test]
    fn lines_merge_by_stamp_and_keep_file_order_on_ties() {
        let merged = merge(vec![
            line("2026-01-01T00:00:00.000003Z", "robot-0", "a"),
            line("2026-01-01T00:00:00.000003Z", "robot-0", "a2"),
            line("2026-01-01T00:00:00.000001Z", "robot-1", "b"),
            line("2026-01-01T00:00:00.000002Z", "world-server", "c"),
        ]);
        let texts: Vec<&str> = merged.iter().map(|l| l.text.as_str()).collect();
        assert_eq!(texts, ["b", "c", "a", "a2"]);
    }

    #[test]
    fn stamps_are_recognised() {
        assert_eq!(stamp_of("2026-12-17T08:19:50.123456Z  INFO x"), Some("2026-12-17T08:19:50.123456Z"));
        assert_eq!(stamp_of("thread 'main' panicked"), None);
        assert_eq!(stamp_of(""), None);
    }
}
