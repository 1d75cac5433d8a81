//! `cathsense micarp calibrate` and `angles` on simulated wristband recordings.

use devices::input::ImuSample;
use e2e::run_cathsense;
use sim::wristband::{calibration_recording, simulate, smooth_step, wobble, Wristband};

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
    e2e::assert_success(&out);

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
    e2e::assert_success(&out);
    let lines: Vec<serde_json::Value> = e2e::json_lines(&out.stdout);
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

    // The published pipeline, labelled, beside it.
    let out = run_cathsense(&[
        "micarp",
        "angles",
        "--method",
        "published",
        "--training",
        rec_path.to_str().unwrap(),
        "--calibration",
        calib.to_str().unwrap(),
        "--input",
        session_path.to_str().unwrap(),
    ]);
    e2e::assert_success(&out);
    let published = e2e::json_lines(&out.stdout);
    assert_eq!(published.len(), session.len());
    assert!(published[0]["method"]
        .as_str()
        .unwrap()
        .contains("reproduction"));
    let end = published.iter().rev().find(|l| l["valid"] == true).unwrap();
    assert!(
        (end["angle_deg"].as_f64().unwrap() - 90.0).abs() < 10.0,
        "{end}"
    );
    let out = run_cathsense(&[
        "micarp",
        "angles",
        "--method",
        "published",
        "--calibration",
        calib.to_str().unwrap(),
        "--input",
        session_path.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--training"));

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

/// `serve` on the sample replay with the MiCarp plugin on a free UDP port,
/// calibrated for the default wristband: the server, the port's address and
/// the band.
fn serve_with_micarp(name: &str) -> (e2e::Server, String, Wristband) {
    let dir = tempfile::tempdir().unwrap();
    let band = Wristband::default();
    let calibration =
        devices::micarp::calibration::calibrate(&calibration_recording(&band, 31)).unwrap();
    let calib = dir.path().join("micarp.json");
    std::fs::write(&calib, serde_json::to_string(&calibration).unwrap()).unwrap();
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let udp = format!("127.0.0.1:{port}");
    let server = e2e::Server::start(
        name,
        &[
            "--micarp-udp",
            &udp,
            "--micarp-calibration",
            calib.to_str().unwrap(),
        ],
    );
    (server, udp, band)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_streams_the_wrist_state_from_udp_datagrams() {
    use devices::micarp::wire::encode_pair;
    use futures_util::StreamExt;
    let (server, udp, band) = serve_with_micarp("serve_micarp");

    // The wristband rolls 60 deg while grasped, streamed at its own rate.
    let roll = |t: f64| smooth_step(t, 0.3, 1.0, 60f64.to_radians());
    let motion = move |t: f64| (roll(t), wobble(t, 2.0));
    let session = simulate(
        &Wristband {
            false_zero_rate: 0.0,
            ..band
        },
        &motion,
        &|_| true,
        2.0,
        32,
    );
    let sender = std::thread::spawn(move || {
        let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        for (i, s) in session.iter().enumerate() {
            for datagram in encode_pair(s, i as u32, 0) {
                socket.send_to(&datagram, &udp).unwrap();
            }
            std::thread::sleep(std::time::Duration::from_secs_f64(1.0 / 150.0));
        }
    });
    sender.join().unwrap();
    let (mut socket, _) = tokio_tungstenite::connect_async(server.ws_url(protocol::STREAM_PATH))
        .await
        .unwrap();
    let Some(Ok(tokio_tungstenite::tungstenite::Message::Text(text))) = socket.next().await else {
        panic!("no snapshot")
    };
    let snapshot: protocol::Snapshot = serde_json::from_str(&text).unwrap();
    let wrist = snapshot.wrist.expect("wrist state in the snapshot");
    assert!(
        wrist.grasp && (wrist.angle_deg - 60.0).abs() < 3.0,
        "{wrist:?}"
    );
    assert!((wrist.increment_deg - 60.0).abs() < 3.0, "{wrist:?}");
    let micarp = snapshot
        .devices
        .iter()
        .find(|d| d.id == "micarp")
        .expect("micarp listed");
    assert_eq!(micarp.error_count, 0, "{micarp:?}");
    assert!(micarp.sample_count >= 250, "{micarp:?}");
}

/// A flood of garbage on the MiCarp port is reported as the wrist sensor's
/// fault within 500 ms, its plugin backs off, and the stream goes on at the
/// frames' rate; good datagrams clear the fault.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flooding_wrist_sensor_is_a_fault_that_slows_nothing_else() {
    use devices::micarp::wire::encode_pair;
    let (server, udp, band) = serve_with_micarp("serve_micarp_flood");
    let flooding = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let flood = {
        let (udp, flooding) = (udp.clone(), flooding.clone());
        std::thread::spawn(move || {
            let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
            let mut sent = 0u64;
            while flooding.load(std::sync::atomic::Ordering::Relaxed) {
                let garbage = [(sent % 251) as u8; 44];
                let _ = socket.send_to(&garbage, &udp);
                sent += 1;
            }
            sent
        })
    };
    let started = std::time::Instant::now();
    let fault_after = e2e::newest_in_stream(&server, std::time::Duration::from_millis(600), |s| {
        s.devices
            .iter()
            .any(|d| d.id == "micarp" && d.status == protocol::DeviceStatus::Fault)
            .then(|| started.elapsed())
    })
    .await;
    assert!(
        fault_after.is_some(),
        "no fault reported within 600 ms of the flood"
    );
    // The stream's rate during the flood.
    let (mut socket, _) = tokio_tungstenite::connect_async(server.ws_url(protocol::STREAM_PATH))
        .await
        .unwrap();
    let count = {
        use futures_util::StreamExt;
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
        let mut n = 0;
        while let Ok(Some(_)) = tokio::time::timeout_at(deadline.into(), socket.next()).await {
            n += 1;
        }
        n
    };
    flooding.store(false, std::sync::atomic::Ordering::Relaxed);
    let sent = flood.join().unwrap();
    assert!(sent > 10_000, "flooded with {sent} datagrams");
    assert!(
        count >= 50,
        "{count} snapshots in 2 s of the flood (30 Hz frames)"
    );
    // Good datagrams clear the fault.
    let session = simulate(
        &Wristband {
            false_zero_rate: 0.0,
            ..band
        },
        &|t| (0.0, wobble(t, 2.0)),
        &|_| true,
        1.0,
        33,
    );
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    for (i, s) in session.iter().enumerate() {
        for datagram in encode_pair(s, i as u32, 0) {
            socket.send_to(&datagram, &udp).unwrap();
        }
        std::thread::sleep(std::time::Duration::from_secs_f64(1.0 / 150.0));
    }
    let status = e2e::newest_in_stream(&server, std::time::Duration::from_millis(300), |s| {
        s.devices
            .iter()
            .find(|d| d.id == "micarp")
            .map(|d| d.status)
    })
    .await;
    assert_eq!(status, Some(protocol::DeviceStatus::Connected));
}
