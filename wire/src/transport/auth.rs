//! Authentication of TCP connections with a fleet secret, for fleets that reach beyond one host.
//!
//! Same-host iceoryx2 relies on the operating system's user permissions (its shared memory is the
//! user's); TCP listens on a network, where anyone who can reach the port could otherwise connect
//! and send a well-formed frame claiming any rank. With a [`FleetKey`] every connection is
//! authenticated, both ways, before it carries a frame, and every frame after that carries a
//! tag, so a stranger, a replayed connection or an injected frame is refused. Built from
//! well-kept crates (`hmac`, `sha2`); the construction is the usual challenge-response:
//!
//! 1. the accepting side sends `MRCA`, a version byte and a fresh 16-byte nonce `ns`;
//! 2. the connecting side answers with its own fresh nonce `nc` and
//!    `HMAC-SHA256(key, "mrc client" ‖ ns ‖ nc)`;
//! 3. the accepting side checks it (in constant time) and answers
//!    `HMAC-SHA256(key, "mrc server" ‖ nc ‖ ns)`, which the connecting side checks;
//! 4. both derive the session key `HMAC-SHA256(key, "mrc session" ‖ ns ‖ nc)`, and every frame
//!    (connections carry data one way: connector to acceptor) travels as its length, the frame
//!    and the first 16 bytes of `HMAC-SHA256(session, sequence number ‖ frame)`, the sequence
//!    number counting frames on that connection from 0.
//!
//! Fresh nonces on both sides make a recorded handshake useless on a new connection; the session
//! key and the sequence number make a recorded or reordered frame fail its tag. Nothing is
//! encrypted: the fleet's messages (maps, tokens, poses) are not secret, only who may send them.
//! A connection that fails any check is logged and closed by the TCP transport.

use std::path::Path;

use hmac::{Hmac, Mac};
use sha2::Sha256;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

type HmacSha256 = Hmac<Sha256>;

/// The handshake's magic.
const MAGIC: &[u8; 4] = b"MRCA";
/// The handshake's version.
const VERSION: u8 = 1;
/// Bytes of each nonce.
const NONCE: usize = 16;
/// Bytes of a full HMAC-SHA256.
const MAC: usize = 32;
/// Bytes of a frame's tag (a truncated HMAC-SHA256).
pub const FRAME_TAG: usize = 16;
/// The shortest secret accepted, bytes.
pub const MIN_KEY_BYTES: usize = 16;

/// A fleet's shared secret. Its bytes are never printed ([`std::fmt::Debug`] shows a placeholder)
/// and never leave the file it was read from.
#[derive(Clone)]
pub struct FleetKey(Vec<u8>);

impl std::fmt::Debug for FleetKey {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter.write_str("FleetKey(<secret>)")
    }
}

/// Why a key could not be used or a connection was refused.
#[derive(Debug, thiserror::Error)]
pub enum AuthError {
    /// The key file could not be read.
    #[error("cannot read the fleet key file {path}: {cause}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        cause: std::io::Error,
    },
    /// Group or others may read or write the key file.
    #[error("the fleet key file {path} has mode {mode:o}; it must be readable by its owner only (chmod 600)")]
    Permissions {
        /// The file.
        path: String,
        /// Its permission bits.
        mode: u32,
    },
    /// Too short a secret.
    #[error("the fleet key file {path} holds {len} bytes; a fleet secret needs at least {MIN_KEY_BYTES}")]
    TooShort {
        /// The file.
        path: String,
        /// Its length after trimming.
        len: usize,
    },
    /// The peer did not speak the handshake.
    #[error("the peer did not start the fleet handshake (not one of ours, or a fleet without a key)")]
    NotAHandshake,
    /// The peer's proof did not check out.
    #[error("the peer does not know the fleet secret")]
    BadProof,
    /// The connection failed during the handshake.
    #[error("the connection failed during the handshake: {0}")]
    Io(#[from] std::io::Error),
}

impl FleetKey {
    /// A key from its bytes (at least [`MIN_KEY_BYTES`]).
    pub fn from_bytes(bytes: &[u8]) -> Option<FleetKey> {
        (bytes.len() >= MIN_KEY_BYTES).then(|| FleetKey(bytes.to_vec()))
    }

    /// Reads the key from `path`: a file only its owner may read or write (mode 0600 or
    /// stricter), holding at least [`MIN_KEY_BYTES`] bytes (surrounding whitespace, such as a
    /// final newline, is not part of the secret). `head -c 32 /dev/urandom | base64 > fleet.key;
    /// chmod 600 fleet.key` makes one.
    pub fn from_file(path: &Path) -> Result<FleetKey, AuthError> {
        use std::os::unix::fs::PermissionsExt;
        let shown = path.display().to_string();
        let metadata = std::fs::metadata(path).map_err(|cause| AuthError::Read { path: shown.clone(), cause })?;
        let mode = metadata.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(AuthError::Permissions { path: shown, mode });
        }
        let bytes = std::fs::read(path).map_err(|cause| AuthError::Read { path: shown.clone(), cause })?;
        let secret = bytes.trim_ascii();
        FleetKey::from_bytes(secret).ok_or(AuthError::TooShort { path: shown, len: secret.len() })
    }

    fn mac(&self, parts: &[&[u8]]) -> [u8; MAC] {
        mac_with(&self.0, parts)
    }

    /// The secret itself, for the fleet's other authenticated protocol (the robot bridge's,
    /// `bridge::protocol::auth`, which cannot depend on this crate). Never log or send it.
    pub fn secret(&self) -> &[u8] {
        &self.0
    }
}

fn mac_with(key: &[u8], parts: &[&[u8]]) -> [u8; MAC] {
    // HMAC takes a key of any length, so construction cannot fail.
    let mut mac = <HmacSha256 as Mac>::new_from_slice(key).unwrap_or_else(|_| unreachable!("HMAC accepts every key length"));
    for part in parts {
        mac.update(part);
    }
    mac.finalize().into_bytes().into()
}

fn verify_with(key: &[u8], parts: &[&[u8]], tag: &[u8]) -> bool {
    let mut mac = <HmacSha256 as Mac>::new_from_slice(key).unwrap_or_else(|_| unreachable!("HMAC accepts every key length"));
    for part in parts {
        mac.update(part);
    }
    // Constant time, and a truncated tag compares its prefix.
    mac.verify_truncated_left(tag).is_ok()
}

fn nonce() -> [u8; NONCE] {
    let mut nonce = [0u8; NONCE];
    rand::fill(&mut nonce);
    nonce
}

/// Tags the frames a connecting side sends.
#[derive(Debug)]
pub struct Sealer {
    session: [u8; MAC],
    sequence: u64,
}

impl Sealer {
    /// Appends `frame` to `out` as it travels: length (little-endian u32), frame, tag.
    pub fn seal(&mut self, frame: &[u8], out: &mut Vec<u8>) {
        out.extend_from_slice(&(frame.len() as u32).to_le_bytes());
        out.extend_from_slice(frame);
        let tag = mac_with(&self.session, &[&self.sequence.to_le_bytes(), frame]);
        out.extend_from_slice(&tag[..FRAME_TAG]);
        self.sequence += 1;
    }
}

/// Checks the frames an accepting side receives.
#[derive(Debug)]
pub struct Opener {
    session: [u8; MAC],
    sequence: u64,
}

impl Opener {
    /// Whether `tag` is the right tag of `frame` as the next frame on this connection.
    pub fn open(&mut self, frame: &[u8], tag: &[u8; FRAME_TAG]) -> bool {
        let ok = verify_with(&self.session, &[&self.sequence.to_le_bytes(), frame], tag);
        self.sequence += 1;
        ok
    }
}

/// Bytes of the accepting side's first message: magic, version, its nonce.
pub const HELLO_BYTES: usize = MAGIC.len() + 1 + NONCE;
/// Bytes of the connecting side's answer: its nonce and its proof.
pub const ANSWER_BYTES: usize = NONCE + MAC;
/// Bytes of the accepting side's proof.
pub const PROOF_BYTES: usize = MAC;
/// Bytes of each side's nonce.
pub const NONCE_BYTES: usize = NONCE;

/// The accepting side's half of the handshake as a state machine over byte arrays, so that it
/// can be driven without a socket (the fuzz check `fuzz/checks/tcp_handshake.rs` does): it
/// sends [`AcceptingHandshake::hello`] (step 1), and [`AcceptingHandshake::check_answer`] takes
/// the connecting side's answer and returns the proof to send back and the frame checker (step
/// 3). [`accept`] is this over a TCP stream, with a fresh nonce.
#[derive(Debug)]
pub struct AcceptingHandshake {
    server_nonce: [u8; NONCE],
}

impl AcceptingHandshake {
    /// The handshake with the accepting side's nonce `server_nonce` (fresh for every
    /// connection: [`accept`] draws it from the operating system's generator).
    pub fn new(server_nonce: [u8; NONCE]) -> AcceptingHandshake {
        AcceptingHandshake { server_nonce }
    }

    /// Step 1: `MRCA`, the version, the nonce.
    pub fn hello(&self) -> [u8; HELLO_BYTES] {
        let mut hello = [0u8; HELLO_BYTES];
        hello[..MAGIC.len()].copy_from_slice(MAGIC);
        hello[MAGIC.len()] = VERSION;
        hello[MAGIC.len() + 1..].copy_from_slice(&self.server_nonce);
        hello
    }

    /// Step 3: checks the connecting side's answer (in constant time); if it proves the key,
    /// the accepting side's own proof to send back and the checker of the connection's frames.
    pub fn check_answer(&self, key: &FleetKey, answer: &[u8; ANSWER_BYTES]) -> Result<([u8; PROOF_BYTES], Opener), AuthError> {
        let (client_nonce, proof) = answer.split_at(NONCE);
        if !verify_with(&key.0, &[b"mrc client", &self.server_nonce, client_nonce], proof) {
            return Err(AuthError::BadProof);
        }
        let own_proof = key.mac(&[b"mrc server", client_nonce, &self.server_nonce]);
        Ok((own_proof, Opener { session: key.mac(&[b"mrc session", &self.server_nonce, client_nonce]), sequence: 0 }))
    }
}

/// The connecting side's half of the handshake over byte arrays (see [`AcceptingHandshake`]):
/// [`ConnectingHandshake::answer`] reads the accepting side's hello and returns the answer to
/// send (step 2), then [`ConnectingHandshake::check_proof`] checks the accepting side's proof and
/// returns the tagger of the connection's frames (step 3). [`connect`] is this over a TCP
/// stream, with a fresh nonce.
#[derive(Debug)]
pub struct ConnectingHandshake {
    server_nonce: [u8; NONCE],
    client_nonce: [u8; NONCE],
}

impl ConnectingHandshake {
    /// Step 2: refuses a `hello` that is not this handshake at this version; otherwise the
    /// answer (`client_nonce`, fresh for every connection, and the proof of the key) and the
    /// handshake waiting for the accepting side's proof.
    pub fn answer(
        key: &FleetKey,
        hello: &[u8; HELLO_BYTES],
        client_nonce: [u8; NONCE],
    ) -> Result<([u8; ANSWER_BYTES], ConnectingHandshake), AuthError> {
        if &hello[..MAGIC.len()] != MAGIC || hello[MAGIC.len()] != VERSION {
            return Err(AuthError::NotAHandshake);
        }
        let mut server_nonce = [0u8; NONCE];
        server_nonce.copy_from_slice(&hello[MAGIC.len() + 1..]);
        let mut answer = [0u8; ANSWER_BYTES];
        answer[..NONCE].copy_from_slice(&client_nonce);
        answer[NONCE..].copy_from_slice(&key.mac(&[b"mrc client", &server_nonce, &client_nonce]));
        Ok((answer, ConnectingHandshake { server_nonce, client_nonce }))
    }

    /// Step 3: checks the accepting side's proof (in constant time); if it proves the key, the
    /// tagger of the frames this side sends.
    pub fn check_proof(self, key: &FleetKey, proof: &[u8; PROOF_BYTES]) -> Result<Sealer, AuthError> {
        if !verify_with(&key.0, &[b"mrc server", &self.client_nonce, &self.server_nonce], proof) {
            return Err(AuthError::BadProof);
        }
        Ok(Sealer { session: key.mac(&[b"mrc session", &self.server_nonce, &self.client_nonce]), sequence: 0 })
    }
}

/// The accepting side's handshake (steps 1 and 3 of the module docs) on a TCP stream.
pub async fn accept(stream: &mut TcpStream, key: &FleetKey) -> Result<Opener, AuthError> {
    let handshake = AcceptingHandshake::new(nonce());
    stream.write_all(&handshake.hello()).await?;
    let mut answer = [0u8; ANSWER_BYTES];
    stream.read_exact(&mut answer).await.map_err(|_| AuthError::NotAHandshake)?;
    let (proof, opener) = handshake.check_answer(key, &answer)?;
    stream.write_all(&proof).await?;
    Ok(opener)
}

/// The connecting side's handshake (steps 2 and 3 of the module docs) on a TCP stream.
pub async fn connect(stream: &mut TcpStream, key: &FleetKey) -> Result<Sealer, AuthError> {
    let mut hello = [0u8; HELLO_BYTES];
    stream.read_exact(&mut hello).await.map_err(|_| AuthError::NotAHandshake)?;
    let (answer, handshake) = ConnectingHandshake::answer(key, &hello, nonce())?;
    stream.write_all(&answer).await?;
    let mut proof = [0u8; PROOF_BYTES];
    stream.read_exact(&mut proof).await.map_err(|_| AuthError::BadProof)?;
    handshake.check_proof(key, &proof)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tag_checks_only_for_its_frame_its_place_and_its_session() {
        let session = [7u8; MAC];
        let mut sealer = Sealer { session, sequence: 0 };
        let mut opener = Opener { session, sequence: 0 };
        let mut wire = Vec::new();
        sealer.seal(b"first", &mut wire);
        sealer.seal(b"second", &mut wire);
        let tag = |at: usize, len: usize| -> [u8; FRAME_TAG] { wire[at + 4 + len..at + 4 + len + FRAME_TAG].try_into().unwrap() };
        let (first_tag, second_tag) = (tag(0, 5), tag(4 + 5 + FRAME_TAG, 6));
        // Out of order: the second frame's tag is not valid as the first.
        assert!(!Opener { session, sequence: 0 }.open(b"second", &second_tag));
        assert!(opener.open(b"first", &first_tag));
        assert!(opener.open(b"second", &second_tag));
        // Replayed: the first frame again, third on the connection.
        assert!(!opener.open(b"first", &first_tag));
        // Another session.
        assert!(!Opener { session: [8u8; MAC], sequence: 0 }.open(b"first", &first_tag));
        assert!(!Opener { session, sequence: 0 }.open(b"firsT", &first_tag));
    }

    #[test]
    fn the_handshake_driven_from_bytes_agrees_between_keyed_sides_and_refuses_another_key() {
        let key = FleetKey::from_bytes(b"the fleet's own secret").unwrap();
        let other = FleetKey::from_bytes(b"another fleet's secret").unwrap();
        let accepting = AcceptingHandshake::new([1; NONCE]);
        let (answer, connecting) = ConnectingHandshake::answer(&key, &accepting.hello(), [2; NONCE]).unwrap();
        let (proof, mut opener) = accepting.check_answer(&key, &answer).unwrap();
        let mut sealer = connecting.check_proof(&key, &proof).unwrap();
        let mut wire = Vec::new();
        sealer.seal(b"hello", &mut wire);
        assert!(opener.open(b"hello", wire[4 + 5..].try_into().unwrap()));
        // A side with another key fails on either end.
        assert!(matches!(accepting.check_answer(&other, &answer), Err(AuthError::BadProof)));
        let (_, stranger) = ConnectingHandshake::answer(&other, &accepting.hello(), [2; NONCE]).unwrap();
        assert!(matches!(stranger.check_proof(&other, &proof), Err(AuthError::BadProof)));
        // Not our hello at all.
        let mut hello = accepting.hello();
        hello[0] = b'X';
        assert!(matches!(ConnectingHandshake::answer(&key, &hello, [2; NONCE]), Err(AuthError::NotAHandshake)));
    }

    #[test]
    fn a_key_file_must_be_private_and_long_enough() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("wire-fleet-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("fleet.key");
        std::fs::write(&path, "0123456789abcdef0123456789abcdef\n").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(matches!(FleetKey::from_file(&path), Err(AuthError::Permissions { mode: 0o644, .. })));
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        let key = FleetKey::from_file(&path).unwrap();
        assert_eq!(format!("{key:?}"), "FleetKey(<secret>)");
        std::fs::write(&path, "short\n").unwrap();
        assert!(matches!(FleetKey::from_file(&path), Err(AuthError::TooShort { len: 5, .. })));
        assert!(matches!(FleetKey::from_file(&dir.join("missing")), Err(AuthError::Read { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
