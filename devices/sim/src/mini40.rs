//! The rig's reference force sensor: an ATI Mini40 under the phantom,
//! read with its noise and resolution at the camera's timestamps.

use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// The ATI Mini40 under the phantom: total force on the phantom with its
/// noise and 0.01 N resolution (Sec. 4.3.3), time-stamped like the cameras.
#[derive(Debug)]
pub struct ReferenceSensor {
    rng: StdRng,
    noise: Normal<f64>,
    pub resolution_n: f64,
}

impl ReferenceSensor {
    /// Noise 1-sigma 0.005 N per axis (half the resolution).
    pub fn mini40(seed: u64) -> ReferenceSensor {
        ReferenceSensor {
            rng: StdRng::seed_from_u64(seed ^ 0x4d49_4e49_3430),
            noise: Normal::new(0.0, 0.005).unwrap(),
            resolution_n: 0.01,
        }
    }

    /// A reading of `force_n`, N per axis.
    pub fn read(&mut self, force_n: &Vector3<f64>) -> Vector3<f64> {
        force_n.map(|f| {
            let noisy = f + self.noise.sample(&mut self.rng);
            (noisy / self.resolution_n).round() * self.resolution_n
        })
    }
}
