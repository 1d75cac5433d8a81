//! Symmetric banded matrices and their Cholesky factorisation: the Newton
//! systems of rods (the rig's discrete rod, the beam FEM of iFEM) couple
//! each node only with its neighbours, so a few-hundred-unknown system
//! solves in microseconds instead of the milliseconds of a dense one.

/// A symmetric matrix of order `n` with half-bandwidth `b`, lower band stored
/// row by row: `band[i * (b + 1) + (b - (i - j))]` holds A(i, j), j in i-b..=i.
#[derive(Debug, Clone)]
pub struct BandedSymmetric {
    pub n: usize,
    pub b: usize,
    band: Vec<f64>,
}

impl BandedSymmetric {
    pub fn zeros(n: usize, b: usize) -> BandedSymmetric {
        BandedSymmetric {
            n,
            b,
            band: vec![0.0; n * (b + 1)],
        }
    }

    fn index(&self, i: usize, j: usize) -> usize {
        debug_assert!(j <= i && i - j <= self.b && i < self.n);
        i * (self.b + 1) + (self.b - (i - j))
    }

    /// A(i, j) for |i - j| <= b.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        self.band[self.index(i, j)]
    }

    pub fn set(&mut self, i: usize, j: usize, value: f64) {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        let k = self.index(i, j);
        self.band[k] = value;
    }

    /// A(i, j) += value (and A(j, i), the same entry).
    pub fn add(&mut self, i: usize, j: usize, value: f64) {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        let k = self.index(i, j);
        self.band[k] += value;
    }

    /// Row `i`'s stored band: A(i, j) at `b - (i - j)`, j in i-b..=i.
    fn row(&self, i: usize) -> &[f64] {
        let w = self.b + 1;
        &self.band[i * w..(i + 1) * w]
    }

    /// A x.
    pub fn multiply(&self, x: &[f64]) -> Vec<f64> {
        let (n, b) = (self.n, self.b);
        let mut y = vec![0.0; n];
        for i in 0..n {
            let row = self.row(i);
            y[i] += row[b] * x[i];
            let lo = i.saturating_sub(b);
            for (j, &v) in (lo..i).zip(&row[b - (i - lo)..b]) {
                y[i] += v * x[j];
                y[j] += v * x[i];
            }
        }
        y
    }

    /// A + weight B, for B of no wider band.
    pub fn plus_scaled(&self, weight: f64, other: &BandedSymmetric) -> BandedSymmetric {
        assert!(other.n == self.n && other.b <= self.b, "bands disagree");
        let mut sum = self.clone();
        let (b, w) = (self.b, self.b + 1);
        for i in 0..self.n {
            let theirs = other.row(i);
            let mine = &mut sum.band[i * w..(i + 1) * w];
            let lo = i.saturating_sub(other.b);
            for d in 0..=(i - lo) {
                mine[b - d] += weight * theirs[other.b - d];
            }
        }
        sum
    }

    pub fn add_diagonal(&mut self, shift: f64) {
        for i in 0..self.n {
            let k = self.index(i, i);
            self.band[k] += shift;
        }
    }

    /// Cholesky factor L (A = L L^T) in the same band layout, or None when A
    /// is not positive definite.
    pub fn cholesky(&self) -> Option<BandedSymmetric> {
        let (n, b, w) = (self.n, self.b, self.b + 1);
        let mut l = self.clone();
        for j in 0..n {
            let lo = j.saturating_sub(b);
            let (head, tail) = l.band.split_at_mut((j + 1) * w);
            let row_j = &mut head[j * w..];
            let mut d = row_j[b];
            for v in &row_j[b - (j - lo)..b] {
                d -= v * v;
            }
            if d <= 0.0 || !d.is_finite() {
                return None;
            }
            let d = d.sqrt();
            row_j[b] = d;
            let row_j = &*row_j;
            for i in j + 1..(j + b + 1).min(n) {
                let lo_i = i.saturating_sub(b).max(lo);
                let row_i = &mut tail[(i - j - 1) * w..(i - j) * w];
                let at = b - (i - j);
                let mut v = row_i[at];
                for (x, y) in row_i[b + lo_i - i..at].iter().zip(&row_j[b + lo_i - j..b]) {
                    v -= x * y;
                }
                row_i[at] = v / d;
            }
        }
        Some(l)
    }

    /// Solves L L^T x = rhs with `self` = L from [`BandedSymmetric::cholesky`].
    pub fn cholesky_solve(&self, rhs: &[f64]) -> Vec<f64> {
        let (n, b, w) = (self.n, self.b, self.b + 1);
        let mut y = rhs.to_vec();
        for i in 0..n {
            let row = self.row(i);
            let lo = i.saturating_sub(b);
            let mut v = y[i];
            for (l, yk) in row[b - (i - lo)..b].iter().zip(&y[lo..i]) {
                v -= l * yk;
            }
            y[i] = v / row[b];
        }
        for i in (0..n).rev() {
            let mut v = y[i];
            // L(k, i) at k w + b - (k - i): a stride of b through the rows.
            for k in i + 1..(i + b + 1).min(n) {
                v -= self.band[k * w + b + i - k] * y[k];
            }
            y[i] = v / self.band[i * w + b];
        }
        y
    }

    /// The band of A^-1 (entries |i - j| <= b) with `self` = L from
    /// [`BandedSymmetric::cholesky`], by the Takahashi recursion
    /// Z_ij = delta_ij / L_ii^2 - sum_{k > i} L_ki Z_kj / L_ii, in O(n b^2):
    /// what a trace tr(A^-1 G) for a G of the same band needs.
    pub fn cholesky_inverse_band(&self) -> BandedSymmetric {
        let (n, b, w) = (self.n, self.b, self.b + 1);
        let mut z = BandedSymmetric::zeros(n, b);
        // Z(p, q), p >= q, at p w + b - (p - q).
        let at = |p: usize, q: usize| {
            let (p, q) = if p >= q { (p, q) } else { (q, p) };
            p * w + b + q - p
        };
        let mut column = Vec::with_capacity(b);
        for i in (0..n).rev() {
            let last = (i + b).min(n - 1);
            let l_ii = self.band[i * w + b];
            column.clear();
            column.extend((i + 1..=last).map(|k| self.band[k * w + b + i - k]));
            for j in (i..=last).rev() {
                let mut v = if i == j { 1.0 / l_ii } else { 0.0 };
                for (l_ki, k) in column.iter().zip(i + 1..=last) {
                    v -= l_ki * z.band[at(k, j)];
                }
                z.band[at(j, i)] = v / l_ii;
            }
        }
        z
    }

    /// tr(self other) for two symmetric matrices of the same order, each
    /// entry of `other` outside `self`'s band taken as zero.
    pub fn trace_of_product(&self, other: &BandedSymmetric) -> f64 {
        let b = self.b.min(other.b);
        (0..self.n)
            .map(|i| {
                let (mine, theirs) = (self.row(i), other.row(i));
                let lo = i.saturating_sub(b);
                let off: f64 = (lo..i)
                    .map(|j| mine[self.b + j - i] * theirs[other.b + j - i])
                    .sum();
                mine[self.b] * theirs[other.b] + 2.0 * off
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    #[test]
    fn banded_cholesky_matches_the_dense_solve() {
        let (n, b) = (40, 5);
        let mut a = BandedSymmetric::zeros(n, b);
        let mut dense = DMatrix::zeros(n, n);
        for i in 0..n {
            for j in i.saturating_sub(b)..=i {
                let v = if i == j {
                    10.0 + i as f64 * 0.1
                } else {
                    ((i * 7 + j * 3) % 11) as f64 / 11.0 - 0.5
                };
                a.set(i, j, v);
                dense[(i, j)] = v;
                dense[(j, i)] = v;
            }
        }
        let rhs: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
        let x = a.cholesky().unwrap().cholesky_solve(&rhs);
        let expected = dense
            .clone()
            .cholesky()
            .unwrap()
            .solve(&DVector::from_vec(rhs.clone()));
        for i in 0..n {
            assert!((x[i] - expected[i]).abs() < 1e-12, "{i}");
        }
        let inverse = dense.clone().try_inverse().unwrap();
        let band = a.cholesky().unwrap().cholesky_inverse_band();
        for i in 0..n {
            for j in i.saturating_sub(b)..=i {
                assert!(
                    (band.get(i, j) - inverse[(i, j)]).abs() < 1e-12,
                    "({i}, {j})"
                );
            }
        }
        let product = a.multiply(&rhs);
        let expected_product = &dense * DVector::from_vec(rhs.clone());
        for i in 0..n {
            assert!(
                (product[i] - expected_product[i]).abs() < 1e-12,
                "A x at {i}"
            );
        }
        let trace = band.trace_of_product(&a);
        assert!((trace - n as f64).abs() < 1e-9, "tr(A^-1 A) = {trace}");
        let mut indefinite = a.clone();
        indefinite.add_diagonal(-100.0);
        assert!(indefinite.cholesky().is_none());
    }
}
