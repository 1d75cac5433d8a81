//! Serial lines: raw-mode termios on a tty (a USB serial adapter or a
//! pseudo-terminal), pseudo-terminal pairs for simulated devices (so the
//! real serial plugins are tested on real ttys), and the line framing the
//! devices' protocols share: `$<PROTOCOL>,<fields...>*HH\n`, NMEA-style,
//! `HH` the XOR of every byte between `$` and `*` in hex.

use std::fs::{File, OpenOptions};
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, RawFd};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// Raw mode (no echo, no line editing, 8N1) at `baud` on an open tty.
pub fn set_raw(fd: RawFd, baud: libc::speed_t) -> io::Result<()> {
    // SAFETY: tcgetattr/tcsetattr on a valid open fd with a zeroed termios
    // that tcgetattr fills in.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(fd, &mut t) != 0 {
            return Err(io::Error::last_os_error());
        }
        libc::cfmakeraw(&mut t);
        libc::cfsetispeed(&mut t, baud);
        libc::cfsetospeed(&mut t, baud);
        t.c_cc[libc::VMIN] = 0;
        t.c_cc[libc::VTIME] = 1; // reads return after 100 ms without data
        if libc::tcsetattr(fd, libc::TCSANOW, &t) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Opens a serial port (or a pseudo-terminal's device) read-write in raw
/// mode at 115200 baud; reads time out after 100 ms.
pub fn open_port(path: &Path) -> io::Result<File> {
    let file = OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY)
        .open(path)?;
    set_raw(file.as_raw_fd(), libc::B115200)?;
    Ok(file)
}

/// A pseudo-terminal: the device side (`master`, where a simulated device
/// reads and writes) and the path of the terminal a plugin opens.
pub struct PseudoTerminal {
    pub master: File,
    pub path: PathBuf,
}

impl PseudoTerminal {
    pub fn open() -> io::Result<PseudoTerminal> {
        let (mut master, mut slave) = (0, 0);
        // SAFETY: openpty writes two fds; name, termios and winsize are null.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        if rc != 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: both fds were just returned by openpty and are owned here.
        let (master, slave) = unsafe { (File::from_raw_fd(master), File::from_raw_fd(slave)) };
        let path = std::fs::read_link(format!("/proc/self/fd/{}", slave.as_raw_fd()))?;
        set_raw(master.as_raw_fd(), libc::B115200)?;
        set_raw(slave.as_raw_fd(), libc::B115200)?;
        // The plugin opens the path itself; the slave fd is closed here.
        drop(slave);
        Ok(PseudoTerminal { master, path })
    }
}

/// What is wrong with a received line, for every line protocol.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    #[error("not a line of this protocol (expected `$NAME,...*HH`)")]
    Framing,
    #[error("checksum mismatch: line says {stated:02X}, bytes give {actual:02X}")]
    Checksum { stated: u8, actual: u8 },
    #[error("unknown message type `{0}`")]
    Type(String),
    #[error("field {index} (`{text}`): {problem}")]
    Field {
        index: usize,
        text: String,
        problem: &'static str,
    },
}

/// Field `index` of a line, parsed.
pub fn field<T: std::str::FromStr>(fields: &[&str], index: usize) -> Result<T, LineError> {
    let text = fields.get(index).ok_or(LineError::Field {
        index,
        text: String::new(),
        problem: "missing",
    })?;
    text.parse().map_err(|_| LineError::Field {
        index,
        text: text.to_string(),
        problem: "not a number",
    })
}

/// Field `index` as a finite number.
pub fn finite_field(fields: &[&str], index: usize) -> Result<f64, LineError> {
    let v: f64 = field(fields, index)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(LineError::Field {
            index,
            text: fields[index].to_string(),
            problem: "not finite",
        })
    }
}

/// A NAK's reason, with the framing characters it must not contain removed.
pub fn reason_text(reason: &str) -> String {
    reason.replace([',', '*', '$'], " ")
}

fn checksum(body: &str) -> u8 {
    body.bytes().fold(0, |acc, b| acc ^ b)
}

/// A full line (with `\n`): `$PROTOCOL,fields...*HH`.
pub fn frame(protocol: &str, fields: &[String]) -> String {
    let body = format!("{protocol},{}", fields.join(","));
    format!("${body}*{:02X}\n", checksum(&body))
}

/// The fields after the protocol name of a checked line.
pub fn unframe<'a>(protocol: &str, text: &'a str) -> Result<Vec<&'a str>, LineError> {
    let text = text.trim_end_matches(['\r', '\n']);
    let inner = text.strip_prefix('$').ok_or(LineError::Framing)?;
    let (body, hex) = inner.rsplit_once('*').ok_or(LineError::Framing)?;
    let stated = u8::from_str_radix(hex, 16).map_err(|_| LineError::Framing)?;
    let actual = checksum(body);
    if stated != actual || hex.len() != 2 {
        return Err(LineError::Checksum { stated, actual });
    }
    let mut parts = body.split(',');
    if parts.next() != Some(protocol) {
        return Err(LineError::Framing);
    }
    Ok(parts.collect())
}

/// A link that stayed up this long was healthy: its loss starts the
/// backoff from its shortest again.
const HEALTHY_LINK: std::time::Duration = std::time::Duration::from_secs(5);

/// Runs a line-oriented device link until `stop`: opens `path` (retrying
/// with backoff, 0.1 s doubling to 1.6 s, while it cannot be opened or after
/// it fails; a link that was up for [`HEALTHY_LINK`] starts again at 0.1
/// s), writes what `outgoing` returns, and hands every received line to
/// `on_line`. Status changes go to `health`; lost links are counted there,
/// so a reconnect storm is reported as a fault.
pub fn run_line_link(
    path: &Path,
    health: &crate::health::DeviceHealth,
    stop: &std::sync::atomic::AtomicBool,
    mut outgoing: impl FnMut() -> Vec<String>,
    mut on_line: impl FnMut(&str),
) {
    use protocol::DeviceStatus;
    use std::io::{ErrorKind, Read, Write};
    use std::sync::atomic::Ordering;
    use std::time::Duration;
    health.set_status(DeviceStatus::Connecting, "");
    let mut backoff = Duration::from_millis(100);
    while !stop.load(Ordering::Relaxed) {
        let mut port = match open_port(path) {
            Ok(port) => port,
            Err(e) => {
                health.set_status(
                    DeviceStatus::Disconnected,
                    format!(
                        "cannot open {}: {e}; retrying in {:.1} s",
                        path.display(),
                        backoff.as_secs_f64()
                    ),
                );
                std::thread::sleep(backoff);
                backoff = (backoff * 2).min(Duration::from_millis(1600));
                continue;
            }
        };
        health.set_status(
            DeviceStatus::Connecting,
            format!("opened {}", path.display()),
        );
        let opened = std::time::Instant::now();
        let mut pending = Vec::new();
        let mut buffer = [0u8; 512];
        let result: io::Result<()> = (|| loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            for line in outgoing() {
                port.write_all(line.as_bytes())?;
            }
            // Blocks at most 100 ms (VTIME).
            let n = match port.read(&mut buffer) {
                Ok(n) => n,
                Err(e) if e.kind() == ErrorKind::Interrupted => 0,
                Err(e) => return Err(e),
            };
            pending.extend_from_slice(&buffer[..n]);
            while let Some(end) = pending.iter().position(|&b| b == b'\n') {
                let line: Vec<u8> = pending.drain(..=end).collect();
                on_line(&String::from_utf8_lossy(&line));
            }
            if pending.len() > 4096 {
                health.record_error("no line end in 4 KiB; discarded");
                pending.clear();
            }
        })();
        if let Err(e) = result {
            if opened.elapsed() >= HEALTHY_LINK {
                backoff = Duration::from_millis(100);
            }
            health.record_link_lost(format!(
                "{}: {e}; reconnecting in {:.1} s",
                path.display(),
                backoff.as_secs_f64()
            ));
            std::thread::sleep(backoff);
            backoff = (backoff * 2).min(Duration::from_millis(1600));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::health::{DeviceHealth, STORM_LINKS};
    use protocol::{DeviceKind, DeviceStatus};
    use std::io::Write;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    use std::time::{Duration, Instant};

    /// A device that hangs up moments after every connection (through a
    /// symlink re-pointed at a fresh pseudo-terminal, as udev re-creates a
    /// replugged port): the link backs off instead of spinning, reports a
    /// reconnect storm as a fault within 500 ms of the loss that makes it
    /// one, and a healthy device on its own link meanwhile keeps its rate.
    #[test]
    fn a_reconnect_storm_is_a_fault_backed_off_and_isolated() {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("robot");
        let stop = Arc::new(AtomicBool::new(false));
        let stormy = DeviceHealth::new(
            "stormy",
            DeviceKind::PatientRobot,
            "stormy",
            Duration::from_secs(1),
        );
        let healthy = DeviceHealth::new(
            "healthy",
            DeviceKind::PatientRobot,
            "healthy",
            Duration::from_secs(1),
        );
        let mut pty = PseudoTerminal::open().unwrap();
        std::os::unix::fs::symlink(&pty.path, &link).unwrap();
        let mut steady = PseudoTerminal::open().unwrap();
        let links: Vec<_> = [
            (link.clone(), stormy.clone()),
            (steady.path.clone(), healthy.clone()),
        ]
        .into_iter()
        .map(|(path, health)| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                run_line_link(&path, &health, &stop, Vec::new, |_| {
                    health.record_sample(Instant::now())
                })
            })
        })
        .collect();
        let started = Instant::now();
        let (mut storm_at, mut fault_at) = (None, None);
        let mut healthy_samples = 0;
        while started.elapsed() < Duration::from_secs(4) {
            // The storm: each connection is cut within 20 ms.
            std::thread::sleep(Duration::from_millis(20));
            let next = PseudoTerminal::open().unwrap();
            let tmp = dir.path().join("robot.new");
            std::os::unix::fs::symlink(&next.path, &tmp).unwrap();
            std::fs::rename(&tmp, &link).unwrap();
            let _ = pty.master.write_all(b"hello\n");
            pty = next;
            steady.master.write_all(b"$OK*00\n").unwrap();
            let state = stormy.state(Instant::now());
            if storm_at.is_none() && state.error_count >= STORM_LINKS as u64 {
                storm_at = Some(Instant::now());
            }
            if fault_at.is_none() && state.status == DeviceStatus::Fault {
                fault_at = Some(Instant::now());
            }
            healthy_samples = healthy.state(Instant::now()).sample_count;
        }
        stop.store(true, Ordering::Relaxed);
        drop(pty);
        for l in links {
            l.join().unwrap();
        }
        let state = stormy.state(Instant::now());
        let storm_at = storm_at.expect("the storm lost links");
        let fault_at = fault_at.expect("the storm is reported as a fault");
        assert!(
            fault_at.saturating_duration_since(storm_at) <= Duration::from_millis(500),
            "fault {:?} after the storm's third loss",
            fault_at.saturating_duration_since(storm_at)
        );
        // 0.1 + 0.2 + 0.4 + 0.8 + 1.6 s of backoff: at most 7 links in 4 s,
        // where reconnecting at once would make about 200.
        assert!(
            state.error_count <= 7,
            "{} links lost in 4 s",
            state.error_count
        );
        assert!(state.detail.contains("reconnect storm"), "{}", state.detail);
        // The healthy device got nearly every line meanwhile (one per 20 ms).
        assert!(
            healthy_samples >= 150,
            "{healthy_samples} lines from the healthy device"
        );
    }
}
