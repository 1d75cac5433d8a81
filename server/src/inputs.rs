//! Inputs shared by the subcommands: catheters and line-oriented readers.

use estimators::catheter::{self, Catheter};
use std::io::BufRead;
use std::path::Path;

/// A built-in catheter id, or a catheter JSON file (DESIGN.md contract).
pub fn load_catheter(spec: &str) -> Result<Catheter, String> {
    if catheter::builtin_ids().contains(&spec) {
        return Catheter::builtin(spec).map_err(|e| e.to_string());
    }
    let text = std::fs::read_to_string(Path::new(spec)).map_err(|e| {
        format!(
            "{spec}: cannot read catheter file ({e}); built-in ids: {}",
            catheter::builtin_ids().join(", ")
        )
    })?;
    Catheter::from_json(spec, &text).map_err(|e| format!("{spec}: {e}"))
}

/// A file, or standard input for `-`, with the name to use in messages.
pub fn open_input(path: &str) -> Result<(String, Box<dyn BufRead>), String> {
    if path == "-" {
        return Ok(("<stdin>".into(), Box::new(std::io::stdin().lock())));
    }
    let file = std::fs::File::open(path).map_err(|e| format!("{path}: cannot read: {e}"))?;
    Ok((path.to_string(), Box::new(std::io::BufReader::new(file))))
}
