//! The robot bridge protocol: how a robot-node drives a robot that runs its own controller (a
//! ROS 2 robot behind a small adapter, a hobby robot), over TCP. The spec, with examples, is
//! docs/bridge-protocol.md; this module is its one encoder and decoder.
//!
//! Each frame is one JSON object on one line (UTF-8, ended by `\n`, at most [`MAX_FRAME`]
//! bytes), an externally tagged message: `{"goal": {"id": 3, "x_m": 0.45, "y_m": -1.15}}`. JSON
//! lines rather than the fleet's postcard frames, so an adapter is an afternoon's work in any
//! language with a JSON library; versioned by the `hello` both sides send first.
//!
//! The node connects; both sides send `hello` with the protocol name and version, and each
//! checks the other's. Then the node sends `origin` once it knows where the robot stands (its
//! start cell's centre, facing north), `goal`s one at a time, `stop`, and a `heartbeat` every
//! [`HEARTBEAT_MS`]; the robot sends `pose` (at least every [`POSE_STALE_MS`] while it drives),
//! `arrived` for a goal it reached, `sensors`, and `fault` when it cannot go on. A robot must
//! stop its wheels when the connection closes or no frame came from the node for
//! [`ROBOT_WATCHDOG_MS`]: that is what makes a SIGKILLed node safe.

use serde::{Deserialize, Serialize};
use thiserror::Error;

pub mod auth;

/// The protocol's name in `hello`.
pub const PROTOCOL: &str = "mrc-bridge";
/// The version this build speaks; a peer with another is refused.
pub const VERSION: u32 = 1;
/// The longest frame, newline included.
pub const MAX_FRAME: usize = 64 * 1024;
/// The node's heartbeat period, milliseconds.
pub const HEARTBEAT_MS: u64 = 200;
/// A robot stops its wheels when the node has been silent this long, milliseconds.
pub const ROBOT_WATCHDOG_MS: u64 = 1000;
/// While a goal is being driven to, a node fails the robot when no `pose` or `arrived` came for
/// this long, milliseconds.
pub const POSE_STALE_MS: u64 = 1000;

/// A pose on the floor, in the grid's frame (x east, y north, metres; heading in radians
/// counter-clockwise from east).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorPose {
    /// x, metres.
    pub x_m: f64,
    /// y, metres.
    pub y_m: f64,
    /// Heading, radians.
    pub heading_rad: f64,
}

/// From the node to the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum NodeToRobot {
    /// The first frame.
    Hello {
        /// [`PROTOCOL`].
        protocol: String,
        /// [`VERSION`].
        version: u32,
        /// The robot's rank in the fleet.
        rank: u16,
    },
    /// The robot stands here now: the frame its poses are given in.
    Origin {
        /// The pose.
        pose: FloorPose,
    },
    /// Drive to this point and report `arrived` with the same id.
    Goal {
        /// The goal's number, increasing.
        id: u64,
        /// x, metres.
        x_m: f64,
        /// y, metres.
        y_m: f64,
    },
    /// Stop the wheels; forget the goal.
    Stop {},
    /// The node is alive.
    Heartbeat {},
    /// With the fleet secret, the answer to the adapter's challenge ([`auth`]): the node's nonce
    /// and its MAC, in hex.
    Proof {
        /// 16 bytes, hex.
        nonce: String,
        /// 32 bytes, hex.
        mac: String,
    },
}

/// From the robot to the node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum RobotToNode {
    /// The first frame.
    Hello {
        /// [`PROTOCOL`].
        protocol: String,
        /// [`VERSION`].
        version: u32,
        /// What the robot is (free text, logged).
        robot: String,
    },
    /// Where the robot is.
    Pose {
        /// The pose.
        pose: FloorPose,
    },
    /// The goal with this id is reached.
    Arrived {
        /// The goal's id.
        id: u64,
    },
    /// Sensor readings (logged; grid missions sense from the map).
    Sensors {
        /// Proximity readings, robot-defined units.
        proximity: Vec<f64>,
    },
    /// The robot cannot go on (it has stopped).
    Fault {
        /// Why.
        reason: String,
    },
    /// With the fleet secret, the adapter's first line ([`auth`]): its nonce, in hex.
    Challenge {
        /// 16 bytes, hex.
        nonce: String,
    },
    /// With the fleet secret, the adapter's answer to a correct proof ([`auth`]): its MAC, in hex.
    Accepted {
        /// 32 bytes, hex.
        mac: String,
    },
}

/// What is wrong with a frame.
#[derive(Debug, Error)]
pub enum FrameError {
    /// Longer than [`MAX_FRAME`].
    #[error("a frame longer than {MAX_FRAME} bytes")]
    TooLong,
    /// Not UTF-8 JSON of a known message.
    #[error("a malformed frame: {0}")]
    Malformed(#[from] serde_json::Error),
    /// An authenticated connection's line or handshake was refused.
    #[error(transparent)]
    Auth(#[from] auth::AuthError),
    /// The peer speaks another protocol or version.
    #[error("the peer speaks {protocol} version {version}; this build speaks {PROTOCOL} version {VERSION}")]
    Version {
        /// Its protocol.
        protocol: String,
        /// Its version.
        version: u32,
    },
}

/// One frame of `message`, newline included.
pub fn encode<T: Serialize>(message: &T) -> Vec<u8> {
    // Serialising these types cannot fail: every key is a string and no value is a map with
    // non-string keys; a failure would be a bug here, reported as an empty object.
    let mut bytes = serde_json::to_vec(message).unwrap_or_else(|_| b"{}".to_vec());
    bytes.push(b'\n');
    bytes
}

/// One line of `message`, tagged on an authenticated connection (`session`).
pub fn encode_on<T: Serialize>(session: Option<&mut auth::Session>, message: &T) -> Vec<u8> {
    let frame = encode(message);
    match session {
        Some(session) => session.seal(&frame),
        None => frame,
    }
}

/// Checks a peer's `hello`.
pub fn check_version(protocol: &str, version: u32) -> Result<(), FrameError> {
    if protocol == PROTOCOL && version == VERSION {
        Ok(())
    } else {
        Err(FrameError::Version { protocol: protocol.to_owned(), version })
    }
}

/// Splits a byte stream into frames, holding at most one partial frame.
#[derive(Debug, Default)]
pub struct Decoder {
    pending: Vec<u8>,
}

impl Decoder {
    /// Takes received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.pending.extend_from_slice(bytes);
    }

    /// The next complete frame, if one has arrived. A frame that is too long or malformed is an
    /// error; the stream should then be closed (it cannot be resynchronised reliably).
    pub fn next_frame<T: for<'de> Deserialize<'de>>(&mut self) -> Result<Option<T>, FrameError> {
        self.next_line()?.map(|line| parse(&line)).transpose()
    }

    /// The next complete message; on an authenticated connection (`session`) its tag is
    /// checked first.
    pub fn next_message<T: for<'de> Deserialize<'de>>(&mut self, session: Option<&mut auth::Session>) -> Result<Option<T>, FrameError> {
        let Some(line) = self.next_line()? else { return Ok(None) };
        match session {
            Some(session) => parse(session.open(&line)?).map(Some),
            None => parse(&line).map(Some),
        }
    }

    /// The next complete line, without its newline (an authenticated connection's lines go
    /// through [`auth::Session::open`] before [`parse`]).
    pub fn next_line(&mut self) -> Result<Option<Vec<u8>>, FrameError> {
        let Some(end) = self.pending.iter().position(|&byte| byte == b'\n') else {
            if self.pending.len() > MAX_FRAME {
                return Err(FrameError::TooLong);
            }
            return Ok(None);
        };
        if end + 1 > MAX_FRAME {
            return Err(FrameError::TooLong);
        }
        let mut line: Vec<u8> = self.pending.drain(..=end).collect();
        line.pop();
        Ok(Some(line))
    }
}

/// A frame's JSON as a message.
pub fn parse<T: for<'de> Deserialize<'de>>(json: &[u8]) -> Result<T, FrameError> {
    Ok(serde_json::from_slice(json)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_json_lines_that_round_trip() {
        let goal = NodeToRobot::Goal { id: 3, x_m: 0.45, y_m: -1.15 };
        let bytes = encode(&goal);
        assert_eq!(bytes, b"{\"goal\":{\"id\":3,\"x_m\":0.45,\"y_m\":-1.15}}\n");
        assert_eq!(encode(&NodeToRobot::Stop {}), b"{\"stop\":{}}\n");
        let mut decoder = Decoder::default();
        decoder.push(&bytes[..10]);
        assert!(decoder.next_frame::<NodeToRobot>().unwrap().is_none());
        decoder.push(&bytes[10..]);
        assert_eq!(decoder.next_frame::<NodeToRobot>().unwrap(), Some(goal));
        decoder.push(b"{\"arrived\":{\"id\":3}}\n{\"pose\":{\"pose\":{\"x_m\":1,\"y_m\":2,\"heading_rad\":0}}}\n");
        assert_eq!(decoder.next_frame::<RobotToNode>().unwrap(), Some(RobotToNode::Arrived { id: 3 }));
        assert!(matches!(decoder.next_frame::<RobotToNode>().unwrap(), Some(RobotToNode::Pose { .. })));
    }

    #[test]
    fn bad_frames_and_other_versions_are_named_errors() {
        let mut decoder = Decoder::default();
        decoder.push(b"{\"teleport\":{}}\n");
        assert!(matches!(decoder.next_frame::<RobotToNode>(), Err(FrameError::Malformed(_))));
        let mut decoder = Decoder::default();
        decoder.push(&vec![b'x'; MAX_FRAME + 1]);
        assert!(matches!(decoder.next_frame::<RobotToNode>(), Err(FrameError::TooLong)));
        assert!(check_version(PROTOCOL, VERSION).is_ok());
        let error = check_version("mrc-bridge", 2).unwrap_err().to_string();
        assert!(error.contains("version 2") && error.contains("version 1"), "{error}");
    }

    proptest::proptest! {
        #[test]
        fn no_bytes_panic_the_decoder(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..2000)) {
            let mut decoder = Decoder::default();
            decoder.push(&bytes);
            while let Ok(Some(_)) = decoder.next_frame::<RobotToNode>() {}
        }
    }
}
