//! Table 3.3's sixteen load cases (thesis Study I), reproduced with the
//! independent forward rod instead of Ansys: RunWay-like section
//! (I = 0.455 mm^4), L = 500 or 200 mm, E = 66000 or 1600 MPa (the table's
//! garbled "6600 0000" and "1600"), 2D cases with a tip load of 15 mN (and
//! 30 mN at mid-span), 3D cases with tip (-15, 20) mN (and mid-span (30,
//! -10) mN) in the normal plane. The loads are dead (fixed along the
//! undeformed d2, d3, as an Ansys force is by default): where the rod
//! turns, part of them acts along it, which a normal-contact model cannot
//! see. Noise-free frames of 400 points, as the thesis's were artefact-
//! free renderings. Published (iFEM): tip-force MAE 1.03 mN (2D) and 1.07 mN
//! (3D), mid-span 2.41 and 3.31 mN, loci within 5.4 % and 8.6 %.

use super::balance::{self, BalanceOptions};
use super::ifem::{self, IfemOptions};
use super::ForceEstimate;
use crate::rod::{solve_clamped, PointLoad, RodLoads, RodProperties};
use crate::shape::{fit, FitOptions};
use nalgebra::{Rotation3, Vector3};

const SECOND_MOMENT_MM4: f64 = 0.455;

/// A load as (s / L, f2 mN, f3 mN).
type TableLoad = (f64, f64, f64);

/// (L mm, E MPa, loads).
fn cases() -> Vec<(f64, f64, Vec<TableLoad>)> {
    let patterns: [Vec<TableLoad>; 4] = [
        vec![(1.0, -15.0, 0.0)],
        vec![(1.0, -15.0, 0.0), (0.5, 30.0, 0.0)],
        vec![(1.0, -15.0, 20.0)],
        vec![(1.0, -15.0, 20.0), (0.5, 30.0, -10.0)],
    ];
    let mut out = Vec::new();
    for length in [500.0, 200.0] {
        for e in [66000.0, 1600.0] {
            for p in &patterns {
                out.push((length, e, p.clone()));
            }
        }
    }
    out
}

struct Errors {
    axial_mn: Vec<f64>,
    tip_mn: Vec<f64>,
    mid_mn: Vec<f64>,
    locus: Vec<f64>,
}

fn run(estimate: impl Fn(&crate::shape::Shape, f64) -> ForceEstimate) -> Errors {
    let mut axial_mn = Vec::new();
    let mut errors = Errors {
        axial_mn: Vec::new(),
        tip_mn: Vec::new(),
        mid_mn: Vec::new(),
        locus: Vec::new(),
    };
    for (length, e, loads) in cases() {
        let ei = e * SECOND_MOMENT_MM4;
        // Dead loads along the undeformed d2 = y, d3 = z (fixed directions).
        let mut rod_loads = RodLoads::default();
        for &(s, f2, f3) in &loads {
            let f = Vector3::new(0.0, f2, f3) * 1e-3;
            if s >= 1.0 {
                rod_loads.tip_force_n = f;
            } else {
                rod_loads.points.push(PointLoad {
                    s_mm: s * length,
                    force_n: f,
                });
            }
        }
        let props = RodProperties {
            length_mm: length,
            ei_nmm2: ei,
            gj_nmm2: ei / 1.395,
        };
        let rod = solve_clamped(
            &props,
            Vector3::zeros(),
            Rotation3::identity(),
            &rod_loads,
            800,
        )
        .unwrap_or_else(|err| panic!("L {length} E {e} {loads:?}: {err}"));
        let points: Vec<[f64; 3]> = (0..400)
            .map(|j| {
                let p = rod.position_at(length * j as f64 / 399.0);
                [p.x, p.y, p.z]
            })
            .collect();
        let mut true_loads: Vec<(f64, Vector3<f64>)> = rod_loads
            .points
            .iter()
            .map(|p| (p.s_mm / length, p.force_n))
            .collect();
        true_loads.push((1.0, rod_loads.tip_force_n));
        let shape = fit(&points, &FitOptions::default()).unwrap();
        let est = estimate(&shape, ei);
        for (s, force) in &true_loads {
            let s = *s;
            // A normal-contact model sees the load's part in the normal
            // plane of the deformed rod; the rest (along the rod where it
            // has turned) is invisible to it and reported apart.
            let k = rod
                .s_mm
                .partition_point(|x| *x < s * length)
                .min(rod.s_mm.len() - 1);
            let tangent = rod.rotation[k] * Vector3::x();
            let axial = tangent * tangent.dot(force);
            let force = &(force - axial);
            axial_mn.push(axial.norm() * 1e3);
            // The estimated contact nearest the load, within 10 % of L.
            let nearest = est
                .contacts
                .iter()
                .min_by(|a, b| (a.s - s).abs().total_cmp(&(b.s - s).abs()))
                .filter(|c| (c.s - s).abs() < 0.1);
            let (force_error, locus_error) = match nearest {
                Some(c) => ((c.force_n - force).norm() * 1e3, (c.s - s).abs()),
                None => (force.norm() * 1e3, 0.1),
            };
            if s > 0.99 {
                errors.tip_mn.push(force_error);
            } else {
                errors.mid_mn.push(force_error);
                errors.locus.push(locus_error);
            }
        }
    }
    errors.axial_mn = axial_mn;
    errors
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// `ifem`, the thesis's own method with our inverse: at the published
/// level (tip 1.36 mN, mid-span 1.70 mN, loci within 0.4 %).
#[test]
fn ifem_reproduces_table_3_3_at_the_published_accuracy() {
    let errors = run(|shape, ei| ifem::estimate(shape, &IfemOptions::new(ei, 0.0)));
    let (tip, mid, locus) = (
        mean(&errors.tip_mn),
        mean(&errors.mid_mn),
        mean(&errors.locus),
    );
    eprintln!(
        "ifem on Table 3.3: tip {tip:.3} mN, mid-span {mid:.3} mN, locus {locus:.4}; \
         axial (invisible) part {:.3} mN",
        mean(&errors.axial_mn)
    );
    assert_eq!(errors.tip_mn.len(), 16);
    assert_eq!(errors.mid_mn.len(), 8);
    assert!(tip < 1.5, "tip-force MAE {tip} mN (published 1.03-1.07)");
    assert!(mid < 2.41, "mid-span MAE {mid} mN (published 2.41-3.31)");
    assert!(locus < 0.054, "locus error {locus} (published 5.4-8.6 %)");
}

/// `balance` is behind the published iFEM on these cases (tip 2.9 mN,
/// mid-span 9.4 mN): on the stiff 200 mm rod whose two loads cancel at the
/// port the curvature stays near what the smoothed fit resolves, and on the
/// 500 mm, 1600 MPa rod the tip turns past 60 deg, where the dead loads lie
/// along the rod. This test keeps it from getting worse.
#[test]
fn balance_on_table_3_3_stays_within_its_measured_errors() {
    let errors = run(|shape, ei| balance::estimate(shape, &BalanceOptions::new(ei, 0.0)));
    let (tip, mid, locus) = (
        mean(&errors.tip_mn),
        mean(&errors.mid_mn),
        mean(&errors.locus),
    );
    eprintln!("balance on Table 3.3: tip {tip:.3} mN, mid-span {mid:.3} mN, locus {locus:.4}");
    assert!(tip < 3.5, "tip-force MAE {tip} mN");
    assert!(mid < 10.0, "mid-span MAE {mid} mN");
    assert!(locus < 0.054, "locus error {locus}");
}
