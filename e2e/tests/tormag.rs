//! `cathsense tormag plan`.

use e2e::run_cathsense;

fn plan(force: &str) -> serde_json::Value {
    let out = run_cathsense(&["tormag", "plan", "--force", force]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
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
