//! The plugins `serve` runs beside the shape sensor, gathered by a small
//! builder: each call starts one device's plugin and keeps its health and
//! channels; [`Plugins::attach`] wires them to the pipeline (sensing) and
//! to its published estimates (actuation).

use crate::pipeline::Pipeline;
use devices::health::DeviceHealth;
use devices::micarp::calibration::MicarpCalibration;
use devices::micarp::plugin::MicarpPlugin;
use devices::micarp::rotation::AngleSample;
use devices::reference::netft::ForceReading;
use devices::robot::controls::{OperatedRobot, RobotCommand, RobotControls};
use devices::tormag::plugin::{Haptic, HapticSettings};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tokio::sync::watch;

/// The running plugins and what the pipeline reads of them.
#[derive(Default)]
pub struct Plugins {
    /// Every device's health, the shape sensor's first.
    pub health: Vec<Arc<DeviceHealth>>,
    /// The wrist sensor's newest sample.
    pub wrist: Option<watch::Receiver<Option<AngleSample>>>,
    /// The haptic renderers, fed with the published estimates.
    haptics: Vec<Box<dyn Haptic>>,
    /// Readers of each haptic device's newest state, for the recorder.
    pub haptic_samplers: Vec<devices::tormag::plugin::HapticSampler>,
    /// The patient robot, gated by the published estimates.
    pub robot: Option<RobotControls>,
    /// A reference force sensor of its own, with its label.
    reference: Option<(&'static str, watch::Receiver<Option<ForceReading>>)>,
    /// A robot driven on its own port, kept alive until the server stops.
    operated: Option<OperatedRobot>,
    /// How the haptic renderers render (`PUT /api/v1/haptics`).
    pub haptics_settings: Option<Arc<watch::Sender<protocol::HapticsSettings>>>,
}

impl Plugins {
    pub fn new(health: Vec<Arc<DeviceHealth>>) -> Plugins {
        Plugins {
            health,
            ..Plugins::default()
        }
    }

    /// The MiCarp plugin on `addr` with `calibration`; returns the address
    /// it listens on.
    pub async fn micarp(
        &mut self,
        addr: SocketAddr,
        calibration: &MicarpCalibration,
    ) -> Result<SocketAddr, String> {
        let plugin = MicarpPlugin::bind(addr, calibration)
            .await
            .map_err(|e| format!("cannot bind MiCarp on udp {addr}: {e}"))?;
        let local = plugin.local_addr().map_err(|e| e.to_string())?;
        self.health.push(plugin.health());
        let (tx, rx) = watch::channel(None);
        tokio::spawn(plugin.run(tx));
        self.wrist = Some(rx);
        Ok(local)
    }

    /// A haptic renderer and its health.
    pub fn haptic(&mut self, health: Arc<DeviceHealth>, haptic: Box<dyn Haptic>) {
        self.health.push(health);
        self.haptics.push(haptic);
    }

    /// TorMag on the serial port at `port` (protocol TMG1).
    pub fn tormag(&mut self, port: PathBuf) {
        let handle = devices::tormag::plugin::spawn(port, HapticSettings::default());
        self.haptic_samplers.push(handle.sampler());
        self.haptic(handle.health.clone(), Box::new(handle));
    }

    /// The DC-motor renderer's driver on the serial port at `port` (DCM1).
    pub fn dc_motor(&mut self, port: PathBuf) {
        let handle = devices::tormag::dc_motor::spawn(
            port,
            devices::tormag::dc_motor::DcMotor::thesis(),
            HapticSettings::default(),
        );
        self.haptic_samplers.push(handle.sampler());
        self.haptic(handle.health.clone(), Box::new(handle));
    }

    /// A patient robot on a serial port of its own, driven by the console
    /// and the wrist through the interlock at `force_limit_n`.
    pub fn operated_robot(&mut self, port: PathBuf, force_limit_n: f64, catheter_length_mm: f64) {
        let controls = RobotControls::new(
            force_limit_n,
            true,
            RobotCommand {
                insertion_mm: 0.0,
                rotation_deg: 0.0,
            },
            catheter_length_mm,
        );
        let operated =
            devices::robot::controls::spawn_operated(port, controls.clone(), self.wrist.clone());
        self.health.push(operated.health.clone());
        self.robot = Some(controls);
        self.operated = Some(operated);
    }

    /// An ATI Net F/T at `addr` as the reference force sensor.
    pub async fn netft(&mut self, addr: SocketAddr) -> Result<(), String> {
        let plugin = devices::reference::netft::NetFtPlugin::connect(addr, Default::default())
            .await
            .map_err(|e| format!("--reference-netft {addr}: {e}"))?;
        self.health.push(plugin.health.clone());
        let (tx, rx) = watch::channel(None);
        tokio::spawn(plugin.run(tx));
        self.reference = Some(("reference sensor (ATI Net F/T)", rx));
        Ok(())
    }

    /// A recorded reference force (CSV) replayed at its timestamps.
    pub fn reference_csv(&mut self, path: &Path) -> Result<(), String> {
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| format!("{name}: cannot read: {e}"))?;
        let samples = devices::reference::csv::parse(&name, &text).map_err(|e| e.to_string())?;
        let sensor_health = DeviceHealth::new(
            devices::reference::netft::NETFT_ID,
            protocol::DeviceKind::ForceSensor,
            &format!("reference force (CSV recording): {name}"),
            std::time::Duration::from_secs(1),
        );
        self.health.push(sensor_health.clone());
        let (tx, rx) = watch::channel(None);
        tokio::spawn(devices::reference::csv::replay(samples, sensor_health, tx));
        self.reference = Some(("reference sensor (CSV recording)", rx));
        Ok(())
    }

    /// Wires the plugins to `pipeline`: the wrist, the robot and the
    /// reference sensor into its snapshots; the haptic renderers and the
    /// interlock onto its published estimates. Returns the pipeline and
    /// what must stay alive while it runs.
    pub fn attach(mut self, mut pipeline: Pipeline) -> (Pipeline, Option<OperatedRobot>) {
        let settings = self
            .haptics_settings
            .get_or_insert_with(|| Arc::new(watch::channel(crate::actuation::default_haptics()).0))
            .clone();
        for haptic in self.haptics {
            tokio::spawn(crate::actuation::render_haptics(
                haptic,
                pipeline.estimates(),
                settings.subscribe(),
            ));
        }
        if let Some(controls) = &self.robot {
            tokio::spawn(crate::actuation::gate_interlock(
                controls.clone(),
                pipeline.estimates(),
            ));
            pipeline = pipeline.with_robot(controls.clone());
        }
        if let Some(rx) = self.wrist {
            pipeline = pipeline.with_wrist(rx);
        }
        if let Some((label, rx)) = self.reference {
            pipeline = pipeline.with_reference(label, rx);
        }
        (pipeline, self.operated)
    }
}
