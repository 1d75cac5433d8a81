//! `steerable` against Table 5.1's cases, made with the forward rod.

use super::*;
use crate::estimate::balance::{estimate as balance, BalanceOptions};
use crate::rod::RodSolution;
use crate::shape::{fit, FitOptions};

fn table_5_1_case(ei: f64, force_n: f64) -> (RodSolution, Vector3<f64>) {
    crate::synthetic::steerable_section(ei, force_n).unwrap()
}

#[test]
fn lambda_matches_a_circular_arc_at_its_midpoint() {
    for phi in [0.3f64, 1.0, 2.0, -2.5, std::f64::consts::PI] {
        let (r, l) = (1.0 / phi.abs(), 1.0);
        let lam = lambda(phi);
        // Midpoint of the Bezier against the mid-arc (Eq. 90-91).
        let tip = Vector2::new(phi.sin() / phi, (1.0 - phi.cos()) / phi);
        let (c, s) = (phi.cos(), phi.sin());
        let p = [
            Vector2::zeros(),
            Vector2::new(lam * l, 0.0),
            tip - Vector2::new(c, s) * lam * l,
            tip,
        ];
        let mid = (p[0] + p[1] * 3.0 + p[2] * 3.0 + p[3]) / 8.0;
        let arc_mid = Vector2::new((phi / 2.0).sin() / phi, (1.0 - (phi / 2.0).cos()) / phi);
        assert!(
            (mid - arc_mid).norm() < 1e-12 * r.max(1.0),
            "phi {phi}: {mid} vs {arc_mid}"
        );
        assert!(
            (1.0 / 3.0..=0.4245).contains(&lam),
            "lambda {lam} for phi {phi}"
        );
    }
}

#[test]
fn a_pure_tip_moment_is_no_tip_force() {
    let (rod, _) = table_5_1_case(238.0, 0.0);
    let tip = rod.position_mm.last().unwrap();
    let e = estimate(Vector2::new(tip.x, tip.y), 40.0, 238.0, -18.0);
    // The cubic only approximates the 173 deg arc: a residual of < 1 mN.
    assert!(e.normal_force_n.abs() < 1e-3, "{e:?}");
    assert!(
        (e.bending_angle_rad - (-18.0 * 40.0 / 238.0)).abs() < 1e-6,
        "{e:?}"
    );
}

/// Table 5.1's twelve cases (EI 238, 500, 750 N*mm^2; tip forces 0, 0.1,
/// 0.2, 0.3 N after the -18 N*mm tendon moment), made with the forward rod:
/// the mean tip-force error within the 0.015 N (the thesis: 0.013
/// +- 0.010 N over the same twelve, 0.018 N over its nine loaded ones). The
/// printed errors are shown beside ours, not compared case by case: the
/// thesis's FE sections deflect differently (its reference force angles
/// are not ours), and the error is the method's own bias, growing with the
/// tip force, which bends the section away from constant curvature.
#[test]
fn table_5_1_cases_reproduce_within_15_millinewtons() {
    // Table 5.1's printed errors, N, per EI row and force.
    let printed = [
        [0.000, 0.007, 0.018, 0.022],
        [0.000, 0.011, 0.016, 0.027],
        [0.000, 0.011, 0.022, 0.025],
    ];
    let mut errors = Vec::new();
    for (row, ei) in [238.0, 500.0, 750.0].into_iter().enumerate() {
        for (col, f) in [0.0, 0.1, 0.2, 0.3].into_iter().enumerate() {
            let (rod, truth) = table_5_1_case(ei, f);
            let tip = rod.position_mm.last().unwrap();
            let e = estimate(Vector2::new(tip.x, tip.y), 40.0, ei, -18.0);
            let error = (Vector2::new(truth.x, truth.y) - e.tip_force_n).norm();
            eprintln!("EI {ei}, {f} N: estimate {:.3} N at {:.1} deg (truth {:.1} deg), error {error:.4} N (printed {:.3}), lambda {:.3}", e.tip_force_n.norm(), e.tip_force_n.y.atan2(e.tip_force_n.x).to_degrees(), truth.y.atan2(truth.x).to_degrees(), printed[row][col], e.lambda);
            errors.push(error);
        }
    }
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!(
        "steerable mean tip-force error {mean:.4} N over {} cases (thesis: 0.013 N)",
        errors.len()
    );
    assert!(mean < 0.015, "mean error {mean} N");
}

#[test]
fn balance_with_the_exact_tip_moment_sees_the_whole_shape() {
    // The same cases, noise-free points of the whole section, with the tip
    // moment known: balance should beat steerable's constant-curvature fit.
    let mut errors = Vec::new();
    for ei in [238.0, 500.0, 750.0] {
        for f in [0.1, 0.2, 0.3] {
            let (rod, truth) = table_5_1_case(ei, f);
            let points: Vec<[f64; 3]> = (0..400)
                .map(|j| rod.position_at(40.0 * j as f64 / 399.0).into())
                .collect();
            let shape = fit(&points, &FitOptions::default()).unwrap();
            let mut options = BalanceOptions::new(ei, 0.0);
            options.tip_moment_nmm = Some(Vector3::new(0.0, 0.0, -18.0));
            let e = balance(&shape, &options);
            errors.push((e.tip_force_n - truth).norm());
        }
    }
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!("balance on Table 5.1 cases: mean tip-force error {mean:.4} N");
    assert!(mean < 0.003, "mean error {mean} N");
}
