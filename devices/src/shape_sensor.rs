//! The shape-sensor plugin trait: anything that delivers catheter frames
//! (a recorded file, stereo cameras, the simulated rig) runs as its own task
//! and publishes latest-only readings to the pipeline.

use crate::health::DeviceHealth;
use crate::replay::{FrameReplay, Reading};
use std::sync::Arc;
use tokio::sync::watch;

/// A source of catheter frames.
pub trait ShapeSensor: Send + 'static {
    /// Health of every device this plugin drives, for the devices panel.
    fn health(&self) -> Vec<Arc<DeviceHealth>>;

    /// The cameras' calibration the frames are reconstructed with, as JSON
    /// (kept in a recorded session's configuration); None without cameras.
    fn calibration(&self) -> Option<serde_json::Value> {
        None
    }

    /// Starts delivering readings into `out` until every receiver is gone.
    /// Blocking plugins (OpenCV capture) run on a blocking thread.
    fn spawn(self: Box<Self>, out: watch::Sender<Option<Reading>>) -> tokio::task::JoinHandle<()>;
}

impl ShapeSensor for FrameReplay {
    fn health(&self) -> Vec<Arc<DeviceHealth>> {
        FrameReplay::health(self)
    }

    fn spawn(self: Box<Self>, out: watch::Sender<Option<Reading>>) -> tokio::task::JoinHandle<()> {
        tokio::spawn(self.run(out))
    }
}
