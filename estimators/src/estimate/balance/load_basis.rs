//! A contact's misfit block as a linear map of its force directions, so
//! that the search's inner products cost a few 6 x 6 products instead of
//! dot products over every misfit row.
//!
//! A normal force n at c_i makes about station k (proximal of it) the
//! moment arm_k x n with arm_k = t_k c_i - b_k (t_k = 1, b_k the station
//! without cells, `Balance::arm_terms`), whose component along d is
//! t_k d.(c_i x n) + n.(b_k x d): linear in u = (c_i x n, n). Past a
//! station its two rows are a fixed 2 x 6 map R_k of u; the misfit is linear
//! in the moments (`PositionMetric::positions`, columns Q_k per station), so
//! a block is Y_a u (+ Q_k w in a cell the force is inside), with
//! Y_a = sum over the a stations passed of Q_k R_k. The Gram of two blocks
//! then takes the tables Y_a^T Y_b, Y_a^T Q_l and Q_k^T Q_l, built once per
//! pass by prefix sums.

use super::*;
use nalgebra::{Matrix2, Matrix2x6, Matrix6, Matrix6x2, SMatrix, SVector, Vector2, Vector6};

/// The columns E = [Y_a Q_k] a load is combined from, 8 of them.
pub(super) type SpanMatrix = SMatrix<f64, 8, 8>;
pub(super) type SpanColumns = SMatrix<f64, 8, 2>;
pub(super) type SpanVector = SVector<f64, 8>;

/// Which columns: Y_a of the stations passed, Q_k of the cell the force
/// is inside (any k when none: its coefficients are then zero).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Span {
    passed: usize,
    cell: usize,
}

/// One locus's block in [`LoadBasis`] terms.
#[derive(Debug, Clone)]
pub(super) struct Load {
    /// Stations the force is past (their arms fixed maps of `u`).
    passed: usize,
    /// (c_i - origin) x n and n, one column per normal direction.
    u: Matrix6x2<f64>,
    /// A station whose cell the force is inside, and its two moment rows.
    partial: Option<(usize, Matrix2<f64>)>,
}

/// The tables a pass's blocks are combined from (see the module's doc).
pub(super) struct LoadBasis {
    /// Arms are taken from here (the first station): smaller arms, less
    /// cancellation in t c_i - b.
    origin: Vector3<f64>,
    stations: usize,
    /// Q: the misfit's rows of a unit moment at each station's d2, d3.
    columns: DMatrix<f64>,
    /// Q^T Q, 2 J x 2 J.
    column_gram: DMatrix<f64>,
    /// Q^T rhs.
    column_rhs: DVector<f64>,
    /// R_k of each station once the force is past it.
    passed_maps: Vec<Matrix2x6<f64>>,
    /// Y_a^T Q_l at [a J + l], a = 0..=J.
    prefix_cross: Vec<Matrix6x2<f64>>,
    /// Y_a^T Y_b at [a (J + 1) + b].
    prefix_gram: Vec<Matrix6<f64>>,
    /// Y_a^T rhs.
    prefix_rhs: Vec<Vector6<f64>>,
    pub(super) rhs: DVector<f64>,
    pub(super) rhs_norm2: f64,
}

/// The 2 x 6 map from u = ((c_i - origin) x n, n) to the moment rows along
/// `station`'s d2, d3 of an arm t (c_i - origin) - offset.
fn arm_map(station: &Station, share: f64, offset: &Vector3<f64>) -> Matrix2x6<f64> {
    let mut map = Matrix2x6::zeros();
    for (row, d) in [station.d2, station.d3].iter().enumerate() {
        let lever = offset.cross(d);
        for axis in 0..3 {
            map[(row, axis)] = share * d[axis];
            map[(row, 3 + axis)] = lever[axis];
        }
    }
    map
}

impl Load {
    /// The columns this load is combined from.
    pub(super) fn span(&self) -> Span {
        Span {
            passed: self.passed,
            cell: self.partial.map_or(0, |(k, _)| k),
        }
    }

    /// Its coefficients on [`Load::span`]'s columns: u, then w (or zeros).
    pub(super) fn coefficients(&self) -> SpanColumns {
        let mut v = SpanColumns::zeros();
        v.fixed_rows_mut::<6>(0).copy_from(&self.u);
        if let Some((_, w)) = &self.partial {
            v.fixed_rows_mut::<2>(6).copy_from(w);
        }
        v
    }
}

impl LoadBasis {
    /// E^T E of a span's columns.
    pub(super) fn span_gram(&self, span: Span) -> SpanMatrix {
        let (j, a, k) = (self.stations, span.passed, span.cell);
        let mut g = SpanMatrix::zeros();
        g.fixed_view_mut::<6, 6>(0, 0)
            .copy_from(&self.prefix_gram[a * (j + 1) + a]);
        let cross = self.prefix_cross[a * j + k];
        g.fixed_view_mut::<6, 2>(0, 6).copy_from(&cross);
        g.fixed_view_mut::<2, 6>(6, 0).copy_from(&cross.transpose());
        g.fixed_view_mut::<2, 2>(6, 6)
            .copy_from(&self.column_gram.fixed_view::<2, 2>(2 * k, 2 * k));
        g
    }

    /// E^T B of a span's columns and a load's block.
    pub(super) fn span_cross(&self, span: Span, b: &Load) -> SpanColumns {
        let (j, a, k) = (self.stations, span.passed, span.cell);
        let mut top = self.prefix_gram[a * (j + 1) + b.passed] * b.u;
        let mut bottom = self.prefix_cross[b.passed * j + k].transpose() * b.u;
        if let Some((l, w)) = &b.partial {
            top += self.prefix_cross[a * j + l] * w;
            bottom += self.column_gram.fixed_view::<2, 2>(2 * k, 2 * l) * w;
        }
        let mut c = SpanColumns::zeros();
        c.fixed_rows_mut::<6>(0).copy_from(&top);
        c.fixed_rows_mut::<2>(6).copy_from(&bottom);
        c
    }

    /// E^T rhs of a span's columns.
    pub(super) fn span_rhs(&self, span: Span) -> SpanVector {
        let mut r = SpanVector::zeros();
        r.fixed_rows_mut::<6>(0)
            .copy_from(&self.prefix_rhs[span.passed]);
        r.fixed_rows_mut::<2>(6)
            .copy_from(&self.column_rhs.fixed_rows::<2>(2 * span.cell));
        r
    }

    /// The tables of `balance`'s stations in `metric` against `rhs`.
    pub(super) fn new(balance: &Balance, metric: &PositionMetric, rhs: &DVector<f64>) -> Self {
        let j = balance.stations.len();
        let origin = balance.stations[0].position;
        let columns = metric.positions(&DMatrix::identity(2 * j, 2 * j));
        let column_gram = columns.tr_mul(&columns);
        let column_rhs = columns.tr_mul(rhs);
        let passed_maps: Vec<Matrix2x6<f64>> = (0..j)
            .map(|k| {
                let (share, offset) = balance
                    .arm_terms(k, f64::INFINITY)
                    .expect("a force beyond every station is past it");
                arm_map(&balance.stations[k], share, &(offset - origin * share))
            })
            .collect();
        let block = |k: usize, l: usize| column_gram.fixed_view::<2, 2>(2 * k, 2 * l).into_owned();
        let mut prefix_cross = vec![Matrix6x2::zeros(); (j + 1) * j];
        let mut prefix_rhs = vec![Vector6::zeros(); j + 1];
        for a in 0..j {
            let map_t = passed_maps[a].transpose();
            for l in 0..j {
                prefix_cross[(a + 1) * j + l] = prefix_cross[a * j + l] + map_t * block(a, l);
            }
            prefix_rhs[a + 1] =
                prefix_rhs[a] + map_t * column_rhs.fixed_rows::<2>(2 * a).into_owned();
        }
        let mut prefix_gram = vec![Matrix6::zeros(); (j + 1) * (j + 1)];
        for a in 0..=j {
            for b in 0..j {
                prefix_gram[a * (j + 1) + b + 1] =
                    prefix_gram[a * (j + 1) + b] + prefix_cross[a * j + b] * passed_maps[b];
            }
        }
        LoadBasis {
            origin,
            stations: j,
            columns,
            column_gram,
            column_rhs,
            passed_maps,
            prefix_cross,
            prefix_gram,
            prefix_rhs,
            rhs: rhs.clone(),
            rhs_norm2: rhs.norm_squared(),
        }
    }

    /// The block of normal forces along `locus`'s d2, d3 at its position.
    pub(super) fn load(&self, balance: &Balance, locus: &Station) -> Load {
        let arm = locus.position - self.origin;
        let mut u = Matrix6x2::zeros();
        for (c, n) in [locus.d2, locus.d3].iter().enumerate() {
            u.fixed_view_mut::<3, 1>(0, c).copy_from(&arm.cross(n));
            u.fixed_view_mut::<3, 1>(3, c).copy_from(n);
        }
        // The stations the force is past lead (their share is 1), by
        // bisection; the next one's cell may hold it.
        let past = |k: usize| {
            balance
                .arm_terms(k, locus.s)
                .is_some_and(|(share, _)| share >= 1.0)
        };
        let (mut passed, mut beyond) = (0, self.stations);
        while passed < beyond {
            let mid = (passed + beyond) / 2;
            if past(mid) {
                passed = mid + 1;
            } else {
                beyond = mid;
            }
        }
        let partial = (passed < self.stations)
            .then(|| balance.arm_terms(passed, locus.s))
            .flatten()
            .map(|(share, offset)| {
                let map = arm_map(
                    &balance.stations[passed],
                    share,
                    &(offset - self.origin * share),
                );
                (passed, map * u)
            });
        Load { passed, u, partial }
    }

    /// A^T B of two blocks (2 x 2).
    pub(super) fn gram(&self, a: &Load, b: &Load) -> Matrix2<f64> {
        let j = self.stations;
        let mut g = a.u.transpose() * self.prefix_gram[a.passed * (j + 1) + b.passed] * b.u;
        if let Some((l, w)) = &b.partial {
            g += a.u.transpose() * self.prefix_cross[a.passed * j + l] * w;
        }
        if let Some((k, w)) = &a.partial {
            g += w.transpose() * self.prefix_cross[b.passed * j + k].transpose() * b.u;
            if let Some((l, v)) = &b.partial {
                let block = self.column_gram.fixed_view::<2, 2>(2 * k, 2 * l);
                g += w.transpose() * block * v;
            }
        }
        g
    }

    /// A^T rhs of a block.
    pub(super) fn projection(&self, a: &Load) -> Vector2<f64> {
        let mut p = a.u.transpose() * self.prefix_rhs[a.passed];
        if let Some((k, w)) = &a.partial {
            p += w.transpose() * self.column_rhs.fixed_rows::<2>(2 * k);
        }
        p
    }

    /// The block itself (misfit rows x 2): Q times its moment rows.
    pub(super) fn block(&self, a: &Load) -> DMatrix<f64> {
        let mut moments = DMatrix::zeros(2 * self.stations, 2);
        for k in 0..a.passed {
            moments
                .fixed_view_mut::<2, 2>(2 * k, 0)
                .copy_from(&(self.passed_maps[k] * a.u));
        }
        if let Some((k, w)) = &a.partial {
            moments.fixed_view_mut::<2, 2>(2 * k, 0).copy_from(w);
        }
        &self.columns * moments
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::{fit, FitOptions};
    use crate::synthetic::{loaded_catheter, STEREO_NOISE_MM};

    /// The basis's blocks and Gram against the metric applied to the
    /// moments `point_load_columns` makes, at the stations and as cell
    /// means, with the port's prior rows and a pre-curved tip's nuisance.
    #[test]
    fn blocks_and_gram_match_the_metric_of_the_moments() {
        let c = loaded_catheter(
            400.0,
            715.7,
            &[(150.0, 0.02, 0.4), (330.0, 0.01, 2.0)],
            Some(STEREO_NOISE_MM),
            400,
            3,
        )
        .unwrap();
        let shape = fit(&c.points_mm, &FitOptions::default()).unwrap();
        for cell_means in [false, true] {
            let fitted =
                Reference::fit(&shape, 715.7, &Vector3::zeros(), (0.0, 1.0), 30, cell_means);
            let balance = &fitted.balance;
            let port = PortPrior {
                position_mm: Vector3::zeros(),
                tangent: Vector3::x(),
                position_sd_mm: 0.2,
                tangent_sd_rad: 0.02,
            };
            let nuisance =
                DMatrix::from_fn(balance.rows(), 2, |r, c| f64::from(r >= 40 && r % 2 == c));
            let metric = PositionMetric::new(
                balance,
                shape.length_mm(),
                715.7,
                &MisfitNoise {
                    row_variance_mm2: 0.01,
                    covariance_mm2: Matrix3::from_diagonal(&Vector3::new(0.04, 0.005, 0.1)),
                },
                Some(&port),
                Some(&nuisance),
                None,
            );
            let rhs = metric.positions_of(&balance.rhs);
            let basis = LoadBasis::new(balance, &metric, &rhs);
            let loci = [0.013, 0.2, 0.4137, 0.5, 0.77, 0.999, 1.0];
            let loads: Vec<Load> = loci
                .iter()
                .map(|&s| basis.load(balance, &Station::near(&shape, s)))
                .collect();
            let blocks: Vec<DMatrix<f64>> = loci
                .iter()
                .map(|&s| metric.positions(&columns(balance, &Station::near(&shape, s))))
                .collect();
            assert_varied_loads_match_the_whole_set(&shape, balance, &basis, &rhs);
            let scale = blocks.iter().map(|b| b.norm()).fold(0.0, f64::max);
            for (i, (load, block)) in loads.iter().zip(&blocks).enumerate() {
                let error = (basis.block(load) - block).norm();
                assert!(
                    error < 1e-11 * scale,
                    "cells {cell_means}, locus {i}: {error}"
                );
                let projection = block.tr_mul(&rhs);
                let error = (basis.projection(load) - projection).norm();
                assert!(
                    error < 1e-11 * scale * rhs.norm(),
                    "cells {cell_means}: {error}"
                );
                for (other, other_block) in loads.iter().zip(&blocks) {
                    let error = (basis.gram(load, other) - block.tr_mul(other_block)).norm();
                    assert!(error < 1e-11 * scale * scale, "cells {cell_means}: {error}");
                }
            }
        }
    }

    /// A refined locus's trials priced by the Schur complement
    /// ([`VariedLoad`]) cost what the whole set solved afresh does: by its
    /// normal equations and by QR on the blocks themselves.
    fn assert_varied_loads_match_the_whole_set(
        shape: &Shape,
        balance: &Balance,
        basis: &LoadBasis,
        rhs: &DVector<f64>,
    ) {
        let ridge = 0.01 / (CONTACT_FORCE_PRIOR_N * CONTACT_FORCE_PRIOR_N);
        let loads: Vec<Load> = [0.2, 0.45, 0.77, 1.0]
            .iter()
            .map(|&s| basis.load(balance, &Station::near(shape, s)))
            .collect();
        let equations = NormalEquations::new(basis, loads.clone(), ridge);
        let scale = rhs.norm_squared();
        for varied in 0..loads.len() {
            let trials = VariedLoad::new(&equations, varied);
            for sigma in [0.15, 0.3, 0.4499, 0.6, 0.9, 0.999, 1.0] {
                let trial = basis.load(balance, &Station::near(shape, sigma));
                let schur = trials.rss(&trial).unwrap();
                let whole = equations.replaced(varied, &trial).unwrap().1;
                let mut blocks: Vec<DMatrix<f64>> = loads.iter().map(|l| basis.block(l)).collect();
                blocks[varied] = basis.block(&trial);
                let refs: Vec<&DMatrix<f64>> = blocks.iter().collect();
                let qr = least_squares::solve_augmented(&refs, rhs, ridge).unwrap().1;
                for (what, other) in [("normal equations", whole), ("QR", qr)] {
                    assert!(
                        (schur - other).abs() <= 1e-9 * scale,
                        "load {varied} at {sigma}: {schur} against {other} by {what}"
                    );
                }
            }
        }
    }
}
