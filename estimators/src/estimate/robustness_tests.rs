//! Robustness of `balance`, `icord` and `ifem` (issue 4), each with its
//! stated expectation, on frames from the forward rod:
//! - stiffness off by +-10 %: every force scales with EI, so the estimate
//!   scales by the same factor (within 2 %; the loci and counts may move
//!   only where a contact sits at the significance threshold);
//! - contact patches 4 mm long instead of point loads: the port force is
//!   the patches' total (their parts in the normal plane), within 10 % of
//!   it (a patch acts like a point load at its centroid on everything
//!   proximal to it);
//! - noise correlated along the curve (an AR(1) process with a 5 mm
//!   correlation length and the stereo per-axis RMS): it looks like shape,
//!   so no fit averages it away; the expectation is an error within twice
//!   the force its curvature can fake (2 EI sigma / (l^2 L), 0.23 N here)
//!   beyond the white-noise error: met by `balance` (0.13 N, its misfit
//!   weighed by the residuals' correlation along the curve); `icord`
//!   (3.2 N) and `ifem` (1.1 N) fit the noise's curvature and are reported;
//!   on long catheters seen whole it buys no phantom loads (bands below);
//! - and on points through the simulated rig's images, a long insertion
//!   (`data/rig-lsa-30s.*`): `balance` within the clinical 0.2 N.

use super::balance::{self, BalanceOptions};
use super::icord::{self, IcordOptions};
use super::ifem::{self, IfemOptions};
use super::ForceEstimate;
use crate::rod::{solve_clamped, PatchLoad, RodLoads, RodProperties};
use crate::shape::{fit, FitOptions, Shape};
use crate::synthetic::{correlated_noise, loaded_catheter, random_specs, STEREO_NOISE_MM};
use nalgebra::{Rotation3, Vector3};

const EI: f64 = 715.7;

/// Bands of the long correlated-noise frames' error, N (see
/// `noise_correlated_along_a_long_catheter_buys_no_phantom_loads`).
const MAE_BAND_N: f64 = 0.08;
const MAX_BAND_N: f64 = 0.35;

type Method = (&'static str, fn(&Shape, f64) -> ForceEstimate);

fn methods() -> [Method; 3] {
    [
        ("balance", |s, ei| {
            balance::estimate(s, &BalanceOptions::new(ei, 0.0))
        }),
        ("icord", |s, ei| {
            icord::estimate(s, &IcordOptions::new(ei, 0.0))
        }),
        ("ifem", |s, ei| {
            ifem::estimate(s, &IfemOptions::new(ei, 0.0))
        }),
    ]
}

#[test]
fn a_stiffness_off_by_ten_percent_scales_every_method_by_the_same_factor() {
    let case = loaded_catheter(
        60.0,
        EI,
        &[(35.0, 0.25, 0.5), (60.0, 0.12, -2.0)],
        None,
        400,
        0,
    )
    .unwrap();
    let shape = fit(&case.points_mm, &FitOptions::default()).unwrap();
    for (name, estimate) in methods() {
        let nominal = estimate(&shape, EI).insertion_force_n;
        for factor in [0.9, 1.1] {
            let off = estimate(&shape, EI * factor).insertion_force_n;
            let ratio = off / nominal;
            assert!(
                (ratio - factor).abs() < 0.02 * factor,
                "{name}: EI x {factor} gives x {ratio}"
            );
        }
    }
}

#[test]
fn contact_patches_are_seen_as_their_total_force() {
    let length = 60.0;
    let props = RodProperties {
        length_mm: length,
        ei_nmm2: EI,
        gj_nmm2: EI / 1.395,
    };
    // Two 4 mm patches of 0.25 N and 0.15 N, small deflection.
    let loads = RodLoads {
        patches: vec![
            PatchLoad {
                s0_mm: 33.0,
                s1_mm: 37.0,
                force_per_mm: Vector3::new(0.0, 0.25 / 4.0, 0.0),
            },
            PatchLoad {
                s0_mm: 52.0,
                s1_mm: 56.0,
                force_per_mm: Vector3::new(0.0, -0.06 / 4.0, 0.15 / 4.0),
            },
        ],
        ..RodLoads::default()
    };
    let rod = solve_clamped(&props, Vector3::zeros(), Rotation3::identity(), &loads, 600).unwrap();
    // The patches are dead loads; where the rod has turned, part of each
    // lies along it, which no normal-contact model sees: compare the parts
    // in the normal plane at each patch's centre.
    let truth: Vector3<f64> = -loads
        .patches
        .iter()
        .map(|p| {
            let s = 0.5 * (p.s0_mm + p.s1_mm);
            let k = rod.s_mm.partition_point(|x| *x < s).min(rod.s_mm.len() - 1);
            let t = rod.rotation[k] * Vector3::x();
            let f = p.total_force_n();
            f - t * t.dot(&f)
        })
        .sum::<Vector3<f64>>();
    let points: Vec<[f64; 3]> = (0..400)
        .map(|j| {
            let p = rod.position_at(length * j as f64 / 399.0);
            [p.x, p.y, p.z]
        })
        .collect();
    let shape = fit(&points, &FitOptions::default()).unwrap();
    for (name, estimate) in methods() {
        let e = estimate(&shape, EI);
        let error = (e.base_force_n - truth).norm();
        assert!(
            error < 0.1 * truth.norm(),
            "{name}: {error} N of {} N",
            truth.norm()
        );
    }
}

#[test]
fn noise_correlated_along_the_curve_stays_within_its_curvature_equivalent_force() {
    let length = 60.0;
    let mut white = [0.0; 3];
    let mut correlated = [0.0; 3];
    let cases = 8;
    for (k, spec) in random_specs(42, cases, length).iter().enumerate() {
        let clean = loaded_catheter(length, EI, spec, None, 400, 0).unwrap();
        let noisy =
            loaded_catheter(length, EI, spec, Some(STEREO_NOISE_MM), 400, 100 + k as u64).unwrap();
        let truth = clean.base_force_n().norm();
        let corr = correlated_noise(&clean.points_mm, length / 399.0, 5.0, 200 + k as u64);
        let white_shape = fit(&noisy.points_mm, &FitOptions::default()).unwrap();
        let corr_shape = fit(&corr, &FitOptions::default()).unwrap();
        for (m, (_, estimate)) in methods().iter().enumerate() {
            white[m] += (estimate(&white_shape, EI).insertion_force_n - truth).abs() / cases as f64;
            correlated[m] +=
                (estimate(&corr_shape, EI).insertion_force_n - truth).abs() / cases as f64;
        }
    }
    for (m, (name, _)) in methods().iter().enumerate() {
        eprintln!(
            "{name}: white-noise MAE {:.4} N, correlated {:.4} N",
            white[m], correlated[m]
        );
    }
    // Correlated noise of RMS sigma over a length l is a curvature of about
    // sigma / l^2 (0.24 mm / 25 mm^2 ~ 0.01 / mm): EI times that over half
    // the segment is the force it can fake, F = 2 EI sigma / (l^2 L).
    let sigma = (STEREO_NOISE_MM.iter().map(|s| s * s).sum::<f64>() / 3.0).sqrt();
    let faked = 2.0 * EI * sigma / (25.0 * length);
    eprintln!("curvature-equivalent force of the noise {faked:.3} N");
    // balance stays within twice it; icord (3.5 N) and ifem (1.3 N) do not:
    // they fit the noise's curvature with loads their model selection keeps.
    // They are reported, and must stay finite.
    for (m, (name, _)) in methods().iter().enumerate() {
        assert!(correlated[m].is_finite(), "{name}");
        if *name == "balance" {
            assert!(
                correlated[m] < 2.0 * faked + white[m],
                "{name}: correlated {} N against {faked} N",
                correlated[m]
            );
        }
    }
}

/// A long insertion through the rendered images: 12 consecutive frames of
/// the simulated rig's left-subclavian run at 30 s (`data/README.md`), 370
/// mm inserted, 7 wall contacts, a 0.74 N insertion force that is mostly
/// friction (the phantom's mu 0.28). Balance as `serve --rig` runs it
/// (friction 0.28, the pre-curved tip told, the port free) reads them at
/// 0.198 N MAE; capped at four contacts, and with friction dropped where
/// its iteration settled slowly, it read 0.59 N; with a contact per 60 mm
/// instead of 50 mm, 0.21 N. With the balance from s_min instead of 5 mm
/// past the port this window read 0.16 N, though the full runs read worse
/// that way (`docs/validation-runs.md`, `docs/validation-diagnoses.md`);
/// its largest errors are its first two frames. The reported 1-sigma
/// carries the contact model's share, and at least 10 of the 12 errors are
/// within twice it (11 are).
#[test]
fn a_long_insertion_through_the_rig_images_is_read_to_a_fifth_of_a_newton_within_its_sigma() {
    use super::session::{Session, SessionMethod};
    let frames = include_str!("../../../data/rig-lsa-30s.frames.jsonl");
    let truth = include_str!("../../../data/rig-lsa-30s.truth.jsonl");
    let catheter = crate::catheter::Catheter::builtin(crate::catheter::RUNWAY_6FR).unwrap();
    let mut session = Session::new(
        SessionMethod::Balance,
        catheter.bending_stiffness_nmm2(),
        catheter.stiffness_rel_uncertainty,
    );
    session.friction_mu = Some(0.28);
    session.tip_curve = Some(crate::catheter::TipCurve {
        length_mm: 30.0,
        angle_deg: 60.0,
    });
    let (mut errors, mut sigmas) = (Vec::new(), Vec::new());
    for (frame, truth) in frames.lines().zip(truth.lines()) {
        let frame: serde_json::Value = serde_json::from_str(frame).unwrap();
        let truth: serde_json::Value = serde_json::from_str(truth).unwrap();
        let points: Vec<[f64; 3]> = serde_json::from_value(frame["points"].clone()).unwrap();
        let inserted = frame["inserted_length"].as_f64();
        let options = FitOptions {
            inserted_length_mm: inserted,
            min_bend_radius_mm: Some(catheter.outer_diameter_mm),
            ..FitOptions::default()
        };
        let shape = fit(&points, &options).unwrap();
        let estimate = session.estimate(&shape, frame["t"].as_f64().unwrap(), None, inserted);
        assert!(estimate.insertion_force_n.is_finite());
        errors
            .push((estimate.insertion_force_n - truth["insertion_force"].as_f64().unwrap()).abs());
        sigmas.push(estimate.uncertainty_n.expect("contacts found"));
    }
    assert_eq!(errors.len(), 12);
    let mae = errors.iter().sum::<f64>() / errors.len() as f64;
    let within = errors
        .iter()
        .zip(&sigmas)
        .filter(|(e, s)| **e <= 2.0 * **s)
        .count();
    eprintln!(
        "rig lsa at 30 s: insertion force MAE {mae:.3} N ({errors:.3?}), 1-sigma {sigmas:.3?}, \
         {within} of 12 within 2 sigma"
    );
    assert!(mae < 0.2, "MAE {mae} N");
    assert!(within >= 10, "{within} of 12 errors within 2 sigma");
}

/// Long catheters seen whole (250 and 600 mm, the loads scaled by
/// (60 mm / L)^2 so they bend them as the 60 mm set's bend theirs) with the
/// stereo noise correlated over 5 mm along the curve: the noise looks like
/// shape, and weighed as if white it bought a contact per wiggle (0.13 N
/// MAE on a 0.008 N mean truth, 16 contacts, up to 0.9 N off; `bench
/// estimators`'s long rows); weighed by its lag-1 correlation, balance
/// reads them within the bands below.
#[test]
fn noise_correlated_along_a_long_catheter_buys_no_phantom_loads() {
    let mut errors = Vec::new();
    for length_mm in [250.0, 600.0] {
        let scale = (60.0_f64 / length_mm).powi(2);
        for (k, spec) in random_specs(42, 6, length_mm).into_iter().enumerate() {
            let spec: Vec<(f64, f64, f64)> = spec
                .into_iter()
                .map(|(s, f, p)| (s, f * scale, p))
                .collect();
            let seed = 42 + k as u64 + length_mm as u64;
            let clean = loaded_catheter(length_mm, EI, &spec, None, 400, seed).unwrap();
            let points = correlated_noise(&clean.points_mm, length_mm / 399.0, 5.0, seed);
            let shape = fit(&points, &FitOptions::default()).unwrap();
            let estimate = balance::estimate(&shape, &BalanceOptions::new(EI, 0.0));
            errors.push((estimate.insertion_force_n - clean.base_force_n().norm()).abs());
        }
    }
    let mae = errors.iter().sum::<f64>() / errors.len() as f64;
    let max = errors.iter().copied().fold(0.0, f64::max);
    eprintln!("long catheters, correlated noise: MAE {mae:.4} N, max {max:.4} N ({errors:.4?})");
    assert!(mae < MAE_BAND_N, "MAE {mae} N");
    assert!(max < MAX_BAND_N, "max {max} N");
}
