//! The particle-swarm rule the thesis publishes for iFEM and iCORD (Sec.
//! 3.2.7, 4.2.7, after [219]): inertia falling linearly from 1 to 0.4 over
//! the iterations, cognitive and social coefficients c1 = c2 = 1.5. Shared
//! by `icord`, `icord_published` and `ifem_published`, which differ in what
//! they search and how they keep particles in bounds.

use rand::Rng;

/// The inertia at iteration `it` of `iterations`: 1 -> 0.4.
pub(crate) fn inertia(it: usize, iterations: usize) -> f64 {
    1.0 - 0.6 * it as f64 / (iterations - 1).max(1) as f64
}

/// One coordinate's new velocity from its velocity `v` and position `x`,
/// the particle's best `own` and the swarm's best `global` (draws r1, then
/// r2, from `rng`).
pub(crate) fn velocity(
    rng: &mut impl Rng,
    inertia: f64,
    v: f64,
    x: f64,
    own: f64,
    global: f64,
) -> f64 {
    let (r1, r2): (f64, f64) = (rng.random(), rng.random());
    inertia * v + 1.5 * r1 * (own - x) + 1.5 * r2 * (global - x)
}

/// Index of the smallest value (0 for an empty slice).
pub(crate) fn best(values: &[f64]) -> usize {
    (0..values.len())
        .min_by(|a, b| values[*a].total_cmp(&values[*b]))
        .unwrap_or(0)
}
