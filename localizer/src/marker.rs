//! The marker a robot wears on top (thesis 3.6.1, figure 3.10): what it looks like, how an id
//! maps to its colours, and a printable SVG of it.
//!
//! A marker is a black card carrying three strips along the robot's forward axis: a cyan strip
//! in the middle, whose centroid is the robot's position; in front of it the *large* strip and
//! behind it the *small* strip, each in one of `c` identity colours. The direction from the small
//! strip to the large one is the robot's heading, so the large strip faces forward. The large and
//! the small strip have the same length along the axis but different widths, so both centroids
//! lie on the axis and their areas differ by a factor of about two.
//!
//! Identity: with `c` identity colours there are `c²` ids, one per ordered pair (large colour,
//! small colour), same-colour pairs included: the two strips are separate blobs (the cyan strip
//! lies between them) and are told apart by area, so a red-red marker decodes as well as a
//! red-green one. Id `k` wears large colour `k / c` and small colour `k % c` (indices into
//! [`IDENTITY_COLOURS`]); rank `r` wears id `r` by default. The thesis counts the same `3² = 9`
//! for three colours; its "up to five robots" and "square root of n+1 colours" are slips
//! (`c = √n` identity colours, `√n + 1` with cyan).
//!
//! What it is not: the decoder's rules (those are in [`crate::decode`]); the geometry here is the
//! one both the renderer draws and the decoder expects.

use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// A colour a marker is printed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MarkerColour {
    /// The centre strip of every marker (detection and position).
    Cyan,
    /// Identity colour 0.
    Red,
    /// Identity colour 1.
    Green,
    /// Identity colour 2.
    Blue,
    /// Identity colour 3.
    Yellow,
    /// Identity colour 4.
    Magenta,
}

/// The identity colours in index order. With `c` colours a marker set uses the first `c`; red,
/// green and blue come first because they lie furthest apart in hue (120° each way), and yellow
/// and magenta, which sit between them, only join when more than nine ids are needed.
pub const IDENTITY_COLOURS: [MarkerColour; 5] =
    [MarkerColour::Red, MarkerColour::Green, MarkerColour::Blue, MarkerColour::Yellow, MarkerColour::Magenta];

/// The card the strips are printed on.
pub const CARD_RGB: [u8; 3] = [25, 25, 25];

impl MarkerColour {
    /// The nominal sRGB of the printed colour: what the renderer draws and what the default
    /// colour table expects. Saturated but not pure, as printer inks are.
    pub fn rgb(self) -> [u8; 3] {
        match self {
            MarkerColour::Cyan => [0, 190, 210],
            MarkerColour::Red => [215, 35, 35],
            MarkerColour::Green => [35, 165, 60],
            MarkerColour::Blue => [35, 65, 200],
            MarkerColour::Yellow => [230, 205, 30],
            MarkerColour::Magenta => [200, 45, 175],
        }
    }

    /// The colour's name, lowercase.
    pub fn name(self) -> &'static str {
        match self {
            MarkerColour::Cyan => "cyan",
            MarkerColour::Red => "red",
            MarkerColour::Green => "green",
            MarkerColour::Blue => "blue",
            MarkerColour::Yellow => "yellow",
            MarkerColour::Magenta => "magenta",
        }
    }
}

/// A robot's marker id, `0..c²`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct MarkerId(pub u32);

/// Errors of the marker module.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MarkerError {
    /// The id is not below `c²`.
    #[error("marker id {id} is out of range: {colours} identity colours give ids 0 to {}", colours * colours - 1)]
    IdOutOfRange {
        /// The id asked for.
        id: u32,
        /// The marker set's number of identity colours.
        colours: u8,
    },
    /// The number of identity colours is not 1 to 5.
    #[error("a marker set has 1 to {max} identity colours, not {0}", max = IDENTITY_COLOURS.len())]
    BadColourCount(u8),
}

/// Which identity colours are in use: `c` of them give `c²` ids.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "MarkerSetFile")]
pub struct MarkerSet {
    /// Invariant: 1 to `IDENTITY_COLOURS.len()` (checked on construction and when read).
    colours: u8,
}

/// A marker set as a file holds it, before its check.
#[derive(Deserialize)]
struct MarkerSetFile {
    colours: u8,
}

impl TryFrom<MarkerSetFile> for MarkerSet {
    type Error = MarkerError;

    fn try_from(file: MarkerSetFile) -> Result<MarkerSet, MarkerError> {
        MarkerSet::new(file.colours)
    }
}

impl Default for MarkerSet {
    /// Three identity colours, nine ids: the thesis's marker set.
    fn default() -> Self {
        MarkerSet { colours: 3 }
    }
}

impl MarkerSet {
    /// A set of `colours` identity colours (1 to 5).
    ///
    /// # Errors
    /// [`MarkerError::BadColourCount`] outside 1 to 5.
    pub fn new(colours: u8) -> Result<MarkerSet, MarkerError> {
        if colours == 0 || usize::from(colours) > IDENTITY_COLOURS.len() {
            return Err(MarkerError::BadColourCount(colours));
        }
        Ok(MarkerSet { colours })
    }

    /// The smallest set with at least `robots` ids (at least the default three colours, so a
    /// fleet that grows to nine keeps its markers).
    ///
    /// # Errors
    /// [`MarkerError::BadColourCount`] for more than 25 robots.
    pub fn for_robots(robots: usize) -> Result<MarkerSet, MarkerError> {
        let mut colours = 3u8;
        while usize::from(colours) * usize::from(colours) < robots {
            colours += 1;
            if usize::from(colours) > IDENTITY_COLOURS.len() {
                return Err(MarkerError::BadColourCount(colours));
            }
        }
        MarkerSet::new(colours)
    }

    /// The number of identity colours, `c`.
    pub fn colours(&self) -> u8 {
        self.colours
    }

    /// The number of ids, `c²`.
    pub fn ids(&self) -> u32 {
        u32::from(self.colours) * u32::from(self.colours)
    }

    /// The identity colours in use, in index order.
    pub fn identity_colours(&self) -> &'static [MarkerColour] {
        &IDENTITY_COLOURS[..usize::from(self.colours)]
    }

    /// The (large, small) colours of `id`: large `id / c`, small `id % c`.
    ///
    /// # Errors
    /// [`MarkerError::IdOutOfRange`] for `id >= c²`.
    pub fn colours_of(&self, id: MarkerId) -> Result<(MarkerColour, MarkerColour), MarkerError> {
        let c = u32::from(self.colours);
        if id.0 >= c * c {
            return Err(MarkerError::IdOutOfRange { id: id.0, colours: self.colours });
        }
        // Both indices are below c <= 5, so they index IDENTITY_COLOURS.
        Ok((IDENTITY_COLOURS[(id.0 / c) as usize], IDENTITY_COLOURS[(id.0 % c) as usize]))
    }

    /// The id wearing `large` and `small`, if both are identity colours of this set.
    pub fn id_of(&self, large: MarkerColour, small: MarkerColour) -> Option<MarkerId> {
        let index = |colour| self.identity_colours().iter().position(|&c| c == colour);
        let (l, s) = (index(large)?, index(small)?);
        Some(MarkerId((l * usize::from(self.colours) + s) as u32))
    }
}

/// An axis-aligned rectangle in the marker's own frame: metres, x forward, y to the left.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Strip {
    /// Rear edge.
    pub x_min: f64,
    /// Front edge.
    pub x_max: f64,
    /// Half the width (the strip is centred on the axis).
    pub half_width: f64,
}

impl Strip {
    /// Whether the marker-frame point lies on the strip.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x_min && x < self.x_max && y.abs() < self.half_width
    }

    /// The strip's area in m².
    pub fn area(&self) -> f64 {
        (self.x_max - self.x_min) * 2.0 * self.half_width
    }

    /// The strip's centre on the axis.
    pub fn centre_x(&self) -> f64 {
        (self.x_min + self.x_max) / 2.0
    }
}

/// The marker's dimensions, in metres, in its own frame (x forward, y left, origin at the
/// robot's centre, which is the centre of the cyan strip).
///
/// The default card is 62 mm by 30 mm, so its diagonal (68.9 mm) fits on the e-puck's 70 mm top
/// (`world::floor::BodySpec`): two touching robots' cards never overlap, and their strips stay
/// at least two margins (6 mm) apart.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MarkerGeometry {
    /// Half the card's length along the forward axis.
    pub card_half_length: f64,
    /// Half the card's width.
    pub card_half_width: f64,
    /// The centre strip (cyan).
    pub cyan: Strip,
    /// The front strip (the first identity colour of the id).
    pub large: Strip,
    /// The rear strip (the second identity colour), as long as the large one and half as wide.
    pub small: Strip,
}

impl Default for MarkerGeometry {
    /// Strips 16 mm long with 4 mm black gaps; cyan and large 24 mm wide, small 11 mm wide
    /// (areas 384, 384 and 176 mm²); the strips' centres 20 mm apart.
    fn default() -> Self {
        MarkerGeometry {
            card_half_length: 0.031,
            card_half_width: 0.015,
            cyan: Strip { x_min: -0.008, x_max: 0.008, half_width: 0.012 },
            large: Strip { x_min: 0.012, x_max: 0.028, half_width: 0.012 },
            small: Strip { x_min: -0.028, x_max: -0.012, half_width: 0.0055 },
        }
    }
}

impl MarkerGeometry {
    /// What lies at a marker-frame point: `Some(None)` the black card, `Some(Some(part))` a
    /// strip, `None` off the card.
    pub fn part_at(&self, x: f64, y: f64) -> Option<Option<Part>> {
        if x.abs() >= self.card_half_length || y.abs() >= self.card_half_width {
            return None;
        }
        Some(if self.cyan.contains(x, y) {
            Some(Part::Cyan)
        } else if self.large.contains(x, y) {
            Some(Part::Large)
        } else if self.small.contains(x, y) {
            Some(Part::Small)
        } else {
            None
        })
    }

    /// The card's half diagonal: no part of the marker is further than this from its centre.
    pub fn radius(&self) -> f64 {
        self.card_half_length.hypot(self.card_half_width)
    }
}

/// One of a marker's three strips.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// The centre strip.
    Cyan,
    /// The front strip.
    Large,
    /// The rear strip.
    Small,
}

/// A printable SVG of marker `id` at true size (millimetres), with a caption saying which way is
/// forward. The drawing is the default [`MarkerGeometry`]'s; print at 100% scale.
///
/// # Errors
/// [`MarkerError::IdOutOfRange`] for `id >= c²`.
pub fn marker_svg(set: &MarkerSet, geometry: &MarkerGeometry, id: MarkerId) -> Result<String, MarkerError> {
    let (large, small) = set.colours_of(id)?;
    let mm = |m: f64| m * 1000.0;
    let (hl, hw) = (mm(geometry.card_half_length), mm(geometry.card_half_width));
    // The drawing puts forward to the right (+x) and the robot's left up; SVG's y points down,
    // so marker y maps to -y.
    let margin = 12.0;
    let (width, height) = (2.0 * hl + 2.0 * margin, 2.0 * hw + 2.0 * margin + 14.0);
    let mut svg = String::new();
    // Writing into a String cannot fail.
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}mm" height="{height}mm" viewBox="{} {} {width} {height}">"#,
        -hl - margin,
        -hw - margin
    );
    let _ = writeln!(svg, r#"  <title>marker id {} (large {}, small {})</title>"#, id.0, large.name(), small.name());
    let rect = |svg: &mut String, x0: f64, x1: f64, half: f64, rgb: [u8; 3]| {
        let _ = writeln!(
            svg,
            r#"  <rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="rgb({},{},{})"/>"#,
            mm(x0),
            -mm(half),
            mm(x1 - x0),
            2.0 * mm(half),
            rgb[0],
            rgb[1],
            rgb[2]
        );
    };
    rect(&mut svg, -geometry.card_half_length, geometry.card_half_length, geometry.card_half_width, CARD_RGB);
    rect(&mut svg, geometry.cyan.x_min, geometry.cyan.x_max, geometry.cyan.half_width, MarkerColour::Cyan.rgb());
    rect(&mut svg, geometry.large.x_min, geometry.large.x_max, geometry.large.half_width, large.rgb());
    rect(&mut svg, geometry.small.x_min, geometry.small.x_max, geometry.small.half_width, small.rgb());
    // A cut line around the card and the forward arrow outside it.
    let _ = writeln!(
        svg,
        r#"  <rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="none" stroke="rgb(160,160,160)" stroke-width="0.2" stroke-dasharray="1,1"/>"#,
        -hl - 1.0,
        -hw - 1.0,
        2.0 * hl + 2.0,
        2.0 * hw + 2.0
    );
    let _ = writeln!(
        svg,
        r#"  <path d="M {:.2} 0 L {:.2} 0 M {:.2} -2 L {:.2} 0 L {:.2} 2" stroke="black" stroke-width="0.5" fill="none"/>"#,
        hl + 2.0,
        hl + 10.0,
        hl + 8.0,
        hl + 10.0,
        hl + 8.0
    );
    let _ = writeln!(
        svg,
        r#"  <text x="0" y="{:.2}" font-family="sans-serif" font-size="3.5" text-anchor="middle">id {}: large {} strip faces forward (arrow), small {} at the rear</text>"#,
        hw + 9.0,
        id.0,
        large.name(),
        small.name()
    );
    let _ = writeln!(
        svg,
        r#"  <text x="0" y="{:.2}" font-family="sans-serif" font-size="3" text-anchor="middle">print at 100%: card {:.0} x {:.0} mm, centre of the cyan strip over the robot's centre</text>"#,
        hw + 14.0,
        2.0 * hl,
        2.0 * hw
    );
    svg.push_str("</svg>\n");
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip_through_their_colours() {
        for colours in 1..=5 {
            let set = MarkerSet::new(colours).unwrap();
            assert_eq!(set.ids(), u32::from(colours).pow(2));
            for id in 0..set.ids() {
                let (large, small) = set.colours_of(MarkerId(id)).unwrap();
                assert_eq!(set.id_of(large, small), Some(MarkerId(id)));
            }
            assert!(set.colours_of(MarkerId(set.ids())).is_err());
        }
        assert_eq!(MarkerSet::default().colours_of(MarkerId(5)).unwrap(), (MarkerColour::Green, MarkerColour::Blue));
        assert_eq!(MarkerSet::default().id_of(MarkerColour::Cyan, MarkerColour::Red), None);
        assert!(MarkerSet::new(0).is_err() && MarkerSet::new(6).is_err());
        assert_eq!(MarkerSet::for_robots(16).unwrap().colours(), 4);
        assert_eq!(MarkerSet::for_robots(5).unwrap().colours(), 3);
        assert!(MarkerSet::for_robots(26).is_err());
    }

    #[test]
    fn the_default_card_fits_on_an_e_puck() {
        let g = MarkerGeometry::default();
        assert!(2.0 * g.radius() < 0.07);
        // Strips are separated by black and lie on the card.
        assert!(g.small.x_max < g.cyan.x_min && g.cyan.x_max < g.large.x_min);
        assert!(g.large.x_max < g.card_half_length && -g.small.x_min < g.card_half_length);
        assert!(g.large.area() > 2.0 * g.small.area());
        assert_eq!(g.part_at(0.0, 0.0), Some(Some(Part::Cyan)));
        assert_eq!(g.part_at(0.02, 0.0), Some(Some(Part::Large)));
        assert_eq!(g.part_at(-0.02, 0.0), Some(Some(Part::Small)));
        assert_eq!(g.part_at(-0.02, 0.01), Some(None));
        assert_eq!(g.part_at(0.04, 0.0), None);
    }

    #[test]
    fn the_svg_names_its_colours_and_forward() {
        let svg = marker_svg(&MarkerSet::default(), &MarkerGeometry::default(), MarkerId(5)).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("large green strip faces forward"));
        assert!(svg.contains("rgb(35,65,200)"), "the small strip is blue");
        assert!(marker_svg(&MarkerSet::default(), &MarkerGeometry::default(), MarkerId(9)).is_err());
    }

    #[test]
    fn a_marker_set_is_checked_when_read() {
        assert_eq!(serde_json::from_str::<MarkerSet>(r#"{"colours":4}"#).unwrap(), MarkerSet::new(4).unwrap());
        assert!(serde_json::from_str::<MarkerSet>(r#"{"colours":9}"#).is_err());
        assert!(serde_json::from_str::<MarkerSet>(r#"{"colours":0}"#).is_err());
    }
}
