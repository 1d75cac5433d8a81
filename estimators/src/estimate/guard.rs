//! What a frame must be for its estimate to be used, checked before the fit
//! and after the estimator: time order, a point count the fit can support,
//! the port end first, and a finite, physically plausible force. A frame that
//! fails is not estimated from; the rejection says why in one line.

use super::ForceEstimate;
use crate::shape::ShapeError;

/// Fewest points a force is estimated from: a cubic's four (through two or
/// three points every curve is a line or a circle, and carries no load
/// information).
pub const MIN_ESTIMATE_POINTS: usize = 4;

/// Most points per frame: a dense shape sensor gives hundreds; more than
/// this is a malformed frame, refused before it costs the frame budget.
pub const MAX_POINTS: usize = 20_000;

/// Largest insertion force taken as real, N: a catheter buckles far below
/// it, so a larger estimate is the estimator's failure, not a force.
pub const MAX_PLAUSIBLE_FORCE_N: f64 = 10.0;

/// A frame whose near end moved less than this from the previous frame's
/// port end keeps its orientation, mm.
const PORT_END_JITTER_MM: f64 = 5.0;

/// Why a frame gives no estimate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error("frame time is not finite")]
    TimeNotFinite,
    #[error("frame time {t_s} s does not follow the previous frame's {previous_s} s")]
    OutOfOrder { t_s: f64, previous_s: f64 },
    #[error("{got} points: at least {needed} are needed to estimate a force")]
    TooFewPoints { got: usize, needed: usize },
    #[error("{got} points: at most {max} per frame")]
    TooManyPoints { got: usize, max: usize },
    #[error("shape: {0}")]
    Shape(#[from] ShapeError),
    #[error("the estimator gave a non-finite force")]
    NotFinite,
    #[error("implausible estimate: {force_n:.2} N insertion force, above the {max_n} N a catheter can carry")]
    Implausible { force_n: f64, max_n: f64 },
}

/// A frame's points as the estimator is to read them: proximal (port) end
/// first.
#[derive(Debug, Clone, PartialEq)]
pub struct Admitted {
    pub points_mm: Vec<[f64; 3]>,
    /// The frame listed its points from the tip; they were turned around.
    pub reversed: bool,
}

/// Checks frames in order: each must follow the one before in time, and
/// its points are turned port end first when they were listed from the tip
/// (told by the previous frame's port end; the first frame is taken as it
/// is).
#[derive(Debug, Clone, Default)]
pub struct FrameGuard {
    previous_t_s: Option<f64>,
    port_end_mm: Option<[f64; 3]>,
}

impl FrameGuard {
    pub fn new() -> FrameGuard {
        FrameGuard::default()
    }

    /// Admits the frame at `t_s` (s) with `points_mm`, or says why not. An
    /// admitted frame becomes the one the next must follow.
    pub fn admit(&mut self, t_s: f64, points_mm: &[[f64; 3]]) -> Result<Admitted, Rejection> {
        if !t_s.is_finite() {
            return Err(Rejection::TimeNotFinite);
        }
        if let Some(previous_s) = self.previous_t_s {
            if t_s <= previous_s {
                return Err(Rejection::OutOfOrder { t_s, previous_s });
            }
        }
        if points_mm.len() > MAX_POINTS {
            return Err(Rejection::TooManyPoints {
                got: points_mm.len(),
                max: MAX_POINTS,
            });
        }
        let distinct = 1 + points_mm.windows(2).filter(|w| w[0] != w[1]).count();
        if points_mm.is_empty() || distinct < MIN_ESTIMATE_POINTS {
            return Err(Rejection::TooFewPoints {
                got: if points_mm.is_empty() { 0 } else { distinct },
                needed: MIN_ESTIMATE_POINTS,
            });
        }
        let (first, last) = (points_mm[0], points_mm[points_mm.len() - 1]);
        let reversed = self.port_end_mm.is_some_and(|port| {
            let (near, far) = (distance_mm(first, port), distance_mm(last, port));
            near > PORT_END_JITTER_MM && far < near
        });
        let mut points = points_mm.to_vec();
        if reversed {
            points.reverse();
        }
        self.previous_t_s = Some(t_s);
        self.port_end_mm = Some(points[0]);
        Ok(Admitted {
            points_mm: points,
            reversed,
        })
    }

    /// Accepts an estimate whose force is finite and plausible.
    pub fn check_estimate(estimate: &ForceEstimate) -> Result<(), Rejection> {
        let force_n = estimate.insertion_force_n;
        let finite = force_n.is_finite()
            && estimate.axial_force_n.is_finite()
            && estimate.uncertainty_n.is_none_or(f64::is_finite);
        if !finite {
            return Err(Rejection::NotFinite);
        }
        if force_n > MAX_PLAUSIBLE_FORCE_N {
            return Err(Rejection::Implausible {
                force_n,
                max_n: MAX_PLAUSIBLE_FORCE_N,
            });
        }
        Ok(())
    }
}

fn distance_mm(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, x0: f64) -> Vec<[f64; 3]> {
        (0..n).map(|i| [x0 + i as f64, 0.0, 0.0]).collect()
    }

    #[test]
    fn frames_must_follow_in_time() {
        let mut guard = FrameGuard::new();
        assert!(guard.admit(1.0, &line(10, 0.0)).is_ok());
        assert_eq!(
            guard.admit(1.0, &line(10, 0.0)),
            Err(Rejection::OutOfOrder {
                t_s: 1.0,
                previous_s: 1.0
            })
        );
        assert!(matches!(
            guard.admit(0.5, &line(10, 0.0)),
            Err(Rejection::OutOfOrder { .. })
        ));
        assert_eq!(
            guard.admit(f64::NAN, &line(10, 0.0)),
            Err(Rejection::TimeNotFinite)
        );
        // A rejected frame does not move the clock.
        assert!(guard.admit(1.1, &line(10, 0.0)).is_ok());
    }

    #[test]
    fn too_few_distinct_and_too_many_points_are_refused() {
        let mut guard = FrameGuard::new();
        for n in 0..MIN_ESTIMATE_POINTS {
            assert!(
                matches!(
                    guard.admit(n as f64, &line(n, 0.0)),
                    Err(Rejection::TooFewPoints { .. })
                ),
                "{n} points"
            );
        }
        let repeated = vec![[1.0, 2.0, 3.0]; 50];
        assert_eq!(
            guard.admit(10.0, &repeated),
            Err(Rejection::TooFewPoints { got: 1, needed: 4 })
        );
        assert!(matches!(
            guard.admit(11.0, &line(MAX_POINTS + 1, 0.0)),
            Err(Rejection::TooManyPoints { .. })
        ));
        assert!(guard.admit(12.0, &line(MIN_ESTIMATE_POINTS, 0.0)).is_ok());
    }

    #[test]
    fn points_listed_from_the_tip_are_turned_port_end_first() {
        let mut guard = FrameGuard::new();
        let forward = line(40, 0.0);
        let first = guard.admit(0.0, &forward).unwrap();
        assert!(!first.reversed);
        let mut backward = line(40, 0.5);
        backward.reverse();
        let second = guard.admit(0.05, &backward).unwrap();
        assert!(second.reversed);
        assert_eq!(second.points_mm[0], [0.5, 0.0, 0.0]);
        // The port end slides a little between frames: no turn.
        let third = guard.admit(0.1, &line(40, 1.5)).unwrap();
        assert!(!third.reversed);
    }

    #[test]
    fn non_finite_and_implausible_estimates_are_refused() {
        let mut estimate = ForceEstimate {
            insertion_force_n: 0.3,
            axial_force_n: 0.3,
            base_force_n: nalgebra::Vector3::new(0.3, 0.0, 0.0),
            base_moment_nmm: nalgebra::Vector3::zeros(),
            contacts: vec![],
            tip_force_n: nalgebra::Vector3::zeros(),
            friction_n: nalgebra::Vector3::zeros(),
            residual_nmm: 0.0,
            uncertainty_n: Some(0.01),
        };
        assert!(FrameGuard::check_estimate(&estimate).is_ok());
        estimate.insertion_force_n = f64::NAN;
        assert_eq!(
            FrameGuard::check_estimate(&estimate),
            Err(Rejection::NotFinite)
        );
        estimate.insertion_force_n = 35.8;
        let rejection = FrameGuard::check_estimate(&estimate).unwrap_err();
        assert!(rejection.to_string().contains("35.80 N"), "{rejection}");
    }
}
