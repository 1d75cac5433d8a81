use super::*;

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
