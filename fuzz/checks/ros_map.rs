//! ROS `map_server` maps: whatever the bytes, reading them as the YAML file and as the image
//! (PGM, PPM or PNG) returns; a decoded image never exceeds the reader's caps, and has one
//! mean per pixel.

use std::path::Path;

use world::terrain::{decode_image, RosMapYaml, MAX_IMAGE_SIDE};

pub fn check(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = RosMapYaml::parse(text);
    }
    if let Ok((width, height, means)) = decode_image(data, Path::new("fuzz.pgm")) {
        assert!(width > 0 && height > 0 && width <= MAX_IMAGE_SIDE as usize && height <= MAX_IMAGE_SIDE as usize);
        assert_eq!(means.len(), width * height);
        assert!(means.iter().all(|m| (0.0..=255.0).contains(m)));
    }
}
