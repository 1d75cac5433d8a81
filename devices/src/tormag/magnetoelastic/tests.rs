use super::*;

#[test]
fn the_field_law_reproduces_table_7_4() {
    for (s, a) in TABLE_SEPARATIONS_MM.iter().zip(TABLE_7_4_A_MTMM) {
        let rel = (field_a_mtmm(*s) - a).abs() / a;
        assert!(
            rel < 0.005,
            "a({s}) = {} against {a} mT*mm",
            field_a_mtmm(*s)
        );
    }
    // Sec. 7.2.5: b_Z is 19.5 mT at 45 mm and 1.22 mT at 95 mm.
    assert!((field_z_mt(45.0) - 19.72).abs() < 1e-9);
    assert!((field_z_mt(95.0) - 1.22).abs() < 1e-9);
}

/// An independent solution of the same boundary-value problem: second-order
/// finite differences of the radial equilibrium written in the stresses,
/// d sigma_RR/dR + (sigma_RR - sigma_ThTh)/R + f_R = 0, with u = 0 at both
/// radii, solved as a tridiagonal system.
fn finite_difference_displacement(ring: &Ring, n: usize) -> (Vec<f64>, Vec<f64>) {
    let ri = INNER_RADIUS_MM * 1e-3;
    let ro = OUTER_RADIUS_MM * 1e-3;
    let h = (ro - ri) / n as f64;
    let r: Vec<f64> = (0..=n).map(|i| ri + i as f64 * h).collect();
    let g = ring.g0_pa;
    // 4 G (u'' + u'/R - u/R^2) = -f
    let m = n - 1;
    let (mut lower, mut diag, mut upper, mut rhs) =
        (vec![0.0; m], vec![0.0; m], vec![0.0; m], vec![0.0; m]);
    for k in 0..m {
        let x = r[k + 1];
        lower[k] = 4.0 * g * (1.0 / (h * h) - 1.0 / (2.0 * h * x));
        diag[k] = 4.0 * g * (-2.0 / (h * h) - 1.0 / (x * x));
        upper[k] = 4.0 * g * (1.0 / (h * h) + 1.0 / (2.0 * h * x));
        rhs[k] = -ring.body_force_n_m3(x);
    }
    // Thomas algorithm.
    for k in 1..m {
        let w = lower[k] / diag[k - 1];
        diag[k] -= w * upper[k - 1];
        rhs[k] -= w * rhs[k - 1];
    }
    let mut u = vec![0.0; n + 1];
    u[m] = rhs[m - 1] / diag[m - 1];
    for k in (0..m - 1).rev() {
        u[k + 1] = (rhs[k] - upper[k] * u[k + 2]) / diag[k];
    }
    (r, u)
}

#[test]
fn the_closed_form_ring_matches_a_finite_difference_solution() {
    let ring = Ring::new(Mre::Mre10, 2.0, field_a_mtmm(45.0));
    let (r, u) = finite_difference_displacement(&ring, 4000);
    let worst = r
        .iter()
        .zip(&u)
        .map(|(x, v)| (ring.displacement_m(*x) - v).abs())
        .fold(0.0, f64::max);
    let scale = u.iter().map(|v| v.abs()).fold(0.0, f64::max);
    assert!(scale > 1e-5, "the ring barely moves: {scale} m");
    assert!(
        worst < 1e-5 * scale,
        "closed form off by {worst} m of {scale} m"
    );
    // Contact stress from the discrete solution's one-sided gradient.
    let h = r[1] - r[0];
    let du = (-3.0 * u[0] + 4.0 * u[1] - u[2]) / (2.0 * h);
    let sigma_fd = 4.0 * ring.g0_pa * du;
    let (sigma, _) = ring.stress_pa(r[0]);
    assert!(sigma < 0.0, "the shaft is pressed, not pulled: {sigma} Pa");
    assert!(
        (sigma_fd - sigma).abs() < 1e-4 * sigma.abs(),
        "{sigma_fd} against {sigma} Pa"
    );
}

#[test]
fn the_closed_form_ring_is_in_radial_equilibrium() {
    let ring = Ring::new(Mre::Mre40, 3.0, field_a_mtmm(60.0));
    let h = 1e-7;
    for r_mm in [4.5, 6.0, 8.0, 10.5] {
        let r = r_mm * 1e-3;
        let (srr_p, _) = ring.stress_pa(r + h);
        let (srr_m, _) = ring.stress_pa(r - h);
        let (srr, stt) = ring.stress_pa(r);
        let residual = (srr_p - srr_m) / (2.0 * h) + (srr - stt) / r + ring.body_force_n_m3(r);
        let scale = ring.body_force_n_m3(r).abs();
        assert!(
            residual.abs() < 1e-5 * scale,
            "R = {r_mm} mm: residual {residual} N/m^3"
        );
    }
    assert!(ring.displacement_m(OUTER_RADIUS_MM * 1e-3).abs() < 1e-15);
    assert!(ring.displacement_m(INNER_RADIUS_MM * 1e-3).abs() < 1e-15);
}

#[test]
fn the_fit_to_table_7_6_is_physical_and_follows_the_upper_range() {
    let fit = fit_table_7_6();
    let p = fit.parameters;
    // Silicone rubber on steel: dynamic friction about 0.3-1.
    assert!((0.2..1.0).contains(&p.mu_d), "mu_d = {}", p.mu_d);
    for mre in Mre::ALL {
        let mu_r = p.relative_permeability(mre);
        assert!((1.1..5.0).contains(&mu_r), "{}: mu_r = {mu_r}", mre.name());
    }
    // Where the torque is large (s <= 75 mm) the model is within 10 %.
    for (mre, s, measured, model) in &fit.points {
        if *s <= 75.0 {
            let rel = (model - measured).abs() / measured;
            assert!(
                rel < 0.10,
                "{} at {s} mm: {model} against {measured} mNm",
                mre.name()
            );
        }
    }
    // The finding the docs state: a contact stress quadratic in a field that
    // falls as s^-1.3 falls 7x over 45-95 mm where Table 7.6 falls about
    // 19x, so the model over-predicts at 95 mm for every MRE.
    for mre in Mre::ALL {
        let at_95 = ring_state(mre, 95.0, &p).unwrap().torque_mnm;
        assert!(at_95 > mre.table_7_6_mnm()[5].0, "{}", mre.name());
    }
    assert!(fit.rms_mnm < 6.0, "rms {} mNm", fit.rms_mnm);
}

#[test]
fn the_torque_falls_with_separation_and_rises_with_filler() {
    let p = fit_table_7_6().parameters;
    for mre in Mre::ALL {
        let mut last = f64::INFINITY;
        for s in (45..=95).step_by(5) {
            let t = ring_state(mre, s as f64, &p).unwrap().torque_mnm;
            assert!(t < last && t > 0.0, "{} at {s} mm: {t} mNm", mre.name());
            last = t;
        }
    }
    for s in TABLE_SEPARATIONS_MM {
        let t: Vec<f64> = Mre::ALL
            .iter()
            .map(|m| ring_state(*m, s, &p).unwrap().torque_mnm)
            .collect();
        assert!(t[0] < t[1] && t[1] < t[2], "at {s} mm: {t:?}");
    }
}

/// Table 7.5's displacements were not used in the fit: they check it.
#[test]
fn the_displacements_match_table_7_5_within_the_measurement() {
    let p = fit_table_7_6().parameters;
    let mut errors = Vec::new();
    for mre in Mre::ALL {
        let state = ring_state(mre, 45.0, &p).unwrap();
        for (r, measured) in TABLE_7_5_MARKER_RADII_MM
            .iter()
            .zip(mre.table_7_5_measured_mm())
        {
            let model = if *r < 7.0 {
                state.displacement_6mm_mm
            } else {
                state.displacement_9mm_mm
            };
            assert!(model < 0.0, "markers move toward the shaft");
            errors.push((model - measured).abs());
        }
    }
    let mae = errors.iter().sum::<f64>() / errors.len() as f64;
    assert!(mae < 0.03, "marker displacement MAE {mae} mm");
}

#[test]
fn bad_input_names_the_field_and_the_choices() {
    let p = fit_table_7_6().parameters;
    let e = ring_state(Mre::Mre40, 30.0, &p).unwrap_err();
    assert!(e.contains("--separation") && e.contains("45"), "{e}");
    assert!(ring_state(Mre::Mre40, f64::NAN, &p).is_err());
    let e = Mre::parse("mre30").unwrap_err();
    assert!(e.contains("mre10") && e.contains("mre40"), "{e}");
    assert_eq!(Mre::parse("MRE-20").unwrap(), Mre::Mre20);
}
