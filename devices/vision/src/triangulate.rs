//! Stereo correspondence and triangulation.
//!
//! Correspondence:
//! - `Epipolar` (default with a pinhole calibration): each left centerline
//!   pixel is matched where its epipolar line crosses the right centerline;
//!   of several crossings, the one nearest in normalised arc length (both
//!   paths run port to tip). Exact two-view geometry, so it holds when the two
//!   views foreshorten the catheter differently; crossings where the
//!   centerline runs within 5 deg of the epipolar line are skipped
//!   (ill-conditioned).
//! - `EqualArcLength` (with the thesis's Psi, which has no epipolar
//!   geometry): pixels at equal normalised arc length along the two paths.
//!   Biased wherever the views foreshorten differently.
//!
//! Triangulation: OpenCV's `triangulatePoints` (linear, DLT) with the two
//! projection matrices after removing lens distortion, or the thesis's
//! linear Psi (Eq. 43).

use super::camera::PinholeCamera;
use super::psi::PsiMapping;
use nalgebra::{Matrix3, Vector3};
use opencv::core::{Mat, Vector};
use opencv::prelude::*;

/// A left pixel and the right pixel of the same world point (x right, y down, px).
pub type PixelPair = ([f64; 2], [f64; 2]);

/// How left and right centerline pixels are paired.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Correspondence {
    Epipolar,
    EqualArcLength,
}

/// Smallest angle between the centerline and the epipolar line at a match.
const MIN_CROSSING_ANGLE_DEG: f64 = 5.0;

/// Cumulative normalised arc length of a pixel path.
fn arc_fractions(path: &[[f64; 2]]) -> Vec<f64> {
    let mut out = Vec::with_capacity(path.len());
    let mut total = 0.0;
    out.push(0.0);
    for w in path.windows(2) {
        total += ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
        out.push(total);
    }
    if total > 0.0 {
        out.iter_mut().for_each(|x| *x /= total);
    }
    out
}

/// `n` points at evenly spaced normalised arc length along a path.
pub fn resample(path: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    if path.len() < 2 || n < 2 {
        return path.to_vec();
    }
    let f = arc_fractions(path);
    (0..n)
        .map(|i| {
            let target = i as f64 / (n - 1) as f64;
            let k = f.partition_point(|&x| x < target).clamp(1, path.len() - 1);
            let span = f[k] - f[k - 1];
            let a = if span > 0.0 {
                (target - f[k - 1]) / span
            } else {
                0.0
            };
            [
                path[k - 1][0] + a * (path[k][0] - path[k - 1][0]),
                path[k - 1][1] + a * (path[k][1] - path[k - 1][1]),
            ]
        })
        .collect()
}

/// Fundamental matrix F with x_r^T F x_l = 0 (pixels, homogeneous).
pub fn fundamental(left: &PinholeCamera, right: &PinholeCamera) -> Matrix3<f64> {
    let r = right.rotation().matrix() * left.rotation().matrix().transpose();
    let t = right.translation() - r * left.translation();
    let tx = Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0);
    let k_left_inv = left
        .intrinsics()
        .try_inverse()
        .expect("intrinsics are invertible");
    let k_right_inv = right
        .intrinsics()
        .try_inverse()
        .expect("intrinsics are invertible");
    k_right_inv.transpose() * tx * r * k_left_inv
}

/// Pairs of (left, right) pixels along the two centerlines.
pub fn correspond(
    left_path: &[[f64; 2]],
    right_path: &[[f64; 2]],
    method: Correspondence,
    cameras: Option<(&PinholeCamera, &PinholeCamera)>,
    max_points: usize,
) -> Vec<PixelPair> {
    if left_path.len() < 2 || right_path.len() < 2 {
        return Vec::new();
    }
    let left = resample(left_path, max_points.min(left_path.len()).max(2));
    match (method, cameras) {
        (Correspondence::Epipolar, Some((lc, rc))) => {
            epipolar_pairs(&left, right_path, &fundamental(lc, rc))
        }
        _ => {
            let right = resample(right_path, left.len());
            left.into_iter().zip(right).collect()
        }
    }
}

fn epipolar_pairs(left: &[[f64; 2]], right: &[[f64; 2]], f: &Matrix3<f64>) -> Vec<PixelPair> {
    let left_s = arc_fractions(left);
    let right_s = arc_fractions(right);
    let min_sin = MIN_CROSSING_ANGLE_DEG.to_radians().sin();
    let mut pairs = Vec::with_capacity(left.len());
    for (l, &s_l) in left.iter().zip(&left_s) {
        let line = f * Vector3::new(l[0], l[1], 1.0);
        let norm = (line.x * line.x + line.y * line.y).sqrt();
        if norm == 0.0 {
            continue;
        }
        let d: Vec<f64> = right
            .iter()
            .map(|r| (line.x * r[0] + line.y * r[1] + line.z) / norm)
            .collect();
        let mut best: Option<(f64, [f64; 2])> = None;
        for k in 0..right.len() - 1 {
            if d[k] * d[k + 1] > 0.0 || d[k] == d[k + 1] {
                continue;
            }
            let seg = ((right[k + 1][0] - right[k][0]).powi(2)
                + (right[k + 1][1] - right[k][1]).powi(2))
            .sqrt();
            if seg == 0.0 || (d[k] - d[k + 1]).abs() / seg < min_sin {
                continue;
            }
            let a = d[k] / (d[k] - d[k + 1]);
            let point = [
                right[k][0] + a * (right[k + 1][0] - right[k][0]),
                right[k][1] + a * (right[k + 1][1] - right[k][1]),
            ];
            let s_r = right_s[k] + a * (right_s[k + 1] - right_s[k]);
            if best.is_none_or(|(gap, _)| (s_r - s_l).abs() < gap) {
                best = Some(((s_r - s_l).abs(), point));
            }
        }
        if let Some((_, r)) = best {
            pairs.push((*l, r));
        }
    }
    pairs
}

fn undistort(camera: &PinholeCamera, pixels: &[[f64; 2]]) -> opencv::Result<Vec<[f64; 2]>> {
    if camera.distortion.iter().all(|&d| d == 0.0) {
        return Ok(pixels.to_vec());
    }
    let src: Vector<opencv::core::Point2d> = pixels
        .iter()
        .map(|p| opencv::core::Point2d::new(p[0], p[1]))
        .collect();
    let k = camera.intrinsics();
    let k_mat = Mat::from_slice_2d(&[
        [k[(0, 0)], 0.0, k[(0, 2)]],
        [0.0, k[(1, 1)], k[(1, 2)]],
        [0.0, 0.0, 1.0],
    ])?;
    let dist = Mat::from_slice(&camera.distortion)?;
    let mut dst: Vector<opencv::core::Point2d> = Vector::new();
    opencv::calib3d::undistort_points(
        &src,
        &mut dst,
        &k_mat,
        &dist,
        &opencv::core::no_array(),
        &k_mat,
    )?;
    Ok(dst.iter().map(|p| [p.x, p.y]).collect())
}

/// World points (mm) of pixel pairs by OpenCV's linear triangulation.
pub fn triangulate_pinhole(
    left: &PinholeCamera,
    right: &PinholeCamera,
    pairs: &[PixelPair],
) -> opencv::Result<Vec<Vector3<f64>>> {
    if pairs.is_empty() {
        return Ok(Vec::new());
    }
    let l = undistort(left, &pairs.iter().map(|p| p.0).collect::<Vec<_>>())?;
    let r = undistort(right, &pairs.iter().map(|p| p.1).collect::<Vec<_>>())?;
    let to_mat = |m: nalgebra::Matrix3x4<f64>| {
        Mat::from_slice_2d(&[0, 1, 2].map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)], m[(i, 3)]]))
    };
    let (p1, p2) = (
        to_mat(left.projection_matrix())?,
        to_mat(right.projection_matrix())?,
    );
    let rows = |pts: &[[f64; 2]]| {
        Mat::from_slice_2d(&[
            pts.iter().map(|p| p[0]).collect::<Vec<_>>(),
            pts.iter().map(|p| p[1]).collect(),
        ])
    };
    let (x1, x2) = (rows(&l)?, rows(&r)?);
    let mut homogeneous = Mat::default();
    opencv::calib3d::triangulate_points(&p1, &p2, &x1, &x2, &mut homogeneous)?;
    let mut out = Vec::with_capacity(pairs.len());
    for j in 0..pairs.len() as i32 {
        let w = *homogeneous.at_2d::<f64>(3, j)?;
        out.push(Vector3::new(
            *homogeneous.at_2d::<f64>(0, j)? / w,
            *homogeneous.at_2d::<f64>(1, j)? / w,
            *homogeneous.at_2d::<f64>(2, j)? / w,
        ));
    }
    Ok(out)
}

/// World points (mm) of pixel pairs by the thesis's Psi.
pub fn triangulate_psi(psi: &PsiMapping, pairs: &[PixelPair]) -> Vec<Vector3<f64>> {
    pairs.iter().map(|(l, r)| psi.map(*l, *r)).collect()
}
