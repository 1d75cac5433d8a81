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
    e2e::assert_success(&out);
    let lines: Vec<serde_json::Value> = e2e::json_lines(&out.stdout);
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
fn unknown_methods_and_catheters_list_the_valid_ones() {
    let out = run_cathsense(&[
        "estimate",
        "--method",
        "magic",
        "--input",
        "data/sample-insertion.frames.jsonl",
    ]);
    assert_eq!(out.status.code(), Some(2), "a bad command line");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.lines().count() == 1
            && err.contains("'magic'")
            && err.contains("--method")
            && err.contains("possible values: balance")
            && err.contains("ifem-published"),
        "{err}"
    );
    let out = run_cathsense(&[
        "estimate",
        "--catheter",
        "no-such",
        "--input",
        "data/sample-insertion.frames.jsonl",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("runway-6fr"));
    let out = run_cathsense(&[
        "estimate",
        "--friction",
        "5",
        "--input",
        "data/sample-insertion.frames.jsonl",
    ]);
    // A usage error (clap's code 2), naming the flag and the valid range.
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--friction") && err.contains("[0, 2)"),
        "{err}"
    );
    let out = run_cathsense(&["serve", "--friction=-0.1"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--friction") && err.contains("[0, 2)"),
        "{err}"
    );
}

/// With a friction coefficient, balance, icord and ifem add kinetic
/// friction against the material velocity from the previous frame: the
/// sample's catheter is inserted from 50 to 80 mm, so its contacts slide,
/// and against the insertion.
#[test]
fn friction_from_the_previous_frame_appears_in_the_estimate() {
    for method in ["balance", "icord", "ifem"] {
        let out = run_cathsense(&[
            "estimate",
            "--method",
            method,
            "--friction",
            "0.3",
            "--input",
            "data/sample-insertion.frames.jsonl",
        ]);
        e2e::assert_success(&out);
        let lines = e2e::json_lines(&out.stdout);
        let vector = |l: &serde_json::Value, key: &str| {
            let f: Vec<f64> = serde_json::from_value(l[key].clone()).unwrap();
            nalgebra::Vector3::new(f[0], f[1], f[2])
        };
        // The first frame has no previous one.
        assert_eq!(vector(&lines[0], "friction").norm(), 0.0, "{method}");
        let sliding: Vec<&serde_json::Value> = lines
            .iter()
            .skip(1)
            .filter(|l| vector(l, "friction").norm() > 0.005)
            .collect();
        eprintln!(
            "{method}: friction on {} of {} frames",
            sliding.len(),
            lines.len()
        );
        assert!(
            sliding.len() > lines.len() / 4,
            "{method}: friction on {} frames",
            sliding.len()
        );
        // While the robot inserts (the first 2.1 s: 14.4 mm/s) it resists
        // the insertion, against the port's tangent (+x in the sample); at
        // most mu times the normal forces always.
        for l in sliding {
            let friction = vector(l, "friction");
            if l["t"].as_f64().unwrap() < 2.1 {
                assert!(
                    friction.x < 0.0,
                    "{method}: friction {friction:?} at t = {}",
                    l["t"]
                );
            }
            let contacts = l["contacts"].as_array().unwrap();
            let total: f64 = contacts
                .iter()
                .map(|c| {
                    let f: Vec<f64> = serde_json::from_value(c["force"].clone()).unwrap();
                    nalgebra::Vector3::new(f[0], f[1], f[2]).norm()
                })
                .sum();
            assert!(friction.norm() <= 0.3 * total + 1e-6, "{method}: {l}");
        }
    }
}

/// A 40 mm steerable section (Table 5.1: EI 238 N*mm^2, tendon moment
/// 18 N*mm bending it down, a 0.1 N tip force normal to its tip opening the
/// bend), solved by the forward rod; returns the frame line and the true
/// tip force.
fn steerable_frame(t: f64, with_moment: bool) -> (String, nalgebra::Vector3<f64>) {
    let (rod, force) = estimators::synthetic::steerable_section(238.0, 0.1).unwrap();
    let points: Vec<[f64; 3]> = (0..400)
        .map(|j| rod.position_at(40.0 * j as f64 / 399.0).into())
        .collect();
    // The section bends towards -y: its bending-plane normal is -z, about
    // which the tendons' -18 N*mm about +z is +18 N*mm.
    let mut frame = serde_json::json!({"t": t, "points": points});
    if with_moment {
        frame["tip_moment"] = serde_json::json!(18.0);
    }
    (frame.to_string(), force)
}

#[test]
fn steerable_and_balance_read_the_tip_moment_of_a_steerable_section() {
    let dir = tempfile::tempdir().unwrap();
    // An 18 Fr hyperelastic prototype: OD 6 mm, E chosen for EI = 238 N*mm^2.
    let i = std::f64::consts::PI / 64.0 * 6f64.powi(4);
    let catheter = dir.path().join("steerable.json");
    std::fs::write(&catheter, serde_json::json!({"length": 40.0, "outer_diameter": 6.0, "inner_diameter": 0.0, "youngs_modulus": 238.0 / i, "poisson": 0.49, "density": 1.1e-6}).to_string()).unwrap();
    let (with, truth) = steerable_frame(0.0, true);
    let (without, _) = steerable_frame(0.1, false);
    let frames = dir.path().join("frames.jsonl");
    std::fs::write(&frames, format!("{with}\n{without}\n")).unwrap();
    let tip_error = |line: &serde_json::Value| {
        let f: Vec<f64> = serde_json::from_value(line["tip_force"].clone()).unwrap();
        (nalgebra::Vector3::new(f[0], f[1], f[2]) - truth).norm()
    };
    for (method, bound) in [("steerable", 0.01), ("balance", 0.003)] {
        let out = run_cathsense(&[
            "estimate",
            "--method",
            method,
            "--catheter",
            catheter.to_str().unwrap(),
            "--input",
            frames.to_str().unwrap(),
        ]);
        e2e::assert_success(&out);
        let lines: Vec<serde_json::Value> = e2e::json_lines(&out.stdout);
        assert_eq!(lines[0]["valid"], true, "{}", lines[0]);
        let error = tip_error(&lines[0]);
        eprintln!("{method}: tip force error {error:.5} N");
        assert!(error < bound, "{method}: tip force error {error} N");
        if method == "steerable" {
            assert_eq!(lines[1]["valid"], false);
            assert!(lines[1]["reason"].as_str().unwrap().contains("tip_moment"));
        }
    }
}

/// Insertion-force MAE of `estimate` with `flags` on the sample, N.
fn sample_mae(flags: &[&str]) -> f64 {
    sample_run(flags).0
}

/// [`sample_mae`], and what `estimate` said on stderr.
fn sample_run(flags: &[&str]) -> (f64, String) {
    let mut args = vec!["estimate", "--input", "data/sample-insertion.frames.jsonl"];
    args.extend(flags);
    let out = run_cathsense(&args);
    e2e::assert_success(&out);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let truth = std::fs::read_to_string(workspace_root().join("data/sample-insertion.truth.jsonl"))
        .unwrap();
    let lines = e2e::json_lines(&out.stdout);
    assert_eq!(lines.len(), 90);
    let mae = lines
        .iter()
        .zip(truth.lines())
        .map(|(line, truth)| {
            let truth: serde_json::Value = serde_json::from_str(truth).unwrap();
            (line["insertion_force"].as_f64().unwrap() - truth["insertion_force"].as_f64().unwrap())
                .abs()
        })
        .sum::<f64>()
        / 90.0;
    (mae, stderr)
}

/// The sample's port is clamped at the origin with tangent +x: told so,
/// balance reads the sample better than with the port free (0.0087 against
/// 0.0112 N); a malformed pose is a usage error naming the field.
#[test]
fn a_calibrated_port_pose_sharpens_balance() {
    let free = sample_mae(&[]);
    let calibrated = sample_mae(&["--port", "0,0,0,1,0,0"]);
    eprintln!("sample MAE: port free {free:.4} N, calibrated {calibrated:.4} N");
    assert!(
        calibrated < 0.8 * free,
        "calibrated {calibrated} N, free {free} N"
    );
    // A port 3 mm off is a wrong calibration: it costs accuracy.
    let wrong = sample_mae(&["--port", "0,3,0,1,0,0", "--port-sd", "0.05,0.005"]);
    assert!(
        wrong > calibrated,
        "wrong {wrong} N, calibrated {calibrated} N"
    );
    let out = run_cathsense(&["estimate", "--port", "0,0,0,1,0,x", "--input", "-"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--port") && stderr.contains("TZ `x`"),
        "{stderr}"
    );
}

/// `--pool-port` on the sample (one clamp): the first 25 frames read with
/// the port free pool its pose, the frames after are read under it, and
/// the session says when the pool settled (0.0042 against 0.0112 N free).
#[test]
fn a_pooled_port_sharpens_balance_once_settled() {
    let free = sample_mae(&[]);
    let (pooled, stderr) = sample_run(&["--pool-port"]);
    eprintln!("sample MAE: port free {free:.4} N, pooled {pooled:.4} N");
    assert!(pooled < 0.6 * free, "pooled {pooled} N, free {free} N");
    assert!(
        stderr.contains("port pooled over 25 frames") && stderr.contains("rad"),
        "{stderr}"
    );
}

#[test]
fn bench_estimators_reports_accuracy_and_latency_per_method() {
    let dir = tempfile::tempdir().unwrap();
    let markdown = dir.path().join("validation.md");
    let out = run_cathsense(&[
        "bench",
        "estimators",
        "--cases",
        "3",
        "--json",
        "--markdown",
        markdown.to_str().unwrap(),
    ]);
    e2e::assert_success(&out);
    let reports: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    // The reported uncertainty's coverage, for every method that reports one.
    for report in &reports[..6] {
        let share = report["within_2_sigma"]
            .as_f64()
            .expect("balance reports a sigma");
        assert!((0.0..=1.0).contains(&share), "{report}");
    }
    let steerable = reports
        .iter()
        .find(|r| r["method"] == "steerable")
        .expect("a steerable row");
    assert!(
        steerable["within_2_sigma"].is_null(),
        "steerable reports none"
    );
    // The long catheters' rows, each length's frame estimated.
    let long: Vec<&serde_json::Value> = reports
        .iter()
        .filter(|r| {
            r["cases"]
                .as_str()
                .is_some_and(|c| c.contains("250-1000 mm"))
        })
        .collect();
    // balance, icord and ifem, with white noise and with noise correlated
    // along the curve (and balance with its moments as cell means).
    assert_eq!(long.len(), 7, "{long:?}");
    let correlated = long
        .iter()
        .filter(|r| r["cases"].as_str().unwrap().contains("correlated"))
        .count();
    assert_eq!(correlated, 4, "{long:?}");
    assert!(long.iter().all(|r| r["count"] == 4), "{long:?}");
    // The validation doc has one table row per report, with the same MAE.
    let doc = std::fs::read_to_string(&markdown).unwrap();
    let rows: Vec<&str> = doc
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| method"))
        .collect();
    assert_eq!(rows.len(), reports.len(), "{doc}");
    for (row, report) in rows.iter().zip(&reports) {
        let mae = format!("| {:.4} |", report["mae_n"].as_f64().unwrap());
        assert!(row.contains(&mae), "{row} against {report}");
    }
    let methods: Vec<&str> = reports
        .iter()
        .map(|r| r["method"].as_str().unwrap())
        .collect();
    assert_eq!(
        methods,
        [
            "balance",
            "balance",
            "balance",
            "balance",
            "balance",
            "balance",
            "icord",
            "icord",
            "icord-published",
            "icord-published",
            "ifem",
            "ifem",
            "balance",
            "icord",
            "ifem",
            "balance",
            "icord",
            "ifem",
            "balance",
            "balance",
            "balance",
            "balance",
            "icord",
            "icord",
            "ifem",
            "ifem",
            "steerable"
        ]
    );
    // Each through a session on pushed frames, with friction and without.
    for (k, report) in reports.iter().enumerate().skip(20).take(6) {
        let cases = report["cases"].as_str().unwrap();
        let expected = if k % 2 == 0 {
            "friction modelled"
        } else {
            "frictionless"
        };
        assert!(
            cases.contains("pushed") && cases.ends_with(expected),
            "{report}"
        );
    }
    // balance with --pool-port, with --port (calibrated), then as by
    // default (the port free).
    for (k, port) in [
        (0, "port pooled"),
        (1, "port pooled"),
        (2, "port calibrated (0.2 mm, 0.02 rad)"),
        (3, "port calibrated (0.2 mm, 0.02 rad)"),
        (4, "port free"),
        (5, "port free"),
    ] {
        assert!(
            reports[k]["cases"].as_str().unwrap().contains(port),
            "{}",
            reports[k]
        );
    }
    // The reproduction says so.
    assert!(reports[8]["reproduction"]
        .as_str()
        .unwrap()
        .contains("docs/thesis.md"));
    assert!(reports[0].get("reproduction").is_none());
    for r in &reports {
        for key in ["mae_n", "max_error_n", "median_ms", "p95_ms"] {
            let v = r[key].as_f64().unwrap_or(f64::NAN);
            assert!(v.is_finite() && v >= 0.0, "{key} = {v} in {r}");
        }
        assert!(r["mae_n"].as_f64().unwrap() <= r["max_error_n"].as_f64().unwrap());
    }
    // The sample insertion, against its recorded truth, as `estimate` gets it.
    for k in [1, 3, 5] {
        assert!(
            reports[k]["mae_n"].as_f64().unwrap() < 0.03,
            "{}",
            reports[k]
        );
    }
    // icord and ifem within the clinical requirement (0.2 N) on the sample.
    for k in [7, 11] {
        assert!(
            reports[k]["mae_n"].as_f64().unwrap() < 0.2,
            "{}",
            reports[k]
        );
    }
    assert_eq!(steerable["count"], 12);
}

#[test]
fn icord_on_the_sample_stays_within_the_clinical_requirement() {
    let out = run_cathsense(&[
        "estimate",
        "--method",
        "icord",
        "--input",
        "data/sample-insertion.frames.jsonl",
    ]);
    e2e::assert_success(&out);
    let lines = e2e::json_lines(&out.stdout);
    let truth = std::fs::read_to_string(workspace_root().join("data/sample-insertion.truth.jsonl"))
        .unwrap();
    assert_eq!(lines.len(), 90);
    let errors: Vec<f64> = lines
        .iter()
        .zip(truth.lines())
        .map(|(line, truth)| {
            assert_eq!(line["method"], "icord");
            let truth: serde_json::Value = serde_json::from_str(truth).unwrap();
            (line["insertion_force"].as_f64().unwrap() - truth["insertion_force"].as_f64().unwrap())
                .abs()
        })
        .collect();
    let mae = errors.iter().sum::<f64>() / errors.len() as f64;
    assert!(mae < 0.2, "icord MAE {mae} N on the sample");
}

#[test]
fn the_published_icord_is_labelled_a_reproduction_on_every_line() {
    let out = run_cathsense(&[
        "estimate",
        "--method",
        "icord-published",
        "--input",
        "data/sample-insertion.frames.jsonl",
    ]);
    e2e::assert_success(&out);
    assert!(String::from_utf8_lossy(&out.stderr).contains("reproduction"));
    let lines = e2e::json_lines(&out.stdout);
    assert_eq!(lines.len(), 90);
    for line in &lines {
        assert_eq!(line["method"], "icord-published");
        assert!(line["reproduction"]
            .as_str()
            .unwrap()
            .contains("degenerate"));
    }
}

/// Bad frames in a recorded insertion: each gets `valid: false` with the
/// reason, the frames around it are estimated, a frame listed from the tip
/// is read turned around (the same force as its forward twin), and frames
/// out of time order stop with the line and field named.
#[test]
fn bad_frames_are_answered_with_their_reason_and_the_rest_estimated() {
    let dir = tempfile::tempdir().unwrap();
    let sample =
        std::fs::read_to_string(workspace_root().join("data/sample-insertion.frames.jsonl"))
            .unwrap();
    let mut lines: Vec<serde_json::Value> = sample
        .lines()
        .take(40)
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    lines[10]["points"][3][0] = serde_json::json!(1e308);
    lines[11]["points"] = serde_json::json!([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]);
    let many: Vec<[f64; 3]> = (0..100_000).map(|i| [i as f64 * 1e-3, 0.0, 0.0]).collect();
    lines[12]["points"] = serde_json::json!(many);
    lines[13]["points"] = serde_json::json!(vec![[1.0, 2.0, 3.0]; 30]);
    let mut reversed = lines[20]["points"].as_array().unwrap().clone();
    reversed.reverse();
    lines[21]["points"] = serde_json::Value::Array(reversed);
    let frames = dir.path().join("bad.frames.jsonl");
    let text: Vec<String> = lines.iter().map(|v| v.to_string()).collect();
    std::fs::write(&frames, text.join("\n")).unwrap();
    let estimate = || {
        run_cathsense(&[
            "estimate",
            "--catheter",
            "data/sample-insertion.catheter.json",
            "--input",
            frames.to_str().unwrap(),
        ])
    };
    let out = estimate();
    e2e::assert_success(&out);
    let results = e2e::json_lines(&out.stdout);
    assert_eq!(results.len(), 40);
    for (k, expected) in [
        (10, "has a coordinate of 1e308 mm"),
        (11, "2 points: at least 4"),
        (12, "100000 points: at most 20000"),
        (13, "1 points: at least 4"),
    ] {
        assert_eq!(results[k]["valid"], false, "{}", results[k]);
        let reason = results[k]["reason"].as_str().unwrap();
        assert!(reason.contains(expected), "frame {k}: {reason}");
        // The hand feels the held last trusted force, not zero or a spike.
        assert!(
            results[k]["rendered"]["state"] != "tracking",
            "{}",
            results[k]
        );
    }
    for k in [9, 14, 20, 21, 39] {
        assert_eq!(results[k]["valid"], true, "frame {k}: {}", results[k]);
    }
    assert_eq!(results[21]["reversed"], true);
    assert!(results[20].get("reversed").is_none());
    // Frame 21 is frame 20 turned around (its force read as frame 20's,
    // to within the session's friction history).
    let force = |k: usize| results[k]["insertion_force"].as_f64().unwrap();
    assert!(
        (force(21) - force(20)).abs() < 0.02,
        "{} against {}",
        force(21),
        force(20)
    );

    std::fs::write(&frames, format!("{}\n{}\n", text[5], text[4])).unwrap();
    let out = estimate();
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(":2")
            && stderr.contains("t")
            && stderr.contains("timestamps must increase"),
        "{stderr}"
    );
}
