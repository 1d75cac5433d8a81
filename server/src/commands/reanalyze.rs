//! `cathsense reanalyze`: recorded sessions estimated again with another
//! method or catheter, exactly as the live pipeline would have (the guard,
//! the fit, the method with its history, the safe output), from what the
//! session recorded: its points, the catheter, tip curve, friction and
//! vessel model it ran with. Each result is stored beside the original as
//! an analysis (`store::analyses`), sessions in parallel across cores, with
//! a progress bar; an interrupted run is resumed by running it again.

use super::estimate::{EstimateArgs, FrameEstimator, Method};
use crate::progress::Progress;
use crate::store::analyses::{AnalysisFrame, AnalysisInfo};
use crate::store::Store;
use clap::Args;
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct ReanalyzeArgs {
    /// The session store (default: $CATHSENSE_STORE, else
    /// ~/.local/share/cathsense/store.sqlite, as `serve`'s).
    #[arg(long, value_name = "FILE")]
    pub store: Option<PathBuf>,
    /// A session to re-analyse (repeatable).
    #[arg(long = "session", value_name = "ID", required_unless_present = "all")]
    pub sessions: Vec<i64>,
    /// Every session not recording now.
    #[arg(long, conflicts_with = "sessions")]
    pub all: bool,
    /// The estimator to run.
    #[arg(long, value_enum, value_name = "METHOD")]
    pub method: Method,
    /// The catheter to assume: a built-in id or a catheter JSON file
    /// (default: the one each session was recorded with).
    #[arg(long, value_name = "ID|FILE")]
    pub catheter: Option<String>,
    /// Run sessions that already have this analysis again (by default they
    /// are skipped, so a second run finishes an interrupted one).
    #[arg(long)]
    pub redo: bool,
    /// Print JSON Lines instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// What became of one session.
#[derive(Debug, Serialize)]
pub struct Outcome {
    pub session: i64,
    /// `analysed`, `skipped` (the analysis existed) or `failed`.
    pub result: &'static str,
    pub analysis: Option<AnalysisInfo>,
    /// Frames the method refused.
    pub invalid: Option<usize>,
    /// Mean absolute error against the recorded reference, N: the rendered
    /// force of this analysis and of the recording.
    pub rendered_mae_n: Option<f64>,
    pub recorded_mae_n: Option<f64>,
    pub error: Option<String>,
}

impl Outcome {
    fn new(session: i64, result: &'static str) -> Outcome {
        Outcome {
            session,
            result,
            analysis: None,
            invalid: None,
            rendered_mae_n: None,
            recorded_mae_n: None,
            error: None,
        }
    }
}

/// The estimate arguments and vessel model a session was recorded with,
/// the catheter overridden if asked.
fn recorded_setup(
    config: &serde_json::Value,
    method: Method,
    catheter: Option<&str>,
) -> Result<(EstimateArgs, Option<estimators::vessels::VesselTree>), String> {
    let catheter = match catheter {
        Some(c) => c.to_string(),
        None => config["catheter"]["id"]
            .as_str()
            .ok_or("the session's config names no catheter: give --catheter")?
            .to_string(),
    };
    let tip_curve = match &config["tip_curve"] {
        serde_json::Value::Null => None,
        curve => Some(
            crate::args::parse_tip_curve(&format!("{},{}", curve["length_mm"], curve["angle_deg"]))
                .map_err(|e| format!("the session's tip_curve: {e}"))?,
        ),
    };
    let vessels = match &config["vessels"] {
        serde_json::Value::Null => None,
        spec => Some(
            estimators::vessels::VesselTree::from_json("the session's vessels", &spec.to_string())
                .map_err(|e| e.to_string())?,
        ),
    };
    let args = EstimateArgs {
        method,
        catheter,
        friction: config["friction_mu"].as_f64().unwrap_or(0.0),
        pool_port: false,
        port: Default::default(),
        tip_curve,
        input: String::new(),
        run: None,
        vessels: None,
        no_vessels: false,
        vessels_as_registered: false,
    };
    Ok((args, vessels))
}

fn mae(pairs: impl Iterator<Item = (f64, f64)>) -> Option<f64> {
    let (sum, n) = pairs.fold((0.0, 0usize), |(s, n), (a, b)| (s + (a - b).abs(), n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// Re-analyses one session, or says why not.
fn reanalyze(path: &Path, id: i64, args: &ReanalyzeArgs, bar: &Progress) -> Outcome {
    let run = || -> Result<Outcome, String> {
        let mut store = Store::open(path).map_err(|e| e.to_string())?;
        let detail = store
            .session(id)
            .map_err(|e| e.to_string())?
            .ok_or(format!("no session {id}"))?;
        if detail.info.state == "recording" {
            return Err(format!("session {id} is recording: stop it first"));
        }
        let (estimate_args, vessels) =
            recorded_setup(&detail.config, args.method, args.catheter.as_deref())?;
        let method = args.method.as_str();
        if !args.redo {
            if let Some(found) = store
                .analysis(id, method, &estimate_args.catheter)
                .map_err(|e| e.to_string())?
            {
                bar.inc(detail.info.frames);
                let mut outcome = Outcome::new(id, "skipped");
                outcome.analysis = Some(found);
                return Ok(outcome);
            }
        }
        let rows = store.frames(id).map_err(|e| e.to_string())?;
        let mut estimator =
            FrameEstimator::with_vessels(&estimate_args, vessels).map_err(|e| e.to_string())?;
        let mut frames = Vec::with_capacity(rows.len());
        let mut invalid = 0;
        for row in &rows {
            let points_mm: Vec<[f64; 3]> = serde_json::from_str(&row.points_mm)
                .map_err(|e| format!("session {id}, frame at {} s: points: {e}", row.t_s))?;
            let line = estimator.frame(&devices::input::Frame {
                t_s: row.frame_t_s,
                points_mm,
                inserted_length_mm: row.inserted_length_mm,
                tip_moment_nmm: None,
            });
            let own = line.estimate_n();
            invalid += usize::from(own.is_none());
            let (rendered_n, sigma_n) = line.rendered_n().unwrap_or((0.0, 0.0));
            frames.push(AnalysisFrame {
                t_s: row.t_s,
                estimate: serde_json::to_string(&line).map_err(|e| e.to_string())?,
                frame_insertion_force_n: own.map(|o| o.0),
                rendered_insertion_force_n: rendered_n,
                rendered_uncertainty_n: sigma_n,
                rendered_state: line.rendered_state().to_string(),
            });
            bar.inc(1);
        }
        let reference = |k: usize| rows[k].reference_insertion_force_n;
        let rendered_mae_n = mae((0..rows.len())
            .filter_map(|k| Some((frames[k].rendered_insertion_force_n, reference(k)?))));
        let recorded_mae_n = mae((0..rows.len())
            .filter_map(|k| Some((rows[k].rendered_insertion_force_n, reference(k)?))));
        let saved = store
            .save_analysis(id, method, &estimate_args.catheter, &frames)
            .map_err(|e| e.to_string())?;
        let mut outcome = Outcome::new(id, "analysed");
        outcome.analysis = Some(saved);
        outcome.invalid = Some(invalid);
        outcome.rendered_mae_n = rendered_mae_n;
        outcome.recorded_mae_n = recorded_mae_n;
        Ok(outcome)
    };
    run().unwrap_or_else(|error| {
        let mut outcome = Outcome::new(id, "failed");
        outcome.error = Some(error);
        outcome
    })
}

pub fn run(args: ReanalyzeArgs) -> crate::error::Result<()> {
    let path = super::token::store_path(args.store.clone())?;
    if !path.is_file() {
        return Err(format!(
            "{}: no session store there (give --store FILE)",
            path.display()
        )
        .into());
    }
    let store = Store::open(&path).map_err(|e| e.to_string())?;
    let listed = store.sessions().map_err(|e| e.to_string())?;
    let ids: Vec<i64> = if args.all {
        listed
            .iter()
            .filter(|s| s.state != "recording")
            .map(|s| s.id)
            .collect()
    } else {
        args.sessions.clone()
    };
    drop(store);
    let frames: u64 = listed
        .iter()
        .filter(|s| ids.contains(&s.id))
        .map(|s| s.frames)
        .sum();
    let bar = Progress::new("reanalyze", frames, "frames");
    let mut outcomes: Vec<Outcome> = ids
        .par_iter()
        .map(|&id| reanalyze(&path, id, &args, &bar))
        .collect();
    bar.finish();
    outcomes.sort_by_key(|o| o.session);
    let n = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    if args.json {
        for o in &outcomes {
            println!("{}", serde_json::to_string(o).expect("serialisable"));
        }
    } else {
        println!(
            "session  result    analysis  frames  refused  rendered MAE (N)  recorded MAE (N)"
        );
        for o in &outcomes {
            let a = o.analysis.as_ref();
            println!(
                "{:>7}  {:<8}  {:>8}  {:>6}  {:>7}  {:>16}  {:>16}{}",
                o.session,
                o.result,
                a.map_or("-".into(), |a| a.id.to_string()),
                a.map_or("-".into(), |a| a.frames.to_string()),
                o.invalid.map_or("-".into(), |i| i.to_string()),
                n(o.rendered_mae_n),
                n(o.recorded_mae_n),
                o.error
                    .as_deref()
                    .map_or(String::new(), |e| format!("  {e}")),
            );
        }
    }
    let failed = outcomes.iter().filter(|o| o.result == "failed").count();
    if failed > 0 {
        return Err(format!(
            "{failed} of {} sessions could not be re-analysed",
            outcomes.len()
        )
        .into());
    }
    Ok(())
}
