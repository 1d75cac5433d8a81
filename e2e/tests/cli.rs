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

/// `token add` prints a token once, `token list` shows it without the
/// secret, `token revoke` removes it; `serve` on a non-loopback address
/// refuses to start while no token exists, naming `cathsense token add`.
#[test]
fn tokens_are_managed_from_the_command_line_and_guard_a_public_address() {
    let store = e2e::artifacts_dir().join("tokens-cli.store.sqlite");
    for suffix in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{suffix}", store.display()));
    }
    let store = store.display().to_string();
    let (code, err) = stderr_of(&["serve", "--addr", "0.0.0.0:0", "--store", &store]);
    assert_eq!(code, 1, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("cathsense token add") && err.contains("0.0.0.0"),
        "{err}"
    );

    let added = run_cathsense(&[
        "token", "add", "--role", "observer", "--name", "viewer", "--store", &store,
    ]);
    e2e::assert_success(&added);
    let token = String::from_utf8_lossy(&added.stdout).trim().to_string();
    assert!(token.starts_with("cst_") && token.len() > 40, "{token}");
    let listed = run_cathsense(&["token", "list", "--store", &store]);
    e2e::assert_success(&listed);
    let listed = String::from_utf8_lossy(&listed.stdout).into_owned();
    assert!(
        listed.contains("\"viewer\"") && listed.contains("\"observer\""),
        "{listed}"
    );
    assert!(
        !listed.contains(&token),
        "the secret is never listed: {listed}"
    );
    let (code, err) = stderr_of(&[
        "token", "add", "--role", "operator", "--name", "viewer", "--store", &store,
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("exists"), "{err}");
    e2e::assert_success(&run_cathsense(&[
        "token", "revoke", "viewer", "--store", &store,
    ]));
    let (code, err) = stderr_of(&["token", "revoke", "viewer", "--store", &store]);
    assert_eq!(code, 1);
    assert!(err.contains("no token named `viewer`"), "{err}");
}
