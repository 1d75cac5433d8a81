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

/// Runs a line-oriented device link until `stop`: opens `path` (retrying
/// with backoff, 0.1 s doubling to 1.6 s, while it cannot be opened or after
/// it fails), writes what `outgoing` returns, and hands every received line
/// to `on_line`. Status changes go to `health`.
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
            health.set_status(
                DeviceStatus::Disconnected,
                format!("{}: {e}; reconnecting", path.display()),
            );
            std::thread::sleep(backoff);
            backoff = (backoff * 2).min(Duration::from_millis(1600));
        } else {
            backoff = Duration::from_millis(100);
        }
    }
}
