//! Stereo calibration from checkerboard image pairs: OpenCV corner
//! detection (sub-pixel), per-camera `calibrateCamera`, `stereoCalibrate`
//! with the intrinsics fixed, and the thesis's linear Psi fitted to the same
//! corners. The world frame is the board of the first usable pair, as
//! OpenCV orders its corners: origin at the first inner corner it reports, x
//! along that corner's row, y along its column, z = x cross y (the board's
//! normal towards the left camera for OpenCV's usual ordering).
//!
//! Reported as the thesis does (Sec. 4.2.1): per-axis RMS in mm and R^2.
//! For the pinhole model the per-axis RMS is that of the triangulated
//! corners of every pair against the rigid board model best aligned to them
//! (Kabsch), so it measures 3D reconstruction error, not a fit to itself.

use super::camera::PinholeCamera;
use super::psi::{axis_fit, AxisFit, PsiMapping};
use super::triangulate::triangulate_pinhole;
use nalgebra::{Matrix3, Vector3};
use opencv::core::{self, Mat, Point2f, Point3f, Size, TermCriteria, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgproc};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A checkerboard for calibration: `inner_corners` (columns, rows) of
/// squares `square_mm` wide.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BoardSpec {
    pub inner_corners: [u32; 2],
    pub square_mm: f64,
}

impl BoardSpec {
    /// Inner corners in the board's own frame (z = 0), mm, row-major from
    /// the first inner corner (OpenCV's order).
    pub fn object_points_mm(&self) -> Vec<Vector3<f64>> {
        let [cols, rows] = self.inner_corners;
        (0..rows)
            .flat_map(|j| (0..cols).map(move |i| (i, j)))
            .map(|(i, j)| Vector3::new(i as f64 * self.square_mm, j as f64 * self.square_mm, 0.0))
            .collect()
    }
}

/// Detected inner corners of one image, px.
type Corners = Vec<[f64; 2]>;

/// How the calibration went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationReport {
    pub pairs_total: usize,
    /// Pairs where both images showed the whole board.
    pub pairs_used: usize,
    /// RMS reprojection error of stereoCalibrate, px.
    pub reprojection_rms_px: f64,
    /// Pinhole: triangulated corners against the aligned board, per axis.
    pub pinhole: AxisFit,
    /// Psi: mapped corners against their world positions, per axis.
    pub psi: AxisFit,
}

/// A stereo calibration as saved to and loaded from JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StereoCalibration {
    pub left: PinholeCamera,
    pub right: PinholeCamera,
    pub psi: PsiMapping,
    pub board: BoardSpec,
    pub report: CalibrationReport,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error(
        "the board was found in both images of only {found} of {total} pairs (need at least 3)"
    )]
    TooFewPairs { found: usize, total: usize },
    #[error("opencv: {0}")]
    OpenCv(String),
    #[error("{0}")]
    File(String),
}

impl From<opencv::Error> for CalibrationError {
    fn from(e: opencv::Error) -> Self {
        CalibrationError::OpenCv(e.to_string())
    }
}

impl StereoCalibration {
    pub fn save(&self, path: &Path) -> Result<(), CalibrationError> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| CalibrationError::File(e.to_string()))?;
        std::fs::write(path, text)
            .map_err(|e| CalibrationError::File(format!("{}: cannot write: {e}", path.display())))
    }

    pub fn load(path: &Path) -> Result<StereoCalibration, CalibrationError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| CalibrationError::File(format!("{}: cannot read: {e}", path.display())))?;
        StereoCalibration::from_json(&path.display().to_string(), &text)
    }

    /// Parses and checks a calibration (`calibrate`'s output): errors name
    /// the file and the line (malformed JSON) or the field (a value no
    /// camera has).
    pub fn from_json(file: &str, text: &str) -> Result<StereoCalibration, CalibrationError> {
        let c: StereoCalibration = serde_json::from_str(text).map_err(|e| {
            CalibrationError::File(format!(
                "{file}:{}: not a stereo calibration: {e}",
                e.line()
            ))
        })?;
        c.check()
            .map_err(|e| CalibrationError::File(format!("{file}: {e}")))?;
        Ok(c)
    }

    /// Both cameras are cameras (positive size and focal lengths, finite
    /// centre, distortion and pose, a rotation) at distinct centres, Psi is
    /// finite and the board has a size.
    fn check(&self) -> Result<(), String> {
        use devices::file_checks::{finite, positive, rotation};
        for (name, camera) in [("left", &self.left), ("right", &self.right)] {
            let field = |f: &str| format!("{name}.{f}");
            for (f, size) in [
                ("width_px", camera.width_px),
                ("height_px", camera.height_px),
            ] {
                if !(1..=100_000).contains(&size) {
                    return Err(format!(
                        "field `{}`: {size} px is not an image size",
                        field(f)
                    ));
                }
            }
            positive(&field("fx_px"), camera.fx_px, "pixels")?;
            positive(&field("fy_px"), camera.fy_px, "pixels")?;
            finite(&field("cx_px"), &[camera.cx_px, camera.cy_px])?;
            finite(&field("distortion"), &camera.distortion)?;
            rotation(
                &field("rotation_world_to_camera"),
                &camera.rotation_world_to_camera,
            )?;
            finite(&field("translation_mm"), &camera.translation_mm)?;
        }
        let baseline_mm = (self.left.centre_mm() - self.right.centre_mm()).norm();
        if baseline_mm.is_nan() || baseline_mm < 1e-3 {
            return Err(format!(
                "fields `left` and `right`: the cameras are at the same place (baseline {baseline_mm} mm)"
            ));
        }
        finite("psi.psi", self.psi.psi.as_flattened())?;
        positive("board.square_mm", self.board.square_mm, "mm")?;
        if self.board.inner_corners.iter().any(|&n| n < 2) {
            return Err(format!(
                "field `board.inner_corners`: {:?} has fewer than 2 corners along a side",
                self.board.inner_corners
            ));
        }
        Ok(())
    }
}

fn gray(image: &Mat) -> opencv::Result<Mat> {
    if image.channels() == 1 {
        return image.try_clone();
    }
    let mut out = Mat::default();
    imgproc::cvt_color(image, &mut out, imgproc::COLOR_BGR2GRAY, 0)?;
    Ok(out)
}

/// Sub-pixel inner corners of the board, OpenCV order, or None if the whole
/// board is not visible.
pub fn detect_corners(image: &Mat, board: &BoardSpec) -> opencv::Result<Option<Vec<[f64; 2]>>> {
    let g = gray(image)?;
    let size = Size::new(board.inner_corners[0] as i32, board.inner_corners[1] as i32);
    let mut corners: Vector<Point2f> = Vector::new();
    let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE;
    if !calib3d::find_chessboard_corners(&g, size, &mut corners, flags)? {
        return Ok(None);
    }
    let criteria = TermCriteria {
        typ: core::TermCriteria_COUNT + core::TermCriteria_EPS,
        max_count: 50,
        epsilon: 1e-3,
    };
    imgproc::corner_sub_pix(
        &g,
        &mut corners,
        Size::new(7, 7),
        Size::new(-1, -1),
        criteria,
    )?;
    Ok(Some(
        corners.iter().map(|p| [p.x as f64, p.y as f64]).collect(),
    ))
}

fn mat3(m: &Mat) -> opencv::Result<Matrix3<f64>> {
    let mut out = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            out[(i, j)] = *m.at_2d::<f64>(i as i32, j as i32)?;
        }
    }
    Ok(out)
}

fn vec3(m: &Mat) -> opencv::Result<Vector3<f64>> {
    Ok(Vector3::new(
        *m.at::<f64>(0)?,
        *m.at::<f64>(1)?,
        *m.at::<f64>(2)?,
    ))
}

fn rodrigues(rvec: &Mat) -> opencv::Result<Matrix3<f64>> {
    let mut r = Mat::default();
    calib3d::rodrigues(rvec, &mut r, &mut core::no_array())?;
    mat3(&r)
}

/// Rigid alignment (Kabsch): R, t minimising |R a_i + t - b_i|.
fn kabsch(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> (Matrix3<f64>, Vector3<f64>) {
    let n = a.len() as f64;
    let ca = a.iter().sum::<Vector3<f64>>() / n;
    let cb = b.iter().sum::<Vector3<f64>>() / n;
    let h: Matrix3<f64> = a
        .iter()
        .zip(b)
        .map(|(p, q)| (p - ca) * (q - cb).transpose())
        .sum();
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u.expect("u"), svd.v_t.expect("v"));
    let d = (v_t.transpose() * u.transpose()).determinant().signum();
    let r = v_t.transpose() * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    (r, cb - r * ca)
}

fn camera_from(
    k: &Mat,
    dist: &Mat,
    r: Matrix3<f64>,
    t: Vector3<f64>,
    size: Size,
) -> opencv::Result<PinholeCamera> {
    let km = mat3(k)?;
    let mut distortion = [0.0; 5];
    for (i, d) in distortion.iter_mut().enumerate() {
        *d = *dist.at::<f64>(i as i32)?;
    }
    Ok(PinholeCamera {
        width_px: size.width as u32,
        height_px: size.height as u32,
        fx_px: km[(0, 0)],
        fy_px: km[(1, 1)],
        cx_px: km[(0, 2)],
        cy_px: km[(1, 2)],
        distortion,
        rotation_world_to_camera: [0, 1, 2].map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]),
        translation_mm: [t.x, t.y, t.z],
    })
}

/// Calibrates a stereo pair from checkerboard image pairs (left, right).
pub fn calibrate(
    pairs: &[(Mat, Mat)],
    board: &BoardSpec,
) -> Result<StereoCalibration, CalibrationError> {
    let model = board.object_points_mm();
    let model_f: Vector<Point3f> = model
        .iter()
        .map(|p| Point3f::new(p.x as f32, p.y as f32, 0.0))
        .collect();
    let mut object: Vector<Vector<Point3f>> = Vector::new();
    let (mut left_pts, mut right_pts): (Vector<Vector<Point2f>>, Vector<Vector<Point2f>>) =
        (Vector::new(), Vector::new());
    let mut detections: Vec<(Corners, Corners)> = Vec::new();
    let mut image_size = Size::new(0, 0);
    for (left, right) in pairs {
        image_size = left.size()?;
        if let (Some(l), Some(r)) = (detect_corners(left, board)?, detect_corners(right, board)?) {
            let to_cv = |c: &[[f64; 2]]| {
                c.iter()
                    .map(|p| Point2f::new(p[0] as f32, p[1] as f32))
                    .collect::<Vector<Point2f>>()
            };
            object.push(model_f.clone());
            left_pts.push(to_cv(&l));
            right_pts.push(to_cv(&r));
            detections.push((l, r));
        }
    }
    if detections.len() < 3 {
        return Err(CalibrationError::TooFewPairs {
            found: detections.len(),
            total: pairs.len(),
        });
    }
    let criteria = TermCriteria {
        typ: core::TermCriteria_COUNT + core::TermCriteria_EPS,
        max_count: 100,
        epsilon: 1e-9,
    };
    let flags = calib3d::CALIB_FIX_K3;
    let (mut k1, mut d1, mut k2, mut d2) = (
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
    );
    let (mut rvecs, mut tvecs): (Vector<Mat>, Vector<Mat>) = (Vector::new(), Vector::new());
    calib3d::calibrate_camera(
        &object, &left_pts, image_size, &mut k1, &mut d1, &mut rvecs, &mut tvecs, flags, criteria,
    )?;
    let (mut rv2, mut tv2): (Vector<Mat>, Vector<Mat>) = (Vector::new(), Vector::new());
    calib3d::calibrate_camera(
        &object, &right_pts, image_size, &mut k2, &mut d2, &mut rv2, &mut tv2, flags, criteria,
    )?;
    let (mut r, mut t, mut e, mut f) = (
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
    );
    let rms_px = calib3d::stereo_calibrate(
        &object,
        &left_pts,
        &right_pts,
        &mut k1,
        &mut d1,
        &mut k2,
        &mut d2,
        image_size,
        &mut r,
        &mut t,
        &mut e,
        &mut f,
        calib3d::CALIB_FIX_INTRINSIC,
        criteria,
    )?;
    // World = board of the first pair: X_cam_left = R0 X_w + t0.
    let r0 = rodrigues(&rvecs.get(0)?)?;
    let t0 = vec3(&tvecs.get(0)?)?;
    let (r_lr, t_lr) = (mat3(&r)?, vec3(&t)?);
    let left = camera_from(&k1, &d1, r0, t0, image_size)?;
    let right = camera_from(&k2, &d2, r_lr * r0, r_lr * t0 + t_lr, image_size)?;

    // Pinhole 3D error: triangulated corners against the aligned board.
    let (mut estimates, mut truths) = (Vec::new(), Vec::new());
    // Psi: world positions of every view's corners from the left poses.
    let (mut psi_pairs, mut psi_world) = (Vec::new(), Vec::new());
    for (view, (l, rt)) in detections.iter().enumerate() {
        let pairs: Vec<super::triangulate::PixelPair> =
            l.iter().copied().zip(rt.iter().copied()).collect();
        let points = triangulate_pinhole(&left, &right, &pairs)?;
        let (rot, tr) = kabsch(&model, &points);
        truths.extend(model.iter().map(|m| rot * m + tr));
        estimates.extend(points);
        let rv = rodrigues(&rvecs.get(view)?)?;
        let tv = vec3(&tvecs.get(view)?)?;
        for (m, pair) in model.iter().zip(&pairs) {
            psi_world.push(r0.transpose() * (rv * m + tv - t0));
            psi_pairs.push(*pair);
        }
    }
    let pinhole = axis_fit(&estimates, &truths);
    let psi = PsiMapping::fit(&psi_pairs, &psi_world)
        .ok_or(CalibrationError::OpenCv("Psi fit is rank deficient".into()))?;
    let psi_fit = psi.assess(&psi_pairs, &psi_world);
    Ok(StereoCalibration {
        left,
        right,
        psi,
        board: *board,
        report: CalibrationReport {
            pairs_total: pairs.len(),
            pairs_used: detections.len(),
            reprojection_rms_px: rms_px,
            pinhole,
            psi: psi_fit,
        },
    })
}
