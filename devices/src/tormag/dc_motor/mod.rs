//! The active alternative to TorMag (thesis Sec. 3.3.3): a DC motor on a
//! 40 mm roller renders the force as a torque T = F r (r = 20 mm), its
//! current held by a PI loop at 1 kHz on a current sensor (the thesis used a
//! Faulhaber 3242-024CR, k_T = 41.3 mNm/A, and a Phidgets 1122 sensor).
//!
//! The motor is modelled as L di/dt = V - R i - k_e w with k_e = k_T (SI),
//! w the roller speed the surgeon's pushing gives (v / r). R and L are
//! assumptions (typical of a 24 V coreless motor of that size, stated here
//! because the thesis gives neither): 1.9 Ohm, 0.2 mH. The PI is designed by
//! pole-zero cancellation of the electrical pole for a 150 Hz current loop,
//! and saturates at the 24 V supply with anti-windup. Unlike TorMag it can
//! render down to zero force, and it must keep current flowing to render any.
//!
//! - [`wire`]: the driver's serial protocol (`DCM1`): current set-points
//!   out, measured current and roller speed back, a 300 ms watchdog.
//!   behind a tty.
//! - [`spawn`]: the serial plugin, with TorMag's ramps and fall-back
//!   ([`super::plugin::RenderPacer`]) down to 0 N.

pub mod wire;

use super::plugin::{HapticChannels, HapticHandle, HapticSettings, RenderPacer, Renderer};
use crate::health::DeviceHealth;
use crate::serial::run_line_link;
use protocol::DeviceKind;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use wire::{Command, Report, FLAG_FAULT};

/// Motor constants and the roller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DcMotor {
    /// Torque constant, N*m/A (= back-EMF constant, V*s/rad).
    pub k_t: f64,
    pub resistance_ohm: f64,
    pub inductance_h: f64,
    pub supply_v: f64,
    pub roller_radius_mm: f64,
}

impl DcMotor {
    /// The thesis's motor (k_T 41.3 mNm/A) on its 40 mm roller.
    pub fn thesis() -> DcMotor {
        DcMotor {
            k_t: 41.3e-3,
            resistance_ohm: 1.9,
            inductance_h: 0.2e-3,
            supply_v: 24.0,
            roller_radius_mm: 20.0,
        }
    }

    /// Current for a force on the catheter, A.
    pub fn current_for_force(&self, force_n: f64) -> f64 {
        force_n * self.roller_radius_mm * 1e-3 / self.k_t
    }

    /// Force on the catheter for a motor current, N.
    pub fn force_for_current(&self, current_a: f64) -> f64 {
        current_a * self.k_t / (self.roller_radius_mm * 1e-3)
    }
}

/// What the DC-motor driver last reported, and what the plugin asked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DcMotorState {
    pub current_a: f64,
    /// Force on the catheter from the measured current, N.
    pub force_n: f64,
    /// The force being rendered after the ramps, N.
    pub rendering_force_n: f64,
    /// The roller's speed (the surgeon's pushing), rad/s.
    pub roller_speed_rad_s: f64,
    pub flags: u32,
    pub received_at: Instant,
}

impl crate::tormag::plugin::HapticSample for DcMotorState {
    fn sample_json(&self) -> serde_json::Value {
        serde_json::json!({
            "current_a": self.current_a,
            "measured_force_n": self.force_n,
            "rendering_force_n": self.rendering_force_n,
            "roller_speed_rad_s": self.roller_speed_rad_s,
            "flags": self.flags,
        })
    }
}

pub const DC_MOTOR_ID: &str = "dc-motor";

pub type DcMotorHandle = HapticHandle<DcMotorState>;

/// Starts the DC-motor plugin on the driver's serial port at `path`: each
/// link cycle the force to render (ramps and fall-back as TorMag's, floor
/// 0 N) becomes a current set-point I = F r / k_T.
pub fn spawn(path: PathBuf, motor: DcMotor, settings: HapticSettings) -> DcMotorHandle {
    let health = DeviceHealth::new(
        DC_MOTOR_ID,
        DeviceKind::HapticBrake,
        &format!("DC-motor haptic renderer, serial {}", path.display()),
        Duration::from_millis(300),
    );
    let (handle, channels) = DcMotorHandle::new(health.clone());
    let HapticChannels {
        setpoint,
        state,
        stop,
    } = channels;
    std::thread::spawn(move || {
        let pacer = std::cell::RefCell::new(RenderPacer::new(Renderer::with_floor(settings, 0.0)));
        let seq = std::cell::Cell::new(0u32);
        let outgoing = || {
            let now = Instant::now();
            let mut pacer = pacer.borrow_mut();
            let force = pacer.force_n(now, *setpoint.borrow());
            let current_ma = motor.current_for_force(force) * 1e3;
            if pacer.should_send(current_ma, 1.0, now) {
                seq.set(seq.get().wrapping_add(1));
                vec![Command::Current {
                    seq: seq.get(),
                    current_ma,
                }
                .encode()]
            } else {
                Vec::new()
            }
        };
        let on_line = |line: &str| match Report::decode(line) {
            Ok(Report::Status {
                current_ma,
                roller_speed_rad_s,
                flags,
                ..
            }) => {
                let now = Instant::now();
                pacer.borrow_mut().reported(now);
                let current_a = current_ma * 1e-3;
                state.send_replace(Some(DcMotorState {
                    current_a,
                    force_n: motor.force_for_current(current_a),
                    rendering_force_n: pacer.borrow().renderer.rendering_n,
                    roller_speed_rad_s,
                    flags,
                    received_at: now,
                }));
                if flags & FLAG_FAULT != 0 {
                    health.record_error("the motor driver reports a fault");
                } else {
                    health.record_sample(now);
                }
            }
            Ok(Report::Ack { .. }) => {}
            Ok(Report::Nak { seq, reason }) => {
                health.record_error(format!("the motor driver refused {seq}: {reason}"))
            }
            Err(e) => health.record_error(format!("malformed line from the motor driver: {e}")),
        };
        run_line_link(&path, &health, &stop, outgoing, on_line);
    });
    handle
}
