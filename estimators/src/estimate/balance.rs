//! `balance`, the product's default estimator: the moment balance along the
//! whole rod (NOTES.md: the well-posed form of iCORD's Eq. 73-76).
//!
//! For a Kirchhoff rod the internal moment at s is m(s) = EI d1 x c''(s)
//! (bending; twist is not visible from a centerline) and equals the moment
//! about c(s) of every load distal to s (plus a tip moment, when a steerable
//! catheter applies one). For given contact loci the forces enter linearly,
//! so the search is over loci only:
//! 1. evaluate the measured moment's two normal-plane components at J
//!    stations from the port to s_max (`moment_balance::Balance`);
//! 2. measure the balance's misfit in positions, against the points
//!    (`PositionMetric`): a moment misfit is a curvature misfit; integrated
//!    twice along the reference centerline it is the loaded rod's position
//!    less the reference's, and the points' offsets from the reference,
//!    binned at the stations, make it the loaded rod's misfit against the
//!    points themselves (what the fit smoothed away counts). Only the
//!    normal-plane components count (a point's arc length is unknown), the
//!    tip's along the curve too; each station's rows are whitened by the
//!    points' noise covariance (stereo noise is anisotropic: 0.21 / 0.07 /
//!    0.35 mm); the port's position and tangent are free, or held by a
//!    prior (`BalanceOptions::port`);
//! 3. precompute, for every candidate locus, the two columns of its normal
//!    force components (moment arms, in that norm);
//! 4. add loci greedily (the candidate that lowers the misfit most), refine
//!    every locus by golden-section search after each addition, and keep
//!    the addition while it pays its BIC price (the variance the points'
//!    noise, or, when larger, the misfit's over its degrees of freedom:
//!    correlated noise); then exchange: move the one locus whose move to
//!    any candidate lowers the misfit most, refine, while that pays (at
//!    most [`MAX_EXCHANGES`] times); then drop, one at a time, a contact
//!    whose removal (the others refined) costs less than its BIC price,
//!    and the least significant while one is under 3 sigma along its force
//!    or 0.01 N (tested on the whole set: the first load of two leaves a
//!    misfit that would make it insignificant);
//! 5. every least-squares solve is the MAP estimate under a zero-mean
//!    Gaussian prior on each force component ([`CONTACT_FORCE_PRIOR_N`]):
//!    a ridge of the row variance over the prior's;
//! 6. linearise again about the rod the set describes ([`estimate`]: the
//!    forward rod loaded by its forces, clamped at its port pose, with its
//!    rest curvature for a pre-curved tip) and search from the set there,
//!    keeping the set whose misfit about its own rod is the lowest;
//! 7. solve the final forces; propagate the noise to an uncertainty of the
//!    insertion force, the loci free with the forces
//!    (`Selection::locus_columns`: with the forces' alone it was half the
//!    error's spread), and add the stiffness's relative uncertainty.
//!
//! Contacts are normal forces, plus, when the previous frame is known
//! (`BalanceOptions::friction`), kinetic friction mu |f_n| against the
//! material velocity (`estimate::friction`), iterated with the normal
//! forces since its moments enter the balance.

use super::friction::{self, Friction, FrictionPoint};
use super::moment_balance::{
    contact_significance, effective_samples, point_load_columns as columns, summarize, Balance,
    FittedLoads, ForceSpread, MisfitNoise, PointOffsets, PortPrior, PositionMetric, Station,
    MIN_CONTACT_FORCE_N, SIGNIFICANCE,
};
use super::port::PortPose;
use super::{Contact, ForceEstimate};
use crate::catheter::TipCurve;
use crate::rod::{
    solve_clamped_from, PointLoad, RestCurvature, RodLoads, RodProperties, RodSolution,
};
use crate::shape::Shape;
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector3};

/// Visible length per contact the search may add beyond `max_contacts`,
/// mm: a catheter through the rig's phantom touches its walls about every
/// 70 mm (7 contacts on 500 mm into the left subclavian); capped at four,
/// the balance read the insertion's last 30 s at 0.59 N MAE (truth mean
/// 0.74 N).
pub const MM_PER_CONTACT: f64 = 60.0;

/// Settings of [`estimate`].
#[derive(Debug, Clone, PartialEq)]
pub struct BalanceOptions {
    /// Bending stiffness EI, N*mm^2.
    pub ei_nmm2: f64,
    /// Its relative 1-sigma uncertainty.
    pub ei_rel_uncertainty: f64,
    /// Most contacts considered on a catheter of up to
    /// `max_contacts` x [`MM_PER_CONTACT`] visible length; a longer one
    /// may have one per [`MM_PER_CONTACT`] (see [`Self::for_length`]).
    pub max_contacts: usize,
    /// Candidate loci (evenly spaced in s, the tip included).
    pub candidates: usize,
    /// Stations where the balance is evaluated (evenly over [0, s_max]):
    /// 30 read the acceptance frames as well as 60 in half the time.
    pub evaluations: usize,
    /// Contacts are sought above s_min (a load at the port bends nothing
    /// the port's free tangent does not absorb).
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
            candidates: 40,
            evaluations: 30,
            s_min: 0.1,
            s_max: 1.0,
            min_separation: 0.1,
            tip_moment_nmm: None,
            friction: None,
            port: None,
            tip_curve: None,
        }
    }

    /// These settings for a visible catheter of `length_mm`: a contact more
    /// allowed per [`MM_PER_CONTACT`] beyond `max_contacts` of them
    /// (catheters up to 240 mm keep the default four). The settings in s
    /// stay in s: holding the port gap `s_min` and the contacts'
    /// separation to 10 mm on long insertions (0.1 of 540 mm is 54 mm,
    /// where the rig's phantom has two contacts) read the insertion's
    /// 30-35 s at 0.22 against 0.16 N, 40-42 s at 0.36 against 0.32 N.
    pub fn for_length(&self, length_mm: f64) -> BalanceOptions {
        let mut adapted = self.clone();
        if length_mm > 0.0 && length_mm.is_finite() {
            adapted.max_contacts = self
                .max_contacts
                .max((length_mm / MM_PER_CONTACT).ceil() as usize);
        }
        adapted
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
/// misfit plus ridge |x|^2). The normal equations by Cholesky (two
/// unknowns a contact over a few hundred rows, columns of one scale), QR
/// on the rows augmented by sqrt(ridge) I when they are not positive
/// ([`NormalEquations`]).
fn solve(blocks: &[&DMatrix<f64>], rhs: &DVector<f64>, ridge: f64) -> Option<(DVector<f64>, f64)> {
    if blocks.is_empty() {
        return Some((DVector::zeros(0), rhs.norm_squared()));
    }
    let equations = NormalEquations::new(blocks.to_vec(), rhs, ridge);
    equations.solve(
        equations.gram.clone(),
        equations.projections.clone(),
        || blocks.to_vec(),
    )
}

/// [`solve`] by Householder QR on the rows augmented by sqrt(ridge) I.
fn solve_augmented(
    blocks: &[&DMatrix<f64>],
    rhs: &DVector<f64>,
    ridge: f64,
) -> Option<(DVector<f64>, f64)> {
    let p = 2 * blocks.len();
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

/// The normal equations of a set of blocks against `rhs`, kept so that a
/// set differing in one block (a locus refined) or by one more (a
/// candidate added) is solved at the cost of that block's rows: O(K) dot
/// products instead of the whole Gram's O(K^2). By Cholesky, and by QR on
/// the augmented rows where that is not positive or its RSS is lost to
/// cancellation (below ~1e-12 of |rhs|^2).
struct NormalEquations<'a> {
    blocks: Vec<&'a DMatrix<f64>>,
    /// B^T B of the blocks' columns (no ridge).
    gram: DMatrix<f64>,
    /// B^T rhs.
    projections: DVector<f64>,
    rhs: &'a DVector<f64>,
    ridge: f64,
}

impl<'a> NormalEquations<'a> {
    fn new(blocks: Vec<&'a DMatrix<f64>>, rhs: &'a DVector<f64>, ridge: f64) -> Self {
        let p = 2 * blocks.len();
        let column = |c: usize| blocks[c / 2].column(c % 2);
        let mut gram = DMatrix::zeros(p, p);
        for r in 0..p {
            for c in r..p {
                let g = column(r).dot(&column(c));
                gram[(r, c)] = g;
                gram[(c, r)] = g;
            }
        }
        let projections = DVector::from_fn(p, |r, _| column(r).dot(rhs));
        NormalEquations {
            blocks,
            gram,
            projections,
            rhs,
            ridge,
        }
    }

    /// The set with block `k` replaced by `trial`.
    fn replaced(&self, k: usize, trial: &DMatrix<f64>) -> Option<(DVector<f64>, f64)> {
        let (mut gram, mut projections) = (self.gram.clone(), self.projections.clone());
        for t in 0..2 {
            let row = 2 * k + t;
            let column = trial.column(t);
            for (b, block) in self.blocks.iter().enumerate() {
                let other = if b == k { trial } else { block };
                for u in 0..2 {
                    let g = column.dot(&other.column(u));
                    gram[(row, 2 * b + u)] = g;
                    gram[(2 * b + u, row)] = g;
                }
            }
            projections[row] = column.dot(self.rhs);
        }
        self.solve(gram, projections, || {
            let mut set = self.blocks.clone();
            set[k] = trial;
            set
        })
    }

    /// The set without block `k`.
    fn removed(&self, k: usize) -> Option<(DVector<f64>, f64)> {
        let gram = self
            .gram
            .clone()
            .remove_rows(2 * k, 2)
            .remove_columns(2 * k, 2);
        let projections = self.projections.clone().remove_rows(2 * k, 2);
        self.solve(gram, projections, || {
            let mut set = self.blocks.clone();
            set.remove(k);
            set
        })
    }

    /// The set with `extra` added last.
    fn added(&self, extra: &DMatrix<f64>) -> Option<(DVector<f64>, f64)> {
        let p = self.projections.len();
        let mut gram = self.gram.clone().resize(p + 2, p + 2, 0.0);
        let mut projections = self.projections.clone().resize_vertically(p + 2, 0.0);
        for t in 0..2 {
            let column = extra.column(t);
            for (b, block) in self.blocks.iter().enumerate() {
                for u in 0..2 {
                    let g = column.dot(&block.column(u));
                    gram[(p + t, 2 * b + u)] = g;
                    gram[(2 * b + u, p + t)] = g;
                }
            }
            for u in 0..2 {
                gram[(p + t, p + u)] = column.dot(&extra.column(u));
            }
            projections[p + t] = column.dot(self.rhs);
        }
        self.solve(gram, projections, || {
            let mut set = self.blocks.clone();
            set.push(extra);
            set
        })
    }

    fn solve<'b>(
        &self,
        mut gram: DMatrix<f64>,
        projections: DVector<f64>,
        set: impl FnOnce() -> Vec<&'b DMatrix<f64>>,
    ) -> Option<(DVector<f64>, f64)>
    where
        'a: 'b,
    {
        for d in 0..gram.nrows() {
            gram[(d, d)] += self.ridge;
        }
        let rhs_norm2 = self.rhs.norm_squared();
        if let Some(cholesky) = gram.cholesky() {
            let x = cholesky.solve(&projections);
            let rss = (rhs_norm2 - projections.dot(&x)).max(0.0);
            if rss > 1e-9 * rhs_norm2 {
                return Some((x, rss));
            }
        }
        solve_augmented(&set(), self.rhs, self.ridge)
    }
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

/// The covariance the position misfit's stations are weighed by, mm^2: the
/// points' noise, plus, when the fit's residual exceeds it (a noise-free
/// frame, limited by how well the curve model follows the rod), the excess
/// isotropic (what [`row_variance_mm2`] assumes).
fn noise_covariance_mm2(shape: &Shape) -> Matrix3<f64> {
    let noise = &shape.report.noise_covariance_mm2;
    let excess = (shape.report.residual_rms_mm.powi(2) / 3.0 - noise.trace() / 3.0).max(0.0);
    noise + Matrix3::from_diagonal_element(excess)
}

/// Golden-section steps of a locus's refinement: its bracket of two
/// candidate spacings shrinks to 0.618^8 = 2 % of one (0.03 mm on 60 mm
/// with 40 candidates); 16 read the acceptance frames no better.
const GOLDEN_STEPS: usize = 8;

/// Refines each locus in turn (two passes of golden-section search within
/// one candidate `spacing`, at least `min_gap` from the others), keeping a
/// move only when it lowers the penalised RSS against `rhs` under `ridge`
/// (see [`solve`]).
#[allow(clippy::too_many_arguments)]
fn refine_loci(
    loci: &mut [f64],
    loci_blocks: &mut [DMatrix<f64>],
    column: &dyn Fn(f64) -> DMatrix<f64>,
    rhs: &DVector<f64>,
    ridge: f64,
    spacing: f64,
    s_min: f64,
    min_gap: f64,
) {
    for _pass in 0..2 {
        for i in 0..loci.len() {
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
            let best = {
                let equations = NormalEquations::new(loci_blocks.iter().collect(), rhs, ridge);
                let rss_at = |trial: &DMatrix<f64>| {
                    equations
                        .replaced(i, trial)
                        .map_or(f64::INFINITY, |(_, r)| r)
                };
                let current = rss_at(&loci_blocks[i]);
                let (mut a, mut b) = (lo + 0.382 * (hi - lo), lo + 0.618 * (hi - lo));
                let (mut fa, mut fb) = (rss_at(&column(a)), rss_at(&column(b)));
                for _ in 0..GOLDEN_STEPS {
                    if fa < fb {
                        hi = b;
                        (b, fb) = (a, fa);
                        a = lo + 0.382 * (hi - lo);
                        fa = rss_at(&column(a));
                    } else {
                        lo = a;
                        (a, fa) = (b, fb);
                        b = lo + 0.618 * (hi - lo);
                        fb = rss_at(&column(b));
                    }
                }
                // The bracket's ends too: the tip (s = 1) is a common locus.
                let mut best = if fa < fb { (a, fa) } else { (b, fb) };
                for end in [lo, hi] {
                    if end == 1.0 {
                        let f = rss_at(&column(end));
                        if f < best.1 {
                            best = (end, f);
                        }
                    }
                }
                (best.1 < current).then_some(best.0)
            };
            if let Some(s) = best {
                loci[i] = s;
                loci_blocks[i] = column(s);
            }
        }
    }
}

/// Times the balance is linearised again about the loaded rod of its
/// last solution (see [`estimate`]): one took the acceptance frames from
/// 0.041 to 0.040 N (48 frames), more changed nothing.
pub const RELINEARIZATIONS: usize = 1;

/// Step in s of the loci's derivative columns (`Selection::locus_columns`).
const LOCUS_STEP: f64 = 1e-3;

/// Removals refined per round of the backward elimination (see `select`).
const REFINED_REMOVALS: usize = 2;

/// Most locus exchanges one pass of the search takes (see `select`: with
/// the port known, the 12 acceptance frames 0.0204 -> 0.0199 N, a
/// settled port pool 0.0315 -> 0.0275 N before the pooled position along
/// the tangent; port free unchanged, 0.043 N).
const MAX_EXCHANGES: usize = 4;

/// Integration steps of the loaded rod a re-linearisation solves.
const ROD_STEPS: usize = 80;

/// The centerline the balance is linearised about: its stations (with the
/// moment measured there) and its geometry at any s.
struct Reference<'a> {
    balance: Balance,
    station: Box<dyn Fn(f64) -> Station + 'a>,
    /// Per station, the fitted centerline less this one, mm (None: this is
    /// the fitted centerline).
    shift_mm: Option<Vec<Vector3<f64>>>,
}

impl<'a> Reference<'a> {
    /// The fitted centerline, its moment EI u.
    fn fit(shape: &'a Shape, ei: f64, tip_moment: &Vector3<f64>, s: (f64, f64), j: usize) -> Self {
        Reference {
            balance: Balance::measure(shape, ei, tip_moment, s.0, s.1, j),
            station: Box::new(move |sigma| Station::near(shape, sigma)),
            shift_mm: None,
        }
    }

    /// A solved rod from `like`'s first station to the tip: its own
    /// bending moment EI u (its elastic moment, and the rest moment
    /// `rest_nmm` from `rest_from_s`: so the loads and rest it was solved
    /// with balance it exactly), the stations at the same s as `like`'s.
    fn rod(
        shape: &Shape,
        rod: RodSolution,
        tip_moment: &Vector3<f64>,
        like: &Balance,
        rest: Option<(f64, [f64; 2])>,
    ) -> Self {
        let length = shape.length_mm();
        let from = like.stations[0].s;
        let j = like.stations.len();
        let mut stations = Vec::with_capacity(j);
        let mut rhs = DVector::zeros(2 * j);
        let mut shift = Vec::with_capacity(j);
        for (k, fitted) in like.stations.iter().enumerate() {
            let (station, moment) = rod_station(&rod, fitted.s, from, length);
            let rest_here = rest.filter(|(from_s, _)| fitted.s >= *from_s);
            let [r2, r3] = rest_here.map_or([0.0; 2], |(_, r)| r);
            rhs[2 * k] = (moment - tip_moment).dot(&station.d2) + r2;
            rhs[2 * k + 1] = (moment - tip_moment).dot(&station.d3) + r3;
            shift.push(fitted.position - station.position);
            stations.push(station);
        }
        Reference {
            balance: Balance { stations, rhs },
            station: Box::new(move |sigma| rod_station(&rod, sigma, from, length).0),
            shift_mm: Some(shift),
        }
    }
}

/// The station at normalised arc length `sigma` of a catheter of
/// `length_mm` whose part from `from` is the rod (position by Hermite
/// interpolation, frame by slerp between nodes), and the rod's internal
/// moment there (linear between nodes), N*mm.
fn rod_station(
    rod: &RodSolution,
    sigma: f64,
    from: f64,
    length_mm: f64,
) -> (Station, Vector3<f64>) {
    let s = ((sigma - from) * length_mm).clamp(0.0, *rod.s_mm.last().expect("nodes"));
    let k = rod
        .s_mm
        .partition_point(|&x| x <= s)
        .clamp(1, rod.s_mm.len() - 1);
    let (s0, s1) = (rod.s_mm[k - 1], rod.s_mm[k]);
    let t = if s1 > s0 {
        ((s - s0) / (s1 - s0)).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let rotation = rod.rotation[k - 1].slerp(&rod.rotation[k], t);
    let moment = rod.moment_nmm[k - 1] * (1.0 - t) + rod.moment_nmm[k] * t;
    (
        Station {
            s: sigma,
            position: rod.position_at(s),
            d2: rotation * Vector3::y(),
            d3: rotation * Vector3::z(),
        },
        moment,
    )
}

/// What one pass of the search chose, in its reference's terms.
struct Selection {
    loci: Vec<f64>,
    /// The loci's position-misfit blocks (the design).
    blocks: Vec<DMatrix<f64>>,
    /// Normal components (2 per locus, along the reference's d2, d3).
    x: DVector<f64>,
    rss: f64,
    /// Each contact's friction, N.
    friction: Vec<Vector3<f64>>,
    /// Each contact's station on the reference.
    stations: Vec<Station>,
    /// The model's port pose less the reference's (see
    /// [`PositionMetric::pose_correction`]).
    pose: [f64; 5],
    /// The rest moment of a pre-curved tip (components along the
    /// reference's d2, d3, N*mm; the reference's and this pass's).
    rest_nmm: Option<[f64; 2]>,
    /// The RSS of the start loci (refined), when the pass had any: the
    /// misfit about this reference of the set it was built from.
    start_rss: Option<f64>,
    /// The RSS of no contacts.
    unloaded_rss: f64,
    /// Per locus off the tip, the misfit's derivative in its locus (its
    /// blocks' derivative times its forces, per unit s): the loci are
    /// estimated with the forces, and their freedom is part of the forces'
    /// uncertainty.
    locus_columns: Vec<DVector<f64>>,
}

/// Where a pass of the search starts.
#[derive(Clone, Copy)]
enum Start<'a> {
    /// From no contacts.
    Unloaded,
    /// From these loci, refined, then adding and removing contacts.
    From(&'a [f64]),
    /// These loci, refined, only: their RSS about this reference.
    Validate(&'a [f64]),
}

/// A pre-curved tip's rest moment EI u0 over its distal length, in an
/// unknown plane: two free components (2 J rows; the fitted frame turns
/// little along a planar curve). A curve over fewer than two stations
/// bends nothing they see (its integrated columns vanish, and projecting
/// their arbitrary direction out would remove signal): left out.
fn rest_columns(
    shape: &Shape,
    options: &BalanceOptions,
    balance: &Balance,
) -> Option<DMatrix<f64>> {
    rest_onset(shape, options, balance).map(|from_s| {
        DMatrix::from_fn(balance.rows(), 2, |r, c| {
            let station = &balance.stations[r / 2];
            f64::from(station.s >= from_s && r % 2 == c)
        })
    })
}

/// Where a pre-curved tip's rest curvature starts, in s, when it spans
/// two or more of `balance`'s stations (see [`rest_columns`]).
fn rest_onset(shape: &Shape, options: &BalanceOptions, balance: &Balance) -> Option<f64> {
    options.tip_curve.and_then(|curve| {
        let from_s = 1.0 - curve.length_mm / shape.length_mm();
        let on_curve = balance.stations.iter().filter(|st| st.s >= from_s).count();
        (on_curve >= 2).then_some(from_s)
    })
}

/// The BIC price of a contact in chi-square units: ln(observations) per
/// parameter, two normal components (three coordinates per point).
fn bic_price(shape: &Shape) -> f64 {
    2.0 * (3.0 * shape.report.points_used.max(2) as f64).ln()
}

impl Selection {
    /// Each contact's total force on the catheter (normal and friction), N.
    fn forces(&self) -> Vec<Vector3<f64>> {
        self.stations
            .iter()
            .enumerate()
            .map(|(k, st)| st.d2 * self.x[2 * k] + st.d3 * self.x[2 * k + 1] + self.friction[k])
            .collect()
    }
}

/// Where the model of a selection starts, and its tangent there: the
/// reference's first station moved by the selection's pose. Along the
/// tangent the misfit (normal components only) barely sees a translation:
/// its coefficient is noise, and the base is not moved by it.
fn model_base(reference: &Reference, selection: &Selection) -> Option<PortPose> {
    let base = reference.balance.stations[0];
    let tangent = base.d2.cross(&base.d3);
    let [dx, dy, dz, tilt2, tilt3] = selection.pose;
    let d1 = (tangent + base.d2.cross(&tangent) * tilt2 + base.d3.cross(&tangent) * tilt3)
        .try_normalize(1e-12)?;
    let shift = Vector3::new(dx, dy, dz);
    let shift = shift - tangent * shift.dot(&tangent);
    Some(PortPose {
        position_mm: base.position + shift,
        tangent: d1,
    })
}

/// The rod a selection describes: the fitted catheter from the balance's
/// first station (the port, or s_min with the port free) clamped at the
/// model's pose there, under its contact forces as dead loads (and the tip
/// moment).
fn loaded_rod(
    shape: &Shape,
    reference: &Reference,
    selection: &Selection,
    ei: f64,
    tip_moment: &Vector3<f64>,
    rest: Option<(f64, [f64; 2])>,
) -> Option<RodSolution> {
    let base = reference.balance.stations[0];
    let from = base.s;
    let tangent = base.d2.cross(&base.d3);
    let PortPose {
        position_mm: position,
        tangent: d1,
    } = model_base(reference, selection)?;
    // The misfit's rigid motions move the loaded rod as a whole, its
    // contact forces (normal to it) with it: the tilt turns them too. The
    // material frame starts on the reference's (a rest curvature's plane
    // is given in it).
    let tilt = Rotation3::rotation_between(&tangent, &d1).unwrap_or_else(Rotation3::identity);
    let rotation = tilt * Rotation3::from_basis_unchecked(&[tangent, base.d2, base.d3]);
    let length = shape.length_mm();
    let rod_length = length * (1.0 - from);
    let forces: Vec<Vector3<f64>> = selection.forces().iter().map(|f| tilt * f).collect();
    let loads = RodLoads {
        points: selection
            .loci
            .iter()
            .zip(&forces)
            .map(|(&sigma, force_n)| PointLoad {
                s_mm: ((sigma - from) * length).clamp(0.0, rod_length),
                force_n: *force_n,
            })
            .collect(),
        tip_moment_nmm: *tip_moment,
        ..RodLoads::default()
    };
    // The shooting starts from the loads' moment about the base on the
    // reference (tilted like them): nearly the solution.
    let guess = selection
        .stations
        .iter()
        .zip(&forces)
        .map(|(st, f)| (tilt * (st.position - base.position)).cross(f))
        .sum::<Vector3<f64>>()
        + tip_moment;
    let props = RodProperties {
        length_mm: rod_length,
        ei_nmm2: ei,
        gj_nmm2: ei / 1.395,
    };
    let rest = rest.map(|(from_s, [r2, r3])| RestCurvature {
        from_s_mm: ((from_s - from) * length).clamp(0.0, rod_length),
        u0_per_mm: Vector3::new(0.0, r2 / ei, r3 / ei),
    });
    let rod = solve_clamped_from(
        &props,
        position,
        rotation,
        &loads,
        ROD_STEPS,
        Some(guess),
        rest.as_ref(),
    )
    .ok()?;
    rod.position_mm
        .iter()
        .all(|p| p.iter().all(|c| c.is_finite()))
        .then_some(rod)
}

/// Estimates the contact forces of one fitted frame.
///
/// The search runs first about the fitted centerline, then, [`RELINEARIZATIONS`]
/// times, about the rod its solution describes (loaded by its forces,
/// clamped at its port pose, with its rest curvature for a pre-curved tip),
/// from that solution's loci: a misfit linearised about the fit neglects
/// the loads' geometric stiffness, the moment F x dc a load makes on the
/// fit's own position error dc, of the order of F L^2 / EI times that error
/// (0.3 N on 60 mm of a 716 N*mm^2 catheter: 1.5 times); about a rod in
/// equilibrium with nearly the right loads the neglected term is of second
/// order. Each set is scored by its misfit about the rod it describes (one
/// more linearisation, refitting its forces there) plus its BIC price, and
/// the best is reported: a step that overshoots (large deflections, a port
/// tilt misjudged by the fit's linearisation) is not taken. The points are
/// measured from that rod; for a pre-curved tip the fitted centerline
/// stands for them ([`PointOffsets::of_fit`]).
pub fn estimate(shape: &Shape, options: &BalanceOptions) -> ForceEstimate {
    estimate_with_port(shape, options).0
}

/// [`estimate`], and the port pose its model has: where the loaded rod
/// that explains the points starts and its tangent there (None when the
/// balance starts beyond the port, a pre-curved tip measured against the
/// fit with the port free).
pub fn estimate_with_port(
    shape: &Shape,
    options: &BalanceOptions,
) -> (ForceEstimate, Option<PortPose>) {
    let options = &options.for_length(shape.length_mm());
    let ei = options.ei_nmm2;
    let tip_moment = options.tip_moment_nmm.unwrap_or_else(Vector3::zeros);
    let j = options.evaluations.max(4);
    let s_max = options.s_max.clamp(options.s_min + 0.1, 1.0);
    // The points the misfit is measured against; for a pre-curved tip the
    // fitted centerline (against the points a noise-free rest shape, whose
    // curvature step the fit smooths by 7 um, read as a 0.34 N load at
    // the port).
    let from_port = Reference::fit(shape, ei, &tip_moment, (0.0, s_max), j);
    // A pre-curved tip's onset (its rest moment is estimated with the loads
    // and carried into the rod). The stations from s_min are as dense, so
    // it spans two of theirs too.
    let rest_from_s = rest_onset(shape, options, &from_port.balance);
    let against_points = rest_from_s.is_none();
    // The balance runs from the port when the misfit is the points' (the
    // fit's least certain ends do not enter it: from s_min it read 48
    // acceptance-like frames at 0.072 against 0.061 N) or a prior holds the
    // port; against the fit with the port free, from s_min (a wild end
    // would pass for a large load at the port: 2.1-2.8 N on the rig's lsa
    // run from the port).
    let fit = if against_points || options.port.is_some() {
        from_port
    } else {
        Reference::fit(shape, ei, &tip_moment, (options.s_min, s_max), j)
    };
    let points = if against_points {
        PointOffsets::bin(&fit.balance, shape.point_residuals())
            .or_else(|| Some(PointOffsets::of_fit(&fit.balance)))
    } else {
        Some(PointOffsets::of_fit(&fit.balance))
    };
    let variance = row_variance_mm2(shape, j);
    // Sets are compared by their misfit about the rod they describe, in
    // noise units, plus the BIC price of their contacts.
    let price = bic_price(shape);
    let score = |rss: f64, contacts: usize| rss / variance + price * contacts as f64;
    let first = select(shape, options, &fit, points.as_ref(), Start::Unloaded);
    let unloaded_score = score(first.unloaded_rss, 0);
    let mut model_port = model_base(&fit, &first);
    let mut selection = first;
    {
        let mut reference: Option<Reference> = None;
        // The best validated set so far, its score and its model's base.
        let mut best: Option<(Selection, f64, Option<PortPose>)> = None;
        // With friction the rod pass read the pushed frames worse (0.071 ->
        // 0.094 N, one frame 0.7 N off): friction's fixed point and the
        // relinearisation do not yet go together; the set is only
        // validated.
        let passes = if options.friction.is_some() {
            0
        } else {
            RELINEARIZATIONS
        };
        for pass in 0..=passes {
            if selection.loci.is_empty() && rest_from_s.is_none() {
                // About the unloaded straight rod the fit's linearisation
                // is exact.
                if best.as_ref().is_none_or(|(_, b, _)| unloaded_score < *b) {
                    best = None;
                    model_port = model_base(reference.as_ref().unwrap_or(&fit), &selection);
                }
                break;
            }
            let rest = rest_from_s.zip(selection.rest_nmm);
            let current = reference.as_ref().unwrap_or(&fit);
            let Some(rod) = loaded_rod(shape, current, &selection, ei, &tip_moment, rest) else {
                break;
            };
            let next = Reference::rod(shape, rod, &tip_moment, &fit.balance, rest);
            let shifted = points
                .as_ref()
                .zip(next.shift_mm.as_ref())
                .map(|(p, shift)| p.shifted(shift));
            // The last pass only validates the set before it.
            let start = if pass == passes {
                Start::Validate(&selection.loci)
            } else {
                Start::From(&selection.loci)
            };
            let next_selection = select(shape, options, &next, shifted.as_ref(), start);
            let Some(validated) = next_selection.start_rss else {
                break;
            };
            let validated = score(validated, selection.loci.len());
            if best.as_ref().is_some_and(|(_, b, _)| validated > *b) {
                // The linearisation overshot: keep the best set.
                break;
            }
            let base = model_base(current, &selection);
            best = Some((selection, validated, base));
            selection = next_selection;
            reference = Some(next);
        }
        if let Some((b, _, base)) = best {
            selection = b;
            model_port = base;
        }
    }
    let forces = selection.forces();
    let contacts: Vec<Contact> = selection
        .loci
        .iter()
        .zip(&selection.stations)
        .zip(&forces)
        .map(|((&sigma, station), force)| Contact {
            s: sigma,
            position_mm: station.position,
            force_n: *force,
        })
        .collect();
    // The loci's columns come last; they move no force.
    let unit_forces = selection
        .stations
        .iter()
        .flat_map(|st| [st.d2, st.d3])
        .chain(selection.locus_columns.iter().map(|_| Vector3::zeros()))
        .collect();
    let port = shape.sample(0.0).position_mm;
    let moment_about_port_nmm = contacts
        .iter()
        .map(|c| (c.position_mm - port).cross(&c.force_n))
        .sum();
    let design = if selection.loci.is_empty() {
        DMatrix::zeros(3 * j, 0)
    } else {
        let forces = stacked(&selection.blocks.iter().collect::<Vec<_>>());
        let loci = selection.locus_columns.len();
        let mut design = forces
            .clone()
            .resize_horizontally(forces.ncols() + loci, 0.0);
        for (c, column) in selection.locus_columns.iter().enumerate() {
            design.set_column(forces.ncols() + c, column);
        }
        design
    };
    // The misfit reported is the balance's own on the fitted centerline,
    // in moments.
    let reported_misfit = world_moment_misfit(&fit, &selection.loci, &forces);
    let spacing = (1.0 - options.s_min) / options.candidates as f64;
    let model_port = model_port.filter(|_| fit.balance.stations[0].s == 0.0);
    let estimate = summarize(
        shape,
        FittedLoads {
            contacts,
            moment_about_port_nmm,
            design,
            unit_forces,
            rss: selection.rss,
            tip_from_s: 1.0 - spacing,
            residual_nmm: Some((reported_misfit.norm_squared() / fit.balance.rows() as f64).sqrt()),
            row_variance: Some(variance),
            friction_n: selection.friction.iter().sum(),
        },
        effective_samples(shape),
        options.ei_rel_uncertainty,
        &tip_moment,
    );
    (estimate, model_port)
}

/// The moments (2 J rows of the fitted centerline's balance, N*mm) of
/// forces `forces_n` at `loci` on the fitted centerline, less the measured.
fn world_moment_misfit(fit: &Reference, loci: &[f64], forces_n: &[Vector3<f64>]) -> DVector<f64> {
    let mut misfit = -fit.balance.rhs.clone();
    for (&sigma, force) in loci.iter().zip(forces_n) {
        let at = (fit.station)(sigma);
        misfit += fit.balance.point_force_moments(sigma, &at.position, force);
    }
    misfit
}

/// One pass of the search (steps 2-6 of the module doc) about `reference`,
/// the points measured from it by `points`, the search started from the
/// loci `start` (none: from the unloaded rod).
fn select(
    shape: &Shape,
    options: &BalanceOptions,
    reference: &Reference,
    points: Option<&PointOffsets>,
    start: Start,
) -> Selection {
    let ei = options.ei_nmm2;
    let balance = &reference.balance;
    let j = balance.stations.len();
    let s_from = balance.stations[0].s;
    let s_max = balance.stations[j - 1].s;
    let variance = row_variance_mm2(shape, j);
    let ridge = variance / (CONTACT_FORCE_PRIOR_N * CONTACT_FORCE_PRIOR_N);
    let rest = rest_columns(shape, options, balance);
    let metric = PositionMetric::new(
        balance,
        shape.length_mm() * (s_max - s_from),
        ei,
        &MisfitNoise {
            row_variance_mm2: variance,
            covariance_mm2: noise_covariance_mm2(shape),
        },
        options.port.as_ref(),
        rest.as_ref(),
        points,
    );
    let rhs = metric.positions_of(&balance.rhs);
    let locus_at = |sigma: f64| (reference.station)(sigma);
    let weighed = |sigma: f64| metric.positions(&columns(balance, &locus_at(sigma)));

    // Greedy selection under BIC, every locus refined after each addition.
    let price = bic_price(shape);
    // The variance a model's residual implies, when larger than the
    // noise's (noise correlated along the curve, or a shape no load
    // pattern explains): then a contact has to explain more than that
    // residual to be kept. Measured against the points the residual has
    // a degree of freedom per row less the free motions; against the fit
    // alone, three per effective parameter of the fit.
    let n_eff = if points.is_some_and(|p| p.from_points) {
        metric.observed_rows() as f64 - 5.0
    } else {
        position_samples(shape)
    };
    let variance_given = |rss: f64, k: usize| variance.max(rss / (n_eff - (2 * k) as f64).max(1.0));
    let min_gap = options.min_separation;
    let spacing = (1.0 - options.s_min) / options.candidates as f64;
    let refine = |loci: &mut Vec<f64>, loci_blocks: &mut Vec<DMatrix<f64>>| {
        refine_loci(
            loci,
            loci_blocks,
            &weighed,
            &rhs,
            ridge,
            spacing,
            options.s_min,
            min_gap,
        )
    };
    // The current set: loci, their blocks, the RSS. About a loaded rod the
    // search goes on from its loads (the linearisation is good near them,
    // not about the unloaded rod).
    let unloaded_rss = rhs.norm_squared();
    let (mut loci, mut loci_blocks, mut best_rss) = (Vec::new(), Vec::new(), unloaded_rss);
    // The set a pass starts from, about this reference: none is the
    // unloaded rod's RSS.
    let mut start_rss = (!matches!(start, Start::Unloaded)).then_some(unloaded_rss);
    let (start_loci, search) = match start {
        Start::Unloaded => (&[][..], true),
        Start::From(l) => (l, true),
        Start::Validate(l) => (l, false),
    };
    if !start_loci.is_empty() {
        let mut l = start_loci.to_vec();
        let mut b: Vec<DMatrix<f64>> = l.iter().map(|&s| weighed(s)).collect();
        if search {
            refine(&mut l, &mut b);
        }
        let set: Vec<&DMatrix<f64>> = b.iter().collect();
        if let Some((_, rss)) = solve(&set, &rhs, ridge) {
            (loci, loci_blocks, best_rss) = (l, b, rss);
            start_rss = Some(rss);
        }
    }
    if !search {
        return Selection {
            loci,
            blocks: loci_blocks,
            x: DVector::zeros(0),
            rss: best_rss,
            friction: Vec::new(),
            stations: Vec::new(),
            pose: [0.0; 5],
            rest_nmm: None,
            start_rss,
            unloaded_rss,
            locus_columns: Vec::new(),
        };
    }
    let candidates: Vec<_> = (1..=options.candidates)
        .map(|k| options.s_min + (1.0 - options.s_min) * k as f64 / options.candidates as f64)
        .map(locus_at)
        .collect();
    let blocks: Vec<DMatrix<f64>> = candidates
        .iter()
        .map(|c| metric.positions(&columns(balance, c)))
        .collect();
    // From a set the search only refines and removes (adding about a
    // loaded rod never paid on the forward-rod frames).
    while matches!(start, Start::Unloaded | Start::From(&[])) && loci.len() < options.max_contacts {
        let mut step: Option<(usize, f64)> = None;
        let equations = NormalEquations::new(loci_blocks.iter().collect(), &rhs, ridge);
        for c in 0..candidates.len() {
            if loci.iter().any(|&s| (s - candidates[c].s).abs() < min_gap) {
                continue;
            }
            if let Some((_, rss)) = equations.added(&blocks[c]) {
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
        let Some((_, rss)) = solve(&set, &rhs, ridge) else {
            break;
        };
        // BIC with the variance known: chi-square plus ln(observations)
        // per parameter.
        let sigma2 = variance_given(rss, trial.len());
        if (best_rss - rss) / sigma2 <= price {
            break;
        }
        (loci, loci_blocks, best_rss) = (trial, trial_blocks, rss);
    }

    // Exchange: the greedy additions can settle in a local optimum (a
    // load near the tip taken first, the second placed to make up for it);
    // the move of one locus to any candidate that lowers the RSS most is
    // taken, the set refined, while that pays.
    for _ in 0..MAX_EXCHANGES {
        let equations = NormalEquations::new(loci_blocks.iter().collect(), &rhs, ridge);
        let mut step: Option<(usize, usize, f64)> = None;
        for k in 0..loci.len() {
            for c in 0..candidates.len() {
                let s = candidates[c].s;
                if (s - loci[k]).abs() <= spacing
                    || loci
                        .iter()
                        .enumerate()
                        .any(|(i, &o)| i != k && (o - s).abs() < min_gap)
                {
                    continue;
                }
                if let Some((_, rss)) = equations.replaced(k, &blocks[c]) {
                    if step.is_none_or(|(_, _, r)| rss < r) {
                        step = Some((k, c, rss));
                    }
                }
            }
        }
        let Some((k, c, rss)) = step else { break };
        if rss >= best_rss {
            break;
        }
        let (mut trial, mut trial_blocks) = (loci.clone(), loci_blocks.clone());
        trial[k] = candidates[c].s;
        trial_blocks[k] = blocks[c].clone();
        refine(&mut trial, &mut trial_blocks);
        let set: Vec<&DMatrix<f64>> = trial_blocks.iter().collect();
        let Some((_, rss)) = solve(&set, &rhs, ridge) else {
            break;
        };
        if rss >= best_rss {
            break;
        }
        (loci, loci_blocks, best_rss) = (trial, trial_blocks, rss);
    }

    // Backward elimination: a contact whose removal (the rest refined)
    // costs less than its BIC price goes (a greedy addition can become
    // redundant once later loci settle). The removals are ranked by their
    // RSS with the rest where they are, and only the best
    // [`REFINED_REMOVALS`] are refined (refining every one cost K^2 locus
    // refinements a round: on 500 mm of catheter with 9 contacts most of
    // the search).
    while loci.len() > 1 {
        let sigma2 = variance_given(best_rss, loci.len());
        let equations = NormalEquations::new(loci_blocks.iter().collect(), &rhs, ridge);
        let mut ranked: Vec<(usize, f64)> = (0..loci.len())
            .filter_map(|k| equations.removed(k).map(|(_, r)| (k, r)))
            .collect();
        ranked.sort_by(|a, b| a.1.total_cmp(&b.1));
        let mut removal: Option<(Vec<f64>, Vec<DMatrix<f64>>, f64)> = None;
        for &(k, _) in ranked.iter().take(REFINED_REMOVALS) {
            let (mut l, mut b) = (loci.clone(), loci_blocks.clone());
            l.remove(k);
            b.remove(k);
            refine(&mut l, &mut b);
            let set: Vec<&DMatrix<f64>> = b.iter().collect();
            let Some((_, r)) = solve(&set, &rhs, ridge) else {
                continue;
            };
            if (r - best_rss) / sigma2 <= price && removal.as_ref().is_none_or(|(_, _, rr)| r < *rr)
            {
                removal = Some((l, b, r));
            }
        }
        let Some((l, b, r)) = removal else { break };
        loci = l;
        loci_blocks = b;
        best_rss = r;
    }

    // Drop contacts below the resolution or not significant (a pair of
    // large opposite forces that only fits noise), least significant
    // first, refining the rest: tested on the whole set, not as they are
    // added (the first load of two leaves a misfit that would make it
    // insignificant).
    let (x, rss) = loop {
        let set: Vec<&DMatrix<f64>> = loci_blocks.iter().collect();
        let (x, rss) =
            solve(&set, &rhs, ridge).unwrap_or((DVector::zeros(2 * loci.len()), best_rss));
        let sigma2 = variance_given(rss, loci.len());
        let z = contact_significance(&stacked(&set), &x, sigma2, ForceSpread::AlongForce)
            .unwrap_or_else(|| vec![0.0; loci.len()]);
        let weakest = (0..loci.len())
            .map(|k| (k, x[2 * k].hypot(x[2 * k + 1]), z[k]))
            .filter(|(_, f, z)| *f < MIN_CONTACT_FORCE_N || *z < SIGNIFICANCE)
            .min_by(|a, b| a.2.total_cmp(&b.2))
            .map(|(k, f, _)| (k, f));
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
    let stations: Vec<Station> = loci.iter().map(|&s| locus_at(s)).collect();
    let (x, rss, friction, friction_moments) = match &options.friction {
        None => (x, rss, vec![Vector3::zeros(); loci.len()], None),
        Some(model) => {
            let set: Vec<&DMatrix<f64>> = loci_blocks.iter().collect();
            let friction_points: Vec<FrictionPoint> = loci
                .iter()
                .zip(&stations)
                // On the reference (friction along its tangent, normal to
                // the forces), sliding the way the fit's material velocity
                // says.
                .map(|(&s, st)| FrictionPoint {
                    position: st.position,
                    tangent: st.d2.cross(&st.d3),
                    normal_axes: [st.d2, st.d3],
                    ..FrictionPoint::at(shape, s, Some(model))
                })
                .collect();
            let friction_of = friction::point_contacts(balance, &friction_points);
            let ((x, rss), friction) =
                friction::iterate(&balance.rhs, (x, rss), &friction_of, |moments| {
                    solve(&set, &metric.positions_of(moments), ridge)
                });
            let moments = friction_of(&x).1;
            (x, rss, friction, Some(moments))
        }
    };
    // The model's moments less the measured: its port pose.
    let mut misfit = -balance.rhs.clone();
    for (k, block) in stations.iter().map(|st| columns(balance, st)).enumerate() {
        misfit += block.column(0) * x[2 * k] + block.column(1) * x[2 * k + 1];
    }
    if let Some(moments) = friction_moments {
        misfit += moments;
    }
    let free = metric.pose_correction(&misfit);
    let pose = std::array::from_fn(|k| free.get(k).copied().unwrap_or(0.0));
    // The rest moment is the nuisance's coefficient (the reference's moment
    // includes its own rest, the model's is all in the nuisance).
    let rest_nmm = rest
        .as_ref()
        .map(|_| [5, 6].map(|k| free.get(k).copied().unwrap_or(0.0)));
    let locus_columns = loci
        .iter()
        .enumerate()
        .filter(|(_, &sigma)| sigma < 1.0 - 1e-9)
        .map(|(k, &sigma)| {
            let h = LOCUS_STEP.min(1.0 - sigma);
            let (lo, hi) = ((sigma - h).max(s_from), sigma + h);
            let derivative = (weighed(hi) - weighed(lo)) / (hi - lo);
            derivative.column(0) * x[2 * k] + derivative.column(1) * x[2 * k + 1]
        })
        .collect();
    Selection {
        loci,
        blocks: loci_blocks,
        x,
        rss,
        friction,
        stations,
        pose,
        rest_nmm,
        start_rss,
        unloaded_rss,
        locus_columns,
    }
}
#[cfg(test)]
mod tests;
