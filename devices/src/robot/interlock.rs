//! The insertion interlock: the robot may insert only while fresh, valid
//! force estimates say the force is below a limit. When that fails the
//! insertion holds (retraction and rotation stay allowed) and stays held
//! until the operator explicitly resumes, which is refused while the cause
//! persists. The haptic floor alone is not a safe state: a surgeon feeling
//! 0.5 N from TorMag could still push through a vessel wall if the estimate
//! had stopped.

/// Why insertion is held.
#[derive(Debug, Clone, PartialEq)]
pub enum Hold {
    Force { force_n: f64, limit_n: f64 },
    Stale { age_s: f64 },
    Invalid,
    NoEstimate,
}

impl std::fmt::Display for Hold {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Hold::Force { force_n, limit_n } => {
                write!(
                    f,
                    "estimated force {force_n:.2} N above the {limit_n:.2} N limit"
                )
            }
            Hold::Stale { age_s } => write!(f, "no force estimate for {age_s:.2} s"),
            Hold::Invalid => write!(f, "the force estimator reports an invalid frame"),
            Hold::NoEstimate => write!(f, "no force estimate yet"),
        }
    }
}

/// The latest force estimate the interlock sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateSample {
    pub t_s: f64,
    pub insertion_force_n: f64,
    pub valid: bool,
}

#[derive(Debug, Clone)]
pub struct Interlock {
    pub force_limit_n: f64,
    pub stale_after_s: f64,
    held: Option<Hold>,
}

impl Interlock {
    pub fn new(force_limit_n: f64, stale_after_s: f64) -> Interlock {
        Interlock {
            force_limit_n,
            stale_after_s,
            held: Some(Hold::NoEstimate),
        }
    }

    pub fn held(&self) -> Option<&Hold> {
        self.held.as_ref()
    }

    fn cause(&self, now_s: f64, estimate: Option<EstimateSample>) -> Option<Hold> {
        let Some(e) = estimate else {
            return Some(Hold::NoEstimate);
        };
        if now_s - e.t_s > self.stale_after_s {
            Some(Hold::Stale {
                age_s: now_s - e.t_s,
            })
        } else if !e.valid {
            Some(Hold::Invalid)
        } else if e.insertion_force_n > self.force_limit_n {
            Some(Hold::Force {
                force_n: e.insertion_force_n,
                limit_n: self.force_limit_n,
            })
        } else {
            None
        }
    }

    /// The insertion target to send: `requested_mm`, or while held no
    /// deeper than `current_mm` (the encoder reading).
    pub fn filter(
        &mut self,
        now_s: f64,
        estimate: Option<EstimateSample>,
        requested_mm: f64,
        current_mm: f64,
    ) -> f64 {
        if self.held.is_none() {
            self.held = self.cause(now_s, estimate);
        }
        if self.held.is_some() {
            requested_mm.min(current_mm)
        } else {
            requested_mm
        }
    }

    /// The operator's explicit resume: granted only if nothing holds now.
    pub fn resume(&mut self, now_s: f64, estimate: Option<EstimateSample>) -> Result<(), Hold> {
        match self.cause(now_s, estimate) {
            Some(cause) => Err(cause),
            None => {
                self.held = None;
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(t_s: f64, force: f64) -> Option<EstimateSample> {
        Some(EstimateSample {
            t_s,
            insertion_force_n: force,
            valid: true,
        })
    }

    #[test]
    fn insertion_holds_on_force_staleness_or_invalid_frames_until_resumed() {
        let mut lock = Interlock::new(1.0, 0.2);
        // Starts held: nothing has been estimated yet.
        assert_eq!(lock.filter(0.0, None, 60.0, 50.0), 50.0);
        lock.resume(0.0, estimate(0.0, 0.3)).unwrap();
        assert_eq!(lock.filter(0.03, estimate(0.0, 0.3), 60.0, 50.0), 60.0);
        // Too much force: holds; retraction is still allowed.
        assert_eq!(lock.filter(0.06, estimate(0.05, 1.4), 61.0, 51.0), 51.0);
        assert_eq!(lock.filter(0.07, estimate(0.05, 1.4), 40.0, 51.0), 40.0);
        assert!(matches!(lock.held(), Some(Hold::Force { .. })));
        // The force drops, but the hold stays until the operator resumes...
        assert_eq!(lock.filter(0.1, estimate(0.09, 0.2), 62.0, 51.0), 51.0);
        lock.resume(0.1, estimate(0.09, 0.2)).unwrap();
        assert_eq!(lock.filter(0.11, estimate(0.1, 0.2), 62.0, 51.0), 62.0);
        // ... and estimates that stop, or come out invalid, hold it too.
        assert_eq!(lock.filter(0.5, estimate(0.1, 0.2), 63.0, 52.0), 52.0);
        assert!(matches!(
            lock.resume(0.5, estimate(0.1, 0.2)),
            Err(Hold::Stale { .. })
        ));
        let invalid = Some(EstimateSample {
            t_s: 0.6,
            insertion_force_n: 0.0,
            valid: false,
        });
        assert!(matches!(lock.resume(0.6, invalid), Err(Hold::Invalid)));
        lock.resume(0.7, estimate(0.7, 0.1)).unwrap();
        assert_eq!(lock.filter(0.7, estimate(0.7, 0.1), 64.0, 52.0), 64.0);
    }
}
