//! Colour classification through a lookup table, in the manner of CMVision (Bruce, Balch and
//! Veloso 2000): every pixel's class is one table read, so the cost per pixel does not depend on
//! how the classes were defined.
//!
//! CMVision keeps one bit-mask table per YUV channel and ANDs three reads, which makes every
//! class a box in YUV. Here the table is one 3-D table over RGB quantised to 5 bits per channel
//! (32768 one-byte entries, 32 KiB, about an L1 cache): one read per pixel, and a class can have
//! any shape. What fills it is a [`ColourModel`]: per class, a Gaussian over chromaticity
//! `(r, g) / (r + g + b)` and a least brightness `r + g + b`. Chromaticity is what uneven
//! lighting leaves unchanged (a darker patch of the same ink scales all three channels), and the
//! brightness floor keeps the black card and sensor noise in the dark out of every class. A
//! table entry takes the class whose Mahalanobis distance at the bin's centre is smallest, if it
//! is within [`ColourModel::max_distance`]; otherwise it is background.

use serde::{Deserialize, Serialize};

use crate::marker::{MarkerColour, IDENTITY_COLOURS};

/// A pixel class: 0 background, 1 cyan, `2 + i` identity colour `i` of [`IDENTITY_COLOURS`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Class(pub u8);

impl Class {
    /// Everything that is no marker colour.
    pub const BACKGROUND: Class = Class(0);
    /// The centre strip's class.
    pub const CYAN: Class = Class(1);
    /// The number of classes, background included.
    pub const COUNT: usize = 2 + IDENTITY_COLOURS.len();

    /// The class of a marker colour.
    pub fn of(colour: MarkerColour) -> Class {
        match colour {
            MarkerColour::Cyan => Class::CYAN,
            // IDENTITY_COLOURS holds every other colour, so the position exists.
            other => Class(2 + IDENTITY_COLOURS.iter().position(|&c| c == other).unwrap_or(0) as u8),
        }
    }

    /// The colour of a class, `None` for background or an unknown class.
    pub fn colour(self) -> Option<MarkerColour> {
        match self.0 {
            0 => None,
            1 => Some(MarkerColour::Cyan),
            k => IDENTITY_COLOURS.get(usize::from(k) - 2).copied(),
        }
    }
}

/// `(r, g) / (r + g + b)` and `r + g + b` of an RGB triple.
pub fn chroma_brightness(rgb: [f64; 3]) -> ([f64; 2], f64) {
    let s = rgb[0] + rgb[1] + rgb[2];
    if s <= 0.0 {
        return ([1.0 / 3.0, 1.0 / 3.0], 0.0);
    }
    ([rgb[0] / s, rgb[1] / s], s)
}

/// One colour's model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourClassModel {
    /// The colour.
    pub colour: MarkerColour,
    /// Mean chromaticity `(r, g) / (r + g + b)`.
    pub chroma_mean: [f64; 2],
    /// Covariance of the chromaticity.
    pub chroma_cov: [[f64; 2]; 2],
    /// The least brightness `r + g + b` (0 to 765) a pixel of this colour has.
    pub min_brightness: f64,
}

/// What fills the lookup table: one Gaussian per colour and a distance limit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourModel {
    /// The colours, cyan and the identity colours that may appear.
    pub classes: Vec<ColourClassModel>,
    /// The largest Mahalanobis distance at which a colour still claims a bin.
    pub max_distance: f64,
}

/// The spread of the default model's Gaussians in chromaticity, each axis. 0.035 with
/// [`ColourModel::max_distance`] 3 accepts a disc of radius 0.105 around each nominal ink:
/// about half the distance between the two closest inks (cyan and green, 0.21) and clear of
/// the grey floor (at least 0.2 from every ink), and wide enough for sensor noise of 8 levels on
/// a strip dimmed to 60% (about 0.04).
pub const DEFAULT_CHROMA_SIGMA: f64 = 0.035;

/// The default model's least brightness: 120 of 765, below every ink dimmed to 60% (green, the
/// darkest, is 260 at full light) and above the card (75) with noise.
pub const DEFAULT_MIN_BRIGHTNESS: f64 = 120.0;

impl Default for ColourModel {
    /// Every marker colour at its nominal ink ([`MarkerColour::rgb`]), with a Gaussian that is
    /// [`DEFAULT_CHROMA_SIGMA`] wide across and longer towards grey: a pixel on a strip's edge,
    /// or blurred, mixes the ink with the neutral card, which moves its chromaticity along the
    /// line from the ink to grey. Along that line the spread is a fifth of the ink's distance to
    /// grey (at least [`DEFAULT_CHROMA_SIGMA`]), so at distance 3 a colour reaches 60% of the way
    /// to grey and never the floor.
    fn default() -> Self {
        let classes = std::iter::once(MarkerColour::Cyan)
            .chain(IDENTITY_COLOURS)
            .map(|colour| {
                let mean = chroma_brightness(colour.rgb().map(f64::from)).0;
                ColourClassModel {
                    colour,
                    chroma_mean: mean,
                    chroma_cov: mixing_covariance(mean, DEFAULT_CHROMA_SIGMA),
                    min_brightness: DEFAULT_MIN_BRIGHTNESS,
                }
            })
            .collect();
        ColourModel { classes, max_distance: 3.0 }
    }
}

/// A covariance `across` wide in every direction and longer along the line from `mean` to grey
/// (1/3, 1/3), where mixing with the neutral card moves an ink's pixels: there the spread is a
/// fifth of the distance to grey, if that is more.
pub fn mixing_covariance(mean: [f64; 2], across: f64) -> [[f64; 2]; 2] {
    let grey = 1.0 / 3.0;
    let (dx, dy) = (grey - mean[0], grey - mean[1]);
    let to_grey = dx.hypot(dy);
    if to_grey < 1e-9 {
        return [[across * across, 0.0], [0.0, across * across]];
    }
    let (ux, uy) = (dx / to_grey, dy / to_grey);
    let along = (0.2 * to_grey).max(across).powi(2);
    let across = across * across;
    // Σ = along·u uᵀ + across·(I − u uᵀ).
    [[across + (along - across) * ux * ux, (along - across) * ux * uy], [(along - across) * ux * uy, across + (along - across) * uy * uy]]
}

/// Errors of colour models.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ColourError {
    /// A covariance is not positive definite, or a number is not finite.
    #[error("the colour model of {0} is invalid (covariance not positive definite or a value not finite)")]
    Invalid(&'static str),
    /// Too few samples of a colour to fit it.
    #[error("{got} samples of {colour} are too few to learn it (need {need})")]
    TooFewSamples {
        /// The colour.
        colour: &'static str,
        /// Samples found.
        got: usize,
        /// Samples needed.
        need: usize,
    },
}

/// The spread added to a learned colour's chromaticity, each axis. Samples come from the middle
/// of the strips, but the strip's edge pixels mix the ink with the neutral card (and blur mixes
/// all of them), which pulls their chromaticity towards grey; without this floor a flat ink (a
/// rendered one, a well-lit print) would claim its middle only and its blobs would shrink or
/// break. 0.025 at distance 3 reaches 0.075 from the mean across (a third of the way to the
/// nearest other ink), and further towards grey as [`mixing_covariance`] says.
pub const LEARNED_SIGMA_FLOOR: f64 = 0.025;

/// The least samples of a colour [`ColourModel::fit`] accepts.
pub const MIN_SAMPLES: usize = 20;

impl ColourClassModel {
    /// The squared Mahalanobis distance of a chromaticity, `None` if the covariance is singular.
    fn distance2(&self, chroma: [f64; 2]) -> Option<f64> {
        let [[a, b], [c, d]] = self.chroma_cov;
        let det = a * d - b * c;
        if !(det > 0.0 && a > 0.0) {
            return None;
        }
        let (x, y) = (chroma[0] - self.chroma_mean[0], chroma[1] - self.chroma_mean[1]);
        Some((d * x * x - (b + c) * x * y + a * y * y) / det)
    }

    /// Fits a colour to RGB samples of it: mean and covariance of their chromaticity (plus the
    /// [`mixing_covariance`] of [`LEARNED_SIGMA_FLOOR`]), and
    /// 60% of their 2nd-percentile brightness as the least brightness.
    ///
    /// # Errors
    /// [`ColourError::TooFewSamples`] below [`MIN_SAMPLES`].
    pub fn fit(colour: MarkerColour, samples: &[[u8; 3]]) -> Result<ColourClassModel, ColourError> {
        if samples.len() < MIN_SAMPLES {
            return Err(ColourError::TooFewSamples { colour: colour.name(), got: samples.len(), need: MIN_SAMPLES });
        }
        let n = samples.len() as f64;
        let points: Vec<([f64; 2], f64)> = samples.iter().map(|s| chroma_brightness(s.map(f64::from))).collect();
        let mean = points.iter().fold([0.0, 0.0], |m, (c, _)| [m[0] + c[0] / n, m[1] + c[1] / n]);
        let mut cov = [[0.0; 2]; 2];
        for (c, _) in &points {
            let d = [c[0] - mean[0], c[1] - mean[1]];
            for r in 0..2 {
                for k in 0..2 {
                    cov[r][k] += d[r] * d[k] / n;
                }
            }
        }
        let floor = mixing_covariance(mean, LEARNED_SIGMA_FLOOR);
        for r in 0..2 {
            for k in 0..2 {
                cov[r][k] += floor[r][k];
            }
        }
        let mut brightness: Vec<f64> = points.iter().map(|(_, b)| *b).collect();
        brightness.sort_by(f64::total_cmp);
        let low = brightness[(brightness.len() - 1) / 50];
        Ok(ColourClassModel { colour, chroma_mean: mean, chroma_cov: cov, min_brightness: (0.6 * low).max(40.0) })
    }
}

impl ColourModel {
    /// The class of one RGB colour under the model (what a table bin holds).
    pub fn classify(&self, rgb: [f64; 3]) -> Class {
        let (chroma, brightness) = chroma_brightness(rgb);
        let limit = self.max_distance * self.max_distance;
        let mut best: Option<(f64, Class)> = None;
        for class in &self.classes {
            if brightness < class.min_brightness {
                continue;
            }
            if let Some(d2) = class.distance2(chroma) {
                if d2 <= limit && best.is_none_or(|(b, _)| d2 < b) {
                    best = Some((d2, Class::of(class.colour)));
                }
            }
        }
        best.map_or(Class::BACKGROUND, |(_, class)| class)
    }

    /// Checks every class is usable.
    ///
    /// # Errors
    /// [`ColourError::Invalid`] naming the first bad colour.
    pub fn validate(&self) -> Result<(), ColourError> {
        for class in &self.classes {
            let finite = class.chroma_mean.iter().chain(class.chroma_cov.iter().flatten()).all(|v| v.is_finite())
                && class.min_brightness.is_finite();
            if !finite || class.distance2(class.chroma_mean).is_none() {
                return Err(ColourError::Invalid(class.colour.name()));
            }
        }
        if !(self.max_distance.is_finite() && self.max_distance > 0.0) {
            return Err(ColourError::Invalid("the distance limit"));
        }
        Ok(())
    }
}

/// Bits kept per channel.
pub const TABLE_BITS: u32 = 5;

/// The lookup table: one class byte per quantised RGB colour.
#[derive(Clone, PartialEq, Eq)]
pub struct ColourTable {
    /// `2^(3 * TABLE_BITS)` entries, indexed by [`ColourTable::index`].
    entries: Vec<u8>,
}

impl std::fmt::Debug for ColourTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let claimed = self.entries.iter().filter(|&&e| e != 0).count();
        f.debug_struct("ColourTable").field("entries", &self.entries.len()).field("claimed", &claimed).finish()
    }
}

impl ColourTable {
    /// Fills the table from a model, evaluating each bin at its centre.
    pub fn build(model: &ColourModel) -> ColourTable {
        let side = 1usize << TABLE_BITS;
        let shift = 8 - TABLE_BITS;
        let half = f64::from(1u32 << (shift - 1));
        let mut entries = vec![0u8; side * side * side];
        for (i, entry) in entries.iter_mut().enumerate() {
            let (r, g, b) = (i >> (2 * TABLE_BITS), (i >> TABLE_BITS) & (side - 1), i & (side - 1));
            let centre = [r, g, b].map(|q| ((q << shift) as f64) + half);
            *entry = model.classify(centre).0;
        }
        ColourTable { entries }
    }

    /// The table index of a pixel.
    #[inline(always)]
    pub fn index(r: u8, g: u8, b: u8) -> usize {
        let shift = 8 - TABLE_BITS;
        ((usize::from(r) >> shift) << (2 * TABLE_BITS)) | ((usize::from(g) >> shift) << TABLE_BITS) | (usize::from(b) >> shift)
    }

    /// The class of a pixel.
    #[inline(always)]
    pub fn class(&self, r: u8, g: u8, b: u8) -> u8 {
        // index() is below 2^(3 * TABLE_BITS), the table's length.
        self.entries[Self::index(r, g, b)]
    }

    /// The raw entries, for the run builder's inner loop.
    pub(crate) fn entries(&self) -> &[u8] {
        &self.entries
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_table_knows_every_ink_and_not_the_floor() {
        let table = ColourTable::build(&ColourModel::default());
        for colour in std::iter::once(MarkerColour::Cyan).chain(IDENTITY_COLOURS) {
            let [r, g, b] = colour.rgb();
            assert_eq!(table.class(r, g, b), Class::of(colour).0, "{colour:?}");
            // Dimmed to 60% by uneven light, still the same colour.
            let dim = |v: u8| (f64::from(v) * 0.6) as u8;
            assert_eq!(table.class(dim(r), dim(g), dim(b)), Class::of(colour).0, "{colour:?} at 60%");
        }
        assert_eq!(table.class(140, 140, 135), 0, "the floor");
        assert_eq!(table.class(25, 25, 25), 0, "the card");
        assert_eq!(table.class(255, 255, 255), 0, "white");
        assert_eq!(Class::of(MarkerColour::Blue).colour(), Some(MarkerColour::Blue));
        assert_eq!(Class(9).colour(), None);
    }

    #[test]
    fn a_fitted_class_claims_its_samples() {
        let samples: Vec<[u8; 3]> = (0..50).map(|i| [180 + (i % 7) as u8, 60 + (i % 5) as u8, 40]).collect();
        let model = ColourClassModel::fit(MarkerColour::Red, &samples).unwrap();
        let model = ColourModel { classes: vec![model], max_distance: 3.0 };
        model.validate().unwrap();
        let table = ColourTable::build(&model);
        assert_eq!(table.class(183, 62, 40), Class::of(MarkerColour::Red).0);
        assert_eq!(table.class(40, 180, 60), 0);
        assert!(matches!(ColourClassModel::fit(MarkerColour::Red, &samples[..5]), Err(ColourError::TooFewSamples { .. })));
    }
}
