//! The penalised least squares of the balance: the MAP forces of a set
//! of contact blocks, and the normal equations of sets that differ by one
//! block.

use super::load_basis::{Load, LoadBasis, Span, SpanMatrix, SpanVector};
use super::*;

/// The blocks side by side (rows x 2 per block).
pub(super) fn stacked(blocks: &[&DMatrix<f64>]) -> DMatrix<f64> {
    let rows = blocks.first().map_or(0, |b| b.nrows());
    DMatrix::from_fn(rows, 2 * blocks.len(), |r, c| blocks[c / 2][(r, c % 2)])
}

/// Least squares of the stacked blocks under the ridge `ridge` (the row
/// variance over the force prior's: the MAP estimate under
/// [`CONTACT_FORCE_PRIOR_N`]); returns (coefficients, penalised RSS:
/// misfit plus ridge |x|^2). The normal equations by Cholesky (two
/// unknowns a contact over a few hundred rows, columns of one scale), QR
/// on the rows augmented by sqrt(ridge) I when they are not positive
/// ([`normal_solve`]).
pub(super) fn solve(
    blocks: &[&DMatrix<f64>],
    rhs: &DVector<f64>,
    ridge: f64,
) -> Option<(DVector<f64>, f64)> {
    if blocks.is_empty() {
        return Some((DVector::zeros(0), rhs.norm_squared()));
    }
    let a = stacked(blocks);
    normal_solve(
        a.tr_mul(&a),
        a.tr_mul(rhs),
        rhs.norm_squared(),
        ridge,
        || solve_augmented(blocks, rhs, ridge),
    )
}

/// The normal equations `gram` (no ridge) x = `projections` under `ridge`
/// by Cholesky, the RSS from |rhs|^2 = `rhs_norm2`; `exact` (QR on the
/// rows) where they are not positive or the RSS is lost to cancellation
/// (below ~1e-9 of |rhs|^2).
fn normal_solve(
    mut gram: DMatrix<f64>,
    projections: DVector<f64>,
    rhs_norm2: f64,
    ridge: f64,
    exact: impl FnOnce() -> Option<(DVector<f64>, f64)>,
) -> Option<(DVector<f64>, f64)> {
    for d in 0..gram.nrows() {
        gram[(d, d)] += ridge;
    }
    if let Some(cholesky) = gram.cholesky() {
        let x = cholesky.solve(&projections);
        let rss = (rhs_norm2 - projections.dot(&x)).max(0.0);
        if rss > 1e-9 * rhs_norm2 {
            return Some((x, rss));
        }
    }
    exact()
}

/// [`solve`] by Householder QR on the rows augmented by sqrt(ridge) I.
pub(super) fn solve_augmented(
    blocks: &[&DMatrix<f64>],
    rhs: &DVector<f64>,
    ridge: f64,
) -> Option<(DVector<f64>, f64)> {
    let p = 2 * blocks.len();
    let a = stacked(blocks);
    let n = rhs.len();
    let augmented = DMatrix::from_fn(n + p, p, |r, c| {
        if r < n {
            a[(r, c)]
        } else if r - n == c {
            ridge.sqrt()
        } else {
            0.0
        }
    });
    let b = DMatrix::from_fn(n + p, 1, |r, _| if r < n { rhs[r] } else { 0.0 });
    let x = crate::shape::lstsq::solve_qr(augmented, b)?
        .column(0)
        .into_owned();
    let rss = (a * &x - rhs).norm_squared() + ridge * x.norm_squared();
    Some((x, rss))
}

/// The normal equations of a set of loads against the basis's rhs, kept
/// so that a set differing in one load (a locus refined) or by one more (a
/// candidate added) is solved at the cost of that load's Gram row: O(K)
/// 2 x 2 products ([`LoadBasis::gram`]) instead of the whole Gram's
/// O(K^2). By Cholesky, and by QR on the augmented rows where that is not
/// positive or its RSS is lost to cancellation ([`normal_solve`]).
pub(super) struct NormalEquations<'a> {
    pub(super) basis: &'a LoadBasis,
    pub(super) loads: Vec<Load>,
    /// B^T B of the loads' columns (no ridge).
    pub(super) gram: DMatrix<f64>,
    /// B^T rhs.
    pub(super) projections: DVector<f64>,
    pub(super) ridge: f64,
}

impl<'a> NormalEquations<'a> {
    pub(super) fn new(basis: &'a LoadBasis, loads: Vec<Load>, ridge: f64) -> Self {
        let p = 2 * loads.len();
        let mut gram = DMatrix::zeros(p, p);
        let mut projections = DVector::zeros(p);
        for (i, a) in loads.iter().enumerate() {
            for (k, b) in loads.iter().enumerate().skip(i) {
                let g = basis.gram(a, b);
                gram.fixed_view_mut::<2, 2>(2 * i, 2 * k).copy_from(&g);
                gram.fixed_view_mut::<2, 2>(2 * k, 2 * i)
                    .copy_from(&g.transpose());
            }
            projections
                .fixed_rows_mut::<2>(2 * i)
                .copy_from(&basis.projection(a));
        }
        NormalEquations {
            basis,
            loads,
            gram,
            projections,
            ridge,
        }
    }

    /// The forces and RSS of the set.
    pub(super) fn solved(&self) -> Option<(DVector<f64>, f64)> {
        self.solve(self.gram.clone(), self.projections.clone(), || {
            self.loads.iter().collect()
        })
    }

    /// Row and column `k` of `gram` and entry `k` of `projections` for
    /// `load` at position `k` of the set (against the set's others, and
    /// against itself when `k` is in the set).
    fn write_load(
        &self,
        gram: &mut DMatrix<f64>,
        projections: &mut DVector<f64>,
        k: usize,
        load: &Load,
    ) {
        for (b, other) in self.loads.iter().enumerate() {
            let g = self.basis.gram(load, if b == k { load } else { other });
            gram.fixed_view_mut::<2, 2>(2 * k, 2 * b).copy_from(&g);
            gram.fixed_view_mut::<2, 2>(2 * b, 2 * k)
                .copy_from(&g.transpose());
        }
        projections
            .fixed_rows_mut::<2>(2 * k)
            .copy_from(&self.basis.projection(load));
    }

    /// Load `k` becomes `load` (its Gram row and projection).
    pub(super) fn set(&mut self, k: usize, load: Load) {
        let (mut gram, mut projections) = (
            std::mem::take(&mut self.gram),
            std::mem::take(&mut self.projections),
        );
        self.write_load(&mut gram, &mut projections, k, &load);
        (self.gram, self.projections) = (gram, projections);
        self.loads[k] = load;
    }

    /// The set with load `k` replaced by `trial`.
    pub(super) fn replaced(&self, k: usize, trial: &Load) -> Option<(DVector<f64>, f64)> {
        let (mut gram, mut projections) = (self.gram.clone(), self.projections.clone());
        self.write_load(&mut gram, &mut projections, k, trial);
        self.solve(gram, projections, || {
            let mut set: Vec<&Load> = self.loads.iter().collect();
            set[k] = trial;
            set
        })
    }

    /// The set without load `k`.
    pub(super) fn removed(&self, k: usize) -> Option<(DVector<f64>, f64)> {
        let gram = self
            .gram
            .clone()
            .remove_rows(2 * k, 2)
            .remove_columns(2 * k, 2);
        let projections = self.projections.clone().remove_rows(2 * k, 2);
        self.solve(gram, projections, || {
            let mut set: Vec<&Load> = self.loads.iter().collect();
            set.remove(k);
            set
        })
    }

    /// The set with `extra` added last.
    pub(super) fn added(&self, extra: &Load) -> Option<(DVector<f64>, f64)> {
        let p = self.projections.len();
        let mut gram = self.gram.clone().resize(p + 2, p + 2, 0.0);
        let mut projections = self.projections.clone().resize_vertically(p + 2, 0.0);
        self.write_load(&mut gram, &mut projections, self.loads.len(), extra);
        gram.fixed_view_mut::<2, 2>(p, p)
            .copy_from(&self.basis.gram(extra, extra));
        self.solve(gram, projections, || {
            let mut set: Vec<&Load> = self.loads.iter().collect();
            set.push(extra);
            set
        })
    }

    fn solve<'b>(
        &'b self,
        gram: DMatrix<f64>,
        projections: DVector<f64>,
        set: impl FnOnce() -> Vec<&'b Load>,
    ) -> Option<(DVector<f64>, f64)> {
        if gram.nrows() == 0 {
            return Some((DVector::zeros(0), self.basis.rhs_norm2));
        }
        normal_solve(gram, projections, self.basis.rhs_norm2, self.ridge, || {
            let blocks: Vec<DMatrix<f64>> =
                set().iter().map(|load| self.basis.block(load)).collect();
            let blocks: Vec<&DMatrix<f64>> = blocks.iter().collect();
            solve_augmented(&blocks, &self.basis.rhs, self.ridge)
        })
    }
}

/// The RSS of a set with one load varied (a locus's refinement), the
/// others held: by the Schur complement of the varied load's two columns,
/// r(T) = r_o - g^T S^-1 g with S = T^T T + ridge I - T^T A G^-1 A^T T and
/// g = T^T (rhs - A x_o) (A, G = L L^T, x_o the others' design, ridge Gram
/// and forces). T = E v for the columns E of its [`Span`], so the parts in
/// E are formed once per span a search visits (from W = L^-1 A^T E) and a
/// trial costs 8 x 8 products. Where S is not positive or the RSS is lost
/// to cancellation, the whole set is solved ([`NormalEquations::replaced`]).
pub(super) struct VariedLoad<'e, 'a> {
    set: &'e NormalEquations<'a>,
    varied: usize,
    /// The others' ridge Gram's factor L, L^-1 A^T rhs and their RSS.
    others: Option<(DMatrix<f64>, DVector<f64>, f64)>,
    /// Per span visited: E^T (I - A G^-1 A^T) E and E^T (rhs - A x_o).
    spans: std::cell::RefCell<Vec<(Span, SpanMatrix, SpanVector)>>,
}

impl<'e, 'a> VariedLoad<'e, 'a> {
    pub(super) fn new(set: &'e NormalEquations<'a>, varied: usize) -> Self {
        let mut gram = set
            .gram
            .clone()
            .remove_rows(2 * varied, 2)
            .remove_columns(2 * varied, 2);
        for d in 0..gram.nrows() {
            gram[(d, d)] += set.ridge;
        }
        let projections = set.projections.clone().remove_rows(2 * varied, 2);
        let others = gram.cholesky().and_then(|factor| {
            let l = factor.unpack();
            let y = l.solve_lower_triangular(&projections)?;
            let rss = set.basis.rhs_norm2 - y.norm_squared();
            (rss > 1e-9 * set.basis.rhs_norm2).then_some((l, y, rss))
        });
        VariedLoad {
            set,
            varied,
            others,
            spans: std::cell::RefCell::new(Vec::new()),
        }
    }

    /// The penalised RSS with the varied load replaced by `trial`.
    pub(super) fn rss(&self, trial: &Load) -> Option<f64> {
        let exact = || self.set.replaced(self.varied, trial).map(|(_, r)| r);
        let Some((l, y, rss_others)) = &self.others else {
            return exact();
        };
        let span = trial.span();
        let known = self
            .spans
            .borrow()
            .iter()
            .find(|(s, ..)| *s == span)
            .map(|&(_, m, h)| (m, h));
        let (m, h) = match known {
            Some(parts) => parts,
            None => {
                let basis = self.set.basis;
                let mut m = basis.span_gram(span);
                let mut h = basis.span_rhs(span);
                // W = L^-1 A^T E row by row (8 columns at once), then
                // M -= W^T W and h -= W^T y.
                let others = self
                    .set
                    .loads
                    .iter()
                    .enumerate()
                    .filter(|&(k, _)| k != self.varied)
                    .flat_map(|(_, load)| {
                        let cross = basis.span_cross(span, load);
                        [cross.column(0).into_owned(), cross.column(1).into_owned()]
                    });
                let mut w: Vec<SpanVector> = Vec::with_capacity(l.nrows());
                for (i, column) in others.enumerate() {
                    let mut row = column;
                    for (k, earlier) in w.iter().enumerate() {
                        row -= earlier * l[(i, k)];
                    }
                    let pivot = l[(i, i)];
                    if !pivot.is_finite() || pivot <= 0.0 {
                        return exact();
                    }
                    row /= pivot;
                    m -= row * row.transpose();
                    h -= row * y[i];
                    w.push(row);
                }
                self.spans.borrow_mut().push((span, m, h));
                (m, h)
            }
        };
        let v = trial.coefficients();
        let s = v.transpose() * m * v + nalgebra::Matrix2::identity() * self.set.ridge;
        let g = v.transpose() * h;
        let decrease = s.cholesky()?.solve(&g).dot(&g);
        let rss = rss_others - decrease;
        if rss > 1e-9 * self.set.basis.rhs_norm2 {
            Some(rss)
        } else {
            exact()
        }
    }
}
