//! The port's pose pooled over the frames: the catheter leaves a fixed
//! introducer, so where each frame's fitted centerline starts, and its
//! tangent there, are noisy looks at one pose. Their running mean is a
//! `PortPrior` for the next frame, its spread over the frames (the fit's
//! error at its proximal end, which one frame cannot know) divided by the
//! root of their count its uncertainty, but no less than the bias of a
//! fitted end (`END_BIAS_MM`, `END_BIAS_RAD`).
//!
//! Why it matters: with the port's position and tangent free, the proximal
//! rigid motion soaks up what distinguishes one contact pattern from
//! another (on the balance acceptance frames the Cramer-Rao bound of the
//! insertion force gives an efficient estimator 0.041 N MAE with the port
//! free, 0.012 N with it known: `balance/tests.rs`);
//! `balance` weighs the prior in its position misfit.
//!
//! A port that moves (the proximal end leaves the view, the introducer is
//! moved) shows as an observation far outside the spread: the pool then
//! starts again from it.

use super::PortPrior;
use crate::shape::Shape;
use nalgebra::Vector3;

/// Frames pooled before a prior is given (the spread needs a few).
pub const MIN_FRAMES: usize = 3;

/// An observation this many frame-sigmas (and at least `JUMP_MM`) from the
/// mean restarts the pool.
const JUMP_SIGMAS: f64 = 6.0;
const JUMP_MM: f64 = 1.0;

/// What pooling cannot remove: a fitted centerline's end is biased by the
/// loads (its tangent most), so the prior is never tighter than this. On
/// forward-rod frames clamped at a known pose the pooled fitted port stays
/// 0.05-0.1 mm and 0.015-0.02 rad off the clamp.
const END_BIAS_MM: f64 = 0.1;
const END_BIAS_RAD: f64 = 0.02;

/// Smallest per-frame spread assumed, mm and rad (noise-free frames).
const FLOOR_MM: f64 = 1e-3;
const FLOOR_RAD: f64 = 1e-4;

/// Running mean and spread of the fitted port pose.
#[derive(Debug, Clone, Default)]
pub struct PortPool {
    frames: usize,
    mean_position: Vector3<f64>,
    /// Sum of squared deviations of the position (Welford), mm^2.
    m2_position: f64,
    mean_tangent: Vector3<f64>,
    m2_tangent: f64,
}

impl PortPool {
    pub fn new() -> PortPool {
        PortPool::default()
    }

    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Per-frame spread: position per axis (mm), tangent per tilt (rad).
    fn spread(&self) -> (f64, f64) {
        let n = self.frames.max(2) as f64;
        (
            (self.m2_position / (3.0 * (n - 1.0))).sqrt().max(FLOOR_MM),
            (self.m2_tangent / (2.0 * (n - 1.0))).sqrt().max(FLOOR_RAD),
        )
    }

    /// The prior for the next frame, once `MIN_FRAMES` frames are pooled.
    pub fn prior(&self) -> Option<PortPrior> {
        if self.frames < MIN_FRAMES {
            return None;
        }
        let (sd_mm, sd_rad) = self.spread();
        let root = (self.frames as f64).sqrt();
        Some(PortPrior {
            position_mm: self.mean_position,
            tangent: self.mean_tangent.normalize(),
            position_sd_mm: (sd_mm / root).max(END_BIAS_MM),
            tangent_sd_rad: (sd_rad / root).max(END_BIAS_RAD),
        })
    }

    /// Adds a frame's fitted port pose (restarting the pool if the port
    /// has moved).
    pub fn observe(&mut self, shape: &Shape) {
        let port = shape.sample(0.0);
        let (position, tangent) = (port.position_mm, port.frame.d1);
        if self.frames >= MIN_FRAMES {
            let (sd_mm, _) = self.spread();
            let jump = (position - self.mean_position).norm();
            if jump > (JUMP_SIGMAS * sd_mm * 3f64.sqrt()).max(JUMP_MM) {
                *self = PortPool::default();
            }
        }
        self.frames += 1;
        let n = self.frames as f64;
        let dp = position - self.mean_position;
        self.mean_position += dp / n;
        self.m2_position += dp.dot(&(position - self.mean_position));
        let dt = tangent - self.mean_tangent;
        self.mean_tangent += dt / n;
        self.m2_tangent += dt.dot(&(tangent - self.mean_tangent));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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

    #[test]
    fn the_pooled_port_converges_on_the_clamp_and_says_how_well() {
        // Every forward-rod frame is clamped at the origin with tangent +x.
        let frames = noisy_frames(16);
        let mut pool = PortPool::new();
        let mut errors = Vec::new();
        for (k, shape) in frames.iter().enumerate() {
            if k < MIN_FRAMES {
                assert!(pool.prior().is_none());
            }
            pool.observe(shape);
            if let Some(prior) = pool.prior() {
                let position_error = prior.position_mm.norm();
                let tilt = prior.tangent.cross(&Vector3::x()).norm();
                errors.push((k, position_error, tilt, prior));
            }
        }
        let (_, first_mm, first_rad, _) = errors[0];
        let (_, last_mm, last_rad, last) = *errors.last().unwrap();
        eprintln!("pooled port: {first_mm:.3} mm, {first_rad:.4} rad -> {last_mm:.3} mm, {last_rad:.4} rad; sd {:.3} mm {:.4} rad", last.position_sd_mm, last.tangent_sd_rad);
        assert_eq!(pool.frames(), 16, "a fixed port never restarts the pool");
        // Within 4 sigma of the truth per axis (3D: 4 sqrt 3), and within
        // twice the fitted ends' bias floor (what the pool converges to;
        // "no worse than after three frames" held only when one of those
        // three was a composite fit whose end wandered 0.6 mm).
        assert!(
            last_mm < 4.0 * 3f64.sqrt() * last.position_sd_mm,
            "{last_mm} mm"
        );
        assert!(
            last_rad < 4.0 * 2f64.sqrt() * last.tangent_sd_rad,
            "{last_rad} rad"
        );
        assert!(
            last_mm < 2.0 * END_BIAS_MM && last_rad < 2.0 * END_BIAS_RAD,
            "{last_mm} mm, {last_rad} rad (after three frames {first_mm} mm, {first_rad} rad)"
        );
    }

    #[test]
    fn a_port_that_moves_restarts_the_pool() {
        let frames = noisy_frames(6);
        let mut pool = PortPool::new();
        for shape in &frames[..5] {
            pool.observe(shape);
        }
        assert_eq!(pool.frames(), 5);
        // The same catheter 5 mm further along y: a moved introducer.
        let c =
            loaded_catheter(60.0, EI, &[(60.0, 0.2, 0.0)], Some(STEREO_NOISE_MM), 400, 9).unwrap();
        let moved: Vec<[f64; 3]> = c
            .points_mm
            .iter()
            .map(|p| [p[0], p[1] + 5.0, p[2]])
            .collect();
        pool.observe(&fit(&moved, &FitOptions::default()).unwrap());
        assert_eq!(pool.frames(), 1, "restarted from the moved port");
        assert!(pool.prior().is_none());
    }
}
