//! `cathsense report`: one procedure as a page a lab keeps, `index.html`
//! with everything inline: the procedure metrics laid out as the thesis's
//! Table 4.4 (raw estimate, its MA10, the reference), the force over time
//! (estimate, MA10, the force rendered in the hand, the reference) and the
//! force / force-rate phase portrait of the rendered force against what
//! TorMag can render (its force range and its ramps). Plots are SVG drawn
//! with plotters; every number carries its unit.

use super::estimate::{EstimateArgs, FrameEstimator, Method};
use crate::plots::{self, Line};
use crate::store::Store;
use clap::Args;
use estimators::metrics::{self, ForceMetrics, Series, SeriesReport, DEFAULT_MAX_GAP_S};
use plotters::style::RGBColor;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A recorded session (with --store).
    #[arg(
        long,
        value_name = "ID",
        required_unless_present = "run",
        conflicts_with = "run"
    )]
    pub session: Option<i64>,
    /// The session store (default: as `serve`'s).
    #[arg(long, value_name = "FILE")]
    pub store: Option<PathBuf>,
    /// A `cathsense simulate` run, estimated as `estimate --run` does, its
    /// reference sensor (DIR/reference.jsonl) as the reference.
    #[arg(long, value_name = "DIR")]
    pub run: Option<PathBuf>,
    /// The estimator for --run.
    #[arg(long, value_enum, default_value_t = Method::Balance, value_name = "METHOD")]
    pub method: Method,
    /// Where to write index.html (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// The series a report shows, N over s.
struct Procedure {
    title: String,
    source: String,
    /// Each frame's own estimate.
    estimate: Series,
    /// What the hand felt (the safe output).
    rendered: Series,
    reference: Option<Series>,
}

fn series(pairs: impl Iterator<Item = (f64, f64)>, what: &str) -> Result<Series, String> {
    let (t, f): (Vec<f64>, Vec<f64>) = pairs.unzip();
    Series::new(t, f).map_err(|e| format!("{what}: {e}"))
}

fn from_session(args: &ReportArgs, id: i64) -> Result<Procedure, String> {
    let path = super::token::store_path(args.store.clone()).map_err(|e| e.to_string())?;
    let store = Store::open(&path).map_err(|e| e.to_string())?;
    let detail = store
        .session(id)
        .map_err(|e| e.to_string())?
        .ok_or(format!("no session {id} in {}", path.display()))?;
    let rows = store.frames(id).map_err(|e| e.to_string())?;
    let reference: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|r| Some((r.t_s, r.reference_insertion_force_n?)))
        .collect();
    Ok(Procedure {
        title: format!("Session {id}: {}", detail.info.name),
        source: format!(
            "recorded by cathsense {} ({}, {}, {} frames, {})",
            detail.software_version,
            detail.config["source"].as_str().unwrap_or("unknown source"),
            detail.config["estimator"]
                .as_str()
                .unwrap_or("unknown estimator"),
            detail.info.frames,
            detail.info.state
        ),
        estimate: series(
            rows.iter()
                .filter_map(|r| Some((r.t_s, r.frame_insertion_force_n?))),
            "the frames' estimates",
        )?,
        rendered: series(
            rows.iter().map(|r| (r.t_s, r.rendered_insertion_force_n)),
            "the rendered force",
        )?,
        reference: (!reference.is_empty())
            .then(|| series(reference.into_iter(), "the reference"))
            .transpose()?,
    })
}

fn from_run(args: &ReportArgs, dir: &std::path::Path) -> Result<Procedure, String> {
    let estimate_args =
        EstimateArgs::for_run(dir, args.method, false).map_err(|e| e.to_string())?;
    let frames_path = dir.join("frames.jsonl");
    let frames = devices::input::parse_frames(
        &frames_path.display().to_string(),
        &devices::input::read_file(&frames_path).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    let mut estimator = FrameEstimator::new(&estimate_args).map_err(|e| e.to_string())?;
    let bar = crate::progress::Progress::new("report", frames.len() as u64, "frames");
    let (mut own, mut rendered) = (Vec::new(), Vec::new());
    for frame in &frames {
        let line = estimator.frame(frame);
        if let Some((force_n, _)) = line.estimate_n() {
            own.push((frame.t_s, force_n));
        }
        if let Some((force_n, _)) = line.rendered_n() {
            rendered.push((frame.t_s, force_n));
        }
        bar.inc(1);
    }
    bar.finish();
    let reference_path = dir.join("reference.jsonl");
    let reference = match std::fs::read_to_string(&reference_path) {
        Ok(text) => {
            let mut pairs = Vec::new();
            for (k, line) in text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
            {
                let v: serde_json::Value = serde_json::from_str(line)
                    .map_err(|e| format!("{}:{}: {e}", reference_path.display(), k + 1))?;
                match (v["t"].as_f64(), v["force_magnitude"].as_f64()) {
                    (Some(t), Some(f)) => pairs.push((t, f)),
                    _ => {
                        return Err(format!(
                            "{}:{}: needs numbers `t` (s) and `force_magnitude` (N)",
                            reference_path.display(),
                            k + 1
                        ))
                    }
                }
            }
            Some(series(pairs.into_iter(), "the reference")?)
        }
        Err(_) => None,
    };
    Ok(Procedure {
        title: format!("Run {}", dir.display()),
        source: format!(
            "`cathsense simulate` run, estimated by {} as the live pipeline would ({} frames)",
            args.method.as_str(),
            frames.len()
        ),
        estimate: series(own.into_iter(), "the frames' estimates")?,
        rendered: series(rendered.into_iter(), "the rendered force")?,
        reference,
    })
}

/// What TorMag can render: its force range (the MRE-40 curve) and its
/// ramps, N and N/s.
struct Renderable {
    force_n: (f64, f64),
    rate_n_per_s: (f64, f64),
}

fn renderable() -> Renderable {
    let settings = devices::tormag::plugin::HapticSettings::default();
    Renderable {
        force_n: settings.curve.force_range_n(),
        rate_n_per_s: (-settings.ramp_down_n_per_s, settings.ramp_up_n_per_s),
    }
}

/// Force over time: estimate, its MA10, the rendered force and the reference.
fn force_plot(p: &Procedure) -> Result<String, String> {
    let points = |s: &Series| -> Vec<(f64, f64)> {
        s.t_s()
            .iter()
            .copied()
            .zip(s.force_n().iter().copied())
            .collect()
    };
    let estimate = RGBColor(240, 160, 60);
    let line = |label: &str, s: &Series, color, width, faint| Line {
        label: label.to_string(),
        points: points(s),
        color,
        width,
        faint,
    };
    let mut lines = vec![
        line("estimate (raw)", &p.estimate, estimate, 1, true),
        line("estimate (MA10)", &p.estimate.ma10(), estimate, 2, false),
        line(
            "rendered in the hand",
            &p.rendered,
            RGBColor(200, 60, 60),
            1,
            false,
        ),
    ];
    if let Some(reference) = &p.reference {
        lines.push(line(
            "reference sensor",
            reference,
            RGBColor(60, 120, 220),
            2,
            false,
        ));
    }
    plots::force_over_time("Insertion force", &lines, (900, 360))
}

/// The rendered force's rate by central differences, N/s.
fn rates(s: &Series) -> Vec<(f64, f64)> {
    let (t, f) = (s.t_s(), s.force_n());
    (1..t.len().saturating_sub(1))
        .filter(|&k| t[k + 1] > t[k - 1])
        .map(|k| (f[k], (f[k + 1] - f[k - 1]) / (t[k + 1] - t[k - 1])))
        .collect()
}

/// The rendered force against its rate, over TorMag's renderable box; and
/// the share of samples inside it.
fn phase_plot(p: &Procedure, box_: &Renderable) -> Result<(String, f64), String> {
    let points = rates(&p.rendered);
    let inside = points
        .iter()
        .filter(|(f, r)| {
            (box_.force_n.0..=box_.force_n.1).contains(f)
                && (box_.rate_n_per_s.0..=box_.rate_n_per_s.1).contains(r)
        })
        .count() as f64
        / points.len().max(1) as f64;
    let svg = plots::scatter_over_region(
        &plots::Scatter {
            title: "Rendered force: phase portrait",
            x_desc: "force (N)",
            y_desc: "force rate (N/s)",
            points: &points,
            points_label: "rendered force, each frame",
            region: (
                (box_.force_n.0, box_.rate_n_per_s.0),
                (box_.force_n.1, box_.rate_n_per_s.1),
            ),
            region_label: "TorMag renders (force range, ramps)",
        },
        (560, 420),
    )?;
    Ok((svg, inside))
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The metrics as Table 4.4 lays them out: a row per metric, columns raw,
/// MA10 and reference.
fn metrics_table(report: &SeriesReport, reference: Option<&ForceMetrics>) -> String {
    let names = [
        ("mean", "Mean force F<sub>avg</sub>"),
        ("max", "Maximum force F<sub>max</sub>"),
        ("fit", "Force impact over time FIT"),
        ("peaks", "Major peaks N<sub>P</sub> (above 0.1 N)"),
        ("f_min", "Minimum detectable force F<sub>min</sub>"),
        ("mae", "Mean absolute error MAE"),
    ];
    let cell = |m: Option<&ForceMetrics>, name: &str| -> String {
        match m.and_then(|m| m.value(name)) {
            Some(v) if name == "peaks" => format!("{v:.0}"),
            Some(v) => format!("{v:.3}"),
            None => "-".into(),
        }
    };
    let mut html = String::from(
        "<table id=\"metrics\"><thead><tr><th>Metric</th><th>Unit</th><th>Estimate (raw)</th>\
         <th>Estimate (MA10)</th><th>Reference</th></tr></thead><tbody>",
    );
    for (name, label) in names {
        let unit = ForceMetrics::UNITS
            .iter()
            .find(|(n, _)| *n == name)
            .map_or("", |(_, u)| *u);
        html += &format!(
            "<tr><td>{label}</td><td>{unit}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            cell(Some(&report.raw), name),
            cell(Some(&report.ma10), name),
            if matches!(name, "f_min" | "mae") {
                "-".into()
            } else {
                cell(reference, name)
            },
        );
    }
    html + "</tbody></table>"
}

fn page(p: &Procedure) -> Result<String, String> {
    let report = metrics::report(&p.estimate, p.reference.as_ref(), DEFAULT_MAX_GAP_S);
    let reference = p
        .reference
        .as_ref()
        .map(|r| metrics::metrics(r, None, DEFAULT_MAX_GAP_S));
    let rendered = metrics::metrics(&p.rendered, p.reference.as_ref(), DEFAULT_MAX_GAP_S);
    let box_ = renderable();
    let (phase, inside) = phase_plot(p, &box_)?;
    let alignment = report.alignment.map_or("no reference".to_string(), |a| {
        format!(
            "{} of {} estimate samples matched to the reference, at most {:.0} ms from a reference sample",
            a.matched,
            p.estimate.len(),
            1e3 * a.max_offset_s
        )
    });
    Ok(format!(
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>CathSense report: {title}</title>\
         <style>body{{font-family:sans-serif;margin:2rem;max-width:960px;color:#1c2430}}\
         table{{border-collapse:collapse;margin:1rem 0}}td,th{{border:1px solid #c8d0da;padding:0.3rem 0.6rem;text-align:right}}\
         td:first-child,th:first-child{{text-align:left}}.note{{color:#5a6675}}figure{{margin:1.5rem 0}}</style></head><body>\
         <h1>{title}</h1><p class=\"note\">{source}. Written by cathsense {version}.</p>\
         <h2>Procedure metrics</h2>{table}\
         <p class=\"note\">As the thesis's Table 4.4: the frames' own estimates raw and as a 10-sample moving \
         average against the reference sensor ({alignment}). A major peak is a local maximum above 0.1 N \
         that the force rose to and fell from by 0.1 N; F<sub>min</sub> is the smallest estimate within 5 % of \
         the reference. The force rendered in the hand: mean {r_mean:.3} N, maximum {r_max:.3} N, MAE {r_mae} \
         against the reference.</p>\
         <h2>Force over time</h2><figure id=\"force-plot\">{force}</figure>\
         <h2>What the hand felt, against what TorMag renders</h2><figure id=\"phase-plot\">{phase}</figure>\
         <p class=\"note\">TorMag (MRE-40 curve) renders {f_lo:.2}-{f_hi:.2} N, rising at most {up:.1} N/s and \
         falling at most {down:.1} N/s; {inside:.0} % of the rendered samples lie inside.</p>\
         </body></html>\n",
        title = escape(&p.title),
        source = escape(&p.source),
        version = env!("CARGO_PKG_VERSION"),
        table = metrics_table(&report, reference.as_ref()),
        r_mean = rendered.mean,
        r_max = rendered.max,
        r_mae = rendered.mae.map_or("-".into(), |m| format!("{m:.3} N")),
        force = force_plot(p)?,
        f_lo = box_.force_n.0,
        f_hi = box_.force_n.1,
        up = box_.rate_n_per_s.1,
        down = -box_.rate_n_per_s.0,
        inside = 100.0 * inside,
    ))
}

pub fn run(args: ReportArgs) -> crate::error::Result<()> {
    let procedure = match (&args.session, &args.run) {
        (Some(id), _) => from_session(&args, *id)?,
        (None, Some(dir)) => from_run(&args, dir)?,
        (None, None) => return Err("report: give --session ID or --run DIR".into()),
    };
    let html = page(&procedure)?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| format!("{}: cannot create: {e}", args.out.display()))?;
    let path = args.out.join("index.html");
    std::fs::write(&path, html).map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
    println!("{}", path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn procedure() -> Procedure {
        let t: Vec<f64> = (0..300).map(|k| k as f64 / 30.0).collect();
        let truth: Vec<f64> = t.iter().map(|t| 0.6 + 0.4 * (t * 0.8).sin()).collect();
        let estimate: Vec<f64> = truth
            .iter()
            .enumerate()
            .map(|(k, f)| f + 0.03 * ((k * 7 % 11) as f64 - 5.0) / 5.0)
            .collect();
        Procedure {
            title: "a <test>".into(),
            source: "synthetic".into(),
            estimate: Series::new(t.clone(), estimate.clone()).unwrap(),
            rendered: Series::new(t.clone(), estimate).unwrap(),
            reference: Some(Series::new(t, truth).unwrap()),
        }
    }

    #[test]
    fn the_page_has_the_table_both_plots_and_escapes_the_title() {
        let html = page(&procedure()).unwrap();
        assert!(html.contains("CathSense report: a &lt;test&gt;"));
        assert_eq!(html.matches("<svg").count(), 2, "two inline plots");
        assert!(html.contains("<td>Mean absolute error MAE</td><td>N</td>"));
        assert!(html.contains("force rate (N/s)"));
    }

    #[test]
    fn rates_are_central_differences() {
        let s = Series::new(vec![0.0, 1.0, 2.0, 3.0], vec![0.0, 1.0, 4.0, 9.0]).unwrap();
        assert_eq!(rates(&s), vec![(1.0, 2.0), (4.0, 4.0)]);
    }
}
