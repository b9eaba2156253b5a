//! Section 5 of `orchestrator bench`: what the live view costs a run. Pairs of the same live
//! FAST fleet (office, 4 robots, the default `move_ms`), one without the view and one with
//! `--view` and one page connected, run alternately so that the machine's drift falls on both
//! alike; the wall time of each and the ratio of the medians.
//!
//! The page is a client on its own OS thread (as a browser is its own process, not a task on the
//! orchestrator's runtime): it waits for `view.url`, opens the event stream with the run's token
//! and reads every byte until the run ends it, counting the frames. A pair whose runs did not
//! both complete, or whose client read no frame, is an error: the measurement would be of
//! something else. Nothing here asserts a timing.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use coord::trace::TraceEvent;
use serde::Serialize;
use wire::transport::TransportKind;

use super::stats::Summary;
use crate::config::Overrides;
use crate::control::SurfaceOptions;

/// The view's cost, measured.
#[derive(Debug, Clone, Serialize)]
pub struct ViewResult {
    /// The transport.
    pub transport: String,
    /// The map.
    pub map: String,
    /// Team size.
    pub robots: u16,
    /// Pairs run.
    pub pairs: usize,
    /// Wall time of the runs without the view (`metrics.json` `wall_ms`), ms.
    pub without_view: Summary,
    /// Wall time of the runs with the view and one page, ms.
    pub with_view: Summary,
    /// `with_view.p50 / without_view.p50`.
    pub ratio_of_medians: f64,
    /// Each pair's with / without.
    pub pair_ratios: Vec<f64>,
    /// Frames the page read, per run with the view.
    pub frames_read: Vec<u64>,
    /// Runs (without, with) in which a robot issued a beacon: a stall of the machine fired a
    /// token timeout, which costs a recovery and dwarfs the view.
    pub runs_with_beacons: [usize; 2],
    /// The fleets' artifacts.
    pub out: PathBuf,
}

/// Reads the event stream of the view whose URL `dir/view.url` will hold, until the run closes
/// it; returns the frames read. Gives up (0 frames) if no URL appears within `patience`.
fn page(dir: PathBuf, patience: Duration) -> u64 {
    let deadline = Instant::now() + patience;
    let url = loop {
        if let Ok(url) = std::fs::read_to_string(dir.join(crate::control::VIEW_URL_FILE)) {
            if !url.trim().is_empty() {
                break url.trim().to_owned();
            }
        }
        if Instant::now() > deadline {
            return 0;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let Some((authority, token)) = url.strip_prefix("http://").and_then(|rest| rest.split_once("/?token=")) else { return 0 };
    let Ok(mut stream) = TcpStream::connect(authority) else { return 0 };
    let _ = stream.set_read_timeout(Some(Duration::from_secs(60)));
    if write!(stream, "GET /events?token={token} HTTP/1.1\r\nHost: {authority}\r\nAccept: text/event-stream\r\n\r\n").is_err() {
        return 0;
    }
    let mut frames = 0;
    let mut line = String::new();
    let mut reader = BufReader::new(stream);
    while matches!(reader.read_line(&mut line), Ok(n) if n > 0) {
        if line.starts_with("event: frame") {
            frames += 1;
        }
        line.clear();
    }
    frames
}

/// One live FAST run; `view`: with the view and a page. Returns the wall time, whether a beacon
/// was issued, and the page's frames.
async fn one_run(label: &str, flags: &Overrides, view: bool) -> anyhow::Result<(f64, bool, u64)> {
    let resolved = super::fleets::prepare(flags)?;
    let surface = SurfaceOptions { view: view.then(|| std::net::SocketAddr::from(([127, 0, 0, 1], 0))) };
    let client = view.then(|| {
        let dir = resolved.out.clone();
        std::thread::spawn(move || page(dir, Duration::from_secs(60)))
    });
    let metrics = crate::live::run_with(&resolved, true, Some(&surface)).await.with_context(|| format!("fleet {label} failed"))?;
    let frames = match client {
        Some(client) => tokio::task::spawn_blocking(move || client.join().unwrap_or(0)).await.unwrap_or(0),
        None => 0,
    };
    if metrics.end_reason != "completed" {
        bail!("fleet {label} ended with {:?}; see {}", metrics.end_reason, resolved.out.display());
    }
    if view && frames == 0 {
        bail!("fleet {label}: the page read no frame; see {}", resolved.out.display());
    }
    let trace = std::fs::read_to_string(resolved.out.join("trace.jsonl")).unwrap_or_default();
    let beacon = trace
        .lines()
        .filter_map(|l| serde_json::from_str::<coord::trace::TraceRecord>(l).ok())
        .any(|r| matches!(r.event, TraceEvent::Fast(coord::coverage::fast::FastEvent::BeaconIssued { .. })));
    Ok((metrics.wall_ms as f64, beacon, frames))
}

/// `pairs` alternating pairs of runs, without then with the view (the order flips every pair).
pub async fn view_cost(transport: TransportKind, map: &str, robots: u16, pairs: usize, out: &Path) -> anyhow::Result<ViewResult> {
    let (mut without, mut with, mut ratios, mut frames_read) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut beacons = [0usize; 2];
    for pair in 0..pairs {
        let mut times = [0.0f64; 2];
        let order = if pair % 2 == 0 { [false, true] } else { [true, false] };
        for view in order {
            let label = format!("view-cost {transport} {map} {robots} robots pair {pair} {}", if view { "with view" } else { "without" });
            let dir = out.join(format!("pair-{pair}-{}", if view { "view" } else { "plain" }));
            let flags = Overrides {
                algorithm: Some("fast".into()),
                map: Some(map.into()),
                robots: Some(robots),
                transport: Some(transport),
                out: Some(dir),
                no_faults: true,
                json: true,
                timeout_s: Some(120),
                ..Overrides::default()
            };
            let (wall_ms, beacon, frames) = one_run(&label, &flags, view).await?;
            times[usize::from(view)] = wall_ms;
            beacons[usize::from(view)] += usize::from(beacon);
            if view {
                frames_read.push(frames);
            }
        }
        without.push(times[0]);
        with.push(times[1]);
        ratios.push(super::round2(times[1] / times[0].max(1.0)));
    }
    let without_view = Summary::of(&without, "ms", 1.0).context("no run without the view")?;
    let with_view = Summary::of(&with, "ms", 1.0).context("no run with the view")?;
    Ok(ViewResult {
        transport: transport.to_string(),
        map: map.into(),
        robots,
        pairs,
        ratio_of_medians: super::round2(with_view.p50 / without_view.p50.max(1.0)),
        without_view,
        with_view,
        pair_ratios: ratios,
        frames_read,
        runs_with_beacons: beacons,
        out: out.to_path_buf(),
    })
}
