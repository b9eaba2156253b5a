//! The live view in a real browser: headless Chromium (Debian's `chromium` and
//! `chromium-driver`, which .ci/run installs when missing) driven over the W3C WebDriver
//! protocol through `chromedriver`. One test reads what the page displays and checks it against
//! the run's trace; one clicks a robot's kill button and checks that its process is gone and
//! the run still completes; one pauses and resumes a run with the page's buttons; and one
//! replays a 100-robot run on a 200x200 map at 10x, pauses and seeks it, and reports how
//! responsive the page stayed (animation-frame gaps, click to effect); one shows a formation run
//! and kills one of its robots; and one follows a partition run to its final parts.
//!
//! The WebDriver client is the few calls these tests make (new session, navigate, execute a
//! script, find and click an element, screenshot, delete the session) over HTTP/1.1 with std's
//! `TcpStream`, rather than fantoccini: it keeps a WebDriver crate's dependency tree (hyper's
//! client, url, time, icu) out of the workspace build for six JSON requests.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine;
use coord::coverage::fast::FastEvent;
use coord::grid::Cell;
use coord::trace::{HostEvent, TraceEvent, TraceRecord};
use fleet_tests::*;
use serde_json::{json, Value};

const LIMIT: Duration = Duration::from_secs(180);
const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// One HTTP/1.1 request; the JSON body of the answer, read by its `Content-Length` (chromedriver
/// keeps the connection open whatever the request says) or, chunked, to its last chunk.
fn http_json(port: u16, method: &str, path: &str, body: Option<&Value>) -> Value {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    write!(
        stream,
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut reader = BufReader::new(stream);
    let mut head = String::new();
    loop {
        let mut line = String::new();
        if reader.read_line(&mut line).unwrap() == 0 || line == "\r\n" {
            break;
        }
        head.push_str(&line);
    }
    let lower = head.to_ascii_lowercase();
    let length = lower.lines().find_map(|l| l.strip_prefix("content-length:")).map(|v| v.trim().parse::<usize>().unwrap());
    let payload = match length {
        Some(length) => {
            let mut bytes = vec![0; length];
            reader.read_exact(&mut bytes).unwrap();
            String::from_utf8(bytes).unwrap()
        }
        None if lower.contains("transfer-encoding: chunked") => {
            let mut out = Vec::new();
            loop {
                let mut size = String::new();
                reader.read_line(&mut size).unwrap();
                let size = usize::from_str_radix(size.trim(), 16).unwrap();
                let mut chunk = vec![0; size + 2];
                reader.read_exact(&mut chunk).unwrap();
                if size == 0 {
                    break;
                }
                out.extend_from_slice(&chunk[..size]);
            }
            String::from_utf8(out).unwrap()
        }
        None => {
            let mut rest = String::new();
            let _ = reader.read_to_string(&mut rest);
            rest
        }
    };
    serde_json::from_str(&payload).unwrap_or_else(|e| panic!("chromedriver answered {head}\n{payload}\n({e})"))
}

/// A chromedriver this test started, with one headless Chromium session; both end on drop.
struct Browser {
    driver: Child,
    port: u16,
    session: String,
    profile: PathBuf,
}

impl Browser {
    fn start(label: &str) -> Browser {
        for path in [CHROMIUM, CHROMEDRIVER] {
            assert!(Path::new(path).is_file(), "{path} is missing: install Debian's chromium and chromium-driver (.ci/run does)");
        }
        let started = Instant::now();
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let driver = Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver");
        let deadline = Instant::now() + Duration::from_secs(20);
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(Instant::now() < deadline, "chromedriver did not listen on {port}");
            std::thread::sleep(Duration::from_millis(50));
        }
        let profile = fresh_out(&format!("chromium-{label}"));
        std::fs::create_dir_all(&profile).unwrap();
        let args = [
            "--headless".to_owned(),
            "--no-sandbox".to_owned(),
            "--disable-gpu".to_owned(),
            "--disable-background-networking".to_owned(),
            "--disable-component-update".to_owned(),
            "--no-first-run".to_owned(),
            "--window-size=1400,1000".to_owned(),
            format!("--user-data-dir={}", profile.display()),
        ];
        let caps = json!({"capabilities": {"alwaysMatch": {"goog:chromeOptions": {"binary": CHROMIUM, "args": args}}}});
        let answer = http_json(port, "POST", "/session", Some(&caps));
        let session = answer["value"]["sessionId"].as_str().unwrap_or_else(|| panic!("no session: {answer}")).to_owned();
        eprintln!("chromium session {session} up after {:?}", started.elapsed());
        Browser { driver, port, session, profile }
    }

    fn call(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        let answer = http_json(self.port, method, &format!("/session/{}{path}", self.session), body.as_ref());
        assert!(answer["value"].get("error").is_none(), "WebDriver {method} {path}: {answer}");
        answer["value"].clone()
    }

    fn goto(&self, url: &str) {
        self.call("POST", "/url", Some(json!({ "url": url })));
    }

    fn script(&self, body: &str) -> Value {
        self.call("POST", "/execute/sync", Some(json!({ "script": body, "args": [] })))
    }

    fn click(&self, css: &str) {
        let element = self.call("POST", "/element", Some(json!({ "using": "css selector", "value": css })));
        let id = element.as_object().and_then(|o| o.values().next()).and_then(Value::as_str).unwrap().to_owned();
        self.call("POST", &format!("/element/{id}/click"), Some(json!({})));
    }

    fn screenshot(&self) -> Vec<u8> {
        let data = self.call("GET", "/screenshot", None);
        base64::engine::general_purpose::STANDARD.decode(data.as_str().unwrap()).unwrap()
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        // The session first, so that chromedriver closes its Chromium; then the driver itself.
        let _ = std::panic::catch_unwind(|| http_json(self.port, "DELETE", &format!("/session/{}", self.session), None));
        let _ = self.driver.kill();
        let _ = self.driver.wait();
        let _ = std::fs::remove_dir_all(&self.profile);
    }
}

/// What the page shows, read in one script so that every field is of the same frame.
const READ_PAGE: &str = r#"
const t = id => document.getElementById(id).textContent;
return { rows: document.querySelectorAll('#robots tr').length, iteration: t('iteration'), coverage: t('coverage'),
         token: t('token'), ring: t('ring'), records: t('records'), alive: t('alive'), message: t('message'),
         state: t('run-state'), position: t('position'), kind: t('kind'), frontier: t('frontier'), stats: window.viewStats };
"#;

fn start_run(label: &str) -> (KillOnDrop, PathBuf, String) {
    let out = fresh_out(label);
    let child = spawn_orchestrator(&[
        "run",
        "--map",
        "office",
        "--robots",
        "4",
        "--move-ms",
        "20",
        "--seed",
        "5",
        "--out",
        out.to_str().unwrap(),
        "--json",
        "--view",
    ]);
    let url = wait_for_file(&out.join("view.url")).trim().to_owned();
    (child, out, url)
}

/// Waits (bounded) until `ready` holds for what the page shows, and returns that.
fn wait_for_page(browser: &Browser, what: &str, ready: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + Duration::from_secs(40);
    loop {
        let page = browser.script(READ_PAGE);
        if ready(&page) {
            return page;
        }
        assert!(Instant::now() < deadline, "the page never showed {what}: {page}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The trace's picture after its first `n` records, by the page's rules: iteration, visited
/// cells, and the token as the page words it.
fn picture(trace: &[TraceRecord], n: usize, starts: &[Cell]) -> (u64, usize, String) {
    let mut visited: BTreeSet<Cell> = starts.iter().copied().collect();
    let (mut iteration, mut holder, mut to) = (0u64, None::<u16>, None::<u16>);
    for record in &trace[..n] {
        let rank = record.rank.map(|r| r.0);
        match &record.event {
            TraceEvent::Host(HostEvent::Moved { to: cell, round, .. }) => {
                visited.insert(*cell);
                iteration = iteration.max(*round);
            }
            TraceEvent::Host(HostEvent::Killed { .. } | HostEvent::Excluded { .. }) if holder == rank => holder = None,
            TraceEvent::Fast(FastEvent::RoundStarted { round }) => iteration = iteration.max(*round),
            TraceEvent::Fast(FastEvent::TokenAccepted { .. }) => (holder, to) = (rank, None),
            TraceEvent::Fast(FastEvent::TokenReleased { to: next, .. }) => {
                if holder == rank {
                    holder = None;
                }
                to = Some(next.0);
            }
            _ => {}
        }
    }
    let token = match (holder, to) {
        (Some(r), _) => format!("robot {r}"),
        (None, Some(r)) => format!("in flight to robot {r}"),
        (None, None) => "-".to_owned(),
    };
    (iteration, visited.len(), token)
}

fn starts_of(out: &Path) -> Vec<Cell> {
    let text = std::fs::read_to_string(out.join("config.resolved.toml")).unwrap();
    // `starts = [\n    [R, C],\n ...\n]`: everything up to the closing bracket at a line's start.
    let from = text.find("\nstarts = [").expect("starts in config.resolved.toml");
    let list = &text[from + "\nstarts = [".len()..];
    let list = &list[..list.find("\n]\n").expect("the end of starts")];
    let numbers: Vec<u16> = list.split(|c: char| !c.is_ascii_digit()).filter(|s| !s.is_empty()).map(|s| s.parse().unwrap()).collect();
    numbers.chunks(2).map(|p| Cell::new(p[0], p[1])).collect()
}

#[test]
fn chromium_shows_the_robots_coverage_and_token_holder_of_the_trace() {
    let _guard = fleet_lock();
    // The browser first: Chromium can take long to start on a loaded machine, and the run must
    // still be going when the page loads.
    let browser = Browser::start("shows");
    let (mut child, out, url) = start_run("browser-shows");
    browser.goto(&url);
    let page = wait_for_page(&browser, "a run under way", |p| {
        p["rows"] == 4
            && p["records"].as_str().and_then(|r| r.parse::<u64>().ok()).is_some_and(|r| r > 0)
            && p["iteration"].as_str().and_then(|i| i.parse::<u64>().ok()).is_some_and(|i| i >= 20)
    });
    let shot = browser.screenshot();
    assert!(shot.starts_with(b"\x89PNG"), "a PNG screenshot");
    let artifact = Path::new(env!("CARGO_TARGET_TMPDIR")).join("view-screenshot.png");
    std::fs::write(&artifact, &shot).unwrap();
    println!("screenshot of the live view: {}", artifact.display());
    drop(browser);

    let output = wait_output(&mut child, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    let trace = read_trace(&out);
    let records: usize = page["records"].as_str().unwrap().parse().unwrap();
    assert!(records <= trace.len());
    let (iteration, visited, token) = picture(&trace, records, &starts_of(&out));
    let free = metrics["free_cells"].as_u64().unwrap();
    assert_eq!(page["iteration"], iteration.to_string(), "the displayed iteration is the trace's after {records} records");
    let coverage = format!("{:.1}% ({visited} of {free})", 100.0 * visited as f64 / free as f64);
    assert_eq!(page["coverage"], coverage, "the displayed coverage is the trace's at that iteration");
    assert_eq!(page["token"], token, "the displayed token holder is the trace's");
    assert_eq!(page["alive"], "4 of 4");
    assert!(page["ring"].as_str().unwrap().starts_with("0 → 1 → 2 → 3"), "{page}");
    assert_eq!(page["kind"], "LIVE", "the panel says the page shows a live run");
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_kill_button_kills_the_robot_and_the_run_still_completes() {
    let _guard = fleet_lock();
    let browser = Browser::start("kill");
    let (mut child, out, url) = start_run("browser-kill");
    let victim = wait_for_pid(&out, Some(2));
    browser.goto(&url);
    wait_for_page(&browser, "four robots", |p| {
        p["rows"] == 4 && p["iteration"].as_str().and_then(|i| i.parse::<u64>().ok()).is_some_and(|i| i >= 10)
    });
    browser.click("#robots tr:nth-child(3) button");
    let page = wait_for_page(&browser, "the kill's answer", |p| p["message"].as_str().is_some_and(|m| !m.is_empty()));
    assert_eq!(page["message"], "killed robot 2", "{page}");
    assert!(!process_exists(victim), "robot 2's process (pid {victim}) is gone once the kill is answered");
    wait_for_page(&browser, "robot 2 down", |p| p["alive"] == "3 of 4");
    drop(browser);

    let output = wait_output(&mut child, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["cells_unvisited"], 0);
    let failures = metrics["failures"].as_array().unwrap();
    assert_eq!(failures.len(), 1, "{metrics}");
    assert_eq!(failures[0]["rank"], 2);
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

fn number(page: &Value, key: &str) -> u64 {
    page[key].as_str().and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("{key} is not a number: {page}"))
}

#[test]
fn the_pause_button_stops_the_fleet_and_resume_lets_it_finish_without_a_recovery() {
    let _guard = fleet_lock();
    let browser = Browser::start("pause");
    let (mut child, out, url) = start_run("browser-pause");
    browser.goto(&url);
    wait_for_page(&browser, "a run under way", |p| p["rows"] == 4 && number(p, "iteration") >= 10);
    browser.click("#pause");
    let paused = wait_for_page(&browser, "the pause", |p| p["state"] == "paused");
    // What was in flight at the pause lands; after that nothing moves.
    std::thread::sleep(Duration::from_millis(400));
    let before = browser.script(READ_PAGE);
    std::thread::sleep(Duration::from_millis(1500));
    let after = browser.script(READ_PAGE);
    assert_eq!((&before["iteration"], &before["coverage"]), (&after["iteration"], &after["coverage"]), "the fleet moved while paused");
    assert!(number(&after, "iteration") <= number(&paused, "iteration") + 1, "{paused} {after}");
    browser.click("#resume");
    wait_for_page(&browser, "the run going on", |p| p["state"] != "paused");
    drop(browser);

    let output = wait_output(&mut child, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    assert_eq!(metrics["cells_unvisited"], 0);
    assert_eq!(metrics["excluded"], json!([]), "{metrics}");
    assert_eq!(metrics["failures"], json!([]), "{metrics}");
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

/// A 200x200 map: open floor with walls that leave doors, so the robots spread over rooms.
/// Whether cell (r, c) of [`big_map`] is a wall.
fn big_map_wall(r: i32, c: i32) -> bool {
    (c % 40 == 20 && r % 50 > 8) || (r % 50 == 25 && c % 40 > 8 && c % 40 < 32)
}

/// The page's frontier after the trace's first `n` records, by its display rule: the free cells
/// not visited among the 8 neighbours of a visited cell.
fn frontier_of(trace: &[TraceRecord], n: usize, starts: &[Cell], rows: i32, cols: i32, wall: impl Fn(i32, i32) -> bool) -> usize {
    let mut visited: BTreeSet<(i32, i32)> = starts.iter().map(|c| (i32::from(c.row), i32::from(c.col))).collect();
    for record in &trace[..n] {
        if let TraceEvent::Host(HostEvent::Moved { to, .. }) = &record.event {
            visited.insert((i32::from(to.row), i32::from(to.col)));
        }
    }
    let mut frontier = BTreeSet::new();
    for &(r, c) in &visited {
        for (dr, dc) in (-1..=1).flat_map(|dr| (-1..=1).map(move |dc| (dr, dc))) {
            let (rr, cc) = (r + dr, c + dc);
            if (0..rows).contains(&rr) && (0..cols).contains(&cc) && !wall(rr, cc) && !visited.contains(&(rr, cc)) {
                frontier.insert((rr, cc));
            }
        }
    }
    frontier.len()
}

fn big_map(path: &Path) {
    let mut text = String::from("type octile\nheight 200\nwidth 200\nmap\n");
    for r in 0..200 {
        for c in 0..200 {
            text.push(if big_map_wall(r, c) { '@' } else { '.' });
        }
        text.push('\n');
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn a_replay_of_100_robots_on_a_200x200_map_at_10x_stays_responsive_and_seeks() {
    // No fleet: a simulated run, then its replay.
    let dir = fresh_out("replay-big");
    std::fs::create_dir_all(&dir).unwrap();
    let map = dir.join("big.map");
    big_map(&map);
    let run = dir.join("run");
    let run_s = run.to_str().unwrap().to_owned();
    let simulated =
        orchestrator(&["simulate", "--map", map.to_str().unwrap(), "--robots", "100", "--seed", "1", "--out", &run_s, "--json"], LIMIT);
    let metrics = metrics_of(&simulated);
    assert!(simulated.status.success(), "{metrics}");
    let trace = read_trace(&run);
    let starts = starts_of(&run);
    assert_eq!(starts.len(), 100);

    let browser = Browser::start("replay");
    let mut replay = KillOnDrop(
        Command::new(bin("orchestrator"))
            .args(["replay", &run_s, "--speed", "10", "--stay"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let url = wait_for_file_within(&run.join("view.url"), Duration::from_secs(60)).trim().to_owned();
    browser.goto(&url);
    let under_way = wait_for_page(&browser, "the replay under way", |p| p["rows"] == 100 && number(p, "iteration") >= 20);
    assert_eq!(under_way["kind"], "REPLAY", "the panel says the page shows a replay");
    // Let it play at 10x for a while, then pause with the button.
    std::thread::sleep(Duration::from_secs(2));
    browser.click("#pause");
    let paused = wait_for_page(&browser, "the pause", |p| p["state"] == "paused");
    std::thread::sleep(Duration::from_millis(600));
    let still = browser.script(READ_PAGE);
    assert_eq!(paused["records"], still["records"], "a paused replay folds in nothing");

    // Seek back to iteration 150: the page shows the trace's picture there.
    browser.script("document.getElementById('seek-to').value = 150; return null;");
    browser.click("#seek");
    let seeked = wait_for_page(&browser, "iteration 150", |p| p["iteration"] == "150" && p["state"] == "paused");
    let records: usize = seeked["records"].as_str().unwrap().parse().unwrap();
    let (iteration, visited, token) = picture(&trace, records, &starts);
    let free = metrics["free_cells"].as_u64().unwrap();
    assert_eq!(seeked["iteration"], iteration.to_string());
    assert_eq!(seeked["coverage"], format!("{:.1}% ({visited} of {free})", 100.0 * visited as f64 / free as f64));
    assert_eq!(seeked["token"], token);
    let frontier = frontier_of(&trace, records, &starts, 200, 200, big_map_wall);
    assert!(frontier > 0);
    assert!(
        seeked["frontier"].as_str().unwrap().starts_with(&format!("{frontier} cells")),
        "the page's frontier is the trace's at iteration 150 ({frontier} cells): {}",
        seeked["frontier"]
    );
    let shot = browser.screenshot();
    let artifact = Path::new(env!("CARGO_TARGET_TMPDIR")).join("replay-100-robots.png");
    std::fs::write(&artifact, &shot).unwrap();
    println!("screenshot of the replay: {}", artifact.display());

    // Play on from there, at 10x, for a few seconds, and read how smoothly the page kept up.
    browser.click("#resume");
    wait_for_page(&browser, "the replay going on", |p| p["state"] != "paused");
    std::thread::sleep(Duration::from_secs(4));
    browser.click("#pause");
    let end = wait_for_page(&browser, "the second pause", |p| p["state"] == "paused");
    let stats = &end["stats"];
    let clicks: Vec<f64> = stats["clickToEffectMs"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    println!(
        "replay of 100 robots on 200x200 at 10x: click to effect {clicks:?} ms (pause, seek, resume, pause); animation frames {}, largest gap {:.0} ms, gaps over 50 ms {}",
        stats["animationFrames"], stats["maxGapMs"].as_f64().unwrap(), stats["gapsOver50ms"]
    );
    assert_eq!(clicks.len(), 4, "every click took effect: {stats}");
    // A sanity bound only: a page that took this long to answer a click would be unusable.
    assert!(clicks.iter().all(|ms| *ms < 10_000.0), "{clicks:?}");
    drop(browser);

    send_signal(replay.id(), libc::SIGTERM);
    let deadline = Instant::now() + Duration::from_secs(20);
    while replay.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "the replay did not end on SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(replay.wait().unwrap().success());
    assert!(!run.join("view.url").exists(), "the replay removes its view.url");
    assert!(!run.join("control.json").exists(), "the replay removes its control.json");
    let _ = std::fs::remove_dir_all(&dir);
}

/// What the formation page shows, read in one script.
const READ_FORMATION_PAGE: &str = r#"
const t = id => document.getElementById(id).textContent;
return { rows: document.querySelectorAll('#robots tr').length, time: t('time'), activations: t('activations'),
         alive: t('alive'), gap: t('gap'), records: t('records'), message: t('message'), title: t('title'),
         pause_buttons: document.querySelectorAll('#pause, #resume').length, kind: t('kind'), stats: window.viewStats };
"#;

/// A live formation run with `--view`: the page shows the team, the SEC's gap error and the
/// activations of the trace at the displayed line count, has no pause button (formation nodes
/// take no pause), and its kill button kills the robot's process through the control path while
/// the survivors still converge.
#[test]
fn chromium_shows_a_formation_run_and_kills_one_of_its_robots() {
    let _guard = fleet_lock();
    let browser = Browser::start("formation");
    let out = fresh_out("browser-formation");
    let mut child = spawn_orchestrator(&[
        "run",
        "--mission",
        "formation",
        "--algorithm",
        "dk",
        "--robots",
        "8",
        "--diameter",
        "1",
        "--placement",
        "random",
        "--seed",
        "4",
        // Slow enough that the page loads and the click lands before the formation converges.
        "--speedup",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--json",
        "--view",
    ]);
    let url = wait_for_file(&out.join("view.url")).trim().to_owned();
    browser.goto(&url);
    let number = |p: &Value, key: &str| p[key].as_str().and_then(|r| r.parse::<u64>().ok()).unwrap_or(0);
    let wait = |what: &str, ready: &dyn Fn(&Value) -> bool| {
        let deadline = Instant::now() + Duration::from_secs(40);
        loop {
            let page = browser.script(READ_FORMATION_PAGE);
            if ready(&page) {
                return page;
            }
            assert!(Instant::now() < deadline, "the page never showed {what}: {page}");
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    let page = wait("a formation under way", &|p| p["rows"] == 8 && number(p, "activations") > 0);
    assert_eq!(page["pause_buttons"], 0, "a formation run has no pause button");
    assert_eq!(page["kind"], "LIVE", "the panel says the page shows a live run");
    assert!(page["gap"].as_str().unwrap().ends_with("(tolerance 0.02)"), "the SEC's gap error is shown: {page}");
    let shot = browser.screenshot();
    assert!(shot.starts_with(b"\x89PNG"));
    let artifact = Path::new(env!("CARGO_TARGET_TMPDIR")).join("view-formation.png");
    std::fs::write(&artifact, &shot).unwrap();
    println!("screenshot of the formation view: {}", artifact.display());

    let pids = fleet_pids(&out);
    let victim = 3usize;
    let fleet: Value = serde_json::from_str(&std::fs::read_to_string(out.join("fleet.json")).unwrap()).unwrap();
    let victim_pid = fleet.as_array().unwrap().iter().find(|e| e["rank"] == victim).unwrap()["pid"].as_u64().unwrap() as u32;
    assert!(pids.contains(&victim_pid));
    browser.click(&format!("#robots tr:nth-child({}) button", victim + 1));
    let page = wait("the kill's answer", &|p| !p["message"].as_str().unwrap_or("").is_empty());
    assert_eq!(page["message"], format!("killed robot {victim}"), "{page}");
    assert!(!process_exists(victim_pid), "robot {victim}'s process is gone");
    wait("the kill", &|p| p["alive"] == "7 of 8");
    drop(browser);

    let output = wait_output(&mut child, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "the survivors converge: {metrics}");
    assert_eq!(metrics["final_positions"].as_array().unwrap().len(), 7);
    let trace: Vec<Value> =
        std::fs::read_to_string(out.join("trace.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(trace.iter().any(|l| l["event"] == "killed" && l["robot"] == victim), "the kill is in the trace");
    // What the page showed is the trace's first `records` lines.
    let records = number(&page, "records") as usize;
    assert!(records <= trace.len());
    let started = trace[..records].iter().filter(|l| l["event"] == "activation_started").count();
    assert_eq!(number(&page, "activations"), started as u64, "the displayed activations are the trace's after {records} lines");
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}

/// What the partition page shows, read in one script.
const READ_PARTITION_PAGE: &str = r#"
const t = id => document.getElementById(id).textContent;
return { robots: document.querySelectorAll('#robots tr').length, parts: document.querySelectorAll('#parts tr').length,
         finished: t('finished'), stages: t('stages'), final: t('final'), kind: t('kind'), ended: t('ended') };
"#;

/// A live partition run with `--view`: the page follows the fleet's part and then the central
/// steps to the final parts, which it lists as metrics.json has them.
#[test]
fn chromium_shows_a_partition_run_to_its_final_parts() {
    let _guard = fleet_lock();
    let browser = Browser::start("partition");
    let out = fresh_out("browser-partition");
    let map = test_map("room-32-32-4.map");
    let mut child = spawn_orchestrator(&[
        "run",
        "--mission",
        "partition",
        "--map",
        map.to_str().unwrap(),
        "--robots",
        "3",
        "--seed",
        "5",
        // Slow enough for the page to load while the robots disperse.
        "--speedup",
        "100",
        "--out",
        out.to_str().unwrap(),
        "--json",
        "--view",
    ]);
    let url = wait_for_file(&out.join("view.url")).trim().to_owned();
    browser.goto(&url);
    let output = wait_output(&mut child, LIMIT);
    let metrics = metrics_of(&output);
    assert!(output.status.success(), "{metrics}");
    // The page keeps what the stream last said once the run has closed it.
    let deadline = Instant::now() + Duration::from_secs(20);
    let page = loop {
        let page = browser.script(READ_PARTITION_PAGE);
        if page["final"].as_str().is_some_and(|f| f.ends_with("parts")) {
            break page;
        }
        assert!(Instant::now() < deadline, "the page never showed the final parts: {page}");
        std::thread::sleep(Duration::from_millis(100));
    };
    let parts = metrics["parts"].as_array().unwrap().len();
    assert_eq!(page["final"], format!("{parts} parts"), "{page}");
    assert_eq!(page["parts"], parts, "one row per part");
    assert_eq!(page["robots"], 3);
    assert_eq!(page["kind"], "LIVE");
    for stage in metrics["stage_ms"].as_array().unwrap().iter().map(|s| s["stage"].as_str().unwrap()).filter(|s| *s != "robots") {
        assert!(page["stages"].as_str().unwrap().contains(stage), "the page lists step {stage}: {page}");
    }
    let shot = browser.screenshot();
    assert!(shot.starts_with(b"\x89PNG"));
    let artifact = Path::new(env!("CARGO_TARGET_TMPDIR")).join("view-partition.png");
    std::fs::write(&artifact, &shot).unwrap();
    println!("screenshot of the partition view: {}", artifact.display());
    drop(browser);
    assert_fleet_gone(&out);
    let _ = std::fs::remove_dir_all(&out);
}
