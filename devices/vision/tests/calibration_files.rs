//! The stereo calibration file, fuzzed: arbitrary text and single
//! corruptions of a valid file never panic, and whatever is accepted is a
//! pair of cameras (positive focal lengths, rotations, distinct centres).
//! `PROPTEST_CASES=N` runs it longer.

use estimators::synthetic::corrupted_text as corrupted;
use nalgebra::Vector3;
use proptest::prelude::*;
use vision::calibrate::{BoardSpec, CalibrationReport, StereoCalibration};
use vision::camera::PinholeCamera;
use vision::psi::{AxisFit, PsiMapping};

/// A valid calibration: two cameras 300 mm apart looking at the origin, as
/// `calibrate` writes it.
fn valid() -> StereoCalibration {
    let camera = |x: f64| {
        PinholeCamera::look_at(
            Vector3::new(x, -400.0, 250.0),
            Vector3::zeros(),
            Vector3::z(),
            1280,
            960,
            50.0,
        )
    };
    let fit = AxisFit {
        rms_mm: [0.1, 0.1, 0.2],
        r_squared: [0.999, 0.999, 0.998],
    };
    StereoCalibration {
        left: camera(-150.0),
        right: camera(150.0),
        psi: PsiMapping {
            psi: [
                [0.1, 0.0, 0.1, 0.0, -64.0],
                [0.0, 0.1, 0.0, 0.1, -48.0],
                [0.2, 0.0, -0.2, 0.0, 5.0],
            ],
        },
        board: BoardSpec {
            inner_corners: [9, 6],
            square_mm: 10.0,
        },
        report: CalibrationReport {
            pairs_total: 12,
            pairs_used: 11,
            reprojection_rms_px: 0.2,
            pinhole: fit,
            psi: fit,
        },
    }
}

fn error_of(calibration: &StereoCalibration) -> String {
    StereoCalibration::from_json("c.json", &serde_json::to_string(calibration).unwrap())
        .unwrap_err()
        .to_string()
}

#[test]
fn what_no_camera_has_is_refused_with_its_field_named() {
    let good = valid();
    let text = serde_json::to_string_pretty(&good).unwrap();
    assert_eq!(StereoCalibration::from_json("c.json", &text).unwrap(), good);
    let mut bad = good.clone();
    bad.left.fx_px = -800.0;
    let err = error_of(&bad);
    assert!(err.contains("c.json: field `left.fx_px`"), "{err}");
    let mut bad = good.clone();
    bad.right.rotation_world_to_camera[0][0] += 0.1;
    let err = error_of(&bad);
    assert!(
        err.contains("field `right.rotation_world_to_camera`: not a rotation"),
        "{err}"
    );
    let mut bad = good.clone();
    bad.right = bad.left.clone();
    let err = error_of(&bad);
    assert!(err.contains("the cameras are at the same place"), "{err}");
    let err = StereoCalibration::from_json("c.json", "{\"left\": 3}")
        .unwrap_err()
        .to_string();
    assert!(err.contains("c.json:1: not a stereo calibration"), "{err}");
}

proptest! {
    #[test]
    fn calibration_files(text in "\\PC{0,200}", at in any::<usize>(), with in any::<char>(), how in any::<u8>()) {
        let _ = StereoCalibration::from_json("c", &text);
        let valid_text = serde_json::to_string_pretty(&valid()).unwrap();
        if let Ok(c) = StereoCalibration::from_json("c", &corrupted(&valid_text, at, with, how)) {
            for camera in [&c.left, &c.right] {
                prop_assert!(camera.fx_px > 0.0 && camera.fy_px > 0.0);
                prop_assert!(camera.centre_mm().iter().all(|v| v.is_finite()));
            }
            prop_assert!((c.left.centre_mm() - c.right.centre_mm()).norm() > 1e-3);
        }
    }
}
