//! `cathsense metrics`: a force series' procedure metrics (raw and MA10,
//! against a reference when given), and `metrics compare`: the same across
//! repetitions, each metric's mean and SD for estimate and reference and
//! the Wilcoxon signed-rank test between them (`estimators::metrics`).

use crate::error::{Error, Result};
use clap::{Args, Subcommand, ValueEnum};
use estimators::metrics::{
    self, mean_sd, wilcoxon::signed_rank, ForceMetrics, Series, SeriesReport, DEFAULT_MAX_GAP_S,
};
use serde_json::{json, Map, Value};
use std::io::BufRead;

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct MetricsArgs {
    #[command(subcommand)]
    pub command: Option<MetricsCommand>,
    /// The force series: JSON Lines with `t` (s) and `--field` (N), as
    /// `estimate` writes (lines with "valid": false are skipped and
    /// counted); `-` reads standard input.
    #[arg(long, value_name = "FILE")]
    pub input: Option<String>,
    /// A reference series (a `simulate` run's reference.jsonl or
    /// truth.jsonl, or any JSON Lines with `t`), aligned by timestamp.
    #[arg(long, value_name = "FILE")]
    pub reference: Option<String>,
    #[command(flatten)]
    pub series: SeriesArgs,
}

/// How series are read and aligned (shared by both forms).
#[derive(Debug, Args, Clone)]
pub struct SeriesArgs {
    /// The field of the input's lines, N.
    #[arg(long, default_value = "insertion_force", value_name = "FIELD")]
    pub field: String,
    /// The field of the reference's lines, N (default: `--field` where a
    /// line has it, else `force_magnitude`, the force sensor's).
    #[arg(long, value_name = "FIELD")]
    pub reference_field: Option<String>,
    /// Largest gap, s, across which the reference is interpolated to an
    /// input sample's time; samples in larger gaps or outside its span are
    /// left unaligned (and counted).
    #[arg(long, default_value_t = DEFAULT_MAX_GAP_S, value_name = "S")]
    pub max_gap: f64,
    /// json (one object) or table (for reading).
    #[arg(long, value_enum, default_value = "json")]
    pub format: Format,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Json,
    Table,
}

#[derive(Debug, Subcommand)]
pub enum MetricsCommand {
    /// Metrics across repetitions: estimate i against reference i.
    Compare {
        /// The repetitions' estimate series.
        #[arg(long, num_args = 1.., required = true, value_name = "FILE")]
        estimate: Vec<String>,
        /// Their reference series, in the same order.
        #[arg(long, num_args = 1.., required = true, value_name = "FILE")]
        reference: Vec<String>,
        #[command(flatten)]
        series: SeriesArgs,
    },
}

/// Each metric's name and unit, printed beside it.
const UNITS: [(&str, &str); 6] = ForceMetrics::UNITS;

pub fn run(args: MetricsArgs) -> Result<()> {
    if let Some(MetricsCommand::Compare {
        estimate,
        reference,
        series,
    }) = args.command
    {
        check_gap(&series)?;
        let out = compare(&estimate, &reference, &series)?;
        match series.format {
            Format::Json => println!("{}", Value::Object(out)),
            Format::Table => print_compare_table(&out),
        }
        return Ok(());
    }
    let Some(input) = args.input else {
        return Err("metrics: give --input FILE (or `metrics compare`)".into());
    };
    check_gap(&args.series)?;
    let (series, skipped) = read_series(&input, &args.series.field, None)?;
    let reference = match &args.reference {
        Some(path) => {
            Some(read_series(path, &args.series.field, Some(&args.series.reference_field))?.0)
        }
        None => None,
    };
    let report = metrics::report(&series, reference.as_ref(), args.series.max_gap);
    let mut out = report_json(&report);
    out.insert("field".into(), json!(args.series.field));
    out.insert("samples".into(), json!(series.len()));
    out.insert("skipped_invalid".into(), json!(skipped));
    out.insert("units".into(), units());
    match args.series.format {
        Format::Json => println!("{}", Value::Object(out)),
        Format::Table => print_table(&report, series.len(), skipped),
    }
    Ok(())
}

fn check_gap(args: &SeriesArgs) -> Result<()> {
    if !(args.max_gap.is_finite() && args.max_gap > 0.0) {
        return Err(format!(
            "--max-gap must be a positive time in s, got {}",
            args.max_gap
        )
        .into());
    }
    Ok(())
}

/// Each metric's unit, as the JSON outputs list it.
pub(crate) fn units() -> Value {
    Value::Object(
        UNITS
            .iter()
            .map(|(k, u)| (k.to_string(), json!(u)))
            .collect(),
    )
}

fn report_json(report: &SeriesReport) -> Map<String, Value> {
    match serde_json::to_value(report) {
        Ok(Value::Object(map)) => map,
        _ => Map::new(),
    }
}

fn print_table(report: &SeriesReport, samples: usize, skipped: usize) {
    let cell = |v: Option<f64>, unit: &str| match v {
        Some(v) if unit == "count" => format!("{v:.0}"),
        Some(v) => format!("{v:.4}"),
        None => "-".into(),
    };
    let values = |m: &ForceMetrics| UNITS.map(|(name, _)| m.value(name));
    println!("{samples} samples ({skipped} invalid lines skipped)");
    if let Some(a) = report.alignment {
        println!(
            "aligned with the reference: {} samples, {} outside it, largest offset {:.4} s",
            a.matched, a.unmatched, a.max_offset_s
        );
    }
    println!("{:<8} {:>12} {:>12}  unit", "metric", "raw", "MA10");
    for ((name, unit), (raw, ma10)) in UNITS
        .iter()
        .zip(values(&report.raw).into_iter().zip(values(&report.ma10)))
    {
        println!(
            "{name:<8} {:>12} {:>12}  {unit}",
            cell(raw, unit),
            cell(ma10, unit)
        );
    }
}

/// Reads `field` (or, for a reference, its field as [`SeriesArgs`] says)
/// and `t` of every line; returns the series and the invalid lines
/// skipped. Errors name the file, line and field.
fn read_series(
    path: &str,
    field: &str,
    reference_field: Option<&Option<String>>,
) -> Result<(Series, usize)> {
    let (name, reader) = crate::inputs::open_input(path)?;
    let (mut t_s, mut force_n, mut lines) = (Vec::new(), Vec::new(), Vec::new());
    let mut skipped = 0;
    for (i, line) in reader.lines().enumerate() {
        let at = format!("{name}:{}", i + 1);
        let line = line.map_err(|e| Error::file(&at, "read", e))?;
        if line.trim().is_empty() {
            continue;
        }
        let value: Value =
            serde_json::from_str(&line).map_err(|e| format!("{at}: not a JSON object: {e}"))?;
        let Some(object) = value.as_object() else {
            return Err(format!("{at}: not a JSON object").into());
        };
        if object.get("valid") == Some(&Value::Bool(false)) {
            skipped += 1;
            continue;
        }
        let key = match reference_field {
            Some(Some(explicit)) => explicit.as_str(),
            Some(None) if !object.contains_key(field) => "force_magnitude",
            _ => field,
        };
        let number = |key: &str| -> Result<f64> {
            match object.get(key) {
                Some(v) => v
                    .as_f64()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| format!("{at}: field `{key}`: not a finite number: {v}").into()),
                None => Err(format!("{at}: field `{key}`: missing").into()),
            }
        };
        t_s.push(number("t")?);
        force_n.push(number(key)?);
        lines.push(i + 1);
    }
    let series = Series::new(t_s, force_n).map_err(|e| match e {
        metrics::MetricsError::TimeOrder { index, t_s } => format!(
            "{name}:{}: field `t`: {t_s} s is not after the previous line's",
            lines[index]
        ),
        metrics::MetricsError::Empty => format!("{name}: no samples"),
        other => format!("{name}: {other}"),
    })?;
    Ok((series, skipped))
}

/// Each metric across the repetitions: the estimate's and the reference's
/// mean and SD, and the Wilcoxon test between them (the reference has no
/// MAE or minimum detectable force: those are the estimate's alone).
fn compare(
    estimates: &[String],
    references: &[String],
    args: &SeriesArgs,
) -> Result<Map<String, Value>> {
    if estimates.len() != references.len() {
        return Err(metrics::MetricsError::Unpaired {
            estimates: estimates.len(),
            references: references.len(),
        }
        .to_string()
        .into());
    }
    let mut raw = Vec::new();
    let mut averaged = Vec::new();
    let mut reference_metrics = Vec::new();
    for (e, r) in estimates.iter().zip(references) {
        let (estimate, _) = read_series(e, &args.field, None)?;
        let (reference, _) = read_series(r, &args.field, Some(&args.reference_field))?;
        let report = metrics::report(&estimate, Some(&reference), args.max_gap);
        raw.push(report.raw);
        averaged.push(report.ma10);
        reference_metrics.push(metrics::metrics(&reference, None, args.max_gap));
    }
    let table = |estimate: &[ForceMetrics]| {
        let mut out = Map::new();
        for (name, _) in UNITS {
            let get = |m: &ForceMetrics| m.value(name);
            let e: Vec<f64> = estimate.iter().filter_map(get).collect();
            let summary = |v: &[f64]| {
                if v.is_empty() {
                    Value::Null
                } else {
                    let (mean, sd) = mean_sd(v);
                    json!({"mean": mean, "sd": sd, "n": v.len()})
                }
            };
            let mut entry = Map::new();
            entry.insert("estimate".into(), summary(&e));
            if !matches!(name, "f_min" | "mae") {
                let r: Vec<f64> = reference_metrics.iter().filter_map(get).collect();
                entry.insert("reference".into(), summary(&r));
                let test = signed_rank(&e, &r);
                entry.insert(
                    "wilcoxon".into(),
                    json!({"statistic": test.statistic, "p": test.p, "n": test.n, "method": test.method}),
                );
            }
            out.insert(name.into(), Value::Object(entry));
        }
        out
    };
    let mut out = table(&raw);
    out.insert("ma10".into(), Value::Object(table(&averaged)));
    out.insert("repetitions".into(), json!(estimates.len()));
    out.insert("units".into(), units());
    Ok(out)
}

fn print_compare_table(out: &Map<String, Value>) {
    println!(
        "{} repetitions; mean (SD) of each metric; Wilcoxon signed-rank, two-sided",
        out["repetitions"]
    );
    println!(
        "{:<6} {:<8} {:>20} {:>20} {:>10} {:>8}  unit",
        "series", "metric", "estimate", "reference", "W", "p"
    );
    let f = |v: &Value| match (v.get("mean"), v.get("sd")) {
        (Some(m), Some(s)) => format!(
            "{:.4} ({:.4})",
            m.as_f64().unwrap_or(f64::NAN),
            s.as_f64().unwrap_or(f64::NAN)
        ),
        _ => "-".into(),
    };
    for (series, map) in [
        ("raw", out),
        ("MA10", out["ma10"].as_object().unwrap_or(out)),
    ] {
        for (name, unit) in UNITS {
            let entry = &map[name];
            let (w, p) = match entry.get("wilcoxon") {
                Some(t) => (
                    format!("{}", t["statistic"]),
                    format!("{:.4}", t["p"].as_f64().unwrap_or(f64::NAN)),
                ),
                None => ("-".into(), "-".into()),
            };
            println!(
                "{series:<6} {name:<8} {:>20} {:>20} {w:>10} {p:>8}  {unit}",
                f(&entry["estimate"]),
                entry.get("reference").map_or("-".into(), f)
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &std::path::Path, name: &str, text: &str) -> String {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path.display().to_string()
    }

    /// An estimate file with an invalid line, against a reference in the
    /// sensor's field: the invalid line is skipped, the rest aligned.
    #[test]
    fn an_estimate_file_reads_against_a_sensor_reference() {
        let dir = tempfile::tempdir().unwrap();
        let input = write(
            dir.path(),
            "e.jsonl",
            "{\"t\":0.0,\"insertion_force\":0.5}\n{\"t\":0.1,\"valid\":false,\"reason\":\"x\"}\n{\"t\":0.2,\"insertion_force\":0.7}\n",
        );
        let reference = write(
            dir.path(),
            "r.jsonl",
            "{\"t\":0.0,\"force_magnitude\":0.4}\n{\"t\":0.2,\"force_magnitude\":0.6}\n",
        );
        let args = SeriesArgs {
            field: "insertion_force".into(),
            reference_field: None,
            max_gap: DEFAULT_MAX_GAP_S,
            format: Format::Json,
        };
        let (series, skipped) = read_series(&input, &args.field, None).unwrap();
        assert_eq!((series.len(), skipped), (2, 1));
        let (reference, _) = read_series(&reference, &args.field, Some(&None)).unwrap();
        let report = metrics::report(&series, Some(&reference), 0.25);
        assert!((report.raw.mae.unwrap() - 0.1).abs() < 1e-12);
        assert!((report.raw.fit - 0.12).abs() < 1e-12);
    }

    /// Three repetitions whose estimate reads 0.1 N above the reference
    /// throughout: every mean lies above, W = 0, the exact p of three pairs
    /// 0.25; the MAE is the estimate's alone.
    #[test]
    fn compare_tests_each_metric_across_repetitions() {
        let dir = tempfile::tempdir().unwrap();
        let (mut estimates, mut references) = (Vec::new(), Vec::new());
        for rep in 0..3 {
            let (mut e, mut r) = (String::new(), String::new());
            for k in 0..50 {
                let f = 0.3 + 0.01 * k as f64 + 0.05 * rep as f64;
                e += &format!(
                    "{{\"t\":{},\"insertion_force\":{}}}\n",
                    k as f64 * 0.1,
                    f + 0.1
                );
                r += &format!("{{\"t\":{},\"force_magnitude\":{}}}\n", k as f64 * 0.1, f);
            }
            estimates.push(write(dir.path(), &format!("e{rep}.jsonl"), &e));
            references.push(write(dir.path(), &format!("r{rep}.jsonl"), &r));
        }
        let args = SeriesArgs {
            field: "insertion_force".into(),
            reference_field: None,
            max_gap: DEFAULT_MAX_GAP_S,
            format: Format::Json,
        };
        let out = compare(&estimates, &references, &args).unwrap();
        assert_eq!(out["repetitions"], 3);
        let mean = &out["mean"];
        assert!(
            mean["estimate"]["mean"].as_f64().unwrap()
                > mean["reference"]["mean"].as_f64().unwrap()
        );
        assert_eq!(mean["wilcoxon"]["statistic"], 0.0);
        assert!((mean["wilcoxon"]["p"].as_f64().unwrap() - 0.25).abs() < 1e-12);
        assert!((out["mae"]["estimate"]["mean"].as_f64().unwrap() - 0.1).abs() < 1e-9);
        assert!(out["mae"].get("wilcoxon").is_none());
        assert!(out["ma10"]["fit"]["wilcoxon"]["p"].is_number());
        let unpaired = compare(&estimates[..2], &references, &args).unwrap_err();
        assert!(
            unpaired
                .to_string()
                .contains("2 estimate series for 3 reference"),
            "{unpaired}"
        );
    }

    /// A bad line is named with its number and field.
    #[test]
    fn bad_lines_are_named_by_line_and_field() {
        let dir = tempfile::tempdir().unwrap();
        for (text, expected) in [
            (
                "{\"t\":0.0,\"insertion_force\":0.5}\n{\"t\":0.1}\n",
                "e.jsonl:2: field `insertion_force`: missing",
            ),
            (
                "{\"t\":0.0,\"insertion_force\":\"a\"}\n",
                "e.jsonl:1: field `insertion_force`: not a finite number",
            ),
            (
                "{\"t\":0.5,\"insertion_force\":0.5}\n{\"t\":0.5,\"insertion_force\":0.5}\n",
                "e.jsonl:2: field `t`",
            ),
            ("[1]\n", "e.jsonl:1: not a JSON object"),
            ("", "no samples"),
        ] {
            let input = write(dir.path(), "e.jsonl", text);
            let error = read_series(&input, "insertion_force", None)
                .unwrap_err()
                .to_string();
            assert!(error.contains(expected), "{error} lacks {expected}");
        }
    }
}
