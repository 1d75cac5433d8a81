//! MiCarp calibration from a recording (Sec. 6.2.3, re-derived per docs/thesis.md).

use crate::input::ImuSample;
use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Accelerations closer than this to zero are the false zero samples the
/// thesis reports, g.
pub const FALSE_ZERO_G: f64 = 0.2;
/// Samples whose acceleration magnitude is within this of 1 g are taken as
/// quasi-static (gravity dominates), g.
pub const QUASI_STATIC_G: f64 = 0.05;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MicarpCalibration {
    /// Rotation taking board-2 vectors into board 1's frame, row-major.
    pub r_1_from_2: [[f64; 3]; 3],
    /// The catheter (roll) axis, unit, board-1 frame: the rotation axis of
    /// `r_1_from_2` (the boards are rolled about the forearm relative to
    /// each other); sign: towards board 1's +x side.
    pub catheter_axis: [f64; 3],
    /// Accelerometer zero-g offsets, g, board frames (sphere fit).
    pub accel_offset1_g: [f64; 3],
    pub accel_offset2_g: [f64; 3],
    /// Gyro biases, rad/s (None without gyros or static samples).
    pub gyro_bias1: Option<[f64; 3]>,
    pub gyro_bias2: Option<[f64; 3]>,
    /// Pressure voltage with the catheter released, V.
    pub released_v: f64,
    /// Grasp ON below this voltage (a 50 % drop), V.
    pub grasp_threshold_v: f64,
    /// RMS angle between a1 and R a2 on the quasi-static samples, deg.
    pub alignment_rms_deg: f64,
    pub samples_used: usize,
}

impl MicarpCalibration {
    /// Parses and checks a calibration file (`micarp calibrate`'s output):
    /// errors name the file and the line (malformed JSON) or the field (a
    /// value that cannot be a calibration).
    pub fn from_json(file: &str, text: &str) -> Result<MicarpCalibration, String> {
        let c: MicarpCalibration = serde_json::from_str(text)
            .map_err(|e| format!("{file}:{}: not a MiCarp calibration: {e}", e.line()))?;
        c.check().map_err(|e| format!("{file}: {e}"))?;
        Ok(c)
    }

    /// The values are a calibration: a proper rotation, a unit axis, finite
    /// offsets within 1 g, a positive released voltage above the threshold.
    fn check(&self) -> Result<(), String> {
        use crate::file_checks::{finite, positive, rotation};
        rotation("r_1_from_2", &self.r_1_from_2)?;
        finite("catheter_axis", &self.catheter_axis)?;
        let norm = v(&self.catheter_axis).norm();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(format!(
                "field `catheter_axis`: must be a unit vector, its norm is {norm}"
            ));
        }
        for (field, offset) in [
            ("accel_offset1_g", &self.accel_offset1_g),
            ("accel_offset2_g", &self.accel_offset2_g),
        ] {
            finite(field, offset)?;
            if v(offset).norm() > 1.0 {
                return Err(format!(
                    "field `{field}`: an offset above 1 g is not a zero-g offset"
                ));
            }
        }
        for (field, bias) in [
            ("gyro_bias1", &self.gyro_bias1),
            ("gyro_bias2", &self.gyro_bias2),
        ] {
            if let Some(bias) = bias {
                finite(field, bias)?;
            }
        }
        positive("released_v", self.released_v, "volts")?;
        positive("grasp_threshold_v", self.grasp_threshold_v, "volts")?;
        if self.grasp_threshold_v >= self.released_v {
            return Err(format!(
                "field `grasp_threshold_v`: {} V must be below released_v ({} V)",
                self.grasp_threshold_v, self.released_v
            ));
        }
        finite("alignment_rms_deg", &[self.alignment_rms_deg])
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("only {0} quasi-static samples with gravity in several directions: move the wristband through its range")]
    TooFewSamples(usize),
    #[error("the gravity directions barely change (or the boards are not rolled relative to each other): the relative rotation and the axis are not determined")]
    Degenerate,
}

fn v(a: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

/// The rotation R minimising sum |p_i - R q_i|^2 (Kabsch, by SVD; a proper
/// rotation by construction).
pub fn kabsch(p: &[Vector3<f64>], q: &[Vector3<f64>]) -> Matrix3<f64> {
    let h: Matrix3<f64> = q.iter().zip(p).map(|(q, p)| q * p.transpose()).sum();
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
    let d = (v_t.transpose() * u.transpose()).determinant().signum();
    v_t.transpose() * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose()
}

/// Zero-g offset o of an accelerometer from quasi-static samples: the
/// least-squares sphere |a - o| = r through them (linear in o and
/// r^2 - |o|^2); needs gravity in several directions.
pub fn sphere_offset(samples: &[Vector3<f64>]) -> Option<Vector3<f64>> {
    let m = samples.len();
    if m < 10 {
        return None;
    }
    let a = nalgebra::DMatrix::from_fn(m, 4, |i, j| if j < 3 { 2.0 * samples[i][j] } else { 1.0 });
    let b = nalgebra::DMatrix::from_fn(m, 1, |i, _| samples[i].norm_squared());
    let x = a.svd(true, true).solve(&b, 1e-12).ok()?;
    Some(Vector3::new(x[0], x[1], x[2]))
}

/// Indices of samples at rest: their accelerations over a 0.1 s window
/// around them stay within 5 mg of the window's mean.
fn at_rest(samples: &[&ImuSample]) -> Vec<usize> {
    const HALF: usize = 7;
    const TOLERANCE_G: f64 = 0.005;
    (HALF..samples.len().saturating_sub(HALF))
        .filter(|&i| {
            let window = &samples[i - HALF..=i + HALF];
            [0, 1].iter().all(|&board| {
                let pick = |s: &&ImuSample| v(if board == 0 { &s.a1_g } else { &s.a2_g });
                let mean = window.iter().map(pick).sum::<Vector3<f64>>() / window.len() as f64;
                window.iter().all(|s| (pick(s) - mean).norm() < TOLERANCE_G)
            })
        })
        .collect()
}

/// Calibrates from a recording in which the wristband was moved through its
/// range and the catheter rolled (rotated about its axis) for a while.
pub fn calibrate(samples: &[ImuSample]) -> Result<MicarpCalibration, CalibrationError> {
    let usable: Vec<&ImuSample> = samples
        .iter()
        .filter(|s| v(&s.a1_g).norm() > FALSE_ZERO_G && v(&s.a2_g).norm() > FALSE_ZERO_G)
        .collect();
    let quasi_static: Vec<&&ImuSample> = usable
        .iter()
        .filter(|s| {
            (v(&s.a1_g).norm() - 1.0).abs() < QUASI_STATIC_G
                && (v(&s.a2_g).norm() - 1.0).abs() < QUASI_STATIC_G
        })
        .collect();
    if quasi_static.len() < 10 {
        return Err(CalibrationError::TooFewSamples(quasi_static.len()));
    }
    let offset1 = sphere_offset(&quasi_static.iter().map(|s| v(&s.a1_g)).collect::<Vec<_>>())
        .unwrap_or_else(Vector3::zeros);
    let offset2 = sphere_offset(&quasi_static.iter().map(|s| v(&s.a2_g)).collect::<Vec<_>>())
        .unwrap_or_else(Vector3::zeros);
    let g1: Vec<Vector3<f64>> = quasi_static
        .iter()
        .map(|s| (v(&s.a1_g) - offset1).normalize())
        .collect();
    let g2: Vec<Vector3<f64>> = quasi_static
        .iter()
        .map(|s| (v(&s.a2_g) - offset2).normalize())
        .collect();
    // Directions must span at least a plane.
    let mean = g1.iter().sum::<Vector3<f64>>() / g1.len() as f64;
    let spread: Matrix3<f64> = g1
        .iter()
        .map(|g| (g - mean) * (g - mean).transpose())
        .sum::<Matrix3<f64>>()
        / g1.len() as f64;
    let eigen = spread.symmetric_eigen();
    let mut order: Vec<usize> = (0..3).collect();
    order.sort_by(|&a, &b| eigen.eigenvalues[a].total_cmp(&eigen.eigenvalues[b]));
    if eigen.eigenvalues[order[1]] < 1e-4 {
        return Err(CalibrationError::Degenerate);
    }
    let r = kabsch(&g1, &g2);
    let alignment_rms_deg = (g1
        .iter()
        .zip(&g2)
        .map(|(a, b)| a.angle(&(r * b)).powi(2))
        .sum::<f64>()
        / g1.len() as f64)
        .sqrt()
        .to_degrees();

    // Gyro biases: the mean rate while the accelerometers say the device
    // is at rest (a rate threshold would reject exactly the biased samples).
    let rest = at_rest(&usable);
    let bias = |board: usize| -> Option<[f64; 3]> {
        let rates: Vec<Vector3<f64>> = rest
            .iter()
            .filter_map(|&i| {
                if board == 0 {
                    usable[i].w1_rad_s
                } else {
                    usable[i].w2_rad_s
                }
            })
            .map(|w| v(&w))
            .collect();
        (rates.len() >= 30).then(|| {
            let m = rates.iter().sum::<Vector3<f64>>() / rates.len() as f64;
            [m.x, m.y, m.z]
        })
    };
    let (gyro_bias1, gyro_bias2) = (bias(0), bias(1));

    // The roll axis: the boards sit around the forearm, rotated about it
    // relative to each other (120 deg in the housing), so their relative
    // rotation is a roll about the catheter axis: its rotation axis.
    let mut axis = Rotation3::from_matrix_unchecked(r)
        .axis()
        .map(|a| a.into_inner())
        .ok_or(CalibrationError::Degenerate)?;
    // Sign convention: the axis points along board 1's +x side.
    if axis.x < 0.0 {
        axis = -axis;
    }
    let mut pressures: Vec<f64> = samples.iter().map(|s| s.pressure_v).collect();
    pressures.sort_by(f64::total_cmp);
    let released_v = pressures[(pressures.len() * 9) / 10];
    Ok(MicarpCalibration {
        r_1_from_2: [0, 1, 2].map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]),
        catheter_axis: [axis.x, axis.y, axis.z],
        accel_offset1_g: [offset1.x, offset1.y, offset1.z],
        accel_offset2_g: [offset2.x, offset2.y, offset2.z],
        gyro_bias1,
        gyro_bias2,
        released_v,
        grasp_threshold_v: 0.5 * released_v,
        alignment_rms_deg,
        samples_used: quasi_static.len(),
    })
}
