//! What a registered vessel model tells the estimators: where along the
//! fitted catheter a lumen wall is within reach (a contact can only be
//! there) and which way the wall pushes (its inward normal), with the
//! registration refined from the catheter itself.
//!
//! A vessel model (a CT roadmap, or the bench phantom's file) is registered
//! to the imaging with an error of about a millimetre and a degree: a
//! degree about the port is 7 mm at 400 mm, the width of a lumen. But the
//! catheter is inside the lumen in every frame, so each fitted centerline
//! is evidence of the registration: [`Anatomy`] pools centerline samples
//! over the session and finds the small rigid correction (a translation and
//! a rotation about the model's port) under which none of them leaves the
//! lumen, weighed against the registration's declared spread (a one-sided
//! least squares: only penetration of a wall costs). The correction's
//! covariance then bounds how far each wall may be ([`ContactSites`]).

use crate::shape::Shape;
use crate::vessels::VesselTree;
use nalgebra::{Matrix6, Vector3, Vector6};

/// A wall further than this from the fitted centerline (beyond the
/// registration's 3-sigma) cannot touch it, mm: the fit's and the image's
/// error at a contact, with margin.
pub const REACH_MM: f64 = 1.0;

/// The prior scale of a force at a locus no wall can reach, relative to a
/// contact's ([`super::balance::CONTACT_FORCE_PRIOR_N`]): 0.03 N.
pub const OFF_WALL_SCALE: f64 = 0.1;

/// The prior scale of a contact's normal-plane component across its wall's
/// normal: the wall pushes along its normal, and the model's normal is off
/// by the registration's error (10-20 degrees in a 10 mm lumen).
pub const ACROSS_WALL_SCALE: f64 = 0.35;

/// A frame's centerline is pooled once per this many frames (the catheter
/// moves little in between).
const POOL_EVERY_FRAMES: usize = 30;

/// Centerline samples pooled per frame are this far apart, mm.
const POOL_SPACING_MM: f64 = 10.0;

/// Most samples pooled (the oldest go first).
const MAX_POOLED: usize = 1500;

/// 1-sigma of a pooled sample's clearance, mm: the fit's error.
const CLEARANCE_SD_MM: f64 = 0.3;

/// A centerline sample further outside the (refined) lumen than this is
/// evidence against the model, mm.
const OUTSIDE_MM: f64 = 1.5;

/// A model with more than this share of the samples outside is not the
/// anatomy the images show: it is not used.
const MAX_OUTSIDE_SHARE: f64 = 0.1;

/// A correction this far from the declared registration (its squared
/// Mahalanobis distance; chi-square of 6 degrees of freedom at 0.999) says
/// the model is not the imaged anatomy: it is not used.
const MAX_CORRECTION_CHI2: f64 = 22.46;

/// Gauss-Newton steps of a refinement.
const REFINE_STEPS: usize = 8;

/// The registration's declared 1-sigma per axis and whether to refine it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationPrior {
    pub translation_sd_mm: f64,
    pub rotation_sd_rad: f64,
    /// Refine the registration from the pooled centerlines (else the model
    /// is taken as registered, its spread as declared).
    pub refine: bool,
}

impl RegistrationPrior {
    /// From a model's declared RMS (magnitude of an isotropic error): per
    /// axis, RMS / sqrt(3).
    pub fn from_rms(translation_rms_mm: f64, rotation_rms_deg: f64) -> RegistrationPrior {
        let per_axis = 3f64.sqrt();
        RegistrationPrior {
            translation_sd_mm: (translation_rms_mm / per_axis).max(1e-3),
            rotation_sd_rad: (rotation_rms_deg.to_radians() / per_axis).max(1e-5),
            refine: true,
        }
    }
}

/// A vessel model over a session: the tree, the registration correction
/// learnt so far and the centerline samples it was learnt from.
#[derive(Debug, Clone)]
pub struct Anatomy {
    tree: VesselTree,
    catheter_radius_mm: f64,
    prior: RegistrationPrior,
    pooled: Vec<Vector3<f64>>,
    frames: usize,
    /// (translation mm, rotation rad about the model's port): a model point
    /// x is at x + t + w x (x - port) in the imaging.
    correction: Vector6<f64>,
    covariance: Matrix6<f64>,
    /// The share of the pooled samples more than [`OUTSIDE_MM`] outside
    /// the refined lumen (it changes only when a frame is pooled).
    outside_share: f64,
}

impl Anatomy {
    pub fn new(tree: VesselTree, catheter_radius_mm: f64, prior: RegistrationPrior) -> Anatomy {
        let covariance = prior_information(&prior)
            .try_inverse()
            .unwrap_or_else(Matrix6::zeros);
        Anatomy {
            tree,
            catheter_radius_mm,
            prior,
            pooled: Vec::new(),
            frames: 0,
            correction: Vector6::zeros(),
            covariance,
            outside_share: 0.0,
        }
    }

    /// The catheter's radius from now on, mm (another catheter: a wall is
    /// in reach at its surface).
    pub fn set_catheter_radius_mm(&mut self, radius_mm: f64) {
        self.catheter_radius_mm = radius_mm;
    }

    /// `tree` with the registration spread it declares (none declared: taken
    /// as exact), refined or not.
    pub fn declared(tree: VesselTree, catheter_radius_mm: f64, refine: bool) -> Anatomy {
        let mut prior = tree
            .spec
            .registration
            .map_or(RegistrationPrior::from_rms(0.0, 0.0), |r| {
                RegistrationPrior::from_rms(r.translation_rms_mm, r.rotation_rms_deg)
            });
        prior.refine = refine;
        Anatomy::new(tree, catheter_radius_mm, prior)
    }

    /// The registration correction so far: translation (mm) and rotation
    /// vector (rad) about the model's port.
    pub fn correction(&self) -> (Vector3<f64>, Vector3<f64>) {
        (
            self.correction.fixed_rows::<3>(0).into(),
            self.correction.fixed_rows::<3>(3).into(),
        )
    }

    /// Takes a frame's fitted centerline: pools it every
    /// [`POOL_EVERY_FRAMES`] frames and refines the registration then.
    pub fn observe(&mut self, shape: &Shape) {
        let pool = self.frames.is_multiple_of(POOL_EVERY_FRAMES);
        self.frames += 1;
        if !pool || !self.prior.refine {
            return;
        }
        let n = (shape.length_mm() / POOL_SPACING_MM).ceil().max(2.0) as usize;
        self.pooled
            .extend((0..=n).map(|k| shape.sample_near(k as f64 / n as f64).position_mm));
        if self.pooled.len() > MAX_POOLED {
            let excess = self.pooled.len() - MAX_POOLED;
            self.pooled.drain(..excess);
        }
        self.refine();
        self.outside_share = self.share_outside();
    }

    /// Where a catheter point `x` is in the model's frame (the correction
    /// undone, to first order).
    fn in_model(&self, x: &Vector3<f64>) -> Vector3<f64> {
        let (t, w) = self.correction();
        let arm = x - self.tree.port_mm;
        x - t - w.cross(&arm)
    }

    /// The clearance gap at `x` (mm, negative inside) and its gradient in
    /// the correction (translation, rotation).
    fn gap(&self, x: &Vector3<f64>) -> (f64, Vector6<f64>, Vector3<f64>) {
        let y = self.in_model(x);
        let q = self.tree.query(&y, self.catheter_radius_mm);
        let arm = x - self.tree.port_mm;
        let n = q.normal;
        let dw = n.cross(&arm);
        let gradient = Vector6::new(-n.x, -n.y, -n.z, dw.x, dw.y, dw.z);
        (q.gap_mm, gradient, n)
    }

    /// One-sided Gauss-Newton: samples outside the lumen cost their
    /// penetration over [`CLEARANCE_SD_MM`], the correction its prior.
    fn refine(&mut self) {
        let prior = prior_information(&self.prior);
        let weight = 1.0 / (CLEARANCE_SD_MM * CLEARANCE_SD_MM);
        for _ in 0..REFINE_STEPS {
            let mut h = prior;
            let mut b = prior * self.correction;
            for x in &self.pooled {
                let (g, j, _) = self.gap(x);
                if g > 0.0 && g.is_finite() {
                    h += j * j.transpose() * weight;
                    b += j * (g * weight);
                }
            }
            let Some(inverse) = h.try_inverse() else {
                return;
            };
            let step = -(inverse * b);
            self.correction += step;
            self.covariance = inverse;
            if step.norm() < 1e-4 {
                break;
            }
        }
    }

    /// Where along `shape` a wall can be touched, and its inward normal;
    /// None when the model does not hold the catheter (over
    /// [`MAX_OUTSIDE_SHARE`] of the frame's samples, or of the pooled ones,
    /// more than [`OUTSIDE_MM`] outside the lumen beyond the registration's
    /// 3-sigma): a wrong model is not used.
    pub fn sites(&self, shape: &Shape) -> Option<ContactSites> {
        if !self.plausible() {
            return None;
        }
        let n = ((shape.length_mm() / SITE_SPACING_MM).ceil() as usize).clamp(16, 1000);
        let mut outside = 0;
        let sites: Vec<ContactSite> = (0..=n)
            .map(|k| shape.sample_near(k as f64 / n as f64))
            .map(|x| {
                let (gap, j, normal) = self.gap(&x.position_mm);
                let sd = (j.transpose() * self.covariance * j)[(0, 0)]
                    .max(0.0)
                    .sqrt();
                if gap.is_nan() || gap > OUTSIDE_MM + 3.0 * sd {
                    outside += 1;
                }
                ContactSite {
                    inward: -normal.try_normalize(1e-9).unwrap_or_else(Vector3::zeros),
                    reach: gap.is_finite() && gap >= -(REACH_MM + 3.0 * sd),
                }
            })
            .collect();
        (outside as f64 <= MAX_OUTSIDE_SHARE * sites.len() as f64).then_some(ContactSites { sites })
    }

    /// Whether the model holds the pooled centerlines with a correction its
    /// declared registration makes plausible ([`MAX_CORRECTION_CHI2`],
    /// [`MAX_OUTSIDE_SHARE`]).
    pub fn plausible(&self) -> bool {
        let chi2 = (self.correction.transpose() * prior_information(&self.prior) * self.correction)
            [(0, 0)];
        chi2 <= MAX_CORRECTION_CHI2 && self.outside_share <= MAX_OUTSIDE_SHARE
    }

    /// The share of the pooled samples more than [`OUTSIDE_MM`] outside the
    /// refined lumen, counted afresh.
    fn share_outside(&self) -> f64 {
        if self.pooled.is_empty() {
            return 0.0;
        }
        let outside = self
            .pooled
            .iter()
            .filter(|x| {
                let gap = self.gap(x).0;
                gap.is_nan() || gap > OUTSIDE_MM
            })
            .count();
        outside as f64 / self.pooled.len() as f64
    }
}

/// Sites are sampled this far apart along the catheter, mm.
const SITE_SPACING_MM: f64 = 2.0;

fn prior_information(prior: &RegistrationPrior) -> Matrix6<f64> {
    let t = 1.0 / (prior.translation_sd_mm * prior.translation_sd_mm);
    let r = 1.0 / (prior.rotation_sd_rad * prior.rotation_sd_rad);
    Matrix6::from_diagonal(&Vector6::new(t, t, t, r, r, r))
}

/// One sample along the catheter: can a wall touch it, and which way does
/// the wall push (unit, world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSite {
    pub inward: Vector3<f64>,
    pub reach: bool,
}

/// [`ContactSite`]s evenly in s from the port (0) to the tip (1).
#[derive(Debug, Clone, PartialEq)]
pub struct ContactSites {
    sites: Vec<ContactSite>,
}

impl ContactSites {
    /// The site nearest to `s`.
    pub fn at(&self, s: f64) -> ContactSite {
        let last = self.sites.len() - 1;
        self.sites[((s.clamp(0.0, 1.0) * last as f64).round() as usize).min(last)]
    }

    /// The share of the catheter a wall can reach.
    pub fn reach_share(&self) -> f64 {
        self.sites.iter().filter(|s| s.reach).count() as f64 / self.sites.len() as f64
    }

    /// The two force directions a contact at `s` with normal-plane axes
    /// (d2, d3) is estimated along, scaled by their prior: along the wall's
    /// inward normal and across it ([`ACROSS_WALL_SCALE`]), or both
    /// [`OFF_WALL_SCALE`] where no wall is in reach.
    pub fn force_axes(
        &self,
        s: f64,
        d2: &Vector3<f64>,
        d3: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let site = self.at(s);
        if !site.reach {
            return (d2 * OFF_WALL_SCALE, d3 * OFF_WALL_SCALE);
        }
        let tangent = d2.cross(d3);
        let along = site.inward - tangent * site.inward.dot(&tangent);
        match along.try_normalize(0.3) {
            Some(u) => (u, tangent.cross(&u) * ACROSS_WALL_SCALE),
            // A wall normal along the catheter says nothing of the plane.
            None => (*d2, *d3),
        }
    }
}

#[cfg(test)]
mod tests;
