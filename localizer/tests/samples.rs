//! A shared-memory frame sample is input from another process (`localizer serve` reads the
//! world-server's stream): whatever its bytes, reading it returns a frame or a named error, and
//! a frame that reads decodes without a panic to headings in [0, 2π). The fuzz target
//! `fuzz/fuzz_targets/localizer_frame.rs` does the same with coverage guidance (nightly only);
//! this runs in the test suite.

use localizer::{FrameError, FrameHeader, FrameRef, Localizer};
use proptest::collection::vec;
use proptest::prelude::*;

fn decodes_or_refuses(bytes: &[u8]) -> Result<(), TestCaseError> {
    match FrameRef::from_sample(bytes) {
        Ok(frame) => {
            let header = frame.header();
            prop_assert_eq!(bytes.len(), FrameHeader::BYTES + header.width as usize * header.height as usize * 3);
            let decoded = Localizer::uncalibrated().decode_ref(frame);
            prop_assert!(decoded.is_ok(), "an uncalibrated decoder refused a frame: {decoded:?}");
            let Ok(config) = decoded else { return Ok(()) };
            prop_assert!(config.robots.iter().all(|r| (0.0..std::f64::consts::TAU).contains(&r.heading_rad)));
        }
        Err(FrameError::WrongLength { .. } | FrameError::BadSize { .. }) => {}
        Err(other) => prop_assert!(false, "unexpected error {other:?}"),
    }
    Ok(())
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic(bytes in vec(any::<u8>(), 0..400)) {
        decodes_or_refuses(&bytes)?;
    }

    /// A well-formed header over pixels of any length and content, sizes included that do not
    /// match (a truncated or padded sample) and sizes of zero.
    #[test]
    fn a_header_over_any_pixels_never_panics(
        width in 0u32..12,
        height in 0u32..12,
        sequence in any::<u64>(),
        capture_time_ns in any::<u64>(),
        wall_time_ns in any::<u64>(),
        pixels in vec(any::<u8>(), 0..500),
    ) {
        let header = FrameHeader { sequence, capture_time_ns, width, height, wall_time_ns };
        let mut sample = header.to_bytes().to_vec();
        sample.extend(pixels);
        decodes_or_refuses(&sample)?;
    }

    /// Huge sizes in the header (which would overflow a naive `width * height * 3`) are refused.
    #[test]
    fn huge_sizes_are_refused(width in any::<u32>(), height in any::<u32>(), pixels in vec(any::<u8>(), 0..64)) {
        let header = FrameHeader { width, height, ..FrameHeader::default() };
        let mut sample = header.to_bytes().to_vec();
        sample.extend(pixels);
        decodes_or_refuses(&sample)?;
    }
}
