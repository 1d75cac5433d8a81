//! The MiCarp plugin on a real UDP socket: datagrams of a simulated session,
//! with duplicates, corrupted and out-of-order datagrams mixed in.

use devices::micarp::calibration::calibrate;
use devices::micarp::plugin::MicarpPlugin;
use devices::micarp::wire::encode_pair;
use sim::wristband::{calibration_recording, simulate, smooth_step, wobble, Wristband};
use std::time::{Duration, Instant};
use tokio::sync::watch;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn datagrams_become_angles_and_bad_ones_are_refused() {
    let band = Wristband {
        false_zero_rate: 0.0,
        ..Wristband::default()
    };
    let calibration = calibrate(&calibration_recording(&band, 21)).unwrap();
    let roll = |t: f64| smooth_step(t, 0.5, 1.5, 100f64.to_radians());
    let motion = move |t: f64| (roll(t), wobble(t, 3.0));
    let session = simulate(&band, &motion, &|_| true, 2.5, 22);

    let plugin = MicarpPlugin::bind("127.0.0.1:0".parse().unwrap(), &calibration)
        .await
        .unwrap();
    let addr = plugin.local_addr().unwrap();
    let stats = plugin.stats();
    let health = plugin.health();
    let (tx, rx) = watch::channel(None);
    let task = tokio::spawn(plugin.run(tx));

    let sender = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let (mut duplicates, mut corrupted, mut out_of_order) = (0, 0, 0);
    let mut old_board2: Option<[u8; 44]> = None;
    for (i, s) in session.iter().enumerate() {
        let [b1, b2] = encode_pair(s, i as u32, 700);
        sender.send_to(&b1, addr).unwrap();
        if i % 50 == 7 {
            sender.send_to(&b1, addr).unwrap();
            duplicates += 1;
        }
        if i % 70 == 11 {
            let mut bad = b2;
            bad[30] ^= 0x40;
            sender.send_to(&bad, addr).unwrap();
            corrupted += 1;
        }
        sender.send_to(&b2, addr).unwrap();
        if i % 120 == 60 {
            if let Some(old) = old_board2 {
                sender.send_to(&old, addr).unwrap();
                out_of_order += 1;
            }
        }
        if i % 120 == 30 {
            old_board2 = Some(b2);
        }
        // The wristband's own rate (150 samples/s per board): a burst far above
        // it can overflow the kernel's receive buffer while the receiver is
        // descheduled, which no real device does.
        std::thread::sleep(Duration::from_secs_f64(1.0 / sim::wristband::RATE_HZ));
    }
    let deadline = Instant::now() + Duration::from_secs(3);
    while stats.lock().unwrap().paired < session.len() as u64 && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let s = *stats.lock().unwrap();
    assert_eq!(s.paired, session.len() as u64, "{s:?}");
    assert_eq!(
        (s.duplicate, s.malformed, s.out_of_order),
        (duplicates, corrupted, out_of_order),
        "{s:?}"
    );
    assert_eq!(
        health.state(Instant::now()).error_count,
        duplicates + corrupted + out_of_order
    );
    let last = rx.borrow().unwrap();
    assert!(last.grasp);
    assert!((last.angle_deg - 100.0).abs() < 3.0, "{last:?}");
    drop(rx);
    task.await.unwrap();
}

/// A wristband that stops sending (unplugged, out of radio range) is
/// reported within 500 ms and picked up again when it sends again, even with
/// its sequence numbers restarted (it rebooted).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_wristband_is_reported_and_picked_up_again() {
    use protocol::DeviceStatus;
    let band = Wristband::default();
    let calibration = calibrate(&calibration_recording(&band, 41)).unwrap();
    let motion = |t: f64| (0.3 * t, wobble(t, 2.0));
    let session = simulate(&band, &motion, &|_| true, 2.0, 42);
    let plugin = MicarpPlugin::bind("127.0.0.1:0".parse().unwrap(), &calibration)
        .await
        .unwrap();
    let addr = plugin.local_addr().unwrap();
    let health = plugin.health();
    let (tx, rx) = watch::channel(None);
    tokio::spawn(plugin.run(tx));
    let sender = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let send = |range: std::ops::Range<usize>, seq0: u32| {
        for (k, i) in range.enumerate() {
            for datagram in encode_pair(&session[i], seq0 + k as u32, 700) {
                sender.send_to(&datagram, addr).unwrap();
            }
            std::thread::sleep(Duration::from_secs_f64(1.0 / sim::wristband::RATE_HZ));
        }
    };
    send(0..60, 0);
    assert_eq!(health.state(Instant::now()).status, DeviceStatus::Connected);
    let quiet = Instant::now();
    while health.state(Instant::now()).status != DeviceStatus::Disconnected {
        assert!(
            quiet.elapsed() < Duration::from_millis(500),
            "not reported within 500 ms"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // Back, its sequence restarted from 0 after a reboot.
    send(60..150, 0);
    let s = health.state(Instant::now());
    assert_eq!(s.status, DeviceStatus::Connected, "{s:?}");
    assert!(rx.borrow().is_some());
}
