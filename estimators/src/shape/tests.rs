//! The shape model against exact geometry and stated noise models.

use super::*;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::f64::consts::PI;

/// An exact curve: position and first two derivatives in its own parameter.
struct Exact {
    c: Box<dyn Fn(f64) -> [Vector3<f64>; 3]>,
    t_max: f64,
}

impl Exact {
    fn curvature(&self, t: f64) -> f64 {
        let [_, d1, d2] = (self.c)(t);
        d1.cross(&d2).norm() / d1.norm().powi(3)
    }

    /// Parameters t_j at `m` points evenly spaced in arc length, and the length.
    fn arc_resample(&self, m: usize) -> (Vec<f64>, f64) {
        let fine = 20_000;
        let mut cumulative = vec![0.0];
        for k in 0..fine {
            let (a, b) = (
                k as f64 / fine as f64 * self.t_max,
                (k + 1) as f64 / fine as f64 * self.t_max,
            );
            let mid = (self.c)(0.5 * (a + b))[1].norm();
            let ends = (self.c)(a)[1].norm() + (self.c)(b)[1].norm();
            cumulative.push(cumulative[k] + (b - a) * (4.0 * mid + ends) / 6.0);
        }
        let length = cumulative[fine];
        let ts = (0..m)
            .map(|j| {
                let target = j as f64 / (m - 1) as f64 * length;
                let k = cumulative.partition_point(|&x| x < target).clamp(1, fine);
                let f = (target - cumulative[k - 1]) / (cumulative[k] - cumulative[k - 1]);
                (k as f64 - 1.0 + f) / fine as f64 * self.t_max
            })
            .collect();
        (ts, length)
    }

    fn points(&self, ts: &[f64]) -> Vec<[f64; 3]> {
        ts.iter().map(|&t| (self.c)(t)[0].into()).collect()
    }
}

fn arc(radius: f64, angle: f64) -> Exact {
    Exact {
        c: Box::new(move |t| {
            let (s, c) = t.sin_cos();
            [
                Vector3::new(radius * s, radius * (1.0 - c), 0.0),
                Vector3::new(radius * c, radius * s, 0.0),
                Vector3::new(-radius * s, radius * c, 0.0),
            ]
        }),
        t_max: angle,
    }
}

fn helix(a: f64, b: f64, turns: f64) -> Exact {
    Exact {
        c: Box::new(move |t| {
            let (s, c) = t.sin_cos();
            [
                Vector3::new(a * c, a * s, b * t),
                Vector3::new(-a * s, a * c, b),
                Vector3::new(-a * c, -a * s, 0.0),
            ]
        }),
        t_max: 2.0 * PI * turns,
    }
}

/// Planar S-curve y = A sin(2 pi x / W): one inflection at x = W / 2.
fn s_curve(amplitude: f64, width: f64) -> Exact {
    let k = 2.0 * PI / width;
    Exact {
        c: Box::new(move |x| {
            [
                Vector3::new(x, amplitude * (k * x).sin(), 0.0),
                Vector3::new(1.0, amplitude * k * (k * x).cos(), 0.0),
                Vector3::new(0.0, -amplitude * k * k * (k * x).sin(), 0.0),
            ]
        }),
        t_max: width,
    }
}

/// A tortuous 3D 400 mm insertion-like curve: bends of 40-120 mm scale.
fn tortuous() -> Exact {
    Exact {
        c: Box::new(|t| {
            [
                Vector3::new(t, 30.0 * (t / 45.0).sin(), 25.0 * (1.0 - (t / 70.0).cos())),
                Vector3::new(
                    1.0,
                    30.0 / 45.0 * (t / 45.0).cos(),
                    25.0 / 70.0 * (t / 70.0).sin(),
                ),
                Vector3::new(
                    0.0,
                    -30.0 / 2025.0 * (t / 45.0).sin(),
                    25.0 / 4900.0 * (t / 70.0).cos(),
                ),
            ]
        }),
        t_max: 352.0,
    }
}

fn check_frames(shape: &Shape) {
    let samples = shape.samples(401);
    for w in samples.windows(2) {
        let f = &w[1].frame;
        for (a, b, expect) in [
            (f.d1, f.d1, 1.0),
            (f.d2, f.d2, 1.0),
            (f.d3, f.d3, 1.0),
            (f.d1, f.d2, 0.0),
            (f.d1, f.d3, 0.0),
            (f.d2, f.d3, 0.0),
        ] {
            assert!(
                (a.dot(&b) - expect).abs() < 1e-10,
                "frame not orthonormal at s = {}",
                w[1].s
            );
        }
        assert!(
            (f.d1.cross(&f.d2) - f.d3).norm() < 1e-10,
            "frame not right-handed"
        );
        // Continuity: neighbouring frames (s step 1/400) differ little.
        let step = (w[1].frame.d2 - w[0].frame.d2).norm();
        assert!(step < 0.05, "d2 jumps by {step} at s = {}", w[1].s);
    }
}

/// Max |kappa_fit - kappa_true| over s in [lo, hi], relative to `scale`.
fn curvature_error(
    shape: &Shape,
    exact: &Exact,
    ts_of_s: &dyn Fn(f64) -> f64,
    lo: f64,
    hi: f64,
) -> (f64, f64) {
    let mut worst = 0.0f64;
    let mut max_true = 0.0f64;
    for i in 0..=200 {
        let s = lo + (hi - lo) * i as f64 / 200.0;
        let truth = exact.curvature(ts_of_s(s));
        let got = shape.sample(s).curvature_per_mm;
        worst = worst.max((got - truth).abs());
        max_true = max_true.max(truth);
    }
    (worst, max_true)
}

#[test]
fn circular_arc_has_exact_curvature_length_and_frames() {
    for (radius, angle) in [(40.0, PI), (15.0, 1.5 * PI), (100.0, 0.3)] {
        let exact = arc(radius, angle);
        let (ts, length) = exact.arc_resample(200);
        for model in [CurveModel::Auto, CurveModel::Composite] {
            let options = FitOptions {
                model,
                ..FitOptions::default()
            };
            let shape = fit(&exact.points(&ts), &options).unwrap();
            let rel_length = (shape.length_mm() - length).abs() / length;
            assert!(
                rel_length < 1e-3,
                "R {radius} {model:?}: length error {rel_length}"
            );
            for i in 0..=100 {
                let s = 0.05 + 0.9 * i as f64 / 100.0;
                let k = shape.sample(s).curvature_per_mm;
                assert!(
                    (k * radius - 1.0).abs() < 0.01,
                    "R {radius} {model:?}: kappa {k} at s = {s}"
                );
            }
            check_frames(&shape);
        }
    }
}

#[test]
fn helix_curvature_torsion_and_frame_rotation_match() {
    let (a, b) = (20.0, 8.0);
    let exact = helix(a, b, 2.0);
    let kappa = a / (a * a + b * b);
    let tau = b / (a * a + b * b);
    let (ts, length) = exact.arc_resample(400);
    let shape = fit(&exact.points(&ts), &FitOptions::default()).unwrap();
    assert!(
        shape.bezier_degree().is_none(),
        "two helix turns need the composite curve"
    );
    assert!(shape.report.bezier_underfit);
    assert!((shape.length_mm() - length).abs() / length < 1e-3);
    let samples: Vec<ShapeSample> = (0..=180)
        .map(|i| shape.sample(0.05 + 0.9 * i as f64 / 180.0))
        .collect();
    for x in &samples {
        assert!(
            (x.curvature_per_mm / kappa - 1.0).abs() < 0.01,
            "kappa {} vs {kappa}",
            x.curvature_per_mm
        );
        let t = shape.torsion_per_mm(x.s).unwrap();
        assert!((t / tau - 1.0).abs() < 0.01, "tau {t} vs {tau}");
        let components = x.kappa_g_per_mm.hypot(x.kappa_n_per_mm);
        assert!((components - x.curvature_per_mm).abs() < 1e-9);
    }
    // In the rotation-minimising frame the curvature vector turns at the
    // torsion rate: d theta / ds = tau (docs/thesis.md, alpha = -integral of tau).
    for w in samples.windows(2) {
        let theta = |x: &ShapeSample| x.kappa_n_per_mm.atan2(x.kappa_g_per_mm);
        let mut d = theta(&w[1]) - theta(&w[0]);
        d = (d + PI).rem_euclid(2.0 * PI) - PI;
        let ds = (w[1].s - w[0].s) * shape.length_mm();
        assert!(
            (d.abs() / ds / tau - 1.0).abs() < 0.01,
            "frame rotation rate {} vs tau {tau}",
            d.abs() / ds
        );
    }
    check_frames(&shape);
}

#[test]
fn straight_line_is_finite_with_zero_curvature() {
    let points: Vec<[f64; 3]> = (0..50)
        .map(|i| [i as f64 * 2.0, i as f64 * 0.5, -(i as f64)])
        .collect();
    let length = 49.0 * (4.0f64 + 0.25 + 1.0).sqrt();
    let shape = fit(&points, &FitOptions::default()).unwrap();
    assert_eq!(shape.bezier_degree(), Some(1));
    assert!((shape.length_mm() - length).abs() / length < 1e-9);
    for x in shape.samples(21) {
        assert!(
            x.curvature_per_mm.abs() < 1e-9
                && x.kappa_g_per_mm.is_finite()
                && x.kappa_n_per_mm.is_finite()
        );
        assert!(x.frame.d2.iter().all(|v| v.is_finite()));
    }
    assert!(
        shape.torsion_per_mm(0.5).is_none(),
        "torsion is undefined on a straight line"
    );
    check_frames(&shape);
}

#[test]
fn s_curve_signed_curvature_crosses_zero_at_the_inflection() {
    let exact = s_curve(15.0, 120.0);
    let (ts, length) = exact.arc_resample(300);
    // s -> x by the same resampling (dense table).
    let (table, _) = exact.arc_resample(2001);
    let x_of_s = |s: f64| table[(s * 2000.0).round() as usize];
    for model in [CurveModel::Auto, CurveModel::Composite] {
        let shape = fit(
            &exact.points(&ts),
            &FitOptions {
                model,
                ..FitOptions::default()
            },
        )
        .unwrap();
        assert!(
            (shape.length_mm() - length).abs() / length < 1e-3,
            "{model:?}"
        );
        let (worst, max_true) = curvature_error(&shape, &exact, &x_of_s, 0.05, 0.95);
        assert!(
            worst < 0.01 * max_true,
            "{model:?}: curvature error {worst} vs max {max_true}"
        );
        // Planar: d2 stays the plane normal, kappa_n is the signed curvature.
        let k = 2.0 * PI / 120.0;
        for i in 0..=90 {
            let s = 0.05 + 0.9 * i as f64 / 90.0;
            let x = shape.sample(s);
            assert!(
                (x.frame.d2.z.abs() - 1.0).abs() < 1e-9,
                "d2 leaves the plane normal at s = {s}"
            );
            assert!(x.kappa_g_per_mm.abs() < 1e-9);
            let xv = x_of_s(s);
            let signed = -15.0 * k * k * (k * xv).sin()
                / (1.0 + (15.0 * k * (k * xv).cos()).powi(2)).powf(1.5);
            let sign = x
                .frame
                .d3
                .dot(&Vector3::new(-(15.0 * k * (k * xv).cos()), 1.0, 0.0).normalize())
                .signum();
            assert!(
                (sign * x.kappa_n_per_mm - signed).abs() < 0.01 * max_true,
                "{model:?}: s = {s}"
            );
        }
        check_frames(&shape);
    }
}

/// Stereo-like noise: per-axis RMS 0.21 / 0.07 / 0.35 mm (thesis Sec. 4.2.1),
/// independent from point to point, or correlated along the curve with a
/// Gaussian autocorrelation exp(-d^2 / (2 l^2)) of length l =
/// `correlation_points` point spacings (triangulation errors of neighbouring
/// skeleton pixels share calibration and segmentation error): white noise
/// through a Gaussian kernel of standard deviation l / sqrt(2), rescaled to
/// the same RMS.
fn stereo_noise(m: usize, correlation_points: f64, seed: u64) -> Vec<Vector3<f64>> {
    let sigma = [0.21, 0.07, 0.35];
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, 1.0).unwrap();
    let white: Vec<[f64; 3]> = (0..m)
        .map(|_| [0, 1, 2].map(|_| normal.sample(&mut rng)))
        .collect();
    let mut noise = vec![Vector3::zeros(); m];
    for axis in 0..3 {
        let mut series: Vec<f64> = if correlation_points <= 0.0 {
            white.iter().map(|w| w[axis]).collect()
        } else {
            let kernel_sd = correlation_points / 2f64.sqrt();
            let half = (4.0 * kernel_sd).ceil() as isize;
            (0..m as isize)
                .map(|j| {
                    (-half..=half)
                        .map(|k| {
                            let idx = (j + k).clamp(0, m as isize - 1) as usize;
                            white[idx][axis]
                                * (-(k as f64).powi(2) / (2.0 * kernel_sd.powi(2))).exp()
                        })
                        .sum()
                })
                .collect()
        };
        let rms = (series.iter().map(|x| x * x).sum::<f64>() / m as f64).sqrt();
        for x in series.iter_mut() {
            *x *= sigma[axis] / rms;
        }
        for (n, x) in noise.iter_mut().zip(series) {
            n[axis] = x;
        }
    }
    noise
}

/// The per-axis RMS of `stereo_noise` as a calibration would report it.
fn stereo_noise_rms_mm() -> f64 {
    ((0.21f64.powi(2) + 0.07f64.powi(2) + 0.35f64.powi(2)) / 3.0).sqrt()
}

fn noisy_tortuous_case(correlation_points: f64, noise_mm: Option<f64>) {
    let exact = tortuous();
    let m = 400;
    let (ts, length) = exact.arc_resample(m);
    let (table, _) = exact.arc_resample(4001);
    let t_of_s = |s: f64| table[(s * 4000.0).round() as usize];
    let mut worst_ratio = 0.0f64;
    for seed in 0..5 {
        let noise = stereo_noise(m, correlation_points, seed);
        let points: Vec<[f64; 3]> = exact
            .points(&ts)
            .iter()
            .zip(&noise)
            .map(|(p, n)| [p[0] + n.x, p[1] + n.y, p[2] + n.z])
            .collect();
        let options = FitOptions {
            inserted_length_mm: Some(length),
            noise_mm,
            ..FitOptions::default()
        };
        let shape = fit(&points, &options).unwrap();
        let rel_length = (shape.length_mm() - length).abs() / length;
        assert!(
            rel_length < 0.01,
            "seed {seed}: length {} vs {length}",
            shape.length_mm()
        );
        let (worst, max_true) = curvature_error(&shape, &exact, &t_of_s, 0.1, 0.95);
        worst_ratio = worst_ratio.max(worst / max_true);
    }
    eprintln!(
        "correlation {correlation_points}: worst curvature error {:.1} % of the maximum",
        100.0 * worst_ratio
    );
    assert!(
        worst_ratio < 0.10,
        "curvature error {:.1} % of the maximum curvature",
        100.0 * worst_ratio
    );
}

#[test]
fn stereo_noise_on_a_400_mm_catheter_independent() {
    assert!(
        (tortuous().arc_resample(10).1 - 400.0).abs() < 40.0,
        "the test curve is about 400 mm long"
    );
    // Noise estimated from the points themselves.
    noisy_tortuous_case(0.0, None);
}

#[test]
fn stereo_noise_on_a_400_mm_catheter_correlated_along_the_curve() {
    // Correlation length 2 mm (2 points at this 1 mm spacing). Correlated
    // noise cannot be told from shape by the points alone, so the fit gets
    // the noise level the stereo calibration reports.
    noisy_tortuous_case(2.0, Some(stereo_noise_rms_mm()));
}

#[test]
fn noise_estimate_recovers_the_stated_noise() {
    let exact = tortuous();
    let (ts, _) = exact.arc_resample(400);
    let noise = stereo_noise(400, 0.0, 7);
    let points: Vec<Vector3<f64>> = exact
        .points(&ts)
        .iter()
        .zip(&noise)
        .map(|(p, n)| Vector3::new(p[0], p[1], p[2]) + n)
        .collect();
    let expected = stereo_noise_rms_mm();
    let got = noise_estimate_mm(&points);
    assert!((got / expected - 1.0).abs() < 0.15, "{got} vs {expected}");
}

/// The noise covariance, anisotropic and correlated between axes (the
/// stereo noise 0.21 / 0.07 / 0.35 mm turned 30 deg about z, as a camera
/// pair not aligned with the world would see it), from the points alone.
#[test]
fn noise_covariance_recovers_an_anisotropic_correlated_noise() {
    let exact = tortuous();
    // Robust (MAD) variances of overlapping differences: about 10 % 1-sigma
    // from 2000 points, 5 % from 8000.
    let (ts, _) = exact.arc_resample(8000);
    let turn = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), PI / 6.0);
    let sd = Vector3::new(0.21, 0.07, 0.35);
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let gauss = Normal::new(0.0, 1.0).unwrap();
    let points: Vec<Vector3<f64>> = exact
        .points(&ts)
        .iter()
        .map(|p| {
            let n = Vector3::from_fn(|k, _| sd[k] * gauss.sample(&mut rng));
            Vector3::new(p[0], p[1], p[2]) + turn * n
        })
        .collect();
    let truth =
        turn.matrix() * Matrix3::from_diagonal(&sd.component_mul(&sd)) * turn.matrix().transpose();
    let got = noise_covariance_mm2(&points);
    let error = (got - truth).norm() / truth.norm();
    assert!(error < 0.1, "{got} vs {truth}: {error}");
    // Its trace is what noise_estimate_mm reports.
    assert!((noise_estimate_mm(&points).powi(2) * 3.0 - got.trace()).abs() < 1e-12);
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let options = FitOptions::default();
    assert_eq!(
        fit(&[], &options).unwrap_err(),
        ShapeError::TooFewPoints { needed: 2, got: 0 }
    );
    assert_eq!(
        fit(&[[1.0, 2.0, 3.0]], &options).unwrap_err(),
        ShapeError::TooFewPoints { needed: 2, got: 1 }
    );
    assert_eq!(
        fit(
            &[[1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [1.0, 2.0, 3.0]],
            &options
        )
        .unwrap_err(),
        ShapeError::TooFewPoints { needed: 2, got: 1 }
    );
    assert_eq!(
        fit(&[[0.0; 3], [1.0, f64::NAN, 0.0]], &options).unwrap_err(),
        ShapeError::NotFinite { index: 1 }
    );
    // Consecutive duplicates are dropped and counted.
    let mut points: Vec<[f64; 3]> = (0..30).map(|i| [i as f64, 0.0, 0.0]).collect();
    points.insert(10, points[10]);
    let shape = fit(&points, &options).unwrap();
    assert_eq!(shape.report.duplicates_dropped, 1);
    // Shuffled points are refused.
    let exact = arc(40.0, PI);
    let (ts, _) = exact.arc_resample(100);
    let mut shuffled = exact.points(&ts);
    for i in (0..100).step_by(7) {
        shuffled.swap(i, 99 - i);
    }
    let err = fit(&shuffled, &options).unwrap_err();
    assert!(
        matches!(
            err,
            ShapeError::Unordered { .. } | ShapeError::NotACurve { .. }
        ),
        "{err}"
    );
    for model in [CurveModel::Bezier, CurveModel::Composite] {
        assert!(
            fit(
                &[[0.0; 3], [1.0, 0.0, 0.0]],
                &FitOptions {
                    model,
                    ..FitOptions::default()
                }
            )
            .is_ok(),
            "{model:?}"
        );
    }
}

/// A stereo match on the wrong neighbour puts one or two points tens of mm
/// off the curve, and a stretch along the epipolar lines scatters in
/// depth: at the tip, at the port end or inside, they are dropped and
/// counted, and the fit is the clean points' (the rig's aortic-arch frames
/// had a tip point 28-44 mm off, or six scattered 5-28 mm, in a third of
/// them).
#[test]
fn stray_points_are_dropped_and_counted() {
    let options = FitOptions::default();
    let exact = arc(80.0, PI / 2.0);
    let (ts, _) = exact.arc_resample(120);
    let clean = exact.points(&ts);
    let reference = fit(&clean, &options).unwrap();
    let off = |p: [f64; 3], mm: f64| [p[0] + mm, p[1] - mm, p[2] + 0.5 * mm];
    let cases: Vec<(&str, Vec<[f64; 3]>, usize)> = vec![
        (
            "tip",
            [clean.clone(), vec![off(clean[119], 30.0)]].concat(),
            1,
        ),
        (
            "port end",
            [vec![off(clean[0], 25.0)], clean.clone()].concat(),
            1,
        ),
        (
            "inside, one",
            {
                let mut p = clean.clone();
                p[60] = off(p[60], 40.0);
                p
            },
            1,
        ),
        (
            "inside, two",
            {
                let mut p = clean.clone();
                p[60] = off(p[60], 40.0);
                p[61] = off(p[61], 41.0);
                p
            },
            2,
        ),
    ];
    for (name, points, strays) in cases {
        let shape = fit(&points, &options).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(shape.report.stray_points_dropped, strays, "{name}");
        let length_error = (shape.length_mm() - reference.length_mm()).abs();
        assert!(
            length_error < 1.0,
            "{name}: length off by {length_error} mm"
        );
        for s in [0.0, 0.25, 0.5, 0.75, 1.0] {
            let d = (shape.sample(s).position_mm - reference.sample(s).position_mm).norm();
            assert!(d < 1.0, "{name}: s = {s}: {d} mm from the clean fit");
        }
    }
    // Nine stray points in a row are not a stray: the order is refused.
    let mut points = clean.clone();
    for k in 60..69 {
        points[k] = off(points[k], 40.0);
    }
    assert!(matches!(
        fit(&points, &options).unwrap_err(),
        ShapeError::Unordered { .. }
    ));
}

#[test]
fn the_sample_insertion_fits_to_its_inserted_length() {
    let text = include_str!("../../../data/sample-insertion.frames.jsonl");
    let mut previous = None;
    for line in text.lines().step_by(9) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let points: Vec<[f64; 3]> = serde_json::from_value(v["points"].clone()).unwrap();
        let inserted = v["inserted_length"].as_f64().unwrap();
        let options = FitOptions {
            inserted_length_mm: Some(inserted),
            previous_degree: previous,
            ..FitOptions::default()
        };
        let shape = fit(&points, &options).unwrap();
        previous = shape.bezier_degree();
        let error = (shape.length_mm() - inserted).abs() / inserted;
        assert!(
            error < 0.02,
            "t = {}: length {} vs inserted {inserted}",
            v["t"],
            shape.length_mm()
        );
        // The residual reaches the stated noise (0.21 / 0.07 / 0.35 mm).
        let stated = stereo_noise_rms_mm();
        assert!(shape.report.residual_rms_mm < 2.0 * stated * 3f64.sqrt());
    }
}

/// Points that double back (a crossing the image pipeline paired the wrong
/// way: 150 mm out, then 1 mm aside and 30 mm back) fit to a curve that
/// bends far tighter than a 2 mm catheter can: refused as a kink, where the
/// rig's balance had read such frames at up to 574 N. A catheter bent as
/// tight as the rig's pre-curved tip (radius 28.6 mm) or its arch passes.
#[test]
fn a_centerline_that_bends_tighter_than_the_catheter_is_refused() {
    let mut points: Vec<[f64; 3]> = (0..300).map(|j| [j as f64 * 0.5, 0.0, 0.0]).collect();
    points.extend((1..60).map(|j| [150.0 - j as f64 * 0.5, 1.0, 0.0]));
    let options = FitOptions {
        min_bend_radius_mm: Some(2.0),
        ..FitOptions::default()
    };
    match fit(&points, &options) {
        Err(ShapeError::Kinked {
            radius_mm,
            s,
            min_radius_mm,
        }) => {
            assert!(radius_mm < 2.0 && min_radius_mm == 2.0, "{radius_mm} mm");
            assert!((0.75..0.95).contains(&s), "the bend at s = {s}");
        }
        other => panic!("{other:?}"),
    }
    assert!(fit(&points, &FitOptions::default()).is_ok());
    // A quarter arc of radius 28.6 mm after 60 mm straight.
    let radius = 28.6;
    let arc: Vec<[f64; 3]> = (0..400)
        .map(|j| {
            let s = j as f64 * 0.25;
            if s <= 60.0 {
                [s, 0.0, 0.0]
            } else {
                let phi = (s - 60.0) / radius;
                [60.0 + radius * phi.sin(), radius * (1.0 - phi.cos()), 0.0]
            }
        })
        .collect();
    assert!(fit(&arc, &options).is_ok());
}

/// `Shape::sample_near` is `sample` to 10 um and 5 mrad (its frame from a
/// neighbouring table entry): on forward-rod frames (60 mm, composite fits
/// of noisy points) and on the rig's long frames (370 mm through its
/// images). Measured: 7 um, 1.8 mrad.
#[test]
fn the_arc_length_interpolant_is_within_10_micrometres_of_the_arc_length() {
    let mut shapes = Vec::new();
    for (k, spec) in crate::synthetic::random_specs(3, 6, 60.0)
        .iter()
        .enumerate()
    {
        let c = crate::synthetic::loaded_catheter(
            60.0,
            715.7,
            spec,
            Some(crate::synthetic::STEREO_NOISE_MM),
            400,
            k as u64,
        )
        .unwrap();
        shapes.push(fit(&c.points_mm, &FitOptions::default()).unwrap());
    }
    for line in include_str!("../../../data/rig-lsa-30s.frames.jsonl")
        .lines()
        .take(3)
    {
        let frame: serde_json::Value = serde_json::from_str(line).unwrap();
        let points: Vec<[f64; 3]> = serde_json::from_value(frame["points"].clone()).unwrap();
        shapes.push(fit(&points, &FitOptions::default()).unwrap());
    }
    let (mut worst_mm, mut worst_rad): (f64, f64) = (0.0, 0.0);
    for shape in &shapes {
        for i in 0..=1000 {
            let s = i as f64 / 1000.0;
            let (near, exact) = (shape.sample_near(s), shape.sample(s));
            worst_mm = worst_mm.max((near.position_mm - exact.position_mm).norm());
            worst_rad = worst_rad.max((near.frame.d2 - exact.frame.d2).norm());
        }
    }
    eprintln!("sample_near against sample: worst {worst_mm:.2e} mm, frame {worst_rad:.2e} rad");
    assert!(
        worst_mm < 1e-2 && worst_rad < 5e-3,
        "{worst_mm} mm, {worst_rad} rad"
    );
}
