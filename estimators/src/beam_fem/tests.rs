//! The beam FEM alone, before it is inverted: its element gradient against
//! the energy, closed-form large deflection, and the independent shooting
//! solver in 3D.

use super::*;
use crate::rod::{solve_clamped, PointLoad, RodLoads, RodProperties};

const EI: f64 = 715.7;

fn cantilever(length: f64, loads: &BeamLoads) -> BeamSolution {
    let model = BeamModel::new(length, EI);
    solve(
        &model,
        Vector3::zeros(),
        &Matrix3::identity(),
        loads,
        20,
        None,
    )
    .unwrap()
}

#[test]
fn the_element_gradient_is_the_energys() {
    let model = BeamModel::new(100.0, EI);
    let ra = exp_so3(&Vector3::new(0.1, -0.2, 0.3));
    let rb = exp_so3(&Vector3::new(0.12, -0.15, 0.33));
    let el = Element {
        model: &model,
        xa: Vector3::new(0.1, 0.2, -0.1),
        xb: Vector3::new(0.1, 0.2, -0.1) + ra * Vector3::new(1.003, 0.01, -0.004),
        ra,
        rb,
    };
    let g = el.gradient();
    let h = 1e-6;
    for node in 0..4 {
        for c in 0..3 {
            let mut d = Vector3::zeros();
            d[c] = h;
            let energy = |sign: f64| {
                let mut e = Element {
                    model: &model,
                    ..el
                };
                match node {
                    0 => e.xa += d * sign,
                    1 => e.ra = exp_so3(&(d * sign)) * e.ra,
                    2 => e.xb += d * sign,
                    _ => e.rb = exp_so3(&(d * sign)) * e.rb,
                }
                e.energy()
            };
            let fd = (energy(1.0) - energy(-1.0)) / (2.0 * h);
            assert!(
                (fd - g[node][c]).abs() < 1e-5 * (1.0 + fd.abs()),
                "node {node} comp {c}: analytic {} against {fd}",
                g[node][c]
            );
        }
    }
}

#[test]
fn the_element_tangent_is_the_gradients_derivative() {
    // A strongly bent, stretched and twisted element: the analytic columns
    // (displacements) and the differenced ones (rotations) against central
    // differences of the gradient along every DOF.
    let model = BeamModel::new(100.0, EI);
    let ra = exp_so3(&Vector3::new(0.4, -0.7, 0.2));
    let rb = ra * exp_so3(&Vector3::new(0.05, 0.3, -0.25));
    let el = Element {
        model: &model,
        xa: Vector3::new(1.0, -2.0, 0.5),
        xb: Vector3::new(1.0, -2.0, 0.5) + ra * Vector3::new(1.01, 0.02, -0.015),
        ra,
        rb,
    };
    let k = el.gradient_derivative();
    for j in 0..12 {
        let (node, kind, c) = (j / 6, (j / 3) % 2, j % 3);
        let h = 1e-6;
        let g = |sign: f64| {
            let mut e = el;
            let mut d = Vector3::zeros();
            d[c] = sign * h;
            match (node, kind) {
                (0, 0) => e.xa += d,
                (0, _) => e.ra = exp_so3(&d) * e.ra,
                (_, 0) => e.xb += d,
                _ => e.rb = exp_so3(&d) * e.rb,
            }
            e.gradient()
        };
        let (plus, minus) = (g(1.0), g(-1.0));
        for i in 0..12 {
            let fd = (plus[i / 3][i % 3] - minus[i / 3][i % 3]) / (2.0 * h);
            assert!(
                (fd - k[j][i]).abs() < 1e-5 * (1.0 + fd.abs()),
                "column {j} row {i}: {} against {fd}",
                k[j][i]
            );
        }
    }
}

#[test]
fn a_tip_moment_bends_an_exact_circular_arc() {
    let length = 100.0;
    for angle in [1.0, std::f64::consts::FRAC_PI_2 * 1.5] {
        let m = EI * angle / length;
        let sol = cantilever(
            length,
            &BeamLoads {
                tip_moment_nmm: Vector3::new(0.0, 0.0, m),
                ..BeamLoads::default()
            },
        );
        let radius = EI / m;
        let exact = Vector3::new(radius * angle.sin(), radius * (1.0 - angle.cos()), 0.0);
        let tip = sol.position_mm.last().unwrap();
        assert!(
            (tip - exact).norm() < 1e-3 * length,
            "{angle} rad: tip {tip:?} against {exact:?}"
        );
    }
}

/// Bisshopp and Drucker (1945): a cantilever under a dead transverse tip
/// load with PL^2/EI = 1 deflects 0.3017 L.
#[test]
fn a_tip_load_deflects_as_bisshopp_and_drucker() {
    let length = 100.0;
    let p = EI / (length * length);
    let sol = cantilever(
        length,
        &BeamLoads {
            tip_force_n: Vector3::new(0.0, p, 0.0),
            ..BeamLoads::default()
        },
    );
    let tip = sol.position_mm.last().unwrap();
    assert!((tip.y / length - 0.3017).abs() < 1e-3, "{}", tip.y / length);
    assert!(sol.residual < 1e-6, "{}", sol.residual);
}

/// Out-of-plane loads and a twisting moment: the FEM against the shooting
/// solver, a different discretisation of the same Kirchhoff rod.
#[test]
fn three_dimensional_loads_agree_with_the_shooting_solver() {
    let length = 80.0;
    let point = (40.0, Vector3::new(0.0, 0.0, -0.2));
    let tip_force = Vector3::new(-0.05, 0.15, 0.05);
    let tip_moment = Vector3::new(3.0, -2.0, 8.0);
    let fem = cantilever(
        length,
        &BeamLoads {
            points: vec![point],
            tip_force_n: tip_force,
            tip_moment_nmm: tip_moment,
        },
    );
    let props = RodProperties {
        length_mm: length,
        ei_nmm2: EI,
        gj_nmm2: EI / 1.395,
    };
    let rod = solve_clamped(
        &props,
        Vector3::zeros(),
        Rotation3::identity(),
        &RodLoads {
            points: vec![PointLoad {
                s_mm: point.0,
                force_n: point.1,
            }],
            patches: Vec::new(),
            tip_force_n: tip_force,
            tip_moment_nmm: tip_moment,
        },
        800,
    )
    .unwrap();
    let model = BeamModel::new(length, EI);
    let l0 = length / model.elements as f64;
    let mut worst: f64 = 0.0;
    for (i, x) in fem.position_mm.iter().enumerate() {
        worst = worst.max((x - rod.position_at(i as f64 * l0)).norm());
    }
    let tip = fem.position_mm.last().unwrap();
    assert!(
        tip.z.abs() > 5.0,
        "the loads do bend it out of plane: {tip:?}"
    );
    assert!(worst < 2e-3 * length, "largest gap {worst} mm");
}

#[test]
fn sensitivities_predict_a_small_load_change() {
    let length = 60.0;
    let base = BeamLoads {
        points: vec![(30.0, Vector3::new(0.0, 0.2, 0.0))],
        ..BeamLoads::default()
    };
    let model = BeamModel::new(length, EI);
    let sol = solve_with_tangent(
        &model,
        Vector3::zeros(),
        &Matrix3::identity(),
        &base,
        20,
        None,
    )
    .unwrap();
    let mut pattern = vec![Vector3::zeros(); model.elements + 1];
    pattern[50] = Vector3::new(0.0, 0.0, 1.0);
    let sens = sol.position_sensitivity(&pattern).unwrap();
    let df = 1e-3;
    let mut moved = base.clone();
    moved.points.push((30.0, Vector3::new(0.0, 0.0, df)));
    let again = solve(
        &model,
        Vector3::zeros(),
        &Matrix3::identity(),
        &moved,
        1,
        Some(&sol),
    )
    .unwrap();
    let predicted = sol.position_mm[100] + sens[100] * df;
    assert!((again.position_mm[100] - predicted).norm() < 1e-3 * sens[100].norm() * df + 1e-9);
}
