//! The path every frame takes before and after its estimator, shared by
//! the live pipeline, `estimate` and `bench runs` so they cannot drift
//! apart: admission ([`FrameGuard`]), the fit warm-started from the
//! previous frame's Bezier degree and smoothing weight, then the plausibility check and the
//! safe output ([`SafeOutput`]) of whatever the estimator gave.

use super::guard::{FrameGuard, Rejection};
use super::safe_output::{Measurement, SafeForce, SafeOutput};
use super::ForceEstimate;
use crate::shape::{self, FitOptions, Shape};

/// An admitted frame's fitted shape.
#[derive(Debug, Clone)]
pub struct Fitted {
    pub shape: Shape,
    /// The frame listed its points from the tip; they were turned around.
    pub reversed: bool,
}

/// The guard, the fit's warm start and the safe output, across frames.
#[derive(Debug, Clone, Default)]
pub struct FramePath {
    guard: FrameGuard,
    output: SafeOutput,
    previous_degree: Option<usize>,
    previous_smoothing: Option<f64>,
}

impl FramePath {
    pub fn new() -> FramePath {
        FramePath::default()
    }

    /// Admits the frame at `t_s` (s) and fits its points with `options`
    /// (its `previous_degree` is this path's), or says why not; the
    /// frame's insertion (`options.inserted_length_mm`, the robot encoder)
    /// goes to the safe output either way.
    pub fn fit(
        &mut self,
        t_s: f64,
        points_mm: &[[f64; 3]],
        options: FitOptions,
    ) -> Result<Fitted, String> {
        if let Some(inserted_mm) = options.inserted_length_mm {
            self.observe_insertion(inserted_mm);
        }
        let admitted = self
            .guard
            .admit(t_s, points_mm)
            .map_err(|e| e.to_string())?;
        let options = FitOptions {
            previous_degree: self.previous_degree,
            previous_smoothing: self.previous_smoothing,
            ..options
        };
        let shape = shape::fit(&admitted.points_mm, &options)
            .map_err(|e| Rejection::Shape(e).to_string())?;
        self.previous_degree = shape.bezier_degree().or(self.previous_degree);
        self.previous_smoothing = shape.smoothing().or(self.previous_smoothing);
        Ok(Fitted {
            shape,
            reversed: admitted.reversed,
        })
    }

    /// The frame's insertion (the robot encoder, mm), whose turn to a pull
    /// releases the safe output; [`FramePath::fit`] passes it on, a path whose frames are
    /// fitted elsewhere (a second method on the same fit) is told here.
    pub fn observe_insertion(&mut self, inserted_mm: f64) {
        self.output.observe_insertion(inserted_mm);
    }

    /// The frame's estimate (or why there is none) with a non-finite or
    /// implausible force refused, and the output made safe to render;
    /// `expected_change_n`: how much the force may have changed since the
    /// previous frame for a known cause (the friction turning after a
    /// reversal, [`super::session::Session::take_friction_turn_n`]).
    pub fn finish(
        &mut self,
        t_s: f64,
        estimate: Result<ForceEstimate, String>,
        expected_change_n: f64,
    ) -> (Result<ForceEstimate, String>, SafeForce) {
        let estimate = estimate.and_then(|e| {
            FrameGuard::check_estimate(&e)
                .map(|()| e)
                .map_err(|r| r.to_string())
        });
        let measurement = match &estimate {
            Ok(e) => Measurement::Estimate {
                insertion_force_n: e.insertion_force_n,
                axial_force_n: e.axial_force_n,
                sigma_n: e.uncertainty_n,
                model_sigma_n: e.model_sigma_n(),
                expected_change_n,
            },
            Err(reason) => Measurement::Rejected(reason.clone()),
        };
        let rendered = self.output.update(t_s, measurement);
        (estimate, rendered)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::safe_output::OutputState;

    fn line(n: usize) -> Vec<[f64; 3]> {
        (0..n).map(|i| [i as f64, 0.0, 0.0]).collect()
    }

    /// An estimate of `n` newtons along x, no contacts.
    fn force(n: f64, uncertainty_n: Option<f64>) -> ForceEstimate {
        ForceEstimate {
            insertion_force_n: n,
            axial_force_n: n,
            base_force_n: nalgebra::Vector3::new(n, 0.0, 0.0),
            base_moment_nmm: nalgebra::Vector3::zeros(),
            contacts: vec![],
            tip_force_n: nalgebra::Vector3::zeros(),
            friction_n: nalgebra::Vector3::zeros(),
            residual_nmm: 0.0,
            uncertainty_n,
        }
    }

    /// A refused frame reaches the output as a refusal, with its reason;
    /// an implausible estimate is refused in `finish`.
    #[test]
    fn refusals_at_either_end_reach_the_output_with_their_reason() {
        let mut path = FramePath::new();
        let reason = path.fit(0.0, &line(2), FitOptions::default()).unwrap_err();
        assert!(reason.contains("2 points: at least 4"), "{reason}");
        let (estimate, rendered) = path.finish(0.0, Err(reason.clone()), 0.0);
        assert_eq!(estimate, Err(reason.clone()));
        assert_eq!(rendered.state, OutputState::NoEstimate);
        assert_eq!(rendered.reason, Some(reason));
        let fitted = path.fit(0.1, &line(20), FitOptions::default()).unwrap();
        assert!(!fitted.reversed);
        let (estimate, rendered) = path.finish(0.1, Ok(force(35.8, None)), 0.0);
        assert!(estimate.unwrap_err().contains("implausible"));
        assert_eq!(rendered.insertion_force_n, 0.0);
    }

    /// A path told the encoder without fitting (a second method on another
    /// path's fit) releases its hold on a retraction as a fitted one does.
    #[test]
    fn a_path_told_the_encoder_releases_its_hold_on_a_retraction() {
        let mut path = FramePath::new();
        for k in 0..5 {
            path.observe_insertion(100.0 + 0.15 * k as f64);
            let (_, rendered) = path.finish(k as f64 / 30.0, Ok(force(0.8, Some(0.05))), 0.0);
            // Three agreeing frames start the output.
            assert_eq!(rendered.state == OutputState::Tracking, k >= 2, "frame {k}");
        }
        let refused = || Err("shape: kinked".to_string());
        let (_, held) = path.finish(5.0 / 30.0, refused(), 0.0);
        assert_eq!(held.state, OutputState::Held);
        path.observe_insertion(100.0);
        let (_, released) = path.finish(6.0 / 30.0, refused(), 0.0);
        assert_eq!(released.state, OutputState::Decaying, "{released:?}");
        assert!(released.reason.unwrap().contains("pulled back"));
    }
}
