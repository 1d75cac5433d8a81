//! `cathsense bench runs --run DIR...`: each `simulate` run estimated as
//! `estimate --run DIR` does (what the live pipeline knows, never the
//! truth), then scored against the run's truth: the frames' own estimates
//! and the force the hand would feel (the safe output), with the share of
//! errors within two reported sigma.

use super::estimate::{EstimateArgs, FrameEstimator, Method};
use crate::error::Error;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Error statistics of one force series against the truth, N.
#[derive(Debug, Clone, Serialize)]
pub struct ErrorStats {
    pub count: usize,
    pub mae_n: f64,
    pub p95_n: f64,
    pub max_n: f64,
    /// Frames whose force is more than 0.5 N above the truth.
    pub above_truth_by_half_newton: usize,
    /// Share of errors within 2 sigma of the reported uncertainty (None:
    /// the series reports none).
    pub within_2_sigma: Option<f64>,
}

/// What a frame takes (fit, estimate and safe output, as `estimate` and
/// the live pipeline run it): its CPU time on one core, ms (wall time for
/// the methods that spread over threads, [`Method::on_one_thread`]).
#[derive(Debug, Clone, Serialize)]
pub struct Latency {
    pub median_ms: f64,
    pub p95_ms: f64,
    /// Frames with [`LONG_INSERTION_MM`] or more inserted, and their median.
    pub long_frames: usize,
    pub long_median_ms: Option<f64>,
}

/// The console's length budget: fit plus estimate within 10 ms from here.
pub const LONG_INSERTION_MM: f64 = 600.0;

/// Median and 95th percentile of `times_ms` (NaN for none).
fn quantiles(mut times_ms: Vec<f64>) -> (f64, f64) {
    times_ms.sort_by(f64::total_cmp);
    let at = |q: f64| {
        times_ms
            .get(((q * times_ms.len() as f64) as usize).min(times_ms.len().saturating_sub(1)))
            .copied()
            .unwrap_or(f64::NAN)
    };
    (at(0.5), at(0.95))
}

impl Latency {
    /// From each frame's (inserted length, mm, if known; time, ms).
    fn of(frames: &[(Option<f64>, f64)]) -> Latency {
        let (median_ms, p95_ms) = quantiles(frames.iter().map(|f| f.1).collect());
        let long: Vec<f64> = frames
            .iter()
            .filter(|f| f.0.is_some_and(|mm| mm >= LONG_INSERTION_MM))
            .map(|f| f.1)
            .collect();
        Latency {
            median_ms,
            p95_ms,
            long_frames: long.len(),
            long_median_ms: (!long.is_empty()).then(|| quantiles(long).0),
        }
    }
}

/// One method on one run.
#[derive(Debug, Serialize)]
pub struct RunReport {
    pub run: String,
    pub scenario: String,
    pub seed: Option<u64>,
    /// The method, and "(no vessels)" when DIR/vessels.json was left out.
    pub method: String,
    pub frames: usize,
    /// Frames the method gave no estimate for.
    pub invalid: usize,
    /// Each frame's own estimate.
    pub frame_estimate: ErrorStats,
    /// The safe output (what the hand feels), over frames it renders.
    pub rendered: ErrorStats,
    pub latency: Latency,
}

/// Statistics of signed errors (estimate less truth, N), each with the
/// estimate's 1-sigma if it reported one.
fn stats(errors_and_sigma: &[(f64, Option<f64>)]) -> ErrorStats {
    let mut errors: Vec<f64> = errors_and_sigma.iter().map(|e| e.0.abs()).collect();
    errors.sort_by(f64::total_cmp);
    let count = errors.len();
    let at = |q: f64| errors.get(((q * count as f64) as usize).min(count.saturating_sub(1)));
    ErrorStats {
        count,
        mae_n: errors.iter().sum::<f64>() / count.max(1) as f64,
        p95_n: at(0.95).copied().unwrap_or(f64::NAN),
        max_n: errors.last().copied().unwrap_or(f64::NAN),
        above_truth_by_half_newton: errors_and_sigma.iter().filter(|e| e.0 > 0.5).count(),
        within_2_sigma: super::bench::within_2_sigma(
            errors_and_sigma.iter().filter_map(|&(e, s)| Some((e, s?))),
        ),
    }
}

/// Estimates `dir` with `method` (without DIR/vessels.json when
/// `no_vessels`) and scores it against DIR/truth.jsonl.
pub fn bench_run(dir: &Path, method: Method, no_vessels: bool) -> crate::error::Result<RunReport> {
    let args = EstimateArgs::for_run(dir, method, no_vessels)?;
    let run_path = dir.join("run.json");
    let run_json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&run_path)
            .map_err(|e| Error::file(run_path.display(), "read", e))?,
    )
    .map_err(|e| format!("{}: malformed JSON: {e}", run_path.display()))?;
    let frames_path = dir.join("frames.jsonl");
    let truth_path = dir.join("truth.jsonl");
    let frames = devices::input::parse_frames(
        &frames_path.display().to_string(),
        &devices::input::read_file(&frames_path)?,
    )?;
    let truth = devices::input::parse_truth(
        &truth_path.display().to_string(),
        &devices::input::read_file(&truth_path)?,
    )?;
    let truth_at = |t_s: f64| {
        truth
            .binary_search_by(|r| r.t_s.total_cmp(&t_s))
            .ok()
            .map(|i| truth[i].insertion_force_n)
    };
    let mut estimator = FrameEstimator::new(&args)?;
    let (mut own, mut rendered, mut invalid) = (Vec::new(), Vec::new(), 0);
    let mut times = Vec::with_capacity(frames.len());
    let on_one_thread = method.on_one_thread();
    for frame in &frames {
        let (cpu, wall) = (crate::clock::thread_cpu(), std::time::Instant::now());
        let line = estimator.frame(frame);
        let ms = if on_one_thread {
            crate::clock::thread_cpu_ms_since(cpu)
        } else {
            wall.elapsed().as_secs_f64() * 1e3
        };
        times.push((frame.inserted_length_mm, ms));
        let Some(truth_n) = truth_at(frame.t_s) else {
            continue;
        };
        match line.estimate_n() {
            Some((force_n, sigma_n)) => own.push((force_n - truth_n, sigma_n)),
            None => invalid += 1,
        }
        if let Some((force_n, sigma_n)) = line.rendered_n() {
            rendered.push((force_n - truth_n, Some(sigma_n)));
        }
    }
    Ok(RunReport {
        run: dir.display().to_string(),
        scenario: run_json["scenario"].as_str().unwrap_or("?").to_string(),
        seed: run_json["seed"].as_u64(),
        method: if no_vessels {
            format!("{} (no vessels)", method.as_str())
        } else {
            method.as_str().to_string()
        },
        frames: frames.len(),
        invalid,
        frame_estimate: stats(&own),
        rendered: stats(&rendered),
        latency: Latency::of(&times),
    })
}

/// Mean, smallest and largest of `values` (NaN and infinities for none).
pub(super) fn spread(values: impl Iterator<Item = f64>) -> (f64, f64, f64) {
    let (sum, count, low, high) = values.fold(
        (0.0, 0usize, f64::INFINITY, f64::NEG_INFINITY),
        |(sum, count, low, high), x| (sum + x, count + 1, low.min(x), high.max(x)),
    );
    (sum / count as f64, low, high)
}

/// The reports as a validation document (Markdown): one row per run and
/// method, then the spread over the runs of each method.
fn runs_markdown(reports: &[RunReport]) -> String {
    use std::fmt::Write;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Validation: simulated rig runs against their truth\n\n\
         Written by `cathsense bench runs --run DIR... --markdown FILE` (cathsense {}); each \
         DIR a `cathsense simulate` run, estimated as `cathsense estimate --run DIR` does \
         (what the live pipeline knows there, never the truth). Errors are the insertion \
         force's against the run's truth, N: the frames' own estimates, and the force the \
         hand would feel (the safe output: gated, held, decayed). \"> +0.5\" counts frames \
         more than 0.5 N above the truth; \"2 sigma\" is the share of errors within twice \
         the reported 1-sigma. \"ms\" is what a frame takes (fit, estimate and safe output): \
         its CPU time on the one core that estimates it ({} cores on this machine, the runs \
         in parallel; a shared host's stolen time is not in it, as wall time would have it; \
         icord and the published methods, which spread over threads, in wall time), median \
         and 95th percentile, and the median over the frames with {LONG_INSERTION_MM:.0} mm \
         or more inserted.\n",
        env!("CARGO_PKG_VERSION"),
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    );
    let _ = writeln!(
        md,
        "| scenario | seed | method | frames | refused | MAE | p95 | max | > +0.5 | 2 sigma | rendered MAE | p95 | max | > +0.5 | 2 sigma | ms | ms from {LONG_INSERTION_MM:.0} mm |\n\
         |---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    let pct = |s: Option<f64>| s.map_or("-".into(), |x| format!("{:.0} %", 100.0 * x));
    let long = |l: &Latency| {
        l.long_median_ms.map_or("-".into(), |ms| {
            format!("{ms:.1} ({} frames)", l.long_frames)
        })
    };
    for r in reports {
        let (f, o, l) = (&r.frame_estimate, &r.rendered, &r.latency);
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {} | {} | {:.3} | {:.3} | {:.3} | {} | {} | {:.1} / {:.1} | {} |",
            r.scenario,
            r.seed.map_or("-".into(), |s| s.to_string()),
            r.method,
            r.frames,
            r.invalid,
            f.mae_n,
            f.p95_n,
            f.max_n,
            f.above_truth_by_half_newton,
            pct(f.within_2_sigma),
            o.mae_n,
            o.p95_n,
            o.max_n,
            o.above_truth_by_half_newton,
            pct(o.within_2_sigma),
            l.median_ms,
            l.p95_ms,
            long(l),
        );
    }
    let _ = writeln!(
        md,
        "\n## Spread over the runs (mean, smallest and largest)\n\n\
         | method | runs | MAE | p95 | max | rendered MAE | rendered p95 | rendered max | median ms | median ms from {LONG_INSERTION_MM:.0} mm |\n\
         |---|---:|---|---|---|---|---|---|---|---|"
    );
    let mut methods: Vec<&str> = Vec::new();
    for r in reports {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    for method in methods {
        let of: Vec<&RunReport> = reports.iter().filter(|r| r.method == method).collect();
        let cell = |value: &dyn Fn(&RunReport) -> f64| {
            let (mean, lo, hi) = spread(of.iter().map(|r| value(r)));
            format!("{mean:.3} ({lo:.3}-{hi:.3})")
        };
        let ms = |values: Vec<f64>| {
            if values.is_empty() {
                return "-".to_string();
            }
            let (mean, lo, hi) = spread(values.into_iter());
            format!("{mean:.1} ({lo:.1}-{hi:.1})")
        };
        let _ = writeln!(
            md,
            "| {method} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            of.len(),
            cell(&|r| r.frame_estimate.mae_n),
            cell(&|r| r.frame_estimate.p95_n),
            cell(&|r| r.frame_estimate.max_n),
            cell(&|r| r.rendered.mae_n),
            cell(&|r| r.rendered.p95_n),
            cell(&|r| r.rendered.max_n),
            ms(of.iter().map(|r| r.latency.median_ms).collect()),
            ms(of.iter().filter_map(|r| r.latency.long_median_ms).collect()),
        );
    }
    md
}

/// Every run with every method: a table (or JSON) on stdout, and the
/// validation document when `markdown` names a file.
pub fn run(
    runs: &[PathBuf],
    methods: &[Method],
    json: bool,
    markdown: Option<&Path>,
) -> crate::error::Result<()> {
    if runs.is_empty() {
        return Err(
            "bench runs needs at least one --run DIR (a `cathsense simulate` output)".into(),
        );
    }
    // Every (run, method) in parallel across cores, reported in order.
    let mut jobs = Vec::new();
    for dir in runs {
        for &method in methods {
            jobs.push((dir, method, false));
            // Balance reads the vessel model: and without it.
            if matches!(method, Method::Balance) && dir.join("vessels.json").exists() {
                jobs.push((dir, method, true));
            }
        }
    }
    let bar = crate::progress::Progress::new("bench runs", jobs.len() as u64, "estimations");
    let reports: Vec<RunReport> = {
        use rayon::prelude::*;
        jobs.par_iter()
            .map(|&(dir, method, no_vessels)| {
                let report = bench_run(dir, method, no_vessels);
                bar.inc(1);
                report
            })
            .collect::<crate::error::Result<_>>()?
    };
    bar.finish();
    if let Some(path) = markdown {
        std::fs::write(path, runs_markdown(&reports))
            .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
        eprintln!("cathsense: wrote {}", path.display());
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&reports).map_err(|e| e.to_string())?
        );
        return Ok(());
    }
    println!(
        "{:<8} {:>5} {:<8} {:>6} {:>5} | frame: {:>7} {:>7} {:>7} {:>5} {:>6} | rendered: {:>7} {:>7} {:>7} {:>5} {:>6} | {:>6} {:>6}",
        "scenario", "seed", "method", "frames", "inval", "MAE N", "p95 N", "max N", ">+.5", "2sig", "MAE N", "p95 N", "max N", ">+.5", "2sig", "ms", "ms 600"
    );
    let sigma = |s: Option<f64>| s.map_or("-".into(), |x| format!("{:.0}%", 100.0 * x));
    for r in &reports {
        let (f, o) = (&r.frame_estimate, &r.rendered);
        let long = r
            .latency
            .long_median_ms
            .map_or("-".into(), |ms| format!("{ms:.1}"));
        println!(
            "{:<8} {:>5} {:<8} {:>6} {:>5} |        {:>7.3} {:>7.3} {:>7.3} {:>5} {:>6} |           {:>7.3} {:>7.3} {:>7.3} {:>5} {:>6} | {:>6.1} {:>6}",
            r.scenario,
            r.seed.map_or("-".into(), |s| s.to_string()),
            r.method,
            r.frames,
            r.invalid,
            f.mae_n, f.p95_n, f.max_n, f.above_truth_by_half_newton, sigma(f.within_2_sigma),
            o.mae_n, o.p95_n, o.max_n, o.above_truth_by_half_newton, sigma(o.within_2_sigma),
            r.latency.median_ms, long,
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_statistics_count_what_they_say() {
        let errors: Vec<(f64, Option<f64>)> = (0..100)
            .map(|i| {
                (
                    if i == 99 { 0.8 } else { 0.01 * i as f64 - 0.5 },
                    Some(0.2001),
                )
            })
            .collect();
        let s = stats(&errors);
        assert_eq!(s.count, 100);
        assert_eq!(s.max_n, 0.8);
        assert_eq!(s.above_truth_by_half_newton, 1);
        // |e| <= 0.4 for i in 10..=90 (81 of them, the 0.8 not).
        assert!((s.within_2_sigma.unwrap() - 0.81).abs() < 1e-9, "{s:?}");
    }

    #[test]
    fn the_spread_has_one_row_per_method() {
        let report = |method: &str, mae_n| RunReport {
            run: "r".into(),
            scenario: "lsa".into(),
            seed: Some(1),
            method: method.to_string(),
            frames: 10,
            invalid: 0,
            frame_estimate: stats(&[(mae_n, None)]),
            rendered: stats(&[(mae_n, Some(0.1))]),
            latency: Latency::of(&[(Some(650.0), 10.0 * mae_n), (None, 1.0)]),
        };
        let md = runs_markdown(&[
            report("balance", 0.2),
            report("icord", 1.0),
            report("balance", 0.4),
            report("icord", 1.2),
        ]);
        let spread = &md[md.find("## Spread").unwrap()..];
        assert_eq!(
            spread
                .matches("| balance | 2 | 0.300 (0.200-0.400)")
                .count(),
            1,
            "{md}"
        );
        assert_eq!(spread.matches("| icord | 2 |").count(), 1, "{md}");
        // The long frames' medians, 2 and 4 ms: their mean and range.
        assert_eq!(spread.matches("| 3.0 (2.0-4.0) |").count(), 1, "{md}");
    }

    /// The long frames' median is over the frames inserted 600 mm or
    /// more only; frames without an inserted length are not long.
    #[test]
    fn latency_separates_the_long_insertions() {
        let frames: Vec<(Option<f64>, f64)> = (0..100)
            .map(|i| match i % 4 {
                0 => (Some(700.0), 20.0 + i as f64 * 0.01),
                1 => (None, 30.0),
                _ => (Some(100.0), 1.0 + i as f64 * 0.01),
            })
            .collect();
        let l = Latency::of(&frames);
        assert_eq!(l.long_frames, 25);
        // The 13th of 20.00, 20.04, ... 20.96 ms.
        assert!((l.long_median_ms.unwrap() - 20.48).abs() < 1e-9, "{l:?}");
        // 50 frames near 1 ms, 25 near 20 ms, 25 of 30 ms.
        assert!(l.median_ms == 20.0 && l.p95_ms == 30.0, "{l:?}");
        assert!(Latency::of(&[(None, 1.0)]).long_median_ms.is_none());
    }
}
