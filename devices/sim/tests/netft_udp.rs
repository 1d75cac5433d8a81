//! The Net F/T plugin against a simulated Net F/T on real loopback UDP.

use devices::reference::netft::{Calibration, NetFtPlugin, RdtRecord};
use nalgebra::Vector3;
use protocol::DeviceStatus;
use sim::netft::simulate_netft;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn streams_forces_refuses_bad_records_and_recovers_from_a_silent_sensor() {
    let sensor = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let sensor_addr = sensor.local_addr().unwrap();
    let calibration = Calibration::default();
    let device = tokio::spawn(simulate_netft(sensor, calibration, 500.0, |t| {
        (
            Vector3::new(0.1, -0.2, 1.0 + 0.5 * t.min(1.0)),
            Vector3::new(5.0, 0.0, -2.0),
        )
    }));
    let plugin = NetFtPlugin::connect(sensor_addr, calibration)
        .await
        .unwrap();
    let health = plugin.health.clone();
    let (tx, rx) = tokio::sync::watch::channel(None);
    tokio::spawn(plugin.run(tx));
    tokio::time::sleep(Duration::from_millis(600)).await;
    let reading = rx.borrow().expect("readings");
    assert!((reading.force_n.x - 0.1).abs() < 1e-6 && (reading.force_n.y + 0.2).abs() < 1e-6);
    assert!((reading.torque_nmm - Vector3::new(5.0, 0.0, -2.0)).norm() < 1e-3);
    let state = health.state(Instant::now());
    assert_eq!(state.status, DeviceStatus::Connected);
    assert!(
        (400.0..600.0).contains(&state.sample_rate_hz.unwrap()),
        "{state:?}"
    );
    assert_eq!(state.error_count, 0);
    // The sensor goes away: reported within 500 ms ...
    device.abort();
    let _ = device.await;
    let quiet = Instant::now();
    while health.state(Instant::now()).status != DeviceStatus::Disconnected {
        assert!(quiet.elapsed() < Duration::from_millis(500));
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // ... and it comes back on the same address (a reboot): the plugin's
    // repeated request starts the stream again.
    let sensor = UdpSocket::bind(sensor_addr).await.unwrap();
    let device = tokio::spawn(simulate_netft(sensor, calibration, 500.0, |_| {
        (Vector3::new(0.0, 0.0, 2.0), Vector3::zeros())
    }));
    tokio::time::sleep(Duration::from_millis(700)).await;
    assert_eq!(health.state(Instant::now()).status, DeviceStatus::Connected);
    assert!((rx.borrow().unwrap().force_n.z - 2.0).abs() < 1e-6);
    device.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn duplicate_out_of_order_and_short_records_are_refused() {
    let peer = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let plugin = NetFtPlugin::connect(peer.local_addr().unwrap(), Calibration::default())
        .await
        .unwrap();
    let health = plugin.health.clone();
    let (tx, rx) = tokio::sync::watch::channel(None);
    tokio::spawn(plugin.run(tx));
    let mut request = [0u8; 16];
    let (n, host) = peer.recv_from(&mut request).await.unwrap();
    assert_eq!(
        &request[..n],
        &[0x12, 0x34, 0x00, 0x02, 0, 0, 0, 0],
        "start streaming, forever"
    );
    let record = |seq: u32, fz: f64| RdtRecord {
        rdt_sequence: seq,
        ft_sequence: seq,
        status: 0,
        counts: Calibration::default().counts(&Vector3::new(0.0, 0.0, fz), &Vector3::zeros()),
    };
    for (seq, fz) in [(5, 1.0), (5, 9.0), (3, 9.0), (6, 1.5)] {
        peer.send_to(&record(seq, fz).encode(), host).await.unwrap();
    }
    peer.send_to(&[1, 2, 3], host).await.unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(rx.borrow().unwrap().force_n.z, 1.5, "the last good record");
    assert_eq!(health.state(Instant::now()).error_count, 3);
}
