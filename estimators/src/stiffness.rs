//! Bending stiffness EI from a bench test (thesis Sec. 4.2.8, docs/thesis.md):
//! every force estimated from curvature scales with EI, so it is measured,
//! with its uncertainty, rather than computed from a nominal modulus.
//!
//! - Three-point bending (simply supported span L, load at mid-span):
//!   F = k delta, EI = k L^3 / 48 (the RunWay 6Fr: k = 0.0671 N/mm over
//!   80 mm, 715.7 N*mm^2).
//! - Cantilever (clamped, load at the free end L from the clamp):
//!   EI = k L^3 / 3.
//!
//! The slope k is the least-squares line through (displacement, force) with
//! an intercept (seating, preload). Both formulas are small-deflection beam
//! theory: points beyond a deflection of 5 % of the span (three-point) or
//! 10 % of the length (cantilever) are left out and counted. The relative
//! uncertainty of EI combines the slope's standard error (or, with several
//! samples, their scatter: the thesis's +-3.4 % is the SD of three) with
//! the span's: (sigma_EI / EI)^2 = (sigma_k / k)^2 + (3 sigma_L / L)^2.

use serde::Serialize;

/// The bench test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum BendingTest {
    ThreePoint,
    Cantilever,
}

impl BendingTest {
    pub fn parse(name: &str) -> Result<BendingTest, String> {
        match name {
            "three-point" | "3pb" => Ok(BendingTest::ThreePoint),
            "cantilever" => Ok(BendingTest::Cantilever),
            _ => Err(format!(
                "unknown bending test `{name}` (available: three-point, cantilever)"
            )),
        }
    }

    /// EI = k L^3 / c.
    fn divisor(self) -> f64 {
        match self {
            BendingTest::ThreePoint => 48.0,
            BendingTest::Cantilever => 3.0,
        }
    }

    /// Largest deflection small-deflection theory is used for, as a fraction
    /// of the span.
    pub fn max_deflection_fraction(self) -> f64 {
        match self {
            BendingTest::ThreePoint => 0.05,
            BendingTest::Cantilever => 0.10,
        }
    }
}

/// The line through one sample's points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SlopeFit {
    /// k, N/mm.
    pub slope_n_per_mm: f64,
    /// Its standard error, N/mm.
    pub slope_se_n_per_mm: f64,
    /// Force at zero displacement (seating, preload), N.
    pub intercept_n: f64,
    pub r_squared: f64,
    /// Points used and points beyond the small-deflection limit.
    pub points: usize,
    pub excluded: usize,
}

/// EI from one or more samples.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Identified {
    pub test: BendingTest,
    pub span_mm: f64,
    pub samples: Vec<SlopeFit>,
    /// N*mm^2.
    pub ei_nmm2: f64,
    /// Relative 1-sigma uncertainty of EI.
    pub ei_rel_uncertainty: f64,
}

/// Fits the slope of (displacement mm, force N) points within the
/// small-deflection limit of `test` over `span_mm`.
pub fn fit_slope(
    test: BendingTest,
    span_mm: f64,
    points: &[(f64, f64)],
) -> Result<SlopeFit, String> {
    let limit = test.max_deflection_fraction() * span_mm;
    let used: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(d, _)| d.abs() <= limit)
        .collect();
    let excluded = points.len() - used.len();
    if used.len() < 3 {
        return Err(format!(
            "{} points within the small-deflection limit ({limit:.2} mm, {:.0} % of the span); need at least 3",
            used.len(),
            100.0 * test.max_deflection_fraction()
        ));
    }
    let n = used.len() as f64;
    let mx = used.iter().map(|p| p.0).sum::<f64>() / n;
    let my = used.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = used.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = used.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = used.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx <= 0.0 {
        return Err("all displacements are equal: no slope to fit".into());
    }
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let rss: f64 = used
        .iter()
        .map(|p| (p.1 - intercept - slope * p.0).powi(2))
        .sum();
    if slope.is_nan() || slope <= 0.0 {
        return Err(format!(
            "the force does not rise with the displacement (slope {slope:.4} N/mm)"
        ));
    }
    Ok(SlopeFit {
        slope_n_per_mm: slope,
        slope_se_n_per_mm: (rss / (n - 2.0).max(1.0) / sxx).sqrt(),
        intercept_n: intercept,
        r_squared: if syy > 0.0 { 1.0 - rss / syy } else { 1.0 },
        points: used.len(),
        excluded,
    })
}

/// EI from one slope fit per sample; `span_sigma_mm` is the span's 1-sigma
/// uncertainty.
pub fn identify(
    test: BendingTest,
    span_mm: f64,
    span_sigma_mm: f64,
    samples: Vec<SlopeFit>,
) -> Result<Identified, String> {
    if !(span_mm.is_finite() && span_mm > 0.0) {
        return Err(format!("span must be a length in mm (> 0), got {span_mm}"));
    }
    if samples.is_empty() {
        return Err("no samples".into());
    }
    let ei: Vec<f64> = samples
        .iter()
        .map(|s| s.slope_n_per_mm * span_mm.powi(3) / test.divisor())
        .collect();
    let n = ei.len() as f64;
    let mean = ei.iter().sum::<f64>() / n;
    let slope_rel = if ei.len() >= 2 {
        // Between-sample scatter (SD, as the thesis reports it).
        (ei.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() / mean
    } else {
        samples[0].slope_se_n_per_mm / samples[0].slope_n_per_mm
    };
    let span_rel = 3.0 * span_sigma_mm / span_mm;
    Ok(Identified {
        test,
        span_mm,
        samples,
        ei_nmm2: mean,
        ei_rel_uncertainty: slope_rel.hypot(span_rel),
    })
}

#[cfg(test)]
mod tests;
