//! `ifem-published`: iFEM (thesis Sec. 3.2.7) with its published particle
//! swarm, a labelled reproduction kept for its cost and accuracy beside
//! `ifem` (whose inverse is ours). As published:
//! - loads at the loci the force indicator Omega (Eq. 31) localises, plus a
//!   tip force (Eq. 32: Omega cannot see a tip load), each with components
//!   along d2 and d3; the Gaussians of sigma = 1/100 are a point load on 100
//!   elements, and are applied as one;
//! - the forward model is the nonlinear beam FEM (`beam_fem`, 100 elements)
//!   with the load ramped from zero in 20 increments for every evaluation;
//! - epsilon = ||c(s) - c*(s) - u_FEM|| (Eq. 33), taken here as the largest
//!   node distance, mm;
//! - 100 particles, at most 100 iterations, magnitudes started in [0, 2] N,
//!   inertia 1 -> 0.4, c1 = c2 = 1.5, stop at epsilon <= 1 mm.
//!
//! Where Omega's peaks are (the thesis gives no threshold): local maxima of
//! |Omega| above s = 0.1, at least 0.1 apart, over three times the median
//! |Omega|, at most four. The particles are evaluated on all cores, each
//! with its own FEM; the result does not depend on the schedule.

use super::ifem::force_indicator;
use super::moment_balance::{point_load_columns, Balance, Station};
use super::{swarm, Contact, ForceEstimate};
use crate::beam_fem::{self, BeamLoads, BeamModel};
use crate::shape::Shape;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Settings of [`estimate`] (the published ones by default).
#[derive(Debug, Clone, PartialEq)]
pub struct PublishedIfemOptions {
    pub ei_nmm2: f64,
    pub particles: usize,
    pub iterations: usize,
    /// Stop when the shape error falls to this, mm (the thesis: 1 mm).
    pub tolerance_mm: f64,
    /// FEM load increments per evaluation (the thesis: 20).
    pub increments: usize,
    pub seed: u64,
}

impl PublishedIfemOptions {
    pub fn new(ei_nmm2: f64) -> PublishedIfemOptions {
        PublishedIfemOptions {
            ei_nmm2,
            particles: 100,
            iterations: 100,
            tolerance_mm: 1.0,
            increments: 20,
            seed: 1,
        }
    }
}

/// Omega's loci as published: local maxima of |Omega| above s = 0.1, 0.1
/// apart, over three times the median, at most four.
fn published_loci(shape: &Shape) -> Vec<f64> {
    let omega = force_indicator(shape, 201);
    let mut magnitudes: Vec<f64> = omega.iter().map(|(_, o)| o.abs()).collect();
    magnitudes.sort_by(f64::total_cmp);
    let median = magnitudes[magnitudes.len() / 2];
    let mut peaks: Vec<(f64, f64)> = omega
        .windows(3)
        .filter(|w| {
            w[1].0 > 0.1
                && w[1].0 < 0.95
                && w[1].1.abs() >= w[0].1.abs()
                && w[1].1.abs() >= w[2].1.abs()
                && w[1].1.abs() > 3.0 * median
        })
        .map(|w| (w[1].0, w[1].1.abs()))
        .collect();
    peaks.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut loci: Vec<f64> = Vec::new();
    for (s, _) in peaks {
        if loci.len() == 4 {
            break;
        }
        if loci.iter().all(|l| (l - s).abs() >= 0.1) {
            loci.push(s);
        }
    }
    loci.push(1.0);
    loci.sort_by(f64::total_cmp);
    loci
}

/// The published iFEM on one fitted frame (a labelled reproduction).
pub fn estimate(shape: &Shape, options: &PublishedIfemOptions) -> ForceEstimate {
    let length = shape.length_mm();
    let port = shape.sample(0.0);
    let model = BeamModel::new(length, options.ei_nmm2);
    let n = model.elements + 1;
    let target: Vec<Vector3<f64>> = (0..n)
        .map(|i| shape.sample(i as f64 / (n - 1) as f64).position_mm)
        .collect();
    let base_rotation = Matrix3::from_columns(&[port.frame.d1, port.frame.d2, port.frame.d3]);
    let loci: Vec<(f64, [Vector3<f64>; 2])> = published_loci(shape)
        .into_iter()
        .map(|s| {
            let x = shape.sample(s);
            (s, [x.frame.d2, x.frame.d3])
        })
        .collect();
    let dims = 2 * loci.len();
    let loads = |p: &[f64]| BeamLoads {
        points: loci
            .iter()
            .enumerate()
            .map(|(k, (s, d))| {
                (
                    (s * length).min(length),
                    d[0] * p[2 * k] + d[1] * p[2 * k + 1],
                )
            })
            .collect(),
        ..BeamLoads::default()
    };
    let epsilon = |p: &[f64]| -> f64 {
        match beam_fem::solve(
            &model,
            port.position_mm,
            &base_rotation,
            &loads(p),
            options.increments,
            None,
        ) {
            Ok(sol) => sol
                .position_mm
                .iter()
                .zip(&target)
                .map(|(x, t)| (x - t).norm())
                .fold(0.0, f64::max),
            Err(_) => f64::INFINITY,
        }
    };
    let evaluate_all = |xs: &[Vec<f64>]| -> Vec<f64> {
        let workers = std::thread::available_parallelism()
            .map(|w| w.get())
            .unwrap_or(1)
            .max(1);
        let chunk = xs.len().div_ceil(workers);
        std::thread::scope(|scope| {
            let handles: Vec<_> = xs
                .chunks(chunk.max(1))
                .map(|part| scope.spawn(|| part.iter().map(|p| epsilon(p)).collect::<Vec<_>>()))
                .collect();
            handles
                .into_iter()
                .flat_map(|h| h.join().expect("particle thread"))
                .collect()
        })
    };

    let mut rng = StdRng::seed_from_u64(options.seed);
    let particles = options.particles.max(2);
    let bound = 2.0;
    let mut x: Vec<Vec<f64>> = (0..particles)
        .map(|_| (0..dims).map(|_| rng.random_range(0.0..bound)).collect())
        .collect();
    let mut v: Vec<Vec<f64>> = (0..particles)
        .map(|_| (0..dims).map(|_| rng.random_range(-0.1..0.1)).collect())
        .collect();
    let mut best_x = x.clone();
    let mut best_f = evaluate_all(&x);
    let g = swarm::best(&best_f);
    let (mut global_x, mut global_f) = (best_x[g].clone(), best_f[g]);
    let iterations = options.iterations.max(1);
    for it in 0..iterations {
        if global_f <= options.tolerance_mm {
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
                x[p][d] = (x[p][d] + v[p][d]).clamp(-bound, bound);
            }
        }
        let f = evaluate_all(&x);
        for p in 0..particles {
            if f[p] < best_f[p] {
                best_f[p] = f[p];
                best_x[p] = x[p].clone();
            }
        }
        let g = swarm::best(&best_f);
        if best_f[g] < global_f {
            global_f = best_f[g];
            global_x = best_x[g].clone();
        }
    }

    let contacts: Vec<Contact> = loci
        .iter()
        .enumerate()
        .map(|(k, (s, d))| Contact {
            s: *s,
            position_mm: shape.sample(*s).position_mm,
            force_n: d[0] * global_x[2 * k] + d[1] * global_x[2 * k + 1],
        })
        .collect();
    let base_force_n: Vector3<f64> = -contacts.iter().map(|c| c.force_n).sum::<Vector3<f64>>();
    let base_moment_nmm = -contacts
        .iter()
        .map(|c| (c.position_mm - port.position_mm).cross(&c.force_n))
        .sum::<Vector3<f64>>();
    // The moment-balance residual of the result, as for the other methods.
    let balance = Balance::measure(shape, options.ei_nmm2, &Vector3::zeros(), 0.1, 0.95, 60);
    let mut design = DMatrix::zeros(balance.rows(), dims);
    for (k, (s, _)) in loci.iter().enumerate() {
        let block = point_load_columns(&balance, &Station::at(shape, *s));
        design.set_column(2 * k, &block.column(0));
        design.set_column(2 * k + 1, &block.column(1));
    }
    let misfit = design * DVector::from_column_slice(&global_x) - &balance.rhs;
    ForceEstimate {
        insertion_force_n: base_force_n.norm(),
        axial_force_n: base_force_n.dot(&port.frame.d1),
        base_force_n,
        base_moment_nmm,
        tip_force_n: contacts.last().map(|c| c.force_n).unwrap_or_default(),
        contacts,
        friction_n: Vector3::zeros(),
        residual_nmm: (misfit.norm_squared() / balance.rows() as f64).sqrt(),
        uncertainty_n: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::{fit, FitOptions};
    use crate::synthetic::loaded_catheter;

    /// The published swarm's code path on a small budget (its full cost is
    /// the bench's to report): it finds a tip load of a clean frame, and a
    /// seed gives one answer.
    #[test]
    fn the_published_swarm_finds_a_clean_tip_load() {
        let case = loaded_catheter(60.0, 715.7, &[(60.0, 0.2, 0.4)], None, 400, 0).unwrap();
        let shape = fit(&case.points_mm, &FitOptions::default()).unwrap();
        let options = PublishedIfemOptions {
            particles: 12,
            iterations: 20,
            increments: 5,
            tolerance_mm: 0.2,
            ..PublishedIfemOptions::new(715.7)
        };
        let e = estimate(&shape, &options);
        let truth = case.base_force_n();
        assert!(
            (e.base_force_n - truth).norm() < 0.05,
            "{:?} against {truth:?}",
            e.base_force_n
        );
        assert_eq!(e, estimate(&shape, &options));
    }
}
