//! `cathsense bench live`: what the default console shows, measured as a
//! user would: `serve` on a rig scenario for a while, its websocket stream
//! read, and the force rendered in the hand set against the rig's reference
//! sensor frame by frame: MAE, p95, the largest error, and how often the
//! hand felt more than 0.5 N above the reference (a spike).

use super::bench_runs::spread;
use super::bench_soak::{finish_scratch, print_report, runtime, scratch_dir, start_serve, Served};
use crate::load::rendered_against_reference;
use futures_util::StreamExt;
use protocol::Snapshot;
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// The first seconds are left out: the rig's catheter at the port, the
/// estimator's first frames.
const SETTLE: Duration = Duration::from_secs(3);

/// The rendered force against the reference over the stream, N.
#[derive(Debug, Serialize)]
pub struct LiveReport {
    pub scenario: String,
    pub seconds: f64,
    /// Frames with both a rendered force and a reference sample.
    pub frames: usize,
    pub mae_n: f64,
    pub p95_n: f64,
    pub max_error_n: f64,
    /// Frames whose rendered force was more than 0.5 N above the reference.
    pub above_reference_by_half_newton: usize,
    pub reference_mean_n: f64,
    pub reference_max_n: f64,
    /// Medians over the frames, ms: sensing (segmentation and
    /// triangulation), fit, estimate, and capture to publication (with its
    /// 95th percentile).
    pub sensing_ms_median: f64,
    pub fit_ms_median: f64,
    pub estimate_ms_median: f64,
    pub capture_to_publish_ms_median: f64,
    pub capture_to_publish_ms_p95: f64,
}

fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(((q * v.len() as f64) as usize).min(v.len().saturating_sub(1)))
        .copied()
        .unwrap_or(f64::NAN)
}

fn summarize(
    scenario: &str,
    seconds: f64,
    pairs: &[(f64, f64)],
    timings: &[protocol::StageTiming],
) -> LiveReport {
    let stage = |pick: fn(&protocol::StageTiming) -> f64, q: f64| {
        quantile(&timings.iter().map(pick).collect::<Vec<_>>(), q)
    };
    let mut errors: Vec<f64> = pairs.iter().map(|(r, f)| (r - f).abs()).collect();
    errors.sort_by(f64::total_cmp);
    let n = errors.len().max(1) as f64;
    LiveReport {
        scenario: scenario.to_string(),
        seconds,
        frames: pairs.len(),
        mae_n: errors.iter().sum::<f64>() / n,
        p95_n: errors
            .get(((0.95 * errors.len() as f64) as usize).min(errors.len().saturating_sub(1)))
            .copied()
            .unwrap_or(f64::NAN),
        max_error_n: errors.last().copied().unwrap_or(f64::NAN),
        above_reference_by_half_newton: pairs.iter().filter(|(r, f)| r - f > 0.5).count(),
        reference_mean_n: pairs.iter().map(|p| p.1).sum::<f64>() / n,
        reference_max_n: pairs.iter().map(|p| p.1).fold(0.0, f64::max),
        sensing_ms_median: stage(|t| t.sensing_ms, 0.5),
        fit_ms_median: stage(|t| t.fit_ms, 0.5),
        estimate_ms_median: stage(|t| t.estimate_ms, 0.5),
        capture_to_publish_ms_median: stage(|t| t.capture_to_publish_ms, 0.5),
        capture_to_publish_ms_p95: stage(|t| t.capture_to_publish_ms, 0.95),
    }
}

async fn measure(served: &Served, scenario: &str, seconds: f64) -> Result<LiveReport, String> {
    let url = format!("ws://{}{}", served.addr, protocol::STREAM_PATH);
    let (mut socket, _) = tokio_tungstenite::connect_async(url)
        .await
        .map_err(|e| format!("websocket: {e}"))?;
    let started = Instant::now();
    let deadline = started + SETTLE + Duration::from_secs_f64(seconds);
    let bar = crate::progress::Progress::new("bench live", seconds.ceil() as u64, "s");
    let (mut pairs, mut timings, mut last_frame) = (Vec::new(), Vec::new(), 0);
    while let Ok(Some(message)) = tokio::time::timeout_at(deadline.into(), socket.next()).await {
        let Ok(Message::Text(text)) = message else {
            continue;
        };
        let snapshot: Snapshot =
            serde_json::from_str(&text).map_err(|e| format!("a snapshot off its schema: {e}"))?;
        if started.elapsed() < SETTLE {
            continue;
        }
        if let Some((frame, rendered, reference)) = rendered_against_reference(&snapshot) {
            if frame != last_frame {
                last_frame = frame;
                pairs.push((rendered, reference));
                timings.extend(snapshot.timing);
            }
        }
        bar.set_position((started.elapsed() - SETTLE).as_secs());
        bar.set_message(format!("{} frames", pairs.len()));
    }
    bar.finish();
    if pairs.is_empty() {
        return Err("no frame had both a rendered force and a reference sample".into());
    }
    Ok(summarize(scenario, seconds, &pairs, &timings))
}

fn markdown(runs: &[LiveReport]) -> String {
    let Some(first) = runs.first() else {
        return String::new();
    };
    let mut doc = format!(
        "# Validation: the default console, live\n\n\
         Written by `cathsense bench live --seconds {seconds:.0} --scenario {scenario} --repeats {repeats} \
         --markdown FILE` (cathsense {version}): `serve` on the simulated rig, started afresh for each \
         run, its websocket stream read as the console reads it after {settle} s to settle, and the \
         force rendered in the hand (the plotted estimate) set against the rig's reference sensor (its \
         simulated Mini40) frame by frame. \"> +0.5 N\" counts frames where the hand felt more than \
         0.5 N above the reference. Runs differ in which camera frames the pipeline keeps up with (the \
         rig, the server and the reader share the machine's cores); the times are medians over each \
         run's frames (the snapshot's `timing`), ms: sensing is segmentation and triangulation, \
         \"capture to publication\" with its 95th percentile.\n\n\
         | run | seconds | frames | MAE (N) | p95 (N) | max (N) | > +0.5 N | reference mean (N) | \
         reference max (N) | sensing (ms) | fit (ms) | estimate (ms) | capture to publication (ms) | p95 (ms) |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        seconds = first.seconds,
        scenario = first.scenario,
        repeats = runs.len(),
        version = env!("CARGO_PKG_VERSION"),
        settle = SETTLE.as_secs(),
    );
    for (k, r) in runs.iter().enumerate() {
        doc += &format!(
            "| {run} | {seconds:.0} | {frames} | {mae:.3} | {p95:.3} | {max:.3} | {spikes} | {ref_mean:.3} \
             | {ref_max:.3} | {sensing:.1} | {fit:.1} | {estimate:.1} | {c2p:.1} | {c2p95:.1} |\n",
            run = k + 1,
            seconds = r.seconds,
            frames = r.frames,
            mae = r.mae_n,
            p95 = r.p95_n,
            max = r.max_error_n,
            spikes = r.above_reference_by_half_newton,
            ref_mean = r.reference_mean_n,
            ref_max = r.reference_max_n,
            sensing = r.sensing_ms_median,
            fit = r.fit_ms_median,
            estimate = r.estimate_ms_median,
            c2p = r.capture_to_publish_ms_median,
            c2p95 = r.capture_to_publish_ms_p95,
        );
    }
    let (mae, mae_low, mae_high) = spread(runs.iter().map(|r| r.mae_n));
    let (max, max_low, max_high) = spread(runs.iter().map(|r| r.max_error_n));
    let (c2p, c2p_low, c2p_high) = spread(runs.iter().map(|r| r.capture_to_publish_ms_median));
    doc += &format!(
        "\nOver the {n} runs (mean, smallest and largest): MAE {mae:.3} N ({mae_low:.3}-{mae_high:.3}), \
         largest error {max:.3} N ({max_low:.3}-{max_high:.3}), median capture to publication \
         {c2p:.1} ms ({c2p_low:.1}-{c2p_high:.1}).\n",
        n = runs.len(),
    );
    doc
}

/// `bench live`: runs `repeats` times, each on a fresh `serve`, prints (a
/// Markdown table or a JSON array, a report per run), writes the table if
/// asked.
pub fn run(
    scenario: &str,
    seconds: f64,
    repeats: usize,
    json: bool,
    out: Option<&Path>,
) -> crate::error::Result<()> {
    super::bench_soak::check_scenario(scenario)?;
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0) {
        return Err(format!("--seconds must be in (0, 3600], got {seconds}").into());
    }
    if !(1..=20).contains(&repeats) {
        return Err(format!("--repeats must be 1 to 20, got {repeats}").into());
    }
    let mut runs = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let dir = scratch_dir("live")?;
        let measured = (|| {
            let served = start_serve(scenario, &dir)?;
            runtime()?.block_on(measure(&served, scenario, seconds))
        })();
        runs.push(finish_scratch(&dir, measured)?);
    }
    print_report(&runs, &markdown(&runs), json, out)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_and_spikes_are_counted_against_the_reference() {
        let pairs = [(0.5, 0.5), (0.7, 0.5), (1.2, 0.6), (0.4, 0.6)];
        let timing = |ms: f64| protocol::StageTiming {
            sensing_ms: ms,
            fit_ms: 1.0,
            estimate_ms: 2.0,
            capture_to_publish_ms: 3.0 * ms,
        };
        let r = summarize("aa", 1.0, &pairs, &[timing(1.0), timing(2.0), timing(3.0)]);
        assert_eq!(r.sensing_ms_median, 2.0);
        assert_eq!(r.capture_to_publish_ms_p95, 9.0);
        assert_eq!(r.frames, 4);
        assert!((r.mae_n - (0.0 + 0.2 + 0.6 + 0.2) / 4.0).abs() < 1e-12);
        assert!((r.max_error_n - 0.6).abs() < 1e-12);
        assert_eq!(r.above_reference_by_half_newton, 1);
        assert!((r.reference_max_n - 0.6).abs() < 1e-12);
    }

    /// A row per run and the spread over them.
    #[test]
    fn the_document_has_a_row_per_run_and_their_spread() {
        let timing = protocol::StageTiming {
            sensing_ms: 1.0,
            fit_ms: 1.0,
            estimate_ms: 2.0,
            capture_to_publish_ms: 20.0,
        };
        let runs = [
            summarize("aa", 1.0, &[(0.5, 0.4)], &[timing]),
            summarize("aa", 1.0, &[(0.5, 0.2)], &[timing]),
        ];
        let doc = markdown(&runs);
        assert!(doc.contains("--repeats 2"), "{doc}");
        let rows = doc
            .lines()
            .filter(|l| l.starts_with("| 1 ") || l.starts_with("| 2 "));
        assert_eq!(rows.count(), 2, "{doc}");
        assert!(doc.contains("MAE 0.200 N (0.100-0.300)"), "{doc}");
    }
}
