//! No frame input crashes an estimator: property tests over corrupted
//! frames (NaN, infinities, 1e308, duplicate, reversed, too few points,
//! frames out of time order) for every live method, through the same path
//! the command line and the live pipeline take (guard, fit, session,
//! plausibility). Each frame is either refused with a reason or gives a
//! finite, plausible force. `PROPTEST_CASES=N` runs them longer.

use estimators::estimate::guard::{FrameGuard, Rejection, MAX_PLAUSIBLE_FORCE_N};
use estimators::estimate::safe_output::{Measurement, SafeOutput};
use estimators::estimate::session::{Session, SessionMethod};
use estimators::shape::{self, FitOptions};
use estimators::synthetic::{loaded_catheter, STEREO_NOISE_MM};
use proptest::prelude::*;

const EI: f64 = 715.7;

/// How a frame is spoiled.
#[derive(Debug, Clone)]
enum Corruption {
    None,
    Value {
        index: usize,
        axis: usize,
        value: f64,
    },
    Duplicated {
        index: usize,
        times: usize,
    },
    Reversed,
    Truncated {
        keep: usize,
    },
    Scaled {
        factor: f64,
    },
    TimeBack {
        by_s: f64,
    },
}

fn corruption() -> impl Strategy<Value = Corruption> {
    prop_oneof![
        Just(Corruption::None),
        (
            0usize..400,
            0usize..3,
            prop_oneof![
                Just(f64::NAN),
                Just(f64::INFINITY),
                Just(f64::NEG_INFINITY),
                Just(1e308),
                Just(-1e308),
                Just(1e6),
                -1e3f64..1e3
            ]
        )
            .prop_map(|(index, axis, value)| Corruption::Value { index, axis, value }),
        (0usize..400, 1usize..200)
            .prop_map(|(index, times)| Corruption::Duplicated { index, times }),
        Just(Corruption::Reversed),
        (0usize..6).prop_map(|keep| Corruption::Truncated { keep }),
        prop_oneof![Just(1e-9), Just(1e-3), Just(1e3)]
            .prop_map(|factor| Corruption::Scaled { factor }),
        (0.0f64..1.0).prop_map(|by_s| Corruption::TimeBack { by_s }),
    ]
}

fn spoil(points: &mut Vec<[f64; 3]>, t_s: &mut f64, corruption: &Corruption) {
    match *corruption {
        Corruption::None => {}
        Corruption::Value { index, axis, value } => {
            let i = index % points.len();
            points[i][axis] = value;
        }
        Corruption::Duplicated { index, times } => {
            let i = index % points.len();
            let p = points[i];
            for _ in 0..times {
                points.insert(i, p);
            }
        }
        Corruption::Reversed => points.reverse(),
        Corruption::Truncated { keep } => points.truncate(keep),
        Corruption::Scaled { factor } => {
            for p in points.iter_mut() {
                for x in p.iter_mut() {
                    *x *= factor;
                }
            }
        }
        Corruption::TimeBack { by_s } => *t_s -= by_s,
    }
}

/// Runs five frames of a loaded 60 mm segment, one of them spoiled, through
/// `method`; every outcome must be a reason or a finite plausible force.
fn run(method: SessionMethod, load_n: f64, seed: u64, spoiled: usize, corruption: &Corruption) {
    let mut guard = FrameGuard::new();
    let mut session = Session::new(method, EI, 0.034);
    session.friction_mu = Some(0.3);
    let mut output = SafeOutput::default();
    for k in 0..5 {
        let spec = [(60.0, load_n, 0.3 * k as f64)];
        let case = loaded_catheter(60.0, EI, &spec, Some(STEREO_NOISE_MM), 120, seed + k as u64)
            .expect("forward rod");
        let mut points = case.points_mm;
        let mut t_s = 0.05 * k as f64;
        if k == spoiled {
            spoil(&mut points, &mut t_s, corruption);
        }
        let outcome: Result<f64, Rejection> = guard
            .admit(t_s, &points)
            .and_then(|admitted| Ok(shape::fit(&admitted.points_mm, &FitOptions::default())?))
            .and_then(|shape| {
                let estimate = session.estimate(&shape, t_s, None, None);
                FrameGuard::check_estimate(&estimate)?;
                Ok(estimate.insertion_force_n)
            });
        let measurement = match outcome {
            Ok(force_n) => {
                assert!(force_n.is_finite() && (0.0..=MAX_PLAUSIBLE_FORCE_N).contains(&force_n));
                Measurement::Estimate {
                    insertion_force_n: force_n,
                    axial_force_n: force_n,
                    sigma_n: None,
                    model_sigma_n: 0.0,
                    expected_change_n: 0.0,
                }
            }
            Err(reason) => {
                assert!(!reason.to_string().is_empty());
                Measurement::Rejected(reason.to_string())
            }
        };
        let rendered = output.update(t_s, measurement);
        assert!(rendered.insertion_force_n.is_finite() && rendered.sigma_n.is_finite());
        assert!(rendered.insertion_force_n <= MAX_PLAUSIBLE_FORCE_N);
    }
}

fn config() -> ProptestConfig {
    ProptestConfig {
        // Small in CI; PROPTEST_CASES overrides.
        cases: std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|n| n.parse().ok())
            .unwrap_or(24),
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn balance_answers_every_frame(load in 0.0f64..0.6, seed in 0u64..1000, spoiled in 0usize..5, c in corruption()) {
        run(SessionMethod::Balance, load, seed, spoiled, &c);
    }

    #[test]
    fn icord_answers_every_frame(load in 0.0f64..0.6, seed in 0u64..1000, spoiled in 0usize..5, c in corruption()) {
        run(SessionMethod::Icord, load, seed, spoiled, &c);
    }

    #[test]
    fn ifem_answers_every_frame(load in 0.0f64..0.6, seed in 0u64..1000, spoiled in 0usize..5, c in corruption()) {
        run(SessionMethod::Ifem, load, seed, spoiled, &c);
    }
}

/// The named inputs, each once, for every method: refused with the
/// reason a user can act on.
#[test]
fn the_named_bad_inputs_are_refused_with_their_reason() {
    let case = loaded_catheter(60.0, EI, &[(60.0, 0.3, 0.0)], Some(STEREO_NOISE_MM), 120, 1)
        .expect("forward rod");
    let good = case.points_mm;
    let refuse = |points: Vec<[f64; 3]>| -> String {
        let mut guard = FrameGuard::new();
        guard
            .admit(0.0, &points)
            .and_then(|a| Ok(shape::fit(&a.points_mm, &FitOptions::default())?))
            .map(|_| ())
            .expect_err("refused")
            .to_string()
    };
    let with = |i: usize, v: f64| {
        let mut p = good.clone();
        p[i][1] = v;
        p
    };
    assert!(refuse(with(7, f64::NAN)).contains("point 7 is not finite"));
    assert!(refuse(with(7, f64::INFINITY)).contains("point 7 is not finite"));
    assert!(refuse(with(7, 1e308)).contains("point 7 has a coordinate of 1e308 mm"));
    assert!(refuse(good[..2].to_vec()).contains("2 points: at least 4"));
    assert!(refuse(vec![good[0]]).contains("1 points: at least 4"));
    let many: Vec<[f64; 3]> = (0..100_000).map(|i| [i as f64 * 1e-3, 0.0, 0.0]).collect();
    assert!(refuse(many).contains("100000 points: at most 20000"));
    // Out of time order: the second frame.
    let mut guard = FrameGuard::new();
    guard.admit(1.0, &good).unwrap();
    let late = guard.admit(0.9, &good).unwrap_err().to_string();
    assert!(
        late.contains("0.9 s does not follow the previous frame's 1 s"),
        "{late}"
    );
}
