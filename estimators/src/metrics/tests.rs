use super::*;

fn series(t_s: &[f64], force_n: &[f64]) -> Series {
    Series::new(t_s.to_vec(), force_n.to_vec()).unwrap()
}

/// FIT of a linear ramp 0 -> 1 N over 2 s is 1 N*s (trapezoids are exact
/// on it); mean and max as their definitions give.
#[test]
fn a_ramp_has_its_analytic_impact_mean_and_max() {
    let t: Vec<f64> = (0..=200).map(|k| k as f64 * 0.01).collect();
    let f: Vec<f64> = t.iter().map(|t| t / 2.0).collect();
    let m = metrics(&series(&t, &f), None, DEFAULT_MAX_GAP_S);
    assert!((m.fit - 1.0).abs() < 1e-12, "{}", m.fit);
    assert!((m.mean - 0.5).abs() < 1e-12);
    assert_eq!(m.max, 1.0);
    assert_eq!((m.f_min, m.mae), (None, None));
}

/// Three teeth of 0.3 N on a 0.5 N plateau with 0.02 N noise are three
/// peaks; the noise alone is none; a tooth of 0.08 N is not major; a rise
/// that ends the series is one.
#[test]
fn peaks_are_teeth_of_a_tenth_of_a_newton_not_noise() {
    let noise = |k: usize| 0.02 * ((k * 7919 % 13) as f64 / 6.0 - 1.0);
    let plateau: Vec<f64> = (0..300).map(|k| 0.5 + noise(k)).collect();
    assert_eq!(peaks(&plateau), 0);
    let mut teeth = plateau.clone();
    for centre in [60, 150, 240] {
        for k in centre - 10..centre + 10 {
            teeth[k] += 0.3 * (1.0 - (k as f64 - centre as f64).abs() / 10.0);
        }
    }
    assert_eq!(peaks(&teeth), 3);
    let small: Vec<f64> = (0..100)
        .map(|k| 0.5 + if (40..50).contains(&k) { 0.08 } else { 0.0 })
        .collect();
    assert_eq!(peaks(&small), 0);
    let rising: Vec<f64> = (0..100).map(|k| k as f64 * 0.01).collect();
    assert_eq!(peaks(&rising), 1);
    assert_eq!(peaks(&[]), 0);
}

/// MA10 is the trailing mean of up to ten samples.
#[test]
fn ma10_is_the_trailing_ten_sample_mean() {
    let t: Vec<f64> = (0..20).map(|k| k as f64).collect();
    let f: Vec<f64> = (0..20).map(|k| k as f64).collect();
    let ma = series(&t, &f).ma10();
    assert_eq!(ma.force_n()[0], 0.0);
    assert_eq!(ma.force_n()[3], 1.5);
    assert_eq!(ma.force_n()[9], 4.5);
    assert_eq!(ma.force_n()[19], 14.5);
}

/// An estimate at 30 Hz against a reference at 100 Hz offset by 5 ms:
/// aligned by interpolation, the MAE of a constant 0.02 N bias is 0.02 N;
/// samples past the reference's end are unmatched and reported.
#[test]
fn series_at_different_rates_align_by_timestamp() {
    let reference_t: Vec<f64> = (0..300).map(|k| 0.005 + k as f64 * 0.01).collect();
    let reference_f: Vec<f64> = reference_t.iter().map(|t| 0.2 + 0.1 * t).collect();
    let estimate_t: Vec<f64> = (0..100).map(|k| k as f64 / 30.0).collect();
    let estimate_f: Vec<f64> = estimate_t.iter().map(|t| 0.22 + 0.1 * t).collect();
    let estimate = series(&estimate_t, &estimate_f);
    let reference = series(&reference_t, &reference_f);
    let (pairs, alignment) = align(&estimate, &reference, DEFAULT_MAX_GAP_S);
    // t = 0 is before the reference's first sample; t > 2.995 after its last.
    assert_eq!(
        alignment.unmatched,
        1 + estimate_t.iter().filter(|&&t| t > 2.995).count()
    );
    assert_eq!(alignment.matched, pairs.len());
    assert!(alignment.max_offset_s <= 0.005 + 1e-12);
    let m = metrics(&estimate, Some(&reference), DEFAULT_MAX_GAP_S);
    assert!((m.mae.unwrap() - 0.02).abs() < 1e-9, "{:?}", m.mae);
}

/// The minimum detectable force: the smallest estimate within 5 % of a
/// reference above 0.1 N, after the first contact.
#[test]
fn f_min_is_the_smallest_estimate_within_five_percent() {
    let pairs = [
        (0.05, 0.05),  // before contact: not counted
        (0.14, 0.12),  // 17 % off
        (0.152, 0.15), // 1.3 % off: detected
        (0.30, 0.31),  // detected, larger
        (0.09, 0.2),   // off
    ];
    assert_eq!(f_min_n(&pairs), Some(0.152));
    assert_eq!(f_min_n(&[(0.5, 0.05)]), None);
}

#[test]
fn bad_series_are_refused_naming_the_sample() {
    assert_eq!(
        Series::new(vec![0.0, 0.0], vec![1.0, 1.0]),
        Err(MetricsError::TimeOrder { index: 1, t_s: 0.0 })
    );
    assert_eq!(
        Series::new(vec![0.0, 1.0], vec![1.0, f64::NAN]),
        Err(MetricsError::NotFinite {
            index: 1,
            field: "force"
        })
    );
    assert_eq!(Series::new(vec![], vec![]), Err(MetricsError::Empty));
    assert!(Series::new(vec![0.0], vec![]).is_err());
}

/// A constant force: its value as mean and max, value times duration as
/// FIT, no peak, its MA10 itself, no error against itself.
#[test]
fn a_constant_series_is_its_value_everywhere() {
    let t: Vec<f64> = (0..50).map(|k| k as f64 * 0.1).collect();
    let s = series(&t, &[0.4; 50]);
    let m = metrics(&s, Some(&s), DEFAULT_MAX_GAP_S);
    assert!((m.mean - 0.4).abs() < 1e-15 && m.max == 0.4);
    assert!((m.fit - 0.4 * 4.9).abs() < 1e-12, "{}", m.fit);
    assert_eq!(m.peaks, 0);
    assert_eq!(m.mae, Some(0.0));
    assert!(s.ma10().force_n().iter().all(|&f| (f - 0.4).abs() < 1e-15));
}

/// Unevenly sampled: FIT by trapezoids over the actual intervals, by hand:
/// (0.2 + 0.4) / 2 * 0.5 + (0.4 + 1.0) / 2 * 0.1 + (1.0 + 0.0) / 2 * 1.4
/// = 0.15 + 0.07 + 0.7 = 0.92 N*s; the mean is of the samples.
#[test]
fn uneven_samples_integrate_over_their_own_intervals() {
    let s = series(&[0.0, 0.5, 0.6, 2.0], &[0.2, 0.4, 1.0, 0.0]);
    let m = metrics(&s, None, DEFAULT_MAX_GAP_S);
    assert!((m.fit - 0.92).abs() < 1e-12, "{}", m.fit);
    assert!((m.mean - 0.4).abs() < 1e-12);
    assert_eq!(m.max, 1.0);
}
