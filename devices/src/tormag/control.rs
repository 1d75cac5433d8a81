//! TorMag's magnet-separation controller (thesis Sec. 7.3.3, Table 7.7),
//! designed on the identified drive H(z) = -0.107 / (1 - 0.942 z^-1 -
//! 0.483 z^-2 + 0.425 z^-3) (Eq. 206, separation mm over motor voltage V;
//! poles 1, 0.624 and -0.682: the motors integrate voltage into position).
//!
//! Choices the thesis leaves open (docs/thesis.md), stated here:
//! - **delay:** the printed H(z) has no input delay, which a sampled loop
//!   cannot realise; the identified response is taken as one sample late,
//!   s[k] = 0.942 s[k-1] + 0.483 s[k-2] - 0.425 s[k-3] - 0.107 v[k-1];
//! - **period:** T = 1 / 173 s, the published refresh rate;
//! - **sign:** the drive's gain is negative, so the controller acts on
//!   e = s - s* (separation minus set-point): v = kp e + ki T sum e +
//!   kd (e - e_prev) / T, parallel form with the integral and derivative in
//!   seconds;
//! - **limits:** v within +-12 V (the motor supply), integration stopped
//!   while saturated (anti-windup).
//!
//! The gains come from minimising the ITAE of the unit step under the
//! requirement of at most 5 % overshoot (a search, not a fit to the
//! published actual response); [`published_gains`] keeps the printed gains
//! as a labelled reproduction.

/// The identified drive with one sample of input delay.
#[derive(Debug, Clone, Default)]
pub struct Drive {
    s: [f64; 3],
    v_previous: f64,
}

impl Drive {
    pub const A: [f64; 3] = [0.942, 0.483, -0.425];
    pub const B: f64 = -0.107;

    /// Advances one sample with the voltage applied in the previous one;
    /// returns the new separation (relative to the start, mm).
    pub fn step(&mut self, v: f64) -> f64 {
        let s = Self::A[0] * self.s[0]
            + Self::A[1] * self.s[1]
            + Self::A[2] * self.s[2]
            + Self::B * self.v_previous;
        self.s = [s, self.s[0], self.s[1]];
        self.v_previous = v;
        s
    }
}

/// PID gains, parallel form, in seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
}

/// The period of the control loop, s.
pub const PERIOD_S: f64 = 1.0 / 173.0;
/// Motor supply, V.
pub const V_MAX: f64 = 12.0;

/// The printed gains (kP 2.751, kI 0.035, kD 0.193): a reproduction only.
pub fn published_gains() -> Gains {
    Gains {
        kp: 2.751,
        ki: 0.035,
        kd: 0.193,
    }
}

/// How the discrete PID uses the gains.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Discretisation {
    /// ki T sum e + kd (e - e_prev) / T (the product's).
    Parallel,
    /// ki sum e + kd (e - e_prev): the gains applied per sample.
    PerSample,
}

/// Separation (relative, mm) at each sample of a step of `step_mm`.
pub fn step_response(
    gains: Gains,
    form: Discretisation,
    step_mm: f64,
    duration_s: f64,
) -> Vec<f64> {
    let mut drive = Drive::default();
    let (mut integral, mut previous, mut s) = (0.0, 0.0, 0.0);
    let n = (duration_s / PERIOD_S) as usize;
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let error = s - step_mm;
        let derivative = if k == 0 { 0.0 } else { error - previous };
        previous = error;
        let (i_gain, d_gain) = match form {
            Discretisation::Parallel => (gains.ki * PERIOD_S, gains.kd / PERIOD_S),
            Discretisation::PerSample => (gains.ki, gains.kd),
        };
        let unsaturated = gains.kp * error + i_gain * (integral + error) + d_gain * derivative;
        let v = unsaturated.clamp(-V_MAX, V_MAX);
        if v == unsaturated {
            integral += error;
        }
        s = drive.step(v);
        if !s.is_finite() || s.abs() > 1e6 {
            out.push(f64::INFINITY);
            break;
        }
        out.push(s);
    }
    out
}

/// Step-response figures of Table 7.7.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMetrics {
    /// 10-90 % rise time, s.
    pub rise_s: f64,
    /// Time to stay within 5 % of the set-point, s.
    pub settling_5_s: f64,
    pub overshoot_percent: f64,
    /// |final - set-point| / set-point at the end, %.
    pub steady_state_error_percent: f64,
    pub stable: bool,
}

pub fn metrics(response: &[f64], step_mm: f64) -> StepMetrics {
    let stable = response.iter().all(|s| s.is_finite()) && response.len() > 10;
    if !stable {
        return StepMetrics {
            rise_s: f64::INFINITY,
            settling_5_s: f64::INFINITY,
            overshoot_percent: f64::INFINITY,
            steady_state_error_percent: f64::INFINITY,
            stable,
        };
    }
    let t = |k: usize| (k + 1) as f64 * PERIOD_S;
    let first = |level: f64| {
        response
            .iter()
            .position(|&s| s >= level * step_mm)
            .map(t)
            .unwrap_or(f64::INFINITY)
    };
    let rise_s = first(0.9) - first(0.1);
    let last_outside = response
        .iter()
        .rposition(|&s| (s - step_mm).abs() > 0.05 * step_mm.abs());
    let settling_5_s = last_outside.map_or(0.0, |k| t(k + 1));
    let peak = response.iter().copied().fold(f64::MIN, f64::max);
    let final_value = *response.last().expect("samples");
    StepMetrics {
        rise_s,
        settling_5_s,
        overshoot_percent: ((peak - step_mm) / step_mm * 100.0).max(0.0),
        steady_state_error_percent: ((final_value - step_mm) / step_mm * 100.0).abs(),
        // Stable: the last 10 % of the record stays within 50 % of the set-point.
        stable: response[response.len() * 9 / 10..]
            .iter()
            .all(|s| (s - step_mm).abs() < 0.5 * step_mm.abs()),
    }
}

impl StepMetrics {
    /// Table 7.7's requirements: rise <= 0.3 s, 5 % settling <= 0.5 s,
    /// overshoot <= 5 %, steady-state error <= 2 %.
    pub fn meets_requirements(&self) -> bool {
        self.stable
            && self.rise_s <= 0.3
            && self.settling_5_s <= 0.5
            && self.overshoot_percent <= 5.0
            && self.steady_state_error_percent <= 2.0
    }
}

/// Integral of time times absolute error, s^2 mm.
fn itae(response: &[f64], step_mm: f64) -> f64 {
    response
        .iter()
        .enumerate()
        .map(|(k, s)| (k + 1) as f64 * PERIOD_S * (s - step_mm).abs() * PERIOD_S)
        .sum()
}

/// The product's gains: minimum ITAE of a 1 mm step over 1.5 s with at most
/// 5 % overshoot, by a coarse grid then coordinate refinement in log space.
pub fn design() -> Gains {
    let cost = |g: Gains| {
        let r = step_response(g, Discretisation::Parallel, 1.0, 1.5);
        let m = metrics(&r, 1.0);
        if !m.stable || m.overshoot_percent > 5.0 {
            f64::INFINITY
        } else {
            itae(&r, 1.0)
        }
    };
    let mut best = (
        f64::INFINITY,
        Gains {
            kp: 1.0,
            ki: 0.0,
            kd: 0.0,
        },
    );
    for &kp in &[0.5, 1.0, 2.0, 4.0, 8.0, 16.0] {
        for &ki in &[0.0, 0.5, 2.0, 8.0] {
            for &kd in &[0.0, 0.005, 0.02, 0.05] {
                let g = Gains { kp, ki, kd };
                let c = cost(g);
                if c < best.0 {
                    best = (c, g);
                }
            }
        }
    }
    let mut step = 0.5f64;
    while step > 0.01 {
        let mut improved = false;
        for which in 0..3 {
            for factor in [1.0 + step, 1.0 / (1.0 + step)] {
                let mut g = best.1;
                match which {
                    0 => g.kp *= factor,
                    1 => {
                        g.ki = if g.ki == 0.0 {
                            0.1 * step
                        } else {
                            g.ki * factor
                        }
                    }
                    _ => {
                        g.kd = if g.kd == 0.0 {
                            0.001 * step
                        } else {
                            g.kd * factor
                        }
                    }
                }
                let c = cost(g);
                if c < best.0 {
                    best = (c, g);
                    improved = true;
                }
            }
        }
        if !improved {
            step /= 2.0;
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_drive_has_the_published_poles() {
        // z^3 - 0.942 z^2 - 0.483 z + 0.425 at 1, 0.624 and -0.682 (docs/thesis.md).
        for z in [1.0f64, 0.624, -0.682] {
            let p = z.powi(3) - 0.942 * z * z - 0.483 * z + 0.425;
            assert!(p.abs() < 2e-3, "z = {z}: {p}");
        }
    }

    #[test]
    fn the_published_gains_do_not_give_a_well_damped_loop() {
        // Reproduction (docs/thesis.md): on this drive the printed gains meet
        // Table 7.7's requirements in neither discretisation (parallel: still
        // 16 % off after 3 s; per sample: 35 % overshoot at 173 Hz).
        let parallel = metrics(
            &step_response(published_gains(), Discretisation::Parallel, 1.0, 3.0),
            1.0,
        );
        let per_sample = metrics(
            &step_response(published_gains(), Discretisation::PerSample, 1.0, 3.0),
            1.0,
        );
        eprintln!("published gains: parallel {parallel:?}; per sample {per_sample:?}");
        assert!(!parallel.meets_requirements(), "{parallel:?}");
        assert!(
            !per_sample.meets_requirements() && per_sample.overshoot_percent > 5.0,
            "{per_sample:?}"
        );
    }

    #[test]
    fn the_designed_controller_meets_table_7_7s_requirements() {
        let gains = design();
        let m = metrics(
            &step_response(gains, Discretisation::Parallel, 1.0, 2.0),
            1.0,
        );
        eprintln!("designed {gains:?}: {m:?} (published actual: rise 0.12 s, settling 0.34 s, overshoot 2.4 %)");
        assert!(m.meets_requirements(), "{m:?}");
        // Larger steps saturate the motors; anti-windup keeps them well damped.
        let big = metrics(
            &step_response(gains, Discretisation::Parallel, 20.0, 3.0),
            20.0,
        );
        assert!(big.stable && big.overshoot_percent <= 10.0, "{big:?}");
    }
}
