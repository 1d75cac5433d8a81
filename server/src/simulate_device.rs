//! `cathsense simulate-device robot|tormag|dc-motor`: a simulated device on
//! a fresh pseudo-terminal, so that `serve --robot/--tormag/--dc-motor`
//! (and the lab's own scripts) can be tried without the hardware.

use crate::cli::SimulateDeviceArgs;
use devices::serial::PseudoTerminal;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

pub const DEVICES: [&str; 3] = ["robot", "tormag", "dc-motor"];

pub fn run(args: SimulateDeviceArgs) -> Result<(), String> {
    if !DEVICES.contains(&args.device.as_str()) {
        return Err(format!(
            "unknown device `{}` (available: {})",
            args.device,
            DEVICES.join(", ")
        ));
    }
    if !args.insertion.is_finite() || args.insertion < 0.0 {
        return Err(format!(
            "--insertion must be an insertion in mm (>= 0), got {}",
            args.insertion
        ));
    }
    if !args.roller_speed.is_finite() {
        return Err(format!(
            "--roller-speed must be a speed in rad/s, got {}",
            args.roller_speed
        ));
    }
    let pty = PseudoTerminal::open().map_err(|e| format!("cannot open a pseudo-terminal: {e}"))?;
    let port = pty.master.try_clone().map_err(|e| e.to_string())?;
    let stop = Arc::new(AtomicBool::new(false));
    let device_stop = stop.clone();
    let device = args.device.clone();
    let thread = std::thread::spawn(move || match device.as_str() {
        "robot" => sim::robot::serve_on(
            port,
            sim::robot::Robot::new(args.insertion, 0.0),
            device_stop,
        ),
        "tormag" => sim::tormag::serve_on(
            port,
            sim::tormag::TorMagDevice::new(
                devices::tormag::curve::TorqueCurve::mre40_published(),
                devices::tormag::control::design(),
                args.seed,
            ),
            device_stop,
        ),
        _ => sim::dc_motor::serve_on(
            port,
            sim::dc_motor::DcMotorDriver::new(
                devices::tormag::dc_motor::DcMotor::thesis(),
                args.roller_speed,
            ),
            device_stop,
        ),
    });
    // The one line on stdout: scripts and tests read the port here.
    println!("simulated {} on {}", args.device, pty.path.display());
    let _ = std::io::stdout().flush();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))?;
    runtime.block_on(crate::serve::shutdown_signal());
    stop.store(true, Ordering::Relaxed);
    let _ = thread.join();
    drop(pty);
    Ok(())
}
