//! Rendered image files of the synthetic stereo bench for the CLI and
//! server tests (sim::stereo_bench has the geometry).

use nalgebra::Vector3;
use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;
use sim::render::{add_noise, background, catheter_image, checkerboard_image, SceneStyle};
use sim::stereo_bench;
use std::path::{Path, PathBuf};

pub fn write_png(path: &Path, image: &Mat) {
    assert!(
        imgcodecs::imwrite(path.to_str().unwrap(), image, &Vector::new()).unwrap(),
        "write {}",
        path.display()
    );
}

fn backgrounds() -> [Mat; 2] {
    let (left, right) = stereo_bench::cameras();
    let style = SceneStyle::default();
    [
        background(&left, &style, 70).unwrap(),
        background(&right, &style, 71).unwrap(),
    ]
}

/// Twelve checkerboard pairs in `dir/pairs/{left,right}/NN.png`; returns `dir/pairs`.
pub fn write_calibration_pairs(dir: &Path) -> PathBuf {
    let (left, right) = stereo_bench::cameras();
    let cameras = [&left, &right];
    let style = SceneStyle::default();
    let backgrounds = backgrounds();
    let pairs = dir.join("pairs");
    for side in ["left", "right"] {
        std::fs::create_dir_all(pairs.join(side)).unwrap();
    }
    for pose in 0..12 {
        let (orientation, origin) = stereo_bench::board_pose(pose);
        for (k, side) in ["left", "right"].iter().enumerate() {
            let seed = 2000 + 10 * pose as u64 + k as u64;
            let image = checkerboard_image(
                cameras[k],
                &backgrounds[k],
                &stereo_bench::BOARD,
                &orientation,
                &origin,
                &style,
                seed,
            )
            .unwrap();
            write_png(&pairs.join(side).join(format!("{pose:02}.png")), &image);
        }
    }
    pairs
}

/// Each camera's reference (no catheter) as `dir/{left,right}-reference.png`.
pub fn write_references(dir: &Path) -> [PathBuf; 2] {
    let style = SceneStyle::default();
    let backgrounds = backgrounds();
    ["left", "right"]
        .iter()
        .enumerate()
        .map(|(k, side)| {
            let mut reference = backgrounds[k].try_clone().unwrap();
            add_noise(&mut reference, style.noise_gray, 3100 + k as u64).unwrap();
            let path = dir.join(format!("{side}-reference.png"));
            write_png(&path, &reference);
            path
        })
        .collect::<Vec<_>>()
        .try_into()
        .unwrap()
}

/// The catheter `curve` seen by both cameras, as `left_dir/NAME-left.png`
/// and `right_dir/NAME-right.png`.
pub fn write_catheter_views(
    left_dir: &Path,
    right_dir: &Path,
    name: &str,
    curve: &[Vector3<f64>],
    seed: u64,
) -> [PathBuf; 2] {
    let (left, right) = stereo_bench::cameras();
    let style = SceneStyle::default();
    let backgrounds = backgrounds();
    [(&left, left_dir, "left"), (&right, right_dir, "right")]
        .iter()
        .enumerate()
        .map(|(k, (camera, dir, side))| {
            let image = catheter_image(
                camera,
                &backgrounds[k],
                curve,
                2.14,
                &style,
                seed + k as u64,
            )
            .unwrap();
            let path = dir.join(format!("{name}-{side}.png"));
            write_png(&path, &image);
            path
        })
        .collect::<Vec<_>>()
        .try_into()
        .unwrap()
}

/// Each camera's port pixel (the projection of the catheter's base) as X,Y.
pub fn port_pixels() -> [[f64; 2]; 2] {
    let (left, right) = stereo_bench::cameras();
    [left, right].map(|c| {
        let p = c.project(&Vector3::zeros()).unwrap().0;
        [p.x, p.y]
    })
}

/// Renders the calibration pairs and runs `cathsense calibrate` on them;
/// returns the calibration file `dir/calib.json` and the report it printed.
pub fn calibrate_bench(dir: &Path) -> (PathBuf, serde_json::Value) {
    let pairs = write_calibration_pairs(dir);
    let calib = dir.join("calib.json");
    let out = crate::run_cathsense(&[
        "calibrate",
        "--board",
        "9x6",
        "--square",
        "10",
        "--pairs",
        pairs.to_str().unwrap(),
        "--out",
        calib.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "calibrate failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    (
        calib,
        serde_json::from_slice(&out.stdout).expect("calibrate prints its report as JSON"),
    )
}
