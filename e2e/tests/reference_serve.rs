//! `cathsense serve` with a reference force sensor of its own: a simulated
//! ATI Net F/T over real loopback UDP, or a CSV recording; its readings are
//! paired with the frames in the stream's reference series.

use devices::reference::netft::Calibration;
use e2e::Server;
use nalgebra::Vector3;
use sim::netft::simulate_netft;
use std::time::Duration;

async fn reference_after(server: &Server, wait: Duration) -> protocol::ForceSeries {
    e2e::newest_in_stream(server, wait, |s| {
        s.forces.into_iter().find(|f| f.id == "reference")
    })
    .await
    .expect("a reference series")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_net_ft_sensor_is_the_reference_beside_the_estimate() {
    let sensor = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let addr = sensor.local_addr().unwrap().to_string();
    tokio::spawn(simulate_netft(
        sensor,
        Calibration::default(),
        500.0,
        |_| (Vector3::new(0.3, 0.0, 1.2), Vector3::zeros()),
    ));
    let server = Server::start("reference_netft", &["--reference-netft", &addr]);
    let series = reference_after(&server, Duration::from_secs(3)).await;
    assert!(series.label.contains("Net F/T"), "{}", series.label);
    assert!(series.samples.len() > 30, "{}", series.samples.len());
    let last = series.samples.last().unwrap();
    assert!(
        (last.insertion_force_n - (0.3f64.hypot(1.2))).abs() < 1e-3,
        "{last:?}"
    );
    assert!((last.axial_force_n - 1.2).abs() < 1e-3);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_csv_recording_is_replayed_as_the_reference() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("reference.csv");
    let mut text = String::from("t,fx,fy,fz\n");
    for k in 0..100 {
        text.push_str(&format!("{},0,0,0.7\n", k as f64 * 0.02));
    }
    std::fs::write(&csv, text).unwrap();
    let server = Server::start("reference_csv", &["--reference-csv", csv.to_str().unwrap()]);
    let series = reference_after(&server, Duration::from_secs(2)).await;
    assert!(series.label.contains("CSV"), "{}", series.label);
    assert!(series
        .samples
        .iter()
        .all(|s| (s.insertion_force_n - 0.7).abs() < 1e-9));
    assert!(series.samples.len() > 20);
    // A broken recording is refused with its line and column.
    std::fs::write(&csv, "t,fx,fy,fz\n0,0,0,x\n").unwrap();
    let out = e2e::run_cathsense(&["serve", "--reference-csv", csv.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("reference.csv:2: column `fz`"), "{err}");
}
