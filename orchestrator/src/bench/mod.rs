//! `orchestrator bench`: what coordination costs on this machine, measured through the same
//! code paths a fleet uses, and written to `DIR/bench.json`.
//!
//! Five sections (schema in docs/interface.md, numbers in docs/results/benchmarks.md):
//! 1. `floor`: a ping-pong through `wire::transport::Mailbox` between this process and a copy of
//!    the orchestrator started as the hidden `orchestrator bench-echo` ([`floor`]), per
//!    transport, plus a bare-socket TCP ping-pong;
//! 2. `token_hop`: a fault-free live FAST fleet (office, 4 robots, `move_ms = 0`), the time from
//!    one `token_accepted` to the next and each holder's critical section;
//! 3. `ring`: FAST fleets of 2 to 32 robot processes, the ring round before a kill and the time
//!    from the kill until the survivors' ring has the token back;
//! 4. `formation`: a live STATE formation of 6 whose robot 2 is killed at convergence, the time
//!    until each survivor declares it dead;
//! 5. `view`: alternating pairs of a live FAST fleet without and with `--view` and one page
//!    reading its event stream ([`view`]), the wall time of each and the ratio of the medians;
//! 6. `scale`: whole simulated missions as maps and teams grow, each its own process (CPU time,
//!    peak memory), with fitted growth ([`scale`]).
//!
//! Nothing here asserts a timing: it measures and reports. It fails (non-zero exit) only when a
//! fleet or a peer cannot be run or does not produce the events a measurement needs. Fleets run
//! one at a time through the ordinary live hosts, which stop and reap every process and clean
//! iceoryx2's resources; every iceoryx2 fleet gets a fresh name.

pub mod fleets;
pub mod floor;
pub mod scale;
pub mod stats;
pub mod view;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use wire::transport::TransportKind;

use fleets::{FormationResult, HopResult, RingResult};
use floor::FloorResult;

/// The version of the `bench.json` layout.
pub const SCHEMA: &str = "mrc-bench/1";

/// `orchestrator bench` flags.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchFlags {
    /// The smoke-test variant (under ~2 minutes on 2 cores): fewer round trips, capped fleets,
    /// rings of 2 (iceoryx2) and 4 (TCP) only, a formation fleet on iceoryx2 only.
    #[arg(long)]
    pub quick: bool,
    /// Where `bench.json` and every fleet's artifacts (`fleets/<name>/`) go.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the bench.json object as the last stdout line.
    #[arg(long)]
    pub json: bool,
    /// Run only these sections (repeatable; default: all), e.g. `--only view`.
    #[arg(long, value_enum)]
    pub only: Vec<Section>,
    /// Only the `scale` section (whole simulated missions as maps and teams grow): the same as
    /// `--only scale`.
    #[arg(long)]
    pub scale: bool,
}

/// A section of the bench.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Section {
    /// The transport floor.
    Floor,
    /// The token hop of a fault-free FAST fleet.
    TokenHop,
    /// Ring rounds and recovery from a kill.
    Ring,
    /// A formation fleet's reaction to a kill.
    Formation,
    /// The live view's cost.
    View,
    /// Whole simulated missions as maps and teams grow.
    Scale,
}

/// What the bench measured: `bench.json`.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// [`SCHEMA`].
    pub schema: String,
    /// Whether `--quick` ran.
    pub quick: bool,
    /// The orchestrator's version (with its build commit when known).
    pub version: String,
    /// `git rev-parse HEAD` of the working directory, if it is a checkout.
    pub commit: Option<String>,
    /// `release` or `debug`: how the orchestrator was compiled.
    pub build: String,
    /// The machine.
    pub machine: Machine,
    /// Wall time of the whole bench, s.
    pub wall_s: f64,
    /// Section 1.
    pub floor: Vec<FloorResult>,
    /// Section 2.
    pub token_hop: Vec<HopResult>,
    /// Section 3.
    pub ring: Vec<RingResult>,
    /// Section 4.
    pub formation: Vec<FormationResult>,
    /// Section 5.
    pub view: Vec<view::ViewResult>,
    /// Section 6.
    pub scale: Vec<scale::ScaleResult>,
    /// Section 6's fitted growth.
    pub scale_growth: Vec<scale::GrowthFit>,
    /// Dimensionless comparisons of the above.
    pub ratios: Vec<Ratio>,
    /// Entries of /dev/shm present after the bench that were not before it: iceoryx2 resources
    /// a fleet failed to clean (or another user's, on a shared machine). Expected empty.
    pub dev_shm_new_entries: Vec<String>,
}

/// Facts about the machine the numbers come from.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// Logical CPUs available to this process (`nproc`).
    pub nproc: usize,
    /// `model name` from /proc/cpuinfo.
    pub cpu_model: Option<String>,
    /// `uname -r` (from /proc/sys/kernel/osrelease).
    pub kernel: Option<String>,
    /// The 1-minute load average when the bench started (other work on the machine).
    pub load_average_1m: Option<f64>,
}

/// One comparison: `numerator / denominator`, both named.
#[derive(Debug, Clone, Serialize)]
pub struct Ratio {
    /// What is compared.
    pub name: String,
    /// The quotient.
    pub value: f64,
    /// How it was computed.
    pub definition: String,
}

/// Runs the bench and returns the exit code.
pub fn execute(flags: &BenchFlags) -> anyhow::Result<ExitCode> {
    let started = Instant::now();
    let out = &flags.out;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let fleets_dir = out.join("fleets");
    let machine = machine();
    let say = |line: String| {
        if !flags.json {
            println!("{line}");
        }
    };
    say(format!(
        "bench{}: {} CPUs ({}), artifacts in {}",
        if flags.quick { " --quick" } else { "" },
        machine.nproc,
        machine.cpu_model.as_deref().unwrap_or("unknown CPU"),
        out.display()
    ));
    let plan = Plan::new(flags.quick);
    let only: Vec<Section> = flags.only.iter().copied().chain(flags.scale.then_some(Section::Scale)).collect();
    let runs = |section: Section| only.is_empty() || only.contains(&section);
    let shm_before = dev_shm();

    // Section 1 first, without fleets running: the bare socket without the async runtime.
    let mut floor_results = if runs(Section::Floor) { vec![floor::bare_tcp_floor(plan.round_trips, &logs)?] } else { Vec::new() };
    let runtime =
        tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("starting the async runtime")?;
    let (token_hop, ring, formation, view) = runtime.block_on(async {
        for kind in [TransportKind::Iceoryx2, TransportKind::Tcp].into_iter().filter(|_| runs(Section::Floor)) {
            say(format!("floor: {kind} Mailbox ping-pong, {} round trips per payload", plan.round_trips));
            floor_results.extend(floor::mailbox_floor(kind, plan.round_trips, &logs).await?);
        }
        let mut hops = Vec::new();
        for kind in [TransportKind::Iceoryx2, TransportKind::Tcp].into_iter().filter(|_| runs(Section::TokenHop)) {
            say(format!("token hop: FAST on {} with {} robots over {kind}", plan.map, 4));
            let dir = fleets_dir.join(format!("hop-{kind}-{}-4", plan.map));
            hops.push(fleets::token_hop(kind, plan.map, 4, plan.hop_iterations, &dir).await?);
        }
        let mut rings = Vec::new();
        for (kind, robots) in plan.rings.iter().filter(|_| runs(Section::Ring)) {
            say(format!("ring: FAST on {} with {robots} robots over {kind}, rank 1 killed at iteration {}", plan.map, plan.kill_at));
            let dir = fleets_dir.join(format!("ring-{kind}-{}-{robots}", plan.map));
            rings.push(fleets::ring(*kind, plan.map, *robots, plan.kill_at, plan.after_kill, &dir).await?);
        }
        let mut formations = Vec::new();
        for kind in plan.formation_transports.iter().filter(|_| runs(Section::Formation)) {
            say(format!("formation: STATE with 6 robots over {kind}, robot 2 killed at convergence"));
            let dir = fleets_dir.join(format!("formation-{kind}-state-6"));
            formations.push(fleets::formation(*kind, 6, &dir).await?);
        }
        let mut view = Vec::new();
        if runs(Section::View) {
            say(format!(
                "view: FAST on {} with 4 robots over iceoryx2, {} pairs without and with --view and one page",
                plan.map, plan.view_pairs
            ));
            view.push(view::view_cost(TransportKind::Iceoryx2, plan.map, 4, plan.view_pairs, &fleets_dir.join("view")).await?);
        }
        anyhow::Ok((hops, rings, formations, view))
    })?;
    drop(runtime);
    let (scale, scale_growth) = if runs(Section::Scale) {
        say(format!("scale: whole simulated missions, each its own process{}", if flags.quick { " (quick: small ones)" } else { "" }));
        scale::run(flags.quick, &out.join("scale"), &say)?
    } else {
        (Vec::new(), Vec::new())
    };
    let ratios = ratios(&floor_results, &token_hop);
    let report = BenchReport {
        schema: SCHEMA.into(),
        quick: flags.quick,
        version: crate::version(),
        commit: commit(),
        build: if cfg!(debug_assertions) { "debug" } else { "release" }.into(),
        machine,
        wall_s: (started.elapsed().as_secs_f64() * 10.0).round() / 10.0,
        floor: floor_results,
        token_hop,
        ring,
        formation,
        view,
        scale,
        scale_growth,
        ratios,
        dev_shm_new_entries: dev_shm().difference(&shm_before).cloned().collect(),
    };
    if !report.dev_shm_new_entries.is_empty() {
        eprintln!("orchestrator: warning: new entries in /dev/shm after the bench: {}", report.dev_shm_new_entries.join(", "));
    }
    let path = out.join("bench.json");
    let text = serde_json::to_string_pretty(&report).context("serialising bench.json")?;
    std::fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
    if flags.json {
        println!("{}", serde_json::to_string(&report).context("serialising bench.json")?);
    } else {
        println!("{}", summary(&report, &path));
    }
    Ok(ExitCode::SUCCESS)
}

/// What one variant runs.
struct Plan {
    round_trips: usize,
    map: &'static str,
    /// `None`: run the hop fleets to completion.
    hop_iterations: Option<u64>,
    rings: Vec<(TransportKind, u16)>,
    kill_at: u64,
    after_kill: u64,
    formation_transports: Vec<TransportKind>,
    view_pairs: usize,
}

impl Plan {
    fn new(quick: bool) -> Plan {
        use TransportKind::{Iceoryx2, Tcp};
        // The office map (50x50, 2196 free cells) holds 32 robots' start cells and, with the kill
        // at iteration 30, cannot be covered before it (32 robots make at most 960 moves by then).
        if quick {
            Plan {
                round_trips: 300,
                map: "office",
                hop_iterations: Some(60),
                rings: vec![(Iceoryx2, 2), (Tcp, 4)],
                kill_at: 12,
                after_kill: 5,
                formation_transports: vec![Iceoryx2],
                view_pairs: 2,
            }
        } else {
            let sizes = [2u16, 4, 8, 16, 32];
            Plan {
                round_trips: 5000,
                map: "office",
                hop_iterations: None,
                rings: [Iceoryx2, Tcp].iter().flat_map(|k| sizes.iter().map(move |n| (*k, *n))).collect(),
                kill_at: 30,
                // Long enough for the survivors a first ring left out to be readmitted (a ring of one
                // runs ten iterations in a few tens of milliseconds).
                after_kill: 100,
                formation_transports: vec![Iceoryx2, Tcp],
                view_pairs: 8,
            }
        }
    }
}

fn ratios(floor: &[FloorResult], hops: &[HopResult]) -> Vec<Ratio> {
    let mut ratios = Vec::new();
    let mailbox = |transport: &str, payload: &str| {
        floor.iter().find(|f| f.transport == transport && f.path == "mailbox" && f.payload == payload).map(|f| f.round_trip.p50_ms())
    };
    let hop = |transport: &str| hops.iter().find(|h| h.transport == transport).map(|h| h.hop.mean);
    let critical = |transport: &str| hops.iter().find(|h| h.transport == transport).map(|h| h.critical_section.mean);
    let transport_part = |transport: &str| hops.iter().find(|h| h.transport == transport).and_then(|h| h.token_transport).map(|t| t.ms);
    for transport in ["iceoryx2", "tcp"] {
        if let (Some(h), Some(f)) = (hop(transport), mailbox(transport, "fast-token")) {
            ratios.push(Ratio {
                name: format!("hop_vs_floor_{transport}"),
                // A hop is one way; the floor is a round trip.
                value: round2(h / (f / 2.0).max(1e-9)),
                definition: format!("token_hop mean / half the Mailbox fast-token round-trip p50 (one way), both {transport}"),
            });
            if let Some(c) = critical(transport) {
                ratios.push(Ratio {
                    name: format!("hop_transport_vs_floor_{transport}"),
                    value: round2((h - c).max(0.0) / (f / 2.0).max(1e-9)),
                    definition: format!(
                        "(token_hop mean - critical_section mean) / half the Mailbox fast-token round-trip p50, both {transport}: \
                         the hand-over part of a hop against the transport's one-way floor"
                    ),
                });
            }
        }
    }
    let bare = floor.iter().find(|f| f.path == "bare-socket").map(|f| f.round_trip.p50_ms());
    for transport in ["iceoryx2", "tcp"] {
        let Some(part) = transport_part(transport) else { continue };
        if let Some(f) = mailbox(transport, "fast-token") {
            ratios.push(Ratio {
                name: format!("token_transport_vs_floor_{transport}"),
                value: round2(part.p50 / (f / 2.0).max(1e-9)),
                definition: format!(
                    "token_transport p50 (holder encodes the token -> next holder is handed it) / half the Mailbox fast-token \
                     round-trip p50, both {transport}: the transport part of a hop against the same path's one-way floor"
                ),
            });
        }
        if let (Some(b), "tcp") = (bare, transport) {
            ratios.push(Ratio {
                name: "token_transport_vs_bare_tcp".into(),
                value: round2(part.p50 / (b / 2.0).max(1e-9)),
                definition: "token_transport p50 / half the bare-socket 256-byte round-trip p50, tcp".into(),
            });
        }
    }
    if let (Some(i), Some(t)) = (hop("iceoryx2"), hop("tcp")) {
        ratios.push(Ratio {
            name: "hop_iceoryx2_vs_tcp".into(),
            value: round2(i / t.max(1e-9)),
            definition: "token_hop mean, iceoryx2 / tcp".into(),
        });
    }
    if let (Some(i), Some(t)) = (mailbox("iceoryx2", "256-byte"), mailbox("tcp", "256-byte")) {
        ratios.push(Ratio {
            name: "floor_iceoryx2_vs_tcp".into(),
            value: round2(i / t.max(1e-9)),
            definition: "Mailbox 256-byte round-trip p50, iceoryx2 / tcp".into(),
        });
    }
    if let (Some(m), Some(b)) = (mailbox("tcp", "256-byte"), bare) {
        ratios.push(Ratio {
            name: "mailbox_vs_bare_tcp".into(),
            value: round2(m / b.max(1e-9)),
            definition: "Mailbox 256-byte round-trip p50 / bare-socket 256-byte round-trip p50, tcp".into(),
        });
    }
    ratios
}

fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

fn machine() -> Machine {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpu_model = cpuinfo
        .lines()
        .find_map(|line| line.strip_prefix("model name").and_then(|rest| rest.split_once(':')).map(|(_, model)| model.trim().to_owned()));
    Machine {
        nproc: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        cpu_model,
        kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease").ok().map(|s| s.trim().to_owned()),
        load_average_1m: std::fs::read_to_string("/proc/loadavg").ok().and_then(|s| s.split_whitespace().next()?.parse().ok()),
    }
}

/// The names in /dev/shm (empty where it cannot be read).
fn dev_shm() -> std::collections::BTreeSet<String> {
    std::fs::read_dir("/dev/shm")
        .map(|entries| entries.filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned())).collect())
        .unwrap_or_default()
}

fn commit() -> Option<String> {
    let output = std::process::Command::new("git").args(["rev-parse", "HEAD"]).stderr(std::process::Stdio::null()).output().ok()?;
    let text = String::from_utf8(output.stdout).ok()?;
    (output.status.success() && !text.trim().is_empty()).then(|| text.trim().to_owned())
}

/// The human summary table.
pub fn summary(report: &BenchReport, path: &Path) -> String {
    let mut lines = vec![format!(
        "bench ({} build, {} CPUs, {}) in {:.1} s",
        report.build,
        report.machine.nproc,
        report.machine.cpu_model.as_deref().unwrap_or("unknown CPU"),
        report.wall_s
    )];
    lines.push(format!("{:<48} {:>7} {:>10} {:>10} {:>10}", "measurement", "samples", "p50", "p99", "mean"));
    let row = |name: String, s: &stats::Summary| {
        format!("{name:<48} {:>7} {:>7.3} {:<2} {:>7.3} {:<2} {:>7.3} {:<2}", s.samples, s.p50, s.unit, s.p99, s.unit, s.mean, s.unit)
    };
    for f in &report.floor {
        lines.push(row(format!("floor {} {} {} ({} B)", f.transport, f.path, f.payload, f.frame_bytes), &f.round_trip));
    }
    for h in &report.token_hop {
        lines.push(row(format!("token hop {} {} robots ({})", h.transport, h.robots, h.end_reason), &h.hop));
        lines.push(row(format!("critical section {} {} robots", h.transport, h.robots), &h.critical_section));
        if let Some(t) = &h.token_transport {
            lines.push(format!(
                "{:<44} mean {:.3} ms  p50 {:.3}  p95 {:.3}  max {:.3}  ({} tokens)",
                format!("token transport {} {} robots", h.transport, h.robots),
                t.ms.mean,
                t.ms.p50,
                t.ms.p95,
                t.ms.max,
                t.tokens
            ));
        }
    }
    for r in &report.ring {
        lines.push(row(format!("ring round {} {} robots", r.transport, r.robots), &r.ring_round));
        lines.push(row(format!("kill to token back {} {} robots", r.transport, r.robots), &r.kill_to_token_back));
        if r.first_ring_members != usize::from(r.robots) - 1 {
            let full = r.kill_to_full_ring_token_back.as_ref().map_or("never".to_owned(), |s| format!("{:.0} ms", s.mean));
            lines.push(format!(
                "  (the first ring had {} of {} survivors; {} rings formed; token back in a ring of all survivors: {full})",
                r.first_ring_members,
                r.robots - 1,
                r.rings_formed_after_kill
            ));
        }
    }
    for f in &report.formation {
        lines.push(row(format!("formation {} {}: kill to a survivor's notice", f.transport, f.robots), &f.kill_to_survivor_notice));
        lines.push(row(format!("formation {} {}: kill to all noticed", f.transport, f.robots), &f.kill_to_all_noticed));
    }
    for v in &report.view {
        lines.push(row(format!("run without the view {} {} robots", v.transport, v.robots), &v.without_view));
        lines.push(row(format!("run with the view and a page {} {} robots", v.transport, v.robots), &v.with_view));
        lines.push(format!(
            "  view cost: median with / without {:.2} over {} pairs (pairs {:?}; runs with a beacon: {} without, {} with)",
            v.ratio_of_medians, v.pairs, v.pair_ratios, v.runs_with_beacons[0], v.runs_with_beacons[1]
        ));
    }
    if !report.scale.is_empty() {
        lines.push(format!(
            "{:<34} {:>9} {:>10} {:>9} {:>9} {:>10} {:>11}",
            "scale run", "steps", "moves", "wall s", "CPU s", "peak MiB", "µs/move"
        ));
    }
    for r in &report.scale {
        lines.push(format!(
            "{:<34} {:>9} {:>10} {:>9.2} {:>9.2} {:>10.1} {:>11.2}{}",
            r.name,
            r.steps,
            r.moves,
            r.wall_s,
            r.cpu_s,
            r.peak_rss_kib as f64 / 1024.0,
            r.cpu_us_per_move,
            if r.completed { String::new() } else { format!("  ({})", r.end_reason) }
        ));
    }
    for g in &report.scale_growth {
        lines.push(format!("growth {}: exponent {:.2} over {} points", g.name, g.exponent, g.points));
    }
    for r in &report.ratios {
        lines.push(format!("ratio {:<42} {:>8.2}  ({})", r.name, r.value, r.definition));
    }
    lines.push(format!("wrote {}", path.display()));
    lines.join("\n")
}
