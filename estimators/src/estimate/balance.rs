//! `balance`, the product's default estimator: the moment balance along the
//! whole rod (NOTES.md: the well-posed form of iCORD's Eq. 73-76).
//!
//! For a Kirchhoff rod the internal moment at s is m(s) = EI d1 x c''(s)
//! (bending; twist is not visible from a centerline) and equals the moment
//! about c(s) of every load distal to s (plus a tip moment, when a steerable
//! catheter applies one). For given contact loci the forces enter linearly,
//! so the search is over loci only:
//! 1. evaluate the measured moment's two normal-plane components at J
//!    arc lengths;
//! 2. precompute, for every candidate locus, the two columns of its normal
//!    force components (moment arms);
//! 3. add loci greedily (the candidate that lowers the residual most) while
//!    the Bayesian information criterion improves; the sample size is the
//!    shape fit's effective degrees of freedom (the J evaluations are
//!    correlated through the fit), so noise does not buy contacts;
//! 4. refine each locus by golden-section search; solve the final forces by
//!    QR; propagate the residual to an uncertainty of the insertion force
//!    and add the stiffness's relative uncertainty.
//!
//! Contacts are normal forces, plus, when the previous frame is known
//! (`BalanceOptions::friction`), kinetic friction mu |f_n| against the
//! material velocity (`estimate::friction`), iterated with the normal
//! forces since its moments enter the balance.

use super::friction::Friction;
use super::moment_balance::{
    bic, curvature_resolution_per_mm, effective_samples, pairs_significant,
    point_load_columns as columns, summarize, Balance, FittedLoads, Station, MIN_CONTACT_FORCE_N,
};
use super::{Contact, ForceEstimate};
use crate::shape::Shape;
use nalgebra::{DMatrix, DVector, Vector3};

/// Settings of [`estimate`].
#[derive(Debug, Clone, PartialEq)]
pub struct BalanceOptions {
    /// Bending stiffness EI, N*mm^2.
    pub ei_nmm2: f64,
    /// Its relative 1-sigma uncertainty.
    pub ei_rel_uncertainty: f64,
    /// Most contacts considered.
    pub max_contacts: usize,
    /// Candidate loci (evenly spaced in s, the tip included).
    pub candidates: usize,
    /// Arc lengths where the balance is evaluated.
    pub evaluations: usize,
    /// The balance is evaluated over [s_min, s_max] and contacts are sought
    /// above s_min: a fitted centerline's curvature is least certain at its
    /// ends (the shape tests verify it over [0.1, 0.95]).
    pub s_min: f64,
    pub s_max: f64,
    /// Smallest distance between two contacts, in s (two loads closer than
    /// this are one contact patch).
    pub min_separation: f64,
    /// A known tip moment (steerable catheters), N*mm, world frame.
    pub tip_moment_nmm: Option<Vector3<f64>>,
    /// Kinetic friction along the material velocity (needs the previous
    /// frame); None: frictionless contacts.
    pub friction: Option<Friction>,
}

impl BalanceOptions {
    pub fn new(ei_nmm2: f64, ei_rel_uncertainty: f64) -> BalanceOptions {
        BalanceOptions {
            ei_nmm2,
            ei_rel_uncertainty,
            max_contacts: 4,
            candidates: 60,
            evaluations: 120,
            s_min: 0.1,
            s_max: 0.95,
            min_separation: 0.1,
            tip_moment_nmm: None,
            friction: None,
        }
    }
}

/// Least squares of the stacked blocks; returns (coefficients, RSS).
fn solve(blocks: &[&DMatrix<f64>], rhs: &DVector<f64>) -> Option<(DVector<f64>, f64)> {
    if blocks.is_empty() {
        return Some((DVector::zeros(0), rhs.norm_squared()));
    }
    let a = DMatrix::from_fn(rhs.len(), 2 * blocks.len(), |r, c| {
        blocks[c / 2][(r, c % 2)]
    });
    let b = DMatrix::from_column_slice(rhs.len(), 1, rhs.as_slice());
    let x = crate::shape::lstsq::solve_qr(a.clone(), b)?
        .column(0)
        .into_owned();
    let rss = (a * &x - rhs).norm_squared();
    Some((x, rss))
}

/// Whether every contact of a solution is significant: force above the
/// resolution and above `SIGNIFICANCE` standard deviations of its estimate
/// (a pair of large opposite forces that only fits noise is not).
fn all_significant(
    blocks: &[&DMatrix<f64>],
    x: &DVector<f64>,
    rss: f64,
    n_eff: f64,
    scale: f64,
) -> bool {
    let p = x.len();
    let a = DMatrix::from_fn(blocks[0].nrows(), p, |r, c| blocks[c / 2][(r, c % 2)]);
    (0..p / 2).all(|k| x[2 * k].hypot(x[2 * k + 1]) >= MIN_CONTACT_FORCE_N)
        && pairs_significant(&a, x, rss, n_eff, scale)
}

/// Estimates the contact forces of one fitted frame.
pub fn estimate(shape: &Shape, options: &BalanceOptions) -> ForceEstimate {
    let ei = options.ei_nmm2;
    let tip_moment = options.tip_moment_nmm.unwrap_or_else(Vector3::zeros);
    let j = options.evaluations.max(4);
    let balance = Balance::measure(shape, ei, &tip_moment, options.s_min, options.s_max, j);

    let locus_at = |sigma: f64| Station::at(shape, sigma);
    let candidates: Vec<_> = (1..=options.candidates)
        .map(|k| options.s_min + (1.0 - options.s_min) * k as f64 / options.candidates as f64)
        .map(locus_at)
        .collect();
    let blocks: Vec<DMatrix<f64>> = candidates.iter().map(|c| columns(&balance, c)).collect();

    // Greedy selection under BIC.
    let n_eff = effective_samples(shape);
    let scale = (2 * j) as f64 / n_eff;
    // Below the curvature resolution of a fitted centerline (1e-5 / mm) no
    // contact explains anything: floor the residual there.
    let rss_floor = (2 * j) as f64 * (ei * curvature_resolution_per_mm(shape)).powi(2);
    let criterion = |rss: f64, k: usize| bic(rss.max(rss_floor) / scale, n_eff, 2 * k);
    let min_gap = options.min_separation;
    let mut chosen: Vec<usize> = Vec::new();
    let mut best_rss = balance.rhs.norm_squared();
    let mut best_bic = criterion(best_rss, 0);
    while chosen.len() < options.max_contacts {
        let mut step: Option<(usize, f64)> = None;
        for c in 0..candidates.len() {
            if chosen
                .iter()
                .any(|&k| (candidates[k].s - candidates[c].s).abs() < min_gap)
            {
                continue;
            }
            let set: Vec<&DMatrix<f64>> = chosen
                .iter()
                .chain(std::iter::once(&c))
                .map(|&i| &blocks[i])
                .collect();
            if let Some((x, rss)) = solve(&set, &balance.rhs) {
                if step.is_none_or(|(_, r)| rss < r)
                    && all_significant(&set, &x, rss.max(rss_floor), n_eff, scale)
                {
                    step = Some((c, rss));
                }
            }
        }
        let Some((c, rss)) = step else { break };
        let b = criterion(rss, chosen.len() + 1);
        if b >= best_bic {
            break;
        }
        chosen.push(c);
        best_rss = rss;
        best_bic = b;
    }

    // Refine each locus (golden section within one candidate spacing).
    let spacing = (1.0 - options.s_min) / options.candidates as f64;
    let mut loci: Vec<f64> = chosen.iter().map(|&c| candidates[c].s).collect();
    let mut loci_blocks: Vec<DMatrix<f64>> = chosen.iter().map(|&c| blocks[c].clone()).collect();
    for _pass in 0..2 {
        for i in 0..loci.len() {
            let rss_at = |sigma: f64, loci_blocks: &Vec<DMatrix<f64>>| {
                let trial = columns(&balance, &locus_at(sigma));
                let set: Vec<&DMatrix<f64>> = loci_blocks
                    .iter()
                    .enumerate()
                    .map(|(k, b)| if k == i { &trial } else { b })
                    .collect();
                solve(&set, &balance.rhs).map_or(f64::INFINITY, |(_, r)| r)
            };
            // Stay a minimum gap away from the other loci.
            let others: Vec<f64> = loci
                .iter()
                .enumerate()
                .filter(|(k, _)| *k != i)
                .map(|(_, &s)| s)
                .collect();
            let mut lo = (loci[i] - spacing).max(options.s_min + 1e-6);
            let mut hi = (loci[i] + spacing).min(1.0);
            for &o in &others {
                if o < loci[i] {
                    lo = lo.max(o + min_gap);
                } else {
                    hi = hi.min(o - min_gap);
                }
            }
            if hi <= lo {
                continue;
            }
            for _ in 0..20 {
                let a = lo + 0.382 * (hi - lo);
                let b = lo + 0.618 * (hi - lo);
                if rss_at(a, &loci_blocks) < rss_at(b, &loci_blocks) {
                    hi = b;
                } else {
                    lo = a;
                }
            }
            let sigma = 0.5 * (lo + hi);
            if rss_at(sigma, &loci_blocks) < rss_at(loci[i], &loci_blocks) {
                loci[i] = sigma;
                loci_blocks[i] = columns(&balance, &locus_at(sigma));
            }
        }
    }

    // Drop contacts that refinement left below the resolution, weakest first.
    let (x, rss) = loop {
        let set: Vec<&DMatrix<f64>> = loci_blocks.iter().collect();
        let (x, rss) =
            solve(&set, &balance.rhs).unwrap_or((DVector::zeros(2 * loci.len()), best_rss));
        let weakest = (0..loci.len())
            .map(|k| (k, x[2 * k].hypot(x[2 * k + 1])))
            .filter(|(_, f)| *f < MIN_CONTACT_FORCE_N)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match weakest {
            Some((k, _)) => {
                loci.remove(k);
                loci_blocks.remove(k);
            }
            None => break (x, rss),
        }
    };
    // Friction from the material velocity: it depends on the normal forces,
    // and its moments enter the balance, so iterate (a few fixed-point
    // passes; it is a small correction to the bending).
    let mut friction = vec![Vector3::zeros(); loci.len()];
    let (x, rss) = match &options.friction {
        None => (x, rss),
        Some(model) => {
            let set: Vec<&DMatrix<f64>> = loci_blocks.iter().collect();
            let tangents: Vec<Vector3<f64>> =
                loci.iter().map(|s| shape.sample(*s).frame.d1).collect();
            let frictionless = (x.clone(), rss);
            let mut current = (x, rss);
            let mut converged = false;
            for _ in 0..8 {
                let normal = |k: usize| {
                    let st = locus_at(loci[k]);
                    st.d2 * current.0[2 * k] + st.d3 * current.0[2 * k + 1]
                };
                let next: Vec<Vector3<f64>> = (0..loci.len())
                    .map(|k| model.force_n(loci[k], &tangents[k], &normal(k)))
                    .collect();
                let change = next
                    .iter()
                    .zip(&friction)
                    .map(|(a, b)| (a - b).norm())
                    .fold(0.0, f64::max);
                friction = next;
                let mut rhs = balance.rhs.clone();
                for (k, sigma) in loci.iter().enumerate() {
                    let c = locus_at(*sigma).position;
                    for (row, st) in balance.stations.iter().enumerate() {
                        if *sigma > st.s {
                            let m = (c - st.position).cross(&friction[k]);
                            rhs[2 * row] -= m.dot(&st.d2);
                            rhs[2 * row + 1] -= m.dot(&st.d3);
                        }
                    }
                }
                if let Some(solved) = solve(&set, &rhs) {
                    current = solved;
                }
                if change < 1e-6 {
                    converged = true;
                    break;
                }
            }
            // An ill-conditioned frame can feed the friction back into ever
            // larger normal forces: then report the frictionless estimate.
            let total = |x: &DVector<f64>| x.norm();
            if converged && total(&current.0) < 3.0 * total(&frictionless.0) + 0.1 {
                current
            } else {
                friction = vec![Vector3::zeros(); loci.len()];
                frictionless
            }
        }
    };
    let mut unit_forces = Vec::with_capacity(2 * loci.len());
    let contacts: Vec<Contact> = loci
        .iter()
        .enumerate()
        .map(|(k, &sigma)| {
            let Station {
                position: c,
                d2: n1,
                d3: n2,
                ..
            } = locus_at(sigma);
            unit_forces.extend([n1, n2]);
            Contact {
                s: sigma,
                position_mm: c,
                force_n: n1 * x[2 * k] + n2 * x[2 * k + 1] + friction[k],
            }
        })
        .collect();
    let port = shape.sample(0.0).position_mm;
    let moment_about_port_nmm = contacts
        .iter()
        .map(|c| (c.position_mm - port).cross(&c.force_n))
        .sum();
    let design = DMatrix::from_fn(balance.rows(), 2 * loci.len(), |r, c| {
        loci_blocks[c / 2][(r, c % 2)]
    });
    let mut estimate = summarize(
        shape,
        FittedLoads {
            contacts,
            moment_about_port_nmm,
            design,
            unit_forces,
            rss,
            tip_from_s: 1.0 - spacing,
            residual_nmm: None,
        },
        n_eff,
        options.ei_rel_uncertainty,
        &tip_moment,
    );
    estimate.friction_n = friction.iter().sum();
    estimate
}

#[cfg(test)]
mod tests;
