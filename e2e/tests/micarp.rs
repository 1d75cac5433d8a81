//! `cathsense micarp calibrate` and `angles` on simulated wristband recordings.

use devices::input::ImuSample;
use devices::micarp::simulation::{
    calibration_recording, simulate, smooth_step, wobble, Wristband,
};
use e2e::run_cathsense;

fn write_jsonl(path: &std::path::Path, samples: &[ImuSample]) {
    let lines: Vec<String> = samples
        .iter()
        .map(|s| serde_json::json!({"t": s.t_s, "a1": s.a1_g, "a2": s.a2_g, "w1": s.w1_rad_s, "w2": s.w2_rad_s, "pressure_v": s.pressure_v}).to_string())
        .collect();
    std::fs::write(path, lines.join("\n")).unwrap();
}

#[test]
fn calibrate_then_angles_tracks_a_grasped_roll() {
    let dir = tempfile::tempdir().unwrap();
    let band = Wristband::default();
    let recording = calibration_recording(&band, 11);
    let (rec_path, calib) = (
        dir.path().join("calibration.jsonl"),
        dir.path().join("micarp.json"),
    );
    write_jsonl(&rec_path, &recording);
    let out = run_cathsense(&[
        "micarp",
        "calibrate",
        "--input",
        rec_path.to_str().unwrap(),
        "--out",
        calib.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let roll = |t: f64| smooth_step(t, 1.0, 1.5, 90f64.to_radians());
    let motion = move |t: f64| (roll(t), wobble(t, 3.0));
    let session = simulate(&band, &motion, &|t| t > 0.5, 3.0, 12);
    let session_path = dir.path().join("session.jsonl");
    write_jsonl(&session_path, &session);
    let out = run_cathsense(&[
        "micarp",
        "angles",
        "--calibration",
        calib.to_str().unwrap(),
        "--input",
        session_path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), session.len());
    for key in ["t", "angle_deg", "grasp", "increment_deg", "valid"] {
        assert!(lines[0].get(key).is_some(), "angles lacks `{key}`");
    }
    let last = lines.last().unwrap();
    assert_eq!(last["grasp"], true);
    assert!(
        (last["increment_deg"].as_f64().unwrap() - 90.0).abs() < 3.0,
        "{last}"
    );

    std::fs::write(
        &session_path,
        "{\"t\": 0, \"a1\": [0, 0, 1], \"a2\": [0, 0], \"pressure_v\": 3}",
    )
    .unwrap();
    let out = run_cathsense(&[
        "micarp",
        "angles",
        "--calibration",
        calib.to_str().unwrap(),
        "--input",
        session_path.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("session.jsonl:1: field `a2`"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
