//! `localizer serve`: the localizer process of a live camera run (thesis 3.6.1, 3.6.2.2).
//!
//! A translation layer like the other fleet processes: frames come from the world-server's
//! iceoryx2 sample stream `PREFIX/camera` (`wire::transport::samples`; a `#[repr(C)]` header and
//! RGB8 pixels, decoded in place in shared memory), [`localizer::Localizer::decode`] turns each
//! into a configuration, and the configuration goes to every robot of the team over the fleet's
//! normal `wire::Mailbox` (iceoryx2 or TCP) as `localizer_to_robot::Configuration`, whose
//! arrival is the robots' notification to pull it. Only the newest frame is decoded: one that
//! was overtaken while the previous decode ran is dropped, as a configuration older than the
//! latest would tell the robots nothing.
//!
//! The stream is read on a thread of its own (iceoryx2's listener blocks), which hands each
//! configuration to the async side; `--frames-log` is not offered: the decode time is logged at
//! debug level instead.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;
use localizer::{Calibration, FrameRef, Localizer};
use wire::messages::localizer_to_robot::{self, Fix};
use wire::messages::{orchestrator_to_robot, Message};
use wire::transport::samples::SampleSubscriber;
use wire::transport::Mailbox;
use wire::Endpoint;

/// `localizer serve` arguments.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The camera's calibration (the orchestrator writes the camera's exact geometry).
    #[arg(long)]
    pub calibration: PathBuf,
    /// The frame stream's iceoryx2 prefix (`PREFIX/camera/samples`).
    #[arg(long)]
    pub stream: String,
    /// The team's size: configurations go to robots `0..team`.
    #[arg(long)]
    pub team: u16,
    /// How the fleet talks.
    #[command(flatten)]
    pub transport: fleet_process::TransportArgs,
}

/// How long the stream thread waits for a frame before it looks at its stop flag.
const POLL: Duration = Duration::from_millis(50);

/// Runs the localizer process until the orchestrator stops it.
///
/// # Errors
/// An unreadable calibration, a stream or mailbox that cannot be opened.
pub async fn serve(args: ServeArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.calibration).with_context(|| format!("reading {}", args.calibration.display()))?;
    let calibration = Calibration::from_json(&text).with_context(|| format!("reading the calibration {}", args.calibration.display()))?;
    let mut localizer = Localizer::new(calibration).context("the calibration")?;
    let directory = args.transport.directory(Endpoint::Localizer).map_err(anyhow::Error::msg)?;
    let mut mailbox = Mailbox::open(Endpoint::Localizer, &directory).await.context("opening the localizer's inbox")?;
    let subscriber =
        SampleSubscriber::open(&args.stream, "camera").with_context(|| format!("opening the frame stream {}/camera", args.stream))?;
    let (tx, mut rx) = tokio::sync::mpsc::channel::<localizer_to_robot::Configuration>(4);
    let stop = Arc::new(AtomicBool::new(false));
    let stop_reader = stop.clone();
    let reader = std::thread::Builder::new()
        .name("frames".into())
        .spawn(move || {
            while !stop_reader.load(Ordering::Acquire) {
                let decoded = subscriber.wait_latest(POLL, |sample| {
                    let started = Instant::now();
                    let frame = FrameRef::from_sample(sample).map_err(|e| e.to_string())?;
                    let configuration = localizer.decode_ref(frame).map_err(|e| e.to_string())?;
                    tracing::debug!(sequence = configuration.sequence, decode_us = started.elapsed().as_micros() as u64, "decoded");
                    Ok::<_, String>((configuration, frame.header().wall_time_ns))
                });
                match decoded {
                    Ok(Some(Ok((configuration, frame_wall_time_ns)))) => {
                        let message = localizer_to_robot::Configuration {
                            sequence: configuration.sequence,
                            capture_time_ns: configuration.capture_time_ns,
                            frame_wall_time_ns,
                            robots: configuration
                                .robots
                                .iter()
                                .filter_map(|fix| {
                                    Some(Fix {
                                        id: coord::coverage::Rank(u16::try_from(fix.id.0).ok()?),
                                        x_m: fix.x_m,
                                        y_m: fix.y_m,
                                        heading_rad: fix.heading_rad,
                                    })
                                })
                                .collect(),
                            unidentified: configuration.unidentified.iter().map(|u| [u.x_m, u.y_m]).collect(),
                        };
                        // A full channel means the sender is behind: this configuration is
                        // dropped, a newer one follows.
                        if tx.try_send(message).is_err() && tx.is_closed() {
                            return;
                        }
                    }
                    Ok(Some(Err(error))) => tracing::warn!(%error, "a frame could not be decoded"),
                    Ok(None) => {}
                    Err(error) => {
                        tracing::error!(%error, "the frame stream failed");
                        return;
                    }
                }
            }
        })
        .context("starting the frame thread")?;
    tracing::info!(stream = %args.stream, team = args.team, "localizer serving");
    let result = loop {
        tokio::select! {
            configuration = rx.recv() => {
                let Some(configuration) = configuration else { break Err(anyhow::anyhow!("the frame stream stopped")) };
                let message = Message::LocalizerToRobot(localizer_to_robot::Message::Configuration(configuration));
                for rank in 0..args.team {
                    let to = Endpoint::Robot(coord::coverage::Rank(rank));
                    // Droppable: a newer configuration says more than this one.
                    if let Err(error) = mailbox.send_droppable(to, &message) {
                        tracing::debug!(%to, %error, "configuration not sent");
                    }
                }
            }
            received = mailbox.recv_envelope() => match received {
                Some(envelope) => {
                    if let Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop) = envelope.message {
                        tracing::info!("stopped by the orchestrator");
                        break Ok(());
                    }
                }
                None => break Err(anyhow::anyhow!("the localizer's inbox closed")),
            },
        }
    };
    stop.store(true, Ordering::Release);
    let _ = reader.join();
    result
}
