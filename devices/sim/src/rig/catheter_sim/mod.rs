//! The catheter in the phantom: a quasi-static discrete elastic rod fed
//! through the port by the robot, touching the lumen wall, with stick-slip
//! friction. Each camera frame is one incremental equilibrium: the total
//! potential (rod bending and stretching, wall penalty, friction) is
//! minimised by Newton's method on the free node positions.
//!
//! - **Rod** ([`super::bending`]): nodes every `node_spacing_mm`, tip
//!   first. The port is a guide: material proximal to it lies on the port
//!   axis. The nodes sit at fixed distances from the port (an Eulerian mesh
//!   there, so the clamp is discretised the same way at every insertion
//!   depth) and the material flows through them, carrying its friction
//!   state; the tip node is material and the edge behind it has a variable
//!   rest length in [h/2, 3h/2), where nodes are added on insertion and
//!   removed on retraction. (A material mesh with the variable edge at the
//!   port made the clamp's curvature cell breathe with the insertion depth:
//!   an axial force ripple at the node period.)
//! - **Rotation**: the catheter is torsionally rigid (a braided guide
//!   catheter's torque transmission is close to 1:1). Its material frame is
//!   the port frame rotated by the robot's rotation and parallel-transported
//!   along the current centerline; a pre-curved tip bends towards that
//!   frame's first director. The frame is lagged by one step (it is not
//!   differentiated), the usual quasi-static simplification.
//! - **Wall**: the lumen is the union of the phantom's tubes; a node deeper
//!   than the catheter radius into the wall feels a penalty force
//!   `k_n * gap` along the wall normal (`k_n` 20 N/mm by default: 0.05 mm of
//!   penetration per newton, below the cameras' resolution).
//! - **Friction**: an elasto-plastic (regularised Coulomb) law per node: a
//!   node stuck to the wall is held by a tangential spring to its anchor
//!   until the spring force reaches `mu_s * N`; a slipping node is dragged
//!   with `mu_k * N` and sticks again when its slip stops. With `mu_s > mu_k`
//!   this is what makes stick-slip: a stuck stretch of catheter stores
//!   elastic energy until it breaks free and jumps. Its potential is a Huber
//!   function of the tangential displacement (quadratic inside the cone,
//!   linear outside), so Newton sees a convex, C1 energy; normal forces and
//!   normals are lagged (recomputed between Newton solves), as in incremental
//!   potential contact.
//! - Gravity is neglected: a 600 mm 6Fr catheter weighs about 6 mN.
//!
//! Forces reported: `base_force_n` is the force the port exerts on the
//! catheter (the constraint reaction), `phantom_force_n` the total force the
//! catheter exerts on the phantom (what a force plate under the phantom
//! measures). They balance at equilibrium, which the tests check.

use super::bending::{bending_energy, stretching_energy};
use super::phantom::Phantom;
use estimators::banded::BandedSymmetric;
use estimators::catheter::Catheter;
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use serde::Serialize;
use std::sync::Arc;

mod energy;
mod friction;
mod newton;

use energy::Frozen;
use friction::NodeState;
use newton::CANDIDATE_MARGIN_MM;

/// Static and kinetic friction coefficients (dimensionless).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Friction {
    pub mu_static: f64,
    pub mu_kinetic: f64,
}

impl Friction {
    /// Catheter on a dry silicone phantom (the thesis's Ch. 4 phantom was dry).
    /// Polymer on silicone is typically 0.2-0.5; chosen so that the force
    /// traces match the published ones (Table 4.4).
    pub const DRY: Friction = Friction {
        mu_static: 0.38,
        mu_kinetic: 0.28,
    };
    /// Lubricated (hydrophilic-coated catheter, wet phantom): mu_k = 0.04, the
    /// value the thesis takes from its source (Sec. 4.2.3).
    pub const WET: Friction = Friction {
        mu_static: 0.06,
        mu_kinetic: 0.04,
    };
    pub const NONE: Friction = Friction {
        mu_static: 0.0,
        mu_kinetic: 0.0,
    };
}

pub use estimators::catheter::TipCurve;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimConfig {
    /// Material spacing of the rod's nodes, mm.
    pub node_spacing_mm: f64,
    /// Wall penalty stiffness per node, N/mm.
    pub wall_stiffness_n_per_mm: f64,
    /// Tangential stiffness of a stuck node, N/mm.
    pub stick_stiffness_n_per_mm: f64,
    pub friction: Friction,
    pub tip_curve: Option<TipCurve>,
    /// A dead load on the tip (tests and bench set-ups), N.
    #[serde(skip)]
    pub tip_load_n: Vector3<f64>,
    /// Equilibrium tolerance: largest residual force on a node, N.
    pub tolerance_n: f64,
    pub max_newton_iterations: usize,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            node_spacing_mm: 5.0,
            wall_stiffness_n_per_mm: 20.0,
            stick_stiffness_n_per_mm: 20.0,
            friction: Friction::DRY,
            tip_curve: None,
            tip_load_n: Vector3::zeros(),
            tolerance_n: 1e-4,
            max_newton_iterations: 40,
        }
    }
}

/// A run of consecutive nodes touching the wall: one contact patch.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContactPatch {
    /// Normalised arc length of the patch's force centroid, 0 at the port, 1 at the tip.
    pub s: f64,
    /// Force centroid, mm.
    pub position_mm: [f64; 3],
    /// Total force of the wall on the catheter over the patch (normal + friction), N.
    pub force_n: [f64; 3],
    /// Friction part of `force_n`, N.
    pub friction_n: [f64; 3],
    /// Length of catheter in contact, mm.
    pub length_mm: f64,
    /// Whether any node of the patch slides on the wall.
    pub slipping: bool,
}

/// The rig's state after one step.
#[derive(Debug, Clone, PartialEq)]
pub struct SimState {
    pub inserted_mm: f64,
    pub rotation_deg: f64,
    /// Node positions, mm, from the port to the tip.
    pub centerline_mm: Vec<Vector3<f64>>,
    pub contacts: Vec<ContactPatch>,
    /// Force of the port on the catheter, N.
    pub base_force_n: Vector3<f64>,
    /// Moment of the port on the catheter about the port point, N*mm.
    pub base_moment_nmm: Vector3<f64>,
    /// `base_force_n` along the port direction, N (positive: the vessel resists insertion).
    pub axial_force_n: f64,
    /// Total force the catheter exerts on the phantom, N.
    pub phantom_force_n: Vector3<f64>,
    pub newton_iterations: usize,
    /// Largest residual force on a node at the end of the step, N.
    pub residual_n: f64,
    pub converged: bool,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("inserted length {0} mm is outside [{1}, {2}] mm")]
    Insertion(f64, f64, f64),
    #[error("the catheter left the phantom at node {node} (wall gap {gap_mm:.1} mm): the solver diverged")]
    Escaped { node: usize, gap_mm: f64 },
}

/// The simulated catheter in its phantom.
pub struct CatheterInPhantom {
    pub phantom: Arc<Phantom>,
    pub config: SimConfig,
    ei_nmm2: f64,
    ea_n: f64,
    radius_mm: f64,
    length_mm: f64,
    /// Free node positions, tip first.
    x: Vec<Vector3<f64>>,
    nodes: Vec<NodeState>,
    inserted_mm: f64,
    rotation_rad: f64,
    /// Port frame's reference director (perpendicular to the port direction).
    reference_director: Vector3<f64>,
}

impl CatheterInPhantom {
    /// The catheter straight along the port axis with `inserted_mm` inside.
    pub fn new(
        phantom: Arc<Phantom>,
        catheter: &Catheter,
        config: SimConfig,
        inserted_mm: f64,
    ) -> Result<CatheterInPhantom, SimError> {
        let h = config.node_spacing_mm;
        if !(h..=catheter.length_mm).contains(&inserted_mm) {
            return Err(SimError::Insertion(inserted_mm, h, catheter.length_mm));
        }
        let dir = phantom.port_direction;
        let helper = if dir.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let reference_director = (helper - dir * helper.dot(&dir)).normalize();
        let mut sim = CatheterInPhantom {
            ei_nmm2: catheter.bending_stiffness_nmm2(),
            ea_n: catheter.youngs_modulus_mpa * catheter.area_mm2(),
            radius_mm: 0.5 * catheter.outer_diameter_mm,
            length_mm: catheter.length_mm,
            x: Vec::new(),
            nodes: Vec::new(),
            inserted_mm,
            rotation_rad: 0.0,
            reference_director,
            phantom,
            config,
        };
        let m = sim.free_count_for(inserted_mm);
        for i in 0..m {
            let from_port = if i == 0 {
                inserted_mm
            } else {
                (m - i) as f64 * h
            };
            let x = sim.phantom.port_mm + dir * from_port;
            sim.x.push(x);
            sim.nodes.push(sim.fresh_node(x));
        }
        sim.solve_step()?;
        Ok(sim)
    }

    pub fn inserted_mm(&self) -> f64 {
        self.inserted_mm
    }

    pub fn rotation_deg(&self) -> f64 {
        self.rotation_rad.to_degrees()
    }

    /// Tip position, mm.
    pub fn tip_mm(&self) -> Vector3<f64> {
        self.x[0]
    }

    /// Unit tangent at the tip, pointing distally.
    pub fn tip_direction(&self) -> Vector3<f64> {
        (self.x[0] - self.x[1]).normalize()
    }

    /// The direction the pre-curved tip bends towards (the material
    /// frame's first director at the tip), unit, perpendicular to the tip tangent.
    pub fn tip_bend_direction(&self) -> Vector3<f64> {
        self.directors()[0]
    }

    fn free_count_for(&self, inserted_mm: f64) -> usize {
        let h = self.config.node_spacing_mm;
        ((inserted_mm - 0.5 * h) / h).floor() as usize + 1
    }

    fn fresh_node(&self, x: Vector3<f64>) -> NodeState {
        let mut node = NodeState {
            anchor: x,
            slipping: false,
            normal_force_n: 0.0,
            normal: Vector3::zeros(),
            mu: self.config.friction.mu_static,
            candidates: Vec::new(),
            candidates_at: x,
        };
        self.phantom
            .candidates(&x, CANDIDATE_MARGIN_MM, &mut node.candidates);
        node
    }

    /// Free nodes, the port node and one node outside, tip first.
    fn chain(&self, x: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        let mut chain = x.to_vec();
        chain.push(self.phantom.port_mm);
        chain
            .push(self.phantom.port_mm - self.phantom.port_direction * self.config.node_spacing_mm);
        chain
    }

    /// Moves the robot to `inserted_mm` and `rotation_deg` and solves the
    /// new equilibrium (in sub-steps of at most half a node spacing).
    pub fn step(&mut self, inserted_mm: f64, rotation_deg: f64) -> Result<SimState, SimError> {
        let h = self.config.node_spacing_mm;
        if !(h..=self.length_mm).contains(&inserted_mm) {
            return Err(SimError::Insertion(inserted_mm, h, self.length_mm));
        }
        let (l0, r0) = (self.inserted_mm, self.rotation_rad);
        let r1 = rotation_deg.to_radians();
        let substeps = (((inserted_mm - l0).abs() / (0.5 * h)).ceil() as usize)
            .max(((r1 - r0).abs() / 10f64.to_radians()).ceil() as usize)
            .max(1);
        let mut state = None;
        for k in 1..=substeps {
            let f = k as f64 / substeps as f64;
            self.advance(l0 + (inserted_mm - l0) * f);
            self.rotation_rad = r0 + (r1 - r0) * f;
            state = Some(self.solve_step()?);
        }
        Ok(state.expect("at least one sub-step"))
    }

    /// Feeds material through the port. The nodes stay at fixed distances
    /// from the port (an Eulerian mesh near the port, so the clamp's
    /// discretisation never changes); the material moves through them. Its
    /// friction state (anchor, stick/slip, lagged normal force) is carried
    /// with it: each node takes the state of the material point that now
    /// sits there, i.e. the one `delta` mm nearer the port before, which is
    /// how friction sees the material velocity (insertion rate plus shape
    /// change), not the velocity at a fixed node. The tip node is material;
    /// the edge behind it takes up the length, and a node is added or
    /// removed there.
    fn advance(&mut self, inserted_mm: f64) {
        let h = self.config.node_spacing_mm;
        let delta = inserted_mm - self.inserted_mm;
        let m = self.x.len();
        let chain = self.chain(&self.x);
        // Arc distance of each chain node from the port (tip first).
        let mut from_port = vec![0.0; m + 1];
        for i in (0..m).rev() {
            from_port[i] = from_port[i + 1] + (chain[i + 1] - chain[i]).norm();
        }
        let old_nodes = self.nodes.clone();
        let sample = |arc: f64| -> (Vector3<f64>, NodeState) {
            // State of the material at `arc` from the port (interpolated
            // between the nodes around it; the port side has no state).
            let k = (1..=m).find(|&k| from_port[k] <= arc).unwrap_or(m);
            let (near, far) = (k, k - 1); // near the port, towards the tip
            let span = (from_port[far] - from_port[near]).max(1e-12);
            let w = ((arc - from_port[near]) / span).clamp(0.0, 1.0);
            let position = chain[near] + (chain[far] - chain[near]) * w;
            let far_state = &old_nodes[far];
            if near == m {
                // Between the port and the first node: fresh material.
                let mut fresh = far_state.clone();
                fresh.anchor = position;
                fresh.slipping = false;
                fresh.normal_force_n *= w;
                return (position, fresh);
            }
            let near_state = &old_nodes[near];
            let mut state = if w > 0.5 {
                far_state.clone()
            } else {
                near_state.clone()
            };
            state.anchor = near_state.anchor + (far_state.anchor - near_state.anchor) * w;
            state.normal_force_n = near_state.normal_force_n
                + (far_state.normal_force_n - near_state.normal_force_n) * w;
            let normal = near_state.normal + (far_state.normal - near_state.normal) * w;
            state.normal = if normal.norm() > 1e-12 {
                normal.normalize()
            } else {
                normal
            };
            (position, state)
        };
        for i in 1..m {
            let (_, state) = sample(from_port[i] - delta);
            let candidates = std::mem::take(&mut self.nodes[i].candidates);
            let at = self.nodes[i].candidates_at;
            self.nodes[i] = NodeState {
                candidates,
                candidates_at: at,
                ..state
            };
        }
        // The material tip advances along its tangent (the predictor).
        self.x[0] = walk_towards_tip(&chain, 0, delta);
        self.inserted_mm = inserted_mm;
        loop {
            let m = self.x.len();
            let tip_edge = inserted_mm - (m - 1) as f64 * h;
            if tip_edge >= 1.5 * h {
                let towards_tip = (self.x[0] - self.x[1]).normalize();
                let x = self.x[1] + towards_tip * h;
                self.x.insert(1, x);
                let node = self.fresh_node(x);
                self.nodes.insert(1, node);
            } else if tip_edge < 0.5 * h && m > 2 {
                self.x.remove(1);
                self.nodes.remove(1);
            } else {
                break;
            }
        }
    }

    /// Material frame's first director on each chain edge, tip first: the
    /// port frame rotated by the robot rotation, transported along the chain.
    fn directors(&self) -> Vec<Vector3<f64>> {
        let chain = self.chain(&self.x);
        let edges = chain.len() - 1;
        let tangents: Vec<Vector3<f64>> = (0..edges)
            .map(|j| (chain[j + 1] - chain[j]).normalize())
            .collect();
        let axis = Unit::new_normalize(self.phantom.port_direction);
        let mut d1 = Rotation3::from_axis_angle(&axis, self.rotation_rad) * self.reference_director;
        let mut out = vec![Vector3::zeros(); edges];
        out[edges - 1] = d1;
        for j in (0..edges - 1).rev() {
            d1 = parallel_transport(&d1, &tangents[j + 1], &tangents[j]);
            out[j] = d1;
        }
        out
    }

    fn state(&self, f: &Frozen, iterations: usize, residual: f64) -> SimState {
        let m = self.x.len();
        let chain = self.chain(&self.x);
        let mut grad = vec![Vector3::zeros(); m + 2];
        self.elastic(f, &chain, &mut grad);
        // Reactions of the prescribed nodes hold them where they are.
        let base_force_n = grad[m] + grad[m + 1];
        let base_moment_nmm = (chain[m + 1] - f.port).cross(&grad[m + 1]);
        let kn = self.config.wall_stiffness_n_per_mm;
        let kt = self.config.stick_stiffness_n_per_mm;
        let mut wall_forces = vec![(Vector3::zeros(), Vector3::zeros(), false); m];
        let mut phantom_force_n = Vector3::zeros();
        for i in 0..m {
            let (gap, normal) = self.wall(i, &self.x[i]);
            let mut normal_force = Vector3::zeros();
            if gap > 0.0 {
                normal_force = -normal * (kn * gap);
            }
            let node = &self.nodes[i];
            let friction = -node.friction_terms(&self.x[i], kt).1;
            let slipping = node.normal_force_n > 0.0
                && node.mu > 0.0
                && kt * node.slip_mm(&self.x[i]).norm() > node.friction_cap_n() * (1.0 + 1e-9);
            phantom_force_n -= normal_force + friction;
            wall_forces[i] = (normal_force, friction, slipping);
        }
        // Group consecutive touching nodes into patches.
        let h = self.config.node_spacing_mm;
        let mut contacts = Vec::new();
        let mut i = 0;
        while i < m {
            if wall_forces[i].0.norm() + wall_forces[i].1.norm() == 0.0 {
                i += 1;
                continue;
            }
            let start = i;
            let (mut force, mut fric, mut weight, mut centroid, mut sigma, mut slipping) = (
                Vector3::zeros(),
                Vector3::zeros(),
                0.0,
                Vector3::zeros(),
                0.0,
                false,
            );
            while i < m && wall_forces[i].0.norm() + wall_forces[i].1.norm() > 0.0 {
                let (fn_, ff, sl) = wall_forces[i];
                let w = (fn_ + ff).norm();
                force += fn_ + ff;
                fric += ff;
                weight += w;
                centroid += self.x[i] * w;
                let from_tip = if i == 0 {
                    0.0
                } else {
                    f.tip_edge_rest_mm + (i - 1) as f64 * h
                };
                sigma += from_tip * w;
                slipping |= sl;
                i += 1;
            }
            let w = weight.max(1e-300);
            contacts.push(ContactPatch {
                s: (1.0 - sigma / w / self.inserted_mm).clamp(0.0, 1.0),
                position_mm: (centroid / w).into(),
                force_n: force.into(),
                friction_n: fric.into(),
                length_mm: (i - start) as f64 * h,
                slipping,
            });
        }
        contacts.reverse(); // port first
        let mut centerline_mm: Vec<Vector3<f64>> = chain[..=m].to_vec();
        centerline_mm.reverse();
        SimState {
            inserted_mm: self.inserted_mm,
            rotation_deg: self.rotation_rad.to_degrees(),
            centerline_mm,
            contacts,
            axial_force_n: base_force_n.dot(&f.dir),
            base_force_n,
            base_moment_nmm,
            phantom_force_n,
            newton_iterations: iterations,
            residual_n: residual,
            converged: residual <= self.config.tolerance_n * 2.0,
        }
    }
}

fn parallel_transport(v: &Vector3<f64>, from: &Vector3<f64>, to: &Vector3<f64>) -> Vector3<f64> {
    let axis = from.cross(to);
    let s = axis.norm();
    if s < 1e-12 {
        return *v;
    }
    let angle = s.atan2(from.dot(to));
    Rotation3::from_axis_angle(&Unit::new_unchecked(axis / s), angle) * v
}

/// The point `distance` mm further towards the tip along the chain from node
/// `i` (tip first; beyond the tip, along the tip tangent; negative distances
/// walk towards the port and beyond it along the port axis).
fn walk_towards_tip(chain: &[Vector3<f64>], i: usize, distance: f64) -> Vector3<f64> {
    let mut remaining = distance.abs();
    let mut k = i;
    let mut p = chain[i];
    if distance >= 0.0 {
        while k > 0 {
            let seg = chain[k - 1] - p;
            let len = seg.norm();
            if remaining <= len {
                return p + seg * (remaining / len);
            }
            remaining -= len;
            p = chain[k - 1];
            k -= 1;
        }
        p + (chain[0] - chain[1]).normalize() * remaining
    } else {
        while k + 1 < chain.len() {
            let seg = chain[k + 1] - p;
            let len = seg.norm();
            if remaining <= len {
                return p + seg * (remaining / len);
            }
            remaining -= len;
            p = chain[k + 1];
            k += 1;
        }
        let n = chain.len();
        p + (chain[n - 1] - chain[n - 2]).normalize() * remaining
    }
}
