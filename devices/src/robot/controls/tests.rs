use super::*;
use crate::robot::simulated::{serve_on, Robot};
use crate::serial::PseudoTerminal;

fn wrist(grasp: bool, increment_deg: f64, valid: bool) -> AngleSample {
    AngleSample {
        t: 0.0,
        angle_deg: increment_deg,
        grasp,
        increment_deg,
        valid,
    }
}

#[test]
fn the_wrist_turns_the_target_only_while_grasped_and_allows_successive_rotations() {
    let mut f = WristFollower::default();
    assert_eq!(f.follow(None, 10.0), 10.0);
    assert_eq!(f.follow(Some(&wrist(false, 0.0, true)), 10.0), 10.0);
    // Grasp: from 10 deg, the increments add.
    assert_eq!(f.follow(Some(&wrist(true, 0.0, true)), 10.0), 10.0);
    assert_eq!(f.follow(Some(&wrist(true, 30.0, true)), 10.0), 40.0);
    // An invalid sample (a false zero) leaves the target where it is.
    assert_eq!(f.follow(Some(&wrist(true, 0.0, false)), 40.0), 40.0);
    assert_eq!(f.follow(Some(&wrist(true, 90.0, true)), 40.0), 100.0);
    // Release, turn the hand back, re-grasp: a second rotation from 100 deg.
    assert_eq!(f.follow(Some(&wrist(false, 0.0, true)), 100.0), 100.0);
    assert_eq!(f.follow(Some(&wrist(true, 0.0, true)), 100.0), 100.0);
    assert_eq!(f.follow(Some(&wrist(true, 300.0, true)), 100.0), 400.0);
}

#[test]
fn the_gate_holds_insertion_and_only_the_scripted_operator_resumes_by_itself() {
    let mut s = Safety::new(1.0);
    let at = RobotCommand {
        insertion_mm: 50.0,
        rotation_deg: 0.0,
    };
    let want = RobotCommand {
        insertion_mm: 60.0,
        rotation_deg: 20.0,
    };
    // No estimate yet: held, rotation passes.
    assert_eq!(
        s.gate(want, at, false),
        RobotCommand {
            insertion_mm: 50.0,
            rotation_deg: 20.0
        }
    );
    s.report(0.2, true);
    s.epoch -= Duration::from_secs(2);
    s.report(0.2, true);
    assert_eq!(
        s.gate(want, at, false).insertion_mm,
        50.0,
        "a person must resume"
    );
    s.resume().unwrap();
    assert_eq!(s.gate(want, at, false).insertion_mm, 60.0);
    // Too much force: held; the scripted operator resumes a second after it clears.
    s.report(1.5, true);
    assert_eq!(s.gate(want, at, true).insertion_mm, 50.0);
    s.report(0.3, true);
    assert_eq!(s.gate(want, at, true).insertion_mm, 50.0);
    s.epoch -= Duration::from_millis(1100);
    s.report(0.3, true);
    s.gate(want, at, true);
    assert_eq!(s.resumes, 1);
    assert_eq!(s.gate(want, at, true).insertion_mm, 60.0);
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
