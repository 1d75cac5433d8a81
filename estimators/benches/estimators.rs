//! Latency of the force estimators per frame, on 400-point frames of a loaded 60 mm RunWay 6Fr from the forward
//! rod with stereo noise (and pushed against kinetic friction, the friction
//! modelled), and on the sample insertion's frames.

use criterion::{criterion_group, criterion_main, Criterion};
use estimators::estimate::balance::{estimate, BalanceOptions};
use estimators::shape::{fit, FitOptions};
use std::hint::black_box;

fn loaded_frame() -> Vec<[f64; 3]> {
    let spec = [(35.0, 0.2, 0.3), (60.0, 0.1, -2.0)];
    estimators::synthetic::loaded_catheter(
        60.0,
        715.7,
        &spec,
        Some(estimators::synthetic::STEREO_NOISE_MM),
        400,
        3,
    )
    .unwrap()
    .points_mm
}

fn bench(c: &mut Criterion) {
    let options = BalanceOptions::new(715.7, 0.034);
    let shape = fit(&loaded_frame(), &FitOptions::default()).unwrap();
    c.bench_function("balance/loaded_400pts", |b| {
        b.iter(|| estimate(black_box(&shape), &options))
    });
    let icord_options = estimators::estimate::icord::IcordOptions::new(715.7, 0.034);
    c.bench_function("icord/loaded_400pts", |b| {
        b.iter(|| estimators::estimate::icord::estimate(black_box(&shape), &icord_options))
    });
    let ifem_options = estimators::estimate::ifem::IfemOptions::new(715.7, 0.034);
    c.bench_function("ifem/loaded_400pts", |b| {
        b.iter(|| estimators::estimate::ifem::estimate(black_box(&shape), &ifem_options))
    });
    // With kinetic friction (mu 0.3) from the frame before: a pushed frame.
    let pushed = estimators::synthetic::pushed_catheter(
        60.0,
        715.7,
        &[(35.0, 0.2, 0.3), (60.0, 0.1, -2.0)],
        0.3,
        1.0,
        Some(estimators::synthetic::STEREO_NOISE_MM),
        400,
        3,
    )
    .unwrap();
    let before = fit(&pushed.previous_points_mm, &FitOptions::default()).unwrap();
    let now = fit(&pushed.current_points_mm, &FitOptions::default()).unwrap();
    let friction =
        estimators::estimate::friction::Friction::from_frames(0.3, &before, &now, 0.05, Some(1.0));
    let with_friction = BalanceOptions {
        friction: friction.clone(),
        ..options.clone()
    };
    c.bench_function("balance/pushed_400pts_friction", |b| {
        b.iter(|| estimate(black_box(&now), &with_friction))
    });
    let icord_friction = estimators::estimate::icord::IcordOptions {
        friction: friction.clone(),
        ..icord_options.clone()
    };
    c.bench_function("icord/pushed_400pts_friction", |b| {
        b.iter(|| estimators::estimate::icord::estimate(black_box(&now), &icord_friction))
    });
    let ifem_friction = estimators::estimate::ifem::IfemOptions {
        friction,
        ..ifem_options.clone()
    };
    c.bench_function("ifem/pushed_400pts_friction", |b| {
        b.iter(|| estimators::estimate::ifem::estimate(black_box(&now), &ifem_friction))
    });
    let text = include_str!("../../data/sample-insertion.frames.jsonl");
    let v: serde_json::Value = serde_json::from_str(text.lines().nth(45).unwrap()).unwrap();
    let points: Vec<[f64; 3]> = serde_json::from_value(v["points"].clone()).unwrap();
    let shape = fit(&points, &FitOptions::default()).unwrap();
    c.bench_function("balance/sample_200pts", |b| {
        b.iter(|| estimate(black_box(&shape), &options))
    });
    // Steerable: tip position only (Table 5.1's 40 mm section, EI 238).
    let tip = nalgebra::Vector2::new(12.0, -20.0);
    c.bench_function("steerable/tip_position", |b| {
        b.iter(|| estimators::estimate::steerable::estimate(black_box(tip), 40.0, 238.0, -18.0))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
