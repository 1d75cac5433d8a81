//! The operated robot over a real pseudo-terminal: the simulated robot
//! behind `devices::robot::controls::spawn_operated`.

use devices::micarp::rotation::AngleSample;
use devices::robot::controls::{spawn_operated, RobotCommand, RobotControls};
use devices::serial::PseudoTerminal;
use sim::robot::{serve_on, Robot};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

fn wrist(grasp: bool, increment_deg: f64, valid: bool) -> AngleSample {
    AngleSample {
        t: 0.0,
        angle_deg: increment_deg,
        grasp,
        increment_deg,
        valid,
    }
}

fn wait_for(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A robot on a real pseudo-terminal, driven by the console's target and a
/// wrist, through the interlock.
#[test]
fn an_operated_robot_follows_the_console_and_the_wrist_through_the_interlock() {
    let pty = PseudoTerminal::open().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let device = pty.master.try_clone().unwrap();
    let device_stop = stop.clone();
    std::thread::spawn(move || serve_on(device, Robot::new(120.0, 0.0), device_stop));
    let controls = RobotControls::new(
        1.0,
        true,
        RobotCommand {
            insertion_mm: 0.0,
            rotation_deg: 0.0,
        },
        1000.0,
    );
    let (wrist_tx, wrist_rx) = watch::channel(None);
    let robot = spawn_operated(pty.path.clone(), controls.clone(), Some(wrist_rx));
    // The target starts where the robot is: connecting does not move it.
    wait_for("the first report", Duration::from_secs(3), || {
        controls.encoder_insertion_mm().is_some()
    });
    assert!((controls.target.get().insertion_mm - 120.0).abs() < 0.5);
    // No estimate: insertion is held, rotation is not.
    controls.target.set(RobotCommand {
        insertion_mm: 130.0,
        rotation_deg: 15.0,
    });
    wait_for("the rotation", Duration::from_secs(5), || {
        controls
            .robot
            .lock()
            .unwrap()
            .is_some_and(|(at, _)| (at.rotation_deg - 15.0).abs() < 0.5)
    });
    assert!(
        controls.encoder_insertion_mm().unwrap() < 120.5,
        "inserted while held"
    );
    // Estimates arrive, the operator resumes: the robot inserts.
    let reporter_stop = stop.clone();
    let safety = controls.safety.clone();
    let reporter = std::thread::spawn(move || {
        while !reporter_stop.load(Ordering::Relaxed) {
            safety.lock().unwrap().report(0.3, true);
            std::thread::sleep(Duration::from_millis(20));
        }
    });
    std::thread::sleep(Duration::from_millis(50));
    controls.safety.lock().unwrap().resume().unwrap();
    wait_for("the insertion", Duration::from_secs(10), || {
        controls
            .encoder_insertion_mm()
            .is_some_and(|x| (x - 130.0).abs() < 0.5)
    });
    // The surgeon grasps and turns 40 deg: the robot follows.
    wrist_tx.send_replace(Some(wrist(true, 0.0, true)));
    std::thread::sleep(Duration::from_millis(100));
    wrist_tx.send_replace(Some(wrist(true, 40.0, true)));
    wait_for("the wrist's rotation", Duration::from_secs(5), || {
        controls
            .robot
            .lock()
            .unwrap()
            .is_some_and(|(at, _)| (at.rotation_deg - 55.0).abs() < 0.5)
    });
    assert!(robot.health.state(Instant::now()).status == protocol::DeviceStatus::Connected);
    stop.store(true, Ordering::Relaxed);
    reporter.join().unwrap();
}
