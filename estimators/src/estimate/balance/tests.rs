//! `balance` on shapes made by the independent forward rod.

use super::*;
use crate::estimate::moment_balance::PortPrior;
use crate::shape::{fit, FitOptions};
use crate::synthetic::{loaded_catheter, random_specs, LoadSpec, STEREO_NOISE_MM};

const EI: f64 = 715.7;

/// A loaded catheter and its true loads (the forward rod's).
struct Case {
    points: Vec<[f64; 3]>,
    loads: Vec<crate::rod::PointLoad>,
    length_mm: f64,
}

fn loaded_case(length_mm: f64, spec: &[LoadSpec], noise_mm: Option<[f64; 3]>, seed: u64) -> Case {
    let c = loaded_catheter(length_mm, EI, spec, noise_mm, 400, seed)
        .unwrap_or_else(|e| panic!("loads {spec:?}: {e}"));
    Case {
        points: c.points_mm,
        loads: c.loads,
        length_mm,
    }
}

fn true_base_force(case: &Case) -> Vector3<f64> {
    -case.loads.iter().map(|l| l.force_n).sum::<Vector3<f64>>()
}

fn run(case: &Case) -> ForceEstimate {
    run_with_port(case, None)
}

/// `balance` told the port's pose (the truth's: the origin, tangent +x) to
/// `port_sd` (mm, rad), or not.
fn run_with_port(case: &Case, port_sd: Option<(f64, f64)>) -> ForceEstimate {
    let shape = fit(&case.points, &FitOptions::default()).unwrap();
    let mut options = BalanceOptions::new(EI, 0.034);
    options.port = port_sd.map(|(mm, rad)| PortPrior {
        position_mm: Vector3::zeros(),
        tangent: Vector3::x(),
        position_sd_mm: mm,
        tangent_sd_rad: rad,
    });
    estimate(&shape, &options)
}

fn assert_noise_free_recovery(spec: &[(f64, f64, f64)]) {
    let case = loaded_case(100.0, spec, None, 0);
    let estimate = run(&case);
    let error = (estimate.base_force_n - true_base_force(&case)).norm();
    assert!(
        error < 0.003,
        "{spec:?}: base force error {error} N ({:?})",
        estimate.contacts
    );
    assert_eq!(
        estimate.contacts.len(),
        spec.len(),
        "{spec:?}: {:?}",
        estimate.contacts
    );
    for load in &case.loads {
        let nearest = estimate
            .contacts
            .iter()
            .map(|c| (c.s * case.length_mm - load.s_mm).abs())
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < 0.02 * case.length_mm,
            "{spec:?}: load at {} mm missed by {nearest} mm",
            load.s_mm
        );
    }
}

#[test]
fn noise_free_one_and_two_loads_are_recovered_to_a_few_millinewtons() {
    assert_noise_free_recovery(&[(100.0, 0.2, 0.3)]);
    assert_noise_free_recovery(&[(60.0, 0.3, 1.0), (100.0, 0.1, -2.0)]);
}

/// Three loads: the greedy search adds a fourth locus that compensates for
/// the others before they settle; backward elimination takes it out.
#[test]
fn noise_free_three_loads_are_recovered_to_a_few_millinewtons() {
    assert_noise_free_recovery(&[(35.0, 0.15, 0.0), (70.0, 0.25, 2.5), (100.0, 0.08, 1.2)]);
}

/// The acceptance frames of issue 4: 12 cases of 1-3 normal loads of
/// 0.05-0.5 N on a 60 mm free segment of a RunWay 6Fr (the sample
/// insertion's is 50-80 mm), loci at least 9 mm (15 %) apart, random normal
/// directions; points with the thesis's stereo noise 0.21 / 0.07 / 0.35 mm
/// per axis. Returns balance's insertion-force MAE (N) and how many of the
/// loads it placed farther than 5 % of the length, told the port's pose to
/// `port_sd` or not.
fn acceptance_frames(port_sd: Option<(f64, f64)>) -> (f64, usize) {
    let mut errors = Vec::new();
    let mut locus_misses = 0;
    for (case_index, spec) in random_specs(42, 12, 60.0).iter().enumerate() {
        let case = loaded_case(60.0, spec, Some(STEREO_NOISE_MM), 100 + case_index as u64);
        let estimate = run_with_port(&case, port_sd);
        let truth = true_base_force(&case);
        errors.push((estimate.insertion_force_n - truth.norm()).abs());
        for load in &case.loads {
            let nearest = estimate
                .contacts
                .iter()
                .map(|c| (c.s * case.length_mm - load.s_mm).abs())
                .fold(f64::INFINITY, f64::min);
            if nearest > 0.05 * case.length_mm {
                locus_misses += 1;
                eprintln!(
                    "case {case_index}: load at {:.1} mm ({:.3} N) missed by {nearest:.1} mm",
                    load.s_mm,
                    load.force_n.norm()
                );
            }
        }
        eprintln!(
            "case {case_index}: truth {:.3} N, estimate {:.3} +- {:.3} N, {} contacts",
            truth.norm(),
            estimate.insertion_force_n,
            estimate.uncertainty_n.unwrap_or(0.0),
            estimate.contacts.len()
        );
    }
    let mae = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!("port {port_sd:?}: insertion force MAE {mae:.4} N; loci missed {locus_misses} of 24");
    (mae, locus_misses)
}

/// The acceptance test of issue 4 for `balance`, each frame on its own with
/// the port's pose free. Not met: 0.052 N here, 15 of 24 loads placed
/// farther than 5 %. Both parts are below what these points carry (the
/// Cramer-Rao bounds, the test at the end of this file): with the port's
/// pose free an efficient unbiased estimator's MAE is 0.041 N, and it would
/// place about 12 of the 24 loads (11 with the port known) farther than 5 %
/// of the length. The insertion force is met where the port is known: a
/// session through a fixed port that pools it (0.020 N,
/// `a_settled_port_pool_reads_the_acceptance_frames_within_30_millinewtons`)
/// or a calibrated one (0.020 N). The loci are not, whatever the port.
/// Run with `--ignored`.
#[test]
#[ignore = "issue 4 acceptance target per frame with the port free, not met: MAE 0.052 N of 0.03 N (a pooled port: 0.020 N), 15 of 24 loci off; Cramer-Rao: 0.041 N, ~12 loci off"]
fn stereo_noise_with_one_to_three_contacts_stays_within_30_millinewtons() {
    let (mae, locus_misses) = acceptance_frames(None);
    assert!(mae < 0.03, "insertion force MAE {mae} N");
    assert_eq!(locus_misses, 0, "loci farther than 5 % of the length");
}

/// With the port's pose calibrated (`estimate --port`) to 0.05 mm /
/// 0.002 rad the acceptance frames are read within the 30 mN:
/// 0.020 N (the bound is 0.012 N with the pose exact), against 0.052 N with
/// it free. The CLI's default 0.2 mm / 0.02 rad is hardly more than free on
/// these frames (0.051 N): the tangent is what a near-port load's bend
/// trades against, and 0.02 rad is a 1.2 mm swing at the tip.
#[test]
fn a_calibrated_port_reads_the_acceptance_frames_within_30_millinewtons() {
    let (tight, _) = acceptance_frames(Some((0.05, 0.002)));
    assert!(tight < 0.03, "port to 0.05 mm / 0.002 rad: MAE {tight} N");
    let (default, _) = acceptance_frames(Some((0.2, 0.02)));
    let (free, _) = acceptance_frames(None);
    assert!(
        default < free + 0.005,
        "port to 0.2 mm / 0.02 rad: MAE {default} N, free {free} N"
    );
    assert!(2.0 * tight < free, "{tight} against {free} N");
}

/// The reported uncertainty says how far off the insertion force is: on
/// the acceptance frames the median of |error| / uncertainty is 0.58 with
/// the port known (a calibrated Gaussian's is 0.67) and 1.19 with it free,
/// where a contact missed near the port is an error no covariance of the
/// chosen set carries. Without the loci's freedom in the covariance (the
/// forces' alone) it was 0.98 and 1.53.
#[test]
fn the_reported_uncertainty_covers_the_error() {
    let median_z = |port_sd: Option<(f64, f64)>| {
        let mut z: Vec<f64> = random_specs(42, 12, 60.0)
            .iter()
            .enumerate()
            .map(|(k, spec)| {
                let case = loaded_case(60.0, spec, Some(STEREO_NOISE_MM), 100 + k as u64);
                let e = run_with_port(&case, port_sd);
                (e.insertion_force_n - true_base_force(&case).norm()).abs()
                    / e.uncertainty_n.expect("balance gives one")
            })
            .collect();
        z.sort_by(f64::total_cmp);
        0.5 * (z[5] + z[6])
    };
    let (known, free) = (median_z(Some((0.05, 0.002))), median_z(None));
    eprintln!("median |error| / uncertainty: port known {known:.2}, free {free:.2}");
    assert!(known < 0.8, "port known: {known}");
    assert!(free < 1.4, "port free: {free}");
}

#[test]
fn straight_and_noisy_unloaded_shapes_give_forces_near_zero() {
    let straight: Vec<[f64; 3]> = (0..400).map(|j| [j as f64 * 0.25, 0.0, 0.0]).collect();
    let shape = fit(&straight, &FitOptions::default()).unwrap();
    let e = estimate(&shape, &BalanceOptions::new(EI, 0.034));
    assert!(e.insertion_force_n < 1e-9 && e.contacts.is_empty(), "{e:?}");
    let case = loaded_case(100.0, &[(100.0, 0.0, 0.0)], Some(STEREO_NOISE_MM), 7);
    let e = run(&case);
    assert!(
        e.insertion_force_n.is_finite() && e.insertion_force_n < 0.03,
        "unloaded but noisy: {} N",
        e.insertion_force_n
    );
}

#[test]
fn a_stiffness_off_by_ten_percent_scales_the_forces_and_keeps_the_loci() {
    // Every force balance() reports is EI times a function of the shape, so
    // an EI error of +-10 % scales the estimate by the same factor; the
    // selection is scale-free, so the loci stay.
    let case = loaded_case(60.0, &[(35.0, 0.25, 0.5), (60.0, 0.12, -2.0)], None, 0);
    let shape = fit(&case.points, &FitOptions::default()).unwrap();
    let nominal = estimate(&shape, &BalanceOptions::new(EI, 0.034));
    for factor in [0.9, 1.1] {
        let off = estimate(&shape, &BalanceOptions::new(EI * factor, 0.034));
        assert!(
            (off.base_force_n - nominal.base_force_n * factor).norm() < 1e-9,
            "EI x {factor}: {:?} {:?}",
            off,
            nominal
        );
        assert_eq!(off.contacts.len(), nominal.contacts.len());
        for (a, b) in off.contacts.iter().zip(&nominal.contacts) {
            assert!((a.s - b.s).abs() < 1e-9);
        }
    }
}

/// The acceptance frames read by a session through a fixed port
/// (`PortSource::Pooled`) after `warmup` frames of other loads through the
/// same port (the pool settles on them): each frame's insertion-force
/// error and the loads placed farther than 5 % of the length.
fn pooled_acceptance_frames(warmup: usize, noise_seed: u64, count: usize) -> (Vec<f64>, usize) {
    use crate::estimate::session::{PortSource, Session, SessionMethod};
    let mut session = Session::new(SessionMethod::Balance, EI, 0.034);
    session.port_source = PortSource::Pooled;
    // Unrelated frames: none's contacts say where the next one's are.
    session.track_contacts = false;
    for (k, spec) in random_specs(7, warmup, 60.0).iter().enumerate() {
        let case = loaded_case(60.0, spec, Some(STEREO_NOISE_MM), 300 + k as u64);
        let shape = fit(&case.points, &FitOptions::default()).unwrap();
        session.estimate(&shape, 0.05 * k as f64, None, None);
    }
    let (mut errors, mut misses) = (Vec::new(), 0);
    for (case_index, spec) in random_specs(42, count, 60.0).iter().enumerate() {
        let case = loaded_case(
            60.0,
            spec,
            Some(STEREO_NOISE_MM),
            noise_seed + case_index as u64,
        );
        let shape = fit(&case.points, &FitOptions::default()).unwrap();
        let t = 0.05 * (warmup + case_index) as f64;
        let e = session.estimate(&shape, t, None, None);
        errors.push(e.insertion_force_n - true_base_force(&case).norm());
        misses += case
            .loads
            .iter()
            .filter(|load| {
                e.contacts
                    .iter()
                    .all(|c| (c.s * case.length_mm - load.s_mm).abs() > 0.05 * case.length_mm)
            })
            .count();
    }
    (errors, misses)
}

/// The port pooled over a session (`estimate --pool-port`): once the pool
/// has settled on the model port poses of `port::SETTLED_FRAMES` frames
/// of other loads, the acceptance frames are read within the issue's
/// 30 mN: 0.020 N (port free 0.052 N; 12 of 24 loads farther than 5 %, an
/// efficient estimator's ~11); the 24-frame sets of two noise seeds 0.018
/// and 0.020 N (free 0.038 and 0.044 N). Until it has, the session reads
/// what balance with the port free does.
#[test]
fn a_settled_port_pool_reads_the_acceptance_frames_within_30_millinewtons() {
    use crate::estimate::port::SETTLED_FRAMES;
    let mae = |e: &[f64]| e.iter().map(|x| x.abs()).sum::<f64>() / e.len() as f64;
    let (settled, misses) = pooled_acceptance_frames(SETTLED_FRAMES, 100, 12);
    eprintln!(
        "settled pool: acceptance MAE {:.4} N, {misses} of 24 loci off",
        mae(&settled)
    );
    assert!(mae(&settled) < 0.03, "{settled:?}");
    // The loci: an efficient unbiased estimator with the port known would
    // place about 11 of the 24 loads farther than 5 % (the Cramer-Rao test
    // below); balance is at that bound.
    assert!(misses <= 13, "{misses} of 24 loci farther than 5 %");
    for noise_seed in [100u64, 42] {
        let (errors, _) = pooled_acceptance_frames(SETTLED_FRAMES, noise_seed, 24);
        let free = free_errors(noise_seed, 24);
        eprintln!(
            "noise seed {noise_seed}: 24 frames, pooled {:.4} N, free {:.4} N",
            mae(&errors),
            mae(&free)
        );
        assert!(mae(&errors) < 0.03 && mae(&errors) < 0.8 * mae(&free));
    }
    // Learning, the session is balance with the port free.
    let (learning, _) = pooled_acceptance_frames(0, 100, 12);
    assert_eq!(learning, free_errors(100, 12));
}

/// Balance's insertion-force errors (N) with the port free on the
/// acceptance-like frames `pooled_acceptance_frames` reads.
fn free_errors(noise_seed: u64, count: usize) -> Vec<f64> {
    random_specs(42, count, 60.0)
        .iter()
        .enumerate()
        .map(|(k, spec)| {
            let case = loaded_case(60.0, spec, Some(STEREO_NOISE_MM), noise_seed + k as u64);
            let shape = fit(&case.points, &FitOptions::default()).unwrap();
            estimate(&shape, &BalanceOptions::new(EI, 0.034)).insertion_force_n
                - true_base_force(&case).norm()
        })
        .collect()
}

/// A tip curve shorter than one station spacing has at most one station on
/// it: its rest columns bend nothing the stations see and must change
/// nothing (not project an arbitrary direction out of the balance).
#[test]
fn a_tip_curve_shorter_than_a_station_spacing_changes_nothing() {
    let c = loaded_catheter(60.0, EI, &[(60.0, 0.2, 0.5)], Some(STEREO_NOISE_MM), 400, 5).unwrap();
    let shape = fit(&c.points_mm, &FitOptions::default()).unwrap();
    let mut options = BalanceOptions::new(EI, 0.034);
    let plain = estimate(&shape, &options);
    options.tip_curve = Some(crate::catheter::TipCurve {
        length_mm: 0.1,
        angle_deg: 5.0,
    });
    let told = estimate(&shape, &options);
    assert!(
        told.base_force_n == plain.base_force_n,
        "{:?} against {:?}",
        told.base_force_n,
        plain.base_force_n
    );
}

/// An unloaded catheter with a pre-curved tip lies in its rest shape: 30 mm
/// straight, then 30 mm bent 60 deg (a circular arc). Told the tip curve,
/// balance reads no load from it, whatever plane it bends in; not told, it
/// is left with the rest moment unexplained.
#[test]
fn a_pre_curved_tip_at_rest_is_not_a_load() {
    let curve = crate::catheter::TipCurve {
        length_mm: 30.0,
        angle_deg: 60.0,
    };
    for plane_deg in [0.0f64, 70.0, 200.0] {
        let points = crate::synthetic::pre_curved_at_rest(30.0, curve, plane_deg, 400);
        let shape = fit(&points, &FitOptions::default()).unwrap();
        let mut options = BalanceOptions::new(EI, 0.034);
        let naive = estimate(&shape, &options);
        options.tip_curve = Some(curve);
        let told = estimate(&shape, &options);
        assert!(
            told.insertion_force_n < 0.02,
            "plane {plane_deg} deg: {} N from the rest shape ({:?})",
            told.insertion_force_n,
            told.contacts
        );
        // Untold, the rest moment (EI / 28.6 mm = 25 N*mm) is there and no
        // load set explains it: a constant curvature over the distal half
        // is not a straight rod's under point loads (the search measured
        // against the points adds none; measured against the fit it read
        // 0.1-0.3 N into it).
        assert!(
            naive.residual_nmm > 5.0,
            "plane {plane_deg} deg: the rest curvature unexplained ({} N*mm, {} N)",
            naive.residual_nmm,
            naive.insertion_force_n
        );
    }
}

/// The Cramer-Rao bound (1 sigma, N) of the insertion force |sum F_k| from
/// `points` points with independent per-axis Gaussian noise `noise_mm`, for
/// the loads `spec` on a `length_mm` segment: the Fisher information of the
/// forward rod's sampled positions in each load's two normal components
/// and its locus (a tip load's locus taken as known), and with `port_free`
/// the port's position and tangent tilt as nuisance (a rigid motion of the
/// points). The points' arc lengths are taken as known (information the
/// estimator does not have): a lower bound of the bound.
fn insertion_force_crb_n(length_mm: f64, spec: &[LoadSpec], port_free: bool) -> Bound {
    use crate::rod::{solve_clamped, PointLoad, RodLoads, RodProperties};
    use nalgebra::{DMatrix, Rotation3};
    let points = 400;
    let truth = loaded_catheter(length_mm, EI, spec, None, points, 0).unwrap();
    let props = RodProperties {
        length_mm,
        ei_nmm2: EI,
        gj_nmm2: EI / 1.395,
    };
    // Each load: its normal basis at the solved shape and whether its
    // locus is a parameter.
    let tangent = |s: f64| {
        let h = 0.01;
        (truth.rod.position_at((s + h).min(length_mm)) - truth.rod.position_at((s - h).max(0.0)))
            .normalize()
    };
    #[derive(Clone, Copy)]
    struct Load {
        s: f64,
        n2: Vector3<f64>,
        n3: Vector3<f64>,
        a: f64,
        b: f64,
        locus_free: bool,
    }
    let loads: Vec<Load> = truth
        .loads
        .iter()
        .map(|l| {
            let t = tangent(l.s_mm);
            let n2 = t.cross(&Vector3::z()).normalize();
            let n3 = t.cross(&n2);
            Load {
                s: l.s_mm,
                n2,
                n3,
                a: l.force_n.dot(&n2),
                b: l.force_n.dot(&n3),
                locus_free: l.s_mm < length_mm - 1e-9,
            }
        })
        .collect();
    // The sampled points for perturbed parameters (loads as dead forces).
    let sample = |loads: &[Load]| -> Vec<Vector3<f64>> {
        let rod_loads = RodLoads {
            points: loads
                .iter()
                .map(|l| PointLoad {
                    s_mm: l.s,
                    force_n: l.n2 * l.a + l.n3 * l.b,
                })
                .collect(),
            ..RodLoads::default()
        };
        let rod = solve_clamped(
            &props,
            Vector3::zeros(),
            Rotation3::identity(),
            &rod_loads,
            400,
        )
        .unwrap();
        crate::synthetic::positions_along(&rod, length_mm, points)
    };
    let perturbed = |k: usize, which: usize, h: f64| {
        let mut copy = loads.clone();
        match which {
            0 => copy[k].a += h,
            1 => copy[k].b += h,
            _ => copy[k].s += h,
        }
        sample(&copy)
    };
    let mut columns: Vec<Vec<Vector3<f64>>> = Vec::new();
    let mut gradient = Vec::new();
    let mut locus_columns = Vec::new();
    let total: Vector3<f64> = truth.loads.iter().map(|l| l.force_n).sum();
    let direction = total.normalize();
    for (k, load) in loads.iter().enumerate() {
        for which in 0..3 {
            if which == 2 && !load.locus_free {
                continue;
            }
            let h = if which == 2 { 0.05 } else { 1e-3 };
            if which == 2 {
                locus_columns.push(columns.len());
            }
            let (plus, minus) = (perturbed(k, which, h), perturbed(k, which, -h));
            columns.push(
                plus.iter()
                    .zip(&minus)
                    .map(|(p, m)| (p - m) / (2.0 * h))
                    .collect(),
            );
            gradient.push(match which {
                0 => direction.dot(&load.n2),
                1 => direction.dot(&load.n3),
                _ => 0.0,
            });
        }
    }
    if port_free {
        let at_truth = sample(&loads);
        for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
            columns.push(vec![axis; points]);
            gradient.push(0.0);
        }
        for axis in [Vector3::y(), Vector3::z()] {
            columns.push(at_truth.iter().map(|p| axis.cross(p)).collect());
            gradient.push(0.0);
        }
    }
    let p = columns.len();
    let weight = STEREO_NOISE_MM.map(|s| 1.0 / (s * s));
    let fisher = DMatrix::from_fn(p, p, |r, c| {
        (0..points)
            .map(|j| {
                (0..3)
                    .map(|x| columns[r][j][x] * columns[c][j][x] * weight[x])
                    .sum::<f64>()
            })
            .sum()
    });
    let g = nalgebra::DVector::from_vec(gradient);
    let covariance = fisher.cholesky().expect("identifiable").inverse();
    Bound {
        insertion_force_n: g.dot(&(&covariance * &g)).sqrt(),
        loci_mm: locus_columns
            .iter()
            .map(|&c| covariance[(c, c)].sqrt())
            .collect(),
    }
}

/// Cramer-Rao bounds (1 sigma) of one frame.
struct Bound {
    /// The insertion force's, N.
    insertion_force_n: f64,
    /// Each free locus's (the loads off the tip, in order), mm.
    loci_mm: Vec<f64>,
}

/// What the acceptance frames carry: the Cramer-Rao bound of the insertion
/// force on the 12 cases of the acceptance test below. With the port's pose
/// free an efficient unbiased estimator's mean absolute error
/// (sqrt(2 / pi) sigma) is 0.041 N, above the 0.03 N: a near-port
/// load's bend is what a free port tangent absorbs (0.061 N for one 0.21 N
/// load at 34 % of the length, 0.009 N with the port known). With the port
/// known it is 0.012 N: that target is a calibrated port's. The loci's
/// bounds are 0.2-37 mm; 15 of the 24 loads' exceed 5 % of the length
/// (3 mm), port free or known, so no estimator places every load within
/// 5 % on these frames.
#[test]
fn the_acceptance_frames_bound_an_unbiased_estimator_above_30_mn_only_with_the_port_free() {
    let (mut free, mut known) = (Vec::new(), Vec::new());
    let (mut loci_free, mut loci_known) = (Vec::new(), Vec::new());
    for (case_index, spec) in random_specs(42, 12, 60.0).iter().enumerate() {
        let (port_free, port_known) = (
            insertion_force_crb_n(60.0, spec, true),
            insertion_force_crb_n(60.0, spec, false),
        );
        free.push(port_free.insertion_force_n);
        known.push(port_known.insertion_force_n);
        loci_free.extend_from_slice(&port_free.loci_mm);
        loci_known.extend_from_slice(&port_known.loci_mm);
        eprintln!(
            "case {case_index}: {} loads, CRB sigma port free {:.4} N, loci {:.1?} mm; port known {:.4} N, loci {:.1?} mm",
            spec.len(),
            free[case_index],
            port_free.loci_mm,
            known[case_index],
            port_known.loci_mm
        );
        // The port's pose is information: knowing it never loosens the bound.
        assert!(known[case_index] <= free[case_index] * (1.0 + 1e-9));
    }
    let mae =
        |v: &[f64]| (2.0 / std::f64::consts::PI).sqrt() * v.iter().sum::<f64>() / v.len() as f64;
    let (free, known) = (mae(&free), mae(&known));
    eprintln!("efficient unbiased MAE: port free {free:.4} N, port known {known:.4} N");
    assert!(free > 0.03, "port free: {free} N");
    assert!(known < 0.03, "port known: {known} N");
    // The loci: how many of the 24 loads an efficient unbiased estimator
    // places farther than 5 % of the length (3 mm) on average. 15 loads
    // have a locus bound above 3 mm with the port free and 15 with it
    // known: on two- and three-load frames under this noise most loci are
    // not carried by the points, whatever the port.
    let (misses_free, misses_known) = (
        expected_misses(&loci_free, 3.0),
        expected_misses(&loci_known, 3.0),
    );
    eprintln!(
        "expected loci farther than 3 mm, of 24: port free {misses_free:.1}, port known {misses_known:.1}"
    );
    assert!(misses_free > 8.0 && misses_known > 7.0);
}

/// The expected number of Gaussian locus errors of standard deviations
/// `sigmas_mm` that exceed `limit_mm` in magnitude (sampled, seeded).
fn expected_misses(sigmas_mm: &[f64], limit_mm: f64) -> f64 {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let draws = 20_000;
    sigmas_mm
        .iter()
        .map(|sigma| {
            let over = (0..draws)
                .filter(|_| {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    (z * sigma).abs() > limit_mm
                })
                .count();
            over as f64 / draws as f64
        })
        .sum()
}

/// A long insertion touches more walls than a short segment: up to
/// 200 mm the search keeps its four contacts, beyond one per 50 mm (the
/// rig's left-subclavian run has 7 on 540 mm; capped at four balance read
/// its last 30 s at 0.59 N MAE, with the cap 0.24 N over the whole run;
/// the rig's six contacts on 280 mm, 35-70 mm apart, need one per 50 mm:
/// one per 60 mm read the nine runs of seeds 1, 7, 11 at 0.191 N mean MAE,
/// one per 50 mm at 0.178 N).
/// The contacts' onset and separation stay in s up to 250 mm and 300 mm,
/// then hold at 25 mm and 30 mm: on ten rig runs (seeds 1, 2, 7, 11, the
/// three scenarios) a tenth of the length read 0.23-0.25 N MAE, these
/// 0.14-0.19 N (bca seed 11: 0.31 N).
#[test]
fn a_long_catheter_may_have_more_contacts_than_a_short_one() {
    let options = BalanceOptions::new(EI, 0.034);
    for (length_mm, cap, s_min, separation) in [
        (60.0, 4, 0.1, 0.1),
        (200.0, 4, 0.1, 0.1),
        (240.0, 5, 0.1, 0.1),
        (300.0, 6, 25.0 / 300.0, 0.1),
        (540.0, 11, 25.0 / 540.0, 30.0 / 540.0),
    ] {
        let adapted = options.for_length(length_mm);
        assert_eq!(adapted.max_contacts, cap, "{length_mm} mm");
        assert!((adapted.s_min - s_min).abs() < 1e-12, "{length_mm} mm");
        assert!(
            (adapted.min_separation - separation).abs() < 1e-12,
            "{length_mm} mm"
        );
    }
    assert_eq!(options.for_length(f64::NAN), options);
}

/// The previous frame's contacts, where the catheter still is, start the
/// search: each maps to the arc length nearest it (a contact 10 mm off the
/// catheter to none), and a search started from the true contacts reads
/// the acceptance frames no worse than one from none (it keeps whichever
/// set the points support better).
#[test]
fn the_previous_frames_contacts_start_the_search() {
    let (mut cold, mut warm) = (Vec::new(), Vec::new());
    for (case_index, spec) in random_specs(42, 12, 60.0).iter().enumerate() {
        let case = loaded_case(60.0, spec, Some(STEREO_NOISE_MM), 100 + case_index as u64);
        let shape = fit(&case.points, &FitOptions::default()).unwrap();
        let mut options = BalanceOptions::new(EI, 0.034).for_length(case.length_mm);
        let truth = true_base_force(&case).norm();
        cold.push((estimate(&shape, &options).insertion_force_n - truth).abs());
        let on_rod: Vec<(f64, Vector3<f64>)> = case
            .loads
            .iter()
            .map(|l| {
                (
                    l.s_mm / case.length_mm,
                    shape.sample(l.s_mm / case.length_mm).position_mm,
                )
            })
            .collect();
        options.previous_contacts_mm = on_rod.iter().map(|(_, x)| *x).collect();
        let loci = tracked_loci(&shape, &options);
        let expected: Vec<f64> = on_rod
            .iter()
            .map(|(s, _)| *s)
            .filter(|&s| s >= options.s_min)
            .collect();
        assert!(loci.len() <= expected.len(), "{loci:?} from {expected:?}");
        for s in &loci {
            assert!(
                expected
                    .iter()
                    .any(|e| (e - s).abs() * case.length_mm <= 1.5),
                "case {case_index}: locus {s} not near {expected:?}"
            );
        }
        warm.push((estimate(&shape, &options).insertion_force_n - truth).abs());
        // Off the catheter: nothing to track.
        options.previous_contacts_mm = on_rod
            .iter()
            .map(|(s, x)| x + shape.sample(*s).frame.d2 * 10.0)
            .collect();
        assert!(tracked_loci(&shape, &options).is_empty());
    }
    let mae = |e: &[f64]| e.iter().sum::<f64>() / e.len() as f64;
    eprintln!("cold MAE {:.4} N, warm {:.4} N", mae(&cold), mae(&warm));
    assert!(
        mae(&warm) <= mae(&cold) + 1e-3,
        "warm {} N, cold {} N",
        mae(&warm),
        mae(&cold)
    );
}

/// Long catheters under light loads, their noise correlated along the
/// curve over 5 mm (the bench's long frames, 250-1000 mm): the fit
/// follows the noise, and its curvature sampled at the stations aliases
/// into a row of opposite loads. The moments as cell means alias less:
/// less than half the error, within 50 mN on average. Not the default
/// (see [`BalanceOptions::cell_means`]).
#[test]
fn cell_means_keep_correlated_noise_from_aliasing_into_loads() {
    let (mut point_errors, mut cell_errors) = (Vec::new(), Vec::new());
    for length_mm in [250.0, 400.0, 600.0, 1000.0] {
        let scale = (60.0f64 / length_mm).powi(2);
        for (k, spec) in random_specs(42, 6, length_mm).into_iter().enumerate() {
            let spec: Vec<LoadSpec> = spec
                .iter()
                .map(|&(s, f, phi)| (s, f * scale, phi))
                .collect();
            let seed = 42 + k as u64 + length_mm as u64;
            let mut case = loaded_case(length_mm, &spec, None, seed);
            case.points =
                crate::synthetic::correlated_noise(&case.points, length_mm / 399.0, 5.0, seed);
            let truth = true_base_force(&case).norm();
            let shape = fit(&case.points, &FitOptions::default()).unwrap();
            let options = BalanceOptions::new(EI, 0.034);
            let point = estimate(&shape, &options).insertion_force_n;
            let cells = BalanceOptions {
                cell_means: true,
                ..options
            };
            let cell = estimate(&shape, &cells).insertion_force_n;
            point_errors.push((point - truth).abs());
            cell_errors.push((cell - truth).abs());
        }
    }
    let mean = |e: &[f64]| e.iter().sum::<f64>() / e.len() as f64;
    let (point, cell) = (mean(&point_errors), mean(&cell_errors));
    eprintln!("mean error: point values {point:.4} N, cell means {cell:.4} N");
    assert!(
        cell < 0.5 * point && cell < 0.05,
        "{cell_errors:?} against {point_errors:?}"
    );
}
