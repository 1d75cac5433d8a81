//! What acts on the live estimate: the haptic renderers and the robot's
//! insertion interlock subscribe to the estimates the pipeline publishes,
//! so estimation knows nothing of actuation.

use crate::pipeline::LiveEstimate;
use devices::robot::controls::RobotControls;
use devices::tormag::plugin::Haptic;
use tokio::sync::watch;

/// Renders every published estimate on `haptic`: the resisting axial force
/// of a valid estimate, or the device's fall-back for an invalid one.
pub async fn render_haptics(
    haptic: Box<dyn Haptic>,
    mut estimates: watch::Receiver<Option<LiveEstimate>>,
) {
    while estimates.changed().await.is_ok() {
        let Some(estimate) = *estimates.borrow_and_update() else {
            continue;
        };
        if estimate.valid {
            // A one-axis renderer renders the resisting axial force.
            haptic.render(
                estimate.axial_force_n.max(0.0),
                estimate.axial_force_n.is_finite(),
            );
        } else {
            haptic.render(0.0, false);
        }
    }
}

/// Reports every published estimate to the robot's interlock (an invalid
/// one holds insertion like a force above the limit).
pub async fn gate_interlock(
    controls: RobotControls,
    mut estimates: watch::Receiver<Option<LiveEstimate>>,
) {
    while estimates.changed().await.is_ok() {
        let Some(estimate) = *estimates.borrow_and_update() else {
            continue;
        };
        let (force_n, valid) = if estimate.valid {
            (
                estimate.insertion_force_n,
                estimate.insertion_force_n.is_finite(),
            )
        } else {
            (0.0, false)
        };
        controls
            .safety
            .lock()
            .expect("safety lock")
            .report(force_n, valid);
    }
}
