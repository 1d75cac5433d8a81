//! The server crate's error type: what a subcommand or `serve` fails with.
//! Its message is the one line users see (`cathsense: error: MESSAGE`, exit
//! 1); a bad command line is clap's (exit 2, `cli`).

use std::fmt::Display;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Input that breaks its contract, with the file, line and field.
    #[error(transparent)]
    Input(#[from] devices::input::InputError),
    /// A file or stream that could not be opened, read or written.
    #[error("{path}: cannot {action}: {source}")]
    File {
        path: String,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// A catheter that is not in the library and not a readable, physical
    /// catheter file.
    #[error("{0}")]
    Catheter(String),
    /// Anything else that stops a command (a device or socket that cannot
    /// be opened, a value out of range, an estimator's refusal), its
    /// message naming what and where.
    #[error("{0}")]
    Failed(String),
}

impl Error {
    /// `path` could not be `action`ed (read, write, create, open).
    pub fn file(path: impl Display, action: &'static str, source: std::io::Error) -> Error {
        Error::File {
            path: path.to_string(),
            action,
            source,
        }
    }
}

impl From<String> for Error {
    fn from(message: String) -> Error {
        Error::Failed(message)
    }
}

impl From<&str> for Error {
    fn from(message: &str) -> Error {
        Error::Failed(message.to_string())
    }
}

/// A result of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_is_one_line_naming_what_failed() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let file = Error::file("runs/x/run.json", "read", io);
        assert_eq!(
            file.to_string(),
            "runs/x/run.json: cannot read: No such file"
        );
        let input = devices::input::InputError {
            file: "f.jsonl".into(),
            line: Some(3),
            field: Some("t".into()),
            problem: "missing".into(),
        };
        let shown = Error::from(input).to_string();
        assert!(
            shown.contains("f.jsonl") && shown.contains('3') && shown.contains('t'),
            "{shown}"
        );
        assert!(!shown.contains('\n'));
    }
}
