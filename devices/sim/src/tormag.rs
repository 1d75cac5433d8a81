//! A simulated TorMag behind a serial line: the magnet-separation drive
//! identified in the thesis (Eq. 206, [`devices::tormag::control::Drive`]) under the
//! firmware's PID ([`devices::tormag::control::design`]) at 173 Hz between hard stops,
//! and a roller torque sensor reading the MRE's torque-separation curve
//! (Eq. 204) with 0.1 mNm noise. It speaks [`devices::tormag::wire`].

use devices::tormag::control::{Drive, Gains, PERIOD_S, V_MAX};
use devices::tormag::curve::TorqueCurve;
use devices::tormag::wire::{Command, Report, FLAG_LIMIT, FLAG_MOVING};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// The device's mechanics and firmware.
pub struct TorMagDevice {
    pub curve: TorqueCurve,
    gains: Gains,
    drive: Drive,
    start_mm: f64,
    pub separation_mm: f64,
    pub setpoint_mm: f64,
    integral: f64,
    previous_error: Option<f64>,
    rng: rand::rngs::StdRng,
    noise: Normal<f64>,
}

impl TorMagDevice {
    /// Parked at the widest separation.
    pub fn new(curve: TorqueCurve, gains: Gains, seed: u64) -> TorMagDevice {
        let start = curve.separation_max_mm;
        TorMagDevice {
            curve,
            gains,
            drive: Drive::default(),
            start_mm: start,
            separation_mm: start,
            setpoint_mm: start,
            integral: 0.0,
            previous_error: None,
            rng: rand::rngs::StdRng::seed_from_u64(seed),
            noise: Normal::new(0.0, 0.1).expect("sigma"),
        }
    }

    pub fn handle(&mut self, command: Command) -> Report {
        match command {
            Command::Separation { seq, separation_mm } => {
                let (lo, hi) = (self.curve.separation_min_mm, self.curve.separation_max_mm);
                if !(lo..=hi).contains(&separation_mm) {
                    return Report::Nak {
                        seq,
                        reason: format!("{separation_mm} mm outside {lo}-{hi} mm"),
                    };
                }
                self.setpoint_mm = separation_mm;
                Report::Ack { seq }
            }
            Command::Park { seq } => {
                self.setpoint_mm = self.curve.separation_max_mm;
                Report::Ack { seq }
            }
        }
    }

    /// One 173 Hz control period (the PID of `control`, on absolute mm).
    pub fn step(&mut self) {
        let error = self.separation_mm - self.setpoint_mm;
        let derivative = self.previous_error.map_or(0.0, |p| error - p);
        self.previous_error = Some(error);
        let g = self.gains;
        let unsaturated =
            g.kp * error + g.ki * PERIOD_S * (self.integral + error) + g.kd / PERIOD_S * derivative;
        let v = unsaturated.clamp(-V_MAX, V_MAX);
        if v == unsaturated {
            self.integral += error;
        }
        let relative = self.drive.step(v);
        let (lo, hi) = (self.curve.separation_min_mm, self.curve.separation_max_mm);
        self.separation_mm = (self.start_mm + relative).clamp(lo, hi);
    }

    /// The torque sensor, mNm.
    pub fn torque_mnm(&mut self) -> f64 {
        self.curve.torque_mnm(self.separation_mm) + self.noise.sample(&mut self.rng)
    }

    pub fn report(&mut self, time_ms: u64) -> Report {
        let mut flags = 0;
        if (self.separation_mm - self.setpoint_mm).abs() > 0.05 {
            flags |= FLAG_MOVING;
        }
        let (lo, hi) = (self.curve.separation_min_mm, self.curve.separation_max_mm);
        if self.separation_mm <= lo || self.separation_mm >= hi {
            flags |= FLAG_LIMIT;
        }
        Report::Status {
            time_ms,
            separation_mm: self.separation_mm,
            torque_mnm: self.torque_mnm(),
            flags,
        }
    }
}

/// Runs the device on the device side of a tty until `stop`: control and a
/// status report every 173 Hz period (`serial::serve_device`).
pub fn serve_on(port: std::fs::File, device: TorMagDevice, stop: Arc<AtomicBool>) {
    let device = std::cell::RefCell::new(device);
    let on_line = |line: &str| {
        match Command::decode(line) {
            Ok(command) => device.borrow_mut().handle(command),
            Err(e) => Report::Nak {
                seq: 0,
                reason: e.to_string(),
            },
        }
        .encode()
    };
    let on_tick = |k: u64| {
        let mut device = device.borrow_mut();
        device.step();
        Some(device.report((k as f64 * PERIOD_S * 1e3) as u64).encode())
    };
    crate::tty::serve_device(port, PERIOD_S, &stop, on_line, on_tick);
}
