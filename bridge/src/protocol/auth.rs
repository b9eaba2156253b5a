//! A bridge connection authenticated with the fleet secret (docs/bridge-protocol.md,
//! "Authentication"): a robot adapter is usually reached over a lab's network, where anyone who
//! can reach its port could otherwise send it goals, and anyone who can answer for it could feed
//! the node poses. The same challenge-response as the fleet's own TCP connections
//! (wire/src/transport/auth.rs), in JSON lines so an adapter needs only its language's HMAC and
//! hex (Python: `hmac`, `hashlib`, `bytes.hex`):
//!
//! 1. the adapter, which listens, sends `{"challenge": {"nonce": HEX(nr)}}`, 16 fresh bytes;
//! 2. the node answers `{"proof": {"nonce": HEX(nn), "mac": HEX(HMAC(key, "mrc-bridge node" ‖ nr ‖ nn))}}`;
//! 3. the adapter checks it and answers `{"accepted": {"mac": HEX(HMAC(key, "mrc-bridge robot" ‖ nn ‖ nr))}}`,
//!    which the node checks: both sides know the secret;
//! 4. both derive `session = HMAC(key, "mrc-bridge session" ‖ nr ‖ nn)`; every later line, in
//!    both directions and starting with the `hello`s, is `HEX(tag) SPACE JSON`, where `tag` is the
//!    first 16 bytes of `HMAC(session, SENDER ‖ n ‖ JSON)`, SENDER `node` or `robot` and `n` the
//!    sender's count of lines sent after the handshake (from 0, a little-endian u64).
//!
//! Fresh nonces on both sides make a recorded handshake useless on a new connection; the
//! session key, the sender and the count make a recorded, reflected or reordered line fail its
//! tag. Nothing is encrypted. Everything here is IO-free: nonces come from the caller.

use hmac::{Hmac, Mac};
use sha2::Sha256;
use thiserror::Error;

use super::{NodeToRobot, RobotToNode};

type HmacSha256 = Hmac<Sha256>;

/// Bytes of each side's nonce.
pub const NONCE_BYTES: usize = 16;
/// Bytes of a line's tag (a truncated HMAC-SHA256).
pub const TAG_BYTES: usize = 16;
const MAC_BYTES: usize = 32;

/// Why a handshake or a line was refused.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum AuthError {
    /// A nonce or MAC field is not hex of the right length.
    #[error("the {what} is not {bytes} bytes of hex")]
    BadHex {
        /// Which field.
        what: &'static str,
        /// Its length in bytes.
        bytes: usize,
    },
    /// The peer's proof did not check out.
    #[error("the peer does not know the fleet secret")]
    BadProof,
    /// A line without its tag.
    #[error("an authenticated line must begin with its tag ({TAG_BYTES} bytes in hex) and a space")]
    Untagged,
    /// A line whose tag did not check out.
    #[error("a line failed its authentication tag (forged, replayed, reflected or reordered)")]
    BadTag,
}

/// Which end of the connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The robot-node (connects).
    Node,
    /// The robot's adapter (listens).
    Robot,
}

impl Side {
    fn label(self) -> &'static [u8] {
        match self {
            Side::Node => b"node",
            Side::Robot => b"robot",
        }
    }
    fn other(self) -> Side {
        match self {
            Side::Node => Side::Robot,
            Side::Robot => Side::Node,
        }
    }
}

/// An authenticated connection's tagging, for one side.
pub struct Session {
    key: [u8; MAC_BYTES],
    me: Side,
    sent: u64,
    received: u64,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter.debug_struct("Session").field("me", &self.me).field("sent", &self.sent).field("received", &self.received).finish()
    }
}

impl Session {
    /// `frame` (a JSON line, as [`super::encode`] returns it) as it travels: its tag in hex, a
    /// space, the line.
    pub fn seal(&mut self, frame: &[u8]) -> Vec<u8> {
        let json = frame.strip_suffix(b"\n").unwrap_or(frame);
        let tag = mac(&self.key, &[self.me.label(), &self.sent.to_le_bytes(), json]);
        self.sent += 1;
        let mut line = hex(&tag[..TAG_BYTES]).into_bytes();
        line.push(b' ');
        line.extend_from_slice(json);
        line.push(b'\n');
        line
    }

    /// The JSON of `line` (a received line without its newline, [`super::Decoder::next_line`])
    /// if its tag is right for the peer's next line.
    pub fn open<'a>(&mut self, line: &'a [u8]) -> Result<&'a [u8], AuthError> {
        let split = TAG_BYTES * 2;
        if line.len() <= split || line[split] != b' ' {
            return Err(AuthError::Untagged);
        }
        let tag = unhex(&line[..split], "tag", TAG_BYTES).map_err(|_| AuthError::Untagged)?;
        let json = &line[split + 1..];
        let ok = verify(&self.key, &[self.me.other().label(), &self.received.to_le_bytes(), json], &tag);
        self.received += 1;
        if ok {
            Ok(json)
        } else {
            Err(AuthError::BadTag)
        }
    }
}

/// The adapter's first line: its fresh `nonce`.
pub fn challenge(robot_nonce: [u8; NONCE_BYTES]) -> RobotToNode {
    RobotToNode::Challenge { nonce: hex(&robot_nonce) }
}

/// The node's side after the challenge: its proof (to send) and what checks the answer.
pub fn prove(key: &[u8], challenge_nonce: &str, node_nonce: [u8; NONCE_BYTES]) -> Result<(NodeToRobot, AwaitingAcceptance), AuthError> {
    let robot_nonce: [u8; NONCE_BYTES] = fixed(challenge_nonce, "challenge's nonce")?;
    let proof = mac(key, &[b"mrc-bridge node", &robot_nonce, &node_nonce]);
    let message = NodeToRobot::Proof { nonce: hex(&node_nonce), mac: hex(&proof) };
    Ok((message, AwaitingAcceptance { key: key.to_vec(), robot_nonce, node_nonce }))
}

/// A node that has sent its proof and waits for the adapter's.
pub struct AwaitingAcceptance {
    key: Vec<u8>,
    robot_nonce: [u8; NONCE_BYTES],
    node_nonce: [u8; NONCE_BYTES],
}

impl std::fmt::Debug for AwaitingAcceptance {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter.write_str("AwaitingAcceptance(<secret>)")
    }
}

impl AwaitingAcceptance {
    /// Checks the adapter's `accepted` MAC; the node's session if it knows the secret.
    pub fn confirm(self, accepted_mac: &str) -> Result<Session, AuthError> {
        let answer: [u8; MAC_BYTES] = fixed(accepted_mac, "accepted MAC")?;
        if !verify(&self.key, &[b"mrc-bridge robot", &self.node_nonce, &self.robot_nonce], &answer) {
            return Err(AuthError::BadProof);
        }
        Ok(Session { key: session_key(&self.key, &self.robot_nonce, &self.node_nonce), me: Side::Node, sent: 0, received: 0 })
    }
}

/// The adapter's side: checks the node's `proof` against the challenge it sent; its answer (to
/// send) and its session if the node knows the secret.
pub fn accept(key: &[u8], robot_nonce: [u8; NONCE_BYTES], node_nonce: &str, node_mac: &str) -> Result<(RobotToNode, Session), AuthError> {
    let node_nonce: [u8; NONCE_BYTES] = fixed(node_nonce, "proof's nonce")?;
    let proof: [u8; MAC_BYTES] = fixed(node_mac, "proof's MAC")?;
    if !verify(key, &[b"mrc-bridge node", &robot_nonce, &node_nonce], &proof) {
        return Err(AuthError::BadProof);
    }
    let answer = mac(key, &[b"mrc-bridge robot", &node_nonce, &robot_nonce]);
    let session = Session { key: session_key(key, &robot_nonce, &node_nonce), me: Side::Robot, sent: 0, received: 0 };
    Ok((RobotToNode::Accepted { mac: hex(&answer) }, session))
}

fn session_key(key: &[u8], robot_nonce: &[u8; NONCE_BYTES], node_nonce: &[u8; NONCE_BYTES]) -> [u8; MAC_BYTES] {
    mac(key, &[b"mrc-bridge session", robot_nonce, node_nonce])
}

fn hmac_over(key: &[u8], parts: &[&[u8]]) -> HmacSha256 {
    // HMAC takes a key of any length, so construction cannot fail.
    let mut mac = <HmacSha256 as Mac>::new_from_slice(key).unwrap_or_else(|_| unreachable!("HMAC accepts every key length"));
    for part in parts {
        mac.update(part);
    }
    mac
}

fn mac(key: &[u8], parts: &[&[u8]]) -> [u8; MAC_BYTES] {
    hmac_over(key, parts).finalize().into_bytes().into()
}

/// In constant time; a truncated tag compares its prefix.
fn verify(key: &[u8], parts: &[&[u8]], tag: &[u8]) -> bool {
    hmac_over(key, parts).verify_truncated_left(tag).is_ok()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|byte| format!("{byte:02x}")).collect()
}

fn unhex(text: &[u8], what: &'static str, bytes: usize) -> Result<Vec<u8>, AuthError> {
    let bad = AuthError::BadHex { what, bytes };
    if text.len() != bytes * 2 {
        return Err(bad);
    }
    let digit = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    text.chunks(2).map(|pair| Some(digit(pair[0])? << 4 | digit(pair[1])?)).collect::<Option<Vec<u8>>>().ok_or(bad)
}

fn fixed<const N: usize>(text: &str, what: &'static str) -> Result<[u8; N], AuthError> {
    let bytes = unhex(text.as_bytes(), what, N)?;
    bytes.try_into().map_err(|_| AuthError::BadHex { what, bytes: N })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::encode;

    const KEY: &[u8] = b"a fleet secret of some length";

    fn handshake(node_key: &[u8], robot_key: &[u8]) -> Result<(Session, Session), AuthError> {
        let robot_nonce = [7u8; NONCE_BYTES];
        let RobotToNode::Challenge { nonce } = challenge(robot_nonce) else { unreachable!() };
        let (proof, waiting) = prove(node_key, &nonce, [9u8; NONCE_BYTES])?;
        let NodeToRobot::Proof { nonce, mac } = proof else { unreachable!() };
        let (accepted, robot) = accept(robot_key, robot_nonce, &nonce, &mac)?;
        let RobotToNode::Accepted { mac } = accepted else { unreachable!() };
        Ok((waiting.confirm(&mac)?, robot))
    }

    #[test]
    fn both_sides_with_the_secret_exchange_tagged_lines_in_order() {
        let (mut node, mut robot) = handshake(KEY, KEY).unwrap();
        for id in 1..=3 {
            let line = node.seal(&encode(&NodeToRobot::Goal { id, x_m: 0.5, y_m: -0.5 }));
            let line = line.strip_suffix(b"\n").unwrap();
            assert_eq!(robot.open(line).unwrap(), encode(&NodeToRobot::Goal { id, x_m: 0.5, y_m: -0.5 }).strip_suffix(b"\n").unwrap());
        }
        let answer = robot.seal(&encode(&RobotToNode::Arrived { id: 3 }));
        assert!(node.open(answer.strip_suffix(b"\n").unwrap()).is_ok());
    }

    #[test]
    fn a_stranger_fails_the_handshake_and_forged_replayed_or_reflected_lines_fail_their_tags() {
        assert_eq!(handshake(b"another secret entirely", KEY).unwrap_err(), AuthError::BadProof);
        assert_eq!(handshake(KEY, b"another secret entirely").unwrap_err(), AuthError::BadProof);

        let (mut node, mut robot) = handshake(KEY, KEY).unwrap();
        let first = node.seal(&encode(&NodeToRobot::Stop {}));
        let first = first.strip_suffix(b"\n").unwrap();
        assert!(robot.open(first).is_ok());
        // Replayed: the count has moved on.
        assert_eq!(robot.open(first), Err(AuthError::BadTag));
        // Forged: a goal with a tag copied from another line.
        let mut forged = first[..TAG_BYTES * 2 + 1].to_vec();
        forged.extend_from_slice(br#"{"goal":{"id":9,"x_m":5,"y_m":5}}"#);
        let (_, mut fresh) = handshake(KEY, KEY).unwrap();
        assert_eq!(fresh.open(&forged), Err(AuthError::BadTag));
        // Reflected: the node's own line sent back to it.
        let (mut node, _) = handshake(KEY, KEY).unwrap();
        let own = node.seal(&encode(&NodeToRobot::Heartbeat {}));
        assert_eq!(node.open(own.strip_suffix(b"\n").unwrap()), Err(AuthError::BadTag));
        // Untagged, and bad hex in the handshake.
        assert_eq!(node.open(br#"{"arrived":{"id":1}}"#), Err(AuthError::Untagged));
        assert!(matches!(prove(KEY, "zz", [0; NONCE_BYTES]), Err(AuthError::BadHex { .. })));
    }
}
