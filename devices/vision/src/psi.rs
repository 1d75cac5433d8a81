//! The thesis's linear stereo mapping Psi (Eq. 43-44): a world point is
//! p = Psi (u1, v1, u2, v2, 1)^T with Psi 3 x 5 (mm per px, and mm), fitted by
//! least squares to calibration correspondences. It is a first-order model
//! of two pinhole cameras around the calibrated volume: exact for affine
//! cameras, an approximation for perspective ones (the thesis reports
//! R^2 = 0.97 and 0.21 / 0.07 / 0.35 mm per-axis RMS).

use super::triangulate::PixelPair;
use nalgebra::{DMatrix, Vector3, Vector4};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PsiMapping {
    /// Rows x, y, z; columns u1, v1, u2, v2 (mm/px), offset (mm).
    pub psi: [[f64; 5]; 3],
}

/// How well a mapping reproduces calibration points, per world axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisFit {
    /// RMS error per axis (x, y, z), mm.
    pub rms_mm: [f64; 3],
    /// Coefficient of determination per axis.
    pub r_squared: [f64; 3],
}

impl PsiMapping {
    /// World point (mm) of a stereo pixel pair.
    pub fn map(&self, left_px: [f64; 2], right_px: [f64; 2]) -> Vector3<f64> {
        let q = [left_px[0], left_px[1], right_px[0], right_px[1], 1.0];
        Vector3::from_fn(|i, _| (0..5).map(|j| self.psi[i][j] * q[j]).sum())
    }

    /// Least-squares Psi from pixel pairs and their world points (QR).
    /// Needs at least 5 non-degenerate correspondences.
    pub fn fit(pairs: &[PixelPair], world_mm: &[Vector3<f64>]) -> Option<PsiMapping> {
        let m = pairs.len();
        if m < 5 || world_mm.len() != m {
            return None;
        }
        let q = DMatrix::from_fn(m, 5, |r, c| {
            let (l, rt) = pairs[r];
            Vector4::new(l[0], l[1], rt[0], rt[1]).push(1.0)[c]
        });
        let y = DMatrix::from_fn(m, 3, |r, c| world_mm[r][c]);
        // Scale the pixel columns to O(1) for conditioning.
        let scale: Vec<f64> = (0..5).map(|c| q.column(c).amax().max(1e-12)).collect();
        let qs = DMatrix::from_fn(m, 5, |r, c| q[(r, c)] / scale[c]);
        let qr = qs.qr();
        let r = qr.r();
        let d = (0..5).map(|i| r[(i, i)].abs()).fold(0.0, f64::max);
        if (0..5).any(|i| r[(i, i)].abs() <= 1e-10 * d) {
            return None;
        }
        let mut qty = y;
        qr.q_tr_mul(&mut qty);
        let x = r.solve_upper_triangular(&qty.rows(0, 5).into_owned())?;
        let mut psi = [[0.0; 5]; 3];
        for (i, row) in psi.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = x[(j, i)] / scale[j];
            }
        }
        Some(PsiMapping { psi })
    }

    /// Per-axis RMS and R^2 of the mapping on correspondences.
    pub fn assess(&self, pairs: &[PixelPair], world_mm: &[Vector3<f64>]) -> AxisFit {
        let estimates: Vec<Vector3<f64>> = pairs.iter().map(|(l, r)| self.map(*l, *r)).collect();
        axis_fit(&estimates, world_mm)
    }
}

/// Per-axis RMS error and R^2 of estimates against truth.
pub fn axis_fit(estimates: &[Vector3<f64>], truth: &[Vector3<f64>]) -> AxisFit {
    let m = truth.len().max(1) as f64;
    let mut rms_mm = [0.0; 3];
    let mut r_squared = [0.0; 3];
    for axis in 0..3 {
        let mean = truth.iter().map(|p| p[axis]).sum::<f64>() / m;
        let ss_res: f64 = estimates
            .iter()
            .zip(truth)
            .map(|(e, t)| (e[axis] - t[axis]).powi(2))
            .sum();
        let ss_tot: f64 = truth.iter().map(|t| (t[axis] - mean).powi(2)).sum();
        rms_mm[axis] = (ss_res / m).sqrt();
        r_squared[axis] = if ss_tot > 0.0 {
            1.0 - ss_res / ss_tot
        } else {
            1.0
        };
    }
    AxisFit { rms_mm, r_squared }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::PinholeCamera;

    #[test]
    fn psi_fits_exactly_where_the_cameras_are_affine_and_well_nearby() {
        // Two cameras 30 m away with 0.8 deg lenses are nearly affine (depth
        // varies by 0.3 % over the volume): Psi is accurate.
        let left = PinholeCamera::look_at(
            Vector3::new(-3000.0, -30000.0, 8000.0),
            Vector3::zeros(),
            Vector3::z(),
            1920,
            1080,
            0.8,
        );
        let right = PinholeCamera::look_at(
            Vector3::new(3000.0, -30000.0, 8000.0),
            Vector3::zeros(),
            Vector3::z(),
            1920,
            1080,
            0.8,
        );
        let mut pairs = Vec::new();
        let mut world = Vec::new();
        for i in 0..6 {
            for j in 0..6 {
                for k in 0..4 {
                    let p = Vector3::new(
                        -100.0 + 40.0 * i as f64,
                        -100.0 + 40.0 * j as f64,
                        -40.0 + 25.0 * k as f64,
                    );
                    let (l, _) = left.project(&p).unwrap();
                    let (r, _) = right.project(&p).unwrap();
                    pairs.push(([l.x, l.y], [r.x, r.y]));
                    world.push(p);
                }
            }
        }
        let psi = PsiMapping::fit(&pairs, &world).unwrap();
        let fit = psi.assess(&pairs, &world);
        for axis in 0..3 {
            assert!(fit.rms_mm[axis] < 0.5, "{fit:?}");
            assert!(fit.r_squared[axis] > 0.999, "{fit:?}");
        }
        assert!(PsiMapping::fit(&pairs[..4], &world[..4]).is_none());
    }
}
