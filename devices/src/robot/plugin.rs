//! The patient robot's serial plugin: opens the port, streams the encoder
//! positions it reports (the inserted length feeds the shape fit), sends
//! position commands, and counts malformed lines and refused commands as
//! health errors. A port that cannot be opened, or goes away (unplugged),
//! is retried with exponential backoff (0.1 s doubling to 1.6 s); a robot
//! that stops reporting shows as disconnected after 300 ms.

use super::wire::{Command, Report};
use crate::health::DeviceHealth;
use crate::serial::open_port;
use protocol::{DeviceKind, DeviceStatus};
use std::io::{ErrorKind, Read, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};
use tokio::sync::watch;

pub const ROBOT_ID: &str = "robot";

/// What the robot last reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Robot clock, ms.
    pub time_ms: u64,
    pub insertion_mm: f64,
    pub rotation_deg: f64,
    pub flags: u32,
    pub received_at: Instant,
}

/// The running plugin: its latest state, a command sender and its health.
pub struct RobotHandle {
    pub state: watch::Receiver<Option<RobotState>>,
    commands: mpsc::Sender<Command>,
    seq: Arc<AtomicU32>,
    pub health: Arc<DeviceHealth>,
    stop: Arc<AtomicBool>,
}

impl RobotHandle {
    /// Position targets (the robot ramps to them within its limits).
    pub fn move_to(&self, insertion_mm: f64, rotation_deg: f64) {
        let seq = self.seq.fetch_add(1, Ordering::Relaxed);
        let _ = self.commands.send(Command::Move {
            seq,
            insertion_mm,
            rotation_deg,
        });
    }

    pub fn emergency_stop(&self) {
        let seq = self.seq.fetch_add(1, Ordering::Relaxed);
        let _ = self.commands.send(Command::Stop { seq });
    }

    pub fn reset(&self) {
        let seq = self.seq.fetch_add(1, Ordering::Relaxed);
        let _ = self.commands.send(Command::Reset { seq });
    }
}

impl Drop for RobotHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The plugin's health entry for a robot on `port`.
pub fn robot_health(port: &str) -> Arc<DeviceHealth> {
    DeviceHealth::new(
        ROBOT_ID,
        DeviceKind::PatientRobot,
        &format!("patient robot, serial {port}"),
        Duration::from_millis(300),
    )
}

/// Starts the plugin on the serial port at `path` (its own thread).
pub fn spawn(path: PathBuf) -> RobotHandle {
    let health = robot_health(&path.display().to_string());
    spawn_with_health(path, health)
}

/// [`spawn`] reporting into an existing health entry (a device that is
/// replaced keeps its place in the devices panel).
pub fn spawn_with_health(path: PathBuf, health: Arc<DeviceHealth>) -> RobotHandle {
    let (state_tx, state) = watch::channel(None);
    let (commands, rx) = mpsc::channel();
    let stop = Arc::new(AtomicBool::new(false));
    let handle = RobotHandle {
        state,
        commands,
        seq: Arc::new(AtomicU32::new(1)),
        health: health.clone(),
        stop: stop.clone(),
    };
    std::thread::spawn(move || run(path, health, state_tx, rx, stop));
    handle
}

fn run(
    path: PathBuf,
    health: Arc<DeviceHealth>,
    state: watch::Sender<Option<RobotState>>,
    commands: mpsc::Receiver<Command>,
    stop: Arc<AtomicBool>,
) {
    health.set_status(DeviceStatus::Connecting, "");
    let mut backoff = Duration::from_millis(100);
    while !stop.load(Ordering::Relaxed) {
        let mut port = match open_port(&path) {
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
        let result: std::io::Result<()> = (|| loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            while let Ok(command) = commands.try_recv() {
                port.write_all(command.encode().as_bytes())?;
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
                match Report::decode(&String::from_utf8_lossy(&line)) {
                    Ok(Report::Position {
                        time_ms,
                        insertion_mm,
                        rotation_deg,
                        flags,
                    }) => {
                        let now = Instant::now();
                        state.send_replace(Some(RobotState {
                            time_ms,
                            insertion_mm,
                            rotation_deg,
                            flags,
                            received_at: now,
                        }));
                        health.record_sample(now);
                    }
                    Ok(Report::Ack { .. }) => {}
                    Ok(Report::Nak { seq, reason }) => {
                        health.record_error(format!("robot refused command {seq}: {reason}"))
                    }
                    Err(e) => health.record_error(format!("malformed line from the robot: {e}")),
                }
            }
            if pending.len() > 4096 {
                health.record_error("no line end in 4 KiB from the robot; discarded");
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
