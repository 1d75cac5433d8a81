//! The MRE's resistant torque against magnet separation (Eq. 204):
//!   T_r(s) = -a1 (1 - (a2 - a3 s^-2.6)^-4) + a4 s^-2.6   (mNm, s in mm),
//! published for MRE-40 with a1 = 7.73, a2 = 11, a3 = 0.07, a4 = 2.5e6: about
//! 118 mNm at s = 45 mm and 10.3 mNm at s = 95 mm. A desired force F* on the
//! catheter becomes T* = D_r F* / 2 on the roller (D_r = 40 mm: 1 N is
//! 20 mNm), and T* a separation s*.
//!
//! Inversion (docs/thesis.md): Newton in s needs clamping and can leave the range;
//! in x = s^-2.6 the curve is nearly linear (a3 x ~ 3e-6 against 11), so
//! x0 = (T + a1 (1 - a2^-4)) / a4 is within 1e-9 relative and one or two
//! Newton steps in x finish it.

use serde::{Deserialize, Serialize};

/// A torque-separation calibration curve of one MRE.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TorqueCurve {
    pub a1_mnm: f64,
    pub a2: f64,
    pub a3: f64,
    pub a4: f64,
    /// The exponent of s (2.6 in the thesis).
    pub exponent: f64,
    /// Mechanical range of the magnet separation, mm.
    pub separation_min_mm: f64,
    pub separation_max_mm: f64,
    /// Roller diameter D_r, mm.
    pub roller_diameter_mm: f64,
}

/// What TorMag should do for a desired force.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    pub force_n: f64,
    /// Desired torque T* = D_r F* / 2, mNm.
    #[serde(rename = "torque_mNm")]
    pub torque_mnm: f64,
    /// Separation to command, clamped to the mechanical range, mm.
    pub separation_mm: f64,
    /// Whether the device can render the force.
    pub feasible: bool,
    /// The force the commanded separation renders, N.
    pub rendered_force_n: f64,
    /// Why the force cannot be rendered, if it cannot.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// Quality of a curve against calibration points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CurveFit {
    pub rmse_mnm: f64,
    pub r_squared: f64,
}

impl TorqueCurve {
    /// MRE-40 as published (Eq. 204), separation 45-95 mm, 40 mm roller.
    pub fn mre40_published() -> TorqueCurve {
        TorqueCurve {
            a1_mnm: 7.73,
            a2: 11.0,
            a3: 0.07,
            a4: 2.5e6,
            exponent: 2.6,
            separation_min_mm: 45.0,
            separation_max_mm: 95.0,
            roller_diameter_mm: 40.0,
        }
    }

    fn x(&self, s_mm: f64) -> f64 {
        s_mm.powf(-self.exponent)
    }

    /// T_r(x) and dT_r/dx with x = s^-exponent.
    fn torque_of_x(&self, x: f64) -> (f64, f64) {
        let inner = self.a2 - self.a3 * x;
        let t = -self.a1_mnm * (1.0 - inner.powi(-4)) + self.a4 * x;
        let dt = -self.a1_mnm * 4.0 * self.a3 * inner.powi(-5) + self.a4;
        (t, dt)
    }

    /// Resistant torque at separation s, mNm.
    pub fn torque_mnm(&self, s_mm: f64) -> f64 {
        self.torque_of_x(self.x(s_mm)).0
    }

    /// Torque range over the mechanical range, mNm (min at the largest
    /// separation).
    pub fn torque_range_mnm(&self) -> (f64, f64) {
        (
            self.torque_mnm(self.separation_max_mm),
            self.torque_mnm(self.separation_min_mm),
        )
    }

    /// The separation whose torque is `torque_mnm` (unclamped), mm.
    pub fn separation_for_torque_mm(&self, torque_mnm: f64) -> f64 {
        let mut x = (torque_mnm + self.a1_mnm * (1.0 - self.a2.powi(-4))) / self.a4;
        for _ in 0..4 {
            let (t, dt) = self.torque_of_x(x);
            let step = (t - torque_mnm) / dt;
            x -= step;
            if step.abs() <= 1e-15 * x.abs() {
                break;
            }
        }
        x.max(f64::MIN_POSITIVE).powf(-1.0 / self.exponent)
    }

    /// The forces on the catheter the brake can render, lowest and highest,
    /// N (its torque range at the largest and smallest separation).
    pub fn force_range_n(&self) -> (f64, f64) {
        let (t_min, t_max) = self.torque_range_mnm();
        (
            self.force_for_torque_n(t_min),
            self.force_for_torque_n(t_max),
        )
    }

    /// Force on the catheter for a torque on the roller, N.
    pub fn force_for_torque_n(&self, torque_mnm: f64) -> f64 {
        2.0 * torque_mnm / self.roller_diameter_mm
    }

    /// Torque on the roller for a force on the catheter, mNm (N*mm).
    pub fn torque_for_force_mnm(&self, force_n: f64) -> f64 {
        self.roller_diameter_mm * force_n / 2.0
    }

    /// Torque, separation and feasibility for a desired force.
    pub fn plan(&self, force_n: f64) -> Plan {
        let torque = self.torque_for_force_mnm(force_n);
        let (t_min, t_max) = self.torque_range_mnm();
        let to_force = |t: f64| self.force_for_torque_n(t);
        let (separation_mm, reason) = if torque < t_min {
            (
                self.separation_max_mm,
                Some(format!(
                    "{force_n} N is below the lowest renderable force {:.2} N (T_r {t_min:.1} mNm at {} mm)",
                    to_force(t_min),
                    self.separation_max_mm
                )),
            )
        } else if torque > t_max {
            (
                self.separation_min_mm,
                Some(format!(
                    "{force_n} N is above the highest renderable force {:.2} N (T_r {t_max:.1} mNm at {} mm)",
                    to_force(t_max),
                    self.separation_min_mm
                )),
            )
        } else {
            (self.separation_for_torque_mm(torque), None)
        };
        Plan {
            force_n,
            torque_mnm: torque,
            separation_mm,
            feasible: reason.is_none(),
            rendered_force_n: to_force(self.torque_mnm(separation_mm)),
            reason,
        }
    }

    /// Refits a1 and a4 to (separation mm, torque mNm) points by linear
    /// least squares, keeping a2, a3 and the exponent (a3 s^-2.6 is
    /// negligible against a2, so a1 acts as an offset and a4 as the slope in
    /// s^-2.6).
    pub fn refit(&self, points: &[(f64, f64)]) -> Option<TorqueCurve> {
        if points.len() < 2 {
            return None;
        }
        let rows: Vec<([f64; 2], f64)> = points
            .iter()
            .map(|&(s, t)| {
                let x = self.x(s);
                ([(self.a2 - self.a3 * x).powi(-4) - 1.0, x], t)
            })
            .collect();
        // 2 x 2 normal equations are exact enough here (two columns of very
        // different scale: normalise them first).
        let scale = [
            rows.iter().map(|r| r.0[0].abs()).fold(0.0, f64::max),
            rows.iter().map(|r| r.0[1].abs()).fold(0.0, f64::max),
        ];
        if scale[0] == 0.0 || scale[1] == 0.0 {
            return None;
        }
        let (mut a, mut b) = ([[0.0; 2]; 2], [0.0; 2]);
        for (r, t) in &rows {
            let v = [r[0] / scale[0], r[1] / scale[1]];
            for i in 0..2 {
                b[i] += v[i] * t;
                for j in 0..2 {
                    a[i][j] += v[i] * v[j];
                }
            }
        }
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        if det.abs() < 1e-12 {
            return None;
        }
        let c0 = (b[0] * a[1][1] - b[1] * a[0][1]) / det / scale[0];
        let c1 = (a[0][0] * b[1] - a[1][0] * b[0]) / det / scale[1];
        Some(TorqueCurve {
            a1_mnm: c0,
            a4: c1,
            ..self.clone()
        })
    }

    /// RMSE and R^2 of the curve against (separation, torque) points.
    pub fn assess(&self, points: &[(f64, f64)]) -> CurveFit {
        let n = points.len().max(1) as f64;
        let mean = points.iter().map(|p| p.1).sum::<f64>() / n;
        let ss_res: f64 = points
            .iter()
            .map(|&(s, t)| (self.torque_mnm(s) - t).powi(2))
            .sum();
        let ss_tot: f64 = points.iter().map(|&(_, t)| (t - mean).powi(2)).sum();
        CurveFit {
            rmse_mnm: (ss_res / n).sqrt(),
            r_squared: 1.0 - ss_res / ss_tot.max(f64::MIN_POSITIVE),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Table 7.6, MRE-40, with its separation columns in the right order
    /// (docs/thesis.md: printed reversed): torque falls as the magnets separate.
    const TABLE_7_6_MRE40: [(f64, f64); 6] = [
        (45.0, 115.5),
        (55.0, 68.6),
        (65.0, 42.2),
        (75.0, 28.6),
        (85.0, 17.0),
        (95.0, 5.9),
    ];

    #[test]
    fn the_published_curve_spans_118_to_10_mnm() {
        let curve = TorqueCurve::mre40_published();
        assert!(
            (curve.torque_mnm(45.0) - 118.0).abs() < 0.1,
            "{}",
            curve.torque_mnm(45.0)
        );
        assert!(
            (curve.torque_mnm(95.0) - 10.25).abs() < 0.05,
            "{}",
            curve.torque_mnm(95.0)
        );
        // About 5.9 N down to 0.51 N on the 40 mm roller.
        let (t_min, t_max) = curve.torque_range_mnm();
        assert!(
            (2.0 * t_min / 40.0 - 0.51).abs() < 0.01 && (2.0 * t_max / 40.0 - 5.9).abs() < 0.01
        );
    }

    #[test]
    fn the_published_curve_fits_table_7_6_only_in_the_corrected_order() {
        let curve = TorqueCurve::mre40_published();
        let fit = curve.assess(&TABLE_7_6_MRE40);
        // The thesis states RMSE 3.2 mNm, R^2 0.995.
        assert!(fit.rmse_mnm < 3.2 && fit.r_squared > 0.99, "{fit:?}");
        let printed: Vec<(f64, f64)> = TABLE_7_6_MRE40
            .iter()
            .rev()
            .map(|&(_, t)| t)
            .zip([45.0, 55.0, 65.0, 75.0, 85.0, 95.0])
            .map(|(t, s)| (s, t))
            .collect();
        assert!(
            curve.assess(&printed).r_squared < 0.0,
            "the printed order cannot be fitted"
        );
    }

    #[test]
    fn plans_invert_the_curve_and_clamp_to_the_mechanical_range() {
        let curve = TorqueCurve::mre40_published();
        for force in [0.52, 1.0, 2.0, 3.7, 5.8] {
            let plan = curve.plan(force);
            assert!(plan.feasible, "{plan:?}");
            assert!((45.0..=95.0).contains(&plan.separation_mm));
            assert!(
                (curve.torque_mnm(plan.separation_mm) - 20.0 * force).abs() < 1e-9,
                "{plan:?}"
            );
            assert!((plan.rendered_force_n - force).abs() < 1e-10);
        }
        let low = curve.plan(0.3);
        assert!(!low.feasible && low.separation_mm == 95.0, "{low:?}");
        assert!(
            low.reason
                .as_deref()
                .unwrap()
                .contains("lowest renderable force 0.51 N"),
            "{low:?}"
        );
        let high = curve.plan(7.0);
        assert!(!high.feasible && high.separation_mm == 45.0);
        assert!((high.rendered_force_n - 5.9).abs() < 0.01);
        // 2 N -> 40 mNm, as docs/thesis.md states.
        assert!((curve.plan(2.0).torque_mnm - 40.0).abs() < 1e-12);
    }

    #[test]
    fn a_refit_recovers_a_curve_from_its_own_calibration_points() {
        let truth = TorqueCurve {
            a1_mnm: 5.0,
            a4: 2.2e6,
            ..TorqueCurve::mre40_published()
        };
        let points: Vec<(f64, f64)> = (0..11)
            .map(|k| 45.0 + 5.0 * k as f64)
            .map(|s| (s, truth.torque_mnm(s)))
            .collect();
        let refit = TorqueCurve::mre40_published().refit(&points).unwrap();
        assert!(
            (refit.a1_mnm - 5.0).abs() < 1e-6 && (refit.a4 / 2.2e6 - 1.0).abs() < 1e-9,
            "{refit:?}"
        );
        let table = TorqueCurve::mre40_published()
            .refit(&TABLE_7_6_MRE40)
            .unwrap();
        let fit = table.assess(&TABLE_7_6_MRE40);
        assert!(
            fit.rmse_mnm
                <= TorqueCurve::mre40_published()
                    .assess(&TABLE_7_6_MRE40)
                    .rmse_mnm
                    + 1e-9,
            "{fit:?}"
        );
    }
}
