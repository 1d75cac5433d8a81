//! Time per stage for one 1920x1080 stereo pair of a 160 mm catheter
//! (rendered once): segmentation of each view, epipolar correspondence and
//! OpenCV triangulation of 400 points, and the shape fit of those points.
//! The budget for all three together is 8 ms on one core.

use criterion::{criterion_group, criterion_main, Criterion};
use opencv::prelude::*;
use sim::render::{add_noise, background, catheter_image, SceneStyle};
use std::hint::black_box;
use vision::camera::PinholeCamera;
use vision::segment::{segment, SegmentationParams};
use vision::triangulate::{correspond, triangulate_pinhole, Correspondence};

/// One camera's view: image, catheter-free reference, port pixel.
type View = (Mat, Mat, [f64; 2]);

fn scene() -> ((PinholeCamera, PinholeCamera), Vec<View>) {
    let (left, right) = sim::stereo_bench::cameras();
    let curve = sim::stereo_bench::catheter_curve(2000);
    let style = SceneStyle::default();
    let views = [&left, &right]
        .iter()
        .enumerate()
        .map(|(k, camera)| {
            let reference = background(camera, &style, k as u64).unwrap();
            let mut empty = reference.try_clone().unwrap();
            add_noise(&mut empty, style.noise_gray, 10 + k as u64).unwrap();
            let image =
                catheter_image(camera, &reference, &curve, 2.14, &style, 20 + k as u64).unwrap();
            let port = camera.project(&curve[0]).unwrap().0;
            (image, empty, [port.x, port.y])
        })
        .collect();
    ((left, right), views)
}

fn bench_stages(c: &mut Criterion) {
    // The budget is for one core.
    opencv::core::set_num_threads(1).unwrap();
    let ((left, right), views) = scene();
    let params = SegmentationParams::default();
    let mut group = c.benchmark_group("stereo_frame_1080p");
    group.sample_size(30);
    group.bench_function("segmentation_per_view", |b| {
        b.iter(|| segment(black_box(&views[0].0), &views[0].1, views[0].2, &params).unwrap())
    });
    // Live sequences track the catheter's region (steady state: the region
    // found on the previous, here identical, frame).
    let mut tracker = vision::segment::Tracker::new();
    tracker
        .segment(&views[0].0, &views[0].1, views[0].2, &params)
        .unwrap();
    group.bench_function("segmentation_per_view_tracked", |b| {
        b.iter(|| {
            tracker
                .segment(black_box(&views[0].0), &views[0].1, views[0].2, &params)
                .unwrap()
        })
    });
    let paths: Vec<Vec<[f64; 2]>> = views
        .iter()
        .map(|(i, r, p)| segment(i, r, *p, &params).unwrap().path_px)
        .collect();
    group.bench_function("correspond_triangulate_400pts", |b| {
        b.iter(|| {
            let pairs = correspond(
                black_box(&paths[0]),
                &paths[1],
                Correspondence::Epipolar,
                Some((&left, &right)),
                400,
            );
            triangulate_pinhole(&left, &right, &pairs).unwrap()
        })
    });
    let pairs = correspond(
        &paths[0],
        &paths[1],
        Correspondence::Epipolar,
        Some((&left, &right)),
        400,
    );
    let points: Vec<[f64; 3]> = triangulate_pinhole(&left, &right, &pairs)
        .unwrap()
        .iter()
        .map(|p| [p.x, p.y, p.z])
        .collect();
    let options = estimators::shape::FitOptions::default();
    group.bench_function("fit_400pts", |b| {
        b.iter(|| estimators::shape::fit(black_box(&points), &options).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench_stages);
criterion_main!(benches);
