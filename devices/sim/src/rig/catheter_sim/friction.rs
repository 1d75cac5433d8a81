//! The elasto-plastic (regularised Coulomb) friction of each free node:
//! its anchor, its slip and the Huber potential that makes stick-slip.

use super::*;

/// Friction state of one free node.
#[derive(Debug, Clone)]
pub(super) struct NodeState {
    pub(super) anchor: Vector3<f64>,
    pub(super) slipping: bool,
    /// Lagged normal force, N, and wall normal.
    pub(super) normal_force_n: f64,
    pub(super) normal: Vector3<f64>,
    /// Friction coefficient for this step.
    pub(super) mu: f64,
    pub(super) candidates: Vec<usize>,
    pub(super) candidates_at: Vector3<f64>,
}

impl NodeState {
    /// Displacement from the anchor in the (lagged) wall's tangent plane, mm.
    pub(super) fn slip_mm(&self, x: &Vector3<f64>) -> Vector3<f64> {
        let d = x - self.anchor;
        d - self.normal * self.normal.dot(&d)
    }

    /// Largest friction force, N: mu times the lagged normal force.
    pub(super) fn friction_cap_n(&self) -> f64 {
        self.mu * self.normal_force_n
    }

    /// The elasto-plastic friction potential (a Huber function of the slip:
    /// a stuck spring of stiffness `kt` inside the cone, a constant drag
    /// outside): energy, gradient (minus the friction force on the node) and
    /// Hessian block.
    pub(super) fn friction_terms(
        &self,
        x: &Vector3<f64>,
        kt: f64,
    ) -> (f64, Vector3<f64>, Matrix3<f64>) {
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

impl CatheterInPhantom {
    /// Anchors follow slipping nodes; nodes off the wall forget theirs.
    pub(super) fn commit_friction(&mut self) {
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
}
