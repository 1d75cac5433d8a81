//! What acts on the live estimate: the haptic renderers and the robot's
//! insertion interlock subscribe to the estimates the pipeline publishes,
//! so estimation knows nothing of actuation. What they get is already the
//! safe output: gated, held and decayed, never a raw frame's force.

use crate::pipeline::LiveEstimate;
use devices::robot::controls::RobotControls;
use devices::tormag::plugin::Haptic;
use estimators::estimate::safe_output::OutputState;
use tokio::sync::watch;

/// The haptic rendering's defaults: on, unit gain, at most this force, N.
pub const DEFAULT_HAPTIC_LIMIT_N: f64 = 5.0;

pub fn default_haptics() -> protocol::HapticsSettings {
    protocol::HapticsSettings {
        enabled: true,
        gain: 1.0,
        force_limit_n: DEFAULT_HAPTIC_LIMIT_N,
        devices: Vec::new(),
    }
}

/// What a haptic device renders for `estimate` under `settings`: the
/// resisting axial force times the gain, at most the limit, while there is
/// an output (tracking, held or decaying) and rendering is on; else the
/// device's fall-back (valid = false).
pub fn haptic_command(
    estimate: &LiveEstimate,
    settings: &protocol::HapticsSettings,
) -> (f64, bool) {
    let renderable = settings.enabled
        && estimate.state != OutputState::NoEstimate
        && estimate.axial_force_n.is_finite();
    if renderable {
        let force = (settings.gain * estimate.axial_force_n.max(0.0)).min(settings.force_limit_n);
        (force.max(0.0), true)
    } else {
        (0.0, false)
    }
}

/// Renders every published estimate on `haptic` ([`haptic_command`]),
/// and again whenever the settings change.
pub async fn render_haptics(
    haptic: Box<dyn Haptic>,
    mut estimates: watch::Receiver<Option<LiveEstimate>>,
    mut settings: watch::Receiver<protocol::HapticsSettings>,
) {
    loop {
        tokio::select! {
            changed = estimates.changed() => if changed.is_err() { return },
            changed = settings.changed() => if changed.is_err() { return },
        }
        let Some(estimate) = estimates.borrow_and_update().clone() else {
            continue;
        };
        let (force_n, valid) = haptic_command(&estimate, &settings.borrow_and_update());
        haptic.render(force_n, valid);
    }
}

/// Reports every published estimate to the robot's interlock: a tracking
/// or briefly held output is a force it checks against its limit; a
/// decaying output or none holds insertion like a force above the limit.
pub async fn gate_interlock(
    controls: RobotControls,
    mut estimates: watch::Receiver<Option<LiveEstimate>>,
) {
    while estimates.changed().await.is_ok() {
        let Some(estimate) = estimates.borrow_and_update().clone() else {
            continue;
        };
        let valid = matches!(estimate.state, OutputState::Tracking | OutputState::Held)
            && estimate.insertion_force_n.is_finite();
        let force_n = if valid {
            estimate.insertion_force_n
        } else {
            0.0
        };
        controls
            .safety
            .lock()
            .expect("safety lock")
            .report(force_n, valid);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(state: OutputState, axial_force_n: f64) -> LiveEstimate {
        LiveEstimate {
            t_s: 1.0,
            insertion_force_n: axial_force_n.abs(),
            axial_force_n,
            uncertainty_n: 0.1,
            state,
            reason: None,
            frame_insertion_force_n: None,
        }
    }

    /// The gain scales, the limit caps, off and no output fall back, a
    /// pulling (negative) force renders as none.
    #[test]
    fn the_rendered_force_follows_gain_limit_and_switch() {
        let mut s = default_haptics();
        assert_eq!(
            haptic_command(&estimate(OutputState::Tracking, 0.8), &s),
            (0.8, true)
        );
        s.gain = 0.5;
        assert_eq!(
            haptic_command(&estimate(OutputState::Held, 0.8), &s),
            (0.4, true)
        );
        s.force_limit_n = 0.3;
        assert_eq!(
            haptic_command(&estimate(OutputState::Tracking, 0.8), &s),
            (0.3, true)
        );
        assert_eq!(
            haptic_command(&estimate(OutputState::Tracking, -0.8), &s),
            (0.0, true)
        );
        assert_eq!(
            haptic_command(&estimate(OutputState::NoEstimate, 0.8), &s),
            (0.0, false)
        );
        s.enabled = false;
        assert_eq!(
            haptic_command(&estimate(OutputState::Tracking, 0.8), &s),
            (0.0, false)
        );
        let nan = estimate(OutputState::Tracking, f64::NAN);
        assert_eq!(haptic_command(&nan, &default_haptics()), (0.0, false));
    }
}
