//! The Wilcoxon signed-rank test of paired samples (the thesis's test of an
//! estimate's metrics against the reference's across repetitions, Sec.
//! 3.3.3, 4.3.5), two-sided.
//!
//! Zero differences are dropped (Wilcoxon's own rule); tied magnitudes get
//! their mean rank. Below [`EXACT_BELOW`] pairs without ties the p-value
//! is exact (the null distribution of the positive rank sum, counted);
//! otherwise the normal approximation with the tie correction of the
//! variance and a continuity correction of 0.5 towards the mean.

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, Normal};

/// Pairs (after dropping zeros) below which an untied sample gets the
/// exact p-value.
pub const EXACT_BELOW: usize = 50;

/// How the p-value was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PMethod {
    Exact,
    Normal,
}

/// The test's result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SignedRank {
    /// min(W+, W-): the smaller of the positive and negative rank sums.
    pub statistic: f64,
    /// The positive differences' rank sum.
    pub w_plus: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// Pairs with a nonzero difference.
    pub n: usize,
    pub method: PMethod,
}

/// The test of `x` against `y`, paired by index (equal lengths; the
/// differences x - y must be finite).
pub fn signed_rank(x: &[f64], y: &[f64]) -> SignedRank {
    let differences: Vec<f64> = x
        .iter()
        .zip(y)
        .map(|(a, b)| a - b)
        .filter(|d| *d != 0.0)
        .collect();
    let n = differences.len();
    if n == 0 {
        return SignedRank {
            statistic: 0.0,
            w_plus: 0.0,
            p: 1.0,
            n,
            method: PMethod::Exact,
        };
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| differences[a].abs().total_cmp(&differences[b].abs()));
    // Mean ranks of tied magnitudes, and the tie correction sum(t^3 - t).
    let mut ranks = vec![0.0; n];
    let mut tie_term = 0.0;
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && differences[order[j]].abs() == differences[order[i]].abs() {
            j += 1;
        }
        let rank = (i + 1 + j) as f64 / 2.0;
        for &k in &order[i..j] {
            ranks[k] = rank;
        }
        let t = (j - i) as f64;
        tie_term += t * t * t - t;
        i = j;
    }
    // (+ 0.0: an empty float sum is -0.0.)
    let w_plus: f64 = (0..n)
        .filter(|&k| differences[k] > 0.0)
        .map(|k| ranks[k])
        .sum::<f64>()
        + 0.0;
    let total = (n * (n + 1)) as f64 / 2.0;
    let statistic = w_plus.min(total - w_plus);
    let (p, method) = if n < EXACT_BELOW && tie_term == 0.0 {
        (exact_two_sided_p(n, statistic), PMethod::Exact)
    } else {
        (normal_two_sided_p(n, w_plus, tie_term), PMethod::Normal)
    };
    SignedRank {
        statistic,
        w_plus,
        p,
        n,
        method,
    }
}

/// 2 P(W <= w) under the null for n untied ranks (capped at 1): the
/// counts of the subsets of 1..n by their sum, over 2^n.
fn exact_two_sided_p(n: usize, w: f64) -> f64 {
    let max = n * (n + 1) / 2;
    let mut counts = vec![0.0f64; max + 1];
    counts[0] = 1.0;
    for rank in 1..=n {
        for sum in (rank..=max).rev() {
            counts[sum] += counts[sum - rank];
        }
    }
    let at_most = w.floor() as usize;
    let tail: f64 = counts[..=at_most.min(max)].iter().sum();
    (2.0 * tail / 2f64.powi(n as i32)).min(1.0)
}

/// The normal approximation's two-sided p of the positive rank sum, with
/// the tie-corrected variance and a continuity correction.
fn normal_two_sided_p(n: usize, w_plus: f64, tie_term: f64) -> f64 {
    let n = n as f64;
    let mean = n * (n + 1.0) / 4.0;
    let variance = n * (n + 1.0) * (2.0 * n + 1.0) / 24.0 - tie_term / 48.0;
    if variance <= 0.0 {
        return 1.0;
    }
    let deviation = ((w_plus - mean).abs() - 0.5).max(0.0);
    let z = deviation / variance.sqrt();
    let normal = Normal::standard();
    (2.0 * (1.0 - normal.cdf(z))).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Darwin's paired plant heights (cross- less self-fertilised, eighths
    /// of an inch), the example scipy.stats.wilcoxon documents: statistic
    /// 24 and exact two-sided p 0.041259765625 (scipy 1.11's docs; SciPy
    /// computes the same exact null distribution).
    #[test]
    fn darwins_plants_read_as_scipy_documents_them() {
        let d = [
            6.0, 8.0, 14.0, 16.0, 23.0, 24.0, 28.0, 29.0, 41.0, -48.0, 49.0, 56.0, 60.0, -67.0,
            75.0,
        ];
        let test = signed_rank(&d, &[0.0; 15]);
        assert_eq!(test.method, PMethod::Exact);
        assert_eq!(test.statistic, 24.0);
        assert_eq!(test.w_plus, 96.0);
        assert!((test.p - 0.041259765625).abs() < 1e-12, "{}", test.p);
    }

    /// The exact null distribution against brute force: every one of the
    /// 2^n sign patterns of ranks 1..n counted, n = 1..12.
    #[test]
    fn the_exact_distribution_is_the_count_of_sign_patterns() {
        for n in 1..=12usize {
            let total = n * (n + 1) / 2;
            for w in 0..=total / 2 {
                let at_most = (0u32..1 << n)
                    .filter(|mask| {
                        (0..n)
                            .filter(|k| mask & (1 << k) != 0)
                            .map(|k| k + 1)
                            .sum::<usize>()
                            <= w
                    })
                    .count();
                let p = (2.0 * at_most as f64 / (1u64 << n) as f64).min(1.0);
                assert!(
                    (exact_two_sided_p(n, w as f64) - p).abs() < 1e-15,
                    "n {n} w {w}"
                );
            }
        }
    }

    /// With ties the normal approximation is used, its variance reduced
    /// by sum(t^3 - t) / 48, and a zero difference dropped. Ranks of
    /// |d| = 1, 1, 2, 2, 2, 5, 7, 7, 9: 1.5, 1.5, 4, 4, 4, 6, 7.5, 7.5, 9;
    /// W+ = 1.5 + 4 + 4 + 6 + 7.5 + 9 = 32; n = 9, mean 22.5, variance
    /// 71.25 - (6 + 24 + 6) / 48 = 70.5; z = (9.5 - 0.5) / sqrt(70.5) =
    /// 1.0719; two-sided p = 0.28377 (normal tables).
    #[test]
    fn ties_use_the_corrected_normal_approximation() {
        let d = [1.0, -1.0, 2.0, 2.0, -2.0, 5.0, 7.0, -7.0, 9.0, 0.0];
        let test = signed_rank(&d, &[0.0; 10]);
        assert_eq!(test.method, PMethod::Normal);
        assert_eq!(test.n, 9);
        assert_eq!(test.w_plus, 32.0);
        assert_eq!(test.statistic, 13.0);
        assert!((test.p - 0.28377).abs() < 1e-4, "{}", test.p);
    }

    /// Fifty untied pairs or more take the normal approximation; it agrees
    /// with the exact p near the boundary to a few thousandths.
    #[test]
    fn large_samples_use_the_normal_approximation_close_to_the_exact() {
        let d: Vec<f64> = (1..=60)
            .map(|k| if k % 3 == 0 { -(k as f64) } else { k as f64 })
            .collect();
        let test = signed_rank(&d, &vec![0.0; 60]);
        assert_eq!(test.method, PMethod::Normal);
        let exact = exact_two_sided_p(60, test.statistic);
        assert!((test.p - exact).abs() < 5e-3, "{} against {exact}", test.p);
    }

    #[test]
    fn identical_samples_are_not_different() {
        let test = signed_rank(&[1.0, 2.0], &[1.0, 2.0]);
        assert_eq!((test.n, test.p), (0, 1.0));
    }
}
