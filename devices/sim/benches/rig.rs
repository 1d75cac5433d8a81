//! The simulated rig: one camera frame of the catheter-in-phantom solve
//! (a scenario run part-way, then one more frame each iteration) and the
//! rendering of one 1080p stereo pair.

use criterion::{criterion_group, criterion_main, Criterion};
use estimators::catheter::Catheter;
use sim::rig::cameras::RigCameras;
use sim::rig::phantom;
use sim::rig::plugin::RigSettings;
use sim::rig::scenario::ScenarioRun;
use std::sync::Arc;

fn run_to(seconds: f64) -> ScenarioRun {
    let settings = RigSettings::new("aa", Catheter::builtin("runway-6fr").unwrap()).unwrap();
    let mut run = settings
        .scenario_run(&Arc::new(phantom::thesis()), 1)
        .unwrap();
    while run.t_s < seconds {
        run.next_frame().unwrap();
    }
    run
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("rig");
    group.sample_size(20);
    // Frames of the ascending-aorta scenario from 35 s (about 450 mm
    // inserted) to its arrival; the run restarts (untimed) when it arrives.
    let mut run = run_to(35.0);
    group.bench_function("simulation frame (aa scenario, 450-650 mm inserted)", |b| {
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            for _ in 0..iters {
                if run.operator.arrived() {
                    run = run_to(35.0);
                }
                let start = std::time::Instant::now();
                std::hint::black_box(run.next_frame().unwrap());
                total += start.elapsed();
            }
            total
        })
    });
    let phantom = phantom::thesis();
    let centerline = run.next_frame().unwrap().state.centerline_mm;
    // 1080p as `simulate` and the rig inside `serve` render; 960x540 as
    // `serve --rig-cameras` can decimate them.
    for (width, height) in [(1920, 1080), (960, 540)] {
        let cameras = RigCameras::new(&phantom, width, height, 1).unwrap();
        let mut seed = 0;
        group.bench_function(format!("render stereo pair {width}x{height}"), |b| {
            b.iter(|| {
                seed += 1;
                cameras.render(0.0, &centerline, None, 2.14, seed).unwrap()
            })
        });
        let mut sensor = cameras.sensor().unwrap();
        let pair = cameras.render(0.0, &centerline, None, 2.14, 1).unwrap();
        group.bench_function(format!("stereo pipeline {width}x{height}"), |b| {
            b.iter(|| sensor.frame(&pair).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
