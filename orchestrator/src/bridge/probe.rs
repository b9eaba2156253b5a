//! `orchestrator bridge probe PORT`: checks a robot before a run, as a lab does by hand. It asks
//! the firmware's version (a robot that does not answer `V` is not running SerCom), reads the
//! proximity sensors and the step counters, nudges both wheels forward for a moment, stops them,
//! and reports how far each counter moved, so a dead motor or a swapped wheel shows.

use std::path::PathBuf;
use std::time::Duration;

use bridge::sercom::{Reply, Request};
use serde::Serialize;

use bridge_serial::{self as link, LinkError};

/// `orchestrator bridge probe` flags.
#[derive(Debug, Clone, clap::Args)]
pub struct ProbeFlags {
    /// The robot's serial port (`/dev/rfcomm0`, `/dev/ttyUSB0`, or an emulator's link).
    pub port: PathBuf,
    /// Wheel speed of the nudge, steps/s.
    #[arg(long, default_value_t = 200)]
    pub nudge_speed: i32,
    /// How long the nudge lasts, milliseconds.
    #[arg(long, default_value_t = 250)]
    pub nudge_ms: u64,
    /// How long to wait for each reply, milliseconds.
    #[arg(long, default_value_t = 1000)]
    pub reply_ms: u64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// What the probe found.
#[derive(Debug, Clone, Serialize)]
pub struct ProbeReport {
    /// The port.
    pub port: String,
    /// The firmware's version text.
    pub version: String,
    /// The proximity readings.
    pub proximity: Vec<i32>,
    /// Counter steps the left and right wheel moved during the nudge.
    pub nudge_steps: [i64; 2],
}

/// Probes the robot and prints the report.
pub fn execute(flags: &ProbeFlags) -> anyhow::Result<()> {
    let report = probe(flags)?;
    if flags.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("port {}: {}", report.port, report.version);
        println!("proximity: {:?}", report.proximity);
        println!(
            "nudge of {} ms at {} steps/s: left {} steps, right {} steps",
            flags.nudge_ms, flags.nudge_speed, report.nudge_steps[0], report.nudge_steps[1]
        );
    }
    Ok(())
}

/// Probes the robot on `flags.port`.
pub fn probe(flags: &ProbeFlags) -> Result<ProbeReport, LinkError> {
    let mut link = link::open(&flags.port, Duration::from_millis(flags.reply_ms))?;
    let port = flags.port.display().to_string();
    let version = match link.request(Request::Version)? {
        Reply::Version(text) => text,
        other => unreachable_reply(&port, 'V', &other)?,
    };
    let proximity = match link.request(Request::ReadProximity)? {
        Reply::Proximity(values) => values,
        other => unreachable_reply(&port, 'N', &other)?,
    };
    let before = steps(&mut link, &port)?;
    let nudged = link.request(Request::SetSpeed { left: flags.nudge_speed, right: flags.nudge_speed });
    std::thread::sleep(Duration::from_millis(flags.nudge_ms));
    // Stop whatever happened to the nudge: a stock e-puck keeps driving until told otherwise.
    let stopped = link.stop();
    nudged?;
    stopped?;
    let after = steps(&mut link, &port)?;
    let moved = |before: i16, after: i16| i64::from(after.wrapping_sub(before));
    Ok(ProbeReport { port, version, proximity, nudge_steps: [moved(before[0], after[0]), moved(before[1], after[1])] })
}

fn steps<P: std::io::Read + std::io::Write>(link: &mut link::SercomLink<P>, port: &str) -> Result<[i16; 2], LinkError> {
    match link.request(Request::ReadSteps)? {
        Reply::Steps { left, right } => Ok([left, right]),
        other => unreachable_reply(port, 'Q', &other),
    }
}

/// `Reply::parse` only returns the reply type of the request it was given; a different one
/// would be a bug in it, reported as a protocol error rather than a panic.
fn unreachable_reply<T>(port: &str, request: char, reply: &Reply) -> Result<T, LinkError> {
    Err(LinkError::Protocol {
        port: port.to_owned(),
        request,
        source: bridge::sercom::SercomError::WrongReply { expected: request.to_ascii_lowercase(), line: format!("{reply:?}") },
    })
}
