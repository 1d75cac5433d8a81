//! Progress of long work on stderr: an indicatif bar on a terminal; in a
//! log (stderr not a terminal) one line at each tenth of the work, never a
//! carriage return. Shared by every subcommand that takes a while.

use indicatif::{ProgressBar, ProgressStyle};
use std::sync::atomic::{AtomicU64, Ordering};

pub struct Progress {
    bar: ProgressBar,
    what: String,
    unit: &'static str,
    /// In a log: the next position that prints a line.
    next_line: AtomicU64,
}

impl Progress {
    /// `len` units of `what` (e.g. "simulate", 1200, "frames").
    pub fn new(what: &str, len: u64, unit: &'static str) -> Progress {
        let bar = ProgressBar::new(len);
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "{what} {{bar:30}} {{pos}}/{{len}} {unit}, {{elapsed}}, eta {{eta}} {{msg}}"
            ))
            .expect("a valid template"),
        );
        Progress {
            bar,
            what: what.to_string(),
            unit,
            next_line: AtomicU64::new(len.div_ceil(10).max(1)),
        }
    }

    /// `n` more units done.
    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
        self.log_line();
    }

    /// Up to `position` units done.
    pub fn set_position(&self, position: u64) {
        self.bar.set_position(position);
        self.log_line();
    }

    /// A note beside the bar (the newest value, a rate).
    pub fn set_message(&self, message: String) {
        self.bar.set_message(message);
    }

    fn log_line(&self) {
        if !self.bar.is_hidden() {
            return;
        }
        let (position, len) = (self.bar.position(), self.bar.length().unwrap_or(0));
        let next = self.next_line.load(Ordering::Relaxed);
        if position >= next
            && self
                .next_line
                .compare_exchange(
                    next,
                    next + len.div_ceil(10).max(1),
                    Ordering::Relaxed,
                    Ordering::Relaxed,
                )
                .is_ok()
        {
            eprintln!(
                "cathsense: {}: {position}/{len} {} {}",
                self.what,
                self.unit,
                self.bar.message()
            );
        }
    }

    /// Done: the bar is cleared from a terminal.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
