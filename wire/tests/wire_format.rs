//! The wire format is tied to [`PROTOCOL_VERSION`]: postcard is not self-describing, so a field
//! added to anything a message carries (even deep inside, such as an algorithm's parameters in
//! `Start`) changes the bytes, and a process of the old build would read the new ones as a
//! malformed body instead of refusing them by version. This test encodes a fixed set of messages
//! and compares a fingerprint of the bytes with the one recorded for this version: a change to
//! the format fails it until the version is bumped and the fingerprint updated together.

#![allow(clippy::expect_used)]

use coord::coverage::fast::{BeaconId, Epoch, FastMessage, FastTiming, Incarnation, PreferredDirection};
use coord::coverage::node::{Algorithm, AlgorithmParams, CoverageMessage};
use coord::coverage::Rank;
use coord::grid::GridSize;
use wire::frame::PROTOCOL_VERSION;
use wire::messages::orchestrator_to_robot::{self, Start};
use wire::messages::{orchestrator_to_world, Message};

/// (version, fingerprint) of the messages below. When this fails: bump `PROTOCOL_VERSION` in
/// wire/src/frame.rs (and its line in docs/interface.md), then record the new pair here.
const RECORDED: (u16, u64) = (18, 9383869184192667521);

fn samples() -> Vec<Message> {
    let start = Start {
        algorithm: Algorithm::Fast,
        params: AlgorithmParams::default(),
        seed: 7,
        team: vec![Rank(0), Rank(1), Rank(2)],
        size: GridSize { height: 20, width: 30 },
        preferred_direction: PreferredDirection::North,
        timing: FastTiming { token_timeout_ms: 1500, beacon_timeout_ms: 500 },
        token_trap: Some(12),
        join: Some(Incarnation(2)),
        token_hold_ms: 3,
    };
    vec![
        Message::OrchestratorToRobot(orchestrator_to_robot::Message::Start(Box::new(start))),
        Message::OrchestratorToRobot(orchestrator_to_robot::Message::Pause),
        Message::OrchestratorToRobot(orchestrator_to_robot::Message::Stop),
        Message::OrchestratorToWorld(orchestrator_to_world::Message::Killed { rank: Rank(2) }),
        // A death notice names the incarnation that died (since version 17).
        Message::OrchestratorToRobot(orchestrator_to_robot::Message::PeerDown {
            peer: coord::host::NodeId::Robot(Rank(2)),
            incarnation: Some(Incarnation(1)),
        }),
        // The robots' own messages change too (a beacon's fields did, at version 16).
        Message::RobotToRobot(CoverageMessage::Fast(FastMessage::Beacon {
            beacon: BeaconId { from: Rank(1), attempt: 2 },
            incarnation: Incarnation(1),
            epoch: Epoch { number: 3, monitor: Rank(0), monitor_incarnation: Incarnation(0) },
        })),
    ]
}

/// FNV-1a over every sample's postcard encoding, each preceded by its length.
fn fingerprint(messages: &[Message]) -> u64 {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for message in messages {
        let bytes = postcard::to_allocvec(message).expect("every sample encodes");
        for byte in (bytes.len() as u64).to_le_bytes().iter().chain(&bytes) {
            hash ^= u64::from(*byte);
            hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    hash
}

#[test]
fn the_wire_format_changes_only_with_the_protocol_version() {
    let now = (PROTOCOL_VERSION, fingerprint(&samples()));
    assert_eq!(
        now, RECORDED,
        "the encoding of the sample messages changed: bump PROTOCOL_VERSION (wire/src/frame.rs, docs/interface.md) and record the new (version, fingerprint) here"
    );
}
