//! The JSON Lines file contracts of docs/formats.md, parsed with errors that name
//! the file, the line and the field.
//!
//! - frames: `{"t": s, "points": [[x,y,z], ...] (mm, port first),
//!   "inserted_length": mm?, "tip_moment": N*mm?}`
//! - ground truth (`*.truth.jsonl`): `{"t": s, "insertion_force": N,
//!   "base_force": [N; 3], "axial_force": N, "contacts": [...]}`

use serde_json::{Map, Value};
use std::fmt;
use std::path::Path;

/// A problem in an input file, located as precisely as the input allows.
#[derive(Debug, Clone, PartialEq)]
pub struct InputError {
    /// The file as the user named it.
    pub file: String,
    /// 1-based line number, when the problem is on one line.
    pub line: Option<usize>,
    /// The offending field (`points[3][1]`), when there is one.
    pub field: Option<String>,
    pub problem: String,
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(field) = &self.field {
            write!(f, ": field `{field}`")?;
        }
        write!(f, ": {}", self.problem)
    }
}

impl std::error::Error for InputError {}

/// One frame of the shape sensor (docs/formats.md "frames").
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Timestamp, s.
    pub t_s: f64,
    /// Centerline points, mm, ordered from the port/base to the tip.
    pub points_mm: Vec<[f64; 3]>,
    /// Robot-inserted length, mm.
    pub inserted_length_mm: Option<f64>,
    /// Tendon tip moment of a steerable catheter, N*mm, about the bending
    /// plane's normal d1(0) x (tip - port) (positive bends it the way it is bent).
    pub tip_moment_nmm: Option<f64>,
}

/// One line of a ground-truth file: the forces of the matching frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthRecord {
    pub t_s: f64,
    /// |base_force|, N.
    pub insertion_force_n: f64,
    /// Force the port exerts on the catheter, N, world frame.
    pub base_force_n: [f64; 3],
    /// Component of `base_force_n` along the port tangent, N.
    pub axial_force_n: f64,
}

/// One sample of the MiCarp wristband: both boards' accelerations (g, each
/// board's own frame), optional gyro rates (rad/s) and the grasp pressure
/// sensor's voltage.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuSample {
    pub t_s: f64,
    pub a1_g: [f64; 3],
    pub a2_g: [f64; 3],
    pub w1_rad_s: Option<[f64; 3]>,
    pub w2_rad_s: Option<[f64; 3]>,
    pub pressure_v: f64,
}

/// Parses an IMU JSON Lines text: `{"t", "a1": [g], "a2": [g], "w1":
/// [rad/s]?, "w2": [rad/s]?, "pressure_v": V}`, timestamps increasing.
pub fn parse_imu(file: &str, text: &str) -> Result<Vec<ImuSample>, InputError> {
    let mut samples: Vec<ImuSample> = Vec::new();
    for (line_no, object) in json_lines(file, text) {
        let object = object?;
        let at = Cursor {
            file,
            line: line_no,
            object: &object,
        };
        let t_s = at.number("t")?;
        if let Some(previous) = samples.last() {
            if t_s <= previous.t_s {
                return Err(at.error(
                    "t",
                    format!(
                        "timestamps must increase: {t_s} s follows {} s",
                        previous.t_s
                    ),
                ));
            }
        }
        let optional_vec3 = |field: &str| match object.get(field) {
            None | Some(Value::Null) => Ok(None),
            Some(v) => at.triple(field, v).map(Some),
        };
        samples.push(ImuSample {
            t_s,
            a1_g: at.vec3("a1")?,
            a2_g: at.vec3("a2")?,
            w1_rad_s: optional_vec3("w1")?,
            w2_rad_s: optional_vec3("w2")?,
            pressure_v: at.number("pressure_v")?,
        });
    }
    if samples.is_empty() {
        return Err(InputError {
            file: file.to_string(),
            line: None,
            field: None,
            problem: "no samples in file".into(),
        });
    }
    Ok(samples)
}

/// Reads a whole file, turning I/O failures into an [`InputError`] naming it.
pub fn read_file(path: &Path) -> Result<String, InputError> {
    std::fs::read_to_string(path).map_err(|e| InputError {
        file: path.display().to_string(),
        line: None,
        field: None,
        problem: format!("cannot read: {e}"),
    })
}

/// Parses a frames JSON Lines text. Blank lines are skipped; timestamps must
/// be finite and strictly increasing; every frame needs at least two points.
pub fn parse_frames(file: &str, text: &str) -> Result<Vec<Frame>, InputError> {
    let mut frames: Vec<Frame> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if let Some(frame) = parse_frame_line(file, i + 1, line, frames.last().map(|f| f.t_s))? {
            frames.push(frame);
        }
    }
    if frames.is_empty() {
        return Err(InputError {
            file: file.to_string(),
            line: None,
            field: None,
            problem: "no frames in file".into(),
        });
    }
    Ok(frames)
}

/// Parses line `line_no` (1-based) of a frames file; `None` for a blank
/// line. `previous_t_s` is the timestamp of the frame before, which this one
/// must follow. For streaming input (`-`), call it line by line.
pub fn parse_frame_line(
    file: &str,
    line_no: usize,
    line: &str,
    previous_t_s: Option<f64>,
) -> Result<Option<Frame>, InputError> {
    if line.trim().is_empty() {
        return Ok(None);
    }
    let object = parse_object(file, line_no, line)?;
    let at = Cursor {
        file,
        line: line_no,
        object: &object,
    };
    let t_s = at.number("t")?;
    if let Some(previous) = previous_t_s {
        if t_s <= previous {
            return Err(at.error(
                "t",
                format!("timestamps must increase: {t_s} s follows {previous} s"),
            ));
        }
    }
    let points_mm = at.points("points")?;
    let inserted_length_mm = at.optional_number("inserted_length")?;
    if let Some(length) = inserted_length_mm {
        if length < 0.0 {
            return Err(at.error("inserted_length", format!("must be >= 0 mm, got {length}")));
        }
    }
    let tip_moment_nmm = at.optional_number("tip_moment")?;
    Ok(Some(Frame {
        t_s,
        points_mm,
        inserted_length_mm,
        tip_moment_nmm,
    }))
}

/// Parses a ground-truth JSON Lines text (contacts are not needed yet and are
/// not read).
pub fn parse_truth(file: &str, text: &str) -> Result<Vec<TruthRecord>, InputError> {
    let mut records = Vec::new();
    for (line_no, object) in json_lines(file, text) {
        let object = object?;
        let at = Cursor {
            file,
            line: line_no,
            object: &object,
        };
        records.push(TruthRecord {
            t_s: at.number("t")?,
            insertion_force_n: at.number("insertion_force")?,
            base_force_n: at.vec3("base_force")?,
            axial_force_n: at.number("axial_force")?,
        });
    }
    Ok(records)
}

/// The non-blank lines of `text` with their 1-based numbers, each parsed as a
/// JSON object.
fn json_lines<'a>(
    file: &'a str,
    text: &'a str,
) -> impl Iterator<Item = (usize, Result<Map<String, Value>, InputError>)> + 'a {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(move |(i, line)| (i + 1, parse_object(file, i + 1, line)))
}

/// One line as a JSON object.
fn parse_object(file: &str, line_no: usize, line: &str) -> Result<Map<String, Value>, InputError> {
    match serde_json::from_str::<Value>(line) {
        Ok(Value::Object(map)) => Ok(map),
        Ok(other) => Err(InputError {
            file: file.to_string(),
            line: Some(line_no),
            field: None,
            problem: format!("expected a JSON object, got {}", kind_of(&other)),
        }),
        Err(e) => Err(InputError {
            file: file.to_string(),
            line: Some(line_no),
            field: None,
            problem: format!("malformed JSON at column {}: {e}", e.column()),
        }),
    }
}

/// Field access on one line's object, with errors that locate the field.
struct Cursor<'a> {
    file: &'a str,
    line: usize,
    object: &'a Map<String, Value>,
}

impl Cursor<'_> {
    fn error(&self, field: &str, problem: String) -> InputError {
        InputError {
            file: self.file.to_string(),
            line: Some(self.line),
            field: Some(field.to_string()),
            problem,
        }
    }

    fn finite(&self, field: &str, value: &Value) -> Result<f64, InputError> {
        match value.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            _ => Err(self.error(
                field,
                format!("expected a finite number, got {}", kind_of(value)),
            )),
        }
    }

    fn number(&self, field: &str) -> Result<f64, InputError> {
        match self.object.get(field) {
            Some(value) => self.finite(field, value),
            None => Err(self.error(field, "missing".into())),
        }
    }

    fn optional_number(&self, field: &str) -> Result<Option<f64>, InputError> {
        match self.object.get(field) {
            None | Some(Value::Null) => Ok(None),
            Some(value) => self.finite(field, value).map(Some),
        }
    }

    fn triple(&self, field: &str, value: &Value) -> Result<[f64; 3], InputError> {
        let Some(items) = value.as_array().filter(|a| a.len() == 3) else {
            return Err(self.error(field, format!("expected [x, y, z], got {}", kind_of(value))));
        };
        let mut xyz = [0.0; 3];
        for (k, item) in items.iter().enumerate() {
            xyz[k] = self.finite(&format!("{field}[{k}]"), item)?;
        }
        Ok(xyz)
    }

    fn vec3(&self, field: &str) -> Result<[f64; 3], InputError> {
        match self.object.get(field) {
            Some(value) => self.triple(field, value),
            None => Err(self.error(field, "missing".into())),
        }
    }

    fn points(&self, field: &str) -> Result<Vec<[f64; 3]>, InputError> {
        let Some(value) = self.object.get(field) else {
            return Err(self.error(field, "missing".into()));
        };
        let Some(items) = value.as_array() else {
            return Err(self.error(
                field,
                format!("expected an array of [x, y, z] mm, got {}", kind_of(value)),
            ));
        };
        if items.len() < 2 {
            return Err(self.error(
                field,
                format!("needs at least 2 points, got {}", items.len()),
            ));
        }
        items
            .iter()
            .enumerate()
            .map(|(i, item)| self.triple(&format!("{field}[{i}]"), item))
            .collect()
    }
}

fn kind_of(value: &Value) -> String {
    match value {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("boolean {b}"),
        Value::Number(n) => format!("number {n}"),
        Value::String(s) => format!("string {s:?}"),
        Value::Array(a) => format!("an array of {}", a.len()),
        Value::Object(_) => "an object".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE_FRAMES: &str = include_str!("../../data/sample-insertion.frames.jsonl");
    const SAMPLE_TRUTH: &str = include_str!("../../data/sample-insertion.truth.jsonl");

    #[test]
    fn the_sample_insertion_parses_with_its_documented_shape() {
        let frames = parse_frames("sample", SAMPLE_FRAMES).unwrap();
        assert_eq!(frames.len(), 90);
        assert!(frames.iter().all(|f| f.points_mm.len() == 200));
        assert_eq!(frames[0].points_mm[0], [0.0, 0.0, 0.0]);
        let lengths: Vec<f64> = frames
            .iter()
            .map(|f| f.inserted_length_mm.unwrap())
            .collect();
        assert!(
            (lengths[0] - 50.0).abs() < 1e-9 && (lengths[89] - 80.0).abs() < 0.5,
            "{lengths:?}"
        );
        let dt = frames[1].t_s - frames[0].t_s;
        assert!((dt - 1.0 / 30.0).abs() < 1e-3, "{dt}");

        let truth = parse_truth("truth", SAMPLE_TRUTH).unwrap();
        assert_eq!(truth.len(), 90);
        let peak = truth
            .iter()
            .map(|r| r.insertion_force_n)
            .fold(0.0, f64::max);
        assert!(
            (0.15..0.25).contains(&peak),
            "peak insertion force {peak} N"
        );
        for r in &truth {
            let norm = r.base_force_n.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!((norm - r.insertion_force_n).abs() < 1e-9);
        }
    }

    fn err(text: &str) -> String {
        parse_frames("f.jsonl", text).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_file_line_and_field() {
        let good = r#"{"t": 0, "points": [[0,0,0],[1,0,0]]}"#;
        assert_eq!(
            err(&format!(
                "{good}\n{{\"t\": 1, \"points\": [[0,0,0],[1,\"a\",0]]}}"
            )),
            "f.jsonl:2: field `points[1][1]`: expected a finite number, got string \"a\""
        );
        assert_eq!(
            err(r#"{"points": [[0,0,0],[1,0,0]]}"#),
            "f.jsonl:1: field `t`: missing"
        );
        assert_eq!(err(r#"{"t": 0}"#), "f.jsonl:1: field `points`: missing");
        assert_eq!(
            err(r#"{"t": 0, "points": [[0,0,0]]}"#),
            "f.jsonl:1: field `points`: needs at least 2 points, got 1"
        );
        assert_eq!(
            err(r#"{"t": 0, "points": [[0,0],[1,0,0]]}"#),
            "f.jsonl:1: field `points[0]`: expected [x, y, z], got an array of 2"
        );
        assert_eq!(
            err(&format!("{good}\n\n{good}")),
            "f.jsonl:3: field `t`: timestamps must increase: 0 s follows 0 s"
        );
        assert!(
            err("{\"t\": 0, ").starts_with("f.jsonl:1: malformed JSON at column"),
            "{}",
            err("{")
        );
        assert_eq!(
            err("[1, 2]"),
            "f.jsonl:1: expected a JSON object, got an array of 2"
        );
        assert_eq!(err("\n\n"), "f.jsonl: no frames in file");
        assert_eq!(
            err(r#"{"t": 0, "points": [[0,0,0],[1,0,0]], "inserted_length": -3}"#),
            "f.jsonl:1: field `inserted_length`: must be >= 0 mm, got -3"
        );
    }

    #[test]
    fn missing_file_is_named() {
        let e = read_file(Path::new("/nonexistent/frames.jsonl"))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("/nonexistent/frames.jsonl: cannot read:"),
            "{e}"
        );
    }
}
