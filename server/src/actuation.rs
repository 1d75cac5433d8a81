//! What acts on the live estimate: the haptic renderers and the robot's
//! insertion interlock subscribe to the estimates the pipeline publishes,
//! so estimation knows nothing of actuation. What they get is already the
//! safe output: gated, held and decayed, never a raw frame's force.

use crate::pipeline::LiveEstimate;
use devices::robot::controls::RobotControls;
use devices::tormag::plugin::Haptic;
use estimators::estimate::safe_output::OutputState;
use tokio::sync::watch;

/// Renders every published estimate on `haptic`: the resisting axial force
/// while there is an output (tracking, held or decaying), the device's
/// fall-back when there is none.
pub async fn render_haptics(
    haptic: Box<dyn Haptic>,
    mut estimates: watch::Receiver<Option<LiveEstimate>>,
) {
    while estimates.changed().await.is_ok() {
        let Some(estimate) = estimates.borrow_and_update().clone() else {
            continue;
        };
        let renderable =
            estimate.state != OutputState::NoEstimate && estimate.axial_force_n.is_finite();
        if renderable {
            // A one-axis renderer renders the resisting axial force.
            haptic.render(estimate.axial_force_n.max(0.0), true);
        } else {
            haptic.render(0.0, false);
        }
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
