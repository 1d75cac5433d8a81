//! The forward rod against closed-form elastica and independent references.

use super::*;
use crate::shape::quadrature::{composite, gauss_legendre};

const EI: f64 = 715.7;

fn props(length_mm: f64) -> RodProperties {
    RodProperties {
        length_mm,
        ei_nmm2: EI,
        gj_nmm2: EI / 1.395,
    }
}

fn solve(length_mm: f64, loads: &RodLoads) -> RodSolution {
    solve_clamped(
        &props(length_mm),
        Vector3::zeros(),
        Rotation3::identity(),
        loads,
        400,
    )
    .unwrap()
}

#[test]
fn a_tip_moment_bends_the_rod_into_an_exact_circular_arc() {
    let length = 100.0;
    let kappa = 2.0 / length; // 115 deg of bending
    let loads = RodLoads {
        tip_moment_nmm: Vector3::new(0.0, 0.0, EI * kappa),
        ..RodLoads::default()
    };
    let rod = solve(length, &loads);
    for (s, p) in rod.s_mm.iter().zip(&rod.position_mm) {
        let expected = Vector3::new(
            (kappa * s).sin() / kappa,
            (1.0 - (kappa * s).cos()) / kappa,
            0.0,
        );
        assert!(
            (p - expected).norm() < 1e-6 * length,
            "s = {s}: {p} vs {expected}"
        );
    }
    assert!(rod.base_force_n().norm() < 1e-12);
}

/// Large-deflection cantilever under a dead tip load P perpendicular to the
/// clamped tangent (the elastica): with theta the tangent angle and theta_L
/// its value at the tip, EI theta' = P (x_L - x) gives
///   L sqrt(2P/EI) = int_0^{theta_L} dtheta / sqrt(sin theta_L - sin theta),
///   x_L = sqrt(2 EI sin theta_L / P),
///   y_L = sqrt(EI / 2P) int_0^{theta_L} sin theta dtheta / sqrt(sin theta_L - sin theta),
/// evaluated with t^2 = sin theta_L - sin theta (a smooth integrand).
fn elastica_tip(length: f64, p: f64) -> (f64, f64, f64) {
    let rule = gauss_legendre(10);
    let integral = |theta_l: f64, f: &dyn Fn(f64) -> f64| {
        let sl = theta_l.sin();
        composite(
            &|t: f64| {
                let sin_theta = sl - t * t;
                2.0 * f(sin_theta) / (1.0 - sin_theta * sin_theta).sqrt()
            },
            0.0,
            sl.sqrt(),
            200,
            &rule,
        )
    };
    let target = length * (2.0 * p / EI).sqrt();
    let (mut lo, mut hi) = (1e-9, 1.5);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if integral(mid, &|_| 1.0) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let theta_l = 0.5 * (lo + hi);
    let x = (2.0 * EI * theta_l.sin() / p).sqrt();
    let y = (EI / (2.0 * p)).sqrt() * integral(theta_l, &|s| s);
    (x, y, theta_l)
}

#[test]
fn a_large_tip_load_matches_the_elastica() {
    let length = 80.0;
    for alpha in [0.5, 2.0, 5.0] {
        let p = alpha * EI / (length * length);
        let rod = solve(
            length,
            &RodLoads {
                tip_force_n: Vector3::new(0.0, p, 0.0),
                ..RodLoads::default()
            },
        );
        let (x, y, theta_l) = elastica_tip(length, p);
        let tip = rod.position_mm.last().unwrap();
        assert!(
            (tip.x - x).abs() < 1e-5 * length && (tip.y - y).abs() < 1e-5 * length,
            "alpha {alpha}: {tip} vs ({x}, {y})"
        );
        let d1 = rod.rotation.last().unwrap() * Vector3::x();
        assert!((d1.y.atan2(d1.x) - theta_l).abs() < 1e-6, "tip angle");
        assert!(tip.z.abs() < 1e-12);
    }
    // Small loads: Euler-Bernoulli, P L^3 / (3 EI).
    let p = 1e-4;
    let rod = solve(
        length,
        &RodLoads {
            tip_force_n: Vector3::new(0.0, p, 0.0),
            ..RodLoads::default()
        },
    );
    let expected = p * length.powi(3) / (3.0 * EI);
    assert!((rod.position_mm.last().unwrap().y / expected - 1.0).abs() < 1e-4);
}

#[test]
fn three_dimensional_loads_satisfy_the_moment_balance_along_the_rod() {
    let length = 120.0;
    let loads = RodLoads {
        points: vec![
            PointLoad {
                s_mm: 40.0,
                force_n: Vector3::new(0.0, 0.3, -0.1),
            },
            PointLoad {
                s_mm: 85.0,
                force_n: Vector3::new(0.02, -0.15, 0.25),
            },
        ],
        patches: vec![PatchLoad {
            s0_mm: 95.0,
            s1_mm: 105.0,
            force_per_mm: Vector3::new(0.0, 0.01, 0.01),
        }],
        tip_force_n: Vector3::new(-0.05, 0.1, 0.05),
        tip_moment_nmm: Vector3::new(2.0, 0.0, -3.0),
    };
    let rod = solve(length, &loads);
    assert!(
        rod.shooting_residual_nmm < 1e-6,
        "{}",
        rod.shooting_residual_nmm
    );
    let total = loads.points.iter().map(|p| p.force_n).sum::<Vector3<f64>>()
        + loads.patches[0].total_force_n()
        + loads.tip_force_n;
    assert!((rod.base_force_n() + total).norm() < 1e-12);
    // m(s) = M_tip + sum over distal loads of (r_i - r(s)) x F_i.
    let tip = *rod.position_mm.last().unwrap();
    for (k, &s) in rod.s_mm.iter().enumerate().step_by(20) {
        let r = rod.position_mm[k];
        let mut expected = loads.tip_moment_nmm + (tip - r).cross(&loads.tip_force_n);
        for p in loads.points.iter().filter(|p| p.s_mm > s) {
            expected += (rod.position_at(p.s_mm) - r).cross(&p.force_n);
        }
        // The patch as 200 sub-loads.
        let patch = &loads.patches[0];
        for j in 0..200 {
            let sj = patch.s0_mm + (j as f64 + 0.5) * (patch.s1_mm - patch.s0_mm) / 200.0;
            if sj > s {
                expected += (rod.position_at(sj) - r).cross(&(patch.total_force_n() / 200.0));
            }
        }
        assert!(
            (rod.moment_nmm[k] - expected).norm() < 1e-3 * expected.norm().max(1.0),
            "s = {s}: {} vs {expected}",
            rod.moment_nmm[k]
        );
    }
}

#[test]
fn a_narrowing_patch_converges_to_the_point_load() {
    let length = 80.0;
    let point = solve(
        length,
        &RodLoads {
            points: vec![PointLoad {
                s_mm: 60.0,
                force_n: Vector3::new(0.0, 0.4, 0.0),
            }],
            ..RodLoads::default()
        },
    );
    let mut previous = f64::INFINITY;
    for width in [8.0, 2.0, 0.5] {
        let patch = PatchLoad {
            s0_mm: 60.0 - width / 2.0,
            s1_mm: 60.0 + width / 2.0,
            force_per_mm: Vector3::new(0.0, 0.4 / width, 0.0),
        };
        let rod = solve(
            length,
            &RodLoads {
                patches: vec![patch],
                ..RodLoads::default()
            },
        );
        let gap = (rod.position_mm.last().unwrap() - point.position_mm.last().unwrap()).norm();
        assert!(gap < previous, "width {width}: {gap} mm");
        previous = gap;
    }
    assert!(previous < 1e-3, "{previous} mm");
}

#[test]
fn the_sample_insertion_ground_truth_reproduces_its_points() {
    // The shared sample was made by another Kirchhoff solver under point
    // loads; its recorded loads, solved here, must land on its points to
    // within their stated noise (0.21 / 0.07 / 0.35 mm per axis).
    let frames = include_str!("../../../data/sample-insertion.frames.jsonl");
    let truth = include_str!("../../../data/sample-insertion.truth.jsonl");
    let noise_3d = (0.21f64.powi(2) + 0.07f64.powi(2) + 0.35f64.powi(2)).sqrt();
    for (frame, truth) in frames.lines().zip(truth.lines()).step_by(10) {
        let frame: serde_json::Value = serde_json::from_str(frame).unwrap();
        let truth: serde_json::Value = serde_json::from_str(truth).unwrap();
        let length = frame["inserted_length"].as_f64().unwrap();
        let points = truth["contacts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| PointLoad {
                s_mm: c["s"].as_f64().unwrap() * length,
                force_n: Vector3::from_iterator(
                    c["force"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap()),
                ),
            })
            .collect();
        let rod = solve(
            length,
            &RodLoads {
                points,
                ..RodLoads::default()
            },
        );
        let observed: Vec<[f64; 3]> = serde_json::from_value(frame["points"].clone()).unwrap();
        let m = observed.len();
        let rms = (observed
            .iter()
            .enumerate()
            .map(|(j, p)| {
                (rod.position_at(length * j as f64 / (m - 1) as f64) - Vector3::from(*p))
                    .norm_squared()
            })
            .sum::<f64>()
            / m as f64)
            .sqrt();
        assert!(
            rms < 1.2 * noise_3d,
            "t = {}: {rms} mm RMS vs noise {noise_3d} mm",
            frame["t"]
        );
    }
}

/// A pre-curved distal segment: unloaded, the rod is straight to the onset
/// and a circular arc of the rest curvature beyond (exactly); a tip moment
/// of EI u0 the other way straightens the segment and bends the straight
/// part by as much (the moment is the elastic one, K (u - u0)).
#[test]
fn a_rest_curvature_bends_the_unloaded_rod_into_its_rest_arc() {
    let length = 60.0;
    let onset = 30.0;
    let kappa = (60f64).to_radians() / 30.0;
    let rest = RestCurvature {
        from_s_mm: onset,
        u0_per_mm: Vector3::new(0.0, 0.0, kappa),
    };
    let solve_with = |loads: &RodLoads| {
        solve_clamped_from(
            &props(length),
            Vector3::zeros(),
            Rotation3::identity(),
            loads,
            200,
            None,
            Some(&rest),
        )
        .unwrap()
    };
    let rod = solve_with(&RodLoads::default());
    for (s, p) in rod.s_mm.iter().zip(&rod.position_mm) {
        let expected = if *s <= onset {
            Vector3::new(*s, 0.0, 0.0)
        } else {
            let phi = kappa * (s - onset);
            Vector3::new(onset + phi.sin() / kappa, (1.0 - phi.cos()) / kappa, 0.0)
        };
        assert!(
            (p - expected).norm() < 1e-9 * length,
            "s = {s}: {p} vs {expected}"
        );
    }
    assert!(rod.moment_nmm.iter().all(|m| m.norm() < 1e-9));
    let straightened = solve_with(&RodLoads {
        tip_moment_nmm: Vector3::new(0.0, 0.0, -EI * kappa),
        ..RodLoads::default()
    });
    let tip = straightened.position_mm.last().unwrap();
    let phi = kappa * onset;
    let at_onset = Vector3::new(phi.sin() / kappa, -(1.0 - phi.cos()) / kappa, 0.0);
    let expected = at_onset + Vector3::new(phi.cos(), -phi.sin(), 0.0) * (length - onset);
    assert!(
        (tip - expected).norm() < 1e-6 * length,
        "{tip} vs {expected}"
    );
}
