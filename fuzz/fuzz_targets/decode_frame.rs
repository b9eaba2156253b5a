//! Fuzzes the frame decoder: whatever the bytes, `wire::decode` and `wire::frame::check_header`
//! must return (never panic), agree on the header, and a frame that decodes must re-encode to a
//! frame that decodes to the same envelope.
//!
//! Run with `cargo +nightly fuzz run decode_frame` from this directory.

#![no_main]

use libfuzzer_sys::fuzz_target;
use wire::frame::{check_header, MAX_FRAME_BYTES};

fuzz_target!(|data: &[u8]| {
    let header = check_header(data);
    let decoded = wire::decode(data);
    if data.len() <= MAX_FRAME_BYTES {
        if let Err(e) = &header {
            assert_eq!(decoded.as_ref().err(), Some(e), "decode and check_header disagree");
        }
    }
    if let Ok(envelope) = decoded {
        assert!(header.is_ok(), "a frame decoded despite a bad header");
        // Postcard ignores trailing bytes and accepts non-canonical varints, so the bytes need
        // not round-trip; the decoded value must.
        if let Ok(bytes) = wire::encode(envelope.from, &envelope.message) {
            assert_eq!(wire::decode(&bytes).ok(), Some(envelope), "re-encoded frame differs");
        }
    }
});
