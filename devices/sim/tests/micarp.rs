//! MiCarp calibration and rotation on simulated wristband recordings
//! (LSM6DS3 datasheet noise, offsets and biases; realistic wrist motion).

use devices::input::ImuSample;
use devices::micarp::calibration::{calibrate, MicarpCalibration};
use devices::micarp::rotation::RotationTracker;
use nalgebra::{Matrix3, Rotation3, Vector3};
use sim::wristband::{
    board2_to_board1, calibration_recording, simulate, smooth_step, wobble, Wristband,
};

fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (((a * b.transpose()).trace() - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

#[test]
fn calibration_recovers_the_board_rotation_the_axis_and_the_gyro_biases() {
    let band = Wristband::default();
    let calibration = calibrate(&calibration_recording(&band, 1)).unwrap();
    let r = Matrix3::from_fn(|i, j| calibration.r_1_from_2[i][j]);
    assert!(
        (r.transpose() * r - Matrix3::identity()).norm() < 1e-12,
        "orthonormal by construction"
    );
    let error = angle_between(&r, board2_to_board1(&band).matrix());
    // The boards' zero-g offsets (up to 40 mg) bound how well gravity aligns them.
    assert!(error < 3.0, "relative rotation off by {error} deg");
    let axis = Vector3::from(calibration.catheter_axis);
    let axis_error = axis.angle(&Vector3::x()).to_degrees();
    assert!(axis_error < 2.0, "catheter axis off by {axis_error} deg");
    assert!(calibration.gyro_bias1.is_some() && calibration.gyro_bias2.is_some());
    assert!(
        (calibration.grasp_threshold_v - 1.5).abs() < 0.05,
        "{}",
        calibration.grasp_threshold_v
    );
}

/// A session: grasp, roll +120 deg, release, re-grasp, roll -80 deg, with a
/// wobbling forearm.
fn session(band: &Wristband, seed: u64) -> (Vec<ImuSample>, impl Fn(f64) -> f64) {
    let roll = |t: f64| {
        smooth_step(t, 1.0, 1.5, 120f64.to_radians())
            + smooth_step(t, 4.0, 1.2, -80f64.to_radians())
    };
    let motion = move |t: f64| (roll(t), wobble(t, 4.0));
    let grasped = |t: f64| (0.5..3.0).contains(&t) || (3.5..6.0).contains(&t);
    (simulate(band, &motion, &grasped, 7.0, seed), roll)
}

fn track(
    calibration: &MicarpCalibration,
    samples: &[ImuSample],
) -> Vec<devices::micarp::rotation::AngleSample> {
    let mut tracker = RotationTracker::new(calibration);
    samples.iter().map(|s| tracker.update(s)).collect()
}

#[test]
fn rotation_about_the_catheter_axis_is_tracked_without_drift() {
    for with_gyros in [true, false] {
        let band = Wristband {
            with_gyros,
            ..Wristband::default()
        };
        let calibration = calibrate(&calibration_recording(&band, 2)).unwrap();
        let (samples, truth) = session(&band, 3);
        let out = track(&calibration, &samples);
        let errors: Vec<f64> = out
            .iter()
            .filter(|o| o.valid)
            .map(|o| (o.angle_deg - truth(o.t).to_degrees()).abs())
            .collect();
        let mae = errors.iter().sum::<f64>() / errors.len() as f64;
        let bound = if with_gyros { 1.5 } else { 2.5 };
        eprintln!(
            "gyros {with_gyros}: MAE {mae:.2} deg over {} valid samples",
            errors.len()
        );
        assert!(
            mae < bound,
            "gyros {with_gyros}: MAE {mae} deg (thesis: 1.7 +- 2.4 deg)"
        );
        // Final angle after +120 and -80: +40 deg.
        let last = out.last().unwrap();
        assert!((last.angle_deg - 40.0).abs() < 3.0, "{last:?}");
        // False zeros are flagged and do not move the angle.
        for (o, s) in out.iter().zip(&samples) {
            if s.a1_g == [0.0; 3] {
                assert!(!o.valid);
            }
        }
        for w in out.windows(2) {
            assert!(
                (w[1].angle_deg - w[0].angle_deg).abs() < 5.0,
                "a jump at t = {}",
                w[1].t
            );
        }
    }
}

#[test]
fn grasp_increments_restart_at_each_grasp_and_stop_on_release() {
    let band = Wristband::default();
    let calibration = calibrate(&calibration_recording(&band, 4)).unwrap();
    let (samples, _) = session(&band, 5);
    let out = track(&calibration, &samples);
    let at = |t: f64| {
        out.iter()
            .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))
            .unwrap()
    };
    assert!(!at(0.2).grasp && at(0.2).increment_deg == 0.0);
    // First grasp: the +120 deg roll.
    assert!(
        at(2.9).grasp && (at(2.9).increment_deg - 120.0).abs() < 4.0,
        "{:?}",
        at(2.9)
    );
    // Released: nothing goes to the robot.
    assert!(!at(3.2).grasp && at(3.2).increment_deg == 0.0);
    // Second grasp starts from zero: the -80 deg roll.
    assert!(at(3.6).increment_deg.abs() < 1.0);
    assert!((at(5.9).increment_deg + 80.0).abs() < 4.0, "{:?}", at(5.9));
}

#[test]
fn a_vertical_forearm_is_flagged_unobservable_without_gyros() {
    let band = Wristband {
        with_gyros: false,
        ..Wristband::default()
    };
    let calibration = calibrate(&calibration_recording(&band, 6)).unwrap();
    let vertical = Wristband {
        with_gyros: false,
        forearm_tilt_deg: 88.0,
        false_zero_rate: 0.0,
        ..Wristband::default()
    };
    let motion = |t: f64| (smooth_step(t, 0.5, 1.0, 1.0), Rotation3::identity());
    let samples = simulate(&vertical, &motion, &|_| true, 2.0, 7);
    let out = track(&calibration, &samples);
    assert!(
        out.iter().all(|o| !o.valid),
        "a roll about the vertical is invisible to accelerometers"
    );
}

/// The published pipeline (roll/pitch, offline yaw targets, 4-10-2 network,
/// spatial angle) beside the default on the same simulated session with
/// ground truth: a labelled reproduction, worse by construction (its yaw is
/// unobservable and its angle unsigned).
#[test]
fn the_published_pipeline_is_reported_beside_the_default() {
    use devices::micarp::published::PublishedTracker;
    let band = Wristband::default();
    let recording = calibration_recording(&band, 2);
    let calibration = calibrate(&recording).unwrap();
    let (samples, truth) = session(&band, 3);
    let default = track(&calibration, &samples);
    let default_mae = default
        .iter()
        .filter(|o| o.valid)
        .map(|o| (o.angle_deg - truth(o.t).to_degrees()).abs())
        .sum::<f64>()
        / default.iter().filter(|o| o.valid).count() as f64;
    let mut published = PublishedTracker::train(&calibration, &recording, 1);
    let errors: Vec<f64> = samples
        .iter()
        .filter_map(|s| {
            published
                .update(s)
                .map(|a| (a - truth(s.t_s).to_degrees().abs()).abs())
        })
        .collect();
    let published_mae = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!(
        "MiCarp on the same session: default {default_mae:.2} deg MAE, published reproduction {published_mae:.2} deg \
         (network vs its own yaw targets {:.2} deg; thesis 1.7 +- 2.4 deg)",
        published.training_mae_deg
    );
    assert!(published_mae.is_finite() && default_mae < 1.5);
    assert!(
        published_mae > default_mae,
        "the reproduction should not beat the physics"
    );
}
