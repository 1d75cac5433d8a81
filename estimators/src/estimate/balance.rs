//! `balance`, the product's default estimator: the moment balance along the
//! whole rod (NOTES.md: the well-posed form of iCORD's Eq. 73-76).
//!
//! For a Kirchhoff rod the internal moment at s is m(s) = EI d1 x c''(s)
//! (bending; twist is not visible from a centerline) and equals the moment
//! about c(s) of every load distal to s (plus a tip moment, when a steerable
//! catheter applies one). For given contact loci the forces enter linearly,
//! so the search is over loci only:
//! 1. evaluate the measured moment's two normal-plane components at J
//!    arc lengths over [s_min, s_max];
//! 2. measure the balance's misfit in positions (`PositionMetric`): a
//!    moment misfit is a curvature misfit, integrated twice along the
//!    fitted centerline it is the position misfit of the loaded rod
//!    against the fitted one, the port's position and tangent free. Stereo
//!    noise is white in the points, not in their second derivative, so this
//!    is the norm in which the fit's evidence is weighed (with the
//!    rest it took the MAE on the 24 forward-rod frames of `bench` from
//!    0.074 to 0.063 N);
//! 3. precompute, for every candidate locus, the two columns of its normal
//!    force components (moment arms, in that norm);
//! 4. add loci greedily (the candidate that lowers the misfit most), refine
//!    every locus by golden-section search after each addition, and keep
//!    the addition while it pays its BIC price, the variance the points'
//!    noise (or, when larger, the misfit over the fit's effective samples:
//!    correlated noise), and every force stays significant; report the
//!    last set that explained more of the measured moment than the one
//!    before; then drop, one at a time, a contact whose removal (the
//!    others refined) costs less than its BIC price;
//! 5. every least-squares solve is the MAP estimate under a zero-mean
//!    Gaussian prior on each force component ([`CONTACT_FORCE_PRIOR_N`]):
//!    a ridge of the row variance over the prior's. It replaced a guard
//!    that refused any set explaining less than 3/4 of the measured
//!    moment, which kept the rig's image frames from inventing force by
//!    reading none of them (on the forward-rod frames the guard cost
//!    accuracy);
//! 6. solve the final forces; propagate the noise to an
//!    uncertainty of the insertion force and add the stiffness's relative
//!    uncertainty.
//!
//! Contacts are normal forces, plus, when the previous frame is known
//! (`BalanceOptions::friction`), kinetic friction mu |f_n| against the
//! material velocity (`estimate::friction`), iterated with the normal
//! forces since its moments enter the balance.

use super::friction::{self, Friction, FrictionPoint};
use super::moment_balance::{
    contacts_significant, effective_samples, point_load_columns as columns, summarize, Balance,
    FittedLoads, ForceSpread, PortPrior, PositionMetric, Station, MIN_CONTACT_FORCE_N,
};
use super::{Contact, ForceEstimate};
use crate::catheter::TipCurve;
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
    /// Arc lengths where the balance is evaluated (evenly over [s_min, s_max]).
    pub evaluations: usize,
    /// The balance is evaluated over [s_min, s_max] and contacts are sought
    /// above s_min: a fitted centerline is least certain at its ends (the
    /// shape tests verify its curvature over [0.1, 0.95]), and in the
    /// position norm a wild end would pass for a large load near the port.
    /// With a port prior the balance runs from the port (s = 0).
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
    /// What is known of the port's pose (a fixed introducer: from its
    /// calibration, or pooled over the frames so far); None: free.
    pub port: Option<PortPrior>,
    /// A pre-curved tip (its rest curvature is not a load).
    pub tip_curve: Option<TipCurve>,
}

impl BalanceOptions {
    pub fn new(ei_nmm2: f64, ei_rel_uncertainty: f64) -> BalanceOptions {
        BalanceOptions {
            ei_nmm2,
            ei_rel_uncertainty,
            max_contacts: 4,
            candidates: 60,
            evaluations: 60,
            s_min: 0.1,
            s_max: 1.0,
            min_separation: 0.1,
            tip_moment_nmm: None,
            friction: None,
            port: None,
            tip_curve: None,
        }
    }
}

/// The blocks side by side (rows x 2 per block).
fn stacked(blocks: &[&DMatrix<f64>]) -> DMatrix<f64> {
    let rows = blocks.first().map_or(0, |b| b.nrows());
    DMatrix::from_fn(rows, 2 * blocks.len(), |r, c| blocks[c / 2][(r, c % 2)])
}

/// The prior on each contact force component, N (1 sigma, zero mean): the
/// RCI forces the thesis cites stay under 0.3 N (Sec. 3.3, [62]); a
/// magnitude above 0.6 N then has prior probability exp(-2) = 14 %, above
/// 1.2 N 0.03 %. It costs a well-measured contact little (its posterior
/// sigma is 0.01-0.02 N: a shrinkage under 0.5 %) and keeps the balance
/// from buying a shape error with a pair of large opposite forces, whose
/// difference is all the points determine (the simulated rig's image
/// points: 2-12 N pairs without it). 0.5 N read the rig's image frames at
/// 0.33 N MAE (truth mean 0.40 N), 0.25 N cost the forward-rod frames
/// 0.003 N.
pub const CONTACT_FORCE_PRIOR_N: f64 = 0.3;

/// Least squares of the stacked blocks under the ridge `ridge` (the row
/// variance over the force prior's: the MAP estimate under
/// [`CONTACT_FORCE_PRIOR_N`]); returns (coefficients, penalised RSS:
/// misfit plus ridge |x|^2). The normal equations by Cholesky (at most
/// eight unknowns over a few hundred rows, columns of one scale), QR on
/// the rows augmented by sqrt(ridge) I when they are not positive.
fn solve(blocks: &[&DMatrix<f64>], rhs: &DVector<f64>, ridge: f64) -> Option<(DVector<f64>, f64)> {
    if blocks.is_empty() {
        return Some((DVector::zeros(0), rhs.norm_squared()));
    }
    let p = 2 * blocks.len();
    let column = |c: usize| blocks[c / 2].column(c % 2);
    let gram = DMatrix::from_fn(p, p, |r, c| {
        column(r).dot(&column(c)) + if r == c { ridge } else { 0.0 }
    });
    let projections = DVector::from_fn(p, |r, _| column(r).dot(rhs));
    if let Some(cholesky) = gram.clone().cholesky() {
        let x = cholesky.solve(&projections);
        let rss = (rhs.norm_squared() - projections.dot(&x)).max(0.0);
        // Cancellation leaves rss meaningless below ~1e-12 of |rhs|^2: then
        // evaluate it directly.
        if rss > 1e-9 * rhs.norm_squared() {
            return Some((x, rss));
        }
    }
    let a = stacked(blocks);
    let n = rhs.len();
    let augmented = DMatrix::from_fn(n + p, p, |r, c| {
        if r < n {
            a[(r, c)]
        } else if r - n == c {
            ridge.sqrt()
        } else {
            0.0
        }
    });
    let b = DMatrix::from_fn(n + p, 1, |r, _| if r < n { rhs[r] } else { 0.0 });
    let x = crate::shape::lstsq::solve_qr(augmented, b)?
        .column(0)
        .into_owned();
    let rss = (a * &x - rhs).norm_squared() + ridge * x.norm_squared();
    Some((x, rss))
}

/// Independent observations in the position misfit: three coordinates per
/// effective parameter of the shape fit, less the five free rigid motions.
fn position_samples(shape: &Shape) -> f64 {
    1.5 * effective_samples(shape) - 5.0
}

/// The variance to give each row of the position misfit, mm^2: the points'
/// per-axis noise (the fit's estimate, or its residual when that is larger:
/// a noise-free frame is limited by how well the curve model follows the
/// rod), times stations / points, since the misfit samples at `stations`
/// arc lengths a curve fitted to `points` points (the least-squares
/// covariance of a load is then the one the points themselves would give).
fn row_variance_mm2(shape: &Shape, stations: usize) -> f64 {
    let noise = shape
        .report
        .noise_estimate_mm
        .max(shape.report.residual_rms_mm / 3f64.sqrt())
        .max(1e-5);
    let points = shape.report.points_used.max(1) as f64;
    noise * noise * stations as f64 / points
}

/// A set of loci the greedy search accepted: loci, their columns, the
/// position RSS and the moment RSS.
type Accepted = (Vec<f64>, Vec<DMatrix<f64>>, f64, f64);

/// Refines each locus in turn (two passes of golden-section search within
/// one candidate `spacing`, at least `min_gap` from the others), keeping a
/// move only when it lowers `rss_of` (the penalised RSS of a set of blocks).
fn refine_loci(
    loci: &mut [f64],
    loci_blocks: &mut [DMatrix<f64>],
    column: &dyn Fn(f64) -> DMatrix<f64>,
    rss_of: &dyn Fn(&[&DMatrix<f64>]) -> f64,
    spacing: f64,
    s_min: f64,
    min_gap: f64,
) {
    for _pass in 0..2 {
        for i in 0..loci.len() {
            let rss_at = |trial: &DMatrix<f64>, loci_blocks: &[DMatrix<f64>]| {
                let set: Vec<&DMatrix<f64>> = loci_blocks
                    .iter()
                    .enumerate()
                    .map(|(k, b)| if k == i { trial } else { b })
                    .collect();
                rss_of(&set)
            };
            let mut lo = (loci[i] - spacing).max(s_min + 1e-6);
            let mut hi = (loci[i] + spacing).min(1.0);
            for (k, &o) in loci.iter().enumerate() {
                if k == i {
                    continue;
                }
                if o < loci[i] {
                    lo = lo.max(o + min_gap);
                } else {
                    hi = hi.min(o - min_gap);
                }
            }
            if hi <= lo {
                continue;
            }
            let current = rss_at(&loci_blocks[i].clone(), loci_blocks);
            let (mut a, mut b) = (lo + 0.382 * (hi - lo), lo + 0.618 * (hi - lo));
            let (mut fa, mut fb) = (
                rss_at(&column(a), loci_blocks),
                rss_at(&column(b), loci_blocks),
            );
            for _ in 0..16 {
                if fa < fb {
                    hi = b;
                    (b, fb) = (a, fa);
                    a = lo + 0.382 * (hi - lo);
                    fa = rss_at(&column(a), loci_blocks);
                } else {
                    lo = a;
                    (a, fa) = (b, fb);
                    b = lo + 0.618 * (hi - lo);
                    fb = rss_at(&column(b), loci_blocks);
                }
            }
            // The bracket's ends too: the tip (s = 1) is a common locus.
            let mut best = if fa < fb { (a, fa) } else { (b, fb) };
            for end in [lo, hi] {
                if end == 1.0 {
                    let f = rss_at(&column(end), loci_blocks);
                    if f < best.1 {
                        best = (end, f);
                    }
                }
            }
            if best.1 < current {
                loci[i] = best.0;
                loci_blocks[i] = column(best.0);
            }
        }
    }
}

/// Estimates the contact forces of one fitted frame.
pub fn estimate(shape: &Shape, options: &BalanceOptions) -> ForceEstimate {
    let ei = options.ei_nmm2;
    let tip_moment = options.tip_moment_nmm.unwrap_or_else(Vector3::zeros);
    let j = options.evaluations.max(4);
    let s_max = options.s_max.clamp(options.s_min + 0.1, 1.0);
    // With the port's pose known the balance runs from the port: the prior
    // pins what the fit's proximal end cannot.
    let s_from = if options.port.is_some() {
        0.0
    } else {
        options.s_min
    };
    let balance = Balance::measure(shape, ei, &tip_moment, s_from, s_max, j);
    let variance = row_variance_mm2(shape, j);
    let ridge = variance / (CONTACT_FORCE_PRIOR_N * CONTACT_FORCE_PRIOR_N);
    // A pre-curved tip's rest moment EI u0 over its distal length, in an
    // unknown plane: two free components (the fitted frame turns little
    // along a planar curve).
    // A curve over fewer than two stations bends nothing they see (its
    // integrated columns vanish, and projecting their arbitrary direction
    // out would remove signal): left out.
    let rest = options.tip_curve.and_then(|curve| {
        let from_s = 1.0 - curve.length_mm / shape.length_mm();
        let on_curve = balance.stations.iter().filter(|st| st.s >= from_s).count();
        (on_curve >= 2).then(|| {
            DMatrix::from_fn(balance.rows(), 2, |r, c| {
                let station = &balance.stations[r / 2];
                f64::from(station.s >= from_s && r % 2 == c)
            })
        })
    });
    let metric = PositionMetric::new(
        &balance,
        shape.length_mm() * (s_max - s_from),
        ei,
        options.port.as_ref().map(|p| (p, variance)),
        rest.as_ref(),
    );
    let rhs = metric.positions_of(&balance.rhs);
    let locus_at = |sigma: f64| Station::at(shape, sigma);
    let weighed = |sigma: f64| metric.positions(&columns(&balance, &locus_at(sigma)));

    let candidates: Vec<_> = (1..=options.candidates)
        .map(|k| options.s_min + (1.0 - options.s_min) * k as f64 / options.candidates as f64)
        .map(locus_at)
        .collect();
    let blocks: Vec<DMatrix<f64>> = candidates
        .iter()
        .map(|c| metric.positions(&columns(&balance, c)))
        .collect();

    // Greedy selection under BIC, every locus refined after each addition.
    // BIC with the noise known: chi-square plus ln(observations) per
    // parameter (three coordinates per point).
    let rows = metric.rows();
    let observations = 3.0 * shape.report.points_used.max(2) as f64;
    // The variance a model's residual implies over the fit's effective
    // samples, when larger than the noise's (noise correlated along the
    // curve, or a shape no load pattern explains): then a contact has to
    // explain more than that residual to be kept.
    let n_eff = position_samples(shape);
    let variance_given = |rss: f64, k: usize| variance.max(rss / (n_eff - (2 * k) as f64).max(1.0));
    let min_gap = options.min_separation;
    let spacing = (1.0 - options.s_min) / options.candidates as f64;
    let refine = |loci: &mut Vec<f64>, loci_blocks: &mut Vec<DMatrix<f64>>| {
        refine_loci(
            loci,
            loci_blocks,
            &weighed,
            &|set| solve(set, &rhs, ridge).map_or(f64::INFINITY, |(_, r)| r),
            spacing,
            options.s_min,
            min_gap,
        )
    };
    // The moment balance's own misfit (N*mm, 2 J rows) of a solution.
    let moment_misfit = |loci: &[f64], x: &DVector<f64>| {
        let mut misfit = -balance.rhs.clone();
        for (k, sigma) in loci.iter().enumerate() {
            let block = columns(&balance, &locus_at(*sigma));
            misfit += block.column(0) * x[2 * k] + block.column(1) * x[2 * k + 1];
        }
        misfit
    };
    // Its sum of squares (N^2 mm^2): a contact must explain the measured
    // curvature too, not only positions (a shape artefact the position norm
    // would buy with large opposite forces).
    let moment_rss = |loci: &[f64], x: &DVector<f64>| {
        let mut misfit = moment_misfit(loci, x);
        if let Some(rest) = &rest {
            // Less its best rest-curvature part, which is free.
            if let Some(r) = crate::shape::lstsq::solve_qr(
                rest.clone(),
                DMatrix::from_column_slice(misfit.len(), 1, misfit.as_slice()),
            ) {
                misfit -= rest * r.column(0);
            }
        }
        misfit.norm_squared()
    };
    let unloaded_moment_rss = moment_rss(&[], &DVector::zeros(0));
    // Every accepted set, the newest the current one, to fall back on.
    let mut accepted: Vec<Accepted> = vec![(
        Vec::new(),
        Vec::new(),
        rhs.norm_squared(),
        unloaded_moment_rss,
    )];
    let mut last_good = 0;
    loop {
        let (loci, loci_blocks, best_rss, _) = accepted.last().expect("the unloaded set");
        let best_rss = *best_rss;
        if loci.len() >= options.max_contacts {
            break;
        }
        let mut step: Option<(usize, f64)> = None;
        for c in 0..candidates.len() {
            if loci.iter().any(|&s| (s - candidates[c].s).abs() < min_gap) {
                continue;
            }
            let set: Vec<&DMatrix<f64>> = loci_blocks
                .iter()
                .chain(std::iter::once(&blocks[c]))
                .collect();
            if let Some((_, rss)) = solve(&set, &rhs, ridge) {
                if step.is_none_or(|(_, r)| rss < r) {
                    step = Some((c, rss));
                }
            }
        }
        let Some((c, _)) = step else { break };
        let mut trial = loci.clone();
        let mut trial_blocks = loci_blocks.clone();
        trial.push(candidates[c].s);
        trial_blocks.push(blocks[c].clone());
        refine(&mut trial, &mut trial_blocks);
        let set: Vec<&DMatrix<f64>> = trial_blocks.iter().collect();
        let Some((x, rss)) = solve(&set, &rhs, ridge) else {
            break;
        };
        // BIC with the variance known: chi-square plus ln(observations)
        // per parameter.
        let sigma2 = variance_given(rss, trial.len());
        if (best_rss - rss) / sigma2 <= 2.0 * observations.ln()
            || !contacts_significant(
                &stacked(&set),
                &x,
                sigma2,
                ForceSpread::AlongForce,
                MIN_CONTACT_FORCE_N,
            )
        {
            break;
        }
        let trial_moment_rss = moment_rss(&trial, &x);
        accepted.push((trial, trial_blocks, rss, trial_moment_rss));
        if trial_moment_rss < accepted[last_good].3 {
            last_good = accepted.len() - 1;
        } else if accepted.len() - 1 > last_good + 1 {
            // Two additions without explaining more of the curvature.
            break;
        }
    }
    // The last set that explained more of the measured curvature than the
    // one before it (an addition may not and the next make up for it: a
    // single load's best fit to a two-load shape; two that do not are a
    // shape artefact bought with large opposite forces).
    let (mut loci, mut loci_blocks, mut best_rss, _) = accepted.swap_remove(last_good);

    // Backward elimination: a contact whose removal (the rest refined)
    // costs less than its BIC price goes (a greedy addition can become
    // redundant once later loci settle).
    while loci.len() > 1 {
        let sigma2 = variance_given(best_rss, loci.len());
        let mut removal: Option<(Vec<f64>, Vec<DMatrix<f64>>, f64)> = None;
        for k in 0..loci.len() {
            let (mut l, mut b) = (loci.clone(), loci_blocks.clone());
            l.remove(k);
            b.remove(k);
            refine(&mut l, &mut b);
            let set: Vec<&DMatrix<f64>> = b.iter().collect();
            let Some((_, r)) = solve(&set, &rhs, ridge) else {
                continue;
            };
            if (r - best_rss) / sigma2 <= 2.0 * observations.ln()
                && removal.as_ref().is_none_or(|(_, _, rr)| r < *rr)
            {
                removal = Some((l, b, r));
            }
        }
        let Some((l, b, r)) = removal else { break };
        loci = l;
        loci_blocks = b;
        best_rss = r;
    }

    // Drop contacts below the resolution, weakest first, refining the rest.
    let (x, rss) = loop {
        let set: Vec<&DMatrix<f64>> = loci_blocks.iter().collect();
        let (x, rss) =
            solve(&set, &rhs, ridge).unwrap_or((DVector::zeros(2 * loci.len()), best_rss));
        let weakest = (0..loci.len())
            .map(|k| (k, x[2 * k].hypot(x[2 * k + 1])))
            .filter(|(_, f)| *f < MIN_CONTACT_FORCE_N)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match weakest {
            Some((k, _)) => {
                loci.remove(k);
                loci_blocks.remove(k);
                refine(&mut loci, &mut loci_blocks);
            }
            None => break (x, rss),
        }
    };
    // Friction from the material velocity: it depends on the normal forces,
    // and its moments enter the balance, so iterate (a few fixed-point
    // passes; it is a small correction to the bending).
    let (x, rss, friction) = match &options.friction {
        None => (x, rss, vec![Vector3::zeros(); loci.len()]),
        Some(model) => {
            let set: Vec<&DMatrix<f64>> = loci_blocks.iter().collect();
            let points: Vec<FrictionPoint> = loci
                .iter()
                .map(|&s| FrictionPoint::at(shape, s, Some(model)))
                .collect();
            let ((x, rss), friction) = friction::iterate(
                &balance.rhs,
                (x, rss),
                friction::point_contacts(&balance, &points),
                |moments| solve(&set, &metric.positions_of(moments), ridge),
            );
            (x, rss, friction)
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
    let design = if loci.is_empty() {
        DMatrix::zeros(rows, 0)
    } else {
        stacked(&loci_blocks.iter().collect::<Vec<_>>())
    };
    // The misfit reported is the balance's own, in moments.
    let reported_misfit = moment_misfit(&loci, &x);
    summarize(
        shape,
        FittedLoads {
            contacts,
            moment_about_port_nmm,
            design,
            unit_forces,
            rss,
            tip_from_s: 1.0 - spacing,
            residual_nmm: Some((reported_misfit.norm_squared() / balance.rows() as f64).sqrt()),
            row_variance: Some(variance),
            friction_n: friction.iter().sum(),
        },
        effective_samples(shape),
        options.ei_rel_uncertainty,
        &tip_moment,
    )
}

#[cfg(test)]
mod tests;
