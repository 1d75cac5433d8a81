//! `cathsense serve` with devices of its own on serial ports, outside the
//! simulated rig: a patient robot (`--robot`), TorMag (`--tormag`) and the
//! DC-motor renderer (`--dc-motor`), each a `cathsense simulate-device` on a
//! real pseudo-terminal, beside the replayed sample insertion.

use e2e::http::post_json;
use e2e::{run_cathsense, Server, SimulatedDevice};
use protocol::{DeviceState, DeviceStatus, ROBOT_RESUME_PATH, ROBOT_TARGET_PATH};
use std::time::Duration;

async fn devices_after(server: &Server, wait: Duration) -> Vec<DeviceState> {
    e2e::newest_in_stream(server, wait, |s| Some(s.devices))
        .await
        .expect("snapshots")
}

fn status(devices: &[DeviceState], id: &str) -> DeviceStatus {
    devices
        .iter()
        .find(|d| d.id == id)
        .unwrap_or_else(|| panic!("no {id} in {devices:?}"))
        .status
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_drives_a_serial_robot_and_renders_on_serial_haptics_outside_the_rig() {
    let mut robot = SimulatedDevice::start("robot", &["--insertion", "40"]);
    let tormag = SimulatedDevice::start("tormag", &[]);
    let motor = SimulatedDevice::start("dc-motor", &["--roller-speed", "0.5"]);
    let server = Server::start(
        "devices_serve",
        &[
            "--robot",
            &robot.port,
            "--tormag",
            &tormag.port,
            "--dc-motor",
            &motor.port,
        ],
    );
    let devices = devices_after(&server, Duration::from_secs(2)).await;
    for id in ["robot", "tormag", "dc-motor", "replay"] {
        assert_eq!(status(&devices, id), DeviceStatus::Connected, "{devices:?}");
    }
    // The robot starts where it is, held until the operator resumes.
    let start = e2e::newest_in_stream(&server, Duration::from_millis(500), |s| s.robot)
        .await
        .expect("robot state in the stream");
    assert!(start.interactive, "{start:?}");
    assert!((start.insertion_mm - 40.0).abs() < 0.5, "{start:?}");
    assert!(
        (start.target_insertion_mm - start.insertion_mm).abs() < 0.5,
        "{start:?}"
    );
    let reply = post_json(
        server.addr,
        ROBOT_TARGET_PATH,
        r#"{"insertion_mm": 60, "rotation_deg": 30}"#,
    )
    .await
    .unwrap();
    assert_eq!(reply.status, 200, "{}", reply.text());
    let held = e2e::newest_in_stream(&server, Duration::from_secs(2), |s| s.robot)
        .await
        .unwrap();
    assert!(held.held.is_some(), "inserted before a resume: {held:?}");
    assert!(held.insertion_mm < 40.5, "{held:?}");
    assert!(
        (held.rotation_deg - 30.0).abs() < 1.0,
        "rotation is not held: {held:?}"
    );
    // The sample's estimates are below the 2.5 N limit: resume is granted.
    let reply = post_json(server.addr, ROBOT_RESUME_PATH, "").await.unwrap();
    assert_eq!(reply.status, 200, "{}", reply.text());
    let moved = e2e::newest_in_stream(&server, Duration::from_secs(2), |s| s.robot)
        .await
        .unwrap();
    assert!((moved.insertion_mm - 60.0).abs() < 0.5, "{moved:?}");
    // Unplugged mid-stream: reported within 500 ms.
    robot.stop();
    let devices = devices_after(&server, Duration::from_millis(700)).await;
    assert_ne!(
        status(&devices, "robot"),
        DeviceStatus::Connected,
        "{devices:?}"
    );
    assert_eq!(status(&devices, "tormag"), DeviceStatus::Connected);
}

#[test]
fn a_robot_port_on_the_rig_and_unknown_devices_are_refused_with_the_reason() {
    let out = run_cathsense(&["serve", "--robot", "/dev/null"]);
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("--robot") && e.contains("--frames"), "{e}");
    let out = run_cathsense(&["simulate-device", "toaster"]);
    assert_eq!(out.status.code(), Some(2), "a bad command line");
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("robot") && e.contains("dc-motor"), "{e}");
    let out = run_cathsense(&[
        "serve",
        "--frames",
        "data/sample-insertion.frames.jsonl",
        "--force-limit",
        "0",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force-limit"));
}
