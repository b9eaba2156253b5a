//! Camera frames: a small fixed header and `width * height * 3` bytes of RGB8, row by row from
//! the top-left corner.
//!
//! The layout is chosen so that a frame can later be one fixed-size shared-memory sample (the
//! header is `#[repr(C)]`, plain integers; the pixels follow it with no padding and no pointer),
//! and the decoder reads a borrowed [`FrameRef`], so such a sample can be decoded in place. PNG
//! (and binary PPM) encoding and decoding work on bytes; reading files is the binary's business.

use serde::{Deserialize, Serialize};

/// What travels with the pixels.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FrameHeader {
    /// The frame's number in its stream, from 0.
    pub sequence: u64,
    /// When it was captured: world time for a rendered frame, the host's clock for a camera, in
    /// nanoseconds. The localizer copies it into the configuration and never reads a clock.
    pub capture_time_ns: u64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// When the frame entered its stream, on the publishing host's wall clock (nanoseconds since
    /// the Unix epoch; 0 when unknown: simulated runs, image files). The localizer copies it into
    /// the configuration, so a receiver on the same host can tell how old the pixels behind its
    /// view are (the render-to-Look latency of a live camera run).
    pub wall_time_ns: u64,
}

impl FrameHeader {
    /// The header's size in a shared-memory sample: its five fields, little-endian, in
    /// declaration order (the `#[repr(C)]` layout on the little-endian hosts this runs on,
    /// written field by field so no `unsafe` is needed).
    pub const BYTES: usize = 32;

    /// The header as the first [`FrameHeader::BYTES`] bytes of a sample.
    pub fn to_bytes(&self) -> [u8; FrameHeader::BYTES] {
        let mut out = [0u8; FrameHeader::BYTES];
        out[0..8].copy_from_slice(&self.sequence.to_le_bytes());
        out[8..16].copy_from_slice(&self.capture_time_ns.to_le_bytes());
        out[16..20].copy_from_slice(&self.width.to_le_bytes());
        out[20..24].copy_from_slice(&self.height.to_le_bytes());
        out[24..32].copy_from_slice(&self.wall_time_ns.to_le_bytes());
        out
    }

    /// Reads a header from the first bytes of a sample; `None` if there are too few.
    pub fn from_bytes(bytes: &[u8]) -> Option<FrameHeader> {
        let field = |range: std::ops::Range<usize>| bytes.get(range);
        Some(FrameHeader {
            sequence: u64::from_le_bytes(field(0..8)?.try_into().ok()?),
            capture_time_ns: u64::from_le_bytes(field(8..16)?.try_into().ok()?),
            width: u32::from_le_bytes(field(16..20)?.try_into().ok()?),
            height: u32::from_le_bytes(field(20..24)?.try_into().ok()?),
            wall_time_ns: u64::from_le_bytes(field(24..32)?.try_into().ok()?),
        })
    }
}

/// The length of a shared-memory sample of a `width x height` frame: header and pixels.
///
/// # Errors
/// [`FrameError::BadSize`].
pub fn sample_len(width: u32, height: u32) -> Result<usize, FrameError> {
    Ok(FrameHeader::BYTES + frame_len(width, height)?)
}

/// Errors of frames.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// The pixel buffer does not hold `width * height * 3` bytes.
    #[error("a {width}x{height} RGB8 frame has {expected} bytes, got {got}")]
    WrongLength {
        /// Frame width.
        width: u32,
        /// Frame height.
        height: u32,
        /// `width * height * 3`.
        expected: usize,
        /// The buffer's length.
        got: usize,
    },
    /// Width or height is zero, or the frame would not fit in memory.
    #[error("a frame must be between 1x1 and 32768x32768 pixels, not {width}x{height}")]
    BadSize {
        /// Frame width.
        width: u32,
        /// Frame height.
        height: u32,
    },
    /// The bytes are not a PNG or PPM image the decoder understands (a truncated file ends here).
    #[error("not a readable PNG or PPM image: {0}")]
    Image(#[from] image::ImageError),
}

/// The largest side a frame may have; bounds the buffer (32768² * 3 bytes is 3 GiB).
pub const MAX_SIDE: u32 = 32768;

/// `width * height * 3`, if the size is allowed.
pub fn frame_len(width: u32, height: u32) -> Result<usize, FrameError> {
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(FrameError::BadSize { width, height });
    }
    Ok(width as usize * height as usize * 3)
}

/// An owned frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    header: FrameHeader,
    /// Invariant: `header.width * header.height * 3` bytes.
    pixels: Vec<u8>,
}

/// A borrowed frame: a header and a pixel slice of the right length (a shared-memory sample, a
/// frame read from stdin).
#[derive(Debug, Clone, Copy)]
pub struct FrameRef<'a> {
    header: FrameHeader,
    pixels: &'a [u8],
}

impl<'a> FrameRef<'a> {
    /// A view of `pixels` as the frame `header` describes.
    ///
    /// # Errors
    /// [`FrameError::BadSize`] or [`FrameError::WrongLength`].
    pub fn new(header: FrameHeader, pixels: &'a [u8]) -> Result<FrameRef<'a>, FrameError> {
        let expected = frame_len(header.width, header.height)?;
        if pixels.len() != expected {
            return Err(FrameError::WrongLength { width: header.width, height: header.height, expected, got: pixels.len() });
        }
        Ok(FrameRef { header, pixels })
    }

    /// A view of a shared-memory sample: a header ([`FrameHeader::to_bytes`]) and then exactly
    /// the pixels it announces.
    ///
    /// # Errors
    /// [`FrameError::WrongLength`] for a sample shorter than a header or of the wrong length,
    /// [`FrameError::BadSize`] for a header of an impossible size.
    pub fn from_sample(sample: &'a [u8]) -> Result<FrameRef<'a>, FrameError> {
        let header = FrameHeader::from_bytes(sample).ok_or(FrameError::WrongLength {
            width: 0,
            height: 0,
            expected: FrameHeader::BYTES,
            got: sample.len(),
        })?;
        FrameRef::new(header, &sample[FrameHeader::BYTES..])
    }

    /// The header.
    pub fn header(&self) -> FrameHeader {
        self.header
    }

    /// The RGB8 bytes, `width * height * 3` of them.
    pub fn pixels(&self) -> &'a [u8] {
        self.pixels
    }
}

impl Frame {
    /// A black frame.
    ///
    /// # Errors
    /// [`FrameError::BadSize`].
    pub fn black(header: FrameHeader) -> Result<Frame, FrameError> {
        Ok(Frame { header, pixels: vec![0; frame_len(header.width, header.height)?] })
    }

    /// A frame of the given pixels.
    ///
    /// # Errors
    /// [`FrameError::BadSize`] or [`FrameError::WrongLength`].
    pub fn from_pixels(header: FrameHeader, pixels: Vec<u8>) -> Result<Frame, FrameError> {
        FrameRef::new(header, &pixels)?;
        Ok(Frame { header, pixels })
    }

    /// Decodes a PNG or binary PPM image (the format is read from its first bytes) into a frame
    /// with the given sequence number and capture time. Images with alpha or 16-bit channels are
    /// converted to RGB8.
    ///
    /// # Errors
    /// [`FrameError::Image`] for bytes that are not a complete image of a known format, and
    /// [`FrameError::BadSize`].
    pub fn from_image_bytes(bytes: &[u8], sequence: u64, capture_time_ns: u64) -> Result<Frame, FrameError> {
        let image = image::load_from_memory(bytes)?.into_rgb8();
        let header = FrameHeader { sequence, capture_time_ns, width: image.width(), height: image.height(), wall_time_ns: 0 };
        Frame::from_pixels(header, image.into_raw())
    }

    /// The frame as PNG bytes.
    ///
    /// # Errors
    /// [`FrameError::Image`] if the encoder fails (it does not for a valid frame).
    pub fn to_png(&self) -> Result<Vec<u8>, FrameError> {
        let mut out = Vec::new();
        image::ImageEncoder::write_image(
            image::codecs::png::PngEncoder::new(&mut out),
            &self.pixels,
            self.header.width,
            self.header.height,
            image::ExtendedColorType::Rgb8,
        )?;
        Ok(out)
    }

    /// The header.
    pub fn header(&self) -> FrameHeader {
        self.header
    }

    /// Sets the sequence number and capture time.
    pub fn set_stamp(&mut self, sequence: u64, capture_time_ns: u64) {
        self.header.sequence = sequence;
        self.header.capture_time_ns = capture_time_ns;
    }

    /// Sets the wall-clock stamp a publisher gives the frame as it enters its stream.
    pub fn set_wall_time_ns(&mut self, wall_time_ns: u64) {
        self.header.wall_time_ns = wall_time_ns;
    }

    /// The width in pixels.
    pub fn width(&self) -> u32 {
        self.header.width
    }

    /// The height in pixels.
    pub fn height(&self) -> u32 {
        self.header.height
    }

    /// The RGB8 bytes.
    pub fn pixels(&self) -> &[u8] {
        &self.pixels
    }

    /// The RGB8 bytes, to write into (the length cannot change).
    pub fn pixels_mut(&mut self) -> &mut [u8] {
        &mut self.pixels
    }

    /// A borrowed view.
    pub fn as_ref(&self) -> FrameRef<'_> {
        FrameRef { header: self.header, pixels: &self.pixels }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_and_truncation_is_an_error() {
        let header = FrameHeader { sequence: 3, capture_time_ns: 7, width: 5, height: 4, wall_time_ns: 0 };
        let pixels: Vec<u8> = (0..60).map(|i| (i * 4) as u8).collect();
        let frame = Frame::from_pixels(header, pixels).unwrap();
        let png = frame.to_png().unwrap();
        let back = Frame::from_image_bytes(&png, 3, 7).unwrap();
        assert_eq!(back, frame);
        assert!(matches!(Frame::from_image_bytes(&png[..png.len() / 2], 0, 0), Err(FrameError::Image(_))));
        assert!(matches!(Frame::from_image_bytes(b"not an image", 0, 0), Err(FrameError::Image(_))));
        assert!(matches!(Frame::from_image_bytes(&[], 0, 0), Err(FrameError::Image(_))));
    }

    #[test]
    fn a_sample_round_trips_and_a_short_one_is_an_error() {
        let header = FrameHeader { sequence: 9, capture_time_ns: u64::MAX - 1, width: 2, height: 3, wall_time_ns: u64::MAX };
        let mut sample = header.to_bytes().to_vec();
        sample.extend((0..18).map(|i| i as u8));
        assert_eq!(sample.len(), sample_len(2, 3).unwrap());
        let frame = FrameRef::from_sample(&sample).unwrap();
        assert_eq!(frame.header(), header);
        assert_eq!(frame.pixels()[17], 17);
        assert!(matches!(FrameRef::from_sample(&sample[..10]), Err(FrameError::WrongLength { .. })));
        assert!(matches!(FrameRef::from_sample(&sample[..38]), Err(FrameError::WrongLength { expected: 18, got: 6, .. })));
    }

    #[test]
    fn wrong_lengths_and_sizes_are_errors() {
        let header = FrameHeader { width: 4, height: 4, ..FrameHeader::default() };
        assert!(matches!(FrameRef::new(header, &[0; 47]), Err(FrameError::WrongLength { expected: 48, got: 47, .. })));
        assert!(matches!(Frame::black(FrameHeader { width: 0, ..header }), Err(FrameError::BadSize { .. })));
        assert!(FrameRef::new(header, &[0; 48]).is_ok());
    }
}
