//! `icord-published`: iCORD (thesis Chapter 4) exactly as printed, a
//! labelled reproduction, not an estimator to use. docs/thesis.md shows why it is
//! degenerate: the residual is evaluated at s0 = 1 only (Eq. 77), with the
//! port's force n0 and moment m0 unknowns of the inverse problem (Sec.
//! 4.2.6.1 "determine f, n0 and m0"), so every load set has a zero residual
//! for n0 = n(1) + int f and m0 = m(1) + int -c' x f. The particle swarms
//! then stop at whatever their random particles held when the residual fell
//! below the published threshold; the reported |n0| depends on the seed.
//!
//! As printed:
//! - loads: sliding Gaussians f_i(s) = sum_j a_ij exp(-((s - b_j)/0.1)^2),
//!   i = 2, 3, in the local normal plane (Eq. 68, 78), over s in [0, 1];
//! - residual (Eq. 73-77) at s0 = 1: r_n = n(1) + int_0^1 R f ds - n0,
//!   r_m = m(1) + int_0^1 -c'(s) x R f ds - m0 (the printed integrand, which
//!   docs/thesis.md corrects to (c(s) - c(s0)) x f elsewhere), with n(1) = 0 (an
//!   inextensible rod: the Eq. 60-65 "strain" measures the Bezier
//!   parameter's speed) and m(1) = EI u(1); gravity is left out (rho A g is
//!   2e-5 N/mm on the RunWay 6Fr);
//! - epsilon = |r_n|^2 + (|r_m| / L)^2 (the printed rule adds N and N*mm;
//!   docs/thesis.md: normalise the moment part by a length);
//! - ten particle swarms, n_c = 1..10, over (a_2j, a_3j, b_j, n0, m0):
//!   inertia 1 -> 0.4, c1 = c2 = 1.5, stop at epsilon < 0.01 or 100
//!   iterations; 30 particles (the swarm size is not given); the solution
//!   with the minimum residual and the smallest n_c;
//! - friction (Eq. 69) needs the frame history and is left out here.
//!
//! The reported port force is the swarm's n0 (the thesis's "insertion
//! force" |n0|), the contacts its Gaussians.

use super::{swarm, Contact, ForceEstimate};
use crate::shape::Shape;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Settings of [`estimate`].
#[derive(Debug, Clone, PartialEq)]
pub struct PublishedIcordOptions {
    pub ei_nmm2: f64,
    /// n_c = 1 ..= this (the thesis: 10).
    pub max_contacts: usize,
    pub particles: usize,
    pub iterations: usize,
    /// Stop when epsilon falls below this (the thesis: 0.01).
    pub tolerance: f64,
    /// Largest force per Gaussian and per component of n0, N (the search
    /// box; the thesis gives none: a catheter's forces stay under 5 N).
    pub force_bound_n: f64,
    pub seed: u64,
}

impl PublishedIcordOptions {
    pub fn new(ei_nmm2: f64) -> PublishedIcordOptions {
        PublishedIcordOptions {
            ei_nmm2,
            max_contacts: 10,
            particles: 30,
            iterations: 100,
            tolerance: 0.01,
            force_bound_n: 5.0,
            seed: 1,
        }
    }
}

/// Spread of the Gaussians (Eq. 78).
const SPREAD: f64 = 0.1;
/// Quadrature nodes over [0, 1].
const NODES: usize = 100;

struct Integrals {
    /// Per node: s, L ds, d2, d3, c'(s) (per unit s).
    s: Vec<f64>,
    weight_mm: f64,
    d: Vec<[Vector3<f64>; 2]>,
    tangent: Vec<Vector3<f64>>,
    /// m(1) = EI u(1), world frame, N*mm.
    m_tip: Vector3<f64>,
    length_mm: f64,
}

impl Integrals {
    /// (int R f ds, int -c' x R f ds) for Gaussians (a2, a3, b).
    fn loads(&self, gaussians: &[[f64; 3]]) -> (Vector3<f64>, Vector3<f64>) {
        let mut force = Vector3::zeros();
        let mut moment = Vector3::zeros();
        for (k, s) in self.s.iter().enumerate() {
            let mut f = Vector3::zeros();
            for g in gaussians {
                let x = (s - g[2]) / SPREAD;
                let w = (-x * x).exp();
                f += (self.d[k][0] * g[0] + self.d[k][1] * g[1]) * w;
            }
            let f = f * self.weight_mm;
            force += f;
            moment -= self.tangent[k].cross(&f);
        }
        (force, moment)
    }

    /// epsilon of Eq. 77 for a particle (n_c Gaussians, then n0, m0).
    fn epsilon(&self, particle: &[f64], n: usize) -> f64 {
        let gaussians: Vec<[f64; 3]> = (0..n)
            .map(|j| [particle[3 * j], particle[3 * j + 1], particle[3 * j + 2]])
            .collect();
        let n0 = Vector3::new(particle[3 * n], particle[3 * n + 1], particle[3 * n + 2]);
        let m0 = Vector3::new(
            particle[3 * n + 3],
            particle[3 * n + 4],
            particle[3 * n + 5],
        );
        let (force, moment) = self.loads(&gaussians);
        let r_n = force - n0;
        let r_m = self.m_tip + moment - m0;
        r_n.norm_squared() + (r_m.norm() / self.length_mm).powi(2)
    }
}

/// One swarm with n_c = `n`: (best particle, epsilon).
fn swarm(integrals: &Integrals, n: usize, options: &PublishedIcordOptions) -> (Vec<f64>, f64) {
    let mut rng = StdRng::seed_from_u64(options.seed.wrapping_mul(7919).wrapping_add(n as u64));
    // A Gaussian's total force is a sigma sqrt(pi) L.
    let a_max =
        options.force_bound_n / (SPREAD * std::f64::consts::PI.sqrt() * integrals.length_mm);
    let m_max = options.force_bound_n * integrals.length_mm;
    let dims = 3 * n + 6;
    let bounds: Vec<(f64, f64)> = (0..dims)
        .map(|d| {
            if d < 3 * n {
                if d % 3 == 2 {
                    (0.0, 1.0)
                } else {
                    (-a_max, a_max)
                }
            } else if d < 3 * n + 3 {
                (-options.force_bound_n, options.force_bound_n)
            } else {
                (-m_max, m_max)
            }
        })
        .collect();
    let particles = options.particles.max(2);
    let mut x: Vec<Vec<f64>> = (0..particles)
        .map(|_| {
            bounds
                .iter()
                .map(|(lo, hi)| rng.random_range(*lo..*hi))
                .collect()
        })
        .collect();
    let mut v: Vec<Vec<f64>> = (0..particles)
        .map(|_| {
            bounds
                .iter()
                .map(|(lo, hi)| 0.1 * (hi - lo) * (rng.random::<f64>() - 0.5))
                .collect()
        })
        .collect();
    let mut best_x = x.clone();
    let mut best_f: Vec<f64> = x.iter().map(|p| integrals.epsilon(p, n)).collect();
    let g = swarm::best(&best_f);
    let (mut global_x, mut global_f) = (best_x[g].clone(), best_f[g]);
    let iterations = options.iterations.max(1);
    for it in 0..iterations {
        if global_f < options.tolerance {
            break;
        }
        let inertia = swarm::inertia(it, iterations);
        for p in 0..particles {
            for d in 0..dims {
                v[p][d] = swarm::velocity(
                    &mut rng,
                    inertia,
                    v[p][d],
                    x[p][d],
                    best_x[p][d],
                    global_x[d],
                );
                let (lo, hi) = bounds[d];
                x[p][d] = (x[p][d] + v[p][d]).clamp(lo, hi);
            }
            let f = integrals.epsilon(&x[p], n);
            if f < best_f[p] {
                best_f[p] = f;
                best_x[p] = x[p].clone();
            }
        }
        let g = swarm::best(&best_f);
        if best_f[g] < global_f {
            global_f = best_f[g];
            global_x = best_x[g].clone();
        }
    }
    (global_x, global_f)
}

/// The published iCORD on one fitted frame (a labelled reproduction).
pub fn estimate(shape: &Shape, options: &PublishedIcordOptions) -> ForceEstimate {
    let length_mm = shape.length_mm();
    let h = 1.0 / NODES as f64;
    let mut integrals = Integrals {
        s: Vec::with_capacity(NODES),
        weight_mm: h * length_mm,
        d: Vec::with_capacity(NODES),
        tangent: Vec::with_capacity(NODES),
        m_tip: Vector3::zeros(),
        length_mm,
    };
    for k in 0..NODES {
        let s = (k as f64 + 0.5) * h;
        let x = shape.sample(s);
        integrals.s.push(s);
        integrals.d.push([x.frame.d2, x.frame.d3]);
        // c'(s) per unit normalised s (Eq. 72 integrates over s in [0, 1]).
        integrals.tangent.push(x.frame.d1 * length_mm);
    }
    let tip = shape.sample(1.0);
    let u = tip.bending_u_per_mm;
    integrals.m_tip = (tip.frame.d2 * u.y + tip.frame.d3 * u.z) * options.ei_nmm2;

    let results: Vec<(usize, Vec<f64>, f64)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (1..=options.max_contacts.max(1))
            .map(|n| {
                let integrals = &integrals;
                scope.spawn(move || {
                    let (x, f) = swarm(integrals, n, options);
                    (n, x, f)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("swarm thread"))
            .collect()
    });
    // The minimum residual, the smallest n_c among those reaching it (every
    // swarm under the threshold counts as reaching it).
    let best_f = results.iter().map(|r| r.2).fold(f64::INFINITY, f64::min);
    let level = best_f.max(options.tolerance);
    let (n, x, epsilon) = results
        .into_iter()
        .find(|r| r.2 <= level)
        .expect("at least one swarm");

    let port = shape.sample(0.0);
    let n0 = Vector3::new(x[3 * n], x[3 * n + 1], x[3 * n + 2]);
    let m0 = Vector3::new(x[3 * n + 3], x[3 * n + 4], x[3 * n + 5]);
    let contacts: Vec<Contact> = (0..n)
        .map(|j| {
            let g = [x[3 * j], x[3 * j + 1], x[3 * j + 2]];
            let (force, _) = integrals.loads(&[g]);
            Contact {
                s: g[2],
                position_mm: shape.sample(g[2]).position_mm,
                force_n: force,
            }
        })
        .collect();
    let tip_force_n = contacts
        .iter()
        .filter(|c| c.s >= 1.0 - SPREAD)
        .map(|c| c.force_n)
        .sum();
    ForceEstimate {
        insertion_force_n: n0.norm(),
        axial_force_n: n0.dot(&port.frame.d1),
        base_force_n: n0,
        base_moment_nmm: m0,
        contacts,
        tip_force_n,
        friction_n: Vector3::zeros(),
        // epsilon's moment part is per mm; as N*mm for the report.
        residual_nmm: epsilon.sqrt() * length_mm,
        uncertainty_n: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::{fit, FitOptions};
    use crate::synthetic::loaded_catheter;

    const EI: f64 = 715.7;

    /// docs/thesis.md: as printed, any load set fits; the answer is the seed's.
    #[test]
    fn as_printed_it_fits_every_frame_and_its_force_is_the_seeds() {
        let case = loaded_catheter(
            60.0,
            EI,
            &[(35.0, 0.3, 0.5), (60.0, 0.1, 2.0)],
            None,
            400,
            3,
        )
        .unwrap();
        let truth = case.base_force_n().norm();
        let shape = fit(&case.points_mm, &FitOptions::default()).unwrap();
        let mut forces = Vec::new();
        for seed in 1..=4 {
            let options = PublishedIcordOptions {
                seed,
                ..PublishedIcordOptions::new(EI)
            };
            let e = estimate(&shape, &options);
            // Below the published stopping threshold: "converged".
            assert!(e.residual_nmm / 60.0 < 0.1 + 1e-12, "{}", e.residual_nmm);
            assert!(e.insertion_force_n.is_finite());
            forces.push(e.insertion_force_n);
            // Deterministic per seed.
            assert_eq!(e, estimate(&shape, &options));
        }
        let spread = forces.iter().copied().fold(f64::MIN, f64::max)
            - forces.iter().copied().fold(f64::MAX, f64::min);
        eprintln!("published iCORD: truth {truth:.3} N, seeds give {forces:?}");
        assert!(
            spread > 0.05,
            "different seeds should give different forces: {forces:?}"
        );
    }
}
