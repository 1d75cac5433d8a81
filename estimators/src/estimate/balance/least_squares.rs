//! The penalised least squares of the balance: the MAP forces of a set
//! of contact blocks, and the normal equations of sets that differ by one
//! block.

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
/// ([`NormalEquations`]).
pub(super) fn solve(
    blocks: &[&DMatrix<f64>],
    rhs: &DVector<f64>,
    ridge: f64,
) -> Option<(DVector<f64>, f64)> {
    if blocks.is_empty() {
        return Some((DVector::zeros(0), rhs.norm_squared()));
    }
    let equations = NormalEquations::new(blocks.to_vec(), rhs, ridge);
    equations.solve(
        equations.gram.clone(),
        equations.projections.clone(),
        || blocks.to_vec(),
    )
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

/// The normal equations of a set of blocks against `rhs`, kept so that a
/// set differing in one block (a locus refined) or by one more (a
/// candidate added) is solved at the cost of that block's rows: O(K) dot
/// products instead of the whole Gram's O(K^2). By Cholesky, and by QR on
/// the augmented rows where that is not positive or its RSS is lost to
/// cancellation (below ~1e-12 of |rhs|^2).
pub(super) struct NormalEquations<'a> {
    pub(super) blocks: Vec<&'a DMatrix<f64>>,
    /// B^T B of the blocks' columns (no ridge).
    pub(super) gram: DMatrix<f64>,
    /// B^T rhs.
    pub(super) projections: DVector<f64>,
    pub(super) rhs: &'a DVector<f64>,
    pub(super) ridge: f64,
}

impl<'a> NormalEquations<'a> {
    pub(super) fn new(blocks: Vec<&'a DMatrix<f64>>, rhs: &'a DVector<f64>, ridge: f64) -> Self {
        let p = 2 * blocks.len();
        let column = |c: usize| blocks[c / 2].column(c % 2);
        let mut gram = DMatrix::zeros(p, p);
        for r in 0..p {
            for c in r..p {
                let g = column(r).dot(&column(c));
                gram[(r, c)] = g;
                gram[(c, r)] = g;
            }
        }
        let projections = DVector::from_fn(p, |r, _| column(r).dot(rhs));
        NormalEquations {
            blocks,
            gram,
            projections,
            rhs,
            ridge,
        }
    }

    /// The set with block `k` replaced by `trial`.
    pub(super) fn replaced(&self, k: usize, trial: &DMatrix<f64>) -> Option<(DVector<f64>, f64)> {
        let (mut gram, mut projections) = (self.gram.clone(), self.projections.clone());
        for t in 0..2 {
            let row = 2 * k + t;
            let column = trial.column(t);
            for (b, block) in self.blocks.iter().enumerate() {
                let other = if b == k { trial } else { block };
                for u in 0..2 {
                    let g = column.dot(&other.column(u));
                    gram[(row, 2 * b + u)] = g;
                    gram[(2 * b + u, row)] = g;
                }
            }
            projections[row] = column.dot(self.rhs);
        }
        self.solve(gram, projections, || {
            let mut set = self.blocks.clone();
            set[k] = trial;
            set
        })
    }

    /// The set without block `k`.
    pub(super) fn removed(&self, k: usize) -> Option<(DVector<f64>, f64)> {
        let gram = self
            .gram
            .clone()
            .remove_rows(2 * k, 2)
            .remove_columns(2 * k, 2);
        let projections = self.projections.clone().remove_rows(2 * k, 2);
        self.solve(gram, projections, || {
            let mut set = self.blocks.clone();
            set.remove(k);
            set
        })
    }

    /// The set with `extra` added last.
    pub(super) fn added(&self, extra: &DMatrix<f64>) -> Option<(DVector<f64>, f64)> {
        let p = self.projections.len();
        let mut gram = self.gram.clone().resize(p + 2, p + 2, 0.0);
        let mut projections = self.projections.clone().resize_vertically(p + 2, 0.0);
        for t in 0..2 {
            let column = extra.column(t);
            for (b, block) in self.blocks.iter().enumerate() {
                for u in 0..2 {
                    let g = column.dot(&block.column(u));
                    gram[(p + t, 2 * b + u)] = g;
                    gram[(2 * b + u, p + t)] = g;
                }
            }
            for u in 0..2 {
                gram[(p + t, p + u)] = column.dot(&extra.column(u));
            }
            projections[p + t] = column.dot(self.rhs);
        }
        self.solve(gram, projections, || {
            let mut set = self.blocks.clone();
            set.push(extra);
            set
        })
    }

    pub(super) fn solve<'b>(
        &self,
        mut gram: DMatrix<f64>,
        projections: DVector<f64>,
        set: impl FnOnce() -> Vec<&'b DMatrix<f64>>,
    ) -> Option<(DVector<f64>, f64)>
    where
        'a: 'b,
    {
        for d in 0..gram.nrows() {
            gram[(d, d)] += self.ridge;
        }
        let rhs_norm2 = self.rhs.norm_squared();
        if let Some(cholesky) = gram.cholesky() {
            let x = cholesky.solve(&projections);
            let rss = (rhs_norm2 - projections.dot(&x)).max(0.0);
            if rss > 1e-9 * rhs_norm2 {
                return Some((x, rss));
            }
        }
        solve_augmented(&set(), self.rhs, self.ridge)
    }
}
