//! The wire frame decoder: whatever the bytes, `wire::decode` and `wire::frame::check_header`
//! return (never panic) and agree on the header, and a frame that decodes re-encodes to a frame
//! that decodes to the same sender and message (the encoder stamps a new `sent_us`; messages
//! are compared by their debug text, so a NaN the bytes carried compares equal to itself).

use wire::frame::{check_header, MAX_FRAME_BYTES};

pub fn check(data: &[u8]) {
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
            let again = wire::decode(&bytes).expect("a re-encoded frame decodes");
            assert_eq!(again.from, envelope.from, "re-encoded frame has another sender");
            assert_eq!(format!("{:?}", again.message), format!("{:?}", envelope.message), "re-encoded frame differs");
        }
    }
}
