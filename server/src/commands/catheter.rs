//! `cathsense catheter identify|list`: EI from a bench test into the
//! catheter library (`estimators::stiffness`), and what the library holds.

use crate::inputs::{catheter_library_dir, is_library_id, library_ids, load_catheter};
use clap::{Args, Subcommand};
use estimators::stiffness::{fit_slope, identify, BendingTest};
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct CatheterArgs {
    #[command(subcommand)]
    pub command: CatheterCommand,
}

#[derive(Debug, Subcommand)]
pub enum CatheterCommand {
    /// EI from force-displacement records (CSV with a header naming
    /// `displacement_mm` and `force_n`; `#` comments), one file per sample:
    /// the slope by least squares within small-deflection theory, EI =
    /// k L^3 / 48 (three-point) or k L^3 / 3 (cantilever), its relative
    /// uncertainty from the slope (or the samples' scatter) and the span.
    /// Prints one JSON object; `--save ID` writes the catheter (geometry of
    /// `--geometry`, E = EI / I) into the library as ID.json.
    Identify {
        /// three-point or cantilever.
        #[arg(long, default_value = "three-point", value_name = "TEST", value_parser = BendingTest::parse)]
        test: BendingTest,
        /// Support span (three-point) or free length (cantilever), mm.
        #[arg(long, value_name = "MM", allow_negative_numbers = true)]
        span: f64,
        /// 1-sigma uncertainty of the span, mm.
        #[arg(long, default_value_t = 0.5, value_name = "MM")]
        span_sigma: f64,
        /// Force-displacement CSV of one sample; repeat for several.
        #[arg(long, value_name = "FILE", required = true)]
        input: Vec<PathBuf>,
        /// The catheter whose geometry the measured EI completes.
        #[arg(long, default_value = "runway-6fr", value_name = "ID|FILE")]
        geometry: String,
        /// Save the identified catheter into the library under this id.
        #[arg(long, value_name = "ID")]
        save: Option<String>,
        /// The library folder (default: $CATHSENSE_CATHETERS, else
        /// $XDG_DATA_HOME/cathsense/catheters, else
        /// ~/.local/share/cathsense/catheters).
        #[arg(long, value_name = "DIR")]
        library: Option<PathBuf>,
    },
    /// The built-in catheters and the library's, one JSON line each (id,
    /// EI, its uncertainty, where it comes from).
    List {
        #[arg(long, value_name = "DIR")]
        library: Option<PathBuf>,
    },
}

pub fn run(args: CatheterArgs) -> crate::error::Result<()> {
    match args.command {
        CatheterCommand::Identify {
            test,
            span,
            span_sigma,
            input,
            geometry,
            save,
            library,
        } => {
            if !(span.is_finite() && span > 0.0) {
                return Err(format!("--span must be a length in mm (> 0), got {span}").into());
            }
            if !(span_sigma.is_finite() && span_sigma >= 0.0) {
                return Err(format!(
                    "--span-sigma must be a length in mm (>= 0), got {span_sigma}"
                )
                .into());
            }
            if let Some(id) = &save {
                if !is_library_id(id) {
                    return Err(format!(
                        "--save: `{id}` is not a library id (letters, digits, -, _, .)"
                    )
                    .into());
                }
            }
            let base = load_catheter(&geometry).map_err(|e| format!("--geometry: {e}"))?;
            let mut samples = Vec::new();
            for path in &input {
                let points = read_force_displacement(path)?;
                let fit = fit_slope(test, span, &points)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                samples.push(fit);
            }
            let identified = identify(test, span, span_sigma, samples)?;
            let id = save
                .clone()
                .unwrap_or_else(|| format!("{}-measured", base.id));
            let catheter = base
                .with_measured_stiffness(&id, identified.ei_nmm2, identified.ei_rel_uncertainty)
                .map_err(|e| e.to_string())?;
            let mut out = serde_json::to_value(&identified).map_err(|e| e.to_string())?;
            out["youngs_modulus_mpa"] = serde_json::json!(catheter.youngs_modulus_mpa);
            out["catheter"] =
                serde_json::from_str(&catheter.to_file_json()).map_err(|e| e.to_string())?;
            if let Some(id) = &save {
                let path = crate::inputs::save_to_library(&library_dir(library)?, id, &catheter)?;
                out["saved"] = serde_json::json!(path.display().to_string());
                eprintln!(
                    "saved `{id}` (EI {:.1} N*mm^2 +- {:.1} %) to {}",
                    identified.ei_nmm2,
                    100.0 * identified.ei_rel_uncertainty,
                    path.display()
                );
            }
            println!("{out}");
            Ok(())
        }
        CatheterCommand::List { library } => {
            let dir = library_dir(library).ok();
            let mut lines = Vec::new();
            for id in estimators::catheter::builtin_ids() {
                let c = estimators::catheter::Catheter::builtin(id).map_err(|e| e.to_string())?;
                lines.push((c, "built-in".to_string()));
            }
            for id in library_ids(dir.as_deref()) {
                let path = dir
                    .as_deref()
                    .unwrap_or(Path::new("."))
                    .join(format!("{id}.json"));
                let text = std::fs::read_to_string(&path)
                    .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
                let c = estimators::catheter::Catheter::from_json(&id, &text)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                lines.push((c, path.display().to_string()));
            }
            for (c, source) in lines {
                println!(
                    "{}",
                    serde_json::json!({
                        "id": c.id,
                        "ei_nmm2": c.bending_stiffness_nmm2(),
                        "ei_rel_uncertainty": c.stiffness_rel_uncertainty,
                        "length_mm": c.length_mm,
                        "outer_diameter_mm": c.outer_diameter_mm,
                        "source": source,
                    })
                );
            }
            Ok(())
        }
    }
}

fn library_dir(flag: Option<PathBuf>) -> Result<PathBuf, String> {
    flag.or_else(catheter_library_dir).ok_or_else(|| {
        "no catheter library: give --library DIR or set CATHSENSE_CATHETERS".to_string()
    })
}

/// (displacement mm, force N) rows of a CSV whose header names
/// `displacement_mm` and `force_n` (or `displacement`, `force`); commas,
/// semicolons or whitespace separate; `#` starts a comment.
pub fn read_force_displacement(path: &Path) -> Result<Vec<(f64, f64)>, String> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: cannot read: {e}"))?;
    parse_force_displacement(&name, &text)
}

pub fn parse_force_displacement(name: &str, text: &str) -> Result<Vec<(f64, f64)>, String> {
    let split = |line: &str| -> Vec<String> {
        line.split(|c: char| c == ',' || c == ';' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .map(str::to_string)
            .collect()
    };
    let mut columns: Option<(usize, usize)> = None;
    let mut points = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line_no = k + 1;
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields = split(line);
        let Some((d, f)) = columns else {
            let find = |names: &[&str]| {
                fields
                    .iter()
                    .position(|h| names.contains(&h.to_ascii_lowercase().as_str()))
            };
            let d = find(&["displacement_mm", "displacement"]);
            let f = find(&["force_n", "force"]);
            match (d, f) {
                (Some(d), Some(f)) => columns = Some((d, f)),
                _ => {
                    return Err(format!(
                        "{name}:{line_no}: the header must name `displacement_mm` and `force_n`, got `{line}`"
                    ))
                }
            }
            continue;
        };
        let value = |index: usize, column: &str| -> Result<f64, String> {
            let text = fields
                .get(index)
                .ok_or_else(|| format!("{name}:{line_no}: column `{column}` is missing"))?;
            text.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    format!("{name}:{line_no}: column `{column}`: `{text}` is not a number")
                })
        };
        points.push((value(d, "displacement_mm")?, value(f, "force_n")?));
    }
    if columns.is_none() {
        return Err(format!("{name}: empty (no header line)"));
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_rows_parse_and_errors_name_the_line_and_column() {
        let text = "# ElectroForce export\ntime_s,displacement_mm,force_n\n0,0.0,0.001\n1,0.5;0.035\n2 1.0 0.068\n";
        assert_eq!(
            parse_force_displacement("f", text).unwrap(),
            vec![(0.0, 0.001), (0.5, 0.035), (1.0, 0.068)]
        );
        let e = parse_force_displacement("f", "displacement_mm,force_n\n0.5,abc\n").unwrap_err();
        assert!(
            e.contains("f:2") && e.contains("force_n") && e.contains("abc"),
            "{e}"
        );
        let e = parse_force_displacement("f", "d,f\n").unwrap_err();
        assert!(e.contains("f:1") && e.contains("displacement_mm"), "{e}");
        let e = parse_force_displacement("f", "displacement_mm,force_n\n0.5\n").unwrap_err();
        assert!(e.contains("missing"), "{e}");
        assert!(parse_force_displacement("f", "").is_err());
    }
}
