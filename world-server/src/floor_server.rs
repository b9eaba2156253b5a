//! The world-server process for the formation mission (thesis chapter 3): serves a [`Stage`]
//! (the e-puck floor and the overhead camera's published CSC) over `wire`.
//!
//! Physics is paced against the wall clock: world time runs at `speedup` world seconds per wall
//! second from the orchestrator's `StartFormation`, and the floor is stepped every
//! [`WALL_TICK`] by the world time that passed, while any body moves. After every change of the
//! published configuration each live robot gets the CSC (in the world's frame: the node turns
//! it into its own) and each arrived robot an `Arrived`; the orchestrator gets the true poses
//! then and every [`POSES_EVERY`].
//!
//! A robot with a real body (an e-puck driven from its node, docs/bridge.md) drives to its goal
//! itself and reports where it stopped (`Placed`): its body is put there without physics, the
//! CSC published, and the robot told `Arrived`, as after a simulated body's arrival.
//!
//! Death ([`coord::host::FailureDetector`], the detector every host uses): a robot whose process
//! the orchestrator saw end (its `Killed` note) is dead at once; every robot node also sends a
//! heartbeat, and one silent for the failure timeout is dead too (a frozen process, a cut link).
//! Its body leaves the floor and the CSC is published without it (thesis 1.5 (d)). Goals the
//! floor refuses (off the floor, not finite) are logged and answered with `Arrived` where the
//! body stands, so no activation waits for ever; nothing a peer sends can panic the process.
//!
//! A camera run (`--camera`, `--localization camera`): the robots get no CSC from here. Instead,
//! at every frame instant `k / fps` of world time (after that tick's physics), the floor's true
//! poses are rendered (`localizer::render`, frame `k`; rank `r` wears marker `r`) and published
//! as one fixed-size shared-memory sample, header and RGB8 pixels (`localizer::frame`), on the
//! iceoryx2 stream `PREFIX/camera` ([`wire::transport::samples`]), whatever transport the fleet
//! uses; the localizer process decodes it. A frame instant missed by a stalled tick is skipped
//! (the sequence jumps), as a camera drops frames it cannot deliver. Each frame is stamped with
//! the wall clock as it enters the stream (`FrameHeader::wall_time_ns`), which the localizer
//! passes on, so the orchestrator can measure how old a robot's view is when it looks.
//! `--save-frames DIR` also writes every frame as PNG with its true poses
//! (`localizer::saved_frame_files`, the simulated host's format), on a thread of its own.

use std::time::Duration;

use anyhow::Context;
use coord::coverage::Rank;
use coord::formation::geometry::Point;
use coord::host::{FailureDetector, NodeId};
use coord::time::Millis;
use tokio::time::Instant;
use wire::messages::{orchestrator_to_world, robot_to_world, world_to_orchestrator, world_to_robot, Message};
use wire::transport::Mailbox;
use wire::Endpoint;

use world::stage::{Stage, StageEvent};

/// How often physics is stepped (wall clock).
pub const WALL_TICK: Duration = Duration::from_millis(5);
/// How often the orchestrator gets the poses even without a change.
pub const POSES_EVERY: Duration = Duration::from_millis(250);
/// The longest world time one wall tick may advance physics, so a stalled process does not make
/// bodies jump.
pub const MAX_STEP_S: f64 = 0.5;

/// Parses `X,Y;X,Y;...`.
pub fn parse_points(text: &str) -> Result<Vec<Point>, String> {
    text.split(';')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|pair| {
            let (x, y) = pair.split_once(',').ok_or_else(|| format!("{pair:?} is not X,Y"))?;
            let x: f64 = x.trim().parse().map_err(|_| format!("{x:?} is not a number"))?;
            let y: f64 = y.trim().parse().map_err(|_| format!("{y:?} is not a number"))?;
            Ok(Point::new(x, y))
        })
        .collect()
}

/// Formats points for [`parse_points`], exactly (Rust prints the shortest round-tripping form).
pub fn format_points(points: &[Point]) -> String {
    points.iter().map(|p| format!("{},{}", p.x, p.y)).collect::<Vec<_>>().join(";")
}

/// The overhead camera of a camera run.
#[derive(Debug, Clone)]
pub struct CameraArgs {
    /// What the camera sees and how.
    pub model: localizer::CameraModel,
    /// Frames per world second.
    pub fps: f64,
    /// The frame stream's iceoryx2 prefix.
    pub stream: String,
    /// `--save-frames`: where every rendered frame is also written.
    pub save_frames: Option<std::path::PathBuf>,
}

/// The camera and its stream.
struct FloorCamera {
    model: localizer::CameraModel,
    period_s: f64,
    publisher: wire::transport::samples::SamplePublisher,
    sample_len: usize,
    /// The next frame's number.
    next: u64,
    /// `--save-frames`.
    saver: Option<FrameWriter>,
}

/// `--save-frames` on a thread of its own, so encoding PNGs never delays the world's clock. Its
/// queue holds [`FrameWriter::QUEUE`] frames; a frame that finds it full is not saved, and the
/// count of those is logged (a camera that cannot keep up drops frames too). Dropping the writer
/// waits for the queued frames to be written.
struct FrameWriter {
    queue: Option<std::sync::mpsc::SyncSender<(localizer::Frame, Vec<localizer::MarkerPose>)>>,
    thread: Option<std::thread::JoinHandle<()>>,
    dropped: u64,
}

impl FrameWriter {
    const QUEUE: usize = 16;

    fn start(dir: &std::path::Path) -> anyhow::Result<FrameWriter> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let dir = dir.to_owned();
        let (queue, frames) = std::sync::mpsc::sync_channel::<(localizer::Frame, Vec<localizer::MarkerPose>)>(Self::QUEUE);
        let thread = std::thread::Builder::new()
            .name("save-frames".into())
            .spawn(move || {
                for (frame, truth) in frames {
                    let files = match localizer::saved_frame_files(&frame, &truth) {
                        Ok(files) => files,
                        Err(error) => {
                            tracing::warn!(%error, sequence = frame.header().sequence, "cannot encode a saved frame");
                            continue;
                        }
                    };
                    for (name, bytes) in files {
                        let path = dir.join(name);
                        if let Err(error) = std::fs::write(&path, bytes) {
                            tracing::warn!(%error, path = %path.display(), "cannot save a frame");
                        }
                    }
                }
            })
            .context("starting the frame writer")?;
        Ok(FrameWriter { queue: Some(queue), thread: Some(thread), dropped: 0 })
    }

    fn save(&mut self, frame: localizer::Frame, truth: Vec<localizer::MarkerPose>) {
        let Some(queue) = &self.queue else { return };
        if queue.try_send((frame, truth)).is_err() {
            self.dropped += 1;
        }
    }
}

impl Drop for FrameWriter {
    fn drop(&mut self) {
        self.queue = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        if self.dropped > 0 {
            tracing::warn!(dropped = self.dropped, "--save-frames could not keep up: frames not saved");
        }
    }
}

impl FloorCamera {
    fn open(args: CameraArgs) -> anyhow::Result<FloorCamera> {
        if !(args.fps.is_finite() && args.fps > 0.0) {
            anyhow::bail!("--camera-fps {} must be a positive number", args.fps);
        }
        let sample_len = localizer::frame::sample_len(args.model.width, args.model.height).context("the camera's frame size")?;
        let publisher = wire::transport::samples::SamplePublisher::open(&args.stream, "camera", sample_len)
            .with_context(|| format!("opening the frame stream {}/camera", args.stream))?;
        let saver = args.save_frames.as_deref().map(FrameWriter::start).transpose()?;
        Ok(FloorCamera { model: args.model, period_s: 1.0 / args.fps, publisher, sample_len, next: 0, saver })
    }

    /// Renders and publishes the frame of world time `world_s` if one is due.
    fn film(&mut self, stage: &Stage, world_s: f64) {
        let due = (world_s / self.period_s + 1e-9).floor() as u64;
        if due < self.next {
            return;
        }
        self.next = due + 1;
        let poses: Vec<localizer::MarkerPose> = stage
            .floor()
            .csc()
            .iter()
            .map(|p| localizer::MarkerPose {
                id: localizer::MarkerId(u32::from(p.id.0)),
                x_m: p.position.x,
                y_m: p.position.y,
                heading_rad: p.heading,
            })
            .collect();
        // Stamped with the instant the poses are of, which a stalled tick can put after the
        // frame instant.
        let capture_time_ns = (world_s * 1e9) as u64;
        let mut frame = match localizer::render(&self.model, &poses, due, capture_time_ns) {
            Ok(frame) => frame,
            Err(error) => {
                tracing::warn!(%error, "cannot render the camera frame");
                return;
            }
        };
        frame.set_wall_time_ns(fleet_process::wall_us().saturating_mul(1000));
        let header = frame.header().to_bytes();
        let published = self.publisher.publish(self.sample_len, |sample| {
            sample[..header.len()].copy_from_slice(&header);
            sample[header.len()..].copy_from_slice(frame.pixels());
        });
        if let Err(error) = published {
            tracing::warn!(%error, sequence = due, "cannot publish the camera frame");
        }
        if let Some(saver) = self.saver.as_mut() {
            saver.save(frame, poses);
        }
    }
}

/// Runs the floor world until the orchestrator stops it.
pub async fn run(
    floor: &str,
    speedup: f64,
    failure_timeout: Duration,
    transport: &fleet_process::TransportArgs,
    camera: Option<CameraArgs>,
) -> anyhow::Result<()> {
    if !(speedup.is_finite() && speedup > 0.0) {
        anyhow::bail!("--speedup {speedup} must be a positive number");
    }
    let points = parse_points(floor).map_err(anyhow::Error::msg).context("parsing --floor")?;
    let starts: Vec<(Rank, Point)> = points.iter().enumerate().map(|(i, p)| (Rank(i as u16), *p)).collect();
    let stage = Stage::new(&starts).context("placing the robots on the floor")?;
    let directory = transport.directory(Endpoint::World).map_err(anyhow::Error::msg)?;
    let mailbox = Mailbox::open(Endpoint::World, &directory).await.context("opening the world's inbox")?;
    let camera = camera.map(FloorCamera::open).transpose()?;
    FloorServer { stage, mailbox, speedup, failure_timeout, detector: None, started: None, world_s: 0.0, camera }.serve().await
}

struct FloorServer {
    stage: Stage,
    mailbox: Mailbox,
    speedup: f64,
    failure_timeout: Duration,
    /// Who is alive, from the mission's start on.
    detector: Option<FailureDetector>,
    /// The wall instant of `StartFormation` and the world time then.
    started: Option<Instant>,
    world_s: f64,
    /// A camera run's camera; the robots then get no CSC from the world.
    camera: Option<FloorCamera>,
}

fn to_wire(points: &[(Rank, Point)]) -> Vec<(Rank, [f64; 2])> {
    points.iter().map(|(id, p)| (*id, [p.x, p.y])).collect()
}

impl FloorServer {
    fn send(&self, to: Endpoint, message: Message) {
        if let Err(error) = self.mailbox.send(to, &message) {
            tracing::warn!(%to, %error, "send failed");
        }
    }

    fn publish(&mut self) {
        if let Some(camera) = self.camera.as_mut() {
            // The change is in the next frame; the orchestrator still gets the truth.
            camera.film(&self.stage, self.world_s);
            self.send_poses();
            return;
        }
        let csc = to_wire(&self.stage.published());
        for (id, _) in &csc {
            self.send(
                Endpoint::Robot(*id),
                Message::WorldToRobot(world_to_robot::Message::Csc { time_s: self.world_s, robots: csc.clone() }),
            );
        }
        self.send_poses();
    }

    fn send_poses(&self) {
        let poses = world_to_orchestrator::Message::Poses {
            time_s: self.world_s,
            at_rest: !self.stage.is_moving(),
            robots: to_wire(&self.stage.true_positions()),
        };
        self.send(Endpoint::Orchestrator, Message::WorldToOrchestrator(poses));
    }

    fn arrived(&self, id: Rank) {
        self.send(Endpoint::Robot(id), Message::WorldToRobot(world_to_robot::Message::Arrived { time_s: self.world_s }));
    }

    async fn serve(mut self) -> anyhow::Result<()> {
        self.send(Endpoint::Orchestrator, Message::WorldToOrchestrator(world_to_orchestrator::Message::Ready { pid: std::process::id() }));
        let mut terminate =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("installing the SIGTERM handler")?;
        let mut tick = tokio::time::interval(WALL_TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut poses = tokio::time::interval(POSES_EVERY);
        let mut last_tick = Instant::now();
        loop {
            tokio::select! {
                received = self.mailbox.recv_envelope() => {
                    let Some(envelope) = received else { anyhow::bail!("the world's inbox closed") };
                    if let (Endpoint::Robot(rank), Some(started)) = (envelope.from, self.started) {
                        let now = Millis(started.elapsed().as_millis() as u64);
                        if let Some(detector) = self.detector.as_mut() {
                            detector.heard(NodeId::Robot(rank), now);
                        }
                    }
                    match envelope.message {
                        Message::RobotToWorld(robot_to_world::Message::GoTo { rank, goal }) => {
                            if let Err(error) = self.stage.set_goal(rank, Point::new(goal[0], goal[1])) {
                                tracing::warn!(%rank, %error, "goal refused; the body stays");
                                self.arrived(rank);
                            }
                        }
                        Message::RobotToWorld(robot_to_world::Message::Placed { rank, pose: [x, y, heading] }) => {
                            // A real robot's body: it drove to its goal itself and stopped here.
                            if let Err(error) = self.stage.place(rank, Point::new(x, y), heading) {
                                tracing::warn!(%rank, %error, "a real robot's pose refused; its body stays where it was");
                            }
                            self.publish();
                            self.arrived(rank);
                        }
                        Message::RobotToWorld(robot_to_world::Message::Heartbeat { .. }) => {}
                        Message::OrchestratorToWorld(orchestrator_to_world::Message::StartFormation) => {
                            if self.started.is_none() {
                                let now = Instant::now();
                                self.started = Some(now);
                                last_tick = now;
                                // Every robot counts as heard now: its failure timeout starts with the mission.
                                let robots = self.stage.published().into_iter().map(|(id, _)| NodeId::Robot(id));
                                let timeout_ms = self.failure_timeout.as_millis() as u64;
                                self.detector = Some(FailureDetector::new(timeout_ms, timeout_ms, robots, Millis(0)));
                                self.publish();
                            }
                        }
                        Message::OrchestratorToWorld(orchestrator_to_world::Message::Killed { rank }) => {
                            tracing::info!(%rank, "the orchestrator reports a robot's process gone");
                            if let Some(detector) = self.detector.as_mut() {
                                detector.transport_closed(NodeId::Robot(rank));
                            }
                            self.remove_dead();
                        }
                        Message::OrchestratorToWorld(orchestrator_to_world::Message::Stop) => {
                            self.send_poses();
                            tokio::time::sleep(Duration::from_millis(100)).await;
                            return Ok(());
                        }
                        other => tracing::warn!(from = %envelope.from, ?other, "unexpected message"),
                    }
                }
                _ = tick.tick() => {
                    let now = Instant::now();
                    let wall = now.duration_since(last_tick);
                    last_tick = now;
                    if self.started.is_none() {
                        continue;
                    }
                    let dt = (wall.as_secs_f64() * self.speedup).min(MAX_STEP_S);
                    self.world_s += dt;
                    if self.stage.is_moving() {
                        let events = self.stage.step(dt);
                        if !events.is_empty() {
                            self.publish();
                            for StageEvent::Arrived { id, .. } in events {
                                self.arrived(id);
                            }
                        }
                    }
                    let world_s = self.world_s;
                    if let Some(camera) = self.camera.as_mut() {
                        camera.film(&self.stage, world_s);
                    }
                    self.remove_dead();
                }
                _ = poses.tick() => if self.started.is_some() { self.send_poses() },
                _ = terminate.recv() => {
                    tracing::info!("SIGTERM: exiting");
                    return Ok(());
                }
            }
        }
    }

    /// Takes the bodies of the robots the detector declared dead off the floor.
    fn remove_dead(&mut self) {
        let (Some(detector), Some(started)) = (self.detector.as_mut(), self.started) else { return };
        detector.handle_timeout(Millis(started.elapsed().as_millis() as u64));
        let mut dead = Vec::new();
        while let Some(peer) = detector.poll_down() {
            dead.extend(peer.rank());
        }
        for rank in dead {
            if self.stage.remove(rank).is_ok() {
                tracing::warn!(%rank, "robot dead: its body leaves the floor");
                self.send(
                    Endpoint::Orchestrator,
                    Message::WorldToOrchestrator(world_to_orchestrator::Message::Removed { rank, time_s: self.world_s }),
                );
                self.publish();
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn points_round_trip_exactly() {
        let points = vec![Point::new(0.1, -2.0 / 3.0), Point::new(1e-9, 12345.678)];
        assert_eq!(parse_points(&format_points(&points)).unwrap(), points);
        assert!(parse_points("1,2;3").unwrap_err().contains("X,Y"));
        assert!(parse_points("a,2").unwrap_err().contains("not a number"));
    }
}
