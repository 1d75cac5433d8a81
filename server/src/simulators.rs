//! The simulated rig's own devices, attached from `sim` behind the real
//! plugins: the surgeon's MiCarp wristband over loopback UDP and the
//! console's TorMag on a pseudo-terminal.

use crate::plugins::Plugins;
use sim::rig::wrist::SharedRotation;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Seed of the simulated wristband's sensor noise and biases.
const WRISTBAND_SEED: u64 = 7;
/// Seed of the simulated TorMag's torque-sensor noise.
const TORMAG_SEED: u64 = 7;

/// The rig's surgeon wears a simulated wristband following `rotation`: its
/// datagrams go over loopback UDP to the real MiCarp plugin.
pub async fn wristband(plugins: &mut Plugins, rotation: SharedRotation) -> Result<(), String> {
    let band = sim::wristband::Wristband::default();
    let calibration = devices::micarp::calibration::calibrate(
        &sim::wristband::calibration_recording(&band, WRISTBAND_SEED),
    )
    .map_err(|e| format!("simulated wristband calibration: {e}"))?;
    let target = plugins
        .micarp("127.0.0.1:0".parse().expect("address"), &calibration)
        .await?;
    tracing::info!("simulated MiCarp wristband -> udp {target}");
    let stop = Arc::new(AtomicBool::new(false));
    std::thread::spawn(move || {
        if let Err(e) = sim::rig::wrist::run_wristband(target, rotation, WRISTBAND_SEED, stop) {
            tracing::error!("simulated wristband stopped: {e}");
        }
    });
    Ok(())
}

/// The rig's surgeon console has TorMag: a simulated device on a
/// pseudo-terminal behind the real serial plugin renders the estimate.
pub fn tormag(plugins: &mut Plugins) -> Result<(), String> {
    let pty = devices::serial::PseudoTerminal::open()
        .map_err(|e| format!("cannot open a pseudo-terminal for the simulated TorMag: {e}"))?;
    let port = pty.master.try_clone().map_err(|e| e.to_string())?;
    let device = sim::tormag::TorMagDevice::new(
        devices::tormag::curve::TorqueCurve::mre40_published(),
        devices::tormag::control::design(),
        TORMAG_SEED,
    );
    let stop = Arc::new(AtomicBool::new(false));
    std::thread::spawn(move || sim::tormag::serve_on(port, device, stop));
    plugins.tormag(pty.path.clone());
    Ok(())
}
