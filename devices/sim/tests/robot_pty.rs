//! The robot plugin against the simulated robot over a real pseudo-terminal.

use devices::robot::plugin::{spawn, RobotState};
use devices::robot::wire::{Report, FLAG_ESTOP};
use devices::serial::PseudoTerminal;
use protocol::DeviceStatus;
use sim::robot::{serve_on, Robot};
use std::io::Write;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

fn wait_for(
    state: &tokio::sync::watch::Receiver<Option<RobotState>>,
    timeout: Duration,
    done: impl Fn(&RobotState) -> bool,
) -> Option<(RobotState, Duration)> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Some(s) = *state.borrow() {
            if done(&s) {
                return Some((s, start.elapsed()));
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

#[test]
fn commands_move_the_simulated_robot_and_its_encoders_report_back() {
    let pty = PseudoTerminal::open().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let device = pty.master.try_clone().unwrap();
    let robot_stop = stop.clone();
    let sim = std::thread::spawn(move || serve_on(device, Robot::new(40.0, 0.0), robot_stop));
    let robot = spawn(pty.path.clone());
    let (first, _) =
        wait_for(&robot.state, Duration::from_secs(2), |_| true).expect("position reports");
    assert!((first.insertion_mm - 40.0).abs() < 0.011);
    // 30 mm at the carriage's 20 mm/s takes at least 1.5 s.
    robot.move_to(70.0, 90.0);
    let (arrived, took) = wait_for(&robot.state, Duration::from_secs(5), |s| {
        (s.insertion_mm - 70.0).abs() <= 0.011
            && (s.rotation_deg - 90.0).abs() <= 0.11
            && s.flags & 1 == 0
    })
    .expect("the robot reaches its targets");
    assert!(
        took >= Duration::from_millis(1400),
        "arrived after {took:?}"
    );
    assert_eq!(arrived.flags & FLAG_ESTOP, 0);
    let state = robot.health.state(Instant::now());
    assert_eq!(state.status, DeviceStatus::Connected);
    let rate = state.sample_rate_hz.unwrap();
    assert!((80.0..120.0).contains(&rate), "{rate} Hz");
    // E-stop: the robot holds and flags it; moves are refused until reset.
    robot.emergency_stop();
    wait_for(&robot.state, Duration::from_secs(1), |s| {
        s.flags & FLAG_ESTOP != 0
    })
    .expect("e-stop flag");
    robot.move_to(90.0, 0.0);
    std::thread::sleep(Duration::from_millis(400));
    let held = robot.state.borrow().unwrap();
    assert!(
        (held.insertion_mm - 70.0).abs() < 0.5,
        "moved during e-stop: {held:?}"
    );
    assert!(
        robot.health.state(Instant::now()).error_count >= 1,
        "the refusal is counted"
    );
    robot.reset();
    robot.move_to(75.0, 90.0);
    wait_for(&robot.state, Duration::from_secs(3), |s| {
        (s.insertion_mm - 75.0).abs() <= 0.011
    })
    .expect("moves after reset");
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    sim.join().unwrap();
}

#[test]
fn a_silent_or_garbled_robot_is_reported_and_picked_up_again() {
    let pty = PseudoTerminal::open().unwrap();
    let mut device = pty.master.try_clone().unwrap();
    let robot = spawn(pty.path.clone());
    let report = |t: u64| {
        Report::Position {
            time_ms: t,
            insertion_mm: 12.5,
            rotation_deg: 0.0,
            flags: 0,
        }
        .encode()
    };
    // A test peer: garbage and damaged lines between good ones.
    let mut t = 0;
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(600) {
        device.write_all(report(t).as_bytes()).unwrap();
        if t % 50 == 0 {
            device
                .write_all(b"$CSR1,POS,1,2,3,0*00\n\xff\xfe garbage\n")
                .unwrap();
        }
        t += 10;
        std::thread::sleep(Duration::from_millis(10));
    }
    let state = robot.health.state(Instant::now());
    assert_eq!(state.status, DeviceStatus::Connected);
    assert!(state.error_count >= 4, "{state:?}");
    assert_eq!(robot.state.borrow().unwrap().insertion_mm, 12.5);
    // The robot goes quiet (cable pulled): reported within 500 ms.
    let quiet = Instant::now();
    loop {
        let s = robot.health.state(Instant::now());
        if s.status == DeviceStatus::Disconnected {
            break;
        }
        assert!(
            quiet.elapsed() < Duration::from_millis(500),
            "still {:?} after 500 ms",
            s.status
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // ... and picked up again when it talks.
    for k in 0..20 {
        device
            .write_all(report(10_000 + 10 * k).as_bytes())
            .unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(
        robot.health.state(Instant::now()).status,
        DeviceStatus::Connected
    );
}

#[test]
fn a_port_that_appears_later_is_opened_by_the_backoff() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("ttyROBOT");
    let robot = spawn(link.clone());
    std::thread::sleep(Duration::from_millis(300));
    let s = robot.health.state(Instant::now());
    assert_eq!(s.status, DeviceStatus::Disconnected);
    assert!(s.detail.contains("cannot open"), "{}", s.detail);
    // Plugged in: the device node appears.
    let pty = PseudoTerminal::open().unwrap();
    std::os::unix::fs::symlink(&pty.path, &link).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let device = pty.master.try_clone().unwrap();
    let robot_stop = stop.clone();
    let sim = std::thread::spawn(move || serve_on(device, Robot::new(5.0, 0.0), robot_stop));
    wait_for(&robot.state, Duration::from_secs(3), |s| {
        (s.insertion_mm - 5.0).abs() < 0.02
    })
    .expect("connected after the backoff");
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    sim.join().unwrap();
}
