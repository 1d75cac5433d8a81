//! Newton's method on the free node positions: the exact wall and
//! friction Hessian blocks plus a finite-difference banded rod part, solved
//! by banded Cholesky, with the lagged normals and contact candidates.

use super::*;

/// Candidate capsules are gathered within this margin and refreshed when a
/// node has moved half of it.
pub(super) const CANDIDATE_MARGIN_MM: f64 = 6.0;
/// Largest node displacement of one Newton step, mm (keeps a step from
/// jumping through a wall).
const MAX_STEP_MM: f64 = 2.0;
/// Hessian by finite differences of the analytic gradient, perturbing every
/// fifth node at once (nodes couple only with neighbours two away).
const COLOURS: usize = 5;
const FD_STEP_MM: f64 = 1e-6;
/// Half-bandwidth of the Newton matrix: 3 coordinates x 2 nodes + 2.
const HALF_BAND: usize = 8;

impl CatheterInPhantom {
    /// Newton on the free nodes with a finite-difference banded Hessian, a
    /// shifted Cholesky for non-convex iterates and a backtracking line search.
    pub(super) fn newton(&mut self, f: &Frozen) -> (usize, f64) {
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

    pub(super) fn refresh_candidates(&mut self) {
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
    pub(super) fn update_normals(&mut self) -> f64 {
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
    pub(super) fn solve_step(&mut self) -> Result<SimState, SimError> {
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
}

fn max_norm(v: &[Vector3<f64>]) -> f64 {
    v.iter().map(|g| g.norm()).fold(0.0, f64::max)
}
