//! Serial lines: raw-mode termios on a tty (a USB serial adapter or a
//! pseudo-terminal), and pseudo-terminal pairs for simulated devices, so the
//! real serial plugins are tested on real ttys.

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
