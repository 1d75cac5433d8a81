//! `icord`: iCORD (thesis Chapter 4) made well posed. The published method
//! evaluates the balance only at s0 = 1 with the port's force and moment
//! unknown, where every load set fits (NOTES.md); here, as in `balance`, the
//! residual of Eq. 73-76 is enforced along the whole rod in its two bending
//! components: the measured moment EI u(s) against the moment about c(s) of
//! the loads distal to s (the corrected integrand (c(sigma) - c(s)) x f).
//!
//! Loads are the sliding Gaussians of Eq. 78, line densities in the normal
//! plane f(sigma) = sum_j (a_j2 d2 + a_j3 d3) exp(-((sigma - beta_j)/0.1)^2)
//! (N/mm), over sigma in [s_min, 1] (below s_min no station sees them). For
//! given loci beta the balance is linear in the magnitudes a, so the swarms
//! search the loci only and the magnitudes are the least-squares solution
//! (variable projection): one particle swarm per contact count n = 1 ..
//! `max_contacts`, run in parallel with the published coefficients (inertia
//! 1 -> 0.4, c1 = c2 = 1.5, at most 100 iterations), each seeded, so the
//! result does not depend on the thread schedule. The count is chosen by the
//! Bayesian information criterion on the fit's effective sample size (the
//! published "smallest n reaching the minimum residual" always takes the
//! largest n under noise).
//!
//! Speed: the columns of the balance for a Gaussian at beta are computed in
//! O(Q + J) by cumulative sums from the tip (M(s) = T(s) - c(s) x F(s) with
//! F, T the force and moment about the origin of the loads beyond s), once on
//! a grid of loci; a swarm's objective interpolates their Gram matrix
//! linearly in beta, so one evaluation costs O(n^3), not O(J Q n).

use super::moment_balance::{
    bic, curvature_resolution_per_mm, effective_samples, pairs_significant, summarize, Balance,
    FittedLoads, MIN_CONTACT_FORCE_N,
};
use super::{swarm, Contact, ForceEstimate};
use crate::shape::Shape;
use nalgebra::{DMatrix, DVector, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Settings of [`estimate`].
#[derive(Debug, Clone, PartialEq)]
pub struct IcordOptions {
    /// Bending stiffness EI, N*mm^2.
    pub ei_nmm2: f64,
    /// Its relative 1-sigma uncertainty.
    pub ei_rel_uncertainty: f64,
    /// Largest contact count searched (the thesis: 10).
    pub max_contacts: usize,
    /// Spread of the Gaussian loads in s (Eq. 78: 1/10).
    pub spread: f64,
    /// Stations where the balance is evaluated.
    pub evaluations: usize,
    /// Quadrature nodes of the load integrals.
    pub quadrature: usize,
    /// Grid of loci whose columns the swarms interpolate.
    pub grid: usize,
    pub s_min: f64,
    pub s_max: f64,
    /// Smallest distance between two loci, in s (the Gaussians' spread).
    pub min_separation: f64,
    /// Particles per swarm (the thesis does not give it).
    pub particles: usize,
    /// Most iterations per swarm (the thesis: 100).
    pub iterations: usize,
    pub seed: u64,
    /// A known tip moment (steerable catheters), N*mm, world frame.
    pub tip_moment_nmm: Option<Vector3<f64>>,
}

impl IcordOptions {
    pub fn new(ei_nmm2: f64, ei_rel_uncertainty: f64) -> IcordOptions {
        IcordOptions {
            ei_nmm2,
            ei_rel_uncertainty,
            max_contacts: 6,
            spread: 0.1,
            evaluations: 60,
            quadrature: 160,
            grid: 90,
            s_min: 0.1,
            s_max: 0.95,
            min_separation: 0.1,
            particles: 24,
            iterations: 100,
            seed: 1,
            tip_moment_nmm: None,
        }
    }
}

/// The load integrals' nodes: midpoints over [s_min, 1].
struct Nodes {
    s: Vec<f64>,
    position: Vec<Vector3<f64>>,
    d: Vec<[Vector3<f64>; 2]>,
    /// L ds, mm.
    weight_mm: f64,
}

/// One Gaussian's two columns (components d2, d3 of its density) and what
/// each unit magnitude does at the port.
struct GaussianColumns {
    /// 2 J x 2.
    columns: DMatrix<f64>,
    /// Total force per unit magnitude, N (per N/mm).
    force: [Vector3<f64>; 2],
    /// Moment about the port per unit magnitude.
    moment_about_port: [Vector3<f64>; 2],
}

struct Model<'a> {
    balance: &'a Balance,
    nodes: Nodes,
    spread: f64,
    port: Vector3<f64>,
}

impl Model<'_> {
    fn gaussian(&self, beta: f64) -> GaussianColumns {
        let n = &self.nodes;
        let q = n.s.len();
        let j = self.balance.stations.len();
        // Cumulative force and moment about the origin from the tip down.
        let mut force = vec![[Vector3::zeros(); 2]; q + 1];
        let mut moment = vec![[Vector3::zeros(); 2]; q + 1];
        for k in (0..q).rev() {
            let x = (n.s[k] - beta) / self.spread;
            let g = if x.abs() < 4.0 {
                (-x * x).exp() * n.weight_mm
            } else {
                0.0
            };
            for c in 0..2 {
                let f = n.d[k][c] * g;
                force[k][c] = force[k + 1][c] + f;
                moment[k][c] = moment[k + 1][c] + n.position[k].cross(&f);
            }
        }
        let mut columns = DMatrix::zeros(2 * j, 2);
        let mut first = 0;
        for (row, st) in self.balance.stations.iter().enumerate() {
            while first < q && n.s[first] <= st.s {
                first += 1;
            }
            for c in 0..2 {
                let m = moment[first][c] - st.position.cross(&force[first][c]);
                columns[(2 * row, c)] = m.dot(&st.d2);
                columns[(2 * row + 1, c)] = m.dot(&st.d3);
            }
        }
        let about_port = |c: usize| moment[0][c] - self.port.cross(&force[0][c]);
        GaussianColumns {
            columns,
            force: force[0],
            moment_about_port: [about_port(0), about_port(1)],
        }
    }
}

/// The grid's Gram matrix and right-hand side, interpolated in beta.
struct Interpolated {
    beta: Vec<f64>,
    min_separation: f64,
    /// (2G x 2G) Gram of the grid columns.
    gram: DMatrix<f64>,
    /// Columns' products with the measured moments (2G).
    rhs: DVector<f64>,
    rhs_norm2: f64,
}

impl Interpolated {
    /// (grid index, weight of the next one) of `beta`.
    fn locate(&self, beta: f64) -> (usize, f64) {
        let g = self.beta.len();
        let h = (self.beta[g - 1] - self.beta[0]) / (g - 1) as f64;
        let x = ((beta - self.beta[0]) / h).clamp(0.0, (g - 1) as f64 - 1e-9);
        let i = x.floor() as usize;
        (i, x - i as f64)
    }

    /// Residual sum of squares of the best magnitudes for loci `betas`
    /// (infinite for loci closer than `min_separation`: two Gaussians that
    /// close are one patch, and as a pair they fit noise with large opposite
    /// forces).
    fn rss(&self, betas: &[f64]) -> f64 {
        let n = betas.len();
        for i in 0..n {
            for j in i + 1..n {
                if (betas[i] - betas[j]).abs() < self.min_separation {
                    return f64::INFINITY;
                }
            }
        }
        let at: Vec<(usize, f64)> = betas.iter().map(|b| self.locate(*b)).collect();
        let p = 2 * n;
        let weights = |k: usize| {
            let (i, t) = at[k];
            [(i, 1.0 - t), (i + 1, t)]
        };
        let mut a = DMatrix::zeros(p, p);
        let mut b = DVector::zeros(p);
        for r in 0..p {
            let (kr, cr) = (r / 2, r % 2);
            for (gi, wi) in weights(kr) {
                b[r] += wi * self.rhs[2 * gi + cr];
            }
            for c in r..p {
                let (kc, cc) = (c / 2, c % 2);
                let mut v = 0.0;
                for (gi, wi) in weights(kr) {
                    for (gj, wj) in weights(kc) {
                        v += wi * wj * self.gram[(2 * gi + cr, 2 * gj + cc)];
                    }
                }
                a[(r, c)] = v;
                a[(c, r)] = v;
            }
        }
        let ridge = 1e-12 * (0..p).map(|i| a[(i, i)]).sum::<f64>().max(1e-300);
        for i in 0..p {
            a[(i, i)] += ridge;
        }
        match a.cholesky() {
            Some(ch) => (self.rhs_norm2 - b.dot(&ch.solve(&b))).max(0.0),
            None => f64::INFINITY,
        }
    }
}

/// Best loci of one particle swarm with `n` Gaussians, and their RSS.
fn swarm(
    model: &Interpolated,
    n: usize,
    lo: f64,
    hi: f64,
    options: &IcordOptions,
) -> (Vec<f64>, f64) {
    let mut rng =
        StdRng::seed_from_u64(options.seed.wrapping_mul(1_000_003).wrapping_add(n as u64));
    let particles = options.particles.max(2);
    let span = hi - lo;
    let v_max = 0.2 * span;
    let mut x: Vec<Vec<f64>> = (0..particles)
        .map(|_| (0..n).map(|_| rng.random_range(lo..hi)).collect())
        .collect();
    let mut v: Vec<Vec<f64>> = (0..particles)
        .map(|_| (0..n).map(|_| rng.random_range(-v_max..v_max)).collect())
        .collect();
    let mut best_x = x.clone();
    let mut best_f: Vec<f64> = x.iter().map(|p| model.rss(p)).collect();
    let mut g = swarm::best(&best_f);
    let (mut global_x, mut global_f) = (best_x[g].clone(), best_f[g]);
    let iterations = options.iterations.max(1);
    let mut stalled = 0;
    for it in 0..iterations {
        let inertia = swarm::inertia(it, iterations);
        for p in 0..particles {
            for d in 0..n {
                let vel = swarm::velocity(
                    &mut rng,
                    inertia,
                    v[p][d],
                    x[p][d],
                    best_x[p][d],
                    global_x[d],
                );
                v[p][d] = vel.clamp(-v_max, v_max);
                let mut y = x[p][d] + v[p][d];
                if y < lo {
                    y = lo + (lo - y).min(span);
                    v[p][d] = -v[p][d];
                } else if y > hi {
                    y = hi - (y - hi).min(span);
                    v[p][d] = -v[p][d];
                }
                x[p][d] = y;
            }
            let f = model.rss(&x[p]);
            if f < best_f[p] {
                best_f[p] = f;
                best_x[p] = x[p].clone();
            }
        }
        g = swarm::best(&best_f);
        if best_f[g] < global_f * (1.0 - 1e-9) {
            global_f = best_f[g];
            global_x = best_x[g].clone();
            stalled = 0;
        } else {
            stalled += 1;
            // The published rule stops at a residual threshold; a stalled
            // swarm is the well-posed equivalent.
            if stalled >= 20 {
                break;
            }
        }
    }
    global_x.sort_by(f64::total_cmp);
    (global_x, global_f)
}

/// Estimates the contact forces of one fitted frame.
pub fn estimate(shape: &Shape, options: &IcordOptions) -> ForceEstimate {
    let tip_moment = options.tip_moment_nmm.unwrap_or_else(Vector3::zeros);
    let j = options.evaluations.max(4);
    let balance = Balance::measure(
        shape,
        options.ei_nmm2,
        &tip_moment,
        options.s_min,
        options.s_max,
        j,
    );
    let q = options.quadrature.max(8);
    let h = (1.0 - options.s_min) / q as f64;
    let mut nodes = Nodes {
        s: Vec::with_capacity(q),
        position: Vec::with_capacity(q),
        d: Vec::with_capacity(q),
        weight_mm: h * shape.length_mm(),
    };
    for k in 0..q {
        let s = options.s_min + (k as f64 + 0.5) * h;
        let x = shape.sample(s);
        nodes.s.push(s);
        nodes.position.push(x.position_mm);
        nodes.d.push([x.frame.d2, x.frame.d3]);
    }
    let model = Model {
        balance: &balance,
        nodes,
        spread: options.spread,
        port: shape.sample(0.0).position_mm,
    };
    // Loci at least one spread above s_min: a Gaussian lower than that lies
    // mostly where no station sees it, and its magnitude is unbounded.
    let (lo, hi) = (options.s_min + options.spread, 1.0);
    let g = options.grid.max(4);
    let grid_beta: Vec<f64> = (0..g)
        .map(|k| lo + (hi - lo) * k as f64 / (g - 1) as f64)
        .collect();
    let mut all = DMatrix::zeros(balance.rows(), 2 * g);
    for (k, beta) in grid_beta.iter().enumerate() {
        let cols = model.gaussian(*beta).columns;
        all.column_mut(2 * k).copy_from(&cols.column(0));
        all.column_mut(2 * k + 1).copy_from(&cols.column(1));
    }
    let interpolated = Interpolated {
        beta: grid_beta,
        min_separation: options.min_separation,
        gram: all.transpose() * &all,
        rhs: all.transpose() * &balance.rhs,
        rhs_norm2: balance.rhs.norm_squared(),
    };

    // One swarm per contact count, in parallel.
    let counts: Vec<usize> = (1..=options.max_contacts.max(1)).collect();
    let workers = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(counts.len());
    let mut results: Vec<(usize, Vec<f64>, f64)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                let counts = &counts;
                let interpolated = &interpolated;
                scope.spawn(move || {
                    counts
                        .iter()
                        .skip(w)
                        .step_by(workers)
                        .map(|&n| {
                            let (x, f) = swarm(interpolated, n, lo, hi, options);
                            (n, x, f)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("swarm thread"))
            .collect()
    });
    results.sort_by_key(|r| r.0);

    // The count by BIC, floored at the curvature resolution as in balance;
    // a solution with a negligible load is not that count.
    let n_eff = effective_samples(shape);
    let rows = balance.rows() as f64;
    let scale = rows / n_eff;
    let rss_floor = rows * (options.ei_nmm2 * curvature_resolution_per_mm(shape)).powi(2);
    let criterion = |rss: f64, k: usize| bic(rss.max(rss_floor) / scale, n_eff, 3 * k);
    let mut best: (Vec<f64>, f64, f64) = (
        Vec::new(),
        interpolated.rhs_norm2,
        criterion(interpolated.rhs_norm2, 0),
    );
    for (n, loci, _) in results {
        let exact = exact_fit(&model, &loci, &balance);
        let Some((columns, x, rss)) = exact else {
            continue;
        };
        let design = DMatrix::from_fn(balance.rows(), 2 * n, |r, c| {
            columns[c / 2].columns[(r, c % 2)]
        });
        if !pairs_significant(&design, &x, rss.max(rss_floor), n_eff, scale) {
            continue;
        }
        let negligible = (0..n).any(|k| {
            let cols = model.gaussian(loci[k]);
            (cols.force[0] * x[2 * k] + cols.force[1] * x[2 * k + 1]).norm() < MIN_CONTACT_FORCE_N
        });
        let b = criterion(rss, n);
        if !negligible && b < best.2 {
            best = (loci, rss, b);
        }
    }

    let loci = best.0;
    let (columns, x, rss) = exact_fit(&model, &loci, &balance).unwrap_or((
        Vec::new(),
        DVector::zeros(0),
        interpolated.rhs_norm2,
    ));
    let mut contacts = Vec::with_capacity(loci.len());
    let mut unit_forces = Vec::with_capacity(2 * loci.len());
    let mut moment_about_port_nmm = Vector3::zeros();
    for (k, (beta, cols)) in loci.iter().zip(&columns).enumerate() {
        let force = cols.force[0] * x[2 * k] + cols.force[1] * x[2 * k + 1];
        moment_about_port_nmm +=
            cols.moment_about_port[0] * x[2 * k] + cols.moment_about_port[1] * x[2 * k + 1];
        unit_forces.extend(cols.force);
        contacts.push(Contact {
            s: *beta,
            position_mm: shape.sample(*beta).position_mm,
            force_n: force,
        });
    }
    let design = DMatrix::from_fn(balance.rows(), 2 * loci.len(), |r, c| {
        columns[c / 2].columns[(r, c % 2)]
    });
    summarize(
        shape,
        FittedLoads {
            contacts,
            moment_about_port_nmm,
            design,
            unit_forces,
            rss,
            tip_from_s: 1.0 - options.spread,
            residual_nmm: None,
            row_variance: None,
        },
        n_eff,
        options.ei_rel_uncertainty,
        &tip_moment,
    )
}

/// Exact columns at `loci` and the least-squares magnitudes: (columns,
/// magnitudes, RSS).
fn exact_fit(
    model: &Model,
    loci: &[f64],
    balance: &Balance,
) -> Option<(Vec<GaussianColumns>, DVector<f64>, f64)> {
    let columns: Vec<GaussianColumns> = loci.iter().map(|b| model.gaussian(*b)).collect();
    if columns.is_empty() {
        return Some((columns, DVector::zeros(0), balance.rhs.norm_squared()));
    }
    let a = DMatrix::from_fn(balance.rows(), 2 * loci.len(), |r, c| {
        columns[c / 2].columns[(r, c % 2)]
    });
    let b = DMatrix::from_column_slice(balance.rows(), 1, balance.rhs.as_slice());
    let x = crate::shape::lstsq::solve_qr(a.clone(), b)?
        .column(0)
        .into_owned();
    let rss = (a * &x - &balance.rhs).norm_squared();
    Some((columns, x, rss))
}

#[cfg(test)]
mod tests;
