//! `ifem` on shapes made by the independent shooting rod (not by its own
//! FEM), beside `balance`.

use super::*;
use crate::shape::{fit, FitOptions};
use crate::synthetic::{loaded_catheter, random_specs, LoadSpec, STEREO_NOISE_MM};

const EI: f64 = 715.7;

fn case(
    length_mm: f64,
    spec: &[LoadSpec],
    noise: Option<[f64; 3]>,
    seed: u64,
) -> (Shape, Vector3<f64>) {
    let c = loaded_catheter(length_mm, EI, spec, noise, 400, seed).unwrap();
    let truth = -c.loads.iter().map(|l| l.force_n).sum::<Vector3<f64>>();
    (fit(&c.points_mm, &FitOptions::default()).unwrap(), truth)
}

#[test]
fn the_force_indicator_peaks_at_a_concentrated_load() {
    let (shape, _) = case(100.0, &[(60.0, 0.3, 1.0), (100.0, 0.1, -2.0)], None, 0);
    let omega = force_indicator(&shape, 201);
    let peak = omega
        .iter()
        .filter(|(s, _)| *s > 0.1 && *s < 0.95)
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
        .unwrap();
    assert!((peak.0 - 0.6).abs() < 0.05, "peak at s = {}", peak.0);
}

#[test]
fn noise_free_loads_are_recovered_within_a_few_percent() {
    for spec in [
        vec![(100.0, 0.2, 0.3)],
        vec![(60.0, 0.3, 1.0), (100.0, 0.1, -2.0)],
    ] {
        let (shape, truth) = case(100.0, &spec, None, 0);
        let e = estimate(&shape, &IfemOptions::new(EI, 0.034));
        let error = (e.base_force_n - truth).norm();
        assert!(
            error < 0.05 * truth.norm().max(0.1),
            "{spec:?}: {error} N of {} N ({:?})",
            truth.norm(),
            e.contacts
        );
        assert!(e.residual_nmm.is_finite() && e.uncertainty_n.is_some());
    }
}

/// Issue 4: `ifem` within the clinical requirement (0.2 N) on the stereo-
/// noise cases `balance` and `icord` are tested on.
#[test]
fn stereo_noise_cases_stay_within_the_clinical_requirement() {
    let mut errors = Vec::new();
    for (case_index, spec) in random_specs(42, 12, 60.0).iter().enumerate() {
        let (shape, truth) = case(60.0, spec, Some(STEREO_NOISE_MM), 100 + case_index as u64);
        let e = estimate(&shape, &IfemOptions::new(EI, 0.034));
        errors.push((e.insertion_force_n - truth.norm()).abs());
    }
    let mae = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!("ifem insertion force MAE {mae:.4} N");
    assert!(mae < 0.2, "ifem MAE {mae} N");
}

#[test]
fn straight_and_unloaded_shapes_give_forces_near_zero() {
    let straight: Vec<[f64; 3]> = (0..400).map(|j| [j as f64 * 0.25, 0.0, 0.0]).collect();
    let shape = fit(&straight, &FitOptions::default()).unwrap();
    let e = estimate(&shape, &IfemOptions::new(EI, 0.034));
    assert!(
        e.insertion_force_n < 1e-3 && e.insertion_force_n.is_finite(),
        "{e:?}"
    );
    let (shape, _) = case(100.0, &[(100.0, 0.0, 0.0)], Some(STEREO_NOISE_MM), 7);
    let e = estimate(&shape, &IfemOptions::new(EI, 0.034));
    assert!(
        e.insertion_force_n.is_finite() && e.insertion_force_n < 0.05,
        "{}",
        e.insertion_force_n
    );
}
