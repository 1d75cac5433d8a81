//! A simulated DC-motor driver on the device side of a tty: the 1 kHz PI
//! current loop on the simulated motor ([`super::CurrentLoop`]), the
//! `DCM1` protocol, a status report every 5 ms and the 300 ms set-point
//! watchdog that disables the bridge.

use super::wire::{Command, Report, FLAG_DISABLED, FLAG_SATURATED, WATCHDOG_MS};
use super::{CurrentLoop, DcMotor};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Control periods between two status reports (200 Hz).
pub const REPORT_EVERY: u64 = 5;

#[derive(Debug, Clone)]
pub struct DcMotorDriver {
    pub current_loop: CurrentLoop,
    /// The roller's speed, rad/s (the surgeon pushing the catheter).
    pub roller_speed_rad_s: f64,
    reference_a: f64,
    enabled: bool,
    last_setpoint_ms: Option<u64>,
    now_ms: u64,
}

impl DcMotorDriver {
    pub fn new(motor: DcMotor, roller_speed_rad_s: f64) -> DcMotorDriver {
        DcMotorDriver {
            current_loop: CurrentLoop::new(motor),
            roller_speed_rad_s,
            reference_a: 0.0,
            enabled: false,
            last_setpoint_ms: None,
            now_ms: 0,
        }
    }

    /// Limit of the set-point the driver accepts, A (the motor's rating with
    /// margin: 2 A is 4 N on the 20 mm roller).
    pub const MAX_CURRENT_A: f64 = 3.0;

    pub fn handle(&mut self, command: Command) -> Report {
        match command {
            Command::Current { seq, current_ma } => {
                let current_a = current_ma * 1e-3;
                if current_a.abs() > Self::MAX_CURRENT_A {
                    return Report::Nak {
                        seq,
                        reason: format!(
                            "current {current_ma:.0} mA beyond the {:.0} mA limit",
                            Self::MAX_CURRENT_A * 1e3
                        ),
                    };
                }
                self.reference_a = current_a;
                self.enabled = true;
                self.last_setpoint_ms = Some(self.now_ms);
                Report::Ack { seq }
            }
            Command::Off { seq } => {
                self.enabled = false;
                self.reference_a = 0.0;
                Report::Ack { seq }
            }
        }
    }

    /// One 1 ms control period.
    pub fn step(&mut self) {
        self.now_ms += 1;
        if self
            .last_setpoint_ms
            .is_none_or(|t| self.now_ms - t > WATCHDOG_MS)
        {
            self.enabled = false;
        }
        let reference = if self.enabled { self.reference_a } else { 0.0 };
        self.current_loop.step(reference, self.roller_speed_rad_s);
    }

    pub fn report(&self) -> Report {
        let m = &self.current_loop;
        let mut flags = 0;
        if m.voltage_v.abs() >= m.motor.supply_v {
            flags |= FLAG_SATURATED;
        }
        if !self.enabled {
            flags |= FLAG_DISABLED;
        }
        let measured = (m.current_a / m.sensor_resolution_a).round() * m.sensor_resolution_a;
        Report::Status {
            time_ms: self.now_ms,
            current_ma: measured * 1e3,
            roller_speed_rad_s: self.roller_speed_rad_s,
            flags,
        }
    }
}

/// Runs the driver on the device side of a tty until `stop`
/// (`serial::serve_device`, 1 ms periods).
pub fn serve_on(port: std::fs::File, driver: DcMotorDriver, stop: Arc<AtomicBool>) {
    let driver = std::cell::RefCell::new(driver);
    let on_line = |line: &str| {
        match Command::decode(line) {
            Ok(command) => driver.borrow_mut().handle(command),
            Err(e) => Report::Nak {
                seq: 0,
                reason: e.to_string(),
            },
        }
        .encode()
    };
    let on_tick = |k: u64| {
        let mut driver = driver.borrow_mut();
        driver.step();
        k.is_multiple_of(REPORT_EVERY)
            .then(|| driver.report().encode())
    };
    let period_s = driver.borrow().current_loop.period_s;
    crate::serial::serve_device(port, period_s, &stop, on_line, on_tick);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_watchdog_disables_the_bridge_when_set_points_stop() {
        let mut d = DcMotorDriver::new(DcMotor::thesis(), 0.0);
        assert_eq!(
            d.handle(Command::Current {
                seq: 1,
                current_ma: 900.0
            }),
            Report::Ack { seq: 1 }
        );
        for _ in 0..100 {
            d.step();
        }
        assert!((d.current_loop.current_a - 0.9).abs() < 0.02);
        for _ in 0..300 {
            d.step();
        }
        assert!(
            d.current_loop.current_a.abs() < 0.02,
            "{}",
            d.current_loop.current_a
        );
        let Report::Status { flags, .. } = d.report() else {
            panic!()
        };
        assert_ne!(flags & FLAG_DISABLED, 0);
        assert!(matches!(
            d.handle(Command::Current {
                seq: 2,
                current_ma: 5000.0
            }),
            Report::Nak { seq: 2, .. }
        ));
    }
}
