//! `cathsense simulate-device robot|tormag|dc-motor`: a simulated device on
//! a fresh pseudo-terminal, so that `serve --robot/--tormag/--dc-motor`
//! (and the lab's own scripts) can be tried without the hardware.

use clap::Args;
use devices::serial::PseudoTerminal;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A device `simulate-device` can stand in for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SimulatedDevice {
    /// The patient robot (CSR1).
    Robot,
    /// The TorMag brake (TMG1).
    Tormag,
    /// The DC-motor renderer's driver (DCM1).
    DcMotor,
}

impl SimulatedDevice {
    pub fn as_str(self) -> &'static str {
        match self {
            SimulatedDevice::Robot => "robot",
            SimulatedDevice::Tormag => "tormag",
            SimulatedDevice::DcMotor => "dc-motor",
        }
    }
}

#[derive(Debug, Args)]
pub struct SimulateDeviceArgs {
    /// The device to simulate.
    #[arg(value_enum)]
    pub device: SimulatedDevice,
    /// Robot: starting insertion, mm.
    #[arg(long, default_value_t = 40.0, value_name = "MM")]
    pub insertion: f64,
    /// DC motor: roller speed from the surgeon's pushing, rad/s.
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "RAD_S",
        allow_negative_numbers = true
    )]
    pub roller_speed: f64,
    /// TorMag: seed of the torque sensor's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(args: SimulateDeviceArgs) -> crate::error::Result<()> {
    if !args.insertion.is_finite() || args.insertion < 0.0 {
        return Err(format!(
            "--insertion must be an insertion in mm (>= 0), got {}",
            args.insertion
        )
        .into());
    }
    if !args.roller_speed.is_finite() {
        return Err(format!(
            "--roller-speed must be a speed in rad/s, got {}",
            args.roller_speed
        )
        .into());
    }
    let pty = PseudoTerminal::open().map_err(|e| format!("cannot open a pseudo-terminal: {e}"))?;
    let port = pty.master.try_clone().map_err(|e| e.to_string())?;
    let stop = Arc::new(AtomicBool::new(false));
    let device_stop = stop.clone();
    let thread = std::thread::spawn(move || match args.device {
        SimulatedDevice::Robot => sim::robot::serve_on(
            port,
            sim::robot::Robot::new(args.insertion, 0.0),
            device_stop,
        ),
        SimulatedDevice::Tormag => sim::tormag::serve_on(
            port,
            sim::tormag::TorMagDevice::new(
                devices::tormag::curve::TorqueCurve::mre40_published(),
                devices::tormag::control::design(),
                args.seed,
            ),
            device_stop,
        ),
        SimulatedDevice::DcMotor => sim::dc_motor::serve_on(
            port,
            sim::dc_motor::DcMotorDriver::new(
                devices::tormag::dc_motor::DcMotor::thesis(),
                args.roller_speed,
            ),
            device_stop,
        ),
    });
    // The one line on stdout: scripts and tests read the port here.
    println!(
        "simulated {} on {}",
        args.device.as_str(),
        pty.path.display()
    );
    let _ = std::io::stdout().flush();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))?;
    runtime.block_on(super::serve::shutdown_signal());
    stop.store(true, Ordering::Relaxed);
    let _ = thread.join();
    drop(pty);
    Ok(())
}
