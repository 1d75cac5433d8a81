//! `cathsense simulate`: a scenario on the simulated rig, recorded through
//! the real rendering and stereo pipeline.

use e2e::{json_lines, run_cathsense};
use std::fs;
use std::path::Path;

/// Three seconds of the ascending-aorta scenario, small images, motion blur
/// and capture skew on.
fn simulate(out: &Path, images: bool) {
    let mut args = vec![
        "simulate",
        "--scenario",
        "aa",
        "--seed",
        "3",
        "--duration",
        "3",
        "--size",
        "960x540",
        "--exposure",
        "0.5",
        "--skew-ms",
        "5",
        "--truth-centerline",
        "--out",
        out.to_str().unwrap(),
    ];
    if images {
        args.push("--images");
    }
    let run = run_cathsense(&args);
    e2e::assert_success(&run);
}

/// Mean recorded insertion force of the truth lines, N.
fn truth_mean(truth: &[serde_json::Value]) -> f64 {
    truth
        .iter()
        .map(|t| t["insertion_force"].as_f64().unwrap())
        .sum::<f64>()
        / truth.len() as f64
}

#[test]
fn records_frames_truth_reference_images_and_a_plot_that_agree() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    simulate(&out, true);
    let read = |name: &str| fs::read(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    let frames = json_lines(&read("frames.jsonl"));
    let truth = json_lines(&read("truth.jsonl"));
    let reference = json_lines(&read("reference.jsonl"));
    assert_eq!(truth.len(), 90, "3 s at 30 Hz");
    assert_eq!(reference.len(), truth.len());
    assert_eq!(frames.len(), truth.len(), "the stereo pipeline lost frames");
    assert!(
        out.join("images/left_00000.png").exists() && out.join("images/right_00089.png").exists()
    );
    assert!(out.join("force_trace.svg").exists());
    let description: serde_json::Value = serde_json::from_slice(&read("run.json")).unwrap();
    assert_eq!(description["scenario"], "aa");
    assert_eq!(description["seed"], 3);
    assert!(description["phantom"]["sources"].as_array().unwrap().len() >= 3);
    let mut tip_errors = Vec::new();
    for (f, t) in frames.iter().zip(&truth) {
        assert_eq!(f["t"], t["t"]);
        // The reference sensor reads the force on the phantom to its 0.01 N resolution.
        let phantom: Vec<f64> = t["phantom_force"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let reference_t = &reference[tip_errors.len()];
        for k in 0..3 {
            let r = reference_t["force"][k].as_f64().unwrap();
            assert!((r - phantom[k]).abs() < 0.03, "{reference_t} vs {t}");
        }
        // Points came through rendering, segmentation and triangulation:
        // the sensed tip is near the rig's true tip.
        let points = f["points"].as_array().unwrap();
        let sensed: Vec<f64> = points
            .last()
            .unwrap()
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let tip: Vec<f64> = t["tip"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let d = ((sensed[0] - tip[0]).powi(2)
            + (sensed[1] - tip[1]).powi(2)
            + (sensed[2] - tip[2]).powi(2))
        .sqrt();
        tip_errors.push(d);
        // The rod's own centerline (--truth-centerline): from the port, where
        // the frame's points start, to the tip, one node every 5 mm.
        let centerline: Vec<Vec<f64>> = serde_json::from_value(t["centerline"].clone()).unwrap();
        let distance = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let first: Vec<f64> = serde_json::from_value(points[0].clone()).unwrap();
        assert!(distance(&centerline[0], &first) < 2.0, "{centerline:?}");
        assert_eq!(centerline.last().unwrap(), &tip);
        for pair in centerline.windows(2).take(centerline.len() - 2) {
            assert!((distance(&pair[0], &pair[1]) - 5.0).abs() < 0.1, "{pair:?}");
        }
        assert!(t["insertion_force"].as_f64().unwrap() >= 0.0);
        assert!(t["robot"]["insertion_mm"].as_f64().unwrap() >= 40.0);
    }
    tip_errors.sort_by(f64::total_cmp);
    let median = tip_errors[tip_errors.len() / 2];
    assert!(median < 3.0, "median sensed-tip error {median} mm");
    // The frames satisfy the file contract: the estimator takes them.
    let frames_path = out.join("frames.jsonl");
    let est = run_cathsense(&["estimate", "--input", frames_path.to_str().unwrap()]);
    e2e::assert_success(&est);
    assert_eq!(json_lines(&est.stdout).len(), frames.len());
    // Robustness on points that came through the images, not from the
    // solver that made the loads (issue 4): balance, told the rig
    // catheter's pre-curved tip, reads these frames at about half the error
    // of reporting no force (0.206 N MAE against a 0.395 N truth mean), and
    // no frame exceeds its truth by more than 1 N; told the phantom's
    // friction (run.json, as `serve --rig` is) or its port pose, within the
    // clinical requirement (0.2 N; 0.183 N and 0.140 N here).
    let run: serde_json::Value = serde_json::from_slice(&read("run.json")).unwrap();
    let mu = run["simulation"]["friction"]["mu_kinetic"]
        .as_f64()
        .unwrap()
        .to_string();
    let port = &run["phantom"]["port"];
    let pose: Vec<String> = ["position_mm", "direction"]
        .iter()
        .flat_map(|key| port[key].as_array().unwrap().iter())
        .map(|v| v.as_f64().unwrap().to_string())
        .collect();
    assert_eq!(pose.len(), 6, "{port}");
    let pose = pose.join(",");
    for (flags, mae_at_most) in [
        (&[][..], 0.6 * truth_mean(&truth)),
        (&["--friction", mu.as_str()][..], 0.2),
        (&["--port", pose.as_str()][..], 0.2),
    ] {
        let mut args = vec![
            "estimate",
            "--catheter",
            "runway-6fr",
            "--tip-curve",
            "30,60",
            "--input",
            frames_path.to_str().unwrap(),
        ];
        args.extend(flags);
        let est = run_cathsense(&args);
        e2e::assert_success(&est);
        let estimates = json_lines(&est.stdout);
        let mut error = 0.0;
        for (e, t) in estimates.iter().zip(&truth) {
            let (e, t) = (
                e["insertion_force"].as_f64().unwrap(),
                t["insertion_force"].as_f64().unwrap(),
            );
            assert!(e.is_finite() && e <= t + 1.0, "estimate {e} N, truth {t} N");
            error += (e - t).abs() / truth.len() as f64;
        }
        eprintln!(
            "balance on the rig's image points {flags:?}: MAE {error:.3} N, truth mean {:.3} N",
            truth_mean(&truth)
        );
        assert!(error <= mae_at_most, "MAE {error} N {flags:?}");
    }
    // `--run` reads the run as `serve --rig` would: the catheter, its tip
    // curve and the phantom's friction from run.json; the same estimates
    // as those given by hand.
    let strip = |out: &std::process::Output| -> Vec<serde_json::Value> {
        json_lines(&out.stdout)
            .into_iter()
            .map(|mut line| {
                line.as_object_mut().unwrap().remove("elapsed_ms");
                line
            })
            .collect()
    };
    let by_run = run_cathsense(&["estimate", "--run", out.to_str().unwrap()]);
    e2e::assert_success(&by_run);
    let vessels_path = out.join("vessels.json");
    let by_hand_args = |vessels: bool| {
        let mut a = vec![
            "estimate",
            "--catheter",
            "runway-6fr",
            "--tip-curve",
            "30,60",
            "--friction",
            mu.as_str(),
            "--input",
            frames_path.to_str().unwrap(),
        ];
        if vessels {
            a.extend(["--vessels", vessels_path.to_str().unwrap()]);
        }
        run_cathsense(&a)
    };
    // --run reads DIR/vessels.json; --no-vessels leaves it out.
    assert_eq!(strip(&by_run), strip(&by_hand_args(true)));
    let without = run_cathsense(&["estimate", "--run", out.to_str().unwrap(), "--no-vessels"]);
    e2e::assert_success(&without);
    assert_eq!(strip(&without), strip(&by_hand_args(false)));
    // A broken vessel model is a one-line error naming the file and line.
    let broken = dir.path().join("broken-vessels.json");
    fs::write(&broken, "{\n  \"name\": \"x\",\n  \"port\": 3\n}\n").unwrap();
    let refused = run_cathsense(&[
        "estimate",
        "--run",
        out.to_str().unwrap(),
        "--vessels",
        broken.to_str().unwrap(),
    ]);
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(
        stderr.contains(&format!("{}:3:", broken.display())),
        "{stderr}"
    );
    // `bench runs` scores the same estimates against the run's truth.
    let doc = dir.path().join("runs.md");
    let bench = run_cathsense(&[
        "bench",
        "runs",
        "--run",
        out.to_str().unwrap(),
        "--methods",
        "balance",
        "--json",
        "--markdown",
        doc.to_str().unwrap(),
    ]);
    e2e::assert_success(&bench);
    let reports: serde_json::Value = serde_json::from_slice(&bench.stdout).unwrap();
    let report = &reports[0];
    assert_eq!(report["scenario"], "aa");
    assert_eq!(report["seed"], 3);
    assert_eq!(report["frames"], 90);
    let valid: Vec<f64> = strip(&by_run)
        .iter()
        .zip(&truth)
        .filter(|(e, _)| e["valid"] == true)
        .map(|(e, t)| {
            (e["insertion_force"].as_f64().unwrap() - t["insertion_force"].as_f64().unwrap()).abs()
        })
        .collect();
    let mae = valid.iter().sum::<f64>() / valid.len() as f64;
    let reported = report["frame_estimate"]["mae_n"].as_f64().unwrap();
    assert!(
        (reported - mae).abs() < 1e-9,
        "bench {reported} N, by hand {mae} N"
    );
    // Each frame's time is reported (this short run never reaches 600 mm).
    let latency = &report["latency"];
    assert!(latency["median_ms"].as_f64().unwrap() > 0.0, "{latency}");
    assert!(
        latency["p95_ms"].as_f64().unwrap() >= latency["median_ms"].as_f64().unwrap(),
        "{latency}"
    );
    assert_eq!(latency["long_frames"], 0, "{latency}");
    assert!(latency["long_median_ms"].is_null(), "{latency}");
    // And without the vessel model.
    assert_eq!(reports[1]["method"], "balance (no vessels)");
    let doc = fs::read_to_string(&doc).unwrap();
    assert!(doc.contains("| ms | ms from 600 mm |"), "{doc}");
    assert!(doc.contains("| aa | 3 | balance | 90 |"), "{doc}");
    assert!(
        doc.contains("| aa | 3 | balance (no vessels) | 90 |"),
        "{doc}"
    );
    // The vessel model: the phantom moved by the drawn registration error
    // (its port by the translation), declaring the default 1 mm / 1 deg.
    let vessels: serde_json::Value = serde_json::from_slice(&read("vessels.json")).unwrap();
    assert_eq!(vessels["registration"]["translation_rms_mm"], 1.0);
    assert_eq!(vessels["registration"]["rotation_rms_deg"], 1.0);
    let drawn = &run["registration"];
    let port = &run["phantom"]["port"]["position_mm"];
    for k in 0..3 {
        let moved = vessels["port"]["position"][k].as_f64().unwrap() - port[k].as_f64().unwrap();
        let t = drawn["translation_mm"][k].as_f64().unwrap();
        assert!(
            (moved - t).abs() < 1e-9,
            "axis {k}: port moved {moved} mm, drawn {t} mm"
        );
    }
    let angle = drawn["rotation_deg"].as_f64().unwrap();
    assert!(angle > 0.0 && angle < 5.0, "{drawn}");
    assert!(vessels["vessels"].as_array().unwrap().len() > 5);
    // Same seed, same run.
    let again = dir.path().join("again");
    simulate(&again, false);
    assert_eq!(
        fs::read(again.join("truth.jsonl")).unwrap(),
        read("truth.jsonl")
    );
    assert_eq!(
        fs::read(again.join("frames.jsonl")).unwrap(),
        read("frames.jsonl")
    );
    assert_eq!(
        fs::read(again.join("vessels.json")).unwrap(),
        read("vessels.json")
    );
}

#[test]
fn bad_arguments_name_the_option_and_the_valid_values() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let run = run_cathsense(&["simulate", "--scenario", "lad", "--out", out]);
    assert_eq!(run.status.code(), Some(2), "a bad command line");
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("--scenario") && err.contains("lsa, bca, aa"),
        "{err}"
    );
    let run = run_cathsense(&[
        "simulate",
        "--scenario",
        "aa",
        "--registration-error",
        "1,-1",
        "--out",
        out,
    ]);
    assert_eq!(run.status.code(), Some(2), "a bad command line");
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("--registration-error") && err.contains("DEG `-1` must be a number >= 0"),
        "{err}"
    );
    let run = run_cathsense(&[
        "simulate",
        "--scenario",
        "aa",
        "--size",
        "big",
        "--out",
        out,
    ]);
    assert!(String::from_utf8_lossy(&run.stderr).contains("--size"));
    let run = run_cathsense(&[
        "simulate",
        "--scenario",
        "aa",
        "--phantom",
        "nope",
        "--out",
        out,
    ]);
    assert!(String::from_utf8_lossy(&run.stderr).contains("thesis-aorta"));
    let run = run_cathsense(&[
        "simulate",
        "--scenario",
        "aa",
        "--exposure",
        "2",
        "--out",
        out,
    ]);
    assert!(String::from_utf8_lossy(&run.stderr).contains("--exposure"));
}
