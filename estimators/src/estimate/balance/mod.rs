//! `balance`, the product's default estimator: the moment balance along the
//! whole rod (the well-posed form of iCORD's Eq. 73-76, docs/thesis.md).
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
//!    force components (moment arms, in that norm), as linear maps of the
//!    locus's force and position (`load_basis`: the search's Gram entries
//!    then cost 6 x 6 products, a refined locus's trials its Schur
//!    complement, `least_squares::VariedLoad`);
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
//! In a session the first pass also runs from the previous frame's contacts,
//! moved to where the catheter is now (`BalanceOptions::previous_contacts_mm`:
//! a wall stays put while the catheter slides past it), and the set with
//! the better score is kept: a frame whose greedy search would miss a
//! contact the last frame had finds it again.
//!
//! Contacts are normal forces, plus, when the previous frame is known
//! (`BalanceOptions::friction`), kinetic friction mu |f_n| against the
//! material velocity (`estimate::friction`), iterated with the normal
//! forces since its moments enter the balance.

use super::anatomy::ContactSites;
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
use least_squares::{solve, stacked, NormalEquations, VariedLoad};
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector3};
use noise::{noise_covariance_mm2, position_samples, row_variance_mm2};
use reference::{loaded_rod, Reference};
use search::{bic_price, select, Start};

/// Visible length per contact the search may add beyond `max_contacts`,
/// mm: a catheter through the rig's phantom touches its walls every 35-70
/// mm (the iliac and abdominal contacts are the closest).
pub const MM_PER_CONTACT: f64 = 50.0;

/// The longest onset of the contacts from the port, mm (see
/// [`BalanceOptions::for_length`]).
pub const S_MIN_MM: f64 = 25.0;

/// Where the balance of a pre-curved tip starts, mm from the port, when it
/// is measured against the fit with the port free: past the fit's first
/// millimetres, whose curvature is free at the end and hooks there. From
/// s_min instead, a load just past it (the iliac contact 35 mm from the
/// port) bends nothing the free pose does not absorb, and is lost.
pub const FIT_END_MM: f64 = 5.0;

/// The longest smallest distance between two contacts, mm (see
/// [`BalanceOptions::for_length`]).
pub const MIN_SEPARATION_MM: f64 = 30.0;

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
    /// Stations where the balance is evaluated (evenly over [0, s_max]).
    pub evaluations: usize,
    /// Contacts are sought above s_min (a load at the port bends nothing
    /// the port's free tangent does not absorb).
    pub s_min: f64,
    pub s_max: f64,
    /// Smallest distance between two contacts, in s (two loads closer than
    /// this are one contact patch).
    pub min_separation: f64,
    /// On a long catheter, `s_min` and `min_separation` shrink to these
    /// lengths, mm (see [`Self::for_length`]).
    pub s_min_mm: f64,
    pub min_separation_mm: f64,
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
    /// Where a registered vessel model puts a wall within reach of the
    /// fitted catheter, and its normal (see [`ContactSites::force_axes`]);
    /// None: a contact may be anywhere, in any normal direction.
    pub sites: Option<ContactSites>,
    /// Where the previous frame's contacts were (world frame, mm): a wall
    /// stays where it is while the catheter slides past it, so the search
    /// also starts from there (see [`estimate`]); empty: from none only.
    pub previous_contacts_mm: Vec<Vector3<f64>>,
    /// Measure the fitted moment as each station's mean over its cell, and
    /// model the loads' alike ([`Balance::into_cell_means`]), instead of
    /// the values at the stations: it keeps a fit that follows noise
    /// correlated along the curve from aliasing into loads, but reads the
    /// rig's insertions low (docs/validation-diagnoses.md); off by default.
    pub cell_means: bool,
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
            s_min_mm: S_MIN_MM,
            min_separation_mm: MIN_SEPARATION_MM,
            tip_moment_nmm: None,
            friction: None,
            port: None,
            tip_curve: None,
            sites: None,
            previous_contacts_mm: Vec::new(),
            cell_means: false,
        }
    }

    /// These settings for a visible catheter of `length_mm`: a contact more
    /// allowed per [`MM_PER_CONTACT`] beyond `max_contacts` of them
    /// (catheters up to 200 mm keep the default four), and the contacts'
    /// onset and separation no longer than `s_min_mm` and
    /// `min_separation_mm` (on a short catheter they stay in s: a tenth of
    /// 500 mm starts the balance past the iliac contacts 35-70 mm from the
    /// port and merges contacts 30-40 mm apart).
    pub fn for_length(&self, length_mm: f64) -> BalanceOptions {
        let mut adapted = self.clone();
        if length_mm > 0.0 && length_mm.is_finite() {
            adapted.max_contacts = self
                .max_contacts
                .max((length_mm / MM_PER_CONTACT).ceil() as usize);
            adapted.s_min = self.s_min.min(self.s_min_mm / length_mm);
            adapted.min_separation = self.min_separation.min(self.min_separation_mm / length_mm);
        }
        adapted
    }
}

/// The prior on each contact force component, N (1 sigma, zero mean): the
/// RCI forces the thesis cites stay under 0.3 N (Sec. 3.3, [62]); a
/// magnitude above 0.6 N then has prior probability exp(-2) = 14 %, above
/// 1.2 N 0.03 %. It costs a well-measured contact little and keeps the
/// balance from buying a shape error with a pair of large opposite forces,
/// whose difference is all the points determine.
pub const CONTACT_FORCE_PRIOR_N: f64 = 0.3;

/// Times the balance is linearised again about the loaded rod of its
/// last solution (see [`estimate`]; more than one changed nothing).
pub const RELINEARIZATIONS: usize = 1;

/// Step in s of the loci's derivative columns (`Selection::locus_columns`).
const LOCUS_STEP: f64 = 1e-3;

/// Removals refined per round of the backward elimination (see `select`).
const REFINED_REMOVALS: usize = 2;

/// Most locus exchanges one pass of the search takes (see
/// `Search::exchange`).
const MAX_EXCHANGES: usize = 4;

/// Integration steps of the loaded rod a re-linearisation solves.
const ROD_STEPS: usize = 80;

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
    // fitted centerline (against the points, the curvature step of a
    // noise-free rest shape, which the fit smooths, reads as a load at the
    // port).
    let from_port = Reference::fit(shape, ei, &tip_moment, (0.0, s_max), j, options.cell_means);
    // A pre-curved tip's onset (its rest moment is estimated with the loads
    // and carried into the rod). The stations from FIT_END_MM are as dense,
    // so it spans two of theirs too.
    let rest_from_s = from_port.balance.rest_onset(shape, options.tip_curve);
    let against_points = rest_from_s.is_none();
    // The balance runs from the port when the misfit is the points' (the
    // fit's least certain ends do not enter it) or a prior holds the port;
    // against the fit with the port free, from FIT_END_MM (a wild end
    // would pass for a large load at the port).
    let fit = if against_points || options.port.is_some() {
        from_port
    } else {
        let start = (FIT_END_MM / shape.length_mm()).min(options.s_min);
        Reference::fit(
            shape,
            ei,
            &tip_moment,
            (start, s_max),
            j,
            options.cell_means,
        )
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
    let mut first = select(shape, options, &fit, points.as_ref(), Start::Unloaded);
    let tracked = tracked_loci(shape, options);
    if !tracked.is_empty() {
        let warm = select(shape, options, &fit, points.as_ref(), Start::Warm(&tracked));
        if score(warm.rss, warm.loci.len()) < score(first.rss, first.loci.len()) {
            first = warm;
        }
    }
    let unloaded_score = score(first.unloaded_rss, 0);
    let mut model_port = model_base(&fit, &first);
    let mut selection = first;
    {
        let mut reference: Option<Reference> = None;
        // The best validated set so far, its score and its model's base.
        let mut best: Option<(Selection, f64, Option<PortPose>)> = None;
        // With friction the rod pass read the pushed frames worse:
        // friction's fixed point and the relinearisation do not yet go
        // together; the set is only validated.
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

/// A previous contact further than this from the catheter is not one it
/// still touches, mm (the catheter moves a fraction of a millimetre
/// between frames).
const TRACK_REACH_MM: f64 = 5.0;

/// The previous frame's contacts where the catheter is now: for each, the
/// arc length of the centerline's nearest sample (2 mm apart) within
/// [`TRACK_REACH_MM`], in the search's range, one per contact separation.
fn tracked_loci(shape: &Shape, options: &BalanceOptions) -> Vec<f64> {
    if options.previous_contacts_mm.is_empty() {
        return Vec::new();
    }
    let n = ((shape.length_mm() / 2.0).ceil() as usize).clamp(16, 2000);
    let samples: Vec<(f64, Vector3<f64>)> = (0..=n)
        .map(|k| k as f64 / n as f64)
        .filter(|&s| s >= options.s_min)
        .map(|s| (s, shape.sample_near(s).position_mm))
        .collect();
    let mut loci: Vec<f64> = options
        .previous_contacts_mm
        .iter()
        .filter_map(|p| {
            samples
                .iter()
                .map(|(s, x)| (*s, (x - p).norm()))
                .filter(|(_, d)| *d <= TRACK_REACH_MM)
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(s, _)| s)
        })
        .collect();
    loci.sort_by(f64::total_cmp);
    loci.dedup_by(|b, a| *b - *a < options.min_separation);
    loci.truncate(options.max_contacts);
    loci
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

mod least_squares;
mod load_basis;
mod noise;
mod reference;
mod search;

#[cfg(test)]
mod tests;
