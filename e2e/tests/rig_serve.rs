//! `cathsense serve` on its default shape source, the simulated rig: frames
//! come from the rig's rendered images through the stereo pipeline, and its
//! Mini40 is the reference force sensor beside the estimate.

use e2e::Server;
use futures_util::StreamExt;
use protocol::{DeviceStatus, Snapshot, STREAM_PATH};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_runs_the_simulated_rig_by_default_with_its_reference_force() {
    // The harness replays the sample unless a source is named; `serve`
    // alone runs this default scenario (cli.rs checks the default).
    let server = Server::start("rig_serve", &["--rig", "aa"]);
    let (mut socket, _) = tokio_tungstenite::connect_async(server.ws_url(STREAM_PATH))
        .await
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(8);
    let mut last: Option<Snapshot> = None;
    let mut shapes = 0;
    while let Ok(Some(message)) = tokio::time::timeout_at(deadline.into(), socket.next()).await {
        let Message::Text(text) = message.expect("websocket read") else {
            continue;
        };
        let snapshot: Snapshot = serde_json::from_str(&text).expect("schema");
        if snapshot.shape.is_some() {
            shapes += 1;
        }
        last = Some(snapshot);
    }
    let snapshot = last.expect("snapshots arrive");
    assert!(shapes > 60, "only {shapes} shapes in 8 s");
    // Each frame's time through the server: the rig's images sensed (the
    // real stereo pipeline), fitted, estimated, then published.
    let timing = snapshot.timing.expect("stage times in the stream");
    assert!(
        timing.sensing_ms > 0.0 && timing.fit_ms > 0.0 && timing.estimate_ms > 0.0,
        "{timing:?}"
    );
    assert!(
        timing.capture_to_publish_ms
            >= timing.sensing_ms + timing.fit_ms + timing.estimate_ms - 1e-6,
        "{timing:?}"
    );
    let ids: Vec<&str> = snapshot.devices.iter().map(|d| d.id.as_str()).collect();
    assert!(
        ids.contains(&"rig-cameras") && ids.contains(&"rig-reference"),
        "{ids:?}"
    );
    // The surgeon's simulated wristband reaches the real MiCarp plugin over UDP.
    assert!(ids.contains(&"micarp"), "{ids:?}");
    // The robot between the operator and the catheter: the real serial
    // plugin on a pseudo-terminal with the simulated robot behind it.
    assert!(ids.contains(&"robot"), "{ids:?}");
    // TorMag renders the estimate: the real plugin, the simulated brake.
    assert!(ids.contains(&"tormag"), "{ids:?}");
    let wrist = snapshot.wrist.as_ref().expect("wrist state in the stream");
    assert!(
        wrist.angle_deg.is_finite() && wrist.angle_deg.abs() < 100.0,
        "{wrist:?}"
    );
    for device in &snapshot.devices {
        assert_eq!(device.status, DeviceStatus::Connected, "{device:?}");
    }
    let shape = snapshot.shape.as_ref().expect("a shape");
    // The catheter was inserted 40 mm and more, and the stereo pipeline saw it.
    let fit = shape.fit.as_ref().expect("fitted");
    assert!(fit.length_mm > 40.0, "{}", fit.length_mm);
    let reference = snapshot
        .forces
        .iter()
        .find(|s| s.id == "reference")
        .expect("reference series");
    assert!(reference.samples.len() > 30);
    assert!(reference
        .samples
        .iter()
        .all(|s| s.insertion_force_n.is_finite() && s.insertion_force_n < 10.0));
    assert!(reference.label.contains("Mini40"), "{}", reference.label);
    assert!(
        snapshot.forces.iter().any(|s| s.id == "balance"),
        "estimate beside the reference"
    );
}

/// The newest robot state in the stream after `wait`.
async fn robot_after(server: &Server, wait: Duration) -> protocol::RobotSnapshot {
    e2e::newest_in_stream(server, wait, |s| s.robot)
        .await
        .expect("robot state in the stream")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_interactive_mode_the_rest_api_drives_the_robot() {
    use e2e::http::post_json;
    use protocol::ROBOT_TARGET_PATH;
    let server = Server::start("rig_interactive", &["--rig", "interactive"]);
    let start = robot_after(&server, Duration::from_secs(2)).await;
    assert!(start.interactive);
    assert!((start.insertion_mm - 40.0).abs() < 0.5, "{start:?}");
    // The interlock starts held; an explicit resume releases it.
    assert!(start.held.is_some(), "{start:?}");
    let reply = post_json(server.addr, protocol::ROBOT_RESUME_PATH, "")
        .await
        .unwrap();
    assert_eq!(reply.status, 200, "{}", reply.text());
    let reply = post_json(
        server.addr,
        ROBOT_TARGET_PATH,
        r#"{"insertion_mm": 70, "rotation_deg": 45}"#,
    )
    .await
    .unwrap();
    assert_eq!(reply.status, 200, "{}", reply.text());
    // 30 mm at the robot's 20 mm/s: there within 3 s, and the catheter with it.
    let moved = robot_after(&server, Duration::from_secs(3)).await;
    assert!(
        (moved.insertion_mm - 70.0).abs() < 0.5 && (moved.rotation_deg - 45.0).abs() < 1.0,
        "{moved:?}"
    );
    assert_eq!(moved.target_insertion_mm, 70.0);
    assert_eq!(moved.held, None);
    // Bad requests say what is wrong.
    let reply = post_json(
        server.addr,
        ROBOT_TARGET_PATH,
        r#"{"insertion_mm": 5000, "rotation_deg": 0}"#,
    )
    .await
    .unwrap();
    assert_eq!(reply.status, 422);
    assert!(reply.text().contains("insertion_mm"), "{}", reply.text());
    // A rotation beyond three turns never reaches the robot.
    let reply = post_json(
        server.addr,
        ROBOT_TARGET_PATH,
        r#"{"insertion_mm": 50, "rotation_deg": 1e308}"#,
    )
    .await
    .unwrap();
    assert_eq!(reply.status, 422);
    assert!(
        reply.text().contains("rotation_deg") && reply.text().contains("[-1080, 1080] deg"),
        "{}",
        reply.text()
    );
    let after = robot_after(&server, Duration::from_millis(300)).await;
    assert!((after.target_rotation_deg - 45.0).abs() < 1e-9, "{after:?}");
    let reply = post_json(server.addr, ROBOT_TARGET_PATH, r#"{"insertion": 50}"#)
        .await
        .unwrap();
    assert_eq!(reply.status, 400);
    assert!(reply.text().contains("insertion_mm"), "{}", reply.text());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_scripted_rig_refuses_console_commands() {
    use e2e::http::post_json;
    let server = Server::start("rig_scripted_rest", &["--rig", "bca"]);
    let reply = post_json(
        server.addr,
        protocol::ROBOT_TARGET_PATH,
        r#"{"insertion_mm": 70, "rotation_deg": 0}"#,
    )
    .await
    .unwrap();
    assert_eq!(reply.status, 409);
    assert!(
        reply.text().contains("--rig interactive"),
        "{}",
        reply.text()
    );
}

/// The default console (the rig's aa scenario) over 30 s: the plotted
/// estimate is the rendered force, and it follows the rig's Mini40 without
/// spikes; the spread of its error is printed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_default_console_renders_no_spikes_against_the_reference() {
    let server = Server::start("rig_console_forces", &["--rig", "aa"]);
    let (mut socket, _) = tokio_tungstenite::connect_async(server.ws_url(STREAM_PATH))
        .await
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    // Samples by frame time (each snapshot carries the 10 s window).
    let mut estimate = std::collections::BTreeMap::new();
    let mut reference = std::collections::BTreeMap::new();
    let mut states = std::collections::BTreeMap::<String, usize>::new();
    while let Ok(Some(message)) = tokio::time::timeout_at(deadline.into(), socket.next()).await {
        let Message::Text(text) = message.expect("websocket read") else {
            continue;
        };
        let snapshot: Snapshot = serde_json::from_str(&text).expect("schema");
        if let Some(status) = &snapshot.estimate_status {
            *states.entry(status.state.clone()).or_default() += 1;
        }
        for series in &snapshot.forces {
            let into = match series.id.as_str() {
                "reference" => &mut reference,
                "balance" => &mut estimate,
                _ => continue,
            };
            for s in &series.samples {
                into.insert((s.t_s * 1e6).round() as i64, s.insertion_force_n);
            }
        }
    }
    let errors: Vec<f64> = estimate
        .iter()
        .filter_map(|(t, e)| Some(e - reference.get(t)?))
        .collect();
    assert!(errors.len() > 200, "{} paired samples", errors.len());
    let mut sorted: Vec<f64> = errors.iter().map(|e| e.abs()).collect();
    sorted.sort_by(f64::total_cmp);
    let mae = sorted.iter().sum::<f64>() / sorted.len() as f64;
    let p95 = sorted[sorted.len() * 95 / 100];
    let max = *sorted.last().unwrap();
    let above = errors.iter().filter(|e| **e > 0.5).count();
    let reference_max = reference.values().copied().fold(0.0, f64::max);
    eprintln!(
        "default console, 30 s: {} samples, MAE {mae:.3} N, p95 {p95:.3} N, max {max:.3} N, \
         {above} more than 0.5 N above the reference (reference max {reference_max:.2} N); \
         output states {states:?}",
        errors.len()
    );
    // No spike: nothing rendered more than 1.5 N from the reference.
    assert!(max < 1.5, "max error {max} N");
    assert!(mae < 0.4, "MAE {mae} N");
}

/// A session recorded on the rig keeps the cameras' calibration its frames
/// were reconstructed with, the vessel model and the tip curve, and records
/// the haptic device's state beside each frame.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_on_the_rig_records_its_calibration_and_anatomy() {
    let server = Server::start("rig_session", &["--rig", "aa"]);
    let started = e2e::http::post_json(server.addr, "/api/v1/sessions", "{}")
        .await
        .unwrap();
    assert_eq!(started.status, 201, "{}", started.text());
    let id = serde_json::from_slice::<serde_json::Value>(&started.body).unwrap()["id"]
        .as_i64()
        .unwrap();
    let detail = e2e::http::get(server.addr, &format!("/api/v1/sessions/{id}"))
        .await
        .unwrap();
    let detail: serde_json::Value = serde_json::from_slice(&detail.body).unwrap();
    let config = &detail["config"];
    for side in ["left", "right"] {
        assert!(
            config["calibration"][side]["fx_px"].as_f64().unwrap() > 100.0,
            "{config}"
        );
    }
    assert!(
        config["vessels"]["vessels"].as_array().unwrap().len() > 3,
        "{config}"
    );
    assert_eq!(config["tip_curve"]["angle_deg"], 60.0, "{config}");
    // Beside each frame: the robot, the wrist and TorMag's own state.
    tokio::time::sleep(std::time::Duration::from_millis(1500)).await;
    let export = e2e::http::get(server.addr, &format!("/api/v1/sessions/{id}/export"))
        .await
        .unwrap();
    let last: serde_json::Value =
        serde_json::from_str(export.text().lines().last().expect("frames recorded")).unwrap();
    let tormag = &last["devices"]["haptics"]["tormag"];
    assert!(tormag["separation_mm"].as_f64().unwrap() > 0.0, "{last}");
    assert!(tormag["rendering_force_n"].is_number(), "{last}");
    assert!(last["devices"]["robot"].is_object(), "{last}");
}
