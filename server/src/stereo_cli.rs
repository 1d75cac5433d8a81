//! `cathsense calibrate` and `cathsense triangulate`: stereo images to a
//! calibration, and a stereo pair to ordered 3D points.

use crate::cli::{CalibrateArgs, StereoModelArg, TriangulateArgs};
use opencv::core::{self, Mat, Point, Scalar, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use std::path::{Path, PathBuf};
use vision::calibrate::BoardSpec;
use vision::calibrate::{calibrate, StereoCalibration};
use vision::segment::{segment, segment_auto_port, Segmentation, SegmentationParams};
use vision::sensor::back_project;
use vision::source::sorted_images;
use vision::triangulate::{correspond, triangulate_pinhole, triangulate_psi, Correspondence};

fn cv(e: opencv::Error) -> String {
    format!("opencv: {e}")
}

/// A gray image, or an error naming the file.
fn read_gray(path: &Path) -> Result<Mat, String> {
    let image = imgcodecs::imread(path.to_string_lossy().as_ref(), imgcodecs::IMREAD_GRAYSCALE)
        .map_err(cv)?;
    if image.empty() {
        return Err(format!("{}: cannot read as an image", path.display()));
    }
    Ok(image)
}

/// Left and right images of a pairs folder: `DIR/left/*` with `DIR/right/*`,
/// or `DIR/*left*` with `DIR/*right*`, each sorted by name.
pub fn image_pairs(dir: &Path) -> Result<Vec<(PathBuf, PathBuf)>, String> {
    let (left, right) = if dir.join("left").is_dir() && dir.join("right").is_dir() {
        (
            sorted_images(&dir.join("left"), None)?,
            sorted_images(&dir.join("right"), None)?,
        )
    } else {
        (
            sorted_images(dir, Some("left"))?,
            sorted_images(dir, Some("right"))?,
        )
    };
    if left.is_empty() {
        return Err(format!("{}: no left images (expected left/ and right/ folders, or files named *left* and *right*)", dir.display()));
    }
    if left.len() != right.len() {
        return Err(format!(
            "{}: {} left images but {} right images",
            dir.display(),
            left.len(),
            right.len()
        ));
    }
    Ok(left.into_iter().zip(right).collect())
}

/// Parses `WxH` inner corners.
pub fn parse_board(text: &str) -> Result<[u32; 2], String> {
    let parse = |s: &str| s.trim().parse::<u32>().ok().filter(|&v| v >= 2);
    match text.split_once(['x', 'X']) {
        Some((w, h)) => match (parse(w), parse(h)) {
            (Some(w), Some(h)) => Ok([w, h]),
            _ => Err(format!(
                "invalid board `{text}`: expected inner corners WxH, each at least 2, e.g. 19x12"
            )),
        },
        None => Err(format!(
            "invalid board `{text}`: expected inner corners WxH, e.g. 19x12"
        )),
    }
}

/// Parses `X,Y` pixels.
pub fn parse_pixel(text: &str) -> Result<[f64; 2], String> {
    let parts: Vec<Option<f64>> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect();
    match parts.as_slice() {
        [Some(x), Some(y)] => Ok([*x, *y]),
        _ => Err(format!(
            "invalid pixel `{text}`: expected X,Y in px, e.g. 12,540"
        )),
    }
}

pub fn run_calibrate(args: CalibrateArgs) -> Result<(), String> {
    if !(args.square.is_finite() && args.square > 0.0) {
        return Err(format!(
            "--square must be a positive length in mm, got {}",
            args.square
        ));
    }
    let board = BoardSpec {
        inner_corners: args.board,
        square_mm: args.square,
    };
    let files = image_pairs(&args.pairs)?;
    let mut pairs = Vec::with_capacity(files.len());
    for (k, (l, r)) in files.iter().enumerate() {
        eprintln!(
            "cathsense: reading pair {}/{}: {} + {}",
            k + 1,
            files.len(),
            l.display(),
            r.display()
        );
        pairs.push((read_gray(l)?, read_gray(r)?));
    }
    eprintln!(
        "cathsense: detecting {}x{} corners and calibrating ...",
        board.inner_corners[0], board.inner_corners[1]
    );
    let calibration = calibrate(&pairs, &board).map_err(|e| e.to_string())?;
    calibration.save(&args.out).map_err(|e| e.to_string())?;
    let r = &calibration.report;
    eprintln!(
        "cathsense: {} of {} pairs used; reprojection {:.3} px; pinhole per-axis RMS x {:.3} y {:.3} z {:.3} mm; \
         Psi per-axis RMS x {:.3} y {:.3} z {:.3} mm, R^2 {:.4} {:.4} {:.4}; saved {}",
        r.pairs_used, r.pairs_total, r.reprojection_rms_px, r.pinhole.rms_mm[0], r.pinhole.rms_mm[1], r.pinhole.rms_mm[2],
        r.psi.rms_mm[0], r.psi.rms_mm[1], r.psi.rms_mm[2], r.psi.r_squared[0], r.psi.r_squared[1], r.psi.r_squared[2],
        args.out.display()
    );
    println!(
        "{}",
        serde_json::to_string(&calibration.report).map_err(|e| e.to_string())?
    );
    Ok(())
}

fn segment_view(
    image: &Mat,
    reference: &Mat,
    port: Option<[f64; 2]>,
    params: &SegmentationParams,
    name: &str,
) -> Result<Segmentation, String> {
    match port {
        Some(port) => segment(image, reference, port, params),
        None => segment_auto_port(image, reference, params),
    }
    .map_err(|e| format!("{name}: {e}"))
}

pub fn run_triangulate(args: TriangulateArgs) -> Result<(), String> {
    let calibration = StereoCalibration::load(&args.calibration).map_err(|e| e.to_string())?;
    let params = SegmentationParams::default();
    let (left, left_ref) = (read_gray(&args.left)?, read_gray(&args.left_reference)?);
    let left_port = args.left_port.as_deref().map(parse_pixel).transpose()?;
    let left_seg = segment_view(
        &left,
        &left_ref,
        left_port,
        &params,
        &args.left.display().to_string(),
    )?;
    let (points, right_view) = if args.monoplane {
        let plane_point = nalgebra::Vector3::zeros();
        let points: Vec<nalgebra::Vector3<f64>> = left_seg
            .path_px
            .iter()
            .filter_map(|px| {
                back_project(
                    &calibration.left,
                    *px,
                    &plane_point,
                    &nalgebra::Vector3::z(),
                )
            })
            .collect();
        (points, None)
    } else {
        let (right_path, right_ref_path) = match (&args.right, &args.right_reference) {
            (Some(r), Some(rr)) => (r, rr),
            _ => return Err("--right and --right-reference are needed unless --monoplane".into()),
        };
        let (right, right_ref) = (read_gray(right_path)?, read_gray(right_ref_path)?);
        let right_port = args.right_port.as_deref().map(parse_pixel).transpose()?;
        let right_seg = segment_view(
            &right,
            &right_ref,
            right_port,
            &params,
            &right_path.display().to_string(),
        )?;
        let points = match args.model {
            StereoModelArg::Pinhole => {
                let cams = (&calibration.left, &calibration.right);
                let pairs = correspond(
                    &left_seg.path_px,
                    &right_seg.path_px,
                    Correspondence::Epipolar,
                    Some(cams),
                    args.points as usize,
                );
                triangulate_pinhole(cams.0, cams.1, &pairs).map_err(cv)?
            }
            StereoModelArg::Psi => {
                let pairs = correspond(
                    &left_seg.path_px,
                    &right_seg.path_px,
                    Correspondence::EqualArcLength,
                    None,
                    args.points as usize,
                );
                triangulate_psi(&calibration.psi, &pairs)
            }
        };
        (points, Some((right, right_seg)))
    };
    if let Some(path) = &args.overlay {
        let mut views = vec![(&left, &left_seg)];
        views.extend(right_view.as_ref().map(|(image, seg)| (image, seg)));
        write_overlay(path, &views)?;
        eprintln!("cathsense: overlay written to {}", path.display());
    }
    if points.len() < 2 {
        return Err(format!(
            "only {} centerline points from {}",
            points.len(),
            args.left.display()
        ));
    }
    let rounded: Vec<[f64; 3]> = points
        .iter()
        .map(|p| [0, 1, 2].map(|k| (p[k] * 1e4).round() / 1e4))
        .collect();
    println!("{}", serde_json::json!({ "t": args.t, "points": rounded }));
    Ok(())
}

/// The views side by side: the segmented region tinted, the ordered
/// centerline in green, the port as a blue circle, the tip as a red one.
fn write_overlay(path: &Path, views: &[(&Mat, &Segmentation)]) -> Result<(), String> {
    let mut panels: Vector<Mat> = Vector::new();
    for (image, seg) in views.iter().copied() {
        let mut color = Mat::default();
        imgproc::cvt_color(image, &mut color, imgproc::COLOR_GRAY2BGR, 0).map_err(cv)?;
        let tint = Mat::new_size_with_default(
            color.size().map_err(cv)?,
            color.typ(),
            Scalar::new(0.0, 0.0, 255.0, 0.0),
        )
        .map_err(cv)?;
        let mut blended = Mat::default();
        core::add_weighted(&color, 0.7, &tint, 0.3, 0.0, &mut blended, -1).map_err(cv)?;
        blended.copy_to_masked(&mut color, &seg.mask).map_err(cv)?;
        let pts: Vector<Point> = seg
            .path_px
            .iter()
            .map(|p| Point::new(p[0].round() as i32, p[1].round() as i32))
            .collect();
        let mut curves: Vector<Vector<Point>> = Vector::new();
        curves.push(pts);
        imgproc::polylines(
            &mut color,
            &curves,
            false,
            Scalar::new(0.0, 255.0, 0.0, 0.0),
            2,
            imgproc::LINE_AA,
            0,
        )
        .map_err(cv)?;
        let mark = |img: &mut Mat, p: Option<&[f64; 2]>, c: Scalar| -> Result<(), String> {
            if let Some(p) = p {
                imgproc::circle(
                    img,
                    Point::new(p[0] as i32, p[1] as i32),
                    10,
                    c,
                    3,
                    imgproc::LINE_AA,
                    0,
                )
                .map_err(cv)?;
            }
            Ok(())
        };
        mark(
            &mut color,
            seg.path_px.first(),
            Scalar::new(255.0, 128.0, 0.0, 0.0),
        )?;
        mark(
            &mut color,
            seg.path_px.last(),
            Scalar::new(0.0, 0.0, 255.0, 0.0),
        )?;
        panels.push(color);
    }
    let mut side_by_side = Mat::default();
    core::hconcat(&panels, &mut side_by_side).map_err(cv)?;
    let ok = imgcodecs::imwrite(
        path.to_string_lossy().as_ref(),
        &side_by_side,
        &Vector::new(),
    )
    .map_err(cv)?;
    if !ok {
        return Err(format!(
            "{}: cannot write the overlay (use .png or .jpg)",
            path.display()
        ));
    }
    Ok(())
}
