//! The device side of a simulated serial device: a loop that answers each
//! line the host writes and reports at the device's own rate.

use std::fs::File;
use std::os::fd::AsRawFd;

/// Runs a simulated device on the device side of a tty until `stop`: every
/// `period_s` it reads what arrived (without blocking), answers each
/// complete line with `on_line`, then writes what `on_tick` returns for
/// tick `k` (its control step and report). While nobody holds the other
/// side open (unplugged) reads fail and the device keeps its state.
pub fn serve_device(
    mut port: File,
    period_s: f64,
    stop: &std::sync::atomic::AtomicBool,
    mut on_line: impl FnMut(&str) -> String,
    mut on_tick: impl FnMut(u64) -> Option<String>,
) {
    use std::io::{Read, Write};
    use std::sync::atomic::Ordering;
    use std::time::{Duration, Instant};
    // SAFETY: fcntl on an owned, open fd: reads must not block the loop.
    unsafe {
        let fd = port.as_raw_fd();
        let flags = libc::fcntl(fd, libc::F_GETFL);
        libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK);
    }
    let start = Instant::now();
    let mut pending = Vec::new();
    let mut buffer = [0u8; 256];
    for k in 0u64.. {
        if stop.load(Ordering::Relaxed) {
            return;
        }
        // WouldBlock: nothing arrived; EIO: no one on the other side.
        if let Ok(n) = port.read(&mut buffer) {
            pending.extend_from_slice(&buffer[..n]);
        }
        while let Some(end) = pending.iter().position(|&b| b == b'\n') {
            let line: Vec<u8> = pending.drain(..=end).collect();
            let _ = port.write_all(on_line(&String::from_utf8_lossy(&line)).as_bytes());
        }
        if let Some(report) = on_tick(k) {
            let _ = port.write_all(report.as_bytes());
        }
        let due = start + Duration::from_secs_f64((k + 1) as f64 * period_s);
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
    }
}
