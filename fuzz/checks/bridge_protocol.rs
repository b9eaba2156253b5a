//! The robot bridge protocol's byte stream (docs/bridge-protocol.md), read by a node from an
//! adapter and by an adapter from a node: whatever the bytes, in whatever pieces, the decoder
//! returns frames, "need more" or a named error, never a panic, and never holds more than one
//! frame's limit of pending bytes.

use bridge::protocol::{Decoder, NodeToRobot, RobotToNode};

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
}
