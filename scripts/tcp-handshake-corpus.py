#!/usr/bin/env python3
"""Writes the seed corpus of the TCP handshake fuzz check (fuzz/corpus/tcp_handshake/).

The transcripts are made here with Python's own `hmac`, from the construction as
docs/security.md describes it, not by the Rust code under test: the fleet-tests check that the
keyed ones are accepted shows the two agree. The key and the fixed nonces are those of
fuzz/checks/tcp_handshake.rs. Run from the repository's root; the frames are copies of
fuzz/corpus/frame/.
"""
import hashlib
import hmac
import struct
from pathlib import Path

KEY = b"the tcp handshake check's fleet secret"
OTHER_KEY = b"another fleet's secret, not ours"
SERVER_NONCE = bytes([0x5A]) * 16  # the check's accepting process
CLIENT_NONCE = bytes([0xC3]) * 16  # the check's connecting process
OUT = Path("fuzz/corpus/tcp_handshake")


def mac(key, *parts):
    return hmac.new(key, b"".join(parts), hashlib.sha256).digest()


def answer_and_frames(key, server_nonce, client_nonce, frames):
    """A connecting peer's answer, then its frames: length, frame, 16-byte tag."""
    session = mac(key, b"mrc session", server_nonce, client_nonce)
    out = client_nonce + mac(key, b"mrc client", server_nonce, client_nonce)
    for sequence, frame in enumerate(frames):
        tag = mac(session, struct.pack("<Q", sequence), frame)[:16]
        out += struct.pack("<I", len(frame)) + frame + tag
    return out


def main():
    frames = [Path("fuzz/corpus/frame", name).read_bytes() for name in ["ready", "goto", "stop"]]
    peer_nonce = bytes(range(16))
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "keyed-connecting-peer").write_bytes(answer_and_frames(KEY, SERVER_NONCE, peer_nonce, frames))
    (OUT / "other-key-connecting-peer").write_bytes(answer_and_frames(OTHER_KEY, SERVER_NONCE, peer_nonce, frames))
    server_nonce = bytes(range(100, 116))
    hello = b"MRCA" + bytes([1]) + server_nonce
    (OUT / "keyed-accepting-peer").write_bytes(hello + mac(KEY, b"mrc server", CLIENT_NONCE, server_nonce))
    stop = frames[2]
    (OUT / "untagged-frame").write_bytes(struct.pack("<I", len(stop)) + stop)


if __name__ == "__main__":
    main()
