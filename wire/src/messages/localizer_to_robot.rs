//! The overhead-camera localizer to a robot node (thesis 3.6.1, 3.6.2.2): the configuration one
//! frame shows, sent after every decoded frame; a robot in `--localization camera` builds its
//! view from the latest one.

use coord::coverage::Rank;
use serde::{Deserialize, Serialize};

/// A robot the frame shows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fix {
    /// The robot (rank `r` wears marker id `r`).
    pub id: Rank,
    /// Position on the floor, metres (world frame).
    pub x_m: f64,
    /// Position on the floor, metres (world frame).
    pub y_m: f64,
    /// Heading, radians counter-clockwise from the floor's x axis, in `[0, 2π)`.
    pub heading_rad: f64,
}

/// The decoded configuration of one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Configuration {
    /// The frame's sequence number.
    pub sequence: u64,
    /// The frame's capture time, world nanoseconds.
    pub capture_time_ns: u64,
    /// When the frame entered the camera's stream, on the camera host's wall clock (ns since the
    /// Unix epoch; 0 unknown): a robot on the same host measures how old its view is from it.
    pub frame_wall_time_ns: u64,
    /// The robots identified, by id.
    pub robots: Vec<Fix>,
    /// Marker centres not identified, `[x, y]` metres: listed, never guessed.
    pub unidentified: Vec<[f64; 2]>,
}

/// A message from the localizer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// A decoded frame.
    Configuration(Configuration),
}
