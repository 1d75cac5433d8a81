//! Force estimators: from a fitted shape, where the catheter touches the
//! vessel, how hard, and the force at the port (thesis Chapters 3-5).
//!
//! Sign conventions (docs/formats.md): `base_force_n` is the force the port exerts
//! on the catheter, minus the sum of the contact forces; `axial_force_n` its
//! component along the port tangent d1(0), positive when the vessel resists
//! insertion; `insertion_force_n` its magnitude. Contact forces act on the
//! catheter. Moments in N*mm, world frame.

pub mod anatomy;
pub mod balance;
pub mod frame_path;
pub mod friction;
pub mod guard;
pub mod icord;
pub mod icord_published;
pub mod ifem;
pub mod ifem_published;
mod moment_balance;
mod position_metric;
pub use moment_balance::PortPrior;
pub mod port;
#[cfg(test)]
mod robustness_tests;
pub mod safe_output;
pub mod session;
pub mod steerable;
mod swarm;
#[cfg(test)]
mod table_3_3_tests;

use nalgebra::Vector3;

/// One estimated contact.
#[derive(Debug, Clone, PartialEq)]
pub struct Contact {
    /// Normalised arc length of the locus.
    pub s: f64,
    pub position_mm: Vector3<f64>,
    /// Force on the catheter, N.
    pub force_n: Vector3<f64>,
}

/// What an estimator says about one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceEstimate {
    /// |base_force|, N.
    pub insertion_force_n: f64,
    /// base_force . d1(0), N.
    pub axial_force_n: f64,
    pub base_force_n: Vector3<f64>,
    /// Moment the port exerts on the catheter about the port, N*mm.
    pub base_moment_nmm: Vector3<f64>,
    pub contacts: Vec<Contact>,
    /// Force on the catheter at the tip, N (also listed as a contact at s = 1).
    pub tip_force_n: Vector3<f64>,
    /// Total friction (tangential contact force), N.
    pub friction_n: Vector3<f64>,
    /// RMS misfit of the moment balance, N*mm.
    pub residual_nmm: f64,
    /// 1-sigma uncertainty of the insertion force, N: the fit (its noise,
    /// or its misfit when larger), the stiffness and the contact model
    /// ([`ForceEstimate::model_sigma_n`]).
    pub uncertainty_n: Option<f64>,
}

/// 1-sigma per contact of what a point load on a Kirchhoff rod leaves out,
/// N: the contact's patch, its friction's direction and a neighbour too
/// weak to resolve (a load 35 mm from a free port moves the misfit by a few
/// chi-square units). Calibrated on the simulated rig's runs at seed 2
/// (`cathsense bench runs`) and checked on seeds 1, 7 and 11; the figures
/// are in `docs/validation-runs.md`.
pub const CONTACT_MODEL_SD_N: f64 = 0.05;

impl ForceEstimate {
    /// The contact model's share of [`Self::uncertainty_n`], N: it repeats
    /// from frame to frame (the same walls, the same patches), so a filter
    /// over frames does not average it away.
    pub fn model_sigma_n(&self) -> f64 {
        model_sigma_n(self.contacts.len())
    }
}

/// The contact model's 1-sigma of the insertion force from `contacts`
/// contacts, N (independent across contacts).
pub fn model_sigma_n(contacts: usize) -> f64 {
    CONTACT_MODEL_SD_N * (contacts as f64).sqrt()
}
