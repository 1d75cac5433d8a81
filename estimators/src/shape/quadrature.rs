//! Gauss-Legendre quadrature of any order and its composite rule
//! (docs/thesis.md: ||c'(s)|| is not a polynomial, so the thesis's claim that 5
//! nodes (Eq. 55, Table 4.2) integrate the length exactly is false; the
//! arc-length table checks its own error, see `frame::ArcLengthTable`).

/// The 5-point rule of [`gauss_legendre`], computed once (the arc-length
/// queries use it on every call).
pub fn gauss_legendre_5() -> &'static (Vec<f64>, Vec<f64>) {
    static RULE: std::sync::LazyLock<(Vec<f64>, Vec<f64>)> =
        std::sync::LazyLock::new(|| gauss_legendre(5));
    &RULE
}

/// Nodes on [-1, 1] and weights of the `n`-point Gauss-Legendre rule.
///
/// Newton iteration on the Legendre polynomial P_n from the Chebyshev-like
/// initial guesses cos(pi (i + 3/4) / (n + 1/2)); converges to machine
/// precision in a few steps for any n.
pub fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    assert!(n >= 1, "a quadrature rule needs at least one node");
    let mut nodes = vec![0.0; n];
    let mut weights = vec![0.0; n];
    for i in 0..n.div_ceil(2) {
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut derivative = 0.0;
        for _ in 0..100 {
            // P_n(x) and P_n'(x) by the three-term recurrence.
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            let pn = if n == 1 { x } else { p1 };
            let pn_minus_1 = if n == 1 { 1.0 } else { p0 };
            derivative = n as f64 * (x * pn - pn_minus_1) / (x * x - 1.0);
            let step = pn / derivative;
            x -= step;
            if step.abs() < 1e-15 {
                break;
            }
        }
        if n == 1 {
            derivative = 1.0;
        }
        nodes[i] = -x;
        nodes[n - 1 - i] = x;
        let w = 2.0 / ((1.0 - x * x) * derivative * derivative);
        weights[i] = w;
        weights[n - 1 - i] = w;
    }
    (nodes, weights)
}

/// The integral of `f` over [a, b] by `panels` equal panels of the `rule`.
pub fn composite(
    f: &impl Fn(f64) -> f64,
    a: f64,
    b: f64,
    panels: usize,
    rule: &(Vec<f64>, Vec<f64>),
) -> f64 {
    let h = (b - a) / panels as f64;
    let mut total = 0.0;
    for p in 0..panels {
        let mid = a + (p as f64 + 0.5) * h;
        for (x, w) in rule.0.iter().zip(&rule.1) {
            total += w * f(mid + 0.5 * h * x);
        }
    }
    0.5 * h * total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn five_node_rule_matches_table_4_2() {
        let (x, w) = gauss_legendre(5);
        let expected_x = [
            -0.906_179_845_938_664,
            -0.538_469_310_105_683,
            0.0,
            0.538_469_310_105_683,
            0.906_179_845_938_664,
        ];
        let expected_w = [
            0.236_926_885_056_189,
            0.478_628_670_499_366,
            0.568_888_888_888_889,
            0.478_628_670_499_366,
            0.236_926_885_056_189,
        ];
        for k in 0..5 {
            assert!((x[k] - expected_x[k]).abs() < 1e-13, "node {k}: {}", x[k]);
            assert!((w[k] - expected_w[k]).abs() < 1e-13, "weight {k}: {}", w[k]);
        }
    }

    #[test]
    fn n_point_rule_is_exact_for_degree_2n_minus_1() {
        for n in 1..=12 {
            let rule = gauss_legendre(n);
            let degree = 2 * n - 1;
            let integral = composite(
                &|x: f64| x.powi(degree as i32) + x.powi(degree as i32 - 1),
                0.0,
                1.0,
                1,
                &rule,
            );
            let exact = 1.0 / (degree + 1) as f64 + 1.0 / degree as f64;
            assert!(
                (integral - exact).abs() < 1e-13,
                "n = {n}: {integral} vs {exact}"
            );
        }
    }

    #[test]
    fn five_nodes_are_not_exact_for_a_speed_like_integrand() {
        // |c'(u)| of a parabola: sqrt(1 + 50 u^2), not a polynomial (docs/thesis.md).
        let f = |u: f64| (1.0 + 50.0 * u * u).sqrt();
        let a = 50f64.sqrt();
        let exact = 0.5 * ((1.0 + a * a).sqrt() + (a + (1.0 + a * a).sqrt()).ln() / a);
        let rule = gauss_legendre(5);
        let single = composite(&f, 0.0, 1.0, 1, &rule);
        assert!(
            (single - exact).abs() > 1e-6,
            "one 5-node panel is not exact: {single} vs {exact}"
        );
        let fine = composite(&f, 0.0, 1.0, 64, &rule);
        assert!((fine - exact).abs() < 1e-12, "{fine} vs {exact}");
    }
}
