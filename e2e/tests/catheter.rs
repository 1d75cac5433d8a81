//! `cathsense catheter identify|list`: EI from three-point bending records
//! of the forward rod into the catheter library, and `estimate` using it.

use e2e::{cathsense_bin, workspace_root};
use estimators::rod::{solve_clamped, RodLoads, RodProperties};
use nalgebra::{Rotation3, Vector3};
use std::process::Command;

const EI: f64 = 715.7;

/// Mid-span deflection of a simply supported span under P at mid-span: by
/// symmetry a cantilever of half the span under P / 2, solved by the
/// forward Kirchhoff rod (not by the formula under test).
fn three_point_deflection(span_mm: f64, p_n: f64) -> f64 {
    let props = RodProperties {
        length_mm: span_mm / 2.0,
        ei_nmm2: EI,
        gj_nmm2: EI / 1.395,
    };
    let loads = RodLoads {
        tip_force_n: Vector3::new(0.0, p_n / 2.0, 0.0),
        ..RodLoads::default()
    };
    let rod = solve_clamped(&props, Vector3::zeros(), Rotation3::identity(), &loads, 400).unwrap();
    rod.position_mm.last().unwrap().y
}

fn cathsense(library: &std::path::Path, args: &[&str]) -> std::process::Output {
    Command::new(cathsense_bin())
        .args(args)
        .current_dir(workspace_root())
        .env("CATHSENSE_CATHETERS", library)
        .output()
        .expect("run cathsense")
}

#[test]
fn identify_saves_a_measured_catheter_that_estimate_and_list_use() {
    let dir = tempfile::tempdir().unwrap();
    let library = dir.path().join("library");
    // Three samples, their preloads and a 1 mN load-cell pattern differing.
    let mut inputs = Vec::new();
    for sample in 0..3 {
        let path = dir.path().join(format!("sample{sample}.csv"));
        let mut text =
            String::from("# three-point bending, 80 mm span\ntime_s,displacement_mm,force_n\n");
        for k in 0..=12 {
            let p = 0.02 * k as f64;
            let d = three_point_deflection(80.0, p);
            let noise = 0.001 * (((k * 7 + sample * 3) % 5) as f64 - 2.0) / 2.0;
            text += &format!("{},{d:.5},{:.5}\n", k, p + 0.002 * sample as f64 + noise);
        }
        std::fs::write(&path, text).unwrap();
        inputs.push(path.display().to_string());
    }
    let mut args = vec![
        "catheter",
        "identify",
        "--span",
        "80",
        "--span-sigma",
        "0.1",
    ];
    for path in &inputs {
        args.extend(["--input", path]);
    }
    args.extend(["--save", "runway-bench"]);
    let out = cathsense(&library, &args);
    e2e::assert_success(&out);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ei = report["ei_nmm2"].as_f64().unwrap();
    assert!((ei - EI).abs() / EI < 0.01, "{report}");
    let u = report["ei_rel_uncertainty"].as_f64().unwrap();
    assert!(u > 0.0 && u < 0.02, "{report}");
    assert_eq!(report["samples"].as_array().unwrap().len(), 3);
    assert!(library.join("runway-bench.json").is_file());

    let out = cathsense(&library, &["catheter", "list"]);
    let ids: Vec<String> = e2e::json_lines(&out.stdout)
        .iter()
        .map(|l| l["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(ids, ["runway-6fr", "runway-bench"]);

    // The library id works wherever a catheter is asked for.
    let out = cathsense(
        &library,
        &[
            "estimate",
            "--catheter",
            "runway-bench",
            "--input",
            "data/sample-insertion.frames.jsonl",
        ],
    );
    e2e::assert_success(&out);
    assert_eq!(e2e::json_lines(&out.stdout).len(), 90);
    let out = cathsense(
        &library,
        &["estimate", "--catheter", "nope", "--input", "-"],
    );
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("runway-bench") && e.contains("runway-6fr"),
        "{e}"
    );
}

#[test]
fn identify_names_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.csv");
    std::fs::write(&path, "displacement_mm,force_n\n0.1,0.01\n0.2,oops\n").unwrap();
    let p = path.display().to_string();
    let out = cathsense(
        dir.path(),
        &["catheter", "identify", "--span", "80", "--input", &p],
    );
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains(":3") && e.contains("force_n") && e.contains("oops"),
        "{e}"
    );
    let out = cathsense(
        dir.path(),
        &[
            "catheter", "identify", "--span", "80", "--test", "torsion", "--input", &p,
        ],
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("three-point"));
    let out = cathsense(
        dir.path(),
        &["catheter", "identify", "--span", "0", "--input", &p],
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("--span"));
}
