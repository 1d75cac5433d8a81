//! `cathsense calibrate`, `triangulate` and `fit` chained on rendered images
//! of the synthetic stereo bench, checked against its ground truth.

use e2e::{artifacts_dir, cathsense_bin, run_cathsense, scenes};
use opencv::imgcodecs;
use sim::stereo_bench;
use std::io::Write;
use std::process::{Command, Stdio};

#[test]
fn calibrate_then_triangulate_then_fit_recovers_the_catheter() {
    let dir = tempfile::tempdir().unwrap();
    let (left, right) = stereo_bench::cameras();
    let (calib, report) = scenes::calibrate_bench(dir.path());
    assert_eq!(report["pairs_used"], 12);
    for axis in 0..3 {
        let rms = report["pinhole"]["rms_mm"][axis].as_f64().unwrap();
        assert!(rms < 0.5, "pinhole per-axis RMS {rms} mm");
        assert!(report["psi"]["r_squared"][axis].as_f64().unwrap() > 0.97);
    }

    // 2. A catheter pair and the references without it.
    let curve = stereo_bench::catheter_curve(2000);
    let views = scenes::write_catheter_views(dir.path(), dir.path(), "catheter", &curve, 3000);
    let references = scenes::write_references(dir.path());
    // The operator configures each camera's port pixel once.
    let port_arg = |camera: &vision::camera::PinholeCamera| {
        let p = camera.project(&curve[0]).unwrap().0;
        format!("{:.1},{:.1}", p.x, p.y)
    };
    let overlay = artifacts_dir().join("triangulate-overlay.png");
    let out = run_cathsense(&[
        "triangulate",
        "--calibration",
        calib.to_str().unwrap(),
        "--left",
        views[0].to_str().unwrap(),
        "--right",
        views[1].to_str().unwrap(),
        "--left-reference",
        references[0].to_str().unwrap(),
        "--right-reference",
        references[1].to_str().unwrap(),
        "--overlay",
        overlay.to_str().unwrap(),
        "--left-port",
        &port_arg(&left),
        "--right-port",
        &port_arg(&right),
    ]);
    e2e::assert_success(&out);
    assert!(overlay.is_file());
    let frame: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let points: Vec<[f64; 3]> = serde_json::from_value(frame["points"].clone()).unwrap();
    assert!(points.len() > 300, "{} points", points.len());

    // The calibration's world is the first board with OpenCV's corner order:
    // origin at the first corner it reports, x along its first row, y along
    // its first column. Find that frame in the board's own coordinates.
    let (orientation, origin) = stereo_bench::board_pose(0);
    let pair0 = imgcodecs::imread(
        dir.path().join("pairs/left/00.png").to_str().unwrap(),
        imgcodecs::IMREAD_GRAYSCALE,
    )
    .unwrap();
    let detected = vision::calibrate::detect_corners(&pair0, &stereo_bench::BOARD)
        .unwrap()
        .unwrap();
    let model = stereo_bench::BOARD.object_points_mm();
    let nearest_model = |px: [f64; 2]| {
        model
            .iter()
            .min_by(|a, b| {
                let d = |m: &nalgebra::Vector3<f64>| {
                    let q = left.project(&(orientation * m + origin)).unwrap().0;
                    (q.x - px[0]).hypot(q.y - px[1])
                };
                d(a).total_cmp(&d(b))
            })
            .copied()
            .unwrap()
    };
    let cols = stereo_bench::BOARD.inner_corners[0] as usize;
    let o = nearest_model(detected[0]);
    let ax = (nearest_model(detected[1]) - o).normalize();
    let ay = (nearest_model(detected[cols]) - o).normalize();
    let az = ax.cross(&ay);
    let to_calibration_world = |p: &nalgebra::Vector3<f64>| {
        let b = orientation.inverse() * (p - origin) - o;
        nalgebra::Vector3::new(ax.dot(&b), ay.dot(&b), az.dot(&b))
    };
    let truth: Vec<nalgebra::Vector3<f64>> = curve.iter().map(to_calibration_world).collect();
    let distance = |p: &[f64; 3]| {
        let p = nalgebra::Vector3::from(*p);
        truth
            .iter()
            .map(|q| (p - q).norm())
            .fold(f64::INFINITY, f64::min)
    };
    let rms =
        (points.iter().map(|p| distance(p).powi(2)).sum::<f64>() / points.len() as f64).sqrt();
    eprintln!(
        "triangulated {} points, {rms:.3} mm RMS from the truth",
        points.len()
    );
    assert!(rms < 1.0, "{rms} mm RMS");
    // Ordered from the port.
    assert!(
        distance(&points[0]) < 3.0 && (nalgebra::Vector3::from(points[0]) - truth[0]).norm() < 5.0,
        "first point {:?}",
        points[0]
    );

    // 3. Into fit through a pipe.
    let mut child = Command::new(cathsense_bin())
        .args(["fit", "--catheter", "runway-6fr", "--samples", "5"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(&out.stdout).unwrap();
    let fitted = child.wait_with_output().unwrap();
    let fitted: serde_json::Value = serde_json::from_slice(&fitted.stdout).unwrap();
    let true_length: f64 = truth.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let length = fitted["length"].as_f64().unwrap();
    assert!(
        (length - true_length).abs() / true_length < 0.02,
        "fitted {length} mm vs {true_length} mm"
    );
}

#[test]
fn calibration_inputs_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    let out = run_cathsense(&[
        "calibrate",
        "--board",
        "9by6",
        "--square",
        "10",
        "--pairs",
        ".",
        "--out",
        "x.json",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("invalid board `9by6`"));
    let out = run_cathsense(&[
        "calibrate",
        "--board",
        "9x6",
        "--square",
        "10",
        "--pairs",
        dir.path().to_str().unwrap(),
        "--out",
        "x.json",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no left images"), "{err}");
    let bad = dir.path().join("calib.json");
    std::fs::write(&bad, "{}").unwrap();
    let out = run_cathsense(&[
        "triangulate",
        "--calibration",
        bad.to_str().unwrap(),
        "--left",
        "a.png",
        "--right",
        "b.png",
        "--left-reference",
        "c.png",
        "--right-reference",
        "d.png",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("calib.json:1: not a stereo calibration"));
}

#[test]
fn monoplane_triangulation_gives_a_planar_shape_in_the_board_plane() {
    let dir = tempfile::tempdir().unwrap();
    let (calib, _) = scenes::calibrate_bench(dir.path());
    // A catheter lying in the first board's plane: the calibration world's z = 0.
    let (orientation, origin) = stereo_bench::board_pose(0);
    let curve: Vec<nalgebra::Vector3<f64>> = (0..2000)
        .map(|i| {
            let t = 80.0 * i as f64 / 1999.0;
            orientation * nalgebra::Vector3::new(t, 20.0 + 12.0 * (t / 30.0).sin(), 0.0) + origin
        })
        .collect();
    let views = scenes::write_catheter_views(dir.path(), dir.path(), "planar", &curve, 4000);
    let references = scenes::write_references(dir.path());
    let (left, _) = stereo_bench::cameras();
    let port = left.project(&curve[0]).unwrap().0;
    let out = run_cathsense(&[
        "triangulate",
        "--monoplane",
        "--calibration",
        calib.to_str().unwrap(),
        "--left",
        views[0].to_str().unwrap(),
        "--left-reference",
        references[0].to_str().unwrap(),
        "--left-port",
        &format!("{:.1},{:.1}", port.x, port.y),
    ]);
    e2e::assert_success(&out);
    let frame: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let points: Vec<[f64; 3]> = serde_json::from_value(frame["points"].clone()).unwrap();
    assert!(points.len() > 100);
    assert!(
        points.iter().all(|p| p[2].abs() < 1e-9),
        "planar shape leaves z = 0"
    );
    // Its length matches the true one (the in-plane frame is OpenCV's).
    let length: f64 = points
        .windows(2)
        .map(|w| (nalgebra::Vector3::from(w[1]) - nalgebra::Vector3::from(w[0])).norm())
        .sum();
    let true_length: f64 = curve.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    assert!(
        (length - true_length).abs() / true_length < 0.03,
        "{length} vs {true_length} mm"
    );
    let missing = run_cathsense(&[
        "triangulate",
        "--calibration",
        calib.to_str().unwrap(),
        "--left",
        views[0].to_str().unwrap(),
        "--left-reference",
        references[0].to_str().unwrap(),
    ]);
    assert_eq!(
        missing.status.code(),
        Some(2),
        "stereo without --right is a usage error"
    );
}
