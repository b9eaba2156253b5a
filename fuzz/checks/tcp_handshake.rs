//! The TCP fleet handshake and its tagged frames (`wire::transport::auth`, docs/security.md),
//! driven from bytes without a socket: the input is what the peer sends, read once as the
//! connecting side's answer to an accepting process (and then as the tagged frames that
//! follow it), and once as an accepting side's hello and proof to a connecting process. Whatever
//! the bytes, the handshake returns a result and never panics, and it accepts exactly what a
//! peer holding the key would send: an answer, a proof or a frame's tag is taken only when it
//! is, byte for byte, what the real keyed code produces for the same nonces (the oracle is the
//! other half of the same handshake, not a second implementation). Every input also runs the
//! positive control: the bytes a keyed peer sends for the input's own nonces and frames are
//! accepted, and the same bytes are refused by a process holding another key.

use wire::transport::auth::{
    AcceptingHandshake, ConnectingHandshake, FleetKey, Opener, Sealer, ANSWER_BYTES, FRAME_TAG, HELLO_BYTES, NONCE_BYTES, PROOF_BYTES,
};
use wire::transport::tcp::is_plausible_frame_length;

/// The fleet's secret in this check; the corpus's keyed transcripts were made with it.
pub const KEY: &[u8] = b"the tcp handshake check's fleet secret";
/// Another fleet's secret.
const OTHER_KEY: &[u8] = b"another fleet's secret, not ours";
/// The accepting process's nonce when the input plays the connecting peer.
pub const SERVER_NONCE: [u8; NONCE_BYTES] = [0x5a; NONCE_BYTES];
/// The connecting process's nonce when the input plays the accepting peer.
pub const CLIENT_NONCE: [u8; NONCE_BYTES] = [0xc3; NONCE_BYTES];
/// Frames read from one input at most (each is checked twice).
const MAX_FRAMES: usize = 64;

pub fn check(data: &[u8]) {
    let (Some(key), Some(other)) = (FleetKey::from_bytes(KEY), FleetKey::from_bytes(OTHER_KEY)) else {
        unreachable!("both secrets are longer than the minimum")
    };
    input_as_the_connecting_peer(data, &key, &other);
    input_as_the_accepting_peer(data, &key, &other);
}

/// An accepting process (nonce [`SERVER_NONCE`]) reads the input's first [`ANSWER_BYTES`] as
/// the answer to its hello, and what follows as tagged frames.
fn input_as_the_connecting_peer(data: &[u8], key: &FleetKey, other: &FleetKey) {
    let accepting = AcceptingHandshake::new(SERVER_NONCE);
    let Some(answer) = data.get(..ANSWER_BYTES) else { return };
    let answer: [u8; ANSWER_BYTES] = answer.try_into().unwrap_or_else(|_| unreachable!("sliced to its length"));
    let mut client_nonce = [0u8; NONCE_BYTES];
    client_nonce.copy_from_slice(&answer[..NONCE_BYTES]);
    // What a keyed peer answers with the input's nonce: the real connecting code.
    let (keyed_answer, keyed_connecting) =
        ConnectingHandshake::answer(key, &accepting.hello(), client_nonce).expect("the accepting side's own hello is a handshake");
    let input_accepted = accepting.check_answer(key, &answer);
    assert_eq!(input_accepted.is_ok(), answer == keyed_answer, "an answer was taken that is not a keyed peer's, or a keyed one refused");
    // The positive control: the keyed peer's answer is taken, its proof checks on the other side,
    // and a process with another key refuses the same answer.
    let (proof, opener) = accepting.check_answer(key, &keyed_answer).expect("a keyed peer's answer was refused");
    let sealer = keyed_connecting.check_proof(key, &proof).expect("the accepting side's proof was refused by a keyed peer");
    assert!(accepting.check_answer(other, &keyed_answer).is_err(), "a process with another key took a keyed peer's answer");
    let frames = read_tagged_frames(&data[ANSWER_BYTES..], opener, sealer);
    // The positive control for frames: the frames the input carried, tagged by a keyed peer of
    // a new connection with the same nonces, are all taken.
    let (mut sealer, _) = keyed_session(key, &accepting, client_nonce);
    let mut sealed = Vec::new();
    for frame in &frames.seen {
        sealer.seal(frame, &mut sealed);
    }
    let (twin, opener) = keyed_session(key, &accepting, client_nonce);
    let again = read_tagged_frames(&sealed, opener, twin);
    assert_eq!(again.taken, frames.seen.len(), "a keyed peer's tagged frames were refused");
}

/// Both ends of a connection whose sides hold `key`: the connecting side's tagger and the
/// accepting side's checker.
fn keyed_session(key: &FleetKey, accepting: &AcceptingHandshake, client_nonce: [u8; NONCE_BYTES]) -> (Sealer, Opener) {
    let (answer, connecting) = ConnectingHandshake::answer(key, &accepting.hello(), client_nonce).expect("own hello");
    let (proof, opener) = accepting.check_answer(key, &answer).expect("a keyed peer's answer was refused");
    (connecting.check_proof(key, &proof).expect("a keyed peer's proof was refused"), opener)
}

/// A connecting process (nonce [`CLIENT_NONCE`]) reads the input's first [`HELLO_BYTES`] as the
/// accepting peer's hello and the next [`PROOF_BYTES`] as its proof.
fn input_as_the_accepting_peer(data: &[u8], key: &FleetKey, other: &FleetKey) {
    let Some(hello) = data.get(..HELLO_BYTES) else { return };
    let hello: [u8; HELLO_BYTES] = hello.try_into().unwrap_or_else(|_| unreachable!("sliced to its length"));
    let answered = ConnectingHandshake::answer(key, &hello, CLIENT_NONCE);
    let mut server_nonce = [0u8; NONCE_BYTES];
    server_nonce.copy_from_slice(&hello[HELLO_BYTES - NONCE_BYTES..]);
    let accepting = AcceptingHandshake::new(server_nonce);
    // A hello is a handshake exactly when it is the one a process of ours sends with its nonce.
    assert_eq!(answered.is_ok(), hello == accepting.hello(), "a hello was misread");
    let Ok((answer, connecting)) = answered else { return };
    // What a keyed accepting peer proves for that answer: the real accepting code.
    let (keyed_proof, _) = accepting.check_answer(key, &answer).expect("a keyed process's answer was refused by a keyed peer");
    if let Some(proof) = data.get(HELLO_BYTES..HELLO_BYTES + PROOF_BYTES) {
        let proof: [u8; PROOF_BYTES] = proof.try_into().unwrap_or_else(|_| unreachable!("sliced to its length"));
        let input_accepted = connecting.check_proof(key, &proof);
        assert_eq!(input_accepted.is_ok(), proof == keyed_proof, "a proof was taken that is not a keyed peer's, or a keyed one refused");
    }
    // The positive control, and another key's refusal of the keyed peer's proof.
    let (_, connecting) = ConnectingHandshake::answer(key, &hello, CLIENT_NONCE).expect("answered above");
    assert!(connecting.check_proof(key, &keyed_proof).is_ok(), "a keyed peer's proof was refused");
    let (_, stranger) = ConnectingHandshake::answer(other, &hello, CLIENT_NONCE).expect("answered above");
    assert!(stranger.check_proof(other, &keyed_proof).is_err(), "a process with another key took a keyed peer's proof");
}

/// What [`read_tagged_frames`] read: the frames it saw (tag checked or not) and how many of
/// them were taken.
struct Read {
    seen: Vec<Vec<u8>>,
    taken: usize,
}

/// Reads `bytes` as the TCP transport reads an authenticated connection (length, frame, tag;
/// `wire/src/transport/tcp.rs`), with `opener` checking each tag, until the bytes end, a length
/// is implausible or a tag fails (where the transport closes the connection). Every tag taken
/// must be the one `sealer`, the keyed peer of the same handshake, puts on that frame.
fn read_tagged_frames(mut bytes: &[u8], mut opener: Opener, mut sealer: Sealer) -> Read {
    let mut read = Read { seen: Vec::new(), taken: 0 };
    while read.seen.len() < MAX_FRAMES {
        let Some((len, rest)) = bytes.split_first_chunk::<4>() else { break };
        let len = u32::from_le_bytes(*len) as usize;
        if !is_plausible_frame_length(len) || rest.len() < len + FRAME_TAG {
            break;
        }
        let (frame, rest) = rest.split_at(len);
        let (tag, rest) = rest.split_at(FRAME_TAG);
        let tag: [u8; FRAME_TAG] = tag.try_into().unwrap_or_else(|_| unreachable!("split at its length"));
        read.seen.push(frame.to_vec());
        let mut keyed = Vec::new();
        sealer.seal(frame, &mut keyed);
        let taken = opener.open(frame, &tag);
        assert_eq!(taken, keyed[4 + len..] == tag, "a frame's tag was taken that a keyed peer does not send, or a keyed one refused");
        if !taken {
            break;
        }
        read.taken += 1;
        bytes = rest;
    }
    read
}
