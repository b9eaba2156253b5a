//! An e-puck over its serial port as a robot's body: each move is driven on the robot with the
//! go-to-goal controller ([`bridge::controller`]) on the pose from its own step counters
//! ([`bridge::odometry`]), never from world truth. A grid robot's moves go to cell centres
//! ([`EpuckBody::sensed`], [`EpuckBody::move_to`]); a formation robot's to points of the floor
//! in the world's frame ([`EpuckBody::start_at`], [`EpuckBody::go_to`]), and it reports the
//! pose it stopped at.
//!
//! The link is the serial port itself (`--epuck PORT`, by hand) or the bridge process that
//! holds the port (`--epuck-socket SOCKET`, what the orchestrator starts; `orchestrator bridge
//! hold`), which relays the same SerCom lines: the code that speaks to the robot is the same
//! [`bridge_serial::SercomLink`] either way. Through the bridge the node sends a heartbeat
//! ([`bridge::hold::HEARTBEAT_REQUEST`], a harmless read) whenever it has had nothing to ask
//! for a third of the bridge's timeout, so the bridge can tell a frozen or hung node from an
//! idle one and stop the robot of the first.
//!
//! The link blocks, so it lives on a thread of its own, which the node talks to through two
//! bounded channels (room for the start cell and one move; one report). When the node drops the
//! body (any exit short of SIGKILL) the thread stops the wheels. A SIGKILLed or frozen node
//! cannot: a stock e-puck then drives on at its last speed, and the bridge process sends the `S`
//! (docs/bridge.md). The heartbeat comes from this thread, not from the node's event loop: a
//! node whose loop hangs while this thread lives finishes the move it was given, and the robot
//! stops at its goal or at the move's time limit.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TryRecvError};
use std::time::{Duration, Instant};

use bridge::controller::{ControllerConfig, Drive, GoToGoal, StampedPose};
use bridge::odometry::Odometry;
use bridge::sercom::{Reply, Request};
use bridge::Pose;
use coord::grid::Cell;

use super::{cell_centre, BodyArgs, BodyReport};

#[derive(Debug, Clone, Copy)]
enum Goal {
    /// The robot stands at `at` facing `heading` (floor frame): where its odometry starts.
    Origin { at: [f64; 2], heading: f64 },
    /// Drive to `at`, then report the arrival.
    MoveTo { at: [f64; 2], arrival: Arrival },
}

/// What to report once a move's goal is reached.
#[derive(Debug, Clone, Copy)]
enum Arrival {
    /// A grid move: the cell, and the iteration of the move.
    Cell { cell: Cell, round: u64 },
    /// A formation move: the pose the robot stopped at.
    Pose,
}

/// An e-puck driven from this node (module docs).
#[derive(Debug)]
pub struct EpuckBody {
    goals: SyncSender<Goal>,
    reports: tokio::sync::mpsc::Receiver<BodyReport>,
    origin_set: bool,
    /// Side of a grid cell on the floor, metres.
    cell_m: f64,
    /// Why the body cannot go on, found on this side of the channels (reported next).
    broken: Option<String>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl EpuckBody {
    /// Opens the port and checks that an e-puck answers it (its version), then starts the
    /// robot's thread.
    pub fn open(args: &BodyArgs, port: PathBuf) -> anyhow::Result<EpuckBody> {
        let link = bridge_serial::open(&port, Duration::from_millis(args.reply_ms))?;
        Self::start(args, link, &port, None)
    }

    /// Connects to the bridge process holding the robot's port at `socket`, checks that an
    /// e-puck answers through it, then starts the robot's thread, which keeps the bridge's
    /// heartbeat.
    pub fn connect(args: &BodyArgs, socket: PathBuf) -> anyhow::Result<EpuckBody> {
        let link = bridge_serial::connect(&socket, Duration::from_millis(args.reply_ms))?;
        let heartbeat = bridge::hold::heartbeat_period(Duration::from_millis(args.heartbeat_ms));
        Self::start(args, link, &socket, Some(heartbeat))
    }

    fn start<P: std::io::Read + std::io::Write + Send + 'static>(
        args: &BodyArgs,
        mut link: bridge_serial::SercomLink<P>,
        port: &std::path::Path,
        heartbeat: Option<Duration>,
    ) -> anyhow::Result<EpuckBody> {
        match link.request(Request::Version)? {
            Reply::Version(version) => tracing::info!(port = %port.display(), %version, "e-puck answered"),
            other => anyhow::bail!("{}: expected a version reply, got {other:?}", port.display()),
        }
        link.stop()?;
        let (goals, goal_rx) = std::sync::mpsc::sync_channel(2);
        let (report_tx, reports) = tokio::sync::mpsc::channel(1);
        let settings = Settings {
            move_limit: Duration::from_millis(args.move_limit_ms),
            period: Duration::from_millis(args.control_ms.max(1)),
            heartbeat,
        };
        let thread = std::thread::Builder::new()
            .name("epuck".into())
            .spawn(move || drive(link, settings, goal_rx, report_tx))
            .map_err(|error| anyhow::anyhow!("starting the e-puck thread: {error}"))?;
        Ok(EpuckBody { goals, reports, origin_set: false, cell_m: args.cell_m, broken: None, thread: Some(thread) })
    }

    /// Takes a reading from the world: the first one says where the robot starts (the centre of
    /// that cell, facing north; module docs of [`super`]).
    pub fn sensed(&mut self, at: Cell) {
        self.start_at(cell_centre(at, self.cell_m), std::f64::consts::FRAC_PI_2);
    }

    /// Where the robot stands before its first move, in the frame its goals will use: its
    /// odometry starts there. Only the first call counts.
    pub fn start_at(&mut self, at: [f64; 2], heading: f64) {
        if !self.origin_set {
            self.origin_set = true;
            self.give(Goal::Origin { at, heading });
        }
    }

    /// Drives the robot to the centre of `cell`; [`EpuckBody::next_report`] says when it is there
    /// ([`BodyReport::Arrived`]).
    pub fn move_to(&mut self, cell: Cell, round: u64) {
        self.give(Goal::MoveTo { at: cell_centre(cell, self.cell_m), arrival: Arrival::Cell { cell, round } });
    }

    /// Drives the robot to `at` (the frame of [`EpuckBody::start_at`]); [`EpuckBody::next_report`]
    /// says where it stopped ([`BodyReport::Stopped`]).
    pub fn go_to(&mut self, at: [f64; 2]) {
        self.give(Goal::MoveTo { at, arrival: Arrival::Pose });
    }

    fn give(&mut self, goal: Goal) {
        // Room for two: the start cell and the first move can be given before the thread has
        // taken the first. Beyond that the node never goes (one body command at a time, each
        // waiting for its report), so a full channel is a broken body, not a goal to drop: a
        // dropped move would leave the node waiting for an arrival that never comes.
        if let Err(error) = self.goals.try_send(goal) {
            self.broken.get_or_insert_with(|| format!("the e-puck thread did not take the goal {goal:?}: {error}"));
        }
    }

    /// The thread's next report.
    pub async fn next_report(&mut self) -> BodyReport {
        if let Some(reason) = self.broken.take() {
            return BodyReport::Failed(reason);
        }
        self.reports.recv().await.unwrap_or_else(|| BodyReport::Failed("the e-puck thread ended".into()))
    }
}

impl Drop for EpuckBody {
    fn drop(&mut self) {
        // Closing the goal channel tells the thread to stop the wheels and end.
        let (closed, _) = std::sync::mpsc::sync_channel(1);
        drop(std::mem::replace(&mut self.goals, closed));
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Settings {
    move_limit: Duration,
    period: Duration,
    /// Through a bridge process: the heartbeat period, the longest this thread lets the link
    /// stay quiet.
    heartbeat: Option<Duration>,
}

/// The robot's thread: waits for goals, drives to each, reports; stops the wheels on the way out.
fn drive<P: std::io::Read + std::io::Write>(
    mut link: bridge_serial::SercomLink<P>,
    settings: Settings,
    goals: Receiver<Goal>,
    reports: tokio::sync::mpsc::Sender<BodyReport>,
) {
    let epoch = Instant::now();
    let mut odometry: Option<Odometry> = None;
    let mut grid_controller = GoToGoal::new(ControllerConfig::default());
    let mut formation_controller = GoToGoal::new(ControllerConfig::formation());
    let outcome = loop {
        let goal = match goals.recv_timeout(settings.heartbeat.unwrap_or(Duration::from_millis(200))) {
            Ok(goal) => goal,
            Err(RecvTimeoutError::Timeout) => match heartbeat(&mut link, &settings) {
                Ok(()) => continue,
                Err(error) => break Err(error),
            },
            Err(RecvTimeoutError::Disconnected) => break Ok(()),
        };
        match goal {
            Goal::Origin { at: [x, y], heading } => {
                let mut start = Odometry::new(ControllerConfig::default().wheels, Pose::new(x, y, heading));
                match read_steps(&mut link) {
                    Ok([left, right]) => {
                        start.update(left, right);
                        odometry = Some(start);
                    }
                    Err(error) => break Err(error),
                }
            }
            Goal::MoveTo { at, arrival } => {
                let Some(odometry) = odometry.as_mut() else {
                    break Err("a move before the world's first reading: the start is unknown".to_owned());
                };
                let controller = match arrival {
                    Arrival::Cell { .. } => &mut grid_controller,
                    Arrival::Pose => &mut formation_controller,
                };
                controller.set_goal(at, epoch.elapsed(), settings.move_limit);
                match drive_to_goal(&mut link, &settings, odometry, controller, &goals, epoch) {
                    Ok(true) => {
                        let report = match arrival {
                            Arrival::Cell { cell, round } => BodyReport::Arrived { cell, round },
                            Arrival::Pose => {
                                let pose = odometry.pose();
                                BodyReport::Stopped { pose: [pose.x, pose.y, pose.heading] }
                            }
                        };
                        if reports.blocking_send(report).is_err() {
                            break Ok(());
                        }
                    }
                    Ok(false) => break Ok(()),
                    Err(error) => break Err(error),
                }
            }
        }
    };
    // The stock firmware drives on at its last speed until told to stop.
    if let Err(error) = link.stop() {
        if settings.heartbeat.is_some() {
            // The bridge process sends the `S` itself when the link drops.
            tracing::warn!(%error, "could not send S through the bridge process, which stops the robot itself when the link drops");
        } else {
            tracing::error!(%error, "could not stop the e-puck");
        }
    }
    if let Err(reason) = outcome {
        tracing::error!(%reason, "the e-puck body failed; the robot is stopped");
        let _ = reports.blocking_send(BodyReport::Failed(reason));
    }
}

/// Drives until arrival (`Ok(true)`), the node's exit (`Ok(false)`) or a failure.
fn drive_to_goal<P: std::io::Read + std::io::Write>(
    link: &mut bridge_serial::SercomLink<P>,
    settings: &Settings,
    odometry: &mut Odometry,
    controller: &mut GoToGoal,
    goals: &Receiver<Goal>,
    epoch: Instant,
) -> Result<bool, String> {
    loop {
        match goals.try_recv() {
            Err(TryRecvError::Disconnected) => return Ok(false),
            Err(TryRecvError::Empty) => {}
            // The node gives one body command at a time and waits for its report.
            Ok(goal) => tracing::warn!(?goal, "a goal given while the robot was still driving; ignored"),
        }
        let [left, right] = read_steps(link)?;
        let now = epoch.elapsed();
        let pose = odometry.update(left, right);
        match controller.step(now, StampedPose { pose, at: now }) {
            Drive::Wheels { left, right } => {
                link.request(Request::SetSpeed { left, right }).map_err(|error| error.to_string())?;
            }
            Drive::Arrived => {
                link.stop().map_err(|error| error.to_string())?;
                return Ok(true);
            }
            Drive::Idle => return Ok(true),
            Drive::Failed(error) => return Err(error.to_string()),
        }
        pause(link, settings)?;
    }
}

/// Waits one control period; through a bridge process, with a heartbeat in every stretch of it
/// as long as the heartbeat period, so a slow controller is not taken for a frozen node.
fn pause<P: std::io::Read + std::io::Write>(link: &mut bridge_serial::SercomLink<P>, settings: &Settings) -> Result<(), String> {
    let Some(beat) = settings.heartbeat else {
        std::thread::sleep(settings.period);
        return Ok(());
    };
    let mut left = settings.period;
    while left > beat {
        std::thread::sleep(beat);
        heartbeat(link, settings)?;
        left -= beat;
    }
    std::thread::sleep(left);
    Ok(())
}

/// Through a bridge process, the heartbeat (module docs); nothing on a port of our own.
fn heartbeat<P: std::io::Read + std::io::Write>(link: &mut bridge_serial::SercomLink<P>, settings: &Settings) -> Result<(), String> {
    if settings.heartbeat.is_none() {
        return Ok(());
    }
    match link.request(bridge::hold::HEARTBEAT_REQUEST) {
        Ok(_) => Ok(()),
        Err(error) => Err(format!("the bridge's heartbeat failed: {error}")),
    }
}

fn read_steps<P: std::io::Read + std::io::Write>(link: &mut bridge_serial::SercomLink<P>) -> Result<[i16; 2], String> {
    match link.request(Request::ReadSteps).map_err(|error| error.to_string())? {
        Reply::Steps { left, right } => Ok([left, right]),
        other => Err(format!("expected step counters, got {other:?}")),
    }
}
