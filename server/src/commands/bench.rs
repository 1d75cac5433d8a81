//! `cathsense bench estimators`: accuracy against ground truth and latency
//! per frame of every built estimator, on cases from the forward rod (never
//! from an estimator) and on the sample insertion's recorded truth.
//! Criterion benches (`cargo bench -p estimators`) back the latencies.

use clap::Args;
use estimators::catheter::Catheter;
use estimators::estimate::balance::{self, BalanceOptions};
use estimators::estimate::icord::{self, IcordOptions};
use estimators::estimate::icord_published::{self, PublishedIcordOptions};
use estimators::estimate::ifem::{self, IfemOptions};
use estimators::estimate::ifem_published::{self, PublishedIfemOptions};
use estimators::estimate::session::{PortSource, Session, SessionMethod};
use estimators::estimate::{steerable, ForceEstimate, PortPrior};
use estimators::shape::{fit, FitOptions};
use estimators::synthetic::{
    correlated_noise, loaded_catheter, pushed_catheter, random_specs, steerable_section, LoadSpec,
    LoadedCatheter, STEREO_NOISE_MM,
};
use nalgebra::Vector2;
use serde::Serialize;
use std::cell::RefCell;
use std::path::PathBuf;
use std::time::Instant;

/// What `bench` measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchTarget {
    /// The force estimators.
    Estimators,
    /// `simulate` runs (`--run DIR`, repeatable) estimated as `estimate
    /// --run` does, against their truth.
    Runs,
    /// `serve` on a rig scenario for `--minutes` under load (websocket
    /// clients, REST, a session recording); fails if its memory grows.
    Soak,
    /// `serve` on a rig scenario for `--seconds`: the force rendered in the
    /// hand, as the stream shows it, against the rig's reference sensor.
    Live,
}

#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    #[arg(value_enum)]
    pub target: BenchTarget,
    /// Forward-rod frames for `balance`.
    #[arg(long, default_value_t = 24)]
    pub cases: usize,
    /// Seed of the load cases and the noise.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Recorded frames to estimate against `--sample-truth` (skipped if absent).
    #[arg(
        long,
        default_value = "data/sample-insertion.frames.jsonl",
        value_name = "FILE"
    )]
    pub sample_frames: PathBuf,
    #[arg(
        long,
        default_value = "data/sample-insertion.truth.jsonl",
        value_name = "FILE"
    )]
    pub sample_truth: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also write the results as the validation document (Markdown), e.g.
    /// docs/validation.md.
    #[arg(long, value_name = "FILE")]
    pub markdown: Option<PathBuf>,
    /// Forward-rod frames to run ifem-published on (its published swarm
    /// costs minutes per frame; 0 leaves it out).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub published_ifem: usize,
    /// `bench runs`: a `cathsense simulate` output directory (repeatable).
    #[arg(long = "run", value_name = "DIR")]
    pub runs: Vec<PathBuf>,
    /// `bench runs`: the methods, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "balance",
        value_name = "METHOD,..."
    )]
    pub methods: Vec<super::estimate::Method>,
    /// `bench soak`: how long, minutes.
    #[arg(long, default_value_t = 10.0, value_name = "MIN")]
    pub minutes: f64,
    /// `bench soak` and `bench live`: the rig scenario `serve` runs.
    #[arg(long, default_value = "aa", value_name = "NAME")]
    pub scenario: String,
    /// `bench live`: how long to read the stream, s (after 3 s to settle).
    #[arg(long, default_value_t = 60.0, value_name = "S")]
    pub seconds: f64,
    /// `bench live`: how many runs, each on a fresh `serve` (the document
    /// gives each and their spread).
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub repeats: usize,
    /// `bench soak`: websocket clients reading at full rate.
    #[arg(long, default_value_t = 20, value_name = "N")]
    pub clients: usize,
}

/// Accuracy and latency of one method on one case set.
#[derive(Debug, Serialize)]
pub struct MethodReport {
    pub method: &'static str,
    pub cases: String,
    pub count: usize,
    /// Mean absolute error of the reported force, N.
    pub mae_n: f64,
    pub max_error_n: f64,
    /// Fraction of true loci with an estimated contact within 5 % of the length.
    pub loci_within_5_percent: Option<f64>,
    /// Fraction of errors within twice the reported 1-sigma (None: the
    /// method reports none); about 95 % if the uncertainty is calibrated.
    pub within_2_sigma: Option<f64>,
    /// Latency of the estimator alone per frame, ms.
    pub median_ms: f64,
    pub p95_ms: f64,
    /// Latency of shape fit plus estimator per frame, ms.
    pub with_fit_median_ms: Option<f64>,
    /// Set for labelled reproductions of the thesis.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reproduction: Option<&'static str>,
}

fn percentile(values: &mut [f64], q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * q).round() as usize]
}

fn report(
    method: &'static str,
    cases: String,
    errors: &[(f64, Option<f64>)],
    mut times: Vec<f64>,
    mut with_fit: Vec<f64>,
    loci: Option<f64>,
) -> MethodReport {
    MethodReport {
        method,
        cases,
        count: errors.len(),
        mae_n: errors.iter().map(|e| e.0).sum::<f64>() / errors.len().max(1) as f64,
        max_error_n: errors.iter().map(|e| e.0).fold(0.0, f64::max),
        loci_within_5_percent: loci,
        within_2_sigma: within_2_sigma(errors.iter().filter_map(|&(e, s)| Some((e, s?)))),
        median_ms: percentile(&mut times, 0.5),
        p95_ms: percentile(&mut times, 0.95),
        with_fit_median_ms: (!with_fit.is_empty()).then(|| percentile(&mut with_fit, 0.5)),
        reproduction: super::estimate::reproduction_note(method),
    }
}

/// The share of `(|error|, 1-sigma)` pairs whose error is within twice
/// its sigma (None: no pairs).
pub(super) fn within_2_sigma(pairs: impl Iterator<Item = (f64, f64)>) -> Option<f64> {
    let (within, count) = pairs.fold((0usize, 0usize), |(w, n), (error, sigma)| {
        (w + usize::from(error.abs() <= 2.0 * sigma), n + 1)
    });
    (count > 0).then(|| within as f64 / count as f64)
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// A frame-by-frame force estimator on fitted shapes.
type Estimator<'a> = &'a dyn Fn(&estimators::shape::Shape) -> ForceEstimate;

/// `method` on 1-3 normal loads of 0.05-0.5 N on a 60 mm RunWay 6Fr
/// segment, 400 points with stereo noise (the same cases for every method).
fn forward_rod_cases(
    method: &'static str,
    estimate: Estimator,
    ei: f64,
    args: &BenchArgs,
) -> Result<MethodReport, String> {
    let frames = random_specs(args.seed, args.cases, 60.0)
        .iter()
        .enumerate()
        .map(|(k, spec)| forward_rod_frame(ei, spec, args.seed + k as u64))
        .collect::<Result<Vec<_>, _>>()?;
    let label = format!(
        "{} forward-rod frames, 1-3 contacts, stereo noise",
        args.cases
    );
    rod_cases(method, estimate, &frames, label)
}

/// `method` on forward-rod frames: the insertion force against their truth,
/// the loci found within 5 % of the length, the times with and without the
/// fit.
fn rod_cases(
    method: &'static str,
    estimate: Estimator,
    frames: &[LoadedCatheter],
    label: String,
) -> Result<MethodReport, String> {
    let (mut errors, mut times, mut with_fit) = (Vec::new(), Vec::new(), Vec::new());
    let (mut hits, mut loci) = (0usize, 0usize);
    let progress = crate::progress::Progress::new(method, frames.len() as u64, "forward-rod cases");
    for (k, case) in frames.iter().enumerate() {
        progress.set_position(k as u64 + 1);
        let started = Instant::now();
        let shape = fit(&case.points_mm, &FitOptions::default())
            .map_err(|e| format!("{label}, frame {k}: {e}"))?;
        let estimating = Instant::now();
        let e = estimate(&shape);
        times.push(ms(estimating));
        with_fit.push(ms(started));
        errors.push((
            (e.insertion_force_n - case.base_force_n().norm()).abs(),
            e.uncertainty_n,
        ));
        for load in &case.loads {
            loci += 1;
            hits += usize::from(
                e.contacts
                    .iter()
                    .any(|c| (c.s * case.length_mm - load.s_mm).abs() <= 0.05 * case.length_mm),
            );
        }
    }
    progress.finish();
    Ok(report(
        method,
        label,
        &errors,
        times,
        with_fit,
        Some(hits as f64 / loci.max(1) as f64),
    ))
}

/// Visible lengths of the long-catheter frames, mm.
const LONG_LENGTHS_MM: [f64; 4] = [250.0, 400.0, 600.0, 1000.0];

/// Long catheters seen whole: `args.cases` forward-rod frames spread over
/// [`LONG_LENGTHS_MM`], clamped at the port, 1-3 loads in the distal 70 %
/// scaled by (60 mm / L)^2 so they bend the catheter as the 60 mm set's
/// loads bend theirs (a free rod of 1 m under 0.5 N curls past what the
/// forward rod solves), 400 points with stereo noise. With their label.
fn long_frames(
    ei: f64,
    args: &BenchArgs,
    lengths_mm: &[f64],
    noise: LongNoise,
) -> Result<(Vec<LoadedCatheter>, String), String> {
    let per_length = args.cases.div_ceil(LONG_LENGTHS_MM.len()).max(1);
    let mut frames = Vec::new();
    for &length_mm in lengths_mm {
        let scale = (60.0 / length_mm).powi(2);
        for (k, spec) in random_specs(args.seed, per_length, length_mm)
            .into_iter()
            .enumerate()
        {
            let spec: Vec<LoadSpec> = spec
                .into_iter()
                .map(|(s, f, phi)| (s, f * scale, phi))
                .collect();
            let seed = args.seed + k as u64 + length_mm as u64;
            let white = matches!(noise, LongNoise::White).then_some(STEREO_NOISE_MM);
            let mut frame = loaded_catheter(length_mm, ei, &spec, white, 400, seed)
                .map_err(|e| format!("long frame {length_mm} mm #{k}: {e}"))?;
            if let LongNoise::Correlated { length_mm: corr_mm } = noise {
                frame.points_mm =
                    correlated_noise(&frame.points_mm, length_mm / 399.0, corr_mm, seed);
            }
            frames.push(frame);
        }
    }
    let mean_truth =
        frames.iter().map(|f| f.base_force_n().norm()).sum::<f64>() / frames.len().max(1) as f64;
    let lengths = match lengths_mm {
        [one] => format!("{one} mm"),
        _ => format!(
            "{}-{} mm",
            lengths_mm.first().copied().unwrap_or_default(),
            lengths_mm.last().copied().unwrap_or_default()
        ),
    };
    let noise = match noise {
        LongNoise::White => "stereo noise".to_string(),
        LongNoise::Correlated { length_mm } => {
            format!("stereo noise correlated over {length_mm} mm along the curve")
        }
    };
    let label = format!(
        "{} long forward-rod frames, {lengths} seen whole, 1-3 contacts scaled by (60 mm / L)^2 (mean truth {mean_truth:.4} N), {noise}, port free",
        frames.len()
    );
    Ok((frames, label))
}

/// The noise on the long frames' points.
#[derive(Debug, Clone, Copy)]
enum LongNoise {
    /// Independent per point, the stereo calibration's per-axis RMS.
    White,
    /// The same RMS, an AR(1) process along the curve with this correlation
    /// length, mm (a segmentation that wanders along the catheter's edge).
    Correlated { length_mm: f64 },
}

/// Correlation length of the long frames' correlated noise, mm: about two
/// catheter diameters, the scale of a segmentation's wander along an edge.
const CORRELATION_MM: f64 = 5.0;

/// The forward rod under `spec` on a 60 mm segment, 400 points with
/// stereo noise seeded by `seed`.
fn forward_rod_frame(ei: f64, spec: &[LoadSpec], seed: u64) -> Result<LoadedCatheter, String> {
    loaded_catheter(60.0, ei, spec, Some(STEREO_NOISE_MM), 400, seed).map_err(|e| e.to_string())
}

/// Runs `session` over `port::SETTLED_FRAMES` forward-rod frames of loads
/// other than the benched ones (seeded from `seed`), clamped where they
/// are: its port pool settles.
fn settle_port_pool(session: &mut Session, ei: f64, seed: u64) -> Result<(), String> {
    let count = estimators::estimate::port::SETTLED_FRAMES;
    let warmup = seed.wrapping_add(1_000_003);
    for (k, spec) in random_specs(warmup, count, 60.0).iter().enumerate() {
        let case = forward_rod_frame(ei, spec, warmup + k as u64)?;
        let shape = fit(&case.points_mm, &FitOptions::default()).map_err(|e| e.to_string())?;
        session.estimate(&shape, 0.0, None, None);
    }
    Ok(())
}

/// Kinetic friction coefficient of the pushed frames.
const PUSHED_MU: f64 = 0.3;

/// `method` through a session on 1-3 contacts of a 60 mm RunWay 6Fr
/// segment being inserted 1 mm per 50 ms against kinetic friction mu 0.3
/// (`synthetic::pushed_catheter`: the forward rod with the friction as
/// loads), each case the frame before and the frame estimated, 400 points
/// with stereo noise, the encoder's advance given; with the friction
/// modelled (`modelled`) or frictionless.
fn pushed_cases(
    method: &'static str,
    session_method: SessionMethod,
    modelled: bool,
    ei: f64,
    args: &BenchArgs,
) -> Result<MethodReport, String> {
    let (mut errors, mut times, mut with_fit) = (Vec::new(), Vec::new(), Vec::new());
    let (length, advance, dt) = (60.0, 1.0, 0.05);
    let progress = crate::progress::Progress::new(method, args.cases as u64, "pushed cases");
    for (k, spec) in random_specs(args.seed, args.cases, length)
        .iter()
        .enumerate()
    {
        progress.set_position(k as u64 + 1);
        let case = pushed_catheter(
            length,
            ei,
            spec,
            PUSHED_MU,
            advance,
            Some(STEREO_NOISE_MM),
            400,
            args.seed + k as u64,
        )
        .map_err(|e| e.to_string())?;
        let mut session = Session::new(session_method, ei, 0.0);
        session.friction_mu = modelled.then_some(PUSHED_MU);
        let before =
            fit(&case.previous_points_mm, &FitOptions::default()).map_err(|e| e.to_string())?;
        session.estimate(&before, 0.0, None, Some(length - advance));
        let started = Instant::now();
        let shape =
            fit(&case.current_points_mm, &FitOptions::default()).map_err(|e| e.to_string())?;
        let estimating = Instant::now();
        let e = session.estimate(&shape, dt, None, Some(length));
        times.push(ms(estimating));
        with_fit.push(ms(started));
        errors.push((
            (e.insertion_force_n - case.base_force_n.norm()).abs(),
            e.uncertainty_n,
        ));
    }
    progress.finish();
    Ok(report(
        method,
        format!(
            "{} pushed forward-rod frames, 1-3 contacts, mu {PUSHED_MU}, stereo noise, {}",
            args.cases,
            if modelled {
                "friction modelled"
            } else {
                "frictionless"
            }
        ),
        &errors,
        times,
        with_fit,
        None,
    ))
}

/// `method` on the sample insertion against its recorded truth, if the
/// files are there.
fn sample_cases(
    method: &'static str,
    estimate: Estimator,
    args: &BenchArgs,
) -> Result<Option<MethodReport>, String> {
    let (Ok(frames), Ok(truth)) = (
        std::fs::read_to_string(&args.sample_frames),
        std::fs::read_to_string(&args.sample_truth),
    ) else {
        return Ok(None);
    };
    let frames = devices::input::parse_frames(&args.sample_frames.display().to_string(), &frames)
        .map_err(|e| e.to_string())?;
    let truth = devices::input::parse_truth(&args.sample_truth.display().to_string(), &truth)
        .map_err(|e| e.to_string())?;
    let (mut errors, mut times, mut with_fit) = (Vec::new(), Vec::new(), Vec::new());
    let mut previous_degree = None;
    for (frame, truth) in frames.iter().zip(&truth) {
        let started = Instant::now();
        let options_fit = FitOptions {
            inserted_length_mm: frame.inserted_length_mm,
            previous_degree,
            ..FitOptions::default()
        };
        let shape = fit(&frame.points_mm, &options_fit).map_err(|e| e.to_string())?;
        previous_degree = shape.bezier_degree();
        let estimating = Instant::now();
        let e = estimate(&shape);
        times.push(ms(estimating));
        with_fit.push(ms(started));
        errors.push((
            (e.insertion_force_n - truth.insertion_force_n).abs(),
            e.uncertainty_n,
        ));
    }
    Ok(Some(report(
        method,
        format!("sample insertion ({} frames, recorded truth)", frames.len()),
        &errors,
        times,
        with_fit,
        None,
    )))
}

pub fn run(args: BenchArgs) -> crate::error::Result<()> {
    if args.target == BenchTarget::Soak {
        let options = super::bench_soak::SoakOptions {
            minutes: args.minutes,
            scenario: args.scenario,
            clients: args.clients,
        };
        return super::bench_soak::run(options, args.json, args.markdown.as_deref());
    }
    if args.target == BenchTarget::Live {
        return super::bench_live::run(
            &args.scenario,
            args.seconds,
            args.repeats,
            args.json,
            args.markdown.as_deref(),
        );
    }
    if args.target == BenchTarget::Runs {
        return super::bench_runs::run(
            &args.runs,
            &args.methods,
            args.json,
            args.markdown.as_deref(),
        );
    }
    let runway = Catheter::builtin(estimators::catheter::RUNWAY_6FR).map_err(|e| e.to_string())?;
    let ei = runway.bending_stiffness_nmm2();
    let balance_options = BalanceOptions::new(ei, runway.stiffness_rel_uncertainty);
    let icord_options = IcordOptions::new(ei, runway.stiffness_rel_uncertainty);
    let balance: Estimator = &|shape| balance::estimate(shape, &balance_options);
    let cell_means_options = BalanceOptions {
        cell_means: true,
        ..balance_options.clone()
    };
    let cell_means: Estimator = &|shape| balance::estimate(shape, &cell_means_options);
    let icord: Estimator = &|shape| icord::estimate(shape, &icord_options);
    let ifem_options = IfemOptions::new(ei, runway.stiffness_rel_uncertainty);
    let ifem: Estimator = &|shape| ifem::estimate(shape, &ifem_options);
    let published_icord_options = PublishedIcordOptions::new(ei);
    let published_icord: Estimator =
        &|shape| icord_published::estimate(shape, &published_icord_options);
    let mut reports = Vec::new();
    // balance with `--pool-port`: each set one session through a fixed
    // port. On the forward-rod set the pool first settles on
    // `port::SETTLED_FRAMES` frames of other loads through the same clamp
    // (a session's first second); the sample insertion pools its own first
    // frames, read with the port free meanwhile. The forward-rod frames are
    // unrelated cases, so no frame's contacts start the next one's search;
    // the sample insertion's frames follow one another and do.
    let pooled_session = |track_contacts: bool| {
        let mut session =
            Session::new(SessionMethod::Balance, ei, runway.stiffness_rel_uncertainty);
        session.port_source = PortSource::Pooled;
        session.track_contacts = track_contacts;
        session
    };
    let session = RefCell::new(pooled_session(false));
    settle_port_pool(&mut session.borrow_mut(), ei, args.seed)?;
    let pooled: Estimator = &|shape| session.borrow_mut().estimate(shape, 0.0, None, None);
    let mut rod = forward_rod_cases("balance", pooled, ei, &args)?;
    rod.cases += ", port pooled (settled)";
    reports.push(rod);
    *session.borrow_mut() = pooled_session(true);
    if let Some(mut sample) = sample_cases("balance", pooled, &args)? {
        sample.cases += &format!(
            ", port pooled (from frame {})",
            estimators::estimate::port::SETTLED_FRAMES + 1
        );
        reports.push(sample);
    }
    // balance with `--port`: the clamp's pose (both sets are clamped at the
    // origin with tangent +x) as a calibration of `--port-sd`'s default
    // 1-sigma.
    let (position_sd_mm, tangent_sd_rad) = crate::args::DEFAULT_PORT_SD;
    let calibrated_options = BalanceOptions {
        port: Some(PortPrior {
            position_mm: nalgebra::Vector3::zeros(),
            tangent: nalgebra::Vector3::x(),
            position_sd_mm,
            tangent_sd_rad,
        }),
        ..balance_options.clone()
    };
    let calibrated: Estimator = &|shape| balance::estimate(shape, &calibrated_options);
    let calibrated_note = format!(", port calibrated ({position_sd_mm} mm, {tangent_sd_rad} rad)");
    let mut rod = forward_rod_cases("balance", calibrated, ei, &args)?;
    rod.cases += &calibrated_note;
    reports.push(rod);
    if let Some(mut sample) = sample_cases("balance", calibrated, &args)? {
        sample.cases += &calibrated_note;
        reports.push(sample);
    }
    for (method, estimate) in [
        ("balance", balance),
        ("icord", icord),
        ("icord-published", published_icord),
        ("ifem", ifem),
    ] {
        let free = |mut r: MethodReport| {
            if method == "balance" {
                r.cases += ", port free";
            }
            r
        };
        reports.push(free(forward_rod_cases(method, estimate, ei, &args)?));
        reports.extend(sample_cases(method, estimate, &args)?.map(free));
    }
    for noise in [
        LongNoise::White,
        LongNoise::Correlated {
            length_mm: CORRELATION_MM,
        },
    ] {
        let (long, label) = long_frames(ei, &args, &LONG_LENGTHS_MM, noise)?;
        for (method, estimate) in [("balance", balance), ("icord", icord), ("ifem", ifem)] {
            reports.push(rod_cases(method, estimate, &long, label.clone())?);
        }
        if matches!(noise, LongNoise::Correlated { .. }) {
            // Not the default: it reads the rig's insertions low
            // (docs/validation-diagnoses.md).
            let label = format!("{label}, moments as cell means");
            reports.push(rod_cases("balance", cell_means, &long, label)?);
        }
    }
    // The console's length budget: fit plus estimate at 600 mm.
    let (at_600, label) = long_frames(ei, &args, &[600.0], LongNoise::White)?;
    reports.push(rod_cases("balance", balance, &at_600, label)?);
    for (method, session_method) in [
        ("balance", SessionMethod::Balance),
        ("icord", SessionMethod::Icord),
        ("ifem", SessionMethod::Ifem),
    ] {
        for modelled in [true, false] {
            reports.push(pushed_cases(method, session_method, modelled, ei, &args)?);
        }
    }
    if args.published_ifem > 0 {
        // The published swarm on the first frames of the same set.
        let published_ifem_options = PublishedIfemOptions::new(ei);
        let published_ifem: Estimator =
            &|shape| ifem_published::estimate(shape, &published_ifem_options);
        let few = BenchArgs {
            cases: args.published_ifem.min(args.cases),
            ..args.clone()
        };
        reports.push(forward_rod_cases(
            "ifem-published",
            published_ifem,
            ei,
            &few,
        )?);
    }

    // steerable: Table 5.1's twelve sections (the unloaded ones too, as the
    // thesis's 0.013 N counts them).
    let (mut errors, mut times) = (Vec::new(), Vec::new());
    for ei in [238.0, 500.0, 750.0] {
        for force in [0.0, 0.1, 0.2, 0.3] {
            let (rod, truth) = steerable_section(ei, force).map_err(|e| e.to_string())?;
            let tip = rod.position_mm.last().copied().unwrap_or_default();
            let started = Instant::now();
            let e = steerable::estimate(Vector2::new(tip.x, tip.y), 40.0, ei, -18.0);
            times.push(ms(started));
            errors.push((
                (e.tip_force_n - Vector2::new(truth.x, truth.y)).norm(),
                None,
            ));
        }
    }
    reports.push(report(
        "steerable",
        "Table 5.1's 12 sections (tip force)".into(),
        &errors,
        times,
        Vec::new(),
        None,
    ));

    if let Some(path) = &args.markdown {
        std::fs::write(path, validation_markdown(&reports, &args))
            .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
        eprintln!("cathsense: wrote {}", path.display());
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&reports).map_err(|e| e.to_string())?
        );
    } else {
        println!(
            "{:<16} {:>5}  {:>9} {:>9} {:>7}  {:>10} {:>10} {:>12}  cases",
            "method", "n", "MAE (N)", "max (N)", "loci5%", "med (ms)", "p95 (ms)", "+fit (ms)"
        );
        for r in &reports {
            println!(
                "{:<16} {:>5}  {:>9.4} {:>9.4} {:>7}  {:>10.4} {:>10.4} {:>12}  {}{}",
                r.method,
                r.count,
                r.mae_n,
                r.max_error_n,
                r.loci_within_5_percent
                    .map_or("-".into(), |f| format!("{:.0}%", 100.0 * f)),
                r.median_ms,
                r.p95_ms,
                r.with_fit_median_ms
                    .map_or("-".into(), |t| format!("{t:.3}")),
                r.cases,
                if r.reproduction.is_some() {
                    " [labelled reproduction of the thesis]"
                } else {
                    ""
                }
            );
        }
    }
    Ok(())
}

/// The validation document: every row of the run with its units, the case
/// sets and how to regenerate it (so the figures cannot go stale).
fn validation_markdown(reports: &[MethodReport], args: &BenchArgs) -> String {
    use std::fmt::Write;
    let mut md = String::new();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let _ = writeln!(
        md,
        "# Validation: force estimators against ground truth\n\n\
         Written by `cathsense bench estimators --markdown docs/validation.md` \
         (cathsense {}, seed {}, {} forward-rod cases, {} cores, {} build); \
         run it again to refresh every figure below. Errors are the insertion \
         force's (|base force|, N) against the truth of each case; \"within 2 \
         sigma\" is the share of them within twice the method's reported \
         1-sigma (about 95 % when that is calibrated); latencies \
         are per frame on this machine (median and 95th percentile, ms), the \
         estimate alone and with the centerline fit before it.\n",
        env!("CARGO_PKG_VERSION"),
        args.seed,
        args.cases,
        cores,
        if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        },
    );
    let _ = writeln!(
        md,
        "| method | frames | MAE (N) | max error (N) | within 2 sigma | loci within 5 % | median (ms) | p95 (ms) | with fit, median (ms) | cases |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|---|"
    );
    for r in reports {
        let _ = writeln!(
            md,
            "| {}{} | {} | {:.4} | {:.4} | {} | {} | {:.3} | {:.3} | {} | {} |",
            r.method,
            if r.reproduction.is_some() {
                " (reproduction)"
            } else {
                ""
            },
            r.count,
            r.mae_n,
            r.max_error_n,
            r.within_2_sigma
                .map_or("-".into(), |f| format!("{:.0} %", 100.0 * f)),
            r.loci_within_5_percent
                .map_or("-".into(), |f| format!("{:.0} %", 100.0 * f)),
            r.median_ms,
            r.p95_ms,
            r.with_fit_median_ms
                .map_or("-".into(), |t| format!("{t:.3}")),
            r.cases,
        );
    }
    let _ = writeln!(
        md,
        "\n## The case sets\n\n\
         - **forward-rod frames**: 1-3 normal point loads of 0.05-0.5 N on a \
         60 mm segment of a RunWay 6Fr clamped at the origin, solved by the \
         forward Kirchhoff rod (`estimators::rod`), sampled at 400 points \
         with the stereo calibration's noise (0.21 / 0.07 / 0.35 mm RMS).\n\
         - **long forward-rod frames**: the same loads on catheters of \
         250, 400, 600 and 1000 mm seen whole, scaled by (60 mm / L)^2 so they \
         bend them as much as the 60 mm segment (a 1 m catheter free in space \
         under 0.5 N curls past what the forward rod solves: in a vessel the \
         walls hold it), 400 points with the stereo noise (white, or \
         correlated along the curve over 5 mm: an AR(1) process of the same \
         RMS), the port free; the \
         600 mm row is the console's length budget for fit plus estimate. \
         balance reads the correlated ones a second time with its moments \
         as the means over its stations' cells (`BalanceOptions::cell_means`), \
         which is not the default: it reads the simulated rig's insertions \
         low (see `docs/validation-diagnoses.md`).\n\
         - **sample insertion**: `data/sample-insertion.*`, 90 recorded \
         frames with their truth (see `data/README.md`).\n\
         - **pushed frames**: the forward-rod frames inserted 1 mm per 50 ms \
         against kinetic friction mu 0.3 at each contact, read as a session \
         (friction from the previous frame) with the friction modelled or \
         not.\n\
         - **Table 5.1**: the thesis's twelve steerable sections (tip force).\n\
         - **port**: free (per frame), calibrated (`--port` with \
         `--port-sd`'s default), or pooled over the session \
         (`--pool-port`, settled on 25 frames of other loads through the \
         same clamp).\n\n\
         Rows marked (reproduction) are the thesis's methods as printed, kept \
         as labelled reproductions (see `docs/thesis.md`), not estimators to \
         use. The simulated rig, the devices and the vision pipeline are \
         validated by their tests (`cargo test`) and benches (`cargo bench -p \
         sim`, `cargo bench -p estimators`)."
    );
    md
}
