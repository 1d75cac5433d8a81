//! What the server sees and sets of a patient robot, wherever it runs (on
//! the simulated rig or on a serial port of its own): the operator's target,
//! the insertion interlock fed by the pipeline's estimates, and the robot's
//! latest positions. [`spawn_operated`] drives a robot on a serial port from
//! the console's target and the surgeon's wrist (MiCarp), through the
//! interlock.

use super::interlock::{EstimateSample, Hold, Interlock};
use super::plugin as robot_plugin;
use crate::health::DeviceHealth;
use crate::micarp::rotation::AngleSample;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Insertion (mm) and rotation (deg) positions of the robot's two axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotCommand {
    pub insertion_mm: f64,
    pub rotation_deg: f64,
}

/// A robot target shared with whoever sets it (the console, over REST).
#[derive(Debug, Clone)]
pub struct SharedTarget(Arc<Mutex<RobotCommand>>);

impl SharedTarget {
    pub fn new(at: RobotCommand) -> SharedTarget {
        SharedTarget(Arc::new(Mutex::new(at)))
    }

    pub fn set(&self, target: RobotCommand) {
        *self.0.lock().expect("target lock") = target;
    }

    pub fn get(&self) -> RobotCommand {
        *self.0.lock().expect("target lock")
    }
}

/// The insertion interlock and the estimates it watches.
#[derive(Debug)]
pub struct Safety {
    pub interlock: Interlock,
    pub estimate: Option<EstimateSample>,
    /// The clock of `EstimateSample::t_s`.
    pub epoch: Instant,
    /// Resumes made without the console (the rig's scripted operator
    /// resumes a second after the cause clears, as a surgeon pressing resume
    /// would).
    pub resumes: u32,
    held_since: Option<f64>,
}

impl Safety {
    pub fn new(force_limit_n: f64) -> Safety {
        Safety {
            interlock: Interlock::new(force_limit_n, 0.5),
            estimate: None,
            epoch: Instant::now(),
            resumes: 0,
            held_since: None,
        }
    }

    pub fn now_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    /// A new estimate from the pipeline.
    pub fn report(&mut self, insertion_force_n: f64, valid: bool) {
        self.estimate = Some(EstimateSample {
            t_s: self.now_s(),
            insertion_force_n,
            valid,
        });
    }

    /// The operator's explicit resume.
    pub fn resume(&mut self) -> Result<(), Hold> {
        let now = self.now_s();
        self.interlock.resume(now, self.estimate)
    }

    /// The command to send for `requested` with the robot at `encoder`:
    /// insertion no deeper than the encoder while held. `auto_resume`
    /// resumes a second after the cause clears (the scripted operator only;
    /// a person resumes through the console).
    pub fn gate(
        &mut self,
        requested: RobotCommand,
        encoder: RobotCommand,
        auto_resume: bool,
    ) -> RobotCommand {
        let now = self.now_s();
        let insertion_mm = self.interlock.filter(
            now,
            self.estimate,
            requested.insertion_mm,
            encoder.insertion_mm,
        );
        if self.interlock.held().is_some() {
            let since = *self.held_since.get_or_insert(now);
            if auto_resume && now - since > 1.0 && self.resume().is_ok() {
                self.resumes += 1;
                self.held_since = None;
            }
        } else {
            self.held_since = None;
        }
        RobotCommand {
            insertion_mm,
            rotation_deg: requested.rotation_deg,
        }
    }
}

/// Largest rotation a target may ask for, either way from home, deg: three
/// turns, more than a cannulation needs; a catheter turned further winds up
/// torque along its length.
pub const MAX_ROTATION_DEG: f64 = 1080.0;

/// What the server may see and set of a running robot.
#[derive(Debug, Clone)]
pub struct RobotControls {
    /// The insertion interlock and the estimates it watches.
    pub safety: Arc<Mutex<Safety>>,
    /// Whether the console drives the robot (a scripted rig scenario does
    /// not).
    pub interactive: bool,
    /// The robot's target (interactive mode).
    pub target: SharedTarget,
    /// The latest (encoder, target) positions of the robot.
    pub robot: Arc<Mutex<Option<(RobotCommand, RobotCommand)>>>,
    /// Longest insertion the catheter allows, mm.
    pub max_insertion_mm: f64,
}

impl RobotControls {
    pub fn new(
        force_limit_n: f64,
        interactive: bool,
        start: RobotCommand,
        max_insertion_mm: f64,
    ) -> RobotControls {
        RobotControls {
            safety: Arc::new(Mutex::new(Safety::new(force_limit_n))),
            interactive,
            target: SharedTarget::new(start),
            robot: Arc::default(),
            max_insertion_mm,
        }
    }

    /// The encoder's inserted length, if the robot has reported.
    pub fn encoder_insertion_mm(&self) -> Option<f64> {
        self.robot
            .lock()
            .expect("robot lock")
            .map(|(encoder, _)| encoder.insertion_mm)
    }
}

/// How often [`spawn_operated`] sends the target, s.
pub const OPERATED_PERIOD: Duration = Duration::from_millis(20);

/// The surgeon's wrist turning the catheter: while grasped, the robot's
/// rotation target is its rotation at grasp-ON plus the wrist's increment
/// since (thesis Sec. 6.2); releasing and re-grasping allows successive
/// rotations; invalid samples and releases leave the target where it is.
#[derive(Debug, Default)]
pub struct WristFollower {
    at_grasp_deg: Option<f64>,
}

impl WristFollower {
    /// The rotation target after `sample`, from the current `target_deg`.
    pub fn follow(&mut self, sample: Option<&AngleSample>, target_deg: f64) -> f64 {
        match sample {
            Some(s) if s.grasp && s.valid => {
                let base = *self.at_grasp_deg.get_or_insert(target_deg);
                base + s.increment_deg
            }
            Some(s) if s.grasp => target_deg,
            _ => {
                self.at_grasp_deg = None;
                target_deg
            }
        }
    }
}

/// A robot driven by [`spawn_operated`]; dropping it stops the robot's
/// plugin and its driving thread.
pub struct OperatedRobot {
    pub health: Arc<DeviceHealth>,
    stop: Arc<AtomicBool>,
}

impl Drop for OperatedRobot {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Drives the robot on the serial port at `path`: every
/// [`OPERATED_PERIOD`] the console's target, its rotation moved by the
/// wrist when `wrist` is given, goes through the interlock (resumed only by
/// the operator) to the robot, and the encoder positions come back into
/// `controls`. The target starts where the robot first reports, so
/// connecting never moves it.
pub fn spawn_operated(
    path: PathBuf,
    controls: RobotControls,
    wrist: Option<watch::Receiver<Option<AngleSample>>>,
) -> OperatedRobot {
    let handle = robot_plugin::spawn(path);
    let health = handle.health.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let thread_stop = stop.clone();
    std::thread::spawn(move || {
        let mut follower = WristFollower::default();
        let mut last_sent = None;
        let mut encoder: Option<RobotCommand> = None;
        while !thread_stop.load(Ordering::Relaxed) {
            if let Some(s) = *handle.state.borrow() {
                let at = RobotCommand {
                    insertion_mm: s.insertion_mm,
                    rotation_deg: s.rotation_deg,
                };
                if encoder.is_none() {
                    controls.target.set(at);
                }
                encoder = Some(at);
            }
            if let Some(at) = encoder {
                let mut target = controls.target.get();
                if let Some(wrist) = &wrist {
                    let sample = *wrist.borrow();
                    let turned = follower.follow(sample.as_ref(), target.rotation_deg);
                    if turned != target.rotation_deg {
                        target.rotation_deg = turned;
                        controls.target.set(target);
                    }
                }
                let command = controls
                    .safety
                    .lock()
                    .expect("safety lock")
                    .gate(target, at, false);
                if last_sent != Some(command) {
                    handle.move_to(command.insertion_mm, command.rotation_deg);
                    last_sent = Some(command);
                }
                *controls.robot.lock().expect("robot lock") = Some((at, target));
            }
            std::thread::sleep(OPERATED_PERIOD);
        }
    });
    OperatedRobot { health, stop }
}

#[cfg(test)]
mod tests;
