//! `cathsense serve --stereo`: rendered stereo image sequences segmented,
//! triangulated and fitted live, streamed to websocket clients.

use e2e::{run_cathsense, scenes, Server};
use futures_util::StreamExt;
use protocol::{DeviceStatus, Snapshot, STREAM_PATH};
use sim::stereo_bench;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stereo_images_become_a_live_fitted_shape() {
    let dir = tempfile::tempdir().unwrap();
    let (calib, _report) = scenes::calibrate_bench(dir.path());

    // An insertion: the visible catheter grows from 60 % to 100 % over 6 frames.
    let full = stereo_bench::catheter_curve(2000);
    let (left_dir, right_dir) = (dir.path().join("left"), dir.path().join("right"));
    std::fs::create_dir_all(&left_dir).unwrap();
    std::fs::create_dir_all(&right_dir).unwrap();
    let mut lengths = Vec::new();
    for f in 0..6 {
        let curve = &full[..1200 + 160 * f];
        scenes::write_catheter_views(
            &left_dir,
            &right_dir,
            &format!("{f:04}"),
            curve,
            500 + 2 * f as u64,
        );
        lengths.push(curve.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>());
    }
    let references = scenes::write_references(dir.path());
    let ports = scenes::port_pixels();
    let config = serde_json::json!({
        "calibration": calib.file_name().unwrap().to_str(),
        "source": {"images": ["left", "right"], "fps": 10},
        "references": [references[0].file_name().unwrap().to_str(), references[1].file_name().unwrap().to_str()],
        "ports_px": ports,
        "model": "pinhole",
    });
    let config_path = dir.path().join("stereo.json");
    std::fs::write(&config_path, config.to_string()).unwrap();

    let server = Server::start("stereo_serve", &["--stereo", config_path.to_str().unwrap()]);
    let (mut socket, _) = tokio_tungstenite::connect_async(server.ws_url(STREAM_PATH))
        .await
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut frames_seen = std::collections::BTreeSet::new();
    while Instant::now() < deadline && frames_seen.len() < 8 {
        let Ok(Some(Ok(Message::Text(text)))) =
            tokio::time::timeout(Duration::from_secs(5), socket.next()).await
        else {
            continue;
        };
        let snapshot: Snapshot = serde_json::from_str(&text).unwrap();
        let Some(shape) = snapshot.shape else {
            continue;
        };
        assert_eq!(shape.source, "stereo");
        // The stream thins a frame's points to 100 for the eye.
        assert!(
            (50..=101).contains(&shape.centerline_mm.len()),
            "{} points",
            shape.centerline_mm.len()
        );
        let fit = shape
            .fit
            .unwrap_or_else(|| panic!("not fitted: {:?}", shape.fit_error));
        // The fitted length is one of the rendered frames' lengths.
        let nearest = lengths
            .iter()
            .map(|l| (fit.length_mm - l).abs() / l)
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < 0.03,
            "fitted {} mm, frames {lengths:?}",
            fit.length_mm
        );
        let stereo = snapshot
            .devices
            .iter()
            .find(|d| d.id == "stereo")
            .expect("stereo device listed");
        assert_eq!(stereo.status, DeviceStatus::Connected, "{stereo:?}");
        assert_eq!(stereo.error_count, 0, "{stereo:?}");
        frames_seen.insert(shape.frame_count);
    }
    assert!(
        frames_seen.len() >= 8,
        "only {} distinct frames in 20 s: {frames_seen:?}",
        frames_seen.len()
    );
}

#[test]
fn a_bad_stereo_config_is_one_line_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("stereo.json");
    std::fs::write(
        &config,
        "{\"calibration\": \"calib.json\",\n \"sourc\": {}}",
    )
    .unwrap();
    let out = run_cathsense(&["serve", "--stereo", config.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("stereo.json:2:") && err.contains("sourc"),
        "{err}"
    );
}
