//! `balance` over a sequence of frames: what it takes from the frames before
//! the current one. The port's pose pooled over the frames (`port`), and the
//! previous shape for kinetic friction against the material velocity
//! (`friction`). The command line, the live pipeline and the bench all
//! estimate through this, so they agree.

use super::balance::{self, BalanceOptions};
use super::friction::Friction;
use super::port::PortPool;
use super::ForceEstimate;
use crate::shape::Shape;
use nalgebra::Vector3;

/// A balance estimator with the history it needs.
#[derive(Debug, Clone)]
pub struct BalanceSession {
    /// Per-frame settings (stiffness, candidates...); `port`, `friction`
    /// and `tip_moment_nmm` are set per frame from the history.
    pub options: BalanceOptions,
    /// Kinetic friction coefficient; None: frictionless contacts.
    pub friction_mu: Option<f64>,
    /// Whether the port is taken as fixed and its pose pooled (off by
    /// default: a fitted centerline's proximal end is biased by how the
    /// catheter bends, and on the simulated rig's sparse image points the
    /// pooled prior is wrong enough to make forces).
    pub pool_port: bool,
    port: PortPool,
    previous: Option<(f64, Shape)>,
}

impl BalanceSession {
    pub fn new(options: BalanceOptions) -> BalanceSession {
        BalanceSession {
            options,
            friction_mu: None,
            pool_port: false,
            port: PortPool::new(),
            previous: None,
        }
    }

    /// Estimates the frame at `t_s` (s) and adds it to the history.
    /// `tip_moment_nmm`: a steerable catheter's known tip moment, world
    /// frame.
    pub fn estimate(
        &mut self,
        shape: &Shape,
        t_s: f64,
        tip_moment_nmm: Option<Vector3<f64>>,
    ) -> ForceEstimate {
        let mut options = self.options.clone();
        options.tip_moment_nmm = tip_moment_nmm;
        options.port = if self.pool_port {
            self.port.prior()
        } else {
            None
        };
        options.friction = match (self.friction_mu, &self.previous) {
            (Some(mu), Some((t, previous))) if mu > 0.0 => {
                Friction::from_frames(mu, previous, shape, t_s - t)
            }
            _ => None,
        };
        let estimate = balance::estimate(shape, &options);
        self.port.observe(shape);
        if self.friction_mu.is_some_and(|mu| mu > 0.0) {
            self.previous = Some((t_s, shape.clone()));
        }
        estimate
    }

    /// Frames the port's pose is pooled over now.
    pub fn port_frames(&self) -> usize {
        self.port.frames()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::{fit, FitOptions};
    use crate::synthetic::{loaded_catheter, STEREO_NOISE_MM};

    const EI: f64 = 715.7;

    #[test]
    fn a_session_pools_the_port_and_without_it_is_plain_balance() {
        let frames: Vec<Shape> = (0..5)
            .map(|k| {
                let spec = [(60.0, 0.1 + 0.05 * k as f64, 0.5 * k as f64)];
                let c = loaded_catheter(60.0, EI, &spec, Some(STEREO_NOISE_MM), 400, k).unwrap();
                fit(&c.points_mm, &FitOptions::default()).unwrap()
            })
            .collect();
        let options = BalanceOptions::new(EI, 0.034);
        let mut free = BalanceSession::new(options.clone());
        let mut pooled = BalanceSession::new(options.clone());
        pooled.pool_port = true;
        for (k, shape) in frames.iter().enumerate() {
            let t = 0.05 * k as f64;
            let plain = balance::estimate(shape, &options);
            assert_eq!(free.estimate(shape, t, None), plain, "frame {k}");
            let with_port = pooled.estimate(shape, t, None);
            // The first frames have no pooled port yet: plain balance.
            if k < crate::estimate::port::MIN_FRAMES {
                assert_eq!(with_port, plain, "frame {k}");
            } else {
                assert_ne!(with_port, plain, "frame {k}: the prior weighs in");
                assert!(with_port.insertion_force_n.is_finite());
            }
            assert_eq!(pooled.port_frames(), k + 1);
        }
    }
}
