//! The robot bridge protocol's byte stream (docs/bridge-protocol.md), read by a node from an
//! adapter and by an adapter from a node: whatever the bytes, in whatever pieces, the decoder
//! returns frames, "need more" or a named error, never a panic, and never holds more than one
//! frame's limit of pending bytes. The same lines go through an authenticated session's tag
//! check (`bridge::protocol::auth`), and the handshake's hex fields through its parsers.

use bridge::protocol::auth;
use bridge::protocol::{Decoder, NodeToRobot, RobotToNode};

const KEY: &[u8] = b"a fuzzing fleet secret";

pub fn check(data: &[u8]) {
    for piece in [1, 7, 64, data.len().max(1)] {
        let mut node_side = Decoder::default();
        let mut robot_side = Decoder::default();
        for chunk in data.chunks(piece) {
            node_side.push(chunk);
            robot_side.push(chunk);
            // Drain what is complete; an error ends the stream, as the callers close it.
            while let Ok(Some(_)) = node_side.next_frame::<RobotToNode>() {}
            while let Ok(Some(_)) = robot_side.next_frame::<NodeToRobot>() {}
        }
    }
    // The handshake's hex fields as a peer might send them: an error or a result, no panic.
    let text = String::from_utf8_lossy(data);
    let _ = auth::prove(KEY, &text, [1; auth::NONCE_BYTES]);
    let _ = auth::accept(KEY, [0; auth::NONCE_BYTES], &text, &text);
    let Some((mut robot, mut node)) = keyed_sessions() else { return };
    let mut decoder = Decoder::default();
    decoder.push(data);
    while let Ok(Some(line)) = decoder.next_line() {
        // Bytes nobody tagged never pass a session's check.
        assert!(robot.open(&line).is_err(), "an untagged line passed the adapter's session: {line:?}");
        assert!(node.open(&line).is_err(), "an untagged line passed the node's session: {line:?}");
    }
}

/// Both sides' sessions after a handshake with the same secret.
fn keyed_sessions() -> Option<(auth::Session, auth::Session)> {
    let robot_nonce = [3; auth::NONCE_BYTES];
    let RobotToNode::Challenge { nonce } = auth::challenge(robot_nonce) else { return None };
    let (NodeToRobot::Proof { nonce, mac }, waiting) = auth::prove(KEY, &nonce, [4; auth::NONCE_BYTES]).ok()? else { return None };
    let (RobotToNode::Accepted { mac }, robot) = auth::accept(KEY, robot_nonce, &nonce, &mac).ok()? else { return None };
    Some((robot, waiting.confirm(&mac).ok()?))
}
