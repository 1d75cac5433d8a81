//! `cathsense tormag plan` and `cathsense tormag model`.

use e2e::run_cathsense;

fn plan(force: &str) -> serde_json::Value {
    let out = run_cathsense(&["tormag", "plan", "--force", force]);
    e2e::assert_success(&out);
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn plans_torque_and_separation_and_says_when_a_force_cannot_be_rendered() {
    let p = plan("2");
    assert_eq!(p["torque_mNm"], 40.0);
    let s = p["separation_mm"].as_f64().unwrap();
    assert!((45.0..=95.0).contains(&s), "{p}");
    assert_eq!(p["feasible"], true);
    // Stronger forces need the magnets closer.
    assert!(plan("4")["separation_mm"].as_f64().unwrap() < s);
    let low = plan("0.3");
    assert_eq!(low["feasible"], false);
    assert_eq!(low["separation_mm"], 95.0);
    assert!(low["reason"].as_str().unwrap().contains("0.51 N"), "{low}");
    let out = run_cathsense(&["tormag", "plan", "--force", "-1"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
}

/// `cathsense tormag model`: the six separations beside Table 7.6, one
/// separation alone, and errors that name the field.
#[test]
fn models_the_ring_beside_table_7_6_and_names_bad_fields() {
    let out = run_cathsense(&["tormag", "model", "--mre", "mre40"]);
    e2e::assert_success(&out);
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 6);
    let mut last = f64::INFINITY;
    for l in &lines {
        let torque = l["torque_mNm"].as_f64().unwrap();
        let measured = l["measured_torque_mNm"].as_f64().unwrap();
        assert!(
            torque < last && l["contact_stress_kPa"].as_f64().unwrap() < 0.0,
            "{l}"
        );
        assert!(
            (l["force_n"].as_f64().unwrap() - torque / 20.0).abs() < 1e-9,
            "{l}"
        );
        if l["separation_mm"].as_f64().unwrap() <= 75.0 {
            assert!((torque - measured).abs() < 0.1 * measured, "{l}");
        }
        last = torque;
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("fitted") && stderr.contains("rms"),
        "{stderr}"
    );

    let out = run_cathsense(&["tormag", "model", "--separation", "60", "--mu-d", "0.5"]);
    assert!(out.status.success());
    let one: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(one["mu_d"], 0.5);
    assert!(one.get("measured_torque_mNm").is_none(), "{one}");

    // A value outside the closed set is a usage error (2, with the
    // values); a value out of range, a run error (1).
    for (args, field, code) in [
        (vec!["--separation", "30"], "--separation", 1),
        (vec!["--mre", "mre30"], "--mre", 2),
        (vec!["--mu-r", "0.5"], "--mu-r", 1),
        (vec!["--mu-d", "-1"], "--mu-d", 1),
    ] {
        let mut all = vec!["tormag", "model"];
        all.extend(args);
        let out = run_cathsense(&all);
        assert_eq!(out.status.code(), Some(code), "{all:?}");
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(e.contains(field), "{e}");
    }
}
