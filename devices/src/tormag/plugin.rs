//! TorMag's serial plugin: renders the latest force estimate in the
//! surgeon's hand. Each loop it plans the separation for the force to
//! render (Eq. 204 inverted, [`super::curve::TorqueCurve::plan`]) and sends
//! it; the device's separation and torque come back.
//!
//! Safety: the force actually rendered moves towards
//! the desired one at bounded rates (4 N/s up, 2 N/s down), so it never
//! jumps, not even on (re)connection, where it starts from the lowest
//! renderable force. When estimates stop (older than 200 ms) or the
//! estimator reports an invalid frame, the desired force becomes the lowest
//! renderable one (about 0.5 N on the MRE-40 device) and the brake ramps
//! there. That floor is not a safe state by itself: the robot's insertion
//! interlock (`robot::interlock`) holds insertion on the same conditions.

use super::curve::TorqueCurve;
use super::wire::{Command, Report};
use crate::health::DeviceHealth;
use crate::serial::run_line_link;
use protocol::DeviceKind;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

pub const TORMAG_ID: &str = "tormag";

/// A force to render, as the estimator produced it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceSetpoint {
    pub force_n: f64,
    pub valid: bool,
    pub at: Instant,
}

/// What TorMag last reported, and what the plugin asked of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorMagState {
    pub separation_mm: f64,
    pub torque_mnm: f64,
    /// The force the measured torque renders, N.
    pub measured_force_n: f64,
    /// The force the plugin is rendering now (after the ramps), N.
    pub rendering_force_n: f64,
    pub flags: u32,
    pub received_at: Instant,
}

#[derive(Debug, Clone)]
pub struct HapticSettings {
    pub curve: TorqueCurve,
    pub stale_after: Duration,
    pub ramp_up_n_per_s: f64,
    pub ramp_down_n_per_s: f64,
}

impl Default for HapticSettings {
    fn default() -> Self {
        HapticSettings {
            curve: TorqueCurve::mre40_published(),
            stale_after: Duration::from_millis(200),
            ramp_up_n_per_s: 4.0,
            ramp_down_n_per_s: 2.0,
        }
    }
}

/// The force to render after `dt` given the set-point: the pure safety logic.
#[derive(Debug, Clone)]
pub struct Renderer {
    pub settings: HapticSettings,
    pub floor_n: f64,
    pub rendering_n: f64,
}

impl Renderer {
    pub fn new(settings: HapticSettings) -> Renderer {
        let floor_n = settings.curve.plan(0.0).rendered_force_n;
        Renderer {
            settings,
            floor_n,
            rendering_n: floor_n,
        }
    }

    /// A renderer whose lowest force is `floor_n` (0 for an active motor).
    pub fn with_floor(settings: HapticSettings, floor_n: f64) -> Renderer {
        Renderer {
            settings,
            floor_n,
            rendering_n: floor_n,
        }
    }

    /// Back to the floor (a new connection).
    pub fn reset(&mut self) {
        self.rendering_n = self.floor_n;
    }

    pub fn update(&mut self, now: Instant, setpoint: Option<ForceSetpoint>, dt_s: f64) -> f64 {
        let desired = match setpoint {
            Some(s) if s.valid && now.duration_since(s.at) <= self.settings.stale_after => {
                s.force_n.max(self.floor_n)
            }
            _ => self.floor_n,
        };
        let up = self.settings.ramp_up_n_per_s * dt_s;
        let down = self.settings.ramp_down_n_per_s * dt_s;
        self.rendering_n += (desired - self.rendering_n).clamp(-down, up);
        self.rendering_n
    }
}

/// The host side of a haptic link, shared by TorMag and the DC motor: the
/// [`Renderer`] stepped at each link cycle, back to the floor when the
/// device has not reported within `stale_after` (a new or silent
/// connection), and the set-point re-sent when it changes by more than a
/// tolerance or every 100 ms (the devices' watchdogs expect it).
#[derive(Debug)]
pub struct RenderPacer {
    pub renderer: Renderer,
    last_tick: Instant,
    last_report: Option<Instant>,
    last_sent: Option<(f64, Instant)>,
}

/// Longest interval between two set-points sent to a haptic device.
pub const KEEPALIVE: Duration = Duration::from_millis(100);

impl RenderPacer {
    pub fn new(renderer: Renderer) -> RenderPacer {
        RenderPacer {
            renderer,
            last_tick: Instant::now(),
            last_report: None,
            last_sent: None,
        }
    }

    /// The force to render now.
    pub fn force_n(&mut self, now: Instant, setpoint: Option<ForceSetpoint>) -> f64 {
        let stale_after = self.renderer.settings.stale_after;
        if self
            .last_report
            .is_none_or(|t| now.duration_since(t) > stale_after)
        {
            self.renderer.reset();
        }
        let dt = now.duration_since(self.last_tick).as_secs_f64().min(0.1);
        self.last_tick = now;
        self.renderer.update(now, setpoint, dt)
    }

    /// Whether `command` (separation, current...) should go out now.
    pub fn should_send(&mut self, command: f64, tolerance: f64, now: Instant) -> bool {
        let due = self.last_sent.is_none_or(|(sent, when)| {
            (command - sent).abs() > tolerance || now.duration_since(when) > KEEPALIVE
        });
        if due {
            self.last_sent = Some((command, now));
        }
        due
    }

    /// The device reported at `now`.
    pub fn reported(&mut self, now: Instant) {
        self.last_report = Some(now);
    }
}

/// Anything that renders a force in the surgeon's hand (TorMag, the DC
/// motor): the pipeline hands it each estimate.
pub trait Haptic: Send + Sync + std::fmt::Debug {
    /// The force to render (N) and whether the frame was valid.
    fn render(&self, force_n: f64, valid: bool);
}

/// A running haptic plugin: the set-point it renders, what its device last
/// said, its health. Dropping it stops the plugin.
#[derive(Debug)]
pub struct HapticHandle<S> {
    pub setpoint: watch::Sender<Option<ForceSetpoint>>,
    pub state: watch::Receiver<Option<S>>,
    pub health: Arc<DeviceHealth>,
    stop: Arc<AtomicBool>,
}

/// The plugin side of a [`HapticHandle`]: where its set-points arrive, where
/// it publishes the device's state, and when to stop.
pub struct HapticChannels<S> {
    pub setpoint: watch::Receiver<Option<ForceSetpoint>>,
    pub state: watch::Sender<Option<S>>,
    pub stop: Arc<AtomicBool>,
}

impl<S> HapticHandle<S> {
    pub fn new(health: Arc<DeviceHealth>) -> (HapticHandle<S>, HapticChannels<S>) {
        let (setpoint, setpoint_rx) = watch::channel(None);
        let (state_tx, state) = watch::channel(None);
        let stop = Arc::new(AtomicBool::new(false));
        (
            HapticHandle {
                setpoint,
                state,
                health,
                stop: stop.clone(),
            },
            HapticChannels {
                setpoint: setpoint_rx,
                state: state_tx,
                stop,
            },
        )
    }
}

impl<S> HapticHandle<S> {
    /// The force to render (N) and whether the frame was valid.
    pub fn render(&self, force_n: f64, valid: bool) {
        self.setpoint.send_replace(Some(ForceSetpoint {
            force_n,
            valid,
            at: Instant::now(),
        }));
    }
}

impl<S: Send + Sync + std::fmt::Debug> Haptic for HapticHandle<S> {
    fn render(&self, force_n: f64, valid: bool) {
        HapticHandle::render(self, force_n, valid);
    }
}

impl<S> Drop for HapticHandle<S> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

pub type TorMagHandle = HapticHandle<TorMagState>;

/// A haptic device's newest state as a recorded sample (JSON, units in the
/// keys).
pub trait HapticSample {
    fn sample_json(&self) -> serde_json::Value;
}

impl HapticSample for TorMagState {
    fn sample_json(&self) -> serde_json::Value {
        serde_json::json!({
            "separation_mm": self.separation_mm,
            "torque_mnm": self.torque_mnm,
            "measured_force_n": self.measured_force_n,
            "rendering_force_n": self.rendering_force_n,
            "flags": self.flags,
        })
    }
}

/// Reads a haptic plugin's newest sample: its device id and state.
pub struct HapticSampler(Box<dyn Fn() -> Option<(String, serde_json::Value)> + Send + Sync>);

impl HapticSampler {
    pub fn read(&self) -> Option<(String, serde_json::Value)> {
        (self.0)()
    }
}

impl std::fmt::Debug for HapticSampler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("HapticSampler")
    }
}

impl<S: HapticSample + Send + Sync + 'static> HapticHandle<S> {
    /// A reader of the device's newest state, for recording beside frames.
    pub fn sampler(&self) -> HapticSampler {
        let state = self.state.clone();
        let id = self.health.id().to_string();
        HapticSampler(Box::new(move || {
            Some((id.clone(), state.borrow().as_ref()?.sample_json()))
        }))
    }
}

/// Starts the plugin on the serial port at `path`.
pub fn spawn(path: PathBuf, settings: HapticSettings) -> TorMagHandle {
    let health = DeviceHealth::new(
        TORMAG_ID,
        DeviceKind::HapticBrake,
        &format!("TorMag haptic brake, serial {}", path.display()),
        Duration::from_millis(300),
    );
    let (handle, channels) = TorMagHandle::new(health.clone());
    let HapticChannels {
        setpoint: setpoint_rx,
        state: state_tx,
        stop,
    } = channels;
    std::thread::spawn(move || {
        let pacer = std::cell::RefCell::new(RenderPacer::new(Renderer::new(settings.clone())));
        let seq = std::cell::Cell::new(0u32);
        let outgoing = || {
            let now = Instant::now();
            let mut pacer = pacer.borrow_mut();
            let force = pacer.force_n(now, *setpoint_rx.borrow());
            let plan = settings.curve.plan(force);
            if pacer.should_send(plan.separation_mm, 0.02, now) {
                seq.set(seq.get().wrapping_add(1));
                vec![Command::Separation {
                    seq: seq.get(),
                    separation_mm: plan.separation_mm,
                }
                .encode()]
            } else {
                Vec::new()
            }
        };
        let on_line = |line: &str| match Report::decode(line) {
            Ok(Report::Status {
                separation_mm,
                torque_mnm,
                flags,
                ..
            }) => {
                let now = Instant::now();
                pacer.borrow_mut().reported(now);
                state_tx.send_replace(Some(TorMagState {
                    separation_mm,
                    torque_mnm,
                    measured_force_n: 2.0 * torque_mnm / settings.curve.roller_diameter_mm,
                    rendering_force_n: pacer.borrow().renderer.rendering_n,
                    flags,
                    received_at: now,
                }));
                health.record_sample(now);
            }
            Ok(Report::Ack { .. }) => {}
            Ok(Report::Nak { seq, reason }) => {
                health.record_error(format!("TorMag refused {seq}: {reason}"))
            }
            Err(e) => health.record_error(format!("malformed line from TorMag: {e}")),
        };
        run_line_link(&path, &health, &stop, outgoing, on_line);
    });
    handle
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rendered_force_ramps_never_jumps_and_falls_to_the_floor_without_estimates() {
        let mut r = Renderer::new(HapticSettings::default());
        assert!((r.floor_n - 0.51).abs() < 0.01, "{}", r.floor_n);
        let t0 = Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let set = |s: f64, f: f64| {
            Some(ForceSetpoint {
                force_n: f,
                valid: true,
                at: at(s),
            })
        };
        // Asked for 3 N: 4 N/s up, so 0.1 s later about 0.9 N.
        let mut force = r.floor_n;
        for k in 1..=10 {
            let t = k as f64 * 0.01;
            let next = r.update(at(t), set(t, 3.0), 0.01);
            assert!(next - force <= 0.04 + 1e-12);
            force = next;
        }
        assert!((force - 0.91).abs() < 0.01, "{force}");
        for k in 11..=200 {
            force = r.update(at(k as f64 * 0.01), set(k as f64 * 0.01, 3.0), 0.01);
        }
        assert!((force - 3.0).abs() < 1e-9);
        // Estimates stop at 2 s: after 200 ms the brake ramps down at 2 N/s.
        let mut t = 2.0;
        while t < 2.2 {
            t += 0.01;
            force = r.update(at(t), set(2.0, 3.0), 0.01);
        }
        assert!(
            (force - 3.0).abs() < 0.03,
            "still rendering inside the staleness window: {force}"
        );
        for _ in 0..150 {
            t += 0.01;
            force = r.update(at(t), set(2.0, 3.0), 0.01);
        }
        assert!((force - r.floor_n).abs() < 1e-9, "{force}");
        // An invalid frame is treated the same way.
        let invalid = Some(ForceSetpoint {
            force_n: 5.0,
            valid: false,
            at: at(t),
        });
        assert_eq!(r.update(at(t), invalid, 0.01), r.floor_n);
    }
}
