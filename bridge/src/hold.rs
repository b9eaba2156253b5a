//! When the bridge process that holds an e-puck's serial port (`orchestrator bridge hold`) must
//! stop the robot: the rule, without IO, fed with what the process sees and the time it saw it.
//!
//! The stock firmware has no watchdog: the last `D` runs until `S` (thesis 3.6.2 drove its
//! e-pucks from one PC process each, and a dead process left its robot driving). So the port is
//! held by a small process of its own, which serves one robot-node at a time over a local
//! socket and relays its SerCom lines to the robot, and which sends `S` itself when
//!
//! - the node's connection closes or fails (the node exited, was killed, or crashed);
//! - nothing arrived from the node within the heartbeat timeout of the last line either way
//!   (the node's last request, or the robot's first line after it: the node may have been
//!   waiting for that reply): the node is frozen (SIGSTOP) or hung. Further lines from the robot
//!   do not count, so a robot that chatters cannot keep a frozen node's session open. A healthy node sends a heartbeat while it has nothing to ask
//!   ([`HEARTBEAT_REQUEST`], a harmless read);
//! - a line from the node is not a request the bridge relays ([`Request::parse`]), is longer
//!   than [`MAX_LINE`], or the node does not read its replies;
//! - the process itself is told to end (SIGTERM or SIGINT).
//!
//! Each of these ends the node's session: the process closes the connection, so a node that
//! comes back (SIGCONT) finds its link gone and fails as for any robot failure, and the next
//! node (a restarted one) may connect. Wheel speeds in `D` are clamped to the firmware's range
//! before they are relayed ([`Request::line`]).

use std::time::Duration;

use crate::sercom::{Request, SercomError, MAX_LINE, MAX_WHEEL_SPEED};

/// The heartbeat timeout when none is given: three heartbeat periods of a healthy node
/// ([`heartbeat_period`]). At the top speed (0.13 m/s) a frozen node's robot drives on for at
/// most about 4 cm before the bridge stops it.
pub const DEFAULT_HEARTBEAT_TIMEOUT: Duration = Duration::from_millis(300);

/// The heartbeat a node sends while it has no request of its own: `E`, read the wheel speeds.
/// A harmless read rather than a line of the bridge's own, so the relay stays one protocol and
/// the heartbeat also checks that the robot still answers.
pub const HEARTBEAT_REQUEST: Request = Request::ReadSpeed;

/// How often a node sends its heartbeat for a bridge with heartbeat timeout `timeout`: a third
/// of it, so two heartbeats may be late before the robot is stopped.
pub fn heartbeat_period(timeout: Duration) -> Duration {
    (timeout / 3).max(Duration::from_millis(1))
}

/// Why the robot is stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopReason {
    /// The node closed its connection.
    NodeClosed,
    /// Reading from or writing to the node failed.
    NodeFailed(String),
    /// Nothing from the node for this long.
    HeartbeatLost {
        /// Since the last line either way.
        silent_for: Duration,
    },
    /// A line from the node that the bridge does not relay.
    Malformed {
        /// The line, as far as it was read.
        line: String,
        /// What is wrong with it.
        error: SercomError,
    },
    /// The node does not read the robot's replies.
    NodeNotReading,
    /// The bridge process was told to end.
    Signalled,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::NodeClosed => write!(formatter, "the robot-node closed its connection"),
            StopReason::NodeFailed(error) => write!(formatter, "the connection to the robot-node failed: {error}"),
            StopReason::HeartbeatLost { silent_for } => {
                write!(formatter, "no request or heartbeat from the robot-node for {} ms", silent_for.as_millis())
            }
            StopReason::Malformed { line, error } => write!(formatter, "refused the robot-node's line {line:?}: {error}"),
            StopReason::NodeNotReading => write!(formatter, "the robot-node does not read the robot's replies"),
            StopReason::Signalled => write!(formatter, "the bridge process was told to end"),
        }
    }
}

/// The robot must be sent `S` now.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stop {
    /// Why.
    pub reason: StopReason,
    /// The wheel speeds last relayed to the robot in the session that ended (steps/s, after
    /// clamping; zero after an `S`, an `R` or none): whether it was driving.
    pub wheels: [i32; 2],
}

/// What to do with a line from the node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Relay {
    /// Send this request line (carriage return included) to the robot.
    Forward(String),
    /// Stop the robot; the session is over.
    Stop(Stop),
    /// Nothing: a blank line, or no session.
    Nothing,
}

/// A second node asked to connect while one is served.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the bridge already serves a robot-node; one at a time")]
pub struct Busy;

/// The node's session, while one is connected.
#[derive(Debug, Clone, Copy)]
struct Session {
    /// The last line either way.
    last_heard: Duration,
    /// A request was relayed and the robot has not answered it yet.
    awaiting_reply: bool,
    wheels: [i32; 2],
}

/// The stop rule (module docs). Times are since any fixed epoch of the caller's.
#[derive(Debug, Clone)]
pub struct Hold {
    timeout: Duration,
    session: Option<Session>,
}

impl Hold {
    /// A bridge with no node yet that stops the robot after `timeout` of silence.
    pub fn new(timeout: Duration) -> Self {
        Self { timeout, session: None }
    }

    /// The heartbeat timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Whether a node is being served.
    pub fn serving(&self) -> bool {
        self.session.is_some()
    }

    /// A node connected at `now`.
    pub fn connect(&mut self, now: Duration) -> Result<(), Busy> {
        if self.session.is_some() {
            return Err(Busy);
        }
        self.session = Some(Session { last_heard: now, awaiting_reply: false, wheels: [0, 0] });
        Ok(())
    }

    /// A line from the node (without its line end) at `now`.
    pub fn node_line(&mut self, line: &str, now: Duration) -> Relay {
        let Some(session) = self.session.as_mut() else { return Relay::Nothing };
        let request = match Request::parse(line) {
            Ok(request) => request,
            Err(SercomError::Empty) => return Relay::Nothing,
            Err(error) => {
                let line: String = line.chars().take(MAX_LINE).collect();
                return self.end(StopReason::Malformed { line, error }).map_or(Relay::Nothing, Relay::Stop);
            }
        };
        session.last_heard = session.last_heard.max(now);
        session.awaiting_reply = true;
        match request {
            // What the robot is actually told: the line clamps.
            Request::SetSpeed { left, right } => session.wheels = [left, right].map(|speed| speed.clamp(-MAX_WHEEL_SPEED, MAX_WHEEL_SPEED)),
            Request::Stop | Request::Reset => session.wheels = [0, 0],
            _ => {}
        }
        Relay::Forward(request.line())
    }

    /// The node sent more than [`MAX_LINE`] bytes without a line end.
    pub fn node_overlong(&mut self, length: usize) -> Option<Stop> {
        self.end(StopReason::Malformed { line: String::new(), error: SercomError::TooLong(length) })
    }

    /// The robot sent a line at `now` (relayed to the node while one is served): if it is the
    /// first since the node's last request, the node may have been waiting for it, so the
    /// silence counts from here.
    pub fn robot_line(&mut self, now: Duration) {
        if let Some(session) = self.session.as_mut() {
            if std::mem::take(&mut session.awaiting_reply) {
                session.last_heard = session.last_heard.max(now);
            }
        }
    }

    /// The node's connection closed.
    pub fn node_closed(&mut self) -> Option<Stop> {
        self.end(StopReason::NodeClosed)
    }

    /// Reading from or writing to the node failed.
    pub fn node_failed(&mut self, error: String) -> Option<Stop> {
        self.end(StopReason::NodeFailed(error))
    }

    /// The node's replies could not be handed to it.
    pub fn node_not_reading(&mut self) -> Option<Stop> {
        self.end(StopReason::NodeNotReading)
    }

    /// The time is `now`: a stop if the node has been silent for the timeout.
    pub fn tick(&mut self, now: Duration) -> Option<Stop> {
        let session = self.session?;
        let silent_for = now.saturating_sub(session.last_heard);
        if silent_for >= self.timeout {
            return self.end(StopReason::HeartbeatLost { silent_for });
        }
        None
    }

    /// When [`Hold::tick`] should next be called: the end of the current silence allowance.
    pub fn deadline(&self) -> Option<Duration> {
        self.session.map(|session| session.last_heard + self.timeout)
    }

    /// The process was told to end: the robot is stopped whether or not a node is served.
    pub fn signalled(&mut self) -> Stop {
        let wheels = self.session.take().map_or([0, 0], |session| session.wheels);
        Stop { reason: StopReason::Signalled, wheels }
    }

    fn end(&mut self, reason: StopReason) -> Option<Stop> {
        self.session.take().map(|session| Stop { reason, wheels: session.wheels })
    }
}

/// Splits the node's bytes into lines, bounded: a line longer than [`MAX_LINE`] is reported as
/// such instead of growing the buffer. Lines end at CR or LF; the line end is not kept.
#[derive(Debug, Clone, Default)]
pub struct LineBuffer {
    line: Vec<u8>,
}

/// One piece of the node's input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Input {
    /// A complete line.
    Line(String),
    /// More than [`MAX_LINE`] bytes without a line end (this many so far).
    Overlong(usize),
}

impl LineBuffer {
    /// The lines completed by `bytes`, in order; an overlong line ends the list.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Input> {
        let mut inputs = Vec::new();
        for &byte in bytes {
            if byte == b'\r' || byte == b'\n' {
                let line = std::mem::take(&mut self.line);
                inputs.push(Input::Line(String::from_utf8_lossy(&line).into_owned()));
            } else {
                self.line.push(byte);
                if self.line.len() > MAX_LINE {
                    inputs.push(Input::Overlong(self.line.len()));
                    self.line.clear();
                    break;
                }
            }
        }
        inputs
    }

    /// Forgets a partial line (a new session starts clean).
    pub fn clear(&mut self) {
        self.line.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::strategy::Strategy;

    const MS: fn(u64) -> Duration = Duration::from_millis;

    fn driving(hold: &mut Hold, at: u64) {
        assert_eq!(hold.node_line("D,400,-1500", MS(at)), Relay::Forward("D,400,-1000\r".into()));
    }

    #[test]
    fn a_node_that_keeps_talking_keeps_its_robot_and_a_silent_one_has_it_stopped() {
        let mut hold = Hold::new(MS(300));
        assert_eq!(hold.deadline(), None);
        assert_eq!(hold.tick(MS(10_000)), None, "no node: nothing to stop");
        hold.connect(MS(1000)).unwrap();
        driving(&mut hold, 1100);
        // Heartbeats every 100 ms and the robot's replies keep the session alive.
        for at in (1200..2000).step_by(100) {
            assert_eq!(hold.tick(MS(at)), None);
            assert_eq!(hold.node_line(&HEARTBEAT_REQUEST.line(), MS(at)), Relay::Forward("E\r".into()));
            hold.robot_line(MS(at + 5));
        }
        assert_eq!(hold.deadline(), Some(MS(1905 + 300)));
        assert_eq!(hold.tick(MS(2204)), None);
        let stop = hold.tick(MS(2205)).unwrap();
        assert_eq!(stop, Stop { reason: StopReason::HeartbeatLost { silent_for: MS(300) }, wheels: [400, -1000] });
        assert!(!hold.serving());
        assert_eq!(hold.tick(MS(5000)), None, "stopped once");
        assert_eq!(hold.node_line("D,1,1", MS(5000)), Relay::Nothing, "the session is over: nothing more is relayed");
    }

    #[test]
    fn the_silence_counts_from_the_robots_reply_when_the_node_waits_for_it() {
        let mut hold = Hold::new(MS(300));
        hold.connect(MS(0)).unwrap();
        hold.node_line("Q", MS(0));
        hold.robot_line(MS(250));
        assert_eq!(hold.tick(MS(500)), None);
        assert!(hold.tick(MS(550)).is_some());
    }

    #[test]
    fn a_robot_that_chatters_does_not_keep_a_silent_nodes_robot_driving() {
        let mut hold = Hold::new(MS(300));
        hold.connect(MS(0)).unwrap();
        driving(&mut hold, 0);
        hold.robot_line(MS(10));
        for at in (20..400).step_by(20) {
            hold.robot_line(MS(at));
        }
        assert_eq!(hold.deadline(), Some(MS(310)));
        assert_eq!(hold.tick(MS(310)).map(|stop| stop.wheels), Some([400, -1000]));
    }

    #[test]
    fn a_closed_or_failed_connection_stops_the_robot_with_its_last_speeds() {
        let mut hold = Hold::new(MS(300));
        hold.connect(MS(0)).unwrap();
        driving(&mut hold, 10);
        assert_eq!(hold.node_closed(), Some(Stop { reason: StopReason::NodeClosed, wheels: [400, -1000] }));
        assert_eq!(hold.node_closed(), None);
        hold.connect(MS(20)).unwrap();
        assert_eq!(hold.node_line("D,5,5", MS(21)), Relay::Forward("D,5,5\r".into()));
        assert_eq!(hold.node_line("S", MS(22)), Relay::Forward("S\r".into()));
        let stop = hold.node_failed("connection reset".into()).unwrap();
        assert_eq!(stop.wheels, [0, 0], "an S was relayed last");
        hold.connect(MS(30)).unwrap();
        assert_eq!(hold.node_not_reading().map(|stop| stop.reason), Some(StopReason::NodeNotReading));
    }

    #[test]
    fn one_node_at_a_time_and_the_next_after_the_session_ends() {
        let mut hold = Hold::new(MS(300));
        hold.connect(MS(0)).unwrap();
        assert_eq!(hold.connect(MS(1)), Err(Busy));
        hold.node_closed();
        assert_eq!(hold.connect(MS(2)), Ok(()));
    }

    #[test]
    fn malformed_lines_stop_the_robot_and_blank_ones_are_ignored() {
        for line in ["X,1", "D,1", "D,a,b", "H", "DD,1,2"] {
            let mut hold = Hold::new(MS(300));
            hold.connect(MS(0)).unwrap();
            driving(&mut hold, 1);
            let Relay::Stop(stop) = hold.node_line(line, MS(2)) else { panic!("{line:?} was relayed") };
            assert!(matches!(stop.reason, StopReason::Malformed { .. }), "{line:?}: {stop:?}");
            assert_eq!(stop.wheels, [400, -1000]);
        }
        let mut hold = Hold::new(MS(300));
        hold.connect(MS(0)).unwrap();
        assert_eq!(hold.node_line("", MS(250)), Relay::Nothing);
        assert!(hold.tick(MS(300)).is_some(), "a blank line is not a heartbeat");
        hold.connect(MS(400)).unwrap();
        let stop = hold.node_overlong(MAX_LINE + 1).unwrap();
        assert_eq!(stop.reason, StopReason::Malformed { line: String::new(), error: SercomError::TooLong(MAX_LINE + 1) });
    }

    #[test]
    fn a_signal_stops_the_robot_with_or_without_a_node() {
        let mut hold = Hold::new(MS(300));
        assert_eq!(hold.signalled(), Stop { reason: StopReason::Signalled, wheels: [0, 0] });
        hold.connect(MS(0)).unwrap();
        driving(&mut hold, 1);
        assert_eq!(hold.signalled().wheels, [400, -1000]);
        assert!(!hold.serving());
    }

    #[test]
    fn times_that_go_backwards_do_not_shorten_the_allowance() {
        let mut hold = Hold::new(MS(300));
        hold.connect(MS(1000)).unwrap();
        hold.node_line("E", MS(900));
        assert_eq!(hold.deadline(), Some(MS(1300)));
        assert_eq!(hold.tick(MS(100)), None);
    }

    proptest::proptest! {
        /// Whatever a node sends, the rule never panics, relays only requests the firmware reads
        /// with their speeds in range, and a session it ended stays ended.
        #[test]
        fn no_input_panics_the_rule_or_gets_an_unchecked_line_through(
            chunks in proptest::collection::vec(
                proptest::prop_oneof![
                    proptest::collection::vec(proptest::num::u8::ANY, 0..400),
                    proptest::string::string_regex("([DdEQNPSVRHz]|DD)(,-?[0-9]{1,7}){0,3}\r")
                        .unwrap()
                        .prop_map(String::into_bytes),
                ],
                0..12,
            )
        ) {
            let mut hold = Hold::new(MS(300));
            let mut lines = LineBuffer::default();
            hold.connect(MS(0)).unwrap();
            for (at, chunk) in chunks.iter().enumerate() {
                for input in lines.push(chunk) {
                    let relay = match input {
                        Input::Line(line) => hold.node_line(&line, MS(at as u64)),
                        Input::Overlong(length) => hold.node_overlong(length).map_or(Relay::Nothing, Relay::Stop),
                    };
                    match relay {
                        Relay::Forward(line) => {
                            proptest::prop_assert!(hold.serving());
                            let request = Request::parse(&line);
                            proptest::prop_assert!(request.is_ok(), "{:?}", line);
                            if let Ok(Request::SetSpeed { left, right }) = request {
                                proptest::prop_assert!(left.abs() <= MAX_WHEEL_SPEED && right.abs() <= MAX_WHEEL_SPEED);
                            }
                        }
                        Relay::Stop(_) => proptest::prop_assert!(!hold.serving()),
                        Relay::Nothing => {}
                    }
                }
            }
        }
    }

    #[test]
    fn lines_are_split_at_either_line_end_and_bounded() {
        let mut lines = LineBuffer::default();
        assert_eq!(lines.push(b"D,1,"), vec![]);
        assert_eq!(lines.push(b"2\rE\r\nQ"), vec![Input::Line("D,1,2".into()), Input::Line("E".into()), Input::Line(String::new())]);
        assert_eq!(lines.push(b"\n"), vec![Input::Line("Q".into())]);
        let long = vec![b'D'; MAX_LINE + 10];
        assert_eq!(lines.push(&long), vec![Input::Overlong(MAX_LINE + 1)]);
        lines.clear();
        assert_eq!(lines.push(b"S\r"), vec![Input::Line("S".into())]);
        assert_eq!(heartbeat_period(DEFAULT_HEARTBEAT_TIMEOUT), MS(100));
    }
}
