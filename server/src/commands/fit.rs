//! `cathsense fit`: frames in, fitted centerlines out, one JSON line per
//! frame (thesis Sec. 4.2.2; models and rules in `estimators::shape`).

use crate::inputs;
use clap::Args;
use estimators::shape::{self, CurveModel, FitOptions, FittedModel, Shape};
use serde::Serialize;

/// Centerline model of `fit`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CurveModelArg {
    /// The single Bezier where it fits to the noise level, else composite.
    Auto,
    /// The published single Bezier of degree <= 10 (thesis Eq. 47-51).
    Bezier,
    /// Composite quintic B-spline with continuous curvature.
    Composite,
}

#[derive(Debug, Args)]
pub struct FitArgs {
    /// Catheter: a built-in id (runway-6fr) or a catheter JSON file; frames
    /// whose inserted length exceeds its length are marked invalid.
    #[arg(
        long,
        default_value = "data/sample-insertion.catheter.json",
        value_name = "ID|FILE"
    )]
    pub catheter: String,

    /// Frames JSON Lines file, or - for standard input (read line by line,
    /// so `fit` works in a live pipe).
    #[arg(long, default_value = "-", value_name = "FILE|-")]
    pub input: String,

    /// Samples per frame, evenly spaced in normalised arc length.
    #[arg(long, default_value_t = 21, value_parser = clap::value_parser!(u32).range(2..=10000), value_name = "N")]
    pub samples: u32,

    /// Centerline model.
    #[arg(long, value_enum, default_value_t = CurveModelArg::Auto)]
    pub model: CurveModelArg,

    /// Per-axis RMS noise of the points, mm (e.g. the stereo calibration's
    /// reprojection RMS); default: estimated from each frame.
    #[arg(long, value_name = "MM")]
    pub noise_mm: Option<f64>,
}

/// One output line for a frame that was fitted.
#[derive(Debug, Serialize)]
struct FitLine {
    t: f64,
    valid: bool,
    /// "bezier" or "composite".
    model: &'static str,
    /// Bezier degree; null for the composite curve.
    degree: Option<usize>,
    /// Control points, mm (Bezier, or the composite B-spline's).
    control_points: Vec<[f64; 3]>,
    /// Arc length of the fitted centerline, mm.
    length: f64,
    /// (length - inserted length) / inserted length, when the frame has one.
    length_error: Option<f64>,
    /// RMS distance of the points from the curve, mm.
    residual_rms: f64,
    /// Per-axis noise used by the fit (given or estimated), mm.
    noise: f64,
    /// The single Bezier did not reach the noise level at any degree <= 10.
    bezier_underfit: bool,
    samples: Vec<SampleLine>,
}

/// The centerline at one normalised arc length.
#[derive(Debug, Serialize)]
struct SampleLine {
    s: f64,
    /// mm, world frame.
    position: [f64; 3],
    /// Unit tangent d1.
    tangent: [f64; 3],
    /// 1/mm.
    curvature: f64,
    /// Curvature component along d2 of the rotation-minimising frame, 1/mm.
    kappa_g: f64,
    /// Curvature component along d3, 1/mm.
    kappa_n: f64,
}

/// A frame that could not be fitted.
#[derive(Debug, Serialize)]
struct InvalidLine {
    t: f64,
    valid: bool,
    reason: String,
}

fn round(x: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (x * scale).round() / scale
}

fn triple(v: &nalgebra::Vector3<f64>, decimals: i32) -> [f64; 3] {
    [
        round(v.x, decimals),
        round(v.y, decimals),
        round(v.z, decimals),
    ]
}

fn fit_line(t: f64, shape: &Shape, inserted_length_mm: Option<f64>, samples: usize) -> FitLine {
    let (model, degree, control) = match &shape.report.model {
        FittedModel::Bezier {
            degree,
            control_points_mm,
        } => ("bezier", Some(*degree), control_points_mm),
        FittedModel::Composite {
            control_points_mm, ..
        } => ("composite", None, control_points_mm),
    };
    let length = shape.length_mm();
    FitLine {
        t,
        valid: true,
        model,
        degree,
        control_points: control.iter().map(|p| triple(p, 6)).collect(),
        length: round(length, 6),
        length_error: inserted_length_mm
            .filter(|l| *l > 0.0)
            .map(|l| round((length - l) / l, 8)),
        residual_rms: round(shape.report.residual_rms_mm, 6),
        noise: round(shape.report.noise_estimate_mm, 6),
        bezier_underfit: shape.report.bezier_underfit,
        samples: shape
            .samples(samples)
            .iter()
            .map(|x| SampleLine {
                s: round(x.s, 9),
                position: triple(&x.position_mm, 6),
                tangent: triple(&x.frame.d1, 9),
                curvature: round(x.curvature_per_mm, 9),
                kappa_g: round(x.kappa_g_per_mm, 9),
                kappa_n: round(x.kappa_n_per_mm, 9),
            })
            .collect(),
    }
}

/// Runs `cathsense fit`.
/// One output line: a fitted frame or the reason it could not be fitted.
#[derive(Debug, Serialize)]
#[serde(untagged)]
enum OutputLine {
    Fitted(Box<FitLine>),
    Invalid(InvalidLine),
}

pub fn run(args: FitArgs) -> crate::error::Result<()> {
    let catheter = inputs::load_catheter(&args.catheter)?;
    let model = match args.model {
        CurveModelArg::Auto => CurveModel::Auto,
        CurveModelArg::Bezier => CurveModel::Bezier,
        CurveModelArg::Composite => CurveModel::Composite,
    };
    let mut previous_degree = None;
    inputs::stream_frames(&args.input, |frame| {
        let invalid = |reason: String| {
            OutputLine::Invalid(InvalidLine {
                t: frame.t_s,
                valid: false,
                reason,
            })
        };
        if let Some(length) = frame.inserted_length_mm.filter(|l| *l > catheter.length_mm) {
            return invalid(format!(
                "inserted length {length} mm exceeds the catheter's {} mm ({})",
                catheter.length_mm, catheter.id
            ));
        }
        let options = FitOptions {
            model,
            inserted_length_mm: frame.inserted_length_mm,
            previous_degree,
            noise_mm: args.noise_mm,
            min_bend_radius_mm: Some(catheter.outer_diameter_mm),
            ..FitOptions::default()
        };
        match shape::fit(&frame.points_mm, &options) {
            Ok(shape) => {
                previous_degree = shape.bezier_degree().or(previous_degree);
                OutputLine::Fitted(Box::new(fit_line(
                    frame.t_s,
                    &shape,
                    frame.inserted_length_mm,
                    args.samples as usize,
                )))
            }
            Err(e) => invalid(e.to_string()),
        }
    })
}
