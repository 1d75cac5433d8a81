//! `icord`: iCORD (thesis Chapter 4) made well posed. The published method
//! evaluates the balance only at s0 = 1 with the port's force and moment
//! unknown, where every load set fits (docs/thesis.md); here, as in `balance`, the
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
//!
//! Friction (`IcordOptions::friction`, `estimate::friction`): a Gaussian of
//! normal density a g(sigma) carries the kinetic friction
//! -signed_mu(sigma) |a| g(sigma) d1(sigma), a third column per Gaussian
//! scaled by |a|; the magnitudes are the fixed point of the least squares
//! with the friction of the current ones on the right, in the swarms'
//! objective (on the interpolated Gram matrix) as in the exact fit, so the
//! selection sees the friction's part of the bending.

use super::friction::{self, Friction};
use super::moment_balance::{
    bic, contacts_significant, curvature_resolution_per_mm, effective_samples, summarize, Balance,
    FittedLoads, ForceSpread, MIN_CONTACT_FORCE_N,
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
    /// Kinetic friction along the material velocity (needs the previous
    /// frame); None: frictionless contacts.
    pub friction: Option<Friction>,
    /// A pre-curved tip: its rest moment (two free components over its
    /// length, as in `balance`) is projected out of the balance, so the
    /// rest curvature is not read as a couple of loads at the tip.
    pub tip_curve: Option<crate::catheter::TipCurve>,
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
            friction: None,
            tip_curve: None,
        }
    }
}

/// The load integrals' nodes: midpoints over [s_min, 1].
struct Nodes {
    s: Vec<f64>,
    position: Vec<Vector3<f64>>,
    /// Directions of the density's components: d2, d3 and, with friction,
    /// the friction per unit normal density, -signed_mu d1 (zero where the
    /// contact would stick).
    d: Vec<[Vector3<f64>; 3]>,
    /// L ds, mm.
    weight_mm: f64,
}

/// One Gaussian's two columns (components d2, d3 of its density) and what
/// each unit magnitude does at the port; a third for its friction, the
/// kinetic friction of a unit normal density (zero without friction).
struct GaussianColumns {
    /// 2 J x 3.
    columns: DMatrix<f64>,
    /// Total force per unit magnitude, N (per N/mm).
    force: [Vector3<f64>; 3],
    /// Moment about the port per unit magnitude.
    moment_about_port: [Vector3<f64>; 3],
}

struct Model<'a> {
    balance: &'a Balance,
    nodes: Nodes,
    spread: f64,
    port: Vector3<f64>,
    /// Whether the loads carry friction (the third component).
    friction: bool,
    /// Orthonormal columns of a pre-curved tip's rest moment, projected out
    /// of every load column (variable projection of the two nuisance
    /// components); the balance's rhs is projected once.
    rest: Option<DMatrix<f64>>,
}

impl Model<'_> {
    fn gaussian(&self, beta: f64) -> GaussianColumns {
        let n = &self.nodes;
        let q = n.s.len();
        let j = self.balance.stations.len();
        // Cumulative force and moment about the origin from the tip down.
        let components = if self.friction { 3 } else { 2 };
        let mut force = vec![[Vector3::zeros(); 3]; q + 1];
        let mut moment = vec![[Vector3::zeros(); 3]; q + 1];
        for k in (0..q).rev() {
            let x = (n.s[k] - beta) / self.spread;
            let g = if x.abs() < 4.0 {
                (-x * x).exp() * n.weight_mm
            } else {
                0.0
            };
            for c in 0..components {
                let f = n.d[k][c] * g;
                force[k][c] = force[k + 1][c] + f;
                moment[k][c] = moment[k + 1][c] + n.position[k].cross(&f);
            }
        }
        let mut columns = DMatrix::zeros(2 * j, 3);
        let mut first = 0;
        for (row, st) in self.balance.stations.iter().enumerate() {
            while first < q && n.s[first] <= st.s {
                first += 1;
            }
            for c in 0..components {
                let m = moment[first][c] - st.position.cross(&force[first][c]);
                columns[(2 * row, c)] = m.dot(&st.d2);
                columns[(2 * row + 1, c)] = m.dot(&st.d3);
            }
        }
        if let Some(q) = &self.rest {
            columns -= q * (q.transpose() * &columns);
        }
        let about_port = |c: usize| moment[0][c] - self.port.cross(&force[0][c]);
        GaussianColumns {
            columns,
            force: force[0],
            moment_about_port: [about_port(0), about_port(1), about_port(2)],
        }
    }
}

/// The grid's Gram matrix and right-hand side, interpolated in beta.
struct Interpolated {
    beta: Vec<f64>,
    min_separation: f64,
    /// Columns per locus: 2 (d2, d3), or 3 with the friction's.
    components: usize,
    /// (cG x cG) Gram of the grid columns.
    gram: DMatrix<f64>,
    /// Columns' products with the measured moments (cG).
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
    /// forces). With friction, the magnitudes are the fixed point of the
    /// normal equations with the friction of the current magnitudes on the
    /// right (as `friction::iterate` on the exact columns).
    fn rss(&self, betas: &[f64]) -> f64 {
        let n = betas.len();
        for i in 0..n {
            for j in i + 1..n {
                if (betas[i] - betas[j]).abs() < self.min_separation {
                    return f64::INFINITY;
                }
            }
        }
        let c = self.components;
        let at: Vec<(usize, f64)> = betas.iter().map(|b| self.locate(*b)).collect();
        let weights = |k: usize| {
            let (i, t) = at[k];
            [(i, 1.0 - t), (i + 1, t)]
        };
        // Gram and right-hand side at the loci, ordered normal components
        // first (2n), then the friction columns (n).
        let p = c * n;
        let index = |r: usize| {
            if r < 2 * n {
                (r / 2, r % 2)
            } else {
                (r - 2 * n, 2)
            }
        };
        let mut a = DMatrix::zeros(p, p);
        let mut b = DVector::zeros(p);
        for r in 0..p {
            let (kr, cr) = index(r);
            for (gi, wi) in weights(kr) {
                b[r] += wi * self.rhs[c * gi + cr];
            }
            for col in r..p {
                let (kc, cc) = index(col);
                let mut v = 0.0;
                for (gi, wi) in weights(kr) {
                    for (gj, wj) in weights(kc) {
                        v += wi * wj * self.gram[(c * gi + cr, c * gj + cc)];
                    }
                }
                a[(r, col)] = v;
                a[(col, r)] = v;
            }
        }
        let m = 2 * n;
        let mut normal = a.view((0, 0), (m, m)).into_owned();
        let ridge = 1e-12 * normal.trace().max(1e-300);
        for i in 0..m {
            normal[(i, i)] += ridge;
        }
        let Some(ch) = normal.clone().cholesky() else {
            return f64::INFINITY;
        };
        let b_normal = b.rows(0, m).into_owned();
        let frictionless = || (self.rhs_norm2 - b_normal.dot(&ch.solve(&b_normal))).max(0.0);
        if c == 2 {
            return frictionless();
        }
        let cross = a.view((0, m), (m, n));
        let scales = |x: &DVector<f64>| DVector::from_fn(n, |k, _| x[2 * k].hypot(x[2 * k + 1]));
        let first = ch.solve(&b_normal);
        let mut x = first.clone();
        for _ in 0..8 {
            let next = ch.solve(&(&b_normal - cross * scales(&x)));
            let change = (&next - &x).amax();
            x = next;
            if change < 1e-9 * (1.0 + x.amax()) {
                if x.norm() > 3.0 * first.norm() + 1e-12 {
                    break;
                }
                let t = scales(&x);
                let rss = self.rhs_norm2 - 2.0 * x.dot(&b_normal) - 2.0 * t.dot(&b.rows(m, n))
                    + x.dot(&(&normal * &x))
                    + 2.0 * x.dot(&(cross * &t))
                    + t.dot(&(a.view((m, m), (n, n)) * &t));
                return rss.max(0.0);
            }
        }
        frictionless()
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
    let mut balance = Balance::measure(
        shape,
        options.ei_nmm2,
        &tip_moment,
        options.s_min,
        options.s_max,
        j,
    );
    // The rest columns are disjoint indicators: normalised, orthonormal.
    let rest = balance.rest_columns(shape, options.tip_curve).map(|mut r| {
        for mut column in r.column_iter_mut() {
            column.unscale_mut(column.norm());
        }
        r
    });
    if let Some(q) = &rest {
        balance.rhs -= q * (q.transpose() * &balance.rhs);
    }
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
        let signed_mu = options
            .friction
            .as_ref()
            .map_or(0.0, |f| f.signed_mu(s, &x.frame.d1));
        nodes.s.push(s);
        nodes.position.push(x.position_mm);
        nodes
            .d
            .push([x.frame.d2, x.frame.d3, -x.frame.d1 * signed_mu]);
    }
    let model = Model {
        balance: &balance,
        nodes,
        spread: options.spread,
        port: shape.sample(0.0).position_mm,
        friction: options.friction.is_some(),
        rest,
    };
    // Loci at least one spread above s_min: a Gaussian lower than that lies
    // mostly where no station sees it, and its magnitude is unbounded.
    let (lo, hi) = (options.s_min + options.spread, 1.0);
    let g = options.grid.max(4);
    let grid_beta: Vec<f64> = (0..g)
        .map(|k| lo + (hi - lo) * k as f64 / (g - 1) as f64)
        .collect();
    // Friction bends the rod as well (a selection blind to it explains its
    // part with extra contacts): with a friction model the swarms see each
    // Gaussian's friction column too.
    let c = if model.friction { 3 } else { 2 };
    let mut all = DMatrix::zeros(balance.rows(), c * g);
    for (k, beta) in grid_beta.iter().enumerate() {
        let cols = model.gaussian(*beta).columns;
        for comp in 0..c {
            all.column_mut(c * k + comp).copy_from(&cols.column(comp));
        }
    }
    let interpolated = Interpolated {
        beta: grid_beta,
        min_separation: options.min_separation,
        components: c,
        gram: all.transpose() * &all,
        rhs: all.transpose() * &balance.rhs,
        rhs_norm2: balance.rhs.norm_squared(),
    };
    let n_eff = effective_samples(shape);
    let loci = select_loci(&model, &interpolated, shape, n_eff, (lo, hi), options);
    let (columns, x, rss, friction_scale) = fit_with_friction(&model, &loci, options);
    let mut contacts = Vec::with_capacity(loci.len());
    let mut unit_forces = Vec::with_capacity(2 * loci.len());
    let mut moment_about_port_nmm = Vector3::zeros();
    let mut friction_n = Vector3::zeros();
    for (k, (beta, cols)) in loci.iter().zip(&columns).enumerate() {
        let friction = cols.force[2] * friction_scale[k];
        let force = cols.force[0] * x[2 * k] + cols.force[1] * x[2 * k + 1] + friction;
        moment_about_port_nmm += cols.moment_about_port[0] * x[2 * k]
            + cols.moment_about_port[1] * x[2 * k + 1]
            + cols.moment_about_port[2] * friction_scale[k];
        friction_n += friction;
        unit_forces.extend([cols.force[0], cols.force[1]]);
        contacts.push(Contact {
            s: *beta,
            position_mm: shape.sample(*beta).position_mm,
            force_n: force,
        });
    }
    let design = design_of(&columns, balance.rows());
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
            friction_n,
        },
        n_eff,
        options.ei_rel_uncertainty,
        &tip_moment,
    )
}

/// The loci of the moments `rhs`: one swarm per contact count, in
/// parallel, the count by BIC, floored at the curvature resolution as in
/// balance; a solution with a negligible or insignificant load is not that
/// count.
fn select_loci(
    model: &Model,
    interpolated: &Interpolated,
    shape: &Shape,
    n_eff: f64,
    (lo, hi): (f64, f64),
    options: &IcordOptions,
) -> Vec<f64> {
    let counts: Vec<usize> = (1..=options.max_contacts.max(1)).collect();
    let workers = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(counts.len());
    let mut results: Vec<(usize, Vec<f64>, f64)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                let counts = &counts;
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

    let rows = model.balance.rows() as f64;
    let scale = rows / n_eff;
    let rss_floor = rows * (options.ei_nmm2 * curvature_resolution_per_mm(shape)).powi(2);
    let criterion = |rss: f64, k: usize| bic(rss.max(rss_floor) / scale, n_eff, 3 * k);
    let mut best: (Vec<f64>, f64) = (Vec::new(), criterion(interpolated.rhs_norm2, 0));
    for (n, loci, _) in results {
        let (columns, x, rss, _) = fit_with_friction(model, &loci, options);
        if columns.is_empty() {
            continue;
        }
        let design = design_of(&columns, model.balance.rows());
        // The residual variance over the fit's effective samples.
        let variance = rss.max(rss_floor) / (n_eff - x.len() as f64).max(1.0);
        if !contacts_significant(&design, &x, variance, ForceSpread::Total, 0.0) {
            continue;
        }
        let negligible = columns.iter().enumerate().any(|(k, cols)| {
            (cols.force[0] * x[2 * k] + cols.force[1] * x[2 * k + 1]).norm() < MIN_CONTACT_FORCE_N
        });
        let b = criterion(rss, n);
        if !negligible && b < best.1 {
            best = (loci, b);
        }
    }
    best.0
}

/// The normal magnitudes at `loci` with their friction against the
/// measured moments (frictionless without a friction model): (columns,
/// magnitudes, RSS, each contact's friction scale |a_k|: its friction is
/// that times its third column). No columns where the fit fails.
fn fit_with_friction(
    model: &Model,
    loci: &[f64],
    options: &IcordOptions,
) -> (Vec<GaussianColumns>, DVector<f64>, f64, Vec<f64>) {
    let rhs = &model.balance.rhs;
    let none = || DVector::zeros(model.balance.rows());
    let Some((columns, x, rss)) = exact_fit(model, loci, rhs) else {
        return (
            Vec::new(),
            DVector::zeros(0),
            rhs.norm_squared(),
            Vec::new(),
        );
    };
    if options.friction.is_none() || loci.is_empty() {
        return (columns, x, rss, vec![0.0; loci.len()]);
    }
    let design = design_of(&columns, model.balance.rows());
    let scales = |x: &DVector<f64>| -> Vec<f64> {
        (0..loci.len())
            .map(|k| x[2 * k].hypot(x[2 * k + 1]))
            .collect()
    };
    let moments_of = |scale: &[f64]| -> DVector<f64> {
        let mut m = none();
        for (cols, a) in columns.iter().zip(scale) {
            m += cols.columns.column(2) * *a;
        }
        m
    };
    let ((x, rss), forces) = friction::iterate(
        rhs,
        (x, rss),
        |x| {
            let scale = scales(x);
            let forces = columns
                .iter()
                .zip(&scale)
                .map(|(cols, a)| cols.force[2] * *a)
                .collect();
            (forces, moments_of(&scale))
        },
        |measured| {
            let b = DMatrix::from_column_slice(measured.len(), 1, measured.as_slice());
            let x = crate::shape::lstsq::solve_qr(design.clone(), b)?
                .column(0)
                .into_owned();
            let rss = (&design * &x - measured).norm_squared();
            Some((x, rss))
        },
    );
    // iterate falls back to the frictionless solution, with zero friction,
    // when the friction does not settle.
    if forces.iter().all(|f| *f == Vector3::zeros()) {
        return (columns, x, rss, vec![0.0; loci.len()]);
    }
    let scale = scales(&x);
    (columns, x, rss, scale)
}

/// The 2 J x 2n normal columns of `columns`.
fn design_of(columns: &[GaussianColumns], rows: usize) -> DMatrix<f64> {
    DMatrix::from_fn(rows, 2 * columns.len(), |r, c| {
        columns[c / 2].columns[(r, c % 2)]
    })
}

/// Exact columns at `loci` and the least-squares magnitudes against the
/// moments `rhs`: (columns, magnitudes, RSS).
fn exact_fit(
    model: &Model,
    loci: &[f64],
    rhs: &DVector<f64>,
) -> Option<(Vec<GaussianColumns>, DVector<f64>, f64)> {
    let columns: Vec<GaussianColumns> = loci.iter().map(|b| model.gaussian(*b)).collect();
    if columns.is_empty() {
        return Some((columns, DVector::zeros(0), rhs.norm_squared()));
    }
    let a = design_of(&columns, model.balance.rows());
    let b = DMatrix::from_column_slice(rhs.len(), 1, rhs.as_slice());
    let x = crate::shape::lstsq::solve_qr(a.clone(), b)?
        .column(0)
        .into_owned();
    let rss = (a * &x - rhs).norm_squared();
    Some((columns, x, rss))
}

#[cfg(test)]
mod tests;
