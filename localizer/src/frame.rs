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
        let header = FrameHeader { sequence, capture_time_ns, width: image.width(), height: image.height() };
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
        let header = FrameHeader { sequence: 3, capture_time_ns: 7, width: 5, height: 4 };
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
    fn wrong_lengths_and_sizes_are_errors() {
        let header = FrameHeader { width: 4, height: 4, ..FrameHeader::default() };
        assert!(matches!(FrameRef::new(header, &[0; 47]), Err(FrameError::WrongLength { expected: 48, got: 47, .. })));
        assert!(matches!(Frame::black(FrameHeader { width: 0, ..header }), Err(FrameError::BadSize { .. })));
        assert!(FrameRef::new(header, &[0; 48]).is_ok());
    }
}
