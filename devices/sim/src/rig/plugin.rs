//! The simulated rig as a live shape sensor for `cathsense serve`: the
//! scenario runs in real time on a thread of its own, its cameras render
//! each frame, the real stereo pipeline turns the images into the frame the
//! pipeline receives, and the simulated Mini40 under the phantom is the
//! reference force sensor. When the operator has reached the target (and
//! held two seconds) the run starts again with the next seed.
//!
//! The cameras render 1080p as `cathsense simulate` does (the sensor noise
//! is drawn from a quantile table, so a pair costs a few milliseconds;
//! `cargo bench -p sim` measures it); a smaller size is a setting.

use super::cameras::RigCameras;
use super::catheter_sim::{CatheterInPhantom, Friction, SimConfig, TipCurve};
use super::phantom::{self, Phantom};
use super::scenario::{OperatorConfig, RobotAxes, RobotCommand, ScenarioRun, SCENARIOS};
use super::wrist::SharedRotation;
use crate::robot::{serve_on, Robot};
use devices::health::DeviceHealth;
use devices::input::TruthRecord;
use devices::replay::Reading;
use devices::robot::plugin::{self as robot_plugin, RobotHandle};
use devices::serial::PseudoTerminal;
use devices::shape_sensor::ShapeSensor;
use estimators::catheter::Catheter;
use protocol::{DeviceKind, DeviceStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Device id of the rig's cameras (the shape sensor).
pub const RIG_CAMERAS_ID: &str = "rig-cameras";
/// Device id of the rig's reference force sensor.
pub const RIG_REFERENCE_ID: &str = "rig-reference";

/// The scenarios' catheter shape: a 60 deg curve over the distal 30 mm (a
/// vertebral/multipurpose-like guide catheter tip).
pub const SCENARIO_TIP: TipCurve = TipCurve {
    length_mm: 30.0,
    angle_deg: 60.0,
};
/// The rig's mode where the console drives the robot.
pub const INTERACTIVE: &str = "interactive";

pub use devices::robot::controls::{RobotControls, Safety};

/// Insertion at the start of a run, mm (the catheter through the introducer).
pub const START_INSERTION_MM: f64 = 40.0;

/// If the rig falls this far behind real time, it restarts its clock.
const MAX_LAG: Duration = Duration::from_millis(500);

#[derive(Debug, Clone)]
pub struct RigSettings {
    pub scenario: String,
    pub seed: u64,
    pub rate_hz: f64,
    pub width_px: u32,
    pub height_px: u32,
    pub friction: Friction,
    pub catheter: Catheter,
    /// The interlock's insertion-force limit, N.
    pub force_limit_n: f64,
}

/// The rig's phantom as a lab would have registered it to the imaging: the
/// default registration error (`registration`) drawn with the rig's first
/// seed; what the live estimator is told, never the phantom itself.
pub fn registered_vessels() -> Phantom {
    use super::registration::{
        RegistrationError, DEFAULT_ROTATION_RMS_DEG, DEFAULT_TRANSLATION_RMS_MM,
    };
    let error = RegistrationError::draw(
        RigSettings::DEFAULT_SEED,
        DEFAULT_TRANSLATION_RMS_MM,
        DEFAULT_ROTATION_RMS_DEG,
    );
    Phantom::from_spec(
        "registered thesis-aorta",
        error.registered(&phantom::thesis().spec),
    )
    .expect("a rigidly moved phantom is valid")
}

/// The friction of the rig's phantom (`serve`'s estimator takes its
/// kinetic coefficient unless told another).
pub const PHANTOM_FRICTION: Friction = Friction::DRY;

impl RigSettings {
    /// The first run's seed (each arrival takes the next).
    pub const DEFAULT_SEED: u64 = 1;

    pub fn new(scenario: &str, catheter: Catheter) -> Result<RigSettings, String> {
        if !SCENARIOS.contains(&scenario) && scenario != INTERACTIVE {
            return Err(format!(
                "--rig: unknown scenario `{scenario}` (valid: {}, {INTERACTIVE})",
                SCENARIOS.join(", ")
            ));
        }
        Ok(RigSettings {
            scenario: scenario.into(),
            seed: Self::DEFAULT_SEED,
            rate_hz: 30.0,
            width_px: 1920,
            height_px: 1080,
            friction: PHANTOM_FRICTION,
            catheter,
            force_limit_n: 2.5,
        })
    }

    /// The rig's simulation settings for its scenarios.
    pub fn sim_config(&self) -> SimConfig {
        SimConfig {
            friction: self.friction,
            tip_curve: Some(SCENARIO_TIP),
            ..SimConfig::default()
        }
    }

    /// A fresh scenario run with `seed` (interactive: the console's target
    /// drives the robot).
    pub fn scenario_run(&self, phantom: &Arc<Phantom>, seed: u64) -> Result<ScenarioRun, String> {
        let sim = CatheterInPhantom::new(
            phantom.clone(),
            &self.catheter,
            self.sim_config(),
            START_INSERTION_MM,
        )
        .map_err(|e| e.to_string())?;
        let script = if self.scenario == INTERACTIVE {
            "aa"
        } else {
            &self.scenario
        };
        ScenarioRun::new(sim, script, OperatorConfig::default(), self.rate_hz, seed)
            .map_err(|e| e.to_string())
    }
}

/// The serial patient robot as the rig's actuator: commands go out over the
/// tty, the catheter gets the encoder positions that come back.
struct SerialRobot {
    handle: RobotHandle,
    safety: Arc<std::sync::Mutex<Safety>>,
    /// The scripted operator resumes by itself; the console must.
    auto_resume: bool,
    last_sent: Option<RobotCommand>,
    last_seen: RobotCommand,
    _device: std::thread::JoinHandle<()>,
    stop: Arc<AtomicBool>,
}

impl SerialRobot {
    /// A simulated robot at `at` on a fresh pseudo-terminal, and the real
    /// serial plugin on it.
    fn start(
        at: RobotCommand,
        health: Arc<DeviceHealth>,
        safety: Arc<std::sync::Mutex<Safety>>,
        auto_resume: bool,
    ) -> std::io::Result<SerialRobot> {
        let pty = PseudoTerminal::open()?;
        let stop = Arc::new(AtomicBool::new(false));
        let device = pty.master.try_clone()?;
        let device_stop = stop.clone();
        let robot = Robot::new(at.insertion_mm, at.rotation_deg);
        let thread = std::thread::spawn(move || serve_on(device, robot, device_stop));
        let handle = robot_plugin::spawn_with_health(pty.path.clone(), health);
        Ok(SerialRobot {
            handle,
            safety,
            auto_resume,
            last_sent: None,
            last_seen: at,
            _device: thread,
            stop,
        })
    }
}

impl Drop for SerialRobot {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

impl RobotAxes for SerialRobot {
    fn drive(&mut self, command: RobotCommand, _dt_s: f64) -> RobotCommand {
        let command = self.safety.lock().expect("safety lock").gate(
            command,
            self.last_seen,
            self.auto_resume,
        );
        if self.last_sent != Some(command) {
            self.handle
                .move_to(command.insertion_mm, command.rotation_deg);
            self.last_sent = Some(command);
        }
        if let Some(state) = *self.handle.state.borrow() {
            self.last_seen = RobotCommand {
                insertion_mm: state.insertion_mm,
                rotation_deg: state.rotation_deg,
            };
        }
        self.last_seen
    }
}

/// The live simulated rig.
pub struct RigPlugin {
    settings: RigSettings,
    phantom: Arc<Phantom>,
    cameras_health: Arc<DeviceHealth>,
    reference_health: Arc<DeviceHealth>,
    robot_health: Arc<DeviceHealth>,
    rotation: SharedRotation,
    controls: RobotControls,
}

impl RigPlugin {
    pub fn controls(&self) -> RobotControls {
        self.controls.clone()
    }

    /// The robot's catheter rotation, for the simulated surgeon's wrist.
    pub fn rotation(&self) -> SharedRotation {
        self.rotation.clone()
    }

    pub fn new(settings: RigSettings) -> RigPlugin {
        let cameras_health = DeviceHealth::new(
            RIG_CAMERAS_ID,
            DeviceKind::ShapeSensor,
            &format!(
                "simulated rig: scenario {}, cameras {}x{} -> stereo pipeline",
                settings.scenario, settings.width_px, settings.height_px
            ),
            Duration::from_secs(1),
        );
        let reference_health = DeviceHealth::new(
            RIG_REFERENCE_ID,
            DeviceKind::ForceSensor,
            "simulated rig: ATI Mini40 under the phantom",
            Duration::from_secs(1),
        );
        let settings_interactive = settings.scenario == INTERACTIVE;
        let settings_force_limit = settings.force_limit_n;
        let max_insertion = settings.catheter.length_mm;
        RigPlugin {
            settings,
            phantom: Arc::new(phantom::thesis()),
            cameras_health,
            reference_health,
            robot_health: robot_plugin::robot_health(
                "pseudo-terminal (simulated robot, re-homed each run)",
            ),
            rotation: SharedRotation::default(),
            controls: RobotControls::new(
                settings_force_limit,
                settings_interactive,
                RobotCommand {
                    insertion_mm: START_INSERTION_MM,
                    rotation_deg: 0.0,
                },
                max_insertion,
            ),
        }
    }

    fn run_blocking(self, out: watch::Sender<Option<Reading>>) {
        for health in [&self.cameras_health, &self.reference_health] {
            health.set_status(DeviceStatus::Connecting, "");
        }
        let dt = 1.0 / self.settings.rate_hz;
        let port_direction = self.phantom.port_direction;
        let mut clock_start = Instant::now();
        let mut frame_count = 0u64;
        let mut t_offset = 0.0;
        let mut seed = self.settings.seed;
        let cameras = match RigCameras::new(
            &self.phantom,
            self.settings.width_px,
            self.settings.height_px,
            seed,
        ) {
            Ok(c) => c,
            Err(e) => {
                self.cameras_health
                    .set_status(DeviceStatus::Fault, e.to_string());
                return;
            }
        };
        loop {
            let run = match self.settings.scenario_run(&self.phantom, seed) {
                Ok(run) => run,
                Err(e) => {
                    self.cameras_health.set_status(DeviceStatus::Fault, e);
                    return;
                }
            };
            let start = RobotCommand {
                insertion_mm: START_INSERTION_MM,
                rotation_deg: 0.0,
            };
            let robot = match SerialRobot::start(
                start,
                self.robot_health.clone(),
                self.controls.safety.clone(),
                !self.controls.interactive,
            ) {
                Ok(robot) => robot,
                Err(e) => {
                    self.robot_health
                        .set_status(DeviceStatus::Fault, format!("pseudo-terminal: {e}"));
                    return;
                }
            };
            let mut run = run.with_robot(Box::new(robot));
            if self.controls.interactive {
                self.controls.target.set(start);
                run.operator = run.operator.manual(self.controls.target.clone());
            }
            let mut sensor = match cameras.sensor() {
                Ok(s) => s,
                Err(e) => {
                    self.cameras_health
                        .set_status(DeviceStatus::Fault, e.to_string());
                    return;
                }
            };
            let mut held = 0.0;
            let mut previews_due = vision::preview::PreviewClock::default();
            loop {
                let frame = match run.next_frame() {
                    Ok(f) => f,
                    Err(e) => {
                        self.cameras_health
                            .record_error(format!("simulation: {e}; restarting"));
                        break;
                    }
                };
                let t_s = t_offset + frame.t_s;
                self.rotation.set_deg(frame.command.rotation_deg);
                *self.controls.robot.lock().expect("robot lock") =
                    Some((frame.robot, frame.command));
                let rendered = cameras.render(
                    t_s,
                    &frame.state.centerline_mm,
                    None,
                    self.settings.catheter.outer_diameter_mm,
                    seed.wrapping_mul(1_000_003).wrapping_add(frame_count),
                );
                // The rig renders ahead of time and delivers each frame when
                // it is due; as a camera pipeline its latency is the sensing
                // (segmentation and triangulation), timed here.
                let sensing_started = Instant::now();
                let mut previews = None;
                let sensed = rendered.map_err(|e| e.to_string()).and_then(|pair| {
                    let frame = sensor.frame(&pair).map_err(|e| e.to_string())?;
                    if previews_due.due(t_s) {
                        previews = sensor.previews(&pair).ok().map(Arc::new);
                    }
                    Ok(frame)
                });
                let sensing = sensing_started.elapsed();
                // Real time: the frame is due `t_s` after the clock started.
                let mut deadline = clock_start + Duration::from_secs_f64(t_s);
                let now = Instant::now();
                if now > deadline + MAX_LAG {
                    clock_start += now - deadline;
                    deadline = now;
                }
                std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
                let delivered_at = Instant::now();
                match sensed {
                    Ok(mut sensed) => {
                        sensed.t_s = t_s;
                        // The inserted length the robot's encoder reports.
                        sensed.inserted_length_mm = Some(frame.robot.insertion_mm);
                        frame_count += 1;
                        let reading = frame.reference_n;
                        out.send_replace(Some(Reading {
                            source_id: RIG_CAMERAS_ID,
                            frame: Arc::new(sensed),
                            reference: Some(TruthRecord {
                                t_s,
                                insertion_force_n: reading.norm(),
                                base_force_n: reading.into(),
                                axial_force_n: reading.dot(&port_direction),
                            }),
                            frame_count,
                            delivered_at,
                            captured_at: delivered_at - sensing,
                            previews,
                        }));
                        self.cameras_health.record_sample(delivered_at);
                        self.reference_health.record_sample(delivered_at);
                    }
                    Err(e) => self.cameras_health.record_error(format!("stereo: {e}")),
                }
                if out.is_closed() {
                    return;
                }
                if run.operator.arrived() {
                    held += dt;
                    if held >= 2.0 {
                        break;
                    }
                }
            }
            t_offset += run.t_s;
            seed += 1;
        }
    }
}

impl ShapeSensor for RigPlugin {
    fn health(&self) -> Vec<Arc<DeviceHealth>> {
        vec![
            self.cameras_health.clone(),
            self.reference_health.clone(),
            self.robot_health.clone(),
        ]
    }

    /// The rig's cameras as the stereo pipeline models them (its
    /// calibration is exact: the simulated cameras are pinholes).
    fn calibration(&self) -> Option<serde_json::Value> {
        let cameras = RigCameras::new(
            &self.phantom,
            self.settings.width_px,
            self.settings.height_px,
            self.settings.seed,
        )
        .ok()?;
        Some(serde_json::json!({
            "left": cameras.left, "right": cameras.right, "psi": cameras.psi,
            "ports_px": cameras.ports_px, "model": "pinhole (the rig's exact cameras)",
        }))
    }

    fn spawn(self: Box<Self>, out: watch::Sender<Option<Reading>>) -> tokio::task::JoinHandle<()> {
        tokio::task::spawn_blocking(move || self.run_blocking(out))
    }
}
