//! The catheter's total potential and its derivatives: rod bending and
//! stretching, the wall penalty and the friction potential of every free
//! node, with everything a Newton solve holds fixed.

use super::*;

/// Everything held fixed during one Newton solve.
pub(super) struct Frozen {
    pub(super) port: Vector3<f64>,
    pub(super) dir: Vector3<f64>,
    /// Rest length of the edge behind the tip, mm (the others are one spacing).
    pub(super) tip_edge_rest_mm: f64,
    /// Rest curvature binormal at chain nodes 1..=m (index 0 unused).
    pub(super) rest_binormal: Vec<Vector3<f64>>,
}

impl CatheterInPhantom {
    pub(super) fn frozen(&self) -> Frozen {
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

    pub(super) fn edge_rest(&self, f: &Frozen, j: usize, _m: usize) -> f64 {
        if j == 0 {
            f.tip_edge_rest_mm
        } else {
            self.config.node_spacing_mm
        }
    }

    /// Elastic energy of the chain (N*mm) and, if asked, its gradient on
    /// every chain node (free, port, outside).
    pub(super) fn elastic(
        &self,
        f: &Frozen,
        chain: &[Vector3<f64>],
        grad: &mut [Vector3<f64>],
    ) -> f64 {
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
    pub(super) fn wall(&self, i: usize, x: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let q =
            self.phantom
                .query_among(x, self.radius_mm, self.nodes[i].candidates.iter().copied());
        (q.gap_mm, q.normal)
    }

    /// Total potential, N*mm, and its gradient on the free nodes.
    pub(super) fn potential(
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
    pub(super) fn potential_parts(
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
    pub(super) fn wall_terms(
        &self,
        i: usize,
        x: &Vector3<f64>,
    ) -> (f64, Vector3<f64>, Matrix3<f64>) {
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
}
