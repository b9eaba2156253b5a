//! An e-puck over its serial port as a grid robot's body: each move is driven on the robot with
//! the go-to-goal controller ([`bridge::controller`]) on the pose from its own step counters
//! ([`bridge::odometry`]), never from world truth.
//!
//! The serial link blocks, so it lives on a thread of its own, which the node talks to through
//! two bounded channels (room for the start cell and one move; one report). When the node drops
//! the body (any exit short of SIGKILL) the thread stops the wheels. A SIGKILLed node cannot: a
//! stock e-puck then drives on at its last speed, and the orchestrator sends the `S`
//! (docs/bridge.md).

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
    /// The robot stands at the centre of this cell.
    Origin(Cell),
    MoveTo {
        cell: Cell,
        round: u64,
    },
}

/// An e-puck driven from this node (module docs).
#[derive(Debug)]
pub struct EpuckBody {
    goals: SyncSender<Goal>,
    reports: tokio::sync::mpsc::Receiver<BodyReport>,
    origin_set: bool,
    /// Why the body cannot go on, found on this side of the channels (reported next).
    broken: Option<String>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl EpuckBody {
    /// Opens the port and checks that an e-puck answers it (its version), then starts the
    /// robot's thread.
    pub fn open(args: &BodyArgs, port: PathBuf) -> anyhow::Result<EpuckBody> {
        let mut link = bridge_serial::open(&port, Duration::from_millis(args.reply_ms))?;
        match link.request(Request::Version)? {
            Reply::Version(version) => tracing::info!(port = %port.display(), %version, "e-puck answered"),
            other => anyhow::bail!("{}: expected a version reply, got {other:?}", port.display()),
        }
        link.stop()?;
        let (goals, goal_rx) = std::sync::mpsc::sync_channel(2);
        let (report_tx, reports) = tokio::sync::mpsc::channel(1);
        let settings = Settings {
            cell_m: args.cell_m,
            move_limit: Duration::from_millis(args.move_limit_ms),
            period: Duration::from_millis(args.control_ms.max(1)),
        };
        let thread = std::thread::Builder::new()
            .name("epuck".into())
            .spawn(move || drive(link, settings, goal_rx, report_tx))
            .map_err(|error| anyhow::anyhow!("starting the e-puck thread: {error}"))?;
        Ok(EpuckBody { goals, reports, origin_set: false, broken: None, thread: Some(thread) })
    }

    /// Takes a reading from the world: the first one says where the robot starts.
    pub fn sensed(&mut self, at: Cell) {
        if !self.origin_set {
            self.origin_set = true;
            self.give(Goal::Origin(at));
        }
    }

    /// Drives the robot to `cell`; [`EpuckBody::next_report`] says when it is there.
    pub fn move_to(&mut self, cell: Cell, round: u64) {
        self.give(Goal::MoveTo { cell, round });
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
    cell_m: f64,
    move_limit: Duration,
    period: Duration,
}

impl Settings {
    fn centre(&self, cell: Cell) -> [f64; 2] {
        cell_centre(cell, self.cell_m)
    }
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
    let mut controller = GoToGoal::new(ControllerConfig::default());
    let outcome = loop {
        let goal = match goals.recv_timeout(Duration::from_millis(200)) {
            Ok(goal) => goal,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break Ok(()),
        };
        match goal {
            Goal::Origin(cell) => {
                let [x, y] = settings.centre(cell);
                let mut start = Odometry::new(ControllerConfig::default().wheels, Pose::new(x, y, std::f64::consts::FRAC_PI_2));
                match read_steps(&mut link) {
                    Ok([left, right]) => {
                        start.update(left, right);
                        odometry = Some(start);
                    }
                    Err(error) => break Err(error),
                }
            }
            Goal::MoveTo { cell, round } => {
                let Some(odometry) = odometry.as_mut() else {
                    break Err("a move before the world's first reading: the start cell is unknown".to_owned());
                };
                controller.set_goal(settings.centre(cell), epoch.elapsed(), settings.move_limit);
                match drive_to_goal(&mut link, &settings, odometry, &mut controller, &goals, epoch) {
                    Ok(true) => {
                        if reports.blocking_send(BodyReport::Arrived { cell, round }).is_err() {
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
        tracing::error!(%error, "could not stop the e-puck");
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
        std::thread::sleep(settings.period);
    }
}

fn read_steps<P: std::io::Read + std::io::Write>(link: &mut bridge_serial::SercomLink<P>) -> Result<[i16; 2], String> {
    match link.request(Request::ReadSteps).map_err(|error| error.to_string())? {
        Reply::Steps { left, right } => Ok([left, right]),
        other => Err(format!("expected step counters, got {other:?}")),
    }
}
