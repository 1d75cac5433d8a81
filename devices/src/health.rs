//! Health bookkeeping shared by every device plugin.

use protocol::{DeviceKind, DeviceState, DeviceStatus};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Window over which the sample rate is measured.
const RATE_WINDOW: Duration = Duration::from_secs(2);

/// A device whose input is refused at least [`FAULT_ERRORS`] times within
/// this window, more often than it delivers, is in fault (a flood of
/// garbage, a device talking another protocol): reported at once, cleared
/// when good samples outnumber the refusals again.
pub const FAULT_WINDOW: Duration = Duration::from_millis(500);
pub const FAULT_ERRORS: usize = 5;

/// A link lost at least [`STORM_LINKS`] times within this window (a device
/// resetting, a cable at the edge of contact) is in fault: a reconnect
/// storm, reported from the loss that makes it one until the window is
/// clear.
pub const STORM_WINDOW: Duration = Duration::from_secs(10);
pub const STORM_LINKS: usize = 3;

/// Health of one device plugin, updated by the plugin's task and read by the
/// server whenever it publishes device states.
#[derive(Debug)]
pub struct DeviceHealth {
    id: String,
    kind: DeviceKind,
    name: String,
    /// A connected device that sends nothing for this long is reported
    /// disconnected.
    stale_after: Duration,
    inner: Mutex<Inner>,
}

#[derive(Debug)]
struct Inner {
    status: DeviceStatus,
    detail: String,
    sample_count: u64,
    error_count: u64,
    recent_samples: VecDeque<Instant>,
    recent_errors: VecDeque<Instant>,
    recent_link_losses: VecDeque<Instant>,
    /// Paused on purpose (a replay): connected, never stale.
    paused: bool,
}

impl DeviceHealth {
    pub fn new(id: &str, kind: DeviceKind, name: &str, stale_after: Duration) -> Arc<DeviceHealth> {
        Arc::new(DeviceHealth {
            id: id.to_string(),
            kind,
            name: name.to_string(),
            stale_after,
            inner: Mutex::new(Inner {
                status: DeviceStatus::Connecting,
                detail: String::new(),
                sample_count: 0,
                error_count: 0,
                recent_samples: VecDeque::new(),
                recent_errors: VecDeque::new(),
                recent_link_losses: VecDeque::new(),
                paused: false,
            }),
        })
    }

    pub fn id(&self) -> &str {
        &self.id
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A panic while holding this lock cannot leave the counters invalid.
        self.inner
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// A sample was delivered at `at`; the device counts as connected.
    pub fn record_sample(&self, at: Instant) {
        let mut inner = self.lock();
        inner.status = DeviceStatus::Connected;
        inner.sample_count += 1;
        push_within(&mut inner.recent_samples, at, RATE_WINDOW);
    }

    /// Input the device should not have sent (malformed, another
    /// protocol); the device stays in its current status unless such errors
    /// come faster than samples (see [`FAULT_WINDOW`]).
    pub fn record_error(&self, detail: impl Into<String>) {
        let now = Instant::now();
        let mut inner = self.lock();
        inner.error_count += 1;
        inner.detail = detail.into();
        push_within(&mut inner.recent_errors, now, FAULT_WINDOW);
    }

    /// Well-formed input the plugin did not use (a duplicate or late
    /// datagram, as UDP delivers them): counted, never a fault.
    pub fn record_discard(&self, detail: impl Into<String>) {
        let mut inner = self.lock();
        inner.error_count += 1;
        inner.detail = detail.into();
    }

    /// The device's link was lost (a serial port that failed, a device that
    /// hung up): counted as an error, disconnected, and a fault while such
    /// losses come in a storm (see [`STORM_WINDOW`]).
    pub fn record_link_lost(&self, detail: impl Into<String>) {
        let now = Instant::now();
        let mut inner = self.lock();
        inner.error_count += 1;
        inner.status = DeviceStatus::Disconnected;
        inner.detail = detail.into();
        push_within(&mut inner.recent_link_losses, now, STORM_WINDOW);
    }

    /// Paused on purpose (a replay the operator paused): shown connected and
    /// `paused`, its silence not a fault.
    pub fn set_paused(&self, paused: bool) {
        self.lock().paused = paused;
    }

    pub fn set_status(&self, status: DeviceStatus, detail: impl Into<String>) {
        let mut inner = self.lock();
        inner.status = status;
        inner.detail = detail.into();
    }

    /// The state to show at time `now`.
    pub fn state(&self, now: Instant) -> DeviceState {
        let inner = self.lock();
        let last = inner.recent_samples.back().copied();
        let age = last.map(|t| now.saturating_duration_since(t));
        let mut status = inner.status;
        let mut detail = inner.detail.clone();
        if inner.paused {
            status = DeviceStatus::Connected;
            detail = "paused".into();
        } else if status == DeviceStatus::Connected && age.is_some_and(|a| a > self.stale_after) {
            status = DeviceStatus::Disconnected;
            detail = format!(
                "no sample for {:.0} ms",
                age.unwrap_or_default().as_secs_f64() * 1e3
            );
        }
        let within = |t: &Instant| now.saturating_duration_since(*t) <= FAULT_WINDOW;
        let errors = inner.recent_errors.iter().filter(|t| within(t)).count();
        let samples = inner.recent_samples.iter().filter(|t| within(t)).count();
        if errors >= FAULT_ERRORS && errors > samples {
            status = DeviceStatus::Fault;
            detail = format!(
                "refusing its input: {errors} errors and {samples} samples in the last {} ms \
                 (last: {})",
                FAULT_WINDOW.as_millis(),
                inner.detail
            );
        }
        let losses = inner
            .recent_link_losses
            .iter()
            .filter(|t| now.saturating_duration_since(**t) <= STORM_WINDOW)
            .count();
        if losses >= STORM_LINKS {
            status = DeviceStatus::Fault;
            detail = format!(
                "reconnect storm: link lost {losses} times in the last {} s (last: {})",
                STORM_WINDOW.as_secs(),
                inner.detail
            );
        }
        let recent: Vec<Instant> = inner
            .recent_samples
            .iter()
            .copied()
            .filter(|&t| now.saturating_duration_since(t) <= RATE_WINDOW)
            .collect();
        let sample_rate_hz = match (recent.first(), recent.last()) {
            (Some(first), Some(last)) if recent.len() >= 2 && last > first => {
                Some((recent.len() - 1) as f64 / last.duration_since(*first).as_secs_f64())
            }
            _ => None,
        };
        DeviceState {
            id: self.id.clone(),
            kind: self.kind,
            name: self.name.clone(),
            status,
            detail,
            sample_count: inner.sample_count,
            sample_rate_hz,
            last_sample_age_ms: age.map(|a| a.as_secs_f64() * 1e3),
            error_count: inner.error_count,
        }
    }
}

/// Appends `at` to `times`, dropping those more than `window` before it.
fn push_within(times: &mut VecDeque<Instant>, at: Instant, window: Duration) {
    times.push_back(at);
    while times
        .front()
        .is_some_and(|&t| at.duration_since(t) > window)
    {
        times.pop_front();
    }
}

#[cfg(test)]
mod tests {

    /// A flood of refused input is a fault at once; good samples clear it.
    #[test]
    fn errors_faster_than_samples_are_a_fault_until_samples_win() {
        let health = DeviceHealth::new("x", DeviceKind::WristSensor, "x", Duration::from_secs(1));
        let start = Instant::now();
        health.record_sample(start);
        for _ in 0..FAULT_ERRORS - 1 {
            health.record_error("bad magic");
        }
        assert_ne!(health.state(Instant::now()).status, DeviceStatus::Fault);
        health.record_error("bad magic");
        let state = health.state(Instant::now());
        assert_eq!(state.status, DeviceStatus::Fault, "{state:?}");
        assert!(state.detail.contains("bad magic"), "{}", state.detail);
        for _ in 0..2 * FAULT_ERRORS {
            health.record_sample(Instant::now());
        }
        assert_eq!(health.state(Instant::now()).status, DeviceStatus::Connected);
        // Old errors leave the window.
        let later = Instant::now() + 2 * FAULT_WINDOW;
        assert_ne!(health.state(later).status, DeviceStatus::Fault);
    }

    use super::*;

    /// Links lost in a storm are a fault from the loss that makes it one,
    /// whatever arrives between them, until the window is clear.
    #[test]
    fn links_lost_in_a_storm_are_a_fault_until_the_window_clears() {
        let health = DeviceHealth::new("x", DeviceKind::PatientRobot, "x", Duration::from_secs(1));
        for _ in 0..STORM_LINKS - 1 {
            health.record_link_lost("EIO");
            health.record_sample(Instant::now());
        }
        assert_eq!(health.state(Instant::now()).status, DeviceStatus::Connected);
        health.record_link_lost("EIO");
        health.record_sample(Instant::now());
        let state = health.state(Instant::now());
        assert_eq!(state.status, DeviceStatus::Fault, "{state:?}");
        assert!(state.detail.contains("reconnect storm"), "{}", state.detail);
        assert_eq!(state.error_count, STORM_LINKS as u64);
        let later = Instant::now() + STORM_WINDOW + Duration::from_millis(10);
        assert_ne!(health.state(later).status, DeviceStatus::Fault);
    }

    #[test]
    fn rate_age_and_staleness_follow_the_samples() {
        let health = DeviceHealth::new(
            "x",
            DeviceKind::ShapeSensor,
            "x",
            Duration::from_millis(500),
        );
        let t0 = Instant::now();
        assert_eq!(health.state(t0).status, DeviceStatus::Connecting);
        for k in 0..31 {
            health.record_sample(t0 + Duration::from_millis(1000 * k / 30));
        }
        let now = t0 + Duration::from_millis(1010);
        let state = health.state(now);
        assert_eq!(state.status, DeviceStatus::Connected);
        assert_eq!(state.sample_count, 31);
        let rate = state.sample_rate_hz.unwrap();
        assert!((rate - 30.0).abs() < 0.5, "{rate}");
        assert!((state.last_sample_age_ms.unwrap() - 10.0).abs() < 1e-6);

        let later = t0 + Duration::from_millis(1600);
        let stale = health.state(later);
        assert_eq!(stale.status, DeviceStatus::Disconnected);
        assert!(
            stale.detail.contains("no sample for 600 ms"),
            "{}",
            stale.detail
        );

        health.record_error("bad datagram");
        assert_eq!(health.state(later).error_count, 1);
    }
}
