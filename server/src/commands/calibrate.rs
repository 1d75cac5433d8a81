//! `cathsense calibrate`: checkerboard image pairs to a stereo calibration.

use clap::Args;
use opencv::core::Mat;
use opencv::imgcodecs;
use opencv::prelude::*;
use std::path::{Path, PathBuf};
use vision::calibrate::calibrate;
use vision::calibrate::BoardSpec;
use vision::source::sorted_images;

#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Inner corners of the checkerboard, columns x rows (the thesis: 19x12).
    #[arg(long, value_parser = parse_board, value_name = "WxH")]
    pub board: [u32; 2],
    /// Side of one square, mm (the thesis: 20).
    #[arg(long, value_name = "MM")]
    pub square: f64,
    /// Folder of image pairs: left/ and right/ subfolders, or files named
    /// *left* and *right*; paired in name order.
    #[arg(long, value_name = "DIR")]
    pub pairs: PathBuf,
    /// Where to write the calibration JSON.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

pub(super) fn cv(e: opencv::Error) -> String {
    format!("opencv: {e}")
}

/// A gray image, or an error naming the file.
pub(super) fn read_gray(path: &Path) -> Result<Mat, String> {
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

pub fn run(args: CalibrateArgs) -> crate::error::Result<()> {
    if !(args.square.is_finite() && args.square > 0.0) {
        return Err(format!(
            "--square must be a positive length in mm, got {}",
            args.square
        )
        .into());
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
