//! A simulated patient robot behind a serial line: two axes (insertion,
//! rotation), each a motor and load (second-order plant with viscous
//! friction) under PID position control at 1 kHz, following a setpoint that
//! ramps to the commanded target within the axis's velocity and
//! acceleration limits; encoders quantise what it reports (0.01 mm,
//! 0.1 deg). It speaks [`devices::robot::wire`] on the device side of a tty.

use devices::robot::wire::{Command, Report, FLAG_ESTOP, FLAG_FAULT, FLAG_LIMIT, FLAG_MOVING};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// One axis's mechanics and controller.
#[derive(Debug, Clone)]
pub struct Axis {
    /// Travel, in the axis's unit (mm or deg).
    pub min: f64,
    pub max: f64,
    pub max_velocity: f64,
    pub max_acceleration: f64,
    /// Encoder count, unit.
    pub resolution: f64,
    /// Viscous friction over inertia, 1/s.
    pub damping_per_s: f64,
    /// PID gains on position error (1/s^2, 1/s^3, 1/s).
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Actuator limit as an acceleration, unit/s^2.
    pub max_drive: f64,
    position: f64,
    velocity: f64,
    setpoint: f64,
    setpoint_velocity: f64,
    target: f64,
    integral: f64,
}

impl Axis {
    /// Insertion: a 20 mm/s carriage with 0.01 mm encoder counts.
    pub fn insertion() -> Axis {
        Axis::new(0.0, 1000.0, 20.0, 200.0, 0.01)
    }

    /// Rotation: 180 deg/s with 0.1 deg counts, unlimited travel.
    pub fn rotation() -> Axis {
        Axis::new(-1e6, 1e6, 180.0, 1800.0, 0.1)
    }

    fn new(min: f64, max: f64, max_velocity: f64, max_acceleration: f64, resolution: f64) -> Axis {
        // Closed loop about 15 Hz, damping ratio 0.9 (PD), a slow integral.
        let wn = 2.0 * std::f64::consts::PI * 15.0;
        let damping_per_s = 8.0;
        Axis {
            min,
            max,
            max_velocity,
            max_acceleration,
            resolution,
            damping_per_s,
            kp: wn * wn,
            ki: 0.05 * wn * wn * wn,
            kd: 2.0 * 0.9 * wn - damping_per_s,
            max_drive: 20.0 * max_acceleration,
            position: 0.0,
            velocity: 0.0,
            setpoint: 0.0,
            setpoint_velocity: 0.0,
            target: 0.0,
            integral: 0.0,
        }
    }

    pub fn at(mut self, position: f64) -> Axis {
        (self.position, self.setpoint, self.target) = (position, position, position);
        self
    }

    pub fn set_target(&mut self, target: f64) -> bool {
        let limited = target.clamp(self.min, self.max);
        self.target = limited;
        limited == target
    }

    /// Holds where it is (e-stop): setpoint and target at the position.
    pub fn hold(&mut self) {
        (self.setpoint, self.target, self.setpoint_velocity) = (self.position, self.position, 0.0);
    }

    /// Encoder reading.
    pub fn encoder(&self) -> f64 {
        (self.position / self.resolution).round() * self.resolution
    }

    pub fn moving(&self) -> bool {
        self.velocity.abs() > 10.0 * self.resolution
            || (self.target - self.setpoint).abs() > self.resolution
    }

    /// One control period.
    pub fn step(&mut self, dt: f64) {
        // Trapezoidal setpoint towards the target.
        let error = self.target - self.setpoint;
        let stopping = self.setpoint_velocity.powi(2) / (2.0 * self.max_acceleration);
        let wanted = if error.abs() <= stopping + 1e-12 {
            0.0
        } else {
            error.signum() * self.max_velocity
        };
        let dv = (wanted - self.setpoint_velocity)
            .clamp(-self.max_acceleration * dt, self.max_acceleration * dt);
        self.setpoint_velocity += dv;
        self.setpoint += self.setpoint_velocity * dt;
        if (self.target - self.setpoint).abs() < self.max_acceleration * dt * dt
            && self.setpoint_velocity.abs() < self.max_acceleration * dt
        {
            (self.setpoint, self.setpoint_velocity) = (self.target, 0.0);
        }
        // PID on the encoder reading, drive saturated (with anti-windup).
        let e = self.setpoint - self.encoder();
        let drive_unsat = self.kp * e
            + self.ki * self.integral
            + self.kd * (self.setpoint_velocity - self.velocity);
        let drive = drive_unsat.clamp(-self.max_drive, self.max_drive);
        if drive == drive_unsat {
            self.integral += e * dt;
        }
        let acceleration = drive - self.damping_per_s * self.velocity;
        self.velocity += acceleration * dt;
        self.position = (self.position + self.velocity * dt).clamp(self.min, self.max);
    }
}

/// The robot: two axes, e-stop and fault state.
#[derive(Debug, Clone)]
pub struct Robot {
    pub insertion: Axis,
    pub rotation: Axis,
    pub estop: bool,
    pub at_limit: bool,
}

impl Robot {
    pub fn new(insertion_mm: f64, rotation_deg: f64) -> Robot {
        Robot {
            insertion: Axis::insertion().at(insertion_mm),
            rotation: Axis::rotation().at(rotation_deg),
            estop: false,
            at_limit: false,
        }
    }

    /// Handles one command; returns the reply.
    pub fn handle(&mut self, command: Command) -> Report {
        match command {
            Command::Move {
                seq,
                insertion_mm,
                rotation_deg,
            } => {
                if self.estop {
                    return Report::Nak {
                        seq,
                        reason: "e-stop active: send RESET".into(),
                    };
                }
                let within = self.insertion.set_target(insertion_mm)
                    & self.rotation.set_target(rotation_deg);
                self.at_limit = !within;
                Report::Ack { seq }
            }
            Command::Stop { seq } => {
                self.estop = true;
                self.insertion.hold();
                self.rotation.hold();
                Report::Ack { seq }
            }
            Command::Reset { seq } => {
                self.estop = false;
                Report::Ack { seq }
            }
        }
    }

    pub fn step(&mut self, dt: f64) {
        self.insertion.step(dt);
        self.rotation.step(dt);
    }

    pub fn report(&self, time_ms: u64) -> Report {
        let mut flags = 0;
        if self.insertion.moving() || self.rotation.moving() {
            flags |= FLAG_MOVING;
        }
        if self.estop {
            flags |= FLAG_ESTOP | FLAG_FAULT;
        }
        if self.at_limit {
            flags |= FLAG_LIMIT;
        }
        Report::Position {
            time_ms,
            insertion_mm: self.insertion.encoder(),
            rotation_deg: self.rotation.encoder(),
            flags,
        }
    }
}

/// Runs the robot on the device side of a tty until `stop`: 1 kHz control,
/// 100 Hz position reports, a reply to every command and a NAK for lines it
/// cannot read (`serial::serve_device`).
pub fn serve_on(device: std::fs::File, robot: Robot, stop: Arc<AtomicBool>) {
    let robot = std::cell::RefCell::new(robot);
    let on_line = |line: &str| {
        match Command::decode(line) {
            Ok(command) => robot.borrow_mut().handle(command),
            Err(e) => Report::Nak {
                seq: 0,
                reason: e.to_string(),
            },
        }
        .encode()
    };
    let on_tick = |k: u64| {
        let mut robot = robot.borrow_mut();
        robot.step(1e-3);
        k.is_multiple_of(10).then(|| robot.report(k).encode())
    };
    crate::tty::serve_device(device, 1e-3, &stop, on_line, on_tick);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_axis_reaches_its_target_within_its_limits_and_encoder_count() {
        let mut axis = Axis::insertion().at(100.0);
        axis.set_target(130.0);
        let dt = 1e-3;
        let mut fastest: f64 = 0.0;
        let mut t = 0.0;
        while t < 3.0 {
            axis.step(dt);
            fastest = fastest.max(axis.velocity.abs());
            t += dt;
        }
        assert!(
            (axis.encoder() - 130.0).abs() <= axis.resolution + 1e-9,
            "{}",
            axis.encoder()
        );
        // 30 mm at 20 mm/s: the carriage honours its speed limit (PID overshoot
        // of the setpoint velocity stays small).
        assert!(fastest < 1.1 * axis.max_velocity, "{fastest} mm/s");
        assert!(!axis.moving());
    }

    #[test]
    fn estop_holds_and_refuses_moves_until_reset() {
        let mut robot = Robot::new(50.0, 0.0);
        robot.handle(Command::Move {
            seq: 1,
            insertion_mm: 80.0,
            rotation_deg: 90.0,
        });
        for _ in 0..300 {
            robot.step(1e-3);
        }
        robot.handle(Command::Stop { seq: 2 });
        let held = robot.insertion.position;
        for _ in 0..1000 {
            robot.step(1e-3);
        }
        assert!(
            (robot.insertion.position - held).abs() < 0.5,
            "coasted to {}",
            robot.insertion.position
        );
        assert!(matches!(
            robot.handle(Command::Move {
                seq: 3,
                insertion_mm: 90.0,
                rotation_deg: 0.0
            }),
            Report::Nak { seq: 3, .. }
        ));
        robot.handle(Command::Reset { seq: 4 });
        assert_eq!(
            robot.handle(Command::Move {
                seq: 5,
                insertion_mm: 90.0,
                rotation_deg: 0.0
            }),
            Report::Ack { seq: 5 }
        );
        // Beyond the travel: clamped and flagged.
        robot.handle(Command::Move {
            seq: 6,
            insertion_mm: 2000.0,
            rotation_deg: 0.0,
        });
        let Report::Position { flags, .. } = robot.report(0) else {
            panic!()
        };
        assert!(flags & FLAG_LIMIT != 0);
    }
}
