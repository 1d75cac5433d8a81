//! `cathsense fit` on files and on a pipe.

use e2e::{json_lines as lines, run_cathsense, workspace_root};
use std::io::Write;
use std::process::{Command, Stdio};

#[test]
fn fits_every_sample_frame_to_its_inserted_length() {
    let output = run_cathsense(&[
        "fit",
        "--input",
        "data/sample-insertion.frames.jsonl",
        "--samples",
        "11",
    ]);
    e2e::assert_success(&output);
    let fitted = lines(&output.stdout);
    assert_eq!(fitted.len(), 90);
    let frames =
        std::fs::read_to_string(workspace_root().join("data/sample-insertion.frames.jsonl"))
            .unwrap();
    for (line, frame) in fitted.iter().zip(frames.lines()) {
        let frame: serde_json::Value = serde_json::from_str(frame).unwrap();
        assert_eq!(line["t"], frame["t"]);
        assert_eq!(line["valid"], true);
        for key in [
            "model",
            "degree",
            "control_points",
            "length",
            "length_error",
            "samples",
        ] {
            assert!(line.get(key).is_some(), "fit output lacks `{key}`: {line}");
        }
        let length = line["length"].as_f64().unwrap();
        let inserted = frame["inserted_length"].as_f64().unwrap();
        let error = line["length_error"].as_f64().unwrap();
        assert!(((length - inserted) / inserted - error).abs() < 1e-6);
        assert!(
            error.abs() < 0.05,
            "t = {}: length {length} mm vs inserted {inserted} mm",
            line["t"]
        );
        let samples = line["samples"].as_array().unwrap();
        assert_eq!(samples.len(), 11);
        assert_eq!(samples[0]["s"], 0.0);
        assert_eq!(samples[10]["s"], 1.0);
        for sample in samples {
            let tangent: Vec<f64> = serde_json::from_value(sample["tangent"].clone()).unwrap();
            let norm = tangent.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-6);
            let k = sample["curvature"].as_f64().unwrap();
            let (kg, kn) = (
                sample["kappa_g"].as_f64().unwrap(),
                sample["kappa_n"].as_f64().unwrap(),
            );
            assert!((kg.hypot(kn) - k).abs() < 1e-6, "{sample}");
            // A 6Fr catheter under 0.25 N bends gently: radius above 20 mm.
            assert!(k < 0.05, "curvature {k} 1/mm");
        }
    }
}

#[test]
fn streams_from_stdin_and_marks_unfittable_frames_invalid() {
    let mut child = Command::new(e2e::cathsense_bin())
        .args(["fit", "--catheter", "runway-6fr", "--samples", "3"])
        .current_dir(workspace_root())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let input = concat!(
        "{\"t\": 0.0, \"points\": [[0,0,0],[10,0,0],[20,0.5,0],[30,1.5,0]], \"inserted_length\": 30.1}\n",
        "{\"t\": 0.1, \"points\": [[0,0,0],[0,0,0]]}\n",
        "{\"t\": 0.2, \"points\": [[0,0,0],[10,0,0]], \"inserted_length\": 5000}\n",
    );
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let output = child.wait_with_output().unwrap();
    e2e::assert_success(&output);
    let out = lines(&output.stdout);
    assert_eq!(out.len(), 3);
    assert_eq!(out[0]["valid"], true);
    assert_eq!(out[1]["valid"], false);
    assert!(
        out[1]["reason"]
            .as_str()
            .unwrap()
            .contains("at least 2 distinct points"),
        "{}",
        out[1]
    );
    assert_eq!(out[2]["valid"], false);
    assert!(
        out[2]["reason"]
            .as_str()
            .unwrap()
            .contains("exceeds the catheter's 1000 mm"),
        "{}",
        out[2]
    );
}

#[test]
fn malformed_input_names_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.jsonl");
    std::fs::write(
        &path,
        "{\"t\": 0, \"points\": [[0,0,0],[1,0,0]]}\n{\"t\": 1, \"points\": \"none\"}\n",
    )
    .unwrap();
    let output = run_cathsense(&["fit", "--input", path.to_str().unwrap()]);
    assert_eq!(output.status.code(), Some(1));
    let err = String::from_utf8_lossy(&output.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains(&format!("{}:2: field `points`", path.display())),
        "{err}"
    );
    // The frame before the bad line was still written.
    assert_eq!(lines(&output.stdout).len(), 1);
}
