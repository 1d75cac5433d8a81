//! `icord` on shapes made by the independent forward rod, beside `balance`.

use super::*;
use crate::estimate::balance::{self, BalanceOptions};
use crate::shape::{fit, FitOptions};
use crate::synthetic::{loaded_catheter, random_specs, LoadSpec, STEREO_NOISE_MM};

const EI: f64 = 715.7;

struct Case {
    points: Vec<[f64; 3]>,
    truth_n: Vector3<f64>,
}

fn loaded_case(length_mm: f64, spec: &[LoadSpec], noise_mm: Option<[f64; 3]>, seed: u64) -> Case {
    let c = loaded_catheter(length_mm, EI, spec, noise_mm, 400, seed)
        .unwrap_or_else(|e| panic!("loads {spec:?}: {e}"));
    Case {
        points: c.points_mm,
        truth_n: -c.loads.iter().map(|l| l.force_n).sum::<Vector3<f64>>(),
    }
}

#[test]
fn noise_free_loads_are_recovered_within_a_few_percent() {
    for spec in [
        vec![(100.0, 0.2, 0.3)],
        vec![(60.0, 0.3, 1.0), (100.0, 0.1, -2.0)],
    ] {
        let case = loaded_case(100.0, &spec, None, 0);
        let shape = fit(&case.points, &FitOptions::default()).unwrap();
        let e = estimate(&shape, &IcordOptions::new(EI, 0.034));
        let error = (e.base_force_n - case.truth_n).norm();
        assert!(
            error < 0.03 * case.truth_n.norm().max(0.1),
            "{spec:?}: {error} N of {} N ({:?})",
            case.truth_n.norm(),
            e.contacts
        );
        assert!(e.residual_nmm.is_finite());
    }
}

/// Issue 4: `icord` within the clinical requirement (0.2 N) on the stereo-
/// noise cases `balance` is tested on, and `balance` better on the same
/// inputs.
#[test]
fn stereo_noise_cases_stay_within_the_clinical_requirement_and_balance_does_better() {
    let (mut icord_errors, mut balance_errors) = (Vec::new(), Vec::new());
    for (case_index, spec) in random_specs(42, 12, 60.0).iter().enumerate() {
        let case = loaded_case(60.0, spec, Some(STEREO_NOISE_MM), 100 + case_index as u64);
        let shape = fit(&case.points, &FitOptions::default()).unwrap();
        let i = estimate(&shape, &IcordOptions::new(EI, 0.034));
        let b = balance::estimate(&shape, &BalanceOptions::new(EI, 0.034));
        icord_errors.push((i.insertion_force_n - case.truth_n.norm()).abs());
        balance_errors.push((b.insertion_force_n - case.truth_n.norm()).abs());
    }
    let mae = |e: &[f64]| e.iter().sum::<f64>() / e.len() as f64;
    let (i, b) = (mae(&icord_errors), mae(&balance_errors));
    eprintln!("insertion force MAE: icord {i:.4} N, balance {b:.4} N");
    assert!(i < 0.2, "icord MAE {i} N");
    assert!(b < i, "balance {b} N should beat icord {i} N");
}

#[test]
fn the_same_seed_gives_the_same_estimate_and_unloaded_shapes_give_near_zero() {
    let case = loaded_case(
        60.0,
        &[(35.0, 0.2, 0.5), (60.0, 0.1, 2.0)],
        Some(STEREO_NOISE_MM),
        3,
    );
    let shape = fit(&case.points, &FitOptions::default()).unwrap();
    let options = IcordOptions::new(EI, 0.034);
    assert_eq!(estimate(&shape, &options), estimate(&shape, &options));

    let straight: Vec<[f64; 3]> = (0..400).map(|j| [j as f64 * 0.25, 0.0, 0.0]).collect();
    let shape = fit(&straight, &FitOptions::default()).unwrap();
    let e = estimate(&shape, &options);
    assert!(e.insertion_force_n < 1e-9 && e.contacts.is_empty(), "{e:?}");
    let case = loaded_case(100.0, &[(100.0, 0.0, 0.0)], Some(STEREO_NOISE_MM), 7);
    let shape = fit(&case.points, &FitOptions::default()).unwrap();
    let e = estimate(&shape, &options);
    assert!(
        e.insertion_force_n.is_finite() && e.insertion_force_n < 0.05,
        "unloaded but noisy: {} N",
        e.insertion_force_n
    );
}

/// A pre-curved tip at rest, told: its rest curvature is projected out and
/// icord reads no load, in any plane. Untold, it reads the curvature as a
/// couple of loads at the tip whose friction adds (the rig's insertions at
/// 50-100 mm read several newtons from it).
#[test]
fn a_pre_curved_tip_at_rest_is_no_load_when_told() {
    let curve = crate::catheter::TipCurve {
        length_mm: 30.0,
        angle_deg: 60.0,
    };
    for plane_deg in [0.0f64, 70.0, 200.0] {
        let points = crate::synthetic::pre_curved_at_rest(50.0, curve, plane_deg, 400);
        let shape = fit(&points, &FitOptions::default()).unwrap();
        let mut options = IcordOptions::new(EI, 0.034);
        let naive = estimate(&shape, &options);
        options.tip_curve = Some(curve);
        let told = estimate(&shape, &options);
        assert!(
            told.insertion_force_n < 0.03,
            "plane {plane_deg} deg: {} N from the rest shape ({:?})",
            told.insertion_force_n,
            told.contacts
        );
        assert!(
            naive.contacts.len() >= 2,
            "plane {plane_deg} deg: the untold rest curvature needs loads ({:?})",
            naive.contacts
        );
    }
}
