//! The geometry between the floor (metres, x right, y up) and the frame (pixels, x right, y
//! down, pixel `(i, j)` covering `[i, i+1) x [j, j+1)`): a plane homography and one-coefficient
//! radial lens distortion.
//!
//! Thesis 3.6.1 converts pixels to metres by a scale per axis (eqs. 3.11-3.12), which holds only
//! when the camera looks straight down and the frame spans the arena exactly; and as printed the
//! two equations invert their ratios. Here the scale is the special case
//! [`Homography::spanning`] (`x = x0 + X_px · W_arena / W_frame`,
//! `y = y0 + (H_frame − Y_px) · H_arena / H_frame`), and a homography fitted to four or more
//! known floor points ([`Homography::fit`]) covers a camera that is tilted or not centred.

use nalgebra::{Matrix3, SMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

/// A point in the plane: metres on the floor, pixels in a frame.
pub type Point2 = (f64, f64);

/// Errors of fitting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// Fewer than four correspondences.
    #[error("a homography needs at least four point pairs, got {0}")]
    TooFewPoints(usize),
    /// The points are (nearly) collinear or repeated, so no unique homography fits them.
    #[error("the points are degenerate (collinear or repeated): no unique homography fits them")]
    Degenerate,
    /// A coordinate is not finite.
    #[error("a point coordinate is not finite")]
    NonFinite,
}

/// A plane projective map, `p' ~ H p` in homogeneous coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Homography(pub [[f64; 3]; 3]);

impl Homography {
    /// The identity.
    pub const IDENTITY: Homography = Homography([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);

    /// Pixels to metres when the frame spans the floor rectangle from `(x0, y0)` of
    /// `arena_w x arena_h` metres exactly (corrected eqs. 3.11-3.12 with an origin).
    pub fn spanning(width_px: u32, height_px: u32, x0: f64, y0: f64, arena_w: f64, arena_h: f64) -> Homography {
        let sx = arena_w / f64::from(width_px);
        let sy = arena_h / f64::from(height_px);
        // x = x0 + X sx; y = y0 + (H - Y) sy = (y0 + arena_h) - Y sy.
        Homography([[sx, 0.0, x0], [0.0, -sy, y0 + arena_h], [0.0, 0.0, 1.0]])
    }

    fn matrix(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|r, c| self.0[r][c])
    }

    fn from_matrix(m: &Matrix3<f64>) -> Homography {
        // Scale so that h33 = 1 when possible, for readable calibration files.
        let scale = if m[(2, 2)].abs() > 1e-12 { m[(2, 2)] } else { 1.0 };
        Homography(std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)] / scale)))
    }

    /// The image of `p`, or `None` on the line at infinity.
    pub fn apply(&self, p: Point2) -> Option<Point2> {
        let h = &self.0;
        let w = h[2][0] * p.0 + h[2][1] * p.1 + h[2][2];
        if w.abs() < 1e-12 {
            return None;
        }
        Some(((h[0][0] * p.0 + h[0][1] * p.1 + h[0][2]) / w, (h[1][0] * p.0 + h[1][1] * p.1 + h[1][2]) / w))
    }

    /// The inverse map, if the matrix is invertible.
    pub fn inverse(&self) -> Option<Homography> {
        self.matrix().try_inverse().map(|m| Homography::from_matrix(&m))
    }

    /// `self` after `first`: `p -> self(first(p))`.
    pub fn after(&self, first: &Homography) -> Homography {
        Homography::from_matrix(&(self.matrix() * first.matrix()))
    }

    /// The least-squares homography taking each `from` to its `to` (the normalised direct linear
    /// transform: both point sets centred and scaled to mean distance √2, the algebraic error
    /// minimised by the smallest eigenvector of `AᵀA`). Exact for four points in general position.
    ///
    /// # Errors
    /// [`GeometryError`] for fewer than four pairs, non-finite or degenerate points.
    pub fn fit(pairs: &[(Point2, Point2)]) -> Result<Homography, GeometryError> {
        if pairs.len() < 4 {
            return Err(GeometryError::TooFewPoints(pairs.len()));
        }
        if pairs.iter().any(|(a, b)| !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite())) {
            return Err(GeometryError::NonFinite);
        }
        let from: Vec<Point2> = pairs.iter().map(|p| p.0).collect();
        let to: Vec<Point2> = pairs.iter().map(|p| p.1).collect();
        let (t_from, t_to) = (normalising(&from)?, normalising(&to)?);
        let mut ata = SMatrix::<f64, 9, 9>::zeros();
        for (a, b) in pairs {
            let (x, y) = t_from.apply(*a).ok_or(GeometryError::Degenerate)?;
            let (u, v) = t_to.apply(*b).ok_or(GeometryError::Degenerate)?;
            let rows = [[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u], [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]];
            for row in rows {
                let r = SMatrix::<f64, 9, 1>::from_row_slice(&row);
                ata += r * r.transpose();
            }
        }
        let eigen = SymmetricEigen::new(ata);
        let mut order: Vec<usize> = (0..9).collect();
        order.sort_by(|&i, &j| eigen.eigenvalues[i].total_cmp(&eigen.eigenvalues[j]));
        // A unique solution has one (near) zero eigenvalue; a second one means the points do not
        // pin the map down.
        if eigen.eigenvalues[order[1]] < 1e-9 * eigen.eigenvalues[order[8]].max(1e-300) {
            return Err(GeometryError::Degenerate);
        }
        let h = eigen.eigenvectors.column(order[0]);
        let normalised = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
        let inv_to = t_to.matrix().try_inverse().ok_or(GeometryError::Degenerate)?;
        let m = inv_to * normalised * t_from.matrix();
        if m.determinant().abs() < 1e-300 || !m.iter().all(|v| v.is_finite()) {
            return Err(GeometryError::Degenerate);
        }
        Ok(Homography::from_matrix(&m))
    }
}

/// The similarity taking `points` to centroid 0 and mean distance √2 (Hartley's normalisation).
fn normalising(points: &[Point2]) -> Result<Homography, GeometryError> {
    let n = points.len() as f64;
    let (cx, cy) = points.iter().fold((0.0, 0.0), |acc, p| (acc.0 + p.0 / n, acc.1 + p.1 / n));
    let mean = points.iter().map(|p| (p.0 - cx).hypot(p.1 - cy)).sum::<f64>() / n;
    if mean < 1e-12 {
        return Err(GeometryError::Degenerate);
    }
    let s = std::f64::consts::SQRT_2 / mean;
    Ok(Homography([[s, 0.0, -s * cx], [0.0, s, -s * cy], [0.0, 0.0, 1.0]]))
}

/// Radial lens distortion with one coefficient about the frame's centre:
/// `p_d = c + (p − c)(1 + k1 r²)`, with `r = |p − c|` divided by the half diagonal, so `k1` is
/// the relative shift of a corner (negative: barrel, the usual wide-angle lens).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RadialLens {
    /// The coefficient; 0 is a perfect lens.
    pub k1: f64,
    /// The distortion centre in pixels.
    pub centre: Point2,
    /// The half diagonal in pixels.
    pub norm: f64,
}

impl RadialLens {
    /// A lens centred on a `width x height` frame.
    pub fn centred(k1: f64, width: u32, height: u32) -> RadialLens {
        let (w, h) = (f64::from(width), f64::from(height));
        RadialLens { k1, centre: (w / 2.0, h / 2.0), norm: w.hypot(h) / 2.0 }
    }

    /// Ideal (pinhole) pixel to the pixel the lens puts it on.
    pub fn distort(&self, p: Point2) -> Point2 {
        let (dx, dy) = ((p.0 - self.centre.0) / self.norm, (p.1 - self.centre.1) / self.norm);
        let f = 1.0 + self.k1 * (dx * dx + dy * dy);
        (self.centre.0 + dx * f * self.norm, self.centre.1 + dy * f * self.norm)
    }

    /// The inverse of [`RadialLens::distort`]: the undistorted radius solves
    /// `r (1 + k1 r²) = r_d`, by Newton's method from `r_d` (five rounds reach 1e-9 px for the
    /// `|k1| <= 0.2` [`crate::render::CameraModel`] allows; the cubic is monotonic there within
    /// the frame).
    pub fn undistort(&self, p: Point2) -> Point2 {
        if self.k1 == 0.0 {
            return p;
        }
        let (dx, dy) = ((p.0 - self.centre.0) / self.norm, (p.1 - self.centre.1) / self.norm);
        let rd = dx.hypot(dy);
        if rd < 1e-12 {
            return p;
        }
        let mut r = rd;
        for _ in 0..5 {
            let f = r + self.k1 * r * r * r - rd;
            let slope = 1.0 + 3.0 * self.k1 * r * r;
            if slope.abs() < 1e-9 {
                break;
            }
            r -= f / slope;
        }
        let scale = r / rd;
        (self.centre.0 + dx * scale * self.norm, self.centre.1 + dy * scale * self.norm)
    }
}

/// Frame pixels to floor metres: undo the lens, then the homography.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PixelToFloor {
    /// The lens.
    pub lens: RadialLens,
    /// Ideal pixels to metres.
    pub homography: Homography,
}

impl PixelToFloor {
    /// The floor point under pixel position `p`.
    pub fn map(&self, p: Point2) -> Option<Point2> {
        self.homography.apply(self.lens.undistort(p))
    }

    /// The floor area one pixel covers at `p`, in m² (the Jacobian's determinant, by central
    /// differences over one pixel).
    pub fn pixel_area(&self, p: Point2) -> Option<f64> {
        let a = self.map((p.0 - 0.5, p.1))?;
        let b = self.map((p.0 + 0.5, p.1))?;
        let c = self.map((p.0, p.1 - 0.5))?;
        let d = self.map((p.0, p.1 + 0.5))?;
        let (jx, jy) = ((b.0 - a.0, b.1 - a.1), (d.0 - c.0, d.1 - c.1));
        Some((jx.0 * jy.1 - jx.1 * jy.0).abs())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Point2, b: Point2, tol: f64) -> bool {
        (a.0 - b.0).abs() < tol && (a.1 - b.1).abs() < tol
    }

    #[test]
    fn spanning_is_the_corrected_thesis_scale() {
        let h = Homography::spanning(640, 480, 0.0, 0.0, 2.0, 1.5);
        assert!(close(h.apply((0.0, 480.0)).unwrap(), (0.0, 0.0), 1e-12));
        assert!(close(h.apply((640.0, 0.0)).unwrap(), (2.0, 1.5), 1e-12));
        assert!(close(h.apply((320.0, 120.0)).unwrap(), (1.0, 1.125), 1e-12));
        let back = h.inverse().unwrap();
        assert!(close(back.apply((1.0, 1.125)).unwrap(), (320.0, 120.0), 1e-9));
    }

    #[test]
    fn fit_recovers_a_projective_map() {
        let truth = Homography([[0.003, 0.0004, 0.1], [-0.0002, -0.0031, 1.6], [0.00002, -0.00004, 1.0]]);
        let pixels = [(10.0, 20.0), (600.0, 30.0), (620.0, 470.0), (15.0, 460.0), (300.0, 200.0)];
        let pairs: Vec<(Point2, Point2)> = pixels.iter().map(|&p| (p, truth.apply(p).unwrap())).collect();
        for n in [4, 5] {
            let fitted = Homography::fit(&pairs[..n]).unwrap();
            for &p in &pixels {
                assert!(close(fitted.apply(p).unwrap(), truth.apply(p).unwrap(), 1e-9), "{n} points");
            }
        }
        assert_eq!(Homography::fit(&pairs[..3]), Err(GeometryError::TooFewPoints(3)));
        let collinear: Vec<(Point2, Point2)> = (0..5).map(|i| ((f64::from(i), f64::from(i)), (f64::from(i), 0.0))).collect();
        assert_eq!(Homography::fit(&collinear), Err(GeometryError::Degenerate));
        let nan = [((f64::NAN, 0.0), (0.0, 0.0)), ((1.0, 0.0), (1.0, 0.0)), ((0.0, 1.0), (0.0, 1.0)), ((1.0, 1.0), (1.0, 1.0))];
        assert_eq!(Homography::fit(&nan), Err(GeometryError::NonFinite));
    }

    #[test]
    fn undistort_inverts_distort() {
        let lens = RadialLens::centred(-0.08, 640, 480);
        for p in [(0.0, 0.0), (639.0, 479.0), (320.0, 240.0), (100.0, 400.0)] {
            assert!(close(lens.undistort(lens.distort(p)), p, 1e-6));
        }
        // Barrel: a corner moves towards the centre by |k1| of its distance.
        let d = lens.distort((0.0, 0.0));
        assert!(close(d, (320.0 * 0.08, 240.0 * 0.08), 1e-9));
    }
}
