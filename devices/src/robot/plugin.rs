//! The patient robot's serial plugin: opens the port, streams the encoder
//! positions it reports (the inserted length feeds the shape fit), sends
//! position commands, and counts malformed lines and refused commands as
//! health errors. A port that cannot be opened, or goes away (unplugged),
//! is retried with exponential backoff (`serial::run_line_link`); a robot
//! that stops reporting shows as disconnected after 300 ms.

use super::wire::{Command, Report};
use crate::health::DeviceHealth;
use crate::serial::run_line_link;
use protocol::DeviceKind;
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
    let outgoing = || commands.try_iter().map(|c| c.encode()).collect();
    let on_line = |line: &str| match Report::decode(line) {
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
    };
    run_line_link(&path, &health, &stop, outgoing, on_line);
}
