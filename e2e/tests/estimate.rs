//! `cathsense estimate` on the sample insertion against its ground truth.

use e2e::{run_cathsense, workspace_root};

#[test]
fn balance_on_the_sample_meets_30_millinewtons_against_the_recorded_truth() {
    let out = run_cathsense(&[
        "estimate",
        "--method",
        "balance",
        "--input",
        "data/sample-insertion.frames.jsonl",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let truth = std::fs::read_to_string(workspace_root().join("data/sample-insertion.truth.jsonl"))
        .unwrap();
    assert_eq!(lines.len(), 90);
    let mut errors = Vec::new();
    let mut axial_errors = Vec::new();
    for (line, truth) in lines.iter().zip(truth.lines()) {
        let truth: serde_json::Value = serde_json::from_str(truth).unwrap();
        for key in [
            "t",
            "method",
            "insertion_force",
            "axial_force",
            "base_force",
            "base_moment",
            "contacts",
            "tip_force",
            "friction",
            "residual",
            "uncertainty",
            "elapsed_ms",
        ] {
            assert!(line.get(key).is_some(), "estimate lacks `{key}`");
        }
        assert_eq!(line["valid"], true);
        assert_eq!(line["method"], "balance");
        let base: Vec<f64> = serde_json::from_value(line["base_force"].clone()).unwrap();
        let magnitude = base.iter().map(|x| x * x).sum::<f64>().sqrt();
        let insertion = line["insertion_force"].as_f64().unwrap();
        assert!(
            (magnitude - insertion).abs() < 1e-5,
            "insertion force is |base_force|"
        );
        // Signed along the port tangent, as in the truth file.
        axial_errors.push(
            (line["axial_force"].as_f64().unwrap() - truth["axial_force"].as_f64().unwrap()).abs(),
        );
        // base_force = - sum of contact forces.
        let sum: Vec<f64> = (0..3)
            .map(|k| {
                line["contacts"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|c| c["force"][k].as_f64().unwrap())
                    .sum()
            })
            .collect();
        for k in 0..3 {
            assert!((base[k] + sum[k]).abs() < 1e-5);
        }
        errors.push((insertion - truth["insertion_force"].as_f64().unwrap()).abs());
    }
    let mae = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!("balance on the sample: insertion force MAE {mae:.4} N");
    assert!(mae < 0.03, "MAE {mae} N");
    let axial_mae = axial_errors.iter().sum::<f64>() / axial_errors.len() as f64;
    assert!(axial_mae < 0.03, "axial force MAE {axial_mae} N");
}

#[test]
fn unknown_and_unbuilt_methods_list_the_valid_ones() {
    let out = run_cathsense(&[
        "estimate",
        "--method",
        "magic",
        "--input",
        "data/sample-insertion.frames.jsonl",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown method `magic`") && err.contains("available: balance"),
        "{err}"
    );
    let out = run_cathsense(&[
        "estimate",
        "--method",
        "icord",
        "--input",
        "data/sample-insertion.frames.jsonl",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("not built yet"));
    let out = run_cathsense(&[
        "estimate",
        "--catheter",
        "no-such",
        "--input",
        "data/sample-insertion.frames.jsonl",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("runway-6fr"));
}
