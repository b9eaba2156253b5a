//! The overhead-camera localizer of thesis 3.6.1, as an IO-free library: the marker every robot
//! wears ([`marker`]), the camera model that renders what an overhead camera would see
//! ([`render`]), and the decoder that turns a frame back into the current system configuration
//! (CSC: id, position and heading of every robot) ([`decode`]), with its colour lookup tables
//! ([`colour`]), run-length connected components ([`components`]), floor geometry
//! ([`geometry`]) and calibration ([`calibrate`]).
//!
//! In the thesis's test bed an overhead camera and a PC localise five e-puck robots by the
//! coloured markers on their tops, and every robot pulls the resulting configuration in its Look
//! state (3.5.2, 3.6.1). Here the world-server renders the frames ([`render::render`]) and a
//! localizer decodes them ([`decode::Localizer::decode`]); the same decoder reads a real
//! camera's frames through the `localizer` binary (package `localizer-cli`).
//!
//! What it is not: a process. It reads no files, sockets or clocks and starts no threads:
//! frames arrive as bytes with their capture time in the header, randomness comes from seeded
//! `ChaCha8Rng`s, so a (camera, poses, frame number) triple always renders the same frame and a
//! frame always decodes to the same configuration. Transport (iceoryx2 samples of
//! [`frame::FrameHeader`] plus pixels) and the command line live above it.
//!
//! Where this departs from the thesis's formulas (eqs. 3.8-3.12), and why, is said in
//! [`decode`] and [`geometry`], and listed in docs/algorithms.md.

pub mod calibrate;
pub mod colour;
pub mod components;
pub mod decode;
pub mod frame;
pub mod geometry;
pub mod marker;
pub mod render;
pub mod scenario;

pub use calibrate::{learn, Calibration, CalibrationError, CalibrationReport, KnownFrame};
pub use decode::{Configuration, DecodeError, DecodeParams, Localizer, RobotFix, Unidentified, UnidentifiedMarker};
pub use frame::{Frame, FrameError, FrameHeader, FrameRef};
pub use marker::{marker_svg, MarkerColour, MarkerGeometry, MarkerId, MarkerSet};
pub use render::{render, render_into, saved_frame_files, Arena, CameraModel, MarkerPose, Realism, RenderError};
