//! Synthetic stereo images of a known 3D catheter through segmentation,
//! correspondence and triangulation, checked against the true curve.

use nalgebra::Vector3;
use opencv::prelude::*;
use sim::render::{background, catheter_image, SceneStyle};
use vision::camera::PinholeCamera;
use vision::psi::PsiMapping;
use vision::segment::{segment, SegmentError, SegmentationParams};
use vision::triangulate::{correspond, triangulate_pinhole, triangulate_psi, Correspondence};

use sim::stereo_bench;

fn true_curve(n: usize) -> Vec<Vector3<f64>> {
    stereo_bench::catheter_curve(n)
}

fn rig() -> (PinholeCamera, PinholeCamera) {
    stereo_bench::cameras()
}

fn distance_to_curve(p: &Vector3<f64>, curve: &[Vector3<f64>]) -> f64 {
    curve
        .windows(2)
        .map(|w| {
            let d = w[1] - w[0];
            let a = ((p - w[0]).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
            (p - (w[0] + d * a)).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn rendered_stereo_pair_triangulates_to_the_true_curve_within_1_mm() {
    let (left, right) = rig();
    let curve = true_curve(2000);
    let style = SceneStyle::default();
    let mut paths = Vec::new();
    for (k, camera) in [&left, &right].into_iter().enumerate() {
        let reference = background(camera, &style, 10 + k as u64).unwrap();
        // The reference frame is a separate exposure: its own sensor noise.
        let mut empty = reference.try_clone().unwrap();
        sim::render::add_noise(&mut empty, style.noise_gray, 100 + k as u64).unwrap();
        let image =
            catheter_image(camera, &reference, &curve, 2.14, &style, 20 + k as u64).unwrap();
        let port = camera.project(&curve[0]).unwrap().0;
        let seg = segment(
            &image,
            &empty,
            [port.x, port.y],
            &SegmentationParams::default(),
        )
        .unwrap();
        let tip = camera.project(curve.last().unwrap()).unwrap().0;
        let first = seg.path_px[0];
        let last = *seg.path_px.last().unwrap();
        assert!(
            (first[0] - port.x).hypot(first[1] - port.y) < 12.0,
            "camera {k}: path starts at {first:?}, port at {port}"
        );
        assert!(
            (last[0] - tip.x).hypot(last[1] - tip.y) < 12.0,
            "camera {k}: path ends at {last:?}, tip at {tip}"
        );
        paths.push(seg.path_px);
    }
    let pairs = correspond(
        &paths[0],
        &paths[1],
        Correspondence::Epipolar,
        Some((&left, &right)),
        400,
    );
    assert!(pairs.len() > 300, "only {} epipolar matches", pairs.len());
    let points = triangulate_pinhole(&left, &right, &pairs).unwrap();
    let rms = (points
        .iter()
        .map(|p| distance_to_curve(p, &curve).powi(2))
        .sum::<f64>()
        / points.len() as f64)
        .sqrt();
    eprintln!(
        "pinhole + epipolar: {} points, {rms:.3} mm RMS from the true curve",
        points.len()
    );
    assert!(rms < 1.0, "pinhole triangulation {rms} mm RMS");
    // The points cover the catheter from the port to the tip.
    assert!(
        (points[0] - curve[0]).norm() < 3.0,
        "first point {:?}",
        points[0]
    );
    assert!((points.last().unwrap() - curve.last().unwrap()).norm() < 3.0);

    // And they fit to the true length.
    let true_length: f64 = curve.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let as_arrays: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
    let shape =
        estimators::shape::fit(&as_arrays, &estimators::shape::FitOptions::default()).unwrap();
    assert!(
        (shape.length_mm() - true_length).abs() / true_length < 0.02,
        "{} vs {true_length}",
        shape.length_mm()
    );

    // The thesis's linear Psi, fitted on a calibration volume around the
    // catheter, with equal-arc-length correspondence: an approximation of
    // the perspective cameras, reported for comparison.
    let (calibration_pairs, world) = stereo_bench::volume_correspondences(&left, &right);
    let psi = PsiMapping::fit(&calibration_pairs, &world).unwrap();
    let fit = psi.assess(&calibration_pairs, &world);
    let pairs = correspond(
        &paths[0],
        &paths[1],
        Correspondence::EqualArcLength,
        None,
        400,
    );
    let points = triangulate_psi(&psi, &pairs);
    let psi_rms = (points
        .iter()
        .map(|p| distance_to_curve(p, &curve).powi(2))
        .sum::<f64>()
        / points.len() as f64)
        .sqrt();
    eprintln!("psi + equal arc length: {psi_rms:.3} mm RMS; psi calibration per-axis RMS {:?} mm, R^2 {:?}", fit.rms_mm, fit.r_squared);
    assert!(
        psi_rms > rms,
        "the linear Psi cannot beat the exact pinhole model here"
    );
    assert!(fit.r_squared.iter().all(|r| *r > 0.97), "{fit:?}");
}

#[test]
fn an_image_without_a_catheter_is_an_error() {
    let (left, _) = rig();
    let style = SceneStyle::default();
    let reference = background(&left, &style, 1).unwrap();
    let mut image = reference.try_clone().unwrap();
    sim::render::add_noise(&mut image, style.noise_gray, 2).unwrap();
    let err = segment(
        &image,
        &reference,
        [0.0, 0.0],
        &SegmentationParams::default(),
    )
    .unwrap_err();
    assert!(matches!(err, SegmentError::NoCatheter { .. }), "{err}");
}

#[test]
fn a_rendered_checkerboard_sequence_calibrates_under_half_a_millimetre() {
    use sim::render::checkerboard_image;
    use vision::calibrate::{calibrate, StereoCalibration};
    let (left, right) = rig();
    let style = SceneStyle::default();
    let board = stereo_bench::BOARD;
    let mut pairs = Vec::new();
    let backgrounds: Vec<_> = [&left, &right]
        .iter()
        .enumerate()
        .map(|(k, c)| background(c, &style, 50 + k as u64).unwrap())
        .collect();
    for pose in 0..12 {
        let (orientation, origin) = stereo_bench::board_pose(pose);
        let images: Vec<_> = [&left, &right]
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let seed = 1000 + 10 * pose as u64 + k as u64;
                checkerboard_image(
                    c,
                    &backgrounds[k],
                    &board,
                    &orientation,
                    &origin,
                    &style,
                    seed,
                )
                .unwrap()
            })
            .collect();
        pairs.push((images[0].clone(), images[1].clone()));
    }
    let calibration = calibrate(&pairs, &board).unwrap();
    let report = &calibration.report;
    eprintln!("calibration: {report:?}");
    assert!(report.pairs_used >= 10, "{report:?}");
    for axis in 0..3 {
        assert!(
            report.pinhole.rms_mm[axis] < 0.5,
            "pinhole per-axis RMS {:?} mm",
            report.pinhole.rms_mm
        );
        assert!(report.pinhole.r_squared[axis] > 0.99);
    }
    // The recovered intrinsics and baseline match the rig.
    assert!(
        (calibration.left.fx_px / left.fx_px - 1.0).abs() < 0.01,
        "fx {} vs {}",
        calibration.left.fx_px,
        left.fx_px
    );
    assert!((calibration.right.cy_px - right.cy_px).abs() < 10.0);
    let baseline = (left.centre_mm() - right.centre_mm()).norm();
    let estimated = (calibration.left.centre_mm() - calibration.right.centre_mm()).norm();
    assert!(
        (estimated / baseline - 1.0).abs() < 0.01,
        "baseline {estimated} vs {baseline} mm"
    );

    // Saved and loaded unchanged.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("calib.json");
    calibration.save(&path).unwrap();
    assert_eq!(StereoCalibration::load(&path).unwrap(), calibration);
    std::fs::write(&path, "{\"left\": 3}").unwrap();
    let err = StereoCalibration::load(&path).unwrap_err().to_string();
    assert!(
        err.contains("calib.json:1: not a stereo calibration"),
        "{err}"
    );
}

#[test]
fn tracking_follows_a_growing_catheter_and_matches_full_frame_segmentation() {
    use vision::segment::Tracker;
    let (left, _) = rig();
    let style = SceneStyle::default();
    let reference = background(&left, &style, 7).unwrap();
    let mut empty = reference.try_clone().unwrap();
    sim::render::add_noise(&mut empty, style.noise_gray, 8).unwrap();
    let full = true_curve(2000);
    let port = left.project(&full[0]).unwrap().0;
    let port = [port.x, port.y];
    let mut tracker = Tracker::new();
    let params = SegmentationParams::default();
    let mut tracked_frames = 0;
    for (frame, visible) in [1000usize, 1150, 1300, 1450, 1600, 1800, 2000]
        .into_iter()
        .enumerate()
    {
        let curve = &full[..visible];
        let image =
            catheter_image(&left, &reference, curve, 2.14, &style, 300 + frame as u64).unwrap();
        let roi_before = tracker.roi();
        let tracked = tracker.segment(&image, &empty, port, &params).unwrap();
        let whole = segment(&image, &empty, port, &params).unwrap();
        let tip = left.project(curve.last().unwrap()).unwrap().0;
        let end = *tracked.path_px.last().unwrap();
        assert!(
            (end[0] - tip.x).hypot(end[1] - tip.y) < 12.0,
            "frame {frame}: tracked tip {end:?} vs {tip}"
        );
        let (a, b) = (
            tracked.path_px.last().unwrap(),
            whole.path_px.last().unwrap(),
        );
        assert!(
            (a[0] - b[0]).hypot(a[1] - b[1]) < 2.0,
            "frame {frame}: tracked and full-image tips differ"
        );
        tracked_frames += usize::from(roi_before.is_some());
    }
    assert_eq!(
        tracked_frames, 6,
        "every frame after the first starts from the tracked region"
    );
    let roi = tracker.roi().unwrap();
    assert!(
        roi.width < 1920 || roi.height < 1080,
        "the region is smaller than the image: {roi:?}"
    );
}

#[test]
fn without_a_port_the_end_entering_from_the_image_border_is_the_port() {
    use vision::segment::segment_auto_port;
    let (left, _) = rig();
    let style = SceneStyle::default();
    // A catheter coming from far outside the view (x = -300 mm) into it.
    let curve: Vec<Vector3<f64>> = (0..3000)
        .map(|i| {
            let t = -300.0 + 450.0 * i as f64 / 2999.0;
            Vector3::new(
                t,
                20.0 * (t / 40.0).sin().max(-0.3),
                15.0 * (1.0 - (t / 50.0).cos()).min(0.5),
            )
        })
        .collect();
    let reference = background(&left, &style, 5).unwrap();
    let mut empty = reference.try_clone().unwrap();
    sim::render::add_noise(&mut empty, style.noise_gray, 6).unwrap();
    let image = catheter_image(&left, &reference, &curve, 2.14, &style, 9).unwrap();
    let seg = segment_auto_port(&image, &empty, &SegmentationParams::default()).unwrap();
    let first = seg.path_px[0];
    let border = first[0]
        .min(first[1])
        .min(1919.0 - first[0])
        .min(1079.0 - first[1]);
    assert!(
        border < 8.0,
        "the path starts {border} px from the border at {first:?}"
    );
    let tip = left.project(curve.last().unwrap()).unwrap().0;
    let last = *seg.path_px.last().unwrap();
    assert!(
        (last[0] - tip.x).hypot(last[1] - tip.y) < 12.0,
        "path ends at {last:?}, tip at {tip}"
    );
}
