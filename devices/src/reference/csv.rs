//! A recorded reference force as CSV: a header naming at least `t` (s) and
//! `fx`, `fy`, `fz` (N), optionally `tx`, `ty`, `tz` (N*mm), then one row
//! per sample, times increasing. Errors name the file, line and column.

use nalgebra::Vector3;

#[derive(Debug, Clone, PartialEq)]
pub struct CsvSample {
    pub t_s: f64,
    pub force_n: Vector3<f64>,
    pub torque_nmm: Option<Vector3<f64>>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}:{line}: {problem}")]
pub struct CsvError {
    pub file: String,
    pub line: usize,
    pub problem: String,
}

pub fn parse(file: &str, text: &str) -> Result<Vec<CsvSample>, CsvError> {
    let err = |line: usize, problem: String| CsvError {
        file: file.into(),
        line,
        problem,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
    let (header_no, header) = lines
        .next()
        .ok_or_else(|| err(1, "empty file: expected a header `t,fx,fy,fz`".into()))?;
    let names: Vec<String> = header
        .split(',')
        .map(|c| c.trim().to_ascii_lowercase())
        .collect();
    let column = |name: &str| names.iter().position(|n| n == name);
    let required = ["t", "fx", "fy", "fz"].map(|n| column(n).ok_or(n));
    let mut index = [0usize; 4];
    for (k, c) in required.iter().enumerate() {
        index[k] = c.map_err(|missing| {
            err(
                header_no + 1,
                format!("header has no column `{missing}` (got `{header}`)"),
            )
        })?;
    }
    let torque = match (column("tx"), column("ty"), column("tz")) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let mut out: Vec<CsvSample> = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let value = |c: usize| -> Result<f64, CsvError> {
            let text = cells
                .get(c)
                .ok_or_else(|| err(i + 1, format!("column `{}` missing", names[c])))?;
            text.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(
                        i + 1,
                        format!("column `{}`: `{text}` is not a finite number", names[c]),
                    )
                })
        };
        let t_s = value(index[0])?;
        if let Some(previous) = out.last() {
            if t_s <= previous.t_s {
                return Err(err(
                    i + 1,
                    format!("column `t`: {t_s} s does not follow {} s", previous.t_s),
                ));
            }
        }
        let force_n = Vector3::new(value(index[1])?, value(index[2])?, value(index[3])?);
        let torque_nmm = match torque {
            Some([a, b, c]) => Some(Vector3::new(value(a)?, value(b)?, value(c)?)),
            None => None,
        };
        out.push(CsvSample {
            t_s,
            force_n,
            torque_nmm,
        });
    }
    Ok(out)
}

/// Replays the samples at their own timestamps (looping) as readings of a
/// reference sensor, until every receiver is gone.
pub async fn replay(
    samples: Vec<CsvSample>,
    health: std::sync::Arc<crate::health::DeviceHealth>,
    out: tokio::sync::watch::Sender<Option<super::netft::ForceReading>>,
) {
    use std::time::{Duration, Instant};
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return;
    };
    let period = (last.t_s - first.t_s).max(1e-3) + 1e-3;
    let start = Instant::now();
    for pass in 0u32.. {
        for s in &samples {
            let due = start + Duration::from_secs_f64(pass as f64 * period + s.t_s - first.t_s);
            tokio::time::sleep_until(due.into()).await;
            let now = Instant::now();
            out.send_replace(Some(super::netft::ForceReading {
                force_n: s.force_n,
                torque_nmm: s.torque_nmm.unwrap_or_default(),
                received_at: now,
                status: 0,
            }));
            health.record_sample(now);
            if out.is_closed() {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_samples_and_names_the_bad_cell() {
        let ok = parse("ref.csv", "t,fx,fy,fz\n0.0,0.1,0,0.5\n0.033,0.2,0,0.6\n").unwrap();
        assert_eq!(ok.len(), 2);
        assert_eq!(ok[1].force_n, Vector3::new(0.2, 0.0, 0.6));
        let e = parse("ref.csv", "t,fx,fy,fz\n0.0,0.1,0,0.5\n0.033,abc,0,0.6\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "ref.csv:3: column `fx`: `abc` is not a finite number"
        );
        let e = parse("ref.csv", "time,fx,fy,fz\n").unwrap_err();
        assert!(e.to_string().contains("no column `t`"), "{e}");
        let e = parse("ref.csv", "t,fx,fy,fz\n1,0,0,0\n0.5,0,0,0\n").unwrap_err();
        assert!(e.to_string().starts_with("ref.csv:3: column `t`"), "{e}");
    }
}
