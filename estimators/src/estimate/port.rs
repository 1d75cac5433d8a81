//! The port's pose pooled over the frames: the catheter leaves a fixed
//! introducer, so where each frame's model of the catheter starts, and its
//! tangent there, are noisy looks at one pose. Their mean over the first
//! [`SETTLED_FRAMES`] frames is a `PortPrior` for the frames after, its
//! spread over the frames divided by the root of their count its
//! uncertainty, but no less than what one pose's estimate may be biased by
//! (`BIAS_MM`, `BIAS_RAD`).
//!
//! What is pooled is the pose of the loaded rod balance fits with the port
//! free ([`balance::estimate_with_port`]), not the fitted centerline's
//! end: the loads bend the fit's end and its smoothing rounds it (the
//! tests compare the two). All of the position is pooled, along the
//! tangent too: where the fits start along the catheter, on average, is
//! where it leaves the port.
//!
//! Why it matters: with the port's position and tangent free, the proximal
//! rigid motion soaks up what distinguishes one contact pattern from
//! another (the Cramer-Rao bound of the insertion force drops several-fold
//! with the port known: `balance/tests.rs`);
//! `balance` weighs the prior in its position misfit.
//!
//! The session ([`super::session::Session`]) estimates the port free
//! while the pool learns (those estimates are the observations: no frame
//! is estimated twice) and under the prior once it has settled. A prior
//! from the first few frames was worse than none: a tilt a sigma off made
//! the search trade it for a load near the port. A port
//! that moves (the proximal end leaves the view, the introducer is moved)
//! shows as a fitted end far from the pooled pose, checked every frame:
//! the pool then starts again.
//!
//! [`balance::estimate_with_port`]: super::balance::estimate_with_port

use super::PortPrior;
use crate::shape::Shape;
use nalgebra::Vector3;

/// Frames pooled before a prior is given, after which the pool holds (its
/// prior's spread is then a fifth of one frame's, near the bias floor).
pub const SETTLED_FRAMES: usize = 25;

/// A fitted end this many frame-sigmas (and at least `JUMP_MM`) from the
/// pooled position, normal to the pooled tangent, restarts the pool.
const JUMP_SIGMAS: f64 = 6.0;
const JUMP_MM: f64 = 1.0;
/// Observations before a jump is looked for (a spread needs a few).
const JUMP_MIN_FRAMES: usize = 3;

/// What pooling cannot remove: the model's pose is estimated with the
/// loads of each frame, and the prior is never tighter than this.
const BIAS_MM: f64 = 0.05;
const BIAS_RAD: f64 = 0.002;

/// Smallest per-frame spread assumed, mm and rad (noise-free frames).
const FLOOR_MM: f64 = 1e-3;
const FLOOR_RAD: f64 = 1e-4;

/// A pose at the port: where the catheter leaves it and its unit tangent
/// there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PortPose {
    pub position_mm: Vector3<f64>,
    pub tangent: Vector3<f64>,
}

/// The model's port poses pooled so far, and what they say of the port.
#[derive(Debug, Clone, Default)]
pub struct PortPool {
    /// Each frame's model port.
    observations: Vec<PortPose>,
}

/// What the pool's observations say: the port's position and tangent
/// (their means) and the per-frame spread normal to the tangent, mm and
/// rad per axis.
struct Pooled {
    position_mm: Vector3<f64>,
    tangent: Vector3<f64>,
    sd_mm: f64,
    sd_rad: f64,
}

impl PortPool {
    pub fn new() -> PortPool {
        PortPool::default()
    }

    pub fn frames(&self) -> usize {
        self.observations.len()
    }

    /// Whether the pool still takes observations.
    pub fn learning(&self) -> bool {
        self.frames() < SETTLED_FRAMES
    }

    fn pooled(&self) -> Option<Pooled> {
        let n = self.observations.len();
        if n == 0 {
            return None;
        }
        let mean = |pick: fn(&PortPose) -> Vector3<f64>| {
            self.observations.iter().map(pick).sum::<Vector3<f64>>() / n as f64
        };
        let tangent = mean(|o| o.tangent).try_normalize(1e-12)?;
        let position_mm = mean(|o| o.position_mm);
        // Per axis normal to the tangent: two of the three dimensions.
        let normal = |v: Vector3<f64>| v - tangent * v.dot(&tangent);
        let sd = |pick: fn(&PortPose) -> Vector3<f64>, centre: Vector3<f64>| {
            let ss: f64 = self
                .observations
                .iter()
                .map(|o| normal(pick(o) - centre).norm_squared())
                .sum();
            (ss / (2.0 * (n.max(2) - 1) as f64)).sqrt()
        };
        Some(Pooled {
            position_mm,
            tangent,
            sd_mm: sd(|o| o.position_mm, position_mm).max(FLOOR_MM),
            sd_rad: sd(|o| o.tangent, tangent).max(FLOOR_RAD),
        })
    }

    /// The prior for the next frame, once the pool has settled. The
    /// position along the tangent is the pooled one too: where the fits
    /// start along the catheter, on average, is where it leaves the port
    /// (on the acceptance frames the prior with each frame's own fitted
    /// end along the tangent read 0.031 N, with the pooled 0.020 N).
    pub fn prior(&self) -> Option<PortPrior> {
        if self.learning() {
            return None;
        }
        let pooled = self.pooled()?;
        let root = (self.frames() as f64).sqrt();
        Some(PortPrior {
            position_mm: pooled.position_mm,
            tangent: pooled.tangent,
            position_sd_mm: (pooled.sd_mm / root).max(BIAS_MM),
            tangent_sd_rad: (pooled.sd_rad / root).max(BIAS_RAD),
        })
    }

    /// Restarts the pool when `shape`'s fitted end is far, normal to the
    /// pooled tangent, from the pooled port (the port has moved).
    pub fn check(&mut self, shape: &Shape) {
        if self.frames() < JUMP_MIN_FRAMES {
            return;
        }
        let Some(pooled) = self.pooled() else { return };
        let offset = shape.sample(0.0).position_mm - pooled.position_mm;
        let jump = (offset - pooled.tangent * offset.dot(&pooled.tangent)).norm();
        if jump > (JUMP_SIGMAS * pooled.sd_mm * 2f64.sqrt()).max(JUMP_MM) {
            self.observations.clear();
        }
    }

    /// Adds a frame's model port pose.
    pub fn observe(&mut self, pose: PortPose) {
        self.observations.push(pose);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::balance::{estimate_with_port, BalanceOptions};
    use crate::shape::{fit, FitOptions};
    use crate::synthetic::{loaded_catheter, random_specs, STEREO_NOISE_MM};

    const EI: f64 = 715.7;

    fn noisy_frames(count: usize) -> Vec<Shape> {
        random_specs(7, count, 60.0)
            .iter()
            .enumerate()
            .map(|(k, spec)| {
                let c = loaded_catheter(60.0, EI, spec, Some(STEREO_NOISE_MM), 400, 300 + k as u64)
                    .unwrap();
                fit(&c.points_mm, &FitOptions::default()).unwrap()
            })
            .collect()
    }

    /// The tilt (rad) of a unit tangent from the clamp's +x.
    fn tilt(tangent: &Vector3<f64>) -> f64 {
        tangent.normalize().cross(&Vector3::x()).norm()
    }

    #[test]
    fn the_pooled_model_port_converges_on_the_clamp_and_says_how_well() {
        // Every forward-rod frame is clamped at the origin with tangent +x.
        let frames = noisy_frames(SETTLED_FRAMES + 2);
        let options = BalanceOptions::new(EI, 0.034);
        let mut pool = PortPool::new();
        let (mut model_ss, mut fitted_ss) = (0.0, 0.0);
        for (k, shape) in frames.iter().enumerate() {
            assert_eq!(pool.prior().is_none(), k < SETTLED_FRAMES, "frame {k}");
            pool.check(shape);
            let (_, model) = estimate_with_port(shape, &options);
            let model = model.expect("balance from the port");
            if pool.learning() {
                pool.observe(model);
            }
            model_ss += tilt(&model.tangent).powi(2);
            fitted_ss += tilt(&shape.sample(0.0).frame.d1).powi(2);
        }
        assert_eq!(pool.frames(), SETTLED_FRAMES, "the pool holds once settled");
        let prior = pool.prior().unwrap();
        let rms = |ss: f64| (ss / frames.len() as f64).sqrt();
        let (model_rms, fitted_rms) = (rms(model_ss), rms(fitted_ss));
        let tilt_pooled = tilt(&prior.tangent);
        let offset = prior.position_mm - prior.tangent * prior.position_mm.dot(&prior.tangent);
        eprintln!(
            "pooled model port: {:.3} mm, {tilt_pooled:.4} rad (sd {:.3} mm, {:.4} rad); per frame: model {model_rms:.4} rad, fitted end {fitted_rms:.4} rad",
            offset.norm(),
            prior.position_sd_mm,
            prior.tangent_sd_rad
        );
        // Within 4 sigma of the truth (per tilt and normal axis; two of
        // each).
        assert!(
            tilt_pooled < 4.0 * 2f64.sqrt() * prior.tangent_sd_rad,
            "{tilt_pooled} rad"
        );
        assert!(
            offset.norm() < 4.0 * 2f64.sqrt() * prior.position_sd_mm,
            "{offset} mm"
        );
        assert!(prior.tangent_sd_rad < 0.005);
        // One frame's model port is a closer look than its fitted end (the
        // loads bend the end, the smoothing rounds it).
        assert!(
            model_rms < 0.8 * fitted_rms,
            "{model_rms} against {fitted_rms} rad"
        );
    }

    #[test]
    fn a_port_that_moves_restarts_the_pool() {
        let frames = noisy_frames(5);
        let options = BalanceOptions::new(EI, 0.034);
        let mut pool = PortPool::new();
        for shape in &frames {
            pool.check(shape);
            pool.observe(estimate_with_port(shape, &options).1.unwrap());
        }
        assert_eq!(pool.frames(), 5);
        let c =
            loaded_catheter(60.0, EI, &[(60.0, 0.2, 0.0)], Some(STEREO_NOISE_MM), 400, 9).unwrap();
        let shifted = |by: Vector3<f64>| -> Shape {
            let points: Vec<[f64; 3]> = c
                .points_mm
                .iter()
                .map(|p| [p[0] + by.x, p[1] + by.y, p[2] + by.z])
                .collect();
            fit(&points, &FitOptions::default()).unwrap()
        };
        // A fitted end 0.5 mm further along the tangent is the same port.
        pool.check(&shifted(Vector3::new(0.5, 0.0, 0.0)));
        assert_eq!(pool.frames(), 5, "a shift along the tangent is no move");
        // The same catheter 5 mm further along y: a moved introducer.
        pool.check(&shifted(Vector3::new(0.0, 5.0, 0.0)));
        assert_eq!(pool.frames(), 0, "restarted");
        assert!(pool.prior().is_none());
    }
}
