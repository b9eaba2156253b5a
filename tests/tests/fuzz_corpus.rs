//! Every fuzz check (`fuzz/checks/`, one per decoder of outside bytes) on its checked-in corpus
//! (`fuzz/corpus/NAME/`) and on deterministic mutations of every corpus file: each cut at 16
//! places and 64 single bytes changed, drawn from a fixed generator. Runs on stable; a check
//! panics only when its decoder panics or breaks an invariant, which fails the test naming the
//! file and the mutation. Coverage-guided fuzzing of the same checks is a command
//! (`cargo +nightly fuzz run NAME` from `fuzz/`), not a test.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

#[path = "../../fuzz/checks/bridge_protocol.rs"]
mod bridge_protocol;
#[path = "../../fuzz/checks/config.rs"]
mod config;
#[path = "../../fuzz/checks/experiment.rs"]
mod experiment;
#[path = "../../fuzz/checks/frame.rs"]
mod frame;
#[path = "../../fuzz/checks/localizer_frame.rs"]
mod localizer_frame;
#[path = "../../fuzz/checks/moving_ai_map.rs"]
mod moving_ai_map;
#[path = "../../fuzz/checks/ros_map.rs"]
mod ros_map;
#[path = "../../fuzz/checks/sercom_reply.rs"]
mod sercom_reply;
#[path = "../../fuzz/checks/tcp_handshake.rs"]
mod tcp_handshake;

/// A fuzz check: returns, or panics on a broken invariant.
type Check = fn(&[u8]);

const CHECKS: [(&str, Check); 9] = [
    ("frame", frame::check as Check),
    ("localizer_frame", localizer_frame::check as Check),
    ("config", config::check as Check),
    ("experiment", experiment::check as Check),
    ("moving_ai_map", moving_ai_map::check as Check),
    ("ros_map", ros_map::check as Check),
    ("sercom_reply", sercom_reply::check as Check),
    ("bridge_protocol", bridge_protocol::check as Check),
    ("tcp_handshake", tcp_handshake::check as Check),
];

/// SplitMix64: a fixed, dependency-free stream of mutations.
fn next(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The file itself, then its cuts, then its one-byte changes.
fn mutations(data: &[u8], seed: u64) -> Vec<(String, Vec<u8>)> {
    let mut out = vec![("as is".to_owned(), data.to_vec())];
    for k in 1..=16 {
        let at = data.len() * k / 17;
        out.push((format!("cut at {at}"), data[..at].to_vec()));
    }
    let mut state = seed;
    for _ in 0..64 {
        if data.is_empty() {
            break;
        }
        let at = (next(&mut state) % data.len() as u64) as usize;
        let byte = next(&mut state) as u8;
        let mut changed = data.to_vec();
        changed[at] = byte;
        out.push((format!("byte {at} set to {byte:#04x}"), changed));
    }
    out
}

#[test]
fn every_fuzz_check_holds_on_its_corpus_and_its_mutations() {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus");
    let mut failures = Vec::new();
    for (name, check) in CHECKS {
        let dir = corpus.join(name);
        let mut files: Vec<_> =
            std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())).map(|e| e.unwrap().path()).collect();
        files.sort();
        assert!(!files.is_empty(), "{name}: no corpus in {}", dir.display());
        for (i, file) in files.iter().enumerate() {
            let data = std::fs::read(file).unwrap();
            for (mutation, input) in mutations(&data, i as u64 + 1) {
                if catch_unwind(AssertUnwindSafe(|| check(&input))).is_err() {
                    failures.push(format!("{name}: {} ({mutation})", file.display()));
                }
            }
        }
    }
    assert!(failures.is_empty(), "checks failed:\n{}", failures.join("\n"));
}

/// The TCP handshake corpus's keyed transcripts (written by `scripts/tcp-handshake-corpus.py`
/// with Python's `hmac`, from the construction in docs/security.md) are taken by the real
/// handshake, frames and all, so the check's accepting path is exercised by the corpus, and
/// another key's transcript is not: the Rust code and the documented construction agree.
#[test]
fn the_keyed_tcp_handshake_transcripts_of_the_corpus_are_accepted_and_another_keys_is_not() {
    use wire::transport::auth::{AcceptingHandshake, ConnectingHandshake, FleetKey, ANSWER_BYTES, FRAME_TAG, HELLO_BYTES};
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/tcp_handshake");
    let key = FleetKey::from_bytes(tcp_handshake::KEY).unwrap();
    let accepting = AcceptingHandshake::new(tcp_handshake::SERVER_NONCE);
    // A connecting peer's answer, then three tagged frames.
    let taken_frames = |name: &str| -> Option<usize> {
        let data = std::fs::read(corpus.join(name)).unwrap();
        let (_, mut opener) = accepting.check_answer(&key, data[..ANSWER_BYTES].try_into().unwrap()).ok()?;
        let mut rest = &data[ANSWER_BYTES..];
        let mut taken = 0;
        while !rest.is_empty() {
            let len = u32::from_le_bytes(rest[..4].try_into().unwrap()) as usize;
            let (frame, tag) = (&rest[4..4 + len], &rest[4 + len..4 + len + FRAME_TAG]);
            assert!(opener.open(frame, tag.try_into().unwrap()), "{name}: frame {taken} failed its tag");
            taken += 1;
            rest = &rest[4 + len + FRAME_TAG..];
        }
        Some(taken)
    };
    assert_eq!(taken_frames("keyed-connecting-peer"), Some(3));
    assert_eq!(taken_frames("other-key-connecting-peer"), None);
    // An accepting peer's hello and proof, to the check's connecting process.
    let data = std::fs::read(corpus.join("keyed-accepting-peer")).unwrap();
    let (_, connecting) = ConnectingHandshake::answer(&key, data[..HELLO_BYTES].try_into().unwrap(), tcp_handshake::CLIENT_NONCE).unwrap();
    assert!(connecting.check_proof(&key, data[HELLO_BYTES..].try_into().unwrap()).is_ok());
}
