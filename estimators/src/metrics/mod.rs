//! Procedure metrics of a force series (thesis Sec. 3.3.3, 4.3.4-4.3.5):
//! the features a force-feedback study compares between an estimate and its
//! reference, with the same code for the CLI, the API, the console and the
//! reports.
//!
//! Per series: mean, maximum, force impact over time (FIT, the time
//! integral, N*s), the number of major peaks (above [`PEAK_THRESHOLD_N`],
//! see [`peaks`]), and against a reference the MAE and the minimum
//! detectable force ([`f_min_n`]); each also for the series' 10-point
//! moving average (MA10, [`Series::ma10`]). Across repetitions the Wilcoxon
//! signed-rank test ([`wilcoxon`]).

pub mod wilcoxon;

use serde::Serialize;

/// The height a peak must reach, and the fall that separates two peaks, N
/// (the thesis counts "major peaks above 0.1 N").
pub const PEAK_THRESHOLD_N: f64 = 0.1;

/// Relative error within which an estimate counts as detecting the
/// reference force (Sec. 3.3.3: 5 %).
pub const DETECTION_REL_ERROR: f64 = 0.05;

/// Samples of the moving average (MA10).
pub const MOVING_AVERAGE_SAMPLES: usize = 10;

/// A reference sample farther than this from an estimate's time does not
/// align with it, s (the reference is interpolated between samples that
/// bracket the estimate's time within this).
pub const DEFAULT_MAX_GAP_S: f64 = 0.1;

/// Why a series or a comparison cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    #[error("sample {index}: time {t_s} s is not after the previous sample's")]
    TimeOrder { index: usize, t_s: f64 },
    #[error("sample {index}: {field} is not a finite number")]
    NotFinite { index: usize, field: &'static str },
    #[error("{times} times for {values} values")]
    Lengths { times: usize, values: usize },
    #[error("an empty series")]
    Empty,
    #[error("{estimates} estimate series for {references} reference series: give one reference per estimate")]
    Unpaired { estimates: usize, references: usize },
}

/// A force sampled in time: times in s, strictly increasing, forces in N.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    t_s: Vec<f64>,
    force_n: Vec<f64>,
}

impl Series {
    /// Checks the samples: as many times as values, all finite, time
    /// strictly increasing, at least one.
    pub fn new(t_s: Vec<f64>, force_n: Vec<f64>) -> Result<Series, MetricsError> {
        if t_s.len() != force_n.len() {
            return Err(MetricsError::Lengths {
                times: t_s.len(),
                values: force_n.len(),
            });
        }
        if t_s.is_empty() {
            return Err(MetricsError::Empty);
        }
        for (index, (&t, &f)) in t_s.iter().zip(&force_n).enumerate() {
            if !t.is_finite() {
                return Err(MetricsError::NotFinite { index, field: "t" });
            }
            if !f.is_finite() {
                return Err(MetricsError::NotFinite {
                    index,
                    field: "force",
                });
            }
            if index > 0 && t <= t_s[index - 1] {
                return Err(MetricsError::TimeOrder { index, t_s: t });
            }
        }
        Ok(Series { t_s, force_n })
    }

    pub fn t_s(&self) -> &[f64] {
        &self.t_s
    }

    pub fn force_n(&self) -> &[f64] {
        &self.force_n
    }

    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// The trailing 10-point moving average (MA10, Sec. 4.3.4): each sample
    /// the mean of itself and the nine before it (fewer at the start), so
    /// it is causal, as a live display's would be.
    pub fn ma10(&self) -> Series {
        let n = MOVING_AVERAGE_SAMPLES;
        let mut sum = 0.0;
        let averaged = (0..self.len())
            .map(|i| {
                sum += self.force_n[i];
                if i >= n {
                    sum -= self.force_n[i - n];
                }
                sum / (i + 1).min(n) as f64
            })
            .collect();
        Series {
            t_s: self.t_s.clone(),
            force_n: averaged,
        }
    }

    /// The force at `t_s` linearly interpolated between the samples that
    /// bracket it, if both are within `max_gap_s` of it (or one sample at
    /// exactly that time).
    pub fn at(&self, t_s: f64, max_gap_s: f64) -> Option<f64> {
        let k = self.t_s.partition_point(|&t| t < t_s);
        if k < self.len() && self.t_s[k] == t_s {
            return Some(self.force_n[k]);
        }
        if k == 0 || k == self.len() {
            return None;
        }
        let (t0, t1) = (self.t_s[k - 1], self.t_s[k]);
        if t_s - t0 > max_gap_s || t1 - t_s > max_gap_s {
            return None;
        }
        let w = (t_s - t0) / (t1 - t0);
        Some(self.force_n[k - 1] * (1.0 - w) + self.force_n[k] * w)
    }
}

/// How an estimate series was aligned with its reference by timestamp.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Alignment {
    /// Estimate samples with a reference value.
    pub matched: usize,
    /// Estimate samples outside the reference's span or its gaps.
    pub unmatched: usize,
    /// Largest distance from an estimate's time to the nearest reference
    /// sample among the matched, s.
    pub max_offset_s: f64,
}

/// The estimate's samples paired with the reference interpolated at their
/// times (see [`Series::at`]), and how many paired.
pub fn align(
    estimate: &Series,
    reference: &Series,
    max_gap_s: f64,
) -> (Vec<(f64, f64)>, Alignment) {
    let mut pairs = Vec::with_capacity(estimate.len());
    let mut max_offset_s = 0.0f64;
    for (&t, &f) in estimate.t_s.iter().zip(&estimate.force_n) {
        if let Some(r) = reference.at(t, max_gap_s) {
            pairs.push((f, r));
            let k = reference.t_s.partition_point(|&x| x < t);
            let nearest = [k.checked_sub(1), Some(k)]
                .into_iter()
                .flatten()
                .filter_map(|i| reference.t_s.get(i))
                .map(|&x| (x - t).abs())
                .fold(f64::INFINITY, f64::min);
            max_offset_s = max_offset_s.max(nearest);
        }
    }
    let alignment = Alignment {
        matched: pairs.len(),
        unmatched: estimate.len() - pairs.len(),
        max_offset_s,
    };
    (pairs, alignment)
}

/// One series' metrics; those against a reference are None without one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ForceMetrics {
    /// Mean of the samples, N.
    pub mean: f64,
    /// Largest sample, N.
    pub max: f64,
    /// Force impact over time: the trapezoidal time integral, N*s.
    pub fit: f64,
    /// Major peaks ([`peaks`]).
    pub peaks: usize,
    /// Minimum detectable force ([`f_min_n`]), N; None without a
    /// reference or when no sample detects it.
    pub f_min: Option<f64>,
    /// Mean absolute error against the reference, N.
    pub mae: Option<f64>,
}

impl ForceMetrics {
    /// Each metric's name (as serialised) and unit.
    pub const UNITS: [(&'static str, &'static str); 6] = [
        ("mean", "N"),
        ("max", "N"),
        ("fit", "N*s"),
        ("peaks", "count"),
        ("f_min", "N"),
        ("mae", "N"),
    ];

    /// The metric called `name` (see [`Self::UNITS`]), None when it has no
    /// value (or no such metric).
    pub fn value(&self, name: &str) -> Option<f64> {
        match name {
            "mean" => Some(self.mean),
            "max" => Some(self.max),
            "fit" => Some(self.fit),
            "peaks" => Some(self.peaks as f64),
            "f_min" => self.f_min,
            "mae" => self.mae,
            _ => None,
        }
    }
}

/// A series' metrics raw and as its MA10, with the alignment to its
/// reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SeriesReport {
    #[serde(flatten)]
    pub raw: ForceMetrics,
    pub ma10: ForceMetrics,
    pub alignment: Option<Alignment>,
}

/// The metrics of `series`, against `reference` when given (aligned by
/// timestamp, [`align`]), raw and as MA10 (the reference itself is not
/// averaged: the thesis compares the averaged estimate with the sensor).
pub fn report(series: &Series, reference: Option<&Series>, max_gap_s: f64) -> SeriesReport {
    let ma10 = series.ma10();
    let alignment = reference.map(|r| align(series, r, max_gap_s).1);
    SeriesReport {
        raw: metrics(series, reference, max_gap_s),
        ma10: metrics(&ma10, reference, max_gap_s),
        alignment,
    }
}

/// One series' metrics (see [`ForceMetrics`]).
pub fn metrics(series: &Series, reference: Option<&Series>, max_gap_s: f64) -> ForceMetrics {
    let f = &series.force_n;
    let pairs = reference.map(|r| align(series, r, max_gap_s).0);
    ForceMetrics {
        mean: f.iter().sum::<f64>() / f.len() as f64,
        max: f.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        fit: force_impact_ns(series),
        peaks: peaks(f),
        f_min: pairs.as_deref().and_then(f_min_n),
        mae: pairs
            .as_deref()
            .filter(|p| !p.is_empty())
            .map(|p| p.iter().map(|(e, r)| (e - r).abs()).sum::<f64>() / p.len() as f64),
    }
}

/// Force impact over time (FIT): the trapezoidal integral of the force
/// over the series' time, N*s.
pub fn force_impact_ns(series: &Series) -> f64 {
    series
        .t_s
        .windows(2)
        .zip(series.force_n.windows(2))
        .map(|(t, f)| (t[1] - t[0]) * (f[0] + f[1]) / 2.0)
        .sum()
}

/// Major peaks: maxima at least [`PEAK_THRESHOLD_N`] high that rise that
/// much above the lowest force since the previous peak (or the series'
/// start) and fall that much after it, or end the series still risen. So
/// noise on a plateau makes no peaks, and a stick-slip tooth of 0.1 N or
/// more is one.
pub fn peaks(force_n: &[f64]) -> usize {
    let h = PEAK_THRESHOLD_N;
    let Some(&first) = force_n.first() else {
        return 0;
    };
    let (mut low, mut high, mut rising) = (first, first, false);
    let mut count = 0;
    for &f in force_n {
        if rising {
            if f > high {
                high = f;
            } else if high - f >= h {
                count += usize::from(high >= h);
                (rising, low) = (false, f);
            }
        } else if f < low {
            low = f;
        } else if f - low >= h {
            (rising, high) = (true, f);
        }
    }
    count + usize::from(rising && high >= h)
}

/// Minimum detectable force (Sec. 3.3.3, 4.3.4): the smallest estimate
/// within [`DETECTION_REL_ERROR`] of its reference, among samples after the
/// first contact (reference above [`PEAK_THRESHOLD_N`]); `pairs` are
/// (estimate, reference) in time order, N.
pub fn f_min_n(pairs: &[(f64, f64)]) -> Option<f64> {
    let first = pairs.iter().position(|&(_, r)| r > PEAK_THRESHOLD_N)?;
    pairs[first..]
        .iter()
        .filter(|&&(e, r)| r > PEAK_THRESHOLD_N && (e - r).abs() < DETECTION_REL_ERROR * r)
        .map(|&(e, _)| e)
        .fold(None, |m: Option<f64>, e| Some(m.map_or(e, |m| m.min(e))))
}

/// Mean and sample standard deviation (n - 1; 0 for one value).
pub fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = if values.len() > 1 {
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (mean, sd)
}

#[cfg(test)]
mod tests;
