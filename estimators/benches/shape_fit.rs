//! Time per frame of the shape fit: the sample insertion's 200-point frames,
//! a 400-point, 400 mm tortuous catheter and a 400-point, 600 mm catheter
//! seen whole (the console's length budget), with stereo noise, and a frame
//! of the simulated rig's image points (370 mm inserted: slow image errors
//! that send the spline's smoothing to cross-validation), for each
//! centerline model.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use estimators::shape::{fit, CurveModel, FitOptions};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::hint::black_box;

/// 400 points 1 mm apart along x of a 3D curve with bends of 45-70 mm scale,
/// with per-axis noise 0.21 / 0.07 / 0.35 mm.
fn tortuous_frame() -> Vec<[f64; 3]> {
    noisy_frame(400, 0.88, 1)
}

/// 400 points 1.5 mm apart along x, the same bends: a 600 mm catheter.
fn long_frame() -> Vec<[f64; 3]> {
    noisy_frame(400, 1.32, 2)
}

fn noisy_frame(points: usize, step_mm: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let sigma = [0.21, 0.07, 0.35];
    let normal = Normal::new(0.0, 1.0).unwrap();
    (0..points)
        .map(|j| {
            let t = j as f64 * step_mm;
            let p = [t, 30.0 * (t / 45.0).sin(), 25.0 * (1.0 - (t / 70.0).cos())];
            [0, 1, 2].map(|k| p[k] + sigma[k] * normal.sample(&mut rng))
        })
        .collect()
}

fn sample_frame() -> (Vec<[f64; 3]>, f64) {
    let text = include_str!("../../data/sample-insertion.frames.jsonl");
    let line = text.lines().nth(60).unwrap();
    let v: serde_json::Value = serde_json::from_str(line).unwrap();
    (
        serde_json::from_value(v["points"].clone()).unwrap(),
        v["inserted_length"].as_f64().unwrap(),
    )
}

/// The last frame of the rig's 30 s lsa recording (`data/`).
fn rig_frame() -> (Vec<[f64; 3]>, f64) {
    let text = include_str!("../../data/rig-lsa-30s.frames.jsonl");
    let line = text.lines().last().unwrap();
    let v: serde_json::Value = serde_json::from_str(line).unwrap();
    (
        serde_json::from_value(v["points"].clone()).unwrap(),
        v["inserted_length"].as_f64().unwrap(),
    )
}

fn bench_fit(c: &mut Criterion) {
    let mut group = c.benchmark_group("shape_fit");
    let (sample, inserted) = sample_frame();
    let tortuous = tortuous_frame();
    let long = long_frame();
    let (rig, rig_inserted) = rig_frame();
    for (name, model) in [
        ("auto", CurveModel::Auto),
        ("bezier", CurveModel::Bezier),
        ("composite", CurveModel::Composite),
    ] {
        let options = FitOptions {
            model,
            inserted_length_mm: Some(inserted),
            ..FitOptions::default()
        };
        group.bench_with_input(
            BenchmarkId::new("sample_200pts", name),
            &sample,
            |b, points| b.iter(|| fit(black_box(points), &options).unwrap()),
        );
        let options = FitOptions {
            model,
            ..FitOptions::default()
        };
        group.bench_with_input(
            BenchmarkId::new("tortuous_400pts", name),
            &tortuous,
            |b, points| b.iter(|| fit(black_box(points), &options).unwrap()),
        );
        group.bench_with_input(
            BenchmarkId::new("long_600mm_400pts", name),
            &long,
            |b, points| b.iter(|| fit(black_box(points), &options).unwrap()),
        );
        let options = FitOptions {
            model,
            inserted_length_mm: Some(rig_inserted),
            ..FitOptions::default()
        };
        group.bench_with_input(
            BenchmarkId::new(format!("rig_lsa_{}pts", rig.len()), name),
            &rig,
            |b, points| b.iter(|| fit(black_box(points), &options).unwrap()),
        );
    }
    group.finish();
}

criterion_group!(benches, bench_fit);
criterion_main!(benches);
