//! The MiCarp plugin on a real UDP socket: datagrams of a simulated session,
//! with duplicates, corrupted and out-of-order datagrams mixed in.

use devices::micarp::calibration::calibrate;
use devices::micarp::plugin::MicarpPlugin;
use devices::micarp::simulation::{
    calibration_recording, simulate, smooth_step, wobble, Wristband,
};
use devices::micarp::wire::encode_pair;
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
        std::thread::sleep(Duration::from_secs_f64(
            1.0 / devices::micarp::simulation::RATE_HZ,
        ));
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
