//! A simulated DC-motor driver on the device side of a tty: the 1 kHz PI
//! current loop on the simulated motor ([`CurrentLoop`]), the
//! `DCM1` protocol, a status report every 5 ms and the 300 ms set-point
//! watchdog that disables the bridge.

use devices::tormag::dc_motor::wire::{
    Command, Report, FLAG_DISABLED, FLAG_SATURATED, WATCHDOG_MS,
};
use devices::tormag::dc_motor::DcMotor;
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
    crate::tty::serve_device(port, period_s, &stop, on_line, on_tick);
}

/// The 1 kHz current loop and the motor it drives (simulated).
#[derive(Debug, Clone)]
pub struct CurrentLoop {
    pub motor: DcMotor,
    pub period_s: f64,
    kp: f64,
    ki: f64,
    integral: f64,
    /// Motor current, A (the plant's state).
    pub current_a: f64,
    /// Sensor resolution, A.
    pub sensor_resolution_a: f64,
    /// The voltage applied in the last period, V.
    pub voltage_v: f64,
}

impl CurrentLoop {
    pub fn new(motor: DcMotor) -> CurrentLoop {
        let bandwidth = 2.0 * std::f64::consts::PI * 150.0;
        CurrentLoop {
            motor,
            period_s: 1e-3,
            // PI zero on the electrical pole R/L; crossover at `bandwidth`.
            kp: bandwidth * motor.inductance_h,
            ki: bandwidth * motor.resistance_ohm,
            integral: 0.0,
            current_a: 0.0,
            sensor_resolution_a: 0.01,
            voltage_v: 0.0,
        }
    }

    /// One control period towards `current_ref_a` with the roller turning
    /// at `roller_speed_rad_s`; returns the measured current.
    pub fn step(&mut self, current_ref_a: f64, roller_speed_rad_s: f64) -> f64 {
        let measured =
            (self.current_a / self.sensor_resolution_a).round() * self.sensor_resolution_a;
        let error = current_ref_a - measured;
        let unsaturated = self.kp * error + self.ki * (self.integral + error * self.period_s);
        let v = unsaturated.clamp(-self.motor.supply_v, self.motor.supply_v);
        if v == unsaturated {
            self.integral += error * self.period_s;
        }
        self.voltage_v = v;
        // Exact integration of the RL circuit over the period (the electrical
        // time constant, 0.1 ms, is shorter than the period).
        let m = &self.motor;
        let steady = (v - m.k_t * roller_speed_rad_s) / m.resistance_ohm;
        let decay = (-m.resistance_ohm / m.inductance_h * self.period_s).exp();
        self.current_a = steady + (self.current_a - steady) * decay;
        measured
    }

    /// The force the motor renders now, N.
    pub fn force_n(&self) -> f64 {
        self.motor.force_for_current(self.current_a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use devices::tormag::dc_motor::spawn;
    use devices::tormag::plugin::HapticSettings;
    use std::time::{Duration, Instant};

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

    #[test]
    fn the_current_loop_renders_a_force_step_quickly_and_holds_it_while_the_catheter_slides() {
        let mut lp = CurrentLoop::new(DcMotor::thesis());
        // 2 N on a 20 mm roller: 40 mNm, 0.97 A.
        let reference = lp.motor.current_for_force(2.0);
        assert!((reference - 0.9685).abs() < 1e-3, "{reference}");
        // The surgeon pushes at 10 mm/s: the roller turns at 0.5 rad/s.
        let w = 10.0 / 20.0;
        let mut within_2pct = None;
        for k in 0..200 {
            lp.step(reference, w);
            if within_2pct.is_none() && (lp.force_n() - 2.0).abs() < 0.04 {
                within_2pct = Some(k + 1);
            }
        }
        let settle_ms = within_2pct.expect("settles");
        assert!(settle_ms <= 10, "{settle_ms} ms to within 2 %");
        // The sensor's 10 mA counts bound the steady error (0.2 N per A).
        assert!((lp.force_n() - 2.0).abs() < 0.012, "{}", lp.force_n());
        // Down to zero: an active motor renders what TorMag cannot.
        for _ in 0..200 {
            lp.step(0.0, w);
        }
        assert!(lp.force_n().abs() < 0.012, "{}", lp.force_n());
    }

    /// The plugin and the simulated driver over a real pseudo-terminal.
    #[test]
    fn the_plugin_renders_set_points_and_releases_when_they_stop() {
        let pty = devices::serial::PseudoTerminal::open().unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let port = pty.master.try_clone().unwrap();
        let device_stop = stop.clone();
        // The surgeon pushes at 10 mm/s: the roller turns at 0.5 rad/s.
        let driver = DcMotorDriver::new(DcMotor::thesis(), 0.5);
        std::thread::spawn(move || serve_on(port, driver, device_stop));
        let motor = spawn(
            pty.path.clone(),
            DcMotor::thesis(),
            HapticSettings::default(),
        );
        let start = Instant::now();
        while start.elapsed() < Duration::from_millis(1200) {
            motor.render(1.5, true);
            std::thread::sleep(Duration::from_millis(30));
        }
        let s = motor.state.borrow().unwrap();
        assert!((s.force_n - 1.5).abs() < 0.03, "{s:?}");
        assert!((s.roller_speed_rad_s - 0.5).abs() < 1e-3, "{s:?}");
        // Estimates stop: after 200 ms it ramps down at 2 N/s, to zero.
        std::thread::sleep(Duration::from_millis(1200));
        let s = motor.state.borrow().unwrap();
        assert!(
            s.rendering_force_n.abs() < 1e-9 && s.force_n.abs() < 0.03,
            "{s:?}"
        );
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}
