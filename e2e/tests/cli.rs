//! The `cathsense` command line: help texts and one-line errors.

use e2e::run_cathsense;

fn stderr_of(args: &[&str]) -> (i32, String) {
    let output = run_cathsense(args);
    (
        output.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn help_explains_every_subcommand_and_flag() {
    let top = run_cathsense(&["--help"]);
    assert!(top.status.success());
    let text = String::from_utf8_lossy(&top.stdout);
    assert!(
        text.contains("serve") && text.contains("Run the live pipeline and the console"),
        "{text}"
    );

    let serve = run_cathsense(&["serve", "--help"]);
    assert!(serve.status.success());
    let text = String::from_utf8_lossy(&serve.stdout);
    for flag in [
        "--addr",
        "--frames",
        "--truth",
        "--no-truth",
        "--catheter",
        "--static-dir",
    ] {
        assert!(text.contains(flag), "serve --help lacks {flag}: {text}");
    }
    assert!(text.contains("[default: 127.0.0.1:8080]"), "{text}");
    assert!(text.contains("N*mm"), "units are documented: {text}");
}

#[test]
fn a_bad_flag_is_one_line_and_exit_2() {
    let (code, err) = stderr_of(&["serve", "--bogus"]);
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("'--bogus'"), "{err}");
    let (code, err) = stderr_of(&["serve", "--addr", "not-an-address"]);
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("--addr") && err.contains("not-an-address"),
        "{err}"
    );
}

#[test]
fn a_missing_or_malformed_frames_file_names_file_line_and_field() {
    let (code, err) = stderr_of(&["serve", "--frames", "/nonexistent/run.frames.jsonl"]);
    assert_eq!(code, 1);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("/nonexistent/run.frames.jsonl: cannot read"),
        "{err}"
    );

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.frames.jsonl");
    std::fs::write(
        &bad,
        "{\"t\": 0.0, \"points\": [[0,0,0],[1,0,0]]}\n{\"t\": 0.033, \"points\": [[0,0,0],[1,null,0]]}\n",
    )
    .unwrap();
    let (code, err) = stderr_of(&["serve", "--frames", bad.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains(&format!(
            "{}:2: field `points[1][1]`: expected a finite number, got null",
            bad.display()
        )),
        "{err}"
    );

    let (code, err) = stderr_of(&["serve", "--catheter", "no-such-catheter"]);
    assert_eq!(code, 1);
    assert!(
        err.contains("no-such-catheter") && err.contains("runway-6fr"),
        "{err}"
    );
}
