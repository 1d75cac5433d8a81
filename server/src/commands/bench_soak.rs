//! `cathsense bench soak`: `serve` on a rig scenario for minutes under the
//! load test's load (websocket readers at full rate, reconnecting every
//! window; REST at 50 requests a second; a session recording throughout),
//! its resident memory sampled from `/proc`. A leak shows as growth after
//! the warm-up; the verdict is the least-squares trend over the rest.

use crate::http_client;
use crate::load::{under_load, Load};
use protocol::SessionInfo;
use serde::Serialize;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// One load window: the clients reconnect at each, and memory is sampled.
const WINDOW: Duration = Duration::from_secs(10);
/// REST requests a second (the load test's rate).
const REQUESTS_PER_S: f64 = 50.0;
/// Share of the run left out of the trend: the rig's first phase, caches
/// and the allocator's pools filling.
const WARMUP_SHARE: f64 = 0.2;
/// Growth over the measured span above which the soak fails: the larger of
/// this many MiB and [`GROWTH_LIMIT_SHARE`] of the memory after warm-up.
const GROWTH_LIMIT_MIB: f64 = 8.0;
const GROWTH_LIMIT_SHARE: f64 = 0.05;

/// What `bench soak` runs.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    pub minutes: f64,
    pub scenario: String,
    pub clients: usize,
}

/// One memory sample.
#[derive(Debug, Clone, Serialize)]
pub struct RssSample {
    pub t_s: f64,
    pub rss_mib: f64,
}

/// The soak's measurements and verdict.
#[derive(Debug, Serialize)]
pub struct SoakReport {
    pub scenario: String,
    pub minutes: f64,
    pub clients: usize,
    pub samples: Vec<RssSample>,
    /// Resident memory at the end of the warm-up and at the end, MiB.
    pub rss_after_warmup_mib: f64,
    pub rss_end_mib: f64,
    pub rss_peak_mib: f64,
    /// Least-squares trend of the samples after warm-up, MiB per minute,
    /// and that trend over the measured span, MiB.
    pub trend_mib_per_min: f64,
    pub growth_mib: f64,
    pub growth_limit_mib: f64,
    /// Frames shown per second (the least of the windows, and the median).
    pub frames_per_s_min: f64,
    pub frames_per_s_median: f64,
    /// Share of published snapshots the slowest client got (least window).
    pub slowest_client_share: f64,
    pub rest_answered: usize,
    pub rest_failed: usize,
    /// Frames the session recorded.
    pub recorded_frames: Option<u64>,
    pub passed: bool,
}

/// Resident set size of process `pid`, MiB (Linux `/proc`).
fn rss_mib(pid: u32) -> Result<f64, String> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .map_err(|e| format!("cannot read the server's memory (/proc/{pid}/status): {e}"))?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
        .map(|kib| kib / 1024.0)
        .ok_or_else(|| format!("no VmRSS in /proc/{pid}/status"))
}

/// Least-squares slope of `y` on `x`.
fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p.0 / n, b + p.1 / n));
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// `serve` as a child process, killed on drop, its log beside its store.
pub(super) struct Served {
    child: Child,
    pub addr: SocketAddr,
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `serve --rig SCENARIO` with a store and catheter library in `dir`
/// and waits for its address.
pub(super) fn start_serve(scenario: &str, dir: &Path) -> Result<Served, String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot find cathsense: {e}"))?;
    let log_path = dir.join("serve.log");
    let log = std::fs::File::create(&log_path)
        .map_err(|e| format!("cannot write {}: {e}", log_path.display()))?;
    let mut child = Command::new(exe)
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--rig",
            scenario,
            "--store",
        ])
        .arg(dir.join("soak.sqlite"))
        .env("CATHSENSE_CATHETERS", dir.join("catheters"))
        .stdout(Stdio::piped())
        .stderr(log)
        .spawn()
        .map_err(|e| format!("cannot start serve: {e}"))?;
    let stdout = child.stdout.take().expect("piped stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if let Some(url) = line.strip_prefix("cathsense listening on http://") {
                let _ = tx.send(url.trim().to_string());
            }
        }
    });
    let served = |child| -> Result<Served, String> {
        let addr = rx.recv_timeout(Duration::from_secs(60)).map_err(|_| {
            format!(
                "serve did not start within 60 s; see {}",
                log_path.display()
            )
        })?;
        let addr = addr
            .parse()
            .map_err(|e| format!("serve printed a bad address {addr:?}: {e}"))?;
        Ok(Served { child, addr })
    };
    served(child)
}

/// Runs the soak and judges it.
pub async fn soak(options: &SoakOptions, dir: &Path) -> Result<SoakReport, String> {
    let served = start_serve(&options.scenario, dir)?;
    let pid = served.child.id();
    let addr = served.addr;
    let stream_url = format!("ws://{addr}{}", protocol::STREAM_PATH);
    let started = Instant::now();
    let session = http_client::post_json(addr, "/api/v1/sessions", r#"{"name":"soak"}"#)
        .await
        .map_err(|e| format!("cannot start a session: {e}"))?;
    if session.status != 201 {
        return Err(format!(
            "starting a session: {} {}",
            session.status,
            session.text()
        ));
    }
    let session_id = serde_json::from_slice::<SessionInfo>(&session.body)
        .map_err(|e| format!("the session's answer: {e}"))?
        .id;
    let windows = ((options.minutes * 60.0 / WINDOW.as_secs_f64()).ceil() as u64).max(3);
    let bar = crate::progress::Progress::new("soak", windows, "windows");
    let mut samples = vec![RssSample {
        t_s: 0.0,
        rss_mib: rss_mib(pid)?,
    }];
    let mut loads: Vec<Load> = Vec::new();
    for _ in 0..windows {
        let load = under_load(
            &stream_url,
            addr,
            protocol::HEALTH_PATH,
            options.clients,
            REQUESTS_PER_S,
            WINDOW,
        )
        .await;
        if let Some(broken) = load.broken.first() {
            bar.finish();
            return Err(format!("a client failed during the soak: {broken}"));
        }
        let rss = rss_mib(pid)?;
        samples.push(RssSample {
            t_s: started.elapsed().as_secs_f64(),
            rss_mib: rss,
        });
        bar.set_message(format!(
            "{rss:.1} MiB, {:.1} frames/s",
            load.frames as f64 / WINDOW.as_secs_f64()
        ));
        bar.inc(1);
        loads.push(load);
    }
    bar.finish();
    let stop = http_client::post_json(addr, &format!("/api/v1/sessions/{session_id}/stop"), "")
        .await
        .map_err(|e| format!("cannot stop the session: {e}"))?;
    let recorded_frames = serde_json::from_slice::<SessionInfo>(&stop.body)
        .ok()
        .map(|info| info.frames);
    Ok(judge(options, samples, &loads, recorded_frames))
}

/// The trend and the verdict of a soak's samples and loads.
fn judge(
    options: &SoakOptions,
    samples: Vec<RssSample>,
    loads: &[Load],
    recorded_frames: Option<u64>,
) -> SoakReport {
    let end_s = samples.last().map_or(0.0, |s| s.t_s);
    let measured: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.t_s >= WARMUP_SHARE * end_s)
        .map(|s| (s.t_s / 60.0, s.rss_mib))
        .collect();
    let trend = slope(&measured);
    let span_min = measured.last().map_or(0.0, |p| p.0) - measured.first().map_or(0.0, |p| p.0);
    let after_warmup = measured.first().map_or(f64::NAN, |p| p.1);
    let growth_limit = GROWTH_LIMIT_MIB.max(GROWTH_LIMIT_SHARE * after_warmup);
    let mut rates: Vec<f64> = loads
        .iter()
        .map(|l| l.frames as f64 / WINDOW.as_secs_f64())
        .collect();
    rates.sort_by(f64::total_cmp);
    let slowest_client_share = loads
        .iter()
        .map(|l| {
            let least = l.received.iter().min().copied().unwrap_or(0);
            least as f64 / l.published.max(1) as f64
        })
        .fold(f64::INFINITY, f64::min);
    let rest_failed = loads.iter().map(|l| l.failed.len()).sum();
    let growth = trend * span_min;
    SoakReport {
        scenario: options.scenario.clone(),
        minutes: options.minutes,
        clients: options.clients,
        rss_after_warmup_mib: after_warmup,
        rss_end_mib: samples.last().map_or(f64::NAN, |s| s.rss_mib),
        rss_peak_mib: samples.iter().map(|s| s.rss_mib).fold(0.0, f64::max),
        samples,
        trend_mib_per_min: trend,
        growth_mib: growth,
        growth_limit_mib: growth_limit,
        frames_per_s_min: rates.first().copied().unwrap_or(0.0),
        frames_per_s_median: rates.get(rates.len() / 2).copied().unwrap_or(0.0),
        slowest_client_share,
        rest_answered: loads.iter().map(|l| l.answered).sum(),
        rest_failed,
        recorded_frames,
        passed: growth <= growth_limit && rest_failed == 0,
    }
}

fn report_markdown(r: &SoakReport) -> String {
    format!(
        "# Soak: `serve` under load for {minutes} min\n\n\
         Written by `cathsense bench soak --minutes {minutes} --scenario {scenario} --markdown FILE` \
         (cathsense {version}): the rig scenario `{scenario}`, {clients} websocket clients reading \
         at full rate and reconnecting every {window} s, REST at {rest} requests/s, a session \
         recording throughout. Memory is the server's resident set; the trend is the least-squares \
         slope after the first {warmup:.0} % of the run.\n\n\
         | quantity | value |\n|---|---:|\n\
         | resident memory after warm-up | {after:.1} MiB |\n\
         | resident memory at the end | {end:.1} MiB |\n\
         | peak | {peak:.1} MiB |\n\
         | trend | {trend:+.3} MiB/min |\n\
         | growth over the measured span (limit) | {growth:+.1} MiB ({limit:.1}) |\n\
         | frames shown per second, least window (median) | {fmin:.1} ({fmed:.1}) |\n\
         | share of snapshots the slowest client got, least window | {share:.0} % |\n\
         | REST answered (failed) | {answered} ({failed}) |\n\
         | frames recorded | {recorded} |\n\
         | verdict | {verdict} |\n",
        minutes = r.minutes,
        scenario = r.scenario,
        version = env!("CARGO_PKG_VERSION"),
        clients = r.clients,
        window = WINDOW.as_secs(),
        rest = REQUESTS_PER_S,
        warmup = 100.0 * WARMUP_SHARE,
        after = r.rss_after_warmup_mib,
        end = r.rss_end_mib,
        peak = r.rss_peak_mib,
        trend = r.trend_mib_per_min,
        growth = r.growth_mib,
        limit = r.growth_limit_mib,
        fmin = r.frames_per_s_min,
        fmed = r.frames_per_s_median,
        share = 100.0 * r.slowest_client_share,
        answered = r.rest_answered,
        failed = r.rest_failed,
        recorded = r.recorded_frames.map_or("-".into(), |n| n.to_string()),
        verdict = if r.passed { "no memory growth" } else { "GROWTH" },
    )
}

/// A scratch directory for a benchmarked `serve`'s store, catheter library
/// and log: `$TMPDIR/cathsense-NAME-PID`.
pub(super) fn scratch_dir(name: &str) -> Result<PathBuf, String> {
    let dir = std::env::temp_dir().join(format!("cathsense-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    Ok(dir)
}

/// The scratch directory removed after a measurement that worked; kept,
/// and its server log named, after one that failed.
pub(super) fn finish_scratch<T>(dir: &Path, result: Result<T, String>) -> Result<T, String> {
    match result {
        Ok(value) => {
            let _ = std::fs::remove_dir_all(dir);
            Ok(value)
        }
        Err(e) => Err(format!(
            "{e} (the server's log: {})",
            dir.join("serve.log").display()
        )),
    }
}

/// The measuring clients' runtime: two workers, as many as the machine's
/// cores.
pub(super) fn runtime() -> Result<tokio::runtime::Runtime, String> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))
}

/// Prints a bench report as JSON or its Markdown, and writes the Markdown
/// to `out` if given.
pub(super) fn print_report(
    report: &impl Serialize,
    markdown: &str,
    json: bool,
    out: Option<&Path>,
) -> Result<(), String> {
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(report).expect("serialisable")
        );
    } else {
        print!("{markdown}");
    }
    if let Some(path) = out {
        std::fs::write(path, markdown)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(())
}

/// `--scenario` names a rig scenario.
pub(super) fn check_scenario(scenario: &str) -> Result<(), String> {
    if sim::rig::scenario::SCENARIOS.contains(&scenario) {
        Ok(())
    } else {
        Err(format!(
            "--scenario must be one of {}, got {scenario:?}",
            sim::rig::scenario::SCENARIOS.join(", "),
        ))
    }
}

/// `bench soak`: runs, prints (table or JSON), writes the Markdown if
/// asked, and fails when memory grew.
pub fn run(options: SoakOptions, json: bool, markdown: Option<&Path>) -> crate::error::Result<()> {
    if !(options.minutes > 0.0 && options.minutes <= 24.0 * 60.0) {
        return Err(format!("--minutes must be in (0, 1440], got {}", options.minutes).into());
    }
    check_scenario(&options.scenario)?;
    if options.clients == 0 || options.clients > 200 {
        return Err(format!("--clients must be in 1..=200, got {}", options.clients).into());
    }
    let dir = scratch_dir("soak")?;
    let report = finish_scratch(&dir, runtime()?.block_on(soak(&options, &dir)))?;
    print_report(&report, &report_markdown(&report), json, markdown)?;
    if report.passed {
        Ok(())
    } else {
        Err(format!(
            "memory grew {:.1} MiB after warm-up (limit {:.1} MiB) or REST failed ({} requests)",
            report.growth_mib, report.growth_limit_mib, report.rest_failed
        )
        .into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples(f: impl Fn(f64) -> f64) -> Vec<RssSample> {
        (0..=60)
            .map(|k| {
                let t_s = 10.0 * k as f64;
                RssSample {
                    t_s,
                    rss_mib: f(t_s),
                }
            })
            .collect()
    }

    fn options() -> SoakOptions {
        SoakOptions {
            minutes: 10.0,
            scenario: "aa".into(),
            clients: 20,
        }
    }

    #[test]
    fn a_steady_server_passes_after_its_warm_up_and_a_leak_fails() {
        // Filling pools in the first minute, then flat with allocator noise.
        let steady = samples(|t| 120.0 + 30.0 * (1.0 - (-t / 20.0).exp()) + (t * 0.7).sin());
        let report = judge(&options(), steady, &[], Some(100));
        assert!(report.passed, "{report:?}");
        assert!(report.trend_mib_per_min.abs() < 0.3, "{report:?}");
        // 2 MiB a minute: 16 MiB over the eight measured minutes.
        let leaking = samples(|t| 150.0 + 2.0 * t / 60.0);
        let report = judge(&options(), leaking, &[], None);
        assert!(!report.passed);
        assert!((report.trend_mib_per_min - 2.0).abs() < 1e-9, "{report:?}");
        assert!((report.growth_mib - 16.0).abs() < 1e-6, "{report:?}");
    }

    #[test]
    fn the_trend_is_the_least_squares_slope() {
        assert_eq!(slope(&[(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)]), 2.0);
        assert_eq!(slope(&[(1.0, 1.0)]), 0.0);
    }
}
