//! The localizer's inputs from outside: whatever the bytes, reading them as an image file, as a
//! raw 16x16 RGB8 frame, as a shared-memory frame sample (`FrameRef::from_sample`, what
//! `localizer serve` reads from the world-server's stream), or as a calibration file returns
//! (never panics), and a frame that reads decodes (without a calibration every size is
//! accepted) to headings in [0, 2π).

use localizer::{Calibration, Frame, FrameHeader, FrameRef, Localizer};

pub fn check(data: &[u8]) {
    let mut localizer = Localizer::uncalibrated();
    if let Ok(frame) = Frame::from_image_bytes(data, 0, 0) {
        let config = localizer.decode(&frame).expect("an uncalibrated decoder accepts every frame size");
        assert!(config.robots.iter().all(|r| (0.0..std::f64::consts::TAU).contains(&r.heading_rad)));
    }
    if data.len() >= 16 * 16 * 3 {
        let header = FrameHeader { width: 16, height: 16, ..FrameHeader::default() };
        let frame = FrameRef::new(header, &data[..16 * 16 * 3]).expect("the slice has the frame's length");
        localizer.decode_ref(frame).expect("an uncalibrated decoder accepts every frame size");
    }
    if let Ok(frame) = FrameRef::from_sample(data) {
        let config = localizer.decode_ref(frame).expect("an uncalibrated decoder accepts every frame size");
        assert!(config.robots.iter().all(|r| (0.0..std::f64::consts::TAU).contains(&r.heading_rad)));
    }
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(calibration) = Calibration::from_json(text) {
            let _ = Localizer::new(calibration);
        }
    }
}
