//! Identification from bench data made by the forward Kirchhoff rod (large
//! deflection, shooting): small-deflection theory must recover EI where it
//! applies.

use super::*;
use crate::rod::{solve_clamped, RodLoads, RodProperties};
use nalgebra::{Rotation3, Vector3};
use rand::{Rng, SeedableRng};

const EI: f64 = 715.7;

/// Tip deflection (mm) of a clamped rod of `length_mm` under a transverse
/// tip force `force_n`.
fn cantilever_deflection(length_mm: f64, force_n: f64) -> f64 {
    let props = RodProperties {
        length_mm,
        ei_nmm2: EI,
        gj_nmm2: EI / 1.395,
    };
    let loads = RodLoads {
        tip_force_n: Vector3::new(0.0, force_n, 0.0),
        ..RodLoads::default()
    };
    let rod = solve_clamped(&props, Vector3::zeros(), Rotation3::identity(), &loads, 400).unwrap();
    rod.position_mm.last().unwrap().y
}

/// A load-cell record: forces with 2 mN noise.
fn record(points: impl Iterator<Item = (f64, f64)>, seed: u64) -> Vec<(f64, f64)> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    points
        .map(|(d, f)| {
            (
                d,
                f + 0.002 * (rng.random::<f64>() * 2.0 - 1.0) * 3f64.sqrt(),
            )
        })
        .collect()
}

#[test]
fn a_cantilever_test_recovers_ei_within_its_uncertainty() {
    let length = 50.0;
    let data = record(
        (0..=12).map(|k| {
            let f = 0.004 * k as f64;
            (cantilever_deflection(length, f), f)
        }),
        1,
    );
    let fit = fit_slope(BendingTest::Cantilever, length, &data).unwrap();
    let id = identify(BendingTest::Cantilever, length, 0.0, vec![fit]).unwrap();
    let error = (id.ei_nmm2 - EI).abs() / EI;
    // Small-deflection theory is 0.2 % stiff at 10 % deflection; the rest
    // is the load cell's noise, which the uncertainty carries.
    assert!(error < 3.0 * id.ei_rel_uncertainty + 0.003, "{id:?}");
    assert!(id.ei_rel_uncertainty < 0.06, "{id:?}");
    assert!(fit.r_squared > 0.95 && fit.excluded == 0, "{fit:?}");
    // Noise-free, the theory alone.
    let clean: Vec<(f64, f64)> = (0..=12)
        .map(|k| {
            (
                cantilever_deflection(length, 0.004 * k as f64),
                0.004 * k as f64,
            )
        })
        .collect();
    let fit = fit_slope(BendingTest::Cantilever, length, &clean).unwrap();
    let id = identify(BendingTest::Cantilever, length, 0.0, vec![fit]).unwrap();
    assert!((id.ei_nmm2 - EI).abs() / EI < 0.005, "EI {}", id.ei_nmm2);
}

/// Three-point bending over span L is, by symmetry, two cantilevers of L/2
/// clamped at mid-span, each carrying half the load.
#[test]
fn three_point_bending_recovers_the_thesis_stiffness_and_leaves_out_large_deflections() {
    let span = 80.0;
    let data = record(
        (0..=16).map(|k| {
            let p = 0.02 * k as f64;
            (cantilever_deflection(span / 2.0, p / 2.0), p)
        }),
        2,
    );
    let fit = fit_slope(BendingTest::ThreePoint, span, &data).unwrap();
    // Deflections beyond 4 mm (5 % of the span) are not small.
    assert!(fit.excluded > 0, "{fit:?}");
    let id = identify(BendingTest::ThreePoint, span, 0.2, vec![fit]).unwrap();
    let error = (id.ei_nmm2 - EI).abs() / EI;
    assert!(error < 3.0 * id.ei_rel_uncertainty + 0.005, "{id:?}");
    // The span's 0.2 mm alone is 0.75 % of EI.
    assert!(
        id.ei_rel_uncertainty >= 0.0075 && id.ei_rel_uncertainty < 0.02,
        "{id:?}"
    );
    // The thesis's k = 0.0671 N/mm over 80 mm.
    let thesis = SlopeFit {
        slope_n_per_mm: 0.0671,
        slope_se_n_per_mm: 0.0,
        intercept_n: 0.0,
        r_squared: 1.0,
        points: 10,
        excluded: 0,
    };
    let id = identify(BendingTest::ThreePoint, 80.0, 0.0, vec![thesis]).unwrap();
    assert!((id.ei_nmm2 - 715.7).abs() < 0.1, "{}", id.ei_nmm2);
}

#[test]
fn several_samples_give_their_scatter_as_the_uncertainty() {
    let slope = |k: f64| SlopeFit {
        slope_n_per_mm: k,
        slope_se_n_per_mm: 1e-5,
        intercept_n: 0.0,
        r_squared: 1.0,
        points: 10,
        excluded: 0,
    };
    // The thesis: 0.0671 +- 0.0023 N/mm over three samples.
    let id = identify(
        BendingTest::ThreePoint,
        80.0,
        0.0,
        vec![slope(0.0648), slope(0.0671), slope(0.0694)],
    )
    .unwrap();
    assert!(
        (id.ei_rel_uncertainty - 0.0343).abs() < 0.001,
        "{}",
        id.ei_rel_uncertainty
    );
}

#[test]
fn bad_data_says_what_is_wrong() {
    let e = fit_slope(BendingTest::ThreePoint, 80.0, &[(0.0, 0.0), (1.0, 0.1)]).unwrap_err();
    assert!(e.contains("at least 3"), "{e}");
    let falling = [(0.0, 0.3), (1.0, 0.2), (2.0, 0.1)];
    assert!(fit_slope(BendingTest::ThreePoint, 80.0, &falling)
        .unwrap_err()
        .contains("does not rise"));
    assert!(BendingTest::parse("four-point")
        .unwrap_err()
        .contains("three-point"));
    let ok = fit_slope(
        BendingTest::ThreePoint,
        80.0,
        &[(0.0, 0.0), (1.0, 0.07), (2.0, 0.134)],
    )
    .unwrap();
    assert!(identify(BendingTest::ThreePoint, -1.0, 0.0, vec![ok]).is_err());
}
