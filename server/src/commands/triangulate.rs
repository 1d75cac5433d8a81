//! `cathsense triangulate`: one stereo pair (or one view) to ordered 3D
//! points of the catheter's centerline, a frames line that `fit` reads.

use super::calibrate::{cv, read_gray};
use clap::Args;
use opencv::core::{self, Mat, Point, Scalar, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use std::path::{Path, PathBuf};
use vision::calibrate::StereoCalibration;
use vision::segment::{segment, segment_auto_port, Segmentation, SegmentationParams};
use vision::sensor::back_project;
use vision::triangulate::{correspond, triangulate_pinhole, triangulate_psi, Correspondence};

/// Stereo model of `triangulate`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StereoModelArg {
    /// Calibrated pinhole cameras, epipolar correspondence.
    Pinhole,
    /// The thesis's linear Psi (Eq. 43), equal-arc-length correspondence.
    Psi,
}

#[derive(Debug, Args)]
pub struct TriangulateArgs {
    /// Calibration JSON written by `calibrate`.
    #[arg(long, value_name = "FILE")]
    pub calibration: PathBuf,
    /// Left camera image.
    #[arg(long, value_name = "IMG")]
    pub left: PathBuf,
    /// Right camera image (not with --monoplane).
    #[arg(long, value_name = "IMG", required_unless_present = "monoplane")]
    pub right: Option<PathBuf>,
    /// Left camera image of the scene without the catheter.
    #[arg(long, value_name = "IMG")]
    pub left_reference: PathBuf,
    /// Right camera image of the scene without the catheter.
    #[arg(long, value_name = "IMG", required_unless_present = "monoplane")]
    pub right_reference: Option<PathBuf>,
    /// Port (catheter entry) in the left image, px; default: the catheter
    /// end nearest the image border.
    #[arg(long, value_name = "X,Y")]
    pub left_port: Option<String>,
    /// Port in the right image, px; default as for the left.
    #[arg(long, value_name = "X,Y")]
    pub right_port: Option<String>,
    #[arg(long, value_enum, default_value_t = StereoModelArg::Pinhole)]
    pub model: StereoModelArg,
    /// Points along the centerline, at most.
    #[arg(long, default_value_t = 400, value_parser = clap::value_parser!(u32).range(2..=100000), value_name = "N")]
    pub points: u32,
    /// Timestamp written into the output line, s.
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    pub t: f64,
    /// One view only (a single camera or a fluoroscope): back-project the
    /// left image's centerline onto the calibration world's z = 0 plane
    /// (the first calibration board's plane), giving a planar shape.
    #[arg(long, conflicts_with_all = ["right", "right_reference", "right_port"])]
    pub monoplane: bool,
    /// Write an overlay image (segmentation and centerline of both views).
    #[arg(long, value_name = "PNG")]
    pub overlay: Option<PathBuf>,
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

pub fn run(args: TriangulateArgs) -> crate::error::Result<()> {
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
        )
        .into());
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
