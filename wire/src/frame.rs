//! The frame: the single place where messages become bytes and back.
//!
//! Layout: 4 bytes magic `MRCF`, a little-endian u16 protocol version, then the postcard
//! encoding of an [`Envelope`]. Postcard is serde-based, maintained, has a documented, stable
//! wire format and runs on microcontrollers, which matters for real robot bridges. Stream
//! transports add their own length prefix; iceoryx2 samples carry one frame each.

use serde::{Deserialize, Serialize};

use crate::endpoint::Endpoint;
use crate::messages::Message;

/// The magic bytes that open every frame.
pub const MAGIC: [u8; 4] = *b"MRCF";

/// The protocol version this build speaks; bump it on any change to [`Message`].
pub const PROTOCOL_VERSION: u16 = 18;

/// The largest frame accepted from a peer (a full-map token of a 1000x1000 map fits).
pub const MAX_FRAME_BYTES: usize = 4 * 1024 * 1024;

/// A message with its sender.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// Who sent it.
    pub from: Endpoint,
    /// When the sender encoded it: microseconds since the Unix epoch on the sender's clock (0:
    /// unknown). On one host, a receiver's clock minus this is the message's whole way through
    /// the transport (encoding, sending, flight, receiving, decoding); across hosts it also holds
    /// the clocks' offset.
    pub sent_us: u64,
    /// What it says.
    pub message: Message,
}

/// Why bytes from a peer are not a frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Fewer bytes than a header.
    #[error("frame too short: {0} bytes, the header alone is 6")]
    TooShort(usize),
    /// The bytes do not start with the magic: not our protocol at all.
    #[error("not a fleet frame (bad magic bytes {0:02x?})")]
    BadMagic([u8; 4]),
    /// The peer speaks another protocol version.
    #[error("protocol version mismatch: peer speaks version {theirs}, this build speaks version {ours}")]
    VersionMismatch {
        /// The peer's version.
        theirs: u16,
        /// Ours.
        ours: u16,
    },
    /// The frame exceeds [`MAX_FRAME_BYTES`].
    #[error("frame of {0} bytes exceeds the limit of {MAX_FRAME_BYTES}")]
    TooLarge(usize),
    /// The body does not decode.
    #[error("malformed message body: {0}")]
    Body(String),
}

/// Encodes `message` from `from` as a frame.
pub fn encode(from: Endpoint, message: &Message) -> Result<Vec<u8>, FrameError> {
    let mut bytes = Vec::with_capacity(64);
    bytes.extend_from_slice(&MAGIC);
    bytes.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    let envelope = EnvelopeRef { from, sent_us: wall_us(), message };
    let body = postcard::to_allocvec(&envelope).map_err(|e| FrameError::Body(e.to_string()))?;
    bytes.extend_from_slice(&body);
    if bytes.len() > MAX_FRAME_BYTES {
        return Err(FrameError::TooLarge(bytes.len()));
    }
    Ok(bytes)
}

/// Decodes a frame; never panics, whatever the bytes.
pub fn decode(bytes: &[u8]) -> Result<Envelope, FrameError> {
    if bytes.len() > MAX_FRAME_BYTES {
        return Err(FrameError::TooLarge(bytes.len()));
    }
    check_header(bytes)?;
    postcard::from_bytes(&bytes[6..]).map_err(|e| FrameError::Body(e.to_string()))
}

/// Checks a frame's magic and version without decoding its body.
pub fn check_header(bytes: &[u8]) -> Result<(), FrameError> {
    if bytes.len() < 6 {
        return Err(FrameError::TooShort(bytes.len()));
    }
    let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if magic != MAGIC {
        return Err(FrameError::BadMagic(magic));
    }
    let theirs = u16::from_le_bytes([bytes[4], bytes[5]]);
    if theirs != PROTOCOL_VERSION {
        return Err(FrameError::VersionMismatch { theirs, ours: PROTOCOL_VERSION });
    }
    Ok(())
}

#[derive(Serialize)]
struct EnvelopeRef<'a> {
    from: Endpoint,
    sent_us: u64,
    message: &'a Message,
}

/// Microseconds since the Unix epoch (0 if the clock is before it).
fn wall_us() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{orchestrator_to_robot, Message};

    #[test]
    fn round_trips() {
        let message = Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop);
        let before = wall_us();
        let bytes = encode(Endpoint::Orchestrator, &message).unwrap();
        let after = wall_us();
        let envelope = decode(&bytes).unwrap();
        assert!((before..=after).contains(&envelope.sent_us), "{} not in {before}..={after}", envelope.sent_us);
        assert_eq!(envelope, Envelope { from: Endpoint::Orchestrator, sent_us: envelope.sent_us, message });
    }

    #[test]
    fn rejects_other_versions_and_garbage() {
        let message = Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop);
        let mut bytes = encode(Endpoint::Orchestrator, &message).unwrap();
        let other = PROTOCOL_VERSION + 1;
        bytes[4..6].copy_from_slice(&other.to_le_bytes());
        let err = decode(&bytes).unwrap_err();
        assert_eq!(err, FrameError::VersionMismatch { theirs: other, ours: PROTOCOL_VERSION });
        assert!(err.to_string().contains(&format!("version {other}")));
        assert!(matches!(decode(b"GET / HTTP/1.1\r\n"), Err(FrameError::BadMagic(_))));
        assert!(matches!(decode(b"MR"), Err(FrameError::TooShort(2))));
        let mut truncated = encode(Endpoint::World, &message).unwrap();
        truncated.truncate(6);
        assert!(matches!(decode(&truncated), Err(FrameError::Body(_))));
    }
}
