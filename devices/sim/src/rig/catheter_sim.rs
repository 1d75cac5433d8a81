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
//!   a 0.13 N axial ripple at the node period, independent of the spacing.)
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

/// Friction state of one free node.
#[derive(Debug, Clone)]
struct NodeState {
    anchor: Vector3<f64>,
    slipping: bool,
    /// Lagged normal force, N, and wall normal.
    normal_force_n: f64,
    normal: Vector3<f64>,
    /// Friction coefficient for this step.
    mu: f64,
    candidates: Vec<usize>,
    candidates_at: Vector3<f64>,
}

impl NodeState {
    /// Displacement from the anchor in the (lagged) wall's tangent plane, mm.
    fn slip_mm(&self, x: &Vector3<f64>) -> Vector3<f64> {
        let d = x - self.anchor;
        d - self.normal * self.normal.dot(&d)
    }

    /// Largest friction force, N: mu times the lagged normal force.
    fn friction_cap_n(&self) -> f64 {
        self.mu * self.normal_force_n
    }

    /// The elasto-plastic friction potential (a Huber function of the slip:
    /// a stuck spring of stiffness `kt` inside the cone, a constant drag
    /// outside): energy, gradient (minus the friction force on the node) and
    /// Hessian block.
    fn friction_terms(&self, x: &Vector3<f64>, kt: f64) -> (f64, Vector3<f64>, Matrix3<f64>) {
        if self.normal_force_n <= 0.0 || self.mu <= 0.0 {
            return (0.0, Vector3::zeros(), Matrix3::zeros());
        }
        let tangent_projector = Matrix3::identity() - self.normal * self.normal.transpose();
        let u = self.slip_mm(x);
        let cap = self.friction_cap_n();
        let r = cap / kt;
        let len = u.norm();
        if len <= r {
            (0.5 * kt * len * len, u * kt, tangent_projector * kt)
        } else {
            let dir = u / len;
            (
                cap * (len - 0.5 * r),
                dir * cap,
                (tangent_projector - dir * dir.transpose()) * (cap / len),
            )
        }
    }
}

/// Everything held fixed during one Newton solve.
struct Frozen {
    port: Vector3<f64>,
    dir: Vector3<f64>,
    /// Rest length of the edge behind the tip, mm (the others are one spacing).
    tip_edge_rest_mm: f64,
    /// Rest curvature binormal at chain nodes 1..=m (index 0 unused).
    rest_binormal: Vec<Vector3<f64>>,
}

/// Candidate capsules are gathered within this margin and refreshed when a
/// node has moved half of it.
const CANDIDATE_MARGIN_MM: f64 = 6.0;
/// Largest node displacement of one Newton step, mm (keeps a step from
/// jumping through a wall).
const MAX_STEP_MM: f64 = 2.0;
/// Hessian by finite differences of the analytic gradient, perturbing every
/// fifth node at once (nodes couple only with neighbours two away).
const COLOURS: usize = 5;
const FD_STEP_MM: f64 = 1e-6;
/// Half-bandwidth of the Newton matrix: 3 coordinates x 2 nodes + 2.
const HALF_BAND: usize = 8;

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

    fn frozen(&self) -> Frozen {
        let h = self.config.node_spacing_mm;
        let m = self.x.len();
        let chain = self.chain(&self.x);
        let tip_edge_rest_mm = self.inserted_mm - (m - 1) as f64 * h;
        let mut rest_binormal = vec![Vector3::zeros(); m + 1];
        if let Some(curve) = self.config.tip_curve {
            let directors = self.directors();
            for i in 1..=m {
                // Turning angle = the rest curvature integrated over the node's
                // cell, from the middle of its distal edge to the middle of its
                // proximal one: the rest polygon is inscribed in the rest curve
                // (each edge along the curve's chord over it).
                let sigma = tip_edge_rest_mm + (i - 1) as f64 * h;
                let cell_start = if i == 1 {
                    0.5 * tip_edge_rest_mm
                } else {
                    sigma - 0.5 * h
                };
                let cell_end = if i == m { sigma } else { sigma + 0.5 * h };
                let theta = curve.turning_rad(cell_start, cell_end);
                if theta == 0.0 {
                    continue;
                }
                let t = ((chain[i] - chain[i - 1]).normalize()
                    + (chain[i + 1] - chain[i]).normalize())
                .normalize();
                let d = directors[i - 1] + directors[i];
                let n = (d - t * t.dot(&d)).normalize();
                rest_binormal[i] = t.cross(&n) * (2.0 * (0.5 * theta).tan());
            }
        }
        Frozen {
            port: self.phantom.port_mm,
            dir: self.phantom.port_direction,
            tip_edge_rest_mm,
            rest_binormal,
        }
    }

    fn edge_rest(&self, f: &Frozen, j: usize, _m: usize) -> f64 {
        if j == 0 {
            f.tip_edge_rest_mm
        } else {
            self.config.node_spacing_mm
        }
    }

    /// Elastic energy of the chain (N*mm) and, if asked, its gradient on
    /// every chain node (free, port, outside).
    fn elastic(&self, f: &Frozen, chain: &[Vector3<f64>], grad: &mut [Vector3<f64>]) -> f64 {
        let m = chain.len() - 2;
        let mut energy = 0.0;
        for g in grad.iter_mut() {
            *g = Vector3::zeros();
        }
        for j in 0..=m {
            let e = chain[j + 1] - chain[j];
            let (en, ge) = stretching_energy(&e, self.edge_rest(f, j, m), self.ea_n);
            energy += en;
            grad[j] -= ge;
            grad[j + 1] += ge;
        }
        for i in 1..=m {
            let e1 = chain[i] - chain[i - 1];
            let e2 = chain[i + 1] - chain[i];
            // The port node's Voronoi region is only the half edge inside the
            // port: the material outside lies straight in the guide.
            let voronoi_sum = if i == m {
                self.edge_rest(f, i - 1, m)
            } else {
                self.edge_rest(f, i - 1, m) + self.edge_rest(f, i, m)
            };
            let stiffness = self.ei_nmm2 / voronoi_sum;
            let (en, g1, g2) = bending_energy(&e1, &e2, &f.rest_binormal[i], stiffness);
            energy += en;
            grad[i - 1] -= g1;
            grad[i] += g1 - g2;
            grad[i + 1] += g2;
        }
        energy
    }

    /// Wall force on one free node (normal penalty), and the gap.
    fn wall(&self, i: usize, x: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let q =
            self.phantom
                .query_among(x, self.radius_mm, self.nodes[i].candidates.iter().copied());
        (q.gap_mm, q.normal)
    }

    /// Total potential, N*mm, and its gradient on the free nodes.
    fn potential(
        &self,
        f: &Frozen,
        x: &[Vector3<f64>],
        grad: Option<&mut Vec<Vector3<f64>>>,
    ) -> f64 {
        self.potential_parts(f, x, grad, true)
    }

    /// The potential with or without the per-node wall and friction terms
    /// (the Newton matrix takes those exactly, the smooth rod part by
    /// finite differences).
    fn potential_parts(
        &self,
        f: &Frozen,
        x: &[Vector3<f64>],
        grad: Option<&mut Vec<Vector3<f64>>>,
        with_wall: bool,
    ) -> f64 {
        let m = x.len();
        let chain = self.chain(x);
        let mut chain_grad = vec![Vector3::zeros(); m + 2];
        let mut energy = self.elastic(f, &chain, &mut chain_grad);
        energy -= self.config.tip_load_n.dot(&x[0]);
        chain_grad[0] -= self.config.tip_load_n;
        if with_wall {
            for i in 0..m {
                let (e, g, _) = self.wall_terms(i, &x[i]);
                energy += e;
                chain_grad[i] += g;
            }
        }
        if let Some(g) = grad {
            g.clear();
            g.extend_from_slice(&chain_grad[..m]);
        }
        energy
    }

    /// Wall penalty and friction of one node: energy, gradient and Hessian
    /// block (Gauss-Newton for the penalty, exact for the Huber friction).
    fn wall_terms(&self, i: usize, x: &Vector3<f64>) -> (f64, Vector3<f64>, Matrix3<f64>) {
        let kn = self.config.wall_stiffness_n_per_mm;
        let kt = self.config.stick_stiffness_n_per_mm;
        let mut energy = 0.0;
        let mut grad = Vector3::zeros();
        let mut hess = Matrix3::zeros();
        let q =
            self.phantom
                .query_among(x, self.radius_mm, self.nodes[i].candidates.iter().copied());
        if q.gap_mm > 0.0 {
            let (gap, normal) = (q.gap_mm, q.normal);
            energy += 0.5 * kn * gap * gap;
            grad += normal * (kn * gap);
            hess += (normal * normal.transpose() + q.hessian * gap) * kn;
        }
        let (e, g, h) = self.nodes[i].friction_terms(x, kt);
        (energy + e, grad + g, hess + h)
    }

    /// Newton on the free nodes with a finite-difference banded Hessian, a
    /// shifted Cholesky for non-convex iterates and a backtracking line search.
    fn newton(&mut self, f: &Frozen) -> (usize, f64) {
        let m = self.x.len();
        let n = 3 * m;
        let mut grad = Vec::new();
        let mut trial_grad = Vec::new();
        let mut energy = self.potential(f, &self.x, Some(&mut grad));
        let mut iterations = 0;
        let mut residual = max_norm(&grad);
        let mut stalled = 0;
        while residual > self.config.tolerance_n && iterations < self.config.max_newton_iterations {
            iterations += 1;
            self.refresh_candidates();
            // Finite-difference Hessian, one colour and coordinate at a time.
            let mut general = vec![0.0; n * (2 * HALF_BAND + 1)];
            let mut perturbed = self.x.clone();
            let mut smooth_grad = Vec::new();
            self.potential_parts(f, &self.x, Some(&mut smooth_grad), false);
            for colour in 0..COLOURS {
                for c in 0..3 {
                    for j in (colour..m).step_by(COLOURS) {
                        perturbed[j][c] += FD_STEP_MM;
                    }
                    self.potential_parts(f, &perturbed, Some(&mut trial_grad), false);
                    for j in (colour..m).step_by(COLOURS) {
                        perturbed[j][c] = self.x[j][c];
                        let col = 3 * j + c;
                        for i in j.saturating_sub(2)..(j + 3).min(m) {
                            for r in 0..3 {
                                let row = 3 * i + r;
                                let value = (trial_grad[i][r] - smooth_grad[i][r]) / FD_STEP_MM;
                                general[row * (2 * HALF_BAND + 1) + (col + HALF_BAND - row)] =
                                    value;
                            }
                        }
                    }
                }
            }
            let mut hessian = BandedSymmetric::zeros(n, HALF_BAND);
            let mut max_diag: f64 = 0.0;
            for row in 0..n {
                for col in row.saturating_sub(HALF_BAND)..=row {
                    let a = general[row * (2 * HALF_BAND + 1) + (col + HALF_BAND - row)];
                    let b = general[col * (2 * HALF_BAND + 1) + (row + HALF_BAND - col)];
                    hessian.set(row, col, 0.5 * (a + b));
                }
            }
            for i in 0..m {
                let (_, _, block) = self.wall_terms(i, &self.x[i]);
                for r in 0..3 {
                    for c in 0..=r {
                        let v = hessian.get(3 * i + r, 3 * i + c) + block[(r, c)];
                        hessian.set(3 * i + r, 3 * i + c, v);
                    }
                }
            }
            for row in 0..n {
                max_diag = max_diag.max(hessian.get(row, row));
            }
            let mut shift = 0.0;
            let factor = loop {
                let mut shifted = hessian.clone();
                shifted.add_diagonal(shift);
                if let Some(l) = shifted.cholesky() {
                    break l;
                }
                shift = if shift == 0.0 {
                    1e-8 * max_diag
                } else {
                    shift * 10.0
                };
            };
            let rhs: Vec<f64> = grad.iter().flat_map(|g| [-g.x, -g.y, -g.z]).collect();
            let step = factor.cholesky_solve(&rhs);
            let mut direction: Vec<Vector3<f64>> = (0..m)
                .map(|i| Vector3::new(step[3 * i], step[3 * i + 1], step[3 * i + 2]))
                .collect();
            let longest = max_norm(&direction);
            if longest > MAX_STEP_MM {
                for d in &mut direction {
                    *d *= MAX_STEP_MM / longest;
                }
            }
            let slope: f64 = grad.iter().zip(&direction).map(|(g, d)| g.dot(d)).sum();
            let mut alpha = 1.0;
            let mut accepted = false;
            for _ in 0..30 {
                let trial: Vec<Vector3<f64>> = self
                    .x
                    .iter()
                    .zip(&direction)
                    .map(|(x, d)| x + d * alpha)
                    .collect();
                let e = self.potential(f, &trial, Some(&mut trial_grad));
                if e <= energy + 1e-4 * alpha * slope.min(0.0)
                    || (e - energy).abs() < 1e-12 * energy.abs().max(1.0)
                {
                    self.x = trial;
                    energy = e;
                    std::mem::swap(&mut grad, &mut trial_grad);
                    accepted = true;
                    break;
                }
                alpha *= 0.5;
            }
            residual = max_norm(&grad);
            if iterations + 1 >= self.config.max_newton_iterations {
                tracing::debug!(
                    iterations,
                    alpha,
                    shift,
                    residual,
                    "rig Newton at its iteration cap"
                );
            }
            if !accepted {
                break;
            }
            // Semi-smooth stagnation (a node on a wall-junction crease or at
            // the stick/slip kink): short steps that barely move. Stop once
            // the residual is far below the reference sensor's resolution.
            if alpha < 0.05 {
                stalled += 1;
                if stalled >= 3 && residual < 10.0 * self.config.tolerance_n {
                    break;
                }
            } else {
                stalled = 0;
            }
        }
        (iterations, residual)
    }

    fn refresh_candidates(&mut self) {
        for (i, node) in self.nodes.iter_mut().enumerate() {
            if (self.x[i] - node.candidates_at).norm() > 0.5 * CANDIDATE_MARGIN_MM {
                node.candidates_at = self.x[i];
                let mut list = std::mem::take(&mut node.candidates);
                self.phantom
                    .candidates(&self.x[i], CANDIDATE_MARGIN_MM, &mut list);
                node.candidates = list;
            }
        }
    }

    /// Lagged normal forces and normals from the current positions.
    fn update_normals(&mut self) -> f64 {
        let kn = self.config.wall_stiffness_n_per_mm;
        let mut change: f64 = 0.0;
        for i in 0..self.x.len() {
            let (gap, normal) = self.wall(i, &self.x[i]);
            let force = kn * gap.max(0.0);
            let node = &mut self.nodes[i];
            change = change.max((force - node.normal_force_n).abs());
            node.normal_force_n = force;
            if force > 0.0 {
                node.normal = normal;
            }
        }
        change
    }

    /// One incremental equilibrium: Newton solves with the normal forces
    /// lagged, and the stuck nodes whose static cone broke re-solved with the
    /// kinetic coefficient, then the friction state is committed.
    fn solve_step(&mut self) -> Result<SimState, SimError> {
        let friction = self.config.friction;
        for node in &mut self.nodes {
            node.mu = if node.slipping {
                friction.mu_kinetic
            } else {
                friction.mu_static
            };
        }
        self.refresh_candidates();
        let mut frozen = self.frozen();
        let mut iterations = 0;
        let mut residual = f64::INFINITY;
        // The lagged normal forces of the last solve: the reported friction
        // must be the one the equilibrium was found with.
        let mut solved_with: Vec<(f64, Vector3<f64>, f64)> = Vec::new();
        for round in 0..8 {
            if round > 0 {
                // The material frame follows the new shape (lagged frame
                // iteration): re-solve while the rest curvature moves.
                let refreshed = self.frozen();
                let moved = refreshed
                    .rest_binormal
                    .iter()
                    .zip(&frozen.rest_binormal)
                    .map(|(a, b)| (a - b).norm())
                    .fold(0.0, f64::max);
                frozen = refreshed;
                if moved < 1e-4 && round > 1 {
                    break;
                }
            }
            let (it, res) = self.newton(&frozen);
            iterations += it;
            residual = res;
            solved_with = self
                .nodes
                .iter()
                .map(|n| (n.normal_force_n, n.normal, n.mu))
                .collect();
            let normal_change = self.update_normals();
            let mut broke = false;
            let kt = self.config.stick_stiffness_n_per_mm;
            for (i, node) in self.nodes.iter_mut().enumerate() {
                if node.normal_force_n <= 0.0 || node.mu != friction.mu_static {
                    continue;
                }
                if kt * node.slip_mm(&self.x[i]).norm() > node.friction_cap_n() * (1.0 + 1e-9) {
                    node.mu = friction.mu_kinetic;
                    broke = true;
                }
            }
            if !broke && normal_change < 1e-3 && self.config.tip_curve.is_none() {
                break;
            }
        }
        for (i, x) in self.x.iter().enumerate() {
            let (gap, _) = self.wall(i, x);
            if gap > 2.0 {
                return Err(SimError::Escaped {
                    node: i,
                    gap_mm: gap,
                });
            }
        }
        let updated: Vec<(f64, Vector3<f64>, f64)> = self
            .nodes
            .iter()
            .map(|n| (n.normal_force_n, n.normal, n.mu))
            .collect();
        for (node, &(force, normal, mu)) in self.nodes.iter_mut().zip(&solved_with) {
            (node.normal_force_n, node.normal, node.mu) = (force, normal, mu);
        }
        let state = self.state(&frozen, iterations, residual);
        for (node, &(force, normal, mu)) in self.nodes.iter_mut().zip(&updated) {
            (node.normal_force_n, node.normal, node.mu) = (force, normal, mu);
        }
        self.commit_friction();
        Ok(state)
    }

    /// Anchors follow slipping nodes; nodes off the wall forget theirs.
    fn commit_friction(&mut self) {
        let kt = self.config.stick_stiffness_n_per_mm;
        for (i, node) in self.nodes.iter_mut().enumerate() {
            if node.normal_force_n <= 0.0 {
                node.anchor = self.x[i];
                node.slipping = false;
                continue;
            }
            let u = node.slip_mm(&self.x[i]);
            let r = node.friction_cap_n() / kt;
            let len = u.norm();
            if len > r * (1.0 + 1e-9) {
                node.anchor += u * (1.0 - r / len);
                node.slipping = true;
            } else {
                node.slipping = false;
            }
        }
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

fn max_norm(v: &[Vector3<f64>]) -> f64 {
    v.iter().map(|g| g.norm()).fold(0.0, f64::max)
}

/// Rotates `v` by the smallest rotation taking unit `from` to unit `to`.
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
